#include "firn/grid_output.hpp"

#include "firn/check_petsc.hpp"
#include "firn/timing.hpp"

namespace firn {
namespace {

PetscLogEvent grid_output_event() {
  static const PetscLogEvent event = register_log_event("FirnGridOutput");
  return event;
}

}  // namespace

template <int dim>
void project_to_grid(const Particles<dim>& particles, const std::vector<Material<dim>>& materials,
                     const TransferSettings& transfer, Grid<dim>& grid) {
  LogScope scope(grid_output_event());
  double* local = grid.begin_p2g();
  p2g_inertia<dim>(particles, materials, transfer, grid, local);
  double* owned = grid.scatter_add();
  const int dof = grid.dof();
  const PetscInt n = grid.owned().count();
  for (PetscInt k = 0; k < n; ++k) {
    double* node = owned + std::ptrdiff_t(k) * dof;
    const double m = node[0];
    for (int d = 1; d < dof; ++d) node[d] = (m > 0 && d <= dim) ? node[d] / m : 0.0;
  }
  // Release the global array the way a step does (the halo fill is not needed, but it is the
  // grid's one way back to "no array checked out").
  grid.gather();
  grid.end_g2p();
}

template <int dim>
void write_grid_frame(Output& out, Grid<dim>& grid, int frame, long step, double time) {
  LogScope scope(grid_output_event());
  GridBlock block;
  const NodeBox& own = grid.owned();
  for (int d = 0; d < 3; ++d) {
    block.nodes[d] = static_cast<unsigned long long>(grid.nodes()[d]);
    block.start[d] = static_cast<unsigned long long>(own.start[d]);
    block.size[d] = static_cast<unsigned long long>(own.size[d]);
    block.origin[d] = d < dim ? grid.origin()[d] : 0.0;
  }
  block.spacing = grid.dx();
  block.dof = grid.dof();
  const PetscScalar* values = nullptr;
  ::Vec owned = grid.owned_vector();
  FIRN_PETSC(VecGetArrayRead(owned, &values));
  block.data = values;
  try {
    out.write_grid(frame, step, time, block);
  } catch (...) {
    VecRestoreArrayRead(owned, &values);
    throw;
  }
  FIRN_PETSC(VecRestoreArrayRead(owned, &values));
}

template void project_to_grid<2>(const Particles<2>&, const std::vector<Material<2>>&, const TransferSettings&,
                                 Grid<2>&);
template void project_to_grid<3>(const Particles<3>&, const std::vector<Material<3>>&, const TransferSettings&,
                                 Grid<3>&);
template void write_grid_frame<2>(Output&, Grid<2>&, int, long, double);
template void write_grid_frame<3>(Output&, Grid<3>&, int, long, double);

}  // namespace firn
