"""Lights, cast shadows and exposure of the simulated cell.

Illumination model (all lights are lamps above the floor, world frame, mm): at a surface point
``p`` with unit normal ``n``

    E(p, n) = ambient + sum_k I_k * max(0, n . l_k) * [(d_ref_k / |L_k - p|)^2] * vis_k(p)

where ``l_k`` points from ``p`` to light ``k`` at ``L_k``, the bracket (inverse-square law, only
for lights with ``falloff``) uses ``d_ref_k``, the light's distance to the reference floor point
(the workspace centre) and ``vis_k`` the fraction of the light's samples
(one for a point light, a grid over the rectangle of an area light) that ``p`` sees. A pixel
shows ``albedo * E / E_ref`` with ``E_ref`` the unshadowed floor's E at the reference point, so
the floor there looks as it does without lights. A cast shadow therefore darkens the floor by a
smooth factor with its texture and chroma unchanged.

Floor shadows are drawn in the floor plane: each solid, seen from a light sample, throws the
convex hull of its points projected onto z = 0; the hulls of all solids are filled into a
raster (anti-aliased) and averaged over the light's samples (soft shadows), then mapped into
each camera through its floor-hit table.

:class:`Exposure` is a per-frame gain: global, per channel (white balance) and a smooth
quadratic field across the image.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["Light", "Lighting", "Exposure", "random_exposure", "REFERENCE_POINT_MM"]

REFERENCE_POINT_MM = np.array([900.0, 0.0, 0.0])  # the workspace centre on the floor (sim.cell)


@dataclass(frozen=True)
class Light:
    """A lamp: a point light (``size_mm == (0, 0)``, hard shadows) or a horizontal rectangle of
    ``size_mm`` (x, y) centred at ``position_mm`` (an area light: soft shadows from ``samples``
    points on a jittered grid). ``falloff`` adds the inverse-square law (relative to the
    reference point's distance); without it the lamp acts as a distant (high-bay) one."""

    position_mm: tuple
    intensity: float = 1.0
    size_mm: tuple = (0.0, 0.0)
    samples: int = 100
    falloff: bool = False

    def __post_init__(self):
        p = tuple(float(v) for v in self.position_mm)
        if len(p) != 3 or not all(np.isfinite(p)) or p[2] <= 0:
            raise ValueError(
                f"Light position must be 3 finite values above the floor (z > 0), got {self.position_mm!r}"
            )
        if not self.intensity >= 0:
            raise ValueError(f"Light intensity must be >= 0, got {self.intensity}")
        object.__setattr__(self, "position_mm", p)
        object.__setattr__(self, "size_mm", tuple(float(v) for v in self.size_mm))

    @property
    def is_point(self) -> bool:
        return self.size_mm[0] <= 0 and self.size_mm[1] <= 0

    def sample_points(self) -> np.ndarray:
        """(K, 3) points on the light, deterministic: a stratified grid with fixed jitter."""
        c = np.array(self.position_mm)
        if self.is_point:
            return c[None, :]
        k = max(1, int(round(np.sqrt(self.samples))))
        rng = np.random.default_rng(777)
        g = (np.arange(k) + 0.5) / k - 0.5
        gx, gy = np.meshgrid(g, g)
        jit = (rng.random((k * k, 2)) - 0.5) / k
        uv = np.column_stack([gx.ravel(), gy.ravel()]) + jit
        return np.column_stack(
            [c[0] + uv[:, 0] * self.size_mm[0], c[1] + uv[:, 1] * self.size_mm[1], np.full(k * k, c[2])]
        )


@dataclass(frozen=True)
class Lighting:
    """The cell's lamps and the ambient (sky, reflections) level, in the lights' units."""

    lights: tuple = ()
    ambient: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "lights", tuple(self.lights))
        if not self.ambient > 0:
            raise ValueError(f"ambient must be > 0 (an unlit shadow would be black), got {self.ambient}")

    def direct(self, k: int, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Unshadowed direct term of light k at points (N, 3) with unit normals (N, 3)."""
        light = self.lights[k]
        L = np.array(light.position_mm)
        d = L - points
        dist = np.linalg.norm(d, axis=1)
        cos = np.maximum(np.einsum("ij,ij->i", normals, d) / np.maximum(dist, 1e-9), 0.0)
        if not light.falloff:
            return light.intensity * cos
        d_ref = np.linalg.norm(L - REFERENCE_POINT_MM)
        return light.intensity * cos * (d_ref / np.maximum(dist, 1e-9)) ** 2

    @property
    def reference(self) -> float:
        """E_ref: the unshadowed floor's illumination at the reference point."""
        up = np.array([[0.0, 0.0, 1.0]])
        return float(
            self.ambient + sum(self.direct(k, REFERENCE_POINT_MM[None], up)[0] for k in range(len(self.lights)))
        )


@dataclass(frozen=True)
class Exposure:
    """A frame's exposure: ``gain`` x per-channel white balance ``wb_bgr`` x a smooth field.

    ``field_bgr`` holds, per channel (B, G, R), 5 coefficients of ``x, y, x^2, x*y, y^2`` with
    x, y the pixel position scaled to [-1, 1] over the image; the gain at a pixel is
    ``gain * wb_c * (1 + sum_j a_cj * phi_j(x, y))``.
    """

    gain: float = 1.0
    wb_bgr: tuple = (1.0, 1.0, 1.0)
    field_bgr: tuple = ()

    def __post_init__(self):
        if not self.gain > 0:
            raise ValueError(f"exposure gain must be > 0, got {self.gain}")
        object.__setattr__(self, "wb_bgr", tuple(float(v) for v in self.wb_bgr))
        f = tuple(tuple(float(v) for v in row) for row in self.field_bgr)
        if f and (len(f) != 3 or any(len(r) != 5 for r in f)):
            raise ValueError("Exposure field_bgr must be 3 rows (B, G, R) of 5 coefficients (x, y, x^2, xy, y^2)")
        object.__setattr__(self, "field_bgr", f)

    def gain_map(self, width: int, height: int, scale: float = 1.0) -> np.ndarray:
        """Per-pixel, per-channel gain (height, width, 3) float32 (times ``scale``)."""
        wb = (np.array(self.wb_bgr) * (self.gain * scale)).astype(np.float32)
        if not self.field_bgr:
            return np.broadcast_to(wb, (height, width, 3))
        x = ((np.arange(width) - (width - 1) / 2) / ((width - 1) / 2)).astype(np.float32)
        y = ((np.arange(height) - (height - 1) / 2) / ((height - 1) / 2)).astype(np.float32)
        a = np.array(self.field_bgr, np.float32)  # (3, 5): x, y, x^2, xy, y^2
        yx = y[:, None] * x[None, :]
        planes = []
        for c in range(3):  # per channel on (H, W) planes, merged once: strided 3-channel maths is slow
            cols = wb[c] * (1.0 + a[c, 0] * x + a[c, 2] * x * x)
            rows = wb[c] * (a[c, 1] * y + a[c, 4] * y * y)
            plane = cols[None, :] + rows[:, None]
            plane += (wb[c] * a[c, 3]) * yx
            planes.append(plane)
        return cv2.merge(planes)


def random_exposure(
    rng: np.random.Generator, gain_range=(0.75, 1.3), wb_spread: float = 0.05, field_amplitude: float = 0.10
) -> Exposure:
    """A random exposure: global gain, white balance within +-``wb_spread`` per channel and a
    field whose gain varies by at most about +-``field_amplitude`` across the image."""
    gain = float(rng.uniform(*gain_range))
    wb = tuple(float(v) for v in 1.0 + rng.uniform(-wb_spread, wb_spread, 3))
    common = rng.uniform(-1, 1, 5) * field_amplitude / 3.0
    per = common[None, :] + rng.uniform(-1, 1, (3, 5)) * field_amplitude / 6.0
    return Exposure(gain, wb, tuple(tuple(r) for r in per))


# -- floor shadows -----------------------------------------------------------------------------
@dataclass
class FloorShadow:
    """Occlusion of one light over a floor raster: ``occlusion[j, i]`` in [0, 1] at world
    ``(x0_mm + i * res_mm, y0_mm + j * res_mm)`` (fraction of the light's samples hidden)."""

    x0_mm: float
    y0_mm: float
    res_mm: float
    occlusion: np.ndarray = field(repr=False)


_RING = np.exp(1j * np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False))


