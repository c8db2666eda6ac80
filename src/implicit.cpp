// The implicit update (implicit.hpp): the incremental potential on the grid (ImplicitProblem)
// and its solve with SNES/KSP (ImplicitIntegrator). The particle loops: implicit_particles.cpp.
#include "firn/implicit.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <string>

#include "firn/check_petsc.hpp"
#include "firn/timing.hpp"
#include "firn/transfer.hpp"
#include "implicit_particles.hpp"

namespace firn {

namespace {

/// A PETSc Vec's local array, restored on scope exit.
struct ReadArray {
  ::Vec v;
  const double* a = nullptr;
  explicit ReadArray(::Vec x) : v(x) { FIRN_PETSC(VecGetArrayRead(v, &a)); }
  ~ReadArray() { VecRestoreArrayRead(v, &a); }
};
struct WriteArray {
  ::Vec v;
  double* a = nullptr;
  explicit WriteArray(::Vec x) : v(x) { FIRN_PETSC(VecGetArray(v, &a)); }
  ~WriteArray() { VecRestoreArray(v, &a); }
};

/// Orthonormal basis update: adds n to the constrained directions Q Q^T unless it is already
/// (nearly) in their span.
template <int dim>
void add_direction(Mat<dim>& fixed, const Vec<dim>& n) {
  const Vec<dim> r = n - fixed * n;
  const double len = r.norm();
  if (len > 1e-6) fixed += (r / len) * (r / len).transpose();
}

/// Coulomb friction at a contact as a potential of the tangential slip w (the node's velocity
/// relative to the obstacle, projected on the free directions `free`): D(w) = bound f(|w|),
/// bound = friction x the frozen normal impulse, f(s) = s - eps/2 beyond eps, s^2 / (2 eps)
/// below (smoothed stick, as IPC's lagged friction, Li et al. 2020). Its gradient, the friction
/// impulse bound min(|w|/eps, 1) w/|w|, never exceeds the bound; its Hessian is positive
/// semi-definite and node-local (so the block preconditioner holds it whole).
template <int dim>
struct FrictionPotential {
  double energy;
  Vec<dim> gradient;
  Mat<dim> hessian;
};
template <int dim>
FrictionPotential<dim> friction_potential(const Vec<dim>& w, const Mat<dim>& free, double bound, double eps) {
  const double s = w.norm();
  if (s < eps) return {bound * s * s / (2 * eps), (bound / eps) * w, (bound / eps) * free};
  const Vec<dim> t = w / s;
  return {bound * (s - 0.5 * eps), bound * t, (bound / s) * (free - t * t.transpose())};
}

/// The tangential slip of contact c (ImplicitProblem::Constraint) at the velocities v.
template <int dim, class Contact>
Vec<dim> slip_at(const Contact& c, const double* v) {
  return (Mat<dim>::Identity() - c.fixed) * (Eigen::Map<const Vec<dim>>(v + dim * c.node) - c.v_obstacle);
}
/// The friction potential of contact c at the velocities v.
template <int dim, class Contact>
FrictionPotential<dim> friction_at(const Contact& c, const double* v, double eps) {
  return friction_potential<dim>(slip_at<dim>(c, v), Mat<dim>::Identity() - c.fixed, c.coefficient * c.impulse, eps);
}

}  // namespace

// --- ImplicitProblem ------------------------------------------------------------------------

template <int dim>
ImplicitProblem<dim>::ImplicitProblem(Grid<dim>& grid, const ImplicitSpec& spec) : grid_(grid), spec_(spec) {
  FIRN_PETSC(DMDACreateCompatibleDMDA(grid.dm(), dim, &dm_));
  FIRN_PETSC(DMDACreateCompatibleDMDA(grid.dm(), dim * dim, &block_dm_));
  FIRN_PETSC(DMCreateLocalVector(block_dm_, &block_local_));
  FIRN_PETSC(DMCreateGlobalVector(block_dm_, &block_global_));
}

template <int dim>
ImplicitProblem<dim>::~ImplicitProblem() {
  VecDestroy(&point_);
  VecDestroy(&scratch_);
  VecDestroy(&block_local_);
  VecDestroy(&block_global_);
  DMDestroy(&block_dm_);
  DMDestroy(&dm_);
}

template <int dim>
::Vec ImplicitProblem<dim>::create_vector() const {
  ::Vec v = nullptr;
  FIRN_PETSC(DMCreateGlobalVector(dm_, &v));
  return v;
}

template <int dim>
void ImplicitProblem<dim>::begin_step(const StepInputs<dim>& in) {
  static const PetscLogEvent p2g_event = register_log_event("FirnP2G");
  static const PetscLogEvent scatter_event = register_log_event("FirnScatterAdd");
  in_ = &in;
  const std::size_t n = in.particles.size();
  stress_.resize(dim * dim * n);
  tangents_.resize(implicit::tangent_width<dim> * n);
  frozen_.resize(implicit::flow_stride * n);
  flow_frozen_ = false;
  const PetscInt nodes = grid_.owned().count();
  const int dof = grid_.dof();
  mass_.assign(nodes, 0.0);
  vstar_.assign(dim * nodes, 0.0);
  force0_.assign(dim * nodes, 0.0);
  raw_gradient_.assign(dim * nodes, 0.0);
  block_inverse_.assign(dim * dim * nodes, 0.0);
  block_diagonal_.assign(dim * nodes, 1.0);
  {
    LogScope scope(p2g_event);
    p2g_inertia<dim>(in.particles, in.materials, in.transfer, grid_, grid_.begin_p2g());
  }
  const double* owned;
  {
    LogScope scope(scatter_event);
    owned = grid_.scatter_add();
  }
  for (PetscInt k = 0; k < nodes; ++k) {
    const double m = owned[std::ptrdiff_t(k) * dof];
    mass_[k] = m;
    if (m > 0)
      for (int i = 0; i < dim; ++i) vstar_[dim * k + i] = owned[std::ptrdiff_t(k) * dof + 1 + i] / m;
  }
  // The viscous force at the step's start (explicit; every rank takes part in the scatter).
  const implicit::ParticleLoop<dim> loop{in.particles, in.materials, in.transfer.scheme, grid_, in.dt};
  int any = implicit::viscous_stress(loop, stress_.data()) ? 1 : 0;
  FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, &any, 1, MPI_INT, MPI_MAX, grid_.comm()));
  if (any) {
    const double* f = scatter_stress();
    for (PetscInt k = 0; k < nodes; ++k)
      for (int i = 0; i < dim; ++i) force0_[dim * k + i] = f[std::ptrdiff_t(k) * dof + 1 + i];
  }
}

