// Body geometry and the particle lattice (see the comment in lattice.hpp): point-in-body tests,
// bounding boxes, the cells a body covers, and the count of a body's lattice points.
#include "firn/lattice.hpp"

#include "firn/scene.hpp"

#include <algorithm>
#include <cmath>

namespace firn {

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

}  // namespace

std::size_t count_body_particles(const DomainSpec& dom, const BodySpec& b) {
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
bool body_has_particles(const DomainSpec& dom, const BodySpec& b) {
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
  return count_body_particles(dom, b) > 0;
}


std::size_t count_body_particles(const Scene& s, int body) {
  return count_body_particles(s.domain, s.bodies.at(static_cast<std::size_t>(body)));
}

}  // namespace firn
