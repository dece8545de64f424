"""The issue-12 acceptance suites as functions: scenes, the product's answers, the judge's verdict.

Shared by tests/test_acceptance_perception.py (a seeded subset in ``make test``, the full sizes
with ``ASSYS_ACCEPTANCE=full``) and bench/acceptance_perception.py (the full suites with
progress lines and the figures for bench/RESULTS.md and docs/perception.md).

Each suite is a list of independent *cases*, each a function of one integer seed, so any failure
is reproduced by its seed alone (``python bench/acceptance_perception.py --suite NAME --seed N``).
A case returns an :class:`Outcome`: the failures (each message names the suite, the seed and
what failed) and the figures it measured.

Scoring is independent of the product: the truth is the simulator's scene (the true solids'
parameters, read through :func:`true_obstacles`) and ``occupancy_truth``, cross-checked by the
judge's own inside test (:mod:`acceptance_judge`); containment of a reported box is the judge's
own exact test with a 10 mm tolerance.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # acceptance_judge, also for bench/

import acceptance_judge as judge  # noqa: E402

__all__ = ["FULL", "SUITES", "Outcome", "run_case", "case_seeds", "perturbed_rig"]

FULL = os.environ.get("ASSYS_ACCEPTANCE", "").strip().lower() == "full"

# Cases per suite: (full size, subset size in make test). Issue 12: >= 1,000 placements,
# >= 1,000 empty sets, >= 500 mixed scenes (>= 100 non-box), >= 99 % of the uncertainty scenes.
SIZES = {
    "detection": (100, 3),  # cases of PLACEMENTS_PER_CASE (10) placements
    "empty": (100, 3),  # cases of EMPTY_SETS_PER_CASE (10) sets
    "mixed": (500, 20),
    "uncertainty": (200, 12),
}
# Seeds of different suites never coincide (a case is reproducible from (suite, seed) alone).
SEED_BASE = {"detection": 1_000_000, "empty": 2_000_000, "mixed": 3_000_000, "uncertainty": 4_000_000}

TOL_MM = 10.0  # issue 12: boxes contain the truth to within 10 mm
CALIB_SHIFT_MM = 2.0  # the calibration's acceptance: 2 mm ...
CALIB_ANGLE_DEG = 0.1  # ... and 0.1 deg


@dataclass
class Outcome:
    """What one case measured. ``failures`` empty = passed."""

    suite: str
    seed: int
    failures: list = field(default_factory=list)
    figures: dict = field(default_factory=dict)

    def fail(self, what: str) -> None:
        self.failures.append(f"[{self.suite} seed {self.seed}] {what}")


def case_seeds(suite: str, full: bool = FULL) -> list[int]:
    n = SIZES[suite][0 if full else 1]
    return [SEED_BASE[suite] + i for i in range(n)]


# ---------------------------------------------------------------------------------------------
# Calibration error within acceptance: the detector is given this rig, the renderer the true one.
# ---------------------------------------------------------------------------------------------


def _rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1 - np.cos(angle_rad)) * (k @ k)


def perturbed_rig(rig, rng: np.random.Generator, shift_mm: float = CALIB_SHIFT_MM, angle_deg: float = CALIB_ANGLE_DEG):
    """The rig with every camera's pose moved by ``shift_mm`` and turned by ``angle_deg`` about a
    random axis through its centre (the worst case within the calibration's acceptance)."""
    from assys.geometry import Camera, CameraRig

    cams = {}
    for name, cam in zip(rig.names, rig.cameras):
        d = rng.normal(size=3)
        centre = cam.center_world + shift_mm * d / np.linalg.norm(d)
        turn = _rotation(rng.normal(size=3), np.radians(angle_deg))
        R = cam.R @ turn  # world_from_cam turned in the world frame
        cams[name] = Camera(cam.K, cam.dist, R, -R @ centre, cam.image_size, name=name)
    return CameraRig(cams)


# ---------------------------------------------------------------------------------------------
# The judge on the product's answers.
# ---------------------------------------------------------------------------------------------


def voxel_centres(origin_mm, shape, voxel_mm) -> np.ndarray:
    """(nx, ny, nz, 3) centres, the Occupancy convention: origin + (i + 0.5) * voxel."""
    idx = [np.arange(n) for n in shape]
    g = np.stack(np.meshgrid(*idx, indexing="ij"), axis=-1).astype(float)
    return np.asarray(origin_mm, float) + (g + 0.5) * float(voxel_mm)


def own_truth_grid(obstacles, origin_mm, shape, voxel_mm) -> np.ndarray:
    """The judge's own voxel-centre-inside grid (bool (nx, ny, nz)) of a list of solid groups."""
    origin = np.asarray(origin_mm, float)
    grid = np.zeros(shape, bool)
    for solids in obstacles:
        for s in solids:
            lo, hi = judge.bounds([s])
            i0 = np.clip(np.floor((lo - origin) / voxel_mm - 0.5).astype(int), 0, np.array(shape))
            i1 = np.clip(np.ceil((hi - origin) / voxel_mm + 0.5).astype(int), 0, np.array(shape))
            if np.any(i1 <= i0):
                continue
            sub = voxel_centres(origin + i0 * voxel_mm, tuple(i1 - i0), voxel_mm)
            hit = judge.inside(s, sub.reshape(-1, 3)).reshape(sub.shape[:3])
            grid[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]] |= hit
    return grid


