"""The one timing harness of ``tigrid bench`` and ``tigrid scale``: grids, cases, worker,
runner and the description of the machine.

A :class:`Case` is one solver on one grid at one thread count. Every case runs in a fresh
worker process (``python -m tigrid.study.harness --worker CASE``) with ``TIGRID_THREADS``
set, because Taichi fixes its thread count at ``ti.init``. The worker builds the grid,
initialises Taichi, solves once untimed (JIT compilation or an offline-cache load, field
allocation) and then times one solve each time it is asked: one row of
:data:`RUN_COLUMNS` each. The cases of one grid and size take turns, one solve each per
round (:func:`run_cases`). Serial solvers (fmm, scikit-fmm) ignore the thread count, so
:func:`plan_cases` runs them once per size at one thread.

Grids, the same picture at every size N (N x N nodes):

* ``paper2``: the STG of object1 in ``scenarios/paper_example2.toml``
  (:func:`tigrid.planning.stg.object_stg`), speed = 1 - forbidden, the source on the
  desired-arrival cell of the goal line (the nearest free one);
* ``random``: 30 forbidden rectangles from a fixed seed, the source in the middle of the
  last row.

Benchmarks are scripts: nothing here asserts on timing.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TextIO

import numpy as np
import pandas as pd

GRIDS = ("paper2", "random")
SOLVERS = ("relax", "fmm", "skfmm")
# Solvers that run on one thread whatever TIGRID_THREADS says.
SERIAL = ("fmm", "skfmm")
N_RECTANGLES = 30
SEED = 2002
PAPER2 = "scenarios/paper_example2.toml"

# Where a tigrid solve's time goes (eikonal.solve's info["phases"]; empty for scikit-fmm).
PHASES = ("validate_s", "load_s", "iterate_s", "store_s")
# One row per timed solve, in this order (the README documents them for runs.csv).
RUN_COLUMNS = ("grid", "size", "n_s", "n_t", "cells", "solver", "threads", "repeat",
               "seconds", "iterations", "reached", "t_max", "warmup_s", "init_s", "build_s",
               "backend", "pinned") + PHASES


# -- grids -------------------------------------------------------------------------------------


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


def build_grid(grid: str, size: int) -> tuple[np.ndarray, tuple[int, int], tuple[float, float]]:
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


def _repo_path(path: str) -> Path:
    p = Path(path)
    if not p.exists():
        beside = Path(__file__).resolve().parents[2] / path
        if beside.exists():
            return beside
    return p


def _nearest_free(row: np.ndarray, wanted: int) -> int:
    free = np.flatnonzero(row > 0)
    if free.size == 0:
        raise ValueError("the goal line is entirely forbidden")
    return int(free[np.argmin(np.abs(free - wanted))])


# -- cases -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One worker's job: ``repeats`` timed solves of ``solver`` on ``grid`` at ``size``."""

    grid: str
    size: int
    solver: str
    threads: int
    repeats: int


def plan_cases(grids: Iterable[str], sizes: Iterable[int], solvers: Iterable[str],
               threads: Iterable[int], repeats: int) -> list[Case]:
    """Every case of a study: relax at each thread count, a serial solver once per size at
    one thread. Arguments are checked here (ValueError naming the argument)."""
    grids, sizes, solvers, threads = list(grids), list(sizes), list(solvers), list(threads)
    if not grids or any(g not in GRIDS for g in grids):
        raise ValueError(f"grids must be among {', '.join(GRIDS)}, got {grids}")
    if not sizes or min(sizes) < 3:
        raise ValueError(f"sizes must be integers >= 3, got {sizes}")
    if not threads or min(threads) < 1:
        raise ValueError(f"threads must be integers >= 1, got {threads}")
    if not solvers or any(s not in SOLVERS for s in solvers):
        raise ValueError(f"solvers must be among {', '.join(SOLVERS)}, got {solvers}")
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    return [Case(grid, size, solver, k, repeats)
            for grid in grids for size in sizes for solver in solvers
            for k in ((1,) if solver in SERIAL else threads)]


# -- the worker --------------------------------------------------------------------------------


