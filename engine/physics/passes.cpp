// The pair passes of the rates, in gather form (each owned fluid particle over its own list,
// threaded, W pairs at a time, physics/lanes.hpp): the renormalised density gradient and the
// force pass (with the fluid's force on each solid); compute_rates runs them with the halo
// refreshes between. Each pair term is a pure function of pair_terms.hpp.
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
void Solver<D>::density_gradient_pass() {
  compute_volumes();
  density_gradient_gather(nullptr, fluid_idx_.size());
}

namespace {

template <int D>
double min_eigenvalue(const Eigen::Matrix<double, D, D>& B) {
  // λ only ever meets the thresholds of solver_internal.hpp (isolated 0.2, surface 0.75): where
  // Gershgorin's bound min_a (B_aa - Σ_b≠a |B_ab|) already clears the surface threshold, as it
  // does for the bulk, the bound is kept instead of λ, and every decision comes out the same, bit
  // for bit; elsewhere the closed form (in 3D Eigen's computeDirect: the iterative solver cost 8 %
  // of a 3D step, this one 7 %; in 2D the square root, which is off the bulk's path as well).
  double bound = std::numeric_limits<double>::infinity();
  for (int a = 0; a < D; ++a) {
    double off = 0;
    for (int b = 0; b < D; ++b)
      if (b != a) off += std::abs(B(a, b));
    bound = std::min(bound, B(a, a) - off);
  }
  if (bound >= surface_lambda) return bound;
  if constexpr (D == 2) {
    const double tr = B(0, 0) + B(1, 1);
    const double diff = B(0, 0) - B(1, 1);
    return 0.5 * tr - std::sqrt(0.25 * diff * diff + B(0, 1) * B(0, 1));
  } else {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, D, D>> es;
    es.computeDirect(B, Eigen::EigenvaluesOnly);
    return es.eigenvalues()(0);
  }
}

// λ_i, L_i <∇ρ>_i and the surface normal's direction (-L_i Γ_i) of one fluid particle from its
// sums: B (upper triangle), G = Σ(ρj-ρi)∇W V and Γ = Σ∇W V, particle-major as the passes
// accumulate them.
template <int D>
void finish_gradient(const double* ai, double& lambda, double* grad, double* normal) {
  using Mat = Eigen::Matrix<double, D, D>;
  constexpr int NB = D * (D + 1) / 2;
  Mat Bm;
  int c = 0;
  for (int a = 0; a < D; ++a)
    for (int b = a; b < D; ++b, ++c) Bm(a, b) = Bm(b, a) = ai[c];
  const double lam = min_eigenvalue<D>(Bm);
  lambda = lam;
  // L_i = B_i^{-1} (seed eq. 6). For a splash particle (λ below the isolated threshold) B is
  // nearly singular and its inverse would amplify the gradient up to 1/λ: such a particle's
  // δ-SPH term would then drive its density away (measured: a jet particle on the ceiling
  // reaching the speed of sound). It uses the plain (unrenormalised) gradient instead.
  Mat L = lam >= isolated_lambda ? Mat(Bm.inverse()) : Mat::Identity();
  Eigen::Matrix<double, D, 1> Gv, Nv;
  for (int a = 0; a < D; ++a) {
    Gv(a) = ai[NB + a];
    Nv(a) = ai[NB + D + a];
  }
  const Eigen::Matrix<double, D, 1> g = L * Gv;
  // The normal's direction, not normalised: only the shifting of particles near the surface reads
  // it, and normalises it there (a square root and a division off every other particle's path).
  const Eigen::Matrix<double, D, 1> nrm = -(L * Nv);
  for (int a = 0; a < D; ++a) {
    grad[a] = g(a);
    normal[a] = nrm(a);
  }
}
}  // namespace

template <int D>
void Solver<D>::compute_volumes() {
  // V_j = m_j / ρ_j of every local particle (elementwise: the same bits whichever call computes
  // it). Before the state refresh lands, the unready particles get stale values, which no work
  // reads until update_unready_volumes.
  const std::size_t n = rho_.size();
  volume_.resize(n);
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) volume_[i] = mass_[i] / rho_[i];
}

template <int D>
void Solver<D>::update_unready_volumes() {
  // The particles whose state the refresh brings (split_for_overlap), again, after it.
  const std::uint32_t* u = unready_idx_.data();
  const std::size_t nu = unready_idx_.size();
#pragma omp parallel for schedule(static)
  for (std::size_t k = 0; k < nu; ++k) volume_[u[k]] = mass_[u[k]] / rho_[u[k]];
}

