"""The avoidance planner: fuzzy proposals, exact-geometry guarantees, decimated commands.

Owns :func:`plan_avoidance` and its result :class:`AvoidancePlan`. Each step the fuzzy engine
(rule base ``default.fll`` unless configured otherwise) proposes ``[dx, dy, dz, rx, ry]`` in the
frame of the governing box (the one whose grown surface is nearest to the TCP); the planner
turns that into the next absolute pose and accepts it only if
:meth:`~assys.avoidance.clearance.ClearanceModel.motion_is_clear` certifies the swept capsule.
A rejected proposal is tried shorter (half, quarter), then as its translation without the turn
(or turning the tool down instead), and only then the non-fuzzy fallbacks (straight up, turning
on the spot); the plan counts each kind (``shortened_steps``, ``unturned_steps``,
``fallback_steps``). When none is certified the plan stops with the reason. The plan also stops, with a
reason, at the step limit, when the goal distance has not improved for ``stall_steps`` steps,
or when a pose repeats (oscillation). Commands are every ``decimation``-th waypoint, and a
command segment that cannot itself be certified is split back onto the waypoints in between,
so the decimated motion is exactly as safe as the full one.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from ..box import Box
from ..config_tables import check_fields
from ..transforms import (
    quat_angle,
    quat_from_pose,
    quat_mul,
    quat_rotate_towards,
    quat_slerp,
    tool_z,
    wpr_from_quats,
)
from .clearance import ClearanceModel, Tool, Workspace
from .fll import load_fll
from .fuzzy import Engine, FuzzyConfigError, Trapezoid, Triangle

__all__ = ["AvoidanceConfig", "AvoidancePlan", "plan_avoidance", "default_engine", "DEFAULT_RULE_BASE",
           "ENGINE_INPUTS", "ENGINE_OUTPUTS"]

DEFAULT_RULE_BASE = Path(__file__).with_name("default.fll")

#: Inputs the planner feeds the engine (all mm, governing box frame), in this order; their
#: meaning is documented at the top of ``default.fll``. ``way_top`` and ``way_turn`` are
#: computed only while ``line_gap < 0`` (0 otherwise).
ENGINE_INPUTS = ("ex", "ey", "ez", "gap_px", "gap_nx", "gap_py", "gap_ny", "span_x", "span_y", "gap_top",
                 "gap_box", "line_gap", "way_top", "way_turn")
#: Outputs the planner reads: increments (mm, box frame) and tool tilts (deg, box's fixed axes).
ENGINE_OUTPUTS = ("dx", "dy", "dz", "rx", "ry")

_LINE_SLACK = 10.0  # mm: a straight way this much closer to the box than the goal is still 'blocked'
_FAR = 1.0e6  # free gap used when no box is within the influence distance; also caps route lengths


_TWO_PI = 2.0 * math.pi
_ONE_DEG = math.radians(1.0)


def _taut(points, turn_sign: float) -> float:
    """Length of the taut string through ``points`` (2D) that keeps an obstacle on one side.

    Corners where the string would turn against ``turn_sign`` (+1: left turns only, the
    obstacle on the left) do not touch it and are dropped (one Graham-scan pass).
    """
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


def _around_ccw(u, g, hx: float, hy: float, corner_ok=(True, True, True, True), corner_angles=None) -> float:
    """Length of the shortest plan-view path from ``u`` to ``g`` (box frame, mm) around the
    rectangle ``|x| <= hx, |y| <= hy`` travelling counter-clockwise (about +z); ``_FAR`` when
    it passes a corner ``corner_ok`` rules out (corners in the order (hx, -hy), (hx, hy),
    (-hx, hy), (-hx, -hy)). ``corner_angles`` are the corners' ``atan2`` if already known."""
    corners = ((hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy))
    if corner_angles is None:
        corner_angles = [math.atan2(c[1], c[0]) for c in corners]
    a_u = math.atan2(u[1], u[0])
    sweep = (math.atan2(g[1], g[0]) - a_u) % _TWO_PI
    passed = sorted([((corner_angles[0] - a_u) % _TWO_PI, 0), ((corner_angles[1] - a_u) % _TWO_PI, 1),
                     ((corner_angles[2] - a_u) % _TWO_PI, 2), ((corner_angles[3] - a_u) % _TWO_PI, 3)])
    path = [(u[0], u[1])]
    for a, k in passed:
        if a < sweep:
            if not corner_ok[k]:
                return _FAR
            path.append(corners[k])
    path.append((g[0], g[1]))
    return _taut(path, 1.0)


