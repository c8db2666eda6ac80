// io_test: Output on any number of ranks, read back serially with the HDF5 C API on rank 0.
// Usage: mpirun -n N io_test OUTDIR   (writes OUTDIR/2d and OUTDIR/3d, checked afterwards by
// tests/check_output.py, plus scratch directories for the error-path tests).
//
// Collective calls are made unconditionally on every rank; assertions that may return early
// live only in rank-0 read-back helpers, so a failed check cannot deadlock the other ranks.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <mpi.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <locale>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "firn/io.hpp"

namespace fs = std::filesystem;
using firn::ParticleField;

namespace {

std::string g_outdir;

int rank_of(MPI_Comm comm = MPI_COMM_WORLD) {
  int r = 0;
  MPI_Comm_rank(comm, &r);
  return r;
}
int size_of(MPI_Comm comm = MPI_COMM_WORLD) {
  int s = 0;
  MPI_Comm_size(comm, &s);
  return s;
}

// ---------------------------------------------------------------------------------------
// Deterministic fake particles. Particles are "born" on a rank (owner in frame 0) and in
// frame 1 they have all migrated to the mirrored rank, so offsets change between frames
// while N_total stays the same. tests/io_tests.cmake computes the same N_total.

/// Particles born on rank r: rank 0 has none (when there are other ranks), so the
/// zero-particle path of the collective write is always exercised.
std::size_t born_on(int r, int size) { return (size > 1 && r == 0) ? 0 : 3 * r + 4; }

/// The rank whose born particles rank r holds in frame k.
int origin(int r, int size, int k) { return k == 0 ? r : size - 1 - r; }

/// Global id: birth rank and index packed in, with bit 62 set so that any 32-bit or
/// floating-point truncation shows (but below 2^63, which ParaView's XDMF 2 reader needs).
std::uint64_t make_id(int born_rank, std::size_t i) {
  return (std::uint64_t{1} << 62) | (std::uint64_t(born_rank) << 32) | std::uint64_t(i);
}

/// A value needing all 17 digits to round-trip, distinct per field, particle, component,
/// frame.
double value(int field, std::uint64_t id, int component, int frame) {
  const double s = double(id & 0xffffffffu) + 1000.0 * double((id >> 32) & 0x3fffffffu);
  return std::sin(1.0 + 0.37 * field + 0.11 * component + 0.013 * s + 0.7 * frame) *
         std::pow(10.0, field - 3);
}

/// Per-rank particle arrays of one frame; `fields()` points into them.
struct Particles {
  int dim;
  std::vector<std::uint64_t> id;
  std::vector<double> position, velocity, mass, J, pressure, stress;
  std::vector<std::int32_t> material;

