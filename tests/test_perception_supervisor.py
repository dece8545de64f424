"""How the supervisor uses perception's obstacles: several obstacles, a new cluster while avoiding."""

from __future__ import annotations

from types import SimpleNamespace

from assys import Box
from assys.supervisor.config import SupervisorConfig
from assys.supervisor.core import Supervisor, _footprints_meet


def _cluster(box: Box, counts: bool = True):
    return SimpleNamespace(box=box, counts=counts)


def _watch(*clusters):
    occupancy = SimpleNamespace(obstacles=[c for c in clusters if c.counts], clusters=list(clusters))
    return SimpleNamespace(occupancy=occupancy)


def test_footprints_meet_with_margin():
    a = Box.on_floor(900, 0, (200, 200, 300))
    assert _footprints_meet(a, Box.on_floor(1050, 0, (100, 100, 100)), 0.0)  # overlapping
    assert not _footprints_meet(a, Box.on_floor(1200, 0, (100, 100, 100)), 0.0)  # 150 mm apart
    assert _footprints_meet(a, Box.on_floor(1200, 0, (100, 100, 100)), 160.0)  # within the margin
    assert not _footprints_meet(a, Box.on_floor(900, 600, (100, 100, 100), 45.0), 100.0)


def test_a_cluster_away_from_every_known_obstacle_is_a_new_obstacle():
    known = [Box.on_floor(800, -300, (250, 250, 300)), Box.on_floor(1200, 300, (200, 300, 250), 30.0)]
    sup = SimpleNamespace(_obstacles=known, config=SupervisorConfig())
    # the known obstacles' own (larger, conservative) clusters: nothing new
    same = _watch(
        _cluster(Box.on_floor(800, -300, (400, 400, 900))), _cluster(Box.on_floor(1200, 300, (350, 450, 800)))
    )
    assert not Supervisor._unexplained(sup, same)
    # a third cluster far from both: hold
    assert Supervisor._unexplained(
        sup, _watch(*same.occupancy.clusters, _cluster(Box.on_floor(600, 500, (150, 150, 300))))
    )
    # a cluster that does not count (too little evidence) is no new obstacle
    assert not Supervisor._unexplained(
        sup, _watch(*same.occupancy.clusters, _cluster(Box.on_floor(600, 500, (150, 150, 300)), counts=False))
    )
    # nothing known yet: the caller holds on presence itself
    assert not Supervisor._unexplained(SimpleNamespace(_obstacles=[], config=SupervisorConfig()), same)
