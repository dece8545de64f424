"""A picture of every simulator effect (issue 12 part 5), one panel each, for a person to check.

    python -m assys.sim.gallery [out/sim_gallery.png] [--view 0] [--scale 0.5]

Panels: the legacy scene, materials (tape, label, cardboard; floor grey, dark, white, blue),
cylinder test pieces, non-box obstacles, floors with paint, hard / soft / two-light shadows, a
shadow thrown in from outside the cell, an exposure field, jitter (difference to the unshaken
frame, x8) and the exact truth masks (obstacles red, outside things blue, cast shadows green).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from ..box import Box
from .cell import default_rig
from .floors import Floor, PaintedLine
from .lighting import Exposure, Light, Lighting
from .materials import BLUE_BGR, DARK_BGR, FLOOR_GREY, WHITE_BGR, Label, Tape, cardboard_box, flat
from .renderer import Renderer, RenderOptions
from .scene import CellScene
from .shapes import Obstacle, cylinder_obstacle, l_shape, person, prism_obstacle, shelf, table

__all__ = ["gallery_scenes", "render_gallery", "main"]

_LAMP = Lighting((Light((1300.0, -700.0, 3000.0)),), 0.9)


def gallery_scenes() -> list[tuple[str, CellScene]]:
    """(title, scene) for each panel."""
    box = Box.on_floor(950, 120, (320, 260, 380), 20.0)
    taped = cardboard_box(3, Tape(55.0), (Label((60.0, 60.0), (100.0, 70.0), 8.0, seed=3),))
    colours = CellScene(
        obstacles=(
            Obstacle((Box.on_floor(700, -250, (280, 280, 350), 10.0),), (flat(FLOOR_GREY),), "box"),
            Obstacle((Box.on_floor(1150, -250, (280, 280, 350), -15.0),), (flat(DARK_BGR),), "box"),
            Obstacle((Box.on_floor(700, 300, (280, 280, 350), 30.0),), (flat(WHITE_BGR),), "box"),
            Obstacle((Box.on_floor(1150, 300, (280, 280, 350), 0.0),), (flat(BLUE_BGR),), "box"),
        )
    )
    pieces = CellScene(
        obstacles=(
            cylinder_obstacle(650, -400, 70, 1800, flat(FLOOR_GREY)),
            cylinder_obstacle(1100, -350, 200, 300, flat(FLOOR_GREY)),
            cylinder_obstacle(700, 350, 200, 1200, flat(DARK_BGR)),
            cylinder_obstacle(1200, 300, 70, 900, flat(WHITE_BGR)),
        )
    )
    shapes = CellScene(
        obstacles=(
            l_shape(650, -350, 30.0, material=flat((60, 140, 200))),
            table(1100, 350, -10.0, (900.0, 550.0), 750.0, material=flat((150, 170, 180)), leg_material=flat(DARK_BGR)),
            person(1150, -300, 150.0, 1750.0, flat((140, 90, 40)), flat((120, 150, 200)), arms_out=0.4),
            prism_obstacle([[550, 250], [750, 180], [820, 380], [640, 470]], 500.0, flat((80, 80, 160))),
        )
    )
    lines = (
        PaintedLine((0.0, -550.0), (2000.0, -550.0), 100.0, "hazard"),
        PaintedLine((1350.0, -1500.0), (1350.0, 1500.0), 70.0, "white"),
        PaintedLine((0.0, 500.0), (2000.0, 500.0), 60.0, "yellow"),
    )
    light_floor = CellScene(
        obstacle=Box.on_floor(900, 0, (300, 300, 400), 15.0), obstacle_material=flat(WHITE_BGR), floor=Floor("light")
    )
    area = Lighting((Light((1300.0, -700.0, 2900.0), 1.0, (800.0, 800.0)),), 0.9)
    two = Lighting((Light((1400.0, -800.0, 3000.0), 0.8), Light((300.0, 900.0, 3200.0), 0.6, (500.0, 500.0))), 0.9)
    outside_lamp = Lighting((Light((3300.0, 200.0, 3000.0), 1.1), Light((900.0, 0.0, 3500.0), 0.3)), 1.0)
    field = Exposure(
        1.15,
        (0.95, 1.0, 1.06),
        ((0.12, -0.08, -0.1, 0.05, -0.08), (0.10, -0.06, -0.1, 0.04, -0.06), (0.05, -0.02, -0.1, 0.02, -0.05)),
    )
    return [
        ("legacy scene (polygon renderer)", CellScene(obstacle=box)),
        ("cardboard, tape, label", CellScene(obstacle=box, obstacle_material=taped)),
        ("floor grey / dark / white / blue", colours),
        ("test pieces 70 & 200 mm", pieces),
        ("L-shape, table, person, prism", shapes),
        ("stone floor, painted lines", CellScene(obstacle=box, obstacle_material=taped, floor=Floor("stone", lines))),
        ("asphalt floor", CellScene(obstacle=box, obstacle_material=flat(DARK_BGR), floor=Floor("asphalt", lines[:2]))),
        ("white box on light floor", light_floor),
        ("point light: hard shadows", replace(shapes, lighting=_LAMP)),
        ("area light: soft shadows", replace(shapes, lighting=area)),
        ("two lights", replace(pieces, lighting=two)),
        (
            "shadows from outside the cell",
            CellScene(
                outside=(
                    person(2000, 150, 180.0, 1800.0, flat((60, 50, 45))),
                    shelf(1000, 1400, 0.0, (1400.0, 400.0, 2000.0), flat((90, 90, 95))),
                ),
                lighting=outside_lamp,
                floor=Floor("stone"),
            ),
        ),
        ("exposure + white-balance field", CellScene(obstacle=box, obstacle_material=taped, exposure=field)),
    ]


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.rectangle(out, (0, 0), (out.shape[1], 22), (0, 0, 0), -1)
    cv2.putText(out, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def render_gallery(view: int = 0, scale: float = 0.5, seed: int = 1) -> tuple[np.ndarray, list[float]]:
    """The gallery image (BGR) and the render time of each panel, ms."""
    rig = default_rig()
    renderer = Renderer(rig.cameras, RenderOptions(noise_sigma=1.5), seed=seed)
    panels, times = [], []
    scenes = gallery_scenes()
    for title, scene in scenes:
        t0 = time.perf_counter()
        img = renderer.render(scene, view)
        times.append(1000 * (time.perf_counter() - t0))
        panels.append(_label(img, f"{title}  {times[-1]:.0f} ms"))
    # jitter: the difference to the same frame without it, x8
    shaken_scene = replace(scenes[5][1], jitter_px=(0.5, 0.0))
    clean = Renderer(rig.cameras, RenderOptions(noise_sigma=0.0), seed=seed)
    a = clean.render(scenes[5][1], view).astype(np.int16)
    b = clean.render(shaken_scene, view).astype(np.int16)
    panels.append(_label(np.clip(128 + 8 * (b - a), 0, 255).astype(np.uint8), "jitter 0.5 px: difference x8"))
    # truth masks of the outside-shadow and shapes scenes
    for title, scene in (scenes[11], scenes[8]):
        truth = renderer.view_truth(scene, view)
        img = renderer.render(scene, view).astype(np.float32) * 0.6
        img[truth.obstacle] = img[truth.obstacle] * 0.4 + np.array([0, 0, 255]) * 0.6
        img[truth.category == 4] = img[truth.category == 4] * 0.4 + np.array([255, 0, 0]) * 0.6
        img[truth.shadow] = img[truth.shadow] * 0.5 + np.array([0, 255, 0]) * 0.5
        panels.append(_label(np.clip(img, 0, 255).astype(np.uint8), "truth: " + title[:28]))
    h, w = panels[0].shape[:2]
    sw, sh = int(w * scale), int(h * scale)
    small = [cv2.resize(p, (sw, sh), interpolation=cv2.INTER_AREA) if scale != 1 else p for p in panels]
    cols = 4
    rows = -(-len(small) // cols)
    sheet = np.zeros((rows * sh, cols * sw, 3), np.uint8)
    for k, p in enumerate(small):
        r, c = divmod(k, cols)
        sheet[r * sh : (r + 1) * sh, c * sw : (c + 1) * sw] = p
    return sheet, times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m assys.sim.gallery", description=__doc__.splitlines()[0])
    ap.add_argument(
        "out",
        type=Path,
        nargs="?",
        default=Path("out/sim_gallery.png"),
        help="PNG file to write (default out/sim_gallery.png)",
    )
    ap.add_argument("--view", type=int, default=0, help="camera index 0-2")
    ap.add_argument("--scale", type=float, default=0.5, help="panel scale")
    args = ap.parse_args(argv)
    if args.view not in (0, 1, 2):
        print(f"--view must be 0, 1 or 2, got {args.view}", file=sys.stderr)
        return 2
    sheet, times = render_gallery(args.view, args.scale)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), sheet):
        print(f"could not write {args.out}", file=sys.stderr)
        return 1
    print(
        f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]}); render ms per panel (first includes set-up): "
        + ", ".join(f"{t:.0f}" for t in times)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
