"""Seeded scene generators for issue 12's acceptance suites: what breaks perception.

- :func:`detection_scene`: a cylinder test piece (70 or 200 mm across, 300-1800 mm tall)
  anywhere in the guarded volume, in the floor's own grey, dark or light (after IEC TS
  61496-4-3's test pieces).
- :func:`empty_scene`: an empty cell with exposure changes, jitter and shadows thrown into the
  volume by things standing outside it (a person, a shelf) under lamps beyond them.
- :func:`mixed_scene`: one to three obstacles mixing every effect: boxes plain, taped and
  labelled, cylinders, L-shapes, tables, people, prisms; floors with paint; one or two point or
  area lights with shadows; exposure fields; jitter.

Scene ``i`` of a suite is drawn from ``numpy.random.default_rng([seed, i])``, so any subset is
reproducible on its own (``*_suite(seed, n, start)``). Per-frame effects (exposure, jitter) are
redrawn for further frames of the same cell with :func:`with_frame_effects`; the static cell
(floor, lamps, outside things) stays.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Iterator

import numpy as np

from ..box import Box
from .cell import WORKSPACE_MAX_MM, WORKSPACE_MIN_MM
from .floors import Floor, PaintedLine
from .lighting import Light, Lighting, random_exposure
from .materials import (
    BLUE_BGR,
    CARDBOARD_BGR,
    DARK_BGR,
    FLOOR_GREY,
    FOAM_BGR,
    LIGHT_GREY_BGR,
    WHITE_BGR,
    Label,
    Material,
    Tape,
    cardboard_box,
    flat,
)
from .scene import CellScene
from .shapes import Obstacle, cylinder_obstacle, l_shape, person, prism_obstacle, shelf, table

__all__ = [
    "TEST_PIECE_COLOURS",
    "BOX_MATERIAL_NAMES",
    "box_material",
    "random_floor",
    "random_lighting",
    "with_frame_effects",
    "detection_scene",
    "empty_scene",
    "mixed_scene",
    "random_arm",
    "detection_suite",
    "empty_suite",
    "mixed_suite",
]

# The detection-capability colours: the floor's own grey, dark and light.
TEST_PIECE_COLOURS = {"floor": FLOOR_GREY, "dark": DARK_BGR, "light": WHITE_BGR}
CLOTHES_BGR = ((60, 50, 45), (140, 90, 40), (40, 40, 120), (90, 110, 70), (170, 170, 175))


def _volume(volume_min_mm, volume_max_mm):
    lo = np.asarray(WORKSPACE_MIN_MM if volume_min_mm is None else volume_min_mm, float)
    hi = np.asarray(WORKSPACE_MAX_MM if volume_max_mm is None else volume_max_mm, float)
    return lo, hi


def random_floor(
    rng: np.random.Generator, lines_probability: float = 0.6, volume_min_mm=None, volume_max_mm=None
) -> Floor:
    """Tiles, stone, asphalt or a light floor, with 0-2 painted lines crossing the volume."""
    lo, hi = _volume(volume_min_mm, volume_max_mm)
    kind = str(rng.choice(["tiles", "stone", "asphalt", "light"], p=[0.3, 0.3, 0.15, 0.25]))
    lines = []
    if rng.random() < lines_probability:
        for _ in range(int(rng.integers(1, 3))):
            style = str(rng.choice(["hazard", "white", "yellow"]))
            width = float(rng.uniform(50, 120))
            if rng.random() < 0.5:  # along x at some y
                y = float(rng.uniform(lo[1] - 200, hi[1] + 200))
                lines.append(PaintedLine((lo[0] - 800, y), (hi[0] + 800, y), width, style))
            else:
                x = float(rng.uniform(lo[0] - 200, hi[0] + 200))
                lines.append(PaintedLine((x, lo[1] - 800), (x, hi[1] + 800), width, style))
    return Floor(kind, tuple(lines), int(rng.integers(0, 4)))  # few textures: the renderer caches them


def random_lighting(rng: np.random.Generator, n_lights=None, area_probability: float = 0.5) -> Lighting:
    """One or two lamps 2.6-4 m above the cell, point or area (0.3-1.2 m panels)."""
    n = int(rng.integers(1, 3)) if n_lights is None else int(n_lights)
    lights = []
    for _ in range(n):
        pos = (float(rng.uniform(-200, 2000)), float(rng.uniform(-1600, 1600)), float(rng.uniform(2600, 4000)))
        size = (0.0, 0.0)
        if rng.random() < area_probability:
            size = (float(rng.uniform(300, 1200)), float(rng.uniform(300, 1200)))
        lights.append(Light(pos, float(rng.uniform(0.6, 1.2)), size))
    return Lighting(tuple(lights), float(rng.uniform(0.5, 1.5)))


def _jitter(rng: np.random.Generator, n_views: int, max_px: float = 0.5) -> np.ndarray:
    r = max_px * np.sqrt(rng.random(n_views))
    a = rng.uniform(0, 2 * np.pi, n_views)
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def with_frame_effects(
    scene: CellScene,
    rng: np.random.Generator,
    n_views: int = 3,
    exposure: bool = True,
    jitter: bool = True,
    gain_range=(0.75, 1.3),
) -> CellScene:
    """The same cell as another frame: new exposure (gain, white balance, smooth field) and new
    sub-pixel jitter (|shift| <= 0.5 px) per view."""
    return replace(
        scene,
        exposure=tuple(random_exposure(rng, gain_range) for _ in range(n_views)) if exposure else None,
        jitter_px=_jitter(rng, n_views) if jitter else None,
    )


def detection_scene(
    rng: np.random.Generator,
    diameter_mm=None,
    colour=None,
    height_range_mm=(300.0, 1800.0),
    volume_min_mm=None,
    volume_max_mm=None,
    effects: bool = True,
    n_views: int = 3,
) -> CellScene:
    """A cylinder test piece standing anywhere in the guarded volume (its footprint inside it).

    Parameters
    ----------
    diameter_mm : 70 or 200 (or any), None = either at random
    colour : "floor", "dark" or "light" (see :data:`TEST_PIECE_COLOURS`), None = at random
    effects : random floor, lamps with shadows, exposure and jitter (False: legacy floor, no lamps)
    """
    lo, hi = _volume(volume_min_mm, volume_max_mm)
    d = float(rng.choice([70.0, 200.0])) if diameter_mm is None else float(diameter_mm)
    name = str(rng.choice(list(TEST_PIECE_COLOURS))) if colour is None else colour
    if name not in TEST_PIECE_COLOURS:
        raise ValueError(f"colour must be one of {list(TEST_PIECE_COLOURS)}, got {colour!r}")
    h = float(rng.uniform(*height_range_mm))
    x = float(rng.uniform(lo[0] + d / 2, hi[0] - d / 2))
    y = float(rng.uniform(lo[1] + d / 2, hi[1] - d / 2))
    piece = cylinder_obstacle(x, y, d, h, flat(TEST_PIECE_COLOURS[name]))
    scene = CellScene(obstacles=(piece,))
    if effects:
        scene = replace(
            scene, floor=random_floor(rng, volume_min_mm=lo, volume_max_mm=hi), lighting=random_lighting(rng)
        )
        scene = with_frame_effects(scene, rng, n_views)
    return scene


def _outside_caster(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray):
    """A person or a shelf just outside the volume and a lamp beyond it that throws its shadow
    into the volume."""
    side = int(rng.integers(0, 3))  # +x, +y, -y (the robot stands at -x)
    gap = float(rng.uniform(250, 700))
    along = float(rng.uniform(0.2, 0.8))
    if side == 0:
        pos = np.array([hi[0] + gap, lo[1] + along * (hi[1] - lo[1])])
        out = np.array([1.0, 0.0])
    else:
        sgn = 1.0 if side == 1 else -1.0
        pos = np.array([lo[0] + along * (hi[0] - lo[0]), (hi[1] if sgn > 0 else lo[1]) + sgn * gap])
        out = np.array([0.0, sgn])
    yaw = float(np.degrees(np.arctan2(-out[1], -out[0])))
    if rng.random() < 0.6:
        thing = person(
            pos[0],
            pos[1],
            yaw + float(rng.uniform(-40, 40)),
            float(rng.uniform(1550, 1950)),
            flat(CLOTHES_BGR[int(rng.integers(len(CLOTHES_BGR)))]),
            flat((120, 150, 200)),
            arms_out=float(rng.uniform(0, 0.6)),
        )
    else:
        depth = 400.0
        centre = pos + out * (depth / 2)  # the shelf stands entirely beyond the gap
        thing = shelf(
            centre[0],
            centre[1],
            90.0 if side == 0 else 0.0,  # width along the volume's edge
            (float(rng.uniform(800, 1600)), depth, float(rng.uniform(1400, 2200))),
            flat((float(rng.uniform(60, 160)),) * 3),
        )
    # keep it out of the volume (arms, a wide shelf at a corner): move it further out until clear
    for _ in range(100):
        t_lo, t_hi = thing.aabb()
        if np.any(t_hi[:2] < lo[:2] - 50.0) or np.any(t_lo[:2] > hi[:2] + 50.0):
            break
        thing = Obstacle(tuple(_shifted(p, out * 50.0) for p in thing.parts), thing.materials, thing.kind)
        pos = pos + out * 50.0
    # the lamp stands further out, so the shadow falls inwards
    lamp_xy = pos + out * float(rng.uniform(900, 2500)) + np.array([-out[1], out[0]]) * float(rng.uniform(-800, 800))
    size = (0.0, 0.0) if rng.random() < 0.5 else (float(rng.uniform(300, 900)),) * 2
    lamp = Light(
        (float(lamp_xy[0]), float(lamp_xy[1]), float(rng.uniform(2400, 3600))), float(rng.uniform(0.7, 1.3)), size
    )
    return thing, lamp


def _shifted(prim, dxy):
    """The primitive moved by (dx, dy) mm."""
    from .shapes import Capsule, Cylinder, Prism

    d3 = np.array([dxy[0], dxy[1], 0.0])
    if isinstance(prim, Box):
        return Box(prim.center_mm + d3, prim.size_mm, prim.yaw_deg)
    if isinstance(prim, Capsule):
        return Capsule(prim.p0_mm + d3, prim.p1_mm + d3, prim.radius_mm)
    if isinstance(prim, Cylinder):
        return Cylinder(prim.center_xy_mm + dxy, prim.radius_mm, prim.z0_mm, prim.z1_mm)
    return Prism(prim.polygon_xy_mm + dxy, prim.z0_mm, prim.z1_mm)


def empty_scene(
    rng: np.random.Generator, volume_min_mm=None, volume_max_mm=None, n_outside=None, n_views: int = 3
) -> CellScene:
    """An empty guarded volume: random floor and lamps, one or two things outside the volume
    throwing shadows into it, exposure changes and jitter."""
    lo, hi = _volume(volume_min_mm, volume_max_mm)
    k = int(rng.integers(1, 3)) if n_outside is None else int(n_outside)
    things, lamps = [], []
    for _ in range(k):
        thing, lamp = _outside_caster(rng, lo, hi)
        things.append(thing)
        lamps.append(lamp)
    if rng.random() < 0.5:
        lamps += list(random_lighting(rng, 1).lights)
    scene = CellScene(
        outside=tuple(things),
        floor=random_floor(rng, volume_min_mm=lo, volume_max_mm=hi),
        lighting=Lighting(tuple(lamps), float(rng.uniform(0.5, 1.5))),
    )
    return with_frame_effects(scene, rng, n_views)


def box_material(name: str, size_mm=(300.0, 300.0, 300.0), seed: int = 0) -> Material:
    """A named box look: "foam", "floor" (the floor's own grey), "dark", "white", "light_grey",
    "blue", "cardboard_plain" (flat brown), "cardboard" (textured), "cardboard+tape",
    "cardboard+label", "cardboard+tape+label" (the issue's failing case: a 50 mm tape strip
    across the top and a 110 x 75 mm label off-centre)."""
    flat_colours = {
        "foam": FOAM_BGR,
        "floor": FLOOR_GREY,
        "dark": DARK_BGR,
        "white": WHITE_BGR,
        "light_grey": LIGHT_GREY_BGR,
        "blue": BLUE_BGR,
        "cardboard_plain": CARDBOARD_BGR,
    }
    if name in flat_colours:
        return flat(flat_colours[name])
    if name not in ("cardboard", "cardboard+tape", "cardboard+label", "cardboard+tape+label"):
        raise ValueError(f"unknown box material {name!r}; one of {BOX_MATERIAL_NAMES}")
    sx, sy = float(size_mm[0]), float(size_mm[1])
    tape = Tape(50.0) if "tape" in name else None
    labels = ()
    if "label" in name:
        w, h = min(110.0, 0.6 * sx), min(75.0, 0.45 * sy)
        labels = (Label((0.2 * (sx - w), -0.25 * (sy - h)), (w, h), 7.0, seed=seed),)
    return cardboard_box(seed, tape, labels)


BOX_MATERIAL_NAMES = (
    "foam",
    "floor",
    "dark",
    "white",
    "light_grey",
    "blue",
    "cardboard_plain",
    "cardboard",
    "cardboard+tape",
    "cardboard+label",
    "cardboard+tape+label",
)


def _random_box_material(rng: np.random.Generator, size_mm) -> tuple[Material, str]:
    r = rng.random()
    if r < 0.45:
        seed = int(rng.integers(0, 1000))
        tape = (
            Tape(
                float(rng.uniform(40, 75)),
                offset_mm=float(rng.uniform(-0.1, 0.1) * size_mm[1]),
                down_sides_mm=float(rng.uniform(40, 120)),
            )
            if rng.random() < 0.85
            else None
        )
        labels = ()
        if rng.random() < 0.6:
            w, h = float(rng.uniform(60, 0.5 * size_mm[0] + 30)), float(rng.uniform(40, 0.4 * size_mm[1] + 25))
            cx = float(rng.uniform(-0.5, 0.5) * max(size_mm[0] - w, 0.0))
            cy = float(rng.uniform(-0.5, 0.5) * max(size_mm[1] - h, 0.0))
            labels = (Label((cx, cy), (w, h), float(rng.uniform(-15, 15)), seed=seed),)
        name = "cardboard" + ("+tape" if tape else "") + ("+label" if labels else "")
        return cardboard_box(seed, tape, labels), name
    colours = {
        "foam": FOAM_BGR,
        "floor": FLOOR_GREY,
        "dark": DARK_BGR,
        "white": WHITE_BGR,
        "blue": BLUE_BGR,
        "cardboard_plain": CARDBOARD_BGR,
        "light_grey": LIGHT_GREY_BGR,
    }
    name = str(rng.choice(list(colours)))
    return flat(colours[name]), name


def _non_box(rng: np.random.Generator, lo, hi, kind: str) -> Obstacle:
    x = float(rng.uniform(lo[0] + 150, hi[0] - 150))
    y = float(rng.uniform(lo[1] + 150, hi[1] - 150))
    yaw = float(rng.uniform(-180, 180))
    colour_choices = (FLOOR_GREY, DARK_BGR, WHITE_BGR, BLUE_BGR, CARDBOARD_BGR, FOAM_BGR)
    mat = flat(colour_choices[int(rng.integers(len(colour_choices)))])
    if kind == "cylinder":
        return cylinder_obstacle(x, y, float(rng.uniform(70, 400)), float(rng.uniform(200, 1500)), mat)
    if kind == "l_shape":
        return l_shape(
            x,
            y,
            yaw,
            float(rng.uniform(400, 800)),
            float(rng.uniform(300, 600)),
            float(rng.uniform(120, 250)),
            float(rng.uniform(200, 700)),
            mat,
        )
    if kind == "table":
        top = (float(rng.uniform(600, 1000)), float(rng.uniform(400, 700)))
        return table(
            x, y, yaw, top, float(rng.uniform(600, 900)), overhang_mm=float(rng.uniform(40, 150)), material=mat
        )
    if kind == "person":
        return person(
            x,
            y,
            yaw,
            float(rng.uniform(1550, 1950)),
            flat(CLOTHES_BGR[int(rng.integers(len(CLOTHES_BGR)))]),
            flat((120, 150, 200)),
            arms_out=float(rng.uniform(0, 0.8)),
        )
    # prism: a random convex polygon (a wedge, a hexagonal crate)
    k = int(rng.integers(3, 8))
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    rad = rng.uniform(120, 300)
    poly = np.column_stack([x + rad * np.cos(ang), y + rad * np.sin(ang)])
    return prism_obstacle(poly, float(rng.uniform(200, 900)), mat)


def _fits(ob: Obstacle, placed: list, lo, hi, gap_mm: float = 80.0) -> bool:
    a_lo, a_hi = ob.aabb()
    if np.any(a_lo[:2] < lo[:2]) or np.any(a_hi[:2] > hi[:2]):
        return False
    for other in placed:
        b_lo, b_hi = other.aabb()
        if np.all(a_lo[:2] - gap_mm < b_hi[:2]) and np.all(b_lo[:2] - gap_mm < a_hi[:2]):
            return False
    return True


NON_BOX_KINDS = ("cylinder", "l_shape", "table", "person", "prism")


def random_arm(rng: np.random.Generator, obstacles=(), clearance_mm: float = 150.0, tries: int = 50):
    """Link capsules of the Arc Mate 100iB at random joints (J1 +-70, J2 -30..45, J3 -40..40,
    J4-J6 anywhere in +-180 / +-120), at least ``clearance_mm`` from every obstacle (checked on a
    30 mm grid of points inside them); None if no such pose was found in ``tries``."""
    from ..robot.kinematics import link_segments
    from .shapes import Capsule, aabb, contains

    inside = []
    for ob in obstacles:
        for prim in ob.parts:
            lo, hi = aabb(prim)
            axes = [np.arange(lo[a], hi[a] + 30.0, 30.0) for a in range(3)]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            inside.append(grid[contains(prim, grid)])
            inside.append(np.asarray(aabb(prim)).reshape(2, 3))
    pts = np.vstack(inside) if inside else np.zeros((0, 3))
    for _ in range(tries):
        joints = [
            rng.uniform(-70, 70),
            rng.uniform(-30, 45),
            rng.uniform(-40, 40),
            rng.uniform(-180, 180),
            rng.uniform(-120, 120),
            rng.uniform(-180, 180),
        ]
        caps = [Capsule(p0, p1, r) for p0, p1, r in link_segments(joints)]
        if len(pts) == 0 or not any(contains(c, pts, clearance_mm).any() for c in caps):
            return tuple(caps)
    return None


def mixed_scene(
    rng: np.random.Generator,
    non_box_probability: float = 0.35,
    n_obstacles=None,
    volume_min_mm=None,
    volume_max_mm=None,
    outside_probability: float = 0.3,
    n_views: int = 3,
    arm_probability: float = 0.0,
) -> CellScene:
    """One to three obstacles with every effect (see the module docstring).

    The first box (if any) is ``scene.obstacle`` with ``scene.obstacle_material`` (so the
    corner ground truth of :func:`~assys.sim.ground_truth.ground_truth` applies); the other
    obstacles are in ``scene.obstacles``. With probability ``non_box_probability`` the scene
    holds a non-box obstacle (cylinder, L-shape, table, person or prism). With probability
    ``arm_probability`` the arm stands at a random pose clear of the obstacles (drawn after
    everything else, so ``arm_probability=0`` leaves the scenes as they were)."""
    lo, hi = _volume(volume_min_mm, volume_max_mm)
    n = int(rng.integers(1, 4)) if n_obstacles is None else int(n_obstacles)
    want_non_box = rng.random() < non_box_probability
    placed: list[Obstacle] = []
    first_box = None
    for i in range(n):
        for _attempt in range(40):
            if want_non_box and i == 0:
                ob = _non_box(rng, lo, hi, str(rng.choice(NON_BOX_KINDS)))
            else:
                size = np.array([rng.uniform(150, 500), rng.uniform(150, 500), rng.uniform(150, 500)])
                x = float(rng.uniform(lo[0] + 150, hi[0] - 150))
                y = float(rng.uniform(lo[1] + 150, hi[1] - 150))
                mat, name = _random_box_material(rng, size)
                ob = Obstacle((Box.on_floor(x, y, size, float(rng.uniform(-180, 180))),), (mat,), "box")
            if _fits(ob, placed, lo, hi):
                placed.append(ob)
                break
    boxes = [ob for ob in placed if ob.kind == "box"]
    if boxes:
        first_box = boxes[0]
        placed = [ob for ob in placed if ob is not first_box]
    outside, extra_lamps = (), ()
    if rng.random() < outside_probability:
        thing, lamp = _outside_caster(rng, lo, hi)
        outside, extra_lamps = (thing,), (lamp,)
    lighting = random_lighting(rng)
    lighting = Lighting(lighting.lights + extra_lamps, lighting.ambient)
    scene = CellScene(
        obstacle=first_box.parts[0] if first_box else None,
        obstacle_material=first_box.materials[0] if first_box else None,
        obstacles=tuple(placed),
        outside=outside,
        floor=random_floor(rng, volume_min_mm=lo, volume_max_mm=hi),
        lighting=lighting,
    )
    scene = with_frame_effects(scene, rng, n_views)
    if arm_probability > 0 and rng.random() < arm_probability:
        arm = random_arm(rng, ([first_box] if first_box else []) + placed)
        if arm is not None:
            scene = replace(scene, arm=arm)
    return scene


def _suite(make, seed: int, n: int, start: int = 0, **kwargs) -> Iterator[CellScene]:
    for i in range(start, start + n):
        yield make(np.random.default_rng([seed, i]), **kwargs)


def detection_suite(seed: int, n: int, start: int = 0, **kwargs) -> Iterator[CellScene]:
    """Scenes ``start .. start + n - 1`` of the detection-capability suite (see :func:`detection_scene`)."""
    return _suite(detection_scene, seed, n, start, **kwargs)


def empty_suite(seed: int, n: int, start: int = 0, **kwargs) -> Iterator[CellScene]:
    """Scenes of the empty-cell suite (see :func:`empty_scene`)."""
    return _suite(empty_scene, seed, n, start, **kwargs)


def mixed_suite(seed: int, n: int, start: int = 0, **kwargs) -> Iterator[CellScene]:
    """Scenes of the mixed suite (see :func:`mixed_scene`)."""
    return _suite(mixed_scene, seed, n, start, **kwargs)
