// Clearance certificate of the tool capsule (see assys/clearance.hpp for the safety argument).
//
// Every expression keeps the operation order of the previous Python implementation, so the
// floating-point results (and therefore the plans) are the same bit for bit; the file must not
// be compiled with -ffast-math or FMA contraction (see CMakeLists.txt).
#include "assys/clearance.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <utility>

namespace assys {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

std::string violated(const std::string& name, const char* fraction_format, double fraction, double slack) {
  char buf[160];
  std::string fmt = std::string("%s violated at motion fraction ") + fraction_format + " (slack %.2f mm)";
  std::snprintf(buf, sizeof(buf), fmt.c_str(), name.c_str(), fraction, slack);
  return buf;
}

std::string uncertifiable(const std::string& name, double fraction) {
  char buf[160];
  std::snprintf(buf, sizeof(buf), "%s cannot be certified near motion fraction %.3f", name.c_str(), fraction);
  return buf;
}

double quatAngle(const Quat& a, const Quat& b) {
  const double d = std::fabs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]);
  return 2.0 * std::acos(std::min(1.0, d));
}

Quat quatMul(const Quat& a, const Quat& b) {
  return {a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
          a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
          a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
          a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]};
}

// Clamp of x to [-h, h] written as the Python conditional it replaces.
inline double clampHalf(double x, double h) { return x > h ? h : (x < -h ? -h : x); }

// Adds the quadratic a s^2 + b s + c of one axis' squared excess on a piece where the segment
// point u = p + mid d lies outside the slab |u| <= h (nothing when it lies inside).
inline void addExcess(double p, double d, double h, double u, double& a, double& b, double& c) {
  double off;
  if (u > h)
    off = p - h;
  else if (u < -h)
    off = p + h;
  else
    return;
  a += d * d;
  b += 2.0 * off * d;
  c += off * off;
}

}  // namespace

ZBox makeZBox(const Vec3& center_mm, const Vec3& size_mm, double yaw_deg) {
  ZBox b;
  b.cx = center_mm[0];
  b.cy = center_mm[1];
  b.cz = center_mm[2];
  const double yaw = yaw_deg * (M_PI / 180.0);  // as Python's math.radians
  b.c = std::cos(yaw);
  b.s = std::sin(yaw);
  b.hx = size_mm[0] / 2.0;
  b.hy = size_mm[1] / 2.0;
  b.hz = size_mm[2] / 2.0;
  return b;
}

Vec3 boxFromWorldPoint(const ZBox& g, const Vec3& p) {
  const double dx = p[0] - g.cx, dy = p[1] - g.cy;
  return {g.c * dx + g.s * dy, -g.s * dx + g.c * dy, p[2] - g.cz};
}

Vec3 boxFromWorldDirection(const ZBox& g, const Vec3& v) {
  return {g.c * v[0] + g.s * v[1], -g.s * v[0] + g.c * v[1], v[2]};
}

Vec3 toolZ(const Quat& q) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  return {2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)};
}

double segmentBoxDistanceSquared(const Vec3& u, const Vec3& d, double hx, double hy, double hz,
                                 double* s_closest) {
  const double px = u[0], py = u[1], pz = u[2], dx = d[0], dy = d[1], dz = d[2];
  // breakpoints: the ends and where the segment crosses one of the six slab planes
  double bps[8] = {0.0, 1.0};
  int n = 2;
  const double p_[3] = {px, py, pz}, d_[3] = {dx, dy, dz}, h_[3] = {hx, hy, hz};
  for (int i = 0; i < 3; ++i) {
    if (d_[i] != 0.0) {
      double s = (h_[i] - p_[i]) / d_[i];
      if (0.0 < s && s < 1.0) bps[n++] = s;
      s = (-h_[i] - p_[i]) / d_[i];
      if (0.0 < s && s < 1.0) bps[n++] = s;
    }
  }
  // insertion sort of the (at most 8) breakpoints
  for (int i = 1; i < n; ++i) {
    const double v = bps[i];
    int j = i - 1;
    while (j >= 0 && bps[j] > v) {
      bps[j + 1] = bps[j];
      --j;
    }
    bps[j + 1] = v;
  }
  double best = kInf, best_s = 0.0;
  for (int k = 0; k < n - 1; ++k) {
    const double lo = bps[k], hi = bps[k + 1];
    const double mid = 0.5 * (lo + hi);
    double a = 0.0, b = 0.0, c = 0.0;
    addExcess(px, dx, hx, px + mid * dx, a, b, c);
    addExcess(py, dy, hy, py + mid * dy, a, b, c);
    addExcess(pz, dz, hz, pz + mid * dz, a, b, c);
    double s;
    if (a > 0.0) {
      s = -b / (2.0 * a);
      s = s < lo ? lo : (s > hi ? hi : s);
    } else {
      s = lo;
    }
    const double v = (a * s + b) * s + c;
    if (v < best) {
      best = v;
      best_s = s;
      if (best <= 0.0) {
        if (s_closest) *s_closest = s;
        return 0.0;
      }
    }
    // the function is convex: a piece whose minimum lies before its right end holds the global
    // one (sliver pieces between nearly equal breakpoints are not trusted for this)
    if (s < hi - 1e-9) break;
  }
  if (s_closest) *s_closest = best_s;
  return best;
}

