#include "firn/frames.hpp"

#include <algorithm>
#include <cstring>
#include <numeric>

#include "firn/grid_output.hpp"
#include "firn/timing.hpp"

namespace firn {

template <int dim>
void write_frame(Output& out, const FrameSource<dim>& source, int frame, long step, double time) {
  static const PetscLogEvent event = register_log_event("FirnOutput");
  LogScope scope(event);
  const Particles<dim>& P = source.particles;
  const std::vector<Material<dim>>& materials = source.materials;
  const std::size_t n = P.size();
  // J, pressure and stress come from one Cauchy stress per particle, computed for one piece of
  // rows at a time (the writer asks every field for piece k before piece k + 1), so a frame
  // needs a few MiB of buffers whatever the particles per rank.
  struct Piece {
    std::size_t first = 0, count = 0;
    std::vector<double> J, pressure, stress;
  } piece;
  auto stresses = [&](std::size_t first, std::size_t count) -> const Piece& {
    if (piece.first == first && piece.count == count && !piece.J.empty()) return piece;
    piece.first = first;
    piece.count = count;
    piece.J.resize(count);
    piece.pressure.resize(count);
    piece.stress.resize(count * dim * dim);
    for (std::size_t r = 0; r < count; ++r) {
      const std::size_t p = first + r;
      const Mat<dim> F = P.deformation(p);
      const Eigen::Map<const Mat<dim>> C(&P.C[dim * dim * p]);
      const double J = F.determinant();
      const Mat<dim> sigma =
          std::visit([&](const auto& m) { return m.kirchhoff(F, C, P.model_state(p)); }, materials[P.material[p]]) / J;
      piece.J[r] = J;
      piece.pressure[r] = -sigma.trace() / dim;
      Eigen::Map<Eigen::Matrix<double, dim, dim, Eigen::RowMajor>> stress_p(&piece.stress[dim * dim * r]);
      stress_p = sigma;  // row-major: stress[p][i][j] in the file
    }
    return piece;
  };
  using T = ParticleField::Type;
  const unsigned long long d = dim;
  const std::vector<ParticleField> fields = {
      {"position", {d}, T::f64, P.x.data()},
      {"velocity", {d}, T::f64, P.v.data()},
      {"id", {}, T::u64, P.id.data()},
      {"mass", {}, T::f64, P.mass.data()},
      {"material", {}, T::i32, P.material.data()},
      {"J", {}, T::f64, nullptr, [&](std::size_t first, std::size_t count) { return stresses(first, count).J.data(); }},
      {"pressure", {}, T::f64, nullptr,
       [&](std::size_t first, std::size_t count) { return stresses(first, count).pressure.data(); }},
      {"stress", {d, d}, T::f64, nullptr,
       [&](std::size_t first, std::size_t count) { return stresses(first, count).stress.data(); }},
  };
  // The models' state datasets (J_P of snow, the plastic strain of sand, ...), each written once
  // if any material of the scene has it, in registry order, with its neutral value on the
  // particles of the other materials.
  std::vector<ParticleField> all = fields;
  struct Column {
    const char* name;
    double neutral;
    std::vector<int> index;  // per material: the model's dataset index, or -1
    std::vector<double> rows;  // the piece being written
  };
  std::vector<Column> columns;
  std::vector<std::size_t> order(materials.size());
  std::iota(order.begin(), order.end(), std::size_t(0));
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return materials[a].index() < materials[b].index(); });
  for (std::size_t m : order) {
    const std::vector<Dataset> sets = std::visit([](const auto& model) { return datasets(model); }, materials[m]);
    for (std::size_t k = 0; k < sets.size(); ++k) {
      auto it = std::find_if(columns.begin(), columns.end(),
                             [&](const Column& c) { return std::strcmp(c.name, sets[k].name) == 0; });
      if (it == columns.end()) {
        columns.push_back({sets[k].name, sets[k].neutral, std::vector<int>(materials.size(), -1), {}});
        it = columns.end() - 1;
      }
      it->index[m] = int(k);
    }
  }
  for (Column& column : columns) {
    all.push_back({column.name, {}, T::f64, nullptr, [&](std::size_t first, std::size_t count) {
                     column.rows.resize(count);
                     for (std::size_t r = 0; r < count; ++r) {
                       const std::size_t p = first + r;
                       const int k = column.index[P.material[p]];
                       column.rows[r] = k < 0 ? column.neutral
                                              : std::visit([&](const auto& model) {
                                                  return model_dataset(model, k, P.model_state(p));
                                                }, materials[P.material[p]]);
                     }
                     return static_cast<const double*>(column.rows.data());
                   }});
  }
  out.write_particles(frame, step, time, n, all);
  if (source.with_grid) {
    // Frame 0 comes before any step, when the grid holds nothing: project the initial state.
    if (step == 0) project_to_grid<dim>(P, materials, source.transfer, source.grid);
    write_grid_frame<dim>(out, source.grid, frame, step, time);
  }
}

template void write_frame<2>(Output&, const FrameSource<2>&, int, long, double);
template void write_frame<3>(Output&, const FrameSource<3>&, int, long, double);

}  // namespace firn
