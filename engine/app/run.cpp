#include "app/run.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <cstring>
#include <cerrno>
#include <fstream>
#include <iomanip>
#include <sstream>

#include <mpi.h>
#include <omp.h>

#include "app/gauges.hpp"
#include "physics/case_warnings.hpp"
#include "balance/balancer.hpp"
#include "comm/agree.hpp"
#include "comm/exchange.hpp"
#include "core/cpu_time.hpp"
#include "io/checkpoint.hpp"
#include "io/disk.hpp"
#include "io/snapshot.hpp"
#include "physics/solver.hpp"

namespace sph {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

std::string snapshot_name(int index) {
  std::ostringstream s;
  s << "particles_" << std::setw(5) << std::setfill('0') << index << ".h5";
  return s.str();
}

// The durable write (io/files.hpp: tmp, fsync, rename, fsync the folder); a failure is an output error (exit code 4).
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

// Combine gauge partials of all ranks on rank 0: counts add, maxima take the max, ExactSums add
// exactly, so the result does not depend on the decomposition.
void reduce_partials(GaugePartials& gp, MPI_Comm comm) {
  for (auto& h : gp.hist) {
    std::vector<long> c(h.count.size());
    std::vector<double> m(h.max_coord.size());
    MPI_Allreduce(h.count.data(), c.data(), static_cast<int>(c.size()), MPI_LONG, MPI_SUM, comm);
    MPI_Allreduce(h.max_coord.data(), m.data(), static_cast<int>(m.size()), MPI_DOUBLE, MPI_MAX, comm);
    h.count = c;
    h.max_coord = m;
  }
  int size = 1;
  MPI_Comm_size(comm, &size);
  for (auto* sums : {&gp.num, &gp.den, &gp.solid_f, &gp.solid_torque}) {
    std::vector<std::uint64_t> lo(sums->size());
    std::vector<std::int64_t> hi(sums->size());
    for (std::size_t k = 0; k < sums->size(); ++k) {
      lo[k] = (*sums)[k].lo();
      hi[k] = (*sums)[k].hi();
    }
    std::vector<std::uint64_t> all_lo(lo.size() * static_cast<std::size_t>(size));
    std::vector<std::int64_t> all_hi(hi.size() * static_cast<std::size_t>(size));
    MPI_Allgather(lo.data(), static_cast<int>(lo.size()), MPI_UINT64_T, all_lo.data(), static_cast<int>(lo.size()),
                  MPI_UINT64_T, comm);
    MPI_Allgather(hi.data(), static_cast<int>(hi.size()), MPI_INT64_T, all_hi.data(), static_cast<int>(hi.size()),
                  MPI_INT64_T, comm);
    for (std::size_t k = 0; k < sums->size(); ++k) {
      ExactSum t;
      for (int r = 0; r < size; ++r) {
        const std::size_t at = static_cast<std::size_t>(r) * sums->size() + k;
        t.add(ExactSum::from_words(all_lo[at], all_hi[at]));
      }
      (*sums)[k] = t;
    }
  }
}

long peak_rss_kib() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss;
}

