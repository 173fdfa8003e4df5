"""The CLI as a new user reads it: units on every table, timings in pipeline order, the same
"written" lines in plan and report, one warning for a missing backend, and export."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from parts_spy import spy_parts
from untimed import untimed

from tigrid.cli import main
from tigrid.errors import ScenarioError
from tigrid.model.plan import load_plan
from tigrid.model.scenario import parse_scenario
from tigrid.planning.planner import STAGES


def _free(units=None):
    data = {"name": "free", "object": [
        {"name": "robot", "controllable": True, "priority": 1, "radius": 2.0, "speed": 5.0,
         "v_max": 10.0, "a_max": 2.0, "start": [0.0, 0.0], "path": [{"line": [50.0, 0.0]}]},
        {"name": "late", "radius": 2.0, "speed": 5.0, "start_time": 30.0,
         "start": [25.0, -20.0], "path": [{"line": [25.0, 20.0]}]}]}
    if units is not None:
        data["units"] = units
    return data


def _toml(tmp_path, units_line=""):
    text = (f'name = "free"\n{units_line}\n'
            '[[object]]\nname = "robot"\ncontrollable = true\npriority = 1\nradius = 2.0\n'
            'speed = 5.0\nv_max = 10.0\na_max = 2.0\nstart = [0.0, 0.0]\n'
            'path = [{ line = [50.0, 0.0] }]\n'
            '[[object]]\nname = "late"\nradius = 2.0\nspeed = 5.0\nstart_time = 30.0\n'
            'start = [25.0, -20.0]\npath = [{ line = [25.0, 20.0] }]\n')
    path = tmp_path / "free.toml"
    path.write_text(text)
    return path


# -- units -------------------------------------------------------------------------------


def test_units_default_to_metres_and_are_read():
    assert parse_scenario(_free()).units.length == "m"
    units = parse_scenario(_free({"length": "ft"})).units
    assert (units.length, units.speed, units.acceleration) == ("ft", "ft/s", "ft/s²")


@pytest.mark.parametrize("units, message", [
    ("m", r"<f>: key 'units': must be a table, got string 'm'"),
    ({"length": "meter"}, r"<f>: \[units\]: key 'length': must be one of 'm', .*got string"),
    ({"lenght": "m"}, r"<f>: \[units\]: key 'lenght': unknown key \(did you mean 'length'\?\)"),
    ({"time": "ms"}, r"<f>: \[units\]: key 'time': must be 's'"),
])
def test_bad_units_are_one_line_errors(units, message):
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(_free(units), "<f>")


def test_plan_file_and_tables_state_the_units(tmp_path, capsys):
    scenario = _toml(tmp_path, 'units = { length = "ft" }')
    out = tmp_path / "plan.json"
    assert main(["plan", str(scenario), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert json.loads(out.read_text())["units"] == {"length": "ft", "time": "s"}
    assert load_plan(out).units.length == "ft"
    header = next(line for line in printed.splitlines() if line.lstrip().startswith("object"))
    for column in ("desired arrival [s]", "arrival [s]", "delay [s]", "max |a| [ft/s²]",
                   "speed deviation [ft]", "min clearance [ft]"):
        assert column in header
    assert "int|v" not in printed and "_s " not in header
    assert not re.search(r"[+-]0\.00\b", printed)  # zero delays carry no sign

    assert main(["check", str(scenario)]) == 0
    printed = capsys.readouterr().out
    for column in ("radius [ft]", "speed [ft/s]", "start time [s]", "path length [ft]"):
        assert column in printed


def test_a_plan_in_other_units_is_refused(tmp_path, capsys):
    scenario = _toml(tmp_path)
    out = tmp_path / "plan.json"
    assert main(["plan", str(scenario), "-o", str(out)]) == 0
    data = json.loads(out.read_text())
    data["units"]["length"] = "ft"
    out.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["verify", str(scenario), str(out)]) == 2
    err = capsys.readouterr().err
    assert "key 'units'" in err and "ft" in err and err.count("\n") == 1


# -- plan and report output ----------------------------------------------------------------


def test_plan_and_report_print_timings_in_order_then_what_was_written(tmp_path, capsys,
                                                                      scenarios_dir):
    scenario = scenarios_dir / "paper_example1.toml"
    assert main(["plan", str(scenario), "-o", str(tmp_path / "p.json")]) == 0
    plan_lines = capsys.readouterr().out.strip().splitlines()
    assert main(["report", str(scenario), "-o", str(tmp_path / "r")]) == 0
    report_lines = capsys.readouterr().out.strip().splitlines()
    for lines in (plan_lines, report_lines):
        (timings,) = [line for line in lines if line.startswith("stage timings [ms]:")]
        labels = [part.rsplit(" ", 1)[0] for part in timings.split(": ", 1)[1].split(", ")]
        assert labels == ["warm-up (not in total)", "STG", "Eikonal solve", "trace",
                          "profile", "verify", "total"]
        table = [n for n, line in enumerate(lines) if "desired arrival [s]" in line]
        written = [n for n, line in enumerate(lines) if " written to " in line]
        assert table and written and min(written) > table[0]
        assert written == list(range(len(lines) - len(written), len(lines)))  # the last lines
    assert plan_lines[-1] == f"plan written to {tmp_path / 'p.json'}"
    assert report_lines[-2:] == [f"plan written to {tmp_path / 'r' / 'plan.json'}",
                                 f"report written to {tmp_path / 'r' / 'index.html'}"]
    assert list(json.loads((tmp_path / "p.json").read_text())["timings"]) == list(STAGES)


@pytest.mark.parametrize("option, value", [("--threads", "0"), ("--arch", "tpu")])
def test_runtime_errors_say_it_once(option, value, tmp_path, capsys, scenarios_dir):
    code = main(["plan", str(scenarios_dir / "paper_example1.toml"), option, value,
                 "-o", str(tmp_path / "p.json")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    words = err.replace(":", " ").split()
    assert not any(a == b for a, b in zip(words, words[1:], strict=False)), err


def test_the_cli_starts_without_pandas():
    """pandas (about half a second) is imported by the commands that print or write a
    table, not by every start of the CLI."""
    done = subprocess.run([sys.executable, "-c", "import sys, tigrid.cli; "
                           "print('pandas' in sys.modules)"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False"]


def test_missing_backend_is_one_warning_and_the_plan_says_what_ran(tmp_path, scenarios_dir):
    out = tmp_path / "p.json"
    done = subprocess.run([sys.executable, "-m", "tigrid", "plan",
                           str(scenarios_dir / "paper_example1.toml"), "--arch", "cuda",
                           "-o", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    settings = json.loads(out.read_text())["settings"]
    if settings["backend"] == "cuda":
        pytest.skip("this machine has CUDA")
    assert done.stderr.splitlines() == [
        f"tigrid: warning: arch 'cuda' is not available on this machine; ran on cpu "
        f"({settings['backend']})"]
    assert settings["arch"] == "cpu" and settings["requested_arch"] == "cuda"


# -- export --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory, scenarios_dir):
    out = tmp_path_factory.mktemp("export") / "plan.json"
    assert main(["plan", str(scenarios_dir / "paper_example2.toml"), "-o", str(out)]) == 0
    return out


def test_export_csv_has_one_row_per_sample_per_object(plan_file, capsys):
    capsys.readouterr()
    assert main(["export", str(plan_file)]) == 0
    printed = capsys.readouterr().out
    from io import StringIO

    table = pd.read_csv(StringIO(printed))
    plan = load_plan(plan_file)
    assert list(table.columns) == ["object", "t", "s", "v", "a", "x", "y", "heading", "j"]
    assert len(table) == sum(len(obj.samples) for obj in plan.objects)
    for obj in plan.objects:
        rows = table[table["object"] == obj.name]
        for key in ("t", "s", "v", "a", "x", "y", "heading", "j"):
            np.testing.assert_array_equal(rows[key].to_numpy(), getattr(obj.samples, key))


def test_export_json_to_a_file_states_units(plan_file, tmp_path, capsys):
    out = tmp_path / "samples.json"
    assert main(["export", str(plan_file), "--format", "json", "-o", str(out)]) == 0
    assert capsys.readouterr().out == ""  # the data went to the file only
    data = json.loads(out.read_text())
    plan = load_plan(plan_file)
    assert data["units"] == {"length": "m", "time": "s"}
    assert data["columns"]["v"] == "m/s" and data["columns"]["heading"] == "rad"
    first = plan.objects[0].samples
    rows = [r for r in data["rows"] if r["object"] == plan.objects[0].name]
    assert len(rows) == len(first) and rows[-1]["t"] == first.t[-1]
    assert [p.name for p in tmp_path.iterdir()] == ["samples.json"]  # no temporary left
    # Every number as it is in the plan, to the last bit; one row per line.
    for obj in plan.objects:
        mine = [r for r in data["rows"] if r["object"] == obj.name]
        for key in ("t", "s", "v", "a", "x", "y", "heading", "j"):
            np.testing.assert_array_equal([r[key] for r in mine], getattr(obj.samples, key))
    assert len(out.read_text().splitlines()) == len(data["rows"]) + 2


def test_export_of_a_bad_plan_file_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    out = tmp_path / "samples.csv"
    assert main(["export", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tigrid: error:") and err.count("\n") == 1
    assert not out.exists()


def test_plan_with_worker_processes_writes_the_same_plan(tmp_path, monkeypatch):
    parts = spy_parts(monkeypatch)
    fleet = tmp_path / "fleet.toml"
    assert main(["generate", "fleet", "--robots", "4", "--obstacles", "6", "--density",
                 "dense", "-o", str(fleet)]) == 0
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    assert main(["plan", str(fleet), "-o", str(one)]) == 0
    assert main(["plan", str(fleet), "--processes", "2", "-o", str(two)]) == 0
    assert untimed(json.loads(two.read_text())) == untimed(json.loads(one.read_text()))
    assert len(parts) == 1 and len(parts[0]) == 2
    # The report plans the same in worker processes, afresh and for a plan file's
    # reference (whose differences are then none).
    report = tmp_path / "report"
    assert main(["report", str(fleet), "--processes", "2", "-o", str(report)]) == 0
    assert untimed(json.loads((report / "plan.json").read_text())) == \
        untimed(json.loads(one.read_text()))
    again = tmp_path / "again"
    assert main(["report", str(fleet), "--plan", str(one), "--processes", "2",
                 "-o", str(again)]) == 0
    assert len(parts) == 3


def test_export_keeps_awkward_names_and_every_bit(plan_file):
    import csv
    import dataclasses
    import io

    from tigrid.model.export import export_chunks

    plan = load_plan(plan_file)
    names = ['a,b "c"', "50% %s", "r\u00f6\u2028bot"]
    plan = dataclasses.replace(plan, objects=[
        dataclasses.replace(obj, name=name)
        for obj, name in zip(plan.objects[:3], names, strict=True)])
    text = b"".join(export_chunks(plan, "csv")).decode()
    rows = list(csv.reader(io.StringIO(text, newline="")))
    assert rows[0] == ["object", "t", "s", "v", "a", "x", "y", "heading", "j"]
    for obj in plan.objects:
        mine = [row for row in rows[1:] if row[0] == obj.name]
        assert len(mine) == len(obj.samples)
        for k, key in enumerate(rows[0][1:], start=1):
            np.testing.assert_array_equal([float(row[k]) for row in mine],
                                          getattr(obj.samples, key))
    data = json.loads(b"".join(export_chunks(plan, "json")))
    assert [r["object"] for r in data["rows"]] == [
        obj.name for obj in plan.objects for _ in range(len(obj.samples))]
    with pytest.raises(ValueError, match="unknown export format"):
        export_chunks(plan, "xml")
