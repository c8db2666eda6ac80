// Drucker-Prager sand (Klar et al. 2016): the cones matched to Mohr-Coulomb (key `cone`), the
// optional mu(I) rheology of Jop et al. 2006 and the optional volume correction of Tampubolon et
// al. 2017: see the comment on the struct.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "firn/materials/model.hpp"
#include "firn/svd_batch.hpp"

namespace firn {

/// Drucker-Prager sand (Klar et al. 2016): St-Venant-Kirchhoff elasticity in Hencky strain.
/// With F_E = U diag(sigma) V^T and eps = log(sigma):
///   psi = mu |eps|^2 + lambda/2 tr(eps)^2,  P = U diag((2 mu eps + lambda tr eps) / sigma) V^T,
///   tau = P F^T = U diag(2 mu eps + lambda tr(eps)) U^T.
/// Yield (stress form, principal Kirchhoff stresses s = 2 mu eps + lambda tr(eps) 1, tension > 0):
///   f(s) = |dev s| + alpha tr(s) - k_c <= 0,   alpha = g sin(phi),  k_c = d g c cos(phi),
/// so that the tip is always the hydrostatic stress s_i = c cot(phi) (the Mohr-Coulomb apex).
/// The cone (key `cone`) fixes g(phi), i.e. which Mohr-Coulomb states with friction angle phi and
/// cohesion c, s_max - s_min = -(s_max + s_min) sin(phi) + 2 c cos(phi), lie on the cone:
///   plane_strain, 2-D (the 2-D default): g = 1/sqrt(2). Firn's 2-D is plane strain with 2x2
///     tensors: |dev s| = |s1 - s2|/sqrt(2), tr s = s1 + s2, so f = 0 reads
///     |s1 - s2| = -(s1 + s2) sin(phi) + 2 c cos(phi): exactly Mohr-Coulomb in the plane.
///   plane_strain, 3-D: g = sqrt(2)/3, i.e. sqrt(J2) + (sin(phi)/3) I1 - c cos(phi) in the
///     usual form (|dev s| = sqrt(2 J2)): Mohr-Coulomb on the states of plane-strain flow
///     without dilatancy (the out-of-plane stress at the mean, s3 = (s1 + s2)/2; then
///     sqrt(J2) = |s1 - s2|/2, I1 = 3 (s1 + s2)/2).
///   triaxial_compression (the 3-D default; Klar et al.'s calibration):
///     g = sqrt(2/3) 2/(3 - sin(phi)), the outer cone: Mohr-Coulomb on triaxial compression
///     states s1 = s2 > s3. In 2-D this cone is a plane-strain Mohr-Coulomb criterion with
///     sin(phi_2d) = sqrt(2) alpha (27.5 deg for phi = 30), Firn's 2-D cone before `cone`.
///   triaxial_extension: g = sqrt(2/3) 2/(3 + sin(phi)): Mohr-Coulomb on triaxial extension
///     states s1 > s2 = s3 (in 2-D: sin(phi_2d) = sqrt(2) alpha as above).
///   inscribed (3-D only): g = sqrt(2/3)/sqrt(3 + sin^2(phi)), the cone inscribed in the
///     Mohr-Coulomb pyramid, tangent to its faces at the Lode angle of the face's deviatoric
///     normal, dev s along (1 + sin(phi)/3, -2 sin(phi)/3, -1 + sin(phi)/3); inside elsewhere.
/// The 3-D default is triaxial_compression: friction angles of sand are measured in triaxial
/// compression tests, it is the cone of the published MPM sand (Klar et al. 2016) and it keeps
/// the 3-D results Firn gave before the key existed.
/// In strain terms (dev s = 2 mu eps_hat, tr s = (d lambda + 2 mu) tr eps) the plastic
/// multiplier of Klar's Algorithm 2 is
///   delta_gamma = |eps_hat| + (d lambda + 2 mu) / (2 mu) alpha tr(eps) - k_c / (2 mu).
/// `plastic` holds 1 + q, q = accumulated plastic strain (the particles' common initial value
/// 1.0 then means q = 0). With hardening on, phi = h0 + (h1 q - h3) exp(-h2 q) (degrees,
/// Klar et al.: 35, 9, 0.2, 10); else phi = friction_angle (radians).
/// mu(I) rheology (Jop, Forterre & Pouliquen 2006; in MPM Dunatunga & Kamrin 2015), on when
/// `mu_s` is given: the friction rises with the inertial number I = gamma_dot_p d / sqrt(p / rho_s),
///   mu(I) = mu_s + (mu_2 - mu_s) / (1 + I0 / I),
/// and takes the place of sin(phi) in the cone above: phi(I) = asin(mu(I)) (friction_angle and
/// friction_hardening are not used; in 2-D, and in 3-D with cone = "plane_strain", the cone is
/// then exactly Jop's |tau| = mu p, with |tau| = sqrt(J2) = |dev s|/sqrt(2), p = -tr(s)/d).
/// gamma_dot_p = sqrt(2) delta_gamma / dt is the plastic shear rate of the step (delta_gamma the
/// norm of the deviatoric plastic log-strain increment, so simple shear at rate gamma_dot gives
/// gamma_dot), p the pressure of the returned state (kept by the mapping), d = grain_diameter,
/// rho_s = grain_density. The return mapping solves delta_gamma = |eps_hat| - r(mu(I(delta_gamma)))
/// (r the cone's radius in strain units at the trial trace), whose left side grows and right
/// side falls with delta_gamma, by safeguarded regula falsi to rounding. Without a step
/// (dt = 0, the two-argument project) I = 0: mu = mu_s.
/// Volume correction (Tampubolon et al. 2017, option `volume_correction`): projecting a state in
/// tension to the tip makes the expanded configuration the new rest state, so sand that was
/// pulled apart and pushed back resists the compression elastically and keeps the volume it
/// gained. The correction keeps that log volume v_c in the second state scalar (`gain`, >= 0):
/// the trial Hencky strain is eps + v_c / d 1 (the volume given back first), and after the
/// return mapping v_c += tr(eps) - tr(eps_new), eps the uncorrected trial strain: it grows at the
/// tip and goes back to 0 as soon as the corrected state is inside or on the cone, where the
/// mapping keeps the trace. Without the option v_c stays 0 and the model is Klar et al.'s.
template <int dim>
struct DruckerPrager {
  static constexpr const char* name = "drucker_prager";
  static constexpr bool allows_inversion = false;  // log(sigma): J <= 0 is a blown-up step
  static constexpr double initial_plastic = 1.0;   // 1 + q with q = 0
  double mu, lambda;
  double friction_angle;  // radians; used when !hardening
  double cohesion;        // Pa, >= 0
  double density;
  bool hardening = false;
  double h0 = 35, h1 = 9, h2 = 0.2, h3 = 10;  // degrees (Klar et al. 2016 values)
  bool volume_correction = false;              // Tampubolon et al. 2017
  // mu(I) (see above): on when mu_s is finite (the key given).
  double mu_s = std::numeric_limits<double>::infinity();
  double mu_2 = 0.64, I0 = 0.279, grain_diameter = 5.3e-4, grain_density = 2450;  // Jop et al.'s beads
  /// Which Mohr-Coulomb states the cone matches (see above). The names' indices are the key's
  /// values; 2-D allows the first three.
  enum class Cone { plane_strain, triaxial_compression, triaxial_extension, inscribed };
  Cone cone = dim == 2 ? Cone::plane_strain : Cone::triaxial_compression;

