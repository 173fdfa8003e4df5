"""The pure-Python backward tracer that tigrid.planning.trace ran before its loop was
compiled, kept unchanged as the tests' independent reference (the package never imports it).

Backward tracing (Sect. 4.2): the speed path follows -grad T from the start to the goal.

Works in cell units (x along s, y along t; the STG is normalised so both have the same
length). Each step of half a cell goes along the negative upwind gradient of T with its
direction clamped into the velocity cone. Where that step would enter a forbidden cell,
leave the cone-reachable domain or fail to descend (corners, flat regions, the cone's
edge), a fan of directions across the cone is tried, and where none of those descends, the
discrete lattice step (as long as tigrid.planning.reach's) to the cell with the least
``T + distance``: the trace never moves back in s or t, never enters a forbidden cell and
always ends on the goal line when it starts inside the domain.
"""

from __future__ import annotations

import math

import numpy as np

from tigrid.planning.reach import MAX_DS_CELLS, MAX_DT_CELLS
from tigrid.tolerances import COUNT, SLOPE

_STEP = 0.5          # cells per trace step
_PROBE = 0.25        # cells between the points that check a step's segment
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
        The path in cell units, columns ``(x, y)``; None when the start is outside the domain.
    """
    if not domain[0, 0]:
        return None
    tracer = _Tracer(T, free, domain, cone)
    return tracer.run()


class _Tracer:
    def __init__(self, T, free, domain, cone):
        self.T = np.where(domain, T, np.inf)
        # The lattice domain misses cells that a straight path along the cone's edge
        # crosses (rounding); the trace may touch free cells next to the domain too.
        self.free, self.domain = free, _dilate(domain) & free
        self.n_s, self.n_t = T.shape
        self.x_end = float(self.n_s - 1)
        self.slope_min, self.slope_max = cone
        self.angle_min = math.atan(self.slope_min)
        self.angle_max = math.atan(self.slope_max) if math.isfinite(self.slope_max) else math.pi / 2
        self.gx, self.gy = _descent(self.T)
        self._values: dict[tuple[float, float], float] = {}

    def run(self) -> np.ndarray:
        x, y = 0.0, 0.0
        points = [(x, y)]
        for _ in range(8 * (self.n_s + self.n_t)):
            if x >= self.x_end - COUNT:
                break
            nxt = self._gradient_step(x, y) or self._fan_step(x, y) or self._lattice_step(x, y)
            if nxt is None:
                return None
            x, y = nxt
            points.append(nxt)
        else:
            return None
        path = np.array(points)
        path[-1, 0] = self.x_end
        return path

    # -- candidate steps -------------------------------------------------------------------

    def _gradient_step(self, x, y):
        gx, gy = self._direction(x, y)
        if gx == 0.0 and gy == 0.0:
            return None
        angle = self._clamp(math.atan2(gy, gx))
        q = self._advance(x, y, angle)
        return q if self._valid(x, y, *q) and self._score(*q) < self._value(x, y) else None

    def _fan_step(self, x, y):
        here = self._value(x, y)
        best, best_value = None, here
        for angle in np.linspace(self.angle_min, self.angle_max, _FAN):
            q = self._advance(x, y, float(angle))
            if self._valid(x, y, *q):
                value = self._score(*q)
                if value < best_value:
                    best, best_value = q, value
        return best

    def _lattice_step(self, x, y):
        best, best_cost = None, math.inf
        k0 = math.floor(x + COUNT)
        for k in range(k0 + 1, min(k0 + MAX_DS_CELLS, self.n_s - 1) + 1):
            dx = k - x
            m_lo = math.ceil(y + self.slope_min * dx - COUNT)
            m_hi = min(math.floor(y + min(self.slope_max * dx, MAX_DT_CELLS * dx) + COUNT),
                       self.n_t - 1)
            for m in range(max(m_lo, 0), m_hi + 1):
                cost = self.T[k, m] + math.hypot(dx, m - y)
                if cost < best_cost and self._valid(x, y, float(k), float(m)):
                    best, best_cost = (float(k), float(m)), cost
        if best is None and math.isinf(self.slope_max):
            q = (x, y + _STEP)
            if self._valid(x, y, *q):
                best = q
        return best

    # -- geometry of one step ----------------------------------------------------------------

    def _advance(self, x, y, angle):
        dx, dy = math.cos(angle), math.sin(angle)
        length = _STEP
        if dx > SLOPE and x + length * dx > self.x_end:
            length = (self.x_end - x) / dx
        return (min(x + length * dx, self.x_end), y + length * dy)

    def _clamp(self, angle):
        if self.angle_min <= angle <= self.angle_max:
            return angle
        to_min = abs(math.remainder(angle - self.angle_min, 2 * math.pi))
        to_max = abs(math.remainder(angle - self.angle_max, 2 * math.pi))
        return self.angle_min if to_min <= to_max else self.angle_max

    def _valid(self, x0, y0, x1, y1):
        k, m = round(x1), round(y1)
        if not (0 <= k < self.n_s and 0 <= m < self.n_t and self.domain[k, m]):
            return False
        n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / _PROBE))
        for i in range(1, n + 1):
            u = i / n
            k, m = round(x0 + u * (x1 - x0)), round(y0 + u * (y1 - y0))
            if not (m < self.n_t and self.free[k, m]):
                return False
        return True

    # -- the field ---------------------------------------------------------------------------

    def _corners(self, x, y):
        """The four cells around (x, y) and their bilinear weights, as a list."""
        k0 = min(max(math.floor(x), 0), self.n_s - 2)
        m0 = min(max(math.floor(y), 0), self.n_t - 2)
        u, w = x - k0, y - m0
        return ((k0, m0, (1 - u) * (1 - w)), (k0 + 1, m0, u * (1 - w)),
                (k0, m0 + 1, (1 - u) * w), (k0 + 1, m0 + 1, u * w))

    def _score(self, x, y):
        """T at a candidate point; reaching the goal line beats every other step."""
        return -math.inf if x >= self.x_end - COUNT else self._value(x, y)

    def _value(self, x, y):
        """Bilinear T over the corners inside the domain (inf when there are none)."""
        # A step's end is the next step's start: its value is asked for again.
        known = self._values.get((x, y))
        if known is None:
            known = self._values[(x, y)] = self._bilinear(x, y)
        return known

    def _bilinear(self, x, y):
        total = weights = 0.0
        for k, m, weight in self._corners(x, y):
            value = self.T[k, m]
            if math.isfinite(value) and weight > 0:
                total += weight * value
                weights += weight
        if weights == 0.0:
            return self.T[min(round(x), self.n_s - 1), min(round(y), self.n_t - 1)]
        return total / weights

    def _direction(self, x, y):
        gx = gy = 0.0
        for k, m, weight in self._corners(x, y):
            if self.domain[k, m]:
                gx += weight * self.gx[k, m]
                gy += weight * self.gy[k, m]
        return gx, gy


def _dilate(mask: np.ndarray) -> np.ndarray:
    """``mask`` grown by one cell in all eight directions."""
    grown = mask.copy()
    for dk in (-1, 0, 1):
        for dm in (-1, 0, 1):
            shifted = np.roll(np.roll(mask, dk, axis=0), dm, axis=1)
            if dk == 1:
                shifted[0] = False
            if dk == -1:
                shifted[-1] = False
            if dm == 1:
                shifted[:, 0] = False
            if dm == -1:
                shifted[:, -1] = False
            grown |= shifted
    return grown


def _descent(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Upwind descent direction per cell: toward the smaller neighbour on each axis."""
    out = []
    for axis in (0, 1):
        padded = np.pad(T, [(1, 1) if a == axis else (0, 0) for a in (0, 1)],
                        constant_values=np.inf)
        lo = padded[tuple(slice(0, -2) if a == axis else slice(None) for a in (0, 1))]
        hi = padded[tuple(slice(2, None) if a == axis else slice(None) for a in (0, 1))]
        with np.errstate(invalid="ignore"):
            forward = np.where(hi < np.minimum(lo, T), T - hi, 0.0)
            backward = np.where((lo <= hi) & (lo < T), T - lo, 0.0)
        g = np.where(forward > 0, forward, -backward)
        out.append(np.where(np.isfinite(g), g, 0.0))
    return out[0], out[1]
