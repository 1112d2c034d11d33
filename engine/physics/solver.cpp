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

namespace sph {

namespace {

constexpr int vertical_axis = 1;     // y is vertical in 2D and 3D
constexpr double visc_eps = 0.01;    // ε of π_ij's regularisation, in units of h²
// Stability (check_stability): |ρ/ρ0 - 1| above density_band is unstable for a particle in the
// bulk; a free-surface or splash particle (few neighbours: the tip of a jet along a wall) may
// leave that band, and is counted, until it leaves the hard band. Each test is one particle's,
// so the verdict does not depend on the decomposition.
constexpr double density_band = 0.3;
constexpr double density_hard_band = 1.0;  // ρ outside (0, 2ρ0]: unstable for any particle
constexpr double lost_fraction_limit = 0.01;
constexpr double shift_A = 2.0;      // A of the shifting diffusion D = A h |u| dt (Lind et al. 2012)
constexpr double surface_lambda = 0.75, isolated_lambda = 0.2;  // Marrone et al. 2010 thresholds

// Coordinates along one axis of the extended lattice: below the wall, inside, above the wall.
struct AxisCoords {
  std::vector<double> v;
  std::vector<int> side;  // -1 below min, 0 inside, +1 above max
};

AxisCoords axis_coords(double lo, double hi, double dx, int layers, bool with_upper) {
  AxisCoords c;
  for (int k = layers - 1; k >= 0; --k) {
    c.v.push_back(lo - (k + 0.5) * dx);
    c.side.push_back(-1);
  }
  const auto n = static_cast<long>(std::floor((hi - lo) / dx + 1e-9));
  for (long i = 0; i < n; ++i) {
    c.v.push_back(lo + (static_cast<double>(i) + 0.5) * dx);
    c.side.push_back(0);
  }
  if (with_upper)
    for (int k = 0; k < layers; ++k) {
      c.v.push_back(hi + (k + 0.5) * dx);
      c.side.push_back(+1);
    }
  return c;
}

template <int D>
double min_eigenvalue(const Eigen::Matrix<double, D, D>& B) {
  if constexpr (D == 2) {
    const double tr = B(0, 0) + B(1, 1);
    const double diff = B(0, 0) - B(1, 1);
    return 0.5 * tr - std::sqrt(0.25 * diff * diff + B(0, 1) * B(0, 1));
  } else {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, D, D>> es(B, Eigen::EigenvaluesOnly);
    return es.eigenvalues()(0);
  }
}

template <class T>
void permute(std::vector<T>& v, const std::vector<std::uint32_t>& order, std::vector<T>& scratch) {
  scratch.resize(order.size());
  const std::size_t n = order.size();
#pragma omp parallel for schedule(static) if (n > 4096)
  for (std::size_t k = 0; k < n; ++k) scratch[k] = v[order[k]];
  v.swap(scratch);
}

}  // namespace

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
  p_.kernel = kernel_from_name(cfg.kernel);
  p_.cfl = cfg.cfl;
  p_.dt_fixed = cfg.dt_fixed;
  p_.gravity = cfg.gravity;
  kernel_ = Kernel<D>(p_.kernel, p_.h);
  tank_ = cfg.tank;
  solids_ = cfg.solids;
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
  std::array<AxisCoords, D> ax;
  for (int a = 0; a < D; ++a)
    ax[a] = axis_coords(tank_.min[a], tank_.max[a], dx, layers, !(open_top_ && a == vertical_axis));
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
template <class Fn>
void Solver<D>::for_each_neighbour_range(std::uint32_t cell, Fn&& fn) const {
  const std::uint32_t* start = cells_.start.data();
  for (const std::int64_t off : rows_) {
    const std::int64_t c = static_cast<std::int64_t>(cell) + off;
    fn(start[c], start[c + 3]);
  }
}

template <int D>
template <class Fn>
void Solver<D>::for_each_fluid_near(std::uint32_t cell, Fn&& fn) const {
  const std::uint32_t* start = cells_.start.data();
  const std::uint32_t* fend = fluid_end_.data();
  for (const std::int64_t off : rows_)
    for (std::int64_t c = static_cast<std::int64_t>(cell) + off, e = c + 3; c < e; ++c)
      for (std::uint32_t j = start[c]; j < fend[c]; ++j)
        if (fn(j)) return;
}

template <int D>
void Solver<D>::sort_particles() {
  const std::size_t n = key_.size();
  if (!solids_.empty()) place_solids(t_, true);
  std::array<const double*, D> pos;
  for (int a = 0; a < D; ++a) pos[a] = x_[a].data();
  // Cells only where the particles are: the window of the global lattice that holds every local
  // particle and the interpolation node of every local ghost.
  {
    std::vector<std::array<double, D>> nodes;
    for (std::size_t i = 0; i < n; ++i)
      if (ghost_ref_[i] >= 0) nodes.push_back(ghosts_[static_cast<std::size_t>(ghost_ref_[i])].node);
    cells_.lattice = global_.window(n, pos, nodes);
  }
  cells_.build(n, pos, key_.data());
  const auto& ord = cells_.order;
  std::vector<double> sd;
  for (int a = 0; a < D; ++a) {
    permute(x_[a], ord, sd);
    permute(u_[a], ord, sd);
  }
  permute(rho_, ord, sd);
  permute(pres_, ord, sd);
  permute(mass_, ord, sd);
  std::vector<std::uint64_t> sk;
  permute(key_, ord, sk);
  std::vector<std::int32_t> sg;
  permute(ghost_ref_, ord, sg);
  std::vector<std::uint8_t> sl;
  permute(lost_flag_, ord, sl);
  permute(owned_, ord, sl);
  if (comm_) comm_->reordered(ord);

  const auto outside = static_cast<std::uint32_t>(cells_.lattice.cell_count());
  fluid_idx_.clear();
  ghost_idx_.clear();
  halo_ghost_idx_.clear();
  lost_ = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (ghost_ref_[i] >= 0) {
      // Ghosts, owned and halo copies alike: their values are interpolated here (see ghost_pass).
      (owned_[i] ? ghost_idx_ : halo_ghost_idx_).push_back(static_cast<std::uint32_t>(i));
      auto& gn = ghosts_[static_cast<std::size_t>(ghost_ref_[i])];
      gn.node_cell = cells_.lattice.cell_of(gn.node.data());
    } else if (!owned_[i]) {
      continue;  // halo fluid: neighbours only, advanced by its owner
    } else if (cells_.cell[i] == outside) {
      lost_flag_[i] = 1;  // left the lattice: frozen, kept for output, counted as lost
      ++lost_;
    } else {
      fluid_idx_.push_back(static_cast<std::uint32_t>(i));
    }
  }
  for (int a = 0; a < D; ++a) {
    x0_[a].resize(n);
    u0_[a].resize(n);
    acc_[a].assign(n, 0.0);
    grad_[a].assign(n, 0.0);
    normal_[a].assign(n, 0.0);
    shift_[a].assign(n, 0.0);
  }
  rho0_.resize(n);
  drho_.assign(n, 0.0);
  lambda_.assign(n, 1.0);
  near_surface_.assign(n, 0);
  rows_ = cells_.lattice.row_offsets();
  if (!solids_.empty()) index_solid_ghosts();

