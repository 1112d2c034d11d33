// Free rigid bodies (issue 14): the "free" motion's keys and their errors, the body's
// predictor-corrector against the exact constant-acceleration solution, constraints, rigid
// rotation of the ghosts, the dt bound with the body's speed, free fall above the water, the
// hydrostatic torque on a tilted box against the wall-sided formula, and the coupling without
// impact: a box released at its draft stays there within 1 %, one released above it heaves at the
// frequency the added-mass estimate gives and decays.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "case_problems.hpp"
#include "io/case.hpp"
#include "physics/rigid_body.hpp"
#include "physics/solid_geometry.hpp"
#include "physics/solver.hpp"

namespace {

using sph::io::json;

constexpr double kPi = 3.14159265358979323846;

json tank(double dx, double width, double depth, double height) {
  json doc = json::parse(R"({
    "dimension": 2, "particle_spacing": 0.02,
    "tank": {"min": [0, 0], "max": [1.0, 0.8]},
    "fluid_blocks": [{"min": [0, 0], "max": [1.0, 0.5]}],
    "fluid": {"density": 1000, "sound_speed": {"factor": 10, "reference_height": 0.5}},
    "time": {"end": 1.0}
  })");
  doc["particle_spacing"] = dx;
  doc["tank"]["max"] = {width, height};
  doc["fluid_blocks"][0]["max"] = {width, depth};
  doc["fluid"]["sound_speed"]["reference_height"] = depth;
  return doc;
}

json box(double x0, double y0, double x1, double y1, json motion) {
  return {{"name", "box"}, {"vertices", {{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}}}, {"motion", std::move(motion)}};
}

using sph_test::expect_problem;

TEST(RigidBodyCase, ParsesFreeMotionWithDefaults) {
  json doc = tank(0.02, 1.0, 0.5, 0.8);
  doc["solids"] = {box(0.4, 0.4, 0.6, 0.6, {{"kind", "free"}, {"mass", 20}, {"inertia", 0.1}})};
  auto cfg = sph::io::parse_case(doc);
  const auto& m = cfg.solids[0].motion;
  EXPECT_EQ(m.kind, "free");
  EXPECT_EQ(m.mass, 20.0);
  EXPECT_EQ(m.inertia, 0.1);
  EXPECT_FALSE(m.fixed_axis[0] || m.fixed_axis[1] || m.fixed_rotation);
  const json& r = cfg.resolved["solids"][0]["motion"];
  EXPECT_EQ(r["velocity"], json({0, 0}));
  EXPECT_EQ(r["omega"], 0.0);
  EXPECT_EQ(r["constraints"], json::array());

  doc["solids"] = {box(0.4, 0.4, 0.6, 0.6,
                       {{"kind", "free"}, {"mass", 241}, {"velocity", {0, -6.15}}, {"constraints", {"x", "theta"}}})};
  cfg = sph::io::parse_case(doc);  // no inertia needed: theta is fixed
  EXPECT_TRUE(cfg.solids[0].motion.fixed_axis[0]);
  EXPECT_FALSE(cfg.solids[0].motion.fixed_axis[1]);
  EXPECT_TRUE(cfg.solids[0].motion.fixed_rotation);
  EXPECT_EQ(cfg.solids[0].motion.velocity[1], -6.15);
}

