// Numerics of the camera model, epipolar geometry and triangulation against exact synthetic data.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "assys/camera.hpp"
#include "assys/epipolar.hpp"
#include "assys/triangulation.hpp"
#include "testing/synthetic_rig.hpp"

namespace {

std::vector<assys::CameraModel> triangleRig(bool distorted) {
  return assys::testing::cameraTriangle(distorted);
}

TEST(Distortion, RoundTripEverywhereInImage) {
  const auto cam = triangleRig(true)[0];
  double worst = 0;
  for (double v = 0; v <= 479; v += 7) {
    for (double u = 0; u <= 639; u += 7) {
      Eigen::Matrix<double, 1, 2, Eigen::RowMajor> d(u, v), ideal, back;
      ASSERT_EQ(assys::undistortPixels(cam, d, ideal), 0) << u << "," << v;
      assys::distortPixels(cam, ideal, back);
      worst = std::max(worst, (back - d).norm());
    }
  }
  EXPECT_LT(worst, 1e-6);
}

TEST(Distortion, ZeroCoefficientsAreIdentity) {
  assys::Distortion none;
  const Eigen::Vector2d p(0.3, -0.2);
  EXPECT_EQ(assys::distortNormalized(p, none), p);
  Eigen::Vector2d q;
  ASSERT_TRUE(assys::undistortNormalized(p, none, &q));
  EXPECT_EQ(q, p);
}

TEST(Projection, MatrixAgreesWithModelWithoutDistortion) {
  const auto cam = triangleRig(false)[1];
  const Eigen::Matrix<double, 3, 4> P = cam.projectionMatrix();
  assys::RowMatrixX3d X(1, 3);
  X << 850, 120, 400;
  assys::RowMatrixX2d uv(1, 2);
  assys::projectPoints(cam, X, uv);
  const Eigen::Vector2d expected = (P * X.row(0).transpose().homogeneous()).hnormalized();
  EXPECT_NEAR((uv.row(0).transpose() - expected).norm(), 0.0, 1e-9);
}

TEST(Projection, SkewAndPixelMappingRoundTrip) {
  auto cam = triangleRig(false)[1];
  cam.K(0, 1) = 2.5;  // skewed pixel axes
  assys::RowMatrixX3d X(1, 3);
  X << 1010, -140, 320;
  assys::RowMatrixX2d uv(1, 2);
  assys::projectPoints(cam, X, uv);
  const Eigen::Vector2d expected =
      (cam.projectionMatrix() * X.row(0).transpose().homogeneous()).hnormalized();
  EXPECT_NEAR((uv.row(0).transpose() - expected).norm(), 0.0, 1e-9);
  const Eigen::Vector2d xy = assys::pixelToNormalized(cam.K, expected);
  EXPECT_NEAR((assys::normalizedToPixel(cam.K, xy) - expected).norm(), 0.0, 1e-12);
}

TEST(Projection, BehindCameraIsNaN) {
  const auto cam = triangleRig(false)[0];
  assys::RowMatrixX3d X(1, 3);
  X << 900, 0, 5000;  // above the ceiling cameras
  assys::RowMatrixX2d uv(1, 2);
  assys::projectPoints(cam, X, uv);
  EXPECT_TRUE(std::isnan(uv(0, 0)));
}

TEST(Decompose, RecoversKRt) {
  const auto cam = triangleRig(false)[2];
  Eigen::Matrix3d K, R;
  Eigen::Vector3d t;
  ASSERT_TRUE(assys::decomposeProjectionMatrix(-3.7 * cam.projectionMatrix(), &K, &R, &t));
  EXPECT_LT((K - cam.K).norm(), 1e-9);
  EXPECT_LT((R - cam.R).norm(), 1e-12);
  EXPECT_LT((t - cam.t).norm(), 1e-8);
}

TEST(Decompose, SingularFails) {
  Eigen::Matrix<double, 3, 4> P = Eigen::Matrix<double, 3, 4>::Zero();
  Eigen::Matrix3d K, R;
  Eigen::Vector3d t;
  EXPECT_FALSE(assys::decomposeProjectionMatrix(P, &K, &R, &t));
}

TEST(Epipolar, CrossProductMatrixIsSkew) {
  const Eigen::Vector3d t(1, -2, 3), v(0.5, 4, -1);
  const Eigen::Matrix3d S = assys::crossProductMatrix(t);
  EXPECT_LT((S + S.transpose()).norm(), 1e-15);
  EXPECT_LT((S * v - t.cross(v)).norm(), 1e-12);
}

TEST(Epipolar, TrueMatchesLieOnLines) {
  const auto cams = triangleRig(false);
  const Eigen::Matrix3d F = assys::fundamentalFromCameras(cams[0], cams[1]);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ux(500, 1300), uy(-400, 400), uz(0, 600);
  for (int i = 0; i < 100; ++i) {
    assys::RowMatrixX3d X(1, 3);
    X << ux(rng), uy(rng), uz(rng);
    assys::RowMatrixX2d a(1, 2), b(1, 2);
    assys::projectPoints(cams[0], X, a);
    assys::projectPoints(cams[1], X, b);
    const Eigen::Vector3d line = assys::epipolarLine(F, a.row(0).transpose());
    EXPECT_NEAR(assys::pointLineDistance(line, b.row(0).transpose()), 0.0, 1e-7);
  }
}

TEST(Epipolar, ParallelLinesRefuseIntersection) {
  Eigen::Vector2d p;
  double s;
  EXPECT_FALSE(assys::intersectLines({1, 0, -3}, {1, 0, -5}, &p, &s));
  EXPECT_NEAR(s, 0.0, 1e-15);
  ASSERT_TRUE(assys::intersectLines({1, 0, -3}, {0, 1, -4}, &p, &s));
  EXPECT_NEAR(p.x(), 3.0, 1e-12);
  EXPECT_NEAR(p.y(), 4.0, 1e-12);
  EXPECT_NEAR(s, 1.0, 1e-12);
}

TEST(Triangulation, ExactThreeViewsWithDistortion) {
  const auto cams = triangleRig(true);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ux(600, 1200), uy(-300, 300), uz(0, 500);
  const int n = 200;
  assys::RowMatrixX3d X(n, 3);
  for (int i = 0; i < n; ++i) X.row(i) << ux(rng), uy(rng), uz(rng);
  std::vector<assys::RowMatrixX2d> pixels(3, assys::RowMatrixX2d(n, 2));
  for (int v = 0; v < 3; ++v) assys::projectPoints(cams[v], X, pixels[v]);
  pixels[2].row(5).setConstant(NAN);  // point 5 seen by two views only
  const auto r = assys::triangulateCameras(cams, pixels, true);
  for (int i = 0; i < n; ++i) {
    ASSERT_TRUE(r.valid[i]);
    EXPECT_TRUE(r.in_front[i]);
    EXPECT_LT((r.points.row(i) - X.row(i)).norm(), 1e-6) << i;
  }
  EXPECT_TRUE(std::isnan(r.reprojection_error(5, 2)));
  EXPECT_LT(r.reprojection_error(5, 0), 1e-6);
}

TEST(Triangulation, OneViewIsInvalid) {
  const auto cams = triangleRig(false);
  std::vector<assys::RowMatrixX2d> pixels(3, assys::RowMatrixX2d::Constant(1, 2, NAN));
  pixels[0] << 320, 240;
  const auto r = assys::triangulateCameras(cams, pixels, false);
  EXPECT_FALSE(r.valid[0]);
  EXPECT_TRUE(std::isnan(r.points(0, 0)));
}

TEST(Triangulation, BehindCameraIsFlagged) {
  const auto cams = triangleRig(false);
  // A point above the cameras projects (with the sign flip of the pinhole) onto valid-looking
  // pixels; the solver recovers it and must flag it as behind.
  const Eigen::Vector3d X(900, 50, 4000);
  std::vector<assys::RowMatrixX2d> pixels(3, assys::RowMatrixX2d(1, 2));
  for (int v = 0; v < 3; ++v)
    pixels[v].row(0) = (cams[v].projectionMatrix() * X.homogeneous()).hnormalized().transpose();
  const auto r = assys::triangulateCameras(cams, pixels, false);
  ASSERT_TRUE(r.valid[0]);
  EXPECT_FALSE(r.in_front[0]);
  EXPECT_LT((r.points.row(0).transpose() - X).norm(), 1e-6);
}

}  // namespace
