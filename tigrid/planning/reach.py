"""Cone reachability on a space/time graph: which cells a speed path can use at all.

The Eikonal front of the paper is isotropic: left alone it would lead the trace through
cells that no motion within ``[v_min, v_max]`` can get to, or from which the goal cannot be
reached any more. Before the front is propagated, the planner restricts it to the
*domain*: cells reachable from the start within the velocity cone and from which the
source (the goal) is reachable within the cone. Motions are the lattice steps
``(c, d)`` (c cells along s, d cells along t, slope d/c inside the cone, c <= 4, d <= 8),
plus waiting (d cells along t only) when ``v_min == 0``; a step counts only when every cell
its segment touches is free.

The recurrences run compiled: Taichi kernels on bit rows (64 cells per word, a step
``(c, d)`` a shift by ``d`` bits, waiting a Kogge-Stone fill within the runs of free
bits). Forward and backward are serial, row after row, since each row depends on the rows
before it. Which steps are free runs rows in parallel, as an AND over each step's cells
taken run by run (:func:`_spans`: at one s offset a step's cells are a run along t), from
each row's runs of free cells worked out once; the corridor is gathered word by word in
parallel, over only the words where used steps start. Measured per planning grid (the
paper examples and a dense 16-robot fleet, medians): forward 1.3-2.3 ms and backward
1.1-1.7 ms where the Python integer rows they replace took 7-13 ms; on paper_example2's
401 x 802 grids which steps are free 2.3-3 ms and the corridor 2.5-3 ms, where cell by
cell and row after row they took 4 and 5 ms (same process, one after the other).
Compiling the kernels (or loading them from Taichi's offline cache) takes ~0.4 s once per
process, counted in the planner's ``warmup_s``.
"""

import functools
import math
import time
from dataclasses import dataclass

import numpy as np
import taichi as ti

from tigrid import runtime
from tigrid.tolerances import SLOPE

MAX_DS_CELLS = 4
MAX_DT_CELLS = 8


@dataclass(frozen=True)
class Step:
    """A lattice step of ``c`` cells along s and ``d`` along t."""

    c: int
    d: int
    cells: tuple[tuple[int, int], ...]  # offsets of the cells its segment touches


@dataclass(frozen=True, eq=False)
class Lattice:
    """The lattice steps inside a cone, and where on one grid each is free.

    Attributes
    ----------
    steps : tuple of Step
    ok : ndarray of uint64, shape (len(steps), n_s, words)
        Bit rows (bit m of row k is bit ``m % 64`` of word ``m // 64``): the step from
        cell (k, m) touches only free cells.
    moves, spans, first : ndarray of int32
        The steps as the kernels take them: each step's ``(c, d)``; every step's cells
        as runs along t, step after step (``(dx, dy, length)``: the cells ``(dx, dy)``
        to ``(dx, dy + length - 1)``; :func:`_spans`); where each step's runs start (and
        the end).
    """

    steps: tuple[Step, ...]
    ok: np.ndarray
    moves: np.ndarray
    spans: np.ndarray
    first: np.ndarray

    def __iter__(self):
        return iter(self.steps)

    def __len__(self) -> int:
        return len(self.steps)


def steps(free: np.ndarray, cone: tuple[float, float]) -> Lattice:
    """The lattice steps inside ``cone = (slope_min, slope_max)`` (normalised dt'/ds),
    and where on ``free`` each is free."""
    slope_min, slope_max = cone
    n_s, n_t = free.shape
    found = []
    # A step longer than the grid goes nowhere.
    for c in range(1, min(MAX_DS_CELLS, n_s - 1) + 1):
        for d in range(1, min(MAX_DT_CELLS, n_t - 1) + 1):
            if math.gcd(c, d) == 1 and slope_min - SLOPE <= d / c <= slope_max + SLOPE:
                found.append(Step(c, d, _segment_cells(c, d)))
    words = _words(free)
    spans = [_spans(step.cells) for step in found]
    lattice = Lattice(
        tuple(found), np.zeros((max(len(found), 1), *words.shape), np.uint64),
        np.array([(step.c, step.d) for step in found], dtype=np.int32).reshape(-1, 2),
        np.array([run for runs in spans for run in runs], dtype=np.int32).reshape(-1, 3),
        np.cumsum([0] + [len(runs) for runs in spans], dtype=np.int32))
    if found:
        longest = int(lattice.spans[:, 2].max())
        # and a word of zeros after each row: the shifts need no test at its end
        runs = np.zeros((longest, words.shape[0], words.shape[1] + 1), np.uint64)
        _free_runs(words, runs)
        _step_free(runs, lattice.moves, lattice.spans, lattice.first, lattice.ok)
    return lattice


def forward(free: np.ndarray, start: tuple[int, int], lattice: Lattice,
            wait: bool) -> np.ndarray:
    """Cells reachable from ``start`` by lattice steps (and waiting, if ``wait``)."""
    out = np.zeros_like(free)
    out[start] = free[start]
    reached = _words(out)
    _forward(_words(free), lattice.ok, lattice.moves, int(start[0]), int(wait), reached)
    return _mask(reached, free.shape[1])


