// libFuzzer target "api": the HTTP API driven in-process. A real Store and RunQueue live in a
// scratch folder (the queue is not started, so nothing is ever launched: submitted cases stay
// queued and can be cancelled); the service's HttpServer with register_api/register_web listens
// on 127.0.0.1 in this process, and each input becomes one raw HTTP/1.1 request over a fresh
// connection.
//
// Input layout:
//   byte 0: method: GET, POST, GET, POST, PUT, DELETE, HEAD, OPTIONS (b % 8)
//   byte 1: bits 0-1 body framing: Content-Length, chunked, none, Content-Length with
//           Content-Type: application/json; bits 2-3 plant the body as engine output of a
//           fresh completed case before the request: none, gauges.csv, summary.json,
//           telemetry.ndjson (ingested with CaseIngest, 2 ranks); bit 4: no Authorization;
//           bit 5: a wrong bearer token
//   then text: the request target (path and query; "$ID" becomes the planted case's id, or 1),
//   header lines up to an empty line, then the body.
// Seeded cases: 1 completed (2 ranks, 40 steps of telemetry, summary, gauges, artifacts),
// 2 queued, 3 failed.
//
// Checks: no sanitizer report, no crash, an answer (no 5 s without a byte, done in 20 s), no 5xx (a client cannot cause a
// server error), JSON bodies that parse, problem+json answers that carry their status, and no
// 2xx from /api/v1 without the token but /api/v1/health.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <httplib.h>

#include <chrono>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <string_view>
#include <thread>

#include "api.hpp"
#include "config.hpp"
#include "fuzz_support.hpp"
#include "http_server.hpp"
#include "ingest.hpp"
#include "queue.hpp"
#include "store.hpp"
#include "util.hpp"

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace sph::service;

const char* const k_token = "fuzz-token-0123456789abcdef";

std::string telemetry_text(int steps, int ranks) {
  std::string out;
  for (int s = 0; s < steps; ++s) {
    json rs = json::array();
    for (int r = 0; r < ranks; ++r)
      rs.push_back({{"rank", r}, {"sph_time", 0.001 * (1 + r + s % 3)}, {"sph_cpu", 0.001},
                    {"comm_time", 0.0002 * r}, {"lb_time", 0.0}, {"n_fluid", 100 + s + r},
                    {"n_wall", 40}, {"n_interp", 10}, {"n_halo", 12},
                    {"bounds", {{"min", {0.3 * r, 0.0}}, {"max", {0.3 * (r + 1), 0.5}}}}});
    out += json{{"step", s}, {"t", 0.001 * s}, {"dt", 0.001}, {"wall_time", 0.002 * s}, {"ranks", rs}}.dump() + "\n";
  }
  return out;
}

const char* const k_summary = R"({"status":"completed","steps":40,"sim_time":0.04,"wall_time_s":0.1,
"ranks":2,"threads_per_rank":1,"n_fluid":200,"n_wall":80,"core_us_per_particle_step":1.5,
"per_rank":[{"rank":0,"sph_time":0.05,"comm_time":0.01},{"rank":1,"sph_time":0.04,"comm_time":0.02}],
"load_balance":{"e_max_mean":0.1,"critical_path_s":0.09},"peak_rss_mib":12,"lost_particles":0})";

const char* const k_gauges = "t,front,p_wall\n0,0.3,0\n0.01,0.31,12.5\n0.02,0.33,40\n";

json tiny_case() {
  return json::parse(R"({"dimension": 2, "gravity": [0, -9.81], "particle_spacing": 0.05,
    "tank": {"min": [0, 0], "max": [0.6, 0.5]}, "fluid_blocks": [{"min": [0, 0], "max": [0.3, 0.25]}],
    "fluid": {"density": 1000, "sound_speed": {"factor": 10, "reference_height": 0.25}},
    "time": {"end": 0.05}})");
}

struct Env {
  fs::path dir = sph::fuzz::scratch_dir() / "data";
  ServiceConfig cfg;
  Store* store = nullptr;
  RunQueue* queue = nullptr;
  ApiContext* ctx = nullptr;
  HttpServer* http = nullptr;
  std::thread listener;
  int port = -1;

