"""The per-scenario report: one self-contained HTML file that shows what tigrid planned.

Data is collected first (:func:`collect`) and rendered with one explicit context through
the jinja2 template shipped in ``templates/``; figures are matplotlib SVG inlined as
``data:`` URIs, the workspace is inline SVG that the page's timeline script animates, and
the CSS and script are inlined too, so ``index.html`` travels alone.

A plan read from a file has no legs (STG, T, traced path). Its report then plans the
scenario afresh with the file's settings, draws the fresh STGs as background with the
file's samples on top, and lists what differs between the two.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import pandas as pd
from markupsafe import Markup

from tigrid.check.conflicts import nominal_conflicts
from tigrid.check.verify import object_motion, verify_plan
from tigrid.errors import PlanFileError
from tigrid.files import write_atomic
from tigrid.model.geometry import path_of
from tigrid.model.plan import Plan, Status
from tigrid.model.scenario import Regions, Scenario
from tigrid.report import figures
from tigrid.report.timeline import Actor, ConflictMark, frame_times, timeline_data, workspace_svg

__all__ = ["build_report", "collect", "compare_plans", "environment", "render"]

# Samples that differ by less than this (relative to the path length) are the same plan.
_SAME_RTOL = 1e-6
_PLAN_SETTINGS = ("solver", "objective", "regions", "ds")


def build_report(scenario: Scenario, plan: Plan, out_dir: str | os.PathLike, *,
                 reference: Plan | None = None, plan_file: str | None = None) -> Path:
    """Write ``out_dir/index.html`` for ``plan`` of ``scenario`` and return its path.

    Parameters
    ----------
    scenario, plan
        The scenario and its plan: from ``tigrid.plan`` (with legs) or read from a file.
    out_dir
        Created if missing; only ``index.html`` is written in it (atomically).
    reference
        A fresh plan of the same scenario to draw the STGs from and to compare with;
        planned here when ``plan`` carries no legs and none is given.
    plan_file
        Where ``plan`` was read from, shown on the page.
    """
    context = collect(scenario, plan, reference=reference, plan_file=plan_file)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = out / "index.html"
    write_atomic(target, render(context))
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


def collect(scenario: Scenario, plan: Plan, *, reference: Plan | None = None,
            plan_file: str | None = None) -> dict[str, Any]:
    """Everything the template shows, as one dict (figures already rendered)."""
    started = time.perf_counter()
    _check_objects(scenario, plan, plan_file)
    # A fresh plan keeps legs for every planned object; a plan read from a file has none.
    from_file = plan_file is not None or reference is not None or any(
        obj.status is Status.PLANNED and not obj.legs for obj in plan.objects)
    if from_file and reference is None:
        reference = _replan(scenario, plan)
    background = reference if from_file else plan
    changes = compare_plans(scenario, plan, reference) if reference is not None else {}

    after_goal = scenario.planning.after_goal
    names = [spec.name for spec in scenario.objects]
    colours = {name: figures.colour(i) for i, name in enumerate(names)}
    motions = {spec.name: object_motion(spec, plan.object(spec.name).samples, after_goal)
               for spec in scenario.objects}

    t0 = time.perf_counter()
    violations = verify_plan(scenario, plan)
    verify_s = time.perf_counter() - t0

    actors = [Actor(spec.name, spec.controllable, spec.radius, colours[spec.name],
                    _path_points(spec), motions[spec.name]) for spec in scenario.objects]
    frames = frame_times(actors)
    conflicts = _conflict_marks(scenario)

    sections, markers = [], []
    for spec in scenario.controllable():
        shown = plan.object(spec.name)
        section = _Section(spec.name, _anchor(spec.name), shown.status, shown.reason,
                           changed=changes.get(spec.name))
        legs = background.object(spec.name).legs
        ref_obj = reference.object(spec.name) if from_file else None
        for leg_index, view in enumerate(_stg_views(scenario, plan, spec, shown, legs, ref_obj,
                                                        colours[spec.name])):
            uri, amap = figures.stg_figure(view, colours)
            marker_id = f"stg-marker-{section.anchor}-{leg_index}"
            section.stgs.append({"uri": uri, "title": view.title, "map": amap,
                                 "marker_id": marker_id, "colour": colours[spec.name]})
            markers.append({"id": marker_id, "object": names.index(spec.name),
                            "map": amap.to_dict()})
        changed = section.changed is not None and section.changed["changed"]
        section.motion_uri = figures.motion_figure(
            shown.samples, spec.speed, spec.v_min, spec.v_max, spec.a_max,
            reference=ref_obj.samples if (ref_obj is not None and changed) else None)
        section.clearance_uri = figures.clearance_figure(
            _clearance_curves(scenario, spec, motions, colours))
        sections.append(section)

    agreement = solver_agreement(background)
    context = {
        "title": f"tigrid report: {scenario.name}",
        "scenario": scenario,
        "plan": plan,
        "plan_file": plan_file,
        "from_file": from_file,
        "settings": plan.settings,
        "generated": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "tigrid_version": _version(),
        "workspace": Markup(workspace_svg(actors, conflicts)),
        "conflicts": conflicts,
        "legend": [{"name": a.name, "colour": a.colour, "controllable": a.controllable,
                    "radius": a.radius} for a in actors],
        "sections": sections,
        "timeline": _json_for_script(timeline_data(actors, frames, markers)),
        "n_frames": len(frames),
        "summary": Markup(_html_table(summary_table(scenario, plan, changes))),
        "changes": [c for c in changes.values() if c["changed"]],
        "compared": bool(changes),
        "violations": violations,
        "verify_s": verify_s,
        "timings": Markup(_html_table(timings_table(plan, agreement, verify_s))),
        "agreement": Markup(_html_table(agreement["table"])) if agreement["rows"] else None,
        "agreement_max": agreement["max"],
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


def _replan(scenario: Scenario, plan: Plan) -> Plan:
    """Plan ``scenario`` afresh with the settings ``plan`` was made with."""
    import tigrid

    options = {key: plan.settings[key] for key in _PLAN_SETTINGS
               if plan.settings.get(key) is not None}
    return tigrid.plan(scenario, **options)


def _check_objects(scenario: Scenario, plan: Plan, plan_file: str | None) -> None:
    names = [spec.name for spec in scenario.objects]
    missing = [name for name in names if name not in {obj.name for obj in plan.objects}]
    if missing:
        raise PlanFileError(f"{plan_file or 'the plan'}: no entry for object "
                            f"'{missing[0]}' of {scenario.source}")


def compare_plans(scenario: Scenario, shown: Plan, reference: Plan) -> dict[str, dict]:
    """Per object of ``scenario``: whether ``shown`` differs from ``reference``, and how.

    Samples are compared as motions (s at the union of both sample times), so a plan
    resampled at another ``sample_dt`` but describing the same motion is unchanged.
    """
    after_goal = scenario.planning.after_goal
    out = {}
    for spec in scenario.objects:
        obj, ref = shown.object(spec.name), reference.object(spec.name)
        t = np.union1d(obj.samples.t, ref.samples.t)
        s_a = object_motion(spec, obj.samples, after_goal).s(t)
        s_b = object_motion(spec, ref.samples, after_goal).s(t)
        max_ds = float(np.max(np.abs(s_a - s_b)))
        scale = max(float(np.max(np.abs(ref.samples.s))), 1.0)
        d_arrival = obj.arrival - ref.arrival
        what = []
        if obj.status != ref.status:
            what.append(f"status {ref.status} -> {obj.status}")
        if max_ds > _SAME_RTOL * scale:
            what.append(f"s differs by up to {max_ds:.4g}")
        if abs(d_arrival) > _SAME_RTOL * max(abs(ref.arrival), 1.0):
            what.append(f"arrival {d_arrival:+.4g} s")
        v_diff = float(np.max(np.abs(np.interp(t, obj.samples.t, obj.samples.v)
                                     - np.interp(t, ref.samples.t, ref.samples.v))))
        if v_diff > _SAME_RTOL * max(float(np.max(np.abs(ref.samples.v))), 1.0):
            what.append(f"v differs by up to {v_diff:.4g}")
        out[obj.name] = {"object": obj.name, "changed": bool(what), "what": "; ".join(what),
                         "max_ds": max_ds, "d_arrival": d_arrival, "max_dv": v_diff}
    return out


def _conflict_marks(scenario: Scenario) -> list[ConflictMark]:
    """Nominal conflicts, each marked midway between the two centres at closest approach."""
    return [ConflictMark(c.a, c.b, c.t_closest, (c.pos_a[0] + c.pos_b[0]) / 2,
                         (c.pos_a[1] + c.pos_b[1]) / 2) for c in nominal_conflicts(scenario)]


def _path_points(spec) -> np.ndarray:
    path = path_of(spec)
    n = 2 if path.is_straight() else 240
    return path.position(np.linspace(0.0, path.length, n))


def _stg_views(scenario: Scenario, plan: Plan, spec, shown, legs, ref_obj,
               colour: str) -> list[figures.StgView]:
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
    entries = [(leg.stg, leg.T, leg.speed_path, leg.solver) for leg in legs]
    if not entries:
        # Unchanged and infeasible objects keep no legs: draw their whole-path STG.
        entries = [(_stg_without_leg(scenario, spec, plan), None, None, None)]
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


def _stg_without_leg(scenario: Scenario, spec, plan: Plan):
    """The whole-path STG of ``spec`` among the plan's motions of what it must avoid, at
    the planner's default resolution and horizon."""
    from tigrid.planning.stg import build_stg, default_ds, default_horizon

    after_goal = scenario.planning.after_goal
    obstacles = [object_motion(o, plan.object(o.name).samples, after_goal)
                 for o in scenario.avoided_by(spec)]
    path = path_of(spec)
    ds = plan.settings.get("ds") or scenario.planning.ds or default_ds(
        path.length, min([spec.radius] + [o.radius for o in obstacles]))
    horizon = scenario.planning.horizon or default_horizon(
        path.length, spec.speed, spec.start_time, plan.object(spec.name).desired_arrival,
        obstacles)
    return build_stg(path, spec.radius, spec.speed, spec.v_min, spec.v_max, obstacles,
                     t0=spec.start_time, horizon=horizon, ds=ds,
                     regions=Regions(plan.settings.get("regions") or scenario.planning.regions))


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