  static std::vector<Parameter> parameters() {
    return {number("density", 1000.0, positive()),
            number("youngs_modulus", 1e5, positive()),
            number("poisson_ratio", 0.3, Range{-1, 0.5, false, false}),
            number("friction_angle", 30.0, Range{0, 90, true, false}),  // degrees
            number("cohesion", 0.0, non_negative()),                     // Pa
            boolean("friction_hardening", false),
            number("h0", 35.0, Range{0, 90, true, false}),
            number("h1", 9.0, non_negative()),
            number("h2", 0.2, non_negative()),
            number("h3", 10.0, non_negative()),
            boolean("volume_correction", false),
            number("mu_s", std::numeric_limits<double>::infinity(), Range{0, 1, false, false}),
            number("mu_2", 0.64, Range{0, 1, false, false}),
            number("I0", 0.279, positive()),
            number("grain_diameter", 5.3e-4, positive()),   // m
            number("grain_density", 2450.0, positive()),    // kg/m^3
            dim == 2 ? choice("cone", {"plane_strain", "triaxial_compression", "triaxial_extension"}, 0)
                     : choice("cone", {"plane_strain", "triaxial_compression", "triaxial_extension", "inscribed"}, 1)};
  }
  static DruckerPrager from(const ParameterValues& p) {
    const Lame l = lame_parameters(p);
    DruckerPrager m{l.mu, l.lambda, p.get("friction_angle") * M_PI / 180, p.get("cohesion"), p.get("density")};
    m.hardening = p.flag("friction_hardening");
    m.h0 = p.get("h0");
    m.h1 = p.get("h1");
    m.h2 = p.get("h2");
    m.h3 = p.get("h3");
    m.volume_correction = p.flag("volume_correction");
    m.cone = Cone(p.index("cone"));
    m.mu_s = p.get("mu_s");
    m.mu_2 = p.get("mu_2");
    m.I0 = p.get("I0");
    m.grain_diameter = p.get("grain_diameter");
    m.grain_density = p.get("grain_density");
    if (dim == 2 && m.cone == Cone::inscribed) throw std::logic_error("drucker_prager: inscribed cone in 2-D");
    return m;
  }

