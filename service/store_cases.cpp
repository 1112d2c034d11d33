// Store, the case repository: creating (with the idempotency record), reading, listing and
// moving cases through their states.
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

const char* const k_case_columns =
    "id, name, state, reason, exit_code, ranks, time_end, submitted_at, started_at, ended_at, "
    "pid, pgid, proc_start, boot_id, cancel_requested, steps, last_step, last_t, summary, "
    "stderr_tail, rejected_lines, ingest_error, slurm_job_id, slurm";

CaseRecord read_case_row(sql::Stmt& s) {
  CaseRecord c;
  c.id = s.i64(0);
  c.name = s.text(1);
  c.state = parse_state(s.text(2)).value_or(CaseState::failed);
  c.reason = s.text(3);
  if (!s.is_null(4)) c.exit_code = s.i32(4);
  c.ranks = s.i32(5);
  c.time_end = s.opt_f64(6);
  c.submitted_at = s.text(7);
  c.started_at = s.opt_text(8);
  c.ended_at = s.opt_text(9);
  c.pid = s.opt_i64(10);
  c.pgid = s.opt_i64(11);
  c.proc_start = s.opt_i64(12);
  c.boot_id = s.opt_text(13);
  c.cancel_requested = s.i64(14) != 0;
  c.steps = s.i64(15);
  c.last_step = s.opt_i64(16);
  c.last_t = s.opt_f64(17);
  if (auto text = s.opt_text(18)) {
    auto j = json::parse(*text, nullptr, false);
    if (!j.is_discarded()) c.summary = std::move(j);
  }
  c.stderr_tail = s.text(19);
  c.rejected_lines = s.i64(20);
  c.ingest_error = s.text(21);
  c.slurm_job_id = s.opt_i64(22);
  if (auto text = s.opt_text(23)) {
    auto j = json::parse(*text, nullptr, false);
    if (!j.is_discarded()) c.slurm = std::move(j);
  }
  return c;
}

// The answer first given under Idempotency-Key `key`: replayed when the body's hash is the same,
// a conflict when it is not; nothing when the key is new.
std::optional<CreateResult> idempotent(sql::Connection& db, const std::string& key,
                                       const std::string& hash) {
  auto s = db.prepare("SELECT body_hash, case_id, status, response FROM idempotency WHERE key = ?");
  s.bind(1, key);
  if (!s.step()) return std::nullopt;
  CreateResult r;
  r.kind = s.text(0) == hash ? CreateResult::Kind::replayed : CreateResult::Kind::key_conflict;
  r.id = s.i64(1);
  r.status = s.i32(2);
  r.body = s.text(3);
  s.reset();
  return r;
}

}  // namespace

// ---------------------------------------------------------------- cases

CreateResult Store::create_case(
    const NewCase& c, const std::function<void(std::int64_t, const json&)>& prepare_folder,
    const std::function<std::string(std::int64_t)>& make_response) {
  return write([&](sql::Connection& db) -> CreateResult {
    if (!c.idempotency_key.empty())
      if (auto prior = idempotent(db, c.idempotency_key, c.body_hash)) return *prior;
    auto ins = db.prepare(
        "INSERT INTO cases(name, state, ranks, time_end, submitted_at, slurm) "
        "VALUES (?, 'queued', ?, ?, ?, ?)");
    ins.bind(1, c.name).bind(2, c.ranks).bind(3, c.time_end).bind(4, now_iso8601());
    if (c.slurm)
      ins.bind(5, c.slurm->dump());
    else
      ins.bind_null(5);
    ins.run();
    const std::int64_t id = db.last_insert_rowid();
    prepare_folder(id, c.case_doc);
    CreateResult r;
    r.id = id;
    r.body = make_response(id);
    if (!c.idempotency_key.empty()) {
      auto k = db.prepare(
          "INSERT INTO idempotency(key, body_hash, case_id, status, response, created_at) "
          "VALUES (?, ?, ?, ?, ?, ?)");
      k.bind(1, c.idempotency_key).bind(2, c.body_hash).bind(3, id).bind(4, r.status);
      k.bind(5, r.body).bind(6, now_iso8601());
      k.run();
    }
    return r;
  });
}

