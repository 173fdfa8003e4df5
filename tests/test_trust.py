"""Absurd inputs and hostile outputs (issue 10): size guards, extremes, output paths that
are not regular files, SIGINT, and report folders inside reports/."""

import os
import signal
import subprocess
import sys
import time

import pytest

from tigrid.cli import main, report_slug

ROBOT = """name = "x"
[planning]
{planning}
[[object]]
name = "r"
controllable = true
priority = 1
radius = {radius}
speed = {speed}
v_max = {v_max}
a_max = 5.0
start = [0.0, 0.0]
path = [{{ line = {end}{arrive} }}]
[[object]]
name = "o"
radius = 1.0
speed = {obstacle_speed}
start = [{ox}, 50.0]
path = [{{ line = [{ox}, -50.0] }}]
"""


def scenario(tmp_path, **changes):
    values = dict(planning="", radius="2.0", speed="10.0", v_max="20.0", end="[100.0, 0.0]",
                  arrive="", obstacle_speed="10.0", ox="50.0")
    values.update(changes)
    path = tmp_path / "s.toml"
    path.write_text(ROBOT.format(**values))
    return path


def one_line_error(capsys, *words):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tigrid: error: "), err
    for word in words:
        assert word in err, err
    return err


@pytest.mark.parametrize("changes, words", [
    ({"planning": "ds = 1e-6"}, ["max_cells = 2e+07", "ds >="]),
    ({"planning": "horizon = 1e9"}, ["horizon <=", "max_cells >="]),
    ({"arrive": ", arrive = 1e9"}, ["horizon (default: twice the desired arrival", "<="]),
    ({"planning": "sample_dt = 1e-9\ncontrol_cycle = 1e-9"}, ["sample_dt >="]),
    ({"radius": "1e-300"}, ["ds (default", ">="]),
    ({"obstacle_speed": "1e-12"}, ["key 'speed'", "travel time"]),
    ({"speed": "1e308", "v_max": "1e308"}, ["key 'speed'", "within"]),
    ({"end": "[1e308, 0.0]"}, ["key 'path[0].line'", "within"]),
    ({"ox": "1" + "0" * 400}, ["key 'start'", "beyond floating-point range"]),
])
def test_absurd_sizes_are_refused_before_any_work(changes, words, tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", str(scenario(tmp_path, **changes)), "-o", str(out)]) == 2
    one_line_error(capsys, "s.toml", *words)
    assert not out.exists()


def test_max_cells_can_be_raised(tmp_path, capsys):
    path = scenario(tmp_path, planning="ds = 1.0\nmax_cells = 1.5e4")
    out = tmp_path / "plan.json"
    assert main(["plan", str(path), "-o", str(out)]) == 2
    err = one_line_error(capsys, "its STG", "max_cells = 1.5e+04", "max_cells >= ")
    assert not out.exists()
    assert main(["plan", str(path), "-o", str(out), "--max-cells", "1e5"]) == 0, err
    assert out.exists()


def test_a_far_slow_obstacle_does_not_stretch_the_default_horizon(tmp_path):
    from tigrid.model.geometry import nominal_motion
    from tigrid.model.scenario import load_scenario
    from tigrid.planning.stg import object_grid

    near = load_scenario(scenario(tmp_path))
    far = load_scenario(scenario(tmp_path, ox="1000.0", obstacle_speed="0.1"))
    grids = [object_grid(s.planning, s.object("r"), [nominal_motion(s.object("o"))])
             for s in (near, far)]
    assert grids[1].horizon == pytest.approx(20.0)  # 2 L / v0: the obstacle is ignored
    assert grids[0].horizon == pytest.approx(20.0)
    crossing_late = load_scenario(scenario(tmp_path, obstacle_speed="0.1"))
    grid = object_grid(crossing_late.planning, crossing_late.object("r"),
                       [nominal_motion(crossing_late.object("o"))])
    assert grid.horizon == pytest.approx(1000.0 + 10.0)  # waits for one that crosses


@pytest.mark.parametrize("text", ["a = " + "[" * 5000 + "]" * 5000, "x" * (2 << 20)])
def test_pathological_scenario_files(text, tmp_path, capsys):
    (tmp_path / "s.toml").write_text(text)
    assert main(["check", str(tmp_path / "s.toml")]) == 2
    one_line_error(capsys, "s.toml")


def test_endless_input_is_refused(capsys):
    assert main(["check", "/dev/zero"]) == 2
    one_line_error(capsys, "/dev/zero", "not a regular file (a character device)")


def test_a_large_scenario_file_is_refused(tmp_path, capsys):
    (tmp_path / "s.toml").write_text("# " + "x" * (2 << 20) + "\nname = 'x'\n")
    assert main(["check", str(tmp_path / "s.toml")]) == 2
    one_line_error(capsys, "s.toml", "larger than the limit")


@pytest.mark.parametrize("command", ["check", "verify"])
def test_a_fifo_as_input_is_refused_without_blocking(command, tmp_path, scenarios_dir):
    # Opening a FIFO blocks until a writer comes: the input must be refused before that.
    fifo = tmp_path / "in.fifo"
    os.mkfifo(fifo)
    args = [str(fifo)] if command == "check" else [
        str(scenarios_dir / "paper_example2.toml"), str(fifo)]
    done = subprocess.run([sys.executable, "-m", "tigrid", command, *args],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "in.fifo" in done.stderr and "not a regular file (a FIFO)" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("kind", ["fifo", "symlink", "dangling symlink", "directory", "empty"])
def test_outputs_that_are_not_regular_files_are_refused_before_planning(kind, tmp_path,
                                                                          scenarios_dir, capsys):
    target = tmp_path / "plan.json"
    real = tmp_path / "real.json"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "symlink":
        real.write_text("keep")
        target.symlink_to(real)
    elif kind == "dangling symlink":
        target.symlink_to(tmp_path / "nowhere.json")
    elif kind == "directory":
        target.mkdir()
    else:
        target = ""
    clock = time.perf_counter()
    code = main(["plan", str(scenarios_dir / "paper_example2.toml"), "-o", str(target)])
    assert code == 2
    one_line_error(capsys, "cannot write")
    assert time.perf_counter() - clock < 30  # refused at once, not after planning
    if kind == "symlink":
        assert target.is_symlink() and real.read_text() == "keep"
    if kind == "fifo":
        import stat
        assert stat.S_ISFIFO(os.lstat(target).st_mode)
    if kind == "dangling symlink":
        assert target.is_symlink() and not (tmp_path / "nowhere.json").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_report_output_folder_checks_come_first(tmp_path, scenarios_dir, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["report", str(scenarios_dir / "paper_example2.toml"), "-o",
                 str(blocker)]) == 2
    one_line_error(capsys, "not a directory")
    folder = tmp_path / "out"
    folder.mkdir()
    os.mkfifo(folder / "index.html")
    assert main(["report", str(scenarios_dir / "paper_example2.toml"), "-o",
                 str(folder)]) == 2
    one_line_error(capsys, "index.html", "FIFO")


@pytest.mark.parametrize("name, slug", [("paper-example-2", "paper-example-2"),
                                        ("../../x", "x"), ("/etc/passwd", "etc-passwd"),
                                        ("..", "scenario"), ("a b<!--c", "a-b---c"),
                                        ("", "scenario")])
def test_report_folder_is_a_slug_inside_reports(name, slug):
    assert report_slug(name) == slug
    assert os.path.dirname(os.path.normpath(os.path.join("reports", report_slug(name)))) \
        == "reports"


def test_sigint_exits_130_with_one_line_and_nothing_written(tmp_path):
    from tigrid.study.families import generate, to_toml

    # A dense 32-robot fleet plans for well over 3 s (a bundled scenario finished in about
    # 3 s, so the signal could land while the process was already exiting).
    scenario = tmp_path / "in" / "fleet.toml"
    scenario.parent.mkdir()
    scenario.write_text(to_toml(generate("fleet", 1, robots=32, obstacles=64,
                                         density="dense")))
    work = tmp_path / "work"
    work.mkdir()
    out = work / "plan.json"
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    run = subprocess.Popen([sys.executable, "-m", "tigrid", "plan", str(scenario), "-o",
                            str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=work, env=env)
    time.sleep(3.0)
    run.send_signal(signal.SIGINT)
    stdout, stderr = run.communicate(timeout=120)
    if run.returncode == 3 or run.returncode == 0:
        pytest.skip("the plan finished before the signal")
    assert run.returncode == 130, stderr
    lines = [line for line in stderr.splitlines() if not line.startswith("[Taichi]")]
    assert lines == ["tigrid: interrupted"]
    assert list(work.iterdir()) == []


def test_the_report_is_inert_to_hostile_names(tmp_path, capsys):
    import re

    hostile = "r</script><!--<script>alert(1)//"
    text = ROBOT.format(planning="ds = 1.0", radius="2.0", speed="10.0", v_max="20.0",
                        end="[100.0, 0.0]", arrive="", obstacle_speed="10.0", ox="50.0")
    text = text.replace('name = "r"', f'name = "{hostile}"').replace(
        'name = "x"', 'name = "../../<!--x"')
    (tmp_path / "s.toml").write_text(text)
    out = tmp_path / "out"
    assert main(["report", str(tmp_path / "s.toml"), "-o", str(out)]) in (0, 3)
    capsys.readouterr()
    page = (out / "index.html").read_text()
    # Every script element ends where it should: no name opens, closes or comments one.
    scripts = re.findall(r"<script[^>]*>(.*?)</script>", page, flags=re.S)
    assert page.count("<script") == page.count("</script>") == len(scripts)
    for body in scripts:
        assert "<!--" not in body and "<script" not in body.lower()
    assert "alert(1)" in page  # the name is shown, as text


def test_the_default_report_folder_stays_inside_reports(tmp_path, monkeypatch, capsys):
    text = ROBOT.format(planning="ds = 1.0", radius="2.0", speed="10.0", v_max="20.0",
                        end="[100.0, 0.0]", arrive="", obstacle_speed="10.0", ox="50.0")
    (tmp_path / "work").mkdir()
    (tmp_path / "work" / "s.toml").write_text(text.replace('name = "x"', 'name = "../../escaped"'))
    monkeypatch.chdir(tmp_path / "work")
    assert main(["report", "s.toml"]) in (0, 3)
    capsys.readouterr()
    assert (tmp_path / "work" / "reports" / "escaped" / "index.html").exists()
    assert not (tmp_path / "escaped").exists()


# ----------------------------------------------------------------------------- fuzzing

from conftest import SEED  # noqa: E402
from hypothesis import HealthCheck, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                    lambda inner: st.lists(inner, max_size=3)
                    | st.dictionaries(st.text(max_size=5), inner, max_size=3), max_leaves=8)


def _paths(node, prefix=()):
    """Every (path, value) in a JSON-like tree."""
    yield prefix, node
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    for key, value in items:
        yield from _paths(value, prefix + (key,))


def _replace(node, path, value):
    if not path:
        return value
    node[path[0]] = _replace(node[path[0]], path[1:], value)
    return node


@pytest.fixture(scope="module")
def good_plan(tmp_path_factory):
    import json

    from oracle import plan_of, profile_samples
    sc = {"name": "t", "planning": {}, "object": [
        {"name": "robot", "controllable": True, "priority": 1, "radius": 2.0, "speed": 10.0,
         "v_max": 20.0, "a_max": 5.0, "start": [0.0, 0.0], "path": [{"line": [30.0, 0.0]}]},
        {"name": "far", "radius": 1.0, "speed": 10.0, "start": [0.0, 50.0],
         "path": [{"line": [30.0, 50.0]}]}]}
    folder = tmp_path_factory.mktemp("fuzz")
    from test_verify import write_toml
    write_toml(folder / "s.toml", sc)
    plan = plan_of(sc, {"robot": profile_samples(sc["object"][0], [])})
    (folder / "p.json").write_text(json.dumps(plan))
    return folder, sc, plan


@seed(SEED)
@settings(max_examples=200, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_fuzzed_plan_files_never_crash(good_plan, data, capsys):
    import copy
    import json

    folder, _, plan = good_plan
    plan = copy.deepcopy(plan)
    paths = [p for p, _ in _paths(plan) if len(p) < 5 or p[-2] != "samples"][:400]
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        try:
            plan = _replace(plan, path, data.draw(JSON))
        except (KeyError, IndexError, TypeError):
            pass
    text = json.dumps(plan, allow_nan=True)
    (folder / "f.json").write_text(text)
    code = main(["verify", str(folder / "s.toml"), str(folder / "f.json")])
    out = capsys.readouterr()
    assert code in (0, 1, 2)
    if code == 2:
        assert out.err.count("\n") == 1 and out.err.startswith("tigrid: error: ")


@seed(SEED)
@settings(max_examples=200, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_fuzzed_scenario_files_never_crash(good_plan, data, capsys, tmp_path_factory):
    import copy

    from test_verify import write_toml
    folder, sc, _ = good_plan
    sc = copy.deepcopy(sc)
    scalars = st.none() | st.booleans() | st.integers(-10**30, 10**30) | st.floats() \
        | st.text(max_size=4)
    for _ in range(data.draw(st.integers(1, 3))):
        obj = data.draw(st.sampled_from(sc["object"]))
        key = data.draw(st.sampled_from(sorted(obj) + ["extra"]))
        value = data.draw(scalars | st.lists(scalars, max_size=3))
        if value is None:
            obj.pop(key, None)
        else:
            obj[key] = value
    try:
        write_toml(folder / "g.toml", sc)
    except (AttributeError, TypeError, ValueError):
        return  # not expressible in this writer's TOML
    code = main(["check", str(folder / "g.toml")])
    out = capsys.readouterr()
    assert code in (0, 2)
    if code == 2:
        assert out.err.count("\n") == 1 and out.err.startswith("tigrid: error: ")
