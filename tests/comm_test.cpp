// Communication counters (comm_counters.hpp), run under mpirun on 1, 2, 3 and 4 ranks:
//  - halo: what Grid counts per scatter_add()/gather() (read from PETSc's scatter) equals the
//    count from the DMDA's split alone, on 2-D and 3-D grids, ghost width 1 and 2, 3 and 4 dof;
//  - migration: what a Migrator counts equals the particles that actually arrived elsewhere,
//    times the packed particle size; the move after a new split (move_to_owners) likewise;
//  - a Simulation: each step's migration count equals the particles whose rank changed (ids
//    gathered before and after the step), and its halo count the split's, step after step,
//    rebalancing included;
//  - on 1 rank every counter is zero.
#include <gtest/gtest.h>
#include <petsclog.h>

#include <algorithm>
#include <map>
#include <set>

#include "firn/layout.hpp"
#include "test_support.hpp"

using namespace firn;

namespace {

int world_size() {
  int size = 1;
  MPI_Comm_size(PETSC_COMM_WORLD, &size);
  return size;
}

/// Nodes in both boxes.
PetscInt overlap(const NodeBox& a, const NodeBox& b) {
  PetscInt n = 1;
  for (int d = 0; d < 3; ++d) {
    const PetscInt lo = std::max(a.start[d], b.start[d]);
    const PetscInt hi = std::min(a.start[d] + a.size[d], b.start[d] + b.size[d]);
    n *= std::max<PetscInt>(0, hi - lo);
  }
  return n;
}

/// What one rank must send in one halo exchange, from the DMDA's split alone (every rank's
/// owned and ghosted node boxes), independent of PETSc's scatter. With B_r the owned box of rank
/// r and G_r its ghosted box (B_r widened by the ghost width wherever the domain goes on):
///   P2G (ghosts summed into their owners): rank r sends |G_r \ B_r| dof 8 bytes, one message
///     to each rank q with G_r ∩ B_q non-empty;
///   G2P (owners fill the ghosts): rank r sends sum over q != r of |B_r ∩ G_q| dof 8 bytes, one
///     message to each q with B_r ∩ G_q non-empty.
template <int dim>
std::pair<Traffic, Traffic> expected_halo(const Grid<dim>& grid) {
  const int size = world_size(), me = grid.rank();
  auto flat = [](const NodeBox& b) {
    return std::array<long long, 6>{b.start[0], b.start[1], b.start[2], b.size[0], b.size[1], b.size[2]};
  };
  std::array<long long, 12> mine;
  const auto o = flat(grid.owned()), g = flat(grid.ghosted());
  std::copy(o.begin(), o.end(), mine.begin());
  std::copy(g.begin(), g.end(), mine.begin() + 6);
  std::vector<long long> all(12 * size);
  MPI_Allgather(mine.data(), 12, MPI_LONG_LONG, all.data(), 12, MPI_LONG_LONG, PETSC_COMM_WORLD);
  auto box = [&](int r, int which) {
    NodeBox b;
    for (int d = 0; d < 3; ++d) {
      b.start[d] = PetscInt(all[12 * r + 6 * which + d]);
      b.size[d] = PetscInt(all[12 * r + 6 * which + 3 + d]);
    }
    return b;
  };
  const std::uint64_t node_bytes = std::uint64_t(grid.dof()) * sizeof(double);
  Traffic p2g, g2p;
  p2g.bytes = std::uint64_t(grid.ghosted().count() - grid.owned().count()) * node_bytes;
  for (int q = 0; q < size; ++q) {
    if (q == me) continue;
    if (overlap(grid.ghosted(), box(q, 0)) > 0) ++p2g.messages;
    const PetscInt shared = overlap(grid.owned(), box(q, 1));
    if (shared > 0) g2p += {std::uint64_t(shared) * node_bytes, 1};
  }
  return {p2g, g2p};
}

/// PETSc's own count of what this rank has sent (its log's send counters, which its PetscSF
/// updates at every send): a second witness that the counted halo is what PETSc sent.
Traffic petsc_sent() {
  return {std::uint64_t(petsc_isend_len + petsc_send_len), std::uint64_t(petsc_isend_ct + petsc_send_ct)};
}

Traffic minus(const Traffic& a, const Traffic& b) { return {a.bytes - b.bytes, a.messages - b.messages}; }

template <int dim>
void expect_halo_counts(const Scene& scene, int dof, const std::string& what) {
  Grid<dim> grid(PETSC_COMM_WORLD, scene.domain, scene.physics.kernel, dof);
  CommCounters counters;
  grid.count_into(&counters);
  const auto [p2g, g2p] = expected_halo(grid);
  for (int exchange = 1; exchange <= 2; ++exchange) {  // counted per exchange, so twice is twice
    grid.begin_p2g();
    const Traffic before_p2g = petsc_sent();
    grid.scatter_add();
    const Traffic sent_p2g = minus(petsc_sent(), before_p2g);
    const Traffic before_g2p = petsc_sent();
    grid.gather();
    const Traffic sent_g2p = minus(petsc_sent(), before_g2p);
    grid.end_g2p();
    EXPECT_EQ(sent_p2g.bytes, p2g.bytes) << what << ": PETSc's log";
    EXPECT_EQ(sent_p2g.messages, p2g.messages) << what << ": PETSc's log";
    EXPECT_EQ(sent_g2p.bytes, g2p.bytes) << what << ": PETSc's log";
    EXPECT_EQ(sent_g2p.messages, g2p.messages) << what << ": PETSc's log";
    EXPECT_EQ(counters.halo_p2g.bytes, exchange * p2g.bytes) << what;
    EXPECT_EQ(counters.halo_p2g.messages, exchange * p2g.messages) << what;
    EXPECT_EQ(counters.halo_g2p.bytes, exchange * g2p.bytes) << what;
    EXPECT_EQ(counters.halo_g2p.messages, exchange * g2p.messages) << what;
  }
  // Every byte one rank sends, another receives: the totals of the two exchanges agree.
  EXPECT_EQ(test::allsum(double(p2g.bytes)), test::allsum(double(g2p.bytes))) << what;
  if (world_size() == 1) {
    EXPECT_EQ(counters.halo_p2g.bytes + counters.halo_g2p.bytes, 0u) << what;
    EXPECT_EQ(counters.halo_p2g.messages + counters.halo_g2p.messages, 0u) << what;
  } else {
    EXPECT_GT(counters.halo_p2g.bytes, 0u) << what << ": every rank has a neighbour";
  }
}

const char* box_3d = R"(
[domain]
dim = 3
lower = [0.0, 0.0, 0.0]
upper = [0.3, 0.24, 0.2]
cell_size = 0.02
[time]
end = 1.0
[materials.jelly]
model = "neo_hookean"
[[bodies]]
material = "jelly"
shape = "box"
lower = [0.05, 0.05, 0.05]
upper = [0.2, 0.15, 0.15]
[output]
directory = "unused"
)";

