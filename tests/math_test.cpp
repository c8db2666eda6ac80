// Unit tests of include/firn/math.hpp: the B-spline interpolation kernels and polar_rotation.
//
// Kernels: the transfer code (P2G/G2P, MLS-MPM/APIC) relies on four properties of the weights
// w[a] for nodes base + a at offset fx = xg - base:
//   partition of unity        sum_a w[a]            = 1          (mass/momentum conservation)
//   linear completeness       sum_a w[a] (a - fx)   = 0          (exact transfer of affine fields)
//   second moment             sum_a w[a] (a - fx)^2 = 1/inertia_inv  (D_p = dx^2/inertia_inv I)
//   consistent derivative     dw = d w / d fx,  hence sum_a dw[a] = 0
// All four are polynomial identities, so they hold to rounding error; the tolerances below are a
// few hundred ulps, while any wrong coefficient in the weights breaks them at O(0.01..1).
//
// polar_rotation: R orthogonal, det R = +1, and S = R^T F symmetric positive semi-definite.
//
// svd_rotations (3-D one-sided Jacobi, 2-D closed form) on the matrix families a simulation
// produces: near-identity, strongly stretched, repeated and nearly repeated, rank-deficient
// (rank 2, 1, 0), inverted; against Eigen's JacobiSVD and a long-double reference. The
// tolerances are in units of eps |F| (eps = 2.2e-16) and about 20x what was measured
// (printed by the tests), so they catch a loss of a few digits, not just a wrong sign.
#include "firn/math.hpp"
#include "firn/svd_batch.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "random_matrices.hpp"

namespace {

using firn::CubicBSpline;
using firn::Mat;
using firn::test::random_matrix;
using firn::test::random_rotation;
using firn::QuadraticBSpline;
using firn::Vec;

// Valid offset range [lo, hi) of each kernel, as documented in math.hpp.
template <class K>
struct Range;
template <>
struct Range<QuadraticBSpline> {
  static constexpr double lo = 0.5, hi = 1.5;
};
template <>
struct Range<CubicBSpline> {
  static constexpr double lo = 1.0, hi = 2.0;
};

// Random offsets in [lo, hi), plus the two ends (lo exactly, and just below hi), where a wrong
// piece boundary in a piecewise kernel would show.
template <class K>
std::vector<double> sample_offsets(unsigned seed, int n = 2000) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(Range<K>::lo, Range<K>::hi);
  std::vector<double> fx = {Range<K>::lo, std::nextafter(Range<K>::hi, 0.0),
                            0.5 * (Range<K>::lo + Range<K>::hi)};
  for (int i = 0; i < n; ++i) fx.push_back(u(rng));
  return fx;
}

template <class K>
class KernelTest : public ::testing::Test {};
using Kernels = ::testing::Types<QuadraticBSpline, CubicBSpline>;
TYPED_TEST_SUITE(KernelTest, Kernels);

// Rounding tolerance for sums of support (<= 4) terms of size <= 1 built from a few products:
// ~1e-15 in practice; 1e-13 leaves margin yet is 10^10 below any real coefficient error.
constexpr double kExact = 1e-13;

// base(xg) must put fx = xg - base into the kernel's valid range, for positive and negative
// xg (floor, not truncation toward zero: static_cast<int>(-0.3) would be 0, not -1).
TYPED_TEST(KernelTest, BaseGivesOffsetInValidRange) {
  using K = TypeParam;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-50.0, 50.0);
  for (int i = 0; i < 2000; ++i) {
    const double xg = u(rng);
    const double fx = xg - K::base(xg);
    EXPECT_GE(fx, Range<K>::lo) << "xg = " << xg;
    EXPECT_LT(fx, Range<K>::hi) << "xg = " << xg;
  }
  // Node positions exactly (fx on the range's lower end).
  for (int i = -3; i <= 3; ++i) {
    const double xg = i + (Range<K>::lo - std::floor(Range<K>::lo));  // i + 0.5 or i
    const double fx = xg - K::base(xg);
    EXPECT_GE(fx, Range<K>::lo) << "xg = " << xg;
    EXPECT_LT(fx, Range<K>::hi) << "xg = " << xg;
  }
}

TYPED_TEST(KernelTest, WeightsNonNegative) {
  using K = TypeParam;
  for (double fx : sample_offsets<K>(1)) {
    double w[K::support], dw[K::support];
    K::weights(fx, w, dw);
    for (int a = 0; a < K::support; ++a) EXPECT_GE(w[a], 0.0) << "fx = " << fx << " a = " << a;
  }
}

TYPED_TEST(KernelTest, PartitionOfUnity) {
  using K = TypeParam;
  for (double fx : sample_offsets<K>(2)) {
    double w[K::support], dw[K::support];
    K::weights(fx, w, dw);
    double sum = 0;
    for (int a = 0; a < K::support; ++a) sum += w[a];
    EXPECT_NEAR(sum, 1.0, kExact) << "fx = " << fx;
  }
}

// sum_a w[a] (base + a) = xg, i.e. sum_a w[a] (a - fx) = 0 (given partition of unity).
// Checked in both forms: the first at random xg through base(), the second at random fx.
TYPED_TEST(KernelTest, LinearCompleteness) {
  using K = TypeParam;
  for (double fx : sample_offsets<K>(3)) {
    double w[K::support], dw[K::support];
    K::weights(fx, w, dw);
    double m1 = 0;
    for (int a = 0; a < K::support; ++a) m1 += w[a] * (a - fx);
    EXPECT_NEAR(m1, 0.0, kExact) << "fx = " << fx;
  }
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-20.0, 20.0);
  for (int i = 0; i < 1000; ++i) {
    const double xg = u(rng);
    const int base = K::base(xg);
    double w[K::support], dw[K::support];
    K::weights(xg - base, w, dw);
    double x = 0;
    for (int a = 0; a < K::support; ++a) x += w[a] * (base + a);
    // |xg| <= 20: rounding scales with the magnitude of the node indices.
    EXPECT_NEAR(x, xg, 20 * kExact) << "xg = " << xg;
  }
}

