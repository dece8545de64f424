"""Benchmark of the running system (issue 8): the chapter's Table 1 / Table 2 rows measured by the
supervisor, end to end "obstacle still" -> "first alternative position acknowledged", keeping up
with 3 x 20 fps, and the reaction to faults.

Run: ``.venv/bin/python bench/bench_supervisor.py [--runs 3] [--keepup-s 10] [--fault-repeats 5]``

1. ``--runs`` demo scenarios (simulated cell, virtual cameras over HTTP at 10 fps, virtual
   controller over TCP): every Table 1 / 2 timing the supervisor takes, medians and maxima over
   all runs; the end-to-end figure once per run. Baseline in the same run: the frame period.
2. Keep-up: three virtual cameras at 20 fps serving pre-encoded pictures of the empty cell (so
   the cameras cost almost nothing and the supervisor is what is measured), the robot running
   its regular program, for ``--keepup-s`` seconds. Baseline in the same run: a bare client that
   only takes synchronised sets from the same rig (``SyncedRig.wait``), no processing.
3. Faults: camera stream killed, camera frozen, robot link dropped, operator hold; each
   ``--fault-repeats`` times: injection -> FAULT (hold commanded) and -> robot standing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

from assys.robot.link import RobotState  # noqa: E402
from assys.sim.scenario import BoxScript, DemoCell  # noqa: E402
from assys.supervisor import State  # noqa: E402
from assys.supervisor.timings import TABLE_ROWS  # noqa: E402


def wait_for(predicate, timeout_s=10.0, step_s=0.005) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return bool(predicate())


def scenarios(runs: int) -> dict:
    from assys.app.demo import run_scenario

    merged: dict = {}
    verdicts = []
    for k in range(runs):
        summary = run_scenario(duration_s=90.0, fps=10.0, seed=k)
        verdicts.append(
            (
                summary["passed"],
                summary["collisions"],
                summary["box_error_mm"],
                summary["min_clearance_mm"],
                summary["wall_s"],
            )
        )
        for name, values in summary["timings_ms"].items():
            merged.setdefault(name, []).extend(values)
        print(
            f"  run {k + 1}: passed {summary['passed']}, collisions {summary['collisions']}, box error "
            f"{summary['box_error_mm']:.2f} mm, min clearance {summary['min_clearance_mm']:.1f} mm, "
            f"still->ack {summary['timings_ms'].get('still_to_ack')}",
            flush=True,
        )
    return {"timings": merged, "verdicts": verdicts}


def _jpeg_source(images):
    import cv2

    # distinct pictures only (the renderer draws its noise from a small bank)
    jpegs = list(dict.fromkeys(cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes() for im in images))
    assert len(jpegs) >= 2, "need two different pictures"

    calls = [0]

    def frame(t: float):  # a new picture per capture, never the previous one again
        calls[0] += 1
        return jpegs[calls[0] % len(jpegs)]

    return frame


def keep_up(seconds: float) -> dict:
    from assys.cameras import MjpegCamera, SyncedRig
    from assys.sim import Renderer, RenderOptions
    from assys.sim.scene import CellScene
    from assys.sim.virtual_cameras import VirtualAxisCamera

    cell = DemoCell(fps=20.0, script=BoxScript(enter_when_y_mm=1e9))
    renderer = Renderer(cell.calibration.cameras, RenderOptions(), seed=3)
    # 20 distinct pictures per camera (sensor noise differs), so no picture repeats back to back
    pictures = [[renderer.render(CellScene(), i) for _ in range(20)] for i in range(3)]
    cell.controller.start()
    cameras = [
        VirtualAxisCamera(_jpeg_source(pictures[i]), fps=20.0, name=c.name).start()
        for i, c in enumerate(cell.calibration.cameras)
    ]
    cell.cameras = cameras
    result = {}
    try:
        # baseline: a bare client of the same rig
        streams = [MjpegCamera(c.url("mjpg"), name=c.name) for c in cameras]
        rig = SyncedRig(streams, sync_tolerance_s=0.03, max_age_s=0.15).start()
        previous, count, t0 = None, 0, time.monotonic()
        while time.monotonic() - t0 < seconds:
            got = rig.wait(0.2, after=previous)
            if got:
                previous, count = got, count + 1
        rig.stop()
        result["bare_sets_per_s"] = count / seconds
        supervisor = cell.make_supervisor(sync_tolerance_s=0.03)
        supervisor.start()
        assert wait_for(lambda: supervisor.state is State.MONITORING, 20.0), supervisor.snapshot()["reason"]
        seq0, t0 = supervisor.snapshot()["frame_seq"], time.monotonic()
        time.sleep(seconds)
        snap = supervisor.snapshot()
        result["sets_per_s"] = (snap["frame_seq"] - seq0) / (time.monotonic() - t0)
        result["state_at_end"] = snap["state"]
        result["cycle_ms"] = supervisor.timings.values("cycle")
        result["detect_ms"] = supervisor.timings.values("detect")
        result["picture_package_ms"] = supervisor.timings.values("picture_package")
        result["fps"] = [c["fps"] for c in snap["cameras"]]
        supervisor.stop()
    finally:
        for camera in cameras:
            camera.stop()
        cell.controller.stop()
    return result


def faults(repeats: int) -> dict:
    from assys.sim.virtual_cameras import VirtualAxisCamera

    cell = DemoCell(fps=10.0, script=BoxScript(enter_when_y_mm=1e9)).start()
    supervisor = cell.make_supervisor()
    supervisor.start()
    out: dict = {}

    ports = [c.port for c in cell.cameras]

    def restart_camera():
        port = ports[1]
        cell.cameras[1] = VirtualAxisCamera(cell._source(1), fps=10.0, name="cam2", port=port).start()

    kinds = {
        "camera stream killed": (lambda: cell.cameras[1].stop(), restart_camera),
        "camera frozen": (lambda: cell.cameras[0].freeze(), lambda: cell.cameras[0].clear_faults()),
        "robot link dropped": (cell.controller.drop_link, lambda: None),
        "operator hold": (lambda: supervisor.request_hold("bench"), lambda: None),
    }
    try:
        assert wait_for(lambda: supervisor.state is State.MONITORING, 20.0)
        for name, (inject, repair) in kinds.items():
            for _ in range(repeats):
                assert wait_for(lambda: supervisor.state is State.MONITORING, 15.0), supervisor.snapshot()["reason"]
                assert wait_for(lambda: cell.controller.state is RobotState.REGULAR, 5.0)
                time.sleep(0.4 + 0.1 * np.random.default_rng().random())  # a random phase of the frame period
                t0 = time.monotonic()
                inject()
                assert wait_for(lambda: supervisor.state is State.FAULT, 5.0)
                fault_ms = (supervisor.fault_at - t0) * 1e3
                assert wait_for(
                    lambda: cell.controller.engine.standing and cell.controller.state is not RobotState.REGULAR, 5.0
                )
                standing_ms = (time.monotonic() - t0) * 1e3
                out.setdefault(name, []).append((fault_ms, standing_ms))
                repair()
                time.sleep(0.3)
                assert wait_for(supervisor.request_reset, 10.0, 0.1), supervisor.snapshot()["reason"]
    finally:
        supervisor.stop()
        cell.stop()
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--keepup-s", type=float, default=10.0)
    parser.add_argument("--fault-repeats", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None, help="also write the raw figures here")
    args = parser.parse_args()

    print(f"1. demo scenario x {args.runs} (10 fps cameras, period 100 ms)", flush=True)
    sc = scenarios(args.runs) if args.runs > 0 else {"timings": {}, "verdicts": []}
    period_ms = 100.0
    print("\n| table | step | chapter upper bound ms | assys median ms | max ms | n | median / frame period |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for table, row, name, chapter, what in TABLE_ROWS:
        values = sc["timings"].get(name, [])
        if not values:
            continue
        med = statistics.median(values)
        chapter_text = (
            "-" if chapter is None else ("~3300 (sum of the steps)" if name == "still_to_ack" else f"{chapter:.0f}")
        )
        print(
            f"| {table} | {row} ({what}) | {chapter_text} | {med:.2f} | {max(values):.2f} | {len(values)} | "
            f"{med / period_ms:.2f} |"
        )
    plan = sc["timings"].get("plan", [])
    if plan:
        print(
            f"| - | fuzzy plan (not in the chapter's tables) | - | {statistics.median(plan):.2f} | {max(plan):.2f} | {len(plan)} | - |"
        )

    print(f"\n2. keep-up, 3 cameras x 20 fps, {args.keepup_s:.0f} s", flush=True)
    ku = keep_up(args.keepup_s)
    cyc = np.array(ku["cycle_ms"])
    print(
        f"  bare client (baseline): {ku['bare_sets_per_s']:.2f} sets/s; supervisor: {ku['sets_per_s']:.2f} sets/s "
        f"(ratio {ku['sets_per_s'] / ku['bare_sets_per_s']:.3f}); camera fps {ku['fps']}; state {ku['state_at_end']}"
    )
    print(
        f"  cycle median {np.median(cyc):.1f} ms, p95 {np.percentile(cyc, 95):.1f} ms, max {cyc.max():.1f} ms "
        f"(budget 50 ms); detect median {np.median(ku['detect_ms']):.1f} ms; picture package median "
        f"{np.median(ku['picture_package_ms']):.1f} ms"
    )

    print(f"\n3. faults x {args.fault_repeats} (10 fps, period 100 ms)", flush=True)
    fa = faults(args.fault_repeats)
    print("| fault | injection -> FAULT, hold commanded: median / max ms | -> robot standing: median / max ms |")
    print("| --- | ---: | ---: |")
    for name, pairs in fa.items():
        f = [p[0] for p in pairs]
        s = [p[1] for p in pairs]
        print(f"| {name} | {statistics.median(f):.1f} / {max(f):.1f} | {statistics.median(s):.1f} / {max(s):.1f} |")
    if args.json:
        args.json.write_text(json.dumps({"scenarios": sc, "keep_up": ku, "faults": fa}, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
