// Runs one case to its end time and writes the outputs into the output folder.
#pragma once

#include <filesystem>

#include "io/case.hpp"

namespace sph {

struct RunOptions {
  std::filesystem::path out;
  bool quiet = false;     // no progress line even on a terminal
  std::string case_file;  // for the log only
};

// Exit codes of sph-engine.
enum ExitCode : int { exit_ok = 0, exit_failed = 1, exit_bad_input = 2, exit_unstable = 3 };

// Returns the process exit code. Bad input found after parsing (a fixed dt above the stability
// bound) is thrown as io::CaseError like parse errors.
int run_case(const io::CaseConfig& cfg, const RunOptions& opt);

}  // namespace sph