// sum_a w[a] (a - fx)^2 = 1/inertia_inv: the MLS/APIC inertia D_p = dx^2 / inertia_inv I is
// exact only because of this identity (1/4 quadratic, 1/3 cubic: the variance of the B-spline,
// support/12). A kernel whose inertia_inv did not match its weights would make APIC/MLS lose
// angular momentum.
TYPED_TEST(KernelTest, SecondMomentMatchesInertiaInv) {
  using K = TypeParam;
  const double expected = std::is_same_v<K, QuadraticBSpline> ? 0.25 : 1.0 / 3.0;
  EXPECT_DOUBLE_EQ(1.0 / K::inertia_inv, expected);
  for (double fx : sample_offsets<K>(5)) {
    double w[K::support], dw[K::support];
    K::weights(fx, w, dw);
    double m2 = 0;
    for (int a = 0; a < K::support; ++a) m2 += w[a] * (a - fx) * (a - fx);
    EXPECT_NEAR(m2, 1.0 / K::inertia_inv, kExact) << "fx = " << fx;
  }
}

// dw against central finite differences of w. h = 1e-5: truncation error h^2/6 max|w'''|
// <= 1e-10/6 * 3 (w''' = 0 for quadratic pieces, |w'''| <= 3 for cubic) and rounding error
// ~1e-16/h = 1e-11, so 1e-7 has a wide margin; a wrong sign or factor in dw gives >= 1e-2.
// Near the ends of the range fx +- h leaves [lo, hi), which is fine: the quadratic weights are
// single polynomials in fx, and the cubic B-spline is C^2 across its knots (integer fx), so the
// central difference there is still O(h^2) accurate.
TYPED_TEST(KernelTest, DerivativeMatchesFiniteDifference) {
  using K = TypeParam;
  const double h = 1e-5;
  for (double fx : sample_offsets<K>(6)) {
    double w[K::support], dw[K::support], wp[K::support], wm[K::support], scratch[K::support];
    K::weights(fx, w, dw);
    K::weights(fx + h, wp, scratch);
    K::weights(fx - h, wm, scratch);
    for (int a = 0; a < K::support; ++a) {
      EXPECT_NEAR(dw[a], (wp[a] - wm[a]) / (2 * h), 1e-7) << "fx = " << fx << " a = " << a;
    }
  }
}

TYPED_TEST(KernelTest, DerivativesSumToZero) {
  using K = TypeParam;
  for (double fx : sample_offsets<K>(7)) {
    double w[K::support], dw[K::support];
    K::weights(fx, w, dw);
    double sum = 0;
    for (int a = 0; a < K::support; ++a) sum += dw[a];
    EXPECT_NEAR(sum, 0.0, kExact) << "fx = " << fx;
  }
}

// Derivative of linear completeness: sum_a dw[a] (a - fx) = 1 (so that sum_a grad w_a x_a = I,
// what makes the MLS/USL velocity gradient of an affine field exact).
TYPED_TEST(KernelTest, DerivativeFirstMoment) {
  using K = TypeParam;
  for (double fx : sample_offsets<K>(8)) {
    double w[K::support], dw[K::support];
    K::weights(fx, w, dw);
    double m = 0;
    for (int a = 0; a < K::support; ++a) m += dw[a] * (a - fx);
    EXPECT_NEAR(m, 1.0, kExact) << "fx = " << fx;
  }
}

// Hand values with the particle on a node (fx = 1, node base + 1):
// quadratic N(0) = 3/4, N(+-1) = 1/8;  cubic N(0) = 2/3, N(+-1) = 1/6, N(2) = 0.
TEST(Kernel, HandValuesOnNode) {
  double w[4], dw[4];
  QuadraticBSpline::weights(1.0, w, dw);
  EXPECT_NEAR(w[0], 0.125, kExact);
  EXPECT_NEAR(w[1], 0.75, kExact);
  EXPECT_NEAR(w[2], 0.125, kExact);
  EXPECT_NEAR(dw[0], -0.5, kExact);  // w0 = (1.5 - fx)^2 / 2, w0' = -(1.5 - fx)
  EXPECT_NEAR(dw[1], 0.0, kExact);
  EXPECT_NEAR(dw[2], 0.5, kExact);

  CubicBSpline::weights(1.0, w, dw);
  EXPECT_NEAR(w[0], 1.0 / 6, kExact);
  EXPECT_NEAR(w[1], 2.0 / 3, kExact);
  EXPECT_NEAR(w[2], 1.0 / 6, kExact);
  EXPECT_NEAR(w[3], 0.0, kExact);
  EXPECT_NEAR(dw[0], -0.5, kExact);
  EXPECT_NEAR(dw[1], 0.0, kExact);
  EXPECT_NEAR(dw[2], 0.5, kExact);
  EXPECT_NEAR(dw[3], 0.0, kExact);
}

// ------------------------------------------------------------------------------------------
// polar_rotation

// A random F with det F > 0, not too close to singular (det >= 0.05 |F|^dim) so the polar
// factor is well conditioned and the tolerances below are meaningful.
template <int dim>
Mat<dim> random_F(std::mt19937& rng) {
  for (;;) {
    Mat<dim> F = random_matrix<dim>(rng, 2.0);
    if (F.determinant() >= 0.05 * std::pow(F.norm(), dim)) return F;
  }
}

// Checks R is a rotation and R^T F is symmetric PSD. Rounding: the SVD (3-D) and the hypot
// formula (2-D) are backward stable, errors ~ 10 ulp relative to |F|; 1e-12 is ~5000 ulp, while
// a non-polar rotation (e.g. U V^T with a wrong sign, or the transpose) is off by O(1).
template <int dim>
void expect_polar(const Mat<dim>& F) {
  const Mat<dim> R = firn::polar_rotation<dim>(F);
  const Mat<dim> I = Mat<dim>::Identity();
  EXPECT_LT((R.transpose() * R - I).norm(), 1e-12) << "F =\n" << F;
  EXPECT_NEAR(R.determinant(), 1.0, 1e-12) << "F =\n" << F;
  const Mat<dim> S = R.transpose() * F;
  EXPECT_LT((S - S.transpose()).norm(), 1e-12 * F.norm()) << "F =\n" << F << "\nS =\n" << S;
  const Eigen::SelfAdjointEigenSolver<Mat<dim>> eig(0.5 * (S + S.transpose()));
  EXPECT_GE(eig.eigenvalues().minCoeff(), -1e-12 * F.norm()) << "F =\n" << F << "\nS =\n" << S;
}

TEST(PolarRotation, RandomF2D) {
  std::mt19937 rng(21);
  for (int i = 0; i < 500; ++i) expect_polar<2>(random_F<2>(rng));
}

