"""assys.Occupancy on the default simulated rig with label images ray cast from known solids.

Independent truth: masks come from the simulator's exact ray casts (assys.sim.shapes.intersect)
through each pixel's undistorted ray, the occupied truth from assys.sim.ground_truth.occupancy_truth,
and the free-space rule is re-evaluated with OpenCV's exact distance transform in numpy.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import assys
from assys.box import Box
from assys.occupancy import BLIND, FREE, OCCUPIED, ROBOT
from assys.sim import default_rig
from assys.sim.ground_truth import occupancy_truth
from assys.sim.scene import CellScene
from assys.sim.shapes import Capsule, box_obstacle, cylinder_obstacle, intersect, l_shape, person, table

MIN_MM = (300.0, -800.0, 0.0)
MAX_MM = (1500.0, 800.0, 1900.0)
VOXEL_MM = 20.0


@pytest.fixture(scope="module")
def rig():
    return default_rig()


@pytest.fixture(scope="module")
def occ(rig):
    return assys.Occupancy(rig, MIN_MM, MAX_MM, voxel_mm=VOXEL_MM, margin_px=1.0)


@pytest.fixture(scope="module")
def rays(rig):
    """Per camera: (optical centre (3,), unit world directions (H*W, 3), NaN where undistortion fails)."""
    out = []
    for cam in rig:
        w, h = cam.image_size
        ys, xs = np.mgrid[0:h, 0:w]
        uv = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
        ideal = cam.undistort_points(uv)
        d_cam = np.column_stack([ideal, np.ones(len(ideal))]) @ np.linalg.inv(cam.K).T
        d_world = d_cam @ cam.R  # R^T d, row-wise
        d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
        out.append((cam.center_world, d_world))
    return out


def render_labels(rig, rays, obstacles, grow_px: int = 1):
    """FOREGROUND where the ray through a pixel centre meets a solid, grown by ``grow_px`` so that
    every pixel whose square meets a solid's image is FOREGROUND (the labels the rule assumes)."""
    labels = []
    for cam, (origin, dirs) in zip(rig, rays):
        w, h = cam.image_size
        hit = np.zeros(len(dirs), bool)
        valid = np.all(np.isfinite(dirs), axis=1)
        for ob in obstacles:
            for prim in ob.parts:
                t, _ = intersect(prim, origin, np.where(valid[:, None], dirs, [0.0, 0.0, 1.0]))
                hit |= valid & np.isfinite(t)
        lab = hit.reshape(h, w).astype(np.uint8)
        if grow_px:
            lab = cv2.dilate(lab, np.ones((2 * grow_px + 1, 2 * grow_px + 1), np.uint8))
        labels.append(lab)
    return labels


