#include "config.hpp"

#include <unistd.h>

#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "io/case.hpp"
#include "launcher.hpp"

namespace sph::service {
namespace {

using json = nlohmann::json;

void set_listen(ServiceConfig& c, const std::string& v) {
  // HOST:PORT, [IPv6]:PORT, :PORT or PORT
  std::string host = c.host, port = v;
  if (!v.empty() && v.front() == '[') {
    const auto close = v.find(']');
    if (close == std::string::npos || close + 1 >= v.size() || v[close + 1] != ':')
      throw std::invalid_argument("--listen: expected [ADDRESS]:PORT, got '" + v + "'");
    host = v.substr(1, close - 1);
    port = v.substr(close + 2);
  } else if (const auto colon = v.rfind(':'); colon != std::string::npos) {
    if (colon > 0) host = v.substr(0, colon);
    port = v.substr(colon + 1);
  }
  std::size_t used = 0;
  int p = -1;
  try {
    p = std::stoi(port, &used);
  } catch (...) {
  }
  if (used != port.size() || p < 0 || p > 65535 || host.empty())
    throw std::invalid_argument("--listen: expected HOST:PORT with PORT in [0, 65535], got '" +
                                v + "'");
  c.host = host;
  c.port = p;
}

int to_int(const std::string& flag, const std::string& v, int lo, int hi) {
  std::size_t used = 0;
  long long x = 0;
  try {
    x = std::stoll(v, &used);
  } catch (...) {
    used = 0;
  }
  if (used == 0 || used != v.size() || x < lo || x > hi)
    throw std::invalid_argument(flag + ": expected an integer in [" + std::to_string(lo) + ", " +
                                std::to_string(hi) + "], got '" + v + "'");
  return static_cast<int>(x);
}

double to_seconds(const std::string& flag, const std::string& v, double lo, double hi) {
  std::size_t used = 0;
  double x = 0;
  try {
    x = std::stod(v, &used);
  } catch (...) {
    used = 0;
  }
  if (used == 0 || used != v.size() || !(x >= lo && x <= hi))
    throw std::invalid_argument(flag + ": expected seconds in [" + std::to_string(lo) + ", " +
                                std::to_string(hi) + "], got '" + v + "'");
  return x;
}

std::uint64_t to_bytes(const std::string& flag, const std::string& v, std::uint64_t lo) {
  std::size_t used = 0;
  unsigned long long x = 0;
  try {
    if (!v.empty() && v[0] != '-') x = std::stoull(v, &used);
  } catch (...) {
    used = 0;
  }
  if (used == 0 || used != v.size() || x < lo)
    throw std::invalid_argument(flag + ": expected a number of bytes >= " + std::to_string(lo) +
                                ", got '" + v + "'");
  return static_cast<std::uint64_t>(x);
}

void set_slurm_name(std::string& field, const std::string& flag, const std::string& v) {
  if (!v.empty())
    if (auto p = slurm_name_problem(v); !p.empty())
      throw std::invalid_argument(flag + ": " + p + ", got '" + v + "'");
  field = v;
}

using Setter = std::function<void(ServiceConfig&, const std::string&)>;

const std::map<std::string, Setter>& setters() {
  static const std::map<std::string, Setter> s = {
      {"listen", [](ServiceConfig& c, const std::string& v) { set_listen(c, v); }},
      {"data", [](ServiceConfig& c, const std::string& v) { c.data_dir = v; }},
      {"max-ranks",
       [](ServiceConfig& c, const std::string& v) { c.max_ranks = to_int("--max-ranks", v, 1, 100000); }},
      {"engine", [](ServiceConfig& c, const std::string& v) { c.engine = v; }},
      {"mpirun", [](ServiceConfig& c, const std::string& v) { c.mpirun = v; }},
      {"token-file", [](ServiceConfig& c, const std::string& v) { c.token_file = v; }},
      {"stall-timeout",
       [](ServiceConfig& c, const std::string& v) {
         c.stall_timeout_s = to_seconds("--stall-timeout", v, 0, 30 * 86400);
       }},
      {"kill-grace",
       [](ServiceConfig& c, const std::string& v) { c.kill_grace_s = to_seconds("--kill-grace", v, 0, 3600); }},
      {"poll-interval",
       [](ServiceConfig& c, const std::string& v) {
         c.poll_interval_s = to_seconds("--poll-interval", v, 0.001, 60);
       }},
      {"max-body",
       [](ServiceConfig& c, const std::string& v) {
         c.max_body_bytes = static_cast<std::size_t>(to_int("--max-body", v, 1024, 1 << 30));
       }},
      {"max-memory",
       [](ServiceConfig& c, const std::string& v) { c.max_memory_bytes = to_bytes("--max-memory", v, 1 << 20); }},
      {"http-threads",
       [](ServiceConfig& c, const std::string& v) { c.http_threads = to_int("--http-threads", v, 1, 1024); }},
      {"listen-backlog",
       [](ServiceConfig& c, const std::string& v) { c.listen_backlog = to_int("--listen-backlog", v, 1, 65535); }},
      {"header-timeout",
       [](ServiceConfig& c, const std::string& v) { c.header_timeout_s = to_seconds("--header-timeout", v, 0.01, 3600); }},
      {"read-timeout",
       [](ServiceConfig& c, const std::string& v) { c.read_timeout_s = to_seconds("--read-timeout", v, 0.01, 3600); }},
      {"request-timeout",
       [](ServiceConfig& c, const std::string& v) { c.request_timeout_s = to_seconds("--request-timeout", v, 0.01, 86400); }},
      {"write-timeout",
       [](ServiceConfig& c, const std::string& v) { c.write_timeout_s = to_seconds("--write-timeout", v, 0.01, 3600); }},
      {"keep-alive-timeout",
       [](ServiceConfig& c, const std::string& v) {
         c.keep_alive_timeout_s = to_seconds("--keep-alive-timeout", v, 0.01, 3600);
       }},
      {"launcher",
       [](ServiceConfig& c, const std::string& v) {
         if (v == "mpirun")
           c.launcher = LauncherKind::mpirun;
         else if (v == "slurm")
           c.launcher = LauncherKind::slurm;
         else
           throw std::invalid_argument("--launcher: expected mpirun or slurm, got '" + v + "'");
       }},
      {"slurm-partition",
       [](ServiceConfig& c, const std::string& v) { set_slurm_name(c.slurm.partition, "--slurm-partition", v); }},
      {"slurm-account",
       [](ServiceConfig& c, const std::string& v) { set_slurm_name(c.slurm.account, "--slurm-account", v); }},
      {"slurm-time-limit",
       [](ServiceConfig& c, const std::string& v) {
         if (!v.empty() && !parse_slurm_time_limit(v))
           throw std::invalid_argument("--slurm-time-limit: expected a Slurm time limit (MINUTES, "
                                       "MINUTES:SECONDS, HOURS:MINUTES:SECONDS, DAYS-HOURS[:MINUTES[:SECONDS]] "
                                       "or UNLIMITED), got '" + v + "'");
         c.slurm.time_limit = v;
       }},
      {"slurm-bin", [](ServiceConfig& c, const std::string& v) { c.slurm_bin = v; }},
      {"slurm-poll-interval",
       [](ServiceConfig& c, const std::string& v) {
         c.slurm_poll_s = to_seconds("--slurm-poll-interval", v, 0.05, 600);
       }},
      {"keep-alive-max",
       [](ServiceConfig& c, const std::string& v) { c.keep_alive_max = to_int("--keep-alive-max", v, 1, 1000000); }},
  };
  return s;
}

// Config file keys use underscores: {"listen": "127.0.0.1:8080", "data": "/var/lib/sph",
// "max_ranks": 8, "engine": ..., "mpirun": ..., "token_file": ..., "kill_grace": 5, ...}.
// Relative paths are taken relative to the file's folder.
void apply_config_file(ServiceConfig& c, const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw std::invalid_argument("--config: cannot read " + file.string());
  json j = json::parse(in, nullptr, false);
  if (j.is_discarded() || !j.is_object())
    throw std::invalid_argument("--config: " + file.string() + " is not a JSON object");
  const auto base = std::filesystem::absolute(file).parent_path();
  for (auto& [key, value] : j.items()) {
    std::string flag = key;
    for (char& ch : flag)
      if (ch == '_') ch = '-';
    auto it = setters().find(flag);
    if (it == setters().end() || flag == "config")
      throw std::invalid_argument("--config: unknown key '" + key + "' in " + file.string());
    std::string v;
    if (value.is_string())
      v = value.get<std::string>();
    else if (value.is_number())
      v = value.dump();
    else
      throw std::invalid_argument("--config: '" + key + "' must be a string or a number");
    const bool is_path = flag == "data" || flag == "engine" || flag == "mpirun" ||
                         flag == "token-file" || flag == "slurm-bin";
    if (is_path && !v.empty() && std::filesystem::path(v).is_relative() &&
        (flag != "mpirun" || v.find('/') != std::string::npos))
      v = (base / v).string();
    it->second(c, v);
  }
}

}  // namespace

const char* to_string(LauncherKind k) { return k == LauncherKind::slurm ? "slurm" : "mpirun"; }

std::string usage() {
  return R"(usage: sph-service [options]
  --listen HOST:PORT   address to serve on (default 127.0.0.1:8080; port 0 = any free port)
  --data DIR           SQLite database and one folder per case (default ./sph-data)
  --max-ranks N        MPI ranks shared by running cases (default: number of cores)
  --engine PATH        sph-engine binary (default: next to sph-service)
  --mpirun PATH        mpirun binary (default: mpirun on PATH)
  --token-file FILE    bearer token (default: DIR/token, generated with mode 0600)
  --kill-grace S       seconds between TERM and KILL on cancel (default 5)
  --poll-interval S    telemetry polling period (default 0.1)
  --stall-timeout S    end a run whose telemetry has not grown for S seconds (default 900; 0: never)
  --max-body BYTES     largest accepted request body (default 8388608)
  --max-memory BYTES   memory one case may use; larger cases are refused at submit
                       (default: MemAvailable when the service starts)
  --http-threads N     most connections served at once; workers start on demand (default 64)
  --listen-backlog N   pending connections the kernel queues (default 1024)
  --header-timeout S   time a request's line and headers may take in total (default 5)
  --read-timeout S     time one read of a request body may wait (default 5)
  --request-timeout S  time a whole request, headers and body, may take (default 60)
  --write-timeout S    time one write of an answer may wait (default 10)
  --keep-alive-timeout S  idle time before a kept-alive connection is closed (default 5)
  --keep-alive-max N   requests per connection (default 100)
  --launcher mpirun|slurm  how cases run: mpirun on this host within --max-ranks (default), or
                       as Slurm batch jobs (sbatch; the rank budget is Slurm's)
  --slurm-partition P  default partition of a case's job (default: Slurm's)
  --slurm-account A    default account (default: Slurm's)
  --slurm-time-limit T default time limit, sbatch --time format (default: the partition's)
  --slurm-bin DIR      where sbatch, squeue, scontrol and scancel are (default: PATH)
  --slurm-poll-interval S  how often squeue is asked about each job (default 2)
  --config FILE        JSON object with the same keys (max_ranks, token_file, ...);
                       flags on the command line win
  --help, --version
   or: sph-service submit CASE.json [--url URL] [--ranks N] [--set KEY=VALUE]...  (a client;
       see sph-service submit --help)
)";
}

// CLI11 splits the words (`--NAME VALUE`, `--NAME=VALUE`); what it leaves over and the checks
// after it are the service's own, with the messages they always had. Every flag takes exactly one
// value, the next word whatever it looks like (`--data --help` names a folder "--help"); every
// occurrence is checked, in order, and the last one wins. The first mistake on the command line
// is named: a word that is not a flag, an unknown flag, a flag without a value (the last word);
// --help and --version answer when they come before any mistake.
CommandLine parse_command_line(int argc, const char* const* argv) {
  CommandLine out;
  CLI::App app{"sph-service"};
  app.set_help_flag();  // --help and --version are answered below, with usage()
  app.allow_extras();   // unknown words, in order, in app.remaining()
  std::map<CLI::Option*, std::string> flag_of;
  for (const auto& [name, setter] : setters())
    flag_of[app.add_option("--" + name)->expected(1)->allow_extra_args(false)->multi_option_policy(
        CLI::MultiOptionPolicy::TakeAll)] = name;
  CLI::Option* config = app.add_option("--config")->expected(1)->allow_extra_args(false)->multi_option_policy(
      CLI::MultiOptionPolicy::TakeAll);
  // CLI11 2.1 reads `--NAME=` as `--NAME` waiting for the next word; the service reads it as the
  // empty value (`--slurm-partition=` clears the config file's). Such a word goes to CLI11 with a
  // NUL after the '=', which no argv word can hold, and the NUL comes off every value again.
  std::vector<std::string> words;  // reversed, as CLI11 takes them
  for (int i = argc - 1; i > 0; --i) {
    std::string w = argv[i];
    if (w.size() > 2 && w.rfind("--", 0) == 0 && w.back() == '=') w.push_back('\0');
    words.push_back(std::move(w));
  }
  const auto unmark = [](std::string w) {
    if (!w.empty() && w.back() == '\0') w.pop_back();
    return w;
  };
  try {
    std::string missing_value;  // the flag at the end of the line without its value
    try {
      app.parse(words);
    } catch (const CLI::ParseError&) {  // only "1 required missing": the last word is a flag
      missing_value = argv[argc - 1];
      if (const auto eq = missing_value.find('='); eq != std::string::npos) missing_value.resize(eq);
    }
    const std::vector<std::string> extras = app.remaining();
    for (std::size_t k = 0; k < extras.size(); ++k) {
      const std::string a = unmark(extras[k]);
      if (a == "--help" || a == "-h") {
        out.message = usage();
        return out;
      }
      if (a == "--version") {
        out.message = std::string("sph-service ") + SPH_SERVICE_VERSION + "\n";
        return out;
      }
      if (a.rfind("--", 0) != 0) throw std::invalid_argument("unexpected argument '" + a + "'");
      const auto eq = a.find('=');
      if (eq == std::string::npos && k + 1 == extras.size() && missing_value.empty() && argc > 1 &&
          a == argv[argc - 1])
        throw std::invalid_argument(a + " needs a value");
      throw std::invalid_argument("unknown option " + a.substr(0, eq));
    }
    if (!missing_value.empty()) throw std::invalid_argument(missing_value + " needs a value");
    ServiceConfig cfg;
    if (config->count() > 0) apply_config_file(cfg, unmark(config->results().back()));
    // The flags in the order given (parse_order holds one entry per value given).
    std::map<CLI::Option*, std::size_t> taken;
    for (CLI::Option* o : app.parse_order()) {
      const auto it = flag_of.find(o);
      if (it == flag_of.end()) continue;  // --config, read above
      setters().at(it->second)(cfg, unmark(o->results().at(taken[o]++)));
    }
    out.config = cfg;
  } catch (const std::exception& e) {
    out.message = std::string("sph-service: ") + e.what() + "\n" + usage();
    out.exit_code = 2;
  }
  return out;
}

void resolve_defaults(ServiceConfig& cfg, const std::filesystem::path& self) {
  if (cfg.max_ranks <= 0) {
    const long n = ::sysconf(_SC_NPROCESSORS_ONLN);
    cfg.max_ranks = n > 0 ? static_cast<int>(n) : 1;
  }
  if (cfg.engine.empty()) cfg.engine = self.parent_path() / "sph-engine";
  cfg.engine = std::filesystem::absolute(cfg.engine);
  if (::access(cfg.engine.c_str(), X_OK) != 0)
    throw std::runtime_error("engine not executable: " + cfg.engine.string() + " (use --engine)");
  const std::string mpirun = cfg.mpirun.empty() ? "mpirun" : cfg.mpirun.string();
  auto found = find_on_path(mpirun);
  if (!found) throw std::runtime_error("mpirun not found: " + mpirun + " (use --mpirun)");
  cfg.mpirun = *found;
  cfg.data_dir = std::filesystem::absolute(cfg.data_dir);
  if (cfg.launcher == LauncherKind::slurm) cfg.slurm_tools = find_slurm_tools(cfg.slurm_bin);
  if (cfg.max_memory_bytes == 0) {
    cfg.max_memory_bytes = sph::io::available_memory_bytes();
    cfg.max_memory_is_mem_available = true;
  }
}

}  // namespace sph::service