def summary_table(scenario: Scenario, plan: Plan, changes: dict[str, dict]) -> pd.DataFrame:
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
            row["changed vs fresh plan"] = changes[spec.name]["what"] or "no"
        row["reason"] = obj.reason or ""
        rows.append(row)
    return pd.DataFrame(rows)


_TIMING_LABELS = (("stg_s", "STG"), ("solve_s", "Eikonal solve"), ("trace_s", "trace"),
                  ("profile_s", "profile"), ("verify_s", "verify"), ("total_s", "total"))


def timings_table(plan: Plan, agreement: dict, verify_s: float) -> pd.DataFrame:
    """The plan's stage timings, the two solvers' times here and this report's verify."""
    solver = plan.settings.get("solver", "")
    rows = []
    known = dict(_TIMING_LABELS)
    order = [key for key, _ in _TIMING_LABELS if key in plan.timings]
    for key in order + [key for key in plan.timings if key not in known]:
        value = plan.timings[key]
        label = known.get(key, key.removesuffix("_s"))
        if key == "solve_s" and solver:
            label += f" ({solver})"
        rows.append({"stage": label, "seconds": value, "where": "planning"})
    for name in ("relax", "fmm"):
        if agreement["rows"]:
            rows.append({"stage": f"Eikonal solve: {name}",
                         "seconds": sum(r[f"{name} [s]"] for r in agreement["rows"]),
                         "where": "re-solved for this report: every leg, warm (second call)"})
    rows.append({"stage": "verify", "seconds": verify_s, "where": "this report"})
    return pd.DataFrame(rows)


