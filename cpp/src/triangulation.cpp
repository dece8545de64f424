#include "assys/triangulation.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace assys {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// World similarity X = centre + scale * X' that puts the camera centres around the origin.
struct WorldNormalization {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double scale = 1.0;
  Eigen::Matrix4d worldFromNormalized() const {
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.topLeftCorner<3, 3>() *= scale;
    T.topRightCorner<3, 1>() = centre;
    return T;
  }
};

WorldNormalization normalizationFromCentres(const std::vector<Eigen::Vector3d>& centres) {
  WorldNormalization n;
  if (centres.empty()) return n;
  for (const auto& c : centres) n.centre += c;
  n.centre /= static_cast<double>(centres.size());
  double spread = 0.0;
  for (const auto& c : centres) spread += (c - n.centre).norm();
  spread /= static_cast<double>(centres.size());
  n.scale = spread > 0 ? spread : 1.0;
  return n;
}

Eigen::Vector3d centreOfProjection(const Matrix34d& P) {
  // Null vector of P: for P = [M | p4], C = -M^-1 p4 (finite camera).
  const Eigen::Matrix3d M = P.leftCols<3>();
  return -M.partialPivLu().solve(P.col(3));
}

// Unit eigenvector of the symmetric PSD 4x4 matrix M for its smallest eigenvalue.
// Fast path: inverse iteration started from the inhomogeneous (w = 1) least-squares solution,
// which for a finite point is already close; two Cholesky solves converge to machine
// precision because the ratio lambda_min / lambda_2 is tiny for a well-observed point. The
// result is accepted only if it is an eigenvector to a tight residual, otherwise the full
// symmetric eigen-solver decides.
Eigen::Vector4d smallestEigenvector(const Eigen::Matrix4d& M) {
  const double trace = M.trace();
  Eigen::Matrix4d shifted = M;
  shifted.diagonal().array() += 1e-13 * trace;  // keeps Cholesky defined when M is exactly singular
  Eigen::LLT<Eigen::Matrix4d> llt(shifted);
  if (llt.info() == Eigen::Success && trace > 0) {
    Eigen::Vector4d v;
    v.head<3>() = M.topLeftCorner<3, 3>().ldlt().solve(-M.topRightCorner<3, 1>());
    v.w() = 1.0;
    if (v.allFinite()) {
      for (int it = 0; it < 2; ++it) v = llt.solve(v / v.norm());
      v.normalize();
      const double rayleigh = v.dot(M * v);
      if (v.allFinite() && (M * v - rayleigh * v).norm() <= 1e-10 * trace) return v;
    }
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> eig(M);
  return eig.eigenvectors().col(0);  // eigenvalues are sorted ascending
}

// Core DLT on already-normalized projection matrices. Returns homogeneous X' (unit norm).
bool solveDlt(const Matrix34d* projections, const Eigen::Vector2d* pixels, int n_views, Eigen::Vector4d* X) {
  Eigen::Matrix4d AtA = Eigen::Matrix4d::Zero();
  int used = 0;
  for (int v = 0; v < n_views; ++v) {
    const Eigen::Vector2d& uv = pixels[v];
    if (!uv.allFinite()) continue;
    const Matrix34d& P = projections[v];
    for (int r = 0; r < 2; ++r) {
      Eigen::RowVector4d row = uv[r] * P.row(2) - P.row(r);
      const double norm = row.norm();
      if (!(norm > 0)) continue;
      row /= norm;
      AtA.noalias() += row.transpose() * row;
    }
    ++used;
  }
  if (used < 2) return false;
  *X = smallestEigenvector(AtA);
  return X->allFinite();
}
}  // namespace

bool triangulateDlt(const Matrix34d* projections, const Eigen::Vector2d* ideal_pixels, int n_views,
                    Eigen::Vector4d* point_homogeneous) {
  return solveDlt(projections, ideal_pixels, n_views, point_homogeneous);
}

Eigen::Matrix4d worldFromNormalizedFrame(const std::vector<CameraModel>& cameras) {
  std::vector<Eigen::Vector3d> centres;
  for (const auto& c : cameras) centres.push_back(c.centerInWorld());
  return normalizationFromCentres(centres).worldFromNormalized();
}

