#include "app/run.hpp"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <omp.h>

#include "app/checkpoints.hpp"
#include "app/gauge_output.hpp"
#include "app/kill_hook.hpp"
#include "app/output_errors.hpp"
#include "app/snapshot_output.hpp"
#include "app/summary.hpp"
#include "app/telemetry_output.hpp"
#include "balance/load_balance.hpp"
#include "comm/agree.hpp"
#include "comm/collectives.hpp"
#include "comm/exchange.hpp"
#include "core/cpu_time.hpp"
#include "io/disk.hpp"
#include "io/files.hpp"
#include "physics/solver.hpp"

namespace sph {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// The durable write (tmp, fsync, rename, fsync the folder); a failure is an output error (exit code 4).
void write_json_atomic(const std::filesystem::path& file, const io::json& j) {
  try {
    io::write_file_durable(file, j.dump(2) + '\n');
  } catch (const std::runtime_error& e) {
    throw io::OutputError(e.what());
  }
}

std::string format_duration(double s) {
  if (!std::isfinite(s) || s < 0) return "--:--";
  const long t = std::lround(s);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  return buf;
}

// The CPU time of the rank's SPH work: the main thread's alone on one thread (so an MPI library's
// own threads do not count), the whole process's with the OpenMP threads.
double work_cpu_seconds(int threads) { return threads <= 1 ? thread_cpu_seconds() : process_cpu_seconds(); }

// The output schedule: the next gauge row, snapshot and checkpoint are due at these times.
struct Schedule {
  double next_gauge = 0, next_snap = 0, next_ckpt = 0;
};

// The next time after `t` on the grid of `interval` that starts at `next`.
double advance(double next, double interval, double t) {
  next += interval;
  while (next <= t) next += interval;
  return next;
}

// The run of one case, in the order of the step loop (README "Architecture"): set up the
// decomposition (and balance it), then per step: the outputs due, the step, the agreement on
// stability and the next dt, the load-balance check, the telemetry record; at the end the last
// snapshot and the summary. Each output has its own writer (gauge_output, snapshot_output,
// telemetry_output, checkpoints, summary); the collectives are comm/'s, the balancer balance/'s.
template <int D>
class Runner {
 public:
  Runner(const io::CaseConfig& cfg, const RunOptions& opt)
      : cfg_(cfg),
        opt_(opt),
        comm_(MPI_COMM_WORLD),
        rank_(comm::rank_of(comm_)),
        ranks_(comm::size_of(comm_)),
        solver_(cfg),
        errors_(opt.out),
        gauges_(cfg, comm_, errors_),
        snapshots_(comm_, opt.out, errors_, [this] { check_output(); }),
        telemetry_(cfg, comm_, opt.threads, errors_),
        balance_(cfg, comm_),
        kill_(KillHook::from_env()),
        checkpoints_(cfg, opt, comm_, kill_) {
    if (!opt.restart.empty()) restart_ = checkpoints_.load(solver_, snapshots_);  // before attach: all particles local
    std::array<double, D> lo{}, hi{};
    for (int a = 0; a < D; ++a) {
      lo[a] = solver_.lattice_lo(a);
      hi[a] = solver_.lattice_hi(a);
    }
    // The grid against the ranks and the bounds were checked before the run (io::validate_case).
    std::array<int, D> grid{};
    if (cfg.decomposition_grid.empty()) {
      std::array<double, D> ext{};
      for (int a = 0; a < D; ++a) ext[a] = hi[a] - lo[a];
      grid = comm::auto_grid<D>(ranks_, ext);
    } else {
      for (int a = 0; a < D; ++a) grid[a] = cfg.decomposition_grid[static_cast<std::size_t>(a)];
    }
    comm::Decomposition<D> dec(grid, lo, hi, cfg.decomposition_bounds);
    if (restart_) restore_bounds(restart_->meta, dec);
    else if (ranks_ > 1 && cfg.lb_initial) balance::initial_cut(solver_, dec, solver_.halo_width());
    // Subdomains may be thinner than the halo width (a boundary along a wall): the neighbour
    // sets then reach past the adjacent subdomain, so no particle a rank needs is ever missed.
    if (ranks_ > 1) {
      exchange_.emplace(comm_, std::move(dec), solver_.halo_width(), solver_.lattice().cell);
      // Ranks that share cores (oversubscribed, or threads beyond the cores): the communication
      // layer's wall time no longer stands for its CPU time, so it reads the thread's clock.
      exchange_->set_cpu_timing(comm::cores_shared(comm_, opt_.threads));
      solver_.attach(&*exchange_);
      balance_.start(solver_, *exchange_, restart_.has_value());
      // The next dt from the global maxima the interrupted run had reduced after its last step
      // (one rank computes it from its own state after the sort, as the 1-rank run does).
      if (restart_) solver_.set_global_dt_inputs(restart_->dt_inputs);
    }
  }

