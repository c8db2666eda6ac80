// Checkpoint files: see checkpoint.hpp for the contract. The write goes through the same steps
// as a frame's (hdf5_support.hpp: collective HDF5 under a temporary name, the ranks agree on
// any failure, rename); reading is done by rank 0 for the small items and collectively for the
// particle slabs.
#include "firn/checkpoint.hpp"

#include <hdf5.h>

#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <type_traits>

#include "firn/check.hpp"
#include "firn/collective.hpp"
#include "firn/scene.hpp"
#include "hdf5_support.hpp"
#include "packing.hpp"

#ifndef FIRN_VERSION
#define FIRN_VERSION "unknown"
#endif

namespace firn {

namespace {

namespace fs = std::filesystem;
using namespace firn::hdf5;  // NOLINT(google-build-using-namespace): the HDF5 helpers

constexpr const char* kFormat = "firn checkpoint";

// --- small pieces -----------------------------------------------------------------------------

/// The test hook of write_checkpoint: SIGKILL here if FIRN_TEST_CHECKPOINT_KILL names `point`.
void killed_here_for_tests(const char* point) {
  const char* wanted = std::getenv("FIRN_TEST_CHECKPOINT_KILL");
  if (wanted != nullptr && std::strcmp(wanted, point) == 0) std::raise(SIGKILL);
}

std::uint64_t mix(std::uint64_t h) {  // splitmix64's finaliser: every input bit moves every output bit
  h ^= h >> 30;
  h *= 0xbf58476d1ce4e5b9ULL;
  h ^= h >> 27;
  h *= 0x94d049bb133111ebULL;
  return h ^ (h >> 31);
}

/// The sum over rows of a hash of (global row number, the row's bytes). A sum, so that any
/// split of the rows among ranks gives the same total: the writer's ranks and the reader's
/// need not agree on the slabs.
std::uint64_t rows_checksum(const void* data, std::size_t row_bytes, std::size_t rows, std::uint64_t first_row) {
  const auto* bytes = static_cast<const unsigned char*>(data);
  std::uint64_t sum = 0;
  for (std::size_t r = 0; r < rows; ++r) {
    std::uint64_t h = mix(first_row + r + 0x9e3779b97f4a7c15ULL);
    const unsigned char* row = bytes + r * row_bytes;
    for (std::size_t k = 0; k < row_bytes; k += 8) {
      std::uint64_t word = 0;
      std::memcpy(&word, row + k, std::min<std::size_t>(8, row_bytes - k));
      h = mix(h ^ word);
    }
    sum += h;
  }
  return sum;
}

template <class T>
hid_t h5_type() {
  if constexpr (std::is_same_v<T, double>) return H5T_NATIVE_DOUBLE;
  if constexpr (std::is_same_v<T, std::int32_t>) return H5T_NATIVE_INT32;
  if constexpr (std::is_same_v<T, std::uint64_t>) return H5T_NATIVE_UINT64;
}

void write_string_attribute(hid_t object, const char* name, const std::string& value, const std::string& file) {
  H5Id type(h5(H5Tcopy(H5T_C_S1), "H5Tcopy", file), H5Tclose);
  h5(H5Tset_size(type.get(), std::max<std::size_t>(1, value.size())), "H5Tset_size", file);
  write_attribute(object, name, type.get(), value.c_str(), file);
}

std::string read_string_attribute(hid_t object, const char* name, const std::string& file) {
  const std::string what = file + ": attribute " + name;
  H5Id attribute(h5(H5Aopen(object, name, H5P_DEFAULT), "H5Aopen", what), H5Aclose);
  H5Id stored(h5(H5Aget_type(attribute.get()), "H5Aget_type", what), H5Tclose);
  if (H5Tget_class(stored.get()) != H5T_STRING || H5Tis_variable_str(stored.get()) != 0) {
    throw std::runtime_error(what + ": not a fixed-length string");
  }
  const std::size_t size = H5Tget_size(stored.get());
  std::string value(size, '\0');
  H5Id type(h5(H5Tcopy(H5T_C_S1), "H5Tcopy", what), H5Tclose);
  h5(H5Tset_size(type.get(), size), "H5Tset_size", what);
  h5(H5Aread(attribute.get(), type.get(), value.data()), "H5Aread", what);
  value.resize(std::strlen(value.c_str()));
  return value;
}

std::vector<std::uint64_t> read_u64_array_attribute(hid_t object, const char* name, const std::string& file) {
  const std::string what = file + ": attribute " + name;
  H5Id attribute(h5(H5Aopen(object, name, H5P_DEFAULT), "H5Aopen", what), H5Aclose);
  H5Id space(h5(H5Aget_space(attribute.get()), "H5Aget_space", what), H5Sclose);
  const hssize_t n = h5(H5Sget_simple_extent_npoints(space.get()), "H5Sget_simple_extent_npoints", what);
  std::vector<std::uint64_t> values(static_cast<std::size_t>(n));
  h5(H5Aread(attribute.get(), H5T_NATIVE_UINT64, values.data()), "H5Aread", what);
  return values;
}

// --- the texts --------------------------------------------------------------------------------

/// The text items of a checkpoint, datasets /text/NAME of bytes.
struct Texts {
  std::string run_state, scene, physics_keys;
  template <class Self, class F>
  static void each(Self& t, F&& f) {
    f("run_state", t.run_state);
    f("scene", t.scene);
    f("physics_keys", t.physics_keys);
  }
};

// --- the header -------------------------------------------------------------------------------

/// The root attributes that say whether a file is a complete checkpoint this code can read.
struct Identity {
  int format_version = 0;
  long step = 0;
};
Identity read_identity(hid_t file, const std::string& path) {
  std::string format;
  try {
    format = read_string_attribute(file, "format", path);
  } catch (const std::exception&) {
    throw std::runtime_error(path + ": not a Firn checkpoint (no attribute format)");
  }
  if (format != kFormat) throw std::runtime_error(path + ": not a Firn checkpoint (format \"" + format + "\")");
  Identity id;
  std::int32_t version = 0;
  read_attribute(file, "format_version", H5T_NATIVE_INT32, 1, &version, path);
  if (version > checkpoint_format_version || version < 1) {
    throw std::runtime_error(path + ": checkpoint format version " + std::to_string(version) +
                             (version > checkpoint_format_version ? ", written by a newer Firn" : ", not valid") +
                             " (this Firn reads version " + std::to_string(checkpoint_format_version) + ")");
  }
  id.format_version = version;
  std::int32_t complete = 0;
  if (H5Aexists(file, "complete") <= 0) {
    throw std::runtime_error(path + ": incomplete checkpoint (its writer stopped before the end)");
  }
  read_attribute(file, "complete", H5T_NATIVE_INT32, 1, &complete, path);
  if (complete != 1) throw std::runtime_error(path + ": incomplete checkpoint (attribute complete is not 1)");
  std::int64_t step = 0;
  read_attribute(file, "step", H5T_NATIVE_INT64, 1, &step, path);
  id.step = long(step);
  return id;
}

/// Opens `path` read-only on this rank alone; a file that is missing, not a regular file or
/// not HDF5 (e.g. truncated) is a runtime_error naming it.
hid_t open_on_this_rank(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw std::runtime_error(path + ": no such checkpoint file");
  if (!fs::is_regular_file(path, ec)) throw std::runtime_error(path + ": not a regular file");
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file < 0) {
    throw std::runtime_error(path + ": not a readable HDF5 file (truncated or corrupt?)" + hdf5_error_details());
  }
  return file;
}

CheckpointHeader read_header_on_root(const std::string& path) {
  QuietHdf5 quiet;
  H5Id file(open_on_this_rank(path), H5Fclose);
  CheckpointHeader h;
  h.path = path;
  const Identity id = read_identity(file.get(), path);
  h.format_version = id.format_version;
  h.step = id.step;
  h.code_version = read_string_attribute(file.get(), "code_version", path);
  std::int32_t dim = 0, state_width = 0;
  std::uint64_t particles = 0;
  read_attribute(file.get(), "dim", H5T_NATIVE_INT32, 1, &dim, path);
  read_attribute(file.get(), "time", H5T_NATIVE_DOUBLE, 1, &h.time, path);
  read_attribute(file.get(), "particles", H5T_NATIVE_UINT64, 1, &particles, path);
  read_attribute(file.get(), "state_width", H5T_NATIVE_INT32, 1, &state_width, path);
  if ((dim != 2 && dim != 3) || state_width < 0) throw std::runtime_error(path + ": invalid dim or state_width");
  h.dim = dim;
  h.particles = particles;
  h.state_width = state_width;

  const std::string where = path + ":/layout";
  H5Id layout(h5(H5Gopen2(file.get(), "layout", H5P_DEFAULT), "H5Gopen2(/layout)", path), H5Gclose);
  const std::vector<std::uint64_t> counts = read_u64_array_attribute(layout.get(), "counts", where);
  const std::vector<std::uint64_t> procs = read_u64_array_attribute(layout.get(), "procs", where);
  const std::vector<std::uint64_t> ranges = read_u64_array_attribute(layout.get(), "ranges", where);
  unsigned long long sum = 0;
  for (auto c : counts) sum += c;
  if (counts.empty() || sum != particles) {
    throw std::runtime_error(where + ": the particles per rank add up to " + std::to_string(sum) + ", not " +
                             std::to_string(particles));
  }
  h.counts.assign(counts.begin(), counts.end());
  if (procs.size() != 3) throw std::runtime_error(where + ": attribute procs does not hold 3 values");
  std::size_t next = 0;
  for (int d = 0; d < 3; ++d) {
    if (procs[d] > ranges.size() - next) throw std::runtime_error(where + ": attribute ranges is too short");
    h.ranges[d].assign(ranges.begin() + long(next), ranges.begin() + long(next + procs[d]));
    next += procs[d];
  }

  Texts texts;
  H5Id group(h5(H5Gopen2(file.get(), "text", H5P_DEFAULT), "H5Gopen2(/text)", path), H5Gclose);
  Texts::each(texts, [&](const char* name, std::string& text) {
    const std::string what = path + ":/text/" + name;
    H5Id dataset(h5(H5Dopen2(group.get(), name, H5P_DEFAULT), "H5Dopen2", what), H5Dclose);
    H5Id space(h5(H5Dget_space(dataset.get()), "H5Dget_space", what), H5Sclose);
    const hssize_t n = h5(H5Sget_simple_extent_npoints(space.get()), "H5Sget_simple_extent_npoints", what);
    text.assign(std::size_t(n), '\0');
    if (n > 0) h5(H5Dread(dataset.get(), H5T_NATIVE_UCHAR, H5S_ALL, H5S_ALL, H5P_DEFAULT, text.data()), "H5Dread", what);
    std::uint64_t stored = 0;
    read_attribute(group.get(), ("checksum_" + std::string(name)).c_str(), H5T_NATIVE_UINT64, 1, &stored, path + ":/text");
    if (rows_checksum(text.data(), text.size(), 1, 0) != stored) {
      throw std::runtime_error(what + ": checksum mismatch (the file is corrupt)");
    }
  });
  h.state = read_run_state(texts.run_state, path + ":/text/run_state");
  if (h.state.step != h.step) throw std::runtime_error(path + ": the run state's step differs from the attribute step");
  h.scene_text = std::move(texts.scene);
  h.physics_keys = std::move(texts.physics_keys);
  file.close("H5Fclose", path);
  return h;
}

// --- broadcasting the header ------------------------------------------------------------------

/// f(item) over the header's items: one list for packing and unpacking.
template <class H, class F>
void each_header_item(H& h, F&& f) {
  f(h.path);
  f(h.format_version);
  f(h.code_version);
  f(h.dim);
  f(h.step);
  f(h.time);
  f(h.particles);
  f(h.state_width);
  f(h.scene_text);
  f(h.physics_keys);
}

std::string pack_header(const CheckpointHeader& h) {
  Packer b;
  each_header_item(h, [&](const auto& item) { b.put(item); });
  b.put(std::uint64_t(h.counts.size()));
  for (auto c : h.counts) b.put(c);
  for (const auto& r : h.ranges) {
    b.put(std::uint64_t(r.size()));
    for (auto v : r) b.put(v);
  }
  b.put(write_run_state(h.state));
  return b.bytes();
}

CheckpointHeader unpack_header(const std::string& bytes) {
  Unpacker b(bytes);
  CheckpointHeader h;
  each_header_item(h, [&](auto& item) {
    using T = std::decay_t<decltype(item)>;
    if constexpr (std::is_same_v<T, std::string>)
      item = b.get_string();
    else
      item = b.get<T>();
  });
  h.counts.resize(b.get<std::uint64_t>());
  for (auto& c : h.counts) c = b.get<unsigned long long>();
  for (auto& r : h.ranges) {
    r.resize(b.get<std::uint64_t>());
    for (auto& v : r) v = b.get<long long>();
  }
  h.state = read_run_state(b.get_string(), h.path);
  return h;
}

// --- the directory ----------------------------------------------------------------------------

/// The step in a checkpoint file's name ("checkpoint_000120.h5" -> 120), or -1.
long step_in_name(const std::string& name) {
  const std::string prefix = "checkpoint_", suffix = ".h5";
  if (name.size() < prefix.size() + 6 + suffix.size() || name.rfind(prefix, 0) != 0 ||
      name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0)
    return -1;
  const std::string digits = name.substr(prefix.size(), name.size() - prefix.size() - suffix.size());
  if (digits.size() > 18 || !std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return -1;
  return std::stol(digits);
}

/// The complete checkpoints in `directory` by recorded step, and the problems of the other
/// checkpoint files (rank 0).
struct Listing {
  std::vector<std::pair<long, fs::path>> complete;  // ascending step
  std::vector<std::string> problems;
  bool any_file = false;
};
Listing list_checkpoints(const std::string& directory) {
  Listing listing;
  std::error_code ec;
  if (!fs::is_directory(directory, ec)) return listing;
  for (const auto& entry : fs::directory_iterator(directory, ec)) {
    const std::string name = entry.path().filename().string();
    if (step_in_name(name) < 0) continue;
    listing.any_file = true;
    try {
      QuietHdf5 quiet;
      H5Id file(open_on_this_rank(entry.path().string()), H5Fclose);
      listing.complete.emplace_back(read_identity(file.get(), entry.path().string()).step, entry.path());
    } catch (const std::exception& e) {
      listing.problems.push_back(e.what());
    }
  }
  if (ec) throw std::runtime_error(directory + ": cannot list: " + ec.message());
  std::sort(listing.complete.begin(), listing.complete.end());
  return listing;
}

}  // namespace

std::string checkpoint_file_name(long step) {
  char name[64];
  std::snprintf(name, sizeof name, "checkpoint_%06ld.h5", step);
  return name;
}

template <int dim>
std::string write_checkpoint(MPI_Comm comm, const std::string& directory, const CheckpointSource<dim>& source,
                             int keep) {
  const Particles<dim>& P = source.particles;
  const int rank = comm_rank(comm, "checkpoint");
  const fs::path final_path = fs::path(directory) / checkpoint_file_name(source.state.step);
  const fs::path tmp_path = final_path.string() + ".tmp";
  const std::string file = final_path.string();

  // Every rank writes the same attributes: the texts as rank 0 has them.
  Texts texts{write_run_state(source.state), source.scene_text, source.physics_keys};
  Texts::each(texts, [&](const char*, std::string& text) { text = broadcast_string(comm, text, 0, file); });

  int size = 1;
  FIRN_MPI_IN(file, MPI_Comm_size(comm, &size));
  unsigned long long local = P.size(), offset = 0, total = 0;
  FIRN_MPI_IN(file, MPI_Exscan(&local, &offset, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, comm));
  if (rank == 0) offset = 0;
  FIRN_MPI_IN(file, MPI_Allreduce(&local, &total, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, comm));
  std::vector<std::uint64_t> counts(static_cast<std::size_t>(size));
  const std::uint64_t local64 = local;
  FIRN_MPI_IN(file, MPI_Allgather(&local64, 1, MPI_UINT64_T, counts.data(), 1, MPI_UINT64_T, comm));
  const Slab slab{offset, local, total};

  std::vector<std::uint64_t> checksums;
  P.for_each_field([&](const char*, const auto& field, int width) {
    using T = typename std::decay_t<decltype(field)>::value_type;
    checksums.push_back(rows_checksum(field.data(), sizeof(T) * std::size_t(width), P.size(), offset));
  });
  FIRN_MPI_IN(file, MPI_Allreduce(MPI_IN_PLACE, checksums.data(), int(checksums.size()), MPI_UINT64_T, MPI_SUM, comm));

  check_room(comm, directory, double(total) * 8 * P.packed_doubles() + double(texts.scene.size()), file);
  const std::string error = capture_error([&] {
    QuietHdf5 quiet;
    CollectiveFile out(comm, tmp_path.string(), file, source.state.step, source.state.time, dim);
    killed_here_for_tests("created");
    const hid_t root = out.file.get();
    write_string_attribute(root, "format", kFormat, file);
    const std::int32_t version = checkpoint_format_version, state_width = P.state_width;
    write_attribute(root, "format_version", H5T_NATIVE_INT32, &version, file);
    write_string_attribute(root, "code_version", FIRN_VERSION, file);
    const std::uint64_t particles = total;
    write_attribute(root, "particles", H5T_NATIVE_UINT64, &particles, file);
    write_attribute(root, "state_width", H5T_NATIVE_INT32, &state_width, file);

    H5Id group(h5(H5Gcreate2(root, "particles", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), "H5Gcreate2", file), H5Gclose);
    // Straight from the particle arrays, in pieces (no copy of a field, no MPI-IO call near 2 GiB).
    std::vector<RowDataset> sets;
    P.for_each_field([&](const char* name, const auto& field, int width) {
      using T = typename std::decay_t<decltype(field)>::value_type;
      sets.push_back(rows_at(name, h5_type<T>(), {static_cast<unsigned long long>(width)}, sizeof(T) * std::size_t(width),
                             field.data()));
    });
    write_row_datasets(comm, group.get(), out.dxpl.get(), file + ":/particles/", sets, slab);
    for (std::size_t k = 0; k < sets.size(); ++k)
      write_attribute(group.get(), ("checksum_" + sets[k].name).c_str(), H5T_NATIVE_UINT64, &checksums[k], file);
    group.close("H5Gclose", file);
    killed_here_for_tests("particles");

    H5Id layout(h5(H5Gcreate2(root, "layout", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), "H5Gcreate2", file), H5Gclose);
    write_array_attribute(layout.get(), "counts", H5T_NATIVE_UINT64, counts.size(), counts.data(), file);
    std::vector<std::uint64_t> procs, ranges;
    for (const auto& r : source.grid.ranges()) {
      procs.push_back(r.size());
      ranges.insert(ranges.end(), r.begin(), r.end());
    }
    write_array_attribute(layout.get(), "procs", H5T_NATIVE_UINT64, procs.size(), procs.data(), file);
    write_array_attribute(layout.get(), "ranges", H5T_NATIVE_UINT64, ranges.size(), ranges.data(), file);
    layout.close("H5Gclose", file);

    H5Id text(h5(H5Gcreate2(root, "text", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), "H5Gcreate2", file), H5Gclose);
    Texts::each(texts, [&](const char* name, const std::string& value) {
      const hsize_t n = value.size(), mine = rank == 0 ? n : 0;
      write_hyperslab(comm, text.get(), out.dxpl.get(), file + ":/text/" + name, name, H5T_NATIVE_UCHAR, {n}, {0}, {mine},
                      value.data());
      const std::uint64_t sum = rows_checksum(value.data(), value.size(), 1, 0);
      write_attribute(text.get(), ("checksum_" + std::string(name)).c_str(), H5T_NATIVE_UINT64, &sum, file);
    });
    text.close("H5Gclose", file);

    const std::int32_t complete = 1;  // last: a reader takes a file without it for a torn one
    write_attribute(root, "complete", H5T_NATIVE_INT32, &complete, file);
    killed_here_for_tests("complete");
    out.file.close("H5Fclose", file);
  });
  publish(comm, error, tmp_path, final_path, file);
  killed_here_for_tests("renamed");

  // Only now, with the new one in place, the oldest beyond `keep` go.
  run_on_root(comm, file, [&] {
    const Listing listing = list_checkpoints(directory);
    const std::size_t n = listing.complete.size();
    for (std::size_t i = 0; i + std::size_t(keep) < n; ++i) {
      std::error_code ec;
      if (!fs::remove(listing.complete[i].second, ec) && ec) {
        throw std::runtime_error(listing.complete[i].second.string() + ": cannot remove: " + ec.message());
      }
    }
  });
  return file;
}

CheckpointHeader read_checkpoint_header(MPI_Comm comm, const std::string& path) {
  std::string packed;
  run_on_root<SceneError>(comm, path, [&] { packed = pack_header(read_header_on_root(path)); });
  return unpack_header(broadcast_string(comm, packed, 0, path));
}

std::string latest_checkpoint(MPI_Comm comm, const std::string& directory) {
  std::string latest;
  run_on_root<SceneError>(comm, directory, [&] {
    const Listing listing = list_checkpoints(directory);
    for (const std::string& problem : listing.problems) std::fprintf(stderr, "firn: warning: passing over %s\n", problem.c_str());
    if (listing.any_file && listing.complete.empty()) {
      throw std::runtime_error(directory + ": no complete checkpoint (" + listing.problems.front() + ")");
    }
    if (!listing.complete.empty()) latest = listing.complete.back().second.string();
  });
  return broadcast_string(comm, latest, 0, directory);
}

template <int dim>
Particles<dim> read_checkpoint_particles(MPI_Comm comm, const CheckpointHeader& h, bool own_slabs) {
  const int rank = comm_rank(comm, h.path);
  int size = 1;
  FIRN_MPI_IN(h.path, MPI_Comm_size(comm, &size));
  const unsigned long long n_total = h.particles;
  unsigned long long offset = 0, n = 0;
  if (own_slabs) {
    if (size != h.ranks()) throw std::logic_error("read_checkpoint_particles: own slabs on another rank count");
    for (int r = 0; r < rank; ++r) offset += h.counts[std::size_t(r)];
    n = h.counts[std::size_t(rank)];
  } else {  // even slabs: rank r reads rows [N r / size, N (r + 1) / size)
    offset = (n_total * std::uint64_t(rank)) / std::uint64_t(size);
    n = (n_total * std::uint64_t(rank + 1)) / std::uint64_t(size) - offset;
  }
  Particles<dim> P;
  P.state_width = h.state_width;
  P.resize(n);
  std::vector<std::uint64_t> sums, stored;
  const std::string error = capture_error([&] {
    QuietHdf5 quiet;
    H5Id fapl(mpio_access(comm, h.path), H5Pclose);
    H5Id dxpl(data_transfer(h.path), H5Pclose);
    H5Id file(h5(H5Fopen(h.path.c_str(), H5F_ACC_RDONLY, fapl.get()), "H5Fopen", h.path), H5Fclose);
    H5Id group(h5(H5Gopen2(file.get(), "particles", H5P_DEFAULT), "H5Gopen2(/particles)", h.path), H5Gclose);
    P.for_each_field([&](const char* name, auto& field, int width) {
      using T = typename std::decay_t<decltype(field)>::value_type;
      const std::string what = h.path + ":/particles/" + name;
      if (H5Lexists(group.get(), name, H5P_DEFAULT) <= 0) throw std::runtime_error(what + ": missing");
      H5Id dataset(h5(H5Dopen2(group.get(), name, H5P_DEFAULT), "H5Dopen2", what), H5Dclose);
      H5Id space(h5(H5Dget_space(dataset.get()), "H5Dget_space", what), H5Sclose);
      hsize_t dims[2] = {0, 0};
      if (H5Sget_simple_extent_ndims(space.get()) != 2 || H5Sget_simple_extent_dims(space.get(), dims, nullptr) < 0 ||
          dims[0] != n_total || dims[1] != hsize_t(width)) {
        throw std::runtime_error(what + ": not " + std::to_string(n_total) + " x " + std::to_string(width) + " values");
      }
      H5Id type(h5(H5Dget_type(dataset.get()), "H5Dget_type", what), H5Tclose);
      if (H5Tget_size(type.get()) != sizeof(T)) throw std::runtime_error(what + ": values of the wrong size");
      // This rank's rows in pieces (the transfer is independent): no MPI-IO call near 2 GiB.
      for (hsize_t first = 0; first < n && width > 0; first += kPieceRows) {
        const hsize_t rows = std::min<hsize_t>(kPieceRows, n - first);
        const hsize_t start[2] = {offset + first, 0}, count[2] = {rows, hsize_t(width)};
        H5Id memory(h5(H5Screate_simple(2, count, nullptr), "H5Screate_simple", what), H5Sclose);
        h5(H5Sselect_hyperslab(space.get(), H5S_SELECT_SET, start, nullptr, count, nullptr), "H5Sselect_hyperslab", what);
        h5(H5Dread(dataset.get(), h5_type<T>(), memory.get(), space.get(), dxpl.get(), field.data() + first * width),
           "H5Dread", what);
      }
      sums.push_back(rows_checksum(field.data(), sizeof(T) * std::size_t(width), n, offset));
      std::uint64_t value = 0;
      read_attribute(group.get(), ("checksum_" + std::string(name)).c_str(), H5T_NATIVE_UINT64, 1, &value,
                     h.path + ":/particles");
      stored.push_back(value);
    });
    group.close("H5Gclose", h.path);
    file.close("H5Fclose", h.path);
  });
  agree_or_throw<SceneError>(comm, error, h.path);
  FIRN_MPI_IN(h.path, MPI_Allreduce(MPI_IN_PLACE, sums.data(), int(sums.size()), MPI_UINT64_T, MPI_SUM, comm));
  std::size_t k = 0;
  std::string bad;
  P.for_each_field([&](const char* name, const auto&, int) {
    if (sums[k] != stored[k] && bad.empty()) bad = h.path + ":/particles/" + name + ": checksum mismatch (the file is corrupt)";
    ++k;
  });
  if (!bad.empty()) throw SceneError(bad);
  return P;
}

template std::string write_checkpoint<2>(MPI_Comm, const std::string&, const CheckpointSource<2>&, int);
template std::string write_checkpoint<3>(MPI_Comm, const std::string&, const CheckpointSource<3>&, int);
template Particles<2> read_checkpoint_particles<2>(MPI_Comm, const CheckpointHeader&, bool);
template Particles<3> read_checkpoint_particles<3>(MPI_Comm, const CheckpointHeader&, bool);

}  // namespace firn
