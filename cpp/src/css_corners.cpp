// He & Yung curvature-scale-space corners: edge map, curve tracing, curvature stages, assembly.
#include "assys/css_corners.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>
#include <stdexcept>

namespace assys {

namespace {

void require(bool ok, const std::string& message) {
  if (!ok) throw std::invalid_argument("CssParams: " + message);
}

bool finite(double v) { return std::isfinite(v); }

}  // namespace

void CssParams::validate() const {
  require(finite(canny_sigma) && canny_sigma >= 0.0 && canny_sigma <= 10.0,
          "canny_sigma must be in [0, 10] px, got " + std::to_string(canny_sigma));
  require(
      finite(canny_high) && canny_high > 0.0 && canny_high <= 1.0,
      "canny_high must be in (0, 1] (fraction of the maximum gradient), got " + std::to_string(canny_high));
  require(finite(canny_low) && canny_low >= 0.0 && canny_low <= canny_high,
          "canny_low must be in [0, canny_high], got " + std::to_string(canny_low));
  require(finite(canny_low_percentile) && canny_low_percentile >= 0.0 && canny_low_percentile < 1.0,
          "canny_low_percentile must be in [0, 1), got " + std::to_string(canny_low_percentile));
  require(gap_size >= 1 && gap_size <= 10, "gap_size must be in [1, 10] px, got " + std::to_string(gap_size));
  require(finite(min_curve_length_ratio) && min_curve_length_ratio >= 0.0 && min_curve_length_ratio < 1.0,
          "min_curve_length_ratio must be in [0, 1), got " + std::to_string(min_curve_length_ratio));
  require(finite(loop_end_distance) && loop_end_distance >= 0.0,
          "loop_end_distance must be >= 0 px, got " + std::to_string(loop_end_distance));
  require(finite(sigma) && sigma > 0.0 && sigma <= 30.0,
          "sigma must be in (0, 30] curve points, got " + std::to_string(sigma));
  require(finite(gaussian_die_off) && gaussian_die_off > 0.0 && gaussian_die_off < 1.0,
          "gaussian_die_off must be in (0, 1), got " + std::to_string(gaussian_die_off));
  require(finite(curvature_quantum) && curvature_quantum >= 0.0 && curvature_quantum < 1.0,
          "curvature_quantum must be in [0, 1) 1/px, got " + std::to_string(curvature_quantum));
  require(finite(round_corner_ratio) && round_corner_ratio >= 0.0,
          "round_corner_ratio must be >= 0, got " + std::to_string(round_corner_ratio));
  require(finite(max_corner_angle) && max_corner_angle > 0.0 && max_corner_angle <= 180.0,
          "max_corner_angle must be in (0, 180] degrees, got " + std::to_string(max_corner_angle));
  require(finite(endpoint_min_distance) && endpoint_min_distance >= 0.0,
          "endpoint_min_distance must be >= 0 px, got " + std::to_string(endpoint_min_distance));
  require(finite(t_junction_radius) && t_junction_radius >= 1.0 && t_junction_radius <= 10.0,
          "t_junction_radius must be in [1, 10] px, got " + std::to_string(t_junction_radius));
  require(subpixel_half_window >= 1 && subpixel_half_window <= 20,
          "subpixel_half_window must be in [1, 20] px, got " + std::to_string(subpixel_half_window));
  require(subpixel_arm_length == 0 || (subpixel_arm_length >= 4 && subpixel_arm_length <= 100),
          "subpixel_arm_length must be 0 (off) or in [4, 100] points, got " +
              std::to_string(subpixel_arm_length));
  require(subpixel_arm_skip >= 0 && subpixel_arm_skip <= 20,
          "subpixel_arm_skip must be in [0, 20] points, got " + std::to_string(subpixel_arm_skip));
  require(finite(subpixel_max_residual) && subpixel_max_residual > 0.0,
          "subpixel_max_residual must be > 0 px, got " + std::to_string(subpixel_max_residual));
  require(
      subpixel_zero_zone >= 0 && subpixel_zero_zone < subpixel_half_window,
      "subpixel_zero_zone must be in [0, subpixel_half_window), got " + std::to_string(subpixel_zero_zone));
  require(finite(subpixel_max_shift) && subpixel_max_shift > 0.0,
          "subpixel_max_shift must be > 0 px, got " + std::to_string(subpixel_max_shift));
}

std::string CssParams::toString() const {
  std::ostringstream s;
  s << "CssParams(canny_sigma=" << canny_sigma << ", canny_high=" << canny_high << ", canny_low=" << canny_low
    << ", canny_low_percentile=" << canny_low_percentile << ", gap_size=" << gap_size
    << ", min_curve_length_ratio=" << min_curve_length_ratio << ", loop_end_distance=" << loop_end_distance
    << ", sigma=" << sigma << ", gaussian_die_off=" << gaussian_die_off
    << ", curvature_quantum=" << curvature_quantum << ", round_corner_ratio=" << round_corner_ratio
    << ", max_corner_angle=" << max_corner_angle << ", endpoints=" << (endpoints ? "True" : "False")
    << ", endpoint_min_distance=" << endpoint_min_distance
    << ", t_junctions=" << (t_junctions ? "True" : "False") << ", t_junction_radius=" << t_junction_radius
    << ", subpixel=" << (subpixel ? "True" : "False") << ", subpixel_arm_length=" << subpixel_arm_length
    << ", subpixel_arm_skip=" << subpixel_arm_skip << ", subpixel_max_residual=" << subpixel_max_residual
    << ", subpixel_half_window=" << subpixel_half_window << ", subpixel_zero_zone=" << subpixel_zero_zone
    << ", subpixel_max_shift=" << subpixel_max_shift << ")";
  return s.str();
}

// ---------------------------------------------------------------- stage 1: edges

namespace {

void edgesWithGradient(const cv::Mat& grey, const CssParams& params, cv::Mat& edges, cv::Mat& dx,
                       cv::Mat& dy) {
  cv::Mat smoothed;
  CV_Assert(grey.type() == CV_8UC1);
  // canny_sigma is the total smoothing scale of MATLAB's derivative-of-Gaussian filters; the
  // 3x3 Sobel's [1 2 1]/4 already contributes a variance of 0.5 px^2 across the derivative.
  const double gauss_sigma = std::sqrt(std::max(0.0, params.canny_sigma * params.canny_sigma - 0.5));
  if (gauss_sigma > 0.0) {
    const int radius = std::max(1, static_cast<int>(std::ceil(3.0 * gauss_sigma)));
    cv::GaussianBlur(grey, smoothed, cv::Size(2 * radius + 1, 2 * radius + 1), gauss_sigma, gauss_sigma,
                     cv::BORDER_REPLICATE);
  } else {
    smoothed = grey;
  }
  cv::Sobel(smoothed, dx, CV_16S, 1, 0, 3, 1.0, 0.0, cv::BORDER_REPLICATE);
  cv::Sobel(smoothed, dy, CV_16S, 0, 1, 3, 1.0, 0.0, cv::BORDER_REPLICATE);
  // MATLAB's edge() normalises the magnitude by its maximum; the thresholds are fractions of it.
  // Squared magnitudes of every 8th pixel of every 4th row (staggered) also give the noise floor
  // (an order statistic of the magnitude histogram) for the low threshold.
  int max_sq = 0;
  thread_local std::vector<int> sample;
  sample.clear();
  for (int r = 0; r < dx.rows; ++r) {
    const short* gx = dx.ptr<short>(r);
    const short* gy = dy.ptr<short>(r);
    int row_max = 0;
    for (int c = 0; c < dx.cols; ++c) {
      const int sq = gx[c] * gx[c] + gy[c] * gy[c];
      row_max = sq > row_max ? sq : row_max;
    }
    max_sq = std::max(max_sq, row_max);
    if (r % 4 == 0)
      for (int c = (r / 4) % 8; c < dx.cols; c += 8) sample.push_back(gx[c] * gx[c] + gy[c] * gy[c]);
  }
  if (max_sq == 0) {
    edges = cv::Mat::zeros(grey.size(), CV_8UC1);
    return;
  }
  const double max_magnitude = std::sqrt(static_cast<double>(max_sq));
  double low = params.canny_low * max_magnitude;
  const double high = params.canny_high * max_magnitude;
  if (params.canny_low_percentile > 0.0 && !sample.empty()) {
    // Deviation: the reference's low threshold 0 lets every gradient ridge connected to a strong
    // edge through, which floods textured regions with spurs (and makes Canny 5x slower).
    const size_t k =
        std::min(sample.size() - 1, static_cast<size_t>(params.canny_low_percentile * sample.size()));
    std::nth_element(sample.begin(), sample.begin() + k, sample.end());
    low = std::max(low, std::min(high, std::sqrt(static_cast<double>(sample[k]))));
  }
  // The (dx, dy) overload reuses the gradients. (With a low threshold near 0, both overloads of
  // OpenCV 4.6's Canny are about 5x slower: see deviation 2 in docs/corners.md.)
  cv::Canny(dx, dy, edges, low, high, true);
}

}  // namespace

void detectEdgesCss(const cv::Mat& grey, const CssParams& params, cv::Mat& edges) {
  if (grey.type() != CV_8UC1) throw std::invalid_argument("detectEdgesCss: image must be CV_8UC1");
  params.validate();
  cv::Mat dx, dy;
  edgesWithGradient(grey, params, edges, dx, dy);
}

// ---------------------------------------------------------------- stage 2: curves

void traceEdgeCurves(const cv::Mat& edges, int gap_size, double min_length, double loop_end_distance,
                     EdgeCurves& curves) {
  if (edges.type() != CV_8UC1) throw std::invalid_argument("traceEdgeCurves: edges must be CV_8UC1");
  if (gap_size < 1) throw std::invalid_argument("traceEdgeCurves: gap_size must be >= 1");
  curves.points.clear();
  curves.begin.assign(1, 0);
  curves.closed.clear();
  const int g = gap_size;
  const int rows = edges.rows;
  const int cols = edges.cols;
  if (rows == 0 || cols == 0) return;
  // A zero border of width g so that every search window stays inside the map.
  const long stride = cols + 2 * g;
  std::vector<unsigned char> map(static_cast<size_t>(rows + 2 * g) * stride, 0);
  for (int r = 0; r < rows; ++r) {
    const unsigned char* src = edges.ptr<unsigned char>(r);
    unsigned char* dst = map.data() + (r + g) * stride + g;
    for (int c = 0; c < cols; ++c) dst[c] = src[c] != 0;
  }
  // Search order: nearest first, ties in scan order of the window (the reference's find + min).
  struct Offset {
    long linear;
    int d2;
  };
  std::vector<Offset> offsets;
  for (int dy = -g; dy <= g; ++dy)
    for (int dx = -g; dx <= g; ++dx)
      if (dx != 0 || dy != 0) offsets.push_back({dy * stride + dx, dx * dx + dy * dy});
  std::stable_sort(offsets.begin(), offsets.end(),
                   [](const Offset& a, const Offset& b) { return a.d2 < b.d2; });

  auto toPoint = [&](long pos) {
    return cv::Point(static_cast<int>(pos % stride) - g, static_cast<int>(pos / stride) - g);
  };
  unsigned char* m = map.data();
  auto walk = [&](long pos, std::vector<cv::Point>& chain) {
    for (;;) {
      long next = -1;
      for (const Offset& o : offsets) {
        if (m[pos + o.linear]) {
          next = pos + o.linear;
          break;
        }
      }
      if (next < 0) return;
      m[next] = 0;
      chain.push_back(toPoint(next));
      pos = next;
    }
  };

  std::vector<cv::Point> forward, backward;
  forward.reserve(1024);
  backward.reserve(1024);
  const double loop_sq = loop_end_distance * loop_end_distance + 1e-9;
  const size_t total = map.size();
  size_t cursor = 0;
  while (cursor < total) {
    const void* hit = std::memchr(m + cursor, 1, total - cursor);
    if (hit == nullptr) break;
    const long start = static_cast<const unsigned char*>(hit) - m;
    cursor = static_cast<size_t>(start) + 1;
    m[start] = 0;
    forward.clear();
    backward.clear();
    forward.push_back(toPoint(start));
    walk(start, forward);
    walk(start, backward);
    const size_t n = forward.size() + backward.size();
    if (static_cast<double>(n) <= min_length) continue;
    curves.points.insert(curves.points.end(), backward.rbegin(), backward.rend());
    curves.points.insert(curves.points.end(), forward.begin(), forward.end());
    curves.begin.push_back(static_cast<int>(curves.points.size()));
    const cv::Point a = curves.points[curves.begin[curves.begin.size() - 2]];
    const cv::Point b = curves.points.back();
    const double d2 = static_cast<double>((a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y));
    curves.closed.push_back(d2 <= loop_sq ? 1 : 0);
  }
}

// ---------------------------------------------------------------- stage 3: smoothing

std::vector<double> curveGaussianKernel(double sigma, double die_off) {
  if (!(sigma > 0.0)) throw std::invalid_argument("curveGaussianKernel: sigma must be > 0");
  const double two_ssq = 2.0 * sigma * sigma;
  int width = 0;
  for (int k = 1; k <= 30; ++k)
    if (std::exp(-(k * k) / two_ssq) > die_off) width = k;
  width = std::max(width, 1);
  std::vector<double> kernel(2 * width + 1);
  double sum = 0.0;
  for (int t = -width; t <= width; ++t) sum += kernel[t + width] = std::exp(-(t * t) / two_ssq);
  for (double& v : kernel) v /= sum;
  return kernel;
}

void smoothCurve(const cv::Point* points, int n, bool closed, const std::vector<double>& kernel,
                 std::vector<cv::Point2d>& smoothed) {
  const int w = static_cast<int>(kernel.size() / 2);
  smoothed.resize(static_cast<size_t>(n + 2 * w));
  if (n <= 0) return;
  // Raw curve extended by 2W on each side: raw index j in [-2W, n + 2W).
  thread_local std::vector<cv::Point2d> extended;
  extended.resize(static_cast<size_t>(n + 4 * w));
  const cv::Point2d first(points[0]);
  const cv::Point2d last(points[n - 1]);
  for (int j = -2 * w; j < n + 2 * w; ++j) {
    cv::Point2d p;
    if (j >= 0 && j < n) {
      p = cv::Point2d(points[j]);
    } else if (closed) {
      p = cv::Point2d(points[((j % n) + n) % n]);
    } else if (j < 0) {
      p = 2.0 * first - cv::Point2d(points[std::min(-j, n - 1)]);
    } else {
      p = 2.0 * last - cv::Point2d(points[std::max(n - 1 - (j - (n - 1)), 0)]);
    }
    extended[j + 2 * w] = p;
  }
  const double* g = kernel.data();
  const int taps = static_cast<int>(kernel.size());
  for (int m = 0; m < n + 2 * w; ++m) {
    // smoothed[m] is raw index m - W; its window starts at raw m - 2W = extended[m].
    const cv::Point2d* e = extended.data() + m;
    double sx = 0.0, sy = 0.0;
    for (int t = 0; t < taps; ++t) {
      sx += g[t] * e[t].x;
      sy += g[t] * e[t].y;
    }
    smoothed[m] = cv::Point2d(sx, sy);
  }
}

// ---------------------------------------------------------------- stage 4: curvature

void curveCurvature(const std::vector<cv::Point2d>& smoothed, double quantum,
                    std::vector<double>& curvature) {
  const int n = static_cast<int>(smoothed.size());
  curvature.assign(static_cast<size_t>(n), 0.0);
  if (n < 2) return;
  thread_local std::vector<cv::Point2d> d1, d2;
  d1.resize(n);
  d2.resize(n);
  auto gradient = [n](const std::vector<cv::Point2d>& f, std::vector<cv::Point2d>& df) {
    df[0] = f[1] - f[0];
    for (int i = 1; i < n - 1; ++i) df[i] = 0.5 * (f[i + 1] - f[i - 1]);
    df[n - 1] = f[n - 1] - f[n - 2];
  };
  gradient(smoothed, d1);
  gradient(d1, d2);
  const double inv_quantum = quantum > 0.0 ? 1.0 / quantum : 0.0;
  for (int i = 0; i < n; ++i) {
    const double speed_sq = d1[i].x * d1[i].x + d1[i].y * d1[i].y;
    if (speed_sq <= 0.0) continue;  // no tangent (repeated points): no curvature
    double k = std::abs(d1[i].x * d2[i].y - d2[i].x * d1[i].y) / (speed_sq * std::sqrt(speed_sq));
    // The tolerance keeps rounding noise (1e-16 on a straight line) from rounding up to a
    // whole quantum.
    if (quantum > 0.0) k = std::ceil(k * inv_quantum - 1e-9) / inv_quantum;
    curvature[i] = k;
  }
}

// ---------------------------------------------------------------- stage 5: extrema

void curvatureExtrema(const std::vector<double>& curvature, std::vector<int>& extrema) {
  extrema.clear();
  const int n = static_cast<int>(curvature.size());
  if (n == 0) return;
  double search = 1.0;  // +1: looking for the next rise (a minimum), -1: the next fall (a maximum)
  for (int j = 0; j + 1 < n; ++j) {
    if ((curvature[j + 1] - curvature[j]) * search > 0.0) {
      extrema.push_back(j);
      search = -search;
    }
  }
  if (extrema.size() % 2 == 0) extrema.push_back(n - 1);
}

void rejectRoundCorners(const std::vector<double>& curvature, const std::vector<int>& extrema, double ratio,
                        std::vector<int>& corners) {
  corners.clear();
  const int count = static_cast<int>(extrema.size());
  for (int j = 1; j + 1 < count; j += 2) {
    const int peak = extrema[j];
    // Region of support: from the peak down to the lowest curvature on each side (the point
    // closest to the peak when the minimum is a plateau).
    int lo = peak;
    for (int i = peak - 1; i >= extrema[j - 1]; --i)
      if (curvature[i] < curvature[lo]) lo = i;
    int hi = peak;
    for (int i = peak + 1; i <= extrema[j + 1]; ++i)
      if (curvature[i] < curvature[hi]) hi = i;
    double sum = 0.0;
    for (int i = lo; i <= hi; ++i) sum += curvature[i];
    const double mean = sum / (hi - lo + 1);
    if (curvature[peak] >= ratio * mean) corners.push_back(peak);
  }
}

// ---------------------------------------------------------------- stage 6: angle test

namespace {

// Tangent at the first point of an arm given by accessor at(0..len-1).
template <class At>
cv::Point2d armTangent(At at, int len) {
  const cv::Point2d p1 = at(0);
  const cv::Point2d pl = at(len - 1);
  if (len <= 3) return pl - p1;
  cv::Point2d p2, p3;
  if (p1 != pl) {
    p2 = at((len + 1) / 2 - 1);  // MATLAB ceil(L/2), 1-based
    p3 = pl;
  } else {
    p2 = at((len + 2) / 3 - 1);      // ceil(L/3)
    p3 = at((2 * len + 2) / 3 - 1);  // ceil(2L/3)
  }
  const double cross = (p1.x - p2.x) * (p1.y - p3.y) - (p1.x - p3.x) * (p1.y - p2.y);
  if (std::abs(cross) < 1e-8) return pl - p1;  // straight arm: the chord
  // Centre of the circle through p1, p2, p3.
  const double a1 = p1.x * p1.x + p1.y * p1.y;
  const double a2 = p2.x * p2.x + p2.y * p2.y;
  const double a3 = p3.x * p3.x + p3.y * p3.y;
  const double d = 2.0 * (p1.x * (p2.y - p3.y) + p2.x * (p3.y - p1.y) + p3.x * (p1.y - p2.y));
  const cv::Point2d centre((a1 * (p2.y - p3.y) + a2 * (p3.y - p1.y) + a3 * (p1.y - p2.y)) / d,
                           (a1 * (p3.x - p2.x) + a2 * (p1.x - p3.x) + a3 * (p2.x - p1.x)) / d);
  const cv::Point2d radius = centre - p1;
  const cv::Point2d adjacent = p2 - p1;
  // Perpendicular to the radius, turned towards the next arm point.
  const double side = radius.x * adjacent.y - radius.y * adjacent.x;
  if (side > 0.0) return cv::Point2d(-radius.y, radius.x);
  if (side < 0.0) return cv::Point2d(radius.y, -radius.x);
  return radius;
}

}  // namespace

double cornerAngle(const cv::Point2d* curve, int begin, int end, int center) {
  const cv::Point2d back = armTangent([&](int i) { return curve[center - i]; }, center - begin + 1);
  const cv::Point2d ahead = armTangent([&](int i) { return curve[center + i]; }, end - center);
  const double cross = back.x * ahead.y - back.y * ahead.x;
  const double dot = back.x * ahead.x + back.y * ahead.y;
  if (cross == 0.0 && dot == 0.0) return 0.0;  // a degenerate arm: no evidence against the corner
  return std::atan2(std::abs(cross), dot) * (180.0 / CV_PI);
}

void rejectObtuseCorners(const std::vector<cv::Point2d>& smoothed, double max_angle_deg,
                         std::vector<int>& corners) {
  const int size = static_cast<int>(smoothed.size());
  thread_local std::vector<unsigned char> keep;
  for (;;) {
    const int n = static_cast<int>(corners.size());
    if (n == 0) return;
    keep.assign(static_cast<size_t>(n), 1);
    bool removed = false;
    for (int j = 0; j < n; ++j) {
      const int begin = j == 0 ? 0 : corners[j - 1];
      const int end = j == n - 1 ? size : corners[j + 1] + 1;
      if (cornerAngle(smoothed.data(), begin, end, corners[j]) > max_angle_deg) {
        keep[j] = 0;
        removed = true;
      }
    }
    if (!removed) return;
    int out = 0;
    for (int j = 0; j < n; ++j)
      if (keep[j]) corners[out++] = corners[j];
    corners.resize(out);
  }
}

void detectCurveCorners(const cv::Point* points, int n, bool closed, const std::vector<double>& kernel,
                        const CssParams& params, CurveWorkspace& work, std::vector<int>& corner_indices) {
  corner_indices.clear();
  const int w = static_cast<int>(kernel.size() / 2);
  if (n <= w) return;  // the reference skips curves not longer than the kernel half-width
  smoothCurve(points, n, closed, kernel, work.smoothed);
  curveCurvature(work.smoothed, params.curvature_quantum, work.curvature);
  curvatureExtrema(work.curvature, work.extrema);
  rejectRoundCorners(work.curvature, work.extrema, params.round_corner_ratio, work.corners);
  rejectObtuseCorners(work.smoothed, params.max_corner_angle, work.corners);
  for (int c : work.corners)
    if (c >= w && c < w + n) corner_indices.push_back(c - w);
}

// ---------------------------------------------------------------- assembly

namespace {

double squaredDistance(const cv::Point2d& a, const cv::Point2d& b) {
  const cv::Point2d d = a - b;
  return d.x * d.x + d.y * d.y;
}

bool fartherThan(const std::vector<cv::Point2d>& corners, const cv::Point2d& p, double dist_sq) {
  for (const cv::Point2d& c : corners)
    if (squaredDistance(c, p) <= dist_sq) return false;
  return true;
}

// How far an open curve's end may stop short of the edge it runs into (px); see
// snapEndToJunction.
constexpr double kJunctionSnapRadius = 3.0;

// Awrangjeb & Lu style T-junctions: open-curve ends touching another curve (or a far part of
// their own curve). Returns the junction points in ROI pixels.
std::vector<cv::Point2d> findTJunctions(const EdgeCurves& curves, cv::Size size, int gap, double radius) {
  std::vector<cv::Point2d> junctions;
  cv::Mat index(size, CV_32SC1, cv::Scalar(-1));
  for (int i = 0; i < static_cast<int>(curves.points.size()); ++i) index.at<int>(curves.points[i]) = i;
  const int r = static_cast<int>(std::floor(radius));
  const double r_sq = radius * radius + 1e-9;
  const int min_separation = 2 * (r + gap) + 1;
  for (int c = 0; c < curves.size(); ++c) {
    if (curves.closed[c]) continue;
    const int ends[2] = {curves.begin[c], curves.begin[c + 1] - 1};
    for (int e : ends) {
      const cv::Point p = curves.points[e];
      bool touches = false;
      for (int dy = -r; dy <= r && !touches; ++dy) {
        for (int dx = -r; dx <= r && !touches; ++dx) {
          const cv::Point q(p.x + dx, p.y + dy);
          if (q.x < 0 || q.y < 0 || q.x >= size.width || q.y >= size.height) continue;
          if (dx * dx + dy * dy > r_sq) continue;
          const int other = index.at<int>(q);
          if (other < 0) continue;
          const bool same_curve = other >= curves.begin[c] && other < curves.begin[c + 1];
          touches = !same_curve || std::abs(other - e) > min_separation;
        }
      }
      if (touches) junctions.emplace_back(p.x, p.y);
    }
  }
  return junctions;
}

// Deviation (Stage 7): where an open curve ends next to another edge curve (a Y- or T-junction
// whose weaker branch Canny broke off a pixel or two short of the stronger edges), the corner is
// the pixel of the other curve nearest to the end, not the end itself: the end lies on the weak
// branch, up to kJunctionSnapRadius px short of the junction. index maps each pixel to its
// position in curves.points (-1 for none).
// Returns the position in curves.points of the corner pixel (e itself when no curve is near).
int snapEndToJunction(const EdgeCurves& curves, const cv::Mat& index, int c, int e, int gap) {
  const cv::Point p = curves.points[e];
  const int r = static_cast<int>(std::floor(kJunctionSnapRadius));
  const int min_separation = 2 * (r + gap) + 1;  // as for T-junctions: not the end's own stretch
  double best_sq = kJunctionSnapRadius * kJunctionSnapRadius + 1e-9;
  int best = e;
  for (int dy = -r; dy <= r; ++dy) {
    for (int dx = -r; dx <= r; ++dx) {
      const cv::Point q(p.x + dx, p.y + dy);
      if (q.x < 0 || q.y < 0 || q.x >= index.cols || q.y >= index.rows) continue;
      const double d_sq = dx * dx + dy * dy;
      if (d_sq >= best_sq) continue;
      const int other = index.at<int>(q);
      if (other < 0) continue;
      const bool same_curve = other >= curves.begin[c] && other < curves.begin[c + 1];
      if (same_curve && std::abs(other - e) <= min_separation) continue;
      best_sq = d_sq;
      best = other;
    }
  }
  return best;
}

}  // namespace

namespace {
std::vector<cv::Point2d> cornersFromEdges(const cv::Mat& edges, const CssParams& params,
                                          const cv::Mat* grey_image, const cv::Mat* dx_image,
                                          const cv::Mat* dy_image);
}  // namespace

std::vector<cv::Point2d> detectCornersCss(const cv::Mat& image, const CssParams& params,
                                          const cv::Rect& roi) {
  params.validate();
  if (image.empty()) return {};
  if (image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3))
    throw std::invalid_argument(
        "detectCornersCss: image must be 8-bit grey (CV_8UC1) or BGR "
        "(CV_8UC3), got type " +
        std::to_string(image.type()));
  cv::Rect window(0, 0, image.cols, image.rows);
  if (roi != cv::Rect()) {
    if (roi.width <= 0 || roi.height <= 0 || roi.x < 0 || roi.y < 0 || roi.x + roi.width > image.cols ||
        roi.y + roi.height > image.rows) {
      std::ostringstream s;
      s << "detectCornersCss: roi (x=" << roi.x << ", y=" << roi.y << ", width=" << roi.width
        << ", height=" << roi.height << ") must have a positive size and lie inside the " << image.cols << "x"
        << image.rows << " image";
      throw std::invalid_argument(s.str());
    }
    window = roi;
  }
  cv::Mat grey;
  if (image.channels() == 3)
    cv::cvtColor(image(window), grey, cv::COLOR_BGR2GRAY);
  else
    grey = image(window);

