"""Paths and motions against closed forms."""

import math

import numpy as np
import pytest

from tigrid.model.geometry import (
    NominalMotion,
    PiecewiseMotion,
    Route,
    desired_arrival,
    nominal_motion,
    path_of,
)
from tigrid.model.scenario import AfterGoal, Arc, Line, ObjectSpec, load_scenario


def test_line_closed_form():
    path = Route((1.0, 2.0), [Line((4.0, 6.0))])
    assert path.length == pytest.approx(5.0)
    s = np.linspace(0, 5, 11)
    expected = np.stack([1 + 0.6 * s, 2 + 0.8 * s], axis=-1)
    np.testing.assert_allclose(path.position(s), expected, atol=1e-12)
    np.testing.assert_allclose(path.heading(s), math.atan2(4, 3))
    assert path.is_straight()


@pytest.mark.parametrize("sweep", [90.0, -135.0, 360.0])
def test_arc_closed_form(sweep):
    centre, r, a0 = np.array([3.0, -1.0]), 2.5, math.radians(30)
    start = centre + r * np.array([math.cos(a0), math.sin(a0)])
    path = Route(tuple(start), [Arc(tuple(centre), sweep)])
    turn = math.copysign(1, sweep)
    assert path.length == pytest.approx(r * math.radians(abs(sweep)))
    s = np.linspace(0, path.length, 17)
    angle = a0 + turn * s / r
    np.testing.assert_allclose(path.position(s),
                               centre + r * np.stack([np.cos(angle), np.sin(angle)], -1),
                               atol=1e-12)
    heading = angle + turn * math.pi / 2
    np.testing.assert_allclose(np.cos(path.heading(s)), np.cos(heading), atol=1e-12)
    np.testing.assert_allclose(np.sin(path.heading(s)), np.sin(heading), atol=1e-12)
    assert not path.is_straight()


def test_heading_is_the_derivative_of_position():
    path = Route((0.0, 0.0), [Line((10.0, 0.0)), Arc((10.0, 5.0), 120.0), Line((0.0, 20.0))])
    s = np.linspace(0.01, path.length - 0.01, 200)
    h = 1e-6
    tangent = (path.position(s + h) - path.position(s - h)) / (2 * h)
    np.testing.assert_allclose(np.linalg.norm(tangent, axis=-1), 1.0, atol=1e-5)  # arc length
    np.testing.assert_allclose(np.arctan2(tangent[:, 1], tangent[:, 0]), path.heading(s),
                               atol=1e-5)


@pytest.mark.parametrize("seed", range(20))
def test_heading_of_lines_is_the_general_formula_to_the_bit(seed):
    """Lines-only routes take each segment's wrapped heading: the same numbers as the
    general formula (plan files do not change)."""
    rng = np.random.default_rng(seed)
    ends = [tuple(p) for p in rng.uniform(-50, 50, size=(int(rng.integers(1, 5)), 2))]
    path = Route(tuple(rng.uniform(-50, 50, 2)), [Line(end) for end in ends])
    s = np.concatenate([rng.uniform(-5, path.length + 5, 500), path.segment_ends, [0.0]])
    idx, _ = path._locate(s)
    line = np.arctan2(path._dir[idx, 1], path._dir[idx, 0])
    expected = np.arctan2(np.sin(line), np.cos(line))
    assert np.array_equal(path.heading(s), expected)


def test_composite_chain_is_continuous():
    segs = [Line((100.0, 0.0)), Arc((100.0, 50.0), 90.0), Line((150.0, 150.0)),
            Arc((100.0, 150.0), -45.0)]
    path = Route((0.0, 0.0), segs)
    np.testing.assert_allclose(path.segment_ends,
                               np.cumsum([100, 25 * math.pi, 100, 50 * math.pi / 4]))
    eps = 1e-9
    before = path.position(path.segment_ends[:-1] - eps)
    after = path.position(path.segment_ends[:-1] + eps)
    np.testing.assert_allclose(before, after, atol=1e-6)
    np.testing.assert_allclose(path.position(path.segment_ends[:3]),
                               [(100, 0), (150, 50), (150, 150)], atol=1e-9)
    # line -> tangent arc -> tangent line: the heading is continuous too
    h = path.heading(np.array([100 - eps, 100 + eps, path.segment_ends[1] + eps]))
    np.testing.assert_allclose(h, [0, 0, math.pi / 2], atol=1e-6)
    assert path.end == pytest.approx(tuple(path.position(path.length)))


def test_clipping_shapes_and_straightness():
    path = Route((0.0, 0.0), [Line((1.0, 0.0)), Line((3.0, 0.0))])
    assert path.is_straight()
    assert not Route((0.0, 0.0), [Line((1.0, 0.0)), Line((1.0, 1.0))]).is_straight()
    np.testing.assert_allclose(path.position([-1.0, 10.0]), [(0, 0), (3, 0)])
    assert path.position(np.zeros((4, 5))).shape == (4, 5, 2)
    assert path.heading(np.zeros((4, 5))).shape == (4, 5)
    assert path.position(0.5).shape == (2,)


