"""The optimal profile: corridor, piecewise-jerk QP, j_max / a_lat_max and their checks."""

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tigrid.check.verify import check_samples, verify_plan
from tigrid.errors import ScenarioError
from tigrid.model.geometry import Route, path_of
from tigrid.model.plan import Samples
from tigrid.model.scenario import Line, load_scenario, parse_scenario
from tigrid.planning.corridor import corridor
from tigrid.planning.optimal import LegQP, Start, Weights, free_path_time
from tigrid.planning.planner import plan
from tigrid.planning.profile import Limits
from tigrid.tolerances import LIMIT_RTOL


def _robot(**extra):
    return {"name": "robot", "controllable": True, "priority": 1, "radius": 2.0,
            "speed": 10.0, "v_max": 30.0, "a_max": 10.0, "start": [0.0, 0.0],
            "path": [{"line": [100.0, 0.0]}], **extra}


def _far():
    return {"name": "far", "radius": 1.0, "speed": 1.0, "start": [0.0, 500.0],
            "path": [{"line": [10.0, 500.0]}]}


@pytest.mark.parametrize("v0, v_max, a_max, length", [
    (10.0, 12.0, 10.0, 100.0),  # the lattice's slopes cannot express v_max / v0 = 1.2
    (10.0, 30.0, 10.0, 100.0), (10.0, 30.0, 2.0, 100.0), (5.0, 20.0, 1.0, 100.0),
    (10.0, 11.0, 3.0, 60.0), (3.0, 25.0, 4.0, 150.0)])
def test_earliest_on_a_free_path_is_within_half_a_percent_of_the_closed_form(
        v0, v_max, a_max, length):
    scenario = parse_scenario({"name": "free", "planning": {"objective": "earliest"},
                               "object": [_robot(speed=v0, v_max=v_max, a_max=a_max,
                                                 path=[{"line": [length, 0.0]}]), _far()]})
    result = plan(scenario).plan
    best = free_path_time(length, v0, v_max, a_max)
    if v0 == 10.0 and v_max == 12.0:
        assert best == pytest.approx(8.35)
    obj = result.object("robot")
    assert obj.status == "planned", obj.reason
    assert best <= obj.arrival <= 1.005 * best
    assert verify_plan(scenario, result) == []


def _free_qp(limits, path=None, length=100.0):
    path = path or Route((0.0, 0.0), [Line((length, 0.0))])
    from tigrid.planning.corridor import Corridor
    t = np.arange(0.0, 40.0, 0.05)
    free = Corridor(t, 0.05, np.full(t.size, -np.inf), np.full(t.size, np.inf),
                    np.full(t.size, -1), np.full(t.size, -1), ())
    return LegQP(free, path, Start(0.0, 0.0, 10.0), path.length, limits, Weights(), 10.0,
                 0.1, 0.01)


def test_the_last_knot_takes_up_a_goal_miss_only_where_every_bound_still_holds():
    # A motion within the solver's accuracy of s_end gets there exactly at its last knot
    # (its last acceleration takes up the rest), unless that breaks a bound: here the last
    # interval's jerk, already at j_max, which a miss short of s_end would push beyond.
    limits = Limits(v_min=2.0, v_max=14.0, a_max=3.0, j_max=5.0)
    qp = _free_qp(limits)
    problem = qp._problem(qp._intervals(10.0))  # constant speed arrives at s = 100 then
    m, h = problem.n + 1, problem.h
    x = np.zeros(3 * m)
    qp.s_end = problem.profile(x).s[-1] + 1e-9 * 100.0
    exact = problem.profile(x)
    assert exact.s[-1] == qp.s_end and exact.arrival == problem.t[-1]
    assert problem.holds(exact)

    x[-1] = limits.j_max * h[-1]  # the last interval's jerk at j_max
    qp.s_end = 100.0
    raw = problem.profile(x)
    assert abs(raw.jerk[-1]) <= limits.j_max
    qp.s_end = raw.s[-1] + 1e-9 * 100.0
    kept = problem.profile(x)
    assert kept.s[-1] == raw.s[-1] != qp.s_end
    assert kept.jerk[-1] == raw.jerk[-1] and problem.holds(kept)


