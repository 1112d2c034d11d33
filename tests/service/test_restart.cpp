// Restart safety with the real sph-service binary: kill -9 it during a run, start it again on
// the same data folder, and find every case, the lost run `interrupted` with every telemetry
// line on disk stored, a run that ended while the service was down ingested whole, runs with a
// checkpoint resumed (kill -9 at seeded random points), and the database sound.
#include <sys/stat.h>

#include <random>

#include "service_process.hpp"

namespace svc_test {
namespace {

TEST(ServiceRestart, KillNineThenRestartKeepsStateAndTelemetry) {
  TempDir dir;
  const auto data = dir.path / "data";
  SessionReaper orphan;
  std::int64_t long_id = 0, done_id = 0, queued_id = 0, steps_before = 0;
  std::string token;
  {
    ServiceProcess first(data, dir.path / "first.log");
    // A token was generated, private, and its path printed.
    struct stat st {};
    ASSERT_EQ(::stat((data / "token").c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0600u);
    EXPECT_NE(first.output().find((data / "token").string()), std::string::npos);
    token = sph::service::trim(*sph::service::read_file(data / "token"));
    httplib::Client c("127.0.0.1", first.port());
    c.set_bearer_token_auth(token.c_str());
    done_id = submit(c, tiny_case("fake:steps=5,sleep=0.01"), 1);
    ASSERT_EQ(wait_terminal(c, done_id)["state"], "completed");
    long_id = submit(c, tiny_case("fake:steps=100000,sleep=0.02"), 2);
    queued_id = submit(c, tiny_case("fake:steps=3,sleep=0.01"), 1);  // waits: budget is 2
    auto running = wait_case(c, long_id, [](const json& j) {
      return j["state"] == "running" && j["steps"].get<int>() >= 20 && j["pgid"].is_number();
    });
    orphan.sid = static_cast<pid_t>(running["pgid"].get<std::int64_t>());
    steps_before = get_case(c, long_id)["steps"].get<std::int64_t>();
    first.kill9();
    // The run outlives the service: it is an orphan now, and it goes on writing telemetry.
    EXPECT_FALSE(sph::service::session_members(orphan.sid).empty());
    std::this_thread::sleep_for(300ms);
  }
  EXPECT_EQ(integrity(data / "service.db"), "ok");

  ServiceProcess second(data, dir.path / "second.log");
  httplib::Client c("127.0.0.1", second.port());
  c.set_bearer_token_auth(token.c_str());  // the same token file is reused
  auto lost = get_case(c, long_id);
  EXPECT_EQ(lost["state"], "interrupted");
  EXPECT_NE(lost["reason"].get<std::string>().find("restarted"), std::string::npos);
  EXPECT_NE(lost["reason"].get<std::string>().find("orphaned engine processes were terminated"),
            std::string::npos);
  EXPECT_FALSE(lost["ended_at"].is_null());
  // Telemetry committed before the kill is all there, block aggregates included, and so is
  // what the orphan wrote after it: one stored step per line on disk.
  EXPECT_GE(lost["steps"].get<std::int64_t>(), steps_before);
  const auto on_disk = steps_on_disk(data / "cases" / std::to_string(long_id) / "telemetry.ndjson");
  EXPECT_EQ(lost["steps"].get<std::int64_t>(), static_cast<std::int64_t>(on_disk.size()));
  EXPECT_GT(on_disk.size(), static_cast<std::size_t>(steps_before));
  EXPECT_EQ(lost["last_step"], on_disk.back());
  auto hm = body_json(c.Get(("/api/v1/cases/" + std::to_string(long_id) + "/heatmap?bins=7").c_str()));
  EXPECT_EQ(hm["steps_in_range"], lost["steps"]);
  EXPECT_EQ(hm["ranks"], 2);
  std::int64_t in_bins = 0;
  for (const auto& n : hm["count"]) in_bins += n.get<std::int64_t>();
  EXPECT_EQ(in_bins, lost["steps"].get<std::int64_t>());
  // The service found the orphaned run (same boot, same start time) and ended it.
  EXPECT_TRUE(sph::service::session_members(orphan.sid).empty());
  // Finished cases are untouched; the queued one runs now.
  EXPECT_EQ(get_case(c, done_id)["state"], "completed");
  EXPECT_EQ(wait_terminal(c, queued_id)["state"], "completed");
  auto list = body_json(c.Get("/api/v1/cases"));
  EXPECT_EQ(list["items"].size(), 3u);
  EXPECT_EQ(second.terminate(), 0);
  EXPECT_EQ(integrity(data / "service.db"), "ok");
}

// A run that ends while the service is down: the restart stores all of its telemetry and ends
// it as its summary.json says (the exit code is unknown: the service was not its parent).
TEST(ServiceRestart, RunThatEndsWhileTheServiceIsDownIsIngestedWhole) {
  TempDir dir;
  const auto data = dir.path / "data";
  SessionReaper orphan;
  std::int64_t id = 0;
  std::string token;
  const int steps = 30;
  {
    ServiceProcess first(data, dir.path / "first.log");
    token = sph::service::trim(*sph::service::read_file(data / "token"));
    httplib::Client c("127.0.0.1", first.port());
    c.set_bearer_token_auth(token.c_str());
    id = submit(c, tiny_case("fake:steps=" + std::to_string(steps) + ",sleep=0.03"), 2);
    auto running = wait_case(c, id, [](const json& j) {
      return j["state"] == "running" && j["steps"].get<int>() >= 3 && j["pgid"].is_number();
    });
    orphan.sid = static_cast<pid_t>(running["pgid"].get<std::int64_t>());
    first.kill9();
  }
  const auto case_dir = data / "cases" / std::to_string(id);
  const auto until = std::chrono::steady_clock::now() + 30s;
  while ((!fs::exists(case_dir / "summary.json") || !sph::service::session_members(orphan.sid).empty()) &&
         std::chrono::steady_clock::now() < until)
    std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(fs::exists(case_dir / "summary.json"));
  ServiceProcess second(data, dir.path / "second.log");
  httplib::Client c("127.0.0.1", second.port());
  c.set_bearer_token_auth(token.c_str());
  auto done = get_case(c, id);
  EXPECT_EQ(done["state"], "completed") << done.dump();
  EXPECT_NE(done["reason"].get<std::string>().find("while the service was down"), std::string::npos);
  EXPECT_TRUE(done["exit_code"].is_null());
  EXPECT_EQ(done["steps"], steps);
  EXPECT_EQ(steps_on_disk(case_dir / "telemetry.ndjson").size(), static_cast<std::size_t>(steps));
  EXPECT_EQ(done["summary"]["steps"], steps);
  EXPECT_EQ(second.terminate(), 0);
  EXPECT_EQ(integrity(data / "service.db"), "ok");
}

// kill -9 of the service at seeded random points of a run that writes a checkpoint every 7
// steps: each restart stores what is on disk, cuts the stored telemetry back to the checkpoint
// and relaunches the engine with --restart (state `resuming`, then `running`). At the end the
// case is complete and every step is stored once, as many as there are lines on disk.
TEST(ServiceRestart, KillNineAtRandomPointsResumesFromCheckpoints) {
  TempDir dir;
  const auto data = dir.path / "data";
  std::mt19937 rng(16);  // fixed seed: the same kill points every run
  // Kill points stay 40 steps (>= 1.6 s) before the end, so a late kill on a loaded machine
  // cannot let the run finish before the restart; each round moves on by at most ~14 steps.
  const int steps = 100, ckpt = 7, ranks = 2, last_kill = steps - 40;
  std::string token;
  std::int64_t id = 0;
  std::set<std::string> seen;
  std::vector<pid_t> sessions;
  struct Reap {
    std::vector<pid_t>& s;
    ~Reap() {
      for (pid_t sid : s) sph::service::signal_session(sid, SIGKILL);
    }
  } reap{sessions};
  int kills = 0;
  for (int round = 0; round < 5; ++round) {
    ServiceProcess svc(data, dir.path / ("run" + std::to_string(round) + ".log"));
    if (token.empty()) token = sph::service::trim(*sph::service::read_file(data / "token"));
    httplib::Client c("127.0.0.1", svc.port());
    c.set_bearer_token_auth(token.c_str());
    if (id == 0)
      id = submit(c, tiny_case("fake:steps=" + std::to_string(steps) + ",sleep=0.04,ckpt=" +
                               std::to_string(ckpt)), ranks);
    auto now = get_case(c, id);
    seen.insert(now["state"].get<std::string>());
    if (round > 0) {
      // After a kill past the first checkpoint the run is never given up.
      EXPECT_NE(now["state"], "interrupted") << now.dump();
      EXPECT_NE(now["state"], "failed") << now.dump();
    }
    if (round == 4 || now["state"] == "completed") break;
    const std::int64_t have = now["steps"].get<std::int64_t>();
    std::uniform_int_distribution<std::int64_t> pick(std::max<std::int64_t>(have, ckpt) + 2,
                                                     std::max<std::int64_t>(have, ckpt) + 14);
    const std::int64_t target = std::min<std::int64_t>(pick(rng), last_kill);
    auto at = wait_case(c, id, [&](const json& j) {
      seen.insert(j["state"].get<std::string>());
      return (j["state"] == "running" && j["pgid"].is_number() && j["steps"].get<std::int64_t>() >= target) ||
             j["state"] == "completed";
    });
    if (at["state"] == "completed") break;
    sessions.push_back(static_cast<pid_t>(at["pgid"].get<std::int64_t>()));
    svc.kill9();
    ++kills;
  }
  ServiceProcess last(data, dir.path / "last.log");
  httplib::Client c("127.0.0.1", last.port());
  c.set_bearer_token_auth(token.c_str());
  auto end = wait_case(c, id, [&](const json& j) {
    seen.insert(j["state"].get<std::string>());
    return j["state"] == "completed" || j["state"] == "failed" || j["state"] == "interrupted";
  });
  ASSERT_EQ(end["state"], "completed") << end.dump();
  EXPECT_GE(kills, 3) << "states seen: " << json(seen).dump();
  EXPECT_TRUE(seen.count("resuming") || seen.count("running"));
  const auto case_dir = data / "cases" / std::to_string(id);
  const auto on_disk = steps_on_disk(case_dir / "telemetry.ndjson");
  ASSERT_EQ(on_disk.size(), static_cast<std::size_t>(steps));
  for (int i = 0; i < steps; ++i) EXPECT_EQ(on_disk[static_cast<std::size_t>(i)], i + 1);
  EXPECT_EQ(end["steps"], steps);
  auto series = body_json(c.Get(("/api/v1/cases/" + std::to_string(id) + "/steps?bins=1000").c_str()));
  ASSERT_EQ(series["step"].size(), static_cast<std::size_t>(steps));
  for (int i = 0; i < steps; ++i) EXPECT_EQ(series["step"][static_cast<std::size_t>(i)], i + 1);
  auto hm = body_json(c.Get(("/api/v1/cases/" + std::to_string(id) + "/heatmap?bins=7").c_str()));
  EXPECT_EQ(hm["steps_in_range"], steps);
  // Per-rank totals over the stored steps equal the engine's own sums (each step counted once).
  auto sum = body_json(c.Get(("/api/v1/cases/" + std::to_string(id) + "/summary").c_str()));
  for (int r = 0; r < ranks; ++r) {
    const auto& mine = sum["telemetry"]["per_rank"][static_cast<std::size_t>(r)];
    const auto& theirs = end["summary"]["per_rank"][static_cast<std::size_t>(r)];
    EXPECT_EQ(mine["steps"], steps);
    EXPECT_NEAR(mine["sph_time"].get<double>(), theirs["sph_time"].get<double>(), 1e-9);
  }
  EXPECT_EQ(last.terminate(), 0);
  EXPECT_EQ(integrity(data / "service.db"), "ok");
}

// The launch gate: the engine never runs before its process ids are stored. A hook that
// throws, or a parent that dies inside it (the service killed between fork and storing the
// ids), leaves a child that exits without running the program, so a restart never meets an
// engine it cannot find (ServiceRestart.KillNineAtRandomPointsResumesFromCheckpoints once saw
// 135 telemetry lines for 100 steps: an engine launched by a service killed before it stored
// the new pgid ran on beside the resumed one).
TEST(ServiceRestart, LaunchGateRunsNothingUnrecorded) {
  TempDir dir;
  const auto marker = dir.path / "ran";
  sph::service::LaunchSpec spec;
  spec.argv = {"/usr/bin/touch", marker.string()};
  spec.env = {"PATH=/usr/bin:/bin"};
  spec.stdout_file = dir.path / "out";
  spec.stderr_file = dir.path / "err";
  // The hook sees the child before it may exec, and the child runs once it returns.
  bool seen_before = true;
  auto p = sph::service::launch(spec, [&](const sph::service::Process& q) {
    EXPECT_GT(q.pid, 0);
    EXPECT_GT(q.start_ticks, 0);
    std::this_thread::sleep_for(100ms);
    seen_before = fs::exists(marker);
  });
  int status = 0;
  ::waitpid(p.pid, &status, 0);
  EXPECT_FALSE(seen_before);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  EXPECT_TRUE(fs::exists(marker));
  fs::remove(marker);
  // A hook that throws: launch rethrows, the program never ran.
  EXPECT_THROW(sph::service::launch(spec, [](const sph::service::Process&) {
                 throw std::runtime_error("database is full");
               }),
               std::runtime_error);
  std::this_thread::sleep_for(100ms);
  EXPECT_FALSE(fs::exists(marker));
  // A parent killed inside the hook: its child sees the gate close and exits unrun.
  const auto child_pid_file = dir.path / "child_pid";
  const pid_t parent = ::fork();
  ASSERT_GE(parent, 0);
  if (parent == 0) {
    try {
      sph::service::launch(spec, [&](const sph::service::Process& q) {
        std::ofstream(child_pid_file) << q.pid << "\n";
        ::_exit(0);  // as a kill -9 of the service here
      });
    } catch (...) {
    }
    ::_exit(1);
  }
  ::waitpid(parent, &status, 0);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  const pid_t orphan = std::stoi(sph::service::read_file(child_pid_file).value_or("0"));
  ASSERT_GT(orphan, 0);
  const auto until = std::chrono::steady_clock::now() + 10s;
  while (sph::service::process_start_ticks(orphan) && !sph::service::is_zombie(orphan) &&
         std::chrono::steady_clock::now() < until)
    std::this_thread::sleep_for(10ms);
  std::this_thread::sleep_for(100ms);
  EXPECT_FALSE(fs::exists(marker)) << "the orphaned child ran the program";
}

TEST(ServiceRestart, BinaryRejectsBadFlags) {
  TempDir dir;
  sph::service::LaunchSpec spec;
  spec.argv = {SPH_TEST_SERVICE_BIN, "--listen", "nowhere", "--data", (dir.path / "d").string()};
  spec.env = {"PATH=/usr/bin:/bin"};
  spec.stdout_file = dir.path / "out";
  spec.stderr_file = dir.path / "err";
  auto p = sph::service::launch(spec);
  int status = 0;
  ::waitpid(p.pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 2);
  EXPECT_NE(sph::service::read_file(dir.path / "err")->find("--listen"), std::string::npos);
}

}  // namespace
}  // namespace svc_test
