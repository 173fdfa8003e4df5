"""The broad phase drops only pairs that cannot conflict and changes no result.

References are the brute-force paths: every pair over its whole overlap
(``encounter`` without a window, ``check_object(broad_phase=False)``, ``pair_conflicts``
on every pair, ``build_stg(broad_phase=False)``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from untimed import untimed

from tigrid.check import broad
from tigrid.check.conflicts import pair_conflicts
from tigrid.check.verify import check_object, encounter, encounters
from tigrid.model.geometry import NominalMotion, PiecewiseMotion, Route, is_straight_nominal
from tigrid.model.plan import Samples
from tigrid.model.scenario import AfterGoal, Arc, Line, ObjectSpec, load_scenario, parse_scenario
from tigrid.planning import stg as stg_module
from tigrid.planning.planner import plan
from tigrid.planning.stg import build_stg
from tigrid.study.families import fleet

STEP = 0.05
# Piecewise motions draw one acceleration a second: generation is slow on a busy machine.
_SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large]


@st.composite
def routes(draw):
    """A line or a line and an arc, within a 100 x 100 square (so pairs often meet)."""
    start = (draw(st.floats(0, 100)), draw(st.floats(0, 100)))
    angle = draw(st.floats(0, 2 * math.pi))
    length = draw(st.floats(10, 80))
    end = (start[0] + length * math.cos(angle), start[1] + length * math.sin(angle))
    segments = [Line(end)]
    if draw(st.booleans()):
        centre = (end[0] + 15 * math.cos(angle + math.pi / 2),
                  end[1] + 15 * math.sin(angle + math.pi / 2))
        segments.append(Arc(centre, draw(st.floats(30, 120))))
    return Route(start, segments)


@st.composite
def motions(draw, name):
    route = draw(routes())
    radius = draw(st.floats(0.5, 5))
    # No subnormal start times: once Taichi has started, the process may flush subnormals
    # to zero (seen as a start time of 2.2e-309 compared with 0.0 late in the full suite).
    t0 = draw(st.floats(0, 10, allow_subnormal=False))
    after = draw(st.sampled_from(AfterGoal))
    speed = draw(st.floats(2, 12))
    if draw(st.booleans()):
        return NominalMotion(route, radius, name, speed, t0, after)
    # A piecewise motion: speed changes by a drawn acceleration each second, never below 1.
    t, s, v, a = [t0], [0.0], [speed], []
    while s[-1] < route.length:
        acc = draw(st.floats(-2, 2))
        acc = max(acc, 1.0 - v[-1])
        # The last interval ends where the path does, so that the samples have no jump
        # (a remainder too short for a new knot time is absorbed by the last knot).
        rest = route.length - s[-1]
        if rest <= 1e-9 * route.length:
            s[-1] = route.length
            break
        if v[-1] + 0.5 * acc < rest:
            tau, s_next = 1.0, s[-1] + v[-1] + 0.5 * acc
        else:
            tau = 2 * rest / (v[-1] + math.sqrt(max(v[-1] ** 2 + 2 * acc * rest, 0.0)))
            s_next = route.length
        s.append(s_next)
        v.append(v[-1] + acc * tau)
        t.append(t[-1] + tau)
        a.append(acc)
    a.append(0.0)
    return PiecewiseMotion(route, radius, name, t, s, v, a, after)


@settings(max_examples=150, deadline=None, suppress_health_check=_SLOW_OK)
@given(motions("a"), motions("b"))
def test_a_dropped_pair_never_conflicts_and_a_close_one_is_in_its_window(a, b):
    margin = a.radius + b.radius
    win = broad.window(a, b, margin)
    full = encounter(a, b, STEP)
    conflicts = pair_conflicts(a, b)
    event(f"empty={win.empty} conflict={bool(conflicts)} close={full.clearance < margin}")
    if win.empty:
        assert conflicts == []
        assert full.safe and full.clearance >= win.outside - 1e-9
        assert win.outside >= margin
    if full.clearance < margin:
        # Sample times may round across an end of the overlap (a start time of 5e-324
        # gives a first sample at 0.0): a nanosecond of slack.
        assert not win.empty and win.lo - 1e-9 <= full.t <= win.hi + 1e-9
    if conflicts:
        assert not win.empty
        assert all(win.lo <= c.t_first and c.t_last <= win.hi for c in conflicts
                   if math.isfinite(c.t_last))


def _spec(motion) -> ObjectSpec:
    return ObjectSpec(motion.name, True, 1, motion.radius, 1.0, motion.t_start, 100.0, 0.0,
                      100.0, motion.path.start, motion.path.segments)


def _samples(motion) -> Samples:
    t = np.linspace(motion.t_start, motion.t_end, 50)
    xy = motion.position(t)
    zeros = np.zeros_like(t)
    return Samples(t, motion.s(t), zeros, zeros, xy[:, 0], xy[:, 1], zeros)


@settings(max_examples=60, deadline=None, suppress_health_check=_SLOW_OK)
@given(motions("me"), st.lists(motions("other"), min_size=1, max_size=6))
def test_check_object_is_the_same_with_and_without_the_broad_phase(me, others):
    others = [NominalMotion(o.path, o.radius, f"other{k}", 5.0, o.t_start, o.after_goal)
              if k % 2 else o for k, o in enumerate(others)]
    spec, samples = _spec(me), _samples(me)
    fast = check_object(spec, samples, me, others, STEP)
    brute = check_object(spec, samples, me, others, STEP, broad_phase=False)
    collisions = [[v for v in found if v.kind == "collision"] for found in (fast[0], brute[0])]
    assert collisions[0] == collisions[1]
    assert fast[1] == brute[1]


@settings(max_examples=60, deadline=None, suppress_health_check=_SLOW_OK)
@given(motions("me"), st.lists(motions("other"), min_size=1, max_size=6), st.floats(0, 20))
def test_a_known_clearance_is_a_floor_of_the_exact_minimum(me, others, floor):
    # A planner that knows a clearance to other objects (the floor) only needs the pairs
    # that may come closer: the minimum is the brute-force one taken with the floor, and
    # every pair is found safe or not as by brute force.
    brute, clearance = encounters(me, others, STEP, broad_phase=False)
    hits, floored = encounters(me, others, STEP, floor=floor)
    event(f"floor binds={floor <= clearance}")
    assert floored == min(floor, clearance)
    assert [hit.safe for hit in hits] == [hit.safe for hit in brute]


@settings(max_examples=60, deadline=None, suppress_health_check=_SLOW_OK)
@given(motions("me"), st.lists(motions("other"), min_size=1, max_size=6))
def test_a_check_up_to_the_first_collision_finds_the_first_one(me, others):
    spec, samples = _spec(me), _samples(me)
    full = check_object(spec, samples, me, others, STEP)
    quick = check_object(spec, samples, me, others, STEP, first_collision=True)
    collisions = [[v for v in found if v.kind == "collision"] for found in (full[0], quick[0])]
    event(f"collisions={len(collisions[0])}")
    if not collisions[0]:
        assert quick == full
    else:
        assert collisions[1] == collisions[0][:1]


@settings(max_examples=40, deadline=None, suppress_health_check=_SLOW_OK)
@given(routes(), st.lists(motions("obstacle"), min_size=1, max_size=5))
def test_stg_is_the_same_with_and_without_the_broad_phase(path, obstacles):
    kwargs = {"t0": 0.0, "horizon": 30.0, "ds": 1.0}
    fast = build_stg(path, 2.0, 5.0, 0.0, 10.0, obstacles, **kwargs)
    brute = build_stg(path, 2.0, 5.0, 0.0, 10.0, obstacles, broad_phase=False, **kwargs)
    assert np.array_equal(fast.forbidden, brute.forbidden)
    assert np.array_equal(fast.owner, brute.owner)


@st.composite
def lanes(draw, name):
    """Constant speed along one straight line, the obstacles the STG takes in a batch."""
    motion = draw(motions(name))
    return NominalMotion(Route(motion.path.start, motion.path.segments[:1]), motion.radius,
                         name, draw(st.floats(2, 12)), motion.t_start, motion.after_goal)


@settings(max_examples=40, deadline=None, suppress_health_check=_SLOW_OK)
@given(routes(), st.lists(st.one_of(lanes("lane"), motions("other")), min_size=1, max_size=6),
       st.booleans())
def test_stg_of_straight_obstacles_in_a_batch_is_the_one_of_each_alone(path, obstacles,
                                                                         broad_phase):
    kwargs = {"t0": 0.0, "horizon": 30.0, "ds": 1.0, "broad_phase": broad_phase}
    batch = build_stg(path, 2.0, 5.0, 0.0, 10.0, obstacles, **kwargs)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(stg_module, "is_straight_nominal", lambda motion: False)
        alone = build_stg(path, 2.0, 5.0, 0.0, 10.0, obstacles, **kwargs)
    event(f"forbidden cells: {int(batch.forbidden.sum()) > 0}")
    assert np.array_equal(batch.forbidden, alone.forbidden)
    assert np.array_equal(batch.owner, alone.owner)


def test_parallel_lanes_are_dropped_by_their_boxes():
    lane = Route((0.0, 0.0), [Line((400.0, 0.0))])
    neighbour = Route((0.0, 10.0), [Line((400.0, 10.0))])
    a = NominalMotion(lane, 2.0, "a", 5.0, 0.0)
    b = NominalMotion(neighbour, 2.0, "b", 5.0, 0.0)
    win = broad.window(a, b, 4.0)
    assert win.empty and win.outside == 6.0


@pytest.mark.parametrize("source", ["crowded.toml", "composite_path.toml", "fleet"])
def test_plans_are_identical_with_and_without_the_broad_phase(scenarios_dir, source):
    if source == "fleet":
        scenario = parse_scenario(fleet(1, robots=3, obstacles=6, density="dense"))
    else:
        scenario = load_scenario(scenarios_dir / source)
    fast = untimed(plan(scenario).plan.to_dict())
    brute = untimed(plan(scenario, broad_phase=False).plan.to_dict())
    assert fast == brute
    planned = [o for o in brute["objects"] if o["status"] == "planned"]
    assert planned, "the scenario must exercise the planner, not only the nominal check"


@settings(max_examples=200, deadline=None)
@given(motions("m"), st.floats(0, 100), st.floats(0, 100), st.floats(0, 50), st.floats(0, 50))
def test_a_motion_is_in_a_box_only_within_its_box_times(motion, x, y, w, h):
    box = np.array([x, y, x + w, y + h])
    t_lo, t_hi = broad.box_times(motion, box)
    t = np.linspace(motion.t_start - 5, motion.t_end + 5, 2001)
    p = motion.position(t)
    inside = np.all((p >= box[:2]) & (p <= box[2:]), axis=1)
    assert np.all((t[inside] >= t_lo) & (t[inside] <= t_hi))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(motions("m"), st.floats(0, 100), st.floats(0, 100),
                          st.floats(0, 50), st.floats(0, 50)), min_size=1, max_size=8))
def test_box_times_of_many_straight_motions_are_each_ones(rows):
    rows = [row for row in rows if is_straight_nominal(row[0])]
    if not rows:
        return
    boxes = np.array([[x, y, x + w, y + h] for _, x, y, w, h in rows])
    t_lo, t_hi = broad.straight_box_times([row[0] for row in rows], boxes)
    alone = [broad.box_times(row[0], box) for row, box in zip(rows, boxes, strict=True)]
    assert np.array_equal(np.column_stack([t_lo, t_hi]), np.array(alone))


@settings(max_examples=50, deadline=None, suppress_health_check=_SLOW_OK)
@given(st.lists(motions("m"), min_size=1, max_size=6), st.floats(-5, 30), st.floats(0, 80))
def test_tracks_of_many_motions_are_each_ones_position(many, t0, span):
    # The coarse grid's positions: straight constant-speed motions all at once, the
    # others one by one; each row bit for bit what the motion's own position gives.
    t = np.linspace(t0, t0 + span, 97)
    x, y = broad._tracks(broad.Crowd(many), t)
    alone = np.array([m.position(t) for m in many])
    assert np.array_equal(x, alone[..., 0]) and np.array_equal(y, alone[..., 1])


@settings(max_examples=60, deadline=None, suppress_health_check=_SLOW_OK)
@given(motions("me"), st.lists(motions("other"), min_size=2, max_size=8), st.data())
def test_a_part_of_a_crowd_is_the_crowd_of_its_motions(me, others, data):
    # A check takes its others out of one crowd gathered for many checks: windows and
    # checks against that part are those against the list of its motions.
    index = data.draw(st.lists(st.integers(0, len(others) - 1), max_size=10))
    part = broad.Crowd(others).take(index)
    listed = [others[k] for k in index]
    assert list(part) == listed
    again = data.draw(st.lists(st.integers(0, max(len(index) - 1, 0)), max_size=6)
                      if index else st.just([]))
    assert list(part.take(again)) == [listed[k] for k in again]
    if index:  # a mask is not a list of positions
        with pytest.raises(TypeError):
            part.take(np.ones(len(index), dtype=bool))
    margins = np.full(len(index), 0.5)
    got, want = broad.windows(me, part, margins), broad.windows(me, listed, margins)
    for key in ("lo", "hi", "outside"):
        assert np.array_equal(getattr(got, key), getattr(want, key))
    spec, samples = _spec(me), _samples(me)
    assert check_object(spec, samples, me, part, STEP) == \
        check_object(spec, samples, me, listed, STEP)


@settings(max_examples=150, deadline=None, suppress_health_check=_SLOW_OK)
@given(motions("a"), motions("b"), st.floats(-5, 40))
def test_a_pair_proven_above_a_floor_never_comes_below_it(a, b, floor):
    # The exact minimum's pass skips a pair proven to stay above the smallest clearance
    # found: the proof must hold against the pair's own encounter.
    from tigrid.check.verify import _stays_above

    if _stays_above(a, b, floor):
        event("proven")
        assert encounter(a, b, STEP).clearance > floor


def test_a_far_pair_is_proven_above_its_distance_only():
    # Two robots on parallel lanes 20 apart (radii 1 + 1): clearance 18 all along.
    from tigrid.check.verify import _stays_above

    lane = [NominalMotion(Route((0.0, y), [Line((100.0, y))]), 1.0, f"r{y:g}", 5.0, 0.0,
                          AfterGoal.VANISH) for y in (0.0, 20.0)]
    assert _stays_above(*lane, 17.9)
    assert not _stays_above(*lane, 18.0)  # the proof keeps CONTACT in hand
    assert not _stays_above(*lane, math.inf)


def test_a_jump_over_an_obstacle_keeps_the_pair():
    # The samples jump from s = 10 to s = 30 at a knot, over an obstacle parked at s = 20:
    # every sampled distance is 10 or more, so only the jump in the bound keeps the pair
    # (the mutant that leaves jumps out of the broad phase drops it).
    route = Route((0.0, 0.0), [Line((100.0, 0.0))])
    jumping = PiecewiseMotion(route, 1.0, "a", [0.0, 1.0, 2.0], [0.0, 5.0, 30.0],
                              [5.0, 5.0, 5.0], [0.0, 0.0, 0.0])
    assert jumping.jump == pytest.approx(20.0)
    still = PiecewiseMotion(Route((20.0, 0.0), [Line((20.0, 10.0))]), 1.0, "b",
                            [0.0, 2.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    (found,) = broad.windows(jumping, [still], np.array([1e-3]))
    assert not found.empty


@settings(max_examples=40, deadline=None, suppress_health_check=_SLOW_OK)
@given(routes(), st.lists(motions("obstacle"), min_size=1, max_size=5), st.floats(0.5, 4.0))
def test_stg_kernel_gives_the_cells_of_the_definition(path, obstacles, radius):
    """The compiled distance test against the definition, cell by cell in numpy: the
    smallest ``distance - threshold`` over the obstacles present in the cell's span (at
    the clamped time), forbidden below 0, the first obstacle winning a tie. Cells within
    1e-9 of a threshold (or of a tie) may differ by the rounding of the distance."""
    stg = build_stg(path, radius, 5.0, 0.0, 10.0, obstacles, t0=0.0, horizon=30.0, ds=1.0)
    s, t, ds, dt = stg.s, stg.t, stg.ds, stg.dt
    p = path.position(s)
    best, second = np.full(stg.shape, np.inf), np.full(stg.shape, np.inf)
    owner = np.full(stg.shape, -1)
    for j, o in enumerate(obstacles):
        present = t + dt / 2 >= o.t_start
        if o.after_goal is AfterGoal.VANISH:
            present &= t - dt / 2 <= o.t_end
        q = o.position(np.clip(t, o.t_start, o.t_end))
        gap = np.hypot(p[:, None, 0] - q[None, :, 0], p[:, None, 1] - q[None, :, 1]) - (
            radius + o.radius + ds / 2 + o.v_bound * dt / 2)
        gap[:, ~present] = np.inf
        closer = gap < best
        second = np.where(closer, best, np.minimum(second, gap))
        best[closer], owner[closer] = gap[closer], j
    sure = np.abs(best) > 1e-9
    event(f"forbidden cells: {int(stg.forbidden.sum()) > 0}")
    assert np.array_equal(stg.forbidden[sure], (best < 0)[sure])
    with np.errstate(invalid="ignore"):  # inf - inf where no obstacle is present
        clear_winner = sure & (best < 0) & (second - best > 1e-9)
    assert np.array_equal(stg.owner[clear_winner], owner[clear_winner])
    assert np.all(stg.owner[~stg.forbidden] == -1)


def test_stg_kernel_gives_a_tie_to_the_first_obstacle():
    # Two copies of one crossing obstacle: every cell they forbid is the first one's.
    path = Route((0.0, 0.0), [Line((60.0, 0.0))])
    crossing = Route((30.0, -30.0), [Line((30.0, 30.0))])
    twins = [NominalMotion(crossing, 2.0, name, 5.0, 1.0) for name in ("first", "second")]
    stg = build_stg(path, 2.0, 5.0, 0.0, 10.0, twins, t0=0.0, horizon=20.0, ds=1.0)
    assert stg.forbidden.any()
    assert np.all(stg.owner[stg.forbidden] == 0)
