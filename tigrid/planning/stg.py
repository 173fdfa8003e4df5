"""Space/time graphs: the forbidden (s, t) cells of a dominant object among moving ones.

Axis 0 is s (rows), axis 1 is t (columns). Nodes ``s_k = s0 + k ds`` (the last one exactly
``s1``) and ``t_m = t0 + m dt`` with ``dt = ds / v0``, so nominal speed is the 45-degree
line and the Eikonal spacing is (ds, ds) in normalised units. Node (k, m) stands for the
cell ``[s_k - ds/2, s_k + ds/2] x [t_m - dt/2, t_m + dt/2]``.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from tigrid import runtime
from tigrid.check.broad import box_gap, box_gaps, straight_box_times
from tigrid.errors import PlanningError
from tigrid.model.geometry import (
    Motion,
    Route,
    desired_arrival,
    is_straight_nominal,
    nominal_motion,
    path_of,
    straight_positions,
)
from tigrid.model.scenario import AfterGoal, ObjectSpec, Regions, Scenario
from tigrid.model.settings import ObjectGrid, Settings
from tigrid.tolerances import COUNT, PARALLEL, ROUTE_RTOL

# Distance matrices are built this many elements at a time (rows x present columns).
_CHUNK_ELEMENTS = 1 << 21


@dataclass(frozen=True, eq=False)
class STG:
    """A space/time graph on a regular grid.

    Attributes
    ----------
    s, t : ndarray
        Node coordinates, shapes (n_s,) and (n_t,), in length units and seconds.
    ds, dt : float
        Cell size; ``dt = ds / v0``.
    v0, v_min, v_max : float
        Nominal speed and the speed limits of the dominant object.
    forbidden : ndarray of bool, shape (n_s, n_t)
    owner : ndarray of int16, shape (n_s, n_t)
        -1 for a free cell, else the index into ``obstacle_names`` of the obstacle that
        forbids it (the one whose distance is furthest inside its threshold).
    obstacle_names : tuple of str
    """

    s: np.ndarray
    t: np.ndarray
    ds: float
    dt: float
    v0: float
    v_min: float
    v_max: float
    forbidden: np.ndarray
    owner: np.ndarray
    obstacle_names: tuple[str, ...]

    @property
    def shape(self) -> tuple[int, int]:
        """(n_s, n_t)."""
        return self.forbidden.shape

    @property
    def spacing(self) -> tuple[float, float]:
        """Grid spacing in normalised units: (ds, ds), since one time step is ds / v0."""
        return (self.ds, self.ds)

    @property
    def cone(self) -> tuple[float, float]:
        """(slope_min, slope_max) of dt'/ds in normalised units: v0/v_max, v0/v_min.

        slope_max is inf when v_min is 0 (waiting is allowed).
        """
        slope_max = self.v0 / self.v_min if self.v_min > 0 else math.inf
        return (self.v0 / self.v_max, slope_max)

    def index(self, s, t):
        """Nearest node (k, m) to (s, t); ints for scalars, int arrays otherwise."""
        k = np.clip(np.rint((np.asarray(s, float) - self.s[0]) / self.ds), 0, self.s.size - 1)
        m = np.clip(np.rint((np.asarray(t, float) - self.t[0]) / self.dt), 0, self.t.size - 1)
        k, m = k.astype(int), m.astype(int)
        return (int(k), int(m)) if k.ndim == 0 and m.ndim == 0 else (k, m)


def build_stg(path: Route, radius: float, v0: float, v_min: float, v_max: float,
              obstacles: Sequence[Motion], *, s_range: tuple[float, float] | None = None,
              t0: float, horizon: float, ds: float, regions: Regions = Regions.EXACT,
              broad_phase: bool = True) -> STG:
    """Build the STG of an object of ``radius`` moving along ``path`` among ``obstacles``.

    Parameters
    ----------
    path, radius : the dominant object's path and safety radius.
    v0, v_min, v_max : its nominal speed and limits (v0 sets dt = ds / v0).
    obstacles : motions it must avoid.
    s_range : (s0, s1) along ``path``; default the whole path.
    t0, horizon : the time axis covers at least [t0, t0 + horizon].
    ds : largest cell length; shrunk so that a whole number of cells spans s_range.
    regions : EXACT (conservative disk-vs-disk test) or PAPER (Eqs. 1-3 rectangles).
    broad_phase : skip obstacles, and the times, too far from the path to forbid a cell
        (:mod:`tigrid.check.broad`); False computes every present column (the same grid).

    Notes
    -----
    Exact: a cell is forbidden when its centre distance to obstacle j is below
    ``R_i + R_j + ds/2 + v_bound_j dt/2``: inside the cell, i moves at most ds/2
    along its path and j at most ``v_bound_j dt/2``, so no point of a free cell collides.
    j counts when present anywhere in the cell's time span, at its position clamped into its
    presence interval (the clamped time is still within dt/2 of every present instant).

    Paper: for straight paths crossing at angle a (a <= 90 degrees), cells whose centre lies
    in the rectangle ``|s - s_c| <= MFD(i,j)/2``, ``|s_j(t) - sigma_c| <= MFD(j,i)/2`` with j
    present (at constant speed the latter is ``|t - t_c| <= FTI(i,j)/2``). Paths whose
    segments do not intersect give no region; parallel or collinear paths (csc a infinite)
    fall back to the exact region for that pair. Curved paths raise PlanningError.
    """
    s0, s1 = (0.0, path.length) if s_range is None else map(float, s_range)
    for value, what in ((ds, "ds"), (horizon, "horizon"), (v0, "v0"), (v_max, "v_max")):
        if not value > 0:
            raise ValueError(f"build_stg: {what} must be > 0, got {value}")
    if not 0.0 <= s0 < s1 <= path.length + COUNT:
        raise ValueError(f"build_stg: s_range must satisfy 0 <= s0 < s1 <= {path.length}, "
                         f"got ({s0}, {s1})")
    n_cells = max(1, math.ceil((s1 - s0) / ds - COUNT))
    s = np.linspace(s0, s1, n_cells + 1)
    ds = (s1 - s0) / n_cells
    dt = ds / v0
    t = t0 + dt * np.arange(math.ceil(horizon / dt - COUNT) + 1)
    if regions is Regions.PAPER:
        forbidden, owner = _paper_regions(path, radius, s, t, ds, dt, obstacles)
    else:
        forbidden, owner = _exact_regions(path, radius, s, t, ds, dt, obstacles, broad_phase)
    return STG(s, t, ds, dt, float(v0), float(v_min), float(v_max), forbidden, owner,
               tuple(o.name for o in obstacles))


def _exact_regions(path: Route, radius: float, s: np.ndarray, t: np.ndarray, ds: float,
                   dt: float, obstacles: Sequence[Motion], broad_phase: bool = True):
    """Conservative forbidden cells and their owners (see build_stg).

    Here each obstacle is reduced to the columns it is tested in, its positions there
    and the band of rows near it; the distances are taken by one compiled kernel
    (:mod:`tigrid.planning._stg_kernel`).
    """
    p_i = path.position(s)
    box_i = np.concatenate([p_i.min(axis=0), p_i.max(axis=0)])
    entries: list[_Entry] = []
    straight: list[tuple[int, float]] = []  # done all at once, below
    for j, obs in enumerate(obstacles):
        threshold = radius + obs.radius + 0.5 * ds + 0.5 * obs.v_bound * dt
        # Broad phase: an obstacle whose route stays further than the threshold from this
        # part of the path forbids nothing, and one forbids nothing while it is that far
        # (outside its times in the grown box: bounded for straight constant-speed
        # motions only, by broad.straight_box_times in _straight_entries).
        if broad_phase and box_gap(obs.path.box, box_i) >= threshold:
            continue
        if is_straight_nominal(obs):
            straight.append((j, threshold))
            continue
        present = _present_in_span(obs, t, dt)
        cols = np.flatnonzero(present)
        if cols.size == 0:
            continue
        p_j = obs.position(np.clip(t[cols], obs.t_start, obs.t_end))
        if broad_phase:
            near = np.all((p_j >= box_i[:2] - threshold) & (p_j <= box_i[2:] + threshold),
                          axis=1)
            cols, p_j = cols[near], p_j[near]
            if cols.size == 0:
                continue
        # Only rows inside j's bounding box (grown by the threshold) can be forbidden by j:
        # the band from the first to the last of them (the rows between are further than
        # the threshold from every position, so testing them changes no cell).
        lo, hi = p_j.min(axis=0) - threshold, p_j.max(axis=0) + threshold
        rows = np.flatnonzero(np.all((p_i >= lo) & (p_i <= hi), axis=1))
        if rows.size:
            entries.append(_Entry(j, threshold, int(rows[0]), int(rows[-1]), cols, p_j))
    # The same tests for the straight constant-speed obstacles, a block of them at a time
    # as arrays: their Python per obstacle cost more than the kernel.
    block = max(1, _STRAIGHT_CELLS // p_i.shape[0])
    for k in range(0, len(straight), block):
        entries += _straight_entries(straight[k:k + block], obstacles, p_i, box_i, t, dt,
                                     broad_phase)
    entries.sort(key=lambda entry: entry.index)  # the kernel gives a tie to the first
    return _nearest(p_i, t.size, entries)


# Obstacles x rows per block of :func:`_straight_entries` (the size of its row test).
_STRAIGHT_CELLS = 1 << 18


def _straight_entries(straight: list[tuple[int, float]],
                      obstacles: Sequence[Motion], p_i: np.ndarray, box_i: np.ndarray,
                      t: np.ndarray, dt: float, broad_phase: bool) -> list[_Entry]:
    """:func:`_exact_regions`' entries of straight constant-speed obstacles
    ``(index, threshold)``: its per-obstacle tests on arrays, with the same values.

    Each test of a column's time there holds on a run of columns (``t`` increases), so an
    obstacle's columns are the run where all hold, found by ``searchsorted``; the
    positions and box tests of every obstacle's run are taken in one pass.
    """
    index = [j for j, _ in straight]
    threshold = np.array([row[1] for row in straight])
    motions = [obstacles[j] for j in index]
    t_lo, t_hi = np.full(len(index), -np.inf), np.full(len(index), np.inf)
    if broad_phase:  # the times in the grown box
        t_lo, t_hi = straight_box_times(motions, np.concatenate(
            [box_i[:2] - threshold[:, None], box_i[2:] + threshold[:, None]], axis=1))
    t_start = np.array([m.t_start for m in motions])
    t_end = np.array([m.t_end for m in motions])
    vanish = np.array([m.after_goal is AfterGoal.VANISH for m in motions])
    # _present_in_span, and the times in the grown box: the columns first..last
    first = np.maximum(np.searchsorted(t + 0.5 * dt, t_start, side="left"),
                       np.searchsorted(t, t_lo - dt, side="left"))
    last = np.minimum(np.where(vanish, np.searchsorted(t - 0.5 * dt, t_end, side="right"),
                               t.size),
                      np.searchsorted(t, t_hi + dt, side="right")) - 1
    count = np.maximum(last - first + 1, 0)
    keep = np.flatnonzero(count)
    if keep.size == 0:
        return []
    count, first = count[keep], first[keep]
    starts = np.concatenate([[0], np.cumsum(count)[:-1]])
    owner = np.repeat(np.arange(keep.size), count)  # the obstacle (of keep) of each column
    cols = first[owner] + np.arange(owner.size) - starts[owner]
    lanes = [motions[k] for k in keep]
    p_j = straight_positions(lanes, np.clip(t[cols], t_start[keep][owner], t_end[keep][owner]),
                             owner)
    thr = threshold[keep]
    near = np.ones(cols.size, dtype=bool)
    if broad_phase:
        near = np.all((p_j >= (box_i[:2] - thr[:, None])[owner])
                      & (p_j <= (box_i[2:] + thr[:, None])[owner]), axis=1)
    lo = np.minimum.reduceat(np.where(near[:, None], p_j, np.inf), starts) - thr[:, None]
    hi = np.maximum.reduceat(np.where(near[:, None], p_j, -np.inf), starts) + thr[:, None]
    x, y = p_i[:, 0], p_i[:, 1]
    inside = (x >= lo[:, :1]) & (x <= hi[:, :1]) & (y >= lo[:, 1:]) & (y <= hi[:, 1:])
    # The obstacles with a row in their box and a column near the dominant object, in
    # order; each one's near columns and positions.
    kept = inside.any(axis=1) & np.logical_or.reduceat(near, starts)
    take = near & kept[owner]
    ks = np.flatnonzero(kept)
    if ks.size == 0:
        return []
    bounds = np.cumsum(np.add.reduceat(take.astype(np.intp), starts)[ks])[:-1]
    first_row = inside.argmax(axis=1)
    last_row = inside.shape[1] - 1 - inside[:, ::-1].argmax(axis=1)
    return [_Entry(index[keep[k]], float(thr[k]), int(first_row[k]), int(last_row[k]), c, p)
            for k, c, p in zip(ks, np.split(cols[take], bounds), np.split(p_j[take], bounds),
                               strict=True)]


class _Entry(NamedTuple):
    """One obstacle as the distance kernel tests it."""

    index: int             # into the obstacles (the owner it gives a cell)
    threshold: float       # R_i + R_j + ds/2 + v_bound_j dt/2
    first_row: int         # the band of rows it is tested on
    last_row: int
    cols: np.ndarray       # the columns it is tested in
    positions: np.ndarray  # its position at each of them, shape (cols.size, 2)


def _nearest(p_i: np.ndarray, n_t: int,
             entries: Sequence[_Entry]) -> tuple[np.ndarray, np.ndarray]:
    """Forbidden cells and owners from the compiled distance test.

    Parameters
    ----------
    p_i : ndarray, shape (n_s, 2)
        The dominant object's position at each row.
    n_t : int
        Columns of the grid.
    entries : sequence of _Entry
        The obstacles to test, in obstacle order.

    Returns
    -------
    forbidden : ndarray of bool, shape (n_s, n_t)
    owner : ndarray of int16, shape (n_s, n_t)
        The obstacle whose ``distance - threshold`` is smallest (the first on a tie),
        -1 where free.
    """
    best = np.full((p_i.shape[0], n_t), np.inf)
    owner = np.full(best.shape, -1, dtype=np.int32)
    if entries:
        runtime.ensure_init()
        from tigrid.planning._stg_kernel import nearest_kernel

        nearest_kernel(
            np.ascontiguousarray(p_i, dtype=np.float64),
            np.array([(e.first_row, e.last_row) for e in entries], dtype=np.int32),
            np.cumsum([0] + [e.cols.size for e in entries], dtype=np.int32),
            np.array([e.threshold for e in entries], dtype=np.float64),
            np.array([e.index for e in entries], dtype=np.int32),
            np.concatenate([e.cols for e in entries]).astype(np.int32),
            np.ascontiguousarray(np.concatenate([e.positions for e in entries]),
                                 dtype=np.float64),
            best, owner)
    return best < 0, owner.astype(np.int16)


def warm_up() -> float:
    """Compile the distance kernel (once per process; Taichi's offline cache keeps it
    between processes); the seconds it took, 0.0 when it was ready."""
    global _warm
    if _warm:
        return 0.0
    clock = time.perf_counter()
    _nearest(np.zeros((1, 2)), 1, [_Entry(0, 1.0, 0, 0, np.zeros(1, dtype=int), np.zeros((1, 2)))])
    _warm = True
    return time.perf_counter() - clock


_warm = False


def _present_in_span(obs: Motion, t: np.ndarray, dt: float) -> np.ndarray:
    """Whether ``obs`` is present at some instant of each cell's span [t - dt/2, t + dt/2]."""
    present = t + 0.5 * dt >= obs.t_start
    if obs.after_goal is AfterGoal.VANISH:
        present &= t - 0.5 * dt <= obs.t_end
    return present


