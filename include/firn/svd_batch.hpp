// SVDs of several 3x3 matrices at once: the one-sided Jacobi sweeps of detail::svd3_unscaled on
// Eigen arrays with one matrix per lane (Eigen's packets: one AVX-512 register holds the same
// entry of 8 matrices). The scalar SVD is latency-bound (each plane rotation waits for the one
// before), so 8 independent ones side by side cost little more than one. Used by snow's clamp,
// the cold path that most particle-steps of compacting snow take.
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

}  // namespace firn
