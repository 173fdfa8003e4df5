"""`tigrid scale` and `tigrid bench eikonal` on the one harness: one CSV row per timed run, a
summary computed from those rows, a page; serial solvers once per size.

The study here is tiny (two sizes, one or two repeats): it checks the bookkeeping, never
the timings themselves (tests do not assert on speed).
"""

from __future__ import annotations

import csv
import math
import os
import re
import statistics
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from htmlpage import parse_html, svg_of

from tigrid import runtime
from tigrid.cli import main
from tigrid.study import bench
from tigrid.study.harness import SERIAL, Progress, build_grid, plan_cases
from tigrid.study.scaling import FLEET_PAGE_COLUMNS, RUN_COLUMNS, run_study

SIZES, THREADS, SOLVERS, REPEATS = (48, 64), (1, 2), ("relax", "fmm", "skfmm"), 2
# relax at each thread count, a serial solver once per size at one thread.
CASES_PER_SIZE = len(THREADS) + len(SERIAL)
README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("scaling")
    paths = run_study(SIZES, THREADS, SOLVERS, "random", REPEATS, out, progress=False,
                      fleet=(2, 3), fleet_processes=(1, 2))
    with open(paths["runs"], newline="") as handle:
        runs = list(csv.DictReader(handle))
    with open(paths["summary"], newline="") as handle:
        summary = list(csv.DictReader(handle))
    with open(paths["fit"], newline="") as handle:
        fit = list(csv.DictReader(handle))
    return paths, runs, summary, fit


def test_one_row_per_run_with_the_documented_columns(study):
    paths, runs, _, _ = study
    with open(paths["runs"], newline="") as handle:
        assert tuple(next(csv.reader(handle))) == RUN_COLUMNS
    assert len(runs) == len(SIZES) * CASES_PER_SIZE * REPEATS
    keys = {(r["size"], r["solver"], r["threads"], r["repeat"]) for r in runs}
    assert len(keys) == len(runs)
    assert all(r["threads"] == "1" for r in runs if r["solver"] in SERIAL)
    # iterations: an integer (sweeps or heap pops), empty for scikit-fmm.
    for r in runs:
        assert (r["iterations"] == "") if r["solver"] == "skfmm" else \
            re.fullmatch(r"[1-9]\d*", r["iterations"])
    assert all(float(r["seconds"]) > 0 and int(r["cells"]) == int(r["size"]) ** 2 for r in runs)
    # Where a tigrid solve's time went: phases within the solve's time; none for skfmm.
    for r in runs:
        phases = [r[key] for key in ("validate_s", "load_s", "iterate_s", "store_s")]
        if r["solver"] == "skfmm":
            assert phases == [""] * 4
        else:
            assert all(float(v) >= 0 for v in phases)
            assert sum(float(v) for v in phases) <= float(r["seconds"])
    # The README's column list is the CSV's.
    section = README.read_text().split("## `tigrid scale`", 1)[1].split("\n## ", 1)[0]
    documented = re.findall(r"^- `(\w+)`", section, flags=re.M)
    assert tuple(documented[:len(RUN_COLUMNS)]) == RUN_COLUMNS


def test_solvers_reach_the_same_cells_with_the_same_times(study):
    _, runs, _, _ = study
    for size in SIZES:
        rows = [r for r in runs if int(r["size"]) == size]
        assert len({r["reached"] for r in rows}) == 1
        taichi = {float(r["t_max"]) for r in rows if r["solver"] in ("relax", "fmm")}
        assert max(taichi) - min(taichi) <= 1e-9 * max(taichi)
        # scikit-fmm puts its front on the cell edge, half a cell from our source node.
        sk = [float(r["t_max"]) for r in rows if r["solver"] == "skfmm"]
        assert sk and all(abs(v - max(taichi)) < 1.0 for v in sk)


def test_summary_speedups_are_computed_from_the_rows(study):
    _, runs, summary, _ = study
    assert len(summary) == len(SIZES) * CASES_PER_SIZE

    def seconds(size, solver, threads):
        return [float(r["seconds"]) for r in runs
                if (int(r["size"]), r["solver"], int(r["threads"])) == (size, solver, threads)]

    def median(size, solver, threads):
        return statistics.median(seconds(size, solver, threads))

    for row in summary:
        size, solver, threads = int(row["size"]), row["solver"], int(row["threads"])
        mine = median(size, solver, threads)
        times = seconds(size, solver, threads)
        assert int(row["runs"]) == REPEATS
        assert float(row["median_s"]) == pytest.approx(mine, rel=1e-12)
        assert float(row["min_s"]) == pytest.approx(min(times), rel=1e-12)
        assert float(row["max_s"]) == pytest.approx(max(times), rel=1e-12)
        assert float(row["speedup_vs_fmm"]) == pytest.approx(median(size, "fmm", 1) / mine,
                                                             rel=1e-12)
        assert float(row["speedup_vs_1thread"]) == pytest.approx(
            median(size, solver, 1) / mine, rel=1e-12)
        assert float(row["efficiency"]) == pytest.approx(
            float(row["speedup_vs_1thread"]) / threads, rel=1e-12)


