// The separate P2G terms, for the grid frame's projection and the implicit update: mass and
// momentum alone (p2g_inertia) and the stress force alone (p2g_force). The kernel templates:
// transfer_kernels.hpp.
#include "transfer_kernels.hpp"

namespace firn {

template <int dim>
void p2g_inertia(const Particles<dim>& particles, const std::vector<Material<dim>>& materials,
                 const TransferSettings& settings, const Grid<dim>& grid, double* local) {
  p2g_terms<dim, P2GTerms::inertia>(particles, materials, settings, P2GForce{}, grid, local);
}

template <int dim>
void p2g_force(const Particles<dim>& particles, const std::vector<Material<dim>>& materials,
               const TransferSettings& settings, const P2GForce& force, const Grid<dim>& grid, double* local) {
  p2g_terms<dim, P2GTerms::force>(particles, materials, settings, force, grid, local);
}

#define FIRN_INSTANTIATE(dim)                                                                              \
  template void p2g_inertia<dim>(const Particles<dim>&, const std::vector<Material<dim>>&, const TransferSettings&, \
                                 const Grid<dim>&, double*);                                                  \
  template void p2g_force<dim>(const Particles<dim>&, const std::vector<Material<dim>>&, const TransferSettings&,   \
                               const P2GForce&, const Grid<dim>&, double*);
FIRN_INSTANTIATE(2)
FIRN_INSTANTIATE(3)

}  // namespace firn
