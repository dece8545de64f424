// Pinhole camera with lens distortion: the model the chapter's section 3.1.1 calibrates.
//
// Distortion: radial (k1, k2, k3) and tangential (p1, p2) terms of
//   Heikkila & Silven, "A Four-step Camera Calibration Procedure with Implicit Image
//   Correction", CVPR 1997,
// with the coefficient order and formulas OpenCV uses (k1, k2, p1, p2, k3), so calibration
// files from cv::calibrateCamera plug in unchanged.
//
// Frames: `cam_from_world` maps world (robot base, mm) points into the camera frame,
// X_cam = R * X_world + t. Pixels: x right, y down, origin at the centre of the top-left pixel.
// "Ideal" pixels are what a distortion-free camera with the same K would see.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace assys {

// Lens distortion coefficients, OpenCV order.
struct Distortion {
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;
  bool isZero() const { return k1 == 0 && k2 == 0 && p1 == 0 && p2 == 0 && k3 == 0; }
};

// Settings of the iterative inverse distortion (see undistortNormalized).
struct UndistortOptions {
  int max_iterations = 20;
  double tolerance = 1e-14;  // on the normalized-coordinate step
};

// A calibrated camera. K = [fx skew cx; 0 fy cy; 0 0 1].
struct CameraModel {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Distortion dist;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // cam_from_world rotation
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // cam_from_world translation
  int width = 0;
  int height = 0;

  // Projection matrix M = K [R | t] (chapter eq. 1): ideal pixels of world points.
  Eigen::Matrix<double, 3, 4> projectionMatrix() const;
  // Optical centre in the world frame, -R^T t.
  Eigen::Vector3d centerInWorld() const { return -R.transpose() * t; }
};

// Normalized image coordinates (x/z, y/z) -> distorted normalized coordinates.
Eigen::Vector2d distortNormalized(const Eigen::Vector2d& ideal, const Distortion& d);

// Inverse of distortNormalized. There is no closed form (the model is a 5th/7th-order
// polynomial), so this solves distort(x) = distorted by Newton's method on the 2x2 system,
// starting from x = distorted, with the analytic Jacobian. Newton converges quadratically for
// any realistic lens (well inside the radius where the radial factor stays monotonic); the
// step is damped if the residual grows. Returns false if it did not converge.
bool undistortNormalized(const Eigen::Vector2d& distorted, const Distortion& d, Eigen::Vector2d* ideal,
                         const UndistortOptions& options = {});

// Pixel <-> normalized coordinates through K (handles skew).
Eigen::Vector2d pixelToNormalized(const Eigen::Matrix3d& K, const Eigen::Vector2d& uv);
Eigen::Vector2d normalizedToPixel(const Eigen::Matrix3d& K, const Eigen::Vector2d& xy);

// World points -> distorted pixels. Points at or behind the camera plane (z_cam <= 0) give NaN.
// @param points_world  N x 3, mm
// @param pixels        N x 2 output, distorted pixels
void projectPoints(const CameraModel& cam,
                   const Eigen::Ref<const Eigen::Matrix<double, -1, 3, Eigen::RowMajor>>& points_world,
                   Eigen::Ref<Eigen::Matrix<double, -1, 2, Eigen::RowMajor>> pixels);

// Distorted pixels -> ideal pixels (same K). Rows that do not converge, or NaN input rows,
// give NaN. Returns the number of rows that failed to converge (NaN input rows not counted).
int undistortPixels(const CameraModel& cam,
                    const Eigen::Ref<const Eigen::Matrix<double, -1, 2, Eigen::RowMajor>>& distorted,
                    Eigen::Ref<Eigen::Matrix<double, -1, 2, Eigen::RowMajor>> ideal,
                    const UndistortOptions& options = {});

// Ideal pixels -> distorted pixels (same K).
void distortPixels(const CameraModel& cam,
                   const Eigen::Ref<const Eigen::Matrix<double, -1, 2, Eigen::RowMajor>>& ideal,
                   Eigen::Ref<Eigen::Matrix<double, -1, 2, Eigen::RowMajor>> distorted);

// Decompose P = lambda * K [R | t] with K upper triangular, positive diagonal, K(2,2) = 1,
// det(R) = +1 (RQ decomposition by Householder QR of the row-reversed matrix). Returns false
// when the left 3x3 block of P is singular.
bool decomposeProjectionMatrix(const Eigen::Matrix<double, 3, 4>& P, Eigen::Matrix3d* K, Eigen::Matrix3d* R,
                               Eigen::Vector3d* t);

}  // namespace assys
