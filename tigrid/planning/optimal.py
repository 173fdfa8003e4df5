"""The optimal profile: a piecewise-jerk QP inside the corridor the front chose.

Model. Knots ``t_k = t_0 + k h`` (``h`` the control cycle; the last knot is the arrival,
so the last interval may be shorter or up to 1.25 h long), with ``s_k, v_k, a_k`` at each
knot and constant jerk ``j_k = (a_{k+1} - a_k) / h_k`` between knots. The dynamics are the
exact integrals of constant jerk,

    v_{k+1} = v_k + h_k (a_k + a_{k+1}) / 2,
    s_{k+1} = s_k + h_k v_k + h_k^2 (2 a_k + a_{k+1}) / 6,

and ``s, v`` at any instant are linear in the knot values, so every constraint is linear:

- ``v_min <= v <= v_max`` at every plan sample (``sample_dt``), tightened by the largest
  bump between samples a jerk can make (``|j| sample_dt^2 / 8``, with ``|j| <= j_max`` or
  ``2 a_max / h_k``), so the bound also holds in between. Rows stand at the knots, and at
  the samples between them only where a solution of the leg broke the bound there (then
  the problem is solved again with them): the answer is the one with every row, at a
  tenth of the rows (a sample every 0.01 s, a knot every 0.1 s). The reach LPs keep every
  sample's row (they would bulge above ``v_max`` between knots wherever one is missing).
  With ``v_min = 0`` (stops allowed, so no room below the bound) a step between samples
  that dips below 0 gets *dip rows* ``v - (dt^2 / 8) j >= 0`` at its ends, the same way;
- ``|a_k| <= a_max`` at the knots (``a`` is linear between them, so everywhere);
- ``|j_k| <= j_max`` when the object has ``j_max``;
- ``v <= sqrt(a_lat_max / kappa)`` at every sample, with ``kappa`` the largest curvature
  within half a cycle at ``v_max`` of where the motion is expected at that instant (the
  traced path, then the previous solution): a constant bound per sample, so the QP stays
  convex; a solution is accepted only when it keeps ``a_lat_max`` where it actually is
  (peak speed and largest curvature per sample interval, as ``tigrid verify`` checks),
  else the caps are taken again around it (at most :data:`_LATERAL_ROUNDS` times);
- ``s`` inside the corridor (``planning.corridor``) at every column edge;
- the start state fixed (``a_0`` too when a previous leg ends there), ``s_N = s_end``.

Objective (minimised): ``sum_k w_k [weight_speed (v_k - v_nominal)^2 + weight_accel a_k^2]
+ sum_k h_k weight_jerk j_k^2``, trapezoidal weights ``w_k``: the integral of the squared
speed deviation, acceleration and jerk over the leg (weights from ``[planning]``).

Arrival. ``on_time``: at the desired time when the QP is feasible there, else at the
feasible time nearest to it. ``earliest``: the earliest feasible arrival, smoothed by the
same objective. The searches do not solve the QP at every time they try: a **reach LP**
with the same constraints but the goal row relaxed to ``s_N <= s_end`` and the objective
``max s_N`` (for the latest arrival: ``s_N >= s_end``, ``min s_N``) arrives (``s_N =
s_end``) exactly when the QP is feasible there, and otherwise says by how much the best
motion misses the goal and how fast it goes at the arrival time: Newton's step
``gap / speed`` (aimed half a tolerance past the boundary, then a tolerance short of it
to bracket it) replaces most bisection steps, and bisection remains where it leaves the
bracket. When no motion stays in the corridor at all, one LP without a goal on the knots
before the last interval says whether any later arrival could (every later arrival has
those rows): if not, the search stops there instead of probing the rest of the window.
On the first 12 scenarios of the random family an ``earliest`` leg takes a median of 6
solves (LPs and QPs) instead of 13 with bisection by QPs, and the QP is solved once, at
the arrival found, on the constraint matrices the last LP built there.
Every solution is re-integrated from the fixed start with its accelerations clipped to
``a_max``, so the dynamics hold exactly, and a solution that arrives at ``s_end`` to the
solver's accuracy gets the rest of the way from its last knot's acceleration, so that it
arrives there exactly at the last knot (the arrival stays on the sample grid); the bounds
hold to the solver's accuracy plus
the small tightening ``tolerances.QP_TIGHTEN_RTOL``, and the result is checked against
every bound before it is returned (when the smoothing QP fails where the LP found a
motion, that motion is used: it meets every bound too).

Solver: Clarabel (interior point) by default: it solves these QPs to ~1e-8 and detects
infeasibility reliably; it has no warm start. It runs without iterative refinement of
the KKT solves (the same iterations in about two thirds of the time, bounds still held to
~1e-9, the goal row to ~1e-9, which the last knot takes up; with it again when a solve
stalls numerically). On the 80 scenarios of the first 40 seeds of the random and crossing
families, every object's status and the total delay were the same with it and without.
OSQP
(ADMM, ``solver="osqp"``) is supported for the smoothing QP, with polishing,
warm-started from the reach LP's motion at the same arrival; the reach LPs always run on
Clarabel (ADMM does not reach these accuracies on a linear programme). Measured (README,
"Profile"), Clarabel is faster by a factor of 4 to 100 here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from tigrid.model.geometry import Route
from tigrid.planning.corridor import Corridor
from tigrid.planning.profile import Limits, Profile
from tigrid.tolerances import (
    COUNT,
    LIMIT_RTOL,
    QP_BOUND_RTOL,
    QP_CERTIFICATE_RTOL,
    QP_REACH_RTOL,
    QP_REGULARISATION,
    QP_SOLVER_EPS,
    QP_TIGHTEN_RTOL,
    SAME_POINT,
    SAME_TIME,
    SAMPLE_RTOL,
)

# Earliest arrival: bisection stops when the bracket is this fraction of a control cycle.
_BISECT_CYCLES = 0.01
# Rounds of re-taking the lateral speed caps around the latest solution.
_LATERAL_ROUNDS = 6
# The last interval is kept within [1/4, 5/4] of a cycle, away from a degenerate length.
_SHORTEST_LAST = 0.25
# Problems a leg keeps with their rows besides its last feasible probe's (LegQP._problem).
_RECENT = 2
# What a constraint row bounds (_Problem.kinds).
_KINDS = ("dynamics", "start", "goal", "speed", "accel", "jerk", "corridor")


@dataclass(frozen=True)
class Weights:
    """Objective weights: speed deviation, acceleration and jerk (see module docstring)."""

    speed: float = 1.0
    accel: float = 0.1
    jerk: float = 0.01


@dataclass(frozen=True)
class Start:
    """The leg's start state; ``a`` None leaves the first acceleration free."""

    t: float
    s: float
    v: float
    a: float | None = None


