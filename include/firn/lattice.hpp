// Body geometry and the particle lattice: which points of space a body holds, where its
// particles are seeded, and which grid cells it covers. The scene reader uses it to reject a body
// without particles; the solver to create them. Implemented in src/lattice.cpp.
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
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace firn {

// The scene structs (scene.hpp, which includes this header) are only passed by reference here.
struct BodySpec;
struct DomainSpec;
struct Scene;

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

/// The same for a body not (yet) in a scene: the scene reader rejects a body that has none.
std::size_t count_body_particles(const DomainSpec& domain, const BodySpec& b);

/// count_body_particles(domain, b) > 0, decided without visiting every lattice point (a valid
/// scene may hold 1e9 particles: the parser asks this of every body on every rank).
bool body_has_particles(const DomainSpec& domain, const BodySpec& b);

}  // namespace firn
