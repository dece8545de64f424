"""Solid primitives of the simulated cell and obstacles built from them, with exact geometry.

Every primitive knows four things, all in the world frame (mm) and all exact: whether points
lie inside it (:func:`contains`, the ground truth of occupancy), where a ray first meets it
(:func:`intersect`, the renderer's ray caster), its axis-aligned bounds (:func:`aabb`) and a
point set whose convex hull is the solid (:func:`hull_points`, for shadow outlines; exact for
boxes and prisms, circumscribed 96-gon / 96-point sphere samples for round solids).

Primitives: :class:`~assys.Box` (z-rotated box), :class:`Cylinder` (vertical), :class:`Prism`
(convex polygon extruded vertically) and :class:`Capsule` (segment swept by a sphere; a
sphere when both ends coincide). An :class:`Obstacle` groups primitives with materials:
an L-shape is two boxes, a table a top on four legs, a person a set of capsules.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np

from ..box import Box
from ..transforms import rot_z

__all__ = [
    "Capsule",
    "Cylinder",
    "Prism",
    "Primitive",
    "Obstacle",
    "contains",
    "intersect",
    "aabb",
    "hull_points",
    "footprint_points",
    "volume_mm3",
    "box_obstacle",
    "cylinder_obstacle",
    "prism_obstacle",
    "l_shape",
    "table",
    "person",
    "shelf",
]


@dataclass(frozen=True)
class Capsule:
    """A segment ``p0_mm -> p1_mm`` swept by a sphere of ``radius_mm`` (a robot link, a limb).
    ``p0_mm == p1_mm`` is a sphere."""

    p0_mm: np.ndarray
    p1_mm: np.ndarray
    radius_mm: float

    def __post_init__(self):
        object.__setattr__(self, "p0_mm", np.asarray(self.p0_mm, dtype=float).reshape(3))
        object.__setattr__(self, "p1_mm", np.asarray(self.p1_mm, dtype=float).reshape(3))
        if not self.radius_mm > 0:
            raise ValueError(f"capsule radius must be > 0 mm, got {self.radius_mm}")


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder: axis through ``center_xy_mm``, from ``z0_mm`` up to ``z1_mm``."""

    center_xy_mm: np.ndarray
    radius_mm: float
    z0_mm: float
    z1_mm: float

    def __post_init__(self):
        c = np.asarray(self.center_xy_mm, dtype=float).reshape(-1)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"Cylinder centre must be 2 finite values (x, y) mm, got {self.center_xy_mm!r}")
        if not self.radius_mm > 0 or not self.z1_mm > self.z0_mm:
            raise ValueError(
                f"Cylinder needs radius > 0 and z1 > z0, got r={self.radius_mm}, z0={self.z0_mm}, z1={self.z1_mm}"
            )
        object.__setattr__(self, "center_xy_mm", c)

    @classmethod
    def on_floor(cls, x_mm: float, y_mm: float, diameter_mm: float, height_mm: float) -> "Cylinder":
        return cls(np.array([x_mm, y_mm]), diameter_mm / 2.0, 0.0, float(height_mm))