def _paper_regions(path: Route, radius: float, s: np.ndarray, t: np.ndarray, ds: float,
                   dt: float, obstacles: Sequence[Motion]):
    """Eqs. 1-3 rectangles (see build_stg); the first obstacle owns overlapping cells."""
    if not path.is_straight():
        raise PlanningError("the path is curved and the paper gives no MFD formula for it; "
                            "use regions = \"exact\"")
    owner = np.full((s.size, t.size), -1, dtype=np.int16)
    for j, obs in enumerate(obstacles):
        if not obs.path.is_straight():
            raise PlanningError(f"object '{obs.name}' has a curved path and the paper gives no "
                                "MFD formula for it; use regions = \"exact\"")
        rect = _paper_rectangle(path, radius, obs, s, t)
        if rect is None:  # parallel paths: no crossing angle, use the true region
            rect, _ = _exact_regions(path, radius, s, t, ds, dt, [obs])
        owner[rect & (owner < 0)] = j
    return owner >= 0, owner


def _paper_rectangle(path: Route, radius: float, obs: Motion, s: np.ndarray, t: np.ndarray):
    """Cells inside the Eqs. 1-3 rectangle of one obstacle; None for parallel paths."""
    e_i, e_j = _unit(path.heading(0.0)), _unit(obs.path.heading(0.0))
    cross = _cross(e_i, e_j)
    if abs(cross) < PARALLEL:
        return None
    w = np.asarray(obs.path.start) - path.start
    s_c = _cross(w, e_j) / cross        # crossing point along i's path
    sigma_c = _cross(w, e_i) / cross    # ... and along j's path
    empty = np.zeros((s.size, t.size), dtype=bool)
    if not (0 <= s_c <= path.length and 0 <= sigma_c <= obs.path.length):
        return empty
    sin_a, cos_a = abs(cross), abs(float(np.dot(e_i, e_j)))  # a folded into (0, 90] degrees
    mfd_ij = 2 * radius * cos_a / sin_a + 2 * obs.radius / sin_a
    mfd_ji = 2 * obs.radius * cos_a / sin_a + 2 * radius / sin_a
    rows = np.abs(s - s_c) <= 0.5 * mfd_ij
    cols = obs.present(t) & (np.abs(obs.s(t) - sigma_c) <= 0.5 * mfd_ji)
    return rows[:, None] & cols[None, :]


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def _cross(u: np.ndarray, v: np.ndarray) -> float | np.ndarray:
    """z component of u x v for 2-D vectors (arrays: along the last axis)."""
    if np.ndim(u) == 1 and np.ndim(v) == 1:
        return float(u[0] * v[1] - u[1] * v[0])
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def object_grid(settings: Settings, obj: ObjectSpec, obstacles: Sequence[Motion]) -> ObjectGrid:
    """The resolution of ``obj``'s STG among ``obstacles`` (:meth:`Settings.grid`).

    The default horizon waits only for the obstacles that can come near the path at all
    (:func:`relevant`): one far away, however slow, does not stretch it. A given horizon
    waits for none, so then nothing is asked.
    """
    t_last = obj.start_time
    if not settings.horizon:
        near = relevant_many(obj, obstacles)
        t_last = max((o.t_end for o, keep in zip(obstacles, near, strict=True) if keep),
                     default=obj.start_time)
    return settings.grid(
        length=path_of(obj).length, speed=obj.speed, start_time=obj.start_time,
        desired=desired_arrival(obj), min_radius=min([obj.radius] + [o.radius for o in obstacles]),
        t_last=t_last)


