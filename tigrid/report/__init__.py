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
import os
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import pandas as pd
from markupsafe import Markup

from tigrid._version import __version__
from tigrid.check.verify import object_motion
from tigrid.files import write_atomic
from tigrid.model.geometry import path_of
from tigrid.model.plan import Plan, Status
from tigrid.model.scenario import Scenario
from tigrid.pipeline import Difference, Run
from tigrid.report import figures
from tigrid.report.timeline import Actor, ConflictMark, frame_times, timeline_data, workspace_svg

__all__ = ["build_report", "collect", "environment", "render"]


def build_report(result: Run, out_dir: str | os.PathLike) -> Path:
    """Write ``out_dir/index.html`` for ``result`` and return its path.

    ``out_dir`` is created if missing; only ``index.html`` is written in it (atomically).
    """
    html = render(collect(result))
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
    changed: dict | None = None


def collect(result: Run) -> dict[str, Any]:
    """Everything the template shows, as one dict (figures already rendered)."""
    started = time.perf_counter()
    scenario, plan, reference = result.scenario, result.plan, result.reference
    from_file = result.from_file
    changes = result.differences
    violations = list(result.violations or ())

    after_goal = scenario.planning.after_goal
    names = [spec.name for spec in scenario.objects]
    colours = {name: figures.colour(i) for i, name in enumerate(names)}
    motions = {spec.name: object_motion(spec, plan.object(spec.name).samples, after_goal)
               for spec in scenario.objects}

    actors = [Actor(spec.name, spec.controllable, spec.radius, colours[spec.name],
                    _path_points(spec), motions[spec.name]) for spec in scenario.objects]
    frames = frame_times(actors)
    conflicts = _conflict_marks(result.conflicts)

    sections, markers = [], []
    for spec in scenario.controllable():
        shown = plan.object(spec.name)
        section = _Section(spec.name, _anchor(spec.name), shown.status, shown.reason,
                           changed=changes.get(spec.name))
        ref_obj = reference.object(spec.name) if reference is not None else None
        for leg_index, view in enumerate(_stg_views(result, spec, shown, ref_obj,
                                                    colours[spec.name])):
            uri, amap = figures.stg_figure(view, colours)
            marker_id = f"stg-marker-{section.anchor}-{leg_index}"
            section.stgs.append({"uri": uri, "title": view.title, "map": amap,
                                 "marker_id": marker_id, "colour": colours[spec.name]})
            markers.append({"id": marker_id, "object": names.index(spec.name),
                            "map": amap.to_dict()})
        changed = section.changed is not None and section.changed.changed
        section.motion_uri = figures.motion_figure(
            shown.samples, spec.speed, spec.v_min, spec.v_max, spec.a_max,
            reference=ref_obj.samples if (ref_obj is not None and changed) else None)
        section.clearance_uri = figures.clearance_figure(
            _clearance_curves(scenario, spec, motions, colours))
        sections.append(section)

    context = {
        "title": f"tigrid report: {scenario.name}",
        "scenario": scenario,
        "plan": plan,
        "plan_file": result.plan_file,
        "from_file": from_file,
        "settings": plan.settings_dict(),
        "generated": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "tigrid_version": __version__,
        "workspace": Markup(workspace_svg(actors, conflicts)),
        "conflicts": conflicts,
        "legend": [{"name": a.name, "colour": a.colour, "controllable": a.controllable,
                    "radius": a.radius} for a in actors],
        "sections": sections,
        "timeline": _json_for_script(timeline_data(actors, frames, markers)),
        "n_frames": len(frames),
        "summary": Markup(_html_table(summary_table(scenario, plan, changes))),
        "changes": [c for c in changes.values() if c.changed],
        "compared": reference is not None,
        "violations": violations,
        "verified": result.violations is not None,
        "verify_s": result.timings.get("verify_s", math.nan),
        "timings": Markup(_html_table(timings_table(result))),
        "agreement": (Markup(_html_table(agreement_table(result.agreement)))
                      if result.agreement else None),
        "agreement_max": _max_diff(result.agreement),
    }
    context["build_s"] = time.perf_counter() - started
    return context