std::optional<CreateResult> Store::find_idempotent(const std::string& key,
                                                   const std::string& hash) {
  return read([&](sql::Connection& db) { return idempotent(db, key, hash); });
}

std::optional<CaseRecord> Store::get_case(std::int64_t id) {
  return read([&](sql::Connection& db) -> std::optional<CaseRecord> {
    auto s = db.prepare(std::string("SELECT ") + k_case_columns + " FROM cases WHERE id = ?");
    s.bind(1, id);
    if (!s.step()) return std::nullopt;
    auto c = read_case_row(s);
    s.reset();
    overlay(c);
    return c;
  });
}

std::vector<CaseRecord> Store::list_cases(std::optional<CaseState> state, int limit,
                                          std::int64_t after_id) {
  return read([&](sql::Connection& db) {
    std::vector<CaseRecord> out;
    auto s = state ? db.prepare(std::string("SELECT ") + k_case_columns +
                                " FROM cases WHERE state = ? AND id > ? ORDER BY id LIMIT ?")
                   : db.prepare(std::string("SELECT ") + k_case_columns +
                                " FROM cases WHERE id > ? ORDER BY id LIMIT ?");
    int i = 1;
    if (state) s.bind(i++, to_string(*state));
    s.bind(i, after_id);
    s.bind(i + 1, limit);
    while (s.step()) {
      out.push_back(read_case_row(s));
      overlay(out.back());
      // A state held in memory (unsaved) decides; the filter is on the stored one.
      if (state && out.back().state != *state) out.pop_back();
    }
    return out;
  });
}

std::vector<CaseRecord> Store::cases_in_state(CaseState st) {
  return read([&](sql::Connection& db) {
    std::vector<CaseRecord> out;
    auto s = db.prepare(std::string("SELECT ") + k_case_columns +
                        " FROM cases WHERE state = ? ORDER BY id");
    s.bind(1, to_string(st));
    while (s.step()) {
      out.push_back(read_case_row(s));
      overlay(out.back());
      if (out.back().state != st) out.pop_back();
    }
    return out;
  });
}

bool Store::mark_running(std::int64_t id) {
  return write([&](sql::Connection& db) {
    auto s = db.prepare(
        "UPDATE cases SET state = 'running', started_at = COALESCE(started_at, ?), "
        "pid = NULL, pgid = NULL, proc_start = NULL "
        "WHERE id = ? AND state IN ('queued', 'resuming')");
    s.bind(1, now_iso8601()).bind(2, id);
    s.run();
    return db.changes() == 1;
  });
}

void Store::set_process(std::int64_t id, std::int64_t pid, std::int64_t pgid,
                        std::int64_t proc_start, const std::string& boot_id) {
  write([&](sql::Connection& db) {
    auto s = db.prepare(
        "UPDATE cases SET pid = ?, pgid = ?, proc_start = ?, boot_id = ? WHERE id = ?");
    s.bind(1, pid).bind(2, pgid).bind(3, proc_start).bind(4, boot_id).bind(5, id);
    s.run();
  });
}

bool Store::set_slurm_job(std::int64_t id, std::int64_t job_id, const std::string& reason) {
  return write([&](sql::Connection& db) {
    auto s = db.prepare(
        "UPDATE cases SET slurm_job_id = ?, reason = ? "
        "WHERE id = ? AND state IN ('queued', 'resuming')");
    s.bind(1, job_id).bind(2, reason).bind(3, id);
    s.run();
    return db.changes() == 1;
  });
}

void Store::set_active_reason(std::int64_t id, const std::string& reason) {
  write([&](sql::Connection& db) {
    auto s = db.prepare(
        "UPDATE cases SET reason = ? WHERE id = ? AND state IN ('queued', 'running', 'resuming')");
    s.bind(1, reason).bind(2, id);
    s.run();
  });
}

