// telemetry.ndjson: per step, per rank, the SPH, CPU, communication and balancing times, the
// particle counts and the subdomain bounds. Each rank writes its own records' text, and rank 0
// joins them into lines. Records are batched: every kBatch records one non-blocking gather of
// the texts to rank 0 starts, and the previous batch, by then long complete, is written, so the
// telemetry adds no synchronisation point to the step. The critical path needs each step's
// slowest rank: the per-step CPU times are kept and reduced once, at the end of the run.
#pragma once

#include <array>
#include <cstddef>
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

// One rank's entry in a line's "ranks": what the rank measured in one step.
template <int D>
struct RankRecord {
  int rank = 0;
  double sph = 0, cpu = 0, comm = 0, lb = 0;  // StepTimes' fields
  long n_fluid = 0, n_wall = 0, n_interp = 0, n_halo = 0;
  std::array<double, D> lo{}, hi{};  // the subdomain's bounds
  int threads = 1;
};

// The longest text of a RankRecord and the NUL after it, rounded up to 8 bytes: 139 characters
// of keys, 4 + 2D numbers of at most 16 (%.9g: "-1.23456789e-100"), 6 integers of at most 20,
// and 2D - 2 commas (2D: 392 bytes, 3D: 424; a record's text is about 290).
template <int D>
inline constexpr std::size_t rank_record_slot = (139 + (4 + 2 * D) * 16 + 6 * 20 + 2 * D - 2 + 1 + 7) / 8 * 8;

// Writes r as JSON into slot[0, rank_record_slot<D>), NUL-terminated: numbers as printf's %.9g
// writes them (std::to_chars, general, 9 digits: what an ostream with setprecision(9) writes).
template <int D>
void write_rank_record(const RankRecord<D>& r, char* slot);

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
  static constexpr std::size_t kBatch = 32;
  static constexpr std::size_t kSlot = rank_record_slot<D>;
  struct Batch {
    std::vector<char> send, recv;  // each record's text in a slot of kSlot characters
    std::vector<double> meta;      // rank 0: step, t, dt, wall per record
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
