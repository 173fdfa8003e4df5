"""Scenario families: seeded, loadable, and shaped as documented."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from tigrid.cli import main
from tigrid.model.scenario import load_scenario, parse_scenario
from tigrid.study.families import FLEET_LANE_SPACING, crossing, fleet, generate, to_toml


def _lanes_crossed(scenario) -> list[int]:
    """How many robot lanes each obstacle's vertical segment spans."""
    lanes = np.array([obj.start[1] for obj in scenario.controllable()])
    counts = []
    for obj in scenario.uncontrolled():
        y0, y1 = sorted((obj.start[1], obj.path[-1].end[1]))
        counts.append(int(np.sum((lanes > y0) & (lanes < y1))))
    return counts


@pytest.mark.parametrize("density", ["dense", "sparse"])
def test_fleet_is_seeded_and_goes_through_the_loader(density):
    data = fleet(3, robots=5, obstacles=9, density=density)
    assert data == fleet(3, robots=5, obstacles=9, density=density)
    assert data != fleet(4, robots=5, obstacles=9, density=density)
    scenario = parse_scenario(tomllib.loads(to_toml(data)))
    assert scenario == parse_scenario(data)
    assert len(scenario.controllable()) == 5 and len(scenario.uncontrolled()) == 9


def test_dense_obstacles_cross_every_lane_and_sparse_ones_one_or_two():
    dense = parse_scenario(fleet(0, robots=6, obstacles=20, density="dense"))
    sparse = parse_scenario(fleet(0, robots=6, obstacles=40, density="sparse"))
    assert _lanes_crossed(dense) == [6] * 20
    crossed = _lanes_crossed(sparse)
    assert set(crossed) == {1, 2}


def test_fleet_lanes_are_parallel_and_400_long():
    scenario = parse_scenario(fleet(0, robots=4, obstacles=0))
    ys = [obj.start[1] for obj in scenario.controllable()]
    assert np.allclose(np.diff(ys), FLEET_LANE_SPACING)
    for obj in scenario.controllable():
        assert obj.path[-1].end == (400.0, obj.start[1])


def test_unknown_family_and_bad_parameters_are_value_errors():
    with pytest.raises(ValueError, match="unknown family 'ring'"):
        generate("ring", 0)
    with pytest.raises(ValueError, match="density must be one of dense, sparse"):
        fleet(0, robots=2, obstacles=2, density="medium")


def test_generate_command_writes_a_loadable_file(tmp_path, capsys):
    out = tmp_path / "fleet.toml"
    argv = ["generate", "fleet", "--robots", "3", "--obstacles", "4", "--density", "dense",
            "--seed", "7", "-o", str(out)]
    assert main(argv) == 0
    scenario = load_scenario(out)
    assert scenario.name == "fleet-dense-3x4-seed7"
    first = out.read_text()
    assert main(argv) == 0
    assert out.read_text() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fleet.toml"]


def test_generate_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "fleet.toml"
    assert main(["generate", "fleet", "--robots", "0", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "need robots >= 1" in err
    assert not out.exists()
    assert main(["generate", "fleet", "-o", str(tmp_path / "no" / "f.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_crossing_obstacles_cross_the_robot_line_near_its_nominal_time():
    for seed in range(20):
        data = crossing(seed, obstacles=3)
        assert data == crossing(seed, obstacles=3)
        scenario = parse_scenario(tomllib.loads(to_toml(data)))
        (robot,) = scenario.controllable()
        assert len(scenario.uncontrolled()) == 3
        for obj in scenario.uncontrolled():
            (x0, y0), (x1, y1) = obj.start, obj.path[-1].end
            assert np.sign(y0) != np.sign(y1)  # it crosses y = 0
            x = x0 + (x1 - x0) * y0 / (y0 - y1)
            assert 60 - 0.01 <= x <= 140 + 0.01
            t_cross = np.hypot(x - x0, y0) / obj.speed
            assert abs(t_cross - x / robot.speed) <= 1.5 + 0.01


def test_generate_count_writes_a_directory_of_seeds(tmp_path, capsys):
    out = tmp_path / "family"
    assert main(["generate", "crossing", "--count", "3", "--seed", "4", "-o", str(out)]) == 0
    names = sorted(p.name for p in out.glob("*.toml"))
    assert names == ["crossing-2-seed4.toml", "crossing-2-seed5.toml", "crossing-2-seed6.toml"]
    single = tmp_path / "one.toml"
    assert main(["generate", "crossing", "--seed", "5", "-o", str(single)]) == 0
    assert single.read_text() == (out / "crossing-2-seed5.toml").read_text()
    assert load_scenario(single).name == "crossing-2-seed5"
    assert main(["generate", "crossing", "--count", "2", "-o",
                 str(tmp_path / "missing" / "dir")]) == 2
    assert "does not exist" in capsys.readouterr().err