# Points per route when testing whether two routes come near each other: the first
# sampling, and the most (the finest spacing wanted is about R_i + R_j).
_ROUTE_POINTS_FIRST = 17
_ROUTE_POINTS = 2000


def relevant(obj: ObjectSpec, other: Motion) -> bool:
    """Whether ``other``'s disk, anywhere on its route, can come within reach of ``obj``'s
    disk anywhere on its path (conservative: True when in doubt).

    Both routes are sampled ``h`` apart along their length; every point of a route is
    within ``h / 2`` of a sample, so two routes whose samples stay more than
    ``R_i + R_j + (h_i + h_j) / 2`` apart never come within ``R_i + R_j``, and two
    samples closer than ``R_i + R_j`` settle it the other way. Between the two the
    spacing is halved, down to about ``R_i + R_j``. Depends on the routes and radii only,
    so each pair is worked out once per process.
    """
    return _routes_near(obj.start, obj.path, obj.radius,
                        other.path.start, other.path.segments, other.radius)


def relevant_many(obj: ObjectSpec, others: Sequence[Motion]) -> np.ndarray:
    """:func:`relevant` of ``obj`` with each of ``others``, as a bool array: the same answers.

    Two routes of lines only are decided by their exact distance ``d``, all pairs at once:
    ``d < R_i + R_j`` is a True of :func:`relevant` (its samples are never more than its
    slack further apart than ``d``), and ``d`` beyond ``R_i + R_j`` plus the slack of its
    finest sampling a False (its samples are never closer than ``d``). Only a pair in
    between (within :data:`tigrid.tolerances.ROUTE_RTOL` of either), or one with an arc, is
    sampled.
    """
    out = np.zeros(len(others), dtype=bool)
    if not others:
        return out
    path = path_of(obj)
    reach = obj.radius + np.array([o.radius for o in others])
    gap = box_gaps(path.box, np.array([o.path.box for o in others]).reshape(-1, 4))
    exact = np.full(len(others), np.nan)
    lines = [k for k in np.flatnonzero(gap < reach) if others[k].path.vertices is not None]
    if path.vertices is not None and lines:
        exact[lines] = polyline_distances(path.vertices,
                                           [others[k].path.vertices for k in lines])
    lengths = np.array([o.path.length for o in others])
    scale = 1.0 + lengths + path.length + np.maximum(np.abs(path.box).max(), np.abs(
        np.array([o.path.box for o in others])).max(axis=1))
    tol = ROUTE_RTOL * scale
    slack = 0.5 * (_finest_spacing(path.length, reach) + _finest_spacing(lengths, reach))
    out[exact < reach - tol] = True
    doubt = (gap < reach) & ~(exact < reach - tol) & ~(exact >= reach + slack + tol)
    for k in np.flatnonzero(doubt):
        out[k] = relevant(obj, others[k])
    return out