TEST(RigidBodyCase, RefusesBadFreeMotionNamingThePath) {
  json doc = tank(0.02, 1.0, 0.5, 0.8);
  auto with = [&](json motion) {
    doc["solids"] = {box(0.4, 0.4, 0.6, 0.6, std::move(motion))};
    return doc;
  };
  expect_problem(with({{"kind", "free"}, {"inertia", 1}}), "/solids/0/motion/mass", "missing required key");
  expect_problem(with({{"kind", "free"}, {"mass", -1}, {"inertia", 1}}), "/solids/0/motion/mass", "> 0");
  expect_problem(with({{"kind", "free"}, {"mass", 1}}), "/solids/0/motion/inertia", "missing required key");
  expect_problem(with({{"kind", "free"}, {"mass", 1}, {"constraints", {"theta", "q"}}}), "/solids/0/motion/constraints/1",
                 "\"theta\"");
  expect_problem(with({{"kind", "free"}, {"mass", 1}, {"constraints", {"theta", "theta"}}}),
                 "/solids/0/motion/constraints/1", "listed twice");
  expect_problem(with({{"kind", "free"}, {"mass", 1}, {"constraints", {"x", "theta"}}, {"velocity", {1, -6}}}),
                 "/solids/0/motion/velocity/0", "constrained");
  expect_problem(with({{"kind", "free"}, {"mass", 1}, {"constraints", {"theta"}}, {"omega", 2}}),
                 "/solids/0/motion/omega", "constrained");
  expect_problem(with({{"kind", "free"}, {"mass", 1}, {"inertia", 1}, {"velocity", {1}}}), "/solids/0/motion/velocity",
                 "2 numbers");
  expect_problem(with({{"kind", "free"}, {"mass", 1}, {"inertia", 1}, {"speed", 1}}), "/solids/0/motion/speed",
                 "unknown key \"speed\" for a \"free\" motion");
  doc = tank(0.02, 1.0, 0.5, 0.8);
  doc["gauges"] = {{{"name", "box_torque"}, {"kind", "kinetic_energy"}}};
  doc["solids"] = {box(0.4, 0.4, 0.6, 0.6, {{"kind", "free"}, {"mass", 1}, {"inertia", 1}})};
  expect_problem(doc, "/solids/0/name", "column \"box_torque\"");
}

// The midpoint predictor-corrector is exact for a constant acceleration: x = x0 + u0 t + a t²/2.
TEST(RigidBody, PredictorCorrectorIsExactForConstantForce) {
  sph::io::SolidMotion m;
  m.kind = "free";
  m.mass = 2;
  m.inertia = 0.5;
  m.velocity = {1, 3, 0};
  m.omega = 0.25;
  sph::rigid::State s = sph::rigid::initial_state(m);
  const std::array<double, 3> g{0, -9.81, 0};
  const std::array<double, 3> f{4, 10, 0};
  const double tau = 0.2, dt = 1e-3;
  for (int n = 0; n < 1000; ++n) {
    const auto r0 = sph::rigid::rates(m, 2, f, tau, g);
    const auto half = sph::rigid::predictor(s, r0, dt, 2);
    EXPECT_EQ(half.u[1], s.u[1] + 0.5 * dt * r0.a[1]);
    const auto r1 = sph::rigid::rates(m, 2, f, tau, g);
    s = sph::rigid::corrector(s, r1, dt, 2);
  }
  const double t = 1.0, ax = 4 / 2.0, ay = 10 / 2.0 - 9.81, alpha = 0.2 / 0.5;
  EXPECT_NEAR(s.d[0], 1 * t + 0.5 * ax * t * t, 1e-12);
  EXPECT_NEAR(s.d[1], 3 * t + 0.5 * ay * t * t, 1e-12);
  EXPECT_NEAR(s.u[1], 3 + ay * t, 1e-12);
  EXPECT_NEAR(s.theta, 0.25 * t + 0.5 * alpha * t * t, 1e-12);
  EXPECT_NEAR(s.omega, 0.25 + alpha * t, 1e-12);
}

TEST(RigidBody, ConstraintsHoldTheirDegreesOfFreedom) {
  sph::io::SolidMotion m;
  m.kind = "free";
  m.mass = 2;
  m.fixed_axis = {true, false, false};
  m.fixed_rotation = true;
  const auto r = sph::rigid::rates(m, 2, {5, 7, 0}, 3.0, {0, -9.81, 0});
  EXPECT_EQ(r.a[0], 0.0);
  EXPECT_EQ(r.a[1], 3.5 - 9.81);
  EXPECT_EQ(r.alpha, 0.0);
}

