"""Property: on random scenarios the planner never reports a plan that collides or breaks a
limit, reports "infeasible" only with a reason, and does not crash; on scenarios feasible
by construction it plans every robot. Plans are judged by the independent checker of
tests/oracle.py, not by the verifier the planner itself uses. The seed is fresh in every
run and printed in pytest's header (replay: TIGRID_SEED=<seed>)."""

import json
import math

import numpy as np
from conftest import SEED
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st
from oracle import judge

from tigrid.check.verify import verify_plan
from tigrid.model.geometry import path_of
from tigrid.model.scenario import parse_scenario
from tigrid.planning.planner import plan

coord = st.floats(0.0, 200.0)


@st.composite
def segments(draw, start):
    """1-3 segments (lines and arcs) from ``start``; returns (segments, end point)."""
    out, point = [], start
    for _ in range(draw(st.integers(1, 3))):
        if draw(st.booleans()):
            angle = draw(st.floats(0, 2 * math.pi))
            length = draw(st.floats(30.0, 120.0))
            end = (point[0] + length * math.cos(angle), point[1] + length * math.sin(angle))
            out.append({"line": list(end)})
            point = end
        else:
            angle = draw(st.floats(0, 2 * math.pi))
            radius = draw(st.floats(20.0, 60.0))
            centre = (point[0] + radius * math.cos(angle), point[1] + radius * math.sin(angle))
            sweep = draw(st.sampled_from([-1, 1])) * draw(st.floats(30.0, 180.0))
            out.append({"arc": list(centre), "sweep": sweep})
            a = math.atan2(point[1] - centre[1], point[0] - centre[0]) + math.radians(sweep)
            point = (centre[0] + radius * math.cos(a), centre[1] + radius * math.sin(a))
    return out


@st.composite
def scenarios(draw):
    robots = []
    for k in range(draw(st.integers(1, 3))):
        speed = draw(st.floats(5.0, 12.0))
        robots.append({
            "name": f"robot{k + 1}", "controllable": True, "priority": k + 1,
            "radius": draw(st.floats(2.0, 6.0)), "speed": speed,
            "v_max": speed * draw(st.floats(1.5, 3.0)), "a_max": draw(st.floats(2.0, 10.0)),
            "start_time": draw(st.floats(0.0, 3.0)),
            # Robots start apart: a robot starting inside another is infeasible at once.
            "start": [draw(coord) + 250.0 * k, draw(coord)],
        })
        robots[-1]["path"] = draw(segments(tuple(robots[-1]["start"])))
    obstacles = []
    for k in range(draw(st.integers(1, 5))):
        # Aim each obstacle at a point of some robot's path near its nominal passing time.
        robot = robots[draw(st.integers(0, len(robots) - 1))]
        path = path_of(parse_scenario({"name": "probe", "object": [robot]}).objects[0])
        s_hit = draw(st.floats(0.3, 0.9)) * path.length
        hit = path.position(np.array(s_hit))
        t_hit = robot["start_time"] + s_hit / robot["speed"] + draw(st.floats(-2.0, 2.0))
        angle = draw(st.floats(0, 2 * math.pi))
        speed = draw(st.floats(4.0, 20.0))
        before, after = draw(st.floats(20.0, 100.0)), draw(st.floats(20.0, 100.0))
        direction = np.array([math.cos(angle), math.sin(angle)])
        start = hit - before * direction
        obstacles.append({
            "name": f"obstacle{k + 1}", "radius": draw(st.floats(2.0, 8.0)), "speed": speed,
            "start_time": t_hit - before / speed, "start": start.tolist(),
            "path": [{"line": (hit + after * direction).tolist()}],
        })
    planning = {"ds": 1.0, "after_goal": draw(st.sampled_from(["vanish", "stay"]))}
    raw = {"name": "random", "planning": planning, "object": robots + obstacles}
    return raw, parse_scenario(raw, "<random>")


def judged(raw, scenario):
    """The plan, the independent judgement and the infeasible robots' names."""
    result = plan(scenario).plan
    plan_json = json.loads(result.to_json())
    return result, judge(raw, plan_json, resolution=1e-3), {
        o.name for o in result.objects if o.status == "infeasible"}


