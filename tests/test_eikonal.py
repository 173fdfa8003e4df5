"""The Eikonal solvers: analytic cases, relax == fmm, scikit-fmm, errors."""

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tigrid.planning.eikonal import solve

ROOT = Path(__file__).resolve().parent.parent
SOLVERS = ("relax", "fmm")
SQUARE = (96, 96)
WIDE = (70, 131)  # not a multiple of the tile size on either axis
STG_SHAPE = (200, 300)


def random_map(shape, seed, *, blocked=0.25, varying=False):
    """Random speed map: a few forbidden rectangles plus scattered forbidden cells."""
    rng = np.random.default_rng(seed)
    n, m = shape
    speed = rng.uniform(0.5, 2.0, shape) if varying else np.ones(shape)
    for _ in range(8):
        i, j = rng.integers(0, n), rng.integers(0, m)
        speed[i:i + rng.integers(2, n // 3), j:j + rng.integers(2, m // 3)] = 0
    speed[rng.random(shape) < blocked * 0.3] = 0
    free = np.argwhere(speed > 0)
    source = tuple(int(v) for v in free[rng.integers(len(free))])
    return speed, source


def assert_same_solution(T1, T2, rtol=1e-9):
    reached = np.isfinite(T2)
    np.testing.assert_array_equal(np.isfinite(T1), reached)
    np.testing.assert_allclose(T1[reached], T2[reached], rtol=rtol, atol=0)


# -- analytic cases ----------------------------------------------------------------------


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("spacing", [(1.0, 1.0), (0.5, 1.5)])
def test_point_source_uniform_speed_is_euclidean_distance(solver, spacing):
    # First-order upwind from a point source: exact along the axes, never below the true
    # distance, and the error grows only like log(r/h) (about 0.29 h ln(r/h) measured on
    # 64..256 grids), so 0.35 h ln(r/h) (and 10 % relative) is a tight first-order bound.
    hx, hy = spacing
    src = (40, 33)
    T = solve(np.ones(SQUARE), src, spacing, solver=solver)
    i, j = np.indices(SQUARE)
    D = np.hypot((i - src[0]) * hx, (j - src[1]) * hy)
    h = max(hx, hy)
    err = T - D
    assert T[src] == 0
    np.testing.assert_allclose(T[src[0], :], D[src[0], :], rtol=1e-12)
    np.testing.assert_allclose(T[:, src[1]], D[:, src[1]], rtol=1e-12)
    assert err.min() >= -1e-12
    far = D >= 2 * h
    assert np.all(err[far] <= 0.35 * h * np.log(D[far] / h) + 1e-12)
    assert np.all(err[far] <= 0.10 * D[far])


@pytest.mark.parametrize("solver", SOLVERS)
def test_goal_line_mask_gives_planar_front(solver):
    # A whole row as source: the front is planar, the 1-D update is exact.
    speed = np.full(WIDE, 2.0)
    mask = np.zeros(WIDE, dtype=bool)
    mask[-1] = True
    T = solve(speed, mask, (0.25, 1.0), solver=solver)
    expected = (WIDE[0] - 1 - np.arange(WIDE[0]))[:, None] * 0.25 / 2.0 * np.ones(WIDE)
    np.testing.assert_allclose(T, expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("solver", SOLVERS)
def test_source_neighbours_start_at_distance_over_their_own_speed(solver):
    # Sect. 4.1: the 8 neighbours start at distance / speed. Fast neighbours keep that
    # value (Eq. 7 from the other cells cannot beat it); slow ones may be lowered by it.
    speed = np.ones(SQUARE)
    speed[9, 10] = 2.0
    speed[11, 11] = 4.0
    T = solve(speed, (10, 10), (1.0, 2.0), solver=solver)
    assert T[10, 10] == 0
    assert T[9, 10] == 0.5 and T[10, 9] == 2.0
    assert T[11, 11] == np.hypot(1.0, 2.0) / 4.0
    assert T[9, 9] == np.hypot(1.0, 2.0)


@pytest.mark.parametrize("solver", SOLVERS)
def test_unreachable_pocket_stays_inf(solver):
    speed = np.ones(WIDE)
    speed[20:40, 50:80] = 0  # a closed ring ...
    speed[22:38, 52:78] = 1  # ... around a free pocket
    T = solve(speed, (5, 5), solver=solver)
    assert np.all(np.isinf(T[20:40, 50:80]))
    assert np.all(np.isinf(T[speed == 0]))
    outside = np.ones(WIDE, dtype=bool)
    outside[20:40, 50:80] = False
    assert np.all(np.isfinite(T[outside]))


# -- relax == fmm --------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [SQUARE, WIDE])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("spacing", [(1.0, 1.0), (0.3, 1.7)])
def test_relax_matches_fmm_on_random_maps(shape, seed, spacing):
    speed, source = random_map(shape, seed, varying=seed == 2)
    T_relax, info = solve(speed, source, spacing, solver="relax", return_info=True)
    T_fmm = solve(speed, source, spacing, solver="fmm")
    assert_same_solution(T_relax, T_fmm)
    assert info["iterations"] >= 2  # the last sweep changed nothing


def test_relax_matches_fmm_with_mask_source():
    speed, _ = random_map(WIDE, 5)
    mask = np.zeros(WIDE, dtype=bool)
    mask[-1] = speed[-1] > 0
    mask[10, 10:20] = speed[10, 10:20] > 0
    assert_same_solution(solve(speed, mask, solver="relax"), solve(speed, mask, solver="fmm"))


@pytest.mark.parametrize("shape", [(1, 1), (1, 40), (37, 1), (33, 65)])
def test_degenerate_and_odd_shapes(shape):
    speed = np.ones(shape)
    src = (shape[0] // 2, shape[1] // 2)
    T_relax = solve(speed, src, solver="relax")
    assert_same_solution(T_relax, solve(speed, src, solver="fmm"))
    i, j = np.indices(shape)
    if 1 in shape:  # a line: exact
        np.testing.assert_allclose(T_relax, np.hypot(i - src[0], j - src[1]), rtol=1e-12)


def _scenario_stgs():
    from tigrid.model.geometry import desired_arrival, path_of
    from tigrid.model.scenario import load_scenario
    from tigrid.planning.stg import object_stg

    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        scenario = load_scenario(path)
        for obj in scenario.controllable():
            stg = object_stg(scenario, obj.name, n_s=STG_SHAPE[0], n_t=STG_SHAPE[1])
            goal = stg.index(path_of(obj).length, desired_arrival(obj))
            yield f"{path.stem}:{obj.name}", stg, goal


def test_relax_matches_fmm_on_every_bundled_scenario():
    cases = list(_scenario_stgs())
    assert cases, "no bundled scenarios found"
    for name, stg, goal in cases:
        speed = (~stg.forbidden).astype(float)
        goal_line = np.zeros(stg.shape, dtype=bool)
        goal_line[-1] = ~stg.forbidden[-1]
        sources = [goal_line] + ([goal] if speed[goal] > 0 else [])
        for source in sources:
            T_relax = solve(speed, source, stg.spacing, solver="relax")
            T_fmm = solve(speed, source, stg.spacing, solver="fmm")
            try:
                assert_same_solution(T_relax, T_fmm)
            except AssertionError as exc:
                raise AssertionError(f"{name}, source {type(source).__name__}: {exc}") from None


# -- determinism ---------------------------------------------------------------------------


@pytest.fixture
def parallel_dataflow(monkeypatch):
    """Force the multi-worker dataflow schedule even on the small test grids."""
    from tigrid.planning.eikonal import relax

    monkeypatch.setattr(relax, "MIN_PARALLEL_TILES", 1)


@pytest.mark.parametrize("shape", [STG_SHAPE, (520, 530)])
def test_relax_is_bitwise_repeatable_and_schedule_independent(monkeypatch, shape):
    # Every schedule relaxes each cell after its upstream and before its downstream
    # neighbours, so all of them must give the serial Gauss-Seidel sweep's exact bits.
    from tigrid.planning.eikonal import _instance, relax
    from tigrid.planning.eikonal._common import prepare

    speed, source = random_map(shape, 7, varying=True)
    problem = prepare(speed, source, (0.7, 1.1))
    inst = _instance("relax", shape)
    results = {}
    monkeypatch.setattr(relax, "MIN_PARALLEL_TILES", 1)  # the multi-worker ready queue
    for k in range(8):  # a race would show as some bit, some time
        inst.solve(problem)
        results[f"queue {k}"] = inst.result()
    monkeypatch.setattr(relax, "MIN_PARALLEL_TILES", 10**9)  # one worker, no queue
    inst.solve(problem)
    results["serial"] = inst.result()
    inst.solve(problem, dataflow=False)  # the GPU schedule: a launch per tile diagonal
    results["diagonals"] = inst.result()
    for name, T in results.items():
        np.testing.assert_array_equal(T, results["serial"], err_msg=name)



@pytest.mark.parametrize("tile", [3, 6, 32])
def test_relax_gives_the_same_bits_whatever_the_tile(monkeypatch, tile):
    # Tiles narrower than a strip of rows relaxed together, or with rows left over after
    # the strips, still relax every cell after its upstream neighbours and before its
    # downstream ones: the serial sweep's exact bits, on ragged edge tiles too (WIDE).
    from tigrid import runtime
    from tigrid.planning.eikonal import relax
    from tigrid.planning.eikonal._common import padded_cells, prepare

    runtime.ensure_init()
    speed, source = random_map(WIDE, 11, varying=True)
    problem = prepare(speed, source, (0.7, 1.1))
    cells = padded_cells(WIDE)
    cell_by_cell = relax.RelaxSolver(cells, tile=1)  # one cell a tile: plain Gauss-Seidel
    inst = relax.RelaxSolver(cells, tile=tile)
    # After every sweep, not only at the fixed point (which other visiting orders share).
    for sweeps in (1, 2, 3):
        for solver in (cell_by_cell, inst):
            with contextlib.suppress(RuntimeError):  # not converged in that many sweeps
                solver.solve(problem, max_sweeps=sweeps)
        np.testing.assert_array_equal(inst.result(), cell_by_cell.result(), err_msg=sweeps)
    sweeps = cell_by_cell.solve(problem)
    assert sweeps > 3
    assert inst.solve(problem) == sweeps
    np.testing.assert_array_equal(inst.result(), cell_by_cell.result())
    monkeypatch.setattr(relax, "MIN_PARALLEL_TILES", 1)  # the multi-worker ready queue
    assert inst.solve(problem) == sweeps
    np.testing.assert_array_equal(inst.result(), cell_by_cell.result())


_THREADS_SCRIPT = """
import hashlib, json, sys
import numpy as np
sys.path.insert(0, {root!r})
from tests.test_eikonal import random_map, STG_SHAPE
from tigrid.planning.eikonal import solve
from tigrid import runtime
speed, source = random_map(STG_SHAPE, 3, varying=True)
T = solve(speed, source, (1.0, 0.5))
print(json.dumps({{"threads": runtime.settings()["threads"],
                  "digest": hashlib.sha256(T.tobytes()).hexdigest()}}))
"""


def test_relax_result_does_not_depend_on_thread_count(parallel_dataflow):
    import hashlib

    speed, source = random_map(STG_SHAPE, 3, varying=True)
    here = hashlib.sha256(solve(speed, source, (1.0, 0.5)).tobytes()).hexdigest()
    env = dict(os.environ, TIGRID_THREADS="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT.format(root=str(ROOT))],
                         env=env, capture_output=True, text=True, check=True, timeout=120)
    other = json.loads(out.stdout.strip().splitlines()[-1])
    assert other["threads"] == 1
    assert other["digest"] == here


# -- scikit-fmm ----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_close_to_scikit_fmm(seed):
    # scikit-fmm starts from the zero level set of phi (-1 on the source, +1 elsewhere),
    # which lies half a cell from the source centre: its first values are 0.5 h (sides)
    # and about 1.77 h (diagonals) where ours are h and sqrt(2) h. Same upwind scheme
    # otherwise, and that scheme is non-expansive in the max norm (U(T + c) = U(T) + c,
    # monotone), so the two differ nowhere by more than they differ at the start:
    # max(0.5, 1.77 - sqrt(2)) h / speed = 0.5 h / speed.
    skfmm = pytest.importorskip("skfmm")
    speed, source = random_map(SQUARE, seed, blocked=0.1)
    T = solve(speed, source, (1.0, 1.0), solver="relax")
    phi = np.ones(SQUARE)
    phi[source] = -1
    ref = skfmm.travel_time(phi, np.ma.MaskedArray(speed, speed == 0), dx=1.0, order=1)
    ref = np.ma.filled(ref, np.inf)
    reached = np.isfinite(T) & np.isfinite(ref)
    assert reached.mean() > 0.5
    assert np.abs(T[reached] - ref[reached]).max() <= 0.5 / speed[speed > 0].min() + 1e-9


@pytest.mark.parametrize("solver", ["relax", "fmm"])
@pytest.mark.parametrize("spacing", [(1.0, 0.5), (0.4, 1.3)])
@pytest.mark.parametrize("seed", [3, 4])
def test_close_to_scikit_fmm_with_varying_speed_and_anisotropic_spacing(seed, spacing, solver):
    # Issue 10: the comparison above had uniform speed only. With speed in [0.5, 2] and
    # unequal spacings the same argument holds (a monotone scheme that commutes with
    # adding a constant differs nowhere by more than its start values): scikit-fmm's
    # first values lie within one cell's travel, max(h) / speed, of ours.
    skfmm = pytest.importorskip("skfmm")
    speed, source = random_map(SQUARE, seed, blocked=0.1, varying=True)
    T = solve(speed, source, spacing, solver=solver)
    phi = np.ones(SQUARE)
    phi[source] = -1
    ref = np.ma.filled(skfmm.travel_time(phi, np.ma.MaskedArray(speed, speed == 0),
                                         dx=list(spacing), order=1), np.inf)
    reached = np.isfinite(T) & np.isfinite(ref)
    assert reached.mean() > 0.5
    bound = max(spacing) / speed[speed > 0].min()
    assert np.abs(T[reached] - ref[reached]).max() <= bound + 1e-9
    # The bound is tight enough to notice the spacing read along the wrong axes.
    swapped = solve(speed, source, spacing[::-1], solver=solver)
    both = reached & np.isfinite(swapped)
    assert np.abs(swapped[both] - ref[both]).max() > bound


# -- errors --------------------------------------------------------------------------------

GOOD = np.ones((5, 6))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(speed=np.ones(5)), r"speed must be a 2-D array, got shape \(5,\)"),
        (dict(speed=np.ones((0, 4))), r"speed must have at least one cell per axis"),
        (dict(speed=np.array([["a", "b"]])), r"speed must be a real numeric array"),
        (dict(speed=np.where(np.eye(5, 6) > 0, np.nan, 1.0)),
         r"speed must be finite, got nan at \(0, 0\)"),
        (dict(speed=np.full((5, 6), np.inf)), r"speed must be finite, got inf"),
        (dict(speed=-GOOD), r"speed must be >= 0 \(0 = forbidden\), got -1.0 at \(0, 0\)"),
        # the smallest negative double: its bits lie just above -0.0's (the one-pass check)
        (dict(speed=np.where(np.eye(5, 6) > 0, -5e-324, 1.0)),
         r"speed must be >= 0 \(0 = forbidden\), got -5e-324 at \(0, 0\)"),
        (dict(speed=np.where(np.eye(5, 6) > 0, -np.inf, 1.0)), r"speed must be finite, got -inf"),
        (dict(spacing=(1.0, 0.0)), r"spacing must be finite and > 0 on both axes"),
        (dict(spacing=(1.0, -2.0)), r"spacing must be finite and > 0"),
        (dict(spacing=(1.0, np.inf)), r"spacing must be finite and > 0"),
        (dict(spacing=(1.0, 2.0, 3.0)), r"spacing must be two positive numbers"),
        (dict(spacing="ab"), r"spacing must be two positive numbers"),
        (dict(source=(5, 0)), r"source \(5, 0\) is outside the grid of shape \(5, 6\)"),
        (dict(source=(0, -1)), r"source \(0, -1\) is outside the grid"),
        (dict(source=(1.0, 2.0)), r"source must be a cell \(i, j\) of integers"),
        (dict(source=3), r"source must be a cell \(i, j\) or a boolean mask"),
        (dict(source=np.zeros((5, 5), dtype=bool)),
         r"source mask must have the shape of speed \(5, 6\), got \(5, 5\)"),
        (dict(source=np.zeros((5, 6), dtype=bool)), r"source mask selects no cell"),
        (dict(speed=np.where(np.eye(5, 6) > 0, 0.0, 1.0), source=(2, 2)),
         r"source \(2, 2\) is on a forbidden cell"),
        (dict(speed=np.where(np.eye(5, 6) > 0, 0.0, 1.0), source=np.eye(5, 6) > 0),
         r"source mask includes a forbidden cell \(speed 0\) at \(0, 0\)"),
        (dict(solver="dijkstra"), r"solver must be one of 'relax', 'fmm', got 'dijkstra'"),
        (dict(out=[[0.0] * 6] * 5), r"out must be a numpy array, got list"),
        (dict(out=np.empty((5, 5))),
         r"out must be a float64 array of shape \(5, 6\), got float64 \(5, 5\)"),
        (dict(out=np.empty((5, 6), np.float32)), r"got float32 \(5, 6\)"),
        (dict(out=np.empty((6, 5)).T), r"out must be C-contiguous and writeable"),
    ],
)
def test_invalid_arguments_raise_value_error_naming_them(kwargs, match):
    args = dict(speed=GOOD, source=(1, 1), spacing=(1.0, 1.0), solver="relax") | kwargs
    with pytest.raises(ValueError, match=match):
        solve(args.pop("speed"), args.pop("source"), args.pop("spacing"), **args)


@pytest.mark.parametrize("solver", SOLVERS)
def test_out_receives_the_arrival_times(solver):
    speed, source = random_map(WIDE, 5, varying=True)
    out = np.full(WIDE, -1.0)
    T = solve(speed, source, (0.7, 1.1), solver=solver, out=out)
    assert T is out
    np.testing.assert_array_equal(out, solve(speed, source, (0.7, 1.1), solver=solver))


@pytest.mark.parametrize("solver", SOLVERS)
def test_negative_zero_speed_is_a_forbidden_cell(solver):
    # -0.0 >= 0: valid, and forbidden like +0.0 (the one-pass check sends it to the exact one)
    speed = np.ones(SQUARE)
    speed[30:60, 20] = 0.0
    signed = speed.copy()
    signed[30:60, 20] = -0.0
    np.testing.assert_array_equal(solve(signed, (3, 4), solver=solver),
                                  solve(speed, (3, 4), solver=solver))


def test_relax_tile_is_at_most_32_cells():
    # the changed rows and columns of a tile are bits of one 32-bit mask
    from tigrid import runtime
    from tigrid.planning.eikonal.relax import RelaxSolver

    runtime.ensure_init()
    with pytest.raises(ValueError, match="tile must be between 1 and 32 cells, got 33"):
        RelaxSolver(10_000, tile=33)


def test_return_info_and_solver_enum():
    from tigrid.model.scenario import Solver

    T, info = solve(np.ones(SQUARE), (3, 4), solver=Solver.FMM, return_info=True)
    assert info["solver"] == "fmm" and info["shape"] == SQUARE
    assert info["iterations"] == SQUARE[0] * SQUARE[1] - 1  # every non-source cell popped once
    assert info["seconds"] > 0 and T.dtype == np.float64 and T.shape == SQUARE


@pytest.mark.parametrize("solver", ["relax", "fmm"])
def test_timing_the_phases_changes_nothing(solver):
    speed, source = random_map((96, 80), 3)
    out = np.empty(speed.shape)
    T, info = solve(speed, source, solver=solver, return_info=True, out=out)
    assert list(info["phases"]) == ["validate_s", "load_s", "iterate_s", "store_s"]
    assert T is out and np.array_equal(T, solve(speed, source, solver=solver))
    assert info["iterations"] == solve(speed, source, solver=solver, return_info=True)[1][
        "iterations"]


def test_each_phase_is_timed_where_it_runs(monkeypatch):
    # A solver whose load, loop and store take known times, and a validation that does:
    # each phase gets at least its own time (labels swapped, or a phase timed from the
    # wrong clock, would fail), its kernels are waited for three times, and without the
    # info asked for nothing is timed or waited for.
    import time

    import taichi as ti

    from tigrid.planning import eikonal
    from tigrid.planning.eikonal import _common

    class Timed:
        capacity, compiled = 1 << 20, set()

        def variant(self, shape):
            return shape

        def load(self, problem):
            time.sleep(0.02)

        def iterate(self):
            time.sleep(0.04)
            return 7

        def result(self, out):
            time.sleep(0.01)
            return out

    prepare = _common.prepare

    def slow_prepare(*args):
        time.sleep(0.03)
        return prepare(*args)

    syncs = []
    monkeypatch.setattr(eikonal, "_instance", lambda name, shape: Timed())
    monkeypatch.setattr(_common, "prepare", slow_prepare)
    monkeypatch.setattr(ti, "sync", lambda: syncs.append(1))
    T, info = solve(np.ones((4, 5)), (0, 0), return_info=True, out=np.empty((4, 5)))
    least = {"validate_s": 0.03, "load_s": 0.02, "iterate_s": 0.04, "store_s": 0.01}
    assert all(info["phases"][key] >= seconds for key, seconds in least.items())
    assert info["iterations"] == 7 and len(syncs) == 3
    assert info["seconds"] >= 0.07  # from the load on: the validation is not in it
    solve(np.ones((4, 5)), (0, 0), out=np.empty((4, 5)))
    assert len(syncs) == 3


def _compiled_kernels() -> int:
    """Kernels Taichi has compiled in this process (its runtime's count)."""
    from taichi.lang import impl

    return impl.get_runtime().get_num_compiled_functions()


def test_grids_of_any_shape_share_one_solver_and_give_their_own_solve(parallel_dataflow):
    # One set of fields and kernels holds every grid: a solve must not depend on the
    # larger, smaller, wider or narrower grids solved there before it (the same bits in
    # the reverse order), relax and fmm must agree, and a new shape compiles nothing once
    # its variant (loops on one thread or all; here always the ready queue) has run.
    from tigrid.planning import eikonal

    shapes = [(190, 256), (150, 250), (1030, 40), (190, 200), (151, 256), (12, 700),
              (700, 12), (1100, 33)]
    problems = [(*random_map(shape, 40 + k, varying=True), (0.7, 1.1))
                for k, shape in enumerate(shapes)] + [(np.ones((1, 1)), (0, 0), (0.7, 1.1))]
    for solver in SOLVERS:
        for shape in ((1, 1), (1030, 1)):  # the two variants
            eikonal.warm_up(shape, solver)
    inst = {solver: eikonal._cache[solver] for solver in SOLVERS}
    compiled = _compiled_kernels()
    results = {}
    for order in (problems, problems[::-1]):
        for solver in SOLVERS:
            for speed, source, spacing in order:
                assert eikonal.warm_up(speed.shape, solver) == 0.0
                T, info = solve(speed, source, spacing, solver=solver, return_info=True)
                previous = results.setdefault((solver, speed.shape), (T, info["iterations"]))
                np.testing.assert_array_equal(T, previous[0], err_msg=f"{solver} {speed.shape}")
                assert info["iterations"] == previous[1]
    assert _compiled_kernels() == compiled
    assert all(eikonal._cache[solver] is inst[solver] for solver in SOLVERS)
    for speed, _, _ in problems:
        assert_same_solution(results["relax", speed.shape][0], results["fmm", speed.shape][0])


def test_a_grid_larger_than_the_fields_grows_them(monkeypatch):
    # Larger fields compile the grown solver again (warm-up), and leave every other
    # compiled kernel, the other solver's included, compiled.
    from tigrid.planning import eikonal

    monkeypatch.setattr(eikonal, "MIN_CELLS", 0)
    eikonal.clear_cache()
    try:
        small_T = solve(*random_map(SQUARE, 1))
        solve(*random_map(SQUARE, 1), solver="fmm")
        small = eikonal._cache["relax"]
        assert small.capacity == (SQUARE[0] + 2) * (SQUARE[1] + 2)
        speed, source = random_map(STG_SHAPE, 3, varying=True)
        assert eikonal.warm_up(STG_SHAPE) > 0.0
        grown = eikonal._cache["relax"]
        assert grown is not small and grown.capacity >= 2 * small.capacity
        compiled = _compiled_kernels()
        T = solve(speed, source)
        np.testing.assert_array_equal(solve(*random_map(SQUARE, 1)), small_T)
        assert eikonal.warm_up(SQUARE, "fmm") == 0.0
        solve(*random_map(SQUARE, 1), solver="fmm")
        assert _compiled_kernels() == compiled
        assert_same_solution(T, solve(speed, source, solver="fmm"))  # (fmm grows here)
    finally:
        eikonal.clear_cache()  # the next solve allocates fields of MIN_CELLS again


def test_warm_up_many_grows_the_fields_before_it_compiles():
    # A pack larger than the fields grows them: warming the smaller fronts first would
    # compile kernels that the grown solver does not have.
    from tigrid.planning import eikonal

    eikonal.warm_up((1, 1))
    capacity = eikonal._cache["relax"].capacity
    big = (capacity // 64 + 1, 64)  # a grid alone in its pack, larger than the fields
    shapes, spacings = [(20, 20), big], [(1.0, 1.0), (0.5, 0.5)]
    try:
        assert eikonal.warm_up_many(shapes, spacings) > 0.0
        assert eikonal._cache["relax"].capacity > capacity
        assert eikonal.warm_up_many(shapes, spacings) == 0.0
    finally:
        eikonal.clear_cache()


# -- several fronts at once -------------------------------------------------------------


def _many_problems():
    """Fronts of three shapes and two spacings, point and mask sources."""
    problems = []
    for seed, shape, spacing in ((0, SQUARE, (1.0, 1.0)), (1, WIDE, (1.0, 1.0)),
                                 (2, SQUARE, (0.7, 1.1)), (3, STG_SHAPE, (1.0, 1.0)),
                                 (4, WIDE, (0.7, 1.1)), (5, SQUARE, (1.0, 1.0))):
        speed, source = random_map(shape, seed, varying=seed % 2 == 1)
        if seed == 3:  # a goal line, as the planner's distance fields have masks
            mask = np.zeros(shape, bool)
            mask[-1] = speed[-1] > 0
            source = mask
        problems.append((speed, source, spacing))
    return problems


def test_solve_many_packs_fronts_and_gives_each_its_own_solve(parallel_dataflow):
    # Fronts stacked into one field, a forbidden row between them: every value must be
    # the one its own solve gives, bit for bit (on the multi-worker schedule), and agree
    # with fast marching.
    from tigrid.planning.eikonal import pack_shapes, solve_many

    problems = _many_problems()
    packs = pack_shapes([p[0].shape for p in problems], [p[2] for p in problems])
    assert len(packs) == 2 and sorted(len(m) for m, _ in packs) == [2, 4]
    together = solve_many(problems)
    for (speed, source, spacing), T in zip(problems, together, strict=True):
        np.testing.assert_array_equal(T, solve(speed, source, spacing))
    for T, U in zip(solve_many(problems, solver="fmm"), together, strict=True):
        assert_same_solution(U, T)


def test_solve_many_splits_at_the_pack_size(monkeypatch):
    from tigrid.planning import eikonal

    problems = [p for p in _many_problems() if p[2] == (1.0, 1.0) and p[0].shape != STG_SHAPE]
    shapes, spacings = [p[0].shape for p in problems], [p[2] for p in problems]
    assert [p[0].shape for p in problems] == [SQUARE, WIDE, SQUARE]
    # SQUARE and WIDE stacked, a forbidden row between them: 96 + 1 + 70 rows of 131 cells
    monkeypatch.setattr(eikonal, "PACK_CELLS", 167 * 131 - 1)
    assert [members for members, _ in eikonal.pack_shapes(shapes, spacings)] == [[0], [1], [2]]
    monkeypatch.setattr(eikonal, "PACK_CELLS", 167 * 131)
    packs = eikonal.pack_shapes(shapes, spacings)
    assert packs == [([0, 1], (167, 131)), ([2], SQUARE)]
    for (speed, source, spacing), T in zip(problems, eikonal.solve_many(problems), strict=True):
        np.testing.assert_array_equal(T, solve(speed, source, spacing))


def test_solve_many_validates_every_problem():
    from tigrid.planning.eikonal import solve_many

    speed, source = random_map(SQUARE, 0)
    with pytest.raises(ValueError, match="outside the grid"):
        solve_many([(speed, source, 1.0), (speed, (500, 0), 1.0)])


_MANY_THREADS_SCRIPT = """
import hashlib, json, sys
sys.path.insert(0, {root!r})
from tests.test_eikonal import _many_problems
from tigrid.planning.eikonal import solve_many
from tigrid import runtime
digest = hashlib.sha256(b"".join(T.tobytes() for T in solve_many(_many_problems())))
print(json.dumps({{"threads": runtime.settings()["threads"], "digest": digest.hexdigest()}}))
"""


def test_solve_many_does_not_depend_on_thread_count(parallel_dataflow):
    import hashlib

    from tigrid.planning.eikonal import solve_many

    here = hashlib.sha256(b"".join(T.tobytes() for T in solve_many(_many_problems())))
    env = dict(os.environ, TIGRID_THREADS="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", _MANY_THREADS_SCRIPT.format(root=str(ROOT))],
                         env=env, capture_output=True, text=True, check=True, timeout=120)
    other = json.loads(out.stdout.strip().splitlines()[-1])
    assert other["threads"] == 1
    assert other["digest"] == here.hexdigest()
