// Output: per-frame particle and (optional) grid HDF5 files written collectively with MPI-IO,
// the XDMF 2 indexes that ParaView opens, and diagnostics.csv. See io.hpp for the contract.
//
// Error policy: every HDF5 and MPI call is checked and a failure becomes a
// std::runtime_error naming the file and the call (MPI calls through FIRN_MPI_IN, whose
// firn::RunError is one). Steps that only some ranks perform (rank 0's mkdir, rename, XDMF
// and CSV writes, a resume's reading) and local argument checks are followed by an agreement
// step (firn/collective.hpp) so that every rank throws the same message instead of the others
// hanging in the next collective call.
#include "firn/io.hpp"

#include <hdf5.h>
#include <sys/stat.h>
#include <unistd.h>
#ifdef __linux__
#include <sys/vfs.h>
#endif

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <type_traits>

#include "firn/check.hpp"
#include "firn/collective.hpp"
#include "hdf5_support.hpp"
#include "packing.hpp"
#include "xdmf.hpp"

namespace firn {
namespace {

namespace fs = std::filesystem;
using namespace firn::hdf5;  // NOLINT(google-build-using-namespace): the HDF5 helpers

// ---------------------------------------------------------------------------------------
// Collective steps of a write

int comm_rank(MPI_Comm comm) { return firn::comm_rank(comm, "firn::Output"); }

/// Collective: the same write signature (frame, step, time, layout) on every rank, else the
/// write would hang or corrupt the file. Adds the mismatch to `error`, then agrees on it.
void agree_on_signature(MPI_Comm comm, std::string& error, const std::string& signature, const std::string& file) {
  const std::string reference = broadcast_string(comm, signature, 0, file);
  if (error.empty() && signature != reference) {
    error = file + ": arguments differ between ranks: rank " + std::to_string(comm_rank(comm)) + " has " +
            signature + "; rank 0 has " + reference;
  }
  agree_or_throw(comm, error, file);
}



// ---------------------------------------------------------------------------------------
// Frame contents and validation

/// Name of the connectivity dataset XDMF's Polyvertex topology points at (not a user field).
constexpr const char* kConnectivity = "connectivity";

std::string frame_file_name(int frame) {
  char name[64];
  std::snprintf(name, sizeof name, "particles_%06d.h5", frame);
  return name;
}

const char* type_name(ParticleField::Type type) {
  switch (type) {
    case ParticleField::Type::f64: return "f64";
    case ParticleField::Type::i32: return "i32";
    case ParticleField::Type::u64: return "u64";
  }
  return "?";
}

/// Everything that must be identical on all ranks for the collective write to be valid.
std::string write_signature(int frame, long step, double time,
                            const std::vector<ParticleField>& fields) {
  std::ostringstream s;
  char time_hex[64];
  std::snprintf(time_hex, sizeof time_hex, "%a", time);
  s << "frame " << frame << ", step " << step << ", time " << time_hex << ", fields";
  for (const auto& f : fields) {
    s << ' ' << f.name << ':' << type_name(f.type) << '[';
    for (std::size_t i = 0; i < f.shape.size(); ++i) s << (i ? "," : "") << f.shape[i];
    s << ']';
  }
  return s.str();
}

/// Local checks of the arguments; returns an error message or "".
std::string validate_fields(const std::vector<ParticleField>& fields, std::size_t n_local,
                            int dim, const std::string& file) {
  bool has_position = false;
  for (std::size_t i = 0; i < fields.size(); ++i) {
    const auto& f = fields[i];
    const std::string where = file + ": field '" + f.name + "'";
    // Names go verbatim into HDF5 paths and XDMF attributes: keep them plain.
    const bool plain = std::all_of(f.name.begin(), f.name.end(), [](unsigned char c) {
      return std::isalnum(c) || c == '_' || c == '-' || c == '.';
    });
    if (f.name.empty() || !plain || f.name == "." || f.name == ".." || f.name == kConnectivity) {
      return where + ": invalid or reserved dataset name (use letters, digits, _ - .)";
    }
    for (std::size_t j = 0; j < i; ++j) {
      if (fields[j].name == f.name) return where + ": given twice";
    }
    for (auto extent : f.shape) {
      if (extent == 0) return where + ": zero extent in per-particle shape";
    }
    if (n_local > 0 && f.data == nullptr && !f.rows) return where + ": null data for a non-empty rank";
    if (f.name == "position") {
      has_position = true;
      if (f.type != ParticleField::Type::f64 || f.shape.size() != 1 ||
          f.shape[0] != static_cast<unsigned long long>(dim)) {
        return where + ": must be f64 of shape {" + std::to_string(dim) + "}";
      }
    }
  }
  return has_position ? std::string() : file + ": no 'position' field";
}

// ---------------------------------------------------------------------------------------
// XDMF

/// XDMF 2 attribute type and the per-particle extents its DataItem declares. Verified with
/// ParaView 5.11's XDMFReader: Scalar {}, Vector {dim} (2-D padded to 3 components) and
/// Tensor {3,3} are read as such; for any other shape (e.g. a 2-D stress {2,2}) it splits
/// "N 2 2" into 2N tuples, so those are declared as a Matrix "N 4" (the same values in the
/// same order), which it reads as N tuples of 4 components.
struct XdmfAttribute {
  const char* type;
  std::vector<unsigned long long> extents;
};

XdmfAttribute xdmf_attribute(const std::vector<unsigned long long>& shape, int dim) {
  if (shape.empty()) return {"Scalar", {}};
  if (shape.size() == 1 && shape[0] == static_cast<unsigned long long>(dim)) {
    return {"Vector", shape};
  }
  if (shape == std::vector<unsigned long long>{3, 3}) return {"Tensor", shape};
  unsigned long long components = 1;
  for (auto extent : shape) components *= extent;
  return {"Matrix", {components}};
}

/// An XDMF DataItem's NumberType and Precision for a stored type.
std::pair<const char*, int> xdmf_number_type(ParticleField::Type type) {
  switch (type) {
    case ParticleField::Type::f64: return {"Float", 8};
    case ParticleField::Type::i32: return {"Int", 4};
    // XDMF 2 readers have no 64-bit unsigned type ("UInt" 8 comes out as saturated 32-bit
    // values in ParaView). Declared as signed 64-bit, the HDF5 library converts on read:
    // exact for values below 2^63, which ids are in practice. The file itself stays uint64.
    case ParticleField::Type::u64: return {"Int", 8};
  }
  throw std::logic_error("unknown ParticleField::Type");
}

std::string xdmf_dimensions(unsigned long long n, const std::vector<unsigned long long>& shape) {
  std::string dims = std::to_string(n);
  for (auto extent : shape) dims += " " + std::to_string(extent);
  return dims;
}

/// The DataItem of /particles/dataset in `file`: n rows of `shape`.
xdmf::DataItem particle_data_item(const std::string& file, const std::string& dataset,
                                  unsigned long long n, const std::vector<unsigned long long>& shape,
                                  ParticleField::Type type) {
  const auto [number_type, precision] = xdmf_number_type(type);
  return {"", xdmf_dimensions(n, shape), number_type, precision, "HDF", file + ":/particles/" + dataset};
}

void write_text_file_atomically(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    if (!out) throw std::runtime_error(tmp.string() + ": cannot open for writing: " +
                                       std::strerror(errno));
    out << text;
    out.close();
    if (!out) throw std::runtime_error(tmp.string() + ": write failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    throw std::runtime_error(path.string() + ": rename from " + tmp.string() +
                             " failed: " + std::strerror(errno));
  }
}

bool on_pseudo_filesystem(const std::string& path) {
#ifdef __linux__
  struct statfs fs_info;
  if (::statfs(path.c_str(), &fs_info) != 0) return false;
  constexpr long kProcMagic = 0x9fa0, kSysfsMagic = 0x62656572;
  return fs_info.f_type == kProcMagic || fs_info.f_type == kSysfsMagic;
#else
  (void)path;
  return false;
#endif
}


/// Collective: writes one complete frame file at `path` (`file` names it in messages).
void write_frame_file(MPI_Comm comm, int dim, const std::string& path, const std::string& file,
                      long step, double time, const Slab& slab,
                      const std::vector<ParticleField>& fields) {
  CollectiveFile out(comm, path, file, step, time, dim);
  const std::uint64_t particles = slab.n_total;
  write_attribute(out.file.get(), "particles", H5T_NATIVE_UINT64, &particles, file);

  // The group records the datasets' creation order, so that a resumed Output lists a frame's
  // fields in the XDMF index in the order they were written (as the run that wrote them did).
  H5Id gcpl(h5(H5Pcreate(H5P_GROUP_CREATE), "H5Pcreate(GROUP_CREATE)", file), H5Pclose);
  h5(H5Pset_link_creation_order(gcpl.get(), H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED),
     "H5Pset_link_creation_order", file);
  H5Id group(h5(H5Gcreate2(out.file.get(), "particles", H5P_DEFAULT, gcpl.get(), H5P_DEFAULT),
                "H5Gcreate2(/particles)", file),
             H5Gclose);
  std::vector<RowDataset> sets;
  for (const auto& f : fields) {
    std::size_t row_bytes = f.type == ParticleField::Type::i32 ? 4 : 8;
    for (auto extent : f.shape) row_bytes *= extent;
    if (f.data != nullptr || !f.rows)
      sets.push_back(rows_at(f.name, native_type(f.type), f.shape, row_bytes, f.data));
    else
      sets.push_back({f.name, native_type(f.type), f.shape, row_bytes, f.rows});
  }
  // Polyvertex connectivity 0..N-1: ParaView's readers draw no points without it.
  std::vector<std::int64_t> connectivity;
  sets.push_back({kConnectivity, H5T_NATIVE_INT64, {}, 8, [&](std::size_t first, std::size_t count) -> const void* {
                    connectivity.resize(count);
                    std::iota(connectivity.begin(), connectivity.end(), std::int64_t(slab.offset + first));
                    return connectivity.data();
                  }});
  write_row_datasets(comm, group.get(), out.dxpl.get(), file + ":/particles/", sets, slab);
  group.close("H5Gclose", file);
  out.file.close("H5Fclose", file);
}

// ---------------------------------------------------------------------------------------
// Grid frames

std::string grid_file_name(int frame) {
  char name[64];
  std::snprintf(name, sizeof name, "grid_%06d.h5", frame);
  return name;
}

std::string hex(double value) {
  char text[64];
  std::snprintf(text, sizeof text, "%a", value);
  return text;
}

/// Everything about a grid frame that must be identical on all ranks.
std::string grid_signature(int frame, long step, double time, const GridBlock& b) {
  std::ostringstream s;
  s << "frame " << frame << ", step " << step << ", time " << hex(time) << ", nodes "
    << b.nodes[0] << 'x' << b.nodes[1] << 'x' << b.nodes[2] << ", origin " << hex(b.origin[0])
    << ',' << hex(b.origin[1]) << ',' << hex(b.origin[2]) << ", spacing " << hex(b.spacing)
    << ", dof " << b.dof;
  return s.str();
}

/// Local checks of a grid block; returns an error message or "".
std::string validate_grid_block(const GridBlock& b, int dim, const std::string& file) {
  if (b.dof < 1 + dim) {
    return file + ": " + std::to_string(b.dof) + " values per node, need at least " +
           std::to_string(1 + dim) + " (mass and velocity)";
  }
  if (!(b.spacing > 0) || !std::isfinite(b.spacing)) return file + ": spacing must be > 0";
  unsigned long long count = 1;
  for (int d = 0; d < 3; ++d) {
    if (b.nodes[d] == 0 || (d >= dim && b.nodes[d] != 1)) {
      return file + ": bad node count on axis " + std::to_string(d);
    }
    if (b.start[d] + b.size[d] > b.nodes[d] || (d >= dim && b.size[d] > 1)) {
      return file + ": this rank's node box lies outside the grid on axis " + std::to_string(d);
    }
    count *= b.size[d];
  }
  if (count > 0 && b.data == nullptr) return file + ": null data for a non-empty node box";
  return {};
}

/// HDF5 extents of a grid field in C order: (nz,) ny, nx, then `extra` (e.g. dim).
std::vector<hsize_t> grid_extents(const std::array<unsigned long long, 3>& xyz, int dim,
                                  std::vector<hsize_t> extra) {
  std::vector<hsize_t> e;
  for (int d = dim - 1; d >= 0; --d) e.push_back(xyz[d]);
  e.insert(e.end(), extra.begin(), extra.end());
  return e;
}

/// Collective: writes one complete grid frame file at `path` (`file` names it in messages).
void write_grid_file(MPI_Comm comm, int dim, const std::string& path, const std::string& file,
                     long step, double time, const GridBlock& b) {
  CollectiveFile out(comm, path, file, step, time, dim);
  write_array_attribute(out.file.get(), "origin", H5T_NATIVE_DOUBLE, hsize_t(dim), b.origin.data(),
                        file);
  write_attribute(out.file.get(), "spacing", H5T_NATIVE_DOUBLE, &b.spacing, file);

  // This rank's values, split out of the interleaved per-node dofs.
  const std::size_t n = std::size_t(b.size[0]) * b.size[1] * b.size[2];
  std::vector<double> mass(n), velocity(n * dim);
  for (std::size_t k = 0; k < n; ++k) {
    const double* node = b.data + k * std::size_t(b.dof);
    mass[k] = node[0];
    for (int d = 0; d < dim; ++d) velocity[k * dim + d] = node[1 + d];
  }
  H5Id group(h5(H5Gcreate2(out.file.get(), "grid", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
                "H5Gcreate2(/grid)", file),
             H5Gclose);
  const hsize_t components = hsize_t(dim);
  write_hyperslab(comm, group.get(), out.dxpl.get(), file + ":/grid/mass", "mass", H5T_NATIVE_DOUBLE,
                  grid_extents(b.nodes, dim, {}), grid_extents(b.start, dim, {}),
                  grid_extents(b.size, dim, {}), mass.data());
  write_hyperslab(comm, group.get(), out.dxpl.get(), file + ":/grid/velocity", "velocity",
                  H5T_NATIVE_DOUBLE, grid_extents(b.nodes, dim, {components}),
                  grid_extents(b.start, dim, {0}), grid_extents(b.size, dim, {components}),
                  velocity.data());
  group.close("H5Gclose", file);
  out.file.close("H5Fclose", file);
}

// ---------------------------------------------------------------------------------------
// Reading back an earlier run's output (Output's resume; rank 0, serial HDF5)

/// The frame number of a file named prefix + NNNNNN + suffix the way frame_file_name and
/// grid_file_name write it (%06d), or -1 for any other name.
int parse_frame_name(const std::string& name, const std::string& prefix, const std::string& suffix) {
  if (name.size() < prefix.size() + 6 + suffix.size() || name.size() > prefix.size() + 9 + suffix.size() ||
      name.compare(0, prefix.size(), prefix) != 0 ||
      name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0) {
    return -1;
  }
  const std::string digits = name.substr(prefix.size(), name.size() - prefix.size() - suffix.size());
  if (digits.find_first_not_of("0123456789") != std::string::npos) return -1;
  const int frame = std::stoi(digits);
  char canonical[16];
  std::snprintf(canonical, sizeof canonical, "%06d", frame);
  return digits == canonical ? frame : -1;
}

/// diagnostics.csv's header: the standard columns, then the extra ones.
std::string diagnostics_header(int dim, const std::vector<std::string>& extra_columns) {
  std::string header = std::string("step,time,dt,particles,mass,momentum_x,momentum_y") +
                       (dim == 3 ? ",momentum_z" : "") +
                       ",kinetic_energy,elastic_energy,gravitational_energy,max_speed,imbalance,wall_seconds";
  for (const std::string& name : extra_columns) header += "," + name;
  return header;
}


/// The root attributes every frame file has; checks dim against the Output's.
struct FrameAttributes {
  double time = 0;
  long step = 0;
};
FrameAttributes read_frame_attributes(hid_t file, int dim, const std::string& path) {
  FrameAttributes a;
  std::int64_t step = 0;
  std::int32_t file_dim = 0;
  read_attribute(file, "time", H5T_NATIVE_DOUBLE, 1, &a.time, path);
  read_attribute(file, "step", H5T_NATIVE_INT64, 1, &step, path);
  read_attribute(file, "dim", H5T_NATIVE_INT32, 1, &file_dim, path);
  if (file_dim != dim) {
    throw std::runtime_error(path + ": a " + std::to_string(file_dim) + "-D frame, the output is " +
                             std::to_string(dim) + "-D");
  }
  a.step = static_cast<long>(step);
  return a;
}

/// A dataset's extents and, if it is one ParticleField has, its type.
struct DatasetInfo {
  std::vector<unsigned long long> dims;
  bool known_type = false;
  ParticleField::Type type = ParticleField::Type::f64;
  bool int64 = false;  // signed 64-bit (the connectivity's type)
};
DatasetInfo dataset_info(hid_t group, const std::string& name, const std::string& what) {
  H5Id dataset(h5(H5Dopen2(group, name.c_str(), H5P_DEFAULT), "H5Dopen2", what), H5Dclose);
  H5Id space(h5(H5Dget_space(dataset.get()), "H5Dget_space", what), H5Sclose);
  const int rank = h5(H5Sget_simple_extent_ndims(space.get()), "H5Sget_simple_extent_ndims", what);
  std::vector<hsize_t> dims(rank);
  h5(H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr), "H5Sget_simple_extent_dims", what);
  H5Id type(h5(H5Dget_type(dataset.get()), "H5Dget_type", what), H5Tclose);
  const H5T_class_t type_class = h5(H5Tget_class(type.get()), "H5Tget_class", what);
  const std::size_t size = H5Tget_size(type.get());
  if (size == 0) throw std::runtime_error(what + ": H5Tget_size failed" + hdf5_error_details());
  DatasetInfo info;
  info.dims.assign(dims.begin(), dims.end());
  if (type_class == H5T_FLOAT && size == 8) {
    info.known_type = true;
    info.type = ParticleField::Type::f64;
  } else if (type_class == H5T_INTEGER) {
    const bool is_signed = h5(H5Tget_sign(type.get()), "H5Tget_sign", what) == H5T_SGN_2;
    if (size == 4 && is_signed) {
      info.known_type = true;
      info.type = ParticleField::Type::i32;
    } else if (size == 8 && !is_signed) {
      info.known_type = true;
      info.type = ParticleField::Type::u64;
    }
    info.int64 = size == 8 && is_signed;
  }
  return info;
}

/// The names of `group`'s members in creation order where the file recorded it (frame files
/// do, see write_frame_file), else in name order.
std::vector<std::string> member_names(hid_t group, const std::string& what) {
  H5Id gcpl(h5(H5Gget_create_plist(group), "H5Gget_create_plist", what), H5Pclose);
  unsigned order_flags = 0;
  h5(H5Pget_link_creation_order(gcpl.get(), &order_flags), "H5Pget_link_creation_order", what);
  const H5_index_t index = (order_flags & H5P_CRT_ORDER_INDEXED) ? H5_INDEX_CRT_ORDER : H5_INDEX_NAME;
  H5G_info_t info;
  h5(H5Gget_info(group, &info), "H5Gget_info", what);
  std::vector<std::string> names;
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t len =
        h5(H5Lget_name_by_idx(group, ".", index, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT), "H5Lget_name_by_idx", what);
    std::string name(std::size_t(len) + 1, '\0');
    h5(H5Lget_name_by_idx(group, ".", index, H5_ITER_INC, i, name.data(), name.size(), H5P_DEFAULT),
       "H5Lget_name_by_idx", what);
    name.resize(std::size_t(len));
    names.push_back(std::move(name));
  }
  return names;
}

