"""The obstacle model shared by perception (which measures it) and avoidance (which avoids it).

A :class:`Box` is a rectangular parallelepiped rotated about the world z axis only, the shape
of the chapter's foam obstacle standing on the floor. World frame = robot base frame, mm.
The box owns its frame (origin at the centre, axes along its edges): arrays go through
:meth:`Box.to_box_frame`, single points and directions through the plain-float
:meth:`Box.box_from_world_point`, :meth:`Box.box_from_world_direction` and
:meth:`Box.world_from_box_direction` (the planner's per-step path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Tuple

import numpy as np

from .transforms import rot_z

__all__ = ["Box"]


@dataclass(frozen=True)
class Box:
    """A z-rotated box.

    Parameters
    ----------
    center_mm : array-like, shape (3,)
        Geometric centre (x, y, z) in the world frame, mm.
    size_mm : array-like, shape (3,)
        Edge lengths along the box's own x, y, z axes, mm, all > 0.
    yaw_deg : float
        Rotation of the box about the world z axis, degrees.
    uncertainty_mm : float, optional
        1-sigma uncertainty of the corner positions when the box was measured (NaN if unknown).
    """

    center_mm: np.ndarray
    size_mm: np.ndarray
    yaw_deg: float = 0.0
    uncertainty_mm: float = field(default=float("nan"), compare=False)

    EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
    """The 12 edges as index pairs into :meth:`corners` (bottom ring, top ring, the four uprights)."""

    def __post_init__(self):
        center = np.asarray(self.center_mm, dtype=float).reshape(-1)
        size = np.asarray(self.size_mm, dtype=float).reshape(-1)
        if center.shape != (3,) or size.shape != (3,):
            raise ValueError(f"Box needs center_mm and size_mm of 3 values each, got {center.shape} and {size.shape}")
        if not (np.all(np.isfinite(center)) and np.all(np.isfinite(size)) and np.isfinite(self.yaw_deg)):
            raise ValueError(f"Box has non-finite values: center={center}, size={size}, yaw={self.yaw_deg}")
        if np.any(size <= 0):
            raise ValueError(f"Box edge lengths must be > 0 mm, got {size}")
        object.__setattr__(self, "center_mm", center)
        object.__setattr__(self, "size_mm", size)
        object.__setattr__(self, "yaw_deg", float(self.yaw_deg))
        # plain floats of the frame for the one-point methods (no numpy per call)
        yaw = math.radians(self.yaw_deg)
        object.__setattr__(
            self, "_frame", (float(center[0]), float(center[1]), float(center[2]), math.cos(yaw), math.sin(yaw))
        )
        object.__setattr__(self, "_half", (float(size[0]) / 2.0, float(size[1]) / 2.0, float(size[2]) / 2.0))

    @classmethod
    def on_floor(cls, x_mm: float, y_mm: float, size_mm, yaw_deg: float = 0.0, floor_z_mm: float = 0.0) -> "Box":
        """A box standing on the floor plane ``z = floor_z_mm`` with its footprint centred at (x, y)."""
        size = np.asarray(size_mm, dtype=float)
        return cls(np.array([x_mm, y_mm, floor_z_mm + size[2] / 2.0]), size, yaw_deg)

    @property
    def world_from_box(self) -> np.ndarray:
        """4x4 transform from the box frame (origin at the centre, axes along the edges) to the world."""
        m = np.eye(4)
        m[:3, :3] = rot_z(self.yaw_deg)
        m[:3, 3] = self.center_mm
        return m

    def to_box_frame(self, points_world: np.ndarray) -> np.ndarray:
        """World points (N, 3) expressed in the box frame (N, 3)."""
        pts = np.asarray(points_world, dtype=float)
        return (pts - self.center_mm) @ rot_z(self.yaw_deg)

    @property
    def half_size_mm(self) -> Tuple[float, float, float]:
        """Half edge lengths ``(hx, hy, hz)``, mm, plain floats."""
        return self._half

    def box_from_world_point(self, p) -> Tuple[float, float, float]:
        """One world point ``(x, y, z)`` (mm) in the box frame, as plain floats."""
        cx, cy, cz, c, s = self._frame
        dx, dy = p[0] - cx, p[1] - cy
        return (c * dx + s * dy, -s * dx + c * dy, p[2] - cz)

    def box_from_world_direction(self, v) -> Tuple[float, float, float]:
        """One world direction (3,) in the box frame (rotation only), as plain floats."""
        c, s = self._frame[3], self._frame[4]
        return (c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])

    def world_from_box_direction(self, v) -> Tuple[float, float, float]:
        """One box-frame direction (3,) in the world frame (rotation only), as plain floats."""
        c, s = self._frame[3], self._frame[4]
        return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

    def corners(self, grow_mm: float = 0.0) -> np.ndarray:
        """The 8 corners (8, 3), world frame: bottom four counter-clockwise, then the top four.

        ``grow_mm`` moves every face outwards by that much (the corners of the grown box).
        """
        hx, hy, hz = self.size_mm / 2.0 + grow_mm
        local = np.array(
            [
                [-hx, -hy, -hz],
                [hx, -hy, -hz],
                [hx, hy, -hz],
                [-hx, hy, -hz],
                [-hx, -hy, hz],
                [hx, -hy, hz],
                [hx, hy, hz],
                [-hx, hy, hz],
            ]
        )
        return local @ rot_z(self.yaw_deg).T + self.center_mm

    def top_corners(self) -> np.ndarray:
        """The 4 top corners (4, 3), counter-clockwise seen from above."""
        return self.corners()[4:]

    def contains(self, points_world: np.ndarray, margin_mm: float = 0.0) -> np.ndarray:
        """Whether each point (N, 3) lies inside the box grown by ``margin_mm`` (an axis-aligned grow)."""
        local = self.to_box_frame(np.atleast_2d(points_world))
        return np.all(np.abs(local) <= self.size_mm / 2.0 + margin_mm, axis=1)

    def distance(self, points_world: np.ndarray) -> np.ndarray:
        """Euclidean distance (N,) from each point to the box surface; negative inside (depth)."""
        local = np.abs(self.to_box_frame(np.atleast_2d(points_world))) - self.size_mm / 2.0
        outside = np.linalg.norm(np.maximum(local, 0.0), axis=1)
        inside = np.minimum(local.max(axis=1), 0.0)
        return outside + inside

    def to_dict(self) -> dict:
        """JSON-friendly representation."""
        return {
            "center_mm": self.center_mm.tolist(),
            "size_mm": self.size_mm.tolist(),
            "yaw_deg": self.yaw_deg,
            "uncertainty_mm": None if np.isnan(self.uncertainty_mm) else self.uncertainty_mm,
        }
