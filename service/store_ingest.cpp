// Store, telemetry ingest: the engine's per-step per-rank rows into steps, telemetry, the
// block pyramid and the per-rank totals.
#include "store.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "store_detail.hpp"
#include "util.hpp"

namespace sph::service {
using namespace store_detail;
namespace {

double metric_value(const RankSample& r, int m) {
  switch (m) {
    case 0: return r.sph_time;
    case 1: return r.sph_cpu;
    case 2: return r.comm_time;
    case 3: return static_cast<double>(r.n_fluid);
    default: return static_cast<double>(r.n_total());
  }
}

}  // namespace

// ---------------------------------------------------------------- telemetry ingest

Store::IngestAccum& Store::accum_for(sql::Connection& db, std::int64_t case_id, int ranks) {
  auto it = accum_.find(case_id);
  if (it != accum_.end() && it->second.ranks == ranks) return it->second;
  IngestAccum a;
  a.ranks = ranks;
  const auto R = static_cast<std::size_t>(ranks);
  for (auto& lv : a.sum)
    for (auto& v : lv) v.assign(R, 0.0);
  for (auto& lv : a.max)
    for (auto& v : lv) v.assign(R, k_neg_inf);
  auto s = db.prepare("SELECT MAX(ord), MAX(step) FROM steps WHERE case_id = ?");
  s.bind(1, case_id);
  if (s.step() && !s.is_null(0)) {
    a.next_ord = s.i64(0) + 1;
    a.last_step = s.i64(1);
  }
  s.reset();
  // Rebuild the blocks in progress from the raw rows of the trailing, incomplete blocks.
  const std::int64_t widest = k_block_width.back();
  const std::int64_t start = a.next_ord - a.next_ord % widest;
  if (start < a.next_ord) {
    const StepAt first = step_at_ord(db, case_id, start);
    auto rows = db.prepare(
        "SELECT step, rank, sph_time, sph_cpu, comm_time, n_fluid, n_wall, n_interp, n_halo "
        "FROM telemetry WHERE case_id = ? AND step >= ? ORDER BY step, rank");
    rows.bind(1, case_id).bind(2, first.step);
    std::int64_t ord = start - 1;
    std::optional<std::int64_t> cur_step;
    while (rows.step()) {
      const std::int64_t step = rows.i64(0);
      if (step != cur_step) {
        cur_step = step;
        ++ord;
        for (std::size_t L = 0; L < k_levels; ++L)
          if (ord % k_block_width[L] == 0)
            for (int m = 0; m < k_metric_count; ++m) {
              a.sum[L][static_cast<std::size_t>(m)].assign(R, 0.0);
              a.max[L][static_cast<std::size_t>(m)].assign(R, k_neg_inf);
            }
      }
      const int rank = rows.i32(1);
      if (rank < 0 || rank >= ranks) continue;
      RankSample r;
      r.sph_time = rows.f64(2);
      r.sph_cpu = rows.f64(3);
      r.comm_time = rows.f64(4);
      r.n_fluid = rows.i64(5);
      r.n_wall = rows.i64(6);
      r.n_interp = rows.i64(7);
      r.n_halo = rows.i64(8);
      for (std::size_t L = 0; L < k_levels; ++L)
        for (int m = 0; m < k_metric_count; ++m) {
          const double v = metric_value(r, m);
          a.sum[L][static_cast<std::size_t>(m)][static_cast<std::size_t>(rank)] += v;
          auto& mx = a.max[L][static_cast<std::size_t>(m)][static_cast<std::size_t>(rank)];
          mx = std::max(mx, v);
        }
    }
  }
  return accum_[case_id] = std::move(a);
}

IngestResult Store::append_telemetry(std::int64_t case_id, int ranks,
                                     const std::vector<StepSample>& steps) {
  if (steps.empty()) return {};
  return write([&](sql::Connection& db) {
    IngestResult res;
    // Work on a copy: a failed job leaves the accumulator as committed.
    IngestAccum a = accum_for(db, case_id, ranks);
    const auto R = static_cast<std::size_t>(ranks);
    std::vector<RankTotals> delta(R);
    std::vector<char> touched(R, 0);
    auto ins_row = db.prepare(
        "INSERT INTO telemetry VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
    auto ins_step = db.prepare(
        "INSERT INTO steps VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
    auto ins_block = db.prepare("INSERT OR REPLACE INTO blocks VALUES (?, ?, ?, ?, ?, ?)");
    std::optional<double> last_t;
    for (const StepSample& st : steps) {
      if (st.ranks.size() != R) throw std::invalid_argument("telemetry step with wrong rank count");
      if (a.last_step && st.step <= *a.last_step) {
        ++res.skipped;
        continue;
      }
      const std::int64_t ord = a.next_ord;
      double tmax = k_neg_inf, tmin = std::numeric_limits<double>::infinity(), tsum = 0;
      double cpu_max = k_neg_inf, cpu_sum = 0, comm_max = k_neg_inf, comm_sum = 0;
      double lb_max = k_neg_inf, lb_sum = 0;
      std::int64_t nf_sum = 0, nt_sum = 0, nt_max = 0;
      for (std::size_t L = 0; L < k_levels; ++L)
        if (ord % k_block_width[L] == 0)
          for (int m = 0; m < k_metric_count; ++m) {
            std::fill(a.sum[L][static_cast<std::size_t>(m)].begin(),
                      a.sum[L][static_cast<std::size_t>(m)].end(), 0.0);
            std::fill(a.max[L][static_cast<std::size_t>(m)].begin(),
                      a.max[L][static_cast<std::size_t>(m)].end(), k_neg_inf);
          }
      for (std::size_t i = 0; i < R; ++i) {
        const RankSample& r = st.ranks[i];
        ins_row.bind(1, case_id).bind(2, st.step).bind(3, r.rank);
        ins_row.bind(4, r.sph_time).bind(5, r.sph_cpu).bind(6, r.comm_time).bind(7, r.lb_time);
        ins_row.bind(8, r.n_fluid).bind(9, r.n_wall).bind(10, r.n_interp).bind(11, r.n_halo);
        for (int d = 0; d < 3; ++d) {
          if (d < r.dim) {
            ins_row.bind(12 + d, r.bmin[static_cast<std::size_t>(d)]);
            ins_row.bind(15 + d, r.bmax[static_cast<std::size_t>(d)]);
          } else {
            ins_row.bind_null(12 + d);
            ins_row.bind_null(15 + d);
          }
        }
        ins_row.run();
        tmax = std::max(tmax, r.sph_time);
        tmin = std::min(tmin, r.sph_time);
        tsum += r.sph_time;
        cpu_max = std::max(cpu_max, r.sph_cpu);
        cpu_sum += r.sph_cpu;
        comm_max = std::max(comm_max, r.comm_time);
        comm_sum += r.comm_time;
        lb_max = std::max(lb_max, r.lb_time);
        lb_sum += r.lb_time;
        nf_sum += r.n_fluid;
        nt_sum += r.n_total();
        nt_max = std::max(nt_max, r.n_total());
        for (std::size_t L = 0; L < k_levels; ++L)
          for (int m = 0; m < k_metric_count; ++m) {
            const double v = metric_value(r, m);
            a.sum[L][static_cast<std::size_t>(m)][i] += v;
            auto& mx = a.max[L][static_cast<std::size_t>(m)][i];
            mx = std::max(mx, v);
          }
        RankTotals& d = delta[i];
        d.steps += 1;
        d.sph_time += r.sph_time;
        d.sph_cpu += r.sph_cpu;
        d.comm_time += r.comm_time;
        d.lb_time += r.lb_time;
        d.n_fluid_last = r.n_fluid;
        d.n_total_last = r.n_total();
        touched[i] = 1;
      }
      const double mean = tsum / static_cast<double>(R);
      const double e_max = mean > 0 ? (tmax - tmin) / mean : 0.0;  // seed eq. (15) on sph_time
      ins_step.bind(1, case_id).bind(2, st.step).bind(3, ord).bind(4, st.t).bind(5, st.dt);
      ins_step.bind(6, st.wall_time).bind(7, e_max).bind(8, tmax).bind(9, tsum);
      ins_step.bind(10, cpu_max).bind(11, cpu_sum).bind(12, comm_max).bind(13, comm_sum);
      ins_step.bind(14, lb_max).bind(15, lb_sum).bind(16, nf_sum).bind(17, nt_sum);
      ins_step.bind(18, nt_max);
      ins_step.run();
      for (std::size_t L = 0; L < k_levels; ++L) {
        const std::int64_t W = k_block_width[L];
        if ((ord + 1) % W != 0) continue;
        for (int m = 0; m < k_metric_count; ++m) {
          const auto& sv = a.sum[L][static_cast<std::size_t>(m)];
          const auto& mv = a.max[L][static_cast<std::size_t>(m)];
          ins_block.bind(1, case_id).bind(2, m).bind(3, static_cast<std::int64_t>(L));
          ins_block.bind(4, ord / W);
          ins_block.bind_blob(5, sv.data(), sv.size() * sizeof(double));
          ins_block.bind_blob(6, mv.data(), mv.size() * sizeof(double));
          ins_block.run();
        }
      }
      a.next_ord = ord + 1;
      a.last_step = st.step;
      last_t = st.t;
      ++res.accepted;
    }
    if (res.accepted > 0) {
      auto up = db.prepare(
          "INSERT INTO rank_totals VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?) "
          "ON CONFLICT(case_id, rank) DO UPDATE SET steps = steps + excluded.steps, "
          "sph_time = sph_time + excluded.sph_time, sph_cpu = sph_cpu + excluded.sph_cpu, "
          "comm_time = comm_time + excluded.comm_time, lb_time = lb_time + excluded.lb_time, "
          "n_fluid_last = excluded.n_fluid_last, n_total_last = excluded.n_total_last");
      for (std::size_t i = 0; i < R; ++i) {
        if (!touched[i]) continue;
        const RankTotals& d = delta[i];
        up.bind(1, case_id).bind(2, static_cast<std::int64_t>(i)).bind(3, d.steps);
        up.bind(4, d.sph_time).bind(5, d.sph_cpu).bind(6, d.comm_time).bind(7, d.lb_time);
        up.bind(8, d.n_fluid_last).bind(9, d.n_total_last);
        up.run();
      }
      auto uc = db.prepare(
          "UPDATE cases SET steps = steps + ?, last_step = ?, last_t = ? WHERE id = ?");
      uc.bind(1, res.accepted).bind(2, *a.last_step).bind(3, *last_t).bind(4, case_id);
      uc.run();
    }
    accum_[case_id] = std::move(a);
    return res;
  });
}

}  // namespace sph::service