/// What the XDMF index needs of a particle frame file, checked to be what write_frame_file
/// writes: every dataset under /particles has `particles` rows and a ParticleField type,
/// position is f64 {dim}, and the connectivity is there.
struct ParticleFrameInfo {
  FrameAttributes attributes;
  unsigned long long n_total = 0;
  std::vector<ParticleField> fields;
};
ParticleFrameInfo read_particle_frame(const std::string& path, int dim) {
  QuietHdf5 quiet;
  H5Id file(h5(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), "H5Fopen", path), H5Fclose);
  ParticleFrameInfo frame;
  frame.attributes = read_frame_attributes(file.get(), dim, path);
  std::uint64_t particles = 0;
  read_attribute(file.get(), "particles", H5T_NATIVE_UINT64, 1, &particles, path);
  frame.n_total = particles;
  H5Id group(h5(H5Gopen2(file.get(), "particles", H5P_DEFAULT), "H5Gopen2(/particles)", path), H5Gclose);
  bool has_connectivity = false;
  for (const std::string& name : member_names(group.get(), path + ":/particles")) {
    const std::string what = path + ":/particles/" + name;
    const DatasetInfo info = dataset_info(group.get(), name, what);
    if (info.dims.empty() || info.dims[0] != frame.n_total) {
      throw std::runtime_error(what + ": not " + std::to_string(frame.n_total) + " rows (the attribute particles)");
    }
    if (name == kConnectivity) {
      if (info.dims.size() != 1 || !info.int64) throw std::runtime_error(what + ": not an int64 array");
      has_connectivity = true;
      continue;
    }
    if (!info.known_type) throw std::runtime_error(what + ": neither f64, i32 nor u64");
    frame.fields.push_back({name, {info.dims.begin() + 1, info.dims.end()}, info.type, nullptr});
  }
  const std::string error = validate_fields(frame.fields, 0, dim, path);
  if (!error.empty()) throw std::runtime_error(error);
  if (!has_connectivity) throw std::runtime_error(path + ": no /particles/" + kConnectivity);
  file.close("H5Fclose", path);
  return frame;
}

