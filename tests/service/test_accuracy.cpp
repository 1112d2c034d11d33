// The service's accuracy metrics (service/accuracy.cpp) against their reference implementation,
// tests/validation/metrics.py (run_metrics, without the snapshot's particle order), on the same
// gauges.csv and resolved case: every metric present in one is present in the other, and each
// number agrees within 1e-9. The gauges are synthetic but shaped like a run's (a front running
// to the far wall, an impact and plateau on the wall sensors with deterministic noise, a dry
// then wet run-up with empty and "nan" cells, a still-water tank), so that every branch of the
// metrics is taken. Then the same through GET /api/v1/cases/{id}/accuracy, live and whole.
// Needs /usr/bin/python3 with numpy (Debian's python3-numpy) and ../shared/reference.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "accuracy.hpp"
#include "support.hpp"

namespace {

using namespace svc_test;
using sph::service::accuracy_curves;
using sph::service::accuracy_metrics;
using sph::service::load_references;
using sph::service::parse_csv;

const fs::path k_refs = fs::path(SPH_TEST_SOURCE_DIR) / ".." / "shared" / "reference";

json read_json(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

void write_text(const fs::path& p, const std::string& text) {
  std::ofstream out(p, std::ios::binary);
  out << text;
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

bool have_numpy() {
  return std::system("/usr/bin/python3 -c 'import numpy' >/dev/null 2>&1") == 0;
}

// metrics.run_metrics(run) as JSON (NaN as null), run by /usr/bin/python3 on `run` (summary.json
// with resolved_case, gauges.csv).
json python_metrics(const fs::path& run) {
  const fs::path script = run / "run_metrics.py";
  write_text(script,
             "import json, math, sys\n"
             "sys.path.insert(0, sys.argv[2])\n"
             "import metrics\n"
             "def clean(x):\n"
             "    if isinstance(x, float) and not math.isfinite(x): return None\n"
             "    if isinstance(x, dict): return {k: clean(v) for k, v in x.items()}\n"
             "    if isinstance(x, (list, tuple)): return [clean(v) for v in x]\n"
             "    return x\n"
             "print(json.dumps(clean(metrics.run_metrics(sys.argv[1]))))\n");
  const std::string cmd = "SPH_SHARED_DIR='" + (fs::path(SPH_TEST_SOURCE_DIR) / ".." / "shared").string() +
                          "' /usr/bin/python3 -W ignore '" + script.string() + "' '" + run.string() + "' '" +
                          (fs::path(SPH_TEST_SOURCE_DIR) / "tests" / "validation").string() + "' > '" +
                          (run / "py.json").string() + "'";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  return json::parse(read_text(run / "py.json"), nullptr, false);
}

// Same keys, numbers within 1e-9, nulls where the other has nulls.
void expect_same(const json& cpp, const json& py, const std::string& path = "") {
  if (py.is_number() && cpp.is_number()) {
    EXPECT_NEAR(cpp.get<double>(), py.get<double>(), 1e-9) << path;
    return;
  }
  ASSERT_EQ(cpp.type_name(), std::string(py.type_name())) << path << ": C++ " << cpp.dump() << ", Python " << py.dump();
  if (py.is_object()) {
    for (const auto& [k, v] : py.items()) {
      ASSERT_TRUE(cpp.contains(k)) << path << "/" << k << " missing in C++ (Python: " << v.dump() << ")";
      expect_same(cpp[k], v, path + "/" + k);
    }
    for (const auto& [k, v] : cpp.items()) EXPECT_TRUE(py.contains(k)) << path << "/" << k << " only in C++: " << v.dump();
  } else if (py.is_array()) {
    ASSERT_EQ(cpp.size(), py.size()) << path;
    for (std::size_t i = 0; i < py.size(); ++i) expect_same(cpp[i], py[i], path + "/" + std::to_string(i));
  } else {
    EXPECT_EQ(cpp, py) << path;
  }
}

// Deterministic noise in [-0.5, 0.5).
struct Lcg {
  std::uint64_t s = 12345;
  double operator()() {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<double>(s >> 11) / 9007199254740992.0 - 0.5;
  }
};

std::string fmt(double x) {
  char b[40];
  std::snprintf(b, sizeof b, "%.12g", x);
  return b;
}

// gauges.csv of a collapsing column (the case's column height H, toe and far wall) up to t_end.
std::string dam_break_gauges(const json& c, double t_end, double dt) {
  const json& b = c["fluid_blocks"][0];
  const double H = b["max"][1].get<double>() - b["min"][1].get<double>(), toe = b["max"][0].get<double>();
  const double wall = c["tank"]["max"][0].get<double>();
  const double g = 9.81, rho = c["fluid"]["density"].get<double>(), s = std::sqrt(g / H);
  std::vector<std::string> names = {"t"};
  for (const auto& gg : c["gauges"]) names.push_back(gg["name"].get<std::string>());
  std::string out;
  for (std::size_t k = 0; k < names.size(); ++k) out += (k ? "," : "") + names[k];
  out += "\n";
  Lcg noise;
  const int rows = static_cast<int>(std::lround(t_end / dt));
  for (int i = 0; i <= rows; ++i) {
    const double t = i * dt, ts = t * s;
    out += fmt(t);
    for (const auto& gg : c["gauges"]) {
      const std::string kind = gg["kind"], name = gg["name"];
      std::string cell;
      if (kind == "front") {
        cell = fmt(std::min(wall, toe + H * (2.1 * ts - 1.1 + 1.1 * std::exp(-ts)) + 0.002 * noise()));
      } else if (kind == "pressure") {
        const double z = gg["position"][1].get<double>() / H;
        double f = 0;
        if (ts > 2.35)
          f = (0.9 - z) * 0.55 * (1 - std::exp(-(ts - 2.35) * 3)) + 1.4 * std::exp(-std::pow((ts - 2.55) / 0.08, 2)) +
              0.3 * std::sin(4 * ts) * std::exp(-(ts - 2.35) / 3);
        cell = fmt(rho * g * H * (f + 0.06 * noise()));
      } else if (kind == "elevation") {
        if (ts < 2.3)
          cell = i % 2 ? "" : "nan";  // dry: both spellings of "no fluid here"
        else
          cell = fmt(H * (0.4 + 0.5 * std::sin(0.9 * (ts - 2.3)) + 0.01 * noise()));
      } else {
        cell = fmt(5000 * std::exp(-t) * (1 + 0.01 * noise()));
      }
      out += "," + cell;
    }
    out += "\n";
  }
  return out;
}

std::string still_water_gauges(const json& c, double t_end, double dt) {
  const double g = 9.81, h = 0.5, rho = 1000;
  std::string out = "t,p_bottom,p_mid,surface,kinetic_energy\n";
  Lcg noise;
  const int rows = static_cast<int>(std::lround(t_end / dt));
  (void)c;
  for (int i = 0; i <= rows; ++i) {
    const double t = i * dt;
    out += fmt(t) + "," + fmt(rho * g * h * (1.004 + 0.01 * std::sin(7 * t) * std::exp(-t) + 0.002 * noise())) + "," +
           fmt(rho * g * h * 0.5 * (1 + 0.003 * noise())) + "," + fmt(h + 0.0004 * std::sin(3 * t) + 0.0001 * noise()) +
           "," + fmt(2 * std::exp(-3 * t)) + "\n";
  }
  return out;
}

// A run folder for metrics.py: summary.json {resolved_case}, gauges.csv.
fs::path make_run(const TempDir& tmp, const std::string& name, const json& resolved, const std::string& gauges) {
  const fs::path run = tmp.path / name;
  fs::create_directories(run);
  write_text(run / "summary.json", json{{"status", "completed"}, {"resolved_case", resolved}}.dump());
  write_text(run / "gauges.csv", gauges);
  return run;
}

json shipped(const char* name) { return read_json(fs::path(SPH_TEST_SOURCE_DIR) / "engine" / "cases" / name); }

class Accuracy : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(k_refs / "dambreak_front_martin_moyce_n2-2_table2.csv")) GTEST_SKIP() << "no " << k_refs;
    if (!have_numpy()) GTEST_SKIP() << "no /usr/bin/python3 with numpy";
    refs = load_references(k_refs);
  }
  void compare(const std::string& name, const json& resolved, const std::string& gauges,
               const std::vector<std::string>& expect_keys) {
    const fs::path run = make_run(tmp, name, resolved, gauges);
    const json py = python_metrics(run);
    ASSERT_TRUE(py.is_object()) << read_text(run / "py.json");
    const json cpp = accuracy_metrics(resolved, parse_csv(read_text(run / "gauges.csv"), true), refs);
    for (const auto& k : expect_keys) EXPECT_TRUE(py.contains(k)) << name << ": the synthetic data miss " << k;
    expect_same(cpp, py, name);
  }
  TempDir tmp;
  sph::service::References refs;
};

