// The implicit grid update: backward Euler on the grid velocities, solved matrix-free with
// PETSc SNES (Newton, line search on the energy) and KSP (CG by default) under the options
// prefix -implicit_ (docs/ARCHITECTURE.md, "The implicit update").
//
// A step minimises the incremental potential (Gast et al. 2015) over the velocities v_i of the
// nodes with mass:
//   E(v) = sum_i [1/2 m_i |v_i - v*_i|^2 + 1/2 c dt m_i |v_i|^2 - dt m_i g . v_i - dt f0_i . v_i]
//        + sum_p V_p psi_p(F_p(v)),      F_p(v) = (I + dt sum_i v_i q_ip^T) F_p^n,
// v* the P2G velocity, c physics.damping (the explicit step's 1 / (1 + c dt) drag), f0 the
// viscous force at the step's start (explicit), q_ip the weight gradient of the scheme's G2P
// (MLS: D^-1 w_ip (x_i - x_p); otherwise grad w_ip). Its gradient is the explicit residual
//   g_i = m_i (1 + c dt) v_i - m_i v*_i - dt m_i g - dt f0_i + dt sum_p V_p P_p(F_p(v)) F_p^nT q_ip,
// and its Hessian acts on a direction u as
//   (H u)_i = m_i (1 + c dt) u_i + dt sum_p V_p dP_p(dt grad u_p F_p^n) F_p^nT q_ip,
// a particle loop (gather grad u, stress differential, scatter), never assembled. Nodes without
// mass are identity rows (their velocity stays 0). Walls and colliders are linear constraints
// on the nodes they touch (sticky: all of v fixed; slip: the normal part fixed; separate: as
// slip where the predictor v* + dt g approaches the obstacle), applied as a projection to the
// residual, to every Krylov vector and to the preconditioner's output; after the solve the
// boundaries are applied as in the explicit step. Separate walls with friction add Coulomb
// friction to E, as a potential of the tangential slip bounded by friction x the normal impulse
// frozen at the predictor (ImplicitProblem::freeze). Plasticity and the fluid's F reset run
// after the solve, in G2P; Drucker-Prager's flow is inside the solve as well (freeze).
#pragma once

#include <petscdmda.h>
#include <petscsnes.h>

#include <memory>
#include <vector>

#include "firn/integrator.hpp"

namespace firn {

namespace implicit {
template <int dim>
struct ParticleLoop;
}

/// The incremental potential of one step on this grid, its gradient, its Hessian action and
/// the block-Jacobi preconditioner (the building blocks of the solve, and what the Taylor tests
/// check). Vectors hold dim values per owned node of the grid, in the grid's node order
/// (create_vector()).
template <int dim>
class ImplicitProblem {
 public:
  /// Collective: the unknowns' and the stiffness blocks' DMDAs, compatible with grid's.
  ImplicitProblem(Grid<dim>& grid, const ImplicitSpec& spec);
  ~ImplicitProblem();
  ImplicitProblem(const ImplicitProblem&) = delete;
  ImplicitProblem& operator=(const ImplicitProblem&) = delete;

  const Grid<dim>& grid() const { return grid_; }
  ::Vec create_vector() const;

  /// Collective: the step's P2G of mass and momentum (v* = p / m) and the viscous force.
  void begin_step(const StepInputs<dim>& in);
  /// The step size of the solve (a retry halves it): the constraints (from the predictor
  /// v* + dt g) and the momentum scale of the stopping test.
  void set_dt(double dt);
  double dt() const { return dt_; }