  // Half Verlet list: for every local particle k, the particles j after it in the canonical
  // order (stencil rows ascend the sorted storage) within support + skin, kept when k or j is an
  // owned fluid particle. Each pair is evaluated once and scattered to both (Newton's third law).
  // A particle's sum then runs over its pairs in one fixed order on every rank: first the pairs
  // (k, i) with k before i, as k ascends, then its own pairs (i, j) as j ascends.
  // The gather form's full lists hold the same pairs in the same order (build_gather_lists).
  need_.assign(n, 0);
  for (const std::uint32_t i : fluid_idx_) need_[i] = 1;
  // Within a cell the fluid comes first (keys order it, and ghost keys carry the high bit):
  // fluid_end_[c] ends cell c's fluid, so a search that wants only fluid skips the wall cells.
  fluid_end_.assign(cells_.start.begin(), cells_.start.end());
  for (std::size_t i = 0; i < n; ++i)
    if (ghost_ref_[i] < 0 && cells_.cell[i] != outside) fluid_end_[cells_.cell[i]] = static_cast<std::uint32_t>(i + 1);
  if (gather_form()) build_gather_lists();
  else build_half_list();
  select_active_ghosts();
  for (int a = 0; a < D; ++a) {
    x_build_[a].resize(fluid_idx_.size());
    for (std::size_t q = 0; q < fluid_idx_.size(); ++q) x_build_[a][q] = x_[a][fluid_idx_[q]];
  }
  lists_valid_ = true;
  list_age_ = 0;
  ++list_builds_;
}

template <int D>
double Solver<D>::list_displacement() const {
  const std::size_t nf = fluid_idx_.size();
  double m2 = 0;
#pragma omp parallel for schedule(static) reduction(max : m2)
  for (std::size_t q = 0; q < nf; ++q) {
    double d2 = 0;
    for (int a = 0; a < D; ++a) {
      const double e = x_[a][fluid_idx_[q]] - x_build_[a][q];
      d2 += e * e;
    }
    m2 = std::max(m2, d2);
  }
  return std::sqrt(m2);
}

template <int D>
bool Solver<D>::keep_lists(const std::array<double, 3>& m, double dt) const {
  // m: global max |u|², max |a|, max displacement since the build. 0.49: half the skin, less
  // a margin for the rounding of the positions.
  return gather_form() && lists_valid_ && list_age_ < max_list_age &&
         m[2] + 0.5 * dt * std::sqrt(m[0]) < 0.49 * skin_;
}

template <int D>
bool Solver<D>::rebuild_due() const {
  if (!gather_form() || !lists_valid_) return true;
  std::array<double, 3> m{};
  if (global_dt_inputs_) {
    m = {(*global_dt_inputs_)[0], (*global_dt_inputs_)[1], global_displacement_};
  } else {
    if (comm_) return true;  // no reduced inputs (not after a step): ranks could disagree
    const auto d = dt_inputs();
    m = {d[0], d[1], list_displacement()};
  }
  const double dt = p_.dt_fixed ? *p_.dt_fixed : dt_from({m[0], m[1]});
  return !keep_lists(m, dt);
}

template <int D>
void Solver<D>::build_half_list() {
  const std::size_t n = key_.size();
  const auto outside = static_cast<std::uint32_t>(cells_.lattice.cell_count());
  const double rv = verlet_radius();
  const double rv2 = rv * rv;
  verlet_off_.assign(n + 1, 0);
  verlet_j_.clear();
  for (std::size_t k = 0; k < n; ++k) {
    if (cells_.cell[k] != outside) {
      double xk[D];
      for (int a = 0; a < D; ++a) xk[a] = x_[a][k];
      auto consider = [&](std::uint32_t j) {
        double r2 = 0;
        for (int a = 0; a < D; ++a) {
          const double d = xk[a] - x_[a][j];
          r2 += d * d;
        }
        if (r2 < rv2) verlet_j_.push_back(j);
      };
      const auto first = static_cast<std::uint32_t>(k + 1);
      if (!need_[k]) {  // a ghost or a halo copy: only its pairs with owned fluid
        for_each_fluid_near(cells_.cell[k], [&](std::uint32_t j) {
          if (j >= first && need_[j]) consider(j);
          return false;
        });
      } else {
        for_each_neighbour_range(cells_.cell[k], [&](std::uint32_t b, std::uint32_t e) {
          for (std::uint32_t j = std::max(b, first); j < e; ++j) consider(j);
        });
      }
    }
    verlet_off_[k + 1] = static_cast<std::uint32_t>(verlet_j_.size());
  }
}

template <int D>
void Solver<D>::build_gather_lists() {
  // For every owned fluid particle i, every local particle j != i within support + skin, found
  // through the stencil rows in ascending storage order. Summing over this list in its order is
  // the order of the half list's scatter (the pairs (k, i) as k ascends, then (i, j) as j
  // ascends), and it is each particle's alone: any thread count gives the same bits.
  // Two passes, counting then filling in place: no per-thread buffer doubles the lists' memory at
  // the peak (a build is rare once the lists are kept across steps).
  const double rv = verlet_radius();
  const double rv2 = rv * rv;
  const std::size_t nf = fluid_idx_.size();
  gl_off_.assign(nf + 1, 0);
  auto each_candidate = [&](std::uint32_t i, auto&& fn) {
    double xi[D];
    for (int a = 0; a < D; ++a) xi[a] = x_[a][i];
    for_each_neighbour_range(cells_.cell[i], [&](std::uint32_t b, std::uint32_t e) {
      for (std::uint32_t j = b; j < e; ++j) {
        double r2 = 0;
        for (int a = 0; a < D; ++a) {
          const double d = xi[a] - x_[a][j];
          r2 += d * d;
        }
        if (r2 < rv2 && j != i) fn(j);
      }
    });
  };
#pragma omp parallel for schedule(dynamic, 256)
  for (std::size_t q = 0; q < nf; ++q) {
    std::uint32_t c = 0;
    each_candidate(fluid_idx_[q], [&](std::uint32_t) { ++c; });
    gl_off_[q + 1] = c;
  }
  for (std::size_t q = 0; q < nf; ++q) gl_off_[q + 1] += gl_off_[q];
  gl_j_.resize(gl_off_[nf]);
  gl_j_.shrink_to_fit();
#pragma omp parallel for schedule(dynamic, 256)
  for (std::size_t q = 0; q < nf; ++q) {
    std::uint32_t* out = gl_j_.data() + gl_off_[q];
    each_candidate(fluid_idx_[q], [&](std::uint32_t j) { *out++ = j; });
  }
}

