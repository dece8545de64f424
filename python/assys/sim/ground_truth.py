"""Exact ground truth of a simulated scene: the obstacle's 3D corners, their distorted
projections in each view and whether each corner is visible there; exact occupancy of a voxel
grid (:func:`occupancy_truth`), the true obstacles' footprints and heights
(:func:`true_obstacles`) and per-pixel masks of what each view sees (:func:`view_truth`).

Visibility is decided analytically, not from the picture: a corner is visible in a view when it
projects inside the image, lies on a face turned towards the camera, and the segment from the
optical centre to it meets no other solid (box slab test, capsule distance test).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..box import Box
from .renderer import _FACE_NORMALS_LOCAL, _FACES
from .scene import CellScene

__all__ = [
    "GroundTruth",
    "ground_truth",
    "ObstacleTruth",
    "true_obstacles",
    "scene_primitives",
    "occupancy_truth",
    "view_truth",
]


@dataclass(frozen=True)
class GroundTruth:
    """Attributes
    ----------
    box : Box
        The obstacle's true pose and size.
    corners_world : ndarray (8, 3)
        Box corners (bottom four, then top four), mm.
    pixels : ndarray (n_views, 8, 2)
        Distorted projections of every corner in every view (NaN behind the camera).
    visible : ndarray of bool (n_views, 8)
    """

    box: Box
    corners_world: np.ndarray
    pixels: np.ndarray
    visible: np.ndarray

    @property
    def top_corners_world(self) -> np.ndarray:
        return self.corners_world[4:]

    @property
    def top_pixels(self) -> np.ndarray:
        """(n_views, 4, 2)"""
        return self.pixels[:, 4:]

    @property
    def top_visible(self) -> np.ndarray:
        """(n_views, 4)"""
        return self.visible[:, 4:]


def _segment_hits_box(a: np.ndarray, b: np.ndarray, box: Box, margin: float = 0.0) -> bool:
    """Slab test of the segment a -> b against the box."""
    la, lb = box.to_box_frame(np.vstack([a, b]))
    half = box.size_mm / 2.0 + margin
    d = lb - la
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if abs(la[k]) > half[k]:
                return False
            continue
        ta, tb = (-half[k] - la[k]) / d[k], (half[k] - la[k]) / d[k]
        if ta > tb:
            ta, tb = tb, ta
        t0, t1 = max(t0, ta), min(t1, tb)
        if t0 > t1:
            return False
    return True


def _segment_segment_distance(p0, p1, q0, q1) -> float:
    """Shortest distance between two 3D segments (clamped closest points)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    if a < 1e-12 and e < 1e-12:
        return float(np.linalg.norm(r))
    if a < 1e-12:
        s, t = 0.0, np.clip(f / e, 0, 1)
    else:
        c = d1 @ r
        if e < 1e-12:
            t, s = 0.0, np.clip(-c / a, 0, 1)
        else:
            b = d1 @ d2
            denom = a * e - b * b
            s = np.clip((b * f - c * e) / denom, 0, 1) if denom > 1e-12 else 0.0
            t = (b * s + f) / e
            if t < 0:
                t, s = 0.0, np.clip(-c / a, 0, 1)
            elif t > 1:
                t, s = 1.0, np.clip((b - c) / a, 0, 1)
    return float(np.linalg.norm((p0 + s * d1) - (q0 + t * d2)))


def _segment_hits_any(a: np.ndarray, b: np.ndarray, prims) -> bool:
    """Whether the segment a -> b meets any of the primitives (exact ray casts)."""
    from .shapes import intersect

    d = b - a
    length = float(np.linalg.norm(d))
    u = (d / length)[None, :]
    return any(np.isfinite(intersect(p, a, u, t_max=length)[0][0]) for p in prims)


def ground_truth(scene: CellScene, cameras) -> GroundTruth:
    """Ground truth of ``scene.obstacle`` for each camera (raises ValueError if there is none)."""
    box = scene.obstacle
    if box is None:
        raise ValueError("the scene has no obstacle")
    cameras = list(cameras)
    corners = box.corners()
    normals = _FACE_NORMALS_LOCAL @ box.world_from_box[:3, :3].T
    pixels = np.stack([cam.project(corners) for cam in cameras])
    visible = np.zeros((len(cameras), 8), dtype=bool)
    others = [s.box for s in list(scene.clutter) + list(scene.occluders)]
    extra = [p for ob in list(scene.obstacles) + list(scene.outside) for p in ob.parts]
    for v, cam in enumerate(cameras):
        c = cam.center_world
        front_faces = [face for face, n in zip(_FACES, normals) if np.dot(n, c - corners[list(face)].mean(axis=0)) > 0]
        on_front = np.zeros(8, dtype=bool)
        for face in front_faces:
            on_front[list(face)] = True
        inside = cam.in_image(pixels[v])
        for k in range(8):
            if not (on_front[k] and inside[k]):
                continue
            end = corners[k] + 1.0 * (c - corners[k]) / np.linalg.norm(c - corners[k])  # 1 mm off the corner
            if any(_segment_hits_box(c, end, other) for other in others):
                continue
            if any(_segment_segment_distance(c, end, cap.p0_mm, cap.p1_mm) < cap.radius_mm for cap in scene.arm):
                continue
            if extra and _segment_hits_any(c, end, extra):
                continue
            visible[v, k] = True
    return GroundTruth(box, corners, pixels, visible)


