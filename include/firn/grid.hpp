// The background grid: a PETSc DMDA over the nodes of the (padded) domain, its ghosted local
// and global vectors, the two halo exchanges, and who owns which node.
//
// Nodes are x_i = origin + i dx with origin = domain.lower - pad dx: `pad` extra nodes on each
// side hold the stencil of particles touching a wall, so the walls can be the user's domain
// faces. Each node carries `dof` doubles: mass, then dim momentum/velocity components, then
// (FLIP only) dim more. Knows nothing of particles.
#pragma once

#include <petscdmda.h>

#include <array>
#include <cstdint>
#include <vector>

#include "firn/comm_counters.hpp"
#include "firn/math.hpp"
#include "firn/scene.hpp"

namespace firn {

/// A box of nodes [start, start + size) per axis, stored x fastest (PETSc's order).
struct NodeBox {
  std::array<PetscInt, 3> start{0, 0, 0}, size{1, 1, 1};
  PetscInt count() const { return size[0] * size[1] * size[2]; }
  PetscInt index(PetscInt i, PetscInt j, PetscInt k) const {
    return ((k - start[2]) * size[1] + (j - start[1])) * size[0] + (i - start[0]);
  }
  bool contains(const std::array<PetscInt, 3>& n) const {
    for (int d = 0; d < 3; ++d)
      if (n[d] < start[d] || n[d] >= start[d] + size[d]) return false;
    return true;
  }
  bool empty() const { return size[0] <= 0 || size[1] <= 0 || size[2] <= 0; }
};

/// The nodes in both boxes (an empty box if none).
NodeBox intersection(const NodeBox& a, const NodeBox& b);
/// The nodes of `outer` outside `inner`, as at most 6 disjoint boxes (slabs peeled off axis by
/// axis). `inner` may reach beyond `outer` or be empty.
std::vector<NodeBox> difference(const NodeBox& outer, const NodeBox& inner);

/// f(first, n) for every x-row of `box` (nodes first .. first + n - 1 of the array laid out as
/// `layout`, which contains `box`): the rows are contiguous, so f can be a plain loop.
template <class F>
void for_each_row(const NodeBox& layout, const NodeBox& box, F&& f) {
  if (box.empty()) return;
  for (PetscInt k = box.start[2]; k < box.start[2] + box.size[2]; ++k)
    for (PetscInt j = box.start[1]; j < box.start[1] + box.size[1]; ++j)
      f(layout.index(box.start[0], j, k), box.size[0]);
}

/// The ghost layer (and padding) a spline needs, in nodes: its ghost_width (math.hpp), so that
/// the stencil of every particle a rank owns (owner node = base + 1) lies in its ghosted box:
/// 1 for the quadratic B-spline (stencil base .. base + 2), 2 for the cubic (base .. base + 3).
inline int ghost_width(Spline s) {
  return s == Spline::cubic ? CubicBSpline::ghost_width : QuadraticBSpline::ghost_width;
}

/// f(QuadraticBSpline{}) or f(CubicBSpline{}): the kernels are templates on the spline, and
/// this is the one place that turns the scene's choice into the type.
template <class F>
decltype(auto) with_spline(Spline s, F&& f) {
  if (s == Spline::cubic) return f(CubicBSpline{});
  return f(QuadraticBSpline{});
}

template <int dim>
class Grid {
 public:
  /// Per axis, the number of nodes of each process-grid slab (PETSc's lx, ly, lz).
  using Ranges = std::array<std::vector<PetscInt>, 3>;

  /// Collective. The ghost width and the padding come from the spline (ghost_width()); `dof` is
  /// 1 + dim (or 1 + 2 dim for FLIP). `ranges`: the split of the nodes among the ranks (empty:
  /// PETSc's, with -da_processors_*).
  Grid(MPI_Comm comm, const DomainSpec& domain, Spline spline, int dof, const Ranges& ranges = {});
  ~Grid();
  Grid(const Grid&) = delete;
  Grid& operator=(const Grid&) = delete;

