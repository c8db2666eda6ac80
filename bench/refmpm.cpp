// refmpm: Firn's speed yardstick, a plain serial 3-D MLS-MPM loop.
//
// It shows what one core does on the benchmark problem with the simplest code that is still
// compiled well (bench/run_bench.py builds it with g++ -O3 -march=native -std=c++17): one file,
// no MPI, no threads, no I/O. It is not part of Firn and shares no code with it; it is also a
// short read for newcomers: the whole method is the three loops of step().
//
// Usage: refmpm [MODEL [N_GRID [STEPS]]]   MODEL = fluid | neohookean   (defaults: fluid 64 50)
//
// Problem (Firn's copy of it is bench/neohookean_cube.toml):
//   - unit box of N_GRID^3 cells (dx = 1 / N_GRID), grid nodes 0..N_GRID on every axis;
//   - a cube of side 0.5 (0.25 to 0.75 on every axis), 8 particles per cell (2 x 2 x 2 at the
//     quarter points), rho = 1000 kg/m^3, particle volume dx^3 / 8;
//   - gravity -9.8 m/s^2 on y; sticky walls: the velocity of the 3 outermost node layers on each
//     side is set to zero;
//   - neohookean: E = 1e5 Pa, nu = 0.3; fluid: bulk modulus K = 1e5 Pa (weakly compressible);
//   - fixed dt = 0.3 dx / c, c the P-wave speed sqrt((lambda + 2 mu) / rho) (fluid: sqrt(K / rho)).
//
// Method (MLS-MPM, Hu et al. 2018, "A moving least squares material point method with
// displacement discontinuity and two-way rigid body coupling"), per step:
//   P2G   every particle p scatters to the 3 x 3 x 3 nodes i around it, with quadratic B-spline
//         weights w_ip and d = x_i - x_p:
//           m_i  += w_ip m_p
//           mv_i += w_ip (m_p v_p + A_p d),   A_p = -dt V_p (4 / dx^2) tau_p + m_p C_p
//         (tau_p the Kirchhoff stress, C_p the affine velocity matrix of APIC)
//   grid  v_i = mv_i / m_i + dt g, then the sticky walls
//   G2P   v_p = sum_i w_ip v_i,  C_p = (4 / dx^2) sum_i w_ip v_i d^T,  x_p += dt v_p,
//         neohookean: F_p = (I + dt C_p) F_p;  fluid: J_p *= 1 + dt trace(C_p)
//
// Output (bench/run_bench.py reads `particles=` and `particle_steps_per_s=`):
//   model=neohookean grid=64^3 particles=262144 steps=30 dt=4.040e-04 wall=1.234s
//   momentum_y=... ymin=...           total y momentum and lowest particle after the last step
//   particle_steps_per_s=...          particles * steps / seconds of the stepping loop alone
//
// The arithmetic follows the formulas above term by term, in the order a straightforward loop
// evaluates them. Keep it that way: a yardstick is only useful if anyone can check it line by line.
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