def _skfmm(speed, source, spacing) -> Callable[[], tuple[np.ndarray, int | None, dict]]:
    """scikit-fmm's first-order travel time on the same problem (forbidden cells masked):
    ``(T, None, phases)``, as :func:`serve`'s solves give, with no phase measured."""
    import skfmm

    phi = np.ones_like(speed)
    phi[source] = -1.0
    phi = np.ma.MaskedArray(phi, mask=speed <= 0)
    positive = np.where(speed > 0, speed, 1.0)

    def run():
        T = skfmm.travel_time(phi, positive, dx=list(spacing), order=1)
        return np.ma.filled(T, np.inf), None, dict.fromkeys(PHASES)

    return run


def serve(case: Case, requests: TextIO, replies: TextIO) -> None:
    """The worker: build the grid, initialise Taichi, solve once untimed, write
    ``{"ready": true}``; then one timed solve per line read from ``requests``, its row
    of :data:`RUN_COLUMNS` written to ``replies`` as one line of JSON, until end of file."""
    clock = time.perf_counter()
    speed, source, spacing = build_grid(case.grid, case.size)
    build_s = time.perf_counter() - clock
    if case.solver == "skfmm":
        init_s, backend, pinned = 0.0, "scikit-fmm", ""
        solve = _skfmm(speed, source, spacing)
    else:
        from tigrid import runtime
        from tigrid.planning.eikonal import solve as eikonal_solve

        clock = time.perf_counter()
        runtime.ensure_init()
        init_s = time.perf_counter() - clock
        backend = runtime.settings()["backend"]
        pinned = ",".join(map(str, runtime.pinned()))

        # Every solve writes into the same array, as a caller that solves a grid again
        # and again would (``out=``): a fresh one of 32 MiB or more costs a page fault per 4 kB
        # page, which on this kind of machine varies several-fold from call to call.
        out = np.empty(speed.shape)

        def solve():
            T, info = eikonal_solve(speed, source, spacing, solver=case.solver,
                                    return_info=True, out=out)
            return T, info["iterations"], info["phases"]

    clock = time.perf_counter()
    solve()
    warmup_s = time.perf_counter() - clock
    print(json.dumps({"ready": True}), file=replies, flush=True)
    for repeat, _ in enumerate(requests):
        clock = time.perf_counter()
        T, iterations, phases = solve()
        seconds = time.perf_counter() - clock
        finite = np.isfinite(T)
        print(json.dumps({
            "grid": case.grid, "size": case.size, "n_s": speed.shape[0], "n_t": speed.shape[1],
            "cells": int(speed.size), "solver": case.solver, "threads": case.threads,
            "repeat": repeat, "seconds": seconds, "iterations": iterations,
            "reached": int(finite.sum()), "t_max": float(T[finite].max()) if finite.any() else 0.0,
            "warmup_s": warmup_s, "init_s": init_s, "build_s": build_s, "backend": backend,
            "pinned": pinned, **phases}), file=replies, flush=True)


# -- the runner --------------------------------------------------------------------------------


def _worker_env(threads: int) -> dict[str, str]:
    """The environment of a worker process: ``TIGRID_THREADS``, and this very package
    first on ``PYTHONPATH`` (the worker imports it also when it is not installed)."""
    env = dict(os.environ, TIGRID_THREADS=str(threads))
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    return env


class _Worker:
    """A worker process for ``case`` (``TIGRID_THREADS`` set), ready once entered."""

    def __init__(self, case: Case):
        self.case = case

    def __enter__(self) -> _Worker:
        env = _worker_env(self.case.threads)
        self._stderr = tempfile.TemporaryFile("w+")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "tigrid.study.harness", "--worker",
             json.dumps(asdict(self.case))], env=env, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=self._stderr, text=True, bufsize=1)
        try:
            self._reply()  # {"ready": true}
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def solve(self) -> dict:
        """One timed solve: its row."""
        with contextlib.suppress(BrokenPipeError):  # a dead worker: _reply says why
            self._proc.stdin.write("solve\n")
            self._proc.stdin.flush()
        return self._reply()

    def _reply(self) -> dict:
        line = self._proc.stdout.readline()
        if not line:
            code = self._proc.wait()
            self._stderr.seek(0)
            tail = " ".join(self._stderr.read().strip().splitlines()[-3:])
            case = self.case
            raise RuntimeError(f"worker for {case.solver} on {case.grid} at size {case.size} "
                               f"with {case.threads} thread(s) failed (exit {code}): {tail}")
        return json.loads(line)

    def __exit__(self, *exc) -> None:
        with contextlib.suppress(BrokenPipeError):
            self._proc.stdin.close()
        try:
            self._proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._proc.stdout.close()
        self._stderr.close()


