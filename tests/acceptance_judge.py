"""The acceptance suites' judge: exact, independent geometry of the true solids.

Nothing here comes from the product (perception, occupancy) and nothing is taken from the
simulator's own containment or occupancy helpers: the judge reads only the *parameters* of the
true solids (a box's centre, size and yaw; a cylinder's axis and radius; a prism's footprint
polygon and heights; a capsule's segment and radius) and decides, with its own formulas:

* whether a voxel centre lies inside a true solid (:func:`inside`), so the simulator's
  ``occupancy_truth`` can be cross-checked and the over-estimate measured;
* whether a reported :class:`assys.Box` (z-rotated) contains a true obstacle's footprint and
  height to within a tolerance (:func:`containment_excess_mm`): for a convex solid and a box,
  containment is exact through support functions, i.e. the solid's extreme extent along each of
  the box's own axes (for a box or prism that is the largest extent of its footprint corners /
  hull vertices; for a cylinder the centre +- radius; for a capsule the end points +- radius).

World frame = robot base frame, mm; solids stand in it as the simulator places them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "TrueSolid",
    "box_solid",
    "cylinder_solid",
    "prism_solid",
    "capsule_solid",
    "inside",
    "volume_mm3",
    "bounds",
    "containment_excess_mm",
    "box_contains",
    "top_corner_errors_mm",
]


def _rot2(yaw_deg: float) -> np.ndarray:
    a = np.radians(yaw_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class TrueSolid:
    """One convex true solid, as plain parameters.

    kind "box":      center (3,), size (3,), yaw_deg (about world z)
    kind "cylinder": center (3,) = axis midpoint, radius, height (vertical axis)
    kind "prism":    polygon (K, 2) convex footprint, z0, z1 (vertical extrusion)
    kind "capsule":  p0 (3,), p1 (3,), radius
    """

    kind: str
    center: np.ndarray | None = None
    size: np.ndarray | None = None
    yaw_deg: float = 0.0
    radius: float = 0.0
    height: float = 0.0
    polygon: np.ndarray | None = None
    z0: float = 0.0
    z1: float = 0.0
    p0: np.ndarray | None = None
    p1: np.ndarray | None = None

    def footprint_vertices(self) -> np.ndarray:
        """Vertices (K, 2) of the footprint's convex hull (a cylinder or capsule: none, see support)."""
        if self.kind == "box":
            hx, hy = self.size[:2] / 2.0
            local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
            return local @ _rot2(self.yaw_deg).T + self.center[:2]
        if self.kind == "prism":
            return np.asarray(self.polygon, float)
        raise ValueError(f"a {self.kind} has no footprint polygon")


def box_solid(center, size, yaw_deg: float = 0.0) -> TrueSolid:
    return TrueSolid(
        "box",
        center=np.asarray(center, float).reshape(3),
        size=np.asarray(size, float).reshape(3),
        yaw_deg=float(yaw_deg),
    )


def cylinder_solid(center, radius: float, height: float) -> TrueSolid:
    return TrueSolid(
        "cylinder", center=np.asarray(center, float).reshape(3), radius=float(radius), height=float(height)
    )


def prism_solid(polygon, z0: float, z1: float) -> TrueSolid:
    poly = np.asarray(polygon, float).reshape(-1, 2)
    # Counter-clockwise, so that the half-plane test below has one sign.
    area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    if area2 < 0:
        poly = poly[::-1]
    return TrueSolid("prism", polygon=poly, z0=float(z0), z1=float(z1))


def capsule_solid(p0, p1, radius: float) -> TrueSolid:
    return TrueSolid(
        "capsule", p0=np.asarray(p0, float).reshape(3), p1=np.asarray(p1, float).reshape(3), radius=float(radius)
    )


