// The grid update of a step behind one call: from the particles' state to the grid velocity on
// the owned nodes, boundary conditions and colliders applied. time.integrator selects it:
//   "explicit"  (default) P2G of mass, momentum and the dt f impulse in one pass
//               (p2g_explicit), the sum over ranks, v = p / m + dt g, then the boundaries.
// The implicit update (backward Euler solved with PETSc SNES/KSP) plugs in here: it needs the
// particles and materials (for the force at a trial velocity, p2g_force) and the boundaries
// (to project its vectors), which is why StepInputs hands it all of them.
#pragma once

#include <memory>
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
};

template <int dim>
class Integrator {
 public:
  virtual ~Integrator() = default;
  /// Collective: the step's grid velocity in grid's owned nodes (slots 1..dim; FLIP also the
  /// velocity before the update in slots 1+dim..2 dim), ready for Grid::gather().
  virtual void update_grid(const StepInputs<dim>& in, Grid<dim>& grid) = 0;
};

/// The integrator time.integrator names.
template <int dim>
std::unique_ptr<Integrator<dim>> make_integrator(TimeIntegrator type);

}  // namespace firn
