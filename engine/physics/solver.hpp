// The weakly-compressible δ-SPH solver of the seed paper's §2, one code for 2D and 3D.
// No MPI here: the solver works on the particles it is given (owned + halo) and exposes index
// ranges; the comm layer fills halos and migrates particles.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/cell_list.hpp"
#include "core/exact_sum.hpp"
#include "core/kernel.hpp"
#include "io/case.hpp"
#include "physics/comm_plan.hpp"
#include "physics/rigid_body.hpp"
#include "physics/solids.hpp"

namespace sph {

// A fixed ghost wall particle (Marrone et al. 2011): it takes its values from the fluid at its
// interpolation node, the mirror image of the ghost through the wall (through the edge or corner
// for ghosts beyond two or three walls).
template <int D>
struct GhostNode {
  std::array<double, D> node{};  // interpolation node position
  std::uint8_t mirror = 0;       // bit a set: the ghost is mirrored across a wall normal to axis a
  std::uint32_t node_cell = 0;   // lattice cell of the node
};

// The fluid's values at a ghost's interpolation node (Solver::node_fit): density, velocity and
// density gradient, and how many fluid particles within the support they came from.
template <int D>
struct NodeFit {
  double rho = 0;
  std::array<double, D> u{}, grad{};
  int count = 0;
};

struct SolverParams {
  double dx = 0;            // particle spacing
  double h = 0;             // smoothing length
  double rho0 = 1000;       // reference density
  double c0 = 0;            // numerical sound speed
  double volume = 0;        // initial particle volume dx^D; mass_i = rho_i(0) * volume
  double alpha = 0.01;      // artificial viscosity
  double delta = 0.1;       // δ-SPH coefficient
  bool shifting = true;
  bool no_slip = false;
  double contact = 0;       // wall contact layer depth (m); 0: off
  KernelKind kernel = KernelKind::wendland_c2;
  double cfl = 0.2;
  std::optional<double> dt_fixed;
  std::array<double, 3> gravity{0, -9.81, 0};
};

// Why a run was stopped as numerically unstable (exit code 3).
struct Instability {
  std::string reason;      // e.g. "density out of band [0.5, 1.5] rho0"
  std::uint64_t particle;  // global id of the first offending fluid particle
  std::array<double, 3> position{};
};

template <int D>
class Solver {
 public:
  // Field groups the plans move (see fields()): the state a stage changes, the density gradient,
  // and the whole record of a particle (migration and new halo copies).
  // No ghost group: every rank interpolates its halo ghosts itself (see select_active_ghosts).
  enum Group : int { group_state = 0, group_gradient = 1, group_record = 2 };
  bool owned(std::size_t i) const { return owned_[i] != 0; }
  // Attach the communication layer: keeps the owned particles, builds halos, and recomputes the
  // ghost values of the initial state.
  void attach(Communicator<D>* comm);
  // After the subdomain boundaries moved: migrate, rebuild halos and the ghost values now.
  void reshuffle();
  // The widest halo the comm layer must provide: for fluid near a wall, what the nodes of the
  // ghosts (owned and halo copies) need for their interpolation (see halo_width_of).
  double halo_width() const;
  // The halo width particle i (sorted or freshly migrated storage) needs: the Verlet radius, or
  // halo_width() for fluid near a wall (whose neighbours' ghost nodes may need it).
  double halo_width_of(std::size_t i) const;
  // The case's global lattice (its interior is the domain the decomposition divides).
  double lattice_lo(int a) const { return global_.origin[a] + global_.cell; }
  double lattice_hi(int a) const { return global_.origin[a] + (global_.dims[a] - 1) * global_.cell; }

  // Builds fluid particles (hydrostatic), ghost walls and their nodes, the lattice.
  explicit Solver(const io::CaseConfig& cfg);

  // Advances one predictor-corrector step (Monaghan 1989) and applies shifting. Returns the dt used.
  double step();
  // Frees the per-step fields of the fluid (x0, u0, rates, normal, shifting: 17 doubles a
  // particle in 3D) between steps, for an output that needs the room (a snapshot); the next step
  // allocates them again. Nothing of the state is lost: step() sets every one before reading it.
  void release_scratch();

