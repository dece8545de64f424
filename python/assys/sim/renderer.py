"""Renders a :class:`~assys.sim.scene.CellScene` as a camera of the rig sees it.

What makes a passing test on these pictures mean something: the floor is textured (tiles,
grout, stains) and seen through the lens model; solids are shaded per face (Lambert, one light
plus ambient); edges are drawn through the same distortion as the ground truth (each edge is
subdivided, so straight edges bend as in the real lens); then sensor noise, optional blur and
optional JPEG compression. Solids are drawn far to near (painter's order) with back faces
culled. The floor for a camera is precomputed once (a remap table), so a frame costs a few ms.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ..box import Box
from ..geometry import Camera
from .scene import ARM_BGR, CellScene

__all__ = ["RenderOptions", "Renderer", "ViewTruth"]

_LIGHT_DIR = np.array([0.35, -0.25, 0.90]) / np.linalg.norm([0.35, -0.25, 0.90])  # towards the light
_AMBIENT = 0.45

# Box faces as corner indices (see Box.corners), counter-clockwise seen from outside.
_FACES = ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))
_FACE_NORMALS_LOCAL = np.array([[0, 0, -1], [0, 0, 1], [0, -1, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0]], float)


@dataclass(frozen=True)
class RenderOptions:
    """Image formation settings.

    noise_sigma : sensor noise standard deviation, grey levels (0 = none)
    blur_sigma : Gaussian blur (defocus) sigma, px (0 = none)
    jpeg_quality : JPEG round trip at this quality (None = raw), as the MJPEG stream delivers
    edge_samples : points per edge for drawing edges bent by the lens distortion
    """

    noise_sigma: float = 2.0
    blur_sigma: float = 0.0
    jpeg_quality: int | None = None
    edge_samples: int = 10


def _floor_texture(seed: int, size_px: int = 1024) -> np.ndarray:
    """A tiled concrete-like floor, 4 mm per texel, BGR uint8."""
    rng = np.random.default_rng(seed)
    base = np.full((size_px, size_px), 105.0)
    # Stains: low-frequency noise.
    for scale, amp in ((64, 18.0), (16, 9.0), (4, 6.0)):
        small = rng.normal(0, 1, (size_px // scale + 2, size_px // scale + 2))
        base += (
            amp
            * cv2.resize(small, (size_px + 2 * scale, size_px + 2 * scale), interpolation=cv2.INTER_CUBIC)[
                scale : scale + size_px, scale : scale + size_px
            ]
        )
    base += rng.normal(0, 5.0, base.shape)  # grain
    # Tiles of 500 mm (125 texels) with 8 mm grout lines, slightly different per tile.
    tile = 125
    tile_shade = rng.normal(0, 6.0, (size_px // tile + 1, size_px // tile + 1))
    yy, xx = np.mgrid[0:size_px, 0:size_px]
    base += tile_shade[yy // tile, xx // tile]
    grout = ((yy % tile) < 2) | ((xx % tile) < 2)
    base[grout] = 62.0
    grey = np.clip(base, 0, 255).astype(np.uint8)
    tint = np.stack([grey * 0.95, grey * 1.0, grey * 1.04], axis=-1)
    return np.clip(tint, 0, 255).astype(np.uint8)


@lru_cache(maxsize=4)
def _floor_texture_cached(seed: int) -> np.ndarray:
    texture = _floor_texture(seed)
    texture.setflags(write=False)
    return texture


_SUPERSAMPLE = 8


def fill_polygon_exact(img: np.ndarray, polygon_px: np.ndarray, color_bgr) -> None:
    """Fill a polygon with area-exact anti-aliasing: each pixel gets the fraction it is covered.

    OpenCV's LINE_AA fill grows a polygon by about half a pixel all round, which would bias
    every corner a detector finds; here the polygon is rasterised 8x finer (where the
    outward growth of the integer fill is 1/16 px) and area-averaged back.
    """
    h, w = img.shape[:2]
    x0, y0 = np.floor(polygon_px.min(axis=0)).astype(int) - 1
    x1, y1 = np.ceil(polygon_px.max(axis=0)).astype(int) + 2
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return
    s = _SUPERSAMPLE
    # A pixel centred at integer u covers [u - 0.5, u + 0.5); in the fine grid that is s cells.
    fine = (polygon_px - [x0, y0] + 0.5) * s - 0.5
    mask = np.zeros(((y1 - y0) * s, (x1 - x0) * s), np.uint8)
    cv2.fillPoly(mask, [np.round(fine * 16).astype(np.int32)], 255, lineType=cv2.LINE_8, shift=4)
    alpha = cv2.resize(mask, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    roi = img[y0:y1, x0:x1].astype(np.float32)
    roi += alpha[..., None] * (np.asarray(color_bgr, np.float32) - roi)
    img[y0:y1, x0:x1] = np.clip(roi + 0.5, 0, 255).astype(np.uint8)


class Renderer:
    """Draws scenes for the cameras of a rig. Deterministic for a given seed.

    Parameters
    ----------
    cameras : sequence of Camera
    options : RenderOptions
    seed : int
        Seeds the floor texture and the sensor noise.
    """

    TEXEL_MM = 4.0

    def __init__(self, cameras, options: RenderOptions = RenderOptions(), seed: int = 0):
        self.cameras = list(cameras)
        self.options = options
        self._rng = np.random.default_rng(seed)
        self._seed = seed
        self._texture = _floor_texture_cached(seed)
        self._floor_cache: dict[int, np.ndarray] = {}
        self._rt = _RayTracerCache()
        # A bank of noise frames, drawn once: per-frame Gaussian sampling would cost more than the render.
        if options.noise_sigma > 0:
            h, w = self.cameras[0].image_size[1], self.cameras[0].image_size[0]
            self._noise = []
            for _ in range(6):
                n = np.round(self._rng.normal(0, options.noise_sigma, (h, w, 3)))
                # As two saturating uint8 planes: add, then subtract, is ~20x faster than a mixed-type add.
                self._noise.append((np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8)))
        else:
            self._noise = []

    # -- floor ------------------------------------------------------------------------------
    def _floor(self, index: int) -> np.ndarray:
        if index not in self._floor_cache:
            cam = self.cameras[index]
            w, h = cam.image_size
            uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
            ideal = cam.undistort_points(np.column_stack([uu.ravel(), vv.ravel()]))
            rays_cam = np.column_stack([np.linalg.solve(cam.K, np.column_stack([ideal, np.ones(len(ideal))]).T).T])
            rays_world = rays_cam @ cam.R  # R^T applied to each row
            c = cam.center_world
            with np.errstate(divide="ignore", invalid="ignore"):
                s = -c[2] / rays_world[:, 2]
            hit = c[None, :2] + s[:, None] * rays_world[:, :2]
            hit[~(s > 0)] = 1e9  # looking above the horizon: far away
            size = self._texture.shape[0]
            map_x = ((hit[:, 0] / self.TEXEL_MM) % size).reshape(h, w).astype(np.float32)
            map_y = ((hit[:, 1] / self.TEXEL_MM) % size).reshape(h, w).astype(np.float32)
            self._floor_cache[index] = cv2.remap(
                self._texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP
            )
        return self._floor_cache[index]

    # -- solids -----------------------------------------------------------------------------
    def _project_polyline(self, cam: Camera, points_world: np.ndarray, closed: bool) -> np.ndarray:
        n = self.options.edge_samples
        pts = np.asarray(points_world, dtype=float)
        ends = np.roll(pts, -1, axis=0) if closed else pts[1:]
        starts = pts if closed else pts[:-1]
        s = np.linspace(0.0, 1.0, n, endpoint=False)[None, :, None]
        dense = (starts[:, None, :] + s * (ends - starts)[:, None, :]).reshape(-1, 3)
        return cam.project(dense)

    def _draw_box(self, img: np.ndarray, cam: Camera, box: Box, color_bgr, gain: float) -> None:
        corners = box.corners()
        normals = _FACE_NORMALS_LOCAL @ box.world_from_box[:3, :3].T
        c = cam.center_world
        for face, normal in zip(_FACES, normals):
            face_pts = corners[list(face)]
            if np.dot(normal, c - face_pts.mean(axis=0)) <= 0:
                continue  # back face
            shade = gain * (_AMBIENT + (1.0 - _AMBIENT) * max(0.0, float(np.dot(normal, _LIGHT_DIR))))
            color = tuple(float(min(255.0, ch * shade)) for ch in color_bgr)
            poly = self._project_polyline(cam, face_pts, closed=True)
            if not np.all(np.isfinite(poly)):
                continue
            fill_polygon_exact(img, poly, color)

    def _draw_capsule(self, img: np.ndarray, cam: Camera, capsule, gain: float) -> None:
        pts = cam.project(np.vstack([capsule.p0_mm, capsule.p1_mm]))
        if not np.all(np.isfinite(pts)):
            return
        depth = np.linalg.norm(0.5 * (capsule.p0_mm + capsule.p1_mm) - cam.center_world)
        thickness = max(1, int(round(2 * capsule.radius_mm * cam.K[0, 0] / depth)))
        color = tuple(float(min(255.0, ch * gain * 0.9)) for ch in ARM_BGR)
        p0, p1 = (tuple(int(v) for v in np.round(p * 16)) for p in pts)
        cv2.line(img, p0, p1, color, thickness, lineType=cv2.LINE_AA, shift=4)

    # -- frames -----------------------------------------------------------------------------
    def render(self, scene: CellScene, index: int) -> np.ndarray:
        """The view of camera ``index`` (BGR uint8, height x width x 3)."""
        if scene.uses_raytracer:
            return self._finish(self._render_rt(scene, index))
        cam = self.cameras[index]
        floor = self._floor(index)
        img = floor.copy() if scene.light_gain == 1.0 else cv2.convertScaleAbs(floor, alpha=scene.light_gain)
        c = cam.center_world
        drawables = []
        for solid in list(scene.clutter) + list(scene.occluders):
            drawables.append((np.linalg.norm(solid.box.center_mm - c), "box", solid.box, solid.color_bgr))
        if scene.obstacle is not None:
            drawables.append(
                (np.linalg.norm(scene.obstacle.center_mm - c), "box", scene.obstacle, scene.obstacle_color_bgr)
            )
        for capsule in scene.arm:
            mid = 0.5 * (capsule.p0_mm + capsule.p1_mm)
            drawables.append((np.linalg.norm(mid - c), "capsule", capsule, None))
        for _, kind, item, color in sorted(drawables, key=lambda d: -d[0]):
            if kind == "box":
                self._draw_box(img, cam, item, color, scene.light_gain)
            else:
                self._draw_capsule(img, cam, item, scene.light_gain)
        return self._finish(img)

    def render_all(self, scene: CellScene) -> list[np.ndarray]:
        """One view per camera."""
        return [self.render(scene, i) for i in range(len(self.cameras))]

    # -- ray-cast path (scenes with materials, shapes, floors, lights, exposure, jitter) --------
    def _geometry(self, index: int) -> "_CameraRays":
        g = self._rt.geometry.get(index)
        if g is None:
            cam = self.cameras[index]
            key = (cam.K.tobytes(), cam.dist.tobytes(), cam.R.tobytes(), cam.t.tobytes(), cam.image_size)
            g = _RAY_TABLES.get(key)
            if g is None:  # shared by every renderer of the same camera: building one takes ~0.3 s
                g = _CameraRays.build(cam)
                if len(_RAY_TABLES) >= 6:
                    _RAY_TABLES.pop(next(iter(_RAY_TABLES)))
                _RAY_TABLES[key] = g
            self._rt.geometry[index] = g
        return g

    def _world_floor(self, floor) -> "_WorldFloor":
        """The unpainted floor texture of ``floor`` (cached by kind and seed)."""
        key = (floor.kind, floor.seed)
        wf = self._rt.floors.get(key)
        if wf is None:
            from .floors import floor_texture

            if self._rt.extent is None:
                hits = [self._geometry(i).hits for i in range(len(self.cameras))]
                pts = np.vstack([h[np.isfinite(h[..., 0])] for h in hits])
                self._rt.extent = (
                    np.maximum(pts.min(axis=0) - 100.0, -8000.0),
                    np.minimum(pts.max(axis=0) + 100.0, 8000.0),
                )
            lo, hi = self._rt.extent
            texel = self.TEXEL_MM
            x0, y0 = (np.floor(lo / texel) * texel).tolist()
            nx, ny = (int(v) for v in np.ceil((hi - [x0, y0]) / texel) + 2)
            tex, mean = floor_texture(floor, self._seed, x0, y0, nx, ny, texel)
            wf = _WorldFloor(tex, x0, y0, texel, mean, (x0, y0, x0 + nx * texel, y0 + ny * texel))
            if len(self._rt.floors) >= 8:
                self._rt.floors.clear()
                self._rt.floor_images.clear()
            self._rt.floors[key] = wf
        return wf

    def floor_mean_bgr(self, floor=None) -> np.ndarray:
        """Mean colour (3,) of a floor's unpainted texture: what ``materials.FLOOR_GREY`` means."""
        from .floors import Floor

        return self._world_floor(floor if floor is not None else Floor()).mean_bgr.copy()

    def _floor_image(self, index: int, floor, hits: np.ndarray, cache: bool) -> np.ndarray:
        """The (unlit) floor as camera ``index`` sees it at floor points ``hits``, float32 BGR."""
        from .floors import paint_lines

        key = (index, floor)
        if cache and key in self._rt.floor_images:
            return self._rt.floor_images[key]
        wf = self._world_floor(floor)
        mx = ((hits[..., 0] - wf.x0) / wf.texel).astype(np.float32)
        my = ((hits[..., 1] - wf.y0) / wf.texel).astype(np.float32)
        bad = ~np.isfinite(mx)
        mx[bad], my[bad] = -1e6, -1e6
        img = cv2.remap(wf.texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT).astype(np.float32)
        if floor.lines:
            cam = self.cameras[index]
            w, h = cam.image_size
            fp = self._geometry(index).footprint
            for line in floor.lines:
                rect = _line_rect(cam, line, w, h)
                if rect is None:
                    continue
                x0, x1, y0, y1 = rect
                roi = img[y0:y1, x0:x1]
                paint_lines(roi, hits[y0:y1, x0:x1], fp[y0:y1, x0:x1], (line,))
        if cache:
            if len(self._rt.floor_images) >= 24:
                self._rt.floor_images.clear()
            self._rt.floor_images[key] = img
        return img

    def _scene_state(self, scene: CellScene):
        """Per-scene work shared by the views and by frames of the same cell: compiled items and
        the floor shadows. Keyed by the identity of the scene's content (``dataclasses.replace``
        keeps it, so :func:`with_frame_effects` frames of one cell reuse it)."""
        content = (
            scene.obstacle,
            scene.obstacle_color_bgr,
            scene.obstacle_material,
            scene.obstacles,
            scene.clutter,
            scene.occluders,
            scene.outside,
            scene.arm,
            scene.floor,
            scene.lighting,
        )
        key = tuple(id(c) for c in content)
        st = self._rt.scene_states.get(key)
        if st is not None:
            return st[1]
        from .floors import Floor
        from .lighting import floor_shadow
        from .raytrace import compile_scene, hulls_for_shadows

        items, objects = compile_scene(scene)
        floor = scene.floor if scene.floor is not None else Floor()
        wf = self._world_floor(floor)
        wf = _WorldFloor(wf.texture, wf.x0, wf.y0, wf.texel, wf.mean_bgr, wf.extent, floor)
        shadows = []
        if scene.lighting is not None and scene.lighting.lights:
            hulls = hulls_for_shadows(items)
            shadows = [floor_shadow(light, hulls, wf.extent) for light in scene.lighting.lights]
        state = (items, objects, wf, shadows, {})  # {} : per-view shadow visibility on solids
        if len(self._rt.scene_states) >= 4:
            self._rt.scene_states.pop(next(iter(self._rt.scene_states)))
        self._rt.scene_states[key] = (content, state)  # holding the content keeps its ids unique
        return state

    def _floor_light(self, index: int, lighting, shadows, hits: np.ndarray):
        """Floor illumination factor E/E_ref (H, W) and the shadowed/unshadowed ratio (H, W)."""
        g = self._geometry(index)
        unshadowed = np.full(hits.shape[:2], lighting.ambient, np.float32)
        lit = unshadowed.copy()
        for k, light in enumerate(lighting.lights):
            key = (index, light)
            direct = self._rt.floor_direct.get(key)
            if direct is None:
                # the direct term is smooth over the floor: evaluate every 8th pixel, interpolate
                coarse = g.hits[::8, ::8]
                pts = np.column_stack([coarse.reshape(-1, 2), np.zeros(coarse.shape[0] * coarse.shape[1])])
                ok = np.isfinite(pts[:, 0])
                d = np.zeros(len(pts), np.float32)
                up = np.tile([0.0, 0.0, 1.0], (int(ok.sum()), 1))
                d[ok] = lighting.direct(k, pts[ok], up)
                d = d.reshape(coarse.shape[:2])
                hh, ww = hits.shape[:2]
                # coarse sample (i, j) sits at pixel (8i, 8j): map pixel centres onto it exactly
                mx = np.tile((np.arange(ww, dtype=np.float32) / 8.0)[None, :], (hh, 1))
                my = np.tile((np.arange(hh, dtype=np.float32) / 8.0)[:, None], (1, ww))
                direct = cv2.remap(d, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                if len(self._rt.floor_direct) > 64:
                    self._rt.floor_direct.clear()
                self._rt.floor_direct[key] = direct
            unshadowed += direct
            sh = shadows[k]
            if sh is None:
                lit += direct
                continue
            mx = ((hits[..., 0] - sh.x0_mm) / sh.res_mm).astype(np.float32)
            my = ((hits[..., 1] - sh.y0_mm) / sh.res_mm).astype(np.float32)
            bad = ~np.isfinite(mx)
            mx[bad], my[bad] = -1e6, -1e6
            occ = cv2.remap(sh.occlusion, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            lit += direct * (1.0 - occ)
        ref = lighting.reference
        return lit / ref, lit / unshadowed

    def _cast_view(self, scene: CellScene, index: int, jitter):
        """Pass 1: one ray per pixel centre through every item's projected bounding rectangle.

        Returns the depth-buffer results (t, item, face as H x W) and the rectangles."""
        cam = self.cameras[index]
        w, h = cam.image_size
        g = self._geometry(index)
        items = self._scene_state(scene)[0]
        t_buf = np.full((h, w), np.inf)
        i_buf = np.full((h, w), -1, np.int32)
        f_buf = np.zeros((h, w), np.int8)
        rects = []
        du, dv = jitter
        for k, it in enumerate(items):
            rect = _projected_rect(cam, it.lo, it.hi, w, h)
            rects.append(rect)
            if rect is None:
                continue
            x0, x1, y0, y1 = rect
            rays = g.rays[y0:y1, x0:x1]
            if du or dv:
                rays = rays + du * g.ru[y0:y1, x0:x1] + dv * g.rv[y0:y1, x0:x1]
            from .shapes import intersect

            t, f = intersect(it.prim, g.origin, rays.reshape(-1, 3))
            t = t.reshape(y1 - y0, x1 - x0)
            closer = t < t_buf[y0:y1, x0:x1]
            t_buf[y0:y1, x0:x1][closer] = t[closer]
            i_buf[y0:y1, x0:x1][closer] = k
            f_buf[y0:y1, x0:x1][closer] = f.reshape(t.shape)[closer]
        return t_buf, i_buf, f_buf, rects

    def _render_rt(self, scene: CellScene, index: int) -> np.ndarray:
        from .raytrace import first_hits, shade

        cam = self.cameras[index]
        w, h = cam.image_size
        g = self._geometry(index)
        items, _objects, wf, shadows, vis_maps = self._scene_state(scene)
        du, dv = scene.jitter_for(index)
        if abs(du) > 0.5 + 1e-9 or abs(dv) > 0.5 + 1e-9:
            raise ValueError(f"jitter_px must be sub-pixel (|du|, |dv| <= 0.5), got ({du}, {dv}) for view {index}")
        jittered = bool(du or dv)
        if jittered:
            hits = g.hits + du * g.hu + dv * g.hv  # the floor-hit field is smooth: first order suffices
        else:
            hits = g.hits
        floor = self._floor_image(index, wf.floor, hits, cache=not jittered)
        lighting = scene.lighting
        if lighting is not None and lighting.lights:
            factor, _ratio = self._floor_light(index, lighting, shadows, hits)
            img = floor * cv2.cvtColor(factor, cv2.COLOR_GRAY2BGR)  # 8x faster than a broadcast over the channels
        else:
            img = floor.copy()
        t_buf, i_buf, f_buf, rects = self._cast_view(scene, index, (du, dv))
        solid = np.flatnonzero(i_buf.ravel() >= 0)
        fmean = wf.mean_bgr
        if len(solid):
            flat = img.reshape(-1, 3)
            rays = g.rays.reshape(-1, 3)[solid]
            if jittered:
                rays = rays + du * g.ru.reshape(-1, 3)[solid] + dv * g.rv.reshape(-1, 3)[solid]
            rays = rays.astype(np.float64)
            # Shadows on solids: one shadow ray per lamp and pixel, kept per view for further frames
            # of the same cell (they differ by exposure and a sub-pixel jitter only: a shadow edge
            # on a solid may then sit up to a pixel off; pixels new to a solid are cast afresh).
            n_lights = len(lighting.lights) if lighting is not None and lighting.lights else 0
            known = None
            if n_lights:
                vis_map = vis_maps.get(index)
                if vis_map is None:
                    vis_map = np.full((h * w, n_lights), np.nan, np.float32)
                    vis_maps[index] = vis_map
                known = np.full((len(solid), n_lights), np.nan, np.float32)
                same = i_buf.ravel()[solid] == vis_map_owner(vis_maps, index, h * w)[solid]
                known[same] = vis_map[solid[same]]
            col, vis = shade(
                items,
                g.origin,
                rays,
                t_buf.ravel()[solid],
                i_buf.ravel()[solid],
                f_buf.ravel()[solid],
                lighting,
                fmean,
                visibility=known,
            )
            if n_lights:
                vis_map[solid] = vis
                vis_map_owner(vis_maps, index, h * w)[solid] = i_buf.ravel()[solid]
            floor_at_solid = flat[solid].copy()
            flat[solid] = col
            pos = np.full(h * w, -1, np.int64)
            pos[solid] = np.arange(len(solid))
            # Pass 2: pixels on an outline, a face edge or a decal edge get s x s rays; looked
            # for only inside the union of the primitives' rectangles (all floor elsewhere).
            live = [r for r in rects if r is not None]
            bx0, by0 = max(min(r[0] for r in live) - 1, 0), max(min(r[2] for r in live) - 1, 0)
            bx1, by1 = min(max(r[1] for r in live) + 1, w), min(max(r[3] for r in live) + 1, h)
            ib = i_buf[by0:by1, bx0:bx1]
            key = np.where(ib >= 0, ib * 8 + f_buf[by0:by1, bx0:bx1], -1)
            edge = _differs_from_neighbours(key)
            sub_img = img[by0:by1, bx0:bx1]
            grey = np.maximum(np.maximum(sub_img[..., 0], sub_img[..., 1]), sub_img[..., 2])
            edge |= _differs_from_neighbours(grey, threshold=16.0) & (ib >= 0)
            ys, xs = np.nonzero(edge)
            ys += by0
            xs += bx0
            self._rt.last_counts = (len(solid), len(ys))
            if len(ys):
                s = self.AA_SAMPLES
                off = (np.arange(s) + 0.5) / s - 0.5
                ox, oy = (a.ravel() for a in np.meshgrid(off, off))
                m = len(ys)
                r0 = g.rays[ys, xs].astype(np.float64)
                ru = g.ru[ys, xs].astype(np.float64)
                rv = g.rv[ys, xs].astype(np.float64)
                sub_rays = (
                    r0[:, None, :]
                    + (ox[None, :, None] + du) * ru[:, None, :]
                    + (oy[None, :, None] + dv) * rv[:, None, :]
                ).reshape(-1, 3)
                sub_x = np.repeat(xs, s * s)
                sub_y = np.repeat(ys, s * s)
                cand = []
                for rect in rects:
                    if rect is None:
                        cand.append(np.zeros(0, np.int64))
                        continue
                    x0, x1, y0, y1 = rect
                    cand.append(np.flatnonzero((sub_x >= x0) & (sub_x < x1) & (sub_y >= y0) & (sub_y < y1)))
                t2, i2, f2 = first_hits(items, g.origin, sub_rays, cand)
                pix = ys * w + xs
                p = pos[pix]
                vis_px = np.ones((m, vis.shape[1]), np.float32)
                vis_px[p >= 0] = vis[p[p >= 0]]
                vis2 = np.repeat(vis_px, s * s, axis=0)
                col2, _ = shade(items, g.origin, sub_rays, t2, i2, f2, lighting, fmean, visibility=vis2)
                floor_px = flat[pix].copy()  # pixels whose centre sees the floor still hold it
                floor_px[p >= 0] = floor_at_solid[p[p >= 0]]
                col2 = col2.reshape(m, s * s, 3)
                is_floor = (i2 < 0).reshape(m, s * s)
                col2[is_floor] = np.repeat(floor_px[:, None, :], s * s, axis=1)[is_floor]
                img[ys, xs] = col2.mean(axis=1)
        gain = scene.light_gain
        exposure = scene.exposure_for(index)
        if exposure is not None:
            img *= exposure.gain_map(w, h, gain)
        elif gain != 1.0:
            img *= gain
        return cv2.convertScaleAbs(img)  # rounds and saturates to uint8 in one pass (img >= 0)

    AA_SAMPLES = 3  # rays per pixel side on edges (9 per edge pixel)

    def view_truth(self, scene: CellScene, index: int) -> "ViewTruth":
        """What each pixel centre of view ``index`` sees, exactly (the calibrated camera, no
        jitter): see :class:`ViewTruth`."""
        from .raytrace import ARM, CATEGORY_NAMES, FLOOR

        _t, i_buf, _f, _r = self._cast_view(scene, index, (0.0, 0.0))
        items, objects, wf, shadows, _vis = self._scene_state(scene)
        cats = np.array([it.category for it in items] + [FLOOR], np.uint8)
        objs = np.array([it.object_index for it in items] + [-1], np.int32)
        category = cats[i_buf]  # i_buf == -1 picks the appended FLOOR entry
        object_index = objs[i_buf].astype(np.int16)
        g = self._geometry(index)
        if scene.lighting is not None and scene.lighting.lights:
            _factor, ratio = self._floor_light(index, scene.lighting, shadows, g.hits)
        else:
            ratio = np.ones(i_buf.shape, np.float32)
        on_floor = (category == FLOOR) & np.isfinite(g.hits[..., 0])
        ratio = np.where(on_floor, ratio, 1.0).astype(np.float32)
        return ViewTruth(
            category=category,
            object_index=object_index,
            shadow_factor=ratio,
            shadow=on_floor & (ratio < 0.98),
            objects=tuple(objects),
            category_names=CATEGORY_NAMES,
            arm=category == ARM,
        )

    def _finish(self, img: np.ndarray) -> np.ndarray:
        o = self.options
        if o.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), o.blur_sigma)
        if self._noise:
            up, down = self._noise[int(self._rng.integers(len(self._noise)))]
            img = cv2.subtract(cv2.add(img, up), down)
        if o.jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(o.jpeg_quality)])
            if not ok:
                raise RuntimeError("JPEG encoding failed")
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return img


