// telemetry.ndjson: per step, per rank, the SPH, CPU, communication and balancing times, the
// particle counts and the subdomain bounds. Records are batched: every kBatch records one
// non-blocking gather to rank 0 starts, and the previous batch, by then long complete, is written,
// so the telemetry adds no synchronisation point to the step. The critical path needs each step's
// slowest rank: the per-step CPU times are kept and reduced once, at the end of the run.
#pragma once

#include <filesystem>
#include <fstream>
#include <optional>
#include <vector>

#include <mpi.h>

#include "app/output_errors.hpp"
#include "comm/collectives.hpp"
#include "comm/exchange.hpp"
#include "io/case.hpp"
#include "physics/solver.hpp"

namespace sph {

// The times of one step on this rank, in seconds (dt: the step's, of simulated time).
struct StepTimes {
  double dt = 0;
  double sph = 0;   // the step's wall time less its communication
  double cpu = 0;   // the SPH work's CPU time, without the CPU an MPI wait spins
  double comm = 0;  // communication wall time
  double lb = 0;    // the load-balance check
  double wall = 0;  // the whole step with the check
};

template <int D>
class TelemetryOutput {
 public:
  TelemetryOutput(const io::CaseConfig& cfg, MPI_Comm comm, int threads, OutputErrors& errors);

  // Rank 0: opens OUT/telemetry.ndjson (appending on a restart).
  void open(const std::filesystem::path& out, bool append);
  bool good() const { return static_cast<bool>(file_); }
  // Every step: keeps its CPU time and, every telemetry.interval steps, its record (a batch
  // full starts its gather).
  void record(const Solver<D>& solver, const comm::Exchange<D>* exchange, const StepTimes& t);
  // Collective: completes the batch in flight and writes it, then starts the gather of the
  // filled batch; final: also completes and writes that one.
  void flush(bool final);
  // Collective: every record so far written, nothing in flight (a checkpoint's sizes).
  void drain();
  // Completes the gather in flight without writing it (every rank is about to stop together).
  void abandon() { flight_.gather.wait(); }
  std::ofstream& stream() { return file_; }  // for the checkpoint's fsync
  // Collective: Σ over steps of the slowest rank's SPH CPU time (on rank 0).
  double critical_path();
  double seconds() const { return seconds_; }  // spent in record()

 private:
  static constexpr int kBatch = 32;
  static constexpr int kRecord = 9 + 2 * D;  // the last: the rank's threads
  struct Batch {
    std::vector<double> send, recv, meta;  // meta (rank 0): step, t, dt, wall per record
    comm::PendingGather gather;
  };
  void write(Batch& b);

  const io::CaseConfig& cfg_;
  MPI_Comm comm_;
  int rank_ = 0, ranks_ = 1, threads_ = 1;
  OutputErrors& errors_;
  std::ofstream file_;
  Batch fill_, flight_;
  std::vector<double> step_cpu_;
  double seconds_ = 0;
};

}  // namespace sph
