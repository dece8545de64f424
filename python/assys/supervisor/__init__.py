"""The running system: the supervisor's state machine, its timings and the demo cell.

- :mod:`.core`: :class:`Supervisor` (the loop, fail-safe rules, snapshot for the dashboard)
  and :class:`SupervisorConfig`.
- :mod:`.states`: the states, the allowed transitions and the JSON-lines event log.
- :mod:`.timings`: per-cycle timings and the chapter's Table 1 / Table 2 rows.
- :mod:`.overlays`: camera views with the pipeline's findings drawn on them.
- :mod:`.scenario`: the simulated cell of ``assys demo`` (virtual cameras, virtual robot, the
  foam box dragged in and removed, collision monitor against the simulator's truth).

See docs/supervisor.md.
"""

from .core import Supervisor, SupervisorConfig
from .states import ALLOWED, EventLog, State
from .timings import TABLE_ROWS, Timings

__all__ = ["ALLOWED", "EventLog", "State", "Supervisor", "SupervisorConfig", "TABLE_ROWS", "Timings"]