  // Stable time step for the current state: acoustic CFL, body force and viscous limits.
  double stable_dt() const;
  // The local inputs of that dt (the largest |u|² of this rank's fluid, and |a| of its last
  // rates). A caller that reduces them over the ranks together with its own values hands the
  // global maxima back with set_global_dt_inputs; the next step() then makes no reduction of its
  // own. Valid until the state changes: only for the step that follows.
  std::array<double, 2> dt_inputs() const;
  // displacement: the global maximum of list_displacement(), reduced with them (0 right after a
  // build, e.g. a restart).
  void set_global_dt_inputs(const std::array<double, 2>& m, double displacement = 0) {
    global_dt_inputs_ = m;
    global_displacement_ = displacement;
  }
  // Between steps, while the caller's reduction of the dt inputs is in flight (ranks with a
  // communicator, no solids): the start of the next step's predictor that needs neither that
  // reduction nor any halo data. It posts the state refresh and computes the ghosts, volumes and
  // density gradients that read owned state only (the first parts of compute_rates). It is done
  // only when the next step will probably keep its lists (a forecast from the last reduced
  // inputs, the same on every rank, so every rank begins or none); if the reduction then says
  // rebuild, step() drops it. The same work on the same inputs, so it changes no bit. Nothing may
  // change the state between this and step(), and no output may read the ghosts' values (the
  // caller does it only when no output is due before the next step). Collective: every rank calls
  // it at the same step. Returns whether it was done.
  bool begin_next_step();
  // Ends what begin_next_step began (its refresh lands unused), for a run that stops there
  // (collective, like begin_next_step). Nothing when nothing was begun.
  void drop_next_step();
  // --- neighbour lists kept across steps (gather form) ---
  // The largest distance an owned fluid particle moved since the lists were built (this rank's).
  // A step keeps the lists while, with the global maximum D of it, D + dt |u|max / 2 (the
  // predictor's move) stays below half the skin: no pair within the support at either stage was
  // beyond support + skin at the build. Every rank decides from the same global maxima, so every
  // rank rebuilds (migrates, re-sorts, rebuilds the lists) at the same step, whatever the
  // decomposition; and at least every max_list_age steps. With solids: every step.
  double list_displacement() const;
  // Whether the next step() rebuilds (from the inputs set_global_dt_inputs gave, or this rank's
  // own on one rank). A checkpoint is written only before such a step: the restart then builds
  // from the same positions as the uninterrupted run, and sums in the same order.
  bool rebuild_due() const;
  std::int64_t list_builds() const { return list_builds_; }  // steps that rebuilt, since the start or restart
  // Steps whose start begin_next_step did (and that kept their lists), and its guesses that were
  // wrong (the step rebuilt and the work was done again): the same on every rank.
  std::int64_t steps_begun_early() const { return steps_begun_early_; }
  std::int64_t early_starts_dropped() const { return early_starts_dropped_; }
  static constexpr int max_list_age = 50;
  // The bound a fixed dt is checked against (at rest, before the run); sets `which` to its name.
  double fixed_dt_bound(std::string* which) const;

  // First unstable particle (NaN/Inf, density outside the band, too many lost), if any.
  // Also counts the free-surface density excursions (density_excursions()).
  std::optional<Instability> check_stability();
  // Particle-checks of free-surface particles found outside the density band [0.7, 1.3] rho0
  // (see check_stability), summed over the run.
  std::uint64_t density_excursions() const { return excursions_; }

