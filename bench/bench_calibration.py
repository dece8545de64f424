"""Calibration workflow timings against plain OpenCV in the same process.

- board detection: ``assys.calibration.detect_board`` (finder + sub-pixel + canonical order)
  vs ``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` alone;
- intrinsics: ``calibrate_intrinsics`` (extended calibration, residuals, outlier loop) vs
  ``cv2.calibrateCamera`` on the same corners;
- rendering a board view: with the board window (only pixels that can see the board are ray
  cast) vs casting every pixel;
- the calibration check of three cameras.

Prints medians (ms) and the ratio baseline / assys (> 1: assys is faster).
Run: .venv/bin/python bench/bench_calibration.py
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from timing import median_seconds

import assys.sim.checkerboard as sim_board
from assys.calibration import Checkerboard, ReferenceBoard, References, calibrate_intrinsics, check_calibration
from assys.calibration.board import detect_board
from assys.sim import default_rig
from assys.transforms import matrix_from_pose

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "opencv-stereo-chessboard"


def median_ms(fn, repeat: int) -> float:
    return median_seconds(fn, repeat) * 1e3


def row(label: str, ours: float, baseline: float) -> None:
    print(f"| {label} | {ours:.2f} | {baseline:.2f} | {baseline / ours:.2f} |")


def main() -> None:
    board = Checkerboard(9, 6, 25.0)
    if DATA.is_dir():
        images = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in sorted(DATA.glob("left[0-9]*.jpg"))]
        source = f"{len(images)} OpenCV sample images (640x480)"
    else:
        cam = default_rig()[0]
        bench = sim_board.intrinsics_board_poses(cam, board, 13, rng=0)
        images = [sim_board.render_board(cam, board, p, channels=1) for p in bench]
        images = [v.image for v in images]
        source = "13 simulated views (640x480); real data not found"
    print(f"calibration benchmark on {source}")
    print("| operation | assys ms | baseline ms | baseline/assys |")
    print("| --- | ---: | ---: | ---: |")

    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.1)

    def raw_detect(img):
        ok, corners = cv2.findChessboardCorners(
            img, (9, 6), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        return cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), criteria)

    ours = median_ms(lambda: [detect_board(img, board) for img in images], 5) / len(images)
    base = median_ms(lambda: [raw_detect(img) for img in images], 5) / len(images)
    row("detect board, per image", ours, base)

    detections = [(str(k), detect_board(img, board)) for k, img in enumerate(images)]
    obj = [board.object_points().astype(np.float32)] * len(detections)
    pts = [d.corners.astype(np.float32).reshape(-1, 1, 2) for _s, d in detections]
    ours = median_ms(lambda: calibrate_intrinsics(detections, board), 3)
    base = median_ms(lambda: cv2.calibrateCamera(obj, pts, (640, 480), None, None), 3)
    row(f"intrinsics from {len(detections)} views", ours, base)

    rig = default_rig()
    cell_board = Checkerboard(9, 6, 100.0)
    pose = matrix_from_pose([650.0, 250.0, 300.0, 200.0, 0.0, 0.0])
    sim_board.render_board(rig[0], cell_board, pose)  # fills the ray cache (once per lens)
    ours = median_ms(lambda: sim_board.render_board(rig[0], cell_board, pose), 5)
    window = sim_board._board_window
    sim_board._board_window = lambda camera, m, extent: (0, camera.image_size[0], 0, camera.image_size[1])
    try:
        base = median_ms(lambda: sim_board.render_board(rig[0], cell_board, pose), 5)
    finally:
        sim_board._board_window = window
    row("render a ceiling board view (ss 3)", ours, base)

    pictures = {cam.name: sim_board.render_board(cam, cell_board, pose).image for cam in rig}
    refs = References(boards=[ReferenceBoard("stand", cell_board, pose)])
    ours = median_ms(lambda: check_calibration(rig, pictures, refs), 5)
    base = median_ms(lambda: [detect_board(p, cell_board) for p in pictures.values()], 5)
    row("check 3 cameras (baseline: detection only)", ours, base)


if __name__ == "__main__":
    main()
