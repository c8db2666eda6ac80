// Boundary conditions on grid nodes: the domain walls and the analytic colliders, through one
// obstacle description (a ColliderSpec: signed distance + normal) and one velocity projection
// (`collide`), so every obstacle behaves the same way.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "firn/grid.hpp"
#include "firn/scene.hpp"

namespace firn {

/// Velocity of a node in contact with an obstacle of outward normal n (pointing into the
/// material) moving with velocity v_obstacle:
///  sticky:   the obstacle's velocity;
///  slip:     the normal component removed (relative to the obstacle), tangential kept;
///  separate: only an approaching normal component is removed, and Coulomb friction reduces
///            the tangential speed by friction * |approach speed| (to zero at most).
template <int dim>
Vec<dim> collide(const Vec<dim>& v, const Vec<dim>& n, WallType type, double friction,
                 const Vec<dim>& v_obstacle = Vec<dim>::Zero()) {
  if (type == WallType::sticky) return v_obstacle;
  const Vec<dim> rel = v - v_obstacle;
  const double vn = rel.dot(n);
  if (type == WallType::separate && vn >= 0) return v;  // moving away: free
  Vec<dim> vt = rel - vn * n;
  if (type == WallType::separate && friction > 0) {
    const double t = vt.norm(), loss = friction * -vn;
    vt = t <= loss ? Vec<dim>::Zero() : Vec<dim>((1 - loss / t) * vt);
  }
  return v_obstacle + vt;
}

/// Where a point is relative to an obstacle: the signed distance phi (negative inside the
/// obstacle, or on the non-material side of a plane) and the outward unit normal, pointing
/// into the material (for a point inside: towards the nearest surface).
template <int dim>
struct Contact {
  double phi;
  Vec<dim> normal;
};

/// Signed distance and normal of obstacle `c` at point x and time t. The obstacle moves with
/// c.velocity: at time t it is its t = 0 geometry displaced by velocity * t. Shapes:
///  plane:    phi = (x - point) . n (n = c.normal, already unit);
///  sphere:   phi = |x - center| - radius (a disk in 2-D);
///  box:      the exact box distance (outside: to the nearest point of the box; inside: minus the
///            distance to the nearest face, whose normal is returned);
///  cylinder: (3-D only) the exact distance to the finite cylinder (radius, height along axis).
/// A point exactly at a sphere's centre or on a box/cylinder's symmetry plane gets a valid
/// unit normal (the + direction of the last axis / of the tie-broken axis).
template <int dim>
Contact<dim> collider_distance(const ColliderSpec& c, const Vec<dim>& x, double t) {
  Vec<dim> y;  // x in the obstacle's t = 0 frame
  for (int d = 0; d < dim; ++d) y[d] = x[d] - c.velocity[d] * t;
  Contact<dim> out{0.0, Vec<dim>::Zero()};
  switch (c.shape) {
    case ColliderShape::plane: {
      for (int d = 0; d < dim; ++d) {
        out.normal[d] = c.normal[d];
        out.phi += (y[d] - c.point[d]) * c.normal[d];
      }
      return out;
    }
    case ColliderShape::sphere: {
      Vec<dim> r;
      for (int d = 0; d < dim; ++d) r[d] = y[d] - c.center[d];
      const double len = r.norm();
      out.phi = len - c.radius;
      if (len > 0)
        out.normal = r / len;
      else
        out.normal[dim - 1] = 1.0;
      return out;
    }
    case ColliderShape::box: {
      Vec<dim> q, sign, outside;
      for (int d = 0; d < dim; ++d) {
        const double m = 0.5 * (c.lower[d] + c.upper[d]), h = 0.5 * (c.upper[d] - c.lower[d]);
        sign[d] = y[d] >= m ? 1.0 : -1.0;
        q[d] = std::abs(y[d] - m) - h;
        outside[d] = std::max(q[d], 0.0);
      }
      const double len = outside.norm();
      if (len > 0) {
        out.phi = len;
        out.normal = sign.cwiseProduct(outside) / len;
      } else {  // inside or on the surface: the nearest face
        int a = 0;
        for (int d = 1; d < dim; ++d)
          if (q[d] > q[a]) a = d;
        out.phi = q[a];
        out.normal[a] = sign[a];
      }
      return out;
    }
    case ColliderShape::cylinder: {
      if constexpr (dim == 3) {
        const int a = c.axis;
        Vec<3> r;
        for (int d = 0; d < 3; ++d) r[d] = d == a ? 0.0 : y[d] - c.center[d];
        const double rl = r.norm(), z = y[a] - c.center[a];
        Vec<3> u = Vec<3>::Zero(), ez = Vec<3>::Zero();
        if (rl > 0)
          u = r / rl;
        else
          u[(a + 1) % 3] = 1.0;
        ez[a] = z >= 0 ? 1.0 : -1.0;
        const double qr = rl - c.radius, qz = std::abs(z) - 0.5 * c.height;
        if (qr > 0 || qz > 0) {
          const double er = std::max(qr, 0.0), ea = std::max(qz, 0.0);
          out.phi = std::hypot(er, ea);
          out.normal = (er * u + ea * ez) / out.phi;
        } else if (qr >= qz) {
          out.phi = qr;
          out.normal = u;
        } else {
          out.phi = qz;
          out.normal = ez;
        }
      } else {  // the parser rejects cylinders in 2-D: never in contact
        out.phi = std::numeric_limits<double>::infinity();
        out.normal[dim - 1] = 1.0;
      }
      return out;
    }
  }
  return out;
}

/// Axis-aligned bounding box of a bounded obstacle at time t (first dim entries); false for a
/// plane (unbounded).
inline bool collider_bounds(const ColliderSpec& c, int dim, double t, std::array<double, 3>& lo,
                            std::array<double, 3>& hi) {
  lo = {0, 0, 0};
  hi = {0, 0, 0};
  for (int d = 0; d < dim; ++d) {
    double a = 0, b = 0;
    switch (c.shape) {
      case ColliderShape::plane: return false;
      case ColliderShape::sphere: a = c.center[d] - c.radius, b = c.center[d] + c.radius; break;
      case ColliderShape::box: a = c.lower[d], b = c.upper[d]; break;
      case ColliderShape::cylinder: {
        const double half = d == c.axis ? 0.5 * c.height : c.radius;
        a = c.center[d] - half, b = c.center[d] + half;
        break;
      }
    }
    lo[d] = a + c.velocity[d] * t;
    hi[d] = b + c.velocity[d] * t;
  }
  return true;
}

template <int dim>
class Boundaries {
 public:
  Boundaries(const DomainSpec& domain, const Grid<dim>& grid,
             const std::vector<ColliderSpec>& colliders = {});
  /// Apply every wall, then every collider (at time `time`), to the owned nodes with mass
  /// (`owned` as after the grid update): a node with phi <= 0 gets
  /// v = collide(v, n, type, friction, obstacle velocity).
  void apply(const Grid<dim>& grid, double* owned, double time = 0.0) const {
    apply(grid, grid.owned(), {grid.owned()}, owned, time);
  }
  /// The same on the nodes of the disjoint boxes `regions` of an array laid out as `box`: the
  /// explicit step passes the ghosted box after Grid::exchange_sums() and Grid::written(), every
  /// copy of a node treated alike (the nodes outside written() have no mass).
  void apply(const Grid<dim>& grid, const NodeBox& box, const std::vector<NodeBox>& regions, double* nodes,
             double time) const;

