// The comm layer's plans (comm/exchange.hpp) against brute force, on the ranks the test runs on
// (tests/mpi/CMakeLists.txt registers it at 1 to 4; as a plain unit test it runs on 1). Every rank
// generates the same particle cloud, so each can scan all of it for what it should receive.
#include <gtest/gtest.h>
#include <mpi.h>

#include <algorithm>
#include <map>
#include <numeric>
#include <random>

#include "comm/exchange.hpp"

namespace {

constexpr double halo_max = 0.15;  // the widest halo (Exchange's halo_width)

template <int D>
sph::comm::Decomposition<D> decomposition(int ranks) {
  std::array<int, D> grid{};
  grid.fill(1);
  if (ranks == 4) {
    grid[0] = 2;
    grid[D - 1] = 2;
  } else {
    grid[0] = ranks;
  }
  std::array<double, D> lo{}, hi{};
  hi.fill(1.0);
  // uneven boundaries along x for 2 ranks: the plan must not rely on symmetry
  std::array<std::vector<double>, 3> bounds{};
  if (ranks == 2) bounds[0] = {0.37};
  return sph::comm::Decomposition<D>(grid, lo, hi, bounds);
}

// The same cloud on every rank: particles over the domain and a little beyond it (as wall
// particles lie outside the decomposed domain, owned by the edge subdomains), each with its own
// halo width, some above the widest (the plan caps them).
template <int D>
struct Cloud {
  std::array<std::vector<double>, D> x;
  std::vector<std::uint64_t> gid;
  std::vector<double> width;
  std::vector<double> value;  // a field to refresh
};

template <int D>
Cloud<D> cloud(std::size_t n, unsigned seed) {
  std::mt19937_64 gen(seed);
  std::uniform_real_distribution<double> pos(-0.1, 1.1), w(0.02, 0.2);
  Cloud<D> c;
  for (std::size_t i = 0; i < n; ++i) {
    for (int a = 0; a < D; ++a) c.x[a].push_back(pos(gen));
    c.gid.push_back(i);
    c.width.push_back(w(gen));
    c.value.push_back(static_cast<double>(i) * 0.5);
  }
  return c;
}

template <int D>
sph::FieldSet fields(Cloud<D>& c) {
  sph::FieldSet f;
  f.add(c.x).add(c.gid).add(c.width).add(c.value);
  return f;
}

template <int D>
std::array<const double*, D> positions(const Cloud<D>& c) {
  std::array<const double*, D> p;
  for (int a = 0; a < D; ++a) p[a] = c.x[a].data();
  return p;
}

// gid -> owning rank, gathered from every rank's owned particles.
std::map<std::uint64_t, int> owners(const std::vector<std::uint64_t>& mine) {
  int size = 1;
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  const int n = static_cast<int>(mine.size());
  std::vector<int> counts(static_cast<std::size_t>(size)), offs(static_cast<std::size_t>(size));
  MPI_Allgather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, MPI_COMM_WORLD);
  std::exclusive_scan(counts.begin(), counts.end(), offs.begin(), 0);
  std::vector<std::uint64_t> all(static_cast<std::size_t>(offs.back() + counts.back()));
  MPI_Allgatherv(mine.data(), n, MPI_UINT64_T, all.data(), counts.data(), offs.data(), MPI_UINT64_T, MPI_COMM_WORLD);
  std::map<std::uint64_t, int> owner;
  for (int r = 0; r < size; ++r)
    for (int k = 0; k < counts[static_cast<std::size_t>(r)]; ++k) {
      const auto g = all[static_cast<std::size_t>(offs[static_cast<std::size_t>(r)] + k)];
      EXPECT_TRUE(owner.emplace(g, r).second) << "particle " << g << " owned twice";
    }
  return owner;
}

