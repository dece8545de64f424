// Clearance certificate of the tool capsule: exact capsule-box distances and a certified
// swept-motion check (the guarantee behind every step of the fuzzy planner).
//
// Chapter section 4 (the fuzzy controller) plans with the TCP position only and keeps the arm
// clear by turning the tool by +-90 deg near a box; it says itself (section 6) that "the
// distance to the obstacle of extra points on the robot's arm will have to be monitored to
// guarantee safer motion". Deviation: assys accepts a fuzzy proposal only when this module
// *proves* the swept tool body clear, so the guarantee does not depend on the rule base.
//
// Model (world = robot base frame, mm):
// * the tool body is a capsule of radius r around the axis segment from the TCP p back
//   towards the flange, p - s L z for s in [0, 1], z the tool frame's z axis (FANUC tool z
//   points out of the flange to the tip);
// * a box is a rectangular parallelepiped rotated about the world z axis only (assys.Box);
// * the floor is the plane z = floor_z; the reach is the Arc Mate 100iB wrist-centre reach
//   from the J1 axis (the base frame's z axis), with a ceiling shoulder height + reach.
//
// Constraint values are "slacks" in mm (>= 0 means satisfied):
// * box i:  distance between the capsule axis and the box minus (r + clearance);
// * floor:  height of the capsule's lowest point above floor_z + r + floor_clearance;
// * reach:  reach minus the wrist centre's horizontal distance from the J1 axis, or the gap
//           below the ceiling of the wrist centre and the TCP, whichever is smaller.
//
// The segment-box distance is exact: in the box frame the squared distance of the point
// u + s d is the sum over the axes of max(0, |u_i + s d_i| - h_i)^2, a convex piecewise
// quadratic in s whose pieces change only where the segment crosses a slab plane, so its
// minimum is found piece by piece (closed form on each piece; convexity lets the search stop
// at the first piece whose minimum lies inside it).
//
// The swept-motion certificate (motionIsClear) proves that the capsule swept by the straight
// TCP line p(t) = p0 + t (p1 - p0) with the orientation slerped q(t) (a rotation about one
// fixed world axis w by t theta) keeps every slack >= 0 for all t in [0, 1]:
// * Lipschitz bound. While the TCP moves by |dp| and the tool turns by theta (rad) about w, no
//   point of the capsule axis moves more than |dp| + lever theta |w x z| (chord <= arc; a roll
//   about the tool axis itself, w || z, does not move the axis at all), and every slack used
//   here (distance of a segment to a convex box, height of the lowest point, distance of the
//   wrist centre from the J1 axis, height below the ceiling) changes by at most that
//   displacement. So each slack g is K-Lipschitz in t with K = |dp| + lever theta' and, on an
//   interval [ta, tb] with lower bounds ga, gb at its ends, min g >= (ga + gb)/2 - K (tb - ta)/2.
// * Branch and bound. Intervals that do not pass are bisected (cheap lower bounds first: the
//   bounding sphere of the axis segment for boxes; exact values where the cheap bound fails);
//   a sampled violation is reported with its motion fraction, and an interval too small to
//   resolve (K (tb - ta) < resolution) or an exhausted evaluation budget is a failure, never an
//   optimistic pass.
// * Whole-motion tests first: a box farther from the TCP midpoint than |dp|/2 + L + r + clearance,
//   a floor below the lower TCP by more than L, a wrist that cannot leave the reach: no bisection.
// * Pure translation (theta' = 0): the distance between a translating segment and a convex
//   box is convex in t, so it lies above both end tangents; their intersection (or the lower
//   end when it is monotone) bounds the minimum, refined by splitting at that point. Floor and
//   reach slacks are concave along a translation and attain their minimum at an end.
//
// The arithmetic follows the previous pure-Python implementation (assys.avoidance.clearance
// before the C++ port, commit 0a3c4b2) operation by operation, so plans are the same bit for bit
// (bench/bench_avoidance.py compares every plan with that commit's; --identity N over the first
// N suite scenes). One known source of a last-bit difference: std::hypot (reach) and Python's
// math.hypot may round differently; no plan of the 5000 suite scenes is affected.
#pragma once

#include <array>
#include <string>
#include <vector>

