// Dynamic load balancing by moving subdomain boundaries (seed §4.2, eqs. 15-16). Pure geometry
// and arithmetic on the loads of every rank; no MPI and no particles. Every rank calls it with the
// same (allgathered) loads, so every rank computes the same new boundaries.
#pragma once

#include <algorithm>
#include <array>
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
  double step = 0;        // one particle spacing: the move when no particle crossed the boundary
  double min_width = 0;   // no subdomain shrinks below this (the halo width)
  double tolerance = 0.1; // e_d: a boundary moves only when the local imbalance E_i exceeds it
  bool sum_columns = true;  // column load: sum of its subdomains (particles) or their maximum (time)
};

// The seed's reference distances (§4.2, Fig. 3): per rank and per face of its box, how far past
// that face the furthest particle that left through it went since the last check (0: none).
// Face index 2 a + side, side 0 = the low face along axis a, 1 = the high face.
template <int D>
using Crossings = std::vector<std::array<double, 2 * D>>;

// Moves boundary b of `bounds` (between cells b-1 and b) towards the more loaded side.
// Local imbalance E_i = |L_a - L_b| / ((L_a + L_b) / 2) (seed eq. 16). The move is the reference
// distance: d_b, the furthest particle that crossed from a into b, when the boundary moves into b
// (L_a < L_b); d_a, the furthest that crossed into a, when it moves into a; one particle spacing
// when none crossed.
inline bool move_boundary(std::vector<double>& bounds, std::size_t b, double la, double lb, double da, double db,
                          const MoveRules& r) {
  const double avg = 0.5 * (la + lb);
  if (avg <= 0 || std::abs(la - lb) / avg <= r.tolerance) return false;
  const double target = la < lb ? bounds[b] + (db > 0 ? db : r.step) : bounds[b] - (da > 0 ? da : r.step);
  const double lo = bounds[b - 1] + r.min_width, hi = bounds[b + 1] - r.min_width;
  const double v = std::clamp(target, lo, hi);
  if (!(v > lo - 1e-15 && v < hi + 1e-15) || v == bounds[b]) return false;
  bounds[b] = v;
  return true;
}

// The boundaries that cut a load profile into `parts` of equal load: hist[b] is the load in
// [lo + b w, lo + (b + 1) w). Boundary k goes to the bin edge where the running load first reaches
// k / parts of the total, or to the edge before it where that is nearer; then each part is made at
// least min_width wide (left to right, then right to left). Returns all parts + 1 boundaries (lo
// first, hi last), or an empty vector when there is no load or parts of min_width do not fit in
// [lo, hi] (then nothing should move).
inline std::vector<double> cut_profile(const std::vector<long>& hist, double lo, double hi, double w, int parts,
                                       double min_width) {
  if (parts < 1 || !(hi > lo) || parts * min_width > hi - lo) return {};
  long total = 0;
  for (const long v : hist) total += v;
  if (total <= 0) return {};
  std::vector<double> b(static_cast<std::size_t>(parts + 1));
  b.front() = lo;
  b.back() = hi;
  long run = 0;
  std::size_t bin = 0;
  for (int k = 1; k < parts; ++k) {
    // the first bin edge with parts * load(below it) >= k * total, in loads times parts (exact)
    const double target = static_cast<double>(k) * static_cast<double>(total);
    while (bin < hist.size() && static_cast<double>(run) * parts < target) run += hist[bin++];
    std::size_t edge = bin;
    if (bin > 0 && target - static_cast<double>(run - hist[bin - 1]) * parts < static_cast<double>(run) * parts - target)
      edge = bin - 1;
    b[static_cast<std::size_t>(k)] = std::min(hi, lo + static_cast<double>(edge) * w);
  }
  for (int k = 1; k < parts; ++k)
    b[static_cast<std::size_t>(k)] = std::max(b[static_cast<std::size_t>(k)], b[static_cast<std::size_t>(k - 1)] + min_width);
  for (int k = parts - 1; k >= 1; --k)
    b[static_cast<std::size_t>(k)] = std::min(b[static_cast<std::size_t>(k)], b[static_cast<std::size_t>(k + 1)] - min_width);
  return b;
}

