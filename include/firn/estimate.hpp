// What a scene will cost, from the scene alone (no particle is made, no lattice walked beyond
// small bodies), and the limits a run is checked against before anything is allocated:
//   hard  the grid's node count times its values per node fits PETSc's index type (PetscInt)
//   soft  the memory per node of the machine (its available memory, or domain.max_memory per
//         rank), the number of frames (output.max_frames), the output's size against the free
//         space of the output directory's file system
// A soft limit can be lifted with --ignore-limits; a hard one cannot.
#pragma once

#include <mpi.h>

#include <array>
#include <string>

#include "firn/scene.hpp"

namespace firn {

/// What every rank holds whatever the scene: MPI, PETSc, HDF5 and the executable (the resident
/// size of a run on an 8^3 grid, bench/README.md "Memory"), and a frame's piece buffers (J,
/// pressure, stress and the state columns of kPieceRows particles, the connectivity).
inline constexpr double kLibraryBytes = 48.0 * 1048576;
inline constexpr double kPieceBufferBytes = 8.0 * 1048576;

struct RunEstimate {
  double particles = 0;      // total over all bodies
  bool particles_exact = true;  // counted (false: volume x lattice density, for large curved bodies)
  std::array<long long, 3> nodes{1, 1, 1};  // grid nodes per axis, padding included
  double grid_nodes = 0;     // their product
  int dof = 0;               // values per node
  double particle_bytes = 0;  // bytes per particle at the peak (storage, seeding room, the sort)
  double node_bytes = 0;      // bytes per grid node (the DMDA's vectors)
  double memory_per_rank = 0;  // bytes, with the particles and nodes shared evenly
  double frames = 0;           // frames the run writes (0 without output)
  double frame_bytes = 0;      // bytes of one particle frame (and its grid frame)
  double checkpoint_bytes = 0;  // bytes of one checkpoint
  double output_bytes = 0;      // frames, plus output.checkpoints_kept checkpoints
};

/// The estimate for `scene` on `ranks` ranks. Seconds for any scene.
RunEstimate estimate_run(const Scene& scene, int ranks);

/// Collective: throws SceneError (the same on every rank) if the run cannot or should not
/// start: the hard limit always, the soft ones unless `ignore_soft`. Each message says what
/// was estimated, what the limit is, and how to lift it.
void check_limits(MPI_Comm comm, const Scene& scene, const RunEstimate& estimate, bool ignore_soft);

/// "1.5 GiB", "320 MiB", "12 KiB": a byte count for messages.
std::string format_bytes(double bytes);

}  // namespace firn
