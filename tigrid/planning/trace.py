"""Backward tracing (Sect. 4.2): the speed path follows -grad T from the start to the goal.

Works in cell units (x along s, y along t; the STG is normalised so both have the same
length). Each step of half a cell goes along the negative upwind gradient of T with its
direction clamped into the velocity cone. Where that step would enter a forbidden cell,
leave the cone-reachable domain or fail to descend (corners, flat regions, the cone's
edge), a fan of directions across the cone is tried, and where none of those descends, the
discrete lattice step (as long as tigrid.planning.reach's) to the cell with the least
``T + distance``: the trace never moves back in s or t, never enters a forbidden cell and
always ends on the goal line when it starts inside the domain.

The stepping loop runs compiled, as one serial Taichi kernel
(:mod:`tigrid.planning._trace_kernel`) that reads the arrays as they are; this module
validates and prepares its arguments and returns the used part of its output.
"""

from __future__ import annotations

import math
import time

import numpy as np

from tigrid import runtime
from tigrid.planning.reach import MAX_DT_CELLS

_FAN = 17            # directions tried across the cone


def trace(T: np.ndarray, free: np.ndarray, domain: np.ndarray,
          cone: tuple[float, float]) -> np.ndarray | None:
    """Trace the speed path from cell (0, 0) to the last column (the goal line).

    Parameters
    ----------
    T : ndarray, shape (n_s, n_t)
        Arrival times of the front from the goal, ``inf`` outside ``domain``.
    free : ndarray of bool
        Cells the path may touch.
    domain : ndarray of bool
        Cells reachable from the start and leading to the goal within the cone.
    cone : (float, float)
        Admissible slopes dy/dx (``slope_max`` may be ``inf``: waiting allowed).

    Returns
    -------
    ndarray, shape (n, 2) or None
        The path in cell units, columns ``(x, y)``; None when the start is outside the domain
        or the trace stops short of the goal line.

    Raises
    ------
    ValueError
        Arrays of different shapes, or a cone other than ``0 <= slope_min <= slope_max``.
    """
    global _compiled
    T = np.ascontiguousarray(T, dtype=np.float64)
    if T.ndim != 2 or np.shape(free) != T.shape or np.shape(domain) != T.shape:
        raise ValueError(f"T, free and domain must be 2-D arrays of one shape, got "
                         f"{T.shape}, {np.shape(free)} and {np.shape(domain)}")
    slope_min, slope_max = cone
    if not 0 <= slope_min <= slope_max:
        raise ValueError(f"cone must be (slope_min, slope_max) with 0 <= slope_min <= "
                         f"slope_max, got {cone!r}")
    if not domain[0, 0]:
        return None
    angle_min = math.atan(slope_min)
    angle_max = math.atan(slope_max) if math.isfinite(slope_max) else math.pi / 2
    n_s, n_t = T.shape
    out = np.empty((8 * (n_s + n_t) + 1, 2))
    runtime.ensure_init()
    from tigrid.planning._trace_kernel import trace_kernel

    count = trace_kernel(T, _bytes(domain), _bytes(free),
                         np.linspace(angle_min, angle_max, _FAN), out, float(slope_min),
                         float(min(slope_max, MAX_DT_CELLS)), int(math.isinf(slope_max)),
                         angle_min, angle_max, 0)
    _compiled = True
    return out[:count].copy() if count > 0 else None


def warm_up() -> float:
    """Compile the trace kernel unless done already in this process (one kernel serves
    every grid shape); the seconds it took (0.0 when it was ready), so that callers that
    time their traces keep Taichi's JIT compilation apart."""
    if _compiled:
        return 0.0
    start = time.perf_counter()
    free = np.ones((2, 2), dtype=bool)
    trace(np.zeros((2, 2)), free, free, (1.0, 1.0))
    return time.perf_counter() - start


_compiled = False  # whether the kernel has run in this process


def _bytes(mask: np.ndarray) -> np.ndarray:
    """A bool mask as the kernel reads it: one byte per cell, C order (a view, no copy)."""
    return np.ascontiguousarray(mask, dtype=bool).view(np.uint8)
