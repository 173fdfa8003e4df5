"""The per-scenario report: one self-contained HTML file that shows what tigrid planned.

Data is collected first (:func:`collect`) and rendered with one explicit context through
the jinja2 template shipped in ``templates/``; figures are matplotlib SVG inlined as
``data:`` URIs, the workspace is inline SVG that the page's timeline script animates, and
the CSS and script are inlined too, so ``index.html`` travels alone.

Rendering only: every function here is a function of a :class:`tigrid.pipeline.Run`,
which planned (or loaded), verified and measured. For a plan read from a file the run
planned afresh with the file's settings; the page draws the fresh STGs as background with
the file's samples on top and lists what differs between the two.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import re
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from markupsafe import Markup

from tigrid._version import __version__
from tigrid.check.verify import plan_motions
from tigrid.files import write_atomic
from tigrid.model.geometry import path_of
from tigrid.model.plan import Plan, Status
from tigrid.model.scenario import Scenario
from tigrid.pipeline import STAGE_LABELS, Difference, Run, ordered_stages
from tigrid.report import environment, figures
from tigrid.report.timeline import (
    Actor,
    ConflictMark,
    frame_times,
    timeline_data,
    workspace_svg,
)

__all__ = ["build_report", "collect", "render"]


def build_report(result: Run, out_dir: str | os.PathLike, processes: int = 1) -> Path:
    """Write ``out_dir/index.html`` for ``result`` and return its path.

    ``out_dir`` is created if missing; only ``index.html`` is written in it (atomically).
    ``processes`` > 1 renders a fleet's figures in that many spawned worker processes (the
    same page: each figure is a function of its data alone); as with any spawned worker, a
    script that calls it so needs the ``if __name__ == "__main__":`` guard.
    """
    html = render(collect(result, processes))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = out / "index.html"
    write_atomic(target, html)
    return target


@dataclass
class _Section:
    """One controllable object's part of the page."""

    name: str
    anchor: str
    status: str
    reason: str | None
    stgs: list[dict] = field(default_factory=list)
    motion_uri: str = ""
    clearance_uri: str = ""
    changed: Difference | None = None
    collision: str | None = None


def collect(result: Run, processes: int = 1) -> dict[str, Any]:
    """Everything the template shows, as one dict (figures already rendered, in
    ``processes`` worker processes when there are enough of them: :func:`_render`)."""
    started = time.perf_counter()
    scenario, plan, reference = result.scenario, result.plan, result.reference
    units = scenario.units
    changes = result.differences
    violations = list(result.violations or ())

    names = [spec.name for spec in scenario.objects]
    colours = {name: figures.colour(i) for i, name in enumerate(names)}
    motions = plan_motions(scenario, plan)  # as the verifier and the closest approaches read it

    actors = [Actor(spec.name, spec.controllable, spec.radius, colours[spec.name],
                    _path_points(spec), motions[spec.name]) for spec in scenario.objects]
    frames = frame_times(actors)
    conflicts = _conflict_marks(result.conflicts)
    closest = list(result.closest.values())
    collisions = _collisions(result)

    sections, jobs = [], []
    for spec in scenario.controllable():
        shown = plan.object(spec.name)
        section = _Section(spec.name, _anchor(spec.name), shown.status, shown.reason,
                           changed=changes.get(spec.name), collision=collisions.get(spec.name))
        ref_obj = reference.object(spec.name) if reference is not None else None
        for leg_index, view in enumerate(_stg_views(result, spec, shown, ref_obj,
                                                    colours[spec.name])):
            jobs.append((figures.stg_figure, (view, colours), {}))
            section.stgs.append({"title": view.title, "colour": colours[spec.name],
                                 "marker_id": f"stg-marker-{section.anchor}-{leg_index}"})
        changed = section.changed is not None and section.changed.changed
        ends = tuple(r.actual for r in result.subtasks
                     if r.object == spec.name and math.isfinite(r.actual))
        jobs.append((figures.motion_figure, (
            shown.samples, spec.speed, spec.v_min, spec.v_max, spec.a_max), {
            "reference": ref_obj.samples if (ref_obj is not None and changed) else None,
            "colour": colours[spec.name], "units": units, "subtask_ends": ends,
            "j_max": spec.j_max,
            "profile": plan.settings.profile.value if plan.settings is not None else None}))
        jobs.append((figures.clearance_figure, (
            _clearance_curves(scenario, spec, motions, colours),), {
            "units": units, "closest": result.closest.get(spec.name)}))
        sections.append(section)
    rendered = iter(_render(jobs, processes))
    markers = []
    for section in sections:
        for stg in section.stgs:
            stg["uri"], stg["map"] = next(rendered)
            markers.append({"id": stg["marker_id"], "object": names.index(section.name),
                            "map": stg["map"].to_dict()})
        section.motion_uri = next(rendered)
        section.clearance_uri = next(rendered)

    checked = [obj for obj in plan.objects if obj.status in (Status.PLANNED, Status.UNCHANGED)]
    context = {
        "title": f"tigrid report: {scenario.name}",
        "scenario": scenario,
        "units": units,
        "plan": plan,
        "plan_file": result.plan_file,
        "from_file": result.from_file,
        "settings": plan.settings_dict(),
        "grids": Markup(_html_table(grids_table(plan, units), {"dt [s]": 4}))
        if any(obj.grid is not None for obj in plan.objects) else None,
        "generated": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "tigrid_version": __version__,
        "workspace": Markup(workspace_svg(actors, conflicts, closest, units)),
        "conflicts": conflicts,
        "legend": [{"name": a.name, "colour": a.colour, "controllable": a.controllable,
                    "radius": a.radius} for a in actors],
        "sections": sections,
        "timeline": _json_for_script(timeline_data(actors, frames, markers)),
        "n_frames": len(frames),
        "summary": Markup(_html_table(summary_table(scenario, plan, changes))),
        "subtasks": Markup(_html_table(subtask_table(result)))
        if result.subtasks else None,
        "changes": [c for c in changes.values() if c.changed],
        "compared": reference is not None,
        "violations": violations,
        "collisions": collisions,
        "n_checked": len(checked),
        "verified": result.violations is not None,
        "verify_s": result.timings.get("verify_s", math.nan),
        "timings": Markup(_html_table(timings_table(result), {"time [ms]": 1})),
        "agreement": (Markup(_html_table(agreement_table(result.agreement), _AGREEMENT))
                      if result.agreement else None),
        "agreement_max": _max_diff(result.agreement),
    }
    context["build_s"] = time.perf_counter() - started
    return context


