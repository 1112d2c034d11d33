// Case files: parsing, defaults, the table of refused documents, overrides, files, and the
// agreement between the validator and schemas/case.schema.json.
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <unistd.h>

#include "io/case.hpp"

namespace {

using sph::io::apply_override;
using sph::io::CaseConfig;
using sph::io::CaseError;
using sph::io::CaseProblem;
using sph::io::json;
using sph::io::load_case;
using sph::io::parse_case;
using sph::io::validate_case;

// The smallest valid cases: only required keys. Tank 1.6 x 0.6 (x 0.4), one water column.
json base_case() {
  return json::parse(R"({
    "dimension": 2,
    "particle_spacing": 0.02,
    "tank": {"min": [0, 0], "max": [1.6, 0.6]},
    "fluid_blocks": [{"min": [0, 0], "max": [0.6, 0.3]}],
    "fluid": {"sound_speed": 20},
    "time": {"end": 1.0}
  })");
}

json base_case_3d() {
  return json::parse(R"({
    "dimension": 3,
    "particle_spacing": 0.02,
    "tank": {"min": [0, 0, 0], "max": [1.6, 0.6, 0.4]},
    "fluid_blocks": [{"min": [0, 0, 0], "max": [0.6, 0.3, 0.4]}],
    "fluid": {"sound_speed": 20},
    "time": {"end": 1.0}
  })");
}

std::string listing(const std::vector<CaseProblem>& problems) {
  std::ostringstream out;
  for (const auto& p : problems) out << "  " << (p.path.empty() ? "(root)" : p.path) << ": " << p.message << "\n";
  return problems.empty() ? "  (no problems)\n" : out.str();
}

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

// A file in the test temp dir, removed when the test ends.
struct TempFile {
  std::filesystem::path path;
  TempFile(const std::string& stem, const std::string& text)
      : path(std::filesystem::path(testing::TempDir()) /
             ("sph_case_" + stem + "_" + std::to_string(::getpid()) + ".json")) {
    std::ofstream(path, std::ios::binary) << text;
  }
  ~TempFile() { std::filesystem::remove(path); }
};

// The CaseError that `f` throws, so tests can look at its problems.
template <class F>
CaseError thrown_by(F&& f) {
  try {
    f();
  } catch (const CaseError& e) {
    return e;
  }
  ADD_FAILURE() << "expected a CaseError";
  return CaseError({});
}

// ---------------------------------------------------------------------------------------------
// Valid cases

TEST(CaseParse, BaseCasesAreValid) {
  EXPECT_TRUE(validate_case(base_case()).empty()) << listing(validate_case(base_case()));
  EXPECT_TRUE(validate_case(base_case_3d()).empty()) << listing(validate_case(base_case_3d()));
}

TEST(CaseParse, MinimalCaseResolvesDefaults) {
  const CaseConfig cfg = parse_case(base_case());
  EXPECT_EQ(cfg.dimension, 2);
  EXPECT_EQ(cfg.gravity, (std::array<double, 3>{0, -9.81, 0}));
  EXPECT_DOUBLE_EQ(cfg.particle_spacing, 0.02);
  EXPECT_EQ(cfg.tank.max, (std::array<double, 3>{1.6, 0.6, 0}));  // unused z stays 0
  EXPECT_FALSE(cfg.open_top);
  ASSERT_EQ(cfg.fluid_blocks.size(), 1u);
  EXPECT_EQ(cfg.fluid_blocks[0].max, (std::array<double, 3>{0.6, 0.3, 0}));
  EXPECT_DOUBLE_EQ(cfg.density, 1000);
  EXPECT_DOUBLE_EQ(cfg.sound_speed, 20);
  EXPECT_DOUBLE_EQ(cfg.time_end, 1.0);
  EXPECT_FALSE(cfg.dt_fixed.has_value());
  EXPECT_DOUBLE_EQ(cfg.cfl, 0.2);
  EXPECT_EQ(cfg.kernel, "wendland_c2");
  EXPECT_DOUBLE_EQ(cfg.smoothing_ratio, 1.5);
  EXPECT_DOUBLE_EQ(cfg.alpha, 0.01);
  EXPECT_DOUBLE_EQ(cfg.delta_sph, 0.1);
  EXPECT_TRUE(cfg.shifting);
  EXPECT_EQ(cfg.wall, "free_slip");
  EXPECT_DOUBLE_EQ(cfg.wall_contact, 0.1);
  EXPECT_DOUBLE_EQ(cfg.snapshot_interval, 0.1);
  EXPECT_DOUBLE_EQ(cfg.gauge_interval, 0.01);
  EXPECT_TRUE(cfg.gauges.empty());
  EXPECT_TRUE(cfg.decomposition_grid.empty());
  EXPECT_EQ(cfg.lb_measure, "none");
  EXPECT_DOUBLE_EQ(cfg.lb_tolerance, 0.1);
  EXPECT_EQ(cfg.lb_interval, 10);
  EXPECT_FALSE(cfg.lb_initial);
  EXPECT_EQ(cfg.telemetry_interval, 1);

  // The resolved document spells every default out, in the document's own forms.
  const json& r = cfg.resolved;
  EXPECT_EQ(r["gravity"], json({0.0, -9.81}));
  EXPECT_EQ(r["tank"]["open_top"], false);
  EXPECT_EQ(r["fluid"]["density"], 1000);
  EXPECT_EQ(r["fluid"]["sound_speed"], 20);
  EXPECT_EQ(r["fluid"]["sound_speed_mps"], 20);
  EXPECT_EQ(r["time"]["dt"], "auto");
  EXPECT_EQ(r["time"]["cfl"], 0.2);
  EXPECT_EQ(r["physics"]["kernel"], "wendland_c2");
  EXPECT_EQ(r["physics"]["shifting"], true);
  EXPECT_EQ(r["output"]["snapshot_interval"], 0.1);
  EXPECT_EQ(r["decomposition"]["grid"], "auto");
  EXPECT_EQ(r["load_balance"]["interval"], 10);
  EXPECT_EQ(r["telemetry"]["interval"], 1);
  EXPECT_FALSE(r.contains("gauges"));  // optional lists without a default stay absent
}

TEST(CaseParse, SoundSpeedFactorFormResolvesToFactorTimesSqrtGH) {
  json doc = base_case();
  doc["gravity"] = {0.0, -9.0};
  doc["fluid"]["sound_speed"] = {{"factor", 10}, {"reference_height", 0.25}};
  const CaseConfig cfg = parse_case(doc);
  const double expected = 10 * std::sqrt(9.0 * 0.25);  // 15 m/s
  EXPECT_DOUBLE_EQ(cfg.sound_speed, expected);
  EXPECT_EQ(cfg.resolved["fluid"]["sound_speed"], doc["fluid"]["sound_speed"]);  // kept as given
  EXPECT_DOUBLE_EQ(cfg.resolved["fluid"]["sound_speed_mps"].get<double>(), expected);
}

