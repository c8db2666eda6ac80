// Weakly compressible fluid: Tait equation of state p = (K/gamma)(J^-gamma - 1), so that K is
// the bulk modulus at rest (dp/d(-ln J) = K at J = 1), with optional Newtonian viscosity.
// Only the volume ratio matters: project() resets F to J^(1/d) I, so no shear stress builds up.
#pragma once

#include <cmath>
#include <vector>

#include "firn/materials/model.hpp"

namespace firn {

template <int dim>
struct Fluid {
  static constexpr const char* name = "fluid";
  static constexpr bool allows_inversion = false;
  double bulk_modulus, gamma, viscosity, density;

  static std::vector<Parameter> parameters() {
    return {number("density", 1000.0, positive()), number("bulk_modulus", 2e5, positive()),
            number("gamma", 7.0, positive()), number("viscosity", 0.0, non_negative())};
  }
  static Fluid from(const ParameterValues& p) {
    return {p.get("bulk_modulus"), p.get("gamma"), p.get("viscosity"), p.get("density")};
  }

  double pressure(double J) const { return bulk_modulus / gamma * (std::pow(J, -gamma) - 1); }

  Mat<dim> kirchhoff(const Mat<dim>& F, const Mat<dim>& grad_v, StateIn /*state*/) const {
    const double J = F.determinant();
    Mat<dim> tau = Mat<dim>::Zero();
    if (viscosity > 0) {  // deviatoric strain rate, tau = J * 2 eta dev(D)
      Mat<dim> D = 0.5 * (grad_v + grad_v.transpose());
      D.diagonal().array() -= D.trace() / dim;
      tau = 2 * viscosity * J * D;
    }
    tau.diagonal().array() -= J * pressure(J);
    return tau;
  }
  void project(Mat<dim>& F, StateOut /*state*/) const {
    const double J = F.determinant();
    F = std::pow(J, 1.0 / dim) * Mat<dim>::Identity();
  }
  /// psi(J) = -int_1^J p dJ', so that P = dpsi/dF = -p J F^-T.
  double energy(const Mat<dim>& F, StateIn /*state*/) const {
    const double J = F.determinant();
    if (std::abs(gamma - 1) < 1e-8) return bulk_modulus * ((J - 1) - std::log(J));  // the gamma -> 1 limit
    return bulk_modulus / gamma * ((std::pow(J, 1 - gamma) - 1) / (gamma - 1) + (J - 1));
  }
  double wave_speed() const { return std::sqrt(bulk_modulus / density); }

  /// The elastic (pressure) part: p_i = -p(J) J / sigma_i. The viscous stress depends on the
  /// velocity gradient, not on F: it is not part of the differential.
  Vec<dim> principal_piola(const Vec<dim>& sigma, StateIn /*state*/) const {
    const double pJ = pressure(sigma.prod());
    Vec<dim> p;
    for (int i = 0; i < dim; ++i) p(i) = -pJ * product_except<dim>(sigma, i);
    return p;
  }
  Mat<dim> principal_piola_derivative(const Vec<dim>& sigma, StateIn /*state*/) const {
    const double J = sigma.prod(), pJ = pressure(J);
    const double dp_dJ = -bulk_modulus * std::pow(J, -gamma - 1);
    Mat<dim> H;
    for (int i = 0; i < dim; ++i)
      for (int j = 0; j < dim; ++j)
        H(i, j) = -dp_dJ * product_except<dim>(sigma, j) * product_except<dim>(sigma, i) -
                  (i == j ? 0.0 : pJ * product_except<dim>(sigma, i, j));
    return H;
  }
  Mat<dim> stress_differential(const Mat<dim>& F, StateIn s, const Mat<dim>& dF, bool project_psd = false) const {
    return firn::stress_differential(*this, F, s, dF, project_psd);
  }
};

}  // namespace firn