  cv::Mat edges, dx, dy;
  edgesWithGradient(grey, params, edges, dx, dy);
  std::vector<cv::Point2d> corners = cornersFromEdges(edges, params, &grey, &dx, &dy);
  for (cv::Point2d& p : corners) p += cv::Point2d(window.x, window.y);
  return corners;
}

std::vector<cv::Point2d> detectCornersFromEdges(const cv::Mat& edges, const CssParams& params) {
  params.validate();
  if (edges.empty()) return {};
  if (edges.type() != CV_8UC1) throw std::invalid_argument("detectCornersFromEdges: edges must be CV_8UC1");
  return cornersFromEdges(edges, params, nullptr, nullptr, nullptr);
}

namespace {

// Stages 2-7 on an edge map; sub-pixel refinement only when the image and gradients are given.
std::vector<cv::Point2d> cornersFromEdges(const cv::Mat& edges, const CssParams& params,
                                          const cv::Mat* grey_image, const cv::Mat* dx_image,
                                          const cv::Mat* dy_image) {
  const cv::Size size = edges.size();
  EdgeCurves curves;
  traceEdgeCurves(edges, params.gap_size, (size.height + size.width) * params.min_curve_length_ratio,
                  params.loop_end_distance, curves);

  const std::vector<double> kernel = curveGaussianKernel(params.sigma, params.gaussian_die_off);
  CurveWorkspace work;
  std::vector<int> indices;
  std::vector<cv::Point2d> corners;  // ROI pixels
  struct Origin {
    int curve, index, back_limit, ahead_limit;
  };
  std::vector<Origin> origins;  // of each curvature corner, for the sub-pixel stage
  for (int c = 0; c < curves.size(); ++c) {
    const cv::Point* pts = curves.curve(c);
    const int n = curves.length(c);
    const bool closed = curves.closed[c] != 0;
    detectCurveCorners(pts, n, closed, kernel, params, work, indices);
    const int count = static_cast<int>(indices.size());
    for (int k = 0; k < count; ++k) {
      const int i = indices[k];
      corners.emplace_back(pts[i].x, pts[i].y);
      // Arms end at the neighbouring corners (around the loop for closed curves).
      int back = k > 0 ? i - indices[k - 1] : (closed && count > 1 ? i + n - indices[count - 1] : i);
      int ahead = k + 1 < count ? indices[k + 1] - i : (closed && count > 1 ? indices[0] + n - i : n - 1 - i);
      if (closed && count == 1) back = ahead = n / 2;
      origins.push_back({c, i, back, ahead});
    }
  }
  // Only curvature corners are refined; junctions and end points stay on their pixels.
  size_t refinable = corners.size();
  const double end_sq = params.endpoint_min_distance * params.endpoint_min_distance;
  if (params.t_junctions) {
    const std::vector<cv::Point2d> junctions =
        findTJunctions(curves, size, params.gap_size, params.t_junction_radius);
    // A junction is the better-located corner: it replaces the curvature corners near it.
    auto nearJunction = [&](const cv::Point2d& p) {
      for (const cv::Point2d& j : junctions)
        if (squaredDistance(p, j) <= end_sq) return true;
      return false;
    };
    corners.erase(std::remove_if(corners.begin(), corners.end(), nearJunction), corners.end());
    refinable = corners.size();
    for (const cv::Point2d& j : junctions)
      if (fartherThan(corners, j, end_sq)) corners.push_back(j);
  }
  if (params.endpoints) {
    // Deviation: the reference adds no end point when no curvature corner was found at all.
    cv::Mat index(size, CV_32SC1, cv::Scalar(-1));
    for (int i = 0; i < static_cast<int>(curves.points.size()); ++i) index.at<int>(curves.points[i]) = i;
    for (int c = 0; c < curves.size(); ++c) {
      if (curves.closed[c]) continue;
      for (int e : {curves.begin[c], curves.begin[c + 1] - 1}) {
        const int at = snapEndToJunction(curves, index, c, e, params.gap_size);
        const cv::Point p = curves.points[at];
        const cv::Point2d q(p.x, p.y);
        if (fartherThan(corners, q, end_sq)) corners.push_back(q);
      }
    }
  }

  if (params.subpixel && refinable > 0 && grey_image != nullptr) {
    const cv::Mat& grey = *grey_image;
    const cv::Mat& dx = *dx_image;
    const cv::Mat& dy = *dy_image;
    const double max_sq = params.subpixel_max_shift * params.subpixel_max_shift;
    std::vector<size_t> fallback;
    for (size_t i = 0; i < refinable; ++i) {
      // After T-junction pruning corners[i] may no longer be origins[i]: find it by position.
      size_t o = i;
      if (params.t_junctions) {
        o = origins.size();
        for (size_t k = 0; k < origins.size(); ++k) {
          const cv::Point q = curves.curve(origins[k].curve)[origins[k].index];
          if (q.x == corners[i].x && q.y == corners[i].y) {
            o = k;
            break;
          }
        }
        if (o == origins.size()) continue;
      }
      const Origin& org = origins[o];
      cv::Point2d refined;
      if (params.subpixel_arm_length > 0 &&
          refineCornerByEdgeLines(curves.curve(org.curve), curves.length(org.curve),
                                  curves.closed[org.curve] != 0, org.index, org.back_limit, org.ahead_limit,
                                  dx, dy, params, refined) &&
          squaredDistance(refined, corners[i]) <= max_sq) {
        corners[i] = refined;
      } else {
        fallback.push_back(i);
      }
    }
    const int window_side = 2 * params.subpixel_half_window + 5;  // cv::cornerSubPix's minimum
    if (!fallback.empty() && grey.cols >= window_side && grey.rows >= window_side) {
      std::vector<cv::Point2f> refined;
      for (size_t i : fallback) refined.emplace_back(corners[i]);
      const int hw = params.subpixel_half_window;
      // On the unsmoothed image: smoothing rounds the corner and pulls the estimate inwards.
      const int zero_zone = params.subpixel_zero_zone > 0 ? params.subpixel_zero_zone : -1;
      cv::cornerSubPix(grey, refined, cv::Size(hw, hw), cv::Size(zero_zone, zero_zone),
                       cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01));
      for (size_t k = 0; k < fallback.size(); ++k) {
        const cv::Point2d r(refined[k].x, refined[k].y);
        cv::Point2d& corner = corners[fallback[k]];
        if (finite(r.x) && finite(r.y) && squaredDistance(r, corner) <= max_sq) corner = r;
      }
    }
  }
  return corners;
}

}  // namespace

}  // namespace assys
