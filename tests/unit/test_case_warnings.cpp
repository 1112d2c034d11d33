// physics::case_warnings: the Stokes-2 validity of a regular-wave piston (Ursell number and
// steepness, as formulas.md states them) and a piston depth that is not the flume's.
#include <gtest/gtest.h>

#include "io/case.hpp"
#include "physics/case_warnings.hpp"

namespace {

using sph::io::load_case;
using sph::physics::case_warnings;
const std::string flume = std::string(SPH_SOURCE_DIR) + "/engine/cases/stokes_flume_2d.json";

TEST(CaseWarnings, TheShippedFlumesHaveNone) {
  EXPECT_TRUE(case_warnings(load_case(flume)).empty());
  EXPECT_TRUE(case_warnings(load_case(std::string(SPH_SOURCE_DIR) + "/engine/cases/focused_wave_2d.json")).empty());
  EXPECT_TRUE(case_warnings(load_case(std::string(SPH_SOURCE_DIR) + "/engine/cases/dam_break_2d.json")).empty());
}

TEST(CaseWarnings, ASteepWaveIsOutsideStokes2) {
  // H = 0.3 m, T = 2 s, d = 0.7 m: L = 4.62 m, H/L = 0.065 > half of Miche's 0.142 tanh(kd) = 0.053.
  const auto w = case_warnings(load_case(flume, {"solids.0.motion.height=0.3"}));
  ASSERT_EQ(w.size(), 1u);
  EXPECT_EQ(w[0].path, "/solids/0/motion");
  EXPECT_NE(w[0].message.find("too steep"), std::string::npos) << w[0].message;
}

TEST(CaseWarnings, ALongWaveInShallowWaterIsOutsideStokes2) {
  // H = 0.1 m, T = 8 s in 0.7 m: L ≈ 20.6 m, Ursell H L²/d³ ≈ 124 > 8π²/3 = 26.3 (cnoidal).
  const auto w = case_warnings(load_case(flume, {"solids.0.motion.period=8"}));
  ASSERT_EQ(w.size(), 1u);
  EXPECT_EQ(w[0].path, "/solids/0/motion");
  EXPECT_NE(w[0].message.find("Ursell number above"), std::string::npos) << w[0].message;
}

TEST(CaseWarnings, APistonDepthThatIsNotTheFlumes) {
  const auto w = case_warnings(load_case(flume, {"solids.0.motion.depth=0.6"}));
  ASSERT_EQ(w.size(), 1u);
  EXPECT_EQ(w[0].path, "/solids/0/motion/depth");
  EXPECT_NE(w[0].message.find("0.7 m deep"), std::string::npos) << w[0].message;
}

}  // namespace
