"""Units: tigrid computes in one length unit, named by the scenario, and in seconds.

Nothing is converted: the unit is the one every length of the scenario is written in
(``units = { length = "m" }``, default metres), and tigrid states it on every table, axis
and plan file. Speeds are then length units per second, accelerations per second squared.
"""

from __future__ import annotations

from dataclasses import dataclass

LENGTHS = ("m", "km", "cm", "mm", "ft", "yd", "in", "mi")
TIME = "s"


@dataclass(frozen=True)
class Units:
    """The scenario's units (time is always seconds)."""

    length: str = "m"

    @property
    def time(self) -> str:
        return TIME

    @property
    def speed(self) -> str:
        return f"{self.length}/s"

    @property
    def acceleration(self) -> str:
        return f"{self.length}/s²"

    def columns(self) -> dict[str, str]:
        """The unit of each samples column (``heading`` in radians)."""
        return {"t": TIME, "s": self.length, "v": self.speed, "a": self.acceleration,
                "j": f"{self.length}/s³", "x": self.length, "y": self.length, "heading": "rad"}

    def to_dict(self) -> dict[str, str]:
        """The plan file's ``units``."""
        return {"length": self.length, "time": TIME}
