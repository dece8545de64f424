"""Benchmark of the CSS corner detector (issue 3) on three 640x480 simulator views.

Same run, same process: assys.detect_corners on the three views (full frame and a 320x240 window
around the obstacle top, with and without sub-pixel refinement) against cv2.Canny alone and
cv2.goodFeaturesToTrack on the same frames, then the C++ Google Benchmark
(build/py/css_corners_bench) on the very same views, which this script writes to
build/bench/css_views. Prints medians and ratios; the chapter's figure is 2500 ms for the corner
detection in three images (Table 1).

Usage: .venv/bin/python bench/bench_corners.py [--repeats 40] [--no-cpp]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from assys.corners import CssParams, detect_corners, obstacle_params
from assys.sim import RenderOptions, SimulatedCell

ROOT = Path(__file__).resolve().parents[1]
VIEWS_DIR = ROOT / "build" / "bench" / "css_views"
CPP_BENCH = ROOT / "build" / "py" / "css_corners_bench"
CHAPTER_MS = 2500.0
TARGET_MS = 15.0


def sim_views():
    """Three BGR views of the default cell as the MJPEG cameras deliver them, and a 320x240 ROI
    per view centred on the projected top face of the obstacle (clamped to the image)."""
    cell = SimulatedCell(options=RenderOptions(noise_sigma=2.0, blur_sigma=0.8, jpeg_quality=85), seed=1)
    views, truth = cell.views(), cell.truth()
    rois = []
    for v, img in enumerate(views):
        centre = np.nanmean(truth.top_pixels[v], axis=0)
        x = int(np.clip(round(centre[0]) - 160, 0, img.shape[1] - 320))
        y = int(np.clip(round(centre[1]) - 120, 0, img.shape[0] - 240))
        rois.append((x, y, 320, 240))
    return views, rois


def median_ms(fn, repeats):
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def write_views(views, rois):
    VIEWS_DIR.mkdir(parents=True, exist_ok=True)
    for k, img in enumerate(views):
        if not cv2.imwrite(str(VIEWS_DIR / f"view{k}.ppm"), img):
            raise OSError(f"could not write {VIEWS_DIR / f'view{k}.ppm'}")
    (VIEWS_DIR / "rois.txt").write_text("".join(f"{x} {y} {w} {h}\n" for x, y, w, h in rois))


def run_cpp(repeats=5):
    if not CPP_BENCH.is_file():
        print(f"(C++ benchmark {CPP_BENCH} not built: run `make build`)")
        return None
    env = dict(os.environ, ASSYS_CSS_BENCH_VIEWS=str(VIEWS_DIR))
    out = subprocess.run(
        [
            str(CPP_BENCH),
            "--benchmark_format=json",
            f"--benchmark_repetitions={repeats}",
            "--benchmark_report_aggregates_only=true",
            "--benchmark_min_time=0.3",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    rows = {}
    for b in json.loads(out.stdout)["benchmarks"]:
        if b.get("aggregate_name") == "median":
            scale = {"ms": 1.0, "us": 1e-3, "ns": 1e-6}[b["time_unit"]]
            rows[b["run_name"]] = (b["real_time"] * scale, b["cpu_time"] * scale, b.get("label", ""))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--no-cpp", action="store_true", help="skip the C++ Google Benchmark")
    args = ap.parse_args(argv)

    views, rois = sim_views()
    greys = [cv2.cvtColor(v, cv2.COLOR_BGR2GRAY) for v in views]
    reference, refined = CssParams(), obstacle_params()
    # The MATLAB reference's own low Canny threshold (0) instead of our noise-floor percentile.
    matlab_low = CssParams(canny_low_percentile=0.0)
    n = args.repeats
    cases = {
        "css 3 full frames": lambda: [detect_corners(v, params=reference) for v in views],
        "css 3 full frames, sub-pixel": lambda: [detect_corners(v, params=refined) for v in views],
        "css 3 full frames, reference low threshold 0": lambda: [detect_corners(v, params=matlab_low) for v in views],
        "css 3 ROIs 320x240": lambda: [detect_corners(v, roi=r, params=reference) for v, r in zip(views, rois)],
        "css 3 ROIs 320x240, sub-pixel": lambda: [
            detect_corners(v, roi=r, params=refined) for v, r in zip(views, rois)
        ],
        "baseline cv2.Canny 3 frames": lambda: [cv2.Canny(g, 40, 100, L2gradient=True) for g in greys],
        "baseline cv2.goodFeaturesToTrack 3 frames": lambda: [cv2.goodFeaturesToTrack(g, 200, 0.01, 10) for g in greys],
    }
    results = {name: median_ms(fn, n) for name, fn in cases.items()}
    counts = [len(detect_corners(v, params=reference)) for v in views]
    canny = results["baseline cv2.Canny 3 frames"]
    print(f"Python, medians of {n} runs, three 640x480 assys.sim views (BGR, JPEG 85), corners per view {counts}")
    print(f"{'case':44s} {'median ms':>10s} {'x cv2.Canny':>12s} {'chapter/this':>13s}")
    for name, ms in results.items():
        print(f"{name:44s} {ms:10.2f} {ms / canny:12.2f} {CHAPTER_MS / ms:13.0f}")
    full = results["css 3 full frames"]
    print(
        f"target: three full frames <= {TARGET_MS:.0f} ms: {'met' if full <= TARGET_MS else 'NOT met'} "
        f"({full:.2f} ms, {CHAPTER_MS / full:.0f}x faster than the chapter's {CHAPTER_MS:.0f} ms)"
    )

    if args.no_cpp:
        return 0
    write_views(views, rois)
    rows = run_cpp()
    if rows is None:
        return 0
    cpp_canny = rows["BM_BaselineCannyThree"][0]
    print("\nC++ Google Benchmark (median of 5 repetitions), same views:")
    print(f"{'benchmark':34s} {'wall ms':>8s} {'cpu ms':>8s} {'x Canny':>8s}")
    for name, (wall, cpu, label) in rows.items():
        print(f"{name:34s} {wall:8.2f} {cpu:8.2f} {wall / cpp_canny:8.2f}  {label}")
    after = rows["BM_CssAfterCannyThree"][0]
    edge = rows["BM_CssEdgeStageThree"][0]
    cpp_full = rows["BM_CssThreeFullFrames"][0]
    print(
        f"part after Canny / cv::Canny alone: {after / cpp_canny:.2f} (target <= 1); "
        f"edge stage {edge:.2f} ms; three full frames {cpp_full:.2f} ms "
        f"({'met' if cpp_full <= TARGET_MS else 'NOT met'} <= {TARGET_MS:.0f} ms, {CHAPTER_MS / cpp_full:.0f}x the chapter)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
