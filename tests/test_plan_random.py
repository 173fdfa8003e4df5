"""Property: on random scenarios the planner never reports a plan that collides or breaks a
limit, reports "infeasible" only with a reason, and does not crash."""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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
    return parse_scenario({"name": "random", "planning": planning,
                           "object": robots + obstacles}, "<random>")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True)
@given(scenarios())
def test_random_scenarios_are_safe_or_infeasible_with_a_reason(scenario):
    result = plan(scenario).plan
    assert verify_plan(scenario, result) == []
    for spec in scenario.controllable():
        obj = result.object(spec.name)
        assert obj.status in ("planned", "unchanged", "infeasible")
        if obj.status == "infeasible":
            assert isinstance(obj.reason, str) and obj.reason
        else:
            assert obj.reason is None and obj.min_clearance >= 0
