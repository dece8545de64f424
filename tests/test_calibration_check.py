"""Calibration check: a bumped camera is found and measured, the others pass, and nothing that
was not looked at counts as a pass. Pictures come as files, as arrays and over HTTP from
virtual AXIS cameras on loopback."""

import cv2
import numpy as np
import pytest
from calibration_scene import CELL_BOARD, ceiling_rig, cell_placements

from assys import Camera, CameraRig
from assys.calibration import check_calibration, find_xcorner, load_references
from assys.calibration.check import grab_url_frames
from assys.cli import main
from assys.sim.checkerboard import render_board
from assys.transforms import pose_from_matrix, rot_x

FIXED_BOARD_POSE = cell_placements()[0]  # a board screwed to a stand in the cell
POINT_CORNERS = [(0, 0), (8, 0), (0, 5), (8, 5), (4, 2), (2, 3), (6, 4)]
BUMP_DEG = 0.5


def _bumped(cam: Camera, degrees: float) -> Camera:
    """The camera knocked about its own x axis; its centre stays where it was."""
    R = rot_x(degrees) @ cam.R
    return Camera(cam.K, cam.dist, R, -R @ cam.center_world, cam.image_size, cam.name)


@pytest.fixture(scope="module")
def scene():
    rig = ceiling_rig()
    moved = {name: (_bumped(rig[name], BUMP_DEG) if name == "cam2" else rig[name]) for name in rig.names}
    pictures = {
        name: render_board(cam, CELL_BOARD, FIXED_BOARD_POSE, blur_sigma_px=0.6, noise_sigma=1.5, rng=k).image
        for k, (name, cam) in enumerate(moved.items())
    }
    return rig, moved, pictures


def _write_refs(path, kind):
    lines = ["threshold_px = 2.0"]
    if kind in ("board", "both"):
        pose = ", ".join(f"{v:.6f}" for v in pose_from_matrix(FIXED_BOARD_POSE))
        lines += ["[[board]]", 'name = "stand"', 'size = "9x6"', "square_mm = 100.0", f"pose = [{pose}]"]
    if kind in ("points", "both"):
        world = CELL_BOARD.corners_world(FIXED_BOARD_POSE)
        for i, j in POINT_CORNERS:
            x, y, z = world[CELL_BOARD.index(i, j)]
            # corners 20 px apart in the image: search less than half of that
            lines += ["[[point]]", f'name = "c{i}_{j}"', f"xyz = [{x:.4f}, {y:.4f}, {z:.4f}]", "search_px = 9"]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("kind", ["board", "points"])
def test_bumped_camera_is_found_and_measured(scene, tmp_path, kind):
    rig, moved, pictures = scene
    refs = load_references(_write_refs(tmp_path / "refs.toml", kind))
    result = check_calibration(rig, pictures, refs)
    assert not result.ok and result.bumped == ["cam2"]
    # The shift the bump causes, from the two camera models (independent of any detection).
    world = CELL_BOARD.corners_world(FIXED_BOARD_POSE)
    expected = np.median(np.linalg.norm(moved["cam2"].project(world) - rig["cam2"].project(world), axis=1))
    assert expected > 4.0
    assert abs(result.cameras["cam2"].median_px - expected) < 0.3
    for name in ("cam1", "cam3"):
        cam = result.cameras[name]
        assert cam.status == "ok" and cam.median_px < 0.3
        assert cam.found == cam.expected == (1 if kind == "board" else len(POINT_CORNERS))
    assert "cam2" in result.verdict and "moved" in result.verdict


def test_cli_check_passes_an_unmoved_rig_and_fails_a_bumped_one(scene, tmp_path, capsys):
    rig, _moved, pictures = scene
    rig_file = tmp_path / "rig.yaml"
    rig.save(rig_file)
    refs = _write_refs(tmp_path / "refs.toml", "both")
    files = {}
    for name, picture in pictures.items():
        files[name] = tmp_path / f"{name}.png"
        cv2.imwrite(str(files[name]), picture)
    args = ["calibrate", "check", "--rig", str(rig_file), "--references", str(refs)]
    images = [f"--image={n}={p}" for n, p in files.items()]
    assert main(args + images) == 3
    out = capsys.readouterr().out
    assert "cam2" in out and "BUMPED" in out
    # Recalibrated: a rig that knows where cam2 now is passes.
    moved_rig = CameraRig({n: (_bumped(rig[n], BUMP_DEG) if n == "cam2" else rig[n]) for n in rig.names})
    moved_rig.save(rig_file)
    assert main(args + images) == 0
    assert "calibration OK for all cameras" in capsys.readouterr().out
    # A camera left out is not a pass.
    assert main(args + images[:2]) == 3
    assert "NO VIEW" in capsys.readouterr().out


