"""The backward trace's stepping loop, compiled: one serial Taichi kernel (private to
:mod:`tigrid.planning.trace`, which validates, prepares and calls it).

The kernel reads ``T``, ``domain`` and ``free`` as they are and derives what the loop needs
at the cells it visits: T masked to the domain, the domain grown by one cell and cut to
the free cells, and the upwind descent direction. Every rule, comparison and tie-break is
the Python tracer's that it replaced (kept in the tests as their reference), operation for
operation, so that paths agree to the last bit:

* ``round`` is Python's (halves to even), ``math.hypot`` CPython's (squares and sums
  without loss, one correction of the root: it decides how many probes check a step of
  exactly half a cell, where ``sqrt(dx^2 + dy^2)`` is off by one unit in the last place
  one time in six);
* Taichi compiles with fast-math, which reassociates sums, divides by a reciprocal and
  cancels ``(a + b) - b``: arithmetic whose rounding matters goes through
  :func:`_opaque`, which hides a value from that algebra (an exclusive or with a zero the
  compiler cannot know), so each operation is done as written.
"""

import math

import taichi as ti

from tigrid import runtime  # noqa: F401  (silences Taichi's import banner first)
from tigrid.planning.reach import MAX_DS_CELLS, MAX_DT_CELLS
from tigrid.tolerances import COUNT, SLOPE

STEP = 0.5           # cells per trace step
PROBE = 0.25         # cells between the points that check a step's segment
INF = math.inf
_SPLIT = 134217729.0  # 2^27 + 1: Veltkamp's split of a double into two 26-bit halves
_TWO_PI = 2 * math.pi
# Lattice cells per column of the lattice step: its slopes span at most MAX_DT_CELLS over
# at most MAX_DS_CELLS (+ COUNT) cells, so at most MAX_DT_CELLS * MAX_DS_CELLS + 1 cells.
_SPAN = MAX_DT_CELLS * MAX_DS_CELLS + 2


# -- exact arithmetic under fast-math -------------------------------------------------------

@ti.func
def _opaque(v, z):
    """``v`` itself (``z`` is 0 at run time), a value the compiler's algebra cannot see into."""
    return ti.bit_cast(ti.bit_cast(v, ti.i64) ^ z, ti.f64)


@ti.func
def _square(a, z):
    """``(p, e)``: ``p = fl(a^2)`` and ``e = a^2 - p`` exactly (Veltkamp's split, Dekker's
    product; the products of halves are exact, their sums are kept in order)."""
    p = _opaque(a * a, z)
    c = _opaque(_SPLIT * a, z)
    hi = _opaque(c - _opaque(c - a, z), z)
    lo = _opaque(a - hi, z)
    e = _opaque(hi * hi - p, z)
    e = _opaque(e + 2.0 * (hi * lo), z)
    return p, _opaque(e + lo * lo, z)


@ti.func
def _fast_sum(a, b, z):
    """``(s, e)``: ``s = fl(a + b)`` and ``e = a + b - s`` exactly, for ``|a| >= |b|``."""
    s = _opaque(a + b, z)
    return s, _opaque(_opaque(a - s, z) + b, z)


@ti.func
def _hypot(a, b, z):
    """``math.hypot(a, b)`` of two finite values, to the last bit (CPython's vector_norm)."""
    a = ti.abs(a)
    b = ti.abs(b)
    top = ti.max(a, b)
    result = top  # both zero
    if top > 0.0:
        # 2^-e with top = f 2^e, f in [0.5, 1) (frexp), from the exponent bits.
        scale = ti.bit_cast((2045 - ((ti.bit_cast(top, ti.i64) >> 52) & 0x7FF)) << 52, ti.f64)
        csum = 1.0
        frac1 = 0.0
        frac2 = 0.0
        h = 0.0
        # Add a^2 and b^2 (scaled) without loss, then take the root and add -h^2 for the
        # correction (one loop, so that the exact square is compiled once).
        for i in range(3):
            if i == 2:
                h = ti.sqrt(_opaque(_opaque(csum - 1.0, z) + _opaque(frac1 + frac2, z), z))
            p, lo = _square(ti.select(i == 0, a * scale, ti.select(i == 1, b * scale, h)), z)
            if i == 2:  # -h^2: both parts negated, as rounding is symmetric
                p = -p
                lo = -lo
            csum, slo = _fast_sum(csum, p, z)
            frac1 = _opaque(frac1 + lo, z)
            frac2 = _opaque(frac2 + slo, z)
        x = _opaque(_opaque(csum - 1.0, z) + _opaque(frac1 + frac2, z), z)
        h = _opaque(h + _opaque(x / _opaque(2.0 * h, z), z), z)
        result = h / scale
    return result


