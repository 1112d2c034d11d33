// Four pairs at once in the gather passes (issue 15): GCC vector extensions, which -march=native
// lowers to AVX2/AVX-512VL instructions and any other target to scalar code. In a particle's list
// [b, e), lane l sums the pairs m = b + 4k + l, and the four lanes are added as (0 + 1) + (2 + 3)
// at the end; a short last block pads with the particle itself, masked out. The order is set by
// the list alone, not by where it lies in memory, so any thread count and any decomposition
// gives the same bits.
#pragma once

#include <array>
#include <cstdint>
#include <cstring>
#include <cmath>

#include "core/kernel.hpp"

#if defined(__AVX__)
#include <immintrin.h>
#endif

namespace sph::lanes {

constexpr int W = 4;
using vd = double __attribute__((vector_size(W * sizeof(double))));
using vm = std::int64_t __attribute__((vector_size(W * sizeof(double))));  // lane masks: -1 or 0

inline vd splat(double x) { return vd{x, x, x, x}; }
// Four loads and two inserts: the hardware gather (vgatherdpd) made the 2D step 1.7 times slower
// here (AMD EPYC, 2026-12-25).
inline vd gather(const double* p, const std::uint32_t* j) { return vd{p[j[0]], p[j[1]], p[j[2]], p[j[3]]}; }
inline vd load(const double* p) {
  vd v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline vd sqrt(vd x) {
  // Correctly rounded per lane, as std::sqrt (which, for errno, GCC keeps scalar with a branch).
#if defined(__AVX__)
  return reinterpret_cast<vd>(_mm256_sqrt_pd(reinterpret_cast<__m256d>(x)));
#else
  return vd{std::sqrt(x[0]), std::sqrt(x[1]), std::sqrt(x[2]), std::sqrt(x[3])};
#endif
}
inline vd select(vm mask, vd a, vd b) { return mask ? a : b; }
inline double sum(vd v) { return (v[0] + v[1]) + (v[2] + v[3]); }
inline bool any(vm m) {
#if defined(__AVX__)
  return _mm256_testz_si256(reinterpret_cast<__m256i>(m), reinterpret_cast<__m256i>(m)) == 0;  // one vptest
#else
  return (m[0] | m[1] | m[2] | m[3]) != 0;
#endif
}

// r = x_i - x_j for the four neighbours jj (X: the coordinate columns); returns |r|².
template <int D>
[[gnu::always_inline]] inline vd separation(const vd* xi, const std::array<const double*, D>& X, const std::uint32_t* jj,
                                            vd* r) {
  vd r2 = splat(0);
  for (int a = 0; a < D; ++a) {
    r[a] = xi[a] - gather(X[a], jj);
    r2 += r[a] * r[a];
  }
  return r2;
}

// Calls block(jj, valid) for each group of W entries of list[b, e), in order: jj the group's
// indices, valid its lanes that are entries; the last, short group pads with `pad`, masked out.
template <class Block>
[[gnu::always_inline]] inline void for_each_block(const std::uint32_t* list, std::uint32_t b, std::uint32_t e, std::uint32_t pad,
                           Block&& block) {
  const vm all = {-1, -1, -1, -1};
  std::uint32_t m = b;
  for (; m + W <= e; m += W) block(list + m, all);
  if (m < e) {
    std::uint32_t jj[W];
    vm valid = {0, 0, 0, 0};
    for (int l = 0; l < W; ++l) {
      const bool here = m + static_cast<std::uint32_t>(l) < e;
      jj[l] = here ? list[m + static_cast<std::uint32_t>(l)] : pad;
      valid[l] = here ? -1 : 0;
    }
    block(jj, valid);
  }
}

// Kernel<D>::value and grad_factor, four at once (the same formulae; zero beyond the support),
// with the kernel's constant factors multiplied once, in the formulae's order (the same bits), and
// not at every block.
struct KernelLanes {
  KernelKind kind;
  double inv_h, norm;
  double grad_c;        // Wendland: -5 a_D / h²; cubic spline: a_D / h² (inner)
  double grad_outer_c;  // cubic spline: -0.75 a_D / h (outer)
  template <int D>
  explicit KernelLanes(const Kernel<D>& K)
      : kind(K.kind), inv_h(K.inv_h), norm(K.norm),
        grad_c(K.kind == KernelKind::wendland_c2 ? -5.0 * K.norm * K.inv_h * K.inv_h : K.norm * K.inv_h * K.inv_h),
        grad_outer_c(-0.75 * K.norm * K.inv_h) {}
};

inline vd value(const KernelLanes& K, vd r) {
  const vd q = r * K.inv_h;
  const vm inside = q < 2.0;
  if (K.kind == KernelKind::wendland_c2) {
    const vd t = 1.0 - 0.5 * q;
    const vd t2 = t * t;
    return select(inside, K.norm * t2 * t2 * (2.0 * q + 1.0), splat(0));
  }
  const vd t = 2.0 - q;
  const vd outer = K.norm * 0.25 * t * t * t;
  const vd inner = K.norm * (1.0 - 1.5 * q * q + 0.75 * q * q * q);
  return select(inside, select(q < 1.0, inner, outer), splat(0));
}

inline vd grad_factor(const KernelLanes& K, vd r) {
  const vd q = r * K.inv_h;
  const vm inside = q < 2.0;
  if (K.kind == KernelKind::wendland_c2) {
    const vd t = 1.0 - 0.5 * q;
    return select(inside, K.grad_c * t * t * t, splat(0));
  }
  const vd t = 2.0 - q;
  const vd outer = K.grad_outer_c * t * t / r;
  const vd inner = K.grad_c * (-3.0 + 2.25 * q);
  return select(inside, select(q < 1.0, inner, outer), splat(0));
}

}  // namespace sph::lanes
