"""Space/time graphs: exact regions against dense brute force, paper rectangles by hand."""

import math

import numpy as np
import pytest

from tigrid.errors import PlanningError
from tigrid.model.geometry import NominalMotion, PiecewiseMotion, Route, nominal_motion
from tigrid.model.scenario import AfterGoal, Arc, Line, ObjectSpec, Regions, load_scenario
from tigrid.model.settings import ObjectGrid, Settings
from tigrid.planning.stg import build_stg, object_stg


def colliding(path, radius, obstacles, s, t):
    """True collision of the dominant disk at s with any present obstacle at t (broadcast)."""
    s, t = np.broadcast_arrays(np.asarray(s, float), np.asarray(t, float))
    p = path.position(s)
    hit = np.zeros(s.shape, dtype=bool)
    for o in obstacles:
        d = np.linalg.norm(p - o.position(t), axis=-1)
        hit |= o.present(t) & (d < radius + o.radius)
    return hit


def cell_samples(stg, n=5):
    """n x n points spread over every cell, edges included: shapes (n_s, n_t, n, n)."""
    u = np.linspace(-0.5, 0.5, n)
    s = stg.s[:, None, None, None] + stg.ds * u[None, None, :, None]
    t = stg.t[None, :, None, None] + stg.dt * u[None, None, None, :]
    return s, t


def line(a, b):
    return Route(a, [Line(b)])


@pytest.fixture(scope="module")
def mixed():
    """A curved dominant path and obstacles that appear, vanish, park and decelerate on it."""
    path = Route((0.0, 0.0), [Line((40.0, 0.0)), Arc((40.0, 20.0), 180.0)])
    decel = line((75.0, 20.0), (45.0, 20.0))
    obstacles = [
        NominalMotion(line((20.0, -15.0), (20.0, 15.0)), 3.0, "crossing", 6.0, 1.0),
        # appears on the path at t = 6 and parks on it (stay)
        NominalMotion(line((30.0, 0.5), (30.0, 4.0)), 2.0, "parks", 1.0, 6.0, AfterGoal.STAY),
        # ends on the arc and vanishes there
        NominalMotion(line((40.0, 60.0), (40.0, 40.0)), 2.5, "vanishes", 2.0, 0.0),
        PiecewiseMotion(decel, 2.0, "decelerates", [4.0, 8.0], [0.0, 24.0], [10.0, 2.0],
                        [-2.0, 0.0]),
    ]
    stg = build_stg(path, 2.0, 5.0, 0.0, 10.0, obstacles, t0=0.0, horizon=25.0,
                    ds=path.length / 60)
    return path, obstacles, stg


def test_exact_free_cells_are_free(mixed):
    path, obstacles, stg = mixed
    s, t = cell_samples(stg)
    hit = colliding(path, 2.0, obstacles, s, t).any(axis=(2, 3))
    assert stg.forbidden.any()
    assert not (hit & ~stg.forbidden).any(), "a free cell contains a colliding point"


def test_exact_centres_in_collision_are_forbidden(mixed):
    path, obstacles, stg = mixed
    centre_hit = colliding(path, 2.0, obstacles, stg.s[:, None], stg.t[None, :])
    assert centre_hit.any() and not (centre_hit & ~stg.forbidden).any()


def test_owner_marks_the_forbidding_obstacle(mixed):
    path, obstacles, stg = mixed
    assert stg.obstacle_names == ("crossing", "parks", "vanishes", "decelerates")
    assert stg.owner.dtype == np.int16
    np.testing.assert_array_equal(stg.owner >= 0, stg.forbidden)
    assert set(np.unique(stg.owner)) == {-1, 0, 1, 2, 3}
    k, m = stg.index(30.0, 20.0)  # only the parked obstacle is near (30, 0) at t = 20
    assert stg.owner[k, m] == 1
    k, m = stg.index(20.0, 1.0 + 15.0 / 6.0)  # "crossing" reaches (20, 0) at t = 3.5
    assert stg.owner[k, m] == 0


