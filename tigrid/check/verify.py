"""Verification: a plan is checked in continuous time against the exact disk geometry.

Every controllable object (planned, unchanged or infeasible) is checked against every
object it must avoid (the uncontrolled ones, at the nominal motion the scenario gives them,
and the controllable ones of higher priority, with the motion the plan gives them) and
against its own limits.

The samples are the motion: between two samples ``s, v, a`` must follow constant
acceleration exactly, up to floating-point rounding of that step (:func:`step_tolerance`);
anything else (a jump, a drift, a speed that does not match ``s``) is a ``samples``
violation. Collision checking is rigorous, not sampled: the centre distance ``d(t)`` of two
objects is Lipschitz with constant ``V_i + V_j``, the largest speeds their motions reach
(from the samples' polynomials, never a limit taken on trust), so over ``[t_a, t_b]``

    min d >= (d(t_a) + d(t_b) - (V_i + V_j) (t_b - t_a)) / 2 - (J_i + J_j),

with ``J`` the largest rounding jump of each motion at its knots, and every interval whose
bound does not clear ``R_i + R_j`` is bisected until it does or a sampled distance proves a
collision.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from tigrid.check import broad
from tigrid.errors import PlanFileError
from tigrid.model.geometry import Motion, NominalMotion, PiecewiseMotion, nominal_motion, path_of
from tigrid.model.plan import ObjectPlan, Plan, Samples, Status
from tigrid.model.scenario import AfterGoal, ObjectSpec, Scenario
from tigrid.tolerances import CONTACT, LIMIT_RTOL, SAMPLE_EPS

_BISECTIONS = 60
_MAX_POINTS = 4_000_000
# The first grid of an encounter: at most this many samples (bisection does the rest).
_MAX_INITIAL = 1_000_000
# A pair's proof that it stays above the smallest clearance found (_stays_above): its first
# grid, and the samples after which its encounter is worked out instead.
_PROOF_INITIAL = 33
_PROOF_POINTS = 2_000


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
    # Jumps of either motion at its knots can hide this much between two sampled distances.
    slack = a.jump + b.jump
    lipschitz = a.v_bound + b.v_bound
    n = int(np.clip(np.ceil((hi - lo) / step) + 1, 2, _MAX_INITIAL))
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
        if clearance < slack - CONTACT:
            # Every interval that ends at that sample keeps a bound below R_i + R_j.
            return Encounter(clearance, t_best, False)
        reach = lipschitz * np.diff(t) + 2 * slack
        bound = 0.5 * (d[:-1] + d[1:] - reach)
        # An interval too short to move the distance by CONTACT needs no bisection:
        # its bound is already within the tolerance of its sampled ends.
        open_ = np.flatnonzero((bound < radius - CONTACT) & (reach > CONTACT))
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


def step_tolerance(*magnitudes: np.ndarray) -> np.ndarray:
    """The floating-point tolerance of a quantity computed from terms of these sizes.

    ``SAMPLE_EPS * sum(|term|)`` (64 units of double rounding): rounding in any sum of
    the terms, or in the times they were computed from, is a few units of the largest one.
    """
    return SAMPLE_EPS * sum(np.abs(m) for m in magnitudes)


def check_samples(obj: ObjectSpec, samples: Samples, sample_dt: float) -> list[Violation]:
    """Check one controllable object's samples against its limits and its path.

    Starts at s = 0, t = start_time and nominal speed; reaches the path's end; no two
    samples further apart than ``sample_dt``; s and v follow from the previous sample's
    s, v, a by constant jerk (constant acceleration when the samples carry no ``j``), to
    :func:`step_tolerance` of that step; v within [v_min, v_max] and |a| <= a_max in
    continuous time (relative tolerance 1e-9); |j| <= j_max and a continuous a when the
    object has ``j_max``; v^2 kappa <= a_lat_max when it has ``a_lat_max``; x, y on the path.
    """
    t, s, v, a, x, y = samples.t, samples.s, samples.v, samples.a, samples.x, samples.y
    path = path_of(obj)
    found: list[Violation] = []

    def add(kind: str, k: int, detail: str) -> None:
        found.append(Violation(obj.name, kind, float(t[k]), float(x[k]), float(y[k]), detail))

    if (abs(t[0] - obj.start_time) > step_tolerance(obj.start_time)
            or abs(s[0]) > step_tolerance(path.length)):
        add("start", 0, f"must start at s=0, t={obj.start_time:g}; "
                        f"starts at s={s[0]:g}, t={t[0]:g}")
    if abs(v[0] - obj.speed) > step_tolerance(obj.speed):
        add("start", 0, f"must start at nominal speed {obj.speed:g}; starts at {v[0]:g}")
    if abs(s[-1] - path.length) > step_tolerance(path.length):
        add("goal", -1, f"must end at the goal s={path.length:g}; ends at s={s[-1]:g}")
    h = np.diff(t)
    if np.any(h <= 0):
        add("samples", int(np.argmax(h <= 0)) + 1, "sample times must increase")
        return found
    wide = np.flatnonzero(h > sample_dt + step_tolerance(t[:-1], t[1:]))
    if wide.size:
        k = int(wide[0]) + 1
        add("samples", k, f"sample {k} is {h[k - 1]:.6g} s after the previous one, more than "
                          f"sample_dt {sample_dt:g} ({wide.size} such gap(s))")
    j = np.zeros_like(t) if samples.j is None else samples.j
    for k, what in _disagreements(t, s, v, a, j):
        add("samples", k, what)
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
    if np.any(off > step_tolerance(path.length, xy[..., 0], xy[..., 1])):
        k = int(np.argmax(off))
        add("path", k, f"x, y are {off[k]:g} off the path at s={s[k]:g}")
    return found


def _disagreements(t: np.ndarray, s: np.ndarray, v: np.ndarray, a: np.ndarray,
                   j: np.ndarray) -> list[tuple[int, str]]:
    """The first sample whose s, and the first whose v, the previous sample does not imply."""
    h = np.diff(t)
    a0, j0, reach = a[:-1], j[:-1], np.maximum(np.abs(t[:-1]), np.abs(t[1:]))
    s_next = s[:-1] + h * (v[:-1] + h * (0.5 * a0 + h * j0 / 6.0))
    v_next = v[:-1] + h * (a0 + 0.5 * h * j0)
    # The step's terms, and its times' rounding times the rates that multiply it.
    tol_s = step_tolerance(s[:-1], s[1:], (np.abs(v[:-1]) + np.abs(a0) * h
                                           + np.abs(j0) * h**2) * reach)
    tol_v = step_tolerance(v[:-1], v[1:], (np.abs(a0) + np.abs(j0) * h) * reach)
    out = []
    for name, got, want, tol in (("s", s[1:], s_next, tol_s), ("v", v[1:], v_next, tol_v)):
        bad = np.flatnonzero(np.abs(got - want) > tol)
        if bad.size:
            k = int(bad[0])
            out.append((k + 1, f"sample {k + 1}: {name} = {got[k]:.17g}, but sample {k}'s "
                               f"s, v, a imply {want[k]:.17g} (tolerance {tol[k]:.2g}); "
                               f"{bad.size} sample(s) disagree"))
    return out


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
        reach = np.maximum(np.abs(samples.t[:-1]), np.abs(samples.t[1:]))
        bad = np.flatnonzero(jump > step_tolerance(a[:-1], a[1:], j[:-1] * reach))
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

    Every controllable object is checked, whatever its status says: an ``infeasible`` one
    keeps its nominal motion, and when that collides the plan is unsafe. Obstacles move as
    the scenario says; their samples in the file must agree with that.

    Raises
    ------
    PlanFileError
        When the plan's objects do not match the scenario's: a controllable object missing,
        an object twice or one the scenario does not have, or a different ``controllable``
        or ``priority``.
    """
    step = scenario.planning.sample_dt
    entries = plan_entries(scenario, plan)
    motions = _motions(scenario, entries)
    found: list[Violation] = []
    for spec in scenario.uncontrolled():
        if spec.name in entries:
            found += _obstacle_entry(spec, entries[spec.name], motions[spec.name])
    for spec, others in avoided_crowds(scenario, motions):
        entry = entries[spec.name]
        found += _status(spec, entry)
        found += check_object(spec, entry.samples, motions[spec.name], others, step,
                              infeasible=entry.status is Status.INFEASIBLE)[0]
    return found


