// Unit tests of firn::collide (include/firn/boundary.hpp), the grid-node velocity projection
// every wall and collider goes through: sticky / slip / separate, Coulomb friction, and a
// moving obstacle (all rules apply to the velocity relative to the obstacle).
//
// The expected values are worked out by hand in the comments. The inputs are chosen so that
// the arithmetic is exact or nearly so (axis-aligned normals, small integers, a 3-4-5
// triangle), hence the tight tolerance kTol = 1e-14 m/s: a few ulp of velocities of size ~5.
// The oblique-normal cases go through 1/sqrt(2) and are checked to 1e-14 too (~50 ulp).
#include "firn/boundary.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace {

using firn::collide;
using firn::Vec;
using firn::WallType;

constexpr double kTol = 1e-14;

template <int dim>
void expect_vec_near(const Vec<dim>& got, const Vec<dim>& expected, const char* what) {
  EXPECT_LT((got - expected).norm(), kTol)
      << what << ": got (" << got.transpose() << "), expected (" << expected.transpose() << ")";
}

Vec<2> v2(double x, double y) { return Vec<2>(x, y); }
Vec<3> v3(double x, double y, double z) { return Vec<3>(x, y, z); }

// ---- sticky ------------------------------------------------------------------------------

TEST(Collide, StickyReturnsObstacleVelocity) {
  const Vec<2> n = v2(0, 1);
  // Static wall: the node stops, whatever its velocity and the friction coefficient.
  expect_vec_near<2>(collide<2>(v2(3, -2), n, WallType::sticky, 0.0), v2(0, 0), "approaching");
  expect_vec_near<2>(collide<2>(v2(3, 2), n, WallType::sticky, 0.5), v2(0, 0), "separating");
  // Moving obstacle: the node takes the obstacle's velocity.
  expect_vec_near<2>(collide<2>(v2(3, -2), n, WallType::sticky, 0.0, v2(0.5, -0.25)),
                     v2(0.5, -0.25), "moving obstacle");
  expect_vec_near<3>(collide<3>(v3(1, 2, 3), v3(1, 0, 0), WallType::sticky, 0.0, v3(-1, 4, 2)),
                     v3(-1, 4, 2), "3-D moving obstacle");
}

// ---- slip --------------------------------------------------------------------------------

TEST(Collide, SlipRemovesNormalComponentOnly) {
  const Vec<2> n = v2(0, 1);
  // v = (3, -2), n = (0, 1): v_n = -2 removed -> (3, 0).
  expect_vec_near<2>(collide<2>(v2(3, -2), n, WallType::slip, 0.0), v2(3, 0), "approaching");
  // Slip is bilateral: a separating normal component is removed as well -> (3, 0).
  expect_vec_near<2>(collide<2>(v2(3, 2), n, WallType::slip, 0.0), v2(3, 0), "separating");
  // Friction is a `separate` parameter only: slip ignores it and keeps the full tangential 3.
  expect_vec_near<2>(collide<2>(v2(3, -2), n, WallType::slip, 0.5), v2(3, 0), "friction ignored");
  // Oblique normal n = (1, 1)/sqrt(2), v = (2, 0): v_n = sqrt(2), v_n n = (1, 1),
  // tangential part (2, 0) - (1, 1) = (1, -1).
  const Vec<2> d = v2(1, 1) / std::sqrt(2.0);
  expect_vec_near<2>(collide<2>(v2(2, 0), d, WallType::slip, 0.0), v2(1, -1), "oblique");
  // 3-D, wall normal +x: v = (-5, 1, 2) -> (0, 1, 2).
  expect_vec_near<3>(collide<3>(v3(-5, 1, 2), v3(1, 0, 0), WallType::slip, 0.0), v3(0, 1, 2),
                     "3-D");
}

// The result of slip has no normal component and keeps the tangential one, for random inputs
// (rounding ~1e-15 for |v| <= 10; 1e-13).
TEST(Collide, SlipRandom) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-10.0, 10.0);
  for (int i = 0; i < 200; ++i) {
    const Vec<3> v = v3(u(rng), u(rng), u(rng));
    const Vec<3> n = v3(u(rng), u(rng), u(rng)).normalized();
    const Vec<3> r = collide<3>(v, n, WallType::slip, 0.3);
    EXPECT_NEAR(r.dot(n), 0.0, 1e-13);
    EXPECT_LT(((v - r) - v.dot(n) * n).norm(), 1e-13);  // only the normal part was removed
  }
}

