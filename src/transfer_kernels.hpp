// The P2G/G2P kernel family (transfer.hpp), private to the two files that instantiate it:
// src/transfer.cpp (the explicit step: p2g_explicit, g2p) and src/transfer_parts.cpp (the
// separate terms: p2g_inertia, p2g_force). Two translation units rather than one: the
// compiler's inlining budget is per unit, and the explicit step's kernels keep the code (and
// the rounding) they had before the separate terms existed.
#pragma once

#include "firn/svd_batch.hpp"
#include "firn/transfer.hpp"

#include <cassert>
#include <cmath>
#include <cstring>
#include <type_traits>

// The per-node helpers must be inlined into the particle loops (GCC kept some out of line).
#define FIRN_INLINE [[gnu::always_inline]] inline

namespace firn {

// Internal linkage, as in one .cpp: each including file gets its own copies (it instantiates
// different ones), and the compiler inlines them as it did in a single unit.
namespace {

/// Strides (in doubles) of the ghosted local array: one node is `dof` doubles, x fastest.
template <int dim>
struct LocalLayout {
  std::array<std::ptrdiff_t, 3> stride;
  const NodeBox* box;
  int dof;

  explicit LocalLayout(const Grid<dim>& g) : box(&g.ghosted()), dof(g.dof()) {
    stride = {dof, dof * box->size[0], dof * box->size[0] * box->size[1]};
  }
  FIRN_INLINE std::ptrdiff_t offset(const std::array<PetscInt, 3>& n) const {
    assert(box->contains(n) && "particle stencil outside the ghosted grid: ownership invariant broken");
    return std::ptrdiff_t(box->index(n[0], n[1], n[2])) * dof;
  }
};

/// A particle's kernel stencil as a 3-D box of nodes (2-D: one layer of weight 1): per axis the
/// weights, their derivatives (w.r.t. the grid coordinate) and the offsets a - fx of the nodes
/// from the particle, in cells; and where the box starts in the ghosted local array.
template <int dim, class Kernel>
struct Box {
  static constexpr int n = Kernel::support;
  static constexpr int nz = dim == 3 ? n : 1;
  double w[3][n], dw[3][n], d[3][n];
  std::ptrdiff_t origin;

  FIRN_INLINE Box(const double* x, const Grid<dim>& grid, const LocalLayout<dim>& L) {
    std::array<PetscInt, 3> base{0, 0, 0};
    for (int ax = 0; ax < 3; ++ax) {
      if (ax < dim) {
        const double xg = grid.grid_coordinate(x, ax);
        base[ax] = Kernel::base(xg);
        const double fx = xg - base[ax];
        Kernel::weights(fx, w[ax], dw[ax]);
        for (int a = 0; a < n; ++a) d[ax][a] = a - fx;
      } else {
        for (int a = 0; a < n; ++a) w[ax][a] = a == 0, dw[ax][a] = 0, d[ax][a] = 0;
      }
    }
    origin = L.offset(base);
  }
  FIRN_INLINE double weight(int ax, int a) const { return w[ax][a]; }
  FIRN_INLINE double offset(int ax, int a) const { return d[ax][a]; }
};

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

// MLS fast path (the default scheme): a node's slots (mass, momentum) are SIMD values, and the
// per-row constant parts are hoisted, so a node costs a few SIMD operations. 3-D: one vector of
// four doubles (exactly 1 + dim); 2-D: the mass and a vector of two (a padded four-wide vector
// needs a split load and store per node in 2-D: measured 1.8x slower there). GCC/Clang vector
// types rather than Eigen's fixed vectors: with Eigen the accumulators were spilled to the stack
// every row and reading .tail() back stalled on store forwarding (measured: 12 % of the gather).
// Same arithmetic as p2g_run / g2p_run with scheme = mls.
typedef double Lanes4 __attribute__((vector_size(32)));
typedef double Lanes2 __attribute__((vector_size(16)));
typedef long long Ints4 __attribute__((vector_size(32)));  // lane masks and indices of Lanes4

/// The 3-D quadratic stencil of the fast MLS P2G with the axes in SIMD lanes: node a's weights
/// and offsets on the three axes are one vector each (lane 3 unused). The same arithmetic as
/// Box on each lane, so the same values bit for bit, but one vector operation for three scalar
/// ones: P2G's per-particle work before its scatter was scalar code (measured: the NH cube's
/// P2G 0.285 -> 0.265 s, bench/README.md). G2P keeps Box: its gather was 3 % slower with the
/// lanes.
struct QuadraticLanes {
  static constexpr int n = 3, nz = 3;
  Lanes4 w[3], d[3];
  std::ptrdiff_t origin;

