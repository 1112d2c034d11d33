// The MPI communication layer: migration plan, halo plan and their refreshes, and the
// reductions the run needs. Only ranks whose subdomains are adjacent exchange messages.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <mpi.h>

#include "comm/decomposition.hpp"
#include "physics/solver.hpp"

namespace sph::comm {

template <int D>
class Exchange final : public Communicator<D> {
 public:
  // cell: the lattice cell size (used only by the thin-halo fault injection).
  Exchange(MPI_Comm comm, Decomposition<D> decomposition, double halo_width, double cell);

  void redistribute(Solver<D>& s) override;
  void reordered(const std::vector<std::uint32_t>& order) override;
  void begin_refresh(Solver<D>& s, int group) override;
  void end_refresh(Solver<D>& s) override;
  void max(double* v, int n) override;
  void sum(std::vector<ExactSum>& v) override;

  // New boundaries (the load balancer's), the same on every rank: neighbours are recomputed; the
  // particles move at the next redistribute.
  void set_decomposition(const Decomposition<D>& dec) {
    dec_ = dec;
    nbrs_ = dec_.neighbours(rank_, halo_);
    moved_ = true;
  }
  // The furthest distance past each face of this rank's box (index 2 axis + side, side 1 = high)
  // reached by a particle that migrated out through it since the last call; 0 where none did.
  // Migrations caused by a boundary move are not flow and are not counted.
  std::array<double, 2 * D> take_crossings() {
    const auto c = crossed_;
    crossed_.fill(0.0);
    return c;
  }
  int rank() const { return rank_; }
  const Decomposition<D>& decomposition() const { return dec_; }
  const std::vector<int>& neighbours() const { return nbrs_; }
  std::size_t halo_count() const { return halo_count_; }  // halo copies, fluid and ghost
  double comm_seconds() const { return comm_seconds_; }
  // Thread CPU time spent inside the communication layer (an MPI wait may spin on the CPU).
  double comm_cpu_seconds() const { return comm_cpu_seconds_; }
  // Where the communication wall time went: migration, halo rebuild, the refresh of each field
  // group, and the reductions. Mostly waiting for a slower neighbour on a shared-memory node.
  enum Phase : int { phase_migrate = 0, phase_halo, phase_state, phase_gradient, phase_reduce, n_phases };
  static constexpr const char* phase_name(int p) {
    constexpr const char* names[n_phases] = {"migrate", "halo", "refresh_state", "refresh_gradient", "reduce"};
    return names[p];
  }
  const std::array<double, n_phases>& phase_seconds() const { return phase_seconds_; }

 private:
  // Sends buf[k] to nbrs_[k] and returns what each neighbour sent (any sizes); its time counts
  // towards `phase`.
  std::vector<std::vector<double>> exchange(const std::vector<std::vector<double>>& buf, int tag, int phase);
  static int refresh_phase(int group) {
    return group == Solver<D>::group_state ? phase_state : phase_gradient;
  }

  MPI_Comm comm_;
  int rank_ = 0;
  Decomposition<D> dec_;
  double halo_ = 0;   // the widest halo any particle needs (it decides the neighbours)
  double thin_ = 0;   // SPH_TEST_FAULT=thin_halo: every halo this much too thin
  double narrow_ = 0;  // SPH_TEST_FAULT=narrow_wall_halo: no halo wider than this (the Verlet radius)
  std::vector<int> nbrs_;
  // Refresh plan, in the solver's current storage order: send_[k] lists the local fluid copied to
  // nbrs_[k]; recv_[k] lists where the fluid copies from nbrs_[k] live, in the order they were
  // sent. Ghost copies are in the halo but never refreshed.
  std::vector<std::vector<std::uint32_t>> send_, recv_;
  // The neighbours send_/recv_ were made for (nbrs_ at the last redistribute): the boundaries may
  // move in between (set_decomposition), and the refreshes keep to the plan until the next one.
  std::vector<int> plan_nbrs_;
  std::size_t halo_count_ = 0;
  // The refresh in flight: its group, buffers and requests. Its sizes are known from the halo
  // plan, so a refresh is one round of messages.
  int pending_group_ = -1;
  std::vector<std::vector<double>> refresh_out_, refresh_in_;
  std::vector<MPI_Request> refresh_req_;
  double comm_seconds_ = 0, comm_cpu_seconds_ = 0;
  std::array<double, n_phases> phase_seconds_{};
  bool initial_ = true;
  bool moved_ = false;                  // boundaries moved since the last redistribute
  std::array<double, 2 * D> crossed_{};  // see take_crossings()
  std::string fault_;  // SPH_TEST_FAULT: no_corner | thin_halo | narrow_wall_halo | lose_migrant | jump (tests only)
};

extern template class Exchange<2>;
extern template class Exchange<3>;

}  // namespace sph::comm