def _silhouette_points(capsule: tuple, samples: np.ndarray) -> np.ndarray:
    """(S, 48, 3) points whose hull, seen from each light sample, circumscribes the capsule's
    outline: per end sphere its contact circle with the tangent cone from the light (the
    sphere's shadow outline is that circle's projection), as a circumscribed 24-gon."""
    p0, p1, r = capsule
    out = []
    for c in (p0, p1):
        v = c[None, :] - samples  # (S, 3) light -> centre
        d = np.linalg.norm(v, axis=1, keepdims=True)
        u = v / d
        ref = np.where(np.abs(u[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
        e1 = np.cross(u, ref)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(u, e1)
        ratio = np.minimum(r / d, 0.999)
        centre = c[None, :] - u * (r * ratio)
        rho = r * np.sqrt(1.0 - ratio**2) / np.cos(np.pi / len(_RING))
        ring = centre[:, None, :] + rho[:, None, :] * (
            _RING.real[None, :, None] * e1[:, None, :] + _RING.imag[None, :, None] * e2[:, None, :]
        )
        out.append(ring)
    return np.concatenate(out, axis=1)


def floor_shadow(light: Light, hulls: list, extent_mm) -> FloorShadow | None:
    """Rasterised floor shadow of the solids (each given by its hull points (M, 3), or a capsule
    as ``(p0 (3,), p1 (3,), radius)``) for one light,
    clipped to the floor ``extent_mm = (x_min, y_min, x_max, y_max)``; None when nothing falls
    on it."""
    if not hulls:
        return None
    samples = light.sample_points()
    # hard shadows on a 2 mm raster; soft ones on 8 mm (their edges are wide) with 100 samples,
    # each then worth 1 % of the light, so the samples' overlapping copies blend smoothly
    res = 2.0 if light.is_point else 8.0
    # all samples of a solid at once: (S, M, 2)
    per_solid = []
    for h in hulls:
        pts = _silhouette_points(h, samples) if isinstance(h, tuple) else np.broadcast_to(h, (len(samples),) + h.shape)
        z = np.minimum(pts[..., 2], samples[:, 2:3] - 20.0)  # (S, M): a point at the light's height throws to infinity
        scale = samples[:, 2:3] / (samples[:, 2:3] - z)
        per_solid.append(samples[:, None, :2] + (pts[..., :2] - samples[:, None, :2]) * scale[..., None])
    lo_s = np.min([ps.min(axis=1) for ps in per_solid], axis=0)  # (S, 2) per-sample bounds
    hi_s = np.max([ps.max(axis=1) for ps in per_solid], axis=0)
    x_min, y_min, x_max, y_max = extent_mm
    lo = np.maximum(lo_s.min(axis=0) - 4 * res, [x_min, y_min])
    hi = np.minimum(hi_s.max(axis=0) + 4 * res, [x_max, y_max])
    if np.any(hi <= lo):
        return None
    lo = np.floor(lo / res) * res
    nx, ny = (int(v) for v in np.ceil((hi - lo) / res) + 1)
    pix = [((ps - lo) / res).astype(np.float32) for ps in per_solid]  # raster coordinates
    r_lo = np.maximum(np.floor((lo_s - lo) / res).astype(int) - 2, 0)
    r_hi = np.minimum(np.ceil((hi_s - lo) / res).astype(int) + 3, [nx, ny])
    acc = np.zeros((ny, nx), np.float32)
    canvas = np.zeros((ny, nx), np.uint8)
    for k in range(len(samples)):
        (x0, y0), (x1, y1) = r_lo[k], r_hi[k]
        if x1 <= x0 or y1 <= y0:
            continue
        for q in pix:
            hull = cv2.convexHull(q[k])
            cv2.fillConvexPoly(canvas, np.round(hull.reshape(-1, 2) * 16).astype(np.int32), 255, cv2.LINE_AA, shift=4)
        # accumulate and clear only this sample's own rectangle of the raster
        sub = canvas[y0:y1, x0:x1]
        cv2.accumulate(sub, acc[y0:y1, x0:x1])
        sub.fill(0)
    acc *= 1.0 / (255.0 * len(samples))
    if not light.is_point:
        acc = cv2.GaussianBlur(acc, (0, 0), 1.0)
    return FloorShadow(float(lo[0]), float(lo[1]), res, acc)
