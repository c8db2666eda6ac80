// Neo-Hookean elasticity: psi = mu/2 (tr(F^T F) - d) - mu ln J + lambda/2 (ln J)^2,
// P = mu (F - F^-T) + lambda ln J F^-T, so tau = mu (F F^T - I) + lambda ln J I.
#pragma once

#include <array>
#include <cmath>
#include <vector>

#include "firn/materials/model.hpp"

namespace firn {

template <int dim>
struct NeoHookean {
  static constexpr const char* name = "neo_hookean";
  static constexpr bool allows_inversion = false;  // ln J: J <= 0 is a blown-up step
  double mu, lambda, density;

  static std::vector<Parameter> parameters() {
    return {number("density", 1000.0, positive()), number("youngs_modulus", 1e5, positive()),
            number("poisson_ratio", 0.3, Range{-1, 0.5, false, false})};
  }
  static NeoHookean from(const ParameterValues& p) {
    const Lame l = lame_parameters(p);
    return {l.mu, l.lambda, p.get("density")};
  }

  Mat<dim> kirchhoff(const Mat<dim>& F, const Mat<dim>& /*grad_v*/, StateIn /*state*/) const {
    return kirchhoff_from(F, kirchhoff_scalar(F));
  }
  /// kirchhoff() in two parts, the call to log apart: the explicit P2G computes ln J for a
  /// block of particles before their stencil loops (transfer_kernels.hpp, p2g_mls), because a
  /// call inside the loop makes GCC spill every live SIMD register around it. The same
  /// arithmetic as one kirchhoff() call.
  /// (F: any Eigen expression, so that the fast P2G passes the particle's F in place: a copy
  /// into a temporary went through Eigen's out-of-line assignment loop, and reading it back
  /// stalled on store forwarding.)
  template <class MatF>
  double kirchhoff_scalar(const Eigen::MatrixBase<MatF>& F) const { return std::log(F.determinant()); }
  /// tau = a F F^T + b I: {a, b} from ln J. (The 3-D MLS P2G builds tau's columns from them in
  /// SIMD lanes, transfer_kernels.hpp, affine_slots_of_left_cauchy_green.)
  std::array<double, 2> kirchhoff_coefficients(double logJ) const { return {mu, lambda * logJ - mu}; }
  template <class MatF>
  Mat<dim> kirchhoff_from(const Eigen::MatrixBase<MatF>& F, double logJ) const {
    const auto [a, b] = kirchhoff_coefficients(logJ);
    Mat<dim> tau = a * (F * F.transpose());
    tau.diagonal().array() += b;
    return tau;
  }
  double energy(const Mat<dim>& F, StateIn /*state*/) const {
    const double logJ = std::log(F.determinant());
    return 0.5 * mu * ((F.transpose() * F).trace() - dim) - mu * logJ + 0.5 * lambda * logJ * logJ;
  }
  double wave_speed() const { return std::sqrt((lambda + 2 * mu) / density); }

  /// p_i = mu (sigma_i - 1/sigma_i) + lambda ln J / sigma_i.
  Vec<dim> principal_piola(const Vec<dim>& sigma, StateIn /*state*/) const {
    const double logJ = std::log(sigma.prod());
    return (mu * (sigma.array() - sigma.array().inverse()) + lambda * logJ * sigma.array().inverse()).matrix();
  }
  Mat<dim> principal_piola_derivative(const Vec<dim>& sigma, StateIn /*state*/) const {
    const double logJ = std::log(sigma.prod());
    const Vec<dim> inv = sigma.array().inverse();
    Mat<dim> H = lambda * inv * inv.transpose();
    for (int i = 0; i < dim; ++i) H(i, i) = mu * (1 + inv(i) * inv(i)) + lambda * (1 - logJ) * inv(i) * inv(i);
    return H;
  }
  Mat<dim> stress_differential(const Mat<dim>& F, StateIn s, const Mat<dim>& dF, bool project_psd = false) const {
    return firn::stress_differential(*this, F, s, dF, project_psd);
  }
};

}  // namespace firn