def solver_agreement(plan: Plan) -> dict:
    """Solve each leg's STG with both solvers; max |T_relax - T_fmm| over finite cells.

    The speed and the source are the ones the planner gave the solver for that leg. Each
    solver runs twice per leg: the first
    call (field allocation for the shape, kernel compilation) and the timed second one are
    reported apart.
    """
    from tigrid.planning.eikonal import solve

    rows = []
    for obj in plan.objects:
        for n, leg in enumerate(obj.legs):
            speed = leg.speed
            if not speed.any():
                continue
            row = {"object": obj.name, "leg": n + 1,
                   "grid (s x t)": f"{leg.T.shape[0]} x {leg.T.shape[1]}"}
            result = {}
            for name in ("relax", "fmm"):
                first = time.perf_counter()
                solve(speed, leg.source, leg.stg.spacing, solver=name)
                first = time.perf_counter() - first
                result[name], info = solve(speed, leg.source, leg.stg.spacing, solver=name,
                                           return_info=True)
                row[f"{name} [s]"] = float(info["seconds"])
                row[f"{name} first call [s]"] = first
                row[f"{name} {'sweeps' if name == 'relax' else 'pops'}"] = info["iterations"]
            Tr, Tf = result["relax"], result["fmm"]
            both = np.isfinite(Tr) & np.isfinite(Tf)
            row["finite cells"] = int(both.sum())
            row["same finite cells"] = bool(np.array_equal(np.isfinite(Tr), np.isfinite(Tf)))
            row["max |T_relax - T_fmm|"] = (float(np.max(np.abs(Tr[both] - Tf[both])))
                                           if both.any() else math.nan)
            rows.append(row)
    diffs = [r["max |T_relax - T_fmm|"] for r in rows if math.isfinite(r["max |T_relax - T_fmm|"])]
    return {"rows": rows, "table": pd.DataFrame(rows),
            "max": max(diffs) if diffs else math.nan}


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


def _version() -> str:
    import tigrid

    return tigrid.__version__


