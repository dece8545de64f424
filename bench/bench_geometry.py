"""Geometry core vs OpenCV in the same process: projection, undistortion, triangulation.

Prints median times (µs) over repeated runs and the ratio cv2 / assys (> 1: assys is faster).
For 3 views cv2.triangulatePoints only does pairs, so its baseline is undistortPoints for the
three views + triangulatePoints of the first pair: less work than ours, which solves 3 views.
Run: .venv/bin/python bench/bench_geometry.py
"""

from __future__ import annotations

import cv2
import numpy as np
from timing import median_seconds

import assys
from assys.sim import default_rig


def median_us(fn, repeat: int = 300) -> float:
    return median_seconds(fn, repeat) * 1e6


CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-12)


def cv2_undistort(cam, uv):
    return cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, cam.dist, P=cam.K, criteria=CRITERIA)


def cv2_triangulate(cams, pixels):
    ideal = [cv2_undistort(c, p).reshape(-1, 2) for c, p in zip(cams, pixels)]
    return cv2.triangulatePoints(cams[0].P, cams[1].P, ideal[0].T, ideal[1].T)


def main() -> None:
    rig = default_rig()
    cams = rig.cameras
    rng = np.random.default_rng(42)
    print(f"{'operation':34s} {'N':>5s} {'assys µs':>10s} {'cv2 µs':>10s} {'cv2/assys':>10s}")
    for n in (4, 50, 1000):
        pts = rng.uniform([600, -400, 0], [1200, 400, 600], (n, 3))
        cam = cams[0]
        rvec, _ = cv2.Rodrigues(cam.R)
        uv = cam.project(pts)
        pixels = [c.project(pts) for c in cams]
        rows = [
            (
                "project (distorted)",
                lambda: cam.project(pts),
                lambda: cv2.projectPoints(pts, rvec, cam.t, cam.K, cam.dist),
            ),
            ("undistort", lambda: cam.undistort_points(uv), lambda: cv2_undistort(cam, uv)),
            (
                "triangulate 3 views (+undistort)",
                lambda: assys.triangulate(cams, pixels),
                lambda: cv2_triangulate(cams, pixels),
            ),
        ]
        for name, ours, theirs in rows:
            a, b = median_us(ours), median_us(theirs)
            print(f"{name:34s} {n:5d} {a:10.1f} {b:10.1f} {b / a:10.2f}")


if __name__ == "__main__":
    main()