  Particles(int dim_, int holder, int size, int frame) : dim(dim_) {
    const int born = origin(holder, size, frame);
    for (std::size_t i = 0; i < born_on(born, size); ++i) add(make_id(born, i), frame);
  }
  void add(std::uint64_t pid, int frame) {
    id.push_back(pid);
    for (int c = 0; c < dim; ++c) position.push_back(value(0, pid, c, frame));
    for (int c = 0; c < dim; ++c) velocity.push_back(value(1, pid, c, frame));
    mass.push_back(value(2, pid, 0, frame));
    J.push_back(value(3, pid, 0, frame));
    pressure.push_back(value(4, pid, 0, frame));
    for (int c = 0; c < dim * dim; ++c) stress.push_back(value(5, pid, c, frame));
    material.push_back(static_cast<std::int32_t>((pid >> 32) & 0xff) + frame);
  }
  std::size_t size() const { return id.size(); }
  std::vector<ParticleField> fields() const {
    using T = ParticleField::Type;
    const unsigned long long d = dim;
    return {{"position", {d}, T::f64, position.data()},
            {"velocity", {d}, T::f64, velocity.data()},
            {"id", {}, T::u64, id.data()},
            {"mass", {}, T::f64, mass.data()},
            {"material", {}, T::i32, material.data()},
            {"J", {}, T::f64, J.data()},
            {"pressure", {}, T::f64, pressure.data()},
            {"stress", {d, d}, T::f64, stress.data()}};
  }
};

/// All ranks' particles of a frame in rank order: the expected global arrays.
Particles global_particles(int dim, int size, int frame) {
  Particles all(dim, 0, size, frame);
  for (int r = 1; r < size; ++r) {
    Particles part(dim, r, size, frame);
    for (auto pid : part.id) all.add(pid, frame);
  }
  return all;
}

double frame_time(int frame) { return 0.125 + frame / 3.0; }
long frame_step(int frame) { return 1000L * frame + 7; }

// ---------------------------------------------------------------------------------------
// Serial HDF5 read-back (rank 0)

template <class T>
hid_t h5_type();
template <>
hid_t h5_type<double>() { return H5T_NATIVE_DOUBLE; }
template <>
hid_t h5_type<std::int32_t>() { return H5T_NATIVE_INT32; }
template <>
hid_t h5_type<std::uint64_t>() { return H5T_NATIVE_UINT64; }
template <>
hid_t h5_type<std::int64_t>() { return H5T_NATIVE_INT64; }

/// Reads `path` in `file`; checks its shape and that its stored type matches T's class,
/// size and sign (so e.g. the ids are really stored as unsigned 64-bit).
template <class T>
void read_dataset(hid_t file, const std::string& path, const std::vector<hsize_t>& expect_dims,
                  std::vector<T>* out) {
  hid_t dset = H5Dopen2(file, path.c_str(), H5P_DEFAULT);
  ASSERT_GE(dset, 0) << "missing dataset " << path;
  hid_t space = H5Dget_space(dset);
  std::vector<hsize_t> dims(H5Sget_simple_extent_ndims(space));
  H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  H5Sclose(space);
  EXPECT_EQ(dims, expect_dims) << path;
  hid_t stored = H5Dget_type(dset);
  EXPECT_EQ(H5Tget_class(stored), H5Tget_class(h5_type<T>())) << path;
  EXPECT_EQ(H5Tget_size(stored), sizeof(T)) << path;
  if (H5Tget_class(stored) == H5T_INTEGER) {
    EXPECT_EQ(H5Tget_sign(stored), H5Tget_sign(h5_type<T>())) << path;
  }
  H5Tclose(stored);
  hsize_t count = 1;
  for (auto d : dims) count *= d;
  out->assign(count, T{});
  EXPECT_GE(H5Dread(dset, h5_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, out->data()), 0) << path;
  H5Dclose(dset);
}

template <class T>
void expect_dataset(hid_t file, const std::string& name, const std::vector<hsize_t>& dims,
                    const std::vector<T>& expected) {
  std::vector<T> got;
  read_dataset(file, "/particles/" + name, dims, &got);
  ASSERT_EQ(got.size(), expected.size()) << name;
  for (std::size_t i = 0; i < got.size(); ++i) {
    // Exact: the writer must not lose a bit.
    ASSERT_EQ(got[i], expected[i]) << name << " element " << i;
  }
}

template <class T>
T read_attribute(hid_t file, const char* name) {
  T v{};
  hid_t a = H5Aopen(file, name, H5P_DEFAULT);
  EXPECT_GE(a, 0) << "missing attribute " << name;
  if (a >= 0) {
    EXPECT_GE(H5Aread(a, h5_type<T>(), &v), 0) << name;
    H5Aclose(a);
  }
  return v;
}

void expect_frame_file(const fs::path& path, int dim, int size, int frame) {
  const Particles p = global_particles(dim, size, frame);
  const hsize_t n = p.size(), d = dim;
  hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(file, 0) << "cannot open " << path;
  EXPECT_EQ(read_attribute<double>(file, "time"), frame_time(frame));
  EXPECT_EQ(read_attribute<std::int64_t>(file, "step"), frame_step(frame));
  EXPECT_EQ(read_attribute<std::int32_t>(file, "dim"), dim);
  EXPECT_EQ(read_attribute<std::uint64_t>(file, "particles"), n);
  expect_dataset(file, "position", {n, d}, p.position);
  expect_dataset(file, "velocity", {n, d}, p.velocity);
  expect_dataset(file, "id", {n}, p.id);
  expect_dataset(file, "mass", {n}, p.mass);
  expect_dataset(file, "material", {n}, p.material);
  expect_dataset(file, "J", {n}, p.J);
  expect_dataset(file, "pressure", {n}, p.pressure);
  expect_dataset(file, "stress", {n, d, d}, p.stress);
  std::vector<std::int64_t> connectivity(n);
  for (hsize_t i = 0; i < n; ++i) connectivity[i] = static_cast<std::int64_t>(i);
  expect_dataset(file, "connectivity", {n}, connectivity);
  H5Fclose(file);
}

std::string read_text(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::size_t count_of(const std::string& text, const std::string& needle) {
  std::size_t n = 0;
  for (auto pos = text.find(needle); pos != std::string::npos; pos = text.find(needle, pos + 1)) {
    ++n;
  }
  return n;
}

void expect_no_tmp_files(const fs::path& dir) {
  for (const auto& entry : fs::directory_iterator(dir)) {
    EXPECT_NE(entry.path().extension(), ".tmp") << "left behind: " << entry.path();
  }
}

/// A directory shared by all ranks for one test (rank 0 removes any previous contents).
std::string scratch(const std::string& name) {
  const fs::path dir = fs::path(g_outdir) / name;
  if (rank_of() == 0) fs::remove_all(dir);
  MPI_Barrier(MPI_COMM_WORLD);
  return dir.string();
}

/// strtod, not std::stod: the latter throws on subnormals (ERANGE), which must round-trip.
double parse_double(const std::string& text) { return std::strtod(text.c_str(), nullptr); }

/// diagnostics.csv's header without extra columns.
std::string standard_header(int dim) {
  return std::string("step,time,dt,particles,mass,momentum_x,momentum_y") + (dim == 3 ? ",momentum_z" : "") +
         ",kinetic_energy,elastic_energy,gravitational_energy,max_speed,imbalance,wall_seconds";
}

/// The cells of one CSV line.
std::vector<std::string> cells_of(const std::string& line) {
  std::vector<std::string> cells;
  std::stringstream s(line);
  for (std::string cell; std::getline(s, cell, ',');) cells.push_back(cell);
  return cells;
}

firn::DiagnosticsRow diagnostics_row(int k) {
  firn::DiagnosticsRow row;
  row.step = frame_step(k);
  row.time = frame_time(k);
  row.dt = 1.0 / 3.0e5;
  row.particles = 1234567890123ULL;
  row.mass = std::sqrt(2.0);
  row.momentum[0] = -1e-300;
  row.momentum[1] = 0.1;
  row.momentum[2] = 3.0;
  row.kinetic = 3.141592653589793;
  row.elastic = 1e300;
  row.gravitational = -2.5;
  row.max_speed = 4.9e-324;
  row.imbalance = 1.0 + 1e-15;
  row.wall_seconds = 12.5;
  return row;
}

// ---------------------------------------------------------------------------------------

class WriteFrames : public ::testing::TestWithParam<int> {};

TEST_P(WriteFrames, ReadBackEveryValue) {
  const int dim = GetParam(), size = size_of(), rank = rank_of();
  const std::string dir = scratch(std::to_string(dim) + "d");
  {
    firn::Output out(MPI_COMM_WORLD, dir, dim);
    EXPECT_EQ(out.directory(), dir);
    for (int k = 0; k < 2; ++k) {
      const Particles mine(dim, rank, size, k);
      out.write_particles(k, frame_step(k), frame_time(k), mine.size(), mine.fields());
      out.append_diagnostics(diagnostics_row(k));
    }
  }
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank != 0) return;

  for (int k = 0; k < 2; ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "particles_%06d.h5", k);
    expect_frame_file(fs::path(dir) / name, dim, size, k);
  }
  const std::string xmf = read_text(fs::path(dir) / "particles.xmf");
  EXPECT_NE(xmf.find("<Xdmf Version=\"2.0\">"), std::string::npos);
  EXPECT_EQ(count_of(xmf, "GridType=\"Uniform\""), 2u);
  EXPECT_EQ(count_of(xmf, "TopologyType=\"Polyvertex\""), 2u);
  EXPECT_EQ(count_of(xmf, dim == 3 ? "GeometryType=\"XYZ\"" : "GeometryType=\"XY\""), 2u);
  EXPECT_EQ(count_of(xmf, "<Attribute "), 2u * 7u);  // every field but position
  EXPECT_EQ(count_of(xmf, "particles_000001.h5:/particles/connectivity"), 1u);
  // ParaView's XDMF 2 reader needs a 2x2 stress declared as a flattened Matrix (io.cpp).
  EXPECT_EQ(count_of(xmf, dim == 3 ? "AttributeType=\"Tensor\"" : "AttributeType=\"Matrix\""),
            2u);
  EXPECT_EQ(count_of(xmf, "Dimensions=\"" + std::to_string(global_particles(dim, size, 1).size()) +
                              (dim == 3 ? " 3 3\"" : " 4\"")),
            2u);
  EXPECT_EQ(xmf.find(dir), std::string::npos) << "file names must be relative";
  expect_no_tmp_files(dir);