def run_cases(cases: list[Case], progress: Callable[[int, int, str], None] | None = None
              ) -> pd.DataFrame:
    """Run every case, each in its own worker process; one row per timed solve
    (:data:`RUN_COLUMNS`).

    The cases of one grid and size take turns: their workers start and warm up one after
    the other, then solve one at a time, round after round, each idle while another
    solves. A slow phase of a shared machine then falls on all of them alike, instead of
    on whichever case ran at the time, and their ratios (threads against one thread,
    solver against solver) compare solves made side by side.

    The cases of one grid and size take turns when they follow each other in ``cases``
    (as :func:`plan_cases` orders them). ``progress(done, total, label)`` is called before
    each worker's warm-up and each round,
    and once at the end. ``iterations`` is an integer column, empty for scikit-fmm (which
    does not count).
    """
    rows = []
    done = 0
    for (grid, size), group in itertools.groupby(cases, key=lambda c: (c.grid, c.size)):
        group = list(group)
        with contextlib.ExitStack() as stack:
            workers = []
            for case in group:
                if progress:
                    progress(done, len(cases), f"{grid} {case.solver} {size}^2 "
                                               f"{case.threads} thr.: warm-up")
                workers.append(stack.enter_context(_Worker(case)))
            rounds = max(case.repeats for case in group)
            for k in range(rounds):
                if progress:
                    progress(done, len(cases), f"{grid} {size}^2: round {k + 1}/{rounds}, "
                                               f"{len(group)} cases")
                rows += [worker.solve() for worker in workers if k < worker.case.repeats]
        done += len(group)
    if progress:
        progress(len(cases), len(cases), "done")
    runs = pd.DataFrame(rows, columns=list(RUN_COLUMNS))
    runs["iterations"] = runs["iterations"].astype("Int64")
    return runs


# -- the machine -------------------------------------------------------------------------------


def load_average() -> tuple[float, float, float] | None:
    """The 1, 5 and 15 minute load averages; None where the platform has none."""
    try:
        return os.getloadavg()
    except (AttributeError, OSError):
        return None


def load_line(when: str = "start") -> str:
    """Cores and load: the timings mean little on a machine that is busy otherwise."""
    from tigrid import runtime

    load = load_average()
    shown = f"{load[0]:.2f}" if load else "unknown"
    return f"cores available: {runtime.available_cores()}, load average (1 min) at {when}: {shown}"


def machine_info() -> dict[str, str]:
    """CPU, cores, versions and load of this machine, for a study's page."""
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
    load = load_average()
    if load:
        # Other work on the machine shows in the spread; say how busy it was.
        info["load average before (1, 5, 15 min)"] = ", ".join(f"{v:.2f}" for v in load)
    return info


class Progress:
    """A one-line progress bar on stderr, redrawn with ``\\r``; call it as ``progress``."""

    def __init__(self, width: int = 30, enabled: bool = True):
        self.width, self.enabled = width, enabled
        self.started = time.perf_counter()

    def __call__(self, done: int, total: int, label: str) -> None:
        if not self.enabled:
            return
        filled = int(self.width * done / max(total, 1))
        elapsed = time.perf_counter() - self.started
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} "
                         f"{elapsed:6.1f} s  {label:<40.40}")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


# -- the memory-bandwidth floor ---------------------------------------------------------------

# The triad's arrays: 2**23 float64 each (64 MiB), far beyond any cache.
TRIAD_ELEMENTS = 1 << 23
TRIAD_REPEATS = 7
# What one relax update must move per cell at least: read T and the speed, write T (f64).
RELAX_BYTES_PER_CELL = 24
# The compute reference: this many chains of COMPUTE_STEPS dependent square roots, kept in
# registers (no memory traffic), spread over the threads as a range-for spreads them.
COMPUTE_LANES = 2048
COMPUTE_STEPS = 2000


