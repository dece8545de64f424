# Generated from the compiled module by pybind11-stubgen (make stubs); do not edit by hand.
"""
assys C++ core: camera model, epipolar geometry, triangulation, CSS corners, matching
"""

from __future__ import annotations

import collections.abc
import typing

import numpy
import numpy.typing

__all__: list[str] = [
    "CameraModel",
    "CssParams",
    "MatchOptions",
    "ViewMatcher",
    "decompose_projection_matrix",
    "detect_corners_css",
    "detect_edges_css",
    "epipolar_lines",
    "fundamental_from_cameras",
    "intersect_lines",
    "triangulate",
]

class CameraModel:
    """
    Pinhole camera with OpenCV-order distortion; cam_from_world pose.
    """
    def __init__(
        self,
        K: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"],
        dist: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[m, 1]"],
        R: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"],
        t: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"],
        width: typing.SupportsInt | typing.SupportsIndex,
        height: typing.SupportsInt | typing.SupportsIndex,
    ) -> None: ...
    def center_in_world(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]: ...
    def distort_pixels(
        self, ideal: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]", "flags.c_contiguous"]
    ) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]"]:
        """
        Ideal pixels (N,2) -> distorted pixels (N,2).
        """
    def project(
        self, points_world: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]", "flags.c_contiguous"]
    ) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]"]:
        """
        World points (N,3) mm -> distorted pixels (N,2); NaN behind the camera.
        """
    def projection_matrix(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 4]"]: ...
    def undistort_pixels(
        self,
        distorted: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]", "flags.c_contiguous"],
        max_iterations: typing.SupportsInt | typing.SupportsIndex = 20,
        tolerance: typing.SupportsFloat | typing.SupportsIndex = 1e-14,
    ) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]"], int]:
        """
        Distorted pixels (N,2) -> (ideal pixels (N,2), number of rows that did not converge).
        """
    @property
    def K(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]: ...
    @property
    def R(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]: ...
    @property
    def dist(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[5, 1]"]: ...
    @property
    def height(self) -> int: ...
    @property
    def t(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]: ...
    @property
    def width(self) -> int: ...

class CssParams:
    """
    Parameters of the He & Yung CSS corner detector; defaults are the MATLAB reference's. Construct with keywords.
    """

    __hash__: typing.ClassVar[None] = None
    endpoints: bool
    subpixel: bool
    t_junctions: bool
    def __copy__(self) -> CssParams: ...
    def __deepcopy__(self, arg0: dict) -> CssParams: ...
    def __eq__(self, arg0: typing.Any) -> bool: ...
    def __init__(self, **kwargs) -> None: ...
    def __repr__(self) -> str: ...
    def to_dict(self) -> dict:
        """
        All parameters as a dict (keyword arguments of CssParams).
        """
    def validate(self) -> None:
        """
        Raise ValueError naming the first out-of-range parameter.
        """
    @property
    def canny_high(self) -> float: ...
    @canny_high.setter
    def canny_high(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def canny_low(self) -> float: ...
    @canny_low.setter
    def canny_low(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def canny_low_percentile(self) -> float: ...
    @canny_low_percentile.setter
    def canny_low_percentile(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def canny_sigma(self) -> float: ...
    @canny_sigma.setter
    def canny_sigma(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def curvature_quantum(self) -> float: ...
    @curvature_quantum.setter
    def curvature_quantum(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def endpoint_min_distance(self) -> float: ...
    @endpoint_min_distance.setter
    def endpoint_min_distance(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def gap_size(self) -> int: ...
    @gap_size.setter
    def gap_size(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None: ...
    @property
    def gaussian_die_off(self) -> float: ...
    @gaussian_die_off.setter
    def gaussian_die_off(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def loop_end_distance(self) -> float: ...
    @loop_end_distance.setter
    def loop_end_distance(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def max_corner_angle(self) -> float: ...
    @max_corner_angle.setter
    def max_corner_angle(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def min_curve_length_ratio(self) -> float: ...
    @min_curve_length_ratio.setter
    def min_curve_length_ratio(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def round_corner_ratio(self) -> float: ...
    @round_corner_ratio.setter
    def round_corner_ratio(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def sigma(self) -> float: ...
    @sigma.setter
    def sigma(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def subpixel_arm_length(self) -> int: ...
    @subpixel_arm_length.setter
    def subpixel_arm_length(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None: ...
    @property
    def subpixel_arm_skip(self) -> int: ...
    @subpixel_arm_skip.setter
    def subpixel_arm_skip(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None: ...
    @property
    def subpixel_half_window(self) -> int: ...
    @subpixel_half_window.setter
    def subpixel_half_window(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None: ...
    @property
    def subpixel_max_residual(self) -> float: ...
    @subpixel_max_residual.setter
    def subpixel_max_residual(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def subpixel_max_shift(self) -> float: ...
    @subpixel_max_shift.setter
    def subpixel_max_shift(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def subpixel_zero_zone(self) -> int: ...
    @subpixel_zero_zone.setter
    def subpixel_zero_zone(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None: ...
    @property
    def t_junction_radius(self) -> float: ...
    @t_junction_radius.setter
    def t_junction_radius(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...

class MatchOptions:
    def __init__(self) -> None: ...
    @property
    def ambiguity_margin_px(self) -> float: ...
    @ambiguity_margin_px.setter
    def ambiguity_margin_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def ambiguity_ratio(self) -> float: ...
    @ambiguity_ratio.setter
    def ambiguity_ratio(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def min_sin_angle(self) -> float: ...
    @min_sin_angle.setter
    def min_sin_angle(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...
    @property
    def min_views(self) -> int: ...
    @min_views.setter
    def min_views(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None: ...
    @property
    def tol_px(self) -> float: ...
    @tol_px.setter
    def tol_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None: ...

class ViewMatcher:
    """
    Epipolar N-view corner matcher for fixed cameras.
    """
    def __init__(self, cameras: collections.abc.Sequence[CameraModel]) -> None: ...
    def fundamental(
        self, i: typing.SupportsInt | typing.SupportsIndex, j: typing.SupportsInt | typing.SupportsIndex
    ) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]: ...
    def match(
        self,
        corners: collections.abc.Sequence[typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[m, 2]"]],
        options: MatchOptions = ...,
        undistort: bool = True,
    ) -> tuple:
        """
        -> (index (M, n_views) int32, -1 = no match; cost_px (M,)).
        """
    @property
    def num_views(self) -> int: ...

def decompose_projection_matrix(P: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 4]"]) -> typing.Any:
    """
    P (3,4) -> (K, R, t) with K(2,2)=1, det R = +1; None if the left 3x3 block is singular.
    """

def detect_corners_css(
    image: numpy.typing.NDArray[numpy.uint8], params: CssParams, roi: typing.Any = None
) -> numpy.typing.NDArray[numpy.float64]:
    """
    He & Yung CSS corners of a uint8 HxW grey or HxWx3 BGR image; (N, 2) float64 (x, y) pixels of the full image. roi: None or (x, y, width, height).
    """

def detect_edges_css(image: numpy.typing.NDArray[numpy.uint8], params: CssParams) -> numpy.typing.NDArray[numpy.uint8]:
    """
    Stage 1 of the detector: the binary edge map (uint8 HxW, 0/255) of a grey image.
    """

def epipolar_lines(
    F: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"],
    points: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]", "flags.c_contiguous"],
) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]"]:
    """
    Lines F x (N,3), normalized so a^2 + b^2 = 1.
    """

def fundamental_from_cameras(
    cam_a: CameraModel, cam_b: CameraModel
) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
    """
    F (3,3) with x_b^T F x_a = 0 in ideal pixels, unit Frobenius norm.
    """

def intersect_lines(
    l1: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"],
    l2: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"],
    min_sin_angle: typing.SupportsFloat | typing.SupportsIndex = 1e-09,
) -> tuple[bool, typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"], float]:
    """
    (ok, point (2,), |sin angle|) of two normalized lines.
    """

def triangulate(
    cameras: collections.abc.Sequence[CameraModel],
    pixels: collections.abc.Sequence[typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[m, 2]"]],
    undistort: bool = True,
) -> tuple[
    typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]"],
    typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, n]"],
    numpy.typing.NDArray[numpy.bool],
    numpy.typing.NDArray[numpy.bool],
]:
    """
    N-view DLT: (points (N,3), reprojection_error (N,V), in_front (N,), valid (N,)).
    """

class ClearanceModel:
    """C++ core of assys.avoidance.clearance.ClearanceModel (use that class)."""
    def __init__(
        self,
        boxes: collections.abc.Sequence[tuple[tuple[float, float, float], tuple[float, float, float], float]],
        tool_length_mm: float,
        tool_radius_mm: float,
        clearance_mm: float,
        floor_z_mm: float,
        floor_clearance_mm: float,
        reach_mm: float,
        shoulder_height_mm: float,
        wrist_offset_mm: float,
    ) -> None: ...
    def motion_is_clear(
        self,
        p0: tuple[float, float, float],
        q0: tuple[float, float, float, float],
        p1: tuple[float, float, float],
        q1: tuple[float, float, float, float],
        resolution_mm: float = 0.02,
        max_evaluations: int = 4000,
    ) -> tuple[bool, str]: ...
    def slack(
        self, k: int, p: tuple[float, float, float], z: tuple[float, float, float], exact: bool = True
    ) -> float: ...
    def pose_slacks(self, p: tuple[float, float, float], q: tuple[float, float, float, float]) -> list[float]: ...
    def box_clearance(self, p: tuple[float, float, float], q: tuple[float, float, float, float]) -> float: ...
    def min_box_clearance(
        self,
        points: collections.abc.Sequence[tuple[float, float, float]],
        quats: collections.abc.Sequence[tuple[float, float, float, float]],
    ) -> float: ...
    def nearest_box(self, p: tuple[float, float, float]) -> tuple[int, float]: ...
    def box_point_distance(self, k: int, p: tuple[float, float, float]) -> float: ...
    def box_segment_distance(self, k: int, p0: tuple[float, float, float], p1: tuple[float, float, float]) -> float: ...
    @property
    def n_constraints(self) -> int: ...
    @property
    def required(self) -> float: ...
    @property
    def wrist_lever(self) -> float: ...

def segment_box_distance(
    p0: tuple[float, float, float],
    p1: tuple[float, float, float],
    center_mm: tuple[float, float, float],
    size_mm: tuple[float, float, float],
    yaw_deg: float,
) -> float:
    """
    Exact distance (mm) between the world segment p0 p1 and a z-rotated box (0 when they meet).
    """

class RouteView:
    """The governing box seen from the TCP (assys/route.hpp governingView), for one plan."""
    def __init__(
        self, model: ClearanceModel, influence_mm: float, line_slack_mm: float, far_mm: float = 1000000.0
    ) -> None: ...
    def view(self, p: tuple[float, float, float], goal: tuple[float, float, float]) -> tuple: ...
    def inputs(self, p: tuple[float, float, float], goal: tuple[float, float, float]) -> tuple: ...
    @property
    def corner_ok(self) -> list[tuple[bool, bool, bool, bool]]: ...

def route_lengths(
    u: tuple[float, float, float],
    g: tuple[float, float, float],
    hx: float,
    hy: float,
    hz: float,
    corner_ok: tuple[bool, bool, bool, bool] = (True, True, True, True),
) -> tuple[float, float, float]: ...
def quat_rotate_towards(
    q: tuple[float, float, float, float], target_dir: tuple[float, float, float], max_angle_rad: float
) -> tuple[float, float, float, float]: ...
def python_norm(values: collections.abc.Sequence[float]) -> float: ...
def plan_arrays(
    model: ClearanceModel,
    points: collections.abc.Sequence[tuple[float, float, float]],
    quats: collections.abc.Sequence[tuple[float, float, float, float]],
    decimation: int,
) -> tuple[
    numpy.typing.NDArray[numpy.float64],
    numpy.typing.NDArray[numpy.float64],
    numpy.typing.NDArray[numpy.int64],
    numpy.typing.NDArray[numpy.float64],
    numpy.typing.NDArray[numpy.float64],
    float,
]: ...

__version__: str = "0.1.0"