  Env() {
    fs::create_directories(dir / "cases");
    const fs::path web = sph::fuzz::scratch_dir() / "web";
    fs::create_directories(web / "assets");
    write_file_atomic(web / "index.html", "<!doctype html><title>sph</title>\n");
    write_file_atomic(web / "assets" / "app.js", "console.log('sph');\n");
    cfg.data_dir = dir;
    cfg.max_ranks = 4;
    cfg.max_body_bytes = 1u << 20;
    store = new Store(dir / "service.db");
    RunnerConfig rc;
    rc.data_dir = dir;
    rc.engine = "/nonexistent/sph-engine";  // never launched: the queue is not started
    rc.mpirun = "/nonexistent/mpirun";
    rc.max_ranks = cfg.max_ranks;
    queue = new RunQueue(*store, rc);
    ctx = new ApiContext{*store, *queue, cfg, k_token};
    // The service's transport (service.cpp connection_limits), with short timeouts: the
    // harness half-closes every connection after its request.
    ConnectionLimits limits;
    limits.max_workers = 4;
    limits.header_timeout = limits.read_timeout = std::chrono::milliseconds(2000);
    limits.request_timeout = limits.write_timeout = std::chrono::milliseconds(3000);
    limits.max_request_bytes = 2 * cfg.max_body_bytes + limits.max_header_bytes;
    http = new HttpServer(limits);
    register_api(*http, *ctx);
    register_web(*http, web);
    seed();
    port = http->bind("127.0.0.1", 0);
    if (port <= 0) sph::fuzz::finding("cannot bind 127.0.0.1");
    listener = std::thread([this] { http->listen_after_bind(); });
    while (!http->is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    // Never destroyed: libFuzzer exits from inside the run loop, with the server still up.
    listener.detach();
  }

  // Plain writes (no fsync): the harness needs no durability, only speed.
  static void put(const fs::path& file, std::string_view content) {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out.write(content.data(), static_cast<std::streamsize>(content.size()));
  }

  std::int64_t new_case(const std::string& name, int ranks) {
    NewCase nc;
    nc.name = name;
    nc.ranks = ranks;
    nc.time_end = 0.05;
    nc.case_doc = tiny_case();
    const auto r = store->create_case(
        nc,
        [&](std::int64_t id, const json& d) {
          fs::create_directories(queue->case_dir(id));
          put(queue->case_dir(id) / "case.json", d.dump(2) + "\n");
        },
        [](std::int64_t id) { return json{{"id", id}, {"state", "queued"}}.dump(); });
    return r.id;
  }

  void seed() {
    const auto done = new_case("completed", 2);
    const auto d = queue->case_dir(done);
    write_file_atomic(d / "telemetry.ndjson", telemetry_text(40, 2));
    write_file_atomic(d / "summary.json", k_summary);
    write_file_atomic(d / "gauges.csv", k_gauges);
    write_file_atomic(d / "stderr.log", "sph-engine: finished\n");
    write_file_atomic(d / "particles_00000.h5", std::string(100, '\0'));
    write_file_atomic(d / "particles.xdmf", "<Xdmf/>\n");
    store->mark_running(done);
    CaseIngest(*store, done, 2, d / "telemetry.ndjson").poll();
    store->finish(done, CaseState::completed, "", 0, json::parse(k_summary), "");
    new_case("queued", 1);
    const auto failed = new_case("failed", 1);
    store->mark_running(failed);
    store->finish(failed, CaseState::failed, "engine exit 2", 2, std::nullopt,
                  "sph-engine: /particle_spacing: expected a number > 0\n");
  }

  // A fresh completed 2-rank case whose engine output `file` is `content`.
  std::int64_t plant(int kind, std::string_view content) {
    const auto id = new_case("planted", 2);
    const auto d = queue->case_dir(id);
    store->mark_running(id);
    std::optional<json> summary;
    if (kind == 1) put(d / "gauges.csv", content);
    if (kind == 2) {
      // As the queue reads summary.json at exit: an object, or nothing.
      json j = json::parse(content, nullptr, false);
      if (!j.is_discarded() && j.is_object()) summary = std::move(j);
      put(d / "summary.json", content);
    }
    if (kind == 3) {
      put(d / "telemetry.ndjson", content);
      CaseIngest(*store, id, 2, d / "telemetry.ndjson").poll();
    }
    store->finish(id, CaseState::completed, "", 0, summary, "");
    return id;
  }
};

Env& env() {
  static Env* e = new Env();
  return *e;
}

struct Answer {
  bool complete = false;  // the server closed the connection within the time limit
  std::string raw;
};

// libFuzzer's timeout timer delivers SIGALRM to this process without SA_RESTART, so any
// blocking call here can return EINTR. A connect() so interrupted goes on in the background
// (retrying it answers EALREADY): wait until the socket is writable and read its outcome.
int connect_loopback(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  FUZZ_CHECK(fd >= 0, std::strerror(errno));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0) return fd;
  FUZZ_CHECK(errno == EINTR, std::string("connect: ") + std::strerror(errno));
  pollfd p{fd, POLLOUT, 0};
  int r;
  while ((r = ::poll(&p, 1, 20000)) < 0 && errno == EINTR) {
  }
  FUZZ_CHECK(r == 1, "connect: not connected in 20 s after an interrupted connect()");
  int err = 0;
  socklen_t len = sizeof err;
  FUZZ_CHECK(::getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &len) == 0 && err == 0,
             std::string("connect: ") + std::strerror(err));
  return fd;
}