TEST(CaseParse, SoundSpeedFactorFormUsesTheMagnitudeOfGravity) {
  json doc = base_case_3d();
  doc["gravity"] = {3.0, -4.0, 0.0};  // |g| = 5
  doc["fluid"]["sound_speed"] = {{"factor", 2}, {"reference_height", 5}};
  EXPECT_DOUBLE_EQ(parse_case(doc).sound_speed, 2 * std::sqrt(5.0 * 5.0));
}

TEST(CaseParse, FullCase3DFillsEveryField) {
  const json doc = json::parse(R"({
    "name": "dambreak_3d", "description": "wide tank",
    "target": {"metric": "front_rms", "max": 0.05},
    "dimension": 3, "gravity": [0, -9.8, 0], "particle_spacing": 0.02,
    "tank": {"min": [0, 0, 0], "max": [1.6, 0.6, 0.4], "open_top": true},
    "fluid_blocks": [{"min": [0, 0, 0], "max": [0.3, 0.3, 0.4]},
                     {"min": [0.3, 0, 0], "max": [0.6, 0.2, 0.4]}],
    "fluid": {"density": 998.2, "sound_speed": 30},
    "time": {"end": 2.5, "dt": 1e-4, "cfl": 0.25},
    "physics": {"kernel": "cubic_spline", "smoothing_ratio": 2, "alpha": 0.02, "delta_sph": 0,
                "shifting": false, "wall": "no_slip"},
    "output": {"snapshot_interval": 0, "gauge_interval": 0.005},
    "gauges": [{"name": "front", "kind": "front", "axis": 2},
               {"name": "P1", "kind": "pressure", "position": [1.6, 0.03, 0.2]},
               {"name": "H.1", "kind": "elevation", "x": [0.5, 0.1]},
               {"name": "ke", "kind": "kinetic_energy"}],
    "decomposition": {"grid": [2, 1, 1]},
    "load_balance": {"measure": "cpu_time", "tolerance": 0.05, "interval": 20, "initial": true},
    "telemetry": {"interval": 5}
  })");
  const CaseConfig cfg = parse_case(doc);
  EXPECT_EQ(cfg.dimension, 3);
  EXPECT_EQ(cfg.gravity, (std::array<double, 3>{0, -9.8, 0}));
  EXPECT_TRUE(cfg.open_top);
  ASSERT_EQ(cfg.fluid_blocks.size(), 2u);  // touching faces are not an overlap
  EXPECT_DOUBLE_EQ(cfg.density, 998.2);
  EXPECT_DOUBLE_EQ(cfg.sound_speed, 30);
  EXPECT_DOUBLE_EQ(cfg.time_end, 2.5);
  ASSERT_TRUE(cfg.dt_fixed.has_value());
  EXPECT_DOUBLE_EQ(*cfg.dt_fixed, 1e-4);
  EXPECT_DOUBLE_EQ(cfg.cfl, 0.25);
  EXPECT_EQ(cfg.kernel, "cubic_spline");
  EXPECT_DOUBLE_EQ(cfg.smoothing_ratio, 2);
  EXPECT_DOUBLE_EQ(cfg.alpha, 0.02);
  EXPECT_DOUBLE_EQ(cfg.delta_sph, 0);
  EXPECT_FALSE(cfg.shifting);
  EXPECT_EQ(cfg.wall, "no_slip");
  EXPECT_DOUBLE_EQ(cfg.snapshot_interval, 0);
  EXPECT_DOUBLE_EQ(cfg.gauge_interval, 0.005);
  ASSERT_EQ(cfg.gauges.size(), 4u);
  EXPECT_EQ(cfg.gauges[0].kind, "front");
  EXPECT_EQ(cfg.gauges[0].axis, 2);
  EXPECT_EQ(cfg.gauges[1].name, "P1");
  EXPECT_EQ(cfg.gauges[1].position, (std::array<double, 3>{1.6, 0.03, 0.2}));  // on the wall is inside
  EXPECT_EQ(cfg.gauges[2].x, (std::array<double, 2>{0.5, 0.1}));              // (x, z)
  EXPECT_EQ(cfg.gauges[3].kind, "kinetic_energy");
  EXPECT_EQ(cfg.decomposition_grid, (std::vector<int>{2, 1, 1}));
  EXPECT_EQ(cfg.lb_measure, "cpu_time");
  EXPECT_DOUBLE_EQ(cfg.lb_tolerance, 0.05);
  EXPECT_EQ(cfg.lb_interval, 20);
  EXPECT_TRUE(cfg.lb_initial);
  EXPECT_EQ(cfg.telemetry_interval, 5);
  EXPECT_EQ(cfg.resolved["target"], doc["target"]);
  EXPECT_EQ(cfg.resolved["name"], "dambreak_3d");
  EXPECT_EQ(cfg.resolved["gauges"][0], doc["gauges"][0]);
  EXPECT_EQ(cfg.resolved["decomposition"]["grid"], doc["decomposition"]["grid"]);
}

TEST(CaseParse, ElevationGaugeIn2DTakesANumberAndFrontAxisDefaultsToX) {
  json doc = base_case();
  doc["gauges"] = json::parse(R"([{"name": "H1", "kind": "elevation", "x": 0.3}, {"name": "f", "kind": "front"}])");
  const CaseConfig cfg = parse_case(doc);
  ASSERT_EQ(cfg.gauges.size(), 2u);
  EXPECT_EQ(cfg.gauges[0].x, (std::array<double, 2>{0.3, 0}));
  EXPECT_EQ(cfg.gauges[1].axis, 0);
  EXPECT_EQ(cfg.resolved["gauges"][1]["axis"], 0);
}

TEST(CaseParse, IntegralNumberIsAnInteger) {
  json doc = base_case();
  doc["dimension"] = 2.0;  // JSON Schema counts 2.0 as an integer; so do we
  EXPECT_EQ(parse_case(doc).dimension, 2);
}

// The resolved case is written beside the results; it must be a case that runs again the same.
TEST(CaseParse, ResolvedCaseParsesAgainToItself) {
  json doc = base_case();
  doc["fluid"]["sound_speed"] = {{"factor", 10}, {"reference_height", 0.3}};
  doc["gauges"] = json::parse(R"([{"name": "f", "kind": "front"}])");
  const CaseConfig first = parse_case(doc);
  const CaseConfig again = parse_case(first.resolved);
  EXPECT_EQ(again.resolved, first.resolved);
  EXPECT_DOUBLE_EQ(again.sound_speed, first.sound_speed);
}

// ---------------------------------------------------------------------------------------------
// Problems

