"""Arrival times of a front on a Cartesian grid: the discrete Eikonal equation (Eq. 7).

Two solvers of the same discrete equations behind one function, :func:`solve`:

* ``"relax"`` -- parallel tiled fast sweeping (:mod:`tigrid.planning.eikonal.relax`), the
  paper's "each mesh point as a small calculating device" (Sect. 6);
* ``"fmm"`` -- serial fast marching (:mod:`tigrid.planning.eikonal.fmm`, Sect. 4.1), the
  verifier and the serial baseline.

Both share one validation / initialisation / finalisation path and one per-cell update
(:mod:`tigrid.planning.eikonal._common`), so they agree to rounding on every reachable cell.
:func:`solve_many` solves independent fronts together (relax: several in one field, so that
the parallel schedule has work for every thread on grids too small for it alone). Taichi
is imported and initialised on first use, not when this module is imported.
"""

from __future__ import annotations

import time

import numpy as np

SOLVERS = ("relax", "fmm")

# solver name -> its instance (fields of some capacity, kernels compiled for them);
# "pack" -> solve_many's speed and arrival-time buffers (flat numpy arrays).
_cache: dict = {}
# solve_many packs fronts into fields of at most this many cells (16 bytes each: T and h).
PACK_CELLS = 1 << 21
# A solver's first fields hold at least this many cells, so that planning does not outgrow
# them: a pack with its halo fits (unless its grids are narrower than 17 cells). A larger
# grid replaces them (and compiles the solver again).
MIN_CELLS = PACK_CELLS + PACK_CELLS // 8


def _solver_name(solver) -> str:
    name = getattr(solver, "value", solver)  # accepts tigrid.model.scenario.Solver too
    if name not in SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(map(repr, SOLVERS))}, got {solver!r}")
    return name


def _instance(name: str, shape: tuple[int, int]):
    """The solver ``name`` with fields that hold a grid of ``shape`` (grown if need be)."""
    from tigrid.planning.eikonal._common import padded_cells

    inst = _cache.get(name)
    if inst is None or not inst.holds(shape):
        from tigrid import runtime

        runtime.ensure_init()
        if name == "relax":
            from tigrid.planning.eikonal.relax import RelaxSolver as cls
        else:
            from tigrid.planning.eikonal.fmm import FMMSolver as cls
        # The old fields stay allocated (see GridSolver): doubling bounds them by the new.
        capacity = max(padded_cells(shape), MIN_CELLS,
                       2 * inst.capacity if inst is not None else 0)
        inst = _cache[name] = cls(capacity)
    return inst


class _Clock:
    """Seconds per phase into ``phases``, each phase's kernels finished (``ti.sync``)
    before the next phase starts; nothing, not even a sync, when ``phases`` is None."""

    def __init__(self, phases: dict | None):
        self.phases = phases
        self.last = time.perf_counter()

    def lap(self, name: str) -> None:
        """End the phase ``name`` (begun at the last lap, or when the clock was made)."""
        if self.phases is None:
            return
        import taichi as ti

        ti.sync()
        now = time.perf_counter()
        self.phases[name] = now - self.last
        self.last = now


