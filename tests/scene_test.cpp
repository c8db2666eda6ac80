// Unit tests of the scene parser (src/scene.cpp): good scenes parse to the right values, every
// kind of bad input is a SceneError whose message names the key path and the line, --set
// overrides, the particle lattice count, the scene text a run stores (toml_writer.hpp), and the
// limits on the text before it is parsed (scene_input.hpp).
#include "firn/scene.hpp"
#include "firn/scene_input.hpp"
#include "firn/toml_reader.hpp"
#include "firn/toml_writer.hpp"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <future>
#include <initializer_list>
#include <iterator>
#include <string>
#include <vector>

namespace {

using firn::SceneError;

// The example scene of the format description: two materials, two bodies.
const std::string example = R"([domain]
dim = 2
lower = [0.0, 0.0]
upper = [1.0, 0.5]
cell_size = 0.01
boundary = "slip"
friction = 0.0
[domain.faces.y_lower]
boundary = "sticky"

[materials.jelly]
model = "neo_hookean"
density = 1000.0
youngs_modulus = 1e5
poisson_ratio = 0.3

[materials.water]
model = "fluid"
density = 998.0
bulk_modulus = 2e5
gamma = 7.0
viscosity = 1e-3

[time]
end = 0.5
cfl = 0.4
dt_max = 1e-3

[physics]
gravity = [0.0, -9.81]
transfer = "apic"
flip_blend = 0.9
sort_interval = 5

[[bodies]]
material = "jelly"
shape = "box"
lower = [0.1, 0.1]
upper = [0.3, 0.3]
particles_per_cell = 4
velocity = [1.0, 0.0]

[[bodies]]
material = "water"
shape = "sphere"
center = [0.7, 0.25]
radius = 0.1
particles_per_cell = 9
jitter = 0.5
seed = 42

[output]
directory = "out/example"
interval = 0.02
grid = true
diagnostics_interval = 3
progress_seconds = 2.5
)";

// A minimal 3-D scene: only the required keys, plus a cylinder.
const std::string minimal_3d = R"([domain]
dim = 3
lower = [0, 0, 0]
upper = [1, 1, 2]
cell_size = 0.05
[time]
end = 1
[materials.snow]
model = "fixed_corotated"
[[bodies]]
material = "snow"
shape = "cylinder"
center = [0.5, 0.5, 1.0]
radius = 0.25
height = 1.0
axis = "x"
)";

firn::Scene parse(const std::string& text, const std::vector<std::string>& overrides = {}) {
  return firn::parse_scene(text, "scene.toml", overrides);
}

// `text` with the first occurrence of `from` replaced by `to` (the test fails if absent).
std::string edit(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << "test bug: '" << from << "' not in the scene";
  if (pos != std::string::npos) text.replace(pos, from.size(), to);
  return text;
}

// "scene.toml:LINE:" for the line of `text` holding `needle` (so tests need no hand-counted lines).
std::string line_of(const std::string& text, const std::string& needle) {
  const auto pos = text.find(needle);
  EXPECT_NE(pos, std::string::npos) << "test bug: '" << needle << "' not in the scene";
  const auto line = 1 + std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(pos), '\n');
  return "scene.toml:" + std::to_string(line) + ":";
}

