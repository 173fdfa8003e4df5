"""``tigrid bench eikonal``: the Eikonal solvers against each other and scikit-fmm.

The cases, the worker processes and the grids are the study harness's
(:mod:`tigrid.study.harness`): relax at each ``--threads`` count, fmm and scikit-fmm's
``travel_time(order=1)`` once per size at one thread. Per case this prints the median and
minimum of ``--repeats`` timed solves (on a shared machine the spread is wide), the first
call apart (JIT compilation or a cache load, field allocation), and the ratios: skfmm's
median over this solver's (``x_vs_skfmm``) and relax on 1 thread over relax on this many
(``x_vs_1_thread``). Relax's time per cell per sweep (``ns_per_cell_sweep``) is compared
with the memory-bandwidth floor measured in the same run (``x_floor``; see
:func:`tigrid.study.harness.memory_floor`). The solver's own loop (relax's sweeps, fmm's
march: ``iterate_ms``, the median of the solves' ``iterate_s`` phase) is set apart from
the passes around it (validation, load, store), and so is its gain over relax on 1 thread
(``x_iterate_vs_1_thread``): where a second thread's gain is lost.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from tigrid.files import write_atomic
from tigrid.study.harness import GRIDS, SOLVERS, memory_floor, plan_cases, run_cases

DEFAULT_SIZES = (512, 1024, 2048)
DEFAULT_THREADS = (1, 2)
COLUMNS = ("grid", "N", "cells", "solver", "threads", "median_ms", "min_ms", "ns_per_cell",
           "iterations", "ns_per_cell_sweep", "x_floor", "first_call_ms", "x_vs_skfmm",
           "x_vs_1_thread", "iterate_ms", "x_iterate_vs_1_thread", "repeats", "backend",
           "pinned")


def bench_eikonal(sizes=DEFAULT_SIZES, grids=GRIDS, threads=DEFAULT_THREADS, repeats: int = 7,
                  solvers=SOLVERS, progress=None, floor: pd.DataFrame | None = None
                  ) -> pd.DataFrame:
    """Run the benchmark; one row per (grid, N, solver, threads), columns :data:`COLUMNS`.

    ``progress(done, total, label)`` as in :func:`tigrid.study.harness.run_cases`;
    ``floor``: the memory floor (:func:`tigrid.study.harness.memory_floor`), measured
    here at the same thread counts when not given.
    """
    runs = run_cases(plan_cases(grids, sizes, solvers, threads, repeats), progress)
    if floor is None and "relax" in solvers:
        floor = memory_floor(threads)
    return table(runs, floor)


def table(runs: pd.DataFrame, floor: pd.DataFrame | None = None) -> pd.DataFrame:
    """The benchmark's rows from the harness's timed solves.

    ``floor`` (:func:`tigrid.study.harness.memory_floor`): relax's ns per cell per sweep is
    divided by the floor at its thread count (``x_floor``; 1 would be at the bandwidth).
    ``iterate_ms``: the median of the solves' ``iterate_s`` phase (the solver's own
    loop; none for scikit-fmm), and ``x_iterate_vs_1_thread`` relax's on one thread
    over it.
    """
    keys = ["grid", "size", "solver", "threads"]
    # Empty (NaN, or None in an all-skfmm table) where no phase was measured.
    runs = runs.assign(iterate_s=pd.to_numeric(runs["iterate_s"], errors="coerce"))
    g = runs.groupby(keys, sort=False)
    out = g.agg(cells=("cells", "first"), median_s=("seconds", "median"),
                min_s=("seconds", "min"), iterate_s=("iterate_s", "median"),
                iterations=("iterations", "first"), first_call_s=("warmup_s", "first"),
                repeats=("seconds", "count"), backend=("backend", "first"),
                pinned=("pinned", "first")).reset_index()

    def over(column: str, reference) -> pd.arrays.FloatingArray:
        """The ``column`` of each row's ``reference`` case over the row's own (NA where
        there is no such case or no value)."""
        by_case = out.set_index(keys)[column]
        refs = [by_case.get(reference(r)) for r in out.itertuples()]
        return pd.array([b / m if pd.notna(b) and pd.notna(m) else None
                         for b, m in zip(refs, out[column], strict=True)], "Float64")

    def skfmm(r):
        return r.grid, r.size, "skfmm", 1

    def one_thread(r):
        return (r.grid, r.size, "relax", 1) if r.solver == "relax" else None

    out["x_vs_skfmm"] = over("median_s", skfmm)
    out["x_vs_1_thread"] = over("median_s", one_thread)
    out["x_iterate_vs_1_thread"] = over("iterate_s", one_thread)
    out["iterate_ms"] = pd.array(out["iterate_s"] * 1e3, "Float64")
    out["median_ms"] = out["median_s"] * 1e3
    out["min_ms"] = out["min_s"] * 1e3
    out["ns_per_cell"] = out["median_s"] / out["cells"] * 1e9
    relax = out["solver"] == "relax"
    sweeps = out["iterations"].astype("Float64")
    out["ns_per_cell_sweep"] = (out["ns_per_cell"] / sweeps).where(relax)
    by_threads = {} if floor is None else dict(zip(floor["threads"],
                                                  floor["floor_ns_per_cell_sweep"], strict=True))
    ns_floor = pd.array([by_threads.get(k) for k in out["threads"]], "Float64")
    out["x_floor"] = (out["ns_per_cell_sweep"] / ns_floor).where(relax)
    out["first_call_ms"] = out["first_call_s"] * 1e3
    return out.rename(columns={"size": "N"})[list(COLUMNS)]


def pinned_line(rows: pd.DataFrame) -> str:
    """Which cases ran with Taichi's worker threads pinned one per core, in one line."""
    pinned = rows[rows["pinned"].fillna("").astype(str) != ""]
    if pinned.empty:
        return "Taichi's worker threads: not pinned (see TIGRID_PIN_THREADS)"
    cases = sorted({(int(k), str(cores)) for k, cores in zip(pinned["threads"],
                                                             pinned["pinned"], strict=True)})
    where = "; ".join(f"{k}-thread cases on cores {cores}" for k, cores in cases)
    return f"Taichi's worker threads: pinned one per core: {where} (TIGRID_PIN_THREADS=0: not)"


def format_table(rows: pd.DataFrame) -> str:
    """Fixed-width text table of the benchmark rows."""
    head = {"grid": "grid", "N": "N", "solver": "solver", "threads": "threads",
            "median_ms": "median ms", "min_ms": "min ms", "ns_per_cell": "ns/cell",
            "iterations": "iterations", "ns_per_cell_sweep": "ns/cell/sweep",
            "x_floor": "x floor", "first_call_ms": "first call ms",
            "x_vs_skfmm": "x skfmm", "x_vs_1_thread": "x 1 thread",
            "iterate_ms": "iterate ms", "x_iterate_vs_1_thread": "iterate x 1 thread"}

    def cell(key, value):
        if pd.isna(value):
            return "-"
        if isinstance(value, float):
            return f"{value:.2f}" if key.startswith("x_") else f"{value:.1f}"
        return str(value)

    lines = [tuple(head.values())] + [tuple(cell(k, row[k]) for k in head)
                                      for _, row in rows.iterrows()]
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    return "\n".join("  ".join(v.rjust(w) for v, w in zip(line, widths, strict=True))
                     for line in lines)


def write_csv(rows: pd.DataFrame, path: str | os.PathLike) -> None:
    """Write the rows to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, rows.to_csv(index=False))