def judge_occupancy(out: Outcome, occupancy, truth_grid: np.ndarray, own_grid: np.ndarray) -> None:
    """Every voxel whose centre is inside a true obstacle must not be FREE (nor ROBOT); the
    simulator's truth and the judge's own must agree; the over-estimate is recorded."""
    grid = np.asarray(occupancy.grid)
    if grid.shape != truth_grid.shape:
        out.fail(f"occupancy grid shape {grid.shape} differs from the truth grid {truth_grid.shape}")
        return
    disagree = int(np.count_nonzero(truth_grid != own_grid))
    if disagree:
        out.fail(
            f"simulator occupancy_truth and the judge's inside test disagree on {disagree} voxels "
            f"(sim {int(truth_grid.sum())}, judge {int(own_grid.sum())})"
        )
    truth = truth_grid | own_grid
    free_inside = truth & (grid == 0)
    robot_inside = truth & (grid == 2)
    blind_inside = truth & (grid == 3)
    for what, bad in (("FREE", free_inside), ("ROBOT", robot_inside)):
        n = int(np.count_nonzero(bad))
        if n:
            i = np.argwhere(bad)[0]
            c = np.asarray(occupancy.origin_mm, float) + (i + 0.5) * occupancy.voxel_mm
            out.fail(
                f"{n} voxel(s) inside a true obstacle are {what}, e.g. index {tuple(int(v) for v in i)} "
                f"centre {np.round(c, 1).tolist()} mm"
            )
    n_true = int(np.count_nonzero(truth))
    out.figures["true_voxels"] = n_true
    out.figures["blind_true_voxels"] = int(np.count_nonzero(blind_inside))
    out.figures["occupied_voxels"] = int(np.count_nonzero(grid == 1))
    if n_true:
        out.figures["overestimate"] = out.figures["occupied_voxels"] / n_true


def judge_boxes(out: Outcome, boxes, precise, obstacles, names=None, tol_mm: float = TOL_MM, z_clip=None) -> None:
    """Never a wrong box: every true obstacle lies in a reported box (to within ``tol_mm``), and
    every *precise* box that overlaps a true obstacle contains the one it overlaps most (a
    conservative cluster box may reach over a neighbour: it contains its own cluster, and the
    neighbour must then lie in its own box by the first rule).

    Only the obstacles' parts within ``z_clip`` (default: the guarded volume's heights) are
    judged. Records, per obstacle, the indices of the boxes that contain it.
    """
    if z_clip is None:
        lo, hi = guarded_volume()
        z_clip = (float(lo[2]), float(hi[2]))
    boxes = list(boxes)
    precise = list(precise) if precise is not None else [False] * len(boxes)
    if len(precise) != len(boxes):
        out.fail(f"{len(boxes)} obstacles but {len(precise)} precise flags")
        return
    names = names or [f"obstacle {k}" for k in range(len(obstacles))]
    # Overlap of each box with each obstacle, on points inside the obstacle (its own samples).
    samples = [_obstacle_samples(solids, z_clip=z_clip) for solids in obstacles]
    overlap = np.zeros((len(boxes), len(obstacles)))
    for b, box in enumerate(boxes):
        for o, pts in enumerate(samples):
            overlap[b, o] = np.mean(box.contains(pts)) if len(pts) else 0.0
    per_obstacle = []
    for o, solids in enumerate(obstacles):
        excess = [judge.containment_excess_mm(box, solids, z_clip) for box in boxes]
        holders = [b for b, (e, _) in enumerate(excess) if e <= tol_mm]
        if not holders:
            if not boxes:
                out.fail(f"{names[o]} has no box at all (no obstacles reported)")
            else:
                b = int(np.argmax(overlap[:, o])) if overlap.size else 0
                e, where = excess[b]
                out.fail(
                    f"{names[o]} is not contained in any reported box: best box {b} "
                    f"({'precise' if precise[b] else 'conservative'}) misses it by {e:.1f} mm ({where}); "
                    f"box centre {np.round(boxes[b].center_mm, 1).tolist()} size {np.round(boxes[b].size_mm, 1).tolist()} "
                    f"yaw {boxes[b].yaw_deg:.1f}"
                )
        per_obstacle.append(holders)
    for b, box in enumerate(boxes):
        if not precise[b] or not overlap.shape[1] or overlap[b].max() <= 0:
            continue
        o = int(np.argmax(overlap[b]))
        e, where = judge.containment_excess_mm(box, obstacles[o], z_clip)
        if e > tol_mm:
            out.fail(
                f"wrong box: box {b} ({'precise' if precise[b] else 'conservative'}) overlaps {names[o]} "
                f"but misses it by {e:.1f} mm ({where})"
            )
    out.figures["n_boxes"] = len(boxes)
    out.figures["n_precise"] = int(sum(bool(p) for p in precise))
    out.figures["holders"] = per_obstacle


def _obstacle_samples(solids, n: int = 400, z_clip=None) -> np.ndarray:
    """Up to n points inside the group of solids (and within z_clip), drawn with a fixed seed."""
    rng = np.random.default_rng(0)
    lo, hi = judge.bounds(solids)
    if z_clip is not None:
        lo[2], hi[2] = max(lo[2], z_clip[0]), min(hi[2], z_clip[1])
        if lo[2] >= hi[2]:
            return np.zeros((0, 3))
    p = rng.uniform(lo, hi, (n * 6, 3))
    keep = np.zeros(len(p), bool)
    for s in solids:
        keep |= judge.inside(s, p)
    return p[keep][:n]


# ---------------------------------------------------------------------------------------------
# The simulator and the product, read through one small adapter each (their APIs are another
# helper's; only these functions know the names).
# ---------------------------------------------------------------------------------------------


