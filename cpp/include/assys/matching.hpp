// Trinocular (and N-view) correspondence of corner points by epipolar lines.
//
// The chapter's section 3.2.2 (after Ayache & Lustman, "Trinocular stereo vision for robotics",
// PAMI 1991): for a corner a of view 1, candidates b in view 2 lie within a tolerance of the
// epipolar line of a; for each candidate, the epipolar lines of a and b meet in view 3 where
// the third corner must be. Generalised here to N >= 3 views and made explicit about the
// cases the chapter leaves open:
//
//  * Every ordered pair of views (i < j) seeds hypotheses (a_i, b_j), so a point hidden in
//    view 1 is still found from views 2, 3, ... Each hypothesis collects, in every other view
//    k, the corner that agrees with both seeds. Hypotheses found from several seeds are merged.
//  * Ill-conditioned intersections: when the two epipolar lines in view k are nearly parallel
//    (|sin angle| < min_sin_angle, which happens when the three camera centres and the point
//    are nearly coplanar, e.g. cameras close to collinear), their intersection is not used: a
//    small pixel error would move it far along the lines. The expected position in view k is
//    then transferred through 3D instead (two-view DLT of a and b, projected into view k),
//    which stays well conditioned as long as views i and j see the point from different
//    directions; a corner must also lie within tolerance of both epipolar lines.
//  * Within one view, a runner-up corner nearly as close as the best one (see the tie rule
//    below) leaves that view unmatched for the hypothesis: ambiguous, not guessed.
//  * Ambiguities between hypotheses are resolved explicitly: hypotheses are taken in order of
//    more views first, then lower cost (RMS point-to-epipolar-line distance over all pairs of
//    matched views, px). A hypothesis is rejected as a tie if another one sharing a corner
//    with it has a cost below max(ratio * cost, cost + margin); both are then dropped.
//
// Inputs are distorted pixels (as detected); they are undistorted with each camera's model.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "assys/camera.hpp"

namespace assys {

struct MatchOptions {
  double tol_px = 2.0;               // max distance to an epipolar line / to the lines' intersection
  double min_sin_angle = 0.25;       // below this (about 14.5 deg) an intersection is ill-conditioned
  double ambiguity_ratio = 1.5;      // a competitor cheaper than ratio * cost ...
  double ambiguity_margin_px = 0.1;  // ... or than cost + margin makes a tie
  int min_views = 3;                 // a match needs at least this many views
};

struct ViewMatch {
  std::vector<int> index;  // one per view: corner index, or -1 where the view has no match
  double cost_px = 0;      // RMS point-to-epipolar-line distance over all pairs of matched views
  int n_views = 0;
};

// Fixed cameras, many frames: precomputes the fundamental matrices of all view pairs.
class ViewMatcher {
 public:
  explicit ViewMatcher(std::vector<CameraModel> cameras);

  // Match the corners of all views. @param corners_distorted  one N_v x 2 array per view.
  std::vector<ViewMatch> match(
      const std::vector<Eigen::Matrix<double, -1, 2, Eigen::RowMajor>>& corners_distorted,
      const MatchOptions& options = {}) const;

  // Same, for corners that are already ideal (undistorted) pixels.
  std::vector<ViewMatch> matchIdeal(
      const std::vector<Eigen::Matrix<double, -1, 2, Eigen::RowMajor>>& corners_ideal,
      const MatchOptions& options = {}) const;

  int numViews() const { return static_cast<int>(cameras_.size()); }
  // F with x_j^T F x_i = 0.
  const Eigen::Matrix3d& fundamental(int i, int j) const { return F_[i * numViews() + j]; }

 private:
  std::vector<CameraModel> cameras_;
  std::vector<Eigen::Matrix3d> F_;  // row-major table n x n; F_[i*n+j] maps view i points to view j lines
  std::vector<Eigen::Matrix<double, 3, 4>> P_normalized_;  // K[R|t] T, T from worldFromNormalizedFrame
};

}  // namespace assys
