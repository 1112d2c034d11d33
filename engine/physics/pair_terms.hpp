// The SPH pair terms of the seed paper's §2, each a small pure function of one pair (i, j).
// Conventions: r_ij = r_i - r_j, u_ij = u_i - u_j, F = (dW/dr)/r so that ∇_i W_ij = F r_ij,
// V_j = m_j / rho_j. Each function returns the scalar that multiplies r_ij (vector terms) or the
// scalar increment (scalar terms); loops own iteration, these own the formulae. T is double, or
// W pairs at once (lanes::Lanes<W>::vd, physics/lanes.hpp): one definition of each formula for both.
#pragma once

#include <algorithm>

namespace sph::terms {

// Pressure gradient, seed eq. (2): -(1/rho_i) Σ (p_j + p_i) ∇_i W_ij V_j.
// Returns the coefficient of r_ij before the 1/rho_i factor, applied once per particle.
template <class T>
inline T pressure(T p_i, T p_j, T F, T V_j) { return -(p_i + p_j) * F * V_j; }

// Artificial viscosity, seed eq. (3): α h c Σ π_ij ∇_i W_ij V_j with
// π_ij = (u_j - u_i)·(r_j - r_i) / (|r_ij|² + ε h²) = u_ij·r_ij / (r² + ε h²).
template <class T>
inline T viscosity(double alpha_h_c, T uij_dot_rij, T r2, double eps_h2, T F, T V_j) {
  return alpha_h_c * uij_dot_rij / (r2 + eps_h2) * F * V_j;
}

// Velocity divergence of the continuity equation, seed eq. (4)/(7):
// -ρ_i Σ (u_j - u_i)·∇_i W_ij V_j = ρ_i Σ F (u_ij·r_ij) V_j. Returns the term before the ρ_i factor.
// (The seed's eq. (7) omits ρ_i; eq. (1) and Marrone et al. 2011 have it.)
template <class T>
inline T divergence(T uij_dot_rij, T F, T V_j) { return F * uij_dot_rij * V_j; }

// δ-SPH diffusive term, seed eqs. (5)-(6) (Antuono et al. 2010, Marrone et al. 2011):
// Ψ_ij·∇_i W_ij V_j with Ψ_ij = 2(ρ_j - ρ_i)(r_j - r_i)/|r_ij|² - (<∇ρ>_i^L + <∇ρ>_j^L).
// Since (r_j - r_i)·r_ij = -|r_ij|², this is F V_j [-2(ρ_j - ρ_i) - (g_i + g_j)·r_ij].
// Returns the term before the δ h c factor.
template <class T>
inline T density_diffusion(T rho_i, T rho_j, T gsum_dot_rij, T F, T V_j) {
  return F * V_j * (-2.0 * (rho_j - rho_i) - gsum_dot_rij);
}

// Renormalisation matrix, seed eq. (6): B_i = Σ (r_j - r_i) ⊗ ∇_i W_ij V_j = -Σ F V_j r_ij ⊗ r_ij,
// and L_i = B_i^{-1}. Returns the (symmetric) weight of r_ij ⊗ r_ij.
template <class T>
inline T renormalisation_weight(T F, T V_j) { return -F * V_j; }

// Particle shifting concentration gradient (Sun et al. 2017, the δ+-SPH form of Lind et al. 2012):
// Σ [1 + R (W_ij / W(Δx))^n] ∇_i W_ij V_j, with R = 0.2, n = 4 against tensile clumping.
template <class T>
inline T shifting(T W_ij, double inv_W_dx, T F, T V_j) {
  const T q = W_ij * inv_W_dx;
  const T q2 = q * q;
  return (1.0 + 0.2 * q2 * q2) * F * V_j;
}

// Linear equation of state, seed eq. (8): p = c² (ρ - ρ0).
inline double pressure_from_density(double rho, double rho0, double c2) { return c2 * (rho - rho0); }

// Wall contact (Solver::contact_forces): the acceleration off a wall of a particle at distance d
// from it, within a contact layer of depth d0: (0.1 c0²/dx)(1 − d/d0)², 0 from d0 on. Its work
// over the layer, c0² d0 / (30 dx), stops a particle that enters it at up to c0 (d0 / (15 dx))^½
// normal to the wall (0.08 c0 for d0 = 0.1 dx: four to ten times the speeds measured at the
// crossings it prevents), and its stiffness keeps ω dt below 0.5 at the acoustic dt. A stiffer
// layer (c0²/dx) stopped the same particles but put three times the hydrodynamic force into a
// plate's force at the pushes (focused_wave_2d: 498 against 161 N/m; 364 with this one).
inline double contact_accel(double d, double d0, double c0, double dx) {
  if (!(d < d0)) return 0.0;
  const double s = 1.0 - (d > 0 ? d : 0.0) / d0;
  return 0.1 * c0 * c0 / dx * s * s;
}
// The push the engine applies: contact_accel with a dashpot across the layer, max(0, (0.1 c0²/dx) s² −
// (2 c0/dx) s un), s = 1 − d/d0, un the particle's velocity relative to the wall along the normal away
// from it. The dashpot (critical for the layer's stiffness; (2 c0/dx) dt = 0.6 at the acoustic dt)
// stops a particle that runs in sooner, and takes from one that leaves: a particle that shifting or a
// slow drift puts inside the layer leaves at no more than 0.05 c0 s, not with the layer's stored
// work (up to 0.08 c0 from a push by distance alone, which threw a film running up a wall off it).
// It never pulls.
inline double contact_push(double d, double un, double d0, double c0, double dx) {
  if (!(d < d0)) return 0.0;
  const double s = 1.0 - (d > 0 ? d : 0.0) / d0;
  return std::max(0.0, 0.1 * c0 * c0 / dx * s * s - 2.0 * c0 / dx * s * un);
}
inline double density_from_pressure(double p, double rho0, double c2) { return rho0 + p / c2; }

}  // namespace sph::terms
