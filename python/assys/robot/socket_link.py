"""The one TCP client both robot links are built on: socket, framing, reader, watchdog, heartbeat.

Owns what :class:`~assys.robot.assys_link.AssysLink` (ASSYS/1) and
:class:`~assys.robot.rmi.RmiLink` (FANUC RMI) share, so the safety-relevant parts exist once:

- connect: open the socket (protocol hook), start the reader, handshake (hook), start the
  heartbeat; a failed handshake closes everything again;
- the reader: line framing with the protocol's length limit, each framed line handed to the
  protocol (:meth:`SocketLink._frame`), which says whether it was a complete, valid message;
- the silence watchdog: the link is lost when no complete, valid message arrived for
  :attr:`SocketLink.silence_limit_s`. Bytes that do not make a valid message (garbage, a
  line cut off, an unparsable packet) do not count, so a controller that only sends garbage
  is silent by design, not because some heartbeat reply happens to time out;
- the heartbeat thread calling the protocol's beat (:meth:`SocketLink._beat`) every
  :attr:`SocketLink.heartbeat_s`;
- loss handling: one ``FAULT LINK_LOST`` event per loss, the socket shut down (the controller
  then holds the robot by itself), waiters woken, :attr:`SocketLink.connected` false until
  the next successful :meth:`SocketLink.connect`;
- close: a best-effort goodbye (hook), shutdown, join.
"""

from __future__ import annotations

import math
import socket
import threading
import time

from .link import EventKind, LinkLostError, RobotEvent, RobotLink, RobotLinkError
from .protocol import LineFramer

__all__ = ["SocketLink"]