def numpy_grid(occ, labels, capsules=()):
    """The same rule in plain numpy with cv2's exact distance transform (no blocks, no tricks)."""
    free = np.zeros(occ.shape, bool)
    for c, lab in enumerate(labels):
        pix, thr = occ.pixel_table(c), occ.threshold_table(c)
        ok = ((lab & 1) == 0).astype(np.uint8)
        dist = cv2.distanceTransform(ok, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        d2 = np.rint(dist.astype(np.float64) ** 2).ravel()
        in_view = pix >= 0
        free |= in_view & (d2[np.where(in_view, pix, 0)] > thr)
    grid = np.where(free, FREE, OCCUPIED).astype(np.uint8)
    centers = occ.voxel_centers().reshape(occ.shape + (3,))
    for p0, p1, r in capsules:
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        d = p1 - p0
        t = np.clip(((centers - p0) @ d) / (d @ d), 0.0, 1.0)
        inside = np.linalg.norm(centers - p0 - t[..., None] * d, axis=-1) <= r
        grid[inside] = ROBOT
    grid[occ.coverage == 0] = BLIND
    return grid


SCENES = {
    "rotated box": [box_obstacle(Box.on_floor(900.0, 150.0, (300.0, 200.0, 400.0), 25.0))],
    "thin cylinder": [cylinder_obstacle(700.0, -300.0, 70.0, 1500.0)],
    "table": [table(1000.0, 100.0, 10.0, top_mm=(700.0, 500.0), height_mm=750.0)],
    "person": [person(850.0, -150.0, 30.0)],
    "L-shape + cylinder": [
        l_shape(800.0, 250.0, -20.0, long_mm=500.0, short_mm=350.0),
        cylinder_obstacle(1200.0, -450.0, 200.0, 600.0),
    ],
}


def test_grid_geometry(occ, rig):
    assert occ.shape == (60, 80, 95)
    assert occ.n_cameras == 3
    np.testing.assert_allclose(occ.origin_mm, MIN_MM)
    centers = occ.voxel_centers()
    assert centers.shape == (60 * 80 * 95, 3)
    np.testing.assert_allclose(centers[0], np.array(MIN_MM) + VOXEL_MM / 2)
    np.testing.assert_allclose(
        centers.reshape(occ.shape + (3,))[3, 5, 7], np.array(MIN_MM) + (np.array([3, 5, 7]) + 0.5) * VOXEL_MM
    )
    assert occ.coverage.dtype == np.uint8 and occ.coverage.shape == occ.shape
    assert occ.coverage.max() == 3
    with pytest.raises(ValueError):
        occ.coverage[0, 0, 0] = 1  # read-only


def test_tables_follow_the_camera_model(occ, rig):
    """Pixel = the rounded distorted projection of the voxel centre; the threshold covers the
    projected cube corners plus margin_px plus the rounding (checked on a sample, numpy side)."""
    rng = np.random.default_rng(3)
    idx = np.column_stack([rng.integers(0, n, 4000) for n in occ.shape])
    centers = np.asarray(MIN_MM) + (idx + 0.5) * VOXEL_MM
    offsets = np.array([[dx, dy, dz] for dx in (-1, 1) for dy in (-1, 1) for dz in (-1, 1)]) * VOXEL_MM / 2
    for c, cam in enumerate(rig):
        pix = occ.pixel_table(c)[tuple(idx.T)]
        thr = occ.threshold_table(c)[tuple(idx.T)]
        seen = pix >= 0
        assert seen.mean() > 0.5
        assert np.all((thr >= 0) == seen)
        u = cam.project(centers[seen])
        w = cam.image_size[0]
        p = np.floor(u + 0.5)
        np.testing.assert_array_equal(pix[seen], (p[:, 1] * w + p[:, 0]).astype(int))
        corners = np.stack([cam.project(centers[seen] + o) for o in offsets], axis=1)
        r = np.linalg.norm(corners - u[:, None, :], axis=2).max(axis=1)
        need = r + occ.margin_px + np.sqrt(0.5) + np.linalg.norm(u - p, axis=1)
        assert np.all(thr[seen] >= np.floor(need**2 - 1e-6))


def test_empty_cell_is_free_where_seen(occ, rig):
    labels = [np.zeros((h, w), np.uint8) for w, h in (c.image_size for c in rig)]
    res = occ.update(labels)
    assert res.grid.shape == occ.shape and res.grid.dtype == np.uint8
    np.testing.assert_array_equal(res.grid, np.where(occ.coverage > 0, FREE, BLIND))
    assert res.clusters == []
    # SHADOW proves the ray free just like BACKGROUND.
    shadow = [np.full_like(lab, 2) for lab in labels]
    np.testing.assert_array_equal(occ.update(shadow).grid, res.grid)


@pytest.mark.parametrize("name", list(SCENES))
def test_every_voxel_centre_inside_an_obstacle_is_occupied(occ, rig, rays, name):
    obstacles = SCENES[name]
    labels = render_labels(rig, rays, obstacles)
    res = occ.update(labels)
    truth = occupancy_truth(CellScene(obstacles=tuple(obstacles)), occ.origin_mm, occ.shape, occ.voxel_mm)
    assert truth.sum() > 20
    assert np.all(res.grid[truth] == OCCUPIED), (
        f"{name}: {int(np.sum(res.grid[truth] != OCCUPIED))} true voxels not occupied"
    )
    # Those voxels are seen (their centres project onto the silhouettes).
    assert np.all(res.evidence[truth] >= 1)
    # The rule itself, evaluated independently.
    np.testing.assert_array_equal(res.grid, numpy_grid(occ, labels))
    # Over-estimate stays bounded: the visual hull of three views, not the whole volume.
    occupied = np.count_nonzero(res.grid == OCCUPIED)
    assert occupied < 0.5 * np.count_nonzero(occ.coverage > 0)
    # Every true voxel belongs to a seen cluster whose box holds the voxel's cube.
    seen = [c for c in res.clusters if c.seen]
    assert seen
    centers = occ.origin_mm + (np.argwhere(truth) + 0.5) * occ.voxel_mm
    offsets = np.array([[dx, dy, dz] for dx in (-1, 1) for dy in (-1, 1) for dz in (-1, 1)]) * occ.voxel_mm / 2
    held = np.zeros(len(centers), bool)
    for cl in seen:
        held |= np.all([cl.box.contains(centers + o) for o in offsets], axis=0)
    assert held.all()


def test_free_space_beside_an_obstacle_is_free(occ, rig, rays):
    box = Box.on_floor(900.0, 0.0, (250.0, 250.0, 350.0))
    res = occ.update(render_labels(rig, rays, [box_obstacle(box)]))
    centers = occ.voxel_centers().reshape(occ.shape + (3,))
    horizontal = np.linalg.norm(
        np.maximum(np.abs(centers[..., :2] - box.center_mm[:2]) - box.size_mm[:2] / 2, 0.0), axis=-1
    )
    far = (horizontal > 450.0) & (occ.coverage > 0)
    assert far.sum() > 100_000
    assert np.all(res.grid[far] == FREE)


def test_cluster_boxes_contain_every_occupied_voxel_cube(occ, rig, rays):
    obstacles = SCENES["L-shape + cylinder"]
    res = occ.update(render_labels(rig, rays, obstacles))
    assert sum(c.voxel_count for c in res.clusters) == np.count_nonzero(res.grid == OCCUPIED)
    idx = np.argwhere(res.grid == OCCUPIED)
    centers = occ.origin_mm + (idx + 0.5) * occ.voxel_mm
    offsets = np.array([[dx, dy, dz] for dx in (-1, 1) for dy in (-1, 1) for dz in (-1, 1)]) * occ.voxel_mm / 2
    held = np.zeros(len(idx), bool)
    for cl in res.clusters:
        inside_bounds = np.all((idx >= cl.index_min) & (idx <= cl.index_max), axis=1)
        cube_in_box = np.all([cl.box.contains(centers + o) for o in offsets], axis=0)
        held |= inside_bounds & cube_in_box
        assert cl.volume_mm3 == pytest.approx(cl.voxel_count * occ.voxel_mm**3)
    assert held.all()
    # The two obstacles are apart: at least two seen clusters, largest first.
    assert len([c for c in res.clusters if c.seen]) >= 2
    counts = [c.voxel_count for c in res.clusters]
    assert counts == sorted(counts, reverse=True)


def _components_26(mask):
    """Independent 26-connected labelling by breadth-first search (the test's own truth)."""
    labels = np.zeros(mask.shape, np.int32)
    n = 0
    offsets = [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1) if (dx, dy, dz) != (0, 0, 0)]
    for start in map(tuple, np.argwhere(mask)):
        if labels[start]:
            continue
        n += 1
        labels[start] = n
        queue = [start]
        while queue:
            x, y, z = queue.pop()
            for dx, dy, dz in offsets:
                q = (x + dx, y + dy, z + dz)
                if all(0 <= q[k] < mask.shape[k] for k in range(3)) and mask[q] and not labels[q]:
                    labels[q] = n
                    queue.append(q)
    return labels, n


