// Gauges: the measurements a case asks for, computed from the particles a rank holds as partial
// results that combine exactly (integer counts, maxima, ExactSum), so the value does not depend
// on how the particles are split over ranks.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "core/exact_sum.hpp"
#include "io/case.hpp"
#include "physics/solver.hpp"

namespace sph {

// A histogram of fluid particles along one axis within a band: per-bin counts and the largest
// coordinate in each bin. The front (or the free surface) is the far edge of the run of occupied
// bins that starts at the first occupied bin, allowing gaps of up to `max_gap` empty bins, so
// isolated droplets ahead of the run are ignored.
struct EdgeHistogram {
  double origin = 0, width = 1;
  std::vector<long> count;
  std::vector<double> max_coord;

  void init(double o, double w, std::size_t bins) {
    origin = o;
    width = w;
    count.assign(bins, 0);
    max_coord.assign(bins, -std::numeric_limits<double>::infinity());
  }
  void add(double c) {
    const double f = std::floor((c - origin) / width);
    if (f < 0 || f >= static_cast<double>(count.size())) return;
    const auto b = static_cast<std::size_t>(f);
    ++count[b];
    max_coord[b] = std::max(max_coord[b], c);
  }
  // Edge coordinate (particle centre + half a spacing), or NaN when empty.
  double edge(int max_gap, double half_spacing) const {
    std::size_t b = 0;
    while (b < count.size() && count[b] == 0) ++b;
    if (b == count.size()) return std::numeric_limits<double>::quiet_NaN();
    std::size_t last = b;
    int gap = 0;
    for (++b; b < count.size(); ++b) {
      if (count[b] > 0) {
        last = b;
        gap = 0;
      } else if (++gap > max_gap) {
        break;
      }
    }
    return max_coord[last] + half_spacing;
  }
};

// Partial results of every gauge of a case, for one set of particles.
struct GaugePartials {
  std::vector<EdgeHistogram> hist;  // front and elevation gauges
  std::vector<ExactSum> num, den;   // pressure gauges (Shepard sums) and kinetic energy (num)
  std::vector<ExactSum> solid_f;    // the fluid's force on each solid, D components each
  std::vector<ExactSum> solid_torque;  // the fluid's torque on each solid about its reference point
};

template <int D>
GaugePartials gauge_partials(const Solver<D>& s, const std::vector<io::GaugeSpec>& gauges) {
  constexpr int vert = 1;
  const auto& X = s.x();
  const auto& U = s.u();
  const auto& P = s.params();
  const io::Box& tank = s.tank();
  const double dx = P.dx;
  GaugePartials out;
  out.hist.resize(gauges.size());
  out.num.resize(gauges.size());
  out.den.resize(gauges.size());
  out.solid_f = s.solid_force();
  out.solid_torque = s.solid_torque();
  for (std::size_t k = 0; k < gauges.size(); ++k) {
    const io::GaugeSpec& g = gauges[k];
    if (g.kind == "front") {
      const int ax = g.axis;
      const double lo = tank.min[ax], hi = tank.max[ax];
      out.hist[k].init(lo, dx, static_cast<std::size_t>(std::ceil((hi - lo) / dx)) + 1);
      // Particles in the layer next to the floor (two spacings high) mark the front.
      const double band_top = tank.min[vert] + 2 * dx;
      for (const std::uint32_t i : s.fluid_index())
        if (X[vert][i] < band_top) out.hist[k].add(X[ax][i]);
    } else if (g.kind == "elevation") {
      const double lo = tank.min[vert];
      const double hi = tank.max[vert] + (s.open_top() ? tank.max[vert] - tank.min[vert] : 0.0);
      out.hist[k].init(lo, dx, static_cast<std::size_t>(std::ceil((hi - lo) / dx)) + 1);
      for (const std::uint32_t i : s.fluid_index()) {
        bool in = std::abs(X[0][i] - g.x[0]) < dx;
        if constexpr (D == 3) in = in && std::abs(X[2][i] - g.x[1]) < dx;
        if (in) out.hist[k].add(X[vert][i]);
      }
    } else if (g.kind == "pressure") {
      // Shepard interpolation of pressure from fluid and ghost particles around the probe.
      const auto& K = s.kernel();
      const double s2 = K.support * K.support;
      const auto& rho = s.rho();
      const auto& pr = s.pressure();
      // A plain pass over the local particles: independent of the cell window, and the exact sums
      // make the order irrelevant.
      for (std::uint32_t j = 0; j < s.size(); ++j) {
        if (!s.owned(j)) continue;  // each particle counted by its owner only
        double r2 = 0;
        for (int a = 0; a < D; ++a) r2 += (X[a][j] - g.position[a]) * (X[a][j] - g.position[a]);
        if (r2 >= s2) continue;
        const double w = K.value(std::sqrt(r2)) * s.mass()[j] / rho[j];
        out.num[k].add(w * pr[j]);
        out.den[k].add(w);
      }
    } else if (g.kind == "kinetic_energy") {
      for (const std::uint32_t i : s.fluid_index()) {
        double u2 = 0;
        for (int a = 0; a < D; ++a) u2 += U[a][i] * U[a][i];
        out.num[k].add(0.5 * s.mass()[i] * u2);
      }
    }
  }
  return out;
}

// Gauge values from (combined) partials, in case order.
inline std::vector<double> gauge_values(const GaugePartials& gp, const std::vector<io::GaugeSpec>& gauges,
                                        double dx) {
  std::vector<double> v(gauges.size(), std::numeric_limits<double>::quiet_NaN());
  for (std::size_t k = 0; k < gauges.size(); ++k) {
    const auto& kind = gauges[k].kind;
    if (kind == "front" || kind == "elevation") {
      v[k] = gp.hist[k].edge(2, 0.5 * dx);
    } else if (kind == "pressure") {
      const double d = gp.den[k].value();
      v[k] = d > 0 ? gp.num[k].value() / d : 0.0;
    } else if (kind == "kinetic_energy") {
      v[k] = gp.num[k].value();
    }
  }
  return v;
}

// gauges.csv columns of the solids (issues 13 and 14, a contract), for each solid S, fixed,
// prescribed or free: S_x, S_y (its reference point, m), S_u, S_v (its velocity, m/s, y upward),
// S_omega (rad/s, counter-clockwise), S_fx, S_fy (the fluid's force on it, N per metre of width in
// 2D) and S_torque (the fluid's torque about the reference point, N m per metre in 2D); in 3D also
// S_z, S_w and S_fz after their axes' neighbours (N, N m; the torque about the z axis).
// The force and torque are the corrector's (at t^{n+1/2} of the step that ended at the row's time).
inline std::vector<std::string> solid_gauge_names(const std::vector<io::SolidSpec>& solids, int D) {
  std::vector<std::string> names;
  const char* ax[3] = {"x", "y", "z"};
  const char* vel[3] = {"u", "v", "w"};
  for (const auto& s : solids) {
    for (int a = 0; a < D; ++a) names.push_back(s.name + "_" + ax[a]);
    for (int a = 0; a < D; ++a) names.push_back(s.name + "_" + vel[a]);
    names.push_back(s.name + "_omega");
    for (int a = 0; a < D; ++a) names.push_back(s.name + "_f" + ax[a]);
    names.push_back(s.name + "_torque");
  }
  return names;
}

template <int D>
std::vector<double> solid_gauge_values(const GaugePartials& gp, const Solver<D>& s) {
  std::vector<double> v;
  for (std::size_t k = 0; k < s.solids().size(); ++k) {
    const auto ref = s.solid_reference(k, s.time());
    const solids::Kinematics& kin = s.solid_kinematics(k);
    for (int a = 0; a < D; ++a) v.push_back(ref[static_cast<std::size_t>(a)]);
    for (int a = 0; a < D; ++a) v.push_back(kin.u[static_cast<std::size_t>(a)]);
    v.push_back(kin.omega);
    for (int a = 0; a < D; ++a) v.push_back(gp.solid_f[k * D + static_cast<std::size_t>(a)].value());
    v.push_back(gp.solid_torque[k].value());
  }
  return v;
}

}  // namespace sph