TEST(CaseValidate, ReportsEveryProblemNotOnlyTheFirst) {
  json doc = base_case();
  doc["physics"] = {{"alpha", -1}, {"kernel", "gauss"}};
  doc["time"]["cfl"] = 2;
  doc["bogus"] = true;
  const auto problems = validate_case(doc);
  ASSERT_EQ(problems.size(), 4u) << listing(problems);
  // Document order, with the unknown keys of an object before the problems inside it.
  EXPECT_EQ(problems[0].path, "/bogus");
  EXPECT_EQ(problems[1].path, "/time/cfl");
  EXPECT_EQ(problems[2].path, "/physics/kernel");
  EXPECT_EQ(problems[3].path, "/physics/alpha");
}

TEST(CaseValidate, NeverThrowsOnAnyJsonValue) {
  for (const char* text : {"null", "3", "\"case\"", "[]", "{}", R"({"dimension": {}})"}) {
    EXPECT_NO_THROW({
      const auto problems = validate_case(json::parse(text));
      EXPECT_FALSE(problems.empty()) << text;
    });
  }
}

TEST(CaseError, WhatNamesTheFirstProblemAndCountsTheRest) {
  using Problems = std::vector<CaseProblem>;
  EXPECT_STREQ(CaseError(Problems{{"/physics/alpha", "expected a number in [0, 1], got -0.5"}}).what(),
               "/physics/alpha: expected a number in [0, 1], got -0.5");
  const CaseError many(Problems{{"", "expected a JSON object"}, {"/a", "x"}, {"/b", "y"}});
  EXPECT_STREQ(many.what(), "(root): expected a JSON object (and 2 more)");
  EXPECT_EQ(many.problems().size(), 3u);
}

TEST(CaseError, ParseCaseThrowsWithAllProblems) {
  json doc = base_case();
  doc["physics"] = {{"alpha", -1}, {"wall", "sticky"}};
  const CaseError e = thrown_by([&] { (void)parse_case(doc); });
  EXPECT_EQ(e.problems().size(), 2u);
  EXPECT_TRUE(contains(e.what(), "(and 1 more)")) << e.what();
}

// One refused document: a JSON merge patch (RFC 7396; null deletes a key) on a base case, the
// path of the first problem, and a part of its message.
struct BadCase {
  const char* name;
  const char* patch;
  const char* path;
  const char* message;
  bool three_d = false;
};

