#include "firn/simulation.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "firn/check.hpp"
#include "firn/checkpoint.hpp"
#include "firn/frames.hpp"
#include "firn/layout.hpp"
#include "firn/seeding.hpp"
#include "firn/signals.hpp"
#include "firn/timing.hpp"

namespace firn {

namespace {
using Clock = std::chrono::steady_clock;
}  // namespace

template <int dim>
Simulation<dim>::Simulation(MPI_Comm comm, const Scene& scene, Seeding seeding) : comm_(comm), scene_(scene) {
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
    for (int side = 0; side < 2; ++side)
      if (scene.domain.faces[d][side].type == WallType::open) open_faces_ |= 1u << (2 * d + side);
  }
  integrator_ = make_integrator<dim>(comm, scene);
  if (!integrator_->wave_speed_limited()) max_wave_speed_ = 0;  // implicit: dt from the motion alone
  const int dof = grid_dof(dim, transfer_.scheme);
  grid_ = std::make_unique<Grid<dim>>(comm, scene.domain, scene.physics.kernel, dof);
  grid_->count_into(&comm_counters_);
  if (seeding == Seeding::lattice && scene.domain.balance == Balance::particles && size_ > 1) {
    const auto ranges = particle_balanced_ranges<dim>(*grid_, [&](auto&& visit) {
      for_each_owned_lattice_point<dim>(scene_, *grid_,
                                        [&](const BodySpec&, const Vec<dim>& x, std::uint64_t) { visit(x.data()); });
    });
    if (!ranges[0].empty() && ranges != grid_->ranges()) build_grid(ranges);
  }
  boundaries_ = std::make_unique<Boundaries<dim>>(scene.domain, *grid_, scene.colliders);
  migrator_ = std::make_unique<Migrator<dim>>(comm, grid_->neighbours(), &comm_counters_.migrate);
  if (seeding == Seeding::lattice) seed_particles<dim>(scene_, *grid_, materials_, particles_);
  sort_particles<dim>(particles_, *grid_, materials_.size());

  const TimeSpec& T = scene.time;
  state_.next_output = scene.output.interval > 0 ? scene.output.interval : T.end;
  double local_max = 0;
  for (std::size_t p = 0; p < particles_.size(); ++p) local_max = std::max(local_max, particles_.velocity(p).norm());
  FIRN_MPI(MPI_Allreduce(&local_max, &state_.max_speed, 1, MPI_DOUBLE, MPI_MAX, comm_));
}

template <int dim>
Simulation<dim>::~Simulation() = default;

template <int dim>
void Simulation<dim>::build_grid(const typename Grid<dim>::Ranges& ranges) {
  const int dof = grid_->dof();
  grid_.reset();  // first: never two grids' vectors at once (peak memory)
  grid_ = std::make_unique<Grid<dim>>(comm_, scene_.domain, scene_.physics.kernel, dof, ranges);
  grid_->count_into(&comm_counters_);
  boundaries_ = std::make_unique<Boundaries<dim>>(scene_.domain, *grid_, scene_.colliders);
  migrator_ = std::make_unique<Migrator<dim>>(comm_, grid_->neighbours(), &comm_counters_.migrate);
}

template <int dim>
void Simulation<dim>::rebalance_if_needed() {
  static const PetscLogEvent event = register_log_event("FirnRebalance");
  LogScope scope(event);
  // Counts per rank drifted more than 10 % above the mean: worth a new split (a rebuild of the
  // DMDA and one all-to-all move, so not for every small drift).
  if (!particle_counts_drifted(comm_, particles_.size())) return;
  const auto ranges = particle_balanced_ranges<dim>(*grid_, [&](auto&& visit) {
    for (std::size_t p = 0; p < particles_.size(); ++p) visit(&particles_.x[dim * p]);
  });
  if (ranges[0].empty() || ranges == grid_->ranges()) return;
  build_grid(ranges);
  move_to_owners<dim>(particles_, *grid_, &comm_counters_.rebalance);
  sort_particles<dim>(particles_, *grid_, materials_.size());
}

