// Flags and the mirrored config file; the `sph-service submit` client against a live server.
#include <sys/wait.h>

#include <fstream>

#include "ingest.hpp"
#include "support.hpp"

namespace svc_test {
namespace {

using sph::service::parse_command_line;

sph::service::CommandLine parse(std::vector<std::string> args) {
  std::vector<const char*> argv = {"sph-service"};
  for (auto& a : args) argv.push_back(a.c_str());
  return parse_command_line(static_cast<int>(argv.size()), argv.data());
}

TEST(ServiceConfig, FlagsAndDefaults) {
  auto d = parse({});
  ASSERT_TRUE(d.config);
  EXPECT_EQ(d.config->host, "127.0.0.1");  // loopback by default
  EXPECT_EQ(d.config->port, 8080);
  auto f = parse({"--listen", "0.0.0.0:9000", "--data", "/tmp/x", "--max-ranks", "6",
                  "--kill-grace=2.5", "--token-file", "/tmp/t"});
  ASSERT_TRUE(f.config) << f.message;
  EXPECT_EQ(f.config->host, "0.0.0.0");
  EXPECT_EQ(f.config->port, 9000);
  EXPECT_EQ(f.config->data_dir, "/tmp/x");
  EXPECT_EQ(f.config->max_ranks, 6);
  EXPECT_DOUBLE_EQ(f.config->kill_grace_s, 2.5);
  EXPECT_EQ(f.config->token_file, "/tmp/t");
  EXPECT_EQ(parse({"--listen", ":0"}).config->port, 0);
  EXPECT_EQ(parse({"--listen", "[::1]:81"}).config->host, "::1");
  for (auto bad : std::vector<std::vector<std::string>>{{"--listen", "host:99999"},
                                                        {"--max-ranks", "zero"},
                                                        {"--max-ranks", "0"},
                                                        {"--bogus", "1"},
                                                        {"--data"},
                                                        {"stray"}}) {
    auto r = parse(bad);
    EXPECT_FALSE(r.config) << bad[0];
    EXPECT_EQ(r.exit_code, 2);
  }
  EXPECT_EQ(parse({"--help"}).exit_code, 0);
  EXPECT_NE(parse({"--version"}).message.find("sph-service"), std::string::npos);
}

TEST(ServiceConfig, ConnectionAndMemoryFlags) {
  auto d = parse({});
  ASSERT_TRUE(d.config);
  EXPECT_EQ(d.config->http_threads, 64);
  EXPECT_EQ(d.config->listen_backlog, 1024);
  EXPECT_DOUBLE_EQ(d.config->header_timeout_s, 5.0);
  EXPECT_EQ(d.config->max_memory_bytes, 0u);  // resolve_defaults: MemAvailable
  auto f = parse({"--max-memory", "8589934592", "--http-threads", "200", "--listen-backlog", "64",
                  "--header-timeout", "2", "--read-timeout=3", "--request-timeout", "30",
                  "--write-timeout", "4", "--keep-alive-timeout", "1.5", "--keep-alive-max", "10"});
  ASSERT_TRUE(f.config) << f.message;
  EXPECT_EQ(f.config->max_memory_bytes, 8589934592u);  // above 2^32: not an int
  EXPECT_EQ(f.config->http_threads, 200);
  EXPECT_EQ(f.config->listen_backlog, 64);
  EXPECT_DOUBLE_EQ(f.config->header_timeout_s, 2.0);
  EXPECT_DOUBLE_EQ(f.config->read_timeout_s, 3.0);
  EXPECT_DOUBLE_EQ(f.config->request_timeout_s, 30.0);
  EXPECT_DOUBLE_EQ(f.config->write_timeout_s, 4.0);
  EXPECT_DOUBLE_EQ(f.config->keep_alive_timeout_s, 1.5);
  EXPECT_EQ(f.config->keep_alive_max, 10);
  for (auto bad : std::vector<std::vector<std::string>>{{"--max-memory", "-1"},
                                                        {"--max-memory", "12x"},
                                                        {"--max-memory", "100"},
                                                        {"--header-timeout", "0"},
                                                        {"--keep-alive-max", "0"},
                                                        {"--listen-backlog", "0"}}) {
    auto r = parse(bad);
    EXPECT_FALSE(r.config) << bad[0] << " " << bad[1];
    EXPECT_EQ(r.exit_code, 2);
  }
  sph::service::ServiceConfig cfg = *d.config;
  cfg.engine = SPH_TEST_FAKE_ENGINE;
  cfg.mpirun = SPH_TEST_MPIRUN;
  sph::service::resolve_defaults(cfg, SPH_TEST_SERVICE_BIN);
  EXPECT_GT(cfg.max_memory_bytes, 0u);
  EXPECT_TRUE(cfg.max_memory_is_mem_available);
}

TEST(ServiceConfig, ConfigFileMirrorsFlagsAndFlagsWin) {
  TempDir dir;
  const auto file = dir.path / "svc.json";
  std::ofstream(file) << R"({"listen": "127.0.0.1:7000", "data": "state", "max_ranks": 3,
                             "kill_grace": 1, "token_file": "tok"})";
  auto r = parse({"--config", file.string(), "--max-ranks", "5"});
  ASSERT_TRUE(r.config) << r.message;
  EXPECT_EQ(r.config->port, 7000);
  EXPECT_EQ(r.config->max_ranks, 5);                     // the flag wins
  EXPECT_EQ(r.config->data_dir, dir.path / "state");     // relative to the file
  EXPECT_EQ(r.config->token_file, dir.path / "tok");
  EXPECT_DOUBLE_EQ(r.config->kill_grace_s, 1.0);
  std::ofstream(file) << R"({"lissen": "127.0.0.1:7000"})";
  auto bad = parse({"--config", file.string()});
  EXPECT_FALSE(bad.config);
  EXPECT_NE(bad.message.find("lissen"), std::string::npos);
}

