"""The acceptance scenario suite of the avoidance planner: 5,000 seeded random scenes.

Every plan is checked by an independent verifier written here (not the planner's certificate):
the commanded motion is resampled with Rodrigues-interpolated orientation so that no point of
the capsule axis moves more than ``SAMPLE_MM`` between time samples, the axis is sampled every
``AXIS_SAMPLE_MM``, and ``Box.distance`` is evaluated at all those points. Every swept axis point
is within (8 + 10) / 2 mm of a sampled one, so samples keeping ``clearance_mm`` (20 mm) from every
box rule out any contact in between.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from assys.avoidance import AvoidanceConfig, plan_avoidance
from assys.avoidance.reference import lower_bound_length, shortest_path
from assys.avoidance.scenarios import random_scene
from assys.transforms import rotation_from_wpr

N_SCENES = 5000
SAMPLE_MM = 8.0  # largest motion of any capsule-axis point between time samples
AXIS_SAMPLE_MM = 10.0  # spacing of the sampled points along the capsule axis
REFERENCE_EVERY = 20  # the shortest-path references for every 20th scene (250 scenes)


def _rodrigues_path(rot_a: np.ndarray, rot_b: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """Rotations (n, 3, 3) turning uniformly about one axis from rot_a to rot_b (shortest way)."""
    rel = rot_a.T @ rot_b
    cos_angle = np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)
    angle = math.acos(cos_angle)
    skew = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    if np.linalg.norm(skew) < 1e-9 and cos_angle > 0.0:  # no rotation (up to rounding)
        return np.repeat(rot_a[None], len(ts), axis=0)
    if angle > math.pi - 1e-6 or np.linalg.norm(skew) < 1e-9:
        sym = (rel + np.eye(3)) / 2.0
        axis = sym[:, int(np.argmax(np.diag(sym)))]
    else:
        axis = skew
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    th = ts * angle
    steps = np.eye(3)[None] + np.sin(th)[:, None, None] * k[None] + (1 - np.cos(th))[:, None, None] * (k @ k)[None]
    return np.einsum("ij,njk->nik", rot_a, steps)


def _sample_motion(commands: np.ndarray, lever_mm: float):
    """TCP positions (S, 3) and tool z axes (S, 3) along the straight commanded motions."""
    tcps, axes = [], []
    for a, b in zip(commands[:-1], commands[1:]):
        ra, rb = rotation_from_wpr(*a[3:]), rotation_from_wpr(*b[3:])
        angle = math.acos(np.clip((np.trace(ra.T @ rb) - 1.0) / 2.0, -1.0, 1.0))
        travel = np.linalg.norm(b[:3] - a[:3]) + lever_mm * angle
        n = max(2, int(math.ceil(travel / SAMPLE_MM)) + 1)
        ts = np.linspace(0.0, 1.0, n)
        tcps.append(a[:3] + ts[:, None] * (b[:3] - a[:3]))
        axes.append(_rodrigues_path(ra, rb, ts)[:, :, 2])
    return np.concatenate(tcps), np.concatenate(axes)


def _axis_box_distance(tcp: np.ndarray, axis: np.ndarray, length: float, box) -> np.ndarray:
    """Signed distance (``Box.distance``) of the capsule axis to the box, per time sample: the
    minimum over points every ``AXIS_SAMPLE_MM`` along the axis (TCP and flange end included)."""
    n_axis = int(math.ceil(length / AXIS_SAMPLE_MM)) + 1
    s = np.linspace(0.0, length, n_axis)
    pts = tcp[:, None, :] - s[None, :, None] * axis[:, None, :]
    return box.distance(pts.reshape(-1, 3)).reshape(len(tcp), n_axis).min(axis=1)


def _verify(plan, scene, cfg):
    tool, ws = scene.tool, cfg.workspace
    tcp, axis = _sample_motion(plan.commands, tool.length_mm + ws.wrist_offset_mm)
    worst_box = math.inf
    half = tool.length_mm / 2.0
    for box in scene.boxes:
        # samples whose whole axis lies within half a length of its midpoint, farther than that
        # from the box by the margin, cannot violate it: the dense axis check is for the rest
        mid_clear = box.distance(tcp - half * axis) - half - tool.radius_mm
        near = mid_clear < cfg.clearance_mm + 1.0
        if not near.any():
            worst_box = min(worst_box, float(mid_clear.min()))
        else:
            clearance = _axis_box_distance(tcp[near], axis[near], tool.length_mm, box) - tool.radius_mm
            worst_box = min(worst_box, float(clearance.min()))
    low = np.minimum(tcp[:, 2], tcp[:, 2] - tool.length_mm * axis[:, 2]) - tool.radius_mm
    wrist = tcp - (tool.length_mm + ws.wrist_offset_mm) * axis
    reach = np.hypot(wrist[:, 0], wrist[:, 1])  # from the J1 axis (the base frame's z axis)
    height = np.maximum(wrist[:, 2], tcp[:, 2]).max()
    return worst_box, float(low.min()) - ws.floor_z_mm, float(reach.max()), float(height)


def test_sample_spacing_rules_out_contact_between_samples():
    # every point of the swept capsule axis is within SAMPLE_MM / 2 + AXIS_SAMPLE_MM / 2 of a
    # sampled point, so a sampled clearance of clearance_mm leaves no room for contact
    assert (SAMPLE_MM + AXIS_SAMPLE_MM) / 2.0 < AvoidanceConfig().clearance_mm


def test_scenes_hold_one_to_three_boxes_uniformly_all_across_the_straight_way():
    # the recipe (scenarios.py): the box count is uniform over 1-3 and every box blocks the
    # straight start-goal line, checked here independently on the grown footprints (plan view)
    counts = collections.Counter()
    for seed in range(600):
        scene = random_scene(seed)
        counts[len(scene.boxes)] += 1
        grow = scene.tool.radius_mm + scene.clearance_mm
        a, b = scene.start_pose[:3].copy(), scene.goal_pose[:3].copy()
        a[2] = b[2] = 0.0
        ts = np.linspace(0.0, 1.0, 2001)[:, None]
        line = a + ts * (b - a)
        for box in scene.boxes:
            local = np.abs(box.to_box_frame(line))[:, :2]
            assert np.any(np.all(local < box.size_mm[:2] / 2 + grow, axis=1)), f"seed {seed}: a box off the line"
    assert set(counts) == {1, 2, 3}
    for n in (1, 2, 3):  # uniform: 200 expected each, binomial sd about 11.5
        assert 150 <= counts[n] <= 250, counts


def test_scenario_suite_is_collision_free_and_reaches_the_goal():
    cfg = AvoidanceConfig()
    reached = collections.Counter()
    scenes = collections.Counter()
    reasons = collections.Counter()
    steps_by = collections.defaultdict(list)
    moves = collections.Counter()  # accepted steps by kind, over all plans
    ratios, worst = collections.defaultdict(list), math.inf
    above_lower = []  # plan length over the lower bound (rounded clearance zone): must be >= 1
    for seed in range(N_SCENES):
        scene = random_scene(seed, clearance_mm=cfg.clearance_mm)
        n_boxes = len(scene.boxes)
        scenes[n_boxes] += 1
        plan = plan_avoidance(scene.start_pose, scene.goal_pose, scene.boxes, scene.tool, cfg)
        assert len(plan.commands) >= 1
        if len(plan.commands) >= 2:
            box_clear, floor_clear, reach, height = _verify(plan, scene, cfg)
            worst = min(worst, box_clear)
            assert box_clear >= cfg.clearance_mm - 1e-2, f"seed {seed}: clearance {box_clear:.3f} mm"
            assert floor_clear >= cfg.workspace.floor_clearance_mm - 1e-3, f"seed {seed}: floor {floor_clear:.3f}"
            assert reach <= cfg.workspace.reach_mm + 1e-3, f"seed {seed}: reach {reach:.1f} mm"
            assert height <= cfg.workspace.shoulder_height_mm + cfg.workspace.reach_mm + 1e-3, f"seed {seed}"
        # bounded steps
        step_lengths = np.linalg.norm(np.diff(plan.waypoints[:, :3], axis=0), axis=1)
        assert np.all(step_lengths <= cfg.step_mm + 1e-6), f"seed {seed}: step {step_lengths.max():.2f} mm"
        assert plan.steps <= cfg.max_steps
        moves["all"] += plan.steps
        moves["shortened"] += plan.shortened_steps
        moves["unturned"] += plan.unturned_steps
        moves["fallback"] += plan.fallback_steps
        if plan.reached:
            reached[n_boxes] += 1
            np.testing.assert_allclose(plan.commands[-1, :3], scene.goal_pose[:3], atol=1e-6)
            steps_by[n_boxes].append(plan.steps)
            if seed % REFERENCE_EVERY == 0:
                grow = scene.tool.radius_mm + cfg.clearance_mm
                floor = cfg.workspace.floor_z_mm + scene.tool.radius_mm + cfg.workspace.floor_clearance_mm
                length, _ = shortest_path(scene.start_pose[:3], scene.goal_pose[:3], scene.boxes, grow, floor)
                ratios[n_boxes].append(plan.path_length_mm / length)
                lower = lower_bound_length(scene.start_pose[:3], scene.goal_pose[:3], scene.boxes, grow, floor)
                above_lower.append(plan.path_length_mm / lower)
        else:
            assert plan.reason and plan.reason != "goal reached"
            reasons[plan.reason.split(": ", 1)[0].split(" from waypoint")[0]] += 1
    rate = sum(reached.values()) / N_SCENES
    print(f"\navoidance suite: {N_SCENES} scenes, reached {rate:.2%}, failures {dict(reasons)}")
    print(f"worst sampled box clearance {worst:.2f} mm (margin {cfg.clearance_mm} mm)")
    print(
        f"accepted steps: {moves['all']}, fuzzy proposal shortened {moves['shortened'] / moves['all']:.2%}, "
        f"fuzzy translation without its turn {moves['unturned'] / moves['all']:.2%}, "
        f"non-fuzzy fallback {moves['fallback'] / moves['all']:.2%}"
    )
    print("| boxes | scenes | reached | steps median | path-length ratio median | p95 | ratio scenes |")
    every = [r for n in (1, 2, 3) for r in ratios[n]]
    for n in (1, 2, 3):
        r = np.array(ratios[n])
        print(
            f"| {n} | {scenes[n]} | {reached[n] / scenes[n]:.2%} | {np.median(steps_by[n]):.0f} "
            f"| {np.median(r):.3f} | {np.percentile(r, 95):.3f} | {len(r)} |"
        )
    print(
        f"| all | {N_SCENES} | {rate:.2%} | {np.median([s for v in steps_by.values() for s in v]):.0f} "
        f"| {np.median(every):.3f} | {np.percentile(every, 95):.3f} | {len(every)} |"
    )
    print(f"plan length / lower bound: min {min(above_lower):.3f} over {len(above_lower)} plans")
    assert rate >= 0.99
    assert moves["fallback"] <= 0.02 * moves["all"]
    # no plan is shorter than the lower bound (a shorter one would have cut a clearance zone)
    assert min(above_lower) >= 1.0 - 1e-6
