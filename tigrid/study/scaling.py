"""``tigrid scale``: how the parallel relaxation compares with serial fast marching as the
grid grows.

The cases, the worker processes and the grids are the study harness's
(:mod:`tigrid.study.harness`): relax at each thread count, the serial solvers once per size
at one thread; each timed solve is one row of ``runs.csv``. This module writes
``runs.csv``, ``summary.csv`` (medians, spread, speed-ups, parallel efficiency),
``fit.csv`` (the fitted exponent of time against cells), ``floor.csv`` (the memory floor),
``fleet.csv`` (the fleet planning benchmark) and ``index.html`` (log-log plots with the
floor drawn, the fleet table and the machine it ran on).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from tigrid.files import write_atomic
from tigrid.study.harness import (
    RUN_COLUMNS,
    SOLVERS,
    Progress,
    machine_info,
    memory_floor,
    plan_cases,
    run_cases,
)

__all__ = ["DEFAULT_SIZES", "DEFAULT_THREADS", "RUN_COLUMNS", "SOLVERS", "fit_exponents",
           "render_page", "run_study", "summarize"]

DEFAULT_SIZES = (256, 512, 1024)
DEFAULT_THREADS = (1, 2)
DEFAULT_FLEET = (8, 16, 32)
DEFAULT_FLEET_PROCESSES = (1, 2)
# The fleet table's columns on the page (fleet.csv has them all).
FLEET_PAGE_COLUMNS = ("density", "processes", "robots", "obstacles", "pairs", "near_pairs",
                      "planned", "plan_s", "verify_plan_s", "total_s", "ms_per_robot",
                      "ms_per_pair", "cpu_per_wall", "exponent", "speedup_vs_1process")


def run_study(sizes=DEFAULT_SIZES, threads=DEFAULT_THREADS, solvers=SOLVERS,
              grid: str = "paper2", repeats: int = 3,
              out_dir: str | os.PathLike = "reports/scaling", *,
              progress: bool = True, fleet: Sequence[int] = DEFAULT_FLEET,
              fleet_processes: Sequence[int] = DEFAULT_FLEET_PROCESSES) -> dict[str, Path]:
    """Time every case and write the CSVs and the HTML page.

    The memory floor (:func:`tigrid.study.harness.memory_floor`) is measured at the same
    thread counts and drawn on the time plot; ``fleet``: robot counts of the lane-crossing
    fleet benchmark (:mod:`tigrid.study.bench_plan`, sparse and dense) whose table the page
    shows (empty: none), planned in one process and in each of ``fleet_processes`` worker
    processes (:func:`_fleet_table`). Returns the paths written, keyed ``runs``,
    ``summary``, ``fit``, ``floor``, ``fleet`` (when run) and ``html``.
    """
    sizes, threads, solvers = [int(n) for n in sizes], [int(k) for k in threads], list(solvers)
    cases = plan_cases([grid], sizes, solvers, threads, int(repeats))
    fleet_processes = list(dict.fromkeys(int(k) for k in fleet_processes))
    if fleet and (not fleet_processes or min(fleet_processes) < 1):
        raise ValueError(f"fleet processes must be integers >= 1, got {fleet_processes}")
    machine = machine_info()
    bar = Progress(enabled=progress)
    started = time.perf_counter()
    runs = run_cases(cases, bar)
    bar.close()
    floor = memory_floor(threads)
    summary = summarize(runs)
    fit = fit_exponents(runs)
    fleet_table = _fleet_table(fleet, fleet_processes) if fleet else None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"runs": out / "runs.csv", "summary": out / "summary.csv", "fit": out / "fit.csv",
             "floor": out / "floor.csv", "html": out / "index.html"}
    write_atomic(paths["floor"], floor.to_csv(index=False))
    if fleet_table is not None:
        paths["fleet"] = out / "fleet.csv"
        write_atomic(paths["fleet"], fleet_table.to_csv(index=False))
    study = {"sizes": sizes, "threads": threads, "solvers": solvers, "grid": grid,
             "repeats": repeats, "seconds": round(time.perf_counter() - started, 1)}
    write_atomic(paths["runs"], runs.to_csv(index=False))
    write_atomic(paths["summary"], summary.to_csv(index=False))
    write_atomic(paths["fit"], fit.to_csv(index=False))
    taichi = runs.loc[runs["solver"] != "skfmm", "backend"].astype(str)
    machine["Taichi backend"] = ", ".join(sorted(set(taichi))) or "-"
    pinned = runs.loc[runs["pinned"].fillna("").astype(str) != "", "threads"]
    machine["Taichi's worker threads pinned, one per core"] = (
        ", ".join(f"{k} threads" for k in sorted(set(pinned))) or "no")
    write_atomic(paths["html"], render_page(runs, summary, fit, machine, study, floor,
                                            fleet_table))
    return paths


def _fleet_table(robots: Sequence[int], processes: Sequence[int] = (1,)) -> pd.DataFrame:
    """The fleet benchmark, sparse then dense, each planned with every count of worker
    ``processes`` in turn (1: in this process), with the fitted ``exponent`` of each
    density and count and ``speedup_vs_1process``: the same fleet's ``total_s`` in one
    process over this row's (empty when 1 is not among ``processes``)."""
    from tigrid.study import bench_plan

    tables = []
    for density in ("sparse", "dense"):
        for k in processes:
            table = bench_plan.bench_plan(robots, density, processes=k)
            table["exponent"] = bench_plan.exponent(table)
            tables.append(table)
    fleet = pd.concat(tables, ignore_index=True)
    one = fleet[fleet["processes"] == 1].set_index(["density", "robots"])["total_s"]
    alone = pd.Series([one.get((d, n), np.nan) for d, n in zip(fleet["density"],
                                                                 fleet["robots"], strict=True)])
    fleet["speedup_vs_1process"] = alone / fleet["total_s"]
    return fleet