# -- ground truth of the newer scene content (shapes, obstacles, per-pixel masks) ----------------
@dataclass(frozen=True)
class ObstacleTruth:
    """One true obstacle.

    Attributes
    ----------
    kind : str  ("box", "cylinder", "l_shape", "table", "person", ...)
    footprint_xy : ndarray (K, 2)  convex hull of its projection onto the floor, counter-clockwise, mm
    z_min_mm, z_max_mm : float  lowest and highest point (height = z_max_mm for things on the floor)
    volume_mm3 : float  sum of its parts' volumes (overlaps counted twice: an upper bound)
    parts : tuple of primitives
    """

    kind: str
    footprint_xy: np.ndarray
    z_min_mm: float
    z_max_mm: float
    volume_mm3: float
    parts: tuple

    @property
    def height_mm(self) -> float:
        return self.z_max_mm

    def contains(self, points_world) -> np.ndarray:
        from .shapes import contains

        pts = np.atleast_2d(np.asarray(points_world, dtype=float))
        out = np.zeros(len(pts), bool)
        for p in self.parts:
            out |= contains(p, pts)
        return out


def true_obstacles(scene: CellScene, include_clutter: bool = True) -> list[ObstacleTruth]:
    """The true obstacles of a scene: ``scene.obstacle`` (a box), every ``scene.obstacles`` entry
    and (by default) clutter and occluders, each as an :class:`ObstacleTruth`. Things in
    ``scene.outside`` and the arm are not obstacles."""
    from .shapes import Obstacle, volume_mm3

    things = []
    if scene.obstacle is not None:
        things.append(Obstacle((scene.obstacle,), kind="box"))
    things += list(scene.obstacles)
    if include_clutter:
        things += [Obstacle((s.box,), kind="clutter") for s in scene.clutter]
        things += [Obstacle((s.box,), kind="occluder") for s in scene.occluders]
    out = []
    for ob in things:
        z0, z1 = ob.z_range_mm()
        out.append(
            ObstacleTruth(ob.kind, ob.footprint_xy(), z0, z1, float(sum(volume_mm3(p) for p in ob.parts)), ob.parts)
        )
    return out


def scene_primitives(scene: CellScene, include_clutter: bool = True, include_outside: bool = False) -> list:
    """Every solid primitive of the scene's obstacles (see :func:`true_obstacles`), optionally
    with the ``outside`` things; never the arm."""
    prims = [p for t in true_obstacles(scene, include_clutter) for p in t.parts]
    if include_outside:
        prims += [p for ob in scene.outside for p in ob.parts]
    return prims


def occupancy_truth(
    scene: CellScene, origin_mm, shape, voxel_mm: float, include_clutter: bool = True, include_outside: bool = False
) -> np.ndarray:
    """Exact occupancy: which voxel centres lie inside a true obstacle.

    Parameters
    ----------
    scene : CellScene
    origin_mm : (3,)  the grid's minimum corner, mm (world frame)
    shape : (nx, ny, nz)
    voxel_mm : float  edge length; voxel (i, j, k) has its centre at
        ``origin_mm + (i + 0.5, j + 0.5, k + 0.5) * voxel_mm`` (INTERFACES.md convention)
    include_clutter : also clutter and occluders (real solids in the cell)
    include_outside : also ``scene.outside`` things (by default they are beyond the volume)

    Returns
    -------
    ndarray of bool, shape (nx, ny, nz)
    """
    from .shapes import aabb, contains

    origin = np.asarray(origin_mm, dtype=float).reshape(3)
    nx, ny, nz = (int(v) for v in shape)
    if not voxel_mm > 0 or min(nx, ny, nz) <= 0:
        raise ValueError(f"occupancy_truth needs voxel_mm > 0 and a positive shape, got {voxel_mm}, {shape}")
    grid = np.zeros((nx, ny, nz), bool)
    for prim in scene_primitives(scene, include_clutter, include_outside):
        lo, hi = aabb(prim)
        # index range of voxel centres inside the bounds: c = o + (i + .5) v in [lo, hi]
        i0 = np.maximum(np.ceil((lo - origin) / voxel_mm - 0.5), 0).astype(int)
        i1 = np.minimum(np.floor((hi - origin) / voxel_mm - 0.5), np.array([nx, ny, nz]) - 1).astype(int)
        if np.any(i1 < i0):
            continue
        axes = [origin[a] + (np.arange(i0[a], i1[a] + 1) + 0.5) * voxel_mm for a in range(3)]
        X, Y, Z = np.meshgrid(*axes, indexing="ij")
        inside = contains(prim, np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])).reshape(X.shape)
        grid[i0[0] : i1[0] + 1, i0[1] : i1[1] + 1, i0[2] : i1[2] + 1] |= inside
    return grid


def view_truth(scene: CellScene, renderer, index: int):
    """Exact per-pixel truth of view ``index`` (what each pixel centre sees, cast shadows):
    :meth:`Renderer.view_truth`, a :class:`~assys.sim.renderer.ViewTruth`."""
    return renderer.view_truth(scene, index)
