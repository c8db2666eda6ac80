#include "firn/boundary.hpp"

#include <algorithm>

namespace firn {

template <int dim>
Boundaries<dim>::Boundaries(const DomainSpec& domain, const Grid<dim>& grid) {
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
      w.spec = domain.faces[d][side];
      walls_.push_back(w);
    }
}

template <int dim>
void Boundaries<dim>::apply(const Grid<dim>& grid, double* owned) const {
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
          v = collide<dim>(v, w.normal, w.spec.type, w.spec.friction);
        }
  }
}

template class Boundaries<2>;
template class Boundaries<3>;

}  // namespace firn
