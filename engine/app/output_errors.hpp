// Output failures of a run. Rank 0 writes gauges, telemetry, the XDMF index and the JSON files; a
// failed write is kept here and carried to every rank by the next agreement (the step's
// reduction, or Runner::check_output before a snapshot and at the end), and then all ranks stop
// together with io::OutputError (exit code 4) instead of leaving the others in a collective call.
#pragma once

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <ostream>
#include <string>
#include <utility>

namespace sph {

class OutputErrors {
 public:
  explicit OutputErrors(std::filesystem::path out) : out_(std::move(out)) {}

  // Keeps the first error (later ones are consequences of it).
  void note(std::string message) {
    if (first_.empty()) first_ = std::move(message);
  }
  // A stream that failed: "cannot write FILE in OUT (errno text)".
  void note_stream(const std::ostream& s, const char* file) {
    if (!s && first_.empty())
      first_ = std::string("cannot write ") + file + " in " + out_.string() + " (" + std::strerror(errno) + ")";
  }
  bool any() const { return !first_.empty(); }
  const std::string& first() const { return first_; }  // "" when none, on this rank

 private:
  std::filesystem::path out_;
  std::string first_;
};

}  // namespace sph
