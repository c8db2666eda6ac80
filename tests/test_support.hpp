// Helpers shared by the MPI tests: scenes from strings, and the global particle state gathered
// to rank 0 and keyed by id (so runs on different rank counts can be compared particle by particle).
#pragma once

#include <mpi.h>
#include <petscsys.h>

#include <map>
#include <string>
#include <vector>

#include "firn/scene.hpp"
#include "firn/simulation.hpp"

namespace firn::test {

/// Rank in PETSC_COMM_WORLD, its size, and a sum over it: the tests' one-line collectives.
inline int world_rank() {
  int r = 0;
  MPI_Comm_rank(PETSC_COMM_WORLD, &r);
  return r;
}
inline int world_size() {
  int n = 1;
  MPI_Comm_size(PETSC_COMM_WORLD, &n);
  return n;
}

inline double allsum(double x) {
  double s = 0;
  MPI_Allreduce(&x, &s, 1, MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
  return s;
}

/// A 2-D jelly block thrown along a long tank (2 m by 0.4 m, the block 0.8 m long at 2 m/s, no
/// gravity), rebalanced every 5 steps: it leaves its initial share of the split.
inline const char* thrown_block = R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [2.0, 0.4]
cell_size = 0.02
rebalance_interval = 5
[time]
end = 1.0
[physics]
gravity = [0.0, 0.0]
[materials.jelly]
model = "neo_hookean"
youngs_modulus = 2e4
[[bodies]]
material = "jelly"
shape = "box"
lower = [0.05, 0.1]
upper = [0.85, 0.3]
velocity = [2.0, 0.0]
[output]
directory = "unused"
)";

inline Scene scene_from(const std::string& toml, const std::vector<std::string>& overrides = {}) {
  return parse_scene(toml, "test.toml", overrides);
}

/// Per particle: position, velocity, F, mass (dim + dim + dim*dim + 1 values).
using State = std::vector<double>;

/// Collective over the simulation's communicator; the map is filled on its rank 0 only.
template <int dim>
std::map<std::uint64_t, State> gather_by_id(const Simulation<dim>& sim, MPI_Comm comm) {
  const auto& P = sim.particles();
  constexpr int W = 2 * dim + dim * dim + 1;
  std::vector<double> mine;
  std::vector<unsigned long long> ids(P.id.begin(), P.id.end());
  for (std::size_t p = 0; p < P.size(); ++p) {
    for (int d = 0; d < dim; ++d) mine.push_back(P.x[dim * p + d]);
    for (int d = 0; d < dim; ++d) mine.push_back(P.v[dim * p + d]);
    for (int k = 0; k < dim * dim; ++k) mine.push_back(P.F[dim * dim * p + k]);
    mine.push_back(P.mass[p]);
  }
  int rank = 0, size = 1;
  MPI_Comm_rank(comm, &rank);
  MPI_Comm_size(comm, &size);
  int n = int(P.size());
  std::vector<int> counts(size), displs(size + 1, 0), wcounts(size), wdispls(size);
  MPI_Gather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, comm);
  for (int r = 0; r < size; ++r) {
    displs[r + 1] = displs[r] + counts[r];
    wcounts[r] = counts[r] * W;
    wdispls[r] = displs[r] * W;
  }
  std::vector<unsigned long long> all_ids(rank == 0 ? displs[size] : 0);
  std::vector<double> all(rank == 0 ? std::size_t(displs[size]) * W : 0);
  MPI_Gatherv(ids.data(), n, MPI_UNSIGNED_LONG_LONG, all_ids.data(), counts.data(), displs.data(),
              MPI_UNSIGNED_LONG_LONG, 0, comm);
  MPI_Gatherv(mine.data(), n * W, MPI_DOUBLE, all.data(), wcounts.data(), wdispls.data(), MPI_DOUBLE, 0, comm);
  std::map<std::uint64_t, State> out;
  if (rank == 0)
    for (std::size_t q = 0; q < all_ids.size(); ++q) {
      State& s = out[all_ids[q]];
      if (!s.empty()) s.push_back(-1e300);  // duplicate id: poison, so size checks fail
      s.insert(s.end(), all.begin() + q * W, all.begin() + (q + 1) * W);
    }
  return out;
}

}  // namespace firn::test
