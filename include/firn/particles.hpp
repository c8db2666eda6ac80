// Particle storage: structure of arrays, one std::vector per field.
// Knows nothing of the materials' formulas; the transfer kernels read and write the arrays.
#pragma once

#include <mpi.h>

#include <cstdint>
#include <utility>
#include <vector>

#include "firn/comm_counters.hpp"
#include "firn/materials/model.hpp"
#include "firn/math.hpp"

namespace firn {

template <int dim>
struct Particles {
  static constexpr int nmat = dim * dim;

  // Fields, flat: particle p's position is x[dim*p .. dim*p+dim), its F is F[nmat*p ..],
  // column-major like Eigen's default, so Eigen::Map<Mat<dim>> reads it directly.
  std::vector<double> x, v, C, F;
  std::vector<double> mass;     // kg
  std::vector<double> volume0;  // m^3, initial volume (mass / density)
  // The material models' per-particle state (J_P of snow, q and v_c of sand, ...):
  // state_width doubles per particle, the most any material of the scene needs (0 for a purely
  // elastic scene: no memory). Each model reads its own slots (materials/model.hpp).
  std::vector<double> state;
  int state_width = 0;
  std::vector<std::int32_t> material;
  std::vector<std::uint64_t> id;

  std::size_t size() const { return id.size(); }

  /// f(name, field, values per particle) for every field: one list, so no operation (resize,
  /// move, a checkpoint's datasets) forgets one.
  template <class Self, class Fn>
  static void each_field(Self& self, Fn&& f) {
    f("x", self.x, dim);
    f("v", self.v, dim);
    f("C", self.C, nmat);
    f("F", self.F, nmat);
    f("mass", self.mass, 1);
    f("volume0", self.volume0, 1);
    f("state", self.state, self.state_width);
    f("material", self.material, 1);
    f("id", self.id, 1);
  }
  template <class Fn>
  void for_each_field(Fn&& f) { each_field(*this, std::forward<Fn>(f)); }
  template <class Fn>
  void for_each_field(Fn&& f) const { each_field(*this, std::forward<Fn>(f)); }

  void reserve(std::size_t n);
  /// Capacity for `more` particles beyond size(), grown by at least an eighth when it runs out.
  void make_room(std::size_t more);
  void resize(std::size_t n);
  void clear() { resize(0); }

  /// Append a particle at rest-state (F = I, C = 0) with its model state `state0`
  /// (state_width values).
  void add(const Vec<dim>& position, const Vec<dim>& velocity, double m, double vol0, int mat,
           std::uint64_t pid, const double* state0);

  /// Remove particles whose flag is set, keeping the order of the others.
  void remove_if(const std::vector<char>& flag);

  /// Reorder in place: new particle q is old particle perm[q] (a permutation of 0..n-1).
  void permute(const std::vector<std::uint32_t>& perm);
  /// Overwrite particle `to` with particle `from`.
  void copy(std::size_t from, std::size_t to);

  // Packing for migration / IO: a particle is packed_doubles() doubles (ints stored bitwise).
  int packed_doubles() const { return 2 * dim + 2 * nmat + 2 + state_width + 2; }
  void pack(std::size_t p, double* out) const;
  void unpack_append(const double* in);
  void store(std::size_t p, const double* in);  // overwrite particle p with a packed one

  Vec<dim> position(std::size_t p) const { return Eigen::Map<const Vec<dim>>(&x[dim * p]); }
  Vec<dim> velocity(std::size_t p) const { return Eigen::Map<const Vec<dim>>(&v[dim * p]); }
  Mat<dim> deformation(std::size_t p) const {
    return Eigen::Map<const Mat<dim>>(&F[nmat * p]);
  }
  StateIn model_state(std::size_t p) const { return {state.data() + state_width * p, state_width}; }
  StateOut model_state(std::size_t p) { return {state.data() + state_width * p, state_width}; }
};

/// Moves particles to the ranks that own them, one message per neighbouring rank (MPI
/// neighbourhood collectives over a distributed-graph communicator), so the cost grows with the
/// particles that move, not with the number of ranks.
template <int dim>
class Migrator {
 public:
  /// Collective. `neighbours`: the distinct ranks particles may move to in one step (symmetric).
  /// `traffic` (may be null): every migrate() adds what it sent there.
  Migrator(MPI_Comm comm, const std::vector<int>& neighbours, MigrationTraffic* traffic = nullptr);
  ~Migrator();
  Migrator(const Migrator&) = delete;
  Migrator& operator=(const Migrator&) = delete;

  /// True if every destination is this rank or a neighbour (check before migrate(), collectively).
  bool reachable(int rank) const { return rank == rank_ || (rank >= 0 && slot_[rank] >= 0); }

  /// A particle that leaves: its local index and the rank it goes to.
  struct Leaver {
    std::size_t index;
    int rank;
  };
  /// Collective over the neighbourhood: send the leavers (ascending, distinct indices; every
  /// rank reachable() and not this one) away and append the arrivals. Returns the number sent.
  /// Costs O(leavers + arrivals), whatever the number of particles that stay.
  std::size_t migrate(Particles<dim>& particles, const std::vector<Leaver>& leavers);

 private:
  MPI_Comm graph_ = MPI_COMM_NULL;
  int rank_ = 0;
  std::vector<int> neighbours_;
  std::vector<int> slot_;  // rank -> index in neighbours_, or -1
  std::vector<double> send_, recv_;
  MigrationTraffic* traffic_ = nullptr;
};

}  // namespace firn