TEST(HaloCounts, EqualTheDmdaSplit2D) {
  for (const char* kernel : {"quadratic", "cubic"})
    for (const int dof : {3, 5})
      expect_halo_counts<2>(test::scene_from(test::thrown_block, {std::string("physics.kernel=\"") + kernel + "\""}), dof,
                            std::string(kernel) + " dof " + std::to_string(dof));
}

TEST(HaloCounts, EqualTheDmdaSplit3D) {
  for (const char* kernel : {"quadratic", "cubic"})
    expect_halo_counts<3>(test::scene_from(box_3d, {std::string("physics.kernel=\"") + kernel + "\""}), 4, kernel);
}

// Grid::exchange_sums (the explicit step's in-place exchange over the ghost nodes) leaves every
// node of the ghosted array with what DMLocalToGlobal (ADD) then DMGlobalToLocal give it, and
// sends what those two send. The local values differ by node and rank (and are not integers), so
// a ghost rooted at the wrong node or rank, or summed twice, shows.
template <int dim>
void expect_exchange_sums_as_scatter_and_gather(const Scene& scene, int dof, const std::string& what) {
  Grid<dim> grid(PETSC_COMM_WORLD, scene.domain, scene.physics.kernel, dof);
  CommCounters counters;
  grid.count_into(&counters);
  const NodeBox& g = grid.ghosted();
  const std::size_t n = std::size_t(g.count()) * dof;
  auto fill = [&](double* local) {
    for (PetscInt k = g.start[2]; k < g.start[2] + g.size[2]; ++k)
      for (PetscInt j = g.start[1]; j < g.start[1] + g.size[1]; ++j)
        for (PetscInt i = g.start[0]; i < g.start[0] + g.size[0]; ++i)
          for (int c = 0; c < dof; ++c)
            local[std::size_t(g.index(i, j, k)) * dof + c] =
                std::sin(1.0 + i + 7.0 * j + 31.0 * k + 0.1 * c) * (1.0 + 0.37 * grid.rank());
  };
  std::vector<double> reference(n), exchanged(n);
  fill(grid.begin_p2g());
  grid.scatter_add();
  const double* r = grid.gather();
  reference.assign(r, r + n);
  grid.end_g2p();
  const auto [p2g, g2p] = expected_halo(grid);
  fill(grid.begin_p2g());
  const Traffic before = petsc_sent();
  const double* e = grid.exchange_sums();
  const Traffic sent = minus(petsc_sent(), before);
  exchanged.assign(e, e + n);
  EXPECT_EQ(grid.gather(), e) << what << ": gather() after exchange_sums() exchanges nothing";
  grid.end_g2p();
  double worst = 0, scale = 0;
  for (std::size_t q = 0; q < n; ++q)
    worst = std::max(worst, std::abs(exchanged[q] - reference[q])), scale = std::max(scale, std::abs(reference[q]));
  EXPECT_LE(worst, 1e-14 * scale) << what;
  EXPECT_GT(scale, 0.0) << what;
  EXPECT_EQ(sent.bytes, p2g.bytes + g2p.bytes) << what << ": PETSc's log";
  EXPECT_EQ(sent.messages, p2g.messages + g2p.messages) << what << ": PETSc's log";
  EXPECT_EQ(counters.halo_p2g.bytes, 2 * p2g.bytes) << what;  // scatter_add() and exchange_sums()
  EXPECT_EQ(counters.halo_g2p.bytes, 2 * g2p.bytes) << what;
  EXPECT_EQ(counters.halo_p2g.messages, 2 * p2g.messages) << what;
  EXPECT_EQ(counters.halo_g2p.messages, 2 * g2p.messages) << what;
}

