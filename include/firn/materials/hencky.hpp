// St-Venant-Kirchhoff elasticity in Hencky (logarithmic) strain: the elastic law of the
// Drucker-Prager model, without plasticity. With F = U diag(sigma) V^T and eps = log(sigma):
//   psi = mu |eps|^2 + lambda/2 tr(eps)^2,
//   P = U diag((2 mu eps + lambda tr eps) / sigma) V^T,  tau = U diag(2 mu eps + lambda tr eps) U^T.
// Exact for large rotations, linear in the principal log strains: a good elastic law for
// soils and rock at moderate strains.
#pragma once

#include <cmath>
#include <vector>

#include "firn/materials/model.hpp"

namespace firn {

template <int dim>
struct Hencky {
  static constexpr const char* name = "hencky";
  static constexpr bool allows_inversion = false;  // log(sigma): J <= 0 is a blown-up step
  double mu, lambda, density;

  static std::vector<Parameter> parameters() {
    return {number("density", 1000.0, positive()), number("youngs_modulus", 1e5, positive()),
            number("poisson_ratio", 0.3, Range{-1, 0.5, false, false})};
  }
  static Hencky from(const ParameterValues& p) {
    const Lame l = lame_parameters(p);
    return {l.mu, l.lambda, p.get("density")};
  }

  /// Principal Kirchhoff stresses 2 mu eps + lambda tr(eps) 1.
  Vec<dim> principal_kirchhoff(const Vec<dim>& eps) const { return (2 * mu * eps).array() + lambda * eps.sum(); }

  Mat<dim> kirchhoff(const Mat<dim>& F, const Mat<dim>& /*grad_v*/, StateIn /*state*/) const {
    const SVD<dim> s = svd_rotations<dim>(F);
    const Vec<dim> eps = s.sigma.array().log();
    return s.U * principal_kirchhoff(eps).asDiagonal() * s.U.transpose();
  }
  double energy(const Mat<dim>& F, StateIn /*state*/) const {
    const Vec<dim> eps = svd_rotations<dim>(F).sigma.array().log();
    return mu * eps.squaredNorm() + 0.5 * lambda * eps.sum() * eps.sum();
  }
  double wave_speed() const { return std::sqrt((lambda + 2 * mu) / density); }

  /// p_i = (2 mu eps_i + lambda tr eps) / sigma_i; dp_i/dsigma_j = (2 mu delta_ij + lambda) /
  /// (sigma_i sigma_j) - delta_ij p_i / sigma_i.
  Vec<dim> principal_piola(const Vec<dim>& sigma, StateIn /*state*/) const {
    return principal_kirchhoff(Vec<dim>(sigma.array().log())).cwiseQuotient(sigma);
  }
  Mat<dim> principal_piola_derivative(const Vec<dim>& sigma, StateIn s) const {
    const Vec<dim> p = principal_piola(sigma, s), inv = sigma.cwiseInverse();
    Mat<dim> H = lambda * inv * inv.transpose();
    H.diagonal() = ((2 * mu + lambda) * inv.cwiseAbs2() - p.cwiseProduct(inv)).eval();
    return H;
  }
  Mat<dim> stress_differential(const Mat<dim>& F, StateIn s, const Mat<dim>& dF, bool project_psd = false) const {
    return firn::stress_differential(*this, F, s, dF, project_psd);
  }
};

}  // namespace firn