template <int dim>
void ImplicitProblem<dim>::set_dt(double dt) {
  dt_ = dt;
  const StepInputs<dim>& in = *in_;
  const double drag = 1.0 / (1.0 + in.damping * dt);
  // The constraints, from the contacts the explicit step would apply, at the predictor.
  constraints_.clear();
  const PetscInt nodes = grid_.owned().count();
  std::vector<int> slot(nodes, -1);
  // Slot 0 of the owned array gets the mass back (the scatters of a solve overwrite it): the
  // boundaries look for it.
  double* owned = grid_.owned_array();
  for (PetscInt k = 0; k < nodes; ++k) owned[std::ptrdiff_t(k) * grid_.dof()] = mass_[k];
  in.boundaries.for_each_contact(
      grid_, grid_.owned(), owned, in.time,
      [&](PetscInt k, const Vec<dim>& n, WallType type, double friction, const Vec<dim>& v_obstacle) {
        if (slot[k] < 0) {
          slot[k] = int(constraints_.size());
          Constraint c{k, Mat<dim>::Zero(), Vec<dim>::Zero(), false, Vec<dim>::Zero(), 0.0, Vec<dim>::Zero()};
          c.target = (Eigen::Map<const Vec<dim>>(&vstar_[dim * k]) + dt * in.gravity) * drag;  // the predictor
          constraints_.push_back(c);
        }
        Constraint& c = constraints_[slot[k]];
        const double approach = (c.target - v_obstacle).dot(n);
        if (type == WallType::separate && approach >= 0) return;  // moving away: no constraint
        if (type == WallType::sticky) {
          c.fixed = Mat<dim>::Identity();
        } else {
          add_direction<dim>(c.fixed, n);
        }
        if (type == WallType::separate && friction > 0) {
          c.friction = true;
          c.normal = n;
          c.coefficient = friction;
          c.v_obstacle = v_obstacle;
        }
        c.target = collide<dim>(c.target, n, type == WallType::separate ? WallType::slip : type, 0.0, v_obstacle);
      });
  // Keep the nodes whose constraint is active; the target is its constrained part.
  std::size_t kept = 0;
  for (Constraint& c : constraints_)
    if (c.fixed.squaredNorm() > 0) {
      c.target = c.fixed * c.target;
      constraints_[kept++] = c;
    }
  constraints_.resize(kept);

  double scale = 0;
  const double g = in.gravity.norm(), floor = 1e-3 * grid_.dx() / dt;
  // The friction's stick: a slip below 3/1000 of a cell per step (finish() stops it where the
  // friction can). Measured at 10x the explicit dt: 1/1000 took Newton 1.3-1.6x the iterations
  // and retried steps; 1/100 let the inclined-plane block run 2.4 % ahead of Coulomb's law.
  slip_floor_ = 3 * floor;
  impulses_frozen_ = false;
  for (PetscInt k = 0; k < nodes; ++k)
    if (mass_[k] > 0) scale += mass_[k] * (Eigen::Map<const Vec<dim>>(&vstar_[dim * k]).norm() + dt * g + floor);
  FIRN_MPI(MPI_Allreduce(&scale, &momentum_scale_, 1, MPI_DOUBLE, MPI_SUM, grid_.comm()));
}

