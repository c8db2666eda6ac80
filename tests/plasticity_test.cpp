// Unit tests of the plasticity building blocks: svd_rotations (include/firn/math.hpp) and the
// plastic models Snow and DruckerPrager (include/firn/materials.hpp), in 2-D and 3-D.
//
// Parameters: snow as in the issue, E0 = 1.4e5 Pa, nu = 0.2 (mu0 = 58333.3, lambda0 = 38888.9),
// theta_c = 2.5e-2, theta_s = 7.5e-3, xi = 10, rho = 400 kg/m^3. Sand as in Klar et al. 2016:
// E = 3.537e5 Pa, nu = 0.3, phi = 30 deg, rho = 2200 kg/m^3, without and with a cohesion of
// 100 Pa. Stresses are O(1e2..1e4) Pa: stress tolerances are relative to a stress scale.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <vector>

#include "firn/materials.hpp"
#include "firn/math.hpp"
#include "random_matrices.hpp"

namespace {

using firn::DruckerPrager;
using firn::FixedCorotated;
using firn::Mat;
using firn::test::random_matrix;
using firn::test::random_rotation;
using firn::Snow;
using firn::Vec;

constexpr double kPi = 3.14159265358979323846;

// F = I + scale * random with det F >= 0.5.
template <int dim>
Mat<dim> random_F(std::mt19937& rng, double scale) {
  for (;;) {
    const Mat<dim> F = Mat<dim>::Identity() + random_matrix<dim>(rng, scale);
    if (F.determinant() >= 0.5) return F;
  }
}

template <int dim>
Mat<dim> from_singular(std::mt19937& rng, const Vec<dim>& sigma) {
  return random_rotation<dim>(rng) * sigma.asDiagonal() * random_rotation<dim>(rng).transpose();
}

template <class T>
class Dim : public ::testing::Test {};
using Dims = ::testing::Types<std::integral_constant<int, 2>, std::integral_constant<int, 3>>;
TYPED_TEST_SUITE(Dim, Dims);

// ==========================================================================================
// svd_rotations
// ------------------------------------------------------------------------------------------
// Checks of one decomposition. Rounding: the 2-D closed form is ~10 flops per entry, the 3-D
// Jacobi SVD a few sweeps of plane rotations; both give ~10..100 ulp (measured <= 2e-15). The
// tolerance 1e-12 (relative to |F| for the reconstruction) is ~5000 ulp, while a wrong sign
// fix or a missing column flip gives an O(1) error.
template <int dim>
void check_svd(const Mat<dim>& F, const char* what) {
  SCOPED_TRACE(what);
  const firn::SVD<dim> s = firn::svd_rotations<dim>(F);
  const Mat<dim> I = Mat<dim>::Identity();
  EXPECT_LT((s.U.transpose() * s.U - I).norm(), 1e-12) << "F =\n" << F << "\nU =\n" << s.U;
  EXPECT_LT((s.V.transpose() * s.V - I).norm(), 1e-12) << "F =\n" << F << "\nV =\n" << s.V;
  EXPECT_NEAR(s.U.determinant(), 1.0, 1e-12) << "F =\n" << F;
  EXPECT_NEAR(s.V.determinant(), 1.0, 1e-12) << "F =\n" << F;
  const double scale = F.norm();
  const Mat<dim> rec = s.U * s.sigma.asDiagonal() * s.V.transpose();
  EXPECT_LE((rec - F).norm(), 1e-12 * scale) << "F =\n" << F << "\nreconstructed =\n" << rec;
  // Ordering: sigma_0 >= ... >= |sigma_{d-1}|; all but the last non-negative.
  for (int i = 0; i + 1 < dim; ++i) {
    EXPECT_GE(s.sigma(i), -1e-12 * scale) << "sigma = " << s.sigma.transpose();
    EXPECT_GE(s.sigma(i) - std::abs(s.sigma(i + 1)), -1e-12 * scale)
        << "sigma = " << s.sigma.transpose();
  }
  // The sign of the last singular value is the sign of det F (when det F is not round-off).
  const double det = F.determinant();
  if (std::abs(det) > 1e-10 * std::pow(scale, dim)) {
    EXPECT_EQ(s.sigma(dim - 1) < 0, det < 0) << "sigma = " << s.sigma.transpose() << ", det " << det;
  }
  // Magnitudes are the singular values (Eigen's reference SVD).
  Eigen::JacobiSVD<Mat<dim>> ref(F);
  Vec<dim> mag = s.sigma.cwiseAbs();
  EXPECT_LE((mag - ref.singularValues()).norm(), 1e-12 * scale)
      << "sigma = " << s.sigma.transpose() << "\nreference = " << ref.singularValues().transpose();
}

TYPED_TEST(Dim, SvdRandom) {
  constexpr int d = TypeParam::value;
  std::mt19937 rng(10 + d);
  for (int trial = 0; trial < 500; ++trial) {
    for (double scale : {1e-3, 1.0, 1e3}) {
      Mat<d> F = random_matrix<d>(rng, scale);
      check_svd<d>(F, "random");
      F.row(0) *= -1;  // flips the sign of det
      check_svd<d>(F, "random, row flipped");
    }
  }
}

TYPED_TEST(Dim, SvdNegativeDeterminantPutsSignOnSmallest) {
  constexpr int d = TypeParam::value;
  std::mt19937 rng(20 + d);
  for (int trial = 0; trial < 200; ++trial) {
    Vec<d> sigma;
    if constexpr (d == 2) sigma << 2.0, -0.5;
    else sigma << 3.0, 1.5, -0.25;
    const Mat<d> F = from_singular<d>(rng, sigma);
    check_svd<d>(F, "prescribed negative det");
    const firn::SVD<d> s = firn::svd_rotations<d>(F);
    // Well separated: the values themselves are determined, sign included.
    EXPECT_LT((s.sigma - sigma).norm(), 1e-12 * sigma.norm()) << s.sigma.transpose();
  }
  // A reflection: singular values 1, ..., 1, -1.
  Mat<d> Refl = Mat<d>::Identity();
  Refl(0, 0) = -1;
  check_svd<d>(Refl, "reflection");
  EXPECT_NEAR(firn::svd_rotations<d>(Refl).sigma(d - 1), -1.0, 1e-15);
}

TYPED_TEST(Dim, SvdRankDeficient) {
  constexpr int d = TypeParam::value;
  std::mt19937 rng(30 + d);
  check_svd<d>(Mat<d>::Zero(), "zero");
  for (int trial = 0; trial < 200; ++trial) {
    // Rank 1: outer product.
    const Vec<d> a = random_matrix<d>(rng, 1.0).col(0), b = random_matrix<d>(rng, 1.0).col(0);
    check_svd<d>(a * b.transpose(), "rank 1");
    // Rank d - 1 by construction, with and without a reflection.
    Vec<d> sigma = Vec<d>::Zero();
    for (int i = 0; i + 1 < d; ++i) sigma(i) = 2.0 - i * 0.5;
    check_svd<d>(from_singular<d>(rng, sigma), "rank d-1");
    Mat<d> F = random_matrix<d>(rng, 1.0);
    F.col(d - 1) = F.col(0) * 0.5;  // exact linear dependence (times 0.5 is exact)
    check_svd<d>(F, "dependent columns");
    const firn::SVD<d> s = firn::svd_rotations<d>(F);
    EXPECT_LT(std::abs(s.sigma(d - 1)), 1e-12 * F.norm());
  }
}

TYPED_TEST(Dim, SvdRepeatedSingularValues) {
  constexpr int d = TypeParam::value;
  std::mt19937 rng(40 + d);
  check_svd<d>(Mat<d>::Identity(), "identity");
  check_svd<d>(-Mat<d>::Identity(), "minus identity");
  for (int trial = 0; trial < 200; ++trial) {
    // Scaled rotation: all singular values equal.
    check_svd<d>(1.7 * random_rotation<d>(rng), "scaled rotation");
    Vec<d> sigma;
    if constexpr (d == 2) {
      sigma << 1.3, -1.3;  // equal magnitudes, negative det
      check_svd<d>(from_singular<d>(rng, sigma), "2-D +-s");
    } else {
      sigma << 2.0, 2.0, 0.5;
      check_svd<d>(from_singular<d>(rng, sigma), "2,2,0.5");
      sigma << 2.0, 0.5, 0.5;
      check_svd<d>(from_singular<d>(rng, sigma), "2,0.5,0.5");
      sigma << 1.0, 1.0, -1.0;
      check_svd<d>(from_singular<d>(rng, sigma), "1,1,-1");
      sigma << 1.0, 0.0, 0.0;
      check_svd<d>(from_singular<d>(rng, sigma), "1,0,0");
    }
    // Nearly repeated (relative gap 1e-10).
    sigma.setConstant(1.0);
    sigma(0) += 1e-10;
    check_svd<d>(from_singular<d>(rng, sigma), "nearly repeated");
  }
}

// ==========================================================================================
// Snow
// ------------------------------------------------------------------------------------------
constexpr double kSnowE = 1.4e5, kSnowNu = 0.2, kThetaC = 2.5e-2, kThetaS = 7.5e-3, kXi = 10,
                 kSnowRho = 400;

template <int d>
Snow<d> make_snow(double max_hardening = std::numeric_limits<double>::infinity()) {
  return Snow<d>::from_youngs(kSnowE, kSnowNu, kThetaC, kThetaS, kXi, kSnowRho, max_hardening);
}

TEST(SnowParameters, FromYoungsAndWaveSpeed) {
  const Snow<3> m = make_snow<3>();
  // mu0 = 1.4e5 / 2.4, lambda0 = 1.4e5 * 0.2 / (1.2 * 0.6).
  EXPECT_NEAR(m.mu0, 1.4e5 / 2.4, 1e-9);
  EXPECT_NEAR(m.lambda0, 2.8e4 / 0.72, 1e-9);
  EXPECT_EQ(m.theta_c, kThetaC);
  EXPECT_EQ(m.theta_s, kThetaS);
  EXPECT_EQ(m.xi, kXi);
  EXPECT_EQ(m.density, kSnowRho);
  EXPECT_EQ(Snow<3>::initial_plastic, 1.0);
  const double c1 = std::sqrt((m.lambda0 + 2 * m.mu0) / kSnowRho);
  EXPECT_NEAR(m.wave_speed(), c1, 1e-12 * c1);  // uncapped: unhardened speed
  EXPECT_NEAR(make_snow<3>(4.0).wave_speed(), 2 * c1, 1e-12 * c1);  // capped: sqrt(4) times
}

// After project every singular value of F_E lies in [1 - theta_c, 1 + theta_s]; the total volume
// det(F_E) J_P is unchanged and the rotation U V^T of F_E is kept. Trials: F = I + 0.1 random,
// so singular values spread over ~[0.8, 1.2], most outside the narrow snow bounds.
// Rounding: SVD and reconstruction ~1e-15 (see check_svd); 1e-12 leaves a 1000x margin while a
// missing clamp exceeds the bounds by up to ~0.2 and a wrong J_P update changes the volume by
// up to ~20%.
TYPED_TEST(Dim, SnowProjectClampsAndKeepsVolume) {
  constexpr int d = TypeParam::value;
  const Snow<d> m = make_snow<d>();
  std::mt19937 rng(50 + d);
  std::uniform_real_distribution<double> u(0.8, 1.2);
  int clamped = 0;
  for (int trial = 0; trial < 500; ++trial) {
    const Mat<d> F_trial = random_F<d>(rng, 0.1);
    const double Jp_old = u(rng);
    Mat<d> F = F_trial;
    double Jp = Jp_old;
    m.project(F, Jp);
    const firn::SVD<d> s = firn::svd_rotations<d>(F);
    for (int i = 0; i < d; ++i) {
      EXPECT_GE(s.sigma(i), 1 - kThetaC - 1e-12) << "sigma = " << s.sigma.transpose();
      EXPECT_LE(s.sigma(i), 1 + kThetaS + 1e-12) << "sigma = " << s.sigma.transpose();
    }
    const double vol_old = F_trial.determinant() * Jp_old, vol_new = F.determinant() * Jp;
    EXPECT_NEAR(vol_new, vol_old, 1e-12 * vol_old) << "F_trial =\n" << F_trial;
    EXPECT_LT((firn::polar_rotation<d>(F) - firn::polar_rotation<d>(F_trial)).norm(), 1e-12);
    clamped += (F != F_trial);
  }
  EXPECT_GT(clamped, 400);  // the test exercised the clamp
}

// Snow's batched clamp (the fast G2P's path in 3-D) gives what clamp() gives one by one, for
// trials outside the bounds, inside them (unchanged, bitwise) and inverted (left as they are):
// F and J_P to 1e-13 (the batched and the scalar SVD differ in the last bits).
TEST(SnowClampBatch, MatchesClamp3D) {
  const Snow<3> m = make_snow<3>();
  std::mt19937 rng(57);
  std::uniform_real_distribution<double> u(0.8, 1.2);
  int clamped = 0, unchanged = 0;
  for (int batch = 0; batch < 100; ++batch) {
    Mat<3> F[firn::kSvdBatch], ref[firn::kSvdBatch], trial[firn::kSvdBatch];
    double Jp[firn::kSvdBatch], Jp_ref[firn::kSvdBatch];
    double* state[firn::kSvdBatch];
    for (int l = 0; l < firn::kSvdBatch; ++l) {
      F[l] = random_F<3>(rng, l % 4 == 0 ? 0.002 : 0.1);
      if (batch % 10 == 0 && l == 1) F[l].col(0) *= -1;  // inverted
      trial[l] = ref[l] = F[l];
      Jp[l] = Jp_ref[l] = u(rng);
      state[l] = &Jp[l];
      if (!m.within_bounds(ref[l])) m.clamp(ref[l], Jp_ref[l]);
    }
    m.project_batch(F, state);
    for (int l = 0; l < firn::kSvdBatch; ++l) {
      EXPECT_LT((F[l] - ref[l]).norm(), 1e-13) << "F_ref =\n" << ref[l];
      EXPECT_NEAR(Jp[l], Jp_ref[l], 1e-13);
      if (m.within_bounds(trial[l]) || trial[l].determinant() <= 0) {
        EXPECT_TRUE(F[l] == trial[l] && Jp[l] == Jp_ref[l]) << "trial =\n" << trial[l];
        ++unchanged;
      } else {
        clamped += !(F[l] == trial[l]);
      }
    }
  }
  EXPECT_GT(clamped, 300);
  EXPECT_GT(unchanged, 50);
}

// The batched clamp's result for a particle does not depend on its neighbours in the batch (the
// fast G2P batches particles differently on every rank count): the same trials in rotated
// positions give the same F and J_P, bitwise.
TEST(SnowClampBatch, LanesIndependent3D) {
  const Snow<3> m = make_snow<3>();
  std::mt19937 rng(59);
  constexpr int n = 8 * firn::kSvdBatch;
  std::vector<Mat<3>> trial(n);
  for (int i = 0; i < n; ++i) trial[i] = random_F<3>(rng, i % 3 ? 0.1 : 0.01);
  auto clamp_all = [&](int shift, std::vector<Mat<3>>& F, std::vector<double>& Jp) {
    F.assign(n, Mat<3>());
    Jp.assign(n, 0.9);
    for (int i = 0; i < n; ++i) F[i] = trial[(i + shift) % n];
    std::vector<double*> state(n);
    for (int i = 0; i < n; ++i) state[i] = &Jp[i];
    for (int i = 0; i < n; i += firn::kSvdBatch) m.project_batch(&F[i], &state[i]);
  };
  std::vector<Mat<3>> F0, F1;
  std::vector<double> J0, J1;
  clamp_all(0, F0, J0);
  clamp_all(3, F1, J1);
  int changed = 0;
  for (int i = 0; i < n; ++i) {
    const int j = (i + 3) % n;  // F1[i] is trial[j]
    EXPECT_TRUE(F1[i] == F0[j] && J1[i] == J0[j]) << "trial =\n" << trial[j];
    changed += !(F0[j] == trial[j]);
  }
  EXPECT_GT(changed, n / 2);
}

// Snow's batched stress (the fast P2G's in 3-D) is kirchhoff() particle by particle: hardened
// and not, compressed and stretched, to 1e-13 of the modulus.
TEST(SnowKirchhoffBatch, MatchesKirchhoff3D) {
  const Snow<3> m = make_snow<3>();
  std::mt19937 rng(58);
  std::uniform_real_distribution<double> u(0.6, 1.0);
  const double modulus = m.lambda0 + 2 * m.mu0;
  for (int batch = 0; batch < 100; ++batch) {
    Mat<3> F[firn::kSvdBatch], tau[firn::kSvdBatch];
    double Jp[firn::kSvdBatch];
    for (int l = 0; l < firn::kSvdBatch; ++l) {
      F[l] = random_F<3>(rng, l % 2 ? 0.02 : 0.2);
      Jp[l] = l % 3 ? u(rng) : 1.0;
    }
    m.kirchhoff_batch(F, Jp, tau);
    for (int l = 0; l < firn::kSvdBatch; ++l)
      EXPECT_LT((tau[l] - m.kirchhoff(F[l], Mat<3>::Zero(), Jp[l])).norm(), 1e-13 * modulus * m.hardening_factor(Jp[l]))
          << "F =\n" << F[l];
  }
}

// A trial F_E whose singular values are inside the bounds is elastic: F_E and J_P unchanged,
// bitwise (project returns before touching them).
TYPED_TEST(Dim, SnowInsideBoundsUnchanged) {
  constexpr int d = TypeParam::value;
  const Snow<d> m = make_snow<d>();
  std::mt19937 rng(60 + d);
  std::uniform_real_distribution<double> u(1 - 0.9 * kThetaC, 1 + 0.9 * kThetaS);
  for (int trial = 0; trial < 200; ++trial) {
    Vec<d> sigma;
    for (int i = 0; i < d; ++i) sigma(i) = u(rng);
    const Mat<d> F0 = from_singular<d>(rng, sigma);
    Mat<d> F = F0;
    double Jp = 0.93;
    m.project(F, Jp);
    EXPECT_TRUE(F == F0) << "F0 =\n" << F0 << "\nF =\n" << F;
    EXPECT_EQ(Jp, 0.93);
  }
  Mat<d> F = Mat<d>::Identity();
  double Jp = 1.0;
  m.project(F, Jp);
  EXPECT_TRUE(F == Mat<d>::Identity());
  EXPECT_EQ(Jp, 1.0);
}

// Hardening: kirchhoff and energy at J_P equal fixed-corotated with mu0, lambda0 times
// exp(xi (1 - J_P)); with the cap, times min(that, max_hardening). Same formula evaluated with
// scaled parameters, so agreement to rounding: 1e-12 relative to the stress.
TYPED_TEST(Dim, SnowHardeningFactor) {
  constexpr int d = TypeParam::value;
  const Snow<d> m = make_snow<d>();
  const Snow<d> capped = make_snow<d>(2.0);
  std::mt19937 rng(70 + d);
  const Mat<d> Z = Mat<d>::Zero();
  for (double Jp : {1.0, 0.9, 1.05, 0.5}) {
    const double h = std::exp(kXi * (1 - Jp));
    EXPECT_NEAR(m.hardening_factor(Jp), h, 1e-15 * h);
    const double hc = std::min(h, 2.0);
    EXPECT_EQ(capped.hardening_factor(Jp), hc);
    const FixedCorotated<d> fc{m.mu0 * h, m.lambda0 * h, kSnowRho};
    const FixedCorotated<d> fcc{m.mu0 * hc, m.lambda0 * hc, kSnowRho};
    for (int trial = 0; trial < 20; ++trial) {
      const Mat<d> F = random_F<d>(rng, 0.2);
      const Mat<d> tau = fc.kirchhoff(F, Z, 0), tauc = fcc.kirchhoff(F, Z, 0);
      EXPECT_LT((m.kirchhoff(F, Z, Jp) - tau).norm(), 1e-12 * tau.norm()) << "J_P " << Jp;
      EXPECT_LT((capped.kirchhoff(F, Z, Jp) - tauc).norm(), 1e-12 * tauc.norm()) << "J_P " << Jp;
      EXPECT_NEAR(m.energy(F, Jp), fc.energy(F, 0), 1e-12 * fc.energy(F, 0));
    }
  }
  // J_P = 0.9: factor e^1; J_P = 0.5: e^5 = 148 uncapped, 2 capped.
  EXPECT_NEAR(m.hardening_factor(0.9), std::exp(1.0), 1e-15 * std::exp(1.0));
  EXPECT_EQ(capped.hardening_factor(0.5), 2.0);
}

// Elastic part: P = dpsi/dF by central differences at fixed J_P (same error budget as
// materials_test: h = 1e-6, truncation and rounding both <~1e-5 Pa against |P| ~ 1e3..1e5 Pa,
// tolerance 1e-6 relative). Zero stress and energy at F = I for any J_P.
TYPED_TEST(Dim, SnowStressIsEnergyGradient) {
  constexpr int d = TypeParam::value;
  const Snow<d> m = make_snow<d>();
  std::mt19937 rng(80 + d);
  const double h = 1e-6;
  for (int trial = 0; trial < 50; ++trial) {
    const Mat<d> F = random_F<d>(rng, 0.2);
    const double Jp = 0.9 + 0.002 * trial;
    const Mat<d> P = firn::first_piola(m, F, Jp);
    Mat<d> P_fd;
    for (int i = 0; i < d; ++i)
      for (int j = 0; j < d; ++j) {
        Mat<d> Fp = F, Fm = F;
        Fp(i, j) += h;
        Fm(i, j) -= h;
        P_fd(i, j) = (m.energy(Fp, Jp) - m.energy(Fm, Jp)) / (2 * h);
      }
    EXPECT_LT((P - P_fd).norm(), 1e-6 * P.norm()) << "F =\n" << F << "\nP =\n" << P << "\nP_fd =\n" << P_fd;
  }
  const Mat<d> I = Mat<d>::Identity();
  for (double Jp : {1.0, 0.8}) {
    const double scale = m.hardening_factor(Jp) * (m.lambda0 + 2 * m.mu0);
    EXPECT_LT(m.kirchhoff(I, Mat<d>::Zero(), Jp).norm(), 1e-12 * scale);
    EXPECT_NEAR(m.energy(I, Jp), 0.0, 1e-12 * scale);
  }
}

// Model-level uniaxial compression: total F = diag(1 - s, 1, ...) driven quasi-statically in
// 1000 increments to s = 0.1 (F_trial = diag(ratio, 1, ..) F_E, then project). Closed form:
//   a = max(1 - s, 1 - theta_c)   (elastic until the clamp, then held at the clamp),
//   J_P = (1 - s) / a,  h = exp(xi (1 - J_P)),
//   tau_xx = h (2 mu0 + lambda0) (a - 1) a,  tau_yy = h lambda0 (a - 1) a.
// The recorded curve must match at every point to 1e-10 relative: F_E is a product of <= 1000
// ratios (drift <~1e-13 absolute, <~1e-11 relative to a - 1), the clamp is exact. Getting the
// J_P update, the hardening exponent or the clamp wrong is an O(1%..100%) error.
TYPED_TEST(Dim, SnowUniaxialCompressionFollowsClosedForm) {
  constexpr int d = TypeParam::value;
  const Snow<d> m = make_snow<d>();
  const int n = 1000;
  const double s_max = 0.1, lo = 1 - kThetaC;
  Mat<d> F_E = Mat<d>::Identity();
  double Jp = 1.0, prev_tau = 0.0;
  int plastic_steps = 0;
  for (int k = 1; k <= n; ++k) {
    const double s = s_max * k / n, s_prev = s_max * (k - 1) / n;
    Mat<d> inc = Mat<d>::Identity();
    inc(0, 0) = (1 - s) / (1 - s_prev);
    F_E = inc * F_E;
    m.project(F_E, Jp);
    const Mat<d> tau = m.kirchhoff(F_E, Mat<d>::Zero(), Jp);

    const double a = std::max(1 - s, lo);
    const double Jp_exact = (1 - s) / a;
    const double h = std::exp(kXi * (1 - Jp_exact));
    const double txx = h * (2 * m.mu0 + m.lambda0) * (a - 1) * a;
    const double tyy = h * m.lambda0 * (a - 1) * a;
    EXPECT_NEAR(Jp, Jp_exact, 1e-12) << "s = " << s;
    EXPECT_NEAR(tau(0, 0), txx, 1e-10 * std::abs(txx)) << "s = " << s;
    for (int i = 1; i < d; ++i) EXPECT_NEAR(tau(i, i), tyy, 1e-10 * std::abs(tyy)) << "s = " << s;
    // Off-diagonal: rounding only.
    Mat<d> off = tau;
    off.diagonal().setZero();
    EXPECT_LT(off.norm(), 1e-10 * std::abs(txx));
    // Compression stress keeps growing (in magnitude): elastic, then by hardening.
    EXPECT_LT(tau(0, 0), prev_tau) << "s = " << s;
    prev_tau = tau(0, 0);
    plastic_steps += (Jp < 1);
  }
  // Plastic from s > theta_c = 0.025 (step 250) on; step 250 itself sits on the clamp and may
  // round either way.
  EXPECT_GE(plastic_steps, n - 250);
  EXPECT_LE(plastic_steps, n - 249);
  // At s = 0.1: J_P = 0.9 / 0.975, h = exp(10 (1 - 0.923077)) = 2.158: the hardening shows.
  EXPECT_NEAR(m.hardening_factor(Jp), std::exp(kXi * (1 - 0.9 / 0.975)), 1e-9);
}

// ==========================================================================================
// Drucker-Prager
// ------------------------------------------------------------------------------------------
constexpr double kSandE = 3.537e5, kSandNu = 0.3, kSandRho = 2200;

template <int d>
DruckerPrager<d> make_sand(double cohesion = 0, double phi_deg = 30) {
  const firn::Lame l = firn::lame_parameters(kSandE, kSandNu);
  return DruckerPrager<d>{l.mu, l.lambda, phi_deg * kPi / 180, cohesion, kSandRho};
}

template <int d>
Vec<d> hencky(const Mat<d>& F) {
  return firn::svd_rotations<d>(F).sigma.array().log();
}

TEST(DruckerPragerParameters, AlphaAndHardening) {
  // The 3-D default (triaxial compression): alpha(30 deg) = sqrt(2/3) * 2 * 0.5 / 2.5 = 0.4 sqrt(2/3).
  DruckerPrager<3> m = make_sand<3>();
  EXPECT_TRUE(m.cone == DruckerPrager<3>::Cone::triaxial_compression);
  EXPECT_NEAR(m.alpha(kPi / 6), 0.4 * std::sqrt(2.0 / 3.0), 1e-15);
  // The 2-D default (plane strain): alpha = sin(phi)/sqrt(2), k_c = sqrt(2) c cos(phi).
  const DruckerPrager<2> m2 = make_sand<2>(100.0);
  EXPECT_TRUE(m2.cone == DruckerPrager<2>::Cone::plane_strain);
  EXPECT_NEAR(m2.alpha(kPi / 6), 0.5 / std::sqrt(2.0), 1e-15);
  EXPECT_NEAR(m2.cohesion_term(kPi / 6), std::sqrt(2.0) * 100 * std::cos(kPi / 6), 1e-12);
  EXPECT_EQ(m.friction(0.0), m.friction_angle);
  EXPECT_EQ(m.friction(5.0), m.friction_angle);
  m.hardening = true;  // Klar: phi = 35 + (9 q - 10) exp(-0.2 q) deg; 25 deg at q = 0.
  EXPECT_NEAR(m.friction(0.0), 25 * kPi / 180, 1e-15);
  EXPECT_NEAR(m.friction(1.0), (35 - std::exp(-0.2)) * kPi / 180, 1e-15);
  EXPECT_EQ(DruckerPrager<3>::initial_plastic, 1.0);
  EXPECT_EQ(m.accumulated_strain(DruckerPrager<3>::initial_plastic), 0.0);
}

// Trial states: F = I + 0.05 random (Hencky strains ~ +-0.05 in all directions, in tension,
// shear and compression). After project, delta_gamma(eps_new) <= 1e-12 (strain units: the
// log/exp/SVD round trip is ~1e-15, while an unprojected state has delta_gamma ~ 1e-2), the
// rotation U V^T of F is kept, q does not decrease, and projecting again changes nothing
// beyond rounding (1e-13 on F of size 1, 1e-13 on q).
TYPED_TEST(Dim, DruckerPragerProjectAdmissibleAndIdempotent) {
  constexpr int d = TypeParam::value;
  for (double c : {0.0, 100.0}) {
    SCOPED_TRACE(c);
    for (bool hard : {false, true}) {
      DruckerPrager<d> m = make_sand<d>(c);
      m.hardening = hard;
      std::mt19937 rng(90 + d);
      int tip = 0, cone = 0, elastic = 0;
      for (int trial = 0; trial < 500; ++trial) {
        const Mat<d> F_trial = random_F<d>(rng, 0.05);
        const double plastic0 = 1.0 + 0.01 * (trial % 7);
        Mat<d> F = F_trial;
        double plastic = plastic0;
        m.project(F, plastic);
        const double phi = m.friction(plastic0 - 1);  // the angle the mapping used
        EXPECT_LE(m.yield_strain(hencky<d>(F), phi), 1e-12) << "F_trial =\n" << F_trial;
        EXPECT_GE(plastic, plastic0);
        EXPECT_LT((firn::polar_rotation<d>(F) - firn::polar_rotation<d>(F_trial)).norm(), 1e-12);
        if (F == F_trial) ++elastic;
        else if (hencky<d>(F).sum() > hencky<d>(F_trial).sum() - 1e-12 &&
                 hencky<d>(F).sum() < hencky<d>(F_trial).sum() + 1e-12) ++cone;  // volume kept
        else ++tip;
        if (!hard) {  // with hardening, phi moves with q, so a second pass may project again
          Mat<d> F2 = F;
          double plastic2 = plastic;
          m.project(F2, plastic2);
          EXPECT_LT((F2 - F).norm(), 1e-13);
          EXPECT_NEAR(plastic2, plastic, 1e-13);
        }
      }
      // All three branches were exercised.
      EXPECT_GT(tip, 20);
      EXPECT_GT(cone, 20);
      EXPECT_GT(elastic, 20);
    }
  }
}

// 3-D sand maps on the spatial strain E = 1/2 log(F F^T) (DruckerPrager::project_spatial, no
// SVD) and falls back to the principal strains of the SVD (project_principal) only beyond
// moderate strains: both must give the same F, q and v_c, on every branch (inside, on the cone,
// at the tip, the volume given back), with and without cohesion, hardening, the volume
// correction and mu(I); and the stress of the spatial strain must be the SVD's. Tolerance
// 1e-13 (relative to |F| and the modulus): both are a few ulp of the strain (log/exp, the
// series to 2^-53), and a wrong sign, factor or branch is off by the plastic increment (>= 1e-6).
TEST(DruckerPragerSpatial, MatchesPrincipal3D) {
  std::mt19937 rng(95);
  std::uniform_real_distribution<double> u(0, 1);
  int kinds[4] = {0, 0, 0, 0};  // inside, volume given back, cone, tip
  for (int variant = 0; variant < 5; ++variant) {
    DruckerPrager<3> m = make_sand<3>(variant == 1 ? 100.0 : 0.0);
    m.hardening = variant == 2;
    m.volume_correction = variant == 3;
    if (variant == 4) m.mu_s = std::sin(30 * kPi / 180);
    const double modulus = m.lambda + 2 * m.mu;
    for (int trial = 0; trial < 600; ++trial) {
      const Mat<3> F0 = random_F<3>(rng, trial % 3 == 0 ? 0.002 : 0.05);
      const double plastic0 = 1.0 + 0.01 * (trial % 5);
      const double gain0 = m.volume_correction && trial % 2 ? 0.02 * u(rng) : 0.0;
      Mat<3> Fs = F0, Fp = F0;
      double ps = plastic0, pp = plastic0, gs = gain0, gp = gain0;
      const double dt = variant == 4 ? 1e-4 : 0.0;
      ASSERT_TRUE(m.project_spatial(Fs, ps, gs, dt)) << "F0 =\n" << F0;
      m.project_principal(Fp, pp, gp, dt);
      EXPECT_LT((Fs - Fp).norm(), 1e-13 * F0.norm()) << "variant " << variant << ", F0 =\n" << F0;
      EXPECT_NEAR(ps, pp, 1e-13);
      EXPECT_NEAR(gs, gp, 1e-13);
      const firn::SVD<3> svd = firn::svd_rotations<3>(F0);  // the stress on the SVD's strain
      const Mat<3> tau_svd = svd.U * m.principal_kirchhoff(Vec<3>(svd.sigma.array().log())).asDiagonal() * svd.U.transpose();
      EXPECT_LT((m.kirchhoff(F0, Mat<3>::Zero(), plastic0) - tau_svd).norm(), 1e-13 * modulus);
      const bool same_volume = std::abs(std::log(Fp.determinant()) - std::log(F0.determinant())) < 1e-12;
      if (Fp == F0) ++kinds[0];
      else if (gain0 > 0 && pp == plastic0) ++kinds[1];
      else if (same_volume) ++kinds[2];
      else ++kinds[3];
    }
  }
  EXPECT_GT(kinds[0], 100);
  EXPECT_GT(kinds[1], 20);
  EXPECT_GT(kinds[2], 100);
  EXPECT_GT(kinds[3], 100);
  // Beyond moderate strains (log strain 0.5) the spatial map declines and project() takes the SVD.
  const DruckerPrager<3> m = make_sand<3>();
  Mat<3> F = Vec<3>(std::exp(0.5), 1.0, std::exp(-0.5)).asDiagonal();
  double q = 1, g = 0;
  EXPECT_FALSE(m.project_spatial(F, q, g, 0.0));
  EXPECT_TRUE(F == Mat<3>(Vec<3>(std::exp(0.5), 1.0, std::exp(-0.5)).asDiagonal()));
  std::printf("  spatial vs principal return mapping: inside %d, volume back %d, cone %d, tip %d\n", kinds[0],
              kinds[1], kinds[2], kinds[3]);
}

// Sand's batches (the fast transfers' paths in 3-D) give what the particle-by-particle calls
// give: project_batch what project() gives (F to 1e-13 of |F|, state to 1e-13) on every branch,
// with the volume correction, mu(I) and strains beyond the series (the SVD's path), and
// kirchhoff_batch what kirchhoff() gives (1e-13 of the modulus). Both are the same arithmetic up
// to the multiply-adds vector code fuses; a wrong lane, branch or state slot is off by the
// plastic increment (>= 1e-6).
TEST(DruckerPragerBatch, MatchesScalar3D) {
  std::mt19937 rng(96);
  std::uniform_real_distribution<double> u(0, 1);
  int moved = 0, beyond = 0;
  for (int variant = 0; variant < 3; ++variant) {
    DruckerPrager<3> m = make_sand<3>(variant == 1 ? 100.0 : 0.0);
    m.volume_correction = variant == 1;
    if (variant == 2) m.mu_s = std::sin(30 * kPi / 180);
    const double dt = 1e-4, modulus = m.lambda + 2 * m.mu;
    for (int batch = 0; batch < 100; ++batch) {
      Mat<3> F[firn::kSvdBatch], ref[firn::kSvdBatch], tau[firn::kSvdBatch];
      double state[firn::kSvdBatch][2], ref_state[firn::kSvdBatch][2];
      double* s[firn::kSvdBatch];
      for (int l = 0; l < firn::kSvdBatch; ++l) {
        F[l] = random_F<3>(rng, l % 3 == 0 ? 0.002 : 0.05);
        if (l == 7 && batch % 4 == 0) F[l] = Vec<3>(std::exp(0.5), 1.0, std::exp(-0.45)).asDiagonal() * F[l];
        state[l][0] = ref_state[l][0] = 1.0 + 0.01 * l;
        state[l][1] = ref_state[l][1] = m.volume_correction && l % 2 ? 0.02 * u(rng) : 0.0;
        s[l] = state[l];
        ref[l] = F[l];
        m.project(ref[l], firn::StateOut(ref_state[l], m.state_width()), dt);
      }
      m.kirchhoff_batch(F, nullptr, tau);
      for (int l = 0; l < firn::kSvdBatch; ++l)
        EXPECT_LT((tau[l] - m.kirchhoff(F[l], Mat<3>::Zero(), firn::StateIn(state[l], 1))).norm(), 1e-13 * modulus)
            << "F =\n" << F[l];
      const Mat<3> F7 = F[7];
      m.project_batch(F, s, dt);
      beyond += !m.spatial_hencky(F7, F7.determinant(), tau[0]);
      for (int l = 0; l < firn::kSvdBatch; ++l) {
        EXPECT_LT((F[l] - ref[l]).norm(), 1e-13 * ref[l].norm()) << "variant " << variant << ", lane " << l;
        EXPECT_NEAR(state[l][0], ref_state[l][0], 1e-13);
        EXPECT_NEAR(state[l][1], ref_state[l][1], 1e-13);
        moved += state[l][0] != 1.0 + 0.01 * l;
      }
    }
  }
  EXPECT_GT(moved, 500);  // the batches yielded
  EXPECT_GT(beyond, 50);  // and took the SVD's path
}

// The plastic flow an implicit step solves with (DruckerPrager::freeze_flow, FrozenFlow in
// model.hpp). At the F it was frozen at, its stress is the stress of the return-mapped F:
// P = tau(project(F)) F^-T, on every branch, with cohesion, hardening, the volume correction and
// mu(I) (tolerance 1e-11 of the modulus: the SVD, log and exp of a 5 % strain). Near it (F
// moved by 2 % in a random direction, so that particles cross the frozen cone), its energy's
// central difference is its stress and its stress's is its tangent (principal_tangent().apply):
// to 1e-6 relative, for h = 1e-6 (the differences' error h^2, the rounding 1e-16 / h).
TYPED_TEST(Dim, DruckerPragerFrozenFlowIsTheReturnMapping) {
  constexpr int d = TypeParam::value;
  std::mt19937 rng(130 + d);
  std::uniform_real_distribution<double> u(0, 1);
  int kinds[3] = {0, 0, 0};  // inside, cone, tip
  for (int variant = 0; variant < 5; ++variant) {
    DruckerPrager<d> m = make_sand<d>(variant == 1 ? 100.0 : 0.0);
    m.hardening = variant == 2;
    m.volume_correction = variant == 3;
    if (variant == 4) m.mu_s = std::sin(30 * kPi / 180);
    const double dt = variant == 4 ? 1e-4 : 0.0, modulus = m.lambda + 2 * m.mu;
    const firn::FrozenFlow<DruckerPrager<d>, d> flow{m};
    for (int trial = 0; trial < 300; ++trial) {
      const Mat<d> F = random_F<d>(rng, 0.05);
      double state[2] = {1.0 + 0.01 * (trial % 5), m.volume_correction && trial % 2 ? 0.02 * u(rng) : 0.0};
      double frozen[DruckerPrager<d>::flow_width];
      m.freeze_flow(F, firn::StateIn(state, 2), dt, frozen);
      const firn::StateIn f(frozen, DruckerPrager<d>::flow_width);
      Mat<d> Fp = F;
      double projected[2] = {state[0], state[1]};
      m.project(Fp, firn::StateOut(projected, 2), dt);
      const Mat<d> expected = m.kirchhoff(Fp, Mat<d>::Zero(), projected[0]) * F.inverse().transpose();
      EXPECT_LT((firn::principal_tangent(flow, F, f).piola() - expected).norm(), 1e-11 * modulus)
          << "variant " << variant << ", F =\n" << F;
      if (Fp == F) ++kinds[0];
      else if (frozen[0] > 0) ++kinds[1];
      else ++kinds[2];

      const Mat<d> G = F + random_matrix<d>(rng, 0.02), dF = random_matrix<d>(rng, 1.0);
      const double h = 1e-6;
      const firn::PrincipalTangent<d> t = firn::principal_tangent(flow, G, f);
      const Mat<d> Gp = G + h * dF, Gm = G - h * dF;
      const double dW = (flow.energy(Gp, f) - flow.energy(Gm, f)) / (2 * h);
      EXPECT_NEAR(dW, (t.piola().array() * dF.array()).sum(), 1e-6 * modulus * dF.norm());
      const Mat<d> dP =
          (firn::principal_tangent(flow, Gp, f).piola() - firn::principal_tangent(flow, Gm, f).piola()) / (2 * h);
      EXPECT_LT((dP - t.apply(dF)).norm(), 1e-6 * modulus * dF.norm()) << "variant " << variant << ", G =\n" << G;
    }
  }
  EXPECT_GT(kinds[0], 50);
  EXPECT_GT(kinds[1], 50);
  EXPECT_GT(kinds[2], 50);
}

// Elastic states, compressive strain with a small deviatoric part well inside the cone
// (|eps_hat| = 1e-5 against alpha (d lambda + 2 mu)/(2 mu) |tr eps| ~ 1e-3): untouched, bitwise.
TYPED_TEST(Dim, DruckerPragerElasticStatesUntouched) {
  constexpr int d = TypeParam::value;
  const DruckerPrager<d> m = make_sand<d>();
  std::mt19937 rng(100 + d);
  for (int trial = 0; trial < 200; ++trial) {
    Vec<d> eps = Vec<d>::Constant(-1e-3);
    eps += random_matrix<d>(rng, 1e-5).col(0);
    const Mat<d> F0 = from_singular<d>(rng, Vec<d>(eps.array().exp()));
    ASSERT_LT(m.yield_strain(hencky<d>(F0), m.friction_angle), -1e-4);
    Mat<d> F = F0;
    double plastic = 1.0;
    m.project(F, plastic);
    EXPECT_TRUE(F == F0) << "F0 =\n" << F0 << "\nF =\n" << F;
    EXPECT_EQ(plastic, 1.0);
  }
}

// Pure tension (all sigma > 1): projected to the tip. Without cohesion sigma = exp(0) = 1
// exactly, so F = U V^T (a rotation, to SVD rounding 1e-14) and tau = 0 (rounding of the SVD
// of a rotation, ~1e-15 modulus; tolerance 1e-12 modulus); q grows by |eps|. With cohesion c,
// the tip is hydrostatic stress c cot(phi) in every principal direction (1e-9 relative:
// exp/log of a ~1e-3 strain with ~1e-16 rounding).
TYPED_TEST(Dim, DruckerPragerTensionGoesToTip) {
  constexpr int d = TypeParam::value;
  std::mt19937 rng(110 + d);
  std::uniform_real_distribution<double> u(1.001, 1.1);
  const DruckerPrager<d> m = make_sand<d>();
  const DruckerPrager<d> mc = make_sand<d>(100.0);
  const double modulus = m.lambda + 2 * m.mu;
  for (int trial = 0; trial < 200; ++trial) {
    Vec<d> sigma;
    for (int i = 0; i < d; ++i) sigma(i) = u(rng);
    const Mat<d> F0 = from_singular<d>(rng, sigma);
    Mat<d> F = F0;
    double plastic = 1.0;
    m.project(F, plastic);
    EXPECT_LT((F.transpose() * F - Mat<d>::Identity()).norm(), 1e-14) << "F =\n" << F;
    EXPECT_LT(m.kirchhoff(F, Mat<d>::Zero(), plastic).norm(), 1e-12 * modulus);
    EXPECT_NEAR(plastic - 1.0, Vec<d>(sigma.array().log()).norm(), 1e-14);

    Mat<d> Fc = F0;
    double pc = 1.0;
    mc.project(Fc, pc);
    const Mat<d> tau = mc.kirchhoff(Fc, Mat<d>::Zero(), pc);
    const double s_tip = 100.0 / std::tan(mc.friction_angle);  // 173.2 Pa
    EXPECT_LT((tau - s_tip * Mat<d>::Identity()).norm(), 1e-9 * s_tip) << "tau =\n" << tau;
    EXPECT_GT(pc, 1.0);
  }
}

// Volume correction (Tampubolon et al. 2017). A sand element pulled apart isotropically by a
// factor a (log volume d ln a) goes to the stress-free tip and, with the option, stores that
// log volume in v_c. Pushed back by the same factor, it must be stress-free again (the stored
// volume is given back before any elastic compression), end with F_E = I and v_c = 0; without
// the option the same path leaves it compressed by 1/a (the expanded state became its rest
// state), with a compressive stress. Compressing beyond the stored volume then builds up
// stress as usual. Tolerances: the log/exp/SVD round trip is ~1e-15.
TYPED_TEST(Dim, DruckerPragerVolumeCorrectionGivesVolumeBack) {
  constexpr int d = TypeParam::value;
  std::mt19937 rng(150 + d);
  DruckerPrager<d> with = make_sand<d>();
  with.volume_correction = true;
  const DruckerPrager<d> without = make_sand<d>();
  const double modulus = with.lambda + 2 * with.mu;
  for (int trial = 0; trial < 100; ++trial) {
    const double a = 1.01 + 0.04 * (trial % 10) / 10.0;  // 1 % .. 5 % stretch per axis
    const Mat<d> Q = random_rotation<d>(rng);
    // Step 1: tension.
    Mat<d> F = a * Q, G = F;
    double q = 1.0, qg = 1.0, vc = 0.0, vg = 0.0;
    with.project(F, q, vc);
    without.project(G, qg, vg);
    EXPECT_NEAR(vc, d * std::log(a), 1e-14);  // the log volume gained
    EXPECT_EQ(vg, 0.0);                       // without the option: untouched
    EXPECT_LT((F.transpose() * F - Mat<d>::Identity()).norm(), 1e-14);
    EXPECT_EQ(F, G);  // the same tip state either way
    // Step 2: compression back by 1/a (F <- F / a, as (I + dt grad v) F would do).
    F /= a;
    G /= a;
    with.project(F, q, vc);
    without.project(G, qg, vg);
    EXPECT_LT(with.kirchhoff(F, Mat<d>::Zero(), q).norm(), 1e-12 * modulus) << "a = " << a;
    EXPECT_LT((F.transpose() * F - Mat<d>::Identity()).norm(), 1e-13);
    EXPECT_LT(std::abs(vc), 1e-14);
    // Without: compressed by 1/a, pressure (lambda + 2 mu / d) d ln a, compressive.
    const Mat<d> tau_g = without.kirchhoff(G, Mat<d>::Zero(), qg);
    EXPECT_NEAR(tau_g.trace() / d, -(d * without.lambda + 2 * without.mu) * std::log(a), 1e-9 * modulus);
    // Step 3: compress by 1/a again: now the corrected sand carries the same stress as
    // uncorrected sand compressed once from rest (its state is the rest state, v_c = 0).
    Mat<d> H = Q / a;
    double qh = 1.0, vh = 0.0;
    without.project(H, qh, vh);
    F /= a;
    with.project(F, q, vc);
    EXPECT_LT((with.kirchhoff(F, Mat<d>::Zero(), q) - without.kirchhoff(H, Mat<d>::Zero(), qh)).norm(),
              1e-9 * modulus);
    EXPECT_EQ(vc, 0.0);
  }
}

// A partial give-back: after a tension of log volume v, a compression of log volume w < v
// leaves the sand at the tip with v_c = v - w, stress-free; states that never reach the tip
// are bitwise those of the uncorrected model (v_c stays exactly 0).
TYPED_TEST(Dim, DruckerPragerVolumeCorrectionPartialAndNeutral) {
  constexpr int d = TypeParam::value;
  std::mt19937 rng(160 + d);
  DruckerPrager<d> with = make_sand<d>();
  with.volume_correction = true;
  const DruckerPrager<d> without = make_sand<d>();
  Mat<d> F = 1.04 * random_rotation<d>(rng);
  double q = 1.0, vc = 0.0;
  with.project(F, q, vc);
  F /= 1.01;
  with.project(F, q, vc);
  EXPECT_NEAR(vc, d * (std::log(1.04) - std::log(1.01)), 1e-14);
  EXPECT_LT(with.kirchhoff(F, Mat<d>::Zero(), q).norm(), 1e-12 * (with.lambda + 2 * with.mu));
  // Compression and shear from rest, never at the tip: identical to the plain model.
  int compared = 0;
  for (int trial = 0; trial < 300; ++trial) {
    Mat<d> A = random_F<d>(rng, 0.05);
    A /= std::pow(A.determinant(), 1.0 / d) * 1.02;  // J = 1.02^-d: compression
    Mat<d> B = A;
    double qa = 1.0, qb = 1.0, va = 0.0, vb = 0.0;
    with.project(A, qa, va);
    without.project(B, qb, vb);
    EXPECT_EQ(A, B);
    EXPECT_EQ(qa, qb);
    EXPECT_EQ(va, 0.0);
    ++compared;
  }
  EXPECT_EQ(compared, 300);
  // The two-argument project (no state) is the plain model.
  Mat<d> A = 1.03 * Mat<d>::Identity(), B = A;
  double qa = 1.0, qb = 1.0;
  with.project(A, qa);
  without.project(B, qb);
  EXPECT_EQ(A, B);
}

// Hyperelasticity: P = dpsi/dF for psi = mu |eps|^2 + lambda/2 tr(eps)^2 (so tau = P F^T is the
// Kirchhoff stress of that energy), central differences as for snow (tolerance 1e-6 relative,
// see SnowStressIsEnergyGradient); zero stress at F = I.
TYPED_TEST(Dim, DruckerPragerStressIsEnergyGradient) {
  constexpr int d = TypeParam::value;
  const DruckerPrager<d> m = make_sand<d>();
  std::mt19937 rng(120 + d);
  const double h = 1e-6;
  for (int trial = 0; trial < 50; ++trial) {
    const Mat<d> F = random_F<d>(rng, 0.2);
    const Mat<d> P = firn::first_piola(m, F, 1.0);
    Mat<d> P_fd;
    for (int i = 0; i < d; ++i)
      for (int j = 0; j < d; ++j) {
        Mat<d> Fp = F, Fm = F;
        Fp(i, j) += h;
        Fm(i, j) -= h;
        P_fd(i, j) = (m.energy(Fp, 1.0) - m.energy(Fm, 1.0)) / (2 * h);
      }
    EXPECT_LT((P - P_fd).norm(), 1e-6 * P.norm()) << "F =\n" << F << "\nP =\n" << P << "\nP_fd =\n" << P_fd;
  }
  const double modulus = m.lambda + 2 * m.mu;
  EXPECT_LT(m.kirchhoff(Mat<d>::Identity(), Mat<d>::Zero(), 1.0).norm(), 1e-12 * modulus);
  EXPECT_EQ(m.energy(Mat<d>::Identity(), 1.0), 0.0);
}

// Frame indifference: tau(Q F) = Q tau(F) Q^T, psi(Q F) = psi(F), project(Q F) = Q project(F)
// with the same q. Rounding of the SVD route ~1e-14 relative; tolerances 1e-11 (stress,
// relative to the modulus) and 1e-12 (F, q).
TYPED_TEST(Dim, DruckerPragerFrameIndifference) {
  constexpr int d = TypeParam::value;
  const DruckerPrager<d> m = make_sand<d>(100.0);
  const double modulus = m.lambda + 2 * m.mu;
  std::mt19937 rng(130 + d);
  const Mat<d> Z = Mat<d>::Zero();
  for (int trial = 0; trial < 100; ++trial) {
    const Mat<d> F = random_F<d>(rng, 0.1);
    const Mat<d> Q = random_rotation<d>(rng);
    const Mat<d> tau = m.kirchhoff(F, Z, 1.0);
    EXPECT_LT((m.kirchhoff(Q * F, Z, 1.0) - Q * tau * Q.transpose()).norm(), 1e-11 * modulus);
    EXPECT_LT((tau - tau.transpose()).norm(), 1e-11 * modulus);
    EXPECT_NEAR(m.energy(Q * F, 1.0), m.energy(F, 1.0), 1e-11 * modulus);
    Mat<d> F1 = F, F2 = Q * F;
    double p1 = 1.0, p2 = 1.0;
    m.project(F1, p1);
    m.project(F2, p2);
    EXPECT_LT((F2 - Q * F1).norm(), 1e-12) << "F =\n" << F;
    EXPECT_NEAR(p2, p1, 1e-12);
  }
}

// The friction angle. A shear projection keeps tr(eps) (non-associative flow) and ends on the
// cone delta_gamma = 0, i.e. (derivation: dev s = 2 mu eps_hat, tr s = (d lambda + 2 mu) tr eps
// in f(s) = |dev s| + alpha tr s - k_c = 0, divided by 2 mu)
//   |eps_hat| = alpha (d lambda + 2 mu) / (2 mu) (-tr eps) + k_c / (2 mu),
// and eps_hat keeps its direction. In 3-D, on a triaxial compression state
// (s_1 = s_2 > s_3, eps = diag(e, e, e3)) the stresses satisfy Mohr-Coulomb with phi, c:
//   s_1 - s_3 = -(s_1 + s_3) sin(phi) + 2 c cos(phi)
// (|dev s| = sqrt(2/3)(s_1 - s_3), tr s = 2 s_1 + s_3 in f = 0 with the alpha, k_c above),
// which is what "triaxial compression calibration" means. Tolerances: rounding of log/exp/SVD
// ~1e-15 in strain (1e-12 used) and ~1e-12 Pa in stresses of ~1e3 Pa (1e-10 relative used).
TYPED_TEST(Dim, DruckerPragerConeRelation) {
  constexpr int d = TypeParam::value;
  std::mt19937 rng(140 + d);
  for (double c : {0.0, 100.0}) {
    SCOPED_TRACE(c);
    for (double phi_deg : {20.0, 30.0, 40.0}) {
      const DruckerPrager<d> m = make_sand<d>(c, phi_deg);
      const double phi = m.friction_angle, alpha = m.alpha(phi);
      const double k = alpha * (d * m.lambda + 2 * m.mu) / (2 * m.mu);
      const double kc = m.cohesion_term(phi) / (2 * m.mu);
      for (int trial = 0; trial < 100; ++trial) {
        // Compression -1e-2 plus a shear of ~3e-2: outside the cone, not beyond the tip.
        Vec<d> eps = random_matrix<d>(rng, 3e-2).col(0);
        eps.array() -= eps.sum() / d + 1e-2;  // tr eps = -d 1e-2 (to rounding)
        const Vec<d> hat0 = eps.array() - eps.sum() / d;
        if (hat0.norm() + k * eps.sum() - kc <= 1e-4) continue;  // not clearly plastic
        Mat<d> F = from_singular<d>(rng, Vec<d>(eps.array().exp()));
        double plastic = 1.0;
        m.project(F, plastic);
        const Vec<d> e = hencky<d>(F);
        const Vec<d> hat = e.array() - e.sum() / d;
        EXPECT_NEAR(e.sum(), eps.sum(), 1e-12);
        EXPECT_NEAR(hat.norm(), k * (-e.sum()) + kc, 1e-12);
        // Direction kept: eps_hat_new parallel to eps_hat_trial (up to the SVD's ordering, so
        // compare sorted vectors, which the SVD of from_singular's F also returns sorted).
        Vec<d> dir0 = hat0 / hat0.norm();
        std::sort(dir0.data(), dir0.data() + d, std::greater<double>());
        EXPECT_LT((hat / hat.norm() - dir0).norm(), 1e-9);
        EXPECT_NEAR(plastic - 1.0, hat0.norm() - hat.norm(), 1e-12);  // delta_q = delta_gamma
      }
      if constexpr (d == 3) {
        Vec<3> eps(0.01, 0.01, -0.05);  // triaxial compression (tr < 0), outside the cone
        Mat<3> F = Vec<3>(eps.array().exp()).asDiagonal();
        double plastic = 1.0;
        m.project(F, plastic);
        ASSERT_GT(plastic, 1.0);
        const firn::SVD<3> s = firn::svd_rotations<3>(F);
        const Vec<3> sp = m.principal_kirchhoff(Vec<3>(s.sigma.array().log()));
        const double s1 = sp(0), s3 = sp(2);  // sigma sorted descending: s_1 = s_2 > s_3
        EXPECT_NEAR(sp(1), s1, 1e-10 * std::abs(s3));
        EXPECT_NEAR(s1 - s3, -(s1 + s3) * std::sin(phi) + 2 * c * std::cos(phi), 1e-10 * std::abs(s3))
            << "phi = " << phi_deg << ", s = " << sp.transpose();
      }
    }
  }
}

// ------------------------------------------------------------------------------------------
// The cones (key `cone`), as element tests driven to yield.
//
// One homogeneous element (F = F_E diagonal) under mixed control: the axial Hencky strain
// (axis 0) is driven by increments de, while the lateral stresses (axes 1..d-1, equal) are held
// at s_lat: per increment the lateral strain increment is found by bisection down to one ulp
// (the projected lateral stress grows monotonically with it: elastically, and on the cone with
// slope (lambda + mu)(1 - sqrt(2) alpha) > 0 in 2-D, likewise in 3-D). Starting from the
// isotropic state s = s_lat (inside the cone), the axial strain is driven until the element
// yields and 20 increments beyond. At the end the stresses shifted to the apex,
// sigma' = c cot(phi) - s (> 0 in compression), must satisfy Mohr-Coulomb,
//   sigma'_major / sigma'_minor = (1 + sin(phi_MC)) / (1 - sin(phi_MC)),
// with phi_MC = phi for the cone matched to that path (2-D plane strain: biaxial compression;
// 3-D: triaxial compression, or extension by axial unloading), to 1e-10 relative (the bisection
// leaves ~1e-16 relative in the lateral stress, log/exp/SVD ~1e-15). The same element with a
// cone that is not matched to the path misses Mohr-Coulomb by more than 1 % (the check can fail).
template <int d>
struct Element {
  const DruckerPrager<d>& m;
  Mat<d> F;
  double plastic = 1.0;
  Vec<d> stress() const { return m.kirchhoff(F, Mat<d>::Zero(), plastic).diagonal(); }
  void trial(double de, double dl, Mat<d>& Fn, double& pn) const {
    Vec<d> inc = Vec<d>::Constant(std::exp(dl));
    inc(0) = std::exp(de);
    Fn = inc.asDiagonal() * F;
    pn = plastic;
    m.project(Fn, pn);
  }
  void step(double de, double s_lat) {
    double lo = -0.05, hi = 0.05;
    Mat<d> Fn;
    double pn;
    for (int it = 0; it < 400; ++it) {
      const double mid = 0.5 * (lo + hi);
      if (mid <= lo || mid >= hi) break;
      trial(de, mid, Fn, pn);
      (m.kirchhoff(Fn, Mat<d>::Zero(), pn)(1, 1) < s_lat ? lo : hi) = mid;
    }
    trial(de, 0.5 * (lo + hi), Fn, pn);
    F = Fn;
    plastic = pn;
  }
};

// Drives the element (axial increments de, lateral stress s_lat < 0) to yield and beyond;
// returns sin(phi_MC) of the final state, from sigma'_major / sigma'_minor.
template <int d>
double sin_phi_at_yield(const DruckerPrager<d>& m, double de, double s_lat) {
  Element<d> e{m, Mat<d>::Identity() * std::exp(s_lat / (d * m.lambda + 2 * m.mu))};
  int beyond = -1;
  for (int i = 0; i < 5000 && beyond < 20; ++i) {
    e.step(de, s_lat);
    if (e.plastic > 1.0) ++beyond;
  }
  EXPECT_EQ(beyond, 20) << "never yielded";
  const Vec<d> s = e.stress();
  const double apex = m.cohesion / std::tan(m.friction_angle);
  EXPECT_NEAR(s(1), s_lat, 1e-12 * std::abs(s_lat));
  for (int i = 2; i < d; ++i) EXPECT_NEAR(s(i), s(1), 1e-12 * std::abs(s_lat));
  const double ax = apex - s(0), lat = apex - s(1);
  const double major = std::max(ax, lat), minor = std::min(ax, lat);
  return (major - minor) / (major + minor);  // ratio r = (1 + x)/(1 - x) <=> x = (r - 1)/(r + 1)
}

TYPED_TEST(Dim, DruckerPragerConesDrivenToYield) {
  constexpr int d = TypeParam::value;
  using Cone = typename DruckerPrager<d>::Cone;
  for (double c : {0.0, 100.0}) {
    for (double phi_deg : {20.0, 30.0, 40.0}) {
      SCOPED_TRACE(testing::Message() << "c = " << c << ", phi = " << phi_deg);
      DruckerPrager<d> m = make_sand<d>(c, phi_deg);
      const double sp = std::sin(m.friction_angle);
      const double s_lat = -1000;  // Pa
      if constexpr (d == 2) {
        // Biaxial compression in plane strain: the plane-strain cone is Mohr-Coulomb with phi;
        // the triaxial cones are Mohr-Coulomb with sin(phi_2d) = sqrt(2) alpha.
        m.cone = Cone::plane_strain;
        EXPECT_NEAR(sin_phi_at_yield(m, -2e-4, s_lat), sp, 1e-10);
        for (Cone k : {Cone::triaxial_compression, Cone::triaxial_extension}) {
          m.cone = k;
          const double sp2 = std::sqrt(2.0) * m.alpha(m.friction_angle);
          EXPECT_NEAR(sin_phi_at_yield(m, -2e-4, s_lat), sp2, 1e-10);
          EXPECT_GT(std::abs(sp2 - sp), 0.01 * sp);
        }
      } else {
        m.cone = Cone::triaxial_compression;  // axial compression: s_ax < s_lat = s_lat
        EXPECT_NEAR(sin_phi_at_yield(m, -2e-4, s_lat), sp, 1e-10);
        m.cone = Cone::triaxial_extension;  // axial unloading: s_ax > s_lat
        EXPECT_NEAR(sin_phi_at_yield(m, 2e-4, s_lat), sp, 1e-10);
        // Not matched: the extension cone in compression, the compression cone in extension.
        EXPECT_GT(std::abs(sin_phi_at_yield(m, -2e-4, s_lat) - sp), 0.01 * sp);
        m.cone = Cone::triaxial_compression;
        EXPECT_GT(std::abs(sin_phi_at_yield(m, 2e-4, s_lat) - sp), 0.01 * sp);
      }
    }
  }
}

// The 3-D cones at a true-triaxial state: a trial strain with tr eps = -3e-2 and a deviatoric
// part t n (t = 3e-2: outside every cone, not beyond the tip) projected onto the cone keeps n
// and the trace, so its stress has the Lode angle of n. With n the deviatoric normal of the
// Mohr-Coulomb face, (1 + sin(phi)/3, -2 sin(phi)/3, -1 + sin(phi)/3), the inscribed cone
// touches the face there: s1 - s3 = -(s1 + s3) sin(phi) + 2 c cos(phi) to 1e-10 relative; at
// the triaxial-compression and -extension Lode angles the inscribed cone is strictly inside
// (the Mohr-Coulomb function below -1e-3 of the stress). The 3-D plane-strain cone is
// Mohr-Coulomb at n = (1, 0, -1) (the out-of-plane stress at the mean: plane-strain flow
// without dilatancy).
TEST(DruckerPragerCones, InscribedAndPlaneStrain3D) {
  using Cone = DruckerPrager<3>::Cone;
  for (double c : {0.0, 100.0}) {
    for (double phi_deg : {20.0, 30.0, 40.0}) {
      SCOPED_TRACE(testing::Message() << "c = " << c << ", phi = " << phi_deg);
      DruckerPrager<3> m = make_sand<3>(c, phi_deg);
      const double sp = std::sin(m.friction_angle), cp = std::cos(m.friction_angle);
      auto projected = [&](Vec<3> n) {
        n /= n.norm();
        const Vec<3> eps = Vec<3>::Constant(-1e-2) + 3e-2 * n;
        Mat<3> F = Vec<3>(eps.array().exp()).asDiagonal();
        double plastic = 1.0;
        m.project(F, plastic);
        EXPECT_GT(plastic, 1.0);
        return Vec<3>(m.kirchhoff(F, Mat<3>::Zero(), plastic).diagonal());
      };
      auto mc = [&](const Vec<3>& s) {  // s(0) >= s(1) >= s(2)
        return (s(0) - s(2)) + (s(0) + s(2)) * sp - 2 * c * cp;
      };
      m.cone = Cone::inscribed;
      const Vec<3> s = projected(Vec<3>(1 + sp / 3, -2 * sp / 3, -1 + sp / 3));
      ASSERT_GE(s(0), s(1));
      ASSERT_GE(s(1), s(2));
      EXPECT_NEAR(mc(s), 0.0, 1e-10 * std::abs(s(2))) << s.transpose();
      for (const Vec<3>& n : {Vec<3>(1, 1, -2), Vec<3>(2, -1, -1)}) {
        const Vec<3> t = projected(n);
        EXPECT_LT(mc(t), -1e-3 * std::abs(t(2))) << t.transpose();
      }
      m.cone = Cone::plane_strain;
      const Vec<3> p = projected(Vec<3>(1, 0, -1));
      EXPECT_NEAR(p(1), (p(0) + p(2)) / 2, 1e-10 * std::abs(p(2)));
      EXPECT_NEAR(mc(p), 0.0, 1e-10 * std::abs(p(2))) << p.transpose();
      // Every cone's tip is the Mohr-Coulomb apex c cot(phi).
      for (Cone k : {Cone::plane_strain, Cone::triaxial_compression, Cone::triaxial_extension, Cone::inscribed}) {
        m.cone = k;
        EXPECT_NEAR(m.cohesion_term(m.friction_angle) / (3 * m.alpha(m.friction_angle)), c * cp / sp, 1e-12);
      }
    }
  }
}

// mu(I) (Jop et al. 2006), the rate-dependent return mapping. An element at pressure p = 1000 Pa
// is sheared isochorically at a steady rate gamma_dot along its principal axes (the trial Hencky
// strain moves by (+delta, -delta) with delta = gamma_dot dt / 2 per step: no spin, so the shear
// stays coaxial), with the plane-strain cone (in 3-D the third axis unstrained), for which the
// cone is exactly |tau| = mu p, |tau| = |dev s| / sqrt(2), p = -tr(s)/d. Once the element flows
// steadily every step's strain is plastic: the increment is gamma_dot dt / sqrt(2) and the stress
// ratio must be mu(I) of the imposed rate, I = gamma_dot d / sqrt(p / rho_s), computed here from
// the published formula, to 1e-10 (the mapping's root is found to rounding; the approach to the
// steady state contracts by R'/(1 + R') < 0.5 per step, so 3000 steps are far beyond it).
// Rates from I = 0.016 to 1.6: mu from near mu_s to near mu_2, increasing; without a step (the
// two-argument project) the quasi-static mu_s.
TYPED_TEST(Dim, DruckerPragerMuISteadyShear) {
  constexpr int d = TypeParam::value;
  DruckerPrager<d> m = make_sand<d>();
  m.cone = DruckerPrager<d>::Cone::plane_strain;
  m.mu_s = 0.38, m.mu_2 = 0.64, m.I0 = 0.279, m.grain_diameter = 0.01, m.grain_density = 2450;
  ASSERT_TRUE(m.rate_dependent());
  const double p0 = 1000, dt = 1e-4;
  auto ratio = [&](const Mat<d>& F, double plastic) {
    const Vec<d> s = m.kirchhoff(F, Mat<d>::Zero(), plastic).diagonal();
    const double p = -s.sum() / d;
    return std::make_pair((s.array() - s.sum() / d).matrix().norm() / (std::sqrt(2.0) * p), p);
  };
  double previous = 0;
  for (double gamma_dot : {1.0, 10.0, 100.0}) {
    SCOPED_TRACE(gamma_dot);
    Mat<d> F = Mat<d>::Identity() * std::exp(-p0 / (d * m.lambda + 2 * m.mu));
    double plastic = 1.0, gain = 0.0, dq = 0.0;
    Vec<d> inc = Vec<d>::Ones();
    inc(0) = std::exp(gamma_dot * dt / 2), inc(1) = std::exp(-gamma_dot * dt / 2);
    for (int step = 0; step < 3000; ++step) {
      F = inc.asDiagonal() * F;
      const double before = plastic;
      m.project(F, plastic, gain, dt);
      dq = plastic - before;
    }
    const auto [mu, p] = ratio(F, plastic);
    EXPECT_NEAR(p, p0, 1e-9 * p0);
    const double I = gamma_dot * m.grain_diameter / std::sqrt(p / m.grain_density);
    const double expected = 0.38 + (0.64 - 0.38) / (1 + 0.279 / I);
    EXPECT_NEAR(mu, expected, 1e-10) << "I = " << I;
    EXPECT_NEAR(dq, gamma_dot * dt / std::sqrt(2.0), 1e-10 * gamma_dot * dt);
    EXPECT_GT(mu, previous);
    previous = mu;
    // The same state pushed on without a step: quasi-static, mu_s.
    Mat<d> G = inc.asDiagonal() * F;
    double q2 = plastic;
    m.project(G, q2);
    EXPECT_NEAR(ratio(G, q2).first, 0.38, 1e-10);
  }
  EXPECT_GT(previous, 0.6);  // I = 1.6: near mu_2
  // Barely rate-dependent (mu_2 = mu_s + 1e-9): the quasi-static increment, up to the radius'
  // change (mu_2 - mu_s)/mu_s |eps_hat| < 3e-9 |eps_hat| (tolerance 1e-8 |eps_hat|). The
  // regula falsi must not stall at the end where f is that small (it once returned the middle
  // of the bracket there, off by half the increment).
  m.mu_2 = 0.38 + 1e-9;
  std::mt19937 rng(170 + d);
  for (int trial = 0; trial < 100; ++trial) {
    Vec<d> eps = random_matrix<d>(rng, 3e-2).col(0);
    eps.array() -= eps.sum() / d + 1e-2;
    const Mat<d> F0 = from_singular<d>(rng, Vec<d>(eps.array().exp()));
    Mat<d> F1 = F0, F2 = F0;
    double q1 = 1.0, q2 = 1.0, g1 = 0.0, g2 = 0.0;
    m.project(F1, q1, g1, 1e-4);
    m.project(F2, q2, g2, 0.0);
    const double hat = (eps.array() - eps.sum() / d).matrix().norm();
    EXPECT_NEAR(q1, q2, 1e-8 * hat);
    EXPECT_LT((F1 - F2).norm(), 1e-8 * hat);
  }
}

}  // namespace
