"""Synthetic frame sources with exact ground truth, for tests and benchmarks.

Owns :class:`MovingSquare`: a textured background with a white square moving on a circle. The
square's centre at any time is known exactly (:meth:`MovingSquare.center_px`), so a test can check
that a decoded frame shows the scene at the time the server stamped on it.
"""

from __future__ import annotations

import math
from typing import Tuple

import cv2
import numpy as np

__all__ = ["MovingSquare"]


class MovingSquare:
    """A frame source ``(t_monotonic_s) -> BGR uint8 image`` with a known moving square.

    Parameters
    ----------
    width, height : int
        Picture size, pixels.
    side_px : int
        Edge length of the square, pixels.
    period_s : float
        Time for one turn of the circle, s.
    phase : float
        Starting angle offset, turns (0..1); gives each camera of a rig its own view.
    seed : int
        Seed of the background texture (fixed, so JPEG sizes are realistic and repeatable).
    """

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        side_px: int = 60,
        period_s: float = 4.0,
        phase: float = 0.0,
        seed: int = 0,
    ):
        if width < 4 * side_px or height < 4 * side_px or side_px < 4:
            raise ValueError(f"picture {width}x{height} too small for a {side_px} px square")
        if period_s <= 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.width, self.height, self.side_px = int(width), int(height), int(side_px)
        self.period_s, self.phase = float(period_s), float(phase)
        rng = np.random.default_rng(seed)
        # Blurred noise compresses like a real scene (tens of kB at 640x480), unlike a flat fill.
        noise = rng.integers(0, 256, size=(self.height, self.width, 3), dtype=np.uint8)
        texture = cv2.GaussianBlur(noise, (0, 0), 1.5)
        self._background = (texture // 3 + 40).astype(np.uint8)
        self._radius = min(self.width, self.height) / 2 - side_px

    def center_px(self, t: float) -> Tuple[float, float]:
        """Exact centre (x right, y down) of the square at time ``t``, pixels."""
        angle = 2.0 * math.pi * (t / self.period_s + self.phase)
        return (self.width / 2 + self._radius * math.cos(angle), self.height / 2 + self._radius * math.sin(angle))

    def frame(self, t: float) -> np.ndarray:
        """Render the scene at time ``t``; shape (height, width, 3), uint8, BGR."""
        image = self._background.copy()
        cx, cy = self.center_px(t)
        half = self.side_px / 2
        # Sub-pixel-free square: integer corners round the exact centre; error <= 0.5 px.
        x0, y0 = int(round(cx - half)), int(round(cy - half))
        image[y0 : y0 + self.side_px, x0 : x0 + self.side_px] = 255
        return image

    __call__ = frame
