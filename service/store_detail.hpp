// Internal to the store's translation units (store*.cpp): the pieces more than one of them uses.
#pragma once

#include <cstdint>
#include <limits>

#include "sqlite.hpp"
#include "store.hpp"

namespace sph::service::store_detail {

inline constexpr std::size_t k_levels = Store::k_block_width.size();
inline constexpr double k_neg_inf = -std::numeric_limits<double>::infinity();

struct StepAt {
  std::int64_t step = 0;
  double t = 0;
};

// The step and time of a case's `ord`-th stored step ({0, 0} if there is none).
inline StepAt step_at_ord(sql::Connection& db, std::int64_t case_id, std::int64_t ord) {
  auto s = db.prepare("SELECT step, t FROM steps WHERE case_id = ? AND ord = ?");
  s.bind(1, case_id).bind(2, ord);
  StepAt out;
  if (s.step()) out = {s.i64(0), s.f64(1)};
  s.reset();
  return out;
}

}  // namespace sph::service::store_detail