template <int D>
void Solver<D>::select_active_ghosts() {
  // A ghost's values matter in this step only if a fluid particle (owned or a halo copy) can come
  // within the kernel support of it, or it lies in a pressure probe's support. Those ghosts are
  // active: each keeps the fluid particles within support + skin of its node, in the canonical
  // order, for ghost_pass. Inactive ghosts hold the dry-wall state (p = 0, ρ = ρ0, u = 0) that
  // ghost_pass gives a node with no fluid.
  // Halo copies of ghosts are selected and interpolated here too, not refreshed from their owner:
  // the halo (halo_width) holds every fluid particle within support + skin of the node of any
  // ghost that owned fluid can reach, so such a ghost gets the same neighbours in the same order,
  // hence the same bits, as on its owner. A halo ghost that only halo fluid reaches may have an
  // incomplete node neighbourhood, but no owned particle pairs with it.
  const double rv = verlet_radius();
  const double rv2 = rv * rv;
  const double s2 = kernel_.support * kernel_.support;
  const auto outside = static_cast<std::uint32_t>(cells_.lattice.cell_count());
  ghost_active_.clear();
  gnode_off_.assign(1, 0);
  gnode_j_.clear();
  // fn(j) for each fluid particle within sqrt(r2max) of c, until fn returns true.
  auto fluid_within = [&](std::uint32_t cell, const double* c, double r2max, auto&& fn) {
    if (cell >= outside) return;
    for_each_fluid_near(cell, [&](std::uint32_t j) {
      double r2 = 0;
      for (int a = 0; a < D; ++a) r2 += (x_[a][j] - c[a]) * (x_[a][j] - c[a]);
      return r2 < r2max && fn(j);
    });
  };
  auto select = [&](std::uint32_t g) {
    double xg[D];
    for (int a = 0; a < D; ++a) xg[a] = x_[a][g];
    bool active = false;
    for (const auto& pr : probes_) {
      double r2 = 0;
      for (int a = 0; a < D; ++a) r2 += (xg[a] - pr[a]) * (xg[a] - pr[a]);
      active = active || r2 < s2;
    }
    if (!active) fluid_within(cells_.cell[g], xg, rv2, [&](std::uint32_t) { return active = true; });
    if (!active) {
      pres_[g] = 0.0;
      rho_[g] = p_.rho0;
      mass_[g] = p_.rho0 * p_.volume;
      for (int a = 0; a < D; ++a) u_[a][g] = 0.0;  // grad_ is zero after the sort
      return;
    }
    const GhostNode<D>& gn = ghosts_[static_cast<std::size_t>(ghost_ref_[g])];
    ghost_active_.push_back(g);
    fluid_within(gn.node_cell, gn.node.data(), rv2, [&](std::uint32_t j) {
      gnode_j_.push_back(j);
      return false;
    });
    gnode_off_.push_back(static_cast<std::uint32_t>(gnode_j_.size()));
  };
  for (const std::uint32_t g : ghost_idx_) select(g);
  for (const std::uint32_t g : halo_ghost_idx_) select(g);
}

template <int D>
void Solver<D>::ghost_pass() {
  if (solids_.empty()) ghost_pass_tank();
  else ghost_pass_solids();
}

