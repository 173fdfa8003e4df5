"""The report's workspace drawing and the data its timeline slider plays.

The workspace is inline SVG written here (not matplotlib) so the page's script can move
each object's disk: world coordinates map to SVG user units one to one (y flipped), so
every disk is drawn to scale with its safety distance R as radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape

import numpy as np

from tigrid.model.geometry import Motion
from tigrid.pipeline import Closest
from tigrid.tolerances import SAME_TIME
from tigrid.units import Units

N_FRAMES = 400


@dataclass(frozen=True)
class Actor:
    """One object as the workspace shows it: path polyline, motion, colour."""

    name: str
    controllable: bool
    radius: float
    colour: str
    path_xy: np.ndarray          # (n, 2) points along the path
    motion: Motion               # the plan's motion (samples), for the timeline


@dataclass(frozen=True)
class ConflictMark:
    """A nominal conflict point: where two objects meet at their nominal speeds."""

    a: str
    b: str
    t: float
    x: float
    y: float


class _World:
    """World (x, y) -> SVG (X, Y) with X = x - xmin, Y = ymax - y."""

    def __init__(self, actors: list[Actor]):
        pts = np.vstack([a.path_xy for a in actors])
        pad = max(a.radius for a in actors)
        lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
        extra = 0.04 * float(max(hi - lo))
        self.xmin, self.ymin = lo - extra
        self.xmax, self.ymax = hi + extra
        self.width = float(self.xmax - self.xmin)
        self.height = float(self.ymax - self.ymin)
        self.unit = max(self.width, self.height) / 100.0   # 1% of the picture

    def xy(self, x, y) -> tuple[float, float]:
        return float(x - self.xmin), float(self.ymax - y)


def _f(v: float) -> str:
    text = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


class _Labels:
    """Places text labels near their anchors without overlapping the ones placed before.

    Box sizes are estimated from the font size (0.6 em per character), which is enough
    to keep labels apart; a label pushed away from its anchor gets a leader line.
    """

    def __init__(self, unit: float, width: float, height: float):
        self.u, self.width, self.height = unit, width, height
        self.boxes: list[tuple[float, float, float, float]] = []

    def reserve(self, x: float, y: float, text: str, size: float, anchor: str = "start"):
        w = 0.6 * size * len(text)
        x0 = x - w if anchor == "end" else x
        self.boxes.append((x0, y - size, x0 + w, y + 0.25 * size))

    def place(self, X: float, Y: float, text: str, size: float) -> tuple[float, float, bool]:
        """(x, y) of the text's baseline start, and whether it moved off its first place."""
        w, h, u = 0.6 * size * len(text), 1.25 * size, self.u
        best, best_overlap = None, math.inf
        for ring in (1.0, 2.0, 3.2, 4.6, 6.2):
            for dx, dy in ((1, 1), (1, -1), (-1, 1), (-1, -1), (0, 1.4), (0, -1.4),
                           (1.4, 0), (-1.4, 0)):
                x0 = X + (2 * u * ring if dx > 0 else -w - 2 * u * ring if dx < 0 else -w / 2)
                y1 = Y + dy * 2.5 * u * ring + (h if dy > 0 else 0)
                box = (x0, y1 - h, x0 + w, y1)
                if box[0] < 0 or box[2] > self.width or box[1] < 0 or box[3] > self.height:
                    continue
                overlap = sum(_area(box, other) for other in self.boxes)
                if overlap < best_overlap:
                    best, best_overlap = box, overlap
                if overlap == 0:
                    break
            if best_overlap == 0:
                break
        if best is None:
            best = (X + 2 * u, Y, X + 2 * u + w, Y + h)
        self.boxes.append(best)
        moved = math.hypot((best[0] + best[2]) / 2 - X, (best[1] + best[3]) / 2 - Y) > 6 * u
        return best[0], best[3] - 0.25 * size, moved


def _area(a, b) -> float:
    dx = min(a[2], b[2]) - max(a[0], b[0])
    dy = min(a[3], b[3]) - max(a[1], b[1])
    return dx * dy if dx > 0 and dy > 0 else 0.0


