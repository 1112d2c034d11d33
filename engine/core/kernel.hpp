// Smoothing kernels, templated on dimension. Both have compact support radius 2h.
// Convention (SWIFT-like): grad_factor(r) = (dW/dr) / r, so that
//   ∇_i W_ij = grad_factor(r_ij) * (r_i - r_j).
#pragma once

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string_view>

namespace sph {

enum class KernelKind { wendland_c2, cubic_spline };

inline KernelKind kernel_from_name(std::string_view name) {
  if (name == "wendland_c2") return KernelKind::wendland_c2;
  if (name == "cubic_spline") return KernelKind::cubic_spline;
  throw std::invalid_argument("unknown kernel '" + std::string(name) + "'");
}

template <int D>
struct Kernel {
  KernelKind kind = KernelKind::wendland_c2;
  double h = 1;        // smoothing length
  double support = 2;  // 2h
  double norm = 0;     // dimensional normalisation constant (includes 1/h^D)
  double inv_h = 1;

  Kernel() = default;
  Kernel(KernelKind k, double smoothing_length) : kind(k), h(smoothing_length), support(2 * smoothing_length) {
    inv_h = 1.0 / h;
    const double pi = std::numbers::pi;
    const double hd = D == 2 ? h * h : h * h * h;
    if (kind == KernelKind::wendland_c2) {
      // Wendland (1995) C2, q = r/h in [0, 2]: W = a_D (1 - q/2)^4 (2q + 1)
      norm = (D == 2 ? 7.0 / (4.0 * pi) : 21.0 / (16.0 * pi)) / hd;
    } else {
      // Monaghan & Lattanzio (1985) cubic B-spline, q in [0, 2]
      norm = (D == 2 ? 10.0 / (7.0 * pi) : 1.0 / pi) / hd;
    }
  }

  double value(double r) const {
    const double q = r * inv_h;
    if (q >= 2) return 0;
    if (kind == KernelKind::wendland_c2) {
      const double t = 1 - 0.5 * q;
      const double t2 = t * t;
      return norm * t2 * t2 * (2 * q + 1);
    }
    if (q < 1) return norm * (1 - 1.5 * q * q + 0.75 * q * q * q);
    const double t = 2 - q;
    return norm * 0.25 * t * t * t;
  }

  // (dW/dr)/r; zero outside the support.
  double grad_factor(double r) const {
    const double q = r * inv_h;
    if (q >= 2) return 0;
    if (kind == KernelKind::wendland_c2) {
      // dW/dr = a_D/h * (-5 q) (1 - q/2)^3  =>  (dW/dr)/r = -5 a_D / h^2 (1 - q/2)^3
      const double t = 1 - 0.5 * q;
      return -5.0 * norm * inv_h * inv_h * t * t * t;
    }
    if (q < 1) return norm * inv_h * inv_h * (-3.0 + 2.25 * q);
    const double t = 2 - q;
    return -0.75 * norm * inv_h * t * t / r;
  }
};

}  // namespace sph
