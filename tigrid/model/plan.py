"""The plan: what ``tigrid plan`` computes and writes (docs/formats.md, "Plan file").

A :class:`Plan` holds the :class:`Settings` it was made with and one :class:`ObjectPlan`
per scenario object; a controllable object records the grid it was planned on
(:class:`ObjectGrid`, and a :class:`LegGrid` per subtask solved): what the plan file
holds, nothing more. The planner's compute artifacts (each leg's space/time graph,
arrival-time field and traced speed path) are kept beside it, in
:class:`tigrid.planning.planner.Planned`.
"""

from __future__ import annotations

import difflib
import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, ClassVar

import numpy as np
import orjson

from tigrid.errors import PlanFileError
from tigrid.files import read_bytes, utf8, write_atomic
from tigrid.model.settings import ObjectGrid, Settings, Solver
from tigrid.units import LENGTHS, Units

# The plan file's settings that describe the runtime, not the planning (tigrid.runtime).
RUNTIME_KEYS = ("arch", "backend", "threads", "requested_arch")


class Status(StrEnum):
    """What the planner did with an object (the plan file's ``status``)."""

    PLANNED = "planned"            # speed changed
    UNCHANGED = "unchanged"        # the nominal constant speed was safe and is kept exactly
    INFEASIBLE = "infeasible"      # no verified profile; the nominal motion is kept
    UNCONTROLLED = "uncontrolled"  # an obstacle: its samples are its nominal motion


@dataclass(frozen=True, eq=False)
class Samples:
    """An object's motion, sampled every ``sample_dt`` from its start time.

    Every attribute is an array of the same length n. ``a`` holds from a sample to the
    next (its last value is the last interval's), so ``s`` and ``v`` follow from it.

    Attributes
    ----------
    t : ndarray
        Sample times, seconds, increasing; the last one is the arrival.
    s, v, a : ndarray
        Distance along the path, speed and acceleration (length units, seconds).
    x, y : ndarray
        Position.
    heading : ndarray or None
        Direction of travel, radians counter-clockwise from +x; None for a plan file
        that does not carry it (formats.md makes it optional).
    j : ndarray or None
        Jerk from this sample to the next (constant in between, so ``a`` is linear there
        and ``a`` holds at the sample itself); None for a plan file without it, where
        ``a`` is constant between samples.
    """

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray | None = None
    j: np.ndarray | None = None

    KEYS: ClassVar[tuple[str, ...]] = ("t", "s", "v", "a", "x", "y", "heading", "j")
    OPTIONAL: ClassVar[tuple[str, ...]] = ("heading", "j")

    def __len__(self) -> int:
        return int(self.t.size)

    def to_dict(self) -> dict[str, list[float]]:
        """The plan file's ``samples``: one list per key."""
        return {key: getattr(self, key).tolist() for key in self.KEYS
                if getattr(self, key) is not None}

    def json_lists(self, where: str) -> Iterator[tuple[str, bytes]]:
        """Each key's list as JSON text (orjson: for each number the shortest text that
        reads back as the same double, ten times as fast as ``json.dumps``).

        Raises
        ------
        ValueError
            A value is not finite (JSON has no NaN or infinity; ``where`` names the
            object in the message).
        """
        for key in self.KEYS:
            values = getattr(self, key)
            if values is None:
                continue
            values = np.ascontiguousarray(values, dtype=np.float64)
            if not np.all(np.isfinite(values)):
                raise ValueError(f"{where}: samples.{key} is not finite")
            yield key, orjson.dumps(values, option=orjson.OPT_SERIALIZE_NUMPY)