// The tank's walls alone: this function is the ghost pass as it was before solids existed, kept
// apart, word for word and out of line, so a case without solids gives the same bits as before
// (with -march=native, GCC's FMA contraction depends on the code around an expression: a version
// of this loop with a solid branch in it changed the 2D dam break's results in the 9th digit after
// 400 steps). ghost_pass_solids is the same interpolation with the solids' wall conditions.
template <int D>
void Solver<D>::ghost_pass_tank() {
  const Kernel<D> K = kernel_;  // a local copy: stores through array pointers cannot alias it
  using Mat = Eigen::Matrix<double, D + 1, D + 1>;
  using Vec = Eigen::Matrix<double, D + 1, 1>;
  const double s2 = kernel_.support * kernel_.support;
  const double inv_h = 1.0 / p_.h;
  const double c2 = p_.c0 * p_.c0;
  const double* M = mass_.data();
  const std::size_t n_active = ghost_active_.size();
  // Each active ghost from its own node's list: the same bits for any thread count.
#pragma omp parallel for schedule(dynamic, 32)
  for (std::size_t q = 0; q < n_active; ++q) {
    const std::uint32_t g = ghost_active_[q];
    const GhostNode<D>& gn = ghosts_[static_cast<std::size_t>(ghost_ref_[g])];
    // A = Σ w d dᵀ, F = Σ w d [ρ, u]ᵀ (one column per field), d = (1, (x_j - node)/h).
    Mat A = Mat::Zero();
    Mat F = Mat::Zero();
    double lo[D + 1], hi[D + 1];  // range of each field over the node's neighbours
    for (int c = 0; c <= D; ++c) {
      lo[c] = std::numeric_limits<double>::infinity();
      hi[c] = -std::numeric_limits<double>::infinity();
    }
    int count = 0;
    for (std::uint32_t m = gnode_off_[q]; m < gnode_off_[q + 1]; ++m) {
      const std::uint32_t j = gnode_j_[m];
      Vec d;
      d(0) = 1;
      double r2 = 0;
      for (int a = 0; a < D; ++a) {
        const double da = x_[a][j] - gn.node[a];
        r2 += da * da;
        d(a + 1) = da * inv_h;
      }
      if (r2 >= s2) continue;
      const double w = K.value(std::sqrt(r2)) * M[j] / rho_[j];
      Vec f;
      f(0) = rho_[j];
      for (int a = 0; a < D; ++a) f(a + 1) = u_[a][j];
      for (int c = 0; c <= D; ++c) {
        lo[c] = std::min(lo[c], f(c));
        hi[c] = std::max(hi[c], f(c));
      }
      A.noalias() += w * d * d.transpose();
      F.noalias() += (w * d) * f.transpose();
      ++count;
    }
    double rho_n = p_.rho0;
    std::array<double, D> u_n{}, grad_n{};
    if (count > 0) {
      // Shepard values: the first row of F over Σw.
      rho_n = F(0, 0) / A(0, 0);
      for (int a = 0; a < D; ++a) u_n[a] = F(0, a + 1) / A(0, 0);
      // Linear MLS (exact for linear fields) when the node is well surrounded and the fit
      // interpolates: a density outside the range of the data it came from is an extrapolation
      // (a thin film on the wall, a splash) and keeps the Shepard value, with no gradient.
      // Velocities are clamped to their data range for the same reason.
      Eigen::LDLT<Mat> ldlt(A);
      if (count > D + 2 && ldlt.info() == Eigen::Success && ldlt.rcond() > 1e-4) {
        const Mat C = ldlt.solve(F);  // column c: value and scaled gradient of field c
        const double tol = 1e-9 * p_.rho0;
        if (C(0, 0) >= lo[0] - tol && C(0, 0) <= hi[0] + tol) {
          rho_n = C(0, 0);
          for (int a = 0; a < D; ++a) grad_n[a] = C(a + 1, 0) * inv_h;
        }
        for (int a = 0; a < D; ++a) u_n[a] = std::clamp(C(0, a + 1), lo[a + 1], hi[a + 1]);
      }
    }
    // Pressure: the node's value plus the hydrostatic increment to the ghost (Marrone 2011),
    // i.e. ∂p/∂n = ρ g·n at the wall.
    double dp = 0;
    for (int a = 0; a < D; ++a) dp += p_.gravity[a] * (x_[a][g] - gn.node[a]);
    // No tension at a wall: a ghost never pulls fluid toward it. A splash or a thin film on the
    // wall has p < 0 at its node; mirrored into the ghost, that suction drew film particles
    // through the wall and drove them faster than c0 (measured: the 3D dam break's run-up).
    const double p_g = count > 0 ? std::max(0.0, terms::pressure_from_density(rho_n, p_.rho0, c2) + rho_n * dp) : 0.0;
    pres_[g] = p_g;
    rho_[g] = terms::density_from_pressure(p_g, p_.rho0, c2);
    // Ghosts sit on the wall lattice: V = dx^D.
    mass_[g] = rho_[g] * p_.volume;
    for (int a = 0; a < D; ++a) {
      grad_[a][g] = grad_n[a];
      const bool flip = p_.no_slip || ((gn.mirror >> a) & 1u);
      u_[a][g] = flip ? -u_n[a] : u_n[a];
    }
  }
}

template <int D>
void Solver<D>::density_gradient_pass() {
  if (gather_form()) density_gradient_gather();
  else density_gradient_scatter();
}

namespace {
// λ_i, L_i <∇ρ>_i and the surface normal of one fluid particle from its sums: B (upper triangle),
// G = Σ(ρj-ρi)∇W V and Γ = Σ∇W V, particle-major as the passes accumulate them.
template <int D>
void finish_gradient(const double* ai, double& lambda, double* grad, double* normal) {
  using Mat = Eigen::Matrix<double, D, D>;
  constexpr int NB = D * (D + 1) / 2;
  Mat Bm;
  int c = 0;
  for (int a = 0; a < D; ++a)
    for (int b = a; b < D; ++b, ++c) Bm(a, b) = Bm(b, a) = ai[c];
  const double lam = min_eigenvalue<D>(Bm);
  lambda = lam;
  // L_i = B_i^{-1} (seed eq. 6). For a splash particle (λ below the isolated threshold) B is
  // nearly singular and its inverse would amplify the gradient up to 1/λ: such a particle's
  // δ-SPH term would then drive its density away (measured: a jet particle on the ceiling
  // reaching the speed of sound). It uses the plain (unrenormalised) gradient instead.
  Mat L = lam >= isolated_lambda ? Mat(Bm.inverse()) : Mat::Identity();
  Eigen::Matrix<double, D, 1> Gv, Nv;
  for (int a = 0; a < D; ++a) {
    Gv(a) = ai[NB + a];
    Nv(a) = ai[NB + D + a];
  }
  const Eigen::Matrix<double, D, 1> g = L * Gv;
  Eigen::Matrix<double, D, 1> nrm = -(L * Nv);
  const double nn = nrm.norm();
  if (nn > 0) nrm /= nn;
  for (int a = 0; a < D; ++a) {
    grad[a] = g(a);
    normal[a] = nrm(a);
  }
}
}  // namespace

template <int D>
void Solver<D>::density_gradient_gather() {
  const Kernel<D> K = kernel_;
  const std::size_t n = rho_.size();
  volume_.resize(n);
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) volume_[i] = mass_[i] / rho_[i];  // V_j = m_j / ρ_j
  constexpr int NB = D * (D + 1) / 2;
  constexpr int NA = NB + 2 * D;
  const double s2 = K.support * K.support;
  const double* Vol = volume_.data();
  std::array<const double*, D> X;
  for (int a = 0; a < D; ++a) X[a] = x_[a].data();
  const double* R = rho_.data();
  // The distance of each pair within the support is kept for the force pass (-1 for a pair of
  // the list beyond it), beside the list.
  const std::size_t nf = fluid_idx_.size();
  nbr_r_.resize(gl_j_.size());
  double* NR = nbr_r_.data();
  const std::uint32_t* GJ = gl_j_.data();
  const std::uint32_t* GO = gl_off_.data();
  const std::uint32_t* FI = fluid_idx_.data();
  // Each particle's own sums, over its list in order: the same bits for any thread count.
