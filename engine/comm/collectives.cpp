#include "comm/collectives.hpp"

#include <algorithm>
#include <cstddef>

#include <sched.h>

namespace sph::comm {

namespace {
int count_of(std::size_t n) { return static_cast<int>(n); }
}  // namespace

int rank_of(MPI_Comm comm) {
  int r = 0;
  MPI_Comm_rank(comm, &r);
  return r;
}

int size_of(MPI_Comm comm) {
  int s = 1;
  MPI_Comm_size(comm, &s);
  return s;
}

void barrier(MPI_Comm comm) { MPI_Barrier(comm); }

double wall_seconds() { return MPI_Wtime(); }

bool cores_shared(MPI_Comm comm, int threads_per_rank) {
  MPI_Comm node = MPI_COMM_NULL;
  MPI_Comm_split_type(comm, MPI_COMM_TYPE_SHARED, 0, MPI_INFO_NULL, &node);
  int local = 1;
  MPI_Comm_size(node, &local);
  cpu_set_t mask;
  CPU_ZERO(&mask);
  if (sched_getaffinity(0, sizeof mask, &mask) != 0) CPU_ZERO(&mask);
  MPI_Allreduce(MPI_IN_PLACE, &mask, static_cast<int>(sizeof mask), MPI_BYTE, MPI_BOR, node);
  MPI_Comm_free(&node);
  const int cpus = CPU_COUNT(&mask);
  int shared = cpus > 0 && local * threads_per_rank > cpus ? 1 : 0;
  MPI_Allreduce(MPI_IN_PLACE, &shared, 1, MPI_INT, MPI_MAX, comm);
  return shared != 0;
}

std::vector<double> all_gather(MPI_Comm comm, std::span<const double> mine) {
  std::vector<double> all(mine.size() * static_cast<std::size_t>(size_of(comm)));
  MPI_Allgather(mine.data(), count_of(mine.size()), MPI_DOUBLE, all.data(), count_of(mine.size()), MPI_DOUBLE, comm);
  return all;
}

void all_sum(MPI_Comm comm, std::span<long> v) {
  std::vector<long> out(v.size());
  MPI_Allreduce(v.data(), out.data(), count_of(v.size()), MPI_LONG, MPI_SUM, comm);
  std::copy(out.begin(), out.end(), v.begin());
}

void all_max(MPI_Comm comm, std::span<double> v) {
  std::vector<double> out(v.size());
  MPI_Allreduce(v.data(), out.data(), count_of(v.size()), MPI_DOUBLE, MPI_MAX, comm);
  std::copy(out.begin(), out.end(), v.begin());
}

unsigned long long all_min(MPI_Comm comm, unsigned long long v) {
  unsigned long long out = 0;
  MPI_Allreduce(&v, &out, 1, MPI_UNSIGNED_LONG_LONG, MPI_MIN, comm);
  return out;
}

int all_min(MPI_Comm comm, int v) {
  int out = 0;
  MPI_Allreduce(&v, &out, 1, MPI_INT, MPI_MIN, comm);
  return out;
}

int all_max(MPI_Comm comm, int v) {
  int out = 0;
  MPI_Allreduce(&v, &out, 1, MPI_INT, MPI_MAX, comm);
  return out;
}

void all_sum_exact(MPI_Comm comm, std::span<ExactSum> v) {
  const std::size_t n = v.size(), size = static_cast<std::size_t>(size_of(comm));
  std::vector<std::uint64_t> lo(n);
  std::vector<std::int64_t> hi(n);
  for (std::size_t k = 0; k < n; ++k) {
    lo[k] = v[k].lo();
    hi[k] = v[k].hi();
  }
  std::vector<std::uint64_t> all_lo(n * size);
  std::vector<std::int64_t> all_hi(n * size);
  MPI_Allgather(lo.data(), count_of(n), MPI_UINT64_T, all_lo.data(), count_of(n), MPI_UINT64_T, comm);
  MPI_Allgather(hi.data(), count_of(n), MPI_INT64_T, all_hi.data(), count_of(n), MPI_INT64_T, comm);
  for (std::size_t k = 0; k < n; ++k) {
    ExactSum t;
    for (std::size_t r = 0; r < size; ++r) t.add(ExactSum::from_words(all_lo[r * n + k], all_hi[r * n + k]));
    v[k] = t;
  }
}

std::vector<double> gather_to_root(MPI_Comm comm, std::span<const double> mine, int root) {
  std::vector<double> all(mine.size() * static_cast<std::size_t>(size_of(comm)));
  MPI_Gather(mine.data(), count_of(mine.size()), MPI_DOUBLE, all.data(), count_of(mine.size()), MPI_DOUBLE, root,
             comm);
  return all;
}

std::vector<unsigned long long> gather_varying_to_root(MPI_Comm comm, std::span<const unsigned long long> mine,
                                                       std::vector<int>& counts, int root) {
  const bool at_root = rank_of(comm) == root;
  int n = count_of(mine.size());
  counts.assign(static_cast<std::size_t>(size_of(comm)), 0);
  MPI_Gather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, root, comm);
  std::vector<int> displ(counts.size());
  std::size_t total = 0;
  for (std::size_t r = 0; r < counts.size(); ++r) {
    displ[r] = static_cast<int>(total);
    total += static_cast<std::size_t>(counts[r]);
  }
  std::vector<unsigned long long> all(at_root ? total : 0);
  MPI_Gatherv(mine.data(), n, MPI_UNSIGNED_LONG_LONG, all.data(), counts.data(), displ.data(), MPI_UNSIGNED_LONG_LONG,
              root, comm);
  return all;
}