TEST(PolarRotation, RandomF3D) {
  std::mt19937 rng(22);
  for (int i = 0; i < 500; ++i) expect_polar<3>(random_F<3>(rng));
}

// Near identity (the common case in a simulation) and F = rotation * stretch built explicitly,
// where the expected R is known exactly.
template <int dim>
void known_factors(unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.2, 3.0);
  for (int i = 0; i < 200; ++i) {
    expect_polar<dim>(Mat<dim>::Identity() + random_matrix<dim>(rng, 0.2));
    const Mat<dim> Q = random_rotation<dim>(rng);
    const Mat<dim> V = random_rotation<dim>(rng);
    Vec<dim> s;
    for (int k = 0; k < dim; ++k) s(k) = u(rng);
    const Mat<dim> S = V * s.asDiagonal() * V.transpose();  // SPD stretch
    const Mat<dim> F = Q * S;
    // Error of R ~ eps * cond(S) <= eps * 15 here; 1e-12 is ample.
    EXPECT_LT((firn::polar_rotation<dim>(F) - Q).norm(), 1e-12) << "F =\n" << F;
  }
}
TEST(PolarRotation, KnownFactors2D) { known_factors<2>(23); }
TEST(PolarRotation, KnownFactors3D) { known_factors<3>(24); }

TEST(PolarRotation, PureRotationIsItself) {
  std::mt19937 rng(25);
  for (int i = 0; i < 200; ++i) {
    const Mat<2> Q2 = random_rotation<2>(rng);
    EXPECT_LT((firn::polar_rotation<2>(Q2) - Q2).norm(), 1e-13);
    const Mat<3> Q3 = random_rotation<3>(rng);
    EXPECT_LT((firn::polar_rotation<3>(Q3) - Q3).norm(), 1e-13);
  }
  EXPECT_EQ(firn::polar_rotation<2>(Mat<2>::Identity()), Mat<2>::Identity());
  EXPECT_LT((firn::polar_rotation<3>(Mat<3>::Identity()) - Mat<3>::Identity()).norm(), 1e-15);
}

// FixedCorotated allows inverted elements (det F < 0): R must still be a proper rotation.
// (S = R^T F is then symmetric but indefinite, so only orthogonality and det are checked.)
TEST(PolarRotation, InvertedFStillGivesRotation) {
  std::mt19937 rng(26);
  for (int i = 0; i < 200; ++i) {
    Mat<2> F2 = random_F<2>(rng);
    F2.row(0) *= -1;
    Mat<2> R2 = firn::polar_rotation<2>(F2);
    EXPECT_LT((R2.transpose() * R2 - Mat<2>::Identity()).norm(), 1e-12);
    EXPECT_NEAR(R2.determinant(), 1.0, 1e-12);
    Mat<3> F3 = random_F<3>(rng);
    F3.row(0) *= -1;
    Mat<3> R3 = firn::polar_rotation<3>(F3);
    EXPECT_LT((R3.transpose() * R3 - Mat<3>::Identity()).norm(), 1e-12);
    EXPECT_NEAR(R3.determinant(), 1.0, 1e-12);
    const Mat<3> S3 = R3.transpose() * F3;
    EXPECT_LT((S3 - S3.transpose()).norm(), 1e-12 * F3.norm());
  }
}

// ------------------------------------------------------------------------------------------
// svd_rotations: accuracy and conventions

constexpr double kEps = std::numeric_limits<double>::epsilon();

template <int dim>
Mat<dim> with_singular(std::mt19937& rng, const Vec<dim>& sigma) {
  return random_rotation<dim>(rng) * sigma.asDiagonal() * random_rotation<dim>(rng).transpose();
}

// Worst errors over a family, in units of eps |F| (reconstruction, sigma) and eps (U, V).
struct SvdErrors {
  double rec = 0, orth = 0, det = 0, sigma = 0;
  void print(const char* family) const {
    std::printf("  svd %-28s rec %6.1f  orth %6.1f  det %6.1f  sigma(vs Eigen) %6.1f  [eps]\n", family, rec,
                orth, det, sigma);
  }
};

template <int dim>
void check_svd(const Mat<dim>& F, SvdErrors& worst, double tol_eps = 50) {
  const firn::SVD<dim> s = firn::svd_rotations<dim>(F);
  const Mat<dim> I = Mat<dim>::Identity();
  const double scale = std::max(F.norm(), std::numeric_limits<double>::min());
  const double rec = (s.U * s.sigma.asDiagonal() * s.V.transpose() - F).norm() / (kEps * scale);
  const double orth =
      std::max((s.U.transpose() * s.U - I).norm(), (s.V.transpose() * s.V - I).norm()) / kEps;
  const double det = std::max(std::abs(s.U.determinant() - 1), std::abs(s.V.determinant() - 1)) / kEps;
  Eigen::JacobiSVD<Mat<dim>> ref(F);
  const double sig = (s.sigma.cwiseAbs() - ref.singularValues()).norm() / (kEps * scale);
  worst.rec = std::max(worst.rec, rec);
  worst.orth = std::max(worst.orth, orth);
  worst.det = std::max(worst.det, det);
  worst.sigma = std::max(worst.sigma, sig);
  EXPECT_LE(rec, tol_eps) << "F =\n" << F;
  EXPECT_LE(orth, tol_eps) << "F =\n" << F;
  EXPECT_LE(det, tol_eps) << "F =\n" << F;
  EXPECT_LE(sig, tol_eps) << "F =\n" << F << "\nsigma " << s.sigma.transpose() << "\nEigen "
                          << ref.singularValues().transpose();
  // Conventions: sigma_0 >= sigma_1 >= |sigma_2| (exactly, not to a tolerance), only the last
  // may be negative, and it is negative exactly when det F < 0 (when det F is not round-off).
  for (int i = 0; i + 1 < dim; ++i) {
    EXPECT_GE(s.sigma(i), 0.0) << "sigma = " << s.sigma.transpose();
    EXPECT_GE(s.sigma(i), std::abs(s.sigma(i + 1))) << "sigma = " << s.sigma.transpose();
  }
  const double detF = F.determinant();
  if (std::abs(detF) > 1e-8 * std::pow(scale, dim))
    EXPECT_EQ(s.sigma(dim - 1) < 0, detF < 0) << "sigma = " << s.sigma.transpose() << ", det " << detF;
}