  // State: 1 + q, and with the volume correction v_c. Written to the frames as
  // "plastic_strain" (q) and "log_volume_gain" (v_c), 0 on particles of other materials.
  int state_width() const { return volume_correction ? 2 : 1; }
  void initial_state(double* s) const {
    s[0] = initial_plastic;
    if (volume_correction) s[1] = 0.0;
  }
  std::vector<Dataset> datasets() const {
    if (volume_correction) return {{"plastic_strain", 0.0}, {"log_volume_gain", 0.0}};
    return {{"plastic_strain", 0.0}};
  }
  double dataset_value(int k, StateIn s) const { return k == 0 ? accumulated_strain(s[0]) : s[1]; }

  static double deg(double degrees) { return degrees * (3.14159265358979323846 / 180); }

  double accumulated_strain(double plastic) const { return plastic - 1; }

  /// Friction angle (radians) at accumulated plastic strain q.
  double friction(double q) const {
    if (!hardening) return friction_angle;
    return deg(h0 + (h1 * q - h3) * std::exp(-h2 * q));
  }
  /// g(phi) of the cone: alpha = g sin(phi), k_c = d g c cos(phi) (see the comment above).
  double cone_factor(double phi) const {
    const double sp = std::sin(phi);
    switch (cone) {
      case Cone::plane_strain: return dim == 2 ? std::sqrt(0.5) : std::sqrt(2.0) / 3;
      case Cone::triaxial_compression: return std::sqrt(2.0 / 3.0) * 2 / (3 - sp);
      case Cone::triaxial_extension: return std::sqrt(2.0 / 3.0) * 2 / (3 + sp);
      case Cone::inscribed: return std::sqrt(2.0 / 3.0) / std::sqrt(3 + sp * sp);
    }
    return 0;
  }
  double alpha(double phi) const { return cone_factor(phi) * std::sin(phi); }
  double cohesion_term(double phi) const {  // k_c
    return dim * cone_factor(phi) * cohesion * std::cos(phi);
  }

  bool rate_dependent() const { return std::isfinite(mu_s); }
  /// mu(I) of the rheology.
  double mu_of(double I) const { return I > 0 ? mu_s + (mu_2 - mu_s) / (1 + I0 / I) : mu_s; }
  /// The inertial number at plastic shear rate gamma_dot and pressure p (p <= 0: no contact
  /// pressure, I = inf).
  double inertial_number(double gamma_dot, double p) const {
    if (!(gamma_dot > 0)) return 0;
    return p > 0 ? gamma_dot * grain_diameter / std::sqrt(p / grain_density) : std::numeric_limits<double>::infinity();
  }

  /// Klar's delta_gamma (yield function in strain units) at Hencky strain eps, friction phi.
  double yield_strain(const Vec<dim>& eps, double phi) const {
    const double tr = eps.sum();
    const Vec<dim> dev = eps.array() - tr / dim;
    return dev.norm() + (dim * lambda + 2 * mu) / (2 * mu) * alpha(phi) * tr -
           cohesion_term(phi) / (2 * mu);
  }

  Vec<dim> principal_kirchhoff(const Vec<dim>& eps) const {
    return (2 * mu * eps).array() + lambda * eps.sum();
  }

  /// The spatial Hencky strain E = 1/2 log(F F^T) = U diag(log sigma) U^T, 3-D, for det F > 0 and
  /// log strains up to 0.31 (log_spd_moderate's series): the strain without an SVD, which is
  /// what a step of sand otherwise spends most of its time on (two per particle: the return
  /// mapping and the stress). false: take the SVD (2-D always: svd2 is closed form and cheaper).
  static bool spatial_hencky(const Mat<dim>& F, double det, Mat<dim>& E) {
    if constexpr (dim == 3) {
      return det > 0 && log_spd_moderate(symmetric_abt<3>(F, F), E, 0.5);
    } else {
      (void)F, (void)det, (void)E;
      return false;
    }
  }

