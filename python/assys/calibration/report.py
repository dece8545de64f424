"""Calibration reports: the figures in words (Markdown), in numbers (JSON) and in a picture.

Owns how a calibration result is shown to the user: :func:`intrinsics_report` (RMS, per-view
errors, rejected views and why, coverage, parameter uncertainties), :func:`residual_picture`
(the residual vectors drawn where they occur in the image, magnified, beside a scatter plot of
all residuals), :func:`extrinsics_report` and :func:`check_report`. The picture is drawn with
OpenCV, so no plotting library is needed.
"""

from __future__ import annotations

import json

import numpy as np

from ..transforms import wpr_from_rotation

__all__ = ["check_report", "extrinsics_report", "intrinsics_json", "intrinsics_report", "residual_picture"]


def intrinsics_json(result) -> str:
    """All figures of an :class:`~assys.calibration.intrinsics.IntrinsicsResult` as JSON text."""
    cam = result.camera
    data = {
        "board": {"cols": result.board.cols, "rows": result.board.rows, "square_mm": result.board.square_mm},
        "image_size": list(cam.image_size),
        "subpix_window": result.subpix_window,
        "rms_px": result.rms_px,
        "K": cam.K.tolist(),
        "dist_k1_k2_p1_p2_k3": cam.dist.tolist(),
        "std_devs": result.std_devs,
        "coverage": result.coverage,
        "views": [
            {"source": v.source, "rms_px": v.rms_px, "max_px": float(np.max(np.linalg.norm(v.residuals, axis=1)))}
            for v in result.views
        ],
        "rejected": [{"source": r.source, "reason": r.reason} for r in result.rejected],
        "warnings": list(result.warnings),
    }
    return json.dumps(data, indent=2) + "\n"


def intrinsics_report(result) -> str:
    """A Markdown report of an intrinsic calibration."""
    cam = result.camera
    std = result.std_devs
    w, h = cam.image_size
    lines = [
        "# Intrinsic calibration report",
        "",
        f"- board: {result.board}; image size {w}x{h} px; sub-pixel window {2 * result.subpix_window + 1} px",
        f"- views: {len(result.views)} used, {len(result.rejected)} rejected",
        f"- RMS reprojection error: **{result.rms_px:.3f} px**",
        f"- board coverage of the image: {100 * result.coverage:.0f} %",
        "",
        "## Parameters (one standard deviation)",
        "",
        "| parameter | value | std dev |",
        "| --- | ---: | ---: |",
        f"| fx (px) | {cam.K[0, 0]:.3f} | {std['fx']:.3f} |",
        f"| fy (px) | {cam.K[1, 1]:.3f} | {std['fy']:.3f} |",
        f"| cx (px) | {cam.K[0, 2]:.3f} | {std['cx']:.3f} |",
        f"| cy (px) | {cam.K[1, 2]:.3f} | {std['cy']:.3f} |",
    ]
    for i, name in enumerate(("k1", "k2", "p1", "p2", "k3")):
        lines.append(f"| {name} | {cam.dist[i]:.6g} | {std[name]:.3g} |")
    lines += ["", "## Views", "", "| view | RMS (px) | max (px) |", "| --- | ---: | ---: |"]
    for view in result.views:
        lines.append(f"| {view.source} | {view.rms_px:.3f} | {np.max(np.linalg.norm(view.residuals, axis=1)):.3f} |")
    if result.rejected:
        lines += ["", "## Rejected views", ""]
        lines += [f"- {r.source}: {r.reason}" for r in result.rejected]
    if result.warnings:
        lines += ["", "## Warnings", ""]
        lines += [f"- {w}" for w in result.warnings]
    return "\n".join(lines) + "\n"


