"""The one orchestration (tigrid.pipeline.run) and the renderer's purity: a report is a
function of a Run, it never plans, verifies, builds an STG or solves."""

from __future__ import annotations

import dataclasses
import json
import sys

import pytest

import tigrid
from tigrid import pipeline
from tigrid.errors import PlanFileError
from tigrid.planning.planner import STAGES
from tigrid.report.scenario import build_report


@pytest.fixture(scope="module")
def example(scenarios_dir):
    scenario = tigrid.load_scenario(scenarios_dir / "composite_path.toml")
    return scenario, tigrid.run(scenario)


def test_a_fresh_run_holds_everything_a_report_shows(example):
    scenario, result = example
    assert result.plan.scenario == scenario.name and not result.from_file
    assert result.violations == ()
    assert [len(result.legs[s.name]) for s in scenario.controllable()] == [2]
    assert list(result.timings) == ["plan_s", "verify_s", "details_s", "agreement_s"]
    assert list(result.plan.timings) == list(STAGES)
    assert len(result.agreement) == 2 and all(r.same_finite_cells for r in result.agreement)
    assert [r.index for r in result.subtasks] == [1, 2]
    assert result.reference is None and result.differences == {}
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.plan = None


def test_a_plan_file_run_plans_afresh_only_when_asked(example, tmp_path):
    scenario, result = example
    plan_file = tmp_path / "plan.json"
    result.plan.write(plan_file)
    shown = tigrid.run(scenario, plan_file=plan_file)
    assert shown.from_file and shown.reference is not None
    assert not any(d.changed for d in shown.differences.values())
    assert shown.legs  # the fresh plan's legs, for the background
    bare = tigrid.run(scenario, plan_file=plan_file, replan=False, details=False)
    assert bare.reference is None and bare.legs == {} and bare.violations == ()
    assert "plan_s" not in bare.timings and "load_s" in bare.timings


def test_a_plan_for_another_scenario_is_refused(example, tmp_path, scenarios_dir):
    _, result = example
    plan_file = tmp_path / "plan.json"
    data = json.loads(result.plan.to_json())
    data["scenario"] = "something else"
    plan_file.write_text(json.dumps(data))
    with pytest.raises(PlanFileError, match="key 'scenario': the plan is for 'something else'"):
        pipeline.load_plan_for(plan_file, tigrid.load_scenario(
            scenarios_dir / "composite_path.toml"))


COMPUTING = ("plan", "run", "verify_plan", "check_object", "encounter", "nominal_conflicts",
             "solve", "build_stg", "object_stg", "trace", "track")


def test_the_report_renders_a_run_without_computing_one(example, tmp_path, monkeypatch):
    # Every computing function raises, wherever a tigrid module holds it (``from x import
    # f`` copies the name): the report must still be written from the Run alone.
    _, result = example

    def forbidden(*args, **kwargs):
        raise AssertionError("the renderer computed something")

    patched = 0
    for module in [m for name, m in sys.modules.items() if name.startswith("tigrid.")]:
        for name in COMPUTING:
            if callable(getattr(module, name, None)):
                monkeypatch.setattr(module, name, forbidden)
                patched += 1
    assert patched >= len(COMPUTING)
    with pytest.raises(AssertionError, match="computed"):  # the patches bite
        pipeline.run(result.scenario)
    assert build_report(result, tmp_path / "r").stat().st_size > 10_000


@pytest.mark.parametrize("source", ["paper_example2.toml", "fleet"])
def test_closest_approaches_are_the_smallest_of_every_pair(source, scenarios_dir):
    # Through the broad phase, against one encounter per pair: the same smallest
    # clearance, and the object named has it; obstacles as the verifier has them.
    from tigrid.check.verify import encounter, plan_motions
    from tigrid.model.geometry import NominalMotion
    from tigrid.model.scenario import parse_scenario
    from tigrid.study.families import fleet

    scenario = (parse_scenario(fleet(3, robots=6, obstacles=12, density="dense"))
                if source == "fleet" else tigrid.load_scenario(scenarios_dir / source))
    shown = tigrid.plan(scenario).plan
    motions = plan_motions(scenario, shown)
    assert all(isinstance(motions[o.name], NominalMotion) for o in scenario.uncontrolled())
    closest = pipeline.closest_approaches(scenario, shown)
    step = scenario.planning.sample_dt
    assert set(closest) == {o.name for o in scenario.controllable()}
    for spec in scenario.controllable():
        every = {o.name: encounter(motions[spec.name], motions[o.name], step)
                 for o in scenario.avoided_by(spec)}
        smallest = min(hit.clearance for hit in every.values())
        found = closest[spec.name]
        assert found.clearance == smallest == every[found.other].clearance
        assert found.t == every[found.other].t