/// What the XDMF index needs of a grid frame file: its time and step, node counts, origin
/// and spacing, checked to be what write_grid_file writes.
struct GridFrameInfo {
  FrameAttributes attributes;
  GridBlock geometry;
};
GridFrameInfo read_grid_frame(const std::string& path, int dim) {
  QuietHdf5 quiet;
  H5Id file(h5(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), "H5Fopen", path), H5Fclose);
  GridFrameInfo frame;
  frame.attributes = read_frame_attributes(file.get(), dim, path);
  GridBlock& g = frame.geometry;
  read_attribute(file.get(), "origin", H5T_NATIVE_DOUBLE, dim, g.origin.data(), path);
  read_attribute(file.get(), "spacing", H5T_NATIVE_DOUBLE, 1, &g.spacing, path);
  H5Id group(h5(H5Gopen2(file.get(), "grid", H5P_DEFAULT), "H5Gopen2(/grid)", path), H5Gclose);
  const DatasetInfo mass = dataset_info(group.get(), "mass", path + ":/grid/mass");
  const DatasetInfo velocity = dataset_info(group.get(), "velocity", path + ":/grid/velocity");
  std::vector<unsigned long long> velocity_dims = mass.dims;
  velocity_dims.push_back(static_cast<unsigned long long>(dim));
  if (mass.dims.size() != std::size_t(dim) || velocity.dims != velocity_dims || !mass.known_type ||
      mass.type != ParticleField::Type::f64 || !velocity.known_type || velocity.type != ParticleField::Type::f64) {
    throw std::runtime_error(path + ": /grid/mass and /grid/velocity are not f64 arrays of the grid's " +
                             std::to_string(dim) + "-D node counts (and dim components)");
  }
  for (int d = 0; d < dim; ++d) g.nodes[d] = mass.dims[dim - 1 - d];  // stored z, y, x
  file.close("H5Fclose", path);
  return frame;
}