  // diagnostics.csv: the exact header and values that round-trip.
  std::ifstream csv(fs::path(dir) / "diagnostics.csv");
  std::string header, line;
  std::getline(csv, header);
  EXPECT_EQ(header, standard_header(dim));
  for (int k = 0; k < 2; ++k) {
    ASSERT_TRUE(std::getline(csv, line));
    const auto row = diagnostics_row(k);
    const std::vector<std::string> cells = cells_of(line);
    ASSERT_EQ(cells.size(), dim == 3 ? 14u : 13u) << line;
    EXPECT_EQ(std::stol(cells[0]), row.step);
    EXPECT_EQ(parse_double(cells[1]), row.time);
    EXPECT_EQ(parse_double(cells[2]), row.dt);
    EXPECT_EQ(std::stoull(cells[3]), row.particles);
    EXPECT_EQ(parse_double(cells[4]), row.mass);
    EXPECT_EQ(parse_double(cells[5]), row.momentum[0]);
    const std::size_t e = dim == 3 ? 8 : 7;  // first column after the momentum
    if (dim == 3) {
      EXPECT_EQ(parse_double(cells[7]), row.momentum[2]);
    }
    EXPECT_EQ(parse_double(cells[e]), row.kinetic);
    EXPECT_EQ(parse_double(cells[e + 1]), row.elastic);
    EXPECT_EQ(parse_double(cells[e + 3]), row.max_speed);
    EXPECT_EQ(parse_double(cells[e + 4]), row.imbalance);
  }
  EXPECT_FALSE(std::getline(csv, line));
}

INSTANTIATE_TEST_SUITE_P(Dims, WriteFrames, ::testing::Values(2, 3),
                         [](const auto& info) { return std::to_string(info.param) + "D"; });

TEST(Output, EmptyFrameOnEveryRank) {
  const std::string dir = scratch("empty");
  {
    firn::Output out(MPI_COMM_WORLD, dir, 3);
    const Particles none(3, 0, 2, 0);  // rank 0 of two ranks: born with no particles
    out.write_particles(3, 0, 0.0, none.size(), none.fields());
  }
  if (rank_of() != 0) return;
  hid_t file = H5Fopen((fs::path(dir) / "particles_000003.h5").c_str(), H5F_ACC_RDONLY,
                       H5P_DEFAULT);
  ASSERT_GE(file, 0);
  EXPECT_EQ(read_attribute<std::uint64_t>(file, "particles"), 0u);
  std::vector<double> stress;
  read_dataset(file, "/particles/stress", {0, 3, 3}, &stress);
  H5Fclose(file);
}

// A frame larger than a piece, with computed fields: rank r holds 2 pieces + 17 + r rows (rank 1
// of 3 or 4 ranks none), so ranks write different numbers of pieces and the last ones select
// nothing. The computed field is asked for every row once, never more than kPieceRows at a time,
// in ascending pieces, and the file holds every value exactly.
TEST(Output, ComputedFieldsAreWrittenInPieces) {
  const int size = size_of(), rank = rank_of();
  const std::string dir = scratch("pieces");
  auto rows_on = [&](int r) -> std::size_t { return size > 2 && r == 1 ? 0 : 2 * firn::kPieceRows + 17 + r; };
  auto first_row = [&](int r) { std::size_t f = 0; for (int q = 0; q < r; ++q) f += rows_on(q); return f; };
  const std::size_t n = rows_on(rank), offset = first_row(rank);
  std::vector<double> position(2 * n);
  for (std::size_t i = 0; i < 2 * n; ++i) position[i] = value(0, offset * 2 + i, 0, 0);
  std::vector<double> buffer;
  std::vector<std::size_t> asked(n, 0);
  std::size_t largest = 0, last_first = 0;
  bool ascending = true;
  auto squares = [&](std::size_t first, std::size_t count) -> const void* {
    ascending = ascending && first >= last_first;
    last_first = first;
    largest = std::max(largest, count);
    buffer.resize(count * 4);
    for (std::size_t r = 0; r < count; ++r) {
      ++asked[first + r];
      for (int c = 0; c < 4; ++c) buffer[4 * r + c] = value(5, offset + first + r, c, 0);
    }
    return buffer.data();
  };
  using T = ParticleField::Type;
  {
    firn::Output out(MPI_COMM_WORLD, dir, 2);
    out.write_particles(0, 0, 0.0, n,
                        {{"position", {2}, T::f64, position.data()}, {"stress", {2, 2}, T::f64, nullptr, squares}});
  }
  EXPECT_LE(largest, firn::kPieceRows);
  EXPECT_TRUE(ascending);
  EXPECT_TRUE(std::all_of(asked.begin(), asked.end(), [](std::size_t k) { return k == 1; }));
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank != 0) return;
  const std::size_t total = first_row(size);
  std::vector<double> expect_position(2 * total), expect_stress(4 * total);
  for (std::size_t i = 0; i < 2 * total; ++i) expect_position[i] = value(0, i, 0, 0);
  for (std::size_t p = 0; p < total; ++p)
    for (int c = 0; c < 4; ++c) expect_stress[4 * p + c] = value(5, p, c, 0);
  hid_t file = H5Fopen((fs::path(dir) / "particles_000000.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(file, 0);
  expect_dataset(file, "position", {total, 2}, expect_position);
  expect_dataset(file, "stress", {total, 2, 2}, expect_stress);
  std::vector<std::int64_t> connectivity(total);
  std::iota(connectivity.begin(), connectivity.end(), std::int64_t(0));
  expect_dataset(file, "connectivity", {total}, connectivity);
  H5Fclose(file);
}

TEST(Output, FramesListedByTimeAndRewritesReplace) {
  const int rank = rank_of(), size = size_of();
  const std::string dir = scratch("order");
  firn::Output out(MPI_COMM_WORLD, dir, 2);
  const Particles mine(2, rank, size, 0);
  out.write_particles(5, 50, 0.5, mine.size(), mine.fields());
  out.write_particles(2, 20, 0.25, mine.size(), mine.fields());
  out.write_particles(5, 51, 0.75, mine.size(), mine.fields());  // frame 5 again, later
  if (rank != 0) return;
  const std::string xmf = read_text(fs::path(dir) / "particles.xmf");
  EXPECT_EQ(count_of(xmf, "GridType=\"Uniform\""), 2u);
  const auto first = xmf.find("<Time Value=\"0.25\"/>");
  const auto second = xmf.find("<Time Value=\"0.75\"/>");
  EXPECT_NE(first, std::string::npos) << xmf;
  EXPECT_NE(second, std::string::npos) << xmf;
  EXPECT_LT(first, second);
  EXPECT_LT(xmf.find("particles_000002.h5"), xmf.find("particles_000005.h5"));
  expect_no_tmp_files(dir);
}

TEST(Output, BadFieldsThrowOnEveryRank) {
  const int rank = rank_of(), size = size_of();
  const std::string dir = scratch("bad");
  firn::Output out(MPI_COMM_WORLD, dir, 2);
  const Particles mine(2, rank, size, 0);
  auto fields = mine.fields();
  // Alone, drop position; with others, the last rank disagrees on the field list.
  if (size == 1 || rank == size - 1) fields.erase(fields.begin() + (size == 1 ? 0 : 3));
  EXPECT_THROW(out.write_particles(9, 0, 0.0, mine.size(), fields), std::runtime_error);
  // Still usable afterwards, and nothing was left under the failed frame's names.
  EXPECT_NO_THROW(out.write_particles(1, 0, 0.0, mine.size(), mine.fields()));
  if (rank != 0) return;
  EXPECT_FALSE(fs::exists(fs::path(dir) / "particles_000009.h5"));
  EXPECT_FALSE(fs::exists(fs::path(dir) / "particles_000009.h5.tmp"));
  EXPECT_TRUE(fs::exists(fs::path(dir) / "particles_000001.h5"));
}

TEST(Output, HDF5FailureThrowsOnEveryRankNamingFileAndCall) {
  const int rank = rank_of(), size = size_of();
  const std::string dir = scratch("vanished");
  firn::Output out(MPI_COMM_WORLD, dir, 3);
  if (rank == 0) fs::remove_all(dir);  // H5Fcreate of the frame file must now fail
  MPI_Barrier(MPI_COMM_WORLD);
  const Particles mine(3, rank, size, 0);
  try {
    out.write_particles(0, 0, 0.0, mine.size(), mine.fields());
    ADD_FAILURE() << "no exception";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(dir + "/particles_000000.h5"), std::string::npos) << what;
    EXPECT_NE(what.find("H5Fcreate"), std::string::npos) << what;
  }
}