template <int dim>
void ImplicitProblem<dim>::project(double* u) const {
  for (const Constraint& c : constraints_) {
    Eigen::Map<Vec<dim>> x(u + dim * c.node);
    x -= c.fixed * x;
  }
}

template <int dim>
void ImplicitProblem<dim>::project(::Vec u) const {
  WriteArray x(u);
  project(x.a);
}

template <int dim>
void ImplicitProblem<dim>::initial_guess(::Vec v) const {
  predictor(v, true);
}

template <int dim>
void ImplicitProblem<dim>::predictor(::Vec v, bool feasible) const {
  const StepInputs<dim>& in = *in_;
  const double drag = 1.0 / (1.0 + in.damping * dt_);
  WriteArray x(v);
  for (std::size_t k = 0; k < mass_.size(); ++k) {
    Eigen::Map<Vec<dim>> vk(x.a + dim * k);
    vk = mass_[k] > 0 ? Vec<dim>((Eigen::Map<const Vec<dim>>(&vstar_[dim * k]) + dt_ * in.gravity) * drag)
                      : Vec<dim>::Zero();
  }
  if (feasible)
    for (const Constraint& c : constraints_) {
      Eigen::Map<Vec<dim>> vk(x.a + dim * c.node);
      vk += c.target - c.fixed * vk;
    }
}

template <int dim>
implicit::ParticleLoop<dim> ImplicitProblem<dim>::particle_loop() const {
  const StepInputs<dim>& in = *in_;
  return {in.particles, in.materials, in.transfer.scheme, grid_, dt_, flow_frozen_ ? frozen_.data() : nullptr};
}

template <int dim>
bool ImplicitProblem<dim>::freeze(::Vec v) {
  const StepInputs<dim>& in = *in_;
  const bool flow = implicit::has_frozen_flow(in.materials);  // (the scene's: no MPI call)
  if (flow) {
    implicit::freeze(particle_loop(), spread(v), frozen_.data());
    grid_.end_g2p();
    flow_frozen_ = true;
  }
  int friction = 0;
  for (const Constraint& c : constraints_) friction |= c.friction ? 1 : 0;
  FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, &friction, 1, MPI_INT, MPI_MAX, grid_.comm()));
  if (friction) {  // the normal impulses of the contacts (every rank takes part)
    if (!point_) point_ = create_vector(), scratch_ = create_vector();
    const bool first = !impulses_frozen_;
    if (first) predictor(point_, false);
    gradient(first ? point_ : v, scratch_);
    ReadArray at(v), pred(point_);
    for (Constraint& c : constraints_) {
      if (!c.friction) continue;
      double impulse = c.normal.dot(Eigen::Map<const Vec<dim>>(&raw_gradient_[dim * c.node]));
      if (first)  // + the approach momentum the constraint removes
        impulse += mass_[c.node] * c.normal.dot(Eigen::Map<const Vec<dim>>(at.a + dim * c.node) -
                                                Eigen::Map<const Vec<dim>>(pred.a + dim * c.node));
      c.impulse = std::max(0.0, impulse);
    }
    impulses_frozen_ = true;
  }
  return flow || friction;
}

template <int dim>
const double* ImplicitProblem<dim>::spread(::Vec v, bool free_part) {
  const int dof = grid_.dof();
  double* owned = grid_.owned_array();
  {
    ReadArray x(v);
    for (std::size_t k = 0; k < mass_.size(); ++k)
      for (int i = 0; i < dim; ++i) owned[std::ptrdiff_t(k) * dof + 1 + i] = x.a[dim * k + i];
  }
  if (free_part)
    for (const Constraint& c : constraints_) {
      Eigen::Map<Vec<dim>> vk(owned + std::ptrdiff_t(c.node) * dof + 1);
      vk -= c.fixed * vk;
    }
  return grid_.gather();
}

