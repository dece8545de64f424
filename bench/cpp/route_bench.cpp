// Micro-benchmarks of the planner's route geometry: route lengths around a grown box, the
// governing-box view of one step, and a plan's arrays (decimation + W, P, R + increments).
// Fixed seed; the plain sqrt norm is the baseline of the correctly rounded one.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "assys/route.hpp"

namespace {

using assys::Quat;
using assys::Vec3;

std::vector<std::array<Vec3, 2>> pairs(int n) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> c(-600.0, 600.0);
  std::vector<std::array<Vec3, 2>> out;
  for (int i = 0; i < n; ++i) out.push_back({Vec3{c(rng), c(rng), c(rng)}, Vec3{c(rng), c(rng), c(rng)}});
  return out;
}

void BM_PlainNorm(benchmark::State& state) {
  const auto p = pairs(256);
  for (auto _ : state)
    for (const auto& [a, b] : p) {
      const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
      benchmark::DoNotOptimize(std::sqrt(dx * dx + dy * dy + dz * dz));
    }
  state.SetItemsProcessed(state.iterations() * 256);
}
BENCHMARK(BM_PlainNorm);

void BM_PythonNorm(benchmark::State& state) {
  const auto p = pairs(256);
  for (auto _ : state)
    for (const auto& [a, b] : p) benchmark::DoNotOptimize(assys::pythonDist3(a, b));
  state.SetItemsProcessed(state.iterations() * 256);
}
BENCHMARK(BM_PythonNorm);

void BM_RouteLengths(benchmark::State& state) {
  const auto p = pairs(256);
  const std::array<bool, 4> ok = {true, true, true, true};
  for (auto _ : state)
    for (const auto& [a, b] : p) benchmark::DoNotOptimize(assys::routeLengths(a, b, 150.0, 120.0, 200.0, ok));
  state.SetItemsProcessed(state.iterations() * 256);
}
BENCHMARK(BM_RouteLengths);

void BM_GoverningView(benchmark::State& state) {
  const auto p = pairs(256);
  assys::ClearanceModel model({assys::makeZBox({0.0, 0.0, 100.0}, {200.0, 300.0, 200.0}, 20.0)},
                              {150.0, 25.0}, 20.0, {});
  const std::vector<std::array<bool, 4>> ok = {assys::cornerReach(model, 0)};
  for (auto _ : state)
    for (const auto& [a, b] : p) benchmark::DoNotOptimize(assys::governingView(model, ok, a, b, 400.0, 10.0));
  state.SetItemsProcessed(state.iterations() * 256);
}
BENCHMARK(BM_GoverningView);

void BM_PlanArrays(benchmark::State& state) {
  // a 40-waypoint detour over a box, tool down and tilting slowly
  assys::ClearanceModel model({assys::makeZBox({800.0, 0.0, 100.0}, {100.0, 400.0, 200.0}, 0.0)},
                              {150.0, 25.0}, 20.0, {});
  std::vector<Vec3> pts;
  std::vector<Quat> qs;
  for (int i = 0; i < 40; ++i) {
    const double t = i / 39.0, a = 0.3 * std::sin(M_PI * t);
    pts.push_back({600.0 + 400.0 * t, 0.0, 250.0 + 350.0 * std::sin(M_PI * t)});
    qs.push_back({0.0, std::cos(a / 2), std::sin(a / 2), 0.0});
  }
  for (auto _ : state) benchmark::DoNotOptimize(assys::planArrays(model, pts, qs, 4));
}
BENCHMARK(BM_PlanArrays);

}  // namespace
