// W pairs at once in the gather passes (issue 15): GCC vector extensions, which -march=native
// lowers to AVX-512 or AVX2 instructions and any other target to scalar code. W = 4 in 2D; in 3D
// W = 8 where the target has AVX-512 (the 3D step 0.90 times the time of W = 4 on this AMD EPYC;
// the 2D step 0.99, so 2D keeps W = 4 and its bits), else 4 (-DSPH_LANES_3D=4 or 8 chooses).
// In a particle's list [b, e), lane l sums the pairs m = b + W k + l, and the W lanes are added
// pairwise, (0 + 1) + (2 + 3) and so on, at the end; a short last block pads with the particle
// itself, masked out. The order is set by the list and W alone, not by where the list lies in
// memory, so any thread count and any decomposition gives the same bits (another W, other
// round-off).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <utility>

#include "core/kernel.hpp"

#if defined(__AVX__)
#include <immintrin.h>
#endif

namespace sph::lanes {

#if !defined(SPH_LANES_3D)
#if defined(__AVX512F__)
#define SPH_LANES_3D 8
#else
#define SPH_LANES_3D 4
#endif
#endif
static_assert(SPH_LANES_3D == 4 || SPH_LANES_3D == 8, "lanes: SPH_LANES_3D is 4 or 8");
template <int D>
inline constexpr int width = D == 3 ? SPH_LANES_3D : 4;

// The vector types of each width (GCC drops vector_size on a type that depends on a template
// parameter, so each is spelled out).
template <int W>
struct Vectors;
template <>
struct Vectors<4> {
  using vd = double __attribute__((vector_size(4 * sizeof(double))));
  using vm = std::int64_t __attribute__((vector_size(4 * sizeof(double))));  // lane masks: -1 or 0
};
template <>
struct Vectors<8> {
  using vd = double __attribute__((vector_size(8 * sizeof(double))));
  using vm = std::int64_t __attribute__((vector_size(8 * sizeof(double))));
};

template <int W_>
struct Lanes {
  static constexpr int W = W_;
  using vd = typename Vectors<W>::vd;
  using vm = typename Vectors<W>::vm;

  // (Spelled out for W = 4: through an index sequence the 2D step took 4 % longer. The gather of
  // W = 8 is the other way round: spelled out, the 3D step took 6 % longer. GCC 12, AMD EPYC.)
  [[gnu::always_inline]] static vd splat(double x) {
    if constexpr (W == 4) return vd{x, x, x, x};
    else return vd{x, x, x, x, x, x, x, x};
  }
  [[gnu::always_inline]] static vm splat_mask(std::int64_t x) {
    if constexpr (W == 4) return vm{x, x, x, x};
    else return vm{x, x, x, x, x, x, x, x};
  }
  [[gnu::always_inline]] static vm all_lanes() { return splat_mask(-1); }
  [[gnu::always_inline]] static vm iota(std::int64_t m) {  // m, m + 1, ..., m + W - 1
    if constexpr (W == 4) return vm{m, m + 1, m + 2, m + 3};
    else return vm{m, m + 1, m + 2, m + 3, m + 4, m + 5, m + 6, m + 7};
  }
  // W loads and inserts: the hardware gather (vgatherdpd) made the 2D step 1.7 times slower here
  // (AMD EPYC, 2026-12-25).
  [[gnu::always_inline]] static vd gather(const double* p, const std::uint32_t* j) {
    if constexpr (W == 4) return vd{p[j[0]], p[j[1]], p[j[2]], p[j[3]]};
    else
      return [&]<std::size_t... L>(std::index_sequence<L...>) { return vd{p[j[L]]...}; }(std::make_index_sequence<W>{});
  }
  [[gnu::always_inline]] static vd load(const double* p) {
    vd v;
    std::memcpy(&v, p, sizeof v);
    return v;
  }
  // Correctly rounded per lane, as std::sqrt (which, for errno, GCC keeps scalar with a branch).
  [[gnu::always_inline]] static vd sqrt(vd x) {
    if constexpr (W == 8) {
#if defined(__AVX512F__)
      // (the zero-masking form, all lanes: GCC 12 warns of _mm512_sqrt_pd's undefined pass-through)
      return reinterpret_cast<vd>(_mm512_maskz_sqrt_pd(0xFF, reinterpret_cast<__m512d>(x)));
#endif
    } else {
#if defined(__AVX__)
      return reinterpret_cast<vd>(_mm256_sqrt_pd(reinterpret_cast<__m256d>(x)));
#endif
    }
    vd r;
    for (int l = 0; l < W; ++l) r[l] = std::sqrt(x[l]);
    return r;
  }
  [[gnu::always_inline]] static vd select(vm mask, vd a, vd b) { return mask ? a : b; }
  // The lanes added pairwise: (0 + 1) + (2 + 3), and for W = 8 that plus ((4 + 5) + (6 + 7)).
  template <class V>
  [[gnu::always_inline]] static auto sum_lanes(V v) {
    auto s = (v[0] + v[1]) + (v[2] + v[3]);
    if constexpr (W == 8) s += (v[4] + v[5]) + (v[6] + v[7]);
    return s;
  }
  [[gnu::always_inline]] static double sum(vd v) { return sum_lanes(v); }
  // The smallest and the largest lane (exact: any order gives the same).
  static double min_lanes(vd v) {
    double m = v[0];
    for (int l = 1; l < W; ++l) m = std::min(m, v[l]);
    return m;
  }
  static double max_lanes(vd v) {
    double m = v[0];
    for (int l = 1; l < W; ++l) m = std::max(m, v[l]);
    return m;
  }
  [[gnu::always_inline]] static bool any(vm m) {
    if constexpr (W == 8) {
#if defined(__AVX512F__)
      return _mm512_test_epi64_mask(reinterpret_cast<__m512i>(m), reinterpret_cast<__m512i>(m)) != 0;  // vptestmq
#endif
    } else {
#if defined(__AVX__)
      return _mm256_testz_si256(reinterpret_cast<__m256i>(m), reinterpret_cast<__m256i>(m)) == 0;  // one vptest
#endif
    }
    std::int64_t o = 0;
    for (int l = 0; l < W; ++l) o |= m[l];
    return o != 0;
  }

