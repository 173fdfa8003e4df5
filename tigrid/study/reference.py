"""An independent reference for speed profiles: dynamic programming over (t, s, v).

It shares no code with tigrid's planning or checking: its own path evaluation (from the
scenario's segments), its own obstacle motions and its own collision test. It judges the
planner, so it must not inherit the planner's mistakes.

Search. Time steps of ``dt`` from the robot's start (at its nominal speed). From each state
``(s, v)`` every acceleration of ``n_accel`` levels in ``[-a_max, a_max]`` is held for one
step, exactly: where the speed would leave ``[v_min, v_max]`` it stops at the bound and
holds it for the rest of the step (still ``|a| <= a_max``). States are merged in cells of
``ds`` x ``dv``, keeping the one furthest along (then the fastest). A transition counts
only when it is proven collision-free: on ``substeps`` sub-intervals the centre distance
``d`` to every obstacle satisfies ``(d_a + d_b - (v_robot + v_obstacle) tau) / 2 >=
R_i + R_j`` (the distance changes at most at the sum of the speeds), with the obstacle at
its position clamped into its presence (it vanishes after arrival, as the robot does once
it reaches its goal, which ends the check at that instant).

Every motion it finds is feasible (within the limits and collision-free in continuous
time), so its earliest arrival is an upper bound of the true optimum and its on-time error a
bound of the best achievable, on a lattice as fine as the parameters make it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tigrid.model.scenario import Arc, ObjectSpec


@dataclass(frozen=True)
class Reference:
    """What the search found for one robot.

    Attributes
    ----------
    earliest : float
        Earliest arrival, seconds (``inf``: no motion found within the horizon).
    arrivals : ndarray
        Every arrival time found (sorted): the best on-time error is the distance from the
        desired arrival to the nearest one.
    states : int
        States expanded (a measure of the work).
    """

    earliest: float
    arrivals: np.ndarray
    states: int

    def on_time_error(self, desired: float) -> float:
        """Smallest |arrival - desired| found (``inf`` when nothing arrives)."""
        if self.arrivals.size == 0:
            return math.inf
        return float(np.min(np.abs(self.arrivals - desired)))


class _Route:
    """A chain of lines and arcs by arc length; positions for any array of s (clipped)."""

    def __init__(self, start, segments):
        self.pieces = []
        point, s0 = (float(start[0]), float(start[1])), 0.0
        for seg in segments:
            if isinstance(seg, Arc):
                cx, cy = seg.centre
                r = math.hypot(point[0] - cx, point[1] - cy)
                a0 = math.atan2(point[1] - cy, point[0] - cx)
                turn = math.radians(seg.sweep)
                length = r * abs(turn)
                self.pieces.append(("arc", s0, length, (cx, cy, r, a0, math.copysign(1, turn))))
                end = (cx + r * math.cos(a0 + turn), cy + r * math.sin(a0 + turn))
            else:
                end = (float(seg.end[0]), float(seg.end[1]))
                length = math.hypot(end[0] - point[0], end[1] - point[1])
                self.pieces.append(("line", s0, length, (point[0], point[1],
                                                         (end[0] - point[0]) / length,
                                                         (end[1] - point[1]) / length)))
            s0 += length
            point = end
        self.length = s0

    def xy(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip(s, 0.0, self.length)
        x, y = np.zeros_like(s), np.zeros_like(s)
        for i, (kind, s0, length, p) in enumerate(self.pieces):
            last = i == len(self.pieces) - 1
            mask = (s >= s0) & ((s < s0 + length) | last)
            u = s[mask] - s0
            if kind == "line":
                x[mask], y[mask] = p[0] + u * p[2], p[1] + u * p[3]
            else:
                cx, cy, r, a0, sign = p
                angle = a0 + sign * u / r
                x[mask], y[mask] = cx + r * np.cos(angle), cy + r * np.sin(angle)
        return x, y


class _Mover:
    """An obstacle: s(t) along its route while present, its speed bound and radius."""

    def __init__(self, route: _Route, radius: float, t0: float, t1: float, speed_bound: float,
                 s_of_t):
        self.route, self.radius, self.t0, self.t1 = route, radius, t0, t1
        self.speed_bound, self.s_of_t = speed_bound, s_of_t

    def xy(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.route.xy(self.s_of_t(np.clip(t, self.t0, self.t1)))


def path_length(obj: ObjectSpec) -> float:
    """Length of an object's path, by this module's own geometry."""
    return _Route(obj.start, obj.path).length


def nominal_mover(obj: ObjectSpec) -> _Mover:
    """An object at constant nominal speed from its start time until its goal."""
    route = _Route(obj.start, obj.path)
    t1 = obj.start_time + route.length / obj.speed
    return _Mover(route, obj.radius, obj.start_time, t1, obj.speed,
                  lambda t: (t - obj.start_time) * obj.speed)


def sampled_mover(obj: ObjectSpec, t, s, v, a, j) -> _Mover:
    """An object moving as plan-file samples say: constant jerk between samples."""
    t, s, v, a = (np.asarray(x, float) for x in (t, s, v, a))
    j = np.zeros_like(t) if j is None else np.asarray(j, float)

    def s_of_t(time):
        k = np.clip(np.searchsorted(t, time, side="right") - 1, 0, t.size - 1)
        tau = time - t[k]
        return s[k] + v[k] * tau + a[k] * tau**2 / 2 + j[k] * tau**3 / 6

    # |v| between samples is at most its sample values plus the bump of the jerk.
    h = np.diff(t).max(initial=0.0)
    bound = float(np.max(np.abs(v)) + np.max(np.abs(a)) * h + np.max(np.abs(j)) * h * h)
    return _Mover(_Route(obj.start, obj.path), obj.radius, float(t[0]), float(t[-1]), bound,
                  s_of_t)


def search(robot: ObjectSpec, movers: list[_Mover], *, horizon: float,
           desired: float | None = None, dt: float = 0.2, n_accel: int = 7,
           ds: float | None = None, dv: float | None = None, substeps: int = 4) -> Reference:
    """Dynamic programming for ``robot`` among ``movers`` (see the module docstring).

    Parameters
    ----------
    robot : ObjectSpec
        A controllable object: start, path, speed, v_min, v_max, a_max, radius.
    movers : list
        What it must avoid (:func:`nominal_mover`, :func:`sampled_mover`).
    horizon : float
        Seconds after its start time to search.
    desired : float, optional
        The desired arrival: the search stops once no later arrival can be nearer to it
        than one found (and, without it, at the first arrival).
    dt, n_accel, ds, dv, substeps
        Lattice: time step, acceleration levels, merge cells (default: the path length /
        200 and the speed range / 30), collision sub-intervals.
    """
    route = _Route(robot.start, robot.path)
    goal = route.length
    ds = ds or goal / 200
    dv = dv or (robot.v_max - robot.v_min) / 30
    accels = np.linspace(-robot.a_max, robot.a_max, n_accel)
    S, V = np.array([0.0]), np.array([float(robot.speed)])
    tau = np.linspace(0.0, dt, substeps + 1)
    arrivals: list[np.ndarray] = []
    expanded = 0
    for step in range(int(math.ceil(horizon / dt))):
        t0 = robot.start_time + step * dt
        expanded += S.size
        s0 = np.repeat(S, accels.size)
        v0 = np.repeat(V, accels.size)
        acc = np.tile(accels, S.size)
        s_tau, v_end, v_peak, t_hit = _advance(s0, v0, acc, tau, robot.v_min, robot.v_max)
        # Sub-intervals after the arrival do not count: the robot has left.
        arrive_k = np.argmax(s_tau >= goal, axis=1)
        arrives = s_tau[:, -1] >= goal
        t_arrive = np.where(arrives, _arrival_time(s0, v0, acc, t_hit, goal), np.inf)
        safe = _safe(route, robot.radius, s_tau, v_peak, t0 + tau, movers,
                     np.where(arrives, arrive_k, substeps))
        if np.any(arrives & safe):
            arrivals.append(t0 + t_arrive[arrives & safe])
            if desired is None:
                break
            best = min(float(np.min(np.abs(a - desired))) for a in arrivals)
            if t0 + dt - desired >= best:
                break
        keep = safe & ~arrives
        S, V = _merge(s_tau[keep, -1], v_end[keep], ds, dv)
        if S.size == 0:
            break
    found = np.sort(np.concatenate(arrivals)) if arrivals else np.array([])
    return Reference(float(found[0]) if found.size else math.inf, found, expanded)


def _advance(s0, v0, acc, tau, v_min, v_max):
    """Positions at the sub-instants ``tau`` (rows: transitions), end speed, peak speed and
    when the speed bound is hit, for constant ``acc`` that stops at a bound and holds it."""
    bound = np.where(acc > 0, v_max, v_min)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_hit = np.where(acc != 0, (bound - v0) / acc, np.inf)
    t_hit = np.maximum(t_hit, 0.0)
    T = tau[None, :]
    ramp = np.minimum(T, t_hit[:, None])
    s = (s0[:, None] + v0[:, None] * ramp + 0.5 * acc[:, None] * ramp**2
         + (v0 + acc * np.minimum(t_hit, tau[-1]))[:, None] * (T - ramp))
    v_end = v0 + acc * np.minimum(t_hit, tau[-1])
    return s, v_end, np.maximum(v0, v_end), t_hit


def _arrival_time(s0, v0, acc, t_hit, goal):
    """Instant within the step when s reaches ``goal``, exactly: during the ramp the root
    of ``s0 + v0 tau + acc tau^2 / 2 = goal`` (in the form that does not cancel), after it
    at the held speed."""
    d = goal - s0
    with np.errstate(divide="ignore", invalid="ignore"):
        ramp = 2.0 * d / (v0 + np.sqrt(np.maximum(v0 * v0 + 2.0 * acc * d, 0.0)))
        s_hit = s0 + v0 * t_hit + 0.5 * acc * t_hit**2
        v_hold = v0 + acc * t_hit
        held = t_hit + (goal - s_hit) / v_hold
    return np.where(np.isfinite(ramp) & (ramp <= t_hit), ramp, held)


def _safe(route, radius, s_tau, v_peak, times, movers, last_k):
    """Proven collision-free on every sub-interval up to ``last_k`` (per transition)."""
    ok = np.ones(s_tau.shape[0], dtype=bool)
    if not movers:
        return ok
    x, y = route.xy(s_tau)
    h = times[1] - times[0]
    k = np.arange(times.size - 1)[None, :]
    counts = k < np.maximum(last_k, 1)[:, None]
    for m in movers:
        live = (times[1:] >= m.t0) & (times[:-1] <= m.t1)
        if not live.any():
            continue
        ox, oy = m.xy(times)
        d = np.hypot(x - ox[None, :], y - oy[None, :])
        bound = 0.5 * (d[:, :-1] + d[:, 1:] - (v_peak[:, None] + m.speed_bound) * h)
        clear = bound >= radius + m.radius
        ok &= np.all(clear | ~live[None, :] | ~counts, axis=1)
    return ok


def _merge(S, V, ds, dv):
    """One state per (s, v) cell: the one furthest along, then the fastest."""
    if S.size == 0:
        return S, V
    order = np.lexsort((-V, -S))
    S, V = S[order], V[order]
    cells = np.stack([np.floor(S / ds), np.floor(V / dv)], axis=1)
    _, first = np.unique(cells, axis=0, return_index=True)
    return S[first], V[first]
