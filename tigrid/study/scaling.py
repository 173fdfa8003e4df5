"""``tigrid scale``: how the parallel relaxation compares with serial fast marching as the
grid grows.

Every (size, solver, threads) case runs in a fresh worker process
(``python -m tigrid.study.scaling --worker CASE``) with ``TIGRID_THREADS`` set, because Taichi
fixes its thread count at ``ti.init``. A worker builds the grid, initialises Taichi,
solves once to warm up (JIT compilation, caches) and then times ``repeats`` solves; each
timed solve is one row of ``runs.csv``. The parent writes ``runs.csv``, ``summary.csv``
(medians, spread, speed-ups, parallel efficiency), ``fit.csv`` (the fitted exponent of time
against cells) and ``index.html`` (log-log plots and the machine it ran on).

The grids are those of ``tigrid bench eikonal`` (:func:`tigrid.study.bench.build_grid`):
``paper2`` is the STG of object1 in paper example 2 at ``size x size`` nodes with the
source on its desired-arrival cell, ``random`` a ``size x size`` grid with 30 forbidden
rectangles from a fixed seed and the source in the middle of the last row.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from tigrid.study.bench import GRIDS, build_grid

SOLVERS = ("relax", "fmm", "skfmm")
DEFAULT_SIZES = (256, 512, 1024)
DEFAULT_THREADS = (1, 2)

# runs.csv, in this order (documented in the README).
RUN_COLUMNS = ("grid", "size", "n_s", "n_t", "cells", "solver", "threads", "repeat",
               "seconds", "iterations", "reached", "t_max", "warmup_s", "init_s", "build_s",
               "backend")


@dataclass(frozen=True)
class Case:
    """One worker's job."""

    grid: str
    size: int
    solver: str
    threads: int
    repeats: int


# -- the worker --------------------------------------------------------------------------


def run_worker(case: Case) -> list[dict]:
    """Time one case in this process: build, init, one warm-up solve, ``repeats`` solves."""
    t0 = time.perf_counter()
    speed, source, spacing = build_grid(case.grid, case.size)
    build_s = time.perf_counter() - t0

    if case.solver == "skfmm":
        # The same scikit-fmm set-up as `tigrid bench eikonal`.
        from tigrid.study.bench import _skfmm

        init_s, backend = 0.0, "scikit-fmm"
        travel_time = _skfmm(speed, source, spacing)

        def solve():
            return travel_time()[0], {"iterations": None}
    else:
        from tigrid import runtime
        from tigrid.planning.eikonal import solve as eikonal_solve

        t0 = time.perf_counter()
        runtime.ensure_init()
        init_s = time.perf_counter() - t0
        backend = runtime.settings().get("backend") or ""

        def solve():
            return eikonal_solve(speed, source, spacing, solver=case.solver, return_info=True,
                                 exact_shape=True)

    t0 = time.perf_counter()
    solve()
    warmup_s = time.perf_counter() - t0

    rows = []
    for repeat in range(case.repeats):
        t0 = time.perf_counter()
        T, info = solve()
        seconds = time.perf_counter() - t0
        finite = np.isfinite(T)
        rows.append({
            "grid": case.grid, "size": case.size, "n_s": speed.shape[0], "n_t": speed.shape[1],
            "cells": int(speed.size), "solver": case.solver, "threads": case.threads,
            "repeat": repeat, "seconds": seconds, "iterations": info.get("iterations"),
            "reached": int(finite.sum()), "t_max": float(T[finite].max()) if finite.any() else 0.0,
            "warmup_s": warmup_s, "init_s": init_s, "build_s": build_s, "backend": backend,
        })
    return rows


def _worker_main(argv: list[str]) -> int:
    case = Case(**json.loads(argv[0]))
    print(json.dumps(run_worker(case)))
    return 0


# -- the study ---------------------------------------------------------------------------


