// The explicit step's kernels: the fused P2G (p2g_explicit) and G2P. The kernel templates:
// transfer_kernels.hpp.
#include "transfer_kernels.hpp"

namespace firn {


template <int dim>
void p2g_explicit(const Particles<dim>& particles, const std::vector<Material<dim>>& materials,
                  const TransferSettings& settings, double dt, const Grid<dim>& grid, double* local) {
  P2GForce force;
  force.scale = dt;
  force.slot = explicit_force_slot(dim, settings.scheme);
  p2g_terms<dim, P2GTerms::inertia_and_force>(particles, materials, settings, force, grid, local);
}

template <int dim>
G2PReport g2p(const double* local, const Grid<dim>& grid, const std::vector<Material<dim>>& materials,
              const TransferSettings& settings, double dt, const Vec<dim>& lower, const Vec<dim>& upper,
              Particles<dim>& particles, unsigned open_faces) {
  const double b = settings.flip_blend;
  return with_spline(grid.spline(), [&](auto kernel) -> G2PReport {
    using K = decltype(kernel);
    switch (settings.scheme) {
      case Transfer::mls:
        // Only MLS has a fast path of its own (gather_mls, mls_update_store); the others run
        // the scalar loops either way.
        if (settings.reference)
          return g2p_scheme<dim, K, Transfer::mls, false>(local, grid, materials, dt, b, lower, upper, open_faces, particles);
        return g2p_scheme<dim, K, Transfer::mls, true>(local, grid, materials, dt, b, lower, upper, open_faces, particles);
      case Transfer::apic: return g2p_scheme<dim, K, Transfer::apic, false>(local, grid, materials, dt, b, lower, upper, open_faces, particles);
      case Transfer::pic: return g2p_scheme<dim, K, Transfer::pic, false>(local, grid, materials, dt, b, lower, upper, open_faces, particles);
      case Transfer::flip: return g2p_scheme<dim, K, Transfer::flip, false>(local, grid, materials, dt, b, lower, upper, open_faces, particles);
    }
    return {};
  });
}

#define FIRN_INSTANTIATE(dim)                                                                              \
  template void p2g_explicit<dim>(const Particles<dim>&, const std::vector<Material<dim>>&,                      \
                                  const TransferSettings&, double, const Grid<dim>&, double*);                \
  template G2PReport g2p<dim>(const double*, const Grid<dim>&, const std::vector<Material<dim>>&,           \
                              const TransferSettings&, double, const Vec<dim>&, const Vec<dim>&, Particles<dim>&,  \
                              unsigned);
FIRN_INSTANTIATE(2)
FIRN_INSTANTIATE(3)

}  // namespace firn
