// Physics checks against exact or published results (2-D, small, run on 1 and 2 ranks).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "firn/check.hpp"
#include "test_support.hpp"

using namespace firn;

using test::allsum;
using test::world_rank;

// Free fall: while nothing touches a wall, the momentum change is exactly the gravity impulse
// M g t (P2G/G2P conserve momentum; the stress forces sum to zero).
TEST(Physics, FreeFallMomentumEqualsGravityImpulse) {
  const Scene scene = test::scene_from(R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [1.0, 1.0]
cell_size = 0.02
boundary = "sticky"
[time]
end = 1.0
dt = 5e-4
[physics]
gravity = [0.0, -9.81]
[materials.jelly]
model = "neo_hookean"
youngs_modulus = 1e4
[[bodies]]
material = "jelly"
shape = "sphere"
center = [0.4, 0.75]
radius = 0.1
velocity = [0.5, 1.0]
[output]
directory = "unused"
)");
  Simulation<2> sim(PETSC_COMM_WORLD, scene);
  const Totals t0 = sim.totals();
  const int steps = 400;  // 0.2 s: the disk moves ~0.1 m up and across, far from every wall
  for (int s = 0; s < steps; ++s) sim.step(5e-4);
  const Totals t1 = sim.totals();
  const double impulse = t0.mass * -9.81 * sim.time();
  if (world_rank() == 0)
    std::printf("free fall: momentum change %.15e, gravity impulse %.15e (relative error %.1e)\n",
                t1.momentum[1] - t0.momentum[1], impulse, std::abs((t1.momentum[1] - t0.momentum[1]) / impulse - 1));
  EXPECT_NEAR(t1.momentum[0], t0.momentum[0], 1e-12 * t0.mass);
  EXPECT_NEAR(t1.momentum[1] - t0.momentum[1], impulse, 1e-10 * std::abs(impulse));
  // Check the premise: the disk stayed clear of the walls (3 cells, the stencil and then some).
  double lo = 1, hi = 0;
  for (std::size_t p = 0; p < sim.particles().size(); ++p) {
    lo = std::min({lo, sim.particles().x[2 * p], sim.particles().x[2 * p + 1]});
    hi = std::max({hi, sim.particles().x[2 * p], sim.particles().x[2 * p + 1]});
  }
  MPI_Allreduce(MPI_IN_PLACE, &lo, 1, MPI_DOUBLE, MPI_MIN, PETSC_COMM_WORLD);
  MPI_Allreduce(MPI_IN_PLACE, &hi, 1, MPI_DOUBLE, MPI_MAX, PETSC_COMM_WORLD);
  EXPECT_GT(lo, 0.06);
  EXPECT_LT(hi, 0.94);
}