@dataclass(frozen=True)
class Prism:
    """A convex polygon (K, 2) in the xy plane, mm, extruded from ``z0_mm`` to ``z1_mm``.
    The polygon is stored counter-clockwise (seen from above) whatever order it came in."""

    polygon_xy_mm: np.ndarray
    z0_mm: float
    z1_mm: float

    def __post_init__(self):
        p = np.asarray(self.polygon_xy_mm, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3 or not np.all(np.isfinite(p)):
            raise ValueError(f"Prism polygon must be (K >= 3, 2) finite xy values, got shape {p.shape}")
        if not self.z1_mm > self.z0_mm:
            raise ValueError(f"Prism needs z1 > z0, got z0={self.z0_mm}, z1={self.z1_mm}")
        area2 = np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
        if area2 < 0:
            p = p[::-1].copy()
        e = np.roll(p, -1, axis=0) - p
        cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
        if abs(area2) < 1e-6 or np.any(cross < -1e-9 * np.abs(area2)):
            raise ValueError("Prism polygon must be convex with non-zero area")
        object.__setattr__(self, "polygon_xy_mm", p)


Primitive = Union[Box, Cylinder, Prism, Capsule]


# -- convex polyhedra (Box, Prism) as half-spaces n . x <= d ------------------------------------
def _planes(prim) -> tuple[np.ndarray, np.ndarray]:
    """Outward normals (P, 3) and offsets (P,) of a box or prism; faces in a fixed order.

    Box faces follow the renderer's order: -z, +z, -y, +x, +y, -x (box frame)."""
    if isinstance(prim, Box):
        R = rot_z(prim.yaw_deg)
        local = np.array([[0, 0, -1], [0, 0, 1], [0, -1, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0]], float)
        half = (
            np.array(
                [prim.size_mm[2], prim.size_mm[2], prim.size_mm[1], prim.size_mm[0], prim.size_mm[1], prim.size_mm[0]]
            )
            / 2.0
        )
        n = local @ R.T
        return n, n @ prim.center_mm + half
    p = prim.polygon_xy_mm
    e = np.roll(p, -1, axis=0) - p
    side = np.column_stack([e[:, 1], -e[:, 0], np.zeros(len(p))])  # outward for counter-clockwise
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    n = np.vstack([[0, 0, -1.0], [0, 0, 1.0], side])
    d = np.concatenate([[-prim.z0_mm, prim.z1_mm], np.einsum("ij,ij->i", side[:, :2], p)])
    return n, d


def _segment_param(points: np.ndarray, cap: Capsule) -> np.ndarray:
    ba = cap.p1_mm - cap.p0_mm
    den = float(ba @ ba)
    if den < 1e-12:
        return np.zeros(len(points))
    return np.clip((points - cap.p0_mm) @ ba / den, 0.0, 1.0)


def contains(prim: Primitive, points_world, margin_mm: float = 0.0) -> np.ndarray:
    """Whether each point (N, 3) lies inside the primitive (closed set), grown by ``margin_mm``.

    For boxes and prisms the growth moves every face out by ``margin_mm``."""
    pts = np.atleast_2d(np.asarray(points_world, dtype=float))
    if isinstance(prim, (Box, Prism)):
        n, d = _planes(prim)
        return np.all(pts @ n.T <= d + margin_mm, axis=1)
    if isinstance(prim, Cylinder):
        r2 = np.sum((pts[:, :2] - prim.center_xy_mm) ** 2, axis=1)
        return (
            (r2 <= (prim.radius_mm + margin_mm) ** 2)
            & (pts[:, 2] >= prim.z0_mm - margin_mm)
            & (pts[:, 2] <= prim.z1_mm + margin_mm)
        )
    if isinstance(prim, Capsule):
        s = _segment_param(pts, prim)
        q = prim.p0_mm + s[:, None] * (prim.p1_mm - prim.p0_mm)
        return np.sum((pts - q) ** 2, axis=1) <= (prim.radius_mm + margin_mm) ** 2
    raise TypeError(f"not a primitive: {type(prim).__name__}")


def aabb(prim: Primitive) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds ``(lo (3,), hi (3,))``, mm."""
    if isinstance(prim, Box):
        c = prim.corners()
        return c.min(axis=0), c.max(axis=0)
    if isinstance(prim, Prism):
        p = prim.polygon_xy_mm
        return (np.array([*p.min(axis=0), prim.z0_mm]), np.array([*p.max(axis=0), prim.z1_mm]))
    if isinstance(prim, Cylinder):
        c, r = prim.center_xy_mm, prim.radius_mm
        return np.array([c[0] - r, c[1] - r, prim.z0_mm]), np.array([c[0] + r, c[1] + r, prim.z1_mm])
    if isinstance(prim, Capsule):
        lo = np.minimum(prim.p0_mm, prim.p1_mm) - prim.radius_mm
        hi = np.maximum(prim.p0_mm, prim.p1_mm) + prim.radius_mm
        return lo, hi
    raise TypeError(f"not a primitive: {type(prim).__name__}")


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5**0.5) * i
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


_CIRCLE = np.exp(1j * np.linspace(0.0, 2.0 * np.pi, 96, endpoint=False))
_SPHERE = _fibonacci_sphere(96)


def hull_points(prim: Primitive) -> np.ndarray:
    """Points (M, 3) whose convex hull is the primitive: exact vertices of boxes and prisms,
    circumscribed samples of round solids (so a shadow outline is never too small)."""
    if isinstance(prim, Box):
        return prim.corners()
    if isinstance(prim, Prism):
        p = prim.polygon_xy_mm
        return np.vstack(
            [np.column_stack([p, np.full(len(p), prim.z0_mm)]), np.column_stack([p, np.full(len(p), prim.z1_mm)])]
        )
    if isinstance(prim, Cylinder):
        r = prim.radius_mm / np.cos(np.pi / len(_CIRCLE))
        xy = np.column_stack([_CIRCLE.real, _CIRCLE.imag]) * r + prim.center_xy_mm
        return np.vstack(
            [np.column_stack([xy, np.full(len(xy), prim.z0_mm)]), np.column_stack([xy, np.full(len(xy), prim.z1_mm)])]
        )
    if isinstance(prim, Capsule):
        s = _SPHERE * (prim.radius_mm * 1.04)  # 96 points: the hull's faces cut < 4 % of the radius
        return np.vstack([prim.p0_mm + s, prim.p1_mm + s])
    raise TypeError(f"not a primitive: {type(prim).__name__}")


def footprint_points(prim: Primitive) -> np.ndarray:
    """xy points (M, 2) whose convex hull is the primitive's footprint (its projection onto the
    floor); round outlines sampled at 256 points on the true circle (inside it by < 0.01 %)."""
    circle = np.exp(1j * np.linspace(0.0, 2.0 * np.pi, 256, endpoint=False))
    unit = np.column_stack([circle.real, circle.imag])
    if isinstance(prim, Box):
        return prim.corners()[:4, :2]
    if isinstance(prim, Prism):
        return prim.polygon_xy_mm.copy()
    if isinstance(prim, Cylinder):
        return unit * prim.radius_mm + prim.center_xy_mm
    if isinstance(prim, Capsule):
        return np.vstack([unit * prim.radius_mm + prim.p0_mm[:2], unit * prim.radius_mm + prim.p1_mm[:2]])
    raise TypeError(f"not a primitive: {type(prim).__name__}")


def volume_mm3(prim: Primitive) -> float:
    """Exact volume, mm^3."""
    if isinstance(prim, Box):
        return float(np.prod(prim.size_mm))
    if isinstance(prim, Prism):
        p = prim.polygon_xy_mm
        area = 0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
        return float(area * (prim.z1_mm - prim.z0_mm))
    if isinstance(prim, Cylinder):
        return float(np.pi * prim.radius_mm**2 * (prim.z1_mm - prim.z0_mm))
    if isinstance(prim, Capsule):
        r = prim.radius_mm
        return float(np.pi * r * r * np.linalg.norm(prim.p1_mm - prim.p0_mm) + 4.0 / 3.0 * np.pi * r**3)
    raise TypeError(f"not a primitive: {type(prim).__name__}")


def intersect(prim: Primitive, origin: np.ndarray, dirs: np.ndarray, t_max=None):
    """First intersection of rays ``origin + t * dirs`` (t > 0) with the primitive.

    Parameters
    ----------
    origin : ndarray (3,) or (N, 3), mm
    dirs : ndarray (N, 3), unit vectors
    t_max : float or ndarray (N,), optional
        Hits beyond this are reported as misses (shadow rays use 1 = the light).

    Returns
    -------
    t : ndarray (N,)  distance along the ray, ``inf`` where the ray misses
    face : ndarray (N,) int8  face index (box: -z, +z, -y, +x, +y, -x; prism: -z, +z, then the
        sides; cylinder: 0 side, 1 top, 2 bottom; capsule: 0)
    """
    o = np.asarray(origin, dtype=float)
    v = np.asarray(dirs, dtype=float)
    n_rays = len(v)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if isinstance(prim, (Box, Prism)):
            n, d = _planes(prim)
            # (P, N) layout: reductions over the few planes run along the slow axis (fast in numpy)
            a = n @ v.T
            b = d[:, None] - (n @ o.T if o.ndim == 2 else (n @ o)[:, None])
            tt = b / a
            t_in_all = np.where(a < 0, tt, -np.inf)
            t_in = t_in_all.max(axis=0)
            face = t_in_all.argmax(axis=0).astype(np.int8)
            t_out = np.where(a > 0, tt, np.inf).min(axis=0)
            miss = np.any((a == 0) & (b < 0), axis=0) | (t_in > t_out) | (t_in <= 0)
            t = np.where(miss, np.inf, t_in)
        elif isinstance(prim, Cylinder):
            oc = o[..., :2] - prim.center_xy_mm
            vx, vy = v[:, 0], v[:, 1]
            ox, oy = (oc[:, 0], oc[:, 1]) if o.ndim == 2 else (oc[0], oc[1])
            qa = vx * vx + vy * vy
            qb = ox * vx + oy * vy
            qc = ox * ox + oy * oy - prim.radius_mm**2
            disc = qb * qb - qa * qc
            sq = np.sqrt(np.maximum(disc, 0.0))
            vertical = qa < 1e-18
            ts_in = np.where(vertical, np.where(qc <= 0, -np.inf, np.inf), (-qb - sq) / qa)
            ts_out = np.where(vertical, np.where(qc <= 0, np.inf, -np.inf), (-qb + sq) / qa)
            ts_in = np.where(disc < 0, np.inf, ts_in)
            oz = o[:, 2] if o.ndim == 2 else o[2]
            tz0 = (prim.z0_mm - oz) / v[:, 2]
            tz1 = (prim.z1_mm - oz) / v[:, 2]
            tz_in = np.where(v[:, 2] < 0, tz1, tz0)
            tz_out = np.where(v[:, 2] < 0, tz0, tz1)
            flat = v[:, 2] == 0
            inside_z = (oz >= prim.z0_mm) & (oz <= prim.z1_mm)
            tz_in = np.where(flat, np.where(inside_z, -np.inf, np.inf), tz_in)
            tz_out = np.where(flat, np.where(inside_z, np.inf, -np.inf), tz_out)
            t_in = np.maximum(ts_in, tz_in)
            t_out = np.minimum(ts_out, tz_out)
            miss = (t_in > t_out) | (t_in <= 0) | ~np.isfinite(t_in)
            t = np.where(miss, np.inf, t_in)
            face = np.where(tz_in > ts_in, np.where(v[:, 2] < 0, 1, 2), 0).astype(np.int8)
        elif isinstance(prim, Capsule):
            t = _capsule_intersect(prim, o, v)
            face = np.zeros(n_rays, np.int8)
        else:
            raise TypeError(f"not a primitive: {type(prim).__name__}")
    if t_max is not None:
        t = np.where(t > t_max, np.inf, t)
    return t, face


def _sphere_hit(center, r, o, v):
    oc = o - center
    b = np.einsum("ij,ij->i", oc, v) if oc.ndim == 2 else v @ oc
    c = (np.einsum("ij,ij->i", oc, oc) if oc.ndim == 2 else oc @ oc) - r * r
    h = b * b - c
    t = -b - np.sqrt(np.maximum(h, 0.0))
    return np.where((h >= 0) & (t > 0), t, np.inf)


def _capsule_intersect(cap: Capsule, o, v):
    """Ray-capsule intersection (after I. Quilez, "capsule intersection", iquilezles.org)."""
    pa, pb, r = cap.p0_mm, cap.p1_mm, cap.radius_mm
    ba = pb - pa
    baba = float(ba @ ba)
    if baba < 1e-12:
        return _sphere_hit(pa, r, o, v)
    oa = o - pa
    bard = v @ ba
    baoa = oa @ ba if oa.ndim == 2 else np.full(len(v), float(oa @ ba))
    rdoa = np.einsum("ij,ij->i", v, oa) if oa.ndim == 2 else v @ oa
    oaoa = np.einsum("ij,ij->i", oa, oa) if oa.ndim == 2 else np.full(len(v), float(oa @ oa))
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r * r * baba
    h = b * b - a * c
    ok = h >= 0
    parallel = np.abs(a) < 1e-9 * baba
    t_body = np.where(parallel, np.nan, (-b - np.sqrt(np.maximum(h, 0.0))) / np.where(parallel, 1.0, a))
    y = np.where(parallel, baoa, baoa + t_body * bard)
    body = ok & ~parallel & (y > 0) & (y < baba) & (t_body > 0)
    t_a = _sphere_hit(pa, r, o, v)
    t_b = _sphere_hit(pb, r, o, v)
    t_cap = np.where(y <= 0, t_a, t_b)
    return np.where(body, t_body, np.where(ok, t_cap, np.inf))


def surface_normals(prim: Primitive, points: np.ndarray, face: np.ndarray) -> np.ndarray:
    """Outward unit normals (N, 3) at surface points (N, 3) on the given faces."""
    pts = np.atleast_2d(points)
    if isinstance(prim, (Box, Prism)):
        n, _ = _planes(prim)
        return n[face.astype(int)]
    if isinstance(prim, Cylinder):
        radial = np.column_stack([pts[:, :2] - prim.center_xy_mm, np.zeros(len(pts))])
        radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-9)
        caps = np.where(face[:, None] == 1, [[0, 0, 1.0]], [[0, 0, -1.0]])
        return np.where(face[:, None] == 0, radial, caps)
    if isinstance(prim, Capsule):
        s = _segment_param(pts, prim)
        q = prim.p0_mm + s[:, None] * (prim.p1_mm - prim.p0_mm)
        n = pts - q
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
    raise TypeError(f"not a primitive: {type(prim).__name__}")


def surface_uv(prim: Primitive, points: np.ndarray, face: np.ndarray) -> np.ndarray:
    """Surface coordinates (N, 2), mm, for textures: for a box the face's own axes in the box
    frame (top and bottom: (x, y); the +-x faces: (y, z); the +-y faces: (x, z)); for round
    solids (arc length, z)."""
    pts = np.atleast_2d(points)
    if isinstance(prim, Box):
        local = prim.to_box_frame(pts)
        f = face.astype(int)
        u = np.where((f == 3) | (f == 5), local[:, 1], local[:, 0])
        v = np.where(f <= 1, local[:, 1], local[:, 2])
        return np.column_stack([u, v])
    if isinstance(prim, Prism):
        return np.column_stack([pts[:, 0] + pts[:, 1] * 0.3, np.where(face <= 1, pts[:, 1], pts[:, 2])])
    if isinstance(prim, Cylinder):
        d = pts[:, :2] - prim.center_xy_mm
        return np.column_stack([np.arctan2(d[:, 1], d[:, 0]) * prim.radius_mm, np.where(face == 0, pts[:, 2], d[:, 1])])
    if isinstance(prim, Capsule):
        d = pts - prim.p0_mm
        return np.column_stack([np.arctan2(d[:, 1], d[:, 0]) * prim.radius_mm, pts[:, 2]])
    raise TypeError(f"not a primitive: {type(prim).__name__}")


# -- obstacles: groups of primitives with materials ---------------------------------------------
@dataclass(frozen=True, eq=False)
class Obstacle:
    """A physical object: primitives (their union is the object) with a material each.

    Attributes
    ----------
    parts : tuple of Box / Cylinder / Prism / Capsule
    materials : tuple of Material, one per part (or one, shared by all parts)
    kind : str  ("box", "cylinder", "prism", "l_shape", "table", "person", "shelf", ...)
    """

    parts: tuple
    materials: tuple = ()
    kind: str = "group"

    def __post_init__(self):
        from .materials import Material

        parts = tuple(self.parts)
        if not parts:
            raise ValueError("an Obstacle needs at least one primitive")
        for p in parts:
            if not isinstance(p, (Box, Cylinder, Prism, Capsule)):
                raise ValueError(f"Obstacle parts must be Box, Cylinder, Prism or Capsule, got {type(p).__name__}")
        mats = self.materials
        if isinstance(mats, Material):
            mats = (mats,)
        mats = tuple(mats) if mats else (Material(),)
        if len(mats) == 1:
            mats = mats * len(parts)
        if len(mats) != len(parts):
            raise ValueError(f"Obstacle needs one material or one per part ({len(parts)}), got {len(mats)}")
        object.__setattr__(self, "parts", parts)
        object.__setattr__(self, "materials", mats)

    def contains(self, points_world, margin_mm: float = 0.0) -> np.ndarray:
        """Whether each point (N, 3) lies inside any part."""
        pts = np.atleast_2d(np.asarray(points_world, dtype=float))
        out = np.zeros(len(pts), bool)
        for p in self.parts:
            out |= contains(p, pts, margin_mm)
        return out

    def footprint_xy(self) -> np.ndarray:
        """Convex hull (K, 2) of the object's projection onto the floor, counter-clockwise, mm."""
        import cv2

        pts = np.vstack([footprint_points(p) for p in self.parts]).astype(np.float64)
        hull = cv2.convexHull(pts.astype(np.float32), clockwise=False).reshape(-1, 2).astype(float)
        # cv2 works in float32: recover exact vertices by nearest original point
        idx = np.argmin(np.linalg.norm(pts[None] - hull[:, None], axis=2), axis=1)
        hull = pts[idx]
        area2 = np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1])
        return hull if area2 >= 0 else hull[::-1]

    def z_range_mm(self) -> tuple[float, float]:
        lo = min(aabb(p)[0][2] for p in self.parts)
        hi = max(aabb(p)[1][2] for p in self.parts)
        return float(lo), float(hi)

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        boxes = [aabb(p) for p in self.parts]
        return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def _mat(material):
    from .materials import Material

    return material if material is not None else Material()