  /// What apply() does, as a visit: f(k, normal, type, friction, obstacle velocity) for every
  /// contact of a node k of `box` (index into it: grid.owned() for the owned array) with mass
  /// (slot 0 of `nodes` > 0), walls first, then colliders, in the order apply() applies them.
  /// The implicit update builds its velocity constraints from the same contacts.
  template <class F>
  void for_each_contact(const Grid<dim>& grid, const NodeBox& box, const double* nodes, double time, F&& f) const {
    for_each_contact(grid, box, box, nodes, time, f);
  }
  /// The same for the nodes of `region` only (a box within `box`).
  template <class F>
  void for_each_contact(const Grid<dim>& grid, const NodeBox& box, const NodeBox& region, const double* nodes,
                        double time, F&& f) const;

 private:
  struct Wall {
    int axis, side;       // side 0: lower face, 1: upper face
    PetscInt first, last;  // the wall's slab of node indices along `axis` (inclusive)
    Vec<dim> normal;      // into the domain
    ColliderSpec obstacle;  // the face as a plane obstacle: the slab is exactly its phi <= 0 nodes
  };
  std::vector<Wall> walls_;
  std::vector<ColliderSpec> colliders_;
};

template <int dim>
template <class F>
void Boundaries<dim>::for_each_contact(const Grid<dim>& grid, const NodeBox& box, const NodeBox& region,
                                       const double* nodes, double time, F&& f) const {
  const int dof = grid.dof();
  const Vec<dim> still = Vec<dim>::Zero();
  for (const Wall& w : walls_) {
    // The part of the wall's slab in the region.
    std::array<PetscInt, 3> lo = region.start, hi;
    for (int d = 0; d < 3; ++d) hi[d] = region.start[d] + region.size[d];
    lo[w.axis] = std::max(lo[w.axis], w.first);
    hi[w.axis] = std::min(hi[w.axis], w.last + 1);
    for (PetscInt k = lo[2]; k < hi[2]; ++k)
      for (PetscInt j = lo[1]; j < hi[1]; ++j)
        for (PetscInt i = lo[0]; i < hi[0]; ++i) {
          const PetscInt node = box.index(i, j, k);
          if (nodes[std::ptrdiff_t(node) * dof] <= 0) continue;
          f(node, w.normal, w.obstacle.type, w.obstacle.friction, still);
        }
  }

  // Colliders: every node of the region with mass (for a bounded collider, only those in its bounding
  // box, one node of margin) whose signed distance is <= 0.
  const double dx = grid.dx();
  const Vec<dim>& origin = grid.origin();
  for (const ColliderSpec& c : colliders_) {
    std::array<PetscInt, 3> lo = region.start, hi;
    for (int d = 0; d < 3; ++d) hi[d] = region.start[d] + region.size[d];
    std::array<double, 3> blo, bhi;
    if (collider_bounds(c, dim, time, blo, bhi)) {
      bool empty = false;
      for (int d = 0; d < dim; ++d) {
        // Clamp in floating point first, so far-away obstacles cannot overflow the cast.
        const double limit = double(grid.nodes()[d]) + 1;
        const double a = std::clamp(std::floor((blo[d] - origin[d]) / dx) - 1, -1.0, limit);
        const double b = std::clamp(std::ceil((bhi[d] - origin[d]) / dx) + 1, -1.0, limit);
        lo[d] = std::max(lo[d], PetscInt(a));
        hi[d] = std::min(hi[d], PetscInt(b) + 1);
        empty = empty || lo[d] >= hi[d];
      }
      if (empty) continue;
    }
    Vec<dim> v_obstacle;
    for (int d = 0; d < dim; ++d) v_obstacle[d] = c.velocity[d];
    for (PetscInt k = lo[2]; k < hi[2]; ++k)
      for (PetscInt j = lo[1]; j < hi[1]; ++j)
        for (PetscInt i = lo[0]; i < hi[0]; ++i) {
          const PetscInt node = box.index(i, j, k);
          if (nodes[std::ptrdiff_t(node) * dof] <= 0) continue;
          const PetscInt n[3] = {i, j, k};
          Vec<dim> x;
          for (int d = 0; d < dim; ++d) x[d] = origin[d] + double(n[d]) * dx;
          const Contact<dim> contact = collider_distance<dim>(c, x, time);
          if (contact.phi > 0) continue;
          f(node, contact.normal, c.type, c.friction, v_obstacle);
        }
  }
}

}  // namespace firn
