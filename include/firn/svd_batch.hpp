// Decompositions of several 3x3 matrices at once, one matrix per lane of Eigen arrays (Eigen's
// packets: one AVX-512 register holds the same entry of 8 matrices): the one-sided Jacobi sweeps
// of detail::svd3_unscaled, the Newton-Schulz polar rotation and the Hencky strain's series. The
// scalar versions are latency-bound chains (each step waits for the one before), so 8
// independent ones side by side cost little more than one. Each lane does the scalar steps of its
// own matrix (a lane that is done waits, unchanged, for the others), so a matrix's result does
// not depend on its neighbours in the batch, and so not on how a rank's particles are batched.
// Used by snow (its clamp and its stress) and by Drucker-Prager sand (its strain, in the return
// mapping and the stress): the particle-steps of compacting snow and of sand.
#pragma once

#include <Eigen/Dense>
#include <algorithm>
#include <cstring>

#include "firn/math.hpp"

namespace firn {

/// How many matrices the batches below take at once.
constexpr int kSvdBatch = 8;

/// One double per lane, as a GCC/Clang vector (one AVX-512 register), and its lane masks (all
/// bits set where true): the plain vector type compiles to packed arithmetic and blends, where
/// Eigen's Array<bool> masks and select() went through memory lane by lane (measured: the
/// strain's batch below spent half its time in Eigen's assignment loops, and moving it to these
/// types made sand's whole step 1.4x faster). Without AVX-512 (FIRN_NATIVE=OFF) the compiler
/// splits them into smaller registers.
typedef double LaneDoubles __attribute__((vector_size(8 * kSvdBatch)));
typedef long long LaneMask __attribute__((vector_size(8 * kSvdBatch)));
[[gnu::always_inline]] inline LaneDoubles lanes_of(double x) { return LaneDoubles{} + x; }
/// m ? a : b, lane by lane.
[[gnu::always_inline]] inline LaneDoubles select(LaneMask m, LaneDoubles a, LaneDoubles b) {
  return (LaneDoubles)((m & (LaneMask)a) | (~m & (LaneMask)b));
}
[[gnu::always_inline]] inline bool any(LaneMask m) {
  long long r = 0;
  for (int l = 0; l < kSvdBatch; ++l) r |= m[l];
  return r != 0;
}
[[gnu::always_inline]] inline bool all(LaneMask m) {
  long long r = -1;
  for (int l = 0; l < kSvdBatch; ++l) r &= m[l];
  return r != 0;
}
[[gnu::always_inline]] inline LaneDoubles lane_abs(LaneDoubles x) {
  return (LaneDoubles)((LaneMask)x & (LaneMask{} + 0x7fffffffffffffffLL));
}
/// std::max(a, b) lane by lane (its NaN behaviour too: b only where a < b).
[[gnu::always_inline]] inline LaneDoubles lane_max(LaneDoubles a, LaneDoubles b) { return select(a < b, b, a); }
[[gnu::always_inline]] inline LaneDoubles lane_sqrt(LaneDoubles x) {
  Eigen::Array<double, kSvdBatch, 1> a;  // (Eigen's packet square root, whole lanes at once)
  std::memcpy(a.data(), &x, sizeof x);
  a = a.sqrt();
  std::memcpy(&x, a.data(), sizeof x);
  return x;
}

/// The one-sided Jacobi sweeps of detail::svd3_unscaled on kSvdBatch matrices at once: on exit
/// b[c] = F v[c] are mutually orthogonal columns (b[c][r][l]: row r of column c of lane l), V a
/// rotation, so F = sum_c b_c v_c^T with |b_c| the singular values (unsorted). Lane by lane the
/// same operations as the scalar sweeps (a lane that has converged is rotated by the identity,
/// exactly, until every lane has). Lanes the scalar SVD would rescale (entries beyond
/// [1e-100, 1e100], or not finite) are marked `scalar` and hold the identity: their callers take
/// the scalar path.
struct JacobiBatch {
  LaneDoubles b[3][3], v[3][3];  // [column][row]
  bool scalar[kSvdBatch];

