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
  // the peak (a build is rare once the lists are kept across steps).
  const double rv = verlet_radius();
  const double rv2 = rv * rv;
  const std::size_t nf = fluid_idx_.size();
  gl_off_.assign(nf + 1, 0);
  auto each_candidate = [&](std::uint32_t i, auto&& fn) {
    double xi[D];
    for (int a = 0; a < D; ++a) xi[a] = x_[a][i];
    for_each_neighbour_range(cells_.cell[i], [&](std::uint32_t b, std::uint32_t e) {
      for (std::uint32_t j = b; j < e; ++j) {
        double r2 = 0;
        for (int a = 0; a < D; ++a) {
          const double d = xi[a] - x_[a][j];
          r2 += d * d;
        }
        if (r2 < rv2 && j != i) fn(j);
      }
    });
  };
#pragma omp parallel for schedule(dynamic, 256)
  for (std::size_t q = 0; q < nf; ++q) {
    std::uint32_t c = 0;
    each_candidate(fluid_idx_[q], [&](std::uint32_t) { ++c; });
    gl_off_[q + 1] = c;
  }
  for (std::size_t q = 0; q < nf; ++q) gl_off_[q + 1] += gl_off_[q];
  gl_j_.resize(gl_off_[nf]);
  gl_j_.shrink_to_fit();
#pragma omp parallel for schedule(dynamic, 256)
  for (std::size_t q = 0; q < nf; ++q) {
    std::uint32_t* out = gl_j_.data() + gl_off_[q];
    each_candidate(fluid_idx_[q], [&](std::uint32_t j) { *out++ = j; });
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
