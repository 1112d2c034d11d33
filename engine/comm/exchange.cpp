#include "comm/exchange.hpp"

#include <algorithm>
#include <ctime>
#include <cstdlib>
#include <sstream>
#include <stdexcept>

namespace sph::comm {

namespace {
double thread_cpu() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// Adds the wall and thread CPU time of a scope to the communication totals and its wall time to
// one phase's.
struct CommTimer {
  double& wall;
  double& cpu;
  double& phase;
  double t0 = MPI_Wtime(), c0 = thread_cpu();
  ~CommTimer() {
    const double w = MPI_Wtime() - t0;
    wall += w;
    phase += w;
    cpu += thread_cpu() - c0;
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
std::vector<std::vector<double>> Exchange<D>::exchange(const std::vector<std::vector<double>>& buf, int tag, int phase) {
  // One round of messages: every send is posted, then each neighbour's message is probed for
  // its size and received (the sizes need no round of their own).
  CommTimer timer{comm_seconds_, comm_cpu_seconds_, phase_seconds_[phase]};
  const std::size_t nn = nbrs_.size();
  std::vector<MPI_Request> req(nn);
  for (std::size_t k = 0; k < nn; ++k)
    MPI_Isend(buf[k].data(), static_cast<int>(buf[k].size()), MPI_DOUBLE, nbrs_[k], tag, comm_, &req[k]);
  std::vector<std::vector<double>> in(nn);
  for (std::size_t k = 0; k < nn; ++k) {
    MPI_Status st;
    MPI_Probe(nbrs_[k], tag, comm_, &st);
    int count = 0;
    MPI_Get_count(&st, MPI_DOUBLE, &count);
    in[k].resize(static_cast<std::size_t>(count));
    MPI_Recv(in[k].data(), count, MPI_DOUBLE, nbrs_[k], tag, comm_, MPI_STATUS_IGNORE);
  }
  MPI_Waitall(static_cast<int>(nn), req.data(), MPI_STATUSES_IGNORE);
  return in;
}

template <int D>
void Exchange<D>::redistribute(Solver<D>& s) {
  constexpr int rs = Solver<D>::group_size(Solver<D>::group_record);
  const std::size_t nn = nbrs_.size();
  // Migration: owned particles that left this subdomain go to the adjacent one that holds them.
  std::vector<std::uint32_t> keep;
  std::vector<std::vector<double>> out(nn);
  const SubdomainBox<D> mine = dec_.box(rank_);
  const bool count_flow = !initial_ && !moved_;
  moved_ = false;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (!s.owned(i)) continue;  // old halo copies are dropped
    double pos[D];
    for (int a = 0; a < D; ++a) pos[a] = s.x()[a][i];
    const int dest = dec_.owner(pos);
    if (dest == rank_) {
      keep.push_back(static_cast<std::uint32_t>(i));
      continue;
    }
    // First call: every rank built the whole (identical) particle set and keeps its own share,
    // so distributing the particles needs no communication at all.
    if (initial_) continue;
    std::size_t k = 0;
    while (k < nn && nbrs_[k] != dest) ++k;
    if (k == nn || fault_ == "jump") {
      std::ostringstream m;
      m << "particle " << (s.is_ghost(i) ? "(wall) " : "") << s.gid(i) << " at (" << pos[0] << ", " << pos[1];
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
    const std::size_t at = out[k].size();
    out[k].resize(at + rs);
    s.pack(Solver<D>::group_record, i, &out[k][at]);
  }
  const auto arrived = exchange(out, 100, phase_migrate);
  std::vector<double> arrivals;
  for (const auto& v : arrived) arrivals.insert(arrivals.end(), v.begin(), v.end());

  // Halo: every owned particle within the halo width of an adjacent subdomain is copied there.
  // Evaluate on the new owned set: kept particles, then arrivals, as rebuild() lays them out.
  std::vector<double> owned_records((keep.size()) * rs);
  for (std::size_t k = 0; k < keep.size(); ++k) s.pack(Solver<D>::group_record, keep[k], &owned_records[k * rs]);
  owned_records.insert(owned_records.end(), arrivals.begin(), arrivals.end());
  const std::size_t n_owned = owned_records.size() / rs;
  std::vector<std::vector<double>> halo_out(nn);
  send_.assign(nn, {});
  // Each particle's own halo width (see Solver::halo_width_of).
  std::vector<double> width(n_owned);
  for (std::size_t p = 0; p < n_owned; ++p) {
    width[p] = std::min(halo_, s.halo_width_of(&owned_records[p * rs])) - thin_;
    if (narrow_ > 0) width[p] = std::min(width[p], narrow_);
  }
  for (std::size_t k = 0; k < nn; ++k) {
    const SubdomainBox<D> b = dec_.box(nbrs_[k]);
    for (std::size_t p = 0; p < n_owned; ++p) {
      const double* rec = &owned_records[p * rs];  // record starts with the position
      const double w = width[p];
      bool in = true;
      for (int a = 0; a < D; ++a) in = in && rec[a] >= b.lo[a] - w && rec[a] < b.hi[a] + w;
      if (!in) continue;
      // Refreshes move fluid only: every rank interpolates its halo ghosts itself.
      if (!Solver<D>::record_is_ghost(rec)) send_[k].push_back(static_cast<std::uint32_t>(p));
      halo_out[k].insert(halo_out[k].end(), rec, rec + rs);
    }
  }
  const auto halo_in = exchange(halo_out, 200, phase_halo);
  std::vector<double> halo;
  recv_.assign(nn, {});
  std::uint32_t next = static_cast<std::uint32_t>(n_owned);
  halo_count_ = 0;
  for (std::size_t k = 0; k < nn; ++k) {
    const std::size_t count = halo_in[k].size() / rs;
    for (std::size_t c = 0; c < count; ++c, ++next)
      if (!Solver<D>::record_is_ghost(&halo_in[k][c * rs])) recv_[k].push_back(next);
    halo_count_ += count;
    halo.insert(halo.end(), halo_in[k].begin(), halo_in[k].end());
  }
  s.rebuild(keep, arrivals, halo);
  plan_nbrs_ = nbrs_;
  initial_ = false;
}

template <int D>
void Exchange<D>::reordered(const std::vector<std::uint32_t>& order) {
  std::vector<std::uint32_t> where(order.size());
  for (std::size_t k = 0; k < order.size(); ++k) where[order[k]] = static_cast<std::uint32_t>(k);
  for (auto* lists : {&send_, &recv_})
    for (auto& l : *lists)
      for (auto& i : l) i = where[i];
}

template <int D>
void Exchange<D>::begin_refresh(Solver<D>& s, int group) {
  if (pending_group_ >= 0) throw std::logic_error("halo refresh started while another is in flight");
  CommTimer timer{comm_seconds_, comm_cpu_seconds_, phase_seconds_[refresh_phase(group)]};
  const int gs = Solver<D>::group_size(group);
  const std::size_t nn = plan_nbrs_.size();
  refresh_out_.resize(nn);
  refresh_in_.resize(nn);
  refresh_req_.assign(2 * nn, MPI_REQUEST_NULL);
  const int tag = 300 + group;
  for (std::size_t k = 0; k < nn; ++k) {
    refresh_in_[k].resize(recv_[k].size() * static_cast<std::size_t>(gs));
    MPI_Irecv(refresh_in_[k].data(), static_cast<int>(refresh_in_[k].size()), MPI_DOUBLE, plan_nbrs_[k], tag, comm_,
              &refresh_req_[k]);
  }
  for (std::size_t k = 0; k < nn; ++k) {
    auto& out = refresh_out_[k];
    out.resize(send_[k].size() * static_cast<std::size_t>(gs));
    for (std::size_t p = 0; p < send_[k].size(); ++p) s.pack(group, send_[k][p], &out[p * gs]);
    MPI_Isend(out.data(), static_cast<int>(out.size()), MPI_DOUBLE, plan_nbrs_[k], tag, comm_, &refresh_req_[nn + k]);
  }
  pending_group_ = group;
}

template <int D>
void Exchange<D>::end_refresh(Solver<D>& s) {
  if (pending_group_ < 0) return;
  CommTimer timer{comm_seconds_, comm_cpu_seconds_, phase_seconds_[refresh_phase(pending_group_)]};
  const std::size_t nn = plan_nbrs_.size();
  std::vector<MPI_Status> st(refresh_req_.size());
  MPI_Waitall(static_cast<int>(refresh_req_.size()), refresh_req_.data(), st.data());
  const int gs = Solver<D>::group_size(pending_group_);
  for (std::size_t k = 0; k < nn; ++k) {
    int got = 0;
    MPI_Get_count(&st[k], MPI_DOUBLE, &got);
    if (static_cast<std::size_t>(got) != refresh_in_[k].size())
      throw std::runtime_error("halo refresh from rank " + std::to_string(plan_nbrs_[k]) + " has the wrong size");
    for (std::size_t p = 0; p < recv_[k].size(); ++p) s.unpack(pending_group_, recv_[k][p], &refresh_in_[k][p * gs]);
  }
  pending_group_ = -1;
}

template <int D>
void Exchange<D>::max(double* v, int n) {
  CommTimer timer{comm_seconds_, comm_cpu_seconds_, phase_seconds_[phase_reduce]};
  MPI_Allreduce(MPI_IN_PLACE, v, n, MPI_DOUBLE, MPI_MAX, comm_);
}

template <int D>
void Exchange<D>::sum(std::vector<ExactSum>& v) {
  // Each ExactSum as its two 64-bit words, gathered from every rank and added in rank order
  // (integer addition: the order does not matter, the bits are the same everywhere).
  CommTimer timer{comm_seconds_, comm_cpu_seconds_, phase_seconds_[phase_reduce]};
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
