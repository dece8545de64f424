// Curvature-scale-space corner detector with adaptive threshold and dynamic region of support.
//
// He, X. C. & Yung, N. H. C., "Curvature scale space corner detector with adaptive threshold and
// dynamic region of support", Proc. 17th ICPR, vol. 2, pp. 791-794, 2004; journal version
// "Corner detector based on global and local curvature properties", Optical Engineering 47(5),
// 057008, 2008. The stages below follow the authors' MATLAB reference `corner.m`; every place
// where this implementation deviates from it is marked "Deviation" and explained in
// docs/corners.md.
//
// Conventions: pixel coordinates (x right, y down), origin at the centre of the top-left pixel of
// the full image. Curves are ordered pixel chains of the edge map.
#pragma once

#include <opencv2/core.hpp>

#include <string>
#include <vector>

namespace assys {

// Every parameter of the detector; the defaults are those of the MATLAB reference.
struct CssParams {
  // Stage 1, edges: total Gaussian smoothing scale of the gradient (px), and Canny's hysteresis
  // thresholds as fractions of the maximum gradient magnitude of the (ROI) image.
  // [sqrt(2), 0.35, 0]
  double canny_sigma = 1.4142135623730951;
  double canny_high = 0.35;
  double canny_low = 0.0;
  // Beyond the reference: the low threshold is at least the gradient magnitude below which this
  // fraction of the pixels lie (the noise floor); 0 gives the reference's behaviour.
  double canny_low_percentile = 0.7;
  // Stage 2, curves: gaps of up to gap_size pixels are bridged [1]; curves with at most
  // (rows + cols) * min_curve_length_ratio points are dropped [1/25]; a curve whose ends are at
  // most loop_end_distance apart is a closed loop [sqrt(32) px].
  int gap_size = 1;
  double min_curve_length_ratio = 1.0 / 25.0;
  double loop_end_distance = 5.656854249492381;
  // Stage 3, smoothing: Gaussian of scale sigma (in curve points) [3], cut where it falls below
  // gaussian_die_off [1e-4].
  double sigma = 3.0;
  double gaussian_die_off = 1e-4;
  // Stage 4, curvature rounded up to a multiple of curvature_quantum (0 disables) [0.01 1/px].
  double curvature_quantum = 0.01;
  // Stage 5, round-corner rejection: a maximum must reach round_corner_ratio times the mean
  // curvature of its region of support [C = 1.5].
  double round_corner_ratio = 1.5;
  // Stage 6, angle test: reject corners whose angle exceeds max_corner_angle degrees [162].
  double max_corner_angle = 162.0;
  // Stage 7, end points of open curves farther than endpoint_min_distance px from every corner
  // are corners too [on, 5 px]. Deviation: an end within 3 px of another curve (a junction its
  // weak branch stopped short of) is moved to that curve's nearest pixel first.
  bool endpoints = true;
  double endpoint_min_distance = 5.0;
  // Option (off by default): T-junction refinement after Awrangjeb & Lu: an open-curve end lying
  // within t_junction_radius px of another curve is a T-junction corner and replaces the
  // corners within endpoint_min_distance of it.
  bool t_junctions = false;
  double t_junction_radius = 2.0;
  // Beyond the reference (off by default): sub-pixel refinement of the curvature corners (end
  // points and junctions stay on their pixels). First choice: intersect the straight lines fitted
  // to subpixel_arm_length contour points on each arm (skipping the subpixel_arm_skip points
  // next to the corner, which the image blur rounds off), each point moved to its sub-pixel edge
  // position; an arm whose RMS distance to its line exceeds subpixel_max_residual px is not
  // straight and the line fit is not used (subpixel_arm_length 0 never uses it). Fallback:
  // cv::cornerSubPix on the unsmoothed image in a (2 * subpixel_half_window + 1)^2 window whose
  // central (2 * subpixel_zero_zone + 1)^2 pixels are ignored. A refinement moving a corner
  // farther than subpixel_max_shift px is discarded and the pixel position kept.
  bool subpixel = false;
  int subpixel_arm_length = 16;
  int subpixel_arm_skip = 3;
  double subpixel_max_residual = 0.5;
  int subpixel_half_window = 5;
  int subpixel_zero_zone = 1;
  double subpixel_max_shift = 3.0;

  // Throws std::invalid_argument naming the first offending field.
  void validate() const;
  std::string toString() const;
};

// Ordered edge curves in flat storage: curve i is points[begin[i] .. begin[i + 1]).
struct EdgeCurves {
  std::vector<cv::Point> points;      // pixel positions (x, y) in the edge map
  std::vector<int> begin;             // size num_curves + 1
  std::vector<unsigned char> closed;  // 1 when the curve is a closed loop