template <int D>
class Runner {
 public:
  Runner(const io::CaseConfig& cfg, const RunOptions& opt) : cfg_(cfg), opt_(opt), solver_(cfg) {
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &ranks_);
    parse_kill_hook();
    if (!opt.restart.empty()) load_restart();  // before attach: every particle is still local
    std::array<double, D> lo{}, hi{};
    for (int a = 0; a < D; ++a) {
      lo[a] = solver_.lattice_lo(a);
      hi[a] = solver_.lattice_hi(a);
    }
    // The grid against the ranks and the bounds were checked before the run (io::validate_run).
    std::array<int, D> grid{};
    if (cfg.decomposition_grid.empty()) {
      std::array<double, D> ext{};
      for (int a = 0; a < D; ++a) ext[a] = hi[a] - lo[a];
      grid = comm::auto_grid<D>(ranks_, ext);
    } else {
      for (int a = 0; a < D; ++a) grid[a] = cfg.decomposition_grid[static_cast<std::size_t>(a)];
    }
    comm::Decomposition<D> dec(grid, lo, hi, cfg.decomposition_bounds);
    if (restart_) restore_bounds(dec);
    // Subdomains may be thinner than the halo width (a boundary along a wall): the neighbour
    // sets then reach past the adjacent subdomain, so no particle a rank needs is ever missed.
    const double halo = solver_.halo_width();
    if (ranks_ > 1) {
      exchange_.emplace(MPI_COMM_WORLD, std::move(dec), halo, solver_.lattice().cell);
      solver_.attach(&*exchange_);
      rules_ = {solver_.params().dx, halo, cfg.lb_tolerance, true};
      if (cfg.lb_initial && !restart_) initial_balance();
      rules_.sum_columns = cfg.lb_measure == "particles";
      // The next dt from the global maxima the interrupted run had reduced after its last step
      // (one rank computes it from its own state after the sort, as the 1-rank run does).
      if (restart_) solver_.set_global_dt_inputs(restart_->dt_inputs);
    }
  }

  // The load of this rank by the case's measure: calculation particles N_f + N_w + N_in + N_ip
  // (seed eq. 12), or the SPH time of the last step (eqs. 13-14), as wall or CPU time.
  double local_load(const std::string& measure, double sph_s, double cpu_s) const {
    if (measure == "time") return sph_s;
    if (measure == "cpu_time") return cpu_s;
    return static_cast<double>(solver_.fluid_index().size() + 2 * solver_.ghost_index().size() +
                               exchange_->halo_count());
  }

  std::vector<double> all_loads(double mine) const {
    std::vector<double> all(static_cast<std::size_t>(ranks_));
    MPI_Allgather(&mine, 1, MPI_DOUBLE, all.data(), 1, MPI_DOUBLE, MPI_COMM_WORLD);
    return all;
  }

  // Before the first step: boundary iterations without advancing the physics, by particle count,
  // until E_max < e_d (at most 1000). No particle moves, so every move is one spacing.
  void initial_balance() {
    for (initial_iterations_ = 0; initial_iterations_ < 1000; ++initial_iterations_) {
      const auto loads = all_loads(local_load("particles", 0, 0));
      initial_e_max_ = balance::imbalance(loads);
      if (initial_e_max_ < cfg_.lb_tolerance) break;
      comm::Decomposition<D> dec = exchange_->decomposition();
      if (!balance::rebalance(dec, loads, rules_)) break;
      exchange_->set_decomposition(dec);
      solver_.reshuffle();
    }
  }

  // Every load_balance.interval steps: measure, record E_max, move boundaries by the reference
  // distances of the particles that crossed since the last check. One allgather carries each
  // rank's load and its crossings. Returns seconds.
  double balance_check(double sph_s, double cpu_s) {
    if (!exchange_ || cfg_.lb_measure == "none") return 0.0;
    // The time measures are summed over the steps since the last check, not one step's.
    lb_sph_s_ += sph_s;
    lb_cpu_s_ += cpu_s;
    if (solver_.steps() % cfg_.lb_interval != 0) return 0.0;
    const double t0 = MPI_Wtime();
    constexpr int w = 1 + 2 * D;
    std::array<double, w> mine{};
    mine[0] = local_load(cfg_.lb_measure, lb_sph_s_, lb_cpu_s_);
    lb_sph_s_ = lb_cpu_s_ = 0.0;
    const auto crossed = exchange_->take_crossings();
    std::copy(crossed.begin(), crossed.end(), mine.begin() + 1);
    std::vector<double> all(static_cast<std::size_t>(ranks_ * w));
    MPI_Allgather(mine.data(), w, MPI_DOUBLE, all.data(), w, MPI_DOUBLE, MPI_COMM_WORLD);
    std::vector<double> loads(static_cast<std::size_t>(ranks_));
    balance::Crossings<D> cross;
    if (cfg_.lb_step == "crossing") cross.resize(static_cast<std::size_t>(ranks_));
    for (std::size_t r = 0; r < loads.size(); ++r) {
      loads[r] = all[r * w];
      if (!cross.empty()) std::copy_n(all.begin() + static_cast<std::ptrdiff_t>(r * w + 1), 2 * D, cross[r].begin());
    }
    e_max_.push_back(balance::imbalance(loads));
    comm::Decomposition<D> dec = exchange_->decomposition();
    if (e_max_.back() > cfg_.lb_tolerance && balance::rebalance(dec, loads, rules_, cross))
      exchange_->set_decomposition(dec);
    return MPI_Wtime() - t0;
  }

  int run() {
    const auto t_start = Clock::now();
    if (rank_ == 0) std::filesystem::create_directories(opt_.out);
    MPI_Barrier(MPI_COMM_WORLD);
    // A fixed dt was checked against io::fixed_dt_bound before the run (io::validate_run).
    if (rank_ == 0) try {
      write_json_atomic(opt_.out / "case.resolved.json", cfg_.resolved);
      // A restart appends to the files load_restart cut back to their sizes at the checkpoint.
      const auto mode = std::ios::out | (restart_ ? std::ios::app : std::ios::trunc);
      gauges_.open(opt_.out / "gauges.csv", mode);
      gauges_ << std::setprecision(9);
      if (!restart_) {
        gauges_ << "t";
        for (const auto& g : cfg_.gauges) gauges_ << ',' << g.name;
        for (const auto& name : solid_gauge_names(cfg_.solids, D)) gauges_ << ',' << name;
        gauges_ << '\n';
      }
      std::vector<std::pair<std::string, int>> fields = {{"position", D}, {"velocity", D}, {"density", 1}, {"pressure", 1}};
      xdmf_.emplace(opt_.out / "particles.xdmf", D, fields);
      if (restart_)
        for (const io::json& e : restart_->meta.at("xdmf"))
          if (std::filesystem::exists(opt_.out / e.at(0).get<std::string>())) add_xdmf({e.at(0).get<std::string>(), e.at(1).get<double>(), e.at(2).get<std::uint64_t>()});
      telemetry_.open(opt_.out / "telemetry.ndjson", mode);
      if (!gauges_ || !telemetry_) output_error_ = "cannot open gauges.csv or telemetry.ndjson in " + opt_.out.string();
    } catch (const std::exception& e) {
      output_error_ = e.what();
    }
    check_output();  // every rank stops together when rank 0 cannot write its outputs

    const bool tty = rank_ == 0 && !opt_.quiet && isatty(STDERR_FILENO);
    const double t_end = cfg_.time_end;
    double next_gauge = 0, next_snap = 0, next_ckpt = cfg_.checkpoint_interval;
    if (restart_) {
      const io::json& sch = restart_->meta.at("schedule");
      next_gauge = sch.at("next_gauge").get<double>();
      next_snap = sch.at("next_snapshot").get<double>();
      next_ckpt = sch.at("next_checkpoint").get<double>();
      if (cfg_.checkpoint_interval > 0 && next_ckpt <= solver_.time()) next_ckpt = solver_.time() + cfg_.checkpoint_interval;
    }
    std::string status = "completed";
    std::optional<Instability> bad;
    const auto t_loop = Clock::now();
    if (exchange_) phase_base_ = exchange_->phase_seconds();  // the step loop's share only
    double last_progress = -1;
    for (;;) {
      const double t = solver_.time();
      if (t >= next_gauge - 1e-12) {
        write_gauges();
        next_gauge += cfg_.gauge_interval;
        while (next_gauge <= t) next_gauge += cfg_.gauge_interval;
      }
      if (cfg_.snapshot_interval > 0 && t >= next_snap - 1e-12) {
        write_snapshot();
        next_snap += cfg_.snapshot_interval;
        while (next_snap <= t) next_snap += cfg_.snapshot_interval;
      }
      // A checkpoint holds the state after the outputs due at t, so a restart writes none of them again.
      // It waits for a step that rebuilds the neighbour lists (at most Solver::max_list_age steps):
      // the restart builds them from the same positions, so it sums in the same order.
      if (cfg_.checkpoint_interval > 0 && t < t_end && t >= next_ckpt - 1e-12 && solver_.rebuild_due()) {
        next_ckpt += cfg_.checkpoint_interval;
        while (next_ckpt <= t) next_ckpt += cfg_.checkpoint_interval;
        write_checkpoint(next_gauge, next_snap, next_ckpt);
      }
      if (kill_ == Kill::at_step && solver_.steps() == kill_step_ && rank_ == kill_rank_) std::raise(SIGKILL);
      if (t >= t_end) break;
      const auto comm_wall = [&] { return exchange_ ? exchange_->comm_seconds() : 0.0; };
      const auto comm_cpu = [&] { return exchange_ ? exchange_->comm_cpu_seconds() : 0.0; };
      const double c0 = comm_wall(), cc0 = comm_cpu();
      const double w0 = MPI_Wtime(), cpu0 = work_cpu_seconds(opt_.threads);
      const double dt = solver_.step();
      bad = global_instability();  // part of the step: its reduction also carries the next dt
      const double comm_s = comm_wall() - c0;
      const double wall_s = MPI_Wtime() - w0;
      // CPU time of the SPH work: without the CPU an MPI wait spends spinning, which would make
      // the rank that waits most look the busiest to the cpu_time balancer.
      const double cpu_s = work_cpu_seconds(opt_.threads) - cpu0 - (comm_cpu() - cc0);
      const double lb_s = bad ? 0.0 : balance_check(wall_s - comm_s, cpu_s);
      step_record(dt, wall_s - comm_s, cpu_s, comm_s, lb_s, wall_s + lb_s);
      if (output_failed_) check_output();  // a gauge or telemetry write failed (carried by the step's reduction)
      if (bad) {
        status = "unstable";
        break;
      }
      if (tty) {
        const double el = seconds_since(t_loop);
        if (el - last_progress > 0.5) {
          last_progress = el;
          const double tt = solver_.time();
          const double sps = static_cast<double>(solver_.steps()) / std::max(el, 1e-9);
          const double eta = tt > 0 ? el * (t_end - tt) / tt : NAN;
          std::fprintf(stderr, "\r  t = %.4f / %.4f s   %6.1f steps/s   ETA %s   ", tt, t_end, sps,
                       format_duration(eta).c_str());
          std::fflush(stderr);
        }
      }
    }
    const double loop_s = seconds_since(t_loop);
    if (tty) std::fprintf(stderr, "\n");
    if (!bad && (cfg_.snapshot_interval == 0 || last_snap_time_ != solver_.time())) write_snapshot();
    telemetry_flush(true);
    if (rank_ == 0) {
      gauges_.flush();
      note_stream(gauges_, "gauges.csv");
    }
    check_output();

    const int ranks = ranks_;
    const double steps = static_cast<double>(std::max<std::int64_t>(solver_.steps(), 1));
    // Per-rank totals, gathered to rank 0.
    // Per rank: SPH, comm and CPU totals, fluid particles, then the comm time by phase.
    using Ex = comm::Exchange<D>;
    constexpr int nv = 4 + Ex::n_phases;
    double mine[nv] = {sph_total_, comm_total_, cpu_total_, static_cast<double>(solver_.fluid_index().size())};
    for (int p = 0; p < Ex::n_phases; ++p) mine[4 + p] = exchange_ ? exchange_->phase_seconds()[p] - phase_base_[p] : 0.0;
    std::vector<double> all(nv * static_cast<std::size_t>(ranks));
    MPI_Gather(mine, nv, MPI_DOUBLE, all.data(), nv, MPI_DOUBLE, 0, MPI_COMM_WORLD);
    long lost = static_cast<long>(solver_.lost()), lost_all = 0;
    MPI_Reduce(&lost, &lost_all, 1, MPI_LONG, MPI_SUM, 0, MPI_COMM_WORLD);
    unsigned long long refl = solver_.wall_reflections(), refl_all = 0;
    MPI_Reduce(&refl, &refl_all, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, 0, MPI_COMM_WORLD);
    unsigned long long exc = solver_.density_excursions(), exc_all = 0;
    MPI_Reduce(&exc, &exc_all, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, 0, MPI_COMM_WORLD);
    unsigned long long cross = solver_.solid_crossings(), cross_all = 0;
    MPI_Reduce(&cross, &cross_all, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, 0, MPI_COMM_WORLD);
    unsigned long long reverts = solver_.solid_shift_reverts(), reverts_all = 0;
    MPI_Reduce(&reverts, &reverts_all, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, 0, MPI_COMM_WORLD);
    // Telemetry cost: the largest time and the largest share of any rank's step time.
    double tel_max[2] = {0, 0};
    {
      const double mine_tel[2] = {telemetry_total_, step_total_ > 0 ? telemetry_total_ / step_total_ : 0.0};
      MPI_Reduce(mine_tel, tel_max, 2, MPI_DOUBLE, MPI_MAX, 0, MPI_COMM_WORLD);
    }
    const double critical_path_s = critical_path();
    const double loop_max = [&] {
      double v = loop_s, m = 0;
      MPI_Reduce(&v, &m, 1, MPI_DOUBLE, MPI_MAX, 0, MPI_COMM_WORLD);
      return m;
    }();
    if (rank_ != 0) return bad ? exit_unstable : exit_ok;
    io::json per_rank = io::json::array();
    for (int r = 0; r < ranks; ++r) {
      const double* v = &all[nv * static_cast<std::size_t>(r)];
      io::json phases = io::json::object();
      for (int p = 0; p < Ex::n_phases; ++p) phases[Ex::phase_name(p)] = v[4 + p];
      per_rank.push_back({{"rank", r}, {"sph_time", v[0]}, {"comm_time", v[1]}, {"sph_cpu", v[2]},
                          {"n_fluid", static_cast<long>(v[3])}, {"comm_phases", phases}});
    }
    io::json s;
    s["per_rank"] = per_rank;
    s["status"] = status;
    s["steps"] = solver_.steps();
    s["sim_time"] = solver_.time();
    s["wall_time_s"] = seconds_since(t_start);
    s["step_loop_time_s"] = loop_max;
    s["ranks"] = ranks;
    s["threads_per_rank"] = opt_.threads;
    s["neighbour_list_builds"] = solver_.list_builds();
    s["n_fluid"] = solver_.n_fluid();
    s["n_wall"] = solver_.n_ghost();
    s["n_interp"] = solver_.n_ghost();
    // cores: ranks x threads per rank
    s["core_us_per_particle_step"] =
        loop_max * ranks * opt_.threads * 1e6 / (static_cast<double>(solver_.n_fluid()) * steps);
    s["peak_rss_mib"] = static_cast<double>(peak_rss_kib()) / 1024.0;
    s["wall_reflections"] = refl_all;
    s["density_excursions"] = exc_all;
    s["solid_crossings"] = cross_all;
    s["n_solid_ghosts"] = solver_.n_solid_ghosts();
    s["solid_shift_reverts"] = reverts_all;  // shifts into a solid, undone (issue 14)
    s["body_wall_contacts"] = solver_.body_wall_contacts();  // free bodies stopped at a tank wall (issue 14)
    s["lost_particles"] = lost_all;
    s["snapshots"] = snapshots_;
    s["checkpoints"] = {{"interval", cfg_.checkpoint_interval}, {"written", ckpt_count_}, {"bytes", ckpt_bytes_},
                        {"write_time_s", ckpt_time_}, {"max_write_time_s", ckpt_time_max_}};
    if (restart_)
      s["restart"] = {{"from", opt_.restart.string()}, {"checkpoint", restart_->entry.file}, {"step", restart_->entry.step},
                      {"time", restart_->entry.time}, {"skipped", restart_->skipped},
                      {"read_time_s", restart_->read_time_s}};
    if (bad) {
      std::ostringstream m;
      m << bad->reason << " at step " << solver_.steps() << ", t = " << solver_.time() << " s, particle "
        << bad->particle << " at (" << bad->position[0] << ", " << bad->position[1];
      if (D == 3) m << ", " << bad->position[2];
      m << ")";
      s["error"] = m.str();
      std::fprintf(stderr, "sph-engine: numerically unstable: %s\n", m.str().c_str());
    }
    {
      // E_max after the initial transient: the first 10 % of the checks are left out.
      const std::size_t skip = e_max_.size() / 10;
      double sum = 0, mx = 0;
      for (std::size_t k = skip; k < e_max_.size(); ++k) {
        sum += e_max_[k];
        mx = std::max(mx, e_max_[k]);
      }
      const std::size_t n = e_max_.size() - skip;
      io::json lb;
      lb["measure"] = cfg_.lb_measure;
      lb["checks"] = e_max_.size();
      lb["e_max_mean"] = n ? sum / static_cast<double>(n) : 0.0;
      lb["e_max_max"] = mx;
      lb["check_time_share"] = step_total_ > 0 ? lb_total_ / step_total_ : 0.0;
      lb["critical_path_s"] = critical_path_s;
      lb["initial_iterations"] = initial_iterations_;
      lb["initial_e_max"] = initial_e_max_;
      s["load_balance"] = lb;
      io::json tel;
      tel["interval"] = cfg_.telemetry_interval;
      tel["records"] = solver_.steps() / cfg_.telemetry_interval;
      tel["time_s"] = tel_max[0];
      tel["share_of_step_time"] = tel_max[1];
      s["telemetry"] = tel;
    }
    s["warnings"] = io::json::array();  // physics::case_warnings, as the engine printed them at the start
    for (const auto& w : physics::case_warnings(cfg_)) s["warnings"].push_back({{"path", w.path}, {"message", w.message}});
    s["resolved_case"] = cfg_.resolved;
    write_json_atomic(opt_.out / "summary.json", s);
    return bad ? exit_unstable : exit_ok;
  }

 private:
  void write_gauges() {
    GaugePartials gp = gauge_partials(solver_, cfg_.gauges);
    if (ranks_ > 1) reduce_partials(gp, MPI_COMM_WORLD);
    if (rank_ != 0) return;
    const auto v = gauge_values(gp, cfg_.gauges, solver_.params().dx);
    gauges_ << solver_.time();
    for (const double x : v) gauges_ << ',' << x;
    for (const double x : solid_gauge_values(gp, solver_)) gauges_ << ',' << x;
    gauges_ << '\n';
    gauges_.flush();  // a row per gauge interval, on disk at once: the service serves gauges live
    note_stream(gauges_, "gauges.csv");
  }

  // Output failures: rank 0 writes gauges, telemetry, the XDMF index and the JSON files; a failed
  // write is kept in output_error_ and carried to every rank by the next agreement (the step's
  // reduction, or check_output before a snapshot and at the end), and then all ranks stop together
  // with io::OutputError (exit code 4) instead of leaving the others in a collective call.
  void note_stream(const std::ostream& s, const char* file) {
    if (!s && output_error_.empty())
      output_error_ = std::string("cannot write ") + file + " in " + opt_.out.string() + " (" + std::strerror(errno) + ")";
  }

  // Collective: every rank throws io::OutputError when any rank has an output error.
  void check_output() {
    const std::string message = comm::agree_on_error(MPI_COMM_WORLD, output_error_);
    if (message.empty()) return;
    // The telemetry gather in flight was posted by every rank: complete it before leaving.
    MPI_Wait(&tel_flight_.req, MPI_STATUS_IGNORE);
    throw io::OutputError(message);
  }

  void write_snapshot() {
    // Local rows: every fluid particle this rank holds (lost ones too), at row = global id.
    const std::size_t n = solver_.size();
    std::vector<std::uint64_t> ids;
    std::vector<double> pos, vel, rho, pres;
    ids.reserve(solver_.n_fluid());
    for (std::size_t i = 0; i < n; ++i) {
      if (solver_.is_ghost(i) || !solver_.owned(i)) continue;
      ids.push_back(solver_.gid(i));
      for (int a = 0; a < D; ++a) pos.push_back(solver_.x()[a][i]);
      for (int a = 0; a < D; ++a) vel.push_back(solver_.u()[a][i]);
      rho.push_back(solver_.rho()[i]);
      pres.push_back(solver_.pressure()[i]);
    }
    io::SnapshotHeader h{solver_.time(), solver_.steps(), D, solver_.n_fluid()};
    const std::string name = snapshot_name(snapshots_);
    // Free space for the whole file, decided by all ranks before the collective write: a parallel
    // HDF5 write that runs out of space can leave the ranks waiting in H5Fclose.
    if (rank_ == 0 && output_error_.empty())
      output_error_ = io::check_free_space(opt_.out, io::snapshot_bytes(solver_.n_fluid(), D), name);
    check_output();
    try {
      io::write_snapshot(opt_.out / name, MPI_COMM_WORLD, h, ids,
                         {{"position", D, pos}, {"velocity", D, vel}, {"density", 1, rho}, {"pressure", 1, pres}});
    } catch (const std::runtime_error& e) {  // thrown on every rank together (write_snapshot agrees)
      output_error_ = e.what();
      check_output();
    }
    if (rank_ == 0) try {
      add_xdmf({name, solver_.time(), solver_.n_fluid()});
    } catch (const std::exception& e) {
      if (output_error_.empty()) output_error_ = e.what();
    }
    ++snapshots_;
    last_snap_time_ = solver_.time();
  }

  void add_xdmf(const io::XdmfSeries::Entry& e) {
    xdmf_->add(e);
    xdmf_entries_.push_back(e);
  }

  // --- checkpoint and restart ---
  // Test hook SPH_TEST_KILL=step:S[@R] | checkpoint:K[@R]: rank R (default 0) kills itself with
  // SIGKILL at the top of the loop after step S, or in the middle of the K-th checkpoint this
  // process writes (rank 0: with half of ckpt_S.bin.tmp written), as a `kill -9` then would.
  enum class Kill { none, at_step, in_checkpoint };
  void parse_kill_hook() {
    const char* k = std::getenv("SPH_TEST_KILL");
    if (!k || !*k) return;
    const std::string v = k;
    const auto colon = v.find(':'), at = v.find('@');
    const std::string where = v.substr(0, colon);
    kill_ = where == "step" ? Kill::at_step : where == "checkpoint" ? Kill::in_checkpoint : Kill::none;
    if (kill_ == Kill::none || colon == std::string::npos) throw std::invalid_argument("SPH_TEST_KILL: " + v);
    kill_step_ = std::stoll(v.substr(colon + 1, at == std::string::npos ? std::string::npos : at - colon - 1));
    if (at != std::string::npos) kill_rank_ = std::stoi(v.substr(at + 1));
  }

  static void bcast_string(std::string& s) {
    unsigned long long n = s.size();
    MPI_Bcast(&n, 1, MPI_UNSIGNED_LONG_LONG, 0, MPI_COMM_WORLD);
    s.resize(n);
    MPI_Bcast(s.data(), static_cast<int>(n), MPI_CHAR, 0, MPI_COMM_WORLD);
  }

  static void bcast_doubles(std::vector<double>& v) {
    unsigned long long n = v.size();
    MPI_Bcast(&n, 1, MPI_UNSIGNED_LONG_LONG, 0, MPI_COMM_WORLD);
    v.resize(n);
    constexpr std::size_t chunk = std::size_t{1} << 28;
    for (std::size_t at = 0; at < n; at += chunk)
      MPI_Bcast(v.data() + at, static_cast<int>(std::min<std::size_t>(chunk, n - at)), MPI_DOUBLE, 0, MPI_COMM_WORLD);
  }

  // Collective. Writes OUT/checkpoints/ckpt_S.bin, then latest.json naming it and the previous one,
  // then removes older ones. Every piece of state the steps to come read: the fluid particles by
  // global id (Solver::pack_restart), time and step, the next dt's global maxima, the output
  // schedule, the counters of the summary, and the subdomain bounds (results do not depend on
  // them, the balancer's work does). The telemetry batches are drained and gauges.csv flushed
  // first, and both fsynced, so the byte sizes in latest.json are what a restart keeps.
  void write_checkpoint(double next_gauge, double next_snap, double next_ckpt) {
    namespace fs = std::filesystem;
    const double t0 = MPI_Wtime();
    const std::int64_t step = solver_.steps();
    const bool kill_here = kill_ == Kill::in_checkpoint && ckpt_count_ + 1 == kill_step_ && rank_ == kill_rank_;
    if (kill_here && rank_ != 0) std::raise(SIGKILL);
    constexpr int rs = Solver<D>::restart_record_size;
    std::vector<unsigned long long> ids;
    std::vector<double> rec;
    for (std::size_t i = 0; i < solver_.size(); ++i) {
      if (solver_.is_ghost(i) || !solver_.owned(i)) continue;
      ids.push_back(solver_.gid(i));
      rec.resize(rec.size() + rs);
      solver_.pack_restart(i, &rec[rec.size() - rs]);
    }
    int n = static_cast<int>(ids.size());
    std::vector<int> counts(static_cast<std::size_t>(ranks_)), displ(counts.size()), rcounts(counts.size()),
        rdispl(counts.size());
    MPI_Gather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, MPI_COMM_WORLD);
    std::size_t total = 0;
    for (std::size_t r = 0; r < counts.size(); ++r) {
      displ[r] = static_cast<int>(total);
      rcounts[r] = counts[r] * rs;
      rdispl[r] = static_cast<int>(total) * rs;
      total += static_cast<std::size_t>(counts[r]);
    }
    std::vector<unsigned long long> all_ids(rank_ == 0 ? total : 0);
    std::vector<double> all_rec(rank_ == 0 ? total * rs : 0);
    MPI_Gatherv(ids.data(), n, MPI_UNSIGNED_LONG_LONG, all_ids.data(), counts.data(), displ.data(),
                MPI_UNSIGNED_LONG_LONG, 0, MPI_COMM_WORLD);
    MPI_Gatherv(rec.data(), n * rs, MPI_DOUBLE, all_rec.data(), rcounts.data(), rdispl.data(), MPI_DOUBLE, 0,
                MPI_COMM_WORLD);
    // The inputs of the next dt as the step loop reduced them (global maxima), and the counters.
    const auto dtin = solver_.dt_inputs();
    double dt_max[2] = {0, 0};
    MPI_Reduce(dtin.data(), dt_max, 2, MPI_DOUBLE, MPI_MAX, 0, MPI_COMM_WORLD);
    unsigned long long counters[3] = {solver_.wall_reflections(), solver_.density_excursions(), solver_.solid_crossings()},
                       sums[3] = {0, 0, 0};
    MPI_Reduce(counters, sums, 3, MPI_UNSIGNED_LONG_LONG, MPI_SUM, 0, MPI_COMM_WORLD);
    io::json dec_json;
    if (exchange_) {
      comm::Decomposition<D> dec = exchange_->decomposition();
      const auto& g = dec.grid();
      dec_json["grid"] = std::vector<int>(g.begin(), g.end());
      dec_json["x"] = dec.x_bounds();
      for (int c = 0; c < g[0]; ++c) dec_json["y"].push_back(dec.y_bounds(c));
      if constexpr (D == 3)
        for (int st = 0; st < g[0] * g[1]; ++st) dec_json["z"].push_back(dec.z_bounds(st));
    }
    telemetry_flush(true);
    tel_flight_ = TelemetryBatch{};
    std::string error;
    if (rank_ == 0) {
      try {
        io::CheckpointData data;
        data.record_size = rs;
        data.records.assign(solver_.n_fluid() * rs, 0.0);
        std::vector<std::uint8_t> seen(solver_.n_fluid(), 0);
        for (std::size_t k = 0; k < total; ++k) {
          const auto id = static_cast<std::size_t>(all_ids[k]);
          if (id >= seen.size() || seen[id]) throw std::runtime_error("particle " + std::to_string(id) + " held twice");
          seen[id] = 1;
          std::copy_n(&all_rec[k * rs], rs, &data.records[id * rs]);
        }
        if (total != solver_.n_fluid())
          throw std::runtime_error(std::to_string(total) + " fluid particles held, the case has " + std::to_string(solver_.n_fluid()));
        io::json xd = io::json::array();
        for (const auto& e : xdmf_entries_) xd.push_back({e.h5_name, e.time, e.n_global});
        data.meta = {{"step", step},
                     {"time", solver_.time()},
                     {"dimension", D},
                     {"n_fluid", solver_.n_fluid()},
                     {"ranks", ranks_},
                     {"case", io::checkpoint_fingerprint(cfg_.resolved)},
                     {"dt_inputs", {dt_max[0], dt_max[1]}},
                     {"counters", {{"wall_reflections", sums[0]}, {"density_excursions", sums[1]}, {"solid_crossings", sums[2]}}},
                     {"schedule", {{"next_gauge", next_gauge}, {"next_snapshot", next_snap}, {"next_checkpoint", next_ckpt},
                                   {"snapshots", snapshots_}, {"last_snapshot_time", last_snap_time_}}},
                     {"xdmf", xd},
                     {"bodies", bodies_json()},
                     {"decomposition", dec_json}};
        gauges_.flush();
        telemetry_.flush();
        if (!gauges_ || !telemetry_) throw std::runtime_error("cannot write gauges.csv or telemetry.ndjson");
        io::fsync_path(opt_.out / "gauges.csv");
        io::fsync_path(opt_.out / "telemetry.ndjson");
        const fs::path dir = opt_.out / "checkpoints";
        if (fs::create_directories(dir)) io::fsync_path(opt_.out);  // the folder's own entry, once
        char name[40];
        std::snprintf(name, sizeof name, "ckpt_%010lld.bin", static_cast<long long>(step));
        io::CheckpointEntry entry{step, solver_.time(), name, fs::file_size(opt_.out / "telemetry.ndjson"),
                                  fs::file_size(opt_.out / "gauges.csv")};
        const std::string bytes = io::encode_checkpoint(data);
        // A full disk: refused before the write (the previous checkpoint stays the usable one).
        if (const std::string full = io::check_free_space(dir, bytes.size(), name); !full.empty()) throw io::OutputError(full);
        if (kill_here) {
          std::ofstream half(dir / (std::string(name) + ".tmp"), std::ios::binary);
          half.write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
          half.flush();
          std::raise(SIGKILL);
        }
        io::write_file_durable(dir / name, bytes);
        io::write_latest(dir, entry, last_ckpt_);
        std::vector<std::string> keep = {entry.file};
        if (last_ckpt_) keep.push_back(last_ckpt_->file);
        io::prune_checkpoints(dir, keep);
        last_ckpt_ = entry;
        ckpt_bytes_ = bytes.size();
      } catch (const std::exception& e) {
        error = e.what();
      }
    }
    // Every rank learns whether it worked, so a failed write stops them all together.
    bcast_string(error);
    // The checkpoint is an output: every rank stops together with exit code 4.
    if (!error.empty()) throw io::OutputError("checkpoint at step " + std::to_string(step) + ": " + error);
    ++ckpt_count_;
    const double took = MPI_Wtime() - t0;
    ckpt_time_ += took;
    ckpt_time_max_ = std::max(ckpt_time_max_, took);
  }

  // Rank 0 finds the checkpoint (load_latest_checkpoint), checks it against the case and cuts
  // back (or copies, for another --out) telemetry.ndjson and gauges.csv; every rank then gets
  // the same state, or the same error, and restores the solver from it.
  void load_restart() {
    namespace fs = std::filesystem;
    const double t0 = MPI_Wtime();
    std::string head;
    std::vector<double> records;
    if (rank_ == 0) {
      io::json h;
      try {
        io::LoadedCheckpoint lc = io::load_latest_checkpoint(opt_.restart);
        const auto problems = io::fingerprint_mismatch(lc.data.meta.at("case"), io::checkpoint_fingerprint(cfg_.resolved));
        if (!problems.empty()) {
          std::string m = "checkpoint " + lc.entry.file + " in " + (opt_.restart / "checkpoints").string() +
                          " was written by another case:";
          for (const auto& p : problems) m += "\n  " + (p.path.empty() ? "(root)" : p.path) + ": " + p.message;
          throw RestartError(m);
        }
        if (lc.data.record_size != Solver<D>::restart_record_size || lc.data.rows() != solver_.n_fluid())
          throw RestartError("checkpoint " + lc.entry.file + " holds " + std::to_string(lc.data.rows()) +
                             " particles of " + std::to_string(lc.data.record_size) + " values, the case has " +
                             std::to_string(solver_.n_fluid()) + " of " + std::to_string(Solver<D>::restart_record_size));
        fs::create_directories(opt_.out);
        std::error_code ec;
        const bool same = fs::equivalent(opt_.restart, opt_.out, ec);
        for (const auto& [file, bytes] : {std::pair<const char*, std::uint64_t>{"telemetry.ndjson", lc.entry.telemetry_bytes},
                                          {"gauges.csv", lc.entry.gauges_bytes}}) {
          const fs::path src = opt_.restart / file;
          const auto have = fs::exists(src) ? fs::file_size(src) : 0;
          if (have < bytes)
            throw RestartError(src.string() + " holds " + std::to_string(have) + " bytes, the checkpoint needs " +
                               std::to_string(bytes));
          if (same) {
            fs::resize_file(src, bytes);
          } else {
            std::ifstream in(src, std::ios::binary);
            std::string prefix(bytes, '\0');
            in.read(prefix.data(), static_cast<std::streamsize>(bytes));
            std::ofstream out(opt_.out / file, std::ios::binary | std::ios::trunc);
            out << prefix;
            if (!in || !out) throw RestartError("cannot copy " + src.string() + " to " + (opt_.out / file).string());
          }
        }
        h = {{"entry", io::to_json(lc.entry)}, {"skipped", lc.skipped}, {"meta", lc.data.meta}, {"same_dir", same}};
        records = std::move(lc.data.records);
      } catch (const std::exception& e) {
        h = {{"error", e.what()}};
      }
      head = h.dump();
    }
    bcast_string(head);
    bcast_doubles(records);
    const io::json h = io::json::parse(head);
    if (h.contains("error")) throw RestartError(h["error"].get<std::string>());
    Restart r;
    r.entry = io::entry_from_json(h.at("entry"));
    r.skipped = h.at("skipped").get<std::vector<std::string>>();
    r.meta = h.at("meta");
    const io::json& m = r.meta;
    r.dt_inputs = {m.at("dt_inputs").at(0).get<double>(), m.at("dt_inputs").at(1).get<double>()};
    // Fault injection for the restart tests: forget the maxima the next dt comes from.
    if (const char* f = std::getenv("SPH_TEST_FAULT"); f && std::string(f) == "restart_no_dt_history") r.dt_inputs = {0, 0};
    const io::json& c = m.at("counters");
    const io::json& sch = m.at("schedule");
    solver_.restore(m.at("time").get<double>(), m.at("step").get<std::int64_t>(), r.dt_inputs[1],
                    rank_ == 0 ? c.at("wall_reflections").get<std::uint64_t>() : 0,
                    rank_ == 0 ? c.at("density_excursions").get<std::uint64_t>() : 0, records);
    // (checkpoints written before solids existed have no solid_crossings)
    solver_.set_solid_crossings(rank_ == 0 ? c.value("solid_crossings", std::uint64_t{0}) : 0);
    if (m.contains("bodies")) restore_bodies_json(m.at("bodies"));
    snapshots_ = sch.at("snapshots").get<int>();
    last_snap_time_ = sch.at("last_snapshot_time").get<double>();
    if (h.at("same_dir").get<bool>()) last_ckpt_ = r.entry;  // kept as the previous one until the next is complete
    if (rank_ == 0) {
      for (const auto& sk : r.skipped) std::fprintf(stderr, "sph-engine: skipped a checkpoint: %s\n", sk.c_str());
      if (!opt_.quiet || !r.skipped.empty())
        std::fprintf(stderr, "sph-engine: restarting from %s (step %lld, t = %.9g s)\n", r.entry.file.c_str(),
                     static_cast<long long>(r.entry.step), r.entry.time);
    }
    r.read_time_s = MPI_Wtime() - t0;
    restart_ = std::move(r);
  }

  // Free bodies' state (issue 14), the same on every rank: per solid [d, u, theta, omega, a, alpha]
  // (3 + 3 + 1 + 1 + 3 + 1 numbers; JSON numbers round-trip doubles exactly).
  io::json bodies_json() const {
    io::json out = io::json::array();
    for (std::size_t k = 0; k < solver_.body_states().size(); ++k) {
      const auto& b = solver_.body_states()[k];
      const auto& r = solver_.body_rates()[k];
      out.push_back({b.d[0], b.d[1], b.d[2], b.u[0], b.u[1], b.u[2], b.theta, b.omega, r.a[0], r.a[1], r.a[2], r.alpha});
    }
    return out;
  }
  void restore_bodies_json(const io::json& j) {
    std::vector<rigid::State> b(j.size());
    std::vector<rigid::Rates> r(j.size());
    if (j.size() != solver_.body_states().size()) throw RestartError("the checkpoint's bodies do not match the case's solids");
    for (std::size_t k = 0; k < j.size(); ++k) {
      const auto v = j[k].get<std::vector<double>>();
      if (v.size() != 12) throw RestartError("a checkpoint body record has " + std::to_string(v.size()) + " numbers, not 12");
      for (std::size_t a = 0; a < 3; ++a) {
        b[k].d[a] = v[a];
        b[k].u[a] = v[3 + a];
        r[k].a[a] = v[8 + a];
      }
      b[k].theta = v[6];
      b[k].omega = v[7];
      r[k].alpha = v[11];
    }
    solver_.restore_bodies(b, r);
  }

  // The subdomain bounds the checkpoint was written with, when it had the same grid.
  void restore_bounds(comm::Decomposition<D>& dec) const {
    const io::json& d = restart_->meta.at("decomposition");
    if (!d.is_object() || d.at("grid").get<std::vector<int>>() != std::vector<int>(dec.grid().begin(), dec.grid().end()))
      return;
    comm::Decomposition<D> c = dec;
    auto assign = [](std::vector<double>& to, const io::json& from) {
      auto v = from.get<std::vector<double>>();
      if (v.size() != to.size()) return false;
      to = std::move(v);
      return true;
    };
    bool ok = assign(c.x_bounds(), d.at("x"));
    for (int col = 0; ok && col < dec.grid()[0]; ++col) ok = assign(c.y_bounds(col), d.at("y").at(col));
    if constexpr (D == 3)
      for (int st = 0; ok && st < dec.grid()[0] * dec.grid()[1]; ++st) ok = assign(c.z_bounds(st), d.at("z").at(st));
    if (ok) dec = c;
  }

  // The first unstable particle over all ranks (lowest global id), the same on every rank.
  // The common case is one reduction per step: it carries the next step's dt inputs and whether
  // any rank found an unstable particle; only then do more reductions name it.
  std::optional<Instability> global_instability() {
    auto ins = solver_.check_stability();
    output_failed_ = !output_error_.empty();
    if (ranks_ == 1) return ins;
    const auto dtin = solver_.dt_inputs();
    // ... and the displacement since the neighbour lists were built (whether the next step rebuilds)
    double v[5] = {dtin[0], dtin[1], ins ? 1.0 : 0.0, output_failed_ ? 1.0 : 0.0, solver_.list_displacement()};
    exchange_->max(v, 5);
    solver_.set_global_dt_inputs({v[0], v[1]}, v[4]);
    output_failed_ = v[3] != 0.0;
    if (v[2] == 0.0) return std::nullopt;
    unsigned long long mine = ins ? ins->particle : ~0ull, first = 0;
    MPI_Allreduce(&mine, &first, 1, MPI_UNSIGNED_LONG_LONG, MPI_MIN, MPI_COMM_WORLD);
    if (first == ~0ull) return std::nullopt;
    int holder = (ins && ins->particle == first) ? rank_ : ranks_, root = 0;
    MPI_Allreduce(&holder, &root, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
    char reason[160] = {};
    double pos[3] = {0, 0, 0};
    if (rank_ == root) {
      std::snprintf(reason, sizeof reason, "%s", ins->reason.c_str());
      for (int a = 0; a < 3; ++a) pos[a] = ins->position[a];
    }
    MPI_Bcast(reason, sizeof reason, MPI_CHAR, root, MPI_COMM_WORLD);
    MPI_Bcast(pos, 3, MPI_DOUBLE, root, MPI_COMM_WORLD);
    return Instability{reason, first, {pos[0], pos[1], pos[2]}};
  }

  // Per-step, per-rank telemetry record (telemetry.ndjson). Records are batched: every
  // kTelemetryBatch records one non-blocking gather to rank 0 starts, and the previous batch, by
  // then long complete, is written. So the telemetry adds no synchronisation point to the step.
  // The critical path needs each step's slowest rank: the per-step CPU times are kept and reduced
  // once, at the end of the run.
  static constexpr int kTelemetryBatch = 32;
  static constexpr int kRecord = 9 + 2 * D;  // the last: the rank's threads
  struct TelemetryBatch {
    std::vector<double> send, recv, meta;  // meta (rank 0): step, t, dt, wall per record
    MPI_Request req = MPI_REQUEST_NULL;
  };

  void step_record(double dt, double sph_s, double cpu_s, double comm_s, double lb_s, double wall_s) {
    sph_total_ += sph_s;
    cpu_total_ += cpu_s;
    comm_total_ += comm_s;
    lb_total_ += lb_s;
    step_total_ += wall_s;
    const double t0 = MPI_Wtime();
    step_cpu_.push_back(cpu_s);
    if (solver_.steps() % cfg_.telemetry_interval == 0) {
      auto& b = tel_fill_;
      const std::size_t at = b.send.size();
      b.send.resize(at + kRecord);
      double* rec = &b.send[at];
      rec[0] = sph_s;
      rec[1] = cpu_s;
      rec[2] = comm_s;
      rec[3] = lb_s;
      rec[4] = static_cast<double>(solver_.fluid_index().size());
      rec[5] = static_cast<double>(solver_.ghost_index().size());
      rec[6] = rec[5];
      rec[7] = exchange_ ? static_cast<double>(exchange_->halo_count()) : 0.0;
      if (exchange_) {
        const auto box = exchange_->decomposition().box(rank_);
        std::copy(box.lo.begin(), box.lo.end(), rec + 8);
        std::copy(box.hi.begin(), box.hi.end(), rec + 8 + D);
      } else {
        for (int a = 0; a < D; ++a) {
          rec[8 + a] = solver_.lattice_lo(a);
          rec[8 + D + a] = solver_.lattice_hi(a);
        }
      }
      rec[8 + 2 * D] = opt_.threads;
      if (rank_ == 0) b.meta.insert(b.meta.end(), {static_cast<double>(solver_.steps()), solver_.time(), dt, wall_s});
      if (b.send.size() == static_cast<std::size_t>(kTelemetryBatch * kRecord)) telemetry_flush(false);
    }
    telemetry_total_ += MPI_Wtime() - t0;
  }

  // Completes the batch in flight and writes it, then starts the gather of the filled batch.
  // final: also completes and writes that one (end of run; collective, every rank calls it).
  void telemetry_flush(bool final) {
    auto write = [&](TelemetryBatch& b) {
      MPI_Wait(&b.req, MPI_STATUS_IGNORE);
      if (rank_ != 0 || b.meta.empty()) return;
      const std::size_t n = b.meta.size() / 4;
      std::ostringstream o;
      o << std::setprecision(9);
      for (std::size_t k = 0; k < n; ++k) {
        const double* m = &b.meta[4 * k];
        o << "{\"step\":" << static_cast<long long>(m[0]) << ",\"t\":" << m[1] << ",\"dt\":" << m[2]
          << ",\"wall_time\":" << m[3] << ",\"ranks\":[";
        for (int r = 0; r < ranks_; ++r) {
          const double* v = &b.recv[(static_cast<std::size_t>(r) * n + k) * kRecord];
          o << (r ? "," : "") << "{\"rank\":" << r << ",\"sph_time\":" << v[0] << ",\"sph_cpu\":" << v[1]
            << ",\"comm_time\":" << v[2] << ",\"lb_time\":" << v[3] << ",\"n_fluid\":" << static_cast<long>(v[4])
            << ",\"n_wall\":" << static_cast<long>(v[5]) << ",\"n_interp\":" << static_cast<long>(v[6])
            << ",\"n_halo\":" << static_cast<long>(v[7]) << ",\"bounds\":{\"min\":[";
          for (int a = 0; a < D; ++a) o << (a ? "," : "") << v[8 + a];
          o << "],\"max\":[";
          for (int a = 0; a < D; ++a) o << (a ? "," : "") << v[8 + D + a];
          o << "]},\"threads\":" << static_cast<long>(v[8 + 2 * D]) << "}";
        }
        o << "]}\n";
      }
      telemetry_ << o.str();
      telemetry_.flush();  // whole lines only: the service reads the file while the run goes on
      note_stream(telemetry_, "telemetry.ndjson");
    };
    write(tel_flight_);
    tel_flight_ = std::move(tel_fill_);
    tel_fill_ = TelemetryBatch{};
    auto& b = tel_flight_;
    const int count = static_cast<int>(b.send.size());
    if (rank_ == 0) b.recv.resize(b.send.size() * static_cast<std::size_t>(ranks_));
    MPI_Igather(b.send.data(), count, MPI_DOUBLE, b.recv.data(), count, MPI_DOUBLE, 0, MPI_COMM_WORLD, &b.req);
    if (final) write(tel_flight_);
  }

  // Σ over steps of the slowest rank's SPH CPU time (on rank 0).
  double critical_path() {
    std::vector<double> worst(step_cpu_.size());
    MPI_Reduce(step_cpu_.data(), worst.data(), static_cast<int>(step_cpu_.size()), MPI_DOUBLE, MPI_MAX, 0, MPI_COMM_WORLD);
    double sum = 0;
    for (const double w : worst) sum += w;
    return sum;
  }

  const io::CaseConfig& cfg_;
  const RunOptions& opt_;
  int rank_ = 0, ranks_ = 1;
  Solver<D> solver_;
  std::optional<comm::Exchange<D>> exchange_;
  std::ofstream telemetry_;
  std::string output_error_;   // rank 0: the first failed output write ("" when none)
  bool output_failed_ = false;  // some rank has an output error (agreed by the step's reduction)
  std::array<double, comm::Exchange<D>::n_phases> phase_base_{};
  double sph_total_ = 0, cpu_total_ = 0, comm_total_ = 0, lb_total_ = 0, step_total_ = 0, telemetry_total_ = 0;
  std::vector<double> step_cpu_;
  TelemetryBatch tel_fill_, tel_flight_;
  balance::MoveRules rules_;
  std::vector<double> e_max_;
  int initial_iterations_ = 0;
  double initial_e_max_ = 0;
  std::ofstream gauges_;
  double lb_sph_s_ = 0, lb_cpu_s_ = 0;  // load since the last balance check
  std::optional<io::XdmfSeries> xdmf_;
  int snapshots_ = 0;
  double last_snap_time_ = -1;
  std::vector<io::XdmfSeries::Entry> xdmf_entries_;  // rank 0: the series so far, for checkpoints
  struct Restart {  // what load_restart read besides the solver's state
    io::CheckpointEntry entry;
    std::vector<std::string> skipped;
    io::json meta;
    std::array<double, 2> dt_inputs{};
    double read_time_s = 0;  // read, check, broadcast and restore
  };
  std::optional<Restart> restart_;
  std::optional<io::CheckpointEntry> last_ckpt_;  // rank 0: the newest complete checkpoint in OUT
  int ckpt_count_ = 0;
  std::size_t ckpt_bytes_ = 0;
  double ckpt_time_ = 0, ckpt_time_max_ = 0;
  Kill kill_ = Kill::none;
  long long kill_step_ = -1;
  int kill_rank_ = 0;
};

}  // namespace

int run_case(const io::CaseConfig& cfg, const RunOptions& opt) {
  omp_set_num_threads(std::max(opt.threads, 1));
  if (cfg.dimension == 2) return Runner<2>(cfg, opt).run();
  return Runner<3>(cfg, opt).run();
}

}  // namespace sph