def triad_worker(repeats: int = TRIAD_REPEATS) -> dict:
    """In this process: the STREAM triad ``a = b + 3 c`` as a Taichi kernel on the
    configured threads; bytes per second of the fastest repeat, counted as STREAM does
    (3 x 8 per element). And the compute reference on the same threads, ``compute_s``
    (fastest repeat): work that no memory limits, so its gain from more threads is all
    that the cores themselves give (a second core of a busy host gives less)."""
    import taichi as ti

    from tigrid import runtime

    runtime.ensure_init()
    n = TRIAD_ELEMENTS
    a, b, c = (ti.field(ti.f64, shape=n) for _ in range(3))

    @ti.kernel
    def fill():
        for i in range(n):
            b[i] = 1.0
            c[i] = 2.0

    @ti.kernel
    def triad():  # no arguments: this module's annotations are strings
        for i in range(n):
            a[i] = b[i] + 3.0 * c[i]

    @ti.kernel
    def compute():
        for lane in range(COMPUTE_LANES):
            x = ti.cast(lane, ti.f64) + 1.0
            for _ in range(COMPUTE_STEPS):
                x = ti.sqrt(x * 1.000001 + 0.5)
            a[lane] = x

    def times(kernel) -> list[float]:
        kernel()  # compile (and, for the triad, touch every page)
        ti.sync()
        seconds = []
        for _ in range(repeats):
            clock = time.perf_counter()
            kernel()
            ti.sync()
            seconds.append(time.perf_counter() - clock)
        return seconds

    fill()
    seconds = times(triad)
    # The floor is the best the memory does: the fastest repeat, least disturbed by others.
    best = float(np.min(seconds))
    return {"threads": runtime.settings()["threads"], "elements": n,
            "median_s": float(np.median(seconds)), "min_s": best,
            "gb_per_s": 3 * 8 * n / best / 1e9,
            "floor_ns_per_cell_sweep": RELAX_BYTES_PER_CELL / (3 * 8 * n / best) * 1e9,
            "compute_s": float(np.min(times(compute)))}


def memory_floor(threads: Iterable[int]) -> pd.DataFrame:
    """:func:`triad_worker` at each thread count, each in a fresh process.

    ``floor_ns_per_cell_sweep``: the time a relax sweep needs per cell at this bandwidth
    (:data:`RELAX_BYTES_PER_CELL`), the floor its ns per cell per sweep is compared with.
    """
    rows = []
    for k in threads:
        proc = subprocess.run([sys.executable, "-m", "tigrid.study.harness", "--triad"],
                              env=_worker_env(k), capture_output=True, text=True)
        if proc.returncode != 0:
            tail = " ".join(proc.stderr.strip().splitlines()[-3:])
            raise RuntimeError(f"triad worker with {k} thread(s) failed: {tail}")
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    return pd.DataFrame(rows)


def floor_line(floor: pd.DataFrame) -> str:
    """The memory floor in one line: bandwidth and ns per cell per sweep, by threads, and
    the bandwidth's gain over the fewest threads (what a solve bound by memory can gain);
    with more than one thread count, a second line with the compute reference's gains
    (what a solve bound by its arithmetic can gain)."""
    first = floor.iloc[0]
    parts = [f"{r.threads} thread(s) {r.gb_per_s:.1f} GB/s = "
             f"{r.floor_ns_per_cell_sweep:.2f} ns/cell/sweep"
             + (f" ({r.gb_per_s / first.gb_per_s:.2f}x {int(first.threads)} thread(s))"
                if r.threads != first.threads else "") for r in floor.itertuples()]
    gains = [f"{r.threads} thread(s) {first.compute_s / r.compute_s:.2f}x"
             for r in floor.itertuples() if r.threads != first.threads]
    line = (f"memory floor (STREAM triad, {TRIAD_ELEMENTS} float64, "
            f"{RELAX_BYTES_PER_CELL} B per relaxed cell): " + "; ".join(parts))
    if gains:
        line += (f"\ncompute reference (square roots in registers, no memory) against "
                 f"{int(first.threads)} thread(s): " + "; ".join(gains))
    return line


def main(argv: list[str] | None = None) -> int:
    """``python -m tigrid.study.harness --worker CASE_JSON`` (or ``--triad``): the workers."""
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["--triad"]:
        print(json.dumps(triad_worker()))
        return 0
    if len(argv) != 2 or argv[0] != "--worker":
        print("usage: python -m tigrid.study.harness --worker CASE_JSON "
              "(use `tigrid bench` or `tigrid scale`)", file=sys.stderr)
        return 2
    # Replies go to the real stdout; anything else printed (Taichi's own lines) to stderr.
    replies = os.fdopen(os.dup(sys.stdout.fileno()), "w", buffering=1)
    sys.stdout.flush()
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    serve(Case(**json.loads(argv[1])), sys.stdin, replies)
    return 0


if __name__ == "__main__":
    sys.exit(main())
