"""Arrival times of a front on a Cartesian grid: the discrete Eikonal equation (Eq. 7).

Two solvers of the same discrete equations behind one function, :func:`solve`:

* ``"relax"`` -- parallel tiled fast sweeping (:mod:`tigrid.planning.eikonal.relax`), the
  paper's "each mesh point as a small calculating device" (Sect. 6);
* ``"fmm"`` -- serial fast marching (:mod:`tigrid.planning.eikonal.fmm`, Sect. 4.1), the
  verifier and the serial baseline.

Both share one validation / initialisation / finalisation path and one per-cell update
(:mod:`tigrid.planning.eikonal._common`), so they agree to rounding on every reachable cell.
Taichi is imported and initialised on first use, not when this module is imported.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

SOLVERS = ("relax", "fmm")

_cache: dict = {}  # (solver, shape) -> solver instance: fields are allocated once per shape


def _solver_name(solver) -> str:
    name = getattr(solver, "value", solver)  # accepts tigrid.model.scenario.Solver too
    if name not in SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(map(repr, SOLVERS))}, got {solver!r}")
    return name


def _instance(name: str, shape: tuple[int, int]):
    key = (name, shape)
    inst = _cache.get(key)
    if inst is None:
        from tigrid import runtime

        runtime.ensure_init()
        if name == "relax":
            from tigrid.planning.eikonal.relax import RelaxSolver as cls
        else:
            from tigrid.planning.eikonal.fmm import FMMSolver as cls
        inst = _cache[key] = cls(shape)
    return inst


def padded_shape(shape: tuple[int, int]) -> tuple[int, int]:
    """The shape a grid is solved on: each side rounded up to the next size of the ladder
    64, 96, 128, 192, 256, 384, ... (powers of two and 1.5 times powers of two)."""

    def up(n: int) -> int:
        size = 64
        while size < n:
            size = size * 3 // 2 if size & (size - 1) == 0 else size * 4 // 3
        return size

    return up(shape[0]), up(shape[1])


def solve(speed, source, spacing=(1.0, 1.0), *, solver="relax", return_info=False,
          exact_shape=False):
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
        Also return ``{"solver", "iterations", "seconds", "shape", "solved_shape"}``
        (``solved_shape``: after padding, see ``exact_shape``); iterations are
        sweeps for relax (the last one changed nothing), heap pops for fmm.
    exact_shape : bool
        Solve on fields of exactly this shape. By default the grid is padded with
        forbidden cells up to :func:`padded_shape`: Taichi compiles a solver's kernels
        for every new field shape (about a second), and the planner's grids come in
        many shapes. Padding changes no value (a forbidden cell is what the edge of the
        grid already is). Benchmarks time the exact shape.

    Returns
    -------
    T : (n, m) float64 ndarray
        Arrival time (in the units of spacing / speed); 0 on the sources, ``inf`` on
        forbidden cells and wherever the front never arrives.
    """
    from tigrid.planning.eikonal._common import prepare

    name = _solver_name(solver)
    problem = prepare(speed, source, spacing)
    start = time.perf_counter()
    shape = problem.shape
    if not exact_shape and padded_shape(shape) != shape:
        padded = np.zeros(padded_shape(shape))
        padded[:shape[0], :shape[1]] = problem.speed
        problem = dataclasses.replace(problem, speed=padded)
    inst = _instance(name, problem.shape)
    iterations = inst.solve(problem)
    T = inst.result()
    if T.shape != shape:
        T = T[:shape[0], :shape[1]].copy()
    if not return_info:
        return T
    info = {
        "solver": name,
        "iterations": int(iterations),
        "seconds": time.perf_counter() - start,
        "shape": shape,
        "solved_shape": problem.shape,
    }
    return T, info


def warm_up(shape: tuple[int, int], solver="relax", *, exact_shape: bool = False) -> float:
    """Allocate and compile ``solver`` for grids of ``shape`` unless done already.

    Returns the seconds it took (0.0 when the solver was ready): callers that time their
    solves keep Taichi's JIT compilation apart with it.
    """
    name = _solver_name(solver)
    shape = (int(shape[0]), int(shape[1]))
    if (name, shape if exact_shape else padded_shape(shape)) in _cache:
        return 0.0
    start = time.perf_counter()
    solve(np.ones(shape), (0, 0), solver=name, exact_shape=exact_shape)
    return time.perf_counter() - start


def clear_cache() -> None:
    """Drop the cached per-shape solvers (their fields are freed with them)."""
    _cache.clear()


__all__ = ["solve", "padded_shape", "warm_up", "SOLVERS", "clear_cache"]