const BadCase kBadCases[] = {
    // keys
    {"unknown_top_level_key", R"({"viscosity": 0.1})", "/viscosity", R"(unknown key "viscosity")"},
    {"unknown_nested_key", R"({"physics": {"shifitng": false}})", "/physics/shifitng", R"(did you mean "shifting"?)"},
    {"misspelt_key_with_default", R"({"time": {"cfll": 0.3}})", "/time/cfll", R"(did you mean "cfl"?)"},
    {"misspelt_required_key", R"({"time": {"end": null, "ned": 1}})", "/time/ned", R"(did you mean "end"?)"},
    {"unknown_key_lists_allowed", R"({"telemetry": {"every": 2}})", "/telemetry/every", "allowed: interval"},
    {"dimension_missing", R"({"dimension": null})", "/dimension", R"(missing required key "dimension")"},
    {"time_missing", R"({"time": null})", "/time", R"(missing required key "time")"},
    {"time_end_missing", R"({"time": {"end": null}})", "/time/end", R"(missing required key "end" (expected a number > 0))"},
    {"root_not_object", "[1, 2]", "", "expected a JSON object (the case), got an array of 2 entries"},
    // types
    {"string_for_number", R"({"particle_spacing": "0.02"})", "/particle_spacing", R"(expected a number > 0, got string "0.02")"},
    {"number_for_bool", R"({"physics": {"shifting": 1}})", "/physics/shifting", "expected a boolean (true or false), got number 1"},
    {"string_for_bool", R"({"tank": {"open_top": "yes"}})", "/tank/open_top", R"(got string "yes")"},
    {"object_for_array", R"({"fluid_blocks": {"min": [0, 0], "max": [0.6, 0.3]}})", "/fluid_blocks", "got an object"},
    {"number_for_object", R"({"physics": 3})", "/physics", "expected an object, got number 3"},
    {"number_for_string", R"({"name": 7})", "/name", "expected a string, got number 7"},
    {"string_for_target_object", R"({"target": "small"})", "/target", "expected an object"},
    {"accuracy_target_unknown_metric", R"({"accuracy_target": {"front_rms": 0.1}})", "/accuracy_target/front_rms",
     R"(unknown key "front_rms")"},
    {"accuracy_target_negative", R"({"accuracy_target": {"noise": -1}})", "/accuracy_target/noise", "expected a number >= 0"},
    {"dimension_4", R"({"dimension": 4})", "/dimension", "expected an integer in [2, 3], got 4"},
    {"dimension_2_5", R"({"dimension": 2.5})", "/dimension", "expected an integer in [2, 3], got 2.5"},
    {"telemetry_interval_not_integer", R"({"telemetry": {"interval": 1.5}})", "/telemetry/interval", "expected an integer >= 1, got 1.5"},
    // vectors and geometry
    {"vector_too_long", R"({"gravity": [0, -9.81, 0]})", "/gravity", "expected an array of 2 numbers, got an array of 3 entries"},
    {"vector_too_short_3d", R"({"gravity": [0, -9.81]})", "/gravity", "expected an array of 3 numbers", true},
    {"vector_entry_not_number", R"({"tank": {"min": [0, "0"]}})", "/tank/min/1", R"(expected a number, got string "0")"},
    {"tank_min_not_below_max", R"({"tank": {"max": [0, 0.6]}})", "/tank/max/0", "expected a number > tank min[0] = 0, got 0"},
    {"block_above_tank", R"({"fluid_blocks": [{"min": [0, 0], "max": [0.6, 0.7]}]})", "/fluid_blocks/0/max/1", "<= tank max[1] = 0.6"},
    {"block_left_of_tank", R"({"fluid_blocks": [{"min": [-0.1, 0], "max": [0.6, 0.3]}]})", "/fluid_blocks/0/min/0", ">= tank min[0] = 0"},
    {"block_min_not_below_max", R"({"fluid_blocks": [{"min": [0.6, 0], "max": [0.6, 0.3]}]})", "/fluid_blocks/0/max/0", "expected a number > min[0] = 0.6"},
    {"block_thinner_than_spacing", R"({"fluid_blocks": [{"min": [0, 0], "max": [0.6, 0.01]}]})", "/fluid_blocks/0/max/1", "thinner than particle_spacing (0.02) along y"},
    {"blocks_overlap", R"({"fluid_blocks": [{"min": [0, 0], "max": [0.6, 0.3]}, {"min": [0.5, 0.1], "max": [1, 0.3]}]})", "/fluid_blocks/1", "overlaps /fluid_blocks/0"},
    {"fluid_blocks_empty", R"({"fluid_blocks": []})", "/fluid_blocks", "got an empty array"},
    {"spacing_too_coarse", R"({"particle_spacing": 0.2})", "/particle_spacing", "spacing too coarse for the tank"},
    {"spacing_zero", R"({"particle_spacing": 0})", "/particle_spacing", "expected a number > 0, got 0"},
    // fluid and time
    {"density_zero", R"({"fluid": {"density": 0}})", "/fluid/density", "expected a number > 0, got 0"},
    {"sound_speed_missing", R"({"fluid": {"sound_speed": null}})", "/fluid/sound_speed", R"(missing required key "sound_speed")"},
    {"sound_speed_string", R"({"fluid": {"sound_speed": "fast"}})", "/fluid/sound_speed", R"(expected a number > 0 (m/s) or an object {"factor", "reference_height"})"},
    {"sound_speed_factor_negative", R"({"fluid": {"sound_speed": {"factor": -10, "reference_height": 0.3}}})", "/fluid/sound_speed/factor", "expected a number > 0, got -10"},
    {"sound_speed_form_misspelt", R"({"fluid": {"sound_speed": {"factor": 10, "reference_hieght": 0.3}}})", "/fluid/sound_speed/reference_hieght", R"(did you mean "reference_height"?)"},
    {"sound_speed_mps_disagrees", R"({"fluid": {"sound_speed_mps": 30}})", "/fluid/sound_speed_mps", "must equal the resolved sound_speed (20)"},
    {"dt_negative", R"({"time": {"dt": -0.001}})", "/time/dt", "expected a number > 0, got -0.001"},
    {"dt_unknown_word", R"({"time": {"dt": "automatic"}})", "/time/dt", R"(expected "auto" or a number > 0, got string "automatic")"},
    {"cfl_zero", R"({"time": {"cfl": 0}})", "/time/cfl", "expected a number in (0, 1], got 0"},
    {"cfl_above_one", R"({"time": {"cfl": 1.5}})", "/time/cfl", "expected a number in (0, 1], got 1.5"},
    // physics and output
    {"alpha_negative", R"({"physics": {"alpha": -0.5}})", "/physics/alpha", "expected a number in [0, 1], got -0.5"},
    {"smoothing_ratio_out_of_range", R"({"physics": {"smoothing_ratio": 3.5}})", "/physics/smoothing_ratio", "expected a number in [1, 3], got 3.5"},
    {"wall_contact_out_of_range", R"({"physics": {"wall_contact": 0.5}})", "/physics/wall_contact", "expected a number in [0, 0.25], got 0.5"},
    {"delta_sph_above_one", R"({"physics": {"delta_sph": 1.5}})", "/physics/delta_sph", "in [0, 1]"},
    {"bad_kernel", R"({"physics": {"kernel": "gaussian"}})", "/physics/kernel", R"(expected one of "wendland_c2", "cubic_spline", got "gaussian")"},
    {"bad_wall", R"({"physics": {"wall": "sticky"}})", "/physics/wall", R"(expected one of "free_slip", "no_slip", got "sticky")"},
    {"snapshot_interval_negative", R"({"output": {"snapshot_interval": -1}})", "/output/snapshot_interval", "expected a number >= 0, got -1"},
    {"gauge_interval_zero", R"({"output": {"gauge_interval": 0}})", "/output/gauge_interval", "expected a number > 0, got 0"},
    // gauges
    {"gauges_not_array", R"({"gauges": {"name": "p"}})", "/gauges", "expected an array of gauges, got an object"},
    {"gauge_unknown_kind", R"({"gauges": [{"name": "g", "kind": "velocity"}]})", "/gauges/0/kind", R"(expected one of "front", "pressure", "elevation", "kinetic_energy", got "velocity")"},
    {"gauge_missing_position", R"({"gauges": [{"name": "p1", "kind": "pressure"}]})", "/gauges/0/position", R"(missing required key "position")"},
    {"gauge_key_of_another_kind", R"({"gauges": [{"name": "p1", "kind": "pressure", "position": [1, 0.1], "axis": 0}]})", "/gauges/0/axis", R"(unknown key "axis" for a "pressure" gauge)"},
    {"kinetic_energy_with_position", R"({"gauges": [{"name": "ke", "kind": "kinetic_energy", "position": [1, 0.1]}]})", "/gauges/0/position", "unknown key"},
    {"duplicate_gauge_names", R"({"gauges": [{"name": "p1", "kind": "kinetic_energy"}, {"name": "p1", "kind": "front"}]})", "/gauges/1/name", R"(duplicate gauge name "p1" (also at /gauges/0))"},
    {"gauge_name_with_space", R"({"gauges": [{"name": "p 1", "kind": "front"}]})", "/gauges/0/name", "letters, digits"},
    {"gauge_name_empty", R"({"gauges": [{"name": "", "kind": "front"}]})", "/gauges/0/name", "non-empty name"},
    {"pressure_gauge_outside_tank", R"({"gauges": [{"name": "p", "kind": "pressure", "position": [1.7, 0.1]}]})", "/gauges/0/position/0", "in [0, 1.6] (inside the tank along x), got 1.7"},
    {"front_axis_out_of_range", R"({"gauges": [{"name": "f", "kind": "front", "axis": 2}]})", "/gauges/0/axis", "expected an integer in [0, 1], got 2"},
    {"elevation_outside_tank", R"({"gauges": [{"name": "h", "kind": "elevation", "x": 2}]})", "/gauges/0/x", "in [0, 1.6]"},
    {"elevation_array_in_2d", R"({"gauges": [{"name": "h", "kind": "elevation", "x": [0.5, 0.1]}]})", "/gauges/0/x", "expected a number, got an array"},
    {"elevation_outside_width_3d", R"({"gauges": [{"name": "h", "kind": "elevation", "x": [0.5, 0.5]}]})", "/gauges/0/x/1", "in [0, 0.4] (inside the tank along z)", true},
    // decomposition, load balance, telemetry
    {"grid_wrong_length", R"({"decomposition": {"grid": [2, 2, 1]}})", "/decomposition/grid", R"(expected "auto" or an array of 2 integers >= 1, got an array of 3 entries)"},
    {"grid_wrong_length_3d", R"({"decomposition": {"grid": [2, 2]}})", "/decomposition/grid", "an array of 3 integers", true},
    {"grid_zero_entry", R"({"decomposition": {"grid": [2, 0]}})", "/decomposition/grid/1", "expected an integer >= 1, got 0"},
    {"grid_unknown_word", R"({"decomposition": {"grid": "manual"}})", "/decomposition/grid", R"(got string "manual")"},
    {"lb_measure_unknown", R"({"load_balance": {"measure": "walltime"}})", "/load_balance/measure", R"(got "walltime")"},
    {"lb_interval_zero", R"({"load_balance": {"interval": 0}})", "/load_balance/interval", "expected an integer >= 1, got 0"},
    {"lb_tolerance_negative", R"({"load_balance": {"tolerance": -0.1}})", "/load_balance/tolerance", "expected a number >= 0"},
    {"lb_initial_not_bool", R"({"load_balance": {"initial": "no"}})", "/load_balance/initial", "expected a boolean"},
};

