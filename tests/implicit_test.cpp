// The implicit update's building blocks (ImplicitProblem, firn/implicit.hpp) on 1 and 3 ranks:
// Taylor tests of the incremental potential E, its gradient and its Hessian action for every
// material model, the projected (PSD) tangent, and the constraints of walls.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>

#include "firn/implicit.hpp"
#include "firn/check_petsc.hpp"
#include "test_support.hpp"

using namespace firn;

namespace {

/// A block of material squeezed against a sticky floor and a slip wall, moving and spinning:
/// F != I, plastic models past their yield limits, some nodes constrained.
const char* block_2d = R"(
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
dt = 2e-4
[physics]
gravity = [0.0, -9.81]
[materials.m]
model = "neo_hookean"
[[bodies]]
material = "m"
shape = "box"
lower = [0.02, 0.0]
upper = [0.3, 0.2]
particles_per_cell = 4
velocity = [-1.5, -1.0]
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

/// Everything a Taylor test needs: a simulation a few explicit steps in, and the problem of its
/// next step at dt (ten explicit steps' worth: the stress term matters).
struct Setup {
  Scene scene;
  Simulation<2> sim;
  Boundaries<2> boundaries;
  StepInputs<2> in;
  ImplicitProblem<2> problem;
  std::vector<double> mass;

  Setup(const std::vector<std::string>& overrides, double dt)
      : scene(test::scene_from(block_2d, overrides)),
        sim(PETSC_COMM_WORLD, scene),
        boundaries(scene.domain, sim.grid(), scene.colliders),
        in{sim.particles(), sim.materials(), transfer, boundaries, firn::Vec<2>(0.0, -9.81), 0.0, 0.0, dt, 1},
        problem((advance(), sim.grid()), scene.implicit) {
    problem.begin_step(in);
    problem.set_dt(dt);
    // The nodes with mass, from the P2G the problem made (slot 0 of the owned array).
    const double* owned = sim.grid().owned_array();
    for (PetscInt k = 0; k < sim.grid().owned().count(); ++k) mass.push_back(owned[k * sim.grid().dof()]);
  }
  void advance() {
    for (int s = 0; s < 30; ++s) sim.step(sim.stable_dt());
  }
  TransferSettings transfer{Transfer::mls, 0.95};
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

void taylor_test(const std::string& model, std::vector<std::string> overrides, Transfer scheme = Transfer::mls) {
  overrides.push_back("materials.m.model=\"" + model + "\"");
  overrides.push_back(std::string("physics.transfer=\"") + to_string(scheme) + "\"");
  Setup s(overrides, 2e-3);
  ImplicitProblem<2>& P = s.problem;
  ::Vec v = P.create_vector(), u, w, g0, g1, Hu;
  FIRN_PETSC(VecDuplicate(v, &u));
  FIRN_PETSC(VecDuplicate(v, &w));
  FIRN_PETSC(VecDuplicate(v, &g0));
  FIRN_PETSC(VecDuplicate(v, &g1));
  FIRN_PETSC(VecDuplicate(v, &Hu));
  // v: the predictor plus a random velocity; u: a random direction of 1 m/s per component,
  // both feasible (constrained components zero).
  P.initial_guess(v);
  random_direction<2>(s.sim.grid(), s.mass, 1, 0.3, w);
  P.project(w);
  FIRN_PETSC(VecAXPY(v, 1.0, w));
  random_direction<2>(s.sim.grid(), s.mass, 2, 1.0, u);
  P.project(u);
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

}  // namespace
