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

std::size_t count_body_particles(const Scene& s, int body) {
  return count_body_particles(s.domain, s.bodies.at(static_cast<std::size_t>(body)));
}

}  // namespace firn
