"""Mutations of good plans, each judged by the independent checker of tests/oracle.py:
every mutation the judge calls unsafe, ``verify_plan`` must reject (a violation, or a
PlanFileError for a plan that does not match its scenario)."""

import copy
import json
import random
import tomllib

import numpy as np
import pytest
from conftest import SEED
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st
from oracle import judge

from tigrid.check.verify import verify_plan
from tigrid.errors import PlanFileError
from tigrid.model.plan import Plan
from tigrid.model.scenario import parse_scenario
from tigrid.planning.planner import plan as make_plan

SCENARIOS = ("paper_example2.toml", "crowded.toml")
# The judge's resolution here: its collision verdicts are only "sampled overlap" ones.
RESOLUTION = 1e-2


@pytest.fixture(scope="module")
def good(scenarios_dir):
    out = {}
    for name in SCENARIOS:
        raw = tomllib.loads((scenarios_dir / name).read_text())
        result = make_plan(parse_scenario(raw, name)).plan
        out[name] = (raw, json.loads(result.to_json()))
    return out


def rejected(raw, plan) -> bool:
    try:
        return bool(verify_plan(parse_scenario(raw), Plan.from_dict(copy.deepcopy(plan))))
    except PlanFileError:
        return True


def robots(plan):
    return [o for o in plan["objects"] if o["controllable"]]


def entry(plan, name):
    return next(o for o in plan["objects"] if o["name"] == name)


def _shift(samples, k, keys, delta):
    for key in keys:
        samples[key][k:] = [x + delta for x in samples[key][k:]]


