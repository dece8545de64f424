"""Extrinsic calibration in the robot base frame on a simulated three-camera ceiling cell:
camera poses and triangulated board corners against the exact truth, and the whole workflow
through ``assys calibrate intrinsics`` + ``extrinsics`` with image files and a placement file."""

import cv2
import numpy as np
import pytest
from calibration_scene import BENCH_BOARD, CELL_BOARD, ceiling_rig, cell_placements

from assys import Camera, CameraRig, triangulate
from assys.calibration import (
    CalibrationError,
    Checkerboard,
    Placement,
    calibrate_extrinsics,
    detect_board,
    load_placements,
)
from assys.cli import main
from assys.sim.checkerboard import intrinsics_board_poses, render_board, render_board_views


def _angle_deg(Ra, Rb):
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra @ Rb.T) - 1) / 2, -1, 1))))


@pytest.fixture(scope="module")
def cell():
    rig = ceiling_rig()
    views = [
        render_board_views(rig, CELL_BOARD, pose, blur_sigma_px=0.6, noise_sigma=1.5, rng=k)
        for k, pose in enumerate(cell_placements())
    ]
    for placement in views:
        assert all(v.all_visible for v in placement.values())  # the scene is built so every camera sees every board
    return rig, views


def _intrinsics_only(rig):
    return {name: Camera(cam.K, cam.dist, image_size=cam.image_size) for name, cam in zip(rig.names, rig.cameras)}


def test_extrinsics_recovered_within_2mm_and_a_tenth_of_a_degree(cell):
    rig, views = cell
    placements = [
        Placement(f"p{k}", pose, {n: v.image for n, v in placement.items()})
        for k, (pose, placement) in enumerate(zip(cell_placements(), views))
    ]
    result = calibrate_extrinsics(_intrinsics_only(rig), CELL_BOARD, placements)
    for name in rig.names:
        est, truth = result.rig[name], rig[name]
        assert np.linalg.norm(est.center_world - truth.center_world) < 2.0, name
        assert _angle_deg(est.R, truth.R) < 0.1, name
        assert result.per_camera[name]["views"] == 4 and result.per_camera[name]["rms_px"] < 0.3
    cons = result.consistency
    assert cons["n_points"] == 4 * CELL_BOARD.n_corners
    assert cons["max_mm"] < 2.0 and cons["rms_mm"] < 1.0


def test_a_single_placement_still_locates_the_cameras(cell):
    rig, views = cell
    placements = [Placement("table", cell_placements()[1], {n: v.image for n, v in views[1].items()})]
    result = calibrate_extrinsics(_intrinsics_only(rig), CELL_BOARD, placements)
    for name in rig.names:
        assert np.linalg.norm(result.rig[name].center_world - rig[name].center_world) < 10.0
        assert _angle_deg(result.rig[name].R, rig[name].R) < 0.3


def test_symmetric_board_is_refused(cell):
    rig, views = cell
    placements = [Placement("p0", cell_placements()[0], {n: v.image for n, v in views[0].items()})]
    with pytest.raises(CalibrationError, match="cols \\+ rows odd"):
        calibrate_extrinsics(_intrinsics_only(rig), Checkerboard(8, 6, 100.0), placements)


def test_camera_without_a_view_is_an_error(cell):
    rig, views = cell
    images = {n: v.image for n, v in views[0].items()}
    images["cam2"] = np.full((480, 640), 100, np.uint8)
    with pytest.raises(CalibrationError, match=r"camera\(s\) \['cam2'\] saw the board in no placement"):
        calibrate_extrinsics(_intrinsics_only(rig), CELL_BOARD, [Placement("p0", cell_placements()[0], images)])


def test_wrong_image_size_is_an_error(cell):
    rig, views = cell
    images = {n: v.image for n, v in views[0].items()}
    images["cam3"] = cv2.resize(images["cam3"], (320, 240))
    with pytest.raises(CalibrationError, match="320x240 px but camera 'cam3' was calibrated at 640x480"):
        calibrate_extrinsics(_intrinsics_only(rig), CELL_BOARD, [Placement("p0", cell_placements()[0], images)])


def _touches(pose, rng, noise_mm=0.15):
    """What a careful TCP touch-up of four board corners reads, mm."""
    ij = [(0, 0), (8, 0), (0, 5), (8, 5)]
    world = CELL_BOARD.corners_world(pose)[[CELL_BOARD.index(i, j) for i, j in ij]]
    world = world + rng.normal(0.0, noise_mm, world.shape)
    return [[i, j, *map(float, p)] for (i, j), p in zip(ij, world)]


def _toml_rows(rows):
    return (
        "["
        + ", ".join("[" + ", ".join(f"{v:.4f}" if isinstance(v, float) else str(v) for v in r) + "]" for r in rows)
        + "]"
    )