@ti.func
def _round(v):
    """Python's ``round(v)``: the nearest integer, halves to the even one."""
    r = ti.floor(v)
    d = v - r
    k = ti.cast(r, ti.i32)
    if d > 0.5 or (d == 0.5 and k % 2 != 0):
        k += 1
    return k


@ti.func
def _finite(v):
    return -INF < v < INF


# -- the field at a cell --------------------------------------------------------------------

@ti.func
def _masked(T: ti.template(), domain: ti.template(), k, m):
    """T at cell (k, m), ``inf`` outside the domain."""
    value = INF
    if domain[k, m]:
        value = T[k, m]
    return value


@ti.func
def _allowed(domain: ti.template(), free: ti.template(), k, m):
    """Whether the trace may end a step in cell (k, m): free and in the domain grown by one
    cell (the lattice domain misses cells that a straight path along the cone's edge
    crosses)."""
    ok = False
    if free[k, m]:
        for c in range(9):
            i = k + c // 3 - 1
            j = m + c % 3 - 1
            if 0 <= i < domain.shape[0] and 0 <= j < domain.shape[1]:
                if domain[i, j]:
                    ok = True
    return ok


@ti.func
def _descent_along(t, lo, hi):
    """Upwind descent toward the smaller of the two neighbours ``lo`` and ``hi`` of a cell
    of arrival time ``t`` (0 where none is smaller, or ``t`` is inf)."""
    g = 0.0
    if _finite(t):
        if hi < ti.min(lo, t):
            g = t - hi
        elif lo <= hi and lo < t:
            g = lo - t
    return g


@ti.func
def _descent(T: ti.template(), domain: ti.template(), k, m):
    """The descent direction ``(gx, gy)`` at cell (k, m) of T masked to the domain."""
    t = _masked(T, domain, k, m)
    left = INF
    right = INF
    below = INF
    above = INF
    if k > 0:
        left = _masked(T, domain, k - 1, m)
    if k < T.shape[0] - 1:
        right = _masked(T, domain, k + 1, m)
    if m > 0:
        below = _masked(T, domain, k, m - 1)
    if m < T.shape[1] - 1:
        above = _masked(T, domain, k, m + 1)
    return _descent_along(t, left, right), _descent_along(t, below, above)


@ti.func
def _wrap(i, n):
    """Index ``i`` as numpy reads it (the corners of a grid one cell wide start at -1)."""
    return ti.select(i < 0, i + n, i)


@ti.func
def _corner_origin(x, y, n_s, n_t):
    """The lower-left cell of the four around (x, y), and (x, y) relative to it."""
    k0 = ti.min(ti.max(ti.floor(x, ti.i32), 0), n_s - 2)
    m0 = ti.min(ti.max(ti.floor(y, ti.i32), 0), n_t - 2)
    return k0, m0, x - k0, y - m0


@ti.func
def _corner(k0, m0, u, w, c, n_s, n_t):
    """Corner ``c`` (0-3) of the four from :func:`_corner_origin`: its cell and its
    bilinear weight."""
    dk = c & 1
    dm = c >> 1
    weight = ti.select(dk, u, 1 - u) * ti.select(dm, w, 1 - w)
    return _wrap(k0 + dk, n_s), _wrap(m0 + dm, n_t), weight