def run_case(case: Case, timeout: float | None = None) -> list[dict]:
    """Run ``case`` in a fresh worker process with ``TIGRID_THREADS`` set."""
    env = dict(os.environ, TIGRID_THREADS=str(case.threads))
    # The worker imports this very package, also when it is not installed.
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    proc = subprocess.run([sys.executable, "-m", "tigrid.study.scaling", "--worker",
                           json.dumps(asdict(case))], env=env, capture_output=True, text=True,
                          timeout=timeout)
    if proc.returncode != 0:
        tail = " ".join(proc.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f"scaling worker for {case.solver} at size {case.size} with "
                           f"{case.threads} thread(s) failed (exit {proc.returncode}): {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run_study(sizes=DEFAULT_SIZES, threads=DEFAULT_THREADS, solvers=SOLVERS,
              grid: str = "paper2", repeats: int = 3,
              out_dir: str | os.PathLike = "reports/scaling", *,
              progress: bool = True) -> dict[str, Path]:
    """Time every (size, solver, threads) case and write the CSVs and the HTML page.

    Returns the paths written, keyed ``runs``, ``summary``, ``fit``, ``html``.
    """
    sizes, threads, solvers = _check(sizes, threads, solvers, grid, repeats)
    cases = [Case(grid, n, solver, k, repeats)
             for n in sizes for solver in solvers for k in threads]
    machine = machine_info()
    bar = _Progress(len(cases), enabled=progress)
    rows, started = [], time.perf_counter()
    for i, case in enumerate(cases):
        bar.update(i, f"{case.solver} {case.size}^2, {case.threads} thread(s)")
        rows += run_case(case)
    bar.update(len(cases), f"done in {time.perf_counter() - started:.1f} s")
    bar.close()

    runs = pd.DataFrame(rows, columns=list(RUN_COLUMNS))
    summary = summarize(runs)
    fit = fit_exponents(runs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"runs": out / "runs.csv", "summary": out / "summary.csv", "fit": out / "fit.csv",
             "html": out / "index.html"}
    study = {"sizes": sizes, "threads": threads, "solvers": solvers, "grid": grid,
             "repeats": repeats, "seconds": round(time.perf_counter() - started, 1)}
    # tigrid.report pulls in matplotlib; imported here, it stays out of the workers.
    from tigrid.files import write_atomic

    write_atomic(paths["runs"], runs.to_csv(index=False))
    write_atomic(paths["summary"], summary.to_csv(index=False))
    write_atomic(paths["fit"], fit.to_csv(index=False))
    taichi = runs.loc[runs["solver"] != "skfmm", "backend"].astype(str)
    machine["Taichi backend"] = ", ".join(sorted(set(taichi))) or "-"
    write_atomic(paths["html"], render_page(runs, summary, fit, machine, study))
    return paths


def _check(sizes, threads, solvers, grid, repeats):
    sizes = [int(n) for n in sizes]
    threads = [int(k) for k in threads]
    solvers = [str(s) for s in solvers]
    if not sizes or min(sizes) < 3:
        raise ValueError(f"sizes must be integers >= 3, got {sizes}")
    if not threads or min(threads) < 1:
        raise ValueError(f"threads must be integers >= 1, got {threads}")
    unknown = [s for s in solvers if s not in SOLVERS]
    if unknown or not solvers:
        raise ValueError(f"solvers must be among {', '.join(SOLVERS)}, got {', '.join(solvers)}")
    if grid not in GRIDS:
        raise ValueError(f"grid must be one of {', '.join(GRIDS)}, got {grid!r}")
    if int(repeats) < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    return sizes, threads, solvers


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


def machine_info() -> dict[str, str]:
    """CPU, cores, versions and load of the machine the study ran on."""
    from importlib import metadata

    from tigrid import runtime
    from tigrid._version import __version__

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next((line.split(":", 1)[1].strip() for line in handle
                        if line.startswith("model name")), cpu)
    except OSError:
        pass
    info = {"CPU": cpu, "cores (logical)": str(os.cpu_count()),
            "cores available": str(runtime.available_cores()),
            "platform": platform.platform(), "python": platform.python_version(),
            "tigrid": __version__}
    for package in ("numpy", "pandas", "taichi", "scikit-fmm"):
        try:
            info[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            info[package] = "not installed"
    if hasattr(os, "getloadavg"):
        # Other work on the machine shows in the spread; say how busy it was.
        info["load average before (1, 5, 15 min)"] = ", ".join(
            f"{v:.2f}" for v in os.getloadavg())
    return info


def render_page(runs: pd.DataFrame, summary: pd.DataFrame, fit: pd.DataFrame,
                machine: dict[str, str], study: dict) -> str:
    """The study's HTML page (self-contained, like the report); ``study``: its parameters."""
    from tigrid.report import environment, figures

    grid = ", ".join(sorted(set(runs["grid"])))
    context = {
        "title": f"tigrid scaling study ({grid})",
        "machine": machine,
        "n_runs": len(runs),
        "time_uri": figures.scaling_time_figure(summary, "time per solve against cells"),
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


class _Progress:
    """A one-line progress bar on stderr, redrawn with ``\\r``."""

    def __init__(self, total: int, width: int = 30, enabled: bool = True):
        self.total, self.width, self.enabled = max(total, 1), width, enabled
        self.started = time.perf_counter()

    def update(self, done: int, label: str) -> None:
        if not self.enabled:
            return
        filled = int(self.width * done / self.total)
        elapsed = time.perf_counter() - self.started
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {done}/{self.total} "
                         f"{elapsed:6.1f} s  {label:<40.40}")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


if __name__ == "__main__":
    if sys.argv[1:2] == ["--worker"]:
        raise SystemExit(_worker_main(sys.argv[2:]))
    raise SystemExit("usage: python -m tigrid.study.scaling --worker CASE_JSON "
                     "(use `tigrid scale`)")
