// Grid output (output.grid): hands the DMDA's nodal mass and velocity to Output::write_grid,
// and projects the initial particle state onto the grid for frame 0 (before any step).
#pragma once

#include <vector>

#include "firn/grid.hpp"
#include "firn/io.hpp"
#include "firn/materials.hpp"
#include "firn/particles.hpp"
#include "firn/transfer.hpp"

namespace firn {

/// Collective: P2G of the particles' current state without taking a step: dt = 0, so the
/// nodes get mass and momentum only (no stress impulse), then velocity = momentum / mass on
/// nodes with mass (0 elsewhere). No gravity, damping or boundary conditions are applied.
/// Leaves the DMDA global vector holding the result and no array checked out, as a step does.
/// Used for frame 0, when the grid holds nothing yet.
template <int dim>
void project_to_grid(const Particles<dim>& particles, const std::vector<Material<dim>>& materials,
                     const TransferSettings& transfer, Grid<dim>& grid);

/// Collective: writes grid_NNNNNN.h5 (NNNNNN = frame) and rewrites grid.xmf from the DMDA
/// global vector: after a step, the grid velocity after the update and the boundary
/// conditions, and the mass of that step's P2G. Logged as the PetscLogEvent FirnGridOutput
/// (firn/timing.hpp).
template <int dim>
void write_grid_frame(Output& out, Grid<dim>& grid, int frame, long step, double time);

}  // namespace firn
