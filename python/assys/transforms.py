"""Rigid transforms, FANUC W, P, R orientation, quaternions and pose interpolation.

The one pose module: every other module takes its rotations, quaternions and interpolated poses
from here.

Owns the one convention every module shares: a pose is ``(x, y, z, W, P, R)`` in the
robot base (world) frame, millimetres and degrees, with the orientation
``R = Rz(R) @ Ry(P) @ Rx(W)`` (fixed-axis X-Y-Z rotations, as FANUC reports them).
``world_from_tool`` is the 4x4 matrix that maps tool-frame points into the world frame.

Quaternions are unit ``(w, x, y, z)`` tuples of plain floats (the planner calls them thousands
of times per plan, so they are written out in ``math``, not numpy), of the ``world_from_tool``
rotation. A straight move between two poses is the position interpolated linearly and the
rotation about one fixed axis at the same fraction (:func:`interpolate_pose`, :func:`quat_slerp`:
the same motion), which is what the avoidance certificate proves safe and the controller runs.
"""

from __future__ import annotations

import math
from typing import Tuple

import numpy as np

__all__ = [
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_from_wpr",
    "wpr_from_rotation",
    "wpr_from_quats",
    "matrix_from_pose",
    "pose_from_matrix",
    "rotation_log",
    "rotation_exp",
    "interpolate_pose",
    "Quat",
    "quat_from_matrix",
    "quat_from_pose",
    "matrix_from_quat",
    "quat_mul",
    "quat_conj",
    "quat_axis_angle",
    "quat_angle",
    "quat_slerp",
    "quat_rotate_towards",
    "tool_z",
]

Vec = Tuple[float, float, float]
Quat = Tuple[float, float, float, float]
"""Unit quaternion ``(w, x, y, z)`` of a ``world_from_tool`` rotation."""


