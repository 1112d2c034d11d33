// The run queue: FIFO over the rank budget, one launcher+monitor thread per running case.
//
// A case runs as `mpirun --allow-run-as-root --oversubscribe -np N ENGINE run DIR/case.json
// --out DIR --quiet` (the two policy flags are the server's, never user input; N is a validated
// integer and every path is server-generated); a resumed one adds `--restart DIR`. The monitor
// thread tails telemetry into the store, notices the exit or a stall, sweeps the run's session
// so no engine process is left, and records the terminal state. No exception leaves a thread of
// the queue: a run whose supervision fails ends `failed` with the reason.
//
// With the Slurm launcher (slurm_launcher.hpp) every queued case is handed to sbatch at once
// (the rank budget is Slurm's), and the case's thread follows its job instead of a process:
// PENDING keeps it queued (Slurm's reason shown), RUNNING makes it running, the end state maps
// to ours with Slurm's reason kept; cancel is scancel. A service stop leaves the jobs running;
// the next start finds them again by their stored ids and follows them on.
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
#include "slurm_launcher.hpp"
#include "store.hpp"

namespace sph::service {

struct RunnerConfig {
  std::filesystem::path data_dir;  // case folders are data_dir/cases/<id>
  std::filesystem::path engine;
  std::filesystem::path mpirun;
  int max_ranks = 1;
  std::chrono::milliseconds kill_grace{5000};  // TERM -> KILL
  std::chrono::milliseconds poll{100};         // telemetry / exit polling
  // A run whose telemetry.ndjson has not grown for this long is stalled: it is ended (TERM,
  // KILL after the grace) and marked `failed` with the reason. 0: never.
  std::chrono::milliseconds stall_timeout{0};
  bool use_slurm = false;  // --launcher slurm
  SlurmTools slurm_tools;
  SlurmOptions slurm_defaults;  // for cases stored without their own options
  std::chrono::milliseconds slurm_poll{2000};  // squeue period per job
};

// An entry of DIR/checkpoints/latest.json (the engine's restart contract).
struct CheckpointInfo {
  std::int64_t step = 0;
  double time = 0;
  std::string file;  // a name inside DIR/checkpoints/
  std::uint64_t telemetry_bytes = 0, gauges_bytes = 0;
};
// The checkpoint a restart of the run in `case_dir` would use: latest.json's entry, or its
// "previous" one when the newest file is missing or does not end with the format's end magic
// (the engine falls back the same way). std::nullopt when there is none. Never throws.
std::optional<CheckpointInfo> find_checkpoint(const std::filesystem::path& case_dir);

enum class CancelOutcome { cancelled, cancelling, already_finished, not_found };
enum class ResumeOutcome { resuming, not_found, active, not_resumable, no_checkpoint };

class RunQueue {
 public:
  RunQueue(Store& store, RunnerConfig cfg);
  ~RunQueue();
  RunQueue(const RunQueue&) = delete;
  RunQueue& operator=(const RunQueue&) = delete;

  // Recovers the runs a previous service process left `running`: terminates their engine
  // processes when they provably are ours (same boot, same process start time), ingests all
  // the telemetry on disk, then ends each as its summary.json says when it finished while the
  // service was down, else `resuming` when it has a checkpoint, else `interrupted`. Then starts
  // scheduling (resuming cases first, then the queue in FIFO order).
  void start();
  // Stops scheduling; running cases get TERM, then KILL after the grace period, and end
  // `resuming` (relaunched at the next start) when they have a checkpoint, else `interrupted`.
  // Idempotent.
  void stop();
  // A case was queued.
  void wake();
  CancelOutcome cancel(std::int64_t id);
  // A failed, cancelled or interrupted case with a checkpoint -> resuming (then running from
  // the checkpoint); `detail` says why when it is not resumed.
  ResumeOutcome resume(std::int64_t id, std::string* detail = nullptr);

  std::filesystem::path case_dir(std::int64_t id) const;
  const RunnerConfig& config() const { return cfg_; }
  int ranks_in_use() const;
  std::size_t running_count() const;
  // Scheduling passes completed so far (each looks at every queued case once, in FIFO order):
  // a test waits for one that began after some event instead of sleeping.
  std::uint64_t scheduling_passes() const { return passes_.load(); }

 private:
  struct Run {
    std::int64_t id = 0;
    int ranks = 0;
    Process proc;
    bool reaped = true;  // false from launch until its process is reaped (run thread only)
    std::optional<std::int64_t> slurm_job;  // the Slurm job it follows (run thread only)
    std::atomic<bool> cancel{false};
    std::atomic<bool> shutdown{false};
    std::atomic<bool> done{false};
    std::mutex mu;
    std::condition_variable cv;
    std::thread thread;
  };

  void recover();
  void recover_case(const CaseRecord& c, const std::string& boot);
  void scheduler_loop();
  void schedule_once();
  void run_case(Run& run, CaseRecord rec);  // the per-run thread
  void supervise(Run& run, const CaseRecord& rec);        // mpirun on this host
  void supervise_slurm(Run& run, const CaseRecord& rec);  // a Slurm batch job
  void reap_finished_locked();

  Store& store_;
  RunnerConfig cfg_;
  std::unique_ptr<SlurmLauncher> slurm_;  // set with use_slurm
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::map<std::int64_t, std::unique_ptr<Run>> runs_;
  int used_ranks_ = 0;
  bool started_ = false;
  bool stopping_ = false;
  bool wake_ = false;
  std::atomic<std::uint64_t> passes_{0};
  std::thread scheduler_;
};

}  // namespace sph::service