TEST(ExchangeSums, AsScatterAddThenGather2D) {
  for (const char* kernel : {"quadratic", "cubic"})
    expect_exchange_sums_as_scatter_and_gather<2>(
        test::scene_from(test::thrown_block, {std::string("physics.kernel=\"") + kernel + "\""}), 5, kernel);
}

TEST(ExchangeSums, AsScatterAddThenGather3D) {
  for (const char* kernel : {"quadratic", "cubic"})
    expect_exchange_sums_as_scatter_and_gather<3>(
        test::scene_from(box_3d, {std::string("physics.kernel=\"") + kernel + "\""}), 4, kernel);
}

/// Every particle's rank, by id, on every rank (small scenes only: all ids everywhere).
template <int dim>
std::map<std::uint64_t, int> ranks_by_id(const Particles<dim>& P) {
  const int size = world_size();
  int n = int(P.size());
  std::vector<int> counts(size), displs(size + 1, 0);
  MPI_Allgather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, PETSC_COMM_WORLD);
  for (int r = 0; r < size; ++r) displs[r + 1] = displs[r] + counts[r];
  std::vector<unsigned long long> mine(P.id.begin(), P.id.end()), all(displs[size]);
  MPI_Allgatherv(mine.data(), n, MPI_UNSIGNED_LONG_LONG, all.data(), counts.data(), displs.data(),
                 MPI_UNSIGNED_LONG_LONG, PETSC_COMM_WORLD);
  std::map<std::uint64_t, int> out;
  for (int r = 0; r < size; ++r)
    for (int q = displs[r]; q < displs[r + 1]; ++q) out[all[q]] = r;
  return out;
}

