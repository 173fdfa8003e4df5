"""Scenario loading: the bundled files load, and every bad input is one clear ScenarioError."""

import copy
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tigrid.errors import ScenarioError
from tigrid.model.scenario import (
    AfterGoal,
    Arc,
    Line,
    Objective,
    Regions,
    Solver,
    load_scenario,
    parse_scenario,
)

BASE = {
    "name": "t",
    "planning": {"objective": "on_time"},
    "object": [
        {"name": "robot1", "controllable": True, "priority": 1, "radius": 5.0, "speed": 10.0,
         "v_max": 20.0, "a_max": 5.0, "start": [0.0, 0.0],
         "path": [{"line": [100.0, 0.0]}, {"arc": [100.0, 50.0], "sweep": 90.0}]},
        {"name": "obs", "radius": 5.0, "speed": 10.0, "start": [50.0, 50.0],
         "path": [{"line": [50.0, -50.0]}]},
    ],
}


def scenario_with(change):
    data = copy.deepcopy(BASE)
    change(data)
    return data


def robot(data):
    return data["object"][0]


def test_bundled_scenarios_load(scenarios_dir):
    files = sorted(scenarios_dir.glob("*.toml"))
    assert len(files) >= 7
    for f in files:
        scenario = load_scenario(f)
        assert scenario.source == str(f)
        assert scenario.controllable()


def test_parse_base_values():
    sc = parse_scenario(BASE, source="x.toml")
    assert sc.planning.objective is Objective.ON_TIME
    assert sc.planning.regions is Regions.EXACT
    assert sc.planning.after_goal is AfterGoal.VANISH
    assert sc.planning.solver is Solver.RELAX
    r = sc.object("robot1")
    assert r.v_min == 0.0 and r.start_time == 0.0 and r.priority == 1
    assert r.path == (Line((100.0, 0.0)), Arc((100.0, 50.0), 90.0))
    obs = sc.object("obs")
    assert (obs.priority, obs.v_max, obs.v_min, obs.a_max) == (None, None, None, None)
    assert sc.controllable() == (r,) and sc.uncontrolled() == (obs,)


def test_controllable_sorted_by_priority():
    def two_robots(d):
        second = copy.deepcopy(robot(d))
        second.update(name="robot0", priority=2)
        robot(d)["priority"] = 3
        d["object"].append(second)

    sc = parse_scenario(scenario_with(two_robots))
    assert [o.name for o in sc.controllable()] == ["robot0", "robot1"]


def test_settings_override_validates():
    sc = parse_scenario(BASE, source="x.toml")
    changed = sc.planning.override("x.toml (override)", solver="fmm", regions=Regions.PAPER,
                                   ds=None, horizon=30)
    assert changed.solver is Solver.FMM and changed.regions is Regions.PAPER
    assert changed.ds is None and changed.horizon == 30.0
    assert changed.control_cycle == sc.planning.control_cycle
    with pytest.raises(ScenarioError, match=r"x.toml \(override\): key 'solver': must be one"):
        sc.planning.override("x.toml (override)", solver="magic")
    with pytest.raises(ScenarioError, match=r"command line: key 'ds': must be > 0, got -1.0"):
        sc.planning.override("command line", ds=-1)
    with pytest.raises(TypeError, match="cannot override after_goal"):
        sc.planning.override(after_goal="stay")


