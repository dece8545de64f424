"""Robot link timings, the chapter's Table 2 measured on loopback for both protocols.

Runs the virtual controller in-process and times, for ASSYS/1 (KAREL server protocol) and RMI:
connect (TCP + handshake), connect + read pose + close (what the chapter's Client.pl did),
read pose, send a 10-point path, and the hold (command acknowledged, robot stopped, stopping
distance). Baseline measured in the same run: a bare TCP line round trip on loopback.
Prints medians and upper bounds (max, as the chapter reports upper bounds) in milliseconds.

    .venv/bin/python bench/bench_robot.py [--repeats 20]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import threading
import time

import numpy as np

from assys.robot import AssysLink, EventKind, RmiLink, UnreachableError
from assys.robot.rmi_protocol import encode_packet
from assys.sim.motion import segment_length_mm
from assys.sim.virtual_controller import DEFAULT_REGULAR_PROGRAM, VirtualController
from assys.transforms import interpolate_pose

SPEED_MM_S = 600.0
DECEL_MM_S2 = 5000.0

# Chapter section 6.2, Table 2: upper bounds in ms; "<4" = below the 4 ms KAREL timer step.
CHAPTER = {
    "connect": "<4 (MSG_CONNECT / msconnect)",
    "connect+read pose+close": "160 (perl Client.pl)",
    "read pose": "<4 (WRITE ComFile(tcp_x), per coordinate)",
    "send 10-point path": "240 (READ 110 bytes)",
    "hold: command acknowledged": "n/a",
    "hold: robot stopped": "n/a",
}


def echo_baseline(repeats: int) -> list:
    """Round trip of one short line through a bare loopback TCP echo server, ms."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)

    def serve():
        conn, _ = server.accept()
        with conn:
            while True:
                data = conn.recv(4096)
                if not data:
                    return
                conn.sendall(data)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    client = socket.create_connection(server.getsockname())
    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        client.sendall(b"1 POSE\n")
        client.recv(4096)
        times.append((time.perf_counter() - started) * 1000)
    client.close()
    thread.join(1)
    server.close()
    return times


def make_link(kind: str, vc: VirtualController):
    if kind == "ASSYS/1":
        return AssysLink(port=vc.ports["assys"])
    return RmiLink(port=vc.ports["rmi"], regular_program=DEFAULT_REGULAR_PROGRAM, regular_speed_mm_s=SPEED_MM_S)


def hold_ack(link) -> None:
    """Send only the stop command and wait for its acknowledgement (not for standstill)."""
    if isinstance(link, AssysLink):
        link._request("HOLD")
    else:
        link._command("FRC_Pause")


def measure(kind: str, repeats: int) -> dict:
    vc = VirtualController(regular_speed_mm_s=SPEED_MM_S, hold_decel_mm_s2=DECEL_MM_S2)
    vc.start()
    results = {name: [] for name in CHAPTER}
    distances = []
    try:
        for _ in range(repeats):
            link = make_link(kind, vc)
            started = time.perf_counter()
            link.connect()
            results["connect"].append((time.perf_counter() - started) * 1000)
            link.read_pose()
            link.close()
            started = time.perf_counter()
            link.connect()
            link.read_pose()
            link.close()
            results["connect+read pose+close"].append((time.perf_counter() - started) * 1000)
        link = make_link(kind, vc)
        link.connect()
        for _ in range(repeats):
            started = time.perf_counter()
            link.read_pose()
            results["read pose"].append((time.perf_counter() - started) * 1000)
        path = np.array([[800.0, -300.0 + 20.0 * i, 450.0, 180.0, 0.0, 0.0] for i in range(10)])
        for _ in range(repeats):
            link.hold()
            started = time.perf_counter()
            link.send_path(path, 1000.0)
            results["send 10-point path"].append((time.perf_counter() - started) * 1000)
            while link.events.get(timeout=10).kind != EventKind.PATH_DONE:
                pass
        for round_ in range(repeats * 2):
            link.resume_regular()
            deadline = time.monotonic() + 5
            while vc.speed_mm_s < SPEED_MM_S - 1e-6 and time.monotonic() < deadline:
                time.sleep(0.002)
            before = vc.tcp_pose()
            started = time.perf_counter()
            if round_ % 2 == 0:
                hold_ack(link)
                results["hold: command acknowledged"].append((time.perf_counter() - started) * 1000)
                link.hold()  # finish the stop the normal way before the next round
            else:
                stopped = link.hold()
                results["hold: robot stopped"].append((time.perf_counter() - started) * 1000)
                distances.append(float(np.linalg.norm(stopped[:3] - before[:3])))
        link.close()
    finally:
        vc.stop()
    results["_stop_distance_mm"] = distances
    return results


