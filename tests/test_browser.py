"""A generated report in a real browser: Debian's chromium, headless.

The page tests itself when opened as ``index.html#selftest`` (tigrid/report/templates/
report.js): every image decoded, every inline SVG drawn, the slider moves the objects and
the STG markers, nothing reached the console as an error, the page is not blank. The
verdict lands in ``<pre id="selftest">``, which ``--dump-dom`` hands back. CI installs
chromium (.ci/run) and must run this test; elsewhere it skips, saying why.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest
from htmlpage import parse_html

import tigrid
from tigrid.report.scenario import build_report

CHECKS = ("images", "svg", "slider moves objects", "slider moves STG markers", "not blank",
          "console")


def _chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    reason = "chromium is not installed (Debian: apt-get install -y chromium; .ci/run does)"
    if os.environ.get("CI"):
        pytest.fail(f"CI must run the browser test: {reason}")
    pytest.skip(reason)


def _open(html_path, tmp_path) -> tuple[dict, str, str]:
    """(self-test verdict, page title, chromium's stderr) for ``html_path#selftest``."""
    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--no-first-run", "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / 'profile'}",
           "--enable-logging=stderr", "--v=0", "--virtual-time-budget=5000",
           "--window-size=1280,2000", "--dump-dom", html_path.resolve().as_uri() + "#selftest"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    dom = parse_html(proc.stdout)
    verdict = dom.find("pre", id="selftest").text()
    assert verdict, f"the self-test did not run; chromium said: {proc.stderr[-2000:]}"
    return json.loads(verdict), dom.find("title").text(), proc.stderr


@pytest.fixture(scope="module")
def report(scenarios_dir, tmp_path_factory):
    _chromium()
    scenario = tigrid.load_scenario(scenarios_dir / "paper_example2.toml")
    return build_report(tigrid.run(scenario), tmp_path_factory.mktemp("report"))


def test_report_passes_its_self_test_in_chromium(report, tmp_path):
    verdict, title, stderr = _open(report, tmp_path)
    failed = {name: c["detail"] for name, c in verdict["checks"].items() if not c["ok"]}
    assert verdict["ok"] and not failed, failed
    assert set(CHECKS) <= set(verdict["checks"])
    assert title.startswith("SELFTEST PASS")
    assert verdict["errors"] == []
    # chromium's own log of the page's console: no uncaught error either
    console = [line for line in stderr.splitlines() if "CONSOLE" in line]
    assert not [line for line in console if "Uncaught" in line or "Error" in line], console


def test_self_test_catches_a_broken_page(report, tmp_path):
    # The negative control: a broken image and a script error must fail the self-test, so
    # the passing verdict above means something.
    html = report.read_text()
    broken = html.replace(
        "</main>", '<img alt="broken" src="data:image/png;base64,AAAA">'
                   "<script>undefinedFunction();</script></main>", 1)
    page = tmp_path / "broken.html"
    page.write_text(broken)
    verdict, title, _ = _open(page, tmp_path)
    assert not verdict["ok"] and title.startswith("SELFTEST FAIL")
    images = verdict["checks"]["images"]
    assert not images["ok"] and "broken" in images["detail"]
    assert not verdict["checks"]["console"]["ok"]
    assert any("undefinedFunction" in e for e in verdict["errors"])
    assert verdict["checks"]["slider moves objects"]["ok"]
