"""The report as a new user reads it (issue 8, point 9): what can be checked from the HTML
and from the figures' SVG (matplotlib writes each text as a comment before its glyphs, and
each drawn element carries a gid)."""

from __future__ import annotations

import base64
import json
import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from htmlpage import parse_html, records

import tigrid
from tigrid.check.verify import object_motion
from tigrid.report import figures
from tigrid.report.scenario import build_report
from tigrid.units import Units

SVG = "{http://www.w3.org/2000/svg}"
NUMBER = re.compile(r"^−?\d+\.\d{2}$")


@pytest.fixture(scope="module")
def report(scenarios_dir, tmp_path_factory):
    """(run, parsed page) per scenario file, built once per module."""
    cache = {}

    def get(name):
        if name not in cache:
            result = tigrid.run(tigrid.load_scenario(scenarios_dir / name))
            path = build_report(result, tmp_path_factory.mktemp("report"))
            cache[name] = (result, parse_html(path.read_text()))
        return cache[name]

    return get


def _tree(img) -> ET.Element:
    """The figure's SVG as an ElementTree, comments (the texts) kept."""
    src = img.get("src")
    text = base64.b64decode(src.split(",", 1)[1]).decode("utf-8")
    return ET.fromstring(text, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))


def _texts(node: ET.Element) -> list[str]:
    return [n.text.strip() for n in node.iter() if n.tag is ET.Comment]


def _by_id(tree: ET.Element, prefix: str) -> list[ET.Element]:
    return [n for n in tree.iter() if (n.get("id") or "").startswith(prefix)]


def _axes(tree: ET.Element):
    """(axis label, tick labels) of every axis of a figure."""
    for axis in _by_id(tree, "matplotlib.axis_"):
        ticks = [t for tick in axis if (tick.get("id") or "").startswith(("xtick_", "ytick_"))
                 for t in _texts(tick)]
        labels = [t for child in axis if (child.get("id") or "").startswith("text_")
                  for t in _texts(child)]
        yield labels, ticks


def _legend(tree: ET.Element) -> list[str]:
    return [t for legend in _by_id(tree, "legend_") for t in _texts(legend)]


def _images(page):
    return [img for img in page.find_all("img") if img.get("src", "").startswith("data:")]


def _stroke(tree: ET.Element, gid: str) -> dict[str, str]:
    (group,) = [n for n in tree.iter() if n.get("id") == gid]
    path = next(n for n in group.iter() if n.tag == SVG + "path")
    pairs = [part.split(":", 1) for part in path.get("style", "").split(";") if ":" in part]
    return {key.strip(): value.strip() for key, value in pairs}


SCENARIOS = ("paper_example2.toml", "infeasible_start.toml", "composite_path.toml",
             "crowded.toml")


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_axis_has_a_label_with_a_unit_and_no_negative_zero(report, name):
    _, page = report(name)
    for img in _images(page):
        tree = _tree(img)
        for labels, ticks in _axes(tree):
            if not ticks:  # the motion figure's upper x axis is shared, unlabelled
                continue
            assert labels and re.search(r"\[[^\]]+\]", labels[0]), (img.get("alt"), labels)
            assert not [t for t in ticks if re.fullmatch(r"[−-]0(\.0+)?", t)], ticks
    workspace = page.find("svg", id="workspace")
    texts = [t.text() for t in workspace.find_all("text")]
    assert "x [m]" in texts and "y [m]" in texts
    assert not [t for t in texts if re.fullmatch(r"[−-]0(\.0+)?", t)]


def test_T_contours_are_labelled_in_seconds(report):
    result, page = report("paper_example2.toml")
    section = page.find("section", id="object-object1")
    (img,) = [div.find("img") for div in section.find_all("div", cls="stg")]
    tree = _tree(img)
    assert _by_id(tree, "stg-T-contours")
    (axes,) = _by_id(tree, "axes_1")
    values = [float(t.removesuffix(" s")) for t in _texts(axes)
              if re.fullmatch(r"\d+(\.\d+)? s", t)]
    assert len(values) >= 5
    (leg,) = result.legs["object1"]
    seconds = leg.T[np.isfinite(leg.T)] / result.scenario.object("object1").speed
    assert min(values) >= seconds.min() and max(values) <= seconds.max()
    assert max(values) > 0.5 * seconds.max()  # seconds, not normalised lengths