TEST(RigidBody, PlacementRotatesAboutTheReferencePointAndBack) {
  const sph::geom::Placement pl({0.5, 0.5, 0}, {0.1, -0.2, 0}, 0.3);
  const std::array<double, 2> p{0.7, 0.4};
  std::array<double, 2> q{}, back{};
  pl.point(p, q, 2);
  EXPECT_NEAR(q[0], 0.6 + std::cos(0.3) * 0.2 + std::sin(0.3) * 0.1, 1e-15);
  EXPECT_NEAR(q[1], 0.3 + std::sin(0.3) * 0.2 - std::cos(0.3) * 0.1, 1e-15);
  pl.inverse_point(q, back, 2);
  EXPECT_NEAR(back[0], p[0], 1e-15);
  EXPECT_NEAR(back[1], p[1], 1e-15);
  const sph::geom::Placement none({0.5, 0.5, 0}, {0.1, -0.2, 0}, 0.0);
  none.point(p, q, 2);
  EXPECT_EQ(q[0], 0.7 + 0.1);  // theta = 0: the prescribed motions' plain translation, bit for bit
  EXPECT_EQ(q[1], 0.4 - 0.2);
}

// A free body above the water feels no fluid: it falls with g, its ghosts rigidly with it, and the
// step's dt includes its speed.
TEST(RigidBodySolver, FallsFreelyAboveTheWaterAndDtIncludesItsSpeed) {
  json doc = tank(0.02, 1.0, 0.2, 3.0);
  doc["solids"] = {box(0.4, 2.0, 0.6, 2.2, {{"kind", "free"}, {"mass", 20}, {"inertia", 0.1}, {"velocity", {0.5, -2.0}},
                                            {"omega", 1.5}})};
  const auto cfg = sph::io::parse_case(doc);
  sph::Solver<2> s(cfg);
  const auto& p = s.params();
  EXPECT_LE(s.stable_dt(), p.cfl * p.h / (p.c0 + std::hypot(0.5, 2.0)) * (1 + 1e-12));
  // Ghost distances to the reference point before the fall, to check rigidity after it.
  std::vector<std::pair<std::uint64_t, double>> r0;
  const auto ref0 = s.solid_reference(0, 0);
  for (std::size_t i = 0; i < s.size(); ++i)
    if (s.is_ghost(i) && s.x()[1][i] > 1.9 && s.x()[1][i] < 2.3 && s.x()[0][i] > 0.35 && s.x()[0][i] < 0.65)
      r0.emplace_back(s.gid(i), std::hypot(s.x()[0][i] - ref0[0], s.x()[1][i] - ref0[1]));
  ASSERT_GT(r0.size(), 50u);
  while (s.time() < 0.2) s.step();
  const double t = s.time();
  const auto& k = s.solid_kinematics(0);
  EXPECT_NEAR(k.u[1], -2.0 - 9.81 * t, 1e-9);
  EXPECT_NEAR(k.d[1], -2.0 * t - 0.5 * 9.81 * t * t, 1e-9);
  EXPECT_NEAR(k.d[0], 0.5 * t, 1e-12);
  EXPECT_NEAR(k.theta, 1.5 * t, 1e-12);
  EXPECT_EQ(s.solid_force()[1].value(), 0.0);
  const auto ref = s.solid_reference(0, t);
  std::size_t checked = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (!s.is_ghost(i)) continue;
    for (const auto& [id, d] : r0)
      if (id == s.gid(i)) {
        EXPECT_NEAR(std::hypot(s.x()[0][i] - ref[0], s.x()[1][i] - ref[1]), d, 1e-12);
        ++checked;
      }
  }
  EXPECT_EQ(checked, r0.size());
}

