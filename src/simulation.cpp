#include "firn/simulation.hpp"

#include <petsclog.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numeric>

#include "firn/check.hpp"
#include "firn/grid_output.hpp"
#include "firn/grid_update.hpp"

namespace firn {

namespace {
volatile std::sig_atomic_t stop_signal_received = 0;
extern "C" void on_stop_signal(int) { stop_signal_received = 1; }
}  // namespace

void install_stop_handlers() {
  std::signal(SIGTERM, on_stop_signal);
  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGUSR1, on_stop_signal);
}
bool stop_signal() { return stop_signal_received != 0; }

namespace {

using Kernel = SolverKernel;
using Clock = std::chrono::steady_clock;

/// One PetscLogEvent per phase, so -log_view shows where the time goes.
struct Events {
  PetscLogEvent sort, p2g, scatter_add, grid_update, boundaries, gather, g2p, migrate, output, rebalance;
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
      FIRN_PETSC(PetscLogEventRegister("FirnRebalance", id, &ev.rebalance));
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

}  // namespace

template <int dim>
Simulation<dim>::Simulation(MPI_Comm comm, const Scene& scene) : comm_(comm), scene_(scene) {
  Events::get();
  FIRN_MPI(MPI_Comm_rank(comm, &rank_));
  FIRN_MPI(MPI_Comm_size(comm, &size_));
  for (const MaterialSpec& m : scene.materials) {
    materials_.push_back(make_material<dim>(m.model, m.values));
    max_wave_speed_ = std::max(max_wave_speed_, wave_speed<dim>(materials_.back()));
    particles_.state_width = std::max(particles_.state_width, state_width<dim>(materials_.back()));
  }
  transfer_ = {scene.physics.transfer, scene.physics.flip_blend};
  for (int d = 0; d < dim; ++d) {
    gravity_[d] = scene.physics.gravity[d];
    lower_[d] = scene.domain.lower[d];
    upper_[d] = scene.domain.upper[d];
  }
  const int dof = grid_dof(dim, transfer_.scheme);
  grid_ = std::make_unique<Grid<dim>>(comm, scene.domain, Kernel::ghost_width, dof);
  if (scene.domain.balance == Balance::particles && size_ > 1) {
    const auto ranges = particle_balanced_ranges([&](auto&& visit) {
      for_each_owned_lattice_point([&](const BodySpec&, const Vec<dim>& x, std::uint64_t) { visit(x.data()); });
    });
    if (!ranges[0].empty() && ranges != grid_->ranges()) {
      grid_.reset();  // first: never two grids' vectors at once (peak memory)
      grid_ = std::make_unique<Grid<dim>>(comm, scene.domain, Kernel::ghost_width, dof, ranges);
    }
  }
  boundaries_ = std::make_unique<Boundaries<dim>>(scene.domain, *grid_, scene.colliders);
  migrator_ = std::make_unique<Migrator<dim>>(comm, grid_->neighbours());
  create_particles();
  sort_particles();
  double local_max = 0;
  for (std::size_t p = 0; p < particles_.size(); ++p) local_max = std::max(local_max, particles_.velocity(p).norm());
  FIRN_MPI(MPI_Allreduce(&local_max, &max_speed_, 1, MPI_DOUBLE, MPI_MAX, comm_));
}

template <int dim>
Simulation<dim>::~Simulation() = default;

/// Every lattice point this rank owns (the lattice of scene.hpp, so the count is
/// count_body_particles()). A particle's id is its lattice index in its body's cell range plus
/// the sizes of the ranges of the bodies before it: unique, and the same whatever the number of
/// ranks.
template <int dim>
template <class F>
void Simulation<dim>::for_each_owned_lattice_point(F&& f) const {
  const DomainSpec& D = scene_.domain;
  const double dx = D.cell_size;
  const NodeBox& own = grid_->owned();
  std::uint64_t body_base = 0;
  for (const BodySpec& b : scene_.bodies) {
    const int k = lattice_per_axis(b.particles_per_cell, dim);
    const int sub = b.particles_per_cell;  // k^dim
    std::array<std::int64_t, 3> first, last, r0{0, 0, 0}, r1{0, 0, 0}, extent{1, 1, 1};
    body_cell_range(D, b, first, last);
    std::uint64_t cells_in_range = 1;
    for (int d = 0; d < dim; ++d) {
      extent[d] = last[d] - first[d] + 1;
      cells_in_range *= std::uint64_t(extent[d]);
      // Owned nodes [s, s+m) hold the particles with grid coordinate in [s - 1/2, s + m - 1/2):
      // visit only cells that can contain such points (a cell of margin; ownership decides).
      r0[d] = std::max<std::int64_t>(first[d], own.start[d] - grid_->pad() - 1);
      r1[d] = std::min<std::int64_t>(last[d], own.start[d] + own.size[d] - grid_->pad());
    }
    for (std::int64_t cz = r0[2]; cz <= r1[2]; ++cz)
      for (std::int64_t cy = r0[1]; cy <= r1[1]; ++cy)
        for (std::int64_t cx = r0[0]; cx <= r1[0]; ++cx)
          for (int s = 0; s < sub; ++s) {
            const std::int64_t c[3] = {cx, cy, cz};
            const int sd[3] = {s % k, (s / k) % k, s / (k * k)};
            double x[3] = {0, 0, 0};
            for (int d = 0; d < dim; ++d) x[d] = lattice_coordinate(D.lower[d], dx, c[d], sd[d], k);
            if (!body_contains(b, dim, x)) continue;
            const std::uint64_t cell =
                std::uint64_t(((cz - first[2]) * extent[1] + (cy - first[1])) * extent[0] + (cx - first[0]));
            const std::uint64_t pid = body_base + cell * sub + s;
            if (b.jitter > 0)
              for (int d = 0; d < dim; ++d) x[d] += b.jitter * (uniform01(b.seed, pid, d) - 0.5) * dx / k;
            if (grid_->owner_rank(grid_->template owner_node<Kernel>(x)) != rank_) continue;
            Vec<dim> pos;
            for (int d = 0; d < dim; ++d) pos[d] = x[d];
            f(b, pos, pid);
          }
    body_base += cells_in_range * sub;
  }
}

/// Slabs along each axis of PETSc's process grid, cut at equal shares of the particles (counted
/// per node plane by every rank for its own particles, then summed): a body in one corner of a
/// large domain no longer leaves the other ranks idle.
template <int dim>
template <class F>
typename Grid<dim>::Ranges Simulation<dim>::particle_balanced_ranges(F&& for_each_position) const {
  typename Grid<dim>::Ranges ranges;
  std::vector<double> count[dim];
  for (int d = 0; d < dim; ++d) count[d].assign(grid_->nodes()[d], 0.0);
  for_each_position([&](const double* x) {
    const auto node = grid_->template owner_node<Kernel>(x);
    for (int d = 0; d < dim; ++d) ++count[d][node[d]];
  });
  for (int d = 0; d < dim; ++d) {
    FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, count[d].data(), int(count[d].size()), MPI_DOUBLE, MPI_SUM, comm_));
    // At least ghost width + 1 nodes per slab, as the DMDA's stencil needs.
    ranges[d] = balanced_split(count[d], int(grid_->procs()[d]), Kernel::ghost_width + 1);
    if (ranges[d].empty()) return {};  // too few nodes to choose: keep PETSc's split
  }
  return ranges;
}

