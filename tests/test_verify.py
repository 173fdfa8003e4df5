"""The verifier on its own: one test per violation kind, the regressions of issue 10, and
verify against the independent dense-sampling judge of tests/oracle.py on pairs that barely
touch or barely clear."""

import copy
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import SEED
from hypothesis import assume, given, seed, settings
from hypothesis import strategies as st
from oracle import judge, plan_of, profile_samples

from tigrid.check.verify import verify_plan
from tigrid.cli import main
from tigrid.errors import PlanFileError
from tigrid.model.plan import Plan
from tigrid.model.scenario import parse_scenario


def robot(**changes):
    spec = {"name": "robot", "controllable": True, "priority": 1, "radius": 2.0,
            "speed": 10.0, "v_max": 20.0, "v_min": 2.0, "a_max": 5.0, "start": [0.0, 0.0],
            "path": [{"line": [100.0, 0.0]}]}
    return {**spec, **changes}


def crossing(offset=0.0, radius=2.0, start_time=0.0, name="crossing"):
    """An obstacle crossing x = 50 downwards, at the robot's nominal passing time (t = 5)
    when ``offset`` is 0; it passes (50 + offset, 0) at t = 5 + start_time."""
    return {"name": name, "radius": radius, "speed": 10.0, "start_time": start_time,
            "start": [50.0 + offset, 50.0], "path": [{"line": [50.0 + offset, -50.0]}]}


def scenario_dict(*objects, **planning):
    return {"name": "t", "planning": planning, "object": list(objects)}



def write_toml(path, scenario):
    lines = [f"name = {json.dumps(scenario['name'])}", "[planning]"]
    lines += [f"{k} = {json.dumps(v)}" for k, v in scenario.get("planning", {}).items()]
    for obj in scenario["object"]:
        lines.append("[[object]]")
        for key, value in obj.items():
            if key == "path":
                segs = ", ".join("{ " + ", ".join(f"{k} = {json.dumps(v)}"
                                                  for k, v in seg.items()) + " }"
                                 for seg in value)
                lines.append(f"path = [{segs}]")
            else:
                lines.append(f"{key} = {json.dumps(value)}")
    path.write_text("\n".join(lines) + "\n")


def cli_verify(tmp_path, scenario, plan, capsys):
    write_toml(tmp_path / "s.toml", scenario)
    (tmp_path / "p.json").write_text(json.dumps(plan))
    code = main(["verify", str(tmp_path / "s.toml"), str(tmp_path / "p.json")])
    out = capsys.readouterr()
    return code, out.out, out.err


def violations(scenario, plan):
    return verify_plan(parse_scenario(scenario), Plan.from_dict(copy.deepcopy(plan)))


def kinds(scenario, plan):
    return {v.kind for v in violations(scenario, plan)}


@pytest.fixture
def safe():
    """A robot that slows down (a = -5 for 8 cycles) and lets an obstacle pass ahead."""
    sc = scenario_dict(robot(), crossing(radius=2.0, start_time=0.0))
    samples = profile_samples(sc["object"][0], [-5.0] * 8 + [0.0] * 20 + [5.0] * 8)
    plan = plan_of(sc, {"robot": samples})
    assert violations(sc, plan) == []
    assert not judge(sc, plan).unsafe and not judge(sc, plan).unsure
    return sc, plan


def edit(plan, name="robot"):
    plan = copy.deepcopy(plan)
    (entry,) = [o for o in plan["objects"] if o["name"] == name]
    return plan, entry["samples"], entry


# --------------------------------------------------------------------- one test per kind


def _start(sc, plan):
    plan, s, _ = edit(plan)
    s["t"] = [t + 0.5 for t in s["t"]]
    return sc, plan


def _goal(sc, plan):
    plan, s, _ = edit(plan)
    for key in s:
        del s[key][-5:]
    return sc, plan


def _samples_jump(sc, plan):
    plan, s, _ = edit(plan)
    s["s"][100] += 1e-3
    return sc, plan


def _samples_spacing(sc, plan):
    plan, s, _ = edit(plan)
    for key in s:  # every other sample of the first constant-speed stretch
        s[key] = s[key][:100] + s[key][100:140:2] + s[key][140:]
    return sc, plan