def test_presence_respects_start_and_vanish(mixed):
    _, _, stg = mixed
    k = stg.index(30.0, 0.0)[0]
    m6 = stg.index(0.0, 6.0)[1]
    assert not stg.forbidden[k, : m6 - 1].any()  # 'parks' is not there before t = 6 ...
    assert stg.forbidden[k, m6:].all()           # ... and never leaves after
    # "vanishes" ends on the path's end (40, 40) at t = 10
    k_top = stg.s.size - 1
    m10 = stg.index(0.0, 10.0)[1]
    assert stg.forbidden[k_top, m10 - 3: m10 + 1].all()
    assert not stg.forbidden[k_top, m10 + 2:].any()


def test_exact_margin_is_about_one_cell():
    # 90-degree crossing at equal speeds: the inflation ds/2 + v dt/2 is one cell (ds) in
    # distance, and |grad distance| = 1 in normalised (s, v0 t), so at most ~1 cell in grid.
    path = line((0.0, 0.0), (60.0, 0.0))
    obstacles = [NominalMotion(line((30.0, -30.0), (30.0, 30.0)), 3.0, "j", 5.0, 0.0)]
    stg = build_stg(path, 3.0, 5.0, 0.0, 10.0, obstacles, t0=0.0, horizon=12.0, ds=0.5)
    fine = 4
    u = (np.arange(fine * stg.shape[0]) - (fine - 1) / 2) / fine
    w = (np.arange(fine * stg.shape[1]) - (fine - 1) / 2) / fine
    hit = colliding(path, 3.0, obstacles, u[:, None] * stg.ds, w[None, :] * stg.dt)
    true_k, true_m = np.nonzero(hit)
    true_pts = np.stack([u[true_k], w[true_m]], axis=-1)  # in cell units
    centre_hit = colliding(path, 3.0, obstacles, stg.s[:, None], stg.t[None, :])
    extra = np.argwhere(stg.forbidden & ~centre_hit)
    assert extra.size
    gaps = np.array([np.min(np.hypot(*(true_pts - cell).T)) for cell in extra])
    assert gaps.max() <= 1.5


def test_grid_axes_and_properties():
    path = line((0.0, 0.0), (10.0, 0.0))
    stg = build_stg(path, 1.0, 2.0, 0.5, 4.0, [], s_range=(2.0, 9.0), t0=3.0, horizon=5.0,
                    ds=0.3)
    assert stg.s[0] == 2.0 and stg.s[-1] == 9.0
    assert stg.ds == pytest.approx(7.0 / 24) and stg.dt == pytest.approx(stg.ds / 2.0)
    np.testing.assert_allclose(np.diff(stg.s), stg.ds)
    assert stg.t[0] == 3.0 and stg.t[-1] >= 8.0 - 1e-12 and stg.t[-2] < 8.0
    assert stg.shape == (25, stg.t.size) and not stg.forbidden.any()
    assert (stg.owner == -1).all()
    assert stg.spacing == (stg.ds, stg.ds)
    assert stg.cone == (0.5, 4.0)
    assert stg.index(2.0 + 3 * stg.ds + 0.1 * stg.ds, 100.0) == (3, stg.t.size - 1)
    k, m = stg.index(np.array([0.0, 9.0]), np.array([3.0, 3.0]))
    np.testing.assert_array_equal(k, [0, 24])
    stg0 = build_stg(path, 1.0, 2.0, 0.0, 4.0, [], t0=0.0, horizon=1.0, ds=1.0)
    assert stg0.cone == (0.5, math.inf)


def test_build_stg_rejects_bad_grid():
    path = line((0.0, 0.0), (10.0, 0.0))
    with pytest.raises(ValueError, match="ds must be > 0"):
        build_stg(path, 1.0, 2.0, 0.0, 4.0, [], t0=0.0, horizon=1.0, ds=0.0)
    with pytest.raises(ValueError, match="s_range"):
        build_stg(path, 1.0, 2.0, 0.0, 4.0, [], s_range=(5.0, 5.0), t0=0.0, horizon=1.0,
                  ds=1.0)


