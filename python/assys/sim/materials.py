"""Surface materials of simulated solids: flat colours, cardboard, packing tape, printed labels.

A colour is the surface's albedo as BGR grey levels: what the camera shows under the nominal
light (floor illumination at the workspace centre, exposure 1). :data:`FLOOR_GREY` is resolved
when rendering to the mean colour of the scene's floor texture, so an obstacle "in the floor's
own grey" is exactly that. Decals (tape, labels) sit on box faces, in the box frame: a tape
strip runs along the box's x axis across the top and down both x-end faces; labels lie on the
top face.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

__all__ = [
    "FLOOR_GREY",
    "DARK_BGR",
    "WHITE_BGR",
    "LIGHT_GREY_BGR",
    "BLUE_BGR",
    "CARDBOARD_BGR",
    "TAPE_BGR",
    "FOAM_BGR",
    "Tape",
    "Label",
    "Material",
    "flat",
    "cardboard_box",
    "albedo",
]

FLOOR_GREY = "floor"  # resolved at render time to the floor texture's mean BGR
DARK_BGR = (22, 22, 25)  # near-black plastic
WHITE_BGR = (238, 240, 242)
LIGHT_GREY_BGR = (196, 198, 200)
BLUE_BGR = (165, 85, 35)
CARDBOARD_BGR = (88, 132, 172)  # brown corrugated board
TAPE_BGR = (104, 152, 196)  # brown packing tape: a little lighter and more saturated than the board
FOAM_BGR = (95, 190, 235)  # the chapter's foam block (same as scene.FOAM_BGR)
LABEL_BGR = (236, 238, 238)
INK_BGR = (35, 32, 30)


@dataclass(frozen=True)
class Tape:
    """A strip of packing tape along the box's x axis, ``offset_mm`` off-centre in y, across the
    top and ``down_sides_mm`` down both x-end faces."""

    width_mm: float = 48.0
    color_bgr: tuple = TAPE_BGR
    offset_mm: float = 0.0
    down_sides_mm: float = 70.0


@dataclass(frozen=True)
class Label:
    """A printed label on the top face: a light rectangle with text-like marks and a bar code.

    ``center_mm`` is in the box frame's (x, y), ``size_mm`` is (along its own x, along y)."""

    center_mm: tuple = (0.0, 0.0)
    size_mm: tuple = (100.0, 70.0)
    angle_deg: float = 0.0
    color_bgr: tuple = LABEL_BGR
    ink_bgr: tuple = INK_BGR
    seed: int = 0


@dataclass(frozen=True)
class Material:
    """How a surface looks.

    color_bgr : BGR tuple 0-255 or :data:`FLOOR_GREY`
    texture : "flat" or "cardboard" (blotches and faint flutes, multiplicative)
    texture_amplitude : relative strength of the texture (0.06 = +-6 % typical)
    tape : Tape or None (boxes only)
    labels : tuple of Label (boxes only, top face)
    seed : decorrelates textures of different objects
    """

    color_bgr: object = FOAM_BGR
    texture: str = "flat"
    texture_amplitude: float = 0.0
    tape: Tape | None = None
    labels: tuple = ()
    seed: int = 0

    def __post_init__(self):
        if self.texture not in ("flat", "cardboard"):
            raise ValueError(f"Material texture must be 'flat' or 'cardboard', got {self.texture!r}")
        if not (self.color_bgr == FLOOR_GREY or (len(self.color_bgr) == 3)):
            raise ValueError(f"Material colour must be 3 BGR values or FLOOR_GREY, got {self.color_bgr!r}")
        object.__setattr__(self, "labels", tuple(self.labels))


def flat(color_bgr) -> Material:
    """A plain surface of one colour."""
    return Material(color_bgr=color_bgr)


def cardboard_box(seed: int = 0, tape: Tape | None = Tape(), labels=(), color_bgr=CARDBOARD_BGR) -> Material:
    """Brown corrugated cardboard, by default with a tape strip across the top."""
    return Material(
        color_bgr=color_bgr, texture="cardboard", texture_amplitude=0.07, tape=tape, labels=tuple(labels), seed=seed
    )