double pointBoxDistance(const ZBox& g, const Vec3& p) {
  const double dx = p[0] - g.cx, dy = p[1] - g.cy;
  const double c = g.c, s = g.s;
  double ex = std::fabs(c * dx + s * dy) - g.hx;
  double ey = std::fabs(-s * dx + c * dy) - g.hy;
  double ez = std::fabs(p[2] - g.cz) - g.hz;
  ex = ex > 0.0 ? ex : 0.0;
  ey = ey > 0.0 ? ey : 0.0;
  ez = ez > 0.0 ? ez : 0.0;
  return std::sqrt(ex * ex + ey * ey + ez * ez);
}

double segmentBoxDistance(const ZBox& g, const Vec3& p0, const Vec3& p1) {
  const Vec3 u0 = boxFromWorldPoint(g, p0), u1 = boxFromWorldPoint(g, p1);
  const Vec3 du = {u1[0] - u0[0], u1[1] - u0[1], u1[2] - u0[2]};
  return std::sqrt(std::max(0.0, segmentBoxDistanceSquared(u0, du, g.hx, g.hy, g.hz)));
}

ClearanceModel::ClearanceModel(std::vector<ZBox> boxes, const CapsuleTool& tool, double clearance_mm,
                               const CellWorkspace& workspace)
    : boxes_(std::move(boxes)), tool_(tool), workspace_(workspace), clearance_mm_(clearance_mm) {
  required_ = tool.radius_mm + clearance_mm;
  length_ = tool.length_mm;
  half_ = tool.length_mm / 2.0;
  floor_req_ = workspace.floor_z_mm + tool.radius_mm + workspace.floor_clearance_mm;
  wrist_lever_ = tool.length_mm + workspace.wrist_offset_mm;
  ceiling_ = workspace.shoulder_height_mm + workspace.reach_mm;
}

std::string ClearanceModel::constraintName(int k) const {
  if (k < numBoxes()) return "box " + std::to_string(k);
  return k == numBoxes() ? "floor" : "reach";
}

double ClearanceModel::slack(int k, const Vec3& p, const Vec3& z, bool exact) const {
  const int nb = numBoxes();
  if (k < nb) {
    const ZBox& g = boxes_[k];
    const double c = g.c, s = g.s;
    if (!exact) {
      // bounding sphere of the axis segment: its midpoint's distance minus half its length
      const double half = half_;
      const double dx = p[0] - half * z[0] - g.cx, dy = p[1] - half * z[1] - g.cy;
      double ex = std::fabs(c * dx + s * dy) - g.hx;
      double ey = std::fabs(-s * dx + c * dy) - g.hy;
      double ez = std::fabs(p[2] - half * z[2] - g.cz) - g.hz;
      ex = ex > 0.0 ? ex : 0.0;
      ey = ey > 0.0 ? ey : 0.0;
      ez = ez > 0.0 ? ez : 0.0;
      return std::sqrt(ex * ex + ey * ey + ez * ez) - half - required_;
    }
    const double L = length_;
    const double ex = p[0] - g.cx, ey = p[1] - g.cy;
    const double vx = -L * z[0], vy = -L * z[1];
    const Vec3 u = {c * ex + s * ey, -s * ex + c * ey, p[2] - g.cz};
    const Vec3 du = {c * vx + s * vy, -s * vx + c * vy, -L * z[2]};
    return std::sqrt(segmentBoxDistanceSquared(u, du, g.hx, g.hy, g.hz)) - required_;
  }
  if (k == nb) {
    const double flange = p[2] - length_ * z[2];
    const double low = flange < p[2] ? flange : p[2];
    return low - floor_req_;
  }
  const double lev = wrist_lever_;
  const double radial = workspace_.reach_mm - std::hypot(p[0] - lev * z[0], p[1] - lev * z[1]);
  const double wrist = p[2] - lev * z[2];
  const double high = ceiling_ - (wrist > p[2] ? wrist : p[2]);
  return radial < high ? radial : high;
}

