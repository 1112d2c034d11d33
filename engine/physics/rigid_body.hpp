// Free rigid bodies (issue 14): the equations of motion of a solid moved by the fluid's force and
// torque on its ghosts and by gravity, advanced with the fluid's predictor-corrector (Monaghan
// 1989, as DualSPHysics and PySPH couple their bodies):
//   predictor  X^{n+1/2} = X^n + dt/2 U^n,             U^{n+1/2} = U^n + dt/2 A(F^n)
//   corrector  X^{n+1}   = X^n + dt (U^n + dt/2 A^{n+1/2}), U^{n+1} = U^n + dt A(F^{n+1/2})
// with A(F) = F/m + g along each free axis and dω/dt = τ/I about the reference point (2D), the
// same update the fluid's particles get in Solver::step, at the same stages. F and τ are the sums
// over the ranks of the pair forces on the body's ghosts (Newton's third law, exact arithmetic),
// so the state is the same on every rank and for every decomposition. A constrained degree of
// freedom keeps its initial value (its velocity must be 0) and gets no acceleration.
// Pure functions, no MPI.
#pragma once

#include <array>

#include "io/case.hpp"
#include "physics/solids.hpp"

namespace sph::rigid {

// Displacement of the reference point from its rest place (m), its velocity (m/s), the rotation
// angle about it (rad, counter-clockwise) and the angular velocity (rad/s).
struct State {
  std::array<double, 3> d{0, 0, 0};
  std::array<double, 3> u{0, 0, 0};
  double theta = 0, omega = 0;
};

// The body's accelerations: linear (m/s²) and angular (rad/s²).
struct Rates {
  std::array<double, 3> a{0, 0, 0};
  double alpha = 0;
};

// The initial state of a "free" motion: at rest position, its initial velocity and omega.
State initial_state(const io::SolidMotion& m);

// Rates from the fluid's force f (N, per metre in 2D) and torque (N m) on the body, and gravity.
Rates rates(const io::SolidMotion& m, int D, const std::array<double, 3>& force, double torque,
            const std::array<double, 3>& gravity);

// The predictor's half step from s with the rates at its start.
State predictor(const State& s, const Rates& r, double dt, int D);
// The corrector's full step from s (the state at the step's start) with the rates at the half step.
State corrector(const State& s, const Rates& r, double dt, int D);

// The kinematics the ghosts see (solids::Kinematics: displacement, velocity, acceleration of the
// reference point, and the rotation).
solids::Kinematics kinematics(const State& s, const Rates& r);

}  // namespace sph::rigid
