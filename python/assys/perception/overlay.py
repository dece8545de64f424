"""Pictures of what perception saw: the one place overlays are drawn, and a 3D plot of the box.

Users look rather than read. Owns the drawing primitives (:func:`draw_box`: a box's
:attr:`~assys.Box.EDGES` projected; :func:`draw_epipolar`: the epipolar curve of a pixel in another
view; :func:`draw_corners`; :func:`draw_marks`), the composed pictures built from them
(:func:`draw_view`: one camera view with the erased arm region, the watched regions, the CSS
corners, the epipolar line of one matched corner and the reprojected box; :func:`draw_views`:
the views side by side; :func:`draw_reconstruction`), :func:`encode_jpeg` and
:func:`plot_reconstruction_3d`. The supervisor's dashboard pictures, ``assys demo`` and
``assys perceive`` all draw through here. Pixels are distorted image pixels (x right, y down);
lines are drawn with 2 bits of sub-pixel precision and bent by the lens where they are lines
in the world.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from ..box import Box
from ..geometry import fundamental_matrix

__all__ = [
    "draw_box",
    "draw_corners",
    "draw_epipolar",
    "draw_marks",
    "draw_reconstruction",
    "draw_view",
    "draw_views",
    "encode_jpeg",
    "plot_reconstruction_3d",
]

GREEN, RED, YELLOW, CYAN, MAGENTA, WHITE = (
    (60, 220, 60),
    (40, 40, 255),
    (0, 230, 255),
    (255, 200, 0),
    (200, 60, 200),
    (255, 255, 255),
)
_SHIFT = 2  # sub-pixel bits of the drawing calls
_SCALE = 1 << _SHIFT


def _polyline(img, pts, colour, closed: bool = False, thickness: int = 1) -> None:
    """Draw the finite points ``pts`` (N, 2) as one polyline (non-finite points are left out)."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) >= 2:
        cv2.polylines(
            img, [np.round(pts * _SCALE).astype(np.int32)], closed, colour, thickness, cv2.LINE_AA, shift=_SHIFT
        )


def _circle(img, p, radius_px: float, colour, thickness: int = 1) -> None:
    if np.all(np.isfinite(p)):
        cv2.circle(
            img,
            (int(round(p[0] * _SCALE)), int(round(p[1] * _SCALE))),
            int(round(radius_px * _SCALE)),
            colour,
            thickness,
            cv2.LINE_AA,
            shift=_SHIFT,
        )


def draw_box(img, camera, box: Box, colour=GREEN, thickness: int = 1) -> None:
    """Draw the box's 12 edges (:attr:`Box.EDGES`) projected into ``camera``'s view, in place.

    Each edge is sampled (16 points), so the lens bends it as it bends the real edge.
    """
    corners = box.corners()
    for a, b in Box.EDGES:
        _polyline(img, camera.project(np.linspace(corners[a], corners[b], 16)), colour, thickness=thickness)


def draw_epipolar(img, cam_a, cam_b, pixel_a, colour=CYAN) -> None:
    """Draw, in view b (``img``), the epipolar line of the distorted pixel ``pixel_a`` of view a, in place.

    The line lives in ideal pixels; it is sampled there (from 10 % outside one image edge to
    10 % outside the other, along the axis it crosses fastest) and drawn through b's distortion.
    """
    ideal = cam_a.undistort_points(np.asarray(pixel_a, float).reshape(1, 2))
    if not np.all(np.isfinite(ideal)):
        return
    line = fundamental_matrix(cam_a, cam_b) @ np.array([ideal[0, 0], ideal[0, 1], 1.0])
    w, h = cam_b.image_size
    if abs(line[1]) > abs(line[0]):
        xs = np.linspace(-0.1 * w, 1.1 * w, 60)
        pts = np.column_stack([xs, -(line[0] * xs + line[2]) / line[1]])
    else:
        ys = np.linspace(-0.1 * h, 1.1 * h, 60)
        pts = np.column_stack([-(line[1] * ys + line[2]) / line[0], ys])
    _polyline(img, cam_b.distort_points(pts), colour)


def draw_corners(img, corners, colour=RED, radius_px: float = 4.0) -> None:
    """Circle every corner (N, 2), px, in place."""
    for p in np.asarray(corners, float).reshape(-1, 2):
        _circle(img, p, radius_px, colour)


def draw_marks(img, pixels, colour=RED, radius_px: float = 4.0) -> None:
    """Circle marked pixels (N, 2), px, in place (same look as the corners; for scripts' own marks)."""
    draw_corners(img, pixels, colour, radius_px)


