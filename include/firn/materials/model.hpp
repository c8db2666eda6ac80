// What a material model is (see docs/ARCHITECTURE.md, "Adding a material model").
//
// A model is a plain struct template `template <int dim> struct M` in its own header under
// include/firn/materials/, listed once in registry.hpp. It declares, next to its physics:
//
//   static constexpr const char* name;              its scene name ([materials.X] model = name)
//   static std::vector<Parameter> parameters();    its keys, defaults and allowed ranges or, for
//                                                  a string choice, values (the scene reader
//                                                  reads and checks them with the list of the
//                                                  scene's dim; the same keys in 2-D and 3-D;
//                                                  `density` is required of every model)
//   static M from(const ParameterValues&);         the model built from those values
//   static constexpr bool allows_inversion;        may J = det F be <= 0 (else a blown-up step)
//   double density;                                kg/m^3 (mass of the seeded particles)
//   Mat kirchhoff(F, grad_v, StateIn) const;       Kirchhoff stress tau = P F^T = J sigma
//   double energy(F, StateIn) const;               strain energy density per reference volume
//   double wave_speed() const;                     elastic wave speed, for the CFL condition
//   Vec principal_piola(sigma, StateIn) const;     P in principal form: P = U diag(p) V^T for
//   Mat principal_piola_derivative(sigma, StateIn) F = U diag(sigma) V^T, and dp_i/dsigma_j;
//                                                  stress_differential() below builds dP from them
// only if it changes F after the update (plasticity, the fluid's volumetric reset):
//   void project(Mat& F, StateOut) const;          return mapping after the F update, or
//   void project(Mat& F, StateOut, double dt) const;  the same for a rate-dependent mapping
//                                                  (dt: the step's length; mu(I) sand)
// optionally, with project(), its 3-D batch (snow's clamp, sand's return mapping):
//   void project_batch(Mat* F, double* const* s, double dt) const;  project() of kSvdBatch F at
//                                                  once (s[l]: the state of F[l]), the particles'
//                                                  health checked on the trial F (see Snow)
//   void within_bounds_batch(const GramBatch&, bool* inside) const;  optional with it: inside[l]:
//                                                  project() would leave F[l] as it is (decided
//                                                  on C = F^T F), so only the others are batched
//   void kirchhoff_batch(const Mat* F, const double* s0, Mat* tau) const;  kirchhoff() of
//                                                  kSvdBatch particles at once (the MLS P2G)
// optionally, for an elastic model, kirchhoff() in two parts (Neo-Hookean; the MLS P2G):
//   double kirchhoff_scalar(F) const;              its call to libm (ln J), made for a block
//   Mat kirchhoff_from(F, double scalar) const;    the rest: kirchhoff() = this of that scalar
//   std::array<double, 2> kirchhoff_coefficients(double scalar) const;  optional with them:
//                                                  {a, b} with tau = a F F^T + b I (the 3-D
//                                                  explicit P2G builds tau's columns in lanes)
// optionally, a plastic model's flow inside an implicit step (FrozenFlow below; see DruckerPrager):
//   static constexpr int flow_width;               doubles of a frozen return mapping (<= 3)
//   void freeze_flow(F, StateIn, dt, double* f) const;  the return mapping's outcome at a trial F
//   double flow_energy(F, StateIn f) const;        the step's energy with that flow frozen, and
//   Vec flow_principal_piola(sigma, StateIn f)     its principal stresses and their derivatives
//   Mat flow_principal_piola_derivative(sigma, StateIn f)
// and only if it has per-particle state (plastic models):
//   int state_width() const;                       doubles of state per particle
//   void initial_state(double* s) const;           their values at creation
//   std::vector<Dataset> datasets() const;         output datasets derived from the state
//   double dataset_value(int k, StateIn) const;    dataset k's value for one particle
// The free functions below supply the elastic defaults (no state, identity projection, no
// datasets), so an elastic model writes none of these.
//
// The kernels are instantiated per model (no virtual call per particle): the transfer loops
// dispatch once per run of particles of one material.
#pragma once

