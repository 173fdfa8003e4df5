"""The plan: what ``tigrid plan`` computes and writes (see the README, "Plan file").

A :class:`Plan` holds one :class:`ObjectPlan` per scenario object: what the plan file
holds, nothing more. The planner's compute artifacts (each leg's space/time graph,
arrival-time field and traced speed path) are kept beside it, in
:class:`tigrid.planning.planner.Planned`.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from tigrid.errors import PlanFileError
from tigrid.files import write_atomic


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
    """

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray | None = None

    KEYS: ClassVar[tuple[str, ...]] = ("t", "s", "v", "a", "x", "y", "heading")

    def __len__(self) -> int:
        return int(self.t.size)

    def to_dict(self) -> dict[str, list[float]]:
        """The plan file's ``samples``: one list per key."""
        return {key: getattr(self, key).tolist() for key in self.KEYS
                if getattr(self, key) is not None}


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
            "samples": self.samples.to_dict(),
        }


@dataclass
class Plan:
    """A whole scenario's plan: settings, one :class:`ObjectPlan` per object, timings."""

    scenario: str
    tigrid_version: str
    settings: dict[str, Any]
    objects: list[ObjectPlan]
    timings: dict[str, float]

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

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready form of formats.md."""
        return {
            "scenario": self.scenario,
            "tigrid_version": self.tigrid_version,
            "settings": self.settings,
            "objects": [obj.to_dict() for obj in self.objects],
            "timings": self.timings,
        }

    def to_json(self) -> str:
        """The plan file's text."""
        return json.dumps(self.to_dict(), indent=1, allow_nan=False)

    def write(self, path: str | os.PathLike) -> None:
        """Write the plan file atomically (see :func:`tigrid.files.write_atomic`)."""
        write_atomic(path, self.to_json())

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>") -> Plan:
        """Build a plan from its JSON form; every defect is a :class:`PlanFileError`."""
        _require(isinstance(data, dict), source, "the top level", "must be an object")
        for key in ("scenario", "objects"):
            _require(key in data, source, "the top level", f"missing key '{key}'")
        objects = data["objects"]
        _require(isinstance(objects, list), source, "key 'objects'", "must be a list")
        return cls(
            scenario=str(data["scenario"]),
            tigrid_version=str(data.get("tigrid_version", "")),
            settings=dict(data.get("settings") or {}),
            objects=[_object_from_dict(obj, source, n) for n, obj in enumerate(objects)],
            timings={k: float(v) for k, v in (data.get("timings") or {}).items()},
        )


def load_plan(path: str | os.PathLike) -> Plan:
    """Read a plan file written by ``tigrid plan`` (or by anything that follows formats.md)."""
    source = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise PlanFileError(f"{source}: cannot read plan file: {exc.strerror}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(
            f"{source}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    return Plan.from_dict(data, source)


def _object_from_dict(data: Any, source: str, index: int) -> ObjectPlan:
    where = f"objects[{index}]"
    _require(isinstance(data, dict), source, where, "must be an object")
    for key in ("name", "status", "samples"):
        _require(key in data, source, where, f"missing key '{key}'")
    name = str(data["name"])
    where = f"object '{name}'"
    statuses = [status.value for status in Status]
    _require(data["status"] in statuses, source, where,
             f"key 'status': must be one of {', '.join(statuses)}, got {data['status']!r}")
    raw = data["samples"]
    _require(isinstance(raw, dict), source, where, "key 'samples': must be an object")
    arrays = {}
    for key in Samples.KEYS:
        if key == "heading" and key not in raw:
            continue  # formats.md's plan files have no heading: it follows from the path
        _require(key in raw, source, where, f"key 'samples.{key}': missing")
        try:
            values = np.asarray(raw[key], dtype=float)
        except (TypeError, ValueError):
            values = np.array([np.nan])
        _require(values.ndim == 1 and values.size > 0 and np.all(np.isfinite(values)),
                 source, where, f"key 'samples.{key}': must be a non-empty list of finite numbers")
        arrays[key] = values
    sizes = {values.size for values in arrays.values()}
    _require(len(sizes) == 1, source, where, "key 'samples': every list must have the same length")
    samples = Samples(**arrays)
    _require(bool(np.all(np.diff(samples.t) > 0)), source, where,
             "key 'samples.t': sample times must increase")
    return ObjectPlan(
        name=name,
        controllable=bool(data.get("controllable", False)),
        priority=data.get("priority"),
        status=Status(data["status"]),
        reason=data.get("reason"),
        desired_arrival=float(data.get("desired_arrival", samples.t[-1])),
        arrival=float(data.get("arrival", samples.t[-1])),
        min_clearance=_float_or_nan(data.get("min_clearance")),
        samples=samples,
    )


def _require(condition: bool, source: str, where: str, message: str) -> None:
    if not condition:
        raise PlanFileError(f"{source}: {where}: {message}")


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _float_or_nan(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) else math.nan
