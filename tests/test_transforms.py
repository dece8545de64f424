"""The one pose module (assys.transforms) and the box frame (assys.Box), against independent truth:
rotation matrices built from W, P, R, Rodrigues' formula written here, numpy's array transforms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from assys.box import Box
from assys.transforms import (
    interpolate_pose,
    matrix_from_pose,
    matrix_from_quat,
    quat_angle,
    quat_from_matrix,
    quat_from_pose,
    quat_rotate_towards,
    quat_slerp,
    rotation_exp,
    rotation_from_wpr,
    rotation_log,
    tool_z,
    wpr_from_quats,
    wpr_from_rotation,
)


def _random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return [np.r_[rng.uniform(-900, 900, 3), rng.uniform(-180, 180, 3)] for _ in range(n)]


def test_quaternion_round_trip_and_sign():
    for pose in _random_poses(200):
        rot = rotation_from_wpr(*pose[3:])
        q = quat_from_matrix(rot)
        assert q[0] >= 0.0 and math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
        assert np.allclose(matrix_from_quat(q), rot, atol=1e-12)
        assert q == quat_from_pose(pose)
        assert np.allclose(tool_z(q), rot[:, 2], atol=1e-12)
    with pytest.raises(ValueError, match=r"shape \(3, 3\)"):
        quat_from_matrix(np.eye(4))


def test_rotation_log_and_exp_are_inverse_also_near_180_degrees():
    rng = np.random.default_rng(1)
    for angle in list(rng.uniform(0.0, math.pi, 100)) + [0.0, math.pi - 1e-7, math.pi]:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        vec = angle * axis
        back = rotation_log(rotation_exp(vec))
        # at 180 deg the axis sign is not defined: the rotation must be the same
        assert np.allclose(rotation_exp(back), rotation_exp(vec), atol=1e-9)
        assert np.linalg.norm(back) == pytest.approx(angle, abs=1e-6)


def test_interpolate_pose_is_the_lerp_and_the_slerp_of_the_certificate():
    poses = _random_poses(60, seed=2)
    for a, b in zip(poses[::2], poses[1::2]):
        assert np.allclose(matrix_from_pose(interpolate_pose(a, b, 0.0)), matrix_from_pose(a), atol=1e-9)
        assert np.allclose(matrix_from_pose(interpolate_pose(a, b, 1.0)), matrix_from_pose(b), atol=1e-9)
        for f in (0.25, 0.5, 0.8):
            m = matrix_from_pose(interpolate_pose(a, b, f))
            assert np.allclose(m[:3, 3], a[:3] + f * (b[:3] - a[:3]), atol=1e-9)
            expected = matrix_from_quat(quat_slerp(quat_from_pose(a), quat_from_pose(b), f))
            assert np.allclose(m[:3, :3], expected, atol=1e-9)
            # uniform turning: the angle from a grows linearly with the fraction
            total = quat_angle(quat_from_pose(a), quat_from_pose(b))
            assert quat_angle(quat_from_pose(a), quat_from_matrix(m[:3, :3])) == pytest.approx(f * total, abs=1e-7)


def test_wpr_from_quats_equals_wpr_from_rotation_row_by_row():
    quats = [quat_from_pose(p) for p in _random_poses(500, seed=3)]
    quats += [quat_from_pose((0, 0, 0, 10, 90, 20)), quat_from_pose((0, 0, 0, 10, -90, 20)), (1.0, 0.0, 0.0, 0.0)]
    rows = wpr_from_quats(quats)
    assert rows.shape == (len(quats), 3)
    for q, row in zip(quats, rows):
        assert np.array_equal(row, wpr_from_rotation(matrix_from_quat(q)))
        assert np.allclose(rotation_from_wpr(*row), matrix_from_quat(q), atol=1e-9)
    assert wpr_from_quats([]).shape == (0, 3)


def test_rotate_towards_turns_about_a_fixed_axis_by_at_most_the_limit():
    q = quat_from_pose((0, 0, 0, 180, 0, 0))  # tool z down
    target = (1.0, 0.0, 0.0)
    turned = quat_rotate_towards(q, target, math.radians(30))
    assert quat_angle(q, turned) == pytest.approx(math.radians(30), abs=1e-12)
    z = tool_z(turned)
    assert math.degrees(math.acos(z[0])) == pytest.approx(60.0, abs=1e-9)  # 90 - 30 deg from +x
    done = quat_rotate_towards(q, target, math.radians(120))
    assert np.allclose(tool_z(done), target, atol=1e-12)


def test_box_one_point_frame_equals_the_array_frame():
    rng = np.random.default_rng(4)
    for _ in range(50):
        box = Box(rng.uniform(-500, 500, 3), rng.uniform(50, 400, 3), rng.uniform(-180, 180))
        pts = rng.uniform(-1000, 1000, (10, 3))
        local = box.to_box_frame(pts)
        for p, u in zip(pts, local):
            assert np.allclose(box.box_from_world_point(tuple(p)), u, atol=1e-9)
            v = box.box_from_world_direction(tuple(p))
            assert np.allclose(box.world_from_box_direction(v), p, atol=1e-9)
        assert box.half_size_mm == tuple(box.size_mm / 2.0)
