// Distributed-core tests, run under mpirun on 1, 2, 3 and 4 ranks:
//  - P2G: grid mass and momentum (after the ghost sum) equal the particle sums to round-off;
//  - migration: particle count, mass and the set of ids survive many steps of a moving scene;
//  - decomposition: the same scene on this many ranks gives the same particles (matched by id)
//    as on one rank, to 1e-10 relative after 100 steps.
#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "firn/layout.hpp"
#include "firn/transfer.hpp"
#include "test_support.hpp"

using namespace firn;

namespace {

// A 2-D scene with an elastic block thrown across rank boundaries and a fluid disk falling.
const char* moving_2d = R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [1.0, 0.6]
cell_size = 0.02
boundary = "separate"
friction = 0.3
[time]
end = 1.0
cfl = 0.4
dt_max = 2e-3
[physics]
gravity = [0.0, -9.81]
transfer = "mls"
sort_interval = 7
[materials.jelly]
model = "neo_hookean"
youngs_modulus = 2e4
poisson_ratio = 0.3
[materials.water]
model = "fluid"
bulk_modulus = 2e4
[[bodies]]
material = "jelly"
shape = "box"
lower = [0.06, 0.1]
upper = [0.3, 0.32]
particles_per_cell = 4
velocity = [3.0, 1.0]
jitter = 0.5
seed = 7
[[bodies]]
material = "water"
shape = "sphere"
center = [0.75, 0.35]
radius = 0.12
particles_per_cell = 9
velocity = [-2.0, 0.0]
[output]
directory = "unused"
)";

const char* moving_3d = R"(
[domain]
dim = 3
lower = [0.0, 0.0, 0.0]
upper = [0.48, 0.4, 0.4]
cell_size = 0.04
boundary = "slip"
[time]
end = 1.0
dt_max = 2e-3
[physics]
gravity = [0.0, -9.81, 0.0]
transfer = "apic"
[materials.jelly]
model = "fixed_corotated"
youngs_modulus = 2e4
poisson_ratio = 0.25
[[bodies]]
material = "jelly"
shape = "box"
lower = [0.05, 0.1, 0.08]
upper = [0.25, 0.3, 0.28]
particles_per_cell = 8
velocity = [2.0, 0.5, -1.0]
[[bodies]]
material = "jelly"
shape = "cylinder"
center = [0.36, 0.2, 0.2]
radius = 0.08
height = 0.2
axis = "y"
particles_per_cell = 8
velocity = [-1.0, 0.0, 1.0]
[output]
directory = "unused"
)";

using test::world_rank;

