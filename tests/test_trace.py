"""The backward trace (planning.trace) on arrival-time fields known in closed form.

With speed 1 and a point source, the Eikonal solution is the Euclidean distance to the
source, and -grad T points straight at it: the trace of a free grid is the straight line
from the start to the goal cell, or the cone's edge nearest to it.
"""

import math

import numpy as np
import pytest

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
