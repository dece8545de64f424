"""Clearance geometry of the tool capsule: pose checks and certified swept-motion checks.

Owns the exact geometry that turns the fuzzy controller's proposals into guarantees (the
computation is the C++ core ``cpp/include/assys/clearance.hpp``; this module is its Python face:
the model's parameters, their validation and the documented API):

* the tool body as a capsule (:class:`Tool`) whose axis runs from the TCP back towards the
  flange, i.e. along the tool frame's -z (FANUC tool z points out of the flange to the tip);
* the exact distance between that axis segment and a z-rotated box (:func:`segment_box_distance`);
* the cell limits (:class:`Workspace`): the floor plane and the Arc Mate 100iB wrist-centre reach
  from the J1 axis;
* :meth:`ClearanceModel.motion_is_clear`, which *certifies* that the capsule swept by a straight
  line with slerp-interpolated orientation between two poses keeps the clearance from every
  box, stays above the floor and inside the reach.

The certificate is a Lipschitz branch and bound: while the TCP moves by ``|dp|`` and the tool
turns by ``theta`` (rad) about one axis, no point of the capsule axis moves more than
``|dp| + lever * theta`` (chord <= arc), and every clearance function used here (distance of a
segment to a convex box, height of the lowest point, distance of the wrist centre from the
J1 axis) changes by at most that displacement. On an interval ``[ta, tb]`` with lower bounds
``ga, gb`` at the ends, ``min g >= (ga + gb) / 2 - K (tb - ta) / 2``; intervals that do not pass
are bisected, a sampled violation is reported, and an interval too small to resolve is a
failure (never an optimistic pass). A pure translation uses the convexity of the segment-box
distance instead (both end tangents bound it from below). Non-finite input never passes: every
comparison with NaN fails, so the bisection ends in a failure.

Orientation is handled as unit quaternions ``(w, x, y, z)`` (from :mod:`assys.transforms`, the
one pose module); poses at the API are TCP points ``(x, y, z)`` (world mm) and quaternions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Sequence, Tuple

import numpy as np

from .. import _core
from ..box import Box
from ..config_tables import check_finite, check_non_negative, check_positive

# the pose functions callers used to take from here (they live in assys.transforms)
from ..transforms import matrix_from_pose, matrix_from_quat, quat_from_matrix, quat_from_pose, quat_slerp  # noqa: F401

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
        object.__setattr__(self, "length_mm", check_positive(self.length_mm, "Tool length_mm"))
        object.__setattr__(self, "radius_mm", check_non_negative(self.radius_mm, "Tool radius_mm"))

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
        for name, check in (
            ("floor_z_mm", check_finite),
            ("floor_clearance_mm", check_non_negative),
            ("reach_mm", check_positive),
            ("shoulder_height_mm", check_finite),
            ("wrist_offset_mm", check_non_negative),
        ):
            object.__setattr__(self, name, check(getattr(self, name), f"Workspace {name}"))


def segment_box_distance(p0, p1, box: Box) -> float:
    """Exact Euclidean distance (mm) between the segment ``p0 p1`` (world mm) and ``box``.

    Returns 0 when they intersect.

    Raises
    ------
    ValueError
        ``box`` is not a :class:`~assys.box.Box` or an end point is not 3 finite numbers.
    """
    if not isinstance(box, Box):
        raise ValueError(f"box must be an assys.Box, got {type(box).__name__}")
    a = _point("p0", p0)
    b = _point("p1", p1)
    return _core.segment_box_distance(a, b, box._frame[:3], box.size_mm.tolist(), box.yaw_deg)


def _point(name: str, p) -> Vec:
    try:
        arr = np.asarray(p, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers (x, y, z) in mm, got {p!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, z) in mm, got {p!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


class ClearanceModel(_core.ClearanceModel):
    """Clearance constraints of one scene: boxes, tool, margin, floor and reach.

    Constraint values are "slacks" in mm (>= 0 means satisfied):

    * box ``i``: distance between the capsule axis and the box minus (radius + margin);
    * ``floor``: height of the capsule's lowest point above ``floor_z + floor_clearance``;
    * ``reach``: ``reach_mm`` minus the wrist centre's horizontal distance from the J1 axis, or
      the gap below the ceiling ``shoulder_height_mm + reach_mm`` of the wrist centre and the
      TCP, whichever is smaller.

    Constraint ``k < len(boxes)`` is box ``k``, then the floor, then the reach (``names``).
    Points ``p`` are TCP positions ``(x, y, z)`` (world mm), ``q`` unit quaternions
    ``(w, x, y, z)`` and ``z`` tool z axes (world), as tuples of floats. The methods are the C++
    core's (``cpp/include/assys/clearance.hpp``):

    * ``motion_is_clear(p0, q0, p1, q1, resolution_mm=0.02, max_evaluations=4000) -> (ok, reason)``:
      certify the straight-line, slerp-orientation motion; ``ok`` is True only if every
      constraint is proven >= 0 along the whole motion, else ``reason`` says which constraint
      fails and where (motion fraction). The GIL is released while it runs.
    * ``slack(k, p, z, exact=True)``: slack of constraint ``k``; ``exact=False`` may return a
      cheap lower bound for boxes (bounding sphere of the axis segment).
    * ``pose_slacks(p, q)``: exact slack of every constraint at one pose.
    * ``box_clearance(p, q)``: distance between the capsule surface and the nearest box (inf
      without boxes); ``min_box_clearance(points, quats)``: its minimum over poses.
    * ``nearest_box(p) -> (k, gap)``: the box whose grown surface is nearest to the point ``p``
      and that gap (distance minus ``required``); ``(-1, inf)`` without boxes.
    * ``box_point_distance(k, p)``, ``box_segment_distance(k, p0, p1)``: exact distances (mm)
      of a world point / segment to box ``k``.

    Parameters
    ----------
    boxes : sequence of Box
    tool : Tool
    clearance_mm : float
        Margin every box is grown by (on top of the capsule radius), mm, >= 0.
    workspace : Workspace

    Raises
    ------
    ValueError
        A box that is not a :class:`~assys.box.Box`, a tool or workspace of the wrong type, a
        negative or non-finite margin.
    """

    def __init__(self, boxes: Sequence[Box], tool: Tool, clearance_mm: float, workspace: Workspace):
        boxes = tuple(boxes)
        for i, b in enumerate(boxes):
            if not isinstance(b, Box):
                raise ValueError(f"boxes[{i}] must be an assys.Box, got {type(b).__name__}")
        if not isinstance(tool, Tool):
            raise ValueError(f"tool must be a Tool, got {type(tool).__name__}")
        if not isinstance(workspace, Workspace):
            raise ValueError(f"workspace must be a Workspace, got {type(workspace).__name__}")
        margin = check_non_negative(clearance_mm, "clearance_mm")
        ws = workspace
        super().__init__(
            [(b._frame[:3], tuple(b.size_mm.tolist()), b.yaw_deg) for b in boxes],
            tool.length_mm,
            tool.radius_mm,
            margin,
            ws.floor_z_mm,
            ws.floor_clearance_mm,
            ws.reach_mm,
            ws.shoulder_height_mm,
            ws.wrist_offset_mm,
        )
        self.boxes = boxes
        self.tool = tool
        self.clearance_mm = margin
        self.workspace = workspace
        self.length = tool.length_mm
        self.ceiling = ws.shoulder_height_mm + ws.reach_mm
        self.names: List[str] = [f"box {i}" for i in range(len(boxes))] + ["floor", "reach"]

    def __repr__(self) -> str:
        return (
            f"ClearanceModel({len(self.boxes)} boxes, {self.tool}, clearance_mm={self.clearance_mm}, {self.workspace})"
        )
