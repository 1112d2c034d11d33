// Case files: parse, validate, apply overrides, resolve defaults.
// One library used by the engine and by the service (the service never parses cases itself).
// Every error names the JSON path (e.g. "/fluid_blocks/0/max/1") and what was expected.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <utility>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace sph::io {

using json = nlohmann::json;

// One validation problem: a JSON pointer path and a human message saying what was expected.
struct CaseProblem {
  std::string path;     // JSON pointer, "" for the document root, e.g. "/physics/alpha"
  std::string message;  // e.g. "expected a number in [0, 1], got -0.5"
};

// Thrown by load_case/parse_case. what() is "<path>: <message>" of the first problem.
class CaseError : public std::runtime_error {
 public:
  explicit CaseError(std::vector<CaseProblem> problems);
  const std::vector<CaseProblem>& problems() const { return problems_; }

 private:
  std::vector<CaseProblem> problems_;
};

// An axis-aligned box; min/max have `dimension` entries.
struct Box {
  std::array<double, 3> min{0, 0, 0};
  std::array<double, 3> max{0, 0, 0};
};

// gauges[i]: kind is one of "front", "pressure", "elevation", "kinetic_energy".
struct GaugeSpec {
  std::string name;
  std::string kind;
  std::array<double, 3> position{0, 0, 0};  // "pressure": the probe point
  std::array<double, 2> x{0, 0};            // "elevation": x (and z in 3D) of the vertical line
  int axis = 0;                             // "front": axis along which the front advances (0 = x)
};

// A solid's prescribed motion (issue 13). kind: "fixed", "piston" (regular waves, second order),
// "piston_focused" (a focused group), "lift" (vertical translation at a speed from a start time),
// "table" (displacement of the solid from its rest position against time, linear interpolation).
// Pistons move along +x (towards the fluid), a lift along +y. The waves module owns the piston laws.
// "free" (issue 14): not prescribed; the body's own equations of motion (physics/rigid_body.hpp).
struct SolidMotion {
  std::string kind = "fixed";
  // piston: height H, period T, depth d, ramp (periods); piston_focused: amplitude, f_min, f_max,
  // components, focus_time, focus_x, depth, ramp
  double height = 0, period = 0, depth = 0, ramp = 0;
  // piston: the second-order stroke, "full" (the full wavemaker theory, waves::full_second_order_stroke),
  // "madsen" (Madsen 1971's long-wave form) or "none". stroke2: that stroke's sin(2wt) and cos(2wt)
  // amplitudes, derived (solids::prepare fills it once at setup; not a case key).
  std::string second_order = "full";
  std::optional<std::array<double, 2>> stroke2;
  double amplitude = 0, f_min = 0, f_max = 0, focus_time = 0, focus_x = 0;
  int components = 0;
  // lift: speed (m/s, upward) from `start` (s)
  double speed = 0, start = 0;
  // table: times (s, increasing) and the displacement along each axis (m); absent axes are 0
  std::vector<double> t;
  std::array<std::vector<double>, 3> disp;
  // free (issue 14): a rigid body moved by the fluid's force on its ghosts and by gravity. mass
  // (kg per metre in 2D, kg in 3D), inertia about the reference point (kg m²/m, 2D), initial
  // velocity (m/s) and angular velocity omega (rad/s, counter-clockwise). constraints: the degrees
  // of freedom held fixed, from "x", "y", "theta" (2D) or "x", "y", "z" (3D: translation only).
  double mass = 0, inertia = 0, omega = 0;
  std::array<double, 3> velocity{0, 0, 0};
  std::array<bool, 3> fixed_axis{false, false, false};
  bool fixed_rotation = false;
};

// A solid body filled with ghost particles (issue 13): a polygon in 2D (counter-clockwise after
// parsing), an axis-aligned box in 2D or 3D ("box").
struct SolidSpec {
  std::string name;
  std::vector<std::array<double, 2>> vertices;  // 2D polygon (empty for a box)
  bool is_box = false;
  Box box;
  SolidMotion motion;
  bool no_slip = false;  // "slip": "free" | "no_slip"; default: physics.wall
};

// A damping zone (issue 13): fluid velocity scaled by waves::sponge_factor(f, dt, r) each step,
// f = (x - from) / (to - from) clamped to [0, 1] (from > to: a zone deepening towards smaller x).
struct SpongeSpec {
  bool enabled = false;
  double from = 0, to = 0, r = 10;
};

struct CaseConfig {
  int dimension = 2;
  std::array<double, 3> gravity{0, -9.81, 0};
  double particle_spacing = 0;  // m
  Box tank;                     // inside of the closed box of walls
  bool open_top = false;        // tank.open_top
  std::vector<Box> fluid_blocks;

  // fluid
  double density = 1000;     // kg/m^3
  double sound_speed = 0;    // m/s, resolved (a {"factor","reference_height"} form becomes k*sqrt(|g| H))

  // time
  double time_end = 0;            // s
  std::optional<double> dt_fixed; // empty when "auto"
  double cfl = 0.2;