@pytest.mark.parametrize("solver", ["clarabel", "osqp"])
def test_every_bound_holds_exactly_at_the_knots(solver):
    limits = Limits(v_min=2.0, v_max=14.0, a_max=3.0, j_max=5.0)
    qp = _free_qp(limits)
    qp.solver = solver
    for profile in (qp.on_time(6.5, 0.0, 39.0, False), qp.earliest(0.0, 39.0, False)):
        h = np.diff(profile.t)
        a_end = profile.a + profile.jerk * h
        assert np.all(np.abs(np.concatenate([profile.a, a_end])) <= limits.a_max)
        assert np.all(np.abs(profile.jerk) <= limits.j_max)
        assert np.all((profile.v >= limits.v_min) & (profile.v <= limits.v_max))
        np.testing.assert_allclose(profile.v[1:], profile.v[:-1] + h * (
            profile.a + 0.5 * h * profile.jerk), rtol=0, atol=1e-12)
        assert profile.s[0] == 0.0 and profile.v[0] == 10.0
        assert profile.s[-1] == pytest.approx(100.0, abs=1e-6)


def test_on_time_arrives_at_the_desired_time_and_else_nearest():
    qp = _free_qp(Limits(0.0, 30.0, 10.0))
    assert qp.on_time(7.3, 0.0, 39.0, False).arrival == pytest.approx(7.3)
    # 3 s is faster than the free-path optimum (4 s): the nearest feasible is the earliest.
    early = qp.on_time(3.0, 0.0, 39.0, False).arrival
    assert 4.0 <= early <= 4.0 * 1.005


def test_corridor_is_collision_free_against_the_exact_geometry(scenarios_dir):
    # Points anywhere inside the corridor (not only on the traced path) keep the exact disk
    # distance from every obstacle: the corridor is conservative in continuous time.
    scenario = load_scenario(scenarios_dir / "paper_example2.toml")
    planned = plan(scenario)
    result = planned.plan
    rng = np.random.default_rng(7)
    from tigrid.check.verify import object_motion
    checked = 0
    for spec in scenario.controllable():
        path = path_of(spec)
        others = [object_motion(o, result.object(o.name).samples
                                if o.controllable else None, scenario.planning.after_goal)
                  for o in scenario.avoided_by(spec)]
        for leg in planned.legs[spec.name]:
            c = corridor(leg.stg, leg.speed_path)
            t = rng.uniform(c.t[0], c.t[-1], 20000)
            lo, hi = c.at(t)
            lo = np.maximum(lo, leg.stg.s[0])
            hi = np.minimum(hi, leg.stg.s[-1])
            ok = lo <= hi
            s = lo[ok] + rng.uniform(0, 1, ok.sum()) * (hi[ok] - lo[ok])
            p = path.position(s)
            for other in others:
                present = other.present(t[ok])
                q = other.position(t[ok])
                d = np.hypot(*(p - q).T)
                assert np.all(d[present] >= spec.radius + other.radius - 1e-9)
                checked += present.sum()
    assert checked > 10000


def test_corridor_keeps_the_traced_path_inside(scenarios_dir):
    scenario = load_scenario(scenarios_dir / "paper_example1.toml")
    leg = plan(scenario).legs["object1"][0]
    c = corridor(leg.stg, leg.speed_path)
    s_path = np.interp(c.t, leg.speed_path[:, 1], leg.speed_path[:, 0])
    assert np.mean((c.lo <= s_path + leg.stg.ds) & (s_path - leg.stg.ds <= c.hi)) > 0.99


@pytest.mark.parametrize("name", ["paper_example1", "paper_example2"])
@pytest.mark.parametrize("profile", ["optimal", "paper"])
def test_paper_examples_plan_with_both_profiles(scenarios_dir, name, profile):
    scenario = load_scenario(scenarios_dir / f"{name}.toml")
    result = plan(scenario, profile=profile).plan
    assert result.settings.profile.value == profile
    assert verify_plan(scenario, result) == []
    for spec in scenario.controllable():
        assert result.object(spec.name).status in ("planned", "unchanged")
    if profile == "optimal":
        assert all(result.object(s.name).samples.j is not None for s in scenario.controllable())


def _with(scenario, name, **changes):
    objects = tuple(dataclasses.replace(o, **changes) if o.name == name else o
                    for o in scenario.objects)
    return dataclasses.replace(scenario, objects=objects)


def test_j_max_and_a_lat_max_are_honoured_and_verified(scenarios_dir):
    scenario = _with(load_scenario(scenarios_dir / "paper_example1.toml"), "object1",
                     j_max=8.0, a_lat_max=6.0)
    result = plan(scenario).plan
    obj = result.object("object1")
    assert obj.status == "planned", obj.reason
    assert verify_plan(scenario, result) == []
    samples = obj.samples
    assert np.abs(samples.j[:-1]).max() <= 8.0
    assert np.max(samples.v**2 / 60.0) <= 6.0
    # The same plan breaks tighter limits, and verify says which.
    tight = _with(scenario, "object1", j_max=1.0, a_lat_max=1.0)
    kinds = {v.kind for v in verify_plan(tight, result)}
    assert {"j_max", "a_lat_max"} <= kinds


