// The grid update on owned nodes: momentum to velocity, plus gravity (explicit Euler).
// The stress forces are already in the momentum (P2G adds dt f_i).
#pragma once

#include "firn/grid.hpp"

namespace firn {

/// `nodes` holds grid.dof() doubles per node, `count` nodes: the owned array
/// (grid.owned().count()), or the ghosted one after Grid::exchange_sums(), whose every node
/// holds its whole sums. On entry: mass, momentum (+ for FLIP the
/// force impulse); on exit: mass, new velocity (+ for FLIP the old velocity). Empty nodes get
/// zero velocity. `damping` (1/s) divides the new velocity by 1 + damping dt: a linear drag,
/// unconditionally stable, that lets a scene settle into equilibrium (it does not change it).
template <int dim>
void explicit_grid_update(const Grid<dim>& grid, double dt, const Vec<dim>& gravity, double damping, bool flip,
                          double* nodes, PetscInt count);

}  // namespace firn