template <int dim>
void Simulation<dim>::restore(const RunState& state, Particles<dim> particles,
                              const typename Grid<dim>::Ranges& ranges) {
  if (particles.state_width != particles_.state_width)
    throw std::logic_error("Simulation::restore: particles with another state width");
  particles_ = std::move(particles);
  typename Grid<dim>::Ranges split = ranges;
  if (split[0].empty() && scene_.domain.balance == Balance::particles && size_ > 1) {
    split = particle_balanced_ranges<dim>(*grid_, [&](auto&& visit) {
      for (std::size_t p = 0; p < particles_.size(); ++p) visit(&particles_.x[dim * p]);
    });
  }
  if (!split[0].empty() && split != grid_->ranges()) build_grid(split);
  move_to_owners<dim>(particles_, *grid_);  // on the checkpoint's split nobody moves
  if (ranges[0].empty()) sort_particles<dim>(particles_, *grid_, materials_.size());
  state_ = state;
}

template <int dim>
double Simulation<dim>::stable_dt() const {
  // Explicit: cfl dx / (max speed + wave speed); implicit: max_wave_speed_ is 0.
  if (scene_.time.dt) return *scene_.time.dt;
  const double c = state_.max_speed + max_wave_speed_;
  const double dt = c > 0 ? scene_.time.cfl * grid_->dx() / c : scene_.time.dt_max;
  return std::min(dt, scene_.time.dt_max);
}

template <int dim>
void Simulation<dim>::step(double dt) {
  static const PetscLogEvent gather_event = register_log_event("FirnGather");
  static const PetscLogEvent g2p_event = register_log_event("FirnG2P");
  static const PetscLogEvent migrate_event = register_log_event("FirnMigrate");
  const auto t0 = Clock::now();
  const long steps = state_.step;

  // 1. Layout: a new split when the counts drifted, a sort by cell now and then.
  const int sort_every = scene_.physics.sort_interval, balance_every = scene_.domain.rebalance_interval;
  if (balance_every > 0 && size_ > 1 && scene_.domain.balance == Balance::particles && steps > 0 &&
      steps % balance_every == 0)
    rebalance_if_needed();
  if (sort_every > 0 && steps > 0 && steps % sort_every == 0) sort_particles<dim>(particles_, *grid_, materials_.size());

  // 2. The grid update: the step's grid velocity on the owned nodes (the explicit step: on every
  // node of the ghosted box, see ExplicitIntegrator; the implicit update may shorten the step).
  dt = integrator_->update_grid({particles_, materials_, transfer_, *boundaries_, gravity_, scene_.physics.damping,
                                 state_.time, dt, steps + 1},
                                *grid_);

  // 3. G2P from the ghosted grid.
  const double* local;
  {
    LogScope scope(gather_event);
    local = grid_->gather();
  }
  G2PReport report;
  {
    LogScope scope(g2p_event);
    report = g2p<dim>(local, *grid_, materials_, transfer_, dt, lower_, upper_, particles_, open_faces_);
    grid_->end_g2p();
  }

  // 4. Migration, after the step's one reduction.
  {
    LogScope scope(migrate_event);
    leavers_.clear();
    for (const std::size_t p : report.left_owned) {
      const int rank = grid_->owner_rank(grid_->owner_node(&particles_.x[dim * p]));
      leavers_.push_back({p, rank});
      if (!migrator_->reachable(rank) && report.bad_particle == G2PReport::none) {
        report.bad_particle = p;
        report.problem = "moved past the neighbouring subdomain (the step was unstable)";
      }
    }
    // One reduction per step: the fastest particle (for the next dt), whether any blew up,
    // whether any rank was asked to stop (SIGTERM at a job's wall-time limit), and whether
    // rank 0 wants a progress line (which then sums the particle counts).
    // So do rank 0's clock's wishes: a checkpoint (output.checkpoint_wall_interval) and a stop
    // before the wall-time budget runs out.
    signal_for_tests(steps + 1, rank_);
    double mine[6] = {report.max_speed, report.bad_particle == G2PReport::none ? 0.0 : 1.0,
                      stop_signal() ? 1.0 : 0.0, progress_wanted_ ? 1.0 : 0.0,
                      checkpoint_wanted_ ? 1.0 : 0.0, budget_wanted_ ? 1.0 : 0.0};
    double all[6];
    FIRN_MPI(MPI_Allreduce(mine, all, 6, MPI_DOUBLE, MPI_MAX, comm_));
    if (all[1] > 0) report_failure(report.bad_particle, report.problem, dt);
    state_.max_speed = all[0];
    stop_requested_ = all[2] > 0;
    progress_agreed_ = all[3] > 0;
    checkpoint_agreed_ = all[4] > 0;
    budget_agreed_ = all[5] > 0;
    if (!report.left_domain.empty()) remove_outflow(report.left_domain);
    migrator_->migrate(particles_, leavers_);
  }
  state_.time += dt;
  state_.dt = dt;
  ++state_.step;
  state_.frame_written = false;
  step_seconds_ = std::chrono::duration<double>(Clock::now() - t0).count();
  state_.stepping_seconds += step_seconds_;
  state_.particle_steps += double(particles_.size());
  yielded_particle_steps_ += double(report.yielded);
}