def test_cluster_ids_are_the_26_connected_components(occ, rig, rays):
    """cluster_id labels every OCCUPIED voxel with 1 + its cluster's index, and the partition is
    exactly the 26-connected components of the OCCUPIED voxels."""
    res = occ.update(render_labels(rig, rays, SCENES["L-shape + cylinder"]))
    ids = np.asarray(res.cluster_id)
    assert ids.shape == res.grid.shape and ids.dtype == np.int32
    np.testing.assert_array_equal(ids > 0, res.grid == OCCUPIED)
    for k, cl in enumerate(res.clusters):
        assert np.count_nonzero(ids == k + 1) == cl.voxel_count
    truth, n = _components_26(res.grid == OCCUPIED)
    assert n == len(res.clusters)
    # the same partition: every true component maps to exactly one id and back
    pairs = set(zip(truth[truth > 0].tolist(), ids[truth > 0].tolist()))
    assert len(pairs) == n == len({a for a, _ in pairs}) == len({b for _, b in pairs})


def test_unseen_is_occupied(occ, rig):
    unknown = [np.full((h, w), 3, np.uint8) for w, h in (c.image_size for c in rig)]
    res = occ.update(unknown)
    np.testing.assert_array_equal(res.grid, np.where(occ.coverage > 0, OCCUPIED, BLIND))
    assert not res.evidence.any()
    assert len(res.clusters) >= 1 and not any(c.seen for c in res.clusters)
    # Seen by only one camera, and that camera sees nothing: occupied although the others see
    # background (they do not have the voxel in view).
    partial = [np.zeros_like(unknown[0]), np.zeros_like(unknown[1]), unknown[2]]
    res = occ.update(partial)
    only_cam3 = (occ.pixel_table(2) >= 0) & (occ.pixel_table(0) < 0) & (occ.pixel_table(1) < 0)
    assert only_cam3.sum() > 100
    assert np.all(res.grid[only_cam3] == OCCUPIED)


