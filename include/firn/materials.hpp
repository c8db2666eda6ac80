// Constitutive models: pure functions of the deformation gradient (and, for viscosity, the
// velocity gradient). No particles, no grid, no MPI.
//
// Every model offers the same small interface, so the transfer kernels are written once and
// instantiated per model (no virtual call per particle):
//   Mat kirchhoff(F, grad_v, plastic)   Kirchhoff stress tau = P F^T = J sigma
//   void project(F, plastic)            return mapping after the F update (identity if elastic)
//   double energy(F, plastic)           strain energy density per unit reference volume
//   double wave_speed()                 elastic wave speed for the CFL condition
// Plastic models (snow, sand) keep their scalar state in `plastic` and the elastic part of F
// in F: they plug into the same two calls, without changes to the transfer code.
#pragma once

#include <cmath>
#include <variant>
#include <vector>

#include "firn/math.hpp"
#include "firn/scene.hpp"

namespace firn {

struct Lame {
  double mu, lambda;
};

inline Lame lame_parameters(double youngs_modulus, double poisson_ratio) {
  const double E = youngs_modulus, nu = poisson_ratio;
  return {E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))};
}

/// Neo-Hookean: psi = mu/2 (tr(F^T F) - d) - mu ln J + lambda/2 (ln J)^2,
/// P = mu (F - F^-T) + lambda ln J F^-T, so tau = mu (F F^T - I) + lambda ln J I.
template <int dim>
struct NeoHookean {
  static constexpr bool allows_inversion = false;  // ln J: J <= 0 is a blown-up step
  double mu, lambda, density;

  Mat<dim> kirchhoff(const Mat<dim>& F, const Mat<dim>& /*grad_v*/, double /*plastic*/) const {
    const double J = F.determinant();
    Mat<dim> tau = mu * (F * F.transpose());
    tau.diagonal().array() += lambda * std::log(J) - mu;
    return tau;
  }
  void project(Mat<dim>& /*F*/, double& /*plastic*/) const {}
  double energy(const Mat<dim>& F, double /*plastic*/) const {
    const double logJ = std::log(F.determinant());
    return 0.5 * mu * ((F.transpose() * F).trace() - dim) - mu * logJ + 0.5 * lambda * logJ * logJ;
  }
  double wave_speed() const { return std::sqrt((lambda + 2 * mu) / density); }
};

/// Fixed-corotated (Stomakhin et al. 2012): psi = mu |F - R|^2 + lambda/2 (J - 1)^2,
/// P = 2 mu (F - R) + lambda (J - 1) J F^-T, so tau = 2 mu (F - R) F^T + lambda (J - 1) J I.
template <int dim>
struct FixedCorotated {
  static constexpr bool allows_inversion = true;  // defined and restoring for J <= 0
  double mu, lambda, density;

  Mat<dim> kirchhoff(const Mat<dim>& F, const Mat<dim>& /*grad_v*/, double /*plastic*/) const {
    const Mat<dim> R = polar_rotation<dim>(F);
    const double J = F.determinant();
    Mat<dim> tau = 2 * mu * (F - R) * F.transpose();
    tau.diagonal().array() += lambda * (J - 1) * J;
    return tau;
  }
  void project(Mat<dim>& /*F*/, double& /*plastic*/) const {}
  double energy(const Mat<dim>& F, double /*plastic*/) const {
    const double J = F.determinant();
    return mu * (F - polar_rotation<dim>(F)).squaredNorm() + 0.5 * lambda * (J - 1) * (J - 1);
  }
  double wave_speed() const { return std::sqrt((lambda + 2 * mu) / density); }
};

/// Weakly compressible fluid, Tait equation of state p = (K/gamma)(J^-gamma - 1), so that K is
/// the bulk modulus at rest (dp/d(-ln J) = K at J = 1), with optional Newtonian viscosity.
/// Only the volume ratio matters: project() resets F to J^(1/d) I, so no shear stress builds up.
template <int dim>
struct Fluid {
  static constexpr bool allows_inversion = false;
  double bulk_modulus, gamma, viscosity, density;

  double pressure(double J) const { return bulk_modulus / gamma * (std::pow(J, -gamma) - 1); }

  Mat<dim> kirchhoff(const Mat<dim>& F, const Mat<dim>& grad_v, double /*plastic*/) const {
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
  void project(Mat<dim>& F, double& /*plastic*/) const {
    const double J = F.determinant();
    F = std::pow(J, 1.0 / dim) * Mat<dim>::Identity();
  }
  /// psi(J) = -int_1^J p dJ', so that P = dpsi/dF = -p J F^-T.
  double energy(const Mat<dim>& F, double /*plastic*/) const {
    const double J = F.determinant();
    if (std::abs(gamma - 1) < 1e-8) return bulk_modulus * ((J - 1) - std::log(J));  // the gamma -> 1 limit
    return bulk_modulus / gamma * ((std::pow(J, 1 - gamma) - 1) / (gamma - 1) + (J - 1));
  }
  double wave_speed() const { return std::sqrt(bulk_modulus / density); }
};

/// First Piola-Kirchhoff stress from any model's Kirchhoff stress: P = tau F^-T.
template <class Model, int dim>
Mat<dim> first_piola(const Model& m, const Mat<dim>& F, double plastic = 0) {
  return m.kirchhoff(F, Mat<dim>::Zero(), plastic) * F.inverse().transpose();
}

template <int dim>
using Material = std::variant<NeoHookean<dim>, FixedCorotated<dim>, Fluid<dim>>;

/// Build the model a scene material describes.
template <int dim>
Material<dim> make_material(const MaterialSpec& spec) {
  const Lame l = lame_parameters(spec.youngs_modulus, spec.poisson_ratio);
  switch (spec.model) {
    case MaterialModel::neo_hookean:
      return NeoHookean<dim>{l.mu, l.lambda, spec.density};
    case MaterialModel::fixed_corotated:
      return FixedCorotated<dim>{l.mu, l.lambda, spec.density};
    case MaterialModel::fluid:
      break;
  }
  return Fluid<dim>{spec.bulk_modulus, spec.gamma, spec.viscosity, spec.density};
}

template <int dim>
double wave_speed(const Material<dim>& m) {
  return std::visit([](const auto& model) { return model.wave_speed(); }, m);
}

}  // namespace firn
