"""The optimal profile: a piecewise-jerk QP inside the corridor the front chose.

Model. Knots ``t_k = t_0 + k h`` (``h`` the control cycle; the last knot is the arrival,
so the last interval may be shorter or up to 1.25 h long), with ``s_k, v_k, a_k`` at each
knot and constant jerk ``j_k = (a_{k+1} - a_k) / h_k`` between knots. The dynamics are the
exact integrals of constant jerk,

    v_{k+1} = v_k + h_k (a_k + a_{k+1}) / 2,
    s_{k+1} = s_k + h_k v_k + h_k^2 (2 a_k + a_{k+1}) / 6,

and ``s, v`` at any instant are linear in the knot values, so every constraint is linear:

- ``v_min <= v <= v_max`` at every plan sample (``sample_dt``), tightened by the largest
  bump between samples a jerk can make (``|j| sample_dt^2 / 8``), so the bound also holds
  in between;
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
feasible time nearest to it. ``earliest``: the earliest feasible arrival, found by growing
steps from the closed-form free-path optimum and then bisection, smoothed by the same
objective. Every solution is re-integrated from the fixed start with its accelerations
clipped to ``a_max``, so the dynamics hold exactly; the bounds hold to the solver's
accuracy plus the small tightening ``tolerances.QP_TIGHTEN_RTOL``, and the result is
checked against every bound before it is returned.

Solver: Clarabel (interior point) by default: it solves these QPs to ~1e-8 and detects
infeasibility reliably. OSQP (ADMM, ``solver="osqp"``) is supported with polishing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from tigrid.model.geometry import Route
from tigrid.planning.corridor import Corridor
from tigrid.planning.profile import Profile
from tigrid.tolerances import (
    COUNT,
    QP_BOUND_RTOL,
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


@dataclass(frozen=True)
class Bounds:
    """Limits of the optimal profile (length units, seconds); None: no limit."""

    v_min: float
    v_max: float
    a_max: float
    j_max: float | None = None
    a_lat_max: float | None = None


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
    bounds : Bounds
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
                 bounds: Bounds, weights: Weights, v_nominal: float, cycle: float,
                 sample_dt: float, solver: str = "clarabel",
                 guess: tuple[np.ndarray, np.ndarray] | None = None):
        self.corridor, self.path, self.start, self.s_end = corridor, path, start, s_end
        self.bounds, self.weights, self.v_nominal = bounds, weights, v_nominal
        self.cycle, self.sample_dt, self.solver = cycle, sample_dt, solver
        self.solves = 0
        self.last_failure = "no arrival time tried"
        # Where the motion is expected to be, (t, s): the lateral speed caps are taken
        # around it, and every solve moves it to its own solution.
        self.guess = guess

    # -- arrival searches ----------------------------------------------------------------

    def earliest(self, t_min: float, t_max: float, on_cycle: bool) -> Profile:
        """The earliest feasible arrival in ``[t_min, t_max]``, smoothed.

        ``on_cycle``: arrive at a knot time (legs that another leg follows).
        """
        lower, t_max = self._window(t_min, t_max, on_cycle)
        best = self.solve(lower)
        if best is not None:
            return best
        # Steps no longer than an eighth of the window: near its end an object too fast to
        # stop before it has only a short window of arrival times.
        step = min(self.cycle, max((t_max - lower) / 8, 1e-3 * self.cycle))
        t_bad, t_good = lower, None
        while t_good is None:
            t_try = self._round(t_bad + step, on_cycle, up=True)
            if t_try > t_max + SAME_TIME:
                t_try = t_max
            best = self.solve(t_try)
            if best is not None:
                t_good = t_try
            elif t_try >= t_max - SAME_TIME:
                raise Infeasible(self.last_failure)
            else:
                t_bad, step = t_try, 2 * step
        return self._bisect(t_good, best, t_bad, on_cycle)

    def on_time(self, desired: float, t_min: float, t_max: float, on_cycle: bool) -> Profile:
        """Arrival at ``desired`` when feasible, else at the nearest feasible time.

        Below ``desired`` that is the boundary between the earliest arrival and it (found by
        bisection); above it, steps that double from one cycle (then bisection), as far as
        the nearest one below.
        """
        lower, upper = self._window(t_min, t_max, on_cycle)
        desired = min(max(desired, lower), upper)
        target = self._round(desired, on_cycle, up=False)
        found = self.solve(target) if target > self.start.t else None
        if found is not None:
            return found
        earliest = self.earliest(t_min, t_max, on_cycle)
        t_early = float(earliest.t[-1])
        if target <= t_early:
            return earliest
        below = self._bisect(t_early, earliest, target, on_cycle)
        gap = target - float(below.t[-1])
        step, t_bad = self.cycle, target
        while step < gap and target + step <= t_max:
            t_try = self._round(target + step, on_cycle, up=True)
            above = self.solve(t_try)
            if above is not None:
                above = self._bisect(t_try, above, t_bad, on_cycle)
                return above if float(above.t[-1]) - target < gap else below
            t_bad, step = t_try, 2 * step
        return below

    def _bisect(self, t_good: float, best: Profile, t_bad: float, on_cycle: bool) -> Profile:
        """The feasible arrival nearest to ``t_bad`` (infeasible) from ``t_good``
        (feasible, with solution ``best``), by bisection."""
        tol = (1.0 if on_cycle else _BISECT_CYCLES) * self.cycle
        while abs(t_good - t_bad) > tol + SAME_TIME:
            mid = self._round(0.5 * (t_bad + t_good), on_cycle, up=False)
            if abs(mid - t_bad) < SAME_TIME or abs(mid - t_good) < SAME_TIME:
                break
            candidate = self.solve(mid)
            if candidate is None:
                t_bad = mid
            else:
                t_good, best = mid, candidate
        return best

    def _window(self, t_min: float, t_max: float, on_cycle: bool) -> tuple[float, float]:
        """Arrival times that the free path allows within ``[t_min, t_max]`` (closed forms
        under ``a_max`` and the speed limits; corridor and jerk only shrink it)."""
        length, b = self.s_end - self.start.s, self.bounds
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
        h = self._intervals(t_arr)
        for _ in range(_LATERAL_ROUNDS):
            problem = _Problem(self, h)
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
    """One QP: knots fixed by the interval lengths ``h``."""

    def __init__(self, qp: LegQP, h: np.ndarray):
        self.qp, self.h = qp, h
        self.n = h.size
        self.t = qp.start.t + np.concatenate([[0.0], np.cumsum(h)])
        self.t[-1] = qp.start.t + (self.n - 1) * qp.cycle + h[-1]
        self.failure = ""
        # Sample offsets in each interval (knot k's own sample first); the arrival knot
        # is the last sample.
        per = [np.arange(0.0, hk - SAME_TIME, qp.sample_dt) for hk in h]
        self.sample_k = np.concatenate([np.full(p.size, k) for k, p in enumerate(per)]
                                       + [[self.n - 1]]).astype(int)
        self.sample_tau = np.concatenate(per + [[h[-1]]])
        self.caps = self._lateral_caps()

    # -- linear maps from x = [s_0..s_n, v_0..v_n, a_0..a_n] ---------------------------

    def _rows(self, k: np.ndarray, tau: np.ndarray, what: str) -> sp.csr_matrix:
        """Rows mapping x to s or v at time ``t_k + tau`` inside interval k."""
        m = self.n + 1
        h = self.h[k]
        r = np.arange(k.size)
        if what == "v":
            cols = [m + k, 2 * m + k, 2 * m + k + 1]
            vals = [np.ones_like(tau), tau - tau**2 / (2 * h), tau**2 / (2 * h)]
        else:
            cols = [k, m + k, 2 * m + k, 2 * m + k + 1]
            vals = [np.ones_like(tau), tau, tau**2 / 2 - tau**3 / (6 * h), tau**3 / (6 * h)]
        return sp.csr_matrix((np.concatenate(vals), (np.tile(r, len(cols)),
                                                     np.concatenate(cols))),
                             shape=(k.size, 3 * m))

    def _sample_times(self) -> np.ndarray:
        return self.t[self.sample_k] + self.sample_tau

    def _window(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stretch a motion near positions ``s`` may use: half a cycle at ``v_max``."""
        reach = 0.5 * self.qp.bounds.v_max * self.qp.cycle
        return s - reach, s + reach

    def _lateral_caps(self) -> np.ndarray:
        """Speed caps per sample from the largest curvature around the expected positions
        (the previous solution or the traced path, else constant speed to the goal)."""
        b, qp = self.qp.bounds, self.qp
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
        b = self.qp.bounds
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

    def solve(self) -> np.ndarray | None:
        qp, b, n, m = self.qp, self.qp.bounds, self.n, self.n + 1
        h = self.h
        rows, lo, hi, labels = [], [], [], []

        def add(block, low, high, label):
            rows.append(block)
            lo.append(np.broadcast_to(np.asarray(low, float), (block.shape[0],)))
            hi.append(np.broadcast_to(np.asarray(high, float), (block.shape[0],)))
            labels.extend(label if isinstance(label, list) else [label] * block.shape[0])

        k = np.arange(n)
        eye = sp.identity(3 * m, format="csr")
        # Dynamics (equalities).
        dyn_v = sp.csr_matrix((np.concatenate([np.ones(n), -np.ones(n), -h / 2, -h / 2]),
                               (np.tile(k, 4), np.concatenate([m + k + 1, m + k, 2 * m + k,
                                                               2 * m + k + 1]))),
                              shape=(n, 3 * m))
        dyn_s = sp.csr_matrix((np.concatenate([np.ones(n), -np.ones(n), -h, -h**2 / 3,
                                               -h**2 / 6]),
                               (np.tile(k, 5), np.concatenate([k + 1, k, m + k, 2 * m + k,
                                                               2 * m + k + 1]))),
                              shape=(n, 3 * m))
        add(dyn_v, 0.0, 0.0, "dynamics")
        add(dyn_s, 0.0, 0.0, "dynamics")
        add(eye[[0]], qp.start.s, qp.start.s, "start")
        add(eye[[m]], qp.start.v, qp.start.v, "start")
        if qp.start.a is not None:
            add(eye[[2 * m]], qp.start.a, qp.start.a, "start")
        add(eye[[n]], qp.s_end, qp.s_end, "goal")
        # Speed at every sample, with room for the bump a jerk makes between samples.
        j_bound = b.j_max if b.j_max is not None else 2 * b.a_max / float(h.min())
        bump = j_bound * qp.sample_dt**2 / 8
        v_rows = self._rows(self.sample_k, self.sample_tau, "v")
        v_top = np.minimum(b.v_max, self.caps)
        v_shrink = bump + QP_TIGHTEN_RTOL * b.v_max
        add(v_rows, b.v_min + v_shrink if b.v_min > 0 else 0.0, v_top - v_shrink,
            [("speed", i) for i in range(v_rows.shape[0])])
        a_max = b.a_max * (1 - QP_TIGHTEN_RTOL)
        add(eye[2 * m:], -a_max, a_max, [("accel", i) for i in range(m)])
        if b.j_max is not None:
            jerk = sp.csr_matrix((np.concatenate([1 / h, -1 / h]),
                                  (np.tile(k, 2), np.concatenate([2 * m + k + 1, 2 * m + k]))),
                                 shape=(n, 3 * m))
            j_max = b.j_max * (1 - QP_TIGHTEN_RTOL)
            add(jerk, -j_max, j_max, [("jerk", i) for i in range(n)])
        times, c_lo, c_hi, columns = qp.corridor.bounds(self.t[-1])
        times, c_lo, c_hi, columns = times[:-1], c_lo[:-1], c_hi[:-1], columns[:-1]
        if np.any(c_lo > c_hi):
            bad = int(np.argmax(c_lo > c_hi))
            self.failure = self._describe(("corridor", int(columns[bad]), times[bad]))
            return None
        last = int(qp.corridor.column(self.t[-1]))
        if not qp.corridor.lo[last] <= qp.s_end <= qp.corridor.hi[last]:
            self.failure = self._describe(("corridor", last, self.t[-1]))
            return None
        if times.size:
            ck = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, n - 1)
            shrink = QP_TIGHTEN_RTOL * max(qp.s_end, 1.0)
            add(self._rows(ck, times - self.t[ck], "s"), c_lo + shrink, c_hi - shrink,
                [("corridor", int(c), float(tc)) for c, tc in zip(columns, times, strict=True)])
        A = sp.vstack(rows, format="csc")
        low, high = np.concatenate(lo), np.concatenate(hi)
        P, q = self._objective()
        self.labels = labels
        x, culprit = _solve(P, q, A, low, high, qp.solver)
        qp.solves += 1
        if x is None:
            self.failure = self._describe(labels[culprit] if culprit is not None else None)
        return x

    def _objective(self) -> tuple[sp.csc_matrix, np.ndarray]:
        qp, n, m, h = self.qp, self.n, self.n + 1, self.h
        w = np.zeros(m)
        w[:-1] += h / 2
        w[1:] += h / 2
        ws, wa, wj = qp.weights.speed, qp.weights.accel, qp.weights.jerk
        diag = np.concatenate([np.zeros(m), 2 * ws * w, 2 * wa * w])
        # weight_jerk h_k ((a_{k+1} - a_k) / h_k)^2 = (weight_jerk / h_k) (a_{k+1} - a_k)^2
        D = sp.csr_matrix((np.concatenate([1 / np.sqrt(h), -1 / np.sqrt(h)]),
                           (np.tile(np.arange(n), 2),
                            np.concatenate([2 * m + np.arange(1, m), 2 * m + np.arange(n)]))),
                          shape=(n, 3 * m))
        P = sp.diags(diag) + 2 * wj * (D.T @ D)
        q = np.concatenate([np.zeros(m), -2 * ws * w * qp.v_nominal, np.zeros(m)])
        # A tiny pull on s keeps P positive definite in every direction (s is fixed by the
        # dynamics anyway); it does not change the optimum measurably.
        P = P + sp.diags(np.concatenate([np.full(m, QP_REGULARISATION), np.zeros(2 * m)]))
        return sp.csc_matrix(sp.triu(P)), q

    # -- results -------------------------------------------------------------------------

    def profile(self, x: np.ndarray) -> Profile:
        """Re-integrate ``x``'s accelerations exactly from the fixed start."""
        qp, m, h = self.qp, self.n + 1, self.h
        a = np.clip(x[2 * m:], -qp.bounds.a_max, qp.bounds.a_max)
        if qp.start.a is not None:
            a[0] = qp.start.a
        v = qp.start.v + np.concatenate([[0.0], np.cumsum(h * (a[:-1] + a[1:]) / 2)])
        s = qp.start.s + np.concatenate(
            [[0.0], np.cumsum(h * v[:-1] + h**2 * (2 * a[:-1] + a[1:]) / 6)])
        return Profile(self.t.copy(), s, v, a[:-1], float(self.t[-1]), qp.s_end,
                       np.diff(a) / h)

    def _sample_s(self, profile: Profile) -> np.ndarray:
        k, tau = self.sample_k, self.sample_tau
        return profile.s[k] + tau * (profile.v[k] + tau * (0.5 * profile.a[k]
                                                           + tau * profile.jerk[k] / 6))

    def holds(self, profile: Profile) -> bool:
        """Whether the re-integrated motion meets every bound exactly (at the samples)."""
        qp, b = self.qp, self.qp.bounds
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
        ok = ok and np.all(sc >= c_lo - tol) and np.all(sc <= c_hi + tol)
        if not ok:
            self.failure = "the solver's answer misses a bound after re-integration"
        return bool(ok)

    def _describe(self, label) -> str:
        qp, b = self.qp, self.qp.bounds
        if label is None or label in ("dynamics", "start", "goal"):
            return (f"no motion within v in [{b.v_min:g}, {b.v_max:g}], |a| <= {b.a_max:g}"
                    + (f", |j| <= {b.j_max:g}" if b.j_max is not None else "")
                    + f" reaches s={qp.s_end:g} by t={self.t[-1]:.2f} s")
        kind = label[0]
        if kind == "corridor":
            _, column, time = label
            c = qp.corridor
            owner = c.above[column] if c.above[column] >= 0 else c.below[column]
            who = f"'{c.obstacle_names[owner]}'" if owner >= 0 else "the STG's edge"
            x, y = qp.path.position(np.array(min(max(c.lo[column], 0.0), qp.path.length)))
            return (f"the corridor binds at t={time:.2f} s near s={c.lo[column]:.1f} "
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


def _solve(P, q, A, low, high, solver: str):
    """Solve ``min x'Px/2 + q'x`` s.t. ``low <= Ax <= high``: (x or None, culprit row)."""
    if solver == "osqp":
        return _solve_osqp(P, q, A, low, high)
    return _solve_clarabel(P, q, A, low, high)


def _solve_clarabel(P, q, A, low, high):
    import clarabel

    eq = np.flatnonzero(low == high)
    up = np.flatnonzero((high != low) & np.isfinite(high))
    dn = np.flatnonzero((high != low) & np.isfinite(low))
    A = sp.csr_matrix(A)
    stacked = sp.vstack([A[eq], A[up], -A[dn]], format="csc")
    b = np.concatenate([low[eq], high[up], -low[dn]])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(sp.csc_matrix(P), q, stacked, b,
                                    [clarabel.ZeroConeT(eq.size),
                                     clarabel.NonnegativeConeT(up.size + dn.size)], settings)
    result = solver.solve()
    status = str(result.status)
    if status in ("Solved", "AlmostSolved"):
        return np.asarray(result.x), None
    z = np.abs(np.asarray(result.z))
    order = np.concatenate([eq, up, dn])
    return None, int(order[int(np.argmax(z))]) if z.size else None


def _solve_osqp(P, q, A, low, high):
    import osqp

    problem = osqp.OSQP()
    problem.setup(P=sp.csc_matrix(P), q=q, A=sp.csc_matrix(A), l=low, u=high, verbose=False,
                  polishing=True, eps_abs=QP_SOLVER_EPS, eps_rel=QP_SOLVER_EPS,
                  max_iter=200_000)
    result = problem.solve(raise_error=False)
    status = str(result.info.status).lower()
    if "solved" in status and "inaccurate" not in status and "un" not in status:
        return np.asarray(result.x), None
    if result.y is not None and np.all(np.isfinite(result.y)):
        return None, int(np.argmax(np.abs(result.y)))
    return None, None