@dataclass(frozen=True)
class LegGrid:
    """The grid one subtask (leg) was solved on, as the plan file's ``legs`` records it.

    Attributes
    ----------
    s0, s1 : float
        The stretch of path, length units.
    t0 : float
        The leg's start time, seconds (a control-cycle boundary).
    ds, dt : float
        Cell size actually used (ds shrunk so that whole cells span [s0, s1];
        dt = ds / v0).
    horizon : float
        Seconds the grid covers from t0.
    n_s, n_t : int
        Grid nodes along s and t.
    solver : Solver
        The Eikonal solver.
    slowdown_cells : float
        Cells within which the front slowed down near forbidden ones (0: the paper's
        binary speed).
    profile_s : float or None
        Seconds the profile stage took for this leg (None: not recorded, an older file).
    """

    s0: float
    s1: float
    t0: float
    ds: float
    dt: float
    horizon: float
    n_s: int
    n_t: int
    solver: Solver
    slowdown_cells: float
    profile_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """One entry of the plan file's ``legs``."""
        return {**{key: getattr(self, key) for key in ("s0", "s1", "t0", "ds", "dt", "horizon",
                                                       "n_s", "n_t")},
                "solver": self.solver.value, "slowdown_cells": self.slowdown_cells,
                **({} if self.profile_s is None else {"profile_s": round(self.profile_s, 6)})}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LegGrid:
        """Inverse of :meth:`to_dict` (KeyError, TypeError or ValueError when malformed)."""
        return cls(**{key: float(data[key]) for key in ("s0", "s1", "t0", "ds", "dt",
                                                        "horizon", "slowdown_cells")},
                   n_s=int(data["n_s"]), n_t=int(data["n_t"]), solver=Solver(data["solver"]),
                   profile_s=float(data["profile_s"]) if "profile_s" in data else None)


@dataclass
class ObjectPlan:
    """The plan of one object, as the plan file holds it."""

    name: str
    controllable: bool
    priority: int | None
    status: Status
    reason: str | None
    desired_arrival: float
    arrival: float
    min_clearance: float
    samples: Samples
    # Controllable objects: the resolution it was planned at, and the grid of each leg
    # solved (none for an unchanged or infeasible object).
    grid: ObjectGrid | None = None
    leg_grids: tuple[LegGrid, ...] = ()

    @property
    def delay(self) -> float:
        """Arrival minus desired arrival, seconds (negative: early)."""
        return self.arrival - self.desired_arrival

    @property
    def max_abs_a(self) -> float:
        """Largest |acceleration| of the profile."""
        a = self.samples.a[:-1]
        return float(np.abs(a).max()) if a.size else 0.0

    @property
    def speed_deviation(self) -> float:
        """Integral of |v - v_nominal| dt (length units); v_nominal is the start speed."""
        t, v = self.samples.t, self.samples.v - self.samples.v[0]
        h = np.diff(t)
        lo, hi = v[:-1], v[1:]
        same = lo * hi >= 0
        # v is linear between samples: where it changes sign, two triangles.
        with np.errstate(invalid="ignore", divide="ignore"):
            crossing = (lo**2 + hi**2) / (2 * np.abs(hi - lo))
        area = np.where(same, 0.5 * np.abs(lo + hi), np.nan_to_num(crossing)) * h
        return float(area.sum())

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready form of formats.md, with the derived metrics."""
        return {**self._header(), "samples": self.samples.to_dict()}

    def json_bytes(self) -> bytes:
        """This object's entry of the plan file (UTF-8): its keys on one line, then one
        line per sample list."""
        header = json.dumps(self._header(), allow_nan=False).encode()
        lists = b",\n   ".join(b'"%s": %s' % (key.encode(), text)
                                for key, text in self.samples.json_lists(repr(self.name)))
        return header[:-1] + b',\n   "samples": {' + lists + b"}}"

    def _header(self) -> dict[str, Any]:
        """Every key of the plan file's entry but ``samples``."""
        return {
            "name": self.name,
            "controllable": self.controllable,
            "priority": self.priority,
            "status": self.status.value,
            "reason": self.reason,
            "desired_arrival": self.desired_arrival,
            "arrival": self.arrival,
            "min_clearance": _finite_or_none(self.min_clearance),
            "delay": self.delay,
            "max_abs_a": self.max_abs_a,
            "speed_deviation": self.speed_deviation,
            **({} if self.grid is None else {
                "grid": {"ds": self.grid.ds, "horizon": self.grid.horizon},
                "legs": [grid.to_dict() for grid in self.leg_grids]}),
        }