def route_lengths(u, g, hx: float, hy: float, hz: float,
                  corner_ok=(True, True, True, True)) -> Tuple[float, float, float]:
    """Approximate path lengths (mm) from ``u`` to ``g`` over the top, counter-clockwise and
    clockwise around the box ``|x| <= hx, |y| <= hy, z <= hz`` (box frame, grown by the clearance).

    Over the top: the taut path in the vertical plane through ``u`` and ``g`` over the part of
    the footprint the plan-view line crosses. Around a side: the taut plan-view path around the
    footprint, with the height change spread along it (exact for a box standing on the floor).
    A side route is ``_FAR`` when ``u`` or ``g`` is above the footprint (it cannot go around)
    or when it passes a footprint corner that ``corner_ok`` rules out (see :func:`_around_ccw`).
    """
    direct = math.dist(u, g)
    dx, dy = g[0] - u[0], g[1] - u[1]
    d_h = math.hypot(dx, dy)
    # plan-view line against the footprint (slabs x then y)
    t_in, t_out = 0.0, 1.0
    for p0, d, h in ((u[0], dx, hx), (u[1], dy, hy)):
        if d == 0.0:
            if abs(p0) > h:
                t_in, t_out = 1.0, 0.0
            continue
        t1, t2 = (-h - p0) / d, (h - p0) / d
        near = t2 if t2 < t1 else t1  # min(t1, t2)
        far = t2 if t2 > t1 else t1  # max(t1, t2)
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
    mirrored = (corner_ok[1], corner_ok[0], corner_ok[3], corner_ok[2])  # y -> -y swaps the corners
    cw = math.hypot(_around_ccw((u[0], -u[1]), (g[0], -g[1]), hx, hy, mirrored, angles), rise)
    return top, ccw, cw


@functools.lru_cache(maxsize=16)
def _cached_default(path: str, mtime: float, step: float, big: float, small: float, very_small: float) -> Engine:
    engine = load_fll(path)
    _scale_engine(engine, step, big, small, very_small)
    return engine


@functools.lru_cache(maxsize=16)
def _cached_file(path: str, mtime: float) -> Engine:
    return load_fll(path)  # keyed by modification time: an edited file is read again


def default_engine(step_mm: float = 50.0, big_mm: float = 30.0, small_mm: float = 5.0,
                   very_small_mm: float = 3.0) -> Engine:
    """The shipped rule base with its step and Sugeno constants set (chapter defaults).

    The attraction labels scale with the step: ``contact`` peaks at 0, ``close`` at
    ``step / 2`` and ``far`` is full from ``step`` on, so the attraction output is exactly the
    distance to the goal clipped to ``step_mm`` per axis.
    """
    p = DEFAULT_RULE_BASE
    return _cached_default(str(p), p.stat().st_mtime, float(step_mm), float(big_mm), float(small_mm),
                           float(very_small_mm))


def _scale_engine(engine: Engine, step: float, big: float, small: float, very_small: float) -> None:
    h = step / 2.0
    shapes = {"far_neg": Trapezoid("far_neg", -math.inf, -math.inf, -step, -h),
              "close_neg": Triangle("close_neg", -step, -h, 0.0),
              "contact": Triangle("contact", -h, 0.0, h),
              "close_pos": Triangle("close_pos", 0.0, h, step),
              "far_pos": Trapezoid("far_pos", h, step, math.inf, math.inf)}
    for name in ("ex", "ey", "ez"):
        var = engine.inputs.get(name)
        if var is None:
            continue
        var.terms = [shapes.get(t.name, t) for t in var.terms]
    values = {"step_neg": -step, "half_neg": -h, "half_pos": h, "step_pos": step, "big_pos": big, "big_neg": -big,
              "small_neg": -small, "small_pos": small, "very_small_pos": very_small}
    for name in ("dx", "dy", "dz"):
        var = engine.outputs.get(name)
        if var is None:
            continue
        var.minimum, var.maximum = -max(step, big), max(step, big)
        for t in var.terms:
            if t.name in values:
                t.value = float(values[t.name])
    # rules hold references to the old term objects: re-parse them against the new ones
    for block in engine.blocks:
        block.rules = [engine.rule(r.text) for r in block.rules]
    engine._compiled = None
    engine.validate()