def test_verify_catches_jerk_and_acceleration_jumps():
    scenario = parse_scenario({"name": "j", "object": [_robot(j_max=5.0), _far()]})
    spec = scenario.object("robot")
    t = np.linspace(0.0, 2.0, 21)
    a = np.where(t < 1.0, 2.0, 0.0)  # a jump: infinite jerk
    h = np.diff(t)
    v = 10.0 + np.concatenate([[0.0], np.cumsum(a[:-1] * h)])
    s = np.concatenate([[0.0], np.cumsum(v[:-1] * h + 0.5 * a[:-1] * h**2)])
    xy = path_of(spec).position(s)
    samples = Samples(t, s, v, a, xy[:, 0], xy[:, 1], None, np.zeros_like(t))
    found = [v.kind for v in check_samples(spec, samples, 1.0)]
    assert "j_max" in found
    # Constant jerk samples consistent with the model pass the consistency check.
    j = np.full_like(t, 1.0)
    a = 1.0 * t
    v = 10.0 + 0.5 * t**2
    s = 10.0 * t + t**3 / 6
    xy = path_of(spec).position(s)
    good = Samples(t, s, v, a, xy[:, 0], xy[:, 1], None, j)
    assert "samples" not in [v.kind for v in check_samples(spec, good, 1.0)]
    bad = Samples(t, s, v, a, xy[:, 0], xy[:, 1], None, 2 * j)
    assert "samples" in [v.kind for v in check_samples(spec, bad, 1.0)]


def test_speed_between_samples_is_checked_in_continuous_time():
    scenario = parse_scenario({"name": "v", "object": [_robot(v_max=10.5), _far()]})
    spec = scenario.object("robot")
    # v rises then falls inside one sample interval: the peak (10.75) is above v_max while
    # both samples are below it.
    t = np.array([0.0, 1.0])
    v, a, j = np.array([10.0, 10.0]), np.array([3.0, -3.0]), np.array([-6.0, 0.0])
    s = np.array([0.0, 10.0 + 1.5 - 1.0])
    xy = path_of(spec).position(s)
    found = check_samples(spec, Samples(t, s, v, a, xy[:, 0], xy[:, 1], None, j), 1.0)
    assert "v_max" in [f.kind for f in found]


@pytest.mark.parametrize("key, value, message", [
    ("j_max", -1.0, "key 'j_max': must be > 0, got -1.0"),
    ("a_lat_max", "x", "key 'a_lat_max': must be a number, got string 'x'"),
])
def test_new_keys_are_validated(key, value, message):
    with pytest.raises(ScenarioError, match=f"object 'robot': {message}"):
        parse_scenario({"name": "bad", "object": [_robot(**{key: value}), _far()]}, "f.toml")


def test_new_keys_only_for_controllable_objects():
    far = _far() | {"j_max": 3.0}
    with pytest.raises(ScenarioError, match="object 'far': key 'j_max': only for controllable"):
        parse_scenario({"name": "bad", "object": [_robot(), far]}, "f.toml")


@pytest.mark.parametrize("key, value, message", [
    ("profile", "fast", "must be one of 'optimal', 'paper'"),
    ("weight_jerk", -0.5, "key 'weight_jerk': must be >= 0, got -0.5"),
])
def test_profile_settings_are_validated(key, value, message):
    with pytest.raises(ScenarioError, match=message):
        parse_scenario({"name": "bad", "planning": {key: value},
                        "object": [_robot(), _far()]}, "f.toml")


def test_lateral_limit_slows_the_object_on_arcs_only():
    # A line, a quarter circle of radius 20, a line: with a_lat_max = 5 the arc allows
    # sqrt(100) = 10 at most; the lines allow v_max.
    path = [{"line": [100.0, 0.0]}, {"arc": [100.0, 20.0], "sweep": 90.0},
            {"line": [120.0, 120.0]}]
    scenario = parse_scenario({"name": "arc", "planning": {"objective": "earliest"},
                               "object": [_robot(path=path, a_lat_max=5.0), _far()]})
    result = plan(scenario).plan
    obj = result.object("robot")
    assert obj.status == "planned", obj.reason
    assert verify_plan(scenario, result) == []
    route = path_of(scenario.object("robot"))
    on_arc = route.curvature(obj.samples.s) > 0
    assert obj.samples.v[on_arc].max() <= math.sqrt(5.0 * 20.0)
    assert obj.samples.v[~on_arc].max() > 20.0