  Mat<dim> kirchhoff(const Mat<dim>& F, const Mat<dim>& /*grad_v*/, StateIn /*state*/) const {
    Mat<dim> E;
    if (spatial_hencky(F, F.determinant(), E)) return hencky_kirchhoff(E);
    return principal_kirchhoff(F);
  }
  /// tau = 2 mu E + lambda tr(E) I at the spatial Hencky strain E.
  Mat<dim> hencky_kirchhoff(const Mat<dim>& E) const {
    Mat<dim> tau = (2 * mu) * E;
    tau.diagonal().array() += lambda * E.trace();
    return tau;
  }
  /// The same on the SVD of F (any strain, 2-D).
  Mat<dim> principal_kirchhoff(const Mat<dim>& F) const {
    const SVD<dim> s = svd_rotations<dim>(F);
    const Vec<dim> eps = s.sigma.array().log();
    return s.U * principal_kirchhoff(eps).asDiagonal() * s.U.transpose();
  }
  /// kirchhoff() of kSvdBatch particles at once (3-D: the strains by hencky_batch), the same per
  /// particle to round-off; the fast P2G computes a block's stresses with it before their
  /// stencil loops. (s0: the first state slot, unused: the stress is elastic in F.)
  void kirchhoff_batch(const Mat<dim>* F, const double* /*s0*/, Mat<dim>* tau) const {
    const HenckyBatch h(F);
    for (int l = 0; l < kSvdBatch; ++l) tau[l] = h.ok[l] ? hencky_kirchhoff(h.E[l]) : principal_kirchhoff(F[l]);
  }
  /// The spatial Hencky strains of kSvdBatch F (hencky_batch; ok[l] false: take the SVD).
  struct HenckyBatch {
    static_assert(dim == 3, "HenckyBatch: 3-D (2-D takes the closed-form SVD)");
    double det[kSvdBatch];
    Mat<dim> E[kSvdBatch];
    bool ok[kSvdBatch];
    explicit HenckyBatch(const Mat<dim>* F) {
      for (int l = 0; l < kSvdBatch; ++l) det[l] = F[l].determinant();
      hencky_batch(F, det, E, ok);
    }
  };

  /// The cone at friction angle phi in the return mapping's terms: alpha, k = (d lambda + 2 mu) /
  /// (2 mu) alpha (the tr-coefficient of delta_gamma) and kc = k_c / (2 mu). Kept for the last
  /// phi (and mu, lambda, cohesion, cone) asked: sand without friction hardening has one, and its sines and cosines
  /// per particle were 2 % of a step.
  struct ConeTerms {
    double phi = std::numeric_limits<double>::quiet_NaN(), mu = 0, lambda = 0, cohesion = 0;
    Cone cone = Cone::plane_strain;
    double alpha = 0, k = 0, kc = 0;
  };
  mutable ConeTerms cone_terms_;
  const ConeTerms& cone_terms(double phi) const {
    const ConeTerms& t = cone_terms_;
    if (!(phi == t.phi && mu == t.mu && lambda == t.lambda && cohesion == t.cohesion && cone == t.cone)) {
      const double a = alpha(phi);
      cone_terms_ = {phi, mu, lambda, cohesion, cone, a, (dim * lambda + 2 * mu) / (2 * mu) * a,
                     cohesion_term(phi) / (2 * mu)};
    }
    return cone_terms_;
  }

  /// The outcome of the return mapping, decided on the invariants of the corrected trial Hencky
  /// strain eps (tr = tr eps, hat = |dev eps|) and the accumulated strain q: inside the cone
  /// (unchanged), radially onto it (eps_new = eps - scale dev eps), or to the tip
  /// (eps_new = e_tip 1); dq the plastic strain increment on the cone.
  struct Return {
    enum Kind { inside, radial, tip } kind = inside;
    double scale = 0, e_tip = 0, dq = 0;
    double radius = 0;  // |dev eps_new| on the cone (inside: the cone's radius at tr; tip: 0)
    double tr_tip = std::numeric_limits<double>::infinity();  // the tip's trace d e_tip (none: inf)
  };
  Return return_mapping(double tr, double hat, double q, double dt) const {
    const double phi = rate_dependent() ? std::asin(mu_s) : friction(q);
    const ConeTerms& c = cone_terms(phi);
    const double alpha = c.alpha, k = c.k, kc = c.kc;
    Return r;
    if (alpha > 0) r.tr_tip = kc / k;
    if (alpha > 0 && k * tr > kc) {  // beyond the tip (tr > 0 without cohesion)
      // Tip: hydrostatic strain e with (d lambda + 2 mu) e = c cot(phi), i.e. d k e = kc.
      r.kind = Return::tip;
      r.e_tip = kc / (dim * k);  // (dq: |eps - e_tip 1|, the caller's)
      return r;
    }
    const double dgamma = hat + k * tr - kc;
    r.radius = hat - dgamma;
    if (dgamma <= 0) return r;  // inside the cone: elastic
    const double dg = rate_dependent() ? rate_dependent_increment(hat, tr, dgamma, dt) : dgamma;
    r.kind = Return::radial;
    r.scale = dg / hat;
    r.dq = dg;
    r.radius = hat - dg;
    return r;
  }