def _v_max(sc, plan):
    sc = copy.deepcopy(sc)
    sc["object"][0]["a_max"] = 50.0
    samples = profile_samples(sc["object"][0], [-5.0] * 8 + [0.0] * 20 + [50.0] * 3)
    return sc, plan_of(sc, {"robot": samples})


def _v_min(sc, plan):
    samples = profile_samples(sc["object"][0], [-5.0] * 18 + [5.0] * 20)
    return sc, plan_of(sc, {"robot": samples})


def _a_max(sc, plan):
    samples = profile_samples(sc["object"][0], [-5.5] * 8 + [0.0] * 20 + [5.0] * 8)
    return sc, plan_of(sc, {"robot": samples})


def _path(sc, plan):
    plan, s, _ = edit(plan)
    s["y"][50] += 1e-6
    return sc, plan


def _status(sc, plan):
    plan, _, entry = edit(plan)
    entry["status"] = "unchanged"
    return sc, plan


def _collision(sc, plan):
    samples = profile_samples(sc["object"][0], [])
    return sc, plan_of(sc, {"robot": samples})


KINDS = {"start": _start, "goal": _goal, "samples": _samples_jump, "v_max": _v_max,
         "v_min": _v_min, "a_max": _a_max, "path": _path, "status": _status,
         "collision": _collision}


@pytest.mark.parametrize("kind", sorted(KINDS) + ["spacing"])
def test_each_violation_kind(kind, safe, tmp_path, capsys):
    sc, plan = (_samples_spacing if kind == "spacing" else KINDS[kind])(*safe)
    found = violations(sc, plan)
    want = "samples" if kind == "spacing" else kind
    assert want in {v.kind for v in found}, found
    if kind == "spacing":
        assert any("more than sample_dt" in v.detail for v in found)
    assert judge(sc, plan).unsafe  # the independent judge agrees the plan is bad
    code, out, err = cli_verify(tmp_path, sc, plan, capsys)
    assert code == 1 and err == ""
    assert f": {want} at t=" in out


def test_the_safe_plan_verifies_from_the_command_line(safe, tmp_path, capsys):
    code, out, _ = cli_verify(tmp_path, *safe, capsys)
    assert code == 0 and "safe: 1 controllable object(s) verified" in out


# --------------------------------------------------------------------- issue 10 regressions


def test_a_small_jump_is_caught():
    # The old tolerance was 1e-6 L per sample: 0.01 here, enough for jumps to add up to a
    # skip past an obstacle on a long path.
    sc = scenario_dict(robot(path=[{"line": [1e4, 0.0]}]), crossing())
    plan = plan_of(sc, {"robot": profile_samples(sc["object"][0], [])})
    assert kinds(sc, plan) == {"collision"}
    plan, s, _ = edit(plan)
    for i in range(460, len(s["s"])):
        s["s"][i] += 0.009
        s["x"][i] += 0.009
    assert {"samples", "goal"} <= kinds(sc, plan)
    assert judge(sc, plan).unsafe


def test_a_jump_of_a_few_ulps_is_still_a_jump(safe):
    sc, plan = safe
    plan, s, _ = edit(plan)
    s["s"][100] *= 1 + 1e-12  # the path is along x: x moves with s
    s["x"][100] = s["s"][100]
    assert kinds(sc, plan) == {"samples"}


def test_drift_at_a_microsecond_per_sample_is_caught(safe):
    # The attack: thousands of samples 1 us apart, each s a little ahead of what
    # v = v_max and a = 0 imply, cover the path far faster than v_max.
    sc = scenario_dict(robot(path=[{"line": [1e4, 0.0]}]), crossing(offset=5000.0))
    n = 5000
    t = 1e-6 * np.arange(n + 1)
    s = np.linspace(0.0, 1e4, n + 1)
    v = np.full(n + 1, 10.0)
    samples = {"t": t.tolist(), "s": s.tolist(), "v": v.tolist(), "a": [0.0] * (n + 1),
               "x": s.tolist(), "y": [0.0] * (n + 1)}
    found = violations(sc, plan_of(sc, {"robot": samples}))
    assert "samples" in {v.kind for v in found}
    assert judge(sc, plan_of(sc, {"robot": samples})).unsafe


