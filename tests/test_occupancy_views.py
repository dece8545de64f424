"""The occupancy pictures: what they draw lies where the geometry says (a voxel at a known mm
position at its pixel of each orthographic view, a voxel centre at its exact projection in a
camera image, coverage colours where the coverage array says), and nothing is drawn elsewhere."""

from __future__ import annotations

import numpy as np
import pytest

from assys.box import Box
from assys.perception.occupancy_views import (
    COLOURS,
    coverage_map,
    draw_labels,
    draw_voxels_over,
    encode_png,
    occupancy_over_views,
    occupancy_views,
)

ORIGIN = np.array([300.0, -800.0, 0.0])
VOXEL = 20.0
SHAPE = (60, 80, 60)  # 1200 x 1600 x 1200 mm


@pytest.fixture(scope="module")
def cams():
    from assys.sim import default_rig

    return default_rig().cameras


def _index(point_mm):
    return tuple(int(v) for v in np.floor((np.asarray(point_mm) - ORIGIN) / VOXEL))


def _expected_px(point_mm, panel):
    """Pixel of a world point in a panel from its documented geometry (not the panel's own method)."""
    left, top, w, h = panel.rect_px
    (h0, h1), (v0, v1) = panel.range_mm
    a, b = point_mm[panel.axes[0]], point_mm[panel.axes[1]]
    return left + (a - h0) / (h1 - h0) * w, top + (v1 - b) / (v1 - v0) * h


def _colour_at(img, xy):
    return tuple(int(c) for c in img[int(xy[1]), int(xy[0])])


def test_a_voxel_at_a_known_position_appears_at_its_pixel_in_every_view():
    grid = np.zeros(SHAPE, np.uint8)
    point = np.array([1110.0, 430.0, 250.0])  # a voxel centre: 300 + 40.5*20, -800 + 61.5*20, 12.5*20
    grid[_index(point)] = 1
    pic = occupancy_views(grid, ORIGIN, VOXEL, px_per_mm=0.4)
    assert set(pic.panels) == {"top", "xz", "yz"}
    for panel in pic.panels.values():
        x, y = _expected_px(point, panel)
        assert _colour_at(pic.image, (x, y)) == COLOURS["occupied"], panel.name
        # one voxel is 8 px wide at 0.4 px/mm: 15 px away (about 2 voxels) is free again, on all sides
        for dx, dy in ((15, 0), (-15, 0), (0, 15), (0, -15)):
            assert _colour_at(pic.image, (x + dx, y + dy)) != COLOURS["occupied"], (panel.name, dx, dy)
    # y up in the top view, z up in the side views: a higher voxel is drawn higher
    top = pic.panels["top"]
    assert _expected_px(point, top)[1] < _expected_px(point - [0, 200, 0], top)[1]
    left, ptop, w, h = top.rect_px
    rows, cols = np.nonzero(np.all(pic.image[ptop : ptop + h, left : left + w] == COLOURS["occupied"], axis=2))
    assert len(rows) == 64  # the voxel's 20 mm square = 8 x 8 px, drawn once
    # centre of the drawn square = the voxel centre (pixel centres sit at index + 0.5)
    assert cols.mean() + left + 0.5 == pytest.approx(_expected_px(point, top)[0], abs=0.6)
    assert rows.mean() + ptop + 0.5 == pytest.approx(_expected_px(point, top)[1], abs=0.6)