  explicit JacobiBatch(const Mat<3>* F) {
    constexpr double tol = 4 * std::numeric_limits<double>::epsilon();
    constexpr int max_sweeps = 12;
    alignas(64) double entries[3][3][kSvdBatch];
    for (int l = 0; l < kSvdBatch; ++l) {
      const double m = F[l].cwiseAbs().maxCoeff();
      scalar[l] = !(m < 1e100 && m > 1e-100);  // (and F = 0: the scalar path's special case)
      const Mat<3> A = scalar[l] ? Mat<3>::Identity() : F[l];
      for (int c = 0; c < 3; ++c)
        for (int r = 0; r < 3; ++r) entries[c][r][l] = A(r, c);
    }
    std::memcpy(b, entries, sizeof b);
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) v[c][r] = lanes_of(r == c ? 1.0 : 0.0);
    const LaneDoubles one = lanes_of(1.0), zero = lanes_of(0.0);
    auto rotate = [&](int p, int q, LaneDoubles* n) __attribute__((always_inline)) {  // (as in svd3_unscaled)
      const LaneDoubles a = n[p], bb = n[q], g = dot(b[p], b[q]);
      const LaneMask active = g * g > tol * tol * (a * bb);
      if (!any(active)) return false;
      const LaneDoubles d = bb - a;
      const LaneDoubles r = lane_sqrt(d * d + 4 * g * g), u = lane_abs(d) + r;
      const LaneDoubles t = select(active, select(d >= 0, one, -one) * (2 * g) / u, zero);
      const LaneDoubles c = select(active, lane_sqrt(2 * r * u) * (0.5 / r), one), sn = c * t;
      for (int i = 0; i < 3; ++i) {
        const LaneDoubles bp = b[p][i], vp = v[p][i];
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
      LaneDoubles n[3] = {dot(b[0], b[0]), dot(b[1], b[1]), dot(b[2], b[2])};
      bool rotated = rotate(0, 1, n);
      rotated = rotate(0, 2, n) || rotated;
      rotated = rotate(1, 2, n) || rotated;
      if (!rotated) break;
    }
  }
  [[gnu::always_inline]] static LaneDoubles dot(const LaneDoubles* x, const LaneDoubles* y) {
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
  }
};

/// out[l] = svd_rotations<3>(F[l]) for l < kSvdBatch, to the scalar SVD's accuracy: the sweeps of
/// JacobiBatch, then svd3_unscaled's own end (sort, Gram-Schmidt; short next to the sweeps) lane
/// by lane; the `scalar` lanes by the scalar SVD.
inline void svd3_batch(const Mat<3>* F, SVD<3>* out) {
  const JacobiBatch J(F);
  for (int l = 0; l < kSvdBatch; ++l) {
    if (J.scalar[l]) {
      out[l] = svd_rotations<3>(F[l]);
      continue;
    }
    Mat<3> B, V;
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) B(r, c) = J.b[c][r][l], V(r, c) = J.v[c][r][l];
    out[l] = detail::svd3_from_orthogonal_columns(B, V);
  }
}