def test_goal_star_and_the_v_min_cone_edge_are_not_clipped(report):
    result, page = report("paper_example2.toml")
    data = json.loads(page.find("script", id="timeline-data").text())
    for div, marker in zip(page.find_all("div", cls="stg"), data["markers"], strict=True):
        tree = _tree(div.find("img"))
        for gid in ("stg-goal", "stg-cone-v_min"):
            (group,) = _by_id(tree, gid)
            assert not [n for n in group.iter() if n.get("clip-path")], gid
        # The axes reach below the leg's start, so the line s = s0 (v_min = 0) is inside.
        assert marker["map"]["s_range"][0] < 0


def test_v_max_and_v_min_have_distinct_styles_and_the_plan_its_object_colour(report):
    result, page = report("paper_example2.toml")
    names = [spec.name for spec in result.scenario.objects]
    for spec in result.scenario.controllable():
        colour = figures.colour(names.index(spec.name))
        section = page.find("section", id=f"object-{spec.name}")
        stg = _tree(section.find_all("div", cls="stg")[0].find("img"))
        motion = _tree(section.find("img", alt=f"{spec.name}: velocity and acceleration"))
        for tree, high, low in ((stg, "stg-cone-v_max", "stg-cone-v_min"),
                                (motion, "motion-v_max", "motion-v_min")):
            a, b = _stroke(tree, high), _stroke(tree, low)
            assert (a.get("stroke"), a.get("stroke-dasharray")) != \
                (b.get("stroke"), b.get("stroke-dasharray"))
        assert _stroke(stg, "stg-planned")["stroke"] == colour
        assert _stroke(motion, "motion-v")["stroke"] == colour
        assert any("±a_max" in t for t in _legend(motion))


def test_legends_list_only_what_is_drawn(report):
    result, page = report("infeasible_start.toml")
    section = page.find("section", id="object-robot")
    tree = _tree(section.find("div", cls="stg").find("img"))
    legend = _legend(tree)
    # The kept nominal motion is the planned line: no separate nominal-speed entry, no
    # T contours (no front was solved), and the motion is called what it is.
    assert not [t for t in legend if t.startswith(("nominal speed", "arrival time T",
                                                   "traced path"))]
    assert "nominal motion, kept (infeasible; collides)" in legend
    assert not _by_id(tree, "stg-T-contours") and not _by_id(tree, "stg-traced")
    for entry in legend:
        if entry.startswith("forbidden: "):
            assert entry.removeprefix("forbidden: ").split(" (")[0] in {
                o.name for o in result.scenario.avoided_by(result.scenario.object("robot"))}


def test_an_infeasible_colliding_object_is_never_beside_a_green_banner(report):
    _, page = report("infeasible_start.toml")
    banner = page.find("section", id="violations")
    assert "good" not in banner.classes and "bad" in banner.classes
    assert "collides with parked" in banner.text()
    assert "10.00 m inside the safety distance" in banner.text()
    section = page.find("section", id="object-robot")
    assert "collides with parked" in section.find("p", cls="collision").text()


def test_real_signs_and_no_ascii_stand_ins(report):
    _, page = report("composite_path.toml")
    texts = [page.text()] + [t for img in _images(page) for t in _texts(_tree(img))]
    assert not [t for t in texts if "+-" in t]
    assert "×" in page.find("details", id="grids").text()
    assert "×" in page.find("section", id="agreement").text()


