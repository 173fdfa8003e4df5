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
    # Rows are Python integers, bit m for column m: one step of one row is three
    # operations on n_t-bit numbers instead of three numpy calls.
    free_rows, oks = _bits(free), [_bits(step.ok) for step in lattice]
    reach = [0] * n_s
    reach[start[0]] = int(free[start]) << start[1]
    for k in range(start[0], n_s):
        row = reach[k]
        if wait:
            row = reach[k] = _fill_up(row, free_rows[k])
        if not row:
            continue
        for step, ok in zip(lattice, oks, strict=True):
            if k + step.c < n_s:
                reach[k + step.c] |= (row & ok[k]) << step.d
    return _unbits(reach, n_t)


def backward(free: np.ndarray, target: np.ndarray, lattice: list[Step], wait: bool) -> np.ndarray:
    """Cells from which some cell of ``target`` is reachable by lattice steps."""
    n_s, n_t = free.shape
    oks = [_bits(step.ok) for step in lattice]
    viable = _bits(target & free)
    # Waiting fills towards later t, so backward it fills towards earlier t: bit-reversed.
    reverse = _Reverse(n_t)
    free_reversed = _bits(free[:, ::-1])
    for k in range(n_s - 1, -1, -1):
        row = viable[k]
        for step, ok in zip(lattice, oks, strict=True):
            if k + step.c < n_s:
                row |= (viable[k + step.c] >> step.d) & ok[k]
        if wait:
            row = reverse(_fill_up(reverse(row), free_reversed[k]))
        viable[k] = row
    return _unbits(viable, n_t)


def _fill_up(reached: int, free: int) -> int:
    """Waiting: in each run of free bits, every bit at or after a reached one.

    Adding a run's lowest reached bit carries through the rest of the run and clears it;
    the complement of the sum marks those bits (the reached ones are put back).
    """
    reached &= free
    return free & (~(free + reached) | reached)


def _bits(mask: np.ndarray) -> list[int]:
    """Each row of a 2-D bool array as an integer (bit m = column m)."""
    packed = np.packbits(mask, axis=1, bitorder="little")
    data, width = packed.tobytes(), packed.shape[1]
    return [int.from_bytes(data[i:i + width], "little") for i in range(0, len(data), width)] \
        if width else [0] * mask.shape[0]


def _unbits(rows: list[int], n_t: int) -> np.ndarray:
    """The inverse of :func:`_bits`: rows of ``n_t`` columns."""
    width = (n_t + 7) // 8
    data = b"".join(row.to_bytes(width, "little") for row in rows)
    packed = np.frombuffer(data, dtype=np.uint8).reshape(len(rows), width)
    return np.unpackbits(packed, axis=1, count=n_t, bitorder="little").astype(bool)


class _Reverse:
    """Reverses the order of ``n`` bits of an integer (by bytes, through a table)."""

    _TABLE = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))

    def __init__(self, n: int):
        self.width = (n + 7) // 8
        self.pad = 8 * self.width - n

    def __call__(self, row: int) -> int:
        data = row.to_bytes(self.width, "little").translate(self._TABLE)[::-1]
        return int.from_bytes(data, "little") >> self.pad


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
