// The implicit update's building blocks (ImplicitProblem, firn/implicit.hpp) on 1 and 3 ranks:
// Taylor tests of the incremental potential E, its gradient and its Hessian action for every
// material model, the projected (PSD) tangent, and the constraints of walls.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>

#include "firn/implicit.hpp"
#include "firn/check_petsc.hpp"
#include "test_support.hpp"

using namespace firn;

namespace {

/// A block thrown at the sticky floor and the slip wall x_lower, through a slip disk (the model
/// and its stiffness are set by each test: youngs_modulus is not a fluid's key).
const char* thrown_2d = R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [0.6, 0.4]
cell_size = 0.02
boundary = "slip"
[domain.faces.y_lower]
boundary = "sticky"
[time]
end = 1.0
dt = 2e-3
integrator = "implicit"
[physics]
gravity = [0.0, -9.81]
[materials.m]
model = "neo_hookean"
[[bodies]]
material = "m"
shape = "box"
lower = [0.05, 0.03]
upper = [0.25, 0.15]
particles_per_cell = 4
velocity = [-1.0, -1.5]
[[colliders]]
shape = "sphere"
center = [0.4, 0.0]
radius = 0.1
boundary = "slip"
[output]
directory = "unused"
)";

/// A deterministic pseudo-random value per (global node, component): the same on any rank count.
double node_random(std::uint64_t node, int component, std::uint64_t seed) {
  std::uint64_t z = node * 0x9E3779B97F4A7C15ull + std::uint64_t(component) * 0xBF58476D1CE4E5B9ull + seed;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return double(z >> 11) / double(1ull << 53) * 2 - 1;
}

/// A random direction on the grid's owned nodes with mass, with amplitude `amplitude` m/s.
template <int dim>
void random_direction(const Grid<dim>& grid, const std::vector<double>& mass, std::uint64_t seed, double amplitude,
                      ::Vec u) {
  double* a = nullptr;
  FIRN_PETSC(VecGetArray(u, &a));
  const NodeBox& box = grid.owned();
  PetscInt k = 0;
  for (PetscInt z = box.start[2]; z < box.start[2] + box.size[2]; ++z)
    for (PetscInt y = box.start[1]; y < box.start[1] + box.size[1]; ++y)
      for (PetscInt x = box.start[0]; x < box.start[0] + box.size[0]; ++x, ++k) {
        const std::uint64_t global = std::uint64_t((z * grid.nodes()[1] + y) * grid.nodes()[0] + x);
        for (int i = 0; i < dim; ++i) a[dim * k + i] = mass[k] > 0 ? amplitude * node_random(global, i, seed) : 0.0;
      }
  FIRN_PETSC(VecRestoreArray(u, &a));
}

double dot(::Vec a, ::Vec b) {
  PetscScalar d = 0;
  FIRN_PETSC(VecDot(a, b, &d));
  return d;
}
double norm(::Vec a) {
  PetscReal n = 0;
  FIRN_PETSC(VecNorm(a, NORM_2, &n));
  return n;
}

/// The Taylor tests' start: the block pressed on the floor, its first steps explicit.
std::vector<std::string> with_explicit_start(std::vector<std::string> overrides, int dim) {
  std::vector<std::string> start = {"time.integrator=\"explicit\"", "time.dt=2e-4"};
  if (dim == 2)
    for (const char* o : {"bodies.0.lower=[0.02, 0.0]", "bodies.0.upper=[0.3, 0.2]", "bodies.0.velocity=[-1.5, -1.0]"})
      start.push_back(o);
  overrides.insert(overrides.begin(), start.begin(), start.end());
  return overrides;
}

