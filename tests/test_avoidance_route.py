"""The planner's route geometry in C++ (cpp/include/assys/route.hpp) against the Python it replaced.

The reference functions below are the planner's previous pure-Python code (commit 0a3c4b2's
``route_lengths`` and ``_build_plan`` helpers), kept here as the truth the C++ must reproduce bit
for bit: plans are compared with that commit's by ``bench/bench_avoidance.py --identity``. The
norm is compared with Python's own ``math.hypot`` / ``math.dist``; the route lengths also against
closed-form geometry (straight line when nothing is in the way, the rectangle's half perimeter).
"""

import math
import random

import numpy as np
import pytest

from assys import _core
from assys.avoidance import AvoidanceConfig, plan_avoidance
from assys.avoidance.clearance import ClearanceModel, Tool, Workspace
from assys.avoidance.planner import route_lengths
from assys.avoidance.scenarios import random_scene
from assys.box import Box
from assys.transforms import quat_from_pose, quat_mul, tool_z, wpr_from_quats

_FAR = 1.0e6
_TWO_PI = 2.0 * math.pi


# --- reference: the previous Python implementation -----------------------------------------


def _taut(points, turn_sign):
    stack = []
    for pt in points:
        while len(stack) >= 2:
            (ax, ay), (bx, by) = stack[-2], stack[-1]
            cross = (bx - ax) * (pt[1] - by) - (by - ay) * (pt[0] - bx)
            if cross * turn_sign > 0.0:
                break
            stack.pop()
        stack.append(pt)
    return sum(map(math.dist, stack, stack[1:]))


def _around_ccw(u, g, hx, hy, corner_ok, corner_angles):
    corners = ((hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy))
    a_u = math.atan2(u[1], u[0])
    sweep = (math.atan2(g[1], g[0]) - a_u) % _TWO_PI
    passed = sorted([((corner_angles[k] - a_u) % _TWO_PI, k) for k in range(4)])
    path = [(u[0], u[1])]
    for a, k in passed:
        if a < sweep:
            if not corner_ok[k]:
                return _FAR
            path.append(corners[k])
    path.append((g[0], g[1]))
    return _taut(path, 1.0)


def reference_route_lengths(u, g, hx, hy, hz, corner_ok=(True, True, True, True)):
    direct = math.dist(u, g)
    dx, dy = g[0] - u[0], g[1] - u[1]
    d_h = math.hypot(dx, dy)
    t_in, t_out = 0.0, 1.0
    for p0, d, h in ((u[0], dx, hx), (u[1], dy, hy)):
        if d == 0.0:
            if abs(p0) > h:
                t_in, t_out = 1.0, 0.0
            continue
        t1, t2 = (-h - p0) / d, (h - p0) / d
        near = t2 if t2 < t1 else t1
        far = t2 if t2 > t1 else t1
        if near > t_in:
            t_in = near
        if far < t_out:
            t_out = far
    if t_in >= t_out:
        top = direct
    else:
        top = _taut([(0.0, u[2]), (t_in * d_h, hz), (t_out * d_h, hz), (d_h, g[2])], -1.0)
    if (abs(u[0]) < hx and abs(u[1]) < hy) or (abs(g[0]) < hx and abs(g[1]) < hy):
        return top, _FAR, _FAR
    rise = g[2] - u[2]
    angles = (math.atan2(-hy, hx), math.atan2(hy, hx), math.atan2(hy, -hx), math.atan2(-hy, -hx))
    ccw = math.hypot(_around_ccw(u, g, hx, hy, corner_ok, angles), rise)
    mirrored = (corner_ok[1], corner_ok[0], corner_ok[3], corner_ok[2])
    cw = math.hypot(_around_ccw((u[0], -u[1]), (g[0], -g[1]), hx, hy, mirrored, angles), rise)
    return top, ccw, cw


def _rotvec_deg(q0, q1):
    qd = quat_mul(q1, (q0[0], -q0[1], -q0[2], -q0[3]))
    if qd[0] < 0:
        qd = tuple(-c for c in qd)
    s = math.sqrt(qd[1] ** 2 + qd[2] ** 2 + qd[3] ** 2)
    if s < 1e-12:
        return 0.0, 0.0, 0.0
    k = math.degrees(2.0 * math.atan2(s, qd[0])) / s
    return k * qd[1], k * qd[2], k * qd[3]