def box_obstacle(box: Box, material=None) -> Obstacle:
    return Obstacle((box,), (_mat(material),), "box")


def cylinder_obstacle(x_mm: float, y_mm: float, diameter_mm: float, height_mm: float, material=None) -> Obstacle:
    """A vertical cylinder standing on the floor (a test piece)."""
    return Obstacle((Cylinder.on_floor(x_mm, y_mm, diameter_mm, height_mm),), (_mat(material),), "cylinder")


def prism_obstacle(polygon_xy_mm, height_mm: float, material=None) -> Obstacle:
    return Obstacle((Prism(polygon_xy_mm, 0.0, float(height_mm)),), (_mat(material),), "prism")


def _local_to_world(x, y, yaw_deg, local_xy):
    R = rot_z(yaw_deg)[:2, :2]
    return np.asarray(local_xy, float) @ R.T + [x, y]


def l_shape(
    x_mm: float,
    y_mm: float,
    yaw_deg: float,
    long_mm: float = 600.0,
    short_mm: float = 400.0,
    width_mm: float = 200.0,
    height_mm: float = 400.0,
    material=None,
) -> Obstacle:
    """Two boxes forming an L in the xy plane: a ``long x width`` bar and a ``width x short`` bar
    at its -x end, overlapping in the corner square; (x, y) is the long bar's centre."""
    a_c = _local_to_world(x_mm, y_mm, yaw_deg, [0.0, 0.0])
    b_local = [-(long_mm - width_mm) / 2.0, (short_mm - width_mm) / 2.0]
    b_c = _local_to_world(x_mm, y_mm, yaw_deg, b_local)
    a = Box.on_floor(a_c[0], a_c[1], (long_mm, width_mm, height_mm), yaw_deg)
    b = Box.on_floor(b_c[0], b_c[1], (width_mm, short_mm, height_mm), yaw_deg)
    return Obstacle((a, b), (_mat(material),), "l_shape")