  /// Return mapping in log-strain space (Klar et al. 2016, Alg. 2; non-associative: the
  /// volume is kept in shear). tr(eps) beyond the (shifted) tip -> the tip, stress
  /// s_i = c cot(phi) (stress-free without cohesion); else outside the cone -> radially onto it
  /// in the deviatoric plane; inside -> F unchanged (unless a volume correction is given back).
  /// q += |plastic strain increment|. `gain` = v_c of the volume correction (see above; left
  /// untouched without the option).
  /// `dt` is the step (for mu(I)'s shear rate; 0: quasi-static).
  /// 3-D, moderate strains: on the spatial strain E (spatial_hencky), no SVD. The new strain is
  /// an isotropic function of the old, so F_new = exp(E_new - E) F: e^(v_c/d) F inside,
  /// e^(v_c/d) exp(-scale dev E) F on the cone, e^(e_tip) R (R the polar rotation of F) at the
  /// tip. Otherwise, and in 2-D: on the principal strains of the SVD.
  void project(Mat<dim>& F, double& plastic, double& gain, double dt = 0) const {
    if constexpr (dim == 3)
      if (project_spatial(F, plastic, gain, dt)) return;
    project_principal(F, plastic, gain, dt);
  }

  // (Out of line, as project_on_strain below: inlined into a caller that knows the model's
  // constants, the series and products got other multiply-adds fused than elsewhere.)
  [[gnu::noinline]] bool project_spatial(Mat<dim>& F, double& plastic, double& gain, double dt) const {
    const double det = F.determinant();
    Mat<dim> E;
    return spatial_hencky(F, det, E) && project_on_strain(F, det, E, plastic, gain, dt);
  }

  /// project() of kSvdBatch trial F at once (3-D), the same per particle to round-off; s[l]
  /// points to F[l]'s state (its v_c in s[l][1] when the volume correction is on). The fast G2P
  /// defers its sand particles to it, a batch at a time, and checks their health on the trial F
  /// (finite, J > 0: the mapping keeps both). project_on_strain's steps, on the lanes where they
  /// are chains of dependent operations (alone, each particle waited on its own: the strains by
  /// hencky_batch, the traces and the deviators' norms, the exponentials of the returns to the
  /// cone by exp_symmetric_small_batch), lane by lane where they branch (return_mapping,
  /// apply_return). Each lane does the scalar steps of its own particle, so no lane depends on
  /// the others (nor on how a rank's particles are batched).
  void project_batch(Mat<dim>* F, double* const* s, double dt) const {
    static_assert(dim == 3, "project_batch: 3-D");
    const HenckyBatch h(F);
    alignas(64) double entries[3][3][kSvdBatch], traces[kSvdBatch], corrections[kSvdBatch];
    for (int l = 0; l < kSvdBatch; ++l) {
      for (int j = 0; j < 3; ++j)
        for (int i = 0; i < 3; ++i) entries[j][i][l] = h.ok[l] ? h.E[l](i, j) : 0.0;
      traces[l] = h.ok[l] ? h.E[l].trace() : 0.0;  // (Eigen's order of the sum, as project_on_strain)
      corrections[l] = volume_correction && h.ok[l] ? s[l][1] : 0.0;
    }
    LaneDoubles E[3][3], tr_trial, vc;  // E[j][i]: entry (i, j)
    std::memcpy(E, entries, sizeof E);
    std::memcpy(&tr_trial, traces, sizeof tr_trial);
    std::memcpy(&vc, corrections, sizeof vc);
    const LaneDoubles third = tr_trial / dim;
    LaneDoubles dev[3][3], hat2 = lanes_of(0.0);
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i < 3; ++i) {
        dev[j][i] = i == j ? E[i][i] - third : E[j][i];
        hat2 += dev[j][i] * dev[j][i];
      }
    const LaneDoubles hat = lane_sqrt(hat2);
    Return r[kSvdBatch];
    alignas(64) double scales[kSvdBatch];
    for (int l = 0; l < kSvdBatch; ++l) {
      if (h.ok[l]) r[l] = return_mapping(tr_trial[l] + vc[l], hat[l], accumulated_strain(s[l][0]), dt);
      scales[l] = h.ok[l] && r[l].kind == Return::radial ? r[l].scale : 0.0;
    }
    LaneDoubles scale;
    std::memcpy(&scale, scales, sizeof scale);
    const LaneDoubles m = -scale;  // exp(-scale dev): the identity where scale = 0
    const Sym3Lanes A{m * dev[0][0], m * dev[1][1], m * dev[2][2], m * dev[1][0], m * dev[2][0], m * dev[2][1]};
    Mat<dim> X[kSvdBatch];
    bool exp_ok[kSvdBatch];
    exp_symmetric_small_batch(A, X, exp_ok);
    for (int l = 0; l < kSvdBatch; ++l) {
      double no_gain = 0;
      double& gain = volume_correction ? s[l][1] : no_gain;
      if (h.ok[l] && (r[l].kind != Return::radial || exp_ok[l]))
        apply_return(F[l], h.det[l], h.E[l], r[l], X[l], vc[l], tr_trial[l], s[l][0], gain);
      else
        project_principal(F[l], s[l][0], gain, dt);
    }
  }

