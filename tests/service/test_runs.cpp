// Runs through real mpirun with the fake engine: end to end, exit codes, cancel (TERM and
// KILL), the FIFO rank budget, torn telemetry lines and concurrent readers.
#include <signal.h>

#include <atomic>
#include <cmath>
#include <fstream>

#include "support.hpp"

namespace svc_test {
namespace {

std::int64_t pgid_of(const json& c) { return c.value("pgid", json()).is_number() ? c["pgid"].get<std::int64_t>() : 0; }

// Every process of the run's session is gone, and so is its process group.
void expect_no_engine_left(std::int64_t pgid) {
  ASSERT_GT(pgid, 1);
  EXPECT_TRUE(sph::service::session_members(static_cast<pid_t>(pgid)).empty());
  errno = 0;
  EXPECT_EQ(::kill(-static_cast<pid_t>(pgid), 0), -1);
  EXPECT_EQ(errno, ESRCH);
}

TEST(ServiceRuns, FakeEngineEndToEnd) {
  TestService svc;
  auto c = svc.client();
  const int R = 3;
  const auto id = submit(*c, tiny_case("fake:steps=40,sleep=0.01", 0.4), R);
  ASSERT_GT(id, 0);
  std::set<std::string> seen;
  json last;
  for (int i = 0; i < 3000; ++i) {
    last = get_case(*c, id);
    seen.insert(last.value("state", ""));
    if (is_terminal(last)) break;
    std::this_thread::sleep_for(10ms);
  }
  ASSERT_EQ(last["state"], "completed") << last.dump();
  EXPECT_TRUE(seen.count("running") || seen.count("queued"));
  EXPECT_EQ(last["exit_code"], 0);
  EXPECT_EQ(last["reason"], "completed");
  EXPECT_DOUBLE_EQ(last["progress"].get<double>(), 1.0);
  EXPECT_EQ(last["steps"], 40);
  EXPECT_NEAR(last["sim_time"].get<double>(), 0.4, 1e-9);
  EXPECT_FALSE(last["started_at"].is_null());
  EXPECT_FALSE(last["ended_at"].is_null());
  ASSERT_TRUE(last["summary"].is_object());
  const json engine_summary = last["summary"];
  expect_no_engine_left(pgid_of(last));

  const std::string base = "/api/v1/cases/" + std::to_string(id);
  auto hm = body_json(c->Get((base + "/heatmap?metric=sph_time&bins=8").c_str()));
  EXPECT_EQ(hm["ranks"], R);
  EXPECT_EQ(hm["bins"], 8);
  ASSERT_EQ(hm["values"].size(), 8u);
  for (const auto& row : hm["values"]) ASSERT_EQ(row.size(), static_cast<std::size_t>(R));
  // Rank r's sph_time is 1e-3 (1 + 0.25 r + 0.01 (i mod 7)): rank order holds in every bin.
  for (const auto& row : hm["values"]) {
    EXPECT_LT(row[0].get<double>(), row[1].get<double>());
    EXPECT_LT(row[1].get<double>(), row[2].get<double>());
  }
  auto one = body_json(c->Get((base + "/heatmap?metric=n_total&bins=1000").c_str()));
  EXPECT_EQ(one["bins"], 40);  // never more bins than steps
  EXPECT_DOUBLE_EQ(one["values"][0][0].get<double>(), 1001 + 200 + 200 + 50);

  // Totals from ingested telemetry match the engine's summary.json.
  auto sum = body_json(c->Get((base + "/summary").c_str()));
  ASSERT_EQ(sum["telemetry"]["per_rank"].size(), static_cast<std::size_t>(R));
  EXPECT_EQ(sum["telemetry"]["steps"], engine_summary["steps"]);
  for (int r = 0; r < R; ++r) {
    const auto& mine = sum["telemetry"]["per_rank"][static_cast<std::size_t>(r)];
    const auto& theirs = engine_summary["per_rank"][static_cast<std::size_t>(r)];
    EXPECT_EQ(mine["rank"], theirs["rank"]);
    EXPECT_NEAR(mine["sph_time"].get<double>(), theirs["sph_time"].get<double>(), 1e-9);
    EXPECT_NEAR(mine["sph_cpu"].get<double>(), theirs["sph_cpu"].get<double>(), 1e-9);
    EXPECT_NEAR(mine["comm_time"].get<double>(), theirs["comm_time"].get<double>(), 1e-9);
    EXPECT_EQ(mine["n_fluid"], theirs["n_fluid"]);
  }
  EXPECT_EQ(sum["wall_time_s"], engine_summary["wall_time_s"]);
  EXPECT_GT(sum["critical_path_s"].get<double>(), 0);
  EXPECT_GT(sum["load_balance"]["e_max_mean"].get<double>(), 0);

  auto steps = body_json(c->Get((base + "/steps?bins=10").c_str()));
  EXPECT_EQ(steps["bins"], 10);
  EXPECT_EQ(steps["steps_in_range"], 40);
  EXPECT_EQ(steps["wall_time"].size(), 10u);
  EXPECT_EQ(steps["step"][0], 1);
  EXPECT_EQ(steps["step_end"][9], 40);
  auto part = body_json(c->Get((base + "/steps?from=0.1&to=0.2").c_str()));
  EXPECT_EQ(part["steps_in_range"], 11);  // t = 0.10, 0.11, ..., 0.20

  auto gauges = body_json(c->Get((base + "/gauges").c_str()));
  EXPECT_EQ(gauges["names"], json::array({"front", "p_wall"}));
  EXPECT_EQ(gauges["t"].size(), 40u);
  EXPECT_EQ(gauges["series"]["p_wall"].size(), 40u);
  auto thin = body_json(c->Get((base + "/gauges?max_points=10").c_str()));
  EXPECT_LE(thin["t"].size(), 10u);

  for (const char* bad : {"/heatmap?metric=pressure", "/heatmap?bins=0", "/heatmap?agg=median",
                          "/steps?from=abc", "/heatmap?from_step=-3"}) {
    auto r = c->Get((base + bad).c_str());
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400) << bad;
  }
  // Cancelling a finished case is a conflict.
  auto r = c->Post((base + "/cancel").c_str(), "", "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 409);
}

TEST(ServiceRuns, ExitCodesBecomeStates) {
  TestService svc;
  auto c = svc.client();
  const auto unstable = submit(*c, tiny_case("fake:steps=3,sleep=0.01,exit=3"), 2);
  const auto refused = submit(*c, tiny_case("fake:steps=1,sleep=0.01,exit=2"), 1);
  const auto failed = submit(*c, tiny_case("fake:steps=1,sleep=0.01,exit=7"), 1);
  const auto no_output = submit(*c, tiny_case("fake:steps=1,sleep=0.01,exit=4"), 1);
  auto u = wait_terminal(*c, unstable);
  EXPECT_EQ(u["state"], "unstable");
  EXPECT_EQ(u["exit_code"], 3);
  EXPECT_NE(u["reason"].get<std::string>().find("unstable"), std::string::npos);
  EXPECT_EQ(u["summary"]["status"], "unstable");
  EXPECT_NE(u["stderr_tail"].get<std::string>().find("fake engine"), std::string::npos);
  auto b = wait_terminal(*c, refused);
  EXPECT_EQ(b["state"], "failed");
  EXPECT_EQ(b["exit_code"], 2);
  EXPECT_NE(b["reason"].get<std::string>().find("bad input"), std::string::npos);
  auto f = wait_terminal(*c, failed);
  EXPECT_EQ(f["state"], "failed");
  EXPECT_EQ(f["exit_code"], 7);
  EXPECT_NE(f["reason"].get<std::string>().find("the engine failed"), std::string::npos) << f["reason"];
  auto o = wait_terminal(*c, no_output);  // exit_output: the outputs could not be written
  EXPECT_EQ(o["state"], "failed");
  EXPECT_EQ(o["exit_code"], 4);
  EXPECT_NE(o["reason"].get<std::string>().find("could not write its outputs (exit code 4: output)"),
            std::string::npos) << o["reason"];
  for (const auto& x : {u, b, f, o}) expect_no_engine_left(pgid_of(x));
}

TEST(ServiceRuns, EngineThatCannotStartFailsTheCase) {
  // The engine vanishes after the service started: mpirun cannot exec it, the case fails
  // with mpirun's exit code and its stderr, and nothing hangs.
  TempDir dir;
  const auto engine = dir.path / "engine.sh";
  {
    std::ofstream(engine) << "#!/bin/sh\nexit 0\n";
  }
  fs::permissions(engine, fs::perms::owner_all);
  TestService svc(Options{.engine = engine.string()});
  fs::remove(engine);
  auto c = svc.client();
  const auto id = submit(*c, tiny_case(), 1);
  auto done = wait_terminal(*c, id);
  EXPECT_EQ(done["state"], "failed");
  EXPECT_NE(done["exit_code"], 0);
  EXPECT_FALSE(done["stderr_tail"].get<std::string>().empty());
  expect_no_engine_left(pgid_of(done));
}

TEST(ServiceRuns, CancelSendsTermAndLeavesNoProcess) {
  // A grace period long enough that TERM, not KILL, ends the run even on a loaded machine
  // (mpirun forwards TERM to its ranks and waits for them).
  TestService svc(Options{.kill_grace_s = 15.0});
  auto c = svc.client();
  const auto id = submit(*c, tiny_case("fake:steps=2000,sleep=0.05"), 2);
  auto running = wait_case(*c, id, [](const json& j) {
    return j["state"] == "running" && j["steps"].get<int>() >= 2 && j["pgid"].is_number();
  });
  const auto pgid = pgid_of(running);
  ASSERT_FALSE(sph::service::session_members(static_cast<pid_t>(pgid)).empty());
  auto r = c->Post(("/api/v1/cases/" + std::to_string(id) + "/cancel").c_str(), "", "application/json");
  ASSERT_TRUE(r);
  EXPECT_TRUE(r->status == 202 || r->status == 200) << r->status;
  EXPECT_TRUE(body_json(r)["cancel_requested"].get<bool>());
  auto done = wait_terminal(*c, id, 20s);
  EXPECT_EQ(done["state"], "cancelled");
  EXPECT_EQ(done["reason"], "cancelled by request");
  expect_no_engine_left(pgid);
}

TEST(ServiceRuns, CancelKillsAnEngineThatIgnoresTerm) {
  TestService svc(Options{.kill_grace_s = 1.0});
  auto c = svc.client();
  const auto id = submit(*c, tiny_case("fake:steps=2000,sleep=0.05,hang=1"), 2);
  auto running = wait_case(*c, id, [](const json& j) {
    return j["state"] == "running" && j["steps"].get<int>() >= 2 && j["pgid"].is_number();
  });
  const auto t0 = std::chrono::steady_clock::now();
  auto r = c->Post(("/api/v1/cases/" + std::to_string(id) + "/cancel").c_str(), "", "application/json");
  ASSERT_TRUE(r);
  auto done = wait_terminal(*c, id, 20s);
  EXPECT_EQ(done["state"], "cancelled");
  EXPECT_GE(std::chrono::steady_clock::now() - t0, 900ms);
  expect_no_engine_left(pgid_of(running));
}

TEST(ServiceRuns, QueueIsFifoWithinTheRankBudget) {
  TestService svc(Options{.max_ranks = 2});
  auto c = svc.client();
  const auto a = submit(*c, tiny_case("fake:steps=15,sleep=0.02"), 2);
  const auto b = submit(*c, tiny_case("fake:steps=3,sleep=0.01"), 1);
  const auto d = submit(*c, tiny_case("fake:steps=3,sleep=0.01"), 1);
  const auto e = submit(*c, tiny_case("fake:steps=3000,sleep=0.05"), 2);
  const auto f = submit(*c, tiny_case("fake:steps=1,sleep=0.01"), 1);
  auto ja = wait_terminal(*c, a);
  auto jb = wait_terminal(*c, b);
  auto jd = wait_terminal(*c, d);
  EXPECT_EQ(ja["state"], "completed");
  EXPECT_EQ(jb["state"], "completed");
  EXPECT_EQ(jd["state"], "completed");
  // b and d (1 rank each) fit together but only after a (2 ranks) has ended.
  EXPECT_GE(jb["started_at"].get<std::string>(), ja["ended_at"].get<std::string>());
  EXPECT_GE(jd["started_at"].get<std::string>(), ja["ended_at"].get<std::string>());
  // e holds the whole budget; f waits behind it (strict FIFO) and can be cancelled there. Once e
  // runs, a scheduling pass that began after that has looked at f with the budget taken.
  wait_case(*c, e, [](const json& j) { return j["state"] == "running"; });
  auto& queue = svc.service().queue();
  const auto passes = queue.scheduling_passes();
  queue.wake();
  const auto until = std::chrono::steady_clock::now() + 10s;
  while (queue.scheduling_passes() < passes + 2 && std::chrono::steady_clock::now() < until)
    std::this_thread::sleep_for(5ms);
  ASSERT_GE(queue.scheduling_passes(), passes + 2) << "no scheduling pass after e started";
  EXPECT_EQ(get_case(*c, f)["state"], "queued");
  EXPECT_EQ(svc.service().queue().ranks_in_use(), 2);
  auto rf = c->Post(("/api/v1/cases/" + std::to_string(f) + "/cancel").c_str(), "", "application/json");
  ASSERT_TRUE(rf);
  EXPECT_EQ(rf->status, 200);
  EXPECT_EQ(body_json(rf)["state"], "cancelled");
  EXPECT_TRUE(get_case(*c, f)["started_at"].is_null());
  auto re = c->Post(("/api/v1/cases/" + std::to_string(e) + "/cancel").c_str(), "", "application/json");
  ASSERT_TRUE(re);
  EXPECT_EQ(wait_terminal(*c, e)["state"], "cancelled");
}

TEST(ServiceRuns, TornAndMalformedTelemetryLines) {
  TestService svc;
  auto c = svc.client();
  const auto id = submit(*c, tiny_case("fake:steps=12,sleep=0.01,torn=1,badline=1"), 2);
  auto done = wait_terminal(*c, id);
  EXPECT_EQ(done["state"], "completed");
  EXPECT_EQ(done["steps"], 11);  // the half-written last line is never ingested
  EXPECT_EQ(done["telemetry"]["rejected_lines"], 1);
  EXPECT_EQ(done["telemetry"]["first_error"], "malformed JSON");
}

TEST(ServiceRuns, ConcurrentReadersSeeConsistentSnapshots) {
  TestService svc;
  auto c = svc.client();
  const int R = 2;
  const auto id = submit(*c, tiny_case("fake:steps=100,sleep=0.01", 1.0), R);
  const std::string base = "/api/v1/cases/" + std::to_string(id);
  std::atomic<bool> finished{false};
  std::atomic<int> requests{0}, failures{0};
  std::vector<std::string> problems;
  std::mutex problems_mu;
  auto fail = [&](const std::string& what) {
    ++failures;
    std::lock_guard lock(problems_mu);
    if (problems.size() < 10) problems.push_back(what);
  };
  auto poller = [&](int kind) {
    auto cl = svc.client();
    std::int64_t last_steps = -1;
    while (!finished) {
      httplib::Result r = kind == 0   ? cl->Get((base + "/heatmap?bins=50").c_str())
                          : kind == 1 ? cl->Get(base.c_str())
                          : kind == 2 ? cl->Get((base + "/steps?bins=20").c_str())
                                      : cl->Get((base + "/summary").c_str());
      ++requests;
      if (!r || r->status != 200) {
        fail("kind " + std::to_string(kind) + ": " + (r ? std::to_string(r->status) + r->body : "no answer"));
        continue;
      }
      json j = json::parse(r->body, nullptr, false);
      std::int64_t steps = -1;
      if (kind == 0 || kind == 2) {
        steps = j["steps_in_range"].get<std::int64_t>();
        std::int64_t in_bins = 0;
        for (const auto& n : j["count"]) in_bins += n.get<std::int64_t>();
        if (in_bins != steps) fail("bins do not add up to the steps in range: " + r->body.substr(0, 200));
        if (kind == 0) {
          if (j["values"].size() != j["step"].size()) fail("heatmap rows != bins");
          for (const auto& row : j["values"])
            if (row.size() != static_cast<std::size_t>(R)) fail("heatmap row without R values");
        }
      } else if (kind == 1) {
        steps = j["steps"].get<std::int64_t>();
      } else {
        steps = j["telemetry"]["steps"].get<std::int64_t>();
        for (const auto& pr : j["telemetry"]["per_rank"])
          if (pr["steps"].get<std::int64_t>() != steps) fail("per-rank totals torn from step count");
      }
      if (steps < last_steps) fail("step count went backwards");
      last_steps = steps;
      std::this_thread::sleep_for(10ms);  // a busy UI, not a denial of service
    }
  };
  std::vector<std::thread> threads;
  for (int k = 0; k < 8; ++k) threads.emplace_back(poller, k % 4);
  auto done = wait_terminal(*c, id);
  finished = true;
  for (auto& t : threads) t.join();
  EXPECT_EQ(done["state"], "completed");
  EXPECT_EQ(done["steps"], 100);
  EXPECT_EQ(failures.load(), 0) << (problems.empty() ? "" : problems.front());
  EXPECT_GT(requests.load(), 100);
  std::cout << "concurrent readers: " << requests.load() << " requests while the case ran\n";
}

}  // namespace
}  // namespace svc_test