// So that a failing row prints as its patch, not as bytes.
void PrintTo(const BadCase& row, std::ostream* out) { *out << row.name << ": " << row.patch; }

class CaseInvalid : public testing::TestWithParam<BadCase> {};

TEST_P(CaseInvalid, FirstProblemNamesPathAndExpectation) {
  const BadCase& row = GetParam();
  json doc = row.three_d ? base_case_3d() : base_case();
  doc.merge_patch(json::parse(row.patch));
  const auto problems = validate_case(doc);
  ASSERT_FALSE(problems.empty()) << "accepted: " << doc.dump();
  EXPECT_EQ(problems[0].path, row.path) << listing(problems);
  EXPECT_TRUE(contains(problems[0].message, row.message))
      << "want a message containing: " << row.message << "\ngot:\n" << listing(problems);
  EXPECT_THROW((void)parse_case(doc), CaseError);
}

INSTANTIATE_TEST_SUITE_P(CaseTable, CaseInvalid, testing::ValuesIn(kBadCases),
                         [](const testing::TestParamInfo<BadCase>& row) { return std::string(row.param.name); });

// ---------------------------------------------------------------------------------------------
// Overrides

TEST(CaseOverride, CreatesMissingObjects) {
  json doc = base_case();
  apply_override(doc, "physics.alpha=0.02");
  EXPECT_EQ(doc["physics"], json({{"alpha", 0.02}}));
  EXPECT_DOUBLE_EQ(parse_case(doc).alpha, 0.02);

  json empty = json::object();
  apply_override(empty, "a.b.c=1");
  EXPECT_EQ(empty, json::parse(R"({"a": {"b": {"c": 1}}})"));
}

TEST(CaseOverride, MisspeltKeyIsCreatedAndThenRefusedByValidation) {
  json doc = base_case();
  apply_override(doc, "physics.aplha=0.02");
  const auto problems = validate_case(doc);
  ASSERT_EQ(problems.size(), 1u) << listing(problems);
  EXPECT_EQ(problems[0].path, "/physics/aplha");
}

TEST(CaseOverride, NumericSegmentsIndexArrays) {
  json doc = base_case();
  apply_override(doc, "fluid_blocks.0.max.1=0.25");
  EXPECT_EQ(doc["fluid_blocks"][0]["max"], json({0.6, 0.25}));
  EXPECT_DOUBLE_EQ(parse_case(doc).fluid_blocks[0].max[1], 0.25);
}

TEST(CaseOverride, ValueIsJsonWhenItParsesElseAString) {
  json doc = base_case();
  apply_override(doc, "time.end=2");
  EXPECT_TRUE(doc["time"]["end"].is_number_integer());
  apply_override(doc, "physics.shifting=false");
  EXPECT_EQ(doc["physics"]["shifting"], false);
  apply_override(doc, "decomposition.grid=[2,1]");
  EXPECT_EQ(doc["decomposition"]["grid"], json({2, 1}));
  apply_override(doc, "physics.kernel=cubic_spline");  // not JSON: a string
  EXPECT_EQ(doc["physics"]["kernel"], "cubic_spline");
  apply_override(doc, "name=\"2\"");  // quoted: the string "2", not the number
  EXPECT_EQ(doc["name"], "2");
  apply_override(doc, "description=a=b c");  // only the first '=' separates
  EXPECT_EQ(doc["description"], "a=b c");
  apply_override(doc, "name=");
  EXPECT_EQ(doc["name"], "");
  EXPECT_TRUE(validate_case(doc).empty()) << listing(validate_case(doc));
}

TEST(CaseOverride, MalformedOverridesNameTheKeyAndLeaveTheDocumentAlone) {
  struct Row {
    const char* text;
    const char* path;
    const char* message;
  };
  const Row rows[] = {
      {"time.end", "/time/end", "expected KEY=VALUE"},
      {"=3", "", "empty KEY"},
      {"time..end=1", "/time//end", "empty segment"},
      {"time.end.x=1", "/time/end/x", "cannot index into /time/end, which is number 1"},
      {"fluid_blocks.3.min.0=0", "/fluid_blocks/3/min/0", "index 3 is out of range: /fluid_blocks has 1 entries"},
      {"fluid_blocks.first.min=0", "/fluid_blocks/first/min", R"(expected an index, got "first")"},
      {"fluid_blocks.-1=0", "/fluid_blocks/-1", "expected an index"},
  };
  for (const Row& row : rows) {
    json doc = base_case();
    const CaseError e = thrown_by([&] { apply_override(doc, row.text); });
    ASSERT_EQ(e.problems().size(), 1u) << row.text;
    EXPECT_EQ(e.problems()[0].path, row.path) << row.text;
    EXPECT_TRUE(contains(e.problems()[0].message, "--set")) << e.what();
    EXPECT_TRUE(contains(e.problems()[0].message, row.message)) << e.what();
    EXPECT_EQ(doc, base_case()) << row.text;
  }
}

// ---------------------------------------------------------------------------------------------
// Files

TEST(CaseLoad, ReadsAFileAndAppliesOverridesInOrder) {
  const TempFile file("ok", base_case().dump(2));
  const CaseConfig cfg = load_case(file.path, {"time.end=2", "physics.alpha=0.05", "time.end=3"});
  EXPECT_DOUBLE_EQ(cfg.time_end, 3);
  EXPECT_DOUBLE_EQ(cfg.alpha, 0.05);
  EXPECT_EQ(cfg.resolved["time"]["end"], 3);
}

TEST(CaseLoad, OverrideProblemsAreCaseErrors) {
  const TempFile file("override", base_case().dump());
  const CaseError e = thrown_by([&] { (void)load_case(file.path, {"physics.alpha=2"}); });
  EXPECT_STREQ(e.what(), "/physics/alpha: expected a number in [0, 1], got 2");
}

TEST(CaseLoad, MissingFileIsAProblemAtTheRoot) {
  const std::filesystem::path missing = std::filesystem::path(testing::TempDir()) / "sph_case_no_such_file.json";
  const CaseError e = thrown_by([&] { (void)load_case(missing); });
  ASSERT_EQ(e.problems().size(), 1u);
  EXPECT_EQ(e.problems()[0].path, "");
  EXPECT_EQ(e.problems()[0].message, "cannot read " + missing.string());
  EXPECT_TRUE(std::string(e.what()).starts_with("(root): cannot read ")) << e.what();
}

