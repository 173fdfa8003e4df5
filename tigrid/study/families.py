"""Scenario families: seeded generators of scenarios for benchmarks and studies.

Every family is a function ``(seed, **parameters) -> dict`` returning a scenario mapping in
the file format (docs/formats.md); :func:`to_toml` writes it and the normal loader
(:func:`tigrid.model.scenario.parse_scenario`) reads it back. One seed always gives the
same scenario. :data:`FAMILIES` lists them with their parameters, and ``tigrid generate
<family>`` is built from that list.

Families
--------
fleet
    ``robots`` controllable robots on parallel lanes 400 long (along x, from x = 0 to
    x = 400, lanes 10 apart, radius 2, speed 5, v_max 10, v_min 0 so that a robot may
    wait, a_max 2, priorities by lane), and ``obstacles`` uncontrolled ones crossing the
    lanes at right angles (radius 2, speed uniform in [4, 8], crossing at x uniform in
    [40, 360], northbound or southbound, starting at a time uniform in [0, 60] s).
    ``density = "dense"``: every obstacle crosses every lane, from 10 below the first lane
    to 10 above the last. ``density = "sparse"``: each obstacle crosses one or two
    neighbouring lanes, from 5 before the first of them to 5 past the last, like traffic
    in a yard. The horizon is set to 160 s (twice a robot's nominal travel), so the grid
    of every robot has the same size whatever the fleet.
crossing
    One robot on a straight path 200 long (along x from the origin; radius 5, speed 10,
    v_max 20, v_min 0, a_max 5) and ``obstacles`` uncontrolled ones crossing it, each
    aimed at a nominal conflict: it crosses the robot's path at x uniform in [60, 140],
    at an angle uniform in [30, 150] degrees (from either side), with radius uniform in
    [3, 5] and speed uniform in [6, 14], and reaches the crossing point when the robot
    nominally does, give or take a time uniform in [-1.5, 1.5] s; it starts at t = 0 and
    moves on 60 past the crossing point. The small batch studies' family (``tigrid
    batch --generate crossing``): a plan takes a fraction of a second.
random
    The speed-profile quality family (``tigrid bench quality``). 1-3 robots (uniform),
    each on a path of 1-3 segments from a start in a 200 x 200 square (robot k shifted by
    250 k along x so that robots start apart): each segment a line of length uniform in
    [30, 120] in a uniform direction or an arc of radius uniform in [20, 60] and sweep
    uniform in [30, 180] degrees either way; radius uniform in [2, 6], speed uniform in
    [5, 12], v_max = speed x uniform [1.2, 3], v_min 0, a_max uniform in [2, 10], start
    time 0. 1-4 obstacles (uniform), each aimed at a nominal collision: at a point of a
    uniformly chosen robot's path at s = L x uniform [0.3, 0.9], when that robot nominally
    passes it, give or take uniform [-1.5, 1.5] s, from a uniform direction, with radius
    uniform in [2, 6] and speed uniform in [4, 16], coming from 40-100 before that point
    and going on 40-100 past it.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FLEET_LANE_LENGTH = 400.0
FLEET_LANE_SPACING = 10.0
FLEET_HORIZON = 160.0
DENSITIES = ("dense", "sparse")


@dataclass(frozen=True)
class Option:
    """One parameter of a family: its name, type, default, help and allowed values."""

    name: str
    type: type
    default: object
    help: str
    choices: tuple | None = None


@dataclass(frozen=True)
class Family:
    """A scenario family: ``build(seed, **parameters)`` gives a scenario mapping."""

    name: str
    help: str
    options: tuple[Option, ...]
    build: Callable[..., dict]


def fleet(seed: int, robots: int, obstacles: int, density: str = "sparse") -> dict:
    """A lane-crossing fleet (see the module docstring).

    Parameters
    ----------
    seed : int
        Seeds the obstacles' crossing points, directions, speeds and start times.
    robots : int
        Robots, >= 1; robot ``k`` (from 1) has priority ``k`` on lane y = 10 (k - 1).
    obstacles : int
        Crossing obstacles, >= 0.
    density : {"dense", "sparse"}
        Every obstacle crosses every lane, or one or two neighbouring lanes.
    """
    if robots < 1 or obstacles < 0:
        raise ValueError(f"fleet: need robots >= 1 and obstacles >= 0, got {robots}, "
                         f"{obstacles}")
    if density not in DENSITIES:
        raise ValueError(f"fleet: density must be one of {', '.join(DENSITIES)}, "
                         f"got {density!r}")
    rng = np.random.default_rng(seed)
    lanes = FLEET_LANE_SPACING * np.arange(robots)
    objects = [{"name": f"robot{k + 1}", "controllable": True, "priority": k + 1,
                "radius": 2.0, "speed": 5.0, "v_max": 10.0, "v_min": 0.0, "a_max": 2.0,
                "start": [0.0, float(y)], "path": [{"line": [FLEET_LANE_LENGTH, float(y)]}]}
               for k, y in enumerate(lanes)]
    for j in range(obstacles):
        x = float(rng.uniform(40.0, FLEET_LANE_LENGTH - 40.0))
        if density == "dense":
            y0, y1 = lanes[0] - 10.0, lanes[-1] + 10.0
        else:
            first = int(rng.integers(robots))
            last = min(first + int(rng.integers(2)), robots - 1)
            y0, y1 = lanes[first] - 5.0, lanes[last] + 5.0
        if rng.random() < 0.5:
            y0, y1 = y1, y0
        objects.append({"name": f"obstacle{j + 1}", "radius": 2.0,
                        "speed": round(float(rng.uniform(4.0, 8.0)), 3),
                        "start_time": round(float(rng.uniform(0.0, 60.0)), 3),
                        "start": [round(x, 3), float(y0)],
                        "path": [{"line": [round(x, 3), float(y1)]}]})
    return {"name": f"fleet-{density}-{robots}x{obstacles}-seed{seed}",
            "description": f"{robots} robots on parallel lanes, {obstacles} {density} "
                           f"crossing obstacles (tigrid generate fleet, seed {seed})",
            "planning": {"horizon": FLEET_HORIZON},
            "object": objects}


CROSSING_LENGTH = 200.0
CROSSING_SPEED = 10.0


def crossing(seed: int, obstacles: int = 2) -> dict:
    """A robot on a line and ``obstacles`` crossing it (see the module docstring).

    Parameters
    ----------
    seed : int
        Seeds each obstacle's crossing point, angle, side, radius, speed and timing.
    obstacles : int
        Crossing obstacles, >= 1.
    """
    if obstacles < 1:
        raise ValueError(f"crossing: need obstacles >= 1, got {obstacles}")
    rng = np.random.default_rng(seed)
    objects = [{"name": "robot", "controllable": True, "priority": 1, "radius": 5.0,
                "speed": CROSSING_SPEED, "v_max": 20.0, "v_min": 0.0, "a_max": 5.0,
                "start": [0.0, 0.0], "path": [{"line": [CROSSING_LENGTH, 0.0]}]}]
    for j in range(obstacles):
        x = float(rng.uniform(60.0, 140.0))
        angle = math.radians(float(rng.uniform(30.0, 150.0)))
        side = 1.0 if rng.random() < 0.5 else -1.0
        radius = round(float(rng.uniform(3.0, 5.0)), 3)
        speed = round(float(rng.uniform(6.0, 14.0)), 3)
        meet = x / CROSSING_SPEED + float(rng.uniform(-1.5, 1.5))
        # Unit direction of travel; it crosses y = 0 at (x, 0) after `meet` seconds.
        dx, dy = math.cos(angle), side * math.sin(angle)
        before, after = speed * meet, 60.0
        objects.append({
            "name": f"obstacle{j + 1}", "radius": radius, "speed": speed,
            "start": [round(x - dx * before, 3), round(-dy * before, 3)],
            "path": [{"line": [round(x + dx * after, 3), round(dy * after, 3)]}]})
    return {"name": f"crossing-{obstacles}-seed{seed}",
            "description": f"a robot on a line, {obstacles} obstacle(s) crossing it "
                           f"(tigrid generate crossing, seed {seed})",
            "object": objects}


def random(seed: int) -> dict:
    """A random quality-benchmark scenario (see the module docstring).

    Parameters
    ----------
    seed : int
        Seeds everything: robot count, paths and limits, obstacle count and aims.
    """
    rng = np.random.default_rng(seed)
    robots, routes = [], []
    for k in range(int(rng.integers(1, 4))):
        speed = round(float(rng.uniform(5.0, 12.0)), 3)
        start = [round(float(rng.uniform(0.0, 200.0)) + 250.0 * k, 3),
                 round(float(rng.uniform(0.0, 200.0)), 3)]
        path, points = _random_path(rng, tuple(start))
        robots.append({"name": f"robot{k + 1}", "controllable": True, "priority": k + 1,
                       "radius": round(float(rng.uniform(2.0, 6.0)), 3), "speed": speed,
                       "v_max": round(speed * float(rng.uniform(1.2, 3.0)), 3),
                       "v_min": 0.0, "a_max": round(float(rng.uniform(2.0, 10.0)), 3),
                       "start": start, "path": path})
        routes.append(points)
    obstacles = []
    for j in range(int(rng.integers(1, 5))):
        k = int(rng.integers(len(robots)))
        points = routes[k]
        s_hit = float(rng.uniform(0.3, 0.9) * points[-1][0])
        hit = _point_at(points, s_hit)
        t_hit = s_hit / robots[k]["speed"] + float(rng.uniform(-1.5, 1.5))
        angle = float(rng.uniform(0.0, 2.0 * math.pi))
        speed = round(float(rng.uniform(4.0, 16.0)), 3)
        before, after = float(rng.uniform(40.0, 100.0)), float(rng.uniform(40.0, 100.0))
        dx, dy = math.cos(angle), math.sin(angle)
        obstacles.append({
            "name": f"obstacle{j + 1}", "radius": round(float(rng.uniform(2.0, 6.0)), 3),
            "speed": speed, "start_time": round(float(t_hit - before / speed), 3),
            "start": [round(hit[0] - dx * before, 3), round(hit[1] - dy * before, 3)],
            "path": [{"line": [round(hit[0] + dx * after, 3), round(hit[1] + dy * after, 3)]}]})
    return {"name": f"random-seed{seed}",
            "description": f"{len(robots)} robot(s), {len(obstacles)} obstacle(s) aimed at "
                           f"nominal collisions (tigrid generate random, seed {seed})",
            "object": robots + obstacles}


def _random_path(rng: np.random.Generator, start: tuple[float, float]):
    """1-3 random segments from ``start``: the path tables and a polyline of
    ``(s, x, y)`` points (arcs every 2 degrees) to aim obstacles at."""
    path, point, s = [], start, 0.0
    points = [(0.0, *start)]
    for _ in range(int(rng.integers(1, 4))):
        if rng.random() < 0.5:
            angle = float(rng.uniform(0.0, 2.0 * math.pi))
            length = float(rng.uniform(30.0, 120.0))
            end = (round(point[0] + length * math.cos(angle), 3),
                   round(point[1] + length * math.sin(angle), 3))
            path.append({"line": list(end)})
            s += math.dist(point, end)
            points.append((s, *end))
            point = end
        else:
            angle = float(rng.uniform(0.0, 2.0 * math.pi))
            radius = float(rng.uniform(20.0, 60.0))
            centre = (round(point[0] + radius * math.cos(angle), 3),
                      round(point[1] + radius * math.sin(angle), 3))
            sweep = round(float(rng.choice([-1.0, 1.0]) * rng.uniform(30.0, 180.0)), 3)
            path.append({"arc": list(centre), "sweep": sweep})
            r = math.dist(point, centre)
            a0 = math.atan2(point[1] - centre[1], point[0] - centre[0])
            for step in np.linspace(0.0, 1.0, max(2, int(abs(sweep) / 2)) + 1)[1:]:
                a = a0 + math.radians(sweep) * step
                points.append((s + r * math.radians(abs(sweep)) * step,
                               centre[0] + r * math.cos(a), centre[1] + r * math.sin(a)))
            s = points[-1][0]
            point = points[-1][1:]
    return path, points


def _point_at(points, s: float) -> tuple[float, float]:
    s_all = np.array([p[0] for p in points])
    return (float(np.interp(s, s_all, [p[1] for p in points])),
            float(np.interp(s, s_all, [p[2] for p in points])))


FAMILIES: dict[str, Family] = {
    "crossing": Family(
        "crossing", "a robot on a line, obstacles crossing it near its nominal times",
        (Option("obstacles", int, 2, "crossing obstacles (default: 2)"),),
        crossing),
    "fleet": Family(
        "fleet", "robots on parallel lanes, obstacles crossing them",
        (Option("robots", int, 8, "robots, one per lane (default: 8)"),
         Option("obstacles", int, 16, "crossing obstacles (default: 16)"),
         Option("density", str, "sparse", "dense: every obstacle crosses every lane; "
                "sparse (default): one or two lanes each", DENSITIES)),
        fleet),
    "random": Family(
        "random", "1-3 robots on lines, arcs and composite paths, 1-4 obstacles aimed at "
        "nominal collisions (the quality benchmark's family)", (), random),
}


def generate(family: str, seed: int, **parameters) -> dict:
    """The scenario mapping of ``family`` for ``seed`` and ``parameters``."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; known: {', '.join(FAMILIES)}")
    return FAMILIES[family].build(seed, **parameters)


