// HDF5 helpers shared by the writers and readers of Firn's files (src/io.cpp: frames and grid
// frames; src/checkpoint.cpp: checkpoints): checked calls whose failures name the file, owned
// identifiers, collective hyperslab writes and attributes. Internal to firn_io/firn_core.
#pragma once

#include <hdf5.h>
#include <sys/statvfs.h>
#include <mpi.h>

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <algorithm>
#include <cstring>
#include <deque>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "firn/check.hpp"
#include "firn/collective.hpp"
#include "firn/io.hpp"

namespace firn::hdf5 {


/// Silences HDF5's automatic error-stack printing for a scope; we report errors ourselves.
class QuietHdf5 {
 public:
  QuietHdf5() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~QuietHdf5() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }
  QuietHdf5(const QuietHdf5&) = delete;
  QuietHdf5& operator=(const QuietHdf5&) = delete;

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

/// The innermost entries of HDF5's error stack, for a readable message; clears the stack.
inline std::string hdf5_error_details() {
  struct Walk {
    std::string text;
    int count = 0;
  } walk;
  auto visit = [](unsigned, const H5E_error2_t* err, void* data) -> herr_t {
    auto* w = static_cast<Walk*>(data);
    if (w->count++ < 2 && err->desc != nullptr) {
      w->text += w->text.empty() ? "" : "; ";
      w->text += std::string(err->func_name ? err->func_name : "?") + ": " + err->desc;
    }
    return 0;
  };
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, visit, &walk);
  H5Eclear2(H5E_DEFAULT);
  return walk.text.empty() ? std::string() : " (" + walk.text + ")";
}

/// Checks an HDF5 return value (hid_t or herr_t: negative means failure).
template <class T>
inline T h5(T rc, const char* call, const std::string& file) {
  if (rc < 0) throw std::runtime_error(file + ": " + call + " failed" + hdf5_error_details());
  return rc;
}

/// Owns an HDF5 identifier. close() reports failures (which matter for the file: that is
/// when buffered data reach the disk); the destructor is the unwinding path and ignores them.
/// Set once a collective write failed on some rank: from then on the open files are left as
/// they are. Closing one flushes metadata to the file system that just failed, and HDF5's
/// close is collective inside: the ranks can fail at different points of it and wait for each
/// other for ever. main() then ends every rank with MPI_Abort, never reaching HDF5's own
/// clean-up (the earlier files are complete and closed; the partial one is a .tmp).
inline bool& files_abandoned() {
  static bool abandoned = false;
  return abandoned;
}

/// Collective: rank 0 checks that the file system of `directory` has room for a file of about
/// `bytes` (with a margin for HDF5's metadata), else every rank throws OutputFailure naming
/// `file`. Before the file is created: HDF5 1.10's close (its metadata flush) does not survive
/// a full disk on several ranks, its ranks fail at different points and wait for each other.
/// (A disk filled by someone else between this check and the write can still fail a write;
/// write_hyperslab agrees on that.)
inline void check_room(MPI_Comm comm, const std::string& directory, double bytes, const std::string& file) {
  run_on_root<OutputFailure>(comm, file, [&] {
    struct statvfs fs {};
    if (::statvfs(directory.c_str(), &fs) != 0) return;  // unknown: let the write tell
    const double free = double(fs.f_bavail) * double(fs.f_frsize), need = 1.1 * bytes + 262144;
    if (need > free) {
      char text[256];
      std::snprintf(text, sizeof text, ": No space left on device (the file needs about %.3g MiB, %.3g MiB are free)",
                    need / 1048576.0, free / 1048576.0);
      throw std::runtime_error(file + text);
    }
  });
}