def plan_motions(scenario: Scenario, plan: Plan) -> dict[str, Motion]:
    """Every object's motion in ``plan``, by name, as :func:`verify_plan` reads them: a
    controllable object's from its samples, an obstacle's nominal (which its samples
    must follow), with the scenario's ``after_goal``. Raises PlanFileError as
    :func:`plan_entries` does."""
    return _motions(scenario, plan_entries(scenario, plan))


def _motions(scenario: Scenario, entries: dict[str, ObjectPlan]) -> dict[str, Motion]:
    after_goal = scenario.planning.after_goal
    return {spec.name: object_motion(spec, entries[spec.name].samples, after_goal)
            if spec.controllable else nominal_motion(spec, after_goal)
            for spec in scenario.objects}


def avoided_crowds(scenario: Scenario, motions: Mapping[str, Motion]
                   ) -> Iterator[tuple[ObjectSpec, broad.Crowd]]:
    """Per controllable object in priority order, the object and the crowd of the
    ``motions`` it must avoid (:meth:`Scenario.avoided_by`), taken out of one crowd of
    every object's, gathered once (:class:`tigrid.check.broad.Crowd`)."""
    crowd = broad.Crowd([motions[spec.name] for spec in scenario.objects])
    position = {spec.name: k for k, spec in enumerate(scenario.objects)}
    for spec in scenario.controllable():
        yield spec, crowd.take([position[other.name] for other in scenario.avoided_by(spec)])