def test_subtasks_are_marked_and_their_arrivals_listed(report):
    result, page = report("composite_path.toml")
    rows = records(page.find("div", id="subtasks"))
    samples = result.plan.object("robot").samples
    assert [r["object"] for r in rows] == ["robot", "robot"]
    assert [float(r["desired arrival [s]"]) for r in rows] == [18.0, 28.0]
    for row in rows:
        s_end = float(row["ends at s [m]"])
        reached = samples.t[np.argmax(samples.s >= s_end - 1e-3)]
        assert float(row["actual arrival [s]"]) == pytest.approx(reached, abs=0.01)
    section = page.find("section", id="object-robot")
    stgs = [_tree(div.find("img")) for div in section.find_all("div", cls="stg")]
    assert [any(t.startswith("desired arrival 18.00 s") for t in _legend(stgs[0])),
            any(t.startswith("desired arrival 28.00 s") for t in _legend(stgs[1]))] \
        == [True, True]
    motion = _tree(section.find("img", alt="robot: velocity and acceleration"))
    assert _by_id(motion, "motion-subtask-end-0") and _by_id(motion, "motion-subtask-end-1")
    assert "subtask end reached" in _legend(motion)


def test_conflict_labels_do_not_pile_up(report):
    _, page = report("crowded.toml")
    labels = page.find("svg", id="workspace").find_all("text", cls="conflict-label")
    assert len(labels) >= 4
    boxes = []
    for label in labels:
        x, y, size = (float(label.get(k)) for k in ("x", "y", "font-size"))
        boxes.append((x, y - size, x + 0.55 * size * len(label.text()), y))
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert min(a[2], b[2]) <= max(a[0], b[0]) or min(a[3], b[3]) <= max(a[1], b[1])


def test_the_point_of_minimum_clearance_is_annotated(report):
    result, page = report("paper_example2.toml")
    marks = {g.get("data-object"): g for g in
             page.find("svg", id="workspace").find_all("g", cls="min-clearance")}
    for spec in result.scenario.controllable():
        closest = result.closest[spec.name]
        obj = result.plan.object(spec.name)
        # The annotated point is the plan's minimum clearance.
        assert closest.clearance == pytest.approx(obj.min_clearance, abs=1e-6)
        title = marks[spec.name].find("title").text()
        assert closest.other in title and f"t = {closest.t:.2f} s" in title
        section = page.find("section", id=f"object-{spec.name}")
        tree = _tree(section.find("img", alt=f"{spec.name}: clearance over time"))
        assert _by_id(tree, "clearance-min")
        assert any(t.startswith(f"min {obj.min_clearance:.2f} m to {closest.other}")
                   for t in _texts(tree))


def test_figures_use_the_page_width_and_tables_one_precision(report):
    result, page = report("paper_example2.toml")
    for div in page.find_all("div", cls="stg"):
        assert float(div.find("img").get("width")) >= 1000
    rows = records(page.find("section", id="summary"))
    for row in rows:
        for key, value in row.items():
            if key.endswith("]") and value != "-":
                assert NUMBER.match(value), (key, value)


def test_the_header_shows_the_grids_the_plan_used(report):
    result, page = report("composite_path.toml")
    rows = records(page.find("details", id="grids"))
    legs = result.plan.object("robot").leg_grids
    assert len(rows) == len(legs) == 2
    for row, leg in zip(rows, legs, strict=True):
        assert row["grid (s × t)"] == f"{leg.n_s} × {leg.n_t}"
        assert float(row["ds [m]"]) == pytest.approx(leg.ds, abs=0.005)
        assert float(row["dt [s]"]) == pytest.approx(leg.dt, abs=5e-5)
        assert float(row["horizon [s]"]) == pytest.approx(leg.horizon, abs=0.005)
        # The profile stage's time for the leg, as the plan file records it.
        assert float(row["profile [ms]"]) == pytest.approx(1e3 * leg.profile_s, abs=0.005)