def sim_rig():
    from assys.sim import default_rig

    return default_rig()


def guarded_volume():
    """(min (3,), max (3,)) of the volume the cameras guard, mm."""
    from assys.sim import WORKSPACE_MAX_MM, WORKSPACE_MIN_MM

    return np.asarray(WORKSPACE_MIN_MM, float), np.asarray(WORKSPACE_MAX_MM, float)


def true_obstacles(scene) -> tuple[list, list]:
    """The scene's physical objects inside the guarded volume as groups of :class:`TrueSolid`
    (one group per obstacle), and a name for each; built from the solids' parameters only."""
    groups, names = [], []
    for name, items in _scene_groups(scene):
        solids = [_as_true_solid(item) for item in items]
        lo, hi = judge.bounds(solids)
        vmin, vmax = guarded_volume()
        if np.all(hi > vmin) and np.all(lo < vmax):
            groups.append(solids)
            names.append(name)
    return groups, names


def _scene_groups(scene):
    """(name, [primitive]) for every physical object of the scene (obstacles, clutter, occluders)."""
    out = []
    if getattr(scene, "obstacle", None) is not None:
        out.append(("the obstacle box", _parts(scene.obstacle)))
    for k, ob in enumerate(getattr(scene, "obstacles", ()) or ()):
        out.append((f"obstacle {k} ({getattr(ob, 'kind', type(ob).__name__)})", _parts(ob)))
    for label in ("clutter", "occluders"):
        for k, s in enumerate(getattr(scene, label, ()) or ()):
            out.append((f"{label} {k}", _parts(s)))
    return out


def _parts(thing) -> list:
    """The primitives of an Obstacle (``parts``), a Solid (``box``) or a bare primitive."""
    if hasattr(thing, "parts"):
        return list(thing.parts)
    if hasattr(thing, "obstacle") and hasattr(thing.obstacle, "parts"):
        return list(thing.obstacle.parts)
    if hasattr(thing, "box") and not hasattr(thing, "size_mm"):
        return [thing.box]
    return [thing]


def _as_true_solid(item) -> judge.TrueSolid:
    """One primitive of the simulator, by its parameters only (its own geometry is not used)."""
    kind = type(item).__name__
    if kind == "Box":
        return judge.box_solid(item.center_mm, item.size_mm, item.yaw_deg)
    if kind == "Cylinder":
        c = np.asarray(item.center_xy_mm, float)
        z0, z1 = float(item.z0_mm), float(item.z1_mm)
        return judge.cylinder_solid([c[0], c[1], (z0 + z1) / 2.0], float(item.radius_mm), z1 - z0)
    if kind == "Prism":
        return judge.prism_solid(item.polygon_xy_mm, float(item.z0_mm), float(item.z1_mm))
    if kind == "Capsule":
        return judge.capsule_solid(item.p0_mm, item.p1_mm, float(item.radius_mm))
    raise TypeError(f"the acceptance judge does not know the simulator solid {item!r}")


def obstacle_detector(rig, calibration=None):
    """A fresh detector for the rig (the rig it believes in)."""
    from assys.perception import ObstacleDetector, PerceptionConfig

    return ObstacleDetector(rig, PerceptionConfig())


def learn_background(detector, empty_frames) -> None:
    """Feed empty-cell sets until the detector's background model is ready."""
    for frames in empty_frames:
        detector.watch(frames)
        if _ready(detector):
            return
    raise AssertionError(f"the detector was not ready after {len(empty_frames)} empty sets")


def _ready(detector) -> bool:
    return bool(detector.last_watch is not None and detector.last_watch.ready)


def occupancy_of(watch):
    return getattr(watch, "occupancy", None)


def obstacles_of(reconstruction) -> tuple[list, list]:
    """(boxes, precise flags) handed to the planner."""
    if hasattr(reconstruction, "obstacles"):
        return list(reconstruction.obstacles), list(reconstruction.precise)
    return ([reconstruction.box], [True]) if reconstruction.ok else ([], [])


# ---------------------------------------------------------------------------------------------
# The cases.
# ---------------------------------------------------------------------------------------------


def run_case(suite: str, seed: int) -> Outcome:
    """Run one case of a suite; an exception inside the product is a failure naming the seed."""
    out = Outcome(suite, seed)
    try:
        CASES[suite](out, np.random.default_rng(seed))
    except Exception as exc:  # the product raising on a valid scene is a failure of that case
        import traceback

        tb = traceback.extract_tb(exc.__traceback__)[-1]
        out.fail(f"raised {type(exc).__name__}: {exc} (at {Path(tb.filename).name}:{tb.lineno})")
    return out


# Render settings of every suite: the network cameras' noise and MJPEG compression.
NOISE_SIGMA = 2.0
JPEG_QUALITY = 80
FLOOR_KINDS = ("tiles", "stone", "asphalt", "light")
JITTER_PX = 0.5  # issue 12: sub-pixel camera jitter up to 0.5 px


_RENDERERS: dict = {}
_NOISE_BANK: list = []


def raw_renderer(rig):
    """The process's noise-free renderer for this rig (textures and ray tables built once)."""
    from assys.sim import Renderer, RenderOptions

    key = tuple(np.round(np.concatenate([c.P.ravel() for c in rig.cameras]), 6))
    renderer = _RENDERERS.get(key)
    if renderer is None:
        renderer = _RENDERERS[key] = Renderer(rig.cameras, RenderOptions(noise_sigma=0.0, jpeg_quality=None), seed=7)
    return renderer


