// The implicit update's particle loops (implicit_particles.hpp), on the kernel templates of
// transfer_kernels.hpp: the same stencil, weights and velocity gradient as the explicit step.
#include "implicit_particles.hpp"

#include <limits>

#include "transfer_kernels.hpp"

namespace firn::implicit {

namespace {

using Kernel = SolverKernel;

/// A particle's stencil for the scheme: its nodes with their weight gradients q_ip (visit), and
/// the gradient of a grid field (gradient).
template <int dim, Transfer scheme>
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
      Vec<dim> v;
      gather_mls<dim, Kernel>(box, L, local, v, G);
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
  auto run = [&](auto scheme_tag) {
    constexpr Transfer scheme = decltype(scheme_tag)::value;
    for_each_material_run(loop.particles, loop.materials, [&](std::size_t b, std::size_t e, const auto& model) {
      for (std::size_t p = b; p < e; ++p) {
        const Box<dim, Kernel> box(&loop.particles.x[dim * p], loop.grid, L);
        f(p, model, Stencil<dim, scheme>{box, L, loop.grid.inv_dx()});
      }
    });
  };
  switch (loop.scheme) {
    case Transfer::mls: return run(std::integral_constant<Transfer, Transfer::mls>{});
    case Transfer::apic: return run(std::integral_constant<Transfer, Transfer::apic>{});
    case Transfer::pic: return run(std::integral_constant<Transfer, Transfer::pic>{});
    case Transfer::flip: return run(std::integral_constant<Transfer, Transfer::flip>{});
  }
}

template <int dim>
Mat<dim> deformation(const Particles<dim>& P, std::size_t p) {
  return Eigen::Map<const Mat<dim>>(&P.F[dim * dim * p]);
}

}  // namespace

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
    sum += P.volume0[p] * model.energy(F, P.model_state(p));
    if (stress)
      Eigen::Map<Mat<dim>>(stress + dim * dim * p) =
          principal_tangent(model, F, P.model_state(p)).piola() * Fn.transpose();
  });
  return inverted ? std::numeric_limits<double>::infinity() : sum;
}

template <int dim>
void linearize(const ParticleLoop<dim>& loop, const double* local, bool project_psd, double* tangents) {
  constexpr int nm = dim * dim;
  const Particles<dim>& P = loop.particles;
  for_each_particle(loop, [&](std::size_t p, const auto& model, auto&& stencil) {
    const Mat<dim> Fn = deformation(P, p);
    const Mat<dim> F = Fn + loop.dt * stencil.gradient(local) * Fn;
    const PrincipalTangent<dim> t = principal_tangent(model, F, P.model_state(p), project_psd);
    Eigen::Map<Eigen::Matrix<double, nm, nm>> T(tangents + nm * nm * p);
    for (int l = 0; l < dim; ++l)
      for (int k = 0; k < dim; ++k) {
        // G = e_k e_l^T: dF = dt e_k (row l of F^n).
        Mat<dim> dF = Mat<dim>::Zero();
        dF.row(k) = loop.dt * Fn.row(l);
        const Mat<dim> S = t.apply(dF) * Fn.transpose();
        T.col(k + dim * l) = Eigen::Map<const Eigen::Matrix<double, nm, 1>>(S.data());
      }
  });
}

template <int dim>
void tangent_stress(const ParticleLoop<dim>& loop, const double* local, const double* tangents, double* stress) {
  constexpr int nm = dim * dim;
  for_each_particle(loop, [&](std::size_t p, const auto&, auto&& stencil) {
    const Mat<dim> G = stencil.gradient(local);
    // vec(S) = T vec(G), written out (Eigen's product of a mapped 9x9 was a GEMV call).
    const double* T = tangents + nm * nm * p;
    double S[nm] = {};
    for (int c = 0; c < nm; ++c)
      for (int r = 0; r < nm; ++r) S[r] += T[r + nm * c] * G.data()[c];
    for (int r = 0; r < nm; ++r) stress[nm * p + r] = S[r];
  });
}

template <int dim>
void scatter_stiffness_blocks(const ParticleLoop<dim>& loop, const double* tangents, double factor, double* blocks) {
  constexpr int nm = dim * dim;
  const int dof = loop.grid.dof();
  for_each_particle(loop, [&](std::size_t p, const auto&, auto&& stencil) {
    const Eigen::Map<const Eigen::Matrix<double, nm, nm>> T(tangents + nm * nm * p);
    const double s = factor * loop.particles.volume0[p];
    stencil.visit([&](std::ptrdiff_t offset, const Vec<dim>& q) {
      double* K = blocks + (offset / dof) * nm;
      // K[a][b] = sum_j q_j sum_l T(a + dim j, b + dim l) q_l
      for (int b = 0; b < dim; ++b) {
        for (int a = 0; a < dim; ++a) {
          double sum = 0;
          for (int j = 0; j < dim; ++j) {
            double inner = 0;
            for (int l = 0; l < dim; ++l) inner += T(a + dim * j, b + dim * l) * q[l];
            sum += q[j] * inner;
          }
          K[a * dim + b] += s * sum;
        }
      }
    });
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
  template double strain_energy<dim>(const ParticleLoop<dim>&, const double*, double*);               \
  template void linearize<dim>(const ParticleLoop<dim>&, const double*, bool, double*);              \
  template void tangent_stress<dim>(const ParticleLoop<dim>&, const double*, const double*, double*); \
  template void scatter_stiffness_blocks<dim>(const ParticleLoop<dim>&, const double*, double, double*); \
  template bool viscous_stress<dim>(const ParticleLoop<dim>&, double*);
FIRN_INSTANTIATE(2)
FIRN_INSTANTIATE(3)

}  // namespace firn::implicit