  FIRN_INLINE QuadraticLanes(const double* x, const Grid<3>& grid, const LocalLayout<3>& L) {
    const Vec<3>& o = grid.origin();
    const Lanes4 xv = {x[0], x[1], x[2], x[2]}, ov = {o[0], o[1], o[2], o[2]};
    const Lanes4 xg = (xv - ov) * grid.inv_dx();  // Grid::grid_coordinate
    // floor(xg - 0.5) (QuadraticBSpline::base): truncated, then one less where that rounded up.
    const Lanes4 y = xg - 0.5;
    const Ints4 t = __builtin_convertvector(y, Ints4);
    const Ints4 base = t + (__builtin_convertvector(t, Lanes4) > y);
    const Lanes4 fx = xg - __builtin_convertvector(base, Lanes4);
    Lanes4 dw[n];  // unused (MLS needs no kernel gradient)
    QuadraticBSpline::weights(fx, w, dw);
    for (int a = 0; a < n; ++a) d[a] = double(a) - fx;
    origin = L.offset({PetscInt(base[0]), PetscInt(base[1]), PetscInt(base[2])});
  }
  FIRN_INLINE double weight(int ax, int a) const { return w[a][ax]; }
  FIRN_INLINE double offset(int ax, int a) const { return d[a][ax]; }
};


/// 2-D slots: the mass, and the momentum as a two-lane vector.
struct Slots2 {
  double m;
  Lanes2 p;
  FIRN_INLINE Slots2 operator+(const Slots2& o) const { return {m + o.m, p + o.p}; }
  FIRN_INLINE Slots2& operator+=(const Slots2& o) { return *this = *this + o; }
  FIRN_INLINE friend Slots2 operator*(double s, const Slots2& a) { return {s * a.m, s * a.p}; }
};

template <int dim>
using Slots = std::conditional_t<dim == 3, Lanes4, Slots2>;

/// Slots from a mass and dim momentum components.
template <int dim>
FIRN_INLINE Slots<dim> make_slots(double m, const double* p) {
  if constexpr (dim == 3)
    return Lanes4{m, p[0], p[1], p[2]};
  else
    return Slots2{m, Lanes2{p[0], p[1]}};
}
/// Momentum component i of a slot value.
template <int dim>
FIRN_INLINE double momentum(const Slots<dim>& s, int i) {
  if constexpr (dim == 3)
    return s[1 + i];
  else
    return s.p[i];
}
template <int dim>
FIRN_INLINE Slots<dim> load_slots(const double* node) {
  Slots<dim> s;
  if constexpr (dim == 3) {
    std::memcpy(&s, node, sizeof s);
  } else {
    s.m = node[0];
    std::memcpy(&s.p, node + 1, sizeof s.p);
  }
  return s;
}
template <int dim>
FIRN_INLINE void store_slots(double* node, const Slots<dim>& s) {
  if constexpr (dim == 3) {
    std::memcpy(node, &s, sizeof s);
  } else {
    node[0] = s.m;
    std::memcpy(node + 1, &s.p, sizeof s.p);
  }
}

/// Models whose Kirchhoff stress splits into one scalar with a call to libm (kirchhoff_scalar)
/// and the rest (kirchhoff_from): the fast P2G computes the scalars a block at a time.
template <class Model, int dim, class = void>
struct has_split_kirchhoff : std::false_type {};
template <class Model, int dim>
struct has_split_kirchhoff<Model, dim,
                           std::void_t<decltype(std::declval<const Model&>().kirchhoff_scalar(std::declval<const Mat<dim>&>()))>>
    : std::true_type {};

template <class Model, int dim, class = void>
struct has_batched_kirchhoff : std::false_type {};
template <class Model, int dim>
struct has_batched_kirchhoff<Model, dim,
                             std::void_t<decltype(std::declval<const Model&>().kirchhoff_batch(
                                 std::declval<const Mat<dim>*>(), std::declval<const double*>(), std::declval<Mat<dim>*>()))>>
    : std::true_type {};

template <class Model, class = void>
struct has_kirchhoff_coefficients : std::false_type {};
template <class Model>
struct has_kirchhoff_coefficients<Model, std::void_t<decltype(std::declval<const Model&>().kirchhoff_coefficients(0.0))>>
    : std::true_type {};

/// The explicit 3-D MLS P2G's affine columns col[j] = (0, A e_j), A = mdx C - k tau, for a
/// stress tau = a F F^T + b I (kirchhoff_coefficients: Neo-Hookean), built from F's and C's
/// columns as four-lane loads: F F^T e_j = sum_k F e_k F(j, k). Lane 0 (the mass slot) is
/// zero. Building tau and A as 3x3 matrices and then the slots from A's columns was scalar
/// code and lane inserts (measured: the NH cube's P2G 0.945x this way, bench/README.md).
FIRN_INLINE void affine_slots_of_left_cauchy_green(const double* F, const double* C, std::array<double, 2> ab, double mdx,
                                                   double k, Lanes4 col[3]) {
  const Lanes4 zero = {0, 0, 0, 0};
  // Column j in lanes 1..3: columns 1 and 2 loaded from the double before them, column 0
  // shifted up (every load stays inside the particle's nine doubles).
  Lanes4 f0, f1, f2, c0, c1, c2;
  std::memcpy(&f0, F, sizeof f0);
  std::memcpy(&f1, F + 2, sizeof f1);
  std::memcpy(&f2, F + 5, sizeof f2);
  std::memcpy(&c0, C, sizeof c0);
  std::memcpy(&c1, C + 2, sizeof c1);
  std::memcpy(&c2, C + 5, sizeof c2);
  f0 = __builtin_shuffle(zero, f0, Ints4{0, 4, 5, 6});
  c0 = __builtin_shuffle(zero, c0, Ints4{0, 4, 5, 6});
  const Lanes4 c[3] = {c0, c1, c2};
  for (int j = 0; j < 3; ++j) {
    Lanes4 tau = ab[0] * (f0 * F[j] + f1 * F[3 + j] + f2 * F[6 + j]);
    tau[1 + j] += ab[1];
    col[j] = __builtin_shuffle(mdx * c[j] - k * tau, zero, Ints4{4, 1, 2, 3});  // lane 0 from zero
  }
}

/// The matrix a force P2G scatters for particle p: the given stress (the implicit update's
/// P(F) F_n^T or its differential, P2GForce::stress) or the model's Kirchhoff stress at F.
template <P2GTerms terms, int dim, class Model, class MatF, class MatC>
FIRN_INLINE Mat<dim> force_matrix(const Model& model, const P2GForce& force, const MatF& F, const MatC& C,
                                  StateIn state, std::size_t p) {
  if constexpr (terms == P2GTerms::force)
    if (force.stress) return Eigen::Map<const Mat<dim>>(force.stress + dim * dim * p);
  return model.kirchhoff(F, C, state);
}

/// MLS P2G of `terms`: node (a,b,c) gets w (base + sum_j d_j col[j]) with base = (m, m v) and
/// col[j] = (0, A e_j), A = m C dx (inertia) - scale vol D^-1 tau dx (force), the MLS affine
/// momentum of Hu et al. 2018, eq. 29 (scale = dt in the explicit step). The force alone is
/// written as the lanes (0, f) at slot force_slot - 1: the slot before the force gets + 0.
/// With both terms the force goes into the momentum (force_slot = 1): the fused explicit kernel.
template <int dim, class Kernel, P2GTerms terms, class Model>
void p2g_mls(const Particles<dim>& P, std::size_t begin, std::size_t end, const Model& model, const P2GForce& force,
             const Grid<dim>& grid, double* local) {
  constexpr int nm = dim * dim, n = Kernel::support;
  constexpr bool with_inertia = terms != P2GTerms::force, with_force = terms != P2GTerms::inertia;
  assert(terms != P2GTerms::inertia_and_force || force.slot == 1);
  const LocalLayout<dim> L(grid);
  const double dx = grid.dx(), inv_dx = grid.inv_dx();
  const double Dinv = Kernel::inertia_inv * inv_dx * inv_dx;
  const double* Fs = P.F.data();
  double* const target = local + (with_inertia ? 0 : force.slot - 1);
  // A model's call to libm (has_split_kirchhoff: Neo-Hookean's ln J) is made for a block of
  // particles before their stencil loops: every SIMD register is caller-saved, and with the
  // call inside, GCC spilled F (16 stores and loads) around it. Measured: see bench/README.md.
  constexpr bool split = with_force && has_split_kirchhoff<Model, dim>::value;
  // 3-D, both terms (the explicit step, whose stress is always the model's own): the affine
  // columns straight from F and C (affine_slots_of_left_cauchy_green).
  constexpr bool split_in_lanes = split && dim == 3 && terms == P2GTerms::inertia_and_force &&
                                  has_kirchhoff_coefficients<Model>::value;
  assert(!split_in_lanes || !force.stress);
  // 3-D snow: the stresses of a block computed kSvdBatch at a time (kirchhoff_batch) before
  // their stencil loops, the padding lanes identities.
  constexpr bool batched = with_force && dim == 3 && has_batched_kirchhoff<Model, dim>::value;
  constexpr std::size_t block = 32;
  static_assert(block % kSvdBatch == 0);
  [[maybe_unused]] double scalars[block];
  [[maybe_unused]] Mat<dim> taus[batched ? block : 1];
  for (std::size_t p = begin; p < end; ++p) {
    if constexpr (split) {
      if ((p - begin) % block == 0 && !force.stress)
        for (std::size_t q = p; q < std::min(end, p + block); ++q)
          scalars[q - p] = model.kirchhoff_scalar(Eigen::Map<const Mat<dim>>(&Fs[nm * q]));
    }
    if constexpr (batched) {
      if ((p - begin) % block == 0 && !force.stress)
        for (std::size_t q0 = p; q0 < std::min(end, p + block); q0 += kSvdBatch) {
          Mat<dim> Fb[kSvdBatch];
          double Jp[kSvdBatch];
          for (std::size_t l = 0; l < std::size_t(kSvdBatch); ++l) {
            const bool real = q0 + l < end;
            Fb[l] = real ? Mat<dim>(Eigen::Map<const Mat<dim>>(&Fs[nm * (q0 + l)])) : Mat<dim>::Identity();
            Jp[l] = real ? P.model_state(q0 + l)[0] : 1.0;
          }
          model.kirchhoff_batch(Fb, Jp, &taus[q0 - p]);
        }
    }
    // The stress first: it may call log/exp (models without the split), and every SIMD register
    // is caller-saved, so the stencil weights are computed after it rather than spilled around
    // the call.
    const Eigen::Map<const Mat<dim>> C(&P.C[nm * p]), F(&Fs[nm * p]);
    Mat<dim> tau;
    if constexpr (split_in_lanes) {
      // tau is never formed: A's columns come straight from F and C (below)
    } else if constexpr (split) {
      tau = force.stress ? force_matrix<terms, dim>(model, force, F, C, P.model_state(p), p)
                         : model.kirchhoff_from(F, scalars[(p - begin) % block]);
    } else if constexpr (batched) {
      tau = force.stress ? force_matrix<terms, dim>(model, force, F, C, P.model_state(p), p) : taus[(p - begin) % block];
    } else if constexpr (with_force) {
      tau = force_matrix<terms, dim>(model, force, F, C, P.model_state(p), p);
    }
    const double m = P.mass[p], vol = P.volume0[p];
    using Stencil =
        std::conditional_t<dim == 3 && std::is_same_v<Kernel, QuadraticBSpline>, QuadraticLanes, Box<dim, Kernel>>;
    const Stencil box(&P.x[dim * p], grid, L);
    // (Built whole, from scalars: lane-by-lane stores read back as a vector stall on store
    // forwarding.)
    Mat<dim> A;
    if constexpr (split_in_lanes) {
      // nor A
    } else if constexpr (terms == P2GTerms::inertia_and_force) {
      A = (m * dx) * C - (force.scale * vol * Dinv * dx) * tau;
    } else if constexpr (with_inertia) {
      A = (m * dx) * C;
    } else {
      A = -(force.scale * vol * Dinv * dx) * tau;
    }
    Slots<dim> base = {};
    if constexpr (with_inertia) {
      const double* v = &P.v[dim * p];
      double mv[dim];
      for (int i = 0; i < dim; ++i) mv[i] = m * v[i];
      base = make_slots<dim>(m, mv);
    }
    Slots<dim> col[3] = {};
    if constexpr (split_in_lanes)
      affine_slots_of_left_cauchy_green(&Fs[nm * p], &P.C[nm * p], model.kirchhoff_coefficients(scalars[(p - begin) % block]),
                                        m * dx, force.scale * vol * Dinv * dx, col);
    else
      for (int j = 0; j < dim; ++j) col[j] = make_slots<dim>(0.0, A.col(j).data());
    // Along a row node a gets w_a X + (w_a d_a) Y with X = w_b w_c (base + d_b col[1] +
    // d_c col[2]) and Y = w_b w_c col[0]: two FMAs. X and Y are built a factor at a time, the
    // parts of a layer c once (Z, U, V), so that a row costs three operations.
    double wd0[n], wd1[n];
    for (int a = 0; a < n; ++a) wd0[a] = box.weight(0, a) * box.offset(0, a), wd1[a] = box.weight(1, a) * box.offset(1, a);
    for (int c = 0; c < Stencil::nz; ++c) {
      const double wc = box.weight(2, c);
      const Slots<dim> Z = wc * (base + box.offset(2, c) * col[2]), U = wc * col[1], V = wc * col[0];
      for (int b = 0; b < n; ++b) {
        double* row = target + box.origin + b * L.stride[1] + (dim == 3 ? c * L.stride[2] : 0);
        const Slots<dim> X = box.weight(1, b) * Z + wd1[b] * U, Y = box.weight(1, b) * V;
        for (int a = 0; a < n; ++a) {
          double* node = row + a * L.stride[0];
          store_slots<dim>(node, load_slots<dim>(node) + box.weight(0, a) * X + wd0[a] * Y);
        }
      }
    }
  }
}

/// The MLS gather's sums as slot values: the momentum part of `v` is sum w v_i, that of b[j]
/// column j of B = sum w v_i (a - fx)^T (the mass part is the weighted node mass, unused).
template <int dim>
struct MlsSums {
  Slots<dim> v, b[3];
};

/// Gather for MLS: v = sum w v_i and B = sum w v_i (a - fx)^T.
template <int dim, class Kernel>
FIRN_INLINE MlsSums<dim> gather_mls(const Box<dim, Kernel>& box, const LocalLayout<dim>& L, const double* local) {
  constexpr int n = Kernel::support;
  double wd0[n], wd1[n];
  for (int a = 0; a < n; ++a) wd0[a] = box.w[0][a] * box.d[0][a], wd1[a] = box.w[1][a] * box.d[1][a];
  // The weights are a tensor product, so the sums are taken a factor at a time: rows (w_a,
  // w_a d_a), then layers (w_b, w_b d_b), then the box (w_c, w_c d_c): three FMAs per row and
  // four per layer instead of the six per row of weighting each row by w_b w_c. Short
  // dependency chains too: one FMA chain over all 27 nodes would make the gather latency-bound.
  // Each sum starts from its first product (a sum from zero costs a move and an FMA).
  MlsSums<dim> g;
  for (int c = 0; c < Box<dim, Kernel>::nz; ++c) {
    Slots<dim> ls, lx, ly;  // the layer's sums over its rows: w_b rs, w_b rx, w_b d_b rs
    for (int b = 0; b < n; ++b) {
      const double* row = local + box.origin + b * L.stride[1] + (dim == 3 ? c * L.stride[2] : 0);
      Slots<dim> rs = box.w[0][0] * load_slots<dim>(row), rx = wd0[0] * load_slots<dim>(row);
      for (int a = 1; a < n; ++a) {
        const Slots<dim> node = load_slots<dim>(row + a * (1 + dim));
        rs += box.w[0][a] * node;
        rx += wd0[a] * node;
      }
      if (b == 0) {
        ls = box.w[1][0] * rs, lx = box.w[1][0] * rx, ly = wd1[0] * rs;
      } else {
        ls += box.w[1][b] * rs, lx += box.w[1][b] * rx, ly += wd1[b] * rs;
      }
    }
    const double wc = box.w[2][c], wdc = wc * box.d[2][c];
    if (c == 0) {
      g.v = wc * ls, g.b[0] = wc * lx, g.b[1] = wc * ly, g.b[2] = wdc * ls;
    } else {
      g.v += wc * ls, g.b[0] += wc * lx, g.b[1] += wc * ly, g.b[2] += wdc * ls;
    }
  }
  return g;
}

/// 3-D MLS: C_new = s B (s = D^-1 dx) and F_new = (I + dt C_new) F, one column at a time in
/// SIMD slots (lanes 1..3; lane 0 carries the gathered mass and is never stored), written to
/// the particle's C and F (column-major, 9 doubles each). The scalar loops of the reference
/// path store 18 doubles one by one, and GCC shuffled their Eigen 3x3 values through the
/// stack. Columns 1 and 2 are stored whole from one double before them (their lane 0 lands on
/// the previous column's last entry), column 2 first, so that every such lane is overwritten
/// by the right value; column 0 has no double of its own before it: stored lane by lane.
FIRN_INLINE void mls_update_store(const MlsSums<3>& g, double s, double dt, double* C, double* F) {
  const Lanes4 c0 = s * g.b[0], c1 = s * g.b[1], c2 = s * g.b[2];
  const Lanes4 d0 = dt * c0, d1 = dt * c1, d2 = dt * c2;
  Lanes4 f1, f2;
  std::memcpy(&f1, F + 2, sizeof f1);
  std::memcpy(&f2, F + 5, sizeof f2);
  const Lanes4 f0 = {0, F[0], F[1], F[2]};
  // F_new(:, j) = F(:, j) + sum_k dt C_new(:, k) F(k, j)
  const Lanes4 n0 = f0 + (d0 * F[0] + d1 * F[1] + d2 * F[2]);
  const Lanes4 n1 = f1 + (d0 * F[3] + d1 * F[4] + d2 * F[5]);
  const Lanes4 n2 = f2 + (d0 * F[6] + d1 * F[7] + d2 * F[8]);
  std::memcpy(F + 5, &n2, sizeof n2);
  std::memcpy(F + 2, &n1, sizeof n1);
  for (int i = 0; i < 3; ++i) F[i] = n0[1 + i];
  std::memcpy(C + 5, &c2, sizeof c2);
  std::memcpy(C + 2, &c1, sizeof c1);
  for (int i = 0; i < 3; ++i) C[i] = c0[1 + i];
}

/// PIC / APIC / FLIP P2G of `terms`, and MLS's scalar reference (p2g_mls is its fast path).
/// Node momentum: w (m v + A (a - fx)) with the affine term A = m C dx (APIC, MLS; zero for
/// PIC and FLIP); force: f_i = -vol tau q_i with the scheme's weight gradient q_i
/// (for_each_gradient_weight: grad w_i, or MLS's D^-1 w_i (x_i - x_p)), written as scale f_i at
/// force.slot (the explicit step: scale = dt, and into the momentum (slot 1) unless FLIP, which
/// keeps it apart: it needs the grid velocity before and after the update).
template <int dim, class Kernel, Transfer scheme, P2GTerms terms, class Model>
void p2g_run(const Particles<dim>& P, std::size_t begin, std::size_t end, const Model& model, const P2GForce& force,
             const Grid<dim>& grid, double* local) {
  constexpr int nm = dim * dim;
  constexpr bool mls = scheme == Transfer::mls;
  constexpr bool affine = scheme == Transfer::apic || mls;
  constexpr bool inertia_term = terms != P2GTerms::force, with_force = terms != P2GTerms::inertia;
  const bool into_momentum = inertia_term && with_force && force.slot == 1;  // one sum per node value
  const LocalLayout<dim> L(grid);
  const double dx = grid.dx(), inv_dx = grid.inv_dx();
  // grad w is in grid units (divide by dx); MLS's D^-1 (x_i - x_p) is D^-1 dx (a - fx).
  const double gradient_scale = mls ? Kernel::inertia_inv * inv_dx : inv_dx;
  const double* Fs = P.F.data();
  for (std::size_t p = begin; p < end; ++p) {
    const Box<dim, Kernel> box(&P.x[dim * p], grid, L);
    const Eigen::Map<const Vec<dim>> v(&P.v[dim * p]);
    const Eigen::Map<const Mat<dim>> C(&P.C[nm * p]), F(&Fs[nm * p]);
    const double m = P.mass[p], vol = P.volume0[p];
    Mat<dim> tau = Mat<dim>::Zero();
    if constexpr (with_force) tau = force_matrix<terms, dim>(model, force, F, C, P.model_state(p), p);

    Mat<dim> A = Mat<dim>::Zero();
    if constexpr (affine) A = m * C * dx;
    const Mat<dim> G = (-force.scale * vol * gradient_scale) * tau;
    double q[dim], Ad[dim][3] = {}, Gd[dim][3] = {};
    for (int i = 0; i < dim; ++i) {
      q[i] = m * v[i];
      for (int j = 0; j < dim; ++j) Ad[i][j] = A(i, j), Gd[i][j] = G(i, j);
    }
    for (int c = 0; c < Box<dim, Kernel>::nz; ++c)
      for (int b = 0; b < Box<dim, Kernel>::n; ++b) {
        const double wbc = box.w[1][b] * box.w[2][c];
        double* row = local + box.origin + b * L.stride[1] + (dim == 3 ? c * L.stride[2] : 0);
        double qbc[dim];  // momentum terms constant along the row
        for (int i = 0; i < dim; ++i) qbc[i] = q[i] + (affine ? Ad[i][1] * box.d[1][b] + Ad[i][2] * box.d[2][c] : 0.0);
        for (int a = 0; a < Box<dim, Kernel>::n; ++a) {
          double* node = row + a * L.stride[0];
          const double wt = box.w[0][a] * wbc;
          if constexpr (inertia_term) node[0] += wt * m;
          const double grad[3] = {mls ? wt * box.d[0][a] : box.dw[0][a] * wbc,
                                  mls ? wt * box.d[1][b] : box.w[0][a] * box.dw[1][b] * box.w[2][c],
                                  mls ? wt * box.d[2][c] : box.w[0][a] * box.w[1][b] * box.dw[2][c]};
          for (int i = 0; i < dim; ++i) {
            double mom = inertia_term ? wt * (qbc[i] + (affine ? Ad[i][0] * box.d[0][a] : 0.0)) : 0.0;
            double f = 0;
            if constexpr (with_force)
              for (int j = 0; j < dim; ++j) f += Gd[i][j] * grad[j];
            if (into_momentum) {
              mom += f;
            } else if constexpr (with_force) {
              node[force.slot + i] += f;
            }
            if constexpr (inertia_term) node[1 + i] += mom;
          }
        }
      }
  }
}

/// The PIC / APIC / FLIP gather's sums as slot values (momentum parts, as MlsSums): v = sum w
/// v_i, g[j] = sum v_i dw_i/dx_j (the kernel gradient, in grid units), b[j] = APIC's
/// sum w v_i (a - fx)_j, and FLIP's old velocity sum w v_old,i (node slots 1 + dim ..).
template <int dim>
struct GradientSums {
  Slots<dim> v, g[3], b[3], old;
};

/// Gather for PIC / APIC / FLIP, factored like gather_mls: rows, then layers, then the box;
/// the kernel gradient is the tensor product with one factor differentiated (dw_a w_b w_c,
/// w_a dw_b w_c, w_a w_b dw_c).
template <int dim, class Kernel, Transfer scheme>
FIRN_INLINE GradientSums<dim> gather_gradient(const Box<dim, Kernel>& box, const LocalLayout<dim>& L,
                                              const double* local) {
  constexpr int n = Kernel::support;
  constexpr bool apic = scheme == Transfer::apic, flip = scheme == Transfer::flip;
  double wd0[n], wd1[n];
  for (int a = 0; a < n; ++a) wd0[a] = box.w[0][a] * box.d[0][a], wd1[a] = box.w[1][a] * box.d[1][a];
  GradientSums<dim> s = {};
  for (int c = 0; c < Box<dim, Kernel>::nz; ++c) {
    // The layer's sums over its rows.
    Slots<dim> ls = {}, lgx = {}, lgy = {}, lx = {}, ly = {}, lo = {};
    for (int b = 0; b < n; ++b) {
      const double* row = local + box.origin + b * L.stride[1] + (dim == 3 ? c * L.stride[2] : 0);
      Slots<dim> rs = {}, rd = {}, rx = {}, ro = {};
      for (int a = 0; a < n; ++a) {
        const Slots<dim> node = load_slots<dim>(row + a * L.stride[0]);
        rs += box.w[0][a] * node;
        rd += box.dw[0][a] * node;
        if constexpr (apic) rx += wd0[a] * node;
        if constexpr (flip) ro += box.w[0][a] * load_slots<dim>(row + a * L.stride[0] + dim);  // momentum part: slots 1 + dim ..
      }
      ls += box.w[1][b] * rs;
      lgx += box.w[1][b] * rd;
      lgy += box.dw[1][b] * rs;
      if constexpr (apic) lx += box.w[1][b] * rx, ly += wd1[b] * rs;
      if constexpr (flip) lo += box.w[1][b] * ro;
    }
    const double wc = box.w[2][c];
    s.v += wc * ls;
    s.g[0] += wc * lgx;
    s.g[1] += wc * lgy;
    s.g[2] += box.dw[2][c] * ls;
    if constexpr (apic) s.b[0] += wc * lx, s.b[1] += wc * ly, s.b[2] += (wc * box.d[2][c]) * ls;
    if constexpr (flip) s.old += wc * lo;
  }
  return s;
}

/// The particles of a G2P run whose return mapping is deferred to the model's batch
/// (project_batch: snow and sand in 3-D on the fast path), after their trial F was stored,
/// kSvdBatch at a time. A model with within_bounds_batch (snow) has every particle tested first,
/// a batch at a time on the Gram matrices of the trial F (branch-free), and only those outside
/// are queued; otherwise (sand, whose test is its strain) every particle is.
template <class Model>
struct DeferredProjections {
  static constexpr bool tested = detail::has_batched_bounds<Model>::value;
  [[maybe_unused]] GramBatch gram;
  std::size_t candidate[kSvdBatch];
  double* candidate_state[kSvdBatch];
  int candidates = 0;
  std::size_t particle[kSvdBatch];
  double* state[kSvdBatch];
  int count = 0;

