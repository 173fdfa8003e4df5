"""An independent judge of plans: dense sampling, written from formats.md alone.

It shares no code with tigrid (it imports nothing from it): its own path geometry, its own
reading of the samples and a plain dense-sampling collision test. It is not rigorous; it
says ``clear`` only when the sampled clearance exceeds the resolution, ``collides`` only
when a sampled distance is below R_i + R_j, and ``unsure`` in between, so tests built on it
keep their margins wider than the resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# The oracle's own slack for "the samples follow constant acceleration" and the limits:
# looser than tigrid's, so what it calls broken is broken by any standard.
RTOL = 1e-9


@dataclass
class Judgement:
    """What the oracle found: ``broken`` (rules other than collisions), ``collides``
    (a sampled overlap, pair -> clearance), ``unsure`` (pairs too close to call)."""

    broken: list[str] = field(default_factory=list)
    collides: dict[tuple[str, str], float] = field(default_factory=dict)
    unsure: dict[tuple[str, str], float] = field(default_factory=dict)
    clearance: dict[tuple[str, str], float] = field(default_factory=dict)

    @property
    def unsafe(self) -> bool:
        return bool(self.broken or self.collides)


class Way:
    """A chain of lines and arcs by arc length (formats.md), from the raw scenario table."""

    def __init__(self, start, path):
        self.pieces = []
        x, y = map(float, start)
        for seg in path:
            if "line" in seg:
                ex, ey = map(float, seg["line"])
                length = math.hypot(ex - x, ey - y)
                self.pieces.append(("line", (x, y), ((ex - x) / length, (ey - y) / length),
                                    length))
                x, y = ex, ey
            else:
                cx, cy = map(float, seg["arc"])
                r = math.hypot(x - cx, y - cy)
                theta0 = math.atan2(y - cy, x - cx)
                sweep = math.radians(float(seg["sweep"]))
                self.pieces.append(("arc", (cx, cy, r, theta0), math.copysign(1, sweep),
                                    r * abs(sweep)))
                x, y = cx + r * math.cos(theta0 + sweep), cy + r * math.sin(theta0 + sweep)
        self.length = sum(p[3] for p in self.pieces)

    def at(self, s):
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        out = np.full(s.shape + (2,), np.nan)
        before = 0.0
        for n, (kind, a, b, length) in enumerate(self.pieces):
            last = n == len(self.pieces) - 1
            mask = (s >= before) & ((s <= before + length) if last else (s < before + length))
            u = s[mask] - before
            if kind == "line":
                out[mask] = np.column_stack([a[0] + u * b[0], a[1] + u * b[1]])
            else:
                cx, cy, r, theta0 = a
                theta = theta0 + b * u / r
                out[mask] = np.column_stack([cx + r * np.cos(theta), cy + r * np.sin(theta)])
            before += length
        return out


class Mover:
    """s(t) of one object: the plan's samples (constant acceleration from each sample to
    the next, constant jerk when they carry ``j``) or, for an obstacle, the scenario's
    constant nominal speed."""

    def __init__(self, spec, samples=None):
        self.way = Way(spec["start"], spec["path"])
        self.radius = float(spec["radius"])
        t0 = float(spec.get("start_time", 0.0))
        if samples is None:
            speed = float(spec["speed"])
            self.t = np.array([t0, t0 + self.way.length / speed])
            self.s = np.array([0.0, self.way.length])
            self.v = np.array([speed, speed])
            self.a = np.zeros(2)
            self.j = np.zeros(2)
        else:
            self.t, self.s, self.v, self.a = (np.asarray(samples[k], dtype=float)
                                              for k in "tsva")
            self.j = np.asarray(samples.get("j", np.zeros(self.t.size)), dtype=float)
        # The top speed from 20 points per interval plus a margin for what lies between:
        # the speed changes by at most (|a| + |j| h) h / 20 from one point to the next.
        h = np.diff(self.t)
        u = np.linspace(0.0, 1.0, 21)[:, None] * h
        v, a, j = self.v[:-1], self.a[:-1], self.j[:-1]
        inside = v + a * u + 0.5 * j * u * u
        slack = (np.abs(a) + np.abs(j) * h) * h / 20
        self.top_speed = float(max(np.max(np.abs(self.v)),
                                   np.max(np.abs(inside) + slack, initial=0.0)))

    def s_at(self, t):
        t = np.clip(t, self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 1)
        tau = t - self.t[k]
        return self.s[k] + self.v[k] * tau + 0.5 * self.a[k] * tau * tau \
            + self.j[k] * tau**3 / 6

    def xy(self, t):
        return self.way.at(self.s_at(t))


def judge(scenario: dict, plan: dict, resolution: float = 1e-4) -> Judgement:
    """Judge ``plan`` (a plan file's JSON) for ``scenario`` (the TOML table as a dict)."""
    out = Judgement()
    specs = {o["name"]: o for o in scenario["object"]}
    planning = scenario.get("planning", {})
    stay = planning.get("after_goal", "vanish") == "stay"
    sample_dt = float(planning.get("sample_dt", 0.01))
    names = [o["name"] for o in plan["objects"]]
    entries = {o["name"]: o for o in plan["objects"]}
    if len(set(names)) != len(names) or not set(names) <= set(specs):
        out.broken.append("objects: duplicated or unknown")
        return out
    robots = sorted((o for o in specs.values() if o.get("controllable")),
                    key=lambda o: o["priority"])
    if any(r["name"] not in entries for r in robots):
        out.broken.append("objects: a controllable object is missing")
        return out
    movers = {}
    for name, spec in specs.items():
        if spec.get("controllable"):
            movers[name] = Mover(spec, entries[name]["samples"])
            _rules(spec, entries[name], movers[name], sample_dt, out)
        else:
            movers[name] = Mover(spec)
            if name in entries:
                _obstacle_rules(spec, entries[name], movers[name], out)
    if out.broken:  # unsafe already; the collision pass would only cost time
        return out
    for robot in robots:
        for other in specs.values():
            if other is robot or (other.get("controllable")
                                  and other["priority"] > robot["priority"]):
                continue
            _pair(robot["name"], other["name"], movers[robot["name"]], movers[other["name"]],
                  stay, resolution, out)
    return out


def _rules(spec, entry, m: Mover, sample_dt: float, out: Judgement) -> None:
    name, length = spec["name"], m.way.length
    t, s, v, a, j = m.t, m.s, m.v, m.a, m.j
    h = np.diff(t)
    u = np.linspace(0.0, 1.0, 21)[:, None] * h
    speeds = v[:-1] + a[:-1] * u + 0.5 * j[:-1] * u * u
    big = max(1.0, length)
    checks = {
        "status": entry["status"] in ("planned", "unchanged", "infeasible"),
        "times increase": bool(np.all(h > 0)),
        "spacing": bool(np.all(h <= sample_dt * (1 + RTOL))),
        "start": (abs(t[0] - float(spec.get("start_time", 0.0))) <= RTOL * max(1, abs(t[0]))
                  and abs(s[0]) <= RTOL * big
                  and abs(v[0] - float(spec["speed"])) <= RTOL * float(spec["speed"])),
        "goal": abs(s[-1] - length) <= RTOL * big,
        "s follows": bool(np.all(np.abs(s[:-1] + v[:-1] * h + 0.5 * a[:-1] * h * h
                                        + j[:-1] * h**3 / 6 - s[1:]) <= RTOL * big)),
        "v follows": bool(np.all(np.abs(v[:-1] + a[:-1] * h + 0.5 * j[:-1] * h * h - v[1:])
                                 <= RTOL * float(spec["v_max"]))),
        "v_max": bool(np.all(v <= float(spec["v_max"]) * (1 + RTOL))
                      and np.all(speeds <= float(spec["v_max"]) * (1 + RTOL))),
        "v_min": bool(np.all(v >= float(spec.get("v_min", 0.0)) - RTOL * float(spec["v_max"]))
                      and np.all(speeds >= float(spec.get("v_min", 0.0))
                                 - RTOL * float(spec["v_max"]))),
        "a_max": bool(np.all(np.abs(a[:-1]) <= float(spec["a_max"]) * (1 + RTOL))
                      and np.all(np.abs(a[:-1] + j[:-1] * h)
                                 <= float(spec["a_max"]) * (1 + RTOL))),
    }
    xy = m.way.at(s)
    checks["path"] = bool(np.all(np.hypot(xy[:, 0] - np.asarray(entry["samples"]["x"]),
                                          xy[:, 1] - np.asarray(entry["samples"]["y"]))
                                 <= RTOL * big))
    if entry["status"] in ("unchanged", "infeasible"):
        speed = float(spec["speed"])
        t0 = float(spec.get("start_time", 0.0))
        checks["nominal"] = bool(np.all(np.abs(v - speed) <= RTOL * speed)
                                 and np.all(np.abs(s - speed * (t - t0)) <= RTOL * big))
    out.broken += [f"{name}: {what}" for what, ok in checks.items() if not ok]


def _obstacle_rules(spec, entry, m: Mover, out: Judgement) -> None:
    t = np.asarray(entry["samples"]["t"], dtype=float)
    s = np.asarray(entry["samples"]["s"], dtype=float)
    slack = RTOL * max(1.0, abs(m.t[-1]))
    inside = (t >= m.t[0] - slack) & (t <= m.t[-1] + slack)
    if entry["status"] != "uncontrolled" or not inside.all() or np.any(
            np.abs(s - m.s_at(t)) > RTOL * max(1.0, m.way.length)):
        out.broken.append(f"{spec['name']}: obstacle samples are not its nominal motion")


def _pair(a_name, b_name, a: Mover, b: Mover, stay: bool, resolution: float,
          out: Judgement) -> None:
    lo = max(a.t[0], b.t[0])
    hi = max(a.t[-1], b.t[-1]) if stay else min(a.t[-1], b.t[-1])
    if hi < lo:
        return
    speed = max(a.top_speed + b.top_speed, 1e-12)

    def distances(t):
        return np.hypot(*(a.xy(t) - b.xy(t)).T)

    # Coarse samples, then fine ones only in the coarse steps that may hold the minimum:
    # within a step the distance is at most ``coarse / 2`` below its sampled ends.
    coarse = max(resolution, 1e-2)
    t = np.concatenate([np.linspace(lo, hi, int(math.ceil((hi - lo) * speed / coarse)) + 1),
                        a.t[(a.t >= lo) & (a.t <= hi)], b.t[(b.t >= lo) & (b.t <= hi)]])
    t = np.unique(t)
    d = distances(t)
    near = np.flatnonzero(np.minimum(d[:-1], d[1:]) - coarse <= d.min())
    fine = np.concatenate([np.linspace(t[k], t[k + 1], int(math.ceil(
        (t[k + 1] - t[k]) * speed / resolution)) + 1) for k in near])
    closest = min(float(d.min()), float(distances(fine).min()))
    clear = closest - a.radius - b.radius
    key = (a_name, b_name)
    out.clearance[key] = clear
    if clear < -1e-9:
        out.collides[key] = clear
    elif clear <= resolution:
        out.unsure[key] = clear


def profile_samples(spec: dict, accelerations, cycle: float = 0.1,
                    sample_dt: float = 0.01) -> dict:
    """Plan-file samples of ``spec`` (a raw object table) driven by constant accelerations
    per control cycle (then a = 0), from its start at nominal speed to the end of its path:
    every ``sample_dt``, the last one at the arrival. The tests' own generator."""
    way = Way(spec["start"], spec["path"])
    length, t0 = way.length, float(spec.get("start_time", 0.0))
    per_cycle = round(cycle / sample_dt)
    knots_s, knots_v, acc = [0.0], [float(spec["speed"])], []
    while True:
        a = float(accelerations[len(acc)]) if len(acc) < len(accelerations) else 0.0
        s, v = knots_s[-1], knots_v[-1]
        if v <= 0 and a <= 0:
            raise ValueError("the profile stops before the goal")
        acc.append(a)
        knots_s.append(s + v * cycle + 0.5 * a * cycle * cycle)
        knots_v.append(v + a * cycle)
        if knots_s[-1] >= length:
            break
    n = len(acc) - 1
    s, v, a = knots_s[n], knots_v[n], acc[n]
    remaining = length - s
    tau = 2 * remaining / (v + math.sqrt(max(v * v + 2 * a * remaining, 0.0)))
    arrival = t0 + n * cycle + tau
    j = np.arange(int(math.floor((arrival - t0) / sample_dt)) + 1)
    j = j[t0 + j * sample_dt < arrival - 1e-9]
    k = j // per_cycle
    taus = (j - k * per_cycle) * sample_dt
    S, V, A = np.array(knots_s), np.array(knots_v), np.array(acc)
    t = np.append(t0 + j * sample_dt, arrival)
    s_out = np.append(S[k] + V[k] * taus + 0.5 * A[k] * taus**2, length)
    v_out = np.append(V[k] + A[k] * taus, v + a * tau)
    a_out = np.append(A[k], a)
    xy = way.at(s_out)
    return {"t": t.tolist(), "s": s_out.tolist(), "v": v_out.tolist(), "a": a_out.tolist(),
            "x": xy[:, 0].tolist(), "y": xy[:, 1].tolist()}


def plan_of(scenario: dict, samples: dict[str, dict], statuses: dict[str, str] | None = None):
    """A plan file's JSON for ``scenario`` with these samples for its controllable objects
    and the nominal motion (sampled like tigrid does) for its obstacles."""
    statuses = statuses or {}
    planning = scenario.get("planning", {})
    sample_dt = float(planning.get("sample_dt", 0.01))
    cycle = float(planning.get("control_cycle", 0.1))
    objects = []
    for spec in scenario["object"]:
        controllable = bool(spec.get("controllable", False))
        own = samples[spec["name"]] if controllable else profile_samples(spec, [], cycle,
                                                                          sample_dt)
        status = statuses.get(spec["name"], "planned" if controllable else "uncontrolled")
        objects.append({"name": spec["name"], "controllable": controllable,
                        "priority": spec.get("priority"), "status": status,
                        "reason": "a test" if status == "infeasible" else None,
                        "samples": own})
    return {"scenario": scenario["name"], "tigrid_version": "test", "settings": {},
            "objects": objects, "timings": {}}