def test_states_have_their_colours_and_priority_along_the_line_of_sight():
    grid = np.zeros(SHAPE, np.uint8)
    evidence = np.zeros(SHAPE, np.uint8)
    seen, hidden, robot = (
        np.array([710.0, 10.0, 510.0]),
        np.array([1310.0, -490.0, 110.0]),
        np.array([510.0, 610.0, 910.0]),
    )
    grid[_index(seen)] = 1
    evidence[_index(seen)] = 2
    grid[_index(hidden)] = 1
    grid[_index(robot)] = 2
    # a robot voxel below the seen one: the top view shows the occupied one (more important)
    grid[_index(seen - [0, 0, 300])] = 2
    pic = occupancy_views(grid, ORIGIN, VOXEL, evidence=evidence, px_per_mm=0.4)
    top = pic.panels["top"]
    assert _colour_at(pic.image, _expected_px(seen, top)) == COLOURS["occupied"]
    assert _colour_at(pic.image, _expected_px(hidden, top)) == COLOURS["hidden"]
    assert _colour_at(pic.image, _expected_px(robot, top)) == COLOURS["robot"]
    xz = pic.panels["xz"]
    assert _colour_at(pic.image, _expected_px(seen - [0, 0, 300], xz)) == COLOURS["robot"]
    # the arm over the volume it hides: robot is drawn over hidden voxels of the same column
    grid[_index(hidden + [0, 0, 400])] = 2
    pic = occupancy_views(grid, ORIGIN, VOXEL, evidence=evidence, px_per_mm=0.4)
    assert _colour_at(pic.image, _expected_px(hidden, pic.panels["top"])) == COLOURS["robot"]


def test_boxes_are_outlined_where_their_corners_are_and_not_inside():
    grid = np.zeros(SHAPE, np.uint8)
    box = Box.on_floor(900.0, 100.0, (300.0, 200.0, 400.0), 0.0)
    other = Box.on_floor(600.0, -500.0, (100.0, 100.0, 200.0), 0.0)
    pic = occupancy_views(grid, ORIGIN, VOXEL, [box, other], counts=[True, False], px_per_mm=0.4)
    img = pic.image
    top, xz = pic.panels["top"], pic.panels["xz"]
    near = (
        lambda xy, colour, r=2: np.any(
            np.all(
                img[
                    int(xy[1]) - r : int(xy[1]) + r + 1,  # noqa: E731
                    int(xy[0]) - r : int(xy[0]) + r + 1,
                ]
                == colour,
                axis=2,
            )
        )
    )
    for corner in box.corners():
        assert near(_expected_px(corner, top), COLOURS["box"])
        assert near(_expected_px(corner, xz), COLOURS["box"])
    assert not near(_expected_px(box.center_mm, top), COLOURS["box"], r=10)
    for corner in other.corners():
        assert near(_expected_px(corner, top), COLOURS["box_other"])
    with pytest.raises(ValueError, match="one flag per box"):
        occupancy_views(grid, ORIGIN, VOXEL, [box], counts=[True, False])
    # a box reaching past the guarded volume (x ends at 1500 mm) is clipped at the panel's edge
    past = Box.on_floor(1450.0, 0.0, (400.0, 300.0, 300.0), 0.0)
    pic = occupancy_views(grid, ORIGIN, VOXEL, [past], px_per_mm=0.4)
    left, ptop, w, h = pic.panels["top"].rect_px
    x_end = _expected_px(past.corners()[1] * [0, 1, 1] + [1650.0, 0, 0], pic.panels["top"])
    beyond = pic.image[ptop : ptop + h, left + w + 2 : int(x_end[0]) + 3]
    assert not np.any(np.all(beyond == COLOURS["box"], axis=2))
    inside = pic.image[ptop : ptop + h, left : left + w]
    assert np.any(np.all(inside == COLOURS["box"], axis=2))


def test_cameras_are_marked_on_the_top_view(cams):
    grid = np.zeros(SHAPE, np.uint8)
    with_cams = occupancy_views(grid, ORIGIN, VOXEL, cameras=cams, px_per_mm=0.4)
    without = occupancy_views(grid, ORIGIN, VOXEL, px_per_mm=0.4)
    top = with_cams.panels["top"]
    c = cams[0].center_world  # cam1 at (900, 693): inside the top view
    x, y = _expected_px(c, top)
    assert _colour_at(with_cams.image, (x, y)) == COLOURS["camera"]
    assert _colour_at(without.image, (x, y)) != COLOURS["camera"]


