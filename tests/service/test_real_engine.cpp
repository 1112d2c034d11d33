// End to end with the real sph-engine under real mpirun: a tiny case submitted over HTTP runs
// to completion; the heat map has one column per rank and the per-rank totals from the
// ingested telemetry match the engine's summary.json. Skipped while the engine cannot run.
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>

#include "support.hpp"

namespace svc_test {
namespace {

bool engine_runs(const std::string& engine) {
  if (::access(engine.c_str(), X_OK) != 0) return false;
  TempDir dir;
  sph::service::LaunchSpec spec;
  spec.argv = {engine, "--version"};
  spec.env = {"PATH=/usr/local/bin:/usr/bin:/bin"};
  spec.stdout_file = dir.path / "out";
  spec.stderr_file = dir.path / "err";
  try {
    auto p = sph::service::launch(spec);
    int status = 0;
    ::waitpid(p.pid, &status, 0);
    return WIFEXITED(status) && WEXITSTATUS(status) == 0;
  } catch (...) {
    return false;
  }
}

TEST(ServiceE2E, RealEngine) {
  const std::string engine = SPH_TEST_ENGINE;
  if (!engine_runs(engine)) GTEST_SKIP() << "sph-engine is not usable yet: " << engine;
  const int R = std::getenv("SPH_SERVICE_E2E_RANKS") ? std::atoi(std::getenv("SPH_SERVICE_E2E_RANKS")) : 2;
  TestService svc(Options{.engine = engine, .max_ranks = std::max(R, 2), .kill_grace_s = 5});
  auto c = svc.client();
  json tiny = tiny_case("service end-to-end test", 0.02);
  tiny["particle_spacing"] = 0.05;
  const auto id = submit(*c, tiny, R);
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

  // The telemetry parts of the contract (issue 4): checked once the engine writes them.
  if (!fs::exists(svc.data_dir() / "cases" / std::to_string(id) / "telemetry.ndjson")) {
    std::cout << "note: this engine writes no telemetry.ndjson yet; heat-map checks skipped\n";
    return;
  }
  EXPECT_GT(done["steps"].get<int>(), 0);
  auto hm = body_json(c->Get((base + "/heatmap?bins=20").c_str()));
  EXPECT_EQ(hm["ranks"], R);
  for (const auto& row : hm["values"]) EXPECT_EQ(row.size(), static_cast<std::size_t>(R));
  auto sum = body_json(c->Get((base + "/summary").c_str()));
  EXPECT_EQ(sum["telemetry"]["steps"].get<std::int64_t>() > 0, true);
  if (summary.contains("per_rank")) {
    ASSERT_EQ(summary["per_rank"].size(), static_cast<std::size_t>(R));
    for (int r = 0; r < R; ++r) {
      const auto& mine = sum["telemetry"]["per_rank"][static_cast<std::size_t>(r)];
      const auto& theirs = summary["per_rank"][static_cast<std::size_t>(r)];
      const double want = theirs["sph_time"].get<double>();
      EXPECT_NEAR(mine["sph_time"].get<double>(), want, 1e-6 + 1e-6 * std::abs(want));
    }
  }
}

}  // namespace
}  // namespace svc_test