  // --- state access (sorted storage; fluid and ghost particles interleaved by cell) ---
  const SolverParams& params() const { return p_; }
  const Kernel<D>& kernel() const { return kernel_; }
  // The window of the global lattice that this rank's cells cover (see cells()).
  const Lattice<D>& lattice() const { return cells_.lattice; }
  const CellList<D>& cells() const { return cells_; }
  double time() const { return t_; }
  std::int64_t steps() const { return steps_; }
  std::size_t n_fluid() const { return n_fluid_; }
  std::size_t n_ghost() const { return n_ghost_; }
  std::size_t size() const { return key_.size(); }
  bool is_ghost(std::size_t i) const { return (key_[i] & ghost_bit) != 0; }
  std::uint64_t gid(std::size_t i) const { return key_[i] & ~ghost_bit; }
  const std::array<std::vector<double>, D>& x() const { return x_; }
  const std::array<std::vector<double>, D>& u() const { return u_; }
  const std::vector<double>& rho() const { return rho_; }
  const std::vector<double>& pressure() const { return pres_; }
  const std::vector<double>& mass() const { return mass_; }
  const std::vector<std::uint32_t>& fluid_index() const { return fluid_idx_; }
  const std::vector<std::uint32_t>& ghost_index() const { return ghost_idx_; }
  // The ghosts that some fluid particle's support reaches (interpolated every stage): the owned
  // ghosts that local fluid reaches, and the halo copies that owned fluid reaches.
  std::size_t active_ghost_count() const { return ghost_active_.size(); }
  const std::vector<std::uint32_t>& active_ghosts() const { return ghost_active_; }
  // λ: the smallest eigenvalue of B per particle (where Gershgorin bounds it above 0.75, that bound).
  const std::vector<double>& lambda() const { return lambda_; }
  // The wall node of ghost particle i (sorted index).
  const GhostNode<D>& ghost_node(std::size_t i) const { return ghosts_[static_cast<std::size_t>(ghost_ref_[i])]; }
  std::uint64_t wall_reflections() const { return wall_reflections_; }
  // Particle-stages that felt the wall contact (this rank's owned fluid, over the run; a restart
  // carries the checkpoint's count on).
  std::uint64_t contact_pushes() const { return contact_pushes_; }
  void set_contact_pushes(std::uint64_t n) { contact_pushes_ = n; }  // a restart's count so far

  // --- solids (issue 13): ghost-particle bodies moving with their prescribed motion ---
  const std::vector<io::SolidSpec>& solids() const { return solids_; }
  // Reference point of solid s at time t (its rest centroid plus its displacement).
  std::array<double, 3> solid_reference(std::size_t s, double t) const;
  // This rank's share of the fluid's force on each solid (D components per solid), from the pair
  // forces of the last force pass (the corrector's, at t^{n+1/2}) by Newton's third law, in exact
  // arithmetic: the sum over the ranks does not depend on the decomposition. Zero before a step.
  const std::vector<ExactSum>& solid_force() const { return force_; }
  // Fluid particles found inside a solid after a step (pushed back out across the nearest face):
  // this rank's count over the run.
  std::uint64_t solid_crossings() const { return solid_crossings_; }
  void set_solid_crossings(std::uint64_t n) { solid_crossings_ = n; }
  // Shifts that would have put a fluid particle inside a solid, undone (see keep_outside_solids).
  std::uint64_t solid_shift_reverts() const { return solid_shift_reverts_; }
  void set_solid_shift_reverts(std::uint64_t n) { solid_shift_reverts_ = n; }
  std::size_t n_solid_ghosts() const { return n_ghost_ - first_solid_ghost_; }
  // This rank's share of the fluid's torque on each solid about its reference point at the stage
  // (z component, N m per metre in 2D), summed like solid_force().
  const std::vector<ExactSum>& solid_torque() const { return torque_; }
  // Kinematics of solid s at the current time (its rigid-body state for a free body, issue 14).
  const solids::Kinematics& solid_kinematics(std::size_t s) const { return kin_[s]; }
  // Steps in which a free body would have passed through a tank wall: it was stopped at the wall
  // (its velocity into the wall set to 0), and counted (summary body_wall_contacts).
  std::uint64_t body_wall_contacts() const { return body_wall_contacts_; }
  // Free bodies' state (checkpoint/restart).
  const std::vector<rigid::State>& body_states() const { return body_; }
  void restore_bodies(const std::vector<rigid::State>& b, const std::vector<rigid::Rates>& r);
  const std::vector<rigid::Rates>& body_rates() const { return body_rates_; }
  std::size_t lost() const { return lost_; }
  const io::Box& tank() const { return tank_; }
  bool open_top() const { return open_top_; }

