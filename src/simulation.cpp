#include "firn/simulation.hpp"

#include <petsclog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numeric>

#include "firn/check.hpp"
#include "firn/grid_update.hpp"

namespace firn {
namespace {

using Kernel = QuadraticBSpline;
using Clock = std::chrono::steady_clock;

/// One PetscLogEvent per phase, so -log_view shows where the time goes.
struct Events {
  PetscLogEvent sort, p2g, scatter_add, grid_update, boundaries, gather, g2p, migrate, output;
  static const Events& get() {
    static const Events e = [] {
      Events ev{};
      PetscClassId id;
      FIRN_PETSC(PetscClassIdRegister("Firn", &id));
      FIRN_PETSC(PetscLogEventRegister("FirnSort", id, &ev.sort));
      FIRN_PETSC(PetscLogEventRegister("FirnP2G", id, &ev.p2g));
      FIRN_PETSC(PetscLogEventRegister("FirnScatterAdd", id, &ev.scatter_add));
      FIRN_PETSC(PetscLogEventRegister("FirnGridUpdate", id, &ev.grid_update));
      FIRN_PETSC(PetscLogEventRegister("FirnBoundaries", id, &ev.boundaries));
      FIRN_PETSC(PetscLogEventRegister("FirnGather", id, &ev.gather));
      FIRN_PETSC(PetscLogEventRegister("FirnG2P", id, &ev.g2p));
      FIRN_PETSC(PetscLogEventRegister("FirnMigrate", id, &ev.migrate));
      FIRN_PETSC(PetscLogEventRegister("FirnOutput", id, &ev.output));
      return ev;
    }();
    return e;
  }
};

/// Scoped PetscLogEvent.
struct Phase {
  PetscLogEvent e;
  explicit Phase(PetscLogEvent ev) : e(ev) { PetscLogEventBegin(e, 0, 0, 0, 0); }
  ~Phase() { PetscLogEventEnd(e, 0, 0, 0, 0); }
};

/// splitmix64: a stateless hash, so a particle's jitter depends only on (seed, id, axis).
std::uint64_t mix(std::uint64_t z) {
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
double uniform01(std::uint64_t seed, std::uint64_t id, int axis) {
  return double(mix(seed ^ mix(id * 4 + axis)) >> 11) * 0x1.0p-53;
}

/// Axis-aligned bounds of a body.
void body_bounds(const BodySpec& b, int dim, double* lo, double* hi) {
  for (int d = 0; d < dim; ++d) {
    switch (b.shape) {
      case Shape::box: lo[d] = b.lower[d], hi[d] = b.upper[d]; break;
      case Shape::sphere: lo[d] = b.center[d] - b.radius, hi[d] = b.center[d] + b.radius; break;
      case Shape::cylinder: {
        const double half = d == b.axis ? 0.5 * b.height : b.radius;
        lo[d] = b.center[d] - half, hi[d] = b.center[d] + half;
        break;
      }
    }
  }
}

int lattice_k(int particles_per_cell, int dim) {
  return int(std::lround(std::pow(double(particles_per_cell), 1.0 / dim)));
}

}  // namespace

template <int dim>
Simulation<dim>::Simulation(MPI_Comm comm, const Scene& scene) : comm_(comm), scene_(scene) {
  Events::get();
  FIRN_MPI(MPI_Comm_rank(comm, &rank_));
  FIRN_MPI(MPI_Comm_size(comm, &size_));
  for (const MaterialSpec& m : scene.materials) {
    materials_.push_back(make_material<dim>(m));
    max_wave_speed_ = std::max(max_wave_speed_, wave_speed<dim>(materials_.back()));
  }
  transfer_ = {scene.physics.transfer, scene.physics.flip_blend};
  for (int d = 0; d < dim; ++d) {
    gravity_[d] = scene.physics.gravity[d];
    lower_[d] = scene.domain.lower[d];
    upper_[d] = scene.domain.upper[d];
  }
  grid_ = std::make_unique<Grid<dim>>(comm, scene.domain, Kernel::ghost_width, grid_dof(dim, transfer_.scheme));
  boundaries_ = std::make_unique<Boundaries<dim>>(scene.domain, *grid_);
  migrator_ = std::make_unique<Migrator<dim>>(comm, grid_->neighbours());
  create_particles();
  sort_particles();
  double local_max = 0;
  for (std::size_t p = 0; p < particles_.size(); ++p) local_max = std::max(local_max, particles_.velocity(p).norm());
  FIRN_MPI(MPI_Allreduce(&local_max, &max_speed_, 1, MPI_DOUBLE, MPI_MAX, comm_));
}

template <int dim>
Simulation<dim>::~Simulation() = default;

/// Each rank creates only the lattice points it owns. A particle's id is its lattice index in
/// its body's bounding box plus the sizes of the bodies before it: unique, and the same
/// whatever the number of ranks.
template <int dim>
void Simulation<dim>::create_particles() {
  const DomainSpec& D = scene_.domain;
  const double dx = D.cell_size;
  const NodeBox& own = grid_->owned();
  std::uint64_t body_base = 0;
  std::size_t estimate = 0;
  for (std::size_t bi = 0; bi < scene_.bodies.size(); ++bi) {
    const BodySpec& b = scene_.bodies[bi];
    const MaterialSpec& mat = scene_.materials[b.material];
    const int k = lattice_k(b.particles_per_cell, dim);
    const double vol0 = std::pow(dx, dim) / b.particles_per_cell;
    double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
    body_bounds(b, dim, lo, hi);
    // Body's cell range [c0, c1) per axis, and the cells this rank's nodes can own.
    std::array<PetscInt, 3> c0{0, 0, 0}, c1{1, 1, 1}, r0{0, 0, 0}, r1{1, 1, 1};
    std::uint64_t cells_in_box = 1;
    for (int d = 0; d < dim; ++d) {
      c0[d] = std::max<PetscInt>(0, PetscInt(std::floor((lo[d] - D.lower[d]) / dx)));
      c1[d] = std::min<PetscInt>(D.cells[d], PetscInt(std::ceil((hi[d] - D.lower[d]) / dx)));
      c1[d] = std::max(c1[d], c0[d] + 1);
      cells_in_box *= std::uint64_t(c1[d] - c0[d]);
      // Owned nodes [s, s+m) hold particles with grid coordinate in [s - 1/2, s + m - 1/2).
      r0[d] = std::max(c0[d], own.start[d] - grid_->pad() - 1);
      r1[d] = std::min(c1[d], own.start[d] + own.size[d] - grid_->pad() + 1);
    }
    const int sub = int(std::pow(k, dim));
    if (estimate == 0) estimate = std::size_t(cells_in_box) * sub / std::max(1, size_);
    for (PetscInt cz = r0[2]; cz < r1[2]; ++cz)
      for (PetscInt cy = r0[1]; cy < r1[1]; ++cy)
        for (PetscInt cx = r0[0]; cx < r1[0]; ++cx)
          for (int s = 0; s < sub; ++s) {
            const PetscInt c[3] = {cx, cy, cz};
            const int sd[3] = {s % k, (s / k) % k, s / (k * k)};
            double x[3] = {0, 0, 0};
            for (int d = 0; d < dim; ++d) x[d] = D.lower[d] + (c[d] + (sd[d] + 0.5) / k) * dx;
            if (!body_contains(b, dim, x)) continue;
            const std::uint64_t cell =
                std::uint64_t((cz - c0[2]) * (c1[1] - c0[1]) + (cy - c0[1])) * (c1[0] - c0[0]) + (cx - c0[0]);
            const std::uint64_t pid = body_base + cell * sub + s;
            if (b.jitter > 0)
              for (int d = 0; d < dim; ++d) x[d] += b.jitter * (uniform01(b.seed, pid, d) - 0.5) * dx / k;
            if (grid_->owner_rank(grid_->template owner_node<Kernel>(x)) != rank_) continue;
            Vec<dim> pos, vel;
            for (int d = 0; d < dim; ++d) pos[d] = x[d], vel[d] = b.velocity[d];
            if (particles_.size() == 0) particles_.reserve(estimate + estimate / 8 + 64);
            particles_.add(pos, vel, mat.density * vol0, vol0, b.material, pid);
          }
    body_base += cells_in_box * sub;
  }
  // Room for particles arriving by migration, so vectors rarely reallocate.
  particles_.reserve(particles_.size() + particles_.size() / 8 + 64);
}

/// Sort by (material, owner node, id): material runs for the kernels' dispatch, cache locality
/// on the grid, and a canonical order independent of history.
template <int dim>
void Simulation<dim>::sort_particles() {
  Phase phase(Events::get().sort);
  const std::size_t n = particles_.size();
  const NodeBox& own = grid_->owned();
  std::vector<std::uint64_t> key(n);
  for (std::size_t p = 0; p < n; ++p) {
    const auto node = grid_->template owner_node<Kernel>(&particles_.x[dim * p]);
    const PetscInt local = own.contains(node) ? own.index(node[0], node[1], node[2]) : own.count();
    key[p] = std::uint64_t(particles_.material[p]) * std::uint64_t(own.count() + 1) + std::uint64_t(local);
  }
  std::vector<std::uint32_t> perm(n);
  std::iota(perm.begin(), perm.end(), 0u);
  std::sort(perm.begin(), perm.end(), [&](std::uint32_t a, std::uint32_t b) {
    return key[a] != key[b] ? key[a] < key[b] : particles_.id[a] < particles_.id[b];
  });
  particles_.permute(perm);
}

template <int dim>
double Simulation<dim>::stable_dt() const {
  if (scene_.time.dt) return *scene_.time.dt;
  const double c = max_speed_ + max_wave_speed_;
  const double dt = c > 0 ? scene_.time.cfl * grid_->dx() / c : scene_.time.dt_max;
  return std::min(dt, scene_.time.dt_max);
}

template <int dim>
void Simulation<dim>::step(double dt) {
  const Events& ev = Events::get();
  const auto t0 = Clock::now();
  const int sort_every = scene_.physics.sort_interval;
  if (sort_every > 0 && steps_ > 0 && steps_ % sort_every == 0) sort_particles();
  {
    Phase phase(ev.p2g);
    double* local = grid_->begin_p2g();
    p2g<dim>(particles_, materials_, transfer_, dt, *grid_, local);
  }
  double* owned;
  {
    Phase phase(ev.scatter_add);
    owned = grid_->scatter_add();
  }
  {
    Phase phase(ev.grid_update);
    explicit_grid_update<dim>(*grid_, dt, gravity_, scene_.physics.damping, transfer_.scheme == Transfer::flip, owned);
  }
  {
    Phase phase(ev.boundaries);
    boundaries_->apply(*grid_, owned);
  }
  const double* local;
  {
    Phase phase(ev.gather);
    local = grid_->gather();
  }
  G2PReport report;
  {
    Phase phase(ev.g2p);
    report = g2p<dim>(local, *grid_, materials_, transfer_, dt, lower_, upper_, particles_);
    grid_->end_g2p();
  }
  {
    Phase phase(ev.migrate);
    const std::size_t n = particles_.size();
    dest_.resize(n);
    for (std::size_t p = 0; p < n; ++p) {
      dest_[p] = grid_->owner_rank(grid_->template owner_node<Kernel>(&particles_.x[dim * p]));
      if (!migrator_->reachable(dest_[p]) && report.bad_particle == G2PReport::none) {
        report.bad_particle = p;
        report.problem = "moved past the neighbouring subdomain (the step was unstable)";
      }
    }
    // One reduction per step: the fastest particle (for the next dt) and whether any blew up.
    double mine[2] = {report.max_speed, report.bad_particle == G2PReport::none ? 0.0 : 1.0}, all[2];
    FIRN_MPI(MPI_Allreduce(mine, all, 2, MPI_DOUBLE, MPI_MAX, comm_));
    if (all[1] > 0) report_failure(report, dt);
    max_speed_ = all[0];
    migrator_->migrate(particles_, dest_);
  }
  time_ += dt;
  ++steps_;
  stepping_seconds_ += std::chrono::duration<double>(Clock::now() - t0).count();
  particle_steps_ += double(particles_.size());
}

/// Collective: agree on the smallest failing particle id, have its rank describe it, and stop
/// every rank with the same message.
template <int dim>
void Simulation<dim>::report_failure(const G2PReport& report, double dt) const {
  const bool mine = report.bad_particle != G2PReport::none;
  const std::uint64_t my_id = mine ? particles_.id[report.bad_particle] : UINT64_MAX;
  std::uint64_t id = 0;
  FIRN_MPI(MPI_Allreduce(&my_id, &id, 1, MPI_UINT64_T, MPI_MIN, comm_));
  int holder = (mine && my_id == id) ? rank_ : -1, root = 0;
  FIRN_MPI(MPI_Allreduce(&holder, &root, 1, MPI_INT, MPI_MAX, comm_));
  char text[512] = {0};
  if (rank_ == root) {
    const std::size_t p = report.bad_particle;
    std::string where;
    for (int d = 0; d < dim; ++d) where += (d ? ", " : "") + std::to_string(particles_.x[dim * p + d]);
    std::snprintf(text, sizeof text,
                  "step %ld, time %.6g s (dt %.3g s): particle id %llu at (%s) %s. Try a smaller time.cfl or "
                  "time.dt.",
                  steps_ + 1, time_ + dt, dt, static_cast<unsigned long long>(id), where.c_str(), report.problem);
  }
  FIRN_MPI(MPI_Bcast(text, sizeof text, MPI_CHAR, root, comm_));
  throw StepFailure(text);
}

template <int dim>
Totals Simulation<dim>::totals() const {
  // Sums: count, mass, momentum[dim], kinetic, elastic, gravitational. Maxima: speed, count.
  double sum[3 + dim + 3] = {0}, mx[2] = {0, 0};
  const Particles<dim>& P = particles_;
  sum[0] = double(P.size());
  for (std::size_t p = 0; p < P.size(); ++p) {
    const double m = P.mass[p];
    const Vec<dim> v = P.velocity(p), x = P.position(p);
    sum[1] += m;
    for (int d = 0; d < dim; ++d) sum[2 + d] += m * v[d];
    sum[2 + dim] += 0.5 * m * v.squaredNorm();
    const Mat<dim> F = P.deformation(p);
    sum[3 + dim] += P.volume0[p] *
                    std::visit([&](const auto& model) { return model.energy(F, P.plastic[p]); }, materials_[P.material[p]]);
    sum[4 + dim] += -m * gravity_.dot(x - lower_);
    mx[0] = std::max(mx[0], v.norm());
  }
  mx[1] = double(P.size());
  double gsum[3 + dim + 3], gmax[2];
  FIRN_MPI(MPI_Allreduce(sum, gsum, 3 + dim + 3, MPI_DOUBLE, MPI_SUM, comm_));
  FIRN_MPI(MPI_Allreduce(mx, gmax, 2, MPI_DOUBLE, MPI_MAX, comm_));
  Totals t;
  t.particles = static_cast<unsigned long long>(gsum[0]);
  t.mass = gsum[1];
  for (int d = 0; d < dim; ++d) t.momentum[d] = gsum[2 + d];
  t.kinetic = gsum[2 + dim];
  t.elastic = gsum[3 + dim];
  t.gravitational = gsum[4 + dim];
  t.max_speed = gmax[0];
  t.max_per_rank = static_cast<unsigned long long>(gmax[1]);
  return t;
}

template <int dim>
DiagnosticsRow Simulation<dim>::diagnostics_row(double dt) const {
  const Totals t = totals();
  DiagnosticsRow r;
  r.step = steps_;
  r.time = time_;
  r.dt = dt;
  r.particles = t.particles;
  r.mass = t.mass;
  for (int d = 0; d < 3; ++d) r.momentum[d] = t.momentum[d];
  r.kinetic = t.kinetic;
  r.elastic = t.elastic;
  r.gravitational = t.gravitational;
  r.max_speed = t.max_speed;
  r.imbalance = t.particles ? double(t.max_per_rank) * size_ / double(t.particles) : 1.0;
  r.wall_seconds = stepping_seconds_;
  return r;
}

template <int dim>
void Simulation<dim>::write_frame(Output& out, int frame) const {
  Phase phase(Events::get().output);
  const Particles<dim>& P = particles_;
  const std::size_t n = P.size();
  std::vector<double> J(n), pressure(n), stress(n * dim * dim);
  for (std::size_t p = 0; p < n; ++p) {
    const Mat<dim> F = P.deformation(p);
    const Eigen::Map<const Mat<dim>> C(&P.C[dim * dim * p]);
    J[p] = F.determinant();
    const Mat<dim> sigma =
        std::visit([&](const auto& m) { return m.kirchhoff(F, C, P.plastic[p]); }, materials_[P.material[p]]) / J[p];
    pressure[p] = -sigma.trace() / dim;
    Eigen::Map<Eigen::Matrix<double, dim, dim, Eigen::RowMajor>> stress_p(&stress[dim * dim * p]);
    stress_p = sigma;  // row-major: stress[p][i][j] in the file
  }
  using T = ParticleField::Type;
  const unsigned long long d = dim;
  const std::vector<ParticleField> fields = {
      {"position", {d}, T::f64, P.x.data()},        {"velocity", {d}, T::f64, P.v.data()},
      {"id", {}, T::u64, P.id.data()},              {"mass", {}, T::f64, P.mass.data()},
      {"material", {}, T::i32, P.material.data()},  {"J", {}, T::f64, J.data()},
      {"pressure", {}, T::f64, pressure.data()},    {"stress", {d, d}, T::f64, stress.data()},
  };
  out.write_particles(frame, steps_, time_, n, fields);
}

template <int dim>
void Simulation<dim>::run(Output* out) {
  const TimeSpec& T = scene_.time;
  const OutputSpec& O = scene_.output;
  const double eps = 1e-12 * T.end;
  int frame = 0;
  double next_output = O.interval > 0 ? O.interval : T.end;
  double dt = stable_dt();
  if (out) {
    write_frame(*out, frame++);
    out->append_diagnostics(diagnostics_row(0.0));
  }
  const auto wall0 = Clock::now();
  auto last_progress = wall0;
  bool frame_written = true;
  while (time_ < T.end - eps) {
    dt = stable_dt();
    dt = std::min(dt, T.end - time_);
    if (!T.dt) dt = std::min(dt, next_output - time_);  // adaptive steps land on frame times
    step(dt);
    frame_written = false;
    if (out && O.diagnostics_interval > 0 && steps_ % O.diagnostics_interval == 0)
      out->append_diagnostics(diagnostics_row(dt));
    if (time_ >= next_output - eps) {
      if (out) write_frame(*out, frame++);
      frame_written = true;
      while (next_output <= time_ + eps) next_output += O.interval > 0 ? O.interval : T.end;
    }
    const auto now = Clock::now();
    if (rank_ == 0 && std::chrono::duration<double>(now - last_progress).count() >= O.progress_seconds) {
      last_progress = now;
      const double wall = std::chrono::duration<double>(now - wall0).count();
      const double eta = time_ > 0 ? wall * (T.end - time_) / time_ : 0.0;
      std::printf("step %ld  t = %.6g / %.6g s  dt = %.3e s  particles %zu (rank 0)  wall %.1f s  ETA %.1f s\n",
                  steps_, time_, T.end, dt, particles_.size(), wall, eta);
      std::fflush(stdout);
    }
  }
  if (out && !frame_written) write_frame(*out, frame++);
  if (out && O.diagnostics_interval > 0 && steps_ % O.diagnostics_interval != 0)
    out->append_diagnostics(diagnostics_row(dt));
}

namespace {

template <int dim>
int run_dim(MPI_Comm comm, const Scene& scene, const RunOptions& options) {
  int rank = 0;
  FIRN_MPI(MPI_Comm_rank(comm, &rank));
  Simulation<dim> sim(comm, scene);
  const Totals t0 = sim.totals();
  const auto& nodes = sim.grid().nodes();
  const double grid_nodes = double(nodes[0]) * nodes[1] * nodes[2];
  if (options.after_setup) options.after_setup();
  if (options.check_only) {
    if (rank == 0) {
      const double particle_bytes = Particles<dim>::packed_doubles * 8.0;
      const double grid_bytes = 2.0 * grid_nodes * sim.grid().dof() * 8.0;
      std::printf("scene %s: valid\n", scene.file.c_str());
      std::printf("dimension %d, particles %llu, mass %.6g kg\n", dim, t0.particles, t0.mass);
      std::printf("grid %lld", static_cast<long long>(nodes[0]));
      for (int d = 1; d < dim; ++d) std::printf(" x %lld", static_cast<long long>(nodes[d]));
      std::printf(" nodes (%.0f, including %d padding node(s) per side), cell size %g m\n", grid_nodes,
                  sim.grid().pad(), scene.domain.cell_size);
      std::printf("estimated memory %.1f MiB (particles %.1f MiB, grid %.1f MiB)\n",
                  (t0.particles * particle_bytes + grid_bytes) / 1048576.0, t0.particles * particle_bytes / 1048576.0,
                  grid_bytes / 1048576.0);
      std::printf("first dt %.6e s (%s)\n", sim.stable_dt(), scene.time.dt ? "fixed" : "cfl");
    }
    return 0;
  }
  Output out(comm, scene.output.directory, dim);
  sim.run(&out);
  // Throughput over all ranks: every particle-step, divided by the slowest rank's stepping time.
  const Totals t = sim.totals();
  double seconds = sim.stepping_seconds();
  FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, &seconds, 1, MPI_DOUBLE, MPI_MAX, comm));
  double particle_steps = sim.particle_steps();
  FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, &particle_steps, 1, MPI_DOUBLE, MPI_SUM, comm));
  if (rank == 0)
    std::printf("summary: steps=%ld particles=%llu stepping_seconds=%.6f particle_steps_per_second=%.6e\n",
                sim.steps(), t.particles, seconds, seconds > 0 ? particle_steps / seconds : 0.0);
  return 0;
}

}  // namespace

int run_scene(MPI_Comm comm, const Scene& scene, const RunOptions& options) {
  return scene.domain.dim == 2 ? run_dim<2>(comm, scene, options) : run_dim<3>(comm, scene, options);
}

template class Simulation<2>;
template class Simulation<3>;

}  // namespace firn
