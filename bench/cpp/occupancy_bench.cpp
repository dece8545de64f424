// Occupancy of a 2 x 2 x 2 m volume at 20 mm (10^6 voxels) from three 640x480 label images, the
// issue 12 target (<= 5 ms per set). Scenes (fixed, drawn with OpenCV so the file stands alone):
//   Empty     all BACKGROUND
//   Cell      an obstacle's silhouette (FOREGROUND), its shadow (SHADOW), the arm (UNKNOWN band)
//             and 50 FOREGROUND noise pixels per view, the typical set
//   Cluttered 30 obstacles and 5000 noise pixels per view
//   AllUnknown every pixel UNKNOWN: nothing proven free, the whole seen volume is one cluster
// Baseline in the same run: cv::distanceTransform (exact, DIST_MASK_PRECISE) of the three views,
// the OpenCV step this module's own distance transform replaces.
#include <benchmark/benchmark.h>

#include <opencv2/imgproc.hpp>

#include <random>

#include "assys/occupancy.hpp"
#include "testing/synthetic_rig.hpp"

namespace {

const assys::OccupancyGrid& grid() {
  static const assys::OccupancyGrid g = [] {
    assys::OccupancyConfig config;
    config.min_mm = {-100, -1000, 0};
    config.max_mm = {1900, 1000, 2000};
    config.voxel_mm = 20;
    return assys::OccupancyGrid(assys::testing::cameraTriangle(true), config);
  }();
  return g;
}

std::vector<cv::Mat> scene(int obstacles, int noise, bool all_unknown) {
  std::mt19937 rng(11);
  std::vector<cv::Mat> labels;
  for (int c = 0; c < 3; ++c) {
    cv::Mat l(480, 640, CV_8UC1, cv::Scalar(all_unknown ? 3 : 0));
    if (!all_unknown) {
      for (int k = 0; k < obstacles; ++k) {
        const int x = std::uniform_int_distribution<int>(60, 520)(rng),
                  y = std::uniform_int_distribution<int>(60, 380)(rng);
        const int w = obstacles == 1 ? 90 : 30, h = obstacles == 1 ? 80 : 30;
        cv::rectangle(l, cv::Rect(x + w, y + 10, w / 2, h), cv::Scalar(2), -1);  // shadow beside it
        cv::rectangle(l, cv::Rect(x, y, w, h), cv::Scalar(1), -1);
      }
      cv::line(l, cv::Point(0, 20 + 40 * c), cv::Point(260, 200), cv::Scalar(3), 40);  // the arm
      for (int k = 0; k < noise; ++k)
        l.at<uint8_t>(std::uniform_int_distribution<int>(0, 479)(rng),
                      std::uniform_int_distribution<int>(0, 639)(rng)) = 1;
    }
    labels.push_back(l);
  }
  return labels;
}

void run(benchmark::State& state, const std::vector<cv::Mat>& labels) {
  const auto& g = grid();
  const std::vector<assys::RobotCapsule> arm = {{{300, -600, 900}, {700, -100, 1100}, 120}};
  assys::OccupancyResult r;
  for (auto _ : state) {
    g.update(labels, arm, &r);
    benchmark::DoNotOptimize(r.grid.data());
  }
  state.counters["clusters"] = static_cast<double>(r.clusters.size());
  state.counters["distance_ms"] = r.timings.distance_ms;
  state.counters["free_ms"] = r.timings.free_ms;
  state.counters["cluster_ms"] = r.timings.cluster_ms + r.timings.evidence_ms;
}

void BM_OccupancyEmpty(benchmark::State& state) { run(state, scene(0, 0, false)); }
void BM_OccupancyCell(benchmark::State& state) { run(state, scene(1, 50, false)); }
void BM_OccupancyCluttered(benchmark::State& state) { run(state, scene(30, 5000, false)); }
void BM_OccupancyAllUnknown(benchmark::State& state) { run(state, scene(0, 0, true)); }

void BM_OpenCvDistanceTransform3(benchmark::State& state) {
  const auto labels = scene(1, 50, false);
  std::vector<cv::Mat> free(3);
  for (int c = 0; c < 3; ++c) free[c] = (labels[c] & 1) == 0;
  cv::Mat dist;
  for (auto _ : state)
    for (int c = 0; c < 3; ++c) {
      cv::distanceTransform(free[c], dist, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
      benchmark::DoNotOptimize(dist.data);
    }
}

}  // namespace

BENCHMARK(BM_OccupancyEmpty)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OccupancyCell)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OccupancyCluttered)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OccupancyAllUnknown)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OpenCvDistanceTransform3)->Unit(benchmark::kMillisecond);