def test_voxels_are_drawn_over_the_camera_image_at_their_projection(cams):
    cam = cams[1]
    w, h = cam.image_size
    grid = np.zeros(SHAPE, np.uint8)
    point = np.array([1110.0, 430.0, 250.0])
    grid[_index(point)] = 1
    img = np.full((h, w, 3), 128, np.uint8)
    n = draw_voxels_over(img, cam, grid, ORIGIN, VOXEL)
    assert n == 1
    u, v = cam.project(point[None])[0]
    changed = np.any(img != 128, axis=2)
    assert changed[int(v), int(u)]
    ys, xs = np.nonzero(changed)
    assert np.hypot(xs - u, ys - v).max() < 12.0  # a 20 mm voxel at ~2.7 m: a few pixels, nothing elsewhere
    assert img[int(v), int(u), 2] > img[int(v), int(u), 0]  # reddened
    # the box's edges via overlay.draw_box: the projected corners of a box get green
    box = Box.on_floor(900.0, 0.0, (300.0, 300.0, 300.0), 20.0)
    img2 = np.zeros((h, w, 3), np.uint8)
    draw_voxels_over(img2, cam, np.zeros(SHAPE, np.uint8), ORIGIN, VOXEL, [box])
    for p in cam.project(box.corners()):
        assert np.any(img2[int(p[1]) - 2 : int(p[1]) + 3, int(p[0]) - 2 : int(p[0]) + 3, 1] > 100)
    with pytest.raises(ValueError, match="image is"):
        draw_voxels_over(np.zeros((10, 10, 3), np.uint8), cam, grid, ORIGIN, VOXEL)


def test_shadow_pixels_are_flagged_and_nothing_else_changes():
    img = np.full((40, 60, 3), 100, np.uint8)
    labels = np.zeros((40, 60), np.uint8)
    labels[5:15, 5:15] = 2  # SHADOW
    labels[20:30, 30:40] = 1  # FOREGROUND: not tinted
    labels[30:35, 0:10] = 3  # UNKNOWN
    draw_labels(img, labels)
    shadow = np.array(COLOURS["shadow"], float)
    tinted = img[10, 10].astype(float)
    assert np.linalg.norm(tinted - shadow) < np.linalg.norm(np.array([100.0] * 3) - shadow)
    assert np.all(img[labels == 0] == 100)
    assert np.all(img[labels == 1] == 100)
    assert not np.all(img[32, 5] == 100)
    plain = np.full((40, 60, 3), 100, np.uint8)
    draw_labels(plain, labels, unknown=False)
    assert np.all(plain[32, 5] == 100)
    with pytest.raises(ValueError, match="shape"):
        draw_labels(img, labels[:10])


def test_over_views_put_the_views_side_by_side_with_the_names(cams):
    frames = [np.full((c.image_size[1], c.image_size[0], 3), 90, np.uint8) for c in cams]
    grid = np.zeros(SHAPE, np.uint8)
    grid[30:35, 40:45, 0:10] = 1
    out = occupancy_over_views(frames, cams, grid, ORIGIN, VOXEL, labels=[None] * 3)
    assert out.shape == (480, 640 * 3, 3)
    for v, cam in enumerate(cams):
        centre = ORIGIN + (np.array([32, 42, 5]) + 0.5) * VOXEL
        u, vv = cam.project(centre[None])[0]
        assert out[int(vv), int(u) + 640 * v, 2] > 90
    with pytest.raises(ValueError, match="one frame per camera"):
        occupancy_over_views(frames[:2], cams, grid, ORIGIN, VOXEL)


