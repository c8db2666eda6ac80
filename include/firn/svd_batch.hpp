// SVDs of several 3x3 matrices at once: the one-sided Jacobi sweeps of detail::svd3_unscaled on
// Eigen arrays with one matrix per lane (Eigen's packets: one AVX-512 register holds the same
// entry of 8 matrices). The scalar SVD is latency-bound (each plane rotation waits for the one
// before), so 8 independent ones side by side cost little more than one. Used by snow's clamp,
// the cold path that most particle-steps of compacting snow take, and (polar_batch) by its
// stress, which every particle-step needs.
#pragma once

#include <Eigen/Dense>

#include "firn/math.hpp"

namespace firn {

/// How many matrices svd3_batch decomposes at once.
constexpr int kSvdBatch = 8;

/// out[l] = svd_rotations<3>(F[l]) for l < kSvdBatch, to the scalar SVD's accuracy. Lane by lane
/// the same operations as detail::svd3_unscaled (a lane that has converged is rotated by the
/// identity, exactly, until every lane has), so a matrix's result does not depend on its
/// neighbours in the batch. Lanes the scalar SVD would rescale (entries beyond [1e-100, 1e100],
/// or not finite) are decomposed by it.
inline void svd3_batch(const Mat<3>* F, SVD<3>* out) {
  using Lanes = Eigen::Array<double, kSvdBatch, 1>;
  using Mask = Eigen::Array<bool, kSvdBatch, 1>;
  constexpr double tol = 4 * std::numeric_limits<double>::epsilon();
  constexpr int max_sweeps = 12;
  bool scalar[kSvdBatch];
  Lanes b[3][3], v[3][3];  // [column][row]
  for (int l = 0; l < kSvdBatch; ++l) {
    const double m = F[l].cwiseAbs().maxCoeff();
    scalar[l] = !(m < 1e100 && m > 1e-100);  // (and F = 0: the scalar path's special case)
    const Mat<3> A = scalar[l] ? Mat<3>::Identity() : F[l];
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) {
        b[c][r][l] = A(r, c);
        v[c][r][l] = r == c ? 1.0 : 0.0;
      }
  }
  auto dot = [](const Lanes* x, const Lanes* y) { return Lanes(x[0] * y[0] + x[1] * y[1] + x[2] * y[2]); };
  auto rotate = [&](int p, int q, Lanes* n) __attribute__((always_inline)) {  // (as in svd3_unscaled)
    const Lanes a = n[p], bb = n[q], g = dot(b[p], b[q]);
    const Mask active = g * g > tol * tol * (a * bb);
    if (!active.any()) return false;
    const Lanes d = bb - a;
    const Lanes r = (d * d + 4 * g * g).sqrt(), u = d.abs() + r;
    const Lanes t = active.select((d >= 0).select(Lanes::Constant(1.0), Lanes::Constant(-1.0)) * (2 * g) / u, 0.0);
    const Lanes c = active.select((2 * r * u).sqrt() * (0.5 / r), 1.0), sn = c * t;
    for (int i = 0; i < 3; ++i) {
      const Lanes bp = b[p][i], vp = v[p][i];
      b[p][i] = c * bp - sn * b[q][i];
      b[q][i] = sn * bp + c * b[q][i];
      v[p][i] = c * vp - sn * v[q][i];
      v[q][i] = sn * vp + c * v[q][i];
    }
    n[p] = a - t * g;
    n[q] = bb + t * g;
    return true;
  };
  for (int sweep = 0; sweep < max_sweeps; ++sweep) {
    Lanes n[3] = {dot(b[0], b[0]), dot(b[1], b[1]), dot(b[2], b[2])};
    bool rotated = rotate(0, 1, n);
    rotated = rotate(0, 2, n) || rotated;
    rotated = rotate(1, 2, n) || rotated;
    if (!rotated) break;
  }
  // The rest is short next to the sweeps: svd3_unscaled's own end, lane by lane.
  for (int l = 0; l < kSvdBatch; ++l) {
    if (scalar[l]) {
      out[l] = svd_rotations<3>(F[l]);
      continue;
    }
    Mat<3> B, V;
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) B(r, c) = b[c][r][l], V(r, c) = v[c][r][l];
    out[l] = detail::svd3_from_orthogonal_columns(B, V);
  }
}