/// Particles that are on another rank in `after` than in `before` (the same ids in both).
std::uint64_t changed_rank(const std::map<std::uint64_t, int>& before, const std::map<std::uint64_t, int>& after) {
  std::uint64_t n = 0;
  for (const auto& [id, rank] : after) n += before.at(id) != rank;
  return n;
}

std::uint64_t allsum_u64(std::uint64_t x) {
  unsigned long long s = 0, mine = x;
  MPI_Allreduce(&mine, &s, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, PETSC_COMM_WORLD);
  return s;
}

// A Migrator over the grid's neighbours: rank r sends r + k + 1 particles to its k-th neighbour,
// none to its last one (an empty message is not counted). The counters must say what arrived.
TEST(MigrationCounts, EqualTheParticlesThatArrived) {
  const Scene scene = test::scene_from(box_3d);
  Simulation<3> sim(PETSC_COMM_WORLD, scene);
  Particles<3> P = sim.particles();
  const std::vector<int>& neighbours = sim.grid().neighbours();
  const int me = sim.grid().rank();
  MigrationTraffic traffic;
  Migrator<3> migrator(PETSC_COMM_WORLD, neighbours, &traffic);
  std::vector<Migrator<3>::Leaver> leavers;
  std::size_t p = 0;
  std::set<int> destinations;
  for (std::size_t k = 0; k + 1 < neighbours.size(); ++k)
    for (int i = 0; i < me + int(k) + 1 && p < P.size(); ++i, ++p) {
      leavers.push_back({p, neighbours[k]});
      destinations.insert(neighbours[k]);
    }
  const double before = test::allsum(double(P.size()));
  const double mine_before = double(P.size());
  migrator.migrate(P, leavers);
  const std::uint64_t packed = std::uint64_t(P.packed_doubles()) * sizeof(double);
  EXPECT_EQ(traffic.moved, leavers.size());
  EXPECT_EQ(traffic.particles.bytes, leavers.size() * packed);
  EXPECT_EQ(traffic.particles.messages, destinations.size());
  EXPECT_EQ(traffic.counts.bytes, neighbours.size() * sizeof(int));
  EXPECT_EQ(traffic.counts.messages, neighbours.size());
  // What left some rank arrived at another: the arrivals are the sum of the counted sends.
  const double arrived = double(P.size()) - (mine_before - double(leavers.size()));
  EXPECT_EQ(test::allsum(arrived), double(allsum_u64(traffic.moved)));
  EXPECT_EQ(test::allsum(double(P.size())), before);
  if (world_size() == 1) EXPECT_EQ(traffic.particles.bytes + traffic.counts.bytes, 0u);
  if (world_size() > 2) EXPECT_GT(allsum_u64(traffic.moved), 0u);
}

// move_to_owners after a new split: the counted particles are those whose owner changed.
TEST(MigrationCounts, MoveToOwnersCountsTheParticlesThatChangedRank) {
  const Scene scene = test::scene_from(test::thrown_block);
  Simulation<2> sim(PETSC_COMM_WORLD, scene);
  Particles<2> P = sim.particles();
  const auto before = ranks_by_id(P);
  // Another split: PETSc's equal node counts instead of the particle-balanced one.
  const Grid<2> other(PETSC_COMM_WORLD, scene.domain, scene.physics.kernel, 3);
  std::set<int> destinations;
  for (std::size_t p = 0; p < P.size(); ++p) {
    const int r = other.owner_rank(other.owner_node(&P.x[2 * p]));
    if (r != other.rank()) destinations.insert(r);
  }
  MigrationTraffic traffic;
  move_to_owners<2>(P, other, &traffic);
  const std::uint64_t moved = changed_rank(before, ranks_by_id(P));
  EXPECT_EQ(allsum_u64(traffic.moved), moved);
  EXPECT_EQ(traffic.particles.bytes, traffic.moved * P.packed_doubles() * sizeof(double));
  EXPECT_EQ(traffic.particles.messages, destinations.size());
  EXPECT_EQ(traffic.counts.messages, std::uint64_t(world_size() - 1));
  if (world_size() > 1) EXPECT_GT(moved, 0u) << "the two splits should differ";
}

