"""What both Eikonal solvers share: validation, initialisation, the per-cell update,
the grid fields and the way results leave.

Grid storage: every solver keeps ``T`` (arrival time) and ``h`` (slowness 1/speed,
``inf`` on forbidden cells) on the grid padded by one halo cell per side, so cell
``(i, j)`` lives at padded ``(i + 1, j + 1)`` and the halo (``T = h = inf``) removes every
bounds test from the update; the padded grid is stored row by row in flat fields that
hold grids of any shape (:class:`GridSolver`). ``inf`` in ``T`` means "not reached (yet)".
"""

import math
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
import taichi as ti

from tigrid import runtime  # noqa: F401  (silences Taichi's import banner first)

INF = math.inf
_INF_BITS = int(np.array(math.inf).view(np.uint64))

# The source's 8 neighbours (Sect. 4.1): their first value is distance / speed.
_NEIGHBOURS_8 = tuple((di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0))


@dataclass(frozen=True)
class Problem:
    """A validated Eikonal problem: what a solver needs, numpy side."""

    speed: np.ndarray  # float64, C-contiguous, shape (n, m)
    hx: float  # spacing along axis 0
    hy: float  # spacing along axis 1
    seed_i: np.ndarray  # int32 rows of the initialised cells (sources first)
    seed_j: np.ndarray  # int32 columns
    seed_t: np.ndarray  # float64 initial arrival time (0 on sources)
    seed_src: np.ndarray  # int32: 1 source (Alive), 0 its neighbour (NarrowBand)

    @property
    def shape(self) -> tuple[int, int]:
        return self.speed.shape


