// Runs one case to its end time and writes the outputs into the output folder.
#pragma once

#include "io/exit_codes.hpp"
#include <filesystem>
#include <stdexcept>
#include <string>

#include "io/case.hpp"

namespace sph {

struct RunOptions {
  std::filesystem::path out;
  bool quiet = false;     // no progress line even on a terminal
  std::string case_file;  // for the log only
  // --restart DIR: resume from DIR/checkpoints/latest.json (the previous checkpoint when the
  // newest is unusable). With --out DIR the same folder, telemetry.ndjson and gauges.csv are cut
  // back to their sizes at the checkpoint and appended to; snapshots keep their numbering.
  std::filesystem::path restart;
  // --threads N: OpenMP threads per rank (the pair passes, the ghosts, the integration). Any N
  // gives bitwise the same results.
  int threads = 1;
};

// A restart that cannot go ahead (no usable checkpoint, one from another case): exit code 2.
struct RestartError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Exit codes of sph-engine: io/exit_codes.hpp.

// Returns the process exit code. The case must have passed io::validate_case(doc, ranks, limits)
// (the grid against the ranks, the bounds, a fixed dt against its bound, the memory). Outputs that
// cannot be written throw io::OutputError on every rank together.
int run_case(const io::CaseConfig& cfg, const RunOptions& opt);

}  // namespace sph