  /// The predictor v* + dt g (damped), made to satisfy the constraints: Newton's first iterate.
  void initial_guess(::Vec v) const;
  /// Freeze at v the plastic flow of the models that have one (Drucker-Prager: model.hpp,
  /// FrozenFlow) and the normal impulses of the contacts with friction: from then on E, its
  /// gradient and its Hessian are the step's with that return mapping and with Coulomb
  /// friction bounded by friction x that impulse. The first freeze after set_dt() takes the
  /// impulses at the predictor: the approach momentum the constraint removes from v plus the
  /// push of the stress at the unconstrained predictor v* + dt g (at a feasible predictor the
  /// stress would hold the whole step's approach as strain: 3x the load on a stiff block at
  /// 10x dt); later ones the reaction the constraint carries at v. Before the first freeze of a
  /// step every model is at its elastic law and the contacts are frictionless. True if any
  /// rank has such particles or contacts. Collective.
  bool freeze(::Vec v);
  /// E(v) up to a constant (+inf where a model that cannot invert gets J <= 0). Collective.
  double energy(::Vec v);
  /// g = grad E(v), projected (constrained components 0). Collective.
  void gradient(::Vec v, ::Vec g);
  /// The Hessian (and the preconditioner's blocks) at v; `project_psd`: the per-particle
  /// tangents made positive semi-definite (projected Newton). Collective.
  void linearize(::Vec v, bool project_psd);
  /// Hu = P H P u + (I - P) u with P the projection onto the unconstrained components: SPD
  /// where H is on the free components. Collective.
  void hessian(::Vec u, ::Vec Hu);
  /// z = B^-1 r with B the per-node dim x dim blocks of the projected Hessian (block Jacobi),
  /// or of the mass alone (implicit.preconditioner = "mass").
  void precondition(::Vec r, ::Vec z) const;
  /// u with its constrained components zeroed: a feasible direction.
  void project(::Vec u) const;
  /// The diagonal of the blocks (for -implicit_pc_type jacobi). Holds the stiffness only if
  /// the preconditioner is block_jacobi or want_diagonal() was called before linearize().
  void diagonal(::Vec d) const;
  /// Compute the stiffness blocks at every linearize() whatever the preconditioner: PETSc's
  /// own preconditioner (-implicit_pc_type other than shell) reads the operator's diagonal.
  void want_diagonal() { diagonal_wanted_ = true; }
  /// The stopping test's scale: sum_i m_i (|v*_i| + dt |g| + 1e-3 dx / dt), kg m/s.
  double momentum_scale() const { return momentum_scale_; }

  /// Collective: the solution into the grid's owned array (mass, velocity; FLIP: v* as the old
  /// velocity) with the boundaries applied; the grid is then ready for gather().
  void finish(::Vec v);

 private:
  struct Constraint {
    PetscInt node;     // index into grid.owned()
    Mat<dim> fixed;    // projection onto the constrained directions
    Vec<dim> target;   // the constrained part of the velocity
    bool friction;     // a separate wall with friction: Coulomb friction in the solve
    Vec<dim> normal;   // (friction only)
    double coefficient;
    Vec<dim> v_obstacle;
    double impulse = 0;                       // the frozen normal impulse (freeze), kg m/s
    Mat<dim> friction_block = Mat<dim>::Zero();  // the friction's Hessian at the linearisation
  };
  /// Grid owned array <- v (slots 1..dim; `free_part`: P v, the constrained components
  /// zeroed), then the ghosted array (gather).
  const double* spread(::Vec v, bool free_part = false);
  /// Scatter-add `stress_` as the force -sum_p V_p S_p q_ip into the owned array; returns it.
  const double* scatter_stress();
  void project(double* u) const;  // zero the constrained components
  implicit::ParticleLoop<dim> particle_loop() const;
  void predictor(::Vec v, bool feasible) const;  // initial_guess(), or without the constraints

  Grid<dim>& grid_;
  ImplicitSpec spec_;
  const StepInputs<dim>* in_ = nullptr;
  DM dm_ = nullptr, block_dm_ = nullptr;
  ::Vec block_local_ = nullptr, block_global_ = nullptr;
  double dt_ = 0, momentum_scale_ = 0;
  std::vector<double> mass_, vstar_, force0_;    // per owned node: m, v*, the viscous force
  std::vector<double> stress_, tangents_;        // per particle
  std::vector<double> frozen_;                   // per particle: the frozen plastic flow
  bool flow_frozen_ = false;
  bool diagonal_wanted_ = false;  // want_diagonal()
  std::vector<double> block_inverse_, block_diagonal_;  // per owned node
  std::vector<double> raw_gradient_;             // the last gradient before projection
  std::vector<Constraint> constraints_;
  ::Vec point_ = nullptr, scratch_ = nullptr;  // freeze()'s predictor and gradient
  bool impulses_frozen_ = false;               // freeze() ran since set_dt()
  double slip_floor_ = 0;                      // the friction's stick speed, m/s
};

/// The implicit integrator (time.integrator = "implicit"): SNES/KSP on an ImplicitProblem,
/// with the step retried at dt / 2 (up to implicit.max_retries) when Newton does not converge.
template <int dim>
std::unique_ptr<Integrator<dim>> make_implicit_integrator(MPI_Comm comm, const ImplicitSpec& spec);

}  // namespace firn
