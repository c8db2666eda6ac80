// Snow (Stomakhin et al. 2013): fixed-corotated elasticity on the elastic part F_E of
// F = F_E F_P, with Lame parameters hardened by h = min(exp(xi (1 - J_P)), max_hardening):
//   psi = mu0 h |F_E - R_E|^2 + lambda0 h / 2 (J_E - 1)^2,
//   tau = 2 mu0 h (F_E - R_E) F_E^T + lambda0 h (J_E - 1) J_E I.
// F holds F_E and the one state slot holds J_P = det F_P (1 at creation). project() clamps the
// singular values of the trial F_E to [1 - theta_c, 1 + theta_s] and moves the rest into F_P,
// keeping the total volume J = J_E J_P.
// max_hardening caps the factor h so that extreme compaction (J_P -> 0) cannot blow up the
// stiffness (and the CFL time step with it); the default +inf is the uncapped paper model.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "firn/materials/model.hpp"
#include "firn/svd_batch.hpp"

namespace firn {

template <int dim>
struct Snow {
  static constexpr const char* name = "snow";
  // After project() every singular value of F_E is >= 1 - theta_c > 0, so F_E never inverts;
  // an inverted trial F_E (a blown-up step) is left unprojected so that the transfer's
  // J <= 0 check reports it instead of turning J_P negative.
  static constexpr bool allows_inversion = false;
  static constexpr double initial_plastic = 1.0;  // J_P at creation
  double mu0, lambda0;       // Lame parameters of the unhardened snow (from E0, nu)
  double theta_c, theta_s;   // critical compression and stretch
  double xi;                 // hardening coefficient
  double density;
  double max_hardening = std::numeric_limits<double>::infinity();  // cap on exp(xi (1 - J_P))

  /// The paper's defaults (E0 = 1.4e5 Pa, nu = 0.2, rho = 400 kg/m^3, theta_c = 2.5e-2,
  /// theta_s = 7.5e-3, xi = 10).
  static std::vector<Parameter> parameters() {
    return {number("density", 400.0, positive()),
            number("youngs_modulus", 1.4e5, positive()),
            number("poisson_ratio", 0.2, Range{-1, 0.5, false, false}),
            number("critical_compression", 2.5e-2, Range{0, 1, false, false}),
            number("critical_stretch", 7.5e-3, non_negative()),
            number("hardening", 10.0, non_negative()),
            number("max_hardening", std::numeric_limits<double>::infinity(), Range{1, Range::inf})};
  }
  static Snow from(const ParameterValues& p) {
    return from_youngs(p.get("youngs_modulus"), p.get("poisson_ratio"), p.get("critical_compression"),
                       p.get("critical_stretch"), p.get("hardening"), p.get("density"), p.get("max_hardening"));
  }
  static Snow from_youngs(double youngs_modulus, double poisson_ratio, double critical_compression,
                          double critical_stretch, double hardening, double density,
                          double max_hardening = std::numeric_limits<double>::infinity()) {
    const Lame l = lame_parameters(youngs_modulus, poisson_ratio);
    return Snow{l.mu, l.lambda, critical_compression, critical_stretch, hardening, density,
                max_hardening};
  }

  // State: J_P; written to the frames as "Jp" (1 on particles of other materials).
  int state_width() const { return 1; }
  void initial_state(double* s) const { s[0] = initial_plastic; }
  std::vector<Dataset> datasets() const { return {{"Jp", 1.0}}; }
  double dataset_value(int /*k*/, StateIn s) const { return s[0]; }

  /// h = min(exp(xi (1 - J_P)), max_hardening); J_P = 1 (snow that never yielded) gives exactly
  /// 1 without calling exp (exp(0) = 1 and max_hardening >= 1: the same value, bit for bit).
  double hardening_factor(double J_P) const {
    if (J_P == 1) return 1;
    return std::min(std::exp(xi * (1 - J_P)), max_hardening);
  }

  Mat<dim> kirchhoff(const Mat<dim>& F, const Mat<dim>& /*grad_v*/, StateIn s) const {
    const double J = F.determinant();
    return stress_from(F, polar_rotation<dim>(F, J), J, s[0]);
  }

  /// kirchhoff() of kSvdBatch particles at once (3-D: the polar rotations by polar_batch), the
  /// same per particle; J_P[l] the state of F[l]. The fast P2G computes a block's stresses with
  /// it before their stencil loops.
  void kirchhoff_batch(const Mat<dim>* F, const double* J_P, Mat<dim>* tau) const {
    static_assert(dim == 3, "kirchhoff_batch: 3-D (the 2-D polar rotation is closed form)");
    double J[kSvdBatch];
    Mat<dim> R[kSvdBatch];
    for (int l = 0; l < kSvdBatch; ++l) J[l] = F[l].determinant();
    polar_batch(F, J, R);
    for (int l = 0; l < kSvdBatch; ++l) tau[l] = stress_from(F[l], R[l], J[l], J_P[l]);
  }
  /// tau from F, its polar rotation R and J = det F, at J_P.
  Mat<dim> stress_from(const Mat<dim>& F, const Mat<dim>& R, double J, double J_P) const {
    const double h = hardening_factor(J_P);
    Mat<dim> tau = (2 * mu0 * h) * symmetric_abt<dim>(F - R, F);  // (F - R) F^T = R (S - I) S R^T
    tau.diagonal().array() += lambda0 * h * (J - 1) * J;
    return tau;
  }