// ---------------------------------------------------------------------------------------
// Grid frames: a synthetic 5 x 4 (x 3) node grid split along x (rank 0 holds no nodes when
// there are other ranks), 1 + dim + 1 values per node (the last one must not be written).

struct GridCase {
  int dim;
  std::array<unsigned long long, 3> nodes;
  std::vector<double> values;  // this rank's block
  firn::GridBlock block;
};

double node_value(int dof, unsigned long long i, unsigned long long j, unsigned long long k,
                  int frame) {
  return dof == 0 ? 1.0 + i + 10.0 * j + 100.0 * k + frame / 3.0
                  : (dof + 0.1) * (i + 1) - std::sqrt(2.0) * j + k / 7.0 + frame;
}

GridCase grid_case(int dim, int frame) {
  const int rank = rank_of(), size = size_of();
  GridCase c{dim, {5, 4, dim == 3 ? 3ULL : 1ULL}, {}, {}};
  const int holders = size > 1 ? size - 1 : 1, me = size > 1 ? rank - 1 : 0;
  unsigned long long start = 0, count = 0;
  for (int r = 0; r <= me; ++r) {
    start += count;
    count = r < holders ? c.nodes[0] / holders + (unsigned(r) < c.nodes[0] % holders ? 1 : 0) : 0;
  }
  if (me < 0) count = 0;
  firn::GridBlock& b = c.block;
  b.nodes = c.nodes;
  b.start = {start, 0, 0};
  b.size = {count, c.nodes[1], c.nodes[2]};
  b.origin = {-0.25, 1.0 / 3.0, dim == 3 ? -2.0 : 0.0};
  b.spacing = 0.125;
  b.dof = dim + 2;
  for (unsigned long long k = 0; k < b.size[2]; ++k)
    for (unsigned long long j = 0; j < b.size[1]; ++j)
      for (unsigned long long i = start; i < start + count; ++i) {
        for (int d = 0; d <= dim; ++d) c.values.push_back(node_value(d, i, j, k, frame));
        c.values.push_back(-999.0);
      }
  b.data = c.values.data();
  return c;
}

class WriteGrid : public ::testing::TestWithParam<int> {};