  // r = x_i - x_j for the W neighbours jj (X: the coordinate columns); returns |r|².
  template <std::size_t D>
  [[gnu::always_inline]] static vd separation(const vd* xi, const std::array<const double*, D>& X,
                                              const std::uint32_t* jj, vd* r) {
    vd r2 = splat(0);
    for (std::size_t a = 0; a < D; ++a) {
      r[a] = xi[a] - gather(X[a], jj);
      r2 += r[a] * r[a];
    }
    return r2;
  }

  // Calls block(jj, valid) for each group of W entries of list[b, e), in order: jj the group's
  // indices, valid its lanes that are entries; the last, short group pads with `pad`, masked out.
  template <class Block>
  [[gnu::always_inline]] static void for_each_block(const std::uint32_t* list, std::uint32_t b, std::uint32_t e,
                                                    std::uint32_t pad, Block&& block) {
    const vm all = all_lanes();
    std::uint32_t m = b;
    for (; m + W <= e; m += W) block(list + m, all);
    if (m < e) {
      std::uint32_t jj[W];
      vm valid{};
      for (int l = 0; l < W; ++l) {
        const bool here = m + static_cast<std::uint32_t>(l) < e;
        jj[l] = here ? list[m + static_cast<std::uint32_t>(l)] : pad;
        valid[l] = here ? -1 : 0;
      }
      block(jj, valid);
    }
  }
};

template <int D>
using For = Lanes<width<D>>;

// Kernel<D>::value and grad_factor, W at once (the same formulae; zero beyond the support),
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

template <class vd>
inline vd value(const KernelLanes& K, vd r) {
  using L = Lanes<sizeof(vd) / sizeof(double)>;
  const vd q = r * K.inv_h;
  const auto inside = q < 2.0;
  if (K.kind == KernelKind::wendland_c2) {
    const vd t = 1.0 - 0.5 * q;
    const vd t2 = t * t;
    return L::select(inside, K.norm * t2 * t2 * (2.0 * q + 1.0), L::splat(0));
  }
  const vd t = 2.0 - q;
  const vd outer = K.norm * 0.25 * t * t * t;
  const vd inner = K.norm * (1.0 - 1.5 * q * q + 0.75 * q * q * q);
  return L::select(inside, L::select(q < 1.0, inner, outer), L::splat(0));
}

template <class vd>
inline vd grad_factor(const KernelLanes& K, vd r) {
  using L = Lanes<sizeof(vd) / sizeof(double)>;
  const vd q = r * K.inv_h;
  const auto inside = q < 2.0;
  if (K.kind == KernelKind::wendland_c2) {
    const vd t = 1.0 - 0.5 * q;
    return L::select(inside, K.grad_c * t * t * t, L::splat(0));
  }
  const vd t = 2.0 - q;
  const vd outer = K.grad_outer_c * t * t / r;
  const vd inner = K.grad_c * (-3.0 + 2.25 * q);
  return L::select(inside, L::select(q < 1.0, inner, outer), L::splat(0));
}

}  // namespace sph::lanes