def _render(rig, scene, rng) -> list:
    """One set of frames: the simulator's noise-free image formation, then sensor noise
    (NOISE_SIGMA, drawn from a bank of noise frames by ``rng``) and a JPEG round trip.

    One renderer per rig is kept for the whole process, so each floor's texture and each
    camera's ray table are built once; the sensor stage is here so that a case's frames depend
    on its own seed only, not on what ran before it."""
    import cv2

    renderer = raw_renderer(rig)
    if not _NOISE_BANK:
        bank = np.random.default_rng(99)
        w, h = rig.cameras[0].image_size
        for _ in range(8):
            n = np.round(bank.normal(0.0, NOISE_SIGMA, (h, w, 3)))
            _NOISE_BANK.append((np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8)))
    frames = []
    for img in renderer.render_all(scene):
        up, down = _NOISE_BANK[int(rng.integers(len(_NOISE_BANK)))]
        img = cv2.subtract(cv2.add(img, up), down)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        frames.append(cv2.imdecode(buf, cv2.IMREAD_COLOR))
    return frames


def _floors() -> list:
    """The floors of the suites: every kind, plain and with a painted safety line (a fixed
    list, so each texture is built once per process)."""
    from assys.sim.floors import Floor, PaintedLine

    lo, hi = guarded_volume()
    out = []
    for k, kind in enumerate(FLOOR_KINDS):
        out.append(Floor(kind=kind, seed=11 * k))
        style = ("white", "yellow", "hazard", "hazard")[k]
        x = lo[0] + (0.3 + 0.15 * k) * (hi[0] - lo[0])
        out.append(
            Floor(
                kind=kind,
                seed=11 * k + 5,
                lines=(
                    PaintedLine(
                        (x, lo[1] - 600.0), (x + 150.0 * (k - 1.5), hi[1] + 600.0), width_mm=100.0, style=style
                    ),
                    PaintedLine(
                        (lo[0] - 600.0, 0.4 * lo[1]), (hi[0] + 600.0, 0.2 * hi[1]), width_mm=80.0, style="yellow"
                    ),
                ),
            )
        )
    return out


def _random_floor(rng):
    floors = _floors()
    return floors[int(rng.integers(len(floors)))]


def _random_lighting(rng, extra=()):
    """One or two lamps above the cell, point (hard shadows) or area (soft), plus ``extra``."""
    from assys.sim.lighting import Light, Lighting

    lights = []
    for _ in range(int(rng.integers(1, 3))):
        pos = (float(rng.uniform(200, 1700)), float(rng.uniform(-1200, 1200)), float(rng.uniform(2300, 3200)))
        size = (0.0, 0.0) if rng.random() < 0.5 else (float(rng.uniform(200, 800)), float(rng.uniform(200, 800)))
        lights.append(Light(pos, intensity=float(rng.uniform(0.8, 2.0)), size_mm=size, samples=9))
    return Lighting(tuple(lights) + tuple(extra), ambient=float(rng.uniform(0.6, 1.2)))


def _jitter(rng, n_views: int) -> np.ndarray:
    """Per-view image shifts (n_views, 2), px, each within JITTER_PX."""
    a = rng.uniform(0, 2 * np.pi, n_views)
    r = JITTER_PX * np.sqrt(rng.uniform(0, 1, n_views))
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def _exposures(rng, n_views: int):
    from assys.sim.lighting import random_exposure

    return tuple(random_exposure(rng) for _ in range(n_views))


def _learnt_detector(det_rig, empty_scene, rng, true_rig=None):
    """A detector (believing ``det_rig``) that has learnt ``empty_scene`` as the renderer draws
    it for ``true_rig`` (default: the same rig), each frame with its own noise."""
    detector = obstacle_detector(det_rig)
    frames = [_render(true_rig or det_rig, empty_scene, rng) for _ in range(detector.config.background_frames + 1)]
    learn_background(detector, frames)
    return detector


PLACEMENTS_PER_CASE = 10


def detection_case(out: Outcome, rng: np.random.Generator) -> None:
    """PLACEMENTS_PER_CASE cylinder test pieces, one at a time, after one learnt background
    (a random floor under random lamps): each 70 or 200 mm across, 300-1800 mm tall, anywhere
    in the guarded volume, in the floor's own grey, dark or light, under a random exposure and
    jitter. Each must be held (the detector reports presence, the supervisor's hold)."""
    from dataclasses import replace

    from assys.sim.materials import DARK_BGR, FLOOR_GREY, WHITE_BGR, Material
    from assys.sim.scene import CellScene
    from assys.sim.shapes import cylinder_obstacle

    rig = sim_rig()
    n = len(rig)
    floor = _random_floor(rng)
    empty = CellScene(floor=floor, lighting=_random_lighting(rng))
    detector = _learnt_detector(rig, empty, rng)
    lo, hi = guarded_volume()
    placements = []
    for k in range(PLACEMENTS_PER_CASE):
        diameter = (70.0, 200.0)[int(rng.integers(2))]
        height = float(rng.uniform(300.0, 1800.0))
        colour = ("floor grey", "dark", "light")[int(rng.integers(3))]
        r = diameter / 2.0
        x, y = (float(rng.uniform(lo[i] + r, hi[i] - r)) for i in range(2))
        bgr = {"floor grey": FLOOR_GREY, "dark": DARK_BGR, "light": WHITE_BGR}[colour]
        piece = cylinder_obstacle(x, y, diameter, height, Material(color_bgr=bgr))
        scene = replace(empty, obstacles=(piece,), exposure=_exposures(rng, n), jitter_px=_jitter(rng, n))
        watch = detector.watch(_render(rig, scene, rng))
        held = bool(watch.present)
        what = (
            f"placement {k}: {colour} {diameter:.0f} mm x {height:.0f} mm cylinder at ({x:.0f}, {y:.0f}) "
            f"on a {floor.kind} floor{' with painted lines' if floor.lines else ''}"
        )
        placements.append(dict(colour=colour, diameter_mm=diameter, height_mm=round(height), held=held))
        if not held:
            out.fail(f"not held: {what}")
            continue
        occ = occupancy_of(watch)
        if occ is not None:
            solids = [_as_true_solid(p) for p in piece.parts]
            if not any(_overlaps(c.box, solids) for c in occ.clusters):
                out.fail(f"held, but by a cluster elsewhere: no cluster box meets the {what}")
    out.figures["placements"] = placements


