"""End to end: ``assys demo --headless`` runs the whole scenario on the simulated cell.

The box is dragged in while the robot sweeps, the robot is held, the box reconstructed, the
alternative path executed, the robot resumes; then the box is removed and the regular program
runs again. The truth (box pose, the real tool clearance, collisions) comes from the simulator,
which the supervisor never sees.
"""

from __future__ import annotations

import json

from assys.cli import main

EXPECTED_START = ["STARTING", "MONITORING", "OBSTACLE", "RECONSTRUCT", "PLAN", "AVOID", "RESUME"]


def test_demo_scenario_headless(tmp_path, capsys):
    summary_path = tmp_path / "summary.json"
    code = main(
        ["demo", "--headless", "--duration", "90", "--out", str(tmp_path / "demo"), "--summary", str(summary_path)]
    )
    out = capsys.readouterr().out
    summary = json.loads(summary_path.read_text())
    assert code == 0, out[-3000:]
    states = summary["states"]
    assert states[: len(EXPECTED_START)] == EXPECTED_START, states
    # after the box is gone the regular program runs again, and the session ends cleanly
    assert states[-2:] == ["MONITORING", "STOPPED"], states
    assert "FAULT" not in states, summary["faults"]
    assert summary["completed"] and summary["resumed"]
    assert summary["box_error_mm"] is not None and summary["box_error_mm"] <= 10.0
    assert summary["collisions"] == 0
    assert summary["min_clearance_mm"] > 0.0
    assert summary["timings_ms"]["still_to_ack"], "the end-to-end time was not measured"
    for picture in ("views.png", "fig10.png"):
        assert (tmp_path / "demo" / picture).stat().st_size > 10_000
    events = [json.loads(line) for line in (tmp_path / "demo" / "events.jsonl").read_text().splitlines()]
    transitions = [e for e in events if e["kind"] == "transition"]
    assert [e["to"] for e in transitions] == states[1:]
    assert all(e["reason"] for e in transitions)
    assert "Detect moving object" in out and "collisions     : 0" in out
