// The service's SQLite store: cases, idempotency keys and per-(case, step, rank) telemetry.
//
// One writer thread owns the only write connection. Every write is a job run inside its own
// SAVEPOINT of a group-committed transaction (jobs queued together share one COMMIT), so an
// ingest batch of many steps costs one fsync-free WAL commit. Readers take a pooled connection
// and run inside one read transaction, so every answer is one consistent snapshot (WAL).
//
// Telemetry layout, made for range scans:
//   telemetry(case_id, step, rank, ...) WITHOUT ROWID, PK (case_id, step, rank): the raw rows.
//   steps(case_id, step, ord, t, dt, wall_time, e_max, per-step max/sum ...): one row per step,
//       ord = 0, 1, 2, ... the step's position in the stream (telemetry.interval may thin steps).
//   blocks(case_id, metric, level, block, sum, max): for every complete, aligned run of
//       W = 8, 64, 512, 4096 ords, the per-rank sum and max of one metric as two blobs of R
//       doubles. A heat-map bin is decomposed into aligned blocks plus at most a few raw steps at
//       its ends, so a 500-bin map over 10^7 rows reads a few thousand small blobs.
//   rank_totals(case_id, rank, ...): per-rank sums, updated with every ingest batch.
#pragma once

#include <array>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <filesystem>
#include <functional>
#include <future>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <type_traits>
#include <unordered_map>
#include <vector>

#include <nlohmann/json.hpp>

#include "sqlite.hpp"

