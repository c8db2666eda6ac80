// firn's run from a parsed scene: the simulation, the --check report, the output directory, the
// run and the summary line that scripts read.
#include "firn/run.hpp"

#include <cstdio>
#include <memory>

#include "firn/check.hpp"
#include "firn/simulation.hpp"

namespace firn {

namespace {

/// --check: what the scene makes (particles, grid, memory, first dt), printed by rank 0.
template <int dim>
void print_check_report(const Simulation<dim>& sim, const Totals& t0) {
  int rank = 0;
  FIRN_MPI(MPI_Comm_rank(sim.grid().comm(), &rank));
  if (rank != 0) return;
  const Scene& scene = sim.scene();
  const auto& nodes = sim.grid().nodes();
  const double grid_nodes = double(nodes[0]) * nodes[1] * nodes[2];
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

/// Set up, then --check or the run with its summary line (rank 0).
template <int dim>
int run_dim(MPI_Comm comm, const Scene& scene, const RunOptions& options) {
  int rank = 0;
  FIRN_MPI(MPI_Comm_rank(comm, &rank));
  Simulation<dim> sim(comm, scene);
  const Totals t0 = sim.totals();
  if (options.after_setup) options.after_setup();
  if (options.check_only) {
    print_check_report(sim, t0);
    return 0;
  }
  std::unique_ptr<Output> out;
  if (scene.output.enabled) {
    out = std::make_unique<Output>(comm, scene.output.directory, dim, sim.diagnostics_columns());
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

}  // namespace firn
