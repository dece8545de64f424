"""The chapter's work cell as numbers: three ceiling cameras in a triangle above the workspace
of a FANUC Arc Mate 100iB, and the box-placement region.

World frame = robot base frame, mm; the floor is the plane z = 0.
"""

from __future__ import annotations

import numpy as np

from ..geometry import Camera, CameraRig

__all__ = [
    "WORKSPACE_CENTER_MM",
    "WORKSPACE_MIN_MM",
    "WORKSPACE_MAX_MM",
    "OBSTACLE_REGION_MIN_MM",
    "OBSTACLE_REGION_MAX_MM",
    "DEFAULT_DISTORTION",
    "default_intrinsics",
    "default_rig",
]

# Where the cameras look: the middle of the robot's working area in front of the base.
WORKSPACE_CENTER_MM = np.array([900.0, 0.0, 0.0])
# The volume the cameras guard (obstacles and reconstructed points must lie inside it).
WORKSPACE_MIN_MM = np.array([300.0, -800.0, 0.0])
WORKSPACE_MAX_MM = np.array([1500.0, 800.0, 1200.0])
# Where an obstacle's footprint centre may be placed so that all three cameras see its top.
OBSTACLE_REGION_MIN_MM = np.array([550.0, -450.0])
OBSTACLE_REGION_MAX_MM = np.array([1250.0, 450.0])

# Barrel distortion of a small wide-angle network-camera lens (k1, k2, p1, p2, k3).
DEFAULT_DISTORTION = np.array([-0.23, 0.065, 0.0009, -0.0006, -0.006])


def default_intrinsics(index: int = 0) -> np.ndarray:
    """K of a 640x480 camera with a ~60 deg horizontal field of view; each unit slightly different."""
    rng = np.random.default_rng(1000 + index)  # fixed manufacturing spread, not per-run noise
    fx = 555.0 + rng.uniform(-6, 6)
    fy = fx * (1.0 + rng.uniform(-0.004, 0.004))
    cx = 319.5 + rng.uniform(-5, 5)
    cy = 239.5 + rng.uniform(-4, 4)
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def default_rig(
    height_mm: float = 2800.0, spacing_mm: float = 1200.0, center_mm=WORKSPACE_CENTER_MM, distortion=DEFAULT_DISTORTION
) -> CameraRig:
    """Three ceiling cameras ``cam1..cam3`` on an equilateral triangle of side ``spacing_mm``,
    ``height_mm`` above the floor, all looking at the workspace centre on the floor.

    The image top of every camera points roughly towards the robot (world -x), so a user
    looking at the three views sees the cell the same way round.
    """
    center = np.asarray(center_mm, dtype=float)
    radius = spacing_mm / np.sqrt(3.0)
    cams = {}
    for i in range(3):
        angle = np.radians(90.0 + 120.0 * i)
        pos = center + np.array([radius * np.cos(angle), radius * np.sin(angle), 0.0])
        pos[2] = height_mm
        cams[f"cam{i + 1}"] = Camera.look_at(
            pos, center, default_intrinsics(i), distortion, (640, 480), up_world=(-1.0, 0.0, 0.0), name=f"cam{i + 1}"
        )
    return CameraRig(cams)
