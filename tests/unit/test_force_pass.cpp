// The force pass (Solver::compute_rates, gather form) against independent references: a
// brute-force O(N²) sum of the pair terms over every local particle, and Newton's third law over
// a closed set of fluid pairs (a block far from the walls, no gravity).
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "physics/pair_terms.hpp"
#include "physics/solver.hpp"

namespace {

constexpr double visc_eps = 0.01;  // ε of π_ij, in units of h² (the solver's)

// A fluid block in a tank; `closed`: a small block in the middle of a large tank, with no
// gravity, whose particles pair only with each other.
sph::io::CaseConfig block_case(int dim, bool closed) {
  sph::io::CaseConfig c;
  c.dimension = dim;
  c.gravity = {0, closed ? 0.0 : -9.81, 0};
  c.particle_spacing = dim == 3 ? 0.04 : 0.02;
  c.sound_speed = 20;
  c.time_end = 0.1;
  sph::io::Box b;
  if (closed) {
    c.tank.min = {0, 0, 0};
    c.tank.max = {1.2, 1.2, dim == 3 ? 1.2 : 0.0};
    b.min = {0.4, 0.4, dim == 3 ? 0.4 : 0.0};
    b.max = {0.8, 0.8, dim == 3 ? 0.72 : 0.0};
  } else {
    c.tank.min = {0, 0, 0};
    c.tank.max = {0.6, 0.6, dim == 3 ? 0.24 : 0.0};
    b.min = {0, 0, 0};
    b.max = {0.4, 0.3, dim == 3 ? 0.24 : 0.0};
  }
  c.fluid_blocks = {b};
  return c;
}

// Random densities (±dr ρ0) and velocities (±du) on the fluid, then one evaluation of the rates.
template <int D>
void perturb_and_evaluate(sph::Solver<D>& s, double dr, double du, unsigned seed) {
  std::mt19937_64 gen(seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  auto& rho = s.mutable_rho();
  auto& u = s.mutable_u();
  for (const std::uint32_t i : s.fluid_index()) {
    rho[i] = s.params().rho0 * (1.0 + dr * unit(gen));
    for (int a = 0; a < D; ++a) u[a][i] = du * unit(gen);
  }
  s.update_pressure();
  s.compute_rates(true);
}

// Every fluid particle's acceleration and density rate against a direct sum over all local
// particles (fluid and ghosts) within the support, in another order.
template <int D>
void check_brute_force() {
  sph::Solver<D> s(block_case(D, false));
  perturb_and_evaluate(s, 0.01, 0.2, 3);
  const auto& P = s.params();
  const double support = s.kernel().support, s2 = support * support;
  const double alpha_h_c = P.alpha * P.h * P.c0, eps_h2 = visc_eps * P.h * P.h, delta_h_c = P.delta * P.h * P.c0;
  const auto& x = s.x();
  const auto& u = s.u();
  const auto& g = s.density_gradient();
  int with_ghosts = 0;
  for (std::size_t q = 0; q < s.fluid_index().size(); ++q) {
    const std::uint32_t i = s.fluid_index()[q];
    double acc[D] = {}, scale = 0, div = 0, dif = 0, dscale = 0;
    bool ghost_pair = false;
    for (std::size_t j = 0; j < s.size(); ++j) {
      if (j == i) continue;
      double r[D], r2 = 0, ur = 0, gr = 0;
      for (int a = 0; a < D; ++a) {
        r[a] = x[a][i] - x[a][j];
        r2 += r[a] * r[a];
      }
      if (r2 >= s2) continue;
      ghost_pair = ghost_pair || s.is_ghost(j);
      for (int a = 0; a < D; ++a) {
        ur += (u[a][i] - u[a][j]) * r[a];
        gr += (g[a][i] + g[a][j]) * r[a];
      }
      const double rr = std::sqrt(r2);
      const double F = s.kernel().grad_factor(rr), V_j = s.mass()[j] / s.rho()[j];
      const double cp = sph::terms::pressure(s.pressure()[i], s.pressure()[j], F, V_j) / s.rho()[i];
      const double cv = sph::terms::viscosity(alpha_h_c, ur, r2, eps_h2, F, V_j);
      for (int a = 0; a < D; ++a) {
        acc[a] += (cp + cv) * r[a];
        scale += std::abs(cp * r[a]) + std::abs(cv * r[a]);
      }
      div += sph::terms::divergence(ur, F, V_j);
      dif += sph::terms::density_diffusion(s.rho()[i], s.rho()[j], gr, F, V_j);
      dscale += std::abs(sph::terms::divergence(ur, F, V_j)) * s.rho()[i] +
                delta_h_c * std::abs(sph::terms::density_diffusion(s.rho()[i], s.rho()[j], gr, F, V_j));
    }
    with_ghosts += ghost_pair;
    for (int a = 0; a < D; ++a)
      EXPECT_NEAR(s.acceleration()[a][q], acc[a] + P.gravity[static_cast<std::size_t>(a)], 1e-12 * scale + 1e-12)
          << "particle " << s.gid(i) << " axis " << a;
    EXPECT_NEAR(s.density_rate()[q], s.rho()[i] * div + delta_h_c * dif, 1e-12 * dscale + 1e-12)
        << "particle " << s.gid(i);
  }
  EXPECT_GT(with_ghosts, 50);  // the walls took part
}

TEST(ForcePass, MatchesBruteForce2D) { check_brute_force<2>(); }
TEST(ForcePass, MatchesBruteForce3D) { check_brute_force<3>(); }

// Σ m_i a_i over a closed set of fluid pairs vanishes (to rounding) when each pair's terms are
// equal and opposite: the pressure term, m_i/ρ_i (p_i + p_j) F V_j = V_i V_j (p_i + p_j) F, always;
// the viscous term, m_i V_j π_ij F, when the volumes are equal (equal densities here: with
// unequal ones, m_i V_j ≠ m_j V_i and the seed's eq. (3) does not conserve momentum exactly).
template <int D>
void check_momentum(double dr, double du) {
  sph::Solver<D> s(block_case(D, true));
  perturb_and_evaluate(s, dr, du, 5);
  double sum[D] = {}, scale = 0;
  for (std::size_t q = 0; q < s.fluid_index().size(); ++q) {
    const std::uint32_t i = s.fluid_index()[q];
    for (std::size_t j = 0; j < s.size(); ++j) {
      if (!s.is_ghost(j)) continue;
      double r2 = 0;
      for (int a = 0; a < D; ++a) r2 += (s.x()[a][i] - s.x()[a][j]) * (s.x()[a][i] - s.x()[a][j]);
      ASSERT_GE(r2, s.kernel().support * s.kernel().support) << "a wall reaches the block";
    }
    for (int a = 0; a < D; ++a) {
      const double f = s.mass()[i] * s.acceleration()[a][q];
      sum[a] += f;
      scale += std::abs(f);
    }
  }
  ASSERT_GT(scale, 0);
  for (int a = 0; a < D; ++a) EXPECT_LT(std::abs(sum[a]), 1e-12 * scale) << "axis " << a;
}

TEST(ForcePass, ConservesMomentumPressure2D) { check_momentum<2>(0.02, 0.0); }
TEST(ForcePass, ConservesMomentumPressure3D) { check_momentum<3>(0.02, 0.0); }
TEST(ForcePass, ConservesMomentumViscosity2D) { check_momentum<2>(0.0, 0.3); }
TEST(ForcePass, ConservesMomentumViscosity3D) { check_momentum<3>(0.0, 0.3); }

}  // namespace
