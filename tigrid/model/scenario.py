"""Scenario files: TOML in, frozen dataclasses out, every bad input a one-line ScenarioError.

The format is docs/formats.md. Messages read
``scenarios/x.toml: object 'robot1': key 'v_max': must be >= speed (10.0), got 5.0``;
path segments are named ``path[i]`` with ``i`` counted from 0.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tigrid.errors import ScenarioError, describe
from tigrid.files import read_text
from tigrid.model.settings import AfterGoal, Objective, ProfileKind, Regions, Settings, Solver
from tigrid.tolerances import SAME_POINT
from tigrid.units import LENGTHS, Units

# The settings' vocabulary is the scenario's: ``from tigrid.model.scenario import Regions``.
__all__ = ["AfterGoal", "Arc", "Line", "ObjectSpec", "Objective", "Point", "Regions",
           "Scenario", "Segment", "Settings", "Solver", "load_scenario", "parse_scenario"]

Point = tuple[float, float]

# Scenario files are hand-written tables: a megabyte is thousands of objects.
MAX_SCENARIO_BYTES = 1 << 20
# Every number of a scenario is at most this in magnitude, and so is every object's
# nominal travel time: sums and products of a few of them stay far from overflow.
MAX_MAGNITUDE = 1e12


@dataclass(frozen=True)
class Line:
    """A straight segment to ``end``; ``arrive`` is a desired arrival time at its end."""

    end: Point
    arrive: float | None = None

    def end_point(self, start: Point) -> Point:
        """Where the segment ends when it starts at ``start``."""
        return self.end


@dataclass(frozen=True)
class Arc:
    """A circular arc about ``centre`` by ``sweep`` degrees (+ = counter-clockwise)."""

    centre: Point
    sweep: float
    arrive: float | None = None

    def radius(self, start: Point) -> float:
        """Radius of the arc when it starts at ``start``."""
        return math.dist(start, self.centre)

    def end_point(self, start: Point) -> Point:
        """Where the arc ends when it starts at ``start``."""
        cx, cy = self.centre
        angle = math.atan2(start[1] - cy, start[0] - cx) + math.radians(self.sweep)
        r = self.radius(start)
        return (cx + r * math.cos(angle), cy + r * math.sin(angle))


Segment = Line | Arc


@dataclass(frozen=True)
class ObjectSpec:
    """One ``[[object]]`` table. Controllable-only fields are None for obstacles."""

    name: str
    controllable: bool
    priority: int | None
    radius: float
    speed: float
    start_time: float
    v_max: float | None
    v_min: float | None
    a_max: float | None
    start: Point
    path: tuple[Segment, ...]
    j_max: float | None = None
    a_lat_max: float | None = None


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``source`` is the file path used in error messages."""

    name: str
    description: str
    planning: Settings
    objects: tuple[ObjectSpec, ...]
    source: str = field(default="<string>")
    units: Units = field(default=Units())

    def object(self, name: str) -> ObjectSpec:
        """The object called ``name`` (KeyError if there is none)."""
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(f"{self.source}: no object named {name!r}")

    def controllable(self) -> tuple[ObjectSpec, ...]:
        """Controllable objects in planning order (priority 1 first)."""
        return tuple(sorted((o for o in self.objects if o.controllable), key=lambda o: o.priority))

    def uncontrolled(self) -> tuple[ObjectSpec, ...]:
        """Obstacles, in file order."""
        return tuple(o for o in self.objects if not o.controllable)

    def avoided_by(self, obj: ObjectSpec) -> tuple[ObjectSpec, ...]:
        """What ``obj`` must avoid: every uncontrolled object and every higher priority."""
        return tuple(other for other in self.objects if other.name != obj.name and (
            not other.controllable or other.priority < obj.priority))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ScenarioError
        For a missing or unreadable file, one larger than :data:`MAX_SCENARIO_BYTES`, a
        TOML syntax error (with its line), nesting too deep to parse and every invalid
        value; the message names the file, the object and the key.
    """
    return parse_scenario(read_toml(path), source=str(path))


def read_toml(path: str | Path) -> dict:
    """The decoded TOML of a scenario file, not yet validated (see :func:`parse_scenario`).

    Raises
    ------
    ScenarioError
        For a missing or unreadable file, one larger than :data:`MAX_SCENARIO_BYTES`,
        text that is not UTF-8, a TOML syntax error and nesting too deep to parse.
    """
    source = str(path)
    try:
        text = read_text(path, MAX_SCENARIO_BYTES, "scenario")
    except ValueError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: invalid TOML: nested too deep") from None


def parse_scenario(data: dict, source: str = "<dict>") -> Scenario:
    """Validate an already-decoded scenario mapping (same checks as :func:`load_scenario`)."""
    top = _Where(source)
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a table, got {describe(data)}")
    _check_keys(data, _TOP_KEYS, top)
    name = _string(_required(data, "name", top), "name", top)
    description = _string(data.get("description", ""), "description", top)
    planning_raw = data.get("planning", {})
    if not isinstance(planning_raw, dict):
        top.fail("planning", f"must be a table, got {describe(planning_raw)}")
    planning = _parse_planning(planning_raw, _Where(source, "[planning]"))
    tables = _required(data, "object", top)
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        top.fail("object", "must be an array of tables ([[object]])")
    units = _parse_units(data.get("units", {}), _Where(source, "[units]"), top)
    objects = tuple(_parse_object(t, i, source) for i, t in enumerate(tables))
    _check_objects(objects, top)
    check_profile(objects, planning, source)
    return Scenario(name, description, planning, objects, source, units)


def check_profile(objects: tuple[ObjectSpec, ...], settings: Settings, source: str) -> None:
    """Refuse ``j_max`` under ``profile = "paper"`` (ScenarioError, one line).

    The paper's profile holds the acceleration constant within each control cycle, so its
    jerk is unbounded at every cycle boundary where the acceleration changes: no plan of
    it could meet ``j_max``. ``source`` names where the profile came from (the file, or
    an override).
    """
    if settings.profile is not ProfileKind.PAPER:
        return
    for obj in objects:
        if obj.controllable and obj.j_max is not None:
            raise ScenarioError(
                f"{source}: object '{obj.name}': key 'j_max': profile = \"paper\" holds the "
                f"acceleration constant per control cycle (unbounded jerk at every change), "
                f"so it cannot honour j_max = {obj.j_max:g}: use profile = \"optimal\" or "
                f"remove j_max")


# ----------------------------------------------------------------------------- messages


class _Where:
    """Where a value sits (file and object), to prefix error messages."""

    def __init__(self, source: str, context: str | None = None):
        self.source = source
        self.context = context

    def fail(self, key: str, message: str):
        prefix = f"{self.source}: " + (f"{self.context}: " if self.context else "")
        raise ScenarioError(f"{prefix}key '{key}': {message}")


def _check_keys(table: dict, allowed: tuple[str, ...], where: _Where, prefix: str = "") -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            where.fail(prefix + key, f"unknown key{hint}")


def _required(table: dict, key: str, where: _Where, prefix: str = "") -> Any:
    if key not in table:
        where.fail(prefix + key, "required key missing")
    return table[key]


# ----------------------------------------------------------------------------- values


def _string(value: Any, key: str, where: _Where) -> str:
    if not isinstance(value, str):
        where.fail(key, f"must be a string, got {describe(value)}")
    return value


def _number(value: Any, key: str, where: _Where) -> float:
    # bool is an int subclass in Python; `radius = true` is a typo, not 1.0.
    if isinstance(value, bool) or not isinstance(value, int | float):
        where.fail(key, f"must be a number, got {describe(value)}")
    try:
        number = float(value)
    except OverflowError:
        where.fail(key, "must be finite, got an integer beyond floating-point range")
    if not math.isfinite(number):
        where.fail(key, f"must be finite, got {value}")
    if abs(number) > MAX_MAGNITUDE:
        where.fail(key, f"must be within +-{MAX_MAGNITUDE:g}, got {number:g}")
    return number


def _positive(value: Any, key: str, where: _Where) -> float:
    number = _number(value, key, where)
    if number <= 0:
        where.fail(key, f"must be > 0, got {number}")
    return number


def _point(value: Any, key: str, where: _Where) -> Point:
    if not isinstance(value, list) or len(value) != 2:
        where.fail(key, f"must be two numbers [x, y], got {describe(value)}")
    if any(isinstance(v, bool) or not isinstance(v, int | float) for v in value):
        where.fail(key, f"must be two numbers [x, y], got {value!r}")
    x, y = (_number(v, key, where) for v in value)
    return (x, y)


# ----------------------------------------------------------------------------- tables

_TOP_KEYS = ("name", "description", "units", "planning", "object")
_PLANNING_KEYS = Settings.KEYS
_OBJECT_KEYS = tuple(f.name for f in dataclasses.fields(ObjectSpec))
_CONTROL_KEYS = ("priority", "v_max", "v_min", "a_max", "j_max", "a_lat_max")
_SEGMENT_KEYS = ("line", "arc", "sweep", "arrive")


def _parse_planning(raw: dict, where: _Where) -> Settings:
    _check_keys(raw, _PLANNING_KEYS, where)
    return Settings.parse(raw, where.fail)


def _parse_units(raw: Any, where: _Where, top: _Where) -> Units:
    if not isinstance(raw, dict):
        top.fail("units", f"must be a table, got {describe(raw)}")
    _check_keys(raw, ("length", "time"), where)
    if "time" in raw and raw["time"] != "s":
        where.fail("time", f"must be 's' (tigrid's times are seconds), got {describe(raw['time'])}")
    length = raw.get("length", "m")
    if not isinstance(length, str) or length not in LENGTHS:
        where.fail("length", f"must be one of {', '.join(map(repr, LENGTHS))}, "
                   f"got {describe(length)}")
    return Units(length)


def _parse_object(raw: dict, index: int, source: str) -> ObjectSpec:
    where = _Where(source, f"object #{index + 1}")
    if "name" not in raw:
        _check_keys(raw, _OBJECT_KEYS, where)  # a misspelt 'name' gets its suggestion
    name = _string(_required(raw, "name", where), "name", where)
    if not name:
        where.fail("name", "must not be empty")
    where = _Where(source, f"object '{name}'")
    _check_keys(raw, _OBJECT_KEYS, where)
    controllable = raw.get("controllable", False)
    if not isinstance(controllable, bool):
        where.fail("controllable", f"must be true or false, got {describe(controllable)}")
    radius = _positive(_required(raw, "radius", where), "radius", where)
    speed = _positive(_required(raw, "speed", where), "speed", where)
    start_time = _number(raw.get("start_time", 0.0), "start_time", where)
    control = _parse_control(raw, speed, where) if controllable else _no_control(raw, where)
    start = _point(_required(raw, "start", where), "start", where)
    path = _parse_path(_required(raw, "path", where), start, start_time, controllable, where)
    travel = _length(start, path) / speed
    if not travel <= MAX_MAGNITUDE:
        where.fail("speed", f"the nominal travel time (path length / speed = {travel:g} s) "
                            f"must be at most {MAX_MAGNITUDE:g} s")
    return ObjectSpec(name, controllable, control[0], radius, speed, start_time, *control[1:4],
                      start, path, *control[4:])


def _length(start: Point, path: tuple[Segment, ...]) -> float:
    """The path's length (as geometry.Route measures it), for the load-time range checks."""
    total, point = 0.0, start
    for segment in path:
        end = segment.end_point(point)
        total += (segment.radius(point) * math.radians(abs(segment.sweep))
                  if isinstance(segment, Arc) else math.dist(point, end))
        point = end
    return total


