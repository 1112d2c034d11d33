// The particle store: the canonical storage order (sorted by cell and key, with the per-step
// index lists and work arrays sized to it), its field groups, and the migration and halo
// plans of the comm layer that move them (redistribute, the refreshes).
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

namespace sph {

namespace {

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
  if (comm_) refresh_plan_.permute(ord);  // the plan follows its particles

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
  for (int a = 0; a < D; ++a) grad_[a].assign(n, 0.0);
  lambda_.assign(n, 1.0);
  size_scratch(true);
  rows_ = cells_.lattice.row_offsets();
  if (!solids_.empty()) index_solid_ghosts();

  // The full Verlet lists: for every owned fluid particle, every local particle within support +
  // skin, in the canonical order (stencil rows ascend the sorted storage), the same on every rank.
  need_.assign(n, 0);
  for (const std::uint32_t i : fluid_idx_) need_[i] = 1;
  // Within a cell the fluid comes first (keys order it, and ghost keys carry the high bit):
  // fluid_end_[c] ends cell c's fluid, so a search that wants only fluid skips the wall cells.
  fluid_end_.assign(cells_.start.begin(), cells_.start.end());
  for (std::size_t i = 0; i < n; ++i)
    if (ghost_ref_[i] < 0 && cells_.cell[i] != outside) fluid_end_[cells_.cell[i]] = static_cast<std::uint32_t>(i + 1);
  build_gather_lists();
  select_active_ghosts();
  if (solids_.empty()) split_for_overlap();  // with solids the passes run in blocking order
  record_solid_build();
  contact_q_.clear();
  if (p_.contact > 0) {
    const double reach = p_.contact + skin_;
    for (std::size_t q = 0; q < fluid_idx_.size(); ++q) {
      const std::uint32_t i = fluid_idx_[q];
      bool near = false;
      for (int a = 0; a < D; ++a)
        near = near || x_[a][i] - tank_.min[a] < reach || (tank_.max[a] - x_[a][i] < reach && !(open_top_ && a == vertical_axis));
      if (near) contact_q_.push_back(static_cast<std::uint32_t>(q));
    }
  }
  for (int a = 0; a < D; ++a) {
    x_build_[a].resize(fluid_idx_.size());
    for (std::size_t q = 0; q < fluid_idx_.size(); ++q) x_build_[a][q] = x_[a][fluid_idx_[q]];
  }
  lists_valid_ = true;
  list_age_ = 0;
}

template <int D>
FieldSet Solver<D>::fields(int group) {
  FieldSet f;
  switch (group) {
    case group_state:
      // A fluid particle's mass is fixed (the halo's record carried it) and its pressure is the
      // equation of state's of its density: end_refresh computes that for the copies.
      f.add(x_).add(u_).add(rho_);
      break;
    case group_gradient:
      f.add(grad_).add(lambda_);
      break;
    default:
      f.add(x_).add(u_).add(rho_).add(pres_).add(mass_).add(key_).add(ghost_ref_).add(lost_flag_);
  }
  return f;
}

template <int D>
void Solver<D>::redistribute() {
  // Migration: the comm layer plans it from the positions (its decomposition decides), and the
  // records move with the plan. The storage then holds the owned particles, kept ones first.
  std::array<const double*, D> pos;
  for (int a = 0; a < D; ++a) pos[a] = x_[a].data();
  FieldSet record = fields(group_record);
  const MigrationPlan migration = comm_->plan_migration(pos, owned_.data(), key_.data(), key_.size());
  comm_->migrate(migration, record);
  // Halo: every owned particle within its own halo width (halo_width_of) of an adjacent
  // subdomain is copied there; the copies follow the owned particles.
  const std::size_t n_owned = key_.size();
  std::vector<double> width(n_owned);
  for (std::size_t i = 0; i < n_owned; ++i) width[i] = halo_width_of(i);
  for (int a = 0; a < D; ++a) pos[a] = x_[a].data();
  const CommPlan halo = comm_->plan_halo(pos, width.data(), n_owned);
  record.resize(n_owned + halo.import_count());
  comm_->gather(halo, record, group_record);
  owned_.assign(key_.size(), 0);
  std::fill_n(owned_.begin(), n_owned, std::uint8_t{1});
  // Refreshes move fluid only: every rank interpolates its halo ghosts itself.
  refresh_plan_ = halo.subset([&](std::uint32_t i) { return ghost_ref_[i] < 0; });
  // The work arrays (gradients, λ) are sized by the sort that always follows.
}

template <int D>
void Solver<D>::begin_refresh(int group) {
  if (!comm_) return;
  refresh_fields_ = fields(group);
  refresh_group_ = group;
  comm_->begin_gather(refresh_plan_, refresh_fields_, group);
}

template <int D>
void Solver<D>::end_refresh() {
  if (!comm_) return;
  comm_->end_gather(refresh_plan_, refresh_fields_);
  if (refresh_group_ != group_state) return;
  const double c2 = p_.c0 * p_.c0;
  for (const auto& slots : refresh_plan_.imports)
    for (const std::uint32_t i : slots) pres_[i] = terms::pressure_from_density(rho_[i], p_.rho0, c2);
}

template <int D>
void Solver<D>::size_scratch(bool zero) {
  // The integrator's and the passes' own fields (x0, u0, rates, normal, shifting) exist for the
  // owned fluid only, by position q in fluid_idx_: ghosts and halo copies (about as many as the
  // fluid in 3D) do not carry them (issue 15, memory). The density gradient and λ are read at
  // every neighbour, so they stay per local particle.
  const std::size_t nf = fluid_idx_.size();
  if (!zero && rho0_.size() == nf) return;
  for (int a = 0; a < D; ++a) {
    x0_[a].resize(nf);
    u0_[a].resize(nf);
    acc_[a].assign(nf, 0.0);
    normal_[a].assign(nf, 0.0);
    shift_[a].assign(nf, 0.0);
  }
  rho0_.resize(nf);
  drho_.assign(nf, 0.0);
  near_surface_.assign(nf, 0);
}

template <int D>
void Solver<D>::release_scratch() {
  auto drop = [](auto& v) { std::vector<typename std::decay_t<decltype(v)>::value_type>().swap(v); };
  for (int a = 0; a < D; ++a) {
    drop(x0_[a]);
    drop(u0_[a]);
    drop(acc_[a]);
    drop(normal_[a]);
    drop(shift_[a]);
  }
  drop(rho0_);
  drop(drho_);
  drop(near_surface_);
}

template void Solver<2>::sort_particles();
template void Solver<2>::size_scratch(bool);
template void Solver<2>::release_scratch();
template FieldSet Solver<2>::fields(int);
template void Solver<2>::redistribute();
template void Solver<2>::begin_refresh(int);
template void Solver<2>::end_refresh();
template void Solver<3>::sort_particles();
template void Solver<3>::size_scratch(bool);
template void Solver<3>::release_scratch();
template FieldSet Solver<3>::fields(int);
template void Solver<3>::redistribute();
template void Solver<3>::begin_refresh(int);
template void Solver<3>::end_refresh();

}  // namespace sph
