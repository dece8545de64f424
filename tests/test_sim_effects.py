"""Simulator effects (issue 12 part 5): cast shadows that darken the floor without changing its
texture or chroma, soft shadows wider than hard ones, exposure fields, sub-pixel jitter, the
floor's own grey, painted lines at their world position, and the acceptance-suite generators."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from assys import Box
from assys.sim import WORKSPACE_MAX_MM, WORKSPACE_MIN_MM, CellScene, Renderer, RenderOptions, occupancy_truth
from assys.sim.floors import Floor, PaintedLine
from assys.sim.lighting import Exposure, Light, Lighting, random_exposure
from assys.sim.materials import FLOOR_GREY, flat
from assys.sim.scenarios_perception import (
    TEST_PIECE_COLOURS,
    detection_suite,
    empty_suite,
    mixed_suite,
    with_frame_effects,
)
from assys.sim.shapes import cylinder_obstacle, person, table

CLEAN = RenderOptions(noise_sigma=0.0)


@pytest.fixture(scope="module")
def clean(rig):
    return Renderer(rig.cameras, CLEAN, seed=1)


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


@pytest.mark.parametrize("kind", ["tiles", "stone"])
def test_cast_shadow_darkens_the_floor_keeping_texture_and_chroma(clean, kind):
    lamp = Lighting((Light((1900.0, -1100.0, 2800.0)),), ambient=0.8)
    scene = CellScene(
        obstacles=(table(800, 250, 20.0, material=flat((150, 160, 170))),), lighting=lamp, floor=Floor(kind)
    )
    for i in range(3):
        img = clean.render(scene, i).astype(np.float64)
        empty = clean.render(scene.background(), i).astype(np.float64)
        truth = clean.view_truth(scene, i)
        core = cv2.erode(truth.shadow.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        core &= truth.shadow_factor < 0.7  # the umbra
        assert core.sum() > 2000
        g_img, g_empty = img.mean(axis=2)[core], empty.mean(axis=2)[core]
        # darker by the smooth factor the truth gives, texture intact
        ratio = g_img / g_empty
        assert np.median(ratio) == pytest.approx(np.median(truth.shadow_factor[core]), abs=0.02)
        assert ratio.max() < 0.8
        assert _ncc(g_img, g_empty) > 0.97
        # same chroma: each channel scaled by the same factor
        for c in range(3):
            ch = img[..., c][core] / np.maximum(empty[..., c][core], 1)
            assert np.median(ch) == pytest.approx(np.median(ratio), abs=0.02)
        # and nothing changes away from the table and its shadow
        changed = truth.solid | truth.shadow
        far = ~cv2.dilate(changed.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        assert np.abs(img - empty).max(axis=2)[far].max() <= 1


def test_area_light_shadow_is_soft_point_light_shadow_is_hard(clean):
    ob = (cylinder_obstacle(900, 0, 200, 1000, flat((90, 90, 90))),)
    hard = CellScene(obstacles=ob, lighting=Lighting((Light((1300.0, -600.0, 3000.0)),), 1.0))
    soft = CellScene(obstacles=ob, lighting=Lighting((Light((1300.0, -600.0, 3000.0), 1.0, (900.0, 900.0)),), 1.0))
    f_hard = clean.view_truth(hard, 0).shadow_factor
    f_soft = clean.view_truth(soft, 0).shadow_factor
    umbra = f_hard.min()
    partial = lambda f: ((f > umbra + 0.05) & (f < 0.97)).sum()
    assert partial(f_soft) > 5 * max(partial(f_hard), 1)
    assert umbra < 0.6


def test_shadows_of_things_outside_the_cell_fall_inside_without_occupying_it(clean):
    outside = person(2000, 150, 180.0, 1800.0, flat((60, 50, 45)))
    scene = CellScene(outside=(outside,), lighting=Lighting((Light((3300.0, 200.0, 3000.0)),), 1.0))
    truth = clean.view_truth(scene, 0)
    g = clean._geometry(0)
    inside = (
        (g.hits[..., 0] > WORKSPACE_MIN_MM[0])
        & (g.hits[..., 0] < WORKSPACE_MAX_MM[0])
        & (g.hits[..., 1] > WORKSPACE_MIN_MM[1])
        & (g.hits[..., 1] < WORKSPACE_MAX_MM[1])
    )
    assert (truth.shadow & inside).sum() > 3000
    assert not truth.obstacle.any()
    grid = occupancy_truth(scene, WORKSPACE_MIN_MM, (60, 80, 60), 20.0)
    assert not grid.any()


def test_solid_in_the_shadow_of_another_is_darker(clean):
    """A tall pole between the lamp and a box throws its shadow across the box's top."""
    lamp = Lighting((Light((1900.0, 0.0, 2800.0)),), ambient=0.8)
    box = Box.on_floor(800, 0, (300, 300, 300), 0.0)
    shaded = CellScene(
        obstacle=box,
        obstacle_material=flat((200, 200, 200)),
        lighting=lamp,
        obstacles=(cylinder_obstacle(1200, 0, 70, 1500, flat((90, 90, 90))),),
    )
    free = replace(shaded, obstacles=())
    for i in range(3):
        both = (clean.view_truth(shaded, i).object_index == 0) & (clean.view_truth(free, i).object_index == 0)
        a = clean.render(shaded, i).astype(float).mean(axis=2)
        b = clean.render(free, i).astype(float).mean(axis=2)
        centre = np.round(clean.cameras[i].project([[800.0, 0.0, 300.0]])[0]).astype(int)
        assert both[centre[1], centre[0]]
        assert a[centre[1], centre[0]] < 0.7 * b[centre[1], centre[0]]
        # the shadow is a stripe: the corner far off the lamp-pole line stays lit
        corner = np.round(clean.cameras[i].project([[680.0, 130.0, 300.0]])[0]).astype(int)
        assert a[corner[1], corner[0]] == pytest.approx(b[corner[1], corner[0]], abs=2)


