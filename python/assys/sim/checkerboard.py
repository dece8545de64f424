"""Simulated checkerboard views: what a real camera would see of a board at a known pose.

Owns the rendering of a :class:`~assys.calibration.board.Checkerboard` through an
:class:`assys.Camera` (its intrinsics, lens distortion and ``cam_from_world`` pose) into an 8-bit
picture, together with the exact ground-truth projections of the inner corners, and helpers that
choose board poses for calibration sessions. The simulated cell uses it to give every camera a
checkerboard view, so the whole calibration workflow runs without hardware.

Rendering is by ray casting: every sub-pixel sample of the *distorted* image is undistorted (the
camera core's Newton inverse), cast as a ray, intersected with the board plane and coloured by
the square it hits. The samples of a pixel (an n-rooks lattice, so edges along the pixel grid
are not quantised) are averaged, then optional Gaussian blur and noise are applied. Only pixels
in the board's bounding box are cast. The ground truth is ``camera.project`` of the corners, independent of the renderer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..calibration.board import Checkerboard
from ..geometry import Camera, CameraRig
from ..transforms import rotation_from_wpr

__all__ = ["BoardView", "intrinsics_board_poses", "render_board", "render_board_views"]


@dataclass(frozen=True)
class BoardView:
    """One rendered view of a board.

    Attributes
    ----------
    image : ndarray, uint8, shape (H, W, 3) BGR or (H, W)
    corners : ndarray, shape (n_corners, 2)
        Exact distorted pixel positions of the inner corners, board index order; NaN rows for
        corners behind the camera.
    visible : ndarray of bool, shape (n_corners,)
        Corner in front of the camera, inside the image and on the printed (front) face.
    world_from_board : ndarray, shape (4, 4)
    """

    image: np.ndarray
    corners: np.ndarray
    visible: np.ndarray
    world_from_board: np.ndarray

    @property
    def all_visible(self) -> bool:
        return bool(self.visible.all())


_RAY_CACHE: dict = {}


def _sample_offsets(supersample: int) -> tuple[np.ndarray, np.ndarray]:
    """``supersample**2`` sample offsets inside a pixel (px from its centre), a rank-1 lattice.

    Every sample has its own x and its own y (an "n-rooks" pattern), so an edge parallel to the
    pixel grid is resolved in steps of ``1 / supersample**2`` px instead of ``1 / supersample``:
    a regular grid would bias corners of axis-aligned boards by up to a sixth of a pixel.
    """
    count = supersample * supersample
    step = max(1, int(round(count * 0.618)))
    while np.gcd(step, count) != 1:
        step += 1
    k = np.arange(count)
    return (k + 0.5) / count - 0.5, ((k * step) % count + 0.5) / count - 0.5


def _camera_rays(camera: Camera, supersample: int) -> np.ndarray:
    """Unit-free ray directions in the camera frame for every sub-pixel sample, shape (H*W*s*s, 3).

    Cached per intrinsics: rendering many board poses for one camera undistorts only once.
    """
    key = (camera.K.tobytes(), camera.dist.tobytes(), camera.image_size, supersample)
    rays = _RAY_CACHE.get(key)
    if rays is not None:
        return rays
    width, height = camera.image_size
    offsets_u, offsets_v = _sample_offsets(supersample)
    u = np.arange(width)[None, :, None] + offsets_u[None, None, :]
    v = np.arange(height)[:, None, None] + offsets_v[None, None, :]
    u, v = np.broadcast_arrays(u, v)
    ideal = camera.undistort_points(np.stack([u.ravel(), v.ravel()], axis=1))
    k_inv = np.linalg.inv(camera.K)
    rays = np.hstack([ideal, np.ones((ideal.shape[0], 1))]) @ k_inv.T
    if len(_RAY_CACHE) > 8:
        _RAY_CACHE.clear()
    _RAY_CACHE[key] = rays
    return rays


def _board_window(camera: Camera, world_from_board: np.ndarray, extent: tuple) -> tuple[int, int, int, int]:
    """Pixel box ``(x0, x1, y0, y1)`` (end exclusive) that can contain the board; rays outside it
    cannot hit the board, so rendering skips them. The whole image when in doubt (board partly
    behind the camera)."""
    width, height = camera.image_size
    lo_x, hi_x, lo_y, hi_y = extent
    t = np.linspace(0.0, 1.0, 41)
    edges = np.concatenate(
        [
            np.stack([lo_x + (hi_x - lo_x) * t, np.full_like(t, lo_y)], 1),
            np.stack([lo_x + (hi_x - lo_x) * t, np.full_like(t, hi_y)], 1),
            np.stack([np.full_like(t, lo_x), lo_y + (hi_y - lo_y) * t], 1),
            np.stack([np.full_like(t, hi_x), lo_y + (hi_y - lo_y) * t], 1),
        ]
    )
    outline = np.hstack([edges, np.zeros((len(edges), 1))]) @ world_from_board[:3, :3].T + world_from_board[:3, 3]
    cam_z = outline @ camera.R[2] + camera.t[2]
    uv = camera.project(outline)
    if not (np.all(cam_z > 1e-6) and np.all(np.isfinite(uv))):
        return 0, width, 0, height
    # Distortion can bend the outline outwards of the edge samples; 3 px of slack covers it.
    x0 = int(np.clip(np.floor(uv[:, 0].min()) - 3, 0, width))
    x1 = int(np.clip(np.ceil(uv[:, 0].max()) + 4, 0, width))
    y0 = int(np.clip(np.floor(uv[:, 1].min()) - 3, 0, height))
    y1 = int(np.clip(np.ceil(uv[:, 1].max()) + 4, 0, height))
    return x0, x1, y0, y1


def render_board(
    camera: Camera,
    board: Checkerboard,
    world_from_board,
    *,
    supersample: int = 3,
    blur_sigma_px: float = 0.0,
    noise_sigma: float = 0.0,
    rng=None,
    margin_mm: float | None = None,
    black: float = 25.0,
    white: float = 225.0,
    background: float = 110.0,
    back_face: float = 80.0,
    channels: int = 3,
) -> BoardView:
    """Render the board as ``camera`` sees it.

    Parameters
    ----------
    camera : assys.Camera
        Intrinsics, distortion, ``cam_from_world`` and image size of the viewing camera.
    board : Checkerboard
    world_from_board : array-like, shape (4, 4)
        Board pose in the world (robot base) frame, mm. See the board frame in
        :mod:`assys.calibration.board`.
    supersample : int
        Samples per pixel along each axis (anti-aliasing); 1 gives hard, aliased edges.
    blur_sigma_px : float
        Gaussian blur (defocus) applied after sampling, px; 0 for none.
    noise_sigma : float
        Standard deviation of additive Gaussian noise, grey levels; 0 for none.
    rng : numpy.random.Generator or int, optional
        Source of the noise (a seed makes the picture reproducible).
    margin_mm : float, optional
        White border around the squares, mm (default: one square).
    black, white, background, back_face : float
        Grey levels of the dark squares, light squares and border, everything off the board, and
        the unprinted back of the board.
    channels : int
        3 for a BGR picture like the cameras deliver, 1 for a grey (H, W) array.

    Returns
    -------
    BoardView
    """
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be an assys.Camera, got {type(camera).__name__}")
    if not isinstance(board, Checkerboard):
        raise ValueError(f"board must be a Checkerboard, got {type(board).__name__}")
    world_from_board = np.asarray(world_from_board, dtype=np.float64)
    if world_from_board.shape != (4, 4) or not np.all(np.isfinite(world_from_board)):
        raise ValueError(f"world_from_board must be a finite 4x4 matrix, got shape {world_from_board.shape}")
    if int(supersample) < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    if channels not in (1, 3):
        raise ValueError(f"channels must be 1 or 3, got {channels}")
    supersample = int(supersample)
    square = board.square_mm
    margin = square if margin_mm is None else float(margin_mm)

    # Rays and the camera centre in the board frame.
    cam_from_world = np.eye(4)
    cam_from_world[:3, :3], cam_from_world[:3, 3] = camera.R, camera.t
    board_from_cam = np.linalg.inv(cam_from_world @ world_from_board)
    width, height = camera.image_size
    count = supersample * supersample
    lo_x, hi_x = -square - margin, board.cols * square + margin
    lo_y, hi_y = -square - margin, board.rows * square + margin
    x0, x1, y0, y1 = _board_window(camera, world_from_board, (lo_x, hi_x, lo_y, hi_y))
    picture = np.full((height, width), float(background))
    origin = board_from_cam[:3, 3]
    front = origin[2] < 0  # the camera is on the printed side (board z points away from it)
    if x1 > x0 and y1 > y0:
        rays_cam = _camera_rays(camera, supersample).reshape(height, width, count, 3)[y0:y1, x0:x1].reshape(-1, 3)
        dirs = rays_cam @ board_from_cam[:3, :3].T
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = -origin[2] / dirs[:, 2]
            x = origin[0] + depth * dirs[:, 0]
            y = origin[1] + depth * dirs[:, 1]
        hits = np.isfinite(depth) & (depth > 0)
        on_board = hits & (x >= lo_x) & (x <= hi_x) & (y >= lo_y) & (y <= hi_y)
        in_squares = on_board & (x >= -square) & (x < board.cols * square) & (y >= -square) & (y < board.rows * square)
        with np.errstate(invalid="ignore"):
            parity = (np.floor(x / square) + np.floor(y / square)) % 2 == 0  # square (-1, -1): black
        values = np.full(dirs.shape[0], float(background))
        if front:
            values[on_board] = white
            values[in_squares & parity] = black
        else:
            values[on_board] = back_face
        picture[y0:y1, x0:x1] = values.reshape(y1 - y0, x1 - x0, count).mean(axis=2)
    if blur_sigma_px > 0:
        import cv2

        picture = cv2.GaussianBlur(picture, (0, 0), float(blur_sigma_px))
    if noise_sigma > 0:
        generator = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        picture = picture + generator.normal(0.0, float(noise_sigma), picture.shape)
    image = np.clip(np.rint(picture), 0, 255).astype(np.uint8)
    if channels == 3:
        image = np.repeat(image[:, :, None], 3, axis=2)

    corners_world = board.corners_world(world_from_board)
    corners = camera.project(corners_world)
    visible = np.isfinite(corners[:, 0]) & camera.in_image(corners, margin_px=1.0) & front
    return BoardView(image, corners, visible, world_from_board)


def render_board_views(
    rig: CameraRig | Mapping[str, Camera], board: Checkerboard, world_from_board, **options
) -> dict[str, BoardView]:
    """Render one board pose for every camera of a rig: ``{camera name: BoardView}``.

    ``options`` are passed to :func:`render_board`; a seeded ``rng`` gives each camera its own
    noise stream.
    """
    items = list(rig.items()) if isinstance(rig, Mapping) else [(cam.name, cam) for cam in rig]
    rng = options.pop("rng", None)
    generator = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    return {name: render_board(cam, board, world_from_board, rng=generator, **options) for name, cam in items}


def intrinsics_board_poses(
    camera: Camera,
    board: Checkerboard,
    n_views: int,
    rng=None,
    *,
    distance_mm: tuple[float, float] | None = None,
    max_tilt_deg: float = 45.0,
    margin_px: float = 12.0,
    max_tries: int = 2000,
) -> list[np.ndarray]:
    """Board poses a careful user would show a camera for intrinsic calibration.

    Board centres are spread over a grid of image regions (coverage), tilted up to
    ``max_tilt_deg`` about a random in-plane axis, every corner inside the image by at least
    ``margin_px``.

    Parameters
    ----------
    camera : assys.Camera
    board : Checkerboard
    n_views : int
    rng : numpy.random.Generator or int, optional
    distance_mm : (float, float), optional
        Range of board-centre distances from the camera, mm (default: the board fills 40-70 % of
        the image width).

    Returns
    -------
    list of ndarray, shape (4, 4)
        ``world_from_board`` matrices, mm.

    Raises
    ------
    ValueError
        If no admissible pose is found within ``max_tries`` attempts.
    """
    generator = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    width, height = camera.image_size
    fx = camera.K[0, 0]
    board_w = (board.cols + 1) * board.square_mm
    if distance_mm is None:
        distance_mm = (fx * board_w / (0.7 * width), fx * board_w / (0.4 * width))
    world_from_cam = np.eye(4)
    world_from_cam[:3, :3] = camera.R.T
    world_from_cam[:3, 3] = camera.center_world
    k_inv = np.linalg.inv(camera.K)
    grid_cols, grid_rows = 3, 3
    centre_board = np.array([(board.cols - 1) * board.square_mm / 2, (board.rows - 1) * board.square_mm / 2, 0.0])
    poses: list[np.ndarray] = []
    tries = 0
    failures_in_cell = 0
    while len(poses) < n_views:
        tries += 1
        if tries > max_tries:
            raise ValueError(
                f"found only {len(poses)} of {n_views} board poses fully inside the image; "
                "use a smaller board or a wider distance range"
            )
        cell = len(poses) % (grid_cols * grid_rows)
        # Aim at the cell's part of the image; pull the aim towards the centre after misses.
        pull = min(1.0, failures_in_cell / 40.0)
        fu = (cell % grid_cols + generator.uniform(0.2, 0.8)) / grid_cols
        fv = (cell // grid_cols + generator.uniform(0.2, 0.8)) / grid_rows
        cu = (0.5 + (fu - 0.5) * (1.0 - pull)) * width
        cv = (0.5 + (fv - 0.5) * (1.0 - pull)) * height
        ray = k_inv @ np.array([cu, cv, 1.0])
        ray /= np.linalg.norm(ray)
        distance = generator.uniform(*distance_mm)
        centre_cam = ray * distance
        # Facing the camera: board z along the viewing ray, x roughly along image x.
        z = ray
        x = np.cross(np.array([0.0, 1.0, 0.0]), z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        facing = np.column_stack([x, y, z])
        axis_angle = generator.uniform(0, 360)
        tilt = generator.uniform(-max_tilt_deg, max_tilt_deg)
        spin = generator.uniform(-25, 25)
        tilt_rot = rotation_from_wpr(tilt * np.cos(np.radians(axis_angle)), tilt * np.sin(np.radians(axis_angle)), spin)
        cam_from_board = np.eye(4)
        cam_from_board[:3, :3] = facing @ tilt_rot
        cam_from_board[:3, 3] = centre_cam - cam_from_board[:3, :3] @ centre_board
        world_from_board = world_from_cam @ cam_from_board
        pts = board.corners_world(world_from_board)
        # the outer squares must be in view too, or the finder cannot close the grid
        outer = (
            np.array([[-1, -1], [board.cols, -1], [-1, board.rows], [board.cols, board.rows]], float) * board.square_mm
        )
        outer_world = np.hstack([outer, np.zeros((4, 1))]) @ world_from_board[:3, :3].T + world_from_board[:3, 3]
        uv = camera.project(np.vstack([pts, outer_world]))
        if np.isfinite(uv).all() and camera.in_image(uv, margin_px=margin_px).all():
            poses.append(world_from_board)
            failures_in_cell = 0
        else:
            failures_in_cell += 1
    return poses
