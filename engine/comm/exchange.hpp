// The MPI communication layer: it builds migration and halo plans from the decomposition and
// moves the solver's fields with them (physics/comm_plan.hpp), and makes the reductions the run
// needs. Only ranks whose subdomains are adjacent exchange messages.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <mpi.h>

#include "comm/decomposition.hpp"
#include "physics/comm_plan.hpp"
#include "physics/solver.hpp"

namespace sph::comm {

template <int D>
class Exchange final : public Communicator<D> {
 public:
  // cell: the lattice cell size (used only by the thin-halo fault injection).
  Exchange(MPI_Comm comm, Decomposition<D> decomposition, double halo_width, double cell);
  Exchange(const Exchange&) = delete;
  Exchange& operator=(const Exchange&) = delete;
  ~Exchange() override;  // completes the refreshes' last sends

  // The plans (see Communicator in physics/comm_plan.hpp).
  MigrationPlan plan_migration(const std::array<const double*, D>& x, const std::uint8_t* owned,
                               const std::uint64_t* key, std::size_t n) override;
  void migrate(const MigrationPlan& plan, FieldSet& f) override;
  CommPlan plan_halo(const std::array<const double*, D>& x, const double* width, std::size_t n) override;
  void begin_gather(const CommPlan& plan, const FieldSet& f, int group) override;
  void end_gather(const CommPlan& plan, FieldSet& f) override;
  // The export ids of a halo plan: per neighbour (neighbours()), the elements p of the n owned
  // ones within width[p] of its subdomain, in storage order (what plan_halo builds its plan from).
  std::vector<std::vector<std::uint32_t>> halo_exports(const std::array<const double*, D>& x, const double* width,
                                                       std::size_t n) const;
  void max(double* v, int n) override;
  // The same maximum, not blocking: v must stay untouched until end_max() (one at a time). The
  // step loop posts its one reduction with this and does the next step's first work meanwhile.
  void begin_max(double* v, int n);
  void end_max();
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
  // Wall time inside the communication layer, which is also its CPU time while an MPI wait polls
  // on a core of its own.
  double comm_seconds() const { return comm_seconds_; }
  // The layer's CPU time, for the SPH CPU time the run reports: its wall time, unless ranks share
  // cores (set_cpu_timing(comm::cores_shared(...))), where a wait yields or is descheduled and the
  // thread's clock is read at each of the layer's scopes instead.
  void set_cpu_timing(bool on) { cpu_timing_ = on; }
  bool cpu_timing() const { return cpu_timing_; }
  double comm_cpu_seconds() const { return cpu_timing_ ? comm_cpu_seconds_ : comm_seconds_; }
  // Where the communication wall time went: migration, halo rebuild, the refresh of each field
  // group, and the reductions. Mostly waiting for a slower neighbour on a shared-memory node.
  enum Phase : int { phase_migrate = 0, phase_halo, phase_state, phase_gradient, phase_reduce, n_phases };
  static constexpr const char* phase_name(int p) {
    constexpr const char* names[n_phases] = {"migrate", "halo", "refresh_state", "refresh_gradient", "reduce"};
    return names[p];
  }
  const std::array<double, n_phases>& phase_seconds() const { return phase_seconds_; }

 private:
  // A plan from its export ids: the import counts are exchanged with plan.ranks (one round of
  // messages), and the import slots numbered from first_slot on, neighbour by neighbour.
  void number_imports(CommPlan& plan, std::uint32_t first_slot, int tag, int phase);
  // Where a scope's CPU time goes (the timers of exchange.cpp): nowhere unless cpu_timing_.
  double* cpu_sink() { return cpu_timing_ ? &comm_cpu_seconds_ : nullptr; }
  static int gather_phase(int group) {
    return group == Solver<D>::group_state      ? phase_state
           : group == Solver<D>::group_gradient ? phase_gradient
                                                : phase_halo;
  }
  // A transfer in flight: its buffers and requests (receives first, then sends).
  struct Transfer {
    int phase = -1;  // -1: none in flight
    std::size_t bytes = 0;
    std::vector<std::vector<std::byte>> out, in;
    std::vector<MPI_Request> req;
  };
  // Packs and posts the messages of a plan (exact sizes: no probe), after the sends this
  // transfer posted last time have completed (their buffers are reused); complete() waits for
  // the receives, checks the sizes and unpacks at the import slots, and for the sends too unless
  // keep_sends, in which case the next post of the same transfer waits for them.
  void post(const CommPlan& plan, const FieldSet& f, int tag, int phase, Transfer& t);
  void complete(const CommPlan& plan, FieldSet& f, Transfer& t, bool keep_sends = false);

  MPI_Comm comm_;
  int rank_ = 0;
  Decomposition<D> dec_;
  double halo_ = 0;   // the widest halo any particle needs (it decides the neighbours)
  double thin_ = 0;   // SPH_TEST_FAULT=thin_halo: every halo this much too thin
  double narrow_ = 0;  // SPH_TEST_FAULT=narrow_wall_halo: no halo wider than this (the Verlet radius)
  std::vector<int> nbrs_;
  std::size_t halo_count_ = 0;
  // The gathers, one per field group, and the one in flight (begin_gather .. end_gather). A
  // refresh returns once its receives have landed: its sends complete in the background, so a
  // rank never waits for its neighbour to reach the same refresh's end, only for its data (with
  // Open MPI's rendezvous the sender's request completes when the receiver has matched it).
  std::array<Transfer, 3> gathers_;
  Transfer* in_flight_ = nullptr;
  MPI_Request max_request_ = MPI_REQUEST_NULL;  // begin_max .. end_max
  double comm_seconds_ = 0;
  bool cpu_timing_ = false;
  double comm_cpu_seconds_ = 0;
  std::array<double, n_phases> phase_seconds_{};
  bool initial_ = true;
  bool moved_ = false;                  // boundaries moved since the last redistribute
  std::array<double, 2 * D> crossed_{};  // see take_crossings()
  std::string fault_;  // SPH_TEST_FAULT: no_corner | thin_halo | narrow_wall_halo | lose_migrant | jump (tests only)
};

extern template class Exchange<2>;
extern template class Exchange<3>;

}  // namespace sph::comm
