"""Broad phase: which pairs of motions can come within R_i + R_j, and when.

Two stages, both rigorous lower bounds of the centre distance ``d(t)``:

1. Boxes. A motion never leaves its route's bounding box (``Route.box``), so two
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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from tigrid.model.geometry import Motion, is_straight_nominal, line_tracks, straight_lines
from tigrid.model.scenario import AfterGoal
from tigrid.tolerances import BOX_RTOL, SLOPE

# Coarse grid: the pairs move apart by at most (R_i + R_j + margin) between two samples.
_MAX_COARSE = 20_000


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


@dataclass(frozen=True, eq=False)
class Windows:
    """:func:`windows` of one motion with several: pair ``k``'s :class:`Window` is
    ``(lo[k], hi[k], outside[k])``, kept as arrays (a fleet's check has hundreds of pairs,
    most of them empty)."""

    lo: np.ndarray
    hi: np.ndarray
    outside: np.ndarray

    @property
    def empty(self) -> np.ndarray:
        """Per pair: it never comes within ``R_i + R_j + margin``."""
        return ~(self.lo <= self.hi)

    def __len__(self) -> int:
        return self.lo.size

    def __getitem__(self, k: int) -> Window:
        return Window(float(self.lo[k]), float(self.hi[k]), float(self.outside[k]))


class Crowd(Sequence[Motion]):
    """Motions, and what the broad phase reads of each of them, as arrays.

    :func:`windows` reads the other motions' radii, speed bounds, boxes, times and lines
    as arrays; gathering them from a list costs a loop over the motions per attribute. A
    check that tests many motions against the same others (a plan's verification, a
    planner's checks) builds their crowd once and passes it, or the part it needs
    (:meth:`take`), wherever a list of motions goes. Nothing changes a crowd once built.
    """

    _ARRAYS = ("radius", "v_bound", "jump", "box", "t_start", "t_end", "leaves", "straight",
               "p0", "direction", "speed", "length")

    def __init__(self, motions: Sequence[Motion]):
        self.motions = tuple(motions)
        n = len(self.motions)
        self.radius = np.array([m.radius for m in self.motions], dtype=float)
        self.v_bound = np.array([m.v_bound for m in self.motions], dtype=float)
        self.jump = np.array([m.jump for m in self.motions], dtype=float)
        self.box = np.array([m.path.box for m in self.motions], dtype=float).reshape(n, 4)
        self.t_start = np.array([m.t_start for m in self.motions], dtype=float)
        self.t_end = np.array([m.t_end for m in self.motions], dtype=float)
        # When each leaves the scene ("vanish" at its arrival; "stay": never).
        self.leaves = np.where([m.after_goal is AfterGoal.VANISH for m in self.motions],
                               self.t_end, np.inf)
        self.straight = np.array([is_straight_nominal(m) for m in self.motions], dtype=bool)
        # The straight constant-speed motions' lines (geometry.straight_lines), nan elsewhere.
        self.p0, self.direction = np.full((n, 2), np.nan), np.full((n, 2), np.nan)
        self.speed, self.length = np.full(n, np.nan), np.full(n, np.nan)
        rows = np.flatnonzero(self.straight)
        if rows.size:
            p0, direction, _, speed, length = straight_lines([self.motions[k] for k in rows])
            self.p0[rows], self.direction[rows] = p0, direction
            self.speed[rows], self.length[rows] = speed, length

    @classmethod
    def of(cls, motions: Sequence[Motion]) -> Crowd:
        """``motions`` as a crowd (itself if it is one)."""
        return motions if isinstance(motions, Crowd) else cls(motions)

    def take(self, index: Sequence[int] | np.ndarray) -> Crowd:
        """The crowd of the motions at the integer positions ``index``, in that order."""
        index = np.asarray(index)
        if index.size and index.dtype.kind not in "iu":
            raise TypeError(f"Crowd.take needs integer positions, got {index.dtype}")
        index = index.astype(np.intp, copy=False)
        part = object.__new__(type(self))
        part.motions = tuple(self.motions[k] for k in index.tolist())
        for name in self._ARRAYS:
            setattr(part, name, getattr(self, name)[index])
        return part

    def lines(self) -> tuple[np.ndarray, ...]:
        """:func:`tigrid.model.geometry.straight_lines` of the motions, every one of which
        must be straight (:func:`is_straight_nominal`)."""
        assert self.straight.all(), "lines() of a crowd with a motion that is not straight"
        return self.p0, self.direction, self.t_start, self.speed, self.length

    def __len__(self) -> int:
        return len(self.motions)

    def __getitem__(self, k: int) -> Motion:
        """The ``k``-th motion."""
        return self.motions[k]

    def __iter__(self) -> Iterator[Motion]:
        return iter(self.motions)

    def __repr__(self) -> str:
        return f"Crowd({len(self)} motions)"


def box_gaps(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Distances from one box to each row of ``boxes`` (shape (n, 4)); 0 where they meet."""
    dx = np.maximum(np.maximum(box[0] - boxes[:, 2], boxes[:, 0] - box[2]), 0.0)
    dy = np.maximum(np.maximum(box[1] - boxes[:, 3], boxes[:, 1] - box[3]), 0.0)
    return np.hypot(dx, dy)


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


def window(a: Motion, b: Motion, margin: float) -> Window:
    """The time window in which ``a`` and ``b`` may come within ``R_a + R_b + margin``."""
    return windows(a, [b], np.array([margin]))[0]


def windows(a: Motion, others: Sequence[Motion], margins: np.ndarray) -> Windows:
    """:func:`window` of ``a`` with each of ``others`` (margins: one per pair, > 0;
    ``others`` may be a :class:`Crowd`).

    One coarse grid serves every pair: its step is the smallest
    ``(R_a + R_j + margin_j) / (V_a + V_j)``, and straight constant-speed motions are
    sampled all at once.
    """
    crowd = Crowd.of(others)
    n = len(crowd)
    out = Windows(np.full(n, math.inf), np.full(n, -math.inf), np.full(n, math.inf))
    if n == 0:
        return out
    radius = a.radius + crowd.radius
    reach = radius + np.asarray(margins, dtype=float)
    lipschitz = a.v_bound + crowd.v_bound
    times = _common_times(a, crowd)
    gap = box_gaps(a.path.box, crowd.box)
    together = times[:, 0] <= times[:, 1]
    apart = together & (gap >= reach)
    out.outside[apart] = gap[apart] - radius[apart]
    live = np.flatnonzero(together & (gap < reach))
    if live.size == 0:
        return out
    t0, t1 = times[live, 0].min(), times[live, 1].max()
    moving = lipschitz[live] > 0
    h = float((reach[live][moving] / lipschitz[live][moving]).min()) if moving.any() \
        else t1 - t0
    count = int(min(_MAX_COARSE, math.ceil((t1 - t0) / h) + 1)) if h > 0 else 2
    t = np.linspace(t0, t1, max(count, 2))
    step = t[1] - t[0]
    p_a = a.position(t)
    near_crowd = crowd.take(live)
    x_b, y_b = _tracks(near_crowd, t)
    d = np.hypot(x_b - p_a[:, 0], y_b - p_a[:, 1])
    # A motion whose samples jump (by rounding, or a bad plan file) can hide its jumps
    # between two grid times.
    jumps = a.jump + near_crowd.jump
    bound = np.maximum(0.5 * (d[:, :-1] + d[:, 1:] - lipschitz[live, None] * step)
                       - jumps[:, None], gap[live, None])
    lo, hi = times[live, 0], times[live, 1]
    relevant = (t[None, 1:] >= lo[:, None]) & (t[None, :-1] <= hi[:, None])
    near = relevant & (bound < reach[live, None])
    any_near = near.any(axis=1)
    first = np.argmax(near, axis=1)
    last = near.shape[1] - 1 - np.argmax(near[:, ::-1], axis=1)
    j = np.arange(near.shape[1])
    beside = relevant & ~(any_near[:, None] & (j >= first[:, None]) & (j <= last[:, None]))
    out.outside[live] = np.where(beside, bound, np.inf).min(axis=1) - radius[live]
    near_pairs = live[any_near]
    out.lo[near_pairs] = np.maximum(t[first[any_near]], lo[any_near])
    out.hi[near_pairs] = np.minimum(t[last[any_near] + 1], hi[any_near])
    return out


def box_times(motion: Motion, box: np.ndarray) -> tuple[float, float]:
    """A time interval outside which ``motion`` is never in ``box`` (may be infinite).

    Exact for constant speed along one straight line (the segment clipped to the box,
    widened by a rounding margin; :func:`straight_box_times`); ``(-inf, inf)`` for any
    other motion.
    """
    if not is_straight_nominal(motion):
        return -math.inf, math.inf
    t_lo, t_hi = straight_box_times([motion], np.asarray(box, dtype=float)[None])
    return float(t_lo[0]), float(t_hi[0])


def straight_box_times(motions: Sequence[Motion], boxes: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`box_times` of :func:`is_straight_nominal` motions, motion ``k`` in box
    ``boxes[k]`` (shape (n, 4)), for all at once.

    The segment from the start to the end is clipped to the box, grown by a rounding
    margin, axis by axis (an axis along which the segment is flat only says whether it
    is in the box at all); the clipped arc lengths are then times at the motion's speed.
    """
    start = np.array([m.path.start for m in motions], dtype=float).reshape(-1, 2)
    end = np.array([m.path.end for m in motions], dtype=float).reshape(-1, 2)
    length = np.array([m.path.length for m in motions], dtype=float)
    slack = BOX_RTOL * (1.0 + np.abs(boxes).max(axis=1) + length)
    lo, hi = boxes[:, :2] - slack[:, None], boxes[:, 2:] + slack[:, None]
    u0, u1 = np.zeros(length.size), length.copy()
    never = np.zeros(length.size, dtype=bool)
    for axis in (0, 1):
        d = (end[:, axis] - start[:, axis]) / length
        flat = np.abs(d) < SLOPE
        never |= flat & ~((lo[:, axis] <= start[:, axis]) & (start[:, axis] <= hi[:, axis]))
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = (lo[:, axis] - start[:, axis]) / d, (hi[:, axis] - start[:, axis]) / d
        u0 = np.where(flat, u0, np.maximum(u0, np.minimum(a, b) - slack))
        u1 = np.where(flat, u1, np.minimum(u1, np.maximum(a, b) + slack))
    never |= u0 > u1
    t_start = np.array([m.t_start for m in motions], dtype=float)
    speed = np.array([m.speed for m in motions], dtype=float)
    # Before it starts and after it arrives the motion rests at an end of the segment.
    t_lo = np.where(u0 <= 0.0, -np.inf, t_start + u0 / speed)
    t_hi = np.where(u1 >= length, np.inf, t_start + u1 / speed)
    return np.where(never, np.inf, t_lo), np.where(never, -np.inf, t_hi)


def _common_times(a: Motion, others: Crowd) -> np.ndarray:
    """:func:`common_time` of ``a`` with each of ``others``, shape (n, 2)."""
    a_leaves = a.t_end if a.after_goal is AfterGoal.VANISH else np.inf
    hi = np.minimum(np.minimum(others.leaves, a_leaves), np.maximum(others.t_end, a.t_end))
    return np.column_stack([np.maximum(others.t_start, a.t_start), hi])


def _tracks(crowd: Crowd, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``x`` and ``y`` of every motion of ``crowd`` at times ``t``, each of shape
    (len(crowd), t.size).

    Constant speed along one straight line is evaluated for all such motions at once.
    """
    if crowd.straight.all():
        return line_tracks(crowd.lines(), t)
    x, y = np.empty((len(crowd), t.size)), np.empty((len(crowd), t.size))
    straight = np.flatnonzero(crowd.straight)
    if straight.size:
        x[straight], y[straight] = line_tracks(crowd.take(straight).lines(), t)
    for k in np.flatnonzero(~crowd.straight):
        x[k], y[k] = crowd[k].position(t).T
    return x, y