// The message of the SceneError that parsing throws ("" and a test failure if none).
std::string error_of(const std::string& text, const std::vector<std::string>& overrides = {}) {
  try {
    parse(text, overrides);
  } catch (const SceneError& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected a SceneError";
  return "";
}

#define EXPECT_HAS(haystack, needle) \
  EXPECT_NE(std::string(haystack).find(needle), std::string::npos) << "'" << (needle) << "' not in: " << (haystack)

void expect_error(const std::string& text, std::initializer_list<std::string> parts,
                  const std::vector<std::string>& overrides = {}) {
  const std::string msg = error_of(text, overrides);
  for (const auto& p : parts) EXPECT_HAS(msg, p);
}

// --- good scenes ---------------------------------------------------------------------------

TEST(SceneParse, ExampleDomainTimePhysics) {
  const firn::Scene s = parse(example);
  EXPECT_EQ(s.file, "scene.toml");
  EXPECT_EQ(s.domain.dim, 2);
  EXPECT_DOUBLE_EQ(s.domain.upper[0], 1.0);
  EXPECT_DOUBLE_EQ(s.domain.upper[1], 0.5);
  EXPECT_DOUBLE_EQ(s.domain.cell_size, 0.01);
  EXPECT_EQ(s.domain.cells[0], 100);
  EXPECT_EQ(s.domain.cells[1], 50);
  EXPECT_EQ(s.domain.faces[1][0].type, firn::WallType::sticky);  // y_lower
  EXPECT_EQ(s.domain.faces[1][1].type, firn::WallType::slip);
  EXPECT_EQ(s.domain.faces[0][0].type, firn::WallType::slip);
  EXPECT_DOUBLE_EQ(s.time.end, 0.5);
  EXPECT_FALSE(s.time.dt.has_value());
  EXPECT_DOUBLE_EQ(s.physics.gravity[1], -9.81);
  EXPECT_EQ(s.physics.transfer, firn::Transfer::apic);
  EXPECT_DOUBLE_EQ(s.physics.flip_blend, 0.9);
  EXPECT_EQ(s.physics.sort_interval, 5);
  EXPECT_EQ(s.text, example);  // no overrides: the file as written
}

TEST(SceneParse, ExampleMaterialsBodiesOutput) {
  const firn::Scene s = parse(example);
  ASSERT_EQ(s.materials.size(), 2u);
  EXPECT_EQ(s.materials[0].name, "jelly");
  EXPECT_EQ(s.materials[0].model, std::string("neo_hookean"));
  EXPECT_DOUBLE_EQ(s.materials[0].get("youngs_modulus"), 1e5);
  EXPECT_DOUBLE_EQ(s.materials[0].get("poisson_ratio"), 0.3);
  EXPECT_EQ(s.materials[1].name, "water");
  EXPECT_EQ(s.materials[1].model, std::string("fluid"));
  EXPECT_DOUBLE_EQ(s.materials[1].density, 998.0);
  EXPECT_DOUBLE_EQ(s.materials[1].get("viscosity"), 1e-3);

  ASSERT_EQ(s.bodies.size(), 2u);
  EXPECT_EQ(s.bodies[0].material, 0);
  EXPECT_EQ(s.bodies[0].shape, firn::Shape::box);
  EXPECT_DOUBLE_EQ(s.bodies[0].upper[1], 0.3);
  EXPECT_DOUBLE_EQ(s.bodies[0].velocity[0], 1.0);
  EXPECT_EQ(s.bodies[1].material, 1);
  EXPECT_EQ(s.bodies[1].shape, firn::Shape::sphere);
  EXPECT_DOUBLE_EQ(s.bodies[1].center[0], 0.7);
  EXPECT_DOUBLE_EQ(s.bodies[1].radius, 0.1);
  EXPECT_EQ(s.bodies[1].particles_per_cell, 9);
  EXPECT_DOUBLE_EQ(s.bodies[1].jitter, 0.5);
  EXPECT_EQ(s.bodies[1].seed, 42u);

  EXPECT_EQ(s.output.directory, "out/example");
  EXPECT_DOUBLE_EQ(s.output.interval, 0.02);
  EXPECT_TRUE(s.output.grid);
  EXPECT_EQ(s.output.diagnostics_interval, 3);
  EXPECT_DOUBLE_EQ(s.output.progress_seconds, 2.5);
}

TEST(SceneParse, DefaultsAndIntegersAsNumbers) {
  const firn::Scene s = parse(minimal_3d);
  EXPECT_EQ(s.domain.dim, 3);
  EXPECT_DOUBLE_EQ(s.domain.upper[2], 2.0);  // integers accepted as numbers
  EXPECT_EQ(s.domain.cells[2], 40);
  for (const auto& axis : s.domain.faces)
    for (const auto& face : axis) {
      EXPECT_EQ(face.type, firn::WallType::slip);
      EXPECT_DOUBLE_EQ(face.friction, 0.0);
    }
  EXPECT_DOUBLE_EQ(s.time.end, 1.0);
  EXPECT_DOUBLE_EQ(s.time.cfl, 0.4);
  EXPECT_DOUBLE_EQ(s.time.dt_max, 1e-3);
  EXPECT_DOUBLE_EQ(s.physics.gravity[2], 0.0);
  EXPECT_EQ(s.physics.transfer, firn::Transfer::mls);
  EXPECT_EQ(s.physics.kernel, firn::Spline::quadratic);
  EXPECT_DOUBLE_EQ(s.physics.flip_blend, 0.95);
  EXPECT_EQ(s.physics.sort_interval, 10);
  EXPECT_DOUBLE_EQ(s.materials[0].density, 1000.0);
  EXPECT_DOUBLE_EQ(s.materials[0].get("youngs_modulus"), 1e5);
  EXPECT_DOUBLE_EQ(s.materials[0].get("poisson_ratio"), 0.3);
  const firn::BodySpec& b = s.bodies[0];
  EXPECT_EQ(b.shape, firn::Shape::cylinder);
  EXPECT_EQ(b.axis, 0);
  EXPECT_DOUBLE_EQ(b.height, 1.0);
  EXPECT_EQ(b.particles_per_cell, 8);  // 3-D default
  EXPECT_DOUBLE_EQ(b.jitter, 0.0);
  EXPECT_EQ(b.seed, 1u);
  EXPECT_EQ(s.output.directory, "out");
  EXPECT_DOUBLE_EQ(s.output.interval, 0.01);
  EXPECT_FALSE(s.output.grid);
  EXPECT_EQ(s.output.diagnostics_interval, 1);
  EXPECT_DOUBLE_EQ(s.output.progress_seconds, 5.0);
  EXPECT_DOUBLE_EQ(s.output.checkpoint_interval, 0.0);
  EXPECT_DOUBLE_EQ(s.output.checkpoint_wall_interval, 3600.0);
  EXPECT_EQ(s.output.checkpoints_kept, 2);
  EXPECT_DOUBLE_EQ(s.time.max_wall_seconds, 0.0);
}

// The restart keys, and the physics keys a restart compares: everything but [output],
// time.end and time.max_wall_seconds, exact, and the materials' order.
TEST(SceneParse, CheckpointKeysAndPhysicsKeys) {
  const firn::Scene a = firn::parse_scene(example, "a.toml",
                                          {"output.checkpoint_interval=0.5", "output.checkpoint_wall_interval=60",
                                           "output.checkpoints_kept=3", "time.max_wall_seconds=7200"});
  EXPECT_DOUBLE_EQ(a.output.checkpoint_interval, 0.5);
  EXPECT_DOUBLE_EQ(a.output.checkpoint_wall_interval, 60.0);
  EXPECT_EQ(a.output.checkpoints_kept, 3);
  EXPECT_DOUBLE_EQ(a.time.max_wall_seconds, 7200.0);
  const firn::Scene b = firn::parse_scene(example, "b.toml",
                                          {"time.end=9.0", "output.interval=0.3", "output.directory=\"elsewhere\""});
  EXPECT_EQ(a.physics_keys, b.physics_keys) << "time.end and [output] may change on a restart";
  EXPECT_HAS(a.physics_keys, "domain.cell_size = ");
  EXPECT_HAS(a.physics_keys, "materials (in index order) = ");
  EXPECT_EQ(a.physics_keys.find("output."), std::string::npos);
  const firn::Scene c = firn::parse_scene(example, "c.toml", {"time.cfl=0.40000000000000008"});
  EXPECT_NE(a.physics_keys, c.physics_keys) << "a change in the 17th digit is a change";
  EXPECT_HAS(c.physics_keys, "time.cfl = 0.40000000000000008");
}

TEST(SceneParse, TwoDimensionalDefaultsAndFluidDefaults) {
  const std::string text = edit(edit(example, "particles_per_cell = 4\n", ""), "bulk_modulus = 2e5\ngamma = 7.0\n", "");
  const firn::Scene s = parse(text);
  EXPECT_EQ(s.bodies[0].particles_per_cell, 4);  // 2-D default
  EXPECT_DOUBLE_EQ(s.materials[1].get("bulk_modulus"), 2e5);
  EXPECT_DOUBLE_EQ(s.materials[1].get("gamma"), 7.0);
}

TEST(SceneParse, FacesInheritDomainWallAndFriction) {
  const std::string text = edit(edit(example, "boundary = \"slip\"\nfriction = 0.0", "boundary = \"separate\"\nfriction = 0.3"),
                                "boundary = \"sticky\"", "friction = 0.7\n[domain.faces.x_upper]\nboundary = \"sticky\"");
  const firn::Scene s = parse(text);
  EXPECT_EQ(s.domain.faces[0][0].type, firn::WallType::separate);
  EXPECT_DOUBLE_EQ(s.domain.faces[0][0].friction, 0.3);
  EXPECT_EQ(s.domain.faces[1][0].type, firn::WallType::separate);  // y_lower: only friction set
  EXPECT_DOUBLE_EQ(s.domain.faces[1][0].friction, 0.7);
  EXPECT_EQ(s.domain.faces[0][1].type, firn::WallType::sticky);
}

// Open faces: on every face (domain.boundary) or on one; the allowed values name open; a collider
// cannot be open (it is an obstacle, not a face of the domain).
TEST(SceneParse, OpenFaces) {
  const firn::Scene none = parse(example);
  EXPECT_FALSE(none.domain.has_open_face());
  const firn::Scene one = parse(edit(example, "boundary = \"sticky\"", "boundary = \"open\""));
  EXPECT_EQ(one.domain.faces[1][0].type, firn::WallType::open);  // y_lower
  EXPECT_EQ(one.domain.faces[0][0].type, firn::WallType::slip);
  EXPECT_TRUE(one.domain.has_open_face());
  const firn::Scene all = parse(edit(edit(example, "boundary = \"slip\"", "boundary = \"open\""),
                                     "boundary = \"sticky\"", "friction = 0.0"));
  for (int a = 0; a < 2; ++a)
    for (int side = 0; side < 2; ++side) EXPECT_EQ(all.domain.faces[a][side].type, firn::WallType::open);
  EXPECT_STREQ(firn::to_string(firn::WallType::open), "open");
  const std::string bad = edit(example, "boundary = \"sticky\"", "boundary = \"leaky\"");
  expect_error(bad, {line_of(bad, "leaky"), "domain.faces.y_lower.boundary", "\"leaky\"",
                     "allowed: sticky, slip, separate, open"});
  const std::string bad_domain = edit(example, "boundary = \"slip\"", "boundary = \"leaky\"");
  expect_error(bad_domain, {line_of(bad_domain, "leaky"), "domain.boundary", "allowed: sticky, slip, separate, open"});
  const std::string collider = edit(example, "[output]",
                                    "[[colliders]]\nshape = \"sphere\"\ncenter = [0.5, 0.4]\nradius = 0.05\n"
                                    "boundary = \"open\"\n\n[output]");
  expect_error(collider, {line_of(collider, "\"open\""), "colliders.0.boundary", "allowed: sticky, slip, separate"});
}

TEST(SceneParse, MaterialsKeepFileOrder) {
  // toml++ keeps table keys sorted; the body's material index must follow the file instead.
  const std::string text = edit(edit(example, "[materials.jelly]", "[materials.zeta]"), "material = \"jelly\"",
                                "material = \"zeta\"");
  const firn::Scene s = parse(text);
  EXPECT_EQ(s.materials[0].name, "zeta");
  EXPECT_EQ(s.materials[1].name, "water");
  EXPECT_EQ(s.bodies[0].material, 0);
}

TEST(SceneParse, FixedStepAndSnappedUpper) {
  const std::string text = edit(edit(example, "dt_max = 1e-3", "dt = 1e-5"), "upper = [1.0, 0.5]", "upper = [1.0000000001, 0.5]");
  const firn::Scene s = parse(text);
  ASSERT_TRUE(s.time.dt.has_value());
  EXPECT_DOUBLE_EQ(*s.time.dt, 1e-5);
  EXPECT_EQ(s.domain.cells[0], 100);
  EXPECT_DOUBLE_EQ(s.domain.upper[0], 1.0);  // snapped to lower + cells * cell_size
}

// --- bad input: every message names the key path and, where it is in the file, the line -----

TEST(SceneErrors, MissingFile) {
  try {
    firn::load_scene("/nonexistent/firn/scene.toml");
    FAIL() << "expected a SceneError";
  } catch (const SceneError& e) {
    EXPECT_HAS(e.what(), "/nonexistent/firn/scene.toml: cannot read scene file (");
  }
}

TEST(SceneErrors, DirectoryIsNotAScene) {
  try {
    firn::load_scene("/tmp");
    FAIL() << "expected a SceneError";
  } catch (const SceneError& e) {
    EXPECT_EQ(std::string(e.what()), "/tmp: is a directory, not a scene file (allowed: a regular file)");
  }
}

TEST(SceneErrors, TomlSyntaxError) {
  const std::string text = edit(example, "cell_size = 0.01", "cell_size = = 0.01");
  expect_error(text, {line_of(text, "cell_size"), ": TOML syntax error: "});
}

TEST(SceneErrors, UnknownKeyNamesKeyLineAndAllowedKeys) {
  const std::string text = edit(example, "cell_size = 0.01\n", "cell_size = 0.01\nfoo = 1\n");
  const std::string msg = error_of(text);
  EXPECT_EQ(msg, line_of(text, "foo") +
                     "1: domain.foo: unknown key (allowed: dim, lower, upper, cell_size, boundary, friction, faces, balance, rebalance_interval, max_memory)");
}

TEST(SceneErrors, UnknownTable) {
  const std::string text = example + "[solver]\nkind = \"cg\"\n";
  expect_error(text, {line_of(text, "[solver]"), "solver: unknown key",
                      "allowed: domain, time, implicit, physics, materials, bodies, colliders, output"});
}

TEST(SceneErrors, UnknownNestedKeys) {
  std::string text = edit(example, "boundary = \"sticky\"", "boundary = \"sticky\"\ncolour = 1");
  expect_error(text, {line_of(text, "colour"), "domain.faces.y_lower.colour: unknown key"});
  text = edit(example, "sort_interval = 5", "sort_interval = 5\nsubsteps = 2");
  expect_error(text, {line_of(text, "substeps"), "physics.substeps: unknown key"});
  text = edit(example, "grid = true", "grid = true\nformat = \"vtk\"");
  expect_error(text, {line_of(text, "format"), "output.format: unknown key"});
}

TEST(SceneErrors, WrongTypes) {
  std::string text = edit(example, "dim = 2", "dim = \"two\"");
  expect_error(text, {line_of(text, "dim ="), "domain.dim: \"two\" is a string, expected an integer"});
  text = edit(example, "density = 1000.0", "density = \"heavy\"");
  expect_error(text, {line_of(text, "heavy"), "materials.jelly.density: \"heavy\" is a string, expected a number"});
  text = edit(example, "model = \"neo_hookean\"", "model = 3");
  expect_error(text, {line_of(text, "model = 3"), "materials.jelly.model: 3 is an integer, expected a string",
                      "allowed: neo_hookean, fixed_corotated, fluid"});
  text = edit(example, "grid = true", "grid = 1");
  expect_error(text, {line_of(text, "grid ="), "output.grid: 1 is an integer, expected a boolean"});
  text = edit(example, "sort_interval = 5", "sort_interval = 5.5");
  expect_error(text, {line_of(text, "sort_interval"), "physics.sort_interval: 5.5 is a float, expected an integer"});
  text = edit(example, "lower = [0.1, 0.1]", "lower = [0.1, \"a\"]");
  expect_error(text, {line_of(text, "\"a\""), "bodies.0.lower: element 1 is \"a\""});
  expect_error("domain = 3\n[time]\nend = 1\n", {"scene.toml:1:10: domain: 3 is an integer, expected a table"});
}

TEST(SceneErrors, NegativeDensityAndModuli) {
  std::string text = edit(example, "density = 998.0", "density = -998.0");
  expect_error(text, {line_of(text, "-998"), "materials.water.density: -998.0 is out of range (allowed: density > 0)"});
  text = edit(example, "youngs_modulus = 1e5", "youngs_modulus = -1e5");
  expect_error(text, {line_of(text, "youngs_modulus"), "materials.jelly.youngs_modulus: -1e+05 is out of range",
                      "youngs_modulus > 0"});
  text = edit(example, "bulk_modulus = 2e5", "bulk_modulus = 0");
  expect_error(text, {line_of(text, "bulk_modulus"), "materials.water.bulk_modulus: 0 is out of range"});
  text = edit(example, "viscosity = 1e-3", "viscosity = -1");
  expect_error(text, {line_of(text, "viscosity"), "materials.water.viscosity: -1 is out of range (allowed: viscosity >= 0)"});
}

TEST(SceneErrors, PoissonRatioHalfIsTheDocumentedMessage) {
  const std::string text = edit(example, "poisson_ratio = 0.3", "poisson_ratio = 0.5");
  EXPECT_EQ(error_of(text), line_of(text, "poisson_ratio") +
                                "17: materials.jelly.poisson_ratio: 0.5 is out of range (allowed: -1 < poisson_ratio < 0.5)");
  expect_error(edit(example, "poisson_ratio = 0.3", "poisson_ratio = -1"), {"materials.jelly.poisson_ratio: -1 is out of range"});
}

TEST(SceneErrors, CellSizeZeroOrNegative) {
  std::string text = edit(example, "cell_size = 0.01", "cell_size = 0");
  expect_error(text, {line_of(text, "cell_size"), "domain.cell_size: 0 is out of range (allowed: cell_size > 0)"});
  text = edit(example, "cell_size = 0.01", "cell_size = -0.01");
  expect_error(text, {line_of(text, "cell_size"), "domain.cell_size: -0.01 is out of range"});
}

TEST(SceneErrors, NonIntegerAndTooFewCells) {
  std::string text = edit(example, "cell_size = 0.01", "cell_size = 0.03");
  expect_error(text, {line_of(text, "cell_size"), "domain.cell_size: on axis x", "= 33.33333333 cells", "not a whole number"});
  text = edit(example, "cell_size = 0.01", "cell_size = 0.5");
  expect_error(text, {line_of(text, "cell_size"), "domain.cell_size: on axis y", "= 1 cell (", "at least 2 cells"});
}

TEST(SceneErrors, UpperNotGreaterThanLower) {
  std::string text = edit(example, "upper = [1.0, 0.5]", "upper = [1.0, 0.0]");
  expect_error(text, {line_of(text, "upper = [1.0, 0.0]"), "domain.upper: upper 0 is not greater than lower 0 on axis y"});
  text = edit(example, "upper = [0.3, 0.3]", "upper = [0.05, 0.3]");
  expect_error(text, {line_of(text, "upper = [0.05"), "bodies.0.upper: upper 0.05 is not greater than lower 0.1 on axis x"});
}

TEST(SceneErrors, BodyOutsideDomain) {
  const std::string text = edit(example, "center = [0.7, 0.25]", "center = [0.7, 0.45]");
  expect_error(text, {line_of(text, "center"), "bodies.1.center: body 1 (sphere) extends outside the domain on axis y",
                      "[0.35, 0.55]"});
  const std::string box = edit(example, "lower = [0.1, 0.1]", "lower = [-0.1, 0.1]");
  expect_error(box, {line_of(box, "lower = [-0.1"), "bodies.0.lower: body 0 (box) extends outside the domain on axis x"});
}

TEST(SceneErrors, BodyWithNoParticles) {
  // A disk of radius 0.001 centred between lattice points (spacing 0.01 / 3) holds none.
  const std::string text = edit(example, "radius = 0.1", "radius = 0.001");
  expect_error(text, {line_of(text, "[[bodies]]\nmaterial = \"water\""),
                      "bodies.1: body 1 has no particles: it is smaller than the lattice spacing"});
}

TEST(SceneErrors, UndefinedMaterialListsDefinedOnes) {
  const std::string text = edit(example, "material = \"jelly\"", "material = \"stone\"");
  EXPECT_EQ(error_of(text), line_of(text, "stone") +
                                "12: bodies.0.material: \"stone\" is not a defined material (allowed: jelly, water)");
}

TEST(SceneErrors, ParticlesPerCellNotAPower) {
  std::string text = edit(example, "particles_per_cell = 4", "particles_per_cell = 5");
  expect_error(text, {line_of(text, "particles_per_cell = 5"), "bodies.0.particles_per_cell: 5 is not k^2", "1, 4, 9, 16"});
  text = minimal_3d + "particles_per_cell = 9\n";
  expect_error(text, {line_of(text, "particles_per_cell"), "bodies.0.particles_per_cell: 9 is not k^3", "1, 8, 27"});
  text = edit(example, "particles_per_cell = 4", "particles_per_cell = 0");
  expect_error(text, {"bodies.0.particles_per_cell: 0 is out of range"});
}

TEST(SceneErrors, CylinderIn2D) {
  const std::string text = edit(example, "shape = \"sphere\"", "shape = \"cylinder\"");
  expect_error(text, {line_of(text, "cylinder"), "bodies.1.shape: \"cylinder\" is only available in 3-D"});
}

// drucker_prager's `cone`: a choice, whose default and allowed values depend on the dimension.
TEST(SceneMaterials, DruckerPragerCone) {
  const std::string sand2 = edit(example, "model = \"neo_hookean\"", "model = \"drucker_prager\"");
  // Defaults: plane_strain (index 0) in 2-D, triaxial_compression (index 1) in 3-D.
  EXPECT_EQ(parse(sand2).materials[0].get("cone"), 0.0);
  const std::string sand3 = edit(minimal_3d, "model = \"fixed_corotated\"", "model = \"drucker_prager\"");
  EXPECT_EQ(parse(sand3).materials[0].get("cone"), 1.0);
  const std::string ext2 = edit(sand2, "poisson_ratio = 0.3", "poisson_ratio = 0.3\ncone = \"triaxial_extension\"");
  EXPECT_EQ(parse(ext2).materials[0].get("cone"), 2.0);
  const std::string ins3 = edit(sand3, "model = \"drucker_prager\"", "model = \"drucker_prager\"\ncone = \"inscribed\"");
  EXPECT_EQ(parse(ins3).materials[0].get("cone"), 3.0);
  // Errors: an unknown value, a 3-D-only value in 2-D, a non-string.
  std::string text = edit(sand2, "poisson_ratio = 0.3", "poisson_ratio = 0.3\ncone = \"circumscribed\"");
  expect_error(text, {line_of(text, "cone ="), "materials.jelly.cone: \"circumscribed\" is not a valid cone",
                      "(allowed: plane_strain, triaxial_compression, triaxial_extension)"});
  text = edit(sand2, "poisson_ratio = 0.3", "poisson_ratio = 0.3\ncone = \"inscribed\"");
  expect_error(text, {line_of(text, "cone ="), "materials.jelly.cone: \"inscribed\" is only available in 3-D",
                      "(allowed in 2-D: plane_strain, triaxial_compression, triaxial_extension)"});
  text = edit(sand3, "model = \"drucker_prager\"", "model = \"drucker_prager\"\ncone = \"circumscribed\"");
  expect_error(text, {line_of(text, "cone ="), "materials.snow.cone",
                      "(allowed: plane_strain, triaxial_compression, triaxial_extension, inscribed)"});
  text = edit(sand2, "poisson_ratio = 0.3", "poisson_ratio = 0.3\ncone = 1");
  expect_error(text, {line_of(text, "cone ="), "materials.jelly.cone: 1 is an integer, expected a string"});
  // mu(I): off unless mu_s is given (+inf), mu_s and mu_2 in (0, 1).
  EXPECT_FALSE(std::isfinite(parse(sand2).materials[0].get("mu_s")));
  const std::string mui = edit(sand2, "poisson_ratio = 0.3", "poisson_ratio = 0.3\nmu_s = 0.38\nI0 = 0.3");
  EXPECT_EQ(parse(mui).materials[0].get("mu_s"), 0.38);
  EXPECT_EQ(parse(mui).materials[0].get("I0"), 0.3);
  text = edit(sand2, "poisson_ratio = 0.3", "poisson_ratio = 0.3\nmu_s = 1.2");
  expect_error(text, {line_of(text, "mu_s ="), "materials.jelly.mu_s: 1.2 is out of range", "0 < mu_s < 1"});
  // Another model has no cone.
  text = edit(example, "poisson_ratio = 0.3", "poisson_ratio = 0.3\ncone = \"plane_strain\"");
  expect_error(text, {line_of(text, "cone ="), "materials.jelly.cone: unknown key for model \"neo_hookean\""});
}

TEST(SceneErrors, WrongArrayLength) {
  std::string text = edit(example, "lower = [0.0, 0.0]", "lower = [0.0, 0.0, 0.0]");
  expect_error(text, {line_of(text, "lower = [0.0, 0.0, 0.0]"), "domain.lower: [0.0, 0.0, 0.0] has 3 elements, expected 2"});
  text = edit(example, "gravity = [0.0, -9.81]", "gravity = [-9.81]");
  expect_error(text, {line_of(text, "gravity"), "physics.gravity: [-9.81] has 1 elements, expected 2"});
  text = edit(example, "velocity = [1.0, 0.0]", "velocity = 1.0");
  expect_error(text, {line_of(text, "velocity"), "bodies.0.velocity: 1.0 is a float, expected an array of 2 numbers"});
}

TEST(SceneErrors, KeysOfAnotherModelOrShape) {
  std::string text = edit(example, "poisson_ratio = 0.3", "poisson_ratio = 0.3\nbulk_modulus = 1e6");
  expect_error(text, {line_of(text, "bulk_modulus = 1e6"), "materials.jelly.bulk_modulus: unknown key for model \"neo_hookean\"",
                      "(allowed: model, density, youngs_modulus, poisson_ratio)"});
  text = edit(example, "velocity = [1.0, 0.0]", "velocity = [1.0, 0.0]\nradius = 0.1");
  expect_error(text, {line_of(text, "radius = 0.1\n\n"), "bodies.0.radius: unknown key for shape \"box\""});
}

TEST(SceneErrors, MissingRequiredKeys) {
  std::string text = edit(example, "end = 0.5\n", "");
  expect_error(text, {line_of(text, "[time]"), "time.end: missing required key"});
  text = edit(example, "material = \"water\"\n", "");
  expect_error(text, {"bodies.1.material: missing required key"});
  text = edit(example, "radius = 0.1\n", "");
  expect_error(text, {"bodies.1.radius: missing required key"});
  expect_error("[time]\nend = 1\n", {"scene.toml: domain: missing required key"});
}

TEST(SceneErrors, BadChoices) {
  std::string text = edit(example, "boundary = \"sticky\"", "boundary = \"glue\"");
  expect_error(text, {line_of(text, "glue"), "domain.faces.y_lower.boundary: \"glue\" is not a valid boundary",
                      "(allowed: sticky, slip, separate, open)"});
  text = edit(example, "transfer = \"apic\"", "transfer = \"sph\"");
  expect_error(text, {line_of(text, "sph"), "physics.transfer: \"sph\"", "(allowed: mls, apic, pic, flip)"});
  text = edit(minimal_3d, "axis = \"x\"", "axis = \"w\"");
  expect_error(text, {line_of(text, "axis"), "bodies.0.axis: \"w\"", "(allowed: x, y, z)"});
  expect_error(example, {"domain.balance: \"even\"", "(allowed: particles, nodes)"}, {"domain.balance=\"even\""});
  expect_error(example, {"physics.kernel: \"linear\"", "(allowed: quadratic, cubic)"}, {"physics.kernel=\"linear\""});
}

TEST(SceneParse, BalanceDefaultsToParticles) {
  EXPECT_EQ(parse(example).domain.balance, firn::Balance::particles);
  EXPECT_EQ(parse(example, {"domain.balance=\"nodes\""}).domain.balance, firn::Balance::nodes);
  EXPECT_EQ(parse(example).domain.rebalance_interval, 50);
  EXPECT_EQ(parse(example, {"domain.rebalance_interval=0"}).domain.rebalance_interval, 0);
  EXPECT_EQ(parse(example, {"domain.rebalance_interval=200"}).domain.rebalance_interval, 200);
  expect_error(example, {"domain.rebalance_interval", "(allowed: "}, {"domain.rebalance_interval=-1"});
}

TEST(SceneErrors, ZFacesOnlyIn3D) {
  const std::string text = edit(example, "[domain.faces.y_lower]", "[domain.faces.z_lower]");
  expect_error(text, {"domain.faces.z_lower: unknown key in 2-D (allowed: x_lower, x_upper, y_lower, y_upper)"});
  EXPECT_NO_THROW(parse(minimal_3d + "[domain.faces.z_lower]\nboundary = \"sticky\"\n"));
}

TEST(SceneErrors, TimeRanges) {
  std::string text = edit(example, "dt_max = 1e-3", "dt = 1.0");
  expect_error(text, {line_of(text, "dt = 1.0"), "time.dt: 1.0 is larger than time.end = 0.5"});
  text = edit(example, "cfl = 0.4", "cfl = 1.5");
  expect_error(text, {line_of(text, "cfl"), "time.cfl: 1.5 is out of range (allowed: 0 < cfl <= 1)"});
  text = edit(example, "cfl = 0.4", "cfl = 0");
  expect_error(text, {"time.cfl: 0 is out of range"});
  text = edit(example, "end = 0.5", "end = -1");
  expect_error(text, {line_of(text, "end = -1"), "time.end: -1 is out of range"});
  text = edit(example, "end = 0.5", "end = nan");
  expect_error(text, {"time.end: nan is out of range"});
  text = edit(example, "end = 0.5", "end = inf");
  expect_error(text, {"time.end: inf is out of range"});
}

TEST(SceneErrors, OtherRanges) {
  expect_error(edit(example, "jitter = 0.5", "jitter = 1.0"), {"bodies.1.jitter: 1.0 is out of range (allowed: 0 <= jitter < 1)"});
  expect_error(edit(example, "seed = 42", "seed = -1"), {"bodies.1.seed: -1 is out of range"});
  expect_error(edit(example, "flip_blend = 0.9", "flip_blend = 1.1"), {"physics.flip_blend: 1.1 is out of range"});
  expect_error(edit(example, "sort_interval = 5", "sort_interval = -1"), {"physics.sort_interval: -1 is out of range"});
  expect_error(edit(example, "interval = 0.02", "interval = -0.02"), {"output.interval: -0.02 is out of range"});
  expect_error(edit(example, "diagnostics_interval = 3", "diagnostics_interval = 0"), {"output.diagnostics_interval: 0"});
  expect_error(edit(example, "progress_seconds = 2.5", "progress_seconds = 0"), {"output.progress_seconds: 0"});
  expect_error(edit(example, "friction = 0.0", "friction = -0.1"), {"domain.friction: -0.1 is out of range"});
  expect_error(edit(example, "dim = 2", "dim = 4"), {"domain.dim: 4 is out of range (allowed: 2 <= dim <= 3)"});
  expect_error(edit(example, "lower = [0.0, 0.0]", "lower = [0.0, inf]"), {"domain.lower: element 1 is inf"});
}

TEST(SceneErrors, NoMaterialsOrBodies) {
  std::string text = edit(minimal_3d, "[materials.snow]\nmodel = \"fixed_corotated\"", "[materials]");
  expect_error(text, {line_of(text, "[materials]"), "materials: no materials defined"});
  text = edit(minimal_3d, "[[bodies]]", "[bodies]");
  expect_error(text, {line_of(text, "[bodies]"), "bodies: {...} is a table, expected a non-empty array of tables"});
  text = edit(minimal_3d, "[[bodies]]\nmaterial = \"snow\"\nshape = \"cylinder\"\ncenter = [0.5, 0.5, 1.0]\nradius = 0.25\n"
                           "height = 1.0\naxis = \"x\"\n", "");
  text = "bodies = []\n" + text;
  expect_error(text, {"bodies: [] is an array, expected a non-empty array of tables"});
}

// --- --set overrides ------------------------------------------------------------------------

TEST(SceneOverrides, SetValuesArraysAndNewTables) {
  const firn::Scene s = parse(example, {"bodies.0.upper=[0.2, 0.4]", "time.end = 2", "output.grid=false",
                                        "domain.faces.x_upper.boundary=\"separate\"", "materials.water.gamma=3",
                                        "physics.transfer='flip'"});
  EXPECT_DOUBLE_EQ(s.bodies[0].upper[0], 0.2);
  EXPECT_DOUBLE_EQ(s.bodies[0].upper[1], 0.4);
  EXPECT_DOUBLE_EQ(s.time.end, 2.0);
  EXPECT_FALSE(s.output.grid);
  EXPECT_EQ(s.domain.faces[0][1].type, firn::WallType::separate);
  EXPECT_EQ(s.domain.faces[1][0].type, firn::WallType::sticky);  // the file's y_lower is kept
  EXPECT_DOUBLE_EQ(s.materials[1].get("gamma"), 3.0);
  EXPECT_EQ(s.physics.transfer, firn::Transfer::flip);
}

TEST(SceneOverrides, TextIsTheFinalDocument) {
  const firn::Scene s = parse(example, {"bodies.1.radius=0.05", "domain.lower.1=-0.5"});
  EXPECT_NE(s.text, example);
  const firn::Scene again = parse(s.text);  // what a run stores must reproduce the run
  EXPECT_DOUBLE_EQ(again.bodies[1].radius, 0.05);
  EXPECT_DOUBLE_EQ(again.domain.lower[1], -0.5);
  EXPECT_EQ(again.domain.cells[1], 100);
  EXPECT_EQ(again.materials[0].name, "jelly");
  EXPECT_EQ(again.domain.faces[1][0].type, firn::WallType::sticky);
}

TEST(SceneOverrides, ReplaceAWholeBody) {
  const firn::Scene s = parse(example, {"bodies.1={material=\"jelly\", shape=\"box\", lower=[0.5,0.1], upper=[0.6,0.2]}"});
  EXPECT_EQ(s.bodies[1].shape, firn::Shape::box);
  EXPECT_EQ(s.bodies[1].material, 0);
}

TEST(SceneOverrides, ErrorsNameTheOverride) {
  EXPECT_EQ(error_of(example, {"materials.jelly.poisson_ratio=0.6"}),
            "scene.toml: --set materials.jelly.poisson_ratio: 0.6 is out of range (allowed: -1 < poisson_ratio < 0.5)");
  expect_error(example, {"scene.toml: --set domain.foo: unknown key"}, {"domain.foo=1"});
  expect_error(example, {"scene.toml: --set bodies.0.upper: [0.2] has 1 elements, expected 2"}, {"bodies.0.upper=[0.2]"});
  expect_error(example, {"scene.toml: --set bodies.0.material: \"stone\" is not a defined material"},
               {"bodies.0.material=\"stone\""});
  // Caused by an override, reported at a key of the file: the override is named first.
  expect_error(example, {"scene.toml: --set domain.upper: bodies.1.center: body 1 (sphere) extends outside"},
               {"domain.upper=[1.0, 0.3]"});
  expect_error(edit(example, "dt_max = 1e-3", "dt = 1e-3"),
               {"scene.toml: --set time.end: time.dt: 0.001 is larger than time.end = 1e-04"}, {"time.end=1e-4"});
  expect_error(example, {"scene.toml: --set time.dt: 0.1 is larger than time.end = 0.01"}, {"time.dt=0.1", "time.end=0.01"});
  // Tables the override created are attributed to it as well.
  expect_error(example, {"scene.toml: --set domain.faces.w_lower.boundary: domain.faces.w_lower: unknown key"},
               {"domain.faces.w_lower.boundary=\"slip\""});
}

TEST(SceneOverrides, MalformedOverrides) {
  expect_error(example, {"scene.toml: --set time.end: expected KEY=VALUE"}, {"time.end"});
  expect_error(example, {"scene.toml: --set =1: empty KEY"}, {"=1"});
  expect_error(example, {"scene.toml: --set time..end: empty component"}, {"time..end=1"});
  expect_error(example, {"scene.toml: --set time.end: missing VALUE"}, {"time.end="});
  expect_error(example, {"scene.toml: --set time.end: cannot parse [1, as a TOML value"}, {"time.end=[1,"});
  expect_error(example, {"scene.toml: --set time.end: cannot parse sticky as a TOML value"}, {"time.end=sticky"});
  expect_error(example, {"must be a single TOML value"}, {"time.end=1\nfoo = 2"});
}

TEST(SceneOverrides, BadPaths) {
  expect_error(example, {"scene.toml: --set bodies.5.upper: index 5 is out of range (bodies has 2 entries)"},
               {"bodies.5.upper=[0.2,0.4]"});
  expect_error(example, {"scene.toml: --set bodies.x.upper: bodies is an array; \"x\" is not an index"},
               {"bodies.x.upper=[0.2,0.4]"});
  expect_error(example, {"scene.toml: --set domain.dim.x: domain.dim is an integer"}, {"domain.dim.x=1"});
  expect_error(example, {"scene.toml: --set colliders.0.radius: index 0 is out of range (colliders does not exist)"},
               {"colliders.0.radius=1"});
}

// --- geometry and the particle lattice ------------------------------------------------------

firn::Scene one_body(const std::string& body_keys) {
  return parse("[domain]\ndim = 2\nlower = [0, 0]\nupper = [1, 1]\ncell_size = 0.01\n[time]\nend = 1\n"
               "[materials.m]\nmodel = \"fluid\"\n[[bodies]]\nmaterial = \"m\"\n" + body_keys);
}

TEST(SceneLattice, LatticePerAxis) {
  EXPECT_EQ(firn::lattice_per_axis(1, 2), 1);
  EXPECT_EQ(firn::lattice_per_axis(4, 2), 2);
  EXPECT_EQ(firn::lattice_per_axis(27, 3), 3);
  EXPECT_EQ(firn::lattice_per_axis(64, 3), 4);
  EXPECT_DOUBLE_EQ(firn::lattice_coordinate(0.5, 0.1, 2, 1, 2), 0.5 + 2.75 * 0.1);
}

TEST(SceneLattice, BoxCountIsExact) {
  firn::Scene s = one_body("shape = \"box\"\nlower = [0.1, 0.1]\nupper = [0.3, 0.3]\nparticles_per_cell = 4\n");
  EXPECT_EQ(firn::count_body_particles(s, 0), 20u * 20u * 4u);
  s = one_body("shape = \"box\"\nlower = [0.1, 0.1]\nupper = [0.3, 0.3]\nparticles_per_cell = 1\n");
  EXPECT_EQ(firn::count_body_particles(s, 0), 400u);
  // A box not aligned with cells: lattice points (spacing 0.005) at 0.1025 + 0.005 i inside [0.101, 0.119].
  s = one_body("shape = \"box\"\nlower = [0.101, 0.5]\nupper = [0.119, 0.51]\n");
  EXPECT_EQ(firn::count_body_particles(s, 0), 4u * 2u);
}

TEST(SceneLattice, BoxCountAgreesWithBodyContains) {
  // The separable box count must equal testing every lattice point with body_contains.
  const firn::Scene s = one_body("shape = \"box\"\nlower = [0.1033, 0.2071]\nupper = [0.3111, 0.2555]\nparticles_per_cell = 9\n");
  std::size_t n = 0;
  for (int c0 = 0; c0 < 100; ++c0)
    for (int c1 = 0; c1 < 100; ++c1)
      for (int s0 = 0; s0 < 3; ++s0)
        for (int s1 = 0; s1 < 3; ++s1) {
          const double x[2] = {firn::lattice_coordinate(0, 0.01, c0, s0, 3), firn::lattice_coordinate(0, 0.01, c1, s1, 3)};
          n += firn::body_contains(s.bodies[0], 2, x);
        }
  EXPECT_EQ(firn::count_body_particles(s, 0), n);
  EXPECT_GT(n, 0u);
}

TEST(SceneLattice, DiskCountIsItsArea) {
  const firn::Scene s = one_body("shape = \"sphere\"\ncenter = [0.5, 0.5]\nradius = 0.1\n");
  const double expected = M_PI * 0.1 * 0.1 / (0.01 * 0.01) * 4;
  EXPECT_NEAR(static_cast<double>(firn::count_body_particles(s, 0)), expected, 0.02 * expected);
}

TEST(SceneLattice, SphereAndCylinderCountsAreTheirVolumes) {
  firn::Scene s = parse(minimal_3d);
  const double cyl = M_PI * 0.25 * 0.25 * 1.0 / std::pow(0.05, 3) * 8;
  EXPECT_NEAR(static_cast<double>(firn::count_body_particles(s, 0)), cyl, 0.03 * cyl);
  s = parse(edit(edit(minimal_3d, "shape = \"cylinder\"", "shape = \"sphere\""), "height = 1.0\naxis = \"x\"\n",
                 "particles_per_cell = 27\n"));
  const double ball = 4.0 / 3.0 * M_PI * std::pow(0.25, 3) / std::pow(0.05, 3) * 27;
  EXPECT_NEAR(static_cast<double>(firn::count_body_particles(s, 0)), ball, 0.03 * ball);
}

TEST(SceneLattice, BodyContains) {
  firn::BodySpec b;
  b.shape = firn::Shape::box;
  b.lower = {0, 0, 0};
  b.upper = {1, 2, 3};
  const double in[3] = {0.5, 1.5, 2.5}, out[3] = {0.5, 2.5, 2.5};
  EXPECT_TRUE(firn::body_contains(b, 3, in));
  EXPECT_FALSE(firn::body_contains(b, 3, out));
  b.shape = firn::Shape::sphere;
  b.center = {0, 0, 0};
  b.radius = 1;
  const double near[2] = {0.6, 0.6}, far[2] = {0.8, 0.8};
  EXPECT_TRUE(firn::body_contains(b, 2, near));
  EXPECT_FALSE(firn::body_contains(b, 2, far));
  b.shape = firn::Shape::cylinder;
  b.axis = 1;  // along y
  b.height = 4;
  const double on_axis[3] = {0.5, 1.9, 0.5}, past_end[3] = {0, 2.1, 0}, outside[3] = {0.8, 0, 0.8};
  EXPECT_TRUE(firn::body_contains(b, 3, on_axis));
  EXPECT_FALSE(firn::body_contains(b, 3, past_end));
  EXPECT_FALSE(firn::body_contains(b, 3, outside));
}

// --- [[colliders]] ---------------------------------------------------------------------------

const std::string colliders_2d = R"(
[[colliders]]
shape = "plane"
point = [0.0, 0.2]
normal = [0.5, 1.0]
boundary = "separate"
friction = 0.3

[[colliders]]
shape = "sphere"
center = [0.5, 0.4]
radius = 0.05
velocity = [0.1, -0.2]

[[colliders]]
shape = "box"
lower = [0.6, 0.0]
upper = [0.8, 0.1]
boundary = "sticky"
)";