def line_check(repeats: int) -> tuple:
    """1 m straight-line check: the controller's bounded sampling vs plain IK every 20 mm, ms."""
    vc = VirtualController(port=None, rmi_port=None)
    start, end = np.array([800.0, -500.0, 400.0, 180.0, 0.0, 0.0]), np.array([800.0, 500.0, 400.0, 180.0, 0.0, 0.0])
    joints = vc.kinematics.inverse(start, seed_deg=[0.0, 0.0, 0.0, 0.0, -90.0, 0.0])

    def every_20_mm():
        steps = int(np.ceil(segment_length_mm(start, end) / 20.0))
        q = joints
        for i in range(1, steps + 1):
            try:
                q = vc.kinematics.inverse(interpolate_pose(start, end, i / steps), seed_deg=q)
            except UnreachableError:
                return

    def timed(function):
        values = []
        for _ in range(repeats):
            started = time.perf_counter()
            function()
            values.append((time.perf_counter() - started) * 1000)
        return values

    return timed(lambda: vc.arm.line_problem(start, joints, end)), timed(every_20_mm)


def status_under_load(repeats: int) -> list:
    """FRC_GetStatus round trips (ms) while 8 x 1 m FRC_LinearMotion instructions are being checked."""
    vc = VirtualController()
    vc.start()
    times = []
    try:
        for _ in range(max(1, repeats // 5)):
            with socket.create_connection(("127.0.0.1", vc.ports["rmi"]), timeout=2.0) as first:
                first.sendall(b'{"Communication":"FRC_Connect"}\r\n')
                first.recv(4096)
            sock = socket.create_connection(("127.0.0.1", vc.ports["rmi_session"]), timeout=3.0)
            buffer = b""

            def reply(name):
                nonlocal buffer
                while True:
                    while b"\r\n" not in buffer:
                        buffer += sock.recv(65536)
                    line, buffer = buffer.split(b"\r\n", 1)
                    if f'"Command":"{name}"'.encode() in line:
                        return line

            sock.sendall(encode_packet({"Command": "FRC_Initialize"}))
            reply("FRC_Initialize")
            for seq in range(1, 9):
                sock.sendall(
                    encode_packet(
                        {
                            "Instruction": "FRC_LinearMotion",
                            "SequenceID": seq,
                            "Configuration": {
                                "UToolNumber": 1,
                                "UFrameNumber": 0,
                                "Front": 1,
                                "Up": 1,
                                "Left": 0,
                                "Flip": 0,
                                "Turn4": 0,
                                "Turn5": 0,
                                "Turn6": 0,
                            },
                            "Position": {
                                "X": 800.0,
                                "Y": 500.0 if seq % 2 else -500.0,
                                "Z": 400.0,
                                "W": 180.0,
                                "P": 0.0,
                                "R": 0.0,
                            },
                            "SpeedType": "mmSec",
                            "Speed": 50,
                            "TermType": "CNT",
                            "TermValue": 100,
                        }
                    )
                )
            for _ in range(10):
                started = time.perf_counter()
                sock.sendall(encode_packet({"Command": "FRC_GetStatus"}))
                reply("FRC_GetStatus")
                times.append((time.perf_counter() - started) * 1000)
                time.sleep(0.005)
            sock.sendall(encode_packet({"Command": "FRC_Abort"}))
            reply("FRC_Abort")
            sock.close()
            time.sleep(0.05)
    finally:
        vc.stop()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    baseline = statistics.median(echo_baseline(200))
    print(f"baseline: bare loopback TCP line round trip, median {baseline:.3f} ms")
    print(
        f"hold from {SPEED_MM_S:.0f} mm/s at {DECEL_MM_S2:.0f} mm/s^2: ideal stop "
        f"{SPEED_MM_S / DECEL_MM_S2 * 1000:.0f} ms over {SPEED_MM_S**2 / (2 * DECEL_MM_S2):.1f} mm"
    )
    for kind in ("ASSYS/1", "RMI"):
        results = measure(kind, args.repeats)
        print(f"\n{kind} (n = {args.repeats} each)")
        print(f"{'action':30s} {'median ms':>10s} {'max ms':>8s} {'x baseline':>10s}   chapter upper bound ms")
        for name, chapter in CHAPTER.items():
            values = results[name]
            median = statistics.median(values)
            print(f"{name:30s} {median:10.2f} {max(values):8.2f} {median / baseline:10.1f}   {chapter}")
        d = results["_stop_distance_mm"]
        print(f"{'hold: stopping distance mm':30s} {statistics.median(d):10.1f} {max(d):8.1f}")
    bounded, plain = line_check(args.repeats)
    print(
        f"\n1 m line check: bounded sampling median {statistics.median(bounded):.2f} ms (max {max(bounded):.2f}); "
        f"IK every 20 mm median {statistics.median(plain):.2f} ms; ratio {statistics.median(plain) / statistics.median(bounded):.1f}x"
    )
    loaded = status_under_load(args.repeats)
    print(
        f"RMI FRC_GetStatus while 8 x 1 m instructions are checked: median {statistics.median(loaded):.2f} ms, "
        f"max {max(loaded):.2f} ms (n = {len(loaded)}; x baseline {statistics.median(loaded) / baseline:.1f})"
    )


if __name__ == "__main__":
    main()
