"""``tigrid bench eikonal``: the Eikonal solvers against each other and scikit-fmm.

For each grid and size the parent builds the speed map once (saved to a temporary .npz),
then runs every case in a fresh worker process (``python -m tigrid.study.bench --worker``),
because Taichi fixes its thread count at ``ti.init``: relax at each ``--threads`` count,
fmm, and scikit-fmm's ``travel_time(order=1)``. A worker times the first call apart
(JIT compilation or a cache load, field allocation) and then reports the median of
``--repeats`` solves (and their minimum: on a shared machine the spread is wide). The
ratios are skfmm's median over this solver's (``x_vs_skfmm``) and relax on 1 thread
over relax on this many (``x_vs_1_thread``). Grids:

* ``paper2``: the STG of object1 in ``scenarios/paper_example2.toml`` at N x N nodes
  (:func:`tigrid.planning.stg.object_stg`), speed = 1 - forbidden, source = the desired-arrival
  cell on the goal line (the nearest free one);
* ``random``: N x N cells with 30 forbidden rectangles from a fixed seed (the same
  picture at every N), source in the middle of the last row.

Benchmarks are scripts: nothing here asserts on timing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from tigrid.files import write_atomic

GRIDS = ("paper2", "random")
DEFAULT_SIZES = (512, 1024, 2048)
DEFAULT_THREADS = (1, 2)
N_RECTANGLES = 30
SEED = 2002
PAPER2 = "scenarios/paper_example2.toml"
COLUMNS = ("grid", "N", "cells", "solver", "threads", "median_ms", "min_ms", "ns_per_cell",
           "iterations", "first_call_ms", "x_vs_skfmm", "x_vs_1_thread", "repeats", "backend")


# -- grids -------------------------------------------------------------------------------------


def _repo_path(path: str) -> Path:
    p = Path(path)
    if not p.exists():
        beside = Path(__file__).resolve().parents[2] / path
        if beside.exists():
            return beside
    return p


def random_rectangles(size: int, n: int = N_RECTANGLES, seed: int = SEED) -> np.ndarray:
    """``size x size`` speed map, 0 on ``n`` rectangles (sides 4-16 % of the grid)."""
    rng = np.random.default_rng(seed)
    speed = np.ones((size, size))
    corners = rng.uniform(0.0, 0.9, size=(n, 2))
    sides = rng.uniform(0.04, 0.16, size=(n, 2))
    for (r, c), (h, w) in zip(corners, sides, strict=True):
        r0, c0 = int(r * size), int(c * size)
        speed[r0:r0 + max(1, int(h * size)), c0:c0 + max(1, int(w * size))] = 0.0
    return speed


def _nearest_free(row: np.ndarray, wanted: int) -> int:
    free = np.flatnonzero(row > 0)
    if free.size == 0:
        raise ValueError("the goal line is entirely forbidden")
    return int(free[np.argmin(np.abs(free - wanted))])


def build_grid(grid: str, size: int):
    """``(speed, source, spacing)`` of a benchmark grid."""
    if grid == "paper2":
        from tigrid.model.geometry import desired_arrival, path_of
        from tigrid.model.scenario import load_scenario
        from tigrid.planning.stg import object_stg

        scenario = load_scenario(_repo_path(PAPER2))
        obj = scenario.object("object1")
        stg = object_stg(scenario, "object1", n_s=size, n_t=size)
        speed = (~stg.forbidden).astype(np.float64)
        k, m = stg.index(path_of(obj).length, desired_arrival(obj))
        return speed, (int(k), _nearest_free(speed[k], int(m))), tuple(stg.spacing)
    if grid == "random":
        speed = random_rectangles(size)
        return speed, (size - 1, _nearest_free(speed[-1], size // 2)), (1.0, 1.0)
    raise ValueError(f"grid must be one of {', '.join(GRIDS)}, got {grid!r}")


# -- the worker --------------------------------------------------------------------------------


def _skfmm(speed, source, spacing):
    import skfmm

    phi = np.ones_like(speed)
    phi[source] = -1.0
    phi = np.ma.MaskedArray(phi, mask=speed <= 0)
    positive = np.where(speed > 0, speed, 1.0)

    def run():
        T = skfmm.travel_time(phi, positive, dx=list(spacing), order=1)
        return np.ma.filled(T, np.inf), None

    return run


def run_worker(job: dict) -> dict:
    """Time one solver on one saved grid in this process."""
    data = np.load(job["grid_file"])
    speed, source = data["speed"], tuple(int(v) for v in data["source"])
    spacing = tuple(float(v) for v in data["spacing"])
    backend = "scikit-fmm"
    if job["solver"] == "skfmm":
        run = _skfmm(speed, source, spacing)
    else:
        from tigrid import runtime
        from tigrid.planning.eikonal import solve

        runtime.ensure_init()
        backend = runtime.settings()["backend"]

        def run():
            T, info = solve(speed, source, spacing, solver=job["solver"], return_info=True,
                            exact_shape=True)
            return T, info["iterations"]

    t0 = time.perf_counter()
    run()
    first = time.perf_counter() - t0
    times, iterations = [], None
    for _ in range(job["repeats"]):
        t0 = time.perf_counter()
        _, iterations = run()
        times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "first_call_s": first,
            "iterations": iterations, "backend": backend, "times": times}


def _run_case(job: dict, threads: int | None) -> dict:
    env = dict(os.environ)
    if threads is not None:
        env["TIGRID_THREADS"] = str(threads)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    proc = subprocess.run([sys.executable, "-m", "tigrid.study.bench", "--worker", json.dumps(job)],
                          env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        tail = " ".join(proc.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f"bench worker {job['solver']} (threads {threads}) failed: {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# -- the benchmark -----------------------------------------------------------------------------


def bench_eikonal(sizes=DEFAULT_SIZES, grids=GRIDS, threads=DEFAULT_THREADS, repeats: int = 7,
                  *, skfmm: bool = True, fmm: bool = True, progress=None) -> list[dict]:
    """Run the benchmark; one row per (grid, N, solver, threads), see ``COLUMNS``."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="tigrid-bench-") as tmp:
        for grid in grids:
            for size in sizes:
                speed, source, spacing = build_grid(grid, size)
                grid_file = os.path.join(tmp, f"{grid}-{size}.npz")
                np.savez(grid_file, speed=speed, source=np.array(source),
                         spacing=np.array(spacing))
                cases = [("relax", t) for t in threads]
                cases += [("fmm", None)] if fmm else []
                cases += [("skfmm", None)] if skfmm else []
                found = {}
                for solver, t in cases:
                    if progress:
                        progress(f"{grid} N={size} {solver}" + (f" threads={t}" if t else ""))
                    job = {"grid_file": grid_file, "solver": solver, "repeats": repeats}
                    found[(solver, t)] = _run_case(job, t)
                rows += _rows(grid, size, speed.size, found, repeats)
    return rows