// A block thrown along a tank (test::thrown_block, rebalancing every 5 steps) and a 3-D block thrown across a box.
// Step by step, the migration counter grows by the particles that changed rank (steps without a
// rebalance: exactly; a rebalance step may move a particle twice, so at least), its bytes by
// that times the packed size, and the halo counters by the split's exchange (expected_halo)
// of the grid the step used (a rebalance comes first in a step, so the grid after it).
template <int dim>
void expect_step_counts(const char* toml, const std::vector<std::string>& overrides, int steps, bool rebalances) {
  const Scene scene = test::scene_from(toml, overrides);
  Simulation<dim> sim(PETSC_COMM_WORLD, scene);
  const std::uint64_t packed = std::uint64_t(sim.particles().packed_doubles()) * sizeof(double);
  Traffic halo_p2g, halo_g2p;
  std::uint64_t changed_total = 0;
  for (int s = 0; s < steps; ++s) {
    const auto before = ranks_by_id(sim.particles());
    const CommCounters c0 = sim.comm_counters();
    sim.step(1e-3);
    const CommCounters& c = sim.comm_counters();
    const std::uint64_t changed = changed_rank(before, ranks_by_id(sim.particles()));
    const std::uint64_t migrated = allsum_u64(c.migrate.moved - c0.migrate.moved);
    const std::uint64_t rebalanced = allsum_u64(c.rebalance.moved - c0.rebalance.moved);
    if (rebalanced == 0)
      EXPECT_EQ(migrated, changed) << "step " << s + 1;
    else
      EXPECT_GE(migrated + rebalanced, changed) << "step " << s + 1;
    changed_total += changed;
    const auto [p2g, g2p] = expected_halo(sim.grid());
    halo_p2g += p2g;
    halo_g2p += g2p;
  }
  const CommCounters& c = sim.comm_counters();
  EXPECT_EQ(c.migrate.particles.bytes, c.migrate.moved * packed);
  EXPECT_EQ(c.rebalance.particles.bytes, c.rebalance.moved * packed);
  EXPECT_EQ(c.migrate.counts.messages, std::uint64_t(steps) * sim.grid().neighbours().size());
  EXPECT_EQ(c.halo_p2g.bytes, halo_p2g.bytes);
  EXPECT_EQ(c.halo_p2g.messages, halo_p2g.messages);
  EXPECT_EQ(c.halo_g2p.bytes, halo_g2p.bytes);
  EXPECT_EQ(c.halo_g2p.messages, halo_g2p.messages);
  if (world_size() == 1) {
    EXPECT_EQ(changed_total, 0u);
    EXPECT_EQ(c.halo_p2g.bytes + c.halo_g2p.bytes + c.migrate.particles.bytes + c.migrate.counts.bytes +
                  c.rebalance.particles.bytes + c.rebalance.counts.bytes,
              0u);
  } else {
    EXPECT_GT(changed_total, 0u) << "the scene should move particles between ranks";
    if (rebalances) EXPECT_GT(allsum_u64(c.rebalance.moved), 0u) << "the split should have followed the block";
  }
}

TEST(StepCounts, MatchTheParticlesThatChangedRank2D) { expect_step_counts<2>(test::thrown_block, {}, 60, true); }

TEST(StepCounts, MatchTheParticlesThatChangedRank3D) {
  expect_step_counts<3>(box_3d, {"bodies.0.velocity=[2.0, 1.5, -1.0]", "physics.gravity=[0.0, 0.0, 0.0]"}, 25, false);
}

}  // namespace