template <int dim>
void Simulation<dim>::rebalance_if_needed() {
  Phase phase(Events::get().rebalance);
  // Counts per rank drifted more than 10 % above the mean: worth a new split (a rebuild of the
  // DMDA and one all-to-all move, so not for every small drift).
  const double mine = double(particles_.size());
  double largest = 0, total = 0;
  FIRN_MPI(MPI_Allreduce(&mine, &largest, 1, MPI_DOUBLE, MPI_MAX, comm_));
  FIRN_MPI(MPI_Allreduce(&mine, &total, 1, MPI_DOUBLE, MPI_SUM, comm_));
  if (!(largest > 1.1 * total / size_)) return;
  const auto ranges = particle_balanced_ranges([&](auto&& visit) {
    for (std::size_t p = 0; p < particles_.size(); ++p) visit(&particles_.x[dim * p]);
  });
  if (ranges[0].empty() || ranges == grid_->ranges()) return;
  const int dof = grid_->dof();
  grid_.reset();  // first: never two grids' vectors at once (peak memory)
  grid_ = std::make_unique<Grid<dim>>(comm_, scene_.domain, Kernel::ghost_width, dof, ranges);
  boundaries_ = std::make_unique<Boundaries<dim>>(scene_.domain, *grid_, scene_.colliders);
  // Every particle to its owner under the new split, which may be any rank: once through a
  // Migrator whose neighbourhood is every rank (a rare event, not a step's exchange).
  std::vector<int> everyone;
  for (int r = 0; r < size_; ++r)
    if (r != rank_) everyone.push_back(r);
  Migrator<dim> to_anyone(comm_, everyone);
  leavers_.clear();
  for (std::size_t p = 0; p < particles_.size(); ++p) {
    const int rank = grid_->owner_rank(grid_->template owner_node<Kernel>(&particles_.x[dim * p]));
    if (rank != rank_) leavers_.push_back({p, rank});
  }
  to_anyone.migrate(particles_, leavers_);
  migrator_ = std::make_unique<Migrator<dim>>(comm_, grid_->neighbours());
  sort_particles();
}

