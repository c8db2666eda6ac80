// Random small matrices for the unit tests (fixed-seed generators are passed in).
#pragma once

#include <cmath>
#include <random>

#include "firn/math.hpp"

namespace firn::test {

/// Entries uniform in [-scale, scale].
template <int dim>
Mat<dim> random_matrix(std::mt19937& rng, double scale = 1.0) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Mat<dim> M;
  for (int i = 0; i < dim; ++i)
    for (int j = 0; j < dim; ++j) M(i, j) = scale * u(rng);
  return M;
}

/// A uniformly random proper rotation (det +1).
template <int dim>
Mat<dim> random_rotation(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  if constexpr (dim == 2) {
    const double t = 3.14159265358979323846 * u(rng);
    Mat<2> R;
    R << std::cos(t), -std::sin(t), std::sin(t), std::cos(t);
    return R;
  } else {
    return Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
  }
}

}  // namespace firn::test