/// diagnostics.csv kept up to last_step: its header (checked, extra columns included) and rows of
/// steps <= last_step. A last line without its newline is a row cut short by the stop, and goes.
std::string kept_diagnostics(const fs::path& csv, int dim, const std::vector<std::string>& extra_columns,
                             long last_step) {
  std::ifstream in(csv, std::ios::binary);
  if (!in) throw std::runtime_error(csv.string() + ": cannot open for reading: " + std::strerror(errno));
  std::ostringstream whole;
  whole << in.rdbuf();
  if (in.bad()) throw std::runtime_error(csv.string() + ": read failed");
  const std::string text = whole.str();
  std::string kept;
  std::size_t begin = 0;
  for (long line = 1;; ++line) {
    const std::size_t end = text.find('\n', begin);
    if (end == std::string::npos) break;
    const std::string row = text.substr(begin, end - begin);
    begin = end + 1;
    if (line == 1) {
      if (row != diagnostics_header(dim, extra_columns)) {
        std::string extra;  // " with the extra columns a, b"
        for (const std::string& name : extra_columns)
          extra += (extra.empty() ? " with the extra columns " : ", ") + name;
        throw std::runtime_error(csv.string() + ": line 1 is not the header of a " + std::to_string(dim) +
                                 "-D run's diagnostics" + extra);
      }
    } else {
      char* rest = nullptr;
      errno = 0;
      const long step = std::strtol(row.c_str(), &rest, 10);
      if (rest == row.c_str() || *rest != ',' || errno != 0) {
        throw std::runtime_error(csv.string() + ": line " + std::to_string(line) + " does not start with a step");
      }
      if (step > last_step) continue;
    }
    kept += row + '\n';
  }
  if (kept.empty()) throw std::runtime_error(csv.string() + ": no header line");
  return kept;
}


}  // namespace

