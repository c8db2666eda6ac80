// Unit tests of the analytic collider geometry (include/firn/boundary.hpp): the signed distance
// phi (negative inside the obstacle / on the non-material side of a plane) and the outward unit
// normal (into the material) of every shape, against values worked out by hand (3-4-5 and
// 2-3-6-7 triangles, so the arithmetic is exact or nearly so: kTol = 1e-14), inside and
// outside, and a moving obstacle displaced by velocity * t. Plus a finite-difference check that
// the normal is the gradient of phi wherever phi is smooth, and the bounding boxes.
#include "firn/boundary.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace {

using firn::collider_bounds;
using firn::collider_distance;
using firn::ColliderShape;
using firn::ColliderSpec;
using firn::Contact;
using firn::Vec;

constexpr double kTol = 1e-14;

template <int dim>
void expect_contact(const ColliderSpec& c, const Vec<dim>& x, double t, double phi, const Vec<dim>& n,
                    const char* what) {
  const Contact<dim> got = collider_distance<dim>(c, x, t);
  EXPECT_NEAR(got.phi, phi, kTol) << what;
  EXPECT_LT((got.normal - n).norm(), kTol)
      << what << ": normal (" << got.normal.transpose() << "), expected (" << n.transpose() << ")";
}

Vec<2> v2(double x, double y) { return Vec<2>(x, y); }
Vec<3> v3(double x, double y, double z) { return Vec<3>(x, y, z); }

ColliderSpec plane(std::array<double, 3> point, std::array<double, 3> normal) {
  ColliderSpec c;
  c.shape = ColliderShape::plane;
  c.point = point;
  c.normal = normal;
  return c;
}

ColliderSpec sphere(std::array<double, 3> center, double r) {
  ColliderSpec c;
  c.shape = ColliderShape::sphere;
  c.center = center;
  c.radius = r;
  return c;
}

ColliderSpec box(std::array<double, 3> lo, std::array<double, 3> hi) {
  ColliderSpec c;
  c.shape = ColliderShape::box;
  c.lower = lo;
  c.upper = hi;
  return c;
}

ColliderSpec cylinder(std::array<double, 3> center, double r, double h, int axis) {
  ColliderSpec c;
  c.shape = ColliderShape::cylinder;
  c.center = center;
  c.radius = r;
  c.height = h;
  c.axis = axis;
  return c;
}

TEST(ColliderGeometry, Plane) {
  // Through (0, 0.2) with unit normal (0.6, 0.8): phi = 0.6 x + 0.8 (y - 0.2).
  const ColliderSpec c = plane({0, 0.2, 0}, {0.6, 0.8, 0});
  expect_contact<2>(c, v2(1, 1), 0, 0.6 + 0.64, v2(0.6, 0.8), "material side");
  expect_contact<2>(c, v2(0, 0), 0, -0.16, v2(0.6, 0.8), "below the plane");
  expect_contact<2>(c, v2(-0.8, 0.8), 0, 0.0, v2(0.6, 0.8), "on the plane");
  // 3-D: the plane z = 1, normal -z (material below).
  const ColliderSpec c3 = plane({5, 5, 1}, {0, 0, -1});
  expect_contact<3>(c3, v3(7, -3, 0.25), 0, 0.75, v3(0, 0, -1), "3-D material side");
  expect_contact<3>(c3, v3(0, 0, 3), 0, -2.0, v3(0, 0, -1), "3-D beyond the plane");
}

TEST(ColliderGeometry, Sphere) {
  const ColliderSpec c = sphere({1, 2, 0}, 0.5);
  expect_contact<2>(c, v2(4, 6), 0, 4.5, v2(0.6, 0.8), "outside");
  expect_contact<2>(c, v2(1.3, 2.4), 0, 0.0, v2(0.6, 0.8), "on the circle");
  expect_contact<2>(c, v2(1, 1.9), 0, -0.4, v2(0, -1), "inside");
  expect_contact<2>(c, v2(1, 2), 0, -0.5, v2(0, 1), "at the centre: the +last-axis normal");
  const ColliderSpec c3 = sphere({0, 0, 0}, 1.0);
  expect_contact<3>(c3, v3(2, 3, 6), 0, 6.0, v3(2, 3, 6) / 7.0, "3-D outside");
  expect_contact<3>(c3, v3(0, -0.25, 0), 0, -0.75, v3(0, -1, 0), "3-D inside");
}