@seed(SEED)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_random_scenarios_are_safe_or_infeasible_with_a_reason(case):
    raw, scenario = case
    result, verdict, infeasible = judged(raw, scenario)
    # An infeasible robot keeps its colliding nominal motion; everything else is clear.
    assert not verdict.broken
    assert {pair[0] for pair in verdict.collides} <= infeasible
    assert not {pair[0] for pair in verdict.unsure} - infeasible
    assert all(v.kind == "collision" and v.object in infeasible
               for v in verify_plan(scenario, result))
    for spec in scenario.controllable():
        obj = result.object(spec.name)
        assert obj.status in ("planned", "unchanged", "infeasible")
        if obj.status == "infeasible":
            assert isinstance(obj.reason, str) and obj.reason
        else:
            assert obj.reason is None and obj.min_clearance >= 0


@st.composite
def feasible_scenarios(draw):
    """One robot on a straight line that can always brake, wait for every obstacle to pass
    and go on: every obstacle crosses its path well beyond its braking distance, at an
    angle that keeps it clear of the first 30 % of the path."""
    length = draw(st.floats(150.0, 250.0))
    speed = draw(st.floats(5.0, 12.0))
    a_max = draw(st.floats(5.0, 10.0))
    radius = draw(st.floats(1.0, 4.0))
    heading = draw(st.floats(0, 2 * math.pi))
    e = np.array([math.cos(heading), math.sin(heading)])
    start = np.array([draw(coord), draw(coord)])
    robot = {"name": "robot", "controllable": True, "priority": 1, "radius": radius,
             "speed": speed, "v_max": 2 * speed, "v_min": 0.0, "a_max": a_max,
             "start": start.tolist(), "path": [{"line": (start + length * e).tolist()}]}
    obstacles = []
    for k in range(draw(st.integers(1, 4))):
        r = draw(st.floats(1.0, 5.0))
        s_hit = draw(st.floats(0.5, 0.9)) * length
        sin = draw(st.floats(0.5, 1.0))
        angle = heading + draw(st.sampled_from([1, -1])) * math.asin(sin) + draw(
            st.sampled_from([0.0, math.pi]))
        assert (s_hit - 0.3 * length) * sin > radius + r + 2.0
        u = np.array([math.cos(angle), math.sin(angle)])
        hit = start + s_hit * e
        obstacle_speed = draw(st.floats(4.0, 20.0))
        before = draw(st.floats(30.0, 100.0))
        t_hit = s_hit / speed + draw(st.floats(-2.0, 2.0))
        obstacles.append({"name": f"obstacle{k + 1}", "radius": r, "speed": obstacle_speed,
                          "start_time": t_hit - before / obstacle_speed,
                          "start": (hit - before * u).tolist(),
                          "path": [{"line": (hit + draw(st.floats(30.0, 100.0)) * u)
                                    .tolist()}]})
    raw = {"name": "feasible", "planning": {"ds": 1.0}, "object": [robot] + obstacles}
    return raw, parse_scenario(raw, "<feasible>")


@seed(SEED)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(feasible_scenarios())
def test_scenarios_feasible_by_construction_are_planned(case):
    raw, scenario = case
    result, verdict, infeasible = judged(raw, scenario)
    assert not infeasible, result.object("robot").reason
    assert not verdict.unsafe and not verdict.unsure


def test_a_robot_creeping_into_its_goal_is_sampled_and_judged_safe():
    # Found by the property above (seeded run): on_time, the robot reaches its goal early
    # and creeps in at ~1e-10 m/s until the desired time, 1e-10 m past s_end; sharpening
    # the arrival by Newton steps on that speed threw the last sample a second back
    # (sample times not increasing: an exception instead of a plan).
    raw = {"name": "random", "planning": {"ds": 1.0, "after_goal": "vanish"}, "object": [
        {"name": "robot1", "controllable": True, "priority": 1, "radius": 2.0, "speed": 5.0,
         "v_max": 15.0, "a_max": 3.0, "start_time": 0.0, "start": [0.0, 0.0],
         "path": [{"line": [67.05846837302903, 28.8472151075882]}]},
        {"name": "obstacle1", "radius": 5.5, "speed": 7.0, "start_time": 8.408482142857142,
         "start": [60.68989985042118, 35.00339720652747],
         "path": [{"line": [33.6110712991509, 5.562999038518438]}]}]}
    result, verdict, infeasible = judged(raw, parse_scenario(raw, "<creeping>"))
    assert result.object("robot1").status == "planned" and not infeasible
    assert not verdict.broken and not verdict.collides and not verdict.unsure