// ---------------------------------------------------------------------------------------

void check_output_directory(const std::string& directory) {
  auto fail = [&](const std::string& why) {
    throw std::runtime_error("output directory " + directory + ": " + why);
  };
  if (directory.empty()) fail("empty path");

  // Walk up lexically to the nearest existing ancestor (the directory itself if it exists).
  fs::path probe = directory;
  bool is_target = true;
  for (;;) {
    const std::string name = probe.empty() ? "." : probe.string();
    struct stat info;
    if (::stat(name.c_str(), &info) == 0) {
      const std::string who = is_target ? std::string("it") : name;
      if (!S_ISDIR(info.st_mode)) fail(who + " exists and is not a directory");
      if (::access(name.c_str(), W_OK | X_OK) != 0) {
        fail(who + " is not writable: " + std::strerror(errno));
      }
      // Root passes access() on /proc and /sys, where nothing can be created.
      if (on_pseudo_filesystem(name)) fail(who + " is on a proc/sys pseudo-filesystem");
      return;
    }
    // ENOTDIR: a component is a regular file; keep walking up to report which.
    if (errno != ENOENT && errno != ENOTDIR) {
      fail("cannot access " + name + ": " + std::strerror(errno));
    }
    const fs::path parent = probe.parent_path();
    if (probe.empty() || parent == probe) fail("no existing ancestor");
    probe = parent;
    is_target = false;
  }
}

namespace {

/// The directory in messages about it.
std::string directory_context(const std::string& directory) { return "output directory " + directory; }

int checked_dim(int dim, const std::string& directory) {
  if (dim != 2 && dim != 3) {
    throw std::invalid_argument(directory_context(directory) + ": dim must be 2 or 3, not " + std::to_string(dim));
  }
  return dim;
}

/// The extra diagnostics columns, checked: a name must be a plain CSV field (not empty; no
/// comma, quote or line break).
std::vector<std::string> checked_extra_columns(std::vector<std::string> names, const std::string& directory) {
  for (const std::string& name : names) {
    if (name.empty() || name.find_first_of(",\"\r\n") != std::string::npos) {
      throw std::invalid_argument(directory_context(directory) + ": diagnostics column name \"" + name +
                                  "\" is not a plain CSV field (empty, or has a comma, quote or line break)");
    }
  }
  return names;
}

/// A frame file, a left-over temporary of one, or an index (and its temporary): the files an
/// Output owns in its directory. A frame file's number goes to `frame`, else -1.
bool output_file(const std::string& name, int* frame) {
  *frame = -1;
  for (const char* prefix : {"particles_", "grid_"}) {
    if ((*frame = parse_frame_name(name, prefix, ".h5")) >= 0) return true;
    if (parse_frame_name(name, prefix, ".h5.tmp") >= 0) return true;
  }
  return name == "particles.xmf" || name == "grid.xmf" || name == "particles.xmf.tmp" || name == "grid.xmf.tmp" ||
         name == "scene.toml.tmp";
}

/// A checkpoint file (checkpoint.hpp) or a left-over temporary of one: the step in its name
/// goes to `step` (-1 for a temporary).
bool checkpoint_file(const std::string& name, long* step) {
  *step = -1;
  const std::string prefix = "checkpoint_";
  if (name.rfind(prefix, 0) != 0) return false;
  for (const std::string suffix : {".h5", ".h5.tmp"}) {
    if (name.size() < prefix.size() + 6 + suffix.size() || name.size() > prefix.size() + 18 + suffix.size() ||
        name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0)
      continue;
    const std::string digits = name.substr(prefix.size(), name.size() - prefix.size() - suffix.size());
    if (digits.find_first_not_of("0123456789") != std::string::npos) continue;
    if (suffix == ".h5") *step = std::stol(digits);
    return true;
  }
  return false;
}

}  // namespace

Output::Output(MPI_Comm comm, std::string directory, int dim, std::vector<std::string> extra_columns)
    : comm_(comm), rank_(comm_rank(comm)), directory_(std::move(directory)), dim_(checked_dim(dim, directory_)),
      extra_columns_(checked_extra_columns(std::move(extra_columns), directory_)) {
  const std::string context = directory_context(directory_);
  run_on_root<OutputFailure>(comm_, context, [&] {
    std::error_code ec;
    fs::create_directories(directory_, ec);
    if (ec) throw std::runtime_error(context + ": cannot create: " + ec.message());
    // A new run owns the directory's frames: remove an earlier run's, so that no stale,
    // higher-numbered frame is left next to this run's (other files are left alone).
    // Its checkpoints go too: they belong to the earlier run.
    for (const auto& entry : fs::directory_iterator(directory_, ec)) {
      int frame = -1;
      long step = -1;
      const std::string name = entry.path().filename().string();
      if (output_file(name, &frame) || checkpoint_file(name, &step)) fs::remove(entry.path(), ec);
    }
    const fs::path csv = fs::path(directory_) / "diagnostics.csv";
    diagnostics_.open(csv, std::ios::trunc);
    if (!diagnostics_) {
      throw std::runtime_error(csv.string() + ": cannot open for writing: " + std::strerror(errno));
    }
    diagnostics_ << diagnostics_header(dim_, extra_columns_) << '\n';
    diagnostics_.flush();
    if (!diagnostics_) throw std::runtime_error(csv.string() + ": write failed");
  });
}