def _overlaps(box, solids) -> bool:
    pts = _obstacle_samples(solids)
    return bool(len(pts)) and bool(np.any(box.contains(pts, margin_mm=TOL_MM)))


def _outside_lamp(rng):
    """A lamp beyond one side of the guarded volume (hall lighting), 1.4-2.2 m out, 2.4-3 m up:
    part of the cell's lighting (learnt with the empty cell). Returns (side, lamp)."""
    from assys.sim.lighting import Light

    lo, hi = guarded_volume()
    side = int(rng.integers(4))  # beyond -x, +x, -y, +y
    out = float(rng.uniform(1400, 2200))
    along = float(rng.uniform(-300, 300))
    centre = (lo[:2] + hi[:2]) / 2.0
    xy = {
        0: (lo[0] - out, centre[1] + along),
        1: (hi[0] + out, centre[1] + along),
        2: (centre[0] + along, lo[1] - out),
        3: (centre[0] + along, hi[1] + out),
    }[side]
    lamp = Light(
        (float(xy[0]), float(xy[1]), float(rng.uniform(2400, 3000))),
        intensity=float(rng.uniform(1.0, 2.0)),
        size_mm=(0.0, 0.0) if rng.random() < 0.5 else (300.0, 300.0),
        samples=9,
    )
    return side, lamp


def _outside_thing(rng, side: int, lamp):
    """A person or a shelf standing 300-700 mm outside the guarded volume on ``side``, between
    the volume and ``lamp``, so that its shadow falls into the volume. Not an obstacle."""
    from assys.sim.shapes import person, shelf

    lo, hi = guarded_volume()
    gap = float(rng.uniform(300, 700))
    reach = 450.0  # the thing's largest horizontal extent from its centre (a person's arms, a shelf)
    along = float(rng.uniform(-500, 500))
    lx, ly = lamp.position_mm[:2]
    if side < 2:
        inward = np.array([1.0 if side == 0 else -1.0, 0.0])
        xy = np.array([lo[0] - gap - reach if side == 0 else hi[0] + gap + reach, ly + along])
    else:
        inward = np.array([0.0, 1.0 if side == 2 else -1.0])
        xy = np.array([lx + along, lo[1] - gap - reach if side == 2 else hi[1] + gap + reach])
    if rng.random() < 0.6:
        return person(
            float(xy[0]),
            float(xy[1]),
            float(rng.uniform(-180, 180)),
            height_mm=float(rng.uniform(1600, 1900)),
            arms_out=float(rng.uniform(0, 0.4)),
        )
    yaw = float(np.degrees(np.arctan2(inward[1], inward[0])) + 90.0)  # long side along the edge
    return shelf(float(xy[0]), float(xy[1]), yaw, size_mm=(800.0, 300.0, float(rng.uniform(1400, 2000))))


def _label_diagnosis(rig, scene, watch) -> str:
    """Which true pixels the change detection called FOREGROUND, per view (from the simulator's
    per-pixel truth): the floor in a cast shadow, the floor in full light, things outside."""
    views = getattr(watch, "views", None) or []
    parts = []
    for v, view in enumerate(views):
        labels = getattr(view, "labels", None)
        if labels is None:
            continue
        truth = raw_renderer(rig).view_truth(scene, v)
        fg = labels == 1
        floor = truth.category == 0
        shadow = floor & truth.shadow
        parts.append(
            f"{rig.names[v]}: FOREGROUND on shadowed floor {int(np.count_nonzero(fg & shadow))}/"
            f"{int(np.count_nonzero(shadow))} px (SHADOW {int(np.count_nonzero((labels == 2) & shadow))}), "
            f"on lit floor {int(np.count_nonzero(fg & floor & ~truth.shadow))} px, on the outside thing "
            f"{int(np.count_nonzero(fg & (truth.category == 4)))}/{int(np.count_nonzero(truth.category == 4))} px"
        )
    return "; ".join(parts) if parts else "no per-view labels to diagnose"


EMPTY_SETS_PER_CASE = 10


