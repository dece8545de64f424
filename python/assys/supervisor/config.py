"""The supervisor's loop and safety settings, as the cell file's ``[supervisor]`` table gives them.

Owns :class:`SupervisorConfig`: every number is checked by :mod:`assys.config_tables` (the same
messages as every other table), the ignored image regions here.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config_tables import check_fields, check_known_keys, dataclass_keys

__all__ = ["SupervisorConfig"]


@dataclass(frozen=True)
class SupervisorConfig:
    """Loop and safety settings (seconds, mm, pixels).

    Parameters
    ----------
    frame_timeout_s : float
        No new synchronised set for this long -> FAULT. About 1.5 frame periods, so that one
        missing set (and no more) is tolerated.
    startup_timeout_s : float
        Cameras and the background model must be ready within this after :meth:`Supervisor.start`.
    clear_frames : int
        Consecutive sets with nothing in view before the cell counts as clear again.
    reconstruct_attempts : int
        Still sets tried in a row before a failed reconstruction is a FAULT.
    uncertainty_factor : float
        The avoidance clearance grows by this multiple of the box's ``uncertainty_mm``.
    avoid_speed_mm_s : float
        TCP speed of the alternative path, mm/s.
    hold_timeout_s : float
        A hold that has not stopped the robot within this is a failed hold.
    erase_margin_px : float
        Pixels added around the projected arm capsules before they are erased.
    ignore_px : tuple of (x, y, w, h)
        Image regions never watched (a camera's text overlay), px.
    leg_check_step_mm : float
        Sampling of the regular program's legs when checking them against a known box, mm.
    new_obstacle_margin_mm : float
        While avoiding known obstacles, a cluster whose footprint comes no closer than this to
        any of them is a new obstacle: the robot is held.
    """

    frame_timeout_s: float = 0.15
    startup_timeout_s: float = 15.0
    clear_frames: int = 5
    reconstruct_attempts: int = 3
    uncertainty_factor: float = 3.0
    avoid_speed_mm_s: float = 250.0
    hold_timeout_s: float = 3.0
    erase_margin_px: float = 12.0
    ignore_px: tuple = ()
    leg_check_step_mm: float = 10.0
    new_obstacle_margin_mm: float = 100.0

    def __post_init__(self):
        check_fields(
            self,
            positive=(
                "frame_timeout_s",
                "startup_timeout_s",
                "avoid_speed_mm_s",
                "hold_timeout_s",
                "leg_check_step_mm",
            ),
            non_negative=("uncertainty_factor", "erase_margin_px", "new_obstacle_margin_mm"),
            integers=("clear_frames", "reconstruct_attempts"),
        )
        regions = []
        for region in self.ignore_px:
            if (
                len(region) != 4
                or not all(isinstance(v, (int, float)) for v in region)
                or region[2] <= 0
                or region[3] <= 0
            ):
                raise ValueError(f"ignore_px entries must be [x, y, w, h] with w, h > 0, got {region!r}")
            regions.append(tuple(float(v) for v in region))
        object.__setattr__(self, "ignore_px", tuple(regions))

    @classmethod
    def from_dict(cls, values: dict, where: str = "supervisor") -> "SupervisorConfig":
        """Build from a mapping (a TOML table); unknown keys and bad values name the key."""
        check_known_keys(values, dataclass_keys(cls), where)
        try:
            return cls(**{k: (tuple(tuple(r) for r in v) if k == "ignore_px" else v) for k, v in values.items()})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"[{where}] {exc}") from None
