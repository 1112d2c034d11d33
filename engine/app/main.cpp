// sph-engine: the command line.
//   sph-engine run CASE.json --out DIR [--restart DIR] [--set KEY=VALUE]... [--quiet]
//   sph-engine check CASE.json [--set KEY=VALUE]...
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <mpi.h>

#include "app/run.hpp"
#include "comm/collectives.hpp"
#include "io/case.hpp"
#include "io/disk.hpp"
#include "physics/case_warnings.hpp"

namespace {

#ifndef SPH_VERSION
#error "SPH_VERSION comes from CMake's project(VERSION)"
#endif
constexpr const char* version = SPH_VERSION;

void usage(FILE* f) {
  std::fprintf(f,
               "usage: sph-engine run CASE.json --out DIR [--restart DIR] [--set KEY=VALUE]... [--quiet]\n"
               "                  [--max-memory BYTES] [--threads N]\n"
               "       sph-engine check CASE.json [--set KEY=VALUE]... [--max-memory BYTES] [--ranks N]\n"
               "       sph-engine --help | --version\n"
               "\n"
               "  --set KEY=VALUE  override a case value by dotted path (VALUE parsed as JSON, else a string),\n"
               "                   e.g. --set particle_spacing=0.02 --set time.end=1.5\n"
               "  --out DIR        output folder: summary.json, gauges.csv, particles_NNNNN.h5, particles.xdmf\n"
               "  --restart DIR    resume from DIR/checkpoints/latest.json (output.checkpoint_interval writes them)\n"
               "  --quiet          no progress line\n"
               "  --threads N      threads per MPI rank (default: OMP_NUM_THREADS, else 1); results are\n"
               "                   bitwise the same for any N\n"
               "  --max-memory BYTES  memory the run may use, all ranks together (run and check; default\n"
               "                   MemAvailable of /proc/meminfo); a case estimated above it is refused\n"
               "  --ranks N        check: validate for a run on N ranks (default: the MPI size)\n"
               "exit codes: 0 finished, 1 failure, 2 bad input, 3 numerically unstable, 4 output failed\n"
               "            (no space left in the output folder, or a write failed)\n");
}

struct Args {
  std::string command, case_file, out, restart;
  std::vector<std::string> sets;
  bool quiet = false;
  std::uint64_t max_memory = 0;  // --max-memory BYTES; 0: MemAvailable
  int ranks = 0;                 // check --ranks N; 0: the MPI size
  int threads = 0;               // run --threads N; 0: OMP_NUM_THREADS, else 1
};

// The default thread count: the first number of OMP_NUM_THREADS (it may be a list, "4,2"), else 1.
int default_threads() {
  const char* v = std::getenv("OMP_NUM_THREADS");
  if (!v) return 1;
  char* end = nullptr;
  const long n = std::strtol(v, &end, 10);
  return end != v && n >= 1 && n <= 4096 ? static_cast<int>(n) : 1;
}

// Returns an error message, or empty on success. CLI11 splits the words (`--out DIR` and
// `--out=DIR`, `-q`, repeated `--set`); the checks after it are the engine's own, with the
// messages they always had. Every option is accepted by both commands unless refused below.
std::string parse_args(int argc, char** argv, Args& a) {
  if (argc < 2) return "missing command";
  if (argv[1][0] == '-') return "unknown command '" + std::string(argv[1]) + "'";  // the command comes first
  CLI::App app{"sph-engine"};
  app.set_help_flag();   // --help and --version are answered before MPI starts (main)
  app.allow_extras();    // unknown words are reported below, in the engine's words
  app.option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
  std::string max_memory, ranks, threads;
  app.add_option("command", a.command);
  app.add_option("case", a.case_file);
  app.add_option("--out", a.out);
  app.add_option("--restart", a.restart);
  // One KEY=VALUE per --set, as often as given, in order.
  app.add_option("--set", a.sets)->allow_extra_args(false)->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  app.add_flag("-q,--quiet", a.quiet);
  app.add_option("--max-memory", max_memory);
  app.add_option("--ranks", ranks);
  app.add_option("--threads", threads);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return e.what();  // e.g. "--out: 1 required TEXT missing"
  }
  for (const std::string& s : app.remaining())
    return !s.empty() && s[0] == '-' ? "unknown option '" + s + "'" : "unexpected argument '" + s + "'";
  if (app.count("--max-memory")) {
    const std::string& v = max_memory;
    char* end = nullptr;
    const unsigned long long b = std::strtoull(v.c_str(), &end, 10);
    if (v.empty() || v[0] == '-' || *end != '\0' || b == 0) return "--max-memory needs a number of bytes > 0, got '" + v + "'";
    a.max_memory = b;
  }
  if (app.count("--ranks")) {
    const std::string& v = ranks;
    char* end = nullptr;
    const long n = std::strtol(v.c_str(), &end, 10);
    if (v.empty() || *end != '\0' || n < 1 || n > 1000000) return "--ranks needs an integer >= 1, got '" + v + "'";
    a.ranks = static_cast<int>(n);
  }
  if (app.count("--threads")) {
    const std::string& v = threads;
    char* end = nullptr;
    const long n = std::strtol(v.c_str(), &end, 10);
    if (v.empty() || *end != '\0' || n < 1 || n > 4096) return "--threads needs an integer in [1, 4096], got '" + v + "'";
    a.threads = static_cast<int>(n);
  }
  if (a.case_file.empty()) return "missing CASE.json";
  if (a.command == "run" && a.out.empty()) return "run needs --out DIR";
  if (a.command != "run" && !a.restart.empty()) return "--restart is an option of run";
  if (a.command != "check" && a.ranks != 0) return "--ranks is an option of check (run uses the MPI size)";
  if (a.command != "run" && a.threads != 0) return "--threads is an option of run";
  return {};
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && (!std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h"))) {
    usage(stdout);
    return 0;
  }
  if (argc >= 2 && !std::strcmp(argv[1], "--version")) {
    std::printf("sph-engine %s\n", version);
    return 0;
  }
  // Open MPI's shared-memory transport sends a message up to its eager limit (4 KiB by default)
  // in one copy through its queues, and a larger one by a rendezvous, the receiver then reading
  // the sender's buffer with a system call. A 2D halo refresh is 5-30 KB: at 32 KiB, the largest
  // that transport takes without a larger fragment size, the refreshes go eagerly (2 ranks, 2D at
  // 0.01 m: the communication time -32 %, the step loop -1 %). The environment's value wins;
  // other MPI libraries ignore the variable.
  setenv("OMPI_MCA_btl_vader_eager_limit", "32768", 0);
  // Threads inside a rank call no MPI: only the main thread does (MPI_THREAD_FUNNELED).
  int provided = 0;
  MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided);
  int rank = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  int code = sph::exit_ok;
  try {
    Args a;
    std::string err;
    err = parse_args(argc, argv, a);
    if (err.empty() && a.command != "run" && a.command != "check") err = "unknown command '" + a.command + "'";
    if (!err.empty()) {
      if (rank == 0) {
        std::fprintf(stderr, "sph-engine: %s\n", err.c_str());
        usage(stderr);
      }
      MPI_Finalize();
      return sph::exit_bad_input;
    }
    // Every rank reads the case; if any rank fails to (a file only some ranks see), all stop.
    std::optional<sph::io::CaseConfig> loaded;
    std::optional<sph::io::CaseError> case_error;
    // The memory limit: --max-memory, or what rank 0's machine has available (one number for all
    // ranks, so that they agree on the verdict).
    sph::io::ValidationLimits limits;
    limits.max_memory_bytes = a.max_memory;
    limits.memory_limit_name = "--max-memory";
    if (a.max_memory == 0) {
      limits.max_memory_bytes =
          sph::comm::broadcast(MPI_COMM_WORLD, rank == 0 ? sph::io::available_memory_bytes() : 0ULL);
      limits.memory_limit_name = "MemAvailable";
    }
    int ranks = 1;
    MPI_Comm_size(MPI_COMM_WORLD, &ranks);
    if (a.ranks > 0) ranks = a.ranks;
    try {
      // One validation, the service's too: the case, then the run (grid against the ranks, bounds,
      // a fixed dt against its bound, the memory estimate), before anything is allocated.
      const sph::io::json doc = sph::io::read_case_file(a.case_file, a.sets);
      auto problems = sph::io::validate_case(doc, ranks, limits);
      if (!problems.empty()) throw sph::io::CaseError(std::move(problems));
      loaded = sph::io::parse_case(doc);
    } catch (const sph::io::CaseError& e) {
      case_error = e;
    }
    const int any_bad = sph::comm::all_max(MPI_COMM_WORLD, case_error ? 1 : 0);
    if (case_error) throw *case_error;
    if (any_bad) {
      MPI_Finalize();
      return sph::exit_bad_input;
    }
    const sph::io::CaseConfig& cfg = *loaded;
    // What the case asks that the physics cannot promise (outside Stokes-2, ...): said, not refused.
    if (rank == 0)
      for (const auto& w : sph::physics::case_warnings(cfg))
        std::fprintf(stderr, "sph-engine: warning: %s: %s\n", w.path.c_str(), w.message.c_str());
    if (a.command == "check") {
      if (rank == 0) {
        const auto e = sph::io::estimate_resources(cfg, ranks);
        std::printf("%s: ok (%dD, spacing %g m, %llu fluid and %llu ghost particles, about %.3g GiB on %d %s)\n",
                    a.case_file.c_str(), cfg.dimension, cfg.particle_spacing, static_cast<unsigned long long>(e.n_fluid),
                    static_cast<unsigned long long>(e.n_ghost), static_cast<double>(e.bytes) / (1024.0 * 1024 * 1024),
                    ranks, ranks == 1 ? "rank" : "ranks");
      }
    } else {
      sph::RunOptions opt{a.out, a.quiet, a.case_file, a.restart, a.threads > 0 ? a.threads : default_threads()};
      code = sph::run_case(cfg, opt);
      if (rank == 0 && !a.quiet && code == sph::exit_ok) std::printf("results in %s\n", a.out.c_str());
    }
  } catch (const sph::io::CaseError& e) {
    if (rank == 0) {
      std::fprintf(stderr, "sph-engine: invalid case:\n");
      for (const auto& p : e.problems())
        std::fprintf(stderr, "  %s: %s\n", p.path.empty() ? "(root)" : p.path.c_str(), p.message.c_str());
    }
    code = sph::exit_bad_input;
  } catch (const sph::RestartError& e) {
    // Agreed by every rank (rank 0 read the checkpoint and told the others).
    if (rank == 0) std::fprintf(stderr, "sph-engine: cannot restart: %s\n", e.what());
    code = sph::exit_bad_input;
  } catch (const sph::io::OutputError& e) {
    // Agreed by every rank (comm::agree_on_error), so no rank is left in a collective: no abort.
    if (rank == 0) std::fprintf(stderr, "sph-engine: output failed: %s\n", e.what());
    code = sph::exit_output;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sph-engine: rank %d: error: %s\n", rank, e.what());
    code = sph::exit_failed;
    // An error on one rank (error->one): the others may be waiting in a collective, so stop them all.
    sph::comm::abort_job(MPI_COMM_WORLD, sph::exit_failed);
  }
  MPI_Finalize();
  return code;
}
