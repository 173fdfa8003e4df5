"""Velocity profiles: a traced speed path becomes an acceleration-limited motion.

The profile is semi-continuous, as in the paper: constant acceleration within each control
cycle. A preview controller follows the speed path ``s_ref(t)``: at each cycle it picks the
constant acceleration that would put the object on the reference ``H`` seconds ahead,

    a = 2 (s_ref(t + H) - s - v H) / H**2,

clipped to ``|a| <= a_max`` and to ``v_min <= v <= v_max``. Linearised this is a
second-order loop with damping ratio 1/sqrt(2), and looking ahead makes it start speed
changes before the path's corners rather than after, so it cuts them on both sides by
about the same amount. The planner leaves room for that deviation (its retries slow the
front down near the forbidden regions) and checks the result against the exact geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tigrid.model.geometry import Route
from tigrid.model.plan import Samples
from tigrid.model.scenario import ObjectSpec
from tigrid.tolerances import COUNT, CREEP_RTOL, SAME_TIME


@dataclass(frozen=True)
class Limits:
    """The kinematic limits of one object (length units, seconds), for both profiles.

    ``j_max`` and ``a_lat_max`` (None: no limit) bind the optimal profile
    (``planning.optimal``); the paper's tracker keeps ``v_min``, ``v_max`` and ``a_max``
    (a scenario that gives ``j_max`` with ``profile = "paper"`` is refused before
    planning: constant acceleration per cycle has unbounded jerk).
    """

    v_min: float
    v_max: float
    a_max: float
    j_max: float | None = None
    a_lat_max: float | None = None

    @classmethod
    def of(cls, obj: ObjectSpec) -> Limits:
        """The limits a controllable object's scenario entry gives."""
        return cls(obj.v_min, obj.v_max, obj.a_max, obj.j_max, obj.a_lat_max)


@dataclass(frozen=True)
class Profile:
    """Constant jerk per control cycle (zero jerk: the paper's constant acceleration).

    Attributes
    ----------
    t, s, v : ndarray, shape (n + 1,)
        Cycle knots: time, distance along the path, speed. The last knot is the first
        cycle boundary at or after ``arrival`` (the optimal profile: ``arrival`` itself,
        so its last cycle may be shorter or slightly longer than the others).
    a : ndarray, shape (n,)
        Acceleration at the start of each cycle.
    arrival : float
        When ``s`` reaches ``s_end``.
    s_end : float
        The distance along the path that ends the leg.
    j : ndarray, shape (n,) or None
        Jerk within each cycle; None for constant acceleration.
    """

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    arrival: float
    s_end: float
    j: np.ndarray | None = None

    @property
    def jerk(self) -> np.ndarray:
        """Jerk per cycle, zeros for constant acceleration."""
        return np.zeros_like(self.a) if self.j is None else self.j

    def ending_at(self, s_end: float) -> Profile:
        """The same motion, ended where it first reaches ``s_end`` (at or before its end)."""
        k = int(np.argmax(self.s[1:] >= s_end))
        cycle = self.t[k + 1] - self.t[k]
        arrival = self.t[k] + crossing(s_end - self.s[k], self.v[k], self.a[k], cycle)
        return Profile(self.t[:k + 2], self.s[:k + 2], self.v[:k + 2], self.a[:k + 1],
                       float(arrival), s_end)