// Sulsky, Chen & Schreyer (1994), two elastic disks colliding head-on: the total momentum stays
// zero, the disks bounce apart (each one's velocity reverses), and the total energy is nearly
// conserved: MLS-MPM dissipates some of it during contact (grid-mediated, no-slip contact).
TEST(Physics, CollidingDisksBounceApart) {
  const Scene scene = test::scene_from(R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [1.0, 1.0]
cell_size = 0.025
boundary = "slip"
[time]
end = 3.0
cfl = 0.3
dt_max = 1e-2
[materials.disk]
model = "neo_hookean"
density = 1000.0
youngs_modulus = 1000.0
poisson_ratio = 0.3
[[bodies]]
material = "disk"
shape = "sphere"
center = [0.25, 0.25]
radius = 0.2
velocity = [0.1, 0.1]
[[bodies]]
material = "disk"
shape = "sphere"
center = [0.75, 0.75]
radius = 0.2
velocity = [-0.1, -0.1]
[output]
directory = "unused"
)");
  Simulation<2> sim(PETSC_COMM_WORLD, scene);
  const auto& P = sim.particles();
  const Totals t0 = sim.totals();
  const double e0 = t0.kinetic + t0.elastic;
  double max_momentum = 0;
  while (sim.time() < 3.0) {
    sim.step(std::min(sim.stable_dt(), 3.0 - sim.time()));
    const Totals t = sim.totals();
    max_momentum = std::max({max_momentum, std::abs(t.momentum[0]), std::abs(t.momentum[1])});
  }
  const Totals t1 = sim.totals();
  // Body 0's mean velocity: its particles are the ones left of the diagonal x + y = 1.
  double m0 = 0, mv0[2] = {0, 0};
  for (std::size_t p = 0; p < P.size(); ++p)
    if (P.x[2 * p] + P.x[2 * p + 1] < 1.0) {
      m0 += P.mass[p];
      mv0[0] += P.mass[p] * P.v[2 * p];
      mv0[1] += P.mass[p] * P.v[2 * p + 1];
    }
  m0 = allsum(m0);
  const double v0x = allsum(mv0[0]) / m0, v0y = allsum(mv0[1]) / m0;
  const double e1 = t1.kinetic + t1.elastic;
  if (world_rank() == 0)
    std::printf("disks: |momentum| max %.3e (p0 scale %.3e), lower disk v after = (%.4f, %.4f), energy %.5f -> %.5f "
                "(loss %.1f%%)\n",
                max_momentum, t0.mass * 0.1, v0x, v0y, e0, e1, 100 * (1 - e1 / e0));
  EXPECT_LT(max_momentum, 1e-9 * t0.mass * 0.1);  // zero up to round-off
  EXPECT_LT(v0x, -0.05);  // bounced back (was +0.1)
  EXPECT_LT(v0y, -0.05);
  // Energy: the collision must not create energy, and the loss stays below 20 % at this
  // resolution (8 cells per radius); measured 14.2 % (MLS, 1 and 2 ranks).
  EXPECT_LT(e1, e0 * 1.001);
  EXPECT_GT(e1, 0.8 * e0);
}

