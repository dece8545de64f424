"""Command-line fixtures.

- ``assys virtual-robot --port 6000 --rmi-port 16001``: the virtual Arc Mate 100iB controller
  (:mod:`assys.sim.virtual_controller`) serving ASSYS/1 and FANUC RMI until interrupted.
"""

from __future__ import annotations

import argparse
import time

__all__ = ["register"]


def register(subparsers) -> None:
    """Add the fixtures' subcommands to the assys CLI."""
    _register_virtual_robot(subparsers)


def _poses(text: str):
    """A regular program from JSON text or a JSON file: a list of [x, y, z, W, P, R] (mm, deg)."""
    import json

    import numpy as np

    source = text
    if not text.lstrip().startswith("["):
        with open(text, encoding="utf-8") as handle:
            source = handle.read()
    try:
        poses = np.asarray(json.loads(source), dtype=float)
    except (json.JSONDecodeError, TypeError, ValueError) as error:
        raise argparse.ArgumentTypeError(f"program must be a JSON list of [x, y, z, W, P, R]: {error}") from None
    if poses.ndim != 2 or poses.shape[1] != 6:
        raise argparse.ArgumentTypeError(f"program must have shape (K, 6), got {poses.shape}")
    return poses


def _tool(text: str):
    import numpy as np

    values = np.asarray([float(v) for v in text.split(",")])
    if values.shape != (6,):
        raise argparse.ArgumentTypeError("tool must be x,y,z,W,P,R (mm, deg) in the flange frame")
    return values


def _register_virtual_robot(subparsers) -> None:
    """Add ``virtual-robot``: the simulated controller (ASSYS/1 and RMI) until interrupted."""
    from .virtual_arm import DEFAULT_REGULAR_PROGRAM

    parser = subparsers.add_parser(
        "virtual-robot", help="serve a simulated Arc Mate 100iB controller (ASSYS/1 and FANUC RMI)",
        description="Simulated FANUC controller on loopback: the assys KAREL-server protocol on --port, RMI on "
                    "--rmi-port (session port = next free one, announced in the FRC_Connect reply).")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=6000, help="ASSYS/1 port (default 6000, 0 = ephemeral)")
    parser.add_argument("--rmi-port", type=int, default=16001, help="RMI connect port (default 16001)")
    program = parser.add_argument_group("program")
    program.add_argument("--program", type=_poses, default=DEFAULT_REGULAR_PROGRAM,
                         help="regular program: JSON list of [x,y,z,W,P,R] poses or a file holding one")
    program.add_argument("--speed", type=float, default=250.0, help="regular program TCP speed, mm/s")
    program.add_argument("--tool", type=_tool, default=None, help="flange_from_tool x,y,z,W,P,R (default 0,0,100,0,0,0)")
    program.add_argument("--start-running", action="store_true", help="run the regular program before any PC connects")
    program.add_argument("--heartbeat-timeout", type=float, default=0.5, help="hold after this much PC silence, s")
    program.add_argument("--accel", type=float, default=2000.0, help="move acceleration, mm/s^2")
    program.add_argument("--hold-decel", type=float, default=5000.0, help="hold deceleration, mm/s^2")
    faults = parser.add_argument_group("fault injection")
    faults.add_argument("--fault-delay", type=float, default=0.0, help="delay every reply by this many s")
    faults.add_argument("--fault-garbage", action="store_true", help="send a garbage line before every reply")
    faults.add_argument("--fault-drop-after", type=float, default=0.0,
                        help="drop every session this many s after start (0 = never)")
    parser.set_defaults(func=_virtual_robot)


def _virtual_robot(args) -> int:
    from ..robot.kinematics import ArmKinematics
    from .virtual_controller import FaultInjection, VirtualController

    kinematics = ArmKinematics() if args.tool is None else ArmKinematics(flange_from_tool_pose=args.tool)
    controller = VirtualController(
        host=args.host, port=args.port, rmi_port=args.rmi_port, regular_program=args.program,
        regular_speed_mm_s=args.speed, kinematics=kinematics, heartbeat_timeout_s=args.heartbeat_timeout,
        accel_mm_s2=args.accel, hold_decel_mm_s2=args.hold_decel, start_running=args.start_running,
        faults=FaultInjection(reply_delay_s=args.fault_delay, garbage_before_reply=args.fault_garbage))
    ports = controller.start()
    print(f"virtual robot on {args.host}: assys {ports.get('assys')}, RMI {ports.get('rmi')} "
          f"(session {ports.get('rmi_session')}); Ctrl-C to stop", flush=True)
    started = time.monotonic()
    dropped = False
    try:
        while True:
            time.sleep(0.2)
            if args.fault_drop_after > 0 and not dropped and time.monotonic() - started > args.fault_drop_after:
                controller.drop_link()
                dropped = True
    finally:
        controller.stop()
    return 0

