"""The backward trace (planning.trace) on arrival-time fields known in closed form, and
the compiled trace against the pure-Python tracer it replaced (tests/reference_trace.py).

With speed 1 and a point source, the Eikonal solution is the Euclidean distance to the
source, and -grad T points straight at it: the trace of a free grid is the straight line
from the start to the goal cell, or the cone's edge nearest to it.
"""

import math
from collections import Counter

import numpy as np
import pytest
import reference_trace

from tigrid.planning import eikonal, reach
from tigrid.planning.trace import trace

N_S, N_T = 41, 81


def distance_field(goal, free=None):
    k, m = np.meshgrid(np.arange(N_S), np.arange(N_T), indexing="ij")
    T = np.hypot(k - goal[0], m - goal[1])
    return T if free is None else np.where(free, T, np.inf)


def assert_admissible(path, free, cone):
    """Starts at (0, 0), ends on the goal line, never goes back, stays in the cone and out of
    forbidden cells (checked every 1/20 cell along each step)."""
    assert tuple(path[0]) == (0.0, 0.0) and path[-1, 0] == N_S - 1
    dx, dy = np.diff(path, axis=0).T
    assert np.all(dx >= 0) and np.all(dy >= 0)
    moving = dx > 1e-12
    assert np.all(dy[moving] >= cone[0] * dx[moving] - 1e-9)
    assert np.all(dy[moving] <= cone[1] * dx[moving] + 1e-9)
    for (x0, y0), (x1, y1) in zip(path[:-1], path[1:], strict=True):
        for u in np.linspace(0.0, 1.0, 21):
            assert free[round(x0 + u * (x1 - x0)), round(y0 + u * (y1 - y0))]


@pytest.mark.parametrize("goal_t", [40, 60, 80])
def test_free_grid_traces_the_straight_line_to_the_goal(goal_t):
    cone = (0.2, 5.0)
    free = np.ones((N_S, N_T), dtype=bool)
    path = trace(distance_field((N_S - 1, goal_t)), free, free, cone)
    assert_admissible(path, free, cone)
    slope = goal_t / (N_S - 1)
    # On the line s -> t = slope s, to within a cell (T is interpolated bilinearly).
    assert np.max(np.abs(path[:, 1] - slope * path[:, 0])) < 1.0
    assert path[-1, 1] == pytest.approx(goal_t, abs=0.5)


def test_a_descent_outside_the_cone_is_followed_along_its_edge():
    # T falls along s only: -grad T asks for infinite speed. The direction is clamped onto
    # the cone's edge (slope 0.5: v_max = 2 v0), and the path is that edge line.
    cone = (0.5, math.inf)
    free = np.ones((N_S, N_T), dtype=bool)
    k, _ = np.meshgrid(np.arange(N_S), np.arange(N_T), indexing="ij")
    path = trace((N_S - 1 - k).astype(float), free, free, cone)
    assert_admissible(path, free, cone)
    np.testing.assert_allclose(path[:, 1], 0.5 * path[:, 0], atol=1e-9)


def test_the_path_goes_around_a_forbidden_block():
    cone = (0.2, math.inf)
    free = np.ones((N_S, N_T), dtype=bool)
    free[15:26, 15:30] = False  # astride the straight line to (40, 40)
    T = distance_field((N_S - 1, 40), free)
    path = trace(T, free, free, cone)
    assert_admissible(path, free, cone)
    # It passes the block either before it (below) or after it (above), never through.
    at_block = path[(path[:, 0] >= 15) & (path[:, 0] <= 25), 1]
    assert np.all((at_block < 15) | (at_block > 29))


def test_a_start_outside_the_domain_has_no_path():
    free = np.ones((N_S, N_T), dtype=bool)
    domain = free.copy()
    domain[0, 0] = False
    assert trace(distance_field((N_S - 1, 40)), free, domain, (0.2, 5.0)) is None


# -- the compiled kernel against the Python tracer it replaced ---------------------------------

def random_case(rng):
    """A leg as the planner traces it (forbidden blocks, the cone-reachable domain, the
    front from a reachable goal cell at speed 1 in it), or None when the goal line is not
    reachable. One time in four T gets noise (corners and the fallbacks), one in four it
    is rounded to whole cells (plateaus, ties); the cone is random, waiting allowed or
    not."""
    n_s, n_t = int(rng.integers(2, 50)), int(rng.integers(2, 90))
    free = np.ones((n_s, n_t), dtype=bool)
    for _ in range(int(rng.integers(0, 10))):
        k, m = int(rng.integers(1, n_s)), int(rng.integers(1, n_t))
        free[k:k + int(rng.integers(1, 12)), m:m + int(rng.integers(1, 20))] = False
    free &= rng.random((n_s, n_t)) > rng.choice([0.0, 0.03])
    free[0, 0] = True
    slope_min = float(rng.uniform(0.2, 1.5))
    slope_max = math.inf if rng.random() < 0.6 else slope_min * float(rng.uniform(1.5, 6.0))
    cone = (slope_min, slope_max)
    lattice = reach.steps(free, cone)
    wait = math.isinf(slope_max)
    ahead = reach.forward(free, (0, 0), lattice, wait)
    if not ahead[-1].any():
        return None
    goal = np.zeros_like(free)
    goal[-1, rng.choice(np.flatnonzero(ahead[-1]))] = True
    domain = reach.corridor(ahead & reach.backward(free, goal, lattice, wait), lattice)
    T = eikonal.solve(domain.astype(float), goal, solver="fmm")
    rough = rng.random()
    if rough < 1 / 4:
        T = np.maximum(T + rng.normal(0.0, 0.7, T.shape), 0.0)
    elif rough < 1 / 2:
        T = np.round(T)  # plateaus and ties between neighbours
    return T, free, domain, cone


