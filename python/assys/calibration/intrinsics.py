"""Intrinsic calibration of one camera from checkerboard views.

Owns the path from a set of pictures to an :class:`assys.Camera` with ``K`` and the
``(k1, k2, p1, p2, k3)`` distortion of the geometry core (Heikkila & Silven's model, the one the
chapter's toolbox used, as implemented by OpenCV's ``calibrateCamera``): board detection per view,
rejection of bad views with the reason, the calibration itself, outlier views, and the figures a
user judges the result by (RMS and per-view reprojection error, board coverage of the image,
standard deviations of the parameters).

The returned camera has the identity pose: where it sits in the cell is the job of
:mod:`assys.calibration.extrinsics`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..geometry import Camera
from ._io import Progress, expand_image_paths, read_image
from .board import BoardDetection, BoardNotFound, Checkerboard, detect_board

__all__ = [
    "CalibrationError",
    "IntrinsicsResult",
    "RejectedView",
    "ViewFit",
    "board_coverage",
    "calibrate_intrinsics",
    "calibrate_intrinsics_from_files",
    "detect_views",
]

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


class CalibrationError(ValueError):
    """The calibration cannot be done with this input; the message says what to change."""


@dataclass(frozen=True)
class RejectedView:
    """A view left out of the calibration, and why."""

    source: str
    reason: str


@dataclass(frozen=True)
class ViewFit:
    """How well one used view fits the calibrated camera.

    Attributes
    ----------
    source : str
    corners : ndarray, shape (n_corners, 2)
        Detected corners, distorted pixels.
    residuals : ndarray, shape (n_corners, 2)
        Detected minus reprojected corner positions, px.
    cam_from_board : ndarray, shape (4, 4)
        Board pose found for this view, mm.
    """

    source: str
    corners: np.ndarray
    residuals: np.ndarray
    cam_from_board: np.ndarray

    @property
    def rms_px(self) -> float:
        """Root-mean-square reprojection error of this view, px."""
        return float(np.sqrt(np.mean(np.sum(self.residuals**2, axis=1))))


@dataclass
class IntrinsicsResult:
    """Output of :func:`calibrate_intrinsics`.

    Attributes
    ----------
    camera : assys.Camera
        Calibrated intrinsics and distortion, identity pose.
    rms_px : float
        RMS reprojection error over all corners of the used views, px.
    views : list of ViewFit
        Views used, in input order.
    rejected : list of RejectedView
        Views left out, with the reason.
    std_devs : dict
        One standard deviation of each parameter (``fx``, ``fy``, ``cx``, ``cy`` in px; ``k1`` ...
        ``k3`` unitless), as estimated by OpenCV from the residuals; 0 for fixed parameters.
    coverage : float
        Fraction of the image area covered by at least one board (union of the corner hulls).
    board : Checkerboard
    """

    camera: Camera
    rms_px: float
    views: list
    rejected: list
    std_devs: dict
    coverage: float
    board: Checkerboard
    subpix_window: int = 5
    warnings: list = field(default_factory=list)

    def summary(self) -> str:
        cam = self.camera
        lines = [
            f"{len(self.views)} views used, {len(self.rejected)} rejected; RMS {self.rms_px:.3f} px; "
            f"coverage {100 * self.coverage:.0f} % of the image",
            f"fx {cam.K[0, 0]:.2f} +- {self.std_devs['fx']:.2f}, fy {cam.K[1, 1]:.2f} +- {self.std_devs['fy']:.2f}, "
            f"cx {cam.K[0, 2]:.2f} +- {self.std_devs['cx']:.2f}, cy {cam.K[1, 2]:.2f} +- {self.std_devs['cy']:.2f} px",
            "dist (k1, k2, p1, p2, k3) = (" + ", ".join(f"{v:.5g}" for v in cam.dist) + ")",
        ]
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def detect_views(
    images: Iterable, board: Checkerboard, subpix_window: int = 5, progress: Progress | None = None
) -> tuple[list[tuple[str, BoardDetection]], list[RejectedView]]:
    """Detect the board in every view.

    Parameters
    ----------
    images : iterable of (str, ndarray)
        ``(source name, uint8 image)`` pairs.
    board : Checkerboard
    subpix_window : int
        Half size of the sub-pixel search window, px.
    progress : Progress, optional

    Returns
    -------
    detections : list of (str, BoardDetection)
    rejected : list of RejectedView
        Views in which the board was not found, with the reason.
    """
    detections, rejected = [], []
    for source, image in images:
        try:
            detections.append((source, detect_board(image, board, subpix_window, what=source)))
            note = f"{source}: board found"
        except BoardNotFound as exc:
            rejected.append(RejectedView(source, str(exc).split(": ", 1)[-1]))
            note = f"{source}: REJECTED, board not found"
        if progress is not None:
            progress.step(note)
    return detections, rejected


def board_coverage(corner_sets: Sequence[np.ndarray], image_size: tuple[int, int], scale: int = 4) -> float:
    """Fraction of the image covered by the union of the boards' convex hulls.

    Parameters
    ----------
    corner_sets : sequence of ndarray, shape (n, 2)
        Distorted pixel corners per view.
    image_size : (int, int)
        ``(width, height)``, px.
    scale : int
        Down-sampling of the mask (coverage is a coarse figure).
    """
    import cv2

    width, height = image_size
    mask = np.zeros((max(1, height // scale), max(1, width // scale)), np.uint8)
    for corners in corner_sets:
        hull = cv2.convexHull((np.asarray(corners, np.float64) / scale).astype(np.float32))
        cv2.fillConvexPoly(mask, np.rint(hull).astype(np.int32), 1)
    return float(mask.mean())


def _pose_matrix(rvec, tvec) -> np.ndarray:
    import cv2

    m = np.eye(4)
    m[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3))[0]
    m[:3, 3] = np.asarray(tvec, np.float64).reshape(3)
    return m


def _calibrate_once(board, detections, image_size, flags):
    import cv2

    object_points = board.object_points().astype(np.float32)
    obj = [object_points for _ in detections]
    img = [d.corners.astype(np.float32).reshape(-1, 1, 2) for _s, d in detections]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    try:
        rms, K, dist, rvecs, tvecs, std_intr, _std_extr, _per_view = cv2.calibrateCameraExtended(
            obj, img, tuple(int(v) for v in image_size), None, None, flags=flags, criteria=criteria
        )
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV calibration failed: {str(exc).strip().splitlines()[-1]}") from None
    dist = np.asarray(dist, np.float64).reshape(-1)[:5]
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))):
        raise CalibrationError("the calibration diverged (non-finite parameters); add views with the board tilted")
    camera = Camera(K, dist, image_size=image_size)
    fits = []
    for (source, det), rvec, tvec in zip(detections, rvecs, tvecs):
        projected, _ = cv2.projectPoints(object_points.astype(np.float64), rvec, tvec, K, dist)
        fits.append(ViewFit(source, det.corners, det.corners - projected.reshape(-1, 2), _pose_matrix(rvec, tvec)))
    std = np.asarray(std_intr, np.float64).reshape(-1)
    std_devs = {name: float(std[i]) if i < std.size else 0.0 for i, name in enumerate(PARAMETER_NAMES)}
    return float(rms), camera, fits, std_devs


def calibrate_intrinsics(
    detections: Sequence[tuple[str, BoardDetection]],
    board: Checkerboard,
    *,
    rejected: Sequence[RejectedView] = (),
    min_views: int = 5,
    fix_k3: bool = False,
    outlier_factor: float = 3.0,
    outlier_min_px: float = 0.5,
    subpix_window: int = 5,
) -> IntrinsicsResult:
    """Calibrate K and distortion from board detections.

    Views whose RMS error exceeds both ``outlier_factor`` times the median view RMS and
    ``outlier_min_px`` are rejected (worst first, one per round) and the camera recalibrated.

    Parameters
    ----------
    detections : sequence of (str, BoardDetection)
        All from images of one size.
    board : Checkerboard
    rejected : sequence of RejectedView
        Views already left out (carried into the result).
    min_views : int
        Fewest usable views accepted.
    fix_k3 : bool
        Keep ``k3 = 0`` (for lenses with little distortion, or few views).

    Returns
    -------
    IntrinsicsResult

    Raises
    ------
    CalibrationError
        Too few views, mixed image sizes, or a calibration that does not converge.
    """
    import cv2

    rejected = list(rejected)
    detections = list(detections)
    if min_views < 3:
        raise ValueError(f"min_views must be >= 3, got {min_views}")
    sizes: dict = {}
    for source, det in detections:
        sizes.setdefault(det.image_size, []).append(source)
    if len(sizes) > 1:
        described = "; ".join(f"{w}x{h}: {len(srcs)} views (e.g. {srcs[0]})" for (w, h), srcs in sizes.items())
        raise CalibrationError(
            f"the views have different image sizes ({described}); calibrate one camera at one resolution"
        )

    def too_few() -> CalibrationError:
        reasons = "".join(f"\n  {r.source}: {r.reason}" for r in rejected)
        return CalibrationError(
            f"too few usable views: {len(detections)} of {len(detections) + len(rejected)}, "
            f"need at least {min_views}" + (f"; rejected:{reasons}" if reasons else "")
        )

    if len(detections) < min_views:
        raise too_few()
    image_size = next(iter(sizes))
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    while True:
        rms, camera, fits, std_devs = _calibrate_once(board, detections, image_size, flags)
        view_rms = np.array([f.rms_px for f in fits])
        limit = max(outlier_factor * float(np.median(view_rms)), outlier_min_px)
        worst = int(np.argmax(view_rms))
        if view_rms[worst] <= limit:
            break
        rejected.append(
            RejectedView(
                fits[worst].source,
                f"reprojection error {view_rms[worst]:.2f} px is an outlier "
                f"(limit {limit:.2f} px): corners misdetected or the board bent",
            )
        )
        del detections[worst]
        if len(detections) < min_views:
            raise too_few()
    coverage = board_coverage([f.corners for f in fits], image_size)
    warnings = []
    if coverage < 0.5:
        warnings.append(
            f"the boards cover only {100 * coverage:.0f} % of the image: add views with the board near "
            "the image corners and edges, or the distortion is poorly determined there"
        )
    return IntrinsicsResult(camera, rms, fits, rejected, std_devs, coverage, board, subpix_window, warnings)


def calibrate_intrinsics_from_files(
    patterns: Sequence[str | Path], board: Checkerboard, *, subpix_window: int = 5, progress: bool = False, **options
) -> IntrinsicsResult:
    """Calibrate one camera from image files.

    Parameters
    ----------
    patterns : sequence of str
        File names or shell patterns (``'cam1/*.jpg'``).
    board : Checkerboard
    subpix_window : int
        Half size of the sub-pixel window, px (5 = 11x11 px).
    progress : bool
        Draw a progress bar on stderr.
    **options
        Passed to :func:`calibrate_intrinsics`.

    Raises
    ------
    ValueError
        Unreadable or missing image files (a wrong file is an error, not a rejected view).
    CalibrationError
        See :func:`calibrate_intrinsics`.
    """
    paths = expand_image_paths([str(p) for p in patterns])
    bar = Progress(len(paths), "detecting", enabled=progress)

    sizes: dict = {}

    def images():
        for path in paths:
            image = read_image(path)
            sizes.setdefault((image.shape[1], image.shape[0]), []).append(str(path))
            yield str(path), image

    detections, rejected = detect_views(images(), board, subpix_window, bar)
    if len(sizes) > 1:  # also counts views without a board: the set itself is mixed
        described = "; ".join(f"{w}x{h}: {len(srcs)} images (e.g. {srcs[0]})" for (w, h), srcs in sizes.items())
        raise CalibrationError(f"the images have different sizes ({described}); calibrate one camera at one resolution")
    return calibrate_intrinsics(detections, board, rejected=rejected, subpix_window=subpix_window, **options)
