// Epipolar geometry of two calibrated views (chapter section 3.2.1; Hartley & Zisserman,
// Multiple View Geometry, 2nd ed., ch. 9).
//
// Convention: x_b^T F x_a = 0 for ideal (undistorted) pixels x_a in view a and x_b in view b.
// The epipolar line of x_a in view b is l_b = F x_a; the line of x_b in view a is F^T x_b.
//
// The chapter's eq. 3-4 print S(T) with a symmetric third row, which is not a cross-product
// matrix; the correct construction is: with b_from_a = (R_ba, t_ba), R_ba = R_b R_a^T and
// t_ba = t_b - R_ba t_a, the essential matrix E = [t_ba]_x R_ba (skew-symmetric [t]_x) and
// F = K_b^-T E K_a^-1.
#pragma once

#include <Eigen/Core>

#include "assys/camera.hpp"

namespace assys {

// Skew-symmetric matrix with [t]_x v = t x v.
Eigen::Matrix3d crossProductMatrix(const Eigen::Vector3d& t);

// Fundamental matrix from view a to view b, scaled to unit Frobenius norm.
Eigen::Matrix3d fundamentalFromCameras(const CameraModel& cam_a, const CameraModel& cam_b);

// Epipolar lines (a, b, c) with a^2 + b^2 = 1 (so a u + b v + c is a signed distance in px).
// @param F           3x3, maps points of the source view to lines of the other view
// @param points      N x 2 ideal pixels in the source view
// @param lines       N x 3 output lines
void computeEpipolarLines(const Eigen::Matrix3d& F,
                          const Eigen::Ref<const Eigen::Matrix<double, -1, 2, Eigen::RowMajor>>& points,
                          Eigen::Ref<Eigen::Matrix<double, -1, 3, Eigen::RowMajor>> lines);

// Line through F x normalized as above; a NaN line if F x vanishes (x is the epipole).
Eigen::Vector3d epipolarLine(const Eigen::Matrix3d& F, const Eigen::Vector2d& point);

// Signed distance in pixels of a point to a normalized line.
inline double pointLineDistance(const Eigen::Vector3d& line, const Eigen::Vector2d& p) {
  return line.x() * p.x() + line.y() * p.y() + line.z();
}

// Intersection of two normalized lines. Returns false when they are (nearly) parallel, i.e.
// |sin(angle)| < min_sin_angle: the intersection is then ill-conditioned and must not be used.
// `sin_angle` receives |sin(angle between the lines)| either way.
bool intersectLines(const Eigen::Vector3d& l1, const Eigen::Vector3d& l2, Eigen::Vector2d* point,
                    double* sin_angle, double min_sin_angle = 1e-9);

}  // namespace assys
