"""Velocity profiles (planning.profile) against constant-acceleration kinematics by hand."""

import math

import numpy as np
import pytest

from tigrid.model.geometry import Route
from tigrid.model.scenario import Line
from tigrid.planning.profile import Limits, constant, join, samples, track

CYCLE = 0.1
LIMITS = Limits(v_min=0.0, v_max=20.0, a_max=2.0)


def line_path(t0, s0, speed, duration):
    """A speed path (columns s, t) at constant ``speed`` from (s0, t0)."""
    t = np.linspace(t0, t0 + duration, 50)
    return np.column_stack([s0 + speed * (t - t0), t])


def assert_kinematics(profile, limits=LIMITS):
    """Constant acceleration per cycle: s and v follow from a exactly, within the limits."""
    h = np.diff(profile.t)
    np.testing.assert_allclose(h, CYCLE, rtol=1e-12)
    np.testing.assert_allclose(profile.v[1:], profile.v[:-1] + profile.a * h, atol=1e-12)
    np.testing.assert_allclose(profile.s[1:], profile.s[:-1] + profile.v[:-1] * h
                               + 0.5 * profile.a * h**2, atol=1e-9)
    assert np.all(np.abs(profile.a) <= limits.a_max * (1 + 1e-12))
    assert np.all(profile.v >= limits.v_min - 1e-12) and np.all(profile.v <= limits.v_max + 1e-12)


def position_at(profile, t):
    """s(t) of the profile by the constant-acceleration formula in t's cycle."""
    k = min(int(np.searchsorted(profile.t, t, side="right")) - 1, profile.a.size - 1)
    tau = t - profile.t[k]
    return profile.s[k] + profile.v[k] * tau + 0.5 * profile.a[k] * tau**2


def test_constant_profile():
    p = constant(2.0, 5.0, 4.0, 25.0, CYCLE)
    assert p.arrival == pytest.approx(2.0 + 20.0 / 4.0)
    assert p.t[0] == 2.0 and p.t[-1] == pytest.approx(7.0) and p.a.size == 50
    np.testing.assert_array_equal(p.a, 0.0)
    np.testing.assert_array_equal(p.v, 4.0)
    np.testing.assert_allclose(p.s, 5.0 + 4.0 * (p.t - 2.0))
    # Not a whole number of cycles: the last knot is the first cycle boundary after arrival.
    q = constant(0.0, 0.0, 3.0, 10.0, CYCLE)
    assert q.t[-2] < q.arrival <= q.t[-1] and q.arrival == pytest.approx(10.0 / 3.0)


def test_following_the_nominal_speed_needs_no_acceleration():
    p = track(line_path(1.0, 0.0, 8.0, 10.0), t0=1.0, v_start=8.0, limits=LIMITS,
              cycle=CYCLE, preview=1.0, s_end=40.0, t_limit=20.0)
    assert_kinematics(p)
    np.testing.assert_allclose(p.a, 0.0, atol=1e-12)
    assert p.arrival == pytest.approx(1.0 + 40.0 / 8.0, abs=1e-9)


def test_a_faster_reference_is_reached_at_a_max():
    # The reference runs at 14 from the start; starting at 8 the object accelerates at
    # a_max (the preview asks for more) and never beyond v_max.
    p = track(line_path(0.0, 0.0, 14.0, 20.0), t0=0.0, v_start=8.0, limits=LIMITS,
              cycle=CYCLE, preview=1.0, s_end=200.0, t_limit=40.0)
    assert_kinematics(p)
    assert p.a[0] == pytest.approx(LIMITS.a_max)
    assert p.v.max() <= LIMITS.v_max
    # It must catch up the lost distance, so it runs faster than 14 for a while, then
    # settles back onto the reference.
    assert p.v.max() > 14.0
    assert abs(position_at(p, p.t[-2]) - 14.0 * p.t[-2]) < 1.0


