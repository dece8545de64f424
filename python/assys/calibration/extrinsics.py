"""Extrinsic calibration in the robot base frame: where each camera sits in the cell.

Owns the step the chapter does by making one board position coincide with the robot base frame
(sections 3.1.1 and 5.1), generalised: boards are placed at poses *measured* in the robot base
frame (typically by touching board corners with the TCP, :func:`board_pose_from_touches`), every
camera with known intrinsics looks at them, and each camera's ``cam_from_world`` is solved by
PnP over all placements it saw. The result is the rig file the rest of assys loads, plus the
trinocular consistency: board corners triangulated from all cameras against their known
positions, mm.

Placement file (TOML, see docs/calibration.md)::

    [[placement]]
    name = "floor-centre"
    pose = [812.0, -40.0, 0.0, 0.0, 0.0, 90.0]   # world_from_board: x, y, z mm, W, P, R deg
    # or, instead of pose, the touched inner corners: [i, j, x_mm, y_mm, z_mm]
    # touched = [[0, 0, 812.4, -40.2, 0.3], [8, 0, 812.1, 759.6, 0.4], [0, 5, 312.3, -39.8, 0.2]]
    [placement.images]
    cam1 = "floor_cam1.png"                       # relative to this file
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..geometry import Camera, CameraRig, triangulate
from ..transforms import matrix_from_pose
from ._io import Progress, load_toml, read_image
from .board import BoardNotFound, Checkerboard, detect_board
from .intrinsics import CalibrationError

__all__ = [
    "ExtrinsicsResult",
    "Placement",
    "board_pose_from_touches",
    "calibrate_extrinsics",
    "load_placements",
    "solve_camera_pose",
]


def board_pose_from_touches(board: Checkerboard, touches) -> tuple[np.ndarray, np.ndarray]:
    """Board pose from inner corners touched with the robot's TCP.

    Least-squares rigid fit (Kabsch / Umeyama without scale) of the corners' board-frame
    positions onto the touched world positions.

    Parameters
    ----------
    board : Checkerboard
    touches : array-like, shape (M, 5)
        Rows ``(i, j, x, y, z)``: the corner's grid indices and the TCP position in the robot
        base frame when touching it, mm. At least 3 corners, not all on one line.

    Returns
    -------
    world_from_board : ndarray, shape (4, 4)
    residuals_mm : ndarray, shape (M,)
        Distance of each touch from the fitted board corner, mm: large values flag a wrong
        corner index, a slipped TCP or a bent board.

    Raises
    ------
    ValueError
        Wrong shape, fewer than 3 corners, corners outside the board, or corners on one line.
    """
    rows = np.asarray(touches, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != 5:
        raise ValueError(f"touched corners must be rows [i, j, x_mm, y_mm, z_mm], got shape {rows.shape}")
    if rows.shape[0] < 3:
        raise ValueError(f"need at least 3 touched corners to fix the board pose, got {rows.shape[0]}")
    if not np.all(np.isfinite(rows)):
        raise ValueError("touched corners contain non-finite values")
    ij = rows[:, :2]
    if np.any(ij != np.rint(ij)):
        raise ValueError(f"corner indices i, j must be integers, got {ij[np.any(ij != np.rint(ij), axis=1)].tolist()}")
    for i, j in ij.astype(int):
        board.index(int(i), int(j))  # raises for corners outside the grid
    board_pts = np.hstack([ij * board.square_mm, np.zeros((len(ij), 1))])
    world_pts = rows[:, 2:]
    board_centre, world_centre = board_pts.mean(axis=0), world_pts.mean(axis=0)
    spread = np.linalg.svd(board_pts - board_centre, compute_uv=False)
    if spread[1] < 0.5 * board.square_mm:
        raise ValueError(
            "the touched corners lie on one line: touch at least one corner off that line "
            "(e.g. (0, 0), (cols-1, 0) and (0, rows-1))"
        )
    cross = (world_pts - world_centre).T @ (board_pts - board_centre)
    u, _s, vt = np.linalg.svd(cross)
    d = np.sign(np.linalg.det(u @ vt))
    rotation = u @ np.diag([1.0, 1.0, d]) @ vt
    world_from_board = np.eye(4)
    world_from_board[:3, :3] = rotation
    world_from_board[:3, 3] = world_centre - rotation @ board_centre
    fitted = board_pts @ rotation.T + world_from_board[:3, 3]
    return world_from_board, np.linalg.norm(fitted - world_pts, axis=1)


@dataclass
class Placement:
    """One board position in the cell and the cameras' pictures of it.

    Attributes
    ----------
    name : str
    world_from_board : ndarray, shape (4, 4)
        Board pose in the robot base frame, mm.
    images : dict
        ``{camera name: image}``; an image is a uint8 array or a path to an image file.
    touch_rms_mm : float or None
        RMS residual of the touched corners when the pose came from touches.
    """

    name: str
    world_from_board: np.ndarray
    images: dict
    touch_rms_mm: float | None = None


def _pose_from_entry(entry: dict, board: Checkerboard, where: str, max_touch_rms_mm: float):
    has_pose, has_touches = "pose" in entry, "touched" in entry
    if has_pose == has_touches:
        raise ValueError(
            f"{where}: give exactly one of 'pose' = [x, y, z, W, P, R] or 'touched' = [[i, j, x, y, z], ...]"
        )
    if has_pose:
        try:
            return matrix_from_pose(np.asarray(entry["pose"], dtype=np.float64)), None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: bad 'pose' ({exc})") from None
    try:
        world_from_board, residuals = board_pose_from_touches(board, entry["touched"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: bad 'touched' ({exc})") from None
    rms = float(np.sqrt(np.mean(residuals**2)))
    if rms > max_touch_rms_mm:
        worst = int(np.argmax(residuals))
        i, j = (int(v) for v in entry["touched"][worst][:2])
        raise ValueError(
            f"{where}: the touched corners do not fit a flat {board} (RMS {rms:.2f} mm > "
            f"{max_touch_rms_mm:.2f} mm; worst: corner ({i}, {j}), {residuals[worst]:.2f} mm off). "
            "Check the corner indices and the TCP, and touch again"
        )
    return world_from_board, rms


def load_placements(path, board: Checkerboard, max_touch_rms_mm: float = 2.0) -> list[Placement]:
    """Read a placement file (TOML; format in the module docstring and docs/calibration.md).

    Raises
    ------
    ValueError
        On a missing or malformed file, a placement with neither or both of ``pose`` and
        ``touched``, touches that do not fit the board within ``max_touch_rms_mm``, or
        missing image files.
    """
    path = Path(path)
    data = load_toml(path, "placement")
    entries = data.get("placement")
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{path}: no [[placement]] tables found")
    placements, names = [], set()
    for k, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: placement {k + 1} is not a table")
        name = str(entry.get("name", f"placement{k + 1}"))
        where = f"{path}: placement '{name}'"
        if name in names:
            raise ValueError(f"{where}: duplicate placement name")
        names.add(name)
        world_from_board, touch_rms = _pose_from_entry(entry, board, where, max_touch_rms_mm)
        images = entry.get("images")
        if not isinstance(images, dict) or not images:
            raise ValueError(f'{where}: needs an [placement.images] table of camera = "image file"')
        resolved = {}
        for cam_name, file_name in images.items():
            image_path = Path(str(file_name))
            if not image_path.is_absolute():
                image_path = path.parent / image_path
            if not image_path.is_file():
                raise ValueError(f"{where}: image for camera '{cam_name}' not found: {image_path}")
            resolved[str(cam_name)] = image_path
        placements.append(Placement(name, world_from_board, resolved, touch_rms))
    return placements


def _rvec(rotation: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(rotation, np.float64))[0]


def solve_camera_pose(
    camera: Camera, board: Checkerboard, observations: Sequence[tuple[np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray, float]:
    """``cam_from_world`` of one camera with known intrinsics from board observations.

    The first observation gives the starting pose (IPPE planar PnP, the better of its two
    solutions over all observations); Levenberg-Marquardt then refines it over every corner of
    every observation, in the world frame.

    Parameters
    ----------
    camera : assys.Camera
        Intrinsics and distortion used; its pose is ignored.
    board : Checkerboard
    observations : sequence of (world_from_board (4, 4), corners (n_corners, 2) distorted px)

    Returns
    -------
    R : ndarray, shape (3, 3)
    t : ndarray, shape (3,)
        ``cam_from_world``, mm.
    rms_px : float
        RMS reprojection error over all observations, px.
    """
    import cv2

    if not observations:
        raise ValueError("solve_camera_pose needs at least one observation")
    K, dist = camera.K, camera.dist
    board_pts = board.object_points()
    world_pts = np.vstack([board.corners_world(m) for m, _c in observations])
    pixels = np.vstack([np.asarray(c, np.float64) for _m, c in observations])
    first_pose, first_corners = observations[0]
    count, rvecs, tvecs, _errors = cv2.solvePnPGeneric(
        board_pts, np.asarray(first_corners, np.float64), K, dist, flags=cv2.SOLVEPNP_IPPE
    )
    if count == 0:
        raise CalibrationError("PnP found no pose for the board; is the image the right camera's?")
    board_from_world = np.linalg.inv(first_pose)

    def rms_of(rvec, tvec):
        projected, _ = cv2.projectPoints(world_pts, rvec, tvec, K, dist)
        return float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - pixels) ** 2, axis=1))))

    candidates = []
    for rvec, tvec in zip(rvecs, tvecs):
        cam_from_board = np.eye(4)
        cam_from_board[:3, :3] = cv2.Rodrigues(rvec)[0]
        cam_from_board[:3, 3] = tvec.reshape(3)
        cam_from_world = cam_from_board @ board_from_world
        rv, tv = _rvec(cam_from_world[:3, :3]), cam_from_world[:3, 3].reshape(3, 1).copy()
        candidates.append((rms_of(rv, tv), rv, tv))
    _best, rvec, tvec = min(candidates, key=lambda c: c[0])
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-12)
    rvec, tvec = cv2.solvePnPRefineLM(world_pts, pixels, K, dist, rvec, tvec, criteria=criteria)
    rotation = cv2.Rodrigues(rvec)[0]
    # re-orthonormalise against float round-off before the strict Camera check
    u, _s, vt = np.linalg.svd(rotation)
    rotation = u @ vt
    return rotation, tvec.reshape(3), rms_of(_rvec(rotation), tvec)


@dataclass
class ExtrinsicsResult:
    """Output of :func:`calibrate_extrinsics`.

    Attributes
    ----------
    rig : assys.CameraRig
        The cameras with their intrinsics and solved ``cam_from_world`` (robot base frame, mm).
    per_camera : dict
        ``{name: {"views": int, "rms_px": float}}``.
    consistency : dict or None
        Triangulated board corners vs their known positions: ``n_points``, ``mean_mm``,
        ``rms_mm``, ``max_mm``; None when no placement was seen by two cameras.
    placement_names : list of str
    touch_residuals_mm : dict
        ``{placement name: RMS of the touched corners' fit, mm}`` for touched placements.
    detections : dict
        ``{(placement name, camera name): BoardDetection}``.
    """

    rig: CameraRig
    per_camera: dict
    consistency: dict | None
    placement_names: list
    touch_residuals_mm: dict
    board: Checkerboard
    detections: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    def summary(self) -> str:
        lines = []
        for name in self.rig.names:
            fit = self.per_camera[name]
            c = self.rig[name].center_world
            lines.append(
                f"{name}: {fit['views']} placement(s), RMS {fit['rms_px']:.3f} px, "
                f"centre ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm"
            )
        if self.consistency:
            cons = self.consistency
            lines.append(
                f"consistency: {cons['n_points']} corners triangulated, mean {cons['mean_mm']:.2f} mm, "
                f"RMS {cons['rms_mm']:.2f} mm, max {cons['max_mm']:.2f} mm from their known positions"
            )
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def calibrate_extrinsics(
    intrinsics: Mapping[str, Camera],
    board: Checkerboard,
    placements: Sequence[Placement],
    *,
    subpix_window: int = 5,
    progress: bool = False,
) -> ExtrinsicsResult:
    """Solve every camera's ``cam_from_world`` from boards at known poses.

    Parameters
    ----------
    intrinsics : mapping of str to assys.Camera
        Calibrated cameras by name (their poses are ignored and replaced).
    board : Checkerboard
        The board in the placements; ``cols + rows`` must be odd so its origin is unambiguous.
    placements : sequence of Placement
        Board poses in the robot base frame with each camera's picture.
    subpix_window : int
        Half size of the sub-pixel window, px.
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    ExtrinsicsResult

    Raises
    ------
    CalibrationError
        A symmetric board, a camera that saw no board, an image of the wrong size, or images
        for cameras that have no intrinsics.
    ValueError
        Unreadable image files.
    """
    if not board.origin_is_unique:
        raise CalibrationError(
            f"a {board.cols}x{board.rows} board looks the same turned by 180 degrees, so its "
            "origin corner is ambiguous; use a board with cols + rows odd (e.g. 9x6)"
        )
    if not intrinsics:
        raise CalibrationError("no cameras given")
    placements = list(placements)
    if not placements:
        raise CalibrationError("no board placements given")
    for placement in placements:
        unknown = sorted(set(placement.images) - set(intrinsics))
        if unknown:
            raise CalibrationError(f"placement '{placement.name}' has images for cameras without intrinsics: {unknown}")
    total = sum(len(p.images) for p in placements)
    bar = Progress(total, "detecting", enabled=progress)
    observations: dict = {name: [] for name in intrinsics}
    detections: dict = {}
    warnings: list = []
    for placement in placements:
        for cam_name, image in placement.images.items():
            what = f"{placement.name}/{cam_name}"
            if not isinstance(image, np.ndarray):
                what = f"{what} ({image})"
                image = read_image(image)
            expected = intrinsics[cam_name].image_size
            if (image.shape[1], image.shape[0]) != tuple(expected):
                raise CalibrationError(
                    f"{what}: image is {image.shape[1]}x{image.shape[0]} px but camera "
                    f"'{cam_name}' was calibrated at {expected[0]}x{expected[1]} px"
                )
            try:
                det = detect_board(image, board, subpix_window, what=what)
            except BoardNotFound as exc:
                warnings.append(str(exc))
                bar.step(f"{what}: board not found")
                continue
            if not det.origin_unique:
                raise CalibrationError(
                    f"{what}: the board's origin corner cannot be told by its colours "
                    "(too little contrast between the black and white squares?)"
                )
            detections[(placement.name, cam_name)] = det
            observations[cam_name].append((placement.world_from_board, det.corners))
            bar.step(f"{what}: board found")
    blind = [name for name, obs in observations.items() if not obs]
    if blind:
        raise CalibrationError(
            f"camera(s) {blind} saw the board in no placement; "
            + ("; ".join(warnings) if warnings else "give each camera a view of the board")
        )
    cameras, per_camera = {}, {}
    import cv2

    for name, cam in intrinsics.items():
        try:
            rotation, translation, rms = solve_camera_pose(cam, board, observations[name])
        except cv2.error as exc:
            raise CalibrationError(
                f"camera '{name}': pose estimation failed in OpenCV ({str(exc).strip().splitlines()[-1]})"
            ) from None
        cameras[name] = Camera(cam.K, cam.dist, rotation, translation, cam.image_size, name)
        per_camera[name] = {"views": len(observations[name]), "rms_px": rms}
        if rms > 1.0:
            warnings.append(
                f"camera '{name}' fits its board views with {rms:.2f} px RMS: check the board poses "
                "and that the intrinsics belong to this camera"
            )
    rig = CameraRig(cameras)
    consistency = _consistency(rig, board, placements, detections)
    touch = {p.name: p.touch_rms_mm for p in placements if p.touch_rms_mm is not None}
    return ExtrinsicsResult(
        rig, per_camera, consistency, [p.name for p in placements], touch, board, detections, warnings
    )


def _consistency(rig: CameraRig, board: Checkerboard, placements, detections) -> dict | None:
    """Board corners triangulated from every camera that saw them vs their known positions."""
    errors = []
    for placement in placements:
        names = [n for n in rig.names if (placement.name, n) in detections]
        if len(names) < 2:
            continue
        pixels = [detections[(placement.name, n)].corners for n in names]
        result = triangulate([rig[n] for n in names], pixels, undistort=True)
        truth = board.corners_world(placement.world_from_board)
        errors.append(np.linalg.norm(result.points - truth, axis=1))
    if not errors:
        return None
    e = np.concatenate(errors)
    return {
        "n_points": int(e.size),
        "mean_mm": float(e.mean()),
        "rms_mm": float(np.sqrt(np.mean(e**2))),
        "max_mm": float(e.max()),
    }
