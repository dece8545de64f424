"""``assys calibrate intrinsics|extrinsics|check``: the calibration workflow on the command line.

Owns argument parsing and the exit codes; the work is done by :mod:`assys.calibration`.
Exit codes: 0 success (check: every camera verified), 1 bad input or a calibration that cannot
be done (message on stderr, nothing written), 3 check failed (a camera bumped or unverified).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_CHECK_FAILED = 3


def _named_values(values, what: str) -> dict:
    """``['cam1=a.yaml', 'cam2=b.yaml']`` to ``{'cam1': 'a.yaml', ...}``."""
    out = {}
    for item in values or []:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise ValueError(f"{what} must be NAME=VALUE, got {item!r}")
        if name in out:
            raise ValueError(f"{what}: camera {name!r} given twice")
        out[name] = value
    return out


def _load(loader, path, what: str):
    """``Camera.load`` / ``CameraRig.load`` with every parse failure turned into a message.

    OpenCV 5's FileStorage raises ``SystemError`` (not ``cv2.error``) on malformed YAML.
    """
    try:
        return loader(path)
    except (ValueError, OSError):
        raise
    except Exception as exc:  # noqa: BLE001 - any parser failure is bad input here
        detail = str(exc.__cause__ or exc).strip().splitlines()[-1]
        raise ValueError(f"{what} {path} cannot be read as an OpenCV YAML file ({detail})") from None


def _board(args):
    from .board import Checkerboard

    return Checkerboard.from_text(args.board, args.square_mm)


def _sidecar(output: Path, suffix: str) -> Path:
    return output.with_name(output.stem + suffix)


def run_intrinsics(args) -> int:
    from ._io import OutputSet
    from .intrinsics import calibrate_intrinsics_from_files
    from .report import intrinsics_json, intrinsics_report, residual_picture

    board = _board(args)
    output = Path(args.output)
    result = calibrate_intrinsics_from_files(
        args.images,
        board,
        subpix_window=args.subpix_window,
        progress=not args.quiet,
        min_views=args.min_views,
        fix_k3=args.fix_k3,
    )
    for rejected in result.rejected:
        print(f"rejected {rejected.source}: {rejected.reason}", file=sys.stderr)
    camera = result.camera
    if args.name:
        camera.name = args.name
    with OutputSet() as outputs:
        outputs.write_with(output, camera.save)
        outputs.write_text(_sidecar(output, ".report.md"), intrinsics_report(result))
        outputs.write_text(_sidecar(output, ".report.json"), intrinsics_json(result))
        outputs.write_image(_sidecar(output, ".residuals.png"), residual_picture(result))
    print(result.summary())
    print(f"wrote {output} (+ .report.md, .report.json, .residuals.png)")
    return 0


def run_extrinsics(args) -> int:
    from ..geometry import Camera
    from ._io import OutputSet
    from .extrinsics import calibrate_extrinsics, load_placements
    from .report import extrinsics_report

    board = _board(args)
    files = _named_values(args.camera, "--camera")
    if not files:
        raise ValueError("give each camera's intrinsics with --camera NAME=cam.yaml")
    intrinsics = {}
    for name, path in files.items():
        if not name.isidentifier():
            raise ValueError(f"camera name {name!r} must be an identifier (letters, digits, _)")
        intrinsics[name] = _load(Camera.load, path, "camera file")
    placements = load_placements(args.placements, board, max_touch_rms_mm=args.max_touch_rms_mm)
    result = calibrate_extrinsics(
        intrinsics, board, placements, subpix_window=args.subpix_window, progress=not args.quiet
    )
    output = Path(args.output)
    with OutputSet() as outputs:
        outputs.write_with(output, result.rig.save)
        outputs.write_text(_sidecar(output, ".report.md"), extrinsics_report(result))
    print(result.summary())
    print(f"wrote {output} (+ .report.md)")
    return 0


def run_check(args) -> int:
    from ..geometry import CameraRig
    from .check import check_calibration, grab_url_frames, load_references
    from .report import check_report

    rig = _load(CameraRig.load, args.rig, "rig file")
    refs = load_references(args.references)
    images = _named_values(args.image, "--image")
    urls = _named_values(args.url, "--url")
    both = sorted(set(images) & set(urls))
    if both:
        raise ValueError(f"camera(s) {both} given both --image and --url")
    if not images and not urls:
        raise ValueError("give the pictures to check with --image NAME=file and/or --url NAME=http://...")
    pictures = dict(images)
    if urls:
        pictures.update(grab_url_frames(urls, args.username, args.password, args.timeout_s))
    result = check_calibration(rig, pictures, refs, threshold_px=args.threshold_px, subpix_window=args.subpix_window)
    print(check_report(result), end="")
    return 0 if result.ok else EXIT_CHECK_FAILED


def register(subparsers) -> None:
    """Add ``calibrate`` with its ``intrinsics``, ``extrinsics`` and ``check`` subcommands."""
    calibrate = subparsers.add_parser(
        "calibrate",
        help="calibrate the cameras and check their calibration",
        description="Camera calibration workflow (docs/calibration.md).",
    )
    steps = calibrate.add_subparsers(dest="step", metavar="STEP")
    calibrate.set_defaults(func=lambda args: (calibrate.print_help(), 2)[1])

    def board_options(parser, required=True):
        parser.add_argument("--board", required=required, help="inner corners COLSxROWS, e.g. 9x6")
        parser.add_argument("--square-mm", type=float, required=required, help="square side, mm")
        parser.add_argument(
            "--subpix-window",
            type=int,
            default=5,
            help="half size of the sub-pixel corner window, px (default 5 = 11x11)",
        )
        parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    intr = steps.add_parser("intrinsics", help="lens calibration of one camera from checkerboard pictures")
    intr.add_argument(
        "--images",
        nargs="+",
        required=True,
        metavar="PATTERN",
        help="image files or quoted patterns, e.g. 'cam1/*.jpg'",
    )
    board_options(intr)
    intr.add_argument("-o", "--output", required=True, help="camera file to write (YAML); the report goes beside it")
    intr.add_argument("--name", help="camera name stored in the file")
    intr.add_argument("--min-views", type=int, default=5, help="fewest usable views (default 5)")
    intr.add_argument("--fix-k3", action="store_true", help="keep k3 = 0 (little distortion or few views)")
    intr.set_defaults(func=run_intrinsics)

    extr = steps.add_parser("extrinsics", help="camera poses in the robot base frame from boards at known poses")
    extr.add_argument(
        "--camera",
        action="append",
        required=True,
        metavar="NAME=FILE",
        help="intrinsics of one camera (repeat per camera)",
    )
    extr.add_argument("--placements", required=True, help="placement file (TOML): board poses and pictures")
    board_options(extr)
    extr.add_argument(
        "--max-touch-rms-mm",
        type=float,
        default=2.0,
        help="largest RMS misfit of touched corners accepted, mm (default 2)",
    )
    extr.add_argument("-o", "--output", required=True, help="rig file to write (YAML)")
    extr.set_defaults(func=run_extrinsics)

    chk = steps.add_parser("check", help="has a camera been bumped? compare fixed references with the calibration")
    chk.add_argument("--rig", required=True, help="rig file (YAML) to check")
    chk.add_argument("--references", required=True, help="reference file (TOML)")
    chk.add_argument("--image", action="append", metavar="NAME=FILE", help="recorded picture of one camera")
    chk.add_argument("--url", action="append", metavar="NAME=URL", help="live motion-JPEG URL of one camera")
    chk.add_argument("--username", help="camera user (live views)")
    chk.add_argument("--password", help="camera password (live views)")
    chk.add_argument("--timeout-s", type=float, default=5.0, help="wait for a live picture, s (default 5)")
    chk.add_argument("--threshold-px", type=float, help="median offset above which a camera is bumped (default 2)")
    chk.add_argument("--subpix-window", type=int, default=5, help="sub-pixel window half size for boards, px")
    chk.set_defaults(func=run_check)


def main(argv=None) -> int:
    """Run ``assys calibrate ...`` on its own (same behaviour as through ``assys``)."""
    parser = argparse.ArgumentParser(prog="assys")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as exc:
        print(f"assys calibrate: error: {exc}", file=sys.stderr)
        return 1