def paper_expected(stg, s_c, sigma_c, t_start_j, v_j, r_i, r_j, a_deg, present):
    """Eqs. 1-3 by hand; also the cells too close to the rectangle's edge to call."""
    a = math.radians(a_deg if a_deg <= 90 else 180 - a_deg)
    mfd_ij = 2 * r_i / math.tan(a) + 2 * r_j / math.sin(a)
    mfd_ji = 2 * r_j / math.tan(a) + 2 * r_i / math.sin(a)
    fti = mfd_ji / v_j
    t_c = t_start_j + sigma_c / v_j
    ds_edge = np.abs(np.abs(stg.s - s_c) - mfd_ij / 2)
    dt_edge = np.abs(np.abs(stg.t - t_c) - fti / 2)
    inside = ((np.abs(stg.s - s_c) <= mfd_ij / 2)[:, None]
              & ((np.abs(stg.t - t_c) <= fti / 2) & present)[None, :])
    edge = (ds_edge < 1e-6)[:, None] | (dt_edge < 1e-6)[None, :]
    return inside, edge


def test_paper_rectangle_example2(scenarios_dir):
    # object1 (R 10) along y = 110 crosses object3 (R 5, 22.36 mm/s) at (60, 110) at
    # 63.43 degrees (cos a = 1/sqrt 5); object3 is 111.8 mm along its path there.
    sc = load_scenario(scenarios_dir / "paper_example2.toml")
    o3 = nominal_motion(sc.object("object3"))
    path = line((10.0, 110.0), (210.0, 110.0))
    stg = build_stg(path, 10.0, 10.0, 0.0, 30.0, [o3], t0=0.0, horizon=20.0, ds=0.25,
                    regions=Regions.PAPER)
    inside, edge = paper_expected(stg, 50.0, math.hypot(50, 100), 0.0, 22.36, 10.0, 5.0,
                                  math.degrees(math.acos(1 / math.sqrt(5))), o3.present(stg.t))
    np.testing.assert_array_equal(stg.forbidden[~edge], inside[~edge])
    assert inside.sum() > 100
    rows = np.flatnonzero(stg.forbidden.any(axis=1))
    assert stg.s[rows[-1]] - stg.s[rows[0]] == pytest.approx(10 + 5 * math.sqrt(5), abs=0.5)


def test_paper_rectangle_obtuse_angle():
    # j crosses i's path at (50, 0) heading 120 degrees: the formulas use a = 60 degrees.
    path = line((0.0, 0.0), (100.0, 0.0))
    e = np.array([math.cos(math.radians(120)), math.sin(math.radians(120))])
    j_start = np.array([50.0, 0.0]) - 40 * e
    j = NominalMotion(Route(tuple(j_start), [Line(tuple(j_start + 120 * e))]), 2.0, "j", 8.0,
                      1.5)
    stg = build_stg(path, 3.0, 5.0, 0.0, 10.0, [j], t0=0.0, horizon=20.0, ds=0.2,
                    regions=Regions.PAPER)
    inside, edge = paper_expected(stg, 50.0, 40.0, 1.5, 8.0, 3.0, 2.0, 120.0,
                                  j.present(stg.t))
    np.testing.assert_array_equal(stg.forbidden[~edge], inside[~edge])
    assert inside.any() and (stg.owner[stg.forbidden] == 0).all()


