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

template <int dim>
void sort_particles(Particles<dim>& particles, const Grid<dim>& grid, std::size_t materials) {
  static const PetscLogEvent event = register_log_event("FirnSort");
  LogScope scope(event);
  const std::size_t n = particles.size();
  const NodeBox& own = grid.owned();
  const std::size_t nodes = std::size_t(own.count()) + 1;  // + 1: a particle not (yet) owned here
  // The key is computed twice rather than stored: 4 bytes per particle less at the peak.
  auto key = [&](std::size_t p) {
    const auto node = grid.owner_node(&particles.x[dim * p]);
    const std::size_t local = own.contains(node) ? own.index(node[0], node[1], node[2]) : nodes - 1;
    return particles.material[p] * nodes + local;
  };
  std::vector<std::uint32_t> start(materials * nodes + 1, 0);
  for (std::size_t p = 0; p < n; ++p) ++start[key(p) + 1];
  for (std::size_t k = 1; k < start.size(); ++k) start[k] += start[k - 1];
  std::vector<std::uint32_t> perm(n);
  bool identity = true;
  for (std::size_t p = 0; p < n; ++p) {
    const std::uint32_t q = start[key(p)]++;
    perm[q] = std::uint32_t(p);
    identity = identity && q == p;
  }
  if (!identity) particles.permute(perm);  // often nothing moved far enough to reorder
}

template void move_to_owners<2>(Particles<2>&, const Grid<2>&, MigrationTraffic*);
template void move_to_owners<3>(Particles<3>&, const Grid<3>&, MigrationTraffic*);
template void sort_particles<2>(Particles<2>&, const Grid<2>&, std::size_t);
template void sort_particles<3>(Particles<3>&, const Grid<3>&, std::size_t);

}  // namespace firn
