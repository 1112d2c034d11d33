// End to end with the real sph-engine under real mpirun: a tiny case submitted over HTTP runs
// to completion; the heat map has one column per rank and the per-rank totals from the
// ingested telemetry match the engine's summary.json. Reported as skipped (ctest: "Skipped",
// never "Passed") when the engine cannot run the tiny case under mpirun by itself.
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <fstream>

#include "support.hpp"

namespace svc_test {
namespace {

// Runs `argv` to completion (no shell); true when it exits 0. `log` receives stderr.
bool runs_ok(const std::vector<std::string>& argv, const fs::path& dir, std::string* log = nullptr) {
  sph::service::LaunchSpec spec;
  spec.argv = argv;
  spec.env = {"PATH=/usr/local/bin:/usr/bin:/bin", "HOME=" + dir.string()};
  spec.cwd = dir;
  spec.stdout_file = dir / "preflight.out";
  spec.stderr_file = dir / "preflight.err";
  try {
    auto p = sph::service::launch(spec);
    int status = 0;
    ::waitpid(p.pid, &status, 0);
    if (log) *log = sph::service::read_file_tail(spec.stderr_file, 600);
    return WIFEXITED(status) && WEXITSTATUS(status) == 0;
  } catch (...) {
    return false;
  }
}

json real_tiny_case() {
  json tiny = tiny_case("service end-to-end test", 0.02);
  tiny["particle_spacing"] = 0.05;
  return tiny;
}

// The engine "works" when --version exits 0 and a tiny run on `ranks` ranks succeeds under
// mpirun by itself (the engine's own contract, before the service is involved).
bool engine_works(const std::string& engine, int ranks, std::string& why) {
  TempDir dir;
  if (::access(engine.c_str(), X_OK) != 0) {
    why = "no executable at " + engine;
    return false;
  }
  if (!runs_ok({engine, "--version"}, dir.path, &why)) return false;
  std::ofstream(dir.path / "case.json") << real_tiny_case().dump(2);
  fs::create_directories(dir.path / "out");
  return runs_ok({SPH_TEST_MPIRUN, "--allow-run-as-root", "--oversubscribe", "-np", std::to_string(ranks),
                  engine, "run", (dir.path / "case.json").string(), "--out",
                  (dir.path / "out").string(), "--quiet"},
                 dir.path, &why);
}

TEST(ServiceE2E, RealEngine) {
  const std::string engine = SPH_TEST_ENGINE;
  // Two ranks (SPH_SERVICE_E2E_RANKS to change it). When the engine cannot run the tiny case by
  // itself under mpirun (no mpirun, a machine that cannot start the ranks), the test is reported
  // as skipped, with the engine's stderr, and never passes on fewer ranks or fewer checks.
  const int R = std::getenv("SPH_SERVICE_E2E_RANKS") ? std::atoi(std::getenv("SPH_SERVICE_E2E_RANKS")) : 2;
  ASSERT_GE(R, 1) << "SPH_SERVICE_E2E_RANKS";
  std::string why;
  if (!engine_works(engine, R, why))
    GTEST_SKIP() << "sph-engine does not run a tiny case on " << R << " ranks under mpirun: " << why;
  TestService svc(Options{.engine = engine, .max_ranks = std::max(R, 2), .kill_grace_s = 5});
  auto c = svc.client();
  const auto id = submit(*c, real_tiny_case(), R);
  ASSERT_GT(id, 0);
  auto done = wait_terminal(*c, id, 110s);
  ASSERT_EQ(done["state"], "completed") << done.dump(2);
  EXPECT_EQ(done["exit_code"], 0);
  ASSERT_TRUE(done["summary"].is_object());
  const json& summary = done["summary"];
  EXPECT_EQ(summary["status"], "completed");
  const std::string base = "/api/v1/cases/" + std::to_string(id);

  auto arts = body_json(c->Get((base + "/artifacts").c_str()));
  std::set<std::string> names;
  for (const auto& a : arts["items"]) names.insert(a["name"].get<std::string>());
  EXPECT_TRUE(names.count("summary.json"));
  EXPECT_TRUE(names.count("case.json"));

  // The telemetry parts of the contract (issue 4).
  ASSERT_TRUE(fs::exists(svc.data_dir() / "cases" / std::to_string(id) / "telemetry.ndjson"));
  EXPECT_GT(done["steps"].get<int>(), 0);
  auto hm = body_json(c->Get((base + "/heatmap?bins=20").c_str()));
  EXPECT_EQ(hm["ranks"], R);
  for (const auto& row : hm["values"]) EXPECT_EQ(row.size(), static_cast<std::size_t>(R));
  auto sum = body_json(c->Get((base + "/summary").c_str()));
  EXPECT_EQ(sum["telemetry"]["steps"].get<std::int64_t>() > 0, true);
  ASSERT_TRUE(summary.contains("per_rank")) << summary.dump(2);
  ASSERT_EQ(summary["per_rank"].size(), static_cast<std::size_t>(R));
  ASSERT_EQ(sum["telemetry"]["per_rank"].size(), static_cast<std::size_t>(R)) << sum.dump(2);
  for (int r = 0; r < R; ++r) {
    const auto& mine = sum["telemetry"]["per_rank"][static_cast<std::size_t>(r)];
    const auto& theirs = summary["per_rank"][static_cast<std::size_t>(r)];
    const double want = theirs["sph_time"].get<double>();
    EXPECT_NEAR(mine["sph_time"].get<double>(), want, 1e-6 + 1e-6 * std::abs(want));
  }
  std::cout << "real engine: " << R << " ranks, " << done["steps"] << " steps ingested, heat map "
            << hm["bins"] << " bins x " << hm["ranks"] << " ranks, per-rank sph_time matches summary.json\n";
}

}  // namespace
}  // namespace svc_test