/// The singular values of kSvdBatch matrices F[l] with det F[l] > 0 clamped to [lo, hi]: F[l] <-
/// U clamp(Sigma) V^T, written as sum_c (clamp(s_c) / s_c) b_c v_c^T on JacobiBatch's columns
/// (s_c = |b_c|), so neither U nor the order of the singular values is needed and every lane's
/// arithmetic is the same (SIMD throughout). ratio[l] = det F_old / det F_new = prod s_c /
/// clamp(s_c). A lane left as it is, bitwise, with ratio 1 and changed[l] false: every s_c in
/// [lo, hi], det F <= 0 (inverted or degenerate: the caller's health check reports it), or a
/// `scalar` lane (the caller clamps it by the scalar SVD: changed false, scalar true).
inline void clamp_singular_values_batch(Mat<3>* F, double lo, double hi, double* ratio, bool* changed, bool* scalar) {
  const JacobiBatch J(F);
  alignas(64) double skip_lanes[kSvdBatch];
  for (int l = 0; l < kSvdBatch; ++l) skip_lanes[l] = J.scalar[l] || !(F[l].determinant() > 0) ? 1.0 : 0.0;
  LaneDoubles skip;
  std::memcpy(&skip, skip_lanes, sizeof skip);
  LaneDoubles scale[3], r = lanes_of(1.0);
  LaneMask in_bounds = lanes_of(0.0) == 0;  // (all lanes)
  for (int c = 0; c < 3; ++c) {
    const LaneDoubles s = lane_sqrt(JacobiBatch::dot(J.b[c], J.b[c]));
    const LaneDoubles clamped = select(s < lo, lanes_of(lo), select(s > hi, lanes_of(hi), s));
    in_bounds = in_bounds & (s >= lo) & (s <= hi);
    scale[c] = clamped / s;
    r *= s / clamped;
  }
  const LaneMask inside = (skip > 0) | in_bounds;  // (a skipped lane is left as it is)
  for (int l = 0; l < kSvdBatch; ++l) {
    ratio[l] = inside[l] ? 1.0 : r[l];
    changed[l] = !inside[l];
    scalar[l] = J.scalar[l];
  }
  if (all(inside)) return;
  for (int row = 0; row < 3; ++row)
    for (int col = 0; col < 3; ++col) {
      const LaneDoubles x = scale[0] * J.b[0][row] * J.v[0][col] + scale[1] * J.b[1][row] * J.v[1][col] +
                            scale[2] * J.b[2][row] * J.v[2][col];
      for (int l = 0; l < kSvdBatch; ++l)
        if (!inside[l]) F[l](row, col) = x[l];
    }
}

/// The Gram matrices C = F^T F of kSvdBatch matrices, entry by entry across the lanes (c[k][l]:
/// entry k = 00, 11, 22, 01, 02, 12 of lane l), filled a matrix at a time as the fast G2P
/// produces them.
struct GramBatch {
  alignas(64) double c[6][kSvdBatch];
  void set(int l, const Mat<3>& F) {
    c[0][l] = F.col(0).squaredNorm(), c[1][l] = F.col(1).squaredNorm(), c[2][l] = F.col(2).squaredNorm();
    c[3][l] = F.col(0).dot(F.col(1)), c[4][l] = F.col(0).dot(F.col(2)), c[5][l] = F.col(1).dot(F.col(2));
  }
};

/// singular_values_within<3>(F, lo, hi) of the kSvdBatch matrices of g at once: every eigenvalue
/// of C inside (lo^2, hi^2), by Sylvester's criterion on C - lo^2 I and hi^2 I - C alone (the
/// scalar test's quick accepts are sufficient conditions of the same thing), without a branch:
/// the fast G2P asks it of every snow particle, and in compacting snow the scalar test's
/// branches went either way at random. As for the scalar test, at round-off distance from a
/// bound either answer may come out ("false": compute the SVD and look).
inline void singular_values_within_batch(const GramBatch& g, double lo, double hi, bool* inside) {
  LaneDoubles c[6];
  std::memcpy(c, g.c, sizeof c);
  const LaneDoubles &c00 = c[0], &c11 = c[1], &c22 = c[2], &c01 = c[3], &c02 = c[4], &c12 = c[5];
  // Leading principal minors of the symmetric matrix with diagonal (d0, d1, d2) and
  // off-diagonals s (c01, c02, c12): s = -1 for hi^2 I - C.
  auto pd = [&](LaneDoubles d0, LaneDoubles d1, LaneDoubles d2, double s) __attribute__((always_inline)) {
    const LaneDoubles e01 = s * c01, e02 = s * c02, e12 = s * c12;
    const LaneDoubles m2 = d0 * d1 - e01 * e01;
    const LaneDoubles det =
        d0 * (d1 * d2 - e12 * e12) - e01 * (e01 * d2 - e12 * e02) + e02 * (e01 * e12 - d1 * e02);
    return LaneMask((d0 > 0) & (m2 > 0) & (det > 0));
  };
  const double l2 = lo * lo, h2 = hi * hi;
  const LaneMask ok = pd(c00 - l2, c11 - l2, c22 - l2, 1) & pd(h2 - c00, h2 - c11, h2 - c22, -1);
  for (int l = 0; l < kSvdBatch; ++l) inside[l] = ok[l] != 0;
}