@dataclass(frozen=True)
class AvoidanceConfig:
    """Planner parameters (mm, degrees). Chapter defaults: step 50, big 30, small 5, very small 3.

    Parameters
    ----------
    clearance_mm : float
        Margin the capsule keeps from every box (boxes are grown by it), >= 0.
    step_mm : float
        Largest TCP translation per step (also scales the attraction labels), > 0.
    big_mm, small_mm, very_small_mm : float
        Sugeno singletons of the avoidance actions (rise, creep, hover), > 0.
    max_rotation_step_deg : float
        Largest tool rotation per step, in (0, 180].
    decimation : int
        Send every ``decimation``-th waypoint as a command (chapter: 4), >= 1.
    max_steps : int
        Step limit; reaching it is a failure with a reason.
    stall_steps : int
        Fail when the goal distance has not improved by 1 mm within this many steps.
    influence_mm : float
        Boxes whose grown surface is farther from the TCP than this do not govern the step.
    max_obstacles : int
        Most boxes accepted in one plan.
    workspace : Workspace
        Floor and reach limits.
    rule_base : str, Path, Engine or None
        FLL file or engine to use instead of the shipped ``default.fll``.
    """

    clearance_mm: float = 20.0
    step_mm: float = 50.0
    big_mm: float = 30.0
    small_mm: float = 5.0
    very_small_mm: float = 3.0
    max_rotation_step_deg: float = 30.0
    decimation: int = 4
    max_steps: int = 400
    stall_steps: int = 80
    influence_mm: float = 400.0
    max_obstacles: int = 4
    workspace: Workspace = field(default_factory=Workspace)
    rule_base: Optional[Union[str, Path, Engine]] = None

    def __post_init__(self):
        check_fields(self, positive=("step_mm", "big_mm", "small_mm", "very_small_mm", "max_rotation_step_deg",
                                     "influence_mm"), non_negative=("clearance_mm",),
                     integers=("decimation", "max_steps", "stall_steps", "max_obstacles"), prefix="AvoidanceConfig.")
        if self.max_rotation_step_deg > 180:
            raise ValueError(f"AvoidanceConfig.max_rotation_step_deg must be <= 180, got {self.max_rotation_step_deg}")
        if not isinstance(self.workspace, Workspace):
            raise ValueError(f"AvoidanceConfig.workspace must be a Workspace, got {type(self.workspace).__name__}")

    def engine(self) -> Engine:
        """The engine this configuration plans with (validated, with the planner's inputs/outputs)."""
        if self.rule_base is None:
            engine = default_engine(self.step_mm, self.big_mm, self.small_mm, self.very_small_mm)
        elif isinstance(self.rule_base, Engine):
            engine = self.rule_base.validate()
        else:
            path = Path(self.rule_base)
            try:
                mtime = path.stat().st_mtime
            except OSError as exc:
                raise FuzzyConfigError(f"cannot read rule base {path}: {exc}") from None
            engine = _cached_file(str(path.resolve()), mtime)
        missing_in = [n for n in ENGINE_INPUTS if n not in engine.inputs]
        missing_out = [n for n in ENGINE_OUTPUTS if n not in engine.outputs]
        extra_in = [n for n in engine.inputs if n not in ENGINE_INPUTS]
        if missing_in or missing_out or extra_in:
            raise FuzzyConfigError(
                f"rule base '{engine.name}' does not fit the planner: missing inputs {missing_in}, "
                f"missing outputs {missing_out}, unknown inputs {extra_in} (the planner provides "
                f"{list(ENGINE_INPUTS)} and reads {list(ENGINE_OUTPUTS)})")
        return engine