// The families, each a list of matrices.
template <int dim>
std::vector<std::pair<std::string, std::vector<Mat<dim>>>> svd_families(unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<std::pair<std::string, std::vector<Mat<dim>>>> fam;
  auto add = [&](const std::string& name, auto make) {
    std::vector<Mat<dim>> v;
    for (int i = 0; i < 400; ++i) v.push_back(make());
    fam.emplace_back(name, std::move(v));
  };
  auto sv = [](std::initializer_list<double> l) {
    Vec<dim> s;
    int i = 0;
    for (double x : l)
      if (i < dim) s(i++) = x;
    return s;
  };
  add("random", [&] { return random_matrix<dim>(rng, 1.0); });
  add("random 1e-3 / 1e3", [&] { return random_matrix<dim>(rng, u(rng) < 0.5 ? 1e-3 : 1e3); });
  add("random, det < 0", [&] {
    Mat<dim> F = random_matrix<dim>(rng, 1.0);
    if (F.determinant() > 0) F.row(0) *= -1;
    return F;
  });
  add("near identity 1e-2", [&] { return Mat<dim>(Mat<dim>::Identity() + random_matrix<dim>(rng, 1e-2)); });
  add("near identity 1e-9", [&] { return Mat<dim>(Mat<dim>::Identity() + random_matrix<dim>(rng, 1e-9)); });
  add("snow range rotated", [&] {
    Vec<dim> s;
    for (int i = 0; i < dim; ++i) s(i) = 0.975 + 0.0325 * u(rng);
    return with_singular<dim>(rng, s);
  });
  add("stretched 1e3 : 1 : 1e-3", [&] { return with_singular<dim>(rng, sv({1e3, 1.0, 1e-3})); });
  add("stretched 10 : 1 : 0.1", [&] { return with_singular<dim>(rng, sv({10.0, 1.0, 0.1})); });
  add("inverted 2 : 1 : -0.5", [&] { return with_singular<dim>(rng, sv({2.0, 1.0, -0.5})); });
  add("repeated (rotation x 1.7)", [&] { return Mat<dim>(1.7 * random_rotation<dim>(rng)); });
  add("repeated 2 : 2 : 0.5", [&] { return with_singular<dim>(rng, sv({2.0, 2.0, 0.5})); });
  add("repeated 2 : 0.5 : 0.5", [&] { return with_singular<dim>(rng, sv({2.0, 0.5, 0.5})); });
  add("repeated 1 : 1 : -1", [&] { return with_singular<dim>(rng, sv({1.0, dim == 2 ? -1.0 : 1.0, -1.0})); });
  add("near repeated 1e-14", [&] { return with_singular<dim>(rng, sv({1 + 1e-14, 1.0, 1 - 1e-14})); });
  add("near repeated 1e-9", [&] { return with_singular<dim>(rng, sv({2.0, 1 + 1e-9, 1.0})); });
  add("rank d-1", [&] { return with_singular<dim>(rng, sv({2.0, dim == 2 ? 0.0 : 0.7, 0.0})); });
  add("rank 1 (outer product)", [&] {
    return Mat<dim>(random_matrix<dim>(rng, 1.0).col(0) * random_matrix<dim>(rng, 1.0).col(0).transpose());
  });
  add("rank 1 repeated zeros", [&] { return with_singular<dim>(rng, sv({1.0, 0.0, 0.0})); });
  add("dependent column", [&] {
    Mat<dim> F = random_matrix<dim>(rng, 1.0);
    F.col(dim - 1) = 0.5 * F.col(0);
    return F;
  });
  add("nearly singular 1e-12", [&] { return with_singular<dim>(rng, sv({1.0, dim == 2 ? 1e-12 : 0.5, 1e-12})); });
  add("one zero column / row", [&] {
    Mat<dim> F = random_matrix<dim>(rng, 1.0);
    if (u(rng) < 0.5) F.col(rng() % dim).setZero();
    else F.row(rng() % dim).setZero();
    return F;
  });
  add("diagonal, permuted, signs", [&] {
    Mat<dim> F = Mat<dim>::Zero();
    for (int i = 0; i < dim; ++i) F(i, i) = (u(rng) < 0.3 ? -1 : 1) * std::floor(1 + 4 * u(rng));
    return F;
  });
  return fam;
}

template <int dim>
void svd_all_families(unsigned seed) {
  for (const auto& [name, Fs] : svd_families<dim>(seed)) {
    SCOPED_TRACE(name);
    SvdErrors worst;
    for (const Mat<dim>& F : Fs) check_svd<dim>(F, worst);
    worst.print(name.c_str());
  }
  SvdErrors worst;
  check_svd<dim>(Mat<dim>::Zero(), worst);  // rank 0
  check_svd<dim>(Mat<dim>::Identity(), worst);
  check_svd<dim>(-Mat<dim>::Identity(), worst);
  const firn::SVD<dim> z = firn::svd_rotations<dim>(Mat<dim>::Zero());
  EXPECT_EQ(z.sigma, Vec<dim>::Zero());
  EXPECT_EQ(z.U, Mat<dim>::Identity());
  // The identity is exact: U = V = I, sigma = 1 (no rotation is applied).
  const firn::SVD<dim> id = firn::svd_rotations<dim>(Mat<dim>::Identity());
  EXPECT_EQ(id.sigma, Vec<dim>::Ones());
  EXPECT_EQ(id.U * id.V.transpose(), Mat<dim>::Identity());
}

TEST(Svd, AllFamilies2D) { svd_all_families<2>(31); }
TEST(Svd, AllFamilies3D) { svd_all_families<3>(32); }