def write_family(family: str, seed: int, count: int, out_dir: str | os.PathLike,
                 **parameters) -> list[Path]:
    """Write ``count`` scenarios of ``family``, seeds ``seed`` .. ``seed + count - 1``, as
    ``out_dir/<name>.toml`` (created if missing, in an existing parent) and return their
    paths.

    Each is checked by the loader before anything is written.
    """
    from tigrid.files import write_atomic
    from tigrid.model.scenario import parse_scenario

    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    out = Path(out_dir)
    scenarios = [generate(family, seed + i, **parameters) for i in range(count)]
    paths = [out / f"{data['name']}.toml" for data in scenarios]
    for data, path in zip(scenarios, paths, strict=True):
        parse_scenario(data, source=str(path))
    out.mkdir(exist_ok=True)
    for data, path in zip(scenarios, paths, strict=True):
        write_atomic(path, to_toml(data))
    return paths


def to_toml(scenario: dict) -> str:
    """A scenario mapping as TOML text: one ``[[object]]`` table per object, values inline.

    Values are what families produce (strings, booleans, finite numbers, arrays and
    tables of them); a JSON string is a valid TOML basic string.
    """
    lines = [f"{key} = {_value(value)}" for key, value in scenario.items()
             if key not in ("planning", "object")]
    if scenario.get("planning"):
        lines += ["", "[planning]"] + [f"{k} = {_value(v)}"
                                       for k, v in scenario["planning"].items()]
    for obj in scenario["object"]:
        lines += ["", "[[object]]"] + [f"{k} = {_value(v)}" for k, v in obj.items()]
    return "\n".join(lines) + "\n"


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise ValueError(f"to_toml: a scenario value must be finite, got {value}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"to_toml: cannot write a {type(value).__name__}")
