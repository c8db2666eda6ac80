// Output files: per-frame particle HDF5 (collective MPI-IO), the XDMF index, diagnostics.csv,
// and (optional) per-frame grid HDF5 files with their own XDMF index.
// Knows nothing of physics: the simulation hands it named per-particle arrays and node boxes.
#pragma once

#include <mpi.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

namespace firn {

/// One per-particle dataset of a frame: `n_local * prod(shape)` values at `data`, or, for a
/// field computed only to be written (J, the stress), `rows`: it returns this rank's rows
/// [first, first + count) in a buffer of its own, valid until its next call. The file is written
/// in pieces of at most kPieceRows rows, so such a field never exists whole.
struct ParticleField {
  enum class Type { f64, i32, u64 };
  using Rows = std::function<const void*(std::size_t first, std::size_t count)>;
  std::string name;                // dataset name under /particles
  std::vector<unsigned long long> shape;  // per-particle shape: {} scalar, {dim}, {dim, dim}
  Type type = Type::f64;
  const void* data = nullptr;
  Rows rows{};  // used when data is null
};

/// Rows per piece of a particle file (frames and checkpoints): bounds the buffers of computed
/// fields (64 Ki rows x 9 doubles = 4.5 MiB for a 3-D stress) and keeps every MPI-IO call far
/// below its 2 GiB count limit, whatever the particles per rank.
inline constexpr std::size_t kPieceRows = std::size_t(1) << 16;

/// One rank's part of a grid frame: its box of nodes of a regular grid of `nodes` nodes per
/// axis (x, y, z; z = 1 in 2-D), whose node (i, j, k) is at origin + (i, j, k) spacing.
/// `data` holds `dof` doubles per node of the box, x fastest then y then z (PETSc's DMDA
/// order): dof 0 is the mass, dofs 1..dim the velocity; further dofs are not written.
struct GridBlock {
  std::array<unsigned long long, 3> nodes{1, 1, 1};  // global node counts (x, y, z)
  std::array<unsigned long long, 3> start{0, 0, 0};  // this rank's first node (x, y, z)
  std::array<unsigned long long, 3> size{0, 0, 0};   // this rank's node counts (x, y, z)
  std::array<double, 3> origin{0, 0, 0};             // position of node 0 [m] (x, y, z)
  double spacing = 0;                                // node spacing dx [m]
  int dof = 0;                                       // doubles per node in data (>= 1 + dim)
  const double* data = nullptr;
};

/// One row of diagnostics.csv (already reduced over ranks; rank 0 writes it).
struct DiagnosticsRow {
  long step = 0;
  double time = 0, dt = 0;
  unsigned long long particles = 0;
  double mass = 0;
  double momentum[3] = {0, 0, 0};
  double kinetic = 0, elastic = 0, gravitational = 0;
  double max_speed = 0;
  double imbalance = 1;  // max / mean particles per rank
  double wall_seconds = 0;
  /// The values of the Output's extra columns, in their order (e.g. the implicit integrator's
  /// newton_iterations, krylov_iterations, retries); as many as it has.
  std::vector<double> extra;
};

/// True once a collective write failed and the files it had open were left unclosed (see
/// src/hdf5_support.hpp): the process must then end with MPI_Abort, not MPI_Finalize.
bool output_files_abandoned();

/// Throws std::runtime_error naming `directory` if it cannot be created/written, without
/// creating anything (checks the nearest existing ancestor).
void check_output_directory(const std::string& directory);

class Output {
 public:
  /// Collective. Creates `directory` if needed, removes an earlier run's checkpoint_*.h5, particles_*.h5,
  /// particles.xmf, grid_*.h5 and grid.xmf (and their .tmp files) from it; rank 0 opens
  /// diagnostics.csv (truncating) and writes its header: the standard columns, then
  /// `extra_columns` (the same on every rank), whose values every row then carries in
  /// DiagnosticsRow::extra. Throws std::invalid_argument, creating nothing, for an extra column
  /// name that is empty or holds a comma, quote or line break.
  Output(MPI_Comm comm, std::string directory, int dim, std::vector<std::string> extra_columns = {});

  /// What a resumed Output keeps of an earlier run (e.g. one restarted from a checkpoint
  /// taken after frame frames_kept - 1, at step last_step).
  struct Resume {
    int frames_kept = 0;  // frames 0 .. frames_kept - 1 stay
    long last_step = 0;   // the step resumed from: no kept frame is later
    long rows_through = -1;  // the last step whose diagnostics row stays (-1: last_step)
  };