  // Exposed for unit tests: one evaluation of the rates at the current state. The rates are per
  // owned fluid particle, by its position q in fluid_index().
  void compute_rates(bool with_shifting);
  const std::array<std::vector<double>, D>& acceleration() const { return acc_; }
  const std::vector<double>& density_rate() const { return drho_; }
  const std::array<std::vector<double>, D>& density_gradient() const { return grad_; }
  // Test hook: overwrite densities of the current (sorted) state, then run a pass.
  std::vector<double>& mutable_rho() { return rho_; }
  std::array<std::vector<double>, D>& mutable_u() { return u_; }  // likewise the velocities
  void update_pressure();
  // Interpolate the ghost values from the fluid (Marrone 2011 nodes; linear MLS, Shepard fallback).
  void ghost_pass();
  // without solids (see walls.cpp): the active ghosts at positions qs[0..nq) (null qs: 0..nq)
  [[gnu::noinline]] void ghost_pass_tank(const std::uint32_t* qs, std::size_t nq);
  [[gnu::noinline]] void ghost_pass_solids();  // the tank's and the solids' ghosts
  NodeFit<D> node_fit(std::size_t q, std::uint32_t g, const GhostNode<D>& gn) const;  // active ghost q (g)
  // Renormalised density gradient <∇ρ>^L, L_i and the free-surface indicator λ_i of every fluid particle.
  void density_gradient_pass();

  static constexpr std::uint64_t ghost_bit = std::uint64_t{1} << 62;

  // --- checkpoint/restart (app/run.cpp): the state that the steps to come read ---
  // A fluid particle's restart record: position, velocity, density, pressure, mass, lost flag.
  // Everything else a step reads is rebuilt at its start (sort, lists, ghosts) or is the
  // predictor-corrector's own scratch (x0, u0, rho0).
  static constexpr int restart_record_size = 2 * D + 4;
  void pack_restart(std::size_t i, double* out) const;
  // Replace the state of a freshly built solver (before attach(): every particle is local) by a
  // checkpoint's: the fluid records by global id (n_fluid() rows), the time, the step count, the
  // dt input max |a| of the last rates (see dt_inputs) and this rank's share of the counters.
  void restore(double time, std::int64_t steps, double max_acc, std::uint64_t wall_reflections,
               std::uint64_t excursions, const std::vector<double>& records_by_gid);

 private:
  void sort_particles();
  void size_scratch(bool zero);  // the per-step fluid fields, by position in fluid_idx_
  // Migrate with the comm layer's plan, then rebuild the halo copies with a new halo plan; the
  // fluid part of that plan is kept for the refreshes (refresh_plan_).
  void redistribute();
  // The columns of one field group (Group), for the plans to move.
  FieldSet fields(int group);
  // Refresh the halo copies of one field group from their owners: begin_refresh packs and posts
  // the messages, end_refresh waits and unpacks (work that reads no halo data may go between).
  void begin_refresh(int group);
  void end_refresh();
  void refresh(int group) {
    begin_refresh(group);
    end_refresh();
  }
  // The fluid at positions qs[0..nq) of fluid_idx_ (null qs: 0..nq); Solids: also the fluid's
  // force and torque on each solid (force_, torque_).
  template <bool Delta, bool Shift, bool Solids>
  void force_pass(const std::uint32_t* qs, std::size_t nq, double& max_a2);
  void density_gradient_gather(const std::uint32_t* qs, std::size_t nq);  // full lists, gather, threaded
  void compute_volumes();         // volume_ of every local particle
  void update_unready_volumes();  // volume_ of unready_idx_'s particles, after the state refresh
  // The parts of the gather form's passes around the halo refreshes (compute_rates), at a build.
  void split_for_overlap();
  void build_gather_lists();        // the full Verlet list of every owned fluid particle
  template <class Fn>
  void for_each_neighbour_range(std::uint32_t cell, Fn&& fn) const;
  // fn(j) for every fluid particle (owned or halo) in the stencil of `cell`, in canonical order,
  // until fn returns true.
  template <class Fn>
  void for_each_fluid_near(std::uint32_t cell, Fn&& fn) const;
  void keep_inside_walls();
  // Wall contact (physics.wall_contact > 0): adds to each owned fluid particle's acceleration the
  // push off every tank wall and solid boundary nearer than the contact layer's depth
  // (terms::contact_push: a spring and a dashpot on the velocity relative to the wall), and to
  // each solid's force and torque the reaction; max_a2 grows with
  // it, so dt follows the contact. Elementwise for the tank, exact sums for the solids: the same
  // bits for any rank or thread count.
  void contact_forces(double& max_a2);
  // Solids: move every solid ghost (all local particles, or the list of the last sort) to time t
  // and set the stage kinematics; push fluid found inside a solid back out; the sponge.
  // Out of line (noinline): the step loop of a case without solids compiles as it did before
  // solids existed (with -march=native, code added to a function can change which products GCC
  // contracts into FMAs there, and so the bits of the walls' results).
  [[gnu::noinline]] void place_solids(double t, bool all);
  [[gnu::noinline]] void keep_outside_solids(double dt);
  [[gnu::noinline]] void apply_sponge(double dt);
  [[gnu::noinline]] void index_solid_ghosts();
  [[gnu::noinline]] double solid_speed2() const;
  // Free bodies (issue 14): the global force and torque of the last force pass, then the
  // predictor's half step (corrector = false) or the corrector's full step from the step's start.
  [[gnu::noinline]] void advance_bodies(double dt, bool corrector);
  [[gnu::noinline]] void stop_bodies_at_walls();
  void build_solid_ghosts(int layers);
  bool covers_fluid(const double* block_min, const long* i) const;  // fluid lattice point i of a block
  bool near_solid(const double* pos) const;  // fluid at pos serves solid ghosts' nodes (halo)
  void select_active_ghosts();
  double verlet_radius() const { return kernel_.support + skin_; }  // support + skin: lists, cells
  double dt_from(const std::array<double, 2>& maxima) const;