def test_paper_no_crossing_and_parallel_fallback():
    path = line((0.0, 0.0), (100.0, 0.0))
    short = NominalMotion(line((50.0, 30.0), (50.0, 10.0)), 5.0, "short", 5.0, 0.0)
    kw = dict(t0=0.0, horizon=20.0, ds=0.5)
    stg = build_stg(path, 3.0, 5.0, 0.0, 10.0, [short], regions=Regions.PAPER, **kw)
    assert not stg.forbidden.any()  # the segments do not intersect (extended they would)
    parallel = NominalMotion(line((100.0, 2.0), (0.0, 2.0)), 2.0, "head_on", 5.0, 0.0)
    paper = build_stg(path, 3.0, 5.0, 0.0, 10.0, [parallel], regions=Regions.PAPER, **kw)
    exact = build_stg(path, 3.0, 5.0, 0.0, 10.0, [parallel], **kw)
    assert exact.forbidden.any()
    np.testing.assert_array_equal(paper.forbidden, exact.forbidden)


def test_paper_curved_path_is_an_error():
    arc = Route((0.0, 0.0), [Arc((10.0, 0.0), 90.0)])
    obstacle = NominalMotion(line((0.0, 5.0), (20.0, 5.0)), 1.0, "o", 1.0, 0.0)
    kw = dict(t0=0.0, horizon=5.0, ds=0.5, regions=Regions.PAPER)
    with pytest.raises(PlanningError, match="the path is curved"):
        build_stg(arc, 1.0, 1.0, 0.0, 2.0, [obstacle], **kw)
    curved = NominalMotion(arc, 1.0, "curvy", 1.0, 0.0)
    with pytest.raises(PlanningError, match="object 'curvy' has a curved path"):
        build_stg(line((0.0, 5.0), (20.0, 5.0)), 1.0, 1.0, 0.0, 2.0, [curved], **kw)


def test_paper_rectangles_are_not_conservative():
    # method.md: at 90 degrees the true region spans 2 (R_i + R_j) in s, the paper's 2 R_j.
    path = line((0.0, 0.0), (60.0, 0.0))
    obstacles = [NominalMotion(line((30.0, -30.0), (30.0, 30.0)), 3.0, "j", 5.0, 0.0)]
    kw = dict(t0=0.0, horizon=12.0, ds=0.25)
    paper = build_stg(path, 3.0, 5.0, 0.0, 10.0, obstacles, regions=Regions.PAPER, **kw)
    centre_hit = colliding(path, 3.0, obstacles, paper.s[:, None], paper.t[None, :])
    assert (centre_hit & ~paper.forbidden).any()


def test_defaults():
    def grid(settings=None, min_radius=10.0, t_last=5.0, desired=20.0):
        return (settings or Settings()).grid(length=100.0, speed=10.0, start_time=5.0,
                                             desired=desired, min_radius=min_radius,
                                             t_last=t_last)

    assert grid().ds == 0.25                                          # L / 400
    assert grid(min_radius=0.3).ds == 0.15                            # at most R_min / 2
    assert grid().horizon == 30.0                                     # 2 (t_desired - t0)
    assert grid(t_last=60.0).horizon == 65.0                          # 60 - 5 + 100 / 10
    assert grid(desired=6.0).horizon == 20.0                          # floor 2 L / v0
    given = Settings(ds=0.7, horizon=12.0)
    assert grid(given, min_radius=0.3, t_last=60.0) == ObjectGrid(0.7, 12.0)


def test_object_stg(scenarios_dir):
    sc = load_scenario(scenarios_dir / "paper_example2.toml")
    first = object_stg(sc, "object1")
    assert first.obstacle_names == ("object3", "object4")
    assert first.shape[0] == 401 and first.ds == pytest.approx(0.5)
    second = object_stg(sc, "object2", n_s=101, n_t=57)
    assert second.obstacle_names == ("object1", "object3", "object4")
    assert second.shape == (101, 57)
    assert second.forbidden.any()
    assert object_stg(sc, "object1", regions="paper").forbidden.sum() != first.forbidden.sum()
    with pytest.raises(ValueError, match="not controllable"):
        object_stg(sc, "object3")


def test_bundled_scenarios_build(scenarios_dir):
    for f in sorted(scenarios_dir.glob("*.toml")):
        sc = load_scenario(f)
        for obj in sc.controllable():
            stg = object_stg(sc, obj.name)
            assert stg.s[-1] == pytest.approx(Route(obj.start, obj.path).length)