def test_subtasks():
    path = Route((0.0, 0.0), [Line((10.0, 0.0), arrive=2.0), Line((10.0, 5.0)),
                             Line((10.0, 10.0), arrive=5.0)])
    assert path.subtasks == ((10.0, 2.0), (20.0, 5.0))


def test_nominal_motion_and_presence():
    path = Route((0.0, 0.0), [Line((20.0, 0.0))])
    m = NominalMotion(path, 1.0, "m", speed=4.0, t_start=2.0)
    assert (m.t_start, m.t_end, m.v_bound) == (2.0, 7.0, 4.0)
    np.testing.assert_allclose(m.s([0.0, 2.0, 3.5, 7.0, 9.0]), [0, 0, 6, 20, 20])
    np.testing.assert_allclose(m.position(3.5), (6.0, 0.0))
    t = np.array([1.9, 2.0, 7.0, 7.1])
    np.testing.assert_array_equal(m.present(t), [False, True, True, False])
    stay = NominalMotion(path, 1.0, "m", 4.0, 2.0, AfterGoal.STAY)
    np.testing.assert_array_equal(stay.present(t), [False, True, True, True])


def test_piecewise_motion_closed_form():
    path = Route((0.0, 0.0), [Line((100.0, 0.0))])
    # accelerate 2 from v=1 for 2 s, then cruise at 5 for 3 s, then brake -5 for 1 s
    t, s = [1.0, 3.0, 6.0, 7.0], [0.0, 6.0, 21.0, 23.5]
    v, a = [1.0, 5.0, 5.0, 0.0], [2.0, 0.0, -5.0, 0.0]
    m = PiecewiseMotion(path, 1.0, "p", t, s, v, a)
    assert (m.t_start, m.t_end, m.v_bound) == (1.0, 7.0, 5.0)
    tq = np.array([0.0, 1.0, 2.0, 3.0, 4.5, 6.5, 7.0, 8.0])
    expected = [0, 0, 1 + 1, 6, 6 + 7.5, 21 + 2.5 - 0.625, 23.5, 23.5]
    np.testing.assert_allclose(m.s(tq), expected)
    with pytest.raises(ValueError, match="strictly increasing"):
        PiecewiseMotion(path, 1.0, "p", [0.0, 0.0], [0, 0], [0, 0], [0, 0])


def test_v_bound_counts_end_of_interval_speed():
    path = Route((0.0, 0.0), [Line((100.0, 0.0))])
    m = PiecewiseMotion(path, 1.0, "p", [0.0, 2.0], [0.0, 14.0], [3.0, 3.0], [4.0, 0.0])
    assert m.v_bound == 11.0  # 3 + 4 * 2, reached inside the first interval's end


def test_scenario_objects(scenarios_dir):
    sc = load_scenario(scenarios_dir / "paper_example1.toml")
    robot = sc.object("object1")
    assert path_of(robot).length == pytest.approx(60 * math.pi)
    np.testing.assert_allclose(path_of(robot).position(30 * math.pi), (120, 60), atol=1e-9)
    assert desired_arrival(robot) == 18.84
    obstacle = nominal_motion(sc.object("object3"))
    assert obstacle.t_end == pytest.approx(18.84, abs=0.01)
    sc2 = load_scenario(scenarios_dir / "crowded.toml")
    assert desired_arrival(sc2.object("robot3")) == pytest.approx(80 / 10 + 2.5 * math.pi
                                                                  + 110 / 10)


def _robot(path, start_time=2.0):
    return ObjectSpec("r", True, 1, 1.0, 5.0, start_time, 10.0, 0.0, 1.0, (0.0, 0.0),
                      tuple(path))


def test_desired_arrival_rules():
    # formats.md: the last segment's arrive; else the last earlier arrive plus the
    # remaining length at nominal speed; else start_time + length / speed.
    assert desired_arrival(_robot([Line((30.0, 0.0)), Line((30.0, 40.0), 25.0)])) == 25.0
    assert desired_arrival(_robot([Line((30.0, 0.0), 9.0), Line((30.0, 40.0))])) == \
        pytest.approx(9.0 + 40.0 / 5.0)
    two_earlier = [Line((10.0, 0.0), 4.0), Line((30.0, 0.0), 12.0), Line((30.0, 40.0))]
    assert desired_arrival(_robot(two_earlier)) == pytest.approx(12.0 + 40.0 / 5.0)
    assert desired_arrival(_robot([Line((30.0, 0.0)), Line((30.0, 40.0))])) == \
        pytest.approx(2.0 + 70.0 / 5.0)
