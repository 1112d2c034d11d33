// Runs sph-engine as users do and checks what it writes against independent references:
// hydrostatics (rho g h), the Martin & Moyce (1952) surge front, run-to-run bit identity.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>

namespace fs = std::filesystem;

namespace {

const std::string engine = SPH_ENGINE_PATH;
const fs::path cases = fs::path(SPH_SOURCE_DIR) / "engine" / "cases";
const fs::path reference = fs::path(SPH_SHARED_DIR) / "reference";

struct Result {
  int code;
  std::string output;  // stdout + stderr
};

Result sh(const std::string& cmd) {
  const fs::path log = fs::temp_directory_path() / ("sph_test_" + std::to_string(::getpid()) + ".log");
  const int st = std::system((cmd + " >" + log.string() + " 2>&1").c_str());
  std::ifstream f(log);
  std::stringstream ss;
  ss << f.rdbuf();
  fs::remove(log);
  return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, ss.str()};
}

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("sph_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

Result run_engine(const std::string& case_name, const fs::path& out, const std::string& sets) {
  return sh(engine + " run " + (cases / case_name).string() + " --out " + out.string() + " --quiet " + sets);
}

// A CSV with '#' comment lines and one header row, as columns by name.
std::map<std::string, std::vector<double>> read_csv(const fs::path& file) {
  std::ifstream f(file);
  std::string line;
  std::vector<std::string> names;
  std::map<std::string, std::vector<double>> cols;
  while (std::getline(f, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::stringstream ss(line);
    std::string cell;
    if (names.empty()) {
      while (std::getline(ss, cell, ',')) names.push_back(cell);
      continue;
    }
    for (std::size_t k = 0; std::getline(ss, cell, ','); ++k) cols[names.at(k)].push_back(std::stod(cell));
  }
  return cols;
}

nlohmann::json read_json(const fs::path& file) {
  std::ifstream f(file);
  return nlohmann::json::parse(f);
}

double interp(const std::vector<double>& x, const std::vector<double>& y, double at) {
  for (std::size_t i = 1; i < x.size(); ++i)
    if (x[i] >= at) return y[i - 1] + (y[i] - y[i - 1]) * (at - x[i - 1]) / (x[i] - x[i - 1]);
  return y.back();
}

double mean_over(const std::vector<double>& t, const std::vector<double>& v, double t0, double t1) {
  double s = 0;
  int n = 0;
  for (std::size_t i = 0; i < t.size(); ++i)
    if (t[i] >= t0 && t[i] <= t1) {
      s += v[i];
      ++n;
    }
  return n ? s / n : NAN;
}

// ---------------------------------------------------------------- command line (label unit)

TEST(Cli, HelpAndVersion) {
  EXPECT_EQ(sh(engine + " --help").code, 0);
  const auto v = sh(engine + " --version");
  EXPECT_EQ(v.code, 0);
  EXPECT_NE(v.output.find("sph-engine"), std::string::npos);
}

TEST(Cli, CheckAcceptsShippedCases) {
  for (const char* c : {"dam_break_2d.json", "still_water_2d.json", "martin_moyce_2d.json", "dam_break_3d.json"}) {
    const auto r = sh(engine + " check " + (cases / c).string());
    EXPECT_EQ(r.code, 0) << c << ": " << r.output;
  }
}

TEST(Cli, BadInputNamesThePathAndExits2) {
  const auto r = sh(engine + " check " + (cases / "dam_break_2d.json").string() + " --set physics.alpah=0.1");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.output.find("/physics/alpah"), std::string::npos) << r.output;
  const auto r2 = sh(engine + " check " + (cases / "dam_break_2d.json").string() + " --set fluid_blocks.0.max.0=9");
  EXPECT_EQ(r2.code, 2);
  EXPECT_NE(r2.output.find("/fluid_blocks/0/max/0"), std::string::npos) << r2.output;
  const auto r3 = sh(engine + " run /nonexistent.json --out /tmp/x");
  EXPECT_EQ(r3.code, 2);
  EXPECT_EQ(sh(engine + " run").code, 2);
  EXPECT_EQ(sh(engine + " frobnicate x.json").code, 2);
}

// A piston outside Stokes-2 validity (issue 13): check and run say so on stderr, naming the path,
// and go on (exit 0); summary.json lists it under "warnings" (empty for the shipped flume).
TEST(Cli, AStokesPistonOutsideItsTheoryIsWarnedNotRefused) {
  const std::string c = (cases / "stokes_flume_2d.json").string();
  const auto ok = sh(engine + " check " + c);
  EXPECT_EQ(ok.code, 0) << ok.output;
  EXPECT_EQ(ok.output.find("warning"), std::string::npos) << ok.output;
  const auto r = sh(engine + " check " + c + " --set solids.0.motion.height=0.3");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("warning: /solids/0/motion: outside second-order Stokes theory"), std::string::npos) << r.output;
  const fs::path out = fresh_dir("stokes_warn");
  const auto run = sh(engine + " run " + c + " --out " + out.string() + " --quiet --set solids.0.motion.height=0.3" +
                      " --set particle_spacing=0.1 --set time.end=0.01 --set output.snapshot_interval=0");
  ASSERT_EQ(run.code, 0) << run.output;
  const auto w = read_json(out / "summary.json")["warnings"];
  ASSERT_EQ(w.size(), 1u) << w.dump();
  EXPECT_EQ(w[0]["path"], "/solids/0/motion");
  fs::remove_all(out);
}

