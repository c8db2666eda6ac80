#include "firn/transfer.hpp"

#include <cassert>
#include <cmath>

namespace firn {
namespace {

using Kernel = QuadraticBSpline;

/// Strides (in doubles) of the ghosted local array: one node is `dof` doubles, x fastest.
template <int dim>
struct LocalLayout {
  std::array<std::ptrdiff_t, 3> stride;
  const NodeBox* box;
  int dof;

  explicit LocalLayout(const Grid<dim>& g) : box(&g.ghosted()), dof(g.dof()) {
    stride = {dof, dof * box->size[0], dof * box->size[0] * box->size[1]};
  }
  std::ptrdiff_t offset(const std::array<PetscInt, 3>& n) const {
    assert(box->contains(n) && "particle stencil outside the ghosted grid: ownership invariant broken");
    return std::ptrdiff_t(box->index(n[0], n[1], n[2])) * dof;
  }
};

/// Visit the stencil's nodes: f(node offset, weight, integer offset (a,b,c), weight gradient in
/// grid units). The innermost loop runs along x, which is contiguous in memory.
template <int dim, class F>
inline void for_each_node(const Stencil<dim, Kernel>& s, const LocalLayout<dim>& L, F&& f) {
  constexpr int n = Kernel::support;
  const std::ptrdiff_t o = L.offset(s.base);
  if constexpr (dim == 2) {
    for (int b = 0; b < n; ++b)
      for (int a = 0; a < n; ++a) {
        const double wt = s.w[0][a] * s.w[1][b];
        const Vec<2> grad(s.dw[0][a] * s.w[1][b], s.w[0][a] * s.dw[1][b]);
        f(o + a * L.stride[0] + b * L.stride[1], wt, Vec<2>(a, b), grad);
      }
  } else {
    for (int c = 0; c < n; ++c)
      for (int b = 0; b < n; ++b) {
        const double wbc = s.w[1][b] * s.w[2][c];
        for (int a = 0; a < n; ++a) {
          const double wt = s.w[0][a] * wbc;
          const Vec<3> grad(s.dw[0][a] * wbc, s.w[0][a] * s.dw[1][b] * s.w[2][c], s.w[0][a] * s.w[1][b] * s.dw[2][c]);
          f(o + a * L.stride[0] + b * L.stride[1] + c * L.stride[2], wt, Vec<3>(a, b, c), grad);
        }
      }
  }
}

/// Call f(begin, end, model) once per run of consecutive particles with the same material.
template <int dim, class F>
void for_each_material_run(const Particles<dim>& P, const std::vector<Material<dim>>& materials, F&& f) {
  const std::size_t n = P.size();
  std::size_t begin = 0;
  while (begin < n) {
    std::size_t end = begin + 1;
    while (end < n && P.material[end] == P.material[begin]) ++end;
    std::visit([&](const auto& model) { f(begin, end, model); }, materials[P.material[begin]]);
    begin = end;
  }
}

template <int dim, Transfer scheme, class Model>
void p2g_run(const Particles<dim>& P, std::size_t begin, std::size_t end, const Model& model, double dt,
             const Grid<dim>& grid, double* local) {
  constexpr int nm = dim * dim;
  const LocalLayout<dim> L(grid);
  const double dx = grid.dx(), inv_dx = grid.inv_dx();
  const double Dinv = Kernel::inertia_inv * inv_dx * inv_dx;  // MLS/APIC inverse inertia
  for (std::size_t p = begin; p < end; ++p) {
    const Stencil<dim, Kernel> s(&P.x[dim * p], grid.origin(), inv_dx);
    const Eigen::Map<const Vec<dim>> v(&P.v[dim * p]);
    const Eigen::Map<const Mat<dim>> C(&P.C[nm * p]), F(&P.F[nm * p]);
    const double m = P.mass[p], vol = P.volume0[p];
    const Mat<dim> tau = model.kirchhoff(F, C, P.plastic[p]);
    const Vec<dim> mv = m * v;
    const Vec<dim> fx = Eigen::Map<const Vec<dim>>(s.fx);

    if constexpr (scheme == Transfer::mls) {
      // Hu et al. 2018: the stress force folds into the affine momentum, mv_i += w (m v + A (x_i - x_p)).
      const Mat<dim> A = (m * C - (dt * vol * Dinv) * tau) * dx;
      const Vec<dim> q = mv - A * fx;  // so that the node term is w (q + A a) for offset a
      for_each_node<dim>(s, L, [&](std::ptrdiff_t o, double wt, const Vec<dim>& a, const Vec<dim>&) {
        double* node = local + o;
        node[0] += wt * m;
        const Vec<dim> add = wt * (q + A * a);
        for (int d = 0; d < dim; ++d) node[1 + d] += add[d];
      });
    } else {
      // Classic force f_i = -vol tau grad w_i, applied as a momentum increment dt f_i.
      const Mat<dim> G = (-dt * vol * inv_dx) * tau;  // grad w is in grid units: divide by dx
      const Mat<dim> A = (scheme == Transfer::apic) ? Mat<dim>(m * C * dx) : Mat<dim>::Zero();
      const Vec<dim> q = mv - A * fx;
      for_each_node<dim>(s, L, [&](std::ptrdiff_t o, double wt, const Vec<dim>& a, const Vec<dim>& grad) {
        double* node = local + o;
        node[0] += wt * m;
        const Vec<dim> force = G * grad;
        Vec<dim> mom = wt * q;
        if constexpr (scheme == Transfer::apic) mom += wt * (A * a);
        if constexpr (scheme == Transfer::flip) {
          // Keep forces apart: FLIP needs the grid velocity before and after the update.
          for (int d = 0; d < dim; ++d) node[1 + dim + d] += force[d];
        } else {
          mom += force;
        }
        for (int d = 0; d < dim; ++d) node[1 + d] += mom[d];
      });
    }
  }
}

template <int dim, Transfer scheme, class Model>
void g2p_run(const double* local, const Grid<dim>& grid, const Model& model, double dt, double flip_blend,
             const Vec<dim>& lower, const Vec<dim>& upper, Particles<dim>& P, std::size_t begin, std::size_t end,
             G2PReport& report) {
  constexpr int nm = dim * dim;
  const LocalLayout<dim> L(grid);
  const double dx = grid.dx(), inv_dx = grid.inv_dx();
  const double Dinv = Kernel::inertia_inv * inv_dx * inv_dx;
  double max_speed2 = report.max_speed * report.max_speed;
  for (std::size_t p = begin; p < end; ++p) {
    Eigen::Map<Vec<dim>> x(&P.x[dim * p]), v(&P.v[dim * p]);
    Eigen::Map<Mat<dim>> C(&P.C[nm * p]), F(&P.F[nm * p]);
    const Stencil<dim, Kernel> s(x.data(), grid.origin(), inv_dx);
    const Vec<dim> fx = Eigen::Map<const Vec<dim>>(s.fx);

    Vec<dim> v_grid = Vec<dim>::Zero(), v_old = Vec<dim>::Zero();
    Mat<dim> B = Mat<dim>::Zero(), grad_v = Mat<dim>::Zero();
    for_each_node<dim>(s, L, [&](std::ptrdiff_t o, double wt, const Vec<dim>& a, const Vec<dim>& grad) {
      const Eigen::Map<const Vec<dim>> vi(local + o + 1);
      v_grid += wt * vi;
      if constexpr (scheme == Transfer::mls || scheme == Transfer::apic) B += (wt * vi) * (a - fx).transpose();
      if constexpr (scheme != Transfer::mls) grad_v += vi * grad.transpose();
      if constexpr (scheme == Transfer::flip) v_old += wt * Eigen::Map<const Vec<dim>>(local + o + 1 + dim);
    });
    if constexpr (scheme == Transfer::mls || scheme == Transfer::apic) C = (Dinv * dx) * B;
    if constexpr (scheme == Transfer::mls) {
      grad_v = C;  // MLS uses the affine matrix as the velocity gradient (Hu et al. 2018)
    } else {
      grad_v *= inv_dx;
      if constexpr (scheme != Transfer::apic) C = grad_v;  // kept for viscosity, not transferred
    }
    if constexpr (scheme == Transfer::flip)
      v = flip_blend * (v + v_grid - v_old) + (1 - flip_blend) * v_grid;
    else
      v = v_grid;

    Mat<dim> F_new = (Mat<dim>::Identity() + dt * grad_v) * F;
    model.project(F_new, P.plastic[p]);
    F = F_new;
    x += dt * v_grid;

    const double speed2 = v.squaredNorm();
    if (report.bad_particle == G2PReport::none) {
      if (!std::isfinite(speed2) || !F.allFinite()) {
        report.bad_particle = p;
        report.problem = "velocity or deformation gradient is not finite";
      } else if (std::sqrt(v_grid.squaredNorm()) * dt > dx) {
        report.bad_particle = p;
        report.problem = "moved more than one cell in a step (CFL condition violated)";
      } else if (!Model::allows_inversion && !(F.determinant() > 0)) {
        report.bad_particle = p;
        report.problem = "deformation gradient inverted (J <= 0)";
      }
    }
    max_speed2 = std::max(max_speed2, speed2);
    // Walls are impenetrable: a particle never leaves the domain through them.
    x = x.cwiseMax(lower).cwiseMin(upper);
  }
  report.max_speed = std::sqrt(max_speed2);
}

template <int dim, Transfer scheme>
void p2g_scheme(const Particles<dim>& P, const std::vector<Material<dim>>& materials, double dt,
                const Grid<dim>& grid, double* local) {
  for_each_material_run(P, materials, [&](std::size_t b, std::size_t e, const auto& model) {
    p2g_run<dim, scheme>(P, b, e, model, dt, grid, local);
  });
}

template <int dim, Transfer scheme>
G2PReport g2p_scheme(const double* local, const Grid<dim>& grid, const std::vector<Material<dim>>& materials,
                     double dt, double blend, const Vec<dim>& lower, const Vec<dim>& upper, Particles<dim>& P) {
  G2PReport report;
  for_each_material_run(P, materials, [&](std::size_t b, std::size_t e, const auto& model) {
    g2p_run<dim, scheme>(local, grid, model, dt, blend, lower, upper, P, b, e, report);
  });
  return report;
}

}  // namespace

template <int dim>
void p2g(const Particles<dim>& particles, const std::vector<Material<dim>>& materials,
         const TransferSettings& settings, double dt, Grid<dim>& grid, double* local) {
  switch (settings.scheme) {
    case Transfer::mls: return p2g_scheme<dim, Transfer::mls>(particles, materials, dt, grid, local);
    case Transfer::apic: return p2g_scheme<dim, Transfer::apic>(particles, materials, dt, grid, local);
    case Transfer::pic: return p2g_scheme<dim, Transfer::pic>(particles, materials, dt, grid, local);
    case Transfer::flip: return p2g_scheme<dim, Transfer::flip>(particles, materials, dt, grid, local);
  }
}

template <int dim>
G2PReport g2p(const double* local, const Grid<dim>& grid, const std::vector<Material<dim>>& materials,
              const TransferSettings& settings, double dt, const Vec<dim>& lower, const Vec<dim>& upper,
              Particles<dim>& particles) {
  const double b = settings.flip_blend;
  switch (settings.scheme) {
    case Transfer::mls: return g2p_scheme<dim, Transfer::mls>(local, grid, materials, dt, b, lower, upper, particles);
    case Transfer::apic: return g2p_scheme<dim, Transfer::apic>(local, grid, materials, dt, b, lower, upper, particles);
    case Transfer::pic: return g2p_scheme<dim, Transfer::pic>(local, grid, materials, dt, b, lower, upper, particles);
    case Transfer::flip: return g2p_scheme<dim, Transfer::flip>(local, grid, materials, dt, b, lower, upper, particles);
  }
  return {};
}

#define FIRN_INSTANTIATE(dim)                                                                          \
  template void p2g<dim>(const Particles<dim>&, const std::vector<Material<dim>>&, const TransferSettings&, \
                         double, Grid<dim>&, double*);                                                  \
  template G2PReport g2p<dim>(const double*, const Grid<dim>&, const std::vector<Material<dim>>&,       \
                              const TransferSettings&, double, const Vec<dim>&, const Vec<dim>&, Particles<dim>&);
FIRN_INSTANTIATE(2)
FIRN_INSTANTIATE(3)

}  // namespace firn