TEST_F(Accuracy, DamBreakMatchesMetricsPy) {
  const json c = shipped("dam_break_2d.json");
  compare("dam_break", c, dam_break_gauges(c, 2.0, 0.005),
          {"front_rms_H", "front_lead_H", "front_points", "plateau", "plateau_err", "noise", "hf_energy", "impact_time",
           "impact_time_err", "impact_peak_err", "p_rms_marrone", "p_rms_marrone_low", "p_min", "p_max", "profile",
           "profile_gradient", "plateau_0267H_err_marrone", "impact_peak_001H", "runup_max", "runup_max_time", "runup"});
}

TEST_F(Accuracy, ShortDamBreakLeavesOutTheLaterWindowsAsMetricsPy) {
  // t sqrt(g/H) reaches 2.8 only: no plateau, no profile, an impact and part of Marrone's window.
  const json c = shipped("dam_break_2d.json");
  compare("short", c, dam_break_gauges(c, 0.9, 0.004), {"front_rms_H", "impact_time", "p_rms_marrone"});
  const json m = accuracy_metrics(c, parse_csv(dam_break_gauges(c, 0.9, 0.004), true), refs);
  EXPECT_FALSE(m.contains("plateau"));
  EXPECT_FALSE(m.contains("profile"));
}

TEST_F(Accuracy, StillWaterMatchesMetricsPy) {
  const json c = shipped("still_water_2d.json");
  compare("still", c, still_water_gauges(c, 2.0, 0.01), {"hydrostatic_err", "surface_drift_dx"});
}