def test_floor_grey_is_the_floors_mean_colour(clean):
    lamp = Lighting((Light((900.0, 0.0, 3000.0)),), 1.0)  # straight above: E = E_ref on a level face
    for kind in ("tiles", "stone", "light"):
        floor = Floor(kind)
        scene = CellScene(
            obstacle=Box.on_floor(900, 0, (300, 300, 3.0), 0.0),
            obstacle_material=flat(FLOOR_GREY),
            floor=floor,
            lighting=lamp,
        )
        img = clean.render(scene, 0).astype(float)
        centre = np.round(clean.cameras[0].project([[900.0, 0.0, 3.0]])[0]).astype(int)
        patch = img[centre[1] - 3 : centre[1] + 4, centre[0] - 3 : centre[0] + 4].reshape(-1, 3)
        np.testing.assert_allclose(patch.mean(axis=0), clean.floor_mean_bgr(floor), atol=1.0)


def test_painted_lines_are_where_the_world_says(clean):
    line = PaintedLine((0.0, -300.0), (2000.0, -300.0), 100.0, "yellow")
    scene = CellScene(floor=Floor("stone", (line,)))
    for i in range(3):
        img = clean.render(scene, i).astype(float)
        for x in (600.0, 900.0, 1200.0):
            on = np.round(clean.cameras[i].project([[x, -300.0, 0.0]])[0]).astype(int)
            off = np.round(clean.cameras[i].project([[x, -150.0, 0.0]])[0]).astype(int)
            b, g, r = img[on[1], on[0]]
            assert r > 150 and g > 120 and b < 80  # yellow paint
            b, g, r = img[off[1], off[0]]
            assert abs(r - b) < 40  # grey stone, 100 mm beside the line's edge


