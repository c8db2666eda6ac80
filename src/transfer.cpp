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

/// The fast G2P (SIMD gathers) or, with TransferSettings::reference, the scalar loops. (In this
/// unit with the MLS kernels: split into a unit of its own, PIC/APIC/FLIP G2P made GCC inline
/// p2g_mls differently, 501 callgrind instructions per particle-step instead of 479.)
template <int dim, class K, Transfer scheme>
G2PReport g2p_fast_or_reference(bool reference, const double* local, const Grid<dim>& grid,
                                const std::vector<Material<dim>>& materials, double dt, double b, const Vec<dim>& lower,
                                const Vec<dim>& upper, unsigned open_faces, Particles<dim>& particles) {
  if (reference) return g2p_scheme<dim, K, scheme, false>(local, grid, materials, dt, b, lower, upper, open_faces, particles);
  return g2p_scheme<dim, K, scheme, true>(local, grid, materials, dt, b, lower, upper, open_faces, particles);
}

template <int dim>
G2PReport g2p(const double* local, const Grid<dim>& grid, const std::vector<Material<dim>>& materials,
              const TransferSettings& settings, double dt, const Vec<dim>& lower, const Vec<dim>& upper,
              Particles<dim>& particles, unsigned open_faces) {
  const double b = settings.flip_blend;
  return with_spline(grid.spline(), [&](auto kernel) -> G2PReport {
    using K = decltype(kernel);
    switch (settings.scheme) {
      case Transfer::mls: return g2p_fast_or_reference<dim, K, Transfer::mls>(settings.reference, local, grid, materials, dt, b, lower, upper, open_faces, particles);
      case Transfer::apic: return g2p_fast_or_reference<dim, K, Transfer::apic>(settings.reference, local, grid, materials, dt, b, lower, upper, open_faces, particles);
      case Transfer::pic: return g2p_fast_or_reference<dim, K, Transfer::pic>(settings.reference, local, grid, materials, dt, b, lower, upper, open_faces, particles);
      case Transfer::flip: return g2p_fast_or_reference<dim, K, Transfer::flip>(settings.reference, local, grid, materials, dt, b, lower, upper, open_faces, particles);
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