@dataclass
class AvoidancePlan:
    """Result of :func:`plan_avoidance` (world = robot base frame; mm, degrees).

    Attributes
    ----------
    waypoints : ndarray, shape (N, 6)
        Every pose the controller produced, ``(x, y, z, W, P, R)``; row 0 is the start.
    commands : ndarray, shape (M, 6)
        The decimated poses to send (row 0 is the start, the last row the final waypoint).
    command_indices : ndarray of int, shape (M,)
        Row of each command in ``waypoints``.
    increments : ndarray, shape (N - 1, 5)
        Per step the chapter's ``[dx, dy, dz, rx, ry]``: TCP translation (world mm) and the x
        and y components (deg) of the step's world-frame rotation vector. The z component is
        not part of the chapter's command: the full rotation is in ``rotations``; poses are
        always rebuilt from ``waypoints``, never by summing increments.
    reached : bool
        The last waypoint is the goal pose.
    reason : str
        Why the plan stopped ("goal reached" or the failure).
    min_clearance_mm : float
        Smallest distance between the capsule surface and any box over the waypoints (inf without
        boxes); the swept motion between commands is certified to keep ``clearance_mm``.
    """

    waypoints: np.ndarray
    commands: np.ndarray
    command_indices: np.ndarray
    increments: np.ndarray
    reached: bool
    reason: str
    min_clearance_mm: float
    tool: Tool = field(default_factory=Tool)
    obstacles: Tuple[Box, ...] = ()
    start_pose: np.ndarray = field(default_factory=lambda: np.zeros(6))
    goal_pose: np.ndarray = field(default_factory=lambda: np.zeros(6))
    clearance_mm: float = 0.0
    #: Per step the full world-frame rotation vector (deg, axis times angle), shape (N - 1, 3);
    #: ``increments[:, 3:5] == rotations[:, :2]``.
    rotations: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    #: Accepted steps where the fuzzy proposal was shortened to a half or a quarter.
    shortened_steps: int = 0
    #: Accepted steps that made the fuzzy translation (full or half) without the proposed turn
    #: (orientation held, or turned towards pointing down).
    unturned_steps: int = 0
    #: Accepted steps that were not the fuzzy proposal (straight up, or turning on the spot):
    #: the planner's non-fuzzy fallbacks.
    fallback_steps: int = 0

    @property
    def steps(self) -> int:
        """Number of controller steps (waypoints minus the start)."""
        return len(self.waypoints) - 1

    @property
    def path_length_mm(self) -> float:
        """Length of the TCP polyline through the commands, mm."""
        if len(self.commands) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.commands[:, :3], axis=0), axis=1).sum())

    def to_dict(self) -> dict:
        """JSON-friendly summary (poses as lists)."""
        return {"reached": self.reached, "reason": self.reason, "steps": self.steps,
                "min_clearance_mm": self.min_clearance_mm, "path_length_mm": self.path_length_mm,
                "commands": self.commands.tolist(), "waypoints": self.waypoints.tolist()}


