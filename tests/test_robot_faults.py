"""Faults end in a hold: refused RMI points, controller-sent RMI faults, crashed threads, load."""

import json
import threading
import time

import numpy as np
import pytest
from conftest import wait_for

from assys.robot import AssysLink, EventKind, RmiLink, RobotState
from assys.robot.rmi_protocol import encode_packet
from assys.sim.virtual_controller import DEFAULT_REGULAR_PROGRAM, VirtualController

SPEED = 600.0


@pytest.fixture
def controller():
    vc = VirtualController(regular_speed_mm_s=SPEED, heartbeat_timeout_s=0.5)
    vc.start()
    yield vc
    vc.stop()


def rmi_link(vc, **kwargs):
    return RmiLink(
        port=vc.ports["rmi"],
        regular_program=DEFAULT_REGULAR_PROGRAM,
        regular_speed_mm_s=SPEED,
        timeout_s=1.0,
        heartbeat_s=0.05,
        **kwargs,
    )


def collect(link, until_kind, timeout_s=3.0):
    """Events up to and including the first of ``until_kind`` (AssertionError if it never comes)."""
    events, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            event = link.events.get(timeout=0.05)
        except Exception:  # queue.Empty
            continue
        events.append(event)
        if event.kind == until_kind:
            return events
    raise AssertionError(f"no {until_kind} event; got {[(e.kind, e.code) for e in events]}")


def drain(link, seconds):
    time.sleep(seconds)
    events = []
    while not link.events.empty():
        events.append(link.events.get())
    return events


# ------------------------------------------------------------------ refused RMI points end in a hold
@pytest.mark.parametrize("refused_index", [2, 3])
def test_rmi_refused_path_point_holds_the_robot(controller, refused_index):
    path = np.array(
        [
            [800.0, -350.0, 400.0, 180.0, 0.0, 0.0],
            [800.0, -200.0, 400.0, 180.0, 0.0, 0.0],
            [800.0, -50.0, 400.0, 180.0, 0.0, 0.0],
        ]
    )
    path[refused_index - 1] = [800.0, -200.0, -50.0, 180.0, 0.0, 0.0]  # below the floor
    with rmi_link(controller) as link:
        link.hold()
        collect(link, EventKind.HELD)
        link.send_path(path, 100.0)
        events = collect(link, EventKind.HELD)
        faults = [e for e in events if e.kind == EventKind.FAULT]
        assert [e.code for e in faults] == ["RMIT-036"]  # the refusal itself, not a sequence-ID side effect
        assert wait_for(lambda: controller.speed_mm_s == 0.0)
        stopped = controller.tcp_pose()
        status = link.status()
        assert (status.state, status.fault) == (RobotState.HELD, "RMIT-036")
        later = drain(link, 0.5)
        assert not [e for e in events + later if e.kind == EventKind.PATH_DONE]
        np.testing.assert_allclose(controller.tcp_pose(), stopped, atol=1e-9)  # stays held
        assert stopped[1] < path[0][1] - 1.0  # stopped on the way to point 1: points 1 and 2 not run
        link.resume_regular()  # the fault clears with a resume
        assert link.status().fault == ""
        assert wait_for(lambda: controller.speed_mm_s > 0)


def test_rmi_system_fault_from_the_controller_holds(controller):
    with rmi_link(controller) as link:
        link.hold()
        collect(link, EventKind.HELD)
        link.send_path([[800.0, 300.0, 400.0, 180.0, 0.0, 0.0]], 300.0)
        assert wait_for(lambda: controller.speed_mm_s >= 299.0)
        controller.send_garbage(encode_packet({"Communication": "FRC_SystemFault", "SequenceID": 1}))
        events = collect(link, EventKind.HELD)
        assert [e.code for e in events if e.kind == EventKind.FAULT] == ["SYSTEM_FAULT"]
        assert controller.speed_mm_s == 0.0
        status = link.status()
        assert (status.state, status.fault) == (RobotState.HELD, "SYSTEM_FAULT")
        np.testing.assert_allclose(events[-1].pose, controller.tcp_pose(), atol=1e-3)


def test_rmi_terminate_from_the_controller_is_a_lost_link_and_the_robot_holds(controller):
    link = rmi_link(controller)
    link.connect()
    link.resume_regular()
    assert wait_for(lambda: controller.speed_mm_s > 0)
    controller.send_garbage(encode_packet({"Communication": "FRC_Terminate"}))
    assert collect(link, EventKind.FAULT)[-1].code == "LINK_LOST"
    assert link.status().state == RobotState.DISCONNECTED
    assert wait_for(lambda: controller.state == RobotState.HELD and controller.speed_mm_s == 0.0)
    assert controller.fault == "LINK_LOST"
    link.close()


# ------------------------------------------------------------------ crashed threads
class Boom(RuntimeError):
    pass


def break_once(obj, name):
    original = getattr(obj, name)
    fired = threading.Event()

    def broken(*args, **kwargs):
        if not fired.is_set():
            fired.set()
            raise Boom("injected")
        return original(*args, **kwargs)

    setattr(obj, name, broken)
    return fired