/// R[l] = polar_rotation<3>(F[l], det[l]) for l < kSvdBatch: detail::polar_newton_schulz on the
/// lanes, each lane the scalar iteration's own steps (a lane that has taken its last step keeps
/// its value while the others go on), so its result does not depend on its neighbours. Lanes
/// outside the iteration's region (det <= 0, |F^T F - I| >= 0.3) take the scalar path (the SVD).
inline void polar_batch(const Mat<3>* F, const double* det, Mat<3>* R) {
  using Lanes = Eigen::Array<double, kSvdBatch, 1>;
  using Mask = Eigen::Array<bool, kSvdBatch, 1>;
  Lanes x[3][3];  // [column][row]
  for (int l = 0; l < kSvdBatch; ++l)
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) x[c][r][l] = F[l](r, c);
  auto dot = [](const Lanes* a, const Lanes* b) { return Lanes(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]); };
  Mask done = Mask::Constant(false), outside = Mask::Constant(false);
  for (int l = 0; l < kSvdBatch; ++l) outside[l] = !(det[l] > 0);
  for (int it = 0; it < 8 && !(done || outside).all(); ++it) {
    const Lanes d00 = dot(x[0], x[0]) - 1, d11 = dot(x[1], x[1]) - 1, d22 = dot(x[2], x[2]) - 1;
    const Lanes d01 = dot(x[0], x[1]), d02 = dot(x[0], x[2]), d12 = dot(x[1], x[2]);
    const Lanes e = d00.abs().max(d11.abs()).max(d22.abs().max(d01.abs())).max(d02.abs().max(d12.abs()));
    if (it == 0) outside = outside || !(e < 0.3);
    Lanes p00 = 1 - 0.5 * d00, p11 = 1 - 0.5 * d11, p22 = 1 - 0.5 * d22;
    Lanes p01 = -0.5 * d01, p02 = -0.5 * d02, p12 = -0.5 * d12;
    const Mask cubic = !(e < 1.5e-8);  // the scalar step adds the quadratic term unless e is tiny
    constexpr double k = 3.0 / 8.0;
    p00 += cubic.select(k * (d00 * d00 + d01 * d01 + d02 * d02), 0.0);
    p11 += cubic.select(k * (d01 * d01 + d11 * d11 + d12 * d12), 0.0);
    p22 += cubic.select(k * (d02 * d02 + d12 * d12 + d22 * d22), 0.0);
    p01 += cubic.select(k * (d00 * d01 + d01 * d11 + d02 * d12), 0.0);
    p02 += cubic.select(k * (d00 * d02 + d01 * d12 + d02 * d22), 0.0);
    p12 += cubic.select(k * (d01 * d02 + d11 * d12 + d12 * d22), 0.0);
    const Mask step = !(done || outside);
    for (int r = 0; r < 3; ++r) {
      const Lanes y0 = p00 * x[0][r] + p01 * x[1][r] + p02 * x[2][r];
      const Lanes y1 = p01 * x[0][r] + p11 * x[1][r] + p12 * x[2][r];
      const Lanes y2 = p02 * x[0][r] + p12 * x[1][r] + p22 * x[2][r];
      x[0][r] = step.select(y0, x[0][r]);
      x[1][r] = step.select(y1, x[1][r]);
      x[2][r] = step.select(y2, x[2][r]);
    }
    done = done || (step && e < 4e-6);  // that was the lane's last step
  }
  for (int l = 0; l < kSvdBatch; ++l) {
    if (outside[l] || !done[l]) {
      R[l] = polar_rotation<3>(F[l], det[l]);
      continue;
    }
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) R[l](r, c) = x[c][r][l];
  }
}

}  // namespace firn