def solve(speed, source, spacing=(1.0, 1.0), *, solver="relax", return_info=False, out=None):
    """Arrival time of the front started at ``source``.

    Parameters
    ----------
    speed : (n, m) array_like
        Front speed per cell, >= 0 and finite; 0 marks a forbidden cell.
    source : (i, j) or (n, m) bool array
        One source cell, or a mask of source cells (e.g. the whole goal line).
    spacing : (float, float)
        Cell size along axis 0 and axis 1 (a single number means both).
    solver : {"relax", "fmm"}
        Parallel relaxation or serial fast marching; same equations, same result.
    return_info : bool
        Also return ``info`` (below).
    out : (n, m) float64 ndarray, optional
        Where to write ``T`` (C-contiguous, writeable), as numpy's ``out=``: for callers
        that solve grids of one shape again and again. A fresh array otherwise; one of
        32 MiB or more (2048 x 2048 cells and up) comes straight from the operating system,
        whose first touch of every page costs up to a third of a relax solve here.

    Returns
    -------
    T : (n, m) float64 ndarray
        Arrival time (in the units of spacing / speed); 0 on the sources, ``inf`` on
        forbidden cells and wherever the front never arrives. ``out`` when given.
    info : dict
        With ``return_info``: ``solver``, ``iterations`` (sweeps for relax, the last one
        changed nothing; heap pops for fmm), ``seconds``, ``shape`` and ``phases``:
        ``validate_s`` (the arguments' checks and the seeds, numpy, before ``seconds``
        starts), then where ``seconds`` went, ``load_s`` (getting the solver, which on
        the first solve of a process or when the fields grow means Taichi's start and
        the fields' allocation, and the kernel that fills the fields), ``iterate_s`` (the
        sweeps or the march) and ``store_s`` (the copy into ``T``). With the info asked
        for, each phase's kernels are waited for (``ti.sync``) before the next starts.
    """
    from tigrid.planning.eikonal._common import check_out, prepare

    name = _solver_name(solver)
    start = time.perf_counter()
    problem = prepare(speed, source, spacing)
    if out is not None:
        check_out(out, problem.shape)
    prepared = time.perf_counter()
    phases = {"validate_s": prepared - start} if return_info else None
    T, iterations = _solve_prepared(name, problem, out, phases)
    if not return_info:
        return T
    info = {
        "solver": name,
        "iterations": int(iterations),
        "seconds": time.perf_counter() - prepared,
        "shape": problem.shape,
        "phases": phases,
    }
    return T, info


def solve_many(problems, *, solver="relax") -> list[np.ndarray]:
    """Arrival times of independent fronts: bit for bit what :func:`solve` gives each alone.

    Parameters
    ----------
    problems : sequence of (speed, source, spacing)
        The arguments of :func:`solve`, one triple per front (validated the same way).
    solver : {"relax", "fmm"}

    Returns
    -------
    list of (n, m) float64 ndarray
        One arrival-time field per problem, in order.

    Notes
    -----
    ``relax`` stacks the fronts that share a spacing along axis 0 into one field of at
    most :data:`PACK_CELLS` cells (:func:`pack_shapes`), a row of forbidden cells
    between two, and relaxes them in one run: each sweep is one launch over every
    front, so the parallel schedule has tiles for every thread where one planning grid is
    too small for it. Nothing crosses a forbidden cell (it is what the edge of a grid is),
    the relaxation's values do not depend on how a sweep is cut into tiles, and a front
    that has converged stays unchanged while the others' sweeps go on: every field is
    the one its own solve gives. ``fmm`` (serial) solves them one by one.
    """
    from tigrid.planning.eikonal._common import Problem, prepare

    name = _solver_name(solver)
    prepared = [prepare(speed, source, spacing) for speed, source, spacing in problems]
    if name != "relax":
        return [_solve_prepared(name, problem)[0] for problem in prepared]
    out: list[np.ndarray | None] = [None] * len(prepared)
    for members, shape in _packs(prepared):
        if len(members) == 1:
            out[members[0]] = _solve_prepared(name, prepared[members[0]])[0]
            continue
        speed, field = _pack_buffers(shape)
        speed.fill(0.0)
        offsets, row = [], 0
        for k in members:
            n, m = prepared[k].shape
            speed[row:row + n, :m] = prepared[k].speed
            offsets.append(row)
            row += n + 1  # and a forbidden row
        seeds = [np.concatenate([getattr(prepared[k], key) + (off if key == "seed_i" else 0)
                                 for k, off in zip(members, offsets, strict=True)])
                 for key in ("seed_i", "seed_j", "seed_t", "seed_src")]
        first = prepared[members[0]]
        T, _ = _solve_prepared(name, Problem(speed, first.hx, first.hy,
                                             seeds[0].astype(np.int32), seeds[1], seeds[2],
                                             seeds[3]), field)
        for k, off in zip(members, offsets, strict=True):
            n, m = prepared[k].shape
            out[k] = T[off:off + n, :m].copy()
    return out


