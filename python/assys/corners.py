"""Corner detection for the obstacle pipeline: He & Yung's curvature-scale-space detector.

This module owns the Python face of the C++ detector in ``cpp/src/css_corners.cpp``
(``assys._core.detect_corners_css``): input checking with actionable messages, the region of
interest, and the parameter set :class:`CssParams` (re-exported from the C++ core, defaults of
the authors' MATLAB reference). The algorithm and its deviations from the reference are
described in ``docs/corners.md``.

Reference: He, X. C. & Yung, N. H. C., "Curvature scale space corner detector with adaptive
threshold and dynamic region of support", ICPR 2004; "Corner detector based on global and local
curvature properties", Optical Engineering 47(5), 2008.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ._core import CssParams, detect_corners_css, detect_edges_css

__all__ = ["CssParams", "detect_corners", "detect_edges", "obstacle_params"]


def obstacle_params(**overrides) -> CssParams:
    """Parameters for the obstacle pipeline: the reference defaults plus sub-pixel refinement.

    Parameters
    ----------
    **overrides
        Any :class:`CssParams` field, e.g. ``sigma=2.5``.

    Returns
    -------
    CssParams
        ``subpixel=True`` unless overridden.
    """
    fields = {"subpixel": True}
    fields.update(overrides)
    return CssParams(**fields)


def _checked_image(image) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise TypeError(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(
            f"image must be uint8 HxW (grey) or HxWx3 (BGR), got dtype {image.dtype}; "
            "convert with cv2.convertScaleAbs or np.clip(...).astype(np.uint8)"
        )
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise ValueError(f"image must be uint8 HxW (grey) or HxWx3 (BGR), got shape {image.shape}")
    # The C++ side takes a zero-copy view of a C-contiguous buffer; copy only when the caller
    # passed a strided view (e.g. a slice), which cannot be viewed directly.
    return image if image.flags.c_contiguous else np.ascontiguousarray(image)


def _checked_roi(roi, shape) -> Optional[tuple]:
    if roi is None:
        return None
    try:
        values = [int(v) for v in roi]
    except (TypeError, ValueError):
        raise TypeError(f"roi must be None or (x, y, width, height) in pixels, got {roi!r}") from None
    if len(values) != 4 or any(float(v) != float(r) for v, r in zip(values, roi)):
        raise ValueError(f"roi must be 4 integers (x, y, width, height) in pixels, got {roi!r}")
    x, y, width, height = values
    rows, cols = shape[:2]
    if width <= 0 or height <= 0 or x < 0 or y < 0 or x + width > cols or y + height > rows:
        raise ValueError(
            f"roi (x={x}, y={y}, width={width}, height={height}) must have a positive size and "
            f"lie inside the {cols}x{rows} image"
        )
    return (x, y, width, height)


def detect_corners(
    image: np.ndarray,
    roi: Optional[Sequence[int]] = None,
    params: Optional[CssParams] = None,
) -> np.ndarray:
    """Detect corners with He & Yung's curvature-scale-space detector.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W) or (H, W, 3)
        Grey or BGR image (as cv2 loads it). Viewed without copying when C-contiguous.
    roi : sequence of 4 int, optional
        ``(x, y, width, height)`` of the window searched, in pixels of ``image``; the chapter
        searched a window around the obstacle top. None searches the whole image.
    params : CssParams, optional
        Detector parameters; None uses the reference defaults (no sub-pixel refinement, see
        :func:`obstacle_params`).

    Returns
    -------
    numpy.ndarray, float64, shape (N, 2)
        Corner positions ``(x, y)`` in pixels of the full image (x right, y down, origin at the
        centre of the top-left pixel): curvature corners first, then end points of open curves.
        Empty (0, 2) for empty or flat images.

    Raises
    ------
    TypeError
        ``image`` is not an array, ``params`` not a :class:`CssParams`, ``roi`` not a sequence.
    ValueError
        Wrong dtype or shape, a ROI outside the image, or an out-of-range parameter.
    """
    image = _checked_image(image)
    if params is None:
        params = CssParams()
    elif not isinstance(params, CssParams):
        raise TypeError(f"params must be assys.CssParams or None, got {type(params).__name__}")
    window = _checked_roi(roi, image.shape)
    if image.size == 0:
        return np.empty((0, 2), dtype=np.float64)
    return detect_corners_css(image, params, window)


def detect_edges(image: np.ndarray, params: Optional[CssParams] = None) -> np.ndarray:
    """The detector's first stage: its Canny edge map, for inspection and overlays.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W)
        Grey image.
    params : CssParams, optional
        Only ``canny_sigma``, ``canny_high`` and ``canny_low`` are used.

    Returns
    -------
    numpy.ndarray, uint8, shape (H, W)
        255 on edge pixels, 0 elsewhere.
    """
    image = _checked_image(image)
    if image.ndim != 2 or image.size == 0:
        raise ValueError(f"image must be a non-empty uint8 HxW grey image, got shape {image.shape}")
    return detect_edges_css(image, CssParams() if params is None else params)