def test_a_standing_reference_stops_the_object_at_v_min():
    stop = np.array([[0.0, 0.0], [0.0, 30.0]])  # s stays 0: wait for ever
    slow = Limits(v_min=1.5, v_max=20.0, a_max=2.0)
    p = track(stop, t0=0.0, v_start=8.0, limits=slow, cycle=CYCLE, preview=1.0, s_end=50.0,
              t_limit=60.0)
    assert_kinematics(p, slow)
    # Braking at a_max from 8 to v_min takes (8 - 1.5) / 2 = 3.25 s; then it creeps at 1.5.
    assert p.v.min() == pytest.approx(1.5)
    assert np.argmax(p.v <= 1.5 + 1e-12) * CYCLE == pytest.approx(3.3, abs=CYCLE)


def test_the_arrival_is_where_s_reaches_the_end():
    p = track(line_path(0.0, 0.0, 12.0, 20.0), t0=0.0, v_start=8.0, limits=LIMITS,
              cycle=CYCLE, preview=1.0, s_end=97.3, t_limit=40.0)
    assert p.t[-2] < p.arrival <= p.t[-1]
    assert position_at(p, p.arrival) == pytest.approx(97.3, abs=1e-9)
    assert p.s[-2] < 97.3 <= p.s[-1]


def test_no_profile_when_the_horizon_is_too_short():
    assert track(line_path(0.0, 0.0, 8.0, 10.0), t0=0.0, v_start=8.0, limits=LIMITS,
                 cycle=CYCLE, preview=1.0, s_end=80.0, t_limit=5.0) is None


def test_join_chains_legs_at_their_shared_knot():
    first = constant(0.0, 0.0, 4.0, 8.0, CYCLE)            # ends at t = 2, s = 8
    second = constant(2.0, 8.0, 2.0, 12.0, CYCLE)          # 2 more seconds at 2
    joined = join([first, second])
    assert joined.t.size == first.t.size + second.t.size - 1
    assert joined.a.size == first.a.size + second.a.size
    assert joined.arrival == second.arrival and joined.s_end == 12.0
    np.testing.assert_allclose(joined.s[[0, first.t.size - 1, -1]], [0.0, 8.0, 12.0])
    assert join([first]) is first


def test_samples_of_a_constant_profile_on_a_line():
    path = Route((0.0, 0.0), [Line((30.0, 40.0))])          # length 50, heading atan2(4, 3)
    p = constant(1.0, 0.0, 4.0, 50.0, CYCLE)                # arrives at 13.5
    got = samples(p, path, 1.0, 0.02)
    assert got.t[0] == 1.0 and got.t[-1] == pytest.approx(13.5)
    np.testing.assert_allclose(np.diff(got.t), 0.02, atol=1e-9)
    np.testing.assert_allclose(got.s, 4.0 * (got.t - 1.0), atol=1e-9)
    np.testing.assert_allclose(got.v, 4.0)
    np.testing.assert_allclose(got.x, 0.6 * got.s, atol=1e-9)
    np.testing.assert_allclose(got.y, 0.8 * got.s, atol=1e-9)
    np.testing.assert_allclose(got.heading, math.atan2(4.0, 3.0))
    assert got.s[-1] == 50.0


def test_samples_inside_a_cycle_follow_its_acceleration():
    p = track(line_path(0.0, 0.0, 14.0, 20.0), t0=0.0, v_start=8.0, limits=LIMITS,
              cycle=CYCLE, preview=1.0, s_end=120.0, t_limit=40.0)
    path = Route((0.0, 0.0), [Line((120.0, 0.0))])
    got = samples(p, path, 0.0, 0.01)
    inner = got.t < p.t[-2]
    expected = [position_at(p, t) for t in got.t[inner]]
    np.testing.assert_allclose(got.s[inner], expected, atol=1e-9)
    np.testing.assert_allclose(got.v[1:], got.v[:-1] + got.a[:-1] * np.diff(got.t), atol=1e-9)