def empty_case(out: Outcome, rng: np.random.Generator) -> None:
    """Empty-cell sets (EMPTY_SETS_PER_CASE after one learnt background) with random exposure
    and white balance, jitter, and in most sets a person or shelf outside the volume whose
    shadow (from a lamp of the cell's lighting beyond it) falls into it: no set may hold."""
    from dataclasses import replace

    from assys.sim.scene import CellScene

    rig = sim_rig()
    n = len(rig)
    floor = _random_floor(rng)
    side, lamp = _outside_lamp(rng)
    empty = CellScene(floor=floor, lighting=_random_lighting(rng, extra=(lamp,)))
    detector = _learnt_detector(rig, empty, rng)
    holds = []
    for k in range(EMPTY_SETS_PER_CASE):
        outside = (_outside_thing(rng, side, lamp),) if rng.random() < 0.8 else ()
        scene = replace(empty, outside=outside, exposure=_exposures(rng, n), jitter_px=_jitter(rng, n))
        watch = detector.watch(_render(rig, scene, rng))
        holds.append(bool(watch.present))
        if watch.present:
            diag = _label_diagnosis(rig, scene, watch)
            occ = occupancy_of(watch)
            where = ""
            if occ is not None and occ.clusters:
                c = max(occ.clusters, key=lambda c: c.volume_mm3)
                where = (
                    f"; largest cluster {c.volume_mm3 / 1e6:.2f} L at "
                    f"{np.round(c.box.center_mm).tolist()} size {np.round(c.box.size_mm).tolist()}"
                )
            out.fail(
                f"hold in the empty cell, set {k}: {floor.kind} floor, "
                f"{'a ' + outside[0].kind + ' outside' if outside else 'nothing outside'}{where}; {diag}"
            )
    out.figures["holds"] = holds


MIXED_KINDS = ("plain box", "taped box", "cylinder", "prism", "l_shape", "table", "person")
MIXED_WEIGHTS = (0.25, 0.25, 0.10, 0.10, 0.10, 0.10, 0.10)


def _random_colour(rng):
    from assys.sim.materials import BLUE_BGR, DARK_BGR, FLOOR_GREY, FOAM_BGR, LIGHT_GREY_BGR, WHITE_BGR

    choices = (FOAM_BGR, FLOOR_GREY, DARK_BGR, WHITE_BGR, LIGHT_GREY_BGR, BLUE_BGR, None)
    c = choices[int(rng.integers(len(choices)))]
    return tuple(float(v) for v in rng.uniform(30, 230, 3)) if c is None else c


def _inside_footprint(obstacle) -> bool:
    """Whether the obstacle's parts lie within the guarded volume's x and y bounds."""
    lo, hi = guarded_volume()
    blo, bhi = judge.bounds([_as_true_solid(p) for p in obstacle.parts])
    return bool(np.all(blo[:2] >= lo[:2]) and np.all(bhi[:2] <= hi[:2]))


def mixed_scene(rng):
    """A random scene mixing every effect of issue 12: a random floor (with or without painted
    lines), one or two lamps (hard or soft shadows), a random exposure and jitter per view, one
    main obstacle of a random kind (plain or taped cardboard box, cylinder, prism, L-shape,
    table with an overhang, person) in a random colour, sometimes a second small one and
    sometimes a person or shelf outside the volume casting a shadow into it.

    Returns (scene, empty scene learnt beforehand, main kind, whether it is the only obstacle)."""
    from dataclasses import replace

    from assys import Box
    from assys.sim import OBSTACLE_REGION_MAX_MM, OBSTACLE_REGION_MIN_MM
    from assys.sim.materials import Label, Material, Tape, cardboard_box
    from assys.sim.scene import CellScene
    from assys.sim.shapes import box_obstacle, cylinder_obstacle, l_shape, person, prism_obstacle, table

    n = len(sim_rig())
    kind = MIXED_KINDS[int(rng.choice(len(MIXED_KINDS), p=MIXED_WEIGHTS))]
    mat = Material(color_bgr=_random_colour(rng))
    size = rng.uniform([150, 150, 150], [500, 500, 500])
    if kind == "taped box":
        labels = ()
        if rng.random() < 0.5:
            labels = (
                Label(
                    center_mm=tuple(rng.uniform(-0.2, 0.2, 2) * size[:2]),
                    size_mm=(100.0, 70.0),
                    angle_deg=float(rng.uniform(-20, 20)),
                    seed=int(rng.integers(100)),
                ),
            )
        mat = cardboard_box(
            seed=int(rng.integers(100)),
            labels=labels,
            tape=Tape(width_mm=float(rng.uniform(40, 60)), offset_mm=float(rng.uniform(-0.1, 0.1) * size[1])),
        )
    dims = rng.uniform(0, 1, 6)  # the shape's own proportions, drawn once (placement is redrawn)

    def make(x, y, yaw):
        if kind in ("plain box", "taped box"):
            return box_obstacle(Box.on_floor(x, y, size, yaw), mat)
        if kind == "cylinder":
            return cylinder_obstacle(x, y, 70 + 330 * dims[0], 200 + 1000 * dims[1], mat)
        if kind == "prism":
            k = 3 + int(dims[0] * 5)
            ang = np.linspace(0, 2 * np.pi, k, endpoint=False) + yaw + (dims[1] - 0.5) * (np.pi / k)
            rad = 100 + 200 * dims[2]
            return prism_obstacle(
                np.column_stack([x + rad * np.cos(ang), y + rad * np.sin(ang)]), 150 + 650 * dims[3], mat
            )
        if kind == "l_shape":
            return l_shape(
                x,
                y,
                yaw,
                long_mm=400 + 400 * dims[0],
                short_mm=300 + 300 * dims[1],
                width_mm=150 + 100 * dims[2],
                height_mm=200 + 500 * dims[3],
                material=mat,
            )
        if kind == "table":
            return table(
                x,
                y,
                yaw,
                top_mm=(600 + 400 * dims[0], 400 + 300 * dims[1]),
                height_mm=600 + 300 * dims[2],
                overhang_mm=50 + 100 * dims[3],
                material=mat,
            )
        return person(x, y, yaw, height_mm=1500 + 400 * dims[0], material=mat, arms_out=float(dims[1]))

    # Wholly inside the guarded volume's footprint: the occupancy ends at its bounds, and the
    # judge compares boxes with the obstacle there (heights above it are cut, see judge_boxes).
    for _ in range(200):
        x, y = (float(v) for v in rng.uniform(OBSTACLE_REGION_MIN_MM, OBSTACLE_REGION_MAX_MM))
        main = make(x, y, float(rng.uniform(-180, 180)))
        if _inside_footprint(main):
            break
    else:
        raise AssertionError(f"no placement of a {kind} inside the guarded volume")
    obstacles = [main]
    if rng.random() < 0.25:  # a second, small obstacle at least 300 mm away
        lo, hi = main.aabb()
        for _ in range(20):
            x2, y2 = (float(v) for v in rng.uniform(OBSTACLE_REGION_MIN_MM - 200, OBSTACLE_REGION_MAX_MM + 200))
            if x2 < lo[0] - 450 or x2 > hi[0] + 450 or y2 < lo[1] - 450 or y2 > hi[1] + 450:
                m2 = Material(color_bgr=_random_colour(rng))
                if rng.random() < 0.5:
                    second = box_obstacle(
                        Box.on_floor(
                            x2, y2, rng.uniform([100, 100, 100], [250, 250, 400]), float(rng.uniform(-180, 180))
                        ),
                        m2,
                    )
                else:
                    second = cylinder_obstacle(x2, y2, float(rng.uniform(70, 200)), float(rng.uniform(300, 1000)), m2)
                if _inside_footprint(second):
                    obstacles.append(second)
                    break
    outside, extra = (), ()
    if rng.random() < 0.25:
        side, lamp = _outside_lamp(rng)
        outside, extra = (_outside_thing(rng, side, lamp),), (lamp,)
    empty = CellScene(floor=_random_floor(rng), lighting=_random_lighting(rng, extra=extra))
    scene = replace(
        empty, obstacles=tuple(obstacles), outside=outside, exposure=_exposures(rng, n), jitter_px=_jitter(rng, n)
    )
    return scene, empty, kind, len(obstacles) == 1


