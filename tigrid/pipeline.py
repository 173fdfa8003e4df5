"""The one orchestration: plan (or load a plan file), verify, measure; a typed result.

:func:`run` is what the CLI (``plan``, ``verify``, ``report``) and the Python API call.
It returns a frozen :class:`Run` that holds everything a report shows: the scenario, the
plan, the legs the planner solved (STG, T, traced path), the whole-path STG of objects it
solved none for, the verification result, the nominal conflicts, solver agreement per
leg and the timings. Renderers (``tigrid.report``) are functions of a :class:`Run`.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from tigrid.check.conflicts import Conflict, nominal_conflicts
from tigrid.check.verify import (
    Violation,
    avoided_crowds,
    encounters,
    object_motion,
    plan_motions,
    verify_plan,
)
from tigrid.errors import PlanFileError
from tigrid.model.geometry import Motion, desired_arrival, path_of
from tigrid.model.plan import Plan, load_plan
from tigrid.model.scenario import ObjectSpec, Scenario
from tigrid.planning.planner import STAGES, Leg, Planned, plan
from tigrid.planning.stg import STG, build_stg, object_grid
from tigrid.tolerances import SAME_PLAN_RTOL, SAME_POINT

__all__ = ["STAGE_LABELS", "Agreement", "Closest", "Difference", "Run", "SubtaskArrival",
           "checked_objects", "closest_approaches", "compare_plans", "load_plan_for",
           "ordered_stages", "run", "solver_agreement", "subtask_arrivals", "whole_path_stg"]

# What each planner stage is called on tables; ``STAGES`` is their order.
STAGE_LABELS = {"warmup_s": "warm-up (not in total)", "stg_s": "STG", "solve_s": "Eikonal solve",
                "trace_s": "trace", "profile_s": "profile", "verify_s": "verify",
                "total_s": "total"}


@dataclass(frozen=True)
class Difference:
    """How a plan's object differs from a fresh plan's (``what`` is empty when it does not).

    Lengths in the scenario's length unit, times in seconds.
    """

    object: str
    what: str
    max_ds: float
    d_arrival: float
    max_dv: float

    @property
    def changed(self) -> bool:
        return bool(self.what)


@dataclass(frozen=True)
class Agreement:
    """One leg's arrival-time field solved by both solvers (same speed, same source).

    ``*_s``: the timed second call; ``*_first_s``: the first (allocation and compilation).
    ``max_diff``: max |T_relax - T_fmm| over the cells both find finite (NaN if none).
    """

    object: str
    leg: int
    shape: tuple[int, int]
    relax_s: float
    fmm_s: float
    relax_first_s: float
    fmm_first_s: float
    relax_sweeps: int
    fmm_pops: int
    finite_cells: int
    same_finite_cells: bool
    max_diff: float


@dataclass(frozen=True)
class Closest:
    """A controllable object's closest approach: clearance ``d - (R_i + R_j)`` to ``other``
    at time ``t``, the object then at ``(x, y)`` and the other at ``(other_x, other_y)``."""

    object: str
    other: str
    clearance: float
    t: float
    x: float
    y: float
    other_x: float
    other_y: float


@dataclass(frozen=True)
class SubtaskArrival:
    """Subtask ``index`` of ``count`` of an object: it ends at ``s_end`` (length units),
    is desired there at ``desired`` and reached at ``actual`` (seconds; NaN: never)."""

    object: str
    index: int
    count: int
    s_end: float
    desired: float
    actual: float


@dataclass(frozen=True, eq=False)
class Run:
    """Everything one orchestration produced.

    Attributes
    ----------
    scenario : Scenario
    plan : Plan
        The plan shown: the fresh one, or the one read from ``plan_file``.
    legs : mapping of str to tuple of Leg
        The legs of the plan made here (the fresh plan, or ``reference`` for a plan file),
        per controllable object.
    whole_path : mapping of str to STG
        For each controllable object without legs: its whole-path STG among the plan's
        motions of what it must avoid (only when ``details``).
    violations : tuple of Violation or None
        The verification of ``plan``; None when not verified.
    conflicts : tuple of Conflict
        Nominal conflicts (only when ``details``).
    closest : mapping of str to Closest
        Per controllable object, its closest approach in ``plan`` (only when ``details``).
    subtasks : tuple of SubtaskArrival
        Per controllable object and subtask, desired and actual arrival (only when
        ``details``).
    agreement : tuple of Agreement
        Both solvers on each leg of ``legs`` (only when ``details``).
    timings : mapping of str to float
        Seconds per orchestration stage, in pipeline order (``plan_s``, ``verify_s``,
        ``agreement_s``); the planner's own stages are in ``plan.timings`` (or
        ``reference.timings``).
    plan_file : str or None
        Where ``plan`` was read from.
    reference : Plan or None
        The fresh plan made for a plan file, with the file's settings.
    differences : mapping of str to Difference
        Per object, how ``plan`` differs from ``reference`` (empty without a reference).
    """

    scenario: Scenario
    plan: Plan
    legs: Mapping[str, tuple[Leg, ...]]
    violations: tuple[Violation, ...] | None
    timings: Mapping[str, float]
    whole_path: Mapping[str, STG] = field(default_factory=dict)
    conflicts: tuple[Conflict, ...] = ()
    closest: Mapping[str, Closest] = field(default_factory=dict)
    subtasks: tuple[SubtaskArrival, ...] = ()
    agreement: tuple[Agreement, ...] = ()
    plan_file: str | None = None
    reference: Plan | None = None
    differences: Mapping[str, Difference] = field(default_factory=dict)

    @property
    def from_file(self) -> bool:
        return self.plan_file is not None

    @property
    def background(self) -> Plan:
        """The plan whose legs are drawn: the fresh one."""
        return self.reference if self.reference is not None else self.plan


def run(scenario: Scenario, *, solver: str | None = None, objective: str | None = None,
        regions: str | None = None, ds: float | None = None, profile: str | None = None,
        plan_file: str | os.PathLike | None = None, replan: bool = True,
        verify: bool = True, details: bool = True, processes: int = 1) -> Run:
    """Plan ``scenario`` (or load ``plan_file``), verify the plan and measure it.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario.
    solver, objective, regions, ds, profile
        Override the scenario's ``[planning]`` values (a fresh plan only; a plan file's
        fresh reference uses the file's settings).
    plan_file : path, optional
        Show this plan file instead of planning; it must be for ``scenario``.
    replan : bool
        With ``plan_file``: plan afresh too (the report's background and differences).
    verify : bool
        Verify the shown plan in continuous time.
    details : bool
        Everything a report draws besides: whole-path STGs, nominal conflicts, closest
        approaches and solver agreement on every leg; without it a fresh plan keeps no
        legs (a plan file's fresh reference still does).
    processes : int
        Plan (a fresh plan, or a plan file's fresh reference) in this many worker
        processes where the objects allow it (see :func:`tigrid.planning.planner.plan`).
    """
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    reference = None
    legs: Mapping[str, tuple[Leg, ...]] = {}
    if plan_file is None:
        planned = plan(scenario, solver=solver, objective=objective, regions=regions, ds=ds,
                       profile=profile, processes=processes, keep_legs=details)
        shown, legs = planned.plan, planned.legs
        timings["plan_s"] = time.perf_counter() - clock
    else:
        plan_file = str(plan_file)
        shown = load_plan_for(plan_file, scenario)
        timings["load_s"] = time.perf_counter() - clock
        if replan:
            clock = time.perf_counter()
            planned = _replan(scenario, shown, processes)
            reference, legs = planned.plan, planned.legs
            timings["plan_s"] = time.perf_counter() - clock

    violations = None
    if verify:
        clock = time.perf_counter()
        violations = tuple(verify_plan(scenario, shown))
        timings["verify_s"] = time.perf_counter() - clock

    differences = compare_plans(scenario, shown, reference) if reference is not None else {}
    if not details:
        return Run(scenario, shown, legs, violations, timings, plan_file=plan_file,
                   reference=reference, differences=differences)

    clock = time.perf_counter()
    motions = plan_motions(scenario, shown)
    whole_path = {spec.name: whole_path_stg(scenario, spec, shown, motions)
                  for spec in scenario.controllable() if not legs.get(spec.name)}
    conflicts = tuple(nominal_conflicts(scenario))
    closest = closest_approaches(scenario, shown, motions)
    subtasks = subtask_arrivals(scenario, shown)
    timings["details_s"] = time.perf_counter() - clock
    clock = time.perf_counter()
    agreement = solver_agreement(legs)
    timings["agreement_s"] = time.perf_counter() - clock
    return Run(scenario, shown, legs, violations, timings, whole_path, conflicts, closest,
               subtasks, agreement, plan_file, reference, differences)


def ordered_stages(timings: Mapping[str, float]) -> dict[str, float]:
    """The planner's stage timings in pipeline order, unknown keys (a newer file) last."""
    known = [key for key in STAGES if key in timings]
    return {key: timings[key] for key in known + [k for k in timings if k not in STAGES]}


def load_plan_for(path: str | os.PathLike, scenario: Scenario) -> Plan:
    """Read a plan file, refusing one made for another scenario or missing an object."""
    source = str(path)
    loaded = load_plan(path)
    if loaded.scenario != scenario.name:
        raise PlanFileError(f"{source}: key 'scenario': the plan is for {loaded.scenario!r}, "
                            f"not {scenario.name!r} ({scenario.source})")
    if loaded.units != scenario.units:
        raise PlanFileError(f"{source}: key 'units': the plan's lengths are in "
                            f"{loaded.units.length}, {scenario.source}'s in "
                            f"{scenario.units.length}")
    names = {obj.name for obj in loaded.objects}
    missing = [spec.name for spec in scenario.objects if spec.name not in names]
    if missing:
        raise PlanFileError(f"{source}: no entry for object '{missing[0]}' of "
                            f"{scenario.source}")
    return loaded


def _replan(scenario: Scenario, shown: Plan, processes: int = 1) -> Planned:
    """Plan ``scenario`` afresh with the settings ``shown`` was made with."""
    used = shown.settings or scenario.planning
    return plan(scenario, processes=processes,
                **{key: getattr(used, key) for key in used.OVERRIDABLE})


def compare_plans(scenario: Scenario, shown: Plan, reference: Plan) -> dict[str, Difference]:
    """Per object of ``scenario``: whether ``shown`` differs from ``reference``, and how.

    Samples are compared as motions (s at the union of both sample times), so a plan
    resampled at another ``sample_dt`` but describing the same motion is unchanged.
    """
    after_goal = scenario.planning.after_goal
    out = {}
    for spec in scenario.objects:
        obj, ref = shown.object(spec.name), reference.object(spec.name)
        t = np.union1d(obj.samples.t, ref.samples.t)
        s_a = object_motion(spec, obj.samples, after_goal).s(t)
        s_b = object_motion(spec, ref.samples, after_goal).s(t)
        max_ds = float(np.max(np.abs(s_a - s_b)))
        scale = max(float(np.max(np.abs(ref.samples.s))), 1.0)
        d_arrival = obj.arrival - ref.arrival
        what = []
        if obj.status != ref.status:
            what.append(f"status {ref.status} -> {obj.status}")
        if max_ds > SAME_PLAN_RTOL * scale:
            what.append(f"s differs by up to {max_ds:.4g}")
        if abs(d_arrival) > SAME_PLAN_RTOL * max(abs(ref.arrival), 1.0):
            what.append(f"arrival {d_arrival:+.4g} s")
        v_diff = float(np.max(np.abs(np.interp(t, obj.samples.t, obj.samples.v)
                                     - np.interp(t, ref.samples.t, ref.samples.v))))
        if v_diff > SAME_PLAN_RTOL * max(float(np.max(np.abs(ref.samples.v))), 1.0):
            what.append(f"v differs by up to {v_diff:.4g}")
        out[obj.name] = Difference(obj.name, "; ".join(what), max_ds, d_arrival, v_diff)
    return out


def whole_path_stg(scenario: Scenario, spec: ObjectSpec, shown: Plan,
                   motions: Mapping[str, Motion] | None = None) -> STG:
    """The whole-path STG of ``spec`` among ``shown``'s motions of what it must avoid, at
    the resolution the plan records for it (else the settings' one). ``motions``:
    :func:`tigrid.check.verify.plan_motions` of ``shown``, when the caller has them already."""
    settings = shown.settings or scenario.planning
    motions = plan_motions(scenario, shown) if motions is None else motions
    obstacles = [motions[o.name] for o in scenario.avoided_by(spec)]
    grid = shown.object(spec.name).grid or object_grid(settings, spec, obstacles)
    return build_stg(path_of(spec), spec.radius, spec.speed, spec.v_min, spec.v_max, obstacles,
                     t0=spec.start_time, horizon=grid.horizon, ds=grid.ds,
                     regions=settings.regions)


def closest_approaches(scenario: Scenario, shown: Plan,
                       motions: Mapping[str, Motion] | None = None) -> dict[str, Closest]:
    """Per controllable object, where in ``shown`` it comes closest to what it avoids.

    The verifier's encounters (:func:`tigrid.check.verify.encounters`, through the broad
    phase: the exact minimum clearance, the pairs that cannot reach it left out): the
    clearance is the smallest sampled one, sharpened around its minimum. Of pairs at the
    same clearance, one is named. ``motions``: :func:`tigrid.check.verify.plan_motions`
    of ``shown``, when the caller has them already.
    """
    step = scenario.planning.sample_dt
    motions = plan_motions(scenario, shown) if motions is None else motions
    out = {}
    for spec, others in avoided_crowds(scenario, motions):
        me = motions[spec.name]
        found, clearance = encounters(me, others, step)
        if not np.isfinite(clearance):
            continue
        k = next(k for k, hit in enumerate(found) if hit.clearance == clearance)
        hit, other = found[k], others[k].name
        (x, y), (ox, oy) = (motion.position(np.array(hit.t))
                            for motion in (me, motions[other]))
        out[spec.name] = Closest(spec.name, other, float(hit.clearance), float(hit.t),
                                 float(x), float(y), float(ox), float(oy))
    return out


def subtask_arrivals(scenario: Scenario, shown: Plan) -> tuple[SubtaskArrival, ...]:
    """Per controllable object, each subtask's desired arrival and when ``shown`` gets
    there (the first time s reaches the subtask's end, between samples linearly)."""
    rows = []
    for spec in scenario.controllable():
        path = path_of(spec)
        ends = [(s_end, arrive) for s_end, arrive in path.subtasks
                if s_end < path.length - SAME_POINT]
        ends.append((path.length, desired_arrival(spec)))
        samples = shown.object(spec.name).samples
        for n, (s_end, desired) in enumerate(ends):
            k = int(np.searchsorted(samples.s, s_end - SAME_POINT))
            if k >= len(samples):
                actual = math.nan
            elif k == 0:
                actual = float(samples.t[0])
            else:
                s0, s1 = samples.s[k - 1], samples.s[k]
                w = (s_end - s0) / (s1 - s0) if s1 > s0 else 1.0
                actual = float(samples.t[k - 1] + min(max(w, 0.0), 1.0)
                               * (samples.t[k] - samples.t[k - 1]))
            rows.append(SubtaskArrival(spec.name, n + 1, len(ends), float(s_end),
                                       float(desired), actual))
    return tuple(rows)


def solver_agreement(legs: Mapping[str, tuple[Leg, ...]]) -> tuple[Agreement, ...]:
    """Solve each leg's STG with both solvers and compare the fields.

    The speed and the source are the ones the planner gave the solver for that leg. Each
    solver runs twice per leg: the first call (field allocation for the shape, kernel
    compilation) and the timed second one are reported apart.
    """
    from tigrid.planning.eikonal import solve

    rows = []
    for name, object_legs in legs.items():
        for n, leg in enumerate(object_legs):
            if not leg.speed.any():
                continue
            fields, seconds, first, iterations = {}, {}, {}, {}
            for solver in ("relax", "fmm"):
                clock = time.perf_counter()
                solve(leg.speed, leg.source, leg.stg.spacing, solver=solver)
                first[solver] = time.perf_counter() - clock
                fields[solver], info = solve(leg.speed, leg.source, leg.stg.spacing,
                                             solver=solver, return_info=True)
                seconds[solver], iterations[solver] = float(info["seconds"]), info["iterations"]
            Tr, Tf = fields["relax"], fields["fmm"]
            both = np.isfinite(Tr) & np.isfinite(Tf)
            rows.append(Agreement(
                object=name, leg=n + 1, shape=tuple(leg.T.shape),
                relax_s=seconds["relax"], fmm_s=seconds["fmm"],
                relax_first_s=first["relax"], fmm_first_s=first["fmm"],
                relax_sweeps=int(iterations["relax"]), fmm_pops=int(iterations["fmm"]),
                finite_cells=int(both.sum()),
                same_finite_cells=bool(np.array_equal(np.isfinite(Tr), np.isfinite(Tf))),
                max_diff=float(np.max(np.abs(Tr[both] - Tf[both]))) if both.any() else math.nan))
    return tuple(rows)


def checked_objects(result: Run) -> int:
    """How many controllable objects of the shown plan verification checked (all of them,
    whatever their status)."""
    return sum(obj.controllable for obj in result.plan.objects)
