// Particle <-> grid transfers, one template family (src/transfer.cpp):
//   p2g_inertia   mass and momentum (with the scheme's affine term)
//   p2g_force     the stress force alone: the models' Kirchhoff stress, or a given matrix per particle
//                 (P2GForce::stress: the implicit update's P(F) F^nT and its differential)
//   p2g_explicit  both in one pass, the force as a dt impulse: the explicit step's fused kernel
//                 (the same template as the other two, instantiated with both terms)
//   g2p           velocity, affine matrix, deformation gradient, return mapping, advection
// Templated on dim, the B-spline (the grid's: Grid::spline(), physics.kernel), the scheme and the
// terms, and instantiated per material model: the per-particle loop makes no virtual call. Particles of one material are contiguous
// runs (after sorting), and the model is dispatched once per run.
#pragma once

#include <cstddef>
#include <limits>
#include <vector>

#include "firn/grid.hpp"
#include "firn/materials.hpp"
#include "firn/particles.hpp"
#include "firn/scene.hpp"

namespace firn {

/// Grid slots per node: mass, dim velocity (momentum before the update), and for FLIP dim more
/// (the forces before the update, the old velocity after it).
inline int grid_dof(int dim, Transfer scheme) { return scheme == Transfer::flip ? 1 + 2 * dim : 1 + dim; }

struct TransferSettings {
  Transfer scheme = Transfer::mls;
  double flip_blend = 0.95;
  /// Run the plain scalar loops (one node, one component at a time) instead of the SIMD fast
  /// paths: the reference the tests compare the fast paths against (the same results to
  /// round-off). Slower; the solver never sets it.
  bool reference = false;
};

/// What G2P saw: the fastest particle, the first unhealthy one (a blown-up step), the
/// particles that moved out of this rank's nodes (to migrate; ascending local indices), and
/// those that left the domain through an open face (to remove; ascending, none of them in
/// left_owned); and how many particles' return mapping yielded (changed their plastic state:
/// snow's clamp, Drucker-Prager's return to the cone), for the benchmarks' clamp share.
struct G2PReport {
  static constexpr std::size_t none = std::numeric_limits<std::size_t>::max();
  double max_speed = 0;
  std::size_t yielded = 0;
  std::size_t bad_particle = none;  // local index
  const char* problem = nullptr;    // what was wrong with it
  std::vector<std::size_t> left_owned;
  std::vector<std::size_t> left_domain;
};

/// Which terms a P2G writes (the template parameter of the kernel family).
enum class P2GTerms { inertia, force, inertia_and_force };

/// The stress force of a P2G: f_i = -sum_p vol_p tau_p grad w_ip (MLS: its affine form),
/// written as `scale` f_i into slots [slot, slot + dim) of every node.
struct P2GForce {
  double scale = 1;
  int slot = 1;
  /// nmat doubles per particle: the matrix to scatter in place of tau (the implicit update's
  /// P(F) F_n^T and its differential); null: the model's Kirchhoff stress. p2g_force only.
  const double* stress = nullptr;
};

/// Where the explicit step puts the dt f impulse: into the momentum, or for FLIP in slots of
/// its own (the grid update needs the velocity before and after it).
inline int explicit_force_slot(int dim, Transfer scheme) { return scheme == Transfer::flip ? 1 + dim : 1; }

/// Mass at slot 0 and momentum at slots 1..dim of the ghosted local array.
template <int dim>
void p2g_inertia(const Particles<dim>& particles, const std::vector<Material<dim>>& materials,
                 const TransferSettings& settings, const Grid<dim>& grid, double* local);

/// The stress force alone (see P2GForce). MLS writes its lanes (0, f) from slot `slot - 1`, so
/// slot >= 1 and the slot before receives + 0.
template <int dim>
void p2g_force(const Particles<dim>& particles, const std::vector<Material<dim>>& materials,
               const TransferSettings& settings, const P2GForce& force, const Grid<dim>& grid, double* local);

/// The explicit step's P2G: inertia, plus the force as an impulse dt f at explicit_force_slot().
template <int dim>
void p2g_explicit(const Particles<dim>& particles, const std::vector<Material<dim>>& materials,
                  const TransferSettings& settings, double dt, const Grid<dim>& grid, double* local);

/// `lower`, `upper`: the domain; particles are kept inside it (the walls are impenetrable),
/// but for the faces in `open_faces` (bit 2 axis + side, side 0 lower, 1 upper): a particle
/// that moves past an open face is not clamped, and is listed in G2PReport::left_domain.
template <int dim>
G2PReport g2p(const double* local, const Grid<dim>& grid, const std::vector<Material<dim>>& materials,
              const TransferSettings& settings, double dt, const Vec<dim>& lower, const Vec<dim>& upper,
              Particles<dim>& particles, unsigned open_faces = 0);

}  // namespace firn