def mixed_case(out: Outcome, rng: np.random.Generator) -> None:
    """A random scene mixing every effect (:func:`mixed_scene`): every voxel whose centre is
    inside a true obstacle must be occupied, every box handed on must contain its obstacle
    (10 mm), and for a lone plain or taped box the precise box is counted (and its error)."""
    from assys.sim.ground_truth import occupancy_truth

    rig = sim_rig()
    scene, empty, kind, alone = mixed_scene(rng)
    out.figures.update(kind=kind, non_box=kind not in ("plain box", "taped box"), alone=alone)
    detector = _learnt_detector(rig, empty, rng)
    frames = _render(rig, scene, rng)
    watch = detector.watch(frames)
    frames = _render(rig, scene, rng)  # a second set, still, as the supervisor sees before it reconstructs
    watch = detector.watch(frames)
    obstacles, names = true_obstacles(scene)
    names = [f"{nm}, a {kind} scene" if k == 0 else nm for k, nm in enumerate(names)]
    occ = occupancy_of(watch)
    conservative = Outcome(out.suite, out.seed)
    if occ is None:
        conservative.fail("watch() returned no occupancy")
    else:
        grid = np.asarray(occ.grid)
        truth = occupancy_truth(scene, occ.origin_mm, grid.shape, occ.voxel_mm)
        own = own_truth_grid(obstacles, occ.origin_mm, grid.shape, occ.voxel_mm)
        judge_occupancy(conservative, occ, truth, own)
        if not watch.present:
            conservative.fail(f"no presence (no hold) with {', '.join(names)} in the cell")
    rec = detector.reconstruct(frames)
    boxes, precise = obstacles_of(rec)
    boxes_out = Outcome(out.suite, out.seed)
    judge_boxes(boxes_out, boxes, precise, obstacles, names)
    out.failures += [m + f" ({kind} scene)" for m in conservative.failures + boxes_out.failures]
    out.figures.update(conservative.figures)
    out.figures.update(boxes_out.figures)
    out.figures["conservative_ok"] = not conservative.failures
    out.figures["boxes_ok"] = not boxes_out.failures
    if kind in ("plain box", "taped box") and alone:
        holders = boxes_out.figures.get("holders", [[]])[0] if boxes_out.figures.get("holders") else []
        exact = [b for b in holders if precise[b]]
        out.figures["precise_accepted"] = bool(exact)
        if exact:
            t = obstacles[0][0]
            err = judge.top_corner_errors_mm(boxes[exact[0]], t.center, t.size, t.yaw_deg)
            out.figures["precise_corner_err_mm"] = [float(e) for e in err]
        else:
            out.figures["precise_refused"] = [
                f"[mixed seed {out.seed}] {kind}: precise box not accepted "
                f"({getattr(rec, 'reason', '') or 'no reason given'})"
            ]