def track(speed_path: np.ndarray, *, t0: float, v_start: float, limits: Limits, cycle: float,
          preview: float, s_end: float, t_limit: float) -> Profile | None:
    """Follow a speed path with constant acceleration per control cycle.

    Parameters
    ----------
    speed_path : ndarray, shape (n, 2)
        Columns ``(s, t)``, both non-decreasing, starting at ``(s0, t0)``.
    t0, v_start : float
        Start time (a cycle boundary) and speed.
    limits : Limits
        Speed and acceleration limits.
    cycle, preview : float
        Control cycle and preview horizon ``H``, seconds.
    s_end : float
        Distance along the path where the leg ends.
    t_limit : float
        Give up (return None) when the leg has not ended by then.
    """
    ref_s, ref_t = speed_path[:, 0], speed_path[:, 1]
    # Past its end the reference goes on at its mean speed over the last preview horizon:
    # the trace's last step is often a short correction onto the goal cell, and its slope
    # would make the preview brake for no reason.
    window = min(preview, ref_t[-1] - ref_t[0])
    v_last = v_start
    if window > 0:
        v_last = (ref_s[-1] - np.interp(ref_t[-1] - window, ref_t, ref_s)) / window
    v_last = float(np.clip(v_last, max(limits.v_min, CREEP_RTOL * limits.v_max), limits.v_max))

    def reference(t: float) -> float:
        if t >= ref_t[-1]:
            return ref_s[-1] + v_last * (t - ref_t[-1])
        return float(np.interp(t, ref_t, ref_s))

    n_max = int(np.ceil((t_limit - t0) / cycle)) + 1
    t, s, v, a = [t0], [float(ref_s[0])], [v_start], []
    for k in range(n_max):
        tk, sk, vk = t[-1], s[-1], v[-1]
        want = 2.0 * (reference(tk + preview) - sk - vk * preview) / preview**2
        want = min(max(want, -limits.a_max), limits.a_max)
        v_next = min(max(vk + want * cycle, limits.v_min), limits.v_max)
        ak = (v_next - vk) / cycle
        s_next = sk + vk * cycle + 0.5 * ak * cycle**2
        t.append(t0 + (k + 1) * cycle)
        s.append(s_next)
        v.append(v_next)
        a.append(ak)
        if s_next >= s_end:
            arrival = tk + crossing(s_end - sk, vk, ak, cycle)
            return Profile(np.array(t), np.array(s), np.array(v), np.array(a), arrival, s_end)
    return None


def constant(t0: float, s0: float, speed: float, s_end: float, cycle: float) -> Profile:
    """The nominal profile: constant ``speed`` from ``(s0, t0)`` to ``s_end``."""
    arrival = t0 + (s_end - s0) / speed
    n = max(1, int(np.ceil((arrival - t0) / cycle - COUNT)))
    t = t0 + cycle * np.arange(n + 1)
    return Profile(t, s0 + speed * (t - t0), np.full(n + 1, speed), np.zeros(n), arrival, s_end)


def join(profiles: list[Profile]) -> Profile:
    """Chain leg profiles; each must start at the previous one's last knot."""
    first, last = profiles[0], profiles[-1]
    if len(profiles) == 1:
        return first
    t = np.concatenate([first.t] + [p.t[1:] for p in profiles[1:]])
    s = np.concatenate([first.s] + [p.s[1:] for p in profiles[1:]])
    v = np.concatenate([first.v] + [p.v[1:] for p in profiles[1:]])
    a = np.concatenate([p.a for p in profiles])
    j = (None if all(p.j is None for p in profiles)
         else np.concatenate([p.jerk for p in profiles]))
    return Profile(t, s, v, a, last.arrival, last.s_end, j)


