"""Trinocular / N-view epipolar matching against exact synthetic truth and the VGG house."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_workspace_points
from vgg_house import load_house

from assys import Camera
from assys.matching import ViewMatcher, match_views


def shuffled_projections(cams, pts, rng, noise_px=0.0, distractors=0):
    """Per view: projected points (shuffled, noisy) plus random distractors; and the truth
    table truth[v][i] = row of point i in view v."""
    corners, truth = [], []
    w, h = cams[0].image_size
    for cam in cams:
        px = cam.project(pts) + rng.normal(0, noise_px, (len(pts), 2))
        extra = rng.uniform([0, 0], [w, h], (distractors, 2))
        allpx = np.vstack([px, extra])
        perm = rng.permutation(len(allpx))
        inverse = np.argsort(perm)
        corners.append(allpx[perm])
        truth.append(inverse[: len(pts)])
    return corners, np.array(truth).T  # truth: (n_points, n_views)


def score(index, truth):
    got = {tuple(r) for r in index.tolist()}
    want = {tuple(r) for r in truth.tolist()}
    tp = len(got & want)
    return tp / max(1, len(got)), tp / max(1, len(want))


def test_exact_triplets_are_all_found(rig, rng):
    pts = random_workspace_points(rng, 50)
    corners, truth = shuffled_projections(rig.cameras, pts, rng)
    precision, recall = score(match_views(rig.cameras, corners, tol_px=1.0), truth)
    assert precision == 1.0 and recall == 1.0


def test_noisy_corners_with_distractors(rig, rng):
    pts = random_workspace_points(rng, 40)
    corners, truth = shuffled_projections(rig.cameras, pts, rng, noise_px=0.4, distractors=30)
    index = match_views(rig.cameras, corners, tol_px=2.0)
    precision, recall = score(index, truth)
    assert precision >= 0.95 and recall >= 0.9
    # each corner at most once
    for v in range(3):
        used = index[:, v][index[:, v] >= 0]
        assert len(used) == len(set(used.tolist()))


def test_points_hidden_in_one_of_four_views_are_still_matched(rng):
    """N = 4: a point missing in view 1 is seeded from the other pairs."""
    K = np.array([[555.0, 0, 320], [0, 555, 240], [0, 0, 1]])
    cams = [
        Camera.look_at([900 + 700 * np.cos(a), 700 * np.sin(a), 2800], [900, 0, 0], K, name=f"c{i}")
        for i, a in enumerate(np.radians([0, 90, 180, 270]))
    ]
    pts = random_workspace_points(rng, 30)
    corners, truth = shuffled_projections(cams, pts, rng)
    corners[0] = np.delete(corners[0], truth[:10, 0], axis=0)  # first 10 points unseen in view 0
    index = match_views(cams, corners, tol_px=1.0)
    assert len(index) == 30
    assert (index[:, 0] == -1).sum() == 10
    assert (index >= 0).sum(axis=1).min() >= 3


def test_nearly_collinear_cameras_use_transfer_not_the_ill_conditioned_intersection(rng):
    """Three cameras on a line: in view 3 the two epipolar lines are (nearly) the same line, so
    their intersection is meaningless. The matcher must still find the right triplets."""
    K = np.array([[555.0, 0, 320], [0, 555, 240], [0, 0, 1]])
    cams = [Camera.look_at([900 + dx, 3.0 * (i % 2), 2800], [900 + dx, 0, 0], K) for i, dx in enumerate((-600, 0, 600))]
    pts = random_workspace_points(rng, 40)
    corners, truth = shuffled_projections(cams, pts, rng, noise_px=0.3, distractors=20)
    precision, recall = score(match_views(cams, corners, tol_px=1.5), truth)
    assert precision >= 0.95 and recall >= 0.85
    # The chapter's plain intersection (threshold effectively off) fails here: proof the case bites.
    p_naive, r_naive = score(match_views(cams, corners, tol_px=1.5, min_sin_angle=1e-9), truth)
    assert r_naive < recall - 0.2 or p_naive < precision - 0.2


def test_ties_are_rejected_not_guessed(rig):
    """Two view-3 corners equally close to the predicted position: no match is returned."""
    pts = np.array([[900.0, 50.0, 300.0]])
    corners = [cam.project(pts) for cam in rig]
    # the twin sits on the same epipolar intersection error circle, 0.3 px away on either side
    corners[2] = np.vstack([corners[2] + [0.3, 0.0], corners[2] - [0.3, 0.0]])
    assert len(match_views(rig.cameras, corners, tol_px=2.0)) == 0
    # a clear winner is kept
    corners[2] = np.vstack([corners[2][:1] - [0.3, 0.0], corners[2][:1] + [1.5, 0.0]])
    assert len(match_views(rig.cameras, corners, tol_px=2.0)) == 1


def test_empty_views_and_bad_input(rig):
    assert match_views(rig.cameras, [np.zeros((0, 2))] * 3).shape == (0, 3)
    with pytest.raises(ValueError, match="one corner array per camera"):
        match_views(rig.cameras, [np.zeros((1, 2))] * 2)
    with pytest.raises(ValueError, match="at least 3 cameras"):
        match_views(rig.cameras[:2], [np.zeros((1, 2))] * 2)
    with pytest.raises(ValueError, match="shape"):
        match_views(rig.cameras, [np.zeros((1, 3))] * 3)
    with pytest.raises(ValueError, match="tol_px"):
        match_views(rig.cameras, [np.zeros((1, 2))] * 3, tol_px=0)


def test_matcher_reuses_fundamental_matrices(rig, rng):
    matcher = ViewMatcher(rig.cameras, tol_px=1.0)
    for _ in range(3):
        pts = random_workspace_points(rng, 20)
        corners, truth = shuffled_projections(rig.cameras, pts, rng)
        assert score(matcher.match(corners), truth) == (1.0, 1.0)


def test_vgg_house_three_views_recover_published_matches():
    """Views 0, 1, 2 of the model house with all published Harris corners (~750 per view).

    Precision is measured on the matches that involve a corner of a published 3-view match
    (our other matches link corners the published reconstruction did not use, and can be
    neither confirmed nor refuted); recall on all published 3-view matches."""
    from test_geometry import house_cameras

    house = load_house()
    cams = house_cameras(house)
    views = (0, 1, 2)
    truth = {tuple(row[list(views)]) for row in house.nview if (row[list(views)] >= 0).all()}
    published = [{t[i] for t in truth} for i in range(3)]
    index = match_views([cams[v] for v in views], [house.corners[v] for v in views], tol_px=1.0, undistort=False)
    got = {tuple(r) for r in index.tolist()}
    touching = {g for g in got if any(g[i] in published[i] for i in range(3))}
    precision = len(touching & truth) / len(touching)
    recall = len(got & truth) / len(truth)
    assert precision >= 0.95
    assert recall >= 0.80