#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include "firn/math.hpp"
#include "firn/materials/parameters.hpp"

namespace firn {

/// A particle's model state: `size` doubles (the width the particles store, which may be more
/// than the model's own state_width when another material of the scene needs more). A single
/// double converts to a one-slot span, for tests and tools.
template <class T>
class StateSpan {
 public:
  StateSpan() = default;
  StateSpan(T* data, int size) : data_(data), size_(size) {}
  StateSpan(T& one) : data_(&one), size_(1) {}  // NOLINT: implicit on purpose (see above)
  template <class U, class = std::enable_if_t<std::is_convertible_v<U*, T*>>>
  StateSpan(StateSpan<U> s) : data_(s.data()), size_(s.size()) {}  // NOLINT: mutable -> const

  T& operator[](int i) const { return data_[i]; }
  T* data() const { return data_; }
  int size() const { return size_; }

 private:
  T* data_ = nullptr;
  int size_ = 0;
};
using StateIn = StateSpan<const double>;
using StateOut = StateSpan<double>;

/// A per-particle output dataset derived from a model's state; `neutral` is its value on the
/// particles of materials that do not have it.
struct Dataset {
  const char* name;
  double neutral;
};

struct Lame {
  double mu, lambda;
};
inline Lame lame_parameters(double youngs_modulus, double poisson_ratio) {
  const double E = youngs_modulus, nu = poisson_ratio;
  return {E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))};
}
/// mu and lambda from a model's youngs_modulus and poisson_ratio parameters.
inline Lame lame_parameters(const ParameterValues& p) {
  return lame_parameters(p.get("youngs_modulus"), p.get("poisson_ratio"));
}

// --- The defaults of the optional members -----------------------------------------------------

struct GramBatch;  // svd_batch.hpp

namespace detail {
template <class M, class = void>
struct has_state : std::false_type {};
template <class M>
struct has_state<M, std::void_t<decltype(std::declval<const M&>().state_width())>> : std::true_type {};
template <class M, int dim, class = void>
struct has_project : std::false_type {};
template <class M, int dim>
struct has_project<M, dim,
                   std::void_t<decltype(std::declval<const M&>().project(std::declval<Mat<dim>&>(), StateOut()))>>
    : std::true_type {};
template <class M, int dim, class = void>
struct has_timed_project : std::false_type {};
template <class M, int dim>
struct has_timed_project<
    M, dim, std::void_t<decltype(std::declval<const M&>().project(std::declval<Mat<dim>&>(), StateOut(), 0.0))>>
    : std::true_type {};
template <class M, int dim, class = void>
struct has_batched_projection : std::false_type {};
template <class M, int dim>
struct has_batched_projection<M, dim,
                              std::void_t<decltype(std::declval<const M&>().project_batch(
                                  std::declval<Mat<dim>*>(), std::declval<double* const*>(), 0.0))>>
    : std::true_type {};
template <class M, class = void>
struct has_batched_bounds : std::false_type {};
template <class M>
struct has_batched_bounds<M, std::void_t<decltype(std::declval<const M&>().within_bounds_batch(
                                 std::declval<const GramBatch&>(), std::declval<bool*>()))>> : std::true_type {};
template <class M, class = void>
struct has_implicit_flow : std::false_type {};
template <class M>
struct has_implicit_flow<M, std::void_t<decltype(M::flow_width)>> : std::true_type {};
}  // namespace detail

