"""Camera model, fundamental matrix and triangulation against OpenCV and the VGG house data."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import random_workspace_points
from vgg_house import IMAGE_SIZE, load_house

import assys
from assys import Camera, CameraRig, fundamental_matrix, triangulate


def test_project_matches_cv2_projectPoints(rig, rng):
    pts = random_workspace_points(rng, 500)
    for cam in rig:
        rvec, _ = cv2.Rodrigues(cam.R)
        expected, _ = cv2.projectPoints(pts, rvec, cam.t, cam.K, cam.dist)
        np.testing.assert_allclose(cam.project(pts), expected.reshape(-1, 2), atol=1e-8)


def test_project_with_skew_matches_projection_matrix(rng):
    K = np.array([[610.0, 2.5, 330.0], [0.0, 600.0, 250.0], [0.0, 0.0, 1.0]])
    cam = Camera.look_at([800, 300, 2600], [900, 0, 0], K, None, (640, 480))
    pts = random_workspace_points(rng, 50)
    h = (cam.P @ np.column_stack([pts, np.ones(len(pts))]).T).T
    np.testing.assert_allclose(cam.project(pts), h[:, :2] / h[:, 2:], atol=1e-9)


def test_undistort_matches_cv2_undistortPoints(rig):
    cam = rig["cam2"]
    uu, vv = np.meshgrid(np.linspace(0, 639, 33), np.linspace(0, 479, 25))
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    expected = cv2.undistortPoints(
        uv.reshape(-1, 1, 2),
        cam.K,
        cam.dist,
        P=cam.K,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15),
    )
    # OpenCV's fixed-point iteration and our Newton solve the same equation; they agree closely.
    np.testing.assert_allclose(cam.undistort_points(uv), expected.reshape(-1, 2), atol=1e-4)


def test_distortion_round_trip_everywhere_in_the_image(rig):
    for cam in rig:
        uu, vv = np.meshgrid(np.arange(0, 640, 4.0), np.arange(0, 480, 4.0))
        uv = np.column_stack([uu.ravel(), vv.ravel()])
        back = cam.distort_points(cam.undistort_points(uv))
        assert np.abs(back - uv).max() <= 1e-6


def test_undistort_is_exact_inverse_of_projection(rig, rng):
    cam = rig["cam1"]
    pts = random_workspace_points(rng, 200)
    ideal_expected = (cam.P @ np.column_stack([pts, np.ones(len(pts))]).T).T
    ideal_expected = ideal_expected[:, :2] / ideal_expected[:, 2:]
    np.testing.assert_allclose(cam.undistort_points(cam.project(pts)), ideal_expected, atol=1e-7)


def test_decompose_matches_cv2(rig):
    for cam in rig:
        # cv2 keeps the sign of the scale in K; ours picks the sign giving det R = +1, so a
        # negatively scaled P must decompose to the same camera.
        K, R, t_hom = cv2.decomposeProjectionMatrix(2.5 * cam.P)[:3]
        center = (t_hom[:3] / t_hom[3]).ravel()
        for scale in (2.5, -2.5):
            ours = Camera.from_projection_matrix(scale * cam.P)
            np.testing.assert_allclose(ours.K, K / K[2, 2], atol=1e-8)
            np.testing.assert_allclose(ours.R, R, atol=1e-10)
            np.testing.assert_allclose(ours.center_world, center, atol=1e-6)
            np.testing.assert_allclose(ours.center_world, cam.center_world, atol=1e-6)


def test_fundamental_matrix_convention_and_rank(rig, rng):
    a, b = rig["cam1"], rig["cam3"]
    F = fundamental_matrix(a, b)
    assert np.linalg.matrix_rank(F, tol=1e-9) == 2
    pts = random_workspace_points(rng, 100)
    xa = np.column_stack([a.undistort_points(a.project(pts)), np.ones(100)])
    xb = np.column_stack([b.undistort_points(b.project(pts)), np.ones(100)])
    residual = np.einsum("ij,jk,ik->i", xb, F, xa)
    lines = (F @ xa.T).T
    dist = np.abs(residual) / np.hypot(lines[:, 0], lines[:, 1])
    assert dist.max() < 1e-6
    # The transposed convention must fail: guards against a swapped F.
    wrong = np.abs(np.einsum("ij,jk,ik->i", xa, F, xb)) / np.hypot(*(F.T @ xb.T)[:2])
    assert np.median(wrong) > 1.0


def test_fundamental_matches_cv2_from_matches(rig, rng):
    a, b = rig["cam1"], rig["cam2"]
    pts = random_workspace_points(rng, 60)
    xa, xb = a.undistort_points(a.project(pts)), b.undistort_points(b.project(pts))
    F_cv, _ = cv2.findFundamentalMat(xa, xb, cv2.FM_8POINT)
    F = fundamental_matrix(a, b)
    F_cv = F_cv / np.linalg.norm(F_cv) * np.sign(F_cv.ravel() @ F.ravel())
    np.testing.assert_allclose(F, F_cv, atol=1e-5)


def test_fundamental_rejects_shared_centre():
    K = [[500, 0, 320], [0, 500, 240], [0, 0, 1]]
    a = Camera.look_at([0, 0, 1000], [0, 0, 0], K)
    b = Camera.look_at([0, 0, 1000], [100, 0, 0], K)
    with pytest.raises(ValueError, match="optical centre"):
        fundamental_matrix(a, b)


def test_triangulate_matches_cv2_triangulatePoints(rig, rng):
    a, b = rig["cam1"], rig["cam2"]
    pts = random_workspace_points(rng, 100)
    noisy = [c.project(pts) + rng.normal(0, 0.5, (100, 2)) for c in (a, b)]

    def cv2_triangulate(pixels):
        ideal = [c.undistort_points(p) for c, p in zip((a, b), pixels)]
        h = cv2.triangulatePoints(a.P, b.P, ideal[0].T, ideal[1].T)
        return (h[:3] / h[3]).T

    # Exact data: the same answer.
    exact = [c.project(pts) for c in (a, b)]
    np.testing.assert_allclose(triangulate([a, b], exact).points, cv2_triangulate(exact), atol=1e-5)
    # Noisy data: both minimise an algebraic error with different row weights, so the answers
    # differ by a fraction of the noise; ours must be at least as close to the truth.
    ours_error = np.median(np.linalg.norm(triangulate([a, b], noisy).points - pts, axis=1))
    cv2_error = np.median(np.linalg.norm(cv2_triangulate(noisy) - pts, axis=1))
    assert ours_error <= 1.05 * cv2_error


def test_triangulate_three_views_exact_with_missing_views(rig, rng):
    pts = random_workspace_points(rng, 300)
    pixels = [cam.project(pts) for cam in rig]
    pixels[0][::3] = np.nan  # a third of the points only seen by cam2 and cam3
    result = triangulate(rig, pixels)
    np.testing.assert_allclose(result.points, pts, atol=1e-6)
    assert result.in_front.all()
    assert np.isnan(result.reprojection_error[::3, 0]).all()
    assert np.nanmax(result.reprojection_error) < 1e-6


def test_triangulate_reports_reprojection_error_of_a_wrong_match(rig, rng):
    pts = random_workspace_points(rng, 10)
    pixels = [cam.project(pts) for cam in rig]
    pixels[2][4] += [12.0, -7.0]
    result = triangulate(rig, pixels)
    assert result.max_reprojection_error[4] > 3.0
    assert np.all(np.delete(result.max_reprojection_error, 4) < 1e-6)


def test_triangulate_flags_points_behind_a_camera(rig):
    above = np.array([[900.0, 0.0, 4000.0]])  # above the ceiling cameras
    pixels = []
    for cam in rig:
        h = cam.P @ np.append(above[0], 1.0)
        pixels.append((h[:2] / h[2]).reshape(1, 2))
    result = triangulate(rig, pixels, undistort=False)
    assert not result.in_front[0]


@pytest.mark.parametrize(
    "pixels, message",
    [
        ([np.zeros((3, 2)), np.zeros((4, 2)), np.zeros((3, 2))], "rows"),
        ([np.zeros((3, 3)), np.zeros((3, 2)), np.zeros((3, 2))], "shape"),
        ([np.array([[1.0, np.nan]]), np.zeros((1, 2)), np.zeros((1, 2))], "partly NaN"),
        ([np.full((1, 2), np.nan), np.full((1, 2), np.nan), np.zeros((1, 2))], "fewer than two"),
        ([np.zeros((1, 2)), np.zeros((1, 2))], "one pixel array per camera"),
        ([np.array([["a", "b"]]), np.zeros((1, 2)), np.zeros((1, 2))], "numeric"),
    ],
)
def test_triangulate_bad_input_is_value_error(rig, pixels, message):
    with pytest.raises(ValueError, match=message):
        triangulate(rig, pixels)


def test_triangulate_needs_two_cameras(rig):
    with pytest.raises(ValueError, match="at least 2 cameras"):
        triangulate([rig["cam1"]], [np.zeros((1, 2))])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(K=np.eye(2)), "K must have shape"),
        (dict(K=[[500, 0, 320], [0, -500, 240], [0, 0, 1]]), "positive focal"),
        (dict(dist=[0.1, 0.2, 0.3]), "dist"),
        (dict(R=np.diag([1.0, 1.0, -1.0])), "rotation"),
        (dict(t=[0, np.nan, 0]), "finite"),
        (dict(image_size=(0, 480)), "image_size"),
    ],
)
def test_camera_bad_parameters(kwargs, message):
    args = dict(K=[[500, 0, 320], [0, 500, 240], [0, 0, 1]])
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        Camera(**args)


def test_project_rejects_bad_shapes(rig):
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        rig["cam1"].project(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        rig["cam1"].project([[np.nan, 0, 0]])


def test_singular_projection_matrix():
    with pytest.raises(ValueError, match="singular"):
        Camera.from_projection_matrix(np.zeros((3, 4)))


def test_camera_file_round_trip_readable_by_cv2(rig, tmp_path):
    cam = rig["cam3"]
    path = tmp_path / "cam3.yaml"
    cam.save(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), cam.K)
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat().ravel(), cam.dist)
    fs.release()
    back = Camera.load(path)
    np.testing.assert_array_equal(back.R, cam.R)
    np.testing.assert_array_equal(back.t, cam.t)
    assert back.image_size == cam.image_size and back.name == "cam3"


def test_rig_file_round_trip(rig, tmp_path):
    path = tmp_path / "rig.yaml"
    rig.save(path)
    back = CameraRig.load(path)
    assert back.names == rig.names
    for a, b in zip(rig, back):
        np.testing.assert_array_equal(a.P, b.P)
        np.testing.assert_array_equal(a.dist, b.dist)


def test_broken_camera_files_give_clear_errors(tmp_path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ValueError, match="does not exist"):
        Camera.load(missing)
    partial = tmp_path / "partial.yaml"
    partial.write_text("%YAML:1.0\n---\nimage_width: 640\n")
    with pytest.raises(ValueError, match="missing 'camera_matrix'"):
        Camera.load(partial)
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("this is : not [ yaml")
    with pytest.raises(ValueError):
        Camera.load(garbage)


# -- real data: Oxford VGG model house ------------------------------------------------------

# The house's world frame is left-handed (det of every P's left 3x3 block is negative while the
# points have positive depth), so no proper rotation maps it to a camera frame. Mirroring z
# (P -> P @ MIRROR, X -> MIRROR X) makes it right-handed without changing any pixel.
MIRROR = np.diag([1.0, 1.0, -1.0, 1.0])


def house_cameras(house):
    return [Camera.from_projection_matrix(P @ MIRROR, IMAGE_SIZE) for P in house.projections]


def test_vgg_house_triangulation_reproduces_published_points():
    house = load_house()
    result = triangulate(house_cameras(house), house.matched_pixels(range(10)), undistort=False)
    errors = np.linalg.norm(result.points * [1, 1, -1] - house.points3d, axis=1)
    assert np.median(errors) <= 0.01
    assert result.in_front.all()


def test_vgg_house_decomposed_cameras_reproject_like_the_matrices():
    house = load_house()
    for P, cam in zip(house.projections, house_cameras(house)):
        h = (P @ np.column_stack([house.points3d, np.ones(len(house.points3d))]).T).T
        np.testing.assert_allclose(cam.project(house.points3d * [1, 1, -1]), h[:, :2] / h[:, 2:], atol=1e-6)


@pytest.mark.parametrize("view_a, view_b", [(0, 1), (0, 4), (2, 6), (7, 9)])
def test_vgg_house_fundamental_from_decomposed_cameras(view_a, view_b):
    house = load_house()
    cams = house_cameras(house)
    a, b = cams[view_a], cams[view_b]
    F = fundamental_matrix(a, b)
    pa, pb = house.matched_pixels([view_a, view_b])
    both = ~np.isnan(pa[:, 0]) & ~np.isnan(pb[:, 0])
    assert both.sum() >= 20
    xa = np.column_stack([pa[both], np.ones(both.sum())])
    xb = np.column_stack([pb[both], np.ones(both.sum())])
    lines = (F @ xa.T).T
    dist = np.abs(np.sum(lines * xb, axis=1)) / np.hypot(lines[:, 0], lines[:, 1])
    assert np.median(dist) <= 1.0


def test_public_api_names():
    for name in ("Camera", "CameraRig", "fundamental_matrix", "triangulate", "Box", "TriangulationResult"):
        assert hasattr(assys, name), name