  SolverParams p_;
  Kernel<D> kernel_;
  std::uint64_t excursions_ = 0;
  std::optional<std::uint64_t> skin_violation_;  // gid of the particle; set by step(), reported by check_stability()
  Lattice<D> global_;  // the case's lattice; cells_ holds the window of it the particles occupy
  CellList<D> cells_;
  io::Box tank_;
  bool open_top_ = false;
  double skin_ = 0;
  std::vector<std::int64_t> rows_;

  // particle fields, sorted storage
  std::array<std::vector<double>, D> x_, u_;
  std::vector<double> rho_, pres_, mass_;
  std::vector<std::uint64_t> key_;
  std::vector<std::int32_t> ghost_ref_;  // index into ghosts_, -1 for fluid
  std::vector<std::uint8_t> lost_flag_;
  std::vector<std::uint8_t> owned_;  // 0 for halo copies
  Communicator<D>* comm_ = nullptr;
  // The halo plan's fluid (halo ghosts are interpolated here, never refreshed), in storage order:
  // sort_particles permutes it with the particles.
  CommPlan refresh_plan_;
  FieldSet refresh_fields_;  // the fields of the refresh in flight
  int refresh_group_ = group_state;
  int wall_layers_ = 0;

  // per-stage work arrays (sorted storage)
  // grad_, lambda_: per local particle; x0_ .. shift_, rho0_, drho_, near_surface_: per owned fluid
  // particle, by its position q in fluid_idx_ (see sort_particles). normal_: the surface normal's
  // direction, -L Γ, not normalised (the shifting normalises it where it reads it).
  std::array<std::vector<double>, D> x0_, u0_, acc_, grad_, normal_, shift_;
  std::vector<double> rho0_, drho_, lambda_;
  std::vector<double> volume_;  // m/ρ of every local particle, per stage
  std::vector<std::uint8_t> near_surface_;
  // The full Verlet list of owned fluid particle fluid_idx_[q] is
  // gl_j_[gl_off_[q] .. gl_off_[q+1]), every local particle within support + skin but itself, in
  // ascending storage order (the canonical order). Each pass finds the pairs within the support.
  std::vector<std::uint32_t> gl_off_, gl_j_;
  std::vector<std::uint8_t> need_;                   // owned fluid: its sums are wanted
  std::vector<std::uint32_t> fluid_end_;             // per cell: end of its fluid (fluid first)
  // active ghosts (sorted index) and the fluid near each one's node: gnode_j_[gnode_off_[q] ..)
  std::vector<std::uint32_t> ghost_active_, gnode_off_, gnode_j_;
  // Communication behind work (gather form, fixed at each list build by split_for_overlap):
  // positions in ghost_active_ of the ghosts whose node lists hold no halo fluid (first) and the
  // others (last); positions in fluid_idx_ of the fluid whose lists read no halo state, directly
  // or through a ghost (state_first), and the others; of the fluid whose lists hold no halo fluid
  // (grad_first: its force terms need no refreshed gradient), and the others.
  std::vector<std::uint32_t> ghost_first_q_, ghost_last_q_, state_first_q_, state_last_q_;
  std::vector<std::uint32_t> grad_first_q_, grad_last_q_;
  // The local particles whose state the state refresh brings (split_for_overlap), ascending.
  std::vector<std::uint32_t> unready_idx_;
  bool state_in_flight_ = false;           // step() began a state refresh; compute_rates ends it
  bool begun_ = false;                     // begin_next_step did the first parts of the predictor
  // The last step's list decision: the reduced displacement, speed and |a| at its start, its dt,
  // and how far the displacement grew since the step before (begin_next_step's forecast).
  struct ListForecast {
    bool valid = false, kept = false;
    double d = 0, u = 0, a = 0, dt = 0, growth = 0;
  } forecast_;
  std::vector<std::array<double, D>> probes_;  // pressure gauge positions