// svd3_batch (snow's clamp, 8 matrices at once) against the scalar SVD on every family of the
// test above, plus lanes the scalar path takes (zero, huge, tiny, not finite): the same U, V and
// sigma to 1e-13 relative to |F| (both are a few ulp of the scalar Jacobi; vector code may fuse
// other multiply-adds), and a matrix's result bitwise the same whatever its neighbours.
TEST(SvdBatch, MatchesScalar3D) {
  std::vector<Mat<3>> all;
  for (const auto& [name, Fs] : svd_families<3>(40)) all.insert(all.end(), Fs.begin(), Fs.end());
  all.push_back(Mat<3>::Zero());
  all.push_back(Mat<3>::Identity());
  all.push_back(1e120 * Mat<3>::Identity());
  all.push_back(Mat<3>(1e-120 * Mat<3>::Identity()));
  Mat<3> nan = Mat<3>::Identity();
  nan(1, 2) = std::numeric_limits<double>::quiet_NaN();
  all.push_back(nan);
  while (all.size() % firn::kSvdBatch) all.push_back(Mat<3>::Identity());
  double worst = 0;
  std::vector<firn::SVD<3>> batched(all.size());
  for (std::size_t i = 0; i < all.size(); i += firn::kSvdBatch) firn::svd3_batch(&all[i], &batched[i]);
  for (std::size_t i = 0; i < all.size(); ++i) {
    const Mat<3>& F = all[i];
    const firn::SVD<3> ref = firn::svd_rotations<3>(F), &b = batched[i];
    if (!F.allFinite()) {
      EXPECT_FALSE(b.sigma.allFinite() && b.U.allFinite() && b.V.allFinite());
      continue;
    }
    const double scale = std::max(F.norm(), std::numeric_limits<double>::min());
    const double err = std::max({(b.sigma - ref.sigma).norm() / scale, (b.U - ref.U).norm(), (b.V - ref.V).norm()});
    // Repeated singular values leave U and V free within their subspace: compare the
    // reconstruction and the singular values there instead.
    const double rec = (b.U * b.sigma.asDiagonal() * b.V.transpose() - F).norm() / scale;
    const double measured = std::min(err, std::max(rec, (b.sigma - ref.sigma).norm() / scale));
    EXPECT_LT(measured, 1e-13) << "F =\n" << F;
    worst = std::max(worst, measured);
  }
  // Lane independence: each matrix again in another position, among other neighbours.
  std::vector<Mat<3>> shifted(all.begin() + 3, all.end());
  shifted.insert(shifted.end(), all.begin(), all.begin() + 3);
  std::vector<firn::SVD<3>> again(shifted.size());
  for (std::size_t i = 0; i < shifted.size(); i += firn::kSvdBatch) firn::svd3_batch(&shifted[i], &again[i]);
  for (std::size_t i = 0; i < shifted.size(); ++i) {
    const firn::SVD<3>& a = again[i];
    const firn::SVD<3>& b = batched[(i + 3) % all.size()];
    if (!shifted[i].allFinite()) continue;
    EXPECT_TRUE(a.U == b.U && a.V == b.V && a.sigma == b.sigma) << "F =\n" << shifted[i];
  }
  std::printf("  svd3_batch vs svd3 on %zu matrices: worst %.2e\n", all.size(), worst);
}

// polar_batch (snow's stress, 8 rotations at once) against polar_rotation, on either side of the
// Newton-Schulz region (|F^T F - I| < 0.3), at tiny strains (the linear last step), for exact
// rotations and for inverted F (the SVD's path): to 100 eps, and bitwise the same whatever the
// neighbours in the batch.
TEST(PolarBatch, MatchesPolarRotation3D) {
  std::mt19937 rng(41);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Mat<3>> all;
  for (int i = 0; i < 4000; ++i) {
    const double amp = i % 4 == 0 ? 1e-9 * u(rng) : (i % 4 == 1 ? 0.05 * u(rng) : 0.3 * u(rng));
    Vec<3> sigma;
    for (int k = 0; k < 3; ++k) sigma(k) = 1 + amp * (2 * u(rng) - 1);
    if (i % 50 == 7) sigma(2) = -sigma(2);  // inverted
    all.push_back(with_singular<3>(rng, sigma));
  }
  auto run = [](const std::vector<Mat<3>>& Fs) {
    std::vector<Mat<3>> R(Fs.size());
    for (std::size_t i = 0; i < Fs.size(); i += firn::kSvdBatch) {
      double det[firn::kSvdBatch];
      for (int l = 0; l < firn::kSvdBatch; ++l) det[l] = Fs[i + l].determinant();
      firn::polar_batch(&Fs[i], det, &R[i]);
    }
    return R;
  };
  const std::vector<Mat<3>> R = run(all);
  double worst = 0;
  for (std::size_t i = 0; i < all.size(); ++i) {
    const double err = (R[i] - firn::polar_rotation<3>(all[i])).norm();
    worst = std::max(worst, err / kEps);
    EXPECT_LT(err, 100 * kEps) << "F =\n" << all[i];
  }
  std::vector<Mat<3>> shifted(all.begin() + 5, all.end());
  shifted.insert(shifted.end(), all.begin(), all.begin() + 5);
  const std::vector<Mat<3>> again = run(shifted);
  for (std::size_t i = 0; i < shifted.size(); ++i) EXPECT_TRUE(again[i] == R[(i + 5) % all.size()]);
  std::printf("  polar_batch vs polar_rotation: worst %.1f eps\n", worst);
}

// Well separated singular values are determined with their sign; prescribed ones come back.
TEST(Svd, PrescribedValuesAndSign3D) {
  std::mt19937 rng(33);
  const Vec<3> cases[] = {{3.0, 1.5, -0.25}, {1.0, 0.99, 0.98}, {1e3, 1.0, -1e-3}, {5.0, 0.0, 0.0}};
  for (const Vec<3>& sigma : cases)
    for (int i = 0; i < 100; ++i) {
      const firn::SVD<3> s = firn::svd_rotations<3>(with_singular<3>(rng, sigma));
      EXPECT_LE((s.sigma - sigma).norm(), 20 * kEps * sigma.norm()) << s.sigma.transpose();
    }
}

// One-sided Jacobi gives small singular values to high *relative* accuracy when F is a
// well-conditioned matrix times a column scaling (a graded F), where the two-sided methods
// and eigen-decompositions of F^T F lose digits: compare with a long-double reference.
TEST(Svd, SmallSingularValuesRelativeAccuracy3D) {
  std::mt19937 rng(34);
  double worst = 0;
  for (int i = 0; i < 300; ++i) {
    const Mat<3> M = Mat<3>::Identity() + random_matrix<3>(rng, 0.4);
    const Mat<3> F = M * Vec<3>(1.0, 1e-5, 1e-10).asDiagonal();
    using MatL = Eigen::Matrix<long double, 3, 3>;
    const Eigen::JacobiSVD<MatL> ref(F.cast<long double>());
    const Vec<3> s = firn::svd_rotations<3>(F).sigma.cwiseAbs();
    for (int k = 0; k < 3; ++k) {
      const double rel = std::abs(s(k) - static_cast<double>(ref.singularValues()(k))) /
                         static_cast<double>(ref.singularValues()(k));
      worst = std::max(worst, rel / kEps);
      EXPECT_LE(rel, 1e-12) << "k = " << k << ", F =\n" << F;
    }
  }
  std::printf("  svd graded F: worst relative error of sigma %.1f eps\n", worst);
}

