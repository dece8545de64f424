"""The simulated cell: its pictures must agree with its ground truth, or tests on it mean nothing."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from assys import Box
from assys.sim import (
    CellScene,
    ObstacleMotion,
    Renderer,
    RenderOptions,
    SimulatedCell,
    Solid,
    ground_truth,
    random_scene,
)

CLEAN = RenderOptions(noise_sigma=0.0)


def obstacle_mask(image: np.ndarray, empty: np.ndarray) -> np.ndarray:
    """Pixels that differ from the empty cell: the obstacle's silhouette."""
    return (cv2.absdiff(image, empty).max(axis=2) > 25).astype(np.uint8)


def silhouette_from_truth(cam, box: Box, size) -> np.ndarray:
    """Convex hull of the densely projected box edges, filled."""
    corners = box.corners()
    pts = []
    for a in range(8):
        for b in range(a + 1, 8):
            pts.append(cam.project(np.linspace(corners[a], corners[b], 30)))
    hull = cv2.convexHull(np.vstack(pts).astype(np.float32))
    mask = np.zeros(size[::-1], np.uint8)
    cv2.fillConvexPoly(mask, np.round(hull * 16).astype(np.int32), 1, cv2.LINE_8, shift=4)
    return mask


def test_rig_geometry_matches_the_chapter(rig):
    centres = np.array([c.center_world for c in rig])
    assert np.allclose(centres[:, 2], 2800.0)
    sides = [np.linalg.norm(centres[i, :2] - centres[(i + 1) % 3, :2]) for i in range(3)]
    assert np.allclose(sides, 1200.0)
    for cam in rig:
        assert cam.image_size == (640, 480)
        assert cam.dist[0] < 0  # barrel distortion
        # The optical axis hits the workspace centre.
        centre_px = cam.project([[900.0, 0.0, 0.0]])[0]
        ideal = cam.undistort_points([centre_px])[0]
        assert np.allclose(ideal, cam.K[:2, 2], atol=1e-6)


def test_rendering_is_deterministic_for_a_seed():
    a = SimulatedCell(options=RenderOptions(jpeg_quality=70), seed=3).views()
    b = SimulatedCell(options=RenderOptions(jpeg_quality=70), seed=3).views()
    c = SimulatedCell(options=RenderOptions(jpeg_quality=70), seed=4).views()
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])


def test_rendered_silhouette_agrees_with_ground_truth(rig):
    rng = np.random.default_rng(5)
    renderer = Renderer(rig.cameras, CLEAN, seed=1)
    for _ in range(8):
        scene = random_scene(rng, light_gain_range=(1.0, 1.0))
        empty = CellScene()
        for i, cam in enumerate(rig.cameras):
            mask = obstacle_mask(renderer.render(scene, i), renderer.render(empty, i))
            truth = silhouette_from_truth(cam, scene.obstacle, cam.image_size)
            iou = (mask & truth).sum() / max(1, (mask | truth).sum())
            assert iou > 0.95


