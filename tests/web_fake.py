"""A stand-in supervisor for the dashboard tests: the supervisor interface the dashboard uses
(snapshot, view_jpeg, request_hold, request_reset, camera_names), with state the test sets and
every call recorded, plus switches that make each call fail.
"""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np

STATES = ("STARTING", "MONITORING", "OBSTACLE", "RECONSTRUCT", "PLAN", "AVOID", "RESUME", "FAULT", "STOPPED")

WORKSPACE = {"min_mm": [300.0, -800.0, 0.0], "max_mm": [1500.0, 800.0, 1200.0]}
# The robot cycles between a leftmost and a rightmost point in front of the base (chapter sec. 5).
REGULAR_PATH = [[950.0, y, 450.0] for y in np.linspace(-600.0, 600.0, 13)]


def pattern_jpeg(index: int, seq: int, width: int = 320, height: int = 240) -> bytes:
    """A small JPEG with the camera index and frame number drawn on it."""
    img = np.zeros((height, width, 3), np.uint8)
    img[:] = ((60 + 60 * index) % 256, 90, 140)
    cv2.putText(img, f"cam {index} #{seq}", (12, height // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (255, 255, 255), 2)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


class FakeSupervisor:
    """The supervisor interface with scripted state.

    Attributes set by tests: ``state``, ``reason``, ``obstacle``, ``alternative_path``,
    ``commands``, ``fail_snapshot`` / ``fail_view`` / ``fail_hold`` / ``fail_reset`` (an exception
    to raise, or None), ``reset_result`` (bool returned by :meth:`request_reset`), ``views``
    (list of JPEG bytes per camera, None for a camera without a frame).
    Recorded: ``holds`` (reasons received), ``resets`` (count), ``snapshot_calls``, ``view_calls``.
    """

    def __init__(self, camera_names=("cam1", "cam2", "cam3")):
        self._lock = threading.Lock()
        self.camera_names = list(camera_names)
        self.state = "MONITORING"
        self.reason = "watching the cell"
        self.entered = time.time()
        self.events: list[dict] = [
            {"t": self.entered, "from": "STARTING", "to": "MONITORING", "reason": "cameras synchronised"}
        ]
        self.frame_seq = 0
        self.held = False
        self.obstacle = None
        self.alternative_path: list = []
        self.commands: list = []
        self.tcp_pose = [950.0, -600.0, 450.0, 180.0, 0.0, 0.0]
        self.views: list | None = None
        self.fail_snapshot: Exception | None = None
        self.fail_view: Exception | None = None
        self.fail_hold: Exception | None = None
        self.fail_reset: Exception | None = None
        self.reset_result = True
        self.holds: list[str] = []
        self.resets = 0
        self.snapshot_calls = 0
        self.view_calls: list[int] = []
        # occupancy pictures: a report (grid, evidence, origin_mm, voxel_mm, clusters) and an
        # assys.Occupancy for the coverage map, drawn by assys.perception.occupancy_views
        self.occupancy_report = None
        self.coverage_grid = None
        self.fail_occupancy: Exception | None = None

    # --------------------------------------------------------------- scripting
    def set_state(self, state: str, reason: str) -> None:
        assert state in STATES
        with self._lock:
            now = time.time()
            self.events.append({"t": now, "from": self.state, "to": state, "reason": reason})
            self.events = self.events[-50:]
            self.state, self.reason, self.entered = state, reason, now

    def advance(self, n: int = 1) -> None:
        with self._lock:
            self.frame_seq += n

    # --------------------------------------------------------------- the interface
    def snapshot(self) -> dict:
        with self._lock:
            self.snapshot_calls += 1
            if self.fail_snapshot is not None:
                raise self.fail_snapshot
            return {
                "state": self.state,
                "reason": self.reason,
                "since_s": time.time() - self.entered,
                "events": list(self.events),
                "timings_ms": {
                    "detect": 3.2,
                    "detect_median": 3.0,
                    "corners": 11.5,
                    "corners_median": 10.9,
                    "reconstruct": 0.8,
                    "reconstruct_median": 0.7,
                },
                "robot": {"connected": True, "held": self.held, "tcp_pose": list(self.tcp_pose)},
                "cameras": [
                    {"name": n, "fps": 20.0, "age_ms": 30.0, "ok": True, "reason": ""} for n in self.camera_names
                ],
                "obstacle": self.obstacle,
                "regular_path": [list(p) for p in REGULAR_PATH],
                "alternative_path": list(self.alternative_path),
                "commands": list(self.commands),
                "workspace": WORKSPACE,
                "frame_seq": self.frame_seq,
                **self._occupancy_fields(),
            }

    def _occupancy_fields(self) -> dict:
        from assys.perception.occupancy_views import coverage_summary, occupancy_summary

        return {
            "occupancy": occupancy_summary(self.occupancy_report, self.frame_seq),
            "coverage": coverage_summary(self.coverage_grid),
        }

    def occupancy_png(self) -> bytes | None:
        from assys.perception.occupancy_views import occupancy_png

        if self.fail_occupancy is not None:
            raise self.fail_occupancy
        return occupancy_png(self.occupancy_report, title=f"{self.state}: {self.reason}")

    def coverage_png(self) -> bytes | None:
        from assys.perception.occupancy_views import coverage_png

        return coverage_png(self.coverage_grid, getattr(self.coverage_grid, "cameras", None))

    def view_jpeg(self, index: int) -> bytes | None:
        with self._lock:
            self.view_calls.append(index)
            if self.fail_view is not None:
                raise self.fail_view
            if self.views is not None:
                return self.views[index]
            seq = self.frame_seq
        return pattern_jpeg(index, seq)

    def request_hold(self, reason: str = "operator") -> None:
        with self._lock:
            if self.fail_hold is not None:
                raise self.fail_hold
            self.holds.append(reason)
            self.held = True

    def request_reset(self) -> bool:
        with self._lock:
            if self.fail_reset is not None:
                raise self.fail_reset
            self.resets += 1
            if self.reset_result:
                self.held = False
            return self.reset_result


# ------------------------------------------------------------------ a realistic picture of the cell
DEFAULT_OBSTACLE = {
    "center_mm": [950.0, 120.0, 200.0],
    "size_mm": [300.0, 300.0, 400.0],
    "yaw_deg": 20.0,
    "uncertainty_mm": 4.0,
}


def detour_path(obstacle=DEFAULT_OBSTACLE, step_mm: float = 50.0) -> list:
    """A smooth detour of the regular path around the obstacle's -x side, 50 mm steps (the FLC's)."""
    cx, cy = obstacle["center_mm"][:2]
    points = []
    for y in np.arange(-350.0, 600.0 + 1e-9, step_mm):
        bump = float(np.exp(-(((y - cy) / 260.0) ** 2)))
        points.append([950.0 - 380.0 * bump, float(y), 450.0])
    return points


def sim_views_with_overlays(obstacle=DEFAULT_OBSTACLE) -> list:
    """The three simulated views (JPEG bytes) with the reconstructed box and its top corners drawn."""
    from assys.box import Box
    from assys.perception.overlay import draw_view, encode_jpeg
    from assys.sim import SimulatedCell

    box = Box(obstacle["center_mm"], obstacle["size_mm"], obstacle["yaw_deg"])
    cell = SimulatedCell()
    views = cell.views(cell.scene.with_obstacle(box))
    cams = cell.rig.cameras
    return [
        encode_jpeg(draw_view(img, cams, i, box=box, pixels=cams[i].project(box.top_corners())), 85)
        for i, img in enumerate(views)
    ]


def avoiding_fake() -> FakeSupervisor:
    """The supervisor as it looks in AVOID: box reconstructed, detour planned, commands sent."""
    fake = FakeSupervisor()
    t0 = time.time() - 12.0
    fake.events = [
        {"t": t0, "from": "STARTING", "to": "MONITORING", "reason": "3 cameras synchronised, robot link up"},
        {"t": t0 + 8.1, "from": "MONITORING", "to": "OBSTACLE", "reason": "object in view cam2 (square test)"},
        {"t": t0 + 9.9, "from": "OBSTACLE", "to": "RECONSTRUCT", "reason": "object still for 10 frames"},
        {"t": t0 + 9.93, "from": "RECONSTRUCT", "to": "PLAN", "reason": "box 300x300x400 mm, 4 corners"},
        {"t": t0 + 9.95, "from": "PLAN", "to": "AVOID", "reason": "detour of 19 positions, clearance 112 mm"},
    ]
    fake.state, fake.reason, fake.entered = "AVOID", "streaming alternative path (5 of 19 sent)", t0 + 9.95
    fake.obstacle = dict(DEFAULT_OBSTACLE)
    fake.alternative_path = detour_path()
    fake.commands = fake.alternative_path[::4][:5]
    fake.tcp_pose = list(fake.commands[-1]) + [180.0, 0.0, 90.0]
    fake.views = sim_views_with_overlays()
    return fake