def render(context: dict[str, Any]) -> str:
    """The page's HTML from a :func:`collect` context."""
    return environment().get_template("report.html.j2").render(**context)


def environment() -> jinja2.Environment:
    """The jinja2 environment of the package's templates (report and scaling page)."""
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("tigrid.report", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = _num
    return env


# -- the data --------------------------------------------------------------------------


def _conflict_marks(conflicts) -> list[ConflictMark]:
    """Nominal conflicts, each marked midway between the two centres at closest approach."""
    return [ConflictMark(c.a, c.b, c.t_closest, (c.pos_a[0] + c.pos_b[0]) / 2,
                         (c.pos_a[1] + c.pos_b[1]) / 2) for c in conflicts]


def _path_points(spec) -> np.ndarray:
    path = path_of(spec)
    n = 2 if path.is_straight() else 240
    return path.position(np.linspace(0.0, path.length, n))


def _stg_views(result: Run, spec, shown, ref_obj, colour: str) -> list[figures.StgView]:
    """One view per leg; an object without legs gets its whole-path STG."""
    planned = (shown.samples.t, shown.samples.s)
    reference = None
    if ref_obj is not None:
        reference = (ref_obj.samples.t, ref_obj.samples.s)
    path = path_of(spec)
    subtasks = dict(path.subtasks)
    label = "speed path from the plan file" if ref_obj is not None else "planned speed path"
    if shown.status is Status.INFEASIBLE:
        label = "nominal motion, kept (infeasible)"
    entries = [(leg.stg, leg.T, leg.speed_path, leg.solver)
               for leg in result.legs.get(spec.name, ())]
    if not entries:
        # Unchanged and infeasible objects keep no legs: draw their whole-path STG.
        entries = [(result.whole_path[spec.name], None, None, None)]
    views = []
    for n, (stg, T, traced, solver) in enumerate(entries):
        s_end = float(stg.s[-1])
        arrive = next((a for s, a in subtasks.items() if abs(s - s_end) <= stg.ds), None)
        if arrive is None:
            arrive = shown.desired_arrival if n == len(entries) - 1 else float(stg.t[0])
        last = n == len(entries) - 1
        reason = shown.reason if (shown.status is Status.INFEASIBLE and last) else None
        title = f"{spec.name}: STG" + (f", leg {n + 1} of {len(entries)}" if len(entries) > 1
                                       else "")
        if solver:
            title += f" (T by {solver})"
        elif shown.status is Status.UNCHANGED:
            title += " (nominal speed is safe: kept, no front solved)"
        views.append(figures.StgView(
            title=title, stg=stg, T=T, traced=traced, planned=planned,
            start=(float(stg.t[0]), float(stg.s[0])), goal=(float(arrive), s_end),
            v0=spec.speed, v_min=spec.v_min or 0.0, v_max=spec.v_max, colour=colour,
            reason=reason, blocking=_named_in(reason, stg.obstacle_names),
            reference=reference if (ref_obj is not None) else None,
            planned_label=label))
    return views


def _named_in(text: str | None, names) -> tuple[str, ...]:
    if not text:
        return ()
    return tuple(n for n in names if re.search(rf"(?<![\w]){re.escape(n)}(?![\w])", text))


def _clearance_curves(scenario: Scenario, spec, motions, colours) -> list:
    """Clearance of ``spec`` against each object it must avoid, while both are present."""
    me = motions[spec.name]
    t = np.linspace(me.t_start, me.t_end, 800)
    curves = []
    for other in scenario.avoided_by(spec):
        m = motions[other.name]
        d = np.hypot(*(me.position(t) - m.position(t)).T) - (spec.radius + other.radius)
        c = np.where(me.present(t) & m.present(t), d, np.nan)
        if np.isfinite(c).any():
            curves.append((other.name, t, c, colours[other.name]))
    return curves


def summary_table(scenario: Scenario, plan: Plan, changes: Mapping[str, Difference]
                  ) -> pd.DataFrame:
    """One row per object: status, desired and actual arrival, delay, max |a|, clearance."""
    rows = []
    for spec in scenario.objects:
        obj = plan.object(spec.name)
        a = np.asarray(obj.samples.a, float)
        row = {
            "object": spec.name,
            "priority": spec.priority if spec.controllable else "-",
            "status": obj.status.value,
            "desired arrival [s]": obj.desired_arrival,
            "arrival [s]": obj.arrival,
            "delay [s]": obj.arrival - obj.desired_arrival,
            "max |a|": float(np.max(np.abs(a[:-1]))) if a.size > 1 else 0.0,
            "min clearance": obj.min_clearance if spec.controllable else math.nan,
        }
        if changes:
            row["changed vs fresh plan"] = changes[spec.name].what or "no"
        row["reason"] = obj.reason or ""
        rows.append(row)
    return pd.DataFrame(rows)


_TIMING_LABELS = (("stg_s", "STG"), ("solve_s", "Eikonal solve"), ("trace_s", "trace"),
                  ("profile_s", "profile"), ("verify_s", "verify"), ("total_s", "total"))


def timings_table(result: Run) -> pd.DataFrame:
    """The planner's stage timings, then the orchestration's, in pipeline order."""
    planned = result.background
    solver = planned.settings.solver.value if planned.settings else ""
    where = "fresh plan (background)" if result.from_file else "planning"
    rows = []
    known = dict(_TIMING_LABELS)
    order = [key for key, _ in _TIMING_LABELS if key in planned.timings]
    for key in order + [key for key in planned.timings if key not in known]:
        label = known.get(key, key.removesuffix("_s"))
        if key == "solve_s" and solver:
            label += f" ({solver})"
        rows.append({"stage": label, "seconds": planned.timings[key], "where": where})
    if result.agreement:
        for name in ("relax", "fmm"):
            rows.append({"stage": f"Eikonal solve: {name}",
                         "seconds": sum(getattr(r, f"{name}_s") for r in result.agreement),
                         "where": "re-solved for this report: every leg, warm (second call)"})
    if "verify_s" in result.timings:
        rows.append({"stage": "verify", "seconds": result.timings["verify_s"],
                     "where": "this report"})
    return pd.DataFrame(rows)


def agreement_table(agreement) -> pd.DataFrame:
    """One row per leg: grid, both solvers' times and iterations, their largest difference."""
    return pd.DataFrame([{
        "object": r.object, "leg": r.leg, "grid (s x t)": f"{r.shape[0]} x {r.shape[1]}",
        "relax [s]": r.relax_s, "relax first call [s]": r.relax_first_s,
        "relax sweeps": r.relax_sweeps,
        "fmm [s]": r.fmm_s, "fmm first call [s]": r.fmm_first_s, "fmm pops": r.fmm_pops,
        "finite cells": r.finite_cells, "same finite cells": r.same_finite_cells,
        "max |T_relax - T_fmm|": r.max_diff} for r in agreement])


def _max_diff(agreement) -> float:
    diffs = [r.max_diff for r in agreement if math.isfinite(r.max_diff)]
    return max(diffs) if diffs else math.nan


# -- rendering helpers -------------------------------------------------------------------


def _html_table(df: pd.DataFrame) -> str:
    return df.to_html(index=False, border=0, classes="table", na_rep="-",
                      float_format=lambda v: _num(v), escape=True)


def _num(value: Any, digits: int = 4) -> str:
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            return "-" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return f"{value:.{digits}g}"
    return str(value)


def _json_for_script(data: Any) -> Markup:
    # "</" must not appear inside <script>; JSON allows "<\/".
    return Markup(json.dumps(data, separators=(",", ":")).replace("</", "<\\/"))


def _anchor(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "-", name)