def draw_view(
    image,
    cameras,
    index: int,
    watch=None,
    reconstruction=None,
    box: Optional[Box] = None,
    erase_mask: Optional[np.ndarray] = None,
    label: str = "",
    *,
    corners_per_view=None,
    triplets=None,
    pixels=None,
) -> np.ndarray:
    """A copy of view ``index`` with the pipeline's findings drawn on it.

    Parameters
    ----------
    image : ndarray, H x W x 3 uint8 (BGR) or H x W grey
    cameras : sequence of Camera, the rig in order
    index : int, which camera ``image`` comes from
    watch : WatchResult, optional; its foreground regions (thin yellow) and top face (thick yellow)
    reconstruction : Reconstruction, optional; gives ``corners_per_view`` and ``triplets``
    box : Box, optional; reprojected (green)
    erase_mask : uint8 H x W, optional; the region hidden from the watcher (magenta outline)
    label : str; written at the bottom left, under the camera's name
    corners_per_view : sequence of (N_v, 2), optional; the CSS corners (red)
    triplets : (M, n_views) int, optional; the first match's corner is ringed (yellow) in its first
        view and its epipolar line drawn (cyan) in this view when this is another one
    pixels : (N, 2), optional; extra marks in this view (red)
    """
    img = np.ascontiguousarray(image).copy()
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    cam = cameras[index]
    if reconstruction is not None:
        corners_per_view = reconstruction.corners_per_view if corners_per_view is None else corners_per_view
        triplets = reconstruction.triplets if triplets is None else triplets
    if erase_mask is not None:
        contours, _ = cv2.findContours(erase_mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, contours, -1, MAGENTA, 1, cv2.LINE_AA)
    if watch is not None and watch.ready and index < len(watch.views):
        view = watch.views[index]
        # Shadows flagged (cyan tint) and the occupied voxels projected (red): occupancy_views draws
        # them (imported here, not at the top: it builds on this module).
        from .occupancy_views import OCCUPIED, draw_labels, draw_voxels_over

        draw_labels(img, getattr(view, "labels", None), unknown=False)
        occupancy = getattr(watch, "occupancy", None)
        if occupancy is not None:
            draw_voxels_over(
                img,
                cam,
                occupancy.grid,
                occupancy.origin_mm,
                occupancy.voxel_mm,
                states=(OCCUPIED,),
                evidence=getattr(occupancy, "evidence", None),
            )
        for blob in view.blobs:
            _polyline(img, blob, YELLOW, closed=True)
        if view.top_face is not None:
            _polyline(img, view.top_face, YELLOW, closed=True, thickness=2)
    if corners_per_view is not None and index < len(corners_per_view):
        draw_corners(img, corners_per_view[index])
        matches = np.asarray(triplets if triplets is not None else [])
        if len(matches) and matches.ndim == 2:
            first = matches[0]
            source = next((v for v in range(len(first)) if first[v] >= 0), None)
            if source == index:
                _circle(img, corners_per_view[index][first[index]], 6.0, YELLOW, 2)
            elif source is not None:
                draw_epipolar(img, cameras[source], cam, corners_per_view[source][first[source]])
    if pixels is not None:
        draw_marks(img, pixels)
    if box is not None:
        draw_box(img, cam, box)
    name = getattr(cam, "name", None) or f"view {index + 1}"
    cv2.putText(img, name, (8, img.shape[0] - 28), cv2.FONT_HERSHEY_SIMPLEX, 0.5, WHITE, 1, cv2.LINE_AA)
    if label:
        cv2.putText(img, label, (8, img.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5, WHITE, 1, cv2.LINE_AA)
    return img


def draw_views(
    frames,
    cameras,
    box: Optional[Box] = None,
    corners_per_view=None,
    watch=None,
    triplets=None,
    label: str = "",
    pixels=None,
) -> np.ndarray:
    """The views side by side (BGR) with :func:`draw_view`'s overlays; every argument after ``cameras`` is optional.

    ``pixels``: per view an (N, 2) array of extra marks, or None.
    """
    cams = list(cameras)
    return np.hstack(
        [
            draw_view(
                frame,
                cams,
                v,
                watch,
                None,
                box,
                None,
                label,
                corners_per_view=corners_per_view,
                triplets=triplets,
                pixels=None if pixels is None else pixels[v],
            )
            for v, frame in enumerate(frames)
        ]
    )


def draw_reconstruction(frames, rig, reconstruction, watch=None) -> np.ndarray:
    """:func:`draw_views` for a :class:`~assys.perception.Reconstruction`."""
    label = "box" if reconstruction.ok else f"no box: {reconstruction.reason[:60]}"
    return draw_views(
        frames, rig.cameras, reconstruction.box, reconstruction.corners_per_view, watch, reconstruction.triplets, label
    )


def encode_jpeg(image: np.ndarray, quality: int = 80) -> bytes:
    """JPEG bytes of a BGR picture; RuntimeError if OpenCV cannot encode it."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def plot_reconstruction_3d(reconstruction, rig, path, truth: Box | None = None) -> Path:
    """A 3D plot (PNG) of the triangulated points, the fitted box (and the true one) and the
    directions towards the cameras."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")

    def box_lines(box, style, label):
        c = box.corners()
        for k, (a, b) in enumerate(Box.EDGES):
            ax.plot(*zip(c[a], c[b]), style, lw=1.5, label=label if k == 0 else None)

    if truth is not None:
        box_lines(truth, "k--", "true box")
    if reconstruction.box is not None:
        box_lines(reconstruction.box, "g-", "reconstructed box")
    pts = reconstruction.points_world
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c="r", s=12, label="triangulated corners")
    ref = reconstruction.box or truth
    if ref is not None:
        # Dashed rays from the top corners towards each camera show where the views come from.
        for cam, colour in zip(rig, ("tab:blue", "tab:orange", "tab:purple")):
            for k, corner in enumerate(ref.top_corners()):
                d = cam.center_world - corner
                end = corner + 350.0 * d / np.linalg.norm(d)
                ax.plot(
                    *zip(corner, end), ls=":", color=colour, lw=0.8, label=f"towards {cam.name}" if k == 0 else None
                )
        mid = ref.center_mm
        span = max(ref.size_mm.max(), 200.0) * 0.9 + 150.0
    else:
        mid, span = np.array([900.0, 0.0, 300.0]), 700.0
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title("Reconstructed obstacle, robot base frame")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(0, 2 * span)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