bool triangulatePoint(const std::vector<Matrix34d>& projections,
                      const std::vector<Eigen::Vector2d>& ideal_pixels, Eigen::Vector3d* point_world) {
  if (projections.size() != ideal_pixels.size())
    throw std::invalid_argument("one pixel per projection matrix needed");
  std::vector<Eigen::Vector3d> centres;
  for (const auto& P : projections) centres.push_back(centreOfProjection(P));
  const WorldNormalization norm = normalizationFromCentres(centres);
  const Eigen::Matrix4d T = norm.worldFromNormalized();
  std::vector<Matrix34d> normalized(projections.size());
  for (size_t i = 0; i < projections.size(); ++i) normalized[i] = projections[i] * T;
  Eigen::Vector4d X;
  if (!solveDlt(normalized.data(), ideal_pixels.data(), static_cast<int>(projections.size()), &X))
    return false;
  if (!(std::abs(X.w()) > 1e-12 * X.head<3>().norm())) return false;  // at infinity
  *point_world = (T * X).hnormalized();
  return point_world->allFinite();
}

TriangulationResult triangulateCameras(const std::vector<CameraModel>& cameras,
                                       const std::vector<RowMatrixX2d>& pixels, bool undistort) {
  const int n_views = static_cast<int>(cameras.size());
  if (static_cast<int>(pixels.size()) != n_views)
    throw std::invalid_argument("one pixel array per camera needed");
  if (n_views < 2) throw std::invalid_argument("triangulation needs at least two cameras");
  const Eigen::Index n_points = pixels[0].rows();
  for (const auto& p : pixels)
    if (p.rows() != n_points) throw std::invalid_argument("every camera needs the same number of pixel rows");

  std::vector<Eigen::Vector3d> centres;
  for (const auto& c : cameras) centres.push_back(c.centerInWorld());
  const WorldNormalization norm = normalizationFromCentres(centres);
  const Eigen::Matrix4d T = norm.worldFromNormalized();
  std::vector<Matrix34d> normalized(n_views);
  for (int v = 0; v < n_views; ++v) normalized[v] = cameras[v].projectionMatrix() * T;

  // Ideal pixels per view.
  std::vector<RowMatrixX2d> ideal(n_views);
  for (int v = 0; v < n_views; ++v) {
    if (undistort) {
      ideal[v].resize(n_points, 2);
      undistortPixels(cameras[v], pixels[v], ideal[v]);
    } else {
      ideal[v] = pixels[v];
    }
  }

  TriangulationResult out;
  out.points.setConstant(n_points, 3, kNaN);
  out.reprojection_error.setConstant(n_points, n_views, kNaN);
  out.in_front.assign(n_points, 0);
  out.valid.assign(n_points, 0);

  std::vector<Eigen::Vector2d> uv(n_views);
  for (Eigen::Index i = 0; i < n_points; ++i) {
    for (int v = 0; v < n_views; ++v) uv[v] = ideal[v].row(i).transpose();
    Eigen::Vector4d Xn;
    if (!solveDlt(normalized.data(), uv.data(), n_views, &Xn)) continue;
    if (!(std::abs(Xn.w()) > 1e-12 * Xn.head<3>().norm())) continue;
    const Eigen::Vector3d X = (T * Xn).hnormalized();
    if (!X.allFinite()) continue;
    out.points.row(i) = X.transpose();
    out.valid[i] = 1;
    bool front = true;
    for (int v = 0; v < n_views; ++v) {
      const Eigen::Vector2d observed = pixels[v].row(i).transpose();
      if (!observed.allFinite()) continue;
      const CameraModel& cam = cameras[v];
      const Eigen::Vector3d pc = cam.R * X + cam.t;
      if (!(pc.z() > 0)) front = false;
      const Eigen::Vector2d xn = pc.hnormalized();
      const Eigen::Vector2d predicted =
          normalizedToPixel(cam.K, undistort ? distortNormalized(xn, cam.dist) : xn);
      out.reprojection_error(i, v) = (predicted - observed).norm();
    }
    out.in_front[i] = front ? 1 : 0;
  }
  return out;
}

}  // namespace assys