@ti.func
def _value(T: ti.template(), domain: ti.template(), x, y, z):
    """Bilinear T over the corners inside the domain (T at the nearest cell when none)."""
    n_s, n_t = T.shape[0], T.shape[1]
    k0, m0, u, w = _corner_origin(x, y, n_s, n_t)
    total = 0.0
    weights = 0.0
    for c in range(4):
        k, m, weight = _corner(k0, m0, u, w, c, n_s, n_t)
        value = _masked(T, domain, k, m)
        if _finite(value) and weight > 0:
            total = _opaque(total + _opaque(weight * value, z), z)
            weights = _opaque(weights + weight, z)
    result = 0.0
    if weights == 0.0:
        result = _masked(T, domain, ti.min(_round(x), n_s - 1), ti.min(_round(y), n_t - 1))
    else:
        result = total / weights
    return result


@ti.func
def _score(T: ti.template(), domain: ti.template(), x, y, x_end, z):
    """T at a candidate point; reaching the goal line beats every other step."""
    result = -INF
    if x < x_end - COUNT:
        result = _value(T, domain, x, y, z)
    return result


@ti.func
def _direction(T: ti.template(), domain: ti.template(), free: ti.template(), x, y, z):
    """The descent direction at (x, y), bilinear over the corners the trace may touch."""
    n_s, n_t = T.shape[0], T.shape[1]
    k0, m0, u, w = _corner_origin(x, y, n_s, n_t)
    gx = 0.0
    gy = 0.0
    for c in range(4):
        k, m, weight = _corner(k0, m0, u, w, c, n_s, n_t)
        if _allowed(domain, free, k, m):
            dx, dy = _descent(T, domain, k, m)
            gx = _opaque(gx + _opaque(weight * dx, z), z)
            gy = _opaque(gy + _opaque(weight * dy, z), z)
    return gx, gy


# -- geometry of one step -------------------------------------------------------------------

@ti.func
def _valid(domain: ti.template(), free: ti.template(), x0, y0, x1, y1, length, z):
    """Whether the step (x0, y0) -> (x1, y1) of ``length`` (its hypot) ends in an allowed
    cell and touches only free ones, probed every :data:`PROBE` cells or closer."""
    n_s, n_t = free.shape[0], free.shape[1]
    k = _round(x1)
    m = _round(y1)
    ok = False
    if 0 <= k < n_s and 0 <= m < n_t:
        ok = _allowed(domain, free, k, m)
    if ok:
        n = ti.max(1, ti.ceil(length / PROBE, ti.i32))
        for i in range(1, n + 1):
            # The divisor hidden per probe: fast-math would multiply by a reciprocal of n.
            u = i / _opaque(ti.cast(n, ti.f64), z & i)
            k = _round(x0 + _opaque(u * (x1 - x0), z))
            m = _round(y0 + _opaque(u * (y1 - y0), z))
            if not (0 <= k < n_s and 0 <= m < n_t):
                ok = False
            elif not free[k, m]:
                ok = False
            if not ok:
                break
    return ok


@ti.func
def _advance(x, y, angle, x_end, z):
    """Half a cell from (x, y) at ``angle``, shortened to end on the goal line."""
    dx = ti.cos(angle)
    dy = ti.sin(angle)
    length = STEP
    if dx > SLOPE and x + _opaque(length * dx, z) > x_end:
        length = _opaque((x_end - x) / dx, z)
    return ti.min(x + _opaque(length * dx, z), x_end), y + _opaque(length * dy, z)


@ti.func
def _remainder(d):
    """``math.remainder(d, 2 pi)`` for ``|d| < 3 pi`` (exact, as the library's is)."""
    r = d
    if d > math.pi:
        r = d - _TWO_PI
    elif d < -math.pi:
        r = d + _TWO_PI
    return r


@ti.func
def _clamp(angle, angle_min, angle_max, z):
    """``angle`` moved onto the nearer edge of the cone when outside it."""
    result = angle
    if not (angle_min <= angle <= angle_max):
        to_min = ti.abs(_remainder(_opaque(angle - angle_min, z)))
        to_max = ti.abs(_remainder(_opaque(angle - angle_max, z)))
        result = angle_max
        if to_min <= to_max:
            result = angle_min
    return result


# -- the loop -------------------------------------------------------------------------------