def _parse_control(raw: dict, speed: float, where: _Where):
    """(priority, v_max, v_min, a_max, j_max, a_lat_max) of a controllable object."""
    priority = _required(raw, "priority", where)
    if isinstance(priority, bool) or not isinstance(priority, int):
        where.fail("priority", f"must be an integer, got {describe(priority)}")
    if priority < 1:
        where.fail("priority", f"must be >= 1, got {priority}")
    v_max = _positive(_required(raw, "v_max", where), "v_max", where)
    if v_max < speed:
        where.fail("v_max", f"must be >= speed ({speed}), got {v_max}")
    v_min = _number(raw.get("v_min", 0.0), "v_min", where)
    if v_min < 0:
        where.fail("v_min", f"must be >= 0 (no backward motion), got {v_min}")
    if v_min >= speed:
        where.fail("v_min", f"must be < speed ({speed}), got {v_min}")
    a_max = _positive(_required(raw, "a_max", where), "a_max", where)
    j_max = _positive(raw["j_max"], "j_max", where) if "j_max" in raw else None
    a_lat_max = _positive(raw["a_lat_max"], "a_lat_max", where) if "a_lat_max" in raw else None
    return priority, v_max, v_min, a_max, j_max, a_lat_max


def _no_control(raw: dict, where: _Where):
    for key in _CONTROL_KEYS:
        if key in raw:
            where.fail(key, "only for controllable objects (set controllable = true)")
    return None, None, None, None, None, None