def test_infeasible_plan_is_checked_and_unsafe(scenarios_dir, tmp_path, capsys):
    plan_file = tmp_path / "plan.json"
    assert main(["plan", str(scenarios_dir / "infeasible_start.toml"), "-o",
                 str(plan_file)]) == 3
    capsys.readouterr()
    assert main(["verify", str(scenarios_dir / "infeasible_start.toml"),
                 str(plan_file)]) == 1
    out = capsys.readouterr().out
    assert "robot: collision at t=5.000" in out
    assert "infeasible; its nominal motion collides with 'parked' at t=5.000 s" in out


def test_infeasible_status_must_be_the_nominal_motion(safe):
    sc, plan = safe
    plan, _, entry = edit(plan)
    entry["status"] = "infeasible"
    assert "status" in kinds(sc, plan)


def test_a_teleporting_infeasible_object_is_caught(safe):
    sc, plan = safe
    plan, s, entry = edit(plan)
    entry["status"] = "infeasible"
    s["s"] = [0.0] * 10 + [100.0] * (len(s["s"]) - 10)
    assert {"samples", "status"} <= kinds(sc, plan)


def test_lower_priorities_are_checked_against_an_infeasible_motion():
    sc = scenario_dict(robot(), robot(name="second", priority=2, start=[50.0, 50.0],
                                      path=[{"line": [50.0, -50.0]}]))
    plan = plan_of(sc, {"robot": profile_samples(sc["object"][0], []),
                        "second": profile_samples(sc["object"][1], [])},
                   {"robot": "infeasible"})
    found = violations(sc, plan)
    assert [(v.object, v.kind) for v in found] == [("second", "collision")]


@pytest.mark.parametrize("change", ["duplicate", "unknown", "missing", "priority",
                                    "controllable"])
def test_objects_must_match_the_scenario(change, safe, tmp_path, capsys):
    sc, plan = safe
    plan = copy.deepcopy(plan)
    if change == "duplicate":
        plan["objects"].append(copy.deepcopy(plan["objects"][0]))
    elif change == "unknown":
        plan["objects"].append({**copy.deepcopy(plan["objects"][1]), "name": "ghost"})
    elif change == "missing":
        del plan["objects"][0]
    elif change == "priority":
        plan["objects"][0]["priority"] = 2
    else:
        plan["objects"][0]["controllable"] = False
    with pytest.raises(PlanFileError):
        violations(sc, plan)
    code, out, err = cli_verify(tmp_path, sc, plan, capsys)
    assert code == 2 and out == "" and err.count("\n") == 1
    assert err.startswith("tigrid: error: ") and "p.json" in err


def test_tampered_obstacle_samples_are_a_violation(safe):
    sc, plan = safe
    plan, s, _ = edit(plan, "crossing")
    s["s"][10] += 1.0
    found = violations(sc, plan)
    assert [(v.object, v.kind) for v in found] == [("crossing", "samples")]
    plan, _, entry = edit(safe[1], "crossing")
    entry["status"] = "planned"
    assert [(v.object, v.kind) for v in violations(sc, plan)] == [("crossing", "status")]


def test_obstacles_move_as_the_scenario_says(safe):
    # An obstacle's entry may be left out: the scenario's motion is what counts.
    sc, plan = safe
    plan = copy.deepcopy(plan)
    plan["objects"] = plan["objects"][:1]
    assert violations(sc, plan) == []
    sc = copy.deepcopy(sc)
    samples = plan["objects"][0]["samples"]
    # Now it crosses x = 50 when the slowed robot is there.
    sc["object"][1]["start_time"] = float(np.interp(50.0, samples["s"], samples["t"])) - 5.0
    assert "collision" in kinds(sc, plan)


