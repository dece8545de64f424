"""``assys reconstruct``: run perception once and write the pictures.

On the simulated cell (default) or on image files from a real rig (a set of empty-cell frames
for the background and a set with the obstacle, one per camera, plus the rig file). Wiring, so
it lives in :mod:`assys.app`: it may take its pictures from the simulator, which
:mod:`assys.perception` never imports.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

__all__ = ["register", "run", "write_occupancy_pictures"]


def register(subparsers) -> None:
    """Add ``reconstruct`` to the assys CLI."""
    p = subparsers.add_parser(
        "reconstruct", help="reconstruct the obstacle once and write overlay and 3D pictures", description=__doc__
    )
    p.add_argument("--rig", type=Path, help="rig file (default: the simulated cell's rig)")
    p.add_argument("--background", nargs="+", type=Path, metavar="IMAGE", help="empty-cell frames, one per camera")
    p.add_argument("--images", nargs="+", type=Path, metavar="IMAGE", help="frames with the obstacle, one per camera")
    p.add_argument("--seed", type=int, default=1, help="simulated scene seed (when no images are given)")
    p.add_argument("--out", type=Path, default=Path("out/reconstruct"))
    p.set_defaults(func=run)


def _read(paths):
    import cv2

    frames = []
    for path in paths:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"cannot read image {path}")
        frames.append(img)
    return frames


def write_occupancy_pictures(out: Path, frames, rig, detector, watch, result, truth=None) -> list:
    """Write the occupancy pictures beside the others; return their paths.

    ``occupancy.png``: occupied voxels from above and from two sides with the obstacles' boxes
    (green; the true box dashed when simulated); ``occupancy_views.png``: the voxels and boxes
    projected over each camera image, shadow and unknown pixels flagged; ``coverage.png``: per
    height band where fewer than two / no cameras see the guarded volume.
    """
    import cv2

    from ..perception.occupancy_views import coverage_map, occupancy_over_views, occupancy_views

    written = []
    truth_boxes = [truth] if truth is not None else []
    occ = getattr(watch, "occupancy", None)
    if occ is not None:
        obstacles = list(getattr(result, "obstacles", None) or [c.box for c in occ.clusters])
        precise = list(getattr(result, "precise", None) or [False] * len(obstacles))
        n_precise = sum(bool(p) for p in precise)
        title = (
            f"{len(obstacles)} obstacle(s), {n_precise} precise box(es); "
            f"{len(occ.clusters)} cluster(s) of occupied voxels"
        )
        picture = occupancy_views(
            occ.grid,
            occ.origin_mm,
            occ.voxel_mm,
            obstacles,
            evidence=occ.evidence,
            truth=truth_boxes,
            cameras=rig.cameras,
            title=title,
        )
        path = out / "occupancy.png"
        cv2.imwrite(str(path), picture.image)
        written.append(path)
        labels = list(getattr(watch, "labels", None) or [None] * len(frames))
        over = occupancy_over_views(
            frames, rig.cameras, occ.grid, occ.origin_mm, occ.voxel_mm, obstacles, labels=labels, evidence=occ.evidence
        )
        path = out / "occupancy_views.png"
        cv2.imwrite(str(path), over)
        written.append(path)
    grid = getattr(getattr(detector, "watcher", None), "occupancy", None)
    if grid is not None and hasattr(grid, "coverage"):
        below = grid.coverage_summary()[-1]
        picture = coverage_map(
            grid.coverage,
            grid.origin_mm,
            grid.voxel_mm,
            cameras=rig.cameras,
            title=f"camera coverage of the guarded volume: {100 * below.fraction_below_two:.1f} % "
            f"seen by fewer than two cameras, {100 * below.fraction_blind:.1f} % by none",
        )
        path = out / "coverage.png"
        cv2.imwrite(str(path), picture.image)
        written.append(path)
    return written


def run(args: argparse.Namespace) -> int:
    import cv2

    from ..geometry import CameraRig
    from ..perception import ObstacleDetector, PerceptionConfig
    from ..perception.overlay import draw_reconstruction, plot_reconstruction_3d

    truth = None
    if args.images:
        if not (args.rig and args.background):
            raise ValueError("--images needs --rig and --background")
        rig = CameraRig.load(args.rig)
        background, frames = _read(args.background), _read(args.images)
        if len(background) != len(rig) or len(frames) != len(rig):
            raise ValueError(f"give one --background and one --images file per camera ({len(rig)})")
    else:
        from ..sim import Renderer, RenderOptions, default_rig, random_scene

        rig = CameraRig.load(args.rig) if args.rig else default_rig()
        scene = random_scene(np.random.default_rng(args.seed), n_clutter=2)
        renderer = Renderer(rig.cameras, RenderOptions(jpeg_quality=70), seed=args.seed)
        background = renderer.render_all(scene.with_obstacle(None))
        frames = renderer.render_all(scene)
        truth = scene.obstacle
    detector = ObstacleDetector(rig, PerceptionConfig(background_frames=1))
    detector.watch(background)
    watch = detector.watch(frames)
    result = detector.reconstruct(frames)
    args.out.mkdir(parents=True, exist_ok=True)
    views = args.out / "views.png"
    cv2.imwrite(str(views), draw_reconstruction(frames, rig, result, watch))
    plot = plot_reconstruction_3d(result, rig, args.out / "box3d.png", truth)
    pictures = [views, plot] + write_occupancy_pictures(args.out, frames, rig, detector, watch, result, truth)
    summary = {
        "ok": result.ok,
        "reason": result.reason,
        "box": result.box.to_dict() if result.box else None,
        "timings_ms": result.timings_ms,
    }
    if truth is not None:
        summary["truth"] = truth.to_dict()
    print(json.dumps(summary, indent=2))
    print("pictures: " + " ".join(str(p) for p in pictures))
    return 0 if result.ok else 1
