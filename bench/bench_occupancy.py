"""Occupancy of a 2 x 2 x 2 m volume at 20 mm (10^6 voxels) from three 640x480 label images.

assys.Occupancy.update (C++, GIL released; includes the Python-side checks, ROBOT capsules,
evidence and clusters) against a plain numpy implementation of the same free-space rule in the
same process (cv2.distanceTransform DIST_MASK_PRECISE per view + a gather over the voxel tables;
no robot, evidence or clusters, i.e. less work). Both give the same grid (checked here).
Label sets (exact ray casts of simulator solids through the default rig):
  empty      all BACKGROUND
  cell       a 400 x 300 x 500 mm box and a standing person (FOREGROUND), a shadow band beside the
             box (SHADOW), the arm's projection (UNKNOWN) and its padded capsule as ROBOT
  unknown    every pixel UNKNOWN (worst case: nothing free, one cluster of the whole seen volume)
Run: .venv/bin/python bench/bench_occupancy.py
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np
from timing import median_seconds

import assys
from assys.box import Box
from assys.sim import default_rig
from assys.sim.shapes import Capsule, intersect, person

MIN_MM = (-100.0, -1000.0, 0.0)
MAX_MM = (1900.0, 1000.0, 2000.0)
ARM = (np.array([200.0, -700.0, 1100.0]), np.array([700.0, -300.0, 900.0]), 110.0)


def pixel_rays(cam):
    w, h = cam.image_size
    ys, xs = np.mgrid[0:h, 0:w]
    ideal = cam.undistort_points(np.column_stack([xs.ravel(), ys.ravel()]).astype(float))
    d = np.column_stack([ideal, np.ones(len(ideal))]) @ np.linalg.inv(cam.K).T @ cam.R
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.where(np.isfinite(d), d, [0.0, 0.0, 1.0])


def hits(cam, dirs, prims):
    hit = np.zeros(len(dirs), bool)
    for prim in prims:
        t, _ = intersect(prim, cam.center_world, dirs)
        hit |= np.isfinite(t)
    w, h = cam.image_size
    return cv2.dilate(hit.reshape(h, w).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0


def label_sets(rig):
    box = Box.on_floor(1100.0, 250.0, (400.0, 300.0, 500.0), 20.0)
    shadow = Box.on_floor(1100.0, 600.0, (400.0, 350.0, 1.0), 20.0)  # a dark patch on the floor
    obstacles = [box, *person(600.0, -250.0, 40.0).parts]
    empty, cell, unknown = [], [], []
    for cam in rig:
        w, h = cam.image_size
        dirs = pixel_rays(cam)
        lab = np.zeros((h, w), np.uint8)
        lab[hits(cam, dirs, [shadow])] = 2
        lab[hits(cam, dirs, obstacles)] = 1
        lab[hits(cam, dirs, [Capsule(ARM[0], ARM[1], ARM[2] + 40.0)])] = 3
        cell.append(lab)
        empty.append(np.zeros((h, w), np.uint8))
        unknown.append(np.full((h, w), 3, np.uint8))
    return {"empty": (empty, []), "cell": (cell, [ARM]), "unknown": (unknown, [])}


def numpy_rule(occ, tables, labels):
    """FREE (bool grid) by the same rule: exact EDT of the free pixels, voxel pixel/threshold tables."""
    free = np.zeros(occ.shape, bool)
    for (_pix, thr, in_view, safe_pix), lab in zip(tables, labels):
        dist = cv2.distanceTransform(((lab & 1) == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        d2 = np.rint(np.square(dist, dtype=np.float64)).ravel()
        free |= in_view & (d2[safe_pix] > thr)
    return free


def main() -> None:
    rig = default_rig()
    t0 = time.perf_counter()
    occ = assys.Occupancy(rig, MIN_MM, MAX_MM, voxel_mm=20.0, margin_px=1.0)
    build_s = time.perf_counter() - t0
    nx, ny, nz = occ.shape
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"grid {nx}x{ny}x{nz} = {nx * ny * nz} voxels of 20 mm, 3 cameras 640x480; construction {build_s:.2f} s")
    tables = []
    for c in range(occ.n_cameras):
        pix, thr = occ.pixel_table(c), occ.threshold_table(c)
        tables.append((pix, thr, pix >= 0, np.where(pix >= 0, pix, 0)))
    sets = label_sets(rig)
    print(
        f"{'labels':10s} {'assys ms':>9s} {'numpy ms':>9s} {'numpy/assys':>11s}   C++ parts (median ms): "
        "distance free evidence clusters total | occupied clusters"
    )
    for name, (labels, capsules) in sets.items():
        timings = []

        def ours():
            timings.append(occ.update(labels, robot_capsules=capsules).timings_ms)

        a = median_seconds(ours, 30) * 1e3
        b = median_seconds(lambda: numpy_rule(occ, tables, labels), 10) * 1e3
        res = occ.update(labels, robot_capsules=capsules)
        free = numpy_rule(occ, tables, labels)
        same = np.array_equal(res.grid == assys.occupancy.FREE, free)
        parts = {
            k: float(np.median([t[k] for t in timings])) for k in ("distance", "free", "evidence", "clusters", "total")
        }
        counts = res.counts()
        print(
            f"{name:10s} {a:9.2f} {b:9.2f} {b / a:11.2f}   {parts['distance']:.2f} {parts['free']:.2f} "
            f"{parts['evidence']:.2f} {parts['clusters']:.2f} {parts['total']:.2f} | {counts['occupied']} {len(res.clusters)}"
            f"{'' if same else '  GRIDS DIFFER'}"
        )
    bands = occ.coverage_summary(band_mm=400.0)
    print("coverage of this volume (fraction of voxels seen by < 2 cameras / by none), per 400 mm band:")
    for b in bands[:-1]:
        print(f"  z {b.z_min_mm:6.0f}-{b.z_max_mm:6.0f} mm: {b.fraction_below_two:6.1%} / {b.fraction_blind:6.1%}")
    print(f"  whole volume:      {bands[-1].fraction_below_two:6.1%} / {bands[-1].fraction_blind:6.1%}")


if __name__ == "__main__":
    main()
