"""Change detection per camera: which pixels differ from the empty cell, in colour or structure.

This module owns the per-pixel labels that occupancy consumes (issue 12, part 1):

====  ============  ==============================================================================
code  name          meaning
====  ============  ==============================================================================
0     BACKGROUND    the view matches the background model here (the ray is free up to the floor)
1     FOREGROUND    differs in colour or local structure (an obstacle, or anything in doubt)
2     SHADOW        confidently a cast shadow: darker by one local factor, same chroma, same texture
3     UNKNOWN       not observable: the caller's unknown mask (the arm), or saturated
====  ============  ==============================================================================

The work is done in C++ (``assys._core.ChangeDetector``, see
``cpp/include/assys/change_detection.hpp``; the GIL is released): a smooth per-channel gain field
compensates exposure and white balance, a colour test against the background's 3x3 min/max
envelope ignores sub-pixel jitter, and a structure test (zero-mean NCC and the coefficient of
variation of small windows, half resolution) sees an obstacle of the floor's own colour on a
textured floor. docs/change-detection.md has the thresholds, the reasons and what it cannot see.

Typical use, one detector per camera::

    det = ChangeDetector((480, 640))
    for frame in empty_cell_frames:          # config.learn_frames of them
        det.learn(frame)
    res = det.classify(frame, unknown_mask=arm_mask)
    det.adapt(frame, res.labels)             # slow update, never near an obstacle
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np

from .. import _core

__all__ = [
    "BACKGROUND",
    "FOREGROUND",
    "SHADOW",
    "UNKNOWN",
    "LABEL_NAMES",
    "ChangeConfig",
    "ChangeResult",
    "ChangeDetector",
]

BACKGROUND = 0
FOREGROUND = 1
SHADOW = 2
UNKNOWN = 3
LABEL_NAMES = {BACKGROUND: "background", FOREGROUND: "foreground", SHADOW: "shadow", UNKNOWN: "unknown"}


@dataclass(frozen=True)
class ChangeConfig:
    """Thresholds of the change detector; the meaning of each is documented in
    ``cpp/include/assys/change_detection.hpp`` (``ChangeConfig``) and docs/change-detection.md.

    Noise-relative thresholds (``*_noise_k``) multiply the sensor noise measured while learning
    (grey levels; full resolution for the colour test, half-resolution grey for the structure
    test). Out-of-range values raise ValueError naming the field.
    """

    learn_frames: int = 8
    noise_sigma: float = 2.0
    colour_noise_k: float = 4.0
    colour_abs_tol: float = 4.0
    colour_rel_tol: float = 0.04
    gain_cells_x: int = 8
    gain_cells_y: int = 6
    gain_sample_stride: int = 8
    gain_cell_outlier: float = 0.05
    gain_min: float = 0.25
    gain_max: float = 4.0
    window_radius: int = 2
    texture_noise_k: float = 3.0
    ncc_min: float = 0.5
    cv_ratio_min: float = 0.5
    cv_ratio_max: float = 2.0
    appear_noise_k: float = 4.0
    shadows: bool = True
    shadow_texture_noise_k: float = 2.5
    shadow_ncc_min: float = 0.7
    shadow_min_factor: float = 0.3
    shadow_max_factor: float = 0.95
    shadow_support: float = 0.5
    shadow_coarse_radius: int = 5
    shadow_fg_margin_px: int = 2
    saturation_level: int = 250
    adapt_rate: float = 0.02
    adapt_margin_px: int = 12

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            want = {"int": int, "float": (int, float), "bool": bool}[f.type]
            if isinstance(value, bool) != (f.type == "bool") or not isinstance(value, want):
                raise ValueError(f"ChangeConfig.{f.name} must be {f.type}, got {value!r}")
        self.to_core()  # range checks live in C++ (ChangeConfig::validate) and raise ValueError

    def to_core(self) -> "_core.ChangeConfig":
        return _core.ChangeConfig(**asdict(self))


@dataclass
class ChangeResult:
    """What :meth:`ChangeDetector.classify` found in one frame.

    Attributes
    ----------
    labels : ndarray, uint8, shape (H, W)
        Per-pixel codes BACKGROUND / FOREGROUND / SHADOW / UNKNOWN, full camera resolution.
    gain_cells : ndarray, float32, shape (gain_cells_y, gain_cells_x, 3)
        The smooth BGR gain field (frame / background) at the cell centres.
    gain_median : tuple of 3 float
        Median BGR gain over the cells (1 = the light of the learnt frames).
    gain_valid : bool
        False if a gain fell outside [gain_min, gain_max] (camera covered, lights off): then every
        pixel not UNKNOWN is FOREGROUND (fail safe).
    gain_samples : int
        Pixels the gain field was estimated from.
    timings_ms : dict
        ``gain``, ``structure``, ``colour``, ``total`` (C++ wall time, ms).
    """

    labels: np.ndarray
    gain_cells: np.ndarray
    gain_median: tuple
    gain_valid: bool
    gain_samples: int
    timings_ms: dict = field(default_factory=dict)

    def count(self, label: int) -> int:
        return int(np.count_nonzero(self.labels == label))


def _frame(frame, shape, what: str) -> np.ndarray:
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.shape != (*shape, 3):
        raise ValueError(
            f"{what}: frame must be a uint8 BGR array of shape {(*shape, 3)}, got "
            f"{getattr(frame, 'dtype', type(frame).__name__)} {getattr(frame, 'shape', '')}"
        )
    return np.ascontiguousarray(frame)


def _mask(mask, shape, what: str, name: str) -> np.ndarray:
    if not isinstance(mask, np.ndarray) or mask.shape != tuple(shape) or mask.dtype not in (np.uint8, np.bool_):
        raise ValueError(
            f"{what}: {name} must be a uint8 or bool array of shape {tuple(shape)}, got "
            f"{getattr(mask, 'dtype', type(mask).__name__)} {getattr(mask, 'shape', '')}"
        )
    return np.ascontiguousarray(mask.view(np.uint8) if mask.dtype == np.bool_ else mask)


class ChangeDetector:
    """Change detector of one camera (see the module docstring).

    Parameters
    ----------
    shape : (H, W)
        The camera's full image size in pixels (rows, columns).
    config : ChangeConfig
    """

    def __init__(self, shape, config: ChangeConfig = ChangeConfig()):
        try:
            rows, cols = (int(v) for v in shape)
        except (TypeError, ValueError):
            raise ValueError(f"shape must be (rows, cols), got {shape!r}") from None
        if not isinstance(config, ChangeConfig):
            raise ValueError(f"config must be a ChangeConfig, got {type(config).__name__}")
        self.shape = (rows, cols)
        self.config = config
        self._core = _core.ChangeDetector(rows, cols, config.to_core())

    @property
    def ready(self) -> bool:
        """True once ``config.learn_frames`` frames were learnt."""
        return self._core.ready

    @property
    def frames_learnt(self) -> int:
        return self._core.frames_learnt

    @property
    def noise_sigma(self) -> tuple:
        """Sensor noise per BGR channel measured while learning (grey levels)."""
        return self._core.noise_sigma

    def learn(self, frame_bgr: np.ndarray) -> None:
        """Add an empty-cell frame (uint8 BGR, shape (H, W, 3)) to the background model."""
        self._core.learn(_frame(frame_bgr, self.shape, "learn"))

    def classify(self, frame_bgr: np.ndarray, unknown_mask: np.ndarray | None = None) -> ChangeResult:
        """Label every pixel of ``frame_bgr`` (uint8 BGR, (H, W, 3)).

        ``unknown_mask``: None or uint8/bool (H, W), nonzero = UNKNOWN (the arm's projected
        capsules plus padding). Raises ValueError before enough frames were learnt.
        """
        frame = _frame(frame_bgr, self.shape, "classify")
        mask = None if unknown_mask is None else _mask(unknown_mask, self.shape, "classify", "unknown_mask")
        out = self._core.classify(frame, mask)
        return ChangeResult(
            labels=out["labels"],
            gain_cells=out["gain_cells"],
            gain_median=out["gain_median"],
            gain_valid=out["gain_valid"],
            gain_samples=out["gain_samples"],
            timings_ms=out["timings_ms"],
        )

    def adapt(self, frame_bgr: np.ndarray, labels: np.ndarray) -> None:
        """Slowly learn ``frame_bgr`` where ``labels`` (from :meth:`classify` of this same frame)
        are BACKGROUND with no other label within ``config.adapt_margin_px``: a still obstacle
        is never learnt away. Uses the gain field of the last :meth:`classify`."""
        frame = _frame(frame_bgr, self.shape, "adapt")
        self._core.adapt(frame, _mask(labels, self.shape, "adapt", "labels"))

    def relearn(self) -> None:
        """Forget the background model; learn() must be called ``config.learn_frames`` times again."""
        self._core.relearn()
