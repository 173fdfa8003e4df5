"""Figures for the report and the scaling page.

matplotlib is used object-oriented on the Agg canvas (no pyplot, so nothing global is
switched and nothing is left open); every figure leaves as an SVG ``data:`` URI, so a page
that shows it travels as one file. Time runs along x and distance along the path along y,
so on an STG a speed is a slope ds/dt.
"""

from __future__ import annotations

import base64
import io
import math
import textwrap
from dataclasses import dataclass
from typing import TYPE_CHECKING

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator, ScalarFormatter

from tigrid.units import Units

if TYPE_CHECKING:
    from tigrid.model.plan import Samples
    from tigrid.pipeline import Closest
    from tigrid.planning.stg import STG

# A fixed salt and no date make the SVG text depend on the data alone.
_RC = {"svg.hashsalt": "tigrid", "svg.fonttype": "path", "font.size": 9}
_DPI = 72  # the SVG backend writes points; at 72 dpi display pixels are SVG user units
_WIDTH = 14.0  # inches: the page's 1008 px text width at 72 dpi, so text is never scaled down
# A fleet's figures name at most this many other objects each (the legend of a 128-robot
# fleet's STG would list 256 regions, and its clearance figure draw 383 curves); the rest
# are drawn unnamed: their regions in their colours, their clearances as one lower envelope.
NAMED = 8
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
           "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def colour(i: int) -> str:
    """The i-th colour of the report's palette (objects keep one colour everywhere)."""
    return COLOURS[i % len(COLOURS)]


def new_figure(width: float, height: float) -> Figure:
    """A figure of ``width`` x ``height`` inches on the Agg canvas."""
    fig = Figure(figsize=(width, height), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def to_data_uri(fig: Figure) -> str:
    """Render ``fig`` as SVG and return it as a base64 ``data:`` URI; the figure is cleared."""
    buf = io.BytesIO()
    with matplotlib.rc_context(_RC):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    fig.clear()
    return "data:image/svg+xml;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


@dataclass(frozen=True)
class AxesMap:
    """Affine map from data (t, s) to the SVG user units of a rendered figure.

    ``x = x0 + kx * t``, ``y = y0 + ky * s`` in a viewBox of ``width`` x ``height``; the
    page's script uses it to move a marker drawn over the figure.
    """

    width: float
    height: float
    x0: float
    kx: float
    y0: float
    ky: float
    t_range: tuple[float, float]
    s_range: tuple[float, float]

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "x0": self.x0, "kx": self.kx,
                "y0": self.y0, "ky": self.ky, "t_range": list(self.t_range),
                "s_range": list(self.s_range)}


def _axes_map(fig: Figure, ax) -> AxesMap:
    # After the layout (tight_layout) the transforms are final: no draw is needed (one
    # Agg draw was a quarter of an STG figure's time).
    height = fig.get_figheight() * _DPI
    (px0, py0), (px1, py1) = ax.transData.transform([(0.0, 0.0), (1.0, 1.0)])
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    # Display y grows upwards from the bottom, SVG y downwards from the top.
    return AxesMap(width=fig.get_figwidth() * _DPI, height=height, x0=px0, kx=px1 - px0,
                   y0=height - py0, ky=-(py1 - py0), t_range=(min(xlim), max(xlim)),
                   s_range=(min(ylim), max(ylim)))


# The velocity limits keep one style on every figure: v_max dashed green, v_min dash-dotted
# purple, so the two cone edges never read as one.
_V_MAX_STYLE = {"color": "tab:green", "ls": "--", "lw": 1.0}
_V_MIN_STYLE = {"color": "tab:purple", "ls": "-.", "lw": 1.2}
_SUBTASK_STYLE = {"color": "0.45", "ls": (0, (1, 2)), "lw": 0.9}