// The words of the command line and the messages for each mistake, exactly (the parser is CLI11
// since issue 20; these were the hand-written parser's answers and stay the contract).
TEST(ServiceConfig, CommandLineWordsAndMessages) {
  const std::string usage = sph::service::usage();
  auto refused = [&](std::vector<std::string> args, const std::string& why) {
    auto r = parse(args);
    EXPECT_FALSE(r.config) << why;
    EXPECT_EQ(r.exit_code, 2) << why;
    EXPECT_EQ(r.message, "sph-service: " + why + "\n" + usage) << why;
  };
  refused({"--bogus", "1"}, "unknown option --bogus");
  refused({"--bogus=1"}, "unknown option --bogus");
  refused({"--help=1"}, "unknown option --help");
  refused({"--data"}, "--data needs a value");
  refused({"--max-ranks", "2", "--bogus"}, "--bogus needs a value");
  refused({"stray"}, "unexpected argument 'stray'");
  refused({"-x"}, "unexpected argument '-x'");
  refused({"stray", "--data"}, "unexpected argument 'stray'");  // the first mistake is named
  refused({"--bogus", "x", "stray"}, "unknown option --bogus");
  refused({"stray", "--help"}, "unexpected argument 'stray'");
  refused({"--listen", "nowhere"}, "--listen: expected HOST:PORT with PORT in [0, 65535], got 'nowhere'");
  refused({"--max-memory", "-1"}, "--max-memory: expected a number of bytes >= 1048576, got '-1'");
  refused({"--kill-grace", "soon"}, "--kill-grace: expected seconds in [0.000000, 3600.000000], got 'soon'");
  refused({"--launcher", "pbs"}, "--launcher: expected mpirun or slurm, got 'pbs'");
  // Every occurrence of a flag is checked, in order; the last one given wins.
  refused({"--max-ranks", "0", "--max-ranks", "5"}, "--max-ranks: expected an integer in [1, 100000], got '0'");
  EXPECT_EQ(parse({"--max-ranks", "5", "--max-ranks=7"}).config->max_ranks, 7);
  // A value is the next word whatever it looks like, and --NAME= gives the empty value.
  auto v = parse({"--data", "--help", "--token-file", "-t", "--slurm-partition=", "--slurm-account", ""});
  ASSERT_TRUE(v.config) << v.message;
  EXPECT_EQ(v.config->data_dir, "--help");
  EXPECT_EQ(v.config->token_file, "-t");
  EXPECT_EQ(v.config->slurm.partition, "");
  EXPECT_EQ(v.config->slurm.account, "");
  EXPECT_EQ(parse({"--data="}).config->data_dir, "");
  EXPECT_EQ(parse({"--listen=[::1]:81"}).config->port, 81);
  // --help and --version answer at once, before any later word is looked at.
  for (const char* h : {"--help", "-h"}) {
    auto r = parse({h, "stray", "--bogus"});
    EXPECT_FALSE(r.config);
    EXPECT_EQ(r.exit_code, 0);
    EXPECT_EQ(r.message, usage);
  }
  auto ver = parse({"--max-ranks", "3", "--version", "--bogus"});
  EXPECT_FALSE(ver.config);
  EXPECT_EQ(ver.exit_code, 0);
  EXPECT_EQ(ver.message.rfind("sph-service ", 0), 0u) << ver.message;
  // The config file is read before the flags (they win), whatever the order given; its own
  // mistakes come first, and the last --config given is the one read.
  TempDir dir;
  const auto good = dir.path / "good.json", bad = dir.path / "bad.json";
  std::ofstream(good) << R"({"max_ranks": 3, "data": "/tmp/from-file"})";
  std::ofstream(bad) << R"({"max_rank": 3})";
  refused({"--max-ranks", "0", "--config", bad.string()},
          "--config: unknown key 'max_rank' in " + bad.string());
  auto last = parse({"--config", bad.string(), "--max-ranks", "4", "--config=" + good.string()});
  ASSERT_TRUE(last.config) << last.message;
  EXPECT_EQ(last.config->max_ranks, 4);
  EXPECT_EQ(last.config->data_dir, "/tmp/from-file");
  refused({"--config", (dir.path / "none.json").string()},
          "--config: cannot read " + (dir.path / "none.json").string());
}