class CountingTracer(reference_trace._Tracer):
    """The reference, counting which rule made each step."""

    used: Counter = Counter()

    def _gradient_step(self, x, y):
        return self._count("gradient", super()._gradient_step(x, y))

    def _fan_step(self, x, y):
        return self._count("fan", super()._fan_step(x, y))

    def _lattice_step(self, x, y):
        return self._count("lattice or waiting", super()._lattice_step(x, y))

    def _count(self, rule, step):
        if step is not None:
            self.used[rule] += 1
        return step


@pytest.mark.parametrize("seed", range(40))
def test_the_compiled_trace_is_the_python_tracer(seed, monkeypatch):
    # The same rules, tie-breaks and arithmetic (Python's round and hypot included): the
    # same path to the last bit, or no path for both.
    monkeypatch.setattr(reference_trace, "_Tracer", CountingTracer)
    rng = np.random.default_rng(seed)
    case = None
    while case is None:
        case = random_case(rng)
    T, free, domain, cone = case
    expected = reference_trace.trace(T, free, domain, cone)
    path = trace(T, free, domain, cone)
    if expected is None:
        assert path is None
    else:
        np.testing.assert_array_equal(path, expected)


def test_the_random_fields_take_every_rule():
    # After the comparisons above (the same process): every rule made steps in them.
    if not CountingTracer.used:
        pytest.skip("run with the comparisons")
    assert set(CountingTracer.used) == {"gradient", "fan", "lattice or waiting"}


def test_the_kernel_rounds_and_measures_as_python_does():
    # round() halves to even and math.hypot is CPython's (not sqrt(dx^2 + dy^2), which
    # differs in the last bit about one time in six): half-cell steps at every angle,
    # lattice steps from points on and near the half cells.
    rng = np.random.default_rng(7)
    angle = rng.uniform(0.0, math.pi / 2, 20000)
    start = np.round(rng.uniform(0, 400, 20000) * 2) / 2 + rng.choice([0, 0.25, 1e-12], 20000)
    dx = np.concatenate([0.5 * np.cos(angle), np.floor(start) + 3 - start, [0.0, 3.0]])
    dy = np.concatenate([0.5 * np.sin(angle), rng.integers(0, 40, 20000) - start, [0.0, 4.0]])
    values = np.concatenate([start, np.arange(-4, 5) / 2, [2.5000000000000004]])
    hypot, rounded = check_kernel_arithmetic(dx, dy, values)
    np.testing.assert_array_equal(hypot, [math.hypot(a, b) for a, b in zip(dx, dy, strict=True)])
    np.testing.assert_array_equal(rounded, [round(v) for v in values])


def check_kernel_arithmetic(dx, dy, values):
    import taichi as ti

    from tigrid import runtime
    from tigrid.planning import _trace_kernel as kernel

    runtime.ensure_init()

    @ti.kernel
    def run(dx: ti.types.ndarray(dtype=ti.f64, ndim=1), dy: ti.types.ndarray(dtype=ti.f64, ndim=1),
            values: ti.types.ndarray(dtype=ti.f64, ndim=1),
            hypot: ti.types.ndarray(dtype=ti.f64, ndim=1),
            rounded: ti.types.ndarray(dtype=ti.i32, ndim=1), zero: ti.i64):
        for i in range(dx.shape[0]):
            hypot[i] = kernel._hypot(dx[i], dy[i], zero)
        for i in range(values.shape[0]):
            rounded[i] = kernel._round(values[i])

    hypot = np.empty_like(dx)
    rounded = np.empty(len(values), dtype=np.int32)
    run(dx, dy, values, hypot, rounded, 0)  # a zero known only at run time
    return hypot, rounded


def test_bad_arguments_are_refused_before_the_kernel():
    free = np.ones((N_S, N_T), dtype=bool)
    T = distance_field((N_S - 1, 40))
    with pytest.raises(ValueError, match=r"one shape, got \(41, 81\), \(41, 80\)"):
        trace(T, free[:, 1:], free, (0.2, 5.0))
    with pytest.raises(ValueError, match="0 <= slope_min <= slope_max, got"):
        trace(T, free, free, (5.0, 0.2))
