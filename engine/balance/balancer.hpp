// Dynamic load balancing by moving subdomain boundaries (seed §4.2, eqs. 15-16). Pure geometry
// and arithmetic on the loads of every rank; no MPI and no particles. Every rank calls it with the
// same (allgathered) loads, so every rank computes the same new boundaries.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "comm/decomposition.hpp"

namespace sph::balance {

// Imbalance tag E_max = (L_max - L_min) / L_avg (seed eq. 15).
inline double imbalance(const std::vector<double>& load) {
  if (load.empty()) return 0;
  double lo = load[0], hi = load[0], sum = 0;
  for (const double l : load) {
    lo = std::min(lo, l);
    hi = std::max(hi, l);
    sum += l;
  }
  const double avg = sum / static_cast<double>(load.size());
  return avg > 0 ? (hi - lo) / avg : 0.0;
}

struct MoveRules {
  double step = 0;        // reference distance a boundary moves per check (one particle spacing)
  double min_width = 0;   // no subdomain shrinks below this (the halo width)
  double tolerance = 0.1; // e_d: a boundary moves only when the local imbalance E_i exceeds it
  bool sum_columns = true;  // column load: sum of its subdomains (particles) or their maximum (time)
};

// Moves boundary b of `bounds` (between cells b-1 and b) towards the more loaded side.
// Local imbalance E_i = |L_a - L_b| / ((L_a + L_b) / 2) (seed eq. 16).
inline bool move_boundary(std::vector<double>& bounds, std::size_t b, double la, double lb, const MoveRules& r) {
  const double avg = 0.5 * (la + lb);
  if (avg <= 0 || std::abs(la - lb) / avg <= r.tolerance) return false;
  // L_a < L_b: the boundary moves into b (a grows); otherwise into a.
  const double target = bounds[b] + (la < lb ? r.step : -r.step);
  const double lo = bounds[b - 1] + r.min_width, hi = bounds[b + 1] - r.min_width;
  const double v = std::clamp(target, lo, hi);
  if (!(v > lo - 1e-15 && v < hi + 1e-15) || v == bounds[b]) return false;
  bounds[b] = v;
  return true;
}

// One balancing pass: x boundaries between columns first (column loads), then the y boundaries
// within each column. Returns whether any boundary moved.
template <int D>
bool rebalance(comm::Decomposition<D>& dec, const std::vector<double>& load, const MoveRules& r) {
  const auto grid = dec.grid();
  bool moved = false;
  std::vector<double> column(static_cast<std::size_t>(grid[0]), 0.0);
  for (int rank = 0; rank < dec.size(); ++rank) {
    const auto c = dec.coords_of(rank);
    auto& col = column[static_cast<std::size_t>(c[0])];
    col = r.sum_columns ? col + load[static_cast<std::size_t>(rank)] : std::max(col, load[static_cast<std::size_t>(rank)]);
  }
  auto& xb = dec.x_bounds();
  for (int k = 1; k < grid[0]; ++k)
    moved |= move_boundary(xb, static_cast<std::size_t>(k), column[static_cast<std::size_t>(k - 1)],
                           column[static_cast<std::size_t>(k)], r);
  for (int k = 0; k < grid[0]; ++k) {
    auto& yb = dec.y_bounds(k);
    for (int m = 1; m < grid[1]; ++m) {
      std::array<int, D> ca{}, cb{};
      ca[0] = cb[0] = k;
      ca[1] = m - 1;
      cb[1] = m;
      double la = 0, lb = 0;
      // In 3D a (k, m) stack's load is summed (or maxed) over its z subdomains.
      const int nz = D == 3 ? grid[D - 1] : 1;
      for (int n = 0; n < nz; ++n) {
        if constexpr (D == 3) ca[2] = cb[2] = n;
        const double a = load[static_cast<std::size_t>(dec.rank_of(ca))], b = load[static_cast<std::size_t>(dec.rank_of(cb))];
        la = r.sum_columns ? la + a : std::max(la, a);
        lb = r.sum_columns ? lb + b : std::max(lb, b);
      }
      moved |= move_boundary(yb, static_cast<std::size_t>(m), la, lb, r);
    }
  }
  return moved;
}

}  // namespace sph::balance
