// The solver's setup and state: the particles, walls and lattice of a case, the time step and
// its bounds, the stability check, attaching the communication layer, checkpoint and restart.
// The step's parts live beside it: particle_store.cpp (storage order, halo records),
// neighbours.cpp (lists), walls.cpp (ghosts), passes.cpp (rates), integrator.cpp (the step) and
// solver_solids.cpp. Separate translation units compile as the one file did (verified: the same
// bits, see the commit).
#include "physics/solver.hpp"

#include <algorithm>
#include <cstring>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include <Eigen/Dense>
#include <omp.h>

#include "physics/pair_terms.hpp"
#include "physics/solver_internal.hpp"
#include "physics/wall_lattice.hpp"

namespace sph {

template <int D>
Solver<D>::Solver(const io::CaseConfig& cfg) {
  if (cfg.dimension != D) throw std::invalid_argument("solver dimension mismatch");
  p_.dx = cfg.particle_spacing;
  p_.h = cfg.smoothing_ratio * cfg.particle_spacing;
  p_.rho0 = cfg.density;
  p_.c0 = cfg.sound_speed;
  p_.volume = std::pow(p_.dx, D);
  p_.alpha = cfg.alpha;
  p_.delta = cfg.delta_sph;
  p_.shifting = cfg.shifting;
  p_.no_slip = cfg.wall == "no_slip";
  p_.contact = cfg.wall_contact * cfg.particle_spacing;
  p_.kernel = kernel_from_name(cfg.kernel);
  p_.cfl = cfg.cfl;
  p_.dt_fixed = cfg.dt_fixed;
  p_.gravity = cfg.gravity;
  kernel_ = Kernel<D>(p_.kernel, p_.h);
  tank_ = cfg.tank;
  solids_ = cfg.solids;
  for (auto& sp : solids_) solids::prepare(sp.motion);
  sponge_ = cfg.sponge;
  open_top_ = cfg.open_top;
  for (const auto& g : cfg.gauges)
    if (g.kind == "pressure") {
      std::array<double, D> pos{};
      for (int a = 0; a < D; ++a) pos[a] = g.position[static_cast<std::size_t>(a)];
      probes_.push_back(pos);
    }

  const double dx = p_.dx;
  const int layers = static_cast<int>(std::ceil(kernel_.support / dx - 1e-9));

  // Fluid: lattice points of each block, hydrostatic pressure below the block's top.
  const double g_down = -p_.gravity[vertical_axis];
  const double c2 = p_.c0 * p_.c0;
  for (const auto& b : cfg.fluid_blocks) {
    std::array<long, D> n{};
    for (int a = 0; a < D; ++a) n[a] = static_cast<long>(std::floor((b.max[a] - b.min[a]) / dx + 1e-9));
    std::array<long, D> i{};
    const long total = std::accumulate(n.begin(), n.end(), 1L, std::multiplies<>());
    for (long k = 0; k < total; ++k) {
      long rem = k;
      for (int a = 0; a < D; ++a) {
        i[a] = rem % n[a];
        rem /= n[a];
      }
      if (!solids_.empty() && covers_fluid(b.min.data(), i.data())) continue;  // no fluid inside a solid
      for (int a = 0; a < D; ++a) x_[a].push_back(b.min[a] + (static_cast<double>(i[a]) + 0.5) * dx);
      for (int a = 0; a < D; ++a) u_[a].push_back(0.0);
      // Exact hydrostatics of the linear EOS, dp/dy = -ρ g: ρ = ρ0 exp(g d / c²). Each particle's
      // mass is its initial density times its lattice volume, so V_i = dx^D at rest.
      const double depth = b.max[vertical_axis] - x_[vertical_axis].back();
      rho_.push_back(p_.rho0 * std::exp(g_down * depth / c2));
      mass_.push_back(rho_.back() * p_.volume);
      key_.push_back(key_.size());
      ghost_ref_.push_back(-1);
    }
  }
  n_fluid_ = key_.size();

  // Ghost walls: the extended lattice outside the tank, `layers` deep; the top only if closed.
  std::array<WallAxis, D> ax;
  for (int a = 0; a < D; ++a)
    ax[a] = wall_axis(tank_.min[a], tank_.max[a], dx, layers, !(open_top_ && a == vertical_axis));
  std::array<std::size_t, D> na{};
  std::size_t total = 1;
  for (int a = 0; a < D; ++a) total *= (na[a] = ax[a].v.size());
  for (std::size_t k = 0; k < total; ++k) {
    std::size_t rem = k;
    GhostNode<D> gn;
    std::array<double, D> pos{};
    for (int a = 0; a < D; ++a) {
      const std::size_t ia = rem % na[a];
      rem /= na[a];
      pos[a] = ax[a].v[ia];
      const int s = ax[a].side[ia];
      gn.node[a] = s < 0 ? 2 * tank_.min[a] - pos[a] : s > 0 ? 2 * tank_.max[a] - pos[a] : pos[a];
      if (s != 0) gn.mirror |= static_cast<std::uint8_t>(1u << a);
    }
    if (gn.mirror == 0) continue;  // inside the tank: fluid space
    for (int a = 0; a < D; ++a) {
      x_[a].push_back(pos[a]);
      u_[a].push_back(0.0);
    }
    rho_.push_back(p_.rho0);
    mass_.push_back(p_.rho0 * p_.volume);
    key_.push_back(ghost_bit | ghosts_.size());
    ghost_ref_.push_back(static_cast<std::int32_t>(ghosts_.size()));
    ghosts_.push_back(gn);
  }
  // Solid ghosts after the tank's (solver_solids.cpp).
  first_solid_ghost_ = ghosts_.size();
  if (!solids_.empty()) build_solid_ghosts(layers);
  n_ghost_ = ghosts_.size();

  // Global lattice: cells of kernel support plus a skin that covers the motion within a step.
  skin_ = std::max(p_.cfl, 0.1) * p_.h;
  Lattice<D>& lat = cells_.lattice;
  lat.cell = verlet_radius();
  for (int a = 0; a < D; ++a) {
    double lo = tank_.min[a] - layers * dx;
    double hi = tank_.max[a] + layers * dx;
    if (open_top_ && a == vertical_axis) hi += tank_.max[a] - tank_.min[a];  // room to splash
    lat.origin[a] = lo - lat.cell;
    lat.dims[a] = static_cast<int>(std::ceil((hi - lo) / lat.cell)) + 2;
  }
  global_ = lat;

  wall_layers_ = layers;
  const std::size_t n = key_.size();
  pres_.assign(n, 0.0);
  lost_flag_.assign(n, 0);
  owned_.assign(n, 1);
  update_pressure();
  sort_particles();
  ghost_pass();  // wall values of the initial state, for gauges and output at t = 0
}

template <int D>
void Solver<D>::update_pressure() {
  const double c2 = p_.c0 * p_.c0;
  for (std::size_t i = 0; i < rho_.size(); ++i) pres_[i] = terms::pressure_from_density(rho_[i], p_.rho0, c2);
}

template <int D>
std::array<double, 2> Solver<D>::dt_inputs() const {
  double umax2 = 0;
  const std::uint32_t* FI = fluid_idx_.data();
  const std::size_t nf = fluid_idx_.size();
#pragma omp parallel for schedule(static) reduction(max : umax2)  // a maximum: any order, the same bits
  for (std::size_t q = 0; q < nf; ++q) {
    const std::uint32_t i = FI[q];
    double u2 = 0;
    for (int a = 0; a < D; ++a) u2 += u_[a][i] * u_[a][i];
    umax2 = std::max(umax2, u2);
  }
  if (!solids_.empty()) umax2 = std::max(umax2, solid_speed2());
  return {umax2, max_acc_};
}

template <int D>
double Solver<D>::dt_from(const std::array<double, 2>& m) const {
  double gmag = 0;
  for (int a = 0; a < D; ++a) gmag += p_.gravity[a] * p_.gravity[a];
  const double umax2 = m[0];
  const double amax = std::max(m[1], std::sqrt(gmag));
  const double h = p_.h;
  double dt = p_.cfl * h / (p_.c0 + std::sqrt(umax2));
  if (amax > 0) dt = std::min(dt, 0.25 * std::sqrt(h / amax));
  if (p_.alpha > 0) {
    const double nu = p_.alpha * h * p_.c0 / (2.0 * (D + 2));  // equivalent kinematic viscosity
    dt = std::min(dt, 0.125 * h * h / nu);
  }
  return dt;
}

template <int D>
double Solver<D>::stable_dt() const {
  std::array<double, 2> m = dt_inputs();
  if (comm_) comm_->max(m.data(), 2);  // one reduction for both
  return dt_from(m);
}

template <int D>
double Solver<D>::fixed_dt_bound(std::string* which) const {
  const double h = p_.h;
  double gmag = 0;
  for (int a = 0; a < D; ++a) gmag += p_.gravity[a] * p_.gravity[a];
  gmag = std::sqrt(gmag);
  double bound = 0.5 * h / p_.c0;  // acoustic CFL with Courant number 0.5
  std::string name = "acoustic CFL bound 0.5*h/c0";
  if (gmag > 0 && 0.25 * std::sqrt(h / gmag) < bound) {
    bound = 0.25 * std::sqrt(h / gmag);
    name = "body-force bound 0.25*sqrt(h/|g|)";
  }
  if (p_.alpha > 0) {
    const double nu = p_.alpha * h * p_.c0 / (2.0 * (D + 2));
    if (0.125 * h * h / nu < bound) {
      bound = 0.125 * h * h / nu;
      name = "viscous bound 0.125*h^2/nu";
    }
  }
  if (which) *which = name;
  return bound;
}

template <int D>
std::optional<Instability> Solver<D>::check_stability() {
  std::optional<Instability> worst;
  auto consider = [&](std::uint32_t i, const char* why) {
    if (!worst || gid(i) < worst->particle) {
      Instability ins{why, gid(i), {}};
      for (int a = 0; a < D; ++a) ins.position[a] = x_[a][i];
      worst = ins;
    }
  };
  if (skin_violation_) {
    // the storage may have been re-sorted since: find the particle by its id
    for (const std::uint32_t i : fluid_idx_)
      if (gid(i) == *skin_violation_) consider(i, "a particle outran the neighbour-list skin");
  }
  const double c0_2 = p_.c0 * p_.c0;
  // Particle q's verdict: whether it is faster than sound, and its density's band.
  enum Band : int { band_ok, band_surface_excursion, band_non_finite, band_hard, band_bulk };
  struct Verdict {
    bool fast;
    Band band;
    bool reason() const { return fast || band > band_surface_excursion; }
  };
  auto verdict = [&](std::size_t q) {
    const std::uint32_t i = fluid_idx_[q];
    double u2 = 0;
    for (int a = 0; a < D; ++a) u2 += u_[a][i] * u_[a][i];
    bool finite = std::isfinite(rho_[i]);
    for (int a = 0; a < D; ++a) finite = finite && std::isfinite(x_[a][i]) && std::isfinite(u_[a][i]);
    const double dev = std::abs(rho_[i] / p_.rho0 - 1.0);
    const bool surface = lambda_[i] < surface_lambda || near_surface_[q];
    const Band band = !finite                           ? band_non_finite
                      : dev > density_hard_band         ? band_hard
                      : dev > density_band && !surface  ? band_bulk
                      : dev > density_band              ? band_surface_excursion
                                                        : band_ok;
    return Verdict{u2 > c0_2, band};
  };
  // The scan runs threaded; only a step with a reason looks again, in storage order, for the
  // first particle by id (the same verdict for any thread count).
  std::size_t excursions = 0;
  bool bad = false;
  const std::size_t nf = fluid_idx_.size();
#pragma omp parallel for schedule(static) reduction(+ : excursions) reduction(|| : bad)
  for (std::size_t q = 0; q < nf; ++q) {
    const Verdict v = verdict(q);
    excursions += v.band == band_surface_excursion ? 1 : 0;
    bad = bad || v.reason();
  }
  excursions_ += excursions;
  if (bad) {
    static constexpr const char* why[] = {nullptr, nullptr, "non-finite state (NaN or Inf)",
                                          "density outside the band (0, 2] rho0",
                                          "density outside the band [0.7, 1.3] rho0 in the bulk"};
    for (std::size_t q = 0; q < nf; ++q) {
      const Verdict v = verdict(q);
      if (v.fast) consider(fluid_idx_[q], "flow faster than the speed of sound c0");
      if (why[v.band]) consider(fluid_idx_[q], why[v.band]);
    }
  }
  if (!worst && static_cast<double>(lost_) > lost_fraction_limit * static_cast<double>(n_fluid_)) {
    for (std::size_t i = 0; i < key_.size(); ++i)
      if (lost_flag_[i] && owned_[i]) consider(static_cast<std::uint32_t>(i), "bulk loss of particles (more than 1% left the domain)");
  }
  return worst;
}

template <int D>
void Solver<D>::attach(Communicator<D>* comm) {
  comm_ = comm;
  reshuffle();
}

template <int D>
void Solver<D>::reshuffle() {
  if (!comm_) return;
  redistribute();
  sort_particles();
  ghost_pass();
}

template <int D>
void Solver<D>::pack_restart(std::size_t i, double* out) const {
  int k = 0;
  for (int a = 0; a < D; ++a) out[k++] = x_[a][i];
  for (int a = 0; a < D; ++a) out[k++] = u_[a][i];
  out[k++] = rho_[i];
  out[k++] = pres_[i];
  out[k++] = mass_[i];
  out[k++] = lost_flag_[i];
}

template <int D>
void Solver<D>::restore(double time, std::int64_t steps, double max_acc, std::uint64_t wall_reflections,
                        std::uint64_t excursions, const std::vector<double>& records) {
  if (comm_) throw std::logic_error("Solver::restore after attach");
  if (records.size() != n_fluid_ * restart_record_size)
    throw std::invalid_argument("checkpoint holds " + std::to_string(records.size() / restart_record_size) +
                                " fluid particles, the case has " + std::to_string(n_fluid_));
  for (std::size_t i = 0; i < key_.size(); ++i) {
    if (is_ghost(i)) continue;
    const double* in = &records[gid(i) * restart_record_size];
    int k = 0;
    for (int a = 0; a < D; ++a) x_[a][i] = in[k++];
    for (int a = 0; a < D; ++a) u_[a][i] = in[k++];
    rho_[i] = in[k++];
    pres_[i] = in[k++];
    mass_[i] = in[k++];
    lost_flag_[i] = in[k++] != 0 ? 1 : 0;
  }
  t_ = time;
  steps_ = steps;
  max_acc_ = max_acc;
  wall_reflections_ = wall_reflections;
  excursions_ = excursions;
  global_dt_inputs_.reset();
  sort_particles();
  ghost_pass();
}


template class Solver<2>;
template class Solver<3>;

}  // namespace sph