  /// Collective. Continues the output an earlier Output wrote into the existing `directory`:
  ///  - particles_NNNNNN.h5 of frames 0 .. frames_kept - 1 must exist and stay, and so do
  ///    grid_NNNNNN.h5 of those frames where they exist (grid output may have been off);
  ///    frame files from frames_kept on and left-over .tmp files of frames and indexes (written
  ///    after the checkpoint by the run that stopped) are removed;
  ///  - the frame lists are rebuilt from the kept files (attributes time, step, dim and
  ///    particles; the datasets' names, types and shapes, in the order they were written,
  ///    which frame files record; a grid's nodes, origin and spacing), and particles.xmf and
  ///    grid.xmf are rewritten to list just those frames (removed if there are none); the
  ///    next write_particles or write_grid adds its frame to them;
  ///  - diagnostics.csv keeps its header, which must be the one the fresh constructor writes
  ///    with the same `extra_columns`, and its rows of steps <= rows_through (a last row cut
  ///    short by the stop goes too), and append_diagnostics adds rows after them;
  ///  - checkpoint_NNNNNN.h5 of steps after last_step and checkpoint temporaries are removed
  ///    (the fresh constructor removes every checkpoint: they are the earlier run's).
  /// Rank 0 reads the files and the frame lists are broadcast, so every rank holds the same
  /// state. Nothing is changed unless all of it can be read: a missing directory, a missing,
  /// unreadable or inconsistent kept frame (other dim, step after last_step, ...) or a
  /// diagnostics.csv with another header or an unreadable row throws std::runtime_error
  /// naming the file, on every rank. Throws std::invalid_argument for frames_kept < 0 and for
  /// extra column names as the fresh constructor does.
  Output(MPI_Comm comm, std::string directory, int dim, const Resume& resume,
         std::vector<std::string> extra_columns = {});
  ~Output();
  Output(const Output&) = delete;
  Output& operator=(const Output&) = delete;

  /// Collective: write grid_NNNNNN.h5 (datasets /grid/mass of shape (nz,) ny, nx and
  /// /grid/velocity of shape (nz,) ny, nx, dim; root attributes time, step, dim, origin,
  /// spacing), each rank its block as a hyperslab, then rewrite grid.xmf atomically. The
  /// geometry (nodes, origin, spacing, dof) must be the same on every rank.
  void write_grid(int frame, long step, double time, const GridBlock& block);

  /// Collective: write particles_NNNNNN.h5 (NNNNNN = frame) with each rank's slab, then
  /// rewrite particles.xmf atomically to list every frame written so far. `fields` must
  /// include "position" (shape {dim}); the same names and shapes on every rank.
  void write_particles(int frame, long step, double time, std::size_t n_local,
                       const std::vector<ParticleField>& fields);

  /// Collective: rank 0 writes a small text file (e.g. the scene that ran) into the directory,
  /// atomically.
  void write_text(const std::string& name, const std::string& text);

  /// Rank 0 appends a row to diagnostics.csv and flushes it; other ranks do nothing. Every
  /// rank throws std::invalid_argument, writing nothing, unless row.extra has one value per
  /// extra column. A failed write is not collective here (no reduction per row): rank 0
  /// keeps it, and the next collective call (a frame, grid frame, text file, close())
  /// throws it as OutputFailure on every rank.
  void append_diagnostics(const DiagnosticsRow& row);

  /// Collective: the end of the output; throws a pending diagnostics.csv failure.
  void close();

  const std::string& directory() const { return directory_; }

 private:
  struct Frame {
    int frame;
    double time;
    unsigned long long n_total;
    long step;
    std::vector<ParticleField> fields;  // names/shapes/types of this frame (data == nullptr)
  };
  void remember_frame(int frame, long step, double time, unsigned long long n_total,
                      const std::vector<ParticleField>& fields);
  void write_xdmf();  // rank 0 only; atomically rewrites particles.xmf from frames_
  struct GridFrame {
    int frame;
    double time;
    long step;
    GridBlock geometry;  // nodes, origin, spacing (start/size/data unused)
  };
  void remember_grid_frame(int frame, long step, double time, const GridBlock& geometry);
  void write_grid_xdmf();  // rank 0 only; atomically rewrites grid.xmf from grid_frames_
  void resume_on_root(const Resume& resume);  // the resume's file work; rank 0 only
  void check_diagnostics();  // collective: throws a pending diagnostics.csv failure

  MPI_Comm comm_;
  int rank_ = 0;
  std::string directory_;
  int dim_;
  std::vector<Frame> frames_;
  std::vector<GridFrame> grid_frames_;
  std::vector<ParticleField> last_fields_;  // names/shapes/types for the XDMF attributes
  std::vector<std::string> extra_columns_;  // diagnostics.csv's columns after the standard ones
  std::ofstream diagnostics_;
  std::string diagnostics_error_;  // rank 0: a failed diagnostics.csv write, not yet reported
};

}  // namespace firn
