// Test helpers for modules that use geom: seeded random rotations, cameras and point clouds.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <random>
#include <string>

#include "geom/camera.h"
#include "geom/rotation.h"

namespace mvhr::geom::testing {

// A rotation uniformly distributed on SO(3) (normalised Gaussian quaternion).
inline Eigen::Matrix3d random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0, 1);
  Eigen::Vector4d q(n(rng), n(rng), n(rng), n(rng));
  return quat_to_matrix(q);
}

// A 640×480 camera (focal 500) at distance `distance` from the origin in a random direction, looking at the
// origin with world +z as up (the direction is kept away from the poles).
inline Camera random_camera(std::mt19937_64& rng, const std::string& name = "cam", double distance = 4) {
  std::uniform_real_distribution<double> az(-3.14159, 3.14159), el(-0.8, 0.8);
  const double a = az(rng), e = el(rng);
  const Eigen::Vector3d eye =
      distance * Eigen::Vector3d(std::cos(e) * std::cos(a), std::cos(e) * std::sin(a), std::sin(e));
  return look_at(name, 640, 480, 500, eye, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ());
}

// N points with coordinates uniform in [−extent, extent], as an [N, 3] matrix.
inline Eigen::MatrixX3d random_points(std::mt19937_64& rng, int n, double extent = 1) {
  std::uniform_real_distribution<double> u(-extent, extent);
  Eigen::MatrixX3d p(n, 3);
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < 3; ++k) p(i, k) = u(rng);
  return p;
}

}  // namespace mvhr::geom::testing
