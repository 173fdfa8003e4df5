"""Cone reachability on a space/time graph: which cells a speed path can use at all.

The Eikonal front of the paper is isotropic: left alone it would lead the trace through
cells that no motion within ``[v_min, v_max]`` can get to, or from which the goal cannot be
reached any more. Before the front is propagated, the planner restricts it to the
*domain*: cells reachable from the start within the velocity cone and from which the
source (the goal) is reachable within the cone. Motions are the lattice steps
``(c, d)`` (c cells along s, d cells along t, slope d/c inside the cone, c <= 4, d <= 8),
plus waiting (d cells along t only) when ``v_min == 0``; a step counts only when every cell
its segment touches is free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tigrid.tolerances import SLOPE

MAX_DS_CELLS = 4
MAX_DT_CELLS = 8


@dataclass(frozen=True)
class Step:
    """A lattice step of ``c`` cells along s and ``d`` along t, with its free-segment mask."""

    c: int
    d: int
    cells: tuple[tuple[int, int], ...]  # offsets of the cells its segment touches
    ok: np.ndarray  # bool (n_s - c, n_t - d): the step from (k, m) touches only free cells


def steps(free: np.ndarray, cone: tuple[float, float]) -> list[Step]:
    """The lattice steps inside ``cone = (slope_min, slope_max)`` (normalised dt'/ds)."""
    slope_min, slope_max = cone
    n_s, n_t = free.shape
    found = []
    # A step longer than the grid goes nowhere.
    for c in range(1, min(MAX_DS_CELLS, n_s - 1) + 1):
        for d in range(1, min(MAX_DT_CELLS, n_t - 1) + 1):
            if math.gcd(c, d) == 1 and slope_min - SLOPE <= d / c <= slope_max + SLOPE:
                cells = _segment_cells(c, d)
                found.append(Step(c, d, cells, _all_free(free, c, d, cells)))
    return found


def forward(free: np.ndarray, start: tuple[int, int], lattice: list[Step],
            wait: bool) -> np.ndarray:
    """Cells reachable from ``start`` by lattice steps (and waiting, if ``wait``)."""
    n_s, n_t = free.shape
    reach = np.zeros_like(free)
    reach[start] = free[start]
    for k in range(start[0], n_s):
        if wait:
            reach[k] = _fill_up(reach[k], free[k])
        row = reach[k]
        if not row.any():
            continue
        for step in lattice:
            if k + step.c < n_s:
                reach[k + step.c, step.d:] |= row[:n_t - step.d] & step.ok[k]
    return reach


def backward(free: np.ndarray, target: np.ndarray, lattice: list[Step], wait: bool) -> np.ndarray:
    """Cells from which some cell of ``target`` is reachable by lattice steps."""
    n_s, n_t = free.shape
    viable = target & free
    for k in range(n_s - 1, -1, -1):
        for step in lattice:
            if k + step.c < n_s:
                viable[k, :n_t - step.d] |= viable[k + step.c, step.d:] & step.ok[k]
        if wait:
            viable[k] = _fill_up(viable[k][::-1], free[k][::-1])[::-1]
    return viable


def _fill_up(reached: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Waiting: in each run of free cells, everything at or after a reached cell."""
    index = np.arange(reached.size)
    last_reached = np.maximum.accumulate(np.where(reached, index, -1))
    last_blocked = np.maximum.accumulate(np.where(free, -1, index))
    return free & (last_reached > last_blocked)


def corridor(domain: np.ndarray, lattice: list[Step]) -> np.ndarray:
    """``domain`` plus every cell that a lattice step between two domain cells touches.

    Lattice steps jump over cells, so the domain's cells need not be 4-connected; the
    Eikonal front (which moves between 4-neighbours) needs the cells in between.
    """
    n_s, n_t = domain.shape
    out = domain.copy()
    for step in lattice:
        used = domain[:n_s - step.c, :n_t - step.d] & domain[step.c:, step.d:] & step.ok
        for dx, dy in step.cells:
            out[dx:n_s - step.c + dx, dy:n_t - step.d + dy] |= used
    return out


def _segment_cells(c: int, d: int) -> tuple[tuple[int, int], ...]:
    """Offsets of the cells the segment from (0, 0) to (c, d) touches (sampled finely)."""
    n = 2 * max(c, d)
    offsets = set()
    for i in range(n + 1):
        x, y = c * i / n, d * i / n
        # A point on a cell border touches both cells.
        for dx in {math.floor(x + 0.5), math.ceil(x - 0.5)}:
            for dy in {math.floor(y + 0.5), math.ceil(y - 0.5)}:
                offsets.add((dx, dy))
    return tuple(sorted(offsets))


def _all_free(free: np.ndarray, c: int, d: int, cells) -> np.ndarray:
    """For every origin cell, whether all ``cells`` offsets from it are free."""
    n_s, n_t = free.shape
    ok = np.ones((max(n_s - c, 0), max(n_t - d, 0)), dtype=bool)
    for dx, dy in cells:
        ok &= free[dx:n_s - c + dx, dy:n_t - d + dy]
    return ok
