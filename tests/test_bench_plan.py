"""``tigrid bench plan``: the fleet table and its fitted exponent (no timing asserted)."""

from __future__ import annotations

import math

import pandas as pd
import pytest
from parts_spy import spy_parts

from tigrid.cli import main
from tigrid.study.bench_plan import COLUMNS, exponent, fleet_scenario, near_pairs


def test_exponent_is_the_log_log_slope():
    table = pd.DataFrame({"robots": [8, 16, 32], "total_s": [1.0, 2.0 ** 1.5, 4.0 ** 1.5]})
    assert exponent(table) == pytest.approx(1.5)
    assert math.isnan(exponent(table.iloc[:1]))


def test_near_pairs_are_a_subset_and_lanes_never_meet():
    scenario = fleet_scenario(6, "dense")
    pairs = sum(len(scenario.avoided_by(r)) for r in scenario.controllable())
    assert pairs == 6 * 12 + 15
    near = near_pairs(scenario)
    # Robots on parallel lanes 10 apart (radius 2) are never near; obstacles may be.
    assert near <= 6 * 12


def test_bench_plan_writes_one_row_per_size(tmp_path, capsys, monkeypatch):
    parts = spy_parts(monkeypatch)
    out = tmp_path / "fleet.csv"
    assert main(["bench", "plan", "--robots", "2,3", "--density", "sparse", "--processes",
                 "2", "--csv", str(out)]) == 0
    text = capsys.readouterr().out
    assert "load average" in text and "time grows as robots^" in text
    assert "x the wall time" in text
    table = pd.read_csv(out)
    assert list(table.columns) == list(COLUMNS)
    assert list(table["robots"]) == [2, 3] and list(table["obstacles"]) == [4, 6]
    assert (table["processes"] == 2).all()
    assert parts and all(len(cut) == 2 for cut in parts)  # the fleets went to the workers
    assert (table["planned"] + table["unchanged"] + table["infeasible"] == table["robots"]).all()
    assert (table["total_s"] == table["plan_s"] + table["verify_plan_s"]).all()
    # The process's CPU time over the same plans and checks, and its ratio to the wall.
    assert (table["cpu_s"] > 0).all()
    assert table["cpu_per_wall"].to_numpy() == pytest.approx(
        (table["cpu_s"] / table["total_s"]).to_numpy())


def test_several_seeds_sum_their_fleets():
    from tigrid.study.bench_plan import bench_plan

    both = bench_plan([3], "sparse", seed=1, seeds=2).iloc[0]
    one, two = (bench_plan([3], "sparse", seed=s).iloc[0] for s in (1, 2))
    assert both["seeds"] == 2
    for key in ("pairs", "near_pairs", "planned", "unchanged", "infeasible"):
        assert both[key] == one[key] + two[key]
    assert both["planned"] + both["unchanged"] + both["infeasible"] == 2 * 3
    assert both["ms_per_robot"] == pytest.approx(1e3 * both["total_s"] / 6)