def _parse_path(raw: Any, start: Point, start_time: float, controllable: bool,
                where: _Where) -> tuple[Segment, ...]:
    if not isinstance(raw, list) or not all(isinstance(s, dict) for s in raw):
        where.fail("path", "must be an array of segment tables like { line = [x, y] }")
    if not raw:
        where.fail("path", "must have at least one segment")
    segments = []
    point, last_arrive = start, start_time
    for i, table in enumerate(raw):
        key = f"path[{i}]"
        segment = _parse_segment(table, point, key, where)
        if segment.arrive is not None:
            if not controllable:
                where.fail(f"{key}.arrive", "only for controllable objects (an obstacle "
                           "keeps its nominal speed)")
            if segment.arrive <= last_arrive:
                what = "start_time" if last_arrive == start_time else "the previous arrive"
                where.fail(f"{key}.arrive", f"must be > {what} ({last_arrive}), "
                           f"got {segment.arrive}")
            last_arrive = segment.arrive
        segments.append(segment)
        point = segment.end_point(point)
    return tuple(segments)


def _parse_segment(table: dict, point: Point, key: str, where: _Where) -> Segment:
    kinds = [k for k in ("line", "arc") if k in table]
    if not kinds:
        unknown = [k for k in table if k not in _SEGMENT_KEYS]
        got = f"unknown segment kind '{unknown[0]}'" if unknown else "no segment kind"
        close = difflib.get_close_matches(unknown[0], ("line", "arc"), n=1) if unknown else []
        hint = f"; did you mean '{close[0]}'?" if close else ""
        where.fail(key, f"{got} (expected 'line' or 'arc'{hint})")
    if len(kinds) > 1:
        where.fail(key, "must have exactly one of 'line' or 'arc'")
    _check_keys(table, _SEGMENT_KEYS, where, prefix=f"{key}.")
    arrive = table.get("arrive")
    if arrive is not None:
        arrive = _number(arrive, f"{key}.arrive", where)
    if kinds[0] == "line":
        if "sweep" in table:
            where.fail(f"{key}.sweep", "only for arc segments")
        end = _point(table["line"], f"{key}.line", where)
        if math.dist(point, end) < SAME_POINT:
            where.fail(f"{key}.line", f"zero-length line: ends where it starts {list(point)}")
        return Line(end, arrive)
    centre = _point(table["arc"], f"{key}.arc", where)
    sweep = _number(_required(table, "sweep", where, prefix=f"{key}."), f"{key}.sweep", where)
    if sweep == 0 or abs(sweep) > 360:
        where.fail(f"{key}.sweep", f"must be non-zero and within [-360, 360] degrees, got {sweep}")
    if math.dist(point, centre) < SAME_POINT:
        where.fail(f"{key}.arc", f"zero-radius arc: centre {list(centre)} is the segment's start")
    return Arc(centre, sweep, arrive)


def _check_objects(objects: tuple[ObjectSpec, ...], where: _Where) -> None:
    names = [o.name for o in objects]
    for name in names:
        if names.count(name) > 1:
            raise ScenarioError(f"{where.source}: object '{name}': key 'name': duplicate name "
                                f"(object names must be unique)")
    controllable = [o for o in objects if o.controllable]
    if not controllable:
        where.fail("object", "no controllable object (set controllable = true on at least one)")
    seen: dict[int, str] = {}
    for obj in controllable:
        if obj.priority in seen:
            raise ScenarioError(f"{where.source}: object '{obj.name}': key 'priority': "
                                f"duplicate priority {obj.priority} (also '{seen[obj.priority]}')")
        seen[obj.priority] = obj.name