#pragma omp parallel for schedule(dynamic, 64)
  for (std::size_t q = 0; q < nf; ++q) {
    const std::uint32_t i = FI[q];
    double ai[NA] = {};
    double xi[D];
    for (int a = 0; a < D; ++a) xi[a] = X[a][i];
    const double rho_i = R[i];
    for (std::uint32_t m = GO[q]; m < GO[q + 1]; ++m) {
      const std::uint32_t j = GJ[m];
      double r[D];  // r_ij
      double r2 = 0;
      for (int a = 0; a < D; ++a) {
        r[a] = xi[a] - X[a][j];
        r2 += r[a] * r[a];
      }
      if (r2 >= s2) {
        NR[m] = -1;
        continue;
      }
      const double rr = std::sqrt(r2);
      NR[m] = rr;
      const double F = K.grad_factor(rr);
      const double V_j = Vol[j];
      const double w = terms::renormalisation_weight(F, V_j);
      const double drho = R[j] - rho_i;  // G_i += drho F V_j r_ij
      const double f = F * V_j;
      int c = 0;
      for (int a = 0; a < D; ++a)
        for (int b = a; b < D; ++b, ++c) {
          const double rab = r[a] * r[b];
          ai[c] += w * rab;
        }
      for (int a = 0; a < D; ++a) {
        ai[NB + a] += drho * f * r[a];
        ai[NB + D + a] += f * r[a];
      }
    }
    double g[D], nrm[D];
    finish_gradient<D>(ai, lambda_[i], g, nrm);
    for (int a = 0; a < D; ++a) {
      grad_[a][i] = g[a];
      normal_[a][i] = nrm[a];
    }
  }
}

template <int D>
void Solver<D>::density_gradient_scatter() {
  const Kernel<D> K = kernel_;
  const std::size_t n = rho_.size();
  volume_.resize(n);
  for (std::size_t i = 0; i < n; ++i) volume_[i] = mass_[i] / rho_[i];  // V_j = m_j / ρ_j
  using Mat = Eigen::Matrix<double, D, D>;
  constexpr int NB = D * (D + 1) / 2;
  const double s2 = K.support * K.support;
  const double* Vol = volume_.data();
  std::array<const double*, D> X;
  for (int a = 0; a < D; ++a) X[a] = x_[a].data();
  const double* R = rho_.data();
  // Accumulators, particle-major: B (upper triangle), G = Σ(ρj-ρi)∇W V, Γ = Σ∇W V.
  constexpr int NA = NB + 2 * D;
  acc_a_.assign(n * NA, 0.0);
  double* A = acc_a_.data();
  // The pairs within the support, and their distances, are kept for the force pass.
  nbr_off_.assign(n + 1, 0);
  nbr_j_.resize(verlet_j_.size());
  nbr_r_.resize(verlet_j_.size());
  std::uint32_t* NJ = nbr_j_.data();
  double* NR = nbr_r_.data();
  const std::uint32_t* VJ = verlet_j_.data();
  const std::uint32_t* VO = verlet_off_.data();
  std::uint32_t count = 0;
  for (std::size_t k = 0; k < n; ++k) {
    double ak[NA];
    for (int c = 0; c < NA; ++c) ak[c] = A[k * NA + c];
    double xk[D];
    for (int a = 0; a < D; ++a) xk[a] = X[a][k];
    const double rho_k = R[k], V_k = Vol[k];
    for (std::uint32_t m = VO[k]; m < VO[k + 1]; ++m) {
      const std::uint32_t j = VJ[m];
      double r[D];  // r_kj
      double r2 = 0;
      for (int a = 0; a < D; ++a) {
        r[a] = xk[a] - X[a][j];
        r2 += r[a] * r[a];
      }
      if (r2 >= s2) continue;
      const double rr = std::sqrt(r2);
      NJ[count] = j;
      NR[count] = rr;
      ++count;
      const double F = K.grad_factor(rr);
      const double V_j = Vol[j];
      const double wk = terms::renormalisation_weight(F, V_j), wj = terms::renormalisation_weight(F, V_k);
      const double drho = R[j] - rho_k;  // G_k += drho F V_j r_kj;  G_j += drho F V_k r_kj
      const double fk = F * V_j, fj = F * V_k;
      double* aj = &A[static_cast<std::size_t>(j) * NA];
      int c = 0;
      for (int a = 0; a < D; ++a)
        for (int b = a; b < D; ++b, ++c) {
          const double rab = r[a] * r[b];
          ak[c] += wk * rab;
          aj[c] += wj * rab;
        }
      for (int a = 0; a < D; ++a) {
        ak[NB + a] += drho * fk * r[a];
        aj[NB + a] += drho * fj * r[a];
        ak[NB + D + a] += fk * r[a];
        aj[NB + D + a] -= fj * r[a];
      }
    }
    nbr_off_[k + 1] = count;
    for (int c = 0; c < NA; ++c) A[k * NA + c] = ak[c];
  }
  for (const std::uint32_t i : fluid_idx_) {
    const double* ai = &A[static_cast<std::size_t>(i) * NA];
    Mat Bm;
    int c = 0;
    for (int a = 0; a < D; ++a)
      for (int b = a; b < D; ++b, ++c) Bm(a, b) = Bm(b, a) = ai[c];
    const double lam = min_eigenvalue<D>(Bm);
    lambda_[i] = lam;
    // L_i = B_i^{-1} (seed eq. 6). For a splash particle (λ below the isolated threshold) B is
    // nearly singular and its inverse would amplify the gradient up to 1/λ: such a particle's
    // δ-SPH term would then drive its density away (measured: a jet particle on the ceiling
    // reaching the speed of sound). It uses the plain (unrenormalised) gradient instead.
    Mat L = lam >= isolated_lambda ? Mat(Bm.inverse()) : Mat::Identity();
    Eigen::Matrix<double, D, 1> Gv, Nv;
    for (int a = 0; a < D; ++a) {
      Gv(a) = ai[NB + a];
      Nv(a) = ai[NB + D + a];
    }
    const Eigen::Matrix<double, D, 1> g = L * Gv;
    Eigen::Matrix<double, D, 1> nrm = -(L * Nv);
    const double nn = nrm.norm();
    if (nn > 0) nrm /= nn;
    for (int a = 0; a < D; ++a) {
      grad_[a][i] = g(a);
      normal_[a][i] = nrm(a);
    }
  }
}

template <int D>
template <bool Delta, bool Shift>
void Solver<D>::force_pass_dispatch() {
  // The pass as it was before solids, word for word, for a case without them (see ghost_pass_tank);
  // with solids, the same pass that also sums the fluid's force on each solid (solver_solids.cpp).
  if (solids_.empty()) force_pass<Delta, Shift>();
  else force_pass_solids<Delta, Shift>();
}

