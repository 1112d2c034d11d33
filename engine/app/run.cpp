#include "app/run.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <sstream>

#include <mpi.h>

#include "app/gauges.hpp"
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

void write_json_atomic(const std::filesystem::path& file, const io::json& j) {
  const auto tmp = file.string() + ".tmp";
  {
    std::ofstream f(tmp);
    f << j.dump(2) << '\n';
    if (!f) throw std::runtime_error("cannot write " + tmp);
  }
  std::filesystem::rename(tmp, file);
}

std::string format_duration(double s) {
  if (!std::isfinite(s) || s < 0) return "--:--";
  const long t = std::lround(s);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  return buf;
}

long peak_rss_kib() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss;
}

template <int D>
class Runner {
 public:
  Runner(const io::CaseConfig& cfg, const RunOptions& opt) : cfg_(cfg), opt_(opt), solver_(cfg) {}

  int run() {
    const auto t_start = Clock::now();
    std::filesystem::create_directories(opt_.out);
    if (cfg_.dt_fixed) {
      std::string which;
      const double bound = solver_.fixed_dt_bound(&which);
      if (*cfg_.dt_fixed > bound) {
        std::ostringstream m;
        m << "fixed dt " << *cfg_.dt_fixed << " s exceeds the stability bound " << bound << " s (" << which
          << ", h = " << solver_.params().h << " m, c0 = " << solver_.params().c0 << " m/s)";
        throw io::CaseError({{"/time/dt", m.str()}});
      }
    }
    write_json_atomic(opt_.out / "case.resolved.json", cfg_.resolved);
    gauges_.open(opt_.out / "gauges.csv");
    gauges_ << "t";
    for (const auto& g : cfg_.gauges) gauges_ << ',' << g.name;
    gauges_ << '\n';
    std::vector<std::pair<std::string, int>> fields = {{"position", D}, {"velocity", D}, {"density", 1}, {"pressure", 1}};
    xdmf_.emplace(opt_.out / "particles.xdmf", D, fields);

    const bool tty = !opt_.quiet && isatty(STDERR_FILENO);
    const double t_end = cfg_.time_end;
    double next_gauge = 0, next_snap = 0;
    std::string status = "completed";
    std::optional<Instability> bad;
    const auto t_loop = Clock::now();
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
      if (t >= t_end) break;
      solver_.step();
      if (auto ins = solver_.check_stability()) {
        bad = ins;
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
    gauges_.flush();

    int ranks = 1;
    MPI_Comm_size(MPI_COMM_WORLD, &ranks);
    const double steps = static_cast<double>(std::max<std::int64_t>(solver_.steps(), 1));
    io::json s;
    s["status"] = status;
    s["steps"] = solver_.steps();
    s["sim_time"] = solver_.time();
    s["wall_time_s"] = seconds_since(t_start);
    s["step_loop_time_s"] = loop_s;
    s["ranks"] = ranks;
    s["threads_per_rank"] = 1;
    s["n_fluid"] = solver_.n_fluid();
    s["n_wall"] = solver_.n_ghost();
    s["n_interp"] = solver_.n_ghost();
    s["core_us_per_particle_step"] = loop_s * ranks * 1e6 / (static_cast<double>(solver_.n_fluid()) * steps);
    s["peak_rss_mib"] = static_cast<double>(peak_rss_kib()) / 1024.0;
    s["wall_reflections"] = solver_.wall_reflections();
    s["lost_particles"] = solver_.lost();
    s["snapshots"] = snapshots_;
    if (bad) {
      std::ostringstream m;
      m << bad->reason << " at step " << solver_.steps() << ", t = " << solver_.time() << " s, particle "
        << bad->particle << " at (" << bad->position[0] << ", " << bad->position[1];
      if (D == 3) m << ", " << bad->position[2];
      m << ")";
      s["error"] = m.str();
      std::fprintf(stderr, "sph-engine: numerically unstable: %s\n", m.str().c_str());
    }
    s["resolved_case"] = cfg_.resolved;
    write_json_atomic(opt_.out / "summary.json", s);
    return bad ? exit_unstable : exit_ok;
  }

 private:
  void write_gauges() {
    if (cfg_.gauges.empty()) {
      gauges_ << solver_.time() << '\n';
      return;
    }
    const auto v = gauge_values(gauge_partials(solver_, cfg_.gauges), cfg_.gauges, solver_.params().dx);
    gauges_ << std::setprecision(9) << solver_.time();
    for (const double x : v) gauges_ << ',' << x;
    gauges_ << '\n';
  }

  void write_snapshot() {
    // Local rows: every fluid particle this rank holds (lost ones too), at row = global id.
    const std::size_t n = solver_.size();
    std::vector<std::uint64_t> ids;
    std::vector<double> pos, vel, rho, pres;
    ids.reserve(solver_.n_fluid());
    for (std::size_t i = 0; i < n; ++i) {
      if (solver_.is_ghost(i)) continue;
      ids.push_back(solver_.gid(i));
      for (int a = 0; a < D; ++a) pos.push_back(solver_.x()[a][i]);
      for (int a = 0; a < D; ++a) vel.push_back(solver_.u()[a][i]);
      rho.push_back(solver_.rho()[i]);
      pres.push_back(solver_.pressure()[i]);
    }
    io::SnapshotHeader h{solver_.time(), solver_.steps(), D, solver_.n_fluid()};
    const std::string name = snapshot_name(snapshots_);
    io::write_snapshot(opt_.out / name, MPI_COMM_WORLD, h, ids,
                       {{"position", D, pos}, {"velocity", D, vel}, {"density", 1, rho}, {"pressure", 1, pres}});
    xdmf_->add({name, solver_.time(), solver_.n_fluid()});
    ++snapshots_;
    last_snap_time_ = solver_.time();
  }

  const io::CaseConfig& cfg_;
  const RunOptions& opt_;
  Solver<D> solver_;
  std::ofstream gauges_;
  std::optional<io::XdmfSeries> xdmf_;
  int snapshots_ = 0;
  double last_snap_time_ = -1;
};

}  // namespace

int run_case(const io::CaseConfig& cfg, const RunOptions& opt) {
  if (cfg.dimension == 2) return Runner<2>(cfg, opt).run();
  return Runner<3>(cfg, opt).run();
}

}  // namespace sph