def backward(free: np.ndarray, target: np.ndarray, lattice: Lattice, wait: bool) -> np.ndarray:
    """Cells from which some cell of ``target`` is reachable by lattice steps."""
    viable = _words(target & free)
    _backward(_words(free), lattice.ok, lattice.moves, int(wait), viable)
    return _mask(viable, free.shape[1])


def corridor(domain: np.ndarray, lattice: Lattice) -> np.ndarray:
    """``domain`` plus every cell that a lattice step between two domain cells touches.

    Lattice steps jump over cells, so the domain's cells need not be 4-connected; the
    Eikonal front (which moves between 4-neighbours) needs the cells in between.
    """
    words = _words(domain)
    n_steps = lattice.ok.shape[0]
    used = np.empty(lattice.ok.shape, np.uint64)
    extent = np.empty((n_steps, words.shape[0], 2), np.int32)
    _used_steps(words, lattice.ok, lattice.moves, used, extent)
    out = np.empty_like(words)
    _corridor(words, used, extent, lattice.spans, lattice.first, out)
    return _mask(out, domain.shape[1])


def warm_up() -> float:
    """Compile the kernels (once per process; Taichi's offline cache keeps them between
    processes); the seconds it took, 0.0 when they were ready."""
    global _warm
    if _warm:
        return 0.0
    clock = time.perf_counter()
    free = np.ones((3, 3), dtype=bool)
    lattice = steps(free, (0.5, math.inf))
    corridor(forward(free, (0, 0), lattice, True) & backward(free, free, lattice, True),
             lattice)
    _warm = True
    return time.perf_counter() - clock


_warm = False


# -- bit rows: bit m of a row is bit m % 64 of its word m // 64 ------------------------------