bool Store::cancel_queued(std::int64_t id, const std::string& reason) {
  return write([&](sql::Connection& db) {
    auto s = db.prepare(
        "UPDATE cases SET state = 'cancelled', reason = ?, ended_at = ?, cancel_requested = 1 "
        "WHERE id = ? AND state IN ('queued', 'resuming')");
    s.bind(1, reason).bind(2, now_iso8601()).bind(3, id);
    s.run();
    return db.changes() == 1;
  });
}

void Store::set_cancel_requested(std::int64_t id) {
  write([&](sql::Connection& db) {
    auto s = db.prepare("UPDATE cases SET cancel_requested = 1 WHERE id = ?");
    s.bind(1, id);
    s.run();
  });
}

bool Store::finish_now(std::int64_t id, CaseState state, const std::string& reason,
                       std::optional<int> exit_code, const std::optional<json>& summary,
                       const std::string& stderr_tail, const std::string& ended_at) {
  return write([&](sql::Connection& db) {
    auto s = db.prepare(
        "UPDATE cases SET state = ?, reason = ?, exit_code = ?, ended_at = ?, summary = ?, "
        "stderr_tail = ? WHERE id = ? AND state IN ('queued', 'running', 'resuming')");
    s.bind(1, to_string(state)).bind(2, reason).bind(3, exit_code).bind(4, ended_at);
    if (summary)
      s.bind(5, summary->dump());
    else
      s.bind_null(5);
    s.bind(6, stderr_tail).bind(7, id);
    s.run();
    return db.changes() == 1;
  });
}

bool Store::finish(std::int64_t id, CaseState state, const std::string& reason,
                   std::optional<int> exit_code, const std::optional<json>& summary,
                   const std::string& stderr_tail) {
  const std::string ended_at = now_iso8601();
  bool done = false;
  try {
    done = finish_now(id, state, reason, exit_code, summary, stderr_tail, ended_at);
  } catch (const std::exception& e) {
    // The database refused the write: serve the state from memory until it can be written.
    std::lock_guard lock(overlay_mu_);
    unsaved_[id] = Unsaved{state, reason + " (not yet saved: " + e.what() + ")", exit_code, summary,
                           stderr_tail, ended_at};
    alerts_.erase(id);
    return true;
  }
  std::lock_guard lock(overlay_mu_);
  unsaved_.erase(id);
  alerts_.erase(id);
  return done;
}

std::size_t Store::retry_unsaved() {
  std::vector<std::pair<std::int64_t, Unsaved>> todo;
  {
    std::lock_guard lock(overlay_mu_);
    todo.assign(unsaved_.begin(), unsaved_.end());
  }
  for (auto& [id, u] : todo) {
    std::string reason = u.reason;
    const auto cut = reason.rfind(" (not yet saved: ");
    if (cut != std::string::npos) reason.resize(cut);
    try {
      finish_now(id, u.state, reason, u.exit_code, u.summary, u.stderr_tail, u.ended_at);
    } catch (const std::exception&) {
      continue;  // still refused; health() says why
    }
    std::lock_guard lock(overlay_mu_);
    unsaved_.erase(id);
  }
  std::lock_guard lock(overlay_mu_);
  health_.unsaved_states = unsaved_.size();
  return unsaved_.size();
}