// The bin of coordinate v in a profile of `bins` bins of width w from lo (clamped to the ends).
inline std::size_t profile_bin(double v, double lo, double w, std::size_t bins) {
  const double f = std::floor((v - lo) / w);
  if (!(f > 0)) return 0;
  return std::min(bins - 1, static_cast<std::size_t>(f));
}

// One balancing pass (seed §4.2): x boundaries between column sets first (column loads), then
// the y boundaries within each column, then in 3D the z boundaries within each (k, m) stack
// (balancing along the third axis, the seed's future work). `crossed` may be empty (no particle
// crossed: every move is one spacing). Returns whether any boundary moved.
template <int D>
bool rebalance(comm::Decomposition<D>& dec, const std::vector<double>& load, const MoveRules& r,
               const Crossings<D>& crossed = {}) {
  const auto grid = dec.grid();
  auto at = [&](int rank) { return load[static_cast<std::size_t>(rank)]; };
  auto cross = [&](int rank, int face) {
    return crossed.empty() ? 0.0 : crossed[static_cast<std::size_t>(rank)][static_cast<std::size_t>(face)];
  };
  auto combine = [&](double acc, double v) { return r.sum_columns ? acc + v : std::max(acc, v); };
  bool moved = false;

  // Level 1: column sets A and B share x boundaries.
  const int nk = grid[0];
  std::vector<double> column(static_cast<std::size_t>(nk), 0.0), lo_out(column), hi_out(column);
  for (int rank = 0; rank < dec.size(); ++rank) {
    const auto k = static_cast<std::size_t>(dec.coords_of(rank)[0]);
    column[k] = combine(column[k], at(rank));
    lo_out[k] = std::max(lo_out[k], cross(rank, 0));
    hi_out[k] = std::max(hi_out[k], cross(rank, 1));
  }
  auto& xb = dec.x_bounds();
  for (std::size_t k = 1; k < static_cast<std::size_t>(nk); ++k)
    moved |= move_boundary(xb, k, column[k - 1], column[k], lo_out[k], hi_out[k - 1], r);

  // Level 2: y boundaries within each column; in 3D a (k, m) stack's load combines its z subdomains.
  const int nz = D == 3 ? grid[D - 1] : 1;
  for (int k = 0; k < nk; ++k) {
    auto& yb = dec.y_bounds(k);
    for (int m = 1; m < grid[1]; ++m) {
      std::array<int, D> ca{}, cb{};
      ca[0] = cb[0] = k;
      ca[1] = m - 1;
      cb[1] = m;
      double la = 0, lb = 0, da = 0, db = 0;
      for (int n = 0; n < nz; ++n) {
        if constexpr (D == 3) ca[2] = cb[2] = n;
        const int ra = dec.rank_of(ca), rb = dec.rank_of(cb);
        la = combine(la, at(ra));
        lb = combine(lb, at(rb));
        da = std::max(da, cross(rb, 2));
        db = std::max(db, cross(ra, 3));
      }
      moved |= move_boundary(yb, static_cast<std::size_t>(m), la, lb, da, db, r);
    }
  }

  // Level 3 (3D): z boundaries within each (k, m) stack, between single subdomains.
  if constexpr (D == 3) {
    for (int k = 0; k < nk; ++k)
      for (int m = 0; m < grid[1]; ++m) {
        auto& zb = dec.z_bounds(k * grid[1] + m);
        for (int n = 1; n < grid[2]; ++n) {
          const int ra = dec.rank_of({k, m, n - 1}), rb = dec.rank_of({k, m, n});
          moved |= move_boundary(zb, static_cast<std::size_t>(n), at(ra), at(rb), cross(rb, 4), cross(ra, 5), r);
        }
      }
  }
  return moved;
}

}  // namespace sph::balance