def plan_entries(scenario: Scenario, plan: Plan) -> dict[str, ObjectPlan]:
    """The plan's entry of each scenario object, by name; raises PlanFileError (see
    :func:`verify_plan`) when they do not match the scenario's objects."""
    where = plan.source
    counts = Counter(obj.name for obj in plan.objects)
    known = {spec.name for spec in scenario.objects}
    for name, count in counts.items():
        if count > 1:
            raise PlanFileError(f"{where}: object '{name}': appears {count} times")
        if name not in known:
            raise PlanFileError(f"{where}: object '{name}': not an object of "
                                f"{scenario.source}")
    entries = {obj.name: obj for obj in plan.objects}
    for spec in scenario.objects:
        entry = entries.get(spec.name)
        if entry is None:
            if spec.controllable:
                raise PlanFileError(f"{where}: object '{spec.name}': missing (it is "
                                    f"controllable in {scenario.source})")
            continue
        for key, value in (("controllable", spec.controllable), ("priority", spec.priority)):
            if getattr(entry, key) != value:
                raise PlanFileError(f"{where}: object '{spec.name}': key '{key}': "
                                    f"{scenario.source} says {value!r}, the plan "
                                    f"{getattr(entry, key)!r}")
    return entries


def _status(spec: ObjectSpec, entry: ObjectPlan) -> list[Violation]:
    """Whether a controllable object's status tells the truth about its samples."""
    samples = entry.samples

    def violation(detail: str) -> list[Violation]:
        return [Violation(spec.name, "status", float(samples.t[0]), float(samples.x[0]),
                          float(samples.y[0]), detail)]

    if entry.status not in (Status.PLANNED, Status.UNCHANGED, Status.INFEASIBLE):
        return violation(f"a controllable object cannot be {entry.status.value!r}")
    if entry.status is not Status.PLANNED:
        elapsed = samples.t - spec.start_time
        off = np.abs(samples.v - spec.speed) > step_tolerance(spec.speed)
        off |= (np.abs(samples.s - spec.speed * elapsed)
                > step_tolerance(samples.s, spec.speed * samples.t))
        if off.any():
            return violation(f"{entry.status.value!r} but not at constant nominal speed "
                             f"{spec.speed:g} (sample {int(np.argmax(off))})")
    return []


