#include "queue.hpp"

#include <signal.h>

#include <iostream>
#include <sstream>
#include <vector>

#include "ingest.hpp"
#include "util.hpp"

namespace sph::service {
namespace {

using Clock = std::chrono::steady_clock;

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
    if (it->rfind("sph-engine", 0) == 0) pick = *it;
  if (pick.empty() && !lines.empty()) pick = lines.back();
  if (pick.size() > 300) pick = pick.substr(0, 300) + "...";
  return pick;
}

std::optional<json> read_summary(const std::filesystem::path& dir) {
  auto text = read_file(dir / "summary.json");
  if (!text) return std::nullopt;
  auto j = json::parse(*text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return std::nullopt;
  return j;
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

}  // namespace

RunQueue::RunQueue(Store& store, RunnerConfig cfg) : store_(store), cfg_(std::move(cfg)) {}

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
  for (const CaseRecord& c : store_.cases_in_state(CaseState::running)) {
    std::string reason = "the service restarted while the run was in progress";
    if (c.pgid && c.boot_id && *c.boot_id == boot && !boot.empty()) {
      const auto sid = static_cast<pid_t>(*c.pgid);
      const auto start = process_start_ticks(sid);
      const bool leader_is_ours = start && c.proc_start && *start == *c.proc_start;
      // Without its leader a session id cannot be reused while members hold it, so members
      // of a vanished leader's session are the orphaned ranks of this run.
      const bool orphans = !start && !session_members(sid).empty();
      if (leader_is_ours || orphans) {
        if (leader_is_ours) signal_group(sid, SIGTERM);
        if (!wait_session_empty(sid, cfg_.kill_grace)) signal_session(sid, SIGKILL);
        wait_session_empty(sid, std::chrono::milliseconds(2000));
        reason += "; its orphaned engine processes were terminated";
      }
    }
    const auto dir = case_dir(c.id);
    store_.finish(c.id, CaseState::interrupted, reason, std::nullopt, read_summary(dir),
                  read_file_tail(dir / "stderr.log", 4096));
  }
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
    std::vector<CaseRecord> queued;
    try {
      queued = store_.cases_in_state(CaseState::queued);
    } catch (const std::exception& e) {
      std::cerr << "sph-service: scheduler: " << e.what() << "\n";
    }
    for (CaseRecord& c : queued) {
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
      used_ranks_ += c.ranks;
      auto run = std::make_unique<Run>();
      run->id = c.id;
      run->ranks = c.ranks;
      Run& ref = *run;
      runs_.emplace(c.id, std::move(run));
      ref.thread = std::thread([this, &ref, rec = std::move(c)]() mutable { run_case(ref, std::move(rec)); });
    }
    std::unique_lock lock(mu_);
    cv_.wait_for(lock, std::chrono::seconds(1), [&] { return stopping_ || wake_; });
    wake_ = false;
  }
}

void RunQueue::run_case(Run& run, CaseRecord rec) {
  auto release = [&] {
    {
      std::lock_guard lock(mu_);
      used_ranks_ -= run.ranks;
      wake_ = true;
    }
    run.done = true;
    cv_.notify_all();
  };
  const auto dir = case_dir(rec.id);
  try {
    if (!store_.mark_running(rec.id)) {  // cancelled while we picked it
      release();
      return;
    }
    if (run.cancel || run.shutdown) {
      store_.finish(rec.id, run.shutdown ? CaseState::interrupted : CaseState::cancelled,
                    run.shutdown ? "the service stopped before the run started"
                                 : "cancelled before the engine started",
                    std::nullopt, std::nullopt, "");
      release();
      return;
    }
    LaunchSpec spec;
    spec.argv = {cfg_.mpirun.string(), "--allow-run-as-root", "--oversubscribe",
                 "-np",  std::to_string(rec.ranks),
                 cfg_.engine.string(), "run", (dir / "case.json").string(),
                 "--out", dir.string(), "--quiet"};
    spec.env = {"PATH=/usr/local/bin:/usr/bin:/bin", "HOME=" + dir.string(), "LANG=C.UTF-8",
                "TMPDIR=/tmp"};
    spec.cwd = dir;
    spec.stdout_file = dir / "stdout.log";
    spec.stderr_file = dir / "stderr.log";
    try {
      run.proc = launch(spec);
    } catch (const std::exception& e) {
      store_.finish(rec.id, CaseState::failed, e.what(), std::nullopt, std::nullopt, "");
      release();
      return;
    }
    store_.set_process(rec.id, run.proc.pid, run.proc.pgid, run.proc.start_ticks, boot_id());
  } catch (const std::exception& e) {
    std::cerr << "sph-service: case " << rec.id << ": " << e.what() << "\n";
    release();
    return;
  }

  CaseIngest ingest(store_, rec.id, rec.ranks, dir / "telemetry.ndjson");
  auto poll_ingest = [&] {
    try {
      ingest.poll();
    } catch (const std::exception& e) {
      std::cerr << "sph-service: case " << rec.id << ": ingest: " << e.what() << "\n";
    }
  };
  bool term_sent = false, killed = false;
  Clock::time_point term_at{};
  ExitStatus status;
  for (;;) {
    poll_ingest();
    if (auto st = peek_exit(run.proc.pid)) {
      status = *st;
      break;
    }
    if ((run.cancel || run.shutdown) && !term_sent) {
      signal_group(run.proc.pgid, SIGTERM);  // mpirun forwards TERM to every rank
      term_sent = true;
      term_at = Clock::now();
    }
    if (term_sent && !killed && Clock::now() - term_at >= cfg_.kill_grace) {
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
  poll_ingest();

  const auto summary = read_summary(dir);
  const std::string tail = read_file_tail(dir / "stderr.log", 4096);
  const std::string why = last_line(tail);
  CaseState state;
  std::string reason;
  if (run.shutdown) {
    state = CaseState::interrupted;
    reason = "the service stopped during the run";
  } else if (run.cancel) {
    state = CaseState::cancelled;
    reason = killed ? "cancelled by request (killed after the grace period)"
                    : "cancelled by request";
  } else if (status.exited && status.code == 0) {
    state = CaseState::completed;
    reason = "completed";
  } else if (status.exited && status.code == 3) {
    state = CaseState::unstable;
    reason = "numerically unstable (engine exit code 3)";
  } else if (status.exited && status.code == 2) {
    state = CaseState::failed;
    reason = "the engine refused the case (exit code 2: bad input)";
  } else {
    state = CaseState::failed;
    reason = "the engine failed (" + status.describe() + ")";
  }
  if (state == CaseState::unstable || state == CaseState::failed)
    if (!why.empty()) reason += ": " + why;
  std::optional<int> code;
  if (status.exited) code = status.code;
  try {
    store_.finish(rec.id, state, reason, code, summary, tail);
  } catch (const std::exception& e) {
    std::cerr << "sph-service: case " << rec.id << ": " << e.what() << "\n";
  }
  release();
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
      store_.set_cancel_requested(id);
      return CancelOutcome::cancelling;
    }
    if (store_.cancel_queued(id, "cancelled while queued")) return CancelOutcome::cancelled;
    auto rec = store_.get_case(id);
    if (!rec) return CancelOutcome::not_found;
    if (is_terminal(rec->state)) return CancelOutcome::already_finished;
    // Running but not in our table yet/any more: the scheduler is between steps; retry.
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return CancelOutcome::cancelling;
}

}  // namespace sph::service
