"""The corridor: the free part of the STG around the traced speed path (its homotopy).

The front and the trace choose how the object passes each obstacle (before or after it).
The corridor keeps that choice and forgets the path's shape: in every STG column ``m`` (the
time span ``[t_m - dt/2, t_m + dt/2]``) it is the run of free cells ``[lo_m, hi_m]`` along
``s`` that contains the traced path. The optimal profile (``planning.optimal``) may move
anywhere inside it.

Conservative in continuous time. A free cell is collision-free as a whole rectangle
(``planning.stg``: its centre clears every obstacle by the distance both can move inside
the cell), so a motion is safe while ``(s(t), t)`` stays in free cells. For a motion that
never moves back (``v >= 0``), ``s(t) in [lo_m, hi_m]`` over a column's whole span holds
exactly when ``s`` at the span's start is ``>= lo_m`` and ``s`` at its end is ``<= hi_m``.
So the corridor's constraints are two-sided bounds on ``s`` at the column edges
``e_m = t_m + dt/2``: ``lo_{m+1} <= s(e_m) <= hi_m`` (see :meth:`Corridor.bounds`), linear
in a piecewise-jerk motion's knot values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tigrid.planning.stg import STG

# How many rows away from the traced point a free cell is looked for (the trace touches
# free cells at its probe points, which need not fall on column centres).
_SEARCH_ROWS = 2


@dataclass(frozen=True, eq=False)
class Corridor:
    """Per STG column, the free run of ``s`` that contains the traced path.

    Attributes
    ----------
    t : ndarray, shape (n_t,)
        Column centre times, seconds.
    dt : float
        Column width, seconds.
    lo, hi : ndarray, shape (n_t,)
        Bounds of the run along ``s`` (cell edges; ``-inf`` / ``inf`` where the run
        reaches the STG's first / last row). ``lo > hi`` where the path has no free cell.
    below, above : ndarray of int, shape (n_t,)
        Index into ``obstacle_names`` of the obstacle forbidding the cell just outside the
        run (-1: none, the STG's edge).
    obstacle_names : tuple of str
    """

    t: np.ndarray
    dt: float
    lo: np.ndarray
    hi: np.ndarray
    below: np.ndarray
    above: np.ndarray
    obstacle_names: tuple[str, ...]

    def column(self, time: float | np.ndarray) -> np.ndarray:
        """Index of the column whose span contains ``time`` (clipped to the STG)."""
        m = np.floor((np.asarray(time, float) - self.t[0]) / self.dt + 0.5)
        return np.clip(m, 0, self.t.size - 1).astype(int)

    def bounds(self, t_end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Constraints on ``s`` for a monotone motion from ``t[0]`` until ``t_end``.

        Returns
        -------
        times, lo, hi : ndarray
            ``lo <= s(times) <= hi``: the column edges strictly inside ``(t[0], t_end)``
            and ``t_end`` itself (``s(t_end)`` inside the run of its column).
        columns : ndarray of int, shape (n, 2)
            The columns whose lower and upper bound each row carries (for reasons).
        """
        m = np.arange(self.t.size - 1)
        edges = self.t[:-1] + 0.5 * self.dt
        inside = (edges > self.t[0]) & (edges < t_end)
        m = m[inside]
        last = int(self.column(t_end))
        times = np.append(edges[inside], t_end)
        lo = np.append(self.lo[m + 1], self.lo[last])
        hi = np.append(self.hi[m], self.hi[last])
        return times, lo, hi, np.column_stack([np.append(m + 1, last), np.append(m, last)])

    def at(self, time: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` of the column containing each ``time``."""
        m = self.column(time)
        return self.lo[m], self.hi[m]


def corridor(stg: STG, speed_path: np.ndarray) -> Corridor:
    """The corridor of ``speed_path`` (columns ``(s, t)``, real units) in ``stg``.

    After the path's last point (it ends on the goal line) the path stays at its end.
    """
    free = ~stg.forbidden
    n_s = stg.shape[0]
    s_path = np.interp(stg.t, speed_path[:, 1], speed_path[:, 0])
    k = np.rint((s_path - stg.s[0]) / stg.ds).astype(int).clip(0, n_s - 1)
    cols = np.arange(stg.t.size)
    # The nearest free row to the traced point: the path's own cell, else a neighbour.
    row = np.full(cols.size, -1)
    for offset in sorted(range(-_SEARCH_ROWS, _SEARCH_ROWS + 1), key=abs):
        candidate = (k + offset).clip(0, n_s - 1)
        take = (row < 0) & free[candidate, cols]
        row[take] = candidate[take]
    found = row >= 0
    row = np.where(found, row, 0)
    # The run around `row`: after the last forbidden row below it, before the first above,
    # found among the forbidden cells numbered column by column (column * n_s + row),
    # between two sentinels outside every column.
    blocked = np.concatenate([[-1], np.flatnonzero(stg.forbidden.T), [stg.forbidden.size]])
    base = cols * n_s
    p = np.searchsorted(blocked, base + row)
    below, above = blocked[p - 1] - base, blocked[p] - base
    k_lo = np.where(below >= 0, below, -1) + 1
    k_hi = np.where(above < n_s, above, n_s) - 1
    lo = np.where(k_lo > 0, stg.s[k_lo.clip(0, n_s - 1)] - 0.5 * stg.ds, -np.inf)
    hi = np.where(k_hi < n_s - 1, stg.s[k_hi.clip(0, n_s - 1)] + 0.5 * stg.ds, np.inf)
    lo = np.where(found, lo, np.inf)
    hi = np.where(found, hi, -np.inf)
    below = np.where(found & (k_lo > 0), stg.owner[(k_lo - 1).clip(0, n_s - 1), cols], -1)
    above = np.where(found & (k_hi < n_s - 1), stg.owner[(k_hi + 1).clip(0, n_s - 1), cols],
                     -1)
    return Corridor(stg.t.copy(), stg.dt, lo, hi, below.astype(int), above.astype(int),
                    stg.obstacle_names)