// Extreme scales (the squared norms inside would overflow or underflow): scaled by a power of
// two internally, so the relative accuracy is the same as at scale 1.
TEST(Svd, ExtremeScales3D) {
  std::mt19937 rng(38);
  for (double scale : {1e-300, 1e-200, 1e-120, 1e120, 1e200, 1e300}) {
    for (int i = 0; i < 50; ++i) {
      const Mat<3> G = random_matrix<3>(rng, 1.0);
      const Mat<3> F = scale * G;
      const firn::SVD<3> s = firn::svd_rotations<3>(F);
      const firn::SVD<3> g = firn::svd_rotations<3>(G);
      EXPECT_TRUE(s.sigma.allFinite()) << scale;
      EXPECT_LE((s.sigma / scale - g.sigma).norm(), 50 * kEps * G.norm()) << scale;
      EXPECT_LE((s.U.transpose() * s.U - Mat<3>::Identity()).norm(), 50 * kEps);
      EXPECT_LE(((s.U * (s.sigma / scale).asDiagonal() * s.V.transpose()) - G).norm(), 50 * kEps * G.norm()) << scale;
    }
  }
}

// Not finite in, not finite out (and no endless loop).
TEST(Svd, NonFiniteInputTerminates) {
  Mat<3> F = Mat<3>::Identity();
  F(1, 2) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(firn::svd_rotations<3>(F).sigma.allFinite());
  F(1, 2) = std::numeric_limits<double>::infinity();
  const firn::SVD<3> s = firn::svd_rotations<3>(F);
  EXPECT_FALSE(s.sigma.allFinite() && s.U.allFinite() && s.V.allFinite());
}

// polar_rotation in 3-D has two paths: Newton-Schulz near rotations, the SVD elsewhere. Both
// must agree with U V^T of the SVD, on either side of the switch and at small strains.
TEST(PolarRotation, NewtonSchulzMatchesSvd3D) {
  std::mt19937 rng(35);
  std::uniform_real_distribution<double> u(0, 1);
  double worst = 0;
  for (int i = 0; i < 2000; ++i) {
    const double amp = i < 1000 ? 0.05 * u(rng) : 0.3 * u(rng);
    Vec<3> sigma;
    for (int k = 0; k < 3; ++k) sigma(k) = 1 + amp * (2 * u(rng) - 1);
    const Mat<3> F = with_singular<3>(rng, sigma);
    const firn::SVD<3> s = firn::svd_rotations<3>(F);
    const double err = (firn::polar_rotation<3>(F) - s.U * s.V.transpose()).norm();
    worst = std::max(worst, err / kEps);
    EXPECT_LT(err, 100 * kEps) << "F =\n" << F;
  }
  std::printf("  polar (Newton-Schulz or SVD) vs U V^T: worst %.1f eps\n", worst);
}

// log_spd_moderate (sand's Hencky strain without an SVD) against U diag(log sigma^2) U^T of the
// SVD, for log strains up to the series' limit (|Y|_F <= 0.3), near the identity (where the
// series takes few terms) and isotropic ones; it must decline beyond the limit. The series is
// summed to 2^-53 of the largest strain; both sides carry a few eps of absolute rounding (B - I
// here, log sigma there), so the tolerance is 50 eps absolute (|log B| <= 0.62 where taken).
TEST(LogSpdModerate, MatchesSvd3D) {
  std::mt19937 rng(38);
  std::uniform_real_distribution<double> u(0, 1);
  double worst = 0;
  int taken = 0, declined = 0;
  for (int i = 0; i < 4000; ++i) {
    const double amp = i % 4 == 0 ? 1e-4 * u(rng) : (i % 4 == 1 ? 0.05 * u(rng) : 0.45 * u(rng));
    Vec<3> log_sigma;
    for (int k = 0; k < 3; ++k) log_sigma(k) = amp * (2 * u(rng) - 1);
    if (i % 16 == 3) log_sigma.setConstant(log_sigma(0));  // isotropic: repeated eigenvalues
    const Mat<3> F = with_singular<3>(rng, Vec<3>(log_sigma.array().exp()));
    const firn::SVD<3> s = firn::svd_rotations<3>(F);
    const Mat<3> reference = s.U * Vec<3>(2 * s.sigma.array().log()).asDiagonal() * s.U.transpose();
    const Mat<3> B = F * F.transpose();
    Mat<3> L = Mat<3>::Constant(7.0);
    const bool ok = firn::log_spd_moderate(B, L);
    // |Y|_F = |tanh(log sigma)| for B = F F^T: taken up to 0.3, declined beyond.
    const double y = Vec<3>(log_sigma.array().tanh()).norm();
    if (y < 0.2999) {
      ASSERT_TRUE(ok) << "log sigma " << log_sigma.transpose();
    } else if (y > 0.3001) {
      ASSERT_FALSE(ok) << "log sigma " << log_sigma.transpose();
    }
    if (!ok) {
      EXPECT_TRUE(L == Mat<3>::Constant(7.0));  // untouched
      ++declined;
      continue;
    }
    ++taken;
    const double err = (L - reference).norm();  // absolute (see above)
    worst = std::max(worst, err / kEps);
    EXPECT_LT(err, 50 * kEps) << "log sigma " << log_sigma.transpose();
    EXPECT_TRUE(L == L.transpose());
    Mat<3> half;
    ASSERT_TRUE(firn::log_spd_moderate(B, half, 0.5));
    EXPECT_LT((half - 0.5 * L).norm(), 4 * kEps);
  }
  EXPECT_GT(taken, 2000);
  EXPECT_GT(declined, 200);
  Mat<3> L;
  ASSERT_TRUE(firn::log_spd_moderate(Mat<3>::Identity(), L));
  EXPECT_TRUE(L == Mat<3>::Zero());
  std::printf("  log_spd_moderate vs the SVD: worst %.1f eps of the strain\n", worst);
}

