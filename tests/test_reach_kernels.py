"""The compiled reachability equals a plain numpy version of the same recurrences.

The reference below is the row-by-row numpy code tigrid used before the kernels (and the
Python bit rows before them); it shares nothing with them but the lattice.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tigrid.planning import reach


def _fill_up(reached, free):
    index = np.arange(reached.size)
    last_reached = np.maximum.accumulate(np.where(reached, index, -1))
    last_blocked = np.maximum.accumulate(np.where(free, -1, index))
    return free & (last_reached > last_blocked)


def _ok(free, step):
    """Whether the step from each origin cell touches only free cells."""
    n_s, n_t = free.shape
    ok = np.ones((max(n_s - step.c, 0), max(n_t - step.d, 0)), dtype=bool)
    for dx, dy in step.cells:
        ok &= free[dx:n_s - step.c + dx, dy:n_t - step.d + dy]
    return ok


def _forward(free, start, lattice, wait):
    n_s, n_t = free.shape
    out = np.zeros_like(free)
    out[start] = free[start]
    for k in range(start[0], n_s):
        if wait:
            out[k] = _fill_up(out[k], free[k])
        row = out[k]
        for step in lattice:
            if k + step.c < n_s:
                out[k + step.c, step.d:] |= row[:n_t - step.d] & _ok(free, step)[k]
    return out


def _backward(free, target, lattice, wait):
    n_s, n_t = free.shape
    viable = target & free
    for k in range(n_s - 1, -1, -1):
        for step in lattice:
            if k + step.c < n_s:
                viable[k, :n_t - step.d] |= viable[k + step.c, step.d:] & _ok(free, step)[k]
        if wait:
            viable[k] = _fill_up(viable[k][::-1], free[k][::-1])[::-1]
    return viable


def _corridor(domain, lattice, free):
    n_s, n_t = domain.shape
    out = domain.copy()
    for step in lattice:
        used = domain[:n_s - step.c, :n_t - step.d] & domain[step.c:, step.d:] & _ok(free, step)
        for dx, dy in step.cells:
            out[dx:n_s - step.c + dx, dy:n_t - step.d + dy] |= used
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(3, 40), st.integers(3, 150), st.floats(0.0, 0.4), st.integers(0, 2**32 - 1),
       st.sampled_from([(0.5, np.inf), (0.5, 2.0), (1.0, 1.0), (0.25, 4.0)]))
def test_kernels_match_the_numpy_recurrences(n_s, n_t, density, seed, cone):
    rng = np.random.default_rng(seed)
    free = rng.random((n_s, n_t)) >= density
    free[0, 0] = True
    lattice = reach.steps(free, cone)
    wait = not np.isfinite(cone[1])
    ahead = reach.forward(free, (0, 0), lattice, wait)
    assert np.array_equal(ahead, _forward(free, (0, 0), lattice, wait))
    target = np.zeros_like(free)
    target[-1, rng.integers(n_t)] = True
    target[-1] |= rng.random(n_t) < 0.1
    back = reach.backward(free, target, lattice, wait)
    assert np.array_equal(back, _backward(free, target.copy(), lattice, wait))
    domain = ahead & back
    assert np.array_equal(reach.corridor(domain, lattice), _corridor(domain, lattice, free))