BAD_TYPES = {
    "t as strings": lambda p: p["objects"][0]["samples"].update(
        t=[str(x) for x in p["objects"][0]["samples"]["t"]]),
    "t as booleans": lambda p: p["objects"][0]["samples"].update(t=[True, False]),
    "settings a list": lambda p: p.update(settings=[1, 2]),
    "settings nested": lambda p: p.update(settings={"ds": {"deep": 1}}),
    "timings a string": lambda p: p.update(timings="fast"),
    "timings of strings": lambda p: p.update(timings={"total_s": "1"}),
    "name a number": lambda p: p["objects"][0].update(name=3),
    "priority a string": lambda p: p["objects"][0].update(priority="1"),
    "controllable a string": lambda p: p["objects"][0].update(controllable="yes"),
    "arrival null": lambda p: p["objects"][0].update(arrival=None),
    "unknown key": lambda p: p["objects"][0].update(sample={}),
    "unknown sample key": lambda p: p["objects"][0]["samples"].update(w=[1.0]),
    "scenario a list": lambda p: p.update(scenario=["t"]),
}


@pytest.mark.parametrize("what", sorted(BAD_TYPES))
def test_wrong_types_anywhere_are_bad_input(what, safe, tmp_path, capsys):
    sc, plan = safe
    plan = copy.deepcopy(plan)
    BAD_TYPES[what](plan)
    code, out, err = cli_verify(tmp_path, sc, plan, capsys)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert err.startswith("tigrid: error: ") and "Traceback" not in err


@pytest.mark.parametrize("text", ["[" * 100_000 + "]" * 100_000,
                                  '{"scenario": "t", "objects": [], "x": 1e999}',
                                  '{"scenario": "t", "objects": [], "settings": {"a": '
                                  + "1" * 5000 + "}}",
                                  '{"scenario": "t", "objects": [], "timings": {"a": NaN}}'])
