#include "physics/rigid_body.hpp"

namespace sph::rigid {

State initial_state(const io::SolidMotion& m) {
  State s;
  s.u = m.velocity;
  s.omega = m.omega;
  return s;
}

Rates rates(const io::SolidMotion& m, int D, const std::array<double, 3>& force, double torque,
            const std::array<double, 3>& gravity) {
  Rates r;
  for (int a = 0; a < D; ++a) {
    const auto k = static_cast<std::size_t>(a);
    if (!m.fixed_axis[k]) r.a[k] = force[k] / m.mass + gravity[k];
  }
  if (D == 2 && !m.fixed_rotation) r.alpha = torque / m.inertia;
  return r;
}

State predictor(const State& s, const Rates& r, double dt, int D) {
  State h = s;
  for (int a = 0; a < D; ++a) {
    const auto k = static_cast<std::size_t>(a);
    h.d[k] = s.d[k] + 0.5 * dt * s.u[k];
    h.u[k] = s.u[k] + 0.5 * dt * r.a[k];
  }
  h.theta = s.theta + 0.5 * dt * s.omega;
  h.omega = s.omega + 0.5 * dt * r.alpha;
  return h;
}

State corrector(const State& s, const Rates& r, double dt, int D) {
  State n = s;
  for (int a = 0; a < D; ++a) {
    const auto k = static_cast<std::size_t>(a);
    const double uh = s.u[k] + 0.5 * dt * r.a[k];
    n.d[k] = s.d[k] + dt * uh;
    n.u[k] = s.u[k] + dt * r.a[k];
  }
  const double wh = s.omega + 0.5 * dt * r.alpha;
  n.theta = s.theta + dt * wh;
  n.omega = s.omega + dt * r.alpha;
  return n;
}

solids::Kinematics kinematics(const State& s, const Rates& r) {
  solids::Kinematics k;
  k.d = s.d;
  k.u = s.u;
  k.a = r.a;
  k.theta = s.theta;
  k.omega = s.omega;
  k.alpha = r.alpha;
  return k;
}

}  // namespace sph::rigid
