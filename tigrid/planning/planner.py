"""Speed planning: every controllable object, by priority, gets a verified speed profile.

Per object (Sects. 3-4 of the paper): its STG against everything it must avoid
(uncontrolled objects at their nominal motion, higher priorities at their planned one),
cone reachability (``planning.reach``), the Eikonal front from the goal
(``planning.eikonal``), the backward trace (``planning.trace``), the speed profile and the
continuous-time check against the exact geometry (``check.verify``). The profile is
``optimal`` (default: a piecewise-jerk QP inside the corridor of the traced path,
``planning.corridor`` and ``planning.optimal``) or ``paper`` (the paper's tracker,
``planning.profile``). A result that fails the check is never reported: the planner tries
the other homotopy (the front from another goal cell), then a front that keeps away from
the regions, a gentler profile and a finer grid, and otherwise reports the object
infeasible with the reason.

Objects whose planning cannot depend on each other (:func:`_independent`: their routes stay
so far apart that neither can forbid a cell of the other's STG, whatever its motion) are
planned side by side (:class:`_Window`): in priority order, each starts as soon as every
higher priority it depends on is planned, at most :data:`MAX_GROUP` at once. Their profile
stages and checks (numpy, scipy and Clarabel; no Taichi) run on threads as soon as they are
asked for, beside each other and beside the planning thread's grids (what overlaps is
what leaves the GIL: Clarabel's solves, not its set-ups, and the work inside Taichi's
parallel kernels, whose launches keep the GIL), and their Eikonal fronts are solved together
(:func:`tigrid.planning.eikonal.solve_many`) once nothing else can go on, so that the
parallel relaxation has work for every thread. Their plans are the ones planning them one
after the other gives.

Since only that much overlaps within one process, ``processes`` > 1 plans a fleet in
worker processes instead (:func:`_parts`, :func:`_plan_parts`): the objects are cut into
groups that no dependence links, dealt whole to the parts, and each part is planned as
above in its own process (one Taichi thread), the other parts' objects standing in as
mates (:class:`_Window`'s ``only``) whose clearance is taken afterwards. The plans are
the same.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import multiprocessing
import os
import time
from collections import defaultdict, deque
from collections.abc import Callable, Generator, Mapping
from concurrent.futures import (
    FIRST_COMPLETED,
    Future,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

import numpy as np

from tigrid import runtime
from tigrid._version import __version__
from tigrid.check.broad import Crowd
from tigrid.check.verify import check_object, encounters, object_motion
from tigrid.errors import PlanningError, ScenarioError, WorkerError
from tigrid.model.geometry import Motion, Route, desired_arrival, path_of
from tigrid.model.plan import LegGrid, ObjectPlan, Plan, Samples, Status
from tigrid.model.scenario import (
    AfterGoal,
    Objective,
    ObjectSpec,
    Regions,
    Scenario,
    Solver,
    check_profile,
)
from tigrid.model.settings import DEFAULT_CELLS, ProfileKind, Settings
from tigrid.planning import budget, eikonal, reach
from tigrid.planning.corridor import Corridor, corridor
from tigrid.planning.optimal import Infeasible, LegQP, Start, Weights, free_path_time
from tigrid.planning.profile import Limits, Profile, constant, crossing, join, samples, track
from tigrid.planning.stg import STG, build_stg, polyline_distances, relevant_many
from tigrid.planning.stg import warm_up as stg_warm_up
from tigrid.planning.trace import trace
from tigrid.planning.trace import warm_up as trace_warm_up
from tigrid.tolerances import NOMINAL_TIME, SAME_POINT

# Objects planned side by side at most: each suspended planner holds its grids (about 15 MB
# on a fleet lane) until its fronts are solved. Measured on dense lane fleets, 32 against
# 16: the 32-robot one 1-19% faster (its robots all start at once, so its fronts come in
# fewer, fuller batches), the 64- and 128-robot ones within the noise, peak memory of the
# 64-robot plan 712 MB against 699 MB.
MAX_GROUP = 32
# How long a plan waits for its worker processes to start (_Workers), seconds.
_WORKER_START_S = 60.0
# The planner's timings, in pipeline order (the plan file's ``timings`` keep it).
STAGES = ("warmup_s", "stg_s", "solve_s", "trace_s", "profile_s", "verify_s", "total_s")
# Retry schedule: (ds divisor, slow-down cells, preview divisor). The first attempt is the
# paper's method as it stands; the later ones keep the speed path further from the regions
# (fast marching square: the front slows down near them) and track it more tightly.
_ATTEMPTS = ((1, 0, 1), (1, 0, 4), (1, 4, 2), (1, 4, 8), (1, 10, 4), (2, 8, 4), (2, 16, 8))
# The optimal profile needs no preview; its attempts are the homotopy the objective picks,
# the other one (the front from the other end of the reachable goal cells), the one of the
# goal cell nearest the free-path optimum's arrival (the lattice cannot express every
# speed, so its earliest cell can pass obstacles on a side no a_max-limited motion can),
# then fronts that keep away from the regions and finer grids: (ds divisor, slow-down
# cells, goal cell).
_OPTIMAL_ATTEMPTS = ((1, 0, "objective"), (1, 0, "other"), (1, 0, "free"), (1, 4, "objective"),
                     (1, 10, "objective"), (2, 0, "objective"), (2, 0, "other"),
                     (2, 16, "objective"))


@dataclass(frozen=True, eq=False)
class Leg:
    """One subtask of a controllable object, as the planner solved it.

    Attributes
    ----------
    stg : STG
        The leg's space/time graph.
    T : ndarray, shape ``stg.shape``
        Arrival time of the front started at the goal, in normalised length units;
        ``inf`` outside the cone-reachable domain.
    speed_path : ndarray, shape (n, 2)
        The traced speed path, columns ``(s, t)`` in real units.
    source : tuple of int or ndarray of bool
        The front's source: the goal cell ``(k, m)`` or a mask of goal cells.
    solver : str
        The Eikonal solver that produced ``T``.
    speed : ndarray, shape ``stg.shape``
        The front's speed the solver was given: 0 outside the domain, at most 1 inside.
    grid : LegGrid
        What the plan file records of the leg's grid.
    corridor : Corridor or None
        The free runs around the traced path that the optimal profile moved in (None for
        the paper's profile).
    """

    stg: STG
    T: np.ndarray
    speed_path: np.ndarray
    source: tuple[int, int] | np.ndarray
    solver: str
    speed: np.ndarray
    grid: LegGrid
    corridor: Corridor | None = None


@dataclass(frozen=True, eq=False)
class Planned:
    """What :func:`plan` returns: the plan file's model and, beside it, the solved legs.

    Attributes
    ----------
    plan : Plan
        What the plan file holds.
    legs : mapping of str to tuple of Leg
        Per controllable object, the legs of its accepted attempt, one per subtask; empty
        for an object kept at its nominal speed (unchanged or infeasible). No entries at
        all when :func:`plan` was asked not to keep them.
    worker_cpu_s : float
        The CPU seconds the worker processes spent planning their parts (``processes``;
        0 when it was planned in this process): what this process's own CPU time leaves
        out, but for the workers' start and their hand-off of scenario and plans.
    """

    plan: Plan
    legs: Mapping[str, tuple[Leg, ...]]
    worker_cpu_s: float = 0.0


@dataclass(frozen=True)
class _Checked:
    """A profile's plan-file samples, its min clearance and what is wrong with it (or None)."""

    samples: Samples
    clearance: float
    problem: str | None


class _Blocked(Exception):
    """An attempt that cannot succeed; the message is the reason a user reads."""


# What a planner yields when it needs a front: the arguments of eikonal.solve (speed,
# source, spacing); it is sent the arrival-time field back.
_Front = tuple


@dataclass(frozen=True, eq=False)
class _Work:
    """What a planner yields for a leg's profile stage or a check: ``run()`` computes it.
    It is sent back ``(value, error, seconds)``: what ``run`` returned (None if it raised),
    the exception it raised (None if none) and the seconds it took.

    :func:`_plan_together` runs the work of robots planned side by side on threads, beside
    each other and beside the planning thread: it is numpy, scipy and Clarabel (which
    leaves the GIL while it solves, though not while it sets a problem up), never Taichi,
    whose kernels run on the thread that plans (and keep the GIL while they run).
    ``short`` work (a check: numpy under the GIL) runs on the planning thread when no
    other work is running, and so does any work of a planner planning alone: a thread
    would add its hand-off and the GIL's switching, with nothing to overlap it with.
    """

    run: Callable[[], Any]
    short: bool = False


_Planning = Generator[_Front | _Work, Any, tuple[ObjectPlan, tuple["Leg", ...]]]


def plan(scenario: Scenario, *, solver: str | Solver | None = None,
         objective: str | Objective | None = None, regions: str | Regions | None = None,
         ds: float | None = None, horizon: float | None = None,
         profile: str | ProfileKind | None = None, max_cells: float | None = None,
         broad_phase: bool = True, processes: int = 1, keep_legs: bool = True) -> Planned:
    """Plan every controllable object of ``scenario``, in priority order.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario.
    solver, objective, regions, ds, horizon, profile, max_cells
        Override the scenario's ``[planning]`` values (:meth:`Settings.override`; a bad
        value raises ScenarioError). Grids and sample arrays beyond ``max_cells`` are
        refused before any work (:mod:`tigrid.planning.budget`).
    broad_phase : bool
        Skip the pairs and times that cannot conflict (:mod:`tigrid.check.broad`) in the
        STGs and the checks; False is the brute-force reference, with the same plan.
    processes : int
        Plan in this many worker processes (each with one Taichi thread; see
        :func:`_parts`) when the controllable objects fall into groups that cannot depend
        on each other (with the broad phase only); 1 (or a single group): in this
        process. The plan is the same either way.
    keep_legs : bool
        Return each object's legs (STGs and fronts, for the report); False returns none,
        which saves sending them back from the worker processes.

    Returns
    -------
    Planned
        The plan (one entry per scenario object, in scenario order; ``settings`` as used;
        ``timings`` in seconds (``warmup_s``: Taichi's start-up, the JIT compilation of
        the trace, reachability, STG and solver kernels (once per process and variant),
        kept apart from the planning stages and from ``total_s``; ``profile_s`` and
        ``verify_s`` add up the wall time of each robot's profile stages and checks, which
        robots planned side by side run at once), each object's legs and the CPU time
        of the worker processes.
    """
    settings = scenario.planning.override(f"{scenario.source} (override)", solver=solver,
                                          objective=objective, regions=regions, ds=ds,
                                          horizon=horizon, profile=profile,
                                          max_cells=max_cells)
    check_profile(scenario.objects, settings, f"{scenario.source} (override)")
    _check_sizes(scenario, settings)
    timings: dict[str, float] = defaultdict(float, dict.fromkeys(STAGES, 0.0))
    clock = time.perf_counter()
    _warm_up()
    timings["warmup_s"] = time.perf_counter() - clock
    parts = _parts(scenario, settings, processes) if broad_phase and processes > 1 else []
    if len(parts) > 1:
        planned, legs, worker_cpu_s = _plan_parts(scenario, settings, parts, processes,
                                                  timings, keep_legs)
    else:
        planned, legs = _plan_window(scenario, settings, timings, broad_phase)
        worker_cpu_s = 0.0
    if not keep_legs:
        legs = {}
    objects = [planned.get(obj.name) or _uncontrolled(scenario, obj) for obj in scenario.objects]
    timings["total_s"] = time.perf_counter() - clock - timings["warmup_s"]
    result = Plan(scenario.name, __version__, settings, objects,
                  {key: round(value, 6) for key, value in timings.items()}, runtime.settings(),
                  scenario.units)
    return Planned(result, legs, worker_cpu_s)


def _warm_up() -> None:
    """Taichi's start and the planning kernels' compilation (or offline-cache load)."""
    runtime.ensure_init()
    trace_warm_up()
    reach.warm_up()
    stg_warm_up()


def _plan_window(scenario: Scenario, settings: Settings, timings: dict[str, float],
                 broad_phase: bool, only: frozenset[str] | None = None
                 ) -> tuple[dict[str, ObjectPlan], dict[str, tuple[Leg, ...]]]:
    """The plans and legs of the controllable objects (``only`` these: see
    :class:`_Window`), planned in this process, side by side on Taichi's threads."""
    window = _Window(scenario, settings, timings, broad_phase, only)
    threads = runtime.settings()["threads"] if broad_phase and len(window.order) > 1 else 1
    _plan_together(window.admit(), settings, timings, threads=threads, done=window.done)
    return window.finish()


class _Window:
    """Which controllable objects are planned, and when: in priority order, each as soon as
    every higher priority it is not :func:`_independent` of (all of them without the broad
    phase) is planned, at most :data:`MAX_GROUP` at once.

    A higher priority still being planned when an object starts (its *mate*) stands in at
    its nominal motion, which changes nothing of the object's STG, and the clearance to its
    plan is measured once both are planned (:func:`_with_mates`). Which higher priorities
    are mates depends on the threads' timing; the plans do not.

    ``only``: plan just these objects (a part, :func:`_plan_part`); the other controllable
    objects, which none of these depends on, stand in at their nominal motion as mates
    that this window never plans: their clearances are the caller's to measure.
    """

    def __init__(self, scenario: Scenario, settings: Settings, timings: dict[str, float],
                 broad_phase: bool, only: frozenset[str] | None = None):
        self.scenario, self.settings, self.timings = scenario, settings, timings
        self.broad_phase = broad_phase
        self.order = tuple(o for o in scenario.controllable() if only is None or o.name in only)
        self.elsewhere = frozenset(o.name for o in scenario.controllable()
                                   if only is not None and o.name not in only)
        # Each object's motion is built once: nominal until it is planned, then its plan's.
        self.motions = {o.name: _motion_of(scenario, o, None) for o in scenario.objects}
        self.results: dict[str, tuple[ObjectPlan, tuple[Leg, ...]]] = {}
        self.mates: dict[str, list[str]] = {}
        self.started = 0
        self.planning: list[ObjectSpec] = []  # started, not planned yet, in priority order

    def admit(self) -> list[_ObjectPlanner]:
        """The planners of the objects that may start now."""
        planners = []
        while self.started < len(self.order) and len(self.planning) < MAX_GROUP:
            obj = self.order[self.started]
            if self.planning and not (self.broad_phase and _independent(
                    self.scenario, self.settings, obj, self.planning).all()):
                break
            self.mates[obj.name] = [o.name for o in self.planning]
            avoided = self.scenario.avoided_by(obj)
            planners.append(_ObjectPlanner(
                self.scenario, obj, [self.motions[o.name] for o in avoided], self.settings,
                self.timings, self.broad_phase,
                checked=[k for k, o in enumerate(avoided)
                         if o.name not in self.mates[obj.name] and o.name not in self.elsewhere]))
            self.planning.append(obj)
            self.started += 1
        return planners

    def done(self, k: int, result: tuple[ObjectPlan, tuple[Leg, ...]]) -> list[_ObjectPlanner]:
        """Take the plan of the ``k``-th object admitted; the planners that may start now."""
        obj = self.order[k]
        self.results[obj.name] = result
        self.motions[obj.name] = _motion_of(self.scenario, obj, result[0])
        self.planning.remove(obj)
        return self.admit()

    def finish(self) -> tuple[dict[str, ObjectPlan], dict[str, tuple[Leg, ...]]]:
        """Every object's plan, with the clearance to its mates' plans, and its legs."""
        planned, legs = {}, {}
        for obj in self.order:
            result, legs[obj.name] = self.results[obj.name]
            mates = [self.motions[name] for name in self.mates[obj.name]]
            if mates:
                result = _with_mates(obj, result, self.motions[obj.name], mates,
                                     self.settings, self.timings, self.broad_phase)
            planned[obj.name] = result
        return planned, legs


def _independent(scenario: Scenario, settings: Settings, obj: ObjectSpec,
                 others: list[ObjectSpec]) -> np.ndarray:
    """Per one of ``others`` (higher priorities), whether its motion, whatever it is, can
    change nothing of ``obj``'s planning but its clearance to it.

    So it is when both routes are lines, the exact regions are asked for, the routes'
    distance exceeds ``R_i + R_j + ds + v_max_j dt`` (twice what any cell of ``obj``'s
    STGs, a finer retry's too, grows the radii by: no cell is forbidden by the other, nor
    any motion near it, so the checks only ever find it clear) and it does not count for
    the default horizon (:func:`tigrid.planning.stg.relevant_many`). False when in doubt.
    """
    out = np.zeros(len(others), dtype=bool)
    path = path_of(obj)
    routes = [path_of(other) for other in others]
    if (settings.regions is not Regions.EXACT or path.vertices is None
            or any(route.vertices is None for route in routes)):
        return out
    ds = settings.ds or path.length / DEFAULT_CELLS
    reach = np.array([obj.radius + other.radius + ds + other.v_max * ds / obj.speed
                      for other in others])
    apart = polyline_distances(path.vertices, [route.vertices for route in routes]) > reach
    nominal = [_motion_of(scenario, other, None) for other in others]
    return apart & ~relevant_many(obj, nominal)


def _parts(scenario: Scenario, settings: Settings, processes: int) -> list[list[str]]:
    """The controllable objects cut into at most ``processes`` parts, no object of which
    depends on an object of another part (:func:`_independent`): the groups of objects
    linked by dependence, whole, each to the part with the fewest objects so far (largest
    group first). Names in priority order; parts without objects are left out."""
    order = scenario.controllable()
    group = list(range(len(order)))  # union-find over the dependence links

    def root(k: int) -> int:
        while group[k] != k:
            group[k] = group[group[k]]
            k = group[k]
        return k

    for k in range(1, len(order)):
        for j in np.flatnonzero(~_independent(scenario, settings, order[k], list(order[:k]))):
            group[root(int(j))] = root(k)
    members: dict[int, list[int]] = defaultdict(list)
    for k in range(len(order)):
        members[root(k)].append(k)
    parts: list[list[int]] = [[] for _ in range(processes)]
    for ks in sorted(members.values(), key=len, reverse=True):
        min(parts, key=len).extend(ks)
    return [[order[k].name for k in sorted(ks)] for ks in parts if ks]


class _Workers:
    """The worker processes that plan parts (:func:`_plan_parts`): started (spawned, so
    that no Taichi thread is forked) on the first plan that needs them and kept for the
    process's later plans, like Taichi's own start."""

    pool: ProcessPoolExecutor | None = None
    size = 0

    @classmethod
    def get(cls, processes: int, timings: dict[str, float]) -> ProcessPoolExecutor:
        """The pool of ``processes`` workers, each started and with Taichi initialised
        (the start counted in ``warmup_s``)."""
        if cls.pool is not None and cls.size == processes:
            return cls.pool
        clock = time.perf_counter()
        cls.discard()
        cls.pool = ProcessPoolExecutor(processes,
                                       mp_context=multiprocessing.get_context("spawn"),
                                       initializer=_start_worker,
                                       initargs=(runtime.settings()["arch"],))
        cls.size = processes
        # Every worker starts now (its initializer: Taichi and the kernels), not inside
        # the plan: rounds of short calls, one per worker, until each worker has answered
        # one (a bounded wait; a worker still starting then only delays the plan).
        seen: set[int] = set()
        try:
            while len(seen) < processes and time.perf_counter() - clock < _WORKER_START_S:
                seen |= set(cls.pool.map(_worker_ready, range(processes)))
        except BrokenProcessPool as exc:
            cls.discard()
            raise WorkerError(f"the planning worker processes did not start: {exc}") from None
        timings["warmup_s"] += time.perf_counter() - clock
        return cls.pool

    @classmethod
    def discard(cls) -> None:
        """Stop and forget the pool (its workers may be gone already)."""
        if cls.pool is not None:
            cls.pool.shutdown(wait=False, cancel_futures=True)
        cls.pool, cls.size = None, 0


def _start_worker(arch: str) -> None:
    """A worker process's start: one Taichi thread (the parts run side by side), the
    kernels compiled or loaded from Taichi's offline cache."""
    runtime.configure(arch=arch, threads=1)
    _warm_up()


def _worker_ready(_: int) -> int:
    time.sleep(0.05)  # long enough for a second call to go to another worker
    return os.getpid()


def _plan_part(scenario: Scenario, settings: Settings, names: frozenset[str], keep_legs: bool
               ) -> tuple[dict[str, ObjectPlan], dict[str, tuple[Leg, ...]], dict[str, float],
                          float]:
    """In a worker: plan the objects ``names`` of ``scenario`` (a part) as :func:`plan`
    would, every other controllable object standing in at its nominal motion as a mate
    (:class:`_Window`); their plans, their legs (none unless ``keep_legs``: sending a
    fleet's grids back costs about as much as planning them), the timings and the CPU
    seconds the worker spent."""
    cpu = time.process_time()
    timings: dict[str, float] = defaultdict(float, dict.fromkeys(STAGES, 0.0))
    planned, legs = _plan_window(scenario, settings, timings, True, names)
    return planned, legs if keep_legs else {}, dict(timings), time.process_time() - cpu


def _plan_parts(scenario: Scenario, settings: Settings, parts: list[list[str]],
                processes: int, timings: dict[str, float], keep_legs: bool
                ) -> tuple[dict[str, ObjectPlan], dict[str, tuple[Leg, ...]], float]:
    """Plan each part in a worker process (:func:`_parts`: no object depends on another
    part's; :func:`_plan_part`), then take each object's clearance to the higher
    priorities of the other parts (as to a mate, :func:`_with_mates`). The entries of
    every object, the uncontrolled ones too (sampled here while the workers plan), the
    legs, and the CPU seconds the workers spent.

    The stage timings are the parts' sums; their compilation (``warmup_s``, the largest
    part's: they run at once) joins this plan's. A worker that stops raises
    :class:`WorkerError` and the next plan starts new workers.
    """
    jobs: list[Future] = []
    try:
        for attempt in range(2):  # a pool broken since the last plan is started afresh
            pool = _Workers.get(processes, timings)
            try:
                jobs = [pool.submit(_plan_part, scenario, settings, frozenset(names), keep_legs)
                        for names in parts]
                break
            except BrokenProcessPool:
                _Workers.discard()
                if attempt:
                    raise
        planned = {obj.name: _uncontrolled(scenario, obj) for obj in scenario.objects
                   if not obj.controllable}
        results = [job.result() for job in jobs]
    except BrokenProcessPool as exc:
        _Workers.discard()
        raise WorkerError(f"a planning worker process stopped ({exc}); plan again to start "
                          f"new ones") from None
    except BaseException:
        # A part that is running already cannot be cancelled: its workers go, so that the
        # next plan does not wait behind it.
        if [job for job in jobs if not job.cancel() and not job.done()]:
            _Workers.discard()
        raise
    part_legs: dict[str, tuple[Leg, ...]] = {}
    part_of: dict[str, int] = {}
    compiled = 0.0
    for k, (objects, legs, part_timings, _) in enumerate(results):
        planned |= objects
        part_legs |= legs
        part_of |= dict.fromkeys(objects, k)
        for stage in STAGES:
            if stage not in ("warmup_s", "total_s"):
                timings[stage] += part_timings[stage]
        compiled = max(compiled, part_timings["warmup_s"])
    timings["warmup_s"] += compiled
    order = scenario.controllable()
    motions = {obj.name: _motion_of(scenario, obj, planned[obj.name]) for obj in order}
    for k, obj in enumerate(order):
        mates = [motions[o.name] for o in order[:k] if part_of[o.name] != part_of[obj.name]]
        if mates:
            planned[obj.name] = _with_mates(obj, planned[obj.name], motions[obj.name], mates,
                                            settings, timings, True)
    return (planned, {obj.name: part_legs[obj.name] for obj in order if obj.name in part_legs},
            sum(cpu for *_, cpu in results))


def _plan_together(planners: list[_ObjectPlanner], settings: Settings,
                   timings: dict[str, float], *, threads: int = 1,
                   done: Callable[[int, Any], list[_ObjectPlanner]] | None = None) -> list:
    """Run independent planners side by side: what each returns, in the order they came.

    ``done(k, value)`` is told the value the ``k``-th planner returned and gives the planners
    that may start now (they come after the others, in that order).

    A planner's work (:class:`_Work`: a profile stage, a check) goes to one of ``threads``
    threads as soon as the planner asks for it (but a check runs here unless other work
    runs, and a planner planning alone runs all its work here), and the planner goes on as
    soon as it is done, while this thread advances the others (their grids and reachability:
    Taichi's). Once no work runs and no planner can go on without a front, the fronts asked
    for are solved in one :func:`tigrid.planning.eikonal.solve_many`: every waiting
    planner's next front, whatever the threads' timing. Each planner gets what it would
    alone, in the same order: the plans are the same.
    """
    runs = [planner.run() for planner in planners]
    results: list = [None] * len(runs)
    ready: deque[tuple[int, Any]] = deque((k, None) for k in range(len(runs)))
    fronts: dict[int, _Front] = {}
    running: dict[Future, int] = {}
    live = len(runs)

    def finished(block: bool) -> list[tuple[int, Any]]:
        done = (wait(running, return_when=FIRST_COMPLETED).done if block
                else [future for future in running if future.done()])
        return [(running.pop(future), future.result())
                for future in sorted(done, key=running.__getitem__)]

    with ThreadPoolExecutor(threads) if threads > 1 else contextlib.nullcontext() as pool:
        while ready or fronts or running:
            while ready:
                k, sent = ready.popleft()
                try:
                    need = runs[k].send(sent)
                except StopIteration as stop:
                    results[k] = stop.value
                    live -= 1
                    for planner in done(k, stop.value) if done else ():
                        ready.append((len(runs), None))
                        runs.append(planner.run())
                        results.append(None)
                        live += 1
                    continue
                if not isinstance(need, _Work):
                    fronts[k] = need
                elif pool is None or (not running and (need.short or live == 1)):
                    ready.append((k, _timed(need.run)))
                else:
                    running[pool.submit(_timed, need.run)] = k
                ready.extend(finished(block=False))
            if running:
                ready.extend(finished(block=True))
            elif fronts:
                order = sorted(fronts)
                ready.extend(zip(order, _solve_fronts([fronts.pop(k) for k in order],
                                                      settings, timings), strict=True))
    return results


def _solve_fronts(fronts: list[_Front], settings: Settings,
                  timings: dict[str, float]) -> list[np.ndarray]:
    """The arrival-time fields of ``fronts`` in one :func:`eikonal.solve_many` (on this
    thread: Taichi's), with the compilation of a new kernel variant kept apart in
    ``warmup_s``."""
    if not fronts:
        return []
    solver = settings.solver.value
    timings["warmup_s"] += eikonal.warm_up_many([front[0].shape for front in fronts],
                                                [front[2] for front in fronts], solver)
    clock = time.perf_counter()
    fields = eikonal.solve_many(fronts, solver=solver)
    timings["solve_s"] += time.perf_counter() - clock
    return fields


def _timed(run: Callable[[], Any]) -> tuple[Any, Exception | None, float]:
    """What a :class:`_Work` is sent back."""
    clock = time.perf_counter()
    try:
        return run(), None, time.perf_counter() - clock
    except Exception as exc:  # handed to the planner, which raises it where it asked
        return None, exc, time.perf_counter() - clock


def _with_mates(obj: ObjectSpec, result: ObjectPlan, mine: Motion, mates: list[Motion],
                settings: Settings, timings: dict[str, float],
                broad_phase: bool) -> ObjectPlan:
    """``result`` of an object planned beside higher priorities (its mates, see
    :class:`_Window`), with its clearance to their plans taken into its min clearance;
    ``mine``: the motion of ``result``."""
    clock = time.perf_counter()
    # Only a mate that may come closer than the objects it avoids needs its clearance.
    hits, clearance = encounters(mine, mates, settings.sample_dt, broad_phase=broad_phase,
                                 floor=result.min_clearance)
    timings["verify_s"] += time.perf_counter() - clock
    if not all(hit.safe for hit in hits):
        raise PlanningError(f"internal error: object '{obj.name}' was planned beside "
                            f"objects it can come near")
    return dataclasses.replace(result, min_clearance=min(result.min_clearance, clearance))


def _coast(start: Start, s_end: float) -> Profile:
    """A leg shorter than half a cycle at the start speed: keep the start acceleration
    (no jerk) until ``s_end``; a QP over a sliver of a cycle is ill-conditioned."""
    a = 0.0 if start.a is None else start.a
    tau = crossing(s_end - start.s, start.v, a, np.inf)
    return Profile(np.array([start.t, start.t + tau]), np.array([start.s, s_end]),
                   np.array([start.v, start.v + a * tau]), np.array([a]), start.t + tau,
                   s_end, np.zeros(1))


def _free_optimal_path(stg: STG, start: Start, s_end: float, v_max: float,
                       a_max: float) -> np.ndarray | None:
    """The free-path time-optimal motion from ``start`` (full acceleration to ``v_max``,
    then cruise) as a speed path ``(s, t)``, or None when it touches a forbidden cell."""
    t_ramp = max(v_max - start.v, 0.0) / a_max
    tau = np.arange(0.0, stg.t[-1] - start.t, 0.25 * stg.dt)
    ramp = np.minimum(tau, t_ramp)
    s = start.s + start.v * ramp + 0.5 * a_max * ramp**2 + v_max * (tau - ramp)
    inside = s < s_end
    if inside.all():
        return None
    last = int(np.argmax(~inside))
    s, tau = np.append(s[:last], s_end), np.append(tau[:last], tau[last])
    k, m = stg.index(s, start.t + tau)
    if stg.forbidden[k, m].any():
        return None
    return np.column_stack([s, start.t + tau])


def _check_sizes(scenario: Scenario, settings: Settings) -> None:
    """Every object's grid and samples within the budget, estimated with nominal motions
    (each object is checked again against its actual obstacles before it is planned)."""
    for obj in scenario.uncontrolled():
        budget.check_obstacle(scenario, settings, obj)
    nominal = {o.name: _motion_of(scenario, o, None) for o in scenario.objects}
    for obj in scenario.controllable():
        budget.check_sizes(scenario, settings, obj,
                           [nominal[other.name] for other in scenario.avoided_by(obj)])


def _motion_of(scenario: Scenario, obj: ObjectSpec, result: ObjectPlan | None) -> Motion:
    return object_motion(obj, result.samples if result else None, scenario.planning.after_goal)


def _uncontrolled(scenario: Scenario, obj: ObjectSpec) -> ObjectPlan:
    path = path_of(obj)
    profile = constant(obj.start_time, 0.0, obj.speed, path.length, scenario.planning.control_cycle)
    return ObjectPlan(obj.name, False, None, Status.UNCONTROLLED, None, profile.arrival,
                      profile.arrival, np.inf,
                      samples(profile, path, obj.start_time, scenario.planning.sample_dt))


class _ObjectPlanner:
    """Plans one controllable object against fixed obstacle motions."""

    def __init__(self, scenario: Scenario, obj: ObjectSpec, obstacles: list[Motion],
                 settings: Settings, timings: dict[str, float], broad_phase: bool = True,
                 checked: list[int] | None = None):
        self.scenario, self.obj, self.obstacles = scenario, obj, obstacles
        # What the checks measure: all obstacles, or those already planned (the others
        # are measured by the caller once they are); gathered once for every check.
        self.checked = Crowd(obstacles if checked is None else [obstacles[k] for k in checked])
        self.settings, self.timings = settings, timings
        self.broad_phase = broad_phase
        self.path: Route = path_of(obj)
        self.limits = Limits.of(obj)
        self.desired = desired_arrival(obj)
        self.grid = budget.check_sizes(scenario, settings, obj, obstacles)
        self.t_limit = obj.start_time + self.grid.horizon
        self.preview = max(5 * settings.control_cycle, (obj.v_max - obj.v_min) / obj.a_max)
        self.legs = [(s_end, arrive) for s_end, arrive in self.path.subtasks
                     if s_end < self.path.length - SAME_POINT]
        self.legs.append((self.path.length, self.desired))
        # The optimal profile (or the reason there is none) per leg problem already
        # solved: see _optimal.
        self._profiles: dict[tuple, Profile | str] = {}

    def run(self) -> _Planning:
        """Plan the object: a generator that yields each front it needs solved and each
        work it needs run (its profile stages and checks; see :func:`_plan_together`) and
        returns the plan and its legs."""
        nominal = constant(self.obj.start_time, 0.0, self.obj.speed, self.path.length,
                           self.settings.control_cycle)
        # Whether the nominal motion may stay: the check stops at its first collision.
        nominal_check = ((yield from self._check(nominal, first_collision=True))
                         if self._keeps_nominal() else None)
        if nominal_check and nominal_check.problem is None:
            return self._result(Status.UNCHANGED, None, nominal_check, [])
        reason = None
        if self.settings.profile is ProfileKind.OPTIMAL:
            attempts = [(divisor, slowdown, goal, None)
                        for divisor, slowdown, goal in _OPTIMAL_ATTEMPTS]
        else:
            attempts = [(divisor, slowdown, "objective", preview_divisor)
                        for divisor, slowdown, preview_divisor in _ATTEMPTS]
        # The budget checked the first grid; a finer retry must fit it too (divisor^2 cells).
        full = (self.path.length / self.grid.ds) * (self.grid.horizon * self.obj.speed
                                                    / self.grid.ds)
        for divisor, slowdown, goal, preview_divisor in attempts:
            if not budget.fits(self.settings, full * divisor, divisor):
                continue
            preview = (None if preview_divisor is None else
                       max(2 * self.settings.control_cycle, self.preview / preview_divisor))
            try:
                profile, legs = yield from self._attempt(self.grid.ds / divisor,
                                                         slowdown * divisor, preview, goal)
            except _Blocked as blocked:
                reason = reason or str(blocked)
                continue
            checked = yield from self._check(profile)
            if checked.problem is None:
                return self._result(Status.PLANNED, None, checked, legs)
            reason = reason or checked.problem
        return self._result(Status.INFEASIBLE, reason, (yield from self._check(nominal)), [])

    # -- one attempt -------------------------------------------------------------------------

    def _attempt(self, ds: float, slowdown_cells: float, preview: float | None,
                 goal: str) -> Generator[_Front | _Work, Any, tuple[Profile, list[Leg]]]:
        t_a, s_a, v_a, a_a = self.obj.start_time, 0.0, self.obj.speed, None
        profiles, legs = [], []
        for s_end, desired in self.legs:
            if s_end - s_a < SAME_POINT:
                # The last cycle of the previous leg already passed this subtask's end.
                profiles[-1] = profiles[-1].ending_at(s_end)
                t_a, s_a, v_a = (float(profiles[-1].t[-1]), float(profiles[-1].s[-1]),
                                 float(profiles[-1].v[-1]))
                continue
            aim = desired
            if goal == "free":
                aim = t_a + free_path_time(s_end - s_a, v_a, self.obj.v_max, self.obj.a_max)
            leg = yield from self._leg(s_a, s_end, t_a, aim, ds, slowdown_cells, goal)
            if preview is None:
                work = functools.partial(self._optimal, leg, Start(t_a, s_a, v_a, a_a),
                                         s_end, desired)
            else:
                work = functools.partial(
                    track, leg.speed_path, t0=t_a, v_start=v_a, limits=self.limits,
                    cycle=self.settings.control_cycle, preview=preview, s_end=s_end,
                    t_limit=self.t_limit + self.path.length / self.obj.v_max)
            profile, error, elapsed = yield _Work(work)
            self.timings["profile_s"] += elapsed  # a failed attempt took its time as well
            if error is not None:
                raise error
            if profile is None:
                raise _Blocked(f"the velocity profile does not reach s={s_end:g} by "
                               f"t={self.t_limit:g} s (the planning horizon)")
            profiles.append(profile)
            legs.append(dataclasses.replace(leg, grid=dataclasses.replace(leg.grid,
                                                                          profile_s=elapsed)))
            t_a, s_a, v_a = float(profile.t[-1]), float(profile.s[-1]), float(profile.v[-1])
            a_a = float(profile.a[-1] + profile.jerk[-1] * (profile.t[-1] - profile.t[-2]))
        return join(profiles), legs

    def _optimal(self, leg: Leg, start: Start, s_end: float, desired: float) -> Profile:
        """The piecewise-jerk QP profile of one leg inside its corridor.

        Attempts that differ where the profile cannot see it (another slow-down, another
        goal cell whose traced path keeps to the same free runs) give a leg the same
        corridor and so the same QPs: such a leg gets the profile, or the failure, found
        the first time, without solving them again.
        """
        key = self._profile_key(leg, start, s_end, desired)
        known = self._profiles.get(key)
        if known is None:
            try:
                known = self._solve_optimal(leg, start, s_end, desired)
            except _Blocked as blocked:
                known = str(blocked)
            self._profiles[key] = known
        if isinstance(known, str):
            raise _Blocked(known)
        return known

    def _profile_key(self, leg: Leg, start: Start, s_end: float, desired: float) -> tuple:
        """What :meth:`_solve_optimal` depends on besides the planner's own data: the
        start, the leg's end and desired arrival, the STG's grid (its cells are those of
        the planner's obstacles there) and the corridor; the traced path only under
        ``a_lat_max``, whose speed caps are first taken around it."""
        c, g = leg.corridor, leg.grid
        key = (start, s_end, desired, g.s0, g.s1, g.t0, g.ds, g.dt, g.n_s, g.n_t,
               c.lo.tobytes(), c.hi.tobytes(), c.below.tobytes(), c.above.tobytes())
        if self.limits.a_lat_max is not None:
            key += (leg.speed_path.tobytes(),)
        return key

    def _solve_optimal(self, leg: Leg, start: Start, s_end: float, desired: float) -> Profile:
        """The profile :meth:`_optimal` gives, solved."""
        obj, settings = self.obj, self.settings
        final = s_end >= self.path.length - SAME_POINT
        if s_end - start.s < 0.5 * start.v * settings.control_cycle:
            return _coast(start, s_end)
        weights = Weights(settings.weight_speed, settings.weight_accel, settings.weight_jerk)
        qp = LegQP(leg.corridor, self.path, start, s_end, self.limits,
                   weights, obj.speed, settings.control_cycle, settings.sample_dt,
                   guess=(leg.speed_path[:, 1], leg.speed_path[:, 0]))
        t_min = start.t
        if settings.after_goal is AfterGoal.STAY and final:
            # The object stays at its goal: it may arrive only once the goal stays free.
            blocked = np.flatnonzero(leg.stg.forbidden[-1])
            if blocked.size:
                t_min = max(t_min, float(leg.stg.t[blocked[-1]] + 0.5 * leg.stg.dt))
        t_max = float(leg.stg.t[-1])
        try:
            if settings.objective is not Objective.EARLIEST:
                return qp.on_time(desired, t_min, t_max, on_cycle=not final)
            best = qp.earliest(t_min, t_max, on_cycle=not final)
        except Infeasible as exc:
            raise _Blocked(f"no jerk-limited motion in the corridor of the front: {exc}") \
                from None
        # The lattice's slopes (c <= 4 cells along s) cannot express every speed up to
        # v_max, so the front may miss the homotopy of the free-path optimum (full
        # acceleration, then v_max) when that motion is collision-free: try its corridor.
        direct = _free_optimal_path(leg.stg, start, s_end, obj.v_max, obj.a_max)
        if direct is not None:
            other = LegQP(corridor(leg.stg, direct), self.path, start, s_end, self.limits,
                          weights, obj.speed, settings.control_cycle, settings.sample_dt,
                          guess=(direct[:, 1], direct[:, 0]))
            try:
                faster = other.earliest(t_min, min(t_max, best.arrival), on_cycle=not final)
            except Infeasible:
                return best
            if faster.arrival < best.arrival:
                return faster
        return best

    def _leg(self, s_a: float, s_b: float, t_a: float, desired: float, ds: float,
             slowdown_cells: float,
             goal: str = "objective") -> Generator[_Front, np.ndarray, Leg]:
        if t_a >= self.t_limit:
            raise _Blocked(f"subtask ending at s={s_b:g} starts after the horizon "
                           f"(t={self.t_limit:g} s)")
        clock = time.perf_counter()
        try:
            stg = build_stg(self.path, self.obj.radius, self.obj.speed, self.obj.v_min,
                            self.obj.v_max, self.obstacles, s_range=(s_a, s_b), t0=t_a,
                            horizon=self.t_limit - t_a, ds=ds, regions=self.settings.regions,
                            broad_phase=self.broad_phase)
        except PlanningError as exc:
            raise ScenarioError(f"{self.scenario.source}: [planning]: key 'regions': "
                                f"'{self.settings.regions.value}' cannot plan object "
                                f"'{self.obj.name}': {exc}") from None
        free = ~stg.forbidden
        if not free[0, 0]:
            raise _Blocked(self._describe_block(stg, 0, 0, "the start"))
        lattice = reach.steps(free, stg.cone)
        wait = self.obj.v_min == 0
        ahead = reach.forward(free, (0, 0), lattice, wait)
        if not ahead[-1].any():
            raise _Blocked(self._unreachable(stg, ahead, s_b))
        source = (stg.shape[0] - 1, self._goal_cell(stg, ahead[-1], desired, s_b, goal))
        goal = np.zeros_like(free)
        goal[source] = True
        domain = reach.corridor(ahead & reach.backward(free, goal, lattice, wait), lattice)
        self.timings["stg_s"] += time.perf_counter() - clock

        speed = yield from self._speed(stg, domain, slowdown_cells)
        T = yield (speed, source, stg.spacing)
        if not np.isfinite(T[0, 0]):
            raise _Blocked(f"internal error: the {self.settings.solver.value} front from the "
                           f"goal did not reach the start (s={s_a:g}, t={t_a:g} s)")

        clock = time.perf_counter()
        cells = trace(T, free, domain, stg.cone)
        self.timings["trace_s"] += time.perf_counter() - clock
        if cells is None:
            raise _Blocked(f"the speed path found no way on from s={s_a:g} at t={t_a:g} s")
        speed_path = np.column_stack([stg.s[0] + cells[:, 0] * stg.ds,
                                      stg.t[0] + cells[:, 1] * stg.dt])
        grid = LegGrid(s0=float(stg.s[0]), s1=float(stg.s[-1]), t0=float(stg.t[0]), ds=stg.ds,
                       dt=stg.dt, horizon=float(stg.t[-1] - stg.t[0]), n_s=stg.shape[0],
                       n_t=stg.shape[1], solver=self.settings.solver,
                       slowdown_cells=float(slowdown_cells))
        runs = (corridor(stg, speed_path) if self.settings.profile is ProfileKind.OPTIMAL
                else None)
        return Leg(stg, T, speed_path, source, self.settings.solver.value, speed, grid, runs)

    def _goal_cell(self, stg: STG, reachable: np.ndarray, desired: float, s_b: float,
                   goal: str = "objective") -> int:
        """The goal-line cell the front starts from: the reachable one nearest the desired
        arrival (on_time) or the earliest reachable one (earliest); ``goal="other"``
        swaps the two, ``goal="free"`` takes the one nearest ``desired`` (other homotopies
        when the first one's corridor is infeasible)."""
        if self.settings.after_goal is AfterGoal.STAY and s_b >= self.path.length:
            # The object stays at its goal: it may arrive only where the goal stays free.
            later = np.logical_or.accumulate(stg.forbidden[-1][::-1])[::-1]
            if not (reachable & ~later).any():
                last = int(np.flatnonzero(stg.forbidden[-1])[-1])
                raise _Blocked(self._describe_block(stg, stg.shape[0] - 1, last,
                                                    "the goal, where the object stays,"))
            reachable = reachable & ~later
        cells = np.flatnonzero(reachable)
        earliest = self.settings.objective is Objective.EARLIEST
        if goal != "objective":
            earliest = goal == "other" and not earliest
        if earliest:
            # Not the whole goal line: the distance to it is not the arrival time, and the
            # trace would pass an obstacle on the nearer side instead of the earlier one.
            return int(cells[0])
        wanted = (desired - stg.t[0]) / stg.dt
        return int(cells[np.argmin(np.abs(cells - wanted))])

    def _speed(self, stg: STG, domain: np.ndarray,
               slowdown_cells: float) -> Generator[_Front, np.ndarray, np.ndarray]:
        """The front's speed: 1 in the domain, 0 outside, and with ``slowdown_cells`` > 0
        slower within that many cells of a forbidden one (speed = distance / slowdown_cells,
        the distance a front of its own)."""
        speed = domain.astype(float)
        if slowdown_cells > 0 and stg.forbidden.any():
            distance = yield (np.ones(stg.shape), stg.forbidden, (1.0, 1.0))
            speed *= np.minimum(distance / slowdown_cells, 1.0)
        return speed

    # -- checking ----------------------------------------------------------------------------

    def _keeps_nominal(self) -> bool:
        if self.settings.objective is not Objective.ON_TIME:
            return False
        ends = list(self.path.subtasks) + [(self.path.length, self.desired)]
        return all(abs(self.obj.start_time + s / self.obj.speed - arrive) < NOMINAL_TIME
                   for s, arrive in ends)

    def _check(self, profile: Profile,
               first_collision: bool = False) -> Generator[_Work, Any, _Checked]:
        """Sample ``profile`` and check it against the limits and every obstacle (up to
        the first collision with ``first_collision``: the clearance is the minimum only
        when there is none), as work (numpy alone) that may run beside other planners'."""
        checked, error, elapsed = yield _Work(functools.partial(self._checked, profile,
                                                                first_collision), short=True)
        self.timings["verify_s"] += elapsed
        if error is not None:
            raise error
        return checked

    def _checked(self, profile: Profile, first_collision: bool) -> _Checked:
        """What :meth:`_check` finds."""
        sampled = samples(profile, self.path, self.obj.start_time, self.settings.sample_dt)
        mine = object_motion(self.obj, sampled, self.settings.after_goal)
        found, clearance = check_object(self.obj, sampled, mine, self.checked,
                                        self.settings.sample_dt, broad_phase=self.broad_phase,
                                        first_collision=first_collision)
        problem = None
        if found and found[0].kind != "collision":
            problem = f"limit check failed: {found[0]}"
        elif found:
            first = found[0]
            problem = (f"no profile within a_max={self.obj.a_max:g} follows the speed "
                       f"paths found (the first: {first.detail} at t={first.t:.2f} s near "
                       f"({first.x:.1f}, {first.y:.1f}))")
        return _Checked(sampled, clearance, problem)

    # -- reasons -----------------------------------------------------------------------------

    def _describe_block(self, stg: STG, k: int, m: int, what: str) -> str:
        owner = stg.obstacle_names[stg.owner[k, m]]
        x, y = self.path.position(np.array(stg.s[k]))
        return (f"{what} (s={stg.s[k]:.1f}, t={stg.t[m]:.2f} s, at ({x:.1f}, {y:.1f})) is "
                f"inside the forbidden region of '{owner}'")

    def _unreachable(self, stg: STG, ahead: np.ndarray, s_b: float) -> str:
        last = int(np.flatnonzero(ahead.any(axis=1))[-1])
        times = np.flatnonzero(ahead[last])
        ahead_cols = stg.owner[last + 1:last + 5, times.min():]
        owners = ahead_cols[ahead_cols >= 0]
        blocker = (f"'{stg.obstacle_names[np.bincount(owners).argmax()]}'"
                   if owners.size else "the planning horizon")
        x, y = self.path.position(np.array(stg.s[last]))
        return (f"no speed within [{self.obj.v_min:g}, {self.obj.v_max:g}] gets past "
                f"{blocker} at s={stg.s[last]:.1f} ({x:.1f}, {y:.1f}) between "
                f"t={stg.t[times.min()]:.2f} and {stg.t[times.max()]:.2f} s; the goal "
                f"s={s_b:g} is not reached by t={self.t_limit:g} s")

    def _result(self, status: Status, reason: str | None, checked: _Checked,
                legs: list[Leg]) -> tuple[ObjectPlan, tuple[Leg, ...]]:
        return ObjectPlan(self.obj.name, True, self.obj.priority, status, reason, self.desired,
                          float(checked.samples.t[-1]), checked.clearance, checked.samples,
                          grid=self.grid, leg_grids=tuple(leg.grid for leg in legs)), \
            tuple(legs)
