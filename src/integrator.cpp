#include "firn/integrator.hpp"

#include "firn/grid_update.hpp"
#include "firn/implicit.hpp"
#include "firn/timing.hpp"

namespace firn {

namespace {

/// Symplectic Euler on the grid (Stomakhin et al. 2013, Hu et al. 2018): the stress force
/// enters as an impulse in the P2G, then v = p / m + dt g.
template <int dim>
class ExplicitIntegrator final : public Integrator<dim> {
 public:
  double update_grid(const StepInputs<dim>& in, Grid<dim>& grid) override {
    static const PetscLogEvent p2g_event = register_log_event("FirnP2G");
    static const PetscLogEvent scatter_event = register_log_event("FirnScatterAdd");
    static const PetscLogEvent update_event = register_log_event("FirnGridUpdate");
    static const PetscLogEvent boundary_event = register_log_event("FirnBoundaries");
    {
      LogScope scope(p2g_event);
      // Only the nodes the particles reach are zeroed, updated and bounded (Grid::written()).
      double* local = grid.begin_p2g(grid.reach_of(in.particles.x.data(), in.particles.size()));
      p2g_explicit<dim>(in.particles, in.materials, in.transfer, in.dt, grid, local);
    }
    // Both halo exchanges at once (Grid::exchange_sums): then every node of the ghosted box
    // holds its whole sums, and the update and the boundaries run on all of them that can have
    // mass (Grid::written()), so G2P reads the same array with no second exchange.
    double* nodes;
    {
      LogScope scope(scatter_event);
      nodes = grid.exchange_sums();
    }
    const NodeBox& box = grid.ghosted();
    {
      LogScope scope(update_event);
      const bool flip = in.transfer.scheme == Transfer::flip;
      for (const NodeBox& region : grid.written())
        for_each_row(box, region, [&](PetscInt first, PetscInt count) {
          explicit_grid_update<dim>(grid, in.dt, in.gravity, in.damping, flip, nodes + std::ptrdiff_t(first) * grid.dof(),
                                    count);
        });
    }
    {
      LogScope scope(boundary_event);
      in.boundaries.apply(grid, box, grid.written(), nodes, in.time);  // moving colliders where they are at the step's start
    }
    return in.dt;
  }
};

}  // namespace

template <int dim>
std::unique_ptr<Integrator<dim>> make_integrator(MPI_Comm comm, const Scene& scene) {
  switch (scene.time.integrator) {
    case TimeIntegrator::explicit_euler: break;
    case TimeIntegrator::implicit_euler: return make_implicit_integrator<dim>(comm, scene.implicit);
  }
  return std::make_unique<ExplicitIntegrator<dim>>();
}

template std::unique_ptr<Integrator<2>> make_integrator<2>(MPI_Comm, const Scene&);
template std::unique_ptr<Integrator<3>> make_integrator<3>(MPI_Comm, const Scene&);

}  // namespace firn