  int run() {
    const auto t_start = Clock::now();
    open_outputs();
    tty_ = rank_ == 0 && !opt_.quiet && isatty(STDERR_FILENO);
    Schedule due = initial_schedule();
    std::string status = "completed";
    std::optional<Instability> bad;
    const auto t_loop = Clock::now();
    if (exchange_) phase_base_ = exchange_->phase_seconds();  // the step loop's share only
    double last_progress = -1;
    for (;;) {
      const double t = solver_.time();
      write_outputs_due(due, t);
      if (kill_.kind == KillHook::at_step && solver_.steps() == kill_.at && rank_ == kill_.rank) std::raise(SIGKILL);
      if (t >= cfg_.time_end) break;
      StepTimes st;
      bad = timed_step(st, due);
      totals_.sph += st.sph;
      totals_.cpu += st.cpu;
      totals_.comm += st.comm;
      totals_.lb += st.lb;
      totals_.step += st.wall;
      telemetry_.record(solver_, exchange_ ? &*exchange_ : nullptr, st);
      if (output_failed_) check_output();  // a gauge or telemetry write failed (carried by the step's reduction)
      if (bad) {
        status = "unstable";
        break;
      }
      progress_line(t_loop, last_progress);
    }
    const double loop_s = seconds_since(t_loop);
    if (tty_) std::fprintf(stderr, "\n");
    if (!bad && (cfg_.snapshot_interval == 0 || snapshots_.last_time() != solver_.time())) {
      solver_.release_scratch();  // room for the snapshot's rows
      snapshots_.write(solver_);
    }
    telemetry_.flush(true);
    if (rank_ == 0) gauges_.flush();
    check_output();
    return finish(status, bad, t_start, loop_s);
  }

 private:
  // --- the run's parts, in the order the step loop calls them ---

  // The output folder, case.resolved.json and the open output files (rank 0); every rank stops
  // together when rank 0 cannot write them.
  void open_outputs() {
    if (rank_ == 0) std::filesystem::create_directories(opt_.out);
    comm::barrier(comm_);
    // A fixed dt was checked against io::fixed_dt_bound before the run (io::validate_case).
    if (rank_ == 0) try {
        write_json_atomic(opt_.out / "case.resolved.json", cfg_.resolved);
        // A restart appends to the files load_restart cut back to their sizes at the checkpoint.
        gauges_.open(opt_.out, restart_.has_value());
        snapshots_.open(restart_ ? &restart_->meta.at("xdmf") : nullptr);
        telemetry_.open(opt_.out, restart_.has_value());
        if (!gauges_.good() || !telemetry_.good())
          errors_.note("cannot open gauges.csv or telemetry.ndjson in " + opt_.out.string());
      } catch (const std::exception& e) {
        errors_.note(e.what());
      }
    check_output();
  }

  Schedule initial_schedule() const {
    Schedule due{0, 0, cfg_.checkpoint_interval};
    if (restart_) {
      const io::json& sch = restart_->meta.at("schedule");
      due.next_gauge = sch.at("next_gauge").get<double>();
      due.next_snap = sch.at("next_snapshot").get<double>();
      due.next_ckpt = sch.at("next_checkpoint").get<double>();
      if (cfg_.checkpoint_interval > 0 && due.next_ckpt <= solver_.time())
        due.next_ckpt = solver_.time() + cfg_.checkpoint_interval;
    }
    return due;
  }

  // Which outputs are due at time t (a checkpoint then still waits for a step that rebuilds).
  struct DueNow {
    bool gauges, snapshot, checkpoint;
    bool any() const { return gauges || snapshot || checkpoint; }
  };
  DueNow due_at(const Schedule& due, double t) const {
    return {t >= due.next_gauge - 1e-12, cfg_.snapshot_interval > 0 && t >= due.next_snap - 1e-12,
            cfg_.checkpoint_interval > 0 && t < cfg_.time_end && t >= due.next_ckpt - 1e-12};
  }