// --threads N (issue 15): refused unless an integer in [1, 4096] and outside run; its value, else
// OMP_NUM_THREADS, else 1, is summary.json's threads_per_rank and every telemetry row's threads.
TEST(Cli, ThreadsFlagAndItsDefault) {
  const std::string c = (cases / "still_water_2d.json").string();
  for (const char* bad : {"0", "-1", "two", "5000", ""}) {
    const auto r = sh(engine + " run " + c + " --out /tmp/x --threads '" + bad + "'");
    EXPECT_EQ(r.code, 2) << bad;
    EXPECT_NE(r.output.find("--threads"), std::string::npos) << r.output;
  }
  EXPECT_EQ(sh(engine + " check " + c + " --threads 2").code, 2);
  const std::string sets = "--set time.end=0.01 --set output.snapshot_interval=0";
  for (const auto& [env, flag, want] : {std::tuple{"OMP_NUM_THREADS=3", "--threads 2", 2},
                                        std::tuple{"OMP_NUM_THREADS=3", "", 3}, std::tuple{"", "", 1}}) {
    const fs::path out = fresh_dir("threads");
    const auto r = sh(std::string("env -u OMP_NUM_THREADS ") + env + " " + engine + " run " + c + " --out " +
                      out.string() + " --quiet " + sets + " " + flag);
    ASSERT_EQ(r.code, 0) << r.output;
    EXPECT_EQ(read_json(out / "summary.json")["threads_per_rank"], want) << env << " " << flag;
    std::ifstream tel(out / "telemetry.ndjson");
    std::string line;
    int rows = 0;
    while (std::getline(tel, line)) {
      EXPECT_EQ(nlohmann::json::parse(line)["ranks"][0]["threads"], want);
      ++rows;
    }
    EXPECT_GT(rows, 0);
    fs::remove_all(out);
  }
}

TEST(Cli, FixedDtAboveTheBoundIsRefusedBeforeTheRun) {
  const fs::path out = fresh_dir("dtbound");
  const auto r = run_engine("still_water_2d.json", out, "--set time.dt=0.01");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("/time/dt"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("bound"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out / "particles_00000.h5"));
  fs::remove_all(out);
}