def _same_straight_motion(points, quats, i, j):
    z0 = tool_z(quats[i])
    for k in range(i + 1, j + 1):
        z = tool_z(quats[k])
        if abs(z[0] - z0[0]) + abs(z[1] - z0[1]) + abs(z[2] - z0[2]) > 1e-12:
            return False
    a, b = points[i], points[j]
    d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    if dd == 0.0:
        return False
    last = 0.0
    for k in range(i + 1, j):
        p = points[k]
        v = (p[0] - a[0], p[1] - a[1], p[2] - a[2])
        t = (v[0] * d[0] + v[1] * d[1] + v[2] * d[2]) / dd
        off = (v[0] - t * d[0], v[1] - t * d[1], v[2] - t * d[2])
        if t < last or t > 1.0 or off[0] * off[0] + off[1] * off[1] + off[2] * off[2] > 1e-18 * max(dd, 1.0):
            return False
        last = t
    return True


def reference_plan_arrays(model, points, quats, k):
    n = len(points)
    idx = [0]
    i = 0
    while i < n - 1:
        span = k
        while True:
            j = min(i + span, n - 1)
            if (
                j == i + 1
                or _same_straight_motion(points, quats, i, j)
                or model.motion_is_clear(points[i], quats[i], points[j], quats[j])[0]
            ):
                break
            span = max(1, min(span, j - i) // 2)
        idx.append(j)
        i = j
    poses = np.empty((n, 6))
    poses[:, :3] = points
    poses[:, 3:] = wpr_from_quats(quats)
    rot = [_rotvec_deg(quats[i], quats[i + 1]) for i in range(n - 1)]
    inc = [(b[0] - a[0], b[1] - a[1], b[2] - a[2], r[0], r[1]) for a, b, r in zip(points, points[1:], rot)]
    return (
        poses,
        poses[idx],
        np.asarray(idx),
        np.array(inc, dtype=float).reshape(n - 1, 5),
        np.array(rot, dtype=float).reshape(n - 1, 3),
        model.min_box_clearance(points, quats),
    )


# --- tests ----------------------------------------------------------------------------------


def test_norm_equals_python_hypot_and_dist_bit_for_bit():
    rng = random.Random(7)
    for _ in range(100_000):
        v = [rng.uniform(-2000.0, 2000.0) * 10 ** rng.uniform(-8, 1) for _ in range(3)]
        assert _core.python_norm(v[:2]) == math.hypot(v[0], v[1])
        assert _core.python_norm(v) == math.hypot(*v) == math.dist(v, (0.0, 0.0, 0.0))
    for v in ([3.0, 4.0], [0.0, 0.0], [1e-310, 3e-310], [1e300, 1e300], [-0.0, 5.0]):
        assert _core.python_norm(v) == math.hypot(*v)
    assert math.isnan(_core.python_norm([math.nan, 1.0]))
    assert _core.python_norm([math.inf, math.nan]) == math.inf
    with pytest.raises(ValueError, match="1 to 8 values"):
        _core.python_norm([])


def test_route_lengths_equal_the_python_reference_bit_for_bit():
    rng = random.Random(3)
    for i in range(50_000):
        u = tuple(rng.uniform(-600.0, 600.0) for _ in range(3))
        g = tuple(rng.uniform(-600.0, 600.0) for _ in range(3))
        if i % 5 == 0:
            g = (g[0], u[1], g[2])  # plan-view line parallel to x: the d == 0 slab
        if i % 7 == 0:
            g = (u[0], g[1], g[2])
        hx, hy, hz = rng.uniform(20.0, 300.0), rng.uniform(20.0, 300.0), rng.uniform(20.0, 400.0)
        ok = tuple(rng.random() > 0.2 for _ in range(4))
        assert _core.route_lengths(u, g, hx, hy, hz, ok) == reference_route_lengths(u, g, hx, hy, hz, ok)


def test_route_lengths_against_closed_form_geometry():
    # nothing in the way: every route is the straight line (sides: the footprint is not passed)
    top, ccw, cw = route_lengths((500.0, 300.0, 0.0), (500.0, 600.0, 0.0), 100.0, 100.0, 50.0)
    assert top == pytest.approx(300.0)
    # straight across the middle of a 200 x 200 footprint at its height: sides go round two
    # corners (taut string from (-300, 0) via (-100, +-100), (100, +-100) to (300, 0))
    top, ccw, cw = route_lengths((-300.0, 0.0, 50.0), (300.0, 0.0, 50.0), 100.0, 100.0, 50.0)
    side = 2 * math.hypot(200.0, 100.0) + 200.0
    assert top == pytest.approx(600.0) and ccw == pytest.approx(side) and cw == pytest.approx(side)
    # over a box 100 higher than both ends: up 100 at the footprint edge, across, down
    top, _, _ = route_lengths((-300.0, 0.0, 0.0), (300.0, 0.0, 0.0), 100.0, 100.0, 100.0)
    assert top == pytest.approx(2 * math.hypot(200.0, 100.0) + 200.0)
    # a ruled-out corner closes that side only; a start above the footprint closes both
    _, ccw, cw = route_lengths(
        (-300.0, 0.0, 50.0), (300.0, 0.0, 50.0), 100.0, 100.0, 50.0, (True, False, True, True)
    )  # corner (hx, hy): on one side's way only
    assert min(ccw, cw) == pytest.approx(side) and max(ccw, cw) >= _FAR
    _, ccw, cw = route_lengths((0.0, 0.0, 300.0), (300.0, 0.0, 50.0), 100.0, 100.0, 50.0)
    assert ccw == cw == _FAR


def test_plan_arrays_equal_the_python_reference_on_suite_plans():
    cfg = AvoidanceConfig()
    checked = 0
    for seed in range(40):
        sc = random_scene(seed, clearance_mm=cfg.clearance_mm)
        plan = plan_avoidance(sc.start_pose, sc.goal_pose, sc.boxes, sc.tool, cfg)
        model = ClearanceModel(sc.boxes, sc.tool, cfg.clearance_mm, cfg.workspace)
        points = [tuple(map(float, row[:3])) for row in plan.waypoints]
        quats = [quat_from_pose(row) for row in plan.waypoints]  # real waypoint orientations
        got = _core.plan_arrays(model, points, quats, cfg.decimation)
        want = reference_plan_arrays(model, points, quats, cfg.decimation)
        for a, b in zip(got[:5], want[:5]):
            assert a.shape == b.shape and np.array_equal(a, b)
        assert got[5] == want[5]
        checked += len(points)
    assert checked > 400


def test_plan_arrays_and_view_refuse_bad_input():
    model = ClearanceModel([Box((800.0, 0.0, 100.0), (200.0, 200.0, 200.0))], Tool(), 20.0, Workspace())
    q = (0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="one quaternion per point"):
        _core.plan_arrays(model, [(0.0, 0.0, 500.0)], [], 4)
    with pytest.raises(ValueError, match="decimation must be >= 1"):
        _core.plan_arrays(model, [(0.0, 0.0, 500.0)], [q], 0)
    view = _core.RouteView(model, 400.0, 10.0)
    assert view.view((0.0, 0.0, 500.0), (100.0, 0.0, 500.0))[0] == -1  # 700 mm away: no governing box
    k, gap, *rest = view.view((600.0, 0.0, 100.0), (1000.0, 0.0, 100.0))
    assert k == 0 and gap == pytest.approx(100.0 - 45.0)
    u, ug, half, line_gap = rest[:3], rest[3:6], rest[6:9], rest[9]
    assert u == pytest.approx([-200.0, 0.0, 0.0]) and ug == pytest.approx([200.0, 0.0, 0.0])
    assert half == pytest.approx([145.0, 145.0, 145.0]) and line_gap < 0.0
    top, ccw, cw = reference_route_lengths(tuple(u), tuple(ug), *half, view.corner_ok[0])
    assert rest[10] == top - min(ccw, cw) and rest[11] == cw - ccw


def test_rotate_towards_twin_equals_the_pose_module_bit_for_bit():
    from assys.transforms import quat_axis_angle, quat_rotate_towards

    rng = random.Random(11)
    for i in range(30_000):
        axis = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1))
        q = quat_mul(quat_axis_angle(axis, rng.uniform(-3.1, 3.1)), (0.0, 1.0, 0.0, 0.0))
        z = tool_z(q)
        if i % 10 == 0:
            target = (-z[0], -z[1], -z[2])  # opposite: the fixed orthogonal axis branch
        elif i % 10 == 1:
            target = z  # already there
        else:
            target = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1))
        limit = rng.choice([math.radians(30.0), rng.uniform(0.0, 3.2)])
        assert _core.quat_rotate_towards(q, target, limit) == quat_rotate_towards(q, target, limit)