  // Gauges, snapshot and checkpoint due at time t.
  void write_outputs_due(Schedule& due, double t) {
    const DueNow now = due_at(due, t);
    if (now.gauges) {
      gauges_.write(solver_);
      due.next_gauge = advance(due.next_gauge, cfg_.gauge_interval, t);
    }
    if (now.snapshot) {
      solver_.release_scratch();  // room for the snapshot's rows
      snapshots_.write(solver_);
      due.next_snap = advance(due.next_snap, cfg_.snapshot_interval, t);
    }
    // A checkpoint holds the state after the outputs due at t, so a restart writes none of them again.
    // It waits for a step that rebuilds the neighbour lists (at most Solver::max_list_age steps):
    // the restart builds them from the same positions, so it sums in the same order.
    if (now.checkpoint && solver_.rebuild_due()) {
      due.next_ckpt = advance(due.next_ckpt, cfg_.checkpoint_interval, t);
      checkpoints_.write(solver_, exchange_ ? &*exchange_ : nullptr, gauges_, telemetry_, snapshots_, due.next_gauge,
                         due.next_snap, due.next_ckpt);
    }
  }

  // One step, its agreement on stability and the next dt, and the balance check, timed.
  std::optional<Instability> timed_step(StepTimes& st, const Schedule& due) {
    const auto comm_wall = [&] { return exchange_ ? exchange_->comm_seconds() : 0.0; };
    const auto comm_cpu = [&] { return exchange_ ? exchange_->comm_cpu_seconds() : 0.0; };
    const double c0 = comm_wall(), cc0 = comm_cpu();
    const double w0 = comm::wall_seconds(), cpu0 = work_cpu_seconds(opt_.threads);
    st.dt = solver_.step();
    // Part of the step: its reduction also carries the next dt, and hides the next step's start
    // when no output comes between.
    const double t = solver_.time();
    std::optional<Instability> bad = global_instability(t < cfg_.time_end && !due_at(due, t).any());
    st.comm = comm_wall() - c0;
    const double wall_s = comm::wall_seconds() - w0;
    st.sph = wall_s - st.comm;
    // CPU time of the SPH work: without the CPU an MPI wait spends spinning, which would make
    // the rank that waits most look the busiest to the cpu_time balancer (Exchange::comm_cpu_seconds:
    // its wall time where each rank has its cores, its thread clock where ranks share them, since
    // there a wait's wall time far exceeds its CPU time). The floor: rounding.
    st.cpu = std::max(0.0, work_cpu_seconds(opt_.threads) - cpu0 - (comm_cpu() - cc0));
    st.lb = bad ? 0.0 : balance_.check(solver_, exchange_ ? &*exchange_ : nullptr, st.sph, st.cpu);
    st.wall = wall_s + st.lb;
    return bad;
  }

  void progress_line(Clock::time_point t_loop, double& last_progress) const {
    if (!tty_) return;
    const double el = seconds_since(t_loop);
    if (el - last_progress <= 0.5) return;
    last_progress = el;
    const double tt = solver_.time(), t_end = cfg_.time_end;
    const double sps = static_cast<double>(solver_.steps()) / std::max(el, 1e-9);
    const double eta = tt > 0 ? el * (t_end - tt) / tt : NAN;
    std::fprintf(stderr, "\r  t = %.4f / %.4f s   %6.1f steps/s   ETA %s   ", tt, t_end, sps, format_duration(eta).c_str());
    std::fflush(stderr);
  }

  // summary.json (rank 0) and the exit code.
  int finish(const std::string& status, const std::optional<Instability>& bad, Clock::time_point t_start, double loop_s) {
    std::optional<std::string> error;
    if (bad) {
      std::ostringstream m;
      m << bad->reason << " at step " << solver_.steps() << ", t = " << solver_.time() << " s, particle "
        << bad->particle << " at (" << bad->position[0] << ", " << bad->position[1];
      if (D == 3) m << ", " << bad->position[2];
      m << ")";
      error = m.str();
    }
    const double critical_path_s = telemetry_.critical_path();
    SummaryInputs<D> in{cfg_, opt_, solver_, exchange_ ? &*exchange_ : nullptr, phase_base_, totals_, t_start, loop_s,
                        telemetry_.seconds(), status, error, snapshots_.written(), nullptr, nullptr, nullptr};
    in.checkpoints = checkpoints_.summary();
    if (restart_)
      in.restart = {{"from", opt_.restart.string()}, {"checkpoint", restart_->entry.file}, {"step", restart_->entry.step},
                    {"time", restart_->entry.time}, {"skipped", restart_->skipped},
                    {"read_time_s", restart_->read_time_s}};
    in.load_balance = balance_.summary(totals_.step > 0 ? totals_.lb / totals_.step : 0.0, critical_path_s);
    const io::json s = summary_json(comm_, in);
    if (rank_ != 0) return bad ? exit_unstable : exit_ok;
    if (error) std::fprintf(stderr, "sph-engine: numerically unstable: %s\n", error->c_str());
    write_json_atomic(opt_.out / "summary.json", s);
    return bad ? exit_unstable : exit_ok;
  }

