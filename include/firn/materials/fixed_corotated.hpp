// Fixed-corotated elasticity (Stomakhin et al. 2012): psi = mu |F - R|^2 + lambda/2 (J - 1)^2,
// P = 2 mu (F - R) + lambda (J - 1) J F^-T, so tau = 2 mu (F - R) F^T + lambda (J - 1) J I.
#pragma once

#include <cmath>
#include <vector>

#include "firn/materials/model.hpp"

namespace firn {

template <int dim>
struct FixedCorotated {
  static constexpr const char* name = "fixed_corotated";
  static constexpr bool allows_inversion = true;  // defined and restoring for J <= 0
  double mu, lambda, density;

  static std::vector<Parameter> parameters() {
    return {number("density", 1000.0, positive()), number("youngs_modulus", 1e5, positive()),
            number("poisson_ratio", 0.3, Range{-1, 0.5, false, false})};
  }
  static FixedCorotated from(const ParameterValues& p) {
    const Lame l = lame_parameters(p);
    return {l.mu, l.lambda, p.get("density")};
  }

  Mat<dim> kirchhoff(const Mat<dim>& F, const Mat<dim>& /*grad_v*/, StateIn /*state*/) const {
    const double J = F.determinant();
    const Mat<dim> R = polar_rotation<dim>(F, J);
    Mat<dim> tau = (2 * mu) * symmetric_abt<dim>(F - R, F);  // (F - R) F^T = R (S - I) S R^T
    tau.diagonal().array() += lambda * (J - 1) * J;
    return tau;
  }
  double energy(const Mat<dim>& F, StateIn /*state*/) const {
    const double J = F.determinant();
    return mu * (F - polar_rotation<dim>(F)).squaredNorm() + 0.5 * lambda * (J - 1) * (J - 1);
  }
  double wave_speed() const { return std::sqrt((lambda + 2 * mu) / density); }

  /// p_i = 2 mu (sigma_i - 1) + lambda (J - 1) J / sigma_i (J / sigma_i as a product: no division).
  Vec<dim> principal_piola(const Vec<dim>& sigma, StateIn /*state*/) const {
    const double J = sigma.prod();
    Vec<dim> p;
    for (int i = 0; i < dim; ++i) p(i) = 2 * mu * (sigma(i) - 1) + lambda * (J - 1) * product_except<dim>(sigma, i);
    return p;
  }
  Mat<dim> principal_piola_derivative(const Vec<dim>& sigma, StateIn /*state*/) const {
    const double J = sigma.prod();
    Mat<dim> H;
    for (int i = 0; i < dim; ++i)
      for (int j = 0; j < dim; ++j)
        H(i, j) = i == j ? 2 * mu + lambda * std::pow(product_except<dim>(sigma, i), 2)
                         : lambda * (product_except<dim>(sigma, i) * product_except<dim>(sigma, j) +
                                     (J - 1) * product_except<dim>(sigma, i, j));
    return H;
  }
  Mat<dim> stress_differential(const Mat<dim>& F, StateIn s, const Mat<dim>& dF, bool project_psd = false) const {
    return firn::stress_differential(*this, F, s, dF, project_psd);
  }
};

}  // namespace firn