/// Symmetric 3x3 matrices of the lanes by their six entries (Sym3 of math.hpp, lane-wise).
struct Sym3Lanes {
  LaneDoubles xx, yy, zz, xy, xz, yz;
  /// A B for B commuting with A (as Sym3::times_commuting).
  [[gnu::always_inline]] Sym3Lanes times_commuting(const Sym3Lanes& b) const {
    return {xx * b.xx + xy * b.xy + xz * b.xz, xy * b.xy + yy * b.yy + yz * b.yz, xz * b.xz + yz * b.yz + zz * b.zz,
            xx * b.xy + xy * b.yy + xz * b.yz, xx * b.xz + xy * b.yz + xz * b.zz, xy * b.xz + yy * b.yz + yz * b.zz};
  }
  [[gnu::always_inline]] LaneDoubles squared_norm() const {
    return xx * xx + yy * yy + zz * zz + 2 * (xy * xy + xz * xz + yz * yz);
  }
};

/// The spatial Hencky strains E[l] = 1/2 log(F[l] F[l]^T) of kSvdBatch matrices, det[l] =
/// det F[l]: log_spd_moderate's series (math.hpp) on the lanes, each lane with its own number of
/// terms (its Horner steps start when its count says). ok[l] false, E[l] untouched, where
/// log_spd_moderate would decline (det <= 0, log strains beyond 0.31): the caller's SVD path.
inline void hencky_batch(const Mat<3>* F, const double* det, Mat<3>* E, bool* ok) {
  alignas(64) double B[6][kSvdBatch], positive[kSvdBatch];
  for (int l = 0; l < kSvdBatch; ++l) {
    const Mat<3> b = symmetric_abt<3>(F[l], F[l]);
    B[0][l] = b(0, 0), B[1][l] = b(1, 1), B[2][l] = b(2, 2), B[3][l] = b(0, 1), B[4][l] = b(0, 2), B[5][l] = b(1, 2);
    positive[l] = det[l] > 0 ? 1.0 : 0.0;
  }
  LaneDoubles e[6], pos;
  std::memcpy(e, B, sizeof B);
  std::memcpy(&pos, positive, sizeof pos);
  // Y = (B - I)(B + I)^-1, as in log_spd_moderate.
  const LaneDoubles a = e[0] + 1, b = e[1] + 1, c = e[2] + 1, d = e[3], ee = e[4], f = e[5];
  const LaneDoubles axx = b * c - f * f, ayy = a * c - ee * ee, azz = a * b - d * d;
  const LaneDoubles axy = ee * f - d * c, axz = d * f - ee * b, ayz = d * ee - a * f;
  const LaneDoubles inv = 1 / (a * axx + d * axy + ee * axz);
  const Sym3Lanes shifted_inverse{axx * inv, ayy * inv, azz * inv, axy * inv, axz * inv, ayz * inv};
  const Sym3Lanes Bm{a - 2, b - 2, c - 2, d, ee, f};
  const Sym3Lanes Y = Bm.times_commuting(shifted_inverse);
  const LaneDoubles y2 = Y.squared_norm();
  const LaneMask valid = (pos > 0) & (y2 <= 0.09);
  if (!any(valid)) {
    for (int l = 0; l < kSvdBatch; ++l) ok[l] = false;
    return;
  }
  // n: the smallest n with y^(2n) < 2^-53 (2n + 1), counted as the scalar loop counts it.
  const LaneDoubles one = lanes_of(1.0), zero = lanes_of(0.0);
  LaneDoubles n = one, p = y2;
  LaneMask counting = valid;
  for (int k = 1; k < 24 && any(counting); ++k) {
    counting = counting & (p >= 0x1p-53 * (2 * k + 1));
    n += select(counting, one, zero);
    p = select(counting, p * y2, p);
  }
  int n_max = 1;
  for (int l = 0; l < kSvdBatch; ++l)
    if (valid[l]) n_max = std::max(n_max, int(n[l]));
  const Sym3Lanes Z = Y.times_commuting(Y);
  const LaneDoubles first = 1 / (2 * n - 1);
  Sym3Lanes S{first, first, first, zero, zero, zero};
  for (int k = n_max - 2; k >= 0; --k) {
    const LaneMask step = zero + k <= n - 2;  // this lane's k = n - 2 .. 0
    Sym3Lanes T = S.times_commuting(Z);
    const double ck = 1.0 / (2 * k + 1);
    T.xx += ck, T.yy += ck, T.zz += ck;
    S = {select(step, T.xx, S.xx), select(step, T.yy, S.yy), select(step, T.zz, S.zz),
         select(step, T.xy, S.xy), select(step, T.xz, S.xz), select(step, T.yz, S.yz)};
  }
  const Sym3Lanes R = Y.times_commuting(S);  // log B / 2 = artanh(Y) = Y S
  for (int l = 0; l < kSvdBatch; ++l) {
    ok[l] = valid[l] != 0;
    if (ok[l]) E[l] << R.xx[l], R.xy[l], R.xz[l], R.xy[l], R.yy[l], R.yz[l], R.xz[l], R.yz[l], R.zz[l];
  }
}

