// Where particles live: the split of the grid among the ranks at equal shares of particles
// (domain.balance, domain.rebalance_interval), the move of every particle to its owner after a
// new split, and the sort by (material, owner node) that gives the kernels their material runs
// and their memory locality.
#pragma once

#include <mpi.h>

#include <vector>

#include "firn/check.hpp"
#include "firn/grid.hpp"
#include "firn/particles.hpp"
#include "firn/transfer.hpp"

namespace firn {

/// Slabs along each axis of PETSc's process grid, cut at equal shares of the particles whose
/// positions for_each_position(visit) hands to visit (counted per node plane by every rank for
/// its own particles, then summed: collective). Empty ranges: too few nodes to choose, keep
/// PETSc's split.
template <int dim, class F>
typename Grid<dim>::Ranges particle_balanced_ranges(const Grid<dim>& grid, F&& for_each_position) {
  typename Grid<dim>::Ranges ranges;
  std::vector<double> count[dim];
  for (int d = 0; d < dim; ++d) count[d].assign(grid.nodes()[d], 0.0);
  for_each_position([&](const double* x) {
    const auto node = grid.owner_node(x);
    for (int d = 0; d < dim; ++d) ++count[d][node[d]];
  });
  for (int d = 0; d < dim; ++d) {
    FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, count[d].data(), int(count[d].size()), MPI_DOUBLE, MPI_SUM, grid.comm()));
    // At least ghost width + 1 nodes per slab, as the DMDA's stencil needs.
    ranges[d] = balanced_split(count[d], int(grid.procs()[d]), grid.pad() + 1);
    if (ranges[d].empty()) return {};
  }
  return ranges;
}

/// Collective: is the largest per-rank particle count more than `tolerance` times the mean?
bool particle_counts_drifted(MPI_Comm comm, std::size_t local_count, double tolerance = 1.1);

/// Collective: every particle to the rank that owns its node under `grid` (after a new split;
/// any rank may be the destination, so this builds a Migrator over all ranks: a rare event,
/// not a step's exchange). `traffic` (may be null): what the move sent is added there.
template <int dim>
void move_to_owners(Particles<dim>& particles, const Grid<dim>& grid, MigrationTraffic* traffic = nullptr);

/// Sort by (material, owner node): material runs for the kernels' dispatch, and particles that
/// share grid nodes next to each other in memory. A stable counting sort, O(particles + nodes).
template <int dim>
void sort_particles(Particles<dim>& particles, const Grid<dim>& grid, std::size_t materials);

}  // namespace firn
