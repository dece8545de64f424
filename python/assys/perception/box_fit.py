"""From triangulated 3D corner candidates to an :class:`assys.Box` standing on the floor.

The chapter (section 3.3.2, step 6) orders the reconstructed upper corners into "a structured
set that describes the location of the obstacle". Here: pick the top-face points (the highest
horizontal cluster), order them around their centroid, fit a rectangle by least squares (3
corners suffice when one is hidden, e.g. by the arm: the fourth is implied by the right angle),
check that it really is a rectangle, and report the residual as the uncertainty. A fit that
fails a check is refused with the reason, never returned.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..box import Box

__all__ = [
    "BoxFitConfig",
    "BoxFit",
    "BoxFitError",
    "ImageRefinement",
    "select_top_face",
    "fit_box_from_top_corners",
    "refine_box_in_images",
    "perturbed_camera",
    "calibration_corner_covariance",
]


class BoxFitError(ValueError):
    """The points do not make a trustworthy box; the message says why."""


@dataclass(frozen=True)
class BoxFitConfig:
    """Tolerances of the top-face fit (mm, degrees)."""

    min_height_mm: float = 60.0  # top-face candidates must be this far above the floor
    plane_tolerance_mm: float = 15.0  # top corners agree in height within this
    angle_tolerance_deg: float = 6.0  # corner angles are 90 deg within this
    max_residual_mm: float = 8.0  # RMS distance of the corners to the fitted rectangle
    min_edge_mm: float = 40.0
    max_edge_mm: float = 1500.0
    duplicate_mm: float = 20.0  # two candidates closer than this are one corner


@dataclass(frozen=True)
class BoxFit:
    """A fitted box, the corners used (ordered counter-clockwise from above), the RMS residual."""

    box: Box
    top_corners: np.ndarray  # (3 or 4, 3) measured, mm
    n_measured: int
    residual_mm: float


def select_top_face(points: np.ndarray, config: BoxFitConfig = BoxFitConfig()) -> np.ndarray:
    """The candidate points (N, 3) of the top face: the highest height cluster with >= 3 points.

    Points below ``min_height_mm`` are floor or bottom corners; near-duplicates are merged.
    Raises BoxFitError when no cluster of three points exists.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[pts[:, 2] >= config.min_height_mm]
    if len(pts) < 3:
        raise BoxFitError(f"too few corners above the floor: {len(pts)} (need 3 of the top face)")
    order = np.argsort(-pts[:, 2])
    pts = pts[order]
    best = None
    for i in range(len(pts)):
        cluster = pts[np.abs(pts[:, 2] - pts[i, 2]) <= config.plane_tolerance_mm]
        merged = []
        for p in cluster:
            if all(np.linalg.norm(p - q) > config.duplicate_mm for q in merged):
                merged.append(p)
        if len(merged) >= 3:
            best = np.array(merged)
            break  # highest first: the top face is the highest horizontal cluster
    if best is None:
        raise BoxFitError("no three corners at a common height: the top face was not reconstructed")
    return best


def _order_ccw(points: np.ndarray) -> np.ndarray:
    c = points[:, :2].mean(axis=0)
    angles = np.arctan2(points[:, 1] - c[1], points[:, 0] - c[0])
    return points[np.argsort(angles)]


def _corner_angle_deg(prev_pt, corner, next_pt) -> float:
    u, v = prev_pt[:2] - corner[:2], next_pt[:2] - corner[:2]
    cos = u @ v / (np.linalg.norm(u) * np.linalg.norm(v))
    return float(np.degrees(np.arccos(np.clip(cos, -1, 1))))


