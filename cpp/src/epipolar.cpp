#include "assys/epipolar.hpp"

#include <Eigen/LU>
#include <cmath>
#include <limits>

namespace assys {

Eigen::Matrix3d crossProductMatrix(const Eigen::Vector3d& t) {
  Eigen::Matrix3d S;
  S << 0.0, -t.z(), t.y(),  //
      t.z(), 0.0, -t.x(),   //
      -t.y(), t.x(), 0.0;
  return S;
}

Eigen::Matrix3d fundamentalFromCameras(const CameraModel& cam_a, const CameraModel& cam_b) {
  const Eigen::Matrix3d R_ba = cam_b.R * cam_a.R.transpose();
  const Eigen::Vector3d t_ba = cam_b.t - R_ba * cam_a.t;
  const Eigen::Matrix3d E = crossProductMatrix(t_ba) * R_ba;
  Eigen::Matrix3d F = cam_b.K.inverse().transpose() * E * cam_a.K.inverse();
  const double norm = F.norm();
  if (norm > 0) F /= norm;
  return F;
}

Eigen::Vector3d epipolarLine(const Eigen::Matrix3d& F, const Eigen::Vector2d& point) {
  const Eigen::Vector3d l = F * point.homogeneous();
  const double n = std::hypot(l.x(), l.y());
  if (!(n > 0)) return Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  return l / n;
}

void computeEpipolarLines(const Eigen::Matrix3d& F,
                          const Eigen::Ref<const Eigen::Matrix<double, -1, 2, Eigen::RowMajor>>& points,
                          Eigen::Ref<Eigen::Matrix<double, -1, 3, Eigen::RowMajor>> lines) {
  for (Eigen::Index i = 0; i < points.rows(); ++i)
    lines.row(i) = epipolarLine(F, points.row(i).transpose()).transpose();
}

bool intersectLines(const Eigen::Vector3d& l1, const Eigen::Vector3d& l2, Eigen::Vector2d* point,
                    double* sin_angle, double min_sin_angle) {
  const Eigen::Vector3d x = l1.cross(l2);
  // For normalized lines |x.z| = |a1 b2 - a2 b1| = |sin(angle)|.
  const double s = std::abs(x.z()) / (std::hypot(l1.x(), l1.y()) * std::hypot(l2.x(), l2.y()));
  if (sin_angle) *sin_angle = s;
  if (!(s >= min_sin_angle)) {
    *point = Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
    return false;
  }
  *point = x.hnormalized();
  return true;
}

}  // namespace assys
