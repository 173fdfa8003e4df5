"""A plan's samples as rows, for ``tigrid export``: CSV or JSON, one row per sample per object.

Both formats are written in pieces, one per object, so that a fleet's export (the dense
128-robot fleet: 6.7 million rows) is never one string in memory. Each number is written as
the plan file has it (:meth:`tigrid.model.plan.Samples.json_lists`: the shortest text that
reads back as the same double), each whole column at once: one ``repr`` per number, as a
row-by-row writer makes, was most of the time of an export.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator

from tigrid.model.plan import Plan, Samples

FORMATS = ("csv", "json")


def columns(plan: Plan) -> list[str]:
    """``object``, then every samples key that all of the plan's objects carry (a plan file
    may lack ``heading`` and ``j``)."""
    return ["object", *(key for key in Samples.KEYS
                        if all(getattr(obj.samples, key) is not None for obj in plan.objects))]


def export_chunks(plan: Plan, fmt: str) -> Iterator[bytes]:
    """The export's UTF-8 text in pieces: CSV (one header line, names quoted where CSV needs
    it) or JSON (``scenario``, ``units``, ``columns`` with each column's unit, then
    ``rows``, one row object per line).

    Raises
    ------
    ValueError
        An unknown format, or a sample that is not finite (at the object's turn).
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}: one of {', '.join(FORMATS)}")
    keys = columns(plan)
    return _csv(plan, keys) if fmt == "csv" else _json(plan, keys)


def _numbers(obj, keys: list[str]) -> list[list[bytes]]:
    """Each of ``keys``' samples of ``obj`` as one JSON number text per sample."""
    lists = dict(obj.samples.json_lists(repr(obj.name)))
    return [lists[key][1:-1].split(b",") for key in keys]


def _csv(plan: Plan, keys: list[str]) -> Iterator[bytes]:
    yield (",".join(keys) + "\n").encode()
    for obj in plan.objects:
        field = io.StringIO()
        csv.writer(field, lineterminator="").writerow([obj.name])
        row = field.getvalue().encode().replace(b"%", b"%%") + b",%s" * (len(keys) - 1) + b"\n"
        yield b"".join(row % values for values in zip(*_numbers(obj, keys[1:]), strict=True))


def _json(plan: Plan, keys: list[str]) -> Iterator[bytes]:
    units = plan.units.columns()
    head = {"scenario": plan.scenario, "units": plan.units.to_dict(),
            "columns": {key: units[key] for key in keys if key in units}}
    yield json.dumps(head).encode()[:-1] + b', "rows": ['
    for n, obj in enumerate(plan.objects):
        # A row is {"object": NAME, "t": T, ...}, laid out as json.dumps lays it out.
        name = json.dumps(obj.name).encode().replace(b"%", b"%%")
        row = b'{"object": ' + name + b"".join(b', "%s": %%s' % key.encode()
                                               for key in keys[1:]) + b"}"
        rows = (row % values for values in zip(*_numbers(obj, keys[1:]), strict=True))
        # One row per line: a diff or a line-oriented reader sees one sample per line.
        yield (b"\n" if n == 0 else b",\n") + b",\n".join(rows)
    yield b"\n]}\n"