namespace {

using Vec3 = std::array<double, 3>;
using Mat3 = std::array<double, 9>;  // row-major: M[3 * row + column]

enum class Model { fluid, neohookean };

struct Params {
  Model model;
  int n;                  // cells per axis
  double dx, inv_dx, dt;
  double vol, mass;       // per particle
  double mu, lambda;      // Neo-Hookean Lame parameters
  double K;               // fluid bulk modulus
};

Params make_params(Model model, int n) {
  Params p{};
  p.model = model;
  p.n = n;
  p.dx = 1.0 / n;
  p.inv_dx = n;
  const double rho = 1000, E = 1e5, nu = 0.3;
  p.mu = E / (2 * (1 + nu));
  p.lambda = E * nu / ((1 + nu) * (1 - 2 * nu));
  p.K = 1e5;
  const double c = std::sqrt((model == Model::neohookean ? p.lambda + 2 * p.mu : p.K) / rho);
  p.dt = 0.3 * p.dx / c;
  p.vol = p.dx * p.dx * p.dx / 8;  // 8 particles per cell
  p.mass = rho * p.vol;
  return p;
}

// Particle state, one array entry per particle.
struct Particles {
  std::vector<Vec3> x, v;
  std::vector<Mat3> C;   // APIC affine velocity
  std::vector<Mat3> F;   // deformation gradient (neohookean)
  std::vector<double> J; // volume ratio (fluid)
  size_t size() const { return x.size(); }
};

// The cube [n/4, n/4 + n/2)^3 cells, particles at the 8 quarter points of every cell.
Particles make_cube(const Params& p) {
  Particles P;
  const int lo = p.n / 4, hi = lo + p.n / 2;
  for (int i = lo; i < hi; ++i)
    for (int j = lo; j < hi; ++j)
      for (int k = lo; k < hi; ++k)
        for (int s = 0; s < 8; ++s)
          P.x.push_back({(i + 0.25 + 0.5 * (s & 1)) * p.dx, (j + 0.25 + 0.5 * ((s >> 1) & 1)) * p.dx,
                         (k + 0.25 + 0.5 * ((s >> 2) & 1)) * p.dx});
  const size_t np = P.x.size();
  P.v.assign(np, Vec3{0, 0, 0});
  P.C.assign(np, Mat3{0, 0, 0, 0, 0, 0, 0, 0, 0});
  P.F.assign(np, Mat3{1, 0, 0, 0, 1, 0, 0, 0, 1});
  P.J.assign(np, 1.0);
  return P;
}

// One grid node: momentum (mv) during P2G, velocity after the grid update; and mass.
struct Node {
  Vec3 mv;
  double m;
};

struct Grid {
  int n1;  // nodes per axis (cells + 1)
  std::vector<Node> nodes;
  explicit Grid(int n) : n1(n + 1), nodes(size_t(n1) * n1 * n1) {}
  Node& at(int i, int j, int k) { return nodes[(size_t(i) * n1 + j) * n1 + k]; }
  void clear() { std::fill(nodes.begin(), nodes.end(), Node{{0, 0, 0}, 0}); }
};

// Quadratic B-spline stencil of a particle: the lowest of its 3 x 3 x 3 nodes, the particle's
// position relative to that node in cells (fx, in [0.5, 1.5)), and the 1-D weights per axis.
struct Stencil {
  int base[3];
  double fx[3];
  double w[3][3];
};

Stencil stencil(const Vec3& x, double inv_dx) {
  Stencil s;
  for (int d = 0; d < 3; ++d) {
    s.base[d] = int(x[d] * inv_dx - 0.5);
    const double f = x[d] * inv_dx - s.base[d];
    s.fx[d] = f;
    s.w[d][0] = 0.5 * (1.5 - f) * (1.5 - f);
    s.w[d][1] = 0.75 - (f - 1) * (f - 1);
    s.w[d][2] = 0.5 * (f - 0.5) * (f - 0.5);
  }
  return s;
}

// Kirchhoff stress tau = P F^T.
Mat3 kirchhoff_stress(const Params& p, const Mat3& F, double J) {
  Mat3 tau{};
  if (p.model == Model::neohookean) {
    // tau = mu (F F^T - I) + lambda ln(det F) I
    const double detF = F[0] * (F[4] * F[8] - F[5] * F[7]) - F[1] * (F[3] * F[8] - F[5] * F[6]) +
                        F[2] * (F[3] * F[7] - F[4] * F[6]);
    const double log_J = std::log(detF);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        tau[3 * i + j] = p.mu * (F[3 * i] * F[3 * j] + F[3 * i + 1] * F[3 * j + 1] + F[3 * i + 2] * F[3 * j + 2]);
    for (int i = 0; i < 3; ++i) tau[4 * i] += -p.mu + p.lambda * log_J;
  } else {
    // Equation of state p = K (1 - 1/J); tau = -p J I.
    const double pressure = p.K * (1 - 1 / J);
    for (int i = 0; i < 3; ++i) tau[4 * i] = -pressure * J;
  }
  return tau;
}

Mat3 matmul(const Mat3& A, const Mat3& B) {
  Mat3 AB;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      AB[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
  return AB;
}

void particles_to_grid(const Params& p, const Particles& P, Grid& grid) {
  grid.clear();
  // -dt V_p 4 / dx^2: the stress part of the MLS affine matrix A_p.
  const double stress_scale = -p.dt * p.vol * 4 * p.inv_dx * p.inv_dx;
  for (size_t q = 0; q < P.size(); ++q) {
    const Stencil s = stencil(P.x[q], p.inv_dx);
    const Mat3 tau = kirchhoff_stress(p, P.F[q], P.J[q]);
    Mat3 A;
    for (int i = 0; i < 9; ++i) A[i] = stress_scale * tau[i] + p.mass * P.C[q][i];
    const Vec3& v = P.v[q];
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        for (int c = 0; c < 3; ++c) {
          const double w = s.w[0][a] * s.w[1][b] * s.w[2][c];
          const double d[3] = {(a - s.fx[0]) * p.dx, (b - s.fx[1]) * p.dx, (c - s.fx[2]) * p.dx};  // x_i - x_p
          Node& node = grid.at(s.base[0] + a, s.base[1] + b, s.base[2] + c);
          for (int e = 0; e < 3; ++e)
            node.mv[e] += w * (p.mass * v[e] + A[3 * e] * d[0] + A[3 * e + 1] * d[1] + A[3 * e + 2] * d[2]);
          node.m += w * p.mass;
        }
  }
}

void update_grid(const Params& p, Grid& grid) {
  const int n = p.n;
  for (int i = 0; i <= n; ++i)
    for (int j = 0; j <= n; ++j)
      for (int k = 0; k <= n; ++k) {
        Node& node = grid.at(i, j, k);
        if (node.m <= 0) continue;
        for (int e = 0; e < 3; ++e) node.mv[e] /= node.m;  // momentum -> velocity
        node.mv[1] -= p.dt * 9.8;                           // gravity
        const bool wall = i < 3 || i > n - 3 || j < 3 || j > n - 3 || k < 3 || k > n - 3;
        if (wall) node.mv = {0, 0, 0};                      // sticky
      }
}

void grid_to_particles(const Params& p, Particles& P, Grid& grid) {
  const double apic_scale = 4 * p.inv_dx * p.inv_dx;  // 4 / dx^2 (quadratic B-spline D_p^-1)
  for (size_t q = 0; q < P.size(); ++q) {
    const Stencil s = stencil(P.x[q], p.inv_dx);
    Vec3 v{0, 0, 0};
    Mat3 C{0, 0, 0, 0, 0, 0, 0, 0, 0};
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        for (int c = 0; c < 3; ++c) {
          const double w = s.w[0][a] * s.w[1][b] * s.w[2][c];
          const double d[3] = {(a - s.fx[0]) * p.dx, (b - s.fx[1]) * p.dx, (c - s.fx[2]) * p.dx};
          const Vec3& vi = grid.at(s.base[0] + a, s.base[1] + b, s.base[2] + c).mv;
          for (int e = 0; e < 3; ++e) {
            v[e] += w * vi[e];
            for (int f = 0; f < 3; ++f) C[3 * e + f] += apic_scale * w * vi[e] * d[f];
          }
        }
    P.v[q] = v;
    for (int e = 0; e < 3; ++e) P.x[q][e] += p.dt * v[e];
    P.C[q] = C;
    if (p.model == Model::neohookean) {
      Mat3 I_plus_dtC;
      for (int i = 0; i < 9; ++i) I_plus_dtC[i] = p.dt * C[i];
      for (int i = 0; i < 3; ++i) I_plus_dtC[4 * i] += 1;
      P.F[q] = matmul(I_plus_dtC, P.F[q]);
    } else {
      P.J[q] *= 1 + p.dt * (C[0] + C[4] + C[8]);
    }
  }
}

void step(const Params& p, Particles& P, Grid& grid) {
  particles_to_grid(p, P, grid);
  update_grid(p, grid);
  grid_to_particles(p, P, grid);
}

}  // namespace

int main(int argc, char** argv) {
  Model model = Model::fluid;
  if (argc > 1) {
    if (std::strcmp(argv[1], "neohookean") == 0) {
      model = Model::neohookean;
    } else if (std::strcmp(argv[1], "fluid") != 0) {
      std::fprintf(stderr, "usage: refmpm [fluid|neohookean [N_GRID [STEPS]]]\n");
      return 2;
    }
  }
  const int n = argc > 2 ? std::atoi(argv[2]) : 64;
  const int steps = argc > 3 ? std::atoi(argv[3]) : 50;
  if (n < 4 || steps < 0) {  // run_bench.py accepts --grid >= 4
    std::fprintf(stderr, "refmpm: N_GRID >= 4 and STEPS >= 0\n");
    return 2;
  }

  const Params p = make_params(model, n);
  Particles P = make_cube(p);
  Grid grid(n);

  const auto t0 = std::chrono::steady_clock::now();
  for (int s = 0; s < steps; ++s) step(p, P, grid);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  double momentum_y = 0, ymin = 1;
  for (size_t q = 0; q < P.size(); ++q) {
    momentum_y += p.mass * P.v[q][1];
    ymin = std::fmin(ymin, P.x[q][1]);
  }
  std::printf("model=%s grid=%d^3 particles=%zu steps=%d dt=%.3e wall=%.3fs\n",
              model == Model::neohookean ? "neohookean" : "fluid", n, P.size(), steps, p.dt, seconds);
  std::printf("momentum_y=%.6e ymin=%.4f\n", momentum_y, ymin);
  std::printf("particle_steps_per_s=%.3e\n", double(P.size()) * steps / seconds);
  return 0;
}
