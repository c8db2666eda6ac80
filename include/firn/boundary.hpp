// Boundary conditions on grid nodes: the domain walls now, colliders later, through one
// velocity projection (`collide`) so every obstacle behaves the same way.
#pragma once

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

template <int dim>
class Boundaries {
 public:
  Boundaries(const DomainSpec& domain, const Grid<dim>& grid);
  /// Apply every wall to the owned nodes (`owned` as after the grid update).
  void apply(const Grid<dim>& grid, double* owned) const;

 private:
  struct Wall {
    int axis, side;       // side 0: lower face, 1: upper face
    PetscInt first, last;  // the wall's slab of node indices along `axis` (inclusive)
    Vec<dim> normal;      // into the domain
    WallSpec spec;
  };
  std::vector<Wall> walls_;
};

}  // namespace firn
