"""Scenario values set from the command line (``--param KEY=VALUE``).

A key names a ``[planning]`` key (``objective``, ``ds``, ...), an object key for every
controllable object (``a_max``, ``radius``, ...), or an object key of one object
(``robot1.a_max``; ``planning.ds`` is the explicit form of a planning key). The values go
into the decoded TOML and the result is parsed again by
:func:`tigrid.model.scenario.parse_scenario`, so an overridden value is validated exactly
like one written in the file, and the keys are those the scenario format knows, whatever
they are today.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tigrid.errors import ScenarioError
from tigrid.model.scenario import ObjectSpec, Scenario, parse_scenario, read_toml
from tigrid.model.settings import Settings

PLANNING_KEYS = Settings.KEYS
OBJECT_KEYS = tuple(f.name for f in dataclasses.fields(ObjectSpec))


@dataclass(frozen=True)
class Param:
    """One ``--param``: a key and the values it takes (several for a sweep)."""

    key: str
    values: tuple[Any, ...]

    @classmethod
    def parse(cls, text: str) -> Param:
        """Read ``KEY=V1,V2,...``; each value is a TOML value, or else a bare string.

        ``a_max=2,4`` gives the numbers 2 and 4, ``objective=earliest`` the string
        ``"earliest"``, ``after_goal="stay"`` too.
        """
        key, sep, rest = text.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(f"--param {text!r}: expected KEY=VALUE[,VALUE...]")
        parts = [part.strip() for part in rest.split(",")]
        if not all(parts):
            raise ScenarioError(f"--param {text!r}: empty value")
        return cls(key, tuple(_value(part) for part in parts))


def _value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def format_value(value: Any) -> str:
    """A value as ``--param`` reads it back (``true``, ``2.5``, ``earliest``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def label(overrides: Mapping[str, Any]) -> str:
    """``a_max=2 objective=earliest``: the overrides as command-line text ("" for none)."""
    return " ".join(f"{key}={format_value(value)}" for key, value in overrides.items())


def apply(raw: Mapping, overrides: Mapping[str, Any], source: str) -> dict:
    """A deep copy of the decoded scenario ``raw`` with ``overrides`` (key: one value) set.

    Raises
    ------
    ScenarioError
        For a key the format does not know or an object the scenario does not have;
        the values themselves are checked when the result is parsed.
    """
    out = copy.deepcopy(dict(raw))
    objects = out.get("object")
    objects = [t for t in objects if isinstance(t, dict)] if isinstance(objects, list) else []
    for key, value in overrides.items():
        name, dot, field = key.rpartition(".")
        if not dot:
            if key in PLANNING_KEYS:
                _planning(out, source)[key] = value
            elif key in OBJECT_KEYS:
                for table in objects:
                    if table.get("controllable") is True:
                        table[key] = value
            else:
                _unknown(source, key, key, PLANNING_KEYS + OBJECT_KEYS)
        elif name == "planning":
            if field not in PLANNING_KEYS:
                _unknown(source, key, field, PLANNING_KEYS)
            _planning(out, source)[field] = value
        else:
            if field not in OBJECT_KEYS:
                _unknown(source, key, field, OBJECT_KEYS)
            tables = [t for t in objects if t.get("name") == name]
            if not tables:
                names = [str(t.get("name")) for t in objects]
                close = difflib.get_close_matches(name, names, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise ScenarioError(f"{source}: --param {key}: no object named {name!r}{hint}")
            for table in tables:
                table[field] = value
    return out


def _planning(raw: dict, source: str) -> dict:
    table = raw.setdefault("planning", {})
    if not isinstance(table, dict):
        raise ScenarioError(f"{source}: key 'planning': must be a table")
    return table


def _unknown(source: str, key: str, field: str, allowed: tuple[str, ...]) -> None:
    close = difflib.get_close_matches(field, allowed, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    raise ScenarioError(f"{source}: --param {key}: unknown key '{field}'{hint}")


def load_variant(path: str | Path, overrides: Mapping[str, Any]) -> Scenario:
    """Read the scenario file ``path`` with ``overrides`` set, validated like the file.

    Error messages name the file and the overrides (``x.toml [a_max=-1]: object 'r1':
    key 'a_max': must be > 0, got -1.0``).
    """
    raw = read_toml(path)
    if not overrides:
        return parse_scenario(raw, source=str(path))
    source = f"{path} [{label(overrides)}]"
    return parse_scenario(apply(raw, overrides, source), source=source)
