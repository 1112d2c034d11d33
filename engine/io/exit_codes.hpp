// Exit codes of sph-engine: one definition for the engine, the service and the client.
#pragma once

namespace sph {

// exit_output: the outputs cannot be written (no space left in the output folder, a failed write);
// every rank stops together (io::OutputError).
enum ExitCode : int { exit_ok = 0, exit_failed = 1, exit_bad_input = 2, exit_unstable = 3, exit_output = 4 };

}  // namespace sph
