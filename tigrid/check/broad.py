"""Broad phase: which pairs of motions can come within R_i + R_j, and when.

Two stages, both rigorous lower bounds of the centre distance ``d(t)``:

1. Boxes. A motion never leaves its route's bounding box (:func:`route_box`), so two
   motions are always at least the gap between their boxes apart.
2. A coarse time grid. ``d`` is Lipschitz with constant ``V_i + V_j`` (the motions' speed
   bounds), so over a grid interval ``[t_k, t_k + h]``

       min d >= (d(t_k) + d(t_k + h) - (V_i + V_j) h) / 2.

   The pair's window is the hull of the intervals whose bound is below
   ``R_i + R_j + margin``; outside it the distance stays above ``R_i + R_j + margin``.

A pair with no window never comes within ``R_i + R_j + margin`` while both are present:
its STG regions, nominal conflicts and verification are empty, and its clearance is at
least :attr:`Window.outside`. Work on a pair with a window is done inside the window only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tigrid.model.geometry import Motion, Route
from tigrid.model.scenario import AfterGoal, Arc

# Coarse grid: the pair moves apart by at most (R_i + R_j + margin) between two samples.
_MAX_COARSE = 100_000


@dataclass(frozen=True)
class Window:
    """Where a pair may come within ``R_i + R_j + margin``: ``[lo, hi]`` (empty: lo > hi).

    ``outside`` is a lower bound of the clearance ``d - (R_i + R_j)`` over the part of the
    pair's common time outside ``[lo, hi]`` (inf when nothing is outside); it is at least
    the margin.
    """

    lo: float
    hi: float
    outside: float

    @property
    def empty(self) -> bool:
        """True when the pair never comes within ``R_i + R_j + margin``."""
        return not self.lo <= self.hi


def route_box(route: Route) -> np.ndarray:
    """``[x_min, y_min, x_max, y_max]`` containing every point of ``route``.

    Lines by their end points, arcs by their whole circle (cheap and conservative).
    """
    points = [np.asarray(route.start)]
    point = route.start
    for segment in route.segments:
        end = segment.end_point(point)
        if isinstance(segment, Arc):
            r = segment.radius(point)
            points += [np.asarray(segment.centre) - r, np.asarray(segment.centre) + r]
        points.append(np.asarray(end))
        point = end
    stacked = np.array(points, dtype=float)
    return np.concatenate([stacked.min(axis=0), stacked.max(axis=0)])


def box_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Euclidean distance between two boxes ``[x_min, y_min, x_max, y_max]`` (0 if they meet)."""
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return math.hypot(dx, dy)


def common_time(a: Motion, b: Motion) -> tuple[float, float]:
    """``[lo, hi]`` in which both are present and something still moves (lo > hi: never).

    Under "stay" a pair is static once both have arrived, so their last arrival ends it.
    """
    lo = max(a.t_start, b.t_start)
    hi = min(m.t_end if m.after_goal is AfterGoal.VANISH else math.inf for m in (a, b))
    return lo, min(hi, max(a.t_end, b.t_end))


def window(a: Motion, b: Motion, margin: float, *, boxes=None) -> Window:
    """The time window in which ``a`` and ``b`` may come within ``R_a + R_b + margin``.

    Parameters
    ----------
    a, b : Motion
    margin : float
        Length units, > 0.
    boxes : (box_a, box_b), optional
        Their :func:`route_box`, when the caller already has them.
    """
    lo, hi = common_time(a, b)
    if not lo <= hi:
        return Window(math.inf, -math.inf, math.inf)
    radius = a.radius + b.radius
    box_a, box_b = boxes if boxes is not None else (route_box(a.path), route_box(b.path))
    gap = box_gap(box_a, box_b)
    if gap >= radius + margin:
        return Window(math.inf, -math.inf, gap - radius)
    lipschitz = a.v_bound + b.v_bound
    n = 2 if lipschitz == 0 else int(min(_MAX_COARSE, math.ceil(
        (hi - lo) * lipschitz / (radius + margin)) + 1))
    t = np.linspace(lo, hi, max(n, 2))
    pa, pb = a.position(t), b.position(t)
    d = np.hypot(pa[:, 0] - pb[:, 0], pa[:, 1] - pb[:, 1])
    bound = np.maximum(0.5 * (d[:-1] + d[1:] - lipschitz * np.diff(t)), gap)
    near = np.flatnonzero(bound < radius + margin)
    if near.size == 0:
        return Window(math.inf, -math.inf, float(bound.min()) - radius)
    first, last = near[0], near[-1]
    rest = np.concatenate([bound[:first], bound[last + 1:]])
    outside = float(rest.min()) - radius if rest.size else math.inf
    return Window(float(t[first]), float(t[last + 1]), outside)
