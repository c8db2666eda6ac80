#include "firn/layout.hpp"

#include "firn/timing.hpp"

namespace firn {

bool particle_counts_drifted(MPI_Comm comm, std::size_t local_count, double tolerance) {
  int size = 1;
  FIRN_MPI(MPI_Comm_size(comm, &size));
  const double mine = double(local_count);
  double largest = 0, total = 0;
  FIRN_MPI(MPI_Allreduce(&mine, &largest, 1, MPI_DOUBLE, MPI_MAX, comm));
  FIRN_MPI(MPI_Allreduce(&mine, &total, 1, MPI_DOUBLE, MPI_SUM, comm));
  return largest > tolerance * total / size;
}

template <int dim>
void move_to_owners(Particles<dim>& particles, const Grid<dim>& grid, MigrationTraffic* traffic) {
  int size = 1;
  FIRN_MPI(MPI_Comm_size(grid.comm(), &size));
  std::vector<int> everyone;
  for (int r = 0; r < size; ++r)
    if (r != grid.rank()) everyone.push_back(r);
  Migrator<dim> to_anyone(grid.comm(), everyone, traffic);
  std::vector<typename Migrator<dim>::Leaver> leavers;
  for (std::size_t p = 0; p < particles.size(); ++p) {
    const int rank = grid.owner_rank(grid.owner_node(&particles.x[dim * p]));
    if (rank != grid.rank()) leavers.push_back({p, rank});
  }
  to_anyone.migrate(particles, leavers);
}

namespace {

template <int dim, class Kernel>
void sort_particles_with(Particles<dim>& particles, const Grid<dim>& grid, std::size_t materials) {
  const std::size_t n = particles.size();
  const NodeBox& own = grid.owned();
  const std::size_t nodes = std::size_t(own.count()) + 1;  // + 1: a particle not (yet) owned here
  // The key is computed again in each pass rather than stored: 4 bytes per particle less at the
  // peak.
  auto key = [&](std::size_t p) {
    const auto node = grid.template owner_node<Kernel>(&particles.x[dim * p]);
    const std::size_t local = own.contains(node) ? own.index(node[0], node[1], node[2]) : nodes - 1;
    return particles.material[p] * nodes + local;
  };
  // Often nothing moved far enough to reorder (a body moving as one keeps its order): one pass
  // that stops at the first particle out of order is then the whole sort.
  bool sorted = true;
  for (std::size_t p = 1, last = n > 0 ? key(0) : 0; p < n && sorted; ++p) {
    const std::size_t k = key(p);
    sorted = k >= last;
    last = k;
  }
  if (sorted) return;
  std::vector<std::uint32_t> start(materials * nodes + 1, 0);
  for (std::size_t p = 0; p < n; ++p) ++start[key(p) + 1];
  for (std::size_t k = 1; k < start.size(); ++k) start[k] += start[k - 1];
  std::vector<std::uint32_t> perm(n);
  for (std::size_t p = 0; p < n; ++p) perm[start[key(p)]++] = std::uint32_t(p);
  particles.permute(perm);
}

}  // namespace

template <int dim>
void sort_particles(Particles<dim>& particles, const Grid<dim>& grid, std::size_t materials) {
  static const PetscLogEvent event = register_log_event("FirnSort");
  LogScope scope(event);
  with_spline(grid.spline(), [&](auto kernel) { sort_particles_with<dim, decltype(kernel)>(particles, grid, materials); });
}

template void move_to_owners<2>(Particles<2>&, const Grid<2>&, MigrationTraffic*);
template void move_to_owners<3>(Particles<3>&, const Grid<3>&, MigrationTraffic*);
template void sort_particles<2>(Particles<2>&, const Grid<2>&, std::size_t);
template void sort_particles<3>(Particles<3>&, const Grid<3>&, std::size_t);

}  // namespace firn