  /// Particle p, its trial F (already stored in F_all) and its state.
  void add(std::size_t p, const Mat<3>& F, double* s, const Model& model, double* F_all, double dt,
           G2PReport& report) {
    if constexpr (tested) {
      gram.set(candidates, F);
      candidate[candidates] = p;
      candidate_state[candidates++] = s;
      if (candidates == kSvdBatch) test(model, F_all, dt, report);
    } else {
      (void)F;
      queue(p, s, model, F_all, dt, report);
    }
  }

  /// The candidates' test (padded with identities, which are inside); those outside queued.
  void test(const Model& model, double* F_all, double dt, G2PReport& report) {
    if (candidates == 0) return;
    for (int l = candidates; l < kSvdBatch; ++l) gram.set(l, Mat<3>::Identity());
    bool inside[kSvdBatch];
    model.within_bounds_batch(gram, inside);
    for (int l = 0; l < candidates; ++l)
      if (!inside[l]) queue(candidate[l], candidate_state[l], model, F_all, dt, report);
    candidates = 0;
  }

  void queue(std::size_t p, double* s, const Model& model, double* F_all, double dt, G2PReport& report) {
    particle[count] = p;
    state[count++] = s;
    if (count == kSvdBatch) project(model, F_all, dt, report);
  }

  /// The queue's return mapping (padded with identities in a fresh state, left as they are), F
  /// stored back, the particles whose first state slot changed counted as yielded.
  void project(const Model& model, double* F_all, double dt, G2PReport& report) {
    if (count == 0) return;
    Mat<3> F[kSvdBatch];
    constexpr int padding_width = 4;  // doubles of state of a padding lane (snow 1, sand 1-2)
    assert(state_width(model) <= padding_width);
    double before[kSvdBatch], padding[kSvdBatch][padding_width];
    double* s[kSvdBatch];
    for (int l = 0; l < kSvdBatch; ++l) {
      if (l < count) {
        F[l] = Eigen::Map<const Mat<3>>(F_all + 9 * particle[l]);
        s[l] = state[l];
        before[l] = *state[l];
      } else {
        F[l].setIdentity();
        initial_state(model, padding[l]);
        s[l] = padding[l];
      }
    }
    model.project_batch(F, s, dt);
    for (int l = 0; l < count; ++l) {
      Eigen::Map<Mat<3>>(F_all + 9 * particle[l]) = F[l];
      report.yielded += *state[l] != before[l];
    }
    count = 0;
  }