namespace sph::service {

using json = nlohmann::json;

// `resuming`: waiting to be relaunched from its last checkpoint (after a restart of the service,
// or by request), then `running` again.
enum class CaseState { queued, running, completed, failed, unstable, cancelled, interrupted, resuming };
const char* to_string(CaseState s);
std::optional<CaseState> parse_state(std::string_view s);
inline bool is_terminal(CaseState s) {
  return s != CaseState::queued && s != CaseState::running && s != CaseState::resuming;
}

struct CaseRecord {
  std::int64_t id = 0;
  std::string name;
  CaseState state = CaseState::queued;
  std::string reason;
  std::optional<int> exit_code;
  int ranks = 1;
  std::optional<double> time_end;  // s, the case's time.end (progress denominator)
  std::string submitted_at;
  std::optional<std::string> started_at, ended_at;
  std::optional<std::int64_t> pid, pgid, proc_start;  // the mpirun process (leader of its session)
  std::optional<std::string> boot_id;                 // kernel boot id at launch
  bool cancel_requested = false;
  std::int64_t steps = 0;  // telemetry steps ingested
  std::optional<std::int64_t> last_step;
  std::optional<double> last_t;
  std::optional<json> summary;  // the engine's summary.json, verbatim
  std::string stderr_tail;
  std::int64_t rejected_lines = 0;  // telemetry lines refused at ingest
  std::string ingest_error;         // the first refusal's reason
  std::optional<std::int64_t> slurm_job_id;  // --launcher slurm: the case's batch job
  std::optional<json> slurm;  // its partition, account and time_limit (defaults filled in)
};

// One rank's record of one telemetry step (seconds; particle counts).
struct RankSample {
  int rank = 0;
  double sph_time = 0, sph_cpu = 0, comm_time = 0, lb_time = 0;
  std::int64_t n_fluid = 0, n_wall = 0, n_interp = 0, n_halo = 0;
  int dim = 0;  // 0 when bounds are absent, else 2 or 3
  std::array<double, 3> bmin{0, 0, 0}, bmax{0, 0, 0};
  std::int64_t n_total() const { return n_fluid + n_wall + n_interp + n_halo; }
};

// One line of telemetry.ndjson; ranks[i].rank == i after parsing.
struct StepSample {
  std::int64_t step = 0;
  double t = 0, dt = 0, wall_time = 0;
  std::vector<RankSample> ranks;
};

enum class Metric : int { sph_time = 0, sph_cpu, comm_time, n_fluid, n_total };
constexpr int k_metric_count = 5;
const char* to_string(Metric m);
std::optional<Metric> parse_metric(std::string_view s);
enum class Agg { mean, max };

// Which part of a case's step stream a query covers, and into how many bins.
struct RangeQuery {
  std::optional<double> t_from, t_to;               // sim time, s (inclusive)
  std::optional<std::int64_t> step_from, step_to;   // step numbers (inclusive)
  int bins = 500;
  Agg agg = Agg::mean;
};

struct Heatmap {
  Metric metric = Metric::sph_time;
  Agg agg = Agg::mean;
  int ranks = 0;
  std::int64_t steps_in_range = 0;
  std::vector<std::int64_t> step, step_end, count;  // per bin: first/last step, steps in bin
  std::vector<double> t, t_end;
  std::vector<double> values;  // bins × ranks, row-major (bin, rank)
};

// Per-step series, downsampled like the heat map (mean per bin, or max with Agg::max).
struct StepSeries {
  std::int64_t steps_in_range = 0;
  std::vector<std::int64_t> step, step_end, count;
  std::vector<double> t, t_end, dt, wall_time, e_max, sph_time_max, sph_time_mean, sph_cpu_max,
      comm_time_max, comm_time_mean, lb_time_max, n_total;
};

struct RankTotals {
  int rank = 0;
  std::int64_t steps = 0;
  double sph_time = 0, sph_cpu = 0, comm_time = 0, lb_time = 0;
  std::int64_t n_fluid_last = 0, n_total_last = 0;
};

// Totals over all ingested steps of a case.
struct TelemetryTotals {
  std::int64_t steps = 0;
  std::optional<std::int64_t> last_step;
  std::optional<double> last_t;
  double wall_time_s = 0;       // Σ step wall_time
  double critical_path_s = 0;   // Σ_steps max_rank sph_cpu
  double sph_time_max_sum = 0;  // Σ_steps max_rank sph_time
  double lb_time_max_sum = 0;   // Σ_steps max_rank lb_time
  double e_max_mean = 0, e_max_max = 0;  // of sph_time, (max-min)/mean per step
  std::vector<RankTotals> per_rank;
};

// Each rank's subdomain bounds at one stored step (GET /cases/{id}/layout).
struct Layout {
  bool found = false;  // false: no telemetry step stored yet
  std::int64_t step = 0;
  double t = 0;
  std::vector<RankSample> ranks;  // dim == 0 where the step carried no bounds for that rank
};

struct NewCase {
  std::string name;
  int ranks = 1;
  std::optional<double> time_end;
  json case_doc;               // after overrides; written to the case folder as case.json
  std::string idempotency_key; // "" when none
  std::string body_hash;
  std::optional<json> slurm;  // --launcher slurm: SlurmOptions::to_json(), defaults filled in
};

struct CreateResult {
  enum class Kind { created, replayed, key_conflict } kind = Kind::created;
  std::int64_t id = 0;
  int status = 201;
  std::string body;  // the response body (the stored one when replayed)
};

// How the store's writes fare (GET /api/v1/health): a full disk or an I/O error makes SQLite
// refuse writes while reads go on.
struct StoreHealth {
  bool ok = true;                  // the last write transaction committed (or none was tried)
  std::int64_t failed_writes = 0;  // write jobs the database refused since the service started
  std::string last_error;          // the latest refusal, e.g. "... database or disk is full"
  std::string last_error_at;       // ISO 8601, "" when none
  std::size_t unsaved_states = 0;  // terminal states held in memory until the database takes them
};

struct IngestResult {
  std::int64_t accepted = 0;
  std::int64_t skipped = 0;  // steps not after the last ingested step
};

class Store {
 public:
  // Opens or creates `db_file` (WAL), creates the schema and starts the writer thread.
  explicit Store(const std::filesystem::path& db_file);
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  const std::filesystem::path& file() const { return file_; }

  // Runs `f(connection)` on the writer thread inside its own savepoint; returns its result
  // after COMMIT, or rethrows what `f` threw (its changes rolled back).
  template <class F>
  auto write(F f) -> std::invoke_result_t<F&, sql::Connection&>;