/// The particles that left the domain through an open face (ascending local indices, none of
/// them a leaver): counted into this rank's share of the outflow and removed, before the
/// migration, so no stencil outside the grid's padding is ever used. The leavers' indices are
/// shifted past the removed ones (both lists ascend).
template <int dim>
void Simulation<dim>::remove_outflow(const std::vector<std::size_t>& gone) {
  std::vector<char> flag(particles_.size(), 0);
  for (const std::size_t p : gone) {
    flag[p] = 1;
    state_.mass_out += particles_.mass[p];
  }
  state_.particles_out += long(gone.size());
  std::size_t k = 0;
  for (auto& leaver : leavers_) {
    while (k < gone.size() && gone[k] < leaver.index) ++k;
    leaver.index -= k;
  }
  particles_.remove_if(flag);
}

/// Collective: agree on the smallest failing particle id, have its rank describe it, and stop
/// every rank with the same message.
template <int dim>
void Simulation<dim>::report_failure(std::size_t bad, const char* problem, double dt) const {
  const bool mine = bad != G2PReport::none;
  const std::uint64_t my_id = mine ? particles_.id[bad] : UINT64_MAX;
  std::uint64_t id = 0;
  FIRN_MPI(MPI_Allreduce(&my_id, &id, 1, MPI_UINT64_T, MPI_MIN, comm_));
  int holder = (mine && my_id == id) ? rank_ : -1, root = 0;
  FIRN_MPI(MPI_Allreduce(&holder, &root, 1, MPI_INT, MPI_MAX, comm_));
  char text[512] = {0};
  if (rank_ == root) {
    std::string where;
    for (int d = 0; d < dim; ++d) where += (d ? ", " : "") + std::to_string(particles_.x[dim * bad + d]);
    std::snprintf(text, sizeof text,
                  "step %ld, time %.6g s (dt %.3g s): particle id %llu at (%s) %s. Try a smaller time.cfl or "
                  "time.dt.",
                  state_.step + 1, state_.time + dt, dt, static_cast<unsigned long long>(id), where.c_str(), problem);
  }
  FIRN_MPI(MPI_Bcast(text, sizeof text, MPI_CHAR, root, comm_));
  throw StepFailure(text);
}

template <int dim>
Totals Simulation<dim>::totals() const {
  return particle_totals<dim>(comm_, particles_, materials_, gravity_, lower_, state_.mass_out, state_.particles_out);
}

template <int dim>
DiagnosticsRow Simulation<dim>::diagnostics_row(double dt) {
  const Totals t = totals();
  DiagnosticsRow row = firn::diagnostics_row(t, state_.step, state_.time, dt, size_, state_.stepping_seconds);
  // The extra columns, in diagnostics_columns()'s order: the integrator's counts since the last
  // row (also those a checkpoint set aside), then with an open face the outflow so far.
  row.extra = integrator_->take_diagnostics();
  for (std::size_t k = 0; k < row.extra.size() && k < state_.pending_diagnostics.size(); ++k)
    row.extra[k] += state_.pending_diagnostics[k];
  state_.pending_diagnostics.clear();
  if (open_faces_) {
    row.extra.push_back(t.mass_out);
    row.extra.push_back(double(t.particles_out));
  }
  return row;
}

