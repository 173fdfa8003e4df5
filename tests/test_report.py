"""The per-scenario report: every section is there, self-contained, and tells the truth.

Pages are parsed with html.parser (tests/htmlpage.py) and matplotlib figures decoded from
their data: URIs; each figure element carries an SVG id (gid), so a test can say "this STG
has forbidden regions, a nominal line, a cone and a planned path" without comparing pixels.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from htmlpage import ids_in, parse_html, records, svg_of

import tigrid
from tigrid.check.conflicts import nominal_conflicts
from tigrid.cli import main
from tigrid.pipeline import compare_plans
from tigrid.report.scenario import build_report
from tigrid.report.timeline import N_FRAMES

PAPER = ("paper_example1.toml", "paper_example2.toml")


@pytest.fixture(scope="module")
def planned(scenarios_dir):
    """(scenario, run of a fresh plan) per scenario file, planned once per module."""
    cache = {}

    def get(name):
        if name not in cache:
            scenario = tigrid.load_scenario(scenarios_dir / name)
            cache[name] = (scenario, tigrid.run(scenario))
        return cache[name]

    return get


@pytest.fixture(scope="module", params=PAPER)
def paper_report(request, planned, tmp_path_factory):
    scenario, result = planned(request.param)
    path = build_report(result, tmp_path_factory.mktemp("report"))
    assert path.name == "index.html"
    return scenario, result, parse_html(path.read_text())


def _stg_images(section):
    return [div.find("img") for div in section.find_all("div", cls="stg")]


def _number(text: str) -> float:
    text = text.strip().replace("−", "-")  # the page writes a real minus sign
    return math.nan if text in ("-", "") else float(text)


# Table numbers have two decimals: a value is right to half the last digit.
_SHOWN = 0.005 + 1e-12


def test_page_is_self_contained(paper_report):
    _, _, page = paper_report
    assert not page.find_all("link"), "no stylesheet or other resource is linked"
    assert all(s.get("src") is None for s in page.find_all("script"))
    images = page.find_all("img")
    assert images
    for node in page.iter():
        for key in ("src", "href", "xlink:href"):
            value = node.get(key)
            if value is not None:
                assert value.startswith(("data:", "#")), f"<{node.tag} {key}={value[:60]}>"
    for img in images:  # nor inside the figures
        for node in svg_of(img).iter():
            value = node.get("xlink:href") or node.get("href")
            assert value is None or value.startswith(("data:", "#"))


def test_workspace_shows_paths_disks_starts_goals_and_conflicts(paper_report):
    scenario, _, page = paper_report
    svg = page.find("svg", id="workspace")
    names = [obj.name for obj in scenario.objects]
    assert [p.get("data-object") for p in svg.find_all("polyline", cls="path")] == names
    movers = svg.find_all("circle", cls="mover")
    assert [m.get("data-object") for m in movers] == names
    # One SVG unit is one length unit, so a radius attribute is the safety distance.
    assert [float(m.get("r")) for m in movers] == [obj.radius for obj in scenario.objects]
    width, height = map(float, svg.get("viewbox").split()[2:])
    xs = [p[0] for obj in scenario.objects for p in (obj.start, obj.path[-1].end_point(obj.start))]
    assert width >= max(xs) - min(xs)
    assert len(svg.find_all("rect", cls="start")) == len(names)
    assert len(svg.find_all("path", cls="goal")) == len(names)
    assert len(svg.find_all("g", cls="conflict")) == len(nominal_conflicts(scenario)) > 0


def test_each_controllable_object_has_stg_motion_and_clearance(paper_report):
    scenario, result, page = paper_report
    for spec in scenario.controllable():
        obj = result.plan.object(spec.name)
        legs = result.legs[spec.name]
        section = page.find("section", id=f"object-{spec.name}")
        assert section.get("data-status") == obj.status
        stgs = _stg_images(section)
        assert len(stgs) == max(1, len(legs))
        for img in stgs:
            ids = ids_in(svg_of(img))
            for part in ("stg-forbidden", "stg-nominal", "stg-cone", "stg-cone-v_max",
                         "stg-planned", "stg-goal"):
                assert part in ids, f"{spec.name}: STG without {part}"
            if legs:
                assert {"stg-T-contours", "stg-traced"} <= ids
        motion = svg_of(section.find("img", alt=f"{spec.name}: velocity and acceleration"))
        assert {"motion-v", "motion-v0", "motion-v_max", "motion-a",
                "motion-a_max"} <= ids_in(motion)
        clearance = ids_in(svg_of(section.find("img", alt=f"{spec.name}: clearance over time")))
        assert "clearance-zero" in clearance
        assert {f"clearance-object-{o.name}" for o in scenario.avoided_by(spec)} & clearance


def test_stg_marker_map_matches_the_axes(paper_report):
    # The timeline marker is placed with an affine map from (t, s) to the figure's SVG
    # units; the map must put the axes' limits on the corners of the axes box.
    scenario, _, page = paper_report
    data = json.loads(page.find("script", id="timeline-data").text())
    for marker in data["markers"]:
        overlay = page.find("circle", id=marker["id"]).parent
        img = overlay.parent.find("img")
        box = svg_of(img).find("g", id="patch_2").find("path")  # the axes background
        coords = [float(v) for v in box.get("d").replace("M", " ").replace("L", " ")
                  .replace("z", " ").split()]
        xs, ys = coords[0::2], coords[1::2]
        m = marker["map"]
        left, right = (m["x0"] + m["kx"] * t for t in m["t_range"])
        bottom, top = (m["y0"] + m["ky"] * s for s in m["s_range"])
        assert [left, right] == pytest.approx([min(xs), max(xs)], abs=0.05)
        assert [top, bottom] == pytest.approx([min(ys), max(ys)], abs=0.05)
        assert overlay.get("viewbox") == f"0 0 {m['width']} {m['height']}"


def test_timeline_moves_every_object_and_marker(paper_report):
    scenario, result, page = paper_report
    plan = result.plan
    slider = page.find("input", id="timeline-slider")
    assert slider.get("type") == "range" and int(slider.get("max")) == N_FRAMES - 1
    data = json.loads(page.find("script", id="timeline-data").text())
    assert len(data["t"]) == N_FRAMES and np.all(np.diff(data["t"]) > 0)
    movers = {c.get("id") for c in page.find_all("circle", cls="mover")}
    assert [o["name"] for o in data["objects"]] == [o.name for o in scenario.objects]
    for entry in data["objects"]:
        assert entry["id"] in movers
        assert len(entry["x"]) == len(entry["y"]) == len(entry["s"]) == N_FRAMES
        assert np.ptp(entry["x"]) + np.ptp(entry["y"]) > 0, f"{entry['name']} never moves"
        # s runs along the plan's samples
        obj = plan.object(entry["name"])
        assert max(entry["s"]) == pytest.approx(obj.samples.s[-1], abs=1e-3)
    markers = {c.get("id") for c in page.find_all("circle", cls="stg-marker")}
    assert {m["id"] for m in data["markers"]} == markers
    assert len(markers) == len(page.find_all("div", cls="stg"))


def test_summary_table(paper_report):
    scenario, result, page = paper_report
    plan = result.plan
    rows = records(page.find("section", id="summary"))
    assert [r["object"] for r in rows] == [o.name for o in scenario.objects]
    for row in rows:
        obj = plan.object(row["object"])
        assert row["status"] == obj.status
        desired, arrival = _number(row["desired arrival [s]"]), _number(row["arrival [s]"])
        assert desired == pytest.approx(obj.desired_arrival, abs=_SHOWN)
        assert arrival == pytest.approx(obj.arrival, abs=_SHOWN)
        assert _number(row["delay [s]"]) == pytest.approx(obj.arrival - obj.desired_arrival,
                                                          abs=_SHOWN)
        assert _number(row["max |a| [m/s²]"]) == pytest.approx(
            np.abs(obj.samples.a[:-1]).max() if obj.samples.a.size > 1 else 0.0,
            abs=_SHOWN)
        if obj.controllable:
            assert _number(row["min clearance [m]"]) == pytest.approx(obj.min_clearance,
                                                                      abs=_SHOWN)
            assert _number(row["min clearance [m]"]) >= 0


def test_timings_and_solver_agreement(paper_report):
    _, result, page = paper_report
    legs = [leg for name in result.legs for leg in result.legs[name]]
    stages = [r["stage"] for r in records(page.find("section", id="timings"))]
    for stage in ("STG", "Eikonal solve (relax)", "trace", "profile", "verify", "total",
                  "Eikonal solve: relax", "Eikonal solve: fmm"):
        assert stage in stages
    agreement = page.find("section", id="agreement")
    rows = records(agreement)
    assert len(rows) == len(legs)
    worst = float(agreement.find("span", id="agreement-max").text())
    scale = max(np.nanmax(np.where(np.isfinite(leg.T), leg.T, np.nan)) for leg in legs)
    assert worst <= 1e-9 * scale  # the same discrete equations: equal to rounding
    assert all(r["same finite cells"] == "True" for r in rows)


def test_safe_plan_reports_no_violation(paper_report):
    _, _, page = paper_report
    banner = page.find("section", id="violations")
    assert "good" in banner.classes and not banner.find_all("li")


def test_infeasible_object_has_its_reason_on_the_stg(planned, tmp_path):
    _, result = planned("infeasible_start.toml")
    page = parse_html(build_report(result, tmp_path).read_text())
    section = page.find("section", id="object-robot")
    assert section.get("data-status") == "infeasible"
    assert "parked" in section.find("p", cls="reason").text()
    (stg,) = _stg_images(section)
    svg = svg_of(stg)
    assert {"stg-reason", "stg-forbidden", "stg-nominal", "stg-cone"} <= ids_in(svg)
    assert "robot" in page.find("section", id="infeasible").text()


def test_report_from_unedited_plan_file_matches(planned, tmp_path, monkeypatch, scenarios_dir):
    scenario, result = planned("paper_example2.toml")
    plan_file = tmp_path / "plan.json"
    result.plan.write(plan_file)
    monkeypatch.chdir(tmp_path)
    assert main(["report", str(scenarios_dir / "paper_example2.toml"), "--plan",
                 str(plan_file)]) == 0
    out = tmp_path / "reports" / scenario.name / "index.html"  # the default directory
    page = parse_html(out.read_text())
    assert "match" in page.find("section", id="changes").text()
    assert {r["changed vs fresh plan"] for r in records(page.find("section", id="summary"))} \
        == {"no"}
    assert "good" in page.find("section", id="violations").classes


def test_report_from_edited_plan_shows_what_changed(planned, tmp_path, scenarios_dir):
    _, result = planned("paper_example2.toml")
    data = json.loads(result.plan.to_json())
    (edited,) = [o for o in data["objects"] if o["name"] == "object2"]
    n = len(edited["samples"]["s"])
    for k in range(n // 3, n // 2):  # object2 lags 2 length units behind for a while
        edited["samples"]["s"][k] -= 2.0
    plan_file = tmp_path / "edited.json"
    plan_file.write_text(json.dumps(data))

    assert main(["report", str(scenarios_dir / "paper_example2.toml"), "--plan",
                 str(plan_file), "-o", str(tmp_path / "out")]) == 0
    page = parse_html((tmp_path / "out" / "index.html").read_text())
    changes = page.find("section", id="changes")
    assert "bad" in changes.classes
    assert [li.get("data-object") for li in changes.find_all("li")] == ["object2"]
    assert "s differs by up to 2" in changes.text()
    summary = {r["object"]: r["changed vs fresh plan"]
               for r in records(page.find("section", id="summary"))}
    assert summary["object1"] == "no" and summary["object2"].startswith("s differs by up to 2")
    # The edited samples break constant acceleration: verify_plan says so, prominently.
    violations = page.find("section", id="violations")
    assert "bad" in violations.classes
    assert {li.get("data-object") for li in violations.find_all("li")} == {"object2"}
    # object2's STG shows the file's path over the fresh plan's STG, the fresh path too.
    (stg,) = _stg_images(page.find("section", id="object-object2"))
    assert {"stg-planned", "stg-reference", "stg-T-contours"} <= ids_in(svg_of(stg))
    assert page.find("section", id="object-object2").find_all("p", cls="changed")


def test_compare_plans_sees_only_what_differs(planned):
    # The plan read back from its JSON is the same plan; a different arrival is not.
    scenario, result = planned("paper_example2.toml")
    plan = result.plan
    loaded = type(plan).from_dict(json.loads(plan.to_json()))
    assert not any(c.changed for c in compare_plans(scenario, loaded, plan).values())
    loaded.object("object1").arrival += 0.5
    changes = compare_plans(scenario, loaded, plan)
    assert changes["object1"].changed and "arrival +0.5 s" in changes["object1"].what
    assert not changes["object2"].changed


@pytest.mark.parametrize("edit", ["not json", "drop object3", "other scenario"])
def test_report_bad_plan_file_is_one_line_exit_2(edit, planned, tmp_path, scenarios_dir,
                                                  capsys):
    _, result = planned("paper_example2.toml")
    data = json.loads(result.plan.to_json())
    if edit == "drop object3":
        data["objects"] = [o for o in data["objects"] if o["name"] != "object3"]
    elif edit == "other scenario":
        data["scenario"] = "paper-example-1"
    bad = tmp_path / "bad.json"
    bad.write_text("{not json" if edit == "not json" else json.dumps(data))
    out = tmp_path / "out"
    assert main(["report", str(scenarios_dir / "paper_example2.toml"), "--plan", str(bad),
                 "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("tigrid: error:") and "\n" not in err
    assert not out.exists()



def test_report_states_the_profile_and_draws_corridor_and_jerk(paper_report):
    # The optimal profile (default): the page says so, every leg's STG has the corridor
    # the QP moved in, and the motion figure has a jerk panel.
    scenario, result, page = paper_report
    assert page.find(id="profile").text() == "optimal"
    for spec in scenario.controllable():
        section = page.find("section", id=f"object-{spec.name}")
        if result.legs[spec.name]:
            for img in _stg_images(section):
                assert "stg-corridor" in ids_in(svg_of(img))
            motion = svg_of(section.find("img", alt=f"{spec.name}: velocity and acceleration"))
            assert "motion-j" in ids_in(motion)