def _rows(grid, size, cells, found, repeats):
    sk = found.get(("skfmm", None))
    one = found.get(("relax", 1))
    out = []
    for (solver, t), r in found.items():
        med = r["median_s"]
        out.append({
            "grid": grid, "N": size, "cells": cells, "solver": solver,
            "threads": t if t is not None else (1 if solver != "relax" else ""),
            "median_ms": med * 1e3, "min_ms": min(r["times"]) * 1e3,
            "ns_per_cell": med / cells * 1e9,
            "iterations": r["iterations"] if r["iterations"] is not None else "",
            "first_call_ms": r["first_call_s"] * 1e3,
            "x_vs_skfmm": sk["median_s"] / med if sk else "",
            "x_vs_1_thread": one["median_s"] / med if (one and solver == "relax") else "",
            "repeats": repeats, "backend": r["backend"],
        })
    return out


def format_table(rows: list[dict]) -> str:
    """Fixed-width text table of the benchmark rows."""
    head = ("grid", "N", "solver", "thr", "median ms", "min ms", "ns/cell", "iters",
            "1st call ms", "x skfmm", "x 1 thr")
    keys = ("grid", "N", "solver", "threads", "median_ms", "min_ms", "ns_per_cell",
            "iterations", "first_call_ms", "x_vs_skfmm", "x_vs_1_thread")

    def cell(key, value):
        if isinstance(value, float):
            return f"{value:.2f}" if key.startswith("x_") else f"{value:.1f}"
        return str(value)

    table = [head] + [tuple(cell(k, r[k]) for k in keys) for r in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(head))]
    return "\n".join("  ".join(v.rjust(w) for v, w in zip(line, widths, strict=True))
                     for line in table)


def write_csv(rows: list[dict], path: str | os.PathLike) -> None:
    """Write the rows to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, pd.DataFrame(rows, columns=list(COLUMNS)).to_csv(index=False))


def machine_line(when: str = "start") -> str:
    """Cores and load: the timings mean little on a machine that is busy otherwise."""
    from tigrid import runtime

    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    return (f"cores available: {runtime.available_cores()}, load average (1 min) at "
            f"{when}: {load:.2f}")


def main(argv: list[str] | None = None) -> int:
    """``python -m tigrid.study.bench`` (the worker entry point; the CLI is ``tigrid bench``)."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 2 and argv[0] == "--worker":
        print(json.dumps(run_worker(json.loads(argv[1]))))
        return 0
    parser = argparse.ArgumentParser(prog="python -m tigrid.study.bench")
    parser.add_argument("--worker")
    parser.print_usage(sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