Answer http_exchange(int port, const std::string& request) {
  Answer a;
  const int fd = connect_loopback(port);
  // The server may answer (and close) before it has read everything: ignore EPIPE/ECONNRESET.
  std::size_t sent = 0;
  while (sent < request.size()) {
    const ssize_t n = ::send(fd, request.data() + sent, request.size() - sent, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    sent += static_cast<std::size_t>(n);
  }
  ::shutdown(fd, SHUT_WR);
  // A hang is 5 s without a byte (a loaded machine may take longer for many pipelined
  // answers, which is progress), or 20 s in all.
  using Clock = std::chrono::steady_clock;
  const auto until = Clock::now() + std::chrono::seconds(20);
  char buf[16384];
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now()).count();
    if (left <= 0) break;
    pollfd p{fd, POLLIN, 0};
    const int ready = ::poll(&p, 1, static_cast<int>(std::min<long long>(left, 5000)));
    if (ready < 0 && errno == EINTR) continue;
    if (ready <= 0) break;
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      a.complete = true;
      break;
    }
    a.raw.append(buf, static_cast<std::size_t>(n));
  }
  // Close with RST: no TIME_WAIT left behind per input.
  linger lg{1, 0};
  ::setsockopt(fd, SOL_SOCKET, SO_LINGER, &lg, sizeof lg);
  ::close(fd);
  return a;
}

std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Checks one response starting at raw[at]; returns where the next one starts, or npos when the
// rest cannot be framed (chunked, HEAD).
std::size_t check_response(const std::string& raw, std::size_t at, const std::string& method,
                           const std::string& target, bool authorised, const std::string& what) {
  FUZZ_CHECK(raw.compare(at, 9, "HTTP/1.1 ") == 0 && raw.size() >= at + 12, what);
  const int status = std::atoi(raw.substr(at + 9, 3).c_str());
  FUZZ_CHECK(status >= 100 && status < 500, "server error " + std::to_string(status) + "; " + what);
  const auto head_end = raw.find("\r\n\r\n", at);
  FUZZ_CHECK(head_end != std::string::npos, what);
  const std::string head = lower(raw.substr(at, head_end - at)) + "\r\n";
  auto header = [&head](const std::string& name) -> std::optional<std::string> {
    const auto h = head.find("\r\n" + name + ":");
    if (h == std::string::npos) return std::nullopt;
    const auto v = h + name.size() + 3;
    return head.substr(v, head.find("\r\n", v) - v);
  };
  const std::size_t body_at = head_end + 4;
  if (status < 200) return body_at;  // 100 Continue: the final answer follows
  if (header("transfer-encoding") || method == "HEAD") return std::string::npos;
  const auto length = header("content-length");
  FUZZ_CHECK(length, "an answer without Content-Length; " + what);
  const std::size_t n = std::strtoull(length->c_str(), nullptr, 10);
  FUZZ_CHECK(body_at + n <= raw.size(), "an answer shorter than its Content-Length; " + what);
  const std::string body = raw.substr(body_at, n);
  const std::string type = header("content-type").value_or("");
  const bool is_json = type.find("json") != std::string::npos && type.find("ndjson") == std::string::npos;
  if (is_json && status != 204 && status != 206 && status != 304) {
    const json j = json::parse(body, nullptr, false);
    FUZZ_CHECK(!j.is_discarded(), "the" + type + " body is not JSON; " + what);
    if (type.find("problem+json") != std::string::npos) {
      FUZZ_CHECK(j.is_object() && j.value("status", 0) == status && j.contains("type") && j.contains("title"),
                 "problem+json without its status, type or title; " + what);
    }
    if (!authorised && status < 300 && j.is_object() && target.find("/api/v1/") != std::string::npos) {
      FUZZ_CHECK(j.value("status", "") == "ok" && j.value("service", "") == "sph-service",
                 "data answered without the token; " + what);
    }
  }
  return body_at + n;
}