TEST_P(WriteGrid, ReadBackEveryValueAndTheIndex) {
  const int dim = GetParam(), rank = rank_of();
  const std::string dir = scratch("grid" + std::to_string(dim) + "d");
  if (rank == 0) {
    fs::create_directories(dir);
    for (const char* name : {"grid_000007.h5", "grid.xmf", "grid_12.h5", "notes.txt"})
      std::ofstream(fs::path(dir) / name) << "stale";
  }
  MPI_Barrier(MPI_COMM_WORLD);
  {
    firn::Output out(MPI_COMM_WORLD, dir, dim);
    for (int frame : {0, 1}) {
      const GridCase c = grid_case(dim, frame);
      out.write_grid(frame, frame_step(frame), frame_time(frame), c.block);
    }
  }
  if (rank != 0) return;
  EXPECT_FALSE(fs::exists(fs::path(dir) / "grid_000007.h5"));   // an earlier run's frame
  EXPECT_TRUE(fs::exists(fs::path(dir) / "grid_12.h5"));        // not a frame name
  EXPECT_TRUE(fs::exists(fs::path(dir) / "notes.txt"));
  expect_no_tmp_files(dir);
  const GridCase c = grid_case(dim, 0);
  std::vector<hsize_t> dims;
  for (int d = dim - 1; d >= 0; --d) dims.push_back(c.nodes[d]);
  std::vector<hsize_t> vdims = dims;
  vdims.push_back(dim);
  for (int frame : {0, 1}) {
    char name[32];
    std::snprintf(name, sizeof name, "grid_%06d.h5", frame);
    hid_t file = H5Fopen((fs::path(dir) / name).c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    ASSERT_GE(file, 0) << name;
    EXPECT_EQ(read_attribute<double>(file, "time"), frame_time(frame));
    EXPECT_EQ(read_attribute<std::int64_t>(file, "step"), frame_step(frame));
    EXPECT_EQ(read_attribute<std::int32_t>(file, "dim"), dim);
    EXPECT_EQ(read_attribute<double>(file, "spacing"), 0.125);
    std::vector<double> origin(dim);
    hid_t a = H5Aopen(file, "origin", H5P_DEFAULT);
    ASSERT_GE(a, 0);
    hid_t space = H5Aget_space(a);
    EXPECT_EQ(H5Sget_simple_extent_npoints(space), dim);
    H5Sclose(space);
    EXPECT_GE(H5Aread(a, H5T_NATIVE_DOUBLE, origin.data()), 0);
    H5Aclose(a);
    for (int d = 0; d < dim; ++d) EXPECT_EQ(origin[d], c.block.origin[d]);
    std::vector<double> mass, velocity, want_mass, want_velocity;
    read_dataset(file, "/grid/mass", dims, &mass);
    read_dataset(file, "/grid/velocity", vdims, &velocity);
    for (unsigned long long k = 0; k < c.nodes[2]; ++k)
      for (unsigned long long j = 0; j < c.nodes[1]; ++j)
        for (unsigned long long i = 0; i < c.nodes[0]; ++i) {
          want_mass.push_back(node_value(0, i, j, k, frame));
          for (int d = 1; d <= dim; ++d) want_velocity.push_back(node_value(d, i, j, k, frame));
        }
    EXPECT_EQ(mass, want_mass) << name;
    EXPECT_EQ(velocity, want_velocity) << name;
    H5Fclose(file);
  }
  const std::string xmf = read_text(fs::path(dir) / "grid.xmf");
  const std::string mesh = dim == 3 ? "Dimensions=\"3 4 5\"" : "Dimensions=\"1 4 5\"";
  EXPECT_EQ(count_of(xmf, "TopologyType=\"3DCoRectMesh\" " + mesh), 2u) << xmf;
  EXPECT_EQ(count_of(xmf, "GeometryType=\"ORIGIN_DXDYDZ\""), 2u) << xmf;
  // z, y, x order; a 2-D grid lies at z = 0.
  const std::string origin = dim == 3 ? ">-2 0.33333333333333331 -0.25<" : ">0 0.33333333333333331 -0.25<";
  EXPECT_EQ(count_of(xmf, origin), 2u) << xmf;
  EXPECT_EQ(count_of(xmf, ">0.125 0.125 0.125<"), 2u) << xmf;
  const std::string vector = dim == 3 ? "Dimensions=\"3 4 5 3\"" : "Dimensions=\"1 4 5 2\"";
  EXPECT_EQ(count_of(xmf, vector), 2u) << xmf;
  EXPECT_EQ(count_of(xmf, "grid_000001.h5:/grid/mass"), 1u) << xmf;
  EXPECT_EQ(count_of(xmf, "grid_000001.h5:/grid/velocity"), 1u) << xmf;
  EXPECT_LT(xmf.find("grid_000000.h5"), xmf.find("grid_000001.h5"));
}

INSTANTIATE_TEST_SUITE_P(Dims, WriteGrid, ::testing::Values(2, 3));

TEST(Output, BadGridThrowsOnEveryRank) {
  const int rank = rank_of(), size = size_of();
  const std::string dir = scratch("badgrid");
  firn::Output out(MPI_COMM_WORLD, dir, 2);
  {
    // Alone, too few values per node; with others, the last rank has another spacing.
    GridCase c = grid_case(2, 0);
    if (size == 1) c.block.dof = 2;
    if (rank == size - 1 && size > 1) c.block.spacing = 0.25;
    EXPECT_THROW(out.write_grid(4, 0, 0.0, c.block), std::runtime_error);
  }
  {
    // Blocks that do not tile the grid (the last rank's box is one node short).
    GridCase c = grid_case(2, 0);
    if (rank == size - 1) c.block.size[1] -= 1;
    EXPECT_THROW(out.write_grid(5, 0, 0.0, c.block), std::runtime_error);
  }
  const GridCase good = grid_case(2, 0);
  EXPECT_NO_THROW(out.write_grid(1, 0, 0.0, good.block));
  if (rank != 0) return;
  for (const char* name : {"grid_000004.h5", "grid_000004.h5.tmp", "grid_000005.h5", "grid_000005.h5.tmp"})
    EXPECT_FALSE(fs::exists(fs::path(dir) / name)) << name;
  EXPECT_TRUE(fs::exists(fs::path(dir) / "grid_000001.h5"));
  const std::string xmf = read_text(fs::path(dir) / "grid.xmf");
  EXPECT_EQ(count_of(xmf, "GridType=\"Uniform\""), 1u) << xmf;
}

// ---------------------------------------------------------------------------------------
// Resuming an output directory (Output's Resume constructor): a run writes frames 0, 1, 2,
// is "restarted" from a checkpoint after frame 1 and writes a different frame 2. The result
// must be what a run writing frames 0, 1 and the new 2 in one go writes.

/// Writes frame k with the particles, grid and diagnostics row of `contents[k]` (a frame
/// number of the fake data above, so that a frame's content can differ from its number's).
void write_run(firn::Output& out, int dim, const std::vector<int>& contents, int first = 0) {
  const int rank = rank_of(), size = size_of();
  for (std::size_t i = 0; i < contents.size(); ++i) {
    const int k = first + int(i), c = contents[i];
    const Particles mine(dim, rank, size, c);
    out.write_particles(k, frame_step(c), frame_time(c), mine.size(), mine.fields());
    const GridCase g = grid_case(dim, c);
    out.write_grid(k, frame_step(c), frame_time(c), g.block);
    out.append_diagnostics(diagnostics_row(c));
  }
}

/// A time as the XDMF index writes it.
std::string xmf_time(double t) {
  std::ostringstream s;
  s.imbue(std::locale::classic());
  s.precision(17);
  s << "<Time Value=\"" << t << "\"/>";
  return s.str();
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> lines;
  std::stringstream s(text);
  for (std::string line; std::getline(s, line);) lines.push_back(line);
  return lines;
}

double attribute_time(const fs::path& path) {
  hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  EXPECT_GE(file, 0) << path;
  if (file < 0) return -1;
  const double t = read_attribute<double>(file, "time");
  H5Fclose(file);
  return t;
}

class ResumeOutput : public ::testing::TestWithParam<int> {};

TEST_P(ResumeOutput, KeepsFramesDropsLaterOnesAndContinues) {
  const int dim = GetParam(), size = size_of(), rank = rank_of();
  const std::string dir = scratch("resume" + std::to_string(dim) + "d");
  const std::string ref = scratch("resume_ref" + std::to_string(dim) + "d");
  {
    firn::Output out(MPI_COMM_WORLD, dir, dim);
    write_run(out, dim, {0, 1, 2});
  }
  if (rank == 0) {
    // Temporaries a killed run may leave behind.
    for (const char* name : {"particles_000003.h5.tmp", "grid.xmf.tmp"}) std::ofstream(fs::path(dir) / name) << "partial";
    std::ofstream(fs::path(dir) / "diagnostics.csv", std::ios::app) << "3007,1.1";  // a row cut short
  }
  MPI_Barrier(MPI_COMM_WORLD);
  {
    firn::Output out(MPI_COMM_WORLD, dir, dim, firn::Output::Resume{2, frame_step(1)});
    MPI_Barrier(MPI_COMM_WORLD);
    if (rank == 0) {  // EXPECT only: every rank must reach the writes below
      for (const char* name : {"particles_000002.h5", "grid_000002.h5", "particles_000003.h5.tmp", "grid.xmf.tmp"})
        EXPECT_FALSE(fs::exists(fs::path(dir) / name)) << name;
      for (const char* name : {"particles_000001.h5", "grid_000001.h5"})
        EXPECT_TRUE(fs::exists(fs::path(dir) / name)) << name;
      // The indexes already list just the kept frames.
      for (const char* name : {"particles.xmf", "grid.xmf"}) {
        const std::string xmf = read_text(fs::path(dir) / name);
        EXPECT_EQ(count_of(xmf, "GridType=\"Uniform\""), 2u) << name << "\n" << xmf;
        EXPECT_EQ(count_of(xmf, xmf_time(frame_time(2))), 0u) << name << "\n" << xmf;
      }
      const auto rows = lines_of(read_text(fs::path(dir) / "diagnostics.csv"));
      EXPECT_EQ(rows.size(), 3u);
    }
    write_run(out, dim, {5}, 2);  // the new frame 2
  }
  {
    firn::Output out(MPI_COMM_WORLD, ref, dim);
    write_run(out, dim, {0, 1, 5});
  }
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank != 0) return;

  // The indexes and diagnostics are exactly those of the uninterrupted run (file names in
  // them are relative, so the two directories' files can be compared as they are).
  for (const char* name : {"particles.xmf", "grid.xmf", "diagnostics.csv"}) {
    EXPECT_EQ(read_text(fs::path(dir) / name), read_text(fs::path(ref) / name)) << name;
  }
  const std::string xmf = read_text(fs::path(dir) / "particles.xmf");
  EXPECT_EQ(count_of(xmf, "GridType=\"Uniform\""), 3u) << xmf;
  EXPECT_EQ(count_of(xmf, xmf_time(frame_time(5))), 1u) << xmf;
  EXPECT_EQ(count_of(xmf, xmf_time(frame_time(2))), 0u) << xmf;
  EXPECT_EQ(count_of(xmf, "<Attribute "), 3u * 7u) << xmf;
  const std::string grid_xmf = read_text(fs::path(dir) / "grid.xmf");
  EXPECT_EQ(count_of(grid_xmf, "GridType=\"Uniform\""), 3u) << grid_xmf;
  EXPECT_EQ(count_of(grid_xmf, xmf_time(frame_time(5))), 1u) << grid_xmf;

  // The kept frames are untouched, frame 2 holds the new content (the old one is gone).
  expect_frame_file(fs::path(dir) / "particles_000000.h5", dim, size, 0);
  expect_frame_file(fs::path(dir) / "particles_000001.h5", dim, size, 1);
  expect_frame_file(fs::path(dir) / "particles_000002.h5", dim, size, 5);
  EXPECT_EQ(attribute_time(fs::path(dir) / "grid_000001.h5"), frame_time(1));
  EXPECT_EQ(attribute_time(fs::path(dir) / "grid_000002.h5"), frame_time(5));
  expect_no_tmp_files(dir);

  // diagnostics.csv: the header, the rows of frames 0 and 1, then the new row.
  const auto rows = lines_of(read_text(fs::path(dir) / "diagnostics.csv"));
  ASSERT_EQ(rows.size(), 4u);
  EXPECT_EQ(rows[0].rfind("step,time,dt,", 0), 0u) << rows[0];
  const long steps[] = {frame_step(0), frame_step(1), frame_step(5)};
  for (int r = 0; r < 3; ++r) EXPECT_EQ(std::stol(rows[r + 1]), steps[r]) << rows[r + 1];
}

