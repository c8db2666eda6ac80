// Micro-benchmark of the small SVD / polar helpers of include/firn/math.hpp and of the snow and
// sand models' per-particle calls, against Eigen's JacobiSVD (what Firn used before).
//
//   cmake -S bench -B build-bench -DCMAKE_BUILD_TYPE=Release && cmake --build build-bench -j2 --target svd_bench
//   build-bench/svd_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
//
// Each benchmark runs over the same 4096 matrices per iteration (the time is reported per
// matrix), so the calls cannot be folded and the branch predictor sees a realistic mix. The
// inputs: "snow" = F_E as the solver sees them (singular values in [0.97, 1.01], random
// rotations); "random" = entries uniform in [-1, 1].
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "firn/materials.hpp"
#include "firn/math.hpp"

namespace {

using firn::Mat;
using firn::Vec;

constexpr int kN = 4096;

Mat<3> rotation(std::mt19937& rng) {
  std::normal_distribution<double> n;
  return Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
}

// kind: 0 random, 1 snow-like strains (~1e-2), 2 near identity (~1e-12: an elastic fall).
template <int dim>
std::vector<Mat<dim>> inputs(int kind) {
  const bool snow = kind == 1;
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Mat<dim>> v(kN);
  for (auto& F : v) {
    if (snow) {
      Vec<3> s;
      for (int i = 0; i < 3; ++i) s(i) = 0.99 + 0.02 * u(rng);
      const Mat<3> F3 = rotation(rng) * s.asDiagonal() * rotation(rng).transpose();
      F = F3.template topLeftCorner<dim, dim>();
      if (dim == 2) F = Mat<dim>::Identity() + 0.01 * Mat<dim>::NullaryExpr([&] { return u(rng); });
    } else if (kind == 2) {
      F = Mat<dim>::Identity() + 1e-12 * Mat<dim>::NullaryExpr([&] { return u(rng); });
    } else {
      F = Mat<dim>::NullaryExpr([&] { return u(rng); });
    }
  }
  return v;
}

// The pre-change svd_rotations<3>: Eigen JacobiSVD + the sign fix.
firn::SVD<3> eigen_svd(const Mat<3>& F) {
  Eigen::JacobiSVD<Mat<3>> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
  firn::SVD<3> r{svd.matrixU(), svd.matrixV(), svd.singularValues()};
  if (r.U.determinant() < 0) r.U.col(2) *= -1, r.sigma(2) *= -1;
  if (r.V.determinant() < 0) r.V.col(2) *= -1, r.sigma(2) *= -1;
  return r;
}

template <class Fn, int dim = 3>
void run(benchmark::State& state, int snow, Fn fn) {
  const std::vector<Mat<dim>> in = inputs<dim>(snow);
  for (auto _ : state)
    for (const Mat<dim>& F : in) benchmark::DoNotOptimize(fn(F));
  state.SetItemsProcessed(state.iterations() * kN);
}

void BM_EigenJacobiSVD(benchmark::State& s, int snow) { run(s, snow, eigen_svd); }
void BM_Svd3(benchmark::State& s, int snow) { run(s, snow, firn::detail::svd3); }
void BM_PolarFromEigenSVD(benchmark::State& s, int snow) {
  run(s, snow, [](const Mat<3>& F) {
    const firn::SVD<3> r = eigen_svd(F);
    return Mat<3>(r.U * r.V.transpose());
  });
}
void BM_PolarFromSvd3(benchmark::State& s, int snow) {
  run(s, snow, [](const Mat<3>& F) {
    const firn::SVD<3> r = firn::detail::svd3(F);
    return Mat<3>(r.U * r.V.transpose());
  });
}
void BM_PolarRotation3(benchmark::State& s, int snow) { run(s, snow, firn::polar_rotation<3>); }
void BM_PolarNewtonSchulz3(benchmark::State& s, int snow) {
  run(s, snow, [](const Mat<3>& F) {
    Mat<3> R;
    firn::detail::polar_newton_schulz(F, R);
    return R;
  });
}
void BM_Svd2(benchmark::State& s, int snow) { run<decltype(&firn::detail::svd2), 2>(s, snow, firn::detail::svd2); }
void BM_Svd2Trig(benchmark::State& s, int snow) {  // the pre-change closed form (atan2, cos, sin)
  run<firn::SVD<2> (*)(const Mat<2>&), 2>(s, snow, [](const Mat<2>& F) {
    firn::SVD<2> r;
    const double c = F(0, 0) + F(1, 1), sn = F(1, 0) - F(0, 1), h = std::hypot(c, sn);
    Mat<2> R = Mat<2>::Identity();
    if (h != 0) R << c / h, -sn / h, sn / h, c / h;
    const Mat<2> S = R.transpose() * F;
    const double a = S(0, 0), d = S(1, 1), b = 0.5 * (S(0, 1) + S(1, 0));
    const double rad = std::hypot(0.5 * (a - d), b), th = 0.5 * std::atan2(b, 0.5 * (a - d));
    r.V << std::cos(th), -std::sin(th), std::sin(th), std::cos(th);
    r.U = R * r.V;
    r.sigma << 0.5 * (a + d) + rad, 0.5 * (a + d) - rad;
    return r;
  });
}

// The snow model's two calls per particle-step: kirchhoff (P2G) and project (G2P).
const firn::Snow<3> kSnow = firn::Snow<3>::from_youngs(1.4e5, 0.2, 2.5e-2, 7.5e-3, 10, 400);
void BM_SnowKirchhoff(benchmark::State& s, int snow) {
  run(s, snow, [](const Mat<3>& F) { return kSnow.kirchhoff(F, Mat<3>::Zero(), 0.9); });
}
void BM_SnowProject(benchmark::State& s, int snow) {
  run(s, snow, [](const Mat<3>& F) {
    Mat<3> G = F;
    double jp = 1;
    kSnow.project(G, jp);
    return G(0, 0) + jp;
  });
}
void BM_SnowHardening(benchmark::State& state, int) {
  std::vector<double> jp(kN);
  for (int i = 0; i < kN; ++i) jp[i] = 1 - 1e-4 * (i % 100);
  for (auto _ : state)
    for (double j : jp) benchmark::DoNotOptimize(kSnow.hardening_factor(j));
  state.SetItemsProcessed(state.iterations() * kN);
}
const firn::NeoHookean<3> kNH{38461.5, 57692.3, 1000};
void BM_NeoHookeanKirchhoff(benchmark::State& s, int snow) {
  run(s, snow, [](const Mat<3>& F) { return kNH.kirchhoff(F, Mat<3>::Zero(), 1); });
}

}  // namespace

