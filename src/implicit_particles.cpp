// The implicit update's particle loops (implicit_particles.hpp), on the kernel templates of
// transfer_kernels.hpp: the same stencil, weights and velocity gradient as the explicit step.
#include "implicit_particles.hpp"

#include <algorithm>
#include <limits>
#include <variant>

#include "transfer_kernels.hpp"

namespace firn::implicit {

namespace {

/// A particle's stencil for the scheme: its nodes with their weight gradients q_ip (visit), and
/// the gradient of a grid field (gradient).
template <int dim, class Kernel, Transfer scheme>
struct Stencil {
  const Box<dim, Kernel>& box;
  const LocalLayout<dim>& L;
  double inv_dx;

  template <class F>
  FIRN_INLINE void visit(F&& f) const {
    for_each_gradient_weight<dim, Kernel, scheme>(box, L, inv_dx, f);
  }
  /// grad u_p = sum_i u_i q_ip^T from slots 1..dim of the ghosted array. MLS: the fast SIMD
  /// gather of G2P (its affine B, times D^-1 dx); otherwise plain arrays (GCC called Eigen's
  /// outer-product update out of line: a third of the Hessian action's time).
  FIRN_INLINE Mat<dim> gradient(const double* local) const {
    Mat<dim> G;
    if constexpr (scheme == Transfer::mls) {
      const MlsSums<dim> sums = gather_mls<dim, Kernel>(box, L, local);
      for (int i = 0; i < dim; ++i)
        for (int j = 0; j < dim; ++j) G(i, j) = momentum<dim>(sums.b[j], i);
      G *= Kernel::inertia_inv * inv_dx;
    } else {
      double g[dim][dim] = {};
      visit([&](std::ptrdiff_t offset, const Vec<dim>& q) {
        const double* u = local + offset + 1;
        for (int i = 0; i < dim; ++i)
          for (int j = 0; j < dim; ++j) g[i][j] += u[i] * q[j];
      });
      for (int i = 0; i < dim; ++i)
        for (int j = 0; j < dim; ++j) G(i, j) = g[i][j];
    }
    return G;
  }
};

/// Call f(p, model, stencil) for every particle, dispatched once per scheme and material run.
template <int dim, class F>
void for_each_particle(const ParticleLoop<dim>& loop, F&& f) {
  const LocalLayout<dim> L(loop.grid);
  with_spline(loop.grid.spline(), [&](auto kernel) {
    using Kernel = decltype(kernel);
    auto run = [&](auto scheme_tag) {
      constexpr Transfer scheme = decltype(scheme_tag)::value;
      for_each_material_run(loop.particles, loop.materials, [&](std::size_t b, std::size_t e, const auto& model) {
        for (std::size_t p = b; p < e; ++p) {
          const Box<dim, Kernel> box(&loop.particles.x[dim * p], loop.grid, L);
          f(p, model, Stencil<dim, Kernel, scheme>{box, L, loop.grid.inv_dx()});
        }
      });
    };
    switch (loop.scheme) {
      case Transfer::mls: return run(std::integral_constant<Transfer, Transfer::mls>{});
      case Transfer::apic: return run(std::integral_constant<Transfer, Transfer::apic>{});
      case Transfer::pic: return run(std::integral_constant<Transfer, Transfer::pic>{});
      case Transfer::flip: return run(std::integral_constant<Transfer, Transfer::flip>{});
    }
  });
}

template <int dim>
Mat<dim> deformation(const Particles<dim>& P, std::size_t p) {
  return Eigen::Map<const Mat<dim>>(&P.F[dim * dim * p]);
}

/// f(m, s) with the model as the solve sees particle p: with its plastic flow frozen
/// (FrozenFlow and the frozen data) where the model has one and the loop froze it, else the
/// model at the particle's state.
template <int dim, class Model, class F>
FIRN_INLINE void as_solved(const ParticleLoop<dim>& loop, const Model& model, std::size_t p, F&& f) {
  if constexpr (detail::has_implicit_flow<Model>::value) {
    static_assert(Model::flow_width <= flow_stride);
    if (loop.frozen) return f(FrozenFlow<Model, dim>{model}, StateIn(loop.frozen + flow_stride * p, Model::flow_width));
  }
  f(model, loop.particles.model_state(p));
}

}  // namespace

template <int dim>
bool has_frozen_flow(const std::vector<Material<dim>>& materials) {
  return std::any_of(materials.begin(), materials.end(), [](const Material<dim>& m) {
    return std::visit([](const auto& model) { return detail::has_implicit_flow<std::decay_t<decltype(model)>>::value; }, m);
  });
}

template <int dim>
void freeze(const ParticleLoop<dim>& loop, const double* local, double* frozen) {
  const Particles<dim>& P = loop.particles;
  for_each_particle(loop, [&](std::size_t p, const auto& model, auto&& stencil) {
    using Model = std::decay_t<decltype(model)>;
    if constexpr (detail::has_implicit_flow<Model>::value) {
      const Mat<dim> Fn = deformation(P, p);
      model.freeze_flow(Fn + loop.dt * stencil.gradient(local) * Fn, P.model_state(p), loop.dt,
                        frozen + flow_stride * p);
    } else {
      (void)p, (void)model, (void)stencil;
    }
  });
}

template <int dim>
double strain_energy(const ParticleLoop<dim>& loop, const double* local, double* stress) {
  const Particles<dim>& P = loop.particles;
  double sum = 0;
  bool inverted = false;
  for_each_particle(loop, [&](std::size_t p, const auto& model, auto&& stencil) {
    using Model = std::decay_t<decltype(model)>;
    const Mat<dim> Fn = deformation(P, p);
    const Mat<dim> F = Fn + loop.dt * stencil.gradient(local) * Fn;
    if (!Model::allows_inversion && !(F.determinant() > 0)) {
      inverted = true;
      if (stress) Eigen::Map<Mat<dim>>(stress + dim * dim * p).setZero();
      return;
    }
    as_solved(loop, model, p, [&](const auto& m, StateIn s) {
      sum += P.volume0[p] * m.energy(F, s);
      if (stress) Eigen::Map<Mat<dim>>(stress + dim * dim * p) = principal_first_piola(m, F, s) * Fn.transpose();
    });
  });
  return inverted ? std::numeric_limits<double>::infinity() : sum;
}

namespace {

/// The stored form of a particle's tangent (tangent_width doubles): U, W = F^n V, H (column-
/// major), then a and b of the pairs (0,1) (, (0,2), (1,2)).
template <int dim>
struct StoredTangent {
  static constexpr int pairs = dim * (dim - 1) / 2;
  double* d;
  double* U() const { return d; }
  double* W() const { return d + dim * dim; }
  double* H() const { return d + 2 * dim * dim; }
  double* a() const { return d + 3 * dim * dim; }
  double* b() const { return d + 3 * dim * dim + pairs; }
};

/// S = U dP^(dt U^T G W) W^T, plain loops (Eigen's products of mapped matrices were calls).
template <int dim>
FIRN_INLINE Mat<dim> apply_stored(const double* t, const Mat<dim>& G, double dt) {
  constexpr int pairs = dim * (dim - 1) / 2;
  const double *U = t, *W = t + dim * dim, *H = t + 2 * dim * dim, *a = t + 3 * dim * dim, *b = a + pairs;
  double UG[dim][dim] = {}, dF[dim][dim] = {}, dP[dim][dim] = {}, UdP[dim][dim] = {};
  for (int i = 0; i < dim; ++i)  // U^T G
    for (int j = 0; j < dim; ++j)
      for (int k = 0; k < dim; ++k) UG[i][j] += U[k + dim * i] * G(k, j);
  for (int i = 0; i < dim; ++i)  // dt U^T G W
    for (int j = 0; j < dim; ++j) {
      double sum = 0;
      for (int k = 0; k < dim; ++k) sum += UG[i][k] * W[k + dim * j];
      dF[i][j] = dt * sum;
    }
  for (int i = 0; i < dim; ++i)
    for (int j = 0; j < dim; ++j) dP[i][i] += H[i + dim * j] * dF[j][j];
  int k = 0;
  for (int i = 0; i < dim; ++i)
    for (int j = i + 1; j < dim; ++j, ++k) {
      dP[i][j] = 0.5 * (a[k] + b[k]) * dF[i][j] + 0.5 * (a[k] - b[k]) * dF[j][i];
      dP[j][i] = 0.5 * (a[k] - b[k]) * dF[i][j] + 0.5 * (a[k] + b[k]) * dF[j][i];
    }
  for (int i = 0; i < dim; ++i)  // U dP^
    for (int j = 0; j < dim; ++j)
      for (int l = 0; l < dim; ++l) UdP[i][j] += U[i + dim * l] * dP[l][j];
  Mat<dim> S;
  for (int i = 0; i < dim; ++i)  // (U dP^) W^T
    for (int j = 0; j < dim; ++j) {
      double sum = 0;
      for (int l = 0; l < dim; ++l) sum += UdP[i][l] * W[j + dim * l];
      S(i, j) = sum;
    }
  return S;
}

}  // namespace

template <int dim>
void linearize(const ParticleLoop<dim>& loop, const double* local, bool project_psd, double* tangents, double factor,
               double* blocks) {
  constexpr int nm = dim * dim, width = tangent_width<dim>;
  const Particles<dim>& P = loop.particles;
  const int dof = loop.grid.dof();
  for_each_particle(loop, [&](std::size_t p, const auto& model, auto&& stencil) {
    const Mat<dim> Fn = deformation(P, p);
    const Mat<dim> F = Fn + loop.dt * stencil.gradient(local) * Fn;
    PrincipalTangent<dim> t;
    as_solved(loop, model, p, [&](const auto& m, StateIn s) { t = principal_tangent(m, F, s, project_psd); });
    const StoredTangent<dim> st{tangents + width * p};
    const Mat<dim> W = Fn * t.V;
    for (int k = 0; k < nm; ++k) st.U()[k] = t.U.data()[k], st.W()[k] = W.data()[k], st.H()[k] = t.H.data()[k];
    for (int k = 0; k < StoredTangent<dim>::pairs; ++k) st.a()[k] = t.a[k], st.b()[k] = t.b[k];
    if (!blocks) return;
    // T_p column by column (G = e_k e_l^T), then its diagonal blocks on the stencil's nodes.
    double T[nm * nm];
    for (int l = 0; l < dim; ++l)
      for (int k = 0; k < dim; ++k) {
        Mat<dim> G = Mat<dim>::Zero();
        G(k, l) = 1;
        const Mat<dim> S = apply_stored<dim>(st.d, G, loop.dt);
        for (int r = 0; r < nm; ++r) T[r + nm * (k + dim * l)] = S.data()[r];
      }
    const double s = factor * P.volume0[p];
    stencil.visit([&](std::ptrdiff_t offset, const Vec<dim>& q) {
      double* K = blocks + (offset / dof) * nm;
      // K[a][b] = sum_j q_j sum_l T(a + dim j, b + dim l) q_l
      for (int b = 0; b < dim; ++b)
        for (int a = 0; a < dim; ++a) {
          double sum = 0;
          for (int j = 0; j < dim; ++j) {
            double inner = 0;
            for (int l = 0; l < dim; ++l) inner += T[(a + dim * j) + nm * (b + dim * l)] * q[l];
            sum += q[j] * inner;
          }
          K[a * dim + b] += s * sum;
        }
    });
  });
}

template <int dim>
void tangent_stress(const ParticleLoop<dim>& loop, const double* local, const double* tangents, double* stress) {
  constexpr int nm = dim * dim, width = tangent_width<dim>;
  for_each_particle(loop, [&](std::size_t p, const auto&, auto&& stencil) {
    const Mat<dim> S = apply_stored<dim>(tangents + width * p, stencil.gradient(local), loop.dt);
    for (int r = 0; r < nm; ++r) stress[nm * p + r] = S.data()[r];
  });
}

template <int dim>
bool viscous_stress(const ParticleLoop<dim>& loop, double* stress) {
  const Particles<dim>& P = loop.particles;
  bool any = false;
  for_each_material_run(P, loop.materials, [&](std::size_t b, std::size_t e, const auto& model) {
    for (std::size_t p = b; p < e; ++p) {
      const Mat<dim> F = deformation(P, p);
      const Eigen::Map<const Mat<dim>> C(&P.C[dim * dim * p]);
      const Mat<dim> tau = model.kirchhoff(F, C, P.model_state(p)) - model.kirchhoff(F, Mat<dim>::Zero(), P.model_state(p));
      Eigen::Map<Mat<dim>>(stress + dim * dim * p) = tau;
      any = any || tau.squaredNorm() > 0;
    }
  });
  return any;
}

#define FIRN_INSTANTIATE(dim)                                                                          \
  template bool has_frozen_flow<dim>(const std::vector<Material<dim>>&);                               \
  template void freeze<dim>(const ParticleLoop<dim>&, const double*, double*);                        \
  template double strain_energy<dim>(const ParticleLoop<dim>&, const double*, double*);               \
  template void linearize<dim>(const ParticleLoop<dim>&, const double*, bool, double*, double, double*); \
  template void tangent_stress<dim>(const ParticleLoop<dim>&, const double*, const double*, double*); \
  template bool viscous_stress<dim>(const ParticleLoop<dim>&, double*);
FIRN_INSTANTIATE(2)
FIRN_INSTANTIATE(3)

}  // namespace firn::implicit