template <int dim>
const double* ImplicitProblem<dim>::scatter_stress() {
  P2GForce force;
  force.stress = stress_.data();
  force.slot = 1;
  p2g_force<dim>(in_->particles, in_->materials, in_->transfer, force, grid_, grid_.begin_p2g());
  return grid_.scatter_add();
}

template <int dim>
double ImplicitProblem<dim>::energy(::Vec v) {
  static const PetscLogEvent event = register_log_event("FirnImplicitEnergy");
  LogScope scope(event);
  const StepInputs<dim>& in = *in_;
  const implicit::ParticleLoop<dim> loop = particle_loop();
  double e = implicit::strain_energy(loop, spread(v), nullptr);
  grid_.end_g2p();
  const double damped = 1.0 + in.damping * dt_;
  ReadArray x(v);
  for (std::size_t k = 0; k < mass_.size(); ++k) {
    const Eigen::Map<const Vec<dim>> vk(x.a + dim * k), vs(&vstar_[dim * k]), f0(&force0_[dim * k]);
    const double m = mass_[k];
    if (m > 0)
      e += 0.5 * m * damped * vk.squaredNorm() - m * vs.dot(vk) - dt_ * (m * in.gravity + f0).dot(vk);
    else
      e += 0.5 * vk.squaredNorm();
  }
  for (const Constraint& c : constraints_)
    if (c.friction && c.impulse > 0) e += friction_at<dim>(c, x.a, slip_floor_).energy;
  FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, &e, 1, MPI_DOUBLE, MPI_SUM, grid_.comm()));
  return e;  // a sum with +inf stays +inf
}

template <int dim>
void ImplicitProblem<dim>::gradient(::Vec v, ::Vec g) {
  static const PetscLogEvent event = register_log_event("FirnImplicitResidual");
  LogScope scope(event);
  const StepInputs<dim>& in = *in_;
  const implicit::ParticleLoop<dim> loop = particle_loop();
  implicit::strain_energy(loop, spread(v), stress_.data());
  grid_.end_g2p();
  const double* f = scatter_stress();  // -sum_p V_p P F^nT q
  const int dof = grid_.dof();
  const double damped = 1.0 + in.damping * dt_;
  ReadArray x(v);
  WriteArray r(g);
  for (std::size_t k = 0; k < mass_.size(); ++k) {
    const Eigen::Map<const Vec<dim>> vk(x.a + dim * k), vs(&vstar_[dim * k]), f0(&force0_[dim * k]),
        fk(f + std::ptrdiff_t(k) * dof + 1);
    Eigen::Map<Vec<dim>> gk(r.a + dim * k);
    const double m = mass_[k];
    if (m > 0)
      gk = m * damped * vk - m * vs - dt_ * (m * in.gravity + f0 + fk);
    else
      gk = vk;
  }
  for (const Constraint& c : constraints_)
    if (c.friction && c.impulse > 0) Eigen::Map<Vec<dim>>(r.a + dim * c.node) += friction_at<dim>(c, x.a, slip_floor_).gradient;
  std::copy(r.a, r.a + raw_gradient_.size(), raw_gradient_.begin());
  project(r.a);
}

