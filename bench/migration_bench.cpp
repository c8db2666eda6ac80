// Particle migration benchmark: Firn's Migrator<3> against PETSc's DMSwarm (BASIC type,
// per-point destination in DMSwarmField_rank, DMSwarmMigrate with remove_sent_points).
//
// Every rank holds N particles with Firn's 3-D state (x 3, v 3, C 9, F 9, mass, volume0, one model-state slot
// doubles, material int32, id uint64). Ranks sit on a periodic process grid (a 1-D chain along x by
// default, or the 3-D grid MPI_Dims_create picks); a rank's neighbours are the distinct ranks of
// its 3^3-1 neighbouring grid cells. Each repetition moves a fraction f of every rank's particles
// to randomly chosen neighbours (the fractions interleaved inside every repetition, after untimed
// priming steps that let the arrays reach their steady capacity) and times, in rotating order:
//   firn          Migrator<3>::migrate(particles, leavers) on Firn's SoA Particles<3>
//   dmswarm       DMSwarmMigrate(sw, PETSC_TRUE) on a DMSwarm that holds the particles itself
//                 (destination ranks written into DMSwarmField_rank before the clock starts, as
//                 Firn's leaver list is filled before migrate())
//   dmswarm+copy  DMSwarm used only as a transport for Firn's Particles<3>: resize the swarm, copy
//                 every field in, migrate, copy every field back out (what keeping Firn's arrays
//                 and calling DMSwarm for migration would cost)
// Which particles move, and where, is a hash of (id, step), so all three copies hold the same
// particles on every rank after every step; that is checked, as are the global count, the sum of
// ids, a sum of hashed ids, and (after priming and at the end) every field of every particle, bit
// for bit. Exit status 0 only if every check passed.
//
// Times are wall seconds per migration, max over ranks (barrier before each one); the table gives
// median, quartiles and minimum over the timed repetitions. Memory: every C++ heap allocation
// (global operator new) and every PETSc allocation (PetscMallocSet) is counted, so the table gives
// each method's resident storage per particle and the extra peak during one migration. MPI's own
// internal buffers are not counted (they are the same MPI for both).
//
// Options (PETSc style): -n 200000 -repeats 20 -prime 10 -fractions 0.001,0.01,0.05
//   -decomp slab|grid -swarm_buffer 4 -methods firn,dmswarm,dmswarm+copy
#include <petscdmswarm.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <stdexcept>
#include <string>
#include <vector>

#include "firn/check.hpp"
#include "firn/particles.hpp"

// ---- memory accounting -------------------------------------------------------------------------
namespace mem {
constexpr std::size_t kHeader = 16;  // keeps malloc's 16-byte alignment (PETSC_MEMALIGN is 16)
std::atomic<long long> current{0}, peak{0};

inline void add(long long bytes) {
  const long long now = current.fetch_add(bytes, std::memory_order_relaxed) + bytes;
  long long p = peak.load(std::memory_order_relaxed);
  while (now > p && !peak.compare_exchange_weak(p, now, std::memory_order_relaxed)) {
  }
}
__attribute__((noinline)) void* alloc(std::size_t n, bool clear) {
  void* base = clear ? std::calloc(1, n + kHeader) : std::malloc(n + kHeader);
  if (!base) return nullptr;
  *static_cast<std::size_t*>(base) = n;
  add(static_cast<long long>(n));
  return static_cast<char*>(base) + kHeader;
}
__attribute__((noinline)) void release(void* p) {
  if (!p) return;
  void* base = static_cast<char*>(p) - kHeader;
  current.fetch_sub(static_cast<long long>(*static_cast<std::size_t*>(base)), std::memory_order_relaxed);
  std::free(base);
}
__attribute__((noinline)) void* resize(void* p, std::size_t n) {
  if (!p) return alloc(n, false);
  void* base = static_cast<char*>(p) - kHeader;
  const std::size_t old = *static_cast<std::size_t*>(base);
  void* nb = std::realloc(base, n + kHeader);
  if (!nb) return nullptr;
  *static_cast<std::size_t*>(nb) = n;
  add(static_cast<long long>(n) - static_cast<long long>(old));
  return static_cast<char*>(nb) + kHeader;
}
/// Reset the high-water mark to the current use; returns the current use.
inline long long mark() {
  const long long now = current.load(std::memory_order_relaxed);
  peak.store(now, std::memory_order_relaxed);
  return now;
}

PetscErrorCode petsc_malloc(size_t n, PetscBool clear, int, const char[], const char[], void** result) {
  *result = alloc(n, clear == PETSC_TRUE);
  return (*result || n == 0) ? 0 : PETSC_ERR_MEM;
}
PetscErrorCode petsc_free(void* p, int, const char[], const char[]) {
  release(p);
  return 0;
}
PetscErrorCode petsc_realloc(size_t n, int, const char[], const char[], void** result) {
  if (n == 0) {
    release(*result);
    *result = nullptr;
    return 0;
  }
  void* p = resize(*result, n);
  if (!p) return PETSC_ERR_MEM;
  *result = p;
  return 0;
}
}  // namespace mem

