"""Conservative voxel occupancy of the guarded volume from the per-pixel labels of all cameras.

Owns the Python face of the C++ occupancy core (``cpp/include/assys/occupancy.hpp``, which states
the safety argument and its assumptions): :class:`Occupancy` (the grid and its per-camera tables,
built once for fixed cameras), :class:`OccupancyResult` and :class:`Cluster` (one set of labels
turned into FREE / OCCUPIED / ROBOT / BLIND voxels and clusters of occupied voxels with
conservative boxes), and :meth:`Occupancy.coverage_summary` (where the cell is seen by fewer than
two cameras).

Rule: a voxel is FREE only if some camera has it in view and sees BACKGROUND or SHADOW over the
whole disc its cube projects to (grown by ``margin_px``); everything else is OCCUPIED
(*unseen = occupied*), except voxels inside the arm's padded capsules (ROBOT) and voxels no camera
can ever see (BLIND, static, reported but not clustered).

Conventions: world frame = robot base frame, mm. Grid arrays are indexed ``[ix, iy, iz]``; voxel
``(i, j, k)`` is the cube from ``origin_mm + (i, j, k) * voxel_mm`` to
``origin_mm + (i + 1, j + 1, k + 1) * voxel_mm``, its centre at ``+ 0.5`` (``origin_mm = min_mm``;
the grid is rounded up to whole voxels, so it may end past ``max_mm`` by less than one voxel).
Labels are uint8 HxW images at each camera's full resolution with the codes of
:mod:`assys.perception.change` (0 BACKGROUND, 1 FOREGROUND, 2 SHADOW, 3 UNKNOWN).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, List, Sequence, Tuple

import numpy as np

from . import _core
from .box import Box
from .geometry import Camera

__all__ = ["FREE", "OCCUPIED", "ROBOT", "BLIND", "Occupancy", "OccupancyResult", "Cluster", "CoverageBand"]

FREE = 0
OCCUPIED = 1
ROBOT = 2
BLIND = 3


@dataclass(frozen=True)
class Cluster:
    """One 26-connected component of OCCUPIED voxels.

    Attributes
    ----------
    voxel_count : int
    volume_mm3 : float
        ``voxel_count * voxel_mm ** 3``.
    box : Box
        Conservative z-rotated box, world frame: contains every voxel cube of the cluster (yaw from
        the minimum-area rectangle of the footprint, z from the lowest to the highest voxel face).
    index_min, index_max : tuple of 3 int
        Inclusive voxel index bounds ``(ix, iy, iz)``.
    seen : bool
        Some voxel of the cluster has evidence > 0 (a camera sees FOREGROUND there); False means
        the cluster is occupied only because nothing could be seen there.
    touches_robot : bool
        26-adjacent to a ROBOT voxel.
    touches_blind : bool
        26-adjacent to a BLIND voxel: the obstacle may continue where no camera sees, so the box
        may not contain all of it.
    """

    voxel_count: int
    volume_mm3: float
    box: Box
    index_min: Tuple[int, int, int]
    index_max: Tuple[int, int, int]
    seen: bool
    touches_robot: bool
    touches_blind: bool


@dataclass(frozen=True)
class OccupancyResult:
    """One set of labels turned into voxels.

    Attributes
    ----------
    grid : ndarray of uint8, shape (nx, ny, nz)
        FREE 0, OCCUPIED 1, ROBOT 2, BLIND 3.
    evidence : ndarray of uint8, shape (nx, ny, nz)
        Number of cameras whose label at the voxel centre's pixel is FOREGROUND, for OCCUPIED voxels
        (0 elsewhere; 0 on an OCCUPIED voxel = occupied only because unseen).
    clusters : list of Cluster
        Largest first.
    origin_mm : ndarray (3,)
    voxel_mm : float
    timings_ms : dict
        ``distance``, ``robot``, ``free``, ``evidence``, ``clusters``, ``total`` (C++ wall time, ms).
    cluster_id : ndarray of int32, shape (nx, ny, nz)
        Per voxel, 1 + the index of its cluster in ``clusters``; 0 for voxels in no cluster.
    """

    grid: np.ndarray
    evidence: np.ndarray
    clusters: List[Cluster]
    origin_mm: np.ndarray
    voxel_mm: float
    timings_ms: dict = field(default_factory=dict)
    cluster_id: np.ndarray | None = None

    def counts(self) -> dict:
        """Number of voxels per state: ``{"free": .., "occupied": .., "robot": .., "blind": ..}``."""
        n = np.bincount(self.grid.ravel(), minlength=4)
        return {"free": int(n[FREE]), "occupied": int(n[OCCUPIED]), "robot": int(n[ROBOT]), "blind": int(n[BLIND])}

    def centers(self, state: int = OCCUPIED) -> np.ndarray:
        """Centres (N, 3), mm, of the voxels in ``state``."""
        idx = np.argwhere(self.grid == state)
        return self.origin_mm + (idx + 0.5) * self.voxel_mm


@dataclass(frozen=True)
class CoverageBand:
    """Coverage of one height band of the guarded volume.

    ``fraction_blind``: seen by no camera; ``fraction_single``: by exactly one;
    ``fraction_below_two`` = their sum (where a single failure leaves the cell blind).
    """

    z_min_mm: float
    z_max_mm: float
    voxels: int
    fraction_blind: float
    fraction_single: float
    fraction_below_two: float


def _vec3(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers (x, y, z) in mm, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, z) in mm, got {value!r}")
    return arr


def _number(value, name: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


class Occupancy:
    """The guarded volume as a voxel grid seen by fixed cameras.

    Parameters
    ----------
    cameras : sequence of Camera (or a CameraRig)
        The calibrated cameras, in the order the label images will come in.
    min_mm, max_mm : array-like, shape (3,)
        Corners of the guarded volume, world frame, mm; ``max_mm > min_mm`` on every axis.
    voxel_mm : float
        Voxel edge, mm (> 0).
    margin_px : float
        How far (pixels) the true image of a point may lie from its modelled one: calibration
        uncertainty and label edge error (>= 0). Grows every voxel's disc.

    Raises
    ------
    ValueError
        On a wrong camera list, bad corners, voxel size or margin, or a grid of more than 2^28 voxels.

    Notes
    -----
    Construction projects every voxel corner into every camera: about 0.5 s for 10^6 voxels and
    three cameras. It then holds 4 bytes per voxel and camera.
    """

    def __init__(self, cameras: Iterable[Camera], min_mm, max_mm, voxel_mm: float = 20.0, margin_px: float = 1.0):
        cams = list(cameras)
        if not cams:
            raise ValueError("Occupancy needs at least one camera")
        for i, cam in enumerate(cams):
            if not isinstance(cam, Camera):
                raise ValueError(f"cameras[{i}] must be an assys.Camera, got {type(cam).__name__}")
        lo, hi = _vec3(min_mm, "min_mm"), _vec3(max_mm, "max_mm")
        voxel_mm = _number(voxel_mm, "voxel_mm")
        margin_px = _number(margin_px, "margin_px")
        self._cameras = cams
        self._grid = _core.OccupancyGrid([c.core for c in cams], lo, hi, voxel_mm, margin_px)
        self._coverage = self._grid.coverage
        self._coverage.setflags(write=False)

    # -- geometry -----------------------------------------------------------------------------
    @property
    def shape(self) -> Tuple[int, int, int]:
        """``(nx, ny, nz)``."""
        return tuple(self._grid.shape)

    @property
    def origin_mm(self) -> np.ndarray:
        """Minimum corner of voxel (0, 0, 0), world frame, mm (= ``min_mm``)."""
        return np.array(self._grid.origin_mm)

    @property
    def voxel_mm(self) -> float:
        return float(self._grid.voxel_mm)

    @property
    def margin_px(self) -> float:
        return float(self._grid.margin_px)

    @property
    def n_cameras(self) -> int:
        return int(self._grid.n_cameras)

    @property
    def cameras(self) -> List[Camera]:
        return list(self._cameras)

    @property
    def coverage(self) -> np.ndarray:
        """uint8 (nx, ny, nz): how many cameras have each voxel (its whole disc) in view (read-only)."""
        return self._coverage

    def voxel_centers(self) -> np.ndarray:
        """Centres of all voxels (nx * ny * nz, 3), mm, in C order of ``[ix, iy, iz]``."""
        idx = np.indices(self.shape).reshape(3, -1).T
        return self.origin_mm + (idx + 0.5) * self.voxel_mm

    def pixel_table(self, camera: int) -> np.ndarray:
        """int32 (nx, ny, nz): flat pixel index ``y * width + x`` of each voxel centre in ``camera``
        (the rounded distorted projection), -1 where the voxel is not in that camera's view."""
        return self._grid.pixel_table(int(camera))

    def threshold_table(self, camera: int) -> np.ndarray:
        """int32 (nx, ny, nz): the voxel is proven free by ``camera`` iff the squared distance (px^2)
        from its pixel to the nearest not-free pixel exceeds this; -1 where not in view."""
        return self._grid.threshold_table(int(camera))

    # -- per set -------------------------------------------------------------------------------
    def update(self, labels: Sequence[np.ndarray], robot_capsules: Sequence = ()) -> OccupancyResult:
        """Occupancy from one set of label images.

        Parameters
        ----------
        labels : sequence of ndarray uint8 (H, W)
            One per camera, in the constructor's order, each at that camera's resolution, values
            0..3 (BACKGROUND, FOREGROUND, SHADOW, UNKNOWN). Not copied when C-contiguous.
        robot_capsules : sequence of (p0_mm (3,), p1_mm (3,), radius_mm)
            The arm's padded link capsules, world frame; voxels whose centre lies inside are ROBOT.

        Returns
        -------
        OccupancyResult

        Raises
        ------
        ValueError
            Wrong number of images, wrong shape or dtype, a label value outside 0..3, or a bad capsule.
        """
        if isinstance(labels, np.ndarray) and labels.ndim == 2:
            raise ValueError("labels must be a sequence of one uint8 HxW image per camera, got a single 2D array")
        try:
            images = list(labels)
        except TypeError:
            raise ValueError(f"labels must be a sequence of uint8 HxW images, got {type(labels).__name__}") from None
        if len(images) != self.n_cameras:
            raise ValueError(f"expected {self.n_cameras} label images (one per camera), got {len(images)}")
        checked = []
        for i, (img, cam) in enumerate(zip(images, self._cameras)):
            if not isinstance(img, np.ndarray):
                raise ValueError(f"labels[{i}] must be a numpy uint8 array, got {type(img).__name__}")
            w, h = cam.image_size
            if img.dtype != np.uint8:
                raise ValueError(f"labels[{i}] must have dtype uint8, got {img.dtype}")
            if img.shape != (h, w):
                raise ValueError(f"labels[{i}] must have shape (H, W) = ({h}, {w}) like its camera, got {img.shape}")
            checked.append(np.ascontiguousarray(img))
        capsules = []
        for i, cap in enumerate(robot_capsules):
            try:
                p0, p1, r = cap
            except (TypeError, ValueError):
                raise ValueError(f"robot_capsules[{i}] must be (p0_mm, p1_mm, radius_mm), got {cap!r}") from None
            r = _number(r, f"robot_capsules[{i}] radius_mm")
            if r < 0:
                raise ValueError(f"robot_capsules[{i}] radius_mm must be >= 0, got {r}")
            capsules.append((_vec3(p0, f"robot_capsules[{i}] p0_mm"), _vec3(p1, f"robot_capsules[{i}] p1_mm"), r))
        grid, evidence, raw_clusters, timings, cluster_id = self._grid.update(checked, capsules)
        clusters = [
            Cluster(
                voxel_count=int(c["voxel_count"]),
                volume_mm3=float(c["volume_mm3"]),
                box=Box(np.asarray(c["box_center_mm"]), np.asarray(c["box_size_mm"]), float(c["box_yaw_deg"])),
                index_min=tuple(int(v) for v in c["index_min"]),
                index_max=tuple(int(v) for v in c["index_max"]),
                seen=bool(c["seen"]),
                touches_robot=bool(c["touches_robot"]),
                touches_blind=bool(c["touches_blind"]),
            )
            for c in raw_clusters
        ]
        return OccupancyResult(grid, evidence, clusters, self.origin_mm, self.voxel_mm, dict(timings), cluster_id)

    # -- coverage --------------------------------------------------------------------------------
    def coverage_summary(self, band_mm: float = 200.0) -> List[CoverageBand]:
        """Where the guarded volume is seen by fewer than two cameras, per height band.

        Parameters
        ----------
        band_mm : float
            Height of each band (rounded to whole voxel layers, at least one), mm.

        Returns
        -------
        list of CoverageBand
            Bottom band first, then a last entry for the whole volume.
        """
        band_mm = _number(band_mm, "band_mm")
        if band_mm <= 0:
            raise ValueError(f"band_mm must be > 0, got {band_mm}")
        layers = max(1, int(round(band_mm / self.voxel_mm)))
        cov = self._coverage
        nz = cov.shape[2]
        z0 = float(self.origin_mm[2])
        out = []
        for k0 in list(range(0, nz, layers)) + [None]:
            part = cov if k0 is None else cov[:, :, k0 : k0 + layers]
            lo = z0 if k0 is None else z0 + k0 * self.voxel_mm
            hi = z0 + (nz if k0 is None else min(nz, k0 + layers)) * self.voxel_mm
            n = part.size
            blind = float(np.count_nonzero(part == 0)) / n
            single = float(np.count_nonzero(part == 1)) / n
            out.append(CoverageBand(lo, hi, n, blind, single, blind + single))
        return out

    def __repr__(self) -> str:
        nx, ny, nz = self.shape
        return (
            f"Occupancy({nx}x{ny}x{nz} voxels of {self.voxel_mm:g} mm from {tuple(self.origin_mm)}, "
            f"{self.n_cameras} cameras, margin {self.margin_px:g} px)"
        )
