// Scene parsing and validation: a TOML file (toml++) becomes the plain structs of scene.hpp.
//
// Every value is read through one small set of typed getters (number, integer, choice, vector,
// ...) that know the key's dotted path, so every error can name the file, the line, the key, the
// value found and what is allowed, without repeating that logic per key.
//
// --set overrides are applied to the parsed document before validation. Their values are parsed
// by toml++ with the source path "--set KEY"; that source travels with the nodes, so any later
// error about such a node names the override instead of a line of the file.
#include "firn/scene.hpp"

#include <toml++/toml.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <sstream>
#include <string_view>
#include <utility>

namespace firn {

const char* to_string(WallType w) {
  switch (w) {
    case WallType::sticky: return "sticky";
    case WallType::slip: return "slip";
    case WallType::separate: return "separate";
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

const char* to_string(MaterialModel m) {
  switch (m) {
    case MaterialModel::neo_hookean: return "neo_hookean";
    case MaterialModel::fixed_corotated: return "fixed_corotated";
    case MaterialModel::fluid: return "fluid";
    case MaterialModel::snow: return "snow";
    case MaterialModel::drucker_prager: return "drucker_prager";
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

// ---------------------------------------------------------------------------------------------
// Geometry and the particle lattice (see the comment in scene.hpp)
// ---------------------------------------------------------------------------------------------

int lattice_per_axis(int particles_per_cell, int dim) {
  return static_cast<int>(std::lround(std::pow(static_cast<double>(particles_per_cell), 1.0 / dim)));
}

bool body_contains(const BodySpec& b, int dim, const double* x) {
  switch (b.shape) {
    case Shape::box:
      for (int d = 0; d < dim; ++d)
        if (!(b.lower[d] <= x[d] && x[d] <= b.upper[d])) return false;
      return true;
    case Shape::sphere: {
      double r2 = 0;
      for (int d = 0; d < dim; ++d) r2 += (x[d] - b.center[d]) * (x[d] - b.center[d]);
      return r2 <= b.radius * b.radius;
    }
    case Shape::cylinder: {
      if (dim != 3) return false;  // the parser rejects cylinders in 2-D
      double r2 = 0;
      for (int d = 0; d < 3; ++d)
        if (d != b.axis) r2 += (x[d] - b.center[d]) * (x[d] - b.center[d]);
      return r2 <= b.radius * b.radius && std::abs(x[b.axis] - b.center[b.axis]) <= 0.5 * b.height;
    }
  }
  return false;
}

void body_bounding_box(const BodySpec& b, int dim, std::array<double, 3>& lo,
                       std::array<double, 3>& hi) {
  lo = {0, 0, 0};
  hi = {0, 0, 0};
  for (int d = 0; d < dim; ++d) {
    switch (b.shape) {
      case Shape::box:
        lo[d] = b.lower[d];
        hi[d] = b.upper[d];
        break;
      case Shape::sphere:
        lo[d] = b.center[d] - b.radius;
        hi[d] = b.center[d] + b.radius;
        break;
      case Shape::cylinder: {
        const double half = d == b.axis ? 0.5 * b.height : b.radius;
        lo[d] = b.center[d] - half;
        hi[d] = b.center[d] + half;
        break;
      }
    }
  }
}

void body_cell_range(const DomainSpec& domain, const BodySpec& b, std::array<std::int64_t, 3>& first,
                     std::array<std::int64_t, 3>& last) {
  std::array<double, 3> lo, hi;
  body_bounding_box(b, domain.dim, lo, hi);
  first = {0, 0, 0};
  last = {0, 0, 0};
  for (int d = 0; d < domain.dim; ++d) {
    // Clamp in floating point first, so absurd coordinates cannot overflow the integer cast.
    const double top = domain.cells[d] - 1;
    auto cell = [&](double x) {
      return static_cast<std::int64_t>(
          std::clamp(std::floor((x - domain.lower[d]) / domain.cell_size), -1.0, top + 1.0));
    };
    // One cell of margin each side: a rounding error in floor() must never drop a cell.
    first[d] = std::max<std::int64_t>(0, cell(lo[d]) - 1);
    last[d] = std::min<std::int64_t>(domain.cells[d] - 1, cell(hi[d]) + 1);
  }
}

namespace {

// Lattice points of a box along one axis: a box is separable, so its count is the product of
// these (and equals the brute-force count, since it evaluates the same comparisons).
std::size_t box_points_on_axis(const DomainSpec& dom, const BodySpec& b, int d, std::int64_t first,
                               std::int64_t last, int k) {
  std::size_t n = 0;
  for (std::int64_t c = first; c <= last; ++c)
    for (int s = 0; s < k; ++s) {
      const double x = lattice_coordinate(dom.lower[d], dom.cell_size, c, s, k);
      if (b.lower[d] <= x && x <= b.upper[d]) ++n;
    }
  return n;
}

std::size_t count_particles(const DomainSpec& dom, const BodySpec& b) {
  const int dim = dom.dim;
  const int k = lattice_per_axis(b.particles_per_cell, dim);
  std::array<std::int64_t, 3> first, last;
  body_cell_range(dom, b, first, last);

  if (b.shape == Shape::box) {
    std::size_t n = 1;
    for (int d = 0; d < dim; ++d) n *= box_points_on_axis(dom, b, d, first[d], last[d], k);
    return n;
  }
  // Curved shapes: test every lattice point of the cells overlapping the bounding box.
  const int kz = dim == 3 ? k : 1;
  std::size_t n = 0;
  double x[3] = {0, 0, 0};
  for (std::int64_t c2 = first[2]; c2 <= last[2]; ++c2)
    for (int s2 = 0; s2 < kz; ++s2) {
      if (dim == 3) x[2] = lattice_coordinate(dom.lower[2], dom.cell_size, c2, s2, k);
      for (std::int64_t c1 = first[1]; c1 <= last[1]; ++c1)
        for (int s1 = 0; s1 < k; ++s1) {
          x[1] = lattice_coordinate(dom.lower[1], dom.cell_size, c1, s1, k);
          for (std::int64_t c0 = first[0]; c0 <= last[0]; ++c0)
            for (int s0 = 0; s0 < k; ++s0) {
              x[0] = lattice_coordinate(dom.lower[0], dom.cell_size, c0, s0, k);
              if (body_contains(b, dim, x)) ++n;
            }
        }
    }
  return n;
}

/// Whether the body holds at least one lattice point: count_particles(dom, b) > 0, found without
/// visiting every point. The parser asks this of every body on every rank, and a scene may
/// validly hold 1e9 particles or more (counting those took minutes per rank).
bool has_particles(const DomainSpec& dom, const BodySpec& b) {
  const int dim = dom.dim;
  const int k = lattice_per_axis(b.particles_per_cell, dim);
  std::array<std::int64_t, 3> first, last;
  body_cell_range(dom, b, first, last);

  if (b.shape == Shape::box) {
    // Separable: a point inside exists iff one exists on every axis. A scan of an axis stops at
    // the first point inside, at most about two cells from the start of the range.
    for (int d = 0; d < dim; ++d) {
      bool found = false;
      for (std::int64_t c = first[d]; c <= last[d] && !found; ++c)
        for (int s = 0; s < k && !found; ++s) {
          const double x = lattice_coordinate(dom.lower[d], dom.cell_size, c, s, k);
          found = b.lower[d] <= x && x <= b.upper[d];
        }
      if (!found) return false;
    }
    return true;
  }
  // Spheres and cylinders are convex and symmetric about their centre on every axis: if any
  // lattice point lies inside, so does the one nearest the centre on every axis. Try that one and
  // its neighbours (against rounding); c * k + s numbers the lattice points along an axis.
  std::array<std::int64_t, 3> near{0, 0, 0};
  for (int d = 0; d < dim; ++d) {
    const double lo = static_cast<double>(first[d] * k), hi = static_cast<double>(last[d] * k + k - 1);
    // Clamped in floating point, so an absurd coordinate cannot overflow the integer cast.
    near[d] = static_cast<std::int64_t>(
        std::clamp(std::floor((b.center[d] - dom.lower[d]) / dom.cell_size * k), lo, hi));
  }
  const int kz = dim == 3 ? 1 : 0;
  double x[3] = {0, 0, 0};
  for (int o2 = -kz; o2 <= kz; ++o2)
    for (int o1 = -1; o1 <= 1; ++o1)
      for (int o0 = -1; o0 <= 1; ++o0) {
        const int off[3] = {o0, o1, o2};
        bool in_range = true;
        for (int d = 0; d < dim; ++d) {
          const std::int64_t g = near[d] + off[d];
          in_range = in_range && g >= first[d] * k && g <= last[d] * k + k - 1;
          if (in_range) x[d] = lattice_coordinate(dom.lower[d], dom.cell_size, g / k, int(g % k), k);
        }
        if (in_range && body_contains(b, dim, x)) return true;
      }
  // None of them: the body holds no point (or rounding fooled the guess), which takes a sphere
  // smaller than the lattice spacing or a cylinder thinner or shorter than it; count exactly
  // (cheap for such small bodies).
  return count_particles(dom, b) > 0;
}

}  // namespace

std::size_t count_body_particles(const Scene& s, int body) {
  return count_particles(s.domain, s.bodies.at(static_cast<std::size_t>(body)));
}

// ---------------------------------------------------------------------------------------------
// Parsing
// ---------------------------------------------------------------------------------------------

namespace {

constexpr double inf = std::numeric_limits<double>::infinity();
const std::vector<std::string> axis_names = {"x", "y", "z"};
using Names = std::vector<std::string>;

std::string join(const std::string& path, std::string_view key) {
  return path.empty() ? std::string(key) : path + "." + std::string(key);
}

std::string list(const Names& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ", ") + n;
  return out;
}

// Shortest text that reads back as the same double: 0.1, not 0.10000000000000001.
std::string format_number(double x) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, x);
  return std::string(buf, r.ptr);
}

// About ten significant digits, for computed values such as a cell count of 33.3333333.
std::string format_approx(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.10g", x);
  return buf;
}

std::optional<double> as_number(const toml::node& n) {
  if (const auto* i = n.as_integer()) return static_cast<double>(i->get());
  if (const auto* f = n.as_floating_point()) return f->get();
  return std::nullopt;
}

const char* kind(const toml::node& n) {
  switch (n.type()) {
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    case toml::node_type::array: return "an array";
    case toml::node_type::table: return "a table";
    default: return "a date/time";
  }
}

// The value as a user would write it, short enough for a one-line message.
std::string show(const toml::node& n) {
  std::string out;
  if (const auto* s = n.as_string()) {
    out = '"' + s->get() + '"';
  } else if (const auto* i = n.as_integer()) {
    out = std::to_string(i->get());
  } else if (const auto* f = n.as_floating_point()) {
    // Keep a float looking like one ("1000.0", as TOML writes it), so it is recognisable.
    out = format_number(f->get());
    if (out.find_first_of(".ein") == std::string::npos) out += ".0";
  } else if (const auto* b = n.as_boolean()) {
    out = b->get() ? "true" : "false";
  } else if (const auto* a = n.as_array()) {
    out = "[";
    for (std::size_t e = 0; e < a->size(); ++e) out += (e ? ", " : "") + show(*a->get(e));
    out += "]";
  } else if (n.is_table()) {
    out = "{...}";
  } else {
    std::ostringstream os;
    n.visit([&](const auto& v) { os << v; });
    out = os.str();
  }
  constexpr std::size_t max_len = 60;
  return out.size() > max_len ? out.substr(0, max_len) + "..." : out;
}

/// Allowed values of a number: an interval, open or closed at each end. Infinite and NaN values
/// are never allowed (TOML can spell them, no scene means them).
struct Range {
  double lo = -inf, hi = inf;
  bool lo_closed = true, hi_closed = true;

  bool contains(double x) const {
    if (!std::isfinite(x)) return false;
    return (lo_closed ? x >= lo : x > lo) && (hi_closed ? x <= hi : x < hi);
  }
  /// "0 < cfl <= 1", "density > 0", "any finite number".
  std::string describe(std::string_view name) const {
    const std::string n(name);
    const std::string lo_op = lo_closed ? " <= " : " < ", hi_op = hi_closed ? " <= " : " < ";
    if (lo == -inf && hi == inf) return "any finite number";
    if (hi == inf) return n + (lo_closed ? " >= " : " > ") + format_number(lo);
    if (lo == -inf) return n + hi_op + format_number(hi);
    return format_number(lo) + lo_op + n + hi_op + format_number(hi);
  }
};

Range positive() { return {0, inf, false, true}; }
Range non_negative() { return {0, inf, true, true}; }

/// Reads values out of the document with their dotted paths and throws SceneErrors that point
/// at the offending node: "FILE:LINE:COL: PATH: problem", or "FILE: --set KEY: ..." when the
/// node came from an override.
class Checker {
 public:
  Checker(std::string file, const toml::table& root) : file_(std::move(file)), root_(root) {}

  const toml::table& root() const { return root_; }
  const toml::node* at(std::string_view path) const { return root_.at_path(path).node(); }

  [[noreturn]] void fail(const toml::source_region* src, const std::string& path,
                         const std::string& problem) const {
    std::string where = file_;
    bool show_path = !path.empty();
    if (src && src->path && *src->path != file_) {
      // From a --set override: there is no line to point at; name the override instead
      // (and the key only if it is not the override's own key).
      const std::string& label = *src->path;  // "--set KEY"
      where += ": " + label;
      show_path = show_path && label != "--set " + path;
    } else if (src && src->begin.line > 0) {
      where += ":" + std::to_string(src->begin.line) + ":" + std::to_string(src->begin.column);
    }
    throw SceneError(where + ": " + (show_path ? path + ": " : "") + problem);
  }

  [[noreturn]] void fail(const toml::node* at, const std::string& path,
                         const std::string& problem) const {
    // The root table's region (1:1) says nothing useful; report it without a line.
    fail(at && at != &root_ ? &at->source() : nullptr, path, problem);
  }

  /// Among the nodes an error depends on, the one to point at: one set by an override if any
  /// (the override is then the likely cause), else the first that exists.
  const toml::node* blame(std::initializer_list<const toml::node*> nodes) const {
    for (const toml::node* n : nodes)
      if (n && n->source().path && *n->source().path != file_) return n;
    for (const toml::node* n : nodes)
      if (n) return n;
    return nullptr;
  }

  /// Every key of t must be one of `allowed`; `problem` says what another key is.
  void check_keys(const toml::table& t, const std::string& path, const Names& allowed,
                  const std::string& problem = "unknown key") const {
    for (auto&& [key, node] : t) {
      if (std::find(allowed.begin(), allowed.end(), key.str()) != allowed.end()) continue;
      // Point at the key itself (as written in the file); keys made by --set have no region.
      const toml::source_region* src = key.source().begin.line > 0 ? &key.source() : &node.source();
      fail(src, join(path, key.str()), problem + " (allowed: " + list(allowed) + ")");
    }
  }

  /// t[key], or nullptr when absent; a missing required key is an error.
  const toml::node* lookup(const toml::table& t, std::string_view key, const std::string& path,
                           bool required) const {
    const toml::node* n = t.get(key);
    if (!n && required) fail(&t, join(path, key), "missing required key");
    return n;
  }

  const toml::table* table(const toml::table& t, std::string_view key, const std::string& path,
                           bool required) const {
    const toml::node* n = lookup(t, key, path, required);
    if (!n) return nullptr;
    if (const auto* tbl = n->as_table()) return tbl;
    const std::string p = join(path, key);
    fail(n, p, show(*n) + " is " + kind(*n) + ", expected a table ([" + p + "])");
  }

  /// A number (integer or float) within `range`, or `dflt` when absent (required if no default).
  double number(const toml::table& t, std::string_view key, const std::string& path,
                std::optional<double> dflt, const Range& range) const {
    const toml::node* n = lookup(t, key, path, !dflt);
    if (!n) return *dflt;
    const std::string p = join(path, key);
    const std::optional<double> x = as_number(*n);
    if (!x) fail(n, p, show(*n) + " is " + kind(*n) + ", expected a number (allowed: " +
                           range.describe(key) + ")");
    if (!range.contains(*x))
      fail(n, p, show(*n) + " is out of range (allowed: " + range.describe(key) + ")");
    return *x;
  }

  /// An integer within `range` (a float such as 10.0 is not accepted: counts are integers).
  std::int64_t integer(const toml::table& t, std::string_view key, const std::string& path,
                       std::optional<std::int64_t> dflt, const Range& range) const {
    const toml::node* n = lookup(t, key, path, !dflt);
    if (!n) return *dflt;
    const std::string p = join(path, key);
    const auto* i = n->as_integer();
    if (!i) fail(n, p, show(*n) + " is " + kind(*n) + ", expected an integer (allowed: " +
                           range.describe(key) + ")");
    if (!range.contains(static_cast<double>(i->get())))
      fail(n, p, show(*n) + " is out of range (allowed: " + range.describe(key) + ")");
    return i->get();
  }

  /// An integer that must also fit an `int`.
  int small_integer(const toml::table& t, std::string_view key, const std::string& path,
                    std::optional<int> dflt, const Range& range) const {
    const std::int64_t v = integer(t, key, path, dflt, range);
    if (v > INT_MAX || v < INT_MIN)
      fail(t.get(key), join(path, key),
           std::to_string(v) + " is too large (allowed: at most " + std::to_string(INT_MAX) + ")");
    return static_cast<int>(v);
  }

  bool boolean(const toml::table& t, std::string_view key, const std::string& path,
               bool dflt) const {
    const toml::node* n = lookup(t, key, path, false);
    if (!n) return dflt;
    if (const auto* b = n->as_boolean()) return b->get();
    fail(n, join(path, key), show(*n) + " is " + kind(*n) + ", expected a boolean (allowed: true, false)");
  }

  std::string string(const toml::table& t, std::string_view key, const std::string& path,
                     std::optional<std::string> dflt) const {
    const toml::node* n = lookup(t, key, path, !dflt);
    if (!n) return *dflt;
    if (const auto* s = n->as_string()) return s->get();
    fail(n, join(path, key), show(*n) + " is " + kind(*n) + ", expected a string");
  }

  /// The index in `names` of a string value.
  std::size_t one_of(const toml::table& t, std::string_view key, const std::string& path,
                     const Names& names, std::optional<std::size_t> dflt) const {
    const toml::node* n = lookup(t, key, path, !dflt);
    if (!n) return *dflt;
    const std::string p = join(path, key);
    const auto* s = n->as_string();
    if (!s) fail(n, p, show(*n) + " is " + kind(*n) + ", expected a string (allowed: " + list(names) + ")");
    const auto it = std::find(names.begin(), names.end(), s->get());
    if (it == names.end())
      fail(n, p, show(*n) + " is not a valid " + std::string(key) + " (allowed: " + list(names) + ")");
    return static_cast<std::size_t>(it - names.begin());
  }

  /// An enum value spelled as its to_string() name.
  template <class E>
  E choice(const toml::table& t, std::string_view key, const std::string& path,
           std::initializer_list<E> options, std::optional<E> dflt) const {
    const std::vector<E> values(options);
    Names names;
    for (E e : values) names.push_back(to_string(e));
    std::optional<std::size_t> dflt_index;
    if (dflt) dflt_index = std::find(values.begin(), values.end(), *dflt) - values.begin();
    return values[one_of(t, key, path, names, dflt_index)];
  }

  /// An array of exactly `dim` finite numbers (one per axis); unused axes are 0.
  std::array<double, 3> vector(const toml::table& t, std::string_view key, const std::string& path,
                               int dim, std::optional<std::array<double, 3>> dflt) const {
    const toml::node* n = lookup(t, key, path, !dflt);
    if (!n) return *dflt;
    const std::string p = join(path, key);
    const auto* a = n->as_array();
    if (!a) fail(n, p, show(*n) + " is " + kind(*n) + ", expected an array of " + std::to_string(dim) +
                           " numbers");
    if (a->size() != static_cast<std::size_t>(dim))
      fail(n, p, show(*n) + " has " + std::to_string(a->size()) + " elements, expected " +
                     std::to_string(dim) + " (one per axis, dim = " + std::to_string(dim) + ")");
    std::array<double, 3> v{0, 0, 0};
    for (int d = 0; d < dim; ++d) {
      const toml::node& e = *a->get(static_cast<std::size_t>(d));
      const std::optional<double> x = as_number(e);
      if (!x || !std::isfinite(*x))
        fail(&e, p, "element " + std::to_string(d) + " is " + show(e) + " (" + kind(e) +
                        "), expected a finite number");
      v[static_cast<std::size_t>(d)] = *x;
    }
    return v;
  }

 private:
  std::string file_;
  const toml::table& root_;
};

// --- sections --------------------------------------------------------------------------------

Names face_names(int dim) {
  Names names;
  for (int d = 0; d < dim; ++d) {
    names.push_back(axis_names[d] + "_lower");
    names.push_back(axis_names[d] + "_upper");
  }
  return names;
}

/// Cells per axis; each must be a whole number (within 1e-6 relative) and at least 2.
void read_cells(const Checker& c, DomainSpec& d) {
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
    if (whole > INT_MAX) c.fail(culprit, "domain.cell_size", axis + ", too many cells");
    d.cells[a] = static_cast<int>(whole);
    d.upper[a] = d.lower[a] + whole * h;  // snap, so the grid ends exactly at upper
  }
}

void read_faces(const Checker& c, const toml::table& domain, DomainSpec& d) {
  const WallType wall = c.choice(domain, "boundary", "domain",
                                 {WallType::sticky, WallType::slip, WallType::separate},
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
    w.type = c.choice(*f, "boundary", p, {WallType::sticky, WallType::slip, WallType::separate},
                      std::optional<WallType>(wall));
    w.friction = c.number(*f, "friction", p, friction, non_negative());
  }
}

DomainSpec read_domain(const Checker& c, const toml::table& t) {
  const std::string p = "domain";
  c.check_keys(t, p, {"dim", "lower", "upper", "cell_size", "boundary", "friction", "faces", "balance",
                       "rebalance_interval"});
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
  d.rebalance_interval = c.small_integer(t, "rebalance_interval", p, 0, non_negative());
  return d;
}

TimeSpec read_time(const Checker& c, const toml::table& t) {
  const std::string p = "time";
  c.check_keys(t, p, {"end", "cfl", "dt_max", "dt"});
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
  return s;
}

PhysicsSpec read_physics(const Checker& c, const toml::table& t, int dim) {
  const std::string p = "physics";
  c.check_keys(t, p, {"gravity", "transfer", "flip_blend", "sort_interval", "damping"});
  PhysicsSpec s;
  s.gravity = c.vector(t, "gravity", p, dim, std::array<double, 3>{0, 0, 0});
  s.transfer = c.choice(t, "transfer", p, {Transfer::mls, Transfer::apic, Transfer::pic, Transfer::flip},
                        std::optional<Transfer>(Transfer::mls));
  s.flip_blend = c.number(t, "flip_blend", p, 0.95, Range{0, 1});
  s.sort_interval = c.small_integer(t, "sort_interval", p, 10, non_negative());
  s.damping = c.number(t, "damping", p, 0.0, non_negative());
  return s;
}

MaterialSpec read_material(const Checker& c, const std::string& name, const toml::table& t) {
  const std::string p = "materials." + name;
  MaterialSpec m;
  m.name = name;
  m.model = c.choice(t, "model", p,
                     {MaterialModel::neo_hookean, MaterialModel::fixed_corotated, MaterialModel::fluid,
                      MaterialModel::snow, MaterialModel::drucker_prager},
                     std::optional<MaterialModel>());
  // Keys of another model are errors rather than ignored: a bulk_modulus on a solid is a typo or
  // a misunderstanding, and silently dropping it would run a different material than intended.
  Names keys{"model", "density"};
  switch (m.model) {
    case MaterialModel::fluid: keys.insert(keys.end(), {"bulk_modulus", "gamma", "viscosity"}); break;
    case MaterialModel::snow:
      keys.insert(keys.end(), {"youngs_modulus", "poisson_ratio", "critical_compression", "critical_stretch",
                               "hardening", "max_hardening"});
      break;
    case MaterialModel::drucker_prager:
      keys.insert(keys.end(), {"youngs_modulus", "poisson_ratio", "friction_angle", "cohesion", "friction_hardening",
                               "h0", "h1", "h2", "h3", "volume_correction"});
      break;
    default: keys.insert(keys.end(), {"youngs_modulus", "poisson_ratio"}); break;
  }
  c.check_keys(t, p, keys, std::string("unknown key for model \"") + to_string(m.model) + "\"");
  const bool snow = m.model == MaterialModel::snow;
  // Snow's defaults are the paper's (E0 = 1.4e5 Pa, nu = 0.2, rho = 400).
  m.density = c.number(t, "density", p, snow ? 400.0 : 1000.0, positive());
  if (m.model == MaterialModel::fluid) {
    m.bulk_modulus = c.number(t, "bulk_modulus", p, 2e5, positive());
    m.gamma = c.number(t, "gamma", p, 7.0, positive());
    m.viscosity = c.number(t, "viscosity", p, 0.0, non_negative());
    return m;
  }
  m.youngs_modulus = c.number(t, "youngs_modulus", p, snow ? 1.4e5 : 1e5, positive());
  m.poisson_ratio = c.number(t, "poisson_ratio", p, snow ? 0.2 : 0.3, Range{-1, 0.5, false, false});
  if (snow) {
    m.critical_compression = c.number(t, "critical_compression", p, 2.5e-2, Range{0, 1, false, false});
    m.critical_stretch = c.number(t, "critical_stretch", p, 7.5e-3, non_negative());
    m.hardening = c.number(t, "hardening", p, 10.0, non_negative());
    if (t.contains("max_hardening")) m.max_hardening = c.number(t, "max_hardening", p, 1.0, Range{1, inf});
  }
  if (m.model == MaterialModel::drucker_prager) {
    m.friction_angle = c.number(t, "friction_angle", p, 30.0, Range{0, 90, true, false});
    m.cohesion = c.number(t, "cohesion", p, 0.0, non_negative());
    m.friction_hardening = c.boolean(t, "friction_hardening", p, false);
    m.h0 = c.number(t, "h0", p, 35.0, Range{0, 90, true, false});
    m.h1 = c.number(t, "h1", p, 9.0, non_negative());
    m.h2 = c.number(t, "h2", p, 0.2, non_negative());
    m.h3 = c.number(t, "h3", p, 10.0, non_negative());
    m.volume_correction = c.boolean(t, "volume_correction", p, false);
  }
  return m;
}

/// Where an entry was written, for keeping file order (toml++ tables are sorted by key).
/// Entries from the file come first, in file order; entries made by --set after them.
std::pair<int, toml::source_position> written_at(const toml::key& key, const std::string& file) {
  const toml::source_region& r = key.source();
  if (r.begin.line > 0 && r.path && *r.path == file) return {0, r.begin};
  return {1, {}};
}

std::vector<MaterialSpec> read_materials(const Checker& c, const std::string& file) {
  const toml::table& mats = *c.table(c.root(), "materials", "", true);
  if (mats.empty())
    c.fail(&mats, "materials", "no materials defined (allowed: at least one [materials.NAME] table)");
  std::vector<std::pair<const toml::key*, const toml::node*>> entries;
  for (auto&& [key, node] : mats) entries.emplace_back(&key, &node);
  std::stable_sort(entries.begin(), entries.end(), [&](const auto& a, const auto& b) {
    return written_at(*a.first, file) < written_at(*b.first, file);
  });
  std::vector<MaterialSpec> out;
  for (const auto& [key, node] : entries) {
    const std::string name(key->str());
    const std::string p = "materials." + name;
    const toml::table* t = node->as_table();
    if (!t) c.fail(node, p, show(*node) + " is " + kind(*node) + ", expected a table ([" + p + "])");
    out.push_back(read_material(c, name, *t));
  }
  return out;
}

int material_index(const Checker& c, const toml::table& t, const std::string& path,
                   const std::vector<MaterialSpec>& materials) {
  const std::string name = c.string(t, "material", path, std::nullopt);
  Names names;
  for (std::size_t i = 0; i < materials.size(); ++i) {
    if (materials[i].name == name) return static_cast<int>(i);
    names.push_back(materials[i].name);
  }
  c.fail(t.get("material"), join(path, "material"),
         show(*t.get("material")) + " is not a defined material (allowed: " + list(names) + ")");
}

/// The shape and its geometry keys; the keys of other shapes are errors.
void read_geometry(const Checker& c, const toml::table& t, const std::string& p, int dim, BodySpec& b) {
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

void read_lattice(const Checker& c, const toml::table& t, const std::string& p, int dim, BodySpec& b) {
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
void check_inside_domain(const Checker& c, const toml::table& t, const std::string& p, int index,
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

BodySpec read_body(const Checker& c, const toml::table& t, int index, const Scene& s) {
  const std::string p = "bodies." + std::to_string(index);
  const int dim = s.domain.dim;
  BodySpec b;
  read_geometry(c, t, p, dim, b);
  b.material = material_index(c, t, p, s.materials);
  read_lattice(c, t, p, dim, b);
  check_inside_domain(c, t, p, index, b, s.domain);
  if (!has_particles(s.domain, b)) {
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

std::vector<BodySpec> read_bodies(const Checker& c, const Scene& s) {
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

ColliderSpec read_collider(const Checker& c, const toml::table& t, int index, int dim) {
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

/// The optional [[colliders]] array.
std::vector<ColliderSpec> read_colliders(const Checker& c, int dim) {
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

OutputSpec read_output(const Checker& c, const toml::table& t) {
  const std::string p = "output";
  c.check_keys(t, p, {"directory", "interval", "grid", "diagnostics_interval", "progress_seconds", "enabled"});
  OutputSpec o;
  o.directory = c.string(t, "directory", p, std::string("out"));
  if (o.directory.empty()) c.fail(t.get("directory"), "output.directory", "\"\" is empty (allowed: a directory path)");
  o.interval = c.number(t, "interval", p, 0.01, non_negative());
  o.grid = c.boolean(t, "grid", p, false);
  o.enabled = c.boolean(t, "enabled", p, true);
  o.diagnostics_interval = c.small_integer(t, "diagnostics_interval", p, 1, Range{1, inf});
  o.progress_seconds = c.number(t, "progress_seconds", p, 5.0, positive());
  return o;
}

// --- --set overrides ------------------------------------------------------------------------

[[noreturn]] void override_error(const std::string& file, const std::string& label,
                                 const std::string& problem) {
  throw SceneError(file + ": " + label + ": " + problem);
}

std::string trim(std::string_view s) {
  const auto b = s.find_first_not_of(" \t");
  if (b == std::string_view::npos) return {};
  return std::string(s.substr(b, s.find_last_not_of(" \t") - b + 1));
}

std::vector<std::string> split_key(const std::string& key) {
  std::vector<std::string> parts;
  std::size_t start = 0;
  for (;;) {
    const std::size_t dot = key.find('.', start);
    parts.push_back(trim(key.substr(start, dot == std::string::npos ? std::string::npos : dot - start)));
    if (dot == std::string::npos) return parts;
    start = dot + 1;
  }
}

std::optional<std::size_t> as_index(const std::string& s) {
  if (s.empty() || s.size() > 9 || !std::all_of(s.begin(), s.end(), [](unsigned char ch) { return std::isdigit(ch) != 0; })) return std::nullopt;
  return static_cast<std::size_t>(std::stoul(s));
}

std::string quoted_key(const std::string& k) {
  std::string out = "\"";
  for (char ch : k) {
    if (ch == '"' || ch == '\\') out += '\\';
    out += ch;
  }
  return out + "\"";
}

/// Parses `keys = VALUE` (keys dotted, may be several) with source path `label`, and returns the
/// node of the first key, ready to move into the document. The parsed text must hold nothing but
/// that one chain of keys (a VALUE such as "1\nfoo = 2" would smuggle in other keys).
toml::table parse_override_value(const std::vector<std::string>& keys, const std::string& value,
                                 const std::string& file, const std::string& label) {
  std::string text;
  for (const auto& k : keys) text += (text.empty() ? "" : ".") + quoted_key(k);
  text += " = " + value + "\n";
  toml::table parsed;
  try {
    parsed = toml::parse(text, std::string_view(label));
  } catch (const toml::parse_error& e) {
    override_error(file, label, "cannot parse " + value + " as a TOML value (" +
                                    std::string(e.description()) + ")");
  }
  const toml::table* t = &parsed;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    if (t->size() != 1)
      override_error(file, label, "the value " + value + " must be a single TOML value");
    if (i + 1 < keys.size()) t = t->get(keys[i])->as_table();
  }
  return parsed;
}

/// Sets KEY=VALUE into the document. A numeric component of KEY indexes an existing array
/// (bodies.0.upper); missing tables on the way are created, missing array elements are not.
void apply_override(toml::table& doc, const std::string& override, const std::string& file) {
  const std::size_t eq = override.find('=');
  if (eq == std::string::npos)
    override_error(file, "--set " + override, "expected KEY=VALUE (e.g. --set time.end=1.0)");
  const std::string key = trim(std::string_view(override).substr(0, eq));
  const std::string value = trim(std::string_view(override).substr(eq + 1));
  const std::string label = "--set " + key;
  if (key.empty()) override_error(file, "--set " + override, "empty KEY in KEY=VALUE");
  const std::vector<std::string> parts = split_key(key);
  if (std::any_of(parts.begin(), parts.end(), [](const auto& s) { return s.empty(); }))
    override_error(file, label, "empty component in the dotted key");
  if (value.empty()) override_error(file, label, "missing VALUE in KEY=VALUE");

  toml::node* here = &doc;
  std::string walked;
  for (std::size_t i = 0; i < parts.size(); ++i) {
    const std::string& part = parts[i];
    const bool last = i + 1 == parts.size();
    if (toml::array* arr = here->as_array()) {
      const std::optional<std::size_t> idx = as_index(part);
      if (!idx) override_error(file, label, walked + " is an array; \"" + part + "\" is not an index");
      if (*idx >= arr->size())
        override_error(file, label, "index " + part + " is out of range (" + walked + " has " +
                                        std::to_string(arr->size()) + " entries)");
      if (last) {
        toml::table parsed = parse_override_value({"v"}, value, file, label);
        arr->replace(arr->cbegin() + static_cast<std::ptrdiff_t>(*idx), std::move(*parsed.get("v")));
        return;
      }
      here = arr->get(*idx);
    } else if (toml::table* tbl = here->as_table()) {
      toml::node* child = tbl->get(part);
      if (!child && !last && as_index(parts[i + 1]))
        override_error(file, label, "index " + parts[i + 1] + " is out of range (" + join(walked, part) +
                                        " does not exist)");
      if (!child || last) {
        // Parse the rest of the path with the value, so created tables carry the override's name.
        const std::vector<std::string> rest(parts.begin() + static_cast<std::ptrdiff_t>(i), parts.end());
        toml::table parsed = parse_override_value(rest, value, file, label);
        tbl->insert_or_assign(part, std::move(*parsed.get(part)));
        return;
      }
      here = child;
    } else {
      override_error(file, label, walked + " is " + kind(*here) + " (" + show(*here) +
                                      "), it has no key \"" + part + "\"");
    }
    walked = join(walked, part);
  }
}

toml::table parse_document(const std::string& text, const std::string& file) {
  try {
    return toml::parse(text, std::string_view(file));
  } catch (const toml::parse_error& e) {
    const auto& at = e.source().begin;
    throw SceneError(file + ":" + std::to_string(at.line) + ":" + std::to_string(at.column) +
                     ": TOML syntax error: " + std::string(e.description()));
  }
}

}  // namespace

Scene parse_scene(const std::string& text, const std::string& file,
                  const std::vector<std::string>& overrides) {
  toml::table doc = parse_document(text, file);
  for (const std::string& o : overrides) apply_override(doc, o, file);

  Scene s;
  s.file = file;
  if (overrides.empty()) {
    s.text = text;  // what ran, comments included
  } else {
    std::ostringstream os;
    os << doc;
    s.text = os.str() + "\n";
  }

  const Checker c(file, doc);
  const toml::table empty;
  c.check_keys(doc, "", {"domain", "time", "physics", "materials", "bodies", "colliders", "output"});
  s.domain = read_domain(c, *c.table(doc, "domain", "", true));
  s.time = read_time(c, *c.table(doc, "time", "", true));
  const toml::table* physics = c.table(doc, "physics", "", false);
  s.physics = read_physics(c, physics ? *physics : empty, s.domain.dim);
  s.materials = read_materials(c, file);
  s.bodies = read_bodies(c, s);
  s.colliders = read_colliders(c, s.domain.dim);
  const toml::table* output = c.table(doc, "output", "", false);
  s.output = read_output(c, output ? *output : empty);
  return s;
}

Scene load_scene(const std::string& path, const std::vector<std::string>& overrides) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec))
    throw SceneError(path + ": cannot read scene file (it is a directory)");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw SceneError(path + ": cannot read scene file (" + std::strerror(errno) + ")");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw SceneError(path + ": cannot read scene file (read error)");
  return parse_scene(text.str(), path, overrides);
}

}  // namespace firn
