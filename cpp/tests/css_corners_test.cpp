// Stage-by-stage tests of the He & Yung CSS corner detector against exact, hand-derived truth.
#include "assys/css_corners.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <numeric>
#include <stdexcept>

namespace {

using assys::CssParams;

std::vector<cv::Point2d> sampledCircle(double radius, int n) {
  std::vector<cv::Point2d> pts;
  for (int i = 0; i < n; ++i) {
    const double t = 2.0 * CV_PI * i / n;
    pts.emplace_back(100.0 + radius * std::cos(t), 100.0 + radius * std::sin(t));
  }
  return pts;
}

// ------------------------------------------------------------ stage 3: kernel and smoothing

TEST(CurveGaussianKernel, ReferenceWidthAndNormalisation) {
  // sigma 3: exp(-k^2/18) > 1e-4 holds up to k = 12 (k = 13 gives 8.4e-5).
  const std::vector<double> g = assys::curveGaussianKernel(3.0, 1e-4);
  ASSERT_EQ(g.size(), 25u);
  EXPECT_NEAR(std::accumulate(g.begin(), g.end(), 0.0), 1.0, 1e-12);
  EXPECT_NEAR(g[12] / g[0], std::exp(144.0 / 18.0), 1e-6 * std::exp(8.0));
  // A tiny sigma still keeps one tap each side, as the reference does.
  EXPECT_EQ(assys::curveGaussianKernel(0.1, 1e-4).size(), 3u);
  EXPECT_THROW(assys::curveGaussianKernel(0.0, 1e-4), std::invalid_argument);
}

TEST(SmoothCurve, StraightLineIsUnchangedAndExtendedByReflection) {
  std::vector<cv::Point> line;
  for (int i = 0; i < 40; ++i) line.emplace_back(3 + 2 * i, 7 + i);
  const std::vector<double> g = assys::curveGaussianKernel(3.0, 1e-4);
  const int w = static_cast<int>(g.size() / 2);
  std::vector<cv::Point2d> s;
  assys::smoothCurve(line.data(), 40, false, g, s);
  ASSERT_EQ(s.size(), 40u + 2 * w);
  // Point reflection continues a straight line exactly, so smoothing changes nothing and the
  // extension points continue the line beyond both ends.
  for (int m = 0; m < static_cast<int>(s.size()); ++m) {
    const int i = m - w;
    EXPECT_NEAR(s[m].x, 3.0 + 2.0 * i, 1e-9) << m;
    EXPECT_NEAR(s[m].y, 7.0 + i, 1e-9) << m;
  }
}

TEST(SmoothCurve, LoopWrapsAndShrinksCircleByKernelCosineSum) {
  // A uniformly sampled circle smoothed by a symmetric kernel stays a circle of radius
  // r * sum_k g_k cos(k * dt): exact truth for the wrap-around.
  const int n = 90;
  const double r = 1000.0;  // integer sampling error of 0.5 px is 5e-4 relative
  std::vector<cv::Point> pts;
  for (const cv::Point2d& p : sampledCircle(r, n))
    pts.emplace_back(static_cast<int>(std::lround(p.x * 1.0)), static_cast<int>(std::lround(p.y)));
  const std::vector<double> g = assys::curveGaussianKernel(3.0, 1e-4);
  const int w = static_cast<int>(g.size() / 2);
  double shrink = 0.0;
  for (int k = -w; k <= w; ++k) shrink += g[k + w] * std::cos(2.0 * CV_PI * k / n);
  std::vector<cv::Point2d> s;
  assys::smoothCurve(pts.data(), n, true, g, s);
  for (int m = 0; m < static_cast<int>(s.size()); ++m) {
    const double radius = std::hypot(s[m].x - 100.0, s[m].y - 100.0);
    EXPECT_NEAR(radius, r * shrink, 0.75) << m;
    // Wrapped extension: index W + i and W + i + n are the same curve point.
    if (m + n < static_cast<int>(s.size())) EXPECT_NEAR(cv::norm(s[m] - s[m + n]), 0.0, 1e-9);
  }
}

// ------------------------------------------------------------ stage 4: curvature

class CircleCurvature : public ::testing::TestWithParam<double> {};

TEST_P(CircleCurvature, IsOneOverRadius) {
  // For x_i = r cos(i dt), central differences applied twice give x' = -r sin sin(dt),
  // x'' = -r cos sin^2(dt), so K = 1/r exactly for any sampling step.
  const double r = GetParam();
  const std::vector<cv::Point2d> circle = sampledCircle(r, static_cast<int>(2 * CV_PI * r));
  std::vector<double> k;
  assys::curveCurvature(circle, 0.0, k);
  ASSERT_EQ(k.size(), circle.size());
  for (size_t i = 2; i + 2 < k.size(); ++i) EXPECT_NEAR(k[i], 1.0 / r, 1e-9 / r) << i;
}

INSTANTIATE_TEST_SUITE_P(Radii, CircleCurvature, ::testing::Values(5.0, 20.0, 87.5, 400.0));

TEST(CurveCurvature, StraightLineIsZeroAndQuantumRoundsUp) {
  std::vector<cv::Point2d> line;
  for (int i = 0; i < 20; ++i) line.emplace_back(i * 0.7, i * -1.3);
  std::vector<double> k;
  assys::curveCurvature(line, 0.01, k);
  for (double v : k) EXPECT_NEAR(v, 0.0, 1e-12);
  // 1/30 = 0.0333.. rounds up to 0.04 with the reference's quantum of 0.01.
  std::vector<cv::Point2d> circle = sampledCircle(30.0, 188);
  assys::curveCurvature(circle, 0.01, k);
  for (size_t i = 2; i + 2 < k.size(); ++i) EXPECT_DOUBLE_EQ(k[i], 0.04);
}

TEST(CurveCurvature, RepeatedPointsHaveNoCurvature) {
  std::vector<cv::Point2d> still(6, cv::Point2d(4.0, 4.0));
  std::vector<double> k;
  assys::curveCurvature(still, 0.01, k);
  for (double v : k) EXPECT_EQ(v, 0.0);
}

// ------------------------------------------------------------ stage 5: extrema and round corners

TEST(CurvatureExtrema, AlternateMinimaAndMaxima) {
  //                         0  1  2  3  4  5  6  7  8  9
  const std::vector<double> k{5, 4, 1, 3, 3, 2, 6, 6, 6, 1};
  // Falls first (ignored until the first rise at 2), plateaus end at their last point,
  // ends on a maximum at 8 so the last index is appended as a minimum.
  std::vector<int> e;
  assys::curvatureExtrema(k, e);
  EXPECT_EQ(e, (std::vector<int>{2, 4, 5, 8, 9}));
  const std::vector<double> rising{1, 2, 3, 4};
  assys::curvatureExtrema(rising, e);
  EXPECT_EQ(e, (std::vector<int>{0}));  // a minimum only: no maximum to test
  const std::vector<double> peak{1, 3, 1, 2};
  assys::curvatureExtrema(peak, e);
  EXPECT_EQ(e, (std::vector<int>{0, 1, 2}));  // ends rising: no trailing maximum
  assys::curvatureExtrema({}, e);
  EXPECT_TRUE(e.empty());
}

TEST(RejectRoundCorners, HandComputedRegionOfSupportMeans) {
  //                         0    1    2    3    4    5    6    7    8
  const std::vector<double> k{0.1, 0.1, 0.9, 0.1, 0.2, 0.3, 0.35, 0.3, 0.2};
  std::vector<int> e;
  assys::curvatureExtrema(k, e);
  ASSERT_EQ(e, (std::vector<int>{1, 2, 3, 6, 8}));
  // Peak 2: support 1..3, mean 1.1/3 = 0.367, 0.9 >= 1.5 * 0.367 -> corner.
  // Peak 6: support 3..8, mean 1.45/6 = 0.242, 0.35 < 1.5 * 0.242 = 0.3625 -> round, rejected.
  std::vector<int> corners;
  assys::rejectRoundCorners(k, e, 1.5, corners);
  EXPECT_EQ(corners, (std::vector<int>{2}));
  // With C = 1.4 the threshold for peak 6 drops to 0.338 and it survives.
  assys::rejectRoundCorners(k, e, 1.4, corners);
  EXPECT_EQ(corners, (std::vector<int>{2, 6}));
}

// ------------------------------------------------------------ stage 6: angle test

std::vector<cv::Point2d> polyline(cv::Point2d a, cv::Point2d corner, cv::Point2d b, int steps) {
  std::vector<cv::Point2d> pts;
  for (int i = 0; i < steps; ++i) pts.push_back(a + (corner - a) * (static_cast<double>(i) / steps));
  for (int i = 0; i <= steps; ++i) pts.push_back(corner + (b - corner) * (static_cast<double>(i) / steps));
  return pts;
}

class PolylineAngle : public ::testing::TestWithParam<double> {};

TEST_P(PolylineAngle, StraightArmsGiveTheExactAngle) {
  const double deg = GetParam();
  const double t = deg * CV_PI / 180.0;
  const cv::Point2d corner(50.0, 40.0);
  const std::vector<cv::Point2d> pts = polyline(corner + cv::Point2d(30.0, 0.0), corner,
                                                corner + 30.0 * cv::Point2d(std::cos(t), std::sin(t)), 20);
  EXPECT_NEAR(assys::cornerAngle(pts.data(), 0, static_cast<int>(pts.size()), 20), deg, 1e-9);
}

INSTANTIATE_TEST_SUITE_P(Angles, PolylineAngle, ::testing::Values(15.0, 60.0, 90.0, 135.0, 161.0, 179.0));

TEST(CornerAngle, CircularArmsUseTheTangentNotTheChord) {
  // Two quarter-circle arms of radius 20 meeting at a cusp at the origin: each arm leaves the
  // cusp along the x axis (tangent), although its chord points at 45 degrees.
  std::vector<cv::Point2d> pts;
  const double r = 20.0;
  for (int i = 20; i > 0; --i) {  // arm 1: centre (0, r), from (r, r) down to the origin
    const double a = -CV_PI / 2 + (CV_PI / 2) * i / 20.0;
    pts.emplace_back(r * std::cos(a), r + r * std::sin(a));
  }
  for (int i = 0; i <= 20; ++i) {  // arm 2: centre (0, -r), from the origin to (r, -r)
    const double a = CV_PI / 2 - (CV_PI / 2) * i / 20.0;
    pts.emplace_back(r * std::cos(a), -r + r * std::sin(a));
  }
  // Both tangents point along +x: the angle is 0, whereas the chords would give 90.
  EXPECT_NEAR(assys::cornerAngle(pts.data(), 0, static_cast<int>(pts.size()), 20), 0.0, 1e-6);
}

TEST(RejectObtuseCorners, RepeatsUntilStable) {
  // A square corner at index 20 and a 170-degree kink at index 40 on a longer straight run.
  std::vector<cv::Point2d> pts;
  for (int i = 0; i <= 20; ++i) pts.emplace_back(i, 0.0);   // 0..20 along +x
  for (int i = 1; i <= 20; ++i) pts.emplace_back(20.0, i);  // 21..40 along +y
  const double t = (90.0 + 10.0) * CV_PI / 180.0;           // turn by 10 degrees
  for (int i = 1; i <= 20; ++i) pts.emplace_back(20.0 + i * std::cos(t), 20.0 + i * std::sin(t));
  std::vector<int> corners{20, 40};
  assys::rejectObtuseCorners(pts, 162.0, corners);
  EXPECT_EQ(corners, (std::vector<int>{20}));
  // With a threshold above 170 degrees the kink is kept.
  corners = {20, 40};
  assys::rejectObtuseCorners(pts, 175.0, corners);
  EXPECT_EQ(corners, (std::vector<int>{20, 40}));
}

// ------------------------------------------------------------ stage 2: tracing

TEST(TraceEdgeCurves, OrdersAPathAndBridgesGaps) {
  cv::Mat edges = cv::Mat::zeros(40, 60, CV_8UC1);
  for (int x = 5; x <= 30; ++x) edges.at<uchar>(10, x) = 255;   // horizontal run
  for (int y = 11; y <= 25; ++y) edges.at<uchar>(y, 30) = 255;  // then down
  edges.at<uchar>(27, 30) = 255;                                // after a 1-pixel gap
  edges.at<uchar>(28, 30) = 255;
  assys::EdgeCurves curves;
  assys::traceEdgeCurves(edges, 1, 0.0, 5.656854249492381, curves);
  ASSERT_EQ(curves.size(), 2);  // gap 1 cannot jump the empty pixel at y = 26
  assys::traceEdgeCurves(edges, 2, 0.0, 5.656854249492381, curves);
  ASSERT_EQ(curves.size(), 1);
  ASSERT_EQ(curves.length(0), 26 + 15 + 2);
  EXPECT_FALSE(curves.closed[0]);
  // Ordered: consecutive points are neighbours (at most the gap apart).
  const cv::Point* p = curves.curve(0);
  for (int i = 1; i < curves.length(0); ++i)
    EXPECT_LE(std::max(std::abs(p[i].x - p[i - 1].x), std::abs(p[i].y - p[i - 1].y)), 2);
  const cv::Point a = p[0], b = p[curves.length(0) - 1];
  EXPECT_TRUE((a == cv::Point(5, 10) && b == cv::Point(30, 28)) ||
              (b == cv::Point(5, 10) && a == cv::Point(30, 28)));
}

TEST(TraceEdgeCurves, LoopsAndMinimumLength) {
  cv::Mat edges = cv::Mat::zeros(60, 60, CV_8UC1);
  cv::rectangle(edges, cv::Rect(10, 10, 30, 20), cv::Scalar(255), 1);     // 96-pixel loop
  cv::line(edges, cv::Point(5, 50), cv::Point(12, 50), cv::Scalar(255));  // 8 pixels
  assys::EdgeCurves curves;
  assys::traceEdgeCurves(edges, 1, 8.0, 5.656854249492381, curves);  // keeps length > 8 only
  ASSERT_EQ(curves.size(), 1);
  EXPECT_EQ(curves.length(0), 96);
  EXPECT_TRUE(curves.closed[0]);
  assys::traceEdgeCurves(edges, 1, 7.0, 5.656854249492381, curves);
  EXPECT_EQ(curves.size(), 2);
}

// ------------------------------------------------------------ whole detector

cv::Mat polygonImage(const std::vector<cv::Point2d>& vertices, cv::Size size) {
  // 16x supersampled fill, area-averaged: pixel centres at integer coordinates.
  const int s = 16;
  cv::Mat big(size.height * s, size.width * s, CV_8UC1, cv::Scalar(40));
  std::vector<cv::Point> pts;
  for (const cv::Point2d& v : vertices)
    pts.emplace_back(static_cast<int>(std::lround((v.x * s + (s - 1) / 2.0) * 16)),
                     static_cast<int>(std::lround((v.y * s + (s - 1) / 2.0) * 16)));
  cv::fillPoly(big, std::vector<std::vector<cv::Point>>{pts}, cv::Scalar(200), cv::LINE_8, 4);
  cv::Mat small;
  cv::resize(big, small, size, 0, 0, cv::INTER_AREA);
  return small;
}

double nearest(const std::vector<cv::Point2d>& pts, const cv::Point2d& q) {
  double best = 1e300;
  for (const cv::Point2d& p : pts) best = std::min(best, cv::norm(p - q));
  return best;
}

TEST(DetectCornersCss, RotatedSquareFindsItsFourVertices) {
  const double a = 20.0 * CV_PI / 180.0;
  std::vector<cv::Point2d> v;
  for (int i = 0; i < 4; ++i) {
    const double t = a + i * CV_PI / 2;
    v.emplace_back(100.0 + 50.0 * std::cos(t), 90.0 + 50.0 * std::sin(t));
  }
  const cv::Mat img = polygonImage(v, cv::Size(200, 180));
  const std::vector<cv::Point2d> corners = assys::detectCornersCss(img);
  ASSERT_EQ(corners.size(), 4u);
  for (const cv::Point2d& c : corners) EXPECT_LT(nearest(v, c), 2.0);
  CssParams sub;
  sub.subpixel = true;
  const std::vector<cv::Point2d> refined = assys::detectCornersCss(img, sub);
  ASSERT_EQ(refined.size(), 4u);
  for (const cv::Point2d& c : refined) EXPECT_LT(nearest(v, c), 0.5);
}

TEST(DetectCornersCss, RoiReportsFullImageCoordinates) {
  const std::vector<cv::Point2d> v{{60, 50}, {150, 55}, {140, 130}, {70, 120}};
  const cv::Mat img = polygonImage(v, cv::Size(220, 180));
  const std::vector<cv::Point2d> corners = assys::detectCornersCss(img, {}, cv::Rect(40, 30, 130, 120));
  ASSERT_EQ(corners.size(), 4u);
  for (const cv::Point2d& c : corners) EXPECT_LT(nearest(v, c), 2.0);
}

TEST(DetectCornersCss, FlatEmptyAndBadInput) {
  EXPECT_TRUE(assys::detectCornersCss(cv::Mat(50, 50, CV_8UC1, cv::Scalar(77))).empty());
  EXPECT_TRUE(assys::detectCornersCss(cv::Mat()).empty());
  EXPECT_THROW(assys::detectCornersCss(cv::Mat(10, 10, CV_32FC1, cv::Scalar(0))), std::invalid_argument);
  EXPECT_THROW(assys::detectCornersCss(cv::Mat(10, 10, CV_8UC2, cv::Scalar(0))), std::invalid_argument);
  EXPECT_THROW(assys::detectCornersCss(cv::Mat(10, 10, CV_8UC1), {}, cv::Rect(5, 5, 10, 10)),
               std::invalid_argument);
  CssParams bad;
  bad.sigma = -1.0;
  EXPECT_THROW(assys::detectCornersCss(cv::Mat(10, 10, CV_8UC1), bad), std::invalid_argument);
}

// ------------------------------------------------------------ sub-pixel stage

struct TracedImage {
  cv::Mat dx, dy;
  assys::EdgeCurves curves;
};

TracedImage traceImage(const cv::Mat& img) {
  // The gradients exactly as stage 1 makes them (total smoothing sqrt 2).
  TracedImage t;
  cv::Mat smoothed, edges;
  cv::GaussianBlur(img, smoothed, cv::Size(9, 9), std::sqrt(1.5), std::sqrt(1.5), cv::BORDER_REPLICATE);
  cv::Sobel(smoothed, t.dx, CV_16S, 1, 0, 3, 1.0, 0.0, cv::BORDER_REPLICATE);
  cv::Sobel(smoothed, t.dy, CV_16S, 0, 1, 3, 1.0, 0.0, cv::BORDER_REPLICATE);
  assys::detectEdgesCss(img, CssParams(), edges);
  assys::traceEdgeCurves(edges, 1, 10.0, 5.656854249492381, t.curves);
  return t;
}

TEST(RefineCornerByEdgeLines, IntersectsTheArmsAtTheTrueVertex) {
  const std::vector<cv::Point2d> v{{40.3, 50.7}, {150.2, 38.9}, {128.6, 140.1}};
  const TracedImage t = traceImage(polygonImage(v, cv::Size(190, 180)));
  ASSERT_EQ(t.curves.size(), 1);
  const CssParams params;
  const std::vector<double> kernel = assys::curveGaussianKernel(params.sigma, params.gaussian_die_off);
  assys::CurveWorkspace work;
  std::vector<int> idx;
  const int n = t.curves.length(0);
  assys::detectCurveCorners(t.curves.curve(0), n, true, kernel, params, work, idx);
  ASSERT_EQ(idx.size(), 3u);
  for (size_t k = 0; k < idx.size(); ++k) {
    const int back = (idx[k] - idx[(k + 2) % 3] + n) % n;
    const int ahead = (idx[(k + 1) % 3] - idx[k] + n) % n;
    cv::Point2d refined;
    ASSERT_TRUE(assys::refineCornerByEdgeLines(t.curves.curve(0), n, true, idx[k], back, ahead, t.dx, t.dy,
                                               params, refined));
    const cv::Point pixel = t.curves.curve(0)[idx[k]];
    EXPECT_LT(nearest(v, refined), 0.25) << "pixel corner " << pixel;
    EXPECT_LT(nearest(v, refined), nearest(v, cv::Point2d(pixel)));
  }
}

TEST(RefineCornerByEdgeLines, RefusesCurvedArms) {
  cv::Mat img(160, 160, CV_8UC1, cv::Scalar(40));
  cv::circle(img, cv::Point(80, 80), 30, cv::Scalar(200), -1, cv::LINE_AA);
  const TracedImage t = traceImage(img);
  ASSERT_EQ(t.curves.size(), 1);
  const int n = t.curves.length(0);
  cv::Point2d refined(-1.0, -1.0);
  CssParams params;
  params.subpixel_max_residual = 0.1;
  // A radius-30 arc deviates 16^2 / (8 * 30) ~ 1 px from its chord over 16 points.
  EXPECT_FALSE(assys::refineCornerByEdgeLines(t.curves.curve(0), n, true, 10, n / 2, n / 2, t.dx, t.dy,
                                              params, refined));
  EXPECT_EQ(refined, cv::Point2d(-1.0, -1.0));
  // Too short an arm: the neighbouring corner 5 points away leaves fewer than 4 points.
  params.subpixel_max_residual = 10.0;
  EXPECT_FALSE(
      assys::refineCornerByEdgeLines(t.curves.curve(0), n, true, 10, 5, n / 2, t.dx, t.dy, params, refined));
}

TEST(DetectCornersFromEdges, MatchesTheFullDetectorWithoutSubpixel) {
  const std::vector<cv::Point2d> v{{30, 40}, {170, 30}, {160, 150}, {90, 110}, {40, 140}};
  const cv::Mat img = polygonImage(v, cv::Size(200, 180));
  cv::Mat edges;
  assys::detectEdgesCss(img, CssParams(), edges);
  EXPECT_EQ(assys::detectCornersFromEdges(edges), assys::detectCornersCss(img));
  EXPECT_EQ(assys::detectCornersFromEdges(edges).size(), 5u);
}

TEST(CssParams, DefaultsAreTheReference) {
  const CssParams p;
  EXPECT_DOUBLE_EQ(p.canny_sigma, std::sqrt(2.0));
  EXPECT_DOUBLE_EQ(p.canny_high, 0.35);
  EXPECT_DOUBLE_EQ(p.canny_low, 0.0);
  EXPECT_EQ(p.gap_size, 1);
  EXPECT_DOUBLE_EQ(p.sigma, 3.0);
  EXPECT_DOUBLE_EQ(p.round_corner_ratio, 1.5);
  EXPECT_DOUBLE_EQ(p.max_corner_angle, 162.0);
  EXPECT_DOUBLE_EQ(p.loop_end_distance * p.loop_end_distance, 32.0);
  EXPECT_TRUE(p.endpoints);
  EXPECT_FALSE(p.t_junctions);
  EXPECT_FALSE(p.subpixel);
  EXPECT_NO_THROW(p.validate());
}

}  // namespace