def _finest_spacing(length, reach):
    """The spacing of the finest sampling of a route in :func:`_routes_near`."""
    n = np.minimum(np.maximum(np.ceil(length / reach) + 1, 2), _ROUTE_POINTS).astype(int)
    return length / (n - 1)


def polyline_distances(mine: np.ndarray, theirs: list[np.ndarray]) -> np.ndarray:
    """The distance of the polyline through ``mine`` (points, shape (n, 2)) to each
    polyline of ``theirs``, exactly (up to rounding); ``Route.vertices`` are such points."""
    q = np.concatenate([v[:-1] for v in theirs])
    q1 = np.concatenate([v[1:] for v in theirs])
    starts = np.cumsum([0] + [len(v) - 1 for v in theirs[:-1]])
    p, p1 = mine[:-1, None, :], mine[1:, None, :]
    q, q1 = q[None], q1[None]
    d = np.minimum(np.minimum(_point_segment(p, q, q1), _point_segment(p1, q, q1)),
                   np.minimum(_point_segment(q, p, p1), _point_segment(q1, p, p1)))
    crossing = ((_cross(p1 - p, q - p) * _cross(p1 - p, q1 - p) < 0)
                & (_cross(q1 - q, p - q) * _cross(q1 - q, p1 - q) < 0))
    d = np.where(crossing, 0.0, d).min(axis=0)
    return np.minimum.reduceat(d, starts)