INSTANTIATE_TEST_SUITE_P(Dims, ResumeOutput, ::testing::Values(2, 3),
                         [](const auto& info) { return std::to_string(info.param) + "D"; });

TEST(ResumeOutput, KeepingNothingLeavesTheHeader) {
  const std::string dir = scratch("resume_nothing");
  {
    firn::Output out(MPI_COMM_WORLD, dir, 2);
    write_run(out, 2, {0, 1});
  }
  { firn::Output out(MPI_COMM_WORLD, dir, 2, firn::Output::Resume{0, -1}); }
  if (rank_of() != 0) return;
  for (const auto& entry : fs::directory_iterator(dir)) {
    EXPECT_EQ(entry.path().filename(), "diagnostics.csv") << "left: " << entry.path();
  }
  const auto rows = lines_of(read_text(fs::path(dir) / "diagnostics.csv"));
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].rfind("step,time,dt,", 0), 0u) << rows[0];
}

/// Resuming `dir` as `resume` must throw on every rank, naming `names_file` and saying `says`.
void expect_resume_fails(const std::string& dir, int dim, firn::Output::Resume resume, const std::string& names_file,
                         const std::string& says) {
  try {
    firn::Output out(MPI_COMM_WORLD, dir, dim, resume);
    ADD_FAILURE() << "no exception resuming " << dir;
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(names_file), std::string::npos) << what;
    EXPECT_NE(what.find(says), std::string::npos) << what;
  }
}