class H5Id {
 public:
  using Closer = herr_t (*)(hid_t);
  H5Id(hid_t id, Closer closer) : id_(id), closer_(closer) {}
  ~H5Id() {
    if (id_ >= 0 && !files_abandoned()) closer_(id_);
  }
  H5Id(const H5Id&) = delete;
  H5Id& operator=(const H5Id&) = delete;
  hid_t get() const { return id_; }
  /// Hand the id over (no close here).
  hid_t release() {
    const hid_t id = id_;
    id_ = -1;
    return id;
  }
  void close(const char* call, const std::string& file) {
    const hid_t id = id_;
    id_ = -1;
    h5(closer_(id), call, file);
  }

 private:
  hid_t id_;
  Closer closer_;
};

inline hid_t native_type(ParticleField::Type type) {
  switch (type) {
    case ParticleField::Type::f64: return H5T_NATIVE_DOUBLE;
    case ParticleField::Type::i32: return H5T_NATIVE_INT32;
    case ParticleField::Type::u64: return H5T_NATIVE_UINT64;
  }
  throw std::logic_error("unknown ParticleField::Type");
}

/// This rank's rows [offset, offset + n_local) of a dataset with n_total rows.
struct Slab {
  hsize_t offset = 0, n_local = 0, n_total = 0;
};

/// Test hook: the write of `what` fails on this rank (after it took part in the collective
/// H5Dwrite, as a full disk on one rank does) if FIRN_TEST_WRITE_FAIL is "RANK:TEXT" with
/// this rank and a TEXT that `what` contains.
inline void write_failure_for_tests(MPI_Comm comm, const std::string& what) {
  static const char* wanted = std::getenv("FIRN_TEST_WRITE_FAIL");
  if (wanted == nullptr) return;
  const std::string spec = wanted;
  const std::size_t colon = spec.find(':');
  if (colon == std::string::npos) return;
  if (std::to_string(comm_rank(comm, what)) == spec.substr(0, colon) && what.find(spec.substr(colon + 1)) != std::string::npos)
    throw std::runtime_error(what + ": H5Dwrite failed (No space left on device; injected by FIRN_TEST_WRITE_FAIL)");
}

/// Collective: creates /group/name of extents `dims` and writes this rank's box [start, start +
/// count) (a contiguous C-order buffer at `data`) with the transfer list `dxpl` (data_transfer()).
/// Every rank must call it, also those with an empty box, which select nothing in both
/// dataspaces: collective I/O needs every rank in H5Dwrite. `what` names the dataset in
/// messages. A failure on any rank (a full disk may fail one rank's part only) is agreed
/// before anyone goes on to the next collective call: every rank throws the same
/// OutputFailure, and they unwind (closing the file) together.
inline void write_hyperslab(MPI_Comm comm, hid_t group, hid_t dxpl, const std::string& what, const std::string& name,
                            hid_t type, const std::vector<hsize_t>& dims, const std::vector<hsize_t>& start,
                            const std::vector<hsize_t>& count, const void* data) {
  const std::string error = capture_error([&] {
    const int rank = static_cast<int>(dims.size());
    H5Id file_space(h5(H5Screate_simple(rank, dims.data(), nullptr), "H5Screate_simple", what),
                    H5Sclose);
    H5Id dataset(h5(H5Dcreate2(group, name.c_str(), type, file_space.get(), H5P_DEFAULT,
                               H5P_DEFAULT, H5P_DEFAULT),
                    "H5Dcreate2", what),
                 H5Dclose);
    H5Id mem_space(h5(H5Screate_simple(rank, count.data(), nullptr), "H5Screate_simple", what),
                   H5Sclose);
    hsize_t local = 1, total = 1;
    for (int d = 0; d < rank; ++d) {
      local *= count[d];
      total *= dims[d];
    }
    if (local > 0) {
      h5(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr,
                             count.data(), nullptr),
         "H5Sselect_hyperslab", what);
    } else {
      h5(H5Sselect_none(file_space.get()), "H5Sselect_none", what);
      h5(H5Sselect_none(mem_space.get()), "H5Sselect_none", what);
    }
    // A dataset with no elements at all has no storage: H5Dwrite would fail on its undefined
    // address. dims are the same on every rank, so all skip it together.
    if (total == 0) {
      dataset.close("H5Dclose", what);
      return;
    }
    // An empty local array may have a null data(); HDF5 wants a buffer even for no elements.
    static const double dummy = 0;
    const void* buffer = data != nullptr ? data : &dummy;
    errno = 0;  // the system's reason, if the write fails in the file system (a full disk)
    if (H5Dwrite(dataset.get(), type, mem_space.get(), file_space.get(), dxpl, buffer) < 0) {
      const int reason = errno;
      throw std::runtime_error(what + ": H5Dwrite failed" + (reason ? std::string(": ") + std::strerror(reason) : "") +
                               hdf5_error_details());
    }
    dataset.close("H5Dclose", what);
    write_failure_for_tests(comm, what);
  });
  const std::string agreed = agreed_error(comm, error, what);
  if (!agreed.empty()) {
    files_abandoned() = true;
    throw OutputFailure(agreed);
  }
}