  /// The end of the run: what is still waiting, tested and projected.
  void finish(const Model& model, double* F_all, double dt, G2PReport& report) {
    if constexpr (tested) test(model, F_all, dt, report);
    project(model, F_all, dt, report);
  }
};

/// G2P of particles [begin, end). `fast`: the SIMD gathers (gather_mls, gather_gradient) and,
/// for MLS in 3-D, the SIMD F update and stores (mls_update_store); otherwise (the reference)
/// the scalar loops, one node and one component at a time.
template <int dim, class Kernel, Transfer scheme, bool fast, class Model>
void g2p_run(const double* local, const Grid<dim>& grid, const Model& model, double dt, double flip_blend,
             const Vec<dim>& lower, const Vec<dim>& upper, unsigned open_faces, Particles<dim>& P, std::size_t begin,
             std::size_t end, G2PReport& report) {
  constexpr int nm = dim * dim;
  constexpr bool simd_update = fast && dim == 3 && scheme == Transfer::mls;  // C and F computed and stored by mls_update_store
  const LocalLayout<dim> L(grid);
  const double dx = grid.dx(), inv_dx = grid.inv_dx();
  const double Dinv = Kernel::inertia_inv * inv_dx * inv_dx;
  double max_speed2 = report.max_speed * report.max_speed;
  const NodeBox& owned = grid.owned();
  // The clamp: the domain, but no bound at an open face (a particle past it leaves the domain).
  Vec<dim> clamp_lower = lower, clamp_upper = upper;
  for (int d = 0; d < dim; ++d) {
    if (open_faces & (1u << (2 * d))) clamp_lower[d] = -std::numeric_limits<double>::infinity();
    if (open_faces & (1u << (2 * d + 1))) clamp_upper[d] = std::numeric_limits<double>::infinity();
  }
  // 3-D snow and sand on the fast path: the return mappings batched (DeferredProjections), not
  // one SVD or strain series per particle.
  constexpr bool batched_projection = fast && dim == 3 && detail::has_batched_projection<Model, dim>::value;
  [[maybe_unused]] DeferredProjections<Model> deferred;
  // A block at a time: first every particle's gather, update and stores, then the block's
  // health checks and ownership tests on the stored fields. With the checks in the same loop,
  // each particle's chain (gather, F update, the read-back of F, the tests) was longer than the
  // core keeps in flight, and the next particle's gather waited for it (measured: G2P 12 %
  // faster apart, bench/README.md). The order of the reports and of the deferred projections
  // is the particles' order either way.
  constexpr std::size_t block = 32;
  double speed2_of[block], grid_speed2_of[block];
  for (std::size_t first = begin; first < end; first += block) {
    const std::size_t last = std::min(end, first + block);
    for (std::size_t p = first; p < last; ++p) {
      const Eigen::Map<const Vec<dim>> x(&P.x[dim * p]), v(&P.v[dim * p]);

      // Gather from the stencil: v = sum w v_i, B = sum w v_i (a - fx)^T, grad v = sum v_i grad w^T
      // (and for FLIP the old velocity). Plain arrays keep the accumulators in registers.
      const Box<dim, Kernel> box(x.data(), grid, L);
      Vec<dim> v_grid, v_old = Vec<dim>::Zero();
      Mat<dim> B = Mat<dim>::Zero(), grad_v = Mat<dim>::Zero();
      [[maybe_unused]] MlsSums<dim> sums;
      if constexpr (fast && scheme == Transfer::mls) {
        sums = gather_mls<dim, Kernel>(box, L, local);
        for (int i = 0; i < dim; ++i) {
          v_grid[i] = momentum<dim>(sums.v, i);
          if constexpr (!simd_update)
            for (int j = 0; j < dim; ++j) B(i, j) = momentum<dim>(sums.b[j], i);
        }
      } else if constexpr (fast) {
        const GradientSums<dim> g = gather_gradient<dim, Kernel, scheme>(box, L, local);
        for (int i = 0; i < dim; ++i) {
          v_grid[i] = momentum<dim>(g.v, i);
          if constexpr (scheme == Transfer::flip) v_old[i] = momentum<dim>(g.old, i);
          for (int j = 0; j < dim; ++j) {
            grad_v(i, j) = momentum<dim>(g.g[j], i);
            if constexpr (scheme == Transfer::apic) B(i, j) = momentum<dim>(g.b[j], i);
          }
        }
      } else {
        // v = sum w v_i, B = sum w v_i (a - fx)^T (APIC, MLS), grad v = sum v_i grad w^T (all but
        // MLS, whose velocity gradient is its affine matrix), FLIP: old velocity.
        constexpr bool with_B = scheme == Transfer::apic || scheme == Transfer::mls;
        constexpr bool with_grad = scheme != Transfer::mls;
        double vg[dim] = {}, vo[dim] = {}, Bs[dim][dim] = {}, Gs[dim][dim] = {};
        for (int c = 0; c < box.nz; ++c)
          for (int b = 0; b < box.n; ++b) {
            const double wbc = box.w[1][b] * box.w[2][c];
            const double* row = local + box.origin + b * L.stride[1] + (dim == 3 ? c * L.stride[2] : 0);
            for (int a = 0; a < box.n; ++a) {
              const double* node = row + a * L.stride[0];
              const double wt = box.w[0][a] * wbc;
              const double off[3] = {box.d[0][a], box.d[1][b], box.d[2][c]};
              const double grad[3] = {box.dw[0][a] * wbc, box.w[0][a] * box.dw[1][b] * box.w[2][c],
                                      box.w[0][a] * box.w[1][b] * box.dw[2][c]};
              for (int i = 0; i < dim; ++i) {
                const double wv = wt * node[1 + i];
                vg[i] += wv;
                if constexpr (scheme == Transfer::flip) vo[i] += wt * node[1 + dim + i];
                for (int j = 0; j < dim; ++j) {
                  if constexpr (with_B) Bs[i][j] += wv * off[j];
                  if constexpr (with_grad) Gs[i][j] += node[1 + i] * grad[j];
                }
              }
            }
          }
        for (int i = 0; i < dim; ++i) {
          v_grid[i] = vg[i];
          v_old[i] = vo[i];
          for (int j = 0; j < dim; ++j) B(i, j) = Bs[i][j], grad_v(i, j) = Gs[i][j];
        }
      }
      // Work on local copies and store each field once: the particle arrays may alias as far as
      // the compiler knows, which would otherwise force a reload after every store.
      // (Element loops: GCC called Eigen's scalar * 3x3 assignment out of line.)
      Mat<dim> C_new, F_new;
      if constexpr (simd_update) {
        mls_update_store(sums, Dinv * dx, dt, &P.C[nm * p], &P.F[nm * p]);
        F_new = Eigen::Map<const Mat<dim>>(&P.F[nm * p]);  // for the return mapping
      } else {
        if constexpr (scheme == Transfer::mls || scheme == Transfer::apic)
          for (int k = 0; k < nm; ++k) C_new.data()[k] = (Dinv * dx) * B.data()[k];
        if constexpr (scheme == Transfer::mls) {
          grad_v = C_new;  // MLS uses the affine matrix as the velocity gradient (Hu et al. 2018)
        } else {
          grad_v *= inv_dx;
          if constexpr (scheme != Transfer::apic) C_new = grad_v;  // kept for viscosity, not transferred
        }
        // F <- (I + dt grad v) F, written out: Eigen's generic 3x3 product on Maps costs twice as much.
        const double* Fo = &P.F[nm * p];
        for (int j = 0; j < dim; ++j)
          for (int i = 0; i < dim; ++i) {
            double sum = 0;
            for (int k = 0; k < dim; ++k) sum += grad_v(i, k) * Fo[k + j * dim];
            F_new(i, j) = Fo[i + j * dim] + dt * sum;
          }
      }
      Vec<dim> v_new = v_grid;
      if constexpr (scheme == Transfer::flip) v_new = flip_blend * (Vec<dim>(v) + v_grid - v_old) + (1 - flip_blend) * v_grid;
      if constexpr (batched_projection) {
        // The return mapping waits for a batch (below, after F is stored); the checks look at the
        // trial F, which the mapping keeps finite and J > 0.
      } else if constexpr (detail::has_state<Model>::value) {
        // A return mapping that yields changes the plastic state (its first slot): counted.
        const StateOut state = P.model_state(p);
        const double plastic = state[0];
        project(model, F_new, state, dt);
        report.yielded += state[0] != plastic;
      } else {
        project(model, F_new, P.model_state(p), dt);
      }
      const Vec<dim> x_new = (Vec<dim>(x) + dt * v_grid).cwiseMax(clamp_lower).cwiseMin(clamp_upper);

      speed2_of[p - first] = v_new.squaredNorm();
      grid_speed2_of[p - first] = v_grid.squaredNorm();
      for (int i = 0; i < dim; ++i) {
        P.x[dim * p + i] = x_new[i];
        P.v[dim * p + i] = v_new[i];
      }
      if constexpr (!simd_update) {
        for (int k = 0; k < nm; ++k) {
          P.C[nm * p + k] = C_new.data()[k];
          P.F[nm * p + k] = F_new.data()[k];
        }
      } else if constexpr (detail::has_project<Model, dim>::value || detail::has_timed_project<Model, dim>::value) {
        for (int k = 0; k < nm; ++k) P.F[nm * p + k] = F_new.data()[k];  // the return mapping's F
      }
    }
    for (std::size_t p = first; p < last; ++p) {
      const Mat<dim> F_new = Eigen::Map<const Mat<dim>>(&P.F[nm * p]);  // after the return mapping, or the trial F (batched)
      const Eigen::Map<const Vec<dim>> x_new(&P.x[dim * p]);
      const double speed2 = speed2_of[p - first];
      // One branch for every health check (rarely taken): finiteness of v and F, the CFL
      // condition on the displacement, and no inversion for models that cannot take it.
      const bool finite = std::isfinite(speed2 + F_new.sum());
      const bool cfl = grid_speed2_of[p - first] * dt * dt <= dx * dx;
      const bool inverted = !Model::allows_inversion && !(F_new.determinant() > 0);
      if (!(finite && cfl && !inverted) && report.bad_particle == G2PReport::none) {
        report.bad_particle = p;
        report.problem = !finite ? "velocity or deformation gradient is not finite"
                         : !cfl  ? "moved more than one cell in a step (CFL condition violated)"
                                 : "deformation gradient inverted (J <= 0)";
      }
      max_speed2 = std::max(max_speed2, speed2);
      // Walls are impenetrable (x_new is clamped into the domain): a particle leaves it only
      // through an open face, and is then removed before anything uses its stencil again.
      bool outside = false;
      if (open_faces)
        for (int d = 0; d < dim; ++d) outside = outside || !(x_new[d] >= lower[d] && x_new[d] <= upper[d]);
      if (outside)
        report.left_domain.push_back(p);
      else if (!owned.contains(grid.template owner_node<Kernel>(x_new.data())))
        report.left_owned.push_back(p);
      if constexpr (batched_projection) deferred.add(p, F_new, &P.model_state(p)[0], model, P.F.data(), dt, report);
    }
  }
  if constexpr (batched_projection) deferred.finish(model, P.F.data(), dt, report);
  report.max_speed = std::sqrt(max_speed2);
}

/// Visit a particle's stencil nodes with the weight gradient q_i the scheme's G2P uses for the
/// velocity gradient (grad v = sum_i v_i q_i^T): MLS's consistent D^-1 w_i (x_i - x_p)
/// (Hu et al. 2018), otherwise the kernel gradient grad w_i. f(offset of the node in the
/// ghosted local array, in doubles; q). The implicit update's gathers and scatters use it, so
/// that its energy, gradient and Hessian agree with each other and with the explicit step.
template <int dim, class Kernel, Transfer scheme, class F>
FIRN_INLINE void for_each_gradient_weight(const Box<dim, Kernel>& box, const LocalLayout<dim>& L, double inv_dx,
                                          F&& f) {
  constexpr int n = Kernel::support;
  for (int c = 0; c < Box<dim, Kernel>::nz; ++c)
    for (int b = 0; b < n; ++b)
      for (int a = 0; a < n; ++a) {
        const std::ptrdiff_t offset = box.origin + a * L.stride[0] + b * L.stride[1] + (dim == 3 ? c * L.stride[2] : 0);
        Vec<dim> q;
        if constexpr (scheme == Transfer::mls) {
          const double w = box.w[0][a] * box.w[1][b] * box.w[2][c], s = Kernel::inertia_inv * inv_dx * w;
          q[0] = s * box.d[0][a];
          q[1] = s * box.d[1][b];
          if constexpr (dim == 3) q[2] = s * box.d[2][c];
        } else {
          q[0] = inv_dx * box.dw[0][a] * box.w[1][b] * box.w[2][c];
          q[1] = inv_dx * box.w[0][a] * box.dw[1][b] * box.w[2][c];
          if constexpr (dim == 3) q[2] = inv_dx * box.w[0][a] * box.w[1][b] * box.dw[2][c];
        }
        f(offset, q);
      }
}

/// `fast`: MLS's SIMD kernel p2g_mls, else the scalar loops of p2g_run (the reference).
template <int dim, class Kernel, Transfer scheme, P2GTerms terms, bool fast>
void p2g_scheme(const Particles<dim>& P, const std::vector<Material<dim>>& materials, const P2GForce& force,
                const Grid<dim>& grid, double* local) {
  for_each_material_run(P, materials, [&](std::size_t b, std::size_t e, const auto& model) {
    if constexpr (scheme == Transfer::mls && fast)
      p2g_mls<dim, Kernel, terms>(P, b, e, model, force, grid, local);
    else
      p2g_run<dim, Kernel, scheme, terms>(P, b, e, model, force, grid, local);
  });
}

template <int dim, P2GTerms terms>
void p2g_terms(const Particles<dim>& P, const std::vector<Material<dim>>& materials, const TransferSettings& settings,
               const P2GForce& force, const Grid<dim>& grid, double* local) {
  with_spline(grid.spline(), [&](auto kernel) {
    using K = decltype(kernel);
    switch (settings.scheme) {
      case Transfer::mls:
        if (settings.reference) return p2g_scheme<dim, K, Transfer::mls, terms, false>(P, materials, force, grid, local);
        return p2g_scheme<dim, K, Transfer::mls, terms, true>(P, materials, force, grid, local);
      case Transfer::apic: return p2g_scheme<dim, K, Transfer::apic, terms, false>(P, materials, force, grid, local);
      case Transfer::pic: return p2g_scheme<dim, K, Transfer::pic, terms, false>(P, materials, force, grid, local);
      case Transfer::flip: return p2g_scheme<dim, K, Transfer::flip, terms, false>(P, materials, force, grid, local);
    }
  });
}

template <int dim, class Kernel, Transfer scheme, bool fast>
G2PReport g2p_scheme(const double* local, const Grid<dim>& grid, const std::vector<Material<dim>>& materials,
                     double dt, double blend, const Vec<dim>& lower, const Vec<dim>& upper, unsigned open_faces,
                     Particles<dim>& P) {
  G2PReport report;
  for_each_material_run(P, materials, [&](std::size_t b, std::size_t e, const auto& model) {
    g2p_run<dim, Kernel, scheme, fast>(local, grid, model, dt, blend, lower, upper, open_faces, P, b, e, report);
  });
  return report;
}

}  // namespace
}  // namespace firn
