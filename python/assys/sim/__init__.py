"""The simulated work cell: a test and demo fixture, never a shortcut around the real interfaces.

- :mod:`assys.sim.cell`: the chapter's geometry (three ceiling cameras, the workspace).
- :mod:`assys.sim.scene`: what is in the cell (obstacle, clutter, occluder, arm) and its motion.
- :mod:`assys.sim.renderer`: the camera images (textured floor, shading, lens, noise, JPEG).
- :mod:`assys.sim.ground_truth`: exact corners, projections and visibility.
- issue 12: :mod:`~assys.sim.shapes` (cylinders, prisms, capsules, obstacles of them),
  :mod:`~assys.sim.materials`, :mod:`~assys.sim.floors`, :mod:`~assys.sim.lighting` (lamps,
  shadows, exposure), :mod:`~assys.sim.raytrace` (the ray caster such scenes are drawn with),
  :mod:`~assys.sim.scenarios_perception` (the acceptance suites' scenes), :mod:`~assys.sim.gallery`.

:class:`SimulatedCell` ties them together for the common case.
"""

from __future__ import annotations

import numpy as np

from ..box import Box
from .cell import (
    OBSTACLE_REGION_MAX_MM,
    OBSTACLE_REGION_MIN_MM,
    WORKSPACE_CENTER_MM,
    WORKSPACE_MAX_MM,
    WORKSPACE_MIN_MM,
    default_rig,
)
from .floors import Floor, PaintedLine
from .ground_truth import GroundTruth, ObstacleTruth, ground_truth, occupancy_truth, true_obstacles, view_truth
from .lighting import Exposure, Light, Lighting
from .materials import FLOOR_GREY, Label, Material, Tape
from .renderer import Renderer, RenderOptions
from .scenarios_perception import box_material, detection_suite, empty_suite, mixed_suite, with_frame_effects
from .scene import Capsule, CellScene, ObstacleMotion, Solid, random_scene
from .shapes import Cylinder, Obstacle, Prism  # issue 12: shapes, materials, floors, lights

__all__ = [
    "Box",
    "Capsule",
    "CellScene",
    "GroundTruth",
    "ObstacleMotion",
    "RenderOptions",
    "Renderer",
    "SimulatedCell",
    "Solid",
    "default_rig",
    "default_scene",
    "ground_truth",
    "random_scene",
    "WORKSPACE_CENTER_MM",
    "WORKSPACE_MIN_MM",
    "WORKSPACE_MAX_MM",
    "OBSTACLE_REGION_MIN_MM",
    "OBSTACLE_REGION_MAX_MM",
    "Cylinder",
    "Prism",
    "Obstacle",
    "Material",
    "Tape",
    "Label",
    "FLOOR_GREY",
    "Floor",
    "PaintedLine",
    "Light",
    "Lighting",
    "Exposure",
    "ObstacleTruth",
    "occupancy_truth",
    "true_obstacles",
    "view_truth",
    "box_material",
    "detection_suite",
    "empty_suite",
    "mixed_suite",
    "with_frame_effects",
]


def default_scene() -> CellScene:
    """The chapter's default: a 300 x 300 mm foam block, 400 mm tall, in the workspace."""
    return CellScene(obstacle=Box.on_floor(950.0, 120.0, (300.0, 300.0, 400.0), yaw_deg=20.0))


class SimulatedCell:
    """A rig, a renderer and a scene: ``views()`` gives the three pictures, ``truth()`` the answers.

    Parameters
    ----------
    rig : CameraRig, optional (the default three-camera rig)
    scene : CellScene, optional (:func:`default_scene`)
    options : RenderOptions, optional
    seed : int
    """

    def __init__(
        self, rig=None, scene: CellScene | None = None, options: RenderOptions = RenderOptions(), seed: int = 0
    ):
        self.rig = rig if rig is not None else default_rig()
        self.scene = scene if scene is not None else default_scene()
        self.renderer = Renderer(self.rig.cameras, options, seed)

    def views(self, scene: CellScene | None = None) -> list[np.ndarray]:
        return self.renderer.render_all(self.scene if scene is None else scene)

    def truth(self, scene: CellScene | None = None) -> GroundTruth:
        return ground_truth(self.scene if scene is None else scene, self.rig.cameras)
