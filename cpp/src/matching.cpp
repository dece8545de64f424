#include "assys/matching.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "assys/epipolar.hpp"
#include "assys/triangulation.hpp"

namespace assys {

namespace {
using RowMatrixX2d = Eigen::Matrix<double, -1, 2, Eigen::RowMajor>;
using RowMatrixX3d = Eigen::Matrix<double, -1, 3, Eigen::RowMajor>;

double rmsCost(const std::vector<int>& index, const std::vector<RowMatrixX2d>& pts,
               const std::vector<Eigen::Matrix3d>& F, int n) {
  double sum = 0;
  int terms = 0;
  for (int p = 0; p < n; ++p) {
    if (index[p] < 0) continue;
    for (int q = 0; q < n; ++q) {
      if (q == p || index[q] < 0) continue;
      const Eigen::Vector3d line = epipolarLine(F[p * n + q], pts[p].row(index[p]).transpose());
      const double d = pointLineDistance(line, pts[q].row(index[q]).transpose());
      sum += d * d;
      ++terms;
    }
  }
  return terms ? std::sqrt(sum / terms) : 0.0;
}

// True if the two matches give different corners to some view where both are matched.
bool conflict(const ViewMatch& a, const ViewMatch& b) {
  for (size_t v = 0; v < a.index.size(); ++v)
    if (a.index[v] >= 0 && b.index[v] >= 0 && a.index[v] != b.index[v]) return true;
  return false;
}

bool shareCorner(const ViewMatch& a, const ViewMatch& b) {
  for (size_t v = 0; v < a.index.size(); ++v)
    if (a.index[v] >= 0 && a.index[v] == b.index[v]) return true;
  return false;
}
}  // namespace

ViewMatcher::ViewMatcher(std::vector<CameraModel> cameras) : cameras_(std::move(cameras)) {
  const int n = numViews();
  F_.assign(static_cast<size_t>(n * n), Eigen::Matrix3d::Zero());
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      if (i != j) F_[i * n + j] = fundamentalFromCameras(cameras_[i], cameras_[j]);
  const Eigen::Matrix4d T = worldFromNormalizedFrame(cameras_);
  for (const auto& c : cameras_) P_normalized_.push_back(c.projectionMatrix() * T);
}

std::vector<ViewMatch> ViewMatcher::match(const std::vector<RowMatrixX2d>& corners_distorted,
                                          const MatchOptions& options) const {
  if (static_cast<int>(corners_distorted.size()) != numViews())
    throw std::invalid_argument("one corner array per camera needed");
  std::vector<RowMatrixX2d> ideal(corners_distorted.size());
  for (size_t v = 0; v < corners_distorted.size(); ++v) {
    ideal[v].resize(corners_distorted[v].rows(), 2);
    undistortPixels(cameras_[v], corners_distorted[v], ideal[v]);
  }
  return matchIdeal(ideal, options);
}

std::vector<ViewMatch> ViewMatcher::matchIdeal(const std::vector<RowMatrixX2d>& pts,
                                               const MatchOptions& o) const {
  const int n = numViews();
  if (static_cast<int>(pts.size()) != n) throw std::invalid_argument("one corner array per camera needed");
  if (!(o.tol_px > 0)) throw std::invalid_argument("tol_px must be > 0");
  if (o.min_views < 2) throw std::invalid_argument("min_views must be >= 2");

  // Epipolar lines of every corner of view i in every other view j.
  std::vector<RowMatrixX3d> lines(static_cast<size_t>(n * n));
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      if (i != j) {
        lines[i * n + j].resize(pts[i].rows(), 3);
        computeEpipolarLines(F_[i * n + j], pts[i], lines[i * n + j]);
      }

  const double tol = o.tol_px;
  std::vector<ViewMatch> hypotheses;
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      const RowMatrixX3d& lij = lines[i * n + j];
      for (Eigen::Index a = 0; a < pts[i].rows(); ++a) {
        const Eigen::Vector3d line_a = lij.row(a).transpose();
        if (!line_a.allFinite()) continue;
        for (Eigen::Index b = 0; b < pts[j].rows(); ++b) {
          if (std::abs(pointLineDistance(line_a, pts[j].row(b).transpose())) >= tol) continue;
          ViewMatch h;
          h.index.assign(n, -1);
          h.index[i] = static_cast<int>(a);
          h.index[j] = static_cast<int>(b);
          int count = 2;
          bool have_transfer = false;
          Eigen::Vector4d X_ab;  // the seed pair's 3D point (normalized frame), for transfer
          for (int k = 0; k < n; ++k) {
            if (k == i || k == j) continue;
            const Eigen::Vector3d l1 = lines[i * n + k].row(a).transpose();
            const Eigen::Vector3d l2 = lines[j * n + k].row(b).transpose();
            if (!l1.allFinite() || !l2.allFinite()) continue;
            Eigen::Vector2d x;
            double sin_angle;
            const bool conditioned = intersectLines(l1, l2, &x, &sin_angle, o.min_sin_angle);
            if (!conditioned) {
              if (!have_transfer) {
                const Matrix34d seedP[2] = {P_normalized_[i], P_normalized_[j]};
                const Eigen::Vector2d seedX[2] = {pts[i].row(a).transpose(), pts[j].row(b).transpose()};
                if (!triangulateDlt(seedP, seedX, 2, &X_ab)) continue;
                have_transfer = true;
              }
              const Eigen::Vector3d xk = P_normalized_[k] * X_ab;
              if (!(std::abs(xk.z()) > 1e-12)) continue;
              x = xk.hnormalized();
            }
            int best = -1, within = 0;
            double best_d = 1e300, second_d = 1e300;
            for (Eigen::Index c = 0; c < pts[k].rows(); ++c) {
              const Eigen::Vector2d pc = pts[k].row(c).transpose();
              const double d = (pc - x).norm();
              if (d >= tol) continue;
              if (!conditioned &&
                  (std::abs(pointLineDistance(l1, pc)) >= tol || std::abs(pointLineDistance(l2, pc)) >= tol))
                continue;
              ++within;
              if (d < best_d) {
                second_d = best_d;
                best_d = d;
                best = static_cast<int>(c);
              } else if (d < second_d) {
                second_d = d;
              }
            }
            if (best < 0) continue;
            if (within > 1 && second_d < std::max(o.ambiguity_ratio * best_d, best_d + o.ambiguity_margin_px))
              continue;
            h.index[k] = best;
            ++count;
          }
          if (count < o.min_views) continue;
          h.n_views = count;
          h.cost_px = rmsCost(h.index, pts, F_, n);
          if (h.cost_px >= tol) continue;
          hypotheses.push_back(std::move(h));
        }
      }
    }
  }

  // Merge duplicates found from several seed pairs.
  std::sort(hypotheses.begin(), hypotheses.end(), [](const ViewMatch& x, const ViewMatch& y) {
    if (x.n_views != y.n_views) return x.n_views > y.n_views;
    if (x.cost_px != y.cost_px) return x.cost_px < y.cost_px;
    return x.index < y.index;
  });
  hypotheses.erase(std::unique(hypotheses.begin(), hypotheses.end(),
                               [](const ViewMatch& x, const ViewMatch& y) { return x.index == y.index; }),
                   hypotheses.end());

  // Greedy one-to-one assignment with explicit tie rejection.
  std::vector<std::vector<char>> used(n);
  for (int v = 0; v < n; ++v) used[v].assign(static_cast<size_t>(pts[v].rows()), 0);
  auto anyUsed = [&](const ViewMatch& h) {
    for (int v = 0; v < n; ++v)
      if (h.index[v] >= 0 && used[v][h.index[v]]) return true;
    return false;
  };
  auto markUsed = [&](const ViewMatch& h) {
    for (int v = 0; v < n; ++v)
      if (h.index[v] >= 0) used[v][h.index[v]] = 1;
  };
  std::vector<ViewMatch> out;
  for (size_t h = 0; h < hypotheses.size(); ++h) {
    const ViewMatch& cand = hypotheses[h];
    if (anyUsed(cand)) continue;
    const double tie_cost = std::max(o.ambiguity_ratio * cand.cost_px, cand.cost_px + o.ambiguity_margin_px);
    bool tie = false;
    for (size_t g = 0; g < hypotheses.size(); ++g) {
      if (g == h) continue;
      const ViewMatch& other = hypotheses[g];
      if (other.n_views < cand.n_views || other.cost_px >= tie_cost) continue;
      if (!shareCorner(cand, other) || !conflict(cand, other) || anyUsed(other)) continue;
      tie = true;
      markUsed(other);
    }
    markUsed(cand);
    if (!tie) out.push_back(cand);
  }
  return out;
}

}  // namespace assys
