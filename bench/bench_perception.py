"""Perception timings on simulated triplets (640x480, JPEG 70, noise, clutter).

Prints medians (ms) of: watching one frame set (3 cameras), the full reconstruction from a
triplet and its steps; baselines measured in the same run: a bare background difference of
one full frame (cvtColor + absdiff + threshold, the least any watcher does) and
cv2.goodFeaturesToTrack in the same three corner windows. The chapter's figures (Table 1) are
printed beside ours. Run: .venv/bin/python bench/bench_perception.py [n_scenes]
"""

from __future__ import annotations

import sys
import time

import cv2
import numpy as np

from assys.perception import ObstacleDetector, PerceptionConfig
from assys.sim import Renderer, RenderOptions, default_rig, random_scene

CHAPTER_MS = {
    "detect moving object": 220.0,
    "corner detection (3 images)": 2500.0,
    "pixel correspondence": 16.0,
    "3D reconstruction": 16.0,
}


def main(n_scenes: int = 20) -> None:
    rig = default_rig()
    renderer = Renderer(rig.cameras, RenderOptions(noise_sigma=2.0, jpeg_quality=70), seed=3)
    rng = np.random.default_rng(11)
    config = PerceptionConfig(background_frames=1)
    watch_ms, total_ms, steps, base_watch_ms, gftt_ms, ok = [], [], {}, [], [], 0
    for _ in range(n_scenes):
        scene = random_scene(rng, n_clutter=2)
        detector = ObstacleDetector(rig, config)
        empty = renderer.render_all(scene.with_obstacle(None))
        detector.watch(empty)
        frames = renderer.render_all(scene)
        for _ in range(5):
            t0 = time.perf_counter()
            detector.watch(frames)
            watch_ms.append((time.perf_counter() - t0) * 1e3)
            t0 = time.perf_counter()
            for f, e in zip(frames, empty):
                d = cv2.absdiff(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), cv2.cvtColor(e, cv2.COLOR_BGR2GRAY))
                cv2.threshold(d, 28, 255, cv2.THRESH_BINARY)
            base_watch_ms.append((time.perf_counter() - t0) * 1e3)
        for _ in range(3):
            rec = detector.reconstruct(frames)
            total_ms.append(rec.timings_ms["total"])
            for k, v in rec.timings_ms.items():
                steps.setdefault(k, []).append(v)
            t0 = time.perf_counter()
            for f, (x, y, w, h) in zip(frames, rec.rois):
                cv2.goodFeaturesToTrack(cv2.cvtColor(f[y : y + h, x : x + w], cv2.COLOR_BGR2GRAY), 50, 0.01, 5)
            gftt_ms.append((time.perf_counter() - t0) * 1e3)
        ok += rec.ok
    med = lambda a: float(np.median(a))
    print(f"scenes: {n_scenes}, boxes found: {ok}")
    print(f"{'step':40s} {'assys ms':>9s} {'baseline ms':>12s} {'ratio':>7s} {'chapter ms':>11s}")
    print(
        f"{'watch, 3 cameras':40s} {med(watch_ms):9.2f} {med(base_watch_ms):12.2f} "
        f"{med(watch_ms) / med(base_watch_ms):7.2f} {CHAPTER_MS['detect moving object']:11.0f}"
    )
    print(f"{'  per camera':40s} {med(watch_ms) / 3:9.2f}")
    print(
        f"{'corners (3 windows, CSS)':40s} {med(steps['corners']):9.2f} {med(gftt_ms):12.2f} "
        f"{med(steps['corners']) / med(gftt_ms):7.2f} {CHAPTER_MS['corner detection (3 images)']:11.0f}"
    )
    print(f"{'matching':40s} {med(steps['matching']):9.2f} {'':12s} {'':7s} {CHAPTER_MS['pixel correspondence']:11.0f}")
    print(
        f"{'triangulation + gates':40s} {med(steps['triangulation']):9.2f} {'':12s} {'':7s} "
        f"{CHAPTER_MS['3D reconstruction']:11.0f}"
    )
    print(f"{'box fit + refinement + checks':40s} {med(steps['fit']):9.2f}")
    chapter_total = sum(CHAPTER_MS.values()) - CHAPTER_MS["detect moving object"]
    print(f"{'full reconstruction from a triplet':40s} {med(total_ms):9.2f} {'':12s} {'':7s} {chapter_total:11.0f}")
    print(f"speed-up of the reconstruction over the chapter: {chapter_total / med(total_ms):.0f}x")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