# -- ray-caster helpers ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ViewTruth:
    """Exact per-pixel truth of one view (pixel centres, the calibrated camera).

    category : uint8 (H, W)  what the pixel sees: 0 floor, 1 obstacle, 2 clutter, 3 occluder,
        4 outside (things beyond the guarded volume), 5 arm (``category_names``)
    object_index : int16 (H, W)  index into ``objects`` (-1 = floor)
    objects : tuple of (category, thing)  the scene's objects (Box, Solid, Obstacle, Capsule)
    shadow_factor : float32 (H, W)  floor brightness with / without cast shadows (1 = unshadowed,
        1 on solids)
    shadow : bool (H, W)  floor pixels darkened by a cast shadow by more than 2 %
    arm : bool (H, W)
    """

    category: np.ndarray
    object_index: np.ndarray
    shadow_factor: np.ndarray
    shadow: np.ndarray
    objects: tuple
    category_names: tuple
    arm: np.ndarray

    @property
    def obstacle(self) -> np.ndarray:
        """bool (H, W): pixels that see a true obstacle (``scene.obstacle`` or ``scene.obstacles``)."""
        return self.category == 1

    @property
    def solid(self) -> np.ndarray:
        """bool (H, W): pixels that see anything but the floor."""
        return self.category != 0