def test_fitted_exponent_is_least_squares_on_log_log(study):
    _, runs, _, fit = study
    assert len(fit) == len(THREADS) + len(SERIAL)
    for row in fit:
        pts = [(math.log(int(r["cells"])), math.log(float(r["seconds"]))) for r in runs
               if r["solver"] == row["solver"] and r["threads"] == row["threads"]]
        xm = sum(x for x, _ in pts) / len(pts)
        ym = sum(y for _, y in pts) / len(pts)
        slope = (sum((x - xm) * (y - ym) for x, y in pts)
                 / sum((x - xm) ** 2 for x, _ in pts))
        assert float(row["exponent"]) == pytest.approx(slope, rel=1e-9)
        assert int(row["sizes"]) == len(SIZES)


def test_page_has_plots_and_the_machine(study):
    paths, _, _, _ = study
    page = parse_html(paths["html"].read_text())
    images = page.find_all("img")
    assert len(images) == 3
    for img in images:
        assert svg_of(img).find_all("path")
    machine = {th.text(): td.text() for th, td in
               ((tr.find("th"), tr.find("td")) for tr in page.find("section", id="machine")
                .find_all("tr"))}
    for key in ("CPU", "cores (logical)", "python", "taichi", "numpy", "Taichi backend"):
        assert machine.get(key)
    assert page.find("section", id="summary").find("table")
    assert page.find("section", id="time").find("table")


def test_page_has_the_memory_floor_and_the_fleet_table(study):
    paths, _, _, _ = study
    floor = pd.read_csv(paths["floor"])
    assert list(floor["threads"]) == list(THREADS)
    # The floor is the triad's bytes at the measured time, and 24 bytes per relaxed cell.
    assert (floor["min_s"] <= floor["median_s"]).all()
    assert np.allclose(floor["gb_per_s"], 24 * floor["elements"] / floor["min_s"] / 1e9)
    assert np.allclose(floor["floor_ns_per_cell_sweep"], 24 / floor["gb_per_s"])
    assert (floor["compute_s"] > 0).all()
    page = parse_html(paths["html"].read_text())
    assert page.find("section", id="floor").find("table")
    # The time plot's only dashed lines are the floor, one per relax thread count (and
    # each one's legend sample).
    svg = svg_of(page.find("section", id="time").find("img"))
    dashed = [p for p in svg.find_all("path") if "stroke-dasharray" in (p.get("style") or "")]
    assert len(dashed) == 2 * len(THREADS)
    fleet = pd.read_csv(paths["fleet"])
    assert list(zip(fleet["density"], fleet["processes"], fleet["robots"], strict=True)) == [
        (density, k, n) for density in ("sparse", "dense") for k in (1, 2) for n in (2, 3)]
    # Each row's gain is the same fleet's total in one process over its own.
    one = fleet[fleet["processes"] == 1].set_index(["density", "robots"])["total_s"]
    for row in fleet.itertuples():
        assert row.speedup_vs_1process == pytest.approx(
            one[(row.density, row.robots)] / row.total_s)
    assert (fleet.loc[fleet["processes"] == 1, "speedup_vs_1process"] == 1).all()
    rows = page.find("section", id="fleet").find("table").find_all("tr")
    assert len(rows) == 1 + len(fleet)
    assert [th.text().strip() for th in rows[0].find_all("th")] == list(FLEET_PAGE_COLUMNS)


def test_the_floor_line_gives_the_bandwidth_and_the_compute_gains():
    from tigrid.study.harness import floor_line

    floor = pd.DataFrame({"threads": [1, 2], "elements": [8, 8], "median_s": [2.0, 1.5],
                          "min_s": [2.0, 1.5], "gb_per_s": [10.0, 13.0],
                          "floor_ns_per_cell_sweep": [2.4, 24 / 13], "compute_s": [0.8, 0.5]})
    first, compute = floor_line(floor).splitlines()
    assert "1 thread(s) 10.0 GB/s = 2.40 ns/cell/sweep" in first
    assert "2 thread(s) 13.0 GB/s = 1.85 ns/cell/sweep (1.30x 1 thread(s))" in first
    assert compute.startswith("compute reference") and compute.endswith("2 thread(s) 1.60x")
    # One thread count: nothing to compare.
    assert len(floor_line(floor.iloc[:1]).splitlines()) == 1


def test_grids_are_fixed_and_the_source_is_free():
    for grid in ("random", "paper2"):
        speed, source, spacing = build_grid(grid, 40)
        assert np.array_equal(speed, build_grid(grid, 40)[0])
        assert speed.shape == (40, 40) and source[0] == 39 and speed[source] == 1.0
        assert 0 < (speed == 0).mean() < 0.6 and spacing[0] == spacing[1] > 0


def test_progress_bar_redraws_one_line(capsys):
    bar = Progress(width=8)
    for i in range(5):
        bar(i, 4, f"case {i}")
    bar.close()
    err = capsys.readouterr().err
    assert err.count("\r") == 5 and err.endswith("\n") and "[########] 4/4" in err