TEST(Cli, BlowUpIsReportedAsUnstableWithStepAndParticle) {
  // A fixed dt just under the bound with a sound speed far too low for the column: the density
  // leaves the band and the run stops with exit code 3, naming step, time and particle.
  const fs::path out = fresh_dir("unstable");
  const auto r = run_engine("still_water_2d.json", out,
                            "--set fluid.sound_speed=2 --set physics.delta_sph=0 --set physics.alpha=0 "
                            "--set time.end=5");
  EXPECT_EQ(r.code, 3) << r.output;
  EXPECT_NE(r.output.find("particle"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("step"), std::string::npos) << r.output;
  const auto s = read_json(out / "summary.json");
  EXPECT_EQ(s["status"], "unstable");
  fs::remove_all(out);
}

// ---------------------------------------------------------------- validation

// Still water: bottom pressure settles to rho g h (1%), kinetic energy decays, no particle
// crosses a wall or leaves the tank.
TEST(Validation, StillWaterStaysHydrostatic) {
  const fs::path out = fresh_dir("still");
  const auto r = run_engine("still_water_2d.json", out, "--set time.end=3");
  ASSERT_EQ(r.code, 0) << r.output;
  const auto g = read_csv(out / "gauges.csv");
  const auto& t = g.at("t");
  const double rho_g_h = 1000 * 9.81 * 0.5;
  const double p_bottom = mean_over(t, g.at("p_bottom"), 2.0, 3.0);
  EXPECT_NEAR(p_bottom / rho_g_h, 1.0, 0.01) << "bottom pressure " << p_bottom << " Pa";
  const double p_mid = mean_over(t, g.at("p_mid"), 2.0, 3.0);
  EXPECT_NEAR(p_mid / (0.5 * rho_g_h), 1.0, 0.03) << "mid-depth pressure " << p_mid << " Pa";
  // The lattice start is not the discrete equilibrium: particles settle within about a second,
  // then the kinetic energy of that transient must decay.
  const auto& ke = g.at("kinetic_energy");
  const double ke_peak = *std::max_element(ke.begin(), ke.end());
  const double ke_late = mean_over(t, ke, 2.0, 3.0);
  EXPECT_LT(ke_late, 0.5 * ke_peak) << "kinetic energy does not decay";
  EXPECT_LT(mean_over(t, ke, 2.5, 3.0), mean_over(t, ke, 2.0, 2.5)) << "kinetic energy still growing";
  // Kinetic energy relative to the potential energy scale rho g h^2 * width stays tiny.
  EXPECT_LT(ke_late / (rho_g_h * 0.5 * 1.0), 1e-4);
  const double surf = mean_over(t, g.at("surface"), 2.0, 3.0);
  EXPECT_NEAR(surf, 0.5, 0.01);
  const auto s = read_json(out / "summary.json");
  EXPECT_EQ(s["wall_reflections"], 0);
  EXPECT_EQ(s["lost_particles"], 0);
  fs::remove_all(out);
}

// Martin & Moyce (1952), n^2 = 2: the surge front x/H against t sqrt(g/H).
TEST(Validation, MartinMoyceFront) {
  const fs::path out = fresh_dir("mm");
  const auto r = run_engine("martin_moyce_2d.json", out, "");
  ASSERT_EQ(r.code, 0) << r.output;
  const auto g = read_csv(out / "gauges.csv");
  const auto ref = read_csv(reference / "dambreak_front_martin_moyce_n2-2_table2.csv");
  const double H = 0.1143, scale = std::sqrt(9.81 / H);
  std::vector<double> ts, xs;
  for (std::size_t i = 0; i < g.at("t").size(); ++i) {
    ts.push_back(g.at("t")[i] * scale);
    xs.push_back(g.at("front")[i] / H);
  }
  double se = 0, mean = 0;
  const auto& rt = ref.at("t_sqrt_g_over_H");
  const auto& rx = ref.at("x_over_H");
  for (std::size_t k = 0; k < rt.size(); ++k) {
    const double d = interp(ts, xs, rt[k]) - rx[k];
    se += d * d;
    mean += d;
  }
  const double rms = std::sqrt(se / rt.size());
  mean /= rt.size();
  RecordProperty("front_rms_x_over_H", std::to_string(rms));
  std::printf("Martin & Moyce front: RMS %.3f H, mean lead %.3f H over %zu points\n", rms, mean, rt.size());
  // Tolerance: the experiment released the column with a gate, which delays the surge; codes
  // released instantly lead the data (DualSPHysics 5.4 by a mean of 0.14 H, up to 0.21 H). At
  // H/dx = 40 our front may lead by as much as that family of codes does at most (0.2 H), and
  // must not lag the data on average: a lag would mean too much dissipation or wall friction.
  EXPECT_LT(rms, 0.2);
  EXPECT_GE(mean, 0.0);
  EXPECT_LE(mean, 0.2);
  fs::remove_all(out);
}

// The same case run twice gives bitwise-identical snapshots and gauges.
TEST(Validation, RunsAreBitwiseIdentical) {
  const fs::path a = fresh_dir("det_a"), b = fresh_dir("det_b");
  const std::string sets = "--set particle_spacing=0.04 --set time.end=0.4 --set output.snapshot_interval=0.2";
  ASSERT_EQ(run_engine("dam_break_2d.json", a, sets).code, 0);
  ASSERT_EQ(run_engine("dam_break_2d.json", b, sets).code, 0);
  int compared = 0;
  for (const auto& e : fs::directory_iterator(a)) {
    if (e.path().extension() != ".h5") continue;
    const auto d = sh("h5diff " + e.path().string() + " " + (b / e.path().filename()).string());
    EXPECT_EQ(d.code, 0) << e.path().filename() << ": " << d.output;
    ++compared;
  }
  EXPECT_GE(compared, 3);
  EXPECT_EQ(sh("cmp " + (a / "gauges.csv").string() + " " + (b / "gauges.csv").string()).code, 0);
  fs::remove_all(a);
  fs::remove_all(b);
}

}  // namespace