def rot_x(deg: float) -> np.ndarray:
    """Rotation about the x axis by ``deg`` degrees, shape (3, 3)."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(deg: float) -> np.ndarray:
    """Rotation about the y axis by ``deg`` degrees, shape (3, 3)."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(deg: float) -> np.ndarray:
    """Rotation about the z axis by ``deg`` degrees, shape (3, 3)."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_wpr(w_deg: float, p_deg: float, r_deg: float) -> np.ndarray:
    """FANUC W, P, R (degrees) to a rotation matrix.

    Convention: ``R = Rz(r) @ Ry(p) @ Rx(w)``.
    """
    return rot_z(r_deg) @ rot_y(p_deg) @ rot_x(w_deg)


def wpr_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) to FANUC (W, P, R) in degrees, P in [-90, 90].

    At gimbal lock (P = +-90 deg) W is set to 0 and the whole rotation about z goes to R.
    """
    m = np.asarray(rotation, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {m.shape}")
    sp = -m[2, 0]
    sp = min(1.0, max(-1.0, sp))
    p = np.arcsin(sp)
    if abs(sp) < 1.0 - 1e-12:
        w = np.arctan2(m[2, 1], m[2, 2])
        r = np.arctan2(m[1, 0], m[0, 0])
    else:  # gimbal lock: only W - R (P = +90) or W + R (P = -90) is defined
        w = 0.0
        r = np.arctan2(-m[0, 1], m[1, 1])
    return np.degrees([w, p, r])


def wpr_from_quats(quats) -> np.ndarray:
    """Unit quaternions (N, 4) ``(w, x, y, z)`` to FANUC (W, P, R) in degrees, shape (N, 3).

    Row by row the same numbers as ``wpr_from_rotation(matrix_from_quat(q))`` (the same
    operations on plain floats; ``math`` and numpy call the same libm here), including the
    gimbal-lock rule. Written per row: for the few dozen poses of a plan, numpy's per-call
    overhead costs more than the arithmetic.
    """
    rows = []
    asin, atan2, degrees = math.asin, math.atan2, math.degrees
    for q in quats:
        w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
        m00 = 1 - 2 * (y * y + z * z)
        m01 = 2 * (x * y - w * z)
        m10 = 2 * (x * y + w * z)
        m11 = 1 - 2 * (x * x + z * z)
        m20 = 2 * (x * z - w * y)
        m21 = 2 * (y * z + w * x)
        m22 = 1 - 2 * (x * x + y * y)
        sp = -m20
        sp = 1.0 if sp > 1.0 else (-1.0 if sp < -1.0 else sp)
        if abs(sp) < 1.0 - 1e-12:
            rows.append((degrees(atan2(m21, m22)), degrees(asin(sp)), degrees(atan2(m10, m00))))
        else:  # gimbal lock, as wpr_from_rotation
            rows.append((0.0, degrees(asin(sp)), degrees(atan2(-m01, m11))))
    return np.array(rows, dtype=float).reshape(-1, 3)


def matrix_from_pose(pose) -> np.ndarray:
    """Pose ``(x, y, z, W, P, R)`` (mm, deg) to the 4x4 ``world_from_tool`` matrix."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (6,):
        raise ValueError(f"pose must be (x, y, z, W, P, R), shape (6,), got {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ValueError(f"pose has non-finite values: {pose}")
    m = np.eye(4)
    m[:3, :3] = rotation_from_wpr(*pose[3:])
    m[:3, 3] = pose[:3]
    return m


def pose_from_matrix(world_from_tool: np.ndarray) -> np.ndarray:
    """4x4 ``world_from_tool`` matrix to a pose ``(x, y, z, W, P, R)`` (mm, deg)."""
    m = np.asarray(world_from_tool, dtype=float)
    if m.shape != (4, 4):
        raise ValueError(f"world_from_tool must have shape (4, 4), got {m.shape}")
    return np.concatenate([m[:3, 3], wpr_from_rotation(m[:3, :3])])


# --- rotation vectors and straight moves ---------------------------------------------------


def rotation_log(rotation: np.ndarray) -> np.ndarray:
    """Rotation vector (3,), radians (axis times angle, angle in [0, pi]) of a rotation (3, 3)."""
    cos_angle = np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos_angle)
    if angle < 1e-12:
        return np.zeros(3)
    if np.pi - angle < 1e-6:  # near 180 deg: axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(rotation) + 1.0) / 2.0, 0.0))
        index = int(np.argmax(axis))
        for j in range(3):
            if j != index:
                axis[j] = np.copysign(axis[j], rotation[index, j] + rotation[j, index])
        return axis / np.linalg.norm(axis) * angle
    axis = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    return axis / (2.0 * np.sin(angle)) * angle


def rotation_exp(vector: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a rotation vector (3,), radians (Rodrigues)."""
    angle = np.linalg.norm(vector)
    if angle < 1e-12:
        return np.eye(3)
    k = vector / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * cross @ cross


def interpolate_pose(pose_a, pose_b, fraction: float) -> np.ndarray:
    """Pose (6,) at ``fraction`` in [0, 1] of the straight move a -> b (position lerp, rotation slerp).

    Parameters
    ----------
    pose_a, pose_b : array-like, shape (6,)
        ``(x, y, z, W, P, R)``, mm and degrees, world frame.
    fraction : float
        0 gives ``pose_a``'s placement, 1 ``pose_b``'s (W, P, R re-derived from the matrix).

    Notes
    -----
    The rotation turns about the one fixed axis of ``a^T b`` by ``fraction`` of its angle (the
    shortest way), i.e. the same orientation as :func:`quat_slerp` at ``fraction``.
    """
    a, b = matrix_from_pose(pose_a), matrix_from_pose(pose_b)
    m = np.eye(4)
    m[:3, 3] = a[:3, 3] + fraction * (b[:3, 3] - a[:3, 3])
    m[:3, :3] = a[:3, :3] @ rotation_exp(fraction * rotation_log(a[:3, :3].T @ b[:3, :3]))
    return pose_from_matrix(m)


# --- quaternions (w, x, y, z) --------------------------------------------------------------


def quat_from_matrix(rot) -> Quat:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix (3, 3), with w >= 0."""
    m = np.asarray(rot, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {m.shape}")
    m = m.tolist()  # plain floats: the same IEEE arithmetic as numpy scalars, without their overhead
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s)
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2.0
        q = ((m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s)
    elif m[1][1] > m[2][2]:
        s = math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2.0
        q = ((m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s)
    else:
        s = math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2.0
        q = ((m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s)
    n = math.sqrt(sum(c * c for c in q))
    q = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
    return q if q[0] >= 0 else (-q[0], -q[1], -q[2], -q[3])


def quat_from_pose(pose) -> Quat:
    """Orientation quaternion of a pose ``(x, y, z, W, P, R)`` (its ``world_from_tool`` rotation)."""
    return quat_from_matrix(matrix_from_pose(pose)[:3, :3])


def matrix_from_quat(q: Quat) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a * b`` (the rotation ``b`` first, then ``a``)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conj(q: Quat) -> Quat:
    """Conjugate (the inverse rotation of a unit quaternion)."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_axis_angle(axis: Vec, angle_rad: float) -> Quat:
    """Rotation by ``angle_rad`` about ``axis`` (any length; the identity for a zero axis)."""
    n = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    if n == 0.0 or angle_rad == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(angle_rad / 2.0) / n
    return (math.cos(angle_rad / 2.0), axis[0] * s, axis[1] * s, axis[2] * s)


def tool_z(q: Quat) -> Vec:
    """Tool z axis in the world (third column of the rotation)."""
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def quat_angle(a: Quat, b: Quat) -> float:
    """Angle (rad) of the shortest rotation taking orientation ``a`` to ``b``."""
    d = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(1.0, d))