_RAY_TABLES: dict = {}  # camera parameters -> _CameraRays (read-only arrays)


class _RayTracerCache:
    def __init__(self):
        self.geometry: dict = {}
        self.floors: dict = {}
        self.floor_images: dict = {}
        self.floor_direct: dict = {}
        self.scene_states: dict = {}
        self.extent = None


@dataclass
class _WorldFloor:
    texture: np.ndarray
    x0: float
    y0: float
    texel: float
    mean_bgr: np.ndarray
    extent: tuple
    floor: object = None


def _floor_hits(origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """World xy (H, W, 2) where rays from ``origin`` meet the floor z = 0 (NaN: never)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -origin[2] / rays[..., 2]
    hit = origin[:2] + s[..., None] * rays[..., :2]
    hit[~(s > 0)] = np.nan
    return hit


@dataclass
class _CameraRays:
    """Per-pixel world ray directions (unit, float32 H x W x 3) at pixel centres, their
    derivatives per pixel in u and v (for sub-pixel samples), and the floor hits."""

    origin: np.ndarray
    rays: np.ndarray
    ru: np.ndarray
    rv: np.ndarray
    hits: np.ndarray
    footprint: np.ndarray  # size of a pixel on the floor, mm (H, W)
    hu: np.ndarray  # d hits / du, mm per px (H, W, 2)
    hv: np.ndarray

    @classmethod
    def build(cls, cam: Camera) -> "_CameraRays":
        w, h = cam.image_size

        def rays_at(uu, vv):
            ideal = cam.undistort_points(np.column_stack([uu.ravel(), vv.ravel()]))
            r = np.column_stack([ideal, np.ones(len(ideal))]) @ np.linalg.inv(cam.K).T @ cam.R
            r /= np.linalg.norm(r, axis=1, keepdims=True)
            return r.reshape(h, w, 3)

        uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        rays = rays_at(uu, vv)
        # central differences (one-sided at the border): second-order accurate for the smooth lens
        ru, rv = np.gradient(rays, axis=1), np.gradient(rays, axis=0)
        origin = cam.center_world
        hits = _floor_hits(origin, rays)
        hu, hv = np.gradient(hits, axis=1), np.gradient(hits, axis=0)
        footprint = np.sqrt(np.linalg.norm(hu, axis=2) * np.linalg.norm(hv, axis=2)).astype(np.float32)
        arrays = [
            rays.astype(np.float32),
            ru.astype(np.float32),
            rv.astype(np.float32),
            hits,
            footprint,
            hu.astype(np.float32),
            hv.astype(np.float32),
        ]
        for a in arrays:
            a.setflags(write=False)
        return cls(origin, *arrays)


def _projected_rect(cam: Camera, lo: np.ndarray, hi: np.ndarray, w: int, h: int):
    """Pixel rectangle (x0, x1, y0, y1) (end exclusive) that contains the projection of the box
    [lo, hi] (edges sampled, so lens curvature is covered) with a 2 px margin; None if outside."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    s = np.linspace(0.0, 1.0, 7)[:, None]
    pts = np.vstack([corners[a] + s * (corners[b] - corners[a]) for a, b in edges])
    uv = cam.project(pts)
    if not np.all(np.isfinite(uv)):
        return (0, w, 0, h)
    x0 = max(int(np.floor(uv[:, 0].min())) - 2, 0)
    y0 = max(int(np.floor(uv[:, 1].min())) - 2, 0)
    x1 = min(int(np.ceil(uv[:, 0].max())) + 3, w)
    y1 = min(int(np.ceil(uv[:, 1].max())) + 3, h)
    if x1 <= x0 or y1 <= y0:
        return None
    return (x0, x1, y0, y1)


def vis_map_owner(vis_maps: dict, index: int, n: int) -> np.ndarray:
    """Which item each pixel's cached shadow visibility belongs to (-1: none yet)."""
    key = ("owner", index)
    if key not in vis_maps:
        vis_maps[key] = np.full(n, -1, np.int32)
    return vis_maps[key]


def _line_rect(cam: Camera, line, w: int, h: int):
    """Pixel rectangle around a painted line's strip on the floor (None: out of view)."""
    p0, p1 = np.array(line.p0_mm), np.array(line.p1_mm)
    d = p1 - p0
    n = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9) * (line.width_mm / 2.0 + 10.0)
    s = np.linspace(0.0, 1.0, 65)[:, None]
    pts = np.vstack([p0 + n + s * d, p0 - n + s * d])
    uv = cam.project(np.column_stack([pts, np.zeros(len(pts))]))
    uv = uv[np.isfinite(uv[:, 0])]
    inside = (uv[:, 0] > -w) & (uv[:, 0] < 2 * w) & (uv[:, 1] > -h) & (uv[:, 1] < 2 * h)
    uv = uv[inside]  # far-off samples can fold over in the lens model
    if len(uv) == 0:
        return None
    x0 = max(int(np.floor(uv[:, 0].min())) - 3, 0)
    y0 = max(int(np.floor(uv[:, 1].min())) - 3, 0)
    x1 = min(int(np.ceil(uv[:, 0].max())) + 4, w)
    y1 = min(int(np.ceil(uv[:, 1].max())) + 4, h)
    if x1 <= x0 or y1 <= y0:
        return None
    return (x0, x1, y0, y1)


def _differs_from_neighbours(a: np.ndarray, threshold: float | None = None) -> np.ndarray:
    """bool mask: the value differs from one of its 8 neighbours (by more than ``threshold``)."""
    p = np.pad(a, 1, mode="edge")
    h, w = a.shape
    out = np.zeros(a.shape, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx == 0 and dy == 0:
                continue
            nb = p[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
            out |= (nb != a) if threshold is None else (np.abs(nb - a) > threshold)
    return out
