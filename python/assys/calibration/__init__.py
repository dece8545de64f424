"""Camera calibration for the cell: intrinsics, extrinsics in the robot base frame, bump check.

The workflow (docs/calibration.md): calibrate each camera's lens with a checkerboard
(:func:`calibrate_intrinsics_from_files`), then place a board at a pose measured in the robot
base frame and solve every camera's ``cam_from_world`` (:func:`calibrate_extrinsics`), which
writes the rig file the rest of assys loads; later, :func:`check_calibration` compares fixed
reference points with their projections and tells whether a camera has been bumped.
"""

from .board import BoardDetection, BoardNotFound, Checkerboard, detect_board, parse_board_size
from .check import (
    CameraCheck,
    CheckResult,
    ReferenceBoard,
    ReferencePoint,
    References,
    check_calibration,
    find_xcorner,
    load_references,
)
from .extrinsics import ExtrinsicsResult, Placement, board_pose_from_touches, calibrate_extrinsics, load_placements
from .intrinsics import (
    CalibrationError,
    IntrinsicsResult,
    RejectedView,
    ViewFit,
    board_coverage,
    calibrate_intrinsics,
    calibrate_intrinsics_from_files,
    detect_views,
)
from .report import extrinsics_report, intrinsics_report, residual_picture

__all__ = [
    "BoardDetection",
    "BoardNotFound",
    "CalibrationError",
    "CameraCheck",
    "CheckResult",
    "Checkerboard",
    "ExtrinsicsResult",
    "IntrinsicsResult",
    "Placement",
    "ReferenceBoard",
    "ReferencePoint",
    "References",
    "RejectedView",
    "ViewFit",
    "board_coverage",
    "board_pose_from_touches",
    "calibrate_extrinsics",
    "calibrate_intrinsics",
    "calibrate_intrinsics_from_files",
    "check_calibration",
    "detect_board",
    "detect_views",
    "extrinsics_report",
    "find_xcorner",
    "intrinsics_report",
    "load_placements",
    "load_references",
    "parse_board_size",
    "residual_picture",
]