@lru_cache(maxsize=8)
def _cardboard_texture(seed: int) -> np.ndarray:
    """A 512 x 512 relative-brightness field (1 mm per texel, wraps): blotches, fibres and faint
    flutes every 8 mm; mean 0, about unit standard deviation."""
    rng = np.random.default_rng(7000 + seed)
    n = 512
    field = np.zeros((n, n), np.float32)
    for scale, amp in ((64, 1.0), (16, 0.6), (4, 0.35)):
        small = rng.normal(0, 1, (n // scale, n // scale)).astype(np.float32)
        big = cv2.resize(np.tile(small, (3, 3)), (3 * n, 3 * n), interpolation=cv2.INTER_CUBIC)[n : 2 * n, n : 2 * n]
        field += amp * big
    field += 0.25 * rng.normal(0, 1, (n, n)).astype(np.float32)
    yy = np.arange(n, dtype=np.float32)[:, None]
    field += 0.35 * np.cos(2 * np.pi * yy / 8.0)
    field -= field.mean()
    field /= field.std()
    return field


@lru_cache(maxsize=64)
def _label_raster(label: Label) -> np.ndarray:
    """The label as a 2 px/mm BGR float image (rows along the label's y)."""
    ppm = 2.0
    w, h = (max(4, int(round(s * ppm))) for s in label.size_mm)
    img = np.empty((h, w, 3), np.float32)
    img[:] = label.color_bgr
    rng = np.random.default_rng(9100 + label.seed)
    ink = np.asarray(label.ink_bgr, np.float32)
    margin = int(0.1 * min(w, h)) + 2
    # bar code in the lower quarter
    bar_top = int(h * 0.72)
    x = margin
    while x < w - margin:
        bw = int(rng.integers(1, 4))
        if rng.random() < 0.55:
            img[bar_top : h - margin, x : min(x + bw, w - margin)] = ink
        x += bw + int(rng.integers(1, 3))
    # text lines: words of glyph-sized blocks
    line_h, pitch = max(3, int(4.0 * ppm)), max(5, int(7.0 * ppm))
    y = margin
    while y + line_h < bar_top - 2:
        x = margin
        while x < w - margin:
            word = int(rng.integers(3, 12))
            for _ in range(word):
                gw = int(rng.integers(2, 5))
                if x + gw > w - margin:
                    break
                top = y + int(rng.integers(0, 2))
                img[top : y + line_h, x : x + gw] = ink
                x += gw + 1
            x += int(rng.integers(4, 8))
        y += pitch
    return img


def _sample_raster(raster: np.ndarray, px: np.ndarray, py: np.ndarray, wrap: bool) -> np.ndarray:
    n = len(px)
    cols = 1024
    rows = max(1, -(-n // cols))
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n], my[:n] = px, py  # remap wants maps under 32767 rows: lay the samples out in rows
    border = cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE
    out = cv2.remap(raster, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LINEAR, borderMode=border)
    return out.reshape(rows * cols, -1)[:n]


def albedo(
    material: Material, floor_bgr: np.ndarray, uv_mm: np.ndarray, face: np.ndarray, prim, part_index: int = 0
) -> np.ndarray:
    """Surface colour (N, 3) float32, BGR, at surface coordinates ``uv_mm`` (N, 2) on ``face``.

    ``prim`` is the primitive (decals apply to boxes only), ``floor_bgr`` the colour that
    :data:`FLOOR_GREY` stands for."""
    from ..box import Box

    n = len(uv_mm)
    base = np.asarray(floor_bgr if material.color_bgr == FLOOR_GREY else material.color_bgr, np.float32)
    col = np.broadcast_to(base, (n, 3)).copy()
    if n == 0:
        return col
    f = face.astype(int)
    if material.texture == "cardboard" and material.texture_amplitude > 0:
        tex = _cardboard_texture(material.seed % 8)
        off = 97.0 * f + 31.0 * part_index + 13.0 * material.seed
        rel = _sample_raster(tex, uv_mm[:, 0] + off, uv_mm[:, 1] + 0.5 * off, wrap=True)[:, 0]
        col *= (1.0 + material.texture_amplitude * rel)[:, None]
    if isinstance(prim, Box):
        hx, hy, hz = prim.size_mm / 2.0
        if material.tape is not None:
            tp = material.tape
            # uv of the top face is (x, y); of the +-x faces (y, z): the strip is |y - offset| < w/2.
            across = np.where(f <= 1, uv_mm[:, 1], uv_mm[:, 0])
            in_strip = np.abs(across - tp.offset_mm) < tp.width_mm / 2.0
            on_face = (f == 1) | (((f == 3) | (f == 5)) & (uv_mm[:, 1] > hz - tp.down_sides_mm))
            m = in_strip & on_face
            if m.any():
                tcol = np.asarray(tp.color_bgr, np.float32)
                if material.texture == "cardboard":
                    # tape is smooth: only a trace of the board shows through
                    col[m] = tcol * (0.75 + 0.25 * col[m] / np.maximum(base, 1.0))
                else:
                    col[m] = tcol
        for label in material.labels:
            top = f == 1
            if not top.any():
                continue
            a = np.radians(label.angle_deg)
            d = uv_mm[top] - np.asarray(label.center_mm, float)
            lx = d[:, 0] * np.cos(a) + d[:, 1] * np.sin(a)
            ly = -d[:, 0] * np.sin(a) + d[:, 1] * np.cos(a)
            w, h = label.size_mm
            inside = (np.abs(lx) < w / 2.0) & (np.abs(ly) < h / 2.0)
            if not inside.any():
                continue
            raster = _label_raster(label)
            ppm = raster.shape[1] / w
            vals = _sample_raster(
                raster, (lx[inside] + w / 2.0) * ppm - 0.5, (ly[inside] + h / 2.0) * ppm - 0.5, wrap=False
            )
            idx = np.flatnonzero(top)[inside]
            col[idx] = vals
    return col