def floor_times(runs: pd.DataFrame, floor: pd.DataFrame) -> pd.DataFrame:
    """Per relax (size, threads): the time its sweeps would take at the memory floor.

    ``floor_s = cells x sweeps x floor_ns_per_cell_sweep``: the solve if every sweep only
    streamed each cell's bytes once (sweeps: the median over the repeats).
    """
    relax = runs[runs["solver"] == "relax"]
    g = relax.groupby(["size", "cells", "threads"], sort=True)["iterations"].median()
    out = g.reset_index().rename(columns={"iterations": "sweeps"})
    ns = dict(zip(floor["threads"], floor["floor_ns_per_cell_sweep"], strict=True))
    out["floor_s"] = out["cells"] * out["sweeps"].astype(float) * out["threads"].map(ns) / 1e9
    return out


def summarize(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (grid, size, solver, threads) case, from the rows of ``runs``.

    ``median_s``, ``min_s``, ``max_s``, ``iqr_s`` (spread); ``speedup_vs_fmm`` = median of
    fmm at 1 thread (the serial baseline) at that size / this median; ``speedup_vs_1thread``
    = this solver's median at 1 thread / this median; ``efficiency`` =
    ``speedup_vs_1thread / threads``. A baseline that was not run gives NaN.
    """
    keys = ["grid", "size", "cells", "solver", "threads"]
    g = runs.groupby(keys, sort=True)["seconds"]
    summary = g.agg(runs="count", median_s="median", min_s="min", max_s="max").reset_index()
    summary["iqr_s"] = (g.quantile(0.75) - g.quantile(0.25)).to_numpy()
    base = summary.set_index(["grid", "size", "solver", "threads"])["median_s"]

    def lookup(grid, size, solver, threads):
        return base.get((grid, size, solver, threads), math.nan)

    fmm = [lookup(r.grid, r.size, "fmm", 1) for r in summary.itertuples()]
    one = [lookup(r.grid, r.size, r.solver, 1) for r in summary.itertuples()]
    summary["speedup_vs_fmm"] = np.asarray(fmm) / summary["median_s"]
    summary["speedup_vs_1thread"] = np.asarray(one) / summary["median_s"]
    summary["efficiency"] = summary["speedup_vs_1thread"] / summary["threads"]
    return summary


def fit_exponents(runs: pd.DataFrame) -> pd.DataFrame:
    """Per (grid, solver, threads): the least-squares slope of log(seconds) on log(cells).

    Time grows like ``cells ** exponent``; NaN with fewer than two sizes.
    """
    rows = []
    for (grid, solver, threads), g in runs.groupby(["grid", "solver", "threads"], sort=True):
        x, y = np.log(g["cells"].to_numpy(float)), np.log(g["seconds"].to_numpy(float))
        if np.unique(x).size >= 2:
            slope, intercept = np.polyfit(x, y, 1)
        else:
            slope = intercept = math.nan
        rows.append({"grid": grid, "solver": solver, "threads": threads,
                     "sizes": int(g["size"].nunique()), "runs": len(g), "exponent": slope,
                     "seconds_at_1M_cells": math.exp(intercept + slope * math.log(1e6))
                     if math.isfinite(slope) else math.nan})
    return pd.DataFrame(rows)


def render_page(runs: pd.DataFrame, summary: pd.DataFrame, fit: pd.DataFrame,
                machine: dict[str, str], study: dict, floor: pd.DataFrame | None = None,
                fleet: pd.DataFrame | None = None) -> str:
    """The study's HTML page (self-contained, like the report); ``study``: its parameters,
    ``floor`` the memory floor, ``fleet`` the fleet benchmark's table (None: not run)."""
    from tigrid.report import environment, figures

    grid = ", ".join(sorted(set(runs["grid"])))
    floors = floor_times(runs, floor) if floor is not None else None
    context = {
        "title": f"tigrid scaling study ({grid})",
        "machine": machine,
        "n_runs": len(runs),
        "time_uri": figures.scaling_time_figure(summary, "time per solve against cells",
                                                floors),
        "floor": _table(floor) if floor is not None else None,
        "fleet": _table(fleet[list(FLEET_PAGE_COLUMNS)]) if fleet is not None else None,
        "speedup_fmm_uri": figures.scaling_speedup_figure(
            summary, "speedup_vs_fmm", "speed-up over serial fmm", "speed-up over fmm, 1 thread"),
        "speedup_threads_uri": figures.scaling_speedup_figure(
            summary, "speedup_vs_1thread", "speed-up over 1 thread", "speed-up over 1 thread"),
        "summary": _table(summary),
        "fit": _table(fit),
        "study": study,
    }
    return environment().get_template("scaling.html.j2").render(**context)


def _table(df: pd.DataFrame):
    from markupsafe import Markup

    return Markup(df.to_html(index=False, border=0, classes="table", na_rep="-",
                             float_format=lambda v: f"{v:.4g}"))
