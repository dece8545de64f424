"""FANUC Remote Motion Interface (RMI, option R912): the packet codec, no sockets.

Owns the wire format of RMI as the operator's manual (B-84184EN) gives it and as both sides
use it (the client :mod:`assys.robot.rmi`, the virtual controller): one JSON object per
packet ended by CRLF, exactly one of ``Communication``, ``Command``, ``Instruction``; the
``Position`` and ``JointAngle`` objects; the RMIT error numbers. Every parser here raises
:class:`RmiProtocolError` (never anything else) on bad input.
"""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = [
    "RMI_CONNECT_PORT",
    "RMI_MAX_OUTSTANDING",
    "RMI_MAX_PACKET_BYTES",
    "RMI_ERROR_BASE",
    "RMI_ERRORS",
    "RmiProtocolError",
    "is_int",
    "rmi_error_id",
    "rmi_error_name",
    "encode_packet",
    "decode_packet",
    "packet_kind",
    "position_from_pose",
    "pose_from_position",
    "joints_from_angles",
    "angles_from_joints",
]

RMI_CONNECT_PORT = 16001
RMI_MAX_OUTSTANDING = 8
RMI_MAX_PACKET_BYTES = 4096
RMI_ERROR_BASE = 2556928
"""ErrorID of alarm RMIT-NNN is RMI_ERROR_BASE + NNN."""

# RMIT numbers (ErrorID = 2556928 + NNN) as named in FANUC's own RMI client table (`kErrorCodes`
# in FANUC-CORPORATION/fanuc_driver, fanuc_libs/rmi/src/rmi.cpp). Which of them a real controller
# returns in each situation below is our reading, not FANUC's statement: see docs/robot-protocol.md.
RMI_ERRORS = {
    "INVALID_UTOOL": 2,  # RMIT-002 Invalid UTool Number
    "INVALID_UFRAME": 3,  # RMIT-003 Invalid UFrame Number
    "NOT_INITIALIZED": 9,  # RMIT-009 RMI is Not Running (instruction before FRC_Initialize)
    "INVALID_PACKET": 13,  # RMIT-013 Invalid RMI Command (not one JSON object / not understood)
    "UNKNOWN_COMMAND": 13,  # RMIT-013 Invalid RMI Command (unknown Communication / Command)
    "INVALID_STATE": 15,  # RMIT-015 Invalid Controller State (another program moves the robot)
    "UNKNOWN_INSTRUCTION": 20,  # RMIT-020 Invalid RMI Instruction
    "INVALID_VALUE": 21,  # RMIT-021 Invalid Value (a field of the wrong type or range)
    "INVALID_POSITION": 23,  # RMIT-023 Invalid Position Data (Position / JointAngle fields)
    "HOLD_STATE": 24,  # RMIT-024 RMI is In HOLD State (after a refused instruction, until FRC_Reset)
    "QUEUE_FULL": 28,  # RMIT-028 Wait for Instruction Done (a 9th instruction outstanding)
    "INVALID_SEQUENCE": 29,  # RMIT-029 Invalid sequence ID number: RMI holds until FRC_Reset
    "INVALID_SPEED_TYPE": 30,  # RMIT-030 Invalid Speed Type
    "INVALID_SPEED": 31,  # RMIT-031 Invalid Speed Value
    "INVALID_TERM_TYPE": 32,  # RMIT-032 Invalid Term Type
    "UNREACHABLE": 36,  # RMIT-036 Invalid Destination Position (outside workspace or reach)
}


class RmiProtocolError(ValueError):
    """A packet breaks the RMI framing or schema.

    Attributes
    ----------
    error : str
        Key of :data:`RMI_ERRORS`.
    """

    def __init__(self, error: str, detail: str):
        super().__init__(f"RMIT-{RMI_ERRORS[error]:03d} {error}: {detail}")
        self.error = error
        self.detail = detail


def is_int(value) -> bool:
    """Whether ``value`` is a JSON integer (not a bool)."""
    return isinstance(value, int) and not isinstance(value, bool)


def rmi_error_id(name: str) -> int:
    """ErrorID for an :data:`RMI_ERRORS` key (2556928 + RMIT number)."""
    return RMI_ERROR_BASE + RMI_ERRORS[name]


def rmi_error_name(error_id: int) -> str:
    """``"RMIT-NNN"`` for an ErrorID (``"OK"`` for 0, ``"ERROR-<id>"`` outside the RMIT range)."""
    if error_id == 0:
        return "OK"
    number = int(error_id) - RMI_ERROR_BASE
    return f"RMIT-{number:03d}" if 0 < number < 1000 else f"ERROR-{error_id}"


