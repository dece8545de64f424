"""Calibration check: has a camera been bumped since it was calibrated?

Owns the comparison of fixed reference points, known in the robot base frame, with where each
camera sees them now. Each reference is projected through the rig file's calibration; the
reference is then found in the live or recorded picture near that projection, and the pixel
offsets per camera give the verdict.

Reference file (TOML, see docs/calibration.md)::

    threshold_px = 2.0            # optional: largest median offset that still counts as "ok"

    [[board]]                     # a checkerboard fixed in the cell (all its inner corners)
    name = "wall"
    size = "9x6"
    square_mm = 40.0
    pose = [1500.0, -600.0, 900.0, 90.0, 0.0, 0.0]   # world_from_board, or touched = [...]

    [[point]]                     # a single X-corner marker (two black and two white quadrants)
    name = "floor-mark-1"
    xyz = [450.0, 620.0, 0.0]     # robot base frame, mm
    search_px = 25                # optional: search radius around the projection, px
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from ..geometry import Camera, CameraRig
from ._io import load_toml, read_image
from .board import BoardNotFound, Checkerboard, detect_board, parse_board_size, to_gray
from .extrinsics import _pose_from_entry

__all__ = [
    "CameraCheck",
    "CheckResult",
    "ReferenceBoard",
    "ReferencePoint",
    "References",
    "check_calibration",
    "find_xcorner",
    "grab_url_frames",
    "load_references",
]


@dataclass(frozen=True)
class ReferencePoint:
    """A fixed X-corner marker at ``xyz_world`` (mm), searched ``search_px`` around its projection."""

    name: str
    xyz_world: np.ndarray
    search_px: float = 25.0


@dataclass(frozen=True)
class ReferenceBoard:
    """A checkerboard fixed in the cell at ``world_from_board`` (4, 4), mm."""

    name: str
    board: Checkerboard
    world_from_board: np.ndarray


@dataclass
class References:
    """Contents of a reference file."""

    points: list = field(default_factory=list)
    boards: list = field(default_factory=list)
    threshold_px: float | None = None


def load_references(path) -> References:
    """Read a reference file (format in the module docstring).

    Raises
    ------
    ValueError
        On a missing or malformed file, naming the entry at fault.
    """
    path = Path(path)
    data = load_toml(path, "reference")
    refs = References()
    if "threshold_px" in data:
        try:
            refs.threshold_px = float(data["threshold_px"])
        except (TypeError, ValueError):
            raise ValueError(f"{path}: threshold_px must be a number, got {data['threshold_px']!r}") from None
        if not refs.threshold_px > 0:
            raise ValueError(f"{path}: threshold_px must be > 0, got {refs.threshold_px}")
    names = set()
    for k, entry in enumerate(data.get("point", []) or []):
        where = f"{path}: point {k + 1}"
        if not isinstance(entry, dict):
            raise ValueError(f"{where} is not a table")
        name = str(entry.get("name", f"point{k + 1}"))
        where = f"{path}: point '{name}'"
        try:
            xyz = np.asarray(entry["xyz"], dtype=np.float64)
        except KeyError:
            raise ValueError(f"{where}: missing 'xyz' = [x, y, z] (robot base frame, mm)") from None
        except (TypeError, ValueError):
            raise ValueError(f"{where}: 'xyz' must be three numbers") from None
        if xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
            raise ValueError(f"{where}: 'xyz' must be three finite numbers, got {entry['xyz']!r}")
        try:
            search = float(entry.get("search_px", 25.0))
        except (TypeError, ValueError):
            raise ValueError(f"{where}: search_px must be a number of pixels, got {entry['search_px']!r}") from None
        if not 3.0 <= search <= 200.0:
            raise ValueError(f"{where}: search_px must be between 3 and 200 px, got {search}")
        if name in names:
            raise ValueError(f"{where}: duplicate reference name")
        names.add(name)
        refs.points.append(ReferencePoint(name, xyz, search))
    for k, entry in enumerate(data.get("board", []) or []):
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: board {k + 1} is not a table")
        name = str(entry.get("name", f"board{k + 1}"))
        where = f"{path}: board '{name}'"
        if "size" not in entry or "square_mm" not in entry:
            raise ValueError(f'{where}: needs size = "<cols>x<rows>" and square_mm')
        try:
            board = Checkerboard(*parse_board_size(entry["size"]), entry["square_mm"])
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        try:
            max_touch_rms = float(entry.get("max_touch_rms_mm", 2.0))
        except (TypeError, ValueError):
            raise ValueError(f"{where}: max_touch_rms_mm must be a number, got {entry['max_touch_rms_mm']!r}") from None
        world_from_board, _rms = _pose_from_entry(entry, board, where, max_touch_rms)
        if name in names:
            raise ValueError(f"{where}: duplicate reference name")
        names.add(name)
        refs.boards.append(ReferenceBoard(name, board, world_from_board))
    if not refs.points and not refs.boards:
        raise ValueError(f"{path}: no [[point]] or [[board]] references found")
    return refs


def find_xcorner(image, guess_uv, search_px: float = 25.0, min_contrast: float = 30.0):
    """Find an X-corner (saddle point between two dark and two light quadrants) near a guess.

    The strongest saddle response (negative Hessian determinant of the smoothed image) within
    ``search_px`` of the guess is refined with ``cv2.cornerSubPix`` and accepted only if a ring
    around it shows the X pattern: four alternations between dark and light with at least
    ``min_contrast`` grey levels between them.

    Parameters
    ----------
    image : ndarray, uint8
    guess_uv : array-like, shape (2,)
        Expected position, distorted pixels.
    search_px : float
    min_contrast : float

    Returns
    -------
    ndarray, shape (2,), or None
        The corner in distorted pixels, or None if no X-corner is there.
    """
    import cv2

    gray = to_gray(image)
    h, w = gray.shape
    gu, gv = (float(v) for v in guess_uv)
    if not (np.isfinite(gu) and np.isfinite(gv)):
        return None
    r = int(np.ceil(search_px)) + 8
    x0, x1 = max(0, int(gu) - r), min(w, int(gu) + r + 1)
    y0, y1 = max(0, int(gv) - r), min(h, int(gv) + r + 1)
    if x1 - x0 < 12 or y1 - y0 < 12:
        return None
    patch = cv2.GaussianBlur(gray[y0:y1, x0:x1].astype(np.float32), (0, 0), 1.5)
    dxx = cv2.Sobel(patch, cv2.CV_32F, 2, 0, ksize=5)
    dyy = cv2.Sobel(patch, cv2.CV_32F, 0, 2, ksize=5)
    dxy = cv2.Sobel(patch, cv2.CV_32F, 1, 1, ksize=5)
    saddle = dxy * dxy - dxx * dyy
    yy, xx = np.mgrid[y0:y1, x0:x1]
    saddle[(xx - gu) ** 2 + (yy - gv) ** 2 > search_px**2] = -np.inf
    saddle[:4, :], saddle[-4:, :], saddle[:, :4], saddle[:, -4:] = -np.inf, -np.inf, -np.inf, -np.inf
    iy, ix = np.unravel_index(int(np.argmax(saddle)), saddle.shape)
    if not np.isfinite(saddle[iy, ix]) or saddle[iy, ix] <= 0:
        return None
    start = np.array([[[x0 + ix, y0 + iy]]], np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 0.01)
    refined = cv2.cornerSubPix(gray, start, (5, 5), (-1, -1), criteria).reshape(2).astype(np.float64)
    # The X test: a ring of radius 5 px must alternate dark/light four times with real contrast.
    angles = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring_u = np.clip(np.rint(refined[0] + 5 * np.cos(angles)).astype(int), 0, w - 1)
    ring_v = np.clip(np.rint(refined[1] + 5 * np.sin(angles)).astype(int), 0, h - 1)
    ring = gray[ring_v, ring_u].astype(np.float64)
    if ring.max() - ring.min() < min_contrast:
        return None
    signs = np.sign(ring - 0.5 * (ring.max() + ring.min()))
    signs[signs == 0] = 1
    if int(np.sum(signs != np.roll(signs, 1))) != 4:
        return None
    return refined


@dataclass
class CameraCheck:
    """The check of one camera.

    Attributes
    ----------
    name : str
    status : str
        ``'ok'``, ``'BUMPED'``, ``'NOT VERIFIED'`` (no reference found) or ``'NO VIEW'``.
    expected : int
        References that project into this camera's image.
    found : int
        References found in the picture.
    offsets_px : dict
        ``{reference name: (du, dv)}`` found minus projected position, px.
    """

    name: str
    status: str
    expected: int
    found: int
    offsets_px: dict
    notes: list = field(default_factory=list)

    @property
    def distances_px(self) -> np.ndarray:
        return np.array([np.hypot(*d) for d in self.offsets_px.values()])

    @property
    def median_px(self) -> float:
        return float(np.median(self.distances_px)) if self.offsets_px else float("nan")

    @property
    def max_px(self) -> float:
        return float(np.max(self.distances_px)) if self.offsets_px else float("nan")

    @property
    def mean_shift_px(self) -> np.ndarray:
        """Mean offset (du, dv), px: a bumped camera shifts every reference the same way."""
        if not self.offsets_px:
            return np.array([np.nan, np.nan])
        return np.mean(np.array(list(self.offsets_px.values())), axis=0)


@dataclass
class CheckResult:
    """Output of :func:`check_calibration`: one :class:`CameraCheck` per camera."""

    cameras: dict
    threshold_px: float

    @property
    def ok(self) -> bool:
        """True only if every camera was verified and none moved beyond the threshold."""
        return all(c.status == "ok" for c in self.cameras.values())

    @property
    def bumped(self) -> list:
        return [c.name for c in self.cameras.values() if c.status == "BUMPED"]

    @property
    def verdict(self) -> str:
        if self.ok:
            return "calibration OK for all cameras"
        parts = []
        for cam in self.cameras.values():
            if cam.status == "BUMPED":
                parts.append(
                    f"camera '{cam.name}' has moved: references are {cam.median_px:.1f} px (median) "
                    f"from where the calibration puts them; recalibrate its extrinsics"
                )
            elif cam.status != "ok":
                parts.append(f"camera '{cam.name}' could not be verified ({cam.status.lower()})")
        return "; ".join(parts)


def _check_one(
    name: str, camera: Camera, image, refs: References, threshold_px: float, subpix_window: int
) -> CameraCheck:
    offsets, notes, expected = {}, [], 0
    for point in refs.points:
        projected = camera.project(point.xyz_world.reshape(1, 3))[0]
        if not (np.all(np.isfinite(projected)) and camera.in_image(projected, margin_px=6.0)[0]):
            continue
        expected += 1
        found = find_xcorner(image, projected, point.search_px)
        if found is None:
            notes.append(
                f"{point.name}: no X-corner within {point.search_px:g} px of ({projected[0]:.1f}, {projected[1]:.1f})"
            )
        else:
            offsets[point.name] = tuple(found - projected)
    for ref in refs.boards:
        corners = ref.board.corners_world(ref.world_from_board)
        projected = camera.project(corners)
        if not (np.all(np.isfinite(projected)) and camera.in_image(projected).all()):
            continue
        expected += 1
        try:
            detection = detect_board(image, ref.board, subpix_window, what=f"{name}/{ref.name}")
        except BoardNotFound as exc:
            notes.append(str(exc))
            continue
        if not detection.origin_unique:
            notes.append(f"{ref.name}: board found but its origin corner is ambiguous (use cols + rows odd)")
            continue
        offsets[ref.name] = tuple(np.median(detection.corners - projected, axis=0))
    if expected == 0:
        status = "NOT VERIFIED"
        notes.append("no reference projects into this camera's image")
    elif not offsets:
        status = "NOT VERIFIED"
    else:
        distances = np.array([np.hypot(*d) for d in offsets.values()])
        status = "BUMPED" if np.median(distances) > threshold_px else "ok"
        if status == "ok" and len(offsets) < expected:
            notes.append(f"{expected - len(offsets)} reference(s) not found (occluded?)")
    return CameraCheck(name, status, expected, len(offsets), offsets, notes)


def check_calibration(
    rig: CameraRig,
    images: Mapping[str, object],
    refs: References,
    *,
    threshold_px: float | None = None,
    subpix_window: int = 5,
) -> CheckResult:
    """Compare where each camera sees the references with where the calibration puts them.

    Parameters
    ----------
    rig : assys.CameraRig
        The calibration under test.
    images : mapping of str to ndarray or path
        ``{camera name: picture}``, uint8 arrays or image files. Cameras of the rig without a
        picture are reported as ``'NO VIEW'`` (a check that did not look is no pass).
    refs : References
    threshold_px : float, optional
        Median offset above which a camera counts as bumped (default: the file's, else 2 px).

    Returns
    -------
    CheckResult

    Raises
    ------
    ValueError
        Pictures for cameras the rig does not have, unreadable files, or a picture whose size
        differs from the calibrated image size.
    """
    threshold = threshold_px if threshold_px is not None else (refs.threshold_px or 2.0)
    if not threshold > 0:
        raise ValueError(f"threshold_px must be > 0, got {threshold}")
    unknown = sorted(set(images) - set(rig.names))
    if unknown:
        raise ValueError(f"pictures given for cameras the rig does not have: {unknown} (rig: {rig.names})")
    results = {}
    for name in rig.names:
        camera = rig[name]
        if name not in images:
            results[name] = CameraCheck(name, "NO VIEW", 0, 0, {}, ["no picture given for this camera"])
            continue
        image = images[name]
        if not isinstance(image, np.ndarray):
            image = read_image(image)
        gray = to_gray(image, f"picture of {name}")
        if (gray.shape[1], gray.shape[0]) != tuple(camera.image_size):
            raise ValueError(
                f"picture of {name} is {gray.shape[1]}x{gray.shape[0]} px, the calibration is for "
                f"{camera.image_size[0]}x{camera.image_size[1]} px"
            )
        results[name] = _check_one(name, camera, gray, refs, threshold, subpix_window)
    return CheckResult(results, threshold)


def grab_url_frames(
    urls: Mapping[str, str], username: str | None = None, password: str | None = None, timeout_s: float = 5.0
) -> dict:
    """One fresh picture per camera URL (motion JPEG), ``{name: BGR ndarray}``.

    Raises
    ------
    ValueError
        If the camera module is missing or a camera delivers no picture within ``timeout_s``.
    """
    try:
        from ..cameras.mjpeg import MjpegCamera
    except ImportError as exc:  # the camera client is a separate module of assys
        raise ValueError(f"live views need assys.cameras ({exc})") from None
    clients = {name: MjpegCamera(url, username, password, name=name) for name, url in urls.items()}
    frames = {}
    try:
        for client in clients.values():
            client.start()
        for name, client in clients.items():
            frame = client.wait_for_frame(-1, timeout_s)
            if frame is None:
                health = client.health()
                raise ValueError(
                    f"camera '{name}' ({client.url}) sent no picture within {timeout_s:g} s"
                    + (f": {health.last_error}" if health.last_error else "")
                )
            frames[name] = frame.image
    finally:
        for client in clients.values():
            client.stop()
    return frames