bool Store::begin_resume(std::int64_t id, std::int64_t step, const std::string& reason,
                         const std::vector<CaseState>& from) {
  const bool ok = write([&](sql::Connection& db) {
    auto st = db.prepare("SELECT state FROM cases WHERE id = ?");
    st.bind(1, id);
    if (!st.step()) return false;
    const auto now = parse_state(st.text(0));
    st.reset();
    if (!now || std::find(from.begin(), from.end(), *now) == from.end()) return false;
    for (const char* sql_text : {"DELETE FROM telemetry WHERE case_id = ? AND step > ?",
                                 "DELETE FROM steps WHERE case_id = ? AND step > ?"}) {
      auto d = db.prepare(sql_text);
      d.bind(1, id).bind(2, step);
      d.run();
    }
    // Steps keep their stream positions (ords 0..n-1 in step order), so the kept ones are a
    // prefix: the blocks that still lie wholly inside it stay, the rest go.
    std::int64_t n = 0, kept = 0;  // n: the next ord; kept: step rows left
    std::optional<std::int64_t> last_step;
    std::optional<double> last_t;
    {
      auto q = db.prepare(
          "SELECT COUNT(*), MAX(ord), MAX(step) FROM steps WHERE case_id = ?");
      q.bind(1, id);
      if (q.step()) {
        kept = q.i64(0);
        n = q.is_null(1) ? 0 : q.i64(1) + 1;
        last_step = q.opt_i64(2);
      }
      q.reset();
      if (last_step) {
        auto t = db.prepare("SELECT t FROM steps WHERE case_id = ? AND step = ?");
        t.bind(1, id).bind(2, *last_step);
        if (t.step()) last_t = t.f64(0);
        t.reset();
      }
    }
    for (std::size_t L = 0; L < k_levels; ++L) {
      auto d = db.prepare(
          "DELETE FROM blocks WHERE case_id = ? AND level = ? AND (block + 1) * ? > ?");
      d.bind(1, id).bind(2, static_cast<std::int64_t>(L)).bind(3, k_block_width[L]).bind(4, n);
      d.run();
    }
    {
      auto d = db.prepare("DELETE FROM rank_totals WHERE case_id = ?");
      d.bind(1, id);
      d.run();
      auto ins = db.prepare(
          "INSERT INTO rank_totals SELECT t.case_id, t.rank, COUNT(*), SUM(t.sph_time), "
          "SUM(t.sph_cpu), SUM(t.comm_time), SUM(t.lb_time), "
          "(SELECT l.n_fluid FROM telemetry l WHERE l.case_id = t.case_id AND l.rank = t.rank "
          " ORDER BY l.step DESC LIMIT 1), "
          "(SELECT l.n_fluid + l.n_wall + l.n_interp + l.n_halo FROM telemetry l "
          " WHERE l.case_id = t.case_id AND l.rank = t.rank ORDER BY l.step DESC LIMIT 1) "
          "FROM telemetry t WHERE t.case_id = ? GROUP BY t.rank");
      ins.bind(1, id);
      ins.run();
    }
    auto up = db.prepare(
        "UPDATE cases SET state = 'resuming', reason = ?, exit_code = NULL, ended_at = NULL, "
        "summary = NULL, cancel_requested = 0, steps = ?, last_step = ?, last_t = ?, "
        "slurm_job_id = NULL WHERE id = ?");
    up.bind(1, reason).bind(2, kept).bind(3, last_step).bind(4, last_t).bind(5, id);
    up.run();
    accum_.erase(id);  // writer thread: rebuilt from the kept rows on the next append
    return true;
  });
  if (ok) {
    std::lock_guard lock(overlay_mu_);
    unsaved_.erase(id);
    alerts_.erase(id);
  }
  return ok;
}

void Store::overlay(CaseRecord& c) const {
  if (is_terminal(c.state)) return;  // a stored end is final; anything in memory is stale
  std::lock_guard lock(overlay_mu_);
  if (auto it = unsaved_.find(c.id); it != unsaved_.end()) {
    c.state = it->second.state;
    c.reason = it->second.reason;
    c.exit_code = it->second.exit_code;
    c.ended_at = it->second.ended_at;
    if (it->second.summary) c.summary = it->second.summary;
    c.stderr_tail = it->second.stderr_tail;
    return;
  }
  if (auto it = alerts_.find(c.id); it != alerts_.end())
    c.reason = c.reason.empty() ? it->second : c.reason + "; " + it->second;
}

void Store::note_rejected_lines(std::int64_t id, std::int64_t n, const std::string& first_error) {
  write([&](sql::Connection& db) {
    auto s = db.prepare(
        "UPDATE cases SET rejected_lines = rejected_lines + ?, "
        "ingest_error = CASE WHEN ingest_error = '' THEN ? ELSE ingest_error END WHERE id = ?");
    s.bind(1, n).bind(2, first_error).bind(3, id);
    s.run();
  });
}

}  // namespace sph::service