TEST(SceneColliders, ParseAndDefaults) {
  EXPECT_TRUE(parse(example).colliders.empty());
  EXPECT_TRUE(parse("colliders = []\n" + example).colliders.empty());
  const firn::Scene s = parse(edit(example, "[output]", colliders_2d + "\n[output]"));
  ASSERT_EQ(s.colliders.size(), 3u);
  const auto& p = s.colliders[0];
  EXPECT_EQ(p.shape, firn::ColliderShape::plane);
  EXPECT_DOUBLE_EQ(p.point[1], 0.2);
  EXPECT_NEAR(p.normal[0], 0.5 / std::sqrt(1.25), 1e-15);  // normalised
  EXPECT_NEAR(p.normal[1], 1.0 / std::sqrt(1.25), 1e-15);
  EXPECT_EQ(p.type, firn::WallType::separate);
  EXPECT_DOUBLE_EQ(p.friction, 0.3);
  EXPECT_EQ(p.velocity, (std::array<double, 3>{0, 0, 0}));
  const auto& d = s.colliders[1];
  EXPECT_EQ(d.shape, firn::ColliderShape::sphere);
  EXPECT_DOUBLE_EQ(d.radius, 0.05);
  EXPECT_EQ(d.type, firn::WallType::slip);  // the default
  EXPECT_DOUBLE_EQ(d.friction, 0.0);
  EXPECT_DOUBLE_EQ(d.velocity[1], -0.2);
  const auto& b = s.colliders[2];
  EXPECT_EQ(b.shape, firn::ColliderShape::box);
  EXPECT_DOUBLE_EQ(b.upper[0], 0.8);
  EXPECT_EQ(b.type, firn::WallType::sticky);
  // 3-D: a cylinder.
  const firn::Scene s3 = parse(minimal_3d +
                               "[[colliders]]\nshape = \"cylinder\"\ncenter = [0.5, 0.5, 0.2]\nradius = 0.1\n"
                               "height = 0.3\naxis = \"y\"\n");
  ASSERT_EQ(s3.colliders.size(), 1u);
  EXPECT_EQ(s3.colliders[0].axis, 1);
  EXPECT_DOUBLE_EQ(s3.colliders[0].height, 0.3);
}

