"""What ``assys run`` and ``assys replay`` print while the supervisor runs.

Owns :func:`follow` (transitions as they happen, a status line a second) and
:func:`print_timings` (the measured steps beside the chapter's Table 1 / Table 2).
"""

from __future__ import annotations

import time

__all__ = ["follow", "print_timings"]


def _print_transitions(supervisor, seen: int) -> int:
    events = supervisor.log.recent()
    for event in events[max(0, len(events) - (len(supervisor.visited) - seen)) :]:
        print(f"  {event['from']} -> {event['to']}: {event['reason']}", flush=True)
    return len(supervisor.visited)


def follow(supervisor, duration_s) -> None:
    """Print the transitions as they happen and a status line a second, for ``duration_s`` (None: until Ctrl-C)."""
    t0 = time.monotonic()
    seen = 1
    last = 0.0
    while duration_s is None or time.monotonic() - t0 < duration_s:
        time.sleep(0.1)
        if len(supervisor.visited) != seen:
            seen = _print_transitions(supervisor, seen)
        if time.monotonic() - last >= 1.0:
            snap = supervisor.snapshot()
            fps = "/".join(f"{c['fps']:.0f}" for c in snap["cameras"])
            print(
                f"[{time.monotonic() - t0:6.1f} s] {snap['state']:<11} fps {fps} set#{snap['frame_seq']} "
                f"{snap['reason'][:90]}",
                flush=True,
            )
            last = time.monotonic()


def print_timings(supervisor) -> None:
    """The supervisor's timings (median / max) beside the chapter's Table 1 / Table 2 figures."""
    from ..supervisor.timings import TABLE_ROWS

    print("timings (median / max ms):")
    for table, row, name, chapter, _ in TABLE_ROWS:
        values = supervisor.timings.values(name)
        if values:
            print(
                f"  {table:<10} {row:<58} {sorted(values)[len(values) // 2]:8.2f} / {max(values):8.2f}"
                f"   chapter {'-' if chapter is None else f'{chapter:.0f}'}"
            )