TEST_F(Accuracy, MartinMoyceColumnMatchesMetricsPy) {
  json c = shipped("martin_moyce_2d.json");
  // Its gauges, whatever they are, from the dam break generator (front and any pressure/elevation).
  compare("mm", c, dam_break_gauges(c, 1.2, 0.005), {"front_rms_H"});
}

// A run's first gauge row alone (the page asks while the run starts): no running mean, no
// throw (ui.compare once got a 422 there), only the metrics one row can give.
TEST_F(Accuracy, OneGaugeRowAnswersWithoutTheRunningMeans) {
  const json c = shipped("dam_break_2d.json");
  const std::string all = dam_break_gauges(c, 0.01, 0.005);
  const std::string one = all.substr(0, all.find('\n', all.find('\n') + 1) + 1);
  const auto g = parse_csv(one, true);
  ASSERT_EQ(g.rows, 1u);
  json m;
  EXPECT_NO_THROW(m = accuracy_metrics(c, g, refs));
  EXPECT_FALSE(m.contains("p_min"));
  EXPECT_FALSE(m.contains("impact_peak_001H"));
}

// The front curve the page draws: the run in front_metrics' scaling (d/H against t √(g/H)), at
// most max_points of it with the last row, and Martin & Moyce's table as metrics.py reads it.
TEST_F(Accuracy, FrontCurveIsTheMetricsScaling) {
  const json c = shipped("dam_break_2d.json");
  const auto g = parse_csv(dam_break_gauges(c, 1.0, 0.004), true);
  const auto& b = c["fluid_blocks"][0];
  const double H = b["max"][1].get<double>() - b["min"][1].get<double>(), toe = b["max"][0].get<double>();
  const double s = std::sqrt(9.81 / H);
  const json all = accuracy_curves(c, g, refs, g.rows);
  ASSERT_EQ(all.size(), 1u);
  const json& f = all[0];
  EXPECT_EQ(f["name"], "front");
  ASSERT_EQ(f["run"].size(), g.rows);
  for (std::size_t i = 0; i < g.rows; i += 37) {
    EXPECT_NEAR(f["run"][i][0].get<double>(), g.at("t")[i] * s, 1e-12);
    EXPECT_NEAR(f["run"][i][1].get<double>(), (g.at("front")[i] - toe) / H, 1e-12);
  }
  const auto& rt = refs.martin_moyce.at("t_sqrt_g_over_H");
  ASSERT_EQ(f["reference"]["points"].size(), rt.size());
  EXPECT_DOUBLE_EQ(f["reference"]["points"][0][0].get<double>(), 0.205);  // T = 0.41 of Table 2, over n = 2
  EXPECT_DOUBLE_EQ(f["reference"]["points"][0][1].get<double>(), 0.555 - 0.5);
  const json few = accuracy_curves(c, g, refs, 40)[0]["run"];
  EXPECT_LE(few.size(), 40u);
  EXPECT_GE(few.size(), 20u);
  EXPECT_DOUBLE_EQ(few.back()[0].get<double>(), g.at("t").back() * s);  // the last row is kept
  // A still-water case has no front: no curve.
  const json sw = shipped("still_water_2d.json");
  EXPECT_TRUE(accuracy_curves(sw, parse_csv(still_water_gauges(sw, 0.5, 0.01), true), refs).empty());
}