Output::Output(MPI_Comm comm, std::string directory, int dim, const Resume& resume,
               std::vector<std::string> extra_columns)
    : comm_(comm), rank_(comm_rank(comm)), directory_(std::move(directory)), dim_(checked_dim(dim, directory_)),
      extra_columns_(checked_extra_columns(std::move(extra_columns), directory_)) {
  const std::string context = directory_context(directory_);
  if (resume.frames_kept < 0) {
    throw std::invalid_argument(context + ": cannot keep " + std::to_string(resume.frames_kept) + " frames");
  }
  run_on_root(comm_, context, [&] { resume_on_root(resume); });

  // Every rank gets rank 0's frame lists (only rank 0 writes the indexes, but the lists are
  // the Output's state and are kept the same everywhere, as after a write).
  Packer pack;
  if (rank_ == 0) {
    pack.put(std::uint64_t(frames_.size()));
    for (const Frame& f : frames_) {
      pack.put(f.frame);
      pack.put(f.time);
      pack.put(f.n_total);
      pack.put(f.step);
      pack.put(std::uint64_t(f.fields.size()));
      for (const ParticleField& field : f.fields) {
        pack.put(field.name);
        pack.put(field.type);
        pack.put(std::uint64_t(field.shape.size()));
        for (unsigned long long extent : field.shape) pack.put(extent);
      }
    }
    pack.put(std::uint64_t(grid_frames_.size()));
    for (const GridFrame& f : grid_frames_) {
      pack.put(f.frame);
      pack.put(f.time);
      pack.put(f.step);
      pack.put(f.geometry.nodes);
      pack.put(f.geometry.origin);
      pack.put(f.geometry.spacing);
    }
  }
  const std::string bytes = broadcast_string(comm_, pack.bytes(), 0, context);
  if (rank_ == 0) return;
  Unpacker unpack(bytes);
  for (auto n = unpack.get<std::uint64_t>(); n > 0; --n) {
    const int frame = unpack.get<int>();
    const double time = unpack.get<double>();
    const auto n_total = unpack.get<unsigned long long>();
    const long step = unpack.get<long>();
    std::vector<ParticleField> fields(unpack.get<std::uint64_t>());
    for (ParticleField& field : fields) {
      field.name = unpack.get_string();
      field.type = unpack.get<ParticleField::Type>();
      field.shape.resize(unpack.get<std::uint64_t>());
      for (unsigned long long& extent : field.shape) extent = unpack.get<unsigned long long>();
    }
    remember_frame(frame, step, time, n_total, fields);
  }
  for (auto n = unpack.get<std::uint64_t>(); n > 0; --n) {
    const int frame = unpack.get<int>();
    const double time = unpack.get<double>();
    const long step = unpack.get<long>();
    GridBlock geometry;
    geometry.nodes = unpack.get<std::array<unsigned long long, 3>>();
    geometry.origin = unpack.get<std::array<double, 3>>();
    geometry.spacing = unpack.get<double>();
    remember_grid_frame(frame, step, time, geometry);
  }
}

void Output::resume_on_root(const Resume& resume) {
  const std::string context = directory_context(directory_);
  const fs::path dir(directory_);
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    throw std::runtime_error(context + ": " + (fs::exists(dir, ec) ? "not a directory" : "does not exist") +
                             " (nothing to resume)");
  }

  // 1. Read and check everything that stays, changing nothing yet: a failed resume leaves
  //    the directory as it was.
  std::vector<fs::path> stale;
  std::vector<int> grid_kept;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    int frame = -1;
    long step = -1;
    if (checkpoint_file(name, &step)) {
      // Temporaries, and checkpoints of steps after the one resumed from (a later future of
      // the run, abandoned by restarting from an earlier checkpoint) go.
      if (step < 0 || step > resume.last_step) stale.push_back(entry.path());
      continue;
    }
    if (!output_file(name, &frame) || name == "particles.xmf" || name == "grid.xmf") continue;
    if (frame < 0 || frame >= resume.frames_kept) {
      stale.push_back(entry.path());  // a later frame, or a temporary
    } else if (name.rfind("grid_", 0) == 0) {
      grid_kept.push_back(frame);
    }
  }
  if (ec) throw std::runtime_error(context + ": cannot list: " + ec.message());
  std::sort(grid_kept.begin(), grid_kept.end());

  auto check_step = [&](const std::string& path, long step) {
    if (step > resume.last_step) {
      throw std::runtime_error(path + ": written at step " + std::to_string(step) + ", after the step " +
                               std::to_string(resume.last_step) + " to resume from");
    }
  };
  std::vector<ParticleFrameInfo> particle_frames;
  for (int k = 0; k < resume.frames_kept; ++k) {
    const std::string path = (dir / frame_file_name(k)).string();
    if (!fs::exists(path, ec)) {
      throw std::runtime_error(path + ": missing (frames 0 to " + std::to_string(resume.frames_kept - 1) +
                               " are to be kept)");
    }
    particle_frames.push_back(read_particle_frame(path, dim_));
    check_step(path, particle_frames.back().attributes.step);
  }
  std::vector<GridFrameInfo> grid_frames;
  for (int k : grid_kept) {
    const std::string path = (dir / grid_file_name(k)).string();
    grid_frames.push_back(read_grid_frame(path, dim_));
    check_step(path, grid_frames.back().attributes.step);
  }
  const fs::path csv = dir / "diagnostics.csv";
  const std::string diagnostics = kept_diagnostics(
      csv, dim_, extra_columns_, resume.rows_through >= 0 ? std::min(resume.rows_through, resume.last_step) : resume.last_step);

  // 2. Drop what the stopped run wrote after the checkpoint, then rewrite the indexes and
  //    diagnostics.csv (each atomically) to hold just what stays.
  for (const fs::path& path : stale) {
    if (!fs::remove(path, ec) && ec) {
      throw std::runtime_error(path.string() + ": cannot remove: " + ec.message());
    }
  }
  for (int k = 0; k < resume.frames_kept; ++k) {
    const ParticleFrameInfo& f = particle_frames[std::size_t(k)];
    remember_frame(k, f.attributes.step, f.attributes.time, f.n_total, f.fields);
  }
  for (std::size_t i = 0; i < grid_kept.size(); ++i) {
    const GridFrameInfo& f = grid_frames[i];
    remember_grid_frame(grid_kept[i], f.attributes.step, f.attributes.time, f.geometry);
  }
  for (const char* name : {"particles.xmf", "grid.xmf"}) {
    const bool listed = name[0] == 'p' ? !frames_.empty() : !grid_frames_.empty();
    if (listed) continue;
    if (!fs::remove(dir / name, ec) && ec) {
      throw std::runtime_error((dir / name).string() + ": cannot remove: " + ec.message());
    }
  }
  if (!frames_.empty()) write_xdmf();
  if (!grid_frames_.empty()) write_grid_xdmf();
  write_text_file_atomically(csv, diagnostics);
  diagnostics_.open(csv, std::ios::app);
  if (!diagnostics_) throw std::runtime_error(csv.string() + ": cannot open for appending: " + std::strerror(errno));
}