def _view_colour(index: int) -> tuple[int, int, int]:
    import cv2

    hue = np.uint8([[[(index * 47) % 180, 220, 230]]])
    b, g, r = cv2.cvtColor(hue, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def residual_picture(result, magnify: float | None = None, scatter_px: int = 360) -> np.ndarray:
    """Picture of the residuals of an intrinsic calibration, BGR uint8.

    Left: the image frame with every used corner as a dot and its residual (detected minus
    reprojected) as a line magnified ``magnify`` times, one colour per view, each board's hull
    outlined. Right: all residuals as a scatter plot with circles at 0.25, 0.5 and 1 px.

    Parameters
    ----------
    result : IntrinsicsResult
    magnify : float, optional
        Residual magnification (default: the largest residual drawn 25 px long).
    scatter_px : int
        Side of the scatter panel, px.

    Returns
    -------
    ndarray, uint8, shape (max(H, scatter_px + 40), W + scatter_px + 40, 3)
    """
    import cv2

    width, height = result.camera.image_size
    all_res = np.vstack([v.residuals for v in result.views]) if result.views else np.zeros((0, 2))
    largest = float(np.max(np.linalg.norm(all_res, axis=1))) if len(all_res) else 1.0
    if magnify is None:
        magnify = 25.0 / max(largest, 1e-6)
    canvas_h = max(height, scatter_px + 40)
    canvas = np.full((canvas_h, width + scatter_px + 40, 3), 255, np.uint8)
    cv2.rectangle(canvas, (0, 0), (width - 1, height - 1), (0, 0, 0), 1)
    for k, view in enumerate(result.views):
        colour = _view_colour(k)
        hull = cv2.convexHull(view.corners.astype(np.float32))
        cv2.polylines(canvas, [np.rint(hull).astype(np.int32)], True, colour, 1, cv2.LINE_AA)
        for (u, v), (du, dv) in zip(view.corners, view.residuals):
            start = (int(round(u)), int(round(v)))
            end = (int(round(u + magnify * du)), int(round(v + magnify * dv)))
            cv2.line(canvas, start, end, colour, 1, cv2.LINE_AA)
            cv2.circle(canvas, start, 1, (0, 0, 0), -1)
    cv2.putText(
        canvas,
        f"residuals x{magnify:.0f}  RMS {result.rms_px:.3f} px",
        (8, 18),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.5,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    # Scatter panel: the same residuals around one origin, scale chosen so 1 px or the largest fits.
    ox, oy = width + 20 + scatter_px // 2, 20 + scatter_px // 2
    reach = max(1.0, largest)
    px_per_res = (scatter_px / 2 - 4) / reach
    for radius in (0.25, 0.5, 1.0):
        if radius <= reach:
            cv2.circle(canvas, (ox, oy), int(round(radius * px_per_res)), (160, 160, 160), 1, cv2.LINE_AA)
            cv2.putText(
                canvas,
                f"{radius:g} px",
                (ox + int(radius * px_per_res * 0.71) + 2, oy - int(radius * px_per_res * 0.71)),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.35,
                (120, 120, 120),
                1,
                cv2.LINE_AA,
            )
    cv2.line(canvas, (ox - scatter_px // 2, oy), (ox + scatter_px // 2, oy), (200, 200, 200), 1)
    cv2.line(canvas, (ox, oy - scatter_px // 2), (ox, oy + scatter_px // 2), (200, 200, 200), 1)
    for k, view in enumerate(result.views):
        colour = _view_colour(k)
        for du, dv in view.residuals:
            cv2.circle(canvas, (int(round(ox + du * px_per_res)), int(round(oy + dv * px_per_res))), 1, colour, -1)
    return canvas


def extrinsics_report(result) -> str:
    """A Markdown report of an extrinsic calibration (per-camera fit, trinocular consistency)."""
    lines = [
        "# Extrinsic calibration report",
        "",
        f"- board: {result.board}",
        f"- placements: {len(result.placement_names)} ({', '.join(result.placement_names)})",
        "",
        "## Cameras (world = robot base frame, mm, deg)",
        "",
        "| camera | views | RMS (px) | centre x | y | z | W | P | R |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name in result.rig.names:
        cam = result.rig[name]
        c = cam.center_world
        wpr = wpr_from_rotation(cam.R.T)  # orientation of world_from_cam
        fit = result.per_camera[name]
        lines.append(
            f"| {name} | {fit['views']} | {fit['rms_px']:.3f} | {c[0]:.1f} | {c[1]:.1f} | {c[2]:.1f} | "
            f"{wpr[0]:.2f} | {wpr[1]:.2f} | {wpr[2]:.2f} |"
        )
    cons = result.consistency
    lines += ["", "## Consistency: board corners triangulated from all cameras vs their known positions", ""]
    if cons is None:
        lines.append("- not available: no placement was seen by two or more cameras")
    else:
        lines += [
            f"- corners: {cons['n_points']}",
            f"- mean error: {cons['mean_mm']:.2f} mm",
            f"- RMS error: {cons['rms_mm']:.2f} mm",
            f"- max error: {cons['max_mm']:.2f} mm",
        ]
    if result.touch_residuals_mm:
        lines += ["", "## Board pose from touched corners (RMS residual)", ""]
        lines += [f"- {name}: {rms:.2f} mm" for name, rms in result.touch_residuals_mm.items()]
    if result.warnings:
        lines += ["", "## Warnings", ""] + [f"- {w}" for w in result.warnings]
    return "\n".join(lines) + "\n"


def check_report(result) -> str:
    """Plain-text table of a calibration check, one line per camera."""
    lines = [
        f"calibration check (threshold {result.threshold_px:.2f} px)",
        f"{'camera':<10} {'status':<13} {'found':>7} {'median px':>10} {'max px':>8} {'mean shift (dx, dy) px':>24}",
    ]
    for cam in result.cameras.values():
        if cam.found:
            shift = f"({cam.mean_shift_px[0]:+.2f}, {cam.mean_shift_px[1]:+.2f})"
            lines.append(
                f"{cam.name:<10} {cam.status:<13} {cam.found:>3}/{cam.expected:<3} {cam.median_px:>10.2f} "
                f"{cam.max_px:>8.2f} {shift:>24}"
            )
        else:
            lines.append(
                f"{cam.name:<10} {cam.status:<13} {cam.found:>3}/{cam.expected:<3} {'-':>10} {'-':>8} {'-':>24}"
            )
        for note in cam.notes:
            lines.append(f"    {note}")
    lines.append("verdict: " + result.verdict)
    return "\n".join(lines) + "\n"