def test_pathological_json_is_one_line(text, safe, tmp_path, capsys):
    write_toml(tmp_path / "s.toml", safe[0])
    (tmp_path / "p.json").write_text(text)
    assert main(["verify", str(tmp_path / "s.toml"), str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tigrid: error: ")


@pytest.mark.parametrize("value", [math.nan, math.inf, 10**400])
def test_a_number_json_cannot_hold_is_refused_by_its_key(value, safe, tmp_path, capsys):
    # Python's json.dumps writes NaN, Infinity and long integers by default; the plan
    # reader's fast parser refuses them, and the message still names the key.
    sc, plan = safe
    plan = copy.deepcopy(plan)
    plan["objects"][0]["samples"]["v"][1] = value
    write_toml(tmp_path / "s.toml", sc)
    (tmp_path / "p.json").write_text(json.dumps(plan))
    assert main(["verify", str(tmp_path / "s.toml"), str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "key 'samples.v': must be a non-empty list of finite numbers" in err


def test_json_nested_too_deep_says_so(safe, tmp_path, capsys):
    write_toml(tmp_path / "s.toml", safe[0])
    (tmp_path / "p.json").write_text("[" * 100_000 + "]" * 100_000)
    assert main(["verify", str(tmp_path / "s.toml"), str(tmp_path / "p.json")]) == 2
    assert capsys.readouterr().err.endswith("p.json: invalid plan file: nested too deep\n")


def test_a_plan_file_that_is_not_utf8_says_so(safe, tmp_path, capsys):
    write_toml(tmp_path / "s.toml", safe[0])
    (tmp_path / "p.json").write_bytes(b'{"scenario": "\xff"}')
    assert main(["verify", str(tmp_path / "s.toml"), str(tmp_path / "p.json")]) == 2
    assert capsys.readouterr().err.endswith(
        "p.json: not UTF-8 text (invalid start byte at byte 14)\n")


def test_reading_a_plan_never_reserves_the_size_limit(safe, tmp_path):
    # read(n) reserves n bytes: under an address-space limit below the 2 GiB a plan file
    # may have, a small plan must still load.
    plan_file = tmp_path / "p.json"
    plan_file.write_text(json.dumps(safe[1]))
    script = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (3 << 29, 3 << 29));"
              "from tigrid.model.plan import load_plan, MAX_PLAN_BYTES;"
              "assert MAX_PLAN_BYTES >= 2 << 30;"
              "print(len(load_plan(sys.argv[1]).objects))")
    done = subprocess.run([sys.executable, "-c", script, str(plan_file)], capture_output=True,
                          text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(len(safe[1]["objects"]))


# --------------------------------------------------------------------- verify vs the judge


@st.composite
def grazing_pairs(draw):
    """A robot with a random acceleration profile on a line or an arc, and an obstacle
    crossing its path; radii set afterwards so that the two barely touch or clear."""
    arc = draw(st.booleans())
    path = ([{"arc": [50.0, 60.0], "sweep": -draw(st.floats(60.0, 120.0))}] if arc
            else [{"line": [100.0, draw(st.floats(-30.0, 30.0))]}])
    spec = robot(path=path, v_min=0.0, a_max=10.0, v_max=30.0, start=[0.0, 0.0])
    accelerations = draw(st.lists(st.floats(-10.0, 10.0), min_size=5, max_size=40))
    try:
        samples = profile_samples(spec, accelerations)
    except ValueError:
        samples = profile_samples(spec, [])
    hit = int(draw(st.floats(0.2, 0.8)) * (len(samples["t"]) - 1))
    angle = draw(st.floats(0.0, 2 * math.pi))
    speed = draw(st.floats(3.0, 30.0))
    x, y, t_hit = samples["x"][hit], samples["y"][hit], samples["t"][hit]
    offset = draw(st.floats(-3.0, 3.0))
    direction = np.array([math.cos(angle), math.sin(angle)])
    normal = np.array([-direction[1], direction[0]])
    meet = np.array([x, y]) + offset * normal
    start = meet - 60.0 * direction
    obstacle = {"name": "crossing", "radius": 1.0, "speed": speed,
                "start_time": t_hit - 60.0 / speed, "start": start.tolist(),
                "path": [{"line": (meet + 60.0 * direction).tolist()}]}
    side = draw(st.sampled_from([-1.0, 1.0]))
    return spec, samples, obstacle, side


@seed(SEED)
@settings(max_examples=60, deadline=None)
@given(grazing_pairs())
def test_verify_agrees_with_the_judge_on_barely_touching_pairs(case):
    spec, samples, obstacle, side = case
    margin = 1e-3
    sc = scenario_dict(spec, obstacle)
    plan = plan_of(sc, {"robot": samples})
    # The judge's closest approach, then radii so that the disks overlap or clear by margin.
    # (Samples the judge finds broken, e.g. times that go backwards, have no clearance.)
    first = judge(sc, plan, resolution=1e-4)
    assume(not first.broken and ("robot", "crossing") in first.clearance)
    gap = first.clearance[("robot", "crossing")] + spec["radius"] + obstacle["radius"]
    assume(math.isfinite(gap) and gap > 0.2)
    # side +1: R_i + R_j = the closest distance + margin, an overlap of depth margin.
    sc["object"][0]["radius"] = sc["object"][1]["radius"] = 0.5 * (gap + side * margin)
    verdict = judge(sc, plan, resolution=1e-4)
    assert not verdict.broken and not verdict.unsure
    found = violations(sc, plan)
    assert [v.kind for v in found] == (["collision"] if verdict.collides else [])
    assert bool(verdict.collides) == (side > 0)


@pytest.mark.parametrize("depth", [-1e-6, 1e-6, -1e-4, 1e-4])
def test_head_on_grazing_contact_between_samples(depth):
    # Closing at 40 units/s with overlap depth 1e-6: the overlap lasts ~5e-7 s, far less
    # than a sample step; the exact closest approach is analytic (lateral offset).
    offset = 4.0 - depth
    sc = scenario_dict(robot(v_max=30.0), {
        "name": "crossing", "radius": 2.0, "speed": 30.0, "start_time": 0.0,
        "start": [200.0 - 0.005 * 40.0, offset], "path": [{"line": [-100.0, offset]}]})
    plan = plan_of(sc, {"robot": profile_samples(sc["object"][0], [])})
    assert ("collision" in kinds(sc, plan)) == (depth > 0)


@pytest.mark.parametrize("depth", [-1e-6, 1e-6])
def test_grazing_contact_far_from_any_sample(depth):
    # Samples 0.1 s apart, closing at 60 units/s: the meeting (t = 2.0537) lies between
    # two samples 3.2 and 2.8 units away, where the sampled clearance is about 1, and off
    # the dense grid around the sampled minimum; only the Lipschitz bound, at full
    # strength, sends the bisection to the overlap (it lasts 1e-4 s).
    offset = 4.0 - depth
    sc = scenario_dict(robot(v_max=30.0), {
        "name": "crossing", "radius": 2.0, "speed": 50.0, "start_time": 0.0,
        "start": [123.222, offset], "path": [{"line": [-100.0, offset]}]},
        sample_dt=0.1, control_cycle=0.1)
    plan = plan_of(sc, {"robot": profile_samples(sc["object"][0], [], 0.1, 0.1)})
    assert ("collision" in kinds(sc, plan)) == (depth > 0)


def test_a_lie_about_the_last_speed_is_a_samples_violation(safe):
    sc, plan = safe
    plan, s, _ = edit(plan)
    s["v"][-1] += 1e-3  # no later sample depends on it: only the v check sees it
    assert kinds(sc, plan) == {"samples"}


def test_a_consistent_motion_at_another_start_speed(safe):
    sc, plan = safe
    slower = dict(sc["object"][0], speed=9.0)
    plan = plan_of(sc, {"robot": profile_samples(slower, [0.0] * 5)})
    assert "start" in kinds(sc, plan)


def test_an_exact_endless_contact_is_never_proven_clear():
    from tigrid.check.verify import encounter
    from tigrid.model.geometry import NominalMotion, Route
    from tigrid.model.scenario import Line

    a = NominalMotion(Route((0.0, 0.0), [Line((50.0, 0.0))]), 2.0, "a", 5.0, 0.0)
    b = NominalMotion(Route((0.0, 4.0), [Line((50.0, 4.0))]), 2.0, "b", 5.0, 0.0)
    hit = encounter(a, b, 0.01)
    assert not hit.safe and not hit.proven


def test_a_jump_at_a_knot_cannot_hide_an_overlap():
    # The motion runs into the obstacle and jumps back at the next knot: both knots are
    # 10 away, so without the jump in the bound one coarse interval looks clear.
    from tigrid.check.verify import encounter
    from tigrid.model.geometry import NominalMotion, PiecewiseMotion, Route
    from tigrid.model.scenario import Line

    route = Route((0.0, 0.0), [Line((100.0, 0.0))])
    jumping = PiecewiseMotion(route, 1.0, "a", [0.0, 1.0], [0.0, 0.0], [10.0, 10.0],
                              [0.0, 0.0])
    assert jumping.jump == pytest.approx(10.0)
    parked = NominalMotion(Route((10.0, 0.0), [Line((10.0, 1e-3))]), 1.0, "b", 1e-3, 0.0)
    assert not encounter(jumping, parked, 10.0).safe


def test_a_clearance_smaller_than_a_jump_is_never_proven():
    # A jump of 1e-6 at a knot (within a plan's rounding, say) and an obstacle 2e-7 clear
    # of the path where the jump happens: what lies inside the jump is not sampled, so the
    # encounter may not be called proven (the mutant that leaves jumps out of the bound
    # calls it safe).
    from tigrid.check.verify import encounter
    from tigrid.model.geometry import PiecewiseMotion, Route
    from tigrid.model.scenario import Line

    route = Route((0.0, 0.0), [Line((100.0, 0.0))])
    jumping = PiecewiseMotion(route, 1.0, "a", [0.0, 1.0, 2.0, 3.0],
                              [0.0, 10.0, 20.0 + 1e-6, 30.0 + 1e-6], [10.0] * 4, [0.0] * 4)
    assert jumping.jump == pytest.approx(1e-6, rel=1e-3)
    still = PiecewiseMotion(Route((20.0, 2.0 + 2e-7), [Line((20.0, 10.0))]), 1.0, "b",
                            [0.0, 3.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    hit = encounter(jumping, still, 0.01)
    assert 0 < hit.clearance < jumping.jump
    assert not hit.proven and not hit.safe