def pack_shapes(shapes, spacings) -> list[tuple[list[int], tuple[int, int]]]:
    """How :func:`solve_many` packs fronts of these ``shapes`` and ``spacings``: per field,
    the indices of its fronts and the field's shape (a field of one front is that front's
    own shape)."""
    out = []
    for spacing in dict.fromkeys(spacings):
        rows = cols = 0  # of the pack so far, with a forbidden row after each front
        members: list[int] = []
        for k in (k for k, other in enumerate(spacings) if other == spacing):
            n, m = shapes[k]
            if members and (rows + n) * max(cols, m) > PACK_CELLS:
                out.append((members, (rows - 1, cols)))
                rows = cols = 0
                members = []
            members.append(k)
            rows, cols = rows + n + 1, max(cols, m)
        out.append((members, (rows - 1, cols)))
    return out


def _pack_buffers(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Speed and arrival-time arrays of ``shape`` for a pack: views of two flat buffers
    kept from pack to pack (grown when too small), because fresh arrays of this size cost
    more in page faults than the solve's own loads and stores."""
    cells = shape[0] * shape[1]
    buffers = _cache.get("pack")
    if buffers is None or buffers[0].size < cells:
        size = max(cells, PACK_CELLS)
        buffers = _cache["pack"] = (np.zeros(size), np.empty(size))
    return tuple(b[:cells].reshape(shape) for b in buffers)


def _packs(prepared):
    return pack_shapes([p.shape for p in prepared], [(p.hx, p.hy) for p in prepared])


def _solve_prepared(name: str, problem, out: np.ndarray | None = None,
                    phases: dict | None = None):
    """:func:`solve` of a validated problem: (T into ``out`` or a fresh array,
    iterations); ``phases`` as in :func:`solve`'s info (``load_s`` includes getting the
    solver: Taichi's start and the fields' allocation, when they happen)."""
    clock = _Clock(phases)
    inst = _instance(name, problem.shape)
    inst.load(problem)
    clock.lap("load_s")
    iterations = inst.iterate()
    clock.lap("iterate_s")
    T = inst.result(np.empty(problem.shape) if out is None else out)
    clock.lap("store_s")
    inst.compiled.add(inst.variant(problem.shape))  # every kernel it ran is compiled now
    return T, iterations


def warm_up_many(shapes, spacings, solver="relax") -> float:
    """:func:`warm_up` for every field :func:`solve_many` would solve these fronts on;
    the seconds it took."""
    from tigrid.planning.eikonal._common import padded_cells

    name = _solver_name(solver)
    if name == "relax":
        shapes = [shape for _, shape in pack_shapes(shapes, spacings)]
    # The largest first: fields grown for it would not hold what the others compiled.
    return sum((warm_up(shape, name) for shape in sorted(shapes, key=padded_cells, reverse=True)),
               0.0)


def warm_up(shape: tuple[int, int], solver="relax") -> float:
    """Compile what ``solver`` runs on a grid of ``shape`` (and grow its fields to hold
    one) unless done already.

    The kernels do not depend on the grid's shape: a process compiles them once, in up
    to four variants by size (loops on one thread or all, times the sweep of one worker
    or of the ready queue). Returns the seconds it took (0.0 when the solver was ready):
    callers that time their solves keep Taichi's JIT compilation apart with it.
    """
    name = _solver_name(solver)
    shape = (int(shape[0]), int(shape[1]))
    inst = _cache.get(name)
    if inst is not None and inst.holds(shape) and inst.variant(shape) in inst.compiled:
        return 0.0
    start = time.perf_counter()
    solve(np.ones(shape), (0, 0), solver=name)
    return time.perf_counter() - start


def clear_cache() -> None:
    """Drop the solvers and the pack buffers: a later solve allocates fields and compiles
    again (the dropped fields stay allocated, see
    :class:`tigrid.planning.eikonal._common.GridSolver`)."""
    _cache.clear()


__all__ = ["solve", "solve_many", "pack_shapes", "warm_up", "warm_up_many", "SOLVERS",
           "PACK_CELLS", "clear_cache"]
