// The boundary update of the load balancer (seed §4.2) against its invariants.
#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "balance/balancer.hpp"

namespace {

using sph::balance::imbalance;
using sph::balance::MoveRules;
using sph::balance::rebalance;
using sph::comm::Decomposition;

TEST(Balance, ImbalanceTagIsEq15) {
  EXPECT_DOUBLE_EQ(imbalance({1, 1, 1, 1}), 0.0);
  EXPECT_DOUBLE_EQ(imbalance({0, 2}), 2.0);
  EXPECT_DOUBLE_EQ(imbalance({1, 2, 3}), 1.0);
  EXPECT_DOUBLE_EQ(imbalance({0, 0}), 0.0);
}

TEST(Balance, BoundariesMoveTowardsTheLoadAndNeverCrossOrShrinkBelowTheHalo) {
  Decomposition<2> dec({3, 2}, {0, 0}, {3, 2});
  const MoveRules rules{0.1, 0.4, 0.05, true};
  // Column 0 carries everything: its right boundary moves left, step by step, until the column
  // is as thin as the halo width allows; y boundaries in column 0 move towards the loaded row.
  std::vector<double> load = {10, 0, 0, 0, 0, 0};
  for (int it = 0; it < 100; ++it) {
    rebalance(dec, load, rules);
    const auto& xb = dec.x_bounds();
    for (std::size_t k = 1; k < xb.size(); ++k) EXPECT_GE(xb[k] - xb[k - 1], rules.min_width - 1e-12);
    for (int c = 0; c < 3; ++c) {
      const auto& yb = dec.y_bounds(c);
      for (std::size_t m = 1; m < yb.size(); ++m) EXPECT_GE(yb[m] - yb[m - 1], rules.min_width - 1e-12);
    }
  }
  EXPECT_NEAR(dec.x_bounds()[1], 0.4, 1e-12);
  EXPECT_NEAR(dec.y_bounds(0)[1], 0.4, 1e-12);
  // Balanced loads move nothing.
  Decomposition<2> even({2, 2}, {0, 0}, {2, 2});
  EXPECT_FALSE(rebalance(even, {1, 1, 1, 1}, rules));
  EXPECT_DOUBLE_EQ(even.x_bounds()[1], 1.0);
}

TEST(Balance, EmptySubdomainsAndAllLoadInOne3D) {
  Decomposition<3> dec({2, 2, 1}, {0, 0, 0}, {2, 2, 1});
  const MoveRules rules{0.05, 0.2, 0.05, true};
  std::vector<double> load = {0, 0, 0, 8};  // all in subdomain C(1, 1)
  EXPECT_TRUE(rebalance(dec, load, rules));
  EXPECT_GT(dec.x_bounds()[1], 1.0);  // column 1 is loaded: the x boundary moves into it
  EXPECT_GT(dec.y_bounds(1)[1], 1.0);  // row 1 of column 1 is loaded: its boundary moves up
  EXPECT_DOUBLE_EQ(dec.y_bounds(0)[1], 1.0);  // column 0 is empty on both sides: no move
}

TEST(Balance, BoundariesMoveByTheFurthestCrossingParticleElseOneSpacing) {
  const MoveRules rules{0.1, 0.2, 0.05, true};
  // Subdomain 1 (the upper x column) is loaded: the boundary moves into it, by d_b, how far the
  // furthest particle that crossed from 0 into 1 went (rank 0's high x face).
  sph::balance::Crossings<2> crossed(2);
  crossed[0][1] = 0.037;  // rank 0, high x face
  crossed[1][0] = 0.5;    // rank 1, low x face: inflow into rank 0, used only when moving into 0
  Decomposition<2> dec({2, 1}, {0, 0}, {2, 1});
  EXPECT_TRUE(rebalance(dec, {1, 3}, rules, crossed));
  EXPECT_DOUBLE_EQ(dec.x_bounds()[1], 1.037);
  // The other way: into subdomain 0 by d_a = 0.5.
  EXPECT_TRUE(rebalance(dec, {3, 1}, rules, crossed));
  EXPECT_DOUBLE_EQ(dec.x_bounds()[1], 0.537);
  // No particle crossed: one spacing.
  EXPECT_TRUE(rebalance(dec, {3, 1}, rules, sph::balance::Crossings<2>(2)));
  EXPECT_DOUBLE_EQ(dec.x_bounds()[1], 0.437);
  // A reference distance never shrinks a subdomain below the halo width.
  crossed[1][0] = 5.0;
  EXPECT_TRUE(rebalance(dec, {3, 1}, rules, crossed));
  EXPECT_DOUBLE_EQ(dec.x_bounds()[1], 0.2);
}

TEST(Balance, ThirdLevelBalancesAlongZWithinEachStack) {
  // 1 x 1 x 3: only z boundaries exist. The top subdomain is loaded.
  Decomposition<3> dec({1, 1, 3}, {0, 0, 0}, {1, 1, 3});
  const MoveRules rules{0.1, 0.3, 0.05, true};
  for (int it = 0; it < 50; ++it) rebalance(dec, {1, 1, 10}, rules);
  auto& zb = dec.z_bounds(0);
  EXPECT_NEAR(zb[2], 3.0 - 0.3, 1e-12);  // the loaded top subdomain shrank to the halo width
  EXPECT_GE(zb[2] - zb[1], 0.3 - 1e-12);
  // 2 x 1 x 2: each stack balances its own z boundary; x moves between the column sets.
  Decomposition<3> two({2, 1, 2}, {0, 0, 0}, {2, 1, 2});
  EXPECT_TRUE(rebalance(two, {4, 1, 1, 1}, rules));  // rank C(0,0,0) loaded
  EXPECT_LT(two.z_bounds(0)[1], 1.0);                // stack (0,0): z boundary moves down into it
  EXPECT_DOUBLE_EQ(two.z_bounds(1)[1], 1.0);         // stack (1,0) is balanced
  EXPECT_LT(two.x_bounds()[1], 1.0);                 // column 0 (5) outweighs column 1 (2)
}

TEST(Balance, ColumnWithNoLoadAtAll) {
  // Fluid left column 0 entirely: its loads are 0; the x boundary moves into the loaded column
  // until column 1 is as thin as allowed, and column 0's y boundaries stay put.
  Decomposition<2> dec({2, 2}, {0, 0}, {2, 2});
  const MoveRules rules{0.1, 0.25, 0.05, true};
  for (int it = 0; it < 30; ++it) rebalance(dec, {0, 0, 5, 5}, rules);
  EXPECT_NEAR(dec.x_bounds()[1], 2.0 - 0.25, 1e-12);
  EXPECT_DOUBLE_EQ(dec.y_bounds(0)[1], 1.0);
  EXPECT_DOUBLE_EQ(dec.y_bounds(1)[1], 1.0);
}

TEST(Balance, NeighbourSetsStaySymmetricWhenASubdomainIsExactlyOneHaloWide) {
  // The balancer clamps a subdomain to exactly the halo width (hi = lo + halo, rounded); the
  // boxes on either side of it are then one halo width apart, and both must agree on whether
  // they exchange: a disagreement deadlocks the halo exchange (seen on 12 ranks). With these
  // numbers (0.04 + 0.3829) - 0.3829 < 0.04 in double precision.
  const double halo = 0.3829, x1 = 0.04;
  Decomposition<2> dec({3, 1}, {0, 0}, {2, 1}, {std::vector<double>{x1, x1 + halo}, {}, {}});
  for (int r = 0; r < dec.size(); ++r)
    for (const int o : dec.neighbours(r, halo)) {
      const auto back = dec.neighbours(o, halo);
      EXPECT_NE(std::find(back.begin(), back.end(), r), back.end()) << r << " lists " << o << " but not back";
    }
  // and the balancer does produce such a subdomain
  Decomposition<2> moved({3, 1}, {0, 0}, {2, 1});
  const MoveRules rules{0.05, halo, 0.0, true};
  for (int it = 0; it < 100; ++it) rebalance(moved, {1, 50, 1}, rules);
  EXPECT_DOUBLE_EQ(moved.x_bounds()[2] - moved.x_bounds()[1], halo);
}

TEST(Balance, CutProfileSplitsTheLoadEvenlyAtBinEdges) {
  using sph::balance::cut_profile;
  // Ten bins of width 0.5 on [0, 5]: all the load in the first half, evenly.
  const std::vector<long> h = {4, 4, 4, 4, 4, 0, 0, 0, 0, 0};
  auto b = cut_profile(h, 0, 5, 0.5, 2, 0.1);
  ASSERT_EQ(b.size(), 3u);
  EXPECT_DOUBLE_EQ(b[0], 0);
  EXPECT_DOUBLE_EQ(b[2], 5);
  // 20 in all, 10 a part: the edges 1.0 and 1.5 have 8 and 12 below them, equally near; a tie
  // keeps the first edge that reaches the part's load (1.5).
  EXPECT_DOUBLE_EQ(b[1], 1.5);
  // Four parts of a uniform profile: at the quarters.
  const std::vector<long> u(8, 3);
  b = cut_profile(u, 0, 8, 1, 4, 0.5);
  ASSERT_EQ(b.size(), 5u);
  for (int k = 0; k <= 4; ++k) EXPECT_DOUBLE_EQ(b[static_cast<std::size_t>(k)], 2.0 * k);
  // The nearer edge: of 13, half is 6.5; 3 lie below the edge at 1 and 12 below the edge at 2.
  b = cut_profile({3, 9, 1}, 0, 3, 1, 2, 0.1);
  EXPECT_DOUBLE_EQ(b[1], 1.0);
  // Of 12, half is 6: 2 below the edge at 2, 11 below the edge at 3.
  b = cut_profile({1, 1, 9, 1}, 0, 4, 1, 2, 0.1);
  EXPECT_DOUBLE_EQ(b[1], 2.0);
}

TEST(Balance, CutProfileKeepsEveryPartAtLeastMinWidthAndGivesUpWhenItCannot) {
  using sph::balance::cut_profile;
  // Everything in one bin: three parts squeezed around it, none thinner than 0.4.
  const std::vector<long> h = {0, 0, 0, 0, 30, 0, 0, 0, 0, 0};
  auto b = cut_profile(h, 0, 10, 1, 3, 0.4);
  ASSERT_EQ(b.size(), 4u);
  for (std::size_t k = 1; k < b.size(); ++k) EXPECT_GE(b[k] - b[k - 1], 0.4 - 1e-12);
  EXPECT_GT(b[1], 0);
  EXPECT_LT(b[2], 10);
  // The load at the right end: the boundaries are pushed back inside.
  b = cut_profile({0, 0, 0, 0, 5}, 0, 5, 1, 3, 0.5);
  ASSERT_EQ(b.size(), 4u);
  for (std::size_t k = 1; k < b.size(); ++k) EXPECT_GE(b[k] - b[k - 1], 0.5 - 1e-12);
  EXPECT_DOUBLE_EQ(b[3], 5);
  // No load, or parts that cannot be min_width wide: nothing.
  EXPECT_TRUE(cut_profile({0, 0, 0}, 0, 3, 1, 2, 0.1).empty());
  EXPECT_TRUE(cut_profile({1, 1, 1}, 0, 3, 1, 4, 1.0).empty());
}

TEST(Balance, ProfileBinClampsToTheEnds) {
  using sph::balance::profile_bin;
  EXPECT_EQ(profile_bin(-1.0, 0, 0.5, 10), 0u);
  EXPECT_EQ(profile_bin(0.0, 0, 0.5, 10), 0u);
  EXPECT_EQ(profile_bin(0.74, 0, 0.5, 10), 1u);
  EXPECT_EQ(profile_bin(4.99, 0, 0.5, 10), 9u);
  EXPECT_EQ(profile_bin(7.0, 0, 0.5, 10), 9u);
  EXPECT_EQ(profile_bin(std::nan(""), 0, 0.5, 10), 0u);
}

}  // namespace
