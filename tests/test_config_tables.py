"""The shared validation helpers: every bad value is refused with a message naming it, what was
expected and what came; good values come back converted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from assys.config_tables import (
    check_fields,
    check_finite,
    check_integer,
    check_non_negative,
    check_poses,
    check_positive,
    is_finite_number,
)


class _Refused(ValueError):
    pass


@pytest.mark.parametrize("value", [True, None, "1", math.nan, math.inf, -math.inf, [1.0], np.float64("nan")])
def test_not_a_finite_number_is_refused_by_every_number_check(value):
    assert not is_finite_number(value)
    for check in (check_finite, check_positive, check_non_negative):
        with pytest.raises(_Refused) as info:
            check(value, "[t] k:", _Refused)
        assert str(info.value).startswith("[t] k: must be a ") and str(info.value).endswith(f", got {value!r}")


def test_number_checks_keep_their_bounds_and_convert():
    assert check_finite(-2, "x") == -2.0 and isinstance(check_finite(np.int64(3), "x"), float)
    assert check_positive(1e-9, "x") == 1e-9 and check_non_negative(0, "x") == 0.0
    with pytest.raises(ValueError, match="x must be a number > 0, got 0"):
        check_positive(0, "x")
    with pytest.raises(ValueError, match=r"x must be a number >= 0, got -0.5"):
        check_non_negative(-0.5, "x")


def test_integer_check_names_the_range():
    assert check_integer(5, "n") == 5 and check_integer(np.int32(1), "n", minimum=1) == 1
    assert check_integer(65535, "port", 1, 65535) == 65535
    with pytest.raises(ValueError, match=r"^port must be an integer in 1\.\.65535, got 70000$"):
        check_integer(70000, "port", 1, 65535)
    with pytest.raises(ValueError, match=r"^n must be an integer >= 1, got 1.5$"):
        check_integer(1.5, "n", minimum=1)
    with pytest.raises(ValueError, match=r"^n must be an integer <= 3, got True$"):
        check_integer(True, "n", maximum=3)
    with pytest.raises(ValueError, match=r"^n must be an integer, got '2'$"):
        check_integer("2", "n")


def test_check_fields_walks_every_named_field_with_its_prefix():
    class Config:
        a, b, c, d = 1.0, 0.0, -7.0, 2

    check_fields(Config(), positive=("a",), non_negative=("b",), finite=("c",), integers=("d",), prefix="C.")
    for field, value, message in (
        ("a", 0.0, "C.a must be a number > 0"),
        ("b", -1.0, "C.b must be a number >= 0"),
        ("c", math.nan, "C.c must be a finite number"),
        ("d", 0, "C.d must be an integer >= 1"),
    ):
        config = Config()
        setattr(config, field, value)
        with pytest.raises(ValueError, match=message):
            check_fields(config, positive=("a",), non_negative=("b",), finite=("c",), integers=("d",), prefix="C.")


def test_poses_must_be_finite_k_by_6():
    poses = check_poses([[1, 2, 3, 4, 5, 6]], "program")
    assert poses.dtype == float and poses.shape == (1, 6)
    for bad, detail in (
        ([], r"got shape \(0,\)"),
        ([[1, 2, 3]], r"got shape \(1, 3\)"),
        ([[1, 2, 3, 4, 5, 6], [1, 2, 3]], "got"),
        ([[0] * 6, [0, 0, 0, 0, math.inf, 0]], r"rows \[1\] are not finite"),
    ):
        with pytest.raises(ValueError, match=rf"program must be finite poses .*\(K, 6\), K >= 1, {detail}"):
            check_poses(bad, "program")


def test_one_camera_list_check_for_triangulation_and_matching():
    from assys import ViewMatcher, triangulate
    from assys.geometry import check_cameras
    from assys.sim import default_rig

    cams = default_rig().cameras
    assert check_cameras(tuple(cams), 3, "x") == list(cams)
    with pytest.raises(ValueError, match=r"^triangulation needs at least 2 cameras, got 1$"):
        triangulate(cams[:1], [np.zeros((1, 2))])
    with pytest.raises(ValueError, match="matching .* needs at least 3 cameras, got 2"):
        ViewMatcher(cams[:2])
    with pytest.raises(ValueError, match=r"cameras\[1\] must be an assys.Camera, got str"):
        ViewMatcher([cams[0], "cam2", cams[2]])