def table(
    x_mm: float,
    y_mm: float,
    yaw_deg: float,
    top_mm=(1000.0, 600.0),
    height_mm: float = 750.0,
    top_thickness_mm: float = 40.0,
    leg_mm: float = 50.0,
    overhang_mm: float = 100.0,
    material=None,
    leg_material=None,
) -> Obstacle:
    """A table: a top of ``top_mm`` (x, y) on four square legs set in by ``overhang_mm``."""
    tx, ty = top_mm
    top_c = np.array([x_mm, y_mm, height_mm - top_thickness_mm / 2.0])
    top = Box(top_c, (tx, ty, top_thickness_mm), yaw_deg)
    legs = []
    leg_h = height_mm - top_thickness_mm
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = _local_to_world(
                x_mm,
                y_mm,
                yaw_deg,
                [sx * (tx / 2 - overhang_mm - leg_mm / 2), sy * (ty / 2 - overhang_mm - leg_mm / 2)],
            )
            legs.append(Box.on_floor(c[0], c[1], (leg_mm, leg_mm, leg_h), yaw_deg))
    m = _mat(material)
    lm = leg_material if leg_material is not None else m
    return Obstacle((top, *legs), (m, lm, lm, lm, lm), "table")


def person(
    x_mm: float,
    y_mm: float,
    yaw_deg: float = 0.0,
    height_mm: float = 1750.0,
    material=None,
    skin_material=None,
    arms_out: float = 0.0,
) -> Obstacle:
    """A standing person of capsules: two legs, a torso (two capsules side by side), two arms,
    a neck-less head (a sphere); facing the local +x direction. ``arms_out`` in [0, 1] lifts the
    arms sideways (0 = hanging)."""
    s = height_mm / 1750.0

    def w(lx, ly, z):
        xy = _local_to_world(x_mm, y_mm, yaw_deg, [lx * s, ly * s])
        return np.array([xy[0], xy[1], z * s])

    leg_r, arm_r = 65.0 * s, 42.0 * s
    parts = [
        Capsule(w(0, -95, leg_r / s), w(0, -95, 860), leg_r),
        Capsule(w(0, 95, leg_r / s), w(0, 95, 860), leg_r),
        Capsule(w(0, -70, 950), w(0, -70, 1380), 115.0 * s),
        Capsule(w(0, 70, 950), w(0, 70, 1380), 115.0 * s),
    ]
    hand_out = 230 + 420 * arms_out
    hand_z = 820 + 560 * arms_out
    parts += [Capsule(w(0, -sgn * 225, 1420), w(40, -sgn * hand_out, hand_z), arm_r) for sgn in (1, -1)]
    head = Capsule(w(10, 0, 1750 - 115), w(10, 0, 1750 - 115), 105.0 * s)
    parts.append(head)
    m = _mat(material)
    skin = skin_material if skin_material is not None else m
    return Obstacle(tuple(parts), (m,) * 6 + (skin,), "person")


def shelf(x_mm: float, y_mm: float, yaw_deg: float = 0.0, size_mm=(1200.0, 400.0, 1800.0), material=None) -> Obstacle:
    """A shelf unit: two side panels, a back panel and three boards (open front along local -y)."""
    sx, sy, sz = size_mm
    t = 25.0
    parts = []
    for side in (-1, 1):
        c = _local_to_world(x_mm, y_mm, yaw_deg, [side * (sx / 2 - t / 2), 0.0])
        parts.append(Box.on_floor(c[0], c[1], (t, sy, sz), yaw_deg))
    c = _local_to_world(x_mm, y_mm, yaw_deg, [0.0, sy / 2 - t / 2])
    parts.append(Box.on_floor(c[0], c[1], (sx - 2 * t, t, sz), yaw_deg))
    for z in (0.05 * sz, 0.5 * sz, sz - t):
        c = _local_to_world(x_mm, y_mm, yaw_deg, [0.0, -t / 2])
        parts.append(Box(np.array([c[0], c[1], z + t / 2]), (sx - 2 * t, sy - t, t), yaw_deg))
    return Obstacle(tuple(parts), (_mat(material),), "shelf")
