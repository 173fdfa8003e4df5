"""Nominal conflicts: where objects moving at nominal speed come closer than R_i + R_j.

Continuous time by dense sampling plus refinement: samples every r_sum / (4 (v_a + v_b))
seconds (the pair's relative displacement between samples is at most a quarter of the
contact distance), golden-section refinement of every local minimum of the distance, and
bisection of every entry and exit time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tigrid.check import broad
from tigrid.model.geometry import Motion, nominal_motion
from tigrid.model.scenario import AfterGoal, Point, Scenario

_MAX_SAMPLES = 200_000
_MIN_SAMPLES = 64
_REFINE_STEPS = 60  # halvings (bisection) / golden steps: far below any printed precision
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class Conflict:
    """One time interval in which objects ``a`` and ``b`` overlap (distance < r_sum).

    ``t_last`` is inf when the overlap never ends (both parked under after_goal "stay").
    ``pos_a``, ``pos_b`` and ``distance`` are at the closest approach ``t_closest``.
    """

    a: str
    b: str
    t_first: float
    t_last: float
    t_closest: float
    pos_a: Point
    pos_b: Point
    distance: float
    r_sum: float


def nominal_conflicts(scenario: Scenario) -> list[Conflict]:
    """Conflicts of every pair with at least one controllable object, all at nominal motion.

    Pairs run over controllable objects by priority, then obstacles in file order; the
    first object of a pair is the one earlier in that order.
    """
    after = scenario.planning.after_goal
    ordered = scenario.controllable() + scenario.uncontrolled()
    motions = [nominal_motion(o, after) for o in ordered]
    crowd = broad.Crowd(motions)
    found = []
    for i, a in enumerate(ordered):
        if not a.controllable:
            break  # the obstacles come last: no later object is controllable
        later = np.arange(i + 1, len(ordered))
        others = crowd.take(later)
        # Broad phase, all of an object's pairs at once: a pair that never comes within
        # R_i + R_j + margin (margin R_i + R_j) has no conflict.
        near = ~broad.windows(motions[i], others, a.radius + others.radius).empty
        for j in later[near]:
            found += pair_conflicts(motions[i], motions[j])
    return sorted(found, key=lambda c: c.t_first)


def pair_conflicts(a: Motion, b: Motion) -> list[Conflict]:
    """Every overlap interval of two motions while both are present."""
    r_sum = a.radius + b.radius
    lo = max(a.t_start, b.t_start)
    hi = min(_leaves(a), _leaves(b))
    forever = math.isinf(hi)
    if forever:  # both stay: once both have arrived nothing changes
        hi = max(a.t_end, b.t_end, lo)
    if hi < lo:
        return []

    def distance(t):
        return np.linalg.norm(a.position(t) - b.position(t), axis=-1)

    step = r_sum / (4.0 * (a.v_bound + b.v_bound))
    n = int(np.clip(math.ceil((hi - lo) / step), _MIN_SAMPLES, _MAX_SAMPLES)) + 1
    t = np.linspace(lo, hi, n)
    t = np.union1d(t, _refined_minima(distance, t, distance(t)))
    d = distance(t)
    inside = d < r_sum
    conflicts = []
    for i0, i1 in _runs(inside):
        t_first = lo if i0 == 0 else _boundary(distance, r_sum, t[i0 - 1], t[i0])
        if i1 == t.size - 1:
            t_last = math.inf if forever else hi
        else:
            t_last = _boundary(distance, r_sum, t[i1 + 1], t[i1])
        k = i0 + int(np.argmin(d[i0:i1 + 1]))
        conflicts.append(Conflict(a.name, b.name, float(t_first), float(t_last), float(t[k]),
                                  _point(a.position(t[k])), _point(b.position(t[k])),
                                  float(d[k]), r_sum))
    return conflicts


def _leaves(m: Motion) -> float:
    return math.inf if m.after_goal is AfterGoal.STAY else m.t_end


def _point(p: np.ndarray) -> Point:
    return (float(p[0]), float(p[1]))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def _refined_minima(distance, t: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Golden-section refinement of every sampled local minimum, all brackets at once."""
    padded = np.concatenate([[np.inf], d, [np.inf]])
    k = np.flatnonzero((padded[1:-1] < padded[:-2]) & (padded[1:-1] <= padded[2:]))
    a, b = t[np.maximum(k - 1, 0)], t[np.minimum(k + 1, t.size - 1)]
    for _ in range(_REFINE_STEPS):
        x1, x2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        left = distance(x1) < distance(x2)
        a, b = np.where(left, a, x1), np.where(left, x2, b)
    return 0.5 * (a + b)


def _boundary(distance, r_sum: float, outside: float, inside: float) -> float:
    """Bisect for the time where the distance crosses r_sum between two samples."""
    for _ in range(_REFINE_STEPS):
        mid = 0.5 * (outside + inside)
        if distance(mid) < r_sum:
            inside = mid
        else:
            outside = mid
    return 0.5 * (outside + inside)