@dataclass
class Plan:
    """A whole scenario's plan: settings, one :class:`ObjectPlan` per object, timings.

    ``settings`` is None for a plan file that records none; ``runtime`` holds the
    Taichi settings it ran with (``arch``, ``backend``, ``threads``).
    ``units``: the scenario's length unit (times are seconds); a plan file without
    ``units`` is in metres.
    """

    scenario: str
    tigrid_version: str
    settings: Settings | None
    objects: list[ObjectPlan]
    timings: dict[str, float]
    runtime: dict[str, Any] = field(default_factory=dict)
    units: Units = Units()
    source: str = "the plan"

    def object(self, name: str) -> ObjectPlan:
        """The plan of the object called ``name``."""
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(name)

    @property
    def infeasible(self) -> list[ObjectPlan]:
        """The controllable objects that could not be planned."""
        return [obj for obj in self.objects if obj.status is Status.INFEASIBLE]

    def settings_dict(self) -> dict[str, Any]:
        """The plan file's ``settings``: the planning settings and the runtime's."""
        return {**(self.settings.to_dict() if self.settings else {}), **self.runtime}

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready form of formats.md."""
        return {
            "scenario": self.scenario,
            "tigrid_version": self.tigrid_version,
            "units": self.units.to_dict(),
            "settings": self.settings_dict(),
            "objects": [obj.to_dict() for obj in self.objects],
            "timings": self.timings,
        }

    def to_json(self) -> str:
        """The plan file's text (:meth:`json_chunks` joined)."""
        return b"".join(self.json_chunks()).decode()

    def json_chunks(self) -> Iterator[bytes]:
        """The plan file's text in pieces, one per object: the small keys indented, each
        sample list on one line of its own (a fleet's plan is millions of numbers: one
        per line, as an indenting encoder writes them, made the dense 128-robot fleet's
        plan 0.87 GB, written in 50 s; this way it is 0.55 GB, written in about 2 s)."""
        head = json.dumps({"scenario": self.scenario, "tigrid_version": self.tigrid_version,
                           "units": self.units.to_dict(), "settings": self.settings_dict()},
                          indent=1, allow_nan=False).encode()
        yield head[:-2] + b',\n "objects": ['
        for n, obj in enumerate(self.objects):
            yield (b"\n  " if n == 0 else b",\n  ") + obj.json_bytes()
        yield b'\n ],\n "timings": ' + json.dumps(self.timings, allow_nan=False).encode() \
            + b"\n}\n"

    def write(self, path: str | os.PathLike) -> None:
        """Write the plan file atomically (see :func:`tigrid.files.write_atomic`), one
        object at a time: the whole text is never held in memory."""
        write_atomic(path, self.json_chunks())

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>") -> Plan:
        """Build a plan from its JSON form; every defect is a :class:`PlanFileError`.

        Every key is checked for its type and unknown keys are refused; numbers must be
        finite JSON numbers (not strings, not booleans).
        """
        _require(isinstance(data, dict), source, "the top level", "must be an object")
        _known(data, _TOP_KEYS, source, "the top level")
        for key in ("scenario", "objects"):
            _require(key in data, source, "the top level", f"missing key '{key}'")
        objects = data["objects"]
        _require(isinstance(objects, list), source, "key 'objects'", "must be a list")
        for key in ("scenario", "tigrid_version"):
            _require(type(data.get(key, "")) is str, source, f"key '{key}'",
                     f"must be a string, got {_json_kind(data.get(key))}")
        raw = _table(data.get("settings"), source, "settings", _is_setting,
                     "a string, a finite number, true, false or null")
        timings = _table(data.get("timings"), source, "timings", _is_number, "a finite number")

        def fail(key: str, message: str):
            raise PlanFileError(f"{source}: key 'settings.{key}': {message}")

        return cls(
            scenario=data["scenario"],
            tigrid_version=data.get("tigrid_version", ""),
            settings=Settings.from_dict(raw, fail) if raw is not None else None,
            objects=[_object_from_dict(obj, source, n) for n, obj in enumerate(objects)],
            timings={key: float(value) for key, value in (timings or {}).items()},
            runtime={key: value for key, value in (raw or {}).items() if key in RUNTIME_KEYS},
            units=_units_from_dict(data.get("units", {}), source),
            source=source,
        )


