"""``assys run --config cell.toml`` and ``assys replay FOLDER``: the supervisor from the command line.

Owns the two subcommands: ``run`` wires the real cameras and controller described by a cell
TOML file (:mod:`assys.run_config`) into the supervisor and runs it until Ctrl-C or
``--duration``; ``replay`` serves a recorded session through virtual AXIS cameras (the same
HTTP path as live cameras) and runs the supervisor on it with the virtual controller standing in
for the robot. Both print a status line, the transitions and the timings.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help="run assys on a real cell described by a TOML file",
                              description="Run the supervisor against the cameras and the robot controller of "
                                          "a cell TOML file (see docs/cell.example.toml).")
    p.add_argument("--config", type=Path, required=True, help="cell TOML file")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    p.add_argument("--check", action="store_true", help="only validate the file and print what it describes")
    p.add_argument("--web", action="store_true", help="serve the dashboard")
    p.add_argument("--web-host", default="127.0.0.1", help="dashboard address (not loopback: needs --web-token)")
    p.add_argument("--web-port", type=int, default=8080)
    p.add_argument("--web-token", default=None, help="dashboard access token (required off loopback)")
    p.set_defaults(func=_run)

    r = subparsers.add_parser("replay", help="run the pipeline on a recorded camera session",
                              description="Serve a recording (assys record-cameras) through virtual cameras and "
                                          "run the supervisor on it, the virtual controller standing in for the robot.")
    r.add_argument("folder", type=Path, help="recording folder (index.csv, session.json, one folder per camera)")
    r.add_argument("--calibration", type=Path, default=None,
                   help="rig calibration YAML (default: the simulated cell's rig)")
    r.add_argument("--log", type=Path, default=None, help="JSON-lines event log")
    r.set_defaults(func=_replay)


def _print_transitions(supervisor, seen: int) -> int:
    events = supervisor.log.recent()
    for event in events[max(0, len(events) - (len(supervisor.visited) - seen)):]:
        print(f"  {event['from']} -> {event['to']}: {event['reason']}", flush=True)
    return len(supervisor.visited)


def _loop(supervisor, duration_s) -> None:
    t0 = time.monotonic()
    seen = 1
    last = 0.0
    while duration_s is None or time.monotonic() - t0 < duration_s:
        time.sleep(0.1)
        if len(supervisor.visited) != seen:
            seen = _print_transitions(supervisor, seen)
        if time.monotonic() - last >= 1.0:
            snap = supervisor.snapshot()
            fps = "/".join(f"{c['fps']:.0f}" for c in snap["cameras"])
            print(f"[{time.monotonic() - t0:6.1f} s] {snap['state']:<11} fps {fps} set#{snap['frame_seq']} "
                  f"{snap['reason'][:90]}", flush=True)
            last = time.monotonic()


def _print_timings(supervisor) -> None:
    from .timings import TABLE_ROWS

    print("timings (median / max ms):")
    for table, row, name, chapter, _ in TABLE_ROWS:
        values = supervisor.timings.values(name)
        if values:
            print(f"  {table:<10} {row:<58} {sorted(values)[len(values) // 2]:8.2f} / {max(values):8.2f}"
                  f"   chapter {'-' if chapter is None else f'{chapter:.0f}'}")


def _run(args: argparse.Namespace) -> int:
    from ..run_config import ConfigError, build_supervisor, load_cell_config

    try:
        cell = load_cell_config(args.config)
    except ConfigError as exc:
        print(f"assys run: error: {exc}", file=sys.stderr)
        return 1
    if args.check:
        print(f"{args.config}: valid. cameras {', '.join(cell.camera_names)}; calibration {cell.calibration}; "
              f"robot {cell.protocol}://{cell.robot_host}:{cell.robot_port}; regular program "
              f"{len(cell.regular_program)} poses; tool {cell.tool_length_mm:.0f} x {cell.tool_radius_mm:.0f} mm")
        return 0
    try:
        supervisor = build_supervisor(cell)
    except ConfigError as exc:
        print(f"assys run: error: {exc}", file=sys.stderr)
        return 1
    server = None
    try:
        supervisor.start()
        if args.web:
            from ..web import DashboardServer

            server = DashboardServer(supervisor, host=args.web_host, port=args.web_port, token=args.web_token)
            print(f"dashboard: {server.start()}", flush=True)
        _loop(supervisor, args.duration)
    except KeyboardInterrupt:
        print("interrupted: holding the robot", file=sys.stderr)
    finally:
        if server is not None:
            server.stop()
        supervisor.stop()
    _print_timings(supervisor)
    return 0


def _replay(args: argparse.Namespace) -> int:
    from ..cameras import MjpegCamera, SyncedRig
    from ..cameras.recording import Recording, RecordingError, serve_recording
    from ..geometry import CameraRig
    from ..robot import AssysLink
    from ..sim.virtual_controller import VirtualController
    from .core import Supervisor, SupervisorConfig

    try:
        recording = Recording(args.folder)
        if args.calibration is not None:
            calibration = CameraRig.load(args.calibration)
        else:
            from ..sim import default_rig

            calibration = default_rig()
    except (RecordingError, ValueError) as exc:
        print(f"assys replay: error: {exc}", file=sys.stderr)
        return 1
    if len(calibration) != len(recording.cameras):
        print(f"assys replay: error: the recording has {len(recording.cameras)} cameras, the calibration "
              f"{len(calibration)}", file=sys.stderr)
        return 1
    period = recording.period_s
    duration = recording.duration_s + 1.0  # recorded timing, gaps included
    cameras = serve_recording(args.folder, loop=False)
    controller = VirtualController(port=0, rmi_port=None)
    ports = controller.start()
    try:
        streams = [MjpegCamera(c.url("mjpg"), name=name, timeout_s=1.0)
                   for c, name in zip(cameras, recording.cameras)]
        rig = SyncedRig(streams, sync_tolerance_s=0.6 * period, max_age_s=3.0 * period)
        supervisor = Supervisor(rig, calibration, AssysLink(port=ports["assys"]), controller.regular_program,
                                config=SupervisorConfig(frame_timeout_s=3.0 * period), log_path=args.log)
        print(f"replaying {len(recording)} sets of {', '.join(recording.cameras)} at {1 / period:.1f} fps "
              f"({duration:.0f} s)", flush=True)
        supervisor.start()
        try:
            _loop(supervisor, duration)
        finally:
            supervisor.stop()
    finally:
        for camera in cameras:
            camera.stop()
        controller.stop()
    print("states: " + " -> ".join(supervisor.visited))
    _print_timings(supervisor)
    return 0