def fit_box_from_top_corners(top: np.ndarray, config: BoxFitConfig = BoxFitConfig()) -> BoxFit:
    """Fit a floor-standing, z-rotated box to 3 or 4 top-face corners (mm).

    Raises
    ------
    BoxFitError
        Wrong number of corners, not planar, not rectangular, implausible size, or residual too large.
    """
    top = np.asarray(top, dtype=float)
    if top.ndim != 2 or top.shape[1] != 3 or len(top) not in (3, 4):
        raise BoxFitError(f"a top face needs 3 or 4 corners, got {len(top)}")
    if np.ptp(top[:, 2]) > config.plane_tolerance_mm:
        raise BoxFitError(f"top corners are not level: heights spread {np.ptp(top[:, 2]):.1f} mm")
    n_measured = len(top)
    if n_measured == 3:
        # The hidden corner is opposite the right-angled one.
        angles = [_corner_angle_deg(top[(k - 1) % 3], top[k], top[(k + 1) % 3]) for k in range(3)]
        k = int(np.argmin(np.abs(np.array(angles) - 90.0)))
        if abs(angles[k] - 90.0) > config.angle_tolerance_deg:
            raise BoxFitError(f"three top corners without a right angle (closest {angles[k]:.1f} deg)")
        a, b, c = top[(k - 1) % 3], top[k], top[(k + 1) % 3]
        corners = np.vstack([a, b, c, a + c - b])
    else:
        corners = top
    corners = _order_ccw(corners)
    for k in range(4):
        angle = _corner_angle_deg(corners[k - 1], corners[k], corners[(k + 1) % 4])
        if abs(angle - 90.0) > config.angle_tolerance_deg:
            raise BoxFitError(f"top face is not a rectangle: a corner angle is {angle:.1f} deg")
    xy = corners[:, :2]
    centre = xy.mean(axis=0)
    # Edge k rotated back by k * 90 deg points along the rectangle's x axis; average on the circle.
    direction = np.zeros(2)
    for k in range(4):
        e = xy[(k + 1) % 4] - xy[k]
        t = -k * np.pi / 2
        direction += np.array([np.cos(t) * e[0] - np.sin(t) * e[1], np.sin(t) * e[0] + np.cos(t) * e[1]])
    yaw = np.arctan2(direction[1], direction[0])
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    local = (xy - centre) @ rot
    half = np.abs(local).mean(axis=0)
    # Each measured corner belongs to the fitted corner with the same sign pattern.
    signs = np.sign(local)
    residual_xy = local - signs * half
    height = float(corners[:, 2].mean())
    residual = np.sqrt(np.mean(np.sum(residual_xy**2, axis=1) + (corners[:, 2] - height) ** 2))
    if not np.all(np.abs(signs) == 1) or len({tuple(s) for s in signs}) != 4:
        raise BoxFitError("top corners do not surround their centre like a rectangle's")
    size_xy = 2 * half
    if size_xy.min() < config.min_edge_mm or size_xy.max() > config.max_edge_mm:
        raise BoxFitError(f"implausible top face size {size_xy.round(1).tolist()} mm")
    if height < config.min_height_mm:
        raise BoxFitError(f"top face only {height:.1f} mm above the floor")
    if residual > config.max_residual_mm:
        raise BoxFitError(f"rectangle fit residual {residual:.1f} mm exceeds {config.max_residual_mm} mm")
    # A 3-corner fit has no redundancy in the plane: report the residual floor of one corner's noise.
    uncertainty = residual if n_measured == 4 else max(residual, 0.5 * config.max_residual_mm)
    box = Box(
        np.array([centre[0], centre[1], height / 2.0]),
        np.array([size_xy[0], size_xy[1], height]),
        float(np.degrees(yaw)),
        uncertainty_mm=float(uncertainty),
    )
    return BoxFit(box, _order_ccw(top), n_measured, float(residual))


@dataclass(frozen=True)
class ImageRefinement:
    """Outcome of :func:`refine_box_in_images`."""

    box: Box
    residual_px: float  # RMS image residual of the used corners
    n_observations: int  # detected corners used (each a 2D observation)
    corner_sigma_mm: float  # 1-sigma position uncertainty of a top corner, from the residuals
    params: np.ndarray = None  # (cx, cy, height, yaw rad, size a, size b) at the optimum
    observations: tuple = ()  # (view, top corner k, detected pixel (2,)) used
    corner_cov_mm2: np.ndarray = None  # (12, 12) covariance of the 4 top corners from the residuals


def _top_corners_from_params(p: np.ndarray) -> np.ndarray:
    cx, cy, h, yaw, a, b = p
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[-a, -b], [a, -b], [a, b], [-a, b]]) / 2.0
    xy = local @ np.array([[c, s], [-s, c]]) + [cx, cy]
    return np.column_stack([xy, np.full(4, h)])