Output::~Output() = default;

bool output_files_abandoned() { return files_abandoned(); }

void Output::write_text(const std::string& name, const std::string& text) {
  check_diagnostics();
  run_on_root<OutputFailure>(comm_, "output file " + name, [&] {
    const fs::path path = fs::path(directory_) / name, tmp = path.string() + ".tmp";
    {
      std::ofstream out(tmp, std::ios::trunc);
      out << text;
      if (!out.flush()) throw std::runtime_error(tmp.string() + ": write failed");
    }
    std::error_code ec;
    fs::rename(tmp, path, ec);
    if (ec) throw std::runtime_error(path.string() + ": cannot rename into place: " + ec.message());
  });
}

void Output::write_particles(int frame, long step, double time, std::size_t n_local,
                             const std::vector<ParticleField>& fields) {
  const std::string name = frame_file_name(frame);
  const fs::path final_path = fs::path(directory_) / name;
  const fs::path tmp_path = final_path.string() + ".tmp";
  const std::string file = final_path.string();

  check_diagnostics();
  // 1. Arguments: local checks, then the same frame/step/time/fields on every rank (a
  //    mismatch would otherwise hang or corrupt the collective write).
  std::string error = frame < 0 ? file + ": negative frame number"
                                 : validate_fields(fields, n_local, dim_, file);
  agree_on_signature(comm_, error, write_signature(frame, step, time, fields), file);

  // 2. This rank's rows: offset = sum of n_local over lower ranks.
  unsigned long long local = n_local, offset = 0, total = 0;
  FIRN_MPI_IN(file, MPI_Exscan(&local, &offset, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, comm_));
  if (rank_ == 0) offset = 0;  // MPI leaves rank 0's Exscan result undefined
  FIRN_MPI_IN(file, MPI_Allreduce(&local, &total, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, comm_));
  const Slab slab{offset, local, total};
  double row_bytes = 8;  // the connectivity
  for (const ParticleField& f : fields) {
    double values = 1;
    for (auto extent : f.shape) values *= double(extent);
    row_bytes += values * (f.type == ParticleField::Type::i32 ? 4 : 8);
  }
  check_room(comm_, directory_, double(total) * row_bytes, file);

  // 3. Collective write under the temporary name. HDF5 failures here are normally
  //    collective themselves (file creation, metadata), so all ranks reach agree_or_throw.
  error = capture_error([&] {
    QuietHdf5 quiet;
    write_frame_file(comm_, dim_, tmp_path.string(), file, step, time, slab, fields);
  });
  // 4. Only a complete, closed file gets the final name; then the index is rewritten.
  publish(comm_, error, tmp_path, final_path, file);
  remember_frame(frame, step, time, total, fields);
  run_on_root<OutputFailure>(comm_, file, [&] { write_xdmf(); });
}

void Output::remember_frame(int frame, long step, double time, unsigned long long n_total,
                            const std::vector<ParticleField>& fields) {
  Frame entry{frame, time, n_total, step, fields};
  for (auto& f : entry.fields) f.data = nullptr;  // the caller's buffers are not ours to keep
  last_fields_ = entry.fields;
  // Rewriting a frame number (e.g. after a restart) replaces its entry.
  frames_.erase(std::remove_if(frames_.begin(), frames_.end(),
                               [&](const Frame& f) { return f.frame == frame; }),
                frames_.end());
  frames_.push_back(std::move(entry));
  std::stable_sort(frames_.begin(), frames_.end(), [](const Frame& a, const Frame& b) {
    return a.time < b.time || (a.time == b.time && a.frame < b.frame);
  });
}

void Output::write_xdmf() {
  std::vector<xdmf::UniformGrid> grids;
  for (const auto& f : frames_) {
    const std::string h5 = frame_file_name(f.frame);
    const unsigned long long n = f.n_total;
    xdmf::UniformGrid g;
    g.name = "frame_" + std::to_string(f.frame);
    g.time = f.time;
    g.topology_type = "Polyvertex";
    g.topology_attributes = {{"NumberOfElements", std::to_string(n)}, {"NodesPerElement", "1"}};
    // The connectivity is stored as int64 (written by write_frame_file).
    g.topology_data = {{"", xdmf_dimensions(n, {}), "Int", 8, "HDF", h5 + ":/particles/" + kConnectivity}};
    g.geometry_type = dim_ == 3 ? "XYZ" : "XY";
    g.geometry_data = {particle_data_item(h5, "position", n, {static_cast<unsigned long long>(dim_)},
                                          ParticleField::Type::f64)};
    for (const auto& field : f.fields) {
      if (field.name == "position") continue;
      const XdmfAttribute attribute = xdmf_attribute(field.shape, dim_);
      g.attributes.push_back(
          {field.name, attribute.type, particle_data_item(h5, field.name, n, attribute.extents, field.type)});
    }
    grids.push_back(std::move(g));
  }
  write_text_file_atomically(fs::path(directory_) / "particles.xmf",
                             xdmf::temporal_collection("particles", grids));
}