def test_coverage_map_colours_follow_the_fewest_cameras_of_each_band():
    cov = np.full((10, 10, 10), 3, np.uint8)  # 200 mm cube of 20 mm voxels, bands of 100 mm = 5 layers
    origin = np.zeros(3)
    cov[2, 3, 7] = 0  # one voxel no camera sees, in band 1 (z 100-200)
    cov[6, 6, 1] = 1  # one camera only, band 0
    cov[8, 1, 4] = 2  # two cameras, band 0
    pic = coverage_map(cov, origin, 20.0, band_mm=100.0, px_per_mm=1.0)
    assert set(pic.panels) == {"band 0", "band 1"}

    def colours_at(band, i, j):  # the 3 x 3 pixels round the cell's centre (a grid line may cross one)
        x, y = _expected_px(np.array([i + 0.5, j + 0.5, 0.0]) * 20.0, pic.panels[band])
        return {
            tuple(int(c) for c in p) for p in pic.image[int(y) - 1 : int(y) + 2, int(x) - 1 : int(x) + 2].reshape(-1, 3)
        }

    assert COLOURS["cov0"] in colours_at("band 1", 2, 3)
    assert COLOURS["cov0"] not in colours_at("band 0", 2, 3)
    assert COLOURS["cov3"] in colours_at("band 0", 2, 3)
    assert COLOURS["cov1"] in colours_at("band 0", 6, 6)
    assert COLOURS["cov2"] in colours_at("band 0", 8, 1)
    assert colours_at("band 1", 6, 6) & {COLOURS["cov0"], COLOURS["cov1"], COLOURS["cov2"]} == set()
    with pytest.raises(ValueError, match="band_mm"):
        coverage_map(cov, origin, 20.0, band_mm=0.0)