std::vector<double> ClearanceModel::poseSlacks(const Vec3& p, const Quat& q) const {
  const Vec3 z = toolZ(q);
  std::vector<double> out(numConstraints());
  for (int k = 0; k < numConstraints(); ++k) out[k] = slack(k, p, z, true);
  return out;
}

double ClearanceModel::boxClearance(const Vec3& p, const Quat& q) const {
  const Vec3 z = toolZ(q);
  double best = kInf;
  for (int k = 0; k < numBoxes(); ++k) best = std::min(best, slack(k, p, z, true) + clearance_mm_);
  return best;
}

double ClearanceModel::minBoxClearance(const std::vector<Vec3>& points,
                                       const std::vector<Quat>& quats) const {
  // the exact minimum; the sphere lower bound skips poses that cannot beat the best so far
  double best = kInf;
  const size_t n = std::min(points.size(), quats.size());
  for (size_t i = 0; i < n; ++i) {
    const Vec3 z = toolZ(quats[i]);
    for (int k = 0; k < numBoxes(); ++k) {
      const double lb = slack(k, points[i], z, false) + clearance_mm_;
      if (lb < best) {
        const double v = slack(k, points[i], z, true) + clearance_mm_;
        if (v < best) best = v;
      }
    }
  }
  return best;
}

std::pair<int, double> ClearanceModel::nearestBox(const Vec3& p) const {
  int best = -1;
  double best_gap = kInf;
  for (int k = 0; k < numBoxes(); ++k) {
    const double gap = pointBoxDistance(boxes_[k], p) - required_;
    if (gap < best_gap) {
      best = k;
      best_gap = gap;
    }
  }
  return {best, best_gap};
}

bool ClearanceModel::wholeMotionClear(int k, const Vec3& p0, const Vec3& p1, const Vec3& pm,
                                      double trans) const {
  // orientation-free sufficient tests: the whole capsule stays within trans/2 + L of the TCP
  // midpoint (boxes), no lower than the lower TCP minus L (floor), and the wrist within the
  // lever of the TCP segment, whose point farthest from the J1 axis is an end (reach)
  const int nb = numBoxes();
  if (k < nb) return pointBoxDistance(boxes_[k], pm) - 0.5 * trans - length_ - required_ >= 0.0;
  if (k == nb) return std::min(p0[2], p1[2]) - length_ - floor_req_ >= 0.0;
  const double far = std::max(std::hypot(p0[0], p0[1]), std::hypot(p1[0], p1[1]));
  return far + wrist_lever_ <= workspace_.reach_mm && std::max(p0[2], p1[2]) + wrist_lever_ <= ceiling_;
}

