#include "client.hpp"

#include <unistd.h>

#include <httplib.h>
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "io/exit_codes.hpp"
#include "util.hpp"

namespace sph::service {
namespace {

using json = nlohmann::json;

const char* k_usage =
    "usage: sph-service submit CASE.json [--url http://127.0.0.1:8080] [--token-file FILE | --data DIR]\n"
    "                          [--ranks N] [--name NAME] [--set KEY=VALUE]... [--no-follow]\n"
    "  Submits the case, follows its progress and prints the summary. The token is read from\n"
    "  --token-file, else DIR/token (default ./sph-data/token).\n"
    "  Exit code: 0 completed, 3 unstable, 2 refused (bad input), 1 otherwise.\n";

// The client for --url, from httplib's own parse of scheme://host[:port] (its
// Client(scheme_host_port) constructor; port 80 when none is given). httplib wants no path, so
// the path is cut first; and where its pattern does not match, httplib would take the whole text
// for a host name, so what it cannot parse is refused here. nullptr: not http://HOST[:PORT].
std::unique_ptr<httplib::Client> client_for(std::string url) {
  const auto scheme_end = url.find("://");
  if (const auto path = url.find('/', scheme_end == std::string::npos ? 0 : scheme_end + 3);
      path != std::string::npos)
    url.resize(path);
  static const std::regex k_authority(R"((?:[a-z]+://)?(?:\[[\d:]+\]|[^:/?#]+)(?::\d{1,5})?)");
  if (!std::regex_match(url, k_authority)) return nullptr;
  try {
    auto client = std::make_unique<httplib::Client>(url);  // throws for a scheme other than http
    if (!client->is_valid()) return nullptr;
    return client;
  } catch (const std::invalid_argument&) {
    return nullptr;
  }
}

void print_problem(const std::string& body) {
  json p = json::parse(body, nullptr, false);
  if (!p.is_object()) {
    std::cerr << body << "\n";
    return;
  }
  std::cerr << "sph-service: " << p.value("title", "error");
  if (p.contains("detail")) std::cerr << ": " << p.value("detail", "");
  std::cerr << "\n";
  if (p.contains("errors"))
    for (const auto& e : p["errors"])
      std::cerr << "  " << e.value("path", "") << ": " << e.value("message", "") << "\n";
}

}  // namespace

int submit_command(int argc, const char* const* argv) {
  std::string case_file, url = "http://127.0.0.1:8080", token_file, data_dir = "sph-data", name;
  int ranks = 1;
  bool follow = true;
  json overrides = json::object();
  for (int i = 1; i < argc; ++i)
    if (!std::strcmp(argv[i], "--help") || !std::strcmp(argv[i], "-h")) {
      std::cout << k_usage;
      return 0;
    }
  // argv[0] is "submit", which CLI11 takes for the program name.
  CLI::App app{"sph-service submit"};
  app.set_help_flag();  // answered above, with the usage text
  app.allow_extras();   // unknown words are reported below
  app.option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
  std::vector<std::string> sets;
  app.add_option("case", case_file);
  app.add_option("--url", url);
  app.add_option("--token-file", token_file);
  app.add_option("--data", data_dir);
  app.add_option("--name", name);
  app.add_option("--ranks", ranks);
  app.add_flag("--no-follow", [&](std::int64_t) { follow = false; });
  app.add_option("--set", sets)
      ->allow_extra_args(false)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  try {
    app.parse(argc, argv);
    for (const std::string& a : app.remaining())
      throw std::invalid_argument(a.rfind("--", 0) == 0 ? "unknown option " + a
                                                        : "unexpected argument " + a);
    for (const std::string& kv : sets) {
      const auto eq = kv.find('=');
      if (eq == std::string::npos || eq == 0)
        throw std::invalid_argument("--set expects KEY=VALUE");
      // Like sph-engine --set: the value is JSON when it parses, else a string.
      json v = json::parse(kv.substr(eq + 1), nullptr, false);
      overrides[kv.substr(0, eq)] = v.is_discarded() ? json(kv.substr(eq + 1)) : v;
    }
  } catch (const std::exception& e) {  // CLI::ParseError too: e.g. "--url: 1 required TEXT missing"
    std::cerr << "sph-service submit: " << e.what() << "\n" << k_usage;
    return exit_bad_input;
  }
  if (case_file.empty()) {
    std::cerr << k_usage;
    return exit_bad_input;
  }
  const auto client = client_for(url);
  if (!client) {
    std::cerr << "sph-service submit: --url must be http://HOST:PORT\n";
    return exit_bad_input;
  }
  if (token_file.empty()) token_file = (std::filesystem::path(data_dir) / "token").string();
  const auto token = read_file(token_file);
  if (!token) {
    std::cerr << "sph-service submit: cannot read the token file " << token_file << "\n";
    return exit_bad_input;
  }
  const auto text = read_file(case_file);
  if (!text) {
    std::cerr << "sph-service submit: cannot read " << case_file << "\n";
    return exit_bad_input;
  }
  json case_doc = json::parse(*text, nullptr, false);
  if (case_doc.is_discarded()) {
    std::cerr << "sph-service submit: " << case_file << " is not JSON\n";
    return exit_bad_input;
  }
  if (name.empty()) name = std::filesystem::path(case_file).stem().string();

  httplib::Client& c = *client;
  c.set_bearer_token_auth(trim(*token).c_str());
  c.set_connection_timeout(5, 0);
  c.set_read_timeout(60, 0);
  json body = {{"name", name}, {"case", case_doc}, {"ranks", ranks}};
  if (!overrides.empty()) body["overrides"] = overrides;
  auto r = c.Post("/api/v1/cases", body.dump(), "application/json");
  if (!r) {
    std::cerr << "sph-service submit: no answer from " << url << " (is the service running?)\n";
    return exit_failed;
  }
  if (r->status != 201) {
    print_problem(r->body);
    return r->status == 400 ? exit_bad_input : exit_failed;
  }
  const auto id = json::parse(r->body)["id"].get<std::int64_t>();
  const std::string path = "/api/v1/cases/" + std::to_string(id);
  std::cout << "sph-service: case " << id << " queued (" << ranks << " ranks): " << url << path
            << std::endl;
  if (!follow) return exit_ok;

  const bool tty = ::isatty(STDOUT_FILENO) != 0;
  json last;
  auto last_print = std::chrono::steady_clock::now() - std::chrono::hours(1);
  for (;;) {
    auto g = c.Get(path.c_str());
    if (g && g->status == 200) {
      last = json::parse(g->body, nullptr, false);
      const std::string state = last.value("state", "?");
      const bool done = state != "queued" && state != "running";
      const auto now = std::chrono::steady_clock::now();
      if (tty || done || now - last_print > std::chrono::seconds(5)) {
        char line[200];
        const double t = last["sim_time"].is_number() ? last["sim_time"].get<double>() : 0.0;
        const double te = last["time_end"].is_number() ? last["time_end"].get<double>() : 0.0;
        std::snprintf(line, sizeof line, "case %lld %-11s %5.1f%%  t = %.4g / %.4g s  steps %lld",
                      static_cast<long long>(id), state.c_str(),
                      100.0 * last.value("progress", 0.0), t, te,
                      static_cast<long long>(last.value("steps", 0)));
        std::cout << (tty ? "\r" : "") << line << (tty && !done ? "   " : "\n") << std::flush;
        last_print = now;
      }
      if (done) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
  }
  const std::string state = last.value("state", "");
  std::cout << "state: " << state << " (" << last.value("reason", "") << ")\n";
  if (auto s = c.Get((path + "/summary").c_str()); s && s->status == 200) {
    json sum = json::parse(s->body, nullptr, false);
    auto num = [](const json& v) { return v.is_number() ? v.dump() : std::string("-"); };
    std::cout << "steps " << num(sum["steps"]) << ", sim time " << num(sum["sim_time"])
              << " s, wall time " << num(sum["wall_time_s"]) << " s, critical path "
              << num(sum["critical_path_s"]) << " s\n";
    if (sum["engine"].is_object() && sum["engine"].contains("core_us_per_particle_step"))
      std::cout << "core-us per particle-step " << num(sum["engine"]["core_us_per_particle_step"])
                << "\n";
  }
  if (state != "completed" && last.contains("stderr_tail"))
    std::cerr << last["stderr_tail"].get<std::string>() << "\n";
  std::cout << "case: " << url << path << "  (summary: " << url << path << "/summary, files: "
            << url << path << "/artifacts)\n";
  if (state == "completed") return exit_ok;
  if (state == "unstable") return exit_unstable;
  if (state == "failed" && last.value("exit_code", json()).is_number() && last["exit_code"] == exit_bad_input) return exit_bad_input;
  return exit_failed;
}

}  // namespace sph::service
