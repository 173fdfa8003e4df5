"""Planning settings: the scenario's ``[planning]`` table with overrides, resolved once.

A :class:`Settings` is what one planning run uses. The scenario loader builds one from the
file (``Scenario.planning``); :meth:`Settings.override` applies the command line's or the
Python API's choices, validated like the file. ``ds`` and ``horizon`` may be left to
tigrid: :meth:`Settings.grid` is the one place that works out their per-object defaults,
and the plan file records the values that were used (docs/formats.md).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any, ClassVar, NoReturn

from tigrid.errors import ScenarioError, describe
from tigrid.tolerances import COUNT

# Cells spanning a path at the default resolution.
DEFAULT_CELLS = 400
# The largest grid (cells) or sample array (samples x SAMPLE_CELLS) one run may build by
# default: some 20 bytes per cell in each of a few arrays, well within a laptop's memory.
MAX_CELLS = 2e7
# A plan file's sample holds about ten numbers: it counts as this many cells.
SAMPLE_CELLS = 10
# The plan file's word for a ds or horizon that tigrid chose per object.
DEFAULT = "default"


class Objective(Enum):
    ON_TIME = "on_time"
    EARLIEST = "earliest"


class Regions(Enum):
    EXACT = "exact"
    PAPER = "paper"


class AfterGoal(Enum):
    VANISH = "vanish"
    STAY = "stay"


class Solver(Enum):
    RELAX = "relax"
    FMM = "fmm"


class ProfileKind(Enum):
    OPTIMAL = "optimal"
    PAPER = "paper"


_ENUMS: dict[str, type[Enum]] = {"objective": Objective, "regions": Regions,
                                 "after_goal": AfterGoal, "solver": Solver,
                                 "profile": ProfileKind}
# The optimal profile's objective weights may be 0 (that term off); other numbers are > 0.
_WEIGHTS = ("weight_speed", "weight_accel", "weight_jerk")

Fail = Callable[[str, str], NoReturn]


@dataclass(frozen=True)
class ObjectGrid:
    """The STG resolution of one object: cell length ``ds`` and ``horizon`` (seconds)."""

    ds: float
    horizon: float


@dataclass(frozen=True)
class Settings:
    """The planning settings of one run; see docs/formats.md for each key.

    ``ds`` and ``horizon`` are None when tigrid chooses them per object
    (:meth:`grid`).
    """

    objective: Objective = Objective.ON_TIME
    regions: Regions = Regions.EXACT
    after_goal: AfterGoal = AfterGoal.VANISH
    ds: float | None = None
    horizon: float | None = None
    control_cycle: float = 0.1
    sample_dt: float = 0.01
    solver: Solver = Solver.RELAX
    profile: ProfileKind = ProfileKind.OPTIMAL
    weight_speed: float = 1.0
    weight_accel: float = 0.1
    weight_jerk: float = 0.01
    max_cells: float = MAX_CELLS

    KEYS: ClassVar[tuple[str, ...]] = (
        "objective", "regions", "after_goal", "ds", "horizon", "control_cycle", "sample_dt",
        "solver", "profile", "weight_speed", "weight_accel", "weight_jerk", "max_cells")
    # What a run may change; the rest describes the scenario's world (after_goal) and its
    # plan file (control_cycle, sample_dt), which the verifier reads from the scenario.
    OVERRIDABLE: ClassVar[tuple[str, ...]] = ("objective", "regions", "solver", "ds", "horizon",
                                              "profile", "max_cells")

    @classmethod
    def parse(cls, raw: Mapping[str, Any], fail: Fail) -> Settings:
        """Validate a ``[planning]`` mapping of known keys; ``fail(key, message)`` raises."""
        values: dict[str, Any] = {}
        for key, value in raw.items():
            values[key] = _value(value, key, fail)
        settings = cls(**values)
        ratio = settings.control_cycle / settings.sample_dt
        if abs(ratio - round(ratio)) > COUNT * max(1.0, ratio) or round(ratio) < 1:
            fail("control_cycle", f"must be an integer multiple of sample_dt "
                 f"({settings.sample_dt}), got {settings.control_cycle}")
        return settings

    def override(self, source: str = "override", **changes: Any) -> Settings:
        """A copy with some of :attr:`OVERRIDABLE` changed, validated like the file.

        Values may be enum members or their strings; None means "not given". A bad value
        raises ScenarioError ``"<source>: key 'ds': must be > 0, got -1.0"``.
        """
        unknown = sorted(set(changes) - set(self.OVERRIDABLE))
        if unknown:
            raise TypeError(f"cannot override {', '.join(unknown)}; only "
                            f"{', '.join(self.OVERRIDABLE)}")

        def fail(key: str, message: str) -> NoReturn:
            raise ScenarioError(f"{source}: key '{key}': {message}")

        raw = {key: (value.value if isinstance(value, Enum) else value)
               for key, value in changes.items() if value is not None}
        given = {key: _value(v, key, fail) for key, v in raw.items()}
        return dataclasses.replace(self, **given)

    def grid(self, *, length: float, speed: float, start_time: float, desired: float,
             min_radius: float, t_last: float) -> ObjectGrid:
        """The resolution of one object's STG: the given ``ds`` and ``horizon``, or the
        defaults.

        Parameters
        ----------
        length, speed, start_time, desired
            The object's path length, nominal speed, start time and desired arrival.
        min_radius
            The smallest radius among the object and what it must avoid.
        t_last
            The latest time any of those obstacles reaches its goal (``start_time`` when
            there is none).

        Notes
        -----
        ds defaults to ``length / 400``, but at most ``min_radius / 2``: about 400 cells
        span the path, and the smallest disk is at least two cells across. The horizon
        defaults to ``max(2 (desired - t0), t_last - t0 + L / v0, 2 L / v0)``: long enough to
        aim at the desired arrival with slack, and to wait until every obstacle has gone
        and still cover the path at nominal speed.
        """
        ds = self.ds or min(length / DEFAULT_CELLS, 0.5 * min_radius)
        nominal = length / speed
        horizon = self.horizon or max(2.0 * (desired - start_time),
                                      t_last - start_time + nominal, 2.0 * nominal)
        return ObjectGrid(ds, horizon)

    def to_dict(self) -> dict[str, Any]:
        """The plan file's ``settings`` (without the runtime's): ``"default"`` for a ds or
        horizon that tigrid chose per object (each object's ``grid`` has the value)."""
        out: dict[str, Any] = {}
        for key in self.KEYS:
            value = getattr(self, key)
            out[key] = value.value if isinstance(value, Enum) else (
                DEFAULT if value is None else value)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], fail: Fail) -> Settings:
        """Read a plan file's ``settings``: known keys only, ``"default"`` or null for a
        ds or horizon tigrid chose; other keys (the runtime's) are ignored."""
        raw = {key: data[key] for key in cls.KEYS
               if key in data and data[key] not in (None, DEFAULT)}
        return cls.parse(raw, fail)


def _value(value: Any, key: str, fail: Fail) -> Any:
    if key in _ENUMS:
        return _enum(value, key, fail)
    if key in _WEIGHTS:
        if isinstance(value, int | float) and not isinstance(value, bool) and value == 0:
            return 0.0
        if isinstance(value, int | float) and not isinstance(value, bool) and value < 0:
            fail(key, f"must be >= 0, got {float(value)}")
    return _positive(value, key, fail)


def _enum(value: Any, key: str, fail: Fail) -> Enum:
    kind = _ENUMS[key]
    choices = [member.value for member in kind]
    if not isinstance(value, str) or value not in choices:
        fail(key, f"must be one of {', '.join(map(repr, choices))}, got {describe(value)}")
    return kind(value)


def _positive(value: Any, key: str, fail: Fail) -> float:
    # bool is an int subclass in Python; `ds = true` is a typo, not 1.0.
    if isinstance(value, bool) or not isinstance(value, int | float):
        fail(key, f"must be a number, got {describe(value)}")
    if not math.isfinite(value):
        fail(key, f"must be finite, got {value}")
    if value <= 0:
        fail(key, f"must be > 0, got {float(value)}")
    return float(value)