TEST(ResumeOutput, BadDirectoryOrFrameFailsOnEveryRankAndChangesNothing) {
  const int rank = rank_of();
  const std::string dir = scratch("resume_bad");
  {
    firn::Output out(MPI_COMM_WORLD, dir, 2);
    write_run(out, 2, {0, 1, 2});
  }
  const fs::path frame1 = fs::path(dir) / "particles_000001.h5", grid0 = fs::path(dir) / "grid_000000.h5";
  const std::string csv = (fs::path(dir) / "diagnostics.csv").string();
  std::string frame1_bytes, grid0_bytes, csv_text;
  if (rank == 0) {
    frame1_bytes = read_text(frame1);
    grid0_bytes = read_text(grid0);
    csv_text = read_text(csv);
  }
  auto on_rank0 = [&](auto&& change) {
    if (rank == 0) change();
    MPI_Barrier(MPI_COMM_WORLD);
  };

  expect_resume_fails(dir + "/none", 2, {1, 0}, dir + "/none", "does not exist");
  expect_resume_fails(dir, 2, {4, frame_step(3)}, dir + "/particles_000003.h5", "missing");
  expect_resume_fails(dir, 2, {2, frame_step(0)}, frame1.string(), "after the step");
  expect_resume_fails(dir, 3, {2, frame_step(1)}, dir + "/particles_000000.h5", "2-D frame");

  // A frame file that is no HDF5 file, and one cut short.
  on_rank0([&] { std::ofstream(frame1, std::ios::trunc) << "not an HDF5 file"; });
  expect_resume_fails(dir, 2, {2, frame_step(1)}, frame1.string(), "H5Fopen");
  on_rank0([&] {
    std::ofstream(frame1, std::ios::binary | std::ios::trunc) << frame1_bytes;
    std::ofstream(grid0, std::ios::binary | std::ios::trunc) << grid0_bytes.substr(0, grid0_bytes.size() / 2);
  });
  expect_resume_fails(dir, 2, {2, frame_step(1)}, grid0.string(), "failed");
  on_rank0([&] { std::ofstream(grid0, std::ios::binary | std::ios::trunc) << grid0_bytes; });

  // diagnostics.csv: another header, a row that is not one.
  on_rank0([&] { std::ofstream(csv, std::ios::trunc) << "time,step\n"; });
  expect_resume_fails(dir, 2, {2, frame_step(1)}, csv, "header");
  on_rank0([&] {
    std::ofstream(csv, std::ios::trunc) << csv_text.substr(0, csv_text.find('\n') + 1) << "oops,1\n";
  });
  expect_resume_fails(dir, 2, {2, frame_step(1)}, csv, "line 2");
  on_rank0([&] { std::ofstream(csv, std::ios::trunc) << csv_text; });

  // Nothing was changed by the failed attempts, and the repaired directory resumes.
  if (rank == 0) {
    EXPECT_TRUE(fs::exists(fs::path(dir) / "particles_000002.h5"));
    EXPECT_EQ(count_of(read_text(fs::path(dir) / "particles.xmf"), "GridType=\"Uniform\""), 3u);
  }
  EXPECT_NO_THROW(firn::Output(MPI_COMM_WORLD, dir, 2, firn::Output::Resume{2, frame_step(1)}));
  if (rank == 0) EXPECT_FALSE(fs::exists(fs::path(dir) / "particles_000002.h5"));
}

// ---------------------------------------------------------------------------------------
// Extra diagnostics columns (the implicit integrator's newton_iterations, krylov_iterations,
// retries): after the standard ones in the header and in every row.

const std::vector<std::string> extra_names = {"newton_iterations", "krylov_iterations", "retries"};

/// diagnostics_row(k) with extra values that depend on k (integers, a fraction, a subnormal).
firn::DiagnosticsRow extra_row(int k) {
  firn::DiagnosticsRow row = diagnostics_row(k);
  row.extra = {double(3 + k), k == 1 ? 0.1 : 41.0, k == 2 ? 4.9e-324 : double(k)};
  return row;
}

TEST(DiagnosticsExtraColumns, HeaderAndRowValues) {
  const std::string dirs[2] = {scratch("extra_columns2d"), scratch("extra_columns3d")};
  for (int dim : {2, 3}) {
    firn::Output out(MPI_COMM_WORLD, dirs[dim - 2], dim, extra_names);
    for (int k = 0; k < 3; ++k) out.append_diagnostics(extra_row(k));
  }
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank_of() != 0) return;
  for (int dim : {2, 3}) {
    const auto rows = lines_of(read_text(fs::path(dirs[dim - 2]) / "diagnostics.csv"));
    ASSERT_EQ(rows.size(), 4u);
    EXPECT_EQ(rows[0], standard_header(dim) + ",newton_iterations,krylov_iterations,retries");
    const std::size_t standard = dim == 3 ? 14u : 13u;
    for (std::size_t k = 0; k < 3; ++k) {
      const auto cells = cells_of(rows[k + 1]);
      ASSERT_EQ(cells.size(), standard + 3) << rows[k + 1];
      const auto row = extra_row(int(k));
      EXPECT_EQ(std::stol(cells[0]), row.step);
      EXPECT_EQ(parse_double(cells[standard - 1]), row.wall_seconds);  // the standard columns stay as they were
      for (std::size_t i = 0; i < 3; ++i) EXPECT_EQ(parse_double(cells[standard + i]), row.extra[i]) << rows[k + 1];
    }
    // Integers print as integers (and other values with 17 digits).
    EXPECT_EQ(rows[1].substr(rows[1].size() - 7), ",3,41,0") << rows[1];
    EXPECT_EQ(rows[2].substr(rows[2].size() - 24), ",4,0.10000000000000001,1") << rows[2];
  }
}

TEST(DiagnosticsExtraColumns, WrongCountThrowsOnEveryRankAndWritesNothing) {
  const std::string dir = scratch("extra_count");
  {
    firn::Output out(MPI_COMM_WORLD, dir, 2, extra_names);
    firn::DiagnosticsRow row = diagnostics_row(0);
    EXPECT_THROW(out.append_diagnostics(row), std::invalid_argument);  // none
    row.extra = {1, 2};
    EXPECT_THROW(out.append_diagnostics(row), std::invalid_argument);
    row.extra = {1, 2, 3, 4};
    try {
      out.append_diagnostics(row);
      ADD_FAILURE() << "no exception";
    } catch (const std::invalid_argument& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("diagnostics.csv"), std::string::npos) << what;
      EXPECT_NE(what.find("4 extra values, expected 3"), std::string::npos) << what;
    }
    out.append_diagnostics(extra_row(0));  // the Output still works
  }
  {
    firn::Output plain(MPI_COMM_WORLD, scratch("extra_count_plain"), 2);
    EXPECT_THROW(plain.append_diagnostics(extra_row(0)), std::invalid_argument);
  }
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank_of() != 0) return;
  const auto rows = lines_of(read_text(fs::path(dir) / "diagnostics.csv"));
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(cells_of(rows[1]).size(), 16u) << rows[1];
}