TEST(ServiceConfig, FastAndCheckedTelemetryParsersAgree) {
  // Lines the fast reader takes and lines it hands to the checked parser must give the same
  // samples: extra keys, escaped strings, exponents, any rank order, missing optional fields.
  // Each line goes through each reader alone; the checked parser decides every line, and where
  // the fast one takes a line the two samples are equal field by field.
  using sph::service::StepSample;
  const std::vector<std::string> lines = {
      R"({"step": 3, "t": 3e-3, "dt": 1E-3, "wall_time": 0.5, "ranks": [{"rank": 1, "sph_time": 2.5e-1, "n_fluid": 7}, {"rank": 0, "sph_time": 0.125, "n_halo": 3, "bounds": {"min": [0, 1], "max": [2, 3]}}]})",
      R"({"step":4,"t":0.004,"ranks":[{"rank":0,"extra":{"a":[1,2,{"b":null}]},"sph_time":1},{"rank":1,"note":"x\"y","sph_time":2}],"engine":"v1"})",
      R"(  {"ranks": [{"sph_time": 1, "rank": 0}, {"rank": 1}], "t": 1, "step": 5}  )",
      R"({"step":6,"t":0.25,"dt":1.5e-4,"wall_time":0.002,"ranks":[{"rank":0,"sph_time":0.001,"sph_cpu":0.0009,"comm_time":2e-5,"lb_time":0,"n_fluid":1250,"n_wall":1290,"n_interp":1290,"n_halo":40,"bounds":{"min":[-0.12,-0.12,0],"max":[5.5,3.18,1]}},{"rank":1,"sph_time":0.002,"sph_cpu":0.0019,"comm_time":3e-5,"lb_time":1e-6,"n_fluid":1,"n_wall":2,"n_interp":3,"n_halo":4}]})"};
  int taken_fast = 0;
  for (const auto& line : lines) {
    const auto checked = sph::service::parse_telemetry_line_checked(line, 2);
    ASSERT_TRUE(std::holds_alternative<StepSample>(checked))
        << line << " -> " << std::get<std::string>(checked);
    const auto& s = std::get<StepSample>(checked);
    const json j = json::parse(line);
    EXPECT_EQ(s.step, j["step"].get<std::int64_t>());
    EXPECT_DOUBLE_EQ(s.t, j["t"].get<double>());
    EXPECT_DOUBLE_EQ(s.dt, j.value("dt", 0.0));
    EXPECT_DOUBLE_EQ(s.wall_time, j.value("wall_time", 0.0));
    ASSERT_EQ(s.ranks.size(), 2u);
    for (const auto& r : j["ranks"]) {
      const auto& got = s.ranks[r["rank"].get<std::size_t>()];
      EXPECT_EQ(got.rank, r["rank"].get<int>());
      EXPECT_DOUBLE_EQ(got.sph_time, r.value("sph_time", 0.0));
      EXPECT_DOUBLE_EQ(got.sph_cpu, r.value("sph_cpu", 0.0));
      EXPECT_DOUBLE_EQ(got.comm_time, r.value("comm_time", 0.0));
      EXPECT_DOUBLE_EQ(got.lb_time, r.value("lb_time", 0.0));
      EXPECT_EQ(got.n_fluid, r.value("n_fluid", 0));
      EXPECT_EQ(got.n_wall, r.value("n_wall", 0));
      EXPECT_EQ(got.n_interp, r.value("n_interp", 0));
      EXPECT_EQ(got.n_halo, r.value("n_halo", 0));
      const bool has_bounds = r.contains("bounds");
      EXPECT_EQ(got.dim, has_bounds ? static_cast<int>(r["bounds"]["min"].size()) : 0);
      if (has_bounds)
        for (std::size_t a = 0; a < r["bounds"]["min"].size(); ++a) {
          EXPECT_DOUBLE_EQ(got.bmin[a], r["bounds"]["min"][a].get<double>());
          EXPECT_DOUBLE_EQ(got.bmax[a], r["bounds"]["max"][a].get<double>());
        }
    }
    const auto fast = sph::service::parse_telemetry_line_fast(line, 2);
    if (!fast) continue;
    ++taken_fast;
    EXPECT_EQ(fast->step, s.step) << line;
    EXPECT_EQ(fast->t, s.t) << line;  // the same double, bit for bit
    EXPECT_EQ(fast->dt, s.dt) << line;
    EXPECT_EQ(fast->wall_time, s.wall_time) << line;
    ASSERT_EQ(fast->ranks.size(), s.ranks.size()) << line;
    for (std::size_t i = 0; i < s.ranks.size(); ++i) {
      const auto& a = fast->ranks[i];
      const auto& b = s.ranks[i];
      EXPECT_EQ(a.rank, b.rank);
      EXPECT_EQ(a.sph_time, b.sph_time);
      EXPECT_EQ(a.sph_cpu, b.sph_cpu);
      EXPECT_EQ(a.comm_time, b.comm_time);
      EXPECT_EQ(a.lb_time, b.lb_time);
      EXPECT_EQ(a.n_fluid, b.n_fluid);
      EXPECT_EQ(a.n_wall, b.n_wall);
      EXPECT_EQ(a.n_interp, b.n_interp);
      EXPECT_EQ(a.n_halo, b.n_halo);
      EXPECT_EQ(a.dim, b.dim);
      EXPECT_EQ(a.bmin, b.bmin);
      EXPECT_EQ(a.bmax, b.bmax);
    }
  }
  // Both readers ran: the engine's own shape of line is taken fast, the escaped string is not.
  EXPECT_TRUE(sph::service::parse_telemetry_line_fast(lines[3], 2).has_value());
  EXPECT_FALSE(sph::service::parse_telemetry_line_fast(lines[1], 2).has_value());
  EXPECT_GE(taken_fast, 2);
  EXPECT_EQ(std::get<StepSample>(sph::service::parse_telemetry_line(lines[0], 2)).ranks[0].dim, 2);
  // Refused by both: NaN-like tokens, duplicate ranks, a trailing comma, trailing garbage, a
  // rank missing.
  for (const char* bad : {R"({"step": 1, "t": NaN, "ranks": []})",
                          R"({"step": 1, "t": 0, "ranks": [{"rank": 0}, {"rank": 0}]})",
                          R"({"step": 1, "t": 0, "ranks": [{"rank": 0}, {"rank": 1},]})",
                          R"({"step": 1, "t": 0, "ranks": [{"rank": 0}, {"rank": 1}]} x)",
                          R"({"step": 1, "t": 0, "ranks": [{"rank": 0}]})"}) {
    EXPECT_FALSE(sph::service::parse_telemetry_line_fast(bad, 2).has_value()) << bad;
    EXPECT_TRUE(std::holds_alternative<std::string>(sph::service::parse_telemetry_line_checked(bad, 2)))
        << bad;
    EXPECT_TRUE(std::holds_alternative<std::string>(sph::service::parse_telemetry_line(bad, 2))) << bad;
  }
}

