"""The checkerboard target: its geometry, its board frame and its detection in an image.

Owns :class:`Checkerboard` (inner-corner counts, square size, the board frame) and
:func:`detect_board` (OpenCV's chessboard finder, sub-pixel refinement, and re-ordering of the
corners into the one canonical order of the board frame, so that corner ``k`` is the same
physical corner in every view and every camera).

Board frame (see docs/calibration.md)
------------------------------------
- ``cols`` x ``rows`` inner corners (points where four squares meet); the board has
  ``(cols + 1) x (rows + 1)`` squares.
- Origin at one inner corner; ``+x`` along a row of ``cols`` corners, ``+y`` along a column of
  ``rows`` corners, ``z = x cross y`` pointing *into* the board (away from a viewer who sees the
  printed face), all in millimetres. Corner ``(i, j)`` is at ``(i * square_mm, j * square_mm, 0)``
  and has index ``k = j * cols + i``.
- The origin is fixed by colour: the square between corners ``(0, 0)`` and ``(1, 1)`` (and the
  outer square diagonally beyond the origin) is **black**. A board whose ``cols + rows`` is odd
  (e.g. 9x6) has this corner square black at one end of the diagonal only, so the origin is
  unambiguous; with ``cols + rows`` even, the two ends look alike and 180-degree turns of the
  board cannot be told apart (fine for intrinsics, refused for extrinsics).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

__all__ = ["BoardDetection", "BoardNotFound", "Checkerboard", "detect_board", "parse_board_size", "to_gray"]


class BoardNotFound(ValueError):
    """The board could not be found (or not unambiguously) in an image; the message says why."""


def parse_board_size(text: str) -> tuple[int, int]:
    """``'9x6'`` to ``(9, 6)`` inner corners (cols, rows).

    Raises
    ------
    ValueError
        If the text is not ``<cols>x<rows>`` with both counts >= 2.
    """
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not match:
        raise ValueError(f"board size must be '<cols>x<rows>' inner corners, e.g. '9x6', got {text!r}")
    cols, rows = int(match.group(1)), int(match.group(2))
    if cols < 2 or rows < 2:
        raise ValueError(f"a board needs at least 2x2 inner corners, got {cols}x{rows}")
    return cols, rows


@dataclass(frozen=True)
class Checkerboard:
    """A planar checkerboard target.

    Parameters
    ----------
    cols, rows : int
        Inner corners along the board x and y axes (>= 2 each).
    square_mm : float
        Side of one square, mm.
    """

    cols: int
    rows: int
    square_mm: float

    def __post_init__(self):
        for label, value in (("cols", self.cols), ("rows", self.rows)):
            if not isinstance(value, (int, np.integer)) or value < 2:
                raise ValueError(f"board {label} must be an integer >= 2 (inner corners), got {value!r}")
        try:
            square = float(self.square_mm)
        except (TypeError, ValueError):
            raise ValueError(f"square_mm must be a number, got {self.square_mm!r}") from None
        if not np.isfinite(square) or square <= 0:
            raise ValueError(f"square_mm must be positive and finite, got {self.square_mm!r}")
        object.__setattr__(self, "square_mm", square)
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "rows", int(self.rows))

    @classmethod
    def from_text(cls, size: str, square_mm: float) -> "Checkerboard":
        """Board from ``'9x6'`` and the square size in mm."""
        cols, rows = parse_board_size(size)
        return cls(cols, rows, square_mm)

    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(cols, rows)`` as OpenCV's ``patternSize``."""
        return (self.cols, self.rows)

    @property
    def n_corners(self) -> int:
        return self.cols * self.rows

    @property
    def origin_is_unique(self) -> bool:
        """True if the colour rule fixes the origin (``cols + rows`` odd)."""
        return (self.cols + self.rows) % 2 == 1

    @property
    def size_mm(self) -> tuple[float, float]:
        """Extent of the inner-corner grid ``((cols - 1) * s, (rows - 1) * s)``, mm."""
        return ((self.cols - 1) * self.square_mm, (self.rows - 1) * self.square_mm)

    def corner_grid(self) -> np.ndarray:
        """Integer grid coordinates ``(i, j)`` of every corner, shape (n_corners, 2), index order."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        return np.stack([i.ravel(), j.ravel()], axis=1)

    def object_points(self) -> np.ndarray:
        """Corners in the board frame, shape (n_corners, 3), mm, ``z = 0``."""
        grid = self.corner_grid().astype(np.float64) * self.square_mm
        return np.hstack([grid, np.zeros((self.n_corners, 1))])

    def corners_world(self, world_from_board) -> np.ndarray:
        """Corners in the world frame, shape (n_corners, 3), mm, for a 4x4 ``world_from_board``."""
        m = np.asarray(world_from_board, dtype=np.float64)
        if m.shape != (4, 4):
            raise ValueError(f"world_from_board must be a 4x4 matrix, got shape {m.shape}")
        return self.object_points() @ m[:3, :3].T + m[:3, 3]

    def index(self, i: int, j: int) -> int:
        """Index of corner ``(i, j)``; raises ValueError outside the grid."""
        if not (0 <= i < self.cols and 0 <= j < self.rows):
            raise ValueError(
                f"corner ({i}, {j}) is outside a {self.cols}x{self.rows} board "
                f"(i in 0..{self.cols - 1}, j in 0..{self.rows - 1})"
            )
        return j * self.cols + i

    def __str__(self) -> str:
        return f"{self.cols}x{self.rows} board, {self.square_mm:g} mm squares"


@dataclass(frozen=True)
class BoardDetection:
    """Corners of one board found in one image.

    Attributes
    ----------
    corners : ndarray, shape (n_corners, 2)
        Distorted pixels (x right, y down) of the inner corners in the board's canonical order.
    image_size : (int, int)
        ``(width, height)`` of the image, px.
    origin_unique : bool
        Whether the corner order is fixed by the board colours (see module docstring).
    """

    corners: np.ndarray
    image_size: tuple[int, int]
    origin_unique: bool


def to_gray(image, what: str = "image") -> np.ndarray:
    """A uint8 grey image from uint8 HxW, HxWx1, HxWx3 (BGR) or HxWx4 (BGRA)."""
    import cv2

    if not isinstance(image, np.ndarray):
        raise ValueError(f"{what} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"{what} must be uint8, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        gray = image
    elif image.ndim == 3 and image.shape[2] == 3:
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    elif image.ndim == 3 and image.shape[2] == 4:
        gray = cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    else:
        raise ValueError(f"{what} must be HxW, HxWx3 or HxWx4, got shape {image.shape}")
    if gray.shape[0] < 8 or gray.shape[1] < 8:
        raise ValueError(f"{what} is too small to hold a board: {gray.shape[1]}x{gray.shape[0]} px")
    return np.ascontiguousarray(gray)


def _square_mean(gray: np.ndarray, homography: np.ndarray, center_ij: tuple[float, float]) -> float:
    """Mean grey level in the middle of the square centred at grid point ``center_ij``."""
    import cv2

    # A 5x5 lattice over the inner half of the square: robust to the corner blur.
    offsets = np.linspace(-0.25, 0.25, 5)
    grid = np.array([[center_ij[0] + dx, center_ij[1] + dy] for dx in offsets for dy in offsets])
    uv = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), homography).reshape(-1, 2)
    h, w = gray.shape
    cols = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
    rows = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
    return float(gray[rows, cols].mean())


def canonical_order(gray: np.ndarray, board: Checkerboard, corners: np.ndarray) -> tuple[np.ndarray, bool]:
    """Re-order detected corners into the board frame's order.

    OpenCV may return the grid starting at any of its ends and with either handedness. Of the
    re-labellings of the grid that keep its shape, keep the ones in which the board is seen
    from its printed face (board x cross board y points away from the camera, i.e. a positive
    image-plane cross product with y down), then pick the one whose origin square is black.

    Returns
    -------
    corners : ndarray, shape (n_corners, 2)
    unique : bool
        False when the colours cannot decide (``cols + rows`` even, or too little contrast).
    """
    import cv2

    cols, rows = board.cols, board.rows
    grid_uv = corners.reshape(rows, cols, 2)
    candidates = [grid_uv, grid_uv[::-1, ::-1], grid_uv[:, ::-1], grid_uv[::-1, :]]
    if cols == rows:  # transposes keep the shape too
        candidates += [c.transpose(1, 0, 2) for c in candidates]
    facing = []
    for cand in candidates:
        dx = cand[0, -1] - cand[0, 0]
        dy = cand[-1, 0] - cand[0, 0]
        if dx[0] * dy[1] - dx[1] * dy[0] > 0:
            facing.append(cand)
    if not facing:  # numerically degenerate (board seen edge-on): keep OpenCV's order
        return corners.reshape(-1, 2), False
    if len(facing) == 1:
        return facing[0].reshape(-1, 2), board.origin_is_unique
    grid_ij = board.corner_grid().astype(np.float64)
    darkness = []
    for cand in facing:
        homography, _ = cv2.findHomography(grid_ij, cand.reshape(-1, 2).astype(np.float64), 0)
        if homography is None:
            return facing[0].reshape(-1, 2), False
        darkness.append(_square_mean(gray, homography, (0.5, 0.5)))
    best = int(np.argmin(darkness))
    spread = max(darkness) - min(darkness)
    unique = board.origin_is_unique and spread > 20.0
    return facing[best].reshape(-1, 2), unique


def detect_board(image, board: Checkerboard, subpix_window: int = 5, what: str = "image") -> BoardDetection:
    """Find the board's inner corners in an image, refined to sub-pixel accuracy.

    Parameters
    ----------
    image : ndarray, uint8, shape (H, W) or (H, W, 3) BGR
    board : Checkerboard
    subpix_window : int
        Half size of the ``cv2.cornerSubPix`` search window, px (5 means an 11x11 window).
        It must stay below half the smallest square in the image.
    what : str
        Name of the image for messages (e.g. its file name).

    Returns
    -------
    BoardDetection
        Corners in canonical board order (see :func:`canonical_order`).

    Raises
    ------
    BoardNotFound
        If the full grid of ``cols x rows`` corners is not found.
    ValueError
        On an image of the wrong type or shape.
    """
    import cv2

    gray = to_gray(image, what)
    if int(subpix_window) < 1:
        raise ValueError(f"subpix_window must be >= 1 px, got {subpix_window}")
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
    if not found or corners is None or len(corners) != board.n_corners:
        raise BoardNotFound(
            f"{what}: no complete {board.cols}x{board.rows} board found "
            f"(all {board.n_corners} inner corners must be visible, in focus and lit)"
        )
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.1)
    win = int(subpix_window)
    corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), criteria).reshape(-1, 2).astype(np.float64)
    ordered, unique = canonical_order(gray, board, corners)
    height, width = gray.shape
    return BoardDetection(np.ascontiguousarray(ordered), (width, height), unique)
