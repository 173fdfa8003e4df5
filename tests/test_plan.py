"""The planner end to end: verified plans, limits, statuses, determinism, the CLI."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from parts_spy import spy_parts
from untimed import untimed

from tigrid.check.verify import encounter, object_motion, verify_plan
from tigrid.model.geometry import path_of
from tigrid.model.plan import Plan, Samples, Status, load_plan
from tigrid.model.scenario import load_scenario, parse_scenario
from tigrid.planning.planner import plan
from tigrid.planning.stg import build_stg


def _limits_hold(scenario, result):
    for spec in scenario.controllable():
        obj = result.object(spec.name)
        v, a = obj.samples.v, obj.samples.a[:-1]
        assert v.max() <= spec.v_max * (1 + 1e-9)
        assert v.min() >= spec.v_min - 1e-9
        assert np.abs(a).max(initial=0.0) <= spec.a_max * (1 + 1e-9)
        assert v[0] == pytest.approx(spec.speed)


@pytest.fixture(scope="module")
def paper_plans(scenarios_dir):
    out = {}
    for name in ("paper_example1", "paper_example2"):
        scenario = load_scenario(scenarios_dir / f"{name}.toml")
        out[name] = (scenario, {solver: plan(scenario, solver=solver)
                                for solver in ("relax", "fmm")})
    return out


@pytest.mark.parametrize("name", ["paper_example1", "paper_example2"])
@pytest.mark.parametrize("solver", ["relax", "fmm"])
def test_paper_examples_are_planned_and_safe(paper_plans, name, solver):
    scenario, plans = paper_plans[name]
    result = plans[solver].plan
    for spec in scenario.controllable():
        obj = result.object(spec.name)
        # Every controllable object of both examples meets an obstacle at nominal speed.
        assert obj.status == "planned", obj.reason
        assert obj.min_clearance >= 0
        assert abs(obj.arrival - obj.desired_arrival) < 1.0
    assert verify_plan(scenario, result) == []
    _limits_hold(scenario, result)
    assert result.settings.solver.value == solver
    written = result.to_dict()
    assert written["settings"]["solver"] == solver and written["settings"]["ds"] == "default"
    for spec in scenario.controllable():
        entry = next(o for o in written["objects"] if o["name"] == spec.name)
        legs, grid = entry["legs"], entry["grid"]
        assert legs and all(leg["solver"] == solver for leg in legs)
        # The default resolution was used and recorded (ds shrinks to whole cells).
        assert grid["ds"] > 0 and grid["horizon"] > 0
        assert all(leg["ds"] <= grid["ds"] * (1 + 1e-12) for leg in legs)
        for leg in legs:
            assert leg["n_s"] == round((leg["s1"] - leg["s0"]) / leg["ds"]) + 1
            assert leg["dt"] == pytest.approx(leg["ds"] / spec.speed)
            assert leg["horizon"] == pytest.approx((leg["n_t"] - 1) * leg["dt"])


@pytest.mark.parametrize("name", ["paper_example1", "paper_example2"])
def test_relax_and_fmm_plans_agree(paper_plans, name):
    scenario, plans = paper_plans[name]
    for spec in scenario.controllable():
        a, b = (plans[s].plan.object(spec.name).samples for s in ("relax", "fmm"))
        assert a.t.shape == b.t.shape
        assert np.max(np.abs(a.s - b.s)) <= 1e-6 * path_of(spec).length


def test_example2_object2_avoids_object1_as_planned(paper_plans):
    scenario, plans = paper_plans["paper_example2"]
    result = plans["relax"].plan
    after_goal = scenario.planning.after_goal
    spec = scenario.object("object2")
    leg = plans["relax"].legs["object2"][0]
    others = [object_motion(o, None, after_goal) for o in scenario.uncontrolled()]

    def regions(first):
        return build_stg(path_of(spec), spec.radius, spec.speed, spec.v_min, spec.v_max,
                         [first] + others, t0=leg.stg.t[0], horizon=leg.stg.t[-1] - leg.stg.t[0],
                         ds=leg.stg.ds).forbidden

    one = scenario.object("object1")
    planned = object_motion(one, result.object("object1").samples, after_goal)
    assert np.array_equal(regions(planned), leg.stg.forbidden)
    assert not np.array_equal(regions(object_motion(one, None, after_goal)), leg.stg.forbidden)


def _nominal_samples(scenario, name, result):
    spec = scenario.object(name)
    t = result.object(name).samples.t
    s = np.clip(spec.speed * (t - spec.start_time), 0, path_of(spec).length)
    xy = path_of(spec).position(s)
    return {"t": t.tolist(), "s": s.tolist(), "v": [spec.speed] * t.size, "a": [0.0] * t.size,
            "x": xy[:, 0].tolist(), "y": xy[:, 1].tolist()}


def _free_crossing(**planning):
    # The obstacle crosses the robot's line long after the robot has passed.
    return parse_scenario({
        "name": "free", "planning": planning,
        "object": [
            {"name": "robot", "controllable": True, "priority": 1, "radius": 2.0,
             "speed": 5.0, "v_max": 10.0, "a_max": 2.0, "start": [0.0, 0.0],
             "path": [{"line": [50.0, 0.0]}]},
            {"name": "late", "radius": 2.0, "speed": 5.0, "start_time": 30.0,
             "start": [25.0, -20.0], "path": [{"line": [25.0, 20.0]}]},
        ]}, "<free>")


def test_free_nominal_line_is_kept_exactly():
    scenario = _free_crossing()
    planned = plan(scenario)
    obj = planned.plan.object("robot")
    assert obj.status == "unchanged"
    t = obj.samples.t
    assert t[0] == 0.0 and t[-1] == pytest.approx(10.0)
    np.testing.assert_allclose(np.diff(t[:-1]), 0.01)
    np.testing.assert_allclose(obj.samples.s, 5.0 * t, atol=1e-9)
    assert np.all(obj.samples.v == 5.0) and np.all(obj.samples.a == 0.0)
    assert planned.legs["robot"] == ()


def test_earliest_objective_arrives_early():
    scenario = _free_crossing(objective="earliest")
    obj = plan(scenario).plan.object("robot")
    assert obj.status == "planned"
    assert obj.arrival < obj.desired_arrival - 1.0
    assert verify_plan(scenario, plan(scenario).plan) == []


def test_infeasible_start_reports_the_blocker(scenarios_dir):
    scenario = load_scenario(scenarios_dir / "infeasible_start.toml")
    obj = plan(scenario).plan.object("robot")
    assert obj.status == "infeasible"
    assert "parked" in obj.reason and "start" in obj.reason
    # An infeasible object keeps its nominal motion in the plan.
    assert np.all(obj.samples.v == obj.samples.v[0])


@pytest.mark.parametrize("name", ["shallow_crossing", "composite_path", "overtake", "crowded"])
def test_bundled_scenarios_are_safe(scenarios_dir, name):
    scenario = load_scenario(scenarios_dir / f"{name}.toml")
    result = plan(scenario).plan
    assert verify_plan(scenario, result) == []
    for spec in scenario.controllable():
        obj = result.object(spec.name)
        assert obj.status in ("planned", "unchanged"), obj.reason
    _limits_hold(scenario, result)


def test_subtasks_are_planned_leg_by_leg(scenarios_dir):
    scenario = load_scenario(scenarios_dir / "composite_path.toml")
    spec = scenario.controllable()[0]
    (s_mid, arrive_mid), = [(s, a) for s, a in path_of(spec).subtasks if a is not None
                             and s < path_of(spec).length - 1e-9]
    planned = plan(scenario)
    obj = planned.plan.object(spec.name)
    assert len(planned.legs[spec.name]) == 2
    second = planned.legs[spec.name][1]
    assert second.stg.s[0] >= s_mid - 1e-9
    # The second leg starts on a control-cycle boundary at the first one's end state.
    t_mid = float(np.interp(s_mid, obj.samples.s, obj.samples.t))
    assert abs(t_mid - arrive_mid) < 1.0
    assert second.stg.t[0] - t_mid < scenario.planning.control_cycle + 1e-9


def test_same_plan_every_run(scenarios_dir):
    scenario = load_scenario(scenarios_dir / "paper_example2.toml")
    a, b = plan(scenario).plan.to_dict(), plan(scenario).plan.to_dict()
    # Timings differ from run to run: the stages' and each leg's profile stage.
    assert all(leg["profile_s"] >= 0 for obj in a["objects"] for leg in obj.get("legs", []))
    assert untimed(a) == untimed(b)


def test_plan_round_trips_through_json(paper_plans):
    scenario, plans = paper_plans["paper_example2"]
    text = plans["relax"].plan.to_json()
    again = Plan.from_dict(json.loads(text))
    assert again.to_json() == text
    assert verify_plan(scenario, again) == []


def test_plan_file_keeps_every_double_and_one_line_per_sample_list(paper_plans, tmp_path):
    _, plans = paper_plans["paper_example2"]
    shown = plans["relax"].plan
    out = tmp_path / "plan.json"
    shown.write(out)
    text = out.read_text()
    assert text == shown.to_json()
    # The standard library's parser reads the same plan, to the last bit.
    assert Plan.from_dict(json.loads(text)).to_dict() == shown.to_dict()
    listed = [key for obj in shown.objects for key in Samples.KEYS
              if getattr(obj.samples, key) is not None]
    samples = sum(len(obj.samples) for obj in shown.objects)
    assert len(text.splitlines()) < samples / 10
    assert sum(line.lstrip().startswith(('"samples": {"t": [', '"s": [', '"v": [', '"a": [',
                                         '"x": [', '"y": [', '"heading": [', '"j": ['))
               for line in text.splitlines()) == len(listed)


def test_a_plan_with_a_non_finite_sample_is_not_written(paper_plans, tmp_path):
    _, plans = paper_plans["paper_example2"]
    shown = plans["relax"].plan
    obj = shown.objects[1]
    v = obj.samples.v.copy()
    v[3] = np.nan
    broken = dataclasses.replace(shown, objects=[
        shown.objects[0], dataclasses.replace(obj, samples=dataclasses.replace(obj.samples, v=v)),
        *shown.objects[2:]])
    out = tmp_path / "plan.json"
    with pytest.raises(ValueError, match=f"'{obj.name}': samples.v is not finite"):
        broken.write(out)
    assert list(tmp_path.iterdir()) == []


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "tigrid", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


def test_cli_plan_writes_the_plan_and_verify_accepts_it(scenarios_dir, tmp_path):
    out = tmp_path / "plan.json"
    done = _run("plan", scenarios_dir / "paper_example2.toml", "-o", out, "--threads", "1")
    assert done.returncode == 0, done.stderr
    assert "object1" in done.stdout and "planned" in done.stdout
    loaded = load_plan(out)
    assert [o.status for o in loaded.objects][:2] == ["planned", "planned"]
    # One thread or two: the same plan (the in-process plans run on all cores).
    scenario = load_scenario(scenarios_dir / "paper_example2.toml")
    here = plan(scenario).plan
    for name in ("object1", "object2"):
        np.testing.assert_allclose(loaded.object(name).samples.s,
                                   here.object(name).samples.s, rtol=0, atol=1e-6 * 200)
    done = _run("verify", scenarios_dir / "paper_example2.toml", out)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "safe" in done.stdout


def test_cli_verify_catches_an_edited_plan(scenarios_dir, tmp_path, paper_plans):
    scenario, plans = paper_plans["paper_example2"]
    data = plans["relax"].plan.to_dict()
    # Replace object1's profile by its nominal motion: it then runs into objects 3 and 4.
    data["objects"][0]["samples"] = _nominal_samples(scenario, "object1", plans["relax"].plan)
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(data))
    done = _run("verify", scenarios_dir / "paper_example2.toml", edited)
    assert done.returncode == 1
    assert "collision" in done.stdout and "object3" in done.stdout


def test_cli_plan_infeasible_exits_3_and_still_writes(scenarios_dir, tmp_path):
    out = tmp_path / "plan.json"
    done = _run("plan", scenarios_dir / "infeasible_start.toml", "-o", out)
    assert done.returncode == 3, done.stderr
    assert "infeasible" in done.stdout and "parked" in done.stdout
    assert load_plan(out).object("robot").status == "infeasible"


def test_cli_plan_bad_input_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[object]]\nname = "r"\n')
    out = tmp_path / "plan.json"
    done = _run("plan", bad, "-o", out)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_cli_verify_rejects_a_broken_plan_file(scenarios_dir, tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text('{"scenario": "paper-example-2", "objects": [{"name": 1}]}')
    done = _run("verify", scenarios_dir / "paper_example2.toml", broken)
    assert done.returncode == 2
    assert "broken.json" in done.stderr and "missing key 'status'" in done.stderr


def test_speed_deviation_integrates_piecewise_linear_speed():
    from tigrid.model.plan import ObjectPlan, Samples, Status

    t = np.array([0.0, 1.0, 2.0, 2.5])
    v = np.array([10.0, 12.0, 8.0, 8.0])
    samples = Samples(t=t, v=v, s=np.zeros(4), a=np.append(np.diff(v) / np.diff(t), 0),
                      x=np.zeros(4), y=np.zeros(4))
    obj = ObjectPlan("r", True, 1, Status.PLANNED, None, 2.0, 2.5, 1.0, samples)
    dense = np.linspace(0, 2.5, 200001)
    expected = np.trapezoid(np.abs(np.interp(dense, t, v) - 10.0), dense)
    assert obj.speed_deviation == pytest.approx(expected, rel=1e-6)
    assert obj.speed_deviation == pytest.approx(1.0 + 1.0 + 1.0)
    assert obj.delay == 0.5 and obj.max_abs_a == 4.0


def test_cli_verify_rejects_sample_times_that_do_not_increase(scenarios_dir, tmp_path,
                                                              paper_plans):
    # A plan file with a repeated sample time used to crash verify with a traceback.
    data = paper_plans["paper_example2"][1]["relax"].plan.to_dict()
    data["objects"][0]["samples"]["t"][3] = data["objects"][0]["samples"]["t"][2]
    edited = tmp_path / "repeated.json"
    edited.write_text(json.dumps(data))
    done = _run("verify", scenarios_dir / "paper_example2.toml", edited)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "object 'object1': key 'samples.t': sample times must increase" in done.stderr


def test_cli_report_writes_the_plan_beside_the_page(scenarios_dir, tmp_path):
    done = _run("report", scenarios_dir / "paper_example2.toml", "-o", tmp_path / "r")
    assert done.returncode == 0, done.stderr
    scenario = load_scenario(scenarios_dir / "paper_example2.toml")
    assert verify_plan(scenario, load_plan(tmp_path / "r" / "plan.json")) == []
    assert (tmp_path / "r" / "index.html").stat().st_size > 10000


def _robot(path, **extra):
    return {"name": "robot", "controllable": True, "priority": 1, "radius": 2.0,
            "speed": 5.0, "v_max": 10.0, "a_max": 2.0, "start": [0.0, 0.0], "path": path,
            **extra}


@pytest.mark.parametrize("tail", [0.3, 0.01])
def test_a_last_subtask_shorter_than_a_cycle(tail):
    # Review findings: a last leg of a few cells crashed the cone reachability (slices of
    # negative length), and one that the previous leg's last cycle already passed was
    # dropped, so the plan never reached the goal and came out "infeasible".
    scenario = parse_scenario({"name": "tail", "planning": {"ds": 1.0}, "object": [
        _robot([{"line": [50.0, 0.0], "arrive": 12.0}, {"line": [50.0 + tail, 0.0]}]),
        {"name": "far", "radius": 1.0, "speed": 1.0, "start": [0.0, 90.0],
         "path": [{"line": [10.0, 90.0]}]}]})
    result = plan(scenario).plan
    assert result.object("robot").status == "planned", result.object("robot").reason
    assert verify_plan(scenario, result) == []
    assert result.object("robot").samples.s[-1] == pytest.approx(50.0 + tail)


@pytest.mark.parametrize("gap", [0.0, 1e-3])
def test_parallel_motion_near_contact_terminates(gap):
    # Review finding: two disks moving side by side exactly in contact made the verifier
    # bisect every interval for 40 rounds (2^40 points). Now the refinement is capped: an
    # exact, endless contact cannot be proven clear in floating point and is not called
    # safe (infeasible, with the reason); a small positive gap is proven.
    scenario = parse_scenario({"name": "side", "object": [
        _robot([{"line": [50.0, 0.0]}]),
        {"name": "beside", "radius": 2.0, "speed": 5.0, "start": [0.0, 4.0 + gap],
         "path": [{"line": [50.0, 4.0 + gap]}]}]})
    robot, beside = (object_motion(o, None, scenario.planning.after_goal)
                     for o in scenario.objects)
    hit = encounter(robot, beside, 0.01)
    assert hit.clearance == pytest.approx(gap, abs=1e-12)
    assert hit.safe == (gap > 0)
    result = plan(scenario).plan.object("robot")
    if gap > 0:
        assert result.status == "unchanged"
    else:
        assert result.status == "infeasible" and "beside" in result.reason


def test_stay_arrives_only_where_the_goal_stays_free():
    # Under "stay" the robot sits on its goal; an obstacle crosses the goal at t = 22, so
    # the robot must arrive after it has passed, not at its desired t = 10.
    scenario = parse_scenario({"name": "stay", "planning": {"after_goal": "stay"}, "object": [
        _robot([{"line": [50.0, 0.0]}]),
        {"name": "late", "radius": 2.0, "speed": 5.0, "start_time": 17.0,
         "start": [50.0, -25.0], "path": [{"line": [50.0, 25.0]}]}]})
    result = plan(scenario).plan
    robot = result.object("robot")
    assert robot.status == "planned", robot.reason
    assert robot.arrival > 22.0
    assert verify_plan(scenario, result) == []


def test_crossing_time_does_not_cancel_for_tiny_accelerations():
    from tigrid.planning.profile import crossing

    for a in (0.0, 1e-14, 1e-12, -1e-12, 2.0, -2.0):
        tau = crossing(0.5, 10.0, a, 0.1)
        assert 10.0 * tau + 0.5 * a * tau**2 == pytest.approx(0.5, rel=1e-12)


def test_cli_plan_to_a_missing_directory_fails_before_planning(scenarios_dir, tmp_path):
    out = tmp_path / "missing" / "plan.json"
    done = _run("plan", scenarios_dir / "paper_example2.toml", "-o", out)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == (f"tigrid: error: {out}: cannot write: directory "
                                   f"'{out.parent}' does not exist")


def _most_planned_at_once(monkeypatch):
    """Count the planners of a plan that run at once: a dict whose "most" and "started"
    the plans fill in."""
    from tigrid.planning import planner

    seen = {"live": 0, "most": 0, "started": 0}
    run = planner._ObjectPlanner.run

    def counted(self):
        seen["live"] += 1
        seen["started"] += 1
        seen["most"] = max(seen["most"], seen["live"])
        result = yield from run(self)
        seen["live"] -= 1
        return result

    monkeypatch.setattr(planner._ObjectPlanner, "run", counted)
    return seen


@pytest.mark.parametrize("obstacles", [12, 0])
def test_robots_planned_together_get_the_plans_of_one_by_one(monkeypatch, obstacles):
    # Robots on lanes 10 apart cannot forbid a cell of each other's STGs: they are
    # planned side by side and their fronts solved together (eikonal.solve_many); every
    # plan must be the one planning them one by one gives, min clearance included (with
    # no obstacle it is the clearance to the neighbouring lane, measured afterwards).
    from tigrid.planning import planner
    from tigrid.study.families import fleet

    scenario = parse_scenario(fleet(1, robots=6, obstacles=obstacles, density="dense"))
    seen = _most_planned_at_once(monkeypatch)
    together = untimed(plan(scenario).plan.to_dict())
    assert seen["most"] == 6
    monkeypatch.setattr(planner, "_independent",
                        lambda scenario, settings, obj, others: np.zeros(len(others), bool))
    seen.update(most=0)
    alone = untimed(plan(scenario).plan.to_dict())
    assert seen["most"] == 1
    assert together == alone
    statuses = {o["status"] for o in alone["objects"] if o["controllable"]}
    if obstacles:
        assert "planned" in statuses
    else:
        assert [o["min_clearance"] for o in alone["objects"]][1:] == [6.0] * 5


def test_at_most_max_group_robots_are_planned_at_once(monkeypatch):
    # Each planner holds its grids until its fronts are solved: a lane fleet of any size
    # has at most MAX_GROUP planners at once, a new one as soon as another is done, and
    # the plans do not depend on how many run at once.
    from tigrid.planning import planner
    from tigrid.study.families import fleet

    scenario = parse_scenario(fleet(1, robots=7, obstacles=10, density="dense"))
    wide = untimed(plan(scenario).plan.to_dict())
    seen = _most_planned_at_once(monkeypatch)
    monkeypatch.setattr(planner, "MAX_GROUP", 3)
    assert untimed(plan(scenario).plan.to_dict()) == wide
    assert (seen["most"], seen["started"]) == (3, 7)


def test_robots_that_may_come_near_are_planned_one_by_one(monkeypatch, scenarios_dir):
    scenario = load_scenario(scenarios_dir / "crowded.toml")
    seen = _most_planned_at_once(monkeypatch)
    plan(scenario)
    assert (seen["most"], seen["started"]) == (1, 3)


def test_a_robot_waits_only_for_the_higher_priorities_it_depends_on(monkeypatch):
    # Robot k may depend only on robot k - 2 (a made-up _independent): it starts once that
    # one is planned, beside robot k - 1, so two are planned at once, never three; each
    # starts with the higher priorities still being planned as mates, and the plans are
    # those of one by one.
    from tigrid.planning import planner
    from tigrid.study.families import fleet

    scenario = parse_scenario(fleet(1, robots=6, obstacles=8, density="dense"))
    alone = untimed(plan(scenario, broad_phase=False).plan.to_dict())
    index = {o.name: k for k, o in enumerate(scenario.controllable())}

    def independent(scenario, settings, obj, others):
        return np.array([index[obj.name] - index[o.name] != 2 for o in others])

    monkeypatch.setattr(planner, "_independent", independent)
    seen = _most_planned_at_once(monkeypatch)
    assert untimed(plan(scenario).plan.to_dict()) == alone
    assert (seen["most"], seen["started"]) == (2, 6)


def test_a_robot_starts_as_soon_as_the_robots_it_depends_on_are_planned(monkeypatch):
    # With robot k depending on robot k - 2 only, robot 2 starts once robot 0 is planned,
    # while robot 1 is still being planned (its mate); robot 3 waits for robot 1.
    from collections import defaultdict

    from tigrid.planning import planner
    from tigrid.study.families import fleet

    scenario = parse_scenario(fleet(1, robots=6, obstacles=8, density="dense"))
    robots = [o.name for o in scenario.controllable()]
    index = {name: k for k, name in enumerate(robots)}
    monkeypatch.setattr(planner, "_independent", lambda scenario, settings, obj, others:
                        np.array([index[obj.name] - index[o.name] != 2 for o in others]))
    motion_of = planner._motion_of
    monkeypatch.setattr(planner, "_motion_of",
                        lambda scenario, obj, result: motion_of(scenario, obj, None))
    window = planner._Window(scenario, scenario.planning, defaultdict(float), True)

    def names(planners):
        return [p.obj.name for p in planners]

    assert names(window.admit()) == robots[:2]
    assert names(window.done(0, (None, ()))) == [robots[2]]
    assert window.mates[robots[2]] == [robots[1]]
    assert names(window.done(2, (None, ()))) == []
    assert names(window.done(1, (None, ()))) == robots[3:5]
    assert window.mates[robots[4]] == [robots[3]]


def _same_legs(here: dict, apart: dict) -> bool:
    return list(here) == list(apart) and all(
        np.array_equal(a.T, b.T) and np.array_equal(a.speed_path, b.speed_path)
        and np.array_equal(a.stg.forbidden, b.stg.forbidden)
        and np.array_equal(a.stg.owner, b.stg.owner)
        and a.stg.obstacle_names == b.stg.obstacle_names
        for name in here for a, b in zip(here[name], apart[name], strict=True))


def test_robots_planned_in_worker_processes_get_the_plans_of_one_process(monkeypatch):
    # Lanes 10 apart: the six robots fall into six groups, cut into two parts of three,
    # each planned in a worker process; the plans (min clearances to the other part's
    # robots included) and the legs are those of planning in this process.
    from tigrid.planning import planner
    from tigrid.study.families import fleet

    scenario = parse_scenario(fleet(1, robots=6, obstacles=12, density="dense"))
    here = plan(scenario)
    calls = spy_parts(monkeypatch)
    planner._Workers.discard()  # started afresh by this plan
    apart = plan(scenario, processes=2)
    assert calls == [[["robot1", "robot3", "robot5"], ["robot2", "robot4", "robot6"]]]
    assert untimed(apart.plan.to_dict()) == untimed(here.plan.to_dict())
    assert {o.status for o in here.plan.objects if o.controllable} >= {Status.PLANNED}
    assert _same_legs(here.legs, apart.legs)
    # The workers' CPU time comes back with the plan (none was spent in workers here).
    assert apart.worker_cpu_s > 0 and here.worker_cpu_s == 0
    assert plan(scenario, processes=2, keep_legs=False).legs == {}
    # No obstacle: every clearance is the one to the next lane, in the other part.
    empty = parse_scenario(fleet(1, robots=4, obstacles=0, density="dense"))
    clearances = [o.min_clearance for o in plan(empty, processes=2).plan.objects]
    assert clearances == [o.min_clearance for o in plan(empty).plan.objects]
    assert clearances[1:] == [6.0] * 3
    assert len(calls) == 3


def test_a_part_plans_with_every_higher_priority_in_its_grids(monkeypatch):
    # The default cell follows the smallest radius among what an object avoids, the other
    # part's robots included: robot1's small radius sets robot2's grid, and the plans
    # must be those of one process (a part planned without the other part's robots got
    # a coarser grid and another arrival).
    from tigrid.study.families import fleet

    data = fleet(1, robots=4, obstacles=6, density="dense")
    data["object"][0]["radius"] = 0.5
    scenario = parse_scenario(data)
    here = plan(scenario)
    calls = spy_parts(monkeypatch)
    apart = plan(scenario, processes=2)
    assert calls == [[["robot1", "robot3"], ["robot2", "robot4"]]]
    assert untimed(apart.plan.to_dict()) == untimed(here.plan.to_dict())
    assert _same_legs(here.legs, apart.legs)


def test_a_worker_that_stops_is_replaced(monkeypatch):
    import os
    import signal

    from tigrid.errors import WorkerError
    from tigrid.planning import planner
    from tigrid.study.families import fleet

    scenario = parse_scenario(fleet(1, robots=4, obstacles=4, density="dense"))
    here = untimed(plan(scenario).plan.to_dict())
    assert untimed(plan(scenario, processes=2).plan.to_dict()) == here
    os.kill(planner._Workers.pool.submit(os.getpid).result(), signal.SIGKILL)
    try:  # the pool may find out at once (new workers) or only while planning
        assert untimed(plan(scenario, processes=2).plan.to_dict()) == here
    except WorkerError as exc:
        assert "worker process stopped" in str(exc)
    assert untimed(plan(scenario, processes=2).plan.to_dict()) == here


def test_parts_keep_robots_that_depend_on_each_other_together(monkeypatch, scenarios_dir):
    from tigrid.planning import planner
    from tigrid.study.families import fleet

    scenario = parse_scenario(fleet(1, robots=6, obstacles=8, density="dense"))
    robots = [o.name for o in scenario.controllable()]
    # Independent robots: balanced parts, in priority order.
    assert planner._parts(scenario, scenario.planning, 2) == [robots[0::2], robots[1::2]]
    assert planner._parts(scenario, scenario.planning, 4) == [
        robots[0::4], robots[1::4], robots[2:3], robots[3:4]]
    # Robot k depends on robot k - 2 (made up): two chains, one per part, whatever the
    # number of processes.
    index = {name: k for k, name in enumerate(robots)}
    monkeypatch.setattr(planner, "_independent", lambda scenario, settings, obj, others:
                        np.array([index[obj.name] - index[o.name] != 2 for o in others]))
    assert planner._parts(scenario, scenario.planning, 2) == [robots[0::2], robots[1::2]]
    assert planner._parts(scenario, scenario.planning, 3) == [robots[0::2], robots[1::2]]
    # Robots that may come near each other: one part, planned in this process.
    crowded = load_scenario(scenarios_dir / "crowded.toml")
    monkeypatch.undo()
    assert len(planner._parts(crowded, crowded.planning, 2)) == 1
    calls = spy_parts(monkeypatch)
    assert untimed(plan(crowded, processes=2).plan.to_dict()) == untimed(
        plan(crowded).plan.to_dict())
    assert calls == []


def test_profile_work_of_robots_planned_together_runs_beside_each_other(monkeypatch):
    # Planners yield their profile stages and checks as work; _plan_together runs it on
    # threads (Taichi's thread count) and hands each planner back its own value, or the
    # exception its work raised.
    import threading

    from tigrid.planning import planner

    monkeypatch.setattr(planner, "_solve_fronts",
                        lambda fronts, settings, timings: [f"field of {f}" for f in fronts])
    meet = threading.Barrier(2, timeout=30)  # the first round's two works run at once

    def returns_then_raises():
        def work():
            meet.wait()
            return threading.current_thread() is threading.main_thread(), "a"
        (on_main, value), error, seconds = yield planner._Work(work)
        assert error is None and seconds >= 0
        _, error, _ = yield planner._Work(lambda: {}["missing"])
        return on_main, value, type(error).__name__

    def raises():
        value, error, _ = yield planner._Work(lambda: [meet.wait()][1])
        return value, type(error).__name__

    def front():
        return (yield "front")

    class Fake:
        def __init__(self, run):
            self.run = run

    assert planner._plan_together([Fake(returns_then_raises), Fake(raises), Fake(front)],
                                  None, {}, threads=2) == [(False, "a", "KeyError"),
                                                           (None, "IndexError"), "field of front"]


def test_a_planner_goes_on_as_soon_as_its_work_is_done(monkeypatch):
    # The first planner's second work must run while the second planner's first work
    # still runs (it waits for it): a planner is not held back until the others' work is
    # done. The fronts, though, are solved only once no work runs, all together: each
    # batch holds every planner's next front, whatever the threads' timing.
    import threading

    from tigrid.planning import planner

    batches = []

    def solve_fronts(fronts, settings, timings):
        batches.append(list(fronts))
        return [f"field of {f}" for f in fronts]

    monkeypatch.setattr(planner, "_solve_fronts", solve_fronts)
    second_ran = threading.Event()

    def quick_then_signal():
        yield planner._Work(lambda: None)
        yield planner._Work(second_ran.set)
        return (yield "front a")

    def waits_for_the_other():
        value, error, _ = yield planner._Work(lambda: second_ran.wait(timeout=30))
        assert error is None
        first = yield "front b"
        return value, first, (yield "front b2")

    class Fake:
        def __init__(self, run):
            self.run = run

    assert planner._plan_together([Fake(quick_then_signal), Fake(waits_for_the_other)],
                                  None, {}, threads=2) == ["field of front a",
                                                (True, "field of front b", "field of front b2")]
    assert batches == [["front a", "front b"], ["front b2"]]


def test_a_check_runs_on_the_planning_thread_unless_other_work_runs(monkeypatch):
    # Short work (a check) goes to a thread only while other work runs beside it.
    import threading

    from tigrid.planning import planner

    other_running = threading.Event()

    def here():
        return threading.current_thread() is threading.main_thread()

    def checks():
        alone, _, _ = yield planner._Work(here, short=True)
        def beside():
            other_running.set()
            return here()
        during, _, _ = yield planner._Work(beside, short=True)
        return alone, during

    def long_work():
        value, error, _ = yield planner._Work(lambda: other_running.wait(timeout=30))
        return value

    class Fake:
        def __init__(self, run):
            self.run = run

    assert planner._plan_together([Fake(checks), Fake(long_work)], None, {}, threads=2) == \
        [(True, False), True]


def test_planners_started_when_one_is_done_run_after_it_and_a_lone_one_works_here():
    # done(k, value) gives the planners that may start once the k-th is done: they run
    # next, their results after the others'. The work of a planner planning alone runs on
    # this thread (a thread's hand-off would gain nothing); two planners' work runs on
    # threads, beside each other.
    import threading

    from tigrid.planning import planner

    meet = threading.Barrier(2, timeout=30)

    def here():
        return threading.current_thread() is threading.main_thread()

    def alone():
        on_main, _, _ = yield planner._Work(here)
        return "first", on_main

    def beside(name):
        def run():
            meet.wait()
            return here()
        on_main, error, _ = yield planner._Work(run)
        assert error is None
        return name, on_main

    class Fake:
        def __init__(self, run):
            self.run = run

    calls = []

    def done(k, value):
        calls.append((k, value))
        return [Fake(lambda: beside("second")), Fake(lambda: beside("third"))] if k == 0 else []

    assert planner._plan_together([Fake(alone)], None, {}, threads=2, done=done) == \
        [("first", True), ("second", False), ("third", False)]
    assert sorted(calls) == [(0, ("first", True)), (1, ("second", False)),
                             (2, ("third", False))]


def test_a_retry_whose_leg_problem_was_solved_before_reuses_its_profile(monkeypatch):
    # robot1 of the dense 8-robot fleet is made to fail the check of every profile it
    # finds, so it goes through every attempt. Some of them trace paths in the same free
    # runs as earlier ones, so their corridors and QPs are those of earlier attempts: the
    # profile found then is reused, and the plan is the one solving every attempt afresh
    # gives.
    import dataclasses

    from tigrid.planning import planner
    from tigrid.study.bench_plan import fleet_scenario

    scenario = fleet_scenario(8, "dense")
    solved, asked = [], []
    solve, optimal = planner._ObjectPlanner._solve_optimal, planner._ObjectPlanner._optimal
    checked = planner._ObjectPlanner._checked

    def counted_solve(self, *args):
        solved.append(self.obj.name)
        return solve(self, *args)

    def counted_optimal(self, *args):
        asked.append(self.obj.name)
        return optimal(self, *args)

    def failing(self, profile, first_collision):
        found = checked(self, profile, first_collision)
        if self.obj.name == "robot1" and not first_collision:
            return dataclasses.replace(found, problem="a made-up failure")
        return found

    monkeypatch.setattr(planner._ObjectPlanner, "_solve_optimal", counted_solve)
    monkeypatch.setattr(planner._ObjectPlanner, "_optimal", counted_optimal)
    monkeypatch.setattr(planner._ObjectPlanner, "_checked", failing)
    reused = untimed(plan(scenario).plan.to_dict())
    assert asked.count("robot1") == len(planner._OPTIMAL_ATTEMPTS)
    assert asked.count("robot1") - solved.count("robot1") >= 2
    assert sorted(name for name in asked if name != "robot1") == \
        sorted(name for name in solved if name != "robot1")
    assert reused["objects"][0]["reason"] == "a made-up failure"

    monkeypatch.setattr(planner._ObjectPlanner, "_profile_key", lambda self, *args: object())
    solved.clear(), asked.clear()
    afresh = untimed(plan(scenario).plan.to_dict())
    assert len(asked) == len(solved)
    assert afresh == reused