def _random_robot(rng, arc_chance: float, line_chance: float | None = None) -> ObjectSpec:
    """A robot on a random line in [0, 50]^2, then an arc (``arc_chance``), else a second
    line (``line_chance``, when given)."""
    start = tuple(rng.uniform(0, 50, 2))
    path = [Line(tuple(rng.uniform(0, 50, 2)))]
    if rng.random() < arc_chance:
        path.append(Arc(tuple(rng.uniform(0, 50, 2)), float(rng.uniform(-270, 270))))
    elif line_chance is not None and rng.random() < line_chance:
        path.append(Line(tuple(rng.uniform(0, 50, 2))))
    return ObjectSpec(name="r", controllable=True, priority=1,
                      radius=float(rng.uniform(0.2, 3)), speed=1.0, start_time=0.0,
                      v_max=2.0, v_min=0.0, a_max=1.0, start=start, path=tuple(path))


def test_relevant_never_drops_a_route_that_comes_near():
    # The default horizon ignores obstacles whose route never comes near the path
    # (planning.stg.relevant, refined by halving the sampling): judged here by sampling
    # both routes 2000 times, on random lines and arcs placed to pass close.
    from tigrid.planning.stg import relevant

    rng = np.random.default_rng(7)
    kept = dropped = 0
    for _ in range(150):
        obj = _random_robot(rng, arc_chance=0.5)
        other = NominalMotion(Route(tuple(rng.uniform(0, 50, 2)),
                                    [Line(tuple(rng.uniform(0, 50, 2)))]),
                              float(rng.uniform(0.2, 3)), "o", 1.0, 0.0)
        mine = Route(obj.start, obj.path)
        a = mine.position(np.linspace(0, mine.length, 2000))
        b = other.path.position(np.linspace(0, other.path.length, 2000))
        closest = min(float(np.min(np.hypot(a[k:k + 500, None, 0] - b[None, :, 0],
                                            a[k:k + 500, None, 1] - b[None, :, 1])))
                      for k in range(0, 2000, 500))
        near = closest < obj.radius + other.radius
        assert relevant(obj, other) or not near
        kept += near
        dropped += not relevant(obj, other)
    assert kept > 10 and dropped > 10  # both cases occur


def test_relevant_many_gives_the_answers_of_relevant():
    # relevant_many decides lines by their exact distance and samples only the doubtful
    # pairs: the answers must be relevant()'s, also for routes placed just around the
    # thresholds (R_i + R_j, and R_i + R_j plus the finest sampling's slack).
    from tigrid.planning.stg import relevant, relevant_many

    rng = np.random.default_rng(11)
    kept = total = 0
    for _ in range(40):
        obj = _random_robot(rng, arc_chance=0.3, line_chance=0.5)
        start, path = obj.start, obj.path
        others = []
        for _ in range(30):
            # A parallel copy of the path's first line, offset by about the thresholds.
            radius = float(rng.uniform(0.2, 3))
            direction = np.subtract(path[0].end, start) / np.hypot(*np.subtract(path[0].end,
                                                                                 start))
            normal = np.array([-direction[1], direction[0]])
            offset = (obj.radius + radius) * float(rng.choice([0.999, 1.0, 1.001, 1.3, 1.6]))
            a = np.add(start, offset * normal) + rng.uniform(-5, 5) * direction
            b = np.add(path[0].end, offset * normal) + rng.uniform(-5, 5) * direction
            if rng.random() < 0.5:
                a, b = tuple(rng.uniform(0, 50, 2)), tuple(rng.uniform(0, 50, 2))
            others.append(NominalMotion(Route(tuple(map(float, a)), [Line(tuple(map(float, b)))]),
                                        radius, "o", 1.0, 0.0))
        got = relevant_many(obj, others)
        assert got.tolist() == [relevant(obj, o) for o in others]
        kept += int(got.sum())
        total += got.size
    assert 0.2 * total < kept < 0.8 * total  # both answers occur