def test_motion_loop_exception_holds_reports_and_keeps_the_watchdog(controller):
    link = AssysLink(port=controller.ports["assys"], timeout_s=1.0)
    link.connect()
    link.resume_regular()
    assert wait_for(lambda: controller.speed_mm_s >= SPEED - 1e-6)
    fired = break_once(controller.engine, "step")
    assert fired.wait(1.0)
    events = collect(link, EventKind.HELD)
    assert [e.code for e in events if e.kind == EventKind.FAULT] == ["INTERNAL"]
    assert controller.state == RobotState.HELD and controller.speed_mm_s == 0.0
    assert controller.fault == "INTERNAL"
    assert link.status().fault == "INTERNAL"
    link.resume_regular()  # the motion thread survived: motion resumes ...
    assert wait_for(lambda: controller.speed_mm_s > 0)
    link.silence_limit_s = 5.0
    link._stopping.set()  # ... and the heartbeat watchdog still holds when the PC goes quiet
    assert wait_for(lambda: controller.fault == "HBLOST" and controller.speed_mm_s == 0.0, 3.0)
    link.close()


def test_motion_loop_exception_under_rmi_is_a_system_fault_and_a_hold(controller):
    with rmi_link(controller) as link:
        link.resume_regular()
        assert wait_for(lambda: controller.speed_mm_s > 0)
        break_once(controller.engine, "step")
        events = collect(link, EventKind.HELD)
        assert [e.code for e in events if e.kind == EventKind.FAULT] == ["SYSTEM_FAULT"]
        assert controller.speed_mm_s == 0.0 and link.status().state == RobotState.HELD
        read_error = link._command("FRC_ReadError")
        assert "motion tick failed" in read_error["ErrorData"]


@pytest.mark.parametrize("kind", ["assys", "rmi"])
def test_dead_reader_stops_the_heartbeat_reports_and_the_controller_holds(controller, kind):
    link = AssysLink(port=controller.ports["assys"], timeout_s=1.0) if kind == "assys" else rmi_link(controller)
    link.connect()
    link.resume_regular()
    assert wait_for(lambda: controller.speed_mm_s > 0)
    if kind == "assys":
        break_once(link, "_handle")  # the next line from the controller (a PING ACK) crashes the reader
    else:
        break_once(link, "_dispatch")
    event = collect(link, EventKind.FAULT)[-1]
    assert event.code == "LINK_LOST" and "reader failed" in event.message
    assert wait_for(lambda: not any(t.is_alive() for t in link._threads), 2.0)  # heartbeat gone too
    assert wait_for(lambda: controller.state == RobotState.HELD and controller.speed_mm_s == 0.0)
    assert controller.fault == "LINK_LOST"
    link.close()


# ------------------------------------------------------------------ commands answered under instruction load
def _linear(seq, y, speed=50):
    return {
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
        "Position": {"X": 800.0, "Y": y, "Z": 400.0, "W": 180.0, "P": 0.0, "R": 0.0},
        "SpeedType": "mmSec",
        "Speed": speed,
        "TermType": "CNT",
        "TermValue": 100,
    }


class RmiClient:
    def __init__(self, vc):
        import socket

        with socket.create_connection(("127.0.0.1", vc.ports["rmi"]), timeout=2.0) as first:
            first.sendall(b'{"Communication":"FRC_Connect"}\r\n')
            port = json.loads(first.recv(4096))["PortNumber"]
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=3.0)
        self.buffer = b""

    def send(self, packet):
        self.sock.sendall(encode_packet(packet))

    def next_reply(self, name):
        while True:
            while b"\r\n" not in self.buffer:
                self.buffer += self.sock.recv(65536)
            line, self.buffer = self.buffer.split(b"\r\n", 1)
            packet = json.loads(line)
            if packet.get("Command") == name:
                return packet

    def close(self):
        self.sock.close()


def test_status_stays_answered_while_slow_instruction_checks_run(controller):
    # Every instruction check made to take 0.2 s: 8 queued = 1.6 s of checking. Commands must not
    # wait behind them (they did when instructions were checked on the session's reader thread).
    original = controller.arm.line_problem

    def slow(*args):
        time.sleep(0.2)
        return original(*args)

    controller.arm.line_problem = slow
    client = RmiClient(controller)
    try:
        client.send({"Command": "FRC_Initialize"})
        client.next_reply("FRC_Initialize")
        for seq in range(1, 9):
            client.send(_linear(seq, 500.0 if seq % 2 else -500.0))
        started = time.perf_counter()
        client.send({"Command": "FRC_GetStatus"})
        status = client.next_reply("FRC_GetStatus")
        answered_after = time.perf_counter() - started
        assert status["ErrorID"] == 0
        assert status["NextSequenceID"] < 9  # answered while instructions were still being checked
        assert answered_after < 0.8  # half the 1.6 s the checks need
    finally:
        client.close()


def test_eight_one_metre_instructions_keep_status_replies_flowing(controller):
    client = RmiClient(controller)
    try:
        client.send({"Command": "FRC_Initialize"})
        client.next_reply("FRC_Initialize")
        for seq in range(1, 9):  # 8 x 1 m lines, alternating ends of the table
            client.send(_linear(seq, 500.0 if seq % 2 else -500.0))
        reply_times = []
        next_ids = []
        for _ in range(20):
            started = time.perf_counter()
            client.send({"Command": "FRC_GetStatus"})
            next_ids.append(client.next_reply("FRC_GetStatus")["NextSequenceID"])
            reply_times.append(time.perf_counter() - started)
            time.sleep(0.01)
        print(
            f"\nFRC_GetStatus under 8 x 1 m instructions: median {np.median(reply_times) * 1000:.2f} ms, "
            f"max {max(reply_times) * 1000:.2f} ms"
        )
        assert next_ids[-1] == 9  # all 8 accepted
        assert max(reply_times) < RmiLink().silence_limit_s  # never long enough to look like a lost link
    finally:
        client.close()
