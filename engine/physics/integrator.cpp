// The time integrator: one predictor-corrector step (Monaghan 1989) with the particle shifting
// of the corrector (Lind et al. 2012), the list rebuild or halo refresh that starts it, and the
// sponge, wall and solid corrections that end it.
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
double Solver<D>::step() {
  // The dt inputs and the displacement since the build, global (reduced by the caller, or here).
  std::array<double, 3> m{};
  if (global_dt_inputs_) {
    m = {(*global_dt_inputs_)[0], (*global_dt_inputs_)[1], global_displacement_};
  } else {
    const auto d = dt_inputs();
    m = {d[0], d[1], list_displacement()};
    if (comm_) comm_->max(m.data(), 3);  // one reduction for all three
  }
  const double dt = p_.dt_fixed ? *p_.dt_fixed : dt_from({m[0], m[1]});
  const bool keep = keep_lists(m, dt);
  const double base = forecast_.valid && forecast_.kept ? forecast_.d : 0.0;  // the displacement a step ago
  forecast_ = {true, keep, m[2], std::sqrt(m[0]), m[1], dt, std::max(0.0, m[2] - base)};
  if (begun_ && !keep) {  // begin_next_step's guess was wrong
    drop_next_step();
    ++early_starts_dropped_;
  }
  if (begun_) ++steps_begun_early_;
  if (keep) {
    ++list_age_;
    // The halo copies at t^n (their owners moved them last step): compute_rates waits for them
    // after the work that reads no halo state (begin_next_step may have posted them already).
    if (!begun_) begin_refresh(group_state);
    state_in_flight_ = true;
  } else {
    if (comm_) redistribute();
    sort_particles();
    ++list_builds_;  // the step loop's rebuilds; not the setup's, a restart's or the initial balance's
  }
  global_dt_inputs_.reset();
  global_displacement_ = 0;
  size_scratch(false);  // after release_scratch (an output between steps)
  const std::uint32_t* FI = fluid_idx_.data();
  const std::size_t nf = fluid_idx_.size();
  // The loops over the fluid below are elementwise (one particle each): threaded, same bits.
#pragma omp parallel for schedule(static)
  for (std::size_t q = 0; q < nf; ++q) {
    const std::uint32_t i = FI[q];
    for (int a = 0; a < D; ++a) {
      x0_[a][q] = x_[a][i];
      u0_[a][q] = u_[a][i];
    }
    rho0_[q] = rho_[i];
  }
  const double c2 = p_.c0 * p_.c0;

  // Predictor: half step with the rates at t^n.
  compute_rates(false);
  if (has_free_) advance_bodies(dt, false);  // free bodies to t^{n+1/2} (solver_solids.cpp)
  // The largest displacement, and the first particle (in storage order) that has it.
  double disp2 = 0;
  std::size_t fastest_q = 0;
#pragma omp parallel
  {
    double d2_mine = 0;
    std::size_t q_mine = 0;
#pragma omp for schedule(static) nowait
    for (std::size_t q = 0; q < nf; ++q) {
      const std::uint32_t i = FI[q];
      double d2 = 0;  // |x^{n+1/2} - x at the build|²
      for (int a = 0; a < D; ++a) {
        const double dxa = 0.5 * dt * u0_[a][q];
        x_[a][i] = x0_[a][q] + dxa;
        u_[a][i] = u0_[a][q] + 0.5 * dt * acc_[a][q];
        const double e = x_[a][i] - x_build_[a][q];
        d2 += e * e;
      }
      if (d2 > d2_mine) {
        d2_mine = d2;
        q_mine = q;
      }
      rho_[i] = rho0_[q] + 0.5 * dt * drho_[q];
      pres_[i] = terms::pressure_from_density(rho_[i], p_.rho0, c2);
    }
#pragma omp critical
    if (d2_mine > disp2 || (d2_mine == disp2 && q_mine < fastest_q)) {
      disp2 = d2_mine;
      fastest_q = q_mine;
    }
  }
  const std::uint32_t fastest = nf ? FI[fastest_q] : 0;
  // Checked on each rank's own particles, with no reduction: a particle that outran the
  // neighbour-list skin since the build (only possible in the step right after one, see
  // keep_lists) makes the step invalid, and check_stability reports it (exit 3).
  skin_violation_ = std::sqrt(disp2) > 0.5 * skin_ ? std::optional<std::uint64_t>(gid(fastest)) : std::nullopt;
  begin_refresh(group_state);  // compute_rates waits for it behind the interior work
  state_in_flight_ = true;
  if (!solids_.empty()) place_solids(t_ + 0.5 * dt, false);  // the solids at the corrector's stage

  // Corrector: rates at t^{n+1/2}; φ^{n+1} = φ^n + dt F^{n+1/2}, r^{n+1} = r^n + dt u^{n+1/2}.
  compute_rates(p_.shifting);
  if (has_free_) advance_bodies(dt, true);  // free bodies to t^{n+1}
  const double shift_coef = -shift_A * p_.h * dt;  // times |u_i|: Lind et al. 2012, Khayyer et al. 2017
  const double shift_max = 0.2 * p_.dx;
#pragma omp parallel for schedule(static)
  for (std::size_t q = 0; q < nf; ++q) {
    const std::uint32_t i = FI[q];
    for (int a = 0; a < D; ++a) {
      const double uh = u0_[a][q] + 0.5 * dt * acc_[a][q];
      x_[a][i] = x0_[a][q] + dt * uh;
      u_[a][i] = u0_[a][q] + dt * acc_[a][q];
    }
    rho_[i] = rho0_[q] + dt * drho_[q];
    pres_[i] = terms::pressure_from_density(rho_[i], p_.rho0, c2);
    if (p_.shifting) {
      // Shifting δr = -A h |u| dt ∇C (Lind et al. 2012; Khayyer, Gotoh & Shimizu 2017, with the
      // anti-clumping term of Sun et al. 2017 in ∇C). Proportional to the particle's own motion,
      // so fluid at rest is not stirred. Free-surface treatment: none for
      // isolated particles, only tangential at the free surface and within one kernel support
      // of it (where the truncated support would push particles out of the fluid), full in the bulk.
      const double lam = lambda_[i];
      if (lam < isolated_lambda) continue;
      double s[D];
      double speed2 = 0;
      for (int a = 0; a < D; ++a) speed2 += u_[a][i] * u_[a][i];
      const double coef = shift_coef * std::sqrt(speed2);
      for (int a = 0; a < D; ++a) s[a] = coef * shift_[a][q];
      if (lam < surface_lambda || near_surface_[q]) {
        // The normal's direction, -L_i Γ_i (the density-gradient pass), normalised here.
        Eigen::Matrix<double, D, 1> n;
        for (int a = 0; a < D; ++a) n(a) = normal_[a][q];
        const double nn = n.norm();
        if (nn > 0) n /= nn;
        double sn = 0;
        for (int a = 0; a < D; ++a) sn += s[a] * n(a);
        for (int a = 0; a < D; ++a) s[a] -= sn * n(a);
      }
      double s2 = 0;
      for (int a = 0; a < D; ++a) s2 += s[a] * s[a];
      const double scale = s2 > shift_max * shift_max ? shift_max / std::sqrt(s2) : 1.0;
      for (int a = 0; a < D; ++a) x_[a][i] += scale * s[a];
    }
  }
  if (sponge_.enabled) apply_sponge(dt);
  keep_inside_walls();
  t_ += dt;
  if (!solids_.empty()) {
    place_solids(t_, false);  // where the next step's migration and the outputs find them
    keep_outside_solids(dt);
  }
  ++steps_;
  return dt;
}

