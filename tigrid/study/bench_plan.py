"""``tigrid bench plan``: planning and verification time of lane-crossing fleets by size.

For each robot count N the fleet family (:func:`tigrid.study.families.fleet`) gives N
robots and ``obstacles_per_robot`` x N obstacles of the chosen density, one fleet per seed
of ``seed, ..., seed + seeds - 1``. The smallest dense fleet is planned once first,
untimed (Taichi start-up and JIT compilation, in the worker processes too); then every
fleet is planned ``repeats`` times and the plan verified (:func:`verify_plan`); per seed
the medians are taken, and a size's row is the sum over its seeds (counts and times), so
the times per robot and per interacting pair are over all of them. One seed is one draw of
where the obstacles cross: a small sparse fleet may have no conflict at all (seed 1's
8-robot fleet plans no robot), which several seeds average out of the fitted exponent. A
grid shape met for the first time in a timed plan compiles its solver there: that is the
plan's ``warmup_s``, shown apart and not counted in ``plan_s`` and ``total_s``. The
interacting pairs (``pairs``) are every robot with every object it must avoid, as a
brute-force planner processes them; ``near_pairs`` are those whose nominal motions the
broad phase keeps (:func:`tigrid.check.broad.window` with margin R_i + R_j), the pairs
with real work. The exponent is the least-squares slope of log(total) against log(N).
``cpu_s`` is the CPU time (every thread's, :func:`time.process_time`) over the plan and
its verification, of this process and, with ``processes`` > 1, of the planner's worker
processes (:attr:`tigrid.planning.planner.Planned.worker_cpu_s`), and ``cpu_per_wall`` its
ratio to ``total_s``: how much of the cores planning used (at most the thread or process
count; a compilation in a timed plan, shown in ``warmup_s``, adds its CPU time).

Benchmarks are scripts: nothing here asserts on timing.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from tigrid.check import broad
from tigrid.check.verify import verify_plan
from tigrid.model.geometry import nominal_motion
from tigrid.model.plan import Status
from tigrid.model.scenario import Scenario, parse_scenario
from tigrid.planning.planner import STAGES, plan
from tigrid.study.families import fleet

DEFAULT_ROBOTS = (8, 16, 32, 64, 128)
OBSTACLES_PER_ROBOT = 2
SEED = 1
STAGE_COLUMNS = tuple(s for s in STAGES if s not in ("warmup_s", "total_s"))
COLUMNS = ("robots", "obstacles", "density", "seeds", "pairs", "near_pairs", "planned",
           "unchanged", "infeasible",
           *STAGE_COLUMNS, "warmup_s", "plan_s", "verify_plan_s", "total_s", "ms_per_robot",
           "ms_per_pair", "spread_s", "cpu_s", "cpu_per_wall", "processes", "repeats")


def fleet_scenario(robots: int, density: str, seed: int = SEED,
                   obstacles_per_robot: int = OBSTACLES_PER_ROBOT) -> Scenario:
    """The benchmark fleet of ``robots`` robots."""
    return parse_scenario(fleet(seed, robots=robots, obstacles=obstacles_per_robot * robots,
                                density=density), source=f"<fleet {density} {robots}>")


def near_pairs(scenario: Scenario) -> int:
    """Robot-object pairs (the object one the robot must avoid) the broad phase keeps."""
    after = scenario.planning.after_goal
    motions = {o.name: nominal_motion(o, after) for o in scenario.objects}
    count = 0
    for robot in scenario.controllable():
        a = motions[robot.name]
        for other in scenario.avoided_by(robot):
            b = motions[other.name]
            if not broad.window(a, b, a.radius + b.radius).empty:
                count += 1
    return count


def bench_plan(robots: Sequence[int], density: str, repeats: int = 1, seed: int = SEED,
               progress: Callable[[str], None] | None = None,
               profile: str | None = None, seeds: int = 1, processes: int = 1) -> pd.DataFrame:
    """One row per fleet size (columns :data:`COLUMNS`); times in seconds, per seed the
    median over ``repeats``, summed over the ``seeds`` fleets of each size.

    ``profile``: the planner's profile kind ("optimal", "paper"; None: the default).
    ``processes``: the planner's worker processes (:func:`tigrid.planning.planner.plan`;
    the warm-up plan starts them).
    """
    # Warm-up: JIT, caches, the worker processes. A dense fleet, whose every robot meets
    # obstacles: a sparse one may plan no robot (seed 1's 8) and so compile nothing.
    plan(fleet_scenario(min(robots), "dense", seed), profile=profile, processes=processes,
         keep_legs=False)
    rows = []
    for n in robots:
        per_seed = [_fleet_row(fleet_scenario(n, density, s), repeats, profile, processes,
                               progress, f"{density} fleet, {n} robots, seed {s}")
                    for s in range(seed, seed + seeds)]
        row = {"robots": n, "obstacles": per_seed[0]["obstacles"], "density": density,
               "seeds": seeds, "processes": processes, "repeats": repeats}
        for key in ("pairs", "near_pairs", "planned", "unchanged", "infeasible",
                    *STAGE_COLUMNS, "warmup_s", "plan_s", "verify_plan_s", "total_s",
                    "spread_s", "cpu_s"):
            row[key] = sum(r[key] for r in per_seed)
        row["cpu_per_wall"] = row["cpu_s"] / row["total_s"]
        row["ms_per_robot"] = 1e3 * row["total_s"] / (n * seeds)
        row["ms_per_pair"] = (1e3 * row["total_s"] / row["pairs"] if row["pairs"]
                              else float("nan"))
        rows.append(row)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def _fleet_row(scenario: Scenario, repeats: int, profile: str | None, processes: int,
               progress: Callable[[str], None] | None, label: str) -> dict:
    """One fleet planned and verified ``repeats`` times: its counts and median times."""
    runs = []
    for k in range(repeats):
        if progress:
            progress(f"{label}, run {k + 1}/{repeats}")
        clock, cpu = time.perf_counter(), time.process_time()
        planned = plan(scenario, profile=profile, processes=processes, keep_legs=False)
        result = planned.plan
        # Compiling a solver variant met first here is warm-up, not planning.
        planned_s = time.perf_counter() - clock - result.timings["warmup_s"]
        clock = time.perf_counter()
        violations = verify_plan(scenario, result)
        verify_s = time.perf_counter() - clock
        cpu_s = time.process_time() - cpu + planned.worker_cpu_s
        if violations:
            raise RuntimeError(f"bench plan: the plan of the {label} fails "
                               f"verification: {violations[0]}")
        runs.append((result, planned_s, verify_s, cpu_s))
    totals = [p + v for _, p, v, _ in runs]
    statuses = [o.status for o in runs[0][0].objects]
    row = {"obstacles": len(scenario.uncontrolled()),
           "pairs": sum(len(scenario.avoided_by(robot)) for robot in scenario.controllable()),
           "near_pairs": near_pairs(scenario),
           "planned": statuses.count(Status.PLANNED),
           "unchanged": statuses.count(Status.UNCHANGED),
           "infeasible": statuses.count(Status.INFEASIBLE)}
    for stage in STAGE_COLUMNS:
        row[stage] = statistics.median(r.timings[stage] for r, *_ in runs)
    return row | {"warmup_s": statistics.median(r.timings["warmup_s"] for r, *_ in runs),
                  "plan_s": statistics.median(p for _, p, _, _ in runs),
                  "verify_plan_s": statistics.median(v for _, _, v, _ in runs),
                  "total_s": statistics.median(totals), "spread_s": max(totals) - min(totals),
                  "cpu_s": statistics.median(c for *_, c in runs)}


def exponent(table: pd.DataFrame) -> float:
    """Least-squares slope of log(total_s) against log(robots); nan below two sizes."""
    if len(table) < 2:
        return float("nan")
    return float(np.polyfit(np.log(table["robots"]), np.log(table["total_s"]), 1)[0])


def format_table(table: pd.DataFrame) -> str:
    """The table as text, times in seconds and milliseconds."""
    return table.to_string(index=False, float_format="{:.3g}".format)
