"""What is in the simulated cell at one instant: the obstacle, clutter, an occluder, the arm.

A :class:`CellScene` is plain data (boxes and capsules in the world frame, mm). Motion is a
function of time that yields scenes (:class:`ObstacleMotion`); the renderer draws a scene, the
ground truth module measures it. Random scenes for test suites come from :func:`random_scene`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from ..box import Box
from .cell import OBSTACLE_REGION_MAX_MM, OBSTACLE_REGION_MIN_MM
from .shapes import Capsule, Obstacle

__all__ = ["Capsule", "Solid", "CellScene", "ObstacleMotion", "random_scene"]

# Colours (BGR) chosen like the chapter's cell: a light foam block on a darker patterned floor.
FOAM_BGR = (95, 190, 235)
CLUTTER_BGR = ((150, 120, 90), (70, 90, 160), (120, 150, 120))
ARM_BGR = (20, 200, 240)  # FANUC yellow
OCCLUDER_BGR = (60, 60, 70)


@dataclass(frozen=True)
class Solid:
    """A box with a colour, for clutter and occluders."""

    box: Box
    color_bgr: tuple = CLUTTER_BGR[0]


@dataclass(frozen=True)
class CellScene:
    """One instant of the cell.

    Attributes
    ----------
    obstacle : Box or None
        The foam obstacle (the object assys must find).
    clutter : sequence of Solid
        Other objects standing in the cell (not the obstacle, but may confuse detection).
    occluders : sequence of Solid
        Objects that may hide parts of the obstacle from some cameras.
    arm : sequence of Capsule
        The robot arm drawn as capsules, from the kinematics' link segments.
    light_gain : float
        Global illumination factor (1 = nominal); lighting changes in tests.

    The fields below are off by default; a scene that sets any of them is drawn by the ray
    caster (:mod:`assys.sim.raytrace`), a scene that sets none exactly as before.

    obstacle_material : Material or None
        How ``obstacle`` looks (cardboard, tape, labels, any colour); None = flat
        ``obstacle_color_bgr``.
    obstacles : sequence of Obstacle
        Further obstacles of any shape (cylinders, prisms, L-shapes, tables, people), each a
        group of primitives with materials; they are true obstacles for the ground truth.
    outside : sequence of Obstacle
        Things outside the guarded volume (a person beside the cell, a shelf): drawn where in
        view and casting shadows, but not obstacles.
    floor : Floor or None
        The floor's look (None = the legacy tiles).
    lighting : Lighting or None
        Lamps with cast shadows (None = the legacy directional light without shadows).
    exposure : Exposure, or one per view, or None
        The frames' exposure and white balance fields.
    jitter_px : (2,) or (n_views, 2) or None
        Sub-pixel camera shake: each view's image formation moves by this image-plane shift
        (du, dv) in px; the ground truth stays that of the calibrated camera.
    """

    obstacle: Box | None = None
    obstacle_color_bgr: tuple = FOAM_BGR
    clutter: Sequence[Solid] = ()
    occluders: Sequence[Solid] = ()
    arm: Sequence[Capsule] = ()
    light_gain: float = 1.0
    obstacle_material: object = None
    obstacles: Sequence[Obstacle] = ()
    outside: Sequence[Obstacle] = ()
    floor: object = None
    lighting: object = None
    exposure: object = None
    jitter_px: object = None

    @property
    def uses_raytracer(self) -> bool:
        """Whether any of the newer effects is set (the scene is then ray cast)."""
        return bool(
            self.obstacle_material is not None
            or self.obstacles
            or self.outside
            or self.floor is not None
            or self.lighting is not None
            or self.exposure is not None
            or self.jitter_px is not None
        )

    def background(self) -> "CellScene":
        """The same cell without its obstacles and arm: what the cameras learn as empty (clutter,
        occluders, outside things, floor, lighting, exposure and jitter are kept)."""
        return replace(self, obstacle=None, obstacles=(), arm=())

    def exposure_for(self, view: int):
        """The Exposure of view ``view`` (None: nominal)."""
        e = self.exposure
        if e is None or not isinstance(e, (tuple, list)):
            return e
        if view >= len(e):
            raise ValueError(f"scene.exposure has {len(e)} entries, but view {view} was asked for (one per view)")
        return e[view]

    def jitter_for(self, view: int) -> tuple[float, float]:
        """The image-plane shift (du, dv) px of view ``view``."""
        if self.jitter_px is None:
            return (0.0, 0.0)
        j = np.asarray(self.jitter_px, dtype=float)
        if j.ndim == 2:
            if view >= len(j) or j.shape[1] != 2:
                raise ValueError(f"scene.jitter_px must be (2,) or (n_views, 2), got shape {j.shape} for view {view}")
            j = j[view]
        if j.shape != (2,) or not np.all(np.isfinite(j)):
            raise ValueError(f"scene.jitter_px must be (2,) or (n_views, 2) finite px, got {self.jitter_px!r}")
        return float(j[0]), float(j[1])

    def with_obstacle(self, obstacle: Box | None) -> "CellScene":
        return replace(self, obstacle=obstacle)

    def with_arm(self, segments) -> "CellScene":
        """A copy with the arm set from ``(p0_mm, p1_mm, radius_mm)`` link segments."""
        return replace(self, arm=tuple(s if isinstance(s, Capsule) else Capsule(*s) for s in segments))


@dataclass
class ObstacleMotion:
    """The obstacle dragged along key frames ``(t_s, x_mm, y_mm, yaw_deg)``; linear in between.

    Before the first key frame there is no obstacle (it has not entered yet); after the last
    one it stays put, unless ``removed_at_s`` is set, from when the cell is empty again.
    """

    size_mm: np.ndarray
    keyframes: list
    removed_at_s: float | None = None
    base: CellScene = field(default_factory=CellScene)

    def obstacle_at(self, t_s: float) -> Box | None:
        times = np.array([k[0] for k in self.keyframes], dtype=float)
        if t_s < times[0] or (self.removed_at_s is not None and t_s >= self.removed_at_s):
            return None
        values = np.array([k[1:] for k in self.keyframes], dtype=float)
        x, y, yaw = (np.interp(t_s, times, values[:, j]) for j in range(3))
        return Box.on_floor(x, y, self.size_mm, yaw)

    def moving_at(self, t_s: float) -> bool:
        times = [k[0] for k in self.keyframes]
        return times[0] <= t_s < times[-1]

    def scene_at(self, t_s: float) -> CellScene:
        return self.base.with_obstacle(self.obstacle_at(t_s))


def random_scene(
    rng: np.random.Generator,
    size_range_mm=(150.0, 500.0),
    height_range_mm=(150.0, 500.0),
    n_clutter: int = 0,
    occluder_corner=None,
    rig=None,
    light_gain_range=(0.85, 1.15),
) -> CellScene:
    """A random obstacle anywhere in the obstacle region, with optional clutter and an occluder.

    Parameters
    ----------
    rng : numpy Generator (the scene is a deterministic function of its state)
    size_range_mm, height_range_mm : (min, max) edge lengths
    n_clutter : number of small clutter solids placed away from the obstacle
    occluder_corner : (camera, corner index) or None
        If given (with ``rig``), a thin vertical pole is placed between that camera and that top
        corner of the obstacle, hiding it in that view only.
    """
    size = np.array([rng.uniform(*size_range_mm), rng.uniform(*size_range_mm), rng.uniform(*height_range_mm)])
    x, y = rng.uniform(OBSTACLE_REGION_MIN_MM, OBSTACLE_REGION_MAX_MM)
    obstacle = Box.on_floor(x, y, size, rng.uniform(-180.0, 180.0))
    clutter = []
    tries = 0
    while len(clutter) < n_clutter and tries < 100:
        tries += 1
        cs = np.array([rng.uniform(60, 160), rng.uniform(60, 160), rng.uniform(30, 120)])
        cx, cy = rng.uniform(OBSTACLE_REGION_MIN_MM - 150, OBSTACLE_REGION_MAX_MM + 150)
        candidate = Box.on_floor(cx, cy, cs, rng.uniform(-180, 180))
        gap = np.hypot(cx - x, cy - y) - 0.5 * (np.hypot(*size[:2]) + np.hypot(*cs[:2]))
        if gap > 80:
            clutter.append(Solid(candidate, CLUTTER_BGR[len(clutter) % len(CLUTTER_BGR)]))
    occluders = []
    if occluder_corner is not None:
        camera, corner_index = occluder_corner
        occluders.append(Solid(_pole_hiding(camera, obstacle.top_corners()[corner_index]), OCCLUDER_BGR))
    gain = rng.uniform(*light_gain_range)
    return CellScene(obstacle=obstacle, clutter=tuple(clutter), occluders=tuple(occluders), light_gain=gain)


def _pole_hiding(camera, point_world: np.ndarray, radius_mm: float = 35.0) -> Box:
    """A small block (a hanging lamp, a cable duct) on the ray camera -> point, at 60 % of the
    way: it hides that corner from that camera only."""
    c = camera.center_world
    p = c + 0.6 * (point_world - c)
    return Box(p, [2 * radius_mm, 2 * radius_mm, 2 * radius_mm], 0.0)


_SUITE_NAMES = (
    "detection_scene",
    "empty_scene",
    "mixed_scene",
    "detection_suite",
    "empty_suite",
    "mixed_suite",
    "with_frame_effects",
    "box_material",
)


def __getattr__(name):
    """The acceptance-suite generators live in :mod:`assys.sim.scenarios_perception`; they are
    reachable from here too (INTERFACES.md names sim.scene), loaded on first use."""
    if name in _SUITE_NAMES:
        from . import scenarios_perception

        return getattr(scenarios_perception, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