def test_paper_profile_with_j_max_is_refused_before_planning(tmp_path):
    # The paper's profile holds the acceleration constant per cycle: its jerk is unbounded
    # wherever the acceleration changes, so j_max could never be met (every plan of it
    # used to end infeasible). It is refused with one line, in the file and as override.
    raw = {"name": "jerk", "object": [_robot(j_max=5.0), _far()]}
    with pytest.raises(ScenarioError, match=r"^f.toml: object 'robot': key 'j_max': profile = "
                                            r"\"paper\" holds the acceleration constant"):
        parse_scenario(raw | {"planning": {"profile": "paper"}}, "f.toml")
    scenario = parse_scenario(raw, "f.toml")
    with pytest.raises(ScenarioError, match=r"^f.toml \(override\): object 'robot': key 'j_max'"):
        plan(scenario, profile="paper")
    path = tmp_path / "jerk.toml"
    path.write_text(
        'name = "jerk"\n[[object]]\nname = "robot"\ncontrollable = true\npriority = 1\n'
        'radius = 2.0\nspeed = 10.0\nv_max = 30.0\na_max = 10.0\nj_max = 5.0\n'
        'start = [0.0, 0.0]\npath = [{line = [100.0, 0.0]}]\n')
    run = subprocess.run([sys.executable, "-m", "tigrid", "plan", str(path), "--profile",
                          "paper", "-o", str(tmp_path / "p.json")],
                         capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.count("\n") == 1 and "key 'j_max'" in run.stderr
    assert "Traceback" not in run.stderr


def _blocked_qp(lo, hi, owner_below, owner_above, limits, name):
    from tigrid.planning.corridor import Corridor

    path = Route((0.0, 0.0), [Line((100.0, 0.0))])
    t = np.arange(0.0, 40.0, 0.05)
    corridor = Corridor(t, 0.05, lo(t), hi(t), owner_below(t), owner_above(t), (name,))
    return LegQP(corridor, path, Start(0.0, 0.0, 10.0), 100.0, limits, Weights(), 10.0,
                 0.1, 0.01)


def test_an_infeasible_leg_names_the_binding_constraint():
    from tigrid.planning.optimal import Infeasible

    none = lambda t: np.full(t.size, -1)  # noqa: E731
    # Something ahead until t = 10 s at s = 30: from 10 m/s, braking at 1 m/s^2 needs 50 m.
    ahead = _blocked_qp(lambda t: np.full(t.size, -np.inf),
                        lambda t: np.where(t < 10.0, 30.0, np.inf), none,
                        lambda t: np.where(t < 10.0, 0, -1), Limits(0.0, 30.0, 1.0), "ahead")
    with pytest.raises(Infeasible, match=r"^the corridor binds at t=\d\.\d\d s near s=30\.0 "
                                         r"\(30\.0, 0\.0\): 'ahead', and the acceleration "
                                         r"limit a_max=1 binds at t=0\.10 s$"):
        ahead.earliest(0.0, 39.0, False)
    # Chased at 20 m/s until t = 5 s, with v_max = 15: the chaser's side of the corridor.
    chased = _blocked_qp(lambda t: np.where(t < 5.0, 20.0 * t - 1.0, -np.inf),
                         lambda t: np.full(t.size, np.inf), lambda t: np.where(t < 5.0, 0, -1),
                         none, Limits(0.0, 15.0, 10.0), "chaser")
    # Both limits take part (it cannot speed up fast enough, nor go as fast): either is
    # named with the chaser.
    with pytest.raises(Infeasible, match=r"^the corridor binds at t=\d\.\d\d s near s=\d+\.\d "
                                         r"\(.*\): 'chaser', and the (speed limit \(v_max/v_min\)"
                                         r"|acceleration limit a_max=10) binds at t=\d\.\d\d s$"):
        chased.earliest(0.0, 39.0, False)
    # With a harder brake allowed the first leg plans: the reason named what to change.
    braking = _blocked_qp(lambda t: np.full(t.size, -np.inf),
                          lambda t: np.where(t < 10.0, 30.0, np.inf), none,
                          lambda t: np.where(t < 10.0, 0, -1), Limits(0.0, 30.0, 10.0), "ahead")
    assert braking.earliest(0.0, 39.0, False).arrival > 10.0


@pytest.mark.parametrize("objective", ["on_time"])  # earliest likewise, 20 s more
def test_the_old_tracker_was_infeasible_where_optimal_plans(scenarios_dir, objective):
    # Two obstacles cross close together near x = 60 and the robot has a_max = 1: the
    # paper's tracker lags behind every speed path the front finds; the optimal profile
    # plans the acceleration ahead, inside the corridor of the same front.
    scenario = load_scenario(scenarios_dir / "tight_gaps.toml")
    results = {}
    for profile in ("paper", "optimal"):
        run = dataclasses.replace(scenario, planning=dataclasses.replace(
            scenario.planning, objective=type(scenario.planning.objective)(objective),
            profile=type(scenario.planning.profile)(profile)))
        results[profile] = (run, plan(run).plan)
    paper = results["paper"][1].object("robot")
    assert paper.status == "infeasible"
    assert paper.reason.startswith("no profile within a_max=1 follows the speed paths found")
    run, optimal = results["optimal"]
    assert optimal.object("robot").status == "planned"
    assert verify_plan(run, optimal) == []


@pytest.mark.parametrize(("a_max", "until"), [(5.0, 14.0), (10.0, 10.0)])
def test_a_motion_that_stops_never_goes_backwards_between_samples(a_max, until):
    # Something ahead at s = 30 until `until`: brake to a stop, wait, go. Between samples
    # the speed is a quadratic; where it touches 0 with a jerk it dips below (the dip rows
    # keep it >= 0 within the verifier's tolerance).
    none = lambda t: np.full(t.size, -1)  # noqa: E731
    qp = _blocked_qp(lambda t: np.full(t.size, -np.inf),
                     lambda t: np.where(t < until, 30.0, np.inf), none,
                     lambda t: np.where(t < until, 0, -1), Limits(0.0, 30.0, a_max), "ahead")
    profile = qp.earliest(0.0, 39.0, False)
    tau = np.linspace(0.0, 1.0, 201)[:, None] * np.diff(profile.t)
    v = profile.v[:-1] + profile.a * tau + 0.5 * profile.jerk * tau**2
    assert v.min() >= -LIMIT_RTOL * 30.0
    assert profile.arrival > until


def _objective_by_sums(h, ws, wa, wj, v_nominal):
    """The QP's (P, q) as the sum of its terms in scipy: speed and acceleration diagonals,
    the jerk term as 2 w_j D'D (D's rows (a_{k+1} - a_k) / sqrt(h_k)), the pull on s."""
    import scipy.sparse as sp

    from tigrid.tolerances import QP_REGULARISATION

    n, m = h.size, h.size + 1
    w = np.zeros(m)
    w[:-1] += h / 2
    w[1:] += h / 2
    D = sp.csr_matrix((np.concatenate([1 / np.sqrt(h), -1 / np.sqrt(h)]),
                       (np.tile(np.arange(n), 2),
                        np.concatenate([2 * m + np.arange(1, m), 2 * m + np.arange(n)]))),
                      shape=(n, 3 * m))
    P = sp.diags(np.concatenate([np.full(m, QP_REGULARISATION), 2 * ws * w, 2 * wa * w]))
    P = P + 2 * wj * (D.T @ D)
    q = np.concatenate([np.zeros(m), -2 * ws * w * v_nominal, np.zeros(m)])
    return sp.csc_matrix(sp.triu(P)), q


@settings(max_examples=300, deadline=None)
@given(h=st.lists(st.floats(0.01, 0.5), min_size=1, max_size=30),
       weights=st.tuples(*[st.one_of(st.just(0.0), st.floats(0.01, 10.0))] * 3),
       v_nominal=st.floats(0.0, 30.0))
def test_the_objective_built_in_csc_is_the_sum_of_its_terms(h, weights, v_nominal):
    from types import SimpleNamespace

    from tigrid.planning.optimal import _Problem

    h = np.array(h)
    ws, wa, wj = weights
    problem = SimpleNamespace(n=h.size, h=h, qp=SimpleNamespace(
        v_nominal=v_nominal, weights=Weights(speed=ws, accel=wa, jerk=wj)))
    P, q = _Problem._objective(problem)
    ref_P, ref_q = _objective_by_sums(h, ws, wa, wj, v_nominal)
    ref_P.sort_indices()
    assert P.has_sorted_indices and P.shape == ref_P.shape
    # The same entries to the bit: the plans do not move.
    assert np.array_equal(P.indptr, ref_P.indptr) and np.array_equal(P.indices, ref_P.indices)
    assert np.array_equal(P.data, ref_P.data) and np.array_equal(q, ref_q)