template <int D>
bool Solver<D>::begin_next_step() {
  if (!comm_ || !solids_.empty() || !lists_valid_ || !forecast_.valid || list_age_ >= max_list_age) return false;
  // A forecast of the next step's keep_lists from this step's inputs, which every rank holds
  // alike, so that every rank decides alike (each posts the same refresh): the displacement grows
  // by its last growth again (or dt |u|, the larger), the speed by dt |a| and 10 %, dt by 10 %. A
  // wrong guess costs the work below once, never a bit (the dam break at 0.01 m on 2 ranks:
  // 4,375 of the 4,535 steps that kept their lists were begun early, and no guess was wrong).
  const ListForecast& f = forecast_;
  const double d = (f.kept ? f.d : 0.0) + std::max(f.growth, f.dt * f.u);
  const double u = 1.1 * f.u + f.a * f.dt;
  if (d + 0.5 * 1.1 * f.dt * u >= 0.49 * skin_) return false;
  begin_refresh(group_state);
  state_in_flight_ = true;
  ghost_pass_tank(ghost_first_q_.data(), ghost_first_q_.size());
  compute_volumes();
  density_gradient_gather(state_first_q_.data(), state_first_q_.size());
  begun_ = true;
  return true;
}

template <int D>
void Solver<D>::drop_next_step() {
  if (state_in_flight_) end_refresh();
  state_in_flight_ = false;
  begun_ = false;
}

template bool Solver<2>::begin_next_step();
template bool Solver<3>::begin_next_step();
template void Solver<2>::drop_next_step();
template void Solver<3>::drop_next_step();
template double Solver<2>::step();
template double Solver<3>::step();

}  // namespace sph