void Output::write_grid(int frame, long step, double time, const GridBlock& block) {
  const std::string name = grid_file_name(frame);
  const fs::path final_path = fs::path(directory_) / name;
  const fs::path tmp_path = final_path.string() + ".tmp";
  const std::string file = final_path.string();

  check_diagnostics();
  // 1. Arguments: local checks, the same geometry on every rank, and blocks that tile the
  //    grid (their node counts add up to the grid's).
  std::string error = frame < 0 ? file + ": negative frame number"
                                 : validate_grid_block(block, dim_, file);
  agree_on_signature(comm_, error, grid_signature(frame, step, time, block), file);
  unsigned long long local = block.size[0] * block.size[1] * block.size[2], total = 0;
  FIRN_MPI_IN(file, MPI_Allreduce(&local, &total, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, comm_));
  if (total != block.nodes[0] * block.nodes[1] * block.nodes[2]) {
    throw std::runtime_error(file + ": the ranks' node boxes hold " + std::to_string(total) +
                             " nodes, the grid has " +
                             std::to_string(block.nodes[0] * block.nodes[1] * block.nodes[2]));
  }

  check_room(comm_, directory_, double(total) * 8 * (1 + dim_), file);
  // 2. Collective write under the temporary name, as for particle frames.
  error = capture_error([&] {
    QuietHdf5 quiet;
    write_grid_file(comm_, dim_, tmp_path.string(), file, step, time, block);
  });
  // 3. Rename into place once complete, then rewrite the index.
  publish(comm_, error, tmp_path, final_path, file);
  remember_grid_frame(frame, step, time, block);
  run_on_root<OutputFailure>(comm_, file, [&] { write_grid_xdmf(); });
}

void Output::remember_grid_frame(int frame, long step, double time, const GridBlock& geometry) {
  GridFrame entry{frame, time, step, geometry};
  entry.geometry.data = nullptr;  // the caller's buffer is not ours to keep
  // Rewriting a frame number (e.g. after a restart) replaces its entry.
  grid_frames_.erase(std::remove_if(grid_frames_.begin(), grid_frames_.end(),
                                    [&](const GridFrame& f) { return f.frame == frame; }),
                     grid_frames_.end());
  grid_frames_.push_back(entry);
  std::stable_sort(grid_frames_.begin(), grid_frames_.end(),
                   [](const GridFrame& a, const GridFrame& b) {
                     return a.time < b.time || (a.time == b.time && a.frame < b.frame);
                   });
}

void Output::write_grid_xdmf() {
  // XDMF's CoRectMesh lists Dimensions, origin and spacing slowest axis first: z, y, x. A 2-D
  // grid is declared as a 3DCoRectMesh one node thick (Dimensions "1 ny nx", z origin 0), and
  // its DataItems as "1 ny nx" and "1 ny nx 2" over the (ny, nx) and (ny, nx, 2) datasets.
  // Verified with ParaView 5.11: XDMFReader and Xdmf3ReaderS read it as image data in the
  // x-y plane, where the particles are, and XDMFReader pads the velocity to 3 components.
  // Declared as a 2DCoRectMesh, XDMFReader puts the grid in the y-z plane and fails to read
  // the 2-component velocity.
  std::vector<xdmf::UniformGrid> grids;
  for (const auto& f : grid_frames_) {
    const std::string h5 = grid_file_name(f.frame);
    const GridBlock& geometry = f.geometry;
    std::string dims, origin, spacing;
    for (int d = 2; d >= 0; --d) {  // 2-D: nodes[2] = 1, origin[2] = 0
      const char* sep = d == 2 ? "" : " ";
      dims += sep + std::to_string(geometry.nodes[d]);
      origin += sep + xdmf::number(geometry.origin[d]);
      spacing += sep + xdmf::number(geometry.spacing);
    }
    xdmf::UniformGrid g;
    g.name = "frame_" + std::to_string(f.frame);
    g.time = f.time;
    g.topology_type = "3DCoRectMesh";
    g.topology_attributes = {{"Dimensions", dims}};
    g.geometry_type = "ORIGIN_DXDYDZ";
    g.geometry_data = {{"Origin", "3", "Float", 8, "XML", origin}, {"Spacing", "3", "Float", 8, "XML", spacing}};
    g.attributes = {{"mass", "Scalar", {"", dims, "Float", 8, "HDF", h5 + ":/grid/mass"}},
                    {"velocity", "Vector",
                     {"", dims + " " + std::to_string(dim_), "Float", 8, "HDF", h5 + ":/grid/velocity"}}};
    grids.push_back(std::move(g));
  }
  write_text_file_atomically(fs::path(directory_) / "grid.xmf", xdmf::temporal_collection("grid", grids));
}

void Output::append_diagnostics(const DiagnosticsRow& row) {
  // Checked on every rank, so that a bad row fails everywhere alike.
  if (row.extra.size() != extra_columns_.size()) {
    throw std::invalid_argument((fs::path(directory_) / "diagnostics.csv").string() + ": a row with " +
                                std::to_string(row.extra.size()) + " extra values, expected " +
                                std::to_string(extra_columns_.size()) + " (one per extra column)");
  }
  if (rank_ != 0) return;
  // %.17g round-trips every double exactly.
  char line[1024];
  int len = std::snprintf(line, sizeof line, "%ld,%.17g,%.17g,%llu,%.17g,%.17g,%.17g", row.step,
                          row.time, row.dt, row.particles, row.mass, row.momentum[0],
                          row.momentum[1]);
  if (dim_ == 3) len += std::snprintf(line + len, sizeof line - len, ",%.17g", row.momentum[2]);
  std::snprintf(line + len, sizeof line - len, ",%.17g,%.17g,%.17g,%.17g,%.17g,%.17g",
                row.kinetic, row.elastic, row.gravitational, row.max_speed, row.imbalance,
                row.wall_seconds);
  std::string text = line;
  for (double value : row.extra) {
    std::snprintf(line, sizeof line, ",%.17g", value);
    text += line;
  }
  if (!diagnostics_error_.empty()) return;  // reported at the next collective step
  diagnostics_ << text << '\n';
  diagnostics_.flush();
  if (!diagnostics_) {
    diagnostics_error_ = (fs::path(directory_) / "diagnostics.csv").string() + ": write failed: " + std::strerror(errno);
  }
}

void Output::check_diagnostics() {
  agree_or_throw<OutputFailure>(comm_, diagnostics_error_, directory_);
}

void Output::close() { check_diagnostics(); }

}  // namespace firn
