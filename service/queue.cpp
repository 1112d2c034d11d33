#include "queue.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <future>
#include <iostream>
#include <sstream>
#include <vector>

#include "ingest.hpp"
#include "io/exit_codes.hpp"
#include "util.hpp"

namespace sph::service {
namespace {

using Clock = std::chrono::steady_clock;

// What an engine exit code says about the run, for the codes it defines (io/exit_codes.hpp)
// but exit_failed, whose cause is in its stderr.
struct EngineOutcome {
  CaseState state;
  std::string what, code_text;
  // "numerically unstable (engine exit code 3)", or with `where` "(...; where)".
  std::string reason(const std::string& where) const {
    if (code_text.empty()) return where.empty() ? what : what + " (" + where + ")";
    return what + " (" + code_text + (where.empty() ? "" : "; " + where) + ")";
  }
};

std::optional<EngineOutcome> engine_outcome(int code) {
  switch (code) {
    case exit_ok: return EngineOutcome{CaseState::completed, "completed", ""};
    case exit_bad_input: return EngineOutcome{CaseState::failed, "the engine refused the case", "exit code 2: bad input"};
    case exit_unstable: return EngineOutcome{CaseState::unstable, "numerically unstable", "engine exit code 3"};
    case exit_output:
      return EngineOutcome{CaseState::failed, "the engine could not write its outputs", "exit code 4: output"};
    default: return std::nullopt;
  }
}

// The line of a stderr tail that best says why a run ended: the engine's last own message
// ("sph-engine: ..."), else the last line that is not part of mpirun's framed banners.
std::string last_line(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) {
    while (!l.empty() && (l.back() == '\r' || l.back() == ' ')) l.pop_back();
    if (!l.empty() && l.find_first_not_of('-') != std::string::npos) lines.push_back(l);
  }
  std::string pick;
  for (auto it = lines.rbegin(); it != lines.rend() && pick.empty(); ++it)
    if (it->rfind("sph-engine", 0) == 0) {
      pick = *it;
      // "sph-engine: invalid case:" heads the indented "  /json/path: message" lines: keep them.
      if (pick.back() == ':')
        for (auto next = it.base(); next != lines.end() && next->rfind("  ", 0) == 0; ++next)
          pick += (pick.back() == ':' ? " " : "; ") + next->substr(next->find_first_not_of(' '));
    }
  if (pick.empty() && !lines.empty()) pick = lines.back();
  if (pick.size() > 300) pick = pick.substr(0, 300) + "...";
  return pick;
}

std::optional<json> read_json_object(const std::filesystem::path& file) {
  auto text = read_file_nothrow(file);
  if (!text) return std::nullopt;
  auto j = json::parse(*text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return std::nullopt;
  return j;
}

std::optional<json> read_summary(const std::filesystem::path& dir) {
  return read_json_object(dir / "summary.json");
}

std::string stderr_tail(const std::filesystem::path& dir) {
  try {
    return read_file_tail(dir / "stderr.log", 4096);
  } catch (const std::exception&) {
    return "";
  }
}

// Size of a file, -1 when it cannot be stat'ed.
std::int64_t size_of(const std::filesystem::path& file) {
  struct stat st {};
  return ::stat(file.c_str(), &st) == 0 ? static_cast<std::int64_t>(st.st_size) : -1;
}

// Cuts `file` back to `bytes` when it is longer (the engine does the same on --restart; doing it
// first keeps the tail from reading the lines past the checkpoint before the engine starts).
void cut_to(const std::filesystem::path& file, std::uint64_t bytes) {
  const auto size = size_of(file);
  if (size > 0 && static_cast<std::uint64_t>(size) > bytes)
    [[maybe_unused]] int rc = ::truncate(file.c_str(), static_cast<off_t>(bytes));
}

std::optional<CheckpointInfo> entry_of(const json& j) {
  if (!j.is_object()) return std::nullopt;
  auto count = [&](const char* key, std::uint64_t& out) {
    auto it = j.find(key);
    if (it == j.end() || !it->is_number_integer() || it->get<std::int64_t>() < 0) return false;
    out = static_cast<std::uint64_t>(it->get<std::int64_t>());
    return true;
  };
  CheckpointInfo c;
  std::uint64_t step = 0;
  if (!count("step", step) || !count("telemetry_bytes", c.telemetry_bytes) ||
      !count("gauges_bytes", c.gauges_bytes))
    return std::nullopt;
  c.step = static_cast<std::int64_t>(step);
  auto t = j.find("time");
  if (t != j.end() && t->is_number()) c.time = t->get<double>();
  auto f = j.find("file");
  if (f == j.end() || !f->is_string()) return std::nullopt;
  c.file = f->get<std::string>();
  if (c.file.empty() || c.file.find('/') != std::string::npos || c.file[0] == '.')
    return std::nullopt;
  return c;
}

// A checkpoint file that is whole: a regular file that ends with the format's end magic.
bool checkpoint_file_complete(const std::filesystem::path& file) {
  static constexpr char k_end[] = "SPHCKEND";
  constexpr std::size_t n = sizeof k_end - 1;
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW);
  if (fd < 0) return false;
  struct stat st {};
  bool ok = ::fstat(fd, &st) == 0 && S_ISREG(st.st_mode) && st.st_size >= static_cast<off_t>(2 * n);
  if (ok) {
    char buf[n];
    ok = ::pread(fd, buf, n, st.st_size - static_cast<off_t>(n)) == static_cast<ssize_t>(n) &&
         std::string_view(buf, n) == std::string_view(k_end, n);
  }
  ::close(fd);
  return ok;
}

std::string describe(const CheckpointInfo& c) {
  std::ostringstream o;
  o << "the checkpoint at step " << c.step << " (t = " << c.time << " s)";
  return o.str();
}

std::string seconds_text(std::chrono::milliseconds ms) {
  std::ostringstream o;
  o << static_cast<double>(ms.count()) / 1000.0 << " s";
  return o.str();
}

// Waits until no live process is left in session `sid`, up to `limit`.
bool wait_session_empty(pid_t sid, std::chrono::milliseconds limit) {
  const auto until = Clock::now() + limit;
  for (;;) {
    if (session_members(sid).empty()) return true;
    if (Clock::now() >= until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

// One telemetry poll of a running case: a failure to store becomes the case's alert (logged once
// per distinct message) and is kept in `error`; the next poll that stores clears both.
struct AlertingIngest {
  Store& store;
  std::int64_t id;
  CaseIngest& ingest;
  std::string error;  // the last poll's failure; "" once a poll stores again
  void operator()() {
    try {
      ingest.poll();
      if (!error.empty()) {
        error.clear();
        store.clear_alert(id);
      }
    } catch (const std::exception& e) {
      if (error != e.what()) std::cerr << "sph-service: case " << id << ": ingest: " << e.what() << "\n";
      error = e.what();
      store.set_alert(id, "telemetry cannot be stored: " + error);
    }
  }
};

}  // namespace

std::optional<CheckpointInfo> find_checkpoint(const std::filesystem::path& case_dir) {
  try {
    const auto dir = case_dir / "checkpoints";
    const auto latest = read_json_object(dir / "latest.json");
    if (!latest) return std::nullopt;
    for (const json* j : {&*latest, latest->contains("previous") ? &(*latest)["previous"] : nullptr}) {
      if (!j) continue;
      auto c = entry_of(*j);
      if (c && checkpoint_file_complete(dir / c->file)) return c;
    }
  } catch (const std::exception&) {
  }
  return std::nullopt;
}

RunQueue::RunQueue(Store& store, RunnerConfig cfg) : store_(store), cfg_(std::move(cfg)) {
  if (cfg_.use_slurm) slurm_ = std::make_unique<SlurmLauncher>(cfg_.slurm_tools);
}

RunQueue::~RunQueue() { stop(); }

std::filesystem::path RunQueue::case_dir(std::int64_t id) const {
  return cfg_.data_dir / "cases" / std::to_string(id);
}

int RunQueue::ranks_in_use() const {
  std::lock_guard lock(mu_);
  return used_ranks_;
}

std::size_t RunQueue::running_count() const {
  std::lock_guard lock(mu_);
  return runs_.size();
}

void RunQueue::start() {
  {
    std::lock_guard lock(mu_);
    if (started_) return;
    started_ = true;
  }
  recover();
  scheduler_ = std::thread([this] { scheduler_loop(); });
}

void RunQueue::recover() {
  const std::string boot = boot_id();
  std::vector<CaseRecord> lost;
  try {
    lost = store_.cases_in_state(CaseState::running);
  } catch (const std::exception& e) {
    std::cerr << "sph-service: recover: " << e.what() << "\n";
  }
  for (const CaseRecord& c : lost) {
    try {
      if (c.slurm_job_id) {
        // A Slurm job outlives the service: the scheduler follows it again (schedule_once).
        if (slurm_) continue;
        store_.finish(c.id, CaseState::interrupted,
                      "its Slurm job " + std::to_string(*c.slurm_job_id) +
                          " cannot be followed: the service now runs with --launcher mpirun",
                      std::nullopt, read_summary(case_dir(c.id)), stderr_tail(case_dir(c.id)));
        continue;
      }
      recover_case(c, boot);
    } catch (const std::exception& e) {
      std::cerr << "sph-service: recover case " << c.id << ": " << e.what() << "\n";
    }
  }
}

void RunQueue::recover_case(const CaseRecord& c, const std::string& boot) {
  std::string reason = "the service restarted while the run was in progress";
  bool terminated = false;
  if (c.pgid && c.boot_id && *c.boot_id == boot && !boot.empty()) {
    const auto sid = static_cast<pid_t>(*c.pgid);
    const auto start = process_start_ticks(sid);
    const bool same_leader = start && c.proc_start && *start == *c.proc_start;
    // A leader that has ended (a zombie nobody reaps) is not running the case any more.
    const bool leader_is_ours = same_leader && !is_zombie(sid);
    // Without its leader a session id cannot be reused while members hold it, so members
    // of a vanished (or ended) leader's session are the orphaned ranks of this run.
    const bool orphans = (!start || same_leader) && !session_members(sid).empty();
    if (leader_is_ours || orphans) {
      if (leader_is_ours) signal_group(sid, SIGTERM);
      if (!wait_session_empty(sid, cfg_.kill_grace)) signal_session(sid, SIGKILL);
      wait_session_empty(sid, std::chrono::milliseconds(2000));
      reason += "; its orphaned engine processes were terminated";
      terminated = true;
    }
  }
  // Nothing writes the run's files any more: store every telemetry line on disk before the
  // case changes state (steps already stored are skipped).
  const auto dir = case_dir(c.id);
  std::string ingest_error;
  try {
    CaseIngest(store_, c.id, c.ranks, dir / "telemetry.ndjson").poll();
  } catch (const std::exception& e) {
    ingest_error = e.what();
    reason += "; its telemetry could not all be stored: " + ingest_error;
  }
  const auto summary = read_summary(dir);
  const std::string status = summary ? summary->value("status", "") : "";
  if (!terminated && (status == "completed" || status == "unstable" || status == "failed")) {
    // It ended by itself while the service was down; its summary says how (no exit code).
    const CaseState state = status == "completed" ? CaseState::completed
                            : status == "unstable" ? CaseState::unstable
                                                   : CaseState::failed;
    std::string why = std::string(status == "completed" ? "completed" : "ended " + status) +
                      " while the service was down (state from its summary.json)";
    if (!ingest_error.empty()) why += "; its telemetry could not all be stored: " + ingest_error;
    store_.finish(c.id, state, why, std::nullopt, summary, stderr_tail(dir));
    return;
  }
  if (auto ck = find_checkpoint(dir)) {
    if (store_.begin_resume(c.id, ck->step, reason + "; resuming from " + describe(*ck),
                            {CaseState::running}))
      return;
  }
  store_.finish(c.id, CaseState::interrupted, reason, std::nullopt, summary, stderr_tail(dir));
}

void RunQueue::wake() {
  {
    std::lock_guard lock(mu_);
    wake_ = true;
  }
  cv_.notify_all();
}

void RunQueue::stop() {
  std::map<std::int64_t, std::unique_ptr<Run>> runs;
  {
    std::lock_guard lock(mu_);
    if (!started_ || stopping_) {
      stopping_ = true;
      return;
    }
    stopping_ = true;
  }
  cv_.notify_all();
  if (scheduler_.joinable()) scheduler_.join();
  {
    std::lock_guard lock(mu_);
    for (auto& [id, run] : runs_) {
      run->shutdown = true;
      run->cv.notify_all();
    }
    runs.swap(runs_);
  }
  for (auto& [id, run] : runs)
    if (run->thread.joinable()) run->thread.join();
}

void RunQueue::reap_finished_locked() {
  for (auto it = runs_.begin(); it != runs_.end();) {
    if (it->second->done) {
      if (it->second->thread.joinable()) it->second->thread.join();
      it = runs_.erase(it);
    } else {
      ++it;
    }
  }
}

void RunQueue::scheduler_loop() {
  for (;;) {
    {
      std::unique_lock lock(mu_);
      reap_finished_locked();
      if (stopping_) return;
    }
    try {
      schedule_once();
      ++passes_;
    } catch (const std::exception& e) {
      std::cerr << "sph-service: scheduler: " << e.what() << "\n";
    }
    std::unique_lock lock(mu_);
    if (stopping_) return;
    cv_.wait_for(lock, std::chrono::seconds(1), [&] { return stopping_ || wake_; });
    wake_ = false;
  }
}

void RunQueue::schedule_once() {
  // Terminal states the database refused earlier (full disk) are written as soon as it can.
  store_.retry_unsaved();
  // Resuming runs first (they started before anything still queued), then FIFO.
  std::vector<CaseRecord> todo = store_.cases_in_state(CaseState::resuming);
  for (CaseRecord& c : store_.cases_in_state(CaseState::queued)) todo.push_back(std::move(c));
  if (slurm_) {
    // Slurm holds the rank budget: every case goes to sbatch at once, and the jobs of a previous
    // service process (running cases with a job id and no thread) are followed again.
    for (CaseRecord& c : store_.cases_in_state(CaseState::running))
      if (c.slurm_job_id) todo.push_back(std::move(c));
    for (CaseRecord& c : todo) {
      std::unique_lock lock(mu_);
      if (stopping_) return;
      if (runs_.count(c.id)) continue;
      auto run = std::make_unique<Run>();
      run->id = c.id;
      run->ranks = 0;  // not counted against --max-ranks
      Run& ref = *run;
      runs_.emplace(c.id, std::move(run));
      try {
        ref.thread = std::thread([this, &ref, rec = c]() mutable { run_case(ref, std::move(rec)); });
      } catch (const std::exception& e) {
        runs_.erase(c.id);
        std::cerr << "sph-service: case " << c.id << ": cannot start its thread: " << e.what() << "\n";
        break;
      }
    }
    return;
  }
  for (CaseRecord& c : todo) {
    if (c.ranks > cfg_.max_ranks) {
      // Only possible when the budget shrank across a restart: it could never start.
      store_.finish(c.id, CaseState::failed,
                    "needs " + std::to_string(c.ranks) + " ranks, the budget is " +
                        std::to_string(cfg_.max_ranks),
                    std::nullopt, std::nullopt, "");
      continue;
    }
    std::unique_lock lock(mu_);
    if (stopping_) return;
    if (runs_.count(c.id)) continue;
    if (used_ranks_ + c.ranks > cfg_.max_ranks) break;  // strict FIFO: the head waits
    auto run = std::make_unique<Run>();
    run->id = c.id;
    run->ranks = c.ranks;
    Run& ref = *run;
    runs_.emplace(c.id, std::move(run));
    used_ranks_ += c.ranks;
    try {
      ref.thread = std::thread([this, &ref, rec = c]() mutable { run_case(ref, std::move(rec)); });
    } catch (const std::exception& e) {  // no thread: the case stays where it is, tried again
      used_ranks_ -= c.ranks;
      runs_.erase(c.id);
      std::cerr << "sph-service: case " << c.id << ": cannot start its thread: " << e.what() << "\n";
      break;
    }
  }
}

void RunQueue::run_case(Run& run, CaseRecord rec) {
  try {
    if (slurm_)
      supervise_slurm(run, rec);
    else
      supervise(run, rec);
  } catch (const std::exception& e) {
    std::cerr << "sph-service: case " << rec.id << ": " << e.what() << "\n";
    try {
      if (!run.reaped) {  // never leave an engine behind
        signal_session(run.proc.pgid, SIGKILL);
        wait_session_empty(run.proc.pgid, std::chrono::milliseconds(2000));
        reap(run.proc.pid);
        run.reaped = true;
      }
      if (run.slurm_job && slurm_) slurm_->cancel(*run.slurm_job);  // nobody follows it now
      store_.finish(rec.id, CaseState::failed,
                    std::string("the service lost track of the run: ") + e.what(), std::nullopt,
                    std::nullopt, stderr_tail(case_dir(rec.id)));
    } catch (...) {
    }
  } catch (...) {
    std::cerr << "sph-service: case " << rec.id << ": unknown error\n";
  }
  try {
    std::lock_guard lock(mu_);
    used_ranks_ -= run.ranks;
    wake_ = true;
  } catch (...) {
  }
  run.done = true;
  cv_.notify_all();
}

void RunQueue::supervise(Run& run, const CaseRecord& rec) {
  const auto dir = case_dir(rec.id);
  const bool resuming = rec.state == CaseState::resuming;
  if (run.shutdown) return;  // stays queued (or resuming) for the next start
  std::optional<CheckpointInfo> ckpt;
  if (resuming) {
    ckpt = find_checkpoint(dir);
    if (!ckpt) {
      store_.finish(rec.id, CaseState::failed,
                    "cannot resume: no usable checkpoint in " + (dir / "checkpoints").string(),
                    std::nullopt, std::nullopt, "");
      return;
    }
  }
  if (!store_.mark_running(rec.id)) return;  // cancelled while we picked it
  if (run.shutdown && ckpt) {  // back to resuming, for the next start
    store_.begin_resume(rec.id, ckpt->step, rec.reason, {CaseState::running});
    return;
  }
  if (run.cancel || run.shutdown) {
    store_.finish(rec.id, run.shutdown ? CaseState::interrupted : CaseState::cancelled,
                  run.shutdown ? "the service stopped before the run started"
                               : "cancelled before the engine started",
                  std::nullopt, std::nullopt, "");
    return;
  }
  LaunchSpec spec;
  spec.argv = {cfg_.mpirun.string(), "--allow-run-as-root", "--oversubscribe",
               "-np",  std::to_string(rec.ranks),
               cfg_.engine.string(), "run", (dir / "case.json").string(),
               "--out", dir.string()};
  std::uint64_t offset = 0;
  if (ckpt) {
    spec.argv.insert(spec.argv.end(), {"--restart", dir.string()});
    cut_to(dir / "telemetry.ndjson", ckpt->telemetry_bytes);
    cut_to(dir / "gauges.csv", ckpt->gauges_bytes);
    ::unlink((dir / "summary.json").c_str());  // the ended run's; the resumed run writes its own
    // Every line up to the checkpoint is stored: tail from its byte count on. Otherwise read
    // the kept prefix again (what is stored already is skipped by step number).
    if (rec.last_step && *rec.last_step == ckpt->step) offset = ckpt->telemetry_bytes;
  }
  spec.argv.push_back("--quiet");
  spec.env = {"PATH=/usr/local/bin:/usr/bin:/bin", "HOME=" + dir.string(), "LANG=C.UTF-8",
              "TMPDIR=/tmp"};
  spec.cwd = dir;
  spec.stdout_file = dir / "stdout.log";
  spec.stderr_file = dir / "stderr.log";
  try {
    // The process ids are stored before the engine may start (the launch gate): a service
    // killed at any point leaves no engine that its restart cannot find and end.
    run.proc = launch(spec, [&](const Process& p) {
      store_.set_process(rec.id, p.pid, p.pgid, p.start_ticks, boot_id());
    });
  } catch (const std::exception& e) {
    store_.finish(rec.id, CaseState::failed, e.what(), std::nullopt, std::nullopt, "");
    return;
  }
  run.reaped = false;

  const auto telemetry = dir / "telemetry.ndjson";
  CaseIngest ingest(store_, rec.id, rec.ranks, telemetry, offset);
  AlertingIngest poll_ingest{store_, rec.id, ingest, {}};
  bool term_sent = false, killed = false, stalled = false;
  Clock::time_point term_at{};
  std::int64_t last_size = size_of(telemetry);
  Clock::time_point last_growth = Clock::now();
  ExitStatus status;
  for (;;) {
    poll_ingest();
    if (auto st = peek_exit(run.proc.pid)) {
      status = *st;
      break;
    }
    const auto now = Clock::now();
    if (cfg_.stall_timeout.count() > 0 && !term_sent) {
      const std::int64_t size = size_of(telemetry);
      if (size != last_size) {
        last_size = size;
        last_growth = now;
      } else if (now - last_growth >= cfg_.stall_timeout) {
        stalled = true;
        std::cerr << "sph-service: case " << rec.id << ": stalled, no telemetry for "
                  << seconds_text(cfg_.stall_timeout) << "; ending the run\n";
        store_.set_alert(rec.id, "stalled: no new telemetry for " +
                                     seconds_text(cfg_.stall_timeout) + "; ending the run");
      }
    }
    if ((run.cancel || run.shutdown || stalled) && !term_sent) {
      signal_group(run.proc.pgid, SIGTERM);  // mpirun forwards TERM to every rank
      term_sent = true;
      term_at = now;
    }
    if (term_sent && !killed && now - term_at >= cfg_.kill_grace) {
      signal_session(run.proc.pgid, SIGKILL);
      killed = true;
    }
    std::unique_lock lock(run.mu);
    run.cv.wait_for(lock, cfg_.poll, [&] {
      return (run.cancel || run.shutdown) && !term_sent;
    });
  }
  // mpirun has ended but is not reaped yet, so its session id cannot be reused: sweep every
  // process left in the session (ranks orphaned by a killed mpirun, strays of the engine).
  signal_session(run.proc.pgid, SIGKILL);
  wait_session_empty(run.proc.pgid, std::chrono::milliseconds(2000));
  reap(run.proc.pid);
  run.reaped = true;
  poll_ingest();

  const auto summary = read_summary(dir);
  const std::string tail = stderr_tail(dir);
  const std::string why = last_line(tail);
  if (run.shutdown && !stalled && !run.cancel) {
    if (auto ck = find_checkpoint(dir)) {
      std::string reason = "the service stopped during the run; it resumes from " +
                           describe(*ck) + " at the next start";
      if (!poll_ingest.error.empty()) reason += "; telemetry not fully stored: " + poll_ingest.error;
      if (store_.begin_resume(rec.id, ck->step, reason, {CaseState::running})) return;
    }
  }
  CaseState state;
  std::string reason;
  if (stalled) {
    state = CaseState::failed;
    reason = "stalled: no new telemetry for " + seconds_text(cfg_.stall_timeout) +
             "; the service ended the run" + (killed ? " (killed after the grace period)" : "");
  } else if (run.shutdown) {
    state = CaseState::interrupted;
    reason = "the service stopped during the run";
  } else if (run.cancel) {
    state = CaseState::cancelled;
    reason = killed ? "cancelled by request (killed after the grace period)"
                    : "cancelled by request";
  } else if (const auto out = status.exited ? engine_outcome(status.code) : std::nullopt) {
    state = out->state;
    reason = out->reason("");
  } else {
    state = CaseState::failed;
    reason = "the engine failed (" + status.describe() + ")";
  }
  if (state == CaseState::unstable || (state == CaseState::failed && !stalled))
    if (!why.empty()) reason += ": " + why;
  if (!poll_ingest.error.empty()) reason += "; telemetry not fully stored: " + poll_ingest.error;
  std::optional<int> code;
  if (status.exited) code = status.code;
  store_.finish(rec.id, state, reason, code, summary, tail);
}

void RunQueue::supervise_slurm(Run& run, const CaseRecord& rec) {
  const auto dir = case_dir(rec.id);
  const auto telemetry = dir / "telemetry.ndjson";
  std::uint64_t offset = 0;
  std::optional<std::int64_t> job = rec.slurm_job_id;
  const SlurmOptions opts = rec.slurm ? SlurmOptions::from_json(*rec.slurm) : cfg_.slurm_defaults;
  if (!job) {
    if (run.shutdown) return;  // stays queued (or resuming) for the next start
    std::optional<CheckpointInfo> ckpt;
    if (rec.state == CaseState::resuming) {
      ckpt = find_checkpoint(dir);
      if (!ckpt) {
        store_.finish(rec.id, CaseState::failed,
                      "cannot resume: no usable checkpoint in " + (dir / "checkpoints").string(),
                      std::nullopt, std::nullopt, "");
        return;
      }
    }
    // The engine's command inside the allocation: the mpirun launcher's, without
    // --oversubscribe (Slurm gives the job one slot per task).
    SlurmSubmit sub;
    sub.case_id = rec.id;
    sub.ranks = rec.ranks;
    sub.options = opts;
    sub.dir = dir;
    sub.engine_argv = {cfg_.mpirun.string(), "--allow-run-as-root", "-np", std::to_string(rec.ranks),
                       cfg_.engine.string(), "run", (dir / "case.json").string(), "--out", dir.string()};
    if (ckpt) {
      sub.engine_argv.insert(sub.engine_argv.end(), {"--restart", dir.string()});
      cut_to(dir / "telemetry.ndjson", ckpt->telemetry_bytes);
      cut_to(dir / "gauges.csv", ckpt->gauges_bytes);
      ::unlink((dir / "summary.json").c_str());
      if (rec.last_step && *rec.last_step == ckpt->step) offset = ckpt->telemetry_bytes;
    }
    sub.engine_argv.push_back("--quiet");
    ::unlink((dir / k_engine_exit_status_file).c_str());  // a previous run's
    const auto res = slurm_->submit(sub);
    if (!res.job_id) {
      store_.finish(rec.id, CaseState::failed, "Slurm refused the job (sbatch): " + res.error,
                    std::nullopt, std::nullopt, "");
      return;
    }
    job = res.job_id;
    run.slurm_job = job;
    if (!store_.set_slurm_job(rec.id, *job, "submitted to Slurm as job " + std::to_string(*job))) {
      slurm_->cancel(*job);  // the case was cancelled while sbatch ran
      return;
    }
  }
  run.slurm_job = job;
  const std::string job_text = "Slurm job " + std::to_string(*job);

  CaseIngest ingest(store_, rec.id, rec.ranks, telemetry, offset);
  AlertingIngest poll_ingest{store_, rec.id, ingest, {}};
  bool running = rec.state == CaseState::running;
  bool cancel_sent = false, stalled = false, slurm_silent = false;
  int unknown_polls = 0;
  std::string shown_reason = rec.reason;
  JobInfo info;
  std::future<JobInfo> query;  // the Slurm query in flight, if any
  auto now = Clock::now();
  Clock::time_point next_query = now, next_cancel = now, query_started = now;
  std::int64_t last_size = size_of(telemetry);
  Clock::time_point last_growth = now;
  for (;;) {
    poll_ingest();
    now = Clock::now();
    // squeue/scontrol run beside this loop: a controller that does not answer (restarting,
    // overloaded) must not stop the telemetry ingest while its commands wait.
    if (!query.valid() && now >= next_query) {
      query = std::async(std::launch::async, [this, id = *job] { return slurm_->query(id); });
      query_started = now;
    }
    if (query.valid() && query.wait_for(std::chrono::seconds(0)) != std::future_status::ready &&
        now - query_started >= std::chrono::seconds(10) && !slurm_silent) {
      slurm_silent = true;
      store_.set_alert(rec.id, "Slurm has not answered about " + job_text + " for 10 s");
    }
    if (query.valid() && query.wait_for(std::chrono::seconds(0)) == std::future_status::ready) {
      next_query = now + cfg_.slurm_poll;
      info = query.get();
      if (info.phase == JobInfo::Phase::no_answer) {
        if (!slurm_silent)
          std::cerr << "sph-service: case " << rec.id << ": " << job_text << ": " << info.error << "\n";
        slurm_silent = true;
        store_.set_alert(rec.id, "Slurm does not answer about " + job_text + ": " + info.error);
      } else if (slurm_silent) {
        slurm_silent = false;
        store_.clear_alert(rec.id);
      }
      if (info.phase == JobInfo::Phase::ended) break;
      if (info.phase == JobInfo::Phase::unknown) {
        // Slurm has forgotten the job (past MinJobAge, or a lost controller state): the exit
        // status file says whether the engine ended; otherwise ask again a few times first.
        if (read_engine_exit_status(dir) || ++unknown_polls >= 3) break;
      } else {
        unknown_polls = 0;
      }
      std::string reason;
      if (info.phase == JobInfo::Phase::pending) {
        reason = "pending in Slurm as job " + std::to_string(*job) +
                 (info.reason.empty() ? "" : " (" + info.reason + ")");
      } else if (info.phase == JobInfo::Phase::running) {
        if (!running) {
          if (store_.mark_running(rec.id)) {
            running = true;
            last_size = size_of(telemetry);
            last_growth = now;
          }
        }
        reason = "running in Slurm as job " + std::to_string(*job) +
                 (info.state == "RUNNING" ? "" : " (" + info.state + ")");
      }
      if (!reason.empty() && reason != shown_reason) {
        store_.set_active_reason(rec.id, reason);
        shown_reason = reason;
      }
    }
    if (cfg_.stall_timeout.count() > 0 && running && !stalled) {
      const std::int64_t size = size_of(telemetry);
      if (size != last_size) {
        last_size = size;
        last_growth = now;
      } else if (now - last_growth >= cfg_.stall_timeout) {
        stalled = true;
        std::cerr << "sph-service: case " << rec.id << ": stalled, no telemetry for "
                  << seconds_text(cfg_.stall_timeout) << "; cancelling " << job_text << "\n";
        store_.set_alert(rec.id, "stalled: no new telemetry for " +
                                     seconds_text(cfg_.stall_timeout) + "; cancelling " + job_text);
      }
    }
    if ((run.cancel || stalled) && !cancel_sent && now >= next_cancel) {
      const std::string err = slurm_->cancel(*job);
      if (err.empty()) {
        cancel_sent = true;
        next_query = now + std::chrono::milliseconds(200);  // see the end soon (after the query in flight)
      } else {
        std::cerr << "sph-service: case " << rec.id << ": scancel " << *job << ": " << err << "\n";
        next_cancel = now + cfg_.slurm_poll;
      }
    }
    if (run.shutdown && !cancel_sent) {
      poll_ingest();  // the job goes on in Slurm; the next start follows it again
      return;
    }
    std::unique_lock lock(run.mu);
    run.cv.wait_for(lock, cfg_.poll, [&] { return (run.cancel || run.shutdown) && !cancel_sent; });
  }
  poll_ingest();

  const auto summary = read_summary(dir);
  const std::string tail = stderr_tail(dir);
  const std::string why = last_line(tail);
  const auto engine_code = read_engine_exit_status(dir);
  std::optional<int> code = engine_code;
  if (!code && info.exit_code && !info.exit_signal) code = info.exit_code;
  const std::string st = info.phase == JobInfo::Phase::ended ? info.state : "";
  std::string slurm_says = st.empty() ? "" : job_text + " ended " + st;
  if (!slurm_says.empty() && !info.reason.empty()) slurm_says += ", reason " + info.reason;
  CaseState state = CaseState::failed;
  std::string reason;
  if (st == "CANCELLED" || (cancel_sent && st.empty())) {
    if (stalled) {
      reason = "stalled: no new telemetry for " + seconds_text(cfg_.stall_timeout) +
               "; the service cancelled " + job_text;
    } else if (run.cancel) {
      state = CaseState::cancelled;
      reason = "cancelled by request (scancel " + std::to_string(*job) + ")";
    } else {
      state = CaseState::cancelled;
      reason = job_text + " was cancelled in Slurm, not through the service";
    }
  } else if (st == "TIMEOUT") {
    reason = "Slurm's time limit" + (opts.time_limit.empty() ? "" : " (" + opts.time_limit + ")") +
             " ended the run: " + slurm_says;
  } else if (st == "OUT_OF_MEMORY") {
    reason = "out of memory: " + slurm_says;
  } else if (st == "NODE_FAIL") {
    reason = "a node of the job failed: " + slurm_says;
  } else if (st == "COMPLETED" || st == "FAILED" || (st.empty() && engine_code)) {
    const std::string where = st.empty() ? job_text + ", which Slurm no longer lists" : slurm_says;
    if (const auto out = code ? engine_outcome(*code) : std::nullopt) {
      state = out->state;
      reason = out->reason(where);
    } else if (code) {
      reason = "the engine failed (exit code " + std::to_string(*code) + "; " + where + ")";
    } else {
      reason = "the engine failed (" + where + ", no exit status)";
    }
  } else if (!st.empty()) {
    reason = "Slurm ended the run: " + slurm_says;  // BOOT_FAIL, DEADLINE, PREEMPTED, ...
  } else {
    reason = job_text + " is unknown to Slurm and left no " + k_engine_exit_status_file +
             " (lost: " + info.error + ")";
  }
  if (state == CaseState::unstable || (state == CaseState::failed && !stalled))
    if (!why.empty()) reason += ": " + why;
  if (!poll_ingest.error.empty()) reason += "; telemetry not fully stored: " + poll_ingest.error;
  store_.finish(rec.id, state, reason, code, summary, tail);
}

CancelOutcome RunQueue::cancel(std::int64_t id) {
  for (int attempt = 0; attempt < 200; ++attempt) {
    bool signalled = false;
    {
      std::lock_guard lock(mu_);
      auto it = runs_.find(id);
      if (it != runs_.end() && !it->second->done) {
        it->second->cancel = true;
        it->second->cv.notify_all();
        signalled = true;
      }
    }
    if (signalled) {
      try {
        store_.set_cancel_requested(id);
      } catch (const std::exception&) {  // the run ends `cancelled` all the same
      }
      return CancelOutcome::cancelling;
    }
    bool cancelled = false;
    std::optional<std::int64_t> job;
    if (slurm_)
      if (auto rec = store_.get_case(id)) job = rec->slurm_job_id;
    try {
      cancelled = store_.cancel_queued(id, "cancelled while queued");
      if (cancelled && job) {  // pending in Slurm, not followed yet (just after a start)
        const std::string err = slurm_->cancel(*job);
        if (!err.empty())
          std::cerr << "sph-service: case " << id << ": scancel " << *job << ": " << err << "\n";
      }
    } catch (const std::exception&) {
      // The database refuses writes: end it in memory (saved when it can be); the scheduler
      // sees the state from memory and does not start it.
      auto rec = store_.get_case(id);
      if (rec && (rec->state == CaseState::queued || rec->state == CaseState::resuming))
        cancelled = store_.finish(id, CaseState::cancelled, "cancelled while queued",
                                  std::nullopt, std::nullopt, "");
    }
    if (cancelled) return CancelOutcome::cancelled;
    auto rec = store_.get_case(id);
    if (!rec) return CancelOutcome::not_found;
    if (is_terminal(rec->state)) return CancelOutcome::already_finished;
    // Running but not in our table yet/any more: the scheduler is between steps; retry.
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return CancelOutcome::cancelling;
}

ResumeOutcome RunQueue::resume(std::int64_t id, std::string* detail) {
  auto say = [&](ResumeOutcome o, const std::string& text) {
    if (detail) *detail = text;
    return o;
  };
  auto rec = store_.get_case(id);
  if (!rec) return say(ResumeOutcome::not_found, "no such case");
  if (!is_terminal(rec->state))
    return say(ResumeOutcome::active, std::string("the case is ") + to_string(rec->state));
  if (rec->state != CaseState::failed && rec->state != CaseState::cancelled &&
      rec->state != CaseState::interrupted)
    return say(ResumeOutcome::not_resumable,
               std::string("only failed, cancelled or interrupted cases resume; this one is ") +
                   to_string(rec->state));
  // The state is terminal, but its run thread may still be winding up (the state is stored
  // just before the thread gives its ranks back): wait for that, briefly.
  for (int attempt = 0;; ++attempt) {
    {
      std::lock_guard lock(mu_);
      auto it = runs_.find(id);
      if (it == runs_.end() || it->second->done) break;
    }
    if (attempt == 500) return say(ResumeOutcome::active, "its run is still being wound up");
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const auto ck = find_checkpoint(case_dir(id));
  if (!ck) return say(ResumeOutcome::no_checkpoint, "the case has no usable checkpoint");
  if (!store_.begin_resume(id, ck->step, "resumed by request from " + describe(*ck),
                           {CaseState::failed, CaseState::cancelled, CaseState::interrupted}))
    return say(ResumeOutcome::active, "the case changed state; try again");
  wake();
  return say(ResumeOutcome::resuming, "resuming from " + describe(*ck));
}

}  // namespace sph::service
