"""Benchmark of change detection (assys.perception.change) from Python, with baselines in the
same process: plain cv2.absdiff + threshold, and the colour background subtraction that
perception/watching.py runs today (global median gain, absdiff, max over channels, threshold),
both at full resolution. Frames: the simulator's three 640x480 views with a floor-grey box,
an exposure field and a 0.4 px shift. Also: adapt(), and two threads classifying at once
(the GIL is released in C++, so two cores give up to 2x).

Run: .venv/bin/python bench/bench_change.py [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import threading
import time

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from timing import median_seconds  # noqa: E402

from assys.box import Box  # noqa: E402
from assys.perception.change import FOREGROUND, ChangeDetector  # noqa: E402
from assys.sim import CellScene, Renderer, RenderOptions, default_rig  # noqa: E402


def frames():
    cameras = default_rig().cameras
    cameras = list(cameras.values()) if isinstance(cameras, dict) else list(cameras)
    renderer = Renderer(cameras, RenderOptions(noise_sigma=2.0), seed=3)
    empty = [renderer.render_all(CellScene()) for _ in range(8)]
    scene = CellScene(
        obstacle=Box.on_floor(900.0, 50.0, (200.0, 200.0, 500.0), 25.0), obstacle_color_bgr=(100, 105, 109)
    )
    views = renderer.render_all(scene)
    h, w = views[0].shape[:2]
    xx = np.linspace(-0.5, 0.5, w, dtype=np.float32)[None, :, None]
    gain = np.array([1.1, 1.15, 1.05], np.float32) * (1.0 + 0.15 * xx)
    m = np.float32([[1, 0, 0.4], [0, 1, -0.3]])
    test = [
        np.clip(cv2.warpAffine(v.astype(np.float32) * gain, m, (w, h), borderMode=cv2.BORDER_REFLECT), 0, 255).astype(
            np.uint8
        )
        for v in views
    ]
    return [[e[i] for e in empty] for i in range(3)], test


def baseline_absdiff(frame, bg8):
    grey = cv2.cvtColor(cv2.absdiff(frame, bg8), cv2.COLOR_BGR2GRAY)
    return cv2.threshold(grey, 28, 1, cv2.THRESH_BINARY)[1]


def baseline_watcher(frame, bg):
    sparse = frame[::4, ::4].astype(np.float32)
    gain = float(np.median(sparse / np.maximum(bg[::4, ::4], 1.0)))
    diff = cv2.absdiff(frame, cv2.convertScaleAbs(bg, alpha=gain))
    b, g, r = cv2.split(diff)
    return cv2.threshold(cv2.max(cv2.max(b, g), r), 28, 1, cv2.THRESH_BINARY)[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200)
    args = parser.parse_args()
    learn, test = frames()
    dets = []
    for cam in range(3):
        det = ChangeDetector(test[cam].shape[:2])
        for f in learn[cam]:
            det.learn(f)
        dets.append(det)
    bgs = [np.mean([f.astype(np.float32) for f in learn[cam]], axis=0) for cam in range(3)]
    bg8s = [b.astype(np.uint8) for b in bgs]

    t_change = median_seconds(lambda: [dets[c].classify(test[c]) for c in range(3)], args.repeat) / 3
    t_absdiff = median_seconds(lambda: [baseline_absdiff(test[c], bg8s[c]) for c in range(3)], args.repeat) / 3
    t_watch = median_seconds(lambda: [baseline_watcher(test[c], bgs[c]) for c in range(3)], args.repeat) / 3
    results = [dets[c].classify(test[c]) for c in range(3)]
    t_adapt = (
        median_seconds(lambda: [dets[c].adapt(test[c], results[c].labels) for c in range(3)], max(20, args.repeat // 4))
        / 3
    )
    cpp_total = float(np.median([r.timings_ms["total"] for r in results]))

    # Two threads, each classifying its own camera: wall time of 2 x N frames vs one thread.
    n = max(20, args.repeat // 2)

    def run(cam):
        for _ in range(n):
            dets[cam].classify(test[cam])

    t0 = time.perf_counter()
    run(0)
    run(1)
    serial = time.perf_counter() - t0
    threads = [threading.Thread(target=run, args=(c,)) for c in (0, 1)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    parallel = time.perf_counter() - t0

    fg = [100.0 * r.count(FOREGROUND) / r.labels.size for r in results]
    print(
        f"change detection, 640x480 BGR, {args.repeat} runs per median, {platform.node()} "
        f"({os.cpu_count()} cores), {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    print(f"  ChangeDetector.classify       {1e3 * t_change:7.3f} ms / frame  (C++ inside: {cpp_total:.3f} ms)")
    print(f"  ChangeDetector.adapt          {1e3 * t_adapt:7.3f} ms / frame")
    print(f"  baseline absdiff+threshold    {1e3 * t_absdiff:7.3f} ms / frame  ratio {t_change / t_absdiff:5.1f}x")
    print(f"  baseline watcher colour diff  {1e3 * t_watch:7.3f} ms / frame  ratio {t_change / t_watch:5.1f}x")
    print(f"  two threads vs one: {serial / parallel:.2f}x throughput (GIL released)")
    print(f"  foreground in the test views: {', '.join(f'{v:.2f} %' for v in fg)}")


if __name__ == "__main__":
    main()
