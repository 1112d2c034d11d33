// particles_NNNNN.h5 and their XDMF index particles.xdmf: every rank writes its fluid rows into
// one parallel HDF5 file (row = global id), rank 0 keeps the index.
#pragma once

#include <filesystem>
#include <functional>
#include <optional>
#include <vector>

#include <mpi.h>

#include "app/output_errors.hpp"
#include "io/case.hpp"
#include "io/snapshot.hpp"
#include "physics/solver.hpp"

namespace sph {

template <int D>
class SnapshotOutput {
 public:
  // `agree`: the run's collective check of output errors (throws io::OutputError on every rank).
  SnapshotOutput(MPI_Comm comm, std::filesystem::path out, OutputErrors& errors, std::function<void()> agree);

  // Rank 0: opens the index; on a restart with the entries the checkpoint recorded
  // ([[name, time, n], ...]) whose files are still there.
  void open(const io::json* restart_entries);
  // From a checkpoint: the number written so far and the last one's time.
  void restore(int written, double last_time);
  // Collective: particles_NNNNN.h5 at the solver's state, and its index entry.
  void write(const Solver<D>& solver);

  int written() const { return written_; }
  double last_time() const { return last_time_; }
  io::json index_json() const;  // rank 0: the index so far, for checkpoints

 private:
  void add_entry(const io::XdmfSeries::Entry& e);

  MPI_Comm comm_;
  int rank_ = 0;
  std::filesystem::path out_;
  OutputErrors& errors_;
  std::function<void()> agree_;
  std::optional<io::XdmfSeries> xdmf_;
  std::vector<io::XdmfSeries::Entry> entries_;  // rank 0: the series so far
  int written_ = 0;
  double last_time_ = -1;
};

}  // namespace sph
