"""Verification: a plan is checked in continuous time against the exact disk geometry.

Every planned or unchanged controllable object is checked against every object it must
avoid (the uncontrolled ones and the controllable ones of higher priority, with the motion
the plan gives them) and against its own limits. Collision checking is rigorous, not
sampled: the centre distance ``d(t)`` of two objects is Lipschitz with constant
``v_i + v_j`` (both move along arc-length parametrised paths), so over ``[t_a, t_b]``

    min d >= (d(t_a) + d(t_b) - (v_i + v_j) (t_b - t_a)) / 2,

and every interval whose bound does not clear ``R_i + R_j`` is bisected until it does or a
sampled distance proves a collision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tigrid.check import broad
from tigrid.model.geometry import Motion, NominalMotion, PiecewiseMotion, nominal_motion, path_of
from tigrid.model.plan import Plan, Samples, Status
from tigrid.model.scenario import AfterGoal, ObjectSpec, Scenario
from tigrid.tolerances import CONTACT, LIMIT_RTOL, SAMPLE_RTOL

_BISECTIONS = 60
_MAX_POINTS = 4_000_000


@dataclass(frozen=True)
class Violation:
    """One way a plan breaks the rules: a collision, a limit or a malformed profile."""

    object: str
    kind: str  # collision, v_max, v_min, a_max, j_max, a_lat_max, start, goal, samples,
    #            path, status
    t: float
    x: float
    y: float
    detail: str

    def __str__(self) -> str:
        return (f"{self.object}: {self.kind} at t={self.t:.3f} s ({self.x:.2f}, {self.y:.2f}): "
                f"{self.detail}")


@dataclass(frozen=True)
class Encounter:
    """The closest approach of two motions: clearance ``d - (R_i + R_j)`` at time ``t``.

    ``proven``: the rigorous lower bound of the distance is within
    :data:`tigrid.tolerances.CONTACT` of ``R_i + R_j`` or above it over the whole overlap
    (or a sampled collision ended the search). :attr:`safe` is what a plan needs.
    """

    clearance: float
    t: float
    proven: bool

    def describe(self, other: str) -> str:
        """What is wrong with an encounter that is not :attr:`safe`, in words."""
        if self.proven:
            return f"{-self.clearance:.4g} inside the safety distance of '{other}'"
        return (f"not proven clear of '{other}' (smallest sampled clearance "
                f"{self.clearance:.4g})")

    @property
    def safe(self) -> bool:
        """Never closer than R_i + R_j (touching allowed, up to ``tolerances.CONTACT``)."""
        return self.proven and self.clearance >= -CONTACT


def encounter(a: Motion, b: Motion, step: float,
              window: tuple[float, float] | None = None) -> Encounter:
    """Closest approach of two motions over the time both are present.

    Parameters
    ----------
    a, b : Motion
        The two motions; each counts only while ``present``.
    step : float
        Initial sampling interval in seconds, refined where the Lipschitz bound needs it.
    window : (t_lo, t_hi), optional
        Work only on the samples in this window (and the two that bracket it), the same
        samples the whole overlap has there; what lies outside is the caller's to prove
        (see :mod:`tigrid.check.broad`).

    Returns
    -------
    Encounter
        ``clearance = inf`` when the two are never present together. The clearance is the
        smallest sampled one, sharpened around its minimum; the bound proves the rest.
    """
    lo, hi = _overlap(a, b)
    if not lo <= hi:
        return Encounter(np.inf, np.nan, True)
    radius = a.radius + b.radius
    lipschitz = a.v_bound + b.v_bound
    n = max(2, int(np.ceil((hi - lo) / step)) + 1)
    parts = [np.linspace(lo, hi, n), np.array([lo, hi])]
    parts += [k[(k > lo) & (k < hi)] for k in (_knots(a), _knots(b))]
    t = _samples_in(parts, window)
    d = _distance(a, b, t)
    if np.isnan(d).any():
        return Encounter(np.nan, float(t[np.argmax(np.isnan(d))]), False)
    clearance, t_best = _polish(a, b, t, d, radius)
    for _ in range(_BISECTIONS):
        if clearance < -CONTACT:
            return Encounter(clearance, t_best, True)
        bound = 0.5 * (d[:-1] + d[1:] - lipschitz * np.diff(t))
        # An interval too short to move the distance by CONTACT needs no bisection:
        # its bound is already within the tolerance of its sampled ends.
        open_ = np.flatnonzero((bound < radius - CONTACT)
                               & (lipschitz * np.diff(t) > CONTACT))
        if open_.size == 0:
            return Encounter(clearance, t_best, True)
        if t.size + open_.size > _MAX_POINTS:
            break
        mid = 0.5 * (t[open_] + t[open_ + 1])
        d_mid = _distance(a, b, mid)
        k = int(np.argmin(d_mid))
        if d_mid[k] - radius < clearance:
            clearance, t_best = d_mid[k] - radius, float(mid[k])
        order = np.argsort(np.concatenate([t, mid]), kind="stable")
        t, d = np.concatenate([t, mid])[order], np.concatenate([d, d_mid])[order]
    return Encounter(clearance, t_best, False)


def _samples_in(parts: list[np.ndarray], window: tuple[float, float] | None) -> np.ndarray:
    """The sorted union of the sorted ``parts``; with a window, only its samples in the
    window and the two that bracket it (the same values as slicing the whole union)."""
    if window is None:
        return np.unique(np.concatenate(parts))
    lo, hi = window
    pieces = []
    for part in parts:
        first = max(int(np.searchsorted(part, lo, side="right")) - 1, 0)
        pieces.append(part[first:int(np.searchsorted(part, hi, side="left")) + 1])
    t = np.unique(np.concatenate(pieces))
    first = max(int(np.searchsorted(t, lo, side="right")) - 1, 0)
    return t[first:int(np.searchsorted(t, hi, side="left")) + 1]


def _polish(a: Motion, b: Motion, t: np.ndarray, d: np.ndarray,
            radius: float) -> tuple[float, float]:
    """The sampled minimum clearance and its time, sharpened by dense sampling around it."""
    k = int(np.argmin(d))
    fine = np.linspace(t[max(k - 1, 0)], t[min(k + 1, t.size - 1)], 65)
    d_fine = _distance(a, b, fine)
    j = int(np.argmin(d_fine))
    if d_fine[j] < d[k]:
        return float(d_fine[j] - radius), float(fine[j])
    return float(d[k] - radius), float(t[k])


def object_motion(obj: ObjectSpec, samples: Samples | None,
                  after_goal: AfterGoal) -> Motion:
    """The motion of ``obj``: its plan ``samples`` if given, else its nominal motion."""
    if samples is None:
        return nominal_motion(obj, after_goal)
    return PiecewiseMotion(path_of(obj), obj.radius, obj.name, samples.t, samples.s,
                           samples.v, samples.a, after_goal, samples.j)


def check_limits(obj: ObjectSpec, samples: Samples) -> list[Violation]:
    """Check one controllable object's samples against its limits and its path.

    Starts at s = 0, t = start_time and nominal speed; reaches the path's end; s, v and a
    consistent with constant jerk between samples (constant acceleration when the samples
    carry no ``j``); v within [v_min, v_max] and |a| <= a_max in continuous time; |j| <=
    j_max and a continuous a when the object has ``j_max``; v^2 kappa <= a_lat_max when it
    has ``a_lat_max``; x, y on the path.
    """
    t, s, v, a, x, y = samples.t, samples.s, samples.v, samples.a, samples.x, samples.y
    path = path_of(obj)
    found: list[Violation] = []

    def add(kind: str, k: int, detail: str) -> None:
        found.append(Violation(obj.name, kind, float(t[k]), float(x[k]), float(y[k]), detail))

    scale = max(path.length, 1.0)
    if abs(t[0] - obj.start_time) > SAMPLE_RTOL or abs(s[0]) > SAMPLE_RTOL * scale:
        add("start", 0, f"must start at s=0, t={obj.start_time:g}; "
                        f"starts at s={s[0]:g}, t={t[0]:g}")
    if abs(v[0] - obj.speed) > SAMPLE_RTOL * obj.speed:
        add("start", 0, f"must start at nominal speed {obj.speed:g}; starts at {v[0]:g}")
    if abs(s[-1] - path.length) > SAMPLE_RTOL * scale:
        add("goal", -1, f"must end at the goal s={path.length:g}; ends at s={s[-1]:g}")
    h = np.diff(t)
    if np.any(h <= 0):
        add("samples", int(np.argmax(h <= 0)), "sample times must increase")
        return found
    j = np.zeros_like(t) if samples.j is None else samples.j
    s_next = s[:-1] + h * (v[:-1] + h * (0.5 * a[:-1] + h * j[:-1] / 6.0))
    v_next = v[:-1] + h * (a[:-1] + 0.5 * h * j[:-1])
    bad = np.flatnonzero((np.abs(s_next - s[1:]) > SAMPLE_RTOL * scale)
                         | (np.abs(v_next - v[1:]) > SAMPLE_RTOL * max(obj.v_max, 1.0)))
    if bad.size:
        model = "constant acceleration" if samples.j is None else "constant jerk"
        add("samples", int(bad[0]), f"s, v and a disagree with {model} at "
                                    f"{bad.size} sample(s)")
    # Speed in continuous time: between samples it is the quadratic v + a tau + j tau^2/2,
    # whose extremum lies at an end or where the acceleration vanishes.
    v_peak, v_low = _speed_range(v, a, j, h)
    v_hi = obj.v_max * (1 + LIMIT_RTOL)
    v_lo = obj.v_min - LIMIT_RTOL * obj.v_max
    for kind, values, mask, what in (
            ("v_max", v_peak, v_peak > v_hi, f"speed {{:g}} > v_max {obj.v_max:g}"),
            ("v_min", v_low, v_low < v_lo, f"speed {{:g}} < v_min {obj.v_min:g}")):
        if mask.any():
            k = int(np.argmax(mask))
            add(kind, k, what.format(values[k]))
    # The acceleration is linear between samples: its ends bound it.
    a_end = np.maximum(np.abs(a[:-1]), np.abs(a[:-1] + j[:-1] * h))
    over = a_end > obj.a_max * (1 + LIMIT_RTOL)
    if over.any():
        k = int(np.argmax(over))
        add("a_max", k, f"|a| = {a_end[k]:g} > a_max {obj.a_max:g}")
    found += _jerk_and_lateral(obj, samples, j, h, v_peak, path)
    xy = path.position(s)
    off = np.hypot(xy[..., 0] - x, xy[..., 1] - y)
    if np.any(off > SAMPLE_RTOL * scale):
        k = int(np.argmax(off))
        add("path", k, f"x, y are {off[k]:g} off the path at s={s[k]:g}")
    return found


def _speed_range(v: np.ndarray, a: np.ndarray, j: np.ndarray,
                 h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest and smallest speed over each sample interval (length n - 1), exactly."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(j[:-1] != 0, -a[:-1] / j[:-1], 0.0)
    tau = np.clip(np.nan_to_num(tau), 0.0, h)
    inner = v[:-1] + tau * (a[:-1] + 0.5 * j[:-1] * tau)
    ends = np.stack([v[:-1], v[1:], inner])
    return ends.max(axis=0), ends.min(axis=0)


def _jerk_and_lateral(obj: ObjectSpec, samples: Samples, j: np.ndarray, h: np.ndarray,
                      v_peak: np.ndarray, path) -> list[Violation]:
    """``j_max`` (and, with it, no jump in ``a`` between samples) and ``a_lat_max``
    (``v^2 kappa`` with the interval's peak speed and largest curvature)."""
    found: list[Violation] = []

    def add(kind: str, k: int, detail: str) -> None:
        found.append(Violation(obj.name, kind, float(samples.t[k]), float(samples.x[k]),
                               float(samples.y[k]), detail))

    a = samples.a
    if obj.j_max is not None and a.size > 1:
        over = np.abs(j[:-1]) > obj.j_max * (1 + LIMIT_RTOL)
        if over.any():
            k = int(np.argmax(over))
            add("j_max", k, f"|j| = {abs(j[k]):g} > j_max {obj.j_max:g}")
        jump = np.abs(a[:-1] + j[:-1] * h - a[1:])
        bad = np.flatnonzero(jump > SAMPLE_RTOL * obj.a_max)
        if bad.size:
            add("j_max", int(bad[0]) + 1, f"the acceleration jumps by {jump[bad[0]]:g} "
                                          f"(infinite jerk) at {bad.size} sample(s)")
    if obj.a_lat_max is not None and a.size > 1:
        kappa = path.max_curvature(samples.s[:-1], samples.s[1:])
        lateral = v_peak**2 * kappa
        over = lateral > obj.a_lat_max * (1 + LIMIT_RTOL)
        if over.any():
            k = int(np.argmax(over))
            add("a_lat_max", k, f"lateral acceleration v^2/r = {lateral[k]:g} > a_lat_max "
                                f"{obj.a_lat_max:g}")
    return found


def verify_plan(scenario: Scenario, plan: Plan) -> list[Violation]:
    """Every violation of ``plan`` for ``scenario``; an empty list means the plan is safe.

    Objects the plan reports infeasible are not checked themselves (their nominal motion is
    known to conflict), but the objects below them are checked against that motion.
    """
    after_goal = scenario.planning.after_goal
    step = scenario.planning.sample_dt
    found: list[Violation] = []
    by_name = {obj.name: obj for obj in plan.objects}
    for spec in scenario.objects:
        if spec.name not in by_name:
            found.append(Violation(spec.name, "samples", np.nan, np.nan, np.nan,
                                   "the plan has no entry for this object"))
    if found:
        return found
    motions = {spec.name: object_motion(spec, by_name[spec.name].samples
                                        if spec.controllable else None, after_goal)
               for spec in scenario.objects}
    for spec in scenario.controllable():
        entry = by_name[spec.name]
        if entry.status is Status.INFEASIBLE:
            continue
        first = entry.samples
        if entry.status not in (Status.PLANNED, Status.UNCHANGED):
            found.append(Violation(spec.name, "status", first.t[0], first.x[0],
                                   first.y[0], f"a controllable object cannot be "
                                                  f"{entry.status.value!r}"))
        elif entry.status is Status.UNCHANGED and np.any(
                np.abs(first.v - spec.speed) > SAMPLE_RTOL * spec.speed):
            found.append(Violation(spec.name, "status", first.t[0], first.x[0],
                                   first.y[0], "'unchanged' but not at constant nominal speed"))
        others = [motions[other.name] for other in scenario.avoided_by(spec)]
        found += check_object(spec, entry.samples, motions[spec.name], others, step)[0]
    return found


def check_object(obj: ObjectSpec, samples: Samples, motion: Motion,
                 others: list[Motion], step: float, *,
                 broad_phase: bool = True) -> tuple[list[Violation], float]:
    """One controllable object's violations (limits, then collisions) and min clearance.

    ``motion`` is the object's motion from ``samples``; ``others`` what it must avoid.
    ``broad_phase=False`` checks every pair over its whole overlap (the reference the
    broad phase is tested against; both give the same violations and clearance).
    """
    found = check_limits(obj, samples)
    if broad_phase:
        hits, clearance = _encounters(motion, others, step)
    else:
        hits = [encounter(motion, other, step) for other in others]
        clearance = min((hit.clearance for hit in hits), default=np.inf)
    for other, hit in zip(others, hits, strict=True):
        if not hit.safe:
            x, y = motion.position(np.array(hit.t))
            found.append(Violation(obj.name, "collision", hit.t, float(x), float(y),
                                   hit.describe(other.name)))
    return found, float(clearance)


def _encounters(motion: Motion, others: list[Motion],
                step: float) -> tuple[list[Encounter], float]:
    """:func:`encounter` with every other motion, through the broad phase.

    Each pair is checked inside its :func:`broad.window` only; outside it the distance
    is proven above ``R_i + R_j + margin``. Where a window's closest sample is within
    that margin it is the whole overlap's closest sample too, so the result is the
    brute-force one. The others are safe, and only those whose lower bound is below the
    smallest clearance found are checked over their whole overlap, so the minimum is
    exact as well.
    """
    hits: list[Encounter | None] = [None] * len(others)
    lipschitz = np.array([motion.v_bound + other.v_bound for other in others])
    radii = np.array([motion.radius + other.radius for other in others])
    margins = np.maximum(radii, 4 * lipschitz * step)
    # Lower bounds of the clearance of the pairs not known exactly.
    bounds = np.full(len(others), np.inf)
    for k, win in enumerate(broad.windows(motion, others, margins)):
        if win.empty:
            bounds[k] = win.outside
            continue
        hit = encounter(motion, others[k], step, (win.lo, win.hi))
        if not hit.proven:
            hit = encounter(motion, others[k], step)
        bounds[k] = min(hit.clearance, win.outside)
        if hit.clearance < win.outside or not hit.safe:
            hits[k] = hit
    clearance = min((hit.clearance for hit in hits if hit is not None), default=np.inf)
    for k in np.argsort(bounds, kind="stable"):
        if bounds[k] >= clearance:
            break
        if hits[k] is None:
            hits[k] = encounter(motion, others[k], step)
            clearance = min(clearance, hits[k].clearance)
    safe = Encounter(np.inf, np.nan, True)
    return [hit or safe for hit in hits], float(clearance)


def _overlap(a: Motion, b: Motion) -> tuple[float, float]:
    lo = max(a.t_start, b.t_start)
    ends = [m.t_end for m in (a, b)]
    # Under "stay" the pair is static once both have arrived: their last motion ends the check.
    hi = min(m.t_end if m.after_goal is AfterGoal.VANISH else np.inf for m in (a, b))
    return lo, min(hi, max(ends))


def _knots(motion: Motion) -> np.ndarray:
    if isinstance(motion, PiecewiseMotion):
        return motion.t
    if isinstance(motion, NominalMotion):
        return np.array([motion.t_start, motion.t_end])
    return np.empty(0)


def _distance(a: Motion, b: Motion, t: np.ndarray) -> np.ndarray:
    pa, pb = a.position(t), b.position(t)
    return np.hypot(pa[..., 0] - pb[..., 0], pa[..., 1] - pb[..., 1])
