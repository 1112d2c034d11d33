// The boundary update of the load balancer (seed §4.2) against its invariants.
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

}  // namespace