  /// project_spatial() once the strain E = spatial_hencky(F) is known (det = det F); false
  /// (nothing changed) where the exponential's series declines: take project_principal().
  /// Out of line, as project_spatial() (its only caller). project_batch() does these steps on
  /// its lanes and shares apply_return(), the part that changes F.
  [[gnu::noinline]] bool project_on_strain(Mat<dim>& F, double det, Mat<dim> E, double& plastic, double& gain, double dt) const {
    const double vc = volume_correction ? gain : 0.0;
    const double tr_trial = E.trace(), tr = tr_trial + vc;  // the corrected trial strain's trace
    Mat<dim> dev = E;
    dev.diagonal().array() -= tr_trial / dim;
    // |dev| from E's entries in registers: dev.norm() read dev back from the stack as packed
    // loads just after its diagonal was stored, and stalled there (a third of this function).
    double hat2 = 0;
    for (int j = 0; j < dim; ++j)
      for (int i = 0; i < dim; ++i) {
        const double d = i == j ? E(i, i) - tr_trial / dim : E(i, j);
        hat2 += d * d;
      }
    const Return r = return_mapping(tr, std::sqrt(hat2), accumulated_strain(plastic), dt);
    Mat<dim> X;
    if (r.kind == Return::radial && !exp_symmetric_small(-r.scale * dev, X)) return false;
    apply_return(F, det, E, r, X, vc, tr_trial, plastic, gain);
    return true;
  }

  /// F <- the mapped F, given the decision r on the strain E of F (det = det F), X = exp(-scale
  /// dev E) when r is radial, v_c and tr E: e^(v_c/d) F inside, e^(v_c/d) X F on the cone,
  /// e^(e_tip) R at the tip; q and v_c updated. Out of line: one copy for project_on_strain and
  /// project_batch.
  [[gnu::noinline]] void apply_return(Mat<dim>& F, double det, Mat<dim> E, const Return& r, const Mat<dim>& X, double vc,
                                      double tr_trial, double& plastic, double& gain) const {
    Mat<dim> Fn;
    switch (r.kind) {
      case Return::inside:
        if (vc == 0) return;
        Fn = std::exp(vc / dim) * F;  // only the volume given back
        break;
      case Return::radial:
        Fn = X * F;
        if (vc != 0) Fn *= std::exp(vc / dim);  // (without a volume to give back: no exp call)
        break;
      case Return::tip:
        Fn = std::exp(r.e_tip) * polar_rotation<dim>(F, det);
        E.diagonal().array() += vc / dim - r.e_tip;  // eps - e_tip 1
        break;
    }
    F = Fn;
    plastic += r.kind == Return::tip ? E.norm() : r.dq;
    finish_gain(gain, r, tr_trial, vc);
  }

  void project_principal(Mat<dim>& F, double& plastic, double& gain, double dt) const {
    SVD<dim> s = svd_rotations<dim>(F);
    if (!(s.sigma(dim - 1) > 0)) return;  // inverted / degenerate: let the caller flag it
    const Vec<dim> eps_trial = s.sigma.array().log();
    const double vc = volume_correction ? gain : 0.0;
    const Vec<dim> eps = eps_trial.array() + vc / dim;  // corrected trial strain
    const double tr = eps.sum();
    const Vec<dim> eps_hat = eps.array() - tr / dim;
    const Return r = return_mapping(tr, eps_hat.norm(), accumulated_strain(plastic), dt);
    Vec<dim> eps_new = eps;  // inside: only the volume given back
    if (r.kind == Return::inside && vc == 0) return;
    if (r.kind == Return::radial) eps_new = eps - r.scale * eps_hat;
    if (r.kind == Return::tip) eps_new.setConstant(r.e_tip);
    s.sigma = eps_new.array().exp();
    F = s.U * s.sigma.asDiagonal() * s.V.transpose();
    plastic += r.kind == Return::tip ? (eps - eps_new).norm() : r.dq;
    finish_gain(gain, r, eps_trial.sum(), vc);
  }

