// Small fixed-size linear algebra and the B-spline interpolation kernels.
// Pure functions only: no MPI, no PETSc.
#pragma once

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace firn {

template <int dim>
using Vec = Eigen::Matrix<double, dim, 1>;
template <int dim>
using Mat = Eigen::Matrix<double, dim, dim>;

/// Quadratic B-spline, support 3 nodes per axis. For a particle at grid coordinate
/// xg = (x - origin)/dx, the stencil starts at node base = floor(xg - 0.5) and
/// fx = xg - base lies in [0.5, 1.5).
struct QuadraticBSpline {
  static constexpr int support = 3;
  /// Ghost layer (in nodes) needed around an owned box so the stencil of every owned
  /// particle (owner node = base + 1) lies in the ghosted region.
  static constexpr int ghost_width = support - 2;
  /// MLS/APIC inverse inertia tensor factor: D_p^{-1} = inertia_inv / dx^2.
  static constexpr double inertia_inv = 4.0;

  static int base(double xg) { return static_cast<int>(std::floor(xg - 0.5)); }

  /// Weights w[a] and derivatives dw[a] (w.r.t. xg) for nodes base + a, given fx = xg - base.
  /// (T: double, or a GCC vector of doubles for several axes at once, transfer_kernels.hpp.)
  template <class T>
  static void weights(T fx, T* w, T* dw) {
    const T d0 = 1.5 - fx, d1 = fx - 1.0, d2 = fx - 0.5;
    w[0] = 0.5 * d0 * d0;
    w[1] = 0.75 - d1 * d1;
    w[2] = 0.5 * d2 * d2;
    dw[0] = -d0;
    dw[1] = -2.0 * d1;
    dw[2] = d2;
  }
};

/// Cubic B-spline, support 4 nodes per axis: base = floor(xg) - 1, fx in [1, 2).
struct CubicBSpline {
  static constexpr int support = 4;
  static constexpr int ghost_width = support - 2;
  static constexpr double inertia_inv = 3.0;

  static int base(double xg) { return static_cast<int>(std::floor(xg)) - 1; }

  static void weights(double fx, double* w, double* dw) {
    for (int a = 0; a < 4; ++a) {
      const double r = fx - a, q = std::abs(r), s = r < 0 ? -1.0 : 1.0;
      if (q < 1.0) {
        w[a] = 0.5 * q * q * q - q * q + 2.0 / 3.0;
        dw[a] = s * (1.5 * q * q - 2.0 * q);
      } else if (q < 2.0) {
        const double t = 2.0 - q;
        w[a] = t * t * t / 6.0;
        dw[a] = -s * 0.5 * t * t;
      } else {
        w[a] = 0.0;
        dw[a] = 0.0;
      }
    }
  }
};

/// Singular value decomposition F = U diag(sigma) V^T with U, V proper rotations (det +1).
/// Sign convention of Irving et al. 2004 / Stomakhin et al. 2013: sigma is sorted by
/// decreasing magnitude, sigma[0] >= ... >= |sigma[dim-1]|, and only the last (smallest)
/// entry may be negative, which it is exactly when det F < 0.
template <int dim>
struct SVD {
  Mat<dim> U, V;
  Vec<dim> sigma;
};

namespace detail {

/// Rotation (c, s) that diagonalises the symmetric 2x2 [[a, g], [g, b]]: with the new basis
/// vectors e0' = c e0 - s e1 and e1' = s e0 + c e1 (a proper rotation), the off-diagonal entry
/// becomes 0 and the diagonal becomes (a - t g, b + t g), t = s / c, |t| <= 1 (the smaller of
/// the two Jacobi angles, so that the rotation is at most 45 degrees and converges
/// quadratically when used in sweeps). Requires g != 0.
inline void jacobi_rotation(double a, double b, double g, double& c, double& s, double& t) {
  const double zeta = (b - a) / (2 * g);
  const double az = std::abs(zeta);
  // t = sign(zeta) / (|zeta| + sqrt(1 + zeta^2)); for huge |zeta| (zeta^2 would overflow)
  // the asymptote 1 / (2 zeta).
  t = az < 1e150 ? std::copysign(1.0, zeta) / (az + std::sqrt(1 + zeta * zeta)) : 0.5 / zeta;
  c = 1 / std::sqrt(1 + t * t);
  s = c * t;
}

/// A unit vector orthogonal to the unit vector u: the coordinate axis least aligned with u,
/// with its u component removed.
inline Vec<3> any_orthogonal(const Vec<3>& u) {
  const Vec<3> a = u.cwiseAbs();
  const int k = a[0] <= a[1] ? (a[0] <= a[2] ? 0 : 2) : (a[1] <= a[2] ? 1 : 2);
  Vec<3> w = -u[k] * u;
  w[k] += 1;
  return w.normalized();
}

/// 3x3 SVD by one-sided (Hestenes) Jacobi: plane rotations V_k make the columns of
/// B = F V_1 V_2 ... mutually orthogonal; then sigma_i = |b_i|, u_i = b_i / sigma_i. As in
/// McAdams et al. 2011 ("Computing the SVD of 3x3 matrices with minimal branching"), V comes
/// from a Jacobi iteration, the columns of F V are sorted by decreasing norm with a sign flip
/// that keeps V a rotation, and U is then built by orthogonalisation (so rank-deficient F,
/// where F V has zero columns, still gives an orthonormal U). Differences, for double
/// precision: exact Jacobi angles instead of the approximate quaternion ones, each computed
/// from the current columns of F V (one-sided, rather than from F^T F formed once) and swept
/// to convergence (|b_i . b_j| <= 4 eps |b_i| |b_j|), which gives the small singular values
/// to high relative accuracy; U by Gram-Schmidt (u0, u1) and u2 = u0 x u1 (det U = +1), so
/// sigma_2 = u2 . b2 carries the sign of det F.
inline SVD<3> svd3_unscaled(const Mat<3>& F);

/// The end of svd3_unscaled (and of svd3_batch's lanes): the columns of B = F V, mutually
/// orthogonal after the Jacobi sweeps, sorted by decreasing norm, and U from them.
inline SVD<3> svd3_from_orthogonal_columns(Mat<3> B, Mat<3> V) {
  constexpr double tol = 4 * std::numeric_limits<double>::epsilon();
  SVD<3> r;
  // Sort the columns by decreasing norm. Each swap is a reflection of V: negating one of the
  // two swapped columns keeps V a rotation (the sign moves into B, whose norms are unchanged).
  Vec<3> n2(B.col(0).squaredNorm(), B.col(1).squaredNorm(), B.col(2).squaredNorm());
  auto swap_cols = [&](int i, int j) {
    B.col(i).swap(B.col(j));
    V.col(i).swap(V.col(j));
    std::swap(n2[i], n2[j]);
    B.col(j) = -B.col(j);
    V.col(j) = -V.col(j);
  };
  if (n2[0] < n2[1]) swap_cols(0, 1);
  if (n2[0] < n2[2]) swap_cols(0, 2);
  if (n2[1] < n2[2]) swap_cols(1, 2);
  r.V = V;
  if (!(n2[0] > 0)) {  // F = 0 (or not finite: then everything below is NaN anyway)
    r.U.setIdentity();
    r.sigma.setZero();
    if (!(n2[0] == 0)) r.sigma.setConstant(std::numeric_limits<double>::quiet_NaN());
    return r;
  }
  const Vec<3> u0 = B.col(0) / std::sqrt(n2[0]);
  // u1: b1 without its (round-off) u0 part, twice (Gram-Schmidt "twice is enough"); a zero
  // b1 (rank 1) gets any unit vector orthogonal to u0.
  Vec<3> w = B.col(1) - u0.dot(B.col(1)) * u0;
  w -= u0.dot(w) * u0;
  const double wn = w.norm();
  const Vec<3> u1 = wn > std::numeric_limits<double>::min() / tol ? Vec<3>(w / wn) : any_orthogonal(u0);
  const Vec<3> u2 = u0.cross(u1);
  r.U.col(0) = u0;
  r.U.col(1) = u1;
  r.U.col(2) = u2;
  // The columns are sorted by |b_i|^2; sigma_1 and sigma_2 are projections, which can differ
  // from |b_i| in the last bits: clamp so that the order holds exactly (a change of round-off
  // size, and only where the values are equal to round-off).
  const double s0 = std::sqrt(n2[0]);
  const double s1 = std::min(u1.dot(B.col(1)), s0);
  const double s2 = u2.dot(B.col(2));
  r.sigma << s0, s1, std::copysign(std::min(std::abs(s2), s1), s2);
  return r;
}



inline SVD<3> svd3(const Mat<3>& F) {
  // The squared column norms overflow for entries beyond ~1e150 (and lose precision in the
  // subnormal range): far outside [1e-100, 1e100], work on F scaled by a power of two (exact).
  const double m = F.cwiseAbs().maxCoeff();
  if (!(m < 1e100 && m > 1e-100) && m > 0 && std::isfinite(m)) {
    const int e = std::ilogb(m);
    SVD<3> r = svd3_unscaled(std::ldexp(1.0, -e) * F);
    r.sigma *= std::ldexp(1.0, e);
    return r;
  }
  return svd3_unscaled(F);
}

inline SVD<3> svd3_unscaled(const Mat<3>& F) {
  constexpr double tol = 4 * std::numeric_limits<double>::epsilon();
  constexpr int max_sweeps = 12;  // a few (3..6) are used; this bounds pathological inputs
  Vec<3> b[3] = {F.col(0), F.col(1), F.col(2)};
  Vec<3> v[3] = {Vec<3>::UnitX(), Vec<3>::UnitY(), Vec<3>::UnitZ()};
  // One rotation of columns (p, q). The squared norms n[] are updated in closed form
  // (|b_p'|^2 = a - t g, |b_q'|^2 = b + t g) and refreshed every sweep. The angle:
  // t = 2 g / (d + sign(d) r), d = b - a, r = sqrt(d^2 + 4 g^2) (the smaller root of
  // t^2 + (d / g) t - 1 = 0, |t| <= 1), and c = 1 / sqrt(1 + t^2). The rotations of a sweep
  // depend on each other, so the SVD is latency-bound: with u = |d| + r, 1 + t^2 = 2 r / u and
  // c = sqrt(2 r u) / (2 r), so t and 1 / (2 r) are computed beside the second square root
  // instead of a division after it (measured: 1.2x). Inlined (always_inline: GCC kept the
  // lambda out of line, and b[], v[] in memory): another 1.2x.
  auto rotate = [&](int p, int q, double* n) __attribute__((always_inline)) {
    const double a = n[p], bb = n[q], g = b[p].dot(b[q]);
    if (!(g * g > tol * tol * (a * bb))) return false;  // orthogonal already (or zero)
    const double d = bb - a;
    const double r = std::sqrt(d * d + 4 * g * g), u = std::abs(d) + r;
    const double t = std::copysign(1.0, d) * (2 * g) / u;
    const double c = std::sqrt(2 * r * u) * (0.5 / r), sn = c * t;
    const Vec<3> bp = b[p], vp = v[p];
    b[p] = c * bp - sn * b[q];
    b[q] = sn * bp + c * b[q];
    v[p] = c * vp - sn * v[q];
    v[q] = sn * vp + c * v[q];
    n[p] = a - t * g;
    n[q] = bb + t * g;
    return true;
  };
  for (int sweep = 0; sweep < max_sweeps; ++sweep) {
    double n[3] = {b[0].squaredNorm(), b[1].squaredNorm(), b[2].squaredNorm()};
    bool rotated = rotate(0, 1, n);
    rotated = rotate(0, 2, n) || rotated;
    rotated = rotate(1, 2, n) || rotated;
    if (!rotated) break;
  }
  Mat<3> B, V;
  for (int i = 0; i < 3; ++i) B.col(i) = b[i], V.col(i) = v[i];
  return svd3_from_orthogonal_columns(B, V);
}

/// 2x2 SVD in closed form, no trigonometry. The polar rotation R of F (maximising tr(R^T F))
/// leaves S = R^T F symmetric with tr S >= 0; one Jacobi rotation V diagonalises S, so
/// U = R V; tr S >= 0 makes the larger eigenvalue also the larger in magnitude.
inline SVD<2> svd2(const Mat<2>& F) {
  SVD<2> r;
  const double c = F(0, 0) + F(1, 1), s = F(1, 0) - F(0, 1);
  const double h = std::hypot(c, s);
  Mat<2> R = Mat<2>::Identity();
  if (h != 0) R << c / h, -s / h, s / h, c / h;
  const Mat<2> S = R.transpose() * F;
  const double a = S(0, 0), d = S(1, 1), g = 0.5 * (S(0, 1) + S(1, 0));
  double ct = 1, st = 0, t = 0;
  if (g != 0) jacobi_rotation(a, d, g, ct, st, t);
  double e0 = a - t * g, e1 = d + t * g;
  Mat<2> V;
  V << ct, st, -st, ct;
  if (e0 < e1) {  // order: a quarter turn, (v0, v1) -> (v1, -v0), keeps V a rotation
    std::swap(e0, e1);
    V << st, -ct, ct, st;
  }
  r.V = V;
  r.U = R * V;
  r.sigma << e0, e1;
  return r;
}

/// Polar rotation of a 3x3 F close to a rotation (with D = F^T F - I: |D|_max < 0.3 and
/// det F > 0) by the third-order Newton-Schulz iteration X <- X (I - D/2 + 3 D^2 / 8),
/// D = X^T X - I (the Taylor polynomial of (X^T X)^(-1/2)): no division, cubic convergence,
/// |D| -> 5/8 |D|^3 per step, so 1..2 steps for the strains of snow (|D| ~ 1e-4..0.05) and at
/// most 4 at |D| = 0.3. A step with |D| < 1.5e-8 is the last and only needs the linear term
/// (what it drops, ~3/8 |D|^2, is below 1e-16). Written out on the symmetric D (6 entries):
/// about 75 flops per full step, 35 for the last, linear one.
/// `det` = det F (callers often have it). Returns false (R untouched) when F is outside that
/// region (inverted, far from a rotation).
inline bool polar_newton_schulz(const Mat<3>& F, Mat<3>& R, double det) {
  Vec<3> x0 = F.col(0), x1 = F.col(1), x2 = F.col(2);
  if (!(det > 0)) return false;
  for (int it = 0; it < 8; ++it) {
    const double d00 = x0.squaredNorm() - 1, d11 = x1.squaredNorm() - 1, d22 = x2.squaredNorm() - 1;
    const double d01 = x0.dot(x1), d02 = x0.dot(x2), d12 = x1.dot(x2);
    const double e = std::max(std::max(std::max(std::abs(d00), std::abs(d11)), std::max(std::abs(d22), std::abs(d01))),
                              std::max(std::abs(d02), std::abs(d12)));
    if (it == 0 && !(e < 0.3)) return false;
    // P = I - D/2 (+ 3/8 D^2), symmetric.
    double p00 = 1 - 0.5 * d00, p11 = 1 - 0.5 * d11, p22 = 1 - 0.5 * d22;
    double p01 = -0.5 * d01, p02 = -0.5 * d02, p12 = -0.5 * d12;
    const bool last = e < 4e-6;  // 5/8 e^3 < 1e-16 after this step
    if (!(e < 1.5e-8)) {
      constexpr double k = 3.0 / 8.0;
      p00 += k * (d00 * d00 + d01 * d01 + d02 * d02);
      p11 += k * (d01 * d01 + d11 * d11 + d12 * d12);
      p22 += k * (d02 * d02 + d12 * d12 + d22 * d22);
      p01 += k * (d00 * d01 + d01 * d11 + d02 * d12);
      p02 += k * (d00 * d02 + d01 * d12 + d02 * d22);
      p12 += k * (d01 * d02 + d11 * d12 + d12 * d22);
    }
    const Vec<3> y0 = p00 * x0 + p01 * x1 + p02 * x2;
    const Vec<3> y1 = p01 * x0 + p11 * x1 + p12 * x2;
    const Vec<3> y2 = p02 * x0 + p12 * x1 + p22 * x2;
    x0 = y0;
    x1 = y1;
    x2 = y2;
    if (last) break;
  }
  R.col(0) = x0;
  R.col(1) = x1;
  R.col(2) = x2;
  return true;
}

}  // namespace detail

/// A symmetric 3x3 matrix by its six entries, for the series below: the product of two that
/// commute (polynomials in the same matrix) is symmetric, so six dot products give it.
struct Sym3 {
  double xx, yy, zz, xy, xz, yz;
  static Sym3 of(const Mat<3>& A) {  // the upper triangle of A
    return {A(0, 0), A(1, 1), A(2, 2), A(0, 1), A(0, 2), A(1, 2)};
  }
  Mat<3> matrix() const {
    Mat<3> A;
    A << xx, xy, xz, xy, yy, yz, xz, yz, zz;
    return A;
  }
  /// A B for B commuting with A.
  Sym3 times_commuting(const Sym3& b) const {
    return {xx * b.xx + xy * b.xy + xz * b.xz, xy * b.xy + yy * b.yy + yz * b.yz, xz * b.xz + yz * b.yz + zz * b.zz,
            xx * b.xy + xy * b.yy + xz * b.yz, xx * b.xz + xy * b.yz + xz * b.zz, xy * b.xz + yy * b.yz + yz * b.zz};
  }
  double squared_norm() const { return xx * xx + yy * yy + zz * zz + 2 * (xy * xy + xz * xz + yz * yz); }
};

/// log B of a symmetric positive definite 3x3 B (B = F F^T of a moderate strain), without an
/// eigendecomposition: log B = 2 artanh(Y) = 2 Y (1 + Y^2/3 + Y^4/5 + ...), Y = (B - I)(B + I)^-1,
/// a symmetric matrix that commutes with B, its eigenvalues tanh(eps_i) for B's eigenvalues
/// exp(2 eps_i). The terms are counted from y = |Y|_F (>= every |tanh eps_i|) so that the
/// truncation, below y^(2n) / (2n + 1) relative to the largest |eps_i|, is under 2^-53: 7 terms at
/// y = 0.05 (a log strain of 5 %), 16 at y = 0.3. Beyond y = 0.3 (log strains above 0.31) it
/// returns false and leaves L alone: the caller takes the SVD. 18 multiplications a term and one
/// division: a few times cheaper than svd3 for the strains of sand. L = scale log B (scale 1/2:
/// the Hencky strain of B = F F^T).
inline bool log_spd_moderate(const Mat<3>& B, Mat<3>& L, double scale = 1) {
  // (B + I)^-1 = adj(B + I) / det(B + I); B + I is symmetric with eigenvalues > 1.
  const double a = B(0, 0) + 1, b = B(1, 1) + 1, c = B(2, 2) + 1, d = B(0, 1), e = B(0, 2), f = B(1, 2);
  const double axx = b * c - f * f, ayy = a * c - e * e, azz = a * b - d * d;
  const double axy = e * f - d * c, axz = d * f - e * b, ayz = d * e - a * f;
  const double inv = 1 / (a * axx + d * axy + e * axz);
  const Sym3 shifted_inverse{axx * inv, ayy * inv, azz * inv, axy * inv, axz * inv, ayz * inv};
  const Sym3 Bm{a - 2, b - 2, c - 2, d, e, f};  // B - I
  const Sym3 Y = Bm.times_commuting(shifted_inverse);
  const double y2 = Y.squared_norm();
  if (!(y2 <= 0.09)) return false;
  int n = 1;  // the smallest n with y^(2n) < 2^-53 (2n + 1)
  for (double p = y2; n < 24 && p >= 0x1p-53 * (2 * n + 1); p *= y2) ++n;
  const Sym3 Z = Y.times_commuting(Y);
  Sym3 S{1.0 / (2 * n - 1), 1.0 / (2 * n - 1), 1.0 / (2 * n - 1), 0, 0, 0};
  for (int k = n - 2; k >= 0; --k) {
    S = S.times_commuting(Z);
    const double ck = 1.0 / (2 * k + 1);
    S.xx += ck, S.yy += ck, S.zz += ck;
  }
  const Sym3 R = Y.times_commuting(S);
  const double k = 2 * scale;
  L << k * R.xx, k * R.xy, k * R.xz, k * R.xy, k * R.yy, k * R.yz, k * R.xz, k * R.yz, k * R.zz;
  return true;
}

/// exp A of a symmetric 3x3 A with |A|_F <= 1 by its Taylor series (Horner), the terms counted
/// so that the truncation a^n / n! (a = |A|_F) is under 2^-53: 8 terms at a = 0.01, 18 at a = 1.
/// Returns false for a larger A (X untouched).
inline bool exp_symmetric_small(const Mat<3>& A, Mat<3>& X) {
  const Sym3 a = Sym3::of(A);
  const double a2 = a.squared_norm();
  if (!(a2 <= 1)) return false;
  const double an = std::sqrt(a2);
  int n = 1;  // the smallest n with a^n / n! < 2^-53
  for (double t = an; n < 24 && t >= 0x1p-53; t *= an / (n + 1)) ++n;
  Sym3 S{1, 1, 1, 0, 0, 0};
  for (int k = n; k >= 1; --k) {
    S = S.times_commuting(a);
    const double r = 1.0 / k;
    S = {S.xx * r + 1, S.yy * r + 1, S.zz * r + 1, S.xy * r, S.xz * r, S.yz * r};
  }
  X = S.matrix();
  return true;
}

/// SVD with rotation factors (see SVD). 2-D: closed form (detail::svd2). 3-D: one-sided Jacobi
/// (detail::svd3), accurate to a few ulp of |F| in reconstruction and orthogonality, and to
/// high relative accuracy in the singular values. Degenerate F (repeated or zero singular
/// values, rank 0, 1, 2, F = 0) still give rotations U, V and reconstruct F to round-off.
template <int dim>
SVD<dim> svd_rotations(const Mat<dim>& F) {
  static_assert(dim == 2 || dim == 3, "svd_rotations: 2-D or 3-D only");
  if constexpr (dim == 2)
    return detail::svd2(F);
  else
    return detail::svd3(F);
}

/// A B^T for a product known to be symmetric (e.g. (F - R) F^T, R the polar rotation of F):
/// the upper triangle computed, the lower one mirrored, so the result is exactly symmetric.
template <int dim>
Mat<dim> symmetric_abt(const Mat<dim>& A, const Mat<dim>& B) {
  Mat<dim> T;
  for (int i = 0; i < dim; ++i)
    for (int j = i; j < dim; ++j) T(i, j) = T(j, i) = A.row(i).dot(B.row(j));
  return T;
}

/// True if every singular value of F lies strictly inside (lo, hi), 0 <= lo < hi, decided
/// without an SVD: the eigenvalues of C = F^T F are the squared singular values, so the test is
/// C - lo^2 I and hi^2 I - C both positive definite, by their leading principal minors
/// (Sylvester's criterion), after a quicker sufficient test (Gershgorin discs). A few dozen flops. At round-off distance from a bound either answer
/// may come out; callers treat "false" as "compute the SVD and look", never as "outside".
template <int dim>
inline bool singular_values_within(const Mat<dim>& F, double lo, double hi) {
  const double l2 = lo * lo, h2 = hi * hi;
  if constexpr (dim == 2) {
    const double c00 = F.col(0).squaredNorm(), c11 = F.col(1).squaredNorm(), c01 = F.col(0).dot(F.col(1));
    const double a00 = c00 - l2, a11 = c11 - l2, b00 = h2 - c00, b11 = h2 - c11, o = c01 * c01;
    return a00 > 0 && b00 > 0 && a00 * a11 > o && b00 * b11 > o;
  } else {
    const double c00 = F.col(0).squaredNorm(), c11 = F.col(1).squaredNorm(), c22 = F.col(2).squaredNorm();
    const double c01 = F.col(0).dot(F.col(1)), c02 = F.col(0).dot(F.col(2)), c12 = F.col(1).dot(F.col(2));
    // Quick accepts (the common case, F far inside): |C - I|_F bounds every |lambda - 1|; then
    // every Gershgorin disc of C inside (lo^2, hi^2).
    const double r = std::min(h2 - 1, 1 - l2);
    const double e00 = c00 - 1, e11 = c11 - 1, e22 = c22 - 1;
    if (r > 0 && e00 * e00 + e11 * e11 + e22 * e22 + 2 * (c01 * c01 + c02 * c02 + c12 * c12) < r * r) return true;
    const double a01 = std::abs(c01), a02 = std::abs(c02), a12 = std::abs(c12);
    const double r0 = a01 + a02, r1 = a01 + a12, r2 = a02 + a12;
    if (std::min(std::min(c00 - r0, c11 - r1), c22 - r2) > l2 && std::max(std::max(c00 + r0, c11 + r1), c22 + r2) < h2)
      return true;
    // Symmetric A with diagonal (d0, d1, d2) and off-diagonals c01, c02, c12 (the same for
    // C - lo^2 I and, negated, for hi^2 I - C): minors d0, d0 d1 - c01^2, det A.
    auto pd = [&](double d0, double d1, double d2, double s) {  // s = +1: A, s = -1: -C part
      const double e01 = s * c01, e02 = s * c02, e12 = s * c12;
      const double m2 = d0 * d1 - e01 * e01;
      const double det = d0 * (d1 * d2 - e12 * e12) - e01 * (e01 * d2 - e12 * e02) + e02 * (e01 * e12 - d1 * e02);
      return d0 > 0 && m2 > 0 && det > 0;
    };
    return pd(c00 - l2, c11 - l2, c22 - l2, 1) && pd(h2 - c00, h2 - c11, h2 - c22, -1);
  }
}

/// Rotation R of the polar decomposition F = R S (det R = +1; for det F < 0, S has one
/// negative eigenvalue: R = U V^T of svd_rotations).
/// 2-D in closed form; 3-D by Newton-Schulz for F near a rotation (snow, small strains: the
/// common case), else from svd_rotations.
/// `det` must be F.determinant() (the overload without it computes it).
template <int dim>
Mat<dim> polar_rotation(const Mat<dim>& F, double det) {
  if constexpr (dim == 2) {
    (void)det;
    const double c = F(0, 0) + F(1, 1), s = F(1, 0) - F(0, 1);
    const double r = std::hypot(c, s);
    if (r == 0) return Mat<dim>::Identity();
    Mat<dim> R;
    R << c / r, -s / r, s / r, c / r;
    return R;
  } else {
    Mat<3> R;
    if (detail::polar_newton_schulz(F, R, det)) return R;
    const SVD<3> s = detail::svd3(F);
    return s.U * s.V.transpose();
  }
}

template <int dim>
Mat<dim> polar_rotation(const Mat<dim>& F) {
  if constexpr (dim == 2)
    return polar_rotation<2>(F, 0.0);  // the 2-D closed form does not use det
  else
    return polar_rotation<3>(F, F.determinant());
}

}  // namespace firn