def test_visible_top_corners_sit_on_the_top_face_outline(rig):
    """The rendered top face covers the polygon of the projected true top corners: same area
    (IoU) and the same centroid to a fraction of a pixel."""
    from assys.sim.renderer import _AMBIENT, _LIGHT_DIR
    from assys.sim.scene import FOAM_BGR

    scene = CellScene(obstacle=Box.on_floor(1000, -150, (320, 260, 380), 33.0))
    renderer = Renderer(rig.cameras, CLEAN, seed=2)
    gt = ground_truth(scene, rig.cameras)
    top_shade = _AMBIENT + (1 - _AMBIENT) * _LIGHT_DIR[2]
    top_colour = np.array(FOAM_BGR) * top_shade
    for i in range(3):
        img = renderer.render(scene, i).astype(float)
        mask = (np.abs(img - top_colour).max(axis=2) < 6).astype(np.uint8)
        top = scene.obstacle.top_corners()
        outline = np.vstack(
            [rig[i].project(np.linspace(top[k], top[(k + 1) % 4], 40, endpoint=False)) for k in range(4)]
        )
        truth = np.zeros_like(mask)
        cv2.fillPoly(truth, [np.round(outline * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
        assert gt.top_visible[i].all()  # from above, the top face is always in view
        # The colour test drops the anti-aliased rim (about half a pixel all round, ~3 % of a
        # 70 px face), so the IoU is bounded below 1 by construction; the centroid is not.
        iou = (mask & truth).sum() / (mask | truth).sum()
        assert iou > 0.9
        ys, xs = np.nonzero(mask)
        ty, tx = np.nonzero(truth)
        assert np.hypot(xs.mean() - tx.mean(), ys.mean() - ty.mean()) < 0.3


def test_bottom_corners_hidden_behind_the_box(rig):
    scene = CellScene(obstacle=Box.on_floor(900, 0, (300, 300, 400), 0.0))
    gt = ground_truth(scene, rig.cameras)
    # Seen from above and off-centre, each camera sees some bottom corners, never all four.
    for v in range(3):
        assert 0 < gt.visible[v, :4].sum() < 4


def test_occluder_hides_exactly_the_chosen_corner(rig):
    rng = np.random.default_rng(11)
    for corner in range(4):
        scene = random_scene(rng, occluder_corner=(rig["cam2"], corner), rig=rig)
        gt = ground_truth(scene, rig.cameras)
        assert not gt.top_visible[1, corner]
        assert gt.top_visible[0, corner] and gt.top_visible[2, corner]
        # and the renderer agrees: the occluder's colour covers the corner's pixel
        img = Renderer(rig.cameras, CLEAN).render(scene, 1)
        u, v = np.round(gt.top_pixels[1, corner]).astype(int)
        pixel = img[v, u].astype(float)
        colour = np.array(scene.occluders[0].color_bgr, float)
        shade = pixel @ colour / (colour @ colour)  # the occluder's colour under some face shading
        assert (
            0.3 < shade < 1.2
        )  # face shading times a light gain of up to 1.15 and np.abs(pixel - shade * colour).max() < 8


def test_arm_capsule_occludes(rig):
    box = Box.on_floor(900, 0, (300, 300, 400), 0.0)
    corner = box.top_corners()[0]
    cam = rig["cam1"]
    # a link segment crossing the ray from cam1 to the corner, 300 mm above it
    p = corner + 300.0 * (cam.center_world - corner) / np.linalg.norm(cam.center_world - corner)
    scene = CellScene(obstacle=box).with_arm([(p - [200, 0, 0], p + [200, 0, 0], 60.0)])
    gt = ground_truth(scene, rig.cameras)
    assert not gt.top_visible[0, 0]
    assert gt.top_visible[1, 0]


def test_out_of_view_corners_are_not_visible(rig):
    scene = CellScene(obstacle=Box.on_floor(3500, 0, (300, 300, 400)))
    gt = ground_truth(scene, rig.cameras)
    assert not gt.visible.any()


def test_motion_keyframes():
    motion = ObstacleMotion(np.array([300, 300, 400.0]), [(1.0, 1400, 600, 0), (3.0, 1000, 200, 40)], removed_at_s=9.0)
    assert motion.obstacle_at(0.5) is None
    mid = motion.obstacle_at(2.0)
    np.testing.assert_allclose(mid.center_mm, [1200, 400, 200])
    assert mid.yaw_deg == pytest.approx(20.0)
    assert motion.moving_at(2.0) and not motion.moving_at(5.0)
    np.testing.assert_allclose(motion.obstacle_at(5.0).center_mm, [1000, 200, 200])
    assert motion.obstacle_at(9.5) is None


def test_noise_blur_and_jpeg_change_the_picture_as_configured(rig):
    scene = CellScene(obstacle=Box.on_floor(900, 0, (300, 300, 400)))
    clean = Renderer(rig.cameras, CLEAN, seed=0).render(scene, 0).astype(float)
    noisy = Renderer(rig.cameras, RenderOptions(noise_sigma=3.0), seed=0).render(scene, 0).astype(float)
    assert 2.5 < np.std(noisy - clean) < 3.5
    jpeg = Renderer(rig.cameras, RenderOptions(noise_sigma=0.0, jpeg_quality=70), seed=0).render(scene, 0).astype(float)
    assert 0.5 < np.abs(jpeg - clean).mean() < 6.0
    blurred = Renderer(rig.cameras, RenderOptions(noise_sigma=0.0, blur_sigma=1.5), seed=0).render(scene, 0)
    lap = lambda im: cv2.Laplacian(cv2.cvtColor(im.astype(np.uint8), cv2.COLOR_BGR2GRAY), cv2.CV_64F).var()
    assert lap(blurred) < 0.5 * lap(clean)


def test_lighting_gain_scales_brightness(rig):
    r = Renderer(rig.cameras, CLEAN)
    dim = r.render(CellScene(light_gain=0.7), 0).mean()
    nominal = r.render(CellScene(light_gain=1.0), 0).mean()
    assert dim == pytest.approx(0.7 * nominal, rel=0.03)


def test_clutter_is_kept_apart_from_the_obstacle():
    rng = np.random.default_rng(2)
    for _ in range(20):
        scene = random_scene(rng, n_clutter=3)
        for solid in scene.clutter:
            assert isinstance(solid, Solid)
            assert not scene.obstacle.contains(solid.box.corners(), margin_mm=10).any()


def test_floor_is_textured(rig):
    img = Renderer(rig.cameras, CLEAN).render(CellScene(), 0)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    assert grey.std() > 8.0  # not a flat colour
    assert cv2.Laplacian(grey, cv2.CV_64F).var() > 5.0