@pytest.mark.parametrize("argv", [["--solvers", "relax,bogus"], ["--sizes", "64,x"],
                                  ["--threads", "0"], ["--grid", "maze"]])
def test_scale_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["scale", *argv])
    assert exc.value.code == 2


def test_cases_run_serial_solvers_once_per_size():
    cases = plan_cases(["random"], [32, 64], SOLVERS, [1, 2, 4], 3)
    assert [(c.size, c.solver, c.threads) for c in cases] == [
        (n, solver, k) for n in (32, 64) for solver, k in
        (("relax", 1), ("relax", 2), ("relax", 4), ("fmm", 1), ("skfmm", 1))]
    with pytest.raises(ValueError, match="solvers must be among"):
        plan_cases(["random"], [32], ["bogus"], [1], 1)
    with pytest.raises(ValueError, match="sizes must be integers >= 3"):
        plan_cases(["random"], [2], ["relax"], [1], 1)


def test_cases_of_one_grid_and_size_take_turns(study):
    # Round k of every case of a size comes before round k + 1 of any: the solves that
    # the ratios compare were made side by side.
    _, runs, _, _ = study
    for size in SIZES:
        rows = [r for r in runs if int(r["size"]) == size]
        assert [int(r["repeat"]) for r in rows] == sorted(int(r["repeat"]) for r in rows)
        first = [(r["solver"], r["threads"]) for r in rows if r["repeat"] == "0"]
        assert len(first) == CASES_PER_SIZE
        assert [(r["solver"], r["threads"]) for r in rows] == first * REPEATS


def test_a_worker_that_fails_says_which_case_and_why():
    from tigrid.study.harness import Case, _Worker, run_cases

    with pytest.raises(RuntimeError, match=r"worker for relax on nowhere at size 8 with 1 "
                                           r"thread\(s\) failed \(exit 1\): .*nowhere"):
        run_cases([Case("nowhere", 8, "relax", 1, 1)])
    # One that dies between two solves (the operating system's out-of-memory killer, say).
    with _Worker(Case("random", 16, "fmm", 1, 2)) as worker:
        assert worker.solve()["repeat"] == 0
        worker._proc.kill()
        worker._proc.wait()
        with pytest.raises(RuntimeError, match=r"worker for fmm on random at size 16 with 1 "
                                               r"thread\(s\) failed \(exit -9\)"):
            worker.solve()


def test_bench_eikonal_rows_and_csv(tmp_path, capsys):
    out = tmp_path / "bench.csv"
    assert main(["bench", "eikonal", "--sizes", "32", "--repeats", "2", "--grid", "random",
                 "--threads", "1,2", "--csv", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "load average (1 min) at start" in printed and "at end" in printed
    with open(out, newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == bench.COLUMNS
    assert [(r["solver"], r["threads"]) for r in rows] == [
        ("relax", "1"), ("relax", "2"), ("fmm", "1"), ("skfmm", "1")]
    by = {(r["solver"], r["threads"]): r for r in rows}
    for r in rows:
        assert int(r["repeats"]) == 2 and int(r["cells"]) == 32 * 32
        assert float(r["min_ms"]) <= float(r["median_ms"])
        assert float(r["ns_per_cell"]) == pytest.approx(float(r["median_ms"]) * 1e6 / 1024)
        assert float(r["x_vs_skfmm"]) == pytest.approx(
            float(by[("skfmm", "1")]["median_ms"]) / float(r["median_ms"]), rel=1e-9)
        assert (r["iterations"] == "") if r["solver"] == "skfmm" else \
            re.fullmatch(r"[1-9]\d*", r["iterations"])
        # relax against itself on one thread; nothing for the serial solvers.
        assert (r["x_vs_1_thread"] != "") == (r["solver"] == "relax")
        # The solver's own loop, a part of every solve (not measured inside skfmm).
        assert (r["iterate_ms"] == "") == (r["solver"] == "skfmm")
        assert r["iterate_ms"] == "" or 0 < float(r["iterate_ms"]) <= float(r["median_ms"])
        assert (r["x_iterate_vs_1_thread"] != "") == (r["solver"] == "relax")
    # Only a worker of two threads, when they take every core, pins them (one per core;
    # tests/test_runtime.py checks that it does), and the line says so.
    cores = ",".join(map(str, sorted(os.sched_getaffinity(0))[:2])) \
        if runtime._pin_wanted(2) else ""
    pinned = [r["pinned"] for r in rows]
    assert pinned in (["", "", "", ""], ["", cores, "", ""])
    assert (f"2-thread cases on cores {cores}" in printed) == bool(pinned[1])
    assert ("not pinned" in printed) == (not pinned[1])
    assert float(by[("relax", "1")]["x_vs_1_thread"]) == pytest.approx(1.0)
    assert float(by[("relax", "2")]["x_iterate_vs_1_thread"]) == pytest.approx(
        float(by[("relax", "1")]["iterate_ms"]) / float(by[("relax", "2")]["iterate_ms"]),
        rel=1e-9)
