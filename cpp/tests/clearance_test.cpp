// The clearance certificate against independent truth: dense sampling of the segment and of
// the swept motion (Rodrigues rotation written out here, not the certificate's own).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "assys/clearance.hpp"

namespace {

using assys::Quat;
using assys::Vec3;

// Euclidean distance of a box-frame point to |u_i| <= h_i (0 inside).
double pointDistanceLocal(const Vec3& u, double hx, double hy, double hz) {
  const double ex = std::max(0.0, std::fabs(u[0]) - hx);
  const double ey = std::max(0.0, std::fabs(u[1]) - hy);
  const double ez = std::max(0.0, std::fabs(u[2]) - hz);
  return std::sqrt(ex * ex + ey * ey + ez * ez);
}

// Minimum over n + 1 evenly spaced samples of the segment u + s d.
double sampledSegmentDistance(const Vec3& u, const Vec3& d, double hx, double hy, double hz, int n) {
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= n; ++i) {
    const double s = static_cast<double>(i) / n;
    best =
        std::min(best, pointDistanceLocal({u[0] + s * d[0], u[1] + s * d[1], u[2] + s * d[2]}, hx, hy, hz));
  }
  return best;
}

Quat axisAngle(Vec3 axis, double angle) {
  const double n = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  const double s = std::sin(angle / 2) / n;
  return {std::cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s};
}

// Tool z axis after turning z0 by angle about the unit axis w (Rodrigues).
Vec3 rodrigues(const Vec3& z0, const Vec3& w, double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  const Vec3 wxz = {w[1] * z0[2] - w[2] * z0[1], w[2] * z0[0] - w[0] * z0[2], w[0] * z0[1] - w[1] * z0[0]};
  const double wdz = w[0] * z0[0] + w[1] * z0[1] + w[2] * z0[2];
  return {z0[0] * c + wxz[0] * s + w[0] * wdz * (1 - c), z0[1] * c + wxz[1] * s + w[1] * wdz * (1 - c),
          z0[2] * c + wxz[2] * s + w[2] * wdz * (1 - c)};
}

// Smallest slack of every constraint over a dense sampling of the motion p0 -> p1 while the
// tool turns about the world axis w by angle (q1 = Rot(w, angle) q0).
double sampledMotionSlack(const assys::ClearanceModel& m, const Vec3& p0, const Quat& q0, const Vec3& p1,
                          const Vec3& w, double angle, int n) {
  const Vec3 z0 = assys::toolZ(q0);
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= n; ++i) {
    const double t = static_cast<double>(i) / n;
    const Vec3 p = {p0[0] + t * (p1[0] - p0[0]), p0[1] + t * (p1[1] - p0[1]), p0[2] + t * (p1[2] - p0[2])};
    const Vec3 z = rodrigues(z0, w, t * angle);
    for (int k = 0; k < m.numConstraints(); ++k) best = std::min(best, m.slack(k, p, z, true));
  }
  return best;
}

Quat quatMul(const Quat& a, const Quat& b) {
  return {a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
          a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
          a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
          a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]};
}

const Quat kToolDown = {0.0, 1.0, 0.0, 0.0};  // W = 180: tool z points straight down

// Soundness of one motion (q1 = Rot(w, angle) q0) against dense sampling: an accepted motion has
// no violating sample, a motion with a violating sample is rejected. Counts the outcomes.
void checkAgainstSampling(const assys::ClearanceModel& m, const Vec3& p0, const Quat& q0, const Vec3& p1,
                          const Vec3& w, double angle, int trial, int& accepted, int& rejected) {
  const Quat q1 = quatMul(axisAngle(w, angle), q0);
  const auto r = angle == 0.0 ? m.motionIsClear(p0, q0, p1, q0) : m.motionIsClear(p0, q0, p1, q1);
  const double sampled = sampledMotionSlack(m, p0, q0, p1, w, angle, 2000);
  if (r.clear) {
    ++accepted;
    EXPECT_GE(sampled, -1e-9) << trial;
  } else {
    ++rejected;
  }
  if (sampled < 0.0) {
    EXPECT_FALSE(r.clear) << trial;
  }
}

assys::ClearanceModel oneBoxModel(double yaw_deg = 30.0) {
  return assys::ClearanceModel({assys::makeZBox({900.0, 0.0, 200.0}, {200.0, 300.0, 400.0}, yaw_deg)},
                               assys::CapsuleTool{150.0, 25.0}, 20.0, assys::CellWorkspace{});
}