BENCHMARK_CAPTURE(BM_EigenJacobiSVD, snow, 1);
BENCHMARK_CAPTURE(BM_Svd3, snow, 1);
BENCHMARK_CAPTURE(BM_EigenJacobiSVD, random, 0);
BENCHMARK_CAPTURE(BM_Svd3, random, 0);
BENCHMARK_CAPTURE(BM_PolarFromEigenSVD, snow, 1);
BENCHMARK_CAPTURE(BM_PolarFromSvd3, snow, 1);
BENCHMARK_CAPTURE(BM_PolarRotation3, snow, 1);
BENCHMARK_CAPTURE(BM_PolarNewtonSchulz3, snow, 1);
BENCHMARK_CAPTURE(BM_PolarRotation3, random, 0);
BENCHMARK_CAPTURE(BM_Svd2Trig, near_identity, 1);
BENCHMARK_CAPTURE(BM_Svd2, near_identity, 1);
BENCHMARK_CAPTURE(BM_Svd2Trig, random, 0);
BENCHMARK_CAPTURE(BM_Svd2, random, 0);
BENCHMARK_CAPTURE(BM_NeoHookeanKirchhoff, snow, 1);
BENCHMARK_CAPTURE(BM_SnowKirchhoff, snow, 1);
BENCHMARK_CAPTURE(BM_SnowProject, snow, 1);
BENCHMARK_CAPTURE(BM_NeoHookeanKirchhoff, near_identity, 2);
BENCHMARK_CAPTURE(BM_SnowKirchhoff, near_identity, 2);
BENCHMARK_CAPTURE(BM_PolarRotation3, near_identity, 2);
BENCHMARK_CAPTURE(BM_SnowProject, near_identity, 2);
BENCHMARK_CAPTURE(BM_SnowHardening, any, 2);

BENCHMARK_MAIN();
