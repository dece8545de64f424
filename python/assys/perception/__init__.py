"""Obstacle perception: watching every frame, and the 3D box once the obstacle is still.

- :mod:`.arm_mask`: the robot arm erased from the pictures, the box-against-arm-mask test.
- :mod:`.change`: per-camera change detection (pixel labels).
- :mod:`.watching`: labels -> occupancy of the guarded volume -> presence policy, motion.
- :mod:`.reconstruction`: per obstacle cluster: CSS corners -> trinocular matches ->
  triangulation -> gates -> rectangles that must explain the images, else the cluster's box.
- :mod:`.box_fit`: the top-face rectangle -> :class:`assys.Box`, its uncertainty (residual and
  calibration).
- :mod:`.config`: every tunable.
"""

from .arm_mask import ArmEraser, box_meets_arm, capsule_mask
from .box_fit import BoxFit, BoxFitConfig, BoxFitError, fit_box_from_top_corners, select_top_face
from .config import PerceptionConfig
from .reconstruction import ObstacleAttempt, ObstacleDetector, Reconstruction
from .watching import ClusterReport, OccupancyReport, ViewWatch, Watcher, WatchResult, square_ratio

__all__ = [
    "ArmEraser",
    "BoxFit",
    "BoxFitConfig",
    "BoxFitError",
    "ClusterReport",
    "ObstacleAttempt",
    "OccupancyReport",
    "ObstacleDetector",
    "PerceptionConfig",
    "Reconstruction",
    "ViewWatch",
    "Watcher",
    "WatchResult",
    "box_meets_arm",
    "capsule_mask",
    "fit_box_from_top_corners",
    "select_top_face",
    "square_ratio",
]