def _check_speed(speed) -> np.ndarray:
    arr = np.asarray(speed)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"speed must be a real numeric array, got dtype {arr.dtype}")
    if arr.ndim != 2:
        raise ValueError(f"speed must be a 2-D array, got shape {arr.shape}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"speed must have at least one cell per axis, got shape {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    # One pass: read as unsigned integers, every +0 and positive finite double lies below
    # the bit pattern of +inf, every negative, inf or nan (and -0.0) at or above it. An
    # integer max is also faster than a float min (nan rules): 2048^2 3.4 ms, not 5.2 for
    # min and max.
    if arr.reshape(-1).view(np.uint64).max(initial=0) < _INF_BITS:
        return arr
    lo, hi = arr.min(), arr.max()  # nan propagates into both
    if not (lo >= 0 and hi < math.inf):  # else only -0.0, which is a valid 0
        bad = ~np.isfinite(arr)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ValueError(f"speed must be finite, got {arr[i, j]} at {(int(i), int(j))}")
        i, j = np.argwhere(arr < 0)[0]
        raise ValueError(
            f"speed must be >= 0 (0 = forbidden), got {arr[i, j]} at {(int(i), int(j))}")
    return arr


def _check_spacing(spacing) -> tuple[float, float]:
    if isinstance(spacing, Real) and not isinstance(spacing, bool):
        spacing = (spacing, spacing)
    try:
        values = tuple(spacing)
    except TypeError:
        raise ValueError(
            f"spacing must be two positive numbers (per axis), got {spacing!r}") from None
    if len(values) != 2 or not all(isinstance(v, Real) and not isinstance(v, bool) for v in values):
        raise ValueError(f"spacing must be two positive numbers (per axis), got {spacing!r}")
    hx, hy = float(values[0]), float(values[1])
    if not (math.isfinite(hx) and math.isfinite(hy) and hx > 0 and hy > 0):
        raise ValueError(f"spacing must be finite and > 0 on both axes, got {(hx, hy)}")
    return hx, hy


def _check_source(source, speed: np.ndarray) -> np.ndarray:
    """Source cells as an (k, 2) int array."""
    shape = speed.shape
    if isinstance(source, np.ndarray) and source.dtype == bool:
        if source.shape != shape:
            raise ValueError(
                f"source mask must have the shape of speed {shape}, got {source.shape}")
        cells = np.argwhere(source)
        if len(cells) == 0:
            raise ValueError("source mask selects no cell")
        blocked = speed[source] == 0
        if blocked.any():
            i, j = cells[np.argmax(blocked)]
            raise ValueError(
                f"source mask includes a forbidden cell (speed 0) at {(int(i), int(j))}")
        return cells
    try:
        i, j = source
    except (TypeError, ValueError):
        raise ValueError(
            f"source must be a cell (i, j) or a boolean mask of speed's shape, got {source!r}"
        ) from None
    if not all(isinstance(v, Integral) and not isinstance(v, bool) for v in (i, j)):
        raise ValueError(f"source must be a cell (i, j) of integers, got {source!r}")
    i, j = int(i), int(j)
    if not (0 <= i < shape[0] and 0 <= j < shape[1]):
        raise ValueError(f"source {(i, j)} is outside the grid of shape {shape}")
    if speed[i, j] == 0:
        raise ValueError(f"source {(i, j)} is on a forbidden cell (speed 0)")
    return np.array([[i, j]], dtype=np.int64)


def _seeds(cells: np.ndarray, speed: np.ndarray, hx: float, hy: float):
    """Sources at 0 and their 8 neighbours at distance / (the neighbour's) speed."""
    n, m = speed.shape
    src_flat = cells[:, 0] * m + cells[:, 1]
    ci, cj, ct = [], [], []
    for di, dj in _NEIGHBOURS_8:
        ni, nj = cells[:, 0] + di, cells[:, 1] + dj
        ok = (ni >= 0) & (ni < n) & (nj >= 0) & (nj < m)
        ni, nj = ni[ok], nj[ok]
        f = speed[ni, nj]
        free = f > 0
        ci.append(ni[free])
        cj.append(nj[free])
        ct.append(math.hypot(di * hx, dj * hy) / f[free])
    ni, nj, nt = np.concatenate(ci), np.concatenate(cj), np.concatenate(ct)
    flat = ni * m + nj
    keep = ~np.isin(flat, src_flat)
    flat, nt = flat[keep], nt[keep]
    order = np.lexsort((nt, flat))  # by cell, smallest time first
    flat, nt = flat[order], nt[order]
    first = np.ones(len(flat), dtype=bool)
    first[1:] = flat[1:] != flat[:-1]
    flat, nt = flat[first], nt[first]
    k = len(src_flat)
    seed_i = np.concatenate([cells[:, 0], flat // m]).astype(np.int32)
    seed_j = np.concatenate([cells[:, 1], flat % m]).astype(np.int32)
    seed_t = np.concatenate([np.zeros(k), nt]).astype(np.float64)
    seed_src = np.concatenate([np.ones(k, np.int32), np.zeros(len(flat), np.int32)])
    return seed_i, seed_j, seed_t, seed_src


def check_out(out, shape: tuple[int, int]) -> None:
    """``out`` of :func:`tigrid.planning.eikonal.solve` for a grid of ``shape``: a float64
    numpy array of that shape, C-contiguous and writeable (ValueError naming it)."""
    if not isinstance(out, np.ndarray):
        raise ValueError(f"out must be a numpy array, got {type(out).__name__}")
    if out.shape != shape or out.dtype != np.float64:
        raise ValueError(f"out must be a float64 array of shape {shape}, got {out.dtype} "
                         f"{out.shape}")
    if not (out.flags.c_contiguous and out.flags.writeable):
        raise ValueError("out must be C-contiguous and writeable")


def prepare(speed, source, spacing) -> Problem:
    """Validate the arguments (ValueError naming the argument) and build the seeds."""
    arr = _check_speed(speed)
    hx, hy = _check_spacing(spacing)
    cells = _check_source(source, arr)
    return Problem(arr, hx, hy, *_seeds(cells, arr, hx, hy))


def root_constants(hx: float, hy: float) -> tuple[float, float, float]:
    """(s, c1, c2) = (hx^2 + hy^2, hx^2 / s, hx hy / s), computed here and handed to the
    load kernel, which stores them for the others: computed inside a kernel, fast-math
    reassociates ``d * c1`` into ``d * hx^2 / s`` and the update divides at every cell
    (measured: sweeps 1.15x slower at 2048^2)."""
    s = hx * hx + hy * hy
    return s, hx * hx / s, hx * hy / s


@ti.func
def smaller(x, y):
    """min(x, y) for values that are never nan (arrival times): one instruction, where
    ``ti.min`` also handles nan operands (three)."""
    return ti.select(x < y, x, y)


@ti.func
def godunov_update(a: ti.f64, b: ti.f64, h: ti.f64, hx: ti.f64, hy: ti.f64,
                   s: ti.f64, c1: ti.f64, c2: ti.f64) -> ti.f64:
    """Eq. 7 at one cell: the largest T with (T-a)^2/hx^2 + (T-b)^2/hy^2 = h^2.

    ``a`` / ``b``: the smaller neighbour value along axis 0 / 1, ``h`` the cell's
    slowness (1/speed), ``s, c1, c2`` from :func:`root_constants`. Falls back to the
    one-sided update when the other axis is not upwind (its neighbour is >= the 1-D
    value, or inf). ``inf`` if both are inf or the cell is forbidden (h = inf).
    """
    ha = hx * h
    hb = hy * h
    d = b - a
    # Branch-free (the three cases mispredict often on a moving front). With a or b inf
    # the 2-D candidate is nan or inf and is never selected; with both inf t is nan,
    # which compares False everywhere and so never replaces a value.
    q = s * h * h - d * d
    t2 = a + d * c1 + c2 * ti.sqrt(ti.select(q > 0.0, q, 0.0))  # q nan (a = b = inf): 0
    return ti.select(d >= ha, a + ha, ti.select(-d >= hb, b + hb, t2))


def padded_cells(shape: tuple[int, int]) -> int:
    """Cells of a grid of ``shape`` with its halo: what a solver's fields must hold."""
    return (shape[0] + 2) * (shape[1] + 2)


@ti.data_oriented
class GridSolver:
    """Fields of ``capacity`` cells that hold one padded grid at a time, of any shape up to
    that many cells; subclasses add the solver's own state.

    The kernels do not depend on the grid's shape: cell ``(i, j)`` of the padded grid of
    the problem loaded last lives at ``i * W + j`` of the flat fields, ``W = m + 2``, and
    the shape (``dims``) and the spacing's constants (``consts``, see
    :func:`root_constants`) are read from fields that the load writes. So Taichi compiles
    them once per process (and per capacity, which grows rarely), not once per grid shape
    as it would for fields sized to a grid (about half a second each with the offline
    cache warm, a second without). Taichi 1.7 frees fields only by destroying their
    tree, which also drops every kernel the process has compiled: an instance's fields
    stay allocated after it is dropped.
    """

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.T = ti.field(ti.f64, shape=capacity)
        self.h = ti.field(ti.f64, shape=capacity)
        self.dims = ti.field(ti.i32, shape=2)  # n, m of the problem loaded
        self.consts = ti.field(ti.f64, shape=5)  # hx, hy, s, c1, c2 of its spacing
        self.shape: tuple[int, int] | None = None  # of the problem loaded
        # The variants (see variant) solved through: warm_up's test for "nothing to do".
        self.compiled: set = set()

    @staticmethod
    def serial(shape: tuple[int, int]) -> bool:
        """Whether the loads and stores of a grid of ``shape`` run on one thread: Taichi
        1.7 gives each CPU thread a chunk of >= 512 iterations, so a shorter loop runs on
        one thread anyway, and serialised it skips the thread-pool wake-up."""
        return shape[0] + 2 < 1024

    def variant(self, shape: tuple[int, int]):
        """The compiled code a solve of ``shape`` runs (its kernels' template values)."""
        return self.serial(shape)

    # Row-parallel loops with a contiguous inner loop: about twice as fast as a struct-for.
    # One launch for everything (a launch with array arguments costs ~0.1 ms here).
    @ti.kernel
    def _load(
        self,
        speed: ti.types.ndarray(dtype=ti.f64, ndim=2),
        si: ti.types.ndarray(dtype=ti.i32, ndim=1),
        sj: ti.types.ndarray(dtype=ti.i32, ndim=1),
        st: ti.types.ndarray(dtype=ti.f64, ndim=1),
        hx: ti.f64,
        hy: ti.f64,
        s: ti.f64,
        c1: ti.f64,
        c2: ti.f64,
        serial: ti.template(),
    ):
        n, m = speed.shape[0], speed.shape[1]
        self.dims[0], self.dims[1] = n, m
        self.consts[0], self.consts[1], self.consts[2] = hx, hy, s
        self.consts[3], self.consts[4] = c1, c2
        W = m + 2
        ti.loop_config(serialize=serial)
        for i in range(n + 2):
            for j in range(W):
                hv = INF
                if 1 <= i <= n and 1 <= j <= m:
                    f = speed[i - 1, j - 1]
                    if f > 0:
                        hv = 1.0 / f
                self.h[i * W + j] = hv
                self.T[i * W + j] = INF
        self._reset_state(serial)
        ti.loop_config(serialize=True)  # a few cells (a goal line at most, as a rule)
        for k in range(si.shape[0]):  # after the loops above (tasks run in order)
            self.T[(si[k] + 1) * W + sj[k] + 1] = st[k]
            self._seeded(si[k], sj[k])

    @ti.func
    def _reset_state(self, serial: ti.template()):
        """Hook: a solver's own per-solve state (a top-level loop, or nothing)."""
        pass

    @ti.func
    def _seeded(self, i, j):
        """Hook: cell (i, j) (unpadded) was just seeded."""
        pass

    @ti.kernel
    def _store(self, out: ti.types.ndarray(dtype=ti.f64, ndim=2), serial: ti.template()):
        W = out.shape[1] + 2
        ti.loop_config(serialize=serial)
        for i in range(out.shape[0]):
            for j in range(out.shape[1]):
                out[i, j] = self.T[(i + 1) * W + j + 1]

    def load(self, problem: Problem) -> None:
        """Shared initialisation: the shape and spacing, slowness, T = inf, then the seeds
        (``problem`` must fit: :func:`padded_cells` at most ``capacity``)."""
        cells = padded_cells(problem.shape)
        if not self.holds(problem.shape):
            raise ValueError(f"a grid of shape {problem.shape} needs {cells} cells, these "
                             f"fields hold {self.capacity}")
        self._load(problem.speed, problem.seed_i, problem.seed_j, problem.seed_t, problem.hx,
                   problem.hy, *root_constants(problem.hx, problem.hy),
                   self.serial(problem.shape))
        self.shape = problem.shape

    def holds(self, shape: tuple[int, int]) -> bool:
        """Whether these fields hold a grid of ``shape`` (its :func:`padded_cells`)."""
        return padded_cells(shape) <= self.capacity

    def loaded(self) -> tuple[int, int]:
        """The shape of the problem loaded last (RuntimeError when none is)."""
        if self.shape is None:
            raise RuntimeError("no problem has been loaded")
        return self.shape

    def iterate(self, **options) -> int:
        """Solve the problem loaded (the solver's own loop); returns its iterations. Once
        per :meth:`load`: the loop starts from the state the load sets up."""
        raise NotImplementedError

    def solve(self, problem: Problem, **options) -> int:
        """:meth:`load` ``problem``, then :meth:`iterate` (with ``options``)."""
        self.load(problem)
        return self.iterate(**options)

    def result(self, out: np.ndarray | None = None) -> np.ndarray:
        """Shared finalisation: arrival times of the problem loaded last, inf where the
        front never arrived (into ``out``, float64 C-contiguous of its shape, when given)."""
        shape = self.loaded()
        if out is None:
            out = np.empty(shape, dtype=np.float64)
        check_out(out, shape)
        self._store(out, self.serial(shape))
        return out