template <int dim>
void expect_p2g_conserves(const std::string& toml, Transfer scheme, std::vector<std::string> overrides = {}) {
  overrides.push_back(std::string("physics.transfer=\"") + to_string(scheme) + "\"");
  Scene scene = test::scene_from(toml, overrides);
  Simulation<dim> sim(PETSC_COMM_WORLD, scene);
  for (int s = 0; s < 5; ++s) sim.step(sim.stable_dt());  // nonzero C, F: affine and stress terms active
  auto& grid = sim.grid();
  const auto& P = sim.particles();
  double* local = grid.begin_p2g();
  p2g_explicit<dim>(P, sim.materials(), TransferSettings{scheme, 0.95}, 1e-3, grid, local);
  const double* owned = grid.scatter_add();
  // Grid totals over owned nodes, particle totals over owned particles; both summed over ranks.
  double g[1 + dim] = {0}, p[1 + dim] = {0}, gs[1 + dim], ps[1 + dim], scale[1 + dim] = {0}, ss[1 + dim];
  for (PetscInt k = 0; k < grid.owned().count(); ++k)
    for (int c = 0; c <= dim; ++c) g[c] += owned[k * grid.dof() + c];
  for (std::size_t q = 0; q < P.size(); ++q) {
    p[0] += P.mass[q];
    scale[0] += P.mass[q];
    for (int d = 0; d < dim; ++d) {
      p[1 + d] += P.mass[q] * P.v[dim * q + d];
      scale[1 + d] += P.mass[q] * std::abs(P.v[dim * q + d]);
    }
  }
  MPI_Allreduce(g, gs, 1 + dim, MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
  MPI_Allreduce(p, ps, 1 + dim, MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
  MPI_Allreduce(scale, ss, 1 + dim, MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
  grid.gather();
  grid.end_g2p();
  // Affine and stress terms sum to zero over a stencil (linear completeness, sum grad w = 0);
  // FLIP keeps its forces in other slots. So only round-off separates the two totals.
  for (int c = 0; c <= dim; ++c) EXPECT_NEAR(gs[c], ps[c], 1e-12 * ss[c]) << "component " << c;
}

}  // namespace

TEST(P2G, ConservesMassAndMomentum2D) {
  for (Transfer s : {Transfer::mls, Transfer::apic, Transfer::pic, Transfer::flip})
    expect_p2g_conserves<2>(moving_2d, s);
}

// One particle per cell puts particles exactly on ownership boundaries (cell centres, where
// the nearest node changes): ownership and the kernels must agree on their base node.
TEST(P2G, ConservesWithParticlesOnOwnershipBoundaries) {
  expect_p2g_conserves<2>(moving_2d, Transfer::mls,
                          {"bodies.0.particles_per_cell=1", "bodies.0.jitter=0.0", "bodies.1.particles_per_cell=1"});
}

TEST(P2G, ConservesMassAndMomentum3D) {
  for (Transfer s : {Transfer::mls, Transfer::apic}) expect_p2g_conserves<3>(moving_3d, s);
}

// The cubic B-spline (physics.kernel): 4 nodes per axis, a ghost layer and padding of 2.
const std::vector<std::string> cubic = {"physics.kernel=\"cubic\""};

// The choice reaches the grid and the kernels: padding 2, and the same particles spread their
// mass over more nodes (4 per axis instead of 3).
TEST(P2G, CubicStencilIsWider) {
  auto nodes_with_mass = [](const std::vector<std::string>& overrides, int& pad) {
    Simulation<2> sim(PETSC_COMM_WORLD, test::scene_from(moving_2d, overrides));
    auto& grid = sim.grid();
    pad = grid.pad();
    double* local = grid.begin_p2g();
    p2g_inertia<2>(sim.particles(), sim.materials(), TransferSettings{}, grid, local);
    const double* owned = grid.scatter_add();
    double count = 0, total = 0;
    for (PetscInt k = 0; k < grid.owned().count(); ++k) count += owned[k * grid.dof()] > 0;
    MPI_Allreduce(&count, &total, 1, MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
    grid.gather();
    grid.end_g2p();
    return total;
  };
  int pad_q = 0, pad_c = 0;
  const double quadratic = nodes_with_mass({}, pad_q), cubic_nodes = nodes_with_mass(cubic, pad_c);
  EXPECT_EQ(pad_q, 1);
  EXPECT_EQ(pad_c, 2);
  EXPECT_GT(cubic_nodes, quadratic);
}

TEST(P2G, CubicConservesMassAndMomentum2D) {
  for (Transfer s : {Transfer::mls, Transfer::apic, Transfer::pic, Transfer::flip})
    expect_p2g_conserves<2>(moving_2d, s, cubic);
}

TEST(P2G, CubicConservesMassAndMomentum3D) {
  for (Transfer s : {Transfer::mls, Transfer::apic}) expect_p2g_conserves<3>(moving_3d, s, cubic);
}

// The transfers' fast paths (MLS's SIMD P2G and G2P) against the scalar reference loops
// (TransferSettings::reference), on every scheme and both kernels: the same grid arrays and the
// same particles to round-off. For the schemes without a fast path of their own both run the
// same loops (the comparison then guards the dispatch).
template <int dim>
double largest_relative_difference(const double* a, const double* b, std::size_t n) {
  double diff = 0, scale = 0;
  for (std::size_t k = 0; k < n; ++k) {
    diff = std::max(diff, std::abs(a[k] - b[k]));
    scale = std::max(scale, std::abs(b[k]));
  }
  return scale > 0 ? diff / scale : diff;
}

template <int dim>
void expect_fast_path_matches_reference(const std::string& toml, Transfer scheme, std::vector<std::string> overrides,
                                        bool plastic = false) {
  overrides.push_back(std::string("physics.transfer=\"") + to_string(scheme) + "\"");
  const Scene scene = test::scene_from(toml, overrides);
  Simulation<dim> sim(PETSC_COMM_WORLD, scene);
  for (int s = 0; s < 5; ++s) sim.step(sim.stable_dt());  // nonzero C, F: affine and stress terms active
  auto& grid = sim.grid();
  const Particles<dim>& P = sim.particles();
  const TransferSettings fast{scheme, 0.95, false}, reference{scheme, 0.95, true};
  const double dt = 1e-3, tol = 1e-12;
  const std::size_t n = std::size_t(grid.ghosted().count()) * grid.dof();
  ASSERT_GT(test::allsum(double(P.size())), 0.0) << "no particles: the test would compare nothing";

  // P2G: the explicit step's fused kernel, and the inertia and force terms alone.
  double* local = grid.begin_p2g();
  std::vector<double> fast_grid[3];
  for (int pass = 0; pass < 2; ++pass) {
    const TransferSettings& settings = pass == 0 ? fast : reference;
    P2GForce force;
    force.scale = dt;
    std::vector<double> results[3];
    std::fill(local, local + n, 0.0);
    p2g_explicit<dim>(P, sim.materials(), settings, dt, grid, local);
    results[0].assign(local, local + n);
    std::fill(local, local + n, 0.0);
    p2g_inertia<dim>(P, sim.materials(), settings, grid, local);
    results[1].assign(local, local + n);
    std::fill(local, local + n, 0.0);
    p2g_force<dim>(P, sim.materials(), settings, force, grid, local);
    results[2].assign(local, local + n);
    if (pass == 0) {
      for (int k = 0; k < 3; ++k) fast_grid[k] = results[k];
    } else {
      const char* names[3] = {"p2g_explicit", "p2g_inertia", "p2g_force"};
      for (int k = 0; k < 3; ++k)
        EXPECT_LE(largest_relative_difference<dim>(fast_grid[k].data(), results[k].data(), n), tol) << names[k];
    }
  }
  // Something to gather: the explicit P2G's grid (momenta: G2P is linear in the node values).
  std::copy(fast_grid[0].begin(), fast_grid[0].end(), local);
  grid.scatter_add();
  const double* gathered = grid.gather();

  // G2P on two copies of the particles.
  firn::Vec<dim> lower, upper;
  for (int d = 0; d < dim; ++d) lower[d] = scene.domain.lower[d], upper[d] = scene.domain.upper[d];
  Particles<dim> a = P, b = P;
  const G2PReport ra = g2p<dim>(gathered, grid, sim.materials(), fast, dt, lower, upper, a);
  const G2PReport rb = g2p<dim>(gathered, grid, sim.materials(), reference, dt, lower, upper, b);
  grid.end_g2p();
  EXPECT_EQ(ra.left_owned, rb.left_owned);
  EXPECT_EQ(ra.bad_particle, rb.bad_particle);
  EXPECT_EQ(ra.yielded, rb.yielded);
  if (plastic) EXPECT_GT(test::allsum(double(ra.yielded)), 0.0) << "nothing yielded: the return mapping was not compared";
  EXPECT_NEAR(ra.max_speed, rb.max_speed, tol * rb.max_speed);
  EXPECT_LE(largest_relative_difference<dim>(a.x.data(), b.x.data(), a.x.size()), tol) << "x";
  EXPECT_LE(largest_relative_difference<dim>(a.v.data(), b.v.data(), a.v.size()), tol) << "v";
  EXPECT_LE(largest_relative_difference<dim>(a.C.data(), b.C.data(), a.C.size()), tol) << "C";
  EXPECT_LE(largest_relative_difference<dim>(a.F.data(), b.F.data(), a.F.size()), tol) << "F";
  EXPECT_LE(largest_relative_difference<dim>(a.state.data(), b.state.data(), a.state.size()), tol) << "state";
  // The step did something: F changed (on some rank).
  EXPECT_GT(test::allsum(largest_relative_difference<dim>(a.F.data(), P.F.data(), a.F.size())), 0.0);
}

const Transfer all_schemes[] = {Transfer::mls, Transfer::apic, Transfer::pic, Transfer::flip};

TEST(FastPath, MatchesReference2D) {
  for (Transfer s : all_schemes) {
    SCOPED_TRACE(to_string(s));
    expect_fast_path_matches_reference<2>(moving_2d, s, {});
  }
}
TEST(FastPath, MatchesReference3D) {
  for (Transfer s : all_schemes) {
    SCOPED_TRACE(to_string(s));
    expect_fast_path_matches_reference<3>(moving_3d, s, {});
  }
}
TEST(FastPath, CubicMatchesReference2D) {
  for (Transfer s : all_schemes) {
    SCOPED_TRACE(to_string(s));
    expect_fast_path_matches_reference<2>(moving_2d, s, cubic);
  }
}
TEST(FastPath, CubicMatchesReference3D) {
  for (Transfer s : all_schemes) {
    SCOPED_TRACE(to_string(s));
    expect_fast_path_matches_reference<3>(moving_3d, s, cubic);
  }
}
// Neo-Hookean in 3-D: the explicit P2G builds its stress columns in SIMD lanes
// (affine_slots_of_left_cauchy_green) rather than from a 3x3 tau, which only this model's
// kirchhoff_coefficients select.
TEST(FastPath, NeoHookeanMatchesReference3D) {
  expect_fast_path_matches_reference<3>(moving_3d, Transfer::mls, {"materials.jelly.model=\"neo_hookean\""});
}
// A plastic model: the return mapping runs on the fast path's F (stored again after it).
TEST(FastPath, SnowMatchesReference3D) {
  expect_fast_path_matches_reference<3>(moving_3d, Transfer::mls,
                                        {"materials.jelly.model=\"snow\"", "materials.jelly.critical_compression=0.001",
                                         "materials.jelly.critical_stretch=0.001"},
                                        true);
}

// Sand in 3-D: the fast G2P defers its return mappings to project_batch and the MLS P2G takes
// its stresses from kirchhoff_batch (the strain's series 8 at a time); the reference path maps
// each particle alone. A weak friction angle makes the moving bodies yield within the first steps.
TEST(FastPath, SandMatchesReference3D) {
  for (Transfer s : {Transfer::mls, Transfer::apic}) {
    SCOPED_TRACE(to_string(s));
    expect_fast_path_matches_reference<3>(moving_3d, s,
                                          {"materials.jelly.model=\"drucker_prager\"", "materials.jelly.friction_angle=5.0",
                                           "materials.jelly.volume_correction=true"},
                                          true);
  }
}

template <int dim>
void expect_migration_conserves(const std::string& toml, int steps, const std::vector<std::string>& overrides = {}) {
  Simulation<dim> sim(PETSC_COMM_WORLD, test::scene_from(toml, overrides));
  const auto before = test::gather_by_id(sim, PETSC_COMM_WORLD);
  const Totals t0 = sim.totals();
  for (int s = 0; s < steps; ++s) sim.step(sim.stable_dt());
  const auto after = test::gather_by_id(sim, PETSC_COMM_WORLD);
  const Totals t1 = sim.totals();
  EXPECT_EQ(t0.particles, t1.particles);
  EXPECT_NEAR(t0.mass, t1.mass, 1e-13 * t0.mass);
  if (world_rank() == 0) {
    ASSERT_EQ(before.size(), after.size());
    ASSERT_EQ(before.size(), t0.particles);  // no duplicate ids
    for (auto b = before.begin(), a = after.begin(); b != before.end(); ++b, ++a) {
      ASSERT_EQ(b->first, a->first);
      ASSERT_EQ(a->second.size(), std::size_t(2 * dim + dim * dim + 1)) << "id " << a->first << " duplicated";
    }
  }
  // The scene must actually have moved particles between ranks for this to mean anything.
  double travelled = 0;
  if (world_rank() == 0)
    for (auto b = before.begin(), a = after.begin(); b != before.end(); ++b, ++a)
      travelled = std::max(travelled, std::abs(a->second[0] - b->second[0]));
  MPI_Bcast(&travelled, 1, MPI_DOUBLE, 0, PETSC_COMM_WORLD);
  EXPECT_GT(travelled, 0.1);
}

TEST(Migration, ConservesParticles2D) { expect_migration_conserves<2>(moving_2d, 300); }
TEST(Migration, ConservesParticles3D) { expect_migration_conserves<3>(moving_3d, 80); }
TEST(Migration, CubicConservesParticles2D) { expect_migration_conserves<2>(moving_2d, 300, cubic); }
TEST(Migration, CubicConservesParticles3D) { expect_migration_conserves<3>(moving_3d, 80, cubic); }

/// Run on a one-rank communicator (rank 0 alone) and on all ranks; compare by id.
template <int dim>
void expect_same_as_one_rank(const std::string& toml, int steps, double fixed_dt,
                             std::vector<std::string> overrides = {}) {
  overrides.push_back("time.dt=" + std::to_string(fixed_dt));
  const Scene scene = test::scene_from(toml, overrides);
  std::map<std::uint64_t, test::State> serial;
  MPI_Comm self;
  MPI_Comm_split(PETSC_COMM_WORLD, world_rank() == 0 ? 0 : MPI_UNDEFINED, 0, &self);
  if (world_rank() == 0) {
    Simulation<dim> one(self, scene);
    for (int s = 0; s < steps; ++s) one.step(fixed_dt);
    serial = test::gather_by_id(one, self);
    MPI_Comm_free(&self);
  }
  Simulation<dim> all(PETSC_COMM_WORLD, scene);
  for (int s = 0; s < steps; ++s) all.step(fixed_dt);
  const auto parallel = test::gather_by_id(all, PETSC_COMM_WORLD);
  if (world_rank() != 0) return;
  ASSERT_EQ(serial.size(), parallel.size());
  double worst = 0, moved = 0;
  for (auto s = serial.begin(), p = parallel.begin(); s != serial.end(); ++s, ++p) {
    ASSERT_EQ(s->first, p->first);
    ASSERT_EQ(s->second.size(), p->second.size());
    // Relative to the field's scale: positions to the domain size, velocities to 1 m/s, F to 1.
    for (std::size_t k = 0; k < s->second.size(); ++k) worst = std::max(worst, std::abs(s->second[k] - p->second[k]));
    for (int d = 0; d < dim; ++d) moved = std::max(moved, std::abs(s->second[dim + d]));  // something moves
  }
  int size = 1;
  MPI_Comm_size(PETSC_COMM_WORLD, &size);
  std::printf("decomposition %dD: %zu particles, largest difference from 1 rank on %d ranks: %.2e\n", dim,
              serial.size(), size, worst);
  EXPECT_LE(worst, 1e-10);
  EXPECT_GT(moved, 0.1);
}

TEST(Decomposition, SameAsOneRank2D) { expect_same_as_one_rank<2>(moving_2d, 100, 1e-3); }
TEST(Decomposition, SameAsOneRank3D) { expect_same_as_one_rank<3>(moving_3d, 100, 1e-3); }
TEST(Decomposition, CubicSameAsOneRank2D) { expect_same_as_one_rank<2>(moving_2d, 100, 1e-3, cubic); }
TEST(Decomposition, CubicSameAsOneRank3D) { expect_same_as_one_rank<3>(moving_3d, 100, 1e-3, cubic); }

// Each rank creates its own particles; together they are exactly the scene's lattice points.
TEST(Creation, CountMatchesSceneLattice) {
  for (const char* toml : {moving_2d, moving_3d}) {
    const Scene scene = test::scene_from(toml);
    std::size_t expected = 0;
    for (std::size_t b = 0; b < scene.bodies.size(); ++b) expected += count_body_particles(scene, int(b));
    if (scene.domain.dim == 2) {
      Simulation<2> sim(PETSC_COMM_WORLD, scene);
      EXPECT_EQ(sim.totals().particles, expected);
    } else {
      Simulation<3> sim(PETSC_COMM_WORLD, scene);
      EXPECT_EQ(sim.totals().particles, expected);
    }
  }
}

// The plastic models (snow's clamp and hardening, Drucker-Prager's return mapping) give the same
// particles on N ranks as on one: a snowball hitting the floor next to a collapsing sand pile.
TEST(Decomposition, PlasticSameAsOneRank2D) {
  const char* plastic = R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [0.8, 0.4]
cell_size = 0.02
boundary = "separate"
friction = 0.5
[time]
end = 1.0
[physics]
gravity = [0.0, -9.81]
[materials.snow]
model = "snow"
[materials.sand]
model = "drucker_prager"
density = 1600.0
youngs_modulus = 3.5e5
friction_angle = 35.0
[[bodies]]
material = "snow"
shape = "sphere"
center = [0.25, 0.12]
radius = 0.08
velocity = [0.0, -3.0]
[[bodies]]
material = "sand"
shape = "box"
lower = [0.5, 0.0]
upper = [0.66, 0.2]
[output]
directory = "unused"
)";
  expect_same_as_one_rank<2>(plastic, 100, 5e-4);
}

// domain.balance = "particles" (the default) splits the nodes into equal shares of the initial
// particles: a block in one corner of a long tank is spread over every rank. PETSc's equal
// node counts ("nodes") would leave it all on rank 0. Tolerance: the per-rank counts come in
// whole node planes (about 16 here), so the largest share may exceed the mean by one plane of
// the smallest share: max/mean <= 1.2 on up to 4 ranks.
TEST(Balance, EqualSharesOfTheInitialParticles) {
  const std::string corner = R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [2.0, 0.5]
cell_size = 0.02
[time]
end = 1.0
[materials.jelly]
model = "neo_hookean"
[[bodies]]
material = "jelly"
shape = "box"
lower = [0.0, 0.0]
upper = [0.3, 0.3]
[output]
directory = "unused"
)";
  int size = 1;
  MPI_Comm_size(PETSC_COMM_WORLD, &size);
  for (const char* balance : {"particles", "nodes"}) {
    const Scene scene = test::scene_from(corner, {std::string("domain.balance=\"") + balance + "\""});
    Simulation<2> sim(PETSC_COMM_WORLD, scene);
    const Totals t = sim.totals();
    const double imbalance = double(t.max_per_rank) / (double(t.particles) / size);
    if (std::string(balance) == "particles")
      EXPECT_LE(imbalance, 1.2) << balance << " on " << size << " ranks";
    else if (size > 1)
      EXPECT_GE(imbalance, 1.9) << "PETSc's split should leave the corner block on one rank";
  }
}

// domain.rebalance_interval: a block thrown along a long tank leaves its initial share; every
// 5 steps the split is recut at equal shares of the particles where they are, when the largest
// count is 10 % above the mean. The counts move in whole node planes (the block spans 40), and
// between checks the block drifts by half a cell, so after 200 steps (0.4 m of travel, half the
// block's length) the largest count stays within 1.1 + 2 planes' share of the mean. Without
// rebalancing, the block has left the first split. The particles themselves must not depend on
// any of this: the same as on one rank to 1e-10.
// The scene: test::thrown_block (test_support.hpp).

TEST(Balance, RebalancingFollowsTheParticles) {
  int size = 1;
  MPI_Comm_size(PETSC_COMM_WORLD, &size);
  const double planes_per_rank = 40.0 / size;
  for (const char* interval : {"5", "0"}) {
    const Scene scene = test::scene_from(test::thrown_block, {std::string("domain.rebalance_interval=") + interval});
    Simulation<2> sim(PETSC_COMM_WORLD, scene);
    for (int s = 0; s < 200; ++s) sim.step(1e-3);
    const Totals t = sim.totals();
    const double imbalance = double(t.max_per_rank) / (double(t.particles) / size);
    if (std::string(interval) == "5")
      EXPECT_LE(imbalance, 1.1 + 2 / planes_per_rank) << "on " << size << " ranks";
    else if (size > 1)
      EXPECT_GE(imbalance, 1.5) << "without rebalancing the block should have left its first split";
  }
}

TEST(Decomposition, SameAsOneRankWithRebalancing2D) { expect_same_as_one_rank<2>(test::thrown_block, 200, 1e-3); }

// The run state (run_state.hpp) is all the next step's size depends on: a simulation built
// without particles (as a restart builds it) and given another run's state chooses the same dt
// and reports the same time, step and frame schedule; its own state after seeding is fresh.
TEST(RunState, LivesInOneStructThatARestartRestores) {
  // dt_max out of the way: the CFL step depends on the fastest particle, the controller's state.
  const Scene scene = test::scene_from(test::thrown_block, {"time.dt_max=1.0", "output.interval=0.05"});
  Simulation<2> run(PETSC_COMM_WORLD, scene);
  EXPECT_EQ(run.state().step, 0);
  EXPECT_EQ(run.state().next_output, 0.05);
  EXPECT_EQ(run.state().max_speed, 2.0);  // the body's velocity
  for (int s = 0; s < 30; ++s) run.step(run.stable_dt());
  EXPECT_EQ(run.state().step, 30);
  EXPECT_GT(run.state().time, 0.0);
  EXPECT_GT(run.state().dt, 0.0);

  Simulation<2> restarted(PETSC_COMM_WORLD, scene, Simulation<2>::Seeding::none);
  EXPECT_EQ(test::allsum(double(restarted.particles().size())), 0.0);
  EXPECT_NE(restarted.stable_dt(), run.stable_dt());  // a different controller state...
  restarted.restore(read_run_state(write_run_state(run.state()), "state"));
  EXPECT_EQ(restarted.stable_dt(), run.stable_dt());  // ...and the same once restored
  EXPECT_EQ(restarted.time(), run.time());
  EXPECT_EQ(restarted.steps(), 30);
  EXPECT_EQ(restarted.state().next_output, run.state().next_output);
}

// An open face is no wall: Boundaries visits no node on it or in the padding beyond it (every
// owned node given mass), while the other faces keep theirs; the step then removes what
// crosses it (tests/outflow_cli.py checks the counts end to end).
TEST(OpenFaces, NoContactOnAnOpenFace) {
  for (const bool open : {false, true}) {
    const Scene scene = test::scene_from(moving_2d, {open ? "domain.faces.y_lower.boundary=\"open\"" : "domain.friction=0.3"});
    Simulation<2> sim(PETSC_COMM_WORLD, scene);
    const Grid<2>& grid = sim.grid();
    Boundaries<2> boundaries(scene.domain, grid, scene.colliders);
    std::vector<double> owned(std::size_t(grid.owned().count()) * grid.dof(), 1.0);
    double floor = 0, ceiling = 0;
    boundaries.for_each_contact(grid, grid.owned(), owned.data(), 0.0,
                                [&](PetscInt, const firn::Vec<2>& n, WallType type, double, const firn::Vec<2>&) {
                                  EXPECT_NE(type, WallType::open);
                                  if (n[1] > 0.5) floor += 1;
                                  if (n[1] < -0.5) ceiling += 1;
                                });
    // Two node rows (the face and the padding) across the grid: nodes()[0] each.
    const double row = double(grid.nodes()[0]);
    EXPECT_EQ(test::allsum(floor), open ? 0.0 : 2 * row) << "open = " << open;
    EXPECT_EQ(test::allsum(ceiling), 2 * row);
  }
}

// Grid::difference: the pieces tile the outer box's nodes outside the inner one, each once.
TEST(GridRegions, DifferenceTilesTheRestOfTheBox) {
  const NodeBox outer{{2, 3, 0}, {7, 5, 4}};
  const std::vector<NodeBox> inners = {
      {{4, 4, 1}, {2, 2, 2}},     // inside
      {{0, 5, 2}, {5, 9, 9}},     // across three faces
      {{20, 3, 0}, {2, 2, 2}},    // outside
      {{4, 4, 1}, {0, 2, 2}},     // empty
      {{0, 0, 0}, {20, 20, 20}},  // around
  };
  for (const NodeBox& inner : inners) {
    const std::vector<NodeBox> pieces = difference(outer, inner);
    PetscInt covered = 0;
    for (std::size_t a = 0; a < pieces.size(); ++a) {
      EXPECT_FALSE(pieces[a].empty());
      EXPECT_EQ(intersection(pieces[a], outer).count(), pieces[a].count());  // within outer
      EXPECT_TRUE(intersection(pieces[a], inner).empty());
      for (std::size_t b = a + 1; b < pieces.size(); ++b) EXPECT_TRUE(intersection(pieces[a], pieces[b]).empty());
      covered += pieces[a].count();
    }
    const PetscInt cut = inner.empty() ? 0 : intersection(outer, inner).count();
    EXPECT_EQ(covered, outer.count() - cut) << "inner starts at " << inner.start[0];
  }
}

// The explicit step zeroes, updates and bounds only Grid::written() (the nodes the particles
// reach, and the exchange's shell): after each step no node outside it may hold a value, or
// the next P2G would add to it. Checked on 1-4 ranks, where the exchange writes ghosts and
// owned nodes the particles of this rank do not reach.
template <int dim>
void expect_written_holds_every_value(const char* toml) {
  Simulation<dim> sim(PETSC_COMM_WORLD, test::scene_from(toml));
  auto& grid = sim.grid();
  const NodeBox& ghosted = grid.ghosted();
  const PetscInt w = ghost_width(grid.spline());
  PetscInt reached = 0;
  for (int s = 0; s < 12; ++s) {
    sim.step(sim.stable_dt());
    const auto& P = sim.particles();
    const NodeBox reach = grid.reach_of(P.x.data(), P.size());
    for (std::size_t p = 0; p < P.size(); ++p) {  // every stencil inside the reach
      const auto owner = grid.owner_node(&P.x[dim * p]);
      for (const int side : {-1, 1}) {
        std::array<PetscInt, 3> corner = owner;
        for (int d = 0; d < dim; ++d) corner[d] += side * w;
        ASSERT_TRUE(reach.contains(corner)) << "particle " << P.id[p] << " step " << s;
      }
    }
    reached += reach.count();
    const std::vector<NodeBox> written = grid.written();
    for (std::size_t a = 0; a < written.size(); ++a)
      for (std::size_t b = a + 1; b < written.size(); ++b) EXPECT_TRUE(intersection(written[a], written[b]).empty());
    // The step's written() zeroed: nothing may be left.
    const double* local = grid.begin_p2g(reach);
    PetscInt left = 0;
    for (PetscInt k = 0; k < ghosted.count() * grid.dof(); ++k) left += local[k] != 0.0;
    EXPECT_EQ(left, 0) << "values outside Grid::written() after step " << s;
    grid.gather();
    grid.end_g2p();
  }
  // The bodies fill part of the domain, so the reach is smaller than the grid.
  EXPECT_LT(test::allsum(double(reached)), 12 * test::allsum(double(ghosted.count())));
}
TEST(GridRegions, WrittenHoldsEveryValue2D) { expect_written_holds_every_value<2>(moving_2d); }
TEST(GridRegions, WrittenHoldsEveryValue3D) { expect_written_holds_every_value<3>(moving_3d); }

// sort_particles: by material, then owner node (as a local index), stably; the ids survive.
// A sorted set comes out unchanged (the pass that finds it sorted is the whole sort), a
// reversed one sorted again.
template <int dim>
void expect_sorted_by_material_and_node(const char* toml) {
  Simulation<dim> sim(PETSC_COMM_WORLD, test::scene_from(toml));
  for (int s = 0; s < 5; ++s) sim.step(sim.stable_dt());
  Particles<dim>& P = sim.particles();
  const Grid<dim>& grid = sim.grid();
  const std::size_t materials = sim.materials().size();
  auto keys = [&] {
    std::vector<std::size_t> k(P.size());
    for (std::size_t p = 0; p < P.size(); ++p) {
      const auto node = grid.owner_node(&P.x[dim * p]);
      EXPECT_TRUE(grid.owned().contains(node));
      k[p] = P.material[p] * std::size_t(grid.owned().count()) + grid.owned().index(node[0], node[1], node[2]);
    }
    return k;
  };
  const std::multiset<std::uint64_t> ids(P.id.begin(), P.id.end());
  sort_particles(P, grid, materials);
  const std::vector<std::uint64_t> order(P.id.begin(), P.id.end());
  std::vector<std::size_t> k = keys();
  EXPECT_TRUE(std::is_sorted(k.begin(), k.end()));
  sort_particles(P, grid, materials);
  EXPECT_EQ(std::vector<std::uint64_t>(P.id.begin(), P.id.end()), order);  // already sorted: unchanged
  std::vector<std::uint32_t> reversed(P.size());
  for (std::size_t p = 0; p < P.size(); ++p) reversed[p] = std::uint32_t(P.size() - 1 - p);
  P.permute(reversed);
  sort_particles(P, grid, materials);
  k = keys();
  EXPECT_TRUE(std::is_sorted(k.begin(), k.end()));
  EXPECT_EQ(std::multiset<std::uint64_t>(P.id.begin(), P.id.end()), ids);
  EXPECT_GT(test::allsum(double(P.size())), 100.0);
}
TEST(Sort, ByMaterialAndOwnerNode2D) { expect_sorted_by_material_and_node<2>(moving_2d); }
TEST(Sort, ByMaterialAndOwnerNode3D) { expect_sorted_by_material_and_node<3>(moving_3d); }