def encode_packet(packet: dict) -> bytes:
    """One packet as compact JSON ended by CRLF."""
    return json.dumps(packet, separators=(",", ":"), allow_nan=False).encode("ascii") + b"\r\n"


def decode_packet(line: bytes) -> dict:
    """Parse one packet (a CRLF- or LF-ended line, terminator already removed).

    Raises
    ------
    RmiProtocolError
        ``INVALID_PACKET`` if it is not a single JSON object with exactly one of the keys
        ``Communication``, ``Command``, ``Instruction`` holding a string.
    """
    if len(line) > RMI_MAX_PACKET_BYTES:
        raise RmiProtocolError("INVALID_PACKET", f"packet of {len(line)} bytes exceeds {RMI_MAX_PACKET_BYTES}")
    try:
        packet = json.loads(bytes(line).decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, json.JSONDecodeError, ValueError, RecursionError) as error:
        raise RmiProtocolError("INVALID_PACKET", f"not JSON: {str(error)[:80]}") from None
    if not isinstance(packet, dict):
        raise RmiProtocolError("INVALID_PACKET", f"packet must be a JSON object, got {type(packet).__name__}")
    packet_kind(packet)
    return packet


def _reject_constant(name: str):
    raise ValueError(f"{name} is not allowed in RMI packets")


def packet_kind(packet: dict) -> tuple:
    """``(category, name)`` with category ``Communication``, ``Command`` or ``Instruction``.

    Raises
    ------
    RmiProtocolError
        ``INVALID_PACKET`` unless exactly one category key is present with a string value.
    """
    keys = [key for key in ("Communication", "Command", "Instruction") if key in packet]
    if len(keys) != 1 or not isinstance(packet[keys[0]], str):
        raise RmiProtocolError("INVALID_PACKET", "packet needs exactly one of Communication, Command, Instruction")
    return keys[0], packet[keys[0]]


def _number(mapping, key: str) -> float:
    value = mapping.get(key) if isinstance(mapping, dict) else None
    if not isinstance(value, bool) and isinstance(value, (int, float)):
        try:
            number = float(value)
        except OverflowError:
            number = float("inf")
        if math.isfinite(number) and abs(number) <= 1e7:
            return number
    raise RmiProtocolError("INVALID_POSITION", f"{key} must be a finite number within +-1e7, got {str(value)[:30]}")


def _numbers(mapping, name: str, keys) -> np.ndarray:
    """The values of ``keys`` of the RMI object ``name`` as floats, or ``INVALID_POSITION``."""
    if not isinstance(mapping, dict):
        raise RmiProtocolError("INVALID_POSITION", f"{name} must be an object")
    return np.array([_number(mapping, key) for key in keys])


def position_from_pose(pose) -> dict:
    """Pose (6,) (mm, deg) to an RMI ``Position`` object (extended axes zero)."""
    values = np.asarray(pose, dtype=float).reshape(-1)
    if values.shape != (6,) or not np.all(np.isfinite(values)):
        raise ValueError(f"pose must hold 6 finite values, got {values}")
    position = {key: round(float(v), 3) for key, v in zip(("X", "Y", "Z", "W", "P", "R"), values)}
    position.update(Ext1=0.0, Ext2=0.0, Ext3=0.0)
    return position


def pose_from_position(position) -> np.ndarray:
    """An RMI ``Position`` object to a pose (6,) in mm and degrees.

    Raises
    ------
    RmiProtocolError
        ``INVALID_POSITION`` for a missing or non-numeric X, Y, Z, W, P or R.
    """
    return _numbers(position, "Position", ("X", "Y", "Z", "W", "P", "R"))


def angles_from_joints(joints_deg) -> dict:
    """Joints (6,) in degrees to an RMI ``JointAngle`` object (J7..J9 zero)."""
    values = np.asarray(joints_deg, dtype=float).reshape(-1)
    angles = {f"J{i + 1}": round(float(v), 4) for i, v in enumerate(values)}
    angles.update(J7=0.0, J8=0.0, J9=0.0)
    return angles


def joints_from_angles(angles) -> np.ndarray:
    """An RMI ``JointAngle`` object to joints (6,) in degrees.

    Raises
    ------
    RmiProtocolError
        ``INVALID_POSITION`` for a missing or non-numeric J1..J6.
    """
    return _numbers(angles, "JointAngle", [f"J{i}" for i in range(1, 7)])
