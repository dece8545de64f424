"""Per-cycle timings of the supervisor: the chapter's Table 1 and Table 2 rows and end to end.

Owns :class:`Timings`: named durations in milliseconds, the last value and a median over a
bounded window, and :data:`TABLE_ROWS`, which maps each row of the chapter's tables to our
timing names (with the chapter's upper bound) for the demo's and the benchmark's reports.
"""

from __future__ import annotations

import threading
from collections import defaultdict, deque
from statistics import median

__all__ = ["Timings", "TABLE_ROWS"]

# (table, chapter row, our timing name, chapter upper bound ms or None, what we measure)
TABLE_ROWS = (
    ("Table 1", "Detect moving object", "detect", 220.0, "watch one synchronised set (3 views)"),
    (
        "Table 1",
        "Total picture package time",
        "picture_package",
        350.0,
        "capture instant -> synchronised set of 3 decoded pictures in hand",
    ),
    ("Table 1", "Corner detection in 3 images", "corners", 2500.0, "CSS corners in the 3 object windows"),
    ("Table 1", "Find pixel correspondence", "correspondence", 16.0, "trinocular epipolar matching"),
    ("Table 1", "Reconstruct 3D positions", "reconstruct_3d", 16.0, "triangulation, gates, box fit"),
    ("Table 2", "read TCP position (perl Client.pl)", "read_pose", 160.0, "POSE request -> reply"),
    ("Table 2", "hold: command to robot standing", "hold", None, "HOLD -> EVT HELD"),
    ("Table 2", "send alternative path (READ 110 bytes)", "send_path", 240.0, "PATH + every PT acknowledged"),
    ("Table 2", "resume regular program", "resume", None, "RESUME -> ACK"),
    (
        "end to end",
        "obstacle still -> first alternative position acknowledged",
        "still_to_ack",
        3300.0,
        "still set in hand -> reconstruct, plan, every path point acknowledged",
    ),
)


class Timings:
    """Named durations (ms): the last value and the median of the last ``window`` values.

    Thread-safe; :meth:`as_dict` is what the snapshot shows (``name`` and ``name_median``).
    """

    def __init__(self, window: int = 200):
        self._values: dict = defaultdict(lambda: deque(maxlen=window))
        self._lock = threading.Lock()

    def add(self, name: str, value_ms: float) -> None:
        with self._lock:
            self._values[name].append(float(value_ms))

    def last(self, name: str):
        with self._lock:
            values = self._values.get(name)
            return values[-1] if values else None

    def values(self, name: str) -> list:
        with self._lock:
            return list(self._values.get(name, ()))

    def median(self, name: str):
        values = self.values(name)
        return median(values) if values else None

    def as_dict(self) -> dict:
        with self._lock:
            items = {k: list(v) for k, v in self._values.items() if v}
        out = {}
        for name, values in sorted(items.items()):
            out[name] = round(values[-1], 3)
            out[f"{name}_median"] = round(median(values), 3)
        return out