/// X[l] = exp_symmetric_small(A of lane l) for the kSvdBatch symmetric matrices of the lanes
/// of `a`: the scalar function's Horner steps on the lanes, each lane with its own number of
/// terms (counted as the scalar loop counts them; its steps start when its count says). ok[l]
/// false, X[l] untouched, where the scalar function declines (|A|_F > 1). Sand's returns to the
/// cone, 8 at a time: alone each is a chain of dependent products.
inline void exp_symmetric_small_batch(const Sym3Lanes& a, Mat<3>* X, bool* ok) {
  const LaneDoubles a2 = a.squared_norm();
  const LaneMask valid = a2 <= 1;
  const LaneDoubles an = lane_sqrt(a2), one = lanes_of(1.0), zero = lanes_of(0.0);
  LaneDoubles n = one, t = an;
  LaneMask counting = valid;
  for (int k = 1; k < 24 && any(counting); ++k) {  // the scalar loop's n = k on entry
    counting = counting & (t >= 0x1p-53);
    n += select(counting, one, zero);
    t = select(counting, t * (an / double(k + 2)), t);
  }
  int n_max = 1;
  for (int l = 0; l < kSvdBatch; ++l)
    if (valid[l]) n_max = std::max(n_max, int(n[l]));
  Sym3Lanes S{one, one, one, zero, zero, zero};
  for (int k = n_max; k >= 1; --k) {
    const LaneMask step = zero + k <= n;  // this lane's k = n .. 1
    Sym3Lanes T = S.times_commuting(a);
    const double r = 1.0 / k;
    T = {T.xx * r + 1, T.yy * r + 1, T.zz * r + 1, T.xy * r, T.xz * r, T.yz * r};
    S = {select(step, T.xx, S.xx), select(step, T.yy, S.yy), select(step, T.zz, S.zz),
         select(step, T.xy, S.xy), select(step, T.xz, S.xz), select(step, T.yz, S.yz)};
  }
  for (int l = 0; l < kSvdBatch; ++l) {
    ok[l] = valid[l] != 0;
    if (ok[l]) X[l] << S.xx[l], S.xy[l], S.xz[l], S.xy[l], S.yy[l], S.yz[l], S.xz[l], S.yz[l], S.zz[l];
  }
}