// A water column released in a tank settles to hydrostatic pressure p = rho g (h - y).
// Released without pressure, the column rings in its first acoustic mode (period 4 H / c, and
// MLS-MPM barely dissipates it), so the scene uses physics.damping to settle within a second.
TEST(Physics, FluidColumnSettlesToHydrostaticPressure) {
  const double rho = 1000, g = 9.81, H = 0.4;
  const Scene scene = test::scene_from(R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [0.2, 0.5]
cell_size = 0.01
boundary = "slip"
[time]
end = 1.0
cfl = 0.4
dt_max = 1e-3
[physics]
gravity = [0.0, -9.81]
damping = 40.0
[materials.water]
model = "fluid"
density = 1000.0
bulk_modulus = 2e5
[[bodies]]
material = "water"
shape = "box"
lower = [0.0, 0.0]
upper = [0.2, 0.4]
particles_per_cell = 4
[output]
directory = "unused"
)");
  Simulation<2> sim(PETSC_COMM_WORLD, scene);
  while (sim.time() < 1.0) sim.step(std::min(sim.stable_dt(), 1.0 - sim.time()));
  const auto& P = sim.particles();
  // The free surface: the highest particle plus half a particle spacing.
  double top = 0;
  for (std::size_t p = 0; p < P.size(); ++p) top = std::max(top, P.x[2 * p + 1]);
  MPI_Allreduce(MPI_IN_PLACE, &top, 1, MPI_DOUBLE, MPI_MAX, PETSC_COMM_WORLD);
  top += 0.25 * 0.01;
  // Compare each particle's pressure away from the surface and the walls (three cells: particles
  // next to a wall carry a +-10 % checkerboard in J, a known MPM null mode) with rho g depth, in
  // units of the bottom pressure rho g H.
  const Fluid<2>& water = std::get<Fluid<2>>(sim.materials()[0]);
  double err2 = 0, n = 0, worst = 0;
  constexpr int layers = 8;  // 5 cm layers: the depth profile, free of particle-level noise
  double layer_err[layers] = {0}, layer_n[layers] = {0};
  for (std::size_t p = 0; p < P.size(); ++p) {
    const double x = P.x[2 * p], y = P.x[2 * p + 1];
    if (y < 0.03 || y > top - 0.03 || x < 0.03 || x > 0.17) continue;
    const double J = sim.particles().deformation(p).determinant();
    const double e = (water.pressure(J) - rho * g * (top - y)) / (rho * g * H);
    err2 += e * e;
    n += 1;
    worst = std::max(worst, std::abs(e));
    const int l = std::min(layers - 1, int(y / 0.05));
    layer_err[l] += e;
    layer_n[l] += 1;
  }
  const double rms = std::sqrt(allsum(err2) / allsum(n));
  MPI_Allreduce(MPI_IN_PLACE, &worst, 1, MPI_DOUBLE, MPI_MAX, PETSC_COMM_WORLD);
  MPI_Allreduce(MPI_IN_PLACE, layer_err, layers, MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
  MPI_Allreduce(MPI_IN_PLACE, layer_n, layers, MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
  double worst_layer = 0;
  for (int l = 0; l < layers; ++l)
    if (layer_n[l] > 0) worst_layer = std::max(worst_layer, std::abs(layer_err[l] / layer_n[l]));
  const Totals t = sim.totals();
  if (world_rank() == 0)
    std::printf("hydrostatic: surface %.4f m, rms error %.4f, worst particle %.4f, worst layer mean %.4f of rho g H, "
                "kinetic %.3e J\n",
                top, rms, worst, worst_layer, t.kinetic);
  // Tolerance: the surface is known to about a quarter cell (0.0025 m = 0.6 % of H), the EOS
  // compresses the column by ~1 % (rho g H / 2K) and J drifts from the particles' spacing by as
  // much; single particles scatter by a few per cent (quadrature noise). Measured: layer means
  // within 1.1 %, 1.7 % rms, 6.9 % worst particle; allowed 2 %, 2.5 % and 10 % of rho g H.
  EXPECT_LT(worst_layer, 0.02);
  EXPECT_LT(rms, 0.025);
  EXPECT_LT(worst, 0.10);
  EXPECT_LT(t.kinetic, 1e-3 * t.mass * g * H);  // at rest
}

// Axial vibration of an elastic bar fixed at one end (nu = 0, so it is a 1-D bar): the first
// mode has period T = 4 L / c with c = sqrt(E / rho). Returns the measured period and the
// bar's momentum amplitude at each half period (its extremes), for Young's modulus E, a fixed
// step dt and the integrator.
struct BarVibration {
  double period, exact;
  std::vector<double> amplitudes;
  std::map<std::uint64_t, test::State> last;  // the particles at the end (on rank 0)
};
/// Runs for 2.6 periods, or until `end` if it is given.
BarVibration vibrating_bar(double E, double dt, const std::string& integrator, double end = 0) {
  const double L = 1.0, rho = 1000, c = std::sqrt(E / rho), T = 4 * L / c;
  const Scene scene = test::scene_from(R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [1.4, 0.1]
cell_size = 0.02
boundary = "slip"
[domain.faces.x_lower]
boundary = "sticky"
[time]
end = 10.0
dt = 4e-4
[materials.bar]
model = "neo_hookean"
density = 1000.0
youngs_modulus = 1e5
poisson_ratio = 0.0
[[bodies]]
material = "bar"
shape = "box"
lower = [0.0, 0.0]
upper = [1.0, 0.1]
particles_per_cell = 4
[output]
directory = "unused"
)",
                                       {"materials.bar.youngs_modulus=" + std::to_string(E),
                                        "time.dt=" + std::to_string(dt), "time.integrator=\"" + integrator + "\""});
  Simulation<2> sim(PETSC_COMM_WORLD, scene);
  auto& P = sim.particles();
  const double v0 = 0.01 * c;  // small amplitude: strain ~ 1e-3, linear regime
  for (std::size_t p = 0; p < P.size(); ++p) P.v[2 * p] = v0 * std::sin(M_PI * P.x[2 * p] / (2 * L));
  // The bar's momentum goes as cos(2 pi t / T): find its zero crossings, and its extremes
  // between them.
  std::vector<double> crossings;
  BarVibration out{0, T, {}, {}};
  double prev = sim.totals().momentum[0], t_prev = 0, extreme = std::abs(prev);
  const double t_end = end > 0 ? end : 2.6 * T;
  while (sim.time() < t_end - 1e-9) {
    sim.step(dt);
    const double mom = sim.totals().momentum[0];
    extreme = std::max(extreme, std::abs(mom));
    if ((prev > 0) != (mom > 0)) {
      crossings.push_back(t_prev + (sim.time() - t_prev) * prev / (prev - mom));
      out.amplitudes.push_back(extreme);
      extreme = 0;
    }
    prev = mom;
    t_prev = sim.time();
  }
  out.last = test::gather_by_id(sim, PETSC_COMM_WORLD);
  if (crossings.size() < 4) return out;
  // Crossings at T/4, 3T/4, 5T/4, ...: the period is twice their mean spacing.
  out.period = 2 * (crossings.back() - crossings.front()) / (crossings.size() - 1);
  return out;
}

TEST(Physics, VibratingBarPeriod) {
  const BarVibration bar = vibrating_bar(1e5, 4e-4, "explicit");
  const double T = bar.exact;
  if (world_rank() == 0)
    std::printf("bar: period %.5f s, exact 4L/c = %.5f s (%.2f %%)\n", bar.period, T, 100 * (bar.period / T - 1));
  EXPECT_NEAR(bar.period, T, 0.02 * T);
}

// The stiff bar (E = 1e7 Pa, c = 100 m/s) at 20x the explicit stable step (the explicit CFL
// step is cfl dx / c = 0.4 x 0.02 / 100 = 8e-5 s; here 1.6e-3 s, 25 steps per period). Backward
// Euler lengthens the period by about (omega dt) / atan(omega dt) - 1 = 2 % and damps each
// period by |1 + i omega dt|^-25 = 0.47 (in the momentum amplitude) for the first mode: the
// period must be within 5 % of 4 L / c; the decay is printed and must be between those of
// backward Euler for this mode and for twice the step (a loose check that it is backward Euler's).
TEST(Physics, ImplicitStiffBarAt20xExplicitStep) {
  const double dt = 20 * 0.4 * 0.02 / 100;
  const BarVibration bar = vibrating_bar(1e7, dt, "implicit");
  const double T = bar.exact, omega = 2 * M_PI / T;
  ASSERT_GE(bar.amplitudes.size(), 4u);
  // The amplitude ratio over one period (two half periods), from the second half period on.
  const double decay = bar.amplitudes[3] / bar.amplitudes[1];
  const double per_step = 1 / std::sqrt(1 + omega * omega * dt * dt), steps = T / dt;
  const double be = std::pow(per_step, steps), be2 = std::pow(1 / std::sqrt(1 + 4 * omega * omega * dt * dt), steps / 2);
  if (world_rank() == 0)
    std::printf("implicit stiff bar: dt %.2e s, period %.5f s, exact %.5f s (%.2f %%), amplitude per period %.3f "
                "(backward Euler, first mode: %.3f; at 2 dt: %.3f)\n",
                dt, bar.period, T, 100 * (bar.period / T - 1), decay, be, be2);
  EXPECT_NEAR(bar.period, T, 0.05 * T);
  EXPECT_LT(decay, 1.0);
  EXPECT_GT(decay, be2);
}

// The same bar and step with the explicit update: unstable (c dt / dx = 8), it must stop.
TEST(Physics, ExplicitStiffBarAt20xExplicitStepStops) {
  EXPECT_THROW(vibrating_bar(1e7, 20 * 0.4 * 0.02 / 100, "explicit"), StepFailure);
}

// Backward Euler and symplectic Euler are both first order: at the explicit stable step and at
// half and a quarter of it, the two runs of the soft bar (E = 1e5 Pa, c = 10 m/s, its first
// mode) differ by O(dt), so halving dt about halves the difference of their particle positions
// after 0.1 s (a quarter period).
TEST(Physics, ImplicitAndExplicitAgreeToFirstOrderInDt) {
  auto difference = [](double dt) {
    const BarVibration a = vibrating_bar(1e5, dt, "explicit", 0.1), b = vibrating_bar(1e5, dt, "implicit", 0.1);
    double worst = 0;
    for (const auto& [id, x] : a.last) worst = std::max(worst, std::hypot(x[0] - b.last.at(id)[0], x[1] - b.last.at(id)[1]));
    double all = 0;
    MPI_Allreduce(&worst, &all, 1, MPI_DOUBLE, MPI_MAX, PETSC_COMM_WORLD);  // (rank 0 has the particles)
    return all;
  };
  const double dt = 0.4 * 0.02 / 10;  // the explicit CFL step
  const double d1 = difference(dt), d2 = difference(dt / 2), d4 = difference(dt / 4);
  if (world_rank() == 0)
    std::printf("implicit vs explicit, bar at t = 0.1 s: max position difference %.3e m at dt %.1e s, %.3e m at "
                "dt / 2, %.3e at dt / 4 (ratios %.2f, %.2f)\n", d1, dt, d2, d4, d1 / d2, d2 / d4);
  EXPECT_GT(d4, 0.0);
  for (double ratio : {d1 / d2, d2 / d4}) {  // first order: 2
    EXPECT_GT(ratio, 1.6);
    EXPECT_LT(ratio, 2.6);
  }
}

struct Slide {
  double s, exact, worst, settling, dx;
};
Slide slide_down_incline(const std::vector<std::string>& overrides, double mu = 0.2) {
  const double theta = M_PI / 6, g = 9.81;
  const double dx = 0.01, spacing = dx / 2;  // particles_per_cell = 4: 2 per axis
  const double y0 = 0.6;                      // the plane y = y0 - tan(theta) x
  const double length = 0.10, thick = 0.05;   // along the slope, normal to it
  auto plane_y = [&](double x) { return y0 - std::tan(theta) * x; };
  char buf[512];
  std::snprintf(buf, sizeof buf, R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [1.0, 0.7]
cell_size = %.17g
boundary = "slip"
[time]
end = 1.0
cfl = 0.4
[physics]
gravity = [0.0, %.17g]
[materials.block]
model = "neo_hookean"
density = 1000.0
youngs_modulus = 1e6
poisson_ratio = 0.3
[[colliders]]
shape = "plane"
point = [0.0, %.17g]
normal = [%.17g, %.17g]
boundary = "separate"
friction = %.17g
[output]
directory = "unused"
)",
                dx, -g, y0, std::sin(theta), std::cos(theta), mu);
  std::string toml = buf;
  // One box per lattice column x_c = (c + 1/2) spacing in [0.10, 0.10 + length cos(theta)].
  const double xa = 0.10, xb = xa + length * std::cos(theta);
  for (int c = int(xa / spacing); (c + 0.5) * spacing <= xb; ++c) {
    const double xc = (c + 0.5) * spacing;
    if (xc < xa) continue;
    const double lo = plane_y(xc) + 0.5 * spacing / std::cos(theta), hi = lo + thick / std::cos(theta);
    std::snprintf(buf, sizeof buf,
                  "[[bodies]]\nmaterial = \"block\"\nshape = \"box\"\nlower = [%.17g, %.17g]\n"
                  "upper = [%.17g, %.17g]\n",
                  xc - 0.1 * spacing, lo, xc + 0.1 * spacing, hi);
    toml += buf;
  }
  const Scene scene = test::scene_from(toml, overrides);
  Simulation<2> sim(PETSC_COMM_WORLD, scene);
  const auto& P = sim.particles();
  // Centre of mass along the slope (down, s_hat) and normal to it (n_hat).
  const double s_hat[2] = {std::cos(theta), -std::sin(theta)}, n_hat[2] = {std::sin(theta), std::cos(theta)};
  auto com = [&](double& s, double& n) {
    double m = 0, ms = 0, mn = 0;
    for (std::size_t p = 0; p < P.size(); ++p) {
      const double x = P.x[2 * p], y = P.x[2 * p + 1];
      m += P.mass[p];
      ms += P.mass[p] * (x * s_hat[0] + y * s_hat[1]);
      mn += P.mass[p] * (x * n_hat[0] + y * n_hat[1]);
    }
    m = allsum(m);
    s = allsum(ms) / m;
    n = allsum(mn) / m;
  };
  double s0, n0;
  com(s0, n0);
  const double a = g * std::max(0.0, std::sin(theta) - mu * std::cos(theta)), T = 0.35;  // 0: it sticks
  double worst = 0, s = 0, n = 0;
  while (sim.time() < T) {
    sim.step(std::min(sim.stable_dt(), T - sim.time()));
    com(s, n);
    const double t = sim.time(), exact = 0.5 * a * t * t;
    if (t >= 0.1 && exact > 0) worst = std::max(worst, std::abs((s - s0) / exact - 1));
  }
  const double exact = 0.5 * a * T * T;
  const double count = allsum(double(P.size()));  // collective: outside the rank-0 branch
  if (world_rank() == 0)
    std::printf("sliding block: %zu particles, s(%.2f) = %.5f m, exact %.5f m (%.2f %%), worst for t >= 0.1 s "
                "%.2f %%, normal settling %.2e m\n",
                size_t(count), T, s - s0, exact, 100 * ((s - s0) / exact - 1), 100 * worst,
                n - n0);
  return {s - s0, exact, worst, n - n0, dx};
}