/// A model as an implicit solve sees it with its plastic flow frozen (freeze_flow): the energy
/// and principal stresses of its flow_* members, the frozen data in place of the state, so
/// that principal_tangent() and the implicit loops take it as they take any model.
template <class Model, int dim>
struct FrozenFlow {
  const Model& model;
  double energy(const Mat<dim>& F, StateIn frozen) const { return model.flow_energy(F, frozen); }
  Vec<dim> principal_piola(const Vec<dim>& sigma, StateIn frozen) const {
    return model.flow_principal_piola(sigma, frozen);
  }
  Mat<dim> principal_piola_derivative(const Vec<dim>& sigma, StateIn frozen) const {
    return model.flow_principal_piola_derivative(sigma, frozen);
  }
};

template <class M>
int state_width(const M& m) {
  if constexpr (detail::has_state<M>::value)
    return m.state_width();
  else
    return (void)m, 0;
}
template <class M>
void initial_state(const M& m, double* s) {
  if constexpr (detail::has_state<M>::value)
    m.initial_state(s);
  else
    (void)m, (void)s;
}
/// The return mapping after the F update of a step of length dt: identity unless the model has
/// one; a model whose mapping depends on the rate takes dt as a third argument.
template <class M, int dim>
inline void project(const M& m, Mat<dim>& F, StateOut s, double dt) {
  if constexpr (detail::has_timed_project<M, dim>::value)
    m.project(F, s, dt);
  else if constexpr (detail::has_project<M, dim>::value)
    (void)dt, m.project(F, s);
  else
    (void)m, (void)F, (void)s, (void)dt;
}
template <class M>
std::vector<Dataset> datasets(const M& m) {
  if constexpr (detail::has_state<M>::value)
    return m.datasets();
  else
    return (void)m, std::vector<Dataset>{};
}

/// Dataset k of datasets(m) for one particle's state.
template <class M>
double model_dataset(const M& m, int k, StateIn s) {
  if constexpr (detail::has_state<M>::value)
    return m.dataset_value(k, s);
  else
    return (void)m, (void)k, (void)s, 0.0;
}

/// First Piola-Kirchhoff stress from any model's Kirchhoff stress: P = tau F^-T.
template <class Model, int dim>
Mat<dim> first_piola(const Model& m, const Mat<dim>& F, StateIn s = StateIn()) {
  return m.kirchhoff(F, Mat<dim>::Zero(), s) * F.inverse().transpose();
}

/// The tangent of an isotropic model at F, in its principal frame: the differential dP of
/// P(F) in any direction dF (the model's state held fixed), and P itself. With
/// F = U diag(sigma) V^T, dF^ = U^T dF V and H = dp/dsigma (Irving et al. 2004; Stomakhin et
/// al. 2012, supplement):
///   dP^_ii = sum_j H_ij dF^_jj,
///   [dP^_ij, dP^_ji] = [[(a+b)/2, (a-b)/2], [(a-b)/2, (a+b)/2]] [dF^_ij, dF^_ji]  (i < j),
///   a = (p_i - p_j) / (sigma_i - sigma_j),  b = (p_i + p_j) / (sigma_i + sigma_j),
/// and dP = U dP^ V^T. For sigma_i -> sigma_j, a -> H_ii - H_ij (p is the gradient of a
/// symmetric function). `project_psd` clamps the eigenvalues of H and of each 2x2 block (a and
/// b) at zero: the positive semi-definite tangent a Newton solve needs far from rest. Where
/// the tangent is already positive semi-definite the projection changes nothing.
template <int dim>
struct PrincipalTangent {
  static constexpr int pairs = dim * (dim - 1) / 2;  // (0,1) (, (0,2), (1,2))
  Mat<dim> U, V, H;
  Vec<dim> sigma, p;                 // singular values, principal stresses
  double a[pairs > 0 ? pairs : 1], b[pairs > 0 ? pairs : 1];

