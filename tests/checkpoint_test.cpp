// Checkpoints (checkpoint.hpp) under mpirun on 2 and 4 ranks:
//  - every particle field of Particles::for_each_field is a dataset of the file, and reads back
//    bit for bit, with the run state;
//  - a checkpoint written on w ranks and read on r ranks (2 -> 1, 2 -> 3, 2 -> 4, 4 -> 1,
//    3 -> 4; each pair where the world is large enough, on sub-communicators of it): the
//    particle count, mass and ids exact and every field equal to what was written, and after 100
//    more steps of an elastic scene the particles within 1e-10 of the run that did not change
//    ranks;
//  - a corrupt particle dataset is refused (checksum).
#include <gtest/gtest.h>
#include <hdf5.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>

#include "firn/checkpoint.hpp"
#include "firn/collective.hpp"
#include "test_support.hpp"

using namespace firn;
namespace fs = std::filesystem;

namespace {

// An elastic block and a snow disk (a model with per-particle state) thrown across the ranks.
const char* scene_2d = R"(
[domain]
dim = 2
lower = [0.0, 0.0]
upper = [1.0, 0.6]
cell_size = 0.02
boundary = "separate"
friction = 0.3
[time]
end = 1.0
cfl = 0.4
dt_max = 2e-3
[physics]
gravity = [0.0, -9.81]
sort_interval = 7
[materials.jelly]
model = "neo_hookean"
youngs_modulus = 2e4
poisson_ratio = 0.3
[materials.snow]
model = "snow"
[[bodies]]
material = "jelly"
shape = "box"
lower = [0.06, 0.1]
upper = [0.3, 0.32]
particles_per_cell = 4
velocity = [3.0, 1.0]
jitter = 0.5
seed = 7
[[bodies]]
material = "snow"
shape = "sphere"
center = [0.75, 0.35]
radius = 0.12
particles_per_cell = 4
velocity = [-2.0, 0.0]
[output]
directory = "unused"
)";

/// A directory shared by the ranks of `comm`, made empty by its rank 0.
std::string fresh_directory(MPI_Comm comm, const std::string& name) {
  const std::string dir = (fs::temp_directory_path() / ("firn_checkpoint_test_" + name)).string();
  int rank = 0;
  MPI_Comm_rank(comm, &rank);
  if (rank == 0) {
    fs::remove_all(dir);
    fs::create_directories(dir);
  }
  MPI_Barrier(comm);
  return dir;
}

/// Collective on sim's communicator: every field of every particle, by id (rank 0 only).
template <int dim>
std::map<std::uint64_t, std::vector<double>> all_fields_by_id(const Particles<dim>& P, MPI_Comm comm) {
  std::vector<double> mine;
  const int per = P.packed_doubles();
  mine.resize(P.size() * per);
  for (std::size_t p = 0; p < P.size(); ++p) P.pack(p, &mine[p * per]);
  int rank = 0, size = 1;
  MPI_Comm_rank(comm, &rank);
  MPI_Comm_size(comm, &size);
  int n = int(mine.size());
  std::vector<int> counts(size), displs(size + 1, 0);
  MPI_Gather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, comm);
  for (int r = 0; r < size; ++r) displs[r + 1] = displs[r] + counts[r];
  std::vector<double> all(rank == 0 ? displs[size] : 0);
  MPI_Gatherv(mine.data(), n, MPI_DOUBLE, all.data(), counts.data(), displs.data(), MPI_DOUBLE, 0, comm);
  std::map<std::uint64_t, std::vector<double>> out;
  Particles<dim> unpacked;
  unpacked.state_width = P.state_width;
  for (std::size_t q = 0; q * per < all.size(); ++q) unpacked.unpack_append(&all[q * per]);
  for (std::size_t q = 0; q < unpacked.size(); ++q) {
    std::vector<double>& row = out[unpacked.id[q]];
    EXPECT_TRUE(row.empty()) << "id " << unpacked.id[q] << " twice";
    row.assign(&all[q * per], &all[q * per] + per);
  }
  return out;
}

/// A sub-communicator of the world's first `n` ranks (MPI_COMM_NULL on the others).
MPI_Comm first_ranks(int n) {
  MPI_Comm sub = MPI_COMM_NULL;
  MPI_Comm_split(PETSC_COMM_WORLD, test::world_rank() < n ? 0 : MPI_UNDEFINED, 0, &sub);
  return sub;
}

