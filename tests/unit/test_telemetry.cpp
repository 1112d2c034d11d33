// A rank's telemetry record as text (app/telemetry_output.hpp): each rank writes its own, in a
// fixed slot, and rank 0 joins them. The text must be what rank 0's ostream wrote before (the
// service and the page parse it), and the longest record must fit its slot.
#include <gtest/gtest.h>

#include <climits>
#include <cmath>
#include <cstring>
#include <iomanip>
#include <limits>
#include <random>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "app/telemetry_output.hpp"

namespace {

template <int D>
std::string as_ostream_wrote(const sph::RankRecord<D>& v) {
  std::ostringstream o;
  o << std::setprecision(9);
  o << "{\"rank\":" << v.rank << ",\"sph_time\":" << v.sph << ",\"sph_cpu\":" << v.cpu << ",\"comm_time\":" << v.comm
    << ",\"lb_time\":" << v.lb << ",\"n_fluid\":" << v.n_fluid << ",\"n_wall\":" << v.n_wall
    << ",\"n_interp\":" << v.n_interp << ",\"n_halo\":" << v.n_halo << ",\"bounds\":{\"min\":[";
  for (int a = 0; a < D; ++a) o << (a ? "," : "") << v.lo[a];
  o << "],\"max\":[";
  for (int a = 0; a < D; ++a) o << (a ? "," : "") << v.hi[a];
  o << "]},\"threads\":" << v.threads << "}";
  return o.str();
}

template <int D>
std::string written(const sph::RankRecord<D>& r) {
  std::string slot(sph::rank_record_slot<D>, 'x');
  sph::write_rank_record(r, slot.data());
  EXPECT_EQ(slot.back(), '\0');
  return std::string(slot.c_str());
}

template <int D>
void same_as_ostream_for_random_records() {
  std::mt19937_64 g(7 + D);
  std::uniform_real_distribution<double> e(-12, 4), x(-100, 100);
  std::uniform_int_distribution<long> n(0, 5'000'000);
  for (int k = 0; k < 2000; ++k) {
    sph::RankRecord<D> r;
    r.rank = static_cast<int>(n(g) % 2000);
    r.sph = std::pow(10.0, e(g));
    r.cpu = std::pow(10.0, e(g));
    r.comm = k % 7 == 0 ? 0.0 : std::pow(10.0, e(g));
    r.lb = k % 3 == 0 ? 0.0 : std::pow(10.0, e(g));
    r.n_fluid = n(g);
    r.n_wall = r.n_interp = n(g);
    r.n_halo = n(g);
    for (int a = 0; a < D; ++a) {
      r.lo[a] = x(g);
      r.hi[a] = r.lo[a] + std::abs(x(g));
    }
    r.threads = 1 + k % 64;
    ASSERT_EQ(written(r), as_ostream_wrote(r)) << "record " << k;
  }
}

template <int D>
void longest_record_fits() {
  sph::RankRecord<D> r;
  r.rank = INT_MIN;
  r.sph = r.cpu = r.comm = r.lb = -1.23456789e-100;
  r.n_fluid = r.n_wall = r.n_interp = r.n_halo = LONG_MIN;
  r.lo.fill(-std::numeric_limits<double>::max());
  r.hi.fill(-1.23456789e-300);
  r.threads = INT_MIN;
  const std::string s = written(r);
  EXPECT_EQ(s, as_ostream_wrote(r));
  EXPECT_LT(s.size(), sph::rank_record_slot<D>);
  EXPECT_GT(s.size() + 8, sph::rank_record_slot<D> - 30) << "the slot is sized to the longest record";
  const auto j = nlohmann::json::parse(s);
  EXPECT_EQ(j["n_halo"].get<long>(), LONG_MIN);
  EXPECT_EQ(j["bounds"]["max"].size(), static_cast<std::size_t>(D));
}

TEST(Telemetry, RankRecordTextIsWhatTheOstreamWrote2D) { same_as_ostream_for_random_records<2>(); }
TEST(Telemetry, RankRecordTextIsWhatTheOstreamWrote3D) { same_as_ostream_for_random_records<3>(); }
TEST(Telemetry, LongestRankRecordFitsItsSlot2D) { longest_record_fits<2>(); }
TEST(Telemetry, LongestRankRecordFitsItsSlot3D) { longest_record_fits<3>(); }

}  // namespace
