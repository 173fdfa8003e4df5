"""Nominal conflicts and the `tigrid check` command."""

import json
import math
import re
import subprocess
import sys

import pytest

from tigrid.check.conflicts import nominal_conflicts, pair_conflicts
from tigrid.cli import main
from tigrid.model.geometry import NominalMotion, Route
from tigrid.model.scenario import AfterGoal, Line, load_scenario, parse_scenario

# method.md states meeting times to 0.01 s and places to 0.1 mm, from inputs rounded to
# four digits (14.14 for 10 sqrt 2, ...), which shift the meetings by <= 0.002 s.
T_TOL, XY_TOL = 0.01, 0.1


def by_pair(conflicts):
    return {(c.a, c.b): c for c in conflicts}


def test_paper_example1_conflicts(scenarios_dir):
    found = by_pair(nominal_conflicts(load_scenario(scenarios_dir / "paper_example1.toml")))
    assert set(found) == {("object1", "object2"), ("object1", "object3")}
    for pair, t, xy in [(("object1", "object2"), 4.71, (77.6, 77.6)),
                        (("object1", "object3"), 14.14, (162.4, 77.6))]:
        c = found[pair]
        assert c.t_closest == pytest.approx(t, abs=T_TOL)
        assert c.pos_a == pytest.approx(xy, abs=XY_TOL)
        assert c.pos_b == pytest.approx(xy, abs=XY_TOL)
        assert c.distance < 0.1 and c.r_sum == 16.0
        assert c.t_first < t < c.t_last


def test_paper_example2_conflicts(scenarios_dir):
    found = by_pair(nominal_conflicts(load_scenario(scenarios_dir / "paper_example2.toml")))
    assert set(found) == {("object1", "object3"), ("object1", "object4"),
                          ("object1", "object2")}
    # object1 is at (10 + 10 t, 110); object3 at ~(10 + 10 t, 210 - 20 t), so they overlap
    # while |100 - 20 t| < 15; object4 at ~(10 + 10 t, 10 + 10 t): while |100 - 10 t| < 20.
    for pair, t, xy, first, last in [
        (("object1", "object3"), 5.0, (60, 110), 4.25, 5.75),
        (("object1", "object4"), 10.0, (110, 110), 8.0, 12.0),
        (("object1", "object2"), 15.0, (160, 110), None, None),
    ]:
        c = found[pair]
        assert c.t_closest == pytest.approx(t, abs=T_TOL)
        assert c.pos_a == pytest.approx(xy, abs=XY_TOL)
        if first is not None:
            assert (c.t_first, c.t_last) == pytest.approx((first, last), abs=T_TOL)


def motion(a, b, radius, speed, t_start=0.0, after=AfterGoal.VANISH, name="m"):
    return NominalMotion(Route(a, [Line(b)]), radius, name, speed, t_start, after)


def test_grazing_contact_between_samples_is_found():
    # Head-on at lateral offset 9.999 < r_sum 10: overlap lasts only 0.014 s, far shorter
    # than the 0.125 s sampling step; the golden-section refinement of the minimum finds it.
    a = motion((0.0, 0.0), (100.0, 0.0), 5.0, 10.0, name="a")
    b = motion((100.0, 9.999), (0.0, 9.999), 5.0, 10.0, name="b")
    (c,) = pair_conflicts(a, b)
    width = math.sqrt(100 - 9.999**2) / 20  # half-width: closing speed 20
    assert c.t_closest == pytest.approx(5.0, abs=1e-6)
    assert c.distance == pytest.approx(9.999, abs=1e-6)
    assert (c.t_first, c.t_last) == pytest.approx((5 - width, 5 + width), abs=1e-6)
    assert pair_conflicts(a, motion((100.0, 10.001), (0.0, 10.001), 5.0, 10.0)) == []


def test_presence_windows():
    a = motion((0.0, 0.0), (100.0, 0.0), 1.0, 10.0)
    late = motion((50.0, 0.0), (50.0, 1.0), 1.0, 1.0, t_start=20.0)  # appears after a left
    assert pair_conflicts(a, late) == []
    parked = motion((0.0, 5.0), (0.0, 0.0), 1.0, 1.0, after=AfterGoal.STAY)
    also_parked = motion((10.0, 0.0), (1.0, 0.0), 1.0, 1.0, after=AfterGoal.STAY)
    (c,) = pair_conflicts(parked, also_parked)
    assert c.t_last == math.inf and c.t_first == pytest.approx(8.0)


def test_obstacle_pairs_are_skipped(scenarios_dir):
    # object3 and object4 of Example 2 meet at (76.7, 76.7) at t = 6.67, but neither is ours.
    found = nominal_conflicts(load_scenario(scenarios_dir / "paper_example2.toml"))
    assert all("object1" in (c.a, c.b) or "object2" in (c.a, c.b) for c in found)


def test_check_prints_tables(scenarios_dir, capsys):
    assert main(["check", str(scenarios_dir / "paper_example2.toml")]) == 0
    out = capsys.readouterr().out
    assert "3 nominal conflicts" in out
    assert "object1 × object3" in out and "(60.0, 110.0)" in out