@dataclass(frozen=True)
class _Probe:
    """What a reach LP says about one arrival time.

    Attributes
    ----------
    motion : Profile or None
        A motion arriving then within every bound; None when there is none.
    gap, speed : float or None
        Without one: by how much the best motion misses ``s_end`` (length units) and its
        speed at the arrival time; None when no motion stays in the corridor at all.
    final : bool
        No later arrival has a motion either: what rules this one out happens before
        its last interval.
    """

    motion: Profile | None = None
    gap: float | None = None
    speed: float | None = None
    final: bool = False

    def estimate(self, t: float, toward: float) -> float | None:
        """Newton's estimate of the arrival boundary from ``t`` (this probe's time),
        moving ``toward`` it (+1 later, -1 earlier); None without a gap or speed."""
        if self.gap is None or not self.speed or self.speed <= 0:
            return None
        return t + toward * self.gap / self.speed


class Infeasible(Exception):
    """No motion within the bounds stays in the corridor; the message names the binding
    constraint."""


class LegQP:
    """Piecewise-jerk QPs of one leg: the same corridor and bounds, different arrivals.

    Parameters
    ----------
    corridor : Corridor
    path : Route
        The object's path (for curvature under ``a_lat_max``).
    start : Start
    s_end : float
        Where the leg ends.
    limits : Limits
    weights : Weights
    v_nominal : float
    cycle, sample_dt : float
        Control cycle (knot spacing) and plan sample step, seconds.
    solver : {"clarabel", "osqp"}
    guess : (t, s) arrays, optional
        Where the motion is expected (the traced path): the first lateral speed caps are
        taken around it.
    """

    def __init__(self, corridor: Corridor, path: Route, start: Start, s_end: float,
                 limits: Limits, weights: Weights, v_nominal: float, cycle: float,
                 sample_dt: float, solver: str = "clarabel",
                 guess: tuple[np.ndarray, np.ndarray] | None = None):
        self.corridor, self.path, self.start, self.s_end = corridor, path, start, s_end
        self.limits, self.weights, self.v_nominal = limits, weights, v_nominal
        self.cycle, self.sample_dt, self.solver = cycle, sample_dt, solver
        self.solves = 0
        self.last_failure = "no arrival time tried"
        # Where the motion is expected to be, (t, s): the lateral speed caps are taken
        # around it, and every solve moves it to its own solution.
        self.guess = guess
        # Samples (_Problem.sample_keys) whose speed rows and dip rows a solution needed.
        self.watched = np.zeros(0, dtype=np.int64)
        self.dipped = np.zeros(0, dtype=np.int64)
        self._recent: list[_Problem] = []
        self._feasible: list[_Problem] = []  # the last probe's that found a motion

    # -- arrival searches ----------------------------------------------------------------

    def earliest(self, t_min: float, t_max: float, on_cycle: bool) -> Profile:
        """The earliest feasible arrival in ``[t_min, t_max]``, smoothed.

        ``on_cycle``: arrive at a knot time (legs that another leg follows).
        """
        lower, t_max = self._window(t_min, t_max, on_cycle)
        probe = self._probe(lower, late=False)
        if probe.motion is not None:
            return self._smoothed(lower, probe.motion)
        return self._later(lower, probe, t_max, on_cycle)

    def on_time(self, desired: float, t_min: float, t_max: float, on_cycle: bool) -> Profile:
        """Arrival at ``desired`` when feasible, else at the nearest feasible time.

        Too early there: the earliest arrival after it. Too late: the boundary between the
        earliest arrival and it, or a feasible time above it (doubling steps from one
        cycle) when that is nearer.
        """
        lower, upper = self._window(t_min, t_max, on_cycle)
        desired = min(max(desired, lower), upper)
        target = self._round(desired, on_cycle, up=False)
        found = self.solve(target) if target > self.start.t else None
        if found is not None:
            return found
        early = self._probe(target, late=False) if target > self.start.t else _Probe()
        if early.motion is not None:
            # Feasible, but the smoothing QP failed (a lateral cap or its accuracy): the
            # probe's motion meets every bound.
            return early.motion
        if early.gap is not None:
            return self._later(target, early, upper, on_cycle)
        earliest = self.earliest(t_min, t_max, on_cycle)
        t_early = float(earliest.t[-1])
        if target <= t_early:
            return earliest
        below = self._boundary(t_early, earliest, target, on_cycle, smooth=True)
        gap = target - float(below.t[-1])
        step, t_bad = self.cycle, target
        while not early.final and step < gap and target + step <= t_max:
            t_try = self._round(target + step, on_cycle, up=True)
            early = self._probe(t_try, late=False)
            if early.motion is not None:
                above = self._boundary(t_try, early.motion, t_bad, on_cycle)
                return above if float(above.t[-1]) - target < gap else below
            t_bad, step = t_try, 2 * step
        return below

    def _later(self, t_bad: float, probe: _Probe, t_max: float, on_cycle: bool) -> Profile:
        """The earliest feasible arrival after ``t_bad`` (too early, ``probe`` there):
        the reach LP's estimate of where it lies (else steps that double from a cycle)
        until one is feasible, then the boundary between the two. Infeasible as soon as
        a probe is ``final``."""
        step = min(self.cycle, max((t_max - t_bad) / 8, 1e-3 * self.cycle))
        tol = self._tolerance(on_cycle)
        while not probe.final:
            estimate = probe.estimate(t_bad, 1.0)
            t_try = t_bad + step if estimate is None else max(estimate + 0.5 * tol, t_bad + tol)
            t_try = min(self._round(t_try, on_cycle, up=True), t_max)
            if t_try <= t_bad + SAME_TIME:
                raise Infeasible(self.last_failure)
            found = self._probe(t_try, late=False)
            if found.motion is not None:
                return self._boundary(t_try, found.motion, t_bad, on_cycle, bad=probe)
            if t_try >= t_max - SAME_TIME:
                raise Infeasible(self.last_failure)
            t_bad, probe = t_try, found
            if estimate is None:
                step *= 2
        raise Infeasible(self.last_failure)

    def _boundary(self, t_good: float, best: Profile, t_bad: float, on_cycle: bool,
                  bad: _Probe | None = None, smooth: bool = False) -> Profile:
        """The feasible arrival nearest to ``t_bad`` (infeasible) from ``t_good``
        (feasible, ``best`` a motion arriving then; ``smooth``: already the smoothing
        QP's), smoothed.

        Each step tries where the reach LP at ``t_bad`` puts the boundary (Newton's step
        on its gap, aimed half a tolerance past it); when that is not inside the bracket,
        the point a tolerance short of ``t_good``, once; else bisection.
        """
        tol = self._tolerance(on_cycle)
        late = t_bad > t_good
        toward = -1.0 if late else 1.0
        bad = bad if bad is not None else self._probe(t_bad, late)
        certified = False

        def inside(t: float) -> bool:
            return min(t_bad, t_good) + SAME_TIME < t < max(t_bad, t_good) - SAME_TIME

        while abs(t_good - t_bad) > tol + SAME_TIME:
            estimate = bad.estimate(t_bad, toward)
            mid = None
            if estimate is not None:
                guess = self._round(estimate + 0.5 * toward * tol, on_cycle, up=not late)
                if inside(guess):
                    mid = guess
                elif not certified and abs(estimate - t_good) <= tol:
                    certified = True
                    guess = self._round(t_good - toward * tol, on_cycle, up=not late)
                    mid = guess if inside(guess) else None
            if mid is None:
                mid = self._round(0.5 * (t_bad + t_good), on_cycle, up=False)
                if not inside(mid):
                    break
            probe = self._probe(mid, late)
            if probe.motion is None:
                t_bad, bad = mid, probe
            else:
                t_good, best, smooth = mid, probe.motion, False
        return best if smooth else self._smoothed(t_good, best)

    def _smoothed(self, t_arr: float, motion: Profile) -> Profile:
        """The smoothing QP's motion arriving at ``t_arr``, else ``motion`` (a probe's,
        arriving then within every bound) when the QP fails there."""
        smooth = self.solve(t_arr)
        return smooth if smooth is not None else motion

    def _tolerance(self, on_cycle: bool) -> float:
        """How close a search brackets an arrival boundary, seconds."""
        return (1.0 if on_cycle else _BISECT_CYCLES) * self.cycle

    def _window(self, t_min: float, t_max: float, on_cycle: bool) -> tuple[float, float]:
        """Arrival times that the free path allows within ``[t_min, t_max]`` (closed forms
        under ``a_max`` and the speed limits; corridor and jerk only shrink it)."""
        length, b = self.s_end - self.start.s, self.limits
        lower = max(t_min, self.start.t + free_path_time(length, self.start.v, b.v_max,
                                                          b.a_max))
        upper = min(t_max, self.start.t + free_path_latest(length, self.start.v, b.v_min,
                                                           b.a_max))
        lower = self._round(lower, on_cycle, up=True)
        if on_cycle:
            upper = max(self._round(upper - 0.5 * self.cycle, True, up=False), lower)
        return lower, max(upper, lower)

    def _round(self, t: float, on_cycle: bool, up: bool) -> float:
        if not on_cycle:
            return t
        n = (t - self.start.t) / self.cycle
        n = math.ceil(n - COUNT) if up else round(n)
        return self.start.t + max(n, 1) * self.cycle

    # -- one QP --------------------------------------------------------------------------

    def solve(self, t_arr: float) -> Profile | None:
        """The optimal motion arriving at ``s_end`` at ``t_arr``, or None if infeasible."""
        return self._rounds(t_arr)

    def _probe(self, t_arr: float, late: bool) -> _Probe:
        """The reach LP at ``t_arr``: whether a motion in the corridor arrives then, and
        if not, by how much the furthest (``late`` False) or the least advanced (``late``
        True) one misses ``s_end`` and its speed there.

        Its lateral caps are those around the expected motion. A motion that arrives but
        breaks ``a_lat_max`` where it actually is (the LP's motion rides its bounds, so
        the caps would chase it) is decided by the smoothing QP, whose caps settle.
        """
        problem = self._problem(self._intervals(t_arr))
        x = problem.solve(late)
        if x is None:
            self.last_failure = problem.failure
            return _Probe(final=problem.final or self._closed_before(problem))
        miss = problem.miss(x, late)
        if miss > 0:
            return _Probe(gap=miss, speed=problem.end_speed(x))
        self._feasible = [problem]
        profile = problem.profile(x)
        if not problem.settled(profile):
            return _Probe(self.solve(t_arr))
        return _Probe(profile if problem.holds(profile) else self._fail(problem))

    def _closed_before(self, problem: _Problem) -> bool:
        """Whether no motion at all stays in the corridor until ``problem``'s last
        interval (one LP without a goal on the knots before it).

        Every later arrival has that prefix's rows on the same knots (the prefix has
        fewer speed rows: it is a relaxation of them), so when it is infeasible none of
        them is feasible either; its failure is then the leg's. Not with lateral caps
        (they move with the expected motion), nor for a single interval.
        """
        if self.limits.a_lat_max is not None or problem.n < 2:
            return False
        prefix = _Problem(self, problem.h[:-1], open_end=True)
        if prefix.solve(late=False) is not None:
            return False
        self.last_failure = prefix.failure
        return True

    def _rounds(self, t_arr: float) -> Profile | None:
        """The smoothing QP, re-taking the lateral caps around its solution until they
        settle."""
        h = self._intervals(t_arr)
        for _ in range(_LATERAL_ROUNDS):
            problem = self._problem(h)
            x = problem.solve()
            if x is None:
                self.last_failure = problem.failure
                return None
            profile = problem.profile(x)
            settled = problem.settled(profile)
            self.guess = (profile.t, profile.s)
            if settled:
                return profile if problem.holds(profile) else self._fail(problem)
        self.last_failure = "lateral acceleration: the speed caps on arcs did not settle"
        return None

    def _problem(self, h: np.ndarray) -> _Problem:
        """The problem of knots ``h``: one of the last few again when neither its knots
        nor its lateral caps changed (a probe, then the smoothing QP at the same arrival;
        a search's last feasible probe, then the QP there), with its rows."""
        problem = _Problem(self, h)
        for known in self._recent + self._feasible:
            if (known.h.size == h.size and np.array_equal(known.h, h)
                    and np.array_equal(known.caps, problem.caps)):
                return known
        self._recent = [problem, *self._recent[:_RECENT - 1]]
        return problem

    def _fail(self, problem: _Problem) -> None:
        self.last_failure = problem.failure
        return None

    def _intervals(self, t_arr: float) -> np.ndarray:
        span = t_arr - self.start.t
        n = max(1, math.ceil(span / self.cycle - COUNT))
        last = span - (n - 1) * self.cycle
        if n > 1 and last < _SHORTEST_LAST * self.cycle:
            n -= 1
            last += self.cycle
        return np.append(np.full(n - 1, self.cycle), last)


