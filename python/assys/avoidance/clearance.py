"""Clearance geometry of the tool capsule: pose checks and certified swept-motion checks.

Owns the exact geometry that turns the fuzzy controller's proposals into guarantees:

* the tool body as a capsule (:class:`Tool`) whose axis runs from the TCP back towards the
  flange, i.e. along the tool frame's -z (FANUC tool z points out of the flange to the tip);
* the exact distance between that axis segment and a z-rotated box (:func:`segment_box_distance`);
* the cell limits (:class:`Workspace`): the floor plane and the Arc Mate 100iB wrist-centre reach
  from the J1 axis;
* :class:`ClearanceModel.motion_is_clear`, which *certifies* that the capsule swept by a straight
  line with slerp-interpolated orientation between two poses keeps the clearance from every
  box, stays above the floor and inside the reach.

The certificate is a Lipschitz branch and bound: while the TCP moves by ``|dp|`` and the tool
turns by ``theta`` (rad) about one axis, no point of the capsule axis moves more than
``|dp| + lever * theta`` (chord <= arc), and every clearance function used here (distance of a
segment to a convex box, height of the lowest point, distance of the wrist centre from the
J1 axis) changes by at most that displacement. On an interval ``[ta, tb]`` with lower bounds
``ga, gb`` at the ends, ``min g >= (ga + gb) / 2 - K (tb - ta) / 2``; intervals that do not pass
are bisected, a sampled violation is reported, and an interval too small to resolve is a
failure (never an optimistic pass).

Orientation is handled as unit quaternions ``(w, x, y, z)`` internally (from
:mod:`assys.transforms`, the one pose module); poses at the API are ``(x, y, z, W, P, R)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Sequence, Tuple

import numpy as np

from ..box import Box
from ..transforms import Quat, matrix_from_pose, quat_angle, quat_mul, tool_z
# the pose functions callers used to take from here (they live in assys.transforms)
from ..transforms import matrix_from_quat, quat_from_matrix, quat_from_pose, quat_slerp  # noqa: F401

__all__ = [
    "Tool",
    "Workspace",
    "ClearanceModel",
    "segment_box_distance",
]

Vec = Tuple[float, float, float]


@dataclass(frozen=True)
class Tool:
    """The tool body as a capsule along the tool axis.

    Parameters
    ----------
    length_mm : float
        Length of the capsule axis from the TCP back towards the flange (tool frame -z), mm, > 0.
    radius_mm : float
        Capsule radius, mm, >= 0 (the body is every point within this distance of the axis).
    """

    length_mm: float = 150.0
    radius_mm: float = 25.0

    def __post_init__(self):
        for name in ("length_mm", "radius_mm"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"Tool {name} must be a number, got {v!r}") from None
            if not math.isfinite(v):
                raise ValueError(f"Tool {name} must be finite, got {v}")
            object.__setattr__(self, name, v)
        if self.length_mm <= 0.0:
            raise ValueError(f"Tool length_mm must be > 0, got {self.length_mm}")
        if self.radius_mm < 0.0:
            raise ValueError(f"Tool radius_mm must be >= 0, got {self.radius_mm}")

    def axis_world(self, pose) -> np.ndarray:
        """Capsule axis end points (2, 3), world mm: row 0 the TCP, row 1 the flange end."""
        m = matrix_from_pose(pose)
        return np.stack([m[:3, 3], m[:3, 3] - self.length_mm * m[:3, 2]])


@dataclass(frozen=True)
class Workspace:
    """Cell limits every commanded pose and motion must respect (world = robot base frame, mm).

    Parameters
    ----------
    floor_z_mm : float
        Height of the floor plane; the capsule keeps ``floor_clearance_mm`` above it.
    floor_clearance_mm : float
        Required gap between the capsule and the floor, mm, >= 0.
    reach_mm : float
        Reach of the wrist centre: its horizontal distance from the J1 axis (the base frame's
        z axis) must not exceed this (Arc Mate 100iB data sheet: about 1370 mm).
    shoulder_height_mm : float
        Height of the shoulder (J2) above the base frame, mm. It only sets the ceiling: neither the
        wrist centre nor the TCP may rise more than ``reach_mm`` above the shoulder (a pure
        J1-axis distance would let a plan climb without bound).
    wrist_offset_mm : float
        Distance from the capsule's flange end to the wrist centre along tool -z, mm, >= 0.
    """

    floor_z_mm: float = 0.0
    floor_clearance_mm: float = 10.0
    reach_mm: float = 1370.0
    shoulder_height_mm: float = 450.0
    wrist_offset_mm: float = 100.0

    def __post_init__(self):
        for name in ("floor_z_mm", "floor_clearance_mm", "reach_mm", "shoulder_height_mm", "wrist_offset_mm"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"Workspace {name} must be finite, got {v}")
            object.__setattr__(self, name, v)
        if self.floor_clearance_mm < 0 or self.wrist_offset_mm < 0:
            raise ValueError("Workspace floor_clearance_mm and wrist_offset_mm must be >= 0, got "
                             f"{self.floor_clearance_mm} and {self.wrist_offset_mm}")
        if self.reach_mm <= 0:
            raise ValueError(f"Workspace reach_mm must be > 0, got {self.reach_mm}")


# --- exact distances (box frame) ------------------------------------------------------------

def _seg_box_dist2(px, py, pz, dx, dy, dz, hx, hy, hz) -> float:
    return _seg_box_closest(px, py, pz, dx, dy, dz, hx, hy, hz)[0]


def _seg_box_closest(px, py, pz, dx, dy, dz, hx, hy, hz) -> Tuple[float, float]:
    """Squared distance between the segment p + s d, s in [0, 1], and the box |u_i| <= h_i,
    and the segment parameter s of the closest point.

    Exact: per axis the squared excess ``max(0, |u| - h)^2`` is quadratic between the parameters
    where the segment crosses the slab planes, so the minimum of the sum is found piece by piece.
    (The three axes are written out: this runs thousands of times per plan.)
    """
    bps = [0.0, 1.0]
    if dx != 0.0:
        s = (hx - px) / dx
        if 0.0 < s < 1.0:
            bps.append(s)
        s = (-hx - px) / dx
        if 0.0 < s < 1.0:
            bps.append(s)
    if dy != 0.0:
        s = (hy - py) / dy
        if 0.0 < s < 1.0:
            bps.append(s)
        s = (-hy - py) / dy
        if 0.0 < s < 1.0:
            bps.append(s)
    if dz != 0.0:
        s = (hz - pz) / dz
        if 0.0 < s < 1.0:
            bps.append(s)
        s = (-hz - pz) / dz
        if 0.0 < s < 1.0:
            bps.append(s)
    if len(bps) > 2:
        bps.sort()
    best, best_s = math.inf, 0.0
    for k in range(len(bps) - 1):
        lo, hi = bps[k], bps[k + 1]
        mid = 0.5 * (lo + hi)
        a = b = c = 0.0
        u = px + mid * dx
        if u > hx:
            off = px - hx
            a += dx * dx
            b += 2.0 * off * dx
            c += off * off
        elif u < -hx:
            off = px + hx
            a += dx * dx
            b += 2.0 * off * dx
            c += off * off
        u = py + mid * dy
        if u > hy:
            off = py - hy
            a += dy * dy
            b += 2.0 * off * dy
            c += off * off
        elif u < -hy:
            off = py + hy
            a += dy * dy
            b += 2.0 * off * dy
            c += off * off
        u = pz + mid * dz
        if u > hz:
            off = pz - hz
            a += dz * dz
            b += 2.0 * off * dz
            c += off * off
        elif u < -hz:
            off = pz + hz
            a += dz * dz
            b += 2.0 * off * dz
            c += off * off
        if a > 0.0:
            s = -b / (2.0 * a)
            s = lo if s < lo else (hi if s > hi else s)
        else:
            s = lo
        v = (a * s + b) * s + c
        if v < best:
            best, best_s = v, s
            if best <= 0.0:
                return 0.0, s
        if s < hi - 1e-9:
            # f is convex: a piece whose minimum lies before its right end holds the global one
            # (sliver pieces between nearly equal breakpoints are not trusted for this)
            return best, best_s
    return best, best_s


def segment_box_distance(p0, p1, box: Box) -> float:
    """Exact Euclidean distance (mm) between the segment ``p0 p1`` (world mm) and ``box``.

    Returns 0 when they intersect.
    """
    a = box.to_box_frame(np.asarray([p0, p1], dtype=float))
    h = box.size_mm / 2.0
    d = a[1] - a[0]
    return math.sqrt(max(0.0, _seg_box_dist2(a[0, 0], a[0, 1], a[0, 2], d[0], d[1], d[2], h[0], h[1], h[2])))


class _BoxGeom:
    __slots__ = ("cx", "cy", "cz", "c", "s", "hx", "hy", "hz", "index")

    def __init__(self, box: Box, index: int):
        self.cx, self.cy, self.cz = (float(v) for v in box.center_mm)
        yaw = math.radians(box.yaw_deg)
        self.c, self.s = math.cos(yaw), math.sin(yaw)
        self.hx, self.hy, self.hz = (float(v) / 2.0 for v in box.size_mm)
        self.index = index

    def local(self, p: Vec) -> Vec:
        dx, dy = p[0] - self.cx, p[1] - self.cy
        return (self.c * dx + self.s * dy, -self.s * dx + self.c * dy, p[2] - self.cz)

    def local_dir(self, v: Vec) -> Vec:
        return (self.c * v[0] + self.s * v[1], -self.s * v[0] + self.c * v[1], v[2])

    def world_dir(self, v: Vec) -> Vec:
        return (self.c * v[0] - self.s * v[1], self.s * v[0] + self.c * v[1], v[2])

    def point_dist(self, u: Vec) -> float:
        ex = abs(u[0]) - self.hx
        ey = abs(u[1]) - self.hy
        ez = abs(u[2]) - self.hz
        ex = ex if ex > 0.0 else 0.0
        ey = ey if ey > 0.0 else 0.0
        ez = ez if ez > 0.0 else 0.0
        return math.sqrt(ex * ex + ey * ey + ez * ez)

    def world_point_dist(self, x: float, y: float, z: float) -> float:
        """Distance (mm) of the world point ``(x, y, z)`` to the box: ``point_dist(local(p))``
        written out (the planner's per-step and per-bisection hot path)."""
        dx, dy = x - self.cx, y - self.cy
        c, s = self.c, self.s
        ex = abs(c * dx + s * dy) - self.hx
        ey = abs(-s * dx + c * dy) - self.hy
        ez = abs(z - self.cz) - self.hz
        ex = ex if ex > 0.0 else 0.0
        ey = ey if ey > 0.0 else 0.0
        ez = ez if ez > 0.0 else 0.0
        return math.sqrt(ex * ex + ey * ey + ez * ez)

    def segment_dist(self, u: Vec, du: Vec) -> float:
        return math.sqrt(_seg_box_dist2(u[0], u[1], u[2], du[0], du[1], du[2], self.hx, self.hy, self.hz))

    def segment_dist_slope(self, u: Vec, du: Vec, v: Vec) -> Tuple[float, float]:
        """Distance of the segment ``u + s du`` to the box and its derivative when the segment
        translates with velocity ``v`` (all box frame). The derivative is ``n . v`` with ``n`` the
        unit vector from the box's closest point to the segment's (0 slope when touching)."""
        d2, s = _seg_box_closest(u[0], u[1], u[2], du[0], du[1], du[2], self.hx, self.hy, self.hz)
        if d2 <= 0.0:
            return 0.0, 0.0
        x = (u[0] + s * du[0], u[1] + s * du[1], u[2] + s * du[2])
        nx = x[0] - (self.hx if x[0] > self.hx else (-self.hx if x[0] < -self.hx else x[0]))
        ny = x[1] - (self.hy if x[1] > self.hy else (-self.hy if x[1] < -self.hy else x[1]))
        nz = x[2] - (self.hz if x[2] > self.hz else (-self.hz if x[2] < -self.hz else x[2]))
        dist = math.sqrt(d2)
        return dist, (nx * v[0] + ny * v[1] + nz * v[2]) / dist


class ClearanceModel:
    """Clearance constraints of one scene: boxes, tool, margin, floor and reach.

    Constraint values are "slacks" in mm (>= 0 means satisfied):

    * box ``i``: distance between the capsule axis and the box minus (radius + margin);
    * ``floor``: height of the capsule's lowest point above ``floor_z + floor_clearance``;
    * ``reach``: ``reach_mm`` minus the wrist centre's horizontal distance from the J1 axis, or
      the gap below the ceiling ``shoulder_height_mm + reach_mm`` of the wrist centre and the
      TCP, whichever is smaller.

    Parameters
    ----------
    boxes : sequence of Box
    tool : Tool
    clearance_mm : float
        Margin every box is grown by (on top of the capsule radius), mm, >= 0.
    workspace : Workspace
    """

    def __init__(self, boxes: Sequence[Box], tool: Tool, clearance_mm: float, workspace: Workspace):
        self.boxes = [_BoxGeom(b, i) for i, b in enumerate(boxes)]
        self.tool = tool
        self.clearance_mm = float(clearance_mm)
        self.workspace = workspace
        self.required = tool.radius_mm + self.clearance_mm
        self.length = tool.length_mm
        self.half = tool.length_mm / 2.0
        self.floor_req = workspace.floor_z_mm + tool.radius_mm + workspace.floor_clearance_mm
        self.wrist_lever = tool.length_mm + workspace.wrist_offset_mm
        self.ceiling = workspace.shoulder_height_mm + workspace.reach_mm
        self.n_constraints = len(self.boxes) + 2
        self._nb = len(self.boxes)
        self.names = [f"box {i}" for i in range(len(self.boxes))] + ["floor", "reach"]
        # lever arm of each constraint's moving points (for the Lipschitz constant)
        self.levers = [self.length] * len(self.boxes) + [self.length, self.wrist_lever]
        self._exact_cache = {}

    def exact_slack(self, k: int, p: Vec, z: Vec) -> float:
        """Exact slack of constraint ``k`` (memoised per pose within this model)."""
        # consecutive steps and the decimation pass revisit the same poses: evaluate each once
        key = (k, p, z)
        v = self._exact_cache.get(key)
        if v is None:
            if len(self._exact_cache) > 8192:
                self._exact_cache.clear()
            v = self._exact_cache[key] = self.slack(k, p, z, True)
        return v

    # -- values at one pose ------------------------------------------------------------------
    def slack(self, k: int, p: Vec, z: Vec, exact: bool = True) -> float:
        """Slack (mm) of constraint ``k`` with the TCP at ``p`` and tool z axis ``z``.

        With ``exact=False`` a cheap lower bound may be returned for boxes (bounding sphere of
        the axis segment); floor and reach are always exact.
        """
        nb = self._nb
        if k < nb:
            g = self.boxes[k]
            if not exact:
                # g.world_point_dist(axis midpoint) written out: the bisection's inner call
                half = self.half
                dx, dy = p[0] - half * z[0] - g.cx, p[1] - half * z[1] - g.cy
                c, s = g.c, g.s
                ex = abs(c * dx + s * dy) - g.hx
                ey = abs(-s * dx + c * dy) - g.hy
                ez = abs(p[2] - half * z[2] - g.cz) - g.hz
                ex = ex if ex > 0.0 else 0.0
                ey = ey if ey > 0.0 else 0.0
                ez = ez if ez > 0.0 else 0.0
                return math.sqrt(ex * ex + ey * ey + ez * ez) - half - self.required
            # g.local(p) and g.local_dir(-L z) written out
            L = self.length
            c, s = g.c, g.s
            ex, ey = p[0] - g.cx, p[1] - g.cy
            vx, vy = -L * z[0], -L * z[1]
            d2 = _seg_box_closest(c * ex + s * ey, -s * ex + c * ey, p[2] - g.cz,
                                  c * vx + s * vy, -s * vx + c * vy, -L * z[2], g.hx, g.hy, g.hz)[0]
            return math.sqrt(d2) - self.required
        if k == nb:
            flange = p[2] - self.length * z[2]
            low = flange if flange < p[2] else p[2]  # min(p[2], flange)
            return low - self.floor_req
        lev = self.wrist_lever
        radial = self.workspace.reach_mm - math.hypot(p[0] - lev * z[0], p[1] - lev * z[1])
        wrist = p[2] - lev * z[2]
        high = self.ceiling - (wrist if wrist > p[2] else p[2])  # max(p[2], wrist)
        return radial if radial < high else high

    def pose_slacks(self, p: Vec, q: Quat) -> List[float]:
        """Exact slack of every constraint at one pose (boxes first, then floor, reach)."""
        z = tool_z(q)
        return [self.slack(k, p, z, True) for k in range(self.n_constraints)]

    def box_clearance(self, p: Vec, q: Quat) -> float:
        """Distance (mm) between the capsule surface and the nearest box (inf without boxes)."""
        z = tool_z(q)
        best = math.inf
        for k in range(len(self.boxes)):
            best = min(best, self.slack(k, p, z, True) + self.clearance_mm)
        return best

    # -- swept motion ------------------------------------------------------------------------
    def motion_is_clear(self, p0: Vec, q0: Quat, p1: Vec, q1: Quat,
                        resolution_mm: float = 0.02, max_evaluations: int = 4000) -> Tuple[bool, str]:
        """Certify the straight-line, slerp-orientation motion from pose 0 to pose 1.

        Returns
        -------
        ok : bool
            True only if every constraint is proven >= 0 along the whole motion.
        reason : str
            Empty when ok; otherwise which constraint fails and where (motion fraction).
        """
        d = (p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2])
        trans = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        theta = quat_angle(q0, q1)
        z0, z1 = tool_z(q0), tool_z(q1)
        budget = [max_evaluations]
        # slerp = rotation about one fixed world axis w: z(t) = Rot(w, t * theta) z0 (Rodrigues)
        qr = quat_mul(q1, (q0[0], -q0[1], -q0[2], -q0[3]))
        if qr[0] < 0.0:
            qr = (-qr[0], -qr[1], -qr[2], -qr[3])
        vn = math.sqrt(qr[1] * qr[1] + qr[2] * qr[2] + qr[3] * qr[3])
        ax = (qr[1] / vn, qr[2] / vn, qr[3] / vn) if vn > 0.0 else (0.0, 0.0, 1.0)
        wxz = (ax[1] * z0[2] - ax[2] * z0[1], ax[2] * z0[0] - ax[0] * z0[2], ax[0] * z0[1] - ax[1] * z0[0])
        wdz = ax[0] * z0[0] + ax[1] * z0[1] + ax[2] * z0[2]
        full = 2.0 * math.atan2(vn, qr[0])

        def pose_at(t: float):
            p = (p0[0] + t * d[0], p0[1] + t * d[1], p0[2] + t * d[2])
            if t == 0.0:
                return p, z0
            if t == 1.0:
                return p, z1
            c, sn = math.cos(t * full), math.sin(t * full)
            k = wdz * (1.0 - c)
            return p, (z0[0] * c + wxz[0] * sn + ax[0] * k, z0[1] * c + wxz[1] * sn + ax[1] * k,
                       z0[2] * c + wxz[2] * sn + ax[2] * k)

        if theta > 1e-12:
            # the capsule axis direction moves at theta * |w x z| (constant along the motion):
            # a roll about the tool axis does not move the capsule at all
            theta = theta * min(1.0, math.sqrt(wxz[0] * wxz[0] + wxz[1] * wxz[1] + wxz[2] * wxz[2]))
        if theta <= 1e-12:
            return self._translation_is_clear(p0, p1, d, z0)
        pm = (0.5 * (p0[0] + p1[0]), 0.5 * (p0[1] + p1[1]), 0.5 * (p0[2] + p1[2]))
        nb = self._nb
        slack = self.slack
        for k in range(self.n_constraints):
            if k < nb:  # _whole_motion_clear of a box, written out
                if self.boxes[k].world_point_dist(pm[0], pm[1], pm[2]) - 0.5 * trans - self.length \
                        - self.required >= 0.0:
                    continue
            elif self._whole_motion_clear(k, p0, p1, pm, trans):
                continue
            K = trans + self.levers[k] * theta
            pa, za = p0, z0
            pb, zb = p1, z1
            ga = slack(k, pa, za, False)
            gb = slack(k, pb, zb, False)
            if 0.5 * (ga + gb) - 0.5 * K >= 0.0:
                continue
            ga = self.exact_slack(k, pa, za)
            gb = self.exact_slack(k, pb, zb)
            if ga < 0.0:
                return False, f"{self.names[k]} violated at motion fraction 0.00 (slack {ga:.2f} mm)"
            if gb < 0.0:
                return False, f"{self.names[k]} violated at motion fraction 1.00 (slack {gb:.2f} mm)"
            stack = [(0.0, 1.0, ga, gb)]
            while stack:
                ta, tb, ga, gb = stack.pop()
                w = tb - ta
                if 0.5 * (ga + gb) - 0.5 * K * w >= 0.0:
                    continue
                if K * w < resolution_mm:
                    return False, f"{self.names[k]} cannot be certified near motion fraction {ta:.3f}"
                budget[0] -= 1
                if budget[0] < 0:
                    return False, f"{self.names[k]}: certification budget exhausted"
                tm = 0.5 * (ta + tb)
                # (not named pm: the next constraint's whole-motion test needs the TCP midpoint)
                pt, zt = pose_at(tm)
                gm = slack(k, pt, zt, False)
                if 0.5 * (ga + gm) - 0.25 * K * w < 0.0 or 0.5 * (gm + gb) - 0.25 * K * w < 0.0:
                    gm = slack(k, pt, zt, True)
                if gm < 0.0:
                    return False, f"{self.names[k]} violated at motion fraction {tm:.3f} (slack {gm:.2f} mm)"
                stack.append((ta, tm, ga, gm))
                stack.append((tm, tb, gm, gb))
        return True, ""

    def _whole_motion_clear(self, k: int, p0: Vec, p1: Vec, pm: Vec, trans: float) -> bool:
        """Orientation-free sufficient test: the whole capsule stays within ``trans / 2 + lever``
        of the TCP midpoint ``pm`` (boxes), no lower than the lower TCP minus the length (floor),
        and the wrist within ``lever`` of the TCP segment, whose point farthest from the J1 axis is
        an end (reach)."""
        nb = len(self.boxes)
        if k < nb:
            return self.boxes[k].world_point_dist(pm[0], pm[1], pm[2]) - 0.5 * trans - self.length \
                - self.required >= 0.0
        if k == nb:
            return min(p0[2], p1[2]) - self.length - self.floor_req >= 0.0
        far = max(math.hypot(p0[0], p0[1]), math.hypot(p1[0], p1[1]))
        return far + self.wrist_lever <= self.workspace.reach_mm and \
            max(p0[2], p1[2]) + self.wrist_lever <= self.ceiling

    def _translation_is_clear(self, p0: Vec, p1: Vec, d: Vec, z: Vec) -> Tuple[bool, str]:
        """Exact certificate for a pure translation (constant orientation).

        The distance between a translating segment and a convex box is convex in time, so on
        any interval it lies above both end tangents; their intersection (or the lower end
        value when the function is monotone) bounds the minimum. Floor height is the minimum of
        two linear functions and the wrist's distance from the J1 axis is convex, so both floor and reach slacks
        are concave and attain their minimum at an end.
        """
        nb = len(self.boxes)
        for k in (nb, nb + 1):
            for p in (p0, p1):
                g = self.exact_slack(k, p, z)
                if g < 0.0:
                    return False, f"{self.names[k]} violated at motion fraction {0.0 if p is p0 else 1.0:.2f} (slack {g:.2f} mm)"
        trans = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        L = self.length
        for k, g in enumerate(self.boxes):
            lb0 = self.slack(k, p0, z, False)
            lb1 = self.slack(k, p1, z, False)
            if 0.5 * (lb0 + lb1) - 0.5 * trans >= 0.0:
                continue
            du = g.local_dir((-L * z[0], -L * z[1], -L * z[2]))
            v = g.local_dir(d)
            u0 = g.local(p0)
            req = self.required

            def at(t: float):
                u = (u0[0] + t * v[0], u0[1] + t * v[1], u0[2] + t * v[2])
                dist, slope = g.segment_dist_slope(u, du, v)
                return dist - req, slope

            ga, sa = at(0.0)
            gb, sb = at(1.0)
            if ga < 0.0 or gb < 0.0:
                t = 0.0 if ga < 0.0 else 1.0
                return False, f"{self.names[k]} violated at motion fraction {t:.2f} (slack {min(ga, gb):.2f} mm)"
            stack = [(0.0, 1.0, ga, sa, gb, sb)]
            evaluations = 0
            while stack:
                ta, tb, ga, sa, gb, sb = stack.pop()
                if sa >= 0.0 or sb <= 0.0:
                    continue  # monotone on the interval: the minimum is an end value (>= 0)
                # tangents ga + sa (t - ta) and gb + sb (t - tb) meet at the lowest possible point
                t_star = (gb - ga + sa * ta - sb * tb) / (sa - sb)
                bound = ga + sa * (t_star - ta)
                if bound >= 0.0:
                    continue
                evaluations += 1
                if evaluations > 200 or (tb - ta) * trans < 1e-3:
                    return False, f"{self.names[k]} cannot be certified near motion fraction {ta:.3f}"
                tm = min(max(t_star, ta + 0.1 * (tb - ta)), tb - 0.1 * (tb - ta))
                gm, sm = at(tm)
                if gm < 0.0:
                    return False, f"{self.names[k]} violated at motion fraction {tm:.3f} (slack {gm:.2f} mm)"
                stack.append((ta, tm, ga, sa, gm, sm))
                stack.append((tm, tb, gm, sm, gb, sb))
        return True, ""
