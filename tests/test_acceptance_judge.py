"""The acceptance judge itself must be right (and able to fail): its exact containment and
inside tests against brute-force sampling of the same solids."""

from __future__ import annotations

import numpy as np
import pytest
from acceptance_judge import (
    box_contains,
    box_solid,
    capsule_solid,
    containment_excess_mm,
    cylinder_solid,
    inside,
    prism_solid,
    top_corner_errors_mm,
    volume_mm3,
)

from assys import Box


def _random_solids(rng):
    yaw = rng.uniform(-180, 180)
    c = np.array([rng.uniform(500, 1200), rng.uniform(-400, 400), 0.0])
    size = rng.uniform(80, 500, 3)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 6))
    poly = c[:2] + np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(80, 250)
    return [
        box_solid(c + [0, 0, size[2] / 2], size, yaw),
        cylinder_solid(c + [0, 0, 400], rng.uniform(30, 150), 800),
        prism_solid(poly, 0.0, rng.uniform(100, 900)),
        capsule_solid(c + [0, 0, 100], c + rng.uniform(-300, 300, 3) + [0, 0, 800], rng.uniform(40, 120)),
    ]


def _surface_samples(solid, rng, n=20000):
    """Points on (or just inside) the solid, drawn by rejection from its bounding cube."""
    from acceptance_judge import bounds

    lo, hi = bounds([solid])
    p = rng.uniform(lo, hi, (n * 4, 3))
    return p[inside(solid, p)][:n]


def test_inside_and_volume_agree_with_monte_carlo():
    rng = np.random.default_rng(5)
    from acceptance_judge import bounds

    for solid in _random_solids(rng):
        lo, hi = bounds([solid])
        p = rng.uniform(lo, hi, (200000, 3))
        share = inside(solid, p).mean()
        estimate = share * np.prod(hi - lo)
        assert estimate == pytest.approx(volume_mm3(solid), rel=0.03), solid.kind


def test_inside_of_a_rotated_box_matches_the_box_frame():
    rng = np.random.default_rng(6)
    box = Box(np.array([900.0, 100.0, 200.0]), np.array([300.0, 120.0, 400.0]), 33.0)
    p = rng.uniform([600, -200, -50], [1200, 400, 450], (50000, 3))
    assert np.array_equal(inside(box_solid(box.center_mm, box.size_mm, box.yaw_deg), p), box.contains(p))


@pytest.mark.parametrize("seed", range(6))
def test_containment_is_exact_against_sampled_points(seed):
    """The support-function excess equals the largest excess of points of the solid (sampled
    densely) in the box frame, up to the sampling gap; a box shrunk by 11 mm on one face fails."""
    rng = np.random.default_rng(100 + seed)
    for solid in _random_solids(rng):
        pts = _surface_samples(solid, rng)
        from acceptance_judge import bounds

        lo, hi = bounds([solid])
        yaw = rng.uniform(-180, 180)
        box = Box((lo + hi) / 2 + rng.uniform(-30, 30, 3), (hi - lo) * rng.uniform(0.8, 1.6), yaw)
        local = box.to_box_frame(pts)
        sampled = float(np.max(np.abs(local) - box.size_mm / 2.0))
        exact, where = containment_excess_mm(box, [solid])
        assert where
        assert exact >= sampled - 1e-6, (solid.kind, exact, sampled)
        assert exact <= sampled + 12.0, (solid.kind, exact, sampled)  # sample spacing of the rejection draw


def test_containment_tolerance_is_ten_mm():
    truth = box_solid([900, 0, 200], [300, 200, 400], 25.0)
    same = Box(np.array([900.0, 0, 200]), np.array([300.0, 200, 400]), 25.0)
    assert containment_excess_mm(same, [truth])[0] == pytest.approx(0.0, abs=1e-9)
    # Shrunk by 2 x 9 mm along x: still within 10 mm; by 2 x 11 mm: a violation, named.
    assert box_contains(Box(same.center_mm, same.size_mm - [18, 0, 0], 25.0), [truth])
    short = Box(same.center_mm, same.size_mm - [22, 0, 0], 25.0)
    excess, where = containment_excess_mm(short, [truth])
    assert not box_contains(short, [truth]) and excess == pytest.approx(11.0) and "x face" in where
    # A box 12 mm too low at the top.
    low = Box(same.center_mm - [0, 0, 6], same.size_mm - [0, 0, 12], 25.0)
    assert not box_contains(low, [truth]) and "top" in containment_excess_mm(low, [truth])[1]
    # The same box turned by 90 deg with swapped sizes is the same box.
    turned = Box(same.center_mm, same.size_mm[[1, 0, 2]], 115.0)
    assert containment_excess_mm(turned, [truth])[0] == pytest.approx(0.0, abs=1e-9)
    # A 70 mm cylinder touching a face from inside passes; 11 mm beyond it fails.
    box = Box(np.array([0.0, 0, 500]), np.array([400.0, 400, 1000]), 0.0)
    assert box_contains(box, [cylinder_solid([165, 0, 500], 35, 1000)], tol_mm=0.0)
    assert not box_contains(box, [cylinder_solid([176, 0, 500], 35, 1000)])


def test_top_corner_errors():
    b = Box.on_floor(900, 0, (300, 200, 400), 10.0)
    assert np.allclose(top_corner_errors_mm(b, b.center_mm, b.size_mm, b.yaw_deg), 0.0)
    moved = Box(b.center_mm + [3, 4, 0], b.size_mm, b.yaw_deg)
    assert np.allclose(top_corner_errors_mm(moved, b.center_mm, b.size_mm, b.yaw_deg), 5.0)


def test_containment_of_the_part_inside_a_slab():
    """A person's head above the guarded volume is not judged; a tilted capsule cut by the slab
    reaches exactly as far sideways as its cut part (against sampled points of that part)."""
    rng = np.random.default_rng(9)
    cap = capsule_solid([0, 0, 900], [400, 0, 1500], 60.0)
    pts = _surface_samples(cap, rng, 200000)
    cut = pts[pts[:, 2] <= 1200]
    box = Box(np.array([0.0, 0, 650]), np.array([600.0, 600, 1300]), 0.0)  # x up to 300
    sampled = float(cut[:, 0].max()) - 300.0
    exact, _ = containment_excess_mm(box, [cap], z_clip=(0.0, 1200.0))
    assert sampled - 1e-6 <= exact <= sampled + 5.0
    assert containment_excess_mm(box, [cap])[0] > exact + 100  # uncut: reaches x = 460
    head = capsule_solid([0, 0, 1640], [0, 0, 1640], 105.0)
    assert containment_excess_mm(box, [head], z_clip=(0.0, 1200.0))[0] == -np.inf
