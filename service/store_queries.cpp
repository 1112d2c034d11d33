// Store, telemetry queries: heat maps, step series, totals and layouts over a range of steps.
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

// SQL expression of each metric over the telemetry table's columns.
const char* const k_metric_sql[] = {"sph_time", "sph_cpu", "comm_time", "n_fluid",
                                    "n_fluid + n_wall + n_interp + n_halo"};

// Bin edges over ords [o0, o1): `bins` near-equal bins; interior edges snap to the finest block
// grid when bins are at least one block wide, so each bin is whole blocks except at the ends.
std::vector<std::int64_t> make_edges(std::int64_t o0, std::int64_t o1, std::int64_t bins) {
  const std::int64_t n = o1 - o0;
  const std::int64_t w0 = Store::k_block_width[0];
  std::vector<std::int64_t> e(static_cast<std::size_t>(bins + 1));
  const bool snap = n >= bins * w0;
  for (std::int64_t j = 0; j <= bins; ++j) {
    std::int64_t x = o0 + (j * n) / bins;
    if (snap && j > 0 && j < bins) x = ((x + w0 / 2) / w0) * w0;
    e[static_cast<std::size_t>(j)] = x;
  }
  // Snapping keeps the edges strictly increasing (bins are >= w0 wide); drop empties regardless.
  e.erase(std::unique(e.begin(), e.end()), e.end());
  return e;
}

struct OrdRange {
  std::int64_t o0 = 0, o1 = 0;
};

OrdRange ord_range(sql::Connection& db, std::int64_t case_id, const RangeQuery& q) {
  OrdRange r;
  auto total = db.prepare("SELECT MAX(ord) FROM steps WHERE case_id = ?");
  total.bind(1, case_id);
  if (!total.step() || total.is_null(0)) return r;
  r.o1 = total.i64(0) + 1;
  total.reset();
  auto first_ord = [&](const char* sql_text, auto value) -> std::optional<std::int64_t> {
    auto s = db.prepare(sql_text);
    s.bind(1, case_id).bind(2, value);
    std::optional<std::int64_t> out;
    if (s.step()) out = s.i64(0);
    s.reset();
    return out;
  };
  if (q.step_from) {
    auto o = first_ord("SELECT ord FROM steps WHERE case_id = ? AND step >= ? ORDER BY step LIMIT 1",
                       *q.step_from);
    r.o0 = std::max(r.o0, o.value_or(r.o1));
  }
  if (q.t_from) {
    auto o = first_ord("SELECT ord FROM steps WHERE case_id = ? AND t >= ? ORDER BY t LIMIT 1",
                       *q.t_from);
    r.o0 = std::max(r.o0, o.value_or(r.o1));
  }
  if (q.step_to) {
    auto o = first_ord(
        "SELECT ord FROM steps WHERE case_id = ? AND step <= ? ORDER BY step DESC LIMIT 1",
        *q.step_to);
    r.o1 = std::min(r.o1, o ? *o + 1 : 0);
  }
  if (q.t_to) {
    auto o = first_ord("SELECT ord FROM steps WHERE case_id = ? AND t <= ? ORDER BY t DESC LIMIT 1",
                       *q.t_to);
    r.o1 = std::min(r.o1, o ? *o + 1 : 0);
  }
  if (r.o1 < r.o0) r.o1 = r.o0;
  return r;
}

int case_ranks(sql::Connection& db, std::int64_t case_id) {
  auto s = db.prepare("SELECT ranks FROM cases WHERE id = ?");
  s.bind(1, case_id);
  int r = 0;
  if (s.step()) r = s.i32(0);
  s.reset();
  return r;
}

}  // namespace

// ---------------------------------------------------------------- telemetry queries

