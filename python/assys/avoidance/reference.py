"""Shortest TCP paths among grown boxes: the references the fuzzy path is compared to.

Owns :func:`shortest_path` and :func:`lower_bound_length`. The TCP keeps the tool radius plus
the clearance margin ``r`` from every box, so the true forbidden zone of a box is its exact
Minkowski sum with a sphere of radius ``r``: the box grown by ``r`` with *rounded* edges and
corners. Both references solve the point problem among boxes grown with sharp edges, which
is exact for polyhedra (shortest paths among convex polyhedra bend only on their edges): an
edge-sampled visibility graph (samples every ``spacing_mm`` along every grown edge above the
floor, plus start and goal), Dijkstra on it, then each bend point slides along its edge by
coordinate descent (the length is convex in those edge parameters), keeping the result only
if every refined segment is still free.

* :func:`shortest_path` grows by ``r`` with square edges. That box *contains* the rounded
  zone, so its path is a feasible, conservative TCP path but **not** a lower bound: a plan may
  cut the rounded corner and be shorter (ratios below 1 are possible). It is the reference of
  the path-length ratio table.
* :func:`lower_bound_length` grows by ``r / sqrt(3)``, the largest uniform growth whose corners
  (at distance ``r`` from the box corner) stay inside the rounded zone. Every feasible TCP path
  avoids that smaller box, so its shortest path is a lower bound on the length of any feasible
  plan, up to the visibility-graph discretisation (which the refinement removes for the route
  found).
"""

from __future__ import annotations

import math
from typing import List, Sequence, Tuple

import numpy as np

from ..box import Box
from ..transforms import rot_z

__all__ = ["shortest_path", "lower_bound_length"]

_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]


def _blocked(a: np.ndarray, b: np.ndarray, boxes: Sequence[Box], inflate: float, eps: float = 1e-6) -> np.ndarray:
    """Whether each segment a[i] -> b[i] (n, 3) passes through the open interior of a grown box."""
    out = np.zeros(len(a), dtype=bool)
    for box in boxes:
        r = rot_z(box.yaw_deg)
        pa = (a - box.center_mm) @ r
        d = (b - a) @ r
        h = box.size_mm / 2.0 + inflate - eps
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-h - pa) / d
            t2 = (h - pa) / d
        lo = np.where(d == 0.0, np.where(np.abs(pa) < h, -np.inf, np.inf), np.minimum(t1, t2))
        hi = np.where(d == 0.0, np.where(np.abs(pa) < h, np.inf, -np.inf), np.maximum(t1, t2))
        t_in = np.maximum(lo.max(axis=1), 0.0)
        t_out = np.minimum(hi.min(axis=1), 1.0)
        out |= t_in < t_out
    return out