/// The same in 3-D, coarser: a block pressed into the floor's corner with the slip wall, and a
/// slip sphere.
const char* pressed_3d = R"(
[domain]
dim = 3
lower = [0.0, 0.0, 0.0]
upper = [0.3, 0.25, 0.25]
cell_size = 0.025
boundary = "slip"
[domain.faces.y_lower]
boundary = "sticky"
[time]
end = 1.0
[physics]
gravity = [0.0, -9.81, 0.0]
[materials.m]
model = "neo_hookean"
[[bodies]]
material = "m"
shape = "box"
lower = [0.0, 0.0, 0.05]
upper = [0.15, 0.1, 0.2]
particles_per_cell = 8
velocity = [-1.5, -1.0, 0.5]
[[colliders]]
shape = "sphere"
center = [0.25, 0.0, 0.1]
radius = 0.08
boundary = "slip"
[output]
directory = "unused"
)";

/// Everything a Taylor test needs: a simulation a few explicit steps in, and the problem of its
/// next step at dt (ten explicit steps' worth: the stress term matters).
template <int dim>
struct Setup {
  Scene scene;
  Simulation<dim> sim;
  Boundaries<dim> boundaries;
  TransferSettings transfer;
  StepInputs<dim> in;
  ImplicitProblem<dim> problem;
  std::vector<double> mass;

  /// `preconditioner`: instead of the scene's (its default, block_jacobi).
  Setup(const std::vector<std::string>& overrides, double dt, double damping = 0.0,
        std::optional<ImplicitPreconditioner> preconditioner = std::nullopt)
      : scene(test::scene_from(dim == 2 ? thrown_2d : pressed_3d, with_explicit_start(overrides, dim))),
        sim(PETSC_COMM_WORLD, scene),
        boundaries(scene.domain, sim.grid(), scene.colliders),
        transfer{scene.physics.transfer, scene.physics.flip_blend},
        in{sim.particles(), sim.materials(), transfer, boundaries, gravity(), damping, 0.0, dt, 1},
        problem((advance(), sim.grid()), with(scene.implicit, preconditioner)) {
    problem.begin_step(in);
    problem.set_dt(dt);
    // The nodes with mass, from the P2G the problem made (slot 0 of the owned array).
    const double* owned = sim.grid().owned_array();
    for (PetscInt k = 0; k < sim.grid().owned().count(); ++k) mass.push_back(owned[k * sim.grid().dof()]);
  }
  static ImplicitSpec with(ImplicitSpec spec, std::optional<ImplicitPreconditioner> preconditioner) {
    if (preconditioner) spec.preconditioner = *preconditioner;
    return spec;
  }
  firn::Vec<dim> gravity() const {
    firn::Vec<dim> g = firn::Vec<dim>::Zero();
    g[1] = -9.81;
    return g;
  }
  void advance() {
    for (int s = 0; s < 30; ++s) sim.step(sim.stable_dt());
  }
};

/// The remainder r(eps) = |f(x + eps u) - f(x) - eps f'(x) u| for eps = 1e-2 ... 1e-6 must fall
/// as eps^2: each decade by a factor 100 (accepted: > 50) until it reaches round-off.
void expect_second_order(const std::function<double(double)>& remainder, double roundoff, const std::string& what) {
  double previous = remainder(1e-2);
  for (double eps = 1e-3; eps >= 0.99e-6; eps /= 10) {
    const double r = remainder(eps);
    if (std::getenv("FIRN_TEST_VERBOSE")) std::printf("%s: eps %g remainder %g\n", what.c_str(), eps, r);
    if (previous < 1e3 * roundoff) break;  // at round-off: no further decrease to see
    EXPECT_GT(previous / r, 50.0) << what << ": remainder " << previous << " at eps " << eps * 10 << ", " << r
                                  << " at eps " << eps;
    previous = r;
  }
}