TEST(ServiceConfig, SubmitClientFollowsACaseToItsSummary) {
  TestService svc;
  TempDir dir;
  const auto case_file = dir.path / "tiny.json";
  std::ofstream(case_file) << tiny_case("fake:steps=5,sleep=0.01").dump();
  sph::service::LaunchSpec spec;
  spec.argv = {SPH_TEST_SERVICE_BIN, "submit", case_file.string(), "--url",
               "http://127.0.0.1:" + std::to_string(svc.port()), "--token-file",
               (svc.data_dir() / "token").string(), "--ranks", "2", "--set", "time.end=0.5"};
  spec.env = {"PATH=/usr/bin:/bin"};
  spec.stdout_file = dir.path / "out";
  spec.stderr_file = dir.path / "err";
  auto p = sph::service::launch(spec);
  int status = 0;
  ::waitpid(p.pid, &status, 0);
  const std::string out = sph::service::read_file(dir.path / "out").value_or("");
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0)
      << out << sph::service::read_file(dir.path / "err").value_or("");
  EXPECT_NE(out.find("state: completed"), std::string::npos) << out;
  EXPECT_NE(out.find("/api/v1/cases/1"), std::string::npos) << out;
  auto c = svc.client();
  EXPECT_DOUBLE_EQ(get_case(*c, 1)["time_end"].get<double>(), 0.5);
  // A case the validator refuses: exit code 2 and the JSON path on stderr.
  json bad = tiny_case();
  bad["physics"]["alpha"] = "lots";
  std::ofstream(case_file) << bad.dump();
  spec.argv.resize(7);
  p = sph::service::launch(spec);
  ::waitpid(p.pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 2);
  EXPECT_NE(sph::service::read_file(dir.path / "err")->find("/case/physics/alpha"), std::string::npos);
}

}  // namespace
}  // namespace svc_test