TEST(SceneErrors, BadColliders) {
  const std::string good = edit(example, "[output]", colliders_2d + "\n[output]");
  std::string text = edit(good, "normal = [0.5, 1.0]", "normal = [0.0, 0.0]");
  expect_error(text, {line_of(text, "normal = [0.0, 0.0]"), "colliders.0.normal: [0.0, 0.0] is not a usable normal",
                      "non-zero"});
  text = edit(good, "normal = [0.5, 1.0]", "normal = [0.5, 1.0, 0.0]");
  expect_error(text, {line_of(text, "normal = [0.5"), "colliders.0.normal", "has 3 elements, expected 2"});
  text = edit(good, "radius = 0.05", "radius = 0.0");
  expect_error(text, {line_of(text, "radius = 0.0"), "colliders.1.radius: 0.0 is out of range", "radius > 0"});
  text = edit(good, "upper = [0.8, 0.1]", "upper = [0.8, 0.0]");
  expect_error(text, {line_of(text, "upper = [0.8, 0.0]"), "colliders.2.upper", "not greater than lower", "axis y"});
  text = edit(good, "friction = 0.3", "friction = -0.1");
  expect_error(text, {line_of(text, "friction = -0.1"), "colliders.0.friction: -0.1 is out of range"});
  text = edit(good, "upper = [0.8, 0.1]\nboundary = \"sticky\"", "upper = [0.8, 0.1]\nboundary = \"glue\"");
  expect_error(text, {line_of(text, "glue"), "colliders.2.boundary", "allowed: sticky, slip, separate"});
  text = edit(good, "shape = \"sphere\"\ncenter = [0.5, 0.4]", "shape = \"cylinder\"\ncenter = [0.5, 0.4]");
  expect_error(text, {"colliders.1.shape: \"cylinder\" is only available in 3-D"});
  text = edit(good, "shape = \"plane\"", "shape = \"cone\"");
  expect_error(text, {line_of(text, "cone"), "colliders.0.shape", "allowed: plane, sphere, box, cylinder"});
  text = edit(good, "radius = 0.05", "radius = 0.05\nnormal = [0.0, 1.0]");
  expect_error(text, {line_of(text, "normal = [0.0, 1.0]"), "colliders.1.normal: unknown key for collider shape \"sphere\""});
  text = edit(good, "velocity = [0.1, -0.2]", "velocity = \"fast\"");
  expect_error(text, {line_of(text, "fast"), "colliders.1.velocity", "expected an array of 2 numbers"});
  text = edit(good, "point = [0.0, 0.2]\n", "");
  expect_error(text, {"colliders.0.point: missing required key"});
  expect_error("colliders = 3\n" + example, {"scene.toml:1:13: colliders: 3 is an integer, expected an array of tables"});
}