/// R[l] = polar_rotation<3>(F[l], det[l]) for l < kSvdBatch: detail::polar_newton_schulz on the
/// lanes, each lane the scalar iteration's own steps (a lane that has taken its last step keeps
/// its value while the others go on). Lanes outside the iteration's region (det <= 0,
/// |F^T F - I| >= 0.3) take the scalar path (the SVD).
inline void polar_batch(const Mat<3>* F, const double* det, Mat<3>* R) {
  alignas(64) double entries[3][3][kSvdBatch], positive[kSvdBatch];
  for (int l = 0; l < kSvdBatch; ++l) {
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) entries[c][r][l] = F[l](r, c);
    positive[l] = det[l] > 0 ? 1.0 : 0.0;
  }
  LaneDoubles x[3][3], pos;  // [column][row]
  std::memcpy(x, entries, sizeof x);
  std::memcpy(&pos, positive, sizeof pos);
  auto dot = [](const LaneDoubles* a, const LaneDoubles* b) __attribute__((always_inline)) {
    return LaneDoubles(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]);
  };
  const LaneDoubles zero = lanes_of(0.0);
  LaneMask done = zero > 0, outside = !(pos > 0);
  for (int it = 0; it < 8 && !all(done | outside); ++it) {
    const LaneDoubles d00 = dot(x[0], x[0]) - 1, d11 = dot(x[1], x[1]) - 1, d22 = dot(x[2], x[2]) - 1;
    const LaneDoubles d01 = dot(x[0], x[1]), d02 = dot(x[0], x[2]), d12 = dot(x[1], x[2]);
    // As the scalar max(max(max(|d00|, |d11|), max(|d22|, |d01|)), max(|d02|, |d12|)).
    const LaneDoubles e = lane_max(lane_max(lane_max(lane_abs(d00), lane_abs(d11)), lane_max(lane_abs(d22), lane_abs(d01))),
                                   lane_max(lane_abs(d02), lane_abs(d12)));
    if (it == 0) outside = outside | !(e < 0.3);
    LaneDoubles p00 = 1 - 0.5 * d00, p11 = 1 - 0.5 * d11, p22 = 1 - 0.5 * d22;
    LaneDoubles p01 = -0.5 * d01, p02 = -0.5 * d02, p12 = -0.5 * d12;
    const LaneMask cubic = !(e < 1.5e-8);  // the scalar step adds the quadratic term unless e is tiny
    constexpr double k = 3.0 / 8.0;
    p00 += select(cubic, k * (d00 * d00 + d01 * d01 + d02 * d02), zero);
    p11 += select(cubic, k * (d01 * d01 + d11 * d11 + d12 * d12), zero);
    p22 += select(cubic, k * (d02 * d02 + d12 * d12 + d22 * d22), zero);
    p01 += select(cubic, k * (d00 * d01 + d01 * d11 + d02 * d12), zero);
    p02 += select(cubic, k * (d00 * d02 + d01 * d12 + d02 * d22), zero);
    p12 += select(cubic, k * (d01 * d02 + d11 * d12 + d12 * d22), zero);
    const LaneMask step = ~(done | outside);
    for (int r = 0; r < 3; ++r) {
      const LaneDoubles y0 = p00 * x[0][r] + p01 * x[1][r] + p02 * x[2][r];
      const LaneDoubles y1 = p01 * x[0][r] + p11 * x[1][r] + p12 * x[2][r];
      const LaneDoubles y2 = p02 * x[0][r] + p12 * x[1][r] + p22 * x[2][r];
      x[0][r] = select(step, y0, x[0][r]);
      x[1][r] = select(step, y1, x[1][r]);
      x[2][r] = select(step, y2, x[2][r]);
    }
    done = done | (step & (e < 4e-6));  // that was the lane's last step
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
