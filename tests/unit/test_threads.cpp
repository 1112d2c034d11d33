// Threads inside a rank (issue 15): the gather-form pair passes against a brute-force sum over
// every particle, and the same bits for any OpenMP thread count.
#include <gtest/gtest.h>

#include <omp.h>

#include <cmath>
#include <map>
#include <random>

#include "io/case.hpp"
#include "physics/pair_terms.hpp"
#include "physics/solver.hpp"

namespace {

sph::io::CaseConfig small_tank(int dim) {
  sph::io::CaseConfig c;
  c.dimension = dim;
  c.gravity = {0, -9.81, 0};
  c.particle_spacing = dim == 3 ? 0.04 : 0.02;
  c.tank.min = {0, 0, 0};
  c.tank.max = {0.8, 0.6, dim == 3 ? 0.24 : 0.0};
  sph::io::Box b;
  b.min = {0, 0, 0};
  b.max = {0.4, 0.4, dim == 3 ? 0.24 : 0.0};
  c.fluid_blocks = {b};
  c.sound_speed = 20;
  c.time_end = 1;
  return c;
}

// Perturbs every fluid density by up to ±1 % (a fixed seed, by global id) and sets the pressure.
template <int D>
void perturb(sph::Solver<D>& s) {
  auto& rho = s.mutable_rho();
  for (const std::uint32_t i : s.fluid_index()) {
    std::mt19937_64 g(s.gid(i) * 7919 + 13);
    rho[i] *= 1.0 + 0.02 * (std::uniform_real_distribution<double>(0, 1)(g) - 0.5);
  }
  s.update_pressure();
}

// The pressure acceleration of every fluid particle, -(1/ρ_i) Σ_j (p_i + p_j) ∇_i W_ij V_j over
// every local particle j within the support (no neighbour list), against compute_rates with
// viscosity, δ-SPH and gravity off.
template <int D>
void check_against_brute_force() {
  auto cfg = small_tank(D);
  cfg.alpha = 0;
  cfg.delta_sph = 0;
  cfg.gravity = {0, 0, 0};
  sph::Solver<D> s(cfg);
  perturb(s);
  s.compute_rates(false);
  const auto& K = s.kernel();
  const double s2 = K.support * K.support;
  std::size_t checked = 0, pairs = 0;
  for (std::size_t q = 0; q < s.fluid_index().size(); ++q) {
    const std::uint32_t i = s.fluid_index()[q];
    double acc[D] = {};
    for (std::size_t j = 0; j < s.size(); ++j) {
      if (j == i) continue;
      double r[D], r2 = 0;
      for (int a = 0; a < D; ++a) {
        r[a] = s.x()[a][i] - s.x()[a][j];
        r2 += r[a] * r[a];
      }
      if (r2 >= s2) continue;
      ++pairs;
      const double F = K.grad_factor(std::sqrt(r2));
      const double V_j = s.mass()[j] / s.rho()[j];
      const double c = sph::terms::pressure(s.pressure()[i], s.pressure()[j], F, V_j);
      for (int a = 0; a < D; ++a) acc[a] += c * r[a];
    }
    for (int a = 0; a < D; ++a) {
      const double want = acc[a] / s.rho()[i];
      EXPECT_NEAR(s.acceleration()[a][q], want, 1e-9 * (1 + std::abs(want))) << "particle " << s.gid(i) << " axis " << a;
    }
    ++checked;
  }
  EXPECT_GT(checked, 100u);
  EXPECT_GT(pairs, checked * (D == 2 ? 15u : 40u));
}

TEST(Threads, GatherPassesMatchABruteForceSum2D) { check_against_brute_force<2>(); }
TEST(Threads, GatherPassesMatchABruteForceSum3D) { check_against_brute_force<3>(); }

// A few full steps (ghosts, gradients, forces, shifting, integration, re-sorts) on 1, 2, 3 and 4
// threads: every fluid particle's state is bitwise the same.
template <int D>
void check_thread_identity() {
  using State = std::map<std::uint64_t, std::vector<double>>;
  auto run = [](int threads) {
    omp_set_num_threads(threads);
    sph::Solver<D> s(small_tank(D));
    perturb(s);
    for (int k = 0; k < 8; ++k) s.step();
    State st;
    for (std::size_t q = 0; q < s.fluid_index().size(); ++q) {
      const std::uint32_t i = s.fluid_index()[q];
      auto& v = st[s.gid(i)];
      for (int a = 0; a < D; ++a) v.push_back(s.x()[a][i]);
      for (int a = 0; a < D; ++a) v.push_back(s.u()[a][i]);
      v.push_back(s.rho()[i]);
      for (int a = 0; a < D; ++a) v.push_back(s.acceleration()[a][q]);
      v.push_back(s.density_rate()[q]);
      v.push_back(s.lambda()[i]);
    }
    return st;
  };
  const int before = omp_get_max_threads();
  const State one = run(1);
  ASSERT_GT(one.size(), 100u);
  for (int threads : {2, 3, 4}) {
    const State other = run(threads);
    ASSERT_EQ(other.size(), one.size());
    std::size_t differ = 0;
    for (const auto& [id, v] : one)
      if (other.at(id) != v) ++differ;  // exact comparison of doubles: the bits
    EXPECT_EQ(differ, 0u) << threads << " threads";
  }
  omp_set_num_threads(before);
}

TEST(Threads, AnyThreadCountGivesTheSameBits2D) { check_thread_identity<2>(); }
TEST(Threads, AnyThreadCountGivesTheSameBits3D) { check_thread_identity<3>(); }

}  // namespace
