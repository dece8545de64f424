// Micro-benchmarks of the camera core: projection, undistortion and 3-view triangulation for
// 4 (one box top), 50 (a frame's corner candidates) and 1000 points. Fixed seed.
#include <benchmark/benchmark.h>

#include "assys/camera.hpp"
#include "assys/triangulation.hpp"
#include "testing/synthetic_rig.hpp"

namespace {

std::vector<assys::CameraModel> rig() { return assys::testing::cameraTriangle(true); }

assys::RowMatrixX3d points(int n) { return assys::testing::randomPoints(n, 42); }

void BM_Project(benchmark::State& state) {
  const auto cams = rig();
  const auto X = points(static_cast<int>(state.range(0)));
  assys::RowMatrixX2d uv(X.rows(), 2);
  for (auto _ : state) {
    assys::projectPoints(cams[0], X, uv);
    benchmark::DoNotOptimize(uv.data());
  }
  state.SetItemsProcessed(state.iterations() * X.rows());
}

void BM_Undistort(benchmark::State& state) {
  const auto cams = rig();
  const auto X = points(static_cast<int>(state.range(0)));
  assys::RowMatrixX2d uv(X.rows(), 2), ideal(X.rows(), 2);
  assys::projectPoints(cams[0], X, uv);
  for (auto _ : state) {
    assys::undistortPixels(cams[0], uv, ideal);
    benchmark::DoNotOptimize(ideal.data());
  }
  state.SetItemsProcessed(state.iterations() * X.rows());
}

void BM_Triangulate3Views(benchmark::State& state) {
  const auto cams = rig();
  const auto X = points(static_cast<int>(state.range(0)));
  std::vector<assys::RowMatrixX2d> px(3, assys::RowMatrixX2d(X.rows(), 2));
  for (int v = 0; v < 3; ++v) assys::projectPoints(cams[v], X, px[v]);
  for (auto _ : state) {
    auto r = assys::triangulateCameras(cams, px, true);  // includes undistortion and reprojection
    benchmark::DoNotOptimize(r.points.data());
  }
  state.SetItemsProcessed(state.iterations() * X.rows());
}

}  // namespace

BENCHMARK(BM_Project)->Arg(4)->Arg(50)->Arg(1000);
BENCHMARK(BM_Undistort)->Arg(4)->Arg(50)->Arg(1000);
BENCHMARK(BM_Triangulate3Views)->Arg(4)->Arg(50)->Arg(1000);