MotionCertificate ClearanceModel::motionIsClear(const Vec3& p0, const Quat& q0, const Vec3& p1,
                                                const Quat& q1, double resolution_mm,
                                                int max_evaluations) const {
  const Vec3 d = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
  const double trans = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  double theta = quatAngle(q0, q1);
  const Vec3 z0 = toolZ(q0), z1 = toolZ(q1);
  int budget = max_evaluations;
  // slerp = rotation about one fixed world axis w: z(t) = Rot(w, t full) z0 (Rodrigues)
  Quat qr = quatMul(q1, {q0[0], -q0[1], -q0[2], -q0[3]});
  if (qr[0] < 0.0) qr = {-qr[0], -qr[1], -qr[2], -qr[3]};
  const double vn = std::sqrt(qr[1] * qr[1] + qr[2] * qr[2] + qr[3] * qr[3]);
  const Vec3 ax = vn > 0.0 ? Vec3{qr[1] / vn, qr[2] / vn, qr[3] / vn} : Vec3{0.0, 0.0, 1.0};
  const Vec3 wxz = {ax[1] * z0[2] - ax[2] * z0[1], ax[2] * z0[0] - ax[0] * z0[2],
                    ax[0] * z0[1] - ax[1] * z0[0]};
  const double wdz = ax[0] * z0[0] + ax[1] * z0[1] + ax[2] * z0[2];
  const double full = 2.0 * std::atan2(vn, qr[0]);

  auto pose_at = [&](double t, Vec3& p, Vec3& z) {
    p = {p0[0] + t * d[0], p0[1] + t * d[1], p0[2] + t * d[2]};
    if (t == 0.0) {
      z = z0;
    } else if (t == 1.0) {
      z = z1;
    } else {
      const double c = std::cos(t * full), sn = std::sin(t * full);
      const double kk = wdz * (1.0 - c);
      z = {z0[0] * c + wxz[0] * sn + ax[0] * kk, z0[1] * c + wxz[1] * sn + ax[1] * kk,
           z0[2] * c + wxz[2] * sn + ax[2] * kk};
    }
  };

  if (theta > 1e-12) {
    // the capsule axis direction moves at theta |w x z| (constant along the motion): a roll
    // about the tool axis does not move the capsule at all
    theta = theta * std::min(1.0, std::sqrt(wxz[0] * wxz[0] + wxz[1] * wxz[1] + wxz[2] * wxz[2]));
  }
  if (theta <= 1e-12) return translationIsClear(p0, p1, d, z0);
  const Vec3 pm = {0.5 * (p0[0] + p1[0]), 0.5 * (p0[1] + p1[1]), 0.5 * (p0[2] + p1[2])};
  const int nb = numBoxes();
  struct Interval {
    double ta, tb, ga, gb;
  };
  std::vector<Interval> stack;
  for (int k = 0; k < numConstraints(); ++k) {
    if (wholeMotionClear(k, p0, p1, pm, trans)) continue;
    const double lever = k < nb ? length_ : (k == nb ? length_ : wrist_lever_);
    const double K = trans + lever * theta;
    double ga = slack(k, p0, z0, false);
    double gb = slack(k, p1, z1, false);
    if (0.5 * (ga + gb) - 0.5 * K >= 0.0) continue;
    ga = slack(k, p0, z0, true);
    gb = slack(k, p1, z1, true);
    if (ga < 0.0) return {false, violated(constraintName(k), "%.2f", 0.0, ga)};
    if (gb < 0.0) return {false, violated(constraintName(k), "%.2f", 1.0, gb)};
    stack.clear();
    stack.push_back({0.0, 1.0, ga, gb});
    while (!stack.empty()) {
      const Interval iv = stack.back();
      stack.pop_back();
      const double w = iv.tb - iv.ta;
      if (0.5 * (iv.ga + iv.gb) - 0.5 * K * w >= 0.0) continue;
      if (K * w < resolution_mm) return {false, uncertifiable(constraintName(k), iv.ta)};
      if (--budget < 0) return {false, constraintName(k) + ": certification budget exhausted"};
      const double tm = 0.5 * (iv.ta + iv.tb);
      Vec3 pt, zt;
      pose_at(tm, pt, zt);
      double gm = slack(k, pt, zt, false);
      if (0.5 * (iv.ga + gm) - 0.25 * K * w < 0.0 || 0.5 * (gm + iv.gb) - 0.25 * K * w < 0.0)
        gm = slack(k, pt, zt, true);
      if (gm < 0.0) return {false, violated(constraintName(k), "%.3f", tm, gm)};
      stack.push_back({iv.ta, tm, iv.ga, gm});
      stack.push_back({tm, iv.tb, gm, iv.gb});
    }
  }
  return {true, ""};
}