// --- the bad-input files used by the CLI test (tests/bad_input_cli.py) ----------------------

TEST(SceneBadInputFiles, EveryBadFileIsRejectedAndGoodParses) {
  namespace fs = std::filesystem;
  const fs::path dir = FIRN_BAD_INPUTS_DIR;
  EXPECT_NO_THROW(firn::load_scene((dir / "good.toml").string()));
  int bad = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.path().extension() != ".toml" || entry.path().filename() == "good.toml") continue;
    ++bad;
    try {
      firn::load_scene(entry.path().string());
      ADD_FAILURE() << entry.path() << " was accepted";
    } catch (const SceneError& e) {
      EXPECT_HAS(e.what(), entry.path().string());  // every message names the file
    }
  }
  EXPECT_GE(bad, 15);
}

}  // namespace

// --- plastic models -------------------------------------------------------------------------
const char* kPlastic = R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [1.0, 1.0]
cell_size = 0.1
[time]
end = 1
[materials.snow]
model = "snow"
[materials.sand]
model = "drucker_prager"
friction_angle = 35.0
cohesion = 50.0
[[bodies]]
material = "snow"
shape = "box"
lower = [0.1, 0.1]
upper = [0.4, 0.4]
)";

TEST(ScenePlastic, SnowDefaultsAreThePapers) {
  const firn::Scene s = parse(kPlastic);
  const auto& snow = s.materials[0];
  EXPECT_EQ(snow.model, std::string("snow"));
  EXPECT_EQ(snow.get("youngs_modulus"), 1.4e5);
  EXPECT_EQ(snow.get("poisson_ratio"), 0.2);
  EXPECT_EQ(snow.density, 400.0);
  EXPECT_EQ(snow.get("critical_compression"), 2.5e-2);
  EXPECT_EQ(snow.get("critical_stretch"), 7.5e-3);
  EXPECT_EQ(snow.get("hardening"), 10.0);
  EXPECT_TRUE(std::isinf(snow.get("max_hardening")));
  const auto& sand = s.materials[1];
  EXPECT_EQ(sand.model, std::string("drucker_prager"));
  EXPECT_EQ(sand.get("friction_angle"), 35.0);
  EXPECT_EQ(sand.get("cohesion"), 50.0);
  EXPECT_EQ(sand.get("youngs_modulus"), 1e5);
  EXPECT_FALSE(sand.get("volume_correction"));
  const firn::Scene v = parse(edit(kPlastic, "cohesion = 50.0", "cohesion = 50.0\nvolume_correction = true"));
  EXPECT_TRUE(v.materials[1].get("volume_correction"));
}

TEST(ScenePlastic, BadPlasticKeys) {
  expect_error(edit(kPlastic, "model = \"snow\"", "model = \"snow\"\nfriction_angle = 30.0"),
               {"materials.snow.friction_angle", "unknown key for model \"snow\""});
  expect_error(edit(kPlastic, "friction_angle = 35.0", "friction_angle = 95.0"),
               {"materials.sand.friction_angle", "95"});
  expect_error(edit(kPlastic, "model = \"snow\"", "model = \"snow\"\ncritical_compression = 1.5"),
               {"materials.snow.critical_compression"});
  expect_error(edit(kPlastic, "model = \"snow\"", "model = \"snow\"\nmax_hardening = 0.5"),
               {"materials.snow.max_hardening"});
  expect_error(edit(kPlastic, "cohesion = 50.0", "cohesion = -1.0"), {"materials.sand.cohesion"});
  expect_error(edit(kPlastic, "cohesion = 50.0", "volume_correction = 1"),
               {"materials.sand.volume_correction", "expected a boolean (allowed: true, false)"});
  expect_error(edit(kPlastic, "model = \"snow\"", "model = \"snow\"\nvolume_correction = true"),
               {"materials.snow.volume_correction", "unknown key for model \"snow\""});
}

// hencky (materials/hencky.hpp) is read like every model, from the keys its header declares.
TEST(SceneMaterials, HenckyReadsItsOwnKeys) {
  const firn::Scene s = parse(edit(kPlastic, "model = \"snow\"", "model = \"hencky\"\nyoungs_modulus = 2e6"));
  EXPECT_EQ(s.materials[0].model, std::string("hencky"));
  EXPECT_EQ(s.materials[0].get("youngs_modulus"), 2e6);
  EXPECT_EQ(s.materials[0].get("poisson_ratio"), 0.3);  // the default
  EXPECT_EQ(s.materials[0].density, 1000.0);
  expect_error(edit(kPlastic, "model = \"snow\"", "model = \"hencky\"\nfriction_angle = 30.0"),
               {"materials.snow.friction_angle", "unknown key for model \"hencky\"",
                "allowed: model, density, youngs_modulus, poisson_ratio"});
  expect_error(edit(kPlastic, "model = \"snow\"", "model = \"hencky\"\npoisson_ratio = 0.5"),
               {"materials.snow.poisson_ratio", "out of range"});
}

