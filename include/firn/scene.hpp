// Scene description: the plain structs a scene file (TOML) is parsed into.
// Parsing and validation live in src/scene*.cpp (on top of toml_reader.hpp); nothing here knows
// about toml++, PETSc or MPI.
#pragma once

// The lattice and body geometry functions (lattice.hpp) take these structs; included here so
// that every user of a scene has them.
#include "firn/lattice.hpp"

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

/// open (domain faces only): no velocity constraint, and a particle that leaves the domain
/// through the face is removed (counted in diagnostics.csv's mass_out, particles_out).
enum class WallType { sticky, slip, separate, open };
/// How the grid's nodes are split among the ranks: into equal shares of the initial particles,
/// or PETSc's default of equal numbers of nodes.
enum class Balance { particles, nodes };
enum class Transfer { mls, apic, pic, flip };
/// The B-spline of the particle-grid transfers (math.hpp: QuadraticBSpline, CubicBSpline).
enum class Spline { quadratic, cubic };
/// The grid update of a step (integrator.hpp): "explicit" (symplectic Euler) or "implicit"
/// (backward Euler, solved with PETSc SNES/KSP: implicit.hpp).
enum class TimeIntegrator { explicit_euler, implicit_euler };
/// The implicit solve's preconditioner: the per-node dim x dim blocks of mass + stiffness, or
/// the mass alone (Jacobi on the mass matrix; for comparison).
enum class ImplicitPreconditioner { block_jacobi, mass };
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
  int rebalance_interval = 50;  // steps between balance checks (0: the initial split stays)
  /// Number of cells per axis, (upper - lower) / cell_size rounded; upper is snapped to it.
  std::array<int, 3> cells{1, 1, 1};
  double max_memory = 0;  // GiB per rank the run may need (0: the machine's available memory)
  /// True if any face of the scene's dimension is `open` (material may leave the domain).
  bool has_open_face() const {
    for (int a = 0; a < dim; ++a)
      for (const WallSpec& f : faces[a])
        if (f.type == WallType::open) return true;
    return false;
  }
};

struct TimeSpec {
  double end = 1.0;
  double cfl = 0.4;
  double dt_max = 1e-3;
  std::optional<double> dt;  // fixed step; when set, cfl is not used
  TimeIntegrator integrator = TimeIntegrator::explicit_euler;
  /// Wall-time budget (s, 0 = none): the run stops with a checkpoint (exit 4) before the next
  /// step and a checkpoint write would pass it. --max-wall overrides it.
  double max_wall_seconds = 0;
};

/// [implicit]: only with time.integrator = "implicit" (the solver's other settings come from
/// PETSc's options database, prefix -implicit_).
struct ImplicitSpec {
  /// Newton stops when |residual|_2 <= tolerance * the step's momentum scale
  /// sum_i m_i (|v*_i| + dt |g| + 1e-3 dx / dt) (implicit.hpp).
  double tolerance = 1e-6;
  int max_newton = 40;   // Newton iterations of a solve before the step is retried with dt / 2
  int max_retries = 5;   // halvings of one step before the run stops (exit 2)
  /// Solves per step with the lagged quantities (Drucker-Prager's cone radius, the friction's
  /// normal impulses; implicit.hpp): frozen at the predictor, then again at each solution.
  int lagged_solves = 2;
  ImplicitPreconditioner preconditioner = ImplicitPreconditioner::block_jacobi;
};

struct PhysicsSpec {
  std::array<double, 3> gravity{0, 0, 0};
  Transfer transfer = Transfer::mls;
  Spline kernel = Spline::quadratic;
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
  double checkpoint_interval = 0;         // simulated seconds between checkpoints (0 = none)
  double checkpoint_wall_interval = 3600; // wall seconds between checkpoints (0 = none)
  int checkpoints_kept = 2;               // the newest this many stay; older ones are deleted
  int max_frames = 100000;                // more frames than this: refused (estimate.hpp)
};

struct Scene {
  std::string file;  // path it was read from (for messages)
  std::string text;  // the scene text after --set overrides (stored in output)
  /// The keys a checkpoint's particles depend on, one "path = value" line each in a fixed
  /// order: every key but [output], time.end and time.max_wall_seconds (those may change on a
  /// restart), then the materials' order. A restart compares it with the checkpoint's.
  std::string physics_keys;
  DomainSpec domain;
  TimeSpec time;
  ImplicitSpec implicit;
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
const char* to_string(Spline);
const char* to_string(TimeIntegrator);
const char* to_string(ImplicitPreconditioner);
const char* to_string(Shape);
const char* to_string(ColliderShape);

}  // namespace firn