// The falling wedge's curves: a free body S of a wedge_entry case gives its downward velocity
// (−S_v) and force (S_fy) against Zhao et al. (1996), the force section's N over 0.2 m.
TEST_F(Accuracy, WedgeCurvesAgainstZhao) {
  const json c = json::parse(R"({"name": "wedge_entry_2d", "solids": [
      {"name": "wedge", "vertices": [[1.5, 1.5], [1.75, 1.64], [1.25, 1.64]], "motion": {"kind": "free", "mass": 241}},
      {"name": "plate", "vertices": [[0, 0], [1, 0], [1, 1]]}]})");
  std::string csv = "t,wedge_v,wedge_fy,plate_v,plate_fy\n";
  for (int i = 0; i <= 300; ++i) {
    const double t = i * 1e-4;
    csv += fmt(t) + "," + fmt(-6.15 + 40 * t) + "," + fmt(1e6 * t) + ",0,0\n";
  }
  const auto g = parse_csv(csv, true);
  const json curves = accuracy_curves(c, g, refs, 100);
  ASSERT_EQ(curves.size(), 2u) << curves.dump();  // the fixed plate has none
  const json& v = curves[0];
  const json& f = curves[1];
  EXPECT_EQ(v["name"], "wedge_velocity");
  EXPECT_EQ(f["name"], "wedge_force");
  EXPECT_LE(v["run"].size(), 100u);
  EXPECT_DOUBLE_EQ(v["run"][0][1].get<double>(), 6.15);  // downward positive
  EXPECT_DOUBLE_EQ(v["run"].back()[0].get<double>(), 0.03);
  EXPECT_NEAR(f["run"].back()[1].get<double>(), 3e4, 1e-9);
  const auto& ft = refs.wedge_force.at("t_s");
  ASSERT_EQ(f["reference"]["points"].size(), ft.size());
  for (std::size_t i = 0; i < ft.size(); ++i)
    EXPECT_DOUBLE_EQ(f["reference"]["points"][i][1].get<double>(), refs.wedge_force.at("F_meas_N")[i] / 0.2);
  EXPECT_DOUBLE_EQ(v["reference"]["points"][0][1].get<double>(), 6.15);  // the entry speed, t = 0
  // Another scene with a free body: no reference to draw against.
  json other = c;
  other["name"] = "floating_box";
  EXPECT_TRUE(accuracy_curves(other, g, refs).empty());
}