def _obstacle_entry(spec: ObjectSpec, entry: ObjectPlan, motion: Motion) -> list[Violation]:
    """An uncontrolled object's entry must say so and agree with its nominal motion."""
    samples = entry.samples
    if entry.status is not Status.UNCONTROLLED:
        return [Violation(spec.name, "status", float(samples.t[0]), float(samples.x[0]),
                          float(samples.y[0]), f"an uncontrolled object cannot be "
                                               f"{entry.status.value!r}")]
    t = samples.t
    off = np.abs(samples.s - motion.s(t))
    slack = step_tolerance(t, motion.t_start, motion.t_end - motion.t_start)
    off[(t < motion.t_start - slack) | (t > motion.t_end + slack)] = np.inf
    bad = off > step_tolerance(motion.path.length, spec.speed * t)
    if not bad.any():
        return []
    k = int(np.argmax(bad))
    return [Violation(spec.name, "samples", float(samples.t[k]), float(samples.x[k]),
                      float(samples.y[k]), f"sample {k} is not the scenario's nominal motion "
                                           f"of this obstacle (which is what is checked)")]


def check_object(obj: ObjectSpec, samples: Samples, motion: Motion,
                 others: Sequence[Motion], step: float, *, infeasible: bool = False,
                 broad_phase: bool = True,
                 first_collision: bool = False) -> tuple[list[Violation], float]:
    """One controllable object's violations (samples, then collisions) and min clearance.

    ``motion`` is the object's motion from ``samples``; ``others`` what it must avoid (a
    list, or a :class:`tigrid.check.broad.Crowd` when many objects are checked against
    the same ones); ``step`` the scenario's ``sample_dt``. ``infeasible``: the samples
    are the nominal motion of an object the plan calls infeasible (collisions say so).
    ``broad_phase=False`` checks every pair over its whole overlap (the reference the
    broad phase is tested against; both give the same violations and clearance).
    ``first_collision``: stop at the first pair that is not safe (see
    :func:`encounters`); the clearance is then not the minimum.
    """
    found = check_samples(obj, samples, step)
    hits, clearance = encounters(motion, others, step, broad_phase=broad_phase,
                                 first_collision=first_collision)
    for other, hit in zip(others, hits, strict=True):
        if not hit.safe:
            x, y = motion.position(np.array(hit.t))
            detail = hit.describe(other.name)
            if infeasible:
                detail = (f"infeasible; its nominal motion collides with '{other.name}' at "
                          f"t={hit.t:.3f} s ({detail})")
            found.append(Violation(obj.name, "collision", hit.t, float(x), float(y), detail))
    return found, float(clearance)


def encounters(motion: Motion, others: Sequence[Motion], step: float, *,
               broad_phase: bool = True, first_collision: bool = False,
               floor: float = np.inf) -> tuple[list[Encounter], float]:
    """:func:`encounter` of ``motion`` with each of ``others`` (an exact clearance only
    where it matters, see :func:`_encounters`) and the smallest clearance, exactly.

    ``broad_phase=False`` works out every pair over its whole overlap (the same result).
    ``first_collision`` (with the broad phase): once a pair is found not safe, the rest
    are left unchecked (reported safe) and that pair's clearance is returned, for a
    planner that only needs to know whether a motion collides. Without a collision the
    result is the full one. ``floor``: a clearance of ``motion`` already known (to other
    objects); the result is the smallest of it and the pairs' clearances (after a
    collision with ``first_collision``: that pair's clearance), and a pair proven to stay
    above it needs no exact clearance of its own.
    """
    if broad_phase:
        return _encounters(motion, others, step, first_collision, floor)
    hits = [encounter(motion, other, step) for other in others]
    return hits, float(min([floor, *(hit.clearance for hit in hits)]))