template <int D>
void Solver<D>::density_gradient_gather(const std::uint32_t* qs, std::size_t nq) {
  const Kernel<D> K = kernel_;
  constexpr int NB = D * (D + 1) / 2;
  constexpr int NA = NB + 2 * D;
  const double s2 = K.support * K.support;
  const double* Vol = volume_.data();
  std::array<const double*, D> X;
  for (int a = 0; a < D; ++a) X[a] = x_[a].data();
  const double* R = rho_.data();
  const std::uint32_t* GJ = gl_j_.data();
  const std::uint32_t* GO = gl_off_.data();
  const std::uint32_t* FI = fluid_idx_.data();
  // Each particle's own sums, over its list W pairs at a time (physics/lanes.hpp: 4 in 2D, 8 in
  // 3D with AVX-512): the same bits for any thread count, and for any split of the fluid into
  // parts (qs: positions in fluid_idx_; null: all of them).
  using L = lanes::For<D>;
  using vd = typename L::vd;
  using vm = typename L::vm;
#pragma omp parallel for schedule(runtime)  // static unless OMP_SCHEDULE says otherwise (run_case)
  for (std::size_t k = 0; k < nq; ++k) {
    const std::size_t q = qs ? qs[k] : k;
    const std::uint32_t i = FI[q];
    const lanes::KernelLanes Kq(K);  // this particle's own copy: its constants stay in registers
    vd ai[NA];
    for (int c = 0; c < NA; ++c) ai[c] = L::splat(0);
    vd xi[D];
    for (int a = 0; a < D; ++a) xi[a] = L::splat(X[a][i]);
    const vd rho_i = L::splat(R[i]);
    // One block of W pairs: jj their indices, valid the lanes that are pairs of the list.
    auto block = [&](const std::uint32_t* jj, vm valid) {
      vd r[D];  // r_ij
      const vd r2 = L::separation(xi, X, jj, r);
      const vm in = valid & (r2 < s2);
      if (!L::any(in)) return;
      const vd F = L::select(in, lanes::grad_factor(Kq, L::sqrt(r2)), L::splat(0));
      const vd V_j = L::gather(Vol, jj);
      const vd w = terms::renormalisation_weight(F, V_j);
      const vd drho = L::gather(R, jj) - rho_i;  // G_i += drho F V_j r_ij
      const vd f = F * V_j;
      int c = 0;
      for (int a = 0; a < D; ++a)
        for (int b = a; b < D; ++b, ++c) ai[c] += w * (r[a] * r[b]);
      for (int a = 0; a < D; ++a) {
        ai[NB + a] += drho * f * r[a];
        ai[NB + D + a] += f * r[a];
      }
    };
    L::for_each_block(GJ, GO[q], GO[q + 1], i, block);
    double sums[NA];
    for (int c = 0; c < NA; ++c) sums[c] = L::sum(ai[c]);
    double g[D], nrm[D];
    finish_gradient<D>(sums, lambda_[i], g, nrm);
    for (int a = 0; a < D; ++a) {
      grad_[a][i] = g[a];
      normal_[a][q] = nrm[a];
    }
  }
}

