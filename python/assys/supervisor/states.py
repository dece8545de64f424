"""The supervisor's states, which transitions are allowed, and the transition log.

Owns :class:`State`, the transition table :data:`ALLOWED` (the diagram in docs/supervisor.md
is drawn from it) and :class:`EventLog`, which keeps the last transitions for the dashboard and
appends every transition and every safety note to a JSON-lines file.
"""

from __future__ import annotations

import enum
import json
import threading
import time
from collections import deque
from pathlib import Path
from typing import Optional

__all__ = ["State", "ALLOWED", "EventLog", "IllegalTransition"]


class State(str, enum.Enum):
    """What the supervisor is doing (the robot's situation in brackets)."""

    STARTING = "STARTING"  # cameras connecting, background being learnt (robot standing)
    MONITORING = "MONITORING"  # regular program running, every synchronised set watched
    OBSTACLE = "OBSTACLE"  # robot held; waiting until the obstacle stands still (or leaves)
    RECONSTRUCT = "RECONSTRUCT"  # robot held; the obstacle's box from one still set
    PLAN = "PLAN"  # robot held; fuzzy avoidance around the box(es)
    AVOID = "AVOID"  # the alternative path streamed to and followed by the robot
    RESUME = "RESUME"  # robot standing: back to the regular program or re-plan
    FAULT = "FAULT"  # protective stop; leaving it needs a deliberate reset
    STOPPED = "STOPPED"  # supervisor shut down (the robot was held)


# Every state may go to FAULT and STOPPED; FAULT leaves only by a reset (to RESUME).
ALLOWED = {
    State.STARTING: {State.MONITORING},
    State.MONITORING: {State.OBSTACLE},
    State.OBSTACLE: {State.RECONSTRUCT, State.RESUME},
    State.RECONSTRUCT: {State.PLAN, State.OBSTACLE},
    State.PLAN: {State.AVOID, State.RESUME},
    State.AVOID: {State.RESUME, State.OBSTACLE},
    State.RESUME: {State.MONITORING, State.PLAN, State.OBSTACLE},
    State.FAULT: {State.RESUME},
    State.STOPPED: set(),
}
for _state in State:
    if _state is not State.STOPPED:
        ALLOWED[_state] |= {State.STOPPED} if _state is State.FAULT else {State.FAULT, State.STOPPED}


class IllegalTransition(RuntimeError):
    """A transition the table does not allow (a supervisor bug; it ends in FAULT)."""


class EventLog:
    """Transition events: a ring buffer for the snapshot and a JSON-lines file.

    Parameters
    ----------
    path : path-like, optional
        File the events are appended to, one JSON object per line (created with its folder).
    keep : int
        Events kept in memory for :meth:`recent`.
    """

    def __init__(self, path: Optional[Path] = None, keep: int = 50):
        self.path = Path(path) if path is not None else None
        self._recent: deque = deque(maxlen=keep)
        self._lock = threading.Lock()
        self._file = None
        self.write_errors = 0
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "a", encoding="utf-8")

    def transition(self, from_state: State, to_state: State, reason: str, **extra) -> dict:
        """Record a transition; returns the event dict (``t`` unix s, ``from``, ``to``, ``reason``)."""
        event = {"t": time.time(), "from": from_state.value, "to": to_state.value, "reason": reason}
        with self._lock:
            self._recent.append(event)
        self._write({"kind": "transition", **event, "mono_s": time.monotonic(), **extra})
        return event

    def note(self, kind: str, message: str, **extra) -> None:
        """Record a non-transition safety event (a failed hold, a refused reset, a config change)."""
        self._write({"kind": kind, "t": time.time(), "mono_s": time.monotonic(), "message": message, **extra})

    def recent(self) -> list:
        with self._lock:
            return [dict(e) for e in self._recent]

    def _write(self, record: dict) -> None:
        if self._file is None:
            return
        try:
            line = json.dumps(record, default=_jsonable)
            with self._lock:
                self._file.write(line + "\n")
                self._file.flush()
        except (OSError, ValueError):  # a full disk must not stop the loop; counted and shown
            self.write_errors += 1

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


def _jsonable(value):
    try:
        import numpy as np

        if isinstance(value, np.ndarray):
            return value.tolist()
        if isinstance(value, np.generic):
            return value.item()
    except ImportError:  # pragma: no cover
        pass
    return str(value)