def _set(path, value):
    """A change that sets data[path...] = value (path: keys / indices)."""
    def change(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return change


def _delete(path):
    def change(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]
    return change


R = ("object", 0)
BAD = [
    (_set(("objcet",), []), r"key 'objcet': unknown key \(did you mean 'object'\?\)"),
    (_set(R + ("vmax",), 1.0), r"object 'robot1': key 'vmax': unknown key \(did you mean 'v_max'"),
    (_set(("planning", "horizn"), 1.0), r"\[planning\]: key 'horizn': unknown key .*'horizon'"),
    (_delete(("name",)), r"x.toml: key 'name': required key missing"),
    (_delete(R + ("radius",)), r"object 'robot1': key 'radius': required key missing"),
    (_delete(R + ("priority",)), r"object 'robot1': key 'priority': required key missing"),
    (_delete(R + ("v_max",)), r"object 'robot1': key 'v_max': required key missing"),
    (_delete(R + ("name",)), r"object #1: key 'name': required key missing"),
    (_set(R + ("radius",), True), r"key 'radius': must be a number, got boolean True"),
    (_set(R + ("speed",), "10"), r"key 'speed': must be a number, got string '10'"),
    (_set(R + ("controllable",), 1), r"key 'controllable': must be true or false"),
    (_set(R + ("priority",), 1.0), r"key 'priority': must be an integer, got float 1.0"),
    (_set(R + ("priority",), True), r"key 'priority': must be an integer, got boolean"),
    (_set(R + ("name",), 3), r"object #1: key 'name': must be a string"),
    (_set(("planning", "ds"), float("nan")), r"\[planning\]: key 'ds': must be finite, got nan"),
    (_set(R + ("start_time",), float("inf")), r"key 'start_time': must be finite, got inf"),
    (_set(R + ("radius",), 0.0), r"object 'robot1': key 'radius': must be > 0, got 0.0"),
    (_set(R + ("speed",), -1), r"key 'speed': must be > 0, got -1.0"),
    (_set(R + ("a_max",), 0), r"key 'a_max': must be > 0, got 0.0"),
    (_set(R + ("v_max",), 5.0),
     r"^x.toml: object 'robot1': key 'v_max': must be >= speed \(10.0\), got 5.0$"),
    (_set(R + ("v_min",), 10.0), r"key 'v_min': must be < speed \(10.0\), got 10.0"),
    (_set(R + ("v_min",), -1.0), r"key 'v_min': must be >= 0 \(no backward motion\), got -1.0"),
    (_set(("planning", "objective"), "fastest"),
     r"\[planning\]: key 'objective': must be one of 'on_time', 'earliest', got string"),
    (_set(("planning", "regions"), 1), r"key 'regions': must be one of 'exact', 'paper'"),
    (_set(("planning", "after_goal"), "go"), r"key 'after_goal': must be one of 'vanish', 'stay'"),
    (_set(("planning", "solver"), "FMM"), r"key 'solver': must be one of 'relax', 'fmm'"),
    (_set(("planning",), 3), r"x.toml: key 'planning': must be a table"),
    (_set(R + ("path",), []), r"object 'robot1': key 'path': must have at least one segment"),
    (_set(R + ("path",), [[1, 2]]), r"key 'path': must be an array of segment tables"),
    (_set(R + ("path", 0), {"bezier": [1.0, 2.0]}),
     r"key 'path\[0\]': unknown segment kind 'bezier' \(expected 'line' or 'arc'"),
    (_set(R + ("path", 0), {"lin": [1.0, 2.0]}),
     r"unknown segment kind 'lin' .*did you mean 'line'"),
    (_set(R + ("path", 0), {"line": [1.0, 2.0], "arc": [0.0, 1.0]}),
     r"key 'path\[0\]': must have exactly one of 'line' or 'arc'"),
    (_set(R + ("path", 0), {"line": [0.0, 0.0]}), r"key 'path\[0\].line': zero-length line"),
    (_set(R + ("path", 0), {"line": [1.0, 2.0], "sweep": 3.0}),
     r"key 'path\[0\].sweep': only for arc segments"),
    (_set(R + ("path", 0), {"line": [1.0, 2.0], "arive": 3.0}),
     r"key 'path\[0\].arive': unknown key \(did you mean 'arrive'\?\)"),
    (_set(R + ("path", 1, "sweep"), 0.0), r"key 'path\[1\].sweep': must be non-zero"),
    (_set(R + ("path", 1, "sweep"), -360.5), r"key 'path\[1\].sweep': .*within \[-360, 360\]"),
    (_delete(R + ("path", 1, "sweep")), r"key 'path\[1\].sweep': required key missing"),
    (_set(R + ("path", 1, "arc"), [100.0, 0.0]), r"key 'path\[1\].arc': zero-radius arc"),
    (_set(R + ("path", 1, "arc"), [100.0, "a"]), r"key 'path\[1\].arc': must be two numbers"),
    (_set(R + ("start",), [1.0]), r"object 'robot1': key 'start': must be two numbers \[x, y\]"),
    (_set(R + ("start",), [1.0, True]), r"key 'start': must be two numbers \[x, y\], got"),
    (_set(R + ("start",), "origin"), r"key 'start': must be two numbers \[x, y\], got string"),
    (_set(("object", 1, "name"), "robot1"), r"object 'robot1': key 'name': duplicate name"),
    (_set(("object", 1), {**BASE["object"][0], "name": "robot2"}),
     r"object 'robot2': key 'priority': duplicate priority 1 \(also 'robot1'\)"),
    (_set(R + ("controllable",), False), r"key 'priority': only for controllable objects"),
    (_set(("object",), [BASE["object"][1]]), r"x.toml: key 'object': no controllable object"),
    (_set(("object",), {"name": "a"}), r"key 'object': must be an array of tables"),
    (_set(("object", 1, "v_max"), 3.0), r"object 'obs': key 'v_max': only for controllable"),
    (_set(("object", 1, "path", 0, "arrive"), 3.0),
     r"object 'obs': key 'path\[0\].arrive': only for controllable objects"),
    (_set(R + ("priority",), 0), r"key 'priority': must be >= 1, got 0"),
    (_set(R + ("path", 0, "arrive"), 0.0),
     r"key 'path\[0\].arrive': must be > start_time \(0.0\), got 0.0"),
    (_set(R + ("path",), [{"line": [100.0, 0.0], "arrive": 12.0},
                          {"line": [200.0, 0.0], "arrive": 11.0}]),
     r"key 'path\[1\].arrive': must be > the previous arrive \(12.0\), got 11.0"),
    (_set(("planning", "control_cycle"), 0.105),
     r"\[planning\]: key 'control_cycle': must be an integer multiple of sample_dt \(0.01\)"),
    (_set(("planning", "sample_dt"), 0.0), r"\[planning\]: key 'sample_dt': must be > 0"),
    (_set(("planning", "horizon"), -5), r"\[planning\]: key 'horizon': must be > 0, got -5.0"),
]


@pytest.mark.parametrize("change, message", BAD, ids=[m for _, m in BAD])
def test_bad_input_message(change, message):
    with pytest.raises(ScenarioError, match=message) as info:
        parse_scenario(scenario_with(change), source="x.toml")
    text = str(info.value)
    assert "\n" not in text and text.startswith("x.toml: ")


def test_control_cycle_float_multiple_accepted():
    # 0.3 / 0.1 is 2.9999999999999996 in floats: a tolerance, not exact division.
    data = scenario_with(_set(("planning",), {"control_cycle": 0.3, "sample_dt": 0.1}))
    assert parse_scenario(data).planning.control_cycle == 0.3


@pytest.mark.parametrize("text, message", [
    ('name = "x"\n[[object]\n', r"bad.toml: invalid TOML: .*line 2"),
    ('name = "x"\nname = "y"\n', r"bad.toml: invalid TOML: .*line 2"),
    ('name = "x"\n', r"bad.toml: key 'object': required key missing"),
])
def test_toml_file_errors(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(ScenarioError, match=r"nope.toml: cannot read scenario: No such file"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match=re.escape(f"{tmp_path}: cannot read scenario")):
        load_scenario(tmp_path)
    (tmp_path / "bin.toml").write_bytes(b"name = \"\xff\"")
    with pytest.raises(ScenarioError, match=r"bin.toml: not UTF-8"):
        load_scenario(tmp_path / "bin.toml")


values = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True),
                   st.text(max_size=3), st.lists(st.floats(-5, 5), max_size=3),
                   st.dictionaries(st.sampled_from(["line", "arc", "x"]), st.integers(0, 2)))


@settings(max_examples=200, deadline=None)
@given(key=st.sampled_from(["radius", "speed", "v_max", "v_min", "priority", "start", "path",
                            "controllable", "start_time", "a_max", "name"]),
       value=values)
def test_any_bad_value_is_a_scenario_error(key, value):
    """Whatever lands in an object's key, the loader answers a ScenarioError or a scenario."""
    data = scenario_with(_set(R + (key,), value))
    if value is None:  # TOML has no null: None stands for "key absent"
        del robot(data)[key]
    try:
        parse_scenario(data)
    except ScenarioError as exc:
        assert "\n" not in str(exc)