Heatmap Store::heatmap(std::int64_t case_id, Metric metric, const RangeQuery& q) {
  return read([&](sql::Connection& db) {
    Heatmap h;
    h.metric = metric;
    h.agg = q.agg;
    h.ranks = case_ranks(db, case_id);
    const OrdRange range = ord_range(db, case_id, q);
    const std::int64_t n = range.o1 - range.o0;
    h.steps_in_range = n;
    if (n <= 0 || h.ranks <= 0) return h;
    const auto R = static_cast<std::size_t>(h.ranks);
    std::int64_t bins = std::clamp<std::int64_t>(q.bins, 1, n);
    bins = std::max<std::int64_t>(1, std::min(bins, k_max_cells / h.ranks));
    const auto edges = make_edges(range.o0, range.o1, bins);
    const std::size_t B = edges.size() - 1;
    const bool want_max = q.agg == Agg::max;
    h.values.assign(B * R, want_max ? k_neg_inf : 0.0);
    const int m = static_cast<int>(metric);

    // Decompose every bin into aligned complete blocks and leftover raw ords.
    struct Piece {
      std::int64_t block;
      std::size_t bin;
    };
    std::array<std::vector<Piece>, k_levels> pieces;
    struct RawRun {
      std::int64_t a, b;  // ords [a, b)
      std::size_t bin;
    };
    std::vector<RawRun> raw;
    for (std::size_t j = 0; j < B; ++j) {
      std::int64_t pos = edges[j];
      const std::int64_t end = edges[j + 1];
      while (pos < end) {
        bool took = false;
        for (std::size_t L = k_levels; L-- > 0;) {
          const std::int64_t W = k_block_width[L];
          if (pos % W == 0 && pos + W <= end) {
            pieces[L].push_back({pos / W, j});
            pos += W;
            took = true;
            break;
          }
        }
        if (took) continue;
        if (!raw.empty() && raw.back().bin == j && raw.back().b == pos)
          raw.back().b = pos + 1;
        else
          raw.push_back({pos, pos + 1, j});
        ++pos;
      }
    }
    for (std::size_t L = 0; L < k_levels; ++L) {
      if (pieces[L].empty()) continue;
      auto s = db.prepare(want_max ? "SELECT max FROM blocks WHERE case_id = ? AND metric = ? AND "
                                     "level = ? AND block = ?"
                                   : "SELECT sum FROM blocks WHERE case_id = ? AND metric = ? AND "
                                     "level = ? AND block = ?");
      for (const Piece& p : pieces[L]) {
        s.bind(1, case_id).bind(2, m).bind(3, static_cast<std::int64_t>(L)).bind(4, p.block);
        if (!s.step() || s.blob_bytes(0) != R * sizeof(double))
          throw std::runtime_error("telemetry block missing or malformed");
        const auto* src = static_cast<const double*>(s.blob(0));
        double* dst = &h.values[p.bin * R];
        if (want_max) {
          for (std::size_t r = 0; r < R; ++r) {
            double v;
            std::memcpy(&v, src + r, sizeof v);
            dst[r] = std::max(dst[r], v);
          }
        } else {
          for (std::size_t r = 0; r < R; ++r) {
            double v;
            std::memcpy(&v, src + r, sizeof v);
            dst[r] += v;
          }
        }
        s.reset();
      }
    }
    if (!raw.empty()) {
      auto s = db.prepare(std::string("SELECT step, rank, ") + k_metric_sql[m] +
                          " FROM telemetry WHERE case_id = ? AND step >= ? AND step <= ? "
                          "ORDER BY step, rank");
      for (const RawRun& run : raw) {
        const std::int64_t s0 = step_at_ord(db, case_id, run.a).step;
        const std::int64_t s1 = step_at_ord(db, case_id, run.b - 1).step;
        s.bind(1, case_id).bind(2, s0).bind(3, s1);
        double* dst = &h.values[run.bin * R];
        while (s.step()) {
          const std::int64_t rank = s.i64(1);
          if (rank < 0 || rank >= h.ranks) continue;
          const double v = s.f64(2);
          auto& cell = dst[static_cast<std::size_t>(rank)];
          cell = want_max ? std::max(cell, v) : cell + v;
        }
        s.reset();
      }
    }
    h.step.resize(B);
    h.step_end.resize(B);
    h.count.resize(B);
    h.t.resize(B);
    h.t_end.resize(B);
    for (std::size_t j = 0; j < B; ++j) {
      const std::int64_t cnt = edges[j + 1] - edges[j];
      const StepAt a = step_at_ord(db, case_id, edges[j]);
      const StepAt b = step_at_ord(db, case_id, edges[j + 1] - 1);
      h.step[j] = a.step;
      h.step_end[j] = b.step;
      h.t[j] = a.t;
      h.t_end[j] = b.t;
      h.count[j] = cnt;
      if (!want_max)
        for (std::size_t r = 0; r < R; ++r) h.values[j * R + r] /= static_cast<double>(cnt);
    }
    return h;
  });
}