  // Geometry.
  double dx() const { return dx_; }
  double inv_dx() const { return inv_dx_; }
  const Vec<dim>& origin() const { return origin_; }
  int pad() const { return pad_; }
  /// The transfers' B-spline: every P2G/G2P on this grid uses it (with_spline()).
  Spline spline() const { return spline_; }
  int dof() const { return dof_; }
  const std::array<PetscInt, 3>& nodes() const { return nodes_; }  // global, per axis
  Vec<dim> node_position(const std::array<PetscInt, 3>& n) const;

  const NodeBox& owned() const { return owned_; }
  /// The split in use: slabs per axis and their node counts.
  const std::array<PetscInt, 3>& procs() const { return procs_; }
  const Ranges& ranges() const { return ranges_; }
  const NodeBox& ghosted() const { return ghosted_; }

  // The step's two halo exchanges, and the arrays in between.
  /// Zero the ghosted local vector and expose it for P2G (accumulate with +=). Every node may be
  /// written until the next begin_p2g(), which zeroes them all (written() is ghosted()).
  double* begin_p2g();
  /// The same for a P2G that writes only the nodes of `reach` (reach_of() its particles), when
  /// until the next begin_p2g only exchange_sums() and updates of written()'s nodes follow (the
  /// explicit step). The next begin_p2g then zeroes written() only: a body in part of the domain
  /// costs the zeroing, the update and the boundaries of its own nodes, not of the whole grid
  /// (measured: bench/README.md). owned_array() and a gather() with an exchange widen written()
  /// back to every node.
  double* begin_p2g(const NodeBox& reach);
  /// Disjoint boxes holding every node that may be non-zero since the last begin_p2g: `reach`
  /// within the interior (the owned nodes no exchange writes: owned() without the ghost-width
  /// layer along each face that has a neighbouring rank; on one rank ghosted() itself), and the
  /// exchange's shell (every node of ghosted() outside the interior).
  const std::vector<NodeBox>& written() const { return written_; }
  /// The nodes of the stencils of n particles at x (dim coordinates each): the box of their
  /// owner nodes widened by the spline's ghost width, clipped to ghosted(). Empty if n = 0.
  NodeBox reach_of(const double* x, std::size_t n) const;
  /// Sum ghost contributions into their owners (DMLocalToGlobal, ADD_VALUES); returns the
  /// owned array (dof per owned node) for the grid update and boundary conditions.
  double* scatter_add();
  /// The owned array (dof per owned node) without a halo exchange, to set the node values a
  /// gather() then spreads (the implicit update's trial velocities). Valid until gather().
  double* owned_array();
  /// The explicit step's exchange, both directions at once, in place on the ghosted local array:
  /// every ghost node's P2G sums are added into its owner, and the owner's full sums copied back
  /// (a PetscSF over the ghost nodes only, so no owned node is copied: DMLocalToGlobal and
  /// DMGlobalToLocal copy every one of them, 1.2 ms a step on the 64^3 bench cube). Returns the
  /// array: every node of ghosted() then holds its whole sums. The grid update and boundary
  /// conditions run on all of them (the same arithmetic on every copy of a node), and gather()
  /// returns the array as it is.
  double* exchange_sums();
  /// Fill ghosts from owners (DMGlobalToLocal, INSERT_VALUES); returns the ghosted local array
  /// for G2P (read only). After exchange_sums(): the ghosted array, no exchange.
  const double* gather();
  /// Release the local array after G2P.
  void end_g2p();

  /// What this rank sends in one scatter_add() and in one gather(), read from the PetscSF of
  /// the DMDA's global-to-local scatter when the grid is built (halo_traffic() in grid.cpp).
  const Traffic& p2g_traffic() const { return p2g_traffic_; }
  const Traffic& g2p_traffic() const { return g2p_traffic_; }
  /// From now on every scatter_add() adds p2g_traffic() to counters->halo_p2g and every gather()
  /// adds g2p_traffic() to counters->halo_g2p (null: count nothing). The counters outlive the
  /// grid: a new split builds a new grid that counts into the same ones.
  void count_into(CommCounters* counters) { counters_ = counters; }

