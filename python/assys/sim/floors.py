"""Floors of the simulated cell: today's tiled concrete, stone/asphalt-like and light epoxy
surfaces, and painted safety lines (white, yellow, yellow/black hazard stripes).

A floor is drawn as a world-anchored texture (``texel_mm`` per texel, texel (0, 0) at world
``(x0_mm, y0_mm)``); the tiled floor reproduces the legacy renderer's wrapped texture texel for
texel. Painted lines are evaluated per camera pixel at the pixel's exact floor point (distance
to the strip, anti-aliased over the pixel's footprint), so they sit at exact world positions
and cost no new texture per scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["PaintedLine", "Floor", "floor_texture", "paint_lines", "HAZARD_YELLOW_BGR", "PAINT_WHITE_BGR"]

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
        out += amp * big[scale : scale + h, scale : scale + w]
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


def paint_lines(img: np.ndarray, hits_xy: np.ndarray, footprint_mm: np.ndarray, lines) -> np.ndarray:
    """Paint ``lines`` onto a camera's floor image, analytically per pixel.

    Parameters
    ----------
    img : float32 (H, W, 3)  the unpainted floor as the camera sees it (modified in place)
    hits_xy : (H, W, 2)  world xy each pixel sees on the floor (NaN: none), mm
    footprint_mm : (H, W)  size of a pixel on the floor, mm (anti-aliasing width)
    lines : sequence of PaintedLine
    """
    if not lines:
        return img
    detail = img.mean(axis=2)
    mean = float(np.nanmean(detail)) if detail.size else 1.0
    wear = 0.88 + 0.12 * detail / max(mean, 1.0)  # worn paint: the floor's structure shows through
    fx, fy = hits_xy[..., 0], hits_xy[..., 1]
    fp = np.maximum(footprint_mm, 0.5)
    for line in lines:
        p0 = np.array(line.p0_mm)
        p1 = np.array(line.p1_mm)
        d = p1 - p0
        length = float(np.linalg.norm(d))
        if length <= 0:
            continue
        d /= length
        wx, wy = fx - p0[0], fy - p0[1]
        s_al = wx * d[0] + wy * d[1]
        t_ac = -wx * d[1] + wy * d[0]
        # signed distance outside the strip (negative inside), box-filtered over the pixel
        out = np.maximum(np.abs(t_ac) - line.width_mm / 2.0, np.maximum(-s_al, s_al - length))
        with np.errstate(invalid="ignore"):
            alpha = np.clip(0.5 - out / fp, 0.0, 1.0)
        alpha[~np.isfinite(alpha)] = 0.0
        if not alpha.any():
            continue
        if line.style == "hazard":
            phase = (s_al + t_ac) / line.period_mm
            k = line.period_mm / (2 * np.pi * fp * np.sqrt(2.0))
            w_y = np.clip(0.5 + k * np.cos(2 * np.pi * phase), 0.0, 1.0)[..., None]
            w_y[~np.isfinite(w_y)] = 0.0
            paint = w_y * np.array(HAZARD_YELLOW_BGR, np.float32) + (1 - w_y) * np.array(HAZARD_BLACK_BGR, np.float32)
        else:
            colour = PAINT_WHITE_BGR if line.style == "white" else HAZARD_YELLOW_BGR
            paint = np.broadcast_to(np.array(colour, np.float32), img.shape)
        paint = paint * wear[..., None]
        a = alpha[..., None].astype(np.float32)
        img += a * (paint - img)
    return img


def floor_texture(floor: Floor, seed: int, x0_mm: float, y0_mm: float, nx: int, ny: int, texel_mm: float = 4.0):
    """The unpainted floor as a world-anchored BGR texture (paint: :func:`paint_lines`).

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
    return np.clip(base + 0.5, 0, 255).astype(np.uint8), np.clip(mean, 0, 255)