template <int D>
template <bool Delta, bool Shift, bool Solids>
void Solver<D>::force_pass(const std::uint32_t* qs, std::size_t nq, double& max_a2) {
  // Gather form: each owned fluid particle sums the terms of its pairs within the support (the
  // density-gradient pass's list of them), in its list's order, alone: any thread count gives
  // the same bits.
  const Kernel<D> K = kernel_;
  const double s2 = K.support * K.support;
  const double* Vol = volume_.data();
  const double alpha_h_c = p_.alpha * p_.h * p_.c0;
  const double eps_h2 = visc_eps * p_.h * p_.h;
  const double delta_h_c = p_.delta * p_.h * p_.c0;
  const double inv_W_dx = 1.0 / K.value(p_.dx);
  std::array<const double*, D> X, U, Gr;
  for (int a = 0; a < D; ++a) {
    X[a] = x_[a].data();
    U[a] = u_[a].data();
    Gr[a] = grad_[a].data();
  }
  const double* R = rho_.data();
  const double* P = pres_.data();
  const double* Lam = lambda_.data();
  // Accumulators: pressure term (before 1/ρ), viscous term, shifting ∇C, divergence (before ρ),
  // δ diffusion (before δ h c); the near-surface flag apart.
  constexpr int NF = 3 * D + 2;
  constexpr int AP = 0, AV = D, SH = 2 * D, DIV = 3 * D, DIF = 3 * D + 1;
  const std::uint32_t* GJ = gl_j_.data();
  const std::uint32_t* GO = gl_off_.data();
  const std::uint32_t* FI = fluid_idx_.data();
  // qs: positions in fluid_idx_ (null: all of them); max_a2 takes the largest |a|² of the part.
  // W pairs at a time (physics/lanes.hpp). The distances are computed again, as the density
  // gradient pass computed them (kept, they cost 8 bytes a pair: 1.2 kB per fluid particle in 3D);
  // a pair of the list beyond the support is masked out.
  using L = lanes::For<D>;
  using vd = typename L::vd;
  using vm = typename L::vm;
  // With solids: the fluid's force and torque on each solid, summed exactly (ExactSum: any order,
  // so any thread and rank count, gives the same bits), one set per thread, added after the loop.
  const std::int32_t* SO = Solids ? solid_of_.data() : nullptr;
  const double* M = mass_.data();
  const std::array<double, 3>* REF = stage_ref_.data();
  const std::size_t ns = solids_.size();
  std::vector<ExactSum> per_thread;
  if constexpr (Solids) per_thread.assign(static_cast<std::size_t>(omp_get_max_threads()) * ns * (D + 1), ExactSum{});
  double max_acc = max_a2;
#pragma omp parallel for schedule(runtime) reduction(max : max_acc)  // see run_case
  for (std::size_t k = 0; k < nq; ++k) {
    const std::size_t q = qs ? qs[k] : k;
    const std::uint32_t i = FI[q];
    ExactSum* mine = Solids ? per_thread.data() + static_cast<std::size_t>(omp_get_thread_num()) * ns * (D + 1) : nullptr;
    const lanes::KernelLanes Kq(K);  // as in the gradient pass
    vd ai[NF];
    for (int c = 0; c < NF; ++c) ai[c] = L::splat(0);
    vm near{};
    vd xi[D], ui[D], gi[D];
    for (int a = 0; a < D; ++a) {
      xi[a] = L::splat(X[a][i]);
      ui[a] = L::splat(U[a][i]);
      gi[a] = L::splat(Gr[a][i]);
    }
    const vd rho_i = L::splat(R[i]), p_i = L::splat(P[i]);
    auto block = [&](const std::uint32_t* jj, vm valid) {
      vd r[D];  // r_ij
      const vd r2 = L::separation(xi, X, jj, r);
      const vm in = valid & (r2 < s2);
      if (!L::any(in)) return;
      const vd rr = L::sqrt(r2);
      const vd F = L::select(in, lanes::grad_factor(Kq, rr), L::splat(0));
      const vd V_j = L::gather(Vol, jj);
      vd ur = L::splat(0);  // u_ij · r_ij
      for (int a = 0; a < D; ++a) ur += (ui[a] - L::gather(U[a], jj)) * r[a];
      const vd cp = terms::pressure(p_i, L::gather(P, jj), F, V_j);
      const vd cv = terms::viscosity(alpha_h_c, ur, r2, eps_h2, F, V_j);
      ai[DIV] += terms::divergence(ur, F, V_j);
      if constexpr (Delta) {
        vd gr = L::splat(0);
        for (int a = 0; a < D; ++a) gr += (gi[a] + L::gather(Gr[a], jj)) * r[a];
        ai[DIF] += terms::density_diffusion(rho_i, L::gather(R, jj), gr, F, V_j);
      }
      vd cs = L::splat(0);
      if constexpr (Shift) {
        const vd Wv = lanes::value(Kq, rr);
        cs = terms::shifting(Wv, inv_W_dx, F, V_j);
        near |= in & (L::gather(Lam, jj) < surface_lambda);
      }
      for (int a = 0; a < D; ++a) {
        ai[AP + a] += cp * r[a];
        ai[AV + a] += cv * r[a];
        if constexpr (Shift) ai[SH + a] += cs * r[a];
      }
      if constexpr (Solids) {
        if (!near_solid_q_[q]) return;
        // A pair with a solid's ghost j: the solid feels minus the pressure and viscous force of
        // the pair on i, m_i (cp / ρ_i + cv) r_ij (Newton's third law), and its torque about the
        // solid's reference point at the stage, the force applied at the ghost (z component). Only
        // the owner of i sums the pair, so each counts once over the ranks.
        for (int l = 0; l < L::W; ++l) {
          if (!in[l] || SO[jj[l]] < 0) continue;
          const double c = -(Vol[i] * cp[l] + M[i] * cv[l]);
          const auto so = static_cast<std::size_t>(SO[jj[l]]);
          ExactSum* f = mine + so * (D + 1);
          for (int a = 0; a < D; ++a) f[a].add(c * r[a][l]);
          f[D].add((X[0][jj[l]] - REF[so][0]) * (c * r[1][l]) - (X[1][jj[l]] - REF[so][1]) * (c * r[0][l]));
        }
      }
    };
    L::for_each_block(GJ, GO[q], GO[q + 1], i, block);
    double a2 = 0;
    for (int a = 0; a < D; ++a) {
      const double acc = L::sum(ai[AP + a]) / R[i] + L::sum(ai[AV + a]) + p_.gravity[a];
      acc_[a][q] = acc;
      a2 += acc * acc;
      if constexpr (Shift) shift_[a][q] = L::sum(ai[SH + a]);
    }
    if constexpr (Shift) near_surface_[q] = L::any(near);
    max_acc = std::max(max_acc, a2);
    drho_[q] = R[i] * L::sum(ai[DIV]) + (Delta ? delta_h_c * L::sum(ai[DIF]) : 0.0);
  }
  max_a2 = max_acc;
  if constexpr (Solids)
    for (std::size_t t = 0; t * ns * (D + 1) < per_thread.size(); ++t)
      for (std::size_t so = 0; so < ns; ++so) {
        const ExactSum* f = per_thread.data() + (t * ns + so) * (D + 1);
        for (int a = 0; a < D; ++a) force_[so * D + static_cast<std::size_t>(a)].add(f[a]);
        torque_[so].add(f[D]);
      }
}

