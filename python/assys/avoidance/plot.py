"""Picture of an avoidance plan in the style of the chapter's Fig. 10.

Owns :func:`plot_plan`: a 3D view (world = robot base frame, mm) with the box(es), the
regular path (the straight line start -> goal), the alternative path (all waypoints), the
commands actually sent (crosses) and the tool orientation along the path (short segments
along the capsule axis, from the TCP back towards the flange). Matplotlib is an optional
dependency (``pip install assys[plot]``) and is drawn with the Agg backend (no display).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

import numpy as np

from ..transforms import matrix_from_pose
from .planner import AvoidancePlan

__all__ = ["plot_plan"]

_FACES = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]


def plot_plan(plan: AvoidancePlan, path: Union[str, Path], title: Optional[str] = None, dpi: int = 120) -> Path:
    """Write a PNG of ``plan`` to ``path`` and return the path.

    Raises
    ------
    ImportError
        When matplotlib is not installed (the message says which extra to install).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("plot_plan needs matplotlib: pip install 'assys[plot]'") from exc

    out = Path(path)
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    for box in plan.obstacles:
        c = box.corners()
        ax.add_collection3d(
            Poly3DCollection(
                [[c[i] for i in f] for f in _FACES],
                facecolor=(0.85, 0.55, 0.2, 0.35),
                edgecolor=(0.5, 0.3, 0.1, 0.9),
                linewidth=0.8,
            )
        )
    start, goal = plan.start_pose[:3], plan.goal_pose[:3]
    ax.plot(*np.stack([start, goal]).T, "k--", linewidth=1.0, label="regular path")
    wp = plan.waypoints
    ax.plot(wp[:, 0], wp[:, 1], wp[:, 2], "-", color="tab:green", linewidth=1.2, label="alternative path")
    cmd = plan.commands
    ax.plot(cmd[:, 0], cmd[:, 1], cmd[:, 2], "x", color="tab:blue", markersize=7, mew=2, label="sent commands")
    # tool orientation: the capsule axis at every waypoint
    for pose in wp:
        m = matrix_from_pose(pose)
        tip, back = m[:3, 3], m[:3, 3] - plan.tool.length_mm * m[:3, 2]
        ax.plot(*np.stack([tip, back]).T, "-", color="tab:red", linewidth=0.7, alpha=0.7)
    ax.plot([], [], "-", color="tab:red", label=f"tool axis ({plan.tool.length_mm:g} mm)")
    ax.scatter(*start, color="k", s=25)
    ax.scatter(*goal, color="tab:purple", s=25)
    pts = np.concatenate([wp[:, :3], *[b.corners() for b in plan.obstacles]] if plan.obstacles else [wp[:, :3]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2.0, max(float((hi - lo).max()) / 2.0, 100.0) + 50.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(max(0.0, centre[2] - half), centre[2] + half)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    status = "goal reached" if plan.reached else f"stopped: {plan.reason}"
    ax.set_title(
        title or f"{status}; {plan.steps} steps, {len(cmd)} commands, min clearance {plan.min_clearance_mm:.0f} mm",
        fontsize=9,
    )
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