def workspace_svg(actors: list[Actor], conflicts: list[ConflictMark],
                  closest: list[Closest], units: Units) -> str:
    """Inline SVG of the workspace: paths, disks to scale, starts, goals, nominal conflict
    points and each controllable object's point of minimum clearance in the plan.

    Each object's moving disk is ``<circle class="mover" id="mover-<i>">`` (``i`` its
    index in ``actors``), placed at its start; the timeline script moves it.
    """
    w = _World(actors)
    u = w.unit
    labels = _Labels(u, w.width, w.height)
    length = escape(units.length)
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" id="workspace" class="workspace" '
           f'viewBox="0 0 {_f(w.width)} {_f(w.height)}" role="img" '
           f'aria-label="workspace: paths, disks to scale, starts, goals, conflict points">',
           f'<rect x="0" y="0" width="{_f(w.width)}" height="{_f(w.height)}" fill="#fbfbfb" '
           f'stroke="#999" stroke-width="{_f(0.2 * u)}"/>']
    # Frame ticks in world units, so distances can be read off the picture.
    for x in _ticks(w.xmin, w.xmax):
        X, _ = w.xy(x, 0)
        if X > w.width - 9 * u:
            continue  # the axis label's place
        out.append(f'<text x="{_f(X)}" y="{_f(w.height - 0.6 * u)}" font-size="{_f(2 * u)}" '
                   f'fill="#888" text-anchor="middle">{_f(x)}</text>')
    for y in _ticks(w.ymin, w.ymax):
        _, Y = w.xy(0, y)
        if Y < 5 * u:
            continue  # the axis label's place
        out.append(f'<text x="{_f(0.6 * u)}" y="{_f(Y)}" font-size="{_f(2 * u)}" '
                   f'fill="#888">{_f(y)}</text>')
    out.append(f'<text class="axis-label" x="{_f(w.width - 0.8 * u)}" '
               f'y="{_f(w.height - 0.6 * u)}" font-size="{_f(2 * u)}" fill="#666" '
               f'text-anchor="end">x [{length}]</text>')
    out.append(f'<text class="axis-label" x="{_f(0.6 * u)}" y="{_f(2.4 * u)}" '
               f'font-size="{_f(2 * u)}" fill="#666">y [{length}]</text>')
    labels.reserve(w.width - 0.8 * u, w.height - 0.6 * u, f"x [{units.length}]", 2 * u, "end")
    labels.reserve(0.6 * u, 2.4 * u, f"y [{units.length}]", 2 * u)
    for a in actors:
        pts = " ".join("{},{}".format(*map(_f, w.xy(x, y))) for x, y in a.path_xy)
        dash = "" if a.controllable else f' stroke-dasharray="{_f(1.5 * u)},{_f(u)}"'
        out.append(f'<polyline class="path" data-object="{escape(a.name)}" points="{pts}" '
                   f'fill="none" stroke="{a.colour}" stroke-width="{_f(0.5 * u)}"{dash}/>')
        (sx, sy), (gx, gy) = w.xy(*a.path_xy[0]), w.xy(*a.path_xy[-1])
        r = _f(a.radius)
        out.append(f'<circle class="start-disk" cx="{_f(sx)}" cy="{_f(sy)}" r="{r}" '
                   f'fill="none" stroke="{a.colour}" stroke-opacity="0.5" '
                   f'stroke-width="{_f(0.25 * u)}" stroke-dasharray="{_f(0.8 * u)}"/>')
        out.append(f'<rect class="start" x="{_f(sx - u)}" y="{_f(sy - u)}" width="{_f(2 * u)}" '
                   f'height="{_f(2 * u)}" fill="{a.colour}"><title>start of {escape(a.name)}'
                   f'</title></rect>')
        out.append(f'<circle class="goal-disk" cx="{_f(gx)}" cy="{_f(gy)}" r="{r}" '
                   f'fill="none" stroke="{a.colour}" stroke-opacity="0.5" '
                   f'stroke-width="{_f(0.25 * u)}"/>')
        out.append(f'<path class="goal" d="M{_f(gx - 1.4 * u)},{_f(gy - 1.4 * u)} '
                   f'l{_f(2.8 * u)},{_f(2.8 * u)} m0,{_f(-2.8 * u)} l{_f(-2.8 * u)},{_f(2.8 * u)}" '
                   f'stroke="{a.colour}" stroke-width="{_f(0.6 * u)}"><title>goal of '
                   f'{escape(a.name)}</title></path>')
        # Names sit beside the start, on the side with room for them.
        right = sx > 0.6 * w.width
        lx, anchor = (sx - 1.5 * u, "end") if right else (sx + 1.5 * u, "start")
        ly = sy + 4 * u if sy < 5 * u else sy - 1.5 * u
        out.append(f'<text x="{_f(lx)}" y="{_f(ly)}" font-size="{_f(2.6 * u)}" '
                   f'text-anchor="{anchor}" fill="{a.colour}">{escape(a.name)}</text>')
        labels.reserve(lx, ly, a.name, 2.6 * u, anchor)
    for c in conflicts:
        X, Y = w.xy(c.x, c.y)
        text = f"t = {c.t:.1f} s"
        lx, ly, moved = labels.place(X, Y, text, 2.2 * u)
        leader = (f'<line x1="{_f(X)}" y1="{_f(Y)}" x2="{_f(lx)}" y2="{_f(ly - 0.7 * u)}" '
                  f'stroke="#000" stroke-width="{_f(0.15 * u)}"/>') if moved else ""
        out.append(f'<g class="conflict"><title>nominal conflict: {escape(c.a)} and '
                   f'{escape(c.b)} at t = {c.t:.2f} s, ({c.x:.1f}, {c.y:.1f})</title>'
                   f'<circle cx="{_f(X)}" cy="{_f(Y)}" r="{_f(1.6 * u)}" fill="none" '
                   f'stroke="#000" stroke-width="{_f(0.5 * u)}"/>{leader}'
                   f'<text class="conflict-label" x="{_f(lx)}" y="{_f(ly)}" '
                   f'font-size="{_f(2.2 * u)}" fill="#000">{text}</text></g>')
    for c in closest:
        colour = next(a.colour for a in actors if a.name == c.object)
        (X, Y), (OX, OY) = w.xy(c.x, c.y), w.xy(c.other_x, c.other_y)
        text = (f"{c.object} min {c.clearance:.2f} {units.length} ({c.other}, {c.t:.1f} s)"
                .replace("-", "−"))
        lx, ly, moved = labels.place(X, Y, text, 2 * u)
        leader = (f'<line x1="{_f(X)}" y1="{_f(Y)}" x2="{_f(lx)}" y2="{_f(ly - 0.7 * u)}" '
                  f'stroke="{colour}" stroke-width="{_f(0.15 * u)}"/>') if moved else ""
        d = 1.3 * u
        out.append(f'<g class="min-clearance" data-object="{escape(c.object)}">'
                   f'<title>{escape(c.object)}: minimum clearance {c.clearance:.3f} {length} '
                   f'to {escape(c.other)} at t = {c.t:.2f} s, ({c.x:.1f}, {c.y:.1f})</title>'
                   f'<line x1="{_f(X)}" y1="{_f(Y)}" x2="{_f(OX)}" y2="{_f(OY)}" '
                   f'stroke="{colour}" stroke-width="{_f(0.3 * u)}" '
                   f'stroke-dasharray="{_f(0.6 * u)}"/>'
                   f'<path d="M{_f(X)},{_f(Y - d)} L{_f(X + d)},{_f(Y)} L{_f(X)},{_f(Y + d)} '
                   f'L{_f(X - d)},{_f(Y)} z" fill="{colour}" stroke="#000" '
                   f'stroke-width="{_f(0.2 * u)}"/>{leader}'
                   f'<text x="{_f(lx)}" y="{_f(ly)}" font-size="{_f(2 * u)}" '
                   f'fill="{colour}">{escape(text)}</text></g>')
    for i, a in enumerate(actors):
        X, Y = w.xy(*a.path_xy[0])
        out.append(f'<circle class="mover" id="mover-{i}" data-object="{escape(a.name)}" '
                   f'cx="{_f(X)}" cy="{_f(Y)}" r="{_f(a.radius)}" fill="{a.colour}" '
                   f'fill-opacity="0.35" stroke="{a.colour}" stroke-width="{_f(0.4 * u)}">'
                   f'<title>{escape(a.name)} (R = {a.radius:g})</title></circle>')
    out.append("</svg>")
    return "\n".join(out)


