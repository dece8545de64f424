"""The one overlay module: what it draws lies where the geometry says it must (exact projections
of the simulated rig), and nothing is drawn elsewhere."""

from __future__ import annotations

import numpy as np
import pytest

from assys.box import Box
from assys.perception.overlay import draw_box, draw_epipolar, draw_view, draw_views, encode_jpeg


@pytest.fixture(scope="module")
def cams():
    from assys.sim import default_rig

    return default_rig().cameras


def _blank(cam):
    w, h = cam.image_size
    return np.zeros((h, w, 3), np.uint8)


def _drawn_near(img, p, radius_px=2):
    x, y = int(round(p[0])), int(round(p[1]))
    return img[max(0, y - radius_px) : y + radius_px + 1, max(0, x - radius_px) : x + radius_px + 1].any()


def test_box_edges_are_the_twelve_edges_of_the_corners():
    box = Box.on_floor(900.0, 50.0, (300.0, 200.0, 400.0), 30.0)
    corners = box.corners()
    lengths = sorted(round(float(np.linalg.norm(corners[a] - corners[b])), 6) for a, b in Box.EDGES)
    assert len(set(map(frozenset, Box.EDGES))) == 12
    assert lengths == [200.0] * 4 + [300.0] * 4 + [400.0] * 4


def test_draw_box_draws_on_every_projected_edge_and_nowhere_far(cams):
    cam = cams[0]
    box = Box.on_floor(900.0, 50.0, (300.0, 200.0, 400.0), 30.0)
    img = _blank(cam)
    draw_box(img, cam, box)
    corners = box.corners()
    for a, b in Box.EDGES:
        for f in (0.0, 0.3, 0.7, 1.0):
            p = cam.project((corners[a] + f * (corners[b] - corners[a]))[None])[0]
            assert _drawn_near(img, p), (a, b, f)
    far = cam.project(np.array([[1400.0, -600.0, 0.0]]))[0]
    assert not _drawn_near(img, far, 10)


def test_epipolar_curve_passes_through_the_match_in_the_other_view(cams):
    a, b = cams[0], cams[1]
    rng = np.random.default_rng(4)
    for point in rng.uniform([600, -400, 0], [1300, 400, 500], (5, 3)):
        img = _blank(b)
        draw_epipolar(img, a, b, a.project(point[None])[0])
        assert _drawn_near(img, b.project(point[None])[0]), point
        assert img.any() and img.mean() < 5  # a thin curve, not a fill


def test_draw_view_keeps_the_input_and_marks_the_first_match(cams):
    frames = [_blank(c) for c in cams]
    corners = [np.array([[100.0, 120.0], [300.0, 200.0]]), np.array([[50.0, 60.0]]), np.zeros((0, 2))]
    triplets = np.array([[1, 0, -1]])
    picture = draw_views(frames, cams, corners_per_view=corners, triplets=triplets)
    w, h = cams[0].image_size
    assert picture.shape == (h, 3 * w, 3) and not any(f.any() for f in frames)
    assert _drawn_near(picture, (300.0, 200.0 + 6.0), 1)  # the yellow ring around match 0 in its first view
    single = draw_view(
        frames[1],
        cams,
        1,
        corners_per_view=corners,
        triplets=triplets,
        erase_mask=np.pad(np.ones((20, 20), np.uint8), ((200, h - 220), (200, w - 220))),
    )
    assert _drawn_near(single, (50.0, 60.0 + 4.0), 1) and _drawn_near(single, (200.0, 210.0), 1)
    assert encode_jpeg(single)[:2] == b"\xff\xd8"
