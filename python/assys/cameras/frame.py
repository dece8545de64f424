"""The unit of acquisition: one decoded camera picture with the times and counters around it.

A :class:`Frame` is what :class:`~assys.cameras.MjpegCamera` hands to the rest of assys. All
client-side times are on this process's monotonic clock (``time.monotonic()``), seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

__all__ = ["Frame"]


@dataclass(frozen=True)
class Frame:
    """One decoded picture from one camera.

    Parameters
    ----------
    image : numpy.ndarray, shape (height, width, 3), dtype uint8
        The picture, BGR channel order (OpenCV's), pixels x right, y down.
    timestamp : float
        Client monotonic time at which the last byte of this picture's JPEG arrived, s.
    seq : int
        Client-side counter of decoded pictures of this camera, from 0, +1 per picture; it keeps
        counting across reconnects, so a gap never happens on the client side.
    server_timestamp : float or None
        Capture time the server sent with the picture (``X-Timestamp`` part header), s, on the
        server's clock; ``None`` when the stream carries none (real AXIS cameras send none).
    server_seq : int or None
        Picture number the server sent (``X-Frame-Number`` part header), ``None`` if absent.
    content_since : float
        Client monotonic time at which this exact picture (byte-identical JPEG) first arrived, s.
        Equal to ``timestamp`` for a live camera; older when the camera repeats a frozen picture,
        so ages computed from it are ages of the *content*, not of the delivery.
    decoded_at : float
        Client monotonic time at which decoding finished, s.
    jpeg : bytes or None
        The JPEG as received (kept so a recorder can store it without re-encoding).
    camera : str
        Name of the camera that produced the frame (for messages).
    captured_at : float or None
        Client monotonic time at which this picture's content would have arrived had nothing
        queued it, s: with ``X-Timestamp``, the server stamp plus the camera's baseline offset
        (the smallest arrival - stamp seen recently, i.e. clock offset plus the best latency);
        for a repeat, that of the first copy; without server stamps, ``content_since``. Ages are
        measured from it, so a picture that waited in a TCP buffer is as old as it really is.
    lag_s : float or None
        How much later than the camera's baseline this picture arrived, s (``timestamp -
        captured_at`` for a fresh picture; None without server stamps).
    late : bool
        The picture arrived behind real time: its lag exceeds the camera's margin, or it came in
        a burst after a silence (pictures that queued up while the reader was blocked). A
        :class:`~assys.cameras.SyncedRig` never hands out a late picture.
    late_reason : str
        Why ``late`` is set ('' if it is not), for refusal messages.
    """

    image: np.ndarray = field(repr=False)
    timestamp: float
    seq: int
    server_timestamp: Optional[float] = None
    server_seq: Optional[int] = None
    content_since: Optional[float] = None
    decoded_at: Optional[float] = None
    jpeg: Optional[bytes] = field(default=None, repr=False)
    camera: str = ""
    captured_at: Optional[float] = None
    lag_s: Optional[float] = None
    late: bool = False
    late_reason: str = ""

    def __post_init__(self):
        image = self.image
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            got = (
                f"{image.dtype} {'x'.join(map(str, image.shape))}"
                if isinstance(image, np.ndarray)
                else type(image).__name__
            )
            raise ValueError(f"Frame.image must be a uint8 HxWx3 BGR array, got {got}")
        if self.content_since is None:
            object.__setattr__(self, "content_since", float(self.timestamp))
        if self.decoded_at is None:
            object.__setattr__(self, "decoded_at", float(self.timestamp))
        if self.captured_at is None:
            object.__setattr__(self, "captured_at", float(self.content_since))

    @property
    def shape(self) -> tuple:
        """``(height, width, 3)`` of the picture."""
        return self.image.shape

    def age(self, now: float) -> float:
        """Age of the picture's content at client monotonic time ``now``, s (from ``captured_at``)."""
        return now - self.captured_at

    @property
    def repeated(self) -> bool:
        """True when this picture is a byte-identical repeat of an earlier one (frozen camera)."""
        return self.content_since < self.timestamp