TEST(SegmentBoxDistance, AgreesWithDenseSamplingOnRandomSegments) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> pos(-400.0, 400.0), half(20.0, 200.0);
  for (int trial = 0; trial < 2000; ++trial) {
    const double hx = half(rng), hy = half(rng), hz = half(rng);
    const Vec3 u = {pos(rng), pos(rng), pos(rng)};
    const Vec3 d = {pos(rng), pos(rng), pos(rng)};
    const double exact = std::sqrt(assys::segmentBoxDistanceSquared(u, d, hx, hy, hz));
    const int n = 20000;
    const double sampled = sampledSegmentDistance(u, d, hx, hy, hz, n);
    const double step = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / n;
    // the exact minimum is never above a sample and never more than half a step below one
    EXPECT_LE(exact, sampled + 1e-9) << trial;
    EXPECT_GE(exact, sampled - 0.5 * step - 1e-9) << trial;
  }
}

TEST(SegmentBoxDistance, ClosestParameterIsOnTheSegmentAndAttainsTheDistance) {
  double s = -1.0;
  const double d2 =
      assys::segmentBoxDistanceSquared({-300.0, 150.0, 0.0}, {600.0, 0.0, 0.0}, 100.0, 100.0, 100.0, &s);
  EXPECT_DOUBLE_EQ(d2, 50.0 * 50.0);  // parallel to the +y face, 50 mm off it
  EXPECT_GE(s, 0.0);
  EXPECT_LE(s, 1.0);
  EXPECT_NEAR(pointDistanceLocal({-300.0 + 600.0 * s, 150.0, 0.0}, 100, 100, 100), 50.0, 1e-12);
}

TEST(SegmentBoxDistance, ZeroWhenTheSegmentPiercesTheBox) {
  const auto box = assys::makeZBox({900.0, 0.0, 200.0}, {200.0, 300.0, 400.0}, 30.0);
  EXPECT_EQ(assys::segmentBoxDistance(box, {600.0, 0.0, 200.0}, {1200.0, 0.0, 200.0}), 0.0);
  EXPECT_EQ(assys::pointBoxDistance(box, {900.0, 0.0, 200.0}), 0.0);
}

TEST(SegmentBoxDistance, RespectsTheYaw) {
  // a 200 x 20 box turned by 90 deg is 20 wide along world x: a point 50 mm from its centre
  // along x is 40 mm from it
  const auto box = assys::makeZBox({0.0, 0.0, 0.0}, {200.0, 20.0, 20.0}, 90.0);
  EXPECT_NEAR(assys::pointBoxDistance(box, {50.0, 0.0, 0.0}), 40.0, 1e-9);
  EXPECT_NEAR(assys::pointBoxDistance(box, {0.0, 50.0, 0.0}), 0.0, 1e-9);
}

TEST(ClearanceModel, SlacksAtOnePose) {
  const auto m = oneBoxModel(0.0);
  // tool down, TCP 100 mm above the box top (z 400): axis from z 500 to 650
  const auto slacks = m.poseSlacks({900.0, 0.0, 500.0}, kToolDown);
  ASSERT_EQ(slacks.size(), 3u);
  EXPECT_NEAR(slacks[0], 100.0 - 45.0, 1e-9);    // box: distance minus radius + clearance
  EXPECT_NEAR(slacks[1], 500.0 - 35.0, 1e-9);    // floor: lowest point (TCP) above 0 + 25 + 10
  EXPECT_NEAR(slacks[2], 1370.0 - 900.0, 1e-9);  // reach: wrist right above the TCP
  EXPECT_NEAR(m.boxClearance({900.0, 0.0, 500.0}, kToolDown), 100.0 - 25.0, 1e-9);
  // the cheap bound is a lower bound
  const Vec3 z = assys::toolZ(kToolDown);
  EXPECT_LE(m.slack(0, {900.0, 0.0, 500.0}, z, false), slacks[0]);
}

TEST(ClearanceModel, NearestBoxIsTheOneWithTheSmallestGrownGap) {
  const assys::ClearanceModel m({assys::makeZBox({900.0, 0.0, 200.0}, {200.0, 200.0, 400.0}, 0.0),
                                 assys::makeZBox({500.0, 0.0, 200.0}, {200.0, 200.0, 400.0}, 0.0)},
                                assys::CapsuleTool{150.0, 25.0}, 20.0, assys::CellWorkspace{});
  const auto [k, gap] = m.nearestBox({650.0, 0.0, 200.0});
  EXPECT_EQ(k, 1);
  EXPECT_NEAR(gap, 50.0 - 45.0, 1e-9);
  const assys::ClearanceModel none({}, assys::CapsuleTool{}, 20.0, assys::CellWorkspace{});
  EXPECT_EQ(none.nearestBox({0.0, 0.0, 0.0}).first, -1);
}

TEST(MotionIsClear, ThroughTheBoxIsRejectedAndNamesIt) {
  const auto m = oneBoxModel();
  const auto r = m.motionIsClear({600.0, 0.0, 300.0}, kToolDown, {1200.0, 0.0, 300.0}, kToolDown);
  EXPECT_FALSE(r.clear);
  EXPECT_NE(r.reason.find("box 0"), std::string::npos) << r.reason;
}

