#include "physics/case_warnings.hpp"

#include <cmath>
#include <sstream>
#include <string>

#include "physics/waves.hpp"

namespace sph::physics {

std::vector<io::CaseProblem> case_warnings(const io::CaseConfig& cfg) {
  std::vector<io::CaseProblem> out;
  const double g = std::hypot(cfg.gravity[0], cfg.gravity[1], cfg.gravity[2]);
  for (std::size_t s = 0; s < cfg.solids.size(); ++s) {
    const auto& m = cfg.solids[s].motion;
    const std::string at = "/solids/" + std::to_string(s) + "/motion";
    if (m.kind == "piston" && m.height > 0 && m.period > 0 && m.depth > 0) {
      std::string why;
      if (!waves::stokes2_valid(m.height, m.period, m.depth, &why))
        out.push_back({at, "outside second-order Stokes theory: " + why});
    }
    if ((m.kind == "piston" || m.kind == "piston_focused") && m.depth > 0 && g > 0) {
      // The still water the paddle faces: the highest fluid block top over the tank floor.
      double top = -INFINITY;
      for (const auto& b : cfg.fluid_blocks) top = std::max(top, b.max[1]);
      const double still = top - cfg.tank.min[1];
      if (std::isfinite(still) && std::abs(still - m.depth) > cfg.particle_spacing) {
        std::ostringstream o;
        o.precision(4);
        o << "depth " << m.depth << " m, but the fluid stands " << still
          << " m deep: the wave theory makes the wave of another flume";
        out.push_back({at + "/depth", o.str()});
      }
    }
  }
  return out;
}

}  // namespace sph::physics