  /// v_c += tr(eps_trial) - tr(eps_new): at the tip the volume beyond it is stored; inside or on
  /// the cone the trace of the corrected strain is kept, so v_c is all given back (exactly 0).
  void finish_gain(double& gain, const Return& r, double tr_trial, double vc) const {
    if (volume_correction) gain = r.kind == Return::tip ? std::max(0.0, vc + tr_trial - dim * r.e_tip) : 0.0;
  }
  /// mu(I)'s plastic increment: the root x in (0, dgamma0] of
  ///   x - |eps_hat| + r(x) = 0,  r(x) = k(phi(x)) (-tr) + kc(phi(x)),  phi(x) = asin(mu(I(x))),
  /// I(x) at gamma_dot = sqrt(2) x / dt and the pressure p = -(d lambda + 2 mu) tr / d. At
  /// x = 0 the function is -dgamma0 < 0 (dgamma0 = |eps_hat| - r(mu_s), the quasi-static
  /// increment), at dgamma0 it is r(mu(I)) - r(mu_s) >= 0 (r grows with mu for every cone, as
  /// long as the pressure term outweighs the cohesion's; if not, the quasi-static increment is
  /// kept): a bracket, narrowed by regula falsi (Illinois) to rounding. Friction rising with the
  /// rate makes the increment smaller than the quasi-static one.
  double rate_dependent_increment(double hat, double tr, double dgamma0, double dt) const {
    if (!(dt > 0)) return dgamma0;
    const double p = -(dim * lambda + 2 * mu) * tr / dim;
    auto f = [&](double x) {
      const double ph = std::asin(std::min(mu_of(inertial_number(std::sqrt(2.0) * x / dt, p)), 1.0));
      const double k = (dim * lambda + 2 * mu) / (2 * mu) * alpha(ph);
      return x - hat + k * (-tr) + cohesion_term(ph) / (2 * mu);
    };
    double a = 0, b = dgamma0, fa = -dgamma0, fb = f(b);
    if (!(fb > 0)) return b;
    const double tol = 4 * std::numeric_limits<double>::epsilon() * hat;
    int side = 0;
    for (int it = 0; it < 200 && b - a > tol; ++it) {
      double c = (a * fb - b * fa) / (fb - fa);
      if (!(c > a && c < b)) c = 0.5 * (a + b);  // rounding put it on an end: bisect
      const double fc = f(c);
      if (std::abs(fc) <= tol) return c;
      if (fc < 0) {
        a = c, fa = fc;
        if (side == -1) fb /= 2;
        side = -1;
      } else {
        b = c, fb = fc;
        if (side == 1) fa /= 2;
        side = 1;
      }
    }
    return 0.5 * (a + b);
  }

  /// The state as stored: v_c in slot 1 when the option is on and the span has it (a one-slot
  /// span, as tests pass, projects as if v_c = 0 and discards the new v_c). `dt`: the step.
  void project(Mat<dim>& F, StateOut s, double dt = 0) const {
    if (volume_correction && s.size() > 1) return project(F, s[0], s[1], dt);
    double gain = 0;
    project(F, s[0], gain, dt);
  }

  double energy(const Mat<dim>& F, StateIn /*state*/) const {
    const Vec<dim> eps = svd_rotations<dim>(F).sigma.array().log();
    const double tr = eps.sum();
    return mu * eps.squaredNorm() + 0.5 * lambda * tr * tr;
  }
  double wave_speed() const { return std::sqrt((lambda + 2 * mu) / density); }

  /// The elastic (Hencky) tangent at fixed plastic state: p_i = (2 mu eps_i + lambda tr eps) / sigma_i.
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