def _words(mask: np.ndarray) -> np.ndarray:
    """Rows of a 2-D bool array as little-endian 64-bit words, shape (rows, words)
    (Taichi initialised for the kernels that take them)."""
    runtime.ensure_init()
    packed = np.packbits(mask, axis=-1, bitorder="little")
    width = 8 * max(1, -(-packed.shape[-1] // 8))
    padded = np.zeros((*packed.shape[:-1], width), dtype=np.uint8)
    padded[..., :packed.shape[-1]] = packed
    return padded.view("<u8")


def _mask(words: np.ndarray, n_t: int) -> np.ndarray:
    """The inverse of :func:`_words`: a bool array of ``n_t`` columns."""
    return np.unpackbits(np.ascontiguousarray(words).view(np.uint8), axis=-1, count=n_t,
                         bitorder="little").astype(bool)


# -- kernels (serial: each row depends on the rows before it) --------------------------------

_Rows = ti.types.ndarray(dtype=ti.u64, ndim=2)
_StepRows = ti.types.ndarray(dtype=ti.u64, ndim=3)
_Ints = ti.types.ndarray(dtype=ti.i32, ndim=2)


@ti.func
def _word(rows: ti.template(), k, w):
    """Word ``w`` of row ``k``, 0 outside the row."""
    x = ti.u64(0)
    if 0 <= w < rows.shape[1]:
        x = rows[k, w]
    return x


@ti.func
def _up(x, below, d):
    """A word shifted towards higher bits by ``d`` (0 <= d < 64), filled from the word
    below it."""
    r = x << ti.u64(d)
    if d > 0:
        r |= below >> ti.u64(64 - d)
    return r


@ti.func
def _down(x, above, d):
    """A word shifted towards lower bits by ``d`` (0 <= d < 64), filled from the word
    above it."""
    r = x >> ti.u64(d)
    if d > 0:
        r |= above << ti.u64(64 - d)
    return r


@ti.func
def _fill(g, p, up: ti.template()):
    """Every bit of ``p`` joined to a bit of ``g & p`` through bits of ``p`` (towards
    higher bits if ``up``, else lower): Kogge-Stone, six doublings for 64 bits."""
    g &= p
    for i in ti.static(range(6)):
        if ti.static(up):
            g |= p & (g << ti.u64(1 << i))
            p &= p << ti.u64(1 << i)
        else:
            g |= p & (g >> ti.u64(1 << i))
            p &= p >> ti.u64(1 << i)
    return g


@ti.kernel
def _free_runs(free: _Rows, runs: _StepRows):
    # runs[L - 1]: bit m set where the L cells m, ..., m + L - 1 of the row are all free.
    for k in range(free.shape[0]):
        for w in range(free.shape[1]):
            x = free[k, w]
            runs[0, k, w] = x
            for length in range(1, runs.shape[0]):
                x &= _down(free[k, w], _word(free, k, w + 1), length)
                runs[length, k, w] = x


@ti.kernel
def _step_free(runs: _StepRows, moves: _Ints, spans: _Ints,
               first: ti.types.ndarray(dtype=ti.i32, ndim=1), ok: _StepRows):
    n_s, n_w = ok.shape[1], ok.shape[2]
    # Steps and rows in parallel: each writes its own words, the AND of the step's runs of
    # cells. A step's cells include its end (c, d), so the origins whose end is off the
    # grid come out 0.
    for i, k in ti.ndrange(moves.shape[0], n_s):
        if k + moves[i, 0] < n_s:
            for w in range(n_w):
                ok[i, k, w] = ~ti.u64(0)
            for e in range(first[i], first[i + 1]):
                dx, dy, run = spans[e, 0], spans[e, 1], spans[e, 2] - 1
                for w in range(n_w):
                    ok[i, k, w] &= _down(runs[run, k + dx, w], runs[run, k + dx, w + 1], dy)


@ti.kernel
def _forward(free: _Rows, ok: _StepRows, moves: _Ints, k0: ti.i32, wait: ti.i32,
             out: _Rows):
    n_s, n_w = free.shape[0], free.shape[1]
    ti.loop_config(serialize=True)
    for k in range(k0, n_s):
        if wait:
            # Waiting: in each run of free cells, every cell at or after a reached one;
            # a run crossing into the next word carries this word's top bit.
            carry = ti.u64(0)
            for w in range(n_w):
                g = _fill(out[k, w] | carry, free[k, w], True)
                out[k, w] = g
                carry = g >> ti.u64(63)
        for i in range(moves.shape[0]):
            c, d = moves[i, 0], moves[i, 1]
            if k + c < n_s:
                below = ti.u64(0)
                for w in range(n_w):
                    x = out[k, w] & ok[i, k, w]
                    out[k + c, w] |= _up(x, below, d)
                    below = x


@ti.kernel
def _backward(free: _Rows, ok: _StepRows, moves: _Ints, wait: ti.i32, viable: _Rows):
    n_s, n_w = free.shape[0], free.shape[1]
    ti.loop_config(serialize=True)
    for j in range(n_s):
        k = n_s - 1 - j
        for i in range(moves.shape[0]):
            c, d = moves[i, 0], moves[i, 1]
            if k + c < n_s:
                for w in range(n_w):
                    viable[k, w] |= _down(viable[k + c, w], _word(viable, k + c, w + 1),
                                          d) & ok[i, k, w]
        if wait:
            # Waiting backwards: every free cell at or before a viable one in its run.
            carry = ti.u64(0)
            for q in range(n_w):
                w = n_w - 1 - q
                g = _fill(viable[k, w] | carry, free[k, w], False)
                viable[k, w] = g
                carry = (g & ti.u64(1)) << ti.u64(63)


@ti.kernel
def _used_steps(domain: _Rows, ok: _StepRows, moves: _Ints, used: _StepRows,
                extent: ti.types.ndarray(dtype=ti.i32, ndim=3)):
    # used[i, k]: the steps i from row k that join two domain cells; extent[i, k]: the
    # first and last of its words that are not 0 (first > last: none).
    n_s, n_w = domain.shape[0], domain.shape[1]
    for i, k in ti.ndrange(moves.shape[0], n_s):
        c, d = moves[i, 0], moves[i, 1]
        lo, hi = n_w, -1
        for w in range(n_w):
            x = ti.u64(0)
            if k + c < n_s and domain[k, w] != 0:
                x = domain[k, w] & ok[i, k, w] & _down(domain[k + c, w],
                                                      _word(domain, k + c, w + 1), d)
            used[i, k, w] = x
            if x != 0:
                lo = ti.min(lo, w)
                hi = w
        extent[i, k, 0] = lo
        extent[i, k, 1] = hi


@ti.kernel
def _corridor(domain: _Rows, used: _StepRows, extent: ti.types.ndarray(dtype=ti.i32, ndim=3),
              spans: _Ints, first: ti.types.ndarray(dtype=ti.i32, ndim=1), out: _Rows):
    # Words in parallel (rows alone are too few for Taichi to share them out), each
    # gathering the cells of the used steps that touch it: word w of row r takes the run
    # (dx, dy, length) of a step from row r - dx, shifted up by dy to dy + length - 1 bits
    # (a word's top bits go into the word above).
    n_s, n_w = domain.shape[0], domain.shape[1]
    for r, w in ti.ndrange(n_s, n_w):
        bits = domain[r, w]
        for i in range(used.shape[0]):
            for e in range(first[i], first[i + 1]):
                k = r - spans[e, 0]
                if k >= 0 and extent[i, k, 0] <= w <= extent[i, k, 1] + 1:
                    dy, run = spans[e, 1], spans[e, 2]
                    below = ti.u64(0)
                    if w > 0:
                        below = used[i, k, w - 1]
                    x = used[i, k, w]
                    for q in range(run):
                        bits |= _up(x, below, dy + q)
        out[r, w] = bits


@functools.cache
def _spans(cells: tuple[tuple[int, int], ...]) -> tuple[tuple[int, int, int], ...]:
    """Cell offsets as runs ``(dx, dy, length)`` of consecutive dy at each dx."""
    runs: list[list[int]] = []
    for dx, dy in sorted(cells):
        if runs and runs[-1][0] == dx and runs[-1][1] + runs[-1][2] == dy:
            runs[-1][2] += 1
        else:
            runs.append([dx, dy, 1])
    return tuple(tuple(run) for run in runs)


@functools.cache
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