template <int dim>
void ImplicitProblem<dim>::linearize(::Vec v, bool project_psd) {
  static const PetscLogEvent event = register_log_event("FirnImplicitPCSetUp");
  LogScope scope(event);
  constexpr int nm = dim * dim;
  const StepInputs<dim>& in = *in_;
  const implicit::ParticleLoop<dim> loop = particle_loop();
  // The tangents, and the preconditioner's blocks: m (1 + c dt) I (+ the stiffness's diagonal
  // blocks, summed over ranks).
  const bool with_blocks = spec_.preconditioner == ImplicitPreconditioner::block_jacobi || diagonal_wanted_;
  FIRN_PETSC(VecZeroEntries(block_local_));
  {
    WriteArray local(block_local_);
    implicit::linearize(loop, spread(v), project_psd, tangents_.data(), dt_, with_blocks ? local.a : nullptr);
  }
  grid_.end_g2p();
  const PetscInt nodes = grid_.owned().count();
  const double damped = 1.0 + in.damping * dt_;
  std::vector<double> blocks(nm * nodes, 0.0);
  if (with_blocks) {
    FIRN_PETSC(VecZeroEntries(block_global_));
    FIRN_PETSC(DMLocalToGlobalBegin(block_dm_, block_local_, ADD_VALUES, block_global_));
    FIRN_PETSC(DMLocalToGlobalEnd(block_dm_, block_local_, ADD_VALUES, block_global_));
    ReadArray global(block_global_);
    std::copy(global.a, global.a + blocks.size(), blocks.begin());
  }
  std::vector<const Constraint*> constraint_of(nodes, nullptr);
  {
    ReadArray x(v);
    for (Constraint& c : constraints_) {
      c.friction_block = c.friction && c.impulse > 0 ? friction_at<dim>(c, x.a, slip_floor_).hessian : Mat<dim>::Zero();
      constraint_of[c.node] = &c;
    }
  }
  for (PetscInt k = 0; k < nodes; ++k) {
    Eigen::Map<Eigen::Matrix<double, dim, dim, Eigen::RowMajor>> K(&blocks[nm * k]);
    if (mass_[k] > 0) {
      K += mass_[k] * damped * Mat<dim>::Identity();
    } else {
      K = Mat<dim>::Identity();
    }
    Mat<dim> B = K;
    if (const Constraint* c = constraint_of[k]) {
      const Mat<dim> free = Mat<dim>::Identity() - c->fixed;
      B = free * (B + c->friction_block) * free + c->fixed;
    }
    Eigen::Map<Mat<dim>> inverse(&block_inverse_[nm * k]);
    inverse = B.inverse();
    Eigen::Map<Vec<dim>> diagonal(&block_diagonal_[dim * k]);
    diagonal = B.diagonal();
  }
}

template <int dim>
void ImplicitProblem<dim>::hessian(::Vec u, ::Vec Hu) {
  static const PetscLogEvent event = register_log_event("FirnImplicitHessian");
  LogScope scope(event);
  const StepInputs<dim>& in = *in_;
  const implicit::ParticleLoop<dim> loop = particle_loop();
  // P u into the grid (the constrained part is added back as identity below).
  implicit::tangent_stress(loop, spread(u, true), tangents_.data(), stress_.data());
  grid_.end_g2p();
  const double* f = scatter_stress();
  const int dof = grid_.dof();
  const double damped = 1.0 + in.damping * dt_;
  ReadArray x(u);
  WriteArray y(Hu);
  for (std::size_t k = 0; k < mass_.size(); ++k) {
    const Eigen::Map<const Vec<dim>> uk(x.a + dim * k), fk(f + std::ptrdiff_t(k) * dof + 1);
    Eigen::Map<Vec<dim>> yk(y.a + dim * k);
    yk = mass_[k] > 0 ? Vec<dim>(mass_[k] * damped * uk - dt_ * fk) : Vec<dim>(uk);
  }
  for (const Constraint& c : constraints_) {  // (nodes with constraints have mass)
    const Eigen::Map<const Vec<dim>> uk(x.a + dim * c.node), fk(f + std::ptrdiff_t(c.node) * dof + 1);
    const Mat<dim> free = Mat<dim>::Identity() - c.fixed;
    Eigen::Map<Vec<dim>>(y.a + dim * c.node) =
        free * (mass_[c.node] * damped * (free * uk) - dt_ * fk + c.friction_block * (free * uk)) + c.fixed * uk;
  }
}

template <int dim>
void ImplicitProblem<dim>::precondition(::Vec r, ::Vec z) const {
  ReadArray x(r);
  WriteArray y(z);
  for (std::size_t k = 0; k < mass_.size(); ++k)
    Eigen::Map<Vec<dim>>(y.a + dim * k) =
        Eigen::Map<const Mat<dim>>(&block_inverse_[dim * dim * k]) * Eigen::Map<const Vec<dim>>(x.a + dim * k);
}

template <int dim>
void ImplicitProblem<dim>::diagonal(::Vec d) const {
  WriteArray y(d);
  std::copy(block_diagonal_.begin(), block_diagonal_.end(), y.a);
}

