// firn's run from a parsed scene: the simulation, the --check report, the output directory, the
// run and the summary line that scripts read.
#include "firn/run.hpp"

#include <cstdio>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "firn/check.hpp"
#include "firn/checkpoint.hpp"
#include "firn/collective.hpp"
#include "firn/estimate.hpp"
#include "firn/signals.hpp"
#include "firn/simulation.hpp"

namespace firn {

namespace {

const char* phase = "starting";  // what run_phase() reports

/// Collective: the summary line's communication fields (README, "Console output"), from every
/// rank's counters: for each exchange the sum over the ranks and the largest rank's value
/// (NAME_max), then the halo bytes (both exchanges) and migration bytes per step, summed and the
/// largest rank's. Two reductions, once per run.
std::string comm_summary(MPI_Comm comm, const CommCounters& c, long steps) {
  struct Field {
    std::string name;
    std::uint64_t value;
    bool with_max;
  };
  std::vector<Field> fields;
  auto traffic = [&](const std::string& name, const Traffic& t) {
    fields.push_back({name + "_bytes", t.bytes, true});
    fields.push_back({name + "_messages", t.messages, true});
  };
  auto migration = [&](const std::string& name, const MigrationTraffic& m) {
    traffic(name, m.particles);
    fields.push_back({name + "_particles", m.moved, true});
    fields.push_back({name + "_count_bytes", m.counts.bytes, false});
    fields.push_back({name + "_count_messages", m.counts.messages, false});
  };
  traffic("halo_p2g", c.halo_p2g);
  traffic("halo_g2p", c.halo_g2p);
  migration("migrate", c.migrate);
  migration("rebalance", c.rebalance);
  const std::size_t totals = fields.size();
  fields.push_back({"halo_bytes_per_step", c.halo_p2g.bytes + c.halo_g2p.bytes, true});
  fields.push_back({"migrate_bytes_per_step", c.migrate.particles.bytes, true});

  std::vector<unsigned long long> mine, sum(fields.size()), max(fields.size());
  for (const Field& f : fields) mine.push_back(f.value);
  FIRN_MPI(MPI_Allreduce(mine.data(), sum.data(), int(mine.size()), MPI_UNSIGNED_LONG_LONG, MPI_SUM, comm));
  FIRN_MPI(MPI_Allreduce(mine.data(), max.data(), int(mine.size()), MPI_UNSIGNED_LONG_LONG, MPI_MAX, comm));
  std::ostringstream out;
  for (std::size_t k = 0; k < totals; ++k) {
    out << ' ' << fields[k].name << '=' << sum[k];
    if (fields[k].with_max) out << ' ' << fields[k].name << "_max=" << max[k];
  }
  char text[96];
  for (std::size_t k = totals; k < fields.size(); ++k) {
    const double per = steps > 0 ? 1.0 / double(steps) : 0.0;
    std::snprintf(text, sizeof text, " %s=%.6e %s_max=%.6e", fields[k].name.c_str(), double(sum[k]) * per,
                  fields[k].name.c_str(), double(max[k]) * per);
    out << text;
  }
  return out.str();
}

/// --check: what the scene makes (particles, grid, memory, first dt), printed by rank 0.
template <int dim>
void print_check_report(const Simulation<dim>& sim, const Totals& t0, const RunEstimate& e) {
  int rank = 0, size = 1;
  FIRN_MPI(MPI_Comm_rank(sim.grid().comm(), &rank));
  FIRN_MPI(MPI_Comm_size(sim.grid().comm(), &size));
  if (rank != 0) return;
  const Scene& scene = sim.scene();
  const auto& nodes = sim.grid().nodes();
  const double grid_nodes = double(nodes[0]) * nodes[1] * nodes[2];
  std::printf("scene %s: valid\n", scene.file.c_str());
  std::printf("dimension %d, particles %llu, mass %.6g kg\n", dim, t0.particles, t0.mass);
  std::printf("grid %lld", static_cast<long long>(nodes[0]));
  for (int d = 1; d < dim; ++d) std::printf(" x %lld", static_cast<long long>(nodes[d]));
  std::printf(" nodes (%.0f, including %d padding node(s) per side), cell size %g m\n", grid_nodes,
              sim.grid().pad(), scene.domain.cell_size);
  std::printf("estimated memory %.1f MiB (particles %.1f MiB, grid %.1f MiB, libraries and buffers %.0f MiB per rank), %.1f MiB per rank on %d rank(s)\n",
              e.memory_per_rank * size / 1048576.0, e.particles * e.particle_bytes / 1048576.0,
              e.grid_nodes * e.node_bytes / 1048576.0, (kLibraryBytes + kPieceBufferBytes) / 1048576.0,
              e.memory_per_rank / 1048576.0, size);
  if (scene.output.enabled)
    std::printf("estimated output %s: %.0f frames of %s, %d checkpoint(s) of %s\n", format_bytes(e.output_bytes).c_str(),
                e.frames, format_bytes(e.frame_bytes).c_str(), scene.output.checkpoints_kept,
                format_bytes(e.checkpoint_bytes).c_str());
  std::printf("first dt %.6e s (%s)\n", sim.stable_dt(), scene.time.dt ? "fixed" : "cfl");
}

/// "path = value" lines that are in `a` but not in `b`, by path: the physics keys a restart
/// would change, for the message.
std::string differing_keys(const std::string& checkpoint, const std::string& scene) {
  auto lines = [](const std::string& text) {
    std::set<std::string> out;
    std::istringstream in(text);
    for (std::string line; std::getline(in, line);) out.insert(line);
    return out;
  };
  const std::set<std::string> a = lines(checkpoint), b = lines(scene);
  auto key = [](const std::string& line) { return line.substr(0, line.find(" = ")); };
  auto value_in = [&](const std::set<std::string>& set, const std::string& k) -> std::string {
    for (const std::string& line : set)
      if (key(line) == k) return line.substr(k.size() + 3);
    return "(absent)";
  };
  std::set<std::string> keys;
  for (const std::string& line : a)
    if (!b.count(line)) keys.insert(key(line));
  for (const std::string& line : b)
    if (!a.count(line)) keys.insert(key(line));
  std::string text;
  int shown = 0;
  for (const std::string& k : keys) {
    if (shown++ == 5) {
      text += "; and " + std::to_string(keys.size() - 5) + " more";
      break;
    }
    text += (text.empty() ? "" : "; ") + k + ": " + value_in(a, k) + " in the checkpoint, " + value_in(b, k) +
            " in the scene";
  }
  return text;
}

/// --restart: the checkpoint to continue from (checked against the scene), or none ("auto"
/// in a directory without checkpoints). Collective; bad input throws SceneError everywhere.
std::optional<CheckpointHeader> find_restart(MPI_Comm comm, const Scene& scene, const std::string& restart) {
  if (restart.empty()) return std::nullopt;
  std::string path = restart;
  const std::string& directory = scene.output.directory;
  if (restart == "latest" || restart == "auto") {
    if (!scene.output.enabled)
      throw SceneError("--restart " + restart + ": output.enabled = false, so there is no output directory to continue");
    path = latest_checkpoint(comm, directory);
    if (path.empty() && restart == "latest")
      throw SceneError("--restart latest: no checkpoint in " + directory + " (use --restart auto to start afresh then)");
    if (path.empty()) {
      if (comm_rank(comm, "restart") == 0) std::printf("restart: no checkpoint in %s, starting at step 0\n", directory.c_str());
      return std::nullopt;
    }
  }
  CheckpointHeader header = read_checkpoint_header(comm, path);
  if (header.dim != scene.domain.dim)
    throw SceneError(path + ": a " + std::to_string(header.dim) + "-D checkpoint, the scene " + scene.file + " is " +
                     std::to_string(scene.domain.dim) + "-D");
  if (header.physics_keys != scene.physics_keys)
    throw SceneError(path + ": written by a run of another scene: " + differing_keys(header.physics_keys, scene.physics_keys) +
                     " (only time.end, time.max_wall_seconds and [output] may change on a restart)");
  if (header.state.time >= scene.time.end * (1 - 1e-12))
    throw SceneError(path + ": at time " + std::to_string(header.state.time) + " s, not before time.end = " +
                     std::to_string(scene.time.end) + " s: nothing to continue (raise time.end)");
  return header;
}

/// Continues `sim` from the checkpoint: its particles (each rank's own on the same number of
/// ranks, else even slabs moved to their owners) and its run state.
template <int dim>
void restore_from(Simulation<dim>& sim, MPI_Comm comm, const CheckpointHeader& header) {
  int size = 1, rank = 0;
  FIRN_MPI(MPI_Comm_size(comm, &size));
  FIRN_MPI(MPI_Comm_rank(comm, &rank));
  const bool same_ranks = header.ranks() == size;
  Particles<dim> particles = read_checkpoint_particles<dim>(comm, header, same_ranks);
  std::string bad;
  for (std::size_t p = 0; p < particles.size() && bad.empty(); ++p)
    if (particles.material[p] < 0 || std::size_t(particles.material[p]) >= sim.materials().size())
      bad = header.path + ":/particles/material: index " + std::to_string(particles.material[p]) + " of particle id " +
            std::to_string(particles.id[p]) + " is not one of the scene's " + std::to_string(sim.materials().size()) +
            " materials";
  agree_or_throw<SceneError>(comm, bad, header.path);
  typename Grid<dim>::Ranges ranges;
  if (same_ranks)
    for (int d = 0; d < 3; ++d) ranges[d].assign(header.ranges[d].begin(), header.ranges[d].end());
  RunState state = header.state;  // its throughput counters are totals: rank 0 carries them on
  if (rank != 0) state.particle_steps = 0;
  // So is the outflow; on as many ranks each takes its own share of the mass back (the counts
  // are exact, so only their total matters).
  if (rank != 0) state.particles_out = 0;
  if (same_ranks && state.mass_out_shares.size() == std::size_t(size))
    state.mass_out = state.mass_out_shares[std::size_t(rank)];
  else if (rank != 0)
    state.mass_out = 0;
  sim.restore(state, std::move(particles), ranges);
  if (rank == 0)
    std::printf("restart: from %s (step %ld, time %.9g s, %llu particles, written on %d rank(s))\n", header.path.c_str(),
                header.step, header.time, header.particles, header.ranks());
}

/// Set up, then --check or the run with its summary line (rank 0).
template <int dim>
int run_dim(MPI_Comm comm, const Scene& scene, const RunOptions& options) {
  int rank = 0;
  FIRN_MPI(MPI_Comm_rank(comm, &rank));
  // What the run will cost, from the scene alone; refused before anything is allocated if it
  // cannot run (or should not: the soft limits, unless --ignore-limits).
  int size = 1;
  FIRN_MPI(MPI_Comm_size(comm, &size));
  const RunEstimate estimate = estimate_run(scene, size);
  check_limits(comm, scene, estimate, options.ignore_limits);
  phase = "reading the checkpoint";
  const std::optional<CheckpointHeader> from = find_restart(comm, scene, options.restart);
  phase = "setting up (seeding the particles, building the grid)";
  Simulation<dim> sim(comm, scene, from ? Simulation<dim>::Seeding::none : Simulation<dim>::Seeding::lattice);
  if (from) restore_from(sim, comm, *from);
  const Totals t0 = sim.totals();
  if (options.after_setup) options.after_setup();
  if (options.check_only) {
    print_check_report(sim, t0, estimate);
    return 0;
  }
  std::unique_ptr<Output> out;
  end_of_setup();  // from here a signal is a clean stop, with a checkpoint
  phase = "running";
  if (scene.output.enabled) {
    if (from) {
      // The frames and rows up to the checkpoint stay; what the stopped run wrote after it goes.
      // Output checks all of it before it changes anything, and every rank fails alike.
      const RunState& state = sim.state();
      try {
        out = std::make_unique<Output>(comm, scene.output.directory, dim,
                                       Output::Resume{state.frame, state.step, state.diagnostics_step},
                                       sim.diagnostics_columns());
      } catch (const std::runtime_error& e) {
        throw SceneError(std::string(e.what()) + " (continuing the output of " + from->path + ")");
      }
    } else {
      out = std::make_unique<Output>(comm, scene.output.directory, dim, sim.diagnostics_columns());
    }
    out->write_text("scene.toml", scene.text);  // exactly what ran, --set overrides included
  }
  sim.run(out.get());
  if (out) out->close();
  // Throughput over all ranks: every particle-step, divided by the slowest rank's stepping time.
  const Totals t = sim.totals();
  double seconds = sim.stepping_seconds();
  FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, &seconds, 1, MPI_DOUBLE, MPI_MAX, comm));
  double particle_steps = sim.particle_steps();
  FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, &particle_steps, 1, MPI_DOUBLE, MPI_SUM, comm));
  // Fields appended, so readers of the first four keep working: with a plastic material how many
  // particle-steps yielded (the benchmarks' clamp share), then with an open face the outflow.
  char outflow[96] = "";
  if (scene.domain.has_open_face())
    std::snprintf(outflow, sizeof outflow, " particles_out=%llu mass_out=%.17g", t.particles_out, t.mass_out);
  // Then the plastic scenes' yielded particle-steps and what the ranks sent (appended too; the
  // communication always there, zero on one rank, and last).
  double yielded = sim.yielded_particle_steps();
  FIRN_MPI(MPI_Allreduce(MPI_IN_PLACE, &yielded, 1, MPI_DOUBLE, MPI_SUM, comm));
  char plastic[64] = "";
  if (sim.particles().state_width > 0) std::snprintf(plastic, sizeof plastic, " yielded_particle_steps=%.0f", yielded);
  const std::string comm_fields = comm_summary(comm, sim.comm_counters(), sim.steps());
  if (rank == 0)
    std::printf("summary: steps=%ld particles=%llu stepping_seconds=%.6f particle_steps_per_second=%.6e%s%s%s\n",
                sim.steps(), t.particles, seconds, seconds > 0 ? particle_steps / seconds : 0.0, outflow, plastic,
                comm_fields.c_str());
  return 0;
}

}  // namespace

const char* run_phase() { return phase; }

int run_scene(MPI_Comm comm, const Scene& scene, const RunOptions& options) {
  return scene.domain.dim == 2 ? run_dim<2>(comm, scene, options) : run_dim<3>(comm, scene, options);
}

}  // namespace firn
