"""The robot link: one interface to the FANUC controller, two protocols.

Owns everything between the supervisor and the robot cabinet that talks to a real device:
:class:`RobotLink` and its events, the assys line protocol for the chapter's KAREL server
(:class:`AssysLink`), FANUC RMI (:class:`RmiLink`), the Arc Mate 100iB kinematics and the KAREL
sources. The virtual controller that serves both protocols on loopback is a fixture:
:mod:`assys.sim.virtual_controller`. See ``docs/robot-protocol.md``.
"""

from .assys_link import AssysLink
from .kinematics import (
    ARC_MATE_100IB_LIMITS,
    DEFAULT_TOOL_POSE,
    ArmKinematics,
    JointLimits,
    UnreachableError,
    link_segments,
)
from .link import (
    CommandRejectedError,
    EventKind,
    LinkLostError,
    RobotEvent,
    RobotFaultError,
    RobotLink,
    RobotLinkError,
    RobotState,
    RobotStatus,
)
from .rmi import RmiLink

__all__ = [
    "RobotLink",
    "RobotEvent",
    "EventKind",
    "RobotState",
    "RobotStatus",
    "RobotLinkError",
    "LinkLostError",
    "CommandRejectedError",
    "RobotFaultError",
    "AssysLink",
    "RmiLink",
    "ArmKinematics",
    "JointLimits",
    "ARC_MATE_100IB_LIMITS",
    "DEFAULT_TOOL_POSE",
    "UnreachableError",
    "link_segments",
]