template <int D>
void Solver<D>::compute_rates(bool with_shifting) {
  const bool delta = p_.delta > 0;
  if (!solids_.empty()) {
    // With solids, the same passes in blocking order: the state refresh, every ghost (the tank's
    // and the solids', ghost_pass_solids), the gradients, the gradient refresh, the forces with
    // the fluid's force on each solid.
    if (state_in_flight_) end_refresh();
    state_in_flight_ = false;
    ghost_pass_solids();
    compute_volumes();
    density_gradient_gather(nullptr, fluid_idx_.size());
    refresh(group_gradient);
    force_.assign(solids_.size() * D, ExactSum{});
    torque_.assign(solids_.size(), ExactSum{});
    double max_a2 = 0;
    const std::size_t nf = fluid_idx_.size();
    if (delta && with_shifting) force_pass<true, true, true>(nullptr, nf, max_a2);
    else if (delta) force_pass<true, false, true>(nullptr, nf, max_a2);
    else if (with_shifting) force_pass<false, true, true>(nullptr, nf, max_a2);
    else force_pass<false, false, true>(nullptr, nf, max_a2);
    if (p_.contact > 0) contact_forces(max_a2);
    max_acc_ = std::sqrt(max_a2);
    return;
  }
  // Gather form, with the halo refreshes behind the work that reads no halo data (issue 15; the
  // parts are fixed at each list build, split_for_overlap). A state refresh may be in flight
  // (step() began it): first the ghosts, volumes and density gradients that read only owned
  // state, then the wait, then the rest. The gradient refresh: the force terms of the fluid whose
  // lists hold no halo fluid, the wait, then the rest. Each particle's sums are its own, in its
  // list's order, so the split changes no bit.
  const std::uint32_t* GF = ghost_first_q_.data();
  const std::uint32_t* GL = ghost_last_q_.data();
  if (!begun_) {  // unless begin_next_step did it
    ghost_pass_tank(GF, ghost_first_q_.size());
    compute_volumes();
    density_gradient_gather(state_first_q_.data(), state_first_q_.size());
  }
  begun_ = false;
  if (state_in_flight_) end_refresh();
  state_in_flight_ = false;
  ghost_pass_tank(GL, ghost_last_q_.size());
  update_unready_volumes();
  density_gradient_gather(state_last_q_.data(), state_last_q_.size());
  begin_refresh(group_gradient);
  double max_a2 = 0;
  auto part = [&](const std::vector<std::uint32_t>& qs) {
    if (delta && with_shifting) force_pass<true, true, false>(qs.data(), qs.size(), max_a2);
    else if (delta) force_pass<true, false, false>(qs.data(), qs.size(), max_a2);
    else if (with_shifting) force_pass<false, true, false>(qs.data(), qs.size(), max_a2);
    else force_pass<false, false, false>(qs.data(), qs.size(), max_a2);
  };
  part(grad_first_q_);
  end_refresh();
  part(grad_last_q_);
  if (p_.contact > 0) contact_forces(max_a2);
  max_acc_ = std::sqrt(max_a2);
}

