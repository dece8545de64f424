"""Obstacle perception: watching every frame, and the 3D box once the obstacle is still.

- :mod:`.arm_mask`: the robot arm erased from the pictures, the box-against-arm-mask test.
- :mod:`.watching`: background subtraction, the chapter's square-contour test, motion.
- :mod:`.reconstruction`: CSS corners -> trinocular matches -> triangulation -> gates.
- :mod:`.box_fit`: the top-face rectangle -> :class:`assys.Box` with its uncertainty.
- :mod:`.config`: every tunable.
"""

from .arm_mask import ArmEraser, box_meets_arm, capsule_mask
from .box_fit import BoxFit, BoxFitConfig, BoxFitError, fit_box_from_top_corners, select_top_face
from .config import PerceptionConfig
from .reconstruction import ObstacleDetector, Reconstruction
from .watching import ViewWatch, Watcher, WatchResult, square_ratio

__all__ = [
    "ArmEraser",
    "BoxFit",
    "BoxFitConfig",
    "BoxFitError",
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
