"""tigrid's renderers: functions of results that tigrid already planned, checked and
measured, which they only draw.

- :mod:`tigrid.report.scenario`: the per-scenario report (``tigrid report``);
- :mod:`tigrid.report.batch`: a batch study's page (``tigrid batch``);
- :mod:`tigrid.report.figures` and :mod:`tigrid.report.timeline`: the figures and the
  animated workspace they share; the scaling study's page is rendered by
  :mod:`tigrid.study.scaling` with the same templates.

This package module only holds the jinja2 environment of the templates in ``templates/``,
so that a page that needs no planning (the batch page) imports none.
"""

from __future__ import annotations

import math
from typing import Any

import jinja2
import numpy as np

__all__ = ["environment"]


def environment() -> jinja2.Environment:
    """The jinja2 environment of the package's templates (report, batch and scaling page)."""
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("tigrid.report", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = _num
    return env


def _num(value: Any, digits: int = 4) -> str:
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            return "-" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        text = f"{value:.{digits}g}"
        return text.lstrip("-") if float(text) == 0 else text
    return str(value)
