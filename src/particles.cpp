#include "firn/particles.hpp"

#include <petsclog.h>

#include <algorithm>
#include <cstring>
#include <tuple>

namespace firn {

template <int dim>
void Particles<dim>::reserve(std::size_t n) {
  for_each_field([n](const char*, auto& field, int width) { field.reserve(width * n); });
}

template <int dim>
void Particles<dim>::make_room(std::size_t more) {
  // Grow by an eighth, not by doubling: the peak while a field is reallocated stays near the
  // steady footprint (doubling would briefly need twice the memory of the largest field).
  const std::size_t need = size() + more;
  if (need > id.capacity()) reserve(need + size() / 8);
}

template <int dim>
void Particles<dim>::resize(std::size_t n) {
  for_each_field([n](const char*, auto& field, int width) { field.resize(width * n); });
}

template <int dim>
void Particles<dim>::add(const Vec<dim>& position, const Vec<dim>& velocity, double m, double vol0,
                         int mat, std::uint64_t pid, const double* state0) {
  for (int d = 0; d < dim; ++d) {
    x.push_back(position[d]);
    v.push_back(velocity[d]);
  }
  const Mat<dim> I = Mat<dim>::Identity();
  for (int k = 0; k < nmat; ++k) {
    C.push_back(0.0);
    F.push_back(I.data()[k]);
  }
  mass.push_back(m);
  volume0.push_back(vol0);
  state.insert(state.end(), state0, state0 + state_width);
  material.push_back(mat);
  id.push_back(pid);
}

namespace {
// Move element `from` to slot `to` of a field with `width` values per particle.
template <class T>
inline void move_slot(std::vector<T>& f, int width, std::size_t from, std::size_t to) {
  // A field may be empty (no model state in the scene: width 0, data() null), and memmove must
  // never see a null pointer, even for no bytes.
  if (width == 0) return;
  std::memmove(f.data() + width * to, f.data() + width * from, sizeof(T) * width);
}
}  // namespace

template <int dim>
void Particles<dim>::remove_if(const std::vector<char>& flag) {
  std::size_t kept = 0;
  for (std::size_t p = 0; p < size(); ++p) {
    if (flag[p]) continue;
    if (kept != p) copy(p, kept);
    ++kept;
  }
  resize(kept);
}

template <int dim>
void Particles<dim>::copy(std::size_t from, std::size_t to) {
  for_each_field([=](const char*, auto& field, int width) { move_slot(field, width, from, to); });
}

template <int dim>
void Particles<dim>::permute(const std::vector<std::uint32_t>& perm) {
  // In place, cycle by cycle (one particle of scratch and a bit per particle), so that sorting
  // never needs a second copy of a field: peak memory stays the particles themselves.
  std::vector<bool> done(perm.size(), false);
  std::vector<double> saved(packed_doubles());
  for (std::size_t start = 0; start < perm.size(); ++start) {
    if (done[start] || perm[start] == start) continue;
    pack(start, saved.data());
    std::size_t q = start;
    while (true) {
      done[q] = true;
      const std::size_t src = perm[q];
      if (src == start) break;
      copy(src, q);
      q = src;
    }
    store(q, saved.data());
  }
}

template <int dim>
void Particles<dim>::store(std::size_t p, const double* in) {
  std::copy_n(in, dim, &x[dim * p]);
  in += dim;
  std::copy_n(in, dim, &v[dim * p]);
  in += dim;
  std::copy_n(in, nmat, &C[nmat * p]);
  in += nmat;
  std::copy_n(in, nmat, &F[nmat * p]);
  in += nmat;
  mass[p] = *in++;
  volume0[p] = *in++;
  std::copy_n(in, state_width, state.data() + state_width * p);
  in += state_width;
  std::int64_t mat;
  std::memcpy(&mat, in++, sizeof(double));
  material[p] = static_cast<std::int32_t>(mat);
  std::memcpy(&id[p], in, sizeof(double));
}

template <int dim>
void Particles<dim>::pack(std::size_t p, double* out) const {
  out = std::copy_n(&x[dim * p], dim, out);
  out = std::copy_n(&v[dim * p], dim, out);
  out = std::copy_n(&C[nmat * p], nmat, out);
  out = std::copy_n(&F[nmat * p], nmat, out);
  *out++ = mass[p];
  *out++ = volume0[p];
  out = std::copy_n(state.data() + state_width * p, state_width, out);
  std::int64_t mat = material[p];
  std::memcpy(out++, &mat, sizeof(double));  // integers travel bitwise, never through a double
  std::memcpy(out++, &id[p], sizeof(double));
}

template <int dim>
void Particles<dim>::unpack_append(const double* in) {
  x.insert(x.end(), in, in + dim);
  in += dim;
  v.insert(v.end(), in, in + dim);
  in += dim;
  C.insert(C.end(), in, in + nmat);
  in += nmat;
  F.insert(F.end(), in, in + nmat);
  in += nmat;
  mass.push_back(*in++);
  volume0.push_back(*in++);
  state.insert(state.end(), in, in + state_width);
  in += state_width;
  std::int64_t mat;
  std::memcpy(&mat, in++, sizeof(double));
  material.push_back(static_cast<std::int32_t>(mat));
  std::uint64_t pid;
  std::memcpy(&pid, in++, sizeof(double));
  id.push_back(pid);
}

template struct Particles<2>;
template struct Particles<3>;

}  // namespace firn

