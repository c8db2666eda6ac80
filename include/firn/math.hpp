// Small fixed-size linear algebra and the B-spline interpolation kernels.
// Pure functions only: no MPI, no PETSc.
#pragma once

#include <Eigen/Dense>
#include <cmath>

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
  static void weights(double fx, double* w, double* dw) {
    const double d0 = 1.5 - fx, d1 = fx - 1.0, d2 = fx - 0.5;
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

/// Rotation R of the polar decomposition F = R S (det R = +1).
/// 2-D in closed form; 3-D from the SVD with signs fixed so that U, V are rotations.
template <int dim>
Mat<dim> polar_rotation(const Mat<dim>& F) {
  if constexpr (dim == 2) {
    const double c = F(0, 0) + F(1, 1), s = F(1, 0) - F(0, 1);
    const double r = std::hypot(c, s);
    if (r == 0) return Mat<dim>::Identity();
    Mat<dim> R;
    R << c / r, -s / r, s / r, c / r;
    return R;
  } else {
    Eigen::JacobiSVD<Mat<dim>> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Mat<dim> U = svd.matrixU(), V = svd.matrixV();
    if (U.determinant() < 0) U.col(dim - 1) *= -1;
    if (V.determinant() < 0) V.col(dim - 1) *= -1;
    return U * V.transpose();
  }
}

/// Singular value decomposition F = U diag(sigma) V^T with U, V proper rotations (det +1).
/// Sign convention of Irving et al. 2004 / Stomakhin et al. 2013: sigma is sorted by
/// decreasing magnitude, sigma[0] >= ... >= |sigma[dim-1]|, and only the last (smallest)
/// entry may be negative, which it is exactly when det F < 0.
template <int dim>
struct SVD {
  Mat<dim> U, V;
  Vec<dim> sigma;
};

/// SVD with rotation factors (see SVD). 2-D in closed form: the polar rotation R of F
/// (maximising tr(R^T F)) leaves S = R^T F symmetric with tr S >= 0, whose symmetric 2x2
/// eigen-decomposition S = V diag(sigma) V^T (V a rotation) gives U = R V; tr S >= 0 makes the
/// larger eigenvalue also the larger in magnitude. 3-D: Eigen::JacobiSVD (two-sided Jacobi,
/// robust for repeated and zero singular values), then the last columns of U and V are flipped
/// together with the sign of sigma[2] so that det U = det V = +1. Degenerate F (repeated, zero
/// singular values, F = 0) still give rotations and reconstruct F to round-off.
template <int dim>
SVD<dim> svd_rotations(const Mat<dim>& F) {
  static_assert(dim == 2 || dim == 3, "svd_rotations: 2-D or 3-D only");
  SVD<dim> r;
  if constexpr (dim == 2) {
    const double c = F(0, 0) + F(1, 1), s = F(1, 0) - F(0, 1);
    const double h = std::hypot(c, s);
    Mat<2> R = Mat<2>::Identity();
    if (h != 0) R << c / h, -s / h, s / h, c / h;
    Mat<2> S = R.transpose() * F;
    const double a = S(0, 0), d = S(1, 1), b = 0.5 * (S(0, 1) + S(1, 0));
    const double half_diff = 0.5 * (a - d), mean = 0.5 * (a + d);
    const double rad = std::hypot(half_diff, b);
    // Eigenvector of the larger eigenvalue: angle theta with tan(2 theta) = 2b / (a - d).
    const double theta = 0.5 * std::atan2(b, half_diff);
    const double ct = std::cos(theta), st = std::sin(theta);
    r.V << ct, -st, st, ct;
    r.U = R * r.V;
    r.sigma << mean + rad, mean - rad;
  } else {
    Eigen::JacobiSVD<Mat<3>> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
    r.U = svd.matrixU();
    r.V = svd.matrixV();
    r.sigma = svd.singularValues();
    if (r.U.determinant() < 0) {
      r.U.col(2) *= -1;
      r.sigma(2) *= -1;
    }
    if (r.V.determinant() < 0) {
      r.V.col(2) *= -1;
      r.sigma(2) *= -1;
    }
  }
  return r;
}

}  // namespace firn