template <int D>
template <bool Delta, bool Shift>
void Solver<D>::force_pass() {
  // Gather form: each owned fluid particle sums the terms of its pairs within the support (the
  // density-gradient pass's list of them), in its list's order, alone: any thread count gives
  // the same bits. Each term is the scatter form's k-side term of the pair (i, j).
  const Kernel<D> K = kernel_;
  const double* Vol = volume_.data();
  const double alpha_h_c = p_.alpha * p_.h * p_.c0;
  const double eps_h2 = visc_eps * p_.h * p_.h;
  const double delta_h_c = p_.delta * p_.h * p_.c0;
  const double inv_W_dx = 1.0 / K.value(p_.dx);
  std::array<const double*, D> X, U, Gr;
  for (int a = 0; a < D; ++a) {
    X[a] = x_[a].data();
    U[a] = u_[a].data();
    Gr[a] = grad_[a].data();
  }
  const double* R = rho_.data();
  const double* P = pres_.data();
  const double* Lam = lambda_.data();
  // Accumulators: pressure term (before 1/ρ), viscous term, shifting ∇C, divergence (before ρ),
  // δ diffusion (before δ h c), near-surface flag.
  constexpr int NF = 3 * D + 3;
  constexpr int AP = 0, AV = D, SH = 2 * D, DIV = 3 * D, DIF = 3 * D + 1, NEAR = 3 * D + 2;
  const std::uint32_t* GJ = gl_j_.data();
  const double* NR = nbr_r_.data();
  const std::uint32_t* GO = gl_off_.data();
  const std::uint32_t* FI = fluid_idx_.data();
  const std::size_t nf = fluid_idx_.size();
  double max_acc = 0;
#pragma omp parallel for schedule(dynamic, 64) reduction(max : max_acc)
  for (std::size_t q = 0; q < nf; ++q) {
    const std::uint32_t i = FI[q];
    double ai[NF] = {};
    double xi[D], ui[D], gi[D];
    for (int a = 0; a < D; ++a) {
      xi[a] = X[a][i];
      ui[a] = U[a][i];
      gi[a] = Gr[a][i];
    }
    const double rho_i = R[i], p_i = P[i];
    for (std::uint32_t m = GO[q]; m < GO[q + 1]; ++m) {
      const double rr = NR[m];
      if (rr < 0) continue;  // beyond the support now
      const std::uint32_t j = GJ[m];
      double r[D];  // r_ij
      for (int a = 0; a < D; ++a) r[a] = xi[a] - X[a][j];
      const double r2 = rr * rr;
      const double F = K.grad_factor(rr);
      const double V_j = Vol[j];
      double ur = 0;  // u_ij · r_ij
      for (int a = 0; a < D; ++a) ur += (ui[a] - U[a][j]) * r[a];
      const double cp = terms::pressure(p_i, P[j], F, V_j);
      const double cv = terms::viscosity(alpha_h_c, ur, r2, eps_h2, F, V_j);
      ai[DIV] += terms::divergence(ur, F, V_j);
      if constexpr (Delta) {
        double gr = 0;
        for (int a = 0; a < D; ++a) gr += (gi[a] + Gr[a][j]) * r[a];
        ai[DIF] += terms::density_diffusion(rho_i, R[j], gr, F, V_j);
      }
      double cs = 0;
      if constexpr (Shift) {
        const double W = K.value(rr);
        cs = terms::shifting(W, inv_W_dx, F, V_j);
        if (Lam[j] < surface_lambda) ai[NEAR] = 1;
      }
      for (int a = 0; a < D; ++a) {
        ai[AP + a] += cp * r[a];
        ai[AV + a] += cv * r[a];
        if constexpr (Shift) ai[SH + a] += cs * r[a];
      }
    }
    double a2 = 0;
    for (int a = 0; a < D; ++a) {
      const double acc = ai[AP + a] / rho_i + ai[AV + a] + p_.gravity[a];
      acc_[a][i] = acc;
      a2 += acc * acc;
      if constexpr (Shift) shift_[a][i] = ai[SH + a];
    }
    if constexpr (Shift) near_surface_[i] = ai[NEAR] != 0;
    max_acc = std::max(max_acc, a2);
    drho_[i] = rho_i * ai[DIV] + (Delta ? delta_h_c * ai[DIF] : 0.0);
  }
  max_acc_ = std::sqrt(max_acc);
}

template <int D>
void Solver<D>::compute_rates(bool with_shifting) {
  ghost_pass();  // owned and halo ghosts: no refresh (see select_active_ghosts)
  density_gradient_pass();
  refresh(group_gradient);
  const bool delta = p_.delta > 0;
  if (delta && with_shifting) force_pass_dispatch<true, true>();
  else if (delta) force_pass_dispatch<true, false>();
  else if (with_shifting) force_pass_dispatch<false, true>();
  else force_pass_dispatch<false, false>();
}

