"""``assys replay FOLDER``: a recorded session runs through the same HTTP path and the same loop.

A session of the simulated cell is recorded with the robot standing (its arm stays in the
start-up region, which the supervisor never watches), the box dragged in and left; the replay
must hold the (virtual) robot, reconstruct that box and plan around it.
"""

from __future__ import annotations

import re
import time

from assys.cameras import MjpegCamera, SyncedRig
from assys.cameras.recording import RigRecorder
from assys.cli import main
from assys.sim.scenario import BoxScript, DemoCell


def test_replay_of_a_recorded_session_finds_the_box(tmp_path, capsys):
    folder = tmp_path / "session"
    cell = DemoCell(fps=10.0, script=BoxScript(enter_when_y_mm=1e9, drag_s=1.5)).start()
    try:
        rig = SyncedRig(
            [MjpegCamera(url, name=c.name) for url, c in zip(cell.urls, cell.calibration.cameras)],
            sync_tolerance_s=0.06,
            max_age_s=0.4,
        ).start()
        cell.script.enter(time.monotonic() + 1.5)
        RigRecorder(rig, folder).record(duration_s=5.0)
        rig.stop()
    finally:
        cell.stop()
    code = main(["replay", str(folder), "--log", str(tmp_path / "events.jsonl")])
    out = capsys.readouterr().out
    assert code == 0, out
    states = re.search(r"^states: (.*)$", out, re.M).group(1).split(" -> ")
    assert states[:6] == ["STARTING", "MONITORING", "OBSTACLE", "RECONSTRUCT", "PLAN", "AVOID"], out
    x, y, z = (float(v) for v in re.search(r"box at \[([-\d.]+), ([-\d.]+), ([-\d.]+)\] mm", out).groups())
    truth = cell.script.final.center_mm
    assert abs(x - truth[0]) <= 10.0 and abs(y - truth[1]) <= 10.0 and abs(z - truth[2]) <= 10.0, out