/// One dataset of rows for write_row_datasets: `shape` per row, `row_bytes` bytes a row, and
/// where this rank's rows [first, first + count) are (see ParticleField).
struct RowDataset {
  std::string name;
  hid_t type;
  std::vector<unsigned long long> shape;
  std::size_t row_bytes;
  ParticleField::Rows rows;
};

/// A RowDataset whose rows lie contiguous at `data`: each piece is read in place.
inline RowDataset rows_at(std::string name, hid_t type, std::vector<unsigned long long> shape, std::size_t row_bytes,
                          const void* data) {
  const auto* base = static_cast<const unsigned char*>(data);
  return {std::move(name), type, std::move(shape), row_bytes,
          [base, row_bytes](std::size_t first, std::size_t) -> const void* { return base ? base + first * row_bytes : nullptr; }};
}

/// Collective: creates every dataset of `sets` under `group` with slab.n_total rows and writes
/// this rank's slab in pieces of at most `piece_rows` rows: piece k of every dataset, then
/// piece k + 1, so a computed field holds one piece at a time and the rows a piece needs from
/// the particles are read once. Every rank makes the same number of H5Dwrite calls (the most
/// any rank needs; a rank with fewer rows selects nothing), so the transfer list may be
/// collective as well as independent. A
/// failure on any rank is agreed after each piece, and every rank throws the same
/// OutputFailure. `where` prefixes the names in messages ("FILE:/particles/").
inline void write_row_datasets(MPI_Comm comm, hid_t group, hid_t dxpl, const std::string& where,
                               const std::vector<RowDataset>& sets, const Slab& slab,
                               std::size_t piece_rows = kPieceRows) {
  std::deque<H5Id> datasets;  // H5Id does not move; a deque never moves its elements
  std::vector<std::vector<hsize_t>> dims(sets.size());
  auto agree = [&](const std::string& error) {
    const std::string agreed = agreed_error(comm, error, where);
    if (agreed.empty()) return;
    files_abandoned() = true;
    throw OutputFailure(agreed);
  };
  agree(capture_error([&] {
    for (std::size_t s = 0; s < sets.size(); ++s) {
      dims[s] = {slab.n_total};
      dims[s].insert(dims[s].end(), sets[s].shape.begin(), sets[s].shape.end());
      H5Id space(h5(H5Screate_simple(int(dims[s].size()), dims[s].data(), nullptr), "H5Screate_simple",
                    where + sets[s].name),
                 H5Sclose);
      datasets.emplace_back(h5(H5Dcreate2(group, sets[s].name.c_str(), sets[s].type, space.get(), H5P_DEFAULT,
                                          H5P_DEFAULT, H5P_DEFAULT),
                               "H5Dcreate2", where + sets[s].name),
                            H5Dclose);
    }
  }));
  // A dataset without elements has no storage (H5Dwrite would fail on its undefined address);
  // its extents are the same everywhere, so every rank skips its writes together.
  unsigned long long local = slab.n_local, most = 0;
  FIRN_MPI_IN(where, MPI_Allreduce(&local, &most, 1, MPI_UNSIGNED_LONG_LONG, MPI_MAX, comm));
  const std::size_t pieces = slab.n_total == 0 ? 0 : (most + piece_rows - 1) / piece_rows;
  for (std::size_t k = 0; k < pieces; ++k) {
    const std::size_t first = k * piece_rows;
    const std::size_t count = first < slab.n_local ? std::min<std::size_t>(piece_rows, slab.n_local - first) : 0;
    // Every dataset's write is collective: a rank whose write failed still takes part in the
    // others', and the first failure is agreed after the piece.
    std::string error;
    for (std::size_t s = 0; s < sets.size(); ++s) {
      hsize_t values = 1;
      for (hsize_t extent : dims[s]) values *= extent;
      if (values == 0) continue;  // no storage to write to (a state of width 0), on every rank
      std::string failed = capture_error([&] {
        const std::string what = where + sets[s].name;
        // Whole rows [offset + first, + count) of the (rows, shape...) file space; the memory side
        // is the same box, contiguous.
        std::vector<hsize_t> start(dims[s].size(), 0), box = dims[s];
        start[0] = slab.offset + first;
        box[0] = count;
        H5Id file_space(h5(H5Screate_simple(int(dims[s].size()), dims[s].data(), nullptr), "H5Screate_simple", what),
                        H5Sclose);
        H5Id mem_space(h5(H5Screate_simple(int(box.size()), box.data(), nullptr), "H5Screate_simple", what), H5Sclose);
        if (count > 0) {
          h5(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr, box.data(), nullptr),
             "H5Sselect_hyperslab", what);
        } else {
          h5(H5Sselect_none(file_space.get()), "H5Sselect_none", what);
          h5(H5Sselect_none(mem_space.get()), "H5Sselect_none", what);
        }
        static const double dummy = 0;  // HDF5 wants a buffer even for no elements
        const void* data = count > 0 ? sets[s].rows(first, count) : nullptr;
        errno = 0;  // the system's reason, if the write fails in the file system (a full disk)
        if (H5Dwrite(datasets[s].get(), sets[s].type, mem_space.get(), file_space.get(), dxpl, data ? data : &dummy) <
            0) {
          const int reason = errno;
          throw std::runtime_error(what + ": H5Dwrite failed" + (reason ? std::string(": ") + std::strerror(reason) : "") +
                                   hdf5_error_details());
        }
        if (k + 1 == pieces) write_failure_for_tests(comm, what);
      });
      if (error.empty()) error = std::move(failed);
    }
    agree(error);
  }
  agree(capture_error([&] {
    for (std::size_t s = 0; s < sets.size(); ++s) datasets[s].close("H5Dclose", where + sets[s].name);
  }));
}