/// `freeze`: the lagged quantities frozen at v first (ImplicitProblem::freeze: Drucker-Prager's
/// flow, the friction's normal impulses), which must change the gradient there: E, its gradient
/// and its Hessian are then the step's with them.
template <int dim = 2>
void taylor_test(const std::string& model, std::vector<std::string> overrides, Transfer scheme = Transfer::mls,
                 double damping = 0.0, bool freeze = false) {
  overrides.push_back("materials.m.model=\"" + model + "\"");
  overrides.push_back(std::string("physics.transfer=\"") + to_string(scheme) + "\"");
  Setup<dim> s(overrides, 2e-3, damping);
  ASSERT_EQ(s.transfer.scheme, scheme);
  ImplicitProblem<dim>& P = s.problem;
  ::Vec v = P.create_vector(), u, w, g0, g1, Hu;
  FIRN_PETSC(VecDuplicate(v, &u));
  FIRN_PETSC(VecDuplicate(v, &w));
  FIRN_PETSC(VecDuplicate(v, &g0));
  FIRN_PETSC(VecDuplicate(v, &g1));
  FIRN_PETSC(VecDuplicate(v, &Hu));
  // v: the predictor plus a random velocity; u: a random direction of 1 m/s per component,
  // both feasible (constrained components zero).
  P.initial_guess(v);
  random_direction<dim>(s.sim.grid(), s.mass, 1, 0.3, w);
  P.project(w);
  FIRN_PETSC(VecAXPY(v, 1.0, w));
  random_direction<dim>(s.sim.grid(), s.mass, 2, 1.0, u);
  P.project(u);
  if (freeze) {
    P.gradient(v, g1);  // the elastic law's
    EXPECT_TRUE(P.freeze(v));
    P.gradient(v, g0);
    FIRN_PETSC(VecAXPY(g1, -1.0, g0));
    EXPECT_GT(norm(g1), 1e-3 * norm(g0)) << "freezing the flow did not change the residual";
  }
  P.gradient(v, g0);
  const double E0 = P.energy(v), slope = dot(g0, u);
  ASSERT_TRUE(std::isfinite(E0));
  auto energy_remainder = [&](double eps) {
    FIRN_PETSC(VecWAXPY(w, eps, u, v));
    return std::abs(P.energy(w) - E0 - eps * slope);
  };
  expect_second_order(energy_remainder, 1e-13 * std::abs(E0), model + " energy");

  P.linearize(v, false);
  P.hessian(u, Hu);
  auto gradient_remainder = [&](double eps) {
    FIRN_PETSC(VecWAXPY(w, eps, u, v));
    P.gradient(w, g1);
    FIRN_PETSC(VecAXPY(g1, -1.0, g0));
    FIRN_PETSC(VecAXPY(g1, -eps, Hu));
    return norm(g1);
  };
  expect_second_order(gradient_remainder, 1e-13 * norm(g0), model + " gradient");
  for (::Vec* x : {&v, &u, &w, &g0, &g1, &Hu}) VecDestroy(x);
}