int world_size() {
  int size = 1;
  MPI_Comm_size(PETSC_COMM_WORLD, &size);
  return size;
}

}  // namespace

// The checkpoint's particle datasets are exactly Particles::for_each_field's fields, and read
// back on the same ranks they give each rank its own particles, bit for bit, in their order.
TEST(Checkpoint, HoldsEveryParticleFieldAndReadsItBackExactly) {
  const Scene scene = test::scene_from(scene_2d);
  Simulation<2> sim(PETSC_COMM_WORLD, scene);
  for (int s = 0; s < 40; ++s) sim.step(sim.stable_dt());
  ASSERT_GT(sim.particles().state_width, 0) << "the scene should store snow's state";
  const std::string dir = fresh_directory(PETSC_COMM_WORLD, "fields");
  const std::string path = write_checkpoint<2>(PETSC_COMM_WORLD, dir,
                                               {sim.particles(), sim.grid(), sim.state(), scene.text, scene.physics_keys}, 2);
  EXPECT_EQ(fs::path(path).filename(), "checkpoint_000040.h5");

  // The file's datasets under /particles, listed with HDF5 itself (rank 0).
  if (test::world_rank() == 0) {
    std::set<std::string> in_file, fields;
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    ASSERT_GE(file, 0);
    const hid_t group = H5Gopen2(file, "particles", H5P_DEFAULT);
    H5G_info_t info;
    H5Gget_info(group, &info);
    for (hsize_t i = 0; i < info.nlinks; ++i) {
      char name[256];
      H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, name, sizeof name, H5P_DEFAULT);
      in_file.insert(name);
    }
    H5Gclose(group);
    H5Fclose(file);
    sim.particles().for_each_field([&](const char* name, const auto&, int) { fields.insert(name); });
    EXPECT_EQ(in_file, fields) << "a particle field is missing from the checkpoint (or one is extra)";
    EXPECT_EQ(fields.size(), 9u);
    // And the list has every field: its widths add up to a packed particle (migration's copy).
    int width_sum = 0;
    sim.particles().for_each_field([&](const char*, const auto&, int width) { width_sum += width; });
    EXPECT_EQ(width_sum, sim.particles().packed_doubles());
  }

  const CheckpointHeader h = read_checkpoint_header(PETSC_COMM_WORLD, path);
  EXPECT_EQ(h.step, 40);
  EXPECT_EQ(h.ranks(), world_size());
  EXPECT_EQ(h.state.time, sim.state().time);
  EXPECT_EQ(h.state.max_speed, sim.state().max_speed);
  EXPECT_EQ(h.physics_keys, scene.physics_keys);
  const Particles<2> back = read_checkpoint_particles<2>(PETSC_COMM_WORLD, h, true);
  ASSERT_EQ(back.size(), sim.particles().size());
  auto& mine = sim.particles();
  // Field by field, in storage order: the restored rank holds the same bits.
  std::vector<std::vector<unsigned char>> a, b;
  mine.for_each_field([&](const char*, const auto& f, int) {
    a.emplace_back(reinterpret_cast<const unsigned char*>(f.data()),
                   reinterpret_cast<const unsigned char*>(f.data() + f.size()));
  });
  back.for_each_field([&](const char*, const auto& f, int) {
    b.emplace_back(reinterpret_cast<const unsigned char*>(f.data()),
                   reinterpret_cast<const unsigned char*>(f.data() + f.size()));
  });
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t k = 0; k < a.size(); ++k) EXPECT_EQ(a[k], b[k]) << "field " << k << " differs after reading";
}