def quat_slerp(a: Quat, b: Quat, t: float) -> Quat:
    """Shortest-path spherical interpolation; ``t`` in [0, 1]."""
    # components written out (no generators): called every planner step
    d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if d < 0.0:
        b, d = (-b[0], -b[1], -b[2], -b[3]), -d
    if d > 0.9999995:
        q0, q1, q2, q3 = (
            a[0] + t * (b[0] - a[0]),
            a[1] + t * (b[1] - a[1]),
            a[2] + t * (b[2] - a[2]),
            a[3] + t * (b[3] - a[3]),
        )
    else:
        th = math.acos(d)
        s = math.sin(th)
        wa, wb = math.sin((1 - t) * th) / s, math.sin(t * th) / s
        q0, q1, q2, q3 = wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2], wa * a[3] + wb * b[3]
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return (q0 / n, q1 / n, q2 / n, q3 / n)


def quat_rotate_towards(q: Quat, target_dir: Vec, max_angle_rad: float) -> Quat:
    """Turn ``q`` about a world-fixed axis so its tool z moves towards ``target_dir`` by at most
    ``max_angle_rad`` (the minimal rotation, as the chapter's rotation about a fixed axis)."""
    z = tool_z(q)
    cx = z[1] * target_dir[2] - z[2] * target_dir[1]
    cy = z[2] * target_dir[0] - z[0] * target_dir[2]
    cz = z[0] * target_dir[1] - z[1] * target_dir[0]
    dot = z[0] * target_dir[0] + z[1] * target_dir[1] + z[2] * target_dir[2]
    sn = math.sqrt(cx * cx + cy * cy + cz * cz)
    angle = math.atan2(sn, dot)
    if angle < 1e-9:
        return q
    if sn < 1e-12:  # opposite: any axis orthogonal to z
        cx, cy, cz = (1.0, 0.0, 0.0) if abs(z[0]) < 0.9 else (0.0, 1.0, 0.0)
    return quat_mul(quat_axis_angle((cx, cy, cz), min(angle, max_angle_rad)), q)
