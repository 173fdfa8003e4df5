"""Paths (chains of lines and arcs, parametrised by arc length) and motions along them.

Everything is vectorised: ``s`` or ``t`` may be any array shape; positions come back with a
trailing axis of 2 (x, y).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from tigrid.model.scenario import AfterGoal, Arc, ObjectSpec, Point
from tigrid.tolerances import PARALLEL

ArrayLike = float | np.ndarray


class Route:
    """A chain of :class:`Line` / :class:`Arc` segments from ``start``, by arc length s.

    Parameters
    ----------
    start : (x, y)
        Where the first segment starts.
    segments : sequence of Line | Arc
        Each segment starts where the previous one ended; an arc's radius is
        ``|segment start - centre|``.
    """

    def __init__(self, start: Point, segments):
        self.start = (float(start[0]), float(start[1]))
        self.segments = tuple(segments)
        n = len(self.segments)
        if n == 0:
            raise ValueError("a path needs at least one segment")
        # Per-segment parameters, stacked so that position() is one gather, not a loop.
        self._p0 = np.zeros((n, 2))      # segment start point
        self._dir = np.zeros((n, 2))     # line: unit direction
        self._centre = np.zeros((n, 2))  # arc: centre
        self._radius = np.ones(n)        # arc: radius (1 for lines, never used there)
        self._angle0 = np.zeros(n)       # arc: polar angle of the start point
        self._turn = np.zeros(n)         # arc: +1 CCW, -1 CW; 0 marks a line
        lengths = np.zeros(n)
        point = self.start
        corners = [self.start]
        for i, seg in enumerate(self.segments):
            self._p0[i] = point
            end = seg.end_point(point)
            corners.append(end)
            if isinstance(seg, Arc):
                r = seg.radius(point)
                corners += [(seg.centre[0] - r, seg.centre[1] - r),
                            (seg.centre[0] + r, seg.centre[1] + r)]
                self._centre[i] = seg.centre
                self._radius[i] = r
                self._angle0[i] = math.atan2(point[1] - seg.centre[1], point[0] - seg.centre[0])
                self._turn[i] = math.copysign(1.0, seg.sweep)
                lengths[i] = r * math.radians(abs(seg.sweep))
            else:
                lengths[i] = math.dist(point, end)
                self._dir[i] = (np.asarray(end) - point) / lengths[i]
            point = end
        self.end = point
        # [x_min, y_min, x_max, y_max] around every point (an arc's whole circle: cheap).
        corners = np.array(corners, dtype=float)
        self.box = np.concatenate([corners.min(axis=0), corners.max(axis=0)])
        self._lines_only = not np.any(self._turn)
        self._single_line = self._lines_only and n == 1
        # Each line's heading, wrapped as heading() wraps every angle.
        line = np.arctan2(self._dir[:, 1], self._dir[:, 0])
        self._line_heading = np.arctan2(np.sin(line), np.cos(line))
        # A path of lines only is the polyline through these points.
        self.vertices = np.vstack([self._p0, self.end]) if self._lines_only else None
        self.segment_ends = np.cumsum(lengths)
        self._segment_starts = self.segment_ends - lengths
        self.length = float(self.segment_ends[-1])
        self.subtasks = tuple((float(self.segment_ends[i]), seg.arrive)
                              for i, seg in enumerate(self.segments) if seg.arrive is not None)

    def _locate(self, s: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Segment index and distance into that segment for each s (clipped to [0, L])."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        idx = np.minimum(np.searchsorted(self.segment_ends, s, side="left"),
                         len(self.segments) - 1)
        return idx, s - self._segment_starts[idx]

    def position(self, s: ArrayLike) -> np.ndarray:
        """Point at arc length s, shape ``s.shape + (2,)``; s is clipped to [0, L]."""
        if self._single_line:  # what the general case gives with idx = 0, u = s, faster
            s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
            return self._p0[0] + s[..., None] * self._dir[0]
        idx, u = self._locate(s)
        line = self._p0[idx] + u[..., None] * self._dir[idx]
        if self._lines_only:
            return line
        angle = self._angle0[idx] + self._turn[idx] * u / self._radius[idx]
        arc = self._centre[idx] + self._radius[idx][..., None] * np.stack(
            [np.cos(angle), np.sin(angle)], axis=-1)
        return np.where((self._turn[idx] == 0)[..., None], line, arc)

    def heading(self, s: ArrayLike) -> np.ndarray:
        """Direction of travel at arc length s, radians, shape ``s.shape``."""
        idx, u = self._locate(s)
        if self._lines_only:  # what the general case gives, taken per segment
            return self._line_heading[idx]
        line = np.arctan2(self._dir[idx, 1], self._dir[idx, 0])
        turn = self._turn[idx]
        arc = self._angle0[idx] + turn * (u / self._radius[idx] + np.pi / 2)
        angle = np.where(turn == 0, line, arc)
        return np.arctan2(np.sin(angle), np.cos(angle))  # wrap to (-pi, pi]

    def curvature(self, s: ArrayLike) -> np.ndarray:
        """|curvature| at arc length s: 1 / r on arcs, 0 on lines, shape ``s.shape``."""
        idx, _ = self._locate(s)
        return np.where(self._turn[idx] == 0, 0.0, 1.0 / self._radius[idx])

    def max_curvature(self, s_lo: ArrayLike, s_hi: ArrayLike) -> np.ndarray:
        """Largest |curvature| over each closed stretch ``[s_lo, s_hi]`` of the path."""
        s_lo, s_hi = np.broadcast_arrays(np.asarray(s_lo, float), np.asarray(s_hi, float))
        out = np.zeros(s_lo.shape)
        for i in np.flatnonzero(self._turn != 0):
            touches = (s_lo <= self.segment_ends[i]) & (s_hi >= self._segment_starts[i])
            out = np.where(touches, np.maximum(out, 1.0 / self._radius[i]), out)
        return out

    def is_straight(self) -> bool:
        """True when the whole path is one straight line (lines only, all one direction)."""
        if np.any(self._turn != 0):
            return False
        return bool(np.allclose(self._dir, self._dir[0], atol=PARALLEL))


def path_of(obj: ObjectSpec) -> Route:
    """The path of a scenario object (one :class:`Route` per start and segments: routes
    are read-only and planning asks for each object's many times)."""
    return _route(obj.start, obj.path)


@functools.lru_cache(maxsize=4096)
def _route(start: Point, segments: tuple) -> Route:
    route = Route(start, segments)
    for value in vars(route).values():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return route


def desired_arrival(obj: ObjectSpec) -> float:
    """The desired arrival at the goal (docs/formats.md).

    ``arrive`` of the last segment; else, when an earlier segment carries ``arrive``, the
    last such time plus the remaining length / speed; else start_time + length / speed.
    """
    path = path_of(obj)
    if obj.path[-1].arrive is not None:
        return obj.path[-1].arrive
    s_last, t_last = path.subtasks[-1] if path.subtasks else (0.0, obj.start_time)
    return t_last + (path.length - s_last) / obj.speed


class Motion:
    """An object moving along a path: subclasses define s(t).

    Attributes
    ----------
    t_start, t_end : float
        When the object appears, and when it reaches the end of its path.
    v_bound : float
        Upper bound of |ds/dt| over the whole motion (used for conservative STG cells).
    jump : float
        Upper bound of the jumps of s(t) (0 for a continuous motion): distance bounds
        that compare two instants must allow for it.
    """

    path: Route
    radius: float
    name: str
    t_start: float
    t_end: float
    after_goal: AfterGoal
    v_bound: float
    jump: float = 0.0

    def s(self, t: ArrayLike) -> np.ndarray:
        """Distance along the path at time t, clamped to [0, L] outside [t_start, t_end]."""
        raise NotImplementedError

    def position(self, t: ArrayLike) -> np.ndarray:
        """Position at time t, shape ``t.shape + (2,)``."""
        return self.path.position(self.s(t))

    def present(self, t: ArrayLike) -> np.ndarray:
        """Whether the object is in the scene at time t (bool array)."""
        t = np.asarray(t, dtype=float)
        if self.after_goal is AfterGoal.STAY:
            return t >= self.t_start
        return (t >= self.t_start) & (t <= self.t_end)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.name!r}, t=[{self.t_start:g}, {self.t_end:g}], "
                f"L={self.path.length:g}, {self.after_goal.value})")