// time.integrator selects the grid update: "explicit" (the default) or "implicit".
TEST(SceneTime, IntegratorKey) {
  EXPECT_EQ(parse(kPlastic).time.integrator, firn::TimeIntegrator::explicit_euler);
  EXPECT_EQ(parse(edit(kPlastic, "end = 1", "end = 1\nintegrator = \"explicit\"")).time.integrator,
            firn::TimeIntegrator::explicit_euler);
  EXPECT_EQ(parse(edit(kPlastic, "end = 1", "end = 1\nintegrator = \"implicit\"")).time.integrator,
            firn::TimeIntegrator::implicit_euler);
  EXPECT_EQ(parse(kPlastic, {"time.integrator=\"implicit\""}).time.integrator, firn::TimeIntegrator::implicit_euler);
  const std::string text = edit(kPlastic, "end = 1", "end = 1\nintegrator = \"rk4\"");
  expect_error(text, {line_of(text, "rk4"), "time.integrator", "\"rk4\" is not a valid integrator (allowed: explicit, implicit)"});
}

// --- [implicit]: the implicit integrator's settings -----------------------------------------

// kPlastic with time.integrator = "implicit" and an [implicit] table holding `keys`.
std::string implicit_scene(const std::string& keys) {
  return edit(kPlastic, "end = 1", "end = 1\nintegrator = \"implicit\"") + "[implicit]\n" + keys;
}

TEST(SceneImplicit, Defaults) {
  for (const firn::Scene& s : {parse(kPlastic), parse(edit(kPlastic, "end = 1", "end = 1\nintegrator = \"implicit\"")),
                               parse(implicit_scene(""))}) {
    EXPECT_EQ(s.implicit.tolerance, 1e-6);
    EXPECT_EQ(s.implicit.max_newton, 40);
    EXPECT_EQ(s.implicit.max_retries, 5);
    EXPECT_EQ(s.implicit.preconditioner, firn::ImplicitPreconditioner::block_jacobi);
    EXPECT_EQ(s.implicit.lagged_solves, 2);
  }
  EXPECT_STREQ(firn::to_string(firn::TimeIntegrator::implicit_euler), "implicit");
  EXPECT_STREQ(firn::to_string(firn::ImplicitPreconditioner::block_jacobi), "block_jacobi");
  EXPECT_STREQ(firn::to_string(firn::ImplicitPreconditioner::mass), "mass");
}

TEST(SceneImplicit, ValuesRead) {
  const firn::Scene s =
      parse(implicit_scene("tolerance = 1e-9\nmax_newton = 7\nmax_retries = 0\npreconditioner = \"mass\"\n"
                           "lagged_solves = 3\n"));
  EXPECT_EQ(s.time.integrator, firn::TimeIntegrator::implicit_euler);
  EXPECT_EQ(s.implicit.tolerance, 1e-9);
  EXPECT_EQ(s.implicit.max_newton, 7);
  EXPECT_EQ(s.implicit.max_retries, 0);
  EXPECT_EQ(s.implicit.preconditioner, firn::ImplicitPreconditioner::mass);
  EXPECT_EQ(s.implicit.lagged_solves, 3);
  EXPECT_EQ(parse(implicit_scene("tolerance = 1\n")).implicit.tolerance, 1.0);  // an integer is a number
  EXPECT_EQ(parse(implicit_scene("preconditioner = \"block_jacobi\"\n")).implicit.preconditioner,
            firn::ImplicitPreconditioner::block_jacobi);
  // --set can choose the integrator and create the table.
  const firn::Scene o = parse(kPlastic, {"time.integrator=\"implicit\"", "implicit.max_newton=3",
                                         "implicit.preconditioner=\"mass\"", "implicit.tolerance=1.2345678901234567e-7"});
  EXPECT_EQ(o.implicit.max_newton, 3);
  EXPECT_EQ(o.implicit.preconditioner, firn::ImplicitPreconditioner::mass);
  EXPECT_EQ(o.implicit.tolerance, 1.2345678901234567e-7);
  EXPECT_EQ(o.implicit.max_retries, 5);
  // The stored text (Scene::text) reads back to the same settings.
  const firn::Scene again = parse(o.text);
  EXPECT_EQ(again.time.integrator, firn::TimeIntegrator::implicit_euler);
  EXPECT_EQ(again.implicit.max_newton, 3);
  EXPECT_EQ(again.implicit.preconditioner, firn::ImplicitPreconditioner::mass);
  EXPECT_EQ(again.implicit.tolerance, 1.2345678901234567e-7);
}

TEST(SceneImplicit, UnknownKeyNamesKeyLineAndAllowedKeys) {
  const std::string text = implicit_scene("tolerance = 1e-8\nmax_iterations = 5\n");
  EXPECT_EQ(error_of(text), line_of(text, "max_iterations") +
                                "1: implicit.max_iterations: unknown key (allowed: tolerance, max_newton, "
                                "max_retries, preconditioner, lagged_solves)");
  expect_error(kPlastic, {"scene.toml: --set implicit.ksp: unknown key (allowed: tolerance, max_newton"},
               {"time.integrator=\"implicit\"", "implicit.ksp=\"cg\""});
}

TEST(SceneImplicit, Ranges) {
  std::string text = implicit_scene("tolerance = 0.0\n");
  expect_error(text, {line_of(text, "tolerance"), "implicit.tolerance: 0.0 is out of range (allowed: tolerance > 0)"});
  text = implicit_scene("tolerance = -0.5\n");
  expect_error(text, {line_of(text, "tolerance"), "implicit.tolerance: -0.5 is out of range (allowed: tolerance > 0)"});
  expect_error(implicit_scene("tolerance = nan\n"), {"implicit.tolerance: nan is out of range"});
  expect_error(implicit_scene("tolerance = \"tight\"\n"), {"implicit.tolerance: \"tight\" is a string, expected a number"});
  text = implicit_scene("max_newton = 0\n");
  expect_error(text, {line_of(text, "max_newton"), "implicit.max_newton: 0 is out of range (allowed: max_newton >= 1)"});
  text = implicit_scene("max_newton = 2.5\n");
  expect_error(text, {line_of(text, "max_newton"), "implicit.max_newton: 2.5 is a float, expected an integer"});
  text = implicit_scene("max_retries = -1\n");
  expect_error(text, {line_of(text, "max_retries"), "implicit.max_retries: -1 is out of range (allowed: max_retries >= 0)"});
  expect_error(implicit_scene("max_retries = 4294967296\n"), {"implicit.max_retries: 4294967296"});
  text = implicit_scene("lagged_solves = 0\n");
  expect_error(text, {line_of(text, "lagged_solves"), "implicit.lagged_solves: 0 is out of range (allowed: lagged_solves >= 1)"});
}

TEST(SceneImplicit, BadPreconditioner) {
  std::string text = implicit_scene("preconditioner = \"ilu\"\n");
  expect_error(text, {line_of(text, "ilu"), "implicit.preconditioner: \"ilu\" is not a valid preconditioner",
                      "(allowed: block_jacobi, mass)"});
  text = implicit_scene("preconditioner = 1\n");
  expect_error(text, {line_of(text, "preconditioner"), "implicit.preconditioner: 1 is an integer, expected a string",
                      "(allowed: block_jacobi, mass)"});
}

// [implicit] (any key, or none) without time.integrator = "implicit" is an error, not silently ignored.
TEST(SceneImplicit, NeedsTheImplicitIntegrator) {
  const std::string needs = "implicit: the [implicit] table needs time.integrator = \"implicit\"";
  std::string text = kPlastic + std::string("[implicit]\ntolerance = 1e-8\n");
  EXPECT_EQ(error_of(text), line_of(text, "[implicit]") + "1: " + needs +
                                " (time.integrator is \"explicit\", the default)");
  text = edit(kPlastic, "end = 1", "end = 1\nintegrator = \"explicit\"") + "[implicit]\nmax_newton = 3\n";
  expect_error(text, {line_of(text, "[implicit]"), needs, "(time.integrator is \"explicit\")"});
  text = kPlastic + std::string("[implicit]\n");  // an empty table too
  expect_error(text, {line_of(text, "[implicit]"), needs});
  text = kPlastic + std::string("[implicit]\nbogus = 1\n");  // before the keys are checked
  expect_error(text, {line_of(text, "[implicit]"), needs});
  text = "implicit.tolerance = 1e-8\n" + std::string(kPlastic);  // a dotted key makes the table
  expect_error(text, {"scene.toml:1:", needs});
  expect_error(kPlastic, {"scene.toml: --set implicit.tolerance: " + needs}, {"implicit.tolerance=1e-8"});
  // An override of time.integrator is the likely culprit, so the message names it.
  expect_error(implicit_scene("tolerance = 1e-8\n"), {"scene.toml: --set time.integrator: " + needs},
               {"time.integrator=\"explicit\""});
  expect_error("implicit = 3\n" + std::string(kPlastic), {"scene.toml:1:12: implicit: 3 is an integer, expected a table"});
}

// --- Scene::text: the final document written back (toml_writer.hpp) -------------------------
// What a run stores as scene.toml when the command line changed the scene. Re-running it must
// repeat the run exactly: the same document (parse(write(doc)) == doc), and the materials in the
// same order (their indices are the particles' `material`).

namespace {

namespace fs = std::filesystem;

/// `text` parsed, with the overrides applied, as the scene parser does it.
toml::table document(const std::string& text, const std::string& file, const std::vector<std::string>& overrides) {
  toml::table doc = firn::parse_document(text, file);
  for (const auto& o : overrides) firn::apply_override(doc, o, file);
  return doc;
}

/// parse(write(doc)) == doc, and writing again gives the same text.
void expect_round_trip(const toml::table& doc, const std::string& file) {
  const std::string text = firn::write_toml(doc, file);
  toml::table again;
  try {
    again = firn::parse_document(text, file);
  } catch (const SceneError& e) {
    ADD_FAILURE() << file << ": the written text does not parse: " << e.what() << "\n" << text;
    return;
  }
  EXPECT_TRUE(again == doc) << file << ": the written text parses to another document:\n" << text;
  EXPECT_EQ(firn::write_toml(again, file), text) << file;
}

std::vector<std::string> names_of(const firn::Scene& s) {
  std::vector<std::string> names;
  for (const auto& m : s.materials) names.push_back(m.name);
  return names;
}

}  // namespace

TEST(SceneText, RepositoryScenesRoundTripWithOverrides) {
  const std::vector<std::vector<std::string>> override_sets = {
      {},
      {"time.end=0.5", "output.interval=0.125", "bodies.0.jitter=0.3"},
      {"domain.friction=0.1", "output.directory=\"a\\\\new \\\"q\\\"\\tö雪\"", "physics.sort_interval=7",
       "materials.aaa_new={model=\"fluid\", density=997.5}"},
  };
  int scenes = 0;
  for (const char* dir : {"inputs", "tests/scenes"}) {
    for (const auto& entry : fs::directory_iterator(fs::path(FIRN_REPO_DIR) / dir)) {
      if (entry.path().extension() != ".toml") continue;
      ++scenes;
      const std::string file = entry.path().string();
      std::ifstream in(file);
      const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      for (const auto& overrides : override_sets) {
        SCOPED_TRACE(file + " with " + std::to_string(overrides.size()) + " overrides");
        expect_round_trip(document(text, file, overrides), file);
        // The scene itself: the stored text, re-read without the overrides, is the same scene
        // (every key but [output] in physics_keys, the materials in the same order).
        const firn::Scene s = firn::parse_scene(text, file, overrides);
        const firn::Scene again = firn::parse_scene(s.text, file);
        EXPECT_EQ(again.physics_keys, s.physics_keys);
        EXPECT_EQ(names_of(again), names_of(s));
        EXPECT_EQ(again.output.directory, s.output.directory);
        EXPECT_EQ(again.text, s.text);
      }
    }
  }
  EXPECT_GE(scenes, 10);
}