template <int D>
std::array<double, 2> Solver<D>::dt_inputs() const {
  double umax2 = 0;
  for (const std::uint32_t i : fluid_idx_) {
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
void Solver<D>::keep_inside_walls() {
  // Ghost walls repel only through pressure; a particle that still crosses a wall surface is
  // mirrored back (and counted, so a run can show that it never happened).
  for (const std::uint32_t i : fluid_idx_) {
    for (int a = 0; a < D; ++a) {
      double& xa = x_[a][i];
      if (xa < tank_.min[a]) {
        xa = 2 * tank_.min[a] - xa;
        u_[a][i] = std::abs(u_[a][i]);
        ++wall_reflections_;
      } else if (xa > tank_.max[a] && !(open_top_ && a == vertical_axis)) {
        xa = 2 * tank_.max[a] - xa;
        u_[a][i] = -std::abs(u_[a][i]);
        ++wall_reflections_;
      }
    }
  }
}

template <int D>
double Solver<D>::step() {
  double dt = 0;
  if (gather_form()) {
    // The dt inputs and the displacement since the build, global (reduced by the caller, or here).
    std::array<double, 3> m{};
    if (global_dt_inputs_) {
      m = {(*global_dt_inputs_)[0], (*global_dt_inputs_)[1], global_displacement_};
    } else {
      const auto d = dt_inputs();
      m = {d[0], d[1], list_displacement()};
      if (comm_) comm_->max(m.data(), 3);  // one reduction for all three
    }
    dt = p_.dt_fixed ? *p_.dt_fixed : dt_from({m[0], m[1]});
    if (keep_lists(m, dt)) {
      ++list_age_;
      refresh(group_state);  // the halo copies at t^n (their owners moved them last step)
    } else {
      if (comm_) comm_->redistribute(*this);
      sort_particles();
    }
  } else {
    if (comm_) comm_->redistribute(*this);
    sort_particles();
    if (p_.dt_fixed) dt = *p_.dt_fixed;
    else if (global_dt_inputs_) dt = dt_from(*global_dt_inputs_);  // reduced by the caller
    else dt = stable_dt();
  }
  global_dt_inputs_.reset();
  global_displacement_ = 0;
  const std::uint32_t* FI = fluid_idx_.data();
  const std::size_t nf = fluid_idx_.size();
  // The loops over the fluid below are elementwise (one particle each): threaded, same bits.
#pragma omp parallel for schedule(static)
  for (std::size_t q = 0; q < nf; ++q) {
    const std::uint32_t i = FI[q];
    for (int a = 0; a < D; ++a) {
      x0_[a][i] = x_[a][i];
      u0_[a][i] = u_[a][i];
    }
    rho0_[i] = rho_[i];
  }
  const double c2 = p_.c0 * p_.c0;

  // Predictor: half step with the rates at t^n.
  compute_rates(false);
  if (has_free_) advance_bodies(dt, false);  // free bodies to t^{n+1/2} (solver_solids.cpp)
  // The largest displacement, and the first particle (in storage order) that has it.
  double disp2 = 0;
  std::size_t fastest_q = 0;
#pragma omp parallel
  {
    double d2_mine = 0;
    std::size_t q_mine = 0;
#pragma omp for schedule(static) nowait
    for (std::size_t q = 0; q < nf; ++q) {
      const std::uint32_t i = FI[q];
      double d2 = 0;  // |x^{n+1/2} - x at the build|²
      for (int a = 0; a < D; ++a) {
        const double dxa = 0.5 * dt * u0_[a][i];
        x_[a][i] = x0_[a][i] + dxa;
        u_[a][i] = u0_[a][i] + 0.5 * dt * acc_[a][i];
        const double e = x_[a][i] - x_build_[a][q];
        d2 += e * e;
      }
      if (d2 > d2_mine) {
        d2_mine = d2;
        q_mine = q;
      }
      rho_[i] = rho0_[i] + 0.5 * dt * drho_[i];
      pres_[i] = terms::pressure_from_density(rho_[i], p_.rho0, c2);
    }
#pragma omp critical
    if (d2_mine > disp2 || (d2_mine == disp2 && q_mine < fastest_q)) {
      disp2 = d2_mine;
      fastest_q = q_mine;
    }
  }
  const std::uint32_t fastest = nf ? FI[fastest_q] : 0;
  // Checked on each rank's own particles, with no reduction: a particle that outran the
  // neighbour-list skin since the build (only possible in the step right after one, see
  // keep_lists) makes the step invalid, and check_stability reports it (exit 3).
  skin_violation_ = std::sqrt(disp2) > 0.5 * skin_ ? std::optional<std::uint64_t>(gid(fastest)) : std::nullopt;
  refresh(group_state);
  if (!solids_.empty()) place_solids(t_ + 0.5 * dt, false);  // the solids at the corrector's stage

  // Corrector: rates at t^{n+1/2}; φ^{n+1} = φ^n + dt F^{n+1/2}, r^{n+1} = r^n + dt u^{n+1/2}.
  compute_rates(p_.shifting);
  if (has_free_) advance_bodies(dt, true);  // free bodies to t^{n+1}
  const double shift_coef = -shift_A * p_.h * dt;  // times |u_i|: Lind et al. 2012, Khayyer et al. 2017
  const double shift_max = 0.2 * p_.dx;
#pragma omp parallel for schedule(static)
  for (std::size_t q = 0; q < nf; ++q) {
    const std::uint32_t i = FI[q];
    for (int a = 0; a < D; ++a) {
      const double uh = u0_[a][i] + 0.5 * dt * acc_[a][i];
      x_[a][i] = x0_[a][i] + dt * uh;
      u_[a][i] = u0_[a][i] + dt * acc_[a][i];
    }
    rho_[i] = rho0_[i] + dt * drho_[i];
    pres_[i] = terms::pressure_from_density(rho_[i], p_.rho0, c2);
    if (p_.shifting) {
      // Shifting δr = -A h |u| dt ∇C (Lind et al. 2012; Khayyer, Gotoh & Shimizu 2017, with the
      // anti-clumping term of Sun et al. 2017 in ∇C). Proportional to the particle's own motion,
      // so fluid at rest is not stirred. Free-surface treatment: none for
      // isolated particles, only tangential at the free surface and within one kernel support
      // of it (where the truncated support would push particles out of the fluid), full in the bulk.
      const double lam = lambda_[i];
      if (lam < isolated_lambda) continue;
      double s[D];
      double sn = 0, speed2 = 0;
      for (int a = 0; a < D; ++a) speed2 += u_[a][i] * u_[a][i];
      const double coef = shift_coef * std::sqrt(speed2);
      for (int a = 0; a < D; ++a) {
        s[a] = coef * shift_[a][i];
        sn += s[a] * normal_[a][i];
      }
      if (lam < surface_lambda || near_surface_[i])
        for (int a = 0; a < D; ++a) s[a] -= sn * normal_[a][i];
      double s2 = 0;
      for (int a = 0; a < D; ++a) s2 += s[a] * s[a];
      const double scale = s2 > shift_max * shift_max ? shift_max / std::sqrt(s2) : 1.0;
      for (int a = 0; a < D; ++a) x_[a][i] += scale * s[a];
    }
  }
  if (sponge_.enabled) apply_sponge(dt);
  keep_inside_walls();
  t_ += dt;
  if (!solids_.empty()) {
    place_solids(t_, false);  // where the next step's migration and the outputs find them
    keep_outside_solids(dt);
  }
  ++steps_;
  return dt;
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
  std::size_t excursions = 0;
  const double c0_2 = p_.c0 * p_.c0;
  for (const std::uint32_t i : fluid_idx_) {
    double u2 = 0;
    for (int a = 0; a < D; ++a) u2 += u_[a][i] * u_[a][i];
    if (u2 > c0_2) consider(i, "flow faster than the speed of sound c0");
    bool finite = std::isfinite(rho_[i]);
    for (int a = 0; a < D; ++a) finite = finite && std::isfinite(x_[a][i]) && std::isfinite(u_[a][i]);
    const double dev = std::abs(rho_[i] / p_.rho0 - 1.0);
    const bool surface = lambda_[i] < surface_lambda || near_surface_[i];
    if (!finite) consider(i, "non-finite state (NaN or Inf)");
    else if (dev > density_hard_band) consider(i, "density outside the band (0, 2] rho0");
    else if (dev > density_band && !surface) consider(i, "density outside the band [0.7, 1.3] rho0 in the bulk");
    else if (dev > density_band) ++excursions;
  }
  excursions_ += excursions;
  if (!worst && static_cast<double>(lost_) > lost_fraction_limit * static_cast<double>(n_fluid_)) {
    for (std::size_t i = 0; i < key_.size(); ++i)
      if (lost_flag_[i] && owned_[i]) consider(static_cast<std::uint32_t>(i), "bulk loss of particles (more than 1% left the domain)");
  }
  return worst;
}

template <int D>
void Solver<D>::pack(int group, std::size_t i, double* out) const {
  int k = 0;
  switch (group) {
    case group_state:
      for (int a = 0; a < D; ++a) out[k++] = x_[a][i];
      for (int a = 0; a < D; ++a) out[k++] = u_[a][i];
      out[k++] = rho_[i];
      out[k++] = pres_[i];
      out[k++] = mass_[i];
      break;
    case group_gradient:
      for (int a = 0; a < D; ++a) out[k++] = grad_[a][i];
      out[k++] = lambda_[i];
      break;
    default: {
      pack(group_state, i, out);
      k = group_size(group_state);
      std::memcpy(&out[k++], &key_[i], sizeof(double));
      out[k++] = ghost_ref_[i];
      out[k++] = lost_flag_[i];
    }
  }
}

template <int D>
void Solver<D>::unpack(int group, std::size_t i, const double* in) {
  int k = 0;
  switch (group) {
    case group_state:
      for (int a = 0; a < D; ++a) x_[a][i] = in[k++];
      for (int a = 0; a < D; ++a) u_[a][i] = in[k++];
      rho_[i] = in[k++];
      pres_[i] = in[k++];
      mass_[i] = in[k++];
      break;
    case group_gradient:
      for (int a = 0; a < D; ++a) grad_[a][i] = in[k++];
      lambda_[i] = in[k++];
      break;
    default: {
      unpack(group_state, i, in);
      k = group_size(group_state);
      std::memcpy(&key_[i], &in[k++], sizeof(double));
      ghost_ref_[i] = static_cast<std::int32_t>(in[k++]);
      lost_flag_[i] = static_cast<std::uint8_t>(in[k++]);
    }
  }
}

template <int D>
void Solver<D>::rebuild(const std::vector<std::uint32_t>& keep, const std::vector<double>& arrivals,
                        const std::vector<double>& halo) {
  constexpr int rs = group_size(group_record);
  const std::size_t n_arr = arrivals.size() / rs, n_halo = halo.size() / rs;
  const std::size_t n = keep.size() + n_arr + n_halo;
  // Gather the kept particles' records first, then lay out the new storage.
  std::vector<double> kept(keep.size() * rs);
  for (std::size_t k = 0; k < keep.size(); ++k) pack(group_record, keep[k], &kept[k * rs]);
  for (int a = 0; a < D; ++a) {
    x_[a].resize(n);
    u_[a].resize(n);
  }
  rho_.resize(n);
  pres_.resize(n);
  mass_.resize(n);
  key_.resize(n);
  ghost_ref_.resize(n);
  lost_flag_.resize(n);
  owned_.assign(n, 1);
  for (std::size_t k = 0; k < keep.size(); ++k) unpack(group_record, k, &kept[k * rs]);
  for (std::size_t k = 0; k < n_arr; ++k) unpack(group_record, keep.size() + k, &arrivals[k * rs]);
  for (std::size_t k = 0; k < n_halo; ++k) {
    const std::size_t i = keep.size() + n_arr + k;
    unpack(group_record, i, &halo[k * rs]);
    owned_[i] = 0;
  }
  // The work arrays (gradients, λ) are sized by the sort that always follows.
}

template <int D>
double Solver<D>::halo_width() const {
  // Per axis, with rv the Verlet radius (the support plus the skin the fluid may move within a
  // step), for the interpolation of the ghosts, whose MLS needs the fluid within rv of the node:
  // - an owned ghost: with the subdomain edge inside the wall, its node lies up to
  //   2 (layers - 1/2) dx outside the box (a ghost at depth d has its node at 2d from it);
  // - a halo ghost that owned fluid can reach (every rank interpolates those itself): it lies
  //   within rv of the box, and its node no further out (a node is mirrored towards the fluid,
  //   never away from a box that holds fluid), so the node's fluid lies within 2 rv.
  // Either covers the Verlet radius that pairs need.
  const double rv = verlet_radius();
  const double tank = std::max(2.0 * (wall_layers_ - 0.5) * p_.dx + rv, 2.0 * rv);
  // A solid ghost's node lies up to 2 (layers - 1/2) dx from it in any direction (not always
  // towards the fluid that reaches the ghost: a plate's other side), so a halo ghost within rv of
  // the box has its node's fluid within 2 rv + 2 (layers - 1/2) dx.
  if (!solids_.empty()) return std::max(tank, 2.0 * rv + 2.0 * (wall_layers_ - 0.5) * p_.dx);
  return tank;
}

template <int D>
double Solver<D>::halo_width_of(const double* rec) const {
  // Every particle a neighbour's fluid can pair with lies within the Verlet radius of its box.
  // The wider halo serves only the MLS of the neighbour's ghosts (its own and its halo copies),
  // whose nodes lie within (layers - 1/2) dx of a wall: only fluid within that plus the Verlet
  // radius of a wall needs it.
  const double rv = verlet_radius();
  if (record_is_ghost(rec)) return rv;
  const double reach = (wall_layers_ - 0.5) * p_.dx + rv;
  for (int a = 0; a < D; ++a) {
    if (rec[a] - tank_.min[a] < reach) return halo_width();
    if (tank_.max[a] - rec[a] < reach && !(open_top_ && a == vertical_axis)) return halo_width();
  }
  if (!solids_.empty() && near_solid(rec)) return halo_width();
  return rv;
}

template <int D>
void Solver<D>::attach(Communicator<D>* comm) {
  comm_ = comm;
  reshuffle();
}

template <int D>
void Solver<D>::reshuffle() {
  if (!comm_) return;
  comm_->redistribute(*this);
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

// The solid instances of the force pass (force_pass_solids) are compiled in solver_solids.cpp.

template class Solver<2>;
template class Solver<3>;

}  // namespace sph