namespace assys {

using Vec3 = std::array<double, 3>;
// Unit quaternion (w, x, y, z) of a world_from_tool rotation.
using Quat = std::array<double, 4>;

// A box rotated about the world z axis: centre (world mm), cos/sin of its yaw, half edge lengths.
struct ZBox {
  double cx = 0.0, cy = 0.0, cz = 0.0;
  double c = 1.0, s = 0.0;
  double hx = 0.0, hy = 0.0, hz = 0.0;
};

// @param center_mm  geometric centre, world mm
// @param size_mm    edge lengths along the box's own x, y, z, mm (> 0; checked by the caller)
// @param yaw_deg    rotation about the world z axis, degrees
ZBox makeZBox(const Vec3& center_mm, const Vec3& size_mm, double yaw_deg);

// Box frame of a world point / world direction, and back (plain rotation about z).
Vec3 boxFromWorldPoint(const ZBox& box, const Vec3& p_world);
Vec3 boxFromWorldDirection(const ZBox& box, const Vec3& v_world);

// Exact squared distance between the segment u + s d, s in [0, 1], and the box |u_i| <= h_i
// (all box frame, mm). s_closest (optional output) is the segment parameter of a closest point.
double segmentBoxDistanceSquared(const Vec3& u, const Vec3& d, double hx, double hy, double hz,
                                 double* s_closest = nullptr);

// Distance (mm) of a world point to the box (0 inside).
double pointBoxDistance(const ZBox& box, const Vec3& p_world);

// Exact distance (mm) between the world segment p0 p1 and the box (0 when they intersect).
double segmentBoxDistance(const ZBox& box, const Vec3& p0_world, const Vec3& p1_world);

// Tool z axis in the world (third column of the rotation of q).
Vec3 toolZ(const Quat& q);

struct CapsuleTool {
  double length_mm = 150.0;  // axis from the TCP back along tool -z, > 0
  double radius_mm = 25.0;   // >= 0
};

struct CellWorkspace {
  double floor_z_mm = 0.0;
  double floor_clearance_mm = 10.0;
  double reach_mm = 1370.0;           // wrist centre's horizontal distance from the J1 axis
  double shoulder_height_mm = 450.0;  // ceiling = shoulder height + reach (wrist centre and TCP)
  double wrist_offset_mm = 100.0;     // flange end of the capsule -> wrist centre along tool -z
};

struct MotionCertificate {
  bool clear = false;
  std::string reason;  // empty when clear; else which constraint fails and where
};

// The clearance constraints of one scene: boxes, tool, margin, floor and reach. Constraint
// k < numBoxes() is box k, then the floor, then the reach. Immutable after construction, so
// one model may be used from several threads.
class ClearanceModel {
 public:
  // @param boxes         the obstacles (world frame)
  // @param tool          the capsule
  // @param clearance_mm  margin every box is grown by on top of the capsule radius, >= 0
  // @param workspace     floor and reach limits
  ClearanceModel(std::vector<ZBox> boxes, const CapsuleTool& tool, double clearance_mm,
                 const CellWorkspace& workspace);

  int numBoxes() const { return static_cast<int>(boxes_.size()); }
  int numConstraints() const { return numBoxes() + 2; }
  const ZBox& box(int k) const { return boxes_[k]; }
  double required() const { return required_; }  // r + clearance
  double wristLever() const { return wrist_lever_; }
  const CellWorkspace& workspace() const { return workspace_; }
  std::string constraintName(int k) const;

  // Slack (mm) of constraint k with the TCP at p and tool z axis z (world). With exact = false
  // a cheap lower bound may be returned for boxes (bounding sphere of the axis segment: the
  // distance of its midpoint minus half its length); floor and reach are always exact.
  double slack(int k, const Vec3& p, const Vec3& z, bool exact) const;

  // Exact slack of every constraint at one pose (boxes first, then floor, reach).
  std::vector<double> poseSlacks(const Vec3& p, const Quat& q) const;

  // Distance (mm) between the capsule surface and the nearest box (inf without boxes).
  double boxClearance(const Vec3& p, const Quat& q) const;

  // The smallest boxClearance over the poses (inf without boxes or poses).
  double minBoxClearance(const std::vector<Vec3>& points, const std::vector<Quat>& quats) const;

  // The box whose grown surface is nearest to the point p (world), and the point's distance
  // to it minus required(); (-1, inf) without boxes. Ties go to the lower index.
  std::pair<int, double> nearestBox(const Vec3& p) const;

  // Certify the straight-line, slerp-orientation motion from pose (p0, q0) to (p1, q1).
  // clear is true only if every constraint is proven >= 0 along the whole motion.
  // @param resolution_mm    smallest interval (in capsule-point travel) the bisection resolves
  // @param max_evaluations  bisection budget over all constraints
  MotionCertificate motionIsClear(const Vec3& p0, const Quat& q0, const Vec3& p1, const Quat& q1,
                                  double resolution_mm = 0.02, int max_evaluations = 4000) const;

 private:
  bool wholeMotionClear(int k, const Vec3& p0, const Vec3& p1, const Vec3& pm, double trans) const;
  MotionCertificate translationIsClear(const Vec3& p0, const Vec3& p1, const Vec3& d, const Vec3& z) const;

  std::vector<ZBox> boxes_;
  CapsuleTool tool_;
  CellWorkspace workspace_;
  double clearance_mm_;
  double required_, length_, half_, floor_req_, wrist_lever_, ceiling_;
};

}  // namespace assys