def test_robot_capsules(occ, rig, rays):
    p0, p1, r = np.array([500.0, -300.0, 900.0]), np.array([1100.0, 200.0, 1100.0]), 90.0
    # The arm as change detection reports it: UNKNOWN over its projection (ray cast, grown).
    arm = Capsule(p0, p1, r)
    masks = render_labels(rig, rays, [type("Arm", (), {"parts": (arm,)})()], grow_px=4)
    labels = [np.where(m > 0, 3, 0).astype(np.uint8) for m in masks]
    res = occ.update(labels, robot_capsules=[(p0, p1, r)])
    np.testing.assert_array_equal(res.grid, numpy_grid(occ, labels, [(p0, p1, r)]))
    assert np.count_nonzero(res.grid == ROBOT) > 500
    # What the arm hides around itself is occupied, unseen, and flagged.
    touching = [c for c in res.clusters if c.touches_robot]
    assert touching and not any(c.seen for c in touching)


def test_coverage_summary(occ):
    bands = occ.coverage_summary(band_mm=400.0)
    assert bands[0].z_min_mm == 0.0 and bands[0].z_max_mm == 400.0
    assert bands[-2].z_max_mm == 1900.0
    whole = bands[-1]
    cov = occ.coverage
    assert whole.voxels == cov.size
    assert whole.fraction_blind == pytest.approx(np.mean(cov == 0))
    assert whole.fraction_below_two == pytest.approx(np.mean(cov < 2))
    assert sum(b.voxels for b in bands[:-1]) == cov.size
    # Near the ceiling cameras the views are narrow: the top band is worse covered than the floor.
    assert bands[-2].fraction_below_two > bands[0].fraction_below_two


def test_bad_input_is_a_value_error(occ, rig):
    good = [np.zeros((h, w), np.uint8) for w, h in (c.image_size for c in rig)]
    with pytest.raises(ValueError, match="expected 3 label images"):
        occ.update(good[:2])
    with pytest.raises(ValueError, match="dtype uint8"):
        occ.update([good[0].astype(np.uint16), good[1], good[2]])
    with pytest.raises(ValueError, match="dtype uint8"):
        occ.update([good[0].astype(bool), good[1], good[2]])
    with pytest.raises(ValueError, match=r"shape \(H, W\) = \(480, 640\)"):
        occ.update([good[0][:, :320], good[1], good[2]])
    with pytest.raises(ValueError, match="single 2D array"):
        occ.update(good[0])
    with pytest.raises(ValueError, match="numpy uint8 array"):
        occ.update([good[0].tolist(), good[1], good[2]])
    bad = good[1].copy()
    bad[5, 7] = 9
    with pytest.raises(ValueError, match=r"labels\[1\] has value 9 at \(x=7, y=5\)"):
        occ.update([good[0], bad, good[2]])
    with pytest.raises(ValueError, match="radius_mm must be >= 0"):
        occ.update(good, robot_capsules=[((0, 0, 0), (1, 1, 1), -5)])
    with pytest.raises(ValueError, match="p0_mm"):
        occ.update(good, robot_capsules=[((0, 0), (1, 1, 1), 5)])
    with pytest.raises(ValueError, match=r"\(p0_mm, p1_mm, radius_mm\)"):
        occ.update(good, robot_capsules=[(1, 2)])
    # A non-contiguous view is accepted (copied), with the same answer.
    wide = np.zeros((480, 1280), np.uint8)
    assert np.array_equal(occ.update([wide[:, ::2], good[1], good[2]]).grid, occ.update(good).grid)
    with pytest.raises(ValueError, match="max_mm must exceed min_mm"):
        assys.Occupancy(rig, (0, 0, 0), (100, 100, 0))
    with pytest.raises(ValueError, match="voxel_mm must be a positive"):
        assys.Occupancy(rig, MIN_MM, MAX_MM, voxel_mm=0)
    with pytest.raises(ValueError, match="margin_px must be >= 0"):
        assys.Occupancy(rig, MIN_MM, MAX_MM, voxel_mm=100, margin_px=-1)
    with pytest.raises(ValueError, match="min_mm must be 3"):
        assys.Occupancy(rig, (0, 0), MAX_MM)
    with pytest.raises(ValueError, match=r"cameras\[0\] must be an assys.Camera"):
        assys.Occupancy(["cam"], MIN_MM, MAX_MM)
    with pytest.raises(ValueError, match="at least one camera"):
        assys.Occupancy([], MIN_MM, MAX_MM)
    with pytest.raises(ValueError, match="voxels"):
        assys.Occupancy(rig, (0, 0, 0), (100000, 100000, 100000), voxel_mm=1)
