// The grid update of a step behind one call: from the particles' state to the grid velocity on
// the owned nodes, boundary conditions and colliders applied. time.integrator selects it:
//   "explicit"  (default) P2G of mass, momentum and the dt f impulse in one pass
//               (p2g_explicit), the sum over ranks, v = p / m + dt g, then the boundaries.
//   "implicit"  backward Euler, the minimum of the step's incremental potential found with PETSc
//               SNES/KSP (implicit.hpp): it needs the particles and materials (for the force
//               at a trial velocity) and the boundaries (to constrain its vectors), which is
//               why StepInputs hands it all of them.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "firn/boundary.hpp"
#include "firn/grid.hpp"
#include "firn/materials.hpp"
#include "firn/particles.hpp"
#include "firn/scene.hpp"
#include "firn/transfer.hpp"

namespace firn {

/// What a grid update may use: the particles' state at the step's start, the models, the
/// transfer scheme, the boundary conditions, the body force and the step.
template <int dim>
struct StepInputs {
  const Particles<dim>& particles;
  const std::vector<Material<dim>>& materials;
  const TransferSettings& transfer;
  const Boundaries<dim>& boundaries;
  Vec<dim> gravity;
  double damping;  // 1/s, physics.damping
  double time;     // at the step's start (where moving colliders are)
  double dt;
  long step = 0;   // the step's number (1 for the first), for messages
};

template <int dim>
class Integrator {
 public:
  virtual ~Integrator() = default;
  /// Collective: the step's grid velocity in grid's owned nodes (slots 1..dim; FLIP also the
  /// velocity before the update in slots 1+dim..2 dim), ready for Grid::gather(). Returns the
  /// step size it used: in.dt, or less if the integrator had to shorten the step (the implicit
  /// one halves it when Newton does not converge). Throws StepFailure if it cannot take one.
  virtual double update_grid(const StepInputs<dim>& in, Grid<dim>& grid) = 0;

  /// Whether the step size is limited by the materials' wave speed (the explicit CFL).
  virtual bool wave_speed_limited() const { return true; }
  /// Extra diagnostics.csv columns, and their values since the previous call (then reset).
  virtual std::vector<std::string> diagnostics_columns() const { return {}; }
  virtual std::vector<double> take_diagnostics() { return {}; }
};

/// The integrator time.integrator names (with its settings from the scene).
template <int dim>
std::unique_ptr<Integrator<dim>> make_integrator(MPI_Comm comm, const Scene& scene);

}  // namespace firn
