"""``assys coverage``: where the guarded volume is seen by fewer than two cameras (docs/coverage.md).

Builds the occupancy grid of a rig (the simulated cell's by default, or a rig file) over the
guarded volume (the perception defaults, or ``--min`` / ``--max``), prints per height band the
fractions seen by no camera and by one only, and writes the coverage map
(:func:`assys.perception.occupancy_views.coverage_map`). Wiring, so it lives in :mod:`assys.app`:
the default rig comes from the simulator.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add ``coverage`` to the assys CLI."""
    p = subparsers.add_parser(
        "coverage",
        help="map where fewer than two cameras see the guarded volume",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--rig", type=Path, help="rig file (default: the simulated cell's rig)")
    p.add_argument(
        "--min",
        dest="min_mm",
        nargs=3,
        type=float,
        metavar=("X", "Y", "Z"),
        help="guarded volume's minimum corner, world mm (default: the perception default)",
    )
    p.add_argument(
        "--max",
        dest="max_mm",
        nargs=3,
        type=float,
        metavar=("X", "Y", "Z"),
        help="guarded volume's maximum corner, world mm",
    )
    p.add_argument("--voxel", type=float, default=20.0, help="voxel edge, mm (default 20)")
    p.add_argument("--band", type=float, default=400.0, help="height of a band of the map, mm (default 400)")
    p.add_argument(
        "--outline",
        nargs=4,
        type=float,
        metavar=("X0", "Y0", "X1", "Y1"),
        help="also draw this x-y rectangle (e.g. the guarded volume inside a wider map)",
    )
    p.add_argument("--columns", type=int, default=3, help="bands per row of the picture")
    p.add_argument("--out", type=Path, default=Path("out/coverage.png"))
    p.set_defaults(func=run)


def _default_volume():
    from ..perception import PerceptionConfig

    config = PerceptionConfig()
    return tuple(config.guarded_min_mm), tuple(config.guarded_max_mm)


def run(args: argparse.Namespace) -> int:
    import cv2

    from ..geometry import CameraRig
    from ..occupancy import Occupancy
    from ..perception.occupancy_views import coverage_map

    if args.rig:
        rig = CameraRig.load(args.rig)
    else:
        from ..sim import default_rig

        rig = default_rig()
    lo, hi = _default_volume()
    lo = tuple(args.min_mm) if args.min_mm else lo
    hi = tuple(args.max_mm) if args.max_mm else hi
    occ = Occupancy(rig.cameras, lo, hi, args.voxel)
    bands = occ.coverage_summary(args.band)
    whole = bands[-1]
    outline = None if args.outline is None else ((args.outline[0], args.outline[1]), (args.outline[2], args.outline[3]))
    picture = coverage_map(
        occ.coverage,
        occ.origin_mm,
        occ.voxel_mm,
        args.band,
        cameras=rig.cameras,
        columns=args.columns,
        outline_mm=outline,
        title=f"x {lo[0]:g}..{hi[0]:g}, y {lo[1]:g}..{hi[1]:g}, z {lo[2]:g}..{hi[2]:g} mm: "
        f"{100 * whole.fraction_below_two:.1f} % < 2 cameras, "
        f"{100 * whole.fraction_blind:.1f} % none",
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), picture.image):
        raise ValueError(f"cannot write {args.out}")
    print(f"{'band z (mm)':>16}  {'no camera':>9}  {'one only':>9}  {'< 2':>9}")
    for b in bands[:-1]:
        print(
            f"{b.z_min_mm:7.0f}-{b.z_max_mm:<7.0f}  {100 * b.fraction_blind:8.1f}%  {100 * b.fraction_single:8.1f}%  "
            f"{100 * b.fraction_below_two:8.1f}%"
        )
    print(
        f"{'whole volume':>16}  {100 * whole.fraction_blind:8.1f}%  {100 * whole.fraction_single:8.1f}%  "
        f"{100 * whole.fraction_below_two:8.1f}%"
    )
    print(f"coverage map: {args.out}")
    return 0