def refine_box_in_images(
    box: Box, cameras, corners_per_view, search_px: float = 3.0, iterations: int = 8
) -> ImageRefinement | None:
    """Adjust the box (centre x, y, height, yaw, top size) to the detected corners of all views.

    Triangulation uses only corners matched in three views; this model fit uses every detected
    corner within ``search_px`` of a predicted top corner, in any view, and minimises the image
    residual (Gauss-Newton with Levenberg damping, numerical Jacobian). Returns None when fewer
    than 5 observations are available (then the triangulated fit stands).
    """
    p = np.array(
        [box.center_mm[0], box.center_mm[1], box.size_mm[2], np.radians(box.yaw_deg), box.size_mm[0], box.size_mm[1]]
    )
    predicted = [cam.project(_top_corners_from_params(p)) for cam in cameras]
    obs = []  # (view, corner k, detected pixel)
    for v, (pred, det) in enumerate(zip(predicted, corners_per_view)):
        det = np.asarray(det, float).reshape(-1, 2)
        if not len(det):
            continue
        used = set()
        for k in range(4):
            if not np.all(np.isfinite(pred[k])):
                continue
            d = np.linalg.norm(det - pred[k], axis=1)
            j = int(np.argmin(d))
            if d[j] <= search_px and j not in used:
                used.add(j)
                obs.append((v, k, det[j]))
    if len(obs) < 5:
        return None
    views = sorted({o[0] for o in obs})
    view_of = np.array([o[0] for o in obs])
    corner_of = np.array([o[1] for o in obs])
    detected = np.array([o[2] for o in obs], float)

    def residuals_many(param_sets):
        """Residual vectors (n, 2 * len(obs)) of n parameter sets: one projection per view."""
        tops = np.concatenate([_top_corners_from_params(q) for q in param_sets])  # (4 n, 3)
        n = len(param_sets)
        proj = np.empty((len(cameras), n, 4, 2))
        for v in views:
            proj[v] = cameras[v].project(tops).reshape(n, 4, 2)
        return (proj[view_of, :, corner_of].transpose(1, 0, 2) - detected).reshape(n, -1)

    def residuals(params):
        return residuals_many([params])[0]

    def jacobian(params, r0):
        r = residuals_many([params + step * e for e in np.eye(6)])
        return ((r - r0) / step[:, None]).T

    step = np.array([0.05, 0.05, 0.05, 1e-4, 0.05, 0.05])
    lam = 1e-3
    r = residuals(p)
    for _ in range(iterations):
        J = jacobian(p, r)
        JtJ = J.T @ J
        g = J.T @ r
        try:
            delta = -np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ) + 1e-9), g)
        except np.linalg.LinAlgError:
            return None
        candidate = p + delta
        r_new = residuals(candidate)
        if r_new @ r_new < r @ r:
            p, r, lam = candidate, r_new, lam * 0.3
            if np.abs(delta[:3]).max() < 1e-3 and abs(delta[3]) < 1e-6:
                break
        else:
            lam *= 10.0
    m = len(r)
    dof = max(1, m - 6)
    sigma2 = float(r @ r) / dof
    J = jacobian(p, r)
    try:
        cov = sigma2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return None
    # Propagate to the corner positions (numerically) for a per-corner sigma in mm.
    base = _top_corners_from_params(p).ravel()
    Jc = np.column_stack(
        [(_top_corners_from_params(p + step * e).ravel() - base) / step[i] for i, e in enumerate(np.eye(6))]
    )
    corner_cov = Jc @ cov @ Jc.T
    corner_sigma = float(np.sqrt(max(np.trace(corner_cov[3 * k : 3 * k + 3, 3 * k : 3 * k + 3]) for k in range(4))))
    if p[4] <= 0 or p[5] <= 0 or p[2] <= 0:
        return None
    refined = Box(
        np.array([p[0], p[1], p[2] / 2.0]),
        np.array([p[4], p[5], p[2]]),
        float(np.degrees(p[3])),
        uncertainty_mm=corner_sigma,
    )
    return ImageRefinement(refined, float(np.sqrt(r @ r / m)), len(obs), corner_sigma, p.copy(), tuple(obs), corner_cov)


_PARAM_STEP = np.array([0.05, 0.05, 0.05, 1e-4, 0.05, 0.05])