// Tolerance 2 % (the issue's): grid contact is smeared over about a cell (the block settles by
// ~0.4 mm, part of a cell, and only the nodes below the plane carry the friction), and it
// takes a few steps to reach steady sliding. Measured (dx = 1 cm, 196 particles, 1 and 2
// ranks): 0.13 % at t = 0.35 s, at most 0.41 % for t >= 0.1 s. With mu = 0.4 (closer to
// tan theta) it is 1.3 % at the end, 4.4 % at t = 0.1 s: the start-up matters more there.
void expect_slides_as_coulomb(const Slide& r, bool early_times = true) {
  EXPECT_NEAR(r.s, r.exact, 0.02 * r.exact);
  if (early_times) EXPECT_LT(r.worst, 0.02);
  EXPECT_LT(std::abs(r.settling), r.dx);  // it rests on the plane: neither sinks through nor lifts off
}

TEST(Physics, BlockSlidesDownInclinedFrictionalPlane) { expect_slides_as_coulomb(slide_down_incline({})); }

// The same, implicit at 10x the explicit CFL step (cfl dx / c_p with the P-wave speed
// c_p = sqrt((lambda + 2 mu) / rho) = 36.7 m/s for E = 1e6 Pa, nu = 0.3: 1.09e-4 s), the
// friction in the solve with the contact's normal impulse lagged (implicit.cpp). The issue's
// tolerance, 2 % of 1/2 a t^2, at the end (t = 0.35 s). The block leads the exact law by an
// O(dt) velocity: measured 0.68 % at t = 0.35 s (2.4 % at t = 0.1 s, where s is small; with
// the friction after the solve, as before: 1.37 % and 4.6 %).
TEST(Physics, ImplicitBlockSlidesDownInclinedFrictionalPlaneAt10xStep) {
  const double E = 1e6, nu = 0.3, rho = 1000;
  const double lambda = E * nu / ((1 + nu) * (1 - 2 * nu)), mu = E / (2 * (1 + nu));
  const double dt = 10 * 0.4 * 0.01 / std::sqrt((lambda + 2 * mu) / rho);
  expect_slides_as_coulomb(slide_down_incline({"time.integrator=\"implicit\"", "time.dt=" + std::to_string(dt)}), false);
}

// Static friction: with friction 0.8 > tan(30 deg) = 0.577 the block must stay where it is,
// explicit and implicit at 10x the explicit step (whose friction is a smoothed stick, stopped
// after the solve where the friction can: implicit.cpp). Tolerance 0.1 dx = 1 mm in 0.35 s.
// Measured: explicit 0.12 mm, implicit 0.15 mm (6.9 mm without the stop after the solve).
TEST(Physics, BlockSticksOnSteepFrictionalPlane) {
  const double E = 1e6, nu = 0.3, rho = 1000;
  const double lambda = E * nu / ((1 + nu) * (1 - 2 * nu)), mu = E / (2 * (1 + nu));
  const double dt = 10 * 0.4 * 0.01 / std::sqrt((lambda + 2 * mu) / rho);
  for (const Slide& r : {slide_down_incline({}, 0.8),
                         slide_down_incline({"time.integrator=\"implicit\"", "time.dt=" + std::to_string(dt)}, 0.8)}) {
    EXPECT_LT(std::abs(r.s), 0.1 * r.dx);
    EXPECT_LT(std::abs(r.settling), r.dx);
  }
}