def mutations(raw, plan):
    """(name, mutated plan) pairs: a fixed catalogue over every controllable object."""
    for obj in robots(plan):
        name, n = obj["name"], len(obj["samples"]["t"])
        for k in (1, n // 2, n - 2):
            for delta in (1e-9, 1e-3, 5.0):
                p = copy.deepcopy(plan)
                entry(p, name)["samples"]["s"][k] += delta
                yield f"{name}: s[{k}] += {delta:g} (one sample)", p
                p = copy.deepcopy(plan)
                _shift(entry(p, name)["samples"], k, ["s"], delta)
                yield f"{name}: s[{k}:] += {delta:g} (a jump)", p
                p = copy.deepcopy(plan)
                _shift(entry(p, name)["samples"], k, ["t"], delta)
                yield f"{name}: t[{k}:] += {delta:g} (a time warp)", p
                p = copy.deepcopy(plan)
                entry(p, name)["samples"]["v"][k] += delta
                yield f"{name}: v[{k}] += {delta:g}", p
        for factor in (0.5, 0.99, 1.01, 2.0):
            p = copy.deepcopy(plan)
            samples = entry(p, name)["samples"]
            t0 = samples["t"][0]
            samples["t"] = [t0 + (t - t0) * factor for t in samples["t"]]
            yield f"{name}: time scaled by {factor}", p
            p = copy.deepcopy(plan)
            samples = entry(p, name)["samples"]
            samples["s"] = [s * factor for s in samples["s"]]
            yield f"{name}: s scaled by {factor}", p
        p = copy.deepcopy(plan)
        samples = entry(p, name)["samples"]
        length = samples["s"][-1]
        # Drift: s runs ahead of v, a little at every sample.
        samples["s"] = [min(s * 1.02, length) for s in samples["s"]]
        yield f"{name}: s drifts 2 % ahead", p
        p = copy.deepcopy(plan)
        samples = entry(p, name)["samples"]
        for key in samples:
            samples[key] = samples[key][::2] + ([samples[key][-1]] if n % 2 == 0 else [])
        yield f"{name}: every other sample dropped", p
        for status in ("unchanged", "infeasible", "uncontrolled", "planned"):
            if status != obj["status"]:
                p = copy.deepcopy(plan)
                entry(p, name)["status"] = status
                yield f"{name}: status {obj['status']} -> {status}", p
        p = copy.deepcopy(plan)
        p["objects"].append(copy.deepcopy(entry(p, name)))
        yield f"{name}: duplicated", p
        p = copy.deepcopy(plan)
        p["objects"] = [o for o in p["objects"] if o["name"] != name]
        yield f"{name}: missing", p
        p = copy.deepcopy(plan)
        spec = next(o for o in raw["object"] if o["name"] == name)
        samples = entry(p, name)["samples"]
        t0, speed = samples["t"][0], spec["speed"]
        # The nominal motion, honestly sampled: unsafe exactly when it collides.
        t = np.arange(t0, t0 + samples["s"][-1] / speed, raw.get("planning", {}).get(
            "sample_dt", 0.01)).tolist() + [t0 + samples["s"][-1] / speed]
        s = [speed * (x - t0) for x in t]
        s[-1] = samples["s"][-1]
        xy = [(np.interp(x, samples["s"], samples["x"]), np.interp(x, samples["s"],
                                                                     samples["y"])) for x in s]
        entry(p, name).update(samples={"t": t, "s": s, "v": [speed] * len(t),
                                       "a": [0.0] * len(t), "x": [q[0] for q in xy],
                                       "y": [q[1] for q in xy]})
        yield f"{name}: replaced by its nominal motion", p
    for obj in plan["objects"]:
        if not obj["controllable"]:
            p = copy.deepcopy(plan)
            _shift(entry(p, obj["name"])["samples"], 5, ["s"], 1.0)
            yield f"{obj['name']}: obstacle samples tampered", p
    p = copy.deepcopy(plan)
    p["objects"].append({**copy.deepcopy(plan["objects"][0]), "name": "ghost"})
    yield "an unknown object", p


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_unsafe_mutation_is_caught(good, name):
    raw, plan = good[name]
    assert not judge(raw, plan, RESOLUTION).unsafe
    assert not rejected(raw, plan)
    tried = unsafe = caught = stricter = 0
    missed = []
    for what, mutant in mutations(raw, plan):
        tried += 1
        verdict = judge(raw, mutant, RESOLUTION)
        if verdict.unsafe:
            unsafe += 1
            if rejected(raw, mutant):
                caught += 1
            else:
                missed.append(what)
        elif rejected(raw, mutant):
            stricter += 1  # below the judge's own tolerance, but not floating-point noise
    print(f"\n{name}: mutations tried {tried}, unsafe by the judge {unsafe}, caught by "
          f"verify {caught}; rejected by verify only {stricter}")
    assert not missed, missed
    assert unsafe >= 0.8 * tried  # the catalogue is made of harmful edits


KINDS = ("bump", "jump", "warp", "speed", "accel", "position")


@seed(SEED)
@settings(max_examples=100, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.sampled_from(SCENARIOS), st.sampled_from(KINDS), st.integers(0, 10**6),
       st.floats(-12.0, 1.0), st.booleans())
def test_random_mutations(good, name, kind, where, exponent, negative):
    raw, plan = good[name]
    plan = copy.deepcopy(plan)
    rng = random.Random(where)
    obj = rng.choice(robots(plan))
    samples = obj["samples"]
    n = len(samples["t"])
    k = where % n
    delta = (-1 if negative else 1) * 10.0 ** exponent * max(1.0, abs(samples["s"][-1]))
    if kind == "bump":
        samples["s"][k] += delta
    elif kind == "jump":
        _shift(samples, k, ["s"], delta)
    elif kind == "warp":
        _shift(samples, max(k, 1), ["t"], abs(delta) * 1e-2)
    elif kind == "speed":
        samples["v"][k] += delta * 1e-2
    elif kind == "accel":
        samples["a"][k] += delta * 1e-2
    else:
        samples["x"][k] += delta
    if judge(raw, plan, RESOLUTION).unsafe:
        assert rejected(raw, plan)
