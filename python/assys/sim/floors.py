"""Floors of the simulated cell: today's tiled concrete, stone/asphalt-like and light epoxy
surfaces, and painted safety lines (white, yellow, yellow/black hazard stripes).

A floor is drawn as a world-anchored texture (``texel_mm`` per texel, texel (0, 0) at world
``(x0_mm, y0_mm)``), so painted lines sit at exact world positions and every camera sees the
same paint. The tiled floor reproduces the legacy renderer's wrapped texture texel for texel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["PaintedLine", "Floor", "floor_texture", "HAZARD_YELLOW_BGR", "PAINT_WHITE_BGR"]

HAZARD_YELLOW_BGR = (18, 185, 232)
HAZARD_BLACK_BGR = (28, 28, 30)
PAINT_WHITE_BGR = (222, 226, 228)
_KINDS = ("tiles", "stone", "asphalt", "light")
_STYLES = ("white", "yellow", "hazard")


@dataclass(frozen=True)
class PaintedLine:
    """A painted strip on the floor from ``p0_mm`` to ``p1_mm`` (world xy), ``width_mm`` wide.

    style : "white", "yellow" or "hazard" (yellow/black stripes at 45 deg, ``period_mm`` apart)
    """

    p0_mm: tuple
    p1_mm: tuple
    width_mm: float = 100.0
    style: str = "hazard"
    period_mm: float = 120.0

    def __post_init__(self):
        if self.style not in _STYLES:
            raise ValueError(f"PaintedLine style must be one of {_STYLES}, got {self.style!r}")
        if not self.width_mm > 0:
            raise ValueError(f"PaintedLine width must be > 0 mm, got {self.width_mm}")
        object.__setattr__(self, "p0_mm", tuple(float(v) for v in self.p0_mm))
        object.__setattr__(self, "p1_mm", tuple(float(v) for v in self.p1_mm))


@dataclass(frozen=True)
class Floor:
    """What the floor looks like.

    kind : "tiles" (the legacy concrete tiles), "stone" (terrazzo-like aggregate), "asphalt"
        (dark, coarse grain) or "light" (light grey epoxy)
    lines : tuple of PaintedLine
    seed : added to the renderer's seed for this floor's texture
    """

    kind: str = "tiles"
    lines: tuple = ()
    seed: int = 0

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"Floor kind must be one of {_KINDS}, got {self.kind!r}")
        object.__setattr__(self, "lines", tuple(self.lines))


def _noise(rng, shape, scales_amps) -> np.ndarray:
    h, w = shape
    out = np.zeros(shape, np.float32)
    for scale, amp in scales_amps:
        small = rng.normal(0, 1, (h // scale + 3, w // scale + 3)).astype(np.float32)
        big = cv2.resize(small, ((w // scale + 3) * scale, (h // scale + 3) * scale), interpolation=cv2.INTER_CUBIC)
        out += amp * big[scale:scale + h, scale:scale + w]
    return out


def _base(floor: Floor, seed: int, x0_mm: float, y0_mm: float, nx: int, ny: int, texel_mm: float) -> np.ndarray:
    """Unpainted floor, float32 BGR (ny, nx, 3)."""
    if floor.kind == "tiles":
        from .renderer import _floor_texture_cached as _floor_texture

        legacy = _floor_texture(seed)
        n = legacy.shape[0]
        ix = (int(round(x0_mm / texel_mm)) + np.arange(nx)) % n
        iy = (int(round(y0_mm / texel_mm)) + np.arange(ny)) % n
        return legacy[iy][:, ix].astype(np.float32)
    rng = np.random.default_rng(50_000 + seed)
    shape = (ny, nx)
    if floor.kind == "stone":
        grey = 112.0 + _noise(rng, shape, ((96, 10.0), (24, 7.0), (6, 5.0))) + rng.normal(0, 7.0, shape)
        # aggregate: scattered light and dark stones of 1-3 texels
        n_st = int(nx * ny * 0.04)
        ys, xs = rng.integers(0, ny, n_st), rng.integers(0, nx, n_st)
        val = rng.choice([-38.0, -22.0, 26.0, 40.0], n_st)
        stones = np.zeros(shape, np.float32)
        stones[ys, xs] = val
        stones = cv2.GaussianBlur(stones, (0, 0), 0.7) * 2.5
        grey += stones
        tint = np.array([0.97, 1.0, 1.03], np.float32)
        hue = _noise(rng, shape, ((48, 0.02),))
        bgr = grey[..., None] * tint[None, None, :]
        bgr[..., 0] *= 1 - hue
        bgr[..., 2] *= 1 + hue
        return bgr
    if floor.kind == "asphalt":
        grey = 78.0 + _noise(rng, shape, ((128, 6.0), (16, 4.0))) + rng.normal(0, 11.0, shape)
        grey = cv2.GaussianBlur(grey, (0, 0), 0.6)
        return grey[..., None] * np.array([1.0, 1.0, 1.01], np.float32)[None, None, :]
    grey = 186.0 + _noise(rng, shape, ((128, 5.0), (32, 3.0), (8, 2.0))) + rng.normal(0, 2.5, shape)
    return grey[..., None] * np.array([1.0, 0.995, 0.985], np.float32)[None, None, :]


def _paint(img: np.ndarray, line: PaintedLine, x0_mm: float, y0_mm: float, texel_mm: float, rng) -> None:
    p0 = np.array(line.p0_mm)
    p1 = np.array(line.p1_mm)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    if length <= 0:
        return
    d /= length
    nrm = np.array([-d[1], d[0]])
    hw = line.width_mm / 2.0
    quad = np.array([p0 + nrm * hw, p1 + nrm * hw, p1 - nrm * hw, p0 - nrm * hw])
    q = (quad - [x0_mm, y0_mm]) / texel_mm
    lo = np.maximum(np.floor(q.min(axis=0)).astype(int) - 2, 0)
    hi = np.minimum(np.ceil(q.max(axis=0)).astype(int) + 3, [img.shape[1], img.shape[0]])
    if np.any(hi <= lo):
        return
    mask = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
    cv2.fillConvexPoly(mask, np.round((q - lo) * 16).astype(np.int32), 255, cv2.LINE_AA, shift=4)
    alpha = mask.astype(np.float32) / 255.0
    roi = img[lo[1]:hi[1], lo[0]:hi[0]]
    if line.style == "hazard":
        yy, xx = np.mgrid[lo[1]:hi[1], lo[0]:hi[0]].astype(np.float32)
        wx, wy = xx * texel_mm + x0_mm - p0[0], yy * texel_mm + y0_mm - p0[1]
        s = wx * d[0] + wy * d[1]
        t = wx * nrm[0] + wy * nrm[1]
        phase = (s + t) / line.period_mm
        k = line.period_mm / (2 * np.pi * texel_mm * np.sqrt(2.0))
        w_yellow = np.clip(0.5 + k * np.cos(2 * np.pi * phase), 0.0, 1.0)[..., None]
        paint = w_yellow * np.array(HAZARD_YELLOW_BGR, np.float32) + (1 - w_yellow) * np.array(HAZARD_BLACK_BGR, np.float32)
    else:
        colour = PAINT_WHITE_BGR if line.style == "white" else HAZARD_YELLOW_BGR
        paint = np.broadcast_to(np.array(colour, np.float32), roi.shape).copy()
    # worn paint: the concrete's structure shows through faintly
    detail = roi.mean(axis=2, keepdims=True)
    detail = detail / max(float(detail.mean()), 1.0)
    paint = paint * (0.88 + 0.12 * detail) * (1.0 + 0.03 * rng.normal(0, 1, roi.shape[:2])[..., None])
    roi += alpha[..., None] * (paint - roi)


def floor_texture(floor: Floor, seed: int, x0_mm: float, y0_mm: float, nx: int, ny: int, texel_mm: float = 4.0):
    """The floor as a world-anchored BGR texture.

    Returns
    -------
    texture : ndarray uint8 (ny, nx, 3); texel (j, i) is the floor at world
        ``(x0_mm + i * texel_mm, y0_mm + j * texel_mm)``
    mean_bgr : ndarray (3,) float, the unpainted floor's mean colour (what FLOOR_GREY means)
    """
    base = _base(floor, seed + floor.seed, x0_mm, y0_mm, nx, ny, texel_mm)
    if floor.kind == "tiles":
        from .renderer import _floor_texture_cached as _floor_texture

        mean = _floor_texture(seed + floor.seed).reshape(-1, 3).mean(axis=0)
    else:
        mean = base.reshape(-1, 3).mean(axis=0)
    rng = np.random.default_rng(60_000 + seed + floor.seed)
    for line in floor.lines:
        _paint(base, line, x0_mm, y0_mm, texel_mm, rng)
    return np.clip(base + 0.5, 0, 255).astype(np.uint8), np.clip(mean, 0, 255)
