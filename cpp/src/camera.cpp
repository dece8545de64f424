#include "assys/camera.hpp"

#include <Eigen/LU>
#include <Eigen/QR>
#include <cmath>
#include <limits>

namespace assys {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}

Eigen::Matrix<double, 3, 4> CameraModel::projectionMatrix() const {
  Eigen::Matrix<double, 3, 4> Rt;
  Rt.leftCols<3>() = R;
  Rt.col(3) = t;
  return K * Rt;
}

Eigen::Vector2d distortNormalized(const Eigen::Vector2d& p, const Distortion& d) {
  const double x = p.x(), y = p.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  return {x * radial + 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x),
          y * radial + d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y};
}

namespace {
// Jacobian of distortNormalized at p.
Eigen::Matrix2d distortJacobian(const Eigen::Vector2d& p, const Distortion& d) {
  const double x = p.x(), y = p.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  const double dradial_dr2 = d.k1 + r2 * (2.0 * d.k2 + 3.0 * r2 * d.k3);
  Eigen::Matrix2d J;
  J(0, 0) = radial + 2.0 * x * x * dradial_dr2 + 2.0 * d.p1 * y + 6.0 * d.p2 * x;
  J(0, 1) = 2.0 * x * y * dradial_dr2 + 2.0 * d.p1 * x + 2.0 * d.p2 * y;
  J(1, 0) = 2.0 * x * y * dradial_dr2 + 2.0 * d.p1 * x + 2.0 * d.p2 * y;
  J(1, 1) = radial + 2.0 * y * y * dradial_dr2 + 6.0 * d.p1 * y + 2.0 * d.p2 * x;
  return J;
}
}  // namespace

bool undistortNormalized(const Eigen::Vector2d& distorted, const Distortion& d, Eigen::Vector2d* ideal,
                         const UndistortOptions& options) {
  if (!distorted.allFinite()) {
    *ideal = Eigen::Vector2d(kNaN, kNaN);
    return false;
  }
  if (d.isZero()) {
    *ideal = distorted;
    return true;
  }
  Eigen::Vector2d x = distorted;
  Eigen::Vector2d residual = distortNormalized(x, d) - distorted;
  double residual_norm = residual.norm();
  for (int it = 0; it < options.max_iterations; ++it) {
    const Eigen::Matrix2d J = distortJacobian(x, d);
    const double det = J.determinant();
    if (!(std::abs(det) > 1e-12)) break;  // the radial factor folded over: outside the valid lens area
    Eigen::Vector2d step = J.inverse() * residual;
    // Damping: halve the step while the residual grows (only far outside the image).
    double scale = 1.0;
    Eigen::Vector2d candidate = x - step;
    Eigen::Vector2d candidate_residual = distortNormalized(candidate, d) - distorted;
    while (candidate_residual.norm() > residual_norm && scale > 1e-3) {
      scale *= 0.5;
      candidate = x - scale * step;
      candidate_residual = distortNormalized(candidate, d) - distorted;
    }
    x = candidate;
    residual = candidate_residual;
    residual_norm = residual.norm();
    if ((scale * step).norm() < options.tolerance || residual_norm < options.tolerance) {
      *ideal = x;
      return true;
    }
  }
  // Accept if the residual is negligible even though the step test did not trigger.
  if (residual_norm < 1e-12) {
    *ideal = x;
    return true;
  }
  *ideal = Eigen::Vector2d(kNaN, kNaN);
  return false;
}

Eigen::Vector2d pixelToNormalized(const Eigen::Matrix3d& K, const Eigen::Vector2d& uv) {
  const double y = (uv.y() - K(1, 2)) / K(1, 1);
  const double x = (uv.x() - K(0, 2) - K(0, 1) * y) / K(0, 0);
  return {x, y};
}

Eigen::Vector2d normalizedToPixel(const Eigen::Matrix3d& K, const Eigen::Vector2d& xy) {
  return {K(0, 0) * xy.x() + K(0, 1) * xy.y() + K(0, 2), K(1, 1) * xy.y() + K(1, 2)};
}

