"""The exact regions' distance test, compiled: one parallel Taichi kernel (private to
:mod:`tigrid.planning.stg`, which validates, prepares and calls it).

Each obstacle comes as an *entry*: the present columns it is tested in, its position at
each, its threshold and the band of rows its grown bounding box covers. A thread takes a
row of the grid and goes through the entries in obstacle order, so every cell is written
by one thread only and keeps, as the numpy version it replaced did, the smallest
``distance - threshold`` with the first obstacle winning a tie. Distances are
``sqrt(dx^2 + dy^2)``: within a unit in the last place of ``numpy.hypot``, far inside the
half-cell margins that every threshold carries.
"""

import taichi as ti

from tigrid import runtime  # noqa: F401  (silences Taichi's import banner first)


@ti.kernel
def nearest_kernel(xy: ti.types.ndarray(dtype=ti.f64, ndim=2),
                   bands: ti.types.ndarray(dtype=ti.i32, ndim=2),
                   first: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   threshold: ti.types.ndarray(dtype=ti.f64, ndim=1),
                   index: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   cols: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   xy_obstacle: ti.types.ndarray(dtype=ti.f64, ndim=2),
                   best: ti.types.ndarray(dtype=ti.f64, ndim=2),
                   owner: ti.types.ndarray(dtype=ti.i32, ndim=2)):
    """Per cell (row ``r`` of ``xy``, column ``cols[m]``): the least ``distance -
    threshold`` over the entries whose band holds ``r`` (into ``best``) and the obstacle
    index of the first entry to reach it (into ``owner``), ``-1`` where it is not below 0.

    Entry ``e`` (in obstacle order) is obstacle ``index[e]``, tested at the columns
    ``cols[first[e]:first[e + 1]]`` where it stands at ``xy_obstacle[m]``, on the rows
    ``bands[e, 0] <= r <= bands[e, 1]``. ``best`` comes in as ``inf``, ``owner`` as ``-1``.
    """
    for r in range(xy.shape[0]):
        x = xy[r, 0]
        y = xy[r, 1]
        for e in range(first.shape[0] - 1):
            if bands[e, 0] <= r and r <= bands[e, 1]:
                for m in range(first[e], first[e + 1]):
                    c = cols[m]
                    dx = x - xy_obstacle[m, 0]
                    dy = y - xy_obstacle[m, 1]
                    gap = ti.sqrt(dx * dx + dy * dy) - threshold[e]
                    if gap < best[r, c]:
                        best[r, c] = gap
                        owner[r, c] = index[e]
        for c in range(best.shape[1]):
            if not best[r, c] < 0.0:
                owner[r, c] = -1