def _encounters(motion: Motion, others: Sequence[Motion], step: float,
                first_collision: bool = False,
                floor: float = np.inf) -> tuple[list[Encounter], float]:
    """:func:`encounter` with every other motion, through the broad phase.

    Each pair is checked inside its :func:`broad.window` only; outside it the distance
    is proven above ``R_i + R_j + margin``. Where a window's closest sample is within
    that margin it is the whole overlap's closest sample too, so the result is the
    brute-force one. The others are safe, and only those whose lower bound is below the
    smallest of ``floor`` and the clearances found are checked over their whole overlap,
    so the minimum (with ``floor``) is exact as well.
    """
    others = broad.Crowd.of(others)
    hits: list[Encounter | None] = [None] * len(others)
    lipschitz = motion.v_bound + others.v_bound
    radii = motion.radius + others.radius
    margins = np.maximum(radii, 4 * lipschitz * step)
    wins = broad.windows(motion, others, margins)
    # Lower bounds of the clearance of the pairs not known exactly.
    bounds = wins.outside.copy()
    for k in np.flatnonzero(~wins.empty):
        win = wins[k]
        hit = encounter(motion, others[k], step, (win.lo, win.hi))
        if not hit.proven:
            hit = encounter(motion, others[k], step)
        bounds[k] = min(hit.clearance, win.outside)
        if hit.clearance < win.outside or not hit.safe:
            hits[k] = hit
        if first_collision and not hit.safe:
            unchecked = Encounter(np.inf, np.nan, True)
            return [h or unchecked for h in hits], float(hit.clearance)
    clearance = min([floor, *(hit.clearance for hit in hits if hit is not None)])
    for k in np.argsort(bounds, kind="stable"):
        if bounds[k] >= clearance:
            break
        if hits[k] is None and not _stays_above(motion, others[k], clearance):
            hits[k] = encounter(motion, others[k], step)
            clearance = min(clearance, hits[k].clearance)
    safe = Encounter(np.inf, np.nan, True)
    return [hit or safe for hit in hits], float(clearance)


def _stays_above(a: Motion, b: Motion, floor: float) -> bool:
    """Whether the clearance of ``a`` and ``b`` is proven above ``floor`` (+ ``CONTACT``)
    over their whole overlap: a pair that cannot lower the smallest clearance found needs
    no :func:`encounter` of its own (False: not shown within a small sample budget).

    The Lipschitz bound of the coarse grid (see :mod:`tigrid.check.broad`), bisected
    where it does not show it. Every sampled distance is an upper bound of the minimum,
    so one below the floor ends the proof at once.
    """
    lo, hi = _overlap(a, b)
    if not lo <= hi:
        return True  # never present together
    if not np.isfinite(floor):
        return False
    target = floor + a.radius + b.radius + CONTACT
    lipschitz, slack = a.v_bound + b.v_bound, a.jump + b.jump
    t = np.linspace(lo, hi, _PROOF_INITIAL)
    d = _distance(a, b, t)
    while True:
        if not d.min() >= target:  # also when a distance is NaN
            return False
        bound = 0.5 * (d[:-1] + d[1:] - lipschitz * np.diff(t)) - slack
        open_ = np.flatnonzero(bound < target)
        if open_.size == 0:
            return True
        if t.size + open_.size > _PROOF_POINTS:
            return False
        mid = 0.5 * (t[open_] + t[open_ + 1])
        order = np.argsort(np.concatenate([t, mid]), kind="stable")
        t = np.concatenate([t, mid])[order]
        d = np.concatenate([d, _distance(a, b, mid)])[order]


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