void projectPoints(const CameraModel& cam,
                   const Eigen::Ref<const Eigen::Matrix<double, -1, 3, Eigen::RowMajor>>& points_world,
                   Eigen::Ref<Eigen::Matrix<double, -1, 2, Eigen::RowMajor>> pixels) {
  const Eigen::Index n = points_world.rows();
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d pc = cam.R * points_world.row(i).transpose() + cam.t;
    if (!(pc.z() > 0.0)) {  // behind the camera, or NaN
      pixels.row(i).setConstant(kNaN);
      continue;
    }
    const Eigen::Vector2d xn(pc.x() / pc.z(), pc.y() / pc.z());
    pixels.row(i) = normalizedToPixel(cam.K, distortNormalized(xn, cam.dist)).transpose();
  }
}

int undistortPixels(const CameraModel& cam,
                    const Eigen::Ref<const Eigen::Matrix<double, -1, 2, Eigen::RowMajor>>& distorted,
                    Eigen::Ref<Eigen::Matrix<double, -1, 2, Eigen::RowMajor>> ideal,
                    const UndistortOptions& options) {
  int failures = 0;
  const Eigen::Index n = distorted.rows();
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector2d uv = distorted.row(i).transpose();
    if (!uv.allFinite()) {
      ideal.row(i).setConstant(kNaN);
      continue;
    }
    Eigen::Vector2d xn;
    if (!undistortNormalized(pixelToNormalized(cam.K, uv), cam.dist, &xn, options)) {
      ++failures;
      ideal.row(i).setConstant(kNaN);
      continue;
    }
    ideal.row(i) = normalizedToPixel(cam.K, xn).transpose();
  }
  return failures;
}

void distortPixels(const CameraModel& cam,
                   const Eigen::Ref<const Eigen::Matrix<double, -1, 2, Eigen::RowMajor>>& ideal,
                   Eigen::Ref<Eigen::Matrix<double, -1, 2, Eigen::RowMajor>> distorted) {
  const Eigen::Index n = ideal.rows();
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector2d xn = pixelToNormalized(cam.K, ideal.row(i).transpose());
    distorted.row(i) = normalizedToPixel(cam.K, distortNormalized(xn, cam.dist)).transpose();
  }
}

bool decomposeProjectionMatrix(const Eigen::Matrix<double, 3, 4>& P_in, Eigen::Matrix3d* K,
                               Eigen::Matrix3d* R, Eigen::Vector3d* t) {
  Eigen::Matrix<double, 3, 4> P = P_in;
  Eigen::Matrix3d M = P.leftCols<3>();
  const double det = M.determinant();
  if (!std::isfinite(det) || std::abs(det) < 1e-12 * std::pow(M.norm(), 3)) return false;
  if (det < 0) {  // P is defined up to scale; pick the sign that makes R a proper rotation
    P = -P;
    M = -M;
  }
  // RQ via QR: with J the row-reversal, (J M)^T = Q U  =>  M = (J U^T J) (J Q^T).
  Eigen::Matrix3d J = Eigen::Matrix3d::Zero();
  J(0, 2) = J(1, 1) = J(2, 0) = 1.0;
  Eigen::HouseholderQR<Eigen::Matrix3d> qr((J * M).transpose());
  const Eigen::Matrix3d Q = qr.householderQ();
  const Eigen::Matrix3d U = qr.matrixQR().triangularView<Eigen::Upper>();
  Eigen::Matrix3d Kr = J * U.transpose() * J;
  Eigen::Matrix3d Rr = J * Q.transpose();
  // Make the diagonal of K positive: K D, D R with D = diag(sign(K_ii)).
  for (int i = 0; i < 3; ++i) {
    if (Kr(i, i) < 0) {
      Kr.col(i) *= -1.0;
      Rr.row(i) *= -1.0;
    }
  }
  if (Rr.determinant() < 0) return false;  // cannot happen when det(M) > 0; guard anyway
  const double scale = Kr(2, 2);
  *t = Kr.triangularView<Eigen::Upper>().solve(P.col(3));
  *K = Kr / scale;
  *R = Rr;
  return true;
}

}  // namespace assys