template <int dim>
void Simulation<dim>::write_frame(Output& out) {
  const double t0 = wall_seconds();
  firn::write_frame<dim>(out, {particles_, materials_, transfer_, *grid_, scene_.output.grid}, state_.frame,
                         state_.step, state_.time);
  ++state_.frame;
  state_.frame_written = true;
  frame_seconds_ = wall_seconds() - t0;
}

template <int dim>
std::string Simulation<dim>::checkpoint(Output& out) {
  static const PetscLogEvent event = register_log_event("FirnCheckpoint");
  LogScope scope(event);
  const double t0 = wall_seconds();
  // The integrator's counts since the last row go into the state, for the next row to add.
  const std::vector<double> counts = integrator_->take_diagnostics();
  state_.pending_diagnostics.resize(std::max(state_.pending_diagnostics.size(), counts.size()), 0.0);
  for (std::size_t k = 0; k < counts.size(); ++k) state_.pending_diagnostics[k] += counts[k];
  // The throughput counters as totals over the ranks (rank 0 holds the particle-steps).
  RunState saved = state_;
  FIRN_MPI(MPI_Allreduce(&state_.stepping_seconds, &saved.stepping_seconds, 1, MPI_DOUBLE, MPI_MAX, comm_));
  FIRN_MPI(MPI_Allreduce(&state_.particle_steps, &saved.particle_steps, 1, MPI_DOUBLE, MPI_SUM, comm_));
  // So is the outflow (each rank holds its share), with the shares of the mass in rank order.
  FIRN_MPI(MPI_Allreduce(&state_.mass_out, &saved.mass_out, 1, MPI_DOUBLE, MPI_SUM, comm_));
  FIRN_MPI(MPI_Allreduce(&state_.particles_out, &saved.particles_out, 1, MPI_LONG, MPI_SUM, comm_));
  saved.mass_out_shares.assign(std::size_t(size_), 0.0);
  FIRN_MPI(MPI_Allgather(&state_.mass_out, 1, MPI_DOUBLE, saved.mass_out_shares.data(), 1, MPI_DOUBLE, comm_));
  last_checkpoint_ = write_checkpoint<dim>(comm_, out.directory(),
                                           {particles_, *grid_, saved, scene_.text, scene_.physics_keys},
                                           scene_.output.checkpoints_kept);
  last_checkpoint_step_ = state_.step;
  last_checkpoint_wall_ = wall_seconds();
  checkpoint_seconds_ = last_checkpoint_wall_ - t0;
  if (rank_ == 0) {
    std::printf("checkpoint: step=%ld time=%.9g file=%s\n", state_.step, state_.time, last_checkpoint_.c_str());
    std::fflush(stdout);
  }
  return last_checkpoint_;
}

/// Collective (agreed in the step's reduction): the particle count of all ranks, printed by rank 0.
template <int dim>
void Simulation<dim>::print_progress(double wall, double dt) const {
  unsigned long long mine = particles_.size(), total = 0;
  FIRN_MPI(MPI_Reduce(&mine, &total, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, 0, comm_));
  if (rank_ != 0) return;
  const TimeSpec& T = scene_.time;
  const double eta = state_.time > 0 ? wall * (T.end - state_.time) / state_.time : 0.0;
  std::printf("step %ld  t = %.6g / %.6g s  dt = %.3e s  particles %llu  wall %.1f s  ETA %.1f s\n", state_.step,
              state_.time, T.end, dt, total, wall, eta);
  std::fflush(stdout);
}

