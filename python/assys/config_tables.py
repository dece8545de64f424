"""The checks every configuration value goes through, so a bad value gets the same message everywhere.

Owns the validation helpers of every config dataclass (``SupervisorConfig``,
``PerceptionConfig``, ``AvoidanceConfig``, ...) and of the cell file reader
(``assys.app.config``):

- :func:`check_known_keys` / :func:`dataclass_keys`: unknown keys of a table are errors naming them;
- :func:`check_finite`, :func:`check_positive`, :func:`check_non_negative`, :func:`check_integer`
  (and the predicate :func:`is_finite_number`): one number (``bool`` is never a number here, NaN
  and infinities never pass);
- :func:`check_fields`: those checks over named fields of a dataclass, for ``__post_init__``;
- :func:`check_poses`: ``(K, 6)`` finite poses (mm, deg), the regular program's shape.

Every helper takes the name to put in the message and the exception class to raise
(``ValueError`` unless the caller has its own, e.g. the cell file's ``ConfigError``); the
message says what was expected and what came: ``"frame_timeout_s must be a number > 0, got 0"``.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Iterable, Optional

import numpy as np

__all__ = [
    "check_fields",
    "check_finite",
    "check_integer",
    "check_known_keys",
    "check_non_negative",
    "check_poses",
    "check_positive",
    "dataclass_keys",
    "is_finite_number",
]


def dataclass_keys(cls) -> set:
    """The field names of a dataclass: the keys its table may hold."""
    return {f.name for f in fields(cls)}


def check_known_keys(table, known, where: str, error=ValueError) -> dict:
    """Return ``table`` if it is a mapping with only ``known`` keys; otherwise raise ``error``.

    ``where`` names the table in the message, e.g. ``perception`` gives ``[perception] ...``.
    """
    if not isinstance(table, dict):
        raise error(f"[{where}]: must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise error(f"[{where}] unknown key(s): {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    return table


def is_finite_number(value) -> bool:
    """Whether ``value`` is a finite int or float (numpy scalars included, bools not)."""
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
        and math.isfinite(value)
    )


def check_finite(value, name: str, error=ValueError) -> float:
    """``value`` as a float if it is a finite number; otherwise ``error("<name> must be a finite number, got ...")``."""
    if not is_finite_number(value):
        raise error(f"{name} must be a finite number, got {value!r}")
    return float(value)


def check_positive(value, name: str, error=ValueError) -> float:
    """``value`` as a float if it is a finite number > 0; otherwise ``error("<name> must be a number > 0, got ...")``."""
    if not is_finite_number(value) or value <= 0:
        raise error(f"{name} must be a number > 0, got {value!r}")
    return float(value)


def check_non_negative(value, name: str, error=ValueError) -> float:
    """``value`` as a float if it is a finite number >= 0; otherwise ``error("<name> must be a number >= 0, got ...")``."""
    if not is_finite_number(value) or value < 0:
        raise error(f"{name} must be a number >= 0, got {value!r}")
    return float(value)


def check_integer(
    value, name: str, minimum: Optional[int] = None, maximum: Optional[int] = None, error=ValueError
) -> int:
    """``value`` if it is an integer (not a bool, not a float) within ``minimum..maximum`` (inclusive, each optional).

    The message names the range: ``"port must be an integer in 1..65535, got 70000"``,
    ``"clear_frames must be an integer >= 1, got 1.5"``.
    """
    if minimum is not None and maximum is not None:
        bounds = f" in {minimum}..{maximum}"
    elif minimum is not None:
        bounds = f" >= {minimum}"
    elif maximum is not None:
        bounds = f" <= {maximum}"
    else:
        bounds = ""
    if (
        not isinstance(value, (int, np.integer))
        or isinstance(value, (bool, np.bool_))
        or (minimum is not None and value < minimum)
        or (maximum is not None and value > maximum)
    ):
        raise error(f"{name} must be an integer{bounds}, got {value!r}")
    return int(value)


def check_fields(
    obj,
    *,
    positive: Iterable[str] = (),
    non_negative: Iterable[str] = (),
    finite: Iterable[str] = (),
    integers: Iterable[str] = (),
    minimum: int = 1,
    prefix: str = "",
    error=ValueError,
) -> None:
    """Check named fields of a (dataclass) object in place, for its ``__post_init__``.

    Parameters
    ----------
    obj : object
        Whose attributes are checked.
    positive, non_negative, finite : iterable of str
        Fields that must be finite numbers > 0, >= 0, or any finite number.
    integers : iterable of str
        Fields that must be integers >= ``minimum``.
    prefix : str
        Put before each field name in messages (e.g. ``"AvoidanceConfig."``).
    """
    for name in positive:
        check_positive(getattr(obj, name), prefix + name, error)
    for name in non_negative:
        check_non_negative(getattr(obj, name), prefix + name, error)
    for name in finite:
        check_finite(getattr(obj, name), prefix + name, error)
    for name in integers:
        check_integer(getattr(obj, name), prefix + name, minimum=minimum, error=error)


def check_poses(values, name: str, error=ValueError) -> np.ndarray:
    """``values`` as a float array of shape (K, 6), K >= 1, all finite (poses x, y, z mm, W, P, R deg).

    Raises ``error("<name> must be finite poses [x, y, z, W, P, R] of shape (K, 6), K >= 1, got ...")``
    naming the shape that came, or the non-finite rows.
    """
    try:
        poses = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise error(
            f"{name} must be finite poses [x, y, z, W, P, R] of shape (K, 6), K >= 1, got {values!r:.200}"
        ) from None
    if poses.ndim != 2 or poses.shape[1] != 6 or len(poses) < 1:
        raise error(f"{name} must be finite poses [x, y, z, W, P, R] of shape (K, 6), K >= 1, got shape {poses.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(poses), axis=1))
    if bad.size:
        raise error(
            f"{name} must be finite poses [x, y, z, W, P, R] of shape (K, 6), K >= 1, "
            f"rows {bad.tolist()[:10]} are not finite"
        )
    return poses
