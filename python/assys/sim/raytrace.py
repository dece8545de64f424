"""Ray casting of a scene's solids: the compiled list of primitives, first hits with a depth
buffer, shadow rays and surface shading. Used by the renderer (pictures) and the ground truth
(per-pixel masks), so both see exactly the same geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..box import Box
from .materials import Material, albedo
from .shapes import Capsule, aabb, hull_points, intersect, surface_normals, surface_uv

__all__ = [
    "FLOOR",
    "OBSTACLE",
    "CLUTTER",
    "OCCLUDER",
    "OUTSIDE",
    "ARM",
    "CATEGORY_NAMES",
    "Item",
    "compile_scene",
    "shade",
]

# What a pixel sees (ViewTruth.category codes)
FLOOR, OBSTACLE, CLUTTER, OCCLUDER, OUTSIDE, ARM = 0, 1, 2, 3, 4, 5
CATEGORY_NAMES = ("floor", "obstacle", "clutter", "occluder", "outside", "arm")

_LEGACY_LIGHT_DIR = np.array([0.35, -0.25, 0.90]) / np.linalg.norm([0.35, -0.25, 0.90])
_LEGACY_AMBIENT = 0.45


@dataclass
class Item:
    """One primitive of the scene, ready for ray casting."""

    prim: object
    material: Material
    category: int
    object_index: int  # index into compile_scene's object list
    part_index: int
    lo: np.ndarray
    hi: np.ndarray
    centre: np.ndarray
    radius: float  # bounding sphere


def compile_scene(scene) -> tuple[list[Item], list[tuple[int, object]]]:
    """All solids of a scene as items, and the objects they belong to as ``(category, thing)``:
    the legacy obstacle box, ``obstacles``, clutter, occluders, ``outside`` objects, arm links."""
    from .materials import FOAM_BGR
    from .scene import ARM_BGR
    from .shapes import Obstacle

    items: list[Item] = []
    objects: list[tuple[int, object]] = []

    def add(thing, category):
        index = len(objects)
        objects.append((category, thing))
        if isinstance(thing, Obstacle):
            parts = list(zip(thing.parts, thing.materials))
        elif isinstance(thing, Box):
            mat = (
                scene.obstacle_material
                if category == OBSTACLE and scene.obstacle_material is not None
                else Material(color_bgr=tuple(scene.obstacle_color_bgr) if category == OBSTACLE else FOAM_BGR)
            )
            parts = [(thing, mat)]
        elif isinstance(thing, Capsule):
            parts = [(thing, Material(color_bgr=ARM_BGR))]
        else:  # scene.Solid
            parts = [(thing.box, Material(color_bgr=tuple(thing.color_bgr)))]
        for j, (prim, mat) in enumerate(parts):
            lo, hi = aabb(prim)
            items.append(
                Item(prim, mat, category, index, j, lo, hi, 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo)))
            )

    if scene.obstacle is not None:
        add(scene.obstacle, OBSTACLE)
    for ob in scene.obstacles:
        add(ob, OBSTACLE)
    for s in scene.clutter:
        add(s, CLUTTER)
    for s in scene.occluders:
        add(s, OCCLUDER)
    for ob in scene.outside:
        add(ob, OUTSIDE)
    for cap in scene.arm:
        add(cap, ARM)
    return items, objects


def first_hits(items: list[Item], origin: np.ndarray, dirs: np.ndarray, candidates=None):
    """Nearest hit of rays (N, 3) from ``origin`` (3,) over ``items``.

    ``candidates`` optionally gives, per item, an index array (or None = all rays) of the rays
    that may hit it. Returns ``t`` (N,) (inf = miss), ``item`` (N,) int32 (-1 = miss), ``face``
    (N,) int8."""
    n = len(dirs)
    t_best = np.full(n, np.inf)
    i_best = np.full(n, -1, np.int32)
    f_best = np.zeros(n, np.int8)
    for k, it in enumerate(items):
        sel = None if candidates is None else candidates[k]
        if sel is not None and len(sel) == 0:
            continue
        d = dirs if sel is None else dirs[sel]
        t, f = intersect(it.prim, origin, d)
        if sel is None:
            closer = t < t_best
            t_best[closer], i_best[closer], f_best[closer] = t[closer], k, f[closer]
        else:
            closer = t < t_best[sel]
            idx = sel[closer]
            t_best[idx], i_best[idx], f_best[idx] = t[closer], k, f[closer]
    return t_best, i_best, f_best


def _visibility(
    items: list[Item], points: np.ndarray, normals: np.ndarray, own: np.ndarray, light_points: np.ndarray
) -> np.ndarray:
    """Fraction (N,) of the light's sample points each surface point sees unblocked by other items."""
    vis = np.zeros(len(points))
    start = points + 0.5 * normals
    centres = np.array([it.centre for it in items])
    radii = np.array([it.radius for it in items])
    for L in light_points:
        d = L - start
        dist = np.linalg.norm(d, axis=1)
        u = d / dist[:, None]
        # pairs (receiver r, caster k) whose bounding spheres can meet on the way to the light:
        # the caster's sphere comes within both radii of the segment receiver centre -> light
        axis = L - centres  # (n, 3) per receiver
        axis_len = np.linalg.norm(axis, axis=1)
        axis_u = axis / np.maximum(axis_len, 1e-9)[:, None]
        w = centres[None, :, :] - centres[:, None, :]  # (r, k, 3)
        s_par = np.clip(np.einsum("rkj,rj->rk", w, axis_u), 0.0, axis_len[:, None])
        gap = np.linalg.norm(w - s_par[..., None] * axis_u[:, None, :], axis=2)
        pair = gap <= radii[None, :] + radii[:, None]
        np.fill_diagonal(pair, False)  # a convex part does not shadow itself beyond n . l <= 0
        blocked = np.zeros(len(points), bool)
        for k, it in enumerate(items):
            cand = np.flatnonzero(pair[own, k] & ~blocked)
            if len(cand) == 0:
                continue
            wk = it.centre - start[cand]
            sp = np.clip(np.einsum("ij,ij->i", wk, u[cand]), 0.0, dist[cand])
            q = wk - sp[:, None] * u[cand]
            idx = cand[np.einsum("ij,ij->i", q, q) <= it.radius**2]
            if len(idx) == 0:
                continue
            t, _ = intersect(it.prim, start[idx], u[idx], t_max=dist[idx])
            blocked[idx[np.isfinite(t)]] = True
        vis += ~blocked
    return vis / len(light_points)