def free_path_time(length: float, v0: float, v_max: float, a_max: float) -> float:
    """Shortest time to cover ``length`` from speed ``v0`` with ``|a| <= a_max``,
    ``v <= v_max`` and no obstacles: full acceleration, then cruise."""
    if length <= 0:
        return 0.0
    t_ramp = max(v_max - v0, 0.0) / a_max
    d_ramp = v0 * t_ramp + 0.5 * a_max * t_ramp**2
    if d_ramp >= length:
        return 2.0 * length / (v0 + math.sqrt(v0 * v0 + 2.0 * a_max * length))
    return t_ramp + (length - d_ramp) / v_max


def free_path_latest(length: float, v0: float, v_min: float, a_max: float) -> float:
    """Longest time to cover ``length`` from speed ``v0`` with ``|a| <= a_max`` and
    ``v >= v_min``: full braking, then ``v_min``; ``inf`` when the object can stop first."""
    if length <= 0:
        return 0.0
    d_brake = (v0 * v0 - v_min * v_min) / (2.0 * a_max)
    if d_brake >= length:
        return 2.0 * length / (v0 + math.sqrt(max(v0 * v0 - 2.0 * a_max * length, 0.0)))
    if v_min <= 0:
        return math.inf
    return (v0 - v_min) / a_max + (length - d_brake) / v_min