  // physics
  std::string kernel = "wendland_c2";  // or "cubic_spline"
  double smoothing_ratio = 1.5;        // h / particle_spacing (1.5: 24 neighbours, B = 0.997 I on a lattice)
  double alpha = 0.01;                 // artificial viscosity, seed eq. (3)
  double delta_sph = 0.1;              // δ of seed eq. (5); 0 turns the term off
  bool shifting = true;
  std::string wall = "free_slip";      // or "no_slip"
  double wall_contact = 0.1;           // contact layer depth / particle_spacing; 0: off (see Solver::contact_forces)

  // output
  double snapshot_interval = 0.1;  // s; 0 = only the final snapshot
  double gauge_interval = 0.01;    // s
  double checkpoint_interval = 0;  // s of simulated time; 0 = no checkpoints (OUT/checkpoints/)

  std::vector<GaugeSpec> gauges;

  // solids (with the dam-break "gate" appended as a solid named "gate") and the sponge
  std::vector<SolidSpec> solids;
  SpongeSpec sponge;

  // decomposition (MPI issue): empty = "auto"
  std::vector<int> decomposition_grid;
  // decomposition.bounds: interior subdomain boundaries per axis (empty = uniform split)
  std::array<std::vector<double>, 3> decomposition_bounds;

  // load_balance (load-balance issue)
  std::string lb_measure = "none";  // "particles" | "time" | "cpu_time" | "none"
  double lb_tolerance = 0.1;
  int lb_interval = 10;
  bool lb_initial = false;
  std::string lb_step = "crossing";  // "crossing" (seed d_a/d_b, spacing when none crosses) | "spacing"

  // telemetry
  int telemetry_interval = 1;

  // accuracy_target: metric name (tests/validation/metrics.py) -> upper bound on its magnitude
  std::vector<std::pair<std::string, double>> accuracy_target;

  // The case after overrides, with every default filled in; written as summary.resolved_case.
  json resolved;
};

// Apply one "--set KEY=VALUE" override to a case document. KEY is a dotted path
// ("time.end", "fluid_blocks.0.max.1"); VALUE is parsed as JSON, else taken as a string.
// Throws CaseError naming the key when it is malformed.
void apply_override(json& doc, const std::string& key_equals_value);

// Validate a case document and return every problem found (empty = valid). Never throws.
// This checks the case alone; the overload below also checks it against the run.
std::vector<CaseProblem> validate_case(const json& doc);

// What the machine that runs a case allows (validate_case with ranks).
struct ValidationLimits {
  // Memory all ranks of the run together may use, in bytes (the engine: MemAvailable or
  // --max-memory; the service: its own limit). 0 = no memory check.
  std::uint64_t max_memory_bytes = 0;
  // How the refusal names the limit, e.g. "MemAvailable", "--max-memory".
  std::string memory_limit_name = "the memory limit";
};

// Particle counts and memory of a run, from the case alone (nothing is built or allocated).
struct ResourceEstimate {
  std::uint64_t n_fluid = 0;          // fluid particles, as the solver places them
  std::uint64_t n_ghost = 0;          // ghost wall particles
  std::uint64_t bytes = 0;            // peak resident memory of all ranks together
  std::uint64_t bytes_per_rank = 0;   // the largest rank's share of it
  std::uint64_t snapshot_bytes = 0;   // one particles_NNNNN.h5 on disk
};
ResourceEstimate estimate_resources(const CaseConfig& cfg, int ranks);

// MemAvailable of /proc/meminfo in bytes; 0 when it cannot be read.
std::uint64_t available_memory_bytes();

// The bound a fixed time.dt must not exceed, computed from the case (the fluid at rest: acoustic
// CFL 0.5 h/c0, body force 0.25 sqrt(h/|g|), viscous 0.125 h^2/nu); sets `which` to its name.
// The engine's own check is this function.
double fixed_dt_bound(const CaseConfig& cfg, std::string* which = nullptr);

// Everything validate_case(doc) checks, and then what depends on the run: the decomposition grid
// against `ranks` ("/decomposition/grid"), the decomposition bounds ("/decomposition/bounds"), a
// fixed dt against fixed_dt_bound ("/time/dt"), and the memory estimate against
// limits.max_memory_bytes ("/particle_spacing"). Every problem names its JSON path. Never throws.
// ranks < 1 is itself a problem (path "").
std::vector<CaseProblem> validate_case(const json& doc, int ranks, const ValidationLimits& limits);

// The run checks alone, on a case that parsed (validate_case(doc, ranks, limits) = the problems
// of the document, else these).
std::vector<CaseProblem> validate_run(const CaseConfig& cfg, int ranks, const ValidationLimits& limits);

// Validate and resolve. Throws CaseError.
CaseConfig parse_case(const json& doc);

// Read a file (JSON parse errors become a CaseError at path ""), apply overrides in order, and
// return the document (not yet validated). Throws CaseError.
json read_case_file(const std::filesystem::path& file, const std::vector<std::string>& overrides = {});

// Read a file (JSON parse errors become a CaseError at path ""), apply overrides in order, parse.
CaseConfig load_case(const std::filesystem::path& file, const std::vector<std::string>& overrides = {});

}  // namespace sph::io
