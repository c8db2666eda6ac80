#include "firn/seeding.hpp"

#include <cmath>

namespace firn {

namespace {
/// splitmix64: a stateless hash, so a particle's jitter depends only on (seed, id, axis).
std::uint64_t mix(std::uint64_t z) {
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
}  // namespace

double jitter_uniform01(std::uint64_t seed, std::uint64_t id, int axis) {
  return double(mix(seed ^ mix(id * 4 + axis)) >> 11) * 0x1.0p-53;
}

template <int dim>
void seed_particles(const Scene& scene, const Grid<dim>& grid, const std::vector<Material<dim>>& materials,
                    Particles<dim>& particles) {
  const double dx = scene.domain.cell_size;
  // Count, then fill: exact capacity plus a little room for particles arriving by migration
  // (beyond that the arrays grow by an eighth, Particles::make_room).
  std::size_t n = 0;
  for_each_owned_lattice_point<dim>(scene, grid, [&](const BodySpec&, const Vec<dim>&, std::uint64_t) { ++n; });
  particles.reserve(n + n / 64 + 64);
  // Each material's initial model state, padded with zeros to the particles' state width.
  std::vector<std::vector<double>> state0(materials.size(), std::vector<double>(particles.state_width, 0.0));
  for (std::size_t m = 0; m < materials.size(); ++m)
    std::visit([&](const auto& model) { initial_state(model, state0[m].data()); }, materials[m]);
  for_each_owned_lattice_point<dim>(scene, grid, [&](const BodySpec& b, const Vec<dim>& pos, std::uint64_t pid) {
    const double vol0 = std::pow(dx, dim) / b.particles_per_cell;
    Vec<dim> vel;
    for (int d = 0; d < dim; ++d) vel[d] = b.velocity[d];
    particles.add(pos, vel, scene.materials[b.material].density * vol0, vol0, b.material, pid,
                  state0[b.material].data());
  });
}

template void seed_particles<2>(const Scene&, const Grid<2>&, const std::vector<Material<2>>&, Particles<2>&);
template void seed_particles<3>(const Scene&, const Grid<3>&, const std::vector<Material<3>>&, Particles<3>&);

}  // namespace firn