def _point_segment(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points ``x`` to segments ``a``-``b`` (broadcast, trailing axis 2)."""
    ab = b - a
    u = np.clip(((x - a) * ab).sum(axis=-1) / (ab * ab).sum(axis=-1), 0.0, 1.0)
    off = x - (a + u[..., None] * ab)
    return np.hypot(off[..., 0], off[..., 1])


@functools.lru_cache(maxsize=1 << 16)
def _routes_near(start_a, segments_a, radius_a, start_b, segments_b, radius_b) -> bool:
    a, b = Route(start_a, segments_a), Route(start_b, segments_b)
    reach = radius_a + radius_b
    if box_gap(a.box, b.box) >= reach:
        return False
    finest = [int(min(max(math.ceil(r.length / reach) + 1, 2), _ROUTE_POINTS)) for r in (a, b)]
    n = [min(_ROUTE_POINTS_FIRST, m) for m in finest]
    while True:
        mine = a.position(np.linspace(0.0, a.length, n[0]))
        theirs = b.position(np.linspace(0.0, b.length, n[1]))
        step = max(1, _CHUNK_ELEMENTS // theirs.shape[0])
        closest = min(float(np.min(np.hypot(mine[k:k + step, None, 0] - theirs[None, :, 0],
                                            mine[k:k + step, None, 1] - theirs[None, :, 1])))
                      for k in range(0, mine.shape[0], step))
        slack = 0.5 * (a.length / (n[0] - 1) + b.length / (n[1] - 1))
        if closest - slack >= reach:
            return False
        if closest < reach or n == finest:
            return True
        n = [min(2 * k - 1, m) for k, m in zip(n, finest, strict=True)]


def object_stg(scenario: Scenario, name: str, *, n_s: int | None = None,
               n_t: int | None = None, regions: Regions | str | None = None) -> STG:
    """The STG of controllable ``name`` over its whole path, for benchmarks and scaling.

    Obstacles are the uncontrolled objects and the NOMINAL motions of higher-priority
    controllables. ``n_s`` / ``n_t`` fix the grid size; otherwise the scenario's ds and
    horizon or the defaults apply.
    """
    obj = scenario.object(name)
    if not obj.controllable:
        raise ValueError(f"object_stg: object {name!r} is not controllable")
    settings = scenario.planning
    obstacles = [nominal_motion(o, settings.after_goal) for o in scenario.avoided_by(obj)]
    path = path_of(obj)
    grid = object_grid(settings, obj, obstacles)
    ds = path.length / (n_s - 1) if n_s is not None else grid.ds
    horizon = (n_t - 1) * ds / obj.speed if n_t is not None else grid.horizon
    return build_stg(path, obj.radius, obj.speed, obj.v_min, obj.v_max, obstacles,
                     t0=obj.start_time, horizon=horizon, ds=ds,
                     regions=Regions(regions or settings.regions))
