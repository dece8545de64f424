"""Corner correspondence across three or more calibrated views by epipolar lines.

The Python face of ``cpp/include/assys/matching.hpp`` (the chapter's trinocular algorithm,
section 3.2.2, generalised to N views, with explicit handling of ambiguous candidates and of
ill-conditioned epipolar-line intersections; the header says how).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from . import _core
from .geometry import Camera, _as_points, check_cameras

__all__ = ["match_views", "ViewMatcher"]


class ViewMatcher:
    """Matcher for a fixed set of cameras (fundamental matrices computed once).

    Parameters
    ----------
    cameras : sequence of Camera, at least 3
    tol_px : float
        Tolerance (ideal pixels) to an epipolar line and to the intersection of two lines.
    min_sin_angle : float
        Epipolar lines meeting at |sin(angle)| below this are treated as parallel.
    ambiguity_ratio, ambiguity_margin_px : float
        A competing hypothesis cheaper than ``max(ratio * cost, cost + margin)`` is a tie; both go.
    min_views : int
        Views a match needs (3 = the chapter's triplets).
    """

    def __init__(
        self,
        cameras: Sequence[Camera],
        tol_px: float = 2.0,
        min_sin_angle: float = 0.25,
        ambiguity_ratio: float = 1.5,
        ambiguity_margin_px: float = 0.1,
        min_views: int = 3,
    ):
        cams = check_cameras(cameras, 3, "matching (the third view resolves the epipolar ambiguity)")
        if not tol_px > 0:
            raise ValueError(f"tol_px must be > 0, got {tol_px}")
        if not 2 <= int(min_views) <= len(cams):
            raise ValueError(f"min_views must be between 2 and {len(cams)}, got {min_views}")
        if not 0 <= min_sin_angle < 1:
            raise ValueError(f"min_sin_angle must be in [0, 1), got {min_sin_angle}")
        self.cameras = cams
        self._matcher = _core.ViewMatcher([c.core for c in cams])
        self.options = _core.MatchOptions()
        self.options.tol_px = float(tol_px)
        self.options.min_sin_angle = float(min_sin_angle)
        self.options.ambiguity_ratio = float(ambiguity_ratio)
        self.options.ambiguity_margin_px = float(ambiguity_margin_px)
        self.options.min_views = int(min_views)

    def match(self, corners_per_view: Sequence, undistort: bool = True, return_cost: bool = False):
        """Match corners; see :func:`match_views`."""
        corners = list(corners_per_view)
        if len(corners) != len(self.cameras):
            raise ValueError(f"need one corner array per camera: {len(self.cameras)} cameras, {len(corners)} arrays")
        arrays = [
            _as_points(c, 2, f"corners_per_view[{i}]") if len(c) else np.zeros((0, 2)) for i, c in enumerate(corners)
        ]
        index, cost = self._matcher.match(arrays, self.options, bool(undistort))
        index = index.astype(np.intp)
        return (index, cost) if return_cost else index


def match_views(
    cameras: Sequence[Camera],
    corners_per_view: Sequence,
    tol_px: float = 2.0,
    undistort: bool = True,
    return_cost: bool = False,
    **options,
):
    """Find the corners that are projections of one 3D point in three or more views.

    Parameters
    ----------
    cameras : sequence of Camera, n_views >= 3
    corners_per_view : sequence of array-like (N_v, 2)
        Detected corners per view, distorted pixels (``undistort=True``) or ideal pixels.
    tol_px : float
        Epipolar tolerance, px.
    return_cost : bool
        Also return each match's RMS epipolar distance (M,), px.
    **options
        ``min_sin_angle``, ``ambiguity_ratio``, ``ambiguity_margin_px``, ``min_views`` (see
        :class:`ViewMatcher`).

    Returns
    -------
    index : ndarray of int, shape (M, n_views)
        ``index[m, v]`` is the row in ``corners_per_view[v]`` of match m, or -1 where view v has
        no match. Each corner is in at most one match.
    """
    return ViewMatcher(cameras, tol_px=tol_px, **options).match(corners_per_view, undistort, return_cost)