// The fluid's torque on a fixed floating box tilted by theta about its centre G (on the waterline):
// the hydrostatic restoring moment -ρ g V GZ, wall-sided GZ = sin θ (GM + BM tan²θ / 2), GM = KB +
// BM - KG, BM = B²/(12 T) (any textbook of naval architecture, e.g. Rawson & Tupper ch. 4).
// Measured: the torque is 8.5 % short of it at both dx = 0.02 and 0.01 m (-4.35 against -4.76 N m/m
// over [0.2, 0.8] s), the force 10 % (dx = 0.02) and 2 % (dx = 0.01) above the buoyancy (README).
TEST(RigidBodySolver, TiltedFloatingBoxFeelsTheHydrostaticRestoringMoment) {
  const double B = 0.4, H = 0.1, T = 0.05, th = 0.1, cx = 0.5, cy = 0.3;
  json doc = tank(0.02, 1.0, 0.3, 0.5);
  json verts = json::array();
  for (const auto& [x, y] : std::vector<std::pair<double, double>>{{-B / 2, -H / 2}, {B / 2, -H / 2}, {B / 2, H / 2}, {-B / 2, H / 2}})
    verts.push_back({cx + std::cos(th) * x - std::sin(th) * y, cy + std::sin(th) * x + std::cos(th) * y});
  doc["solids"] = {{{"name", "box"}, {"vertices", verts}}};
  const auto cfg = sph::io::parse_case(doc);
  sph::Solver<2> s(cfg);
  double tau = 0, fy = 0;
  int n = 0;
  while (s.time() < 0.8) {  // the start rings acoustically (about 0.1 s): a long mean
    s.step();
    if (s.time() > 0.2) {
      tau += s.solid_torque()[0].value();
      fy += s.solid_force()[1].value();
      ++n;
    }
  }
  tau /= n;
  fy /= n;
  const double V = B * T, BM = B * B / (12 * T), GM = T / 2 + BM - H / 2;
  const double GZ = std::sin(th) * (GM + 0.5 * BM * std::tan(th) * std::tan(th));
  const double moment = -1000 * 9.81 * V * GZ;  // -4.77 N m per metre
  const double buoyancy = 1000 * 9.81 * V;
  EXPECT_NEAR(fy, buoyancy, 0.12 * buoyancy);
  std::printf("tilted box: torque %.4f N m/m (hydrostatic %.4f), fy %.2f N/m (buoyancy %.2f)\n", tau, moment, fy, buoyancy);
  EXPECT_NEAR(tau, moment, 0.15 * std::abs(moment)) << "torque " << tau << " vs " << moment;
  EXPECT_EQ(s.solid_crossings(), 0u);
}

// Heave position of a free box (vertical translation only) over time, sampled every step.
struct Heave {
  std::vector<double> t, y, v;
  std::uint64_t crossings = 0;
};

Heave heave(double dx, double width, double depth, double y_bottom, double end) {
  const double B = 0.2, m = 1000 * B * 0.1;  // draft 0.1 m at equilibrium
  json doc = tank(dx, width, depth, depth + 0.4);
  const double x0 = 0.5 * width - 0.5 * B;
  doc["solids"] = {box(x0, y_bottom, x0 + B, y_bottom + 0.2, {{"kind", "free"}, {"mass", m}, {"constraints", {"x", "theta"}}})};
  const auto cfg = sph::io::parse_case(doc);
  sph::Solver<2> s(cfg);
  Heave h;
  while (s.time() < end) {
    s.step();
    h.t.push_back(s.time());
    h.y.push_back(s.solid_reference(0, s.time())[1]);
    h.v.push_back(s.solid_kinematics(0).u[1]);
  }
  h.crossings = s.solid_crossings();
  return h;
}

// A box of breadth B = 0.2 m and mass ρ B 0.1 per metre, released at rest at its draft T = 0.1 m,
// stays there: the mean draft over [0.3, 0.8] s within 1 % of m / (ρ B) (dx = 0.01 m).
TEST(RigidBodySolver, FloatingBoxStaysAtItsHydrostaticDraft) {
  const double depth = 0.3;
  const Heave h = heave(0.01, 0.6, depth, depth - 0.1, 0.8);
  double sum = 0;
  int n = 0;
  for (std::size_t k = 0; k < h.t.size(); ++k)
    if (h.t[k] > 0.3) {
      sum += h.y[k];
      ++n;
    }
  const double draft = depth - (sum / n - 0.1);  // the box's centre is 0.1 m above its bottom
  std::printf("floating box: mean draft %.5f m (hydrostatic 0.1)\n", draft);
  EXPECT_NEAR(draft, 0.1, 0.001) << "draft " << draft;
  EXPECT_EQ(h.crossings, 0u);
}