class SocketLink(RobotLink):
    """A :class:`RobotLink` over one TCP connection; subclasses supply the protocol.

    Parameters
    ----------
    host, port : str, int
        Controller address.
    timeout_s : float
        Reply timeout of every request, s, finite and > 0.
    heartbeat_s : float or None
        Heartbeat period, s (> 0); None lets the handshake set it.
    silence_limit_s : float
        No complete, valid message for this long = link lost, s (> 0); the handshake may
        lower it.

    Notes
    -----
    Subclass hooks, all optional except :meth:`_open`, :meth:`_frame` and :meth:`_beat`:
    ``_open() -> socket`` (connect, raising :class:`LinkLostError`), ``_reset_session()`` (lock
    held, before the reader starts), ``_handshake()`` (reader running, raise a
    :class:`RobotLinkError` to refuse), ``_frame(item) -> bool``, ``_beat()``, ``_goodbye()``
    (best effort before closing a live link), ``_latch_lost()`` and ``_wake()`` (lock held,
    when the link is lost / shut down), ``_closed()`` (after close). ``self._lock`` (a
    condition) guards the link's state; ``self._send_lock`` serialises writers around
    :meth:`_write`.
    """

    PROTOCOL = "robot"
    """Protocol name for messages."""
    MAX_FRAME_BYTES = 160
    """Longest line the framer accepts (without the terminator)."""
    RECV_BYTES = 4096
    POLL_S = 0.05
    """Receive timeout: how often the reader looks at the watchdog when nothing arrives."""

    def __init__(self, host: str, port: int, timeout_s: float, heartbeat_s: float | None, silence_limit_s: float):
        super().__init__()
        self.host, self.port = host, int(port)
        self.timeout_s = float(timeout_s)
        self.heartbeat_s = None if heartbeat_s is None else float(heartbeat_s)
        self.silence_limit_s = float(silence_limit_s)
        for name, value in (
            ("timeout_s", self.timeout_s),
            ("heartbeat_s", self.heartbeat_s),
            ("silence limit", self.silence_limit_s),
        ):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value}")
        self._sock: socket.socket | None = None
        self._send_lock = threading.Lock()
        self._lock = threading.Condition()
        self._alive = False
        self._last_rx = 0.0
        self._threads: list = []
        self._stopping = threading.Event()
        self._loss = ""  # why the link was last lost ("" after a connect)

    # ------------------------------------------------------------ hooks
    def _open(self) -> socket.socket:
        raise NotImplementedError

    def _reset_session(self) -> None:
        """Forget the previous session's state (lock held, before the reader starts)."""

    def _handshake(self) -> None:
        """The protocol's opening exchange (reader running)."""

    def _frame(self, item) -> bool:
        """Handle one framed line (bytes) or framing error (:class:`ProtocolError`); True iff it
        was a complete, valid message (only those feed the silence watchdog)."""
        raise NotImplementedError

    def _beat(self) -> None:
        """One heartbeat."""
        raise NotImplementedError

    def _goodbye(self) -> None:
        """Best-effort farewell before closing a live link."""

    def _latch_lost(self) -> None:
        """Record the loss in the protocol's state (lock held)."""

    def _wake(self) -> None:
        """Release everything waiting for a reply (lock held, link going down)."""

    def _closed(self) -> None:
        """After :meth:`close` (lock not held)."""

    # ------------------------------------------------------------ connection
    @property
    def connected(self) -> bool:
        """Whether the link is up: connected, handshake done or under way, not lost since."""
        return self._alive

    def connect(self) -> None:
        """Connect, start the reader, handshake, start the heartbeat; callable again to reconnect.

        Raises
        ------
        LinkLostError
            Cannot connect or no handshake reply.
        CommandRejectedError
            The controller refused the handshake.
        """
        self.close()
        sock = self._open()
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass
        sock.settimeout(self.POLL_S)
        self._stopping = threading.Event()
        with self._lock:
            self._sock = sock
            self._alive = True
            self._loss = ""
            self._last_rx = time.monotonic()
            self._reset_session()
        reader = threading.Thread(target=self._reader, name=f"{self.PROTOCOL}-reader", daemon=True)
        reader.start()
        self._threads = [reader]
        try:
            self._handshake()
        except RobotLinkError:
            self.close()
            raise
        beat = threading.Thread(target=self._heartbeat, name=f"{self.PROTOCOL}-heartbeat", daemon=True)
        beat.start()
        self._threads.append(beat)

    def close(self) -> None:
        """Say goodbye (best effort) and close; the controller holds the robot."""
        if self._alive and self._sock is not None:
            try:
                self._goodbye()
            except RobotLinkError:
                pass
        self._shutdown()
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=1.0)
        self._threads = []
        self._closed()

    def _shutdown(self) -> None:
        self._stopping.set()
        with self._lock:
            sock, self._sock = self._sock, None
            self._alive = False
            self._wake()
            self._lock.notify_all()
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)  # wakes the reader blocked in recv
            except OSError:
                pass
            try:
                sock.close()
            except OSError:
                pass

    def _lost(self, detail: str) -> None:
        """Declare the link lost (once): latch, report ``FAULT LINK_LOST``, shut the socket."""
        with self._lock:
            if not self._alive:
                return
            # The event is queued before the link reads as down, so whoever sees it down
            # (connected false, a LinkLostError) finds the LINK_LOST event already there.
            self.events.put(RobotEvent(EventKind.FAULT, code="LINK_LOST", message=detail))
            self._loss = detail
            self._alive = False
            self._latch_lost()
            self._lock.notify_all()
        self._shutdown()

    def _down_error(self, doing: str = "") -> LinkLostError:
        """The error for a call on a link that is down, naming the loss if there was one."""
        what = f"{self.PROTOCOL} link is not connected" + (f" ({doing})" if doing else "")
        return LinkLostError(f"{what}: LINK_LOST {self._loss}" if self._loss else what)

    def _write(self, data: bytes) -> None:
        """Send bytes (callers hold ``self._send_lock``); a failed send loses the link."""
        sock = self._sock
        if not self._alive or sock is None:
            raise self._down_error()
        try:
            sock.sendall(data)
        except OSError as error:
            self._lost(f"send failed: {error}")
            raise LinkLostError(f"{self.PROTOCOL} send failed: {error}") from None

    # ------------------------------------------------------------ background
    def _reader(self) -> None:
        try:
            self._read_loop()
        except Exception as error:  # noqa: BLE001 - a dead reader must stop the heartbeat, or the controller never holds
            self._lost(f"reader failed: {error!r}")

    def _read_loop(self) -> None:
        framer = LineFramer(self.MAX_FRAME_BYTES)
        sock = self._sock
        while self._alive:
            try:
                data = sock.recv(self.RECV_BYTES)
            except socket.timeout:
                data = None
            except OSError as error:
                self._lost(f"receive failed: {error}")
                return
            if data == b"":
                self._lost("controller closed the connection")
                return
            if data:
                for item in framer.feed(data):
                    if self._frame(item):
                        self._last_rx = time.monotonic()
            # Checked after every receive, not only when nothing arrives: a stream of garbage
            # never lets recv time out.
            silent_s = time.monotonic() - self._last_rx
            if silent_s > self.silence_limit_s:
                self._lost(
                    f"no valid message from the controller for {silent_s:.3f} s (limit {self.silence_limit_s:.3f} s)"
                )
                return

    def _heartbeat(self) -> None:
        while not self._stopping.wait(self.heartbeat_s):
            if not self._alive:
                return
            try:
                self._beat()
            except RobotLinkError:
                continue  # a loss was reported by _lost; a refused beat is not a loss
            except Exception as error:  # noqa: BLE001 - never leave a half-dead link behind
                self._lost(f"heartbeat failed: {error!r}")
                return