  // Runs `f(connection)` on a reader connection inside one read transaction (one snapshot).
  template <class F>
  auto read(F f) -> std::invoke_result_t<F&, sql::Connection&>;

  // ---- cases
  // Inserts a queued case; `prepare_folder(id, doc)` runs inside the same transaction (so a case
  // is visible only with its folder written). Honours the idempotency key atomically.
  CreateResult create_case(const NewCase& c,
                           const std::function<void(std::int64_t, const json&)>& prepare_folder,
                           const std::function<std::string(std::int64_t)>& make_response);
  // Idempotency lookup outside a write: the stored answer, or std::nullopt.
  std::optional<CreateResult> find_idempotent(const std::string& key, const std::string& hash);

  std::optional<CaseRecord> get_case(std::int64_t id);
  std::vector<CaseRecord> list_cases(std::optional<CaseState> state, int limit,
                                     std::int64_t after_id);
  std::vector<CaseRecord> cases_in_state(CaseState s);  // id order

  // queued or resuming -> running, with the process ids cleared (set_process stores the new
  // run's); false when it was in neither state any more.
  bool mark_running(std::int64_t id);
  void set_process(std::int64_t id, std::int64_t pid, std::int64_t pgid, std::int64_t proc_start,
                   const std::string& boot_id);
  // Slurm's job id for a queued or resuming case (sbatch took it), with the reason shown while
  // it is pending; false (nothing stored) when the case was in neither state any more.
  bool set_slurm_job(std::int64_t id, std::int64_t job_id, const std::string& reason);
  // The reason of an active case (what Slurm says while its job pends); no-op once terminal.
  void set_active_reason(std::int64_t id, const std::string& reason);
  // queued or resuming -> cancelled; false when it was in neither state.
  bool cancel_queued(std::int64_t id, const std::string& reason);
  void set_cancel_requested(std::int64_t id);
  // Any non-terminal state -> `state` with reason and exit code; false when already terminal.
  // When the database refuses the write (full disk, I/O error) the terminal state is kept in
  // memory, served by every read of the case, and written by retry_unsaved() once the database
  // takes writes again; finish then returns true. Never throws for a database failure.
  bool finish(std::int64_t id, CaseState state, const std::string& reason,
              std::optional<int> exit_code, const std::optional<json>& summary,
              const std::string& stderr_tail);
  // Writes the terminal states finish() could not; returns how many are still unsaved.
  std::size_t retry_unsaved();
  // A case in one of `from` -> resuming, its stored telemetry cut back to the steps <= `step`
  // (the checkpoint's): raw rows, step rows, the blocks they no longer complete, per-rank totals
  // and the case's step count. Exit code, summary and end time are cleared. False when the case
  // was not in one of `from`.
  bool begin_resume(std::int64_t id, std::int64_t step, const std::string& reason,
                    const std::vector<CaseState>& from);
  // A problem of an active case that the database may be unable to record (its telemetry
  // cannot be stored, its engine stalled): served as the case's reason while it is active.
  void set_alert(std::int64_t id, const std::string& text);
  void clear_alert(std::int64_t id);
  std::optional<std::string> alert(std::int64_t id) const;
  StoreHealth health() const;
  void note_rejected_lines(std::int64_t id, std::int64_t n, const std::string& first_error);

  // ---- telemetry
  // Appends steps (in stream order) for a case with `ranks` ranks; steps not after the last
  // stored step are skipped. One writer job: raw rows, step rows, blocks and totals together.
  IngestResult append_telemetry(std::int64_t case_id, int ranks,
                                const std::vector<StepSample>& steps);

  Heatmap heatmap(std::int64_t case_id, Metric metric, const RangeQuery& q);
  StepSeries step_series(std::int64_t case_id, const RangeQuery& q);
  TelemetryTotals totals(std::int64_t case_id);
  // The stored step nearest to `step` (or else nearest to sim time `t`, or else the last one).
  Layout layout(std::int64_t case_id, std::optional<std::int64_t> step, std::optional<double> t);

  // "ok" when PRAGMA integrity_check passes, else its first message.
  std::string integrity_check();

