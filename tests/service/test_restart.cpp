// Restart safety with the real sph-service binary: kill -9 it during a run, start it again on
// the same data folder, and find every case, the lost run `interrupted`, the committed
// telemetry intact and the database sound (PRAGMA integrity_check).
#include <sqlite3.h>
#include <sys/stat.h>
#include <sys/wait.h>

#include <fstream>
#include <regex>

#include "support.hpp"
#include "util.hpp"

namespace svc_test {
namespace {

// The real binary as a child process (in its own session, like the engine runs).
class ServiceProcess {
 public:
  ServiceProcess(const fs::path& data, const fs::path& log) : log_(log) {
    sph::service::LaunchSpec spec;
    spec.argv = {SPH_TEST_SERVICE_BIN, "--listen", "127.0.0.1:0", "--data", data.string(),
                 "--engine", SPH_TEST_FAKE_ENGINE, "--mpirun", SPH_TEST_MPIRUN,
                 "--max-ranks", "2", "--kill-grace", "1", "--poll-interval", "0.02"};
    spec.env = {"PATH=/usr/local/bin:/usr/bin:/bin"};
    spec.cwd = data.parent_path();
    spec.stdout_file = log;
    spec.stderr_file = log.string() + ".err";
    proc_ = sph::service::launch(spec);
    const auto until = std::chrono::steady_clock::now() + 20s;
    const std::regex listening("listening on http://127\\.0\\.0\\.1:([0-9]+)");
    while (std::chrono::steady_clock::now() < until && port_ <= 0) {
      std::smatch m;
      const std::string text = sph::service::read_file(log).value_or("");
      if (std::regex_search(text, m, listening)) port_ = std::stoi(m[1]);
      std::this_thread::sleep_for(20ms);
    }
    if (port_ <= 0) {
      kill9();
      throw std::runtime_error("sph-service did not start: " +
                               sph::service::read_file(log.string() + ".err").value_or(""));
    }
  }
  ~ServiceProcess() {
    if (alive_) kill9();
  }
  int port() const { return port_; }
  std::string output() const { return sph::service::read_file(log_).value_or(""); }
  void kill9() {
    ::kill(proc_.pid, SIGKILL);
    ::waitpid(proc_.pid, nullptr, 0);
    alive_ = false;
  }
  int terminate() {  // SIGTERM, then the exit status
    ::kill(proc_.pid, SIGTERM);
    int status = 0;
    ::waitpid(proc_.pid, &status, 0);
    alive_ = false;
    return status;
  }

 private:
  fs::path log_;
  sph::service::Process proc_;
  int port_ = -1;
  bool alive_ = true;
};

std::string integrity(const fs::path& db_file) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(db_file.c_str(), &db, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK) return "cannot open";
  std::string out;
  sqlite3_exec(
      db, "PRAGMA integrity_check",
      [](void* p, int, char** v, char**) {
        *static_cast<std::string*>(p) += v[0] ? v[0] : "";
        return 0;
      },
      &out, nullptr);
  sqlite3_close(db);
  return out;
}

// Kills whatever is left of a run's session when the test ends, whatever happened.
struct SessionReaper {
  pid_t sid = 0;
  ~SessionReaper() {
    if (sid > 1) sph::service::signal_session(sid, SIGKILL);
  }
};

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
    // The run outlives the service: it is an orphan now.
    EXPECT_FALSE(sph::service::session_members(orphan.sid).empty());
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
  // Telemetry committed before the kill is all there, block aggregates included.
  EXPECT_GE(lost["steps"].get<std::int64_t>(), steps_before);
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