template <int D>
void check_plans() {
  int rank = 0, size = 1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  if (size > 4) GTEST_SKIP() << "written for 1 to 4 ranks";
  const auto dec = decomposition<D>(size);
  sph::comm::Exchange<D> ex(MPI_COMM_WORLD, dec, halo_max, 0.05);
  const Cloud<D> all = cloud<D>(D == 2 ? 3000 : 6000, 7);
  const std::size_t n_all = all.gid.size();
  auto owner_of = [&](const Cloud<D>& c, std::size_t i) {
    double p[D];
    for (int a = 0; a < D; ++a) p[a] = c.x[a][i];
    return dec.owner(p);
  };

  // 1. The first migration plan: every rank holds the whole cloud and keeps its own share.
  Cloud<D> c = all;
  std::vector<std::uint8_t> owned(n_all, 1);
  auto f = fields(c);
  const auto first = ex.plan_migration(positions(c), owned.data(), c.gid.data(), n_all);
  EXPECT_EQ(first.import_count(), 0u);
  ex.migrate(first, f);
  std::vector<std::uint64_t> expect_owned;
  for (std::size_t i = 0; i < n_all; ++i)
    if (owner_of(all, i) == rank) expect_owned.push_back(all.gid[i]);
  EXPECT_EQ(c.gid, expect_owned);  // kept in their order (EXPECT: no rank leaves the collectives)
  const std::size_t n_owned = c.gid.size();

  // 2. The halo plan: every particle of another rank within its own width (capped at the widest)
  //    of this rank's box arrives exactly once, with its fields, compared with a scan of all.
  const auto plan = ex.plan_halo(positions(c), c.width.data(), n_owned);
  f.resize(n_owned + plan.import_count());
  ex.gather(plan, f, sph::Solver<D>::group_record);
  const auto box = dec.box(rank);
  std::vector<std::uint64_t> expect_halo;
  for (std::size_t i = 0; i < n_all; ++i) {
    if (owner_of(all, i) == rank) continue;
    const double w = std::min(all.width[i], halo_max);
    bool in = true;
    for (int a = 0; a < D; ++a) in = in && all.x[a][i] >= box.lo[a] - w && all.x[a][i] < box.hi[a] + w;
    if (in) expect_halo.push_back(all.gid[i]);
  }
  std::vector<std::uint64_t> got(c.gid.begin() + static_cast<std::ptrdiff_t>(n_owned), c.gid.end());
  std::sort(got.begin(), got.end());
  EXPECT_EQ(got, expect_halo) << "rank " << rank;  // sorted, unique: each exactly once
  if (size > 1) {
    EXPECT_FALSE(expect_halo.empty());
  }
  EXPECT_EQ(ex.halo_count(), expect_halo.size());
  for (std::size_t i = n_owned; i < c.gid.size(); ++i)
    for (int a = 0; a < D; ++a) EXPECT_EQ(c.x[a][i], all.x[a][c.gid[i]]);

  // 3. A refresh with the plan's subset of even ids, after the storage was reordered (the plan
  //    permuted with it): the even copies take their owners' new values, the odd ones keep theirs.
  const std::size_t n = c.gid.size();
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  std::reverse(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(n_owned));
  std::reverse(order.begin() + static_cast<std::ptrdiff_t>(n_owned), order.end());
  Cloud<D> r;
  for (const auto k : order) {
    for (int a = 0; a < D; ++a) r.x[a].push_back(c.x[a][k]);
    r.gid.push_back(c.gid[k]);
    r.width.push_back(c.width[k]);
    r.value.push_back(c.value[k]);
  }
  auto refresh = plan.subset([&](std::uint32_t i) { return c.gid[i] % 2 == 0; });
  refresh.permute(order);
  for (std::size_t i = 0; i < n_owned; ++i) r.value[i] = -static_cast<double>(r.gid[i]);
  sph::FieldSet values;
  values.add(r.value);
  ex.begin_gather(refresh, values, sph::Solver<D>::group_state);
  ex.end_gather(refresh, values);
  for (std::size_t i = n_owned; i < n; ++i) {
    const double want = r.gid[i] % 2 == 0 ? -static_cast<double>(r.gid[i]) : static_cast<double>(r.gid[i]) * 0.5;
    EXPECT_EQ(r.value[i], want) << "halo copy of " << r.gid[i];
  }

  // 4. Migration after a move (every particle displaced by less than the halo): halo copies are
  //    dropped, and every particle ends owned exactly once, by the rank whose box holds it.
  std::mt19937_64 gen(11);
  std::uniform_real_distribution<double> step(-0.05, 0.05);
  Cloud<D> moved = all;
  for (std::size_t i = 0; i < n_all; ++i)
    for (int a = 0; a < D; ++a) moved.x[a][i] += step(gen);
  for (std::size_t i = 0; i < n; ++i)
    for (int a = 0; a < D; ++a) c.x[a][i] = moved.x[a][c.gid[i]];
  owned.assign(n, 0);
  std::fill_n(owned.begin(), n_owned, std::uint8_t{1});
  const auto migration = ex.plan_migration(positions(c), owned.data(), c.gid.data(), n);
  ex.migrate(migration, f);
  EXPECT_EQ(c.gid.size(), migration.keep.size() + migration.import_count());
  const auto owner = owners(c.gid);
  EXPECT_EQ(owner.size(), n_all);
  for (const auto& [g, r_own] : owner) EXPECT_EQ(r_own, owner_of(moved, g)) << "particle " << g;
  for (std::size_t i = 0; i < c.gid.size(); ++i) {
    for (int a = 0; a < D; ++a) EXPECT_EQ(c.x[a][i], moved.x[a][c.gid[i]]);
    EXPECT_EQ(c.width[i], all.width[c.gid[i]]);
  }
}

TEST(CommPlans, HaloAndMigrationMatchBruteForce2D) { check_plans<2>(); }
TEST(CommPlans, HaloAndMigrationMatchBruteForce3D) { check_plans<3>(); }

// CommPlan alone: permute follows the elements, subset keeps the sender's and receiver's order.
TEST(CommPlans, PermuteAndSubset) {
  sph::CommPlan p;
  p.ranks = {3, 5};
  p.exports = {{0, 2}, {1}};
  p.imports = {{3, 4}, {5}};
  const std::vector<std::uint32_t> order{5, 4, 3, 2, 1, 0};  // reversed storage
  auto q = p;
  q.permute(order);
  EXPECT_EQ(q.exports, (std::vector<std::vector<std::uint32_t>>{{5, 3}, {4}}));
  EXPECT_EQ(q.imports, (std::vector<std::vector<std::uint32_t>>{{2, 1}, {0}}));
  const auto s = p.subset([](std::uint32_t i) { return i != 2 && i != 4; });
  EXPECT_EQ(s.exports, (std::vector<std::vector<std::uint32_t>>{{0}, {1}}));
  EXPECT_EQ(s.imports, (std::vector<std::vector<std::uint32_t>>{{3}, {5}}));
  EXPECT_EQ(s.import_count(), 2u);
}

}  // namespace