def samples(profile: Profile, path: Route, start_time: float,
            sample_dt: float) -> Samples:
    """Plan-file samples: every ``sample_dt`` from ``start_time``, the last one at arrival.

    ``control_cycle`` is a multiple of ``sample_dt`` (the loader checks), so every sample
    interval lies inside one cycle and the motion between consecutive samples is exactly
    the cycle's polynomial: ``a`` and ``j`` are the acceleration at the sample and the
    jerk to the next one.
    """
    cycles = profile.a.size
    per_cycle = max(1, round(float(profile.t[1] - profile.t[0]) / sample_dt))
    i = np.arange(int(np.floor((profile.arrival - start_time) / sample_dt)) + 1)
    i = i[start_time + i * sample_dt < profile.arrival - SAME_TIME]
    # Index arithmetic, not a search over float knots: a sample on a cycle boundary must
    # take the polynomial of the cycle that follows it; samples past the last full cycle
    # belong to the last (possibly shorter or longer) one.
    n = np.append(np.minimum(i // per_cycle, cycles - 1), cycles - 1)
    tau_end = _arrival_in_last_cycle(profile)
    t = np.append(start_time + i * sample_dt, profile.t[-2] + tau_end)
    tau = np.append((i - n[:-1] * per_cycle) * sample_dt, tau_end)
    a0, j = profile.a[n], profile.jerk[n]
    a = a0 + j * tau
    if np.any(a != 0) or np.any(j != 0):
        s, v = _stepped(t, a, j, float(profile.s[0]), float(profile.v[0]))
        _end_at(t, s, v, a, j, profile.s_end)
    else:
        # Constant speed (the nominal motion): the closed form, exactly the nominal.
        s = profile.s[n] + tau * profile.v[n]
        v = profile.v[n].astype(float)
    s[-1] = profile.s_end
    xy = path.position(s)
    return Samples(t, s, v, a, xy[..., 0], xy[..., 1], path.heading(s), j)


def _stepped(t: np.ndarray, a: np.ndarray, j: np.ndarray, s0: float,
             v0: float) -> tuple[np.ndarray, np.ndarray]:
    """``s`` and ``v`` at the sample times ``t``, each from the previous sample's by the
    step's own polynomial, in the order ``tigrid verify`` evaluates it.

    From the cycle's knot instead, a slow sample is a difference of large knot terms
    (``v_k + tau a_k`` with ``v_k`` >> ``v``), whose rounding exceeds what the verifier
    allows a step of that size (seed 36 of the random family stopped at 0.008 m/s
    between an obstacle and its own path was declared infeasible for it). Stepping
    drifts from the knots by a few units of rounding per step, far below every bound's
    tolerance, and the planner verifies the samples themselves.

    The steps are sums in order: ``np.add.accumulate`` adds left to right, one after
    the other, so ``v[k + 1] = v[k] + dv[k]`` (and then ``s``) come out as the loop over
    the samples gives them, bit for bit.
    """
    h = np.diff(t)
    a, j = a[:-1], j[:-1]
    v = np.add.accumulate(np.concatenate([[v0], h * (a + 0.5 * h * j)]))
    s = np.add.accumulate(np.concatenate([[s0], h * (v[:-1] + h * (0.5 * a + h * j / 6.0))]))
    return s, v


def _end_at(t: np.ndarray, s: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray,
            s_end: float) -> None:
    """Move the last sample (in place) to where the stepped motion reaches ``s_end``:
    Newton steps on the last step's polynomial from the sample before it, then its
    ``v`` and ``a`` from that step (the stepping's drift, summed over thousands of
    samples, is more than the verifier allows the last step alone)."""
    s0, v0, a0, j0 = float(s[-2]), float(v[-2]), float(a[-2]), float(j[-2])
    t[-1] = t[-2] + _reaching(s0, v0, a0, j0, s_end, float(t[-1] - t[-2]))
    h = float(t[-1] - t[-2])
    v[-1] = v0 + h * (a0 + 0.5 * h * j0)
    a[-1] = a0 + j0 * h


def _arrival_in_last_cycle(profile: Profile) -> float:
    """When, from the last cycle's start, its polynomial reaches ``s_end``: the profile's
    arrival sharpened to rounding, so that the last sample (at ``s_end``) follows from
    the one before it as the verifier requires."""
    k = profile.a.size - 1
    return _reaching(float(profile.s[k]), float(profile.v[k]), float(profile.a[k]),
                     float(profile.jerk[k]), profile.s_end,
                     float(profile.arrival - profile.t[-2]))


def _reaching(s0: float, v0: float, a0: float, j: float, s_end: float, tau: float) -> float:
    """When the polynomial ``s0 + v0 t + a0 t^2 / 2 + j t^3 / 6`` reaches ``s_end``: up
    to three Newton steps from ``tau``, each kept only while it stays in ``(0, tau]``
    (plus SAME_TIME). A motion creeping into its goal (speed ~ 0) would be sent far off
    its step by rounding-sized misses; sharpening only moves the time within it."""
    limit = tau + SAME_TIME
    for _ in range(3):
        speed = v0 + tau * (a0 + 0.5 * j * tau)
        if not speed > 0:
            break
        step = (s0 + tau * (v0 + tau * (0.5 * a0 + tau * j / 6.0)) - s_end) / speed
        if not 0 < tau - step <= limit:
            break
        tau -= step
    return float(tau)


def crossing(distance: float, v: float, a: float, cycle: float) -> float:
    """Time within a cycle to cover ``distance`` from speed ``v`` at acceleration ``a``.

    The smaller root of ``a tau^2 / 2 + v tau = distance`` in the form that does not
    cancel when ``a`` is tiny: ``tau = 2 d / (v + sqrt(v^2 + 2 a d))``.
    """
    denominator = v + np.sqrt(max(v * v + 2.0 * a * distance, 0.0))
    if denominator <= 0.0:
        return cycle
    return float(min(max(2.0 * distance / denominator, 0.0), cycle))