TEST(ColliderGeometry, Box) {
  // [0, 2] x [0, 1]: centre (1, 0.5), half extents (1, 0.5).
  const ColliderSpec c = box({0, 0, 0}, {2, 1, 0});
  expect_contact<2>(c, v2(3, 1), 0, 1.0, v2(1, 0), "outside, facing the x_upper face");
  expect_contact<2>(c, v2(5, 5), 0, 5.0, v2(0.6, 0.8), "outside the upper corner (3-4-5)");
  expect_contact<2>(c, v2(-3, -4), 0, 5.0, v2(-0.6, -0.8), "outside the lower corner");
  expect_contact<2>(c, v2(1, -0.25), 0, 0.25, v2(0, -1), "below the box");
  expect_contact<2>(c, v2(1.8, 0.5), 0, -0.2, v2(1, 0), "inside, nearest face x_upper");
  expect_contact<2>(c, v2(1, 0.9), 0, -0.1, v2(0, 1), "inside, nearest face y_upper");
  expect_contact<2>(c, v2(0.25, 0.5), 0, -0.25, v2(-1, 0), "inside, nearest face x_lower");
  expect_contact<2>(c, v2(2, 0.5), 0, 0.0, v2(1, 0), "on the face");
  const ColliderSpec c3 = box({0, 0, 0}, {1, 1, 1});
  expect_contact<3>(c3, v3(2, 2, 2), 0, std::sqrt(3.0), v3(1, 1, 1) / std::sqrt(3.0), "3-D corner");
  expect_contact<3>(c3, v3(0.5, 0.5, 0.1), 0, -0.1, v3(0, 0, -1), "3-D inside");
}

TEST(ColliderGeometry, Cylinder) {
  // Axis z through the origin, radius 1, height 2 (z in [-1, 1]).
  const ColliderSpec c = cylinder({0, 0, 0}, 1.0, 2.0, 2);
  expect_contact<3>(c, v3(3, 4, 0), 0, 4.0, v3(0.6, 0.8, 0), "beside the mantle");
  expect_contact<3>(c, v3(0, 0, 3), 0, 2.0, v3(0, 0, 1), "above the top cap");
  expect_contact<3>(c, v3(0.5, 0, -3), 0, 2.0, v3(0, 0, -1), "below the bottom cap");
  expect_contact<3>(c, v3(4, 0, 5), 0, 5.0, v3(0.6, 0, 0.8), "beyond the rim (3-4-5)");
  expect_contact<3>(c, v3(0.5, 0, 0), 0, -0.5, v3(1, 0, 0), "inside, nearest the mantle");
  expect_contact<3>(c, v3(0, 0.1, -0.9), 0, -0.1, v3(0, 0, -1), "inside, nearest the bottom cap");
  expect_contact<3>(c, v3(0, 1, 0), 0, 0.0, v3(0, 1, 0), "on the mantle");
  // Axis x: the radial plane is (y, z).
  const ColliderSpec cx = cylinder({0, 0, 0}, 1.0, 2.0, 0);
  expect_contact<3>(cx, v3(0, 3, 4), 0, 4.0, v3(0, 0.6, 0.8), "axis x, beside the mantle");
  expect_contact<3>(cx, v3(-1.5, 0, 0.5), 0, 0.5, v3(-1, 0, 0), "axis x, beyond the lower cap");
  // In 2-D a cylinder (rejected by the parser) never touches anything.
  EXPECT_TRUE(std::isinf(collider_distance<2>(c, v2(0, 0), 0).phi));
}

