#include "firn/boundary.hpp"

#include <algorithm>

namespace firn {

template <int dim>
Boundaries<dim>::Boundaries(const DomainSpec& domain, const Grid<dim>& grid,
                            const std::vector<ColliderSpec>& colliders)
    : colliders_(colliders) {
  // Nodes on a face or beyond it (in the padding) belong to that wall. An open face is no
  // wall: its nodes are free (the particles that leave through it are removed after G2P).
  const PetscInt pad = grid.pad();
  for (int d = 0; d < dim; ++d)
    for (int side = 0; side < 2; ++side) {
      if (domain.faces[d][side].type == WallType::open) continue;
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
void Boundaries<dim>::apply(const Grid<dim>& grid, const NodeBox& box, const std::vector<NodeBox>& regions,
                            double* nodes, double time) const {
  const int dof = grid.dof();
  for (const NodeBox& region : regions)
    for_each_contact(grid, box, region, nodes, time,
                     [&](PetscInt k, const Vec<dim>& normal, WallType type, double friction, const Vec<dim>& v_obstacle) {
                       Eigen::Map<Vec<dim>> v(nodes + std::ptrdiff_t(k) * dof + 1);
                       v = collide<dim>(v, normal, type, friction, v_obstacle);
                     });
}

template class Boundaries<2>;
template class Boundaries<3>;

}  // namespace firn
