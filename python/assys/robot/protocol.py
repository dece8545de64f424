"""The assys line protocol (ASSYS/1) spoken between the PC and the KAREL server: a pure codec.

Owns the wire format of ``docs/robot-protocol.md``: line framing, the message grammar, the
fixed-point numbers, the verbs, states and error codes. No sockets here: the client
(:mod:`assys.robot.assys_link`), the virtual controller and the KAREL programs all follow these
rules, and every parser here raises :class:`ProtocolError` (never anything else) on bad input.

A line is ``<seq> <VERB> [field ...]`` in printable ASCII, single spaces, ended by LF (a CR
before the LF is tolerated). Numbers are fixed-point integers: 1 unit = 0.001 mm, 0.001 deg or
0.001 mm/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "PROTOCOL_NAME",
    "PROTOCOL_VERSION",
    "MAX_LINE_BYTES",
    "MAX_SEQ",
    "FIXED_SCALE",
    "MAX_FIXED",
    "REQUEST_VERBS",
    "CONTROLLER_VERBS",
    "EVENT_NAMES",
    "STATES",
    "ERROR_CODES",
    "ProtocolError",
    "Message",
    "LineFramer",
    "next_seq",
    "parse_fixed",
    "format_fixed",
    "parse_int",
    "parse_line",
    "format_line",
    "encode_pose",
    "decode_pose",
    "parse_request",
]

PROTOCOL_NAME = "ASSYS"
PROTOCOL_VERSION = 1
MAX_LINE_BYTES = 160
"""Longest line body in bytes, without the LF (fits a KAREL STRING[254] with room to spare)."""
MAX_SEQ = 99_999_999
"""Sequence numbers run 1..MAX_SEQ and wrap back to 1."""
FIXED_SCALE = 1000
"""Fixed-point scale: 1 unit = 0.001 mm (positions), 0.001 deg (angles), 0.001 mm/s (speeds)."""
MAX_FIXED = 2_000_000_000
"""Largest fixed-point magnitude: fits a 32-bit KAREL INTEGER (2000 m, 2e6 deg)."""

# verb -> (min fields, max fields) for requests PC -> controller
REQUEST_VERBS = {
    "HELLO": (2, 2),  # HELLO ASSYS <version>
    "PING": (0, 0),
    "POSE": (0, 0),
    "STATUS": (0, 0),
    "HOLD": (0, 0),
    "PATH": (2, 2),  # PATH <count> <speed>
    "PT": (7, 7),  # PT <index> x y z w p r
    "RESUME": (0, 0),
    "BYE": (0, 0),
}
CONTROLLER_VERBS = ("ACK", "ERR", "EVT")
EVENT_NAMES = ("HELD", "WAYPT", "DONE", "FAULT")
STATES = ("IDLE", "REGULAR", "HOLDING", "HELD", "PATH", "DONE")
ERROR_CODES = {
    "SYNTAX": "line does not follow '<seq> <VERB> [fields]'",
    "TOOLONG": "line longer than MAX_LINE_BYTES; discarded up to the next LF",
    "NUMBER": "a field is not a valid fixed-point integer",
    "UNKNOWN": "unknown verb",
    "ARGS": "wrong number of fields for the verb",
    "SEQ": "sequence number is not the expected one; command not executed",
    "VERSION": "protocol name or version not supported",
    "NOHELLO": "command before the HELLO handshake",
    "STATE": "command not allowed in the current state",
    "RANGE": "target outside the configured workspace",
    "REACH": "target or straight line to it not reachable by the arm",
    "SPEED": "speed outside the allowed range",
    "ORDER": "path point index out of order",
    "FAULT": "controller fault; robot held",
}

_VERB_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZ")
_DIGITS = frozenset("0123456789")


class ProtocolError(ValueError):
    """A line or field breaks the protocol.

    Parameters
    ----------
    code : str
        One of :data:`ERROR_CODES`.
    detail : str
        Human-readable explanation (printable ASCII).
    seq : int
        Sequence number of the offending line if it could be read, else 0.
    """

    def __init__(self, code: str, detail: str, seq: int = 0):
        if code not in ERROR_CODES:
            raise ValueError(f"unknown protocol error code {code!r}")
        super().__init__(f"{code}: {detail}")
        self.code = code
        self.detail = _printable(detail)
        self.seq = seq


def _printable(text: str) -> str:
    return "".join(ch if " " <= ch <= "~" else "?" for ch in str(text))[:100]


@dataclass(frozen=True)
class Message:
    """One parsed line.

    Attributes
    ----------
    seq : int
        Sender's sequence number, 1..MAX_SEQ.
    verb : str
        Upper-case verb.
    fields : tuple of str
        The remaining space-separated fields.
    """

    seq: int
    verb: str
    fields: tuple = ()


def next_seq(seq: int) -> int:
    """The sequence number following ``seq`` (wraps from MAX_SEQ to 1)."""
    return 1 if seq >= MAX_SEQ else seq + 1


def parse_int(token: str, low: int, high: int, what: str) -> int:
    """A plain decimal integer field within ``[low, high]``.

    Raises
    ------
    ProtocolError
        ``NUMBER`` if it is not an optionally signed run of 1-10 digits or is out of range.
    """
    body = token[1:] if token.startswith("-") else token
    if not body or len(body) > 10 or not set(body) <= _DIGITS:
        raise ProtocolError("NUMBER", f"{what} must be a decimal integer, got {token[:20]!r}")
    value = int(token)
    if not low <= value <= high:
        raise ProtocolError("NUMBER", f"{what} must be in [{low}, {high}], got {value}")
    return value


def parse_fixed(token: str, what: str = "value") -> float:
    """A fixed-point field to a float (mm, deg or mm/s).

    Raises
    ------
    ProtocolError
        ``NUMBER`` unless the token is an integer with magnitude <= MAX_FIXED.
    """
    return parse_int(token, -MAX_FIXED, MAX_FIXED, what) / FIXED_SCALE


def format_fixed(value: float) -> str:
    """A float (mm, deg or mm/s) to a fixed-point field, rounded to the nearest unit.

    Raises
    ------
    ValueError
        If the value is not finite or its magnitude exceeds MAX_FIXED units.
    """
    if not np.isfinite(value):
        raise ValueError(f"cannot encode non-finite value {value}")
    units = int(round(float(value) * FIXED_SCALE))
    if abs(units) > MAX_FIXED:
        raise ValueError(f"value {value} exceeds the fixed-point range +-{MAX_FIXED / FIXED_SCALE}")
    return str(units)


def parse_line(line: bytes | str) -> Message:
    """Parse one line body (without the LF; a trailing CR is ignored).

    Raises
    ------
    ProtocolError
        ``TOOLONG``, ``SYNTAX`` (non-ASCII, control characters, double spaces, bad sequence
        number or verb). The error carries the sequence number whenever it could be read.
    """
    if isinstance(line, str):
        try:
            line = line.encode("ascii")
        except UnicodeEncodeError:
            raise ProtocolError("SYNTAX", "line is not ASCII") from None
    if line.endswith(b"\r"):
        line = line[:-1]
    if len(line) > MAX_LINE_BYTES:
        raise ProtocolError("TOOLONG", f"line of {len(line)} bytes exceeds {MAX_LINE_BYTES}")
    if any(b < 0x20 or b > 0x7E for b in line):
        raise ProtocolError("SYNTAX", "line holds non-printable or non-ASCII bytes")
    text = line.decode("ascii")
    tokens = text.split(" ")
    seq_token = tokens[0]
    if not seq_token or len(seq_token) > 8 or not set(seq_token) <= _DIGITS or int(seq_token) == 0:
        raise ProtocolError("SYNTAX", f"sequence number must be 1..{MAX_SEQ}, got {seq_token[:20]!r}")
    seq = int(seq_token)
    if "" in tokens:
        raise ProtocolError("SYNTAX", "fields must be separated by single spaces", seq)
    if len(tokens) < 2:
        raise ProtocolError("SYNTAX", "missing verb", seq)
    verb = tokens[1]
    if len(verb) > 8 or not set(verb) <= _VERB_CHARS:
        raise ProtocolError("SYNTAX", f"verb must be 1-8 upper-case letters, got {verb[:20]!r}", seq)
    return Message(seq, verb, tuple(tokens[2:]))


def format_line(seq: int, verb: str, *fields) -> bytes:
    """Encode one line, LF included.

    Raises
    ------
    ValueError
        If the sequence number, verb or a field would break the grammar or the length limit.
    """
    if not 1 <= int(seq) <= MAX_SEQ:
        raise ValueError(f"sequence number must be 1..{MAX_SEQ}, got {seq}")
    if not verb or len(verb) > 8 or not set(verb) <= _VERB_CHARS:
        raise ValueError(f"verb must be 1-8 upper-case letters, got {verb!r}")
    parts = [str(int(seq)), verb]
    for field in fields:
        text = str(field)
        if not text or " " in text or any(not " " < ch <= "~" for ch in text):
            raise ValueError(f"field {text!r} must be non-empty printable ASCII without spaces")
        parts.append(text)
    body = " ".join(parts).encode("ascii")
    if len(body) > MAX_LINE_BYTES:
        raise ValueError(f"line of {len(body)} bytes exceeds {MAX_LINE_BYTES}")
    return body + b"\n"


def encode_pose(pose) -> list:
    """Pose ``(x, y, z, W, P, R)`` (mm, deg), shape (6,), to 6 fixed-point fields."""
    values = np.asarray(pose, dtype=float).reshape(-1)
    if values.shape != (6,):
        raise ValueError(f"pose must have 6 values (x, y, z, W, P, R), got shape {values.shape}")
    return [format_fixed(v) for v in values]


def decode_pose(fields) -> np.ndarray:
    """6 fixed-point fields to a pose (6,) in mm and degrees.

    Raises
    ------
    ProtocolError
        ``ARGS`` for a wrong field count, ``NUMBER`` for a bad value or an angle beyond
        +-360 degrees.
    """
    fields = tuple(fields)
    if len(fields) != 6:
        raise ProtocolError("ARGS", f"a pose needs 6 fields (x y z w p r), got {len(fields)}")
    pose = np.array([parse_fixed(t, name) for t, name in zip(fields, "xyzwpr")])
    if np.any(np.abs(pose[3:]) > 360.0):
        raise ProtocolError("NUMBER", f"W, P, R must be within +-360 deg, got {pose[3:].tolist()}")
    return pose


def parse_request(message: Message) -> tuple:
    """Validate a PC -> controller request and decode its fields.

    Returns
    -------
    tuple
        Decoded arguments: HELLO -> (name, version); PATH -> (count, speed_mm_s);
        PT -> (index, pose (6,)); others -> ().

    Raises
    ------
    ProtocolError
        ``UNKNOWN`` for an unknown verb, ``ARGS``/``NUMBER``/``VERSION`` for bad fields.
    """
    verb, fields = message.verb, message.fields
    if verb not in REQUEST_VERBS:
        raise ProtocolError("UNKNOWN", f"unknown verb {verb}", message.seq)
    low, high = REQUEST_VERBS[verb]
    if not low <= len(fields) <= high:
        raise ProtocolError("ARGS", f"{verb} takes {low} field(s), got {len(fields)}", message.seq)
    try:
        if verb == "HELLO":
            version = parse_int(fields[1], 0, 9999, "version")
            if fields[0] != PROTOCOL_NAME or version != PROTOCOL_VERSION:
                raise ProtocolError(
                    "VERSION", f"controller speaks {PROTOCOL_NAME} {PROTOCOL_VERSION}, got {fields[0][:10]} {version}"
                )
            return (fields[0], version)
        if verb == "PATH":
            return (parse_int(fields[0], 1, 9999, "point count"), parse_fixed(fields[1], "speed"))
        if verb == "PT":
            return (parse_int(fields[0], 1, 9999, "point index"), decode_pose(fields[1:]))
    except ProtocolError as error:
        raise ProtocolError(error.code, error.detail, message.seq) from None
    return ()


class LineFramer:
    """Split a byte stream into protocol lines, whatever the TCP segmentation.

    Feed it whatever ``recv`` returned; it yields complete lines (without LF) and
    :class:`ProtocolError` objects (``TOOLONG``) in stream order. A line longer than
    ``max_bytes`` is discarded up to its LF and reported once, so a peer flooding without
    newlines costs bounded memory.
    """

    def __init__(self, max_bytes: int = MAX_LINE_BYTES):
        self.max_bytes = int(max_bytes)
        self._buffer = bytearray()
        self._discarding = False

    def feed(self, data: bytes) -> list:
        """Add received bytes; return the completed items (bytes lines or ProtocolError)."""
        items = []
        self._buffer.extend(data)
        while True:
            newline = self._buffer.find(b"\n")
            if newline < 0:
                if len(self._buffer) > self.max_bytes + 1:  # +1: a CR may still precede the LF
                    if not self._discarding:
                        items.append(ProtocolError("TOOLONG", f"line exceeds {self.max_bytes} bytes"))
                    self._discarding = True
                    self._buffer.clear()
                return items
            line = bytes(self._buffer[:newline])
            del self._buffer[: newline + 1]
            if self._discarding:
                self._discarding = False
                continue
            body = line[:-1] if line.endswith(b"\r") else line
            if len(body) > self.max_bytes:
                items.append(ProtocolError("TOOLONG", f"line of {len(line)} bytes exceeds {self.max_bytes}"))
                continue
            items.append(line)
