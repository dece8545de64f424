"""Synchronised picture sets from several cameras, or the exact reason there is none.

Owns :class:`SyncedRig`. Triangulation pairs corners across views on the assumption that the
views were taken at the same instant; when something moves, a set of pictures taken at different
times gives wrong correspondences and wrong 3D points (chapter, section 5.2). So the rig hands
out a set only when every picture is younger than ``max_age_s`` and all were taken within
``sync_tolerance_s`` of each other, and otherwise says which camera is stale or how far apart the
pictures are. Ages use each frame's ``captured_at`` (when its content would have arrived had
nothing queued it: from the server stamp when there is one, else the first arrival of the
picture), so a camera that keeps re-sending a frozen picture goes stale instead of looking live,
and pictures that waited in a TCP buffer behind a stalled reader are as old as they really are.
Pictures the camera marked ``late`` (behind real time, or part of a burst after a silence) are
never handed out. Sync times use the arrival of each picture's content (``content_since``).
When every frame carries a server timestamp, those must agree within the tolerance too: a camera
whose clock disagrees makes "simultaneous" meaningless, and the rig refuses rather than guess.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from statistics import median
from typing import List, Optional, Sequence, Tuple

from .frame import Frame
from .mjpeg import CameraHealth, MjpegCamera

__all__ = ["SyncResult", "SyncedRig"]


@dataclass(frozen=True)
class SyncResult:
    """Answer of :meth:`SyncedRig.latest`: a synchronised set, or why there is none.

    Parameters
    ----------
    frames : tuple of Frame or None
        One frame per camera in the rig's camera order, or None when refused.
    reason : str
        Empty when ``frames`` is given; otherwise a sentence naming the cameras and figures.
    spread_s : float or None
        Arrival-time spread (newest - oldest) of the returned or the best candidate set, s.
    ages_s : tuple of (float or None)
        Content age of each camera's newest picture at decision time, from its ``captured_at``,
        s (None: no picture).
    stale_cameras : tuple of str
        Cameras without a picture younger than ``max_age_s``.
    checked_at : float
        Client monotonic time of the decision, s.
    """

    frames: Optional[Tuple[Frame, ...]]
    reason: str
    spread_s: Optional[float]
    ages_s: Tuple[Optional[float], ...]
    stale_cameras: Tuple[str, ...]
    checked_at: float

    @property
    def ok(self) -> bool:
        """True when a synchronised set was found."""
        return self.frames is not None

    def __bool__(self) -> bool:
        return self.ok

    @property
    def seqs(self) -> Optional[Tuple[int, ...]]:
        """Client sequence numbers of the frames (identifies the set), None when refused."""
        return None if self.frames is None else tuple(f.seq for f in self.frames)


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.0f} ms"


class SyncedRig:
    """N cameras read concurrently; synchronised sets on demand.

    Parameters
    ----------
    cameras : sequence of MjpegCamera
        The cameras (the chapter's rig has three); anything with ``name``, ``recent()``,
        ``health()``, ``start()``, ``stop()`` and ``add_listener()`` works.
    sync_tolerance_s : float
        Largest accepted spread of the pictures' times within a set, s. Less than a frame period
        (50 ms at 20 fps) so that two pictures of different capture ticks never pair.
    max_age_s : float
        Oldest accepted picture content at decision time, s.
    check_server_clocks : bool
        Also demand that server timestamps agree within ``sync_tolerance_s`` when every frame of
        a set carries one.
    """

    def __init__(
        self,
        cameras: Sequence[MjpegCamera],
        sync_tolerance_s: float = 0.025,
        max_age_s: float = 0.2,
        *,
        check_server_clocks: bool = True,
    ):
        cameras = list(cameras)
        if not cameras:
            raise ValueError("SyncedRig needs at least one camera")
        names = [c.name for c in cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique (they name cameras in refusals): {names}")
        if not sync_tolerance_s > 0 or not max_age_s > 0:
            raise ValueError(f"sync_tolerance_s and max_age_s must be > 0, got {sync_tolerance_s} and {max_age_s}")
        self.cameras = cameras
        self.sync_tolerance_s = float(sync_tolerance_s)
        self.max_age_s = float(max_age_s)
        self.check_server_clocks = check_server_clocks
        self._new_frame = threading.Condition()
        for camera in cameras:
            camera.add_listener(self._on_frame)

    @classmethod
    def from_urls(
        cls,
        urls: Sequence[str],
        username: Optional[str] = None,
        password: Optional[str] = None,
        sync_tolerance_s: float = 0.025,
        max_age_s: float = 0.2,
        **camera_options,
    ) -> "SyncedRig":
        """A rig of :class:`MjpegCamera` named ``cam1..camN`` (not started)."""
        cameras = [
            MjpegCamera(url, username, password, name=f"cam{i + 1}", **camera_options) for i, url in enumerate(urls)
        ]
        return cls(cameras, sync_tolerance_s, max_age_s)

    def _on_frame(self, frame: Frame) -> None:
        with self._new_frame:
            self._new_frame.notify_all()

    def start(self) -> "SyncedRig":
        for camera in self.cameras:
            camera.start()
        return self

    def stop(self) -> None:
        for camera in self.cameras:
            camera.stop()
        with self._new_frame:
            self._new_frame.notify_all()

    def __enter__(self) -> "SyncedRig":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def health(self) -> List[CameraHealth]:
        """Health of every camera, in rig order."""
        return [camera.health() for camera in self.cameras]

    # -- the decision ----------------------------------------------------------------------
    def latest(self, now: Optional[float] = None) -> SyncResult:
        """The freshest synchronised set, or a refusal with its reason.

        Parameters
        ----------
        now : float, optional
            Decision time on the client monotonic clock, s (default: now).
        """
        now = time.monotonic() if now is None else float(now)
        recents = [camera.recent() for camera in self.cameras]
        ages = tuple(None if not r else now - r[-1].captured_at for r in recents)
        fresh = [
            [f for f in r if not f.late and now - f.captured_at <= self.max_age_s and f.content_since <= now]
            for r in recents
        ]
        stale = [i for i, candidates in enumerate(fresh) if not candidates]
        if stale:
            names = tuple(self.cameras[i].name for i in stale)
            reasons = "; ".join(self._why_stale(i, recents[i], now) for i in stale)
            return SyncResult(None, f"stale: {reasons}", None, ages, names, now)

        best_failed = None  # (arrival spread, set) of the freshest set failing the clock check
        anchors = sorted(
            ((f.content_since, i, f) for i, cands in enumerate(fresh) for f in cands),
            key=lambda item: item[0],
            reverse=True,
        )
        for t_anchor, i_anchor, anchor in anchors:
            chosen = []
            for i, candidates in enumerate(fresh):
                if i == i_anchor:
                    chosen.append(anchor)
                    continue
                inside = [f for f in candidates if t_anchor <= f.content_since <= t_anchor + self.sync_tolerance_s]
                if not inside:
                    break
                chosen.append(min(inside, key=lambda f: f.content_since))
            else:
                spread = max(f.content_since for f in chosen) - t_anchor
                if self._clocks_agree(chosen):
                    return SyncResult(tuple(chosen), "", spread, ages, (), now)
                if best_failed is None:
                    best_failed = (spread, chosen)
        if best_failed is not None:
            spread, chosen = best_failed
            return SyncResult(None, self._why_clocks(chosen), spread, ages, (), now)
        newest = [r[-1] for r in fresh]
        spread = max(f.content_since for f in newest) - min(f.content_since for f in newest)
        lagging = min(range(len(newest)), key=lambda i: newest[i].content_since)
        detail = ", ".join(f"{c.name} {_ms(now - f.content_since)} old" for c, f in zip(self.cameras, newest))
        reason = (
            f"unsynchronised: no set within the sync tolerance of "
            f"{_ms(self.sync_tolerance_s)} among pictures younger than "
            f"{_ms(self.max_age_s)}; newest pictures spread {_ms(spread)} ({detail}); "
            f"{self.cameras[lagging].name} lags"
        )
        return SyncResult(None, reason, spread, ages, (), now)

    def wait(self, timeout_s: float = 1.0, after: Optional[SyncResult] = None) -> SyncResult:
        """Block until a set whose every frame is newer than ``after``'s, or until the timeout.

        Returns the new set, or (on timeout) a refusal whose reason says why none came.
        """
        deadline = time.monotonic() + timeout_s
        previous = None if after is None or not after.ok else after.seqs
        while True:
            result = self.latest()
            if result.ok and (previous is None or all(a > b for a, b in zip(result.seqs, previous))):
                return result
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                if result.ok:  # a set exists, but it is the one the caller already has
                    return SyncResult(
                        None,
                        f"no new set within {_ms(timeout_s)}: the newest "
                        "synchronised set is the one already handed out",
                        result.spread_s,
                        result.ages_s,
                        (),
                        result.checked_at,
                    )
                return result
            with self._new_frame:
                self._new_frame.wait(min(remaining, 0.05))

    # -- explanations ----------------------------------------------------------------------
    def _why_stale(self, index: int, recent: List[Frame], now: float) -> str:
        camera = self.cameras[index]
        health = camera.health()
        if not recent:
            text = f"{camera.name} has no picture yet"
        else:
            newest = recent[-1]
            if newest.late and now - newest.captured_at <= self.max_age_s:
                text = f"{camera.name} newest picture {newest.late_reason}"
            elif newest.repeated:
                text = (
                    f"{camera.name} repeats one picture: content {_ms(now - newest.captured_at)}"
                    f" old although delivered {_ms(now - newest.timestamp)} ago (frozen camera)"
                )
                text += f" > max age {_ms(self.max_age_s)}"
            else:
                text = f"{camera.name} newest picture is {_ms(now - newest.captured_at)} old"
                if newest.late:
                    text += f"; it {newest.late_reason};"
                text += f" > max age {_ms(self.max_age_s)}"
        text += f" (state {health.state}"
        if health.last_data_age_s is not None and health.last_data_age_s > self.max_age_s:
            text += f", no bytes for {_ms(health.last_data_age_s)}: stalled stream"
        text += f", {health.reconnects} reconnects, {health.decode_errors} decode errors"
        if health.last_error:
            text += f", last error: {health.last_error}"
        return text + ")"

    def _clocks_agree(self, frames: Sequence[Frame]) -> bool:
        if not self.check_server_clocks or any(f.server_timestamp is None for f in frames):
            return True
        stamps = [f.server_timestamp for f in frames]
        return max(stamps) - min(stamps) <= self.sync_tolerance_s

    def _why_clocks(self, frames: Sequence[Frame]) -> str:
        offsets = [f.content_since - f.server_timestamp for f in frames]
        centre = median(offsets)
        outlier = max(range(len(frames)), key=lambda i: abs(offsets[i] - centre))
        stamps = [f.server_timestamp for f in frames]
        arrival_spread = max(f.content_since for f in frames) - min(f.content_since for f in frames)
        return (
            f"unsynchronised clocks: pictures arrived within {_ms(arrival_spread)} but their "
            f"server timestamps spread {_ms(max(stamps) - min(stamps))} > tolerance "
            f"{_ms(self.sync_tolerance_s)}; {self.cameras[outlier].name}'s clock is off by "
            f"{_ms(centre - offsets[outlier])} relative to the others "
            "(skewed camera clock, or pictures of different instants)"
        )