def inside(solid: TrueSolid, points) -> np.ndarray:
    """Whether each point (N, 3) lies inside the solid (closed), bool (N,)."""
    p = np.atleast_2d(np.asarray(points, float))
    if solid.kind == "box":
        local_xy = (p[:, :2] - solid.center[:2]) @ _rot2(solid.yaw_deg)
        half = solid.size / 2.0
        return (np.all(np.abs(local_xy) <= half[:2], axis=1)) & (np.abs(p[:, 2] - solid.center[2]) <= half[2])
    if solid.kind == "cylinder":
        r2 = np.sum((p[:, :2] - solid.center[:2]) ** 2, axis=1)
        return (r2 <= solid.radius**2) & (np.abs(p[:, 2] - solid.center[2]) <= solid.height / 2.0)
    if solid.kind == "prism":
        poly = solid.polygon
        ok = (p[:, 2] >= solid.z0) & (p[:, 2] <= solid.z1)
        for a, b in zip(poly, np.roll(poly, -1, axis=0)):
            edge = b - a
            ok &= edge[0] * (p[:, 1] - a[1]) - edge[1] * (p[:, 0] - a[0]) >= 0.0
        return ok
    if solid.kind == "capsule":
        d = solid.p1 - solid.p0
        t = np.clip(((p - solid.p0) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
        return np.sum((p - (solid.p0 + t[:, None] * d)) ** 2, axis=1) <= solid.radius**2
    raise ValueError(f"unknown solid kind {solid.kind!r}")


def volume_mm3(solid: TrueSolid) -> float:
    if solid.kind == "box":
        return float(np.prod(solid.size))
    if solid.kind == "cylinder":
        return float(np.pi * solid.radius**2 * solid.height)
    if solid.kind == "prism":
        x, y = solid.polygon[:, 0], solid.polygon[:, 1]
        return float(0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) * (solid.z1 - solid.z0))
    if solid.kind == "capsule":
        r = solid.radius
        return float(np.pi * r * r * np.linalg.norm(solid.p1 - solid.p0) + 4.0 / 3.0 * np.pi * r**3)
    raise ValueError(f"unknown solid kind {solid.kind!r}")


def _support_xy(solid: TrueSolid, u: np.ndarray, z_clip=None) -> float:
    """max over the solid (cut to the slab ``z_clip = (lo, hi)`` if given) of p_xy . u for a
    horizontal unit direction u (2,). -inf when the cut leaves nothing."""
    if z_clip is not None:
        z0, z1 = z_range(solid)
        if z1 < z_clip[0] or z0 > z_clip[1]:
            return -np.inf
        if solid.kind == "capsule" and (z0 < z_clip[0] or z1 > z_clip[1]):
            # Cut capsule: the union over the axis of spheres, each cut by the slab. A sphere at
            # height h reaches sqrt(r^2 - d^2) sideways where d = its distance outside the slab.
            t = np.linspace(0.0, 1.0, 2001)[:, None]
            centres = solid.p0 + t * (solid.p1 - solid.p0)
            h = centres[:, 2]
            d = np.maximum(np.maximum(z_clip[0] - h, h - z_clip[1]), 0.0)
            reach = np.sqrt(np.maximum(solid.radius**2 - d**2, 0.0))
            ok = d <= solid.radius
            return float(np.max((centres[ok, :2] @ u) + reach[ok]))
    if solid.kind in ("box", "prism"):
        return float(np.max(solid.footprint_vertices() @ u))
    if solid.kind == "cylinder":
        return float(solid.center[:2] @ u + solid.radius)
    if solid.kind == "capsule":
        return float(max(solid.p0[:2] @ u, solid.p1[:2] @ u) + solid.radius)
    raise ValueError(f"unknown solid kind {solid.kind!r}")


def z_range(solid: TrueSolid) -> tuple[float, float]:
    if solid.kind == "box":
        return float(solid.center[2] - solid.size[2] / 2.0), float(solid.center[2] + solid.size[2] / 2.0)
    if solid.kind == "cylinder":
        return float(solid.center[2] - solid.height / 2.0), float(solid.center[2] + solid.height / 2.0)
    if solid.kind == "prism":
        return solid.z0, solid.z1
    if solid.kind == "capsule":
        return (
            float(min(solid.p0[2], solid.p1[2]) - solid.radius),
            float(max(solid.p0[2], solid.p1[2]) + solid.radius),
        )
    raise ValueError(f"unknown solid kind {solid.kind!r}")


def bounds(solids) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (lo (3,), hi (3,)) of a group of solids, mm."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for s in solids:
        for k, u in enumerate(np.eye(2)):
            hi[k] = max(hi[k], _support_xy(s, u))
            lo[k] = min(lo[k], -_support_xy(s, -u))
        z0, z1 = z_range(s)
        lo[2], hi[2] = min(lo[2], z0), max(hi[2], z1)
    return lo, hi


def containment_excess_mm(box, solids, z_clip=None) -> tuple[float, str]:
    """How far (mm) the group of solids sticks out of the z-rotated box at worst, and where.

    0 or negative = contained. ``box`` is anything with ``center_mm``, ``size_mm``, ``yaw_deg``
    (an :class:`assys.Box`). The footprint is checked along the box's own +-x and +-y axes
    (exact for convex solids: every footprint corner / hull vertex, a cylinder's rim, a
    capsule's end caps), the height against the box's top and bottom. ``z_clip = (lo, hi)``
    judges only the part of the solids inside that slab (the guarded volume's heights: a
    person's head above it is not in any cluster).
    """
    c = np.asarray(box.center_mm, float)
    half = np.asarray(box.size_mm, float) / 2.0
    axes = _rot2(box.yaw_deg).T  # rows: the box's x and y axes in the world
    worst, where = -np.inf, ""
    for solid in solids:
        z0, z1 = z_range(solid)
        if z_clip is not None:
            if z1 < z_clip[0] or z0 > z_clip[1]:
                continue
            z0, z1 = max(z0, z_clip[0]), min(z1, z_clip[1])
        for k, name in ((0, "x"), (1, "y")):
            for sign, side in ((1.0, "+"), (-1.0, "-")):
                u = sign * axes[k]
                excess = _support_xy(solid, u, z_clip) - (c[:2] @ u + half[k])
                if excess > worst:
                    worst, where = excess, f"{solid.kind} beyond the box's {side}{name} face"
        for excess, name in ((z1 - (c[2] + half[2]), "top"), ((c[2] - half[2]) - z0, "bottom")):
            if excess > worst:
                worst, where = excess, f"{solid.kind} beyond the box's {name}"
    return float(worst), where


def box_contains(box, solids, tol_mm: float = 10.0, z_clip=None) -> bool:
    """Whether the box contains every solid of the group (cut to ``z_clip``) to within ``tol_mm``."""
    return containment_excess_mm(box, solids, z_clip)[0] <= tol_mm


def top_corner_errors_mm(fitted, truth_center, truth_size, truth_yaw_deg) -> np.ndarray:
    """Distance (4,) from each true top corner to the nearest top corner of the fitted box, mm."""
    true_xy = box_solid(truth_center, truth_size, truth_yaw_deg).footprint_vertices()
    true_top = np.column_stack([true_xy, np.full(4, truth_center[2] + truth_size[2] / 2.0)])
    fit_xy = box_solid(fitted.center_mm, fitted.size_mm, fitted.yaw_deg).footprint_vertices()
    fit_top = np.column_stack([fit_xy, np.full(4, fitted.center_mm[2] + fitted.size_mm[2] / 2.0)])
    return np.linalg.norm(true_top[:, None] - fit_top[None], axis=2).min(axis=1)