def test_check_json(scenarios_dir, capsys):
    assert main(["check", "--json", str(scenarios_dir / "infeasible_start.toml")]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [o["name"] for o in data["objects"]] == ["robot", "parked"]
    assert data["objects"][1]["priority"] is None
    (c,) = data["conflicts"]
    assert (c["a"], c["b"], c["t_first"]) == ("robot", "parked", 5.0)


def test_check_stay_forever_is_json_null(tmp_path, capsys):
    text = """name = "x"
[planning]
after_goal = "stay"
[[object]]
name = "r"
controllable = true
priority = 1
radius = 1.0
speed = 1.0
v_max = 2.0
a_max = 1.0
start = [0.0, 0.0]
path = [{ line = [1.0, 0.0] }]
[[object]]
name = "o"
radius = 1.0
speed = 1.0
start = [3.0, 0.0]
path = [{ line = [2.0, 0.0] }]
"""
    (tmp_path / "x.toml").write_text(text)
    assert main(["check", "--json", str(tmp_path / "x.toml")]) == 0
    (c,) = json.loads(capsys.readouterr().out)["conflicts"]
    assert c["t_last"] is None
    assert main(["check", str(tmp_path / "x.toml")]) == 0
    assert "never ends" in capsys.readouterr().out


BAD_FILES = {
    "syntax.toml": ('name = "x"\n[[object]\n', r"invalid TOML: .*line 2"),
    "unknown.toml": ('name = "x"\nobjects = []\n', r"key 'objects': unknown key"),
    "bool.toml": ('name = "x"\n[[object]]\nname = "r"\nradius = true\n',
                  r"object 'r': key 'radius': must be a number, got boolean"),
}


@pytest.mark.parametrize("filename", sorted(BAD_FILES))
def test_check_bad_input_exits_2(tmp_path, capsys, filename):
    text, message = BAD_FILES[filename]
    (tmp_path / filename).write_text(text)
    assert main(["check", str(tmp_path / filename)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tigrid: error: ")
    assert filename in err
    assert re.search(message, err)


@pytest.mark.parametrize("args", [["check", "missing.toml"], ["check", "{bad}"]])
def test_cli_subprocess_one_line_no_traceback(tmp_path, scenarios_dir, args):
    if args[1] == "{bad}":
        args = ["check", str(tmp_path / "bad.toml")]
        (tmp_path / "bad.toml").write_text('name = "x"\n[[object]]\nname = 3\n')
    run = subprocess.run([sys.executable, "-m", "tigrid", *args], capture_output=True,
                         text=True, cwd=tmp_path)
    assert run.returncode == 2
    assert run.stderr.count("\n") == 1 and run.stderr.startswith("tigrid: error: ")
    assert "Traceback" not in run.stderr and run.stdout == ""


def test_cli_subprocess_valid(scenarios_dir):
    run = subprocess.run([sys.executable, "-m", "tigrid", "check",
                          str(scenarios_dir / "paper_example1.toml")], capture_output=True,
                         text=True)
    assert run.returncode == 0 and run.stderr == ""
    assert "2 nominal conflicts" in run.stdout


def test_parse_scenario_conflicts_in_memory():
    sc = parse_scenario({"name": "x", "object": [
        {"name": "r", "controllable": True, "priority": 1, "radius": 1.0, "speed": 1.0,
         "v_max": 2.0, "a_max": 1.0, "start": [0.0, 0.0], "path": [{"line": [10.0, 0.0]}]},
        {"name": "o", "radius": 1.0, "speed": 1.0, "start": [5.0, 5.0],
         "path": [{"line": [5.0, -5.0]}]}]})
    (c,) = nominal_conflicts(sc)
    assert c.t_closest == pytest.approx(5.0, abs=1e-6) and c.distance < 1e-6


@pytest.mark.parametrize("family, seed", [("fleet", 1), ("fleet", 3), ("random", 3),
                                          ("crossing", 4)])
def test_nominal_conflicts_are_those_of_every_pair(family, seed):
    # The broad phase takes an object's pairs all at once; it may skip only pairs without
    # a conflict: the list is that of every pair with a controllable object, in order.
    from tigrid.model.geometry import nominal_motion
    from tigrid.study import families

    parameters = {"robots": 6, "obstacles": 12, "density": "dense"} if family == "fleet" \
        else {}
    sc = parse_scenario(families.generate(family, seed, **parameters))
    ordered = sc.controllable() + sc.uncontrolled()
    motions = [nominal_motion(o, sc.planning.after_goal) for o in ordered]
    every = [c for i in range(len(ordered)) for j in range(i + 1, len(ordered))
             if ordered[i].controllable or ordered[j].controllable
             for c in pair_conflicts(motions[i], motions[j])]
    found = nominal_conflicts(sc)
    assert found == sorted(every, key=lambda c: c.t_first)
    assert found  # these seeds have conflicts (4, 5, 3 and 2)
