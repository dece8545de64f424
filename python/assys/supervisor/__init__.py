"""The running system: the supervisor's state machine and its timings.

- :mod:`.core`: :class:`Supervisor` (the loop, fail-safe rules, snapshot for the dashboard).
- :mod:`.config`: :class:`SupervisorConfig`, the loop and safety settings.
- :mod:`.states`: the states, the allowed transitions and the JSON-lines event log.
- :mod:`.timings`: per-cycle timings and the chapter's Table 1 / Table 2 rows.
- :mod:`.regular_program`: the regular program's heading point and blocked legs.

See docs/supervisor.md.
"""

from .config import SupervisorConfig
from .core import Supervisor
from .states import ALLOWED, EventLog, State
from .timings import TABLE_ROWS, Timings

__all__ = ["ALLOWED", "EventLog", "State", "Supervisor", "SupervisorConfig", "TABLE_ROWS", "Timings"]