// A batch's results do not depend on the neighbours in the batch: the same inputs shifted by 5
// (so each sits in another lane, beside others) give bitwise the same outputs and the same
// declines. run(inputs, outputs, ok) runs the batches over all of them.
template <class Run>
void expect_independent_of_neighbours(const std::vector<Mat<3>>& all, const std::vector<Mat<3>>& out,
                                      const std::vector<char>& ok, Run run) {
  std::vector<Mat<3>> shifted(all.begin() + 5, all.end()), out2;
  shifted.insert(shifted.end(), all.begin(), all.begin() + 5);
  std::vector<char> ok2;
  run(shifted, out2, ok2);
  for (std::size_t i = 0; i < shifted.size(); ++i) {
    const std::size_t j = (i + 5) % all.size();
    EXPECT_TRUE(ok2[i] == ok[j] && out2[i] == out[j]) << "input =\n" << shifted[i];
  }
}

// hencky_batch (sand's strain, 8 at once) is log_spd_moderate(F F^T, 0.5) lane by lane: the same
// strains to 4 eps (vector code may fuse other multiply-adds), the same lanes declined (det <= 0,
// log strains beyond the series' limit: E left untouched), and a matrix's result bitwise the
// same whatever its neighbours (strains of 1e-5 to 0.4 side by side, so the lanes take 2 to 16
// terms).
TEST(HenckyBatch, MatchesLogSpdModerate3D) {
  std::mt19937 rng(39);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Mat<3>> all;
  for (int i = 0; i < 4000; ++i) {
    const double amp = i % 4 == 0 ? 1e-5 * u(rng) : (i % 4 == 1 ? 0.05 * u(rng) : 0.4 * u(rng));
    Vec<3> log_sigma;
    for (int k = 0; k < 3; ++k) log_sigma(k) = amp * (2 * u(rng) - 1);
    Mat<3> F = with_singular<3>(rng, Vec<3>(log_sigma.array().exp()));
    if (i % 97 == 5) F.col(0) *= -1;  // inverted
    all.push_back(F);
  }
  auto run = [](const std::vector<Mat<3>>& Fs, std::vector<Mat<3>>& E, std::vector<char>& ok) {
    E.assign(Fs.size(), Mat<3>::Constant(7.0));
    ok.assign(Fs.size(), 0);
    for (std::size_t i = 0; i < Fs.size(); i += firn::kSvdBatch) {
      double det[firn::kSvdBatch];
      bool k[firn::kSvdBatch];
      for (int l = 0; l < firn::kSvdBatch; ++l) det[l] = Fs[i + l].determinant();
      firn::hencky_batch(&Fs[i], det, &E[i], k);
      for (int l = 0; l < firn::kSvdBatch; ++l) ok[i + l] = k[l];
    }
  };
  std::vector<Mat<3>> E;
  std::vector<char> ok;
  run(all, E, ok);
  int taken = 0, declined = 0;
  double worst = 0;
  for (std::size_t i = 0; i < all.size(); ++i) {
    Mat<3> ref;
    const bool ref_ok = all[i].determinant() > 0 && firn::log_spd_moderate(all[i] * all[i].transpose(), ref, 0.5);
    ASSERT_EQ(bool(ok[i]), ref_ok) << "F =\n" << all[i];
    if (!ok[i]) {
      EXPECT_TRUE(E[i] == Mat<3>::Constant(7.0));
      ++declined;
      continue;
    }
    ++taken;
    worst = std::max(worst, (E[i] - ref).norm() / kEps);
    EXPECT_LT((E[i] - ref).norm(), 4 * kEps) << "F =\n" << all[i];
    EXPECT_TRUE(E[i] == E[i].transpose());
  }
  EXPECT_GT(taken, 2500);
  EXPECT_GT(declined, 200);
  expect_independent_of_neighbours(all, E, ok, run);
  std::printf("  hencky_batch vs log_spd_moderate: worst %.1f eps\n", worst);
}

// exp_symmetric_small (sand's return to the cone without an SVD) against the exponential from
// Eigen's symmetric eigensolver, for |A|_F up to 1; it must decline beyond. Tolerance 100 eps
// relative (the eigensolver's own rounding is a few tens of eps).
TEST(ExpSymmetricSmall, MatchesEigenSolver3D) {
  std::mt19937 rng(39);
  std::uniform_real_distribution<double> u(0, 1);
  double worst = 0;
  for (int i = 0; i < 2000; ++i) {
    Mat<3> A = Mat<3>::Zero();
    for (int r = 0; r < 3; ++r)
      for (int c = r; c < 3; ++c) A(r, c) = A(c, r) = 2 * u(rng) - 1;
    const double target = i % 3 == 0 ? 1e-3 * u(rng) : 1.2 * u(rng);
    A *= target / A.norm();
    Eigen::SelfAdjointEigenSolver<Mat<3>> eig(A);
    const Mat<3> reference =
        eig.eigenvectors() * Vec<3>(eig.eigenvalues().array().exp()).asDiagonal() * eig.eigenvectors().transpose();
    Mat<3> X = Mat<3>::Constant(7.0);
    const bool ok = firn::exp_symmetric_small(A, X);
    if (target > 1.0001) {
      EXPECT_FALSE(ok);
      EXPECT_TRUE(X == Mat<3>::Constant(7.0));
      continue;
    }
    if (target < 0.9999) ASSERT_TRUE(ok) << "|A| " << target;
    if (!ok) continue;
    const double err = (X - reference).norm() / reference.norm();
    worst = std::max(worst, err / kEps);
    EXPECT_LT(err, 100 * kEps) << "A =\n" << A;
    EXPECT_TRUE(X == X.transpose());
  }
  Mat<3> X;
  ASSERT_TRUE(firn::exp_symmetric_small(Mat<3>::Zero(), X));
  EXPECT_TRUE(X == Mat<3>::Identity());
  std::printf("  exp_symmetric_small vs the eigensolver: worst %.1f eps\n", worst);
}