TEST(ImplicitTaylor, NeoHookean) { taylor_test("neo_hookean", {}); }
TEST(ImplicitTaylor, FixedCorotated) { taylor_test("fixed_corotated", {}); }
TEST(ImplicitTaylor, Hencky) { taylor_test("hencky", {}); }
TEST(ImplicitTaylor, Snow) { taylor_test("snow", {"materials.m.youngs_modulus=1.4e5"}); }
TEST(ImplicitTaylor, DruckerPrager) { taylor_test("drucker_prager", {}); }
TEST(ImplicitTaylor, Fluid) { taylor_test("fluid", {"materials.m.bulk_modulus=1e5"}); }
TEST(ImplicitTaylor, NeoHookeanAPIC) { taylor_test("neo_hookean", {}, Transfer::apic); }
TEST(ImplicitTaylor, NeoHookeanPIC) { taylor_test("neo_hookean", {}, Transfer::pic); }
// The cubic B-spline (physics.kernel): the implicit loops use the grid's spline too.
TEST(ImplicitTaylor, NeoHookeanCubic) { taylor_test("neo_hookean", {"physics.kernel=\"cubic\""}); }
TEST(ImplicitTaylor, NeoHookeanAPICCubic) { taylor_test("neo_hookean", {"physics.kernel=\"cubic\""}, Transfer::apic); }
// The damping term (1/2 c dt m |v|^2) and the explicit viscous force f0 (a linear term in E)
// must enter E and its gradient alike.
TEST(ImplicitTaylor, NeoHookeanDamped) { taylor_test("neo_hookean", {}, Transfer::mls, 5.0); }
TEST(ImplicitTaylor, ViscousFluid) {
  taylor_test("fluid", {"materials.m.bulk_modulus=1e5", "materials.m.viscosity=2.0"}, Transfer::apic);
}
TEST(ImplicitTaylor, NeoHookeanFLIP) { taylor_test("neo_hookean", {}, Transfer::flip); }
TEST(ImplicitTaylor, NeoHookean3D) { taylor_test<3>("neo_hookean", {}); }
TEST(ImplicitTaylor, Snow3D) { taylor_test<3>("snow", {"materials.m.youngs_modulus=1.4e5"}); }
TEST(ImplicitTaylor, DruckerPrager3D) { taylor_test<3>("drucker_prager", {}); }
// With the plastic flow in the solve (the integrator's way), with cohesion and mu(I) too.
TEST(ImplicitTaylor, DruckerPragerFrozenFlow) { taylor_test("drucker_prager", {}, Transfer::mls, 0.0, true); }
TEST(ImplicitTaylor, DruckerPragerFrozenFlowCohesionMuI) {
  taylor_test("drucker_prager", {"materials.m.cohesion=50.0", "materials.m.mu_s=0.38"}, Transfer::mls, 0.0, true);
}
// Coulomb friction in the solve: a separate floor with friction, its normal impulses frozen.
TEST(ImplicitTaylor, NeoHookeanFrictionalFloor) {
  taylor_test("neo_hookean", {"domain.faces.y_lower.boundary=\"separate\"", "domain.faces.y_lower.friction=0.5"},
              Transfer::mls, 0.0, true);
}
TEST(ImplicitTaylor, DruckerPragerFrozenFlowFrictionalFloor3D) {
  taylor_test<3>("drucker_prager", {"domain.faces.y_lower.boundary=\"separate\"", "domain.faces.y_lower.friction=0.5"},
                 Transfer::mls, 0.0, true);
}
TEST(ImplicitTaylor, DruckerPragerFrozenFlow3D) {
  taylor_test<3>("drucker_prager", {}, Transfer::mls, 0.0, true);
}
TEST(ImplicitTaylor, NeoHookeanAPIC3D) { taylor_test<3>("neo_hookean", {}, Transfer::apic); }

}  // namespace

