// Sub-pixel corner positions from the corner's own contour: sub-pixel edge points on each arm,
// a straight line through each arm, their intersection. Beyond He & Yung (see docs/corners.md).
#include <cmath>

#include "assys/css_corners.hpp"

namespace assys {

namespace {

double magnitudeAt(const cv::Mat& dx, const cv::Mat& dy, int x, int y) {
  x = std::min(std::max(x, 0), dx.cols - 1);
  y = std::min(std::max(y, 0), dx.rows - 1);
  const double gx = dx.at<short>(y, x);
  const double gy = dy.at<short>(y, x);
  return std::sqrt(gx * gx + gy * gy);
}

double bilinearMagnitude(const cv::Mat& dx, const cv::Mat& dy, const cv::Point2d& p) {
  const int x0 = static_cast<int>(std::floor(p.x));
  const int y0 = static_cast<int>(std::floor(p.y));
  const double fx = p.x - x0;
  const double fy = p.y - y0;
  return (1 - fy) * ((1 - fx) * magnitudeAt(dx, dy, x0, y0) + fx * magnitudeAt(dx, dy, x0 + 1, y0)) +
         fy * ((1 - fx) * magnitudeAt(dx, dy, x0, y0 + 1) + fx * magnitudeAt(dx, dy, x0 + 1, y0 + 1));
}

// The edge pixel moved along its gradient to the peak of a parabola through the magnitude one
// pixel before, at and one pixel after it (at most half a pixel).
cv::Point2d subpixelEdgePoint(const cv::Mat& dx, const cv::Mat& dy, const cv::Point& q) {
  const double gx = dx.at<short>(q), gy = dy.at<short>(q);
  const double norm = std::sqrt(gx * gx + gy * gy);
  const cv::Point2d p(q.x, q.y);
  if (norm == 0.0) return p;
  const cv::Point2d dir(gx / norm, gy / norm);
  const double before = bilinearMagnitude(dx, dy, p - dir);
  const double after = bilinearMagnitude(dx, dy, p + dir);
  const double curvature = before - 2.0 * norm + after;
  if (!(curvature < 0.0)) return p;  // not a ridge across the edge
  const double offset = std::max(-0.5, std::min(0.5, 0.5 * (before - after) / curvature));
  return p + offset * dir;
}

struct Line {
  cv::Point2d point, direction;
  double rms;
};

Line fitLine(const std::vector<cv::Point2d>& pts) {
  cv::Point2d mean(0, 0);
  for (const cv::Point2d& p : pts) mean += p;
  mean *= 1.0 / pts.size();
  double sxx = 0, sxy = 0, syy = 0;
  for (const cv::Point2d& p : pts) {
    const cv::Point2d d = p - mean;
    sxx += d.x * d.x;
    sxy += d.x * d.y;
    syy += d.y * d.y;
  }
  // Principal axis of the 2x2 scatter matrix; the smaller eigenvalue is the squared residual sum.
  const double angle = 0.5 * std::atan2(2.0 * sxy, sxx - syy);
  const cv::Point2d dir(std::cos(angle), std::sin(angle));
  const double half_trace = 0.5 * (sxx + syy);
  const double spread = std::sqrt(0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy);
  const double residual = std::max(0.0, half_trace - spread);
  return {mean, dir, std::sqrt(residual / pts.size())};
}

}  // namespace

bool refineCornerByEdgeLines(const cv::Point* curve, int n, bool closed, int index, int back_limit,
                             int ahead_limit, const cv::Mat& dx, const cv::Mat& dy, const CssParams& params,
                             cv::Point2d& refined) {
  if (n <= 0 || index < 0 || index >= n || dx.type() != CV_16SC1 || dy.type() != CV_16SC1) return false;
  thread_local std::vector<cv::Point2d> arm;
  Line lines[2];
  for (int side = 0; side < 2; ++side) {
    const int step = side == 0 ? -1 : 1;
    // Stop short of the neighbouring corner so that an arm never bends round it.
    const int limit = (side == 0 ? back_limit : ahead_limit) - params.subpixel_arm_skip;
    const int last = std::min(params.subpixel_arm_skip + params.subpixel_arm_length - 1, limit);
    arm.clear();
    for (int k = params.subpixel_arm_skip; k <= last; ++k) {
      int j = index + step * k;
      if (closed) {
        if (k >= n / 2) break;
        j = ((j % n) + n) % n;
      } else if (j < 0 || j >= n) {
        break;
      }
      const cv::Point q = curve[j];
      if (q.x < 0 || q.y < 0 || q.x >= dx.cols || q.y >= dx.rows) return false;
      arm.push_back(subpixelEdgePoint(dx, dy, q));
    }
    if (arm.size() < 4) return false;
    lines[side] = fitLine(arm);
    if (lines[side].rms > params.subpixel_max_residual) return false;
  }
  const cv::Point2d d1 = lines[0].direction, d2 = lines[1].direction;
  const double cross = d1.x * d2.y - d1.y * d2.x;
  if (std::abs(cross) < std::sin(10.0 * CV_PI / 180.0)) return false;
  // point1 + t d1 = point2 + u d2  ->  t = ((point2 - point1) x d2) / (d1 x d2)
  const cv::Point2d w = lines[1].point - lines[0].point;
  const double t = (w.x * d2.y - w.y * d2.x) / cross;
  refined = lines[0].point + t * d1;
  return std::isfinite(refined.x) && std::isfinite(refined.y);
}

}  // namespace assys