def test_a_matching_plan_file_is_good_news(scenarios_dir, tmp_path):
    scenario = tigrid.load_scenario(scenarios_dir / "paper_example1.toml")
    plan_file = tmp_path / "plan.json"
    tigrid.plan(scenario).plan.write(plan_file)
    page = parse_html(build_report(tigrid.run(scenario, plan_file=plan_file),
                                   tmp_path / "r").read_text())
    changes = page.find("section", id="changes")
    assert "good" in changes.classes and "match" in changes.text()
    assert math.isfinite(float(page.find("span", id="agreement-max").text()))


@pytest.fixture(scope="module")
def fleet_run():
    """A run of three dense-fleet robots, each avoiding 12 to 14 objects."""
    from tigrid.study.bench_plan import fleet_scenario

    return tigrid.run(fleet_scenario(3, "dense", obstacles_per_robot=4))


def test_a_fleets_figures_name_the_nearest_objects_and_sum_up_the_rest(fleet_run, tmp_path):
    # Beyond figures.NAMED the legends would list every object (a 128-robot fleet's,
    # hundreds).
    result = fleet_run
    scenario = result.scenario
    page = parse_html(build_report(result, tmp_path / "r").read_text())
    for spec in scenario.controllable():
        section = page.find("section", id=f"object-{spec.name}")
        avoided = scenario.avoided_by(spec)
        assert len(avoided) > figures.NAMED
        clearance = _tree(section.find("img", alt=f"{spec.name}: clearance over time"))
        named = {n.get("id").removeprefix("clearance-object-")
                 for n in _by_id(clearance, "clearance-object-")}
        assert len(named) == figures.NAMED
        # The named ones are the nearest (sampled as the figure samples them), and always
        # the object of the exact closest approach.
        near = result.closest[spec.name]
        assert near.other in named
        me = object_motion(spec, result.plan.object(spec.name).samples, "vanish")
        t = np.linspace(me.t_start, me.t_end, 800)
        nearest = {}
        for other in avoided:
            them = object_motion(other, result.plan.object(other.name).samples, "vanish")
            d = np.hypot(*(me.position(t) - them.position(t)).T) - spec.radius - other.radius
            nearest[other.name] = np.nanmin(np.where(me.present(t) & them.present(t), d,
                                                     np.nan))
        assert set(sorted(nearest, key=nearest.get)[:figures.NAMED - 1]) <= named
        legend = _legend(clearance)
        assert f"lowest of the {len(avoided) - figures.NAMED} other objects" in legend
        for stg in section.find("div", cls="stg").find_all("img"):
            entries = [e for e in _legend(_tree(stg)) if e.startswith("forbidden")]
            assert len(entries) == figures.NAMED + 1
            assert entries[-1].startswith("forbidden regions of ")


