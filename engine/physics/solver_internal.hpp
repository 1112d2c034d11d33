// Internal to the solver's translation units (solver.cpp, particle_store.cpp, neighbours.cpp,
// walls.cpp, passes.cpp, integrator.cpp): the constants they share and the stencil loops that
// the neighbour lists and the wall selection both walk. Not part of the solver's interface.
#pragma once

#include <cstdint>

#include "physics/solver.hpp"

namespace sph {

namespace {

constexpr int vertical_axis = 1;     // y is vertical in 2D and 3D
constexpr double visc_eps = 0.01;    // ε of π_ij's regularisation, in units of h²
// Stability (check_stability): |ρ/ρ0 - 1| above density_band is unstable for a particle in the
// bulk; a free-surface or splash particle (few neighbours: the tip of a jet along a wall) may
// leave that band, and is counted, until it leaves the hard band. Each test is one particle's,
// so the verdict does not depend on the decomposition.
constexpr double density_band = 0.3;
constexpr double density_hard_band = 1.0;  // ρ outside (0, 2ρ0]: unstable for any particle
constexpr double lost_fraction_limit = 0.01;
constexpr double shift_A = 2.0;      // A of the shifting diffusion D = A h |u| dt (Lind et al. 2012)
constexpr double surface_lambda = 0.75, isolated_lambda = 0.2;  // Marrone et al. 2010 thresholds

}  // namespace

template <int D>
template <class Fn>
void Solver<D>::for_each_neighbour_range(std::uint32_t cell, Fn&& fn) const {
  const std::uint32_t* start = cells_.start.data();
  for (const std::int64_t off : rows_) {
    const std::int64_t c = static_cast<std::int64_t>(cell) + off;
    fn(start[c], start[c + 3]);
  }
}

template <int D>
template <class Fn>
void Solver<D>::for_each_fluid_near(std::uint32_t cell, Fn&& fn) const {
  const std::uint32_t* start = cells_.start.data();
  const std::uint32_t* fend = fluid_end_.data();
  for (const std::int64_t off : rows_)
    for (std::int64_t c = static_cast<std::int64_t>(cell) + off, e = c + 3; c < e; ++c)
      for (std::uint32_t j = start[c]; j < fend[c]; ++j)
        if (fn(j)) return;
}

}  // namespace sph