template <int dim>
void ImplicitProblem<dim>::finish(::Vec v) {
  const StepInputs<dim>& in = *in_;
  const int dof = grid_.dof();
  const bool flip = in.transfer.scheme == Transfer::flip;
  double* owned = grid_.owned_array();
  {
    ReadArray x(v);
    for (std::size_t k = 0; k < mass_.size(); ++k) {
      double* node = owned + std::ptrdiff_t(k) * dof;
      node[0] = mass_[k];
      for (int i = 0; i < dim; ++i) {
        node[1 + i] = mass_[k] > 0 ? x.a[dim * k + i] : 0.0;
        if (flip) node[1 + dim + i] = vstar_[dim * k + i];
      }
    }
  }
  // The friction of separate walls was in the solve, with a smoothed stick (friction_potential):
  // a node that slips slower than the stick's speed is stopped, as the explicit step's collide()
  // would, if the friction left over (bound - the solve's friction impulse) can take its
  // tangential momentum. The walls' normal speeds are 0 here, so apply() adds no friction.
  {
    ReadArray x(v);
    for (const Constraint& c : constraints_) {
      if (!c.friction || c.impulse <= 0 || mass_[c.node] <= 0) continue;
      const Vec<dim> slip = slip_at<dim>(c, x.a);
      const double left = c.coefficient * c.impulse - friction_at<dim>(c, x.a, slip_floor_).gradient.norm();
      if (slip.norm() < slip_floor_ && mass_[c.node] * slip.norm() <= left)
        Eigen::Map<Vec<dim>>(owned + std::ptrdiff_t(c.node) * dof + 1) -= slip;
    }
  }
  in.boundaries.apply(grid_, owned, in.time);
}

template class ImplicitProblem<2>;
template class ImplicitProblem<3>;

// --- The solver --------------------------------------------------------------------------------

namespace {

/// Run a PETSc callback's body; an exception becomes an error code (PETSc prints the trace).
template <class F>
PetscErrorCode guarded(F&& f) {
  try {
    f();
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "firn: %s\n", e.what());
    return PETSC_ERR_LIB;
  }
}

template <int dim>
class ImplicitIntegrator final : public Integrator<dim> {
 public:
  ImplicitIntegrator(MPI_Comm comm, const ImplicitSpec& spec) : comm_(comm), spec_(spec) {
    FIRN_PETSC(SNESCreate(comm, &snes_));
    FIRN_PETSC(SNESSetOptionsPrefix(snes_, "implicit_"));
    FIRN_PETSC(SNESSetType(snes_, SNESNEWTONLS));
    FIRN_PETSC(SNESSetTolerances(snes_, PETSC_DEFAULT, PETSC_DEFAULT, PETSC_DEFAULT, spec.max_newton, PETSC_DEFAULT));
    KSP ksp;
    FIRN_PETSC(SNESGetKSP(snes_, &ksp));
    FIRN_PETSC(KSPSetType(ksp, KSPCG));
    FIRN_PETSC(KSPSetTolerances(ksp, 1e-4, PETSC_DEFAULT, PETSC_DEFAULT, PETSC_DEFAULT));
    PC pc;
    FIRN_PETSC(KSPGetPC(ksp, &pc));
    FIRN_PETSC(PCSetType(pc, PCSHELL));
    FIRN_PETSC(SNESSetConvergenceTest(snes_, converged, this, nullptr));
    FIRN_PETSC(SNESSetFromOptions(snes_));
    // Viewers PETSc reads only when a solve ends: queried now, so that the check for unknown
    // options (src/main.cpp) accepts them.
    for (const char* name : {"-snes_converged_reason", "-snes_view", "-snes_view_pre", "-snes_view_solution",
                             "-ksp_converged_reason", "-ksp_view", "-ksp_view_pre", "-ksp_view_solution",
                             "-ksp_view_rhs", "-ksp_view_mat", "-ksp_view_eigenvalues", "-ksp_converged_rate"}) {
      PetscBool present = PETSC_FALSE;
      FIRN_PETSC(PetscOptionsHasName(nullptr, "implicit_", name, &present));
    }
    PetscBool psd = PETSC_TRUE;
    FIRN_PETSC(PetscOptionsGetBool(nullptr, "implicit_", "-projected_newton", &psd, nullptr));
    project_psd_ = psd;
  }
  ~ImplicitIntegrator() override {
    MatDestroy(&hessian_);
    VecDestroy(&v_);
    VecDestroy(&r_);
    SNESDestroy(&snes_);
  }

  bool wave_speed_limited() const override { return false; }
  std::vector<std::string> diagnostics_columns() const override {
    return {"newton_iterations", "krylov_iterations", "retries"};
  }
  std::vector<double> take_diagnostics() override {
    std::vector<double> d = {double(newton_), double(krylov_), double(retries_)};
    newton_ = krylov_ = retries_ = 0;
    return d;
  }