/// Each rank creates only the lattice points it owns.
template <int dim>
void Simulation<dim>::create_particles() {
  const DomainSpec& D = scene_.domain;
  const double dx = D.cell_size;
  // Count, then fill: exact capacity plus a little room for particles arriving by migration
  // (beyond that the arrays grow by an eighth, Particles::make_room).
  std::size_t n = 0;
  for_each_owned_lattice_point([&](const BodySpec&, const Vec<dim>&, std::uint64_t) { ++n; });
  particles_.reserve(n + n / 64 + 64);
  // Each material's initial model state, padded with zeros to the particles' state width.
  std::vector<std::vector<double>> state0(materials_.size(), std::vector<double>(particles_.state_width, 0.0));
  for (std::size_t m = 0; m < materials_.size(); ++m)
    std::visit([&](const auto& model) { initial_state(model, state0[m].data()); }, materials_[m]);
  for_each_owned_lattice_point([&](const BodySpec& b, const Vec<dim>& pos, std::uint64_t pid) {
    const double vol0 = std::pow(dx, dim) / b.particles_per_cell;
    Vec<dim> vel;
    for (int d = 0; d < dim; ++d) vel[d] = b.velocity[d];
    particles_.add(pos, vel, scene_.materials[b.material].density * vol0, vol0, b.material, pid,
                   state0[b.material].data());
  });
}