def test_exposure_field_is_smooth_and_applied_as_given(clean):
    rng = np.random.default_rng(4)
    for _ in range(20):
        e = random_exposure(rng)
        g = e.gain_map(640, 480)
        rel = g / g.mean(axis=(0, 1))
        assert 0.75 <= e.gain <= 1.3
        assert np.abs(rel - 1).max() < 0.25
        # smooth: the gain changes by < 0.2 % from one pixel to the next
        assert np.abs(np.diff(g, axis=1) / g[:, 1:]).max() < 2e-3
        assert np.abs(np.diff(g, axis=0) / g[1:]).max() < 2e-3
    field = Exposure(1.1, (0.9, 1.0, 1.1), ((0.1, 0, 0, 0.05, 0), (0.0, 0.1, 0, 0, -0.04), (0, 0, 0.1, 0, 0)))
    # the documented formula, by hand: gain * wb_c * (1 + a . (x, y, x^2, xy, y^2)), x, y in [-1, 1]
    g = field.gain_map(640, 480)
    for u, v in ((0, 0), (639, 479), (320, 100), (17, 400)):
        x, y = (u - 319.5) / 319.5, (v - 239.5) / 239.5
        phi = np.array([x, y, x * x, x * y, y * y])
        for c in range(3):
            want = 1.1 * field.wb_bgr[c] * (1 + np.dot(field.field_bgr[c], phi))
            assert g[v, u, c] == pytest.approx(want, rel=1e-5)
    scene = CellScene(floor=Floor("light"))
    base = clean.render(scene, 0).astype(float)
    exposed = clean.render(replace(scene, exposure=field), 0).astype(float)
    gain = field.gain_map(640, 480)
    ok = (base > 20) & (base * gain < 250)  # not saturated
    expected = gain[ok] * base[ok]
    # both frames are rounded to whole grey levels from the same float image
    assert np.abs(exposed[ok] - expected).max() <= 0.5 + 0.5 * 1.35
    with pytest.raises(ValueError):
        Exposure(0.0)


def test_jitter_shifts_the_image_by_the_given_subpixel_amount(clean):
    scene = CellScene(
        obstacle=Box.on_floor(900, 0, (300, 300, 400), 10.0),
        obstacle_material=flat((200, 200, 200)),
        floor=Floor("stone"),
    )
    still = cv2.cvtColor(clean.render(scene, 0), cv2.COLOR_BGR2GRAY).astype(np.float64)
    win = cv2.createHanningWindow(still.shape[::-1], cv2.CV_64F)
    for du, dv in ((0.5, 0.0), (0.0, -0.5), (0.3, 0.35), (-0.25, 0.1)):
        shaken = cv2.cvtColor(clean.render(replace(scene, jitter_px=(du, dv)), 0), cv2.COLOR_BGR2GRAY).astype(
            np.float64
        )
        (sx, sy), _ = cv2.phaseCorrelate(shaken, still, win)
        # the camera moved by (du, dv): the picture content moves by -(du, dv)
        assert np.hypot(sx - du, sy - dv) < 0.12, (sx, sy, du, dv)
    # the truth is the calibrated camera's: unchanged by jitter
    t0 = clean.view_truth(scene, 0)
    t1 = clean.view_truth(replace(scene, jitter_px=(0.4, 0.2)), 0)
    assert np.array_equal(t0.category, t1.category)
    with pytest.raises(ValueError):
        clean.render(replace(scene, jitter_px=(0.6, 0.0)), 0)


