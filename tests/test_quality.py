"""The quality benchmark: the random family, the independent reference, the table."""

import math

import numpy as np
import pytest

from tigrid.model.geometry import desired_arrival, path_of
from tigrid.model.scenario import parse_scenario
from tigrid.planning.planner import plan
from tigrid.study import quality, reference
from tigrid.study.families import random


def test_random_family_is_seeded_and_aims_obstacles_at_the_robots():
    assert random(5) == random(5) and random(5) != random(6)
    for seed in range(20):
        scenario = parse_scenario(random(seed))
        robots, obstacles = scenario.controllable(), scenario.uncontrolled()
        assert 1 <= len(robots) <= 3 and 1 <= len(obstacles) <= 4
        for robot in robots:
            assert 1 <= len(robot.path) <= 3 and robot.v_max >= 1.2 * robot.speed - 1e-3
    # Aimed at nominal collisions: most scenarios' nominal motions conflict.
    from tigrid.check.conflicts import nominal_conflicts
    conflicted = sum(bool(nominal_conflicts(parse_scenario(random(seed))))
                     for seed in range(20))
    assert conflicted >= 12


def _free(v0, v_max, a_max, length):
    return parse_scenario({"name": "free", "object": [
        {"name": "r", "controllable": True, "priority": 1, "radius": 2.0, "speed": v0,
         "v_max": v_max, "a_max": a_max, "start": [0.0, 0.0],
         "path": [{"line": [length, 0.0]}]},
        {"name": "o", "radius": 1.0, "speed": 1.0, "start": [0.0, 500.0],
         "path": [{"line": [10.0, 500.0]}]}]})


@pytest.mark.parametrize("v0, v_max, a_max, best", [(10.0, 12.0, 10.0, 8.35),
                                                    (5.0, 20.0, 1.0, 10.0)])
def test_reference_finds_the_free_path_optimum(v0, v_max, a_max, best):
    scenario = _free(v0, v_max, a_max, 100.0)
    found = reference.search(scenario.object("r"),
                             [reference.nominal_mover(scenario.object("o"))], horizon=40.0,
                             desired=100.0 / v0)
    assert found.earliest == pytest.approx(best, rel=1e-9)
    # Merging states in cells loses some arrival times: the lattice's on-time error is
    # within a few time steps here.
    assert found.on_time_error(100.0 / v0) <= 0.5


def test_reference_motions_avoid_a_crossing_obstacle():
    # An obstacle parked across the robot's line from t = 0 to 6 s: the robot (stopped
    # short of it, v_min = 0) can only arrive after it has gone.
    scenario = parse_scenario({"name": "block", "object": [
        {"name": "r", "controllable": True, "priority": 1, "radius": 2.0, "speed": 5.0,
         "v_max": 10.0, "a_max": 5.0, "start": [0.0, 0.0], "path": [{"line": [60.0, 0.0]}]},
        {"name": "o", "radius": 3.0, "speed": 1.0, "start": [30.0, -3.0],
         "path": [{"line": [30.0, 3.0]}]}]})
    obstacle = scenario.object("o")
    found = reference.search(scenario.object("r"), [reference.nominal_mover(obstacle)],
                             horizon=40.0)
    # The obstacle leaves the robot's line (|y| >= 5) no earlier than t = 6 s + 2 s; from
    # there the robot still needs 30 / 10 s at best.
    assert found.earliest > 8.0
    assert math.isfinite(found.earliest)


def test_reference_shares_no_planning_or_checking_code():
    import ast
    import inspect
    tree = ast.parse(inspect.getsource(reference))
    imported = [node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    assert all(not name.startswith(("tigrid.planning", "tigrid.check", "tigrid.model.geometry"))
               for name in imported if name)


def test_quality_table_compares_both_profiles_with_the_reference():
    table = quality.bench_quality(2, seed=1)
    assert set(table["profile"]) == {"optimal", "paper"} and len(table) == 4
    summary = quality.summary(table)
    assert list(summary["profile"]) == ["optimal", "paper"]
    # The profile stage per leg: one time per leg each plan records.
    for objective in ("earliest", "on_time"):
        assert all(all(ms >= 0 for ms in legs) for legs in table[f"{objective}_leg_profile_ms"])
        assert sum(map(len, table[f"{objective}_leg_profile_ms"])) >= 2
        assert all(text != "-" for text in summary[f"{objective}_ms_per_leg"])
    for _, row in table.iterrows():
        assert row["earliest_ratio"] > 0.99 or math.isnan(row["earliest_ratio"])


def test_earliest_is_within_two_percent_of_the_reference_on_a_random_scenario():
    scenario = parse_scenario(random(1))
    spec = scenario.controllable()[0]
    found = reference.search(spec, [reference.nominal_mover(o) for o in scenario.uncontrolled()],
                             horizon=4 * path_of(spec).length / spec.speed,
                             desired=desired_arrival(spec))
    result = plan(scenario, objective="earliest").plan
    assert result.object(spec.name).arrival <= 1.02 * found.earliest
    assert np.isfinite(found.earliest)