TEST(AccuracyCsv, TornLastRowIsLeftOutAndBadRowsAreRefused) {
  const auto t = parse_csv("# comment\nt,front\n0,1\n0.1,1.5\n0.2,1.", true);
  EXPECT_EQ(t.rows, 2u);
  EXPECT_DOUBLE_EQ(t.at("front").back(), 1.5);
  EXPECT_EQ(parse_csv("t,front\n0,1\n0.1,1.5\n0.2,1.75", false).rows, 3u);
  EXPECT_TRUE(std::isnan(parse_csv("t,runup\n0,\n0.1,nan\n", true).at("runup")[0]));
  EXPECT_THROW(parse_csv("t,front\n0,1,2\n", true), std::runtime_error);
  EXPECT_THROW(parse_csv("t,front\n0,abc\n", true), std::runtime_error);
}

// Through the API: a finished (fake) case given the synthetic dam break's files answers the
// same numbers as metrics.py; a gauges.csv cut mid-row (a run still writing) is read up to its
// last whole row; a case without gauges answers no metrics; a missing case 404.
TEST_F(Accuracy, ApiAnswersTheSameAsMetricsPy) {
  TestService svc;
  auto cl = svc.client();
  const auto id = submit(*cl, tiny_case("fake:steps=5,sleep=0.01"));
  wait_terminal(*cl, id);
  const fs::path dir = svc.data_dir() / "cases" / std::to_string(id);
  ASSERT_TRUE(fs::is_directory(dir));
  const json c = shipped("dam_break_2d.json");
  const std::string gauges = dam_break_gauges(c, 2.0, 0.005);
  write_text(dir / "case.resolved.json", c.dump());
  write_text(dir / "gauges.csv", gauges);
  const json py = python_metrics(make_run(tmp, "api", c, gauges));
  auto r = cl->Get(("/api/v1/cases/" + std::to_string(id) + "/accuracy").c_str());
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  const json a = json::parse(r->body);
  EXPECT_EQ(a["case_from"], "case.resolved.json");
  EXPECT_EQ(a["gauge_rows"], 401);
  expect_same(a["metrics"], py, "api");

  // Cut inside the last row: that row is not read.
  write_text(dir / "gauges.csv", gauges.substr(0, gauges.size() - 7));
  r = cl->Get(("/api/v1/cases/" + std::to_string(id) + "/accuracy").c_str());
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(json::parse(r->body)["gauge_rows"], 400);

  // The still-water target of the shipped case is reported against its bound.
  const json sw = shipped("still_water_2d.json");
  write_text(dir / "case.resolved.json", sw.dump());
  write_text(dir / "gauges.csv", still_water_gauges(sw, 2.0, 0.01));
  r = cl->Get(("/api/v1/cases/" + std::to_string(id) + "/accuracy").c_str());
  ASSERT_TRUE(r);
  const json t = json::parse(r->body)["targets"];
  ASSERT_TRUE(t.contains("hydrostatic_err")) << r->body;
  EXPECT_EQ(t["hydrostatic_err"]["met"], t["hydrostatic_err"]["value"].get<double>() <= 0.01);

  fs::remove(dir / "gauges.csv");
  r = cl->Get(("/api/v1/cases/" + std::to_string(id) + "/accuracy").c_str());
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_TRUE(json::parse(r->body)["metrics"].empty());
  // A link in place of gauges.csv is not read.
  fs::create_symlink(tmp.path / "api" / "gauges.csv", dir / "gauges.csv");
  r = cl->Get(("/api/v1/cases/" + std::to_string(id) + "/accuracy").c_str());
  ASSERT_TRUE(r);
  EXPECT_TRUE(json::parse(r->body)["metrics"].empty());
  r = cl->Get("/api/v1/cases/9999/accuracy");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 404);
}

}  // namespace
