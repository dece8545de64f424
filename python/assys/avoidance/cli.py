"""``assys plan-demo``: plan one avoidance scene, print the summary, optionally draw it.

Owns the avoidance subcommands of the main CLI (registered through ``COMMAND_MODULES``).
"""

from __future__ import annotations

import argparse
import json

from ..box import Box
from .clearance import Tool
from .planner import AvoidanceConfig, plan_avoidance
from .scenarios import random_scene

__all__ = ["register"]


def register(subparsers) -> None:
    """Add ``plan-demo`` to the main parser's subcommands."""
    p = subparsers.add_parser(
        "plan-demo",
        help="plan an avoidance path around a box and draw it (chapter Fig. 10)",
        description="Plan the fuzzy alternative path for the chapter-like scene (or a suite scene "
        "with --seed), print a summary and write a PNG with --out.",
    )
    p.add_argument("--seed", type=int, default=None, help="use scene SEED of the 5,000-scene suite")
    p.add_argument("--out", default=None, help="PNG file to write (needs the 'plot' extra)")
    p.add_argument("--decimation", type=int, default=4, help="send every N-th waypoint (default 4)")
    p.add_argument("--clearance", type=float, default=20.0, help="clearance margin, mm (default 20)")
    p.add_argument("--rule-base", default=None, help="FLL rule base to use instead of the shipped one")
    p.add_argument("--json", action="store_true", help="print the plan as JSON")
    p.set_defaults(func=_plan_demo)


def _plan_demo(args: argparse.Namespace) -> int:
    if args.seed is not None:
        scene = random_scene(args.seed, clearance_mm=args.clearance)
        start, goal, boxes, tool = scene.start_pose, scene.goal_pose, list(scene.boxes), scene.tool
    else:  # the chapter's set-up: a foam box in front of the robot, start and goal on either side
        boxes = [Box.on_floor(900.0, 0.0, (200.0, 300.0, 400.0), yaw_deg=15.0)]
        start, goal, tool = (1250.0, 60.0, 200.0, 180.0, 0.0, 0.0), (600.0, -60.0, 180.0, 180.0, 0.0, 0.0), Tool()
    cfg = AvoidanceConfig(clearance_mm=args.clearance, decimation=args.decimation, rule_base=args.rule_base)
    plan = plan_avoidance(start, goal, boxes, tool, cfg)
    if args.json:
        print(json.dumps(plan.to_dict(), indent=1))
    else:
        print(f"{'reached' if plan.reached else 'NOT reached'}: {plan.reason}")
        print(
            f"steps {plan.steps}, commands {len(plan.commands)}, path {plan.path_length_mm:.0f} mm, "
            f"min clearance {plan.min_clearance_mm:.1f} mm (margin {cfg.clearance_mm:g} mm)"
        )
    if args.out:
        from .plot import plot_plan

        print(f"wrote {plot_plan(plan, args.out)}")
    return 0 if plan.reached else 1