  /// P = U diag(p) V^T.
  Mat<dim> piola() const { return U * p.asDiagonal() * V.transpose(); }
  /// dP in direction dF.
  Mat<dim> apply(const Mat<dim>& dF) const {
    const Mat<dim> dFh = U.transpose() * dF * V;
    Mat<dim> dPh = Mat<dim>::Zero();
    dPh.diagonal() = H * dFh.diagonal();
    int k = 0;
    for (int i = 0; i < dim; ++i)
      for (int j = i + 1; j < dim; ++j, ++k) {
        dPh(i, j) = 0.5 * (a[k] + b[k]) * dFh(i, j) + 0.5 * (a[k] - b[k]) * dFh(j, i);
        dPh(j, i) = 0.5 * (a[k] - b[k]) * dFh(i, j) + 0.5 * (a[k] + b[k]) * dFh(j, i);
      }
    return U * dPh * V.transpose();
  }
};

template <class Model, int dim>
PrincipalTangent<dim> principal_tangent(const Model& m, const Mat<dim>& F, StateIn s, bool project_psd = false) {
  const SVD<dim> svd = svd_rotations<dim>(F);
  PrincipalTangent<dim> t;
  t.U = svd.U;
  t.V = svd.V;
  t.sigma = svd.sigma;
  const Vec<dim>& sigma = svd.sigma;
  t.p = m.principal_piola(sigma, s);
  const Vec<dim>& p = t.p;
  const Mat<dim> H0 = m.principal_piola_derivative(sigma, s);
  t.H = H0;
  if (project_psd) {
    // Positive definite already (a Cholesky factor exists; so is every elastic model near
    // F = I): kept as it is. The eigendecomposition it skips was 5 % of an implicit run's
    // samples on the E = 1e5 bench jelly (the linearisations 0.44 -> 0.39 s, 8 steps).
    const Mat<dim> Hs = 0.5 * (H0 + H0.transpose());
    if (Eigen::LLT<Mat<dim>>(Hs).info() == Eigen::Success) {
      t.H = Hs;
    } else {
      const Eigen::SelfAdjointEigenSolver<Mat<dim>> eig(Hs);
      t.H = eig.eigenvectors() * eig.eigenvalues().cwiseMax(0.0).asDiagonal() * eig.eigenvectors().transpose();
    }
  }
  int k = 0;
  for (int i = 0; i < dim; ++i)
    for (int j = i + 1; j < dim; ++j, ++k) {
      const double scale = std::abs(sigma(i)) + std::abs(sigma(j)) + 1e-300;
      const double diff = sigma(i) - sigma(j), sum = sigma(i) + sigma(j);
      double a = std::abs(diff) > 1e-8 * scale ? (p(i) - p(j)) / diff : H0(i, i) - H0(i, j);
      double b = (p(i) + p(j)) / (std::abs(sum) > 1e-8 * scale ? sum : std::copysign(1e-8 * scale, sum));
      if (project_psd) a = std::max(a, 0.0), b = std::max(b, 0.0);
      t.a[k] = a;
      t.b[k] = b;
    }
  return t;
}

/// P(F) = U diag(p) V^T alone: principal_tangent(m, F, s).piola() without the tangent.
template <class Model, int dim>
Mat<dim> principal_first_piola(const Model& m, const Mat<dim>& F, StateIn s) {
  const SVD<dim> svd = svd_rotations<dim>(F);
  return svd.U * m.principal_piola(svd.sigma, s).asDiagonal() * svd.V.transpose();
}

/// The differential dP of P(F) at F in direction dF (PrincipalTangent above).
template <class Model, int dim>
Mat<dim> stress_differential(const Model& m, const Mat<dim>& F, StateIn s, const Mat<dim>& dF,
                             bool project_psd = false) {
  return principal_tangent(m, F, s, project_psd).apply(dF);
}

/// Product of the entries of v other than i (and j): J / sigma_i without dividing by sigma_i.
template <int dim>
double product_except(const Vec<dim>& v, int i, int j = -1) {
  double r = 1;
  for (int k = 0; k < dim; ++k)
    if (k != i && k != j) r *= v(k);
  return r;
}

}  // namespace firn