def test_engine_inputs_are_the_documented_box_frame_geometry():
    box = Box((800.0, 100.0, 150.0), (240.0, 160.0, 300.0), yaw_deg=25.0)
    model = ClearanceModel([box], Tool(), 20.0, Workspace())
    view = _core.RouteView(model, 400.0, 10.0, _FAR)
    rng = random.Random(5)
    seen_box = seen_free = 0
    for _ in range(3000):
        p = (rng.uniform(300.0, 1300.0), rng.uniform(-400.0, 600.0), rng.uniform(50.0, 700.0))
        pg = (rng.uniform(300.0, 1300.0), rng.uniform(-400.0, 600.0), rng.uniform(50.0, 700.0))
        k, *inputs = view.inputs(p, pg)
        k_ref, gap = model.nearest_box(p)
        if k_ref < 0 or gap > 400.0:
            assert k == -1
            assert inputs == [pg[0] - p[0], pg[1] - p[1], pg[2] - p[2]] + [_FAR] * 9 + [0.0, 0.0]
            seen_free += 1
            continue
        assert k == 0
        req = model.required
        u, ug = box.box_from_world_point(p), box.box_from_world_point(pg)
        hx, hy, hz = (h + req for h in box.half_size_mm)
        line_gap = model.box_segment_distance(0, p, pg) - req - min(model.box_point_distance(0, pg) - req, 10.0)
        if line_gap < 0.0:
            top, ccw, cw = reference_route_lengths(u, ug, hx, hy, hz, view.corner_ok[0])
            ways = [top - min(ccw, cw), cw - ccw]
        else:
            ways = [0.0, 0.0]
        assert (
            inputs
            == [
                ug[0] - u[0],
                ug[1] - u[1],
                ug[2] - u[2],
                u[0] - hx,
                -u[0] - hx,
                u[1] - hy,
                -u[1] - hy,
                abs(u[0]) - hx,
                abs(u[1]) - hy,
                u[2] - hz,
                gap,
                line_gap,
            ]
            + ways
        )
        seen_box += 1
    assert seen_box > 500 and seen_free > 500