class NominalMotion(Motion):
    """Constant speed from t_start until the end of the path: s = clip((t - t0) v, 0, L)."""

    def __init__(self, path: Route, radius: float, name: str, speed: float, t_start: float,
                 after_goal: AfterGoal = AfterGoal.VANISH):
        self.path, self.radius, self.name = path, float(radius), name
        self.speed = float(speed)
        self.t_start = float(t_start)
        self.t_end = self.t_start + path.length / self.speed
        self.after_goal = after_goal
        self.v_bound = self.speed

    def s(self, t: ArrayLike) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.clip((t - self.t_start) * self.speed, 0.0, self.path.length)


class PiecewiseMotion(Motion):
    """Piecewise constant jerk between knots, as in a plan file's samples.

    On ``[t[k], t[k+1])``: ``s = s[k] + v[k] tau + a[k] tau^2 / 2 + j[k] tau^3 / 6`` with
    ``tau = t - t[k]`` (``j`` None or zero: constant acceleration). Before ``t[0]`` s stays at
    ``s[0]``, after ``t[-1]`` at ``s[-1]``. Where the polynomial of one interval does not
    end at the next knot's ``s``, s(t) jumps there: :attr:`jump` is the largest such jump,
    :attr:`v_bound` the largest |v| any interval's polynomial reaches (whatever the knots'
    ``v`` claim elsewhere).
    """

    def __init__(self, path: Route, radius: float, name: str, t, s, v, a,
                 after_goal: AfterGoal = AfterGoal.VANISH, j=None):
        self.path, self.radius, self.name = path, float(radius), name
        self.t, self.s_knots, self.v, self.a = (np.asarray(x, dtype=float) for x in (t, s, v, a))
        self.j = np.zeros_like(self.t) if j is None else np.asarray(j, dtype=float)
        if not (self.t.ndim == 1 and self.t.shape == self.s_knots.shape == self.v.shape
                == self.a.shape == self.j.shape and self.t.size >= 1):
            raise ValueError("t, s, v, a (and j) must be 1-D arrays of one length >= 1")
        if np.any(np.diff(self.t) <= 0):
            raise ValueError("knot times t must be strictly increasing")
        self.t_start, self.t_end = float(self.t[0]), float(self.t[-1])
        self.after_goal = after_goal
        h = np.diff(self.t)
        self.v_bound = float(speed_bound(self.v, self.a, self.j, h))
        s_next = self.s_knots[:-1] + h * (self.v[:-1] + h * (0.5 * self.a[:-1]
                                                             + h * self.j[:-1] / 6.0))
        self.jump = float(np.max(np.abs(s_next - self.s_knots[1:]), initial=0.0))

    def s(self, t: ArrayLike) -> np.ndarray:
        t = np.clip(np.asarray(t, dtype=float), self.t_start, self.t_end)
        # At t == t_end, k is the last knot and tau = 0: s is exactly s[-1].
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 1)
        tau = t - self.t[k]
        s = self.s_knots[k] + tau * (self.v[k] + tau * (0.5 * self.a[k]
                                                        + tau * self.j[k] / 6.0))
        return np.clip(s, 0.0, self.path.length)