// Written on w ranks, read on r: nothing lost, every value as written, and the continued run
// agrees with the one that kept its ranks.
TEST(Checkpoint, RestartsOnAnyRankCount) {
  const Scene scene = test::scene_from(scene_2d);
  const int world = world_size();
  const std::pair<int, int> pairs[] = {{2, 1}, {2, 3}, {2, 4}, {4, 1}, {3, 4}};
  int tried = 0;
  for (const auto& [w, r] : pairs) {
    if (w > world || r > world) continue;
    ++tried;
    SCOPED_TRACE("written on " + std::to_string(w) + " ranks, read on " + std::to_string(r));
    const std::string dir = fresh_directory(PETSC_COMM_WORLD, "ranks_" + std::to_string(w) + "_" + std::to_string(r));
    // 1. The run on w ranks: 100 steps, a checkpoint, 100 more.
    std::map<std::uint64_t, std::vector<double>> written;
    std::map<std::uint64_t, test::State> reference;
    std::string path;
    MPI_Comm wcomm = first_ranks(w);
    if (wcomm != MPI_COMM_NULL) {
      Simulation<2> run(wcomm, scene);
      for (int s = 0; s < 100; ++s) run.step(run.stable_dt());
      path = write_checkpoint<2>(wcomm, dir, {run.particles(), run.grid(), run.state(), scene.text, scene.physics_keys}, 2);
      written = all_fields_by_id(run.particles(), wcomm);
      for (int s = 0; s < 100; ++s) run.step(run.stable_dt());
      reference = test::gather_by_id(run, wcomm);
      MPI_Comm_free(&wcomm);
    }
    path = broadcast_string(PETSC_COMM_WORLD, path, 0, "test");
    // 2. Read on r ranks, as firn --restart does: even slabs, moved to their owners.
    MPI_Comm rcomm = first_ranks(r);
    if (rcomm != MPI_COMM_NULL) {
      const CheckpointHeader h = read_checkpoint_header(rcomm, path);
      EXPECT_EQ(h.ranks(), w);
      Simulation<2> restarted(rcomm, scene, Simulation<2>::Seeding::none);
      restarted.restore(h.state, read_checkpoint_particles<2>(rcomm, h, r == w), {});
      const auto read = all_fields_by_id(restarted.particles(), rcomm);
      if (test::world_rank() == 0) {
        ASSERT_EQ(read.size(), written.size());
        double mass_w = 0, mass_r = 0;
        for (const auto& [id, row] : written) {
          ASSERT_TRUE(read.count(id)) << "particle id " << id << " lost";
          const std::vector<double>& got = read.at(id);
          ASSERT_EQ(got.size(), row.size());
          for (std::size_t k = 0; k < row.size(); ++k)
            EXPECT_EQ(got[k], row[k]) << "id " << id << " value " << k;  // exact: stored and read as they were
          mass_w += row[4 + 2 * 4];  // pack order: x, v, C, F (2 + 2 + 4 + 4), then mass
          mass_r += got[4 + 2 * 4];
        }
        EXPECT_EQ(mass_w, mass_r);
      }
      EXPECT_EQ(restarted.steps(), 100);
      for (int s = 0; s < 100; ++s) restarted.step(restarted.stable_dt());
      const auto continued = test::gather_by_id(restarted, rcomm);
      if (test::world_rank() == 0) {
        ASSERT_EQ(continued.size(), reference.size());
        double worst = 0;
        for (const auto& [id, s] : reference) {
          ASSERT_TRUE(continued.count(id));
          for (std::size_t k = 0; k < s.size(); ++k)
            worst = std::max(worst, std::abs(continued.at(id)[k] - s[k]) / std::max(1.0, std::abs(s[k])));
        }
        EXPECT_LT(worst, 1e-10) << "after 100 more steps";
      }
      MPI_Comm_free(&rcomm);
    }
    MPI_Barrier(PETSC_COMM_WORLD);
  }
  EXPECT_GT(tried, 0);
}

// A flipped byte in a particle dataset is found by the checksum: SceneError on every rank.
TEST(Checkpoint, CorruptParticleDataIsRefused) {
  const Scene scene = test::scene_from(scene_2d);
  Simulation<2> sim(PETSC_COMM_WORLD, scene);
  sim.step(sim.stable_dt());
  const std::string dir = fresh_directory(PETSC_COMM_WORLD, "corrupt");
  const std::string path =
      write_checkpoint<2>(PETSC_COMM_WORLD, dir, {sim.particles(), sim.grid(), sim.state(), scene.text, scene.physics_keys}, 2);
  if (test::world_rank() == 0) {
    // The last particle's last coordinate of x: find the dataset's offset in the file.
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    const hid_t dataset = H5Dopen2(file, "particles/x", H5P_DEFAULT);
    const haddr_t offset = H5Dget_offset(dataset);
    H5Dclose(dataset);
    H5Fclose(file);
    ASSERT_NE(offset, HADDR_UNDEF);
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(std::streamoff(offset + 3));
    char byte = 0x5a;
    f.write(&byte, 1);
  }
  MPI_Barrier(PETSC_COMM_WORLD);
  const CheckpointHeader h = read_checkpoint_header(PETSC_COMM_WORLD, path);
  try {
    read_checkpoint_particles<2>(PETSC_COMM_WORLD, h, true);
    ADD_FAILURE() << "a corrupt checkpoint was read";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("particles/x: checksum mismatch"), std::string::npos) << e.what();
  }
}