TEST(SceneText, MaterialsKeepTheirIndicesOutOfAlphabeticalOrder) {
  std::string text = edit(example, "[materials.jelly]", "[materials.zinc]");
  text = edit(text, "[materials.water]", "[materials.apple]");
  text = edit(text, "material = \"jelly\"", "material = \"zinc\"");
  text = edit(text, "material = \"water\"", "material = \"apple\"");
  const firn::Scene s = parse(text, {"time.end=0.25"});
  ASSERT_EQ(names_of(s), (std::vector<std::string>{"zinc", "apple"}));
  const firn::Scene again = parse(s.text);
  EXPECT_EQ(names_of(again), names_of(s));
  EXPECT_EQ(again.bodies[0].material, 0);
  EXPECT_EQ(again.bodies[1].material, 1);
  EXPECT_EQ(again.physics_keys, s.physics_keys);
  // A material added by --set comes after the file's, and stays there.
  const firn::Scene added = parse(text, {"materials.beech={model=\"fluid\"}"});
  EXPECT_EQ(names_of(added), (std::vector<std::string>{"zinc", "apple", "beech"}));
  EXPECT_EQ(names_of(parse(added.text)), names_of(added));
}

TEST(SceneText, ValuesAreWrittenExactly) {
  const std::string text = R"(top = 1
"quoted key" = "a\"b\\c\td\ne\u0001f\u007Fg é 雪"
"" = "empty key"
"ö" = 'literal \ stays'
floats = [0.1, -0.0, 2.0, 1e300, 5e-324, 1e-5, 1e16, 123456789.125, 0.30000000000000004, inf, -inf]
ints = [0, -1, 9223372036854775807, -9223372036854775808, 0x1F]
flags = [true, false]
when = [1979-05-27, 07:32:00.25, 1979-05-27T07:32:00Z, 1979-05-27T00:32:00.5-07:00, 1979-05-27T07:32:00]
nested = [[1, 2], [], [[3.5]], ["x", {a = 1}]]
long = [1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5, 8.5, 9.5, 10.5, [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]]
point = { x = 1.0, y = { z = "deep" }, e = {} }
[empty]
[a.b.c]
d = 1
[[arr]]
name = "first"
[arr.sub]
k = 1
[[arr.inner]]
v = 1
[[arr.inner]]
v = 2
[[arr]]
name = "second"
[z]
"a.b" = 2
)";
  const toml::table doc = firn::parse_document(text, "values.toml");
  expect_round_trip(doc, "values.toml");
  const std::string out = firn::write_toml(doc, "values.toml");
  // Floats look like floats; integers like integers; keys quoted only when they must be.
  EXPECT_HAS(out, "floats = [\n  0.1,\n  -0.0,\n  2.0,\n  1e+300,\n");
  EXPECT_HAS(out, "  0.30000000000000004,\n  inf,\n  -inf,\n]");
  EXPECT_HAS(out, "ints = [0, -1, 9223372036854775807, -9223372036854775808, 31]");
  EXPECT_HAS(out, "\"quoted key\" = \"a\\\"b\\\\c\\td\\ne\\u0001f\\u007Fg é 雪\"");
  EXPECT_HAS(out, "\"\" = \"empty key\"");
  EXPECT_HAS(out, "\"ö\" = \"literal \\\\ stays\"");
  EXPECT_HAS(out, "when = [1979-05-27, 07:32:00.25, 1979-05-27T07:32:00Z, 1979-05-27T00:32:00.5-07:00, 1979-05-27T07:32:00]");
  EXPECT_HAS(out, "nested = [[1, 2], [], [[3.5]], [\"x\", { a = 1 }]]");
  EXPECT_HAS(out, "[point]\nx = 1.0\n\n[point.y]\nz = \"deep\"\n\n[point.e]\n");  // inline in the file
  EXPECT_HAS(out, "[empty]\n");
  EXPECT_HAS(out, "[[arr]]\nname = \"first\"\n\n[arr.sub]\nk = 1\n\n[[arr.inner]]\nv = 1\n\n[[arr.inner]]\nv = 2\n\n[[arr]]\nname = \"second\"\n");
  EXPECT_HAS(out, "[z]\n\"a.b\" = 2\n");
  // In file order, not toml++'s alphabetical order.
  EXPECT_LT(out.find("top = 1"), out.find("\"quoted key\""));
  EXPECT_LT(out.find("[empty]"), out.find("[z]"));
  // nan reads back as nan.
  const toml::table nan = firn::parse_document(firn::write_toml(firn::parse_document("x = nan\n", "n.toml"), "n.toml"), "n.toml");
  EXPECT_TRUE(std::isnan(nan["x"].value<double>().value_or(0.0)));
}

TEST(SceneText, RandomDoublesReadBackBitForBit) {
  std::uint64_t state = 0x9E3779B97F4A7C15ull;
  int checked = 0;
  for (int k = 0; k < 5000; ++k) {
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    double x;
    std::memcpy(&x, &state, sizeof x);
    if (!std::isfinite(x)) continue;
    toml::table doc;
    doc.insert("x", x);
    const toml::table again = firn::parse_document(firn::write_toml(doc, "r.toml"), "r.toml");
    const double y = again["x"].value<double>().value_or(std::nan(""));
    ASSERT_EQ(std::memcmp(&x, &y, sizeof x), 0) << firn::write_toml(doc, "r.toml");
    ++checked;
  }
  EXPECT_GT(checked, 4000);
}

TEST(SceneText, OutputDirectoryIsTakenLiterally) {
  for (const std::string dir : {"a\\new", "o\\tx", "a\"b", "with space", "tab\there", "ö/雪", "C:\\new"}) {
    const firn::Scene s = firn::parse_scene_with_output(example, "scene.toml", {"time.end=0.25"}, dir);
    EXPECT_EQ(s.output.directory, dir);
    const firn::Scene again = parse(s.text);
    EXPECT_EQ(again.output.directory, dir);
    EXPECT_EQ(again.physics_keys, s.physics_keys);
  }
  // No [output] in the file, and no overrides: the table is made, the rest is the file's.
  const std::string no_output = example.substr(0, example.find("[output]"));
  const firn::Scene s = firn::parse_scene_with_output(no_output, "scene.toml", {}, "x");
  EXPECT_EQ(parse(s.text).output.directory, "x");
  EXPECT_EQ(parse(s.text).output.interval, 0.01);
  try {
    firn::parse_scene_with_output(example, "scene.toml", {}, "");
    ADD_FAILURE() << "an empty --output was accepted";
  } catch (const SceneError& e) {
    EXPECT_HAS(e.what(), "--output: the directory is empty (allowed: a directory path)");
  }
  try {
    firn::parse_scene_with_output(example, "scene.toml", {}, "bad\xff");
    ADD_FAILURE() << "a --output that is not UTF-8 was accepted";
  } catch (const SceneError& e) {
    EXPECT_HAS(e.what(), "--output: the directory name is not valid UTF-8 (byte offset 3");
  }
}

// --- what text must pass before toml++ parses it (scene_input.hpp) ----------------------------
// Size, line length, UTF-8, control characters, nesting depth, and the invalid TOML on which
// toml++ 3.3.0 fails an assertion or reaches undefined behaviour; the same for --set overrides;
// and reading the scene file (not a regular file, too large). Inputs that crashed toml++ (a
// 50,000-part dotted key: a stack overflow) must be clean SceneErrors.