template <int D>
void Solver<D>::split_for_overlap() {
  // Which work reads halo data, once per list build (the lists, the halo and the active ghosts are
  // fixed until the next one). ready[j]: j's state is final before the state refresh lands
  // (owned fluid; a ghost that is inactive or whose node list holds owned fluid only).
  const std::size_t n = key_.size();
  auto halo_fluid = [&](std::uint32_t j) { return !owned_[j] && ghost_ref_[j] < 0; };
  std::vector<std::uint8_t> ready(n);
  for (std::size_t i = 0; i < n; ++i) ready[i] = ghost_ref_[i] >= 0 || owned_[i];
  ghost_first_q_.clear();
  ghost_last_q_.clear();
  for (std::size_t q = 0; q + 1 < gnode_off_.size(); ++q) {
    bool clean = true;
    for (std::uint32_t m = gnode_off_[q]; m < gnode_off_[q + 1]; ++m) clean &= !halo_fluid(gnode_j_[m]);
    (clean ? ghost_first_q_ : ghost_last_q_).push_back(static_cast<std::uint32_t>(q));
    if (!clean) ready[ghost_active_[q]] = 0;
  }
  state_first_q_.clear();
  state_last_q_.clear();
  grad_first_q_.clear();
  grad_last_q_.clear();
  // A particle goes first when no particle in its stencil rows is unready (state) or halo fluid
  // (gradients): a superset of its list, so the test is conservative, and each row costs two
  // differences of running counts over the storage instead of a look at each list entry.
  std::vector<std::uint32_t> unready(n + 1, 0), halo(n + 1, 0);
  unready_idx_.clear();
  for (std::size_t j = 0; j < n; ++j) {
    if (!ready[j]) unready_idx_.push_back(static_cast<std::uint32_t>(j));
    unready[j + 1] = unready[j] + (ready[j] ? 0u : 1u);
    halo[j + 1] = halo[j] + (halo_fluid(static_cast<std::uint32_t>(j)) ? 1u : 0u);
  }
  // Each particle's two verdicts (bit 0: state first, bit 1: gradients first), threaded; then
  // the parts in storage order.
  const std::size_t nf = fluid_idx_.size();
  std::vector<std::uint8_t> first(nf);
#pragma omp parallel for schedule(static)
  for (std::size_t q = 0; q < nf; ++q) {
    std::uint32_t bad_state = 0, bad_grad = 0;
    for_each_neighbour_range(cells_.cell[fluid_idx_[q]], [&](std::uint32_t b, std::uint32_t e) {
      bad_state += unready[e] - unready[b];
      bad_grad += halo[e] - halo[b];
    });
    first[q] = static_cast<std::uint8_t>((bad_state == 0 ? 1 : 0) | (bad_grad == 0 ? 2 : 0));
  }
  for (std::size_t q = 0; q < nf; ++q) {
    ((first[q] & 1) ? state_first_q_ : state_last_q_).push_back(static_cast<std::uint32_t>(q));
    ((first[q] & 2) ? grad_first_q_ : grad_last_q_).push_back(static_cast<std::uint32_t>(q));
  }
}

template void Solver<2>::density_gradient_pass();
template void Solver<2>::density_gradient_gather(const std::uint32_t*, std::size_t);
template void Solver<2>::compute_volumes();
template void Solver<2>::update_unready_volumes();
template void Solver<2>::split_for_overlap();
template void Solver<2>::compute_rates(bool);
template void Solver<3>::density_gradient_pass();
template void Solver<3>::density_gradient_gather(const std::uint32_t*, std::size_t);
template void Solver<3>::compute_volumes();
template void Solver<3>::update_unready_volumes();
template void Solver<3>::split_for_overlap();
template void Solver<3>::compute_rates(bool);

}  // namespace sph