def test_camera_that_sees_no_reference_is_not_verified(scene, tmp_path):
    rig, _moved, pictures = scene
    refs = load_references(_write_refs(tmp_path / "refs.toml", "points"))
    covered = dict(pictures)
    covered["cam3"] = np.full_like(pictures["cam3"], 120)  # lens cap on, or the view blocked
    result = check_calibration(rig, covered, refs)
    assert result.cameras["cam3"].status == "NOT VERIFIED" and not result.ok


def test_live_views_over_http(scene, tmp_path):
    from assys.sim.virtual_cameras import VirtualAxisCamera

    rig, moved, pictures = scene
    servers = [
        VirtualAxisCamera(lambda t, img=img: img, fps=10, overlay=False, quality=95, name=name).start()
        for name, img in pictures.items()
    ]
    try:
        urls = {name: server.url() for name, server in zip(pictures, servers)}
        frames = grab_url_frames(urls, timeout_s=5.0)
    finally:
        for server in servers:
            server.stop()
    assert set(frames) == set(pictures)
    refs = load_references(_write_refs(tmp_path / "refs.toml", "board"))
    result = check_calibration(rig, frames, refs)
    assert result.bumped == ["cam2"]


def test_dead_url_is_a_clear_error():
    import socket

    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(ValueError, match="sent no picture within 0.5 s"):
        grab_url_frames({"cam1": f"http://127.0.0.1:{port}/axis-cgi/mjpg/video.cgi"}, timeout_s=0.5)


def test_find_xcorner_exact_on_a_synthetic_corner():
    # A blurred X-corner at a known sub-pixel position, rendered by supersampling.
    truth = np.array([40.3, 31.7])
    ss = 8
    ys, xs = np.mgrid[0 : 64 * ss, 0 : 80 * ss]
    u, v = (xs + 0.5) / ss - 0.5, (ys + 0.5) / ss - 0.5
    high = ((u - truth[0]) * (v - truth[1]) > 0).astype(float)
    img = high.reshape(64, ss, 80, ss).mean(axis=(1, 3)) * 180 + 40
    img = cv2.GaussianBlur(img, (0, 0), 0.8).astype(np.uint8)
    found = find_xcorner(img, truth + [5.0, -4.0], search_px=12)
    assert found is not None and np.linalg.norm(found - truth) < 0.1
    assert find_xcorner(np.full((64, 80), 128, np.uint8), truth, search_px=12) is None


def test_reference_file_errors(tmp_path):
    cases = {
        "empty": ("threshold_px = 2\n", "no \\[\\[point\\]\\] or \\[\\[board\\]\\]"),
        "no xyz": ('[[point]]\nname = "a"\n', "missing 'xyz'"),
        "short xyz": ('[[point]]\nname = "a"\nxyz = [1, 2]\n', "three finite numbers"),
        "bad search": ("[[point]]\nxyz = [1, 2, 3]\nsearch_px = 1000\n", "search_px"),
        "duplicate": ('[[point]]\nname = "a"\nxyz = [1, 2, 3]\n[[point]]\nname = "a"\nxyz = [1, 2, 4]\n', "duplicate"),
        "board size": ('[[board]]\nsize = "9"\nsquare_mm = 10\npose = [0, 0, 0, 0, 0, 0]\n', "<cols>x<rows>"),
        "board pose": ('[[board]]\nsize = "9x6"\nsquare_mm = 10\n', "exactly one of"),
        "threshold": ("threshold_px = -1\n[[point]]\nxyz = [1, 2, 3]\n", "threshold_px must be > 0"),
    }
    for label, (text, message) in cases.items():
        path = tmp_path / f"{label.replace(' ', '_')}.toml"
        path.write_text(text)
        with pytest.raises(ValueError, match=message):
            load_references(path)


def test_check_rejects_wrong_inputs(scene, tmp_path):
    rig, _moved, pictures = scene
    refs = load_references(_write_refs(tmp_path / "refs.toml", "board"))
    with pytest.raises(ValueError, match="cameras the rig does not have: \\['cam9'\\]"):
        check_calibration(rig, {"cam9": pictures["cam1"]}, refs)
    with pytest.raises(ValueError, match="picture of cam1 is 320x240 px"):
        check_calibration(rig, {"cam1": cv2.resize(pictures["cam1"], (320, 240))}, refs)