TEST(ColliderGeometry, MovingObstacleIsDisplacedByVelocityTimesT) {
  // Each shape at time t equals the same shape built at its displaced position, at t = 0.
  ColliderSpec p = plane({0, 0.2, 0}, {0.6, 0.8, 0});
  p.velocity = {0, 1, 0};  // at t = 0.5 the plane passes through (0, 0.7)
  expect_contact<2>(p, v2(1, 1), 0.5, 0.6 + 0.8 * 0.3, v2(0.6, 0.8), "moving plane");

  ColliderSpec s = sphere({1, 2, 0}, 0.5);
  s.velocity = {2, 0, 0};  // centre (4, 2) at t = 1.5
  expect_contact<2>(s, v2(4, 2.5), 1.5, 0.0, v2(0, 1), "moving disk: on its new rim");
  expect_contact<2>(s, v2(4, 2.25), 1.5, -0.25, v2(0, 1), "moving disk: inside at its new place");
  expect_contact<2>(s, v2(1, 2), 1.5, 2.5, v2(-1, 0), "moving disk: its old centre is now outside");

  ColliderSpec b = box({0, 0, 0}, {2, 1, 0});
  b.velocity = {0, -1, 0};  // [0, 2] x [-2, -1] at t = 2
  expect_contact<2>(b, v2(1, -0.5), 2.0, 0.5, v2(0, 1), "moving box: above it");
  expect_contact<2>(b, v2(1, 0.5), 0.0, -0.5, v2(0, 1), "the same point at t = 0 is inside");

  ColliderSpec c = cylinder({0, 0, 0}, 1.0, 2.0, 2);
  c.velocity = {1, 0, -0.5};  // centre (3, 0, -1.5) at t = 3
  expect_contact<3>(c, v3(6, 4, -1.5), 3.0, 4.0, v3(0.6, 0.8, 0), "moving cylinder");
}

// The normal is the gradient of phi where phi is smooth (central differences, h = 1e-6):
// this ties the sign convention (phi grows into the material) to the normal's direction.
TEST(ColliderGeometry, NormalIsTheGradientOfPhi) {
  const ColliderSpec shapes[] = {plane({0.1, 0.2, 0.3}, {0.48, 0.6, 0.64}), sphere({0.5, 0.4, 0.3}, 0.3),
                                 box({0.2, 0.3, 0.1}, {0.6, 0.5, 0.7}), cylinder({0.4, 0.5, 0.5}, 0.2, 0.4, 1)};
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-0.5, 1.5);
  const double h = 1e-6;
  for (const ColliderSpec& c : shapes) {
    int checked = 0;
    for (int trial = 0; trial < 200; ++trial) {
      const Vec<3> x(u(rng), u(rng), u(rng));
      const Contact<3> at = collider_distance<3>(c, x, 0.0);
      Vec<3> grad;
      bool smooth = true;
      for (int d = 0; d < 3; ++d) {
        Vec<3> xp = x, xm = x;
        xp[d] += h;
        xm[d] -= h;
        const Contact<3> p = collider_distance<3>(c, xp, 0.0), m = collider_distance<3>(c, xm, 0.0);
        grad[d] = (p.phi - m.phi) / (2 * h);
        // Skip points within h of a kink (the normal jumps there: medial planes inside a box...).
        smooth = smooth && (p.normal - at.normal).norm() < 1e-3 && (m.normal - at.normal).norm() < 1e-3;
      }
      if (!smooth) continue;
      ++checked;
      EXPECT_NEAR(at.normal.norm(), 1.0, 1e-12) << firn::to_string(c.shape);
      EXPECT_LT((grad - at.normal).norm(), 1e-6)
          << firn::to_string(c.shape) << " at (" << x.transpose() << "): grad (" << grad.transpose()
          << "), normal (" << at.normal.transpose() << ")";
    }
    EXPECT_GT(checked, 150) << firn::to_string(c.shape);
  }
}

TEST(ColliderGeometry, BoundingBoxes) {
  std::array<double, 3> lo, hi;
  EXPECT_FALSE(collider_bounds(plane({0, 0, 0}, {0, 1, 0}), 2, 0.0, lo, hi));
  ColliderSpec s = sphere({1, 2, 0}, 0.5);
  s.velocity = {2, -1, 0};
  ASSERT_TRUE(collider_bounds(s, 2, 1.0, lo, hi));
  EXPECT_DOUBLE_EQ(lo[0], 2.5);
  EXPECT_DOUBLE_EQ(hi[0], 3.5);
  EXPECT_DOUBLE_EQ(lo[1], 0.5);
  EXPECT_DOUBLE_EQ(hi[1], 1.5);
  ASSERT_TRUE(collider_bounds(cylinder({0, 0, 0}, 1.0, 4.0, 1), 3, 0.0, lo, hi));
  EXPECT_EQ(lo, (std::array<double, 3>{-1, -2, -1}));
  EXPECT_EQ(hi, (std::array<double, 3>{1, 2, 1}));
  ASSERT_TRUE(collider_bounds(box({0, 1, 2}, {3, 4, 5}), 3, 0.0, lo, hi));
  EXPECT_EQ(lo, (std::array<double, 3>{0, 1, 2}));
  EXPECT_EQ(hi, (std::array<double, 3>{3, 4, 5}));
}

}  // namespace
