#include "firn/grid_update.hpp"

namespace firn {

template <int dim>
void explicit_grid_update(const Grid<dim>& grid, double dt, const Vec<dim>& gravity, double damping, bool flip,
                          double* nodes, PetscInt count) {
  const double drag = 1.0 / (1.0 + damping * dt);
  const int dof = grid.dof();
  for (PetscInt k = 0; k < count; ++k) {
    double* node = nodes + std::ptrdiff_t(k) * dof;
    const double m = node[0];
    Eigen::Map<Vec<dim>> v(node + 1);
    if (m <= 0) {
      v.setZero();
      if (flip) Eigen::Map<Vec<dim>>(node + 1 + dim).setZero();
      continue;
    }
    const Vec<dim> momentum = v;
    if (flip) {
      Eigen::Map<Vec<dim>> slot(node + 1 + dim);  // force impulse in, old velocity out
      v = ((momentum + slot) / m + dt * gravity) * drag;
      slot = momentum / m;
    } else {
      v = (momentum / m + dt * gravity) * drag;
    }
  }
}

template void explicit_grid_update<2>(const Grid<2>&, double, const Vec<2>&, double, bool, double*, PetscInt);
template void explicit_grid_update<3>(const Grid<3>&, double, const Vec<3>&, double, bool, double*, PetscInt);

}  // namespace firn