  int size() const { return begin.empty() ? 0 : static_cast<int>(begin.size()) - 1; }
  int length(int i) const { return begin[i + 1] - begin[i]; }
  const cv::Point* curve(int i) const { return points.data() + begin[i]; }
};

// Stage 1: binary edge map (CV_8U, 0/255, same size as grey) of a CV_8UC1 image: Gaussian
// smoothing of sqrt(canny_sigma^2 - 0.5) then 3x3 Sobel (together about canny_sigma), thresholds
// canny_low/high times the maximum L2 gradient magnitude, cv::Canny on the precomputed gradients. A flat
// image gives an all-zero map. Deviation: Gaussian + Sobel instead of MATLAB's derivative-of-Gaussian
// filters.
void detectEdgesCss(const cv::Mat& grey, const CssParams& params, cv::Mat& edges);

// Stage 2: trace a binary edge map (CV_8U, nonzero = edge) into ordered curves. From the first
// unvisited edge pixel in row-major order, walk to the nearest unvisited pixel within gap_size
// (Chebyshev) until none is left, then from the start in the other direction. Curves with at most
// min_length points are dropped; ends at most loop_end_distance apart mark a loop.
// Deviation: row-major scan (the reference scans column-major); this is the reference applied to
// the transposed image.
void traceEdgeCurves(const cv::Mat& edges, int gap_size, double min_length, double loop_end_distance,
                     EdgeCurves& curves);

// Stage 3: normalised Gaussian kernel of scale sigma, half-width W = largest k in 1..30 with
// exp(-k^2 / (2 sigma^2)) > die_off (at least 1); returns the 2W + 1 taps.
std::vector<double> curveGaussianKernel(double sigma, double die_off);

// Stage 3: smooth curve points[0..n) with the kernel (2W + 1 taps) and return n + 2W smoothed
// points: index W + i is curve point i, the W points on each side continue the curve (wrapped for
// loops, point-reflected at the ends of open curves).
// Deviation: the reference convolves the W-extended curve with zero padding, which corrupts the
// first and last W smoothed points; here the curve is extended by 2W so every output is a full
// convolution.
void smoothCurve(const cv::Point* points, int n, bool closed, const std::vector<double>& kernel,
                 std::vector<cv::Point2d>& smoothed);

// Stage 4: curvature K = |x'y'' - x''y'| / (x'^2 + y'^2)^1.5 of a smoothed curve, derivatives by
// central differences (one-sided at the ends, applied twice as MATLAB's gradient), rounded up to
// a multiple of quantum when quantum > 0. Units 1/px. Output size = input size.
void curveCurvature(const std::vector<cv::Point2d>& smoothed, double quantum, std::vector<double>& curvature);

// Stage 5: alternating extrema of K as in the reference: [min, max, min, ..., max, min] with the
// first entry the first point where K starts rising, the last forced to the final index when the
// sequence would end on a maximum. Odd positions (1, 3, ...) are maxima.
void curvatureExtrema(const std::vector<double>& curvature, std::vector<int>& extrema);

// Stage 5: keep the maxima whose curvature is at least ratio times the mean curvature over their
// region of support (from the lowest point towards the previous minimum to the lowest point
// towards the next minimum). Returns indices into curvature, in order.
void rejectRoundCorners(const std::vector<double>& curvature, const std::vector<int>& extrema, double ratio,
                        std::vector<int>& corners);

// Stage 6: angle (degrees, 0..180) at curve[center] between the tangents of the two arms
// curve[center..begin] and curve[center..end - 1], each tangent from the circle through three
// points of the arm (first, middle, last; first, 1/3, 2/3 when the arm closes on itself; the
// chord when they are collinear or the arm has at most 3 points).
// Deviation: the angle between the tangent vectors (0..180) instead of the raw difference of
// their directions, which the reference lets exceed 360 degrees.
double cornerAngle(const cv::Point2d* curve, int begin, int end, int center);

// Stage 6: remove corners whose angle (dynamic region of support from the previous to the next
// surviving corner, or the curve ends) exceeds max_angle_deg; repeat until nothing changes.
void rejectObtuseCorners(const std::vector<cv::Point2d>& smoothed, double max_angle_deg,
                         std::vector<int>& corners);

// Stages 3-6 for one curve: indices (0..n-1, ascending) of its corner points. Work buffers are
// passed in so that no allocation happens per curve once they have grown.
struct CurveWorkspace {
  std::vector<cv::Point2d> smoothed;
  std::vector<double> curvature;
  std::vector<int> extrema;
  std::vector<int> corners;
};
void detectCurveCorners(const cv::Point* points, int n, bool closed, const std::vector<double>& kernel,
                        const CssParams& params, CurveWorkspace& work, std::vector<int>& corner_indices);

// Sub-pixel stage (beyond the reference): refine corner curve[index] of a curve of n points by
// intersecting lines fitted to its two arms, at most back_limit / ahead_limit points long (the
// distance to the neighbouring corners). dx, dy: CV_16SC1 Sobel gradients of the edge stage,
// used to move each arm point across the edge to the gradient-magnitude peak (parabola fit).
// Returns false (refined untouched) when an arm is shorter than 4 points, not straight
// (subpixel_max_residual) or the arms are within 10 degrees of parallel.
bool refineCornerByEdgeLines(const cv::Point* curve, int n, bool closed, int index, int back_limit,
                             int ahead_limit, const cv::Mat& dx, const cv::Mat& dy, const CssParams& params,
                             cv::Point2d& refined);

// The whole detector. image: CV_8UC1 grey or CV_8UC3 BGR. roi: window searched, in full-image
// pixels (an empty Rect means the whole image); it must lie inside the image. Returns corners
// (x, y) in full-image pixel coordinates: curvature corners curve by curve, then end points.
// Empty or flat images give no corners. Throws std::invalid_argument on a bad image type, ROI or
// parameter.
std::vector<cv::Point2d> detectCornersCss(const cv::Mat& image, const CssParams& params = {},
                                          const cv::Rect& roi = cv::Rect());

// Stages 2-7 on a given edge map (CV_8UC1, nonzero = edge), without sub-pixel refinement (which
// needs the image): corners in edge-map pixels. The part of the detector after Canny, exposed
// for benchmarks and for callers with their own edge detector.
std::vector<cv::Point2d> detectCornersFromEdges(const cv::Mat& edges, const CssParams& params = {});

}  // namespace assys
