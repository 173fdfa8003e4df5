"""Figures for the report and the scaling page.

matplotlib is used object-oriented on the Agg canvas (no pyplot, so nothing global is
switched and nothing is left open); every figure leaves as an SVG ``data:`` URI, so a page
that shows it travels as one file. Time runs along x and distance along the path along y,
so on an STG a speed is a slope ds/dt.
"""

from __future__ import annotations

import base64
import io
import textwrap
from dataclasses import dataclass

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from tigrid.model.plan import Samples
from tigrid.planning.stg import STG

# A fixed salt and no date make the SVG text depend on the data alone.
_RC = {"svg.hashsalt": "tigrid", "svg.fonttype": "path", "font.size": 9}
_DPI = 72  # the SVG backend writes points; at 72 dpi display pixels are SVG user units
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
    fig.canvas.draw()
    height = fig.get_figheight() * _DPI
    (px0, py0), (px1, py1) = ax.transData.transform([(0.0, 0.0), (1.0, 1.0)])
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    # Display y grows upwards from the bottom, SVG y downwards from the top.
    return AxesMap(width=fig.get_figwidth() * _DPI, height=height, x0=px0, kx=px1 - px0,
                   y0=height - py0, ky=-(py1 - py0), t_range=(min(xlim), max(xlim)),
                   s_range=(min(ylim), max(ylim)))


