// The particle loops of the implicit update (implicit.hpp), private to src/implicit.cpp. Each
// reads a grid velocity (or a direction) from the ghosted local grid array (slots 1..dim) and
// uses the velocity gradient of the scheme's G2P (for_each_gradient_weight in
// transfer_kernels.hpp): grad v_p = sum_i v_i q_ip^T, F_p(v) = (I + dt grad v_p) F_p^n.
// Forces go back to the grid through p2g_force with P2GForce::stress.
#pragma once

#include <vector>

#include "firn/grid.hpp"
#include "firn/materials.hpp"
#include "firn/particles.hpp"
#include "firn/scene.hpp"

namespace firn::implicit {

/// The particles of one step, and the step.
template <int dim>
struct ParticleLoop {
  const Particles<dim>& particles;
  const std::vector<Material<dim>>& materials;
  Transfer scheme;
  const Grid<dim>& grid;
  double dt;
  /// The plastic flow frozen by freeze() (flow_stride doubles per particle), or null: every
  /// model at its elastic law (the state before any freeze, and the models without a flow).
  const double* frozen = nullptr;
};

/// Doubles per particle of the frozen plastic flow (the largest flow_width of the models:
/// Drucker-Prager's; as_solved checks it).
constexpr int flow_stride = 3;

/// True if a material of the scene has a plastic flow in the solve (model.hpp, FrozenFlow):
/// the same on every rank.
template <int dim>
bool has_frozen_flow(const std::vector<Material<dim>>& materials);

/// Freeze, per particle of a model with a plastic flow in the solve, its return mapping at
/// F_p(v) into `frozen`.
template <int dim>
void freeze(const ParticleLoop<dim>& loop, const double* local, double* frozen);

/// sum_p V_p psi(F_p(v)) over this rank's particles (+inf if a model that cannot invert gets
/// J <= 0: the line search then backs off), and if `stress` is not null, P(F_p(v)) (F_p^n)^T
/// per particle (nmat doubles): the matrix whose scatter is the gradient of that sum.
template <int dim>
double strain_energy(const ParticleLoop<dim>& loop, const double* local, double* stress);

/// Doubles per particle of the stored linearisation: the principal tangent at F_p(v)
/// (PrincipalTangent: U, W = F^n V, H, and the pairs' a, b), from which a Hessian action
/// rebuilds S = dP(dt G F^n) F^nT = U dP^(dt U^T G W) W^T: 33 doubles in 3-D rather than the 81
/// of the full dim^2 x dim^2 matrix (384 B less per particle; the action takes the same time,
/// measured: 3.6 ms per action for 32k particles either way).
template <int dim>
constexpr int tangent_width = 3 * dim * dim + dim * (dim - 1);

/// The linearisation at v: per particle the model's principal tangent at F_p(v) (made positive
/// semi-definite with `project_psd`), stored in `tangents` (tangent_width doubles each). If
/// `blocks` is not null, also the diagonal blocks of the stiffness: K_i[a][b] += factor V_p
/// sum_{j,l} T_p[(a,j),(b,l)] q_ip,j q_ip,l into `blocks`, a ghosted array of dim*dim doubles
/// per node (row-major a, b), with T_p the matrix vec(dP(dt G F^n) F^nT) = T_p vec(G).
template <int dim>
void linearize(const ParticleLoop<dim>& loop, const double* local, bool project_psd, double* tangents, double factor,
               double* blocks);

/// stress_p = dP(dt grad u_p F^n) F^nT for the direction u in `local`, from the stored tangents.
template <int dim>
void tangent_stress(const ParticleLoop<dim>& loop, const double* local, const double* tangents, double* stress);

/// The viscous part of the Kirchhoff stress at the step's start, tau(F^n, C^n) - tau(F^n, 0)
/// (treated explicitly: it is not part of the energy); true if any is non-zero on this rank.
template <int dim>
bool viscous_stress(const ParticleLoop<dim>& loop, double* stress);

}  // namespace firn::implicit
