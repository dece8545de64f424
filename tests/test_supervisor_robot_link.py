"""The supervisor reads ``RobotLink.connected`` (issue 14, part 3), here with RMI over loopback.

Before, the supervisor probed ``getattr(link, "connected", default)`` and RmiLink had no such
attribute: after any robot fault the dashboard said "disconnected" and every reset reconnected.
Now a robot fault that is not a link loss leaves the link connected and the reset does not
reconnect; a real loss shows "disconnected" and the reset reconnects.
"""

from __future__ import annotations

import pytest
from conftest import wait_for
from test_supervisor_units import _HealthyRig

from assys.robot import RmiLink
from assys.sim.virtual_controller import DEFAULT_REGULAR_PROGRAM, VirtualController


@pytest.fixture
def rmi_cell():
    vc = VirtualController(port=None, regular_speed_mm_s=600.0)
    vc.start()
    link = RmiLink(
        port=vc.ports["rmi"], regular_program=DEFAULT_REGULAR_PROGRAM, regular_speed_mm_s=600.0, timeout_s=1.0
    )
    connects = []
    connect = link.connect

    def counted_connect():
        connects.append(1)
        connect()

    link.connect = counted_connect
    yield vc, link, connects
    link.close()
    vc.stop()


def _drain_until_fault(sup, link, timeout_s=5.0):
    from assys.supervisor import State

    return wait_for(lambda: (sup._drain_robot_events(), sup.state is State.FAULT)[1], timeout_s)


def test_robot_fault_is_not_a_disconnect_and_a_loss_reconnects_on_reset(rmi_cell):
    from assys.sim import default_rig
    from assys.supervisor.core import Supervisor

    vc, link, connects = rmi_cell
    calibration = default_rig()
    link.connect()
    sup = Supervisor(
        _HealthyRig([c.name for c in calibration.cameras]), calibration, link, DEFAULT_REGULAR_PROGRAM.tolist()
    )
    assert sup.snapshot()["robot"]["connected"] is True

    # A robot fault that is not a loss: RMI refuses an instruction beyond the workspace.
    link.send_path([[5000.0, 0.0, 400.0, 180.0, 0.0, 0.0]], 100.0)
    assert _drain_until_fault(sup, link), sup.snapshot()["reason"]
    assert "RMIT-036" in sup.snapshot()["reason"]
    assert sup.snapshot()["robot"]["connected"] is True
    assert sup.request_reset(), sup.snapshot()["reason"]
    assert len(connects) == 1  # no reconnect: the link never went down

    # A real loss: the dashboard says so, and the reset reconnects.
    vc.drop_link()
    assert wait_for(lambda: not link.connected, 3.0)
    assert _drain_until_fault(sup, link), sup.snapshot()["reason"]
    assert sup.snapshot()["robot"]["connected"] is False
    sup.request_reset()
    assert len(connects) == 2 and link.connected
    assert sup.snapshot()["robot"]["connected"] is True
