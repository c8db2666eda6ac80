// Scene parsing and validation: a TOML file becomes the plain structs of scene.hpp.
//
// This file holds the entry points (parse_scene, parse_scene_with_output, load_scene), the small
// sections ([domain], [time], [implicit], [physics], [output]) and the enums' names. The TOML
// layer (typed getters whose errors name the file, line, key and allowed values; --set
// overrides) is toml_reader.hpp; what text must pass before it is parsed, and reading the file,
// scene_input.hpp; the text of the final document (Scene::text) toml_writer.hpp. Materials are
// read in scene_materials.cpp, bodies and colliders in scene_bodies.cpp.
#include "firn/scene.hpp"

#include "firn/scene_input.hpp"
#include "firn/toml_reader.hpp"
#include "firn/toml_writer.hpp"
#include "scene_sections.hpp"

#include <climits>
#include <cmath>
#include <cstdio>
#include <limits>

namespace firn {

const char* to_string(WallType w) {
  switch (w) {
    case WallType::sticky: return "sticky";
    case WallType::slip: return "slip";
    case WallType::separate: return "separate";
    case WallType::open: return "open";
  }
  return "?";
}

const char* to_string(Balance b) {
  switch (b) {
    case Balance::particles: return "particles";
    case Balance::nodes: return "nodes";
  }
  return "?";
}

const char* to_string(Transfer t) {
  switch (t) {
    case Transfer::mls: return "mls";
    case Transfer::apic: return "apic";
    case Transfer::pic: return "pic";
    case Transfer::flip: return "flip";
  }
  return "?";
}

const char* to_string(Spline s) {
  switch (s) {
    case Spline::quadratic: return "quadratic";
    case Spline::cubic: return "cubic";
  }
  return "?";
}

const char* to_string(TimeIntegrator i) {
  switch (i) {
    case TimeIntegrator::explicit_euler: return "explicit";
    case TimeIntegrator::implicit_euler: return "implicit";
  }
  return "?";
}

const char* to_string(ImplicitPreconditioner p) {
  switch (p) {
    case ImplicitPreconditioner::block_jacobi: return "block_jacobi";
    case ImplicitPreconditioner::mass: return "mass";
  }
  return "?";
}

const char* to_string(Shape s) {
  switch (s) {
    case Shape::box: return "box";
    case Shape::sphere: return "sphere";
    case Shape::cylinder: return "cylinder";
  }
  return "?";
}

const char* to_string(ColliderShape s) {
  switch (s) {
    case ColliderShape::plane: return "plane";
    case ColliderShape::sphere: return "sphere";
    case ColliderShape::box: return "box";
    case ColliderShape::cylinder: return "cylinder";
  }
  return "?";
}

namespace {

constexpr double inf = std::numeric_limits<double>::infinity();
using Names = std::vector<std::string>;

Names face_names(int dim) {
  Names names;
  for (int d = 0; d < dim; ++d) {
    names.push_back(axis_names[d] + "_lower");
    names.push_back(axis_names[d] + "_upper");
  }
  return names;
}

/// Cells per axis; each must be a whole number (within 1e-6 relative) and at least 2.
void read_cells(const TomlReader& c, DomainSpec& d) {
  const toml::node* culprit = c.blame({c.at("domain.cell_size"), c.at("domain.upper"), c.at("domain.lower")});
  const double h = d.cell_size;
  for (int a = 0; a < d.dim; ++a) {
    const double extent = d.upper[a] - d.lower[a];
    const double n = extent / h;
    const double whole = std::round(n);
    const std::string axis = "on axis " + axis_names[a] + ": (upper - lower) / cell_size = " +
                             format_number(extent) + " / " + format_number(h) + " = " +
                             format_approx(n) + (n == 1 ? " cell" : " cells");
    if (std::abs(n - whole) > 1e-6 * n)
      c.fail(culprit, "domain.cell_size",
             axis + ", not a whole number (allowed: cell_size dividing upper - lower on every axis)");
    if (whole < 2)
      c.fail(culprit, "domain.cell_size", axis + " (allowed: at least 2 cells per axis)");
    if (whole > INT_MAX - 16) c.fail(culprit, "domain.cell_size", axis + ", too many cells");
    d.cells[a] = static_cast<int>(whole);
    d.upper[a] = d.lower[a] + whole * h;  // snap, so the grid ends exactly at upper
  }
}

void read_faces(const TomlReader& c, const toml::table& domain, DomainSpec& d) {
  const WallType wall = c.choice(domain, "boundary", "domain",
                                 {WallType::sticky, WallType::slip, WallType::separate, WallType::open},
                                 std::optional<WallType>(WallType::slip));
  const double friction = c.number(domain, "friction", "domain", 0.0, non_negative());
  for (auto& axis : d.faces)
    for (auto& face : axis) face = {wall, friction};

  const toml::table* faces = c.table(domain, "faces", "domain", false);
  if (!faces) return;
  const Names names = face_names(d.dim);
  c.check_keys(*faces, "domain.faces", names, d.dim == 2 ? "unknown key in 2-D" : "unknown key");
  for (std::size_t i = 0; i < names.size(); ++i) {
    const toml::table* f = c.table(*faces, names[i], "domain.faces", false);
    if (!f) continue;
    const std::string p = "domain.faces." + names[i];
    c.check_keys(*f, p, {"boundary", "friction"});
    WallSpec& w = d.faces[i / 2][i % 2];
    w.type = c.choice(*f, "boundary", p,
                      {WallType::sticky, WallType::slip, WallType::separate, WallType::open},
                      std::optional<WallType>(wall));
    w.friction = c.number(*f, "friction", p, friction, non_negative());
  }
}

DomainSpec read_domain(const TomlReader& c, const toml::table& t) {
  const std::string p = "domain";
  c.check_keys(t, p, {"dim", "lower", "upper", "cell_size", "boundary", "friction", "faces", "balance",
                       "rebalance_interval", "max_memory"});
  DomainSpec d;
  d.dim = static_cast<int>(c.integer(t, "dim", p, std::nullopt, Range{2, 3}));
  d.lower = c.vector(t, "lower", p, d.dim, std::nullopt);
  d.upper = c.vector(t, "upper", p, d.dim, std::nullopt);
  for (int a = 0; a < d.dim; ++a)
    if (!(d.upper[a] > d.lower[a]))
      c.fail(c.blame({t.get("upper"), t.get("lower")}), "domain.upper",
             "upper " + format_number(d.upper[a]) + " is not greater than lower " +
                 format_number(d.lower[a]) + " on axis " + axis_names[a] +
                 " (allowed: upper > lower on every axis)");
  d.cell_size = c.number(t, "cell_size", p, std::nullopt, positive());
  read_cells(c, d);
  read_faces(c, t, d);
  d.balance = c.choice(t, "balance", p, {Balance::particles, Balance::nodes}, std::optional<Balance>(Balance::particles));
  d.rebalance_interval = c.small_integer(t, "rebalance_interval", p, 50, non_negative());
  d.max_memory = c.number(t, "max_memory", p, 0.0, non_negative());
  return d;
}

TimeSpec read_time(const TomlReader& c, const toml::table& t) {
  const std::string p = "time";
  c.check_keys(t, p, {"end", "cfl", "dt_max", "dt", "integrator", "max_wall_seconds"});
  TimeSpec s;
  s.end = c.number(t, "end", p, std::nullopt, positive());
  s.cfl = c.number(t, "cfl", p, 0.4, Range{0, 1, false, true});
  s.dt_max = c.number(t, "dt_max", p, 1e-3, positive());
  if (t.contains("dt")) {
    s.dt = c.number(t, "dt", p, std::nullopt, positive());
    if (*s.dt > s.end)
      c.fail(c.blame({t.get("dt"), t.get("end")}), "time.dt",
             show(*t.get("dt")) + " is larger than time.end = " + format_number(s.end) +
                 " (allowed: 0 < dt <= end)");
  }
  s.integrator = c.choice(t, "integrator", p,
                          {TimeIntegrator::explicit_euler, TimeIntegrator::implicit_euler},
                          std::optional<TimeIntegrator>(TimeIntegrator::explicit_euler));
  s.max_wall_seconds = c.number(t, "max_wall_seconds", p, 0.0, non_negative());
  return s;
}

/// [implicit] (optional): only with time.integrator = "implicit"; absent keys keep ImplicitSpec's
/// defaults.
ImplicitSpec read_implicit(const TomlReader& c, const toml::table* t, const TimeSpec& time) {
  const std::string p = "implicit";
  ImplicitSpec s;
  if (!t) return s;
  if (time.integrator != TimeIntegrator::implicit_euler) {
    const toml::node* integrator = c.at("time.integrator");
    c.fail(c.blame({c.at(p), integrator}), p,
           "the [implicit] table needs time.integrator = \"implicit\" (time.integrator is \"" +
               std::string(to_string(time.integrator)) + "\"" + (integrator ? "" : ", the default") + ")");
  }
  c.check_keys(*t, p, {"tolerance", "max_newton", "max_retries", "preconditioner", "lagged_solves"});
  s.tolerance = c.number(*t, "tolerance", p, s.tolerance, positive());
  s.max_newton = c.small_integer(*t, "max_newton", p, s.max_newton, Range{1, inf});
  s.max_retries = c.small_integer(*t, "max_retries", p, s.max_retries, non_negative());
  s.lagged_solves = c.small_integer(*t, "lagged_solves", p, s.lagged_solves, Range{1, inf});
  s.preconditioner = c.choice(*t, "preconditioner", p,
                              {ImplicitPreconditioner::block_jacobi, ImplicitPreconditioner::mass},
                              std::optional<ImplicitPreconditioner>(s.preconditioner));
  return s;
}

PhysicsSpec read_physics(const TomlReader& c, const toml::table& t, int dim) {
  const std::string p = "physics";
  c.check_keys(t, p, {"gravity", "transfer", "kernel", "flip_blend", "sort_interval", "damping"});
  PhysicsSpec s;
  s.gravity = c.vector(t, "gravity", p, dim, std::array<double, 3>{0, 0, 0});
  s.transfer = c.choice(t, "transfer", p, {Transfer::mls, Transfer::apic, Transfer::pic, Transfer::flip},
                        std::optional<Transfer>(Transfer::mls));
  s.kernel = c.choice(t, "kernel", p, {Spline::quadratic, Spline::cubic}, std::optional<Spline>(Spline::quadratic));
  s.flip_blend = c.number(t, "flip_blend", p, 0.95, Range{0, 1});
  s.sort_interval = c.small_integer(t, "sort_interval", p, 10, non_negative());
  s.damping = c.number(t, "damping", p, 0.0, non_negative());
  return s;
}

OutputSpec read_output(const TomlReader& c, const toml::table& t) {
  const std::string p = "output";
  c.check_keys(t, p,
               {"directory", "interval", "grid", "diagnostics_interval", "progress_seconds", "enabled",
                "checkpoint_interval", "checkpoint_wall_interval", "checkpoints_kept", "max_frames"});
  OutputSpec o;
  o.directory = c.string(t, "directory", p, std::string("out"));
  if (o.directory.empty()) c.fail(t.get("directory"), "output.directory", "\"\" is empty (allowed: a directory path)");
  o.interval = c.number(t, "interval", p, 0.01, non_negative());
  o.grid = c.boolean(t, "grid", p, false);
  o.enabled = c.boolean(t, "enabled", p, true);
  o.diagnostics_interval = c.small_integer(t, "diagnostics_interval", p, 1, Range{1, inf});
  o.progress_seconds = c.number(t, "progress_seconds", p, 5.0, positive());
  o.checkpoint_interval = c.number(t, "checkpoint_interval", p, o.checkpoint_interval, non_negative());
  o.checkpoint_wall_interval = c.number(t, "checkpoint_wall_interval", p, o.checkpoint_wall_interval, non_negative());
  o.checkpoints_kept = c.small_integer(t, "checkpoints_kept", p, o.checkpoints_kept, Range{1, inf});
  o.max_frames = c.small_integer(t, "max_frames", p, o.max_frames, Range{1, inf});
  return o;
}

/// Scene::physics_keys' lines for `node` at `path` (tables in key order, arrays by index),
/// numbers exact (%.17g), skipping what a restart may change.
void physics_key_lines(const toml::node& node, const std::string& path, std::string& out) {
  if (path == "output" || path == "time.end" || path == "time.max_wall_seconds" || path == "domain.max_memory") return;
  if (const toml::table* t = node.as_table()) {
    for (const auto& [key, value] : *t) physics_key_lines(value, join(path, key.str()), out);
  } else if (const toml::array* a = node.as_array()) {
    if (a->empty()) out += path + " = []\n";
    for (std::size_t i = 0; i < a->size(); ++i) physics_key_lines(*a->get(i), join(path, std::to_string(i)), out);
  } else if (node.is_number()) {
    char text[40];
    std::snprintf(text, sizeof text, "%.17g", node.value<double>().value_or(0.0));
    out += path + " = " + text + "\n";
  } else if (const auto* str = node.as_string()) {
    out += path + " = \"" + str->get() + "\"\n";
  } else {
    out += path + " = " + show(node) + "\n";
  }
}

/// parse_scene and parse_scene_with_output: the overrides, then the literal output directory
/// (if any), then the document is read.
Scene parse(const std::string& text, const std::string& file, const std::vector<std::string>& overrides,
            const std::string* output_directory) {
  toml::table doc = parse_document(text, file);
  for (const std::string& o : overrides) apply_override(doc, o, file);
  if (output_directory) {
    // A string value as it is, never parsed: its characters are the directory's name. (An
    // [output] that is not a table is left for read_output to refuse.)
    if (!doc.contains("output")) doc.insert("output", toml::table{});
    if (toml::table* output = doc.get_as<toml::table>("output"))
      output->insert_or_assign("directory", *output_directory);
  }

  Scene s;
  s.file = file;
  // What ran: the file itself, comments included; or, when the command line changed it, the
  // final document (materials in their index order, so a re-run repeats this run exactly).
  s.text = overrides.empty() && !output_directory ? text : write_toml(doc, file);

  const TomlReader c(file, doc);
  const toml::table empty;
  c.check_keys(doc, "", {"domain", "time", "implicit", "physics", "materials", "bodies", "colliders", "output"});
  s.domain = read_domain(c, *c.table(doc, "domain", "", true));
  s.time = read_time(c, *c.table(doc, "time", "", true));
  s.implicit = read_implicit(c, c.table(doc, "implicit", "", false), s.time);
  const toml::table* physics = c.table(doc, "physics", "", false);
  s.physics = read_physics(c, physics ? *physics : empty, s.domain.dim);
  s.materials = read_materials(c, file, s.domain.dim);
  s.bodies = read_bodies(c, s);
  s.colliders = read_colliders(c, s.domain.dim);
  const toml::table* output = c.table(doc, "output", "", false);
  s.output = read_output(c, output ? *output : empty);
  physics_key_lines(doc, "", s.physics_keys);
  s.physics_keys += "materials (in index order) =";
  for (const MaterialSpec& m : s.materials) s.physics_keys += " " + m.name;
  s.physics_keys += "\n";
  return s;
}

}  // namespace

Scene parse_scene(const std::string& text, const std::string& file, const std::vector<std::string>& overrides) {
  return parse(text, file, overrides, nullptr);
}

Scene parse_scene_with_output(const std::string& text, const std::string& file,
                              const std::vector<std::string>& overrides, const std::string& output_directory) {
  if (output_directory.empty())
    throw SceneError("--output: the directory is empty (allowed: a directory path)");
  if (const auto at = invalid_utf8_at(output_directory))
    throw SceneError("--output: the directory name is not valid UTF-8 (byte offset " + std::to_string(*at) +
                     "; allowed: a UTF-8 name, which scene.toml can record)");
  return parse(text, file, overrides, &output_directory);
}

Scene load_scene(const std::string& path, const std::vector<std::string>& overrides) {
  return parse_scene(read_scene_file(path), path, overrides);
}

}  // namespace firn
