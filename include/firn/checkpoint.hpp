// Checkpoints: checkpoint_NNNNNN.h5 (NNNNNN = the step, at least 6 digits) in the output
// directory, everything a run needs to continue on any number of ranks:
//   - every particle field of Particles::for_each_field, as /particles/NAME of shape (n, width),
//     each rank's particles as one slab in rank order, with a checksum per dataset;
//   - the run state (run_state.hpp, exact), the scene text and its physics keys, the split
//     (particles per rank, the grid's ownership ranges), a format and a code version;
//   - the root attribute `complete`, written last.
// A checkpoint is written collectively under a temporary name, completed, renamed, and only
// then is the oldest beyond output.checkpoints_kept deleted: a run killed at any moment
// leaves its previous checkpoints loadable. Reading checks everything (format, dimension,
// completeness, sizes, checksums) and throws SceneError, on every rank, naming the file.
#pragma once

#include <mpi.h>

#include <string>
#include <vector>

#include "firn/grid.hpp"
#include "firn/particles.hpp"
#include "firn/run_state.hpp"

namespace firn {

/// The version of the file layout written; a reader refuses newer ones.
inline constexpr int checkpoint_format_version = 1;

/// "checkpoint_000120.h5" for step 120.
std::string checkpoint_file_name(long step);

/// Everything in a checkpoint but the particles (read by rank 0, the same on every rank).
struct CheckpointHeader {
  std::string path;
  int format_version = 0;
  std::string code_version;
  int dim = 0;
  long step = 0;
  double time = 0;
  unsigned long long particles = 0;
  int state_width = 0;                      // Particles::state_width of the run
  std::vector<unsigned long long> counts;   // particles per rank of the run that wrote it
  std::array<std::vector<long long>, 3> ranges;  // its grid's ownership ranges per axis
  RunState state;
  std::string scene_text;    // the scene that ran (after --set overrides)
  std::string physics_keys;  // Scene::physics_keys of that scene
  int ranks() const { return int(counts.size()); }
};

/// What a checkpoint is written from (the run state with the totals over ranks already in it,
/// see Simulation::checkpoint_state).
template <int dim>
struct CheckpointSource {
  const Particles<dim>& particles;
  const Grid<dim>& grid;
  const RunState& state;
  const std::string& scene_text;
  const std::string& physics_keys;
};

/// Collective: writes checkpoint_NNNNNN.h5 for state.step into `directory`, then deletes the
/// oldest complete checkpoints there beyond the newest `keep`. Returns the file's path. On a
/// failure every rank throws std::runtime_error naming the file; earlier checkpoints stay.
/// (Test hook: FIRN_TEST_CHECKPOINT_KILL=created|particles|complete|renamed kills every
/// rank with SIGKILL at that point of the write.)
template <int dim>
std::string write_checkpoint(MPI_Comm comm, const std::string& directory, const CheckpointSource<dim>& source,
                             int keep);

/// Collective: the header of the checkpoint at `path`, checked (exists, opens, is complete,
/// has a format version this code reads, holds every item). Throws SceneError naming the file
/// and the problem, on every rank.
CheckpointHeader read_checkpoint_header(MPI_Comm comm, const std::string& path);

/// Collective: the path of the complete checkpoint with the highest recorded step in
/// `directory` (by the step in the file, not its name or time stamp), "" if the directory
/// has no checkpoint file. Files that are not complete checkpoints are reported on stderr by
/// rank 0 and passed over; if every checkpoint file is so, SceneError.
std::string latest_checkpoint(MPI_Comm comm, const std::string& directory);

/// Collective: this rank's share of the checkpoint's particles. With `own_slabs` (the same
/// number of ranks as the run that wrote it) rank r reads exactly the particles rank r wrote,
/// in their order; otherwise even slabs, which the caller moves to their owners. Every
/// dataset's size and checksum is checked (SceneError naming the dataset, on every rank).
template <int dim>
Particles<dim> read_checkpoint_particles(MPI_Comm comm, const CheckpointHeader& header, bool own_slabs);

}  // namespace firn