template <int dim>
void Simulation<dim>::run(Output* out) {
  const TimeSpec& T = scene_.time;
  const OutputSpec& O = scene_.output;
  const double eps = 1e-12 * T.end;
  const double interval = O.interval > 0 ? O.interval : T.end;
  auto append_row = [&](double dt) { out->append_diagnostics(diagnostics_row(dt)); };
  auto diagnostics_due = [&] { return out && O.diagnostics_interval > 0 && state_.step % O.diagnostics_interval == 0; };
  auto scheduled_row = [&](double dt) {
    append_row(dt);
    state_.diagnostics_step = state_.step;
  };
  // Checkpoints come before any off-schedule output of their step (the last frame and row of a
  // stop), so a run restarted from one drops that output and writes what a run that never
  // stopped writes.
  auto checkpoint_once = [&] {
    if (out && last_checkpoint_step_ != state_.step) checkpoint(*out);
  };
  if (state_.step == 0 && state_.frame == 0) {  // a fresh run: frame 0 is the initial state
    if (out) {
      write_frame(*out);
      scheduled_row(0.0);
    }
    state_.frame_written = true;
  }
  // A checkpoint holds about twice a frame's bytes: until one is written, that is its estimate.
  auto checkpoint_estimate = [&] { return checkpoint_seconds_ > 0 ? checkpoint_seconds_ : 2 * frame_seconds_; };
  const auto wall0 = Clock::now();
  auto last_progress = wall0;
  last_checkpoint_wall_ = wall_seconds();
  while (state_.time < T.end - eps) {
    double dt = stable_dt();
    dt = std::min(dt, T.end - state_.time);
    if (!T.dt) dt = std::min(dt, state_.next_output - state_.time);  // adaptive steps land on frame times
    // Rank 0's clock, agreed in the step's reduction: a progress line, a checkpoint by wall
    // time, and the budget: stop after this step if the next one, a checkpoint and a frame
    // might not fit (each predicted from the last one taken).
    const double now = wall_seconds();
    progress_wanted_ = rank_ == 0 && std::chrono::duration<double>(Clock::now() - last_progress).count() >= O.progress_seconds;
    checkpoint_wanted_ = rank_ == 0 && O.checkpoint_wall_interval > 0 && now - last_checkpoint_wall_ >= O.checkpoint_wall_interval;
    budget_wanted_ = rank_ == 0 && T.max_wall_seconds > 0 &&
                     now + 2 * step_seconds_ + checkpoint_estimate() + frame_seconds_ >= T.max_wall_seconds;
    const double time_before = state_.time;
    step(dt);
    dt = state_.dt;  // the step taken (the implicit update may have halved it)
    if (diagnostics_due()) scheduled_row(dt);
    if (state_.time >= state_.next_output - eps) {
      if (out) write_frame(*out);
      state_.frame_written = true;
      // The first frame time after now, in closed form (a loop over intervals would spin for
      // an interval far below the time, e.g. 1e-300).
      state_.next_output = (std::floor((state_.time + eps) / interval) + 1) * interval;
    }
    // output.checkpoint_interval: the step crossed a multiple of it.
    const bool checkpoint_due =
        O.checkpoint_interval > 0 &&
        std::floor((state_.time + eps) / O.checkpoint_interval) > std::floor((time_before + eps) / O.checkpoint_interval);
    if (checkpoint_due || checkpoint_agreed_) checkpoint_once();
    if (stop_requested_ || budget_agreed_) {
      // Asked to stop (every rank knows, from the step's reduction): save what we have.
      checkpoint_once();
      if (out && !state_.frame_written) write_frame(*out);
      if (out && O.diagnostics_interval > 0 && !diagnostics_due()) append_row(dt);
      char budget_text[64];
      std::snprintf(budget_text, sizeof budget_text, "%g s, at %.1f s", T.max_wall_seconds, wall_seconds());
      const std::string why = stop_requested_ ? "stopped by a signal"
                                              : "stopped by the wall-time budget (" + std::string(budget_text) + ")";
      const std::string saved = out ? "checkpoint " + last_checkpoint_ + " (continue with --restart latest)"
                                    : "no checkpoint (output.enabled = false)";
      char text[1024];
      std::snprintf(text, sizeof text, "%s at step %ld, time %.9g s of %.9g s; the last frame is %d; %s", why.c_str(),
                    state_.step, state_.time, T.end, state_.frame - 1, saved.c_str());
      throw Interrupted(text);
    }
    if (progress_agreed_) {
      last_progress = Clock::now();
      print_progress(std::chrono::duration<double>(last_progress - wall0).count(), dt);
    }
  }
  // The end: with output.checkpoint_interval a last checkpoint, from which a later run with a
  // larger time.end can continue.
  if (O.checkpoint_interval > 0) checkpoint_once();
  if (out && !state_.frame_written) write_frame(*out);
  if (out && O.diagnostics_interval > 0 && !diagnostics_due()) append_row(state_.dt);
}

template class Simulation<2>;
template class Simulation<3>;

}  // namespace firn
