// Restart checkpoints of a run (README "Checkpoints and restart"): OUT/checkpoints/ckpt_S.bin
// with every piece of state the steps to come read, latest.json naming it and the previous one,
// and the restart that reads them back. The file format and the durable writes are io/'s
// (checkpoint.hpp, files.hpp); this is the part that gathers the state to rank 0 and gives it back
// to every rank.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include <mpi.h>

#include "app/gauge_output.hpp"
#include "app/kill_hook.hpp"
#include "app/run.hpp"
#include "app/snapshot_output.hpp"
#include "app/telemetry_output.hpp"
#include "comm/exchange.hpp"
#include "io/checkpoint.hpp"
#include "physics/solver.hpp"

namespace sph {

template <int D>
class Checkpoints {
 public:
  // What a restart read besides the solver's state.
  struct Restart {
    io::CheckpointEntry entry;
    std::vector<std::string> skipped;
    io::json meta;  // the checkpoint's: schedule, xdmf, decomposition, ...
    std::array<double, 2> dt_inputs{};
    double read_time_s = 0;  // read, check, broadcast and restore
  };

  Checkpoints(const io::CaseConfig& cfg, const RunOptions& opt, MPI_Comm comm, const KillHook& kill);

  // Collective, before the solver is attached to the decomposition (every particle is still
  // local). Rank 0 finds the checkpoint (load_latest_checkpoint), checks it against the case and
  // cuts back (or copies, for another --out) telemetry.ndjson and gauges.csv; every rank then gets
  // the same state, or the same RestartError, and restores the solver and the snapshot count.
  Restart load(Solver<D>& solver, SnapshotOutput<D>& snapshots);
  // Collective: the checkpoint of the state after the outputs due now (the schedule's next times).
  void write(const Solver<D>& solver, const comm::Exchange<D>* exchange, GaugeOutput<D>& gauges,
             TelemetryOutput<D>& telemetry, const SnapshotOutput<D>& snapshots, double next_gauge,
             double next_snap, double next_ckpt);
  io::json summary() const;  // summary.json's "checkpoints"

 private:
  const io::CaseConfig& cfg_;
  const RunOptions& opt_;
  MPI_Comm comm_;
  int rank_ = 0, ranks_ = 1;
  KillHook kill_;
  std::optional<io::CheckpointEntry> last_;  // rank 0: the newest complete checkpoint in OUT
  int count_ = 0;
  std::size_t bytes_ = 0;
  double time_ = 0, time_max_ = 0;
};

// The subdomain bounds a checkpoint's `meta` was written with, into `dec` when it had the same grid.
template <int D>
void restore_bounds(const io::json& meta, comm::Decomposition<D>& dec);

}  // namespace sph