  // Collective: every rank throws io::OutputError when any rank has an output error.
  void check_output() {
    const std::string message = comm::agree_on_error(comm_, errors_.first());
    if (message.empty()) return;
    telemetry_.abandon();  // the telemetry gather in flight was posted by every rank: complete it first
    throw io::OutputError(message);
  }

  // The first unstable particle over all ranks (lowest global id), the same on every rank.
  // The common case is one reduction per step: it carries the next step's dt inputs and whether
  // any rank found an unstable particle; only then do more reductions name it.
  std::optional<Instability> global_instability(bool next_step_early) {
    auto ins = solver_.check_stability();
    output_failed_ = errors_.any();
    if (ranks_ == 1) return ins;
    const auto dtin = solver_.dt_inputs();
    // ... and the displacement since the neighbour lists were built (whether the next step rebuilds)
    double v[5] = {dtin[0], dtin[1], ins ? 1.0 : 0.0, output_failed_ ? 1.0 : 0.0, solver_.list_displacement()};
    // The reduction is posted, and while it is in flight the next step's first work is done
    // (Solver::begin_next_step: what needs neither it nor halo data), so that a rank that waits
    // for a slower one works meanwhile. Not before an output (it reads the ghosts' values) or the
    // end. Every rank decides alike (nothing local goes into it), and a run that stops here
    // ends it on every rank.
    exchange_->begin_max(v, 5);
    if (next_step_early) solver_.begin_next_step();
    exchange_->end_max();
    if (v[2] != 0.0 || v[3] != 0.0) solver_.drop_next_step();
    solver_.set_global_dt_inputs({v[0], v[1]}, v[4]);
    output_failed_ = v[3] != 0.0;
    if (v[2] == 0.0) return std::nullopt;
    const unsigned long long first = comm::all_min(comm_, ins ? static_cast<unsigned long long>(ins->particle) : ~0ull);
    if (first == ~0ull) return std::nullopt;
    const int root = comm::all_min(comm_, (ins && ins->particle == first) ? rank_ : ranks_);
    char reason[160] = {};
    double pos[3] = {0, 0, 0};
    if (rank_ == root) {
      std::snprintf(reason, sizeof reason, "%s", ins->reason.c_str());
      for (int a = 0; a < 3; ++a) pos[a] = ins->position[a];
    }
    comm::broadcast(comm_, std::span<char>(reason), root);
    comm::broadcast(comm_, std::span<double>(pos), root);
    return Instability{reason, first, {pos[0], pos[1], pos[2]}};
  }

  const io::CaseConfig& cfg_;
  const RunOptions& opt_;
  MPI_Comm comm_;
  int rank_ = 0, ranks_ = 1;
  Solver<D> solver_;
  std::optional<comm::Exchange<D>> exchange_;
  OutputErrors errors_;         // this rank's first failed output write
  bool output_failed_ = false;  // some rank has an output error (agreed by the step's reduction)
  bool tty_ = false;            // rank 0 draws a progress line
  GaugeOutput<D> gauges_;
  SnapshotOutput<D> snapshots_;
  TelemetryOutput<D> telemetry_;
  balance::LoadBalance<D> balance_;
  std::array<double, comm::Exchange<D>::n_phases> phase_base_{};
  RunTotals totals_;
  KillHook kill_;
  Checkpoints<D> checkpoints_;
  std::optional<typename Checkpoints<D>::Restart> restart_;
};

}  // namespace

int run_case(const io::CaseConfig& cfg, const RunOptions& opt) {
  omp_set_num_threads(std::max(opt.threads, 1));
  // The pair passes take their schedule at run time (schedule(runtime): GCC compiles the loop
  // bodies best that way): equal contiguous parts, which keep each thread's neighbours in its own
  // cache (0.92 on 2 threads against 0.89 for dynamic chunks of 64, tests/bench/threads_efficiency.sh),
  // unless OMP_SCHEDULE says otherwise. Every schedule gives the same bits.
  if (std::getenv("OMP_SCHEDULE") == nullptr) omp_set_schedule(omp_sched_static, 0);
  if (cfg.dimension == 2) return Runner<2>(cfg, opt).run();
  return Runner<3>(cfg, opt).run();
}

}  // namespace sph
