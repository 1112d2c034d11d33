#include "comm/exchange.hpp"

#include <algorithm>
#include <ctime>
#include <cstdlib>
#include <sstream>
#include <stdexcept>

#include "core/cpu_time.hpp"

namespace sph::comm {

namespace {
// Adds the wall time of a scope to the communication total and to one phase's. It stands for
// the scope's CPU time too (comm_seconds): the MPI library polls while it waits, and reading the
// thread's CPU clock is a system call (1.2 µs here) that twenty calls a step would pay for nothing.
// Where ranks share cores that is no longer so (a waiting rank yields its core, or is descheduled
// while it polls), and `cpu` (Exchange::set_cpu_timing) takes the scope's own CPU time as well.
struct CommTimer {
  double& wall;
  double& phase;
  double* cpu = nullptr;
  double t0 = MPI_Wtime();
  double c0 = cpu ? thread_cpu_seconds() : 0.0;
  ~CommTimer() {
    const double w = MPI_Wtime() - t0;
    wall += w;
    phase += w;
    if (cpu) *cpu += thread_cpu_seconds() - c0;
  }
};
}  // namespace

template <int D>
Exchange<D>::Exchange(MPI_Comm comm, Decomposition<D> decomposition, double halo_width, double cell)
    : comm_(comm), dec_(std::move(decomposition)), halo_(halo_width) {
  MPI_Comm_rank(comm_, &rank_);
  // Fault injection for the tests that prove the invariant tests can fail (never set in runs).
  if (const char* f = std::getenv("SPH_TEST_FAULT")) fault_ = f;
  if (fault_ == "thin_halo") thin_ = cell;  // every halo one lattice cell too thin
  if (fault_ == "narrow_wall_halo") narrow_ = cell;  // no wider halo near walls: the Verlet radius
  nbrs_ = dec_.neighbours(rank_, halo_);
  if (fault_ == "no_corner") {
    // drop neighbours that touch only at a corner (differ in more than one grid coordinate)
    const auto me = dec_.coords_of(rank_);
    std::erase_if(nbrs_, [&](int r) {
      const auto c = dec_.coords_of(r);
      int differ = 0;
      for (int a = 0; a < D; ++a) differ += c[a] != me[a];
      return differ > 1;
    });
  }
}

template <int D>
Exchange<D>::~Exchange() {
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (finalized) return;
  for (Transfer& t : gathers_)
    if (!t.req.empty()) MPI_Waitall(static_cast<int>(t.req.size()), t.req.data(), MPI_STATUSES_IGNORE);
  if (max_request_ != MPI_REQUEST_NULL) MPI_Wait(&max_request_, MPI_STATUS_IGNORE);
}

template <int D>
void Exchange<D>::number_imports(CommPlan& plan, std::uint32_t first_slot, int tag, int phase) {
  CommTimer timer{comm_seconds_, phase_seconds_[phase], cpu_sink()};
  const std::size_t nn = plan.ranks.size();
  std::vector<std::uint64_t> out(nn), in(nn);
  std::vector<MPI_Request> req(2 * nn, MPI_REQUEST_NULL);
  for (std::size_t k = 0; k < nn; ++k) {
    MPI_Irecv(&in[k], 1, MPI_UINT64_T, plan.ranks[k], tag, comm_, &req[k]);
    out[k] = plan.exports[k].size();
    MPI_Isend(&out[k], 1, MPI_UINT64_T, plan.ranks[k], tag, comm_, &req[nn + k]);
  }
  MPI_Waitall(static_cast<int>(req.size()), req.data(), MPI_STATUSES_IGNORE);
  plan.imports.assign(nn, {});
  std::uint32_t next = first_slot;
  for (std::size_t k = 0; k < nn; ++k)
    for (std::uint64_t c = 0; c < in[k]; ++c) plan.imports[k].push_back(next++);
}

template <int D>
void Exchange<D>::post(const CommPlan& plan, const FieldSet& f, int tag, int phase, Transfer& t) {
  CommTimer timer{comm_seconds_, phase_seconds_[phase], cpu_sink()};
  // The last sends of this transfer (the receives completed): their buffers are refilled below.
  if (!t.req.empty()) MPI_Waitall(static_cast<int>(t.req.size()), t.req.data(), MPI_STATUSES_IGNORE);
  const std::size_t nn = plan.ranks.size();
  t.phase = phase;
  t.bytes = f.bytes();
  t.out.resize(nn);
  t.in.resize(nn);
  t.req.assign(2 * nn, MPI_REQUEST_NULL);
  for (std::size_t k = 0; k < nn; ++k) {
    t.in[k].resize(plan.imports[k].size() * t.bytes);
    MPI_Irecv(t.in[k].data(), static_cast<int>(t.in[k].size()), MPI_BYTE, plan.ranks[k], tag, comm_, &t.req[k]);
  }
  for (std::size_t k = 0; k < nn; ++k) {
    t.out[k].resize(plan.exports[k].size() * t.bytes);
    f.pack(plan.exports[k], t.out[k].data());
    MPI_Isend(t.out[k].data(), static_cast<int>(t.out[k].size()), MPI_BYTE, plan.ranks[k], tag, comm_, &t.req[nn + k]);
  }
}

template <int D>
void Exchange<D>::complete(const CommPlan& plan, FieldSet& f, Transfer& t, bool keep_sends) {
  CommTimer timer{comm_seconds_, phase_seconds_[t.phase], cpu_sink()};
  const std::size_t nn = plan.ranks.size();
  std::vector<MPI_Status> st(t.req.size());
  const std::size_t waits = keep_sends ? nn : t.req.size();
  MPI_Waitall(static_cast<int>(waits), t.req.data(), st.data());
  for (std::size_t k = 0; k < nn; ++k) {
    int got = 0;
    MPI_Get_count(&st[k], MPI_BYTE, &got);
    if (static_cast<std::size_t>(got) != t.in[k].size())
      throw std::runtime_error("halo message from rank " + std::to_string(plan.ranks[k]) + " has the wrong size");
    f.unpack(plan.imports[k], t.in[k].data());
  }
  t.phase = -1;
}

template <int D>
MigrationPlan Exchange<D>::plan_migration(const std::array<const double*, D>& x, const std::uint8_t* owned,
                                          const std::uint64_t* key, std::size_t n) {
  const std::size_t nn = nbrs_.size();
  // Migration: owned particles that left this subdomain go to the adjacent one that holds them.
  MigrationPlan plan;
  plan.ranks = nbrs_;
  plan.exports.assign(nn, {});
  const SubdomainBox<D> mine = dec_.box(rank_);
  const bool count_flow = !initial_ && !moved_;
  moved_ = false;
  for (std::size_t i = 0; i < n; ++i) {
    if (!owned[i]) continue;  // old halo copies are dropped
    double pos[D];
    for (int a = 0; a < D; ++a) pos[a] = x[a][i];
    const int dest = dec_.owner(pos);
    if (dest == rank_) {
      plan.keep.push_back(static_cast<std::uint32_t>(i));
      continue;
    }
    // First call: every rank built the whole (identical) particle set and keeps its own share,
    // so distributing the particles needs no communication at all.
    if (initial_) continue;
    std::size_t k = 0;
    while (k < nn && nbrs_[k] != dest) ++k;
    if (k == nn || fault_ == "jump") {
      const bool ghost = (key[i] & Solver<D>::ghost_bit) != 0;
      std::ostringstream m;
      m << "particle " << (ghost ? "(wall) " : "") << (key[i] & ~Solver<D>::ghost_bit) << " at (" << pos[0] << ", "
        << pos[1];
      if (D == 3) m << ", " << pos[2];
      m << ") jumped from subdomain " << rank_ << " past its neighbours into subdomain " << dest;
      throw std::runtime_error(m.str());
    }
    if (fault_ == "lose_migrant") {
      fault_.clear();  // lose exactly one particle
      continue;
    }
    if (count_flow)
      for (int a = 0; a < D; ++a) {
        auto& lo = crossed_[static_cast<std::size_t>(2 * a)];
        auto& hi = crossed_[static_cast<std::size_t>(2 * a + 1)];
        if (pos[a] < mine.lo[a]) lo = std::max(lo, mine.lo[a] - pos[a]);
        if (pos[a] >= mine.hi[a]) hi = std::max(hi, pos[a] - mine.hi[a]);
      }
    plan.exports[k].push_back(static_cast<std::uint32_t>(i));
  }
  number_imports(plan, static_cast<std::uint32_t>(plan.keep.size()), 100, phase_migrate);
  initial_ = false;
  return plan;
}

template <int D>
void Exchange<D>::migrate(const MigrationPlan& plan, FieldSet& f) {
  Transfer t;
  post(plan, f, 101, phase_migrate, t);
  // The kept elements first, in their order (moved down in place), then the arrivals (complete)
  // after them.
  f.compact(plan.keep, plan.keep.size() + plan.import_count());
  complete(plan, f, t);
}

template <int D>
std::vector<std::vector<std::uint32_t>> Exchange<D>::halo_exports(const std::array<const double*, D>& x,
                                                                  const double* width, std::size_t n) const {
  // Every owned particle within its halo width of an adjacent subdomain is copied there.
  const std::size_t nn = nbrs_.size();
  std::vector<std::vector<std::uint32_t>> exports(nn);
  // Each particle's own halo width (see Solver::halo_width_of), capped at the widest.
  std::vector<double> w(n);
  for (std::size_t p = 0; p < n; ++p) {
    w[p] = std::min(halo_, width[p]) - thin_;
    if (narrow_ > 0) w[p] = std::min(w[p], narrow_);
  }
  for (std::size_t k = 0; k < nn; ++k) {
    const SubdomainBox<D> b = dec_.box(nbrs_[k]);
    for (std::size_t p = 0; p < n; ++p) {
      bool in = true;
      for (int a = 0; a < D; ++a) in = in && x[a][p] >= b.lo[a] - w[p] && x[a][p] < b.hi[a] + w[p];
      if (in) exports[k].push_back(static_cast<std::uint32_t>(p));
    }
  }
  return exports;
}

template <int D>
CommPlan Exchange<D>::plan_halo(const std::array<const double*, D>& x, const double* width, std::size_t n) {
  CommPlan plan;
  plan.ranks = nbrs_;
  plan.exports = halo_exports(x, width, n);
  number_imports(plan, static_cast<std::uint32_t>(n), 200, phase_halo);
  halo_count_ = plan.import_count();
  return plan;
}

template <int D>
void Exchange<D>::begin_gather(const CommPlan& plan, const FieldSet& f, int group) {
  if (in_flight_) throw std::logic_error("halo refresh started while another is in flight");
  if (group < 0 || group >= static_cast<int>(gathers_.size())) throw std::logic_error("unknown field group");
  in_flight_ = &gathers_[static_cast<std::size_t>(group)];
  post(plan, f, 300 + group, gather_phase(group), *in_flight_);
}

template <int D>
void Exchange<D>::end_gather(const CommPlan& plan, FieldSet& f) {
  if (!in_flight_) return;
  Transfer& t = *in_flight_;
  in_flight_ = nullptr;
  // The refreshes' sends complete in the background; a rebuild's (group_record) here.
  complete(plan, f, t, &t != &gathers_[Solver<D>::group_record]);
}

template <int D>
void Exchange<D>::max(double* v, int n) {
  CommTimer timer{comm_seconds_, phase_seconds_[phase_reduce], cpu_sink()};
  MPI_Allreduce(MPI_IN_PLACE, v, n, MPI_DOUBLE, MPI_MAX, comm_);
}

template <int D>
void Exchange<D>::begin_max(double* v, int n) {
  CommTimer timer{comm_seconds_, phase_seconds_[phase_reduce], cpu_sink()};
  MPI_Iallreduce(MPI_IN_PLACE, v, n, MPI_DOUBLE, MPI_MAX, comm_, &max_request_);
  // Open MPI's non-blocking collectives send their first round at the first progress call, not
  // at the post: without this test a rank's contribution would leave only when it waits, and a
  // faster neighbour would wait for all the work this rank does meanwhile (measured: 0.5 ms
  // waits behind 0.5 ms of work without it, 1 µs with it).
  int done = 0;
  MPI_Test(&max_request_, &done, MPI_STATUS_IGNORE);
}

template <int D>
void Exchange<D>::end_max() {
  CommTimer timer{comm_seconds_, phase_seconds_[phase_reduce], cpu_sink()};
  MPI_Wait(&max_request_, MPI_STATUS_IGNORE);
}

template <int D>
void Exchange<D>::sum(std::vector<ExactSum>& v) {
  // Each ExactSum as its two 64-bit words, gathered from every rank and added in rank order
  // (integer addition: the order does not matter, the bits are the same everywhere).
  CommTimer timer{comm_seconds_, phase_seconds_[phase_reduce], cpu_sink()};
  int size = 1;
  MPI_Comm_size(comm_, &size);
  const int n = static_cast<int>(v.size());
  std::vector<std::int64_t> words(2 * v.size());
  for (std::size_t k = 0; k < v.size(); ++k) {
    words[2 * k] = static_cast<std::int64_t>(v[k].lo());
    words[2 * k + 1] = v[k].hi();
  }
  std::vector<std::int64_t> all(words.size() * static_cast<std::size_t>(size));
  MPI_Allgather(words.data(), 2 * n, MPI_INT64_T, all.data(), 2 * n, MPI_INT64_T, comm_);
  for (std::size_t k = 0; k < v.size(); ++k) {
    ExactSum t;
    for (int r = 0; r < size; ++r) {
      const std::size_t at = (static_cast<std::size_t>(r) * v.size() + k) * 2;
      t.add(ExactSum::from_words(static_cast<std::uint64_t>(all[at]), all[at + 1]));
    }
    v[k] = t;
  }
}

template class Exchange<2>;
template class Exchange<3>;

}  // namespace sph::comm
