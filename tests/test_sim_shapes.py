"""Simulator shapes and ground truth (issue 12 part 5): exact inside tests, ray casts that agree
with them, occupancy truth that has the solids' volume, obstacles' footprints, and pictures
whose changed pixels are exactly the ones the truth says see an obstacle."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from assys import Box
from assys.sim import CellScene, Renderer, RenderOptions, occupancy_truth, true_obstacles
from assys.sim.materials import DARK_BGR, FLOOR_GREY, WHITE_BGR, Label, Material, cardboard_box, flat
from assys.sim.shapes import (
    Capsule,
    Cylinder,
    Obstacle,
    Prism,
    aabb,
    contains,
    cylinder_obstacle,
    intersect,
    l_shape,
    person,
    table,
    volume_mm3,
)

CLEAN = RenderOptions(noise_sigma=0.0)


def _prims():
    return [
        Box(np.array([900.0, 100.0, 250.0]), [300, 200, 500], 33.0),
        Cylinder(np.array([800.0, -200.0]), 100.0, 0.0, 900.0),
        Prism(np.array([[600, 0], [800, -50], [850, 150], [650, 200]], float), 0.0, 450.0),
        Capsule([1000, 300, 200], [1100, 200, 900], 70.0),
        Capsule([1000, 300, 500], [1000, 300, 500], 110.0),  # a sphere
    ]


@pytest.mark.parametrize("k", range(5))
def test_inside_test_matches_the_volume_by_monte_carlo(k):
    prim = _prims()[k]
    rng = np.random.default_rng(k)
    lo, hi = aabb(prim)
    pts = rng.uniform(lo, hi, (200_000, 3))
    frac = contains(prim, pts).mean()
    estimate = frac * np.prod(hi - lo)
    sigma = np.sqrt(frac * (1 - frac) / len(pts)) * np.prod(hi - lo)
    assert abs(estimate - volume_mm3(prim)) < 4 * sigma + 1e-9
    assert 0.05 < frac < 0.95  # the bounds are tight enough for the test to mean something


@pytest.mark.parametrize("k", range(5))
def test_ray_hits_lie_on_the_surface_of_the_inside_test(k):
    """Just before a reported hit the ray is outside, just after it inside; misses never enter."""
    prim = _prims()[k]
    rng = np.random.default_rng(10 + k)
    lo, hi = aabb(prim)
    origin = np.array([900.0, 0.0, 2800.0])
    targets = rng.uniform(lo - 50, hi + 50, (4000, 3))
    dirs = targets - origin
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    t, _face = intersect(prim, origin, dirs)
    hit = np.isfinite(t)
    assert 0.1 < hit.mean() < 0.95
    before = origin + (t[hit] - 0.05)[:, None] * dirs[hit]
    after = origin + (t[hit] + 0.05)[:, None] * dirs[hit]
    assert not contains(prim, before).any()
    assert contains(prim, after).mean() > 0.995  # grazing rays may leave again within 0.05 mm
    # a miss: no point along the ray (sampled every 2 mm through the bounds) is inside
    miss_dirs = dirs[~hit][:200]
    s = np.arange(0.0, 3500.0, 2.0)
    pts = origin + s[None, :, None] * miss_dirs[:, None, :]
    assert not contains(prim, pts.reshape(-1, 3)).any()


def test_occupancy_truth_has_the_solid_volumes():
    scene = CellScene(obstacles=(cylinder_obstacle(900, 0, 200, 600), l_shape(700, 300, 30.0)))
    voxel = 10.0
    origin = np.array([300.0, -800.0, 0.0])
    grid = occupancy_truth(scene, origin, (120, 160, 100), voxel)
    cyl = np.pi * 100**2 * 600
    # L-shape: two 600x200 / 200x400 bars overlapping in a 200x200 square, 400 tall
    ell = (600 * 200 + 200 * 400 - 200 * 200) * 400
    assert grid.sum() * voxel**3 == pytest.approx(cyl + ell, rel=0.02)
    # the voxel convention: centre = origin + (i + .5) * voxel
    i, j, k = ((np.array([900.0, 0.0, 300.0]) - origin) / voxel - 0.5).round().astype(int)
    assert grid[i, j, k] and not grid[i, j, 70]
    empty = occupancy_truth(CellScene(), origin, (10, 10, 10), voxel)
    assert not empty.any()
    with pytest.raises(ValueError):
        occupancy_truth(scene, origin, (10, 10, 10), 0.0)


def test_true_obstacles_footprint_and_height():
    tab = table(900, 0, 25.0, top_mm=(1000, 600), height_mm=750, overhang_mm=100)
    p = person(1200, -300, 0.0, height_mm=1800)
    scene = CellScene(obstacle=Box.on_floor(600, 400, (200, 300, 350), 10.0), obstacles=(tab, p))
    truths = true_obstacles(scene)
    assert [t.kind for t in truths] == ["box", "table", "person"]
    box_t, tab_t, per_t = truths
    assert box_t.height_mm == pytest.approx(350)
    assert cv2.contourArea(box_t.footprint_xy.astype(np.float32)) == pytest.approx(200 * 300, rel=1e-4)
    assert tab_t.height_mm == pytest.approx(750)
    # the overhanging top is the footprint: 1000 x 600
    assert cv2.contourArea(tab_t.footprint_xy.astype(np.float32)) == pytest.approx(600_000, rel=1e-4)
    assert 1700 < per_t.height_mm < 1800
    # every surface sample of every part lies inside the footprint hull and below the height
    for t in truths:
        for prim in t.parts:
            lo, hi = aabb(prim)
            pts = np.random.default_rng(0).uniform(lo, hi, (5000, 3))
            pts = pts[contains(prim, pts)]
            hull = t.footprint_xy.astype(np.float32)
            d = np.array([cv2.pointPolygonTest(hull, (float(x), float(y)), True) for x, y in pts[:300, :2]])
            assert d.min() > -0.05
            assert pts[:, 2].max() <= t.z_max_mm + 1e-9


def test_obstacle_validation():
    with pytest.raises(ValueError):
        Obstacle(())
    with pytest.raises(ValueError):
        Prism(np.array([[0, 0], [100, 0], [50, 20], [100, 100], [0, 100]], float), 0, 10)  # not convex
    with pytest.raises(ValueError):
        Cylinder(np.array([0.0, 0.0]), -5.0, 0.0, 10.0)
    with pytest.raises(ValueError):
        Material(texture="marble")


def _mixed_scene():
    return CellScene(
        obstacle=Box.on_floor(950, 120, (300, 260, 400), 20.0),
        obstacle_material=cardboard_box(labels=(Label((50, 40), (90, 60), 10.0),)),
        obstacles=(
            cylinder_obstacle(650, -350, 200, 900, flat(FLOOR_GREY)),
            l_shape(700, 300, 60.0, material=flat(DARK_BGR)),
            cylinder_obstacle(1250, -250, 70, 1500, flat(WHITE_BGR)),
        ),
    )


def test_ray_cast_pictures_are_deterministic(rig):
    scene = _mixed_scene()
    a = Renderer(rig.cameras, RenderOptions(jpeg_quality=80), seed=3).render_all(scene)
    b = Renderer(rig.cameras, RenderOptions(jpeg_quality=80), seed=3).render_all(scene)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_changed_pixels_are_the_truth_mask(rig):
    """Pixels the truth says see a solid differ from the empty cell; floor pixels do not
    (away from the 1-px anti-aliased rim). A floor-grey cylinder still differs (its shading)."""
    scene = _mixed_scene()
    r = Renderer(rig.cameras, CLEAN, seed=1)
    for i in range(3):
        img = r.render(scene, i).astype(np.int16)
        empty = r.render(scene.background(), i).astype(np.int16)
        truth = r.view_truth(scene, i)
        diff = np.abs(img - empty).max(axis=2)
        solid = truth.solid
        inner = cv2.erode(solid.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        outer = ~cv2.dilate(solid.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        assert solid.sum() > 3000
        assert (diff[outer] == 0).all()
        # nearly all solid pixels change; a floor-grey face lit like the floor may match it in spots
        assert (diff[inner] > 0).mean() > 0.98
        # each obstacle is seen where the truth says
        for obj in np.unique(truth.object_index[truth.solid]):
            m = truth.object_index == obj
            assert (diff[m & inner] > 3).mean() > 0.7


def test_legacy_box_through_the_ray_caster_matches_the_polygon_renderer(rig):
    """The same foam box drawn by both paths: equal away from edges, the same silhouette."""
    box = Box.on_floor(950, 120, (300, 300, 400), 20.0)
    legacy = CellScene(obstacle=box)
    ray_cast = CellScene(obstacle=box, obstacle_material=flat((95, 190, 235)))
    r = Renderer(rig.cameras, CLEAN, seed=1)
    for i in range(3):
        a = r.render(legacy, i).astype(np.int16)
        b = r.render(ray_cast, i).astype(np.int16)
        d = np.abs(a - b).max(axis=2)
        assert np.mean(d > 2) < 0.002  # only anti-aliased rim pixels differ
        assert np.abs(a.astype(float).sum() - b.astype(float).sum()) / a.sum() < 1e-3


def test_new_solids_hide_corners_in_the_corner_truth(rig):
    """A person standing between a camera and a box corner hides it there (GroundTruth.visible),
    and the picture agrees: that corner's pixel shows the person."""
    from assys.sim import ground_truth

    box = Box.on_floor(900, 0, (300, 300, 300), 0.0)
    cam = rig["cam2"]
    corner = box.top_corners()[1]
    p = corner + 0.45 * (cam.center_world - corner)  # a point on the ray, above the box
    blocker = cylinder_obstacle(p[0], p[1], 80, p[2] + 200, flat(DARK_BGR))
    scene = CellScene(obstacle=box, obstacles=(blocker,))
    gt = ground_truth(scene, rig.cameras)
    assert not gt.top_visible[1, 1]
    assert gt.top_visible[0, 1] or gt.top_visible[2, 1]
    truth = Renderer(rig.cameras, CLEAN, seed=1).view_truth(scene, 1)
    u, v = np.round(gt.top_pixels[1, 1]).astype(int)
    assert truth.object_index[v, u] == 1  # the cylinder (object 0 is the box)
