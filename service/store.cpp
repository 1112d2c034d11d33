// Store, the database: its connections, schema, the one writer thread and the readers, the
// health that storage errors set, and the names of states and metrics. The case repository,
// telemetry ingest and telemetry queries are store_cases.cpp, store_ingest.cpp and
// store_queries.cpp.
#include "store.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "store_detail.hpp"
#include "util.hpp"

namespace sph::service {
namespace {

const char* const k_state_names[] = {"queued",   "running",   "completed",   "failed",
                                     "unstable", "cancelled", "interrupted", "resuming"};
constexpr int k_state_count = 8;

// Errors of the database itself (as opposed to a job's own logic): these make health() not ok.
bool is_storage_error(const std::exception_ptr& e) {
  try {
    std::rethrow_exception(e);
  } catch (const sql::Error& err) {
    switch (err.code() & 0xff) {
      case SQLITE_FULL: case SQLITE_IOERR: case SQLITE_READONLY: case SQLITE_CANTOPEN:
      case SQLITE_CORRUPT: case SQLITE_NOMEM: case SQLITE_BUSY: case SQLITE_LOCKED:
      case SQLITE_NOTADB: case SQLITE_PROTOCOL:
        return true;
      default:
        return false;
    }
  } catch (...) {
    return false;
  }
}

std::string what_of(const std::exception_ptr& e) {
  try {
    std::rethrow_exception(e);
  } catch (const std::exception& err) {
    return err.what();
  } catch (...) {
    return "unknown error";
  }
}
const char* const k_metric_names[] = {"sph_time", "sph_cpu", "comm_time", "n_fluid", "n_total"};

}  // namespace

const char* to_string(CaseState s) { return k_state_names[static_cast<int>(s)]; }

std::optional<CaseState> parse_state(std::string_view s) {
  for (int i = 0; i < k_state_count; ++i)
    if (s == k_state_names[i]) return static_cast<CaseState>(i);
  return std::nullopt;
}

const char* to_string(Metric m) { return k_metric_names[static_cast<int>(m)]; }

std::optional<Metric> parse_metric(std::string_view s) {
  for (int i = 0; i < k_metric_count; ++i)
    if (s == k_metric_names[i]) return static_cast<Metric>(i);
  return std::nullopt;
}

// ---------------------------------------------------------------- lifecycle, writer, readers

Store::Store(const std::filesystem::path& db_file) : file_(db_file) {
  writer_conn_ = std::make_unique<sql::Connection>(file_, true);
  writer_conn_->exec("PRAGMA journal_mode=WAL");
  // NORMAL in WAL mode: every COMMIT survives a crash of this process (kill -9); only a power
  // loss may drop the last commits. The database itself stays consistent either way.
  writer_conn_->exec("PRAGMA synchronous=NORMAL");
  writer_conn_->exec("PRAGMA cache_size=-65536");
  create_schema(*writer_conn_);
  writer_ = std::thread([this] { writer_loop(); });
}

Store::~Store() {
  {
    std::lock_guard lock(mu_);
    stopping_ = true;
  }
  cv_.notify_all();
  if (writer_.joinable()) writer_.join();
  pool_.clear();
  writer_conn_.reset();
}

void Store::create_schema(sql::Connection& c) {
  c.exec(R"sql(
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL) WITHOUT ROWID;
INSERT OR IGNORE INTO meta(key, value) VALUES ('schema_version', '1');
CREATE TABLE IF NOT EXISTS cases(
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  name TEXT NOT NULL,
  state TEXT NOT NULL,
  reason TEXT NOT NULL DEFAULT '',
  exit_code INTEGER,
  ranks INTEGER NOT NULL,
  time_end REAL,
  submitted_at TEXT NOT NULL,
  started_at TEXT,
  ended_at TEXT,
  pid INTEGER, pgid INTEGER, proc_start INTEGER, boot_id TEXT,
  cancel_requested INTEGER NOT NULL DEFAULT 0,
  steps INTEGER NOT NULL DEFAULT 0,
  last_step INTEGER,
  last_t REAL,
  summary TEXT,
  stderr_tail TEXT NOT NULL DEFAULT '',
  rejected_lines INTEGER NOT NULL DEFAULT 0,
  ingest_error TEXT NOT NULL DEFAULT '',
  slurm_job_id INTEGER,
  slurm TEXT);
CREATE INDEX IF NOT EXISTS cases_by_state ON cases(state, id);
CREATE TABLE IF NOT EXISTS idempotency(
  key TEXT PRIMARY KEY,
  body_hash TEXT NOT NULL,
  case_id INTEGER NOT NULL,
  status INTEGER NOT NULL,
  response TEXT NOT NULL,
  created_at TEXT NOT NULL) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS telemetry(
  case_id INTEGER NOT NULL, step INTEGER NOT NULL, rank INTEGER NOT NULL,
  sph_time REAL NOT NULL, sph_cpu REAL NOT NULL, comm_time REAL NOT NULL, lb_time REAL NOT NULL,
  n_fluid INTEGER NOT NULL, n_wall INTEGER NOT NULL, n_interp INTEGER NOT NULL,
  n_halo INTEGER NOT NULL,
  bmin_x REAL, bmin_y REAL, bmin_z REAL, bmax_x REAL, bmax_y REAL, bmax_z REAL,
  PRIMARY KEY(case_id, step, rank)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS steps(
  case_id INTEGER NOT NULL, step INTEGER NOT NULL, ord INTEGER NOT NULL,
  t REAL NOT NULL, dt REAL NOT NULL, wall_time REAL NOT NULL, e_max REAL NOT NULL,
  sph_time_max REAL NOT NULL, sph_time_sum REAL NOT NULL,
  sph_cpu_max REAL NOT NULL, sph_cpu_sum REAL NOT NULL,
  comm_time_max REAL NOT NULL, comm_time_sum REAL NOT NULL,
  lb_time_max REAL NOT NULL, lb_time_sum REAL NOT NULL,
  n_fluid_sum INTEGER NOT NULL, n_total_sum INTEGER NOT NULL, n_total_max INTEGER NOT NULL,
  PRIMARY KEY(case_id, step)) WITHOUT ROWID;
CREATE UNIQUE INDEX IF NOT EXISTS steps_by_ord ON steps(case_id, ord);
CREATE INDEX IF NOT EXISTS steps_by_t ON steps(case_id, t);
CREATE TABLE IF NOT EXISTS blocks(
  case_id INTEGER NOT NULL, metric INTEGER NOT NULL, level INTEGER NOT NULL,
  block INTEGER NOT NULL, sum BLOB NOT NULL, max BLOB NOT NULL,
  PRIMARY KEY(case_id, metric, level, block)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS rank_totals(
  case_id INTEGER NOT NULL, rank INTEGER NOT NULL, steps INTEGER NOT NULL,
  sph_time REAL NOT NULL, sph_cpu REAL NOT NULL, comm_time REAL NOT NULL, lb_time REAL NOT NULL,
  n_fluid_last INTEGER NOT NULL, n_total_last INTEGER NOT NULL,
  PRIMARY KEY(case_id, rank)) WITHOUT ROWID;
)sql");
  // Databases made before the Slurm launcher: its two columns are added (NULL for old cases).
  bool has_job_id = false, has_slurm = false;
  {
    auto info = c.prepare("PRAGMA table_info(cases)");
    while (info.step()) {
      const std::string col = info.text(1);
      has_job_id = has_job_id || col == "slurm_job_id";
      has_slurm = has_slurm || col == "slurm";
    }
  }
  if (!has_job_id) c.exec("ALTER TABLE cases ADD COLUMN slurm_job_id INTEGER");
  if (!has_slurm) c.exec("ALTER TABLE cases ADD COLUMN slurm TEXT");
}

void Store::submit(Job job) {
  {
    std::lock_guard lock(mu_);
    if (stopping_) throw std::runtime_error("store is shutting down");
    jobs_.push_back(std::move(job));
  }
  cv_.notify_one();
}

void Store::writer_loop() {
  auto& db = *writer_conn_;
  for (;;) {
    std::vector<Job> batch;
    {
      std::unique_lock lock(mu_);
      cv_.wait(lock, [&] { return stopping_ || !jobs_.empty(); });
      if (jobs_.empty() && stopping_) return;
      // Group commit: every job queued now shares one transaction (bounded).
      while (!jobs_.empty() && batch.size() < 256) {
        batch.push_back(std::move(jobs_.front()));
        jobs_.pop_front();
      }
    }
    std::vector<std::exception_ptr> errors(batch.size());
    bool committed = false;
    std::exception_ptr commit_error;
    try {
      db.exec("BEGIN IMMEDIATE");
      for (std::size_t i = 0; i < batch.size(); ++i) {
        db.exec("SAVEPOINT job");
        try {
          batch[i].body(db);
          db.exec("RELEASE job");
        } catch (...) {
          errors[i] = std::current_exception();
          db.exec("ROLLBACK TO job");
          db.exec("RELEASE job");
        }
      }
      db.exec("COMMIT");
      committed = true;
    } catch (...) {
      commit_error = std::current_exception();
      try {
        db.exec("ROLLBACK");
      } catch (...) {
      }
      // In-memory block sums may now be ahead of the database: rebuild them on next use.
      accum_.clear();
    }
    {
      std::exception_ptr storage;
      if (!committed) storage = commit_error;
      for (const auto& e : errors)
        if (!storage && e && is_storage_error(e)) storage = e;
      note_write(storage == nullptr, storage ? what_of(storage) : std::string());
    }
    for (std::size_t i = 0; i < batch.size(); ++i) {
      if (!committed)
        batch[i].failed(commit_error);
      else if (errors[i])
        batch[i].failed(errors[i]);
      else
        batch[i].committed();
    }
  }
}

std::unique_ptr<sql::Connection> Store::acquire_reader() {
  {
    std::lock_guard lock(pool_mu_);
    if (!pool_.empty()) {
      auto c = std::move(pool_.back());
      pool_.pop_back();
      return c;
    }
  }
  auto c = std::make_unique<sql::Connection>(file_, false);
  c->exec("PRAGMA query_only=1");
  c->exec("PRAGMA mmap_size=268435456");
  return c;
}

void Store::release_reader(std::unique_ptr<sql::Connection> c) {
  if (!c) return;
  std::lock_guard lock(pool_mu_);
  if (pool_.size() < 16) pool_.push_back(std::move(c));
}

void Store::set_alert(std::int64_t id, const std::string& text) {
  std::lock_guard lock(overlay_mu_);
  alerts_[id] = text;
}

void Store::clear_alert(std::int64_t id) {
  std::lock_guard lock(overlay_mu_);
  alerts_.erase(id);
}

std::optional<std::string> Store::alert(std::int64_t id) const {
  std::lock_guard lock(overlay_mu_);
  auto it = alerts_.find(id);
  if (it == alerts_.end()) return std::nullopt;
  return it->second;
}

StoreHealth Store::health() const {
  std::lock_guard lock(overlay_mu_);
  StoreHealth h = health_;
  h.unsaved_states = unsaved_.size();
  return h;
}

void Store::note_write(bool ok, const std::string& error) {
  std::lock_guard lock(overlay_mu_);
  health_.ok = ok;
  if (!ok) {
    ++health_.failed_writes;
    health_.last_error = error;
    health_.last_error_at = now_iso8601();
  }
}

std::string Store::integrity_check() {
  return read([&](sql::Connection& db) {
    auto s = db.prepare("PRAGMA integrity_check");
    std::string out = "no result";
    if (s.step()) out = s.text(0);
    s.reset();
    return out;
  });
}

}  // namespace sph::service
