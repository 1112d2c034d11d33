#include "app/summary.hpp"

#include <sys/resource.h>

#include <algorithm>
#include <vector>

#include "comm/collectives.hpp"
#include "physics/case_warnings.hpp"

namespace sph {

namespace {

long peak_rss_kib() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss;
}

}  // namespace

template <int D>
io::json summary_json(MPI_Comm comm, const SummaryInputs<D>& in) {
  const Solver<D>& solver = in.solver;
  const int ranks = comm::size_of(comm);
  const double steps = static_cast<double>(std::max<std::int64_t>(solver.steps(), 1));
  // Per rank: SPH, comm and CPU totals, fluid particles, then the comm time by phase.
  using Ex = comm::Exchange<D>;
  constexpr int nv = 4 + Ex::n_phases;
  std::array<double, nv> mine = {in.totals.sph, in.totals.comm, in.totals.cpu,
                                 static_cast<double>(solver.fluid_index().size())};
  for (int p = 0; p < Ex::n_phases; ++p)
    mine[4 + p] = in.exchange ? in.exchange->phase_seconds()[p] - in.phase_base[p] : 0.0;
  const std::vector<double> all = comm::gather_to_root(comm, mine);
  const long lost_all = comm::sum_to_root(comm, static_cast<long>(solver.lost()));
  const unsigned long long refl_all = comm::sum_to_root(comm, static_cast<unsigned long long>(solver.wall_reflections()));
  const unsigned long long contacts_all = comm::sum_to_root(comm, static_cast<unsigned long long>(solver.contact_pushes()));
  const unsigned long long exc_all = comm::sum_to_root(comm, static_cast<unsigned long long>(solver.density_excursions()));
  const unsigned long long cross_all = comm::sum_to_root(comm, static_cast<unsigned long long>(solver.solid_crossings()));
  const unsigned long long reverts_all =
      comm::sum_to_root(comm, static_cast<unsigned long long>(solver.solid_shift_reverts()));
  // Telemetry cost: the largest time and the largest share of any rank's step time.
  std::array<double, 2> tel_max = {0, 0};
  const std::array<double, 2> mine_tel = {in.telemetry_s, in.totals.step > 0 ? in.telemetry_s / in.totals.step : 0.0};
  comm::max_to_root(comm, mine_tel, tel_max);
  const double loop_max = comm::max_to_root(comm, in.loop_s);
  if (comm::rank_of(comm) != 0) return nullptr;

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
  s["status"] = in.status;
  s["steps"] = solver.steps();
  s["sim_time"] = solver.time();
  s["wall_time_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - in.started).count();
  s["step_loop_time_s"] = loop_max;
  s["ranks"] = ranks;
  s["threads_per_rank"] = in.opt.threads;
  // Whether the ranks shared cores (the SPH CPU times then come from the thread clocks).
  s["cores_shared"] = in.exchange != nullptr && in.exchange->cpu_timing();
  s["neighbour_list_builds"] = solver.list_builds();
  s["steps_begun_early"] = solver.steps_begun_early();  // Solver::begin_next_step (ranks > 1)
  s["early_starts_dropped"] = solver.early_starts_dropped();
  s["n_fluid"] = solver.n_fluid();
  s["n_wall"] = solver.n_ghost();
  s["n_interp"] = solver.n_ghost();
  // cores: ranks x threads per rank
  s["core_us_per_particle_step"] =
      loop_max * ranks * in.opt.threads * 1e6 / (static_cast<double>(solver.n_fluid()) * steps);
  s["peak_rss_mib"] = static_cast<double>(peak_rss_kib()) / 1024.0;
  s["wall_reflections"] = refl_all;
  s["contact_pushes"] = contacts_all;  // particle-stages pushed off a wall by the contact layer (physics.wall_contact)
  s["density_excursions"] = exc_all;
  s["solid_crossings"] = cross_all;
  s["n_solid_ghosts"] = solver.n_solid_ghosts();
  s["solid_shift_reverts"] = reverts_all;  // shifts into a solid, undone (issue 14)
  s["body_wall_contacts"] = solver.body_wall_contacts();  // free bodies stopped at a tank wall (issue 14)
  s["lost_particles"] = lost_all;
  s["snapshots"] = in.snapshots;
  s["checkpoints"] = in.checkpoints;
  if (!in.restart.is_null()) s["restart"] = in.restart;
  if (in.error) s["error"] = *in.error;
  s["load_balance"] = in.load_balance;
  io::json tel;
  tel["interval"] = in.cfg.telemetry_interval;
  tel["records"] = solver.steps() / in.cfg.telemetry_interval;
  tel["time_s"] = tel_max[0];
  tel["share_of_step_time"] = tel_max[1];
  s["telemetry"] = tel;
  s["warnings"] = io::json::array();  // physics::case_warnings, as the engine printed them at the start
  for (const auto& w : physics::case_warnings(in.cfg)) s["warnings"].push_back({{"path", w.path}, {"message", w.message}});
  s["resolved_case"] = in.cfg.resolved;
  return s;
}

template io::json summary_json<2>(MPI_Comm, const SummaryInputs<2>&);
template io::json summary_json<3>(MPI_Comm, const SummaryInputs<3>&);

}  // namespace sph
