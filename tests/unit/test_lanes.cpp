// physics/lanes.hpp at both widths (4, and 8 as the 3D passes take it with AVX-512): every list
// entry is visited once, in order, with the short last block padded and masked; the lanes' sum
// is the pairwise order the bitwise contract names; min, max and any see every lane. The ghosts'
// MLS range check once took lanes 0-3 only, which with 8 lanes dropped half the neighbours.
#include <gtest/gtest.h>

#include <cstdint>
#include <limits>
#include <numeric>
#include <vector>

#include "physics/lanes.hpp"

namespace {

template <int W>
void blocks_visit_every_entry_once() {
  using L = sph::lanes::Lanes<W>;
  for (std::uint32_t n = 0; n < 3 * W + 2; ++n) {
    std::vector<std::uint32_t> list(n + 5);
    std::iota(list.begin(), list.end(), 100u);
    const std::uint32_t b = 2, e = 2 + n, pad = 7;
    std::vector<std::uint32_t> seen;
    L::for_each_block(list.data(), b, e, pad, [&](const std::uint32_t* jj, typename L::vm valid) {
      for (int l = 0; l < W; ++l) {
        if (valid[l]) seen.push_back(jj[l]);
        else EXPECT_EQ(jj[l], pad);
      }
    });
    ASSERT_EQ(seen.size(), n);
    for (std::uint32_t k = 0; k < n; ++k) EXPECT_EQ(seen[k], list[b + k]);
  }
}

template <int W>
void reductions_see_every_lane() {
  using L = sph::lanes::Lanes<W>;
  for (int hot = 0; hot < W; ++hot) {
    typename L::vd v = L::splat(1.0);
    v[hot] = -5.0;
    EXPECT_EQ(L::min_lanes(v), -5.0) << "lane " << hot;
    v[hot] = 9.0;
    EXPECT_EQ(L::max_lanes(v), 9.0) << "lane " << hot;
    typename L::vm m{};
    EXPECT_FALSE(L::any(m));
    m[hot] = -1;
    EXPECT_TRUE(L::any(m)) << "lane " << hot;
  }
  // The sum's order: (0 + 1) + (2 + 3) [+ ((4 + 5) + (6 + 7))], which rounding makes visible.
  typename L::vd v = L::splat(0.0);
  v[0] = 1e16;
  v[1] = 1.0;
  v[2] = -1e16;
  v[3] = 1.0;
  EXPECT_EQ(L::sum(v), (1e16 + 1.0) + (-1e16 + 1.0));
  if constexpr (W == 8) {
    v[4] = 1e16;
    v[5] = 1.0;
    v[6] = 1.0;
    v[7] = -1e16;
    EXPECT_EQ(L::sum(v), ((1e16 + 1.0) + (-1e16 + 1.0)) + ((1e16 + 1.0) + (1.0 - 1e16)));
  }
}

TEST(Lanes, BlocksVisitEveryEntryOnce4) { blocks_visit_every_entry_once<4>(); }
TEST(Lanes, BlocksVisitEveryEntryOnce8) { blocks_visit_every_entry_once<8>(); }
TEST(Lanes, ReductionsSeeEveryLane4) { reductions_see_every_lane<4>(); }
TEST(Lanes, ReductionsSeeEveryLane8) { reductions_see_every_lane<8>(); }

}  // namespace