def test_whole_workflow_through_the_cli(cell, tmp_path, capsys):
    rig, views = cell
    # 1. lens calibration of every camera at the bench, before it goes up to the ceiling.
    lens = {}
    for index, name in enumerate(rig.names):
        bench_cam = Camera(rig[name].K, rig[name].dist, image_size=rig[name].image_size)
        bench = tmp_path / f"bench_{name}"
        bench.mkdir()
        for k, pose in enumerate(intrinsics_board_poses(bench_cam, BENCH_BOARD, 8, rng=21 + index)):
            view = render_board(bench_cam, BENCH_BOARD, pose, blur_sigma_px=0.6, noise_sigma=1.5, rng=100 + k)
            cv2.imwrite(str(bench / f"b{k:02d}.png"), view.image)
        lens[name] = tmp_path / f"{name}_lens.yaml"
        assert (
            main(
                [
                    "calibrate",
                    "intrinsics",
                    "--images",
                    str(bench / "*.png"),
                    "--board",
                    "9x6",
                    "--square-mm",
                    "30",
                    "-o",
                    str(lens[name]),
                    "-q",
                ]
            )
            == 0
        )
    # 2. boards in the cell, poses from touched corners, one picture per camera and placement.
    rng = np.random.default_rng(5)
    lines = []
    for k, (pose, placement) in enumerate(zip(cell_placements(), views)):
        lines += [
            "[[placement]]",
            f'name = "p{k}"',
            f"touched = {_toml_rows(_touches(pose, rng))}",
            "[placement.images]",
        ]
        for name, view in placement.items():
            cv2.imwrite(str(tmp_path / f"p{k}_{name}.png"), view.image)
            lines.append(f'{name} = "p{k}_{name}.png"')
    (tmp_path / "placements.toml").write_text("\n".join(lines) + "\n")
    out = tmp_path / "rig.yaml"
    code = main(
        [
            "calibrate",
            "extrinsics",
            *[f"--camera={n}={lens[n]}" for n in rig.names],
            "--placements",
            str(tmp_path / "placements.toml"),
            "--board",
            "9x6",
            "--square-mm",
            "100",
            "-o",
            str(out),
            "-q",
        ]
    )
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert "consistency" in printed.out and (tmp_path / "rig.report.md").is_file()
    solved = CameraRig.load(out)
    assert solved.names == ["cam1", "cam2", "cam3"]
    # 3. the rig file reconstructs the cell: board corners triangulated within 2 mm of the truth,
    #    from pictures the calibration never saw (a fresh board pose).
    fresh = cell_placements()[2].copy()
    fresh[:3, 3] += [-120.0, 180.0, 60.0]
    pixels = []
    for name in solved.names:
        view = render_board(rig[name], CELL_BOARD, fresh, blur_sigma_px=0.6, noise_sigma=1.5, rng=77)
        pixels.append(detect_board(view.image, CELL_BOARD).corners)
    points = triangulate(solved.cameras, pixels).points
    errors = np.linalg.norm(points - CELL_BOARD.corners_world(fresh), axis=1)
    assert errors.max() < 2.0, errors.max()
    # 4. and with intrinsics that were themselves calibrated, the poses still meet 2 mm / 0.1 deg.
    for name in solved.names:
        assert np.linalg.norm(solved[name].center_world - rig[name].center_world) < 2.0, name
        assert _angle_deg(solved[name].R, rig[name].R) < 0.1, name


def test_placement_file_errors(tmp_path):
    image = tmp_path / "a.png"
    cv2.imwrite(str(image), np.zeros((10, 10), np.uint8))
    cases = {
        "no placements": ("x = 1\n", r"no \[\[placement\]\]"),
        "both": (
            '[[placement]]\npose = [0, 0, 0, 0, 0, 0]\ntouched = [[0, 0, 0, 0, 0]]\n[placement.images]\ncam1 = "a.png"\n',
            "exactly one of",
        ),
        "bad pose": ('[[placement]]\npose = [0, 0, 0]\n[placement.images]\ncam1 = "a.png"\n', "bad 'pose'"),
        "missing image": (
            '[[placement]]\npose = [0, 0, 0, 0, 0, 0]\n[placement.images]\ncam1 = "nope.png"\n',
            "not found",
        ),
        "bad toml": ("[[placement]\n", "not valid TOML"),
        "bad touch": (
            "[[placement]]\ntouched = [[0, 0, 0, 0, 0], [8, 0, 800, 0, 0], [0, 5, 0, 530, 0]]\n"
            '[placement.images]\ncam1 = "a.png"\n',
            "do not fit a flat",
        ),
    }
    for label, (text, message) in cases.items():
        path = tmp_path / f"{label.replace(' ', '_')}.toml"
        path.write_text(text)
        with pytest.raises(ValueError, match=message):
            load_placements(path, CELL_BOARD)


def test_cli_malformed_camera_file(tmp_path, capsys):
    bad = tmp_path / "cam1.yaml"
    bad.write_text("this is not FileStorage YAML\n")
    (tmp_path / "placements.toml").write_text("")
    code = main(
        [
            "calibrate",
            "extrinsics",
            f"--camera=cam1={bad}",
            "--placements",
            str(tmp_path / "placements.toml"),
            "--board",
            "9x6",
            "--square-mm",
            "100",
            "-o",
            str(tmp_path / "rig.yaml"),
            "-q",
        ]
    )
    assert code == 1 and "cannot be read as an OpenCV YAML file" in capsys.readouterr().err
    assert not (tmp_path / "rig.yaml").exists()