  std::vector<GhostNode<D>> ghosts_;  // by ghost gid
  std::vector<std::uint32_t> fluid_idx_, ghost_idx_, halo_ghost_idx_;  // owned fluid, owned ghosts, halo ghosts

  std::size_t n_fluid_ = 0, n_ghost_ = 0, lost_ = 0;
  double t_ = 0;
  std::int64_t steps_ = 0;
  double max_acc_ = 0;
  std::optional<std::array<double, 2>> global_dt_inputs_;  // see set_global_dt_inputs
  double global_displacement_ = 0;
  // the positions of the owned fluid at the last build, by position in fluid_idx_
  std::array<std::vector<double>, D> x_build_;
  bool lists_valid_ = false;
  int list_age_ = 0;  // steps since the last build
  std::int64_t list_builds_ = 0;
  std::int64_t steps_begun_early_ = 0, early_starts_dropped_ = 0;
  bool keep_lists(const std::array<double, 3>& m, double dt) const;
  std::uint64_t wall_reflections_ = 0;
  std::uint64_t contact_pushes_ = 0;
  // Positions in fluid_idx_ of the fluid within the contact layer plus the skin of a tank wall at
  // the last build: no other particle can reach the layer before the next one (keep_lists).
  std::vector<std::uint32_t> contact_q_;

  // solids (empty for a case without them: nothing below is touched in the step loop)
  std::vector<io::SolidSpec> solids_;
  std::vector<std::array<double, 3>> solid_ref0_;   // reference points at rest
  std::vector<solids::Kinematics> kin_;             // per solid, at the current stage time
  std::size_t first_solid_ghost_ = 0;               // ghost gid of the first solid ghost
  // per solid ghost (index gid - first_solid_ghost_): rest position, rest node, outward normal, solid
  std::vector<std::array<double, D>> sg_pos0_, sg_node0_, sg_normal_;
  std::vector<std::uint16_t> sg_solid_;
  std::vector<std::int32_t> solid_of_;     // per local particle: its solid, -1 if none
  std::vector<std::uint32_t> solid_local_;  // local solid ghosts (owned and halo) of the last sort
  // at the last list build, per solid: its translation and turn (keep_lists)
  std::vector<std::array<double, 3>> solid_d_build_;
  std::vector<double> solid_theta_build_;
  std::vector<std::vector<char>> solid_wet_;  // per solid: its wet faces (geom::wet_faces)
  std::vector<double> solid_reach_;  // per solid: its bounds' farthest corner from its reference point
  void record_solid_build();
  std::vector<std::uint8_t> near_solid_q_;  // per owned fluid (position q): its list holds a solid's ghost
  double solid_displacement() const;
  std::vector<ExactSum> force_;             // see solid_force()
  std::vector<ExactSum> torque_;            // see solid_torque()
  std::vector<std::array<double, 3>> stage_ref_;  // per solid: reference point at the stage (torque arm)
  bool has_free_ = false;                         // a free body among the solids
  std::vector<rigid::State> body_, body0_;        // per solid: state now, at the step's start
  std::vector<rigid::Rates> body_rates_;          // per solid: rates of the last stage
  std::uint64_t body_wall_contacts_ = 0;
  std::uint64_t solid_shift_reverts_ = 0;
  std::uint64_t solid_crossings_ = 0;
  io::SpongeSpec sponge_;
};

extern template class Solver<2>;
extern template class Solver<3>;

}  // namespace sph