def perturbed_camera(camera, delta_center_mm=(0.0, 0.0, 0.0), delta_rotation_deg=(0.0, 0.0, 0.0)):
    """``camera`` moved by ``delta_center_mm`` and turned by the world-frame rotation vector
    ``delta_rotation_deg`` about its own centre (intrinsics unchanged)."""
    from ..geometry import Camera

    rvec = np.radians(np.asarray(delta_rotation_deg, float)).reshape(3, 1)
    turn = cv2.Rodrigues(rvec)[0]
    R = camera.R @ turn.T  # world_from_cam' = turn @ world_from_cam
    center = camera.center_world + np.asarray(delta_center_mm, float)
    return Camera(camera.K, camera.dist, R, -R @ center, camera.image_size, camera.name)


def _perturbed_model(camera, delta_center_mm=(0.0, 0.0, 0.0), delta_rotation_deg=(0.0, 0.0, 0.0)):
    """The C++ model of :func:`perturbed_camera` (same pose arithmetic), without the Python
    wrapper's validation of an already valid camera: 18 of them per refined box."""
    from .. import _core

    rvec = np.radians(np.asarray(delta_rotation_deg, float)).reshape(3, 1)
    R = camera.R @ cv2.Rodrigues(rvec)[0].T
    center = camera.center_world + np.asarray(delta_center_mm, float)
    width, height = camera.image_size
    return _core.CameraModel(camera.K, camera.dist, R, -R @ center, int(width), int(height))


def calibration_corner_covariance(
    refinement: ImageRefinement, cameras, shift_mm: float, angle_deg: float
) -> np.ndarray:
    """Covariance (12, 12) of the refined box's 4 top corners caused by camera pose errors.

    Each camera's pose is off by a shift of ``shift_mm`` and a turn of ``angle_deg`` (RMS
    magnitudes, random directions, independent per camera): per axis of its centre (world x, y, z)
    and of its rotation vector that is a standard deviation of ``shift_mm / sqrt(3)`` and
    ``angle_deg / sqrt(3)``. The refined
    parameters p minimise the image residual r(p, theta); to first order
    dp/dtheta = -(J_p^T J_p)^-1 J_p^T dr/dtheta (implicit function theorem), with the residual's
    derivative in the poses theta taken numerically (1e-2 mm, 1e-3 deg steps). The corners follow
    by their Jacobian in p. This is the part of the error the image residual cannot reveal: a
    consistently mis-posed rig still reprojects well.
    """
    p = np.asarray(refinement.params, float)
    obs = list(refinement.observations)
    views = sorted({o[0] for o in obs})

    def residuals(params, cams):
        tops = _top_corners_from_params(params)
        proj = {v: cams[v].project(tops) for v in views}
        return np.concatenate([proj[v][k] - uv for v, k, uv in obs])

    cams = list(cameras)
    r0 = residuals(p, cams)
    Jp = np.column_stack(
        [(residuals(p + _PARAM_STEP * e, cams) - r0) / _PARAM_STEP[i] for i, e in enumerate(np.eye(6))]
    )
    base = _top_corners_from_params(p).ravel()
    Jc = np.column_stack(
        [
            (_top_corners_from_params(p + _PARAM_STEP * e).ravel() - base) / _PARAM_STEP[i]
            for i, e in enumerate(np.eye(6))
        ]
    )
    try:
        solve = np.linalg.pinv(Jp.T @ Jp) @ Jp.T
    except np.linalg.LinAlgError:
        return np.full((12, 12), np.inf)
    cov = np.zeros((12, 12))
    t_step, r_step = 1e-2, 1e-3
    tops = _top_corners_from_params(p)
    for v in views:
        # Moving camera v changes only its own residual rows (the others' differences are 0).
        rows = np.concatenate([[2 * i, 2 * i + 1] for i, o in enumerate(obs) if o[0] == v])
        ks = [o[1] for o in obs if o[0] == v]
        uv = np.array([o[2] for o in obs if o[0] == v], float)
        for axis in range(6):
            delta = np.zeros(3)
            if axis < 3:
                delta[axis] = t_step
                moved = _perturbed_model(cams[v], delta_center_mm=delta)
                step, sigma = t_step, shift_mm / np.sqrt(3.0)
            else:
                delta[axis - 3] = r_step
                moved = _perturbed_model(cams[v], delta_rotation_deg=delta)
                step, sigma = r_step, angle_deg / np.sqrt(3.0)
            dr = np.zeros_like(r0)
            dr[rows] = ((moved.project(tops)[ks] - uv).ravel() - r0[rows]) / step
            dcorners = Jc @ (-solve @ dr)
            cov += sigma**2 * np.outer(dcorners, dcorners)
    return cov
