// Scene description: the plain structs a scene file (TOML) is parsed into.
// Parsing and validation live in src/scene.cpp; nothing here knows about PETSc or MPI.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "firn/materials/parameters.hpp"

namespace firn {

/// A scene error: the message names the file, line, key and the allowed values.
struct SceneError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

enum class WallType { sticky, slip, separate };
/// How the grid's nodes are split among the ranks: into equal shares of the initial particles,
/// or PETSc's default of equal numbers of nodes.
enum class Balance { particles, nodes };
enum class Transfer { mls, apic, pic, flip };
enum class Shape { box, sphere, cylinder };
enum class ColliderShape { plane, sphere, box, cylinder };

/// One domain face: axis 0..dim-1, side 0 = lower, 1 = upper.
struct WallSpec {
  WallType type = WallType::slip;
  double friction = 0.0;  // Coulomb coefficient, used by `separate`
};

struct DomainSpec {
  int dim = 2;
  std::array<double, 3> lower{0, 0, 0};
  std::array<double, 3> upper{1, 1, 1};
  double cell_size = 0.01;
  std::array<std::array<WallSpec, 2>, 3> faces{};  // faces[axis][side]
  Balance balance = Balance::particles;
  int rebalance_interval = 0;  // steps between balance checks (0: the initial split stays)
  /// Number of cells per axis, (upper - lower) / cell_size rounded; upper is snapped to it.
  std::array<int, 3> cells{1, 1, 1};
};

struct TimeSpec {
  double end = 1.0;
  double cfl = 0.4;
  double dt_max = 1e-3;
  std::optional<double> dt;  // fixed step; when set, cfl is not used
};

struct PhysicsSpec {
  std::array<double, 3> gravity{0, 0, 0};
  Transfer transfer = Transfer::mls;
  double flip_blend = 0.95;
  int sort_interval = 10;  // steps between sorts by cell (0 = never)
  double damping = 0.0;    // 1/s: grid velocity damping for quasi-static settling (0 = none)
};

/// One [materials.NAME] table: the model's name and its parameters' values (defaults filled
/// in). Which keys a model has, and their ranges, the model itself declares
/// (include/firn/materials/).
struct MaterialSpec {
  std::string name;
  std::string model;        // a name from material_models() (materials/registry.hpp)
  double density = 1000.0;  // kg/m^3: every model's `density` parameter
  ParameterValues values;   // every key of the model
  double get(std::string_view key) const { return values.get(key); }
};

struct BodySpec {
  int material = 0;  // index into Scene::materials
  Shape shape = Shape::box;
  std::array<double, 3> lower{0, 0, 0}, upper{0, 0, 0};  // box
  std::array<double, 3> center{0, 0, 0};                  // sphere, cylinder
  double radius = 0.0;                                    // sphere, cylinder
  int axis = 2;                                           // cylinder axis 0,1,2
  double height = 0.0;                                    // cylinder length along axis
  int particles_per_cell = 4;                             // k^dim
  std::array<double, 3> velocity{0, 0, 0};
  double jitter = 0.0;     // fraction of the lattice spacing, [0, 1)
  std::uint64_t seed = 1;  // for the jitter
};

/// An analytic obstacle acting on grid nodes (see boundary.hpp). Positions are those at t = 0;
/// at time t the obstacle is displaced by velocity * t.
struct ColliderSpec {
  ColliderShape shape = ColliderShape::plane;
  std::array<double, 3> point{0, 0, 0}, normal{0, 1, 0};  // plane; normal unit (normalised by the parser)
  std::array<double, 3> center{0, 0, 0};                  // sphere, cylinder
  double radius = 0.0;                                    // sphere, cylinder
  int axis = 2;                                           // cylinder axis 0,1,2
  double height = 0.0;                                    // cylinder length along axis
  std::array<double, 3> lower{0, 0, 0}, upper{0, 0, 0};  // box (a solid obstacle)
  WallType type = WallType::slip;
  double friction = 0.0;                   // Coulomb coefficient, used by `separate`
  std::array<double, 3> velocity{0, 0, 0};  // constant velocity of the obstacle [m/s]
};

struct OutputSpec {
  std::string directory = "out";
  double interval = 0.01;             // simulated seconds between frames (0 = only first/last)
  bool grid = false;                  // also write grid_NNNNNN.h5 + grid.xmf
  int diagnostics_interval = 1;       // steps between diagnostics.csv rows
  double progress_seconds = 5.0;      // wall seconds between progress lines
  bool enabled = true;                // false: write no files at all (benchmarks, dry runs)
};

struct Scene {
  std::string file;  // path it was read from (for messages)
  std::string text;  // the scene text after --set overrides (stored in output)
  DomainSpec domain;
  TimeSpec time;
  PhysicsSpec physics;
  std::vector<MaterialSpec> materials;
  std::vector<BodySpec> bodies;
  std::vector<ColliderSpec> colliders;  // optional [[colliders]]
  OutputSpec output;
};

/// Parse and validate a scene. `text` is the file contents, `file` its name for messages,
/// `overrides` are "KEY=VALUE" strings from --set (VALUE is a TOML value).
/// Throws SceneError with "file:line: key: problem (allowed: ...)" on any bad input.
Scene parse_scene(const std::string& text, const std::string& file,
                  const std::vector<std::string>& overrides = {});

/// Read a file and parse it; a missing or unreadable file is a SceneError.
Scene load_scene(const std::string& path, const std::vector<std::string>& overrides = {});

const char* to_string(WallType);
const char* to_string(Balance);
const char* to_string(Transfer);
const char* to_string(Shape);
const char* to_string(ColliderShape);

// --- Body geometry and the particle lattice ----------------------------------------------
//
// Particles of a body are seeded on a lattice that is the same for every body and every rank,
// so counts are reproducible and independent of the decomposition:
//
//   k = lattice_per_axis(particles_per_cell, dim) = round(particles_per_cell^(1/dim))
//   for every grid cell c (an integer per axis; cell c spans [lower_d + c*dx, lower_d + (c+1)*dx))
//   and every sub-index s in 0..k-1 per axis, the lattice point is
//     x_d = lattice_coordinate(lower_d, dx, c_d, s_d, k) = lower_d + (c_d + (s_d + 0.5)/k) * dx
//   (lower = domain.lower, dx = domain.cell_size). The point belongs to the body if
//   body_contains(body, dim, x) holds for the *unjittered* point; jitter (a fraction of the
//   lattice spacing dx/k) is applied afterwards and does not change which points exist.
//   Only cells in body_cell_range() (those overlapping the body's bounding box) need visiting.
//
// The solver must create exactly count_body_particles() particles for a body; use these
// functions (not a re-derivation) so the floating-point rounding is identical.

/// Particles per axis per cell: round(particles_per_cell^(1/dim)).
int lattice_per_axis(int particles_per_cell, int dim);

/// Coordinate of lattice sub-point `sub` (0..k-1) of cell `cell` along one axis.
inline double lattice_coordinate(double lower, double dx, std::int64_t cell, int sub, int k) {
  return lower + (static_cast<double>(cell) + (sub + 0.5) / k) * dx;
}

/// Whether point x (dim coordinates) lies inside the body, boundary included.
/// box: lower <= x <= upper per axis; sphere: |x - center| <= radius (a disk in 2-D);
/// cylinder (3-D only; false in 2-D): distance from the axis line through center <= radius
/// and |x_axis - center_axis| <= height/2.
bool body_contains(const BodySpec& b, int dim, const double* x);

/// Axis-aligned bounding box of the body (only the first dim entries are meaningful).
void body_bounding_box(const BodySpec& b, int dim, std::array<double, 3>& lo,
                       std::array<double, 3>& hi);

/// Cells [first[d], last[d]] (inclusive) to visit for the body: every cell overlapping its
/// bounding box (plus one cell of margin against rounding), clamped to the domain.
void body_cell_range(const DomainSpec& domain, const BodySpec& b, std::array<std::int64_t, 3>& first,
                     std::array<std::int64_t, 3>& last);

/// Number of lattice points inside body `body` of the scene (see the lattice above).
std::size_t count_body_particles(const Scene& s, int body);

}  // namespace firn
