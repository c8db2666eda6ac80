#include "firn/grid.hpp"

#include <petscsf.h>

#include <algorithm>
#include <cstdint>

#include "firn/check_petsc.hpp"

namespace firn {

namespace {
/// What this rank sends in each halo exchange, read from the PetscSF behind the DMDA's
/// global-to-local scatter: both exchanges run on it, DMGlobalToLocal as its broadcast (roots,
/// the owned values, to the leaves that ghost them) and DMLocalToGlobal with ADD_VALUES as its
/// reduction (leaves to their roots). So these are PETSc's own message sizes, not a model of
/// them. PetscSFGetRootRanks lists the ranks this rank's leaves reference (the reduction's
/// destinations), PetscSFGetLeafRanks the ranks whose leaves reference this rank's roots (the
/// broadcast's); this rank itself may be in either list (a local copy, not counted).
/// exchange_sums() runs on its own graph (the ghost leaves only), which sends exactly these
/// messages (comm_test's ExchangeSums checks PETSc's log), so it adds both figures.
void halo_traffic(DM da, ::Vec local, int rank, Traffic& p2g, Traffic& g2p) {
  VecScatter gtol = nullptr;
  FIRN_PETSC(DMDAGetScatter(da, &gtol, nullptr));
  FIRN_PETSC(PetscSFSetUp(gtol));  // the rank lists exist once it is set up (at most once, as its first use would)
  PetscInt roots = 0, leaves = 0, local_size = 0;
  FIRN_PETSC(PetscSFGetGraph(gtol, &roots, &leaves, nullptr, nullptr));
  FIRN_PETSC(VecGetLocalSize(local, &local_size));
  // The scatter moves whole nodes (blocks of dof values) when it can: every entry of the local
  // vector is a leaf, so the graph's unit is local_size / leaves values.
  const std::uint64_t unit = leaves > 0 ? std::uint64_t(local_size / leaves) * sizeof(PetscScalar) : 0;
  auto count = [&](PetscInt n, const PetscMPIInt* ranks, const PetscInt* offset, Traffic& t) {
    for (PetscInt k = 0; k < n; ++k)
      if (ranks[k] != rank && offset[k + 1] > offset[k]) {
        t.bytes += std::uint64_t(offset[k + 1] - offset[k]) * unit;
        ++t.messages;
      }
  };
  PetscInt n = 0;
  const PetscMPIInt* ranks = nullptr;
  const PetscInt* offset = nullptr;
  FIRN_PETSC(PetscSFGetRootRanks(gtol, &n, &ranks, &offset, nullptr, nullptr));
  count(n, ranks, offset, p2g);
  FIRN_PETSC(PetscSFGetLeafRanks(gtol, &n, &ranks, &offset, nullptr));
  count(n, ranks, offset, g2p);
}
}  // namespace

template <int dim>
Grid<dim>::Grid(MPI_Comm comm, const DomainSpec& domain, Spline spline, int dof, const Ranges& ranges)
    : comm_(comm), dx_(domain.cell_size), inv_dx_(1.0 / domain.cell_size), spline_(spline),
      pad_(firn::ghost_width(spline)), dof_(dof) {
  static std::uint64_t grids_built = 0;
  serial_ = ++grids_built;
  const int ghost_width = pad_;
  FIRN_MPI(MPI_Comm_rank(comm, &rank_));
  for (int d = 0; d < dim; ++d) {
    origin_[d] = domain.lower[d] - pad_ * dx_;
    nodes_[d] = domain.cells[d] + 1 + 2 * pad_;
  }
  const DMBoundaryType none = DM_BOUNDARY_NONE;
  // Given ranges fix the process grid too; otherwise PETSc decides (or -da_processors_*).
  const bool given = !ranges[0].empty();
  PetscInt slabs[3];
  const PetscInt* l[3];
  for (int d = 0; d < 3; ++d) {
    slabs[d] = given && d < dim ? PetscInt(ranges[d].size()) : PETSC_DECIDE;
    l[d] = given && d < dim ? ranges[d].data() : nullptr;
  }
  if constexpr (dim == 2) {
    FIRN_PETSC(DMDACreate2d(comm, none, none, DMDA_STENCIL_BOX, nodes_[0], nodes_[1], slabs[0], slabs[1], dof,
                            ghost_width, l[0], l[1], &da_));
  } else {
    FIRN_PETSC(DMDACreate3d(comm, none, none, none, DMDA_STENCIL_BOX, nodes_[0], nodes_[1], nodes_[2],
                            slabs[0], slabs[1], slabs[2], dof, ghost_width, l[0], l[1], l[2], &da_));
  }
  FIRN_PETSC(DMSetFromOptions(da_));
  FIRN_PETSC(DMSetUp(da_));
  FIRN_PETSC(DMCreateGlobalVector(da_, &global_));
  // On one rank there are no ghost nodes (no periodic axes): the local vector would be a copy
  // of the global one, with the same layout. Share it: a third less grid memory (32 bytes per
  // node in 3-D) and no copies for the two halo exchanges.
  int size = 1;
  FIRN_MPI(MPI_Comm_size(comm, &size));
  one_vector_ = size == 1;
  if (one_vector_) {
    local_ = global_;
    FIRN_PETSC(PetscObjectReference(reinterpret_cast<PetscObject>(global_)));
  } else {
    FIRN_PETSC(DMCreateLocalVector(da_, &local_));
  }
  // On one rank both exchanges copy nothing, and what they send stays 0.
  if (!one_vector_) halo_traffic(da_, local_, rank_, p2g_traffic_, g2p_traffic_);

  PetscInt s[3], m[3], gs[3], gm[3], P[3];
  FIRN_PETSC(DMDAGetCorners(da_, &s[0], &s[1], &s[2], &m[0], &m[1], &m[2]));
  FIRN_PETSC(DMDAGetGhostCorners(da_, &gs[0], &gs[1], &gs[2], &gm[0], &gm[1], &gm[2]));
  FIRN_PETSC(DMDAGetInfo(da_, nullptr, nullptr, nullptr, nullptr, &P[0], &P[1], &P[2], nullptr, nullptr,
                         nullptr, nullptr, nullptr, nullptr));
  for (int d = 0; d < 3; ++d) {
    owned_.start[d] = s[d];
    owned_.size[d] = m[d];
    ghosted_.start[d] = gs[d];
    ghosted_.size[d] = gm[d];
    procs_[d] = d < dim ? P[d] : 1;
  }

  // Per axis, which process coordinate owns each node: O(1) owner lookup for any particle.
  const PetscInt* range[3] = {nullptr, nullptr, nullptr};
  FIRN_PETSC(DMDAGetOwnershipRanges(da_, &range[0], &range[1], dim == 3 ? &range[2] : nullptr));
  for (int d = 0; d < dim; ++d) {
    node_to_proc_[d].resize(nodes_[d]);
    ranges_[d].assign(range[d], range[d] + procs_[d]);
    PetscInt n = 0;
    for (int p = 0; p < procs_[d]; ++p)
      for (PetscInt k = 0; k < range[d][p]; ++k) node_to_proc_[d][n++] = p;
  }
  for (int d = dim; d < 3; ++d) node_to_proc_[d].assign(1, 0);

  // Process-grid neighbours (PETSc numbers ranks x fastest).
  const std::array<int, 3> me = rank_coords(rank_);
  for (int dk = -1; dk <= 1; ++dk)
    for (int dj = -1; dj <= 1; ++dj)
      for (int di = -1; di <= 1; ++di) {
        const std::array<int, 3> c{me[0] + di, me[1] + dj, me[2] + dk};
        bool inside = true;
        for (int d = 0; d < 3; ++d) inside = inside && c[d] >= 0 && c[d] < procs_[d];
        if (!inside) continue;
        const int r = c[0] + procs_[0] * (c[1] + procs_[1] * c[2]);
        if (r != rank_ && std::find(neighbours_.begin(), neighbours_.end(), r) == neighbours_.end())
          neighbours_.push_back(r);
      }
  std::sort(neighbours_.begin(), neighbours_.end());
  if (!one_vector_) build_ghost_sf();

  // The exchange writes the ghost nodes, and the owned nodes that are a neighbour's ghosts: the
  // layer as wide as the ghost layer along each face that has one.
  interior_ = owned_;
  for (int d = 0; d < 3; ++d) {
    const PetscInt below = owned_.start[d] - ghosted_.start[d];
    const PetscInt above = (ghosted_.start[d] + ghosted_.size[d]) - (owned_.start[d] + owned_.size[d]);
    interior_.start[d] += below;
    interior_.size[d] = std::max<PetscInt>(0, owned_.size[d] - below - above);
  }
  shell_ = difference(ghosted_, interior_);
  written_.assign(1, ghosted_);
}

NodeBox intersection(const NodeBox& a, const NodeBox& b) {
  NodeBox c;
  for (int d = 0; d < 3; ++d) {
    const PetscInt lo = std::max(a.start[d], b.start[d]);
    const PetscInt hi = std::min(a.start[d] + a.size[d], b.start[d] + b.size[d]);
    c.start[d] = lo;
    c.size[d] = std::max<PetscInt>(0, hi - lo);
  }
  return c;
}

std::vector<NodeBox> difference(const NodeBox& outer, const NodeBox& inner) {
  const NodeBox cut = intersection(outer, inner);
  if (cut.empty()) return outer.empty() ? std::vector<NodeBox>{} : std::vector<NodeBox>{outer};
  std::vector<NodeBox> pieces;
  NodeBox rest = outer;  // shrinks to `cut` one axis at a time
  for (int d = 0; d < 3; ++d) {
    NodeBox below = rest, above = rest;
    below.size[d] = cut.start[d] - rest.start[d];
    above.start[d] = cut.start[d] + cut.size[d];
    above.size[d] = rest.start[d] + rest.size[d] - above.start[d];
    if (!below.empty()) pieces.push_back(below);
    if (!above.empty()) pieces.push_back(above);
    rest.start[d] = cut.start[d];
    rest.size[d] = cut.size[d];
  }
  return pieces;
}

template <int dim>
NodeBox Grid<dim>::reach_of(const double* x, std::size_t n) const {
  NodeBox reach;
  if (n == 0) {
    reach.size = {0, 0, 0};
    return reach;
  }
  // Per coordinate, the smallest and largest value, `lanes` points at a time: accumulator l
  // always sees coordinate l % dim, and the fixed-length inner loop vectorises (written as
  // selections of values: GCC 12 keeps std::min/max's reference form scalar, with a branch,
  // which cost as much as the zeroing this saves).
  constexpr int lanes = 8 * dim;
  std::array<double, lanes> lo, hi;
  for (int l = 0; l < lanes; ++l) lo[l] = hi[l] = x[l % dim];
  const std::size_t values = n * dim;
  std::size_t i = 0;
  for (; i + lanes <= values; i += lanes)
    for (int l = 0; l < lanes; ++l) {
      const double v = x[i + l];
      lo[l] = v < lo[l] ? v : lo[l];
      hi[l] = v > hi[l] ? v : hi[l];
    }
  for (int l = 0; i < values; ++i, ++l) {  // i is a multiple of dim here, so value i + l is coordinate l % dim
    lo[l % dim] = std::min(lo[l % dim], x[i]);
    hi[l % dim] = std::max(hi[l % dim], x[i]);
  }
  double low[3] = {0, 0, 0}, high[3] = {0, 0, 0};
  for (int d = 0; d < dim; ++d) low[d] = lo[d], high[d] = hi[d];
  for (int l = dim; l < lanes; ++l) {
    low[l % dim] = std::min(low[l % dim], lo[l]);
    high[l % dim] = std::max(high[l % dim], hi[l]);
  }
  // The owner node is monotone in each coordinate, and a stencil lies within the ghost width
  // of its owner node (grid.hpp, ghost_width).
  const std::array<PetscInt, 3> first = owner_node(low), last = owner_node(high);
  const PetscInt w = firn::ghost_width(spline_);
  for (int d = 0; d < dim; ++d) {
    reach.start[d] = first[d] - w;
    reach.size[d] = last[d] - first[d] + 1 + 2 * w;
  }
  return intersection(reach, ghosted_);
}

template <int dim>
void Grid<dim>::zero_written(double* local) {
  for (const NodeBox& box : written_)
    for_each_row(ghosted_, box, [&](PetscInt first, PetscInt count) {
      std::fill_n(local + std::ptrdiff_t(first) * dof_, std::ptrdiff_t(count) * dof_, 0.0);
    });
}

/// exchange_sums()'s graph: one leaf per ghost node (a node of ghosted() that another rank owns),
/// rooted at that node's place in its owner's ghosted local array. Every rank's ghosted box is
/// its owned slab widened by pad() nodes and clipped to the grid, as the DMDA's (stencil width
/// pad, no periodic axes), so the place is computed here without asking the owner.
template <int dim>
void Grid<dim>::build_ghost_sf() {
  std::array<std::vector<PetscInt>, 3> first;  // per axis: the first node of each process slab
  for (int d = 0; d < 3; ++d) {
    first[d].assign(1, 0);
    if (d < dim)
      for (int p = 0; p < procs_[d]; ++p) first[d].push_back(first[d].back() + ranges_[d][p]);
    else
      first[d].push_back(1);
  }
  auto ghosted_box_of = [&](const std::array<int, 3>& c) {
    NodeBox b;
    for (int d = 0; d < dim; ++d) {
      const PetscInt lo = std::max<PetscInt>(0, first[d][c[d]] - pad_);
      const PetscInt hi = std::min<PetscInt>(nodes_[d], first[d][c[d] + 1] + pad_);
      b.start[d] = lo, b.size[d] = hi - lo;
    }
    return b;
  };
  std::vector<PetscInt> leaves;
  std::vector<PetscSFNode> roots;
  const NodeBox& g = ghosted_;
  for (PetscInt k = g.start[2]; k < g.start[2] + g.size[2]; ++k)
    for (PetscInt j = g.start[1]; j < g.start[1] + g.size[1]; ++j)
      for (PetscInt i = g.start[0]; i < g.start[0] + g.size[0]; ++i) {
        const std::array<PetscInt, 3> n{i, j, k};
        if (owned_.contains(n)) continue;
        const std::array<int, 3> c{node_to_proc_[0][i], node_to_proc_[1][j], node_to_proc_[2][k]};
        leaves.push_back(g.index(i, j, k));
        roots.push_back({c[0] + procs_[0] * (c[1] + procs_[1] * c[2]), ghosted_box_of(c).index(i, j, k)});
      }
  FIRN_MPI(MPI_Type_contiguous(dof_, MPIU_SCALAR, &node_type_));
  FIRN_MPI(MPI_Type_commit(&node_type_));
  FIRN_PETSC(PetscSFCreate(comm_, &ghost_sf_));
  FIRN_PETSC(PetscSFSetGraph(ghost_sf_, ghosted_.count(), PetscInt(leaves.size()), leaves.data(), PETSC_COPY_VALUES,
                             roots.data(), PETSC_COPY_VALUES));
  FIRN_PETSC(PetscSFSetUp(ghost_sf_));
}

template <int dim>
Grid<dim>::~Grid() {
  // Destructors must not throw: errors here are reported by PETSc itself.
  if (local_array_) VecRestoreArray(local_, &local_array_);
  if (global_array_) VecRestoreArray(global_, &global_array_);
  VecDestroy(&local_);
  VecDestroy(&global_);
  PetscSFDestroy(&ghost_sf_);
  if (node_type_ != MPI_DATATYPE_NULL) MPI_Type_free(&node_type_);
  DMDestroy(&da_);
}

template <int dim>
Vec<dim> Grid<dim>::node_position(const std::array<PetscInt, 3>& n) const {
  Vec<dim> x;
  for (int d = 0; d < dim; ++d) x[d] = origin_[d] + n[d] * dx_;
  return x;
}

template <int dim>
int Grid<dim>::owner_rank(const std::array<PetscInt, 3>& n) const {
  std::array<int, 3> c{0, 0, 0};
  for (int d = 0; d < dim; ++d) {
    if (n[d] < 0 || n[d] >= nodes_[d]) return -1;
    c[d] = node_to_proc_[d][n[d]];
  }
  return c[0] + procs_[0] * (c[1] + procs_[1] * c[2]);
}

template <int dim>
std::array<int, 3> Grid<dim>::rank_coords(int rank) const {
  return {rank % procs_[0], (rank / procs_[0]) % procs_[1], rank / (procs_[0] * procs_[1])};
}

template <int dim>
double* Grid<dim>::begin_p2g() {
  if (one_vector_ && global_array_) {  // the owned array of the last step is this array
    FIRN_PETSC(VecRestoreArray(global_, &global_array_));
    global_array_ = nullptr;
  }
  const bool everything = written_.size() == 1 && written_[0].count() == ghosted_.count();
  if (everything) FIRN_PETSC(VecZeroEntries(local_));
  FIRN_PETSC(VecGetArray(local_, &local_array_));
  if (!everything) zero_written(local_array_);
  written_.assign(1, ghosted_);
  local_complete_ = false;
  return local_array_;
}

template <int dim>
double* Grid<dim>::begin_p2g(const NodeBox& reach) {
  double* local = begin_p2g();
  written_ = shell_;
  const NodeBox own = intersection(reach, interior_);
  if (!own.empty()) written_.push_back(own);
  return local;
}

template <int dim>
double* Grid<dim>::exchange_sums() {
  local_complete_ = true;
  if (one_vector_) return local_array_;  // no ghosts: the sums are complete
  // Leaves and roots are different nodes of the same array (a ghost node is never owned here).
  FIRN_PETSC(PetscSFReduceBegin(ghost_sf_, node_type_, local_array_, local_array_, MPI_SUM));
  FIRN_PETSC(PetscSFReduceEnd(ghost_sf_, node_type_, local_array_, local_array_, MPI_SUM));
  FIRN_PETSC(PetscSFBcastBegin(ghost_sf_, node_type_, local_array_, local_array_, MPI_REPLACE));
  FIRN_PETSC(PetscSFBcastEnd(ghost_sf_, node_type_, local_array_, local_array_, MPI_REPLACE));
  if (counters_) counters_->halo_p2g += p2g_traffic_, counters_->halo_g2p += g2p_traffic_;
  return local_array_;
}

template <int dim>
double* Grid<dim>::scatter_add() {
  if (one_vector_) {  // the P2G sums are the owned values already
    std::swap(global_array_, local_array_);
    return global_array_;
  }
  FIRN_PETSC(VecRestoreArray(local_, &local_array_));
  local_array_ = nullptr;
  FIRN_PETSC(VecZeroEntries(global_));
  FIRN_PETSC(DMLocalToGlobalBegin(da_, local_, ADD_VALUES, global_));
  FIRN_PETSC(DMLocalToGlobalEnd(da_, local_, ADD_VALUES, global_));
  if (counters_) counters_->halo_p2g += p2g_traffic_;
  FIRN_PETSC(VecGetArray(global_, &global_array_));
  return global_array_;
}

template <int dim>
double* Grid<dim>::owned_array() {
  written_.assign(1, ghosted_);  // the caller may set any node
  if (one_vector_ && local_array_) std::swap(global_array_, local_array_);  // one Vec, one array
  if (!global_array_) FIRN_PETSC(VecGetArray(global_, &global_array_));
  return global_array_;
}

template <int dim>
const double* Grid<dim>::gather() {
  if (local_complete_) return local_array_;  // exchange_sums() filled every node
  if (one_vector_) {
    if (global_array_) std::swap(global_array_, local_array_);
    if (!local_array_) FIRN_PETSC(VecGetArray(local_, &local_array_));
    return local_array_;
  }
  if (global_array_) FIRN_PETSC(VecRestoreArray(global_, &global_array_));
  global_array_ = nullptr;
  written_.assign(1, ghosted_);  // the exchange fills every ghost node
  FIRN_PETSC(DMGlobalToLocalBegin(da_, global_, INSERT_VALUES, local_));
  FIRN_PETSC(DMGlobalToLocalEnd(da_, global_, INSERT_VALUES, local_));
  if (counters_) counters_->halo_g2p += g2p_traffic_;
  FIRN_PETSC(VecGetArray(local_, &local_array_));
  return local_array_;
}

template <int dim>
::Vec Grid<dim>::owned_vector() {
  if (local_complete_ && !one_vector_) {
    FIRN_PETSC(DMLocalToGlobalBegin(da_, local_, INSERT_VALUES, global_));
    FIRN_PETSC(DMLocalToGlobalEnd(da_, local_, INSERT_VALUES, global_));
  }
  return global_;
}

template <int dim>
void Grid<dim>::end_g2p() {
  FIRN_PETSC(VecRestoreArray(local_, &local_array_));
  local_array_ = nullptr;
}

std::vector<PetscInt> balanced_split(const std::vector<double>& weight, int parts, PetscInt min_size) {
  const PetscInt n = PetscInt(weight.size());
  if (parts < 1 || n < parts * min_size) return {};
  std::vector<double> below(n + 1, 0.0);  // below[i]: weight of nodes [0, i)
  for (PetscInt i = 0; i < n; ++i) below[i + 1] = below[i] + weight[i];
  const double total = below[n];
  std::vector<PetscInt> sizes(parts);
  PetscInt start = 0;
  for (int k = 0; k < parts - 1; ++k) {
    // Slab k ends where the weight below first reaches (k + 1)/parts of the total (by node count
    // without weight), leaving min_size nodes for this slab and for every one after it.
    const PetscInt lo = start + min_size, hi = n - (parts - 1 - k) * min_size;
    PetscInt end = lo;
    if (total > 0)
      while (end < hi && below[end] < total * (k + 1) / parts) ++end;
    else
      end = std::clamp<PetscInt>(n * (k + 1) / parts, lo, hi);
    sizes[k] = end - start;
    start = end;
  }
  sizes[parts - 1] = n - start;
  return sizes;
}

template class Grid<2>;
template class Grid<3>;

}  // namespace firn