TEST(CaseLoad, DirectoryIsNotACaseFile) {
  const CaseError e = thrown_by([&] { (void)load_case(testing::TempDir()); });
  EXPECT_TRUE(contains(e.what(), "it is a directory")) << e.what();
}

TEST(CaseLoad, SyntaxErrorNamesTheBytePosition) {
  const std::string text = "{\n  \"dimension\": 2,\n  \"particle_spacing\": ,\n}\n";
  const TempFile file("syntax", text);
  const CaseError e = thrown_by([&] { (void)load_case(file.path); });
  ASSERT_EQ(e.problems().size(), 1u);
  EXPECT_EQ(e.problems()[0].path, "");
  // nlohmann counts bytes from 1: the offending ',' is byte find(",\n}") + 1.
  const std::string byte = std::to_string(text.find(",\n}") + 1);
  EXPECT_TRUE(contains(e.problems()[0].message, "invalid JSON in " + file.path.string() + " at byte " + byte + ": "))
      << e.what();
  EXPECT_TRUE(contains(e.problems()[0].message, "line 3, column 23")) << e.what();
}

TEST(CaseLoad, DuplicateKeysAreRefusedWithTheirPath) {
  json doc = base_case();
  doc["gauges"] = json::parse(R"([{"name": "a", "kind": "front"}, {"name": "b", "kind": "front"}])");
  std::string text = doc.dump();
  // A hand-edited file that says "name" twice in the second gauge: JSON parsers keep one silently.
  const std::string second = R"({"kind":"front","name":"b"})";
  ASSERT_NE(text.find(second), std::string::npos) << text;
  text.replace(text.find(second), second.size(), R"({"kind":"front","name":"b","name":"c"})");
  const TempFile file("duplicate", text);
  const CaseError e = thrown_by([&] { (void)load_case(file.path); });
  ASSERT_EQ(e.problems().size(), 1u) << e.what();
  EXPECT_EQ(e.problems()[0].path, "/gauges/1/name");
  EXPECT_TRUE(contains(e.problems()[0].message, R"(duplicate key "name")")) << e.what();
}

// ---------------------------------------------------------------------------------------------
// The schema and the validator describe the same contract

json load_schema() {
  std::ifstream in(std::string(SPH_SOURCE_DIR) + "/schemas/case.schema.json");
  return json::parse(in);
}

// A schema node with a local "$ref" ("#/$defs/...") followed.
const json& deref(const json& schema, const json& node) {
  if (!node.contains("$ref")) return node;
  return schema.at(json::json_pointer(node["$ref"].get<std::string>().substr(1)));
}

// Properties a node allows: its own, plus those that its allOf/if/then branches add (gauges).
json allowed_properties(const json& schema, const json& node) {
  json properties = node.value("properties", json::object());
  for (const auto& branch : node.value("allOf", json::array())) {
    if (!branch.contains("then")) continue;
    const json added = deref(schema, branch["then"]).value("properties", json::object());
    for (const auto& [key, sub] : added.items())
      if (!properties.contains(key)) properties[key] = sub;
  }
  return properties;
}

// Every key the validator resolves is in the schema, and every schema default is the one resolved.
void expect_resolved_agrees(const json& schema, const json& node_schema, const json& resolved, const std::string& path) {
  const json& s = deref(schema, node_schema);
  if (resolved.is_array() && s.contains("items")) {
    for (std::size_t i = 0; i < resolved.size(); ++i)
      expect_resolved_agrees(schema, s["items"], resolved[i], path + "/" + std::to_string(i));
    return;
  }
  if (!resolved.is_object() || !s.contains("properties")) return;
  const json properties = allowed_properties(schema, s);
  for (const auto& [key, value] : resolved.items()) {
    if (!properties.contains(key)) {
      ADD_FAILURE() << path << "/" << key << " is resolved but the schema has no such property";
      continue;
    }
    expect_resolved_agrees(schema, properties[key], value, path + "/" + key);
  }
  for (const auto& [key, sub] : s["properties"].items()) {
    if (!sub.contains("default")) continue;
    EXPECT_TRUE(resolved.contains(key)) << path << "/" << key << " has a schema default but is not resolved";
    if (resolved.contains(key)) {
      EXPECT_EQ(resolved[key], sub["default"]) << path << "/" << key;
    }
  }
}

TEST(CaseSchema, ResolvedKeysAndDefaultsMatchTheSchema) {
  const json schema = load_schema();
  json doc = base_case_3d();
  doc["name"] = "n";
  doc["description"] = "d";
  doc["target"] = {{"metric", "front_rms"}};
  doc["gauges"] = json::parse(R"([{"name": "f", "kind": "front"}, {"name": "p", "kind": "pressure", "position": [1, 0, 0]},
                                  {"name": "h", "kind": "elevation", "x": [1, 0]}, {"name": "k", "kind": "kinetic_energy"}])");
  expect_resolved_agrees(schema, schema, parse_case(doc).resolved, "");
}

// The minimal case holds exactly the schema's required keys at every level, and removing any of
// them is reported by the validator as missing at that key's path.
void expect_required_agrees(const json& schema, const json& node_schema, const json& doc, const std::string& path) {
  const json& s = deref(schema, node_schema);
  const json node = doc.at(json::json_pointer(path));
  if (node.is_array() && s.contains("items")) {
    for (std::size_t i = 0; i < node.size(); ++i) expect_required_agrees(schema, s["items"], doc, path + "/" + std::to_string(i));
    return;
  }
  if (!node.is_object()) return;
  std::set<std::string> keys, required;
  for (const auto& [key, value] : node.items()) keys.insert(key);
  for (const auto& key : s.value("required", json::array())) required.insert(key.get<std::string>());
  EXPECT_EQ(keys, required) << "at " << (path.empty() ? "(root)" : path);
  for (const auto& key : keys) {
    json without = doc;
    without.at(json::json_pointer(path)).erase(key);
    const auto problems = validate_case(without);
    const bool reported = std::any_of(problems.begin(), problems.end(), [&](const CaseProblem& p) {
      return p.path == path + "/" + key && contains(p.message, "missing required key");
    });
    EXPECT_TRUE(reported) << "removing " << path << "/" << key << " gave:\n" << listing(problems);
    if (s.contains("properties") && s["properties"].contains(key))
      expect_required_agrees(schema, s["properties"][key], doc, path + "/" + key);
  }
}