StepSeries Store::step_series(std::int64_t case_id, const RangeQuery& q) {
  return read([&](sql::Connection& db) {
    StepSeries out;
    const OrdRange range = ord_range(db, case_id, q);
    const std::int64_t n = range.o1 - range.o0;
    out.steps_in_range = n;
    if (n <= 0) return out;
    const int ranks = std::max(1, case_ranks(db, case_id));
    const std::int64_t bins = std::clamp<std::int64_t>(q.bins, 1, std::min<std::int64_t>(n, 100000));
    const auto edges = make_edges(range.o0, range.o1, bins);
    const std::size_t B = edges.size() - 1;
    const bool want_max = q.agg == Agg::max;
    const double init = want_max ? k_neg_inf : 0.0;
    std::vector<double>* series[] = {&out.dt,           &out.wall_time,     &out.e_max,
                                     &out.sph_time_max, &out.sph_time_mean, &out.sph_cpu_max,
                                     &out.comm_time_max, &out.comm_time_mean, &out.lb_time_max,
                                     &out.n_total};
    for (auto* v : series) v->assign(B, init);
    out.step.resize(B);
    out.step_end.resize(B);
    out.count.resize(B);
    out.t.resize(B);
    out.t_end.resize(B);
    const std::int64_t s0 = step_at_ord(db, case_id, range.o0).step;
    const std::int64_t s1 = step_at_ord(db, case_id, range.o1 - 1).step;
    auto s = db.prepare(
        "SELECT ord, step, t, dt, wall_time, e_max, sph_time_max, sph_time_sum, sph_cpu_max, "
        "comm_time_max, comm_time_sum, lb_time_max, n_total_sum FROM steps "
        "WHERE case_id = ? AND step >= ? AND step <= ? ORDER BY step");
    s.bind(1, case_id).bind(2, s0).bind(3, s1);
    std::size_t j = 0;
    const double inv_r = 1.0 / ranks;
    while (s.step()) {
      const std::int64_t ord = s.i64(0);
      while (j + 1 < B && ord >= edges[j + 1]) ++j;
      if (ord == edges[j]) {
        out.step[j] = s.i64(1);
        out.t[j] = s.f64(2);
      }
      out.step_end[j] = s.i64(1);
      out.t_end[j] = s.f64(2);
      out.count[j] += 1;
      const double vals[] = {s.f64(3), s.f64(4), s.f64(5),         s.f64(6),
                             s.f64(7) * inv_r, s.f64(8), s.f64(9), s.f64(10) * inv_r,
                             s.f64(11), s.f64(12)};
      for (std::size_t k = 0; k < std::size(series); ++k) {
        double& cell = (*series[k])[j];
        cell = want_max ? std::max(cell, vals[k]) : cell + vals[k];
      }
    }
    s.reset();
    if (!want_max)
      for (std::size_t b = 0; b < B; ++b)
        if (out.count[b] > 0)
          for (auto* v : series) (*v)[b] /= static_cast<double>(out.count[b]);
    return out;
  });
}

TelemetryTotals Store::totals(std::int64_t case_id) {
  return read([&](sql::Connection& db) {
    TelemetryTotals t;
    auto s = db.prepare(
        "SELECT COUNT(*), SUM(wall_time), SUM(sph_cpu_max), SUM(sph_time_max), SUM(lb_time_max), "
        "AVG(e_max), MAX(e_max), MAX(step) FROM steps WHERE case_id = ?");
    s.bind(1, case_id);
    if (s.step()) {
      t.steps = s.i64(0);
      if (t.steps > 0) {
        t.wall_time_s = s.f64(1);
        t.critical_path_s = s.f64(2);
        t.sph_time_max_sum = s.f64(3);
        t.lb_time_max_sum = s.f64(4);
        t.e_max_mean = s.f64(5);
        t.e_max_max = s.f64(6);
        t.last_step = s.i64(7);
      }
    }
    s.reset();
    if (t.last_step) {
      auto lt = db.prepare("SELECT t FROM steps WHERE case_id = ? AND step = ?");
      lt.bind(1, case_id).bind(2, *t.last_step);
      if (lt.step()) t.last_t = lt.f64(0);
      lt.reset();
    }
    auto r = db.prepare(
        "SELECT rank, steps, sph_time, sph_cpu, comm_time, lb_time, n_fluid_last, n_total_last "
        "FROM rank_totals WHERE case_id = ? ORDER BY rank");
    r.bind(1, case_id);
    while (r.step()) {
      RankTotals x;
      x.rank = r.i32(0);
      x.steps = r.i64(1);
      x.sph_time = r.f64(2);
      x.sph_cpu = r.f64(3);
      x.comm_time = r.f64(4);
      x.lb_time = r.f64(5);
      x.n_fluid_last = r.i64(6);
      x.n_total_last = r.i64(7);
      t.per_rank.push_back(x);
    }
    return t;
  });
}