def uncertainty_case(out: Outcome, rng: np.random.Generator) -> None:
    """A plain box on a random floor under random lamps, seen by the true rig but measured with
    camera poses off by 2 mm / 0.1 deg: the true top corners must lie within 3 x uncertainty_mm
    of the precise box's."""
    from dataclasses import replace

    from assys import Box
    from assys.sim import OBSTACLE_REGION_MAX_MM, OBSTACLE_REGION_MIN_MM
    from assys.sim.materials import Material
    from assys.sim.scene import CellScene
    from assys.sim.shapes import box_obstacle

    rig = sim_rig()
    n = len(rig)
    believed = perturbed_rig(rig, rng)
    size = np.array([rng.uniform(150, 500), rng.uniform(150, 500), rng.uniform(150, 500)])
    x, y = rng.uniform(OBSTACLE_REGION_MIN_MM, OBSTACLE_REGION_MAX_MM)
    truth = Box.on_floor(float(x), float(y), size, float(rng.uniform(-180, 180)))
    colour = tuple(float(v) for v in rng.uniform(40, 230, 3))
    empty = CellScene(floor=_random_floor(rng), lighting=_random_lighting(rng))
    detector = _learnt_detector(believed, empty, rng, true_rig=rig)
    scene = replace(empty, obstacles=(box_obstacle(truth, Material(color_bgr=colour)),), jitter_px=_jitter(rng, n))
    frames = _render(rig, scene, rng)
    for _ in range(detector.config.still_frames + 1):
        detector.watch(frames)
    rec = detector.reconstruct(frames)
    boxes, precise = obstacles_of(rec)
    # Containment under calibration error is recorded, not judged here (not an issue-12 bound).
    contained = Outcome(out.suite, out.seed)
    judge_boxes(contained, boxes, precise, [[_as_true_solid(truth)]], ["the box"])
    out.figures["boxes_contain"] = not contained.failures
    chosen = [b for b, p in zip(boxes, precise) if p]
    out.figures["precise"] = bool(chosen)
    if not chosen:
        return
    box = chosen[0]
    u = float(box.uncertainty_mm)
    if not (np.isfinite(u) and u > 0):
        out.fail(f"precise box with uncertainty_mm {u} (must be finite and > 0)")
        return
    err = judge.top_corner_errors_mm(box, truth.center_mm, truth.size_mm, truth.yaw_deg)
    worst = float(err.max())
    out.figures.update(within=worst <= 3.0 * u, worst_err_mm=worst, uncertainty_mm=u, worst_ratio=worst / u)
    if worst > 3.0 * u:
        out.fail(
            f"true top corner {worst:.1f} mm from the box's, outside 3 x uncertainty ({3 * u:.1f} mm); "
            f"box size {np.round(truth.size_mm).tolist()} at ({x:.0f}, {y:.0f})"
        )


CASES = {"detection": detection_case, "empty": empty_case, "mixed": mixed_case, "uncertainty": uncertainty_case}
SUITES = tuple(CASES)


# ---------------------------------------------------------------------------------------------
# Figures over a suite's outcomes.
# ---------------------------------------------------------------------------------------------


def _q(values, q):
    values = [v for v in values if v is not None and np.isfinite(v)]
    return float(np.percentile(values, q)) if values else float("nan")


def summarise(suite: str, outcomes) -> dict:
    """The suite's figures (what bench/RESULTS.md reports) from its outcomes."""
    outcomes = list(outcomes)
    f = [o.figures for o in outcomes]
    s = {"cases": len(outcomes), "failed_cases": sum(bool(o.failures) for o in outcomes)}
    if suite == "detection":
        placed = [p for x in f for p in x.get("placements", [])]
        s["placements"] = len(placed)
        s["held"] = int(sum(bool(p["held"]) for p in placed))
        for key in ("colour", "diameter_mm"):
            for value in sorted({p[key] for p in placed}, key=str):
                sub = [bool(p["held"]) for p in placed if p[key] == value]
                s[f"held {key}={value}"] = f"{sum(sub)}/{len(sub)}"
    elif suite == "empty":
        sets = [h for x in f for h in x.get("holds", [])]
        s["sets"] = len(sets)
        s["holds"] = int(sum(bool(h) for h in sets))
    elif suite == "mixed":
        s["scenes"] = len(f)
        s["non_box_scenes"] = int(sum(bool(x.get("non_box")) for x in f))
        s["conservative_ok"] = int(sum(bool(x.get("conservative_ok")) for x in f))
        s["boxes_ok"] = int(sum(bool(x.get("boxes_ok")) for x in f))
        over = [x.get("overestimate") for x in f]
        s["overestimate_median"] = _q(over, 50)
        s["overestimate_p95"] = _q(over, 95)
        s["blind_true_voxels"] = int(sum(x.get("blind_true_voxels", 0) for x in f))
        plain = [x for x in f if x.get("precise_accepted") is not None]
        s["precise_eligible"] = len(plain)
        s["precise_accepted"] = int(sum(bool(x["precise_accepted"]) for x in plain))
        errs = [e for x in f for e in x.get("precise_corner_err_mm", [])]
        s["precise_corner_err_median_mm"] = _q(errs, 50)
        s["precise_corner_err_p95_mm"] = _q(errs, 95)
        s["precise_corner_err_max_mm"] = _q(errs, 100)
    elif suite == "uncertainty":
        scored = [x for x in f if "within" in x]
        s["scenes"] = len(f)
        s["scored"] = len(scored)
        s["within"] = int(sum(bool(x["within"]) for x in scored))
        s["ratio_median"] = _q([x["worst_ratio"] for x in scored], 50)
        s["ratio_p99"] = _q([x["worst_ratio"] for x in scored], 99)
        s["corner_err_median_mm"] = _q([x["worst_err_mm"] for x in scored], 50)
        s["uncertainty_median_mm"] = _q([x["uncertainty_mm"] for x in scored], 50)
    return s
