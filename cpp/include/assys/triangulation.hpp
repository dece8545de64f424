// N-view linear triangulation (chapter section 3.1.2, eq. 2, generalised to any number of
// views >= 2; Hartley & Zisserman, Multiple View Geometry, 2nd ed., sec. 12.2, the DLT method).
//
// For every view that sees the point, two rows u m3 - m1 and v m3 - m2 of the projection
// matrix M = K [R | t] go into A; the homogeneous point is the unit vector minimising |A X|,
// i.e. the eigenvector of A^T A with the smallest eigenvalue. For conditioning, the world is
// first moved and scaled so that the camera centres have zero mean and unit mean distance, and
// each row of A is scaled to unit norm (every view weighs the same); this changes nothing for
// exact data and keeps pixel-scale and millimetre-scale numbers from swamping each other.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "assys/camera.hpp"

namespace assys {

using RowMatrixX2d = Eigen::Matrix<double, -1, 2, Eigen::RowMajor>;
using RowMatrixX3d = Eigen::Matrix<double, -1, 3, Eigen::RowMajor>;
using RowMatrixXd = Eigen::Matrix<double, -1, -1, Eigen::RowMajor>;
using Matrix34d = Eigen::Matrix<double, 3, 4>;

// Triangulate one point from ideal pixels. Views whose pixel is NaN are skipped.
// Returns false if fewer than two views see the point or the solution is at infinity.
// @param projections    one 3x4 P = K[R|t] per view (world frame, mm)
// @param ideal_pixels   one ideal pixel per view (NaN = not seen)
// @param point_world    output, mm
bool triangulatePoint(const std::vector<Matrix34d>& projections,
                      const std::vector<Eigen::Vector2d>& ideal_pixels, Eigen::Vector3d* point_world);

// DLT on the given projection matrices as they are (no world normalization: pass matrices
// that are already well scaled, e.g. P * T with T from the camera centres). Pixels that are
// NaN are skipped. Returns the unit homogeneous point, or false with fewer than two views.
bool triangulateDlt(const Matrix34d* projections, const Eigen::Vector2d* ideal_pixels, int n_views,
                    Eigen::Vector4d* point_homogeneous);

// The similarity T (4x4, X_world = T X_normalized) that centres and scales the camera centres.
Eigen::Matrix4d worldFromNormalizedFrame(const std::vector<CameraModel>& cameras);

struct TriangulationResult {
  RowMatrixX3d points;             // N x 3, world mm (NaN where not valid)
  RowMatrixXd reprojection_error;  // N x n_views, px, in the input pixel space (NaN where not seen)
  std::vector<uint8_t> in_front;   // N, 1 if the point is in front of every view that sees it
  std::vector<uint8_t> valid;      // N, 1 if >= 2 views saw it and the solution is finite
};

// Triangulate N points seen by n_views cameras.
// @param cameras     n_views calibrated cameras
// @param pixels      n_views matrices N x 2; NaN rows = not seen in that view
// @param undistort   true: pixels are distorted (as the camera sees them); they are undistorted
//                    first and reprojection errors are measured in distorted pixels.
//                    false: pixels are ideal and distortion is ignored.
TriangulationResult triangulateCameras(const std::vector<CameraModel>& cameras,
                                       const std::vector<RowMatrixX2d>& pixels, bool undistort);

}  // namespace assys
