"""Pictures of the occupancy: what the voxel grid says is occupied, and where the cell is blind.

Users look rather than read. Owns the occupancy pictures, all drawn from plain arrays (so they
work on :class:`assys.OccupancyResult`, the watcher's occupancy report or a saved grid alike):

* :func:`occupancy_views`: the occupied voxels as a top view (x right, y up) and two side views
  (x-z, y-z; z up), orthographic, with the clusters' boxes, the robot's voxels, the blind ones,
  the cameras' positions, axes in mm and a legend;
* :func:`draw_voxels_over` / :func:`occupancy_over_views`: the occupied voxels' centres (and the
  boxes' edges) projected over each camera image;
* :func:`draw_labels`: shadow (and unknown) pixels of a change-detection label image flagged in an
  overlay colour;
* :func:`coverage_map`: per height band, a top view of how many cameras see each column of the
  guarded volume (worst voxel of the band): where fewer than two and where no camera sees.

Codes: voxel states 0 FREE, 1 OCCUPIED, 2 ROBOT, 3 BLIND (:mod:`assys.occupancy`); pixel labels
0 BACKGROUND, 1 FOREGROUND, 2 SHADOW, 3 UNKNOWN (:mod:`assys.perception.change`). Grid arrays
are indexed ``[ix, iy, iz]``; voxel ``(i, j, k)`` spans ``origin_mm + (i, j, k) * voxel_mm`` to
``+ voxel_mm`` on each axis (world frame = robot base frame, mm). Pictures are BGR uint8.

Each orthographic picture comes with its :class:`Panel` geometry (which image rectangle shows
which mm range), so a test, or a script that marks something, can find a world point in it.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple

import cv2
import numpy as np

from ..box import Box
from .overlay import draw_box

__all__ = [
    "Panel",
    "Picture",
    "occupancy_views",
    "coverage_map",
    "draw_voxels_over",
    "occupancy_over_views",
    "draw_labels",
    "encode_png",
    "occupancy_summary",
    "occupancy_png",
    "coverage_summary",
    "coverage_png",
    "COLOURS",
]

FREE, OCCUPIED, ROBOT, BLIND = 0, 1, 2, 3
BACKGROUND, FOREGROUND, SHADOW, UNKNOWN = 0, 1, 2, 3

# BGR. Chosen to stay apart for the common colour blindnesses: red/orange vs blue/violet vs grey.
COLOURS = {
    "occupied": (40, 40, 230),  # occupied, a camera sees foreground there
    "hidden": (0, 140, 255),  # occupied only because no camera can prove it free
    "robot": (255, 90, 40),  # inside the arm's padded capsules (blue)
    "blind": (110, 110, 110),  # no camera has it in view
    "free": (38, 38, 38),
    "box": (60, 220, 60),  # cluster boxes that are obstacles
    "box_other": (0, 230, 255),  # clusters that do not count
    "truth": (255, 255, 255),
    "shadow": (240, 240, 0),  # shadow pixels (cyan)
    "unknown": (200, 60, 200),  # unknown pixels (magenta, as the arm mask outline)
    "cov0": (40, 40, 220),  # no camera
    "cov1": (0, 170, 255),  # one camera
    "cov2": (90, 190, 90),  # two cameras
    "cov3": (40, 130, 40),  # three or more
    "camera": (255, 255, 255),
}
_BG = (24, 24, 24)
_AXIS = (200, 200, 200)
_GRIDLINE_BLEND = (140, 140, 140)
_TEXT = (235, 235, 235)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class Panel:
    """Where one orthographic view sits in its picture.

    Attributes
    ----------
    name : str, ``"top"`` (x right, y up), ``"xz"`` (x right, z up) or ``"yz"`` (y right, z up),
        or ``"band <k>"`` for a coverage band (top view)
    axes : (int, int), the world axes (0 x, 1 y, 2 z) along the image's horizontal and vertical
    rect_px : (left, top, width, height), the plotted area in image pixels
    range_mm : ((h0, h1), (v0, v1)), the world range shown: ``h0`` at the left edge, ``v1`` at the top
    """

    name: str
    axes: Tuple[int, int]
    rect_px: Tuple[int, int, int, int]
    range_mm: Tuple[Tuple[float, float], Tuple[float, float]]

    @property
    def px_per_mm(self) -> float:
        return self.rect_px[2] / (self.range_mm[0][1] - self.range_mm[0][0])

    def pixel(self, h_mm, v_mm) -> np.ndarray:
        """Image pixel (x, y) (float, pixel centres at integers + 0.5 edges) of the world coordinates
        ``h_mm`` along ``axes[0]`` and ``v_mm`` along ``axes[1]`` (arrays broadcast)."""
        (h0, h1), (v0, v1) = self.range_mm
        left, top, w, h = self.rect_px
        x = left + (np.asarray(h_mm, float) - h0) / (h1 - h0) * w
        y = top + (v1 - np.asarray(v_mm, float)) / (v1 - v0) * h
        return np.stack(np.broadcast_arrays(x, y), axis=-1)


@dataclass
class Picture:
    """A drawn picture (BGR uint8) and its panels by name."""

    image: np.ndarray
    panels: Dict[str, Panel]


# --------------------------------------------------------------------------- checks
def _grid(grid, name="grid") -> np.ndarray:
    arr = np.asarray(grid)
    if arr.ndim != 3 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 3D array indexed [ix, iy, iz], got shape {arr.shape}")
    return arr


def _origin_voxel(origin_mm, voxel_mm) -> Tuple[np.ndarray, float]:
    origin = np.asarray(origin_mm, float).reshape(-1)
    if origin.shape != (3,) or not np.all(np.isfinite(origin)):
        raise ValueError(f"origin_mm must be 3 finite numbers (x, y, z) in mm, got {origin_mm!r}")
    voxel = float(voxel_mm)
    if not np.isfinite(voxel) or voxel <= 0:
        raise ValueError(f"voxel_mm must be a finite number > 0, got {voxel_mm!r}")
    return origin, voxel


def _as_box(b) -> Box:
    box = getattr(b, "box", b)  # a Cluster or ClusterReport carries its box
    if not isinstance(box, Box):
        raise ValueError(f"boxes must be assys.Box (or clusters with a .box), got {type(b).__name__}")
    return box


# --------------------------------------------------------------------------- drawing helpers
def _text(img, text, org, scale=0.45, colour=_TEXT, thickness=1) -> None:
    cv2.putText(img, text, (int(org[0]), int(org[1])), _FONT, scale, colour, thickness, cv2.LINE_AA)


def _nice_step(span_mm: float, target_ticks: int = 6) -> float:
    raw = span_mm / max(1, target_ticks)
    mag = 10 ** np.floor(np.log10(raw))
    for m in (1, 2, 2.5, 5, 10):
        if m * mag >= raw:
            return float(m * mag)
    return float(10 * mag)


_AXIS_NAMES = "xyz"


def _frame_panel(img, panel: Panel, title: str) -> None:
    """Grid lines, ticks with mm labels, axis names and the title around a panel's plotted area."""
    left, top, w, h = panel.rect_px
    (h0, h1), (v0, v1) = panel.range_mm
    step = _nice_step(max(h1 - h0, v1 - v0))
    lines = np.zeros(img.shape[:2], np.uint8)  # grid lines blended in, so they never hide a cell
    for axis, (a0, a1) in enumerate(panel.range_mm):
        t = np.ceil(a0 / step) * step
        while t <= a1 + 1e-6:
            if axis == 0:
                x = int(round(panel.pixel(t, v0)[0]))
                cv2.line(lines, (x, top), (x, top + h - 1), 255, 1)
                cv2.line(img, (x, top + h), (x, top + h + 4), _AXIS, 1)
                label = f"{t + 0.0:g}"  # + 0.0: no "-0"
                size = cv2.getTextSize(label, _FONT, 0.35, 1)[0]
                _text(img, label, (x - size[0] // 2, top + h + 15), 0.35)
            else:
                y = int(round(panel.pixel(h0, t)[1]))
                cv2.line(lines, (left, y), (left + w - 1, y), 255, 1)
                cv2.line(img, (left - 5, y), (left - 1, y), _AXIS, 1)
                label = f"{t + 0.0:g}"
                size = cv2.getTextSize(label, _FONT, 0.35, 1)[0]
                _text(img, label, (left - 7 - size[0], y + 4), 0.35)
            t += step
    _blend(img, lines, _GRIDLINE_BLEND, 0.35)
    cv2.rectangle(img, (left - 1, top - 1), (left + w, top + h), _AXIS, 1)
    hname, vname = (_AXIS_NAMES[a] + " (mm)" for a in panel.axes)
    size = cv2.getTextSize(hname, _FONT, 0.4, 1)[0]
    _text(img, hname, (left + w - size[0], top + h + 30), 0.4)
    _text(img, vname, (left - 40, top - 6), 0.4)
    _text(img, title, (left + 40, top - 8), 0.5)


def _paint_cells(img, panel: Panel, colour_img: np.ndarray, mask: np.ndarray) -> None:
    """Paint a per-cell colour image (n_h, n_v, 3) (index 0 along ``axes[0]`` from h0, index 1 along
    ``axes[1]`` from v0) into the panel, cells where ``mask`` only."""
    left, top, w, h = panel.rect_px
    # rows = vertical axis flipped (v up), columns = horizontal axis
    cells = np.transpose(colour_img, (1, 0, 2))[::-1]
    m = np.ascontiguousarray(np.transpose(mask, (1, 0))[::-1]).astype(np.uint8)
    big = cv2.resize(np.ascontiguousarray(cells), (w, h), interpolation=cv2.INTER_NEAREST)
    big_m = cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST)
    cv2.copyTo(big, big_m, img[top : top + h, left : left + w])


def _box_outline(img, panel: Panel, box: Box, colour, thickness=2, dashed=False) -> None:
    """The box's outline in an orthographic panel: the convex hull of its 8 corners' projections,
    clipped to the panel (a rotated box may reach past the guarded volume)."""
    corners = box.corners()
    left, top, w, h = panel.rect_px
    img = img[top : top + h, left : left + w]  # a view: OpenCV clips the lines to it
    pts = (panel.pixel(corners[:, panel.axes[0]], corners[:, panel.axes[1]]) - [left, top]).astype(np.float32)
    hull = cv2.convexHull(pts).reshape(-1, 2)
    if dashed:
        for a, b in zip(hull, np.roll(hull, -1, axis=0)):
            n = max(2, int(np.linalg.norm(b - a) / 6))
            for k in range(0, n, 2):
                p = a + (b - a) * k / n
                q = a + (b - a) * min(k + 1, n) / n
                cv2.line(
                    img,
                    tuple(np.round(p * 4).astype(int)),
                    tuple(np.round(q * 4).astype(int)),
                    colour,
                    1,
                    cv2.LINE_AA,
                    shift=2,
                )
    else:
        cv2.polylines(img, [np.round(hull * 4).astype(np.int32)], True, colour, thickness, cv2.LINE_AA, shift=2)


def _legend(img, org, entries, swatch=12, line_h=20) -> int:
    """Colour swatches with labels from ``org`` downwards; returns the y after the last entry."""
    x, y = org
    for colour, label, kind in entries:
        if kind == "fill":
            cv2.rectangle(img, (x, y - swatch + 2), (x + swatch, y + 2), colour, -1)
        elif kind == "line":
            cv2.line(img, (x, y - swatch // 2 + 2), (x + swatch + 6, y - swatch // 2 + 2), colour, 2, cv2.LINE_AA)
        elif kind == "dash":
            for k in range(0, swatch + 6, 6):
                cv2.line(img, (x + k, y - swatch // 2 + 2), (x + k + 3, y - swatch // 2 + 2), colour, 1)
        elif kind == "camera":
            _camera_mark(img, (x + swatch // 2, y - swatch // 2 + 2), "")
        _text(img, label, (x + swatch + 12, y + 1), 0.42)
        y += line_h
    return y


def _camera_mark(img, p, name: str) -> None:
    x, y = int(round(p[0])), int(round(p[1]))
    tri = np.array([[x, y - 7], [x - 6, y + 5], [x + 6, y + 5]], np.int32)
    cv2.fillPoly(img, [tri], COLOURS["camera"], cv2.LINE_AA)
    cv2.polylines(img, [tri], True, (0, 0, 0), 1, cv2.LINE_AA)
    if name:
        _text(img, name, (x + 8, y + 4), 0.42, COLOURS["camera"])


def _cameras_on_top(img, panel: Panel, cameras) -> None:
    """Camera positions (their centres' x, y) on a top-view panel, clamped to its border with the name."""
    left, top, w, h = panel.rect_px
    for cam in cameras or ():
        c = np.asarray(cam.center_world, float)
        p = panel.pixel(c[0], c[1])
        p = np.clip(p, [left, top], [left + w - 1, top + h - 1])
        _camera_mark(img, p, getattr(cam, "name", "") or "")


# --------------------------------------------------------------------------- occupancy views
def occupancy_views(
    grid,
    origin_mm,
    voxel_mm,
    boxes: Sequence = (),
    *,
    evidence=None,
    counts=None,
    truth: Sequence[Box] = (),
    cameras=None,
    title: str = "",
    px_per_mm: Optional[float] = None,
) -> Picture:
    """Top (x-y) and side (x-z, y-z) views of the voxel grid with the clusters' boxes.

    Each view is an orthographic projection along the third axis: a cell shows the most important
    state along its line of sight (occupied and seen > robot > occupied hidden > blind > free).

    Parameters
    ----------
    grid : uint8 (nx, ny, nz), voxel states (0 FREE, 1 OCCUPIED, 2 ROBOT, 3 BLIND)
    origin_mm : (3,), world mm, minimum corner of voxel (0, 0, 0)
    voxel_mm : float, voxel edge, mm
    boxes : sequence of Box (or clusters with ``.box``), drawn as outlines (green)
    evidence : uint8 (nx, ny, nz), optional; cameras seeing FOREGROUND at each voxel. Given, occupied
        voxels with evidence 0 are drawn as *hidden* (orange): occupied only because unseen.
    counts : sequence of bool, optional, one per box: False draws that box yellow (a cluster that
        is not an obstacle, e.g. the arm's shadow volume)
    truth : sequence of Box, optional, drawn dashed white (simulation's ground truth)
    cameras : sequence of Camera, optional; their x-y positions and names on the top view
    title : str, written at the top
    px_per_mm : float, optional; default fits the picture into about 1000 px width

    Returns
    -------
    Picture with panels ``"top"``, ``"xz"``, ``"yz"``.
    """
    g = _grid(grid)
    origin, voxel = _origin_voxel(origin_mm, voxel_mm)
    ev = None if evidence is None else _grid(evidence, "evidence")
    if ev is not None and ev.shape != g.shape:
        raise ValueError(f"evidence must have the grid's shape {g.shape}, got {ev.shape}")
    box_list = [_as_box(b) for b in boxes]
    flags = [True] * len(box_list) if counts is None else [bool(c) for c in counts]
    if len(flags) != len(box_list):
        raise ValueError(f"counts must have one flag per box ({len(box_list)}), got {len(flags)}")
    n = np.array(g.shape)
    lo, hi = origin, origin + n * voxel
    span = hi - lo
    s = float(px_per_mm) if px_per_mm else 760.0 / (span[0] + span[1])
    wx, wy, wz = (max(1, int(round(v * s))) for v in span)
    margin_l, margin_t, gap = 58, 50, 70
    legend_w = 250
    width = margin_l + wx + gap + max(wy, legend_w) + 20
    height = margin_t + wy + gap + wz + 45
    img = np.empty((height, width, 3), np.uint8)
    img[:] = _BG

    occ = g == OCCUPIED
    seen = occ if ev is None else occ & (ev > 0)
    hidden = np.zeros_like(occ) if ev is None else occ & (ev == 0)
    # Painted in this order, each over the last: the arm stays visible over the volume it hides.
    layers = [("blind", g == BLIND), ("hidden", hidden), ("robot", g == ROBOT), ("occupied", seen)]

    panels = {
        "top": Panel("top", (0, 1), (margin_l, margin_t, wx, wy), ((lo[0], hi[0]), (lo[1], hi[1]))),
        "xz": Panel("xz", (0, 2), (margin_l, margin_t + wy + gap, wx, wz), ((lo[0], hi[0]), (lo[2], hi[2]))),
        "yz": Panel("yz", (1, 2), (margin_l + wx + gap, margin_t + wy + gap, wy, wz), ((lo[1], hi[1]), (lo[2], hi[2]))),
    }
    titles = {"top": "top view (from above)", "xz": "side view x-z (from -y)", "yz": "side view y-z (from +x)"}
    for name, panel in panels.items():
        along = 3 - sum(panel.axes)  # the axis looked along
        left, top, w, h = panel.rect_px
        cv2.rectangle(img, (left, top), (left + w - 1, top + h - 1), COLOURS["free"], -1)
        _frame_panel(img, panel, titles[name])  # grid lines under the voxels: they never hide one
        for key, mask in layers:  # later layers paint over earlier ones
            proj = mask.any(axis=along)
            if panel.axes[0] > panel.axes[1]:
                proj = proj.T
            colour = np.empty(proj.shape + (3,), np.uint8)
            colour[:] = COLOURS[key]
            _paint_cells(img, panel, colour, proj)
        for box in truth:
            _box_outline(img, panel, box, COLOURS["truth"], dashed=True)
        for box, flag in zip(box_list, flags):
            _box_outline(img, panel, box, COLOURS["box"] if flag else COLOURS["box_other"])
    _cameras_on_top(img, panels["top"], cameras)

    entries = [(COLOURS["occupied"], "occupied" + (" (seen by a camera)" if ev is not None else ""), "fill")]
    if ev is not None:
        entries.append((COLOURS["hidden"], "occupied: hidden, no camera sees", "fill"))
    entries += [
        (COLOURS["robot"], "robot (padded arm)", "fill"),
        (COLOURS["blind"], "blind (no camera in view)", "fill"),
        (COLOURS["free"], "free", "fill"),
        (COLOURS["box"], "obstacle box (to the planner)", "line"),
    ]
    if counts is not None and not all(flags):
        entries.append((COLOURS["box_other"], "cluster, not an obstacle", "line"))
    if truth:
        entries.append((COLOURS["truth"], "true obstacle (simulation)", "dash"))
    if cameras:
        entries.append((COLOURS["camera"], "camera (x, y)", "camera"))
    lx = margin_l + wx + gap
    y = _legend(img, (lx, margin_t + 12), entries)
    nocc = int(occ.sum())
    _text(img, f"{nocc} occupied voxels of {voxel:g} mm = {nocc * voxel**3 / 1e9:.3f} m^3", (lx, y + 6), 0.42)
    _text(img, f"{len(box_list)} box(es)", (lx, y + 26), 0.42)
    if title:
        _text(img, _fit(title, width - 20, 0.55), (10, 22), 0.55)
    return Picture(img, panels)


def _fit(text: str, width_px: int, scale: float) -> str:
    """``text`` shortened with "..." so that it fits ``width_px`` at font ``scale``."""
    if cv2.getTextSize(text, _FONT, scale, 1)[0][0] <= width_px:
        return text
    while text and cv2.getTextSize(text + "...", _FONT, scale, 1)[0][0] > width_px:
        text = text[:-1]
    return text + "..."


# --------------------------------------------------------------------------- over the camera images
def _blend(img: np.ndarray, mask: np.ndarray, colour, alpha: float) -> None:
    """``img = (1 - alpha) img + alpha colour`` where ``mask`` is nonzero, in place (OpenCV, no fancy indexing)."""
    x, y, w, h = cv2.boundingRect(mask)
    if w == 0 or h == 0:
        return
    roi, m = img[y : y + h, x : x + w], mask[y : y + h, x : x + w]
    layer = np.empty_like(roi)
    layer[:] = colour
    mixed = cv2.addWeighted(roi, 1.0 - alpha, layer, alpha, 0.0)
    cv2.copyTo(mixed, m, roi)  # writes into the view of img


def draw_labels(img: np.ndarray, labels: Optional[np.ndarray], alpha: float = 0.45, unknown: bool = True) -> None:
    """Flag SHADOW pixels (azure) and, if ``unknown``, UNKNOWN pixels (magenta) of a label image, in place.

    Parameters
    ----------
    img : BGR uint8 (H, W, 3), modified in place
    labels : uint8 (H, W), pixel labels (0 BACKGROUND, 1 FOREGROUND, 2 SHADOW, 3 UNKNOWN); None: nothing
    alpha : float, how strongly the colour covers the picture
    """
    if labels is None:
        return
    lab = np.asarray(labels)
    if lab.shape != img.shape[:2]:
        raise ValueError(f"labels must have the image's shape {img.shape[:2]}, got {lab.shape}")
    for code, key in ((SHADOW, "shadow"), (UNKNOWN, "unknown")):
        if code == UNKNOWN and not unknown:
            continue
        m = (lab == code).view(np.uint8)
        if m.any():
            _blend(img, m, COLOURS[key], alpha)


_CENTRES: list = []  # the last few (grid, evidence, key, centres): one set's views share them
_CENTRES_LOCK = threading.Lock()


def _centres(
    g: np.ndarray, kind: str, origin: np.ndarray, voxel: float, max_points: int, ev: Optional[np.ndarray] = None
) -> np.ndarray:
    """Centres (N, 3), mm, of the voxels of one kind (a regular subset above ``max_points``).

    ``kind``: ``"occupied"`` (all OCCUPIED, or with ``ev`` those a camera sees as foreground),
    ``"hidden"`` (OCCUPIED with ``ev`` 0), ``"robot"``, ``"blind"``. The cameras of one set draw
    the same grid: the centres are kept for the last few grids (the grid object itself is held,
    and its count of voxels of that kind must still match)."""
    if kind == "occupied":
        select = (g == OCCUPIED) if ev is None else (g == OCCUPIED) & (ev > 0)
    elif kind == "hidden":
        select = (g == OCCUPIED) & (ev == 0)
    else:
        select = g == (ROBOT if kind == "robot" else BLIND)
    count = int(np.count_nonzero(select))
    key = (kind, tuple(origin.tolist()), voxel, max_points, count)
    with _CENTRES_LOCK:
        for grid, evidence, k, centres in _CENTRES:
            if grid is g and evidence is ev and k == key:
                return centres
    idx = np.argwhere(select) if count else np.zeros((0, 3), np.int64)
    if len(idx) > max_points:
        idx = idx[:: int(np.ceil(len(idx) / max_points))]
    centres = origin + (idx + 0.5) * voxel
    with _CENTRES_LOCK:
        _CENTRES.insert(0, (g, ev, key, centres))
        del _CENTRES[6:]
    return centres


def draw_voxels_over(
    img: np.ndarray,
    camera,
    grid,
    origin_mm,
    voxel_mm,
    boxes: Sequence = (),
    *,
    counts=None,
    states=(OCCUPIED,),
    evidence=None,
    alpha: float = 0.45,
    max_points: int = 200000,
) -> int:
    """Project the centres of the voxels in ``states`` into ``camera``'s picture, in place.

    Every voxel centre becomes a disc of about the voxel's projected size, blended over the image
    (red for OCCUPIED, orange for OCCUPIED that no camera sees as foreground when ``evidence`` is
    given, i.e. occupied only because hidden, blue for ROBOT); the outline of the covered region is drawn solid so the
    extent reads even where the blend is faint. Then the boxes' 12 edges (green; yellow where
    ``counts`` is False) through :func:`assys.perception.overlay.draw_box` (bent by the lens).

    Parameters
    ----------
    img : BGR uint8 (H, W, 3) at the camera's resolution, modified in place
    camera : Camera
    grid, origin_mm, voxel_mm : the voxel grid (see :func:`occupancy_views`)
    boxes : sequence of Box or clusters with ``.box``
    counts : sequence of bool, optional, one per box
    states : voxel states drawn
    evidence : uint8 (nx, ny, nz), optional; cameras seeing FOREGROUND at each voxel (splits
        OCCUPIED into seen and hidden)
    alpha : float, blend strength
    max_points : int, above this many voxels a regular subset is drawn (the outline stays)

    Returns
    -------
    int, voxel centres that fell inside the image.
    """
    g = _grid(grid)
    origin, voxel = _origin_voxel(origin_mm, voxel_mm)
    h, w = img.shape[:2]
    if (w, h) != tuple(camera.image_size):
        raise ValueError(
            f"image is {w}x{h} but {getattr(camera, 'name', 'the camera')} is "
            f"{camera.image_size[0]}x{camera.image_size[1]}"
        )
    ev = None if evidence is None else _grid(evidence, "evidence")
    if ev is not None and ev.shape != g.shape:
        raise ValueError(f"evidence must have the grid's shape {g.shape}, got {ev.shape}")
    kinds = []
    for state in states:
        if state == OCCUPIED:
            kinds += ["hidden", "occupied"] if ev is not None else ["occupied"]
        else:
            kinds.append("robot" if state == ROBOT else "blind")
    inside_total = 0
    for kind in kinds:
        centres = _centres(g, kind, origin, voxel, max_points, ev)
        if len(centres) == 0:
            continue
        uv = np.asarray(camera.project(centres), float).reshape(-1, 2)
        u, v = uv[:, 0], uv[:, 1]
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)  # NaN (behind the lens) compares False
        n_inside = int(np.count_nonzero(inside))
        if not n_inside:
            continue
        inside_total += n_inside
        px = uv[inside].astype(np.int32)  # >= 0 here: truncation = floor
        mask = np.zeros((h, w), np.uint8)
        mask[px[:, 1], px[:, 0]] = 255
        # A voxel covers about voxel_mm * f / depth pixels; grow the dots to that (depth of the
        # voxels' mid-range: the dots are a reading aid, the outline below is the extent).
        mid = 0.5 * (centres[0] + centres[-1])
        depth = float(np.linalg.norm(mid - np.asarray(camera.center_world, float)))
        f = float(np.asarray(camera.K)[0, 0]) if hasattr(camera, "K") else 500.0
        r = int(np.clip(round(0.5 * voxel * f / max(1.0, depth)), 1, 15))
        mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
        colour = COLOURS[kind]
        _blend(img, mask, colour, alpha)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, contours, -1, colour, 1, cv2.LINE_AA)
    box_list = [_as_box(b) for b in boxes]
    flags = [True] * len(box_list) if counts is None else [bool(c) for c in counts]
    for box, flag in zip(box_list, flags):
        draw_box(img, camera, box, COLOURS["box"] if flag else COLOURS["box_other"], thickness=2)
    return inside_total


def occupancy_over_views(
    frames,
    cameras,
    grid,
    origin_mm,
    voxel_mm,
    boxes: Sequence = (),
    *,
    labels=None,
    counts=None,
    evidence=None,
    title: str = "",
) -> np.ndarray:
    """The camera images side by side, each with :func:`draw_labels` (shadows, unknown) and
    :func:`draw_voxels_over` (occupied and robot voxels, boxes), the camera's name and a legend.

    Parameters
    ----------
    frames : sequence of BGR (or grey) uint8 images, one per camera
    cameras : sequence of Camera, same order
    grid, origin_mm, voxel_mm, boxes, counts, evidence : see :func:`draw_voxels_over`
    labels : sequence of uint8 (H, W) label images (or None entries), optional
    title : str, written on the first view

    Returns
    -------
    BGR uint8 (H, sum W, 3)
    """
    cams = list(cameras)
    frames = list(frames)
    if len(frames) != len(cams):
        raise ValueError(f"expected one frame per camera ({len(cams)}), got {len(frames)}")
    if labels is not None and len(labels) != len(cams):
        raise ValueError(f"expected one label image per camera ({len(cams)}), got {len(labels)}")
    out = []
    for v, (frame, cam) in enumerate(zip(frames, cams)):
        img = np.ascontiguousarray(frame).copy()
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if labels is not None:
            draw_labels(img, labels[v])
        draw_voxels_over(
            img, cam, grid, origin_mm, voxel_mm, boxes, counts=counts, states=(OCCUPIED, ROBOT), evidence=evidence
        )
        name = getattr(cam, "name", None) or f"view {v + 1}"
        cv2.rectangle(img, (0, img.shape[0] - 26), (img.shape[1], img.shape[0]), (0, 0, 0), -1)
        _text(img, name, (8, img.shape[0] - 8), 0.55)
        _legend_strip(img, labels is not None, evidence is not None)
        if v == 0 and title:
            _text(img, title, (8, 40), 0.45)
        out.append(img)
    return np.hstack(out)


def _legend_strip(img, with_labels: bool, with_hidden: bool = False) -> None:
    entries = [(COLOURS["occupied"], "occupied voxel")]
    if with_hidden:
        entries.append((COLOURS["hidden"], "hidden (unseen)"))
    entries += [(COLOURS["robot"], "robot voxel"), (COLOURS["box"], "box")]
    if with_labels:
        entries += [(COLOURS["shadow"], "shadow"), (COLOURS["unknown"], "unknown")]
    cv2.rectangle(img, (0, 0), (img.shape[1], 20), (0, 0, 0), -1)
    x = 6
    for colour, label in entries:
        cv2.rectangle(img, (x, 5), (x + 10, 15), colour, -1)
        _text(img, label, (x + 14, 15), 0.38)
        x += 22 + cv2.getTextSize(label, _FONT, 0.38, 1)[0][0]


# --------------------------------------------------------------------------- coverage
def coverage_map(
    coverage,
    origin_mm,
    voxel_mm,
    band_mm: float = 400.0,
    *,
    cameras=None,
    title: str = "",
    px_per_mm: Optional[float] = None,
    columns: int = 3,
    outline_mm=None,
) -> Picture:
    """Top views of the camera coverage, one per height band.

    A cell of a band's view is coloured by the *fewest* cameras that see any voxel of that column
    within the band (the worst case): red no camera, orange one camera (no cross-check, and one
    failure makes it blind), green two, dark green three or more. Each band's title gives its
    fractions of voxels seen by fewer than two and by no camera.

    Parameters
    ----------
    coverage : uint8 (nx, ny, nz), cameras with the voxel in view (:attr:`assys.Occupancy.coverage`)
    origin_mm, voxel_mm : see :func:`occupancy_views`
    band_mm : float, height of a band (rounded to whole voxel layers, at least one)
    cameras : sequence of Camera, optional; positions and names marked on every band
    title : str
    px_per_mm : float, optional; default: each band about 300 px wide
    columns : int, bands per row
    outline_mm : ((x0, y0), (x1, y1)), optional; a rectangle drawn dashed white on every band
        (e.g. the guarded volume inside a wider map)

    Returns
    -------
    Picture with panels ``"band 0"`` (lowest) ... ``"band <k>"``.
    """
    cov = _grid(coverage, "coverage")
    origin, voxel = _origin_voxel(origin_mm, voxel_mm)
    band_mm = float(band_mm)
    if not np.isfinite(band_mm) or band_mm <= 0:
        raise ValueError(f"band_mm must be a number > 0, got {band_mm!r}")
    layers = max(1, int(round(band_mm / voxel)))
    nx, ny, nz = cov.shape
    lo = origin
    hi = origin + np.array(cov.shape) * voxel
    span = hi - lo
    s = float(px_per_mm) if px_per_mm else 300.0 / max(span[0], span[1])
    wx, wy = max(1, int(round(span[0] * s))), max(1, int(round(span[1] * s)))
    starts = list(range(0, nz, layers))
    columns = max(1, min(int(columns), len(starts)))
    rows = int(np.ceil(len(starts) / columns))
    margin_l, margin_t, gap_x, gap_y = 58, 70, 80, 78
    legend_h = 50
    width = margin_l + columns * (wx + gap_x)
    height = margin_t + rows * (wy + gap_y) + legend_h
    img = np.empty((height, width, 3), np.uint8)
    img[:] = _BG
    palette = np.array([COLOURS["cov0"], COLOURS["cov1"], COLOURS["cov2"], COLOURS["cov3"]], np.uint8)
    panels = {}
    order = list(enumerate(starts))  # lowest band first, reading order
    for slot, (b, k0) in enumerate(order):
        r, c = divmod(slot, columns)
        k1 = min(nz, k0 + layers)
        panel = Panel(
            f"band {b}",
            (0, 1),
            (margin_l + c * (wx + gap_x), margin_t + r * (wy + gap_y), wx, wy),
            ((lo[0], hi[0]), (lo[1], hi[1])),
        )
        panels[panel.name] = panel
        part = cov[:, :, k0:k1]
        worst = np.minimum(part.min(axis=2), 3)
        _paint_cells(img, panel, palette[worst], np.ones_like(worst, bool))
        below = float(np.count_nonzero(part < 2)) / part.size
        blind = float(np.count_nonzero(part == 0)) / part.size
        z0, z1 = lo[2] + k0 * voxel, lo[2] + k1 * voxel
        _frame_panel(img, panel, "")
        left, top = panel.rect_px[:2]
        _text(img, f"z {z0:g}-{z1:g} mm", (left + 20, top - 26), 0.5)
        _text(img, f"<2 cameras {100 * below:.1f} %, none {100 * blind:.1f} %", (left + 20, top - 9), 0.42)
        if outline_mm is not None:
            (ox0, oy0), (ox1, oy1) = np.asarray(outline_mm, float).reshape(2, -1)[:, :2]
            _box_outline(
                img,
                panel,
                Box(np.array([(ox0 + ox1) / 2, (oy0 + oy1) / 2, 0.0]), np.array([ox1 - ox0, oy1 - oy0, 1.0]), 0.0),
                COLOURS["truth"],
                dashed=True,
            )
        _cameras_on_top(img, panel, cameras)
    y = height - legend_h + 18
    x = margin_l
    for key, label in (
        ("cov0", "no camera (blind)"),
        ("cov1", "one camera only"),
        ("cov2", "two cameras"),
        ("cov3", "three or more"),
    ):
        cv2.rectangle(img, (x, y - 11), (x + 12, y + 1), COLOURS[key], -1)
        _text(img, label, (x + 18, y), 0.45)
        x += 40 + cv2.getTextSize(label, _FONT, 0.45, 1)[0][0]
    note = "each cell: the fewest cameras seeing any voxel of that column in the band; triangles: cameras"
    if outline_mm is not None:
        note += "; dashed: the outline given"
    _text(img, _fit(note, width - margin_l - 10, 0.4), (margin_l, y + 22), 0.4)
    _text(
        img,
        _fit(title or f"camera coverage of the guarded volume, {voxel:g} mm voxels", width - 20, 0.55),
        (10, 24),
        0.55,
    )
    return Picture(img, panels)


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a BGR picture; RuntimeError if OpenCV cannot encode it."""
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])  # fast; flat colours compress anyway
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


# --------------------------------------------------------------------------- for the supervisor / dashboard
def occupancy_summary(report, frame_seq: int = 0) -> Optional[dict]:
    """The occupancy of one set as plain JSON-able data for the dashboard's snapshot, or None.

    ``report``: anything with ``grid``, ``origin_mm``, ``voxel_mm`` and ``clusters`` (each with
    ``box`` and ``volume_mm3``; ``counts``, ``seen``, ``touches_robot`` when present), e.g. the
    watcher's occupancy report or an :class:`assys.OccupancyResult`.
    """
    if report is None:
        return None
    grid = np.asarray(report.grid)
    n = np.bincount(grid.ravel(), minlength=4)
    clusters = []
    for c in report.clusters:
        box = c.box
        clusters.append(
            {
                "center_mm": [round(float(v), 1) for v in box.center_mm],
                "size_mm": [round(float(v), 1) for v in box.size_mm],
                "yaw_deg": round(float(box.yaw_deg), 2),
                "volume_mm3": float(c.volume_mm3),
                "counts": bool(getattr(c, "counts", True)),
                "seen": bool(getattr(c, "seen", True)),
                "touches_robot": bool(getattr(c, "touches_robot", False)),
            }
        )
    return {
        "frame_seq": int(frame_seq),
        "shape": [int(v) for v in grid.shape],
        "origin_mm": [float(v) for v in report.origin_mm],
        "voxel_mm": float(report.voxel_mm),
        "voxels": {"free": int(n[FREE]), "occupied": int(n[OCCUPIED]), "robot": int(n[ROBOT]), "blind": int(n[BLIND])},
        "clusters": clusters,
    }


def occupancy_png(report, cameras=None, title: str = "") -> Optional[bytes]:
    """:func:`occupancy_views` of a report (see :func:`occupancy_summary`) as PNG bytes, None without one.

    Clusters that do not count as obstacles (``counts`` False) are outlined yellow.
    """
    if report is None:
        return None
    clusters = list(report.clusters)
    picture = occupancy_views(
        report.grid,
        report.origin_mm,
        report.voxel_mm,
        [c.box for c in clusters],
        evidence=getattr(report, "evidence", None),
        counts=[bool(getattr(c, "counts", True)) for c in clusters],
        cameras=cameras,
        title=title,
        px_per_mm=None,
    )
    return encode_png(picture.image)


_COVERAGE_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # per grid object: its pictures


def _cache(occupancy) -> dict:
    try:
        return _COVERAGE_CACHE.setdefault(occupancy, {})
    except TypeError:  # an object without weak references: no caching
        return {}


def coverage_summary(occupancy, band_mm: float = 400.0) -> Optional[dict]:
    """Where the guarded volume is seen by fewer than two / no cameras, per height band, as JSON-able
    data; None without an occupancy grid. ``occupancy``: an :class:`assys.Occupancy` (its coverage is
    fixed for fixed cameras, so the answer is computed once per grid)."""
    if occupancy is None or not hasattr(occupancy, "coverage"):
        return None
    cache = _cache(occupancy)
    key = ("summary", float(band_mm))
    if key not in cache:
        cov = np.asarray(occupancy.coverage)
        voxel = float(occupancy.voxel_mm)
        z0 = float(np.asarray(occupancy.origin_mm)[2])
        layers = max(1, int(round(band_mm / voxel)))
        bands = []
        for k0 in range(0, cov.shape[2], layers):
            part = cov[:, :, k0 : k0 + layers]
            bands.append(
                {
                    "z_min_mm": z0 + k0 * voxel,
                    "z_max_mm": z0 + min(cov.shape[2], k0 + layers) * voxel,
                    "below_two": round(float(np.count_nonzero(part < 2)) / part.size, 4),
                    "blind": round(float(np.count_nonzero(part == 0)) / part.size, 4),
                }
            )
        cache[key] = {
            "below_two": round(float(np.count_nonzero(cov < 2)) / cov.size, 4),
            "blind": round(float(np.count_nonzero(cov == 0)) / cov.size, 4),
            "n_cameras": int(getattr(occupancy, "n_cameras", 0)),
            "bands": bands,
        }
    return cache[key]


def coverage_png(occupancy, cameras=None, band_mm: float = 400.0) -> Optional[bytes]:
    """:func:`coverage_map` of an :class:`assys.Occupancy` as PNG bytes (computed once per grid), None without one."""
    if occupancy is None or not hasattr(occupancy, "coverage"):
        return None
    cache = _cache(occupancy)
    key = ("png", float(band_mm))
    if key not in cache:
        s = coverage_summary(occupancy, band_mm)
        picture = coverage_map(
            occupancy.coverage,
            occupancy.origin_mm,
            occupancy.voxel_mm,
            band_mm,
            cameras=cameras,
            title=f"camera coverage of the guarded volume: {100 * s['below_two']:.1f} % seen by "
            f"fewer than two cameras, {100 * s['blind']:.1f} % by none",
        )
        cache[key] = encode_png(picture.image)
    return cache[key]