// The same box released 0.02 m above its draft heaves at ω² = ρ g B / (m + m_a), m_a the heave
// added mass. The estimate: m_a = ρ π B² / 8, the high-frequency value of a flat plate of
// breadth B on the free surface; Vugts (1968) measured m_a ≈ 0.9-1.0 ρ B T for B/T = 2 at this
// frequency (ω²B/2g ≈ 0.4), the same within 15 %: T_heave = 0.850 s (0.88 s with 0.95 ρ B T).
// The amplitude decays (radiated waves): every extremum is smaller than the one before.
TEST(RigidBodySolver, DisplacedBoxHeavesAtItsNaturalPeriodAndDecays) {
  const double depth = 0.5, B = 0.2, m = 20;
  const Heave h = heave(0.02, 1.0, depth, depth - 0.08, 1.5);
  // The box's centre at equilibrium is the still level L (its draft below L, its centre 0.1 m
  // above its bottom), and L rises as the released box sinks in: W L = W depth - B (depth - y0) + B T.
  const double W = 1.0, y0 = depth - 0.08;
  const double rest = (W * depth - B * (depth - y0) + B * 0.1) / W;
  // Extrema of y: where v changes sign away from the rest position (the noise of v near rest and
  // at the release is not an extremum), at least a quarter of the estimate apart.
  std::vector<double> te, ye;
  for (std::size_t k = 1; k < h.t.size(); ++k)
    if ((h.v[k - 1] < 0) != (h.v[k] < 0) && std::abs(h.y[k] - rest) > 0.003 && (te.empty() || h.t[k] - te.back() > 0.2)) {
      te.push_back(h.t[k]);
      ye.push_back(h.y[k]);
    }
  ASSERT_GE(te.size(), 3u);
  const double period = te[2] - te[0];
  const double ma = 1000 * kPi * B * B / 8;
  const double theory = 2 * kPi * std::sqrt((m + ma) / (1000 * 9.81 * B));
  std::printf("heave: period %.4f s (estimate %.4f s), extrema", period, theory);
  for (std::size_t k = 0; k < te.size(); ++k) std::printf(" (%.3f s, %+.2f mm)", te[k], 1e3 * (ye[k] - rest));
  std::printf("\n");
  EXPECT_NEAR(period, theory, 0.1 * theory) << "period " << period << " s vs " << theory;
  // Decay: each half-cycle's height (extremum to extremum, free of any offset of the mean) is
  // smaller than the one before, from the release (y0 + 0.1) on.
  double prev = INFINITY, last = y0 + 0.1;
  for (std::size_t k = 0; k < ye.size(); ++k) {
    const double height = std::abs(ye[k] - last);
    EXPECT_LT(height, prev) << "half cycle " << k << " ending at t = " << te[k];
    prev = height;
    last = ye[k];
  }
  EXPECT_EQ(h.crossings, 0u);
}

}  // namespace

namespace {

// A free body thrown at a tank wall (20 m/s through air) is stopped against it, counted, and the
// run goes on with finite values: never a NaN, never through the wall.
TEST(RigidBodySolver, BodyThrownAtATankWallIsStoppedAndCounted) {
  json doc = tank(0.02, 1.0, 0.2, 1.0);
  doc["solids"] = {box(0.5, 0.6, 0.7, 0.7, {{"kind", "free"}, {"mass", 10}, {"inertia", 0.05}, {"velocity", {20, 0}}})};
  const auto cfg = sph::io::parse_case(doc);
  sph::Solver<2> s(cfg);
  while (s.time() < 0.05) {
    s.step();
    ASSERT_FALSE(s.check_stability().has_value()) << "t = " << s.time();
  }
  EXPECT_GT(s.body_wall_contacts(), 0u);
  const auto& k = s.solid_kinematics(0);
  EXPECT_LE(k.u[0], 0.0);
  for (std::size_t i = 0; i < s.size(); ++i) {
    ASSERT_TRUE(std::isfinite(s.x()[0][i]) && std::isfinite(s.x()[1][i]));
    ASSERT_TRUE(std::isfinite(s.u()[0][i]) && std::isfinite(s.u()[1][i]) && std::isfinite(s.pressure()[i]));
  }
  EXPECT_LE(s.solid_reference(0, s.time())[0] + 0.1, 1.0 + 1e-9);  // the box's right face at the wall or before it
}

}  // namespace