def test_suites_are_seeded_and_as_specified():
    a = list(detection_suite(5, 40))
    b = list(detection_suite(5, 5, start=35))
    for x, y in zip(a[35:], b):
        np.testing.assert_array_equal(x.obstacles[0].parts[0].center_xy_mm, y.obstacles[0].parts[0].center_xy_mm)
        np.testing.assert_array_equal(x.jitter_px, y.jitter_px)
    colours = set()
    for s in a:
        (piece,) = s.obstacles
        cyl = piece.parts[0]
        assert 2 * cyl.radius_mm in (70.0, 200.0)
        assert 300.0 <= cyl.z1_mm <= 1800.0 and cyl.z0_mm == 0.0
        lo, hi = piece.aabb()
        assert np.all(lo[:2] >= WORKSPACE_MIN_MM[:2]) and np.all(hi[:2] <= WORKSPACE_MAX_MM[:2])
        colours.add(
            piece.materials[0].color_bgr
            if piece.materials[0].color_bgr == FLOOR_GREY
            else tuple(piece.materials[0].color_bgr)
        )
        assert s.lighting is not None and s.exposure is not None
        assert np.all(np.hypot(*np.asarray(s.jitter_px).T) <= 0.5)
    assert colours == {c if c == FLOOR_GREY else tuple(c) for c in TEST_PIECE_COLOURS.values()}
    for s in empty_suite(5, 30):
        assert s.obstacle is None and not s.obstacles and s.outside
        for ob in s.outside:
            lo, hi = ob.aabb()
            assert np.any(hi[:2] < WORKSPACE_MIN_MM[:2]) or np.any(lo[:2] > WORKSPACE_MAX_MM[:2])
    mixed = list(mixed_suite(5, 80))
    kinds = [[ob.kind for ob in s.obstacles] + (["box"] if s.obstacle is not None else []) for s in mixed]
    non_box = sum(any(k != "box" for k in ks) for ks in kinds)
    assert non_box >= 0.2 * len(mixed)
    taped = sum(s.obstacle_material is not None and s.obstacle_material.tape is not None for s in mixed)
    labelled = sum(s.obstacle_material is not None and bool(s.obstacle_material.labels) for s in mixed)
    assert taped >= 10 and labelled >= 5
    assert all(s.lighting is not None and s.lighting.lights for s in mixed)


def test_frame_effects_change_only_exposure_and_jitter():
    s = next(mixed_suite(9, 1))
    t = with_frame_effects(s, np.random.default_rng(1))
    assert t.obstacle is s.obstacle and t.lighting is s.lighting and t.floor is s.floor
    assert t.exposure != s.exposure
    assert not np.array_equal(t.jitter_px, s.jitter_px)


def test_named_box_materials_render_as_named(clean):
    from assys.sim.scenarios_perception import BOX_MATERIAL_NAMES, box_material

    box = Box.on_floor(900, 0, (320, 280, 300), 12.0)
    centre = np.round(clean.cameras[0].project([[900.0, 0.0, 300.0]])[0]).astype(int)
    looks = {}
    for name in BOX_MATERIAL_NAMES:
        img = clean.render(CellScene(obstacle=box, obstacle_material=box_material(name, box.size_mm)), 0)
        looks[name] = img[centre[1] - 20 : centre[1] + 21, centre[0] - 20 : centre[0] + 21].astype(float)
    assert looks["dark"].mean() < 30 and looks["white"].mean() > 200
    b, g, r = looks["blue"].reshape(-1, 3).mean(axis=0)
    assert b > r + 60
    # the tape strip runs through the top's centre: the centre patch differs from plain cardboard
    strip = np.abs(looks["cardboard+tape"] - looks["cardboard"]).max(axis=2) > 8
    assert 0.1 < strip.mean() < 0.6  # a 50 mm strip across a ~180 mm patch
    # the label sits off-centre: somewhere on the top there are near-white and near-black marks
    top = clean.view_truth(CellScene(obstacle=box), 0).object_index == 0
    img = clean.render(CellScene(obstacle=box, obstacle_material=box_material("cardboard+tape+label", box.size_mm)), 0)
    grey = img.astype(float).mean(axis=2)[top]
    assert (grey > 200).sum() > 30 and (grey < 70).sum() > 5
    with pytest.raises(ValueError):
        box_material("marble")