// ---- separate ----------------------------------------------------------------------------

TEST(Collide, SeparateLeavesSeparatingVelocityUnchanged) {
  const Vec<2> n = v2(0, 1);
  // v_n = +2 > 0: moving away from the wall, free, even with friction (returned exactly).
  EXPECT_EQ(collide<2>(v2(3, 2), n, WallType::separate, 0.0), v2(3, 2));
  EXPECT_EQ(collide<2>(v2(3, 2), n, WallType::separate, 0.5), v2(3, 2));
  // v_n = 0: tangential motion along the wall, no approach, hence no friction either.
  EXPECT_EQ(collide<2>(v2(3, 0), n, WallType::separate, 0.5), v2(3, 0));
}

TEST(Collide, SeparateRemovesApproachingNormalComponent) {
  const Vec<2> n = v2(0, 1);
  // v = (3, -2), no friction: v_n = -2 removed -> (3, 0).
  expect_vec_near<2>(collide<2>(v2(3, -2), n, WallType::separate, 0.0), v2(3, 0), "2-D");
  // 3-D, wall normal -z (upper face): v = (1, 2, 4) approaches it (v_n = -4) -> (1, 2, 0).
  expect_vec_near<3>(collide<3>(v3(1, 2, 4), v3(0, 0, -1), WallType::separate, 0.0),
                     v3(1, 2, 0), "3-D");
}

TEST(Collide, SeparateCoulombFriction) {
  const Vec<2> n = v2(0, 1);
  // v = (3, -2): |v_t| = 3, |v_n| = 2.
  // mu = 0.5: loss = 0.5 * 2 = 1, |v_t| 3 -> 2, direction kept: (2, 0).
  expect_vec_near<2>(collide<2>(v2(3, -2), n, WallType::separate, 0.5), v2(2, 0), "mu 0.5");
  // mu = 0.25, tangential pointing -x: loss = 0.5, |v_t| 3 -> 2.5: (-2.5, 0).
  expect_vec_near<2>(collide<2>(v2(-3, -2), n, WallType::separate, 0.25), v2(-2.5, 0), "mu 0.25");
  // mu = 1.5: loss = 3 = |v_t| exactly: stops -> (0, 0).
  expect_vec_near<2>(collide<2>(v2(3, -2), n, WallType::separate, 1.5), v2(0, 0), "loss = |vt|");
  // mu = 2: loss = 4 > |v_t| = 3: clamped to zero, not reversed to (-1, 0).
  expect_vec_near<2>(collide<2>(v2(3, -2), n, WallType::separate, 2.0), v2(0, 0), "clamped");
  // Purely normal approach with friction: v_t = 0 stays 0 (no division by |v_t| = 0).
  const Vec<2> r = collide<2>(v2(0, -2), n, WallType::separate, 0.5);
  EXPECT_TRUE(r.allFinite());
  expect_vec_near<2>(r, v2(0, 0), "normal approach");
  // 3-D: v = (3, 4, -5), n = +z, mu = 0.2: loss = 1, |v_t| = 5 -> 4, v_t scaled by 4/5:
  // (2.4, 3.2, 0).
  expect_vec_near<3>(collide<3>(v3(3, 4, -5), v3(0, 0, 1), WallType::separate, 0.2),
                     v3(2.4, 3.2, 0), "3-D");
  // Oblique: n = (1, 1)/sqrt(2), v = (1, -3): v_n = -2/sqrt(2) = -sqrt(2),
  // v_n n = (-1, -1), v_t = (2, -2) with |v_t| = 2 sqrt(2); mu = 0.5: loss = sqrt(2)/2,
  // factor 1 - (sqrt(2)/2)/(2 sqrt(2)) = 3/4 -> (1.5, -1.5).
  const Vec<2> d = v2(1, 1) / std::sqrt(2.0);
  expect_vec_near<2>(collide<2>(v2(1, -3), d, WallType::separate, 0.5), v2(1.5, -1.5), "oblique");
}

