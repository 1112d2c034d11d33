// summary.json: what the run did (status, steps, particles, counters), what it cost (per-rank
// SPH, communication and CPU times, the communication by phase, the telemetry's own cost) and
// the case it ran. The per-rank figures are reduced to rank 0, which builds the document.
#pragma once

#include <array>
#include <chrono>
#include <optional>
#include <string>

#include <mpi.h>

#include "app/run.hpp"
#include "comm/exchange.hpp"
#include "io/case.hpp"
#include "physics/solver.hpp"

namespace sph {

// Sums over the step loop, on this rank (seconds).
struct RunTotals {
  double sph = 0, cpu = 0, comm = 0, lb = 0, step = 0;
};

// What the run's parts hand over at the end. The JSON pieces matter on rank 0 only.
template <int D>
struct SummaryInputs {
  const io::CaseConfig& cfg;
  const RunOptions& opt;
  const Solver<D>& solver;
  const comm::Exchange<D>* exchange;                          // nullptr on one rank
  std::array<double, comm::Exchange<D>::n_phases> phase_base;  // the phases' seconds before the loop
  RunTotals totals;
  std::chrono::steady_clock::time_point started;  // the run's start (wall_time_s)
  double loop_s = 0;                              // this rank's step loop
  double telemetry_s = 0;                         // this rank's time in the telemetry
  std::string status;                             // "completed" or "unstable"
  std::optional<std::string> error;               // the instability, as printed
  int snapshots = 0;
  io::json checkpoints, restart, load_balance;  // restart: null when none
};

// Collective. Rank 0 gets summary.json's document, the others null.
template <int D>
io::json summary_json(MPI_Comm comm, const SummaryInputs<D>& in);

}  // namespace sph