@pytest.mark.parametrize("index", range(4))
def test_suite_pictures_change_exactly_where_the_truth_says(clean, index):
    """Mixed-suite scenes with every effect: against the same frame of the empty cell (same
    exposure and jitter), the obstacles' pixels change and nothing changes away from the
    obstacles and their shadows."""
    scene = list(mixed_suite(21, 1, start=index))[0]
    empty = scene.background()
    for v in range(3):
        img = clean.render(scene, v).astype(np.int16)
        bg = clean.render(empty, v).astype(np.int16)
        truth = clean.view_truth(scene, v)
        diff = np.abs(img - bg).max(axis=2)
        # any darkening at all (truth.shadow stops at 2 %, a soft penumbra fades out beyond it)
        changed = (truth.obstacle | (truth.shadow_factor < 0.999) | (truth.category == 5)).astype(np.uint8)
        far = ~cv2.dilate(changed, np.ones((7, 7), np.uint8)).astype(bool)
        # a darkening of < 0.1 % can still flip a pixel's rounding by one level, nothing more
        assert diff[far].max() <= 1 and (diff[far] > 0).mean() < 1e-3
        inner = cv2.erode(truth.obstacle.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        if inner.sum() > 100:
            assert (diff[inner] > 0).mean() > 0.95


def test_mixed_scenes_with_the_arm_keep_it_clear_of_the_obstacles(clean):
    from assys.sim.shapes import contains

    with_arm = [s for s in mixed_suite(8, 12, arm_probability=1.0)]
    without = list(mixed_suite(8, 12))
    # the arm is drawn last: the same scenes otherwise
    for a, b in zip(with_arm, without):
        np.testing.assert_array_equal(a.jitter_px, b.jitter_px)
    armed = [s for s in with_arm if s.arm]
    assert len(armed) >= 8
    for s in armed:
        grid = occupancy_truth(s, WORKSPACE_MIN_MM - [300, 300, 0], (90, 110, 100), 20.0)
        centres = (np.argwhere(grid) + 0.5) * 20.0 + (WORKSPACE_MIN_MM - [300, 300, 0])
        for cap in s.arm:
            assert not contains(cap, centres, 100.0).any()
    truth = clean.view_truth(armed[0], 0)
    assert truth.arm.sum() > 500  # the arm is in view and labelled


def test_gallery_writes_one_panel_per_effect(tmp_path):
    from assys.sim.gallery import gallery_scenes, main

    out = tmp_path / "g.png"
    assert main([str(out), "--scale", "0.25"]) == 0
    img = cv2.imread(str(out))
    panels = len(gallery_scenes()) + 3  # + jitter difference + two truth overlays
    rows = -(-panels // 4)
    assert img.shape == (rows * 120, 4 * 160, 3)
    assert main([str(out), "--view", "5"]) == 2


def test_frames_of_one_cell_reuse_solid_shadows_without_visible_change(rig):
    """A renderer that drew other frames of the cell first (shadow visibility on solids kept)
    gives the picture a fresh renderer gives, but for a pixel band along shadow edges on solids."""
    lamp = Lighting((Light((1900.0, 0.0, 2800.0)),), ambient=0.8)
    cell = CellScene(
        obstacle=Box.on_floor(800, 0, (300, 300, 300), 0.0),
        obstacle_material=flat((200, 200, 200)),
        obstacles=(cylinder_obstacle(1200, 0, 70, 1500, flat((90, 90, 90))),),
        lighting=lamp,
    )
    rng = np.random.default_rng(3)
    first, second = with_frame_effects(cell, rng), with_frame_effects(cell, rng)
    warm = Renderer(rig.cameras, CLEAN, seed=1)
    warm.render_all(first)
    fresh = Renderer(rig.cameras, CLEAN, seed=1)
    for v in range(3):
        a = warm.render(second, v).astype(int)
        b = fresh.render(second, v).astype(int)
        d = np.abs(a - b).max(axis=2)
        assert (d > 2).mean() < 0.002