void* operator new(std::size_t n) {
  if (void* p = mem::alloc(n, false)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { mem::release(p); }
void operator delete[](void* p) noexcept { mem::release(p); }
void operator delete(void* p, std::size_t) noexcept { mem::release(p); }
void operator delete[](void* p, std::size_t) noexcept { mem::release(p); }

// ---- helpers -----------------------------------------------------------------------------------
namespace {

using firn::Particles;
constexpr int dim = 3;
// x v C F mass volume0 and one model-state double (a snow scene: J_P): 27 doubles per particle.
constexpr int kStateWidth = 1;
constexpr int kDoubles = 2 * dim + 2 * dim * dim + 2 + kStateWidth;
static_assert(sizeof(PetscInt) == 4, "material is registered as PETSC_INT: needs 32-bit PetscInt");

#define CHK(call)                                                                   \
  do {                                                                              \
    PetscErrorCode ierr_ = (call);                                                  \
    if (ierr_) firn::petsc_failure(ierr_, #call, __FILE__, __LINE__);               \
  } while (0)

std::uint64_t splitmix(std::uint64_t z) {
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// The exact state of particle `id`: double component k (0..26, in the order x v C F mass volume0
// state) and its material. Integers up to 2^50 are exact in a double.
double value(std::uint64_t id, int k) { return double(id) + 0.125 * k; }
std::int32_t material_of(std::uint64_t id) { return std::int32_t(id % 7); }

struct Field {
  const char* name;
  int width;
  int offset;  // first component in value()'s numbering
};
constexpr std::array<Field, 7> kDoubleFields{{{"x", dim, 0},
                                              {"v", dim, dim},
                                              {"C", dim * dim, 2 * dim},
                                              {"F", dim * dim, 2 * dim + dim * dim},
                                              {"mass", 1, 2 * dim + 2 * dim * dim},
                                              {"volume0", 1, 2 * dim + 2 * dim * dim + 1},
                                              {"state", kStateWidth, 2 * dim + 2 * dim * dim + 2}}};

std::vector<double>& firn_field(Particles<dim>& P, int f) {
  switch (f) {
    case 0: return P.x;
    case 1: return P.v;
    case 2: return P.C;
    case 3: return P.F;
    case 4: return P.mass;
    case 5: return P.volume0;
    default: return P.state;
  }
}

/// Move decision for step s: the neighbour index (0..nn-1) particle `id` goes to, or -1.
int move_of(std::uint64_t id, std::uint64_t step, double f, int nn) {
  if (nn == 0) return -1;
  const std::uint64_t h = splitmix(id ^ splitmix(step + 0x5851F42D4C957F2Dull));
  if (double(h >> 11) * 0x1.0p-53 >= f) return -1;
  return int(splitmix(h) % std::uint64_t(nn));
}

struct Checksum {
  std::uint64_t count = 0, id_sum = 0, hash_sum = 0;
  void add(std::uint64_t id) {
    ++count;
    id_sum += id;
    hash_sum += splitmix(id);
  }
  bool operator==(const Checksum& o) const {
    return count == o.count && id_sum == o.id_sum && hash_sum == o.hash_sum;
  }
  Checksum global(MPI_Comm comm) const {
    Checksum g;
    std::uint64_t in[3] = {count, id_sum, hash_sum}, out[3];
    FIRN_MPI(MPI_Allreduce(in, out, 3, MPI_UINT64_T, MPI_SUM, comm));
    g.count = out[0];
    g.id_sum = out[1];
    g.hash_sum = out[2];
    return g;
  }
};

double median_of(std::vector<double> v, double q = 0.5) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = q * double(v.size() - 1);
  const std::size_t i = std::size_t(pos);
  const double t = pos - double(i);
  return i + 1 < v.size() ? v[i] * (1 - t) + v[i + 1] * t : v[i];
}

// ---- the three methods -------------------------------------------------------------------------
struct Method {
  virtual ~Method() = default;
  virtual const char* name() const = 0;
  virtual std::size_t size() = 0;
  /// Fill the destinations (neighbour rank or own rank) for this step from the ids, outside the
  /// clock; returns how many particles will leave.
  virtual std::size_t prepare(std::uint64_t step, double f) = 0;
  /// The timed part.
  virtual void migrate() = 0;
  virtual Checksum checksum() = 0;
  /// Number of particles whose fields differ from value(id, .) / material_of(id).
  virtual std::size_t bad_particles() = 0;
};

class FirnMethod : public Method {
 public:
  FirnMethod(MPI_Comm comm, const std::vector<int>& nbr, const std::vector<std::uint64_t>& ids, bool copy)
      : nbr_(nbr), copy_(copy) {
    FIRN_MPI(MPI_Comm_rank(comm, &rank_));
    P_.state_width = kStateWidth;
    P_.resize(ids.size());
    for (std::size_t p = 0; p < ids.size(); ++p) {
      for (int f = 0; f < int(kDoubleFields.size()); ++f) {
        const Field& fd = kDoubleFields[f];
        for (int c = 0; c < fd.width; ++c) firn_field(P_, f)[fd.width * p + c] = value(ids[p], fd.offset + c);
      }
      P_.material[p] = material_of(ids[p]);
      P_.id[p] = ids[p];
    }
    migrator_ = new firn::Migrator<dim>(comm, nbr_);
  }
  ~FirnMethod() override { delete migrator_; }
  const char* name() const override { return copy_ ? "dmswarm+copy" : "firn"; }
  std::size_t size() override { return P_.size(); }
  std::size_t prepare(std::uint64_t step, double f) override {
    leavers_.clear();
    dest_.resize(P_.size());
    for (std::size_t p = 0; p < P_.size(); ++p) {
      const int k = move_of(P_.id[p], step, f, int(nbr_.size()));
      dest_[p] = k < 0 ? rank_ : nbr_[k];
      if (k >= 0) leavers_.push_back({p, nbr_[k]});
    }
    return leavers_.size();
  }
  void migrate() override { migrator_->migrate(P_, leavers_); }
  Checksum checksum() override {
    Checksum c;
    for (std::uint64_t id : P_.id) c.add(id);
    return c;
  }
  std::size_t bad_particles() override {
    std::size_t bad = 0;
    for (std::size_t p = 0; p < P_.size(); ++p) {
      bool ok = P_.material[p] == material_of(P_.id[p]);
      for (int f = 0; f < int(kDoubleFields.size()); ++f) {
        const Field& fd = kDoubleFields[f];
        for (int c = 0; c < fd.width; ++c)
          ok = ok && firn_field(P_, f)[fd.width * p + c] == value(P_.id[p], fd.offset + c);
      }
      bad += !ok;
    }
    return bad;
  }

 protected:
  std::vector<int> nbr_;
  bool copy_;
  int rank_ = 0;
  Particles<dim> P_;
  std::vector<int> dest_;  // per particle (the DMSwarm copy method's rank field)
  std::vector<typename firn::Migrator<dim>::Leaver> leavers_;
  firn::Migrator<dim>* migrator_ = nullptr;
};

DM make_swarm(MPI_Comm comm, PetscInt n, PetscInt buffer) {
  DM sw;
  CHK(DMCreate(comm, &sw));
  CHK(DMSetType(sw, DMSWARM));
  CHK(DMSetDimension(sw, dim));
  CHK(DMSwarmSetType(sw, DMSWARM_BASIC));
  CHK(DMSwarmInitializeFieldRegister(sw));
  for (const Field& fd : kDoubleFields) CHK(DMSwarmRegisterPetscDatatypeField(sw, fd.name, fd.width, PETSC_DOUBLE));
  CHK(DMSwarmRegisterPetscDatatypeField(sw, "material", 1, PETSC_INT));
  CHK(DMSwarmRegisterPetscDatatypeField(sw, "id", 1, PETSC_INT64));
  CHK(DMSwarmFinalizeFieldRegister(sw));
  CHK(DMSwarmSetLocalSizes(sw, n, buffer));
  return sw;
}

template <class T>
T* get_field(DM sw, const char* name) {
  void* p = nullptr;
  CHK(DMSwarmGetField(sw, name, nullptr, nullptr, &p));
  return static_cast<T*>(p);
}
void restore_field(DM sw, const char* name) {
  void* p = nullptr;
  CHK(DMSwarmRestoreField(sw, name, nullptr, nullptr, &p));
}
PetscInt local_size(DM sw) {
  PetscInt n = 0;
  CHK(DMSwarmGetLocalSize(sw, &n));
  return n;
}

// DMSwarm as the particle store.
class SwarmMethod : public Method {
 public:
  SwarmMethod(MPI_Comm comm, const std::vector<int>& nbr, const std::vector<std::uint64_t>& ids, PetscInt buffer)
      : nbr_(nbr) {
    FIRN_MPI(MPI_Comm_rank(comm, &rank_));
    sw_ = make_swarm(comm, PetscInt(ids.size()), buffer);
    for (const Field& fd : kDoubleFields) {
      double* a = get_field<double>(sw_, fd.name);
      for (std::size_t p = 0; p < ids.size(); ++p)
        for (int c = 0; c < fd.width; ++c) a[fd.width * p + c] = value(ids[p], fd.offset + c);
      restore_field(sw_, fd.name);
    }
    PetscInt* mat = get_field<PetscInt>(sw_, "material");
    std::int64_t* id = get_field<std::int64_t>(sw_, "id");
    for (std::size_t p = 0; p < ids.size(); ++p) {
      mat[p] = material_of(ids[p]);
      id[p] = std::int64_t(ids[p]);
    }
    restore_field(sw_, "id");
    restore_field(sw_, "material");
  }
  ~SwarmMethod() override { DMDestroy(&sw_); }
  const char* name() const override { return "dmswarm"; }
  std::size_t size() override { return std::size_t(local_size(sw_)); }
  std::size_t prepare(std::uint64_t step, double f) override {
    const PetscInt n = local_size(sw_);
    const std::int64_t* id = get_field<std::int64_t>(sw_, "id");
    PetscInt* rank = get_field<PetscInt>(sw_, DMSwarmField_rank);
    std::size_t leaving = 0;
    for (PetscInt p = 0; p < n; ++p) {
      const int k = move_of(std::uint64_t(id[p]), step, f, int(nbr_.size()));
      rank[p] = k < 0 ? rank_ : nbr_[k];
      leaving += k >= 0;
    }
    restore_field(sw_, DMSwarmField_rank);
    restore_field(sw_, "id");
    return leaving;
  }
  void migrate() override { CHK(DMSwarmMigrate(sw_, PETSC_TRUE)); }
  Checksum checksum() override {
    Checksum c;
    const PetscInt n = local_size(sw_);
    const std::int64_t* id = get_field<std::int64_t>(sw_, "id");
    for (PetscInt p = 0; p < n; ++p) c.add(std::uint64_t(id[p]));
    restore_field(sw_, "id");
    return c;
  }
  std::size_t bad_particles() override {
    const PetscInt n = local_size(sw_);
    const std::int64_t* id = get_field<std::int64_t>(sw_, "id");
    const PetscInt* mat = get_field<PetscInt>(sw_, "material");
    std::vector<char> ok(std::size_t(n), 1);
    for (PetscInt p = 0; p < n; ++p) ok[p] = mat[p] == material_of(std::uint64_t(id[p]));
    for (const Field& fd : kDoubleFields) {
      const double* a = get_field<double>(sw_, fd.name);
      for (PetscInt p = 0; p < n; ++p)
        for (int c = 0; c < fd.width; ++c)
          ok[p] = ok[p] && a[fd.width * p + c] == value(std::uint64_t(id[p]), fd.offset + c);
      restore_field(sw_, fd.name);
    }
    restore_field(sw_, "material");
    restore_field(sw_, "id");
    return std::size_t(std::count(ok.begin(), ok.end(), 0));
  }

 private:
  std::vector<int> nbr_;
  int rank_ = 0;
  DM sw_ = nullptr;
};

// Firn's Particles<3> kept, DMSwarm used as the transport: copy in, migrate, copy out.
class SwarmCopyMethod : public FirnMethod {
 public:
  SwarmCopyMethod(MPI_Comm comm, const std::vector<int>& nbr, const std::vector<std::uint64_t>& ids, PetscInt buffer)
      : FirnMethod(comm, nbr, ids, true), buffer_(buffer) {
    sw_ = make_swarm(comm, PetscInt(ids.size()), buffer);
  }
  ~SwarmCopyMethod() override { DMDestroy(&sw_); }
  void migrate() override {
    const std::size_t n = P_.size();
    CHK(DMSwarmSetLocalSizes(sw_, PetscInt(n), buffer_));
    for (int f = 0; f < int(kDoubleFields.size()); ++f) {
      double* a = get_field<double>(sw_, kDoubleFields[f].name);
      std::memcpy(a, firn_field(P_, f).data(), sizeof(double) * firn_field(P_, f).size());
      restore_field(sw_, kDoubleFields[f].name);
    }
    std::memcpy(get_field<PetscInt>(sw_, "material"), P_.material.data(), sizeof(std::int32_t) * n);
    restore_field(sw_, "material");
    std::memcpy(get_field<std::int64_t>(sw_, "id"), P_.id.data(), sizeof(std::uint64_t) * n);
    restore_field(sw_, "id");
    std::memcpy(get_field<PetscInt>(sw_, DMSwarmField_rank), dest_.data(), sizeof(int) * n);
    restore_field(sw_, DMSwarmField_rank);

    CHK(DMSwarmMigrate(sw_, PETSC_TRUE));

    const std::size_t m = std::size_t(local_size(sw_));
    P_.resize(m);
    for (int f = 0; f < int(kDoubleFields.size()); ++f) {
      const double* a = get_field<double>(sw_, kDoubleFields[f].name);
      std::memcpy(firn_field(P_, f).data(), a, sizeof(double) * firn_field(P_, f).size());
      restore_field(sw_, kDoubleFields[f].name);
    }
    std::memcpy(P_.material.data(), get_field<PetscInt>(sw_, "material"), sizeof(std::int32_t) * m);
    restore_field(sw_, "material");
    std::memcpy(P_.id.data(), get_field<std::int64_t>(sw_, "id"), sizeof(std::uint64_t) * m);
    restore_field(sw_, "id");
  }

 private:
  PetscInt buffer_;
  DM sw_ = nullptr;
};

// ---- process grid ------------------------------------------------------------------------------
std::vector<int> neighbours(int rank, int size, bool slab, std::array<int, 3>& dims) {
  dims = {0, 0, 0};
  if (slab) {
    dims = {size, 1, 1};
  } else {
    FIRN_MPI(MPI_Dims_create(size, 3, dims.data()));
  }
  const std::array<int, 3> c{rank % dims[0], (rank / dims[0]) % dims[1], rank / (dims[0] * dims[1])};
  std::vector<int> out;
  for (int dz = -1; dz <= 1; ++dz)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = (c[0] + dx + dims[0]) % dims[0], y = (c[1] + dy + dims[1]) % dims[1],
                  z = (c[2] + dz + dims[2]) % dims[2];
        const int r = x + dims[0] * (y + dims[1] * z);
        if (r != rank && std::find(out.begin(), out.end(), r) == out.end()) out.push_back(r);
      }
  std::sort(out.begin(), out.end());
  return out;
}

struct Stats {
  std::vector<double> times;  // per timed migration, max over ranks
  long long peak_extra = 0;   // max over reps and ranks of (peak - before) bytes
  double moved = 0;           // particles sent per rank, average over reps
};

int run() {
  MPI_Comm comm = PETSC_COMM_WORLD;
  int rank = 0, size = 1;
  FIRN_MPI(MPI_Comm_rank(comm, &rank));
  FIRN_MPI(MPI_Comm_size(comm, &size));

  PetscInt n = 200000, repeats = 20, prime = 10, buffer = 4;
  PetscReal fr[16] = {0.001, 0.01, 0.05};
  PetscInt nfr = 16;
  PetscBool set = PETSC_FALSE;
  char decomp[32] = "slab", methods_opt[256] = "firn,dmswarm,dmswarm+copy";
  CHK(PetscOptionsGetInt(nullptr, nullptr, "-n", &n, nullptr));
  CHK(PetscOptionsGetInt(nullptr, nullptr, "-repeats", &repeats, nullptr));
  CHK(PetscOptionsGetInt(nullptr, nullptr, "-prime", &prime, nullptr));
  CHK(PetscOptionsGetInt(nullptr, nullptr, "-swarm_buffer", &buffer, nullptr));
  CHK(PetscOptionsGetRealArray(nullptr, nullptr, "-fractions", fr, &nfr, &set));
  if (!set) nfr = 3;
  CHK(PetscOptionsGetString(nullptr, nullptr, "-decomp", decomp, sizeof decomp, nullptr));
  CHK(PetscOptionsGetString(nullptr, nullptr, "-methods", methods_opt, sizeof methods_opt, nullptr));
  const std::string dec(decomp), mlist = "," + std::string(methods_opt) + ",";
  if (dec != "slab" && dec != "grid") throw std::runtime_error("-decomp must be slab or grid");
  auto wanted = [&](const char* m) { return mlist.find("," + std::string(m) + ",") != std::string::npos; };

  std::array<int, 3> dims;
  const std::vector<int> nbr = neighbours(rank, size, dec == "slab", dims);
  std::vector<std::uint64_t> ids(static_cast<std::size_t>(n));
  for (PetscInt p = 0; p < n; ++p) ids[p] = std::uint64_t(rank) * std::uint64_t(n) + std::uint64_t(p);

  Checksum local0;
  for (std::uint64_t id : ids) local0.add(id);
  const Checksum expected = local0.global(comm);

  // Build the methods one after another, so each one's storage is its own delta.
  std::vector<Method*> methods;
  std::vector<long long> storage;
  auto build = [&](Method* (*make)(MPI_Comm, const std::vector<int>&, const std::vector<std::uint64_t>&, PetscInt)) {
    const long long before = mem::mark();
    methods.push_back(make(comm, nbr, ids, buffer));
    storage.push_back(mem::current.load() - before);
  };
  if (wanted("firn"))
    build([](MPI_Comm c, const std::vector<int>& nb, const std::vector<std::uint64_t>& id, PetscInt) -> Method* {
      return new FirnMethod(c, nb, id, false);
    });
  if (wanted("dmswarm"))
    build([](MPI_Comm c, const std::vector<int>& nb, const std::vector<std::uint64_t>& id, PetscInt b) -> Method* {
      return new SwarmMethod(c, nb, id, b);
    });
  if (wanted("dmswarm+copy"))
    build([](MPI_Comm c, const std::vector<int>& nb, const std::vector<std::uint64_t>& id, PetscInt b) -> Method* {
      return new SwarmCopyMethod(c, nb, id, b);
    });
  const int M = int(methods.size());
  if (M == 0) throw std::runtime_error("no method selected (-methods firn,dmswarm,dmswarm+copy)");
  std::vector<long long> storage_max(M);
  FIRN_MPI(MPI_Allreduce(storage.data(), storage_max.data(), M, MPI_LONG_LONG, MPI_MAX, comm));

  int nn_max = 0, nn = int(nbr.size());
  FIRN_MPI(MPI_Allreduce(&nn, &nn_max, 1, MPI_INT, MPI_MAX, comm));
  if (rank == 0) {
    std::printf("# migration_bench: np=%d decomp=%s (%dx%dx%d, periodic) neighbours/rank=%d N/rank=%lld "
                "repeats=%lld prime=%lld swarm_buffer=%lld bytes/particle(firn)=%zu\n",
                size, decomp, dims[0], dims[1], dims[2], nn_max, (long long)n, (long long)repeats,
                (long long)prime, (long long)buffer,
                sizeof(double) * kDoubles + sizeof(std::int32_t) + sizeof(std::uint64_t));
    std::printf("# %-13s %7s %10s %10s %10s %10s %10s %14s\n", "method", "f", "moved/rank", "median_ms", "q1_ms",
                "q3_ms", "min_ms", "peak_extra_MB");
  }

  std::uint64_t step = 0;
  bool all_ok = true;
  std::vector<std::vector<Stats>> st(static_cast<std::size_t>(nfr), std::vector<Stats>(static_cast<std::size_t>(M)));
  // One step: every method migrates the same moves; `stats` null means untimed.
  auto one_step = [&](double f, std::vector<Stats>* stats) {
    std::vector<Checksum> local(M);
    std::vector<unsigned long long> sent(M);
    for (int j = 0; j < M; ++j) {
      const int m = int((j + step) % M);  // rotate the order so drift and noise hit all alike
      Method& me = *methods[m];
      sent[m] = me.prepare(step, f);
      FIRN_MPI(MPI_Barrier(comm));
      const long long before = mem::mark();
      const double t0 = MPI_Wtime();
      me.migrate();
      const double t = MPI_Wtime() - t0;
      const long long extra = mem::peak.load() - before;
      double tmax = 0;
      long long extra_max = 0;
      FIRN_MPI(MPI_Allreduce(&t, &tmax, 1, MPI_DOUBLE, MPI_MAX, comm));
      FIRN_MPI(MPI_Allreduce(&extra, &extra_max, 1, MPI_LONG_LONG, MPI_MAX, comm));
      local[m] = me.checksum();
      const Checksum g = local[m].global(comm);
      if (!(g == expected)) {
        all_ok = false;
        if (rank == 0)
          std::printf("# FAIL %s step %llu: global count %llu (expected %llu) or id/hash sums differ\n", me.name(),
                      (unsigned long long)step, (unsigned long long)g.count, (unsigned long long)expected.count);
      }
      if (stats) {
        unsigned long long gsent = 0;
        FIRN_MPI(MPI_Allreduce(&sent[m], &gsent, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, comm));
        Stats& s = (*stats)[m];
        s.times.push_back(tmax);
        s.peak_extra = std::max(s.peak_extra, extra_max);
        s.moved += double(gsent) / double(size) / double(repeats);
      }
    }
    // All methods must hold the same particles on every rank (same hash-driven moves).
    int same = 1;
    for (int m = 1; m < M; ++m) same = same && local[m] == local[0] && sent[m] == sent[0];
    int all_same = 0;
    FIRN_MPI(MPI_Allreduce(&same, &all_same, 1, MPI_INT, MPI_MIN, comm));
    if (!all_same) {
      all_ok = false;
      if (rank == 0)
        std::printf("# FAIL step %llu: the methods hold different particles on some rank\n", (unsigned long long)step);
    }
    ++step;
  };
  // Bit-exact check of every field of every particle; returns per-method ok flags.
  std::vector<int> ok(M, 1);
  auto check_fields = [&](const char* when) {
    for (int m = 0; m < M; ++m) {
      unsigned long long bad = methods[m]->bad_particles(), gbad = 0;
      FIRN_MPI(MPI_Allreduce(&bad, &gbad, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, comm));
      if (gbad) {
        all_ok = false;
        ok[m] = 0;
        if (rank == 0) std::printf("# FAIL %s %s: %llu particles with wrong field values\n", methods[m]->name(), when, gbad);
      }
    }
  };

  // Untimed priming steps at the largest fraction: a simulation runs thousands of steps, and the
  // first ones grow the arrays (std::vector doubling, DMSwarm's buffer) once.
  const double fmax = *std::max_element(fr, fr + nfr);
  for (PetscInt p = 0; p < prime; ++p) one_step(double(fmax), nullptr);
  check_fields("after priming");
  // Timed: fractions interleaved inside every repetition, so slow phases of the machine hit all.
  for (PetscInt rep = 0; rep < repeats; ++rep)
    for (PetscInt fi = 0; fi < nfr; ++fi) one_step(double(fr[fi]), &st[fi]);
  check_fields("at the end");

  if (rank == 0)
    for (PetscInt fi = 0; fi < nfr; ++fi)
      for (int m = 0; m < M; ++m) {
        const auto& t = st[fi][m].times;
        const double f = double(fr[fi]);
        const double med = 1e3 * median_of(t), q1 = 1e3 * median_of(t, 0.25), q3 = 1e3 * median_of(t, 0.75),
                     mn = 1e3 * (t.empty() ? 0 : *std::min_element(t.begin(), t.end()));
        std::printf("  %-13s %7.4f %10.0f %10.3f %10.3f %10.3f %10.3f %14.2f\n", methods[m]->name(), f,
                    st[fi][m].moved, med, q1, q3, mn, double(st[fi][m].peak_extra) / 1048576.0);
        std::printf("RESULT,np=%d,decomp=%s,n=%lld,buffer=%lld,method=%s,f=%g,moved=%.0f,median_ms=%.4f,q1_ms=%.4f,"
                    "q3_ms=%.4f,min_ms=%.4f,peak_extra_bytes=%lld,ok=%d\n",
                    size, decomp, (long long)n, (long long)buffer, methods[m]->name(), f, st[fi][m].moved, med, q1,
                    q3, mn, st[fi][m].peak_extra, ok[m]);
      }

  // Resident storage of each method: at construction, and now (after all migrations, so with any
  // capacity the migrations left behind), max over ranks, per particle held.
  // Measured by destroying each method in turn: the count drops by what it held.
  std::vector<long long> now(M), now_max(M);
  std::vector<std::string> names(M);
  for (int m = 0; m < M; ++m) {
    names[m] = methods[m]->name();
    const long long before = mem::current.load();
    delete methods[m];
    methods[m] = nullptr;
    now[m] = before - mem::current.load();
  }
  FIRN_MPI(MPI_Allreduce(now.data(), now_max.data(), M, MPI_LONG_LONG, MPI_MAX, comm));
  if (rank == 0) {
    for (int m = 0; m < M; ++m)
      std::printf("MEMORY,np=%d,method=%s,setup_bytes_per_particle=%.1f,end_bytes_per_particle=%.1f\n", size,
                  names[m].c_str(), double(storage_max[m]) / double(n), double(now_max[m]) / double(n));
    std::printf("# %s\n", all_ok ? "OK: every method delivered every particle exactly, every step"
                                  : "FAILED: see FAIL lines above");
  }
  return all_ok ? 0 : 3;
}

}  // namespace

int main(int argc, char** argv) {
  // Count PETSc's allocations; must precede PetscInitialize.
  if (PetscMallocSet(mem::petsc_malloc, mem::petsc_free, mem::petsc_realloc)) return 1;
  if (PetscInitialize(&argc, &argv, nullptr, nullptr)) return 1;
  int rc = 0;
  try {
    rc = run();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "migration_bench: %s\n", e.what());
    rc = 2;
  }
  PetscFinalize();
  return rc;
}
