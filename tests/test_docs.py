"""docs/formats.md documents every key tigrid reads and writes; the README links the docs."""

import dataclasses
import re
from pathlib import Path

import numpy as np

from tigrid.model.plan import LegGrid, ObjectPlan, Plan, Samples, Status
from tigrid.model.scenario import ObjectSpec
from tigrid.model.settings import ObjectGrid, Settings, Solver

ROOT = Path(__file__).resolve().parents[1]
FORMATS = (ROOT / "docs" / "formats.md").read_text()


def documented(heading: str, text: str = FORMATS) -> set[str]:
    """The keys in the first column of the tables under ``heading`` (up to the next one)."""
    section = text.split(heading, 1)[1]
    section = re.split(r"\n#{2,3} ", section, maxsplit=1)[0]
    keys = set()
    for cell in re.findall(r"^\| ([^|]+) \|", section, flags=re.M):
        keys |= set(re.findall(r"`(\w+)`", cell))
    return keys


def test_every_scenario_key_is_documented():
    assert documented("### Top level") >= {"name", "description", "units", "planning",
                                           "object"}
    assert documented("### `[planning]`") == set(Settings.KEYS)
    object_keys = {f.name for f in dataclasses.fields(ObjectSpec)}
    assert documented("### `[[object]]`") == object_keys


def test_every_plan_key_is_documented():
    samples = Samples(*(np.array([0.0, 1.0]) for _ in range(6)), heading=np.zeros(2))
    leg = LegGrid(0.0, 10.0, 0.0, 0.5, 0.05, 4.0, 21, 81, Solver.RELAX, 0.0, profile_s=0.02)
    obj = ObjectPlan("r", True, 1, Status.PLANNED, None, 1.0, 1.0, 0.5, samples,
                     grid=ObjectGrid(0.5, 4.0), leg_grids=(leg,))
    written = Plan("s", "0", Settings(), [obj], {"total_s": 1.0},
                   {"arch": "cpu", "backend": "x64", "threads": 1}).to_dict()
    plan_section = FORMATS.split("## Plan (JSON)", 1)[1].split("## Exit codes", 1)[0]
    assert set(written) == documented("### Top level", plan_section)
    per_object = documented("### Per object")
    assert set(written["objects"][0]) == per_object
    for key in written["objects"][0]["legs"][0]:
        assert f"`{key}`" in plan_section, key
    assert set(written["objects"][0]["samples"]) <= documented("### `samples`")
    for key in written["settings"]:
        assert f"`{key}`" in plan_section, key


def test_the_readme_links_the_docs_not_the_shared_ones():
    readme = (ROOT / "README.md").read_text()
    for target in re.findall(r"\]\((docs/[^)]+)\)", readme):
        assert (ROOT / target).is_file(), target
    assert "docs/formats.md" in readme and "docs/method.md" in readme
    assert "shared docs" not in readme