def _ticks(lo: float, hi: float) -> np.ndarray:
    """Round tick values inside (lo, hi), about 4 to 6 of them, none at the very edge."""
    span = hi - lo
    step = 10.0 ** np.floor(np.log10(span / 4))
    step *= next(m for m in (1, 2, 5, 10) if span / (step * m) <= 6)
    ticks = np.arange(np.ceil(lo / step) * step, hi, step)
    return ticks[(ticks - lo > 0.04 * span) & (hi - ticks > 0.04 * span)]


def frame_times(actors: list[Actor], n: int = N_FRAMES) -> np.ndarray:
    """``n`` frame times from the first appearance to the last arrival."""
    t0 = min(a.motion.t_start for a in actors)
    t1 = max(a.motion.t_end for a in actors)
    return np.linspace(t0, max(t1, t0 + SAME_TIME), n)


def timeline_data(actors: list[Actor], frames: np.ndarray, markers: list[dict]) -> dict:
    """The JSON the slider plays: per frame and object the SVG position and presence.

    ``markers``: one dict per STG panel, ``{"id", "object" (index), "map"}`` with the
    panel's :class:`~tigrid.report.figures.AxesMap` as a dict; each frame carries the
    object's s so the marker sits at (t, s) on that STG.
    """
    w = _World(actors)
    objs = []
    for i, a in enumerate(actors):
        pos = a.motion.position(frames)
        X, Y = pos[:, 0] - w.xmin, w.ymax - pos[:, 1]
        objs.append({"id": f"mover-{i}", "name": a.name,
                     "x": np.round(X, 3).tolist(), "y": np.round(Y, 3).tolist(),
                     "s": np.round(a.motion.s(frames), 4).tolist(),
                     "present": a.motion.present(frames).astype(int).tolist()})
    return {"t": np.round(frames, 4).tolist(), "objects": objs, "markers": markers}
