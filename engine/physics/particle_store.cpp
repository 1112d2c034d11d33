// The particle store: the canonical storage order (sorted by cell and key, with the per-step
// index lists and work arrays sized to it) and the halo and migration records of the comm layer.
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

template void Solver<2>::sort_particles();
template void Solver<2>::pack(int, std::size_t, double*) const;
template void Solver<2>::unpack(int, std::size_t, const double*);
template void Solver<2>::rebuild(const std::vector<std::uint32_t>&, const std::vector<double>&,
                                 const std::vector<double>&);
template void Solver<3>::sort_particles();
template void Solver<3>::pack(int, std::size_t, double*) const;
template void Solver<3>::unpack(int, std::size_t, const double*);
template void Solver<3>::rebuild(const std::vector<std::uint32_t>&, const std::vector<double>&,
                                 const std::vector<double>&);

}  // namespace sph
