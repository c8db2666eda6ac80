// The time loop. One step reads like the algorithm (docs/ARCHITECTURE.md, "One step"):
//   keep the layout (rebalance, sort)  ->  grid update (the integrator: P2G, sum, update,
//   boundaries)  ->  gather, G2P  ->  migrate.
// The run state (time, step, dt controller, output schedule) lives in one RunState; how each
// stage works lives in its own module (seeding, layout, integrator, transfer, frames,
// diagnostics).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "firn/boundary.hpp"
#include "firn/diagnostics.hpp"
#include "firn/grid.hpp"
#include "firn/integrator.hpp"
#include "firn/io.hpp"
#include "firn/materials.hpp"
#include "firn/particles.hpp"
#include "firn/run_state.hpp"
#include "firn/scene.hpp"
#include "firn/transfer.hpp"

namespace firn {

template <int dim>
class Simulation {
 public:
  /// lattice: every rank creates its own particles of the scene's bodies; none: no particles
  /// (a restart fills them in, then calls restore()).
  enum class Seeding { lattice, none };

  /// Collective: builds the materials, the grid (split at equal shares of the seeded particles
  /// with domain.balance = "particles"), the boundaries and the integrator, and seeds.
  Simulation(MPI_Comm comm, const Scene& scene, Seeding seeding = Seeding::lattice);
  ~Simulation();

  /// One step of size dt, or less if the implicit update had to shorten it (collective; state()
  /// .dt is the size taken). Throws StepFailure if the step blew up.
  void step(double dt);
  /// The next step size: fixed, or cfl dx / (max speed + wave speed) capped by dt_max (the
  /// implicit integrator: cfl dx / max speed, no wave speed).
  double stable_dt() const;
  /// The run from the current state to time.end, writing frames, diagnostics and checkpoints
  /// to `out` (may be null). Throws Interrupted after a stop signal or when the wall-time
  /// budget (time.max_wall_seconds) is used up: a checkpoint and a last frame are written first.
  void run(Output* out);
  /// Collective: writes a checkpoint of the current state into out's directory (deleting the
  /// oldest beyond output.checkpoints_kept) and returns its path.
  std::string checkpoint(Output& out);

  /// Collective reductions and output.
  Totals totals() const;
  /// The diagnostics.csv row of now, after a step of dt, with the extra columns of
  /// diagnostics_columns() (it takes the integrator's counts since the last row).
  DiagnosticsRow diagnostics_row(double dt);
  /// The extra diagnostics.csv columns (Output's extra_columns): the integrator's, then with an
  /// open face mass_out and particles_out.
  std::vector<std::string> diagnostics_columns() const {
    std::vector<std::string> columns = integrator_->diagnostics_columns();
    if (open_faces_) columns.insert(columns.end(), {"mass_out", "particles_out"});
    return columns;
  }
  /// Writes the current state as the next frame (state().frame) and counts it.
  void write_frame(Output& out);

  /// The run state, and its restoration (checkpoint/restart; collective: the max speed is
  /// taken as the restored value on every rank).
  const RunState& state() const { return state_; }
  void restore(const RunState& state) { state_ = state; }
  /// Collective: continue from a checkpoint's state and particles (this rank's share).
  /// `ranges`: the split the checkpoint's run used, on the same number of ranks (the
  /// particles are then each rank's own, in their order, and the continued run is
  /// bit-identical to one that never stopped); empty: a new split (domain.balance), every
  /// particle moved to its owner and the particles sorted.
  void restore(const RunState& state, Particles<dim> particles, const typename Grid<dim>::Ranges& ranges);

  Integrator<dim>& integrator() { return *integrator_; }
  const Particles<dim>& particles() const { return particles_; }
  Particles<dim>& particles() { return particles_; }
  const Grid<dim>& grid() const { return *grid_; }
  Grid<dim>& grid() { return *grid_; }
  const std::vector<Material<dim>>& materials() const { return materials_; }
  const Scene& scene() const { return scene_; }
  double time() const { return state_.time; }
  long steps() const { return state_.step; }
  double stepping_seconds() const { return state_.stepping_seconds; }
  double particle_steps() const { return state_.particle_steps; }
  /// What this rank sent since the Simulation was built: the halo exchanges of its grids, the
  /// steps' migrations, the moves after a new split (not those of set-up or restore()).
  const CommCounters& comm_counters() const { return comm_counters_; }
  /// This rank's particle-steps whose return mapping yielded (G2PReport::yielded), since this
  /// Simulation was made (a measurement of the run, not state: a restart counts afresh).
  double yielded_particle_steps() const { return yielded_particle_steps_; }

 private:
  /// domain.rebalance_interval: if the particle counts per rank have drifted apart, a new split
  /// of equal shares, and every particle moved to its new owner (collective).
  void rebalance_if_needed();
  /// The grid and what depends on its split (boundaries, migrator), for `ranges`.
  void build_grid(const typename Grid<dim>::Ranges& ranges);
  void report_failure(std::size_t bad, const char* problem, double dt) const;
  /// Remove the particles that left through an open face (ascending local indices), counting
  /// them into state_.mass_out and particles_out, and shift leavers_ past them.
  void remove_outflow(const std::vector<std::size_t>& gone);
  void print_progress(double wall_seconds, double dt) const;

  MPI_Comm comm_;
  int rank_ = 0, size_ = 1;
  Scene scene_;
  std::vector<Material<dim>> materials_;
  std::unique_ptr<Grid<dim>> grid_;
  std::unique_ptr<Boundaries<dim>> boundaries_;
  std::unique_ptr<Migrator<dim>> migrator_;
  std::unique_ptr<Integrator<dim>> integrator_;
  Particles<dim> particles_;
  TransferSettings transfer_;
  Vec<dim> gravity_, lower_, upper_;
  unsigned open_faces_ = 0;  // bit 2 axis + side: the open faces (g2p)
  double max_wave_speed_ = 0;
  RunState state_;
  CommCounters comm_counters_;
  std::vector<typename Migrator<dim>::Leaver> leavers_;  // scratch: who leaves this step, and where to
  bool stop_requested_ = false;    // agreed in the step's reduction
  bool progress_wanted_ = false;   // rank 0's clock says a progress line is due (its input)
  bool progress_agreed_ = false;   // agreed in the step's reduction: print one now
  bool checkpoint_wanted_ = false;  // rank 0's clock says output.checkpoint_wall_interval has passed
  bool checkpoint_agreed_ = false;
  bool budget_wanted_ = false;      // rank 0's clock says the next step would overrun the budget
  bool budget_agreed_ = false;
  long last_checkpoint_step_ = -1;
  std::string last_checkpoint_;
  double last_checkpoint_wall_ = 0;  // wall_seconds() at the last checkpoint (or the run's start)
  double checkpoint_seconds_ = 0;    // how long the last checkpoint write took
  double frame_seconds_ = 0;         // how long the last frame write took
  double step_seconds_ = 0;          // how long the last step took
  double yielded_particle_steps_ = 0;
};

}  // namespace firn
