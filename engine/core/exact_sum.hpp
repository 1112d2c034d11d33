// Order-independent summation: every term is rounded once to a fixed-point grid of 2^-64 and the
// integers are added exactly, so any grouping (any rank count, any particle order) gives the same
// bits. Range: |sum| < 2^63; resolution 5.4e-20 absolute. Used for gauges and diagnostics that are
// reduced across ranks, where floating-point addition order would otherwise leak into outputs.
#pragma once

#include <cmath>
#include <cstdint>

namespace sph {

class ExactSum {
 public:
  static constexpr double scale = 18446744073709551616.0;  // 2^64

  void add(double v) { acc_ += static_cast<__int128>(std::nearbyint(v * scale)); }
  void add(const ExactSum& o) { acc_ += o.acc_; }
  double value() const { return static_cast<double>(acc_) / scale; }

  // Raw 128-bit state as two 64-bit words, for reductions over MPI.
  std::uint64_t lo() const { return static_cast<std::uint64_t>(static_cast<unsigned __int128>(acc_)); }
  std::int64_t hi() const { return static_cast<std::int64_t>(acc_ >> 64); }
  static ExactSum from_words(std::uint64_t lo, std::int64_t hi) {
    ExactSum s;
    s.acc_ = static_cast<__int128>((static_cast<unsigned __int128>(static_cast<std::uint64_t>(hi)) << 64) | lo);
    return s;
  }

 private:
  __int128 acc_ = 0;
};

}  // namespace sph
