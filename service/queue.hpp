// The run queue: FIFO over the rank budget, one launcher+monitor thread per running case.
//
// A case runs as `mpirun --allow-run-as-root --oversubscribe -np N ENGINE run DIR/case.json
// --out DIR --quiet` (the two policy flags are the server's, never user input; N is a validated
// integer and every path is server-generated). The monitor thread tails telemetry into the
// store, notices the exit, sweeps the run's session so no engine process is left, and records
// the terminal state.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <thread>

#include "launcher.hpp"
#include "store.hpp"

namespace sph::service {

struct RunnerConfig {
  std::filesystem::path data_dir;  // case folders are data_dir/cases/<id>
  std::filesystem::path engine;
  std::filesystem::path mpirun;
  int max_ranks = 1;
  std::chrono::milliseconds kill_grace{5000};  // TERM -> KILL
  std::chrono::milliseconds poll{100};         // telemetry / exit polling
};

enum class CancelOutcome { cancelled, cancelling, already_finished, not_found };

class RunQueue {
 public:
  RunQueue(Store& store, RunnerConfig cfg);
  ~RunQueue();
  RunQueue(const RunQueue&) = delete;
  RunQueue& operator=(const RunQueue&) = delete;

  // Marks runs that a previous service process left `running` as `interrupted` (terminating
  // their engine processes when they provably are ours: same boot, same process start time),
  // then starts scheduling.
  void start();
  // Stops scheduling; running cases get TERM, then KILL after the grace period, and end as
  // `interrupted`. Idempotent.
  void stop();
  // A case was queued.
  void wake();
  CancelOutcome cancel(std::int64_t id);

  std::filesystem::path case_dir(std::int64_t id) const;
  const RunnerConfig& config() const { return cfg_; }
  int ranks_in_use() const;
  std::size_t running_count() const;

 private:
  struct Run {
    std::int64_t id = 0;
    int ranks = 0;
    Process proc;
    std::atomic<bool> cancel{false};
    std::atomic<bool> shutdown{false};
    std::atomic<bool> done{false};
    std::mutex mu;
    std::condition_variable cv;
    std::thread thread;
  };

  void recover();
  void scheduler_loop();
  void run_case(Run& run, CaseRecord rec);  // the per-run thread
  void reap_finished_locked();

  Store& store_;
  RunnerConfig cfg_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::map<std::int64_t, std::unique_ptr<Run>> runs_;
  int used_ranks_ = 0;
  bool started_ = false;
  bool stopping_ = false;
  bool wake_ = false;
  std::thread scheduler_;
};

}  // namespace sph::service