class _Ticks(ScalarFormatter):
    """Matplotlib's tick labels, without a negative zero ("−0" from a tick a rounding
    error below 0)."""

    def __call__(self, x, pos=None):
        label = super().__call__(x, pos)
        bare = label.lstrip("−-")
        try:
            zero = float(bare.replace("−", "-")) == 0
        except ValueError:
            zero = False
        return bare if zero else label


def _signed(value: float) -> str:
    """Two decimals with a real minus sign."""
    return f"{value:.2f}".replace("-", "−")


def _tidy(ax) -> None:
    """Tick labels without a negative zero on both axes."""
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(_Ticks())


def _legend(ax, handles=(), **kwargs) -> None:
    """A legend of what the axes draw: labelled artists with data, then ``handles``."""
    drawn, labels = ax.get_legend_handles_labels()
    kept = [h for h, label in zip(drawn, labels, strict=True) if not label.startswith("_")]
    if kept or handles:
        ax.legend(handles=kept + list(handles), **kwargs)


@dataclass
class StgView:
    """Everything drawn on one STG panel (real units: s in length units, t in seconds).

    ``stg``: a tigrid STG; ``T``: arrival-time field (same shape, normalised units) or
    None; ``traced``: the gradient-traced speed path, (n, 2) columns (s, t), or None;
    ``planned``: the planned (t, s) samples; ``start``: (t, s) where the leg starts;
    ``goal``: (t, s) of the desired arrival at the leg's end; ``subtask_ends``: (t, s) of
    the desired arrival at every subtask end inside the panel below its top; ``v0, v_min,
    v_max``: nominal speed and limits; ``reason``: text to draw for an infeasible object;
    ``blocking``: obstacle names the reason names; ``reference``: another (t, s) path to
    compare with (the fresh plan in --plan mode); ``colour``: the object's colour, for its
    planned path; ``planned_is_nominal``: the planned path is the nominal line (kept).
    """

    title: str
    stg: STG
    T: np.ndarray | None
    traced: np.ndarray | None
    planned: tuple[np.ndarray, np.ndarray] | None
    start: tuple[float, float]
    goal: tuple[float, float]
    v0: float
    v_min: float
    v_max: float
    units: Units = Units()
    subtask_ends: tuple[tuple[float, float], ...] = ()
    reason: str | None = None
    blocking: tuple[str, ...] = ()
    reference: tuple[np.ndarray, np.ndarray] | None = None
    reference_label: str = "fresh plan"
    colour: str = "tab:blue"
    planned_label: str = "planned speed path"
    planned_is_nominal: bool = False
    corridor: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def stg_figure(view: StgView, obstacle_colours: dict[str, str]) -> tuple[str, AxesMap]:
    """Draw an STG panel: forbidden regions by owner, T contours, nominal line, velocity
    cone, subtask ends, the traced and planned speed paths, and for an infeasible leg its
    reason.

    Returns the figure's data URI and the map from (t, s) to its SVG coordinates.
    """
    stg, length = view.stg, view.units.length
    fig = new_figure(_WIDTH, 5.6)
    ax = fig.add_subplot(1, 1, 1)
    s, t = np.asarray(stg.s, float), np.asarray(stg.t, float)
    ds, dt = float(stg.ds), float(stg.dt)
    extent = (t[0] - dt / 2, t[-1] + dt / 2, s[0] - ds / 2, s[-1] + ds / 2)

    owner = np.asarray(stg.owner)
    forbidden = np.asarray(stg.forbidden, bool)
    names = stg.obstacle_names
    # One colour per owner (blocking ones stronger), grey for a cell without one.
    palette = np.array([to_rgba(obstacle_colours.get(name, "grey"),
                                0.9 if name in view.blocking else 0.45) for name in names]
                       + [to_rgba("grey", 0.5)])
    cells = np.where((owner >= 0) & (owner < len(names)), owner, len(names))[forbidden]
    rgba = np.ones(forbidden.shape + (4,))
    rgba[forbidden] = palette[cells]
    owners = [int(k) for k in np.unique(cells) if k < len(names)]
    # The legend picks the blocking objects first, then the others in scenario order, and
    # lists those it picked in scenario order.
    named = sorted(sorted(owners, key=lambda k: names[k] not in view.blocking)[:NAMED])
    handles = [Patch(color=obstacle_colours.get(names[k], "grey"), alpha=0.6,
                     label=f"forbidden: {names[k]}"
                     + (" (blocks)" if names[k] in view.blocking else ""))
               for k in named]
    if len(owners) > len(named):
        handles.append(Patch(color="0.6", alpha=0.6, label=f"forbidden regions of "
                             f"{len(owners) - len(named)} more objects"))
    # Each element gets an SVG id (gid), so tests can tell what a figure holds.
    ax.imshow(rgba, origin="lower", extent=extent, aspect="auto",
              interpolation="nearest").set_gid("stg-forbidden")

    if view.T is not None:
        # T is a distance in normalised units (one time step = ds / v0): seconds are T / v0.
        T = np.where(np.isfinite(view.T), view.T, np.nan) / view.v0
        if np.isfinite(T).sum() > 4 and np.nanmax(T) > np.nanmin(T):
            cs = ax.contour(t, s, T, levels=MaxNLocator(10).tick_values(np.nanmin(T),
                                                                        np.nanmax(T)),
                            colors="0.35", linewidths=0.5)
            cs.set_gid("stg-T-contours")
            ax.clabel(cs, inline=True, fontsize=6.5, fmt=lambda v: f"{v:g} s")
            handles.append(Line2D([], [], color="0.35", lw=0.5,
                                  label="arrival time T to the goal [s] (contours)"))

    t0, s0 = view.start
    tg, sg = view.goal
    t_end = extent[1]
    if not view.planned_is_nominal:
        # Nominal line: constant nominal speed from the leg's start.
        ax.plot([t0, t_end], [s0, s0 + view.v0 * (t_end - t0)], color="k", ls=":", lw=1.2,
                label=f"nominal speed {view.v0:g} {view.units.speed}", gid="stg-nominal")
    else:
        ax.plot([t0, t_end], [s0, s0 + view.v0 * (t_end - t0)], color="k", ls=":", lw=1.2,
                gid="stg-nominal")
    # Velocity cone: every speed path from the start stays between these two lines.
    tt = np.array([t0, t_end])
    hi = s0 + view.v_max * (tt - t0)
    lo = s0 + view.v_min * (tt - t0)
    ax.fill_between(tt, lo, hi, color="tab:green", alpha=0.05, lw=0, gid="stg-cone")
    ax.plot(tt, hi, **_V_MAX_STYLE, label=f"cone edge v_max = {view.v_max:g} "
            f"{view.units.speed}", gid="stg-cone-v_max", zorder=3)
    ax.plot(tt, lo, **_V_MIN_STYLE, label=f"cone edge v_min = {view.v_min:g} "
            f"{view.units.speed}", gid="stg-cone-v_min", zorder=3, clip_on=False)
    for n, (ts, ss) in enumerate(view.subtask_ends):
        ax.axhline(ss, **_SUBTASK_STYLE, gid=f"stg-subtask-end-{n}",
                   label="subtask end" if n == 0 else "_")
        ax.plot([ts], [ss], marker="*", ms=9, color="gold", mec="k", ls="none",
                clip_on=False, zorder=5)
    ax.plot([tg], [sg], marker="*", ms=12, color="gold", mec="k", ls="none",
            label=f"desired arrival {tg:.2f} s at s = {sg:.2f} {length}", gid="stg-goal",
            clip_on=False, zorder=6)
    ax.plot([t0], [s0], marker="o", ms=6, color="k", ls="none", label="start",
            clip_on=False, zorder=6)

    if view.corridor is not None:
        ct, lo, hi = view.corridor
        lo = np.clip(lo, extent[2], extent[3])
        hi = np.clip(hi, extent[2], extent[3])
        ok = lo <= hi
        lo, hi = np.where(ok, lo, np.nan), np.where(ok, hi, np.nan)
        edges, (lo, hi) = column_steps(np.asarray(ct, float), dt, lo, hi)
        ax.fill_between(edges, lo, hi, color=view.colour, alpha=0.12, lw=0, gid="stg-corridor",
                        label="corridor (free run around the traced path)")
    if view.traced is not None and len(view.traced):
        tr = np.asarray(view.traced, float)
        ax.plot(tr[:, 1], tr[:, 0], color="0.25", lw=1.0, ls="--",
                label="traced path (−grad T)", gid="stg-traced")
    if view.reference is not None:
        ax.plot(view.reference[0], view.reference[1], color="k", lw=1.4, ls="-.",
                label=view.reference_label, gid="stg-reference")
    if view.planned is not None:
        ax.plot(view.planned[0], view.planned[1], color=view.colour, lw=2.2,
                label=view.planned_label, gid="stg-planned")

    if view.reason:
        ax.text(0.02, 0.97, textwrap.fill("INFEASIBLE: " + view.reason, 90),
                transform=ax.transAxes, va="top", ha="left", fontsize=8, color="darkred",
                parse_math=False, gid="stg-reason",
                bbox={"boxstyle": "round", "fc": "white", "ec": "darkred", "alpha": 0.9})

    # A margin below s0 keeps the cone edge at v_min = 0 (the line s = s0) in sight.
    pad = 0.02 * (extent[3] - extent[2])
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2] - pad, extent[3] + pad)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"s along path [{length}]")
    ax.set_title(view.title)
    _tidy(ax)
    _legend(ax, handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
            framealpha=0.9, borderaxespad=0.0)
    fig.tight_layout()
    amap = _axes_map(fig, ax)
    return to_data_uri(fig), amap


