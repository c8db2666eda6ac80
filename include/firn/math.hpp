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

}  // namespace firn
