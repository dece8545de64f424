// Route geometry of the planner against closed-form truth: norms against long double, Python's
// float modulo, taut routes around a rectangle, decimation of a straight and a blocked path,
// W, P, R and rotation vectors of known rotations.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "assys/route.hpp"

namespace {

using assys::Quat;
using assys::Vec3;

TEST(Route, NormIsCorrectlyRoundedAgainstLongDouble) {
  EXPECT_EQ(assys::pythonHypot(3.0, 4.0), 5.0);
  EXPECT_EQ(assys::pythonHypot(0.0, -0.0), 0.0);
  EXPECT_TRUE(std::isnan(assys::pythonHypot(NAN, 1.0)));
  EXPECT_EQ(assys::pythonHypot(INFINITY, NAN), INFINITY);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> v(-2000.0, 2000.0);
  int wrong = 0;
  for (int i = 0; i < 100000; ++i) {
    const double x = v(rng), y = v(rng), z = v(rng);
    const long double exact = std::sqrt(static_cast<long double>(x) * x + static_cast<long double>(y) * y +
                                        static_cast<long double>(z) * z);
    const double got = assys::pythonDist3({x, y, z}, {0.0, 0.0, 0.0});
    // within half an ulp of the (64-bit mantissa) long double value: correctly rounded
    const long double err = std::fabs(static_cast<long double>(got) - exact);
    if (err > 0.5000001L * (std::nextafter(got, INFINITY) - got)) ++wrong;
  }
  EXPECT_EQ(wrong, 0);
}

TEST(Route, ModHasTheSignOfTheDivisorAsPython) {
  EXPECT_DOUBLE_EQ(assys::pythonMod(-1.0, 2.0 * M_PI), 2.0 * M_PI - 1.0);
  EXPECT_DOUBLE_EQ(assys::pythonMod(7.0, 2.0 * M_PI), 7.0 - 2.0 * M_PI);
  EXPECT_EQ(std::signbit(assys::pythonMod(-0.0, 3.0)), false);
  EXPECT_EQ(assys::pythonMod(-1e-300, 2.0 * M_PI), 2.0 * M_PI);  // tiny negative rounds up to the divisor
}

TEST(Route, TautRoutesAroundARectangle) {
  const std::array<bool, 4> all = {true, true, true, true};
  // across the middle of a 200 x 200 footprint at its height: sides via two corners each
  auto r = assys::routeLengths({-300.0, 0.0, 50.0}, {300.0, 0.0, 50.0}, 100.0, 100.0, 50.0, all);
  const double side = 2.0 * std::hypot(200.0, 100.0) + 200.0;
  EXPECT_NEAR(r.top, 600.0, 1e-9);
  EXPECT_NEAR(r.ccw, side, 1e-9);
  EXPECT_NEAR(r.cw, side, 1e-9);
  // over a box 100 above both ends
  r = assys::routeLengths({-300.0, 0.0, 0.0}, {300.0, 0.0, 0.0}, 100.0, 100.0, 100.0, all);
  EXPECT_NEAR(r.top, side, 1e-9);
  // a rise spreads along the side route
  r = assys::routeLengths({-300.0, 0.0, 0.0}, {300.0, 0.0, 120.0}, 100.0, 100.0, 200.0, all);
  EXPECT_NEAR(r.ccw, std::hypot(side, 120.0), 1e-9);
  // a ruled-out corner closes the side that passes it only
  r = assys::routeLengths({-300.0, 0.0, 50.0}, {300.0, 0.0, 50.0}, 100.0, 100.0, 50.0,
                          {true, false, true, true});
  EXPECT_GE(std::max(r.ccw, r.cw), assys::kRouteFar);
  EXPECT_NEAR(std::min(r.ccw, r.cw), side, 1e-9);
  // a start above the footprint cannot go round
  r = assys::routeLengths({0.0, 0.0, 300.0}, {300.0, 0.0, 50.0}, 100.0, 100.0, 50.0, all);
  EXPECT_EQ(r.ccw, assys::kRouteFar);
  EXPECT_EQ(r.cw, assys::kRouteFar);
}

TEST(Route, WprAndRotationVectorsOfKnownRotations) {
  const Quat down = {0.0, 1.0, 0.0, 0.0};  // Rx(180): W, P, R = 180, 0, 0
  const Vec3 wpr = assys::wprFromQuat(down);
  EXPECT_NEAR(std::fabs(wpr[0]), 180.0, 1e-12);
  EXPECT_NEAR(wpr[1], 0.0, 1e-12);
  EXPECT_NEAR(wpr[2], 0.0, 1e-12);
  const double a = 30.0 * M_PI / 180.0;
  const Quat rz = {std::cos(a / 2), 0.0, 0.0, std::sin(a / 2)};  // Rz(30) then the tool down
  const Quat q1 = {rz[0] * down[0] - rz[3] * down[3], rz[0] * down[1] - rz[3] * down[2],
                   rz[0] * down[2] + rz[3] * down[1], rz[0] * down[3] + rz[3] * down[0]};
  const Vec3 rv = assys::rotvecDeg(down, q1);
  EXPECT_NEAR(rv[0], 0.0, 1e-9);
  EXPECT_NEAR(rv[1], 0.0, 1e-9);
  EXPECT_NEAR(rv[2], 30.0, 1e-9);
  EXPECT_NEAR(assys::wprFromQuat(q1)[2], 30.0, 1e-9);
}

TEST(Route, DecimationKeepsEveryKthOnAStraightLineAndSplitsWhereABoxCuts) {
  const Quat down = {0.0, 1.0, 0.0, 0.0};
  assys::ClearanceModel empty({}, {150.0, 25.0}, 20.0, {});
  std::vector<Vec3> line;
  for (int i = 0; i <= 9; ++i) line.push_back({600.0 + 40.0 * i, 0.0, 400.0});
  const std::vector<Quat> quats(line.size(), down);
  EXPECT_EQ(assys::decimate(empty, line, quats, 4), (std::vector<int64_t>{0, 4, 8, 9}));
  // a detour over a box: the chord 0 -> 4 cuts through it and is split back to the waypoints
  const assys::ZBox box = assys::makeZBox({800.0, 0.0, 100.0}, {100.0, 400.0, 200.0}, 0.0);
  assys::ClearanceModel model({box}, {150.0, 25.0}, 20.0, {});
  const std::vector<Vec3> over = {{650.0, 0.0, 150.0},
                                  {650.0, 0.0, 560.0},
                                  {800.0, 0.0, 560.0},
                                  {950.0, 0.0, 560.0},
                                  {950.0, 0.0, 150.0}};
  const std::vector<Quat> q5(over.size(), down);
  const auto idx = assys::decimate(model, over, q5, 4);
  ASSERT_GT(idx.size(), 2u);
  for (size_t i = 0; i + 1 < idx.size(); ++i)
    EXPECT_TRUE(idx[i + 1] == idx[i] + 1 ||
                model.motionIsClear(over[idx[i]], q5[idx[i]], over[idx[i + 1]], q5[idx[i + 1]]).clear);
  const assys::PlanArrays arrays = assys::planArrays(model, over, q5, 4);
  EXPECT_EQ(arrays.commands, idx);
  EXPECT_EQ(arrays.poses.size(), 6 * over.size());
  EXPECT_EQ(arrays.increments.size(), 5 * (over.size() - 1));
  EXPECT_DOUBLE_EQ(arrays.increments[2], 410.0);
  EXPECT_DOUBLE_EQ(arrays.min_clearance, model.minBoxClearance(over, q5));
}

}  // namespace