Layout Store::layout(std::int64_t case_id, std::optional<std::int64_t> step,
                     std::optional<double> t) {
  return read([&](sql::Connection& db) {
    Layout out;
    // Candidates on either side of the target (index range scans), then the nearer one.
    std::optional<std::int64_t> best;
    double best_d = 0;
    auto consider = [&](sql::Stmt& s, double target, int key_col) {
      if (s.step()) {
        const double d = std::abs(s.f64(key_col) - target);
        if (!best || d < best_d) {
          best = s.i64(0);
          best_d = d;
        }
      }
      s.reset();
    };
    if (step) {
      const auto target = static_cast<double>(*step);
      auto lo = db.prepare(
          "SELECT step, step FROM steps WHERE case_id = ? AND step <= ? ORDER BY step DESC LIMIT 1");
      lo.bind(1, case_id).bind(2, *step);
      consider(lo, target, 1);
      auto hi = db.prepare(
          "SELECT step, step FROM steps WHERE case_id = ? AND step >= ? ORDER BY step ASC LIMIT 1");
      hi.bind(1, case_id).bind(2, *step);
      consider(hi, target, 1);
    } else if (t) {
      auto lo = db.prepare(
          "SELECT step, t FROM steps WHERE case_id = ? AND t <= ? ORDER BY t DESC LIMIT 1");
      lo.bind(1, case_id).bind(2, *t);
      consider(lo, *t, 1);
      auto hi = db.prepare(
          "SELECT step, t FROM steps WHERE case_id = ? AND t >= ? ORDER BY t ASC LIMIT 1");
      hi.bind(1, case_id).bind(2, *t);
      consider(hi, *t, 1);
    } else {
      auto last = db.prepare("SELECT MAX(step) FROM steps WHERE case_id = ?");
      last.bind(1, case_id);
      if (last.step() && !last.is_null(0)) best = last.i64(0);
      last.reset();
    }
    if (!best) return out;
    auto st = db.prepare("SELECT t FROM steps WHERE case_id = ? AND step = ?");
    st.bind(1, case_id).bind(2, *best);
    if (!st.step()) return out;
    out.found = true;
    out.step = *best;
    out.t = st.f64(0);
    st.reset();
    auto r = db.prepare(
        "SELECT rank, n_fluid, n_wall, n_interp, n_halo, bmin_x, bmin_y, bmin_z, bmax_x, bmax_y, "
        "bmax_z FROM telemetry WHERE case_id = ? AND step = ? ORDER BY rank");
    r.bind(1, case_id).bind(2, *best);
    while (r.step()) {
      RankSample x;
      x.rank = r.i32(0);
      x.n_fluid = r.i64(1);
      x.n_wall = r.i64(2);
      x.n_interp = r.i64(3);
      x.n_halo = r.i64(4);
      if (!r.is_null(5) && !r.is_null(6) && !r.is_null(8) && !r.is_null(9)) {
        x.dim = (r.is_null(7) || r.is_null(10)) ? 2 : 3;
        for (int k = 0; k < x.dim; ++k) {
          x.bmin[static_cast<std::size_t>(k)] = r.f64(5 + k);
          x.bmax[static_cast<std::size_t>(k)] = r.f64(8 + k);
        }
      }
      out.ranks.push_back(x);
    }
    r.reset();
    return out;
  });
}

}  // namespace sph::service
