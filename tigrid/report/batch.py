"""The page of a batch study (``DIR/index.html``): rendering only.

Its input is the study's tables (``tigrid.study.batch``: the results, one row per task and
controllable object, and the summary by parameter combination); figures are matplotlib
SVG inlined as ``data:`` URIs, so the page travels alone like the scenario report.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pandas as pd
from markupsafe import Markup

from tigrid.report import environment
from tigrid.report.figures import colour, new_figure, to_data_uri

_OK = ("planned", "unchanged")
_STAGES = ("stg_s", "solve_s", "trace_s", "profile_s", "verify_s")
_SLOWEST = 10
_MAX_CURVES = 10  # ECDFs of more combinations than this are unreadable; the table has all


def render_batch_page(results: pd.DataFrame, summary: pd.DataFrame, commands: dict[str, str],
                      *, total_tasks: int, command: str = "", wall_s: float = math.nan) -> str:
    """The page's HTML.

    Parameters
    ----------
    results, summary : DataFrame
        The study's tables.
    commands : dict
        Task id -> the command that reports that task alone.
    total_tasks : int
        Tasks in the batch (finished or not).
    command, wall_s
        The batch's command line and wall time, for the header.
    """
    tasks = results.drop_duplicates("task")
    failed = tasks[tasks["status"] == "failed"]
    slowest = tasks.dropna(subset=["task_s"]).nlargest(_SLOWEST, "task_s")
    ok = results[results["status"].isin(_OK)]
    context = {
        "title": "tigrid batch study",
        "generated": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "command": command,
        "wall_s": wall_s,
        "total_tasks": total_tasks,
        "finished": len(tasks),
        "failed_count": len(failed),
        "objects": len(results),
        "success_rate": len(ok) / len(results) if len(results) else math.nan,
        "summary": _table(summary),
        "delay_uri": _ecdf_figure(ok, "delay", "delay: arrival - desired arrival (s)")
        if len(ok) else None,
        "clearance_uri": _ecdf_figure(ok.dropna(subset=["min_clearance"]), "min_clearance",
                                      "min clearance: distance - (R_i + R_j) (length units)")
        if ok["min_clearance"].notna().any() else None,
        "timing_uri": _timing_figure(tasks) if tasks["task_s"].notna().any() else None,
        "slowest": _task_rows(slowest, commands),
        "failed": _task_rows(failed, commands),
    }
    return environment().get_template("batch.html.j2").render(**context)


def _table(df: pd.DataFrame) -> Markup:
    return Markup(df.to_html(index=False, border=0, classes="table", na_rep="-",
                             float_format=lambda v: f"{v:.3g}"))


def _task_rows(tasks: pd.DataFrame, commands: dict[str, str]) -> list[dict]:
    return [{"task": r.task, "scenario": r.scenario, "params": r.params or "-",
             "status": r.status, "reason": r.reason if isinstance(r.reason, str) else "",
             "task_s": r.task_s, "worker": r.worker, "command": commands.get(r.task, "")}
            for r in tasks.itertuples()]


def _combinations(frame: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    groups = list(frame.groupby("params", sort=False, dropna=False))
    return [(label or "(scenario values)", g) for label, g in groups[:_MAX_CURVES]]


def _ecdf_figure(frame: pd.DataFrame, column: str, xlabel: str) -> str:
    """The empirical CDF of ``column`` per parameter combination."""
    fig = new_figure(7.0, 3.6)
    ax = fig.add_subplot(1, 1, 1)
    for i, (label, group) in enumerate(_combinations(frame)):
        values = np.sort(group[column].to_numpy(float))
        if values.size:
            share = np.arange(1, values.size + 1) / values.size
            ax.step(values, share, where="post", color=colour(i), label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("share of objects")
    ax.set_ylim(0, 1.02)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return to_data_uri(fig)


def _timing_figure(tasks: pd.DataFrame) -> str:
    """A histogram of seconds per task, and the median of each planning stage."""
    fig = new_figure(7.0, 3.2)
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    seconds = tasks["task_s"].dropna().to_numpy(float)
    left.hist(seconds, bins=min(30, max(5, seconds.size // 4)), color=colour(0))
    left.set_xlabel("seconds per task (on its worker)")
    left.set_ylabel("tasks")
    planned = tasks.dropna(subset=["total_s"])
    medians = [float(planned[s].median()) * 1e3 if len(planned) else 0.0 for s in _STAGES]
    right.barh([s.removesuffix("_s") for s in _STAGES], medians, color=colour(1))
    right.invert_yaxis()
    right.set_xlabel("median ms per task")
    right.set_title("planning stages", fontsize=9)
    for ax in (left, right):
        ax.grid(True, lw=0.3, axis="x")
    fig.tight_layout()
    return to_data_uri(fig)
