// The collectives of the run (app/), in one place, as LAMMPS keeps them in Comm: each is a thin,
// typed wrapper of one MPI call (or a fixed sequence of them), so the operations, their order and
// so every result stay exactly those the run made when it called MPI itself.
//
// Errors follow LAMMPS' two kinds:
//  - error->all: an error every rank meets, or one that is agreed first, so all ranks stop
//    together and none is left in a later collective: comm::agree_on_error (agree.hpp, each
//    rank's own error) and share_from_root (rank 0 decided, the others learn it);
//  - error->one: an error only this rank has while the others may wait in a collective: the job
//    is ended (abort_job, MPI_Abort), never left hanging.
#pragma once

#include <cstdint>
#include <span>
#include <utility>
#include <string>
#include <vector>

#include <mpi.h>

#include "core/exact_sum.hpp"

namespace sph::comm {

int rank_of(MPI_Comm comm);
int size_of(MPI_Comm comm);
void barrier(MPI_Comm comm);
double wall_seconds();  // MPI_Wtime
// Whether the ranks share cores on some node: the node's ranks times threads_per_rank exceed the
// CPUs that its ranks may run on together (the union of their affinity masks). Collective.
bool cores_shared(MPI_Comm comm, int threads_per_rank);

// --- every rank gets the result ---
// The values of every rank, rank after rank (`mine.size()` the same on every rank).
std::vector<double> all_gather(MPI_Comm comm, std::span<const double> mine);
// Element-wise over the ranks, in place.
void all_sum(MPI_Comm comm, std::span<long> v);
void all_max(MPI_Comm comm, std::span<double> v);
unsigned long long all_min(MPI_Comm comm, unsigned long long v);
int all_min(MPI_Comm comm, int v);
int all_max(MPI_Comm comm, int v);
// Element-wise exact sums over the ranks: every rank's 128-bit words are gathered and added in
// rank order, so the result is the same bits on every rank and for any decomposition.
void all_sum_exact(MPI_Comm comm, std::span<ExactSum> v);

// --- rank `root` gets the result (the others get zeros or nothing) ---
std::vector<double> gather_to_root(MPI_Comm comm, std::span<const double> mine, int root = 0);
// Every rank's own number of values, rank after rank, on `root`; `counts` (root) gets how many.
std::vector<unsigned long long> gather_varying_to_root(MPI_Comm comm, std::span<const unsigned long long> mine,
                                                       std::vector<int>& counts, int root = 0);
// As above with `per_item` doubles for each of the `counts` items of a rank.
std::vector<double> gather_varying_to_root(MPI_Comm comm, std::span<const double> mine,
                                           const std::vector<int>& counts, int per_item, int root = 0);
void sum_to_root(MPI_Comm comm, std::span<const unsigned long long> mine, std::span<unsigned long long> out,
                 int root = 0);
unsigned long long sum_to_root(MPI_Comm comm, unsigned long long mine, int root = 0);
long sum_to_root(MPI_Comm comm, long mine, int root = 0);
void max_to_root(MPI_Comm comm, std::span<const double> mine, std::span<double> out, int root = 0);
double max_to_root(MPI_Comm comm, double mine, int root = 0);

// A gather to `root` that is started now and completed later (MPI_Igather): the buffers must
// live, unchanged, until wait() returns. A default-constructed one is complete.
class PendingGather {
 public:
  PendingGather() = default;
  PendingGather(MPI_Comm comm, std::span<const char> send, std::span<char> recv, int root = 0);
  PendingGather(PendingGather&& o) noexcept : req_(o.req_) { o.req_ = MPI_REQUEST_NULL; }
  PendingGather& operator=(PendingGather&& o) noexcept {
    std::swap(req_, o.req_);
    return *this;
  }
  PendingGather(const PendingGather&) = delete;
  PendingGather& operator=(const PendingGather&) = delete;
  void wait();

 private:
  MPI_Request req_ = MPI_REQUEST_NULL;
};

// --- from `root` to every rank ---
void broadcast(MPI_Comm comm, std::string& s, int root = 0);  // the size first, then the bytes
void broadcast(MPI_Comm comm, std::vector<double>& v, int root = 0);  // in pieces of 2^28 values
void broadcast(MPI_Comm comm, std::span<double> v, int root);
void broadcast(MPI_Comm comm, std::span<char> v, int root);
unsigned long long broadcast(MPI_Comm comm, unsigned long long v, int root = 0);  // root's value

// --- errors ---
// error->all from rank `root`: its message ("" for none) reaches every rank, and the same answer
// comes back on all of them.
std::string share_from_root(MPI_Comm comm, std::string root_error, int root = 0);
// error->one: this rank cannot go on and the others may be waiting in a collective: ends the job
// with `code` when it has more than one rank, else returns (the caller exits normally).
void abort_job(MPI_Comm comm, int code);

}  // namespace sph::comm