void check_answer(const Answer& a, const std::string& method, const std::string& target, bool authorised,
                  const std::string& request) {
  const std::string what = "request:\n" + request.substr(0, 2000) + "\nanswer:\n" + a.raw.substr(0, 2000);
  FUZZ_CHECK(a.complete, "no answer byte for 5 s, or not done in 20 s; " + what);
  // httplib may drop a connection whose request it cannot read (empty answer). A body it does
  // not expect (GET) is read as the next pipelined request: every answer is checked.
  std::size_t at = 0;
  for (int k = 0; at != std::string::npos && at < a.raw.size(); ++k)
    at = check_response(a.raw, at, k == 0 ? method : "", target, authorised && k == 0, what);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 3) return 0;
  Env& e = env();
  static const char* const methods[] = {"GET", "POST", "GET", "POST", "PUT", "DELETE", "HEAD", "OPTIONS"};
  const std::string method = methods[data[0] % 8];
  const unsigned framing = data[1] & 3u, plant = (data[1] >> 2) & 3u;
  const bool no_auth = data[1] & 16u, wrong_auth = data[1] & 32u;
  std::string_view text(reinterpret_cast<const char*>(data + 2), size - 2);

  auto take_line = [&text] {
    const auto nl = text.find('\n');
    std::string_view l = text.substr(0, nl);
    text.remove_prefix(nl == std::string_view::npos ? text.size() : nl + 1);
    if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
    return std::string(l);
  };
  std::string target = take_line();
  std::vector<std::string> headers;
  while (!text.empty()) {
    std::string h = take_line();
    if (h.empty()) break;
    headers.push_back(std::move(h));
  }
  std::string body(text);

  const std::int64_t id = plant ? e.plant(static_cast<int>(plant), body) : 1;
  // A planted body is engine output; a GET does not send it too (httplib would read it as
  // pipelined requests, one 400 per line).
  if (plant && (method == "GET" || method == "HEAD" || method == "OPTIONS")) body.clear();
  for (auto at = target.find("$ID"); at != std::string::npos; at = target.find("$ID"))
    target.replace(at, 3, std::to_string(id));
  for (auto& c : target)
    if (c == '\r' || c == '\n') c = ' ';

  std::string req = method + " " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\n";
  const bool authorised = !no_auth && !wrong_auth;
  if (!no_auth) req += std::string("Authorization: Bearer ") + (wrong_auth ? "wrong-token" : k_token) + "\r\n";
  for (const auto& h : headers) req += h + "\r\n";
  if (framing == 0 || framing == 3) {
    if (framing == 3) req += "Content-Type: application/json\r\n";
    req += "Content-Length: " + std::to_string(body.size()) + "\r\n\r\n" + body;
  } else if (framing == 1) {
    req += "Transfer-Encoding: chunked\r\n\r\n";
    // Chunks of 1, 2, 4, ... bytes, then the last chunk.
    std::size_t at = 0;
    for (std::size_t n = 1; at < body.size(); n *= 2) {
      const std::size_t k = std::min(n, body.size() - at);
      char len[32];
      std::snprintf(len, sizeof len, "%zx\r\n", k);
      req += len + body.substr(at, k) + "\r\n";
      at += k;
    }
    req += "0\r\n\r\n";
  } else {
    req += "\r\n" + body;
  }
  const Answer a = http_exchange(e.port, req);
  static const bool verbose = std::getenv("SPH_FUZZ_VERBOSE") != nullptr;  // replaying a seed by hand
  if (verbose) std::fprintf(stderr, "---- request\n%.4000s\n---- answer\n%.4000s\n", req.c_str(), a.raw.c_str());
  check_answer(a, method, target, authorised, req);
  if (plant) {
    std::error_code ec;
    fs::remove_all(e.queue->case_dir(id), ec);
  }
  return 0;
}