TEST(MotionIsClear, OverTheBoxIsAccepted) {
  const auto m = oneBoxModel();
  const auto r = m.motionIsClear({600.0, 0.0, 700.0}, kToolDown, {1200.0, 0.0, 700.0}, kToolDown);
  EXPECT_TRUE(r.clear) << r.reason;
  EXPECT_TRUE(r.reason.empty());
}

TEST(MotionIsClear, FloorAndReachAreChecked) {
  const auto m = oneBoxModel();
  const auto low = m.motionIsClear({400.0, -600.0, 100.0}, kToolDown, {400.0, -600.0, 20.0}, kToolDown);
  EXPECT_FALSE(low.clear);
  EXPECT_NE(low.reason.find("floor violated at motion fraction 1.00"), std::string::npos) << low.reason;
  const auto far = m.motionIsClear({400.0, -600.0, 300.0}, kToolDown, {1500.0, -600.0, 300.0}, kToolDown);
  EXPECT_FALSE(far.clear);
  EXPECT_NE(far.reason.find("reach"), std::string::npos) << far.reason;
}

// Soundness against dense sampling: whenever the certificate accepts a random motion with a
// turn, no sample of the swept capsule violates a constraint; whenever a sample violates one,
// the certificate rejects the motion.
TEST(MotionIsClear, SoundAgainstDenseSamplingOfRandomTurningMotions) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> x(550.0, 1250.0), y(-350.0, 350.0), z(60.0, 700.0), unit(-1.0, 1.0),
      angle(0.0, 0.6);
  const auto m = oneBoxModel();
  int accepted = 0, rejected = 0;
  for (int trial = 0; trial < 600; ++trial) {
    const Vec3 p0 = {x(rng), y(rng), z(rng)};
    const Vec3 p1 = {p0[0] + 60.0 * unit(rng), p0[1] + 60.0 * unit(rng), p0[2] + 60.0 * unit(rng)};
    Vec3 w = {unit(rng), unit(rng), unit(rng)};
    const double wn = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    w = {w[0] / wn, w[1] / wn, w[2] / wn};
    const double a = angle(rng);
    const Quat q0 = quatMul(axisAngle({unit(rng), unit(rng), 0.0}, 0.3 * unit(rng)), kToolDown);
    checkAgainstSampling(m, p0, q0, p1, w, a, trial, accepted, rejected);
  }
  // the test must exercise both outcomes
  EXPECT_GT(accepted, 50);
  EXPECT_GT(rejected, 50);
}

TEST(MotionIsClear, SoundAgainstDenseSamplingOfRandomTranslations) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> x(550.0, 1250.0), y(-350.0, 350.0), z(60.0, 700.0), unit(-1.0, 1.0);
  const auto m = oneBoxModel(70.0);
  int accepted = 0, rejected = 0;
  for (int trial = 0; trial < 600; ++trial) {
    const Vec3 p0 = {x(rng), y(rng), z(rng)};
    const Vec3 p1 = {p0[0] + 120.0 * unit(rng), p0[1] + 120.0 * unit(rng), p0[2] + 120.0 * unit(rng)};
    const Quat q = quatMul(axisAngle({unit(rng), unit(rng), 0.0}, 0.5 * unit(rng)), kToolDown);
    checkAgainstSampling(m, p0, q, p1, {0.0, 0.0, 1.0}, 0.0, trial, accepted, rejected);
  }
  EXPECT_GT(accepted, 50);
  EXPECT_GT(rejected, 50);
}

TEST(MotionIsClear, ARollAboutTheToolAxisMovesNothing) {
  // turning 170 deg about the (vertical) tool axis right beside the box: the capsule stays put
  const auto m = oneBoxModel(0.0);
  const Vec3 p = {900.0, 150.0 + 46.0, 300.0};  // 1 mm of slack from the +y face
  const Quat q1 = quatMul(axisAngle({0.0, 0.0, 1.0}, 170.0 * M_PI / 180.0), kToolDown);
  const auto r = m.motionIsClear(p, kToolDown, p, q1);
  EXPECT_TRUE(r.clear) << r.reason;
}

TEST(MotionIsClear, AnExhaustedBudgetIsAFailureNotAPass) {
  const auto m = oneBoxModel(0.0);
  // a turning motion that grazes the box needs bisection; with a budget of 1 it must fail
  const Vec3 p0 = {900.0, 150.0 + 60.0, 300.0}, p1 = {900.0, 150.0 + 60.0, 360.0};
  const Quat q1 = quatMul(axisAngle({1.0, 0.0, 0.0}, 0.3), kToolDown);
  const auto full = m.motionIsClear(p0, kToolDown, p1, q1);
  const auto starved = m.motionIsClear(p0, kToolDown, p1, q1, 0.02, 1);
  ASSERT_TRUE(full.clear) << full.reason;
  EXPECT_FALSE(starved.clear);
  EXPECT_NE(starved.reason.find("budget exhausted"), std::string::npos) << starved.reason;
}

}  // namespace