def column_steps(centres: np.ndarray, width: float, *values: np.ndarray
                 ) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Values per grid column as the corners of a drawing of steps: one step where any of
    them changes (NaN equal to NaN), two corners each, at its first column's left edge and
    its last column's right edge, so that a stretch of NaN columns cuts the drawing exactly
    there. A column like the one before adds nothing (a long leg's corridor drawn per column
    was 80 kB of SVG)."""
    stacked = np.stack(values)
    same = (stacked[:, 1:] == stacked[:, :-1]) | (np.isnan(stacked[:, 1:])
                                                 & np.isnan(stacked[:, :-1]))
    steps = np.flatnonzero(np.concatenate([[True], ~same.all(axis=0)]))
    edges = np.append(centres[steps] - width / 2, centres[-1] + width / 2)
    corners = np.column_stack([edges[:-1], edges[1:]]).ravel()
    return corners, tuple(np.repeat(v[steps], 2) for v in values)


def motion_figure(samples: Samples, v0: float, v_min: float | None, v_max: float | None,
                  a_max: float | None, reference: Samples | None = None, *,
                  colour: str = "tab:blue", units: Units,
                  subtask_ends: tuple[float, ...] = (), j_max: float | None = None,
                  profile: str | None = None) -> str:
    """Speed, acceleration and (for samples with jerk) jerk over time against the nominal
    speed and the limits; ``subtask_ends``: the times the object reached each subtask's
    end; ``profile``: the profile that made the samples, for the title."""
    jerk = samples.j is not None
    fig = new_figure(_WIDTH, 6.6 if jerk else 5.0)
    axes = fig.subplots(3 if jerk else 2, 1, sharex=True)
    ax_v, ax_a = axes[0], axes[1]
    t = np.asarray(samples.t, float)
    ax_v.plot(t, samples.v, color=colour, lw=1.8, label="planned v", gid="motion-v")
    if reference is not None:
        ax_v.plot(reference.t, reference.v, color="k", lw=1.0, ls="-.",
                  label="fresh plan v")
    ax_v.axhline(v0, color="k", ls=":", lw=1, label=f"nominal speed {v0:g}",
                 gid="motion-v0")
    if v_max is not None:
        ax_v.axhline(v_max, **_V_MAX_STYLE, label=f"v_max = {v_max:g}", gid="motion-v_max")
    if v_min is not None:
        ax_v.axhline(v_min, **_V_MIN_STYLE, label=f"v_min = {v_min:g}", gid="motion-v_min")
    if len(t) and jerk:
        # Constant jerk between samples: the acceleration is linear there.
        ax_a.plot(t, samples.a, color=colour, lw=1.4, label="planned a", gid="motion-a")
    elif len(t):
        ax_a.step(t, samples.a, where="post", color=colour, lw=1.4, label="planned a",
                  gid="motion-a")
    if jerk:
        ax_j = axes[2]
        ax_j.step(t, samples.j, where="post", color=colour, lw=1.2, label="planned jerk",
                  gid="motion-j")
        if j_max is not None:
            ax_j.axhline(j_max, color="tab:red", ls="--", lw=0.9,
                         label=f"±j_max = ±{j_max:g}", gid="motion-j_max")
            ax_j.axhline(-j_max, color="tab:red", ls="--", lw=0.9)
        ax_j.axhline(0.0, color="0.6", lw=0.5)
        ax_j.set_ylabel(f"jerk [{units.length}/s³]")
    if a_max is not None:
        ax_a.axhline(a_max, color="tab:red", ls="--", lw=0.9, label=f"±a_max = ±{a_max:g}",
                     gid="motion-a_max")
        ax_a.axhline(-a_max, color="tab:red", ls="--", lw=0.9, gid="motion-minus-a_max")
    ax_a.axhline(0.0, color="0.6", lw=0.5)
    # The last subtask's end is the arrival; the others are marked where they were reached.
    for n, te in enumerate(subtask_ends):
        last = n == len(subtask_ends) - 1
        for ax in axes:
            style = {"color": "k", "ls": "-", "lw": 0.6} if last else _SUBTASK_STYLE
            label = "_" if ax is not ax_v else ("arrival" if last else
                                            "subtask end reached" if n == 0 else "_")
            ax.axvline(te, **style, gid=f"motion-subtask-end-{n}", label=label)
    ax_v.set_ylabel(f"v [{units.speed}]")
    ax_a.set_ylabel(f"a [{units.acceleration}]")
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        _tidy(ax)
        _legend(ax, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                borderaxespad=0.0)
    title = "velocity, acceleration and jerk" if jerk else "velocity and acceleration"
    ax_v.set_title(title + (f" ({profile} profile)" if profile else ""))
    fig.tight_layout()
    return to_data_uri(fig)


def clearance_figure(curves: list[tuple[str, np.ndarray, np.ndarray, str]], *,
                     units: Units, closest: Closest | None = None) -> str:
    """Clearance (distance − (R_i + R_j)) over time against zero, one curve per object,
    with the point of minimum clearance annotated.

    The :data:`NAMED` objects that come closest get a curve each (``closest.other`` always
    among them); beyond them the others are one grey curve, their lowest clearance at each
    instant (``curves`` must then share their times).
    """
    length = units.length
    fig = new_figure(_WIDTH, 3.4)
    ax = fig.add_subplot(1, 1, 1)
    # Nearest first (the exact closest approach's object first of all: the curves are
    # sampled, and could miss its minimum).
    nearest = sorted(curves, key=lambda curve: (closest is None or curve[0] != closest.other,
                                                np.nanmin(curve[2])))
    named = {curve[0] for curve in nearest[:NAMED]}
    for name, t, c, col in curves:
        if name in named:
            ax.plot(t, c, lw=1.2, color=col, label=name, gid=f"clearance-object-{name}")
    rest = nearest[NAMED:]
    if rest:
        lowest = np.fmin.reduce([c for _, _, c, _ in rest])
        ax.plot(rest[0][1], lowest, lw=1.0, color="0.55",
                label=f"lowest of the {len(rest)} other objects", gid="clearance-others")
    ax.axhline(0.0, color="k", lw=1.2, label="zero (contact)", gid="clearance-zero")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"clearance [{length}]")
    ax.set_title("clearance over time (distance − (R_i + R_j))")
    if curves:
        finite = np.concatenate([c[np.isfinite(c)] for _, _, c, _ in curves] + [np.zeros(1)])
        top = float(np.percentile(finite, 90)) if finite.size else 1.0
        ax.set_ylim(min(float(finite.min()), 0.0) - 0.08 * max(top, 1.0), max(top, 1.0) * 1.1)
    else:
        ax.text(0.5, 0.5, "no object to avoid", transform=ax.transAxes, ha="center")
    if closest is not None and math.isfinite(closest.clearance):
        ax.plot([closest.t], [closest.clearance], marker="v", ms=8, color="k", ls="none",
                gid="clearance-min", zorder=5, clip_on=False)
        ax.annotate(f"min {_signed(closest.clearance)} {length} to {closest.other}\n"
                    f"t = {closest.t:.2f} s at ({closest.x:.1f}, {closest.y:.1f})",
                    (closest.t, closest.clearance), xytext=(10, 14),
                    textcoords="offset points", fontsize=7.5, parse_math=False,
                    bbox={"boxstyle": "round", "fc": "white", "ec": "0.5", "alpha": 0.9},
                    arrowprops={"arrowstyle": "-", "color": "0.4"})
    _tidy(ax)
    _legend(ax, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return to_data_uri(fig)


def scaling_time_figure(summary, title: str, floors=None) -> str:
    """Median time against cells, log-log, one line per (solver, threads), min-max bars;
    ``floors`` (columns cells, threads, floor_s): relax's memory floor, dashed."""
    fig = new_figure(7.0, 4.4)
    ax = fig.add_subplot(1, 1, 1)
    cases = list(summary.groupby(["solver", "threads"]))
    for i, ((solver, threads), g) in enumerate(cases):
        g = g.sort_values("cells")
        err = np.vstack([g["median_s"] - g["min_s"], g["max_s"] - g["median_s"]])
        ax.errorbar(g["cells"], g["median_s"], yerr=err, marker="o", ms=4, capsize=2,
                    color=colour(i), label=f"{solver}, {threads} thread(s)")
    if floors is not None:
        relax = {threads: i for i, ((solver, threads), _) in enumerate(cases)
                 if solver == "relax"}
        for threads, g in floors.groupby("threads"):
            g = g.sort_values("cells")
            ax.plot(g["cells"], g["floor_s"], ls="--", lw=1.0, color=colour(relax.get(threads, 0)),
                    label=f"memory floor, {threads} thread(s)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("cells")
    ax.set_ylabel("seconds per solve (median, min-max)")
    ax.set_title(title)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return to_data_uri(fig)


def scaling_speedup_figure(summary, column: str, ylabel: str, title: str) -> str:
    """A speed-up column of the summary against cells (log x), one line per case."""
    fig = new_figure(7.0, 3.8)
    ax = fig.add_subplot(1, 1, 1)
    for i, ((solver, threads), g) in enumerate(summary.groupby(["solver", "threads"])):
        g = g.sort_values("cells")
        if g[column].notna().any():
            ax.plot(g["cells"], g[column], marker="o", ms=4, color=colour(i),
                    label=f"{solver}, {threads} thread(s)")
    ax.axhline(1.0, color="k", lw=0.6, ls=":")
    ax.set_xscale("log")
    ax.set_xlabel("cells")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return to_data_uri(fig)
