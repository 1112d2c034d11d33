// `sph-service submit`: a small command-line client of the API. It submits a case file,
// follows its progress on the terminal and prints the summary (used by the README's main
// command, with the service left running).
#pragma once

namespace sph::service {

// argv[0] is "submit". Returns the process exit code: 0 completed, 3 unstable, 2 refused
// (bad input), 1 anything else.
int submit_command(int argc, const char* const* argv);

}  // namespace sph::service
