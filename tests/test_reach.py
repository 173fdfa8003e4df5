"""Cone reachability (planning.reach) against what the lattice allows, worked out by hand.

The lattice steps (c, d) with slope d / c in [a, b] generate every integer point of the
cone a <= m / k <= b (they include its Hilbert basis), so on a free grid the cells
reachable from (0, 0) are exactly those of the cone.
"""

from fractions import Fraction
from math import gcd

import numpy as np
import pytest

from tigrid.planning.reach import MAX_DS_CELLS, MAX_DT_CELLS, backward, corridor, forward, steps

K, M = np.meshgrid(np.arange(12), np.arange(30), indexing="ij")


def _free(shape=(12, 30)):
    return np.ones(shape, dtype=bool)


@pytest.mark.parametrize("cone", [(0.5, 2.0), (1.0, 1.0), (0.25, float("inf")), (1 / 3, 3.0)])
def test_steps_are_the_coprime_slopes_inside_the_cone(cone):
    lo, hi = cone
    expected = {(c, d) for c in range(1, MAX_DS_CELLS + 1) for d in range(1, MAX_DT_CELLS + 1)
                if gcd(c, d) == 1 and Fraction(lo).limit_denominator(100) <= Fraction(d, c)
                and (hi == float("inf") or Fraction(d, c) <= Fraction(hi).limit_denominator(100))}
    assert {(s.c, s.d) for s in steps(_free(), cone)} == expected


def test_a_step_touches_the_cells_its_segment_crosses():
    (step,) = [s for s in steps(_free(), (0.5, 0.5)) if (s.c, s.d) == (2, 1)]
    # (0, 0) -> (2, 1) passes the cell corner (1, 0.5): cells (1, 0) and (1, 1) both.
    assert set(step.cells) == {(0, 0), (1, 0), (1, 1), (2, 1)}
    (diagonal,) = steps(_free(), (1.0, 1.0))
    assert set(diagonal.cells) == {(0, 0), (0, 1), (1, 0), (1, 1)}


def test_forward_on_a_free_grid_is_the_cone():
    reach = forward(_free(), (0, 0), steps(_free(), (0.5, 2.0)), wait=False)
    np.testing.assert_array_equal(reach, (K <= 2 * M) & (M <= 2 * K))


def test_forward_with_waiting_fills_up_in_time():
    reach = forward(_free(), (0, 0), steps(_free(), (0.25, float("inf"))), wait=True)
    np.testing.assert_array_equal(reach, K <= 4 * M)


def test_diagonal_only_stops_at_a_wall():
    free = _free()
    free[3, :10] = False
    reach = forward(free, (0, 0), steps(free, (1.0, 1.0)), wait=False)
    assert reach[2, 2] and not reach[3:].any()


def test_waiting_gets_past_a_wall_once_it_opens():
    # Row 3 is forbidden until t-cell 10. Every step into row 3 touches the cell of row 3
    # at or below its end half a cell earlier, so the first cell reached is (3, 11):
    # (2, 10) -> (3, 11) touches (3, 10) and (3, 11).
    free = _free()
    free[3, :10] = False
    reach = forward(free, (0, 0), steps(free, (1.0, float("inf"))), wait=True)
    assert not reach[3, :11].any() and reach[3, 11:].all()
    assert reach[2, 2:].all() and not reach[2, :2].any()


def test_forward_never_enters_a_forbidden_cell():
    rng = np.random.default_rng(8)
    free = rng.random((12, 30)) > 0.2
    free[0, 0] = True
    reach = forward(free, (0, 0), steps(free, (0.5, float("inf"))), wait=True)
    assert reach[0, 0] and not (reach & ~free).any()


def test_backward_on_a_free_grid_is_the_mirrored_cone():
    goal = np.zeros((12, 30), dtype=bool)
    goal[11, 20] = True
    viable = backward(_free(), goal, steps(_free(), (0.5, 2.0)), wait=False)
    dk, dm = 11 - K, 20 - M
    np.testing.assert_array_equal(viable, (dk <= 2 * dm) & (dm <= 2 * dk))


def test_backward_with_waiting_and_a_blocked_goal():
    goal = np.zeros((12, 30), dtype=bool)
    goal[11, 20] = True
    lattice = steps(_free(), (1.0, float("inf")))
    viable = backward(_free(), goal, lattice, wait=True)
    # Waiting allowed: every cell that is no later than the goal along the slowest diagonal.
    np.testing.assert_array_equal(viable, 20 - M >= 11 - K)
    free = _free()
    free[11, 20] = False
    assert not backward(free, goal, lattice, wait=True).any()


def test_corridor_adds_the_cells_between_domain_cells():
    free = _free((4, 4))
    lattice = steps(free, (0.5, 0.5))  # only (2, 1)
    domain = np.zeros((4, 4), dtype=bool)
    domain[0, 0] = domain[2, 1] = True
    expected = domain.copy()
    expected[1, 0] = expected[1, 1] = True
    np.testing.assert_array_equal(corridor(domain, lattice), expected)
    # A cell of the domain with no step to another domain cell adds nothing.
    lone = np.zeros((4, 4), dtype=bool)
    lone[1, 3] = True
    np.testing.assert_array_equal(corridor(lone, lattice), lone)