/// Sort by (material, owner node): material runs for the kernels' dispatch, and particles that
/// share grid nodes next to each other in memory. A stable counting sort, O(particles + nodes).
template <int dim>
void Simulation<dim>::sort_particles() {
  Phase phase(Events::get().sort);
  const std::size_t n = particles_.size();
  const NodeBox& own = grid_->owned();
  const std::size_t nodes = std::size_t(own.count()) + 1;  // + 1: a particle not (yet) owned here
  // The key is computed twice rather than stored: 4 bytes per particle less at the peak.
  auto key = [&](std::size_t p) {
    const auto node = grid_->template owner_node<Kernel>(&particles_.x[dim * p]);
    const std::size_t local = own.contains(node) ? own.index(node[0], node[1], node[2]) : nodes - 1;
    return particles_.material[p] * nodes + local;
  };
  std::vector<std::uint32_t> start(materials_.size() * nodes + 1, 0);
  for (std::size_t p = 0; p < n; ++p) ++start[key(p) + 1];
  for (std::size_t k = 1; k < start.size(); ++k) start[k] += start[k - 1];
  std::vector<std::uint32_t> perm(n);
  bool identity = true;
  for (std::size_t p = 0; p < n; ++p) {
    const std::uint32_t q = start[key(p)]++;
    perm[q] = std::uint32_t(p);
    identity = identity && q == p;
  }
  if (!identity) particles_.permute(perm);  // often nothing moved far enough to reorder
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
  const int sort_every = scene_.physics.sort_interval, balance_every = scene_.domain.rebalance_interval;
  if (balance_every > 0 && size_ > 1 && scene_.domain.balance == Balance::particles && steps_ > 0 &&
      steps_ % balance_every == 0)
    rebalance_if_needed();
  if (sort_every > 0 && steps_ > 0 && steps_ % sort_every == 0) sort_particles();
  {
    Phase phase(ev.p2g);
    double* local = grid_->begin_p2g();
    p2g_explicit<dim>(particles_, materials_, transfer_, dt, *grid_, local);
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
    boundaries_->apply(*grid_, owned, time_);  // moving colliders where they are at the step's start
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
    leavers_.clear();
    for (const std::size_t p : report.left_owned) {
      const int rank = grid_->owner_rank(grid_->template owner_node<Kernel>(&particles_.x[dim * p]));
      leavers_.push_back({p, rank});
      if (!migrator_->reachable(rank) && report.bad_particle == G2PReport::none) {
        report.bad_particle = p;
        report.problem = "moved past the neighbouring subdomain (the step was unstable)";
      }
    }
    // One reduction per step: the fastest particle (for the next dt), whether any blew up, and
    // whether any rank was asked to stop (SIGTERM at a job's wall-time limit).
    double mine[3] = {report.max_speed, report.bad_particle == G2PReport::none ? 0.0 : 1.0,
                      stop_signal() ? 1.0 : 0.0};
    double all[3];
    FIRN_MPI(MPI_Allreduce(mine, all, 3, MPI_DOUBLE, MPI_MAX, comm_));
    if (all[1] > 0) report_failure(report, dt);
    max_speed_ = all[0];
    stop_requested_ = all[2] > 0;
    migrator_->migrate(particles_, leavers_);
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
                    std::visit([&](const auto& model) { return model.energy(F, P.model_state(p)); }, materials_[P.material[p]]);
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
        std::visit([&](const auto& m) { return m.kirchhoff(F, C, P.model_state(p)); }, materials_[P.material[p]]) / J[p];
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
  // The models' state datasets (J_P of snow, the plastic strain of sand, ...), each written once
  // if any material of the scene has it, in registry order, with its neutral value on the
  // particles of the other materials.
  std::vector<ParticleField> all = fields;
  struct Column {
    const char* name;
    double neutral;
    std::vector<int> index;  // per material: the model's dataset index, or -1
  };
  std::vector<Column> columns;
  std::vector<std::size_t> order(materials_.size());
  std::iota(order.begin(), order.end(), std::size_t(0));
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return materials_[a].index() < materials_[b].index(); });
  for (std::size_t m : order) {
    const std::vector<Dataset> sets = std::visit([](const auto& model) { return datasets(model); }, materials_[m]);
    for (std::size_t k = 0; k < sets.size(); ++k) {
      auto it = std::find_if(columns.begin(), columns.end(),
                             [&](const Column& c) { return std::strcmp(c.name, sets[k].name) == 0; });
      if (it == columns.end()) {
        columns.push_back({sets[k].name, sets[k].neutral, std::vector<int>(materials_.size(), -1)});
        it = columns.end() - 1;
      }
      it->index[m] = int(k);
    }
  }
  std::vector<std::vector<double>> values(columns.size(), std::vector<double>(n));
  for (std::size_t c = 0; c < columns.size(); ++c) {
    for (std::size_t p = 0; p < n; ++p) {
      const int k = columns[c].index[P.material[p]];
      values[c][p] = k < 0 ? columns[c].neutral
                           : std::visit([&](const auto& model) { return model_dataset(model, k, P.model_state(p)); },
                                        materials_[P.material[p]]);
    }
    all.push_back({columns[c].name, {}, T::f64, values[c].data()});
  }
  out.write_particles(frame, steps_, time_, n, all);
  if (scene_.output.grid) {
    // Frame 0 comes before any step, when the grid holds nothing: project the initial state.
    if (steps_ == 0) project_to_grid<dim>(particles_, materials_, transfer_, *grid_);
    write_grid_frame<dim>(out, *grid_, frame, steps_, time_);
  }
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
    if (stop_requested_) {
      // Asked to stop (every rank knows, from the step's reduction): save what we have.
      if (out && !frame_written) write_frame(*out, frame++);
      if (out && O.diagnostics_interval > 0 && steps_ % O.diagnostics_interval != 0)
        out->append_diagnostics(diagnostics_row(dt));
      char text[160];
      std::snprintf(text, sizeof text, "stopped by a signal at step %ld, time %.9g s of %.9g s; the last frame is %d",
                    steps_, time_, T.end, frame - 1);
      throw Interrupted(text);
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
      const double particle_bytes = sim.particles().packed_doubles() * 8.0;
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
  std::unique_ptr<Output> out;
  if (scene.output.enabled) {
    out = std::make_unique<Output>(comm, scene.output.directory, dim);
    out->write_text("scene.toml", scene.text);  // exactly what ran, --set overrides included
  }
  sim.run(out.get());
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