TEST(DiagnosticsExtraColumns, BadNamesThrowAndCreateNothing) {
  const std::string dir = scratch("extra_names");
  for (const std::string& bad : {std::string(), std::string("a,b"), std::string("a\"b"), std::string("a\nb")}) {
    EXPECT_THROW(firn::Output(MPI_COMM_WORLD, dir, 2, {"retries", bad}), std::invalid_argument) << bad;
    EXPECT_THROW(firn::Output(MPI_COMM_WORLD, dir, 2, firn::Output::Resume{0, 0}, {bad}), std::invalid_argument)
        << bad;
  }
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank_of() == 0) EXPECT_FALSE(fs::exists(dir));
}

TEST(DiagnosticsExtraColumns, ResumeKeepsRowsAndChecksTheHeader) {
  const int rank = rank_of();
  const std::string dir = scratch("extra_resume"), ref = scratch("extra_resume_ref");
  {
    firn::Output out(MPI_COMM_WORLD, dir, 2, extra_names);
    for (int k = 0; k < 3; ++k) out.append_diagnostics(extra_row(k));
  }
  std::string before;
  if (rank == 0) before = read_text(fs::path(dir) / "diagnostics.csv");
  // Without the extra columns, or with others, the header is not this run's: nothing changes.
  expect_resume_fails(dir, 2, {0, frame_step(1)}, dir + "/diagnostics.csv", "line 1 is not the header");
  try {
    firn::Output out(MPI_COMM_WORLD, dir, 2, firn::Output::Resume{0, frame_step(1)}, {"newton_iterations"});
    ADD_FAILURE() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("with the extra columns newton_iterations"), std::string::npos) << e.what();
  }
  // Nor does a run without them resume with them.
  const std::string plain = scratch("extra_resume_plain");
  { firn::Output out(MPI_COMM_WORLD, plain, 2); }
  try {
    firn::Output out(MPI_COMM_WORLD, plain, 2, firn::Output::Resume{0, 0}, extra_names);
    ADD_FAILURE() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("with the extra columns newton_iterations, krylov_iterations, retries"),
              std::string::npos)
        << e.what();
  }
  if (rank == 0) EXPECT_EQ(read_text(fs::path(dir) / "diagnostics.csv"), before);
  {
    firn::Output out(MPI_COMM_WORLD, dir, 2, firn::Output::Resume{0, frame_step(1)}, extra_names);
    out.append_diagnostics(extra_row(5));
  }
  {
    firn::Output out(MPI_COMM_WORLD, ref, 2, extra_names);
    for (int k : {0, 1, 5}) out.append_diagnostics(extra_row(k));
  }
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank != 0) return;
  const std::string csv = read_text(fs::path(dir) / "diagnostics.csv");
  EXPECT_EQ(csv, read_text(fs::path(ref) / "diagnostics.csv"));
  const auto rows = lines_of(csv);
  ASSERT_EQ(rows.size(), 4u);
  EXPECT_EQ(rows[0], standard_header(2) + ",newton_iterations,krylov_iterations,retries");
  const long steps[] = {frame_step(0), frame_step(1), frame_step(5)};
  for (std::size_t r = 0; r < 3; ++r) EXPECT_EQ(std::stol(rows[r + 1]), steps[r]) << rows[r + 1];
}

TEST(Output, UncreatableDirectoryThrowsOnEveryRank) {
  try {
    firn::Output out(MPI_COMM_WORLD, "/proc/firn_io_test/out", 2);
    ADD_FAILURE() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/proc/firn_io_test/out"), std::string::npos)
        << e.what();
  }
}

TEST(CheckOutputDirectory, RejectsPseudoFilesystem) {
  EXPECT_THROW(firn::check_output_directory("/proc/firn_io_test/out"), std::runtime_error);
  EXPECT_THROW(firn::check_output_directory("/proc"), std::runtime_error);
}

TEST(CheckOutputDirectory, RejectsRegularFileOnThePath) {
  char name[] = "/tmp/firn_io_test_file_XXXXXX";
  const int fd = mkstemp(name);
  ASSERT_GE(fd, 0);
  close(fd);
  try {
    firn::check_output_directory(std::string(name) + "/sub/out");
    ADD_FAILURE() << "no exception for an ancestor that is a file";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.rfind("output directory " + std::string(name) + "/sub/out: ", 0), 0u) << what;
    EXPECT_NE(what.find("not a directory"), std::string::npos) << what;
  }
  EXPECT_THROW(firn::check_output_directory(name), std::runtime_error);  // itself a file
  fs::remove(name);
}

TEST(CheckOutputDirectory, AcceptsFreshPathAndCreatesNothing) {
  const fs::path fresh =
      fs::path("/tmp") / ("firn_io_test_fresh_" + std::to_string(getpid()));
  fs::remove_all(fresh);
  EXPECT_NO_THROW(firn::check_output_directory((fresh / "a" / "b").string()));
  EXPECT_FALSE(fs::exists(fresh));
  EXPECT_NO_THROW(firn::check_output_directory("/tmp"));
  EXPECT_THROW(firn::check_output_directory(""), std::runtime_error);
}

/// Prints failures from ranks other than 0 (whose normal output is suppressed), so a check
/// that fails only there is still visible.
class FailurePrinter : public ::testing::EmptyTestEventListener {
 public:
  explicit FailurePrinter(int rank) : rank_(rank) {}
  void OnTestPartResult(const ::testing::TestPartResult& result) override {
    if (!result.failed()) return;
    std::fprintf(stderr, "[rank %d] %s:%d: failure\n%s\n", rank_,
                 result.file_name() ? result.file_name() : "?", result.line_number(),
                 result.summary());
  }

 private:
  int rank_;
};

}  // namespace

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  ::testing::InitGoogleTest(&argc, argv);
  g_outdir = argc > 1 ? argv[1] : "io_test_output";
  const int rank = rank_of();
  if (rank != 0) {
    auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
    delete listeners.Release(listeners.default_result_printer());
    listeners.Append(new FailurePrinter(rank));
  }
  if (rank == 0) fs::create_directories(g_outdir);
  MPI_Barrier(MPI_COMM_WORLD);
  int failed = RUN_ALL_TESTS() != 0 ? 1 : 0, any_failed = 0;
  MPI_Allreduce(&failed, &any_failed, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  MPI_Finalize();
  return any_failed;
}
