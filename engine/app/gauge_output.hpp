// gauges.csv: one row per gauge interval, the case's gauges (app/gauges.hpp) then the solids'
// forces and motions. Every rank computes its partial results, which combine exactly over the
// ranks (counts, maxima, ExactSums), so a row does not depend on the decomposition; rank 0 writes.
#pragma once

#include <filesystem>
#include <fstream>

#include <mpi.h>

#include "app/output_errors.hpp"
#include "io/case.hpp"
#include "physics/solver.hpp"

namespace sph {

template <int D>
class GaugeOutput {
 public:
  GaugeOutput(const io::CaseConfig& cfg, MPI_Comm comm, OutputErrors& errors);

  // Rank 0: opens OUT/gauges.csv, appending on a restart (load_restart cut it back to its size
  // at the checkpoint), else with the header row.
  void open(const std::filesystem::path& out, bool append);
  bool good() const { return static_cast<bool>(file_); }
  // Collective: the row at the solver's time, on disk at once (the service serves gauges live).
  void write(const Solver<D>& solver);
  // Rank 0: everything written so far handed to the file (a failure is noted).
  void flush();
  std::ofstream& stream() { return file_; }  // for the checkpoint's fsync

 private:
  const io::CaseConfig& cfg_;
  MPI_Comm comm_;
  int rank_ = 0, ranks_ = 1;
  OutputErrors& errors_;
  std::ofstream file_;
};

}  // namespace sph