  double update_grid(const StepInputs<dim>& in, Grid<dim>& grid) override {
    static const PetscLogEvent solve_event = register_log_event("FirnImplicitSolve");
    // A new split (domain.rebalance_interval) builds a new grid, often at the old one's address
    // and with its DM's: only the serial number tells them apart.
    if (!problem_ || grid.serial() != grid_serial_) rebuild(grid);
    problem_->begin_step(in);
    double dt = in.dt;
    for (int attempt = 0;; ++attempt) {
      problem_->set_dt(dt);
      problem_->initial_guess(v_);
      SNESConvergedReason reason;
      PetscInt its = 0;  // Newton iterations of this attempt, over its solves
      {
        LogScope scope(solve_event);
        solve(reason, its);
      }
      if (reason > 0) break;
      PetscReal fnorm = 0;
      FIRN_PETSC(SNESGetFunctionNorm(snes_, &fnorm));
      if (attempt == spec_.max_retries) {
        char text[512];
        std::snprintf(text, sizeof text,
                      "step %ld, time %.6g s: the implicit solve did not converge at dt %.3g s after %d halving(s) "
                      "of the step (%s after %ld Newton iteration(s); residual %.3e kg m/s, tolerance %.3e kg m/s). "
                      "Try a smaller time.dt_max, a larger implicit.max_newton or implicit.max_retries, or "
                      "-implicit_snes_monitor to see the iterations.",
                      in.step, in.time, dt, attempt, SNESConvergedReasons[reason], long(its), double(fnorm),
                      spec_.tolerance * problem_->momentum_scale());
        throw StepFailure(text);
      }
      ++retries_;
      dt *= 0.5;
    }
    problem_->finish(v_);
    return dt;
  }

 private:
  /// One attempt's solve from v_, with the lagged quantities (ImplicitProblem::freeze):
  /// Drucker-Prager's cone radius and the normal impulses that bound the walls' friction. They
  /// are frozen at the predictor and SNES minimises the step's energy with them; then frozen
  /// again at the solution and solved again, implicit.lagged_solves solves in all, fewer if one
  /// starts converged (0 iterations: the frozen quantities hold at their own solution). Each
  /// solve has max_it (implicit.max_newton) Newton iterations. Measured at 10x the explicit dt
  /// (tests/implicit_cli.py), 1 solve against 2: a column collapse's runout -18 to -24 % against
  /// +5 % of the explicit run's, the snowball's mean Jp +35 % against -9 %: the impulses at the
  /// predictor overestimate the friction; the second solve's come from the contact's reaction.
  void solve(SNESConvergedReason& reason, PetscInt& its) {
    const bool lagged = problem_->freeze(v_);
    for (int pass = 1;; ++pass) {
      FIRN_PETSC(SNESSolve(snes_, nullptr, v_));
      FIRN_PETSC(SNESGetConvergedReason(snes_, &reason));
      PetscInt n = 0, lits = 0;
      FIRN_PETSC(SNESGetIterationNumber(snes_, &n));
      FIRN_PETSC(SNESGetLinearSolveIterations(snes_, &lits));
      its += n;
      newton_ += n;
      krylov_ += lits;
      if (reason <= 0 || !lagged || n == 0 || pass == spec_.lagged_solves) break;
      problem_->freeze(v_);
    }
  }