MotionCertificate ClearanceModel::translationIsClear(const Vec3& p0, const Vec3& p1, const Vec3& d,
                                                     const Vec3& z) const {
  // floor and reach are concave along a translation: their minimum is at an end
  const int nb = numBoxes();
  for (int k = nb; k < nb + 2; ++k) {
    for (int end = 0; end < 2; ++end) {
      const double g = slack(k, end == 0 ? p0 : p1, z, true);
      if (g < 0.0) return {false, violated(constraintName(k), "%.2f", end == 0 ? 0.0 : 1.0, g)};
    }
  }
  const double trans = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  const double L = length_;
  struct Interval {
    double ta, tb, ga, sa, gb, sb;
  };
  std::vector<Interval> stack;
  for (int k = 0; k < nb; ++k) {
    const ZBox& g = boxes_[k];
    const double lb0 = slack(k, p0, z, false);
    const double lb1 = slack(k, p1, z, false);
    if (0.5 * (lb0 + lb1) - 0.5 * trans >= 0.0) continue;
    const Vec3 du = boxFromWorldDirection(g, {-L * z[0], -L * z[1], -L * z[2]});
    const Vec3 v = boxFromWorldDirection(g, d);
    const Vec3 u0 = boxFromWorldPoint(g, p0);
    // slack at motion fraction t and its derivative: the distance of a translating segment to
    // a convex box changes at n . v, n the unit vector from the box's closest point to the
    // segment's (slope 0 when touching)
    auto at = [&](double t, double& slack_t, double& slope) {
      const Vec3 u = {u0[0] + t * v[0], u0[1] + t * v[1], u0[2] + t * v[2]};
      double s = 0.0;
      const double d2 = segmentBoxDistanceSquared(u, du, g.hx, g.hy, g.hz, &s);
      if (d2 <= 0.0) {
        slack_t = 0.0 - required_;
        slope = 0.0;
        return;
      }
      const Vec3 x = {u[0] + s * du[0], u[1] + s * du[1], u[2] + s * du[2]};
      const double nx = x[0] - clampHalf(x[0], g.hx);
      const double ny = x[1] - clampHalf(x[1], g.hy);
      const double nz = x[2] - clampHalf(x[2], g.hz);
      const double dist = std::sqrt(d2);
      slack_t = dist - required_;
      slope = (nx * v[0] + ny * v[1] + nz * v[2]) / dist;
    };
    double ga, sa, gb, sb;
    at(0.0, ga, sa);
    at(1.0, gb, sb);
    if (ga < 0.0 || gb < 0.0)
      return {false, violated(constraintName(k), "%.2f", ga < 0.0 ? 0.0 : 1.0, std::min(ga, gb))};
    stack.clear();
    stack.push_back({0.0, 1.0, ga, sa, gb, sb});
    int evaluations = 0;
    while (!stack.empty()) {
      const Interval iv = stack.back();
      stack.pop_back();
      if (iv.sa >= 0.0 || iv.sb <= 0.0) continue;  // monotone: the minimum is an end value (>= 0)
      // the tangents ga + sa (t - ta) and gb + sb (t - tb) meet at the lowest possible point
      const double t_star = (iv.gb - iv.ga + iv.sa * iv.ta - iv.sb * iv.tb) / (iv.sa - iv.sb);
      const double bound = iv.ga + iv.sa * (t_star - iv.ta);
      if (bound >= 0.0) continue;
      evaluations += 1;
      if (evaluations > 200 || (iv.tb - iv.ta) * trans < 1e-3)
        return {false, uncertifiable(constraintName(k), iv.ta)};
      const double tm =
          std::min(std::max(t_star, iv.ta + 0.1 * (iv.tb - iv.ta)), iv.tb - 0.1 * (iv.tb - iv.ta));
      double gm, sm;
      at(tm, gm, sm);
      if (gm < 0.0) return {false, violated(constraintName(k), "%.3f", tm, gm)};
      stack.push_back({iv.ta, tm, iv.ga, iv.sa, gm, sm});
      stack.push_back({tm, iv.tb, gm, sm, iv.gb, iv.sb});
    }
  }
  return {true, ""};
}

}  // namespace assys