  // --- The plastic flow inside an implicit step (model.hpp, FrozenFlow) ------------------------
  // Solved with the elastic law and projected afterwards, sand flows in one step only as far as
  // its elastic strain lets it: at 10x the explicit dt a column collapse crept (runout -62 %).
  // The implicit solve minimises instead, per particle, with eps = log(sigma) + v_c / d 1,
  //   W(eps) = kappa H_c(tr eps) + mu h_r(|dev eps|),  kappa = lambda/2 + mu/d,
  //   h_r(x) = x^2 (x <= r), 2 r x - r^2 (x > r);  H_c(t) = t^2 (t <= c), 2 c t - c^2 (t > c),
  // c the tip's trace (the stress there is the tip's, s_tip = (d lambda + 2 mu) c / d) and r the
  // cone's radius in strain units, frozen at the return mapping of a trial F (0 at the tip).
  // Within both W = psi (the elastic law); beyond r W's gradient is the stress of the radially
  // returned state, 2 mu r n + (lambda + 2 mu/d) tr 1 (n = dev eps / |dev eps|), beyond c the
  // tip's; W is convex in eps. At the frozen F the stress is the return-mapped one (mu(I)'s
  // rate-dependent radius included); the radius lags the pressure by one solve, so the solve
  // freezes again at its solution (src/implicit.cpp). The trace and v_c are as in project().
  static constexpr int flow_width = 3;  // r, c, v_c
  void freeze_flow(const Mat<dim>& F, StateIn s, double dt, double* frozen) const {
    const Vec<dim> sigma = svd_rotations<dim>(F).sigma;
    const double vc = volume_correction && s.size() > 1 ? s[1] : 0.0;
    frozen[0] = frozen[1] = std::numeric_limits<double>::infinity();  // inverted: the elastic law
    frozen[2] = vc;
    if (!(sigma(dim - 1) > 0)) return;
    const Vec<dim> eps = sigma.array().log() + vc / dim;
    const double tr = eps.sum();
    const Return r = return_mapping(tr, (eps.array() - tr / dim).matrix().norm(), accumulated_strain(s[0]), dt);
    frozen[0] = r.radius;
    frozen[1] = r.tr_tip;
  }
  Vec<dim> flow_strain(const Vec<dim>& sigma, StateIn f) const { return sigma.array().log() + f[2] / dim; }
  /// dW/deps at the corrected strain eps.
  Vec<dim> flow_kirchhoff(const Vec<dim>& eps, StateIn f) const {
    const double tr = eps.sum(), r = f[0], c = f[1];
    const Vec<dim> dev = eps.array() - tr / dim;
    const double hat = dev.norm();
    return (hat > r ? 2 * mu * r / hat : 2 * mu) * dev + Vec<dim>::Constant((lambda + 2 * mu / dim) * std::min(tr, c));
  }
  double flow_energy(const Mat<dim>& F, StateIn f) const {
    const Vec<dim> eps = flow_strain(svd_rotations<dim>(F).sigma, f);
    const double tr = eps.sum(), r = f[0], c = f[1];
    const double hat = (eps.array() - tr / dim).matrix().norm();
    return (0.5 * lambda + mu / dim) * (tr > c ? (2 * tr - c) * c : tr * tr) +
           mu * (hat > r ? (2 * hat - r) * r : hat * hat);
  }
  Vec<dim> flow_principal_piola(const Vec<dim>& sigma, StateIn f) const {
    return flow_kirchhoff(flow_strain(sigma, f), f).cwiseQuotient(sigma);
  }
  /// dp_i/dsigma_j = D_ij / (sigma_i sigma_j) - delta_ij t_i / sigma_i^2 with D = d^2 W / deps^2
  /// = (lambda + 2 mu/d) [tr <= c] 1 1^T + 2 mu (I - 1 1^T/d) within r, with 2 mu r/|dev|
  /// (I - 1 1^T/d - n n^T) in place of the second term beyond it.
  Mat<dim> flow_principal_piola_derivative(const Vec<dim>& sigma, StateIn f) const {
    const Vec<dim> eps = flow_strain(sigma, f), t = flow_kirchhoff(eps, f), inv = sigma.cwiseInverse();
    const double tr = eps.sum(), r = f[0], c = f[1];
    const Vec<dim> dev = eps.array() - tr / dim;
    const double hat = dev.norm();
    Mat<dim> D = Mat<dim>::Identity() - Mat<dim>::Constant(1.0 / dim);
    if (hat > r) {
      const Vec<dim> n = dev / hat;
      D = (2 * mu * r / hat) * (D - n * n.transpose());
    } else {
      D *= 2 * mu;
    }
    if (tr <= c) D.array() += lambda + 2 * mu / dim;
    Mat<dim> H = D.cwiseProduct(inv * inv.transpose());
    H.diagonal() -= t.cwiseProduct(inv.cwiseAbs2());
    return H;
  }
};

}  // namespace firn