// exp_symmetric_small_batch (sand's returns to the cone, 8 at once) is exp_symmetric_small lane
// by lane: the same exponentials to 4 eps (vector code may fuse other multiply-adds), the same
// lanes declined (|A|_F > 1: X left untouched), and a matrix's result bitwise the same whatever
// its neighbours (norms of 1e-6 to 1.2 side by side, so the lanes take 2 to 18 terms).
TEST(ExpSymmetricSmallBatch, MatchesScalar3D) {
  std::mt19937 rng(41);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Mat<3>> all;
  for (int i = 0; i < 4000; ++i) {
    Mat<3> A;
    for (int r = 0; r < 3; ++r)
      for (int c = r; c < 3; ++c) A(r, c) = A(c, r) = 2 * u(rng) - 1;
    const double target = i % 3 == 0 ? 1e-6 * u(rng) : (i % 3 == 1 ? 0.05 * u(rng) : 1.2 * u(rng));
    all.push_back(A * (target / A.norm()));
  }
  auto run = [](const std::vector<Mat<3>>& As, std::vector<Mat<3>>& X, std::vector<char>& ok) {
    X.assign(As.size(), Mat<3>::Constant(7.0));
    ok.assign(As.size(), 0);
    for (std::size_t i = 0; i < As.size(); i += firn::kSvdBatch) {
      alignas(64) double e[6][firn::kSvdBatch];
      for (int l = 0; l < firn::kSvdBatch; ++l) {
        const Mat<3>& A = As[i + l];
        e[0][l] = A(0, 0), e[1][l] = A(1, 1), e[2][l] = A(2, 2), e[3][l] = A(0, 1), e[4][l] = A(0, 2), e[5][l] = A(1, 2);
      }
      firn::Sym3Lanes a;
      std::memcpy(&a, e, sizeof e);
      bool k[firn::kSvdBatch];
      firn::exp_symmetric_small_batch(a, &X[i], k);
      for (int l = 0; l < firn::kSvdBatch; ++l) ok[i + l] = k[l];
    }
  };
  std::vector<Mat<3>> X;
  std::vector<char> ok;
  run(all, X, ok);
  int taken = 0, declined = 0;
  double worst = 0;
  for (std::size_t i = 0; i < all.size(); ++i) {
    Mat<3> ref;
    ASSERT_EQ(bool(ok[i]), firn::exp_symmetric_small(all[i], ref)) << "A =\n" << all[i];
    if (!ok[i]) {
      EXPECT_TRUE(X[i] == Mat<3>::Constant(7.0));
      ++declined;
      continue;
    }
    ++taken;
    worst = std::max(worst, (X[i] - ref).norm() / ref.norm() / kEps);
    EXPECT_LT((X[i] - ref).norm(), 4 * kEps * ref.norm()) << "A =\n" << all[i];
    EXPECT_TRUE(X[i] == X[i].transpose());
  }
  EXPECT_GT(taken, 3500);
  EXPECT_GT(declined, 100);
  expect_independent_of_neighbours(all, X, ok, run);
  std::printf("  exp_symmetric_small_batch vs exp_symmetric_small: worst %.1f eps\n", worst);
}

// The batched test (3-D; the fast G2P's), for one F: F in lane l % kSvdBatch, its neighbours
// 1.5 I (outside the snow bounds) and the identity (inside).
bool within_batch(const Mat<3>& F, double lo, double hi, int l) {
  firn::GramBatch g;
  for (int k = 0; k < firn::kSvdBatch; ++k) g.set(k, k % 2 ? Mat<3>(1.5 * Mat<3>::Identity()) : Mat<3>::Identity());
  g.set(l % firn::kSvdBatch, F);
  bool inside[firn::kSvdBatch];
  firn::singular_values_within_batch(g, lo, hi, inside);
  return inside[l % firn::kSvdBatch];
}

// singular_values_within (the test that lets snow skip the SVD) agrees with the SVD away from
// the bounds, in 2-D and 3-D, for F near the snow bounds [0.975, 1.0075] and far off; in 3-D
// so does the batched test (`batch`).
template <int dim, bool batch = false>
void within_matches_svd(unsigned seed) {
  int calls = 0;
  auto within = [&](const Mat<dim>& F, double l, double h) {
    if constexpr (batch)
      return within_batch(F, l, h, calls++);
    else
      return firn::singular_values_within<dim>(F, l, h);
  };
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  const double lo = 0.975, hi = 1.0075;
  int inside = 0, outside = 0;
  for (int i = 0; i < 20000; ++i) {
    Vec<dim> sigma;
    for (int k = 0; k < dim; ++k) sigma(k) = i % 4 == 0 ? 3 * u(rng) - 1 : 0.96 + 0.06 * u(rng);
    const Mat<dim> F = with_singular<dim>(rng, sigma);
    const Vec<dim> s = firn::svd_rotations<dim>(F).sigma.cwiseAbs();  // sigma may be < 0
    const bool in = within(F, lo, hi);
    const double margin = 1e-12;
    if (s.minCoeff() > lo + margin && s.maxCoeff() < hi - margin) {
      EXPECT_TRUE(in) << "sigma " << s.transpose();
      ++inside;
    } else if (s.minCoeff() < lo - margin || s.maxCoeff() > hi + margin) {
      EXPECT_FALSE(in) << "sigma " << s.transpose();
      ++outside;
    }
  }
  EXPECT_GT(inside, 1000);
  EXPECT_GT(outside, 1000);
  EXPECT_TRUE(within(Mat<dim>::Identity(), lo, hi));
  EXPECT_FALSE(within(Mat<dim>::Zero(), lo, hi));
  // A reflection has singular values 1 but is no elastic snow state: within() only looks at
  // |sigma| (inversion is the caller's check).
  Mat<dim> refl = Mat<dim>::Identity();
  refl(0, 0) = -1;
  EXPECT_TRUE(within(refl, lo, hi));
  // Bounds that exclude 1 (the quick accepts around the identity must not fire).
  EXPECT_FALSE(within(Mat<dim>::Identity(), 1.1, 1.2));
  EXPECT_FALSE(within(Mat<dim>::Identity(), 0.8, 0.9));
  EXPECT_TRUE(within(Mat<dim>(1.15 * Mat<dim>::Identity()), 1.1, 1.2));
  // Exactly on a bound: not strictly inside.
  EXPECT_FALSE(within(Mat<dim>(lo * Mat<dim>::Identity()), lo, hi));
}
TEST(SingularValuesWithin, MatchesSvd2D) { within_matches_svd<2>(36); }
TEST(SingularValuesWithin, MatchesSvd3D) { within_matches_svd<3>(37); }
TEST(SingularValuesWithin, BatchMatchesSvd3D) { within_matches_svd<3, true>(38); }

}  // namespace
