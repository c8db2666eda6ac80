// Output files: per-frame particle HDF5 (collective MPI-IO), the XDMF index, diagnostics.csv.
// Knows nothing of physics: the simulation hands it named per-particle arrays.
#pragma once

#include <mpi.h>

#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

namespace firn {

/// One per-particle dataset of a frame: `n_local * prod(shape)` values at `data`.
struct ParticleField {
  enum class Type { f64, i32, u64 };
  std::string name;                // dataset name under /particles
  std::vector<unsigned long long> shape;  // per-particle shape: {} scalar, {dim}, {dim, dim}
  Type type = Type::f64;
  const void* data = nullptr;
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
};

/// Throws std::runtime_error naming `directory` if it cannot be created/written, without
/// creating anything (checks the nearest existing ancestor).
void check_output_directory(const std::string& directory);

class Output {
 public:
  /// Collective. Creates `directory` if needed, removes an earlier run's particles_*.h5 and
  /// particles.xmf from it; rank 0 opens diagnostics.csv (truncating).
  Output(MPI_Comm comm, std::string directory, int dim);
  ~Output();
  Output(const Output&) = delete;
  Output& operator=(const Output&) = delete;

  /// Collective: write particles_NNNNNN.h5 (NNNNNN = frame) with each rank's slab, then
  /// rewrite particles.xmf atomically to list every frame written so far. `fields` must
  /// include "position" (shape {dim}); the same names and shapes on every rank.
  void write_particles(int frame, long step, double time, std::size_t n_local,
                       const std::vector<ParticleField>& fields);

  /// Collective: rank 0 writes a small text file (e.g. the scene that ran) into the directory,
  /// atomically.
  void write_text(const std::string& name, const std::string& text);

  /// Rank 0 appends a row to diagnostics.csv and flushes it; other ranks do nothing.
  void append_diagnostics(const DiagnosticsRow& row);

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

  MPI_Comm comm_;
  int rank_ = 0;
  std::string directory_;
  int dim_;
  std::vector<Frame> frames_;
  std::vector<ParticleField> last_fields_;  // names/shapes/types for the XDMF attributes
  std::ofstream diagnostics_;
};

}  // namespace firn
