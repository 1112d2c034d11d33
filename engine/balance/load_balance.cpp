#include "balance/load_balance.hpp"

#include <algorithm>
#include <cmath>

#include "comm/collectives.hpp"

namespace sph::balance {

template <int D>
LoadBalance<D>::LoadBalance(const io::CaseConfig& cfg, MPI_Comm comm)
    : cfg_(cfg), comm_(comm), ranks_(comm::size_of(comm)) {}

template <int D>
double LoadBalance<D>::local_load(const Solver<D>& solver, const comm::Exchange<D>& exchange,
                                  const std::string& measure, double sph_s, double cpu_s) const {
  if (measure == "time") return sph_s;
  if (measure == "cpu_time") return cpu_s;
  // The particle count: the owned fluid, twice the active ghosts (each is fitted at every stage;
  // a wall ghost no fluid reaches costs nothing but its place in the sort), and the halo.
  return static_cast<double>(solver.fluid_index().size() + 2 * solver.active_ghost_count() + exchange.halo_count());
}

template <int D>
void LoadBalance<D>::start(Solver<D>& solver, comm::Exchange<D>& exchange, bool restarted) {
  rules_ = {solver.params().dx, solver.halo_width(), cfg_.lb_tolerance, true};
  if (cfg_.lb_initial && !restarted) initial(solver, exchange);
  rules_.sum_columns = cfg_.lb_measure == "particles";
}

namespace {

// Every boundary of a decomposition, in one list (x, then y per column, then z per stack).
template <int D>
std::vector<double> all_bounds(const comm::Decomposition<D>& dec) {
  std::vector<double> b(dec.x_bounds().begin(), dec.x_bounds().end());
  for (int c = 0; c < dec.grid()[0]; ++c) b.insert(b.end(), dec.y_bounds(c).begin(), dec.y_bounds(c).end());
  if constexpr (D == 3)
    for (int st = 0; st < dec.grid()[0] * dec.grid()[1]; ++st)
      b.insert(b.end(), dec.z_bounds(st).begin(), dec.z_bounds(st).end());
  return b;
}

}  // namespace

// The direct cut (load_balance.initial), before the particles are distributed: every rank still
// holds them all, so every rank computes the same boundaries with no communication. Each particle
// carries the particle measure's weight (fluid 1, active ghosts 2; the halo is left to the
// iterations). The x boundaries split the profile along x evenly, then each column's y boundaries
// its own profile along y, then in 3D each stack's z boundaries. One distribution, where
// one-spacing moves took as many iterations as the boundaries were spacings from balance (at 1,920
// ranks, more than the iterations' 1,000).
template <int D>
void initial_cut(const Solver<D>& solver, comm::Decomposition<D>& dec, double min_width) {
  const auto grid = dec.grid();
  const double w = solver.params().dx;
  const auto& x = solver.x();
  std::vector<std::pair<std::uint32_t, long>> items;  // (particle, weight)
  for (const std::uint32_t i : solver.fluid_index()) items.emplace_back(i, 1L);
  for (const std::uint32_t g : solver.active_ghosts()) items.emplace_back(g, 2L);
  // Along axis a: one profile for each group (column, stack) that the boundaries before it made.
  auto level = [&](int a, int groups, auto&& group_of, auto&& bounds_of) {
    const std::vector<double>& first = bounds_of(0);
    const double lo = first.front(), hi = first.back();
    const auto bins = static_cast<std::size_t>(std::max(1.0, std::ceil((hi - lo) / w)));
    std::vector<long> hist(bins * static_cast<std::size_t>(groups), 0L);
    for (const auto& [i, wt] : items) {
      double pos[D];
      for (int b = 0; b < D; ++b) pos[b] = x[b][i];
      hist[static_cast<std::size_t>(group_of(pos)) * bins + profile_bin(pos[a], lo, w, bins)] += wt;
    }
    for (int gr = 0; gr < groups; ++gr) {
      std::vector<double>& bounds = bounds_of(gr);
      const auto from = hist.begin() + static_cast<std::ptrdiff_t>(static_cast<std::size_t>(gr) * bins);
      auto b = cut_profile(std::vector<long>(from, from + static_cast<std::ptrdiff_t>(bins)), bounds.front(),
                           bounds.back(), w, static_cast<int>(bounds.size()) - 1, min_width);
      if (!b.empty()) bounds = std::move(b);
    }
  };
  // the subdomain coordinates of a position, by the boundaries placed so far
  auto at = [&](const double* p) { return dec.coords_of(dec.owner(p)); };
  if (grid[0] > 1)
    level(0, 1, [](const double*) { return 0; }, [&](int) -> std::vector<double>& { return dec.x_bounds(); });
  if (grid[1] > 1)
    level(1, grid[0], [&](const double* p) { return at(p)[0]; },
          [&](int k) -> std::vector<double>& { return dec.y_bounds(k); });
  if constexpr (D == 3) {
    if (grid[2] > 1)
      level(2, grid[0] * grid[1],
            [&](const double* p) {
              const auto c = at(p);
              return c[0] * grid[1] + c[1];
            },
            [&](int st) -> std::vector<double>& { return dec.z_bounds(st); });
  }
}

// Boundary iterations without advancing the physics, by particle count, until E_max < e_d (at
// most 1000). No particle moves, so every move is one spacing, and the next split depends on the
// split alone: when a move would return to a split already left, the moves have entered a cycle
// (e_d = 0, or a tolerance the counts cannot reach, makes them go back and forth), and the
// iteration stops with the split of the lowest E_max seen. A plateau (moves through empty space,
// E_max unchanged) visits new splits and goes on. The loads are allgathered, so every rank decides
// alike.
template <int D>
void LoadBalance<D>::initial(Solver<D>& solver, comm::Exchange<D>& exchange) {
  const double same = 1e-6 * solver.params().dx;  // a move and its reverse may differ in the last bit
  auto seen_before = [&](const std::vector<std::vector<double>>& seen, const std::vector<double>& b) {
    return std::any_of(seen.begin(), seen.end(), [&](const std::vector<double>& v) {
      for (std::size_t k = 0; k < b.size(); ++k)
        if (std::abs(v[k] - b[k]) > same) return false;
      return true;
    });
  };
  std::vector<std::vector<double>> seen;
  comm::Decomposition<D> best = exchange.decomposition();
  double best_e = 0;
  bool best_in_place = true;
  for (initial_iterations_ = 0; initial_iterations_ < 1000; ++initial_iterations_) {
    const double mine = local_load(solver, exchange, "particles", 0, 0);
    const auto loads = comm::all_gather(comm_, {&mine, 1});
    const double e = imbalance(loads);
    best_in_place = initial_iterations_ == 0 || e < best_e;
    if (best_in_place) {
      best = exchange.decomposition();
      best_e = e;
    }
    if (e < cfg_.lb_tolerance) break;
    comm::Decomposition<D> dec = exchange.decomposition();
    seen.push_back(all_bounds(dec));
    if (!rebalance(dec, loads, rules_)) break;
    if (seen_before(seen, all_bounds(dec))) break;  // a cycle
    exchange.set_decomposition(dec);
    solver.reshuffle();
    best_in_place = false;
  }
  initial_e_max_ = best_e;
  if (!best_in_place) {
    exchange.set_decomposition(best);
    solver.reshuffle();
  }
}

template <int D>
double LoadBalance<D>::check(Solver<D>& solver, comm::Exchange<D>* exchange, double sph_s, double cpu_s) {
  if (!exchange || cfg_.lb_measure == "none") return 0.0;
  // The time measures are summed over the steps since the last check, not one step's.
  sph_s_ += sph_s;
  cpu_s_ += cpu_s;
  if (solver.steps() % cfg_.lb_interval != 0) return 0.0;
  const double t0 = comm::wall_seconds();
  constexpr int w = 1 + 2 * D;
  std::array<double, w> mine{};
  mine[0] = local_load(solver, *exchange, cfg_.lb_measure, sph_s_, cpu_s_);
  sph_s_ = cpu_s_ = 0.0;
  const auto crossed = exchange->take_crossings();
  std::copy(crossed.begin(), crossed.end(), mine.begin() + 1);
  const std::vector<double> all = comm::all_gather(comm_, mine);
  std::vector<double> loads(static_cast<std::size_t>(ranks_));
  Crossings<D> cross;
  if (cfg_.lb_step == "crossing") cross.resize(static_cast<std::size_t>(ranks_));
  for (std::size_t r = 0; r < loads.size(); ++r) {
    loads[r] = all[r * w];
    if (!cross.empty()) std::copy_n(all.begin() + static_cast<std::ptrdiff_t>(r * w + 1), 2 * D, cross[r].begin());
  }
  e_max_.push_back(imbalance(loads));
  comm::Decomposition<D> dec = exchange->decomposition();
  if (e_max_.back() > cfg_.lb_tolerance && rebalance(dec, loads, rules_, cross)) exchange->set_decomposition(dec);
  return comm::wall_seconds() - t0;
}

template <int D>
io::json LoadBalance<D>::summary(double check_time_share, double critical_path_s) const {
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
  lb["check_time_share"] = check_time_share;
  lb["critical_path_s"] = critical_path_s;
  lb["initial_iterations"] = initial_iterations_;
  lb["initial_e_max"] = initial_e_max_;
  return lb;
}

template class LoadBalance<2>;
template class LoadBalance<3>;
template void initial_cut(const Solver<2>&, comm::Decomposition<2>&, double);
template void initial_cut(const Solver<3>&, comm::Decomposition<3>&, double);

}  // namespace sph::balance
