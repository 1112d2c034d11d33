// Ghost walls (Marrone et al. 2011): which ghosts a step needs and the fluid near each one's
// node, their MLS interpolation, the mirror for fluid that crossed a wall, and the halo widths
// that the ghosts' nodes need from the comm layer.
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
#include "physics/solid_geometry.hpp"
#include "physics/solver_internal.hpp"

namespace sph {

template <int D>
void Solver<D>::select_active_ghosts() {
  // A ghost's values matter in this step only if a fluid particle (owned or a halo copy; for a halo
  // copy of a ghost, an owned one) can come within the kernel support of it, or it lies in a
  // pressure probe's support. Those ghosts are active: each keeps the fluid particles within
  // support + skin of its node, in the canonical order, for ghost_pass. Inactive ghosts hold the
  // dry-wall state (p = 0, ρ = ρ0, u = 0) that ghost_pass gives a node with no fluid.
  // Halo copies of ghosts are selected and interpolated here too, not refreshed from their owner:
  // the halo (halo_width) holds every fluid particle within support + skin of the node of any
  // ghost that owned fluid can reach, so such a ghost gets the same neighbours in the same order,
  // hence the same bits, as on its owner. A halo ghost that only halo fluid reaches may have an
  // incomplete node neighbourhood, and no owned particle pairs with it: it stays inactive.
  const double rv = verlet_radius();
  const double rv2 = rv * rv;
  const double s2 = kernel_.support * kernel_.support;
  const auto outside = static_cast<std::uint32_t>(cells_.lattice.cell_count());
  ghost_active_.clear();
  gnode_off_.assign(1, 0);
  gnode_j_.clear();
  // fn(j) for each fluid particle within sqrt(r2max) of c, until fn returns true.
  auto fluid_within = [&](std::uint32_t cell, const double* c, double r2max, auto&& fn) {
    if (cell >= outside) return;
    for_each_fluid_near(cell, [&](std::uint32_t j) {
      double r2 = 0;
      for (int a = 0; a < D; ++a) r2 += (x_[a][j] - c[a]) * (x_[a][j] - c[a]);
      return r2 < r2max && fn(j);
    });
  };
  // Whether ghost g is active (and if not, its dry-wall state); elementwise. A halo copy is
  // active only where owned fluid reaches it (or a probe): the copies that only other halo fluid
  // reaches are read by no work of this rank, and their owners fit them.
  auto active_one = [&](std::uint32_t g, bool halo_copy) {
    double xg[D];
    for (int a = 0; a < D; ++a) xg[a] = x_[a][g];
    bool active = false;
    for (const auto& pr : probes_) {
      double r2 = 0;
      for (int a = 0; a < D; ++a) r2 += (xg[a] - pr[a]) * (xg[a] - pr[a]);
      active = active || r2 < s2;
    }
    if (!active)
      fluid_within(cells_.cell[g], xg, rv2, [&](std::uint32_t j) { return active = !halo_copy || owned_[j]; });
    if (!active) {
      pres_[g] = 0.0;
      rho_[g] = p_.rho0;
      mass_[g] = p_.rho0 * p_.volume;
      for (int a = 0; a < D; ++a) u_[a][g] = 0.0;  // grad_ is zero after the sort
    }
    return active;
  };
  // fn(j) for each fluid particle of ghost g's node list, in the canonical order.
  auto node_list = [&](std::uint32_t g, auto&& fn) {
    const GhostNode<D>& gn = ghosts_[static_cast<std::size_t>(ghost_ref_[g])];
    fluid_within(gn.node_cell, gn.node.data(), rv2, [&](std::uint32_t j) {
      fn(j);
      return false;
    });
  };
  // The owned ghosts, then the halo copies: threaded in three passes (which are active and how
  // long their node lists are; the offsets; the lists), in the same order as one thread.
  std::vector<std::uint32_t> all(ghost_idx_);
  all.insert(all.end(), halo_ghost_idx_.begin(), halo_ghost_idx_.end());
  const std::size_t ng = all.size();
  std::vector<std::uint32_t> len(ng);
#pragma omp parallel for schedule(dynamic, 64)
  for (std::size_t k = 0; k < ng; ++k) {
    std::uint32_t c = 0;
    const bool active = active_one(all[k], k >= ghost_idx_.size());
    if (active) node_list(all[k], [&](std::uint32_t) { ++c; });
    len[k] = active ? c + 1 : 0;  // 0: inactive; else 1 + the length of its node list
  }
  for (std::size_t k = 0; k < ng; ++k)
    if (len[k]) {
      ghost_active_.push_back(all[k]);
      gnode_off_.push_back(gnode_off_.back() + len[k] - 1);
    }
  gnode_j_.resize(gnode_off_.back());
  const std::size_t na = ghost_active_.size();
#pragma omp parallel for schedule(dynamic, 64)
  for (std::size_t q = 0; q < na; ++q) {
    std::uint32_t m = gnode_off_[q];
    node_list(ghost_active_[q], [&](std::uint32_t j) { gnode_j_[m++] = j; });
  }
}

template <int D>
void Solver<D>::ghost_pass() {
  if (solids_.empty()) ghost_pass_tank(nullptr, ghost_active_.size());
  else ghost_pass_solids();
}

// The tank's walls alone (cases without solids): each active ghost's node fitted from its own
// list (node_fit). ghost_pass_solids takes the same fit with the solids' wall conditions.
template <int D>
NodeFit<D> Solver<D>::node_fit(std::size_t q, std::uint32_t g, const GhostNode<D>& gn) const {
  // The fluid's density, velocity and density gradient at active ghost q's node, from the node's
  // list: linear MLS (Marrone et al. 2011), with the Shepard values where it would extrapolate.
  const Kernel<D> K = kernel_;  // a local copy: stores through array pointers cannot alias it
  using Mat = Eigen::Matrix<double, D + 1, D + 1>;
  const double s2 = kernel_.support * kernel_.support;
  const double inv_h = 1.0 / p_.h;
  const double* M = mass_.data();
  const double* Rho = rho_.data();
  std::array<const double*, D> X, U;
  for (int a = 0; a < D; ++a) {
    X[a] = x_[a].data();
    U[a] = u_[a].data();
  }
  const lanes::KernelLanes KL(K);
  using L = lanes::For<D>;
  using vd = typename L::vd;
  using vm = typename L::vm;
  // A = Σ w d dᵀ, F = Σ w d [ρ, u]ᵀ (one column per field), d = (1, (x_j - node)/h), summed
  // W neighbours at a time (physics/lanes.hpp): A's upper triangle, F, and the range of each
  // field over the node's neighbours.
  constexpr int E = D + 1, NA = E * (E + 1) / 2;
  vd Al[NA], Fl[E * E], lo[E], hi[E];
  for (int c = 0; c < NA; ++c) Al[c] = L::splat(0);
  for (int c = 0; c < E * E; ++c) Fl[c] = L::splat(0);
  for (int c = 0; c < E; ++c) {
    lo[c] = L::splat(std::numeric_limits<double>::infinity());
    hi[c] = L::splat(-std::numeric_limits<double>::infinity());
  }
  vd counted = L::splat(0);
  auto block = [&](const std::uint32_t* jj, vm valid) {
    vd d[E];
    d[0] = L::splat(1);
    vd r2 = L::splat(0);
    for (int a = 0; a < D; ++a) {
      const vd da = L::gather(X[a], jj) - gn.node[a];
      r2 += da * da;
      d[a + 1] = da * inv_h;
    }
    const vm in = valid & (r2 < s2);
    if (!L::any(in)) return;
    const vd rho_j = L::gather(Rho, jj);
    const vd w = L::select(in, lanes::value(KL, L::sqrt(r2)) * L::gather(M, jj) / rho_j, L::splat(0));
    vd f[E];
    f[0] = rho_j;
    for (int a = 0; a < D; ++a) f[a + 1] = L::gather(U[a], jj);
    for (int c = 0; c < E; ++c) {
      lo[c] = L::select(in & (f[c] < lo[c]), f[c], lo[c]);
      hi[c] = L::select(in & (f[c] > hi[c]), f[c], hi[c]);
    }
    int c = 0;
    for (int a = 0; a < E; ++a) {
      const vd wd = w * d[a];
      for (int b = a; b < E; ++b, ++c) Al[c] += wd * d[b];
      for (int b = 0; b < E; ++b) Fl[a * E + b] += wd * f[b];
    }
    counted += L::select(in, L::splat(1), L::splat(0));
  };
  L::for_each_block(gnode_j_.data(), gnode_off_[q], gnode_off_[q + 1], g, block);
  Mat A, F;
  double lo_s[E], hi_s[E];
  {
    int c = 0;
    for (int a = 0; a < E; ++a) {
      for (int b2 = a; b2 < E; ++b2, ++c) A(a, b2) = A(b2, a) = L::sum(Al[c]);
      for (int b2 = 0; b2 < E; ++b2) F(a, b2) = L::sum(Fl[a * E + b2]);
      lo_s[a] = L::min_lanes(lo[a]);  // over every lane
      hi_s[a] = L::max_lanes(hi[a]);
    }
  }
  const int count = static_cast<int>(L::sum(counted));
  double rho_n = p_.rho0;
  std::array<double, D> u_n{}, grad_n{};
  if (count > 0) {
    // Shepard values: the first row of F over Σw.
    rho_n = F(0, 0) / A(0, 0);
    for (int a = 0; a < D; ++a) u_n[a] = F(0, a + 1) / A(0, 0);
    // Linear MLS (exact for linear fields) when the node is well surrounded and the fit
    // interpolates: a density outside the range of the data it came from is an extrapolation
    // (a thin film on the wall, a splash) and keeps the Shepard value, with no gradient.
    // Velocities are clamped to their data range for the same reason.
    // A is (D+1) x (D+1): its closed-form inverse, and the exact reciprocal condition number
    // 1 / (|A|_1 |A^-1|_1) (an LDLT with Eigen's estimate of it cost a tenth of a 3D step).
    if (count > D + 2) {
      const Mat Ai = A.inverse();
      const double rc = 1.0 / (A.cwiseAbs().colwise().sum().maxCoeff() * Ai.cwiseAbs().colwise().sum().maxCoeff());
      if (rc > 1e-4) {  // false for a singular A (an infinite or NaN inverse)
        // C = A^-1 F, column c: value and scaled gradient of field c. The density's column
        // (value and gradient) and the velocities' values are used.
        const Eigen::Matrix<double, D + 1, 1> c0 = Ai * F.col(0);
        const double tol = 1e-9 * p_.rho0;
        if (c0(0) >= lo_s[0] - tol && c0(0) <= hi_s[0] + tol) {
          rho_n = c0(0);
          for (int a = 0; a < D; ++a) grad_n[a] = c0(a + 1) * inv_h;
        }
        for (int a = 0; a < D; ++a) u_n[a] = std::clamp(Ai.row(0).dot(F.col(a + 1)), lo_s[a + 1], hi_s[a + 1]);
      }
    }
  }
  return {rho_n, u_n, grad_n, count};
}

template <int D>
void Solver<D>::ghost_pass_tank(const std::uint32_t* qs, std::size_t nq) {
  const double c2 = p_.c0 * p_.c0;
  // Each active ghost from its own node's list: the same bits for any thread count, and for any
  // split of the active ghosts into parts (qs: positions in ghost_active_; null: all of them).
#pragma omp parallel for schedule(runtime)  // static unless OMP_SCHEDULE says otherwise (run_case)
  for (std::size_t k = 0; k < nq; ++k) {
    const std::size_t q = qs ? qs[k] : k;
    const std::uint32_t g = ghost_active_[q];
    const GhostNode<D>& gn = ghosts_[static_cast<std::size_t>(ghost_ref_[g])];
    const NodeFit<D> fit = node_fit(q, g, gn);
    const int count = fit.count;
    const double rho_n = fit.rho;
    const std::array<double, D>& u_n = fit.u;
    const std::array<double, D>& grad_n = fit.grad;
    // Pressure: the node's value plus the hydrostatic increment to the ghost (Marrone 2011),
    // i.e. ∂p/∂n = ρ g·n at the wall.
    double dp = 0;
    for (int a = 0; a < D; ++a) dp += p_.gravity[a] * (x_[a][g] - gn.node[a]);
    // No tension at a wall: a ghost never pulls fluid toward it. A splash or a thin film on the
    // wall has p < 0 at its node; mirrored into the ghost, that suction drew film particles
    // through the wall and drove them faster than c0 (measured: the 3D dam break's run-up).
    const double p_g = count > 0 ? std::max(0.0, terms::pressure_from_density(rho_n, p_.rho0, c2) + rho_n * dp) : 0.0;
    pres_[g] = p_g;
    rho_[g] = terms::density_from_pressure(p_g, p_.rho0, c2);
    // Ghosts sit on the wall lattice: V = dx^D.
    mass_[g] = rho_[g] * p_.volume;
    for (int a = 0; a < D; ++a) {
      grad_[a][g] = grad_n[a];
      const bool flip = p_.no_slip || ((gn.mirror >> a) & 1u);
      u_[a][g] = flip ? -u_n[a] : u_n[a];
    }
  }
}

template <int D>
void Solver<D>::keep_inside_walls() {
  // Ghost walls repel only through pressure; a particle that still crosses a wall surface is
  // mirrored back (and counted, so a run can show that it never happened).
  // Elementwise, threaded.
  const std::uint32_t* FI = fluid_idx_.data();
  const std::size_t nf = fluid_idx_.size();
  std::uint64_t reflections = 0;
#pragma omp parallel for schedule(static) reduction(+ : reflections)
  for (std::size_t q = 0; q < nf; ++q) {
    const std::uint32_t i = FI[q];
    for (int a = 0; a < D; ++a) {
      double& xa = x_[a][i];
      if (xa < tank_.min[a]) {
        xa = 2 * tank_.min[a] - xa;
        u_[a][i] = std::abs(u_[a][i]);
        ++reflections;
      } else if (xa > tank_.max[a] && !(open_top_ && a == vertical_axis)) {
        xa = 2 * tank_.max[a] - xa;
        u_[a][i] = -std::abs(u_[a][i]);
        ++reflections;
      }
    }
  }
  wall_reflections_ += reflections;
}

template <int D>
void Solver<D>::contact_forces(double& max_a2) {
  // The ghosts hold the fluid's first row half a spacing off a wall through pressure. Where that
  // pressure is near zero (a free-surface film or a jet's tip running into a wall) or where the
  // flow turns round a convex corner, a particle could still reach the wall and cross it. The
  // contact layer stops it first: a push along the wall's normal (the direction from the nearest
  // boundary point) within p_.contact of the boundary, which no particle of a regular flow comes
  // near, so a case where nothing comes that close runs bit for bit as without it.
  const double d0 = p_.contact, c0 = p_.c0, dx = p_.dx;
  const std::uint32_t* FI = fluid_idx_.data();
  const std::size_t nf = fluid_idx_.size();
  auto add = [&](std::size_t q, const double* push) {
    double a2 = 0;
    for (int a = 0; a < D; ++a) {
      acc_[a][q] += push[a];
      a2 += acc_[a][q] * acc_[a][q];
    }
    return a2;
  };
  double worst = max_a2;
  std::uint64_t hits = 0;
  // The tank's walls (the top only when closed), for the fluid that was near one at the build
  // (contact_q_): elementwise, threaded.
  const std::uint32_t* CQ = contact_q_.data();
  const std::size_t nc = contact_q_.size();
#pragma omp parallel for schedule(static) reduction(max : worst) reduction(+ : hits)
  for (std::size_t k = 0; k < nc; ++k) {
    const std::size_t q = CQ[k];
    const std::uint32_t i = FI[q];
    double push[D] = {};
    bool hit = false;
    for (int a = 0; a < D; ++a) {
      const double lo = terms::contact_push(x_[a][i] - tank_.min[a], u_[a][i], d0, c0, dx);
      const double hi =
          open_top_ && a == vertical_axis ? 0.0 : terms::contact_push(tank_.max[a] - x_[a][i], -u_[a][i], d0, c0, dx);
      push[a] = lo - hi;
      hit = hit || lo > 0 || hi > 0;
    }
    if (!hit) continue;
    ++hits;
    worst = std::max(worst, add(q, push));
  }
  // The solids, at their place at this stage: the nearest point of each one's boundary (the
  // particle is outside; one inside is keep_outside_solids' business), and the reaction on the
  // solid, -m a at that point, summed exactly (any order, the same bits).
  for (std::size_t s = 0; s < solids_.size(); ++s) {
    const io::SolidSpec& sp = solids_[s];
    const geom::Placement pl(solid_ref0_[s], kin_[s].d, kin_[s].theta);
    io::Box b = geom::placed_bounds(sp, D, pl);
    for (int a = 0; a < D; ++a) {
      b.min[a] -= d0;
      b.max[a] += d0;
    }
    const std::array<double, 3>& ref = stage_ref_[s];
    for (std::size_t q = 0; q < nf; ++q) {
      if (!near_solid_q_[q]) continue;  // no solid ghost within its list's reach since the build
      const std::uint32_t i = FI[q];
      double p[D], r[D], c[D] = {};
      bool near = true;
      for (int a = 0; a < D; ++a) {
        p[a] = x_[a][i];
        near = near && p[a] > b.min[a] && p[a] < b.max[a];
      }
      if (!near) continue;
      pl.inverse_point(p, r, D);
      if (geom::inside_solid(sp, D, r, geom::V3{0, 0, 0})) continue;
      const double d = std::sqrt(geom::nearest_boundary_point(sp, D, r, c));
      if (!(d > 0 && d < d0)) continue;
      double n_rest[D], n[D], cw[D], push[D];
      for (int a = 0; a < D; ++a) n_rest[a] = (r[a] - c[a]) / d;
      pl.direction(n_rest, n, D);
      pl.point(c, cw, D);
      // the particle's velocity relative to the wall at that point, along the normal
      double arm[D], uw[D], un = 0;
      for (int a = 0; a < D; ++a) arm[a] = cw[a] - ref[a];
      solids::point_velocity(kin_[s], arm, uw, D);
      for (int a = 0; a < D; ++a) un += (u_[a][i] - uw[a]) * n[a];
      const double k = terms::contact_push(d, un, d0, c0, dx);
      if (k == 0) continue;
      for (int a = 0; a < D; ++a) {
        push[a] = k * n[a];
        force_[s * D + static_cast<std::size_t>(a)].add(-mass_[i] * push[a]);
      }
      torque_[s].add(-mass_[i] * (arm[0] * push[1] - arm[1] * push[0]));
      ++hits;
      worst = std::max(worst, add(q, push));
    }
  }
  max_a2 = worst;
  contact_pushes_ += hits;
}

template <int D>
double Solver<D>::halo_width() const {
  // Per axis, with rv the Verlet radius (the support plus the skin the fluid may move within a
  // step), for the interpolation of the ghosts, whose MLS needs the fluid within rv of the node:
  // - an owned ghost: with the subdomain edge inside the wall, its node lies up to
  //   2 (layers - 1/2) dx outside the box (a ghost at depth d has its node at 2d from it);
  // - a halo ghost that owned fluid can reach (every rank interpolates those itself): it lies
  //   within rv of the box, and its node no further out (a node is mirrored towards the fluid,
  //   never away from a box that holds fluid), so the node's fluid lies within 2 rv.
  // Either covers the Verlet radius that pairs need.
  const double rv = verlet_radius();
  const double tank = std::max(2.0 * (wall_layers_ - 0.5) * p_.dx + rv, 2.0 * rv);
  // A solid ghost's node lies up to 2 (layers - 1/2) dx from it in any direction (not always
  // towards the fluid that reaches the ghost: a plate's other side), so a halo ghost within rv of
  // the box has its node's fluid within 2 rv + 2 (layers - 1/2) dx.
  if (!solids_.empty()) return std::max(tank, 2.0 * rv + 2.0 * (wall_layers_ - 0.5) * p_.dx);
  return tank;
}

template <int D>
double Solver<D>::halo_width_of(std::size_t i) const {
  // Every particle a neighbour's fluid can pair with lies within the Verlet radius of its box.
  // The wider halo serves only the MLS of the neighbour's ghosts (its own and its halo copies),
  // whose nodes lie within (layers - 1/2) dx of a wall: only fluid within that plus the Verlet
  // radius of a wall needs it.
  const double rv = verlet_radius();
  if (ghost_ref_[i] >= 0) return rv;
  double pos[D];
  for (int a = 0; a < D; ++a) pos[a] = x_[a][i];
  const double reach = (wall_layers_ - 0.5) * p_.dx + rv;
  for (int a = 0; a < D; ++a) {
    if (pos[a] - tank_.min[a] < reach) return halo_width();
    if (tank_.max[a] - pos[a] < reach && !(open_top_ && a == vertical_axis)) return halo_width();
  }
  if (!solids_.empty() && near_solid(pos)) return halo_width();
  return rv;
}

template void Solver<2>::select_active_ghosts();
template void Solver<2>::ghost_pass();
template void Solver<2>::ghost_pass_tank(const std::uint32_t*, std::size_t);
template NodeFit<2> Solver<2>::node_fit(std::size_t, std::uint32_t, const GhostNode<2>&) const;
template void Solver<2>::keep_inside_walls();
template void Solver<2>::contact_forces(double&);
template double Solver<2>::halo_width() const;
template double Solver<2>::halo_width_of(std::size_t) const;
template void Solver<3>::select_active_ghosts();
template void Solver<3>::ghost_pass();
template void Solver<3>::ghost_pass_tank(const std::uint32_t*, std::size_t);
template NodeFit<3> Solver<3>::node_fit(std::size_t, std::uint32_t, const GhostNode<3>&) const;
template void Solver<3>::keep_inside_walls();
template void Solver<3>::contact_forces(double&);
template double Solver<3>::halo_width() const;
template double Solver<3>::halo_width_of(std::size_t) const;

}  // namespace sph