def render(context: dict[str, Any]) -> str:
    """The page's HTML from a :func:`collect` context."""
    return environment().get_template("report.html.j2").render(**context)


# -- the data --------------------------------------------------------------------------


# Figures per worker below which rendering in worker processes costs more than it saves
# (a worker's start, a spawn and matplotlib's import, takes about a second; a fleet robot's
# three figures, about one).
_FIGURES_PER_WORKER = 12


def _render(jobs: list[tuple[Callable, tuple, dict]], processes: int) -> list:
    """Each job's figure, ``(function, args, kwargs)``, in order; in ``processes`` spawned
    worker processes (no Taichi thread is forked) when each would get enough of them."""
    if processes <= 1 or len(jobs) < _FIGURES_PER_WORKER * processes:
        return [_draw(job) for job in jobs]
    with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")
                             ) as pool:
        return list(pool.map(_draw, jobs, chunksize=max(1, len(jobs) // (4 * processes))))


def _draw(job: tuple[Callable, tuple, dict]):
    function, args, kwargs = job
    return function(*args, **kwargs)


def _conflict_marks(conflicts) -> list[ConflictMark]:
    """Nominal conflicts, each marked midway between the two centres at closest approach."""
    return [ConflictMark(c.a, c.b, c.t_closest, (c.pos_a[0] + c.pos_b[0]) / 2,
                         (c.pos_a[1] + c.pos_b[1]) / 2) for c in conflicts]


def _path_points(spec) -> np.ndarray:
    path = path_of(spec)
    n = 2 if path.is_straight() else 240
    return path.position(np.linspace(0.0, path.length, n))


def _collisions(result: Run) -> dict[str, str]:
    """Infeasible objects whose kept nominal motion collides: what with, where and when."""
    out = {}
    for obj in result.plan.infeasible:
        near = result.closest.get(obj.name)
        if near is not None and near.clearance < 0:
            out[obj.name] = (f"kept nominal motion collides with {near.other}: "
                             f"{-near.clearance:.2f} {result.scenario.units.length} inside the "
                             f"safety distance at t = {near.t:.2f} s, "
                             f"({near.x:.1f}, {near.y:.1f})")
        elif obj.min_clearance < 0:
            out[obj.name] = (f"kept nominal motion collides ({-obj.min_clearance:.2f} "
                             f"{result.scenario.units.length} inside the safety distance)")
    return out


def _stg_views(result: Run, spec, shown, ref_obj, colour: str) -> list[figures.StgView]:
    """One view per leg; an object without legs gets its whole-path STG."""
    planned = (shown.samples.t, shown.samples.s)
    reference = None
    if ref_obj is not None:
        reference = (ref_obj.samples.t, ref_obj.samples.s)
    ends = [(r.desired, r.s_end) for r in result.subtasks if r.object == spec.name]
    label = "speed path from the plan file" if ref_obj is not None else "planned speed path"
    infeasible = shown.status is Status.INFEASIBLE
    if infeasible:
        label = "nominal motion, kept (infeasible" + (
            "; collides)" if spec.name in _collisions(result) else ")")
    entries = [(leg.stg, leg.T, leg.speed_path, leg.solver, leg.corridor)
               for leg in result.legs.get(spec.name, ())]
    if not entries:
        # Unchanged and infeasible objects keep no legs: draw their whole-path STG.
        entries = [(result.whole_path[spec.name], None, None, None, None)]
    views = []
    for n, (stg, T, traced, solver, runs) in enumerate(entries):
        s_lo, s_hi = float(stg.s[0]), float(stg.s[-1])
        inside = [(t, s) for t, s in ends if s_lo < s <= s_hi + stg.ds / 2]
        goal = inside[-1] if inside else (shown.desired_arrival, s_hi)
        last = n == len(entries) - 1
        reason = shown.reason if (infeasible and last) else None
        title = f"{spec.name}: STG" + (f", leg {n + 1} of {len(entries)}" if len(entries) > 1
                                       else "")
        if solver:
            title += f" (T by {solver})"
        elif shown.status is Status.UNCHANGED:
            title += " (nominal speed is safe: kept, no front solved)"
        views.append(figures.StgView(
            title=title, stg=stg, T=T, traced=traced, planned=planned,
            start=(float(stg.t[0]), s_lo), goal=(float(goal[0]), float(goal[1])),
            v0=spec.speed, v_min=spec.v_min or 0.0, v_max=spec.v_max,
            units=result.scenario.units, subtask_ends=tuple(inside[:-1]), colour=colour,
            reason=reason, blocking=_named_in(reason, stg.obstacle_names),
            reference=reference if (ref_obj is not None) else None,
            planned_label=label, planned_is_nominal=infeasible,
            corridor=None if runs is None else (runs.t, runs.lo, runs.hi)))
    return views


def _named_in(text: str | None, names) -> tuple[str, ...]:
    if not text:
        return ()
    return tuple(n for n in names if re.search(rf"(?<![\w]){re.escape(n)}(?![\w])", text))


def _clearance_curves(scenario: Scenario, spec, motions, colours) -> list:
    """Clearance of ``spec`` against each object it must avoid, while both are present."""
    me = motions[spec.name]
    t = np.linspace(me.t_start, me.t_end, 800)
    where, present = me.position(t), me.present(t)
    curves = []
    for other in scenario.avoided_by(spec):
        m = motions[other.name]
        d = np.hypot(*(where - m.position(t)).T) - (spec.radius + other.radius)
        c = np.where(present & m.present(t), d, np.nan)
        if np.isfinite(c).any():
            curves.append((other.name, t, c, colours[other.name]))
    return curves


def summary_table(scenario: Scenario, plan: Plan, changes: Mapping[str, Difference]
                  ) -> pd.DataFrame:
    """One row per object: status, desired and actual arrival, delay, max |a|, clearance."""
    units = scenario.units
    rows = []
    for spec in scenario.objects:
        obj = plan.object(spec.name)
        row = {
            "object": spec.name,
            "priority": spec.priority if spec.controllable else "-",
            "status": obj.status.value,
            "desired arrival [s]": obj.desired_arrival,
            "arrival [s]": obj.arrival,
            "delay [s]": obj.delay,
            f"max |a| [{units.acceleration}]": obj.max_abs_a,
            f"speed deviation [{units.length}]": obj.speed_deviation,
            f"min clearance [{units.length}]": obj.min_clearance if spec.controllable
            else math.nan,
        }
        if changes:
            row["changed vs fresh plan"] = changes[spec.name].what or "no"
        row["reason"] = obj.reason or ""
        rows.append(row)
    return pd.DataFrame(rows)


def subtask_table(result: Run) -> pd.DataFrame:
    """One row per subtask of each controllable object: where it ends, desired and
    actual arrival."""
    length = result.scenario.units.length
    return pd.DataFrame([{
        "object": r.object, "subtask": f"{r.index} of {r.count}",
        f"ends at s [{length}]": r.s_end, "desired arrival [s]": r.desired,
        "actual arrival [s]": r.actual, "difference [s]": r.actual - r.desired}
        for r in result.subtasks])


def grids_table(plan: Plan, units) -> pd.DataFrame:
    """The resolution each object and leg was planned at, as the plan records it."""
    length = units.length
    rows = []
    for obj in plan.objects:
        if obj.grid is None:
            continue
        legs = obj.leg_grids or ()
        if not legs:
            rows.append({"object": obj.name, "leg": "whole path (no front solved)",
                         f"s range [{length}]": "-", f"ds [{length}]": obj.grid.ds,
                         "dt [s]": math.nan, "horizon [s]": obj.grid.horizon,
                         "grid (s × t)": "-", "solver": "-", "profile [ms]": math.nan})
        for n, leg in enumerate(legs):
            rows.append({"object": obj.name, "leg": f"{n + 1} of {len(legs)}",
                         f"s range [{length}]": f"{leg.s0:.2f} to {leg.s1:.2f}",
                         f"ds [{length}]": leg.ds, "dt [s]": leg.dt,
                         "horizon [s]": leg.horizon, "grid (s × t)": f"{leg.n_s} × {leg.n_t}",
                         "solver": leg.solver.value,
                         "profile [ms]": (math.nan if leg.profile_s is None
                                          else 1e3 * leg.profile_s)})
    return pd.DataFrame(rows)


def timings_table(result: Run) -> pd.DataFrame:
    """The planner's stage timings in pipeline order, then what the report measured."""
    planned = result.background
    solver = planned.settings.solver.value if planned.settings else ""
    where = "fresh plan (background)" if result.from_file else "planning"
    rows = []
    for key, value in ordered_stages(planned.timings).items():
        label = STAGE_LABELS.get(key, key.removesuffix("_s"))
        if key == "solve_s" and solver:
            label += f" ({solver})"
        rows.append({"stage": label, "time [ms]": 1e3 * value, "where": where})
    if "verify_s" in result.timings:
        rows.append({"stage": "verify (whole plan)", "time [ms]": 1e3 * result.timings["verify_s"],
                     "where": "this report"})
    if result.agreement:
        for name in ("relax", "fmm"):
            rows.append({"stage": f"Eikonal solve: {name}",
                         "time [ms]": 1e3 * sum(getattr(r, f"{name}_s") for r in result.agreement),
                         "where": "re-solved for this report: every leg, warm (second call)"})
    return pd.DataFrame(rows)


def agreement_table(agreement) -> pd.DataFrame:
    """One row per leg: grid, both solvers' times and iterations, their largest difference."""
    return pd.DataFrame([{
        "object": r.object, "leg": r.leg, "grid (s × t)": f"{r.shape[0]} × {r.shape[1]}",
        "relax [ms]": 1e3 * r.relax_s, "relax first call [ms]": 1e3 * r.relax_first_s,
        "relax sweeps": r.relax_sweeps,
        "fmm [ms]": 1e3 * r.fmm_s, "fmm first call [ms]": 1e3 * r.fmm_first_s,
        "fmm pops": r.fmm_pops,
        "finite cells": r.finite_cells, "same finite cells": r.same_finite_cells,
        "max |T_relax − T_fmm|": r.max_diff} for r in agreement])


def _max_diff(agreement) -> float:
    diffs = [r.max_diff for r in agreement if math.isfinite(r.max_diff)]
    return max(diffs) if diffs else math.nan


# Decimals per table column (default 2); "e": scientific with 2 decimals.
_AGREEMENT: dict[str, int | str] = {"max |T_relax − T_fmm|": "e"}


# -- rendering helpers -------------------------------------------------------------------


def _html_table(df: pd.DataFrame, decimals: Mapping[str, int | str] | None = None) -> str:
    """``df`` as an HTML table; every float column with one precision (``decimals`` per
    column, else 2), no negative zero."""
    shown = df.copy()
    for column in shown.columns:
        if shown[column].dtype.kind == "f":
            digits = (decimals or {}).get(column, 2)
            shown[column] = [_fixed(v, digits) for v in shown[column]]
    return shown.to_html(index=False, border=0, classes="table", na_rep="-", escape=True)


def _fixed(value: float, digits: int | str) -> str:
    if not math.isfinite(value):
        return "-" if math.isnan(value) else ("inf" if value > 0 else "−inf")
    text = f"{value:.2e}" if digits == "e" else f"{value:.{digits}f}"
    if float(text) == 0:
        text = text.lstrip("-")  # "-0.00" is zero
    return text.replace("-", "−") if text.startswith("-") else text


def _json_for_script(data: Any) -> Markup:
    # Neither "</script>" nor "<!--" may appear inside <script>: every "<" (only ever
    # inside a JSON string) is written as the JSON escape \u003c.
    return Markup(json.dumps(data, separators=(",", ":")).replace("<", "\\u003c"))


def _anchor(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "-", name)