@dataclass
class StgView:
    """Everything drawn on one STG panel (real units: s in length units, t in seconds).

    ``stg``: a tigrid STG; ``T``: arrival-time field (same shape) or None; ``traced``:
    the gradient-traced speed path, (n, 2) columns (s, t), or None; ``planned``: the
    planned (t, s) samples; ``start``: (t, s) where the leg starts; ``goal``: (t, s) of
    the desired arrival; ``v0, v_min, v_max``: nominal speed and limits; ``reason``: text
    to draw for an infeasible object; ``blocking``: obstacle names the reason names;
    ``reference``: another (t, s) path to compare with (the fresh plan in --plan mode);
    ``colour``: the dominant object's colour, for its planned path.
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
    reason: str | None = None
    blocking: tuple[str, ...] = ()
    reference: tuple[np.ndarray, np.ndarray] | None = None
    reference_label: str = "fresh plan"
    colour: str = "tab:blue"
    planned_label: str = "planned speed path"


def stg_figure(view: StgView, obstacle_colours: dict[str, str]) -> tuple[str, AxesMap]:
    """Draw an STG panel: forbidden regions by owner, T contours, nominal line, velocity
    cone, the traced and planned speed paths, and for an infeasible leg its reason.

    Returns the figure's data URI and the map from (t, s) to its SVG coordinates.
    """
    stg = view.stg
    fig = new_figure(7.0, 4.6)
    ax = fig.add_subplot(1, 1, 1)
    s, t = np.asarray(stg.s, float), np.asarray(stg.t, float)
    ds, dt = float(stg.ds), float(stg.dt)
    extent = (t[0] - dt / 2, t[-1] + dt / 2, s[0] - ds / 2, s[-1] + ds / 2)

    owner = np.asarray(stg.owner)
    forbidden = np.asarray(stg.forbidden, bool)
    rgba = np.ones(forbidden.shape + (4,))
    handles = []
    for k, name in enumerate(stg.obstacle_names):
        cells = forbidden & (owner == k)
        if not cells.any():
            continue
        blocking = name in view.blocking
        rgba[cells] = to_rgba(obstacle_colours.get(name, "grey"), 0.9 if blocking else 0.45)
        handles.append(Patch(
            color=obstacle_colours.get(name, "grey"), alpha=0.6,
            label=f"forbidden: {name}" + (" (blocks)" if blocking else "")))
    unowned = forbidden & ~np.isin(owner, np.arange(len(stg.obstacle_names)))
    rgba[unowned] = to_rgba("grey", 0.5)
    # Each element gets an SVG id (gid), so tests can tell what a figure holds.
    ax.imshow(rgba, origin="lower", extent=extent, aspect="auto",
              interpolation="nearest").set_gid("stg-forbidden")

    if view.T is not None:
        T = np.where(np.isfinite(view.T), view.T, np.nan)
        if np.isfinite(T).sum() > 4 and np.nanmax(T) > np.nanmin(T):
            cs = ax.contour(t, s, T, levels=12, colors="0.35", linewidths=0.5)
            cs.set_gid("stg-T-contours")
            ax.clabel(cs, inline=True, fontsize=6, fmt="%.0f")
            handles.append(Line2D([], [], color="0.35", lw=0.5,
                                  label="arrival time T (contours)"))

    t0, s0 = view.start
    tg, sg = view.goal
    t_end = extent[1]
    # Nominal line: constant nominal speed from the leg's start.
    ax.plot([t0, t_end], [s0, s0 + view.v0 * (t_end - t0)], color="k", ls=":", lw=1.2,
            label="nominal line", gid="stg-nominal")
    # Velocity cone: every speed path from the start stays between these two lines.
    tt = np.array([t0, t_end])
    hi = s0 + view.v_max * (tt - t0)
    lo = s0 + view.v_min * (tt - t0)
    ax.fill_between(tt, lo, hi, color="tab:green", alpha=0.05, lw=0, gid="stg-cone")
    ax.plot(tt, hi, color="tab:green", lw=0.8, ls="--", label="velocity cone (v_min, v_max)",
            gid="stg-cone-v_max")
    ax.plot(tt, lo, color="tab:green", lw=0.8, ls="--", gid="stg-cone-v_min")
    ax.plot([tg], [sg], marker="*", ms=11, color="gold", mec="k", ls="none",
            label="desired arrival", gid="stg-goal")
    ax.plot([t0], [s0], marker="o", ms=6, color="k", ls="none", label="start")

    if view.traced is not None and len(view.traced):
        tr = np.asarray(view.traced, float)
        ax.plot(tr[:, 1], tr[:, 0], color="0.25", lw=1.0, ls="--",
                label="traced path (-grad T)", gid="stg-traced")
    if view.reference is not None:
        ax.plot(view.reference[0], view.reference[1], color="k", lw=1.4, ls="-.",
                label=view.reference_label, gid="stg-reference")
    if view.planned is not None:
        ax.plot(view.planned[0], view.planned[1], color=view.colour, lw=2.2,
                label=view.planned_label, gid="stg-planned")

    if view.reason:
        ax.text(0.02, 0.97, textwrap.fill("INFEASIBLE: " + view.reason, 70),
                transform=ax.transAxes, va="top", ha="left", fontsize=8, color="darkred",
                parse_math=False, gid="stg-reason",
                bbox={"boxstyle": "round", "fc": "white", "ec": "darkred", "alpha": 0.9})

    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("s along path")
    ax.set_title(view.title)
    ax.legend(handles=ax.get_legend_handles_labels()[0] + handles, fontsize=6.5,
              loc="lower right", framealpha=0.85)
    fig.tight_layout()
    amap = _axes_map(fig, ax)
    return to_data_uri(fig), amap


def motion_figure(samples: Samples, v0: float, v_min: float | None, v_max: float | None,
                  a_max: float | None, reference: dict | None = None) -> str:
    """Speed and acceleration over time against the nominal speed and the limits."""
    fig = new_figure(7.0, 4.4)
    ax_v, ax_a = fig.subplots(2, 1, sharex=True)
    t = np.asarray(samples.t, float)
    ax_v.plot(t, samples.v, color="tab:red", lw=1.5, label="planned v", gid="motion-v")
    if reference is not None:
        ax_v.plot(reference.t, reference.v, color="k", lw=1.0, ls="-.",
                  label="fresh plan v")
    ax_v.axhline(v0, color="k", ls=":", lw=1, label="nominal speed", gid="motion-v0")
    if v_max is not None:
        ax_v.axhline(v_max, color="tab:green", ls="--", lw=0.8, label="v_max",
                     gid="motion-v_max")
    if v_min is not None:
        ax_v.axhline(v_min, color="tab:green", ls="--", lw=0.8, label="v_min",
                     gid="motion-v_min")
    ax_v.set_ylabel("v")
    ax_v.legend(fontsize=6.5, loc="best")
    if len(t):
        ax_a.step(t, samples.a, where="post", color="tab:orange", lw=1.2, label="planned a",
                  gid="motion-a")
    if a_max is not None:
        ax_a.axhline(a_max, color="tab:green", ls="--", lw=0.8, label="+-a_max",
                     gid="motion-a_max")
        ax_a.axhline(-a_max, color="tab:green", ls="--", lw=0.8, gid="motion-minus-a_max")
    ax_a.axhline(0.0, color="0.6", lw=0.5)
    ax_a.set_ylabel("a")
    ax_a.set_xlabel("t [s]")
    ax_a.legend(fontsize=6.5, loc="best")
    ax_v.set_title("velocity and acceleration")
    fig.tight_layout()
    return to_data_uri(fig)


def clearance_figure(curves: list[tuple[str, np.ndarray, np.ndarray, str]]) -> str:
    """Clearance (distance - (R_i + R_j)) over time against zero, one curve per object."""
    fig = new_figure(7.0, 2.8)
    ax = fig.add_subplot(1, 1, 1)
    for name, t, c, col in curves:
        ax.plot(t, c, lw=1.2, color=col, label=name, gid=f"clearance-{name}")
    ax.axhline(0.0, color="k", lw=1.2, label="zero (contact)", gid="clearance-zero")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("clearance")
    ax.set_title("clearance over time")
    if curves:
        finite = np.concatenate([c[np.isfinite(c)] for _, _, c, _ in curves] + [np.zeros(1)])
        top = float(np.percentile(finite, 90)) if finite.size else 1.0
        ax.set_ylim(min(float(finite.min()), 0.0) - 0.05 * max(top, 1.0), max(top, 1.0) * 1.1)
    else:
        ax.text(0.5, 0.5, "no object to avoid", transform=ax.transAxes, ha="center")
    ax.legend(fontsize=6.5, loc="upper right")
    fig.tight_layout()
    return to_data_uri(fig)


def scaling_time_figure(summary, title: str) -> str:
    """Median time against cells, log-log, one line per (solver, threads), min-max bars."""
    fig = new_figure(7.0, 4.4)
    ax = fig.add_subplot(1, 1, 1)
    for i, ((solver, threads), g) in enumerate(summary.groupby(["solver", "threads"])):
        g = g.sort_values("cells")
        err = np.vstack([g["median_s"] - g["min_s"], g["max_s"] - g["median_s"]])
        ax.errorbar(g["cells"], g["median_s"], yerr=err, marker="o", ms=4, capsize=2,
                    color=colour(i), label=f"{solver}, {threads} thread(s)")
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
