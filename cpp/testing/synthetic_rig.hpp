// The simulated cell's camera triangle for C++ tests and benchmarks: three 640x480 cameras
// 2.8 m above the floor on a 1.2 m triangle, looking at the workspace centre (900, 0, 0) mm,
// the same geometry as python/assys/sim/cell.py (intrinsics rounded).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <random>
#include <vector>

#include "assys/camera.hpp"

namespace assys::testing {

inline CameraModel cameraLookingAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target,
                                   bool distorted) {
  CameraModel cam;
  cam.K << 555.0, 0.0, 319.5, 0.0, 556.0, 239.5, 0.0, 0.0, 1.0;
  if (distorted) cam.dist = {-0.23, 0.065, 0.0009, -0.0006, -0.006};
  const Eigen::Vector3d z = (target - centre).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d(-1, 0, 0)).normalized();  // image top towards -x
  cam.R << x.transpose(), z.cross(x).transpose(), z.transpose();
  cam.t = -cam.R * centre;
  cam.width = 640;
  cam.height = 480;
  return cam;
}

inline std::vector<CameraModel> cameraTriangle(bool distorted = true) {
  const Eigen::Vector3d target(900, 0, 0);
  std::vector<CameraModel> cams;
  for (int k = 0; k < 3; ++k) {
    const double a = 2.0 * M_PI * k / 3.0 + M_PI / 2;
    cams.push_back(cameraLookingAt(target + Eigen::Vector3d(693 * std::cos(a), 693 * std::sin(a), 2800),
                                   target, distorted));
  }
  return cams;
}

// n points uniformly in [lo, hi] (mm), fixed seed.
inline Eigen::Matrix<double, -1, 3, Eigen::RowMajor> randomPoints(int n, unsigned seed,
                                                                  const Eigen::Vector3d& lo = {600, -400, 0},
                                                                  const Eigen::Vector3d& hi = {1200, 400,
                                                                                               600}) {
  std::mt19937 rng(seed);
  Eigen::Matrix<double, -1, 3, Eigen::RowMajor> X(n, 3);
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < 3; ++k) X(i, k) = std::uniform_real_distribution<double>(lo[k], hi[k])(rng);
  return X;
}

}  // namespace assys::testing