def _as_pose(name: str, pose) -> np.ndarray:
    try:
        arr = np.asarray(pose, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 6 numbers (x, y, z, W, P, R), got {pose!r}") from None
    if arr.shape != (6,):
        raise ValueError(f"{name} must be (x, y, z, W, P, R), shape (6,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite values: {arr}")
    return arr


def _wpr_poses(points: Sequence[Tuple[float, float, float]], quats: Sequence[tuple]) -> np.ndarray:
    out = np.empty((len(points), 6))
    out[:, :3] = points
    out[:, 3:] = wpr_from_quats(quats)
    return out


def _rotvec_deg(q0, q1) -> Tuple[float, float, float]:
    """World-frame rotation vector (deg; axis times angle) of the rotation taking q0 to q1."""
    qd = quat_mul(q1, (q0[0], -q0[1], -q0[2], -q0[3]))
    if qd[0] < 0:
        qd = tuple(-c for c in qd)
    s = math.sqrt(qd[1] ** 2 + qd[2] ** 2 + qd[3] ** 2)
    if s < 1e-12:
        return 0.0, 0.0, 0.0
    k = math.degrees(2.0 * math.atan2(s, qd[0])) / s
    return k * qd[1], k * qd[2], k * qd[3]


def plan_avoidance(start_pose, goal_pose, obstacles: Sequence[Box], tool: Optional[Tool] = None,
                   config: Optional[AvoidanceConfig] = None) -> AvoidancePlan:
    """Plan the alternative path from ``start_pose`` to ``goal_pose`` around ``obstacles``.

    Parameters
    ----------
    start_pose, goal_pose : array-like, shape (6,)
        ``(x, y, z, W, P, R)`` of the TCP in the robot base frame, mm and degrees
        (``R = Rz(R) @ Ry(P) @ Rx(W)``; W, P, R = 180, 0, 0 points the tool straight down).
    obstacles : sequence of Box
        Up to ``config.max_obstacles`` boxes (world frame).
    tool : Tool, optional
        The capsule modelling the tool body (default ``Tool()``).
    config : AvoidanceConfig, optional

    Returns
    -------
    AvoidancePlan
        ``reached`` tells whether the goal was reached; otherwise ``reason`` says why not, and
        the waypoints/commands up to the stop are still certified-safe (a safe partial path on
        which the supervisor holds the robot).

    Raises
    ------
    ValueError
        Malformed poses, obstacles that are not :class:`Box`, too many obstacles, bad config.
    """
    cfg = config if config is not None else AvoidanceConfig()
    if not isinstance(cfg, AvoidanceConfig):
        raise ValueError(f"config must be an AvoidanceConfig, got {type(cfg).__name__}")
    tool = tool if tool is not None else Tool()
    if not isinstance(tool, Tool):
        raise ValueError(f"tool must be a Tool, got {type(tool).__name__}")
    start = _as_pose("start_pose", start_pose)
    goal = _as_pose("goal_pose", goal_pose)
    boxes = list(obstacles) if obstacles is not None else []
    for i, b in enumerate(boxes):
        if not isinstance(b, Box):
            raise ValueError(f"obstacles[{i}] must be an assys.Box, got {type(b).__name__}")
    if len(boxes) > cfg.max_obstacles:
        raise ValueError(f"at most {cfg.max_obstacles} obstacles per plan, got {len(boxes)}")
    engine = cfg.engine()
    run = engine.compile()
    in_order = engine.input_names
    perm = [in_order.index(n) for n in ENGINE_INPUTS]  # planner order -> engine order
    out_order = engine.output_names
    oi = [out_order.index(n) for n in ENGINE_OUTPUTS]

    model = ClearanceModel(boxes, tool, cfg.clearance_mm, cfg.workspace)
    step = cfg.step_mm
    max_rot = math.radians(cfg.max_rotation_step_deg)
    req = model.required

    p = (float(start[0]), float(start[1]), float(start[2]))
    q = quat_from_pose(start)
    pg = (float(goal[0]), float(goal[1]), float(goal[2]))
    qg = quat_from_pose(goal)

    points: List[tuple] = [p]
    quats: List[tuple] = [q]

    counts = {"shortened": 0, "unturned": 0, "fallback": 0}

    def finish(reached: bool, reason: str) -> AvoidancePlan:
        return _build_plan(points, quats, reached, reason, model, cfg, tool, boxes, start, goal, counts)

    for label, slacks in (("start pose", model.pose_slacks(p, q)), ("goal pose", model.pose_slacks(pg, qg))):
        bad = [(model.names[k], s) for k, s in enumerate(slacks) if s < 0.0]
        if bad:
            what = ", ".join(f"{n} (slack {s:.1f} mm)" for n, s in bad)
            return finish(False, f"{label} violates {what}; not moving")

    reach_corner = cfg.workspace.reach_mm - model.wrist_lever
    corner_cache = {}

    def corner_reach(k: int) -> Tuple[bool, bool, bool, bool]:
        # a side route holds the tool level, pointing at the side: the wrist then sits a whole
        # lever further out, so a corner beyond reach - lever cannot be passed that way
        ok = corner_cache.get(k)
        if ok is None:
            box = boxes[k]
            bhx, bhy, _ = box.half_size_mm
            hx, hy = bhx + req, bhy + req
            bx, by = float(box.center_mm[0]), float(box.center_mm[1])
            flags = []
            for cx, cy in ((hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy)):
                wx, wy, _ = box.world_from_box_direction((cx, cy, 0.0))
                flags.append(math.hypot(bx + wx, by + wy) <= reach_corner)
            ok = tuple(flags)
            corner_cache[k] = ok
        return ok

    lever = tool.length_mm
    motion_is_clear, nearest_box = model.motion_is_clear, model.nearest_box  # bound once: the inner loop
    best_metric = math.dist(p, pg) + lever * quat_angle(q, qg)
    since_best = 0
    n_in = len(ENGINE_INPUTS)
    values = [0.0] * n_in
    identity_order = perm == list(range(n_in))  # the engine takes the planner's tuple as it is
    for _ in range(cfg.max_steps):
        dist_goal = math.dist(p, pg)
        ang_goal = quat_angle(q, qg)
        if dist_goal <= step + 1e-9:
            # final approach: straight onto the goal position, turning towards the goal
            # orientation by at most one rotation step (then on the spot until it is reached)
            last = ang_goal <= max_rot + 1e-12
            q_next = qg if last else quat_slerp(q, qg, max_rot / ang_goal)
            ok, _why = model.motion_is_clear(p, q, pg, q_next)
            if ok:
                points.append(pg)
                quats.append(q_next)
                if last:
                    return finish(True, "goal reached")
                p, q = pg, q_next
                continue

        # governing box: the one whose grown surface is nearest to the TCP
        k_gov, gov_gap = nearest_box(p)
        if k_gov >= 0 and gov_gap <= cfg.influence_mm:
            gov = boxes[k_gov]
            u, ug = gov.box_from_world_point(p), gov.box_from_world_point(pg)
            ghx, ghy, ghz = gov.half_size_mm
            hx, hy, hz = ghx + req, ghy + req, ghz + req
            # the straight TCP-goal line against the box, relative to the goal's own gap (up to
            # 10 mm): < 0 when the line runs closer to the box than the goal itself does
            line_gap = model.box_segment_distance(k_gov, p, pg) - req \
                - min(model.box_point_distance(k_gov, pg) - req, _LINE_SLACK)
            if line_gap < 0.0:
                top_len, ccw_len, cw_len = route_lengths(u, ug, hx, hy, hz, corner_reach(k_gov))
                way_top, way_turn = top_len - min(ccw_len, cw_len), cw_len - ccw_len
            else:  # the way inputs only matter while the line is blocked (line_gap < 0)
                way_top = way_turn = 0.0
            raw = (ug[0] - u[0], ug[1] - u[1], ug[2] - u[2],
                   u[0] - hx, -u[0] - hx, u[1] - hy, -u[1] - hy, abs(u[0]) - hx, abs(u[1]) - hy, u[2] - hz,
                   gov_gap, line_gap, way_top, way_turn)
            to_world = gov.world_from_box_direction
        else:
            raw = (pg[0] - p[0], pg[1] - p[1], pg[2] - p[2]) + (_FAR,) * 9 + (0.0, 0.0)
            to_world = None
        if identity_order:
            values = raw
        else:
            for k in range(n_in):
                values[perm[k]] = raw[k]
        outs, peaks = run(values)
        d = (outs[oi[0]], outs[oi[1]], outs[oi[2]])
        if to_world is not None:
            d = to_world(d)
        norm = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if norm > step:  # the per-axis outputs may add up to more than one step
            d = (d[0] * step / norm, d[1] * step / norm, d[2] * step / norm)

        # orientation: orthogonal to the side while a rotation rule holds, else towards the goal
        if max(peaks[oi[3]], peaks[oi[4]]) >= 0.5:
            rx, ry = math.radians(outs[oi[3]]), math.radians(outs[oi[4]])
            local = (-math.sin(ry), math.cos(ry) * math.sin(rx), -math.cos(ry) * math.cos(rx))
            target = to_world(local) if to_world is not None else local
            q_new = quat_rotate_towards(q, target, max_rot)
        elif ang_goal > 1e-12:
            q_new = quat_slerp(q, qg, min(1.0, max_rot / ang_goal))
        else:
            q_new = q

        # the fuzzy proposal, then the same move shortened, then its translation without the
        # turn (near the reach limit a tilt swings the wrist outwards) or turning the tool
        # down instead, and only then the
        # non-fuzzy fallbacks: straight up turning as proposed (a tilted tool beside a box can
        # turn once it has risen), straight up (boxes stand on the floor), turning on the spot.
        # Built one at a time: most steps accept the first candidate.
        full = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
        accepted, last_why = None, ""
        for rank in range(10):
            if rank == 0:
                cp, cq = full, q_new
            elif rank == 1:
                cp, cq = (p[0] + 0.5 * d[0], p[1] + 0.5 * d[1], p[2] + 0.5 * d[2]), q_new
            elif rank == 2:
                cp, cq = (p[0] + 0.25 * d[0], p[1] + 0.25 * d[1], p[2] + 0.25 * d[2]), q_new
            elif rank == 3:
                cp, cq = full, q
            elif rank == 4:
                cp, cq = (p[0] + 0.5 * d[0], p[1] + 0.5 * d[1], p[2] + 0.5 * d[2]), q
            elif rank == 5:
                # a tool left tilted (a turn was refused) may not be able to slerp to the goal
                # orientation beside a box: pointing down, its body stands clear above the TCP
                cp, cq = full, quat_rotate_towards(q, (0.0, 0.0, -1.0), max_rot)
            elif rank == 6:
                cp, cq = (p[0], p[1], p[2] + 0.5 * step), q_new
            elif rank == 7:
                cp, cq = (p[0], p[1], p[2] + step), q
            elif rank == 8:
                cp, cq = (p[0], p[1], p[2] + 0.5 * step), q
            else:
                cp, cq = p, q_new
            if math.dist(cp, p) < 1e-9 and quat_angle(cq, q) < 1e-9:
                continue
            ok, why = motion_is_clear(p, q, cp, cq)
            if ok:
                accepted = (cp, cq)
                if rank in (1, 2):
                    counts["shortened"] += 1
                elif rank in (3, 4, 5):
                    counts["unturned"] += 1
                elif rank >= 5:
                    counts["fallback"] += 1
                break
            last_why = why or last_why
        if accepted is None:
            return finish(False, f"no certified step from waypoint {len(points) - 1}: {last_why or 'no motion proposed'}")
        p, q = accepted
        px = p[0]
        for back in range(max(0, len(points) - 40), len(points) - 1):
            # |dx| >= 1 rules a point out before the distance is computed (dist >= |dx|)
            pb = points[back]
            if -1.0 < pb[0] - px < 1.0 and math.dist(pb, p) < 1.0 and quat_angle(quats[back], q) < _ONE_DEG:
                points.append(p)
                quats.append(q)
                return finish(False, f"oscillation: waypoint {len(points) - 1} repeats waypoint {back}")
        points.append(p)
        quats.append(q)
        metric = math.dist(p, pg) + lever * quat_angle(q, qg)
        if metric < best_metric - 1.0:
            best_metric, since_best = metric, 0
        else:
            since_best += 1
            if since_best >= cfg.stall_steps:
                return finish(False, f"no progress towards the goal for {cfg.stall_steps} steps")
    return finish(False, f"step limit of {cfg.max_steps} reached before the goal")


def _same_straight_motion(points, quats, i: int, j: int) -> bool:
    """Whether waypoints i..j lie in order on the segment i -> j with one capsule axis direction.

    Orientations that differ only by a roll about that common tool axis keep the capsule axis
    fixed (the relative rotation is about the axis itself), so the straight motion i -> j sweeps
    exactly the union of the certified steps between them and needs no certificate of its own.
    """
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


def _decimate(points, quats, model: ClearanceModel, k: int) -> List[int]:
    """Indices of the commands: every k-th waypoint where the long motion is certified (or is the
    same straight motion as its steps), else every (k // 2)-th, ..., down to every waypoint."""
    n = len(points)
    idx = [0]
    i = 0
    while i < n - 1:
        span = k
        while True:
            j = min(i + span, n - 1)
            if j == i + 1 or _same_straight_motion(points, quats, i, j) or \
                    model.motion_is_clear(points[i], quats[i], points[j], quats[j])[0]:
                break
            span = max(1, min(span, j - i) // 2)
        idx.append(j)
        i = j
    return idx


def _build_plan(points, quats, reached, reason, model, cfg, tool, boxes, start, goal, counts) -> AvoidancePlan:
    idx = _decimate(points, quats, model, cfg.decimation) if len(points) > 1 else [0]
    poses = _wpr_poses(points, quats)
    # rows gathered as floats and converted once (row-wise numpy writes cost ~1 us each)
    rot_rows = [_rotvec_deg(quats[i], quats[i + 1]) for i in range(len(points) - 1)]
    inc_rows = [(b[0] - a[0], b[1] - a[1], b[2] - a[2], r[0], r[1])
                for a, b, r in zip(points, points[1:], rot_rows)]
    inc = np.array(inc_rows, dtype=float).reshape(len(points) - 1, 5)
    rot = np.array(rot_rows, dtype=float).reshape(len(points) - 1, 3)
    # exact minimum capsule-to-box distance over the waypoints
    best = model.min_box_clearance(points, quats)
    return AvoidancePlan(waypoints=poses, commands=poses[idx], command_indices=np.asarray(idx, dtype=int),
                         increments=inc, reached=reached, reason=reason, min_clearance_mm=float(best),
                         tool=tool, obstacles=tuple(boxes), start_pose=start, goal_pose=goal,
                         clearance_mm=cfg.clearance_mm, rotations=rot, shortened_steps=counts["shortened"],
                         unturned_steps=counts["unturned"], fallback_steps=counts["fallback"])
