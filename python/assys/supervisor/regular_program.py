"""The regular program as the supervisor sees it: which point the robot heads for, which legs a box blocks.

Owns :class:`RegularProgram`: the controller's cyclic program (K poses, mm and deg, world
frame, in the controller's order; leg ``i`` runs from point ``i - 1`` to point ``i``, the last
leg back to point 0) and the two questions the supervisor asks of it. When an obstacle stops
the robot, :meth:`RegularProgram.heading_index` says which regular point it was heading for
(the alternative path's goal). When a known box stays in the cell, :meth:`RegularProgram.blocked`
says whether the tool swept along the program from the current pose onwards comes closer to it
than the clearance (then the supervisor re-plans instead of resuming).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..avoidance.clearance import segment_box_distance
from ..box import Box
from ..config_tables import check_poses
from ..transforms import interpolate_pose

__all__ = ["RegularProgram"]


class RegularProgram:
    """The regular program's poses and the geometry questions about them.

    Parameters
    ----------
    poses : array-like, shape (K, 6)
        Finite poses (mm, deg, world), K >= 1, in the controller's order.

    Raises
    ------
    ValueError
        When ``poses`` is not a non-empty finite (K, 6) array.
    """

    def __init__(self, poses):
        self.poses = check_poses(poses, "regular_program")

    def __len__(self) -> int:
        return len(self.poses)

    def next_index(self, index: int) -> int:
        """The point after ``index`` (the program is cyclic)."""
        return (index + 1) % len(self.poses)

    def heading_index(self, history: Sequence[np.ndarray]) -> int:
        """Index of the regular point the robot was heading for, from its recent poses.

        Parameters
        ----------
        history : sequence of array (6,)
            Recent TCP poses, oldest first (at least one), mm and deg.

        Returns
        -------
        int
            The end point of the leg nearest to the newest position (ties broken by the leg
            most aligned with the recent motion); 0 for a one-point program.
        """
        program = self.poses
        count = len(program)
        if count == 1:
            return 0
        p = history[-1][:3]
        direction = history[-1][:3] - history[0][:3] if len(history) > 1 else np.zeros(3)
        best, best_key = 1 % count, None
        for i in range(count):
            a, b = program[i, :3], program[(i + 1) % count, :3]
            d = b - a
            t = np.clip(np.dot(p - a, d) / max(np.dot(d, d), 1e-9), 0.0, 1.0)
            distance = float(np.linalg.norm(p - (a + t * d)))
            along = float(np.dot(direction, d) / max(np.linalg.norm(d), 1e-9))
            key = (round(distance, 0), -along)
            if best_key is None or key < best_key:
                best, best_key = (i + 1) % count, key
        return best

    def blocked(self, goal_index: int, start_pose, box: Box, tool, limit_mm: float, step_mm: float) -> bool:
        """Whether the tool, swept along the program from ``start_pose``, comes closer to ``box`` than ``limit_mm``.

        The legs checked are ``start_pose`` -> point ``goal_index`` and then every leg of one
        whole cycle from there, each sampled every ``step_mm`` of TCP travel (both ends
        included) with the pose interpolated as the controller moves (linear position, slerped
        orientation).

        Parameters
        ----------
        goal_index : int
            The regular point the robot heads for next.
        start_pose : array-like (6,) or None
            Where the robot is (mm, deg); None starts at the point before ``goal_index``.
        box : Box
            The known obstacle.
        tool : Tool
            The tool capsule (its axis; ``limit_mm`` includes its radius).
        limit_mm : float
            Smallest allowed distance from the tool axis to the box, mm.
        step_mm : float
            Sampling of each leg, mm of TCP travel.
        """
        program = self.poses
        count = len(program)
        start = np.asarray(start_pose, float) if start_pose is not None else program[goal_index - 1]
        legs = [(start, program[goal_index])]
        for k in range(count):
            i = (goal_index + k) % count
            legs.append((program[i], program[(i + 1) % count]))
        for a, b in legs:
            steps = max(2, int(np.ceil(np.linalg.norm(b[:3] - a[:3]) / step_mm)) + 1)
            for f in np.linspace(0.0, 1.0, steps):
                axis = tool.axis_world(interpolate_pose(a, b, f))
                if segment_box_distance(axis[0], axis[1], box) < limit_mm:
                    return True
        return False