def shade(
    items: list[Item],
    origin: np.ndarray,
    dirs: np.ndarray,
    t: np.ndarray,
    item: np.ndarray,
    face: np.ndarray,
    lighting,
    floor_bgr: np.ndarray,
    visibility=None,
):
    """Colour (N, 3) float32 of the hit points of rays (only rows with ``item >= 0`` are valid)
    and the per-light visibility (N, n_lights) used.

    Without ``lighting`` the legacy model: one directional light and ambient 0.45, no shadows.
    With it, the model of :mod:`assys.sim.lighting`; shadows on solids come from one shadow
    ray per light (to a point light, or to the centre of an area light: shadows cast onto
    solids are hard, those on the floor are soft). ``visibility`` (N, n_lights) skips the
    shadow rays where it is finite (pass 2 of the renderer reuses its pixel's; NaN = cast)."""
    n = len(dirs)
    out = np.zeros((n, 3), np.float32)
    n_lights = 0 if lighting is None or not lighting.lights else len(lighting.lights)
    vis_out = np.ones((n, n_lights), np.float32)
    hit = np.flatnonzero(item >= 0)
    if len(hit) == 0:
        return out, vis_out
    pts = origin + t[hit, None] * dirs[hit]
    normals = np.zeros((len(hit), 3))
    col = np.zeros((len(hit), 3), np.float32)
    own = item[hit]
    fh = face[hit]
    for k in np.unique(own):
        m = own == k
        it = items[k]
        normals[m] = surface_normals(it.prim, pts[m], fh[m])
        uv = surface_uv(it.prim, pts[m], fh[m])
        col[m] = albedo(it.material, floor_bgr, uv, fh[m], it.prim, it.part_index)
    if lighting is None or not lighting.lights:
        e = _LEGACY_AMBIENT + (1.0 - _LEGACY_AMBIENT) * np.maximum(0.0, normals @ _LEGACY_LIGHT_DIR)
    else:
        e = np.full(len(hit), lighting.ambient)
        for k, light in enumerate(lighting.lights):
            direct = lighting.direct(k, pts, normals)
            lit = direct > 0
            vis = np.ones(len(hit)) if visibility is None else visibility[hit, k].astype(float)
            need = lit & ~np.isfinite(vis) if visibility is not None else lit  # NaN: not known, cast
            if need.any():
                vis[need] = _visibility(
                    items, pts[need], normals[need], own[need], np.array(light.position_mm)[None, :]
                )
            vis[~np.isfinite(vis)] = 1.0
            vis_out[hit, k] = vis
            e += direct * vis
        e /= lighting.reference
    out[hit] = col * e[:, None].astype(np.float32)
    return out, vis_out


def hulls_for_shadows(items: list[Item]) -> list[np.ndarray]:
    """Hull point sets of every solid (the arm too: its shadow is real); capsules as
    ``(p0, p1, radius)``, whose outline :func:`lighting.floor_shadow` finds per light sample."""
    return [
        (it.prim.p0_mm, it.prim.p1_mm, it.prim.radius_mm) if isinstance(it.prim, Capsule) else hull_points(it.prim)
        for it in items
    ]