def test_per_step_calls_take_tuples_fast_and_other_sequences_the_same_way():
    model = ClearanceModel([Box((800.0, 0.0, 100.0), (200.0, 200.0, 200.0))], Tool(), 20.0, Workspace())
    q = (0.0, 1.0, 0.0, 0.0)
    a = model.motion_is_clear((600.0, 300.0, 400.0), q, (620.0, 310.0, 390.0), q)
    assert a == model.motion_is_clear([600, 300, 400], np.array(q), np.array([620.0, 310.0, 390.0]), list(q))
    assert a == (True, "")
    view = _core.RouteView(model, 400.0, 10.0, _FAR)
    assert view.inputs((600.0, 0.0, 100.0), (1000.0, 0.0, 100.0)) == view.inputs(
        [600, 0, 100], np.array([1000.0, 0, 100])
    )
    assert _core.quat_rotate_towards(q, (0.0, 0.3, -0.9), 0.2) == _core.quat_rotate_towards(
        [0, 1, 0, 0], [0, 0.3, -0.9], 0.2
    )
    with pytest.raises(TypeError, match="p0 must be 3 numbers"):
        model.motion_is_clear((1.0, 2.0), q, (1.0, 2.0, 3.0), q)
    with pytest.raises(TypeError, match="goal must be 3 numbers"):
        view.inputs((1.0, 2.0, 3.0), "abc")
    with pytest.raises(TypeError, match="q must be 4 numbers"):
        _core.quat_rotate_towards((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), 0.1)


def test_plan_arrays_take_lists_tuples_and_arrays_alike():
    model = ClearanceModel([Box((800.0, 0.0, 100.0), (200.0, 200.0, 200.0))], Tool(), 20.0, Workspace())
    pts = [(600.0 + 10 * i, 300.0, 400.0) for i in range(9)]
    qs = [(0.0, 1.0, 0.0, 0.0)] * 9
    a = _core.plan_arrays(model, pts, qs, 4)
    b = _core.plan_arrays(model, tuple(pts), np.array(qs), 4)
    assert all(np.array_equal(x, y) for x, y in zip(a[:5], b[:5])) and a[5] == b[5]
    assert a[2].tolist() == [0, 4, 8]  # a straight line: every 4th waypoint and the last
    with pytest.raises(TypeError, match="points must be a sequence"):
        _core.plan_arrays(model, "abc", qs, 4)