  void rebuild(Grid<dim>& grid) {
    MatDestroy(&hessian_);
    VecDestroy(&v_);
    VecDestroy(&r_);
    if (problem_) FIRN_PETSC(SNESReset(snes_));
    problem_ = std::make_unique<ImplicitProblem<dim>>(grid, spec_);
    grid_serial_ = grid.serial();
    v_ = problem_->create_vector();
    FIRN_PETSC(VecDuplicate(v_, &r_));
    PetscInt n = 0, N = 0;
    FIRN_PETSC(VecGetLocalSize(v_, &n));
    FIRN_PETSC(VecGetSize(v_, &N));
    FIRN_PETSC(MatCreateShell(comm_, n, n, N, N, this, &hessian_));
    FIRN_PETSC(MatShellSetOperation(hessian_, MATOP_MULT, reinterpret_cast<void (*)(void)>(mult)));
    FIRN_PETSC(MatShellSetOperation(hessian_, MATOP_GET_DIAGONAL, reinterpret_cast<void (*)(void)>(get_diagonal)));
    FIRN_PETSC(MatSetOption(hessian_, MAT_SYMMETRIC, PETSC_TRUE));
    FIRN_PETSC(SNESSetObjective(snes_, objective, this));
    FIRN_PETSC(SNESSetFunction(snes_, r_, function, this));
    FIRN_PETSC(SNESSetJacobian(snes_, hessian_, hessian_, jacobian, this));
    KSP ksp;
    PC pc;
    FIRN_PETSC(SNESGetKSP(snes_, &ksp));
    FIRN_PETSC(KSPGetPC(ksp, &pc));
    PetscBool shell = PETSC_FALSE;
    FIRN_PETSC(PetscObjectTypeCompare(reinterpret_cast<PetscObject>(pc), PCSHELL, &shell));
    if (shell) {
      FIRN_PETSC(PCShellSetContext(pc, this));
      FIRN_PETSC(PCShellSetApply(pc, apply_pc));
      FIRN_PETSC(PCShellSetName(pc, spec_.preconditioner == ImplicitPreconditioner::mass
                                        ? "firn Jacobi on the mass (implicit.preconditioner = mass)"
                                        : "firn block Jacobi (mass + stiffness per node)"));
    } else {
      problem_->want_diagonal();  // PETSc's preconditioner may read MATOP_GET_DIAGONAL
    }
  }

  static ImplicitIntegrator* self(void* ctx) { return static_cast<ImplicitIntegrator*>(ctx); }
  static PetscErrorCode objective(SNES, ::Vec x, PetscReal* e, void* ctx) {
    return guarded([&] { *e = self(ctx)->problem_->energy(x); });
  }
  static PetscErrorCode function(SNES, ::Vec x, ::Vec f, void* ctx) {
    return guarded([&] { self(ctx)->problem_->gradient(x, f); });
  }
  static PetscErrorCode jacobian(SNES, ::Vec x, ::Mat, ::Mat, void* ctx) {
    return guarded([&] { self(ctx)->problem_->linearize(x, self(ctx)->project_psd_); });
  }
  static PetscErrorCode mult(::Mat A, ::Vec u, ::Vec y) {
    void* ctx = nullptr;
    PetscCall(MatShellGetContext(A, &ctx));
    return guarded([&] { self(ctx)->problem_->hessian(u, y); });
  }
  static PetscErrorCode get_diagonal(::Mat A, ::Vec d) {
    void* ctx = nullptr;
    PetscCall(MatShellGetContext(A, &ctx));
    return guarded([&] { self(ctx)->problem_->diagonal(d); });
  }
  static PetscErrorCode apply_pc(PC pc, ::Vec r, ::Vec z) {
    void* ctx = nullptr;
    PetscCall(PCShellGetContext(pc, &ctx));
    return guarded([&] { self(ctx)->problem_->precondition(r, z); });
  }
  /// Converged when |g| <= implicit.tolerance x the momentum scale (or by PETSc's own tests,
  /// which -implicit_snes_rtol/atol/stol/max_it set).
  static PetscErrorCode converged(SNES snes, PetscInt it, PetscReal xnorm, PetscReal snorm, PetscReal fnorm,
                                  SNESConvergedReason* reason, void* ctx) {
    PetscCall(SNESConvergedDefault(snes, it, xnorm, snorm, fnorm, reason, nullptr));
    ImplicitIntegrator* me = self(ctx);
    if (*reason == SNES_CONVERGED_ITERATING && fnorm <= me->spec_.tolerance * me->problem_->momentum_scale())
      *reason = SNES_CONVERGED_FNORM_ABS;
    return 0;
  }

  MPI_Comm comm_;
  ImplicitSpec spec_;
  SNES snes_ = nullptr;
  ::Mat hessian_ = nullptr;
  ::Vec v_ = nullptr, r_ = nullptr;
  std::uint64_t grid_serial_ = 0;  // Grid::serial() of the grid problem_ was built for
  std::unique_ptr<ImplicitProblem<dim>> problem_;
  bool project_psd_ = true;
  long newton_ = 0, krylov_ = 0, retries_ = 0;
};

}  // namespace

template <int dim>
std::unique_ptr<Integrator<dim>> make_implicit_integrator(MPI_Comm comm, const ImplicitSpec& spec) {
  return std::make_unique<ImplicitIntegrator<dim>>(comm, spec);
}

template std::unique_ptr<Integrator<2>> make_implicit_integrator<2>(MPI_Comm, const ImplicitSpec&);
template std::unique_ptr<Integrator<3>> make_implicit_integrator<3>(MPI_Comm, const ImplicitSpec&);

}  // namespace firn
