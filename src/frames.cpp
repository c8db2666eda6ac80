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
  std::vector<double> J(n), pressure(n), stress(n * dim * dim);
  for (std::size_t p = 0; p < n; ++p) {
    const Mat<dim> F = P.deformation(p);
    const Eigen::Map<const Mat<dim>> C(&P.C[dim * dim * p]);
    J[p] = F.determinant();
    const Mat<dim> sigma =
        std::visit([&](const auto& m) { return m.kirchhoff(F, C, P.model_state(p)); }, materials[P.material[p]]) / J[p];
    pressure[p] = -sigma.trace() / dim;
    Eigen::Map<Eigen::Matrix<double, dim, dim, Eigen::RowMajor>> stress_p(&stress[dim * dim * p]);
    stress_p = sigma;  // row-major: stress[p][i][j] in the file
  }
  using T = ParticleField::Type;
  const unsigned long long d = dim;
  const std::vector<ParticleField> fields = {
      {"position", {d}, T::f64, P.x.data()},        {"velocity", {d}, T::f64, P.v.data()},
      {"id", {}, T::u64, P.id.data()},              {"mass", {}, T::f64, P.mass.data()},
      {"material", {}, T::i32, P.material.data()},  {"J", {}, T::f64, J.data()},
      {"pressure", {}, T::f64, pressure.data()},    {"stress", {d, d}, T::f64, stress.data()},
  };
  // The models' state datasets (J_P of snow, the plastic strain of sand, ...), each written once
  // if any material of the scene has it, in registry order, with its neutral value on the
  // particles of the other materials.
  std::vector<ParticleField> all = fields;
  struct Column {
    const char* name;
    double neutral;
    std::vector<int> index;  // per material: the model's dataset index, or -1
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
        columns.push_back({sets[k].name, sets[k].neutral, std::vector<int>(materials.size(), -1)});
        it = columns.end() - 1;
      }
      it->index[m] = int(k);
    }
  }
  std::vector<std::vector<double>> values(columns.size(), std::vector<double>(n));
  for (std::size_t c = 0; c < columns.size(); ++c) {
    for (std::size_t p = 0; p < n; ++p) {
      const int k = columns[c].index[P.material[p]];
      values[c][p] = k < 0 ? columns[c].neutral
                           : std::visit([&](const auto& model) { return model_dataset(model, k, P.model_state(p)); },
                                        materials[P.material[p]]);
    }
    all.push_back({columns[c].name, {}, T::f64, values[c].data()});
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
