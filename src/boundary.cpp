#include "firn/boundary.hpp"

#include <algorithm>

namespace firn {

template <int dim>
Boundaries<dim>::Boundaries(const DomainSpec& domain, const Grid<dim>& grid,
                            const std::vector<ColliderSpec>& colliders)
    : colliders_(colliders) {
  // Nodes on a face or beyond it (in the padding) belong to that wall.
  const PetscInt pad = grid.pad();
  for (int d = 0; d < dim; ++d)
    for (int side = 0; side < 2; ++side) {
      Wall w;
      w.axis = d;
      w.side = side;
      w.first = side == 0 ? 0 : pad + domain.cells[d];
      w.last = side == 0 ? pad : grid.nodes()[d] - 1;
      w.normal = Vec<dim>::Zero();
      w.normal[d] = side == 0 ? 1.0 : -1.0;
      ColliderSpec& o = w.obstacle;
      o.shape = ColliderShape::plane;
      o.point = side == 0 ? domain.lower : domain.upper;
      o.normal = {0, 0, 0};
      o.normal[d] = w.normal[d];
      o.type = domain.faces[d][side].type;
      o.friction = domain.faces[d][side].friction;
      o.velocity = {0, 0, 0};  // walls do not move
      walls_.push_back(w);
    }
}

template <int dim>
void Boundaries<dim>::apply(const Grid<dim>& grid, double* owned, double time) const {
  const NodeBox& box = grid.owned();
  const int dof = grid.dof();
  for (const Wall& w : walls_) {
    // The part of the wall's slab this rank owns.
    std::array<PetscInt, 3> lo = box.start, hi;
    for (int d = 0; d < 3; ++d) hi[d] = box.start[d] + box.size[d];
    lo[w.axis] = std::max(lo[w.axis], w.first);
    hi[w.axis] = std::min(hi[w.axis], w.last + 1);
    for (PetscInt k = lo[2]; k < hi[2]; ++k)
      for (PetscInt j = lo[1]; j < hi[1]; ++j)
        for (PetscInt i = lo[0]; i < hi[0]; ++i) {
          double* node = owned + std::ptrdiff_t(box.index(i, j, k)) * dof;
          if (node[0] <= 0) continue;
          Eigen::Map<Vec<dim>> v(node + 1);
          v = collide<dim>(v, w.normal, w.obstacle.type, w.obstacle.friction);
        }
  }

  // Colliders: every owned node with mass (for a bounded collider, only those in its bounding
  // box, one node of margin) whose signed distance is <= 0.
  const double dx = grid.dx();
  const Vec<dim>& origin = grid.origin();
  for (const ColliderSpec& c : colliders_) {
    std::array<PetscInt, 3> lo = box.start, hi;
    for (int d = 0; d < 3; ++d) hi[d] = box.start[d] + box.size[d];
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
          double* node = owned + std::ptrdiff_t(box.index(i, j, k)) * dof;
          if (node[0] <= 0) continue;
          const PetscInt n[3] = {i, j, k};
          Vec<dim> x;
          for (int d = 0; d < dim; ++d) x[d] = origin[d] + double(n[d]) * dx;
          const Contact<dim> contact = collider_distance<dim>(c, x, time);
          if (contact.phi > 0) continue;
          Eigen::Map<Vec<dim>> v(node + 1);
          v = collide<dim>(v, contact.normal, c.type, c.friction, v_obstacle);
        }
  }
}

template class Boundaries<2>;
template class Boundaries<3>;

}  // namespace firn
