"""Regression: a source on a relaxation tile's edge must wake the tiles across that edge.

The planner's cone-reachable domains end in a thin wedge at the goal cell. With the goal
on the first row and column of a 32 x 32 tile and every other cell of that tile
forbidden, the relaxation once stopped after one sweep with only the seeds finite: no
relaxed cell had changed, so the neighbouring tiles were never marked dirty.
"""

import numpy as np
import pytest

from tigrid.planning.eikonal import solve


@pytest.mark.parametrize("solver_source", [(65, 65), (64, 64), (0, 32), (33, 63)])
def test_source_on_a_tile_edge(solver_source):
    # Every free cell of the source's 32 x 32 tile is the source or one of its seeded
    # neighbours; the front can only go on across the tile's edges.
    speed = np.ones((66, 214))
    i, j = solver_source
    i0, j0 = i // 32 * 32, j // 32 * 32
    speed[i0:i0 + 32, j0:j0 + 32] = 0.0
    block = (slice(max(i - 1, i0), i + 2), slice(max(j - 1, j0), j + 2))
    speed[block] = 1.0
    relaxed = solve(speed, solver_source, (0.5, 0.5), solver="relax")
    marched = solve(speed, solver_source, (0.5, 0.5), solver="fmm")
    reach = np.isfinite(marched)
    assert reach.sum() > 8000
    assert np.array_equal(np.isfinite(relaxed), reach)
    np.testing.assert_allclose(relaxed[reach], marched[reach], rtol=1e-9)
