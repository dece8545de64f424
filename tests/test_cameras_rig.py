"""SyncedRig decisions on hand-made frame histories with exact ground truth."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from assys.cameras import CameraHealth, Frame, SyncedRig

IMAGE = np.zeros((2, 2, 3), np.uint8)


class FakeCamera:
    """Stands in for MjpegCamera: a fixed history of frames."""

    def __init__(self, name, frames=()):
        self.name = name
        self.frames = list(frames)
        self.listeners = []

    def recent(self):
        return list(self.frames)

    def add_listener(self, callback):
        self.listeners.append(callback)

    def push(self, frame):
        self.frames.append(frame)
        for callback in self.listeners:
            callback(frame)

    def start(self):
        return self

    def stop(self):
        pass

    def health(self):
        return CameraHealth(
            self.name,
            "http://fake",
            "streaming",
            20.0,
            len(self.frames),
            None,
            None,
            0.0,
            0,
            0,
            0,
            None,
            "",
            0,
            0,
            None,
        )


def frame(t, seq, server=None, since=None, name=""):
    return Frame(
        image=IMAGE,
        timestamp=t,
        seq=seq,
        server_timestamp=server,
        content_since=t if since is None else since,
        camera=name,
    )


def rig_of(histories, tolerance=0.025, max_age=0.2, **kw):
    cams = [FakeCamera(f"cam{i + 1}", h) for i, h in enumerate(histories)]
    return SyncedRig(cams, tolerance, max_age, **kw), cams


def test_freshest_set_within_tolerance_is_chosen():
    # 20 fps, arrival jitter a few ms; cam3's picture of tick 10.10 has not arrived yet.
    rig, _ = rig_of(
        [
            [frame(10.002, 0), frame(10.052, 1), frame(10.101, 2)],
            [frame(10.004, 0), frame(10.055, 1), frame(10.103, 2)],
            [frame(10.001, 0), frame(10.058, 1)],
        ]
    )
    result = rig.latest(now=10.110)
    assert result.ok and bool(result)
    assert result.seqs == (1, 1, 1)  # the set of tick 10.05, not a mix of 10.10 and 10.05
    assert result.spread_s == pytest.approx(0.006)
    assert result.ages_s == pytest.approx((0.009, 0.007, 0.052))
    assert result.reason == ""


def test_stale_camera_is_named_with_its_age():
    rig, _ = rig_of([[frame(10.0, 0)], [frame(10.0, 0)], [frame(9.5, 0)]])
    result = rig.latest(now=10.1)
    assert not result.ok and result.frames is None
    assert result.stale_cameras == ("cam3",)
    assert "cam3 newest picture is 600 ms old > max age 200 ms" in result.reason


def test_camera_without_pictures():
    rig, _ = rig_of([[frame(10.0, 0)], [], [frame(10.0, 0)]])
    result = rig.latest(now=10.01)
    assert result.stale_cameras == ("cam2",) and "cam2 has no picture yet" in result.reason


def test_frozen_picture_is_stale_even_when_delivered_just_now():
    # cam2 re-sent the same JPEG at 10.05 and 10.10; its content arrived first at 9.70.
    rig, _ = rig_of(
        [
            [frame(10.05, 0), frame(10.10, 1)],
            [frame(10.05, 7, since=9.70), frame(10.10, 8, since=9.70)],
            [frame(10.05, 0), frame(10.10, 1)],
        ]
    )
    result = rig.latest(now=10.11)
    assert not result.ok and result.stale_cameras == ("cam2",)
    assert "repeats one picture" in result.reason and "410 ms old" in result.reason
    assert "frozen camera" in result.reason


def test_pictures_too_far_apart_are_refused_naming_the_lagging_camera():
    rig, _ = rig_of([[frame(10.00, 0), frame(10.10, 1)], [frame(10.05, 0), frame(10.15, 1)], [frame(10.12, 0)]])
    result = rig.latest(now=10.16)
    assert not result.ok and result.stale_cameras == ()
    assert "unsynchronised" in result.reason and "cam1 lags" in result.reason
    assert "spread 50 ms" in result.reason


def test_skewed_server_clock_is_refused_and_the_camera_named():
    rig, _ = rig_of(
        [[frame(10.003, 0, server=10.000)], [frame(10.004, 0, server=10.000)], [frame(10.005, 0, server=10.300)]]
    )
    result = rig.latest(now=10.01)
    assert not result.ok
    assert "unsynchronised clocks" in result.reason
    # arrival - stamp: 3, 4, -295 ms; median 3 ms; cam3 is off by 3 - (-295) = 298 ms.
    assert "cam3's clock is off by 298 ms" in result.reason
    assert result.spread_s == pytest.approx(0.002)
    unchecked, _ = rig_of(
        [[frame(10.003, 0, server=10.000)], [frame(10.004, 0, server=10.000)], [frame(10.005, 0, server=10.300)]],
        check_server_clocks=False,
    )
    assert unchecked.latest(now=10.01).ok


def test_server_stamps_pick_the_right_pairing_under_jitter():
    # cam2's picture of tick 10.05 arrived late (10.071); its 10.00 picture is within the arrival
    # tolerance of cam1's 10.05 one, but the server stamps show they are different instants.
    rig, _ = rig_of(
        [
            [frame(10.002, 0, server=10.00), frame(10.052, 1, server=10.05)],
            [frame(10.030, 0, server=10.00), frame(10.071, 1, server=10.05)],
        ]
    )
    result = rig.latest(now=10.08)
    assert result.ok and result.seqs == (1, 1)


def test_frames_from_the_future_are_not_used():
    rig, _ = rig_of([[frame(10.0, 0), frame(10.5, 1)], [frame(10.0, 0), frame(10.5, 1)]])
    assert rig.latest(now=10.1).seqs == (0, 0)


def test_wait_never_hands_out_the_same_set_twice():
    rig, cams = rig_of([[frame(10.0, 0)], [frame(10.0, 0)]], max_age=1e9)
    first = rig.wait(timeout_s=0.1)
    assert first.ok and first.seqs == (0, 0)
    again = rig.wait(timeout_s=0.05, after=first)
    assert not again.ok and "already handed out" in again.reason

    def publish():
        cams[0].push(frame(10.05, 1))
        cams[1].push(frame(10.051, 1))

    timer = threading.Timer(0.05, publish)
    timer.start()
    second = rig.wait(timeout_s=2.0, after=first)
    timer.join()
    assert second.ok and second.seqs == (1, 1)


def test_bad_rig_configuration_is_named():
    with pytest.raises(ValueError, match="at least one camera"):
        SyncedRig([], 0.02, 0.2)
    with pytest.raises(ValueError, match="unique"):
        SyncedRig([FakeCamera("a"), FakeCamera("a")], 0.02, 0.2)
    with pytest.raises(ValueError, match="must be > 0"):
        SyncedRig([FakeCamera("a")], 0.0, 0.2)
