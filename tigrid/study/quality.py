"""``tigrid bench quality``: how good are tigrid's speed profiles, against a reference?

For ``count`` scenarios of the ``random`` family (:func:`tigrid.study.families.random`,
seeds ``seed`` .. ``seed + count - 1``), the first robot of each (priority 1: it avoids
the uncontrolled obstacles only, so the reference sees exactly what tigrid sees) is planned
by tigrid with each profile (``optimal``, ``paper``) and each objective (``earliest``,
``on_time``), and searched by the independent reference (:mod:`tigrid.study.reference`,
one search gives both its earliest arrival and its best on-time error).

Per robot and profile:

- ``earliest``: tigrid's arrival / the reference's earliest (within 2%: ratio <= 1.02);
- ``on_time``: tigrid's |arrival - desired| minus the reference's best (within 0.1 s);
- infeasible where the reference found a motion (a false infeasible);
- the profile stage's time: per plan (``profile_s`` of the plan's timings: every leg of
  every attempt of every robot) and per leg (``profile_s`` of each leg the plan records,
  every controllable object's).

Benchmarks are scripts: nothing here asserts.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import pandas as pd

from tigrid.model.geometry import desired_arrival
from tigrid.model.plan import Status
from tigrid.model.scenario import parse_scenario
from tigrid.planning.planner import plan
from tigrid.study import reference
from tigrid.study.families import random

PROFILES = ("optimal", "paper")
EARLIEST_RTOL = 0.02
ON_TIME_ATOL = 0.1
# The reference searches this many nominal travel times after the start.
HORIZON_NOMINALS = 4.0


def bench_quality(count: int, seed: int = 0,
                  progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """One row per scenario and profile: tigrid's results beside the reference's."""
    rows = []
    for n in range(seed, seed + count):
        scenario = parse_scenario(random(n), source=f"<random {n}>")
        robot = scenario.controllable()[0]
        desired = desired_arrival(robot)
        movers = [reference.nominal_mover(o) for o in scenario.uncontrolled()]
        length = reference.path_length(robot)
        clock = time.perf_counter()
        ref = reference.search(robot, movers, horizon=HORIZON_NOMINALS * length / robot.speed,
                               desired=desired)
        ref_s = time.perf_counter() - clock
        for profile in PROFILES:
            row = {"seed": n, "robot": robot.name, "profile": profile, "desired": desired,
                   "ref_earliest": ref.earliest, "ref_on_time_error": ref.on_time_error(desired),
                   "ref_s": ref_s}
            for objective in ("earliest", "on_time"):
                result = plan(scenario, profile=profile, objective=objective).plan
                obj = result.object(robot.name)
                feasible = obj.status in (Status.PLANNED, Status.UNCHANGED)
                row[f"{objective}_status"] = obj.status.value
                row[f"{objective}_arrival"] = obj.arrival if feasible else math.nan
                row[f"{objective}_profile_s"] = result.timings.get("profile_s", math.nan)
                row[f"{objective}_leg_profile_ms"] = tuple(
                    round(1e3 * leg.profile_s, 3) for o in result.objects
                    for leg in o.leg_grids if leg.profile_s is not None)
            rows.append(row)
        if progress:
            progress(f"seed {n}: reference {ref_s:.1f} s")
    table = pd.DataFrame(rows)
    table["earliest_ratio"] = table["earliest_arrival"] / table["ref_earliest"]
    table["on_time_excess"] = ((table["on_time_arrival"] - table["desired"]).abs()
                               - table["ref_on_time_error"])
    return table


def summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per profile: the issue's targets and the distributions behind them."""
    out = []
    for profile, rows in table.groupby("profile", sort=False):
        found = rows["ref_earliest"].map(math.isfinite)
        n = int(found.sum())
        ratio = rows.loc[found, "earliest_ratio"]
        excess = rows.loc[found, "on_time_excess"]
        false_inf = int(((rows["earliest_status"] == "infeasible")
                         | (rows["on_time_status"] == "infeasible"))[found].sum())
        out.append({
            "profile": profile, "robots": n,
            "earliest_within_2%": f"{100 * (ratio <= 1 + EARLIEST_RTOL).sum() / n:.0f}%",
            "earliest_ratio_median": round(float(ratio.median()), 4),
            "earliest_ratio_worst": round(float(ratio.max()), 4),
            "on_time_within_0.1s": f"{100 * (excess <= ON_TIME_ATOL).sum() / n:.0f}%",
            "on_time_excess_median_s": round(float(excess.median()), 3),
            "on_time_excess_worst_s": round(float(excess.max()), 3),
            "false_infeasible": false_inf,
            "profile_ms_median": round(1e3 * float(pd.concat(
                [rows["earliest_profile_s"], rows["on_time_profile_s"]]).median()), 1),
            **_per_leg(rows),
        })
    return pd.DataFrame(out)


def _per_leg(rows: pd.DataFrame) -> dict[str, str]:
    """The profile stage's milliseconds per leg: median (quartiles) per objective."""
    out = {}
    for objective in ("earliest", "on_time"):
        ms = pd.Series([t for legs in rows[f"{objective}_leg_profile_ms"] for t in legs],
                       dtype=float)
        out[f"{objective}_ms_per_leg"] = (f"{ms.median():.0f} ({ms.quantile(0.25):.0f}-"
                                          f"{ms.quantile(0.75):.0f})" if ms.size else "-")
    return out