namespace {

/// "a.a.a...": a dotted key of n parts.
std::string dotted(int n, const std::string& part = "a") {
  std::string key = part;
  for (int k = 1; k < n; ++k) key += "." + part;
  return key;
}

bool accepted(const std::string& text) { return !firn::find_unsafe_text(text).has_value(); }

/// Each text's SceneError holds its part of the message.
void expect_errors(std::initializer_list<std::pair<std::string, std::string>> cases) {
  for (const auto& [text, part] : cases) EXPECT_HAS(error_of(text), part) << "for the text: " << text.substr(0, 200);
}

TEST(SceneLimits, ValidScenesPass) {
  EXPECT_NO_THROW(parse(example));
  // Strings and comments hold anything without counting: dots, brackets, quotes, '#'.
  EXPECT_TRUE(accepted("a = \"" + std::string(200, '[') + dotted(200) + "\" # " + std::string(100, '{') + "\n"));
  EXPECT_TRUE(accepted("a = '''" + dotted(100) + "\n[[[" + dotted(100) + "''' \n[b]\nc = 1\n"));
  EXPECT_TRUE(accepted("a = \"\"\"x\"\"\"\"\nb = \"\"\"\\\"\"\"\"\n[c]\n"));  // quotes next to the delimiter
  EXPECT_TRUE(accepted("\"" + dotted(100) + "\" = 1\n"));  // one quoted key
  // Numbers' decimal points are not key parts: a long array of floats passes.
  std::string floats = "a = [";
  for (int k = 0; k < 500; ++k) floats += "1.5, ";
  EXPECT_TRUE(accepted(floats + "2.5]\n"));
  // Exactly at the limits.
  EXPECT_TRUE(accepted(dotted(firn::max_nesting) + " = 1\n"));
  EXPECT_TRUE(accepted("[" + dotted(firn::max_nesting - 1) + "]\nb = 1\n"));
  EXPECT_TRUE(accepted("a = " + std::string(firn::max_nesting - 1, '[') + std::string(firn::max_nesting - 1, ']') + "\n"));
  EXPECT_TRUE(accepted("# " + std::string(firn::max_line_bytes - 2, 'x') + "\nb = 1\n"));
  // UTF-8 in strings, keys and comments.
  EXPECT_TRUE(accepted("\"ö雪\" = \"é 😀\" # ü\n"));
}

TEST(SceneLimits, DeepDottedKeysAndHeadersAreRefused) {
  // 50,000 parts crashed toml++ 3.3.0 with a stack overflow (SIGSEGV, no message): 100 KB on one
  // line, longer than a line may be. 30,000 parts fit a line, and are too deep.
  EXPECT_EQ(error_of(dotted(50000) + " = 1\n"), "scene.toml:1:1: line 1 is 100003 bytes long (allowed: at most 65536 bytes per line)");
  for (const std::string& text : {dotted(30000) + " = 1\n", "[" + dotted(30000) + "]\n", "[[" + dotted(30000) + "]]\n",
                                  example + "[domain.faces]\n" + dotted(30000) + " = 1\n"}) {
    const std::string msg = error_of(text);
    EXPECT_HAS(msg, "scene.toml:");
    EXPECT_HAS(msg, "keys, tables, arrays and inline tables nested at least 6");
    EXPECT_HAS(msg, " deep (allowed: at most 64 levels");
    EXPECT_LT(msg.size(), 400u);
  }
  expect_errors({
      {dotted(firn::max_nesting + 1) + " = 1\n", "scene.toml:1:"},
      {"[" + dotted(40) + "]\n" + dotted(30) + " = 1\n", "scene.toml:2:"},  // header + key
      {"a = " + std::string(100, '[') + std::string(100, ']') + "\n", "scene.toml:1:"},
      {"a = " + std::string(70, '{') + "\n", "nested"},
  });
  // Inline tables with dotted keys inside: their parts add up.
  std::string inl = "a = ";
  for (int k = 0; k < 10; ++k) inl += dotted(8) + " = {";
  EXPECT_HAS(error_of(inl + "\n"), "nested");
}

TEST(SceneLimits, SizeLineLengthAndUtf8) {
  const std::string big = example + "# " + std::string(1000, 'x') + "\n";
  std::string huge;
  while (huge.size() <= firn::max_scene_bytes) huge += big;
  EXPECT_HAS(error_of(huge), "scene.toml: the scene is " + std::to_string(huge.size()) +
                                 " bytes, too large (allowed: at most 4194304 bytes, 4 MiB)");
  const std::string line = std::to_string(std::count(example.begin(), example.end(), '\n') + 1);
  EXPECT_EQ(error_of(example + "# " + std::string(70000, 'x') + "\n"),
            "scene.toml:" + line + ":1: line " + line + " is 70002 bytes long (allowed: at most 65536 bytes per line)");
  EXPECT_EQ(error_of("a = 1\n# bad \xff byte\n"),
            "scene.toml:2:7: invalid UTF-8: byte 0xFF at byte offset 12 (allowed: UTF-8 text)");
  // Control characters (but tab and line ends): a NUL in a date-time failed an assertion in
  // toml++'s parse_time (found by the fuzzer).
  EXPECT_EQ(error_of("d = 1979-05-27T" + std::string(4, '\0') + "07:32:00Z\n"),
            "scene.toml:1:16: TOML syntax error: control character U+0000 (allowed: tab and line ends; in a string, "
            "an escape such as \\u0000)");
  expect_errors({
      {"a = 1 # \x7f\n", "scene.toml:1:9: TOML syntax error: control character U+007F"},
      {"a = \"\x1b[0m\"\n", "scene.toml:1:6: TOML syntax error: control character U+001B"},
      {"a = 1\f\n", "control character U+000C"},
  });
  EXPECT_TRUE(accepted("a\t=\t\"tab\there\"\r\nb = 2\r\n"));
  // Overlong forms, surrogates, beyond U+10FFFF, stray continuation and truncated sequences.
  for (const std::string bad : {"\xc0\xaf", "\xe0\x80\xaf", "\xed\xa0\x80", "\xf4\x90\x80\x80", "\x80", "\xe9", "\xf0\x9f\x98"}) {
    const std::string msg = error_of("a = \"" + bad + "\"\n");
    EXPECT_HAS(msg, "scene.toml:1:6: invalid UTF-8: byte 0x");
    EXPECT_HAS(msg, "at byte offset 5");
  }
}

// Invalid TOML on which toml++ 3.3.0's parser fails an assertion or reaches undefined behaviour
// (each found by the fuzzer or at the assertion's call site): refused first, with its place.
TEST(SceneLimits, InvalidTomlThatTomlppMishandles) {
  expect_errors({
      // `[(`: the assertion in parse_key (undefined behaviour where assertions are assumptions).
      {"[(", "scene.toml:1:2: TOML syntax error: expected a key in the table header, saw '(' "
             "(allowed: a bare key A-Za-z0-9_- or a quoted key)"},
      {"[[ =]]\n", "scene.toml:1:4: TOML syntax error: expected a key in the table header, saw '='"},
      {"a = 1\n  [\n", "scene.toml:2:4: TOML syntax error: expected a key in the table header, saw the end of the line"},
      {"[[[a]]]\n", "saw '['"},
      {"[ö]\n", "saw 'ö'"},
      {"[", "the table header has no key"},
      // '}' where an array expects a value: !is_value_terminator in parse_value (center = [}0.7, 0.25]).
      {"center = [}0.7, 0.25]\n", "scene.toml:1:11: TOML syntax error: expected a value or ']' in the array, saw '}'"},
      {"a = [1, }\n", "scene.toml:1:9:"},
      {"a = [[1], [\n  # comment\n  }]]\n", "scene.toml:3:3:"},
      {"a = {b = [ }\n", "scene.toml:1:12:"},
      // A date and 'T' without a time: parse_time assumes a digit (1980-05-27Tttt).
      {"d = 1980-05-27Tttt27:32:00\n", "scene.toml:1:16: TOML syntax error: expected the time after 'T' in a date-time, saw 't'"},
      {"d = [1980-05-27t:]\n", "scene.toml:1:17:"},
      {"d = 1980-05-27T", "saw the end of the text"},
      // A date, a blank and one digit: parse_value reads on past it (0200-05-02 0).
      {"d =0200-05-02 0\n", "scene.toml:1:15: TOML syntax error: expected a time after the date, saw '0' alone"},
      {"d = [1980-05-27 1]\n", "scene.toml:1:17:"},
      // Non-ASCII where toml++ asks whether it is whitespace: is_non_ascii_horizontal_whitespace
      // reaches an "unreachable" branch for most of U+00A1..U+0499 and more (r, U+01FF).
      {"r\xc7\xbf", "scene.toml:1:2: TOML syntax error: '\xc7\xbf' outside a string or comment (allowed there: ASCII only)"},
      {"a = 1 é\n", "scene.toml:1:7: TOML syntax error: 'é' outside a string or comment"},
      {"[a é]\n", "scene.toml:1:4: TOML syntax error: 'é'"},
      {"a = [1,\n é]\n", "scene.toml:2:2:"},
      // ... as it reads a number's or date's characters to a terminator, quotes included
      // (nd=0"nodes"erials.beech={model="fluidal\xef\xbb\xaf = -1.0]) ...
      {"nd=0\"nodes\"x={model=\"fluidal\xef\xbb\xaf = -1.0]\n", "scene.toml:1:29: TOML syntax error: '\xef\xbb\xaf'"},
      {"a = 0.'é'\n", "scene.toml:1:8:"},
      {"a = 1979-05-27 0\"é\"\n", "scene.toml:1:18:"},
      // ... and in a multi-line basic string, right after a backslash or a line-ending backslash.
      {R"(a = """\é""")", "scene.toml:1:9: TOML syntax error: 'é' after a backslash in a multi-line string"},
      {"a = \"\"\"x\\\n   \n  雪\"\"\"\n", "scene.toml:3:3: TOML syntax error: '雪' after a backslash"},
  });
  // Valid TOML around them passes: '[' in a value is an array; non-ASCII in strings and comments;
  // dates and times; a byte-order mark.
  for (const std::string& text :
       {std::string("a = [\n[1],\n]\n"), std::string("a = [{}, { b = [1, 2,], c = {} }, [],]\nd = { e = [] }\n"),
        std::string("d = [1980-05-27T07:32:00Z, 1980-05-27t07:32:00, 1980-05-27 07:32:00, 1980-05-27]\n"
                    "e = 1980-05-27 # 1\n"),
        std::string("a = [1,\"é\"]\nb = 1 # é\nc = 1979-05-27 # é\nd = -1.5e3 # \"é\"\n"),
        std::string("\xEF\xBB\xBF" R"(a = "é" # ö
b = '''雪
'''
c = """x\
  y é"""
d = "\u00e9"
"ö" = 1
)")})
    EXPECT_TRUE(accepted(text)) << text;
}

TEST(SceneLimits, OverridesAreCheckedToo) {
  // A long --set key crashed toml++ too.
  EXPECT_HAS(error_of(example, {dotted(50000) + "=1"}), "bytes long (allowed: at most 65536 bytes)");
  EXPECT_LT(error_of(example, {dotted(50000) + "=1"}).size(), 300u);  // the key is cut short in the message
  EXPECT_HAS(error_of(example, {dotted(20000) + "=1"}), "scene.toml: --set a.a.a.a");
  EXPECT_HAS(error_of(example, {dotted(20000) + "=1"}), "the key has 20000 parts (allowed: at most 64)");
  EXPECT_HAS(error_of(example, {"domain.x=" + std::string(70, '[') + std::string(70, ']')}),
             "scene.toml: --set domain.x: keys, tables, arrays and inline tables nested");
  // The key's parts count with the value's nesting.
  EXPECT_HAS(error_of(example, {dotted(40) + "=" + std::string(30, '[') + std::string(30, ']')}), "nested");
  EXPECT_EQ(error_of(example, {"time.end=\"\xff\""}),
            "scene.toml: --set time.end: invalid UTF-8: byte 0xFF at byte offset 10 of the override (allowed: UTF-8 text)");
  EXPECT_EQ(error_of(example, {"time.\xfe=1"}),
            "scene.toml: --set time.?: invalid UTF-8: byte 0xFE at byte offset 5 of the override (allowed: UTF-8 text)");
  EXPECT_HAS(error_of(example, {"time.end=" + std::string(70000, '1')}), "bytes long (allowed: at most 65536 bytes)");
}

// --- the scene file ----------------------------------------------------------------------------


struct TempDir {
  fs::path path;
  TempDir() {
    std::string templ = (fs::temp_directory_path() / "firn_scene_input_XXXXXX").string();
    path = mkdtemp(templ.data());
  }
  ~TempDir() { fs::remove_all(path); }
};

std::string load_error(const std::string& path) {
  try {
    firn::load_scene(path);
  } catch (const SceneError& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected a SceneError";
  return "";
}

TEST(SceneFile, NotARegularFile) {
  TempDir dir;
  EXPECT_EQ(load_error(dir.path.string()), dir.path.string() + ": is a directory, not a scene file (allowed: a regular file)");
  // A FIFO: refused at once, never opened for a read that would wait for a writer.
  const std::string fifo = (dir.path / "scene.toml").string();
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  auto result = std::async(std::launch::async, [&] { return load_error(fifo); });
  ASSERT_EQ(result.wait_for(std::chrono::seconds(10)), std::future_status::ready)
      << "load_scene blocked on a FIFO";  // (the test cannot recover from this: the thread stays)
  EXPECT_EQ(result.get(), fifo + ": is a FIFO (named pipe), not a scene file (allowed: a regular file)");
  EXPECT_EQ(load_error("/dev/null"), "/dev/null: is a character device, not a scene file (allowed: a regular file)");
  // A symbolic link to a scene is its scene.
  const fs::path real = dir.path / "real.toml";
  std::ofstream(real) << example;
  fs::create_symlink(real, dir.path / "link.toml");
  EXPECT_NO_THROW(firn::load_scene((dir.path / "link.toml").string()));
}

TEST(SceneFile, TooLarge) {
  TempDir dir;
  const fs::path big = dir.path / "big.toml";
  {
    std::ofstream out(big);
    out << example;
    const std::string comment = "# " + std::string(1000, 'x') + "\n";
    for (std::size_t n = example.size(); n <= firn::max_scene_bytes; n += comment.size()) out << comment;
  }
  EXPECT_HAS(load_error(big.string()), big.string() + ": the scene file is " + std::to_string(fs::file_size(big)) +
                                            " bytes, too large (allowed: at most 4194304 bytes, 4 MiB)");
}

}  // namespace
