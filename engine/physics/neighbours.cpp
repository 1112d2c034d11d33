// Neighbour lists: the full Verlet list of every owned fluid particle, and the rule that keeps
// them across steps (the displacement of the fluid and of the solids against the skin).
#include "physics/solver.hpp"

#include <algorithm>
#include <cstring>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include <Eigen/Dense>
#include <omp.h>

#include "physics/lanes.hpp"
#include "physics/pair_terms.hpp"
#include "physics/solver_internal.hpp"

namespace sph {

template <int D>
double Solver<D>::list_displacement() const {
  const std::size_t nf = fluid_idx_.size();
  double m2 = 0;
#pragma omp parallel for schedule(static) reduction(max : m2)
  for (std::size_t q = 0; q < nf; ++q) {
    double d2 = 0;
    for (int a = 0; a < D; ++a) {
      const double e = x_[a][fluid_idx_[q]] - x_build_[a][q];
      d2 += e * e;
    }
    m2 = std::max(m2, d2);
  }
  return std::sqrt(m2);
}

template <int D>
bool Solver<D>::keep_lists(const std::array<double, 3>& m, double dt) const {
  // m: global max |u|², max |a|, max displacement since the build. 0.49: half the skin, less
  // a margin for the rounding of the positions.
  // With solids, their ghosts and nodes move too: the larger of the fluid's and the solids'
  // displacement and speed (a pair of a fluid particle and a ghost closes by at most the sum of
  // their moves, as two fluid particles do). The solids' kinematics are global, so every rank
  // decides alike.
  double d = m[2], u = std::sqrt(m[0]);
  if (!solids_.empty()) {
    d = std::max(d, solid_displacement());
    u = std::max(u, std::sqrt(solid_speed2()));
  }
  return lists_valid_ && list_age_ < max_list_age && d + 0.5 * dt * u < 0.49 * skin_;
}

template <int D>
bool Solver<D>::rebuild_due() const {
  if (!lists_valid_) return true;
  std::array<double, 3> m{};
  if (global_dt_inputs_) {
    m = {(*global_dt_inputs_)[0], (*global_dt_inputs_)[1], global_displacement_};
  } else {
    if (comm_) return true;  // no reduced inputs (not after a step): ranks could disagree
    const auto d = dt_inputs();
    m = {d[0], d[1], list_displacement()};
  }
  const double dt = p_.dt_fixed ? *p_.dt_fixed : dt_from({m[0], m[1]});
  return !keep_lists(m, dt);
}

template <int D>
void Solver<D>::build_gather_lists() {
  // For every owned fluid particle i, every local particle j != i within support + skin, found
  // through the stencil rows in ascending storage order. Summing over this list in its order is
  // each particle's alone, the same on every rank: any thread count gives the same bits.
  // Two passes, counting then filling in place: no per-thread buffer doubles the lists' memory at
  // the peak. Each row's candidates are tested W at a time (lanes.hpp) with no branch, a
  // row's short end padded and masked: every candidate's test is the same lane arithmetic wherever
  // it falls in its row, so a pair's membership depends on the two positions alone, on any rank.
  using L = lanes::For<D>;
  using vd = typename L::vd;
  using vm = typename L::vm;
  constexpr int W = L::W;
  const double rv = verlet_radius();
  const vd rv2 = L::splat(rv * rv);
  const std::size_t nf = fluid_idx_.size();
  std::array<const double*, D> X;
  for (int a = 0; a < D; ++a) X[a] = x_[a].data();
  // fn(m, mask) for each block of W candidates m, m + 1, ... of i's stencil rows, mask the
  // lanes within rv (and not i itself).
  auto each_block = [&](std::uint32_t i, auto&& fn) {
    vd xi[D];
    for (int a = 0; a < D; ++a) xi[a] = L::splat(X[a][i]);
    const vm iv = L::splat_mask(i);
    auto test = [&](std::uint32_t m, const vd* xj, vm valid) {
      vd r2 = L::splat(0);
      for (int a = 0; a < D; ++a) {
        const vd d = xi[a] - xj[a];
        r2 += d * d;
      }
      const vm jv = L::iota(m);
      fn(m, (r2 < rv2) & (jv != iv) & valid);
    };
    for_each_neighbour_range(cells_.cell[i], [&](std::uint32_t b, std::uint32_t e) {
      std::uint32_t m = b;
      const vm all = L::all_lanes();
      vd xj[D];
      for (; m + W <= e; m += W) {
        for (int a = 0; a < D; ++a) xj[a] = L::load(X[a] + m);
        test(m, xj, all);
      }
      if (m < e) {
        vm valid{};
        for (int a = 0; a < D; ++a) xj[a] = xi[a];
        for (int l = 0; l < W; ++l)
          if (m + static_cast<std::uint32_t>(l) < e) {
            valid[l] = -1;
            for (int a = 0; a < D; ++a) xj[a][l] = X[a][m + static_cast<std::uint32_t>(l)];
          }
        test(m, xj, valid);
      }
    });
  };
  gl_off_.assign(nf + 1, 0);
#pragma omp parallel for schedule(dynamic, 256)
  for (std::size_t q = 0; q < nf; ++q) {
    vm c{};
    each_block(fluid_idx_[q], [&](std::uint32_t, vm mask) { c -= mask; });
    gl_off_[q + 1] = static_cast<std::uint32_t>(L::sum_lanes(c));
  }
  for (std::size_t q = 0; q < nf; ++q) gl_off_[q + 1] += gl_off_[q];
  // The list's buffer is kept from build to build, with an eighth to spare when it must grow: the
  // old one released first (its contents are rewritten below), so the two never coexist. A new
  // buffer at every build that changed the total (a resize, then a shrink to fit, each a copy)
  // cost a 2-rank run 0.3 s of copying and first-touch page faults over 1,306 builds.
  const std::size_t total = gl_off_[nf];
  if (total > gl_j_.capacity()) {
    std::vector<std::uint32_t>().swap(gl_j_);
    gl_j_.reserve(total + total / 8);
  }
  gl_j_.resize(total);
  // The fill writes every candidate and advances by its mask (no branch on the hit pattern: a
  // disordered flow's hits are unpredictable, a lattice's are not, and the difference was 50 % of
  // a build between the ranks of one dam break), into a buffer of the row lengths, then copies.
#pragma omp parallel
  {
    std::vector<std::uint32_t> buf;
#pragma omp for schedule(dynamic, 256)
    for (std::size_t q = 0; q < nf; ++q) {
      const std::uint32_t i = fluid_idx_[q];
      std::size_t cand = 0;
      for_each_neighbour_range(cells_.cell[i], [&](std::uint32_t b, std::uint32_t e) { cand += e - b + W; });
      if (buf.size() < cand) buf.resize(cand);
      std::uint32_t* out = buf.data();
      each_block(i, [&](std::uint32_t m, vm mask) {
        for (int l = 0; l < W; ++l) {
          *out = m + static_cast<std::uint32_t>(l);
          out -= mask[l];
        }
      });
      // The two passes run the same test, so out - buf is the count; the bound keeps a list
      // inside its own segment whatever happens.
      const std::size_t n = std::min<std::size_t>(static_cast<std::size_t>(out - buf.data()), gl_off_[q + 1] - gl_off_[q]);
      std::copy_n(buf.data(), n, gl_j_.data() + gl_off_[q]);
    }
  }
}

template double Solver<2>::list_displacement() const;
template bool Solver<2>::keep_lists(const std::array<double, 3>&, double) const;
template bool Solver<2>::rebuild_due() const;
template void Solver<2>::build_gather_lists();
template double Solver<3>::list_displacement() const;
template bool Solver<3>::keep_lists(const std::array<double, 3>&, double) const;
template bool Solver<3>::rebuild_due() const;
template void Solver<3>::build_gather_lists();

}  // namespace sph
