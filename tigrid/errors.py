"""Exceptions: bad input (one line and exit 2 in the CLI), and a worker that stopped."""

from typing import Any


class ScenarioError(ValueError):
    """A scenario file (or dict) that cannot be used; the message names file, object and key."""


class PlanFileError(ValueError):
    """A plan file that cannot be read back."""


class PlanningError(ValueError):
    """A valid scenario that a planning choice cannot handle (e.g. ``regions = "paper"`` on
    a curved path). Raised by the numeric layers, which know no file; the caller that
    knows the file, the object and the key turns it into a :class:`ScenarioError`."""


class WorkerError(RuntimeError):
    """A worker process stopped before it answered (killed, out of memory): not the
    input's fault; the CLI says so in one line and exits 1."""


def describe(value: Any) -> str:
    """A TOML-flavoured description of a value and its type, for messages."""
    names = {bool: "boolean", str: "string", list: "array", dict: "table", int: "integer",
             float: "float"}
    kind = names.get(type(value), type(value).__name__)
    return f"{kind} {value!r}" if kind in ("boolean", "string", "integer", "float") else kind
