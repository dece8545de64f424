"""Capsule geometry: exact segment-box distance, certified swept motion, tool and workspace checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from assys.avoidance import Tool, Workspace, segment_box_distance
from assys.avoidance.clearance import ClearanceModel
from assys.box import Box
from assys.transforms import quat_from_pose


def _brute_segment_box(p0, p1, box, n=5001):
    s = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.asarray(p0) + s * (np.asarray(p1) - np.asarray(p0))
    return max(0.0, float(box.distance(pts).min()))


@pytest.mark.parametrize(
    "p0, p1, expected",
    [
        ((300, 0, 0), (300, 0, 500), 200.0),  # parallel to a face, 200 mm out
        ((-300, 150, 0), (300, 150, 0), 50.0),  # passes 50 mm beside the +y face
        ((200, 200, 0), (300, 300, 0), math.hypot(100, 100)),  # from the vertical edge's diagonal
        ((0, 0, 200), (0, 0, 300), 100.0),  # above the top
        ((-500, 0, 0), (500, 0, 0), 0.0),  # straight through
        ((200, 300, 300), (200, 300, 300), math.sqrt(100**2 + 200**2 + 200**2)),  # degenerate: a point to a corner
    ],
)
def test_segment_box_distance_hand_cases(p0, p1, expected):
    box = Box([0, 0, 0], [200, 200, 200])  # half sizes 100
    assert segment_box_distance(p0, p1, box) == pytest.approx(expected, abs=1e-9)


def test_segment_box_distance_matches_dense_sampling_on_random_yawed_boxes():
    rng = np.random.default_rng(7)
    for _ in range(100):
        box = Box(rng.uniform(-200, 200, 3), rng.uniform(50, 400, 3), rng.uniform(-180, 180))
        p0, p1 = rng.uniform(-600, 600, 3), rng.uniform(-600, 600, 3)
        exact = segment_box_distance(p0, p1, box)
        brute = _brute_segment_box(p0, p1, box)
        # dense sampling over-estimates by at most half a sample spacing
        spacing = np.linalg.norm(p1 - p0) / 5000
        assert exact <= brute + 1e-9
        assert exact >= brute - spacing / 2 - 1e-9


def test_tool_capsule_points_back_along_minus_tool_z():
    tool = Tool(150, 25)
    axis = tool.axis_world((500, 0, 300, 180, 0, 0))  # pointing straight down
    np.testing.assert_allclose(axis, [[500, 0, 300], [500, 0, 450]], atol=1e-9)
    axis = tool.axis_world((500, 0, 300, 180, -90, 0))  # tool z along +x: body trails towards -x
    np.testing.assert_allclose(axis[1], [350, 0, 300], atol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(length_mm=-1, radius_mm=10),
        dict(length_mm=0, radius_mm=10),
        dict(length_mm=100, radius_mm=-5),
        dict(length_mm=float("nan"), radius_mm=1),
    ],
)
def test_tool_rejects_bad_sizes(kwargs):
    with pytest.raises(ValueError, match="Tool"):
        Tool(**kwargs)


def test_workspace_rejects_bad_values():
    with pytest.raises(ValueError, match="reach_mm"):
        Workspace(reach_mm=0)
    with pytest.raises(ValueError, match="floor_clearance_mm"):
        Workspace(floor_clearance_mm=-1)


def _model(boxes, clearance=20.0):
    return ClearanceModel(boxes, Tool(150, 25), clearance, Workspace())


def _pose(x, y, z, w=180.0, p=0.0, r=0.0):
    pose = np.array([x, y, z, w, p, r], dtype=float)
    return (x, y, z), quat_from_pose(pose)


def test_pose_slacks_by_hand():
    box = Box.on_floor(800, 0, (200, 200, 300))  # x 700..900, top at 300
    model = _model([box])
    p, q = _pose(1000, 0, 200)  # TCP 100 mm beyond +x face, capsule straight up to z = 350
    box_slack, floor_slack, reach_slack = model.pose_slacks(p, q)
    assert box_slack == pytest.approx(100 - 25 - 20)
    assert floor_slack == pytest.approx(200 - 25 - 10)
    # wrist centre 250 mm above the TCP (tool down), 1000 mm from the J1 axis
    assert reach_slack == pytest.approx(1370 - 1000)


def test_reach_is_the_wrist_distance_from_the_j1_axis():
    # issue 9: "wrist-centre reach about 1.37 m from the J1 axis": height does not enter, the
    # horizontal radius of the wrist centre (not of the TCP) does
    model = _model([])
    for z in (100.0, 900.0, 1100.0):
        p, q = _pose(800, 600, z)  # radius 1000, tool down: wrist straight above the TCP
        assert model.pose_slacks(p, q)[-1] == pytest.approx(370.0)
    # the ceiling: the wrist at most reach_mm above the shoulder (450 + 1370 = 1820)
    p, q = _pose(800, 600, 1500)  # wrist at 1750
    assert model.pose_slacks(p, q)[-1] == pytest.approx(70.0)
    p, q = _pose(800, 600, 1600)
    assert model.pose_slacks(p, q)[-1] == pytest.approx(-30.0)
    # tool horizontal pointing +x (W, P, R = 0, 90, 0): the wrist sits 250 mm behind, towards -x
    p, q = (1300.0, 0.0, 300.0), quat_from_pose((1300, 0, 300, 0, 90, 0))
    assert model.pose_slacks(p, q)[-1] == pytest.approx(1370 - 1050)
    p, q = (1300.0, 0.0, 300.0), quat_from_pose((1300, 0, 300, 0, -90, 0))  # pointing -x: wrist at 1550
    assert model.pose_slacks(p, q)[-1] == pytest.approx(1370 - 1550)


def test_certificate_accepts_a_clear_pass_and_rejects_a_corner_cut():
    box = Box.on_floor(800, 0, (200, 200, 300))
    model = _model([box])
    # straight over the top at 100 mm above it (capsule up): clear
    a, qa = _pose(600, 0, 400)
    b, qb = _pose(1000, 0, 400)
    assert model.motion_is_clear(a, qa, b, qb)[0]
    # endpoints both clear, but the straight line cuts the top edge region: must be rejected
    a, qa = _pose(640, 0, 250)  # 60 mm beside the -x face (slack 15 mm)
    b, qb = _pose(800, 0, 400)  # 100 mm above the top (slack 55 mm); the line passes 4.6 mm from the edge
    assert model.pose_slacks(a, qa)[0] > 0 and model.pose_slacks(b, qb)[0] > 0
    ok, why = model.motion_is_clear(a, qa, b, qb)
    assert not ok and "box 0" in why


def test_certificate_sees_the_tool_body_swinging_into_the_box():
    # TCP stays 60 mm beside the +x face (clear), but turning the tool from pointing down to
    # pointing along +x swings the body back over the box: only the rotation collides
    box = Box.on_floor(800, 0, (200, 200, 600))
    model = _model([box])
    a, qa = _pose(960, 0, 400, 180, 0, 0)
    b, qb = _pose(960, 0, 400, 180, -90, 0)  # tool z = +x, body towards -x, into the box
    assert model.pose_slacks(a, qa)[0] > 0
    ok, why = model.motion_is_clear(a, qa, b, qb)
    assert not ok
    # the opposite turn swings the body away from the box: clear
    c, qc = _pose(960, 0, 400, 180, 90, 0)
    assert model.motion_is_clear(a, qa, c, qc)[0]


def test_certificate_is_never_optimistic_against_dense_sampling():
    """Random motions near boxes: whenever dense sampling finds a violation, the certificate rejects."""
    rng = np.random.default_rng(11)
    tool = Tool(150, 25)
    box = Box.on_floor(800, 0, (250, 250, 350), yaw_deg=30)
    model = ClearanceModel([box], tool, 20.0, Workspace(reach_mm=5000))
    rejected_with_violation = accepted = 0
    for _ in range(150):
        pa = np.array([800, 0, 0]) + rng.uniform([-300, -300, 80], [300, 300, 550])
        pb = pa + rng.uniform(-80, 80, 3)
        wa = (180 + rng.uniform(-60, 60), rng.uniform(-60, 60), rng.uniform(-180, 180))
        wb = (wa[0] + rng.uniform(-40, 40), wa[1] + rng.uniform(-40, 40), wa[2] + rng.uniform(-40, 40))
        a, qa = tuple(pa), quat_from_pose(np.r_[pa, wa])
        b, qb = tuple(pb), quat_from_pose(np.r_[pb, wb])
        ok, _ = model.motion_is_clear(a, qa, b, qb)
        # dense resampling with matrix slerp (scipy-free) of the tool axis
        from assys.transforms import rotation_from_wpr

        ra, rb = rotation_from_wpr(*wa), rotation_from_wpr(*wb)
        rel = ra.T @ rb
        ang = math.acos(np.clip((np.trace(rel) - 1) / 2, -1, 1))
        worst = math.inf
        for t in np.linspace(0, 1, 61):
            if ang > 1e-9:
                k = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
                k = k / np.linalg.norm(k)
                kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
                rt = ra @ (np.eye(3) + math.sin(t * ang) * kx + (1 - math.cos(t * ang)) * kx @ kx)
            else:
                rt = ra
            tcp = pa + t * (pb - pa)
            d = segment_box_distance(tcp, tcp - 150 * rt[:, 2], box) - 45.0
            low = min(tcp[2], tcp[2] - 150 * rt[2, 2]) - 35.0
            worst = min(worst, d, low)
        if worst < -1e-6:
            assert not ok, "certificate accepted a motion that dense sampling shows violating"
            rejected_with_violation += 1
        if ok:
            accepted += 1
            assert worst >= -1e-6
    # the random set exercises both outcomes
    assert rejected_with_violation > 20 and accepted > 20


def test_model_rejects_what_is_not_a_scene():
    box = Box.on_floor(900, 0, (200, 300, 400))
    with pytest.raises(ValueError, match=r"boxes\[1\] must be an assys.Box"):
        ClearanceModel([box, (900, 0, 200)], Tool(), 20.0, Workspace())
    with pytest.raises(ValueError, match="clearance_mm must be a number >= 0"):
        ClearanceModel([box], Tool(), -1.0, Workspace())
    with pytest.raises(ValueError, match="tool must be a Tool"):
        ClearanceModel([box], None, 20.0, Workspace())
    with pytest.raises(ValueError, match="p1 must be 3 finite numbers"):
        segment_box_distance((0, 0, 0), (1, float("nan"), 0), box)
    with pytest.raises(ValueError, match="box must be an assys.Box"):
        segment_box_distance((0, 0, 0), (1, 0, 0), "box")


def test_non_finite_motion_never_passes():
    model = ClearanceModel([Box.on_floor(900, 0, (200, 300, 400))], Tool(), 20.0, Workspace())
    q = quat_from_pose((0, 0, 0, 180, 0, 0))
    assert model.motion_is_clear((600.0, -400.0, 700.0), q, (650.0, -400.0, 700.0), q)[0]
    for bad in ((650.0, float("nan"), 700.0), (float("inf"), -400.0, 700.0)):
        ok, reason = model.motion_is_clear((600.0, -400.0, 700.0), q, bad, q)
        assert not ok and reason


def test_nearest_box_and_box_distances_in_the_world_frame():
    boxes = [Box.on_floor(900, 0, (200, 200, 400), yaw_deg=45), Box.on_floor(500, 0, (200, 200, 400))]
    model = ClearanceModel(boxes, Tool(radius_mm=25), 20.0, Workspace())
    k, gap = model.nearest_box((650.0, 0.0, 200.0))
    assert k == 1 and gap == pytest.approx(50.0 - 45.0)
    # the yawed box's corner points along world x: 100 sqrt(2) from its centre
    assert model.box_point_distance(0, (1200.0, 0.0, 200.0)) == pytest.approx(300 - 100 * math.sqrt(2))
    assert model.box_segment_distance(0, (900.0, -500.0, 200.0), (900.0, 500.0, 200.0)) == 0.0
    with pytest.raises(IndexError):
        model.box_point_distance(2, (0.0, 0.0, 0.0))
