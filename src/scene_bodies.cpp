// The [[bodies]] and [[colliders]] arrays of a scene: each shape's geometry keys, a body's
// particle lattice settings, and the checks that a body lies inside the domain and holds
// particles.
#include "scene_sections.hpp"

#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>

namespace firn {

namespace {

constexpr double inf = std::numeric_limits<double>::infinity();
using Names = std::vector<std::string>;

/// The shape and its geometry keys; the keys of other shapes are errors.
void read_geometry(const TomlReader& c, const toml::table& t, const std::string& p, int dim, BodySpec& b) {
  b.shape = c.choice(t, "shape", p, {Shape::box, Shape::sphere, Shape::cylinder}, std::optional<Shape>());
  if (b.shape == Shape::cylinder && dim == 2)
    c.fail(t.get("shape"), join(p, "shape"),
           "\"cylinder\" is only available in 3-D (allowed in 2-D: box, sphere)");

  Names keys = {"material", "shape", "particles_per_cell", "velocity", "jitter", "seed"};
  const Names shape_keys = b.shape == Shape::box      ? Names{"lower", "upper"}
                           : b.shape == Shape::sphere ? Names{"center", "radius"}
                                                      : Names{"center", "radius", "axis", "height"};
  keys.insert(keys.end(), shape_keys.begin(), shape_keys.end());
  c.check_keys(t, p, keys, std::string("unknown key for shape \"") + to_string(b.shape) + "\"");

  if (b.shape == Shape::box) {
    b.lower = c.vector(t, "lower", p, dim, std::nullopt);
    b.upper = c.vector(t, "upper", p, dim, std::nullopt);
    for (int a = 0; a < dim; ++a)
      if (!(b.upper[a] > b.lower[a]))
        c.fail(c.blame({t.get("upper"), t.get("lower")}), join(p, "upper"),
               "upper " + format_number(b.upper[a]) + " is not greater than lower " +
                   format_number(b.lower[a]) + " on axis " + axis_names[a] +
                   " (allowed: upper > lower on every axis)");
    return;
  }
  b.center = c.vector(t, "center", p, dim, std::nullopt);
  b.radius = c.number(t, "radius", p, std::nullopt, positive());
  if (b.shape == Shape::cylinder) {
    b.axis = static_cast<int>(c.one_of(t, "axis", p, axis_names, std::size_t{2}));
    b.height = c.number(t, "height", p, std::nullopt, positive());
  }
}

void read_lattice(const TomlReader& c, const toml::table& t, const std::string& p, int dim, BodySpec& b) {
  b.particles_per_cell = c.small_integer(t, "particles_per_cell", p, dim == 2 ? 4 : 8, Range{1, inf});
  const std::int64_t k = lattice_per_axis(b.particles_per_cell, dim);
  if (static_cast<std::int64_t>(std::pow(k, dim) + 0.5) != b.particles_per_cell)
    c.fail(t.get("particles_per_cell"), join(p, "particles_per_cell"),
           std::to_string(b.particles_per_cell) + " is not k^" + std::to_string(dim) +
               " for an integer k (allowed: " + (dim == 2 ? "1, 4, 9, 16, 25, ..." : "1, 8, 27, 64, ...") +
               ")");
  b.velocity = c.vector(t, "velocity", p, dim, std::array<double, 3>{0, 0, 0});
  b.jitter = c.number(t, "jitter", p, 0.0, Range{0, 1, true, false});
  b.seed = static_cast<std::uint64_t>(c.integer(t, "seed", p, 1, non_negative()));
}

/// The body's bounding box must lie inside the domain (a tolerance absorbs the snapping of upper).
void check_inside_domain(const TomlReader& c, const toml::table& t, const std::string& p, int index,
                         const BodySpec& b, const DomainSpec& d) {
  std::array<double, 3> lo, hi;
  body_bounding_box(b, d.dim, lo, hi);
  for (int a = 0; a < d.dim; ++a) {
    const double tol = 1e-9 * (d.upper[a] - d.lower[a]);
    const bool below = lo[a] < d.lower[a] - tol, above = hi[a] > d.upper[a] + tol;
    if (!below && !above) continue;
    const char* key = b.shape != Shape::box ? "center" : below ? "lower" : "upper";
    c.fail(c.blame({t.get(key), c.at(below ? "domain.lower" : "domain.upper")}), join(p, key),
           "body " + std::to_string(index) + " (" + to_string(b.shape) +
               ") extends outside the domain on axis " + axis_names[a] + ": it spans [" +
               format_number(lo[a]) + ", " + format_number(hi[a]) + "], the domain [" +
               format_number(d.lower[a]) + ", " + format_number(d.upper[a]) +
               "] (allowed: the body inside the domain)");
  }
}

BodySpec read_body(const TomlReader& c, const toml::table& t, int index, const Scene& s) {
  const std::string p = "bodies." + std::to_string(index);
  const int dim = s.domain.dim;
  BodySpec b;
  read_geometry(c, t, p, dim, b);
  b.material = material_index(c, t, p, s.materials);
  read_lattice(c, t, p, dim, b);
  check_inside_domain(c, t, p, index, b, s.domain);
  if (!body_has_particles(s.domain, b)) {
    const int k = lattice_per_axis(b.particles_per_cell, dim);
    c.fail(c.blame({&t, t.get("radius"), t.get("upper"), t.get("height"), c.at("domain.cell_size"),
                    t.get("particles_per_cell")}),
           p,
           "body " + std::to_string(index) +
               " has no particles: it is smaller than the lattice spacing (cell_size / k = " +
               format_number(s.domain.cell_size / k) +
               ") or falls between lattice points (allowed: a body containing at least one "
               "lattice point; enlarge it, or raise particles_per_cell or lower cell_size)");
  }
  return b;
}

ColliderSpec read_collider(const TomlReader& c, const toml::table& t, int index, int dim) {
  const std::string p = "colliders." + std::to_string(index);
  ColliderSpec k;
  k.shape = c.choice(t, "shape", p,
                     {ColliderShape::plane, ColliderShape::sphere, ColliderShape::box, ColliderShape::cylinder},
                     std::optional<ColliderShape>());
  if (k.shape == ColliderShape::cylinder && dim == 2)
    c.fail(t.get("shape"), join(p, "shape"),
           "\"cylinder\" is only available in 3-D (allowed in 2-D: plane, sphere, box)");
  Names keys = {"shape", "boundary", "friction", "velocity"};
  const Names shape_keys = k.shape == ColliderShape::plane    ? Names{"point", "normal"}
                           : k.shape == ColliderShape::sphere ? Names{"center", "radius"}
                           : k.shape == ColliderShape::box    ? Names{"lower", "upper"}
                                                              : Names{"center", "radius", "axis", "height"};
  keys.insert(keys.end(), shape_keys.begin(), shape_keys.end());
  c.check_keys(t, p, keys, std::string("unknown key for collider shape \"") + to_string(k.shape) + "\"");

  switch (k.shape) {
    case ColliderShape::plane: {
      k.point = c.vector(t, "point", p, dim, std::nullopt);
      k.normal = c.vector(t, "normal", p, dim, std::nullopt);
      double norm2 = 0;
      for (int a = 0; a < dim; ++a) norm2 += k.normal[a] * k.normal[a];
      const double norm = std::sqrt(norm2);
      if (!(norm > 0) || !std::isfinite(norm))
        c.fail(t.get("normal"), join(p, "normal"),
               show(*t.get("normal")) + " is not a usable normal (allowed: a non-zero vector; Firn normalises it)");
      for (int a = 0; a < dim; ++a) k.normal[a] /= norm;
      break;
    }
    case ColliderShape::box:
      k.lower = c.vector(t, "lower", p, dim, std::nullopt);
      k.upper = c.vector(t, "upper", p, dim, std::nullopt);
      for (int a = 0; a < dim; ++a)
        if (!(k.upper[a] > k.lower[a]))
          c.fail(c.blame({t.get("upper"), t.get("lower")}), join(p, "upper"),
                 "upper " + format_number(k.upper[a]) + " is not greater than lower " +
                     format_number(k.lower[a]) + " on axis " + axis_names[a] +
                     " (allowed: upper > lower on every axis)");
      break;
    case ColliderShape::sphere:
    case ColliderShape::cylinder:
      k.center = c.vector(t, "center", p, dim, std::nullopt);
      k.radius = c.number(t, "radius", p, std::nullopt, positive());
      if (k.shape == ColliderShape::cylinder) {
        k.axis = static_cast<int>(c.one_of(t, "axis", p, axis_names, std::size_t{2}));
        k.height = c.number(t, "height", p, std::nullopt, positive());
      }
      break;
  }
  k.type = c.choice(t, "boundary", p, {WallType::sticky, WallType::slip, WallType::separate},
                    std::optional<WallType>(WallType::slip));
  k.friction = c.number(t, "friction", p, 0.0, non_negative());
  k.velocity = c.vector(t, "velocity", p, dim, std::array<double, 3>{0, 0, 0});
  return k;
}

}  // namespace

std::vector<BodySpec> read_bodies(const TomlReader& c, const Scene& s) {
  const toml::node* n = c.lookup(c.root(), "bodies", "", true);
  const toml::array* bodies = n->as_array();
  if (!bodies || bodies->empty() || !bodies->is_array_of_tables())
    c.fail(n, "bodies",
           show(*n) + " is " + kind(*n) +
               ", expected a non-empty array of tables (allowed: one [[bodies]] table per body)");
  std::vector<BodySpec> out;
  for (std::size_t i = 0; i < bodies->size(); ++i)
    out.push_back(read_body(c, *bodies->get(i)->as_table(), static_cast<int>(i), s));
  return out;
}

/// The optional [[colliders]] array.
std::vector<ColliderSpec> read_colliders(const TomlReader& c, int dim) {
  const toml::node* n = c.lookup(c.root(), "colliders", "", false);
  if (!n) return {};
  const toml::array* arr = n->as_array();
  if (!arr || (!arr->empty() && !arr->is_array_of_tables()))
    c.fail(n, "colliders",
           show(*n) + " is " + kind(*n) +
               ", expected an array of tables (allowed: one [[colliders]] table per collider)");
  std::vector<ColliderSpec> out;
  for (std::size_t i = 0; i < arr->size(); ++i)
    out.push_back(read_collider(c, *arr->get(i)->as_table(), static_cast<int>(i), dim));
  return out;
}

}  // namespace firn