def test_column_steps_draw_every_column_exactly():
    rng = np.random.default_rng(4)
    n, width = 500, 0.2
    centres = 3.0 + width * np.arange(n)
    runs = np.repeat(rng.normal(size=40), rng.integers(1, 25, size=40))[:n]
    lo = np.resize(runs, n)
    hi = lo + np.repeat(rng.uniform(1, 2, size=n // 10), 10)
    lo[100:130] = hi[100:130] = np.nan
    lo[480:] = hi[480:] = 7.0  # a constant run just before the end, and before the gap:
    lo[90:100], hi[90:100] = 1.0, 2.0
    x, (lo_steps, hi_steps) = figures.column_steps(centres, width, lo, hi)
    assert x.size < n / 3
    # Each column lies within one step (its two corners) that holds its values.
    for c, want_lo, want_hi in zip(centres, lo, hi, strict=True):
        (k,) = np.flatnonzero((x[0::2] < c) & (c < x[1::2]))
        np.testing.assert_array_equal([lo_steps[2 * k], lo_steps[2 * k + 1],
                                       hi_steps[2 * k], hi_steps[2 * k + 1]],
                                      [want_lo, want_lo, want_hi, want_hi])
    # Drawn, the filled stretches are exactly the columns without NaN, edge to edge.
    fig = figures.new_figure(4, 3)
    ax = fig.add_subplot(1, 1, 1)
    spans = sorted((p.vertices[:, 0].min(), p.vertices[:, 0].max())
                   for p in ax.fill_between(x, lo_steps, hi_steps).get_paths())
    np.testing.assert_allclose(spans, [(centres[0] - width / 2, centres[99] + width / 2),
                                       (centres[130] - width / 2, centres[-1] + width / 2)])


def test_figures_rendered_in_worker_processes_are_the_same(fleet_run, monkeypatch):
    from tigrid.report import scenario as page_module

    result = fleet_run
    alone = page_module.collect(result)
    monkeypatch.setattr(page_module, "_FIGURES_PER_WORKER", 1)
    calls = []
    real = page_module.ProcessPoolExecutor

    def pool(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(page_module, "ProcessPoolExecutor", pool)
    shared = page_module.collect(result, processes=2)
    assert calls == [(2,)]
    for a, b in zip(alone["sections"], shared["sections"], strict=True):
        assert a.motion_uri == b.motion_uri and a.clearance_uri == b.clearance_uri
        assert [(s["uri"], s["map"]) for s in a.stgs] == [(s["uri"], s["map"]) for s in b.stgs]
    assert alone["timeline"] == shared["timeline"]


def _figure_tree(uri: str) -> ET.Element:
    text = base64.b64decode(uri.split(",", 1)[1]).decode("utf-8")
    return ET.fromstring(text, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))


def test_object_curves_keep_their_own_ids_whatever_the_objects_are_called():
    # Objects may be called what the figure calls its own lines ("zero", "min", "others").
    t = np.linspace(0.0, 10.0, 50)
    names = ["others", "zero", "min"] + [f"o{k}" for k in range(figures.NAMED + 2)]
    curves = [(name, t, np.full(t.size, 1.0 + k), figures.colour(k))
              for k, name in enumerate(names)]
    tree = _figure_tree(figures.clearance_figure(curves, units=Units()))
    ids = [n.get("id") for n in tree.iter() if (n.get("id") or "").startswith("clearance-")]
    assert len(ids) == len(set(ids))
    assert {i.removeprefix("clearance-object-") for i in ids
            if i.startswith("clearance-object-")} == set(names[:figures.NAMED])
    assert {"clearance-zero", "clearance-others"} <= set(ids)
    assert f"lowest of the {len(names) - figures.NAMED} other objects" in _texts(tree)


def test_the_stg_legend_names_blocking_objects_beyond_the_first_ones():
    from tigrid.planning.stg import STG

    n_s, n_t, owners = 40, 60, figures.NAMED + 4
    owner = np.full((n_s, n_t), -1, np.int16)
    for k in range(owners):  # one stripe of cells per obstacle
        owner[2 + 3 * k % (n_s - 2), 5 * k % n_t: 5 * k % n_t + 4] = k
    names = tuple(f"obstacle{k}" for k in range(owners))
    stg = STG(np.arange(n_s, dtype=float), np.arange(n_t) * 0.5, 1.0, 0.5, 2.0, 0.0, 4.0,
              owner >= 0, owner, names)
    blocking = (names[-1], names[-3])  # the last in scenario order
    view = figures.StgView(title="x", stg=stg, T=None, traced=None, planned=None,
                           start=(0.0, 0.0), goal=(20.0, 39.0), v0=2.0, v_min=0.0, v_max=4.0,
                           blocking=blocking)
    uri, _ = figures.stg_figure(view, {name: figures.colour(k) for k, name in enumerate(names)})
    texts = _texts(_figure_tree(uri))
    listed = [text for text in texts if text.startswith("forbidden: ")]
    assert len(listed) == figures.NAMED
    # The blocking ones first, the rest in scenario order, listed in scenario order.
    wanted = sorted([owners - 3, owners - 1] + list(range(figures.NAMED - 2)))
    assert listed == [f"forbidden: {names[k]}" + (" (blocks)" if names[k] in blocking else "")
                      for k in wanted]
    assert f"forbidden regions of {owners - figures.NAMED} more objects" in texts
