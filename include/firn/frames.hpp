// Frame assembly: the per-particle datasets of a frame (position, velocity, id, mass, material,
// J, pressure, stress, and each material model's own datasets, e.g. snow's Jp), handed to
// Output::write_particles; and the grid frame when output.grid is on. Collective.
#pragma once

#include <vector>

#include "firn/grid.hpp"
#include "firn/io.hpp"
#include "firn/materials.hpp"
#include "firn/particles.hpp"
#include "firn/transfer.hpp"

namespace firn {

/// What a frame is written from.
template <int dim>
struct FrameSource {
  const Particles<dim>& particles;
  const std::vector<Material<dim>>& materials;
  const TransferSettings& transfer;
  Grid<dim>& grid;  // written from (and, at step 0, projected onto) when `with_grid`
  bool with_grid;
};

/// Collective: writes frame `frame` at (step, time).
template <int dim>
void write_frame(Output& out, const FrameSource<dim>& source, int frame, long step, double time);

}  // namespace firn