def speed_bound(v: np.ndarray, a: np.ndarray, j: np.ndarray, h: np.ndarray) -> float:
    """Largest |speed| of a piecewise-jerk motion, exact over every interval.

    ``v, a, j`` at the knots (length n), ``h`` the n - 1 interval lengths. Within an
    interval the speed is the quadratic ``v + a tau + j tau^2 / 2``; its extremum lies at
    an end or where ``a + j tau = 0``.
    """
    v, a, j, h = (np.asarray(x, dtype=float) for x in (v, a, j, h))
    v0, a0, j0 = v[:-1], a[:-1], j[:-1]
    ends = v0 + a0 * h + 0.5 * j0 * h**2
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(j0 != 0, -a0 / j0, 0.0)
    tau = np.clip(np.nan_to_num(tau), 0.0, h)
    inner = v0 + a0 * tau + 0.5 * j0 * tau**2
    return float(np.max(np.abs(np.concatenate([v, ends, inner]))))


def is_straight_nominal(motion: Motion) -> bool:
    """Constant speed along one straight line (what :func:`straight_lines` and
    :func:`straight_positions` take)."""
    return isinstance(motion, NominalMotion) and motion.path._single_line


def straight_positions(motions: list[NominalMotion], t: np.ndarray,
                       which: np.ndarray) -> np.ndarray:
    """Positions of :func:`is_straight_nominal` motions, shape ``(n, 2)``: sample ``k`` is
    motion ``which[k]`` at time ``t[k]``, each the value its own :meth:`Motion.position`
    gives, bit for bit."""
    p0, direction, t_start, speed, length = (column[which]
                                             for column in straight_lines(motions))
    s = np.clip((t - t_start) * speed, 0.0, length)  # NominalMotion.s
    return p0 + s[:, None] * direction  # (Route.position's clip to [0, L] keeps s as it is)


def line_tracks(lines: tuple[np.ndarray, ...], t: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """``x`` and ``y`` of the :func:`is_straight_nominal` motions whose
    :func:`straight_lines` are ``lines`` at every one of the times ``t``, each of shape
    ``(n, t.size)``: row ``k`` is what motion ``k``'s own :meth:`Motion.position` gives,
    bit for bit."""
    p0, direction, t_start, speed, length = lines
    s = np.clip((t[None, :] - t_start[:, None]) * speed[:, None], 0.0,
                length[:, None])  # NominalMotion.s
    return p0[:, :1] + s * direction[:, :1], p0[:, 1:] + s * direction[:, 1:]


def straight_lines(motions: list[NominalMotion]) -> tuple[np.ndarray, ...]:
    """Per :func:`is_straight_nominal` motion: start point and unit direction (shape
    (n, 2)), start time, speed and path length (shape (n,))."""
    return (np.array([m.path._p0[0] for m in motions]).reshape(-1, 2),
            np.array([m.path._dir[0] for m in motions]).reshape(-1, 2),
            np.array([m.t_start for m in motions], dtype=float),
            np.array([m.speed for m in motions], dtype=float),
            np.array([m.path.length for m in motions], dtype=float))


def nominal_motion(obj: ObjectSpec, after_goal: AfterGoal = AfterGoal.VANISH) -> NominalMotion:
    """The constant-speed motion of a scenario object."""
    return NominalMotion(path_of(obj), obj.radius, obj.name, obj.speed, obj.start_time,
                         after_goal)