class _Problem:
    """One QP: knots fixed by the interval lengths ``h``; ``open_end``: no goal, the
    last knot only bound by the corridor rows before it."""

    def __init__(self, qp: LegQP, h: np.ndarray, open_end: bool = False):
        self.qp, self.h, self.open_end = qp, h, open_end
        self.n = h.size
        self.t = qp.start.t + np.concatenate([[0.0], np.cumsum(h)])
        self.t[-1] = qp.start.t + (self.n - 1) * qp.cycle + h[-1]
        self.failure = ""
        # Whether the failure rules out every later arrival too.
        self.final = False
        # Sample offsets in each interval (knot k's own sample first); the arrival knot
        # is the last sample.
        # (as np.arange(0, h_k - SAME_TIME, sample_dt) would give them, for all k at once)
        count = np.maximum(np.ceil((h - SAME_TIME) / qp.sample_dt), 0).astype(int)
        first = np.cumsum(count) - count
        index = np.arange(count.sum()) - np.repeat(first, count)
        self.sample_k = np.append(np.repeat(np.arange(self.n), count), self.n - 1)
        self.sample_tau = np.append(index * qp.sample_dt, h[-1])
        # Sample j of interval k, as one integer (the arrival: one past the last interval's).
        index = np.append(index, count[-1])
        self.sample_keys = (self.sample_k.astype(np.int64) << 32) | index
        self.caps = self._lateral_caps()
        # Speed rows stand at the knots, and at the samples in between only where a
        # solution of this leg broke the bound (:meth:`solve`).
        self.watched = (self.sample_tau == 0.0) | np.isin(self.sample_keys, qp.watched)
        self.watched[-1] = True
        # Samples whose step to the next one has its dip rows (:meth:`_dips`).
        self.dipping = np.isin(self.sample_keys, qp.dipped)
        self.dipping[-1] = False
        self._speeds: sp.csr_matrix | None = None
        self._system: tuple[sp.csc_matrix, np.ndarray, np.ndarray] | bool | None = None
        self.warm: np.ndarray | None = None

    # -- linear maps from x = [s_0..s_n, v_0..v_n, a_0..a_n] ---------------------------

    def _triplets(self, k: np.ndarray, tau: np.ndarray, what: str):
        """``(rows, columns, values, count)`` of the rows mapping x to s or v at time
        ``t_k + tau`` inside interval k."""
        m = self.n + 1
        h = self.h[k]
        r = np.arange(k.size)
        if what == "v":
            cols = [m + k, 2 * m + k, 2 * m + k + 1]
            vals = [np.ones_like(tau), tau - tau**2 / (2 * h), tau**2 / (2 * h)]
        else:
            cols = [k, m + k, 2 * m + k, 2 * m + k + 1]
            vals = [np.ones_like(tau), tau, tau**2 / 2 - tau**3 / (6 * h), tau**3 / (6 * h)]
        return np.tile(r, len(cols)), np.concatenate(cols), np.concatenate(vals), k.size

    def _sample_times(self) -> np.ndarray:
        return self.t[self.sample_k] + self.sample_tau

    def _window(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stretch a motion near positions ``s`` may use: half a cycle at ``v_max``."""
        reach = 0.5 * self.qp.limits.v_max * self.qp.cycle
        return s - reach, s + reach

    def _lateral_caps(self) -> np.ndarray:
        """Speed caps per sample from the largest curvature around the expected positions
        (the previous solution or the traced path, else constant speed to the goal)."""
        b, qp = self.qp.limits, self.qp
        if b.a_lat_max is None:
            return np.full(self.sample_k.size, np.inf)
        t = self._sample_times()
        if qp.guess is None:
            s = np.interp(t, [self.t[0], self.t[-1]], [qp.start.s, qp.s_end])
        else:
            s = np.interp(t, *qp.guess)
        return _caps(qp.path, *self._window(s), b.a_lat_max)

    def settled(self, profile: Profile) -> bool:
        """Whether ``profile`` keeps ``a_lat_max`` where it actually is: over each sample
        interval, its peak speed squared times the largest curvature of the stretch it
        covers (what ``tigrid verify`` checks). Always true without ``a_lat_max``."""
        b = self.qp.limits
        if b.a_lat_max is None:
            return True
        k, tau = self.sample_k, self.sample_tau
        s = self._sample_s(profile)
        v = profile.v[k] + tau * (profile.a[k] + 0.5 * profile.jerk[k] * tau)
        a = profile.a[k] + profile.jerk[k] * tau
        j = profile.jerk[k]
        h = np.diff(self._sample_times())
        with np.errstate(divide="ignore", invalid="ignore"):
            tau_peak = np.clip(np.nan_to_num(np.where(j[:-1] != 0, -a[:-1] / j[:-1], 0.0)),
                               0.0, h)
        inner = v[:-1] + tau_peak * (a[:-1] + 0.5 * j[:-1] * tau_peak)
        peak = np.maximum(np.maximum(v[:-1], v[1:]), inner)
        kappa = self.qp.path.max_curvature(s[:-1], s[1:])
        return bool(np.all(peak**2 * kappa <= b.a_lat_max))

    # -- solve -------------------------------------------------------------------------

    def solve(self, late: bool | None = None) -> np.ndarray | None:
        """The smoothing QP's solution (``late`` None), or the reach LP's: the motion
        furthest along at the arrival time with ``s_N <= s_end`` (``late`` False) or the
        least advanced with ``s_N >= s_end`` (True). None when infeasible (``failure``
        says why). The constraints are built once and shared by both.

        Speed rows stand only at the watched samples: when a solution breaks the bound
        at another, those samples are watched from then on (in this leg's later problems
        too) and the problem is solved again, so the answer is that of the problem with
        every row, and most legs need one solve with a tenth of the rows. Likewise the
        dip rows (:meth:`_dips`) where a motion that may stop dips below v = 0.
        """
        if late is not None and not self.watched.all():
            # A reach LP rides its bounds: wherever a sample has no row it gains distance
            # by bulging above v_max between knots (a zigzag of full accelerations), so
            # it has every sample's row from the start.
            self.watched[:] = True
            self._system = None
        while True:
            if self._system is None:
                self._system = self._constraints()
            if self._system is False:
                return None
            x = self._solve_once(late)
            if x is None:
                return None
            v = self._speed_rows() @ x
            missed, dips = self._missed_speeds(v), self._dips(x, v)
            if not (missed.any() or dips.any()):
                if late is not None:
                    self.warm = x
                return x
            self.watched |= missed
            self.qp.watched = np.union1d(self.qp.watched, self.sample_keys[missed])
            self.dipping |= dips
            self.qp.dipped = np.union1d(self.qp.dipped, self.sample_keys[dips])
            self._system = None

    def _solve_once(self, late: bool | None) -> np.ndarray | None:
        A, low, high = self._system
        qp = self.qp
        if late is None:
            P, q = self._objective()
        else:
            low, high = low.copy(), high.copy()
            last = int(qp.corridor.column(self.t[-1]))
            shrink = QP_TIGHTEN_RTOL * max(qp.s_end, 1.0)
            if late and not self.open_end:
                low[self.goal_row], high[self.goal_row] = qp.s_end, qp.corridor.hi[last] - shrink
            elif not self.open_end:
                low[self.goal_row], high[self.goal_row] = qp.corridor.lo[last] + shrink, qp.s_end
            m = self.n + 1
            P = sp.diags(np.concatenate([np.full(m, QP_REGULARISATION), np.zeros(2 * m)]),
                         format="csc")
            q = np.zeros(3 * m)
            q[self.n] = 1.0 if late else -1.0
        # The reach LPs always run on Clarabel: OSQP (ADMM) does not reach these accuracies
        # on a linear programme; the QP runs on the chosen solver, OSQP warm-started from
        # the last reach LP's motion at the same arrival.
        solver = qp.solver if late is None else "clarabel"
        x, weights = _solve(P, q, A, low, high, solver, self.warm if late is None else None)
        qp.solves += 1
        if x is None:
            self.failure = self._explain(weights, low == high)
        return x

    def miss(self, x: np.ndarray, late: bool | None) -> float:
        """How far a reach LP's motion ``x`` ends short of (``late`` False) or beyond
        (True) ``s_end``, beyond the solver's accuracy; 0 when it arrives (and for the
        QP)."""
        if late is None:
            return 0.0
        gap = (x[self.n] - self.qp.s_end) if late else (self.qp.s_end - x[self.n])
        return float(gap) if gap > QP_REACH_RTOL * max(self.qp.s_end, 1.0) else 0.0

    def end_speed(self, x: np.ndarray) -> float:
        """The speed at the last knot of solution ``x``."""
        return float(x[2 * self.n + 1])

    def _constraints(self) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray] | bool:
        """``(A, low, high)`` of every constraint, the goal row ``s_N = s_end``; False
        when the corridor alone rules the arrival out (``failure`` says where). What each
        row bounds is kept for the failure (:meth:`_label`)."""
        qp, b, n, m = self.qp, self.qp.limits, self.n, self.n + 1
        h = self.h
        # Triplets (row, column, value) per block, rows counted within the block.
        parts, lo, hi, kinds, index = [], [], [], [], []

        def add(block, low, high, kind, which):
            r, c, v, size = block
            parts.append((r + sum(p[3] for p in parts), c, v, size))
            lo.append(np.broadcast_to(np.asarray(low, float), (size,)))
            hi.append(np.broadcast_to(np.asarray(high, float), (size,)))
            kinds.append(np.full(size, _KINDS.index(kind)))
            index.append(np.broadcast_to(which, (size,)))

        def entry(column):
            return np.zeros(1, int), np.array([column]), np.ones(1), 1

        k = np.arange(n)
        # Dynamics (equalities).
        add((np.tile(k, 4), np.concatenate([m + k + 1, m + k, 2 * m + k, 2 * m + k + 1]),
             np.concatenate([np.ones(n), -np.ones(n), -h / 2, -h / 2]), n), 0.0, 0.0,
            "dynamics", k)
        add((np.tile(k, 5), np.concatenate([k + 1, k, m + k, 2 * m + k, 2 * m + k + 1]),
             np.concatenate([np.ones(n), -np.ones(n), -h, -h**2 / 3, -h**2 / 6]), n),
            0.0, 0.0, "dynamics", k)
        add(entry(0), qp.start.s, qp.start.s, "start", 0)
        add(entry(m), qp.start.v, qp.start.v, "start", 0)
        if qp.start.a is not None:
            add(entry(2 * m), qp.start.a, qp.start.a, "start", 0)
        self.goal_row = sum(p[3] for p in parts)
        goal = (-np.inf, np.inf) if self.open_end else (qp.s_end, qp.s_end)
        add(entry(n), *goal, "goal", 0)
        watched = np.flatnonzero(self.watched)
        v_low, v_high = self._speed_bounds()
        add(self._triplets(self.sample_k[watched], self.sample_tau[watched], "v"),
            v_low[watched], v_high[watched], "speed", watched)
        dipping = np.flatnonzero(self.dipping)
        if dipping.size:
            add(self._dip_triplets(dipping), 0.0, np.inf, "speed",
                np.concatenate([dipping, dipping + 1]))
        a_max = b.a_max * (1 - QP_TIGHTEN_RTOL)
        add((np.arange(m), 2 * m + np.arange(m), np.ones(m), m), -a_max, a_max, "accel",
            np.arange(m))
        if b.j_max is not None:
            j_max = b.j_max * (1 - QP_TIGHTEN_RTOL)
            add((np.tile(k, 2), np.concatenate([2 * m + k + 1, 2 * m + k]),
                 np.concatenate([1 / h, -1 / h]), n), -j_max, j_max, "jerk", k)
        times, c_lo, c_hi, columns = qp.corridor.bounds(self.t[-1])
        times, c_lo, c_hi, columns = times[:-1], c_lo[:-1], c_hi[:-1], columns[:-1]
        if np.any(c_lo > c_hi):
            bad = int(np.argmax(c_lo > c_hi))
            self.failure = self._describe(("corridor", tuple(columns[bad]), times[bad]))
            # Closed before the last interval: closed for every later arrival too.
            self.final = bool(times[bad] < self.t[-2])
            return False
        last = int(qp.corridor.column(self.t[-1]))
        if not (self.open_end or qp.corridor.lo[last] <= qp.s_end <= qp.corridor.hi[last]):
            self.failure = self._describe(("corridor", (last, last), self.t[-1]))
            return False
        self._corridor_rows = columns, times
        if times.size:
            ck = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, n - 1)
            shrink = QP_TIGHTEN_RTOL * max(qp.s_end, 1.0)
            add(self._triplets(ck, times - self.t[ck], "s"), c_lo + shrink, c_hi - shrink,
                "corridor", np.arange(times.size))
        self.kinds, self.index = np.concatenate(kinds), np.concatenate(index)
        A = sp.csr_matrix((np.concatenate([p[2] for p in parts]),
                           (np.concatenate([p[0] for p in parts]),
                            np.concatenate([p[1] for p in parts]))),
                          shape=(sum(p[3] for p in parts), 3 * m))
        return A, np.concatenate(lo), np.concatenate(hi)

    def _dip_triplets(self, samples: np.ndarray):
        """Rows ``v_i - (dt_i^2 / 8) j_k >= 0`` and the same for ``v_{i+1}``, per sample
        ``i`` (its step of ``dt_i`` to the next sample lies in interval k, of jerk
        ``j_k``): with ``v >= 0`` at both ends they keep the step's speed >= 0, since a
        quadratic dips below its chord by at most ``j dt^2 / 8``."""
        m = self.n + 1
        k = self.sample_k[samples]
        step = np.diff(self._sample_times())[samples]
        c = step**2 / (8 * self.h[k])
        pairs = np.concatenate([samples, samples + 1])
        r, cols, vals, size = self._triplets(self.sample_k[pairs], self.sample_tau[pairs], "v")
        # The sample after a knot's last step belongs to the next interval (tau = 0 there,
        # its row then reads v_{k+1} alone): the jerk is interval k's in both rows.
        kk, cc = np.concatenate([k, k]), np.concatenate([c, c])
        rows = np.arange(size)
        return (np.concatenate([r, rows, rows]),
                np.concatenate([cols, 2 * m + kk + 1, 2 * m + kk]),
                np.concatenate([vals, -cc, cc]), size)

    def _dips(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The samples (without their dip rows yet) whose step to the next sample dips
        below v = 0 in solution ``x`` (speeds ``v`` at the samples; beyond half the
        verifier's tolerance), when the object may stop (``v_min = 0``: no room is kept
        below the speed bound)."""
        b, m = self.qp.limits, self.n + 1
        found = np.zeros(self.sample_k.size, dtype=bool)
        if b.v_min > 0 or self.sample_k.size < 2:
            return found
        k, tau = self.sample_k[:-1], self.sample_tau[:-1]
        j = (x[2 * m + k + 1] - x[2 * m + k]) / self.h[k]
        a = x[2 * m + k] + j * tau
        step = np.diff(self._sample_times())
        with np.errstate(divide="ignore", invalid="ignore"):
            at = np.clip(np.where(j > 0, -a / j, 0.0), 0.0, step)
        lowest = v[:-1] + at * (a + 0.5 * j * at)
        found[:-1] = ~self.dipping[:-1] & (lowest < -0.5 * LIMIT_RTOL * b.v_max)
        return found

    def _label(self, row: int):
        """What constraint ``row`` bounds: ``"dynamics"``, ``"start"``, ``"goal"``, or
        ``(kind, i)`` for a speed sample, a knot's acceleration or an interval's jerk, or
        ``("corridor", (column of its lower bound, of its upper), time)``."""
        kind, i = _KINDS[self.kinds[row]], int(self.index[row])
        if kind in ("dynamics", "start", "goal"):
            return kind
        if kind == "corridor":
            columns, times = self._corridor_rows
            return kind, tuple(columns[i].tolist()), float(times[i])
        return kind, i

    def _speed_rows(self) -> sp.csr_matrix:
        """Rows mapping x to the speed at every sample (built once)."""
        if self._speeds is None:
            r, c, v, size = self._triplets(self.sample_k, self.sample_tau, "v")
            self._speeds = sp.csr_matrix((v, (r, c)), shape=(size, 3 * (self.n + 1)))
        return self._speeds

    def _speed_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The speed bounds per sample, with room for the bump a jerk makes between
        samples (so they hold in between too) and the tightening."""
        b = self.qp.limits
        # Without j_max, |a| <= a_max at both knots bounds the jerk of interval k by
        # 2 a_max / h_k.
        j_bound = b.j_max if b.j_max is not None else 2 * b.a_max / self.h[self.sample_k]
        shrink = j_bound * self.qp.sample_dt**2 / 8 + QP_TIGHTEN_RTOL * b.v_max
        high = np.minimum(b.v_max, self.caps) - shrink
        low = np.full(high.size, b.v_min + shrink if b.v_min > 0 else 0.0)
        return low, high

    def _missed_speeds(self, v: np.ndarray) -> np.ndarray:
        """The unwatched samples where a solution of speeds ``v`` at the samples breaks
        its speed bound: above by more than half the tightening (within it, the true
        bound holds), below at all when the bound is a stop (``v_min = 0`` has no
        tightening)."""
        low, high = self._speed_bounds()
        slack = 0.5 * QP_TIGHTEN_RTOL * self.qp.limits.v_max
        below = low - (slack if self.qp.limits.v_min > 0 else 0.0)
        return ~self.watched & ((v > high + slack) | (v < below))

    def _objective(self) -> tuple[sp.csc_matrix, np.ndarray]:
        """``(P, q)``: P's upper triangle, built in CSC directly (scipy's sum of the
        speed, acceleration and jerk terms gives the same entries, at a few times the
        cost on a problem this size)."""
        qp, n, m, h = self.qp, self.n, self.n + 1, self.h
        w = np.zeros(m)
        w[:-1] += h / 2
        w[1:] += h / 2
        ws, wa, wj = qp.weights.speed, qp.weights.accel, qp.weights.jerk
        # weight_jerk h_k ((a_{k+1} - a_k) / h_k)^2 = (weight_jerk / h_k) (a_{k+1} - a_k)^2:
        # D'D with D's rows (a_{k+1} - a_k) / sqrt(h_k) adds c_k = 1/h_k to a_k's and
        # a_{k+1}'s diagonal and -c_k between them.
        root = 1 / np.sqrt(h)
        c = root * root  # 1/h_k as D'D forms it, to the bit
        jerk = np.zeros(m)
        jerk[:-1] = c
        jerk[1:] += c
        # A tiny pull on s keeps P positive definite in every direction (s is fixed by the
        # dynamics anyway); it does not change the optimum measurably.
        diagonal = np.concatenate([np.full(m, QP_REGULARISATION), 2 * ws * w,
                                   2 * wa * w + 2 * wj * jerk])
        # Column 2m + k + 1 holds the term between a_k and a_{k+1} above its diagonal.
        counts = np.ones(3 * m, dtype=np.int64)
        counts[2 * m + 1:] = 2
        indptr = np.concatenate([[0], np.cumsum(counts)])
        data = np.empty(indptr[-1])
        rows = np.empty(indptr[-1], dtype=np.int64)
        data[indptr[:-1] + counts - 1] = diagonal
        rows[indptr[:-1] + counts - 1] = np.arange(3 * m)
        data[indptr[2 * m + 1:-1]] = 2 * wj * -c
        rows[indptr[2 * m + 1:-1]] = 2 * m + np.arange(n)
        P = sp.csc_matrix((data, rows, indptr), shape=(3 * m, 3 * m))
        P.eliminate_zeros()  # zero weights leave no entries
        q = np.concatenate([np.zeros(m), -2 * ws * w * qp.v_nominal, np.zeros(m)])
        return P, q

    # -- results -------------------------------------------------------------------------

    def profile(self, x: np.ndarray) -> Profile:
        """Re-integrate ``x``'s accelerations exactly from the fixed start.

        A motion that ends within the solver's accuracy of ``s_end`` gets there exactly
        at its last knot, its last acceleration taking up the rest, so that the arrival
        stays on the sample grid; where that would break a bound (the last interval's
        jerk at ``j_max``, a speed at ``v_min``), the motion is left as it is.
        """
        qp, m, h = self.qp, self.n + 1, self.h
        a = np.clip(x[2 * m:], -qp.limits.a_max, qp.limits.a_max)
        if qp.start.a is not None:
            a[0] = qp.start.a
        v = qp.start.v + np.concatenate([[0.0], np.cumsum(h * (a[:-1] + a[1:]) / 2)])
        s = qp.start.s + np.concatenate(
            [[0.0], np.cumsum(h * v[:-1] + h**2 * (2 * a[:-1] + a[1:]) / 6)])
        motion = Profile(self.t.copy(), s, v, a[:-1], float(self.t[-1]), qp.s_end,
                         np.diff(a) / h)
        if self.open_end or abs(s[-1] - qp.s_end) > QP_REACH_RTOL * max(qp.s_end, 1.0):
            return motion
        step = 6.0 * (qp.s_end - s[-1]) / h[-1] ** 2
        a, v, s = a.copy(), v.copy(), s.copy()
        a[-1] += step
        v[-1] += h[-1] * step / 2
        s[-1] = qp.s_end
        if abs(a[-1]) > qp.limits.a_max:
            return motion
        exact = Profile(self.t.copy(), s, v, a[:-1], float(self.t[-1]), qp.s_end,
                        np.diff(a) / h)
        return exact if self._meets_bounds(exact) else motion

    def _sample_s(self, profile: Profile) -> np.ndarray:
        k, tau = self.sample_k, self.sample_tau
        return profile.s[k] + tau * (profile.v[k] + tau * (0.5 * profile.a[k]
                                                           + tau * profile.jerk[k] / 6))

    def holds(self, profile: Profile) -> bool:
        """Whether the re-integrated motion meets every bound exactly (at the samples)."""
        ok = self._meets_bounds(profile)
        if not ok:
            self.failure = "the solver's answer misses a bound after re-integration"
        return ok

    def _meets_bounds(self, profile: Profile) -> bool:
        """:meth:`holds`, with no failure recorded."""
        qp, b = self.qp, self.qp.limits
        k, tau = self.sample_k, self.sample_tau
        v = profile.v[k] + tau * (profile.a[k] + 0.5 * profile.jerk[k] * tau)
        s = self._sample_s(profile)
        ok = (np.all(v <= np.minimum(b.v_max, self.caps)) and np.all(v >= b.v_min)
              and abs(profile.s[-1] - qp.s_end) <= SAMPLE_RTOL * max(qp.s_end, 1.0)
              and np.all(np.diff(s) >= -SAME_POINT))
        if b.j_max is not None:
            ok = ok and np.all(np.abs(profile.jerk) <= b.j_max)
        times, c_lo, c_hi, _ = qp.corridor.bounds(self.t[-1])
        kk = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, self.n - 1)
        tt = times - self.t[kk]
        sc = profile.s[kk] + tt * (profile.v[kk] + tt * (0.5 * profile.a[kk]
                                                         + tt * profile.jerk[kk] / 6))
        tol = QP_BOUND_RTOL * max(qp.s_end, 1.0)
        return bool(ok and np.all(sc >= c_lo - tol) and np.all(sc <= c_hi + tol))

    def _explain(self, weights: np.ndarray | None, equality: np.ndarray) -> str:
        """The reason for an infeasibility certificate of signed row ``weights`` (> 0: the
        upper bound): what a user can change that takes part in it, the heaviest corridor
        row and the heaviest limit (``equality`` rows, the dynamics, start and goal, only
        when no bound does)."""
        if weights is None:
            return self._describe(None)
        size = np.abs(weights)
        support = _support(size) & ~equality
        corridor = self.kinds == _KINDS.index("corridor")
        rows = [int(np.argmax(np.where(part, size, 0.0)))
                for part in (support & corridor, support & ~corridor) if part.any()]
        if not rows:
            return self._describe(self._label(int(np.argmax(size))))
        return ", and ".join(self._describe(self._label(row), upper=bool(weights[row] > 0))
                             for row in rows)

    def _describe(self, label, upper: bool | None = None) -> str:
        """A row's ``label`` in words; for the corridor, its ``upper`` or lower edge
        (None: the side with an obstacle, for a run that closed)."""
        qp, b = self.qp, self.qp.limits
        if label is None or label in ("dynamics", "start", "goal"):
            return (f"no motion within v in [{b.v_min:g}, {b.v_max:g}], |a| <= {b.a_max:g}"
                    + (f", |j| <= {b.j_max:g}" if b.j_max is not None else "")
                    + f" reaches s={qp.s_end:g} by t={self.t[-1]:.2f} s")
        kind = label[0]
        if kind == "corridor":
            _, (below, above), time = label
            c = qp.corridor
            if upper is None:
                upper = c.above[above] >= 0 or not np.isfinite(c.lo[below])
            # The edge ahead of the object (upper) or behind it, and who makes it.
            column = above if upper else below
            owner = c.above[column] if upper else c.below[column]
            who = f"'{c.obstacle_names[owner]}'" if owner >= 0 else "the STG's edge"
            edge = float(c.hi[column] if upper else c.lo[column])
            x, y = qp.path.position(np.array(min(max(edge, 0.0), qp.path.length)))
            return (f"the corridor binds at t={time:.2f} s near s={edge:.1f} "
                    f"({x:.1f}, {y:.1f}): {who}")
        if kind == "speed":
            i = label[1]
            t = self.t[self.sample_k[i]] + self.sample_tau[i]
            limit = ("a_lat_max" if self.caps[i] < b.v_max else "v_max/v_min")
            return f"the speed limit ({limit}) binds at t={t:.2f} s"
        if kind == "accel":
            return f"the acceleration limit a_max={b.a_max:g} binds at t={self.t[label[1]]:.2f} s"
        return f"the jerk limit j_max={b.j_max:g} binds at t={self.t[label[1]]:.2f} s"


def _caps(path: Route, s_lo: np.ndarray, s_hi: np.ndarray, a_lat_max: float) -> np.ndarray:
    """``sqrt(a_lat_max / kappa)`` with the largest curvature over ``[s_lo, s_hi]``."""
    kappa = path.max_curvature(np.minimum(s_lo, s_hi), np.maximum(s_lo, s_hi))
    with np.errstate(divide="ignore"):
        return np.where(kappa > 0, np.sqrt(a_lat_max / np.where(kappa > 0, kappa, 1.0)),
                        np.inf)


def _solve(P, q, A, low, high, solver: str, warm: np.ndarray | None = None):
    """Solve ``min x'Px/2 + q'x`` s.t. ``low <= Ax <= high``: ``(x, None)``, or ``(None,
    weights)`` when infeasible: the weight of each row of ``A`` in the solver's
    infeasibility certificate (None when it gives none).

    ``warm``: a starting point for OSQP (Clarabel, an interior-point method, has none).
    """
    if solver == "osqp":
        return _solve_osqp(P, q, A, low, high, warm)
    return _solve_clarabel(P, q, A, low, high)


def _solve_clarabel(P, q, A, low, high):
    import clarabel

    eq = np.flatnonzero(low == high)
    up = np.flatnonzero((high != low) & np.isfinite(high))
    dn = np.flatnonzero((high != low) & np.isfinite(low))
    # Equalities, upper bounds, then lower bounds as -A x <= -low: one row selection.
    stacked = sp.csr_matrix(A)[np.concatenate([eq, up, dn])]
    sign = np.concatenate([np.ones(eq.size + up.size), -np.ones(dn.size)])
    stacked.data *= np.repeat(sign, np.diff(stacked.indptr))
    stacked = stacked.tocsc()
    b = np.concatenate([low[eq], high[up], -low[dn]])
    P = sp.csc_matrix(P)
    cones = [clarabel.ZeroConeT(eq.size), clarabel.NonnegativeConeT(up.size + dn.size)]
    # Without iterative refinement the same iterations take about two thirds of the time
    # here and hold the bounds and the goal row to ~1e-9 (the goal: see _Problem.profile);
    # with it only when a solve stalls.
    for refined in (False, True):
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.iterative_refinement_enable = refined
        result = clarabel.DefaultSolver(P, q, stacked, b, cones, settings).solve()
        status = str(result.status)
        if status in ("Solved", "AlmostSolved"):
            return np.asarray(result.x), None
        if "Infeasible" in status:
            break
    # Signed by the side: > 0 on an upper bound, < 0 on a lower one.
    z = np.asarray(result.z)
    weights = np.zeros(low.size)
    np.add.at(weights, np.concatenate([eq, up, dn]),
              np.concatenate([z[:eq.size + up.size], -z[eq.size + up.size:]]))
    return None, weights if np.all(np.isfinite(weights)) and weights.any() else None


def _support(weights: np.ndarray) -> np.ndarray:
    """The rows that take part in a certificate: weight above ``QP_CERTIFICATE_RTOL`` of
    the largest."""
    return weights > QP_CERTIFICATE_RTOL * weights.max()


def _solve_osqp(P, q, A, low, high, warm):
    import osqp

    problem = osqp.OSQP()
    problem.setup(P=sp.csc_matrix(P), q=q, A=sp.csc_matrix(A), l=low, u=high, verbose=False,
                  polishing=True, eps_abs=QP_SOLVER_EPS, eps_rel=QP_SOLVER_EPS,
                  max_iter=200_000, warm_starting=warm is not None)
    if warm is not None:
        problem.warm_start(x=warm)
    result = problem.solve(raise_error=False)
    status = str(result.info.status).lower()
    if "solved" in status and "inaccurate" not in status and "un" not in status:
        return np.asarray(result.x), None
    if result.y is not None:
        weights = np.asarray(result.y)  # > 0 on an upper bound, as Clarabel's above
        return None, weights if np.all(np.isfinite(weights)) and weights.any() else None
    return None, None