#include "firn/check.hpp"

namespace firn {

template <int dim>
Migrator<dim>::Migrator(MPI_Comm comm, const std::vector<int>& neighbours, MigrationTraffic* traffic)
    : neighbours_(neighbours), traffic_(traffic) {
  int size = 1;
  FIRN_MPI(MPI_Comm_rank(comm, &rank_));
  FIRN_MPI(MPI_Comm_size(comm, &size));
  slot_.assign(size, -1);
  for (std::size_t k = 0; k < neighbours_.size(); ++k) slot_[neighbours_[k]] = int(k);
  const int n = int(neighbours_.size());
  FIRN_MPI(MPI_Dist_graph_create_adjacent(comm, n, neighbours_.data(), MPI_UNWEIGHTED, n, neighbours_.data(),
                                          MPI_UNWEIGHTED, MPI_INFO_NULL, 0, &graph_));
}

template <int dim>
Migrator<dim>::~Migrator() {
  if (graph_ != MPI_COMM_NULL) MPI_Comm_free(&graph_);
}

namespace {
/// Adds the migration's messages to PETSc's message log (its counters of sends and receives,
/// which PETSc's own calls, the halo's scatter among them, update themselves), so that
/// -log_view's FirnMigrate row shows them in its Mess and AvgLen columns: a count to and from
/// every neighbour, and the particles to and from those with any.
void log_messages(const std::vector<int>& sent, const std::vector<int>& received, int packed_doubles) {
  for (const auto& [counts, ct, len] : {std::tuple{&sent, &petsc_isend_ct, &petsc_isend_len},
                                        std::tuple{&received, &petsc_irecv_ct, &petsc_irecv_len}})
    for (const int n : *counts) {
      *ct += n > 0 ? 2 : 1;
      *len += sizeof(int) + double(n) * packed_doubles * sizeof(double);
    }
}
}  // namespace

template <int dim>
std::size_t Migrator<dim>::migrate(Particles<dim>& P, const std::vector<Leaver>& leavers) {
  const int W = P.packed_doubles();
  const int n = int(neighbours_.size());
  std::vector<int> send_count(n, 0), recv_count(n, 0), send_displ(n + 1, 0), recv_displ(n + 1, 0);
  for (const Leaver& l : leavers) ++send_count[slot_[l.rank]];
  for (int k = 0; k < n; ++k) send_displ[k + 1] = send_displ[k] + send_count[k];
  const std::size_t sent = leavers.size();
  if (traffic_) {
    // What MPI sends below: one count to every neighbour, then the packed particles to those
    // that get any (an empty message carries no data, and MPI need not send it).
    traffic_->counts += {std::uint64_t(n) * sizeof(int), std::uint64_t(n)};
    for (int k = 0; k < n; ++k)
      if (send_count[k] > 0) traffic_->particles += {std::uint64_t(send_count[k]) * W * sizeof(double), 1};
    traffic_->moved += sent;
  }

  send_.resize(W * sent);
  std::vector<int> fill(send_displ.begin(), send_displ.end() - 1);
  for (const Leaver& l : leavers) P.pack(l.index, &send_[std::size_t(W) * fill[slot_[l.rank]]++]);

  FIRN_MPI(MPI_Neighbor_alltoall(send_count.data(), 1, MPI_INT, recv_count.data(), 1, MPI_INT, graph_));
  for (int k = 0; k < n; ++k) recv_displ[k + 1] = recv_displ[k] + recv_count[k];
  const std::size_t arrived = std::size_t(recv_displ[n]);
  recv_.resize(W * arrived);
  // Counts and displacements in units of one packed particle (a contiguous MPI datatype).
  MPI_Datatype particle;
  FIRN_MPI(MPI_Type_contiguous(W, MPI_DOUBLE, &particle));
  FIRN_MPI(MPI_Type_commit(&particle));
  FIRN_MPI(MPI_Neighbor_alltoallv(send_.data(), send_count.data(), send_displ.data(), particle, recv_.data(),
                                  recv_count.data(), recv_displ.data(), particle, graph_));
  FIRN_MPI(MPI_Type_free(&particle));
  log_messages(send_count, recv_count, W);

  // Fill the holes the leavers left with the last particles that stay: O(particles moved), not
  // O(particles). The order changes, which the next sort by cell undoes. Invariant: slots from
  // n on are gone, and leavers[back..] were among them.
  std::size_t n_left = P.size(), back = leavers.size();
  for (std::size_t i = 0; i < back; ++i) {
    while (back > i && leavers[back - 1].index == n_left - 1) --back, --n_left;  // a leaver at the end
    if (i == back) break;
    P.copy(n_left - 1, leavers[i].index);  // the last slot stays (it is no leaver): move it to the hole
    --n_left;
  }
  P.resize(n_left);
  P.make_room(arrived);
  for (std::size_t q = 0; q < arrived; ++q) P.unpack_append(&recv_[std::size_t(W) * q]);
  return sent;
}

template class Migrator<2>;
template class Migrator<3>;

}  // namespace firn