namespace {

/// The owned nodes with mass (indices into the owned array), the nodes both tests probe.
std::vector<PetscInt> nodes_with_mass(const std::vector<double>& mass) {
  std::vector<PetscInt> massive;
  for (PetscInt k = 0; k < PetscInt(mass.size()); ++k)
    if (mass[k] > 0) massive.push_back(k);
  return massive;
}

// The block-Jacobi preconditioner's blocks are the Hessian's diagonal blocks: for unit vectors
// e on sample nodes with mass (one node at a time, on each rank in turn), the preconditioner
// applied to H e gives back e on that node (B_k^-1 (H e)_k = B_k^-1 B_k e_i), and the diagonal
// (-implicit_pc_type jacobi) is (H e)_k,i. With and without the PSD projection, for the elastic,
// snow and sand models, constrained nodes included. Tolerance 1e-10 (one 2x2 inverse of a block
// whose condition number is below 1e3 here); a block off by a factor or a missing term fails.
TEST(ImplicitPreconditioner, BlocksAreTheHessiansDiagonalBlocks) {
  for (const char* model : {"neo_hookean", "snow", "drucker_prager"}) {
    ::Setup<2> s({std::string("materials.m.model=\"") + model + "\""}, 2e-3, 0.0, ImplicitPreconditioner::block_jacobi);
    ImplicitProblem<2>& P = s.problem;
    ::Vec v = P.create_vector(), e, He, z, d;
    FIRN_PETSC(VecDuplicate(v, &e));
    FIRN_PETSC(VecDuplicate(v, &He));
    FIRN_PETSC(VecDuplicate(v, &z));
    FIRN_PETSC(VecDuplicate(v, &d));
    P.initial_guess(v);
    const std::vector<PetscInt> massive = nodes_with_mass(s.mass);
    const int size = test::world_size(), rank = test::world_rank();
    int checked = 0;
    for (bool psd : {false, true}) {
      P.linearize(v, psd);
      P.diagonal(d);
      for (int probe = 0; probe < 8 * size; ++probe) {
        const bool mine = probe % size == rank && !massive.empty();
        const PetscInt k = mine ? massive[(probe / size * 7919) % massive.size()] : -1;
        const int i = probe / size % 2;
        FIRN_PETSC(VecZeroEntries(e));
        if (mine) {
          double* a = nullptr;
          FIRN_PETSC(VecGetArray(e, &a));
          a[2 * k + i] = 1;
          FIRN_PETSC(VecRestoreArray(e, &a));
        }
        P.hessian(e, He);
        P.precondition(He, z);
        if (!mine) continue;
        const double *hz = nullptr, *zz = nullptr, *dd = nullptr;
        FIRN_PETSC(VecGetArrayRead(He, &hz));
        FIRN_PETSC(VecGetArrayRead(z, &zz));
        FIRN_PETSC(VecGetArrayRead(d, &dd));
        const double scale = std::abs(hz[2 * k + i]);
        EXPECT_NEAR(zz[2 * k + i], 1.0, 1e-10) << model << " node " << k << " component " << i;
        EXPECT_NEAR(zz[2 * k + 1 - i], 0.0, 1e-10) << model << " node " << k << " component " << i;
        EXPECT_NEAR(dd[2 * k + i], hz[2 * k + i], 1e-10 * scale) << model << " node " << k;
        FIRN_PETSC(VecRestoreArrayRead(He, &hz));
        FIRN_PETSC(VecRestoreArrayRead(z, &zz));
        FIRN_PETSC(VecRestoreArrayRead(d, &dd));
        ++checked;
      }
    }
    EXPECT_GE(checked, 8) << model;
    for (::Vec* x : {&v, &e, &He, &z, &d}) VecDestroy(x);
  }
}

// With implicit.preconditioner = "mass" the operator's diagonal (MATOP_GET_DIAGONAL, which
// -implicit_pc_type jacobi reads) is still the Hessian's once want_diagonal() was called (the
// integrator calls it when the PC is not its shell): (H e)_k,i on sample nodes, 1e-10. Without
// the call the blocks hold the mass alone, and the check shows the stiffness is then missing.
TEST(ImplicitPreconditioner, DiagonalWithTheMassPreconditioner) {
  for (bool wanted : {true, false}) {
    ::Setup<2> s({}, 2e-3, 0.0, ImplicitPreconditioner::mass);
    ImplicitProblem<2>& P = s.problem;
    if (wanted) P.want_diagonal();
    ::Vec v = P.create_vector(), e, He, d;
    FIRN_PETSC(VecDuplicate(v, &e));
    FIRN_PETSC(VecDuplicate(v, &He));
    FIRN_PETSC(VecDuplicate(v, &d));
    P.initial_guess(v);
    P.linearize(v, true);
    P.diagonal(d);
    int matched = 0, probed = 0;
    const int size = test::world_size(), rank = test::world_rank();
    const std::vector<PetscInt> massive = nodes_with_mass(s.mass);
    for (int probe = 0; probe < 8 * size; ++probe) {
      const PetscInt k = probe % size == rank && !massive.empty() ? massive[(probe / size * 7919) % massive.size()] : -1;
      FIRN_PETSC(VecZeroEntries(e));
      if (k >= 0) {
        double* a = nullptr;
        FIRN_PETSC(VecGetArray(e, &a));
        a[2 * k] = 1;
        FIRN_PETSC(VecRestoreArray(e, &a));
      }
      P.hessian(e, He);
      if (k < 0) continue;
      const double *hz = nullptr, *dd = nullptr;
      FIRN_PETSC(VecGetArrayRead(He, &hz));
      FIRN_PETSC(VecGetArrayRead(d, &dd));
      ++probed;
      if (std::abs(dd[2 * k] - hz[2 * k]) <= 1e-10 * std::abs(hz[2 * k])) ++matched;
      FIRN_PETSC(VecRestoreArrayRead(He, &hz));
      FIRN_PETSC(VecRestoreArrayRead(d, &dd));
    }
    for (::Vec* x : {&v, &e, &He, &d}) VecDestroy(x);
    if (probed == 0) continue;  // (a rank without nodes with mass)
    if (wanted)
      EXPECT_EQ(matched, probed) << "the diagonal is not the Hessian's";
    else
      EXPECT_LT(matched, probed) << "the mass alone matched the Hessian's diagonal: the check cannot tell";
  }
}

// --- Whole steps --------------------------------------------------------------------------------

// 1 rank against 2, 3 and 4: the same Newton and Krylov iterations per step within +-1, and
// particles within 10x the solver's tolerance (velocities: 10 x tolerance x the velocity scale
// of the stopping test; positions: that, times the time run; F: that over dx).
void same_as_one_rank(const std::vector<std::string>& overrides) {
  const int steps = 40;
  const Scene scene = test::scene_from(thrown_2d, overrides);
  std::vector<std::vector<double>> serial_iterations;
  std::map<std::uint64_t, test::State> serial;
  MPI_Comm self;
  MPI_Comm_split(PETSC_COMM_WORLD, test::world_rank() == 0 ? 0 : MPI_UNDEFINED, 0, &self);
  if (test::world_rank() == 0) {
    Simulation<2> one(self, scene);
    for (int s = 0; s < steps; ++s) {
      one.step(2e-3);
      serial_iterations.push_back(one.integrator().take_diagnostics());
    }
    serial = test::gather_by_id(one, self);
    MPI_Comm_free(&self);
  }
  Simulation<2> all(PETSC_COMM_WORLD, scene);
  std::vector<std::vector<double>> iterations;
  for (int s = 0; s < steps; ++s) {
    all.step(2e-3);
    iterations.push_back(all.integrator().take_diagnostics());
  }
  const double max_speed = all.state().max_speed;
  const std::map<std::uint64_t, test::State> parallel = test::gather_by_id(all, PETSC_COMM_WORLD);
  if (test::world_rank() != 0) return;
  double newton = 0, krylov = 0;
  for (int s = 0; s < steps; ++s) {
    ASSERT_EQ(iterations[s].size(), 3u);
    EXPECT_NEAR(iterations[s][0], serial_iterations[s][0], 1.0) << "Newton iterations, step " << s + 1;
    EXPECT_NEAR(iterations[s][1], serial_iterations[s][1], 1.0) << "Krylov iterations, step " << s + 1;
    EXPECT_EQ(iterations[s][2], 0.0) << "retries, step " << s + 1;
    newton += serial_iterations[s][0];
    krylov += serial_iterations[s][1];
  }
  const double dt = 2e-3, dx = 0.02, tol = scene.implicit.tolerance;
  const double v_scale = max_speed + dt * 9.81 + 1e-3 * dx / dt, t = steps * dt;
  const double dv = 10 * tol * v_scale, dxp = dv * t, dF = dv * t / dx;
  ASSERT_EQ(serial.size(), parallel.size());
  double worst[3] = {0, 0, 0};
  for (auto s = serial.cbegin(), p = parallel.cbegin(); s != serial.cend(); ++s, ++p) {
    ASSERT_EQ(s->first, p->first);
    for (int k = 0; k < 2; ++k) worst[0] = std::max(worst[0], std::abs(s->second[k] - p->second[k]));
    for (int k = 2; k < 4; ++k) worst[1] = std::max(worst[1], std::abs(s->second[k] - p->second[k]));
    for (int k = 4; k < 8; ++k) worst[2] = std::max(worst[2], std::abs(s->second[k] - p->second[k]));
  }
  int size = 1;
  MPI_Comm_size(PETSC_COMM_WORLD, &size);
  std::printf("implicit on %d ranks: %.1f Newton, %.1f Krylov iterations per step (1 rank); largest differences "
              "from 1 rank: x %.1e m (allowed %.1e), v %.1e m/s (%.1e), F %.1e (%.1e)\n",
              size, newton / steps, krylov / steps, worst[0], dxp, worst[1], dv, worst[2], dF);
  EXPECT_LE(worst[0], dxp);
  EXPECT_LE(worst[1], dv);
  EXPECT_LE(worst[2], dF);
  EXPECT_GT(newton, steps);  // the contacts and the stress make Newton work
}

TEST(ImplicitDecomposition, SameAsOneRank) { same_as_one_rank({"materials.m.youngs_modulus=1e6"}); }
// Sand, whose flow is inside the solve (FrozenFlow): the block flows on the floor.
TEST(ImplicitDecomposition, SandSameAsOneRank) {
  same_as_one_rank({"materials.m.model=\"drucker_prager\"", "materials.m.youngs_modulus=1e6"});
}

/// Total energy (kinetic + elastic; no gravity) of an elastic block spinning and squeezed in
/// the middle of the domain, step after step.
std::vector<double> energies(const std::string& model, Transfer scheme, double E, int steps, double dt) {
  const Scene scene = test::scene_from(thrown_2d, {"physics.gravity=[0.0, 0.0]", "materials.m.model=\"" + model + "\"",
                                                   "materials.m.youngs_modulus=" + std::to_string(E),
                                                   std::string("physics.transfer=\"") + to_string(scheme) + "\"",
                                                   "time.dt=" + std::to_string(dt), "bodies.0.lower=[0.2, 0.12]",
                                                   "bodies.0.upper=[0.4, 0.28]", "bodies.0.velocity=[0.0, 0.0]"});
  Simulation<2> sim(PETSC_COMM_WORLD, scene);
  auto& P = sim.particles();
  for (std::size_t p = 0; p < P.size(); ++p) {  // spin (2 rad/s) and squeeze (1/s) about the centre
    const double x = P.x[2 * p] - 0.3, y = P.x[2 * p + 1] - 0.2;
    P.v[2 * p] = -2 * y - 1 * x;
    P.v[2 * p + 1] = 2 * x - 1 * y;
  }
  std::vector<double> e;
  for (int s = 0; s <= steps; ++s) {
    if (s > 0) sim.step(dt);
    const Totals t = sim.totals();
    e.push_back(t.kinetic + t.elastic);
    if (std::getenv("FIRN_TEST_VERBOSE") && test::world_rank() == 0 && s % 10 == 0)
      std::printf("  step %d: kinetic %.4e J, elastic %.4e J\n", s, t.kinetic, t.elastic);
  }
  return e;
}

// Backward Euler is dissipative: with no external work (no gravity, walls far), the total
// energy never increases from one step to the next (allowed: 1e-9 of the initial energy, the
// solver tolerance's effect), on MLS and APIC transfers, for a soft block whose vibration the
// step resolves (E = 1e4 Pa, 2.5x the explicit step) and a stiff one (E = 1e6 Pa, 23x).
TEST(ImplicitEnergy, NeverIncreasesWithoutExternalWork) {
  for (Transfer scheme : {Transfer::mls, Transfer::apic})
    for (const char* model : {"neo_hookean", "fixed_corotated"})
      for (double E : {1e4, 1e6}) {
      const std::vector<double> e = energies(model, scheme, E, 60, 5e-3);
      double worst = -1e300;
      for (std::size_t s = 1; s < e.size(); ++s) worst = std::max(worst, e[s] - e[s - 1]);
      if (test::world_rank() == 0)
        std::printf("energy, %s %s E = %.0e Pa: %.4e J -> %.4e J in %zu steps, largest step-to-step change %+.3e J\n",
                    model, to_string(scheme), E, e.front(), e.back(), e.size() - 1, worst);
      EXPECT_LE(worst, 1e-9 * e.front()) << model << " " << to_string(scheme);
      EXPECT_LT(e.back(), e.front());
    }
}

/// The block's centre of mass and mean velocity.
struct Motion {
  double x, y, vx, vy;
};
Motion motion(const Simulation<2>& sim) {
  const auto& P = sim.particles();
  double m = 0, mx = 0, my = 0, px = 0, py = 0;
  for (std::size_t p = 0; p < P.size(); ++p) {
    m += P.mass[p];
    mx += P.mass[p] * P.x[2 * p];
    my += P.mass[p] * P.x[2 * p + 1];
    px += P.mass[p] * P.v[2 * p];
    py += P.mass[p] * P.v[2 * p + 1];
  }
  m = test::allsum(m);
  return {test::allsum(mx) / m, test::allsum(my) / m, test::allsum(px) / m, test::allsum(py) / m};
}

// A block resting on a sticky floor stays where it is (it settles by its elastic compression,
// rho g H^2 / (2 E) = 0.2 mm here, and does not drift), and one sliding on a slip floor keeps
// its speed (no friction) and its height: at 25x the explicit step (E = 1e6 Pa).
TEST(ImplicitWalls, BlockRestsOnStickyFloorAndSlidesOnSlipFloor) {
  for (const char* floor : {"sticky", "slip"}) {
    const bool slip = std::string(floor) == "slip";
    const Scene scene = test::scene_from(
        thrown_2d, {std::string("domain.faces.y_lower.boundary=\"") + floor + "\"", "bodies.0.lower=[0.1, 0.0]",
                    "bodies.0.upper=[0.3, 0.1]", std::string("bodies.0.velocity=[") + (slip ? "0.5" : "0.0") + ", 0.0]",
                    "colliders.0.center=[5.0, 5.0]", "time.dt=5e-3", "materials.m.youngs_modulus=1e6"});
    Simulation<2> sim(PETSC_COMM_WORLD, scene);
    const Motion m0 = motion(sim);
    double lowest = 1e300;
    while (sim.time() < 0.3 - 1e-9) {
      sim.step(5e-3);
      const Motion m = motion(sim);
      lowest = std::min(lowest, m.y);
    }
    const Motion m1 = motion(sim);
    if (test::world_rank() == 0)
      std::printf("%s floor: centre moved (%+.2e, %+.2e) m, lowest %+.2e m, velocity (%+.3f, %+.3f) m/s\n", floor,
                  m1.x - m0.x, m1.y - m0.y, lowest - m0.y, m1.vx, m1.vy);
    EXPECT_NEAR(m1.y, m0.y, 0.1 * 0.02) << floor;  // a tenth of a cell: no sinking, no bouncing
    EXPECT_GT(lowest, m0.y - 0.1 * 0.02) << floor;
    EXPECT_NEAR(m1.vy, 0.0, 0.01) << floor;
    if (slip) {
      EXPECT_NEAR(m1.vx, 0.5, 0.01 * 0.5);  // no friction: 1 %
      EXPECT_NEAR(m1.x - m0.x, 0.5 * 0.3, 0.02 * 0.15);
    } else {
      EXPECT_NEAR(m1.x, m0.x, 0.1 * 0.02);  // sticky: no drift
      EXPECT_NEAR(m1.vx, 0.0, 0.01);
    }
  }
}

}  // namespace