  /// Grid coordinate of x on axis d. P2G/G2P and ownership must use this same expression, so
  /// that a particle on a cell boundary gets the same base node everywhere.
  double grid_coordinate(const double* x, int d) const { return (x[d] - origin_[d]) * inv_dx_; }
  /// The node a particle at x belongs to (kernel's base + 1 on every axis).
  template <class Kernel>
  std::array<PetscInt, 3> owner_node(const double* x) const {
    std::array<PetscInt, 3> n{0, 0, 0};
    for (int d = 0; d < dim; ++d) n[d] = Kernel::base(grid_coordinate(x, d)) + 1;
    return n;
  }
  /// The same with the grid's spline (outside the kernels, which know it at compile time).
  std::array<PetscInt, 3> owner_node(const double* x) const {
    return with_spline(spline_, [&](auto kernel) { return owner_node<decltype(kernel)>(x); });
  }
  /// Rank owning node n, or -1 if n is outside the grid.
  int owner_rank(const std::array<PetscInt, 3>& n) const;
  /// Process-grid coordinates of a rank, and this rank's.
  std::array<int, 3> rank_coords(int rank) const;
  /// Distinct neighbouring ranks (the 3^dim - 1 process-grid neighbours), without this rank.
  const std::vector<int>& neighbours() const { return neighbours_; }

  /// Different for every Grid built in this process (from 1). A new split builds a new grid,
  /// which may take the old one's address and its DM's: whatever keeps state derived from a
  /// grid (the implicit integrator's DMDAs) compares this to know it is still the same.
  std::uint64_t serial() const { return serial_; }

  DM dm() const { return da_; }
  /// The global vector with the last step's owned node values, for the grid frames: after an
  /// explicit step they are in the ghosted local vector only (exchange_sums()), and are copied
  /// into the global one here (DMLocalToGlobal with INSERT_VALUES: the owned nodes only).
  /// Collective; no array may be checked out.
  ::Vec owned_vector();
  MPI_Comm comm() const { return comm_; }
  int rank() const { return rank_; }

 private:
  void build_ghost_sf();
  void zero_written(double* local);

  MPI_Comm comm_;
  int rank_ = 0;
  DM da_ = nullptr;
  ::Vec local_ = nullptr, global_ = nullptr;  // PETSc vectors (firn::Vec is Eigen)
  bool one_vector_ = false;  // one rank: local_ is global_ (no ghosts), the exchanges copy nothing
  double* local_array_ = nullptr;
  double* global_array_ = nullptr;
  bool local_complete_ = false;  // exchange_sums() ran since begin_p2g(): no gather() exchange
  std::vector<NodeBox> written_;  // see written(); ghosted_ alone until a begin_p2g(reach)
  std::vector<NodeBox> shell_;    // difference(ghosted_, interior_)
  PetscSF ghost_sf_ = nullptr;   // leaves: this rank's ghost nodes; roots: their owners' local nodes
  MPI_Datatype node_type_ = MPI_DATATYPE_NULL;  // one node: dof doubles
  double dx_, inv_dx_;
  Vec<dim> origin_;
  Spline spline_;
  int pad_, dof_;
  std::array<PetscInt, 3> nodes_{1, 1, 1};
  std::array<PetscInt, 3> procs_{1, 1, 1};
  NodeBox owned_, ghosted_, interior_;  // interior_: see written()
  Ranges ranges_;
  std::array<std::vector<int>, 3> node_to_proc_;  // per axis: node index -> process coordinate
  std::vector<int> neighbours_;
  Traffic p2g_traffic_, g2p_traffic_;  // per exchange
  std::uint64_t serial_;
  CommCounters* counters_ = nullptr;
};

/// Split `weight.size()` nodes into `parts` consecutive slabs of nearly equal total weight, each
/// at least `min_size` nodes (PETSc's stencil needs a few); returns the slab sizes. With no
/// weight at all, equal numbers of nodes.
std::vector<PetscInt> balanced_split(const std::vector<double>& weight, int parts, PetscInt min_size);

}  // namespace firn
