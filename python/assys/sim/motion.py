"""Motion simulation of the virtual arm (:mod:`assys.sim.virtual_arm`): queued targets, speed profile, hold.

Owns the kinematic model of how the simulated arm moves: straight lines in Cartesian space (or
joint interpolation for joint moves) at the commanded speed with a bounded acceleration,
look-ahead so the arm always can stop at the next stop point, a joint-speed governor, and a
controlled stop (hold) at a separate deceleration. Straight moves interpolate as
:func:`assys.transforms.interpolate_pose`. Units: mm, deg, seconds, world frame.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..robot.kinematics import ArmKinematics, UnreachableError
from ..transforms import interpolate_pose, matrix_from_pose, rotation_log

__all__ = ["Target", "MotionEngine", "segment_length_mm", "ORIENTATION_MM_PER_DEG"]

ORIENTATION_MM_PER_DEG = 2.0
"""A pure reorientation of 1 deg counts as 2 mm of path: rotations run at speed/2 deg/s."""


@dataclass
class Target:
    """One queued move.

    Attributes
    ----------
    pose : ndarray, shape (6,)
        Target TCP pose (mm, deg), world frame. For joint moves, the pose of ``joints``.
    speed : float
        Linear moves: TCP speed, mm/s. Joint moves: fraction (0, 1] of the maximum joint speeds.
    stop : bool
        Come to rest at the target (FANUC FINE) instead of passing through (CNT).
    tag : object
        Returned by :meth:`MotionEngine.step` when the target is reached.
    joints : ndarray or None, shape (6,)
        Joint target (deg) for a joint-interpolated move; None for a straight line.
    """

    pose: np.ndarray
    speed: float
    stop: bool = False
    tag: object = None
    joints: np.ndarray | None = None


def segment_length_mm(pose_a, pose_b) -> float:
    """Path length of a straight move: max(translation mm, rotation deg * ORIENTATION_MM_PER_DEG)."""
    a, b = matrix_from_pose(pose_a), matrix_from_pose(pose_b)
    translation = float(np.linalg.norm(b[:3, 3] - a[:3, 3]))
    rotation_deg = float(np.degrees(np.linalg.norm(rotation_log(a[:3, :3].T @ b[:3, :3]))))
    return max(translation, rotation_deg * ORIENTATION_MM_PER_DEG)


class _Segment:
    """The move currently executed: from a start state to a Target."""

    def __init__(self, engine: "MotionEngine", start_pose, start_joints, target: Target):
        self.target = target
        self.start_pose = np.asarray(start_pose, dtype=float)
        self.start_joints = np.asarray(start_joints, dtype=float)
        if target.joints is None:
            self.length = segment_length_mm(start_pose, target.pose)
            self.speed = float(target.speed)
            self.accel = engine.accel_mm_s2
        else:
            # Joint move in a normalised parameter u in [0, 1]: full speed crosses it in
            # `duration` s; accelerate to that speed in engine.joint_ramp_s.
            delta = np.abs(target.joints - self.start_joints)
            duration = float(np.max(delta / (engine.kinematics.limits.max_speed_deg_s * target.speed)))
            self.length = 1.0 if duration > 0 else 0.0
            self.speed = 1.0 / duration if duration > 0 else 1.0
            self.accel = self.speed / engine.joint_ramp_s

    def state_at(self, distance: float, engine: "MotionEngine", seed_joints):
        fraction = 1.0 if self.length <= 0 else min(1.0, distance / self.length)
        if self.target.joints is not None:
            joints = self.start_joints + fraction * (self.target.joints - self.start_joints)
            return engine.kinematics.forward(joints), joints
        pose = interpolate_pose(self.start_pose, self.target.pose, fraction)
        return pose, engine.kinematics.inverse(pose, seed_deg=seed_joints)


class MotionEngine:
    """Time-stepped motion of the simulated arm (not thread-safe: the controller locks it).

    Parameters
    ----------
    kinematics : ArmKinematics
    start_joints_deg : array-like, shape (6,)
    accel_mm_s2 : float
        Acceleration and deceleration of normal moves, mm/s^2.
    hold_decel_mm_s2 : float
        Deceleration of a hold (controlled stop), mm/s^2.
    joint_ramp_s : float
        Time to reach full speed on a joint move, s.
    """

    def __init__(
        self,
        kinematics: ArmKinematics,
        start_joints_deg,
        accel_mm_s2: float = 2000.0,
        hold_decel_mm_s2: float = 5000.0,
        joint_ramp_s: float = 0.15,
    ):
        for name, value in (
            ("accel_mm_s2", accel_mm_s2),
            ("hold_decel_mm_s2", hold_decel_mm_s2),
            ("joint_ramp_s", joint_ramp_s),
        ):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value}")
        self.kinematics = kinematics
        self.accel_mm_s2 = float(accel_mm_s2)
        self.hold_decel_mm_s2 = float(hold_decel_mm_s2)
        self.joint_ramp_s = float(joint_ramp_s)
        self.joints = np.asarray(start_joints_deg, dtype=float).copy()
        if not kinematics.limits.contains(self.joints):
            raise ValueError(f"start joints {self.joints.tolist()} violate the joint limits")
        self.pose = kinematics.forward(self.joints)
        self.queue: deque = deque()
        self.velocity = 0.0  # along the current segment, its own units per second
        self.holding = False
        self.fault = ""
        self._segment: _Segment | None = None
        self._distance = 0.0

    # ----------------------------------------------------------- commands
    def append(self, target: Target) -> None:
        """Queue a target behind the others."""
        self.queue.append(target)

    def hold(self) -> None:
        """Start a controlled stop along the current path at ``hold_decel_mm_s2``."""
        self.holding = True

    def release(self) -> None:
        """Continue the queued motion after a hold (RMI FRC_Continue)."""
        self.holding = False

    def clear(self) -> list:
        """Drop the current and queued targets (robot must stand still); return their tags."""
        tags = ([self._segment.target.tag] if self._segment else []) + [t.tag for t in self.queue]
        self.queue.clear()
        self._segment = None
        self._distance = 0.0
        self.velocity = 0.0
        return tags

    @property
    def moving(self) -> bool:
        """Whether the arm has speed or work left (and is not held still)."""
        if self.velocity > 0:
            return True
        return not self.holding and (self._segment is not None or bool(self.queue))

    @property
    def standing(self) -> bool:
        """Whether the arm has zero speed."""
        return self.velocity == 0.0

    @property
    def pending(self) -> int:
        """Number of targets not yet reached, the current one included."""
        return len(self.queue) + (1 if self._segment else 0)

    # ----------------------------------------------------------- stepping
    def _stop_bound(self) -> float:
        """Largest speed from which the arm can still stop at the next stop point.

        The next stop point is the end of the current segment if it is a FINE target or a joint
        move, else the first FINE target, joint move or queue end further on (looked up to a
        horizon of twice the braking distance at full speed).
        """
        segment = self._segment
        ahead = max(segment.length - self._distance, 0.0)
        if not (segment.target.stop or segment.target.joints is not None):
            horizon = segment.speed**2 / segment.accel + 1.0
            previous = segment.target.pose
            for target in self.queue:
                if target.joints is not None or ahead > horizon:
                    break
                ahead += segment_length_mm(previous, target.pose)
                previous = target.pose
                if target.stop:
                    break
        return float(np.sqrt(2.0 * segment.accel * ahead))

    def step(self, dt: float) -> list:
        """Advance the simulation by ``dt`` seconds.

        Returns
        -------
        list
            Tags of the targets reached during this step, in order.

        Notes
        -----
        A pose that becomes unreachable mid-move (the controller checks paths beforehand, so
        this is a fault) stops the arm at once and sets :attr:`fault`.
        """
        reached = []
        if self._segment is None:
            if self.holding or not self.queue:
                self.velocity = 0.0
                return reached
            self._segment = _Segment(self, self.pose, self.joints, self.queue.popleft())
            self._distance = 0.0
        segment = self._segment
        if self.holding:
            decel = self.hold_decel_mm_s2 if segment.target.joints is None else segment.accel * 2.0
            self.velocity = max(0.0, self.velocity - decel * dt)
        else:
            cap = min(segment.speed, self._stop_bound())
            if self.velocity < cap:
                self.velocity = min(cap, self.velocity + segment.accel * dt)
            else:
                self.velocity = cap
            if self.velocity == 0.0 and segment.length - self._distance > 1e-9:
                self.velocity = min(segment.speed, segment.accel * dt)  # start from rest
        advance = self.velocity * dt
        if advance <= 0.0 and segment.length > 1e-9:
            return reached
        # Joint-speed governor: shrink the step (and the speed) when a joint would exceed its limit.
        for _ in range(3):
            try:
                pose, joints = segment.state_at(self._distance + advance, self, self.joints)
            except UnreachableError as error:
                self.fault = f"REACH {error}"
                self.velocity = 0.0
                self.holding = True
                return reached
            ratio = float(np.max(np.abs(joints - self.joints) / (self.kinematics.limits.max_speed_deg_s * dt)))
            if ratio <= 1.0 + 1e-9:
                break
            advance /= ratio * 1.05
            self.velocity = advance / dt
        self._distance += advance
        self.pose, self.joints = pose, joints
        if self._distance >= segment.length - 1e-9:
            reached.append(segment.target.tag)
            self.pose = segment.target.pose.copy() if segment.target.joints is None else self.pose
            self._segment = None
            self._distance = 0.0
            if (
                segment.target.stop
                or not self.queue
                or self.queue[0].joints is not None
                or segment.target.joints is not None
            ):
                self.velocity = 0.0
        return reached
