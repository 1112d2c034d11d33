// The run's dynamic load balancing (README "Dynamic load balancing"): when to measure, what, and
// the boundary moves that follow. The arithmetic is balancer.hpp's (pure, unit-tested); this is
// the part that measures the ranks and talks to them (one allgather per check).
#pragma once

#include <array>
#include <vector>

#include <mpi.h>

#include "balance/balancer.hpp"
#include "comm/exchange.hpp"
#include "io/case.hpp"
#include "physics/solver.hpp"

namespace sph::balance {

// load_balance.initial's first part, before the particles are distributed (every rank holds them
// all, and computes the same boundaries): the boundaries that split the particle measure's
// profiles evenly, each subdomain at least min_width wide. No MPI.
template <int D>
void initial_cut(const Solver<D>& solver, comm::Decomposition<D>& dec, double min_width);

template <int D>
class LoadBalance {
 public:
  LoadBalance(const io::CaseConfig& cfg, MPI_Comm comm);

  // Before the first step (more than one rank): the move rules, and with load_balance.initial
  // (not on a restart) boundary iterations by particle count, from initial_cut's boundaries.
  void start(Solver<D>& solver, comm::Exchange<D>& exchange, bool restarted);
  // After every step; every load_balance.interval steps: measure, record E_max and move the
  // boundaries by the reference distances of the particles that crossed since the last check.
  // One allgather carries each rank's load and its crossings. Returns its seconds (0 between
  // checks, with one rank or the measure "none").
  double check(Solver<D>& solver, comm::Exchange<D>* exchange, double sph_s, double cpu_s);
  // summary.json's "load_balance" (E_max after the initial transient: the first 10 % of the
  // checks are left out).
  io::json summary(double check_time_share, double critical_path_s) const;

 private:
  // The load of this rank by the case's measure: calculation particles N_f + N_w + N_in + N_ip
  // (seed eq. 12), or the SPH time since the last check (eqs. 13-14), as wall or CPU time.
  double local_load(const Solver<D>& solver, const comm::Exchange<D>& exchange, const std::string& measure,
                    double sph_s, double cpu_s) const;
  void initial(Solver<D>& solver, comm::Exchange<D>& exchange);

  const io::CaseConfig& cfg_;
  MPI_Comm comm_;
  int ranks_ = 1;
  MoveRules rules_;
  std::vector<double> e_max_;
  int initial_iterations_ = 0;
  double initial_e_max_ = 0;
  double sph_s_ = 0, cpu_s_ = 0;  // load since the last check
};

}  // namespace sph::balance
