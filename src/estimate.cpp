// The run's cost from the scene alone, and the limits it is checked against (estimate.hpp).
#include "firn/estimate.hpp"

#include <petscsys.h>
#include <sys/statvfs.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "firn/check.hpp"
#include "firn/collective.hpp"
#include "firn/lattice.hpp"
#include "firn/materials.hpp"
#include "firn/transfer.hpp"

namespace firn {

namespace {

constexpr double kPi = 3.14159265358979323846;
/// Bodies with more lattice points than this in their bounding box are estimated, not counted.
constexpr double kCountLimit = 2e7;

/// Lattice points of the body's cell range (the points a count would visit).
double bounding_points(const DomainSpec& domain, const BodySpec& b) {
  std::array<std::int64_t, 3> first, last;
  body_cell_range(domain, b, first, last);
  double n = 1;
  for (int d = 0; d < domain.dim; ++d) n *= double(last[d] - first[d] + 1) * lattice_per_axis(b.particles_per_cell, domain.dim);
  return n;
}

/// The body's volume (area in 2-D) times the lattice's particles per unit volume.
double body_particles_by_volume(const DomainSpec& domain, const BodySpec& b) {
  const int dim = domain.dim;
  double volume = 0;
  switch (b.shape) {
    case Shape::box:
      volume = 1;
      for (int d = 0; d < dim; ++d) volume *= std::max(0.0, b.upper[d] - b.lower[d]);
      break;
    case Shape::sphere: volume = dim == 3 ? 4.0 / 3.0 * kPi * std::pow(b.radius, 3) : kPi * b.radius * b.radius; break;
    case Shape::cylinder: volume = kPi * b.radius * b.radius * b.height; break;
  }
  return volume * b.particles_per_cell / std::pow(domain.cell_size, dim);
}

/// How many bytes of particle state a scene's materials need (Particles::state_width).
template <int dim>
int scene_state_width(const Scene& scene) {
  int width = 0;
  for (const MaterialSpec& m : scene.materials) width = std::max(width, state_width<dim>(make_material<dim>(m.model, m.values)));
  return width;
}

/// Bytes of available memory on this machine (MemAvailable of /proc/meminfo), or 0 if unknown.
double available_memory() {
  std::ifstream in("/proc/meminfo");
  std::string key;
  double kib = 0;
  std::string unit;
  while (in >> key >> kib >> unit)
    if (key == "MemAvailable:") return kib * 1024;
  return 0;
}

/// Free bytes for an unprivileged user on the file system that holds `path` (or its nearest
/// existing ancestor), or -1 if unknown.
double free_space(std::filesystem::path path) {
  std::error_code ec;
  path = std::filesystem::absolute(path, ec);
  while (!path.empty() && !std::filesystem::exists(path, ec) && path != path.parent_path()) path = path.parent_path();
  struct statvfs fs {};
  if (statvfs(path.c_str(), &fs) != 0) return -1;
  return double(fs.f_bavail) * double(fs.f_frsize);
}

template <int dim>
RunEstimate estimate_dim(const Scene& scene, int ranks) {
  RunEstimate e;
  const DomainSpec& D = scene.domain;
  for (const BodySpec& b : scene.bodies) {
    if (bounding_points(D, b) <= kCountLimit) {
      e.particles += double(count_body_particles(D, b));
    } else {
      e.particles += body_particles_by_volume(D, b);
      e.particles_exact = e.particles_exact && b.shape == Shape::box;  // boxes: the product is exact
    }
  }
  const int pad = ghost_width(scene.physics.kernel);
  e.grid_nodes = 1;
  for (int d = 0; d < dim; ++d) {
    e.nodes[d] = static_cast<long long>(D.cells[d]) + 1 + 2 * pad;
    e.grid_nodes *= double(e.nodes[d]);
  }
  e.dof = grid_dof(dim, scene.physics.transfer);
  const int width = scene_state_width<dim>(scene);
  const double packed = 2 * dim + 2 * dim * dim + 2 + width + 2;  // Particles::packed_doubles
  // Measured against peak RSS (bench/big_snow.py, bench/README.md "Memory"): the particles'
  // arrays (packed doubles, the material an int32) with seeding's 1/64 room, and a sort's
  // permutation (4 bytes) and done-bits. Frames and checkpoints are written in pieces of
  // kPieceRows rows, so their buffers are a constant (below), not per particle; migration's
  // scratch is sized by the particles that move.
  double per_particle = (8 * packed - 4) * (1 + 1.0 / 64) + 4 + 0.125;
  // Per owned node: the global and the ghosted local vector (one vector on one rank, Grid), the
  // DMDA's local-to-global map and the sort's bucket starts (4 bytes each).
  double per_node = 8.0 * e.dof * (ranks > 1 ? 2 : 1) + 8;
  double per_ghost = 8.0 * e.dof + 4;  // a ghost node: in the local vector and the map only
  if (scene.time.integrator == TimeIntegrator::implicit_euler) {
    per_particle += 8.0 * (3 * dim * dim + dim * (dim - 1));  // the stored principal tangent
    per_node += 8.0 * dim * 14;  // SNES, KSP (CG) and the problem's vectors, the block preconditioner
  }
  e.particle_bytes = per_particle;
  e.node_bytes = per_node;
  // The particle split makes the counts even; a node split is even in nodes. Each rank's ghost
  // layers: `pad` nodes on both sides of a cut across the longest axis (a slab; a split along
  // more axes has a smaller surface per rank, so this bounds it).
  const double longest = double(*std::max_element(e.nodes.begin(), e.nodes.begin() + dim));
  const double ghosts = ranks > 1 ? 2.0 * pad * e.grid_nodes / longest : 0;
  e.memory_per_rank = (e.particles * per_particle + e.grid_nodes * per_node) / ranks + ghosts * per_ghost +
                      kPieceBufferBytes + kLibraryBytes;
  if (scene.output.enabled) {
    const OutputSpec& O = scene.output;
    const double interval = O.interval > 0 ? O.interval : scene.time.end;
    e.frames = std::floor(scene.time.end / interval) + 2;  // frame 0, each interval, the last
    const double frame_values = dim + dim + 1 + 1 + 0.5 + 1 + 1 + dim * dim + width + 1;  // position ... connectivity
    e.frame_bytes = e.particles * 8 * frame_values + (O.grid ? e.grid_nodes * 8 * (1 + dim) : 0) + 16384;
    e.checkpoint_bytes = e.particles * 8 * packed + 65536;
    e.output_bytes = e.frames * e.frame_bytes + O.checkpoints_kept * e.checkpoint_bytes;
  }
  return e;
}

}  // namespace

std::string format_bytes(double bytes) {
  const char* units[] = {"B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"};
  int u = 0;
  while (std::abs(bytes) >= 1024 && u < 6) {
    bytes /= 1024;
    ++u;
  }
  char text[64];
  std::snprintf(text, sizeof text, "%.3g %s", bytes, units[u]);
  return text;
}

RunEstimate estimate_run(const Scene& scene, int ranks) {
  return scene.domain.dim == 2 ? estimate_dim<2>(scene, ranks) : estimate_dim<3>(scene, ranks);
}

void check_limits(MPI_Comm comm, const Scene& scene, const RunEstimate& e, bool ignore_soft) {
  const std::string override_hint = " (the soft limits are lifted with --ignore-limits)";
  // Hard: PETSc indexes the grid's values with PetscInt.
  const double values = e.grid_nodes * e.dof;
  if (values > double(PETSC_MAX_INT)) {
    char text[512];
    std::snprintf(text, sizeof text,
                  "%s: domain.cell_size = %g m makes a grid of %.4g nodes x %d values = %.4g, more than PETSc's "
                  "index type holds (%lld; this PETSc uses %d-bit indices; allowed: a larger cell_size or a smaller "
                  "domain)",
                  scene.file.c_str(), scene.domain.cell_size, e.grid_nodes, e.dof, values,
                  static_cast<long long>(PETSC_MAX_INT), int(sizeof(PetscInt) * 8));
    throw SceneError(text);
  }
  if (ignore_soft) return;

  // Memory: the estimate per rank, times the ranks on this machine, against domain.max_memory
  // (per rank) or the machine's available memory. Every rank checks its machine; they agree.
  MPI_Comm node = MPI_COMM_NULL;
  FIRN_MPI(MPI_Comm_split_type(comm, MPI_COMM_TYPE_SHARED, 0, MPI_INFO_NULL, &node));
  int on_node = 1;
  FIRN_MPI(MPI_Comm_size(node, &on_node));
  FIRN_MPI(MPI_Comm_free(&node));
  std::string error;
  const double need = e.memory_per_rank * on_node;
  if (scene.domain.max_memory > 0) {
    const double limit = scene.domain.max_memory * 1073741824.0;
    if (e.memory_per_rank > limit)
      error = scene.file + ": the run needs about " + format_bytes(e.memory_per_rank) + " per rank (" +
              std::to_string(static_cast<long long>(e.particles)) +
              " particles, " + std::to_string(static_cast<long long>(e.grid_nodes)) +
              " grid nodes), more than domain.max_memory = " + format_bytes(limit) + override_hint;
  } else {
    const double available = available_memory();
    if (available > 0 && need > available)
      error = scene.file + ": the run needs about " + format_bytes(need) + " on this machine (" +
              std::to_string(on_node) + " rank(s) x " + format_bytes(e.memory_per_rank) + "; " +
              std::to_string(static_cast<long long>(e.particles)) + " particles, " +
              std::to_string(static_cast<long long>(e.grid_nodes)) + " grid nodes), but " + format_bytes(available) +
              " is available (allowed: more ranks or machines, a larger cell_size, fewer particles_per_cell, or "
              "domain.max_memory to state the limit per rank)" + override_hint;
  }
  agree_or_throw<SceneError>(comm, error, scene.file);

  // Output: the number of frames, and the bytes against the free space (rank 0's view of the
  // output directory's file system).
  if (!scene.output.enabled) return;
  const OutputSpec& O = scene.output;
  if (e.frames > O.max_frames) {
    char text[512];
    std::snprintf(text, sizeof text,
                  "%s: time.end = %g s with output.interval = %g s makes %.4g frames, more than output.max_frames = %d "
                  "(allowed: a larger output.interval, or a larger output.max_frames)",
                  scene.file.c_str(), scene.time.end, O.interval, e.frames, O.max_frames);
    throw SceneError(text + override_hint);
  }
  run_on_root<SceneError>(comm, scene.file, [&] {
    const double free = free_space(O.directory);
    if (free >= 0 && e.output_bytes > free)
      throw std::runtime_error(scene.file + ": the output needs about " + format_bytes(e.output_bytes) + " (" +
                               std::to_string(static_cast<long long>(e.frames)) + " frames of " +
                               format_bytes(e.frame_bytes) + ", " + std::to_string(O.checkpoints_kept) +
                               " checkpoint(s) of " + format_bytes(e.checkpoint_bytes) + "), but the file system of " +
                               O.directory + " has " + format_bytes(free) +
                               " free (allowed: a larger output.interval, another output.directory)" + override_hint);
  });
}

}  // namespace firn