  // Block widths (in ords) of the aggregate levels.
  static constexpr std::array<std::int64_t, 4> k_block_width = {8, 64, 512, 4096};
  // Returned cells are capped: bins × ranks <= k_max_cells.
  static constexpr std::int64_t k_max_cells = 1'000'000;

 private:
  struct Job {
    std::function<void(sql::Connection&)> body;
    std::function<void()> committed;
    std::function<void(std::exception_ptr)> failed;
  };
  // In-progress block sums of one case, owned by the writer thread (rebuilt from the database
  // when absent, e.g. after a failed commit).
  struct IngestAccum {
    int ranks = 0;
    std::int64_t next_ord = 0;
    std::optional<std::int64_t> last_step;
    // [level][metric] -> ranks doubles
    std::array<std::array<std::vector<double>, k_metric_count>, k_block_width.size()> sum, max;
  };

  struct Unsaved {
    CaseState state;
    std::string reason;
    std::optional<int> exit_code;
    std::optional<json> summary;
    std::string stderr_tail, ended_at;
  };
  bool finish_now(std::int64_t id, CaseState state, const std::string& reason,
                  std::optional<int> exit_code, const std::optional<json>& summary,
                  const std::string& stderr_tail, const std::string& ended_at);
  // Unsaved terminal states and alerts over rows read from the database.
  void overlay(CaseRecord& c) const;
  void note_write(bool ok, const std::string& error);
  void submit(Job job);
  void writer_loop();
  void create_schema(sql::Connection& c);
  IngestAccum& accum_for(sql::Connection& c, std::int64_t case_id, int ranks);

  std::unique_ptr<sql::Connection> acquire_reader();
  void release_reader(std::unique_ptr<sql::Connection> c);

  std::filesystem::path file_;
  std::unique_ptr<sql::Connection> writer_conn_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Job> jobs_;
  bool stopping_ = false;
  std::thread writer_;
  std::unordered_map<std::int64_t, IngestAccum> accum_;  // writer thread only

  mutable std::mutex overlay_mu_;
  std::unordered_map<std::int64_t, Unsaved> unsaved_;
  std::unordered_map<std::int64_t, std::string> alerts_;
  StoreHealth health_;

  std::mutex pool_mu_;
  std::vector<std::unique_ptr<sql::Connection>> pool_;
};

template <class F>
auto Store::write(F f) -> std::invoke_result_t<F&, sql::Connection&> {
  using R = std::invoke_result_t<F&, sql::Connection&>;
  std::promise<void> done;
  auto fut = done.get_future();
  std::exception_ptr error;
  if constexpr (std::is_void_v<R>) {
    submit(Job{[&](sql::Connection& c) { f(c); }, [&] { done.set_value(); },
               [&](std::exception_ptr e) {
                 error = e;
                 done.set_value();
               }});
    fut.get();
    if (error) std::rethrow_exception(error);
  } else {
    std::optional<R> out;
    submit(Job{[&](sql::Connection& c) { out.emplace(f(c)); }, [&] { done.set_value(); },
               [&](std::exception_ptr e) {
                 error = e;
                 done.set_value();
               }});
    fut.get();
    if (error) std::rethrow_exception(error);
    return std::move(*out);
  }
}

template <class F>
auto Store::read(F f) -> std::invoke_result_t<F&, sql::Connection&> {
  auto conn = acquire_reader();
  // The connection goes back to the pool only with no transaction open.
  struct Lease {
    Store* self;
    std::unique_ptr<sql::Connection>& c;
    bool open = false;
    ~Lease() {
      if (open) {
        try {
          c->exec("ROLLBACK");
        } catch (...) {
          c.reset();  // unknown state: drop the connection rather than pool it
        }
      }
      self->release_reader(std::move(c));
    }
  } lease{this, conn};
  conn->exec("BEGIN");
  lease.open = true;
  if constexpr (std::is_void_v<std::invoke_result_t<F&, sql::Connection&>>) {
    f(*conn);
    conn->exec("COMMIT");
    lease.open = false;
  } else {
    auto r = f(*conn);
    conn->exec("COMMIT");
    lease.open = false;
    return r;
  }
}

}  // namespace sph::service
