"""Loader for the Oxford VGG "Model House" data in ../shared/data/vgg-model-house (tests only)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from conftest import shared_data

IMAGE_SIZE = (768, 576)


@dataclass
class House:
    folder: Path
    projections: list  # 10 arrays (3, 4)
    points3d: np.ndarray  # (672, 3)
    corners: list  # per view (n_i, 2)
    nview: np.ndarray  # (672, 10) int, -1 = not seen

    def image_path(self, view: int) -> Path:
        return self.folder / "images" / f"house.{view:03d}.pgm"

    def matched_pixels(self, views) -> list:
        """Per view an (N, 2) array of the published corner of every 3D point, NaN if unseen."""
        out = []
        for v in views:
            px = np.full((len(self.nview), 2), np.nan)
            seen = self.nview[:, v] >= 0
            px[seen] = self.corners[v][self.nview[seen, v]]
            out.append(px)
        return out


def load_house() -> House:
    folder = shared_data("vgg-model-house")
    projections = [np.loadtxt(folder / "3D" / f"house.{v:03d}.P") for v in range(10)]
    points3d = np.loadtxt(folder / "3D" / "house.p3d")
    corners = [np.loadtxt(folder / "correspondences" / f"house.{v:03d}.corners") for v in range(10)]
    rows = []
    for line in (folder / "correspondences" / "house.nview-corners").read_text().splitlines():
        if line.strip():
            rows.append([-1 if tok == "*" else int(tok) for tok in line.split()])
    return House(folder, projections, points3d, corners, np.array(rows))