TEST(CaseSchema, RequiredKeysMatchTheSchema) {
  const json schema = load_schema();
  expect_required_agrees(schema, schema, base_case(), "");
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// validate_case(doc, ranks, limits): the checks against the run, made before anything is built.
// Every refusal names its JSON path.

#include "physics/solver.hpp"

namespace {

using sph::io::estimate_resources;
using sph::io::ValidationLimits;

json shipped(const std::string& name) {
  std::ifstream in(std::string(SPH_SOURCE_DIR) + "/engine/cases/" + name + ".json");
  return json::parse(in);
}

// The one problem at `path`, failing the test when there is not exactly one problem.
CaseProblem only_problem(const std::vector<CaseProblem>& problems, const std::string& path) {
  EXPECT_EQ(problems.size(), 1u) << listing(problems);
  if (problems.empty()) return {};
  EXPECT_EQ(problems.front().path, path) << listing(problems);
  return problems.front();
}

TEST(CaseRun, ValidCasesPassAtSeveralRankCountsWithoutALimit) {
  for (const json& doc : {base_case(), base_case_3d(), shipped("dam_break_2d"), shipped("dam_break_3d")})
    for (const int ranks : {1, 2, 3, 4, 6})
      EXPECT_TRUE(validate_case(doc, ranks, {}).empty()) << ranks << " ranks\n" << listing(validate_case(doc, ranks, {}));
}

TEST(CaseRun, DocumentProblemsComeFirstAndAlone) {
  json doc = base_case();
  doc["physics"]["alpha"] = -1;
  doc["decomposition"]["grid"] = {2, 1};  // would also be wrong at 1 rank, but the case is invalid
  EXPECT_EQ(only_problem(validate_case(doc, 1, {}), "/physics/alpha").path, "/physics/alpha");
}

TEST(CaseRun, RankCountBelowOneIsRefused) {
  const auto p = only_problem(validate_case(base_case(), 0, {}), "");
  EXPECT_TRUE(contains(p.message, "at least 1 rank")) << p.message;
}

TEST(CaseRun, GridMustMatchTheRanks) {
  json doc = base_case();
  doc["decomposition"]["grid"] = {2, 1};
  EXPECT_TRUE(validate_case(doc, 2, {}).empty()) << listing(validate_case(doc, 2, {}));
  for (const int ranks : {1, 3}) {
    const auto p = only_problem(validate_case(doc, ranks, {}), "/decomposition/grid");
    EXPECT_TRUE(contains(p.message, "a grid of 2 subdomains needs 2 ranks, the run has " + std::to_string(ranks))) << p.message;
  }
  json doc3 = base_case_3d();
  doc3["decomposition"]["grid"] = {2, 2, 1};
  EXPECT_TRUE(validate_case(doc3, 4, {}).empty());
  EXPECT_TRUE(contains(only_problem(validate_case(doc3, 3, {}), "/decomposition/grid").message, "needs 4 ranks"));
}

TEST(CaseRun, BoundsAreCheckedAgainstTheGridAndTheDomain) {
  json doc = base_case();
  doc["decomposition"]["grid"] = {2, 1};
  doc["decomposition"]["bounds"]["x"] = {0.8};
  EXPECT_TRUE(validate_case(doc, 2, {}).empty()) << listing(validate_case(doc, 2, {}));
  doc["decomposition"]["bounds"]["x"] = {5.0};  // outside the lattice
  EXPECT_TRUE(contains(only_problem(validate_case(doc, 2, {}), "/decomposition/bounds").message, "inside the domain"));
  doc["decomposition"]["bounds"]["x"] = {0.5, 0.8};  // two boundaries for two columns
  EXPECT_TRUE(contains(only_problem(validate_case(doc, 2, {}), "/decomposition/bounds").message, "needs 1 entries"));
  // With "auto" the grid comes from the rank count: one x boundary fits 2 ranks (2 x 1), not 1.
  json autod = base_case();
  autod["decomposition"]["bounds"]["x"] = {0.8};
  EXPECT_TRUE(validate_case(autod, 2, {}).empty()) << listing(validate_case(autod, 2, {}));
  EXPECT_TRUE(contains(only_problem(validate_case(autod, 1, {}), "/decomposition/bounds").message, "needs 0 entries"));
}

TEST(CaseRun, FixedDtIsCheckedAgainstItsBound) {
  json doc = base_case();
  const double bound = sph::io::fixed_dt_bound(parse_case(doc));
  ASSERT_GT(bound, 0);
  doc["time"]["dt"] = 0.999 * bound;
  EXPECT_TRUE(validate_case(doc, 1, {}).empty()) << listing(validate_case(doc, 1, {}));
  doc["time"]["dt"] = 1.001 * bound;
  const auto p = only_problem(validate_case(doc, 2, {}), "/time/dt");
  EXPECT_TRUE(contains(p.message, "exceeds the stability bound")) << p.message;
  EXPECT_TRUE(contains(p.message, "acoustic CFL bound 0.5*h/c0")) << p.message;
}

// The engine's bound and the solver's are one formula: the same number and the same name for the
// acoustic and body-force limits, in 2D and 3D.
TEST(CaseRun, FixedDtBoundEqualsTheSolversBound) {
  struct Variant {
    json doc;
    std::string limit;
  };
  std::vector<Variant> variants;
  variants.push_back({base_case(), "acoustic"});
  variants.push_back({base_case_3d(), "acoustic"});
  // (With alpha <= 1 the viscous limit, (D + 2) h / (4 alpha c0), never undercuts the acoustic one.)
  json slow = base_case();
  slow["fluid"]["sound_speed"] = 0.2;
  slow["physics"]["alpha"] = 1.0;
  variants.push_back({slow, "body-force"});
  json body = base_case_3d();
  body["fluid"]["sound_speed"] = 0.5;
  body["gravity"] = {0, -1000, 0};
  body["physics"]["alpha"] = 0;
  variants.push_back({body, "body-force"});
  for (const auto& v : variants) {
    const CaseConfig cfg = parse_case(v.doc);
    std::string mine, solvers;
    const double a = sph::io::fixed_dt_bound(cfg, &mine);
    const double b = cfg.dimension == 2 ? sph::Solver<2>(cfg).fixed_dt_bound(&solvers) : sph::Solver<3>(cfg).fixed_dt_bound(&solvers);
    EXPECT_EQ(a, b) << v.doc.dump();
    EXPECT_EQ(mine, solvers);
    EXPECT_TRUE(contains(mine, v.limit)) << mine;
  }
}

// The estimate's particle counts are the solver's, for every shipped case and for an open top,
// several blocks, a wider kernel and 3D.
TEST(CaseRun, EstimatedCountsAreTheSolversCounts) {
  std::vector<json> docs;
  for (const char* name : {"dam_break_2d", "still_water_2d", "martin_moyce_2d"}) {
    json d = shipped(name);
    d["particle_spacing"] = 0.04;
    docs.push_back(d);
  }
  json d3 = shipped("dam_break_3d");
  d3["particle_spacing"] = 0.1;
  docs.push_back(d3);
  json open = base_case();
  open["tank"]["open_top"] = true;
  open["physics"]["smoothing_ratio"] = 2.0;
  open["fluid_blocks"].push_back({{"min", {1.0, 0.0}}, {"max", {1.5, 0.13}}});
  docs.push_back(open);
  json open3 = base_case_3d();
  open3["tank"]["open_top"] = true;
  open3["particle_spacing"] = 0.03;
  docs.push_back(open3);
  for (const json& doc : docs) {
    const CaseConfig cfg = parse_case(doc);
    const auto e = estimate_resources(cfg, 1);
    std::uint64_t fluid = 0, ghost = 0;
    if (cfg.dimension == 2) {
      const sph::Solver<2> s(cfg);
      fluid = s.n_fluid(), ghost = s.n_ghost();
    } else {
      const sph::Solver<3> s(cfg);
      fluid = s.n_fluid(), ghost = s.n_ghost();
    }
    EXPECT_EQ(e.n_fluid, fluid) << doc.dump();
    EXPECT_EQ(e.n_ghost, ghost) << doc.dump();
    EXPECT_GT(e.bytes, 0u);
    EXPECT_EQ(e.snapshot_bytes, fluid * 8 * (2 + 2 * cfg.dimension + 1) + 64 * 1024);
  }
}

TEST(CaseRun, MemoryAboveTheLimitIsRefusedNamingParticlesGiBAndTheLimit) {
  json doc = shipped("dam_break_2d");
  doc["particle_spacing"] = 0.01;
  const auto e1 = estimate_resources(parse_case(doc), 1);
  const auto e2 = estimate_resources(parse_case(doc), 2);
  // Every rank builds the whole case first: two ranks need more than one, less than twice.
  EXPECT_GT(e2.bytes, e1.bytes);
  EXPECT_LT(e2.bytes, 2 * e1.bytes);
  EXPECT_EQ(e1.bytes, e1.bytes_per_rank);
  ValidationLimits limits;
  limits.max_memory_bytes = (e1.bytes + e2.bytes) / 2;
  limits.memory_limit_name = "--max-memory";
  EXPECT_TRUE(validate_case(doc, 1, limits).empty()) << listing(validate_case(doc, 1, limits));
  const auto p = only_problem(validate_case(doc, 2, limits), "/particle_spacing");
  // 5.366 m at 0.01 m is 536.6 spacings: the walls' rows take 537 points (physics/wall_lattice.hpp)
  EXPECT_TRUE(contains(p.message, "particles (20000 fluid, 5058 ghost)")) << p.message;
  EXPECT_TRUE(contains(p.message, "GiB of memory (2 ranks)")) << p.message;
  EXPECT_TRUE(contains(p.message, "more than the limit of")) << p.message;
  EXPECT_TRUE(contains(p.message, "(--max-memory)")) << p.message;
  limits.max_memory_bytes = 0;  // no memory check
  EXPECT_TRUE(validate_case(doc, 64, limits).empty());
}

// The 3D dam break at 0.001 m is 2e9 fluid particles: refused under a 4 GiB limit and under what
// this machine has, before anything is allocated.
TEST(CaseRun, ThreeDimensionalDamBreakAtOneMillimetreIsRefused) {
  json doc = shipped("dam_break_3d");
  doc["particle_spacing"] = 0.001;
  const auto e = estimate_resources(parse_case(doc), 1);
  EXPECT_EQ(e.n_fluid, 2000000000u);
  EXPECT_GT(e.bytes, std::uint64_t{1000} << 30);  // terabytes
  ValidationLimits limits{std::uint64_t{4} << 30, "--max-memory"};
  const auto p = only_problem(validate_case(doc, 1, limits), "/particle_spacing");
  EXPECT_TRUE(contains(p.message, "2e+09 fluid")) << p.message;
  EXPECT_TRUE(contains(p.message, "limit of 4 GiB (--max-memory)")) << p.message;
  const std::uint64_t avail = sph::io::available_memory_bytes();
  ASSERT_GT(avail, 0u) << "MemAvailable unreadable";
  EXPECT_FALSE(validate_case(doc, 1, {avail, "MemAvailable"}).empty());
}

// Counts beyond what the solver's 32-bit indices hold are refused even without a memory limit, and
// absurd spacings do not overflow.
TEST(CaseRun, ParticleCountsBeyondTheIndexRangeAreRefused) {
  json doc = shipped("dam_break_3d");
  for (const double dx : {2e-4, 1e-7}) {
    doc["particle_spacing"] = dx;
    const auto p = only_problem(validate_case(doc, 1, {}), "/particle_spacing");
    EXPECT_TRUE(contains(p.message, "more than the 4e9 particles")) << p.message;
  }
}

}  // namespace

namespace {

// The domain the validator divides is the solver's lattice interior to the bit: a boundary one
// ulp inside either end passes, one on the end is refused (as the Decomposition the run builds
// would refuse it), for a closed and an open tank in 2D and 3D.
TEST(CaseRun, BoundsDomainIsTheSolversLatticeToTheBit) {
  json open3 = base_case_3d();
  open3["tank"]["open_top"] = true;
  for (json doc : {base_case(), base_case_3d(), open3}) {
    const CaseConfig cfg = parse_case(doc);
    double lo[3] = {}, hi[3] = {};
    const int d = cfg.dimension;
    if (d == 2) {
      const sph::Solver<2> s(cfg);
      for (int a = 0; a < 2; ++a) lo[a] = s.lattice_lo(a), hi[a] = s.lattice_hi(a);
    } else {
      const sph::Solver<3> s(cfg);
      for (int a = 0; a < 3; ++a) lo[a] = s.lattice_lo(a), hi[a] = s.lattice_hi(a);
    }
    const char* names[3] = {"x", "y", "z"};
    for (int a = 0; a < d; ++a) {
      json grid = json::array();
      for (int b = 0; b < d; ++b) grid.push_back(b == a ? 2 : 1);
      doc["decomposition"] = {{"grid", grid}};
      for (const double v : {std::nextafter(lo[a], hi[a]), std::nextafter(hi[a], lo[a])}) {
        doc["decomposition"]["bounds"] = {{names[a], {v}}};
        EXPECT_TRUE(validate_case(doc, 2, {}).empty()) << names[a] << " = " << v << "\n" << listing(validate_case(doc, 2, {}));
      }
      for (const double v : {lo[a], hi[a]}) {
        doc["decomposition"]["bounds"] = {{names[a], {v}}};
        only_problem(validate_case(doc, 2, {}), "/decomposition/bounds");
      }
    }
  }
}

}  // namespace