/// Scalar attribute on `object`; collective in parallel HDF5 (same value on every rank).
inline void write_attribute(hid_t object, const char* name, hid_t type, const void* value,
                     const std::string& file) {
  const std::string what = file + ": attribute " + name;
  H5Id space(h5(H5Screate(H5S_SCALAR), "H5Screate", what), H5Sclose);
  H5Id attribute(h5(H5Acreate2(object, name, type, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                    "H5Acreate2", what),
                 H5Aclose);
  h5(H5Awrite(attribute.get(), type, value), "H5Awrite", what);
  attribute.close("H5Aclose", what);
}

/// 1-D array attribute of `n` values on `object`; collective like write_attribute.
inline void write_array_attribute(hid_t object, const char* name, hid_t type, hsize_t n,
                           const void* values, const std::string& file) {
  const std::string what = file + ": attribute " + name;
  H5Id space(h5(H5Screate_simple(1, &n, nullptr), "H5Screate_simple", what), H5Sclose);
  H5Id attribute(h5(H5Acreate2(object, name, type, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                    "H5Acreate2", what),
                 H5Aclose);
  h5(H5Awrite(attribute.get(), type, values), "H5Awrite", what);
  attribute.close("H5Aclose", what);
}

/// A file access list for MPI-IO on `comm`, and the transfer list of the raw-data writes.
/// Independent, not collective: each rank's rows of a piece are one contiguous block of the
/// file, which needs no aggregation, and Open MPI's collective two-phase write of a piece took
/// twice as long here (2 ranks, 830 000 particles: frames 2.27 -> 1.33 s, checkpoint 2.65 ->
/// 1.20 s). The metadata (file, datasets, attributes) is still created collectively.
inline hid_t mpio_access(MPI_Comm comm, const std::string& file) {
  H5Id fapl(h5(H5Pcreate(H5P_FILE_ACCESS), "H5Pcreate(FILE_ACCESS)", file), H5Pclose);
  h5(H5Pset_fapl_mpio(fapl.get(), comm, MPI_INFO_NULL), "H5Pset_fapl_mpio", file);
  return fapl.release();
}
inline hid_t data_transfer(const std::string& file) {
  H5Id dxpl(h5(H5Pcreate(H5P_DATASET_XFER), "H5Pcreate(DATASET_XFER)", file), H5Pclose);
  h5(H5Pset_dxpl_mpio(dxpl.get(), H5FD_MPIO_INDEPENDENT), "H5Pset_dxpl_mpio", file);
  return dxpl.release();
}

/// Collective: a new HDF5 file at `path` for collective MPI-IO writes, with the root attributes
/// every frame file has (time, step, dim). Members close in reverse order: the file first.
struct CollectiveFile {
  H5Id fapl, dxpl, file;
  CollectiveFile(MPI_Comm comm, const std::string& path, const std::string& name, long step, double time,
                 int dim)
      : fapl(mpio_access(comm, name), H5Pclose),
        dxpl(data_transfer(name), H5Pclose),
        file(h5(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()), "H5Fcreate", path), H5Fclose) {
    const std::int64_t step64 = step;
    const std::int32_t dim32 = dim;
    write_attribute(file.get(), "time", H5T_NATIVE_DOUBLE, &time, name);
    write_attribute(file.get(), "step", H5T_NATIVE_INT64, &step64, name);
    write_attribute(file.get(), "dim", H5T_NATIVE_INT32, &dim32, name);
  }
};

/// Reads the attribute `name` of `object`, which must hold `count` values, as `type`.
inline void read_attribute(hid_t object, const char* name, hid_t type, hssize_t count, void* values,
                    const std::string& file) {
  const std::string what = file + ": attribute " + name;
  H5Id attribute(h5(H5Aopen(object, name, H5P_DEFAULT), "H5Aopen", what), H5Aclose);
  H5Id space(h5(H5Aget_space(attribute.get()), "H5Aget_space", what), H5Sclose);
  const hssize_t n = h5(H5Sget_simple_extent_npoints(space.get()), "H5Sget_simple_extent_npoints", what);
  if (n != count) {
    throw std::runtime_error(what + ": " + std::to_string(n) + " values, expected " + std::to_string(count));
  }
  h5(H5Aread(attribute.get(), type, values), "H5Aread", what);
}

/// Collective, after the write under `tmp`: if any rank failed, the partial file goes and
/// every rank throws; else the complete file gets its final name (rename is atomic, so
/// readers never see a partial file under it).
inline void publish(MPI_Comm comm, const std::string& write_error, const std::filesystem::path& tmp, const std::filesystem::path& final_path,
             const std::string& file) {
  const int rank = comm_rank(comm, file);
  try {
    agree_or_throw<OutputFailure>(comm, write_error, file);
  } catch (...) {
    if (rank == 0) std::remove(tmp.c_str());  // best effort: a partial file is useless
    throw;
  }
  FIRN_MPI_IN(file, MPI_Barrier(comm));
  run_on_root<OutputFailure>(comm, file, [&] {
    if (std::rename(tmp.c_str(), final_path.c_str()) != 0) {
      throw std::runtime_error(file + ": rename from " + tmp.string() + " failed: " + std::strerror(errno));
    }
  });
}

}  // namespace firn::hdf5