std::vector<double> gather_varying_to_root(MPI_Comm comm, std::span<const double> mine, const std::vector<int>& counts,
                                           int per_item, int root) {
  const bool at_root = rank_of(comm) == root;
  std::vector<int> rcounts(counts.size()), rdispl(counts.size());
  std::size_t total = 0;
  for (std::size_t r = 0; r < counts.size(); ++r) {
    rcounts[r] = counts[r] * per_item;
    rdispl[r] = static_cast<int>(total) * per_item;
    total += static_cast<std::size_t>(counts[r]);
  }
  std::vector<double> all(at_root ? total * static_cast<std::size_t>(per_item) : 0);
  MPI_Gatherv(mine.data(), count_of(mine.size()), MPI_DOUBLE, all.data(), rcounts.data(), rdispl.data(), MPI_DOUBLE,
              root, comm);
  return all;
}

void sum_to_root(MPI_Comm comm, std::span<const unsigned long long> mine, std::span<unsigned long long> out, int root) {
  MPI_Reduce(mine.data(), out.data(), count_of(mine.size()), MPI_UNSIGNED_LONG_LONG, MPI_SUM, root, comm);
}

unsigned long long sum_to_root(MPI_Comm comm, unsigned long long mine, int root) {
  unsigned long long out = 0;
  MPI_Reduce(&mine, &out, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, root, comm);
  return out;
}

long sum_to_root(MPI_Comm comm, long mine, int root) {
  long out = 0;
  MPI_Reduce(&mine, &out, 1, MPI_LONG, MPI_SUM, root, comm);
  return out;
}

void max_to_root(MPI_Comm comm, std::span<const double> mine, std::span<double> out, int root) {
  MPI_Reduce(mine.data(), out.data(), count_of(mine.size()), MPI_DOUBLE, MPI_MAX, root, comm);
}

double max_to_root(MPI_Comm comm, double mine, int root) {
  double out = 0;
  MPI_Reduce(&mine, &out, 1, MPI_DOUBLE, MPI_MAX, root, comm);
  return out;
}

PendingGather::PendingGather(MPI_Comm comm, std::span<const char> send, std::span<char> recv, int root) {
  const int count = count_of(send.size());
  MPI_Igather(send.data(), count, MPI_CHAR, recv.data(), count, MPI_CHAR, root, comm, &req_);
}

void PendingGather::wait() { MPI_Wait(&req_, MPI_STATUS_IGNORE); }

void broadcast(MPI_Comm comm, std::string& s, int root) {
  unsigned long long n = s.size();
  MPI_Bcast(&n, 1, MPI_UNSIGNED_LONG_LONG, root, comm);
  s.resize(n);
  MPI_Bcast(s.data(), static_cast<int>(n), MPI_CHAR, root, comm);
}

void broadcast(MPI_Comm comm, std::vector<double>& v, int root) {
  unsigned long long n = v.size();
  MPI_Bcast(&n, 1, MPI_UNSIGNED_LONG_LONG, root, comm);
  v.resize(n);
  constexpr std::size_t chunk = std::size_t{1} << 28;
  for (std::size_t at = 0; at < n; at += chunk)
    MPI_Bcast(v.data() + at, static_cast<int>(std::min<std::size_t>(chunk, n - at)), MPI_DOUBLE, root, comm);
}

void broadcast(MPI_Comm comm, std::span<double> v, int root) {
  MPI_Bcast(v.data(), count_of(v.size()), MPI_DOUBLE, root, comm);
}

void broadcast(MPI_Comm comm, std::span<char> v, int root) {
  MPI_Bcast(v.data(), count_of(v.size()), MPI_CHAR, root, comm);
}

unsigned long long broadcast(MPI_Comm comm, unsigned long long v, int root) {
  MPI_Bcast(&v, 1, MPI_UNSIGNED_LONG_LONG, root, comm);
  return v;
}

std::string share_from_root(MPI_Comm comm, std::string root_error, int root) {
  broadcast(comm, root_error, root);
  return root_error;
}

void abort_job(MPI_Comm comm, int code) {
  if (size_of(comm) > 1) MPI_Abort(comm, code);
}

}  // namespace sph::comm