def load_plan(path: str | os.PathLike) -> Plan:
    """Read a plan file written by ``tigrid plan`` (or by anything that follows formats.md).

    Files larger than :data:`MAX_PLAN_BYTES` and JSON nested too deep to parse are refused.
    The JSON is parsed by orjson (the dense 128-robot fleet's 0.55 GB plan: 5.5 s, against
    17 s with the standard library's parser; the same doubles). A file orjson refuses is
    parsed again by the standard library, which reads what it writes by default (``NaN``,
    ``Infinity``, integers of any length), so that such a value is refused by the key that
    holds it, and anything else with the standard library's message.
    """
    source = str(path)
    try:
        raw = read_bytes(path, MAX_PLAN_BYTES, "plan file")
    except ValueError as exc:
        raise PlanFileError(f"{source}: {exc}") from None
    try:
        data = orjson.loads(raw)  # UTF-8 bytes: no decoded copy of the whole file
    except orjson.JSONDecodeError:
        data = _loads_for_message(raw, source)
    del raw  # up to MAX_PLAN_BYTES, no longer needed
    return Plan.from_dict(data, source)


def _loads_for_message(raw: bytes, source: str) -> Any:
    """``raw`` parsed by the standard library; its failure as a one-line PlanFileError."""
    try:
        text = utf8(raw)
    except ValueError as exc:
        raise PlanFileError(f"{source}: {exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(
            f"{source}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except RecursionError:
        raise PlanFileError(f"{source}: invalid plan file: nested too deep") from None
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        raise PlanFileError(f"{source}: invalid JSON: {exc}") from None


# A plan file holds eight numbers per sample, about 10 bytes each as tigrid writes them:
# this is some 25 million samples (the dense 128-robot fleet of ``tigrid bench plan`` has
# 6.7 million at sample_dt 0.01 s, 0.55 GB). Reading one takes about seven times its size
# in memory (Python's floats while it is parsed).
MAX_PLAN_BYTES = 2 << 30
_TOP_KEYS = ("scenario", "tigrid_version", "units", "settings", "objects", "timings")
_OBJECT_KEYS = ("name", "controllable", "priority", "status", "reason", "desired_arrival",
                "arrival", "min_clearance", "delay", "max_abs_a", "speed_deviation", "grid",
                "legs", "samples")
_NUMBERS = ("desired_arrival", "arrival", "delay", "max_abs_a", "speed_deviation")


def _object_from_dict(data: Any, source: str, index: int) -> ObjectPlan:
    where = f"objects[{index}]"
    _require(isinstance(data, dict), source, where, "must be an object")
    for key in ("name", "status", "samples"):
        _require(key in data, source, where, f"missing key '{key}'")
    name = data["name"]
    _require(type(name) is str, source, where, f"key 'name': must be a string, got "
                                               f"{_json_kind(name)}")
    where = f"object '{name}'"
    _known(data, _OBJECT_KEYS, source, where)
    statuses = [status.value for status in Status]
    _require(data["status"] in statuses, source, where,
             f"key 'status': must be one of {', '.join(statuses)}, got {data['status']!r}")
    for key, valid, what in (
            ("controllable", lambda v: type(v) is bool, "true or false"),
            ("priority", lambda v: v is None or type(v) is int, "an integer or null"),
            ("reason", lambda v: v is None or type(v) is str, "a string or null"),
            ("min_clearance", lambda v: v is None or _is_number(v), "a finite number or null"),
            *((key, _is_number, "a finite number") for key in _NUMBERS)):
        _require(key not in data or valid(data[key]), source, where,
                 f"key '{key}': must be {what}, got {_json_kind(data.get(key))}")
    raw = data["samples"]
    _require(isinstance(raw, dict), source, where, "key 'samples': must be an object")
    _known(raw, Samples.KEYS, source, where, prefix="samples.")
    arrays = {}
    for key in Samples.KEYS:
        if key in Samples.OPTIONAL and key not in raw:
            # formats.md's plan files have no heading (it follows from the path) and no
            # jerk (constant acceleration between samples).
            continue
        _require(key in raw, source, where, f"key 'samples.{key}': missing")
        arrays[key] = _numbers(raw[key], source, where, f"samples.{key}")
    sizes = {values.size for values in arrays.values()}
    _require(len(sizes) == 1, source, where, "key 'samples': every list must have the same length")
    samples = Samples(**arrays)
    _require(bool(np.all(np.diff(samples.t) > 0)), source, where,
             "key 'samples.t': sample times must increase")
    grid, leg_grids = None, ()
    if data.get("grid") is not None:
        legs = data.get("legs") or []
        _require(isinstance(data["grid"], dict) and isinstance(legs, list)
                 and all(isinstance(leg, dict) for leg in legs)
                 and all(_is_number(v) for table in [data["grid"], *legs]
                         for key, v in table.items() if key != "solver"),
                 source, where, "key 'grid' or 'legs': malformed (numbers must be finite "
                                "JSON numbers)")
        try:
            grid = ObjectGrid(float(data["grid"]["ds"]), float(data["grid"]["horizon"]))
            leg_grids = tuple(LegGrid.from_dict(leg) for leg in legs)
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanFileError(f"{source}: {where}: key 'grid' or 'legs': malformed "
                                f"({type(exc).__name__}: {exc})") from None
    return ObjectPlan(
        name=name,
        controllable=data.get("controllable", False),
        priority=data.get("priority"),
        status=Status(data["status"]),
        reason=data.get("reason"),
        desired_arrival=float(data.get("desired_arrival", samples.t[-1])),
        arrival=float(data.get("arrival", samples.t[-1])),
        min_clearance=_float_or_nan(data.get("min_clearance")),
        samples=samples,
        grid=grid,
        leg_grids=leg_grids,
    )


def _known(table: dict, allowed: tuple[str, ...], source: str, where: str,
           prefix: str = "") -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f" (did you mean '{prefix}{close[0]}'?)" if close else ""
            raise PlanFileError(f"{source}: {where}: key '{prefix}{key}': unknown key{hint}")


def _is_number(value: Any) -> bool:
    return type(value) in (int, float) and math.isfinite(value)


def _is_setting(value: Any) -> bool:
    return value is None or type(value) in (str, bool) or _is_number(value)


def _json_kind(value: Any) -> str:
    names = {str: "a string", bool: "a boolean", int: "a number", float: "a number",
             dict: "an object", list: "a list", type(None): "null"}
    return names.get(type(value), type(value).__name__)


def _table(value: Any, source: str, key: str, valid, what: str) -> dict[str, Any] | None:
    if value is None:
        return None
    _require(isinstance(value, dict), source, f"key '{key}'",
             f"must be an object, got {_json_kind(value)}")
    for name, item in value.items():
        _require(valid(item), source, f"key '{key}.{name}'",
                 f"must be {what}, got {_json_kind(item)}")
    return value


def _numbers(values: Any, source: str, where: str, key: str) -> np.ndarray:
    """A non-empty JSON list of finite numbers as a float array."""
    _require(isinstance(values, list) and len(values) > 0
             and set(map(type, values)) <= {int, float}, source, where,
             f"key '{key}': must be a non-empty list of numbers")
    try:
        array = np.array(values, dtype=float)
    except OverflowError:  # an integer beyond float range
        array = np.array([np.inf])
    _require(bool(np.all(np.isfinite(array))), source, where,
             f"key '{key}': must be a non-empty list of finite numbers")
    return array


def _units_from_dict(data: Any, source: str) -> Units:
    _require(isinstance(data, dict), source, "key 'units'", "must be an object")
    length = data.get("length", "m")
    _require(length in LENGTHS, source, "key 'units.length'",
             f"must be one of {', '.join(LENGTHS)}, got {length!r}")
    _require(data.get("time", "s") == "s", source, "key 'units.time'",
             f"must be 's', got {data.get('time')!r}")
    return Units(length)


def _require(condition: bool, source: str, where: str, message: str) -> None:
    if not condition:
        raise PlanFileError(f"{source}: {where}: {message}")


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _float_or_nan(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) else math.nan