  /// Return mapping: F = trial F_E on entry, the clamped F_E on exit; J_P *= J_E,trial / J_E,new.
  /// A trial F_E already inside the bounds is left bitwise unchanged (and so is J_P).
  /// The SVD is computed only when a singular value may be outside the bounds: the test
  /// within_bounds() on F^T F costs a few dozen flops and is exact up to round-off, so
  /// most particle-steps (elastic snow) skip the SVD.
  void project(Mat<dim>& F, StateOut s) const {
    if (within_bounds(F)) return;
    clamp(F, s[0]);
  }
  /// True when every singular value of F is inside the bounds: project() leaves F as it is.
  bool within_bounds(const Mat<dim>& F) const { return singular_values_within<dim>(F, 1 - theta_c, 1 + theta_s); }
  /// within_bounds() of kSvdBatch trial F_E at once, from their Gram matrices (3-D; the fast
  /// G2P's test, before project_batch).
  void within_bounds_batch(const GramBatch& g, bool* inside) const {
    singular_values_within_batch(g, 1 - theta_c, 1 + theta_s, inside);
  }

  /// The clamp itself, out of line: the cold path of project().
  [[gnu::noinline]] void clamp(Mat<dim>& F, double& J_P) const { clamp_with(svd_rotations<dim>(F), F, J_P); }

  /// clamp() of kSvdBatch trial F_E at once (3-D: clamp_singular_values_batch, SIMD lanes), the
  /// same per matrix to round-off; J_P[l] the state of F[l]. The fast G2P defers the particles
  /// that fail within_bounds_batch() to it. It may check
  /// their health (finite, J > 0) on the trial F: the clamp keeps both (an inverted trial is left
  /// as it is).
  void project_batch(Mat<dim>* F, double* const* J_P, double /*dt*/ = 0) const {
    static_assert(dim == 3, "project_batch: 3-D (the 2-D SVD is closed form)");
    double ratio[kSvdBatch];
    bool changed[kSvdBatch], scalar[kSvdBatch];
    clamp_singular_values_batch(F, 1 - theta_c, 1 + theta_s, ratio, changed, scalar);
    for (int l = 0; l < kSvdBatch; ++l) {
      if (scalar[l]) clamp(F[l], *J_P[l]);  // entries the batch does not take (see JacobiBatch)
      if (changed[l]) *J_P[l] *= ratio[l];
    }
  }

  /// The clamp on the SVD s of F.
  void clamp_with(SVD<dim> s, Mat<dim>& F, double& J_P) const {
    if (!(s.sigma(dim - 1) > 0)) return;  // inverted / degenerate trial: let the caller flag it
    const double lo = 1 - theta_c, hi = 1 + theta_s;
    bool inside = true;
    for (int i = 0; i < dim; ++i) inside = inside && s.sigma(i) >= lo && s.sigma(i) <= hi;
    if (inside) return;
    double ratio = 1;  // det(F_E,trial) / det(F_E,new), as a product of per-axis ratios
    for (int i = 0; i < dim; ++i) {
      const double c = std::clamp(s.sigma(i), lo, hi);
      ratio *= s.sigma(i) / c;
      s.sigma(i) = c;
    }
    F = s.U * s.sigma.asDiagonal() * s.V.transpose();
    J_P *= ratio;
  }

  double energy(const Mat<dim>& F, StateIn s) const {
    const double h = hardening_factor(s[0]);
    const double J = F.determinant();
    return h * (mu0 * (F - polar_rotation<dim>(F)).squaredNorm() + 0.5 * lambda0 * (J - 1) * (J - 1));
  }

  /// P-wave speed sqrt(h (lambda0 + 2 mu0) / rho) at h = max_hardening if the cap is finite.
  /// Uncapped, J_P (and with it h) has no bound, so no finite speed is safe for every state:
  /// the unhardened speed (h = 1, i.e. a factor 1) is returned, and the scene should then set a
  /// cap or a CFL number with margin for the compaction it expects (h = exp(xi (1 - J_P))).
  double wave_speed() const {
    const double h = std::isfinite(max_hardening) ? std::max(max_hardening, 1.0) : 1.0;
    return std::sqrt(h * (lambda0 + 2 * mu0) / density);
  }

  /// The hardened fixed-corotated law at fixed J_P (the elastic tangent; the return mapping
  /// runs after a solve, as in Stomakhin et al. 2013):
  /// p_i = h (2 mu0 (sigma_i - 1) + lambda0 (J - 1) J / sigma_i).
  Vec<dim> principal_piola(const Vec<dim>& sigma, StateIn s) const {
    const double h = hardening_factor(s[0]), J = sigma.prod();
    Vec<dim> p;
    for (int i = 0; i < dim; ++i) p(i) = h * (2 * mu0 * (sigma(i) - 1) + lambda0 * (J - 1) * product_except<dim>(sigma, i));
    return p;
  }
  Mat<dim> principal_piola_derivative(const Vec<dim>& sigma, StateIn s) const {
    const double h = hardening_factor(s[0]), J = sigma.prod();
    Mat<dim> H;
    for (int i = 0; i < dim; ++i)
      for (int j = 0; j < dim; ++j)
        H(i, j) = h * (i == j ? 2 * mu0 + lambda0 * std::pow(product_except<dim>(sigma, i), 2)
                              : lambda0 * (product_except<dim>(sigma, i) * product_except<dim>(sigma, j) +
                                           (J - 1) * product_except<dim>(sigma, i, j)));
    return H;
  }
  Mat<dim> stress_differential(const Mat<dim>& F, StateIn s, const Mat<dim>& dF, bool project_psd = false) const {
    return firn::stress_differential(*this, F, s, dF, project_psd);
  }
};

}  // namespace firn