def test_coverage_map_of_the_default_rig_is_red_where_no_camera_sees(cams):
    from assys.occupancy import Occupancy

    occ = Occupancy(cams, (-300.0, -1400.0, 0.0), (2100.0, 1400.0, 2000.0), 40.0)
    pic = coverage_map(occ.coverage, occ.origin_mm, occ.voxel_mm, band_mm=1000.0, cameras=cams)
    cov = occ.coverage
    upper = cov[:, :, 25:50].min(axis=2)  # band 1: z 1000-2000 mm
    blind = np.argwhere(upper == 0)
    seen = np.argwhere(upper >= 3)
    assert len(blind) and len(seen)
    for (i, j), colour in ((blind[0], COLOURS["cov0"]), (seen[len(seen) // 2], COLOURS["cov3"])):
        centre = occ.origin_mm + (np.array([i, j, 30]) + 0.5) * occ.voxel_mm
        xy = _expected_px(centre, pic.panels["band 1"])
        patch = pic.image[int(xy[1]) - 1 : int(xy[1]) + 2, int(xy[0]) - 1 : int(xy[0]) + 2].reshape(-1, 3)
        assert any(tuple(int(c) for c in p) == colour for p in patch)


def test_bad_input_is_refused_with_the_problem_named():
    with pytest.raises(ValueError, match="3D array"):
        occupancy_views(np.zeros((4, 4), np.uint8), ORIGIN, VOXEL)
    with pytest.raises(ValueError, match="origin_mm"):
        occupancy_views(np.zeros((4, 4, 4), np.uint8), (0, 0), VOXEL)
    with pytest.raises(ValueError, match="voxel_mm"):
        occupancy_views(np.zeros((4, 4, 4), np.uint8), ORIGIN, -1.0)
    with pytest.raises(ValueError, match="evidence"):
        occupancy_views(np.zeros((4, 4, 4), np.uint8), ORIGIN, VOXEL, evidence=np.zeros((4, 4, 5), np.uint8))
    with pytest.raises(ValueError, match="assys.Box"):
        occupancy_views(np.zeros((4, 4, 4), np.uint8), ORIGIN, VOXEL, ["not a box"])


def test_png_bytes():
    assert encode_png(np.zeros((4, 4, 3), np.uint8))[:8] == b"\x89PNG\r\n\x1a\n"


def test_assys_reconstruct_writes_the_occupancy_pictures(tmp_path):
    import argparse

    import cv2

    from assys.app.reconstruct import run

    args = argparse.Namespace(rig=None, background=None, images=None, seed=1, out=tmp_path)
    run(args)
    for name in ("views.png", "box3d.png", "occupancy.png", "occupancy_views.png", "coverage.png"):
        assert (tmp_path / name).is_file(), name
    top = cv2.imread(str(tmp_path / "occupancy.png"))
    assert np.count_nonzero(np.all(top == COLOURS["occupied"], axis=2)) > 500  # the obstacle's voxels
    assert np.count_nonzero(np.all(top == COLOURS["box"], axis=2)) > 100  # and its box
    over = cv2.imread(str(tmp_path / "occupancy_views.png"))
    assert over.shape == (480, 3 * 640, 3)
    cov = cv2.imread(str(tmp_path / "coverage.png"))
    assert np.count_nonzero(np.all(cov == COLOURS["cov3"], axis=2)) > 1000


def test_assys_coverage_writes_the_map_and_prints_the_bands(tmp_path, capsys, cams):
    import cv2

    from assys.cli import main
    from assys.occupancy import Occupancy

    out = tmp_path / "cov.png"
    assert (
        main(
            [
                "coverage",
                "--min",
                "-300",
                "-1400",
                "0",
                "--max",
                "2100",
                "1400",
                "2000",
                "--voxel",
                "40",
                "--band",
                "400",
                "--outline",
                "300",
                "-800",
                "1500",
                "800",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > 600
    printed = capsys.readouterr().out
    bands = Occupancy(cams, (-300, -1400, 0), (2100, 1400, 2000), 40.0).coverage_summary(400.0)
    assert len(bands) == 6  # five 400 mm bands and the whole volume
    for b in bands[:-1]:  # every band's "< 2 cameras" figure as the Occupancy computes it
        row = next(
            line for line in printed.splitlines() if line.strip().startswith(f"{b.z_min_mm:.0f}-{b.z_max_mm:.0f}")
        )
        assert row.split()[-1] == f"{100 * b.fraction_below_two:.1f}%"
    assert bands[0].fraction_below_two < bands[-2].fraction_below_two  # blind towards the ceiling
    assert np.count_nonzero(np.all(img == COLOURS["cov0"], axis=2)) > 1000


def test_the_camera_overlay_flags_shadows_and_projects_the_occupied_voxels(cams):
    from types import SimpleNamespace

    from assys.perception.overlay import draw_view

    cam = cams[0]
    w, h = cam.image_size
    labels = np.zeros((h, w), np.uint8)
    labels[50:90, 60:120] = 2  # SHADOW
    grid = np.zeros(SHAPE, np.uint8)
    point = np.array([1110.0, 430.0, 250.0])
    grid[_index(point)] = 1
    occupancy = SimpleNamespace(grid=grid, origin_mm=ORIGIN, voxel_mm=VOXEL, clusters=[])
    view = SimpleNamespace(labels=labels, blobs=[], top_face=None)
    watch = SimpleNamespace(ready=True, views=[view], occupancy=occupancy)
    frame = np.full((h, w, 3), 100, np.uint8)
    plain = draw_view(frame, cams, 0, SimpleNamespace(ready=True, views=[SimpleNamespace(blobs=[], top_face=None)]))
    drawn = draw_view(frame, cams, 0, watch)
    assert np.all(plain[70, 90] == 100)
    assert drawn[70, 90, 0] > 150 and drawn[70, 90, 2] < 100  # cyan tint (BGR: blue and green up, red down)
    u, v = cam.project(point[None])[0]
    assert drawn[int(v), int(u), 2] > 120 and np.all(plain[int(v), int(u)] == 100)
    assert np.all(drawn[300, 400] == plain[300, 400])  # elsewhere nothing changes


def test_hidden_voxels_are_drawn_apart_from_seen_ones_over_the_image(cams):
    cam = cams[0]
    w, h = cam.image_size
    grid = np.zeros(SHAPE, np.uint8)
    evidence = np.zeros(SHAPE, np.uint8)
    seen, hidden = np.array([710.0, 10.0, 510.0]), np.array([1310.0, -490.0, 110.0])
    grid[_index(seen)] = grid[_index(hidden)] = 1
    evidence[_index(seen)] = 3
    img = np.zeros((h, w, 3), np.uint8)
    draw_voxels_over(img, cam, grid, ORIGIN, VOXEL, evidence=evidence, alpha=1.0)
    for point, key in ((seen, "occupied"), (hidden, "hidden")):
        u, v = cam.project(point[None])[0]
        assert _colour_at(img, (u, v)) == COLOURS[key]
    with pytest.raises(ValueError, match="evidence"):
        draw_voxels_over(img, cam, grid, ORIGIN, VOXEL, evidence=evidence[:, :, :5])
