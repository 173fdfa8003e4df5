"""Deliberate faults in the verifier, each of which weakens a check: every one must make
the verifier's tests fail (the mutant is "killed"). Run by ``nox -s mutants``, or
``python tests/mutants.py`` from the repository root; prints each mutant's fate and the
score, and exits 1 when a mutant survives.

Each mutant is one textual edit of one file, applied to a copy of the package in a
temporary directory; the suites below run against that copy.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VERIFY, GEOMETRY, BROAD = "tigrid/check/verify.py", "tigrid/model/geometry.py", \
    "tigrid/check/broad.py"
PLAN, TOLERANCES = "tigrid/model/plan.py", "tigrid/tolerances.py"
# The fast suite first; the planner-based mutation suite only for mutants it misses.
SUITES = (["tests/test_verify.py"], ["tests/test_verify_mutations.py", "tests/test_broad.py"])

MUTANTS = [
    ("Lipschitz bound quartered", VERIFY, "    lipschitz = a.v_bound + b.v_bound\n",
     "    lipschitz = 0.25 * (a.v_bound + b.v_bound)\n"),
    ("broad-phase Lipschitz bound quartered", BROAD,
     "lipschitz = a.v_bound + np.array([b.v_bound for b in others])",
     "lipschitz = 0.25 * (a.v_bound + np.array([b.v_bound for b in others]))"),
    ("speed bound from the knots' v only", GEOMETRY,
     "self.v_bound = float(speed_bound(self.v, self.a, self.j, h))",
     "self.v_bound = float(np.max(np.abs(self.v)))"),
    ("jumps ignored by the bound", VERIFY, "    slack = a.jump + b.jump\n",
     "    slack = 0.0\n"),
    ("jumps ignored by the broad phase", BROAD, "                       - jumps[:, None],",
     "                       ,"),
    ("an unproven encounter called safe", VERIFY,
     "        return self.proven and self.clearance >= -CONTACT",
     "        return self.clearance >= -CONTACT"),
    ("refinement budget exhausted called proven", VERIFY,
     "np.concatenate([d, d_mid])[order]\n    return Encounter(clearance, t_best, False)",
     "np.concatenate([d, d_mid])[order]\n    return Encounter(clearance, t_best, True)"),
    ("short intervals skipped at 1e-3", VERIFY, "& (reach > CONTACT))", "& (reach > 1e-3))"),
    ("no consistency check", VERIFY, "    for k, what in _disagreements(t, s, v, a, j):",
     "    for k, what in []:"),
    ("consistency tolerance 1e6 times looser", VERIFY, "    tol_s = step_tolerance(",
     "    tol_s = 1e6 * step_tolerance("),
    ("v consistency unchecked", VERIFY,
     '("v", v[1:], v_next, tol_v)):', '("v", v[1:], v_next, tol_v + np.inf)):'),
    ("sample tolerance 1e-6", TOLERANCES, "SAMPLE_EPS = 64 * 2.220446049250313e-16",
     "SAMPLE_EPS = 1e-6"),
    ("no spacing check", VERIFY, "wide = np.flatnonzero(h > sample_dt",
     "wide = np.flatnonzero(h > np.inf * sample_dt"),
    ("no a_max check", VERIFY, "over = a_end > obj.a_max * (1 + LIMIT_RTOL)",
     "over = a_end > np.inf"),
    ("no v_max check", VERIFY, "v_hi = obj.v_max * (1 + LIMIT_RTOL)", "v_hi = np.inf"),
    ("no v_min check", VERIFY, "v_lo = obj.v_min - LIMIT_RTOL * obj.v_max", "v_lo = -np.inf"),
    ("no path check", VERIFY,
     "if np.any(off > step_tolerance(path.length, xy[..., 0], xy[..., 1])):", "if False:"),
    ("no goal check", VERIFY, "if abs(s[-1] - path.length) > step_tolerance(path.length):",
     "if False:"),
    ("no start-time check", VERIFY, "if (abs(t[0] - obj.start_time) > step_tolerance("
     "obj.start_time)", "if (False"),
    ("no start-speed check", VERIFY, "if abs(v[0] - obj.speed) > step_tolerance(obj.speed):",
     "if False:"),
    ("no 'unchanged'/'infeasible' nominal check", VERIFY,
     "    if entry.status is not Status.PLANNED:", "    if False:"),
    ("any status for a controllable object", VERIFY,
     "if entry.status not in (Status.PLANNED, Status.UNCHANGED, Status.INFEASIBLE):",
     "if False:"),
    ("infeasible objects skipped", VERIFY, "        found += _status(spec, entry)\n",
     "        if entry.status is Status.INFEASIBLE:\n            continue\n"
     "        found += _status(spec, entry)\n"),
    ("obstacles moved as the file says", VERIFY,
     "        motions[spec.name] = nominal_motion(spec, after_goal)\n",
     "        motions[spec.name] = object_motion(spec, entry.samples if entry else None, "
     "after_goal)\n"),
    ("obstacle entries unchecked", VERIFY,
     "            found += _obstacle_entry(spec, entry, motions[spec.name])", "            pass"),
    ("duplicates accepted", VERIFY, "        if count > 1:", "        if False:"),
    ("unknown objects accepted", VERIFY,
     "        if name not in {spec.name for spec in scenario.objects}:", "        if False:"),
    ("missing controllable accepted", VERIFY,
     "            if spec.controllable:\n                raise",
     "            if False:\n                raise"),
    ("strings accepted as sample numbers", PLAN,
     "             and all(type(x) in (int, float) for x in values), source, where,",
     "             , source, where,"),
]


def run(mutant, snapshot: Path, workdir: Path) -> tuple[bool, str]:
    """(killed, by which suite) for one mutant, in a fresh copy of ``snapshot``."""
    name, path, old, new = mutant
    if workdir.exists():
        shutil.rmtree(workdir)
    shutil.copytree(snapshot, workdir)
    target = workdir / path
    text = target.read_text()
    if old and text.count(old) != 1:
        raise SystemExit(f"mutant {name!r}: the text to replace occurs {text.count(old)} "
                         f"times in {path} (the code changed: update tests/mutants.py)")
    target.write_text(text.replace(old, new) if old else text)
    for suite in SUITES:
        done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                               "-W", "ignore", *suite], cwd=workdir, capture_output=True,
                              text=True, env={"PYTHONPATH": str(workdir),
                                              "PATH": "/usr/bin:/bin",
                                              "HOME": str(workdir)})
        if done.returncode != 0:
            return True, " ".join(suite)
    return False, ""


def main() -> int:
    killed = 0
    with tempfile.TemporaryDirectory() as tmp:
        # One snapshot of the package, so that edits made meanwhile change nothing here.
        snapshot = Path(tmp) / "snapshot"
        snapshot.mkdir()
        for part in ("tigrid", "tests", "scenarios", "pyproject.toml"):
            source = ROOT / part
            (shutil.copytree if source.is_dir() else shutil.copy)(source, snapshot / part)
        # The unchanged package must pass, or every mutant would look killed.
        if run(("none", VERIFY, "", ""), snapshot, Path(tmp) / "copy")[0]:
            print("the unchanged package fails its tests: no score")
            return 1
        for mutant in MUTANTS:
            clock = time.perf_counter()
            dead, by = run(mutant, snapshot, Path(tmp) / "copy")
            killed += dead
            fate = f"killed by {by}" if dead else "SURVIVED"
            print(f"{mutant[0]:45s} {fate} ({time.perf_counter() - clock:.0f} s)", flush=True)
    print(f"mutation score: {killed}/{len(MUTANTS)} killed")
    return 0 if killed == len(MUTANTS) else 1


if __name__ == "__main__":
    raise SystemExit(main())