def _length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def shortest_path(
    start_mm,
    goal_mm,
    boxes: Sequence[Box],
    inflate_mm: float,
    floor_z_mm: float = -math.inf,
    spacing_mm: float = 80.0,
    refine_sweeps: int = 12,
) -> Tuple[float, np.ndarray]:
    """Length (mm) and vertices (K, 3) of the shortest TCP path from start to goal.

    Parameters
    ----------
    start_mm, goal_mm : array-like, shape (3,)
        TCP positions, world mm; both must be outside the grown boxes.
    boxes : sequence of Box
    inflate_mm : float
        Growth of every box (tool radius + clearance), mm.
    floor_z_mm : float
        Lowest allowed TCP height, mm.
    spacing_mm : float
        Edge sample spacing of the visibility graph before refinement.

    Returns
    -------
    length_mm : float
        ``inf`` when no path exists in the graph.
    path : ndarray, shape (K, 3)
    """
    start = np.asarray(start_mm, dtype=float).reshape(3)
    goal = np.asarray(goal_mm, dtype=float).reshape(3)
    if not _blocked(start[None], goal[None], boxes, inflate_mm)[0]:
        return float(np.linalg.norm(goal - start)), np.stack([start, goal])
    nodes: List[np.ndarray] = [start, goal]
    edge_of: List[Tuple[np.ndarray, np.ndarray]] = [(start, start), (goal, goal)]
    for box in boxes:
        c = box.corners(grow_mm=inflate_mm)
        for i, j in _EDGES:
            a, b = c[i], c[j]
            if max(a[2], b[2]) < floor_z_mm:
                continue
            if a[2] < floor_z_mm or b[2] < floor_z_mm:  # vertical edge: clip at the floor
                lo_pt, hi_pt = (a, b) if a[2] < b[2] else (b, a)
                f = (floor_z_mm - lo_pt[2]) / (hi_pt[2] - lo_pt[2])
                a, b = lo_pt + f * (hi_pt - lo_pt), hi_pt
            n = max(2, int(math.ceil(np.linalg.norm(b - a) / spacing_mm)) + 1)
            for t in np.linspace(0.0, 1.0, n):
                nodes.append(a + t * (b - a))
                edge_of.append((a, b))
    pts = np.array(nodes)
    n = len(pts)
    ii, jj = np.triu_indices(n, k=1)
    free = ~_blocked(pts[ii], pts[jj], boxes, inflate_mm)
    w = np.full((n, n), np.inf)
    lengths = np.linalg.norm(pts[jj] - pts[ii], axis=1)
    w[ii[free], jj[free]] = lengths[free]
    w[jj[free], ii[free]] = lengths[free]
    # Dijkstra on the dense graph
    dist = np.full(n, np.inf)
    prev = np.full(n, -1)
    done = np.zeros(n, dtype=bool)
    dist[0] = 0.0
    for _ in range(n):
        cand = np.where(done, np.inf, dist)
        u = int(np.argmin(cand))
        if not np.isfinite(cand[u]) or u == 1:
            break
        done[u] = True
        alt = dist[u] + w[u]
        better = alt < dist
        dist[better] = alt[better]
        prev[better] = u
    if not np.isfinite(dist[1]):
        return math.inf, np.stack([start])
    order = [1]
    while order[-1] != 0:
        order.append(int(prev[order[-1]]))
    order.reverse()
    path = pts[order].copy()
    coarse = path.copy()
    # slide the bend points along their edges (convex in the edge parameters)
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(refine_sweeps):
        for k in range(1, len(path) - 1):
            a, b = edge_of[order[k]]
            seg = b - a
            prev_pt, next_pt = path[k - 1], path[k + 1]

            def f(t: float) -> float:
                x = a + t * seg
                return float(np.linalg.norm(x - prev_pt) + np.linalg.norm(x - next_pt))

            lo, hi = 0.0, 1.0
            x1, x2 = hi - gr * (hi - lo), lo + gr * (hi - lo)
            f1, f2 = f(x1), f(x2)
            for _ in range(30):
                if f1 < f2:
                    hi, x2, f2 = x2, x1, f1
                    x1 = hi - gr * (hi - lo)
                    f1 = f(x1)
                else:
                    lo, x1, f1 = x1, x2, f2
                    x2 = lo + gr * (hi - lo)
                    f2 = f(x2)
            t_best = 0.5 * (lo + hi)
            if f(t_best) < f(float(np.dot(path[k] - a, seg) / max(np.dot(seg, seg), 1e-12))):
                path[k] = a + t_best * seg
    if np.any(_blocked(path[:-1], path[1:], boxes, inflate_mm)) or _length(path) > _length(coarse):
        path = coarse
    return _length(path), path


def lower_bound_length(
    start_mm, goal_mm, boxes: Sequence[Box], inflate_mm: float, floor_z_mm: float = -math.inf, spacing_mm: float = 80.0
) -> float:
    """A lower bound (mm) on the TCP path length of any plan that keeps ``inflate_mm`` from the boxes.

    The shortest path among the boxes grown by ``inflate_mm / sqrt(3)`` (see the module
    docstring: that box lies inside the exact rounded clearance zone).
    """
    length, _ = shortest_path(start_mm, goal_mm, boxes, inflate_mm / math.sqrt(3.0), floor_z_mm, spacing_mm)
    return length