// ---- moving obstacle ---------------------------------------------------------------------
// Everything happens in the obstacle's frame: rel = v - v_obstacle is projected, then
// v_obstacle is added back.

TEST(Collide, MovingObstacleSlip) {
  const Vec<2> n = v2(0, 1), vo = v2(1, 1);
  // v = (4, -1): rel = (3, -2) -> (3, 0), back: (4, 1).
  expect_vec_near<2>(collide<2>(v2(4, -1), n, WallType::slip, 0.0, vo), v2(4, 1), "slip");
  // A floor moving up at 1 m/s: a node at rest is pushed up with it, (0, 0) -> (0, 1).
  expect_vec_near<2>(collide<2>(v2(0, 0), n, WallType::slip, 0.0, v2(0, 1)), v2(0, 1),
                     "pushed by the floor");
}

TEST(Collide, MovingObstacleSeparate) {
  const Vec<2> n = v2(0, 1), vo = v2(1, 1);
  // v = (4, -1): rel = (3, -2), approaching; no friction -> rel (3, 0) -> (4, 1).
  expect_vec_near<2>(collide<2>(v2(4, -1), n, WallType::separate, 0.0, vo), v2(4, 1), "mu 0");
  // Same with mu = 0.5: rel_t 3 -> 2 -> (3, 1).
  expect_vec_near<2>(collide<2>(v2(4, -1), n, WallType::separate, 0.5, vo), v2(3, 1), "mu 0.5");
  // Friction drags the node along with a sliding obstacle: v = (0, -1), vo = (2, 0),
  // rel = (-2, -1), mu = 1: loss 1, rel_t -2 -> -1, result (2, 0) + (-1, 0) = (1, 0).
  expect_vec_near<2>(collide<2>(v2(0, -1), n, WallType::separate, 1.0, v2(2, 0)), v2(1, 0),
                     "dragged by the obstacle");
  // v = (4, 0.5) moves away from the wall in the lab frame but approaches the wall moving up at
  // 1 m/s: rel = (3, -0.5), the normal part is removed -> (4, 1).
  expect_vec_near<2>(collide<2>(v2(4, 0.5), n, WallType::separate, 0.0, vo), v2(4, 1),
                     "approaching in the obstacle frame");
  // Conversely v = (1, -1) approaches in the lab frame but separates from a wall receding at
  // vo = (0, -2): rel = (1, 1), free -> unchanged (1, -1).
  EXPECT_EQ(collide<2>(v2(1, -1), n, WallType::separate, 0.5, v2(0, -2)), v2(1, -1));
}

// Separate, random inputs: the result never approaches the obstacle, never gains tangential
// speed relative to it, and loses exactly min(|rel_t|, mu |rel_n|) of it. Rounding ~1e-14 for
// |v| <= 10; tolerance 1e-12.
TEST(Collide, SeparateRandom) {
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> u(-10.0, 10.0), uf(0.0, 1.0);
  for (int i = 0; i < 500; ++i) {
    const Vec<3> v = v3(u(rng), u(rng), u(rng)), vo = v3(u(rng), u(rng), u(rng));
    const Vec<3> n = v3(u(rng), u(rng), u(rng)).normalized();
    const double mu = uf(rng);
    const Vec<3> r = collide<3>(v, n, WallType::separate, mu, vo);
    const Vec<3> rel = v - vo, rrel = r - vo;
    const double vn = rel.dot(n);
    const Vec<3> vt = rel - vn * n;
    EXPECT_GE(rrel.dot(n), -1e-12);
    if (vn >= 0) {
      EXPECT_EQ(r, v);
    } else {
      EXPECT_NEAR(rrel.dot(n), 0.0, 1e-12);
      const double expected_t = std::max(0.0, vt.norm() - mu * -vn);
      EXPECT_NEAR(rrel.norm(), expected_t, 1e-12);
      // Direction kept (no reversal): rrel is a non-negative multiple of vt.
      EXPECT_GE(rrel.dot(vt), -1e-12);
    }
  }
}

}  // namespace