@ti.kernel
def trace_kernel(T: ti.types.ndarray(dtype=ti.f64, ndim=2),
                 domain: ti.types.ndarray(dtype=ti.u8, ndim=2),
                 free: ti.types.ndarray(dtype=ti.u8, ndim=2),
                 fan: ti.types.ndarray(dtype=ti.f64, ndim=1),
                 out: ti.types.ndarray(dtype=ti.f64, ndim=2),
                 slope_min: ti.f64, dt_cap: ti.f64, wait: ti.i32,
                 angle_min: ti.f64, angle_max: ti.f64, z: ti.i64) -> ti.i32:
    """Trace from (0, 0) into ``out`` (one row per point); the number of points, or -1
    where the trace stops short of the goal line.

    ``fan``: the fan's angles; ``dt_cap``: the lattice step's largest slope,
    ``min(slope_max, MAX_DT_CELLS)``; ``wait``: whether ``slope_max`` is inf (the waiting
    step); ``z``: 0 (:func:`_opaque`).
    """
    count = -1
    ti.loop_config(serialize=True)
    for _ in range(1):
        n_s, n_t = T.shape[0], T.shape[1]
        x_end = ti.cast(n_s - 1, ti.f64)
        x = 0.0
        y = 0.0
        out[0, 0] = x
        out[0, 1] = y
        points = 1
        for _step in range(out.shape[0] - 1):
            if x >= x_end - COUNT:
                count = points
                break
            here = _value(T, domain, x, y, z)
            gx, gy = _direction(T, domain, free, x, y, z)
            k0 = ti.floor(x + COUNT, ti.i32)
            k_last = ti.min(k0 + MAX_DS_CELLS, n_s - 1)
            # The candidates in the order the rules try them: the gradient step (slot 0),
            # the fan across the cone, the lattice cells (by k, then m: _SPAN slots per k)
            # and the waiting step. Within a rule the first candidate that is valid and
            # beats `best` strictly wins; a rule that found one ends the step. One slot
            # loop, so that each check is compiled once.
            lattice = 1 + fan.shape[0]
            waiting = lattice + MAX_DS_CELLS * _SPAN
            best = here
            found = False
            qx = 0.0
            qy = 0.0
            for a in range(waiting + 1):
                if a == lattice or a == waiting:
                    if found:
                        break
                    best = INF  # the lattice step and the waiting step ignore T here
                px = x
                py = y
                value = -INF
                t = 0.0
                considered = True
                if a < lattice:
                    angle = 0.0
                    if a == 0:
                        considered = gx != 0.0 or gy != 0.0
                        angle = _clamp(ti.atan2(gy, gx), angle_min, angle_max, z)
                    else:
                        angle = fan[a - 1]
                    px, py = _advance(x, y, angle, x_end, z)
                    value = _score(T, domain, px, py, x_end, z)
                elif a < waiting:
                    k = k0 + 1 + (a - lattice) // _SPAN
                    considered = k <= k_last
                    if considered:
                        dx = k - x
                        m_lo = ti.ceil(_opaque(y + slope_min * dx, z) - COUNT, ti.i32)
                        m_hi = ti.min(ti.floor(_opaque(y + dt_cap * dx, z) + COUNT, ti.i32),
                                      n_t - 1)
                        m = ti.max(m_lo, 0) + (a - lattice) % _SPAN
                        considered = m <= m_hi
                        if considered:
                            t = _masked(T, domain, k, m)
                            considered = _finite(t)
                            px = ti.cast(k, ti.f64)
                            py = ti.cast(m, ti.f64)
                else:
                    considered = wait != 0
                    py = y + STEP
                length = 0.0
                if considered:
                    length = _hypot(px - x, py - y, z)
                    if lattice <= a < waiting:
                        value = t + length  # T + distance
                if considered and value < best:
                    if _valid(domain, free, x, y, px, py, length, z):
                        found = True
                        best = value
                        qx = px
                        qy = py
                if a == 0 and found:
                    break
            if not found:
                break
            x = qx
            y = qy
            out[points, 0] = x
            out[points, 1] = y
            points += 1
        if count > 0:
            out[count - 1, 0] = x_end
    return count
