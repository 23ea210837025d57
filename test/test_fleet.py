"""
plan_fleet: k robots' tours against brute force, and one robot as plan().

Valid and exact tours, reachability per component, and one clear error for every bad input.
"""

from conftest import random_free_points, SQUARE
import numpy as np
import pytest
import shapely
from shapely.geometry import LineString
from tsp_mds_planner import (InvalidGoalsError, InvalidParameterError, PolygonMap, SolverParams,
                             TourPlanner)
from tsp_mds_planner.errors import PlanCancelled, UnreachableGoalError
from tsp_mds_planner.ordering import fleet_search
from tsp_mds_planner.ordering.local_search import nearest_neighbours

#: A wall across the square: two free-space parts, y < 4 and y > 6.
WALL = [[[-1, 4], [11, 4], [11, 6], [-1, 6]]]


@pytest.fixture(scope='module')
def walled():
    """Return the square cut in two by a wall."""
    return TourPlanner.precompute(PolygonMap.from_rings(SQUARE, WALL))


def _held_karp(d: np.ndarray, start: int, goals: list[int], end: int | None,
               closed: bool) -> dict[int, float]:
    """
    Return the shortest route from ``start`` through every subset of ``goals`` (bit masks).

    Back to the start (closed), to ``end`` (fixed) or to its last goal (open).
    """
    g = len(goals)
    dp = np.full((1 << g, g), np.inf)
    for j in range(g):
        dp[1 << j, j] = d[start, goals[j]]
    for mask in range(1, 1 << g):
        for j in range(g):
            if not np.isfinite(dp[mask, j]):
                continue
            for t in range(g):
                if not mask & (1 << t):
                    nxt = mask | (1 << t)
                    dp[nxt, t] = min(dp[nxt, t], dp[mask, j] + d[goals[j], goals[t]])
    best = {0: 0.0 if closed or end is None else d[start, end]}
    for mask in range(1, 1 << g):
        if closed:
            tail = [d[goals[j], start] for j in range(g)]
        elif end is not None:
            tail = [d[goals[j], end] for j in range(g)]
        else:
            tail = [0.0] * g
        best[mask] = float(min(dp[mask, j] + tail[j] for j in range(g)))
    return best


def _brute_force(d, n, starts, ends, modes, objective):
    """Optimal makespan (or sum) of two robots over every split of the n goals."""
    goals = list(range(n))
    routes = [_held_karp(d, starts[r], goals, ends[r], modes[r] == 'closed') for r in range(2)]
    full = (1 << n) - 1
    values = []
    for mask in range(1 << n):
        a, b = routes[0][mask], routes[1][full ^ mask]
        values.append(max(a, b) if objective == 'minmax' else a + b)
    return min(values)


def _check_fleet(planner, fleet, goals, starts, modes, ends):
    """
    Every goal once; each path starts at its start, passes its goals in order, ends where it must.

    It stays in the free space and is as long as its length, which is exact.
    """
    visited = np.concatenate([t.order for t in fleet.tours])
    assert sorted(visited.tolist()) == sorted(set(range(len(goals))) - set(fleet.skipped))
    free = planner.map.free_space.buffer(1e-6)
    for r, tour in enumerate(fleet.tours):
        assert tour.end_mode == modes[r]
        assert np.allclose(tour.path[0], starts[r])
        last = {'closed': starts[r], 'fixed': ends[r],
                'open': goals[tour.order[-1]] if len(tour.order) else starts[r]}[modes[r]]
        assert np.allclose(tour.path[-1], last)
        # The goals appear along the path in the tour's order.
        at = 0
        for g in tour.order:
            hits = np.flatnonzero(np.all(np.isclose(tour.path[at:], goals[g]), axis=1))
            assert len(hits), f'goal {g} of robot {r} is not on its path after vertex {at}'
            at += int(hits[0])
        assert np.linalg.norm(np.diff(tour.path, axis=0), axis=1).sum() == pytest.approx(
            tour.length, rel=1e-9, abs=1e-9)
        if len(tour.path) > 1:
            assert shapely.covers(free, LineString(tour.path))
        cities = np.vstack([starts[r][None], goals[tour.order]])
        if modes[r] == 'fixed':
            cities = np.vstack([cities, ends[r][None]])
        d = planner.metric.distance_matrix(planner.metric.point_set(cities))
        legs = d[np.arange(len(cities) - 1), np.arange(1, len(cities))].sum()
        if modes[r] == 'closed':
            legs += d[len(cities) - 1, 0]
        assert tour.length == pytest.approx(legs, rel=1e-9, abs=1e-9)
    assert fleet.makespan == max(t.length for t in fleet.tours)
    assert fleet.total_length == pytest.approx(sum(t.length for t in fleet.tours), rel=1e-12)


@pytest.mark.parametrize('objective', ['minmax', 'minsum'])
@pytest.mark.parametrize('modes', [('closed', 'closed'), ('open', 'open'), ('fixed', 'closed'),
                                   ('open', 'fixed')])
@pytest.mark.parametrize('seed', range(4))
def test_two_robots_near_brute_force_optimum(planner, seed, modes, objective):
    """
    On n <= 8 goals and two robots the makespan or the sum is within 2 % of the optimum.

    The makespan with min-max and the default budget, the sum with min-sum and 3000 kicks (its
    default 1000 left one case of 32 at 2.7 %, one robot serving every goal where the other one
    could on its way to its dock); the optimum is over every split and order.
    """
    n = 5 + seed % 4
    pts = random_free_points(planner.map, n + 4, 700 + seed)
    goals, starts, fixed_ends = pts[:n], pts[n:n + 2], pts[n + 2:]
    ends = [fixed_ends[r] if modes[r] == 'fixed' else None for r in range(2)]
    params = SolverParams(seed=seed, refine_kicks=-1 if objective == 'minmax' else 3000)
    fleet = planner.plan_fleet(goals, starts, params, end_modes=modes, ends=ends,
                               objective=objective)
    _check_fleet(planner, fleet, goals, starts, modes, ends)
    d = planner.metric.distance_matrix(planner.metric.point_set(pts))
    best = _brute_force(d, n, [n, n + 1], [n + 2 if modes[0] == 'fixed' else None,
                                           n + 3 if modes[1] == 'fixed' else None],
                        modes, objective)
    got = fleet.makespan if objective == 'minmax' else fleet.total_length
    assert got <= 1.02 * best + 1e-9


@pytest.mark.parametrize('refine', ['none', 'embedding', 'geodesic', 'sparse', 'auto'])
@pytest.mark.parametrize('end_mode', ['closed', 'open', 'fixed'])
def test_one_robot_is_plan(planner, refine, end_mode):
    """With one robot the fleet's tour is plan()'s: the same order and the same length."""
    pts = random_free_points(planner.map, 42, 17)
    goals, start, end = pts[:40], pts[40], pts[41]
    end = end if end_mode == 'fixed' else None
    params = SolverParams(refine=refine, seed=2)
    fleet = planner.plan_fleet(goals, [start], params, end_modes=[end_mode], ends=[end])
    tour = planner.plan(goals, params, start=start, end_mode=end_mode, end=end)
    (robot,) = fleet.tours
    assert np.array_equal(robot.order, tour.order)
    assert robot.length == tour.length
    assert np.array_equal(robot.path, tour.path)
    assert fleet.refine == tour.refine and fleet.makespan == tour.length


@pytest.mark.parametrize('refine', ['none', 'embedding', 'geodesic', 'sparse'])
@pytest.mark.parametrize('k', [2, 3, 5])
def test_every_goal_once_on_valid_exact_paths(planner, refine, k):
    """
    Every goal is visited by exactly one robot.

    Each path is collision-free, passes its goals in order, ends where its end mode says and is as
    long as reported (every refine mode, closed, open and fixed ends mixed).
    """
    pts = random_free_points(planner.map, 60 + 2 * k, 30 + k)
    goals, starts, fixed_ends = pts[:60], pts[60:60 + k], pts[60 + k:]
    modes = [('closed', 'open', 'fixed')[r % 3] for r in range(k)]
    ends = [fixed_ends[r] if modes[r] == 'fixed' else None for r in range(k)]
    for objective in ('minmax', 'minsum'):
        fleet = planner.plan_fleet(goals, starts, SolverParams(refine=refine, seed=1),
                                   end_modes=modes, ends=ends, objective=objective)
        _check_fleet(planner, fleet, goals, starts, modes, ends)
        assert fleet.refine == refine and fleet.objective == objective


@pytest.mark.parametrize('split', ['som', 'kmeans', 'random'])
def test_every_split_gives_a_valid_fleet(planner, split):
    """The three initial splits of the ablation each end in valid tours of every goal."""
    pts = random_free_points(planner.map, 84, 5)
    goals, starts = pts[:80], pts[80:]
    fleet = planner.plan_fleet(goals, starts, SolverParams(seed=3), split=split)
    _check_fleet(planner, fleet, goals, starts, ['closed'] * 4, [None] * 4)


def test_minmax_balances_and_minsum_saves(planner):
    """
    On the same goals min-max has the shorter longest tour, min-sum the shorter sum.

    And min-max beats a single robot's tour by far.
    """
    pts = random_free_points(planner.map, 123, 8)
    goals, starts = pts[:120], pts[120:]
    minmax = planner.plan_fleet(goals, starts, objective='minmax')
    minsum = planner.plan_fleet(goals, starts, objective='minsum')
    alone = planner.plan(goals, start=starts[0])
    assert minmax.makespan < minsum.makespan
    assert minsum.total_length < minmax.total_length
    assert minmax.makespan < 0.6 * alone.length


def test_same_seed_same_tours(planner):
    """Same inputs and seed, same tours; another seed may differ but stays valid."""
    pts = random_free_points(planner.map, 73, 9)
    goals, starts = pts[:70], pts[70:]
    a, b = (planner.plan_fleet(goals, starts, SolverParams(seed=4)) for _ in range(2))
    for x, y in zip(a.tours, b.tours):
        assert np.array_equal(x.order, y.order) and x.length == y.length


def test_more_robots_than_goals_and_an_idle_fixed_robot(planner):
    """
    More robots than goals are allowed: idle robots stay at their start or drive to their end.

    k > n: an idle robot stays at its start (length 0) or, with a fixed end, drives from its
    start to its end, and that counts in the makespan.
    """
    pts = random_free_points(planner.map, 9, 12)
    goals, starts, far_end = pts[:2], pts[2:8], pts[8]
    modes = ['closed'] * 5 + ['fixed']
    ends = [None] * 5 + [far_end]
    fleet = planner.plan_fleet(goals, starts, end_modes=modes, ends=ends)
    _check_fleet(planner, fleet, goals, starts, modes, ends)
    idle = [t for t in fleet.tours if not len(t.order)]
    assert len(idle) >= 4
    for t in idle:
        if t.end_mode == 'closed':
            assert t.length == 0.0 and len(t.path) == 1
    docked = fleet.tours[5]
    d = planner.metric.distance_matrix(planner.metric.point_set(np.vstack([starts[5], far_end])))
    assert docked.length >= d[0, 1] - 1e-9
    assert fleet.makespan >= docked.length


def test_robots_share_only_their_own_part_of_the_free_space(walled):
    """
    Two parts with a robot in each: every goal goes to the robot of its part.

    Goals of a part without a robot are unreachable, or skipped with unreachable_goals: skip.
    """
    goals = np.array([[1, 1], [9, 9], [3, 2], [2, 8], [8, 3], [5, 9]], float)
    starts = np.array([[5, 1], [5, 8]], float)
    fleet = walled.plan_fleet(goals, starts)
    _check_fleet(walled, fleet, goals, starts, ['closed'] * 2, [None] * 2)
    assert sorted(fleet.tours[0].order.tolist()) == [0, 2, 4]
    assert sorted(fleet.tours[1].order.tolist()) == [1, 3, 5]
    # Both robots below the wall: the goals above it are reachable by no robot.
    below = np.array([[5, 1], [1, 3]], float)
    with pytest.raises(UnreachableGoalError, match=r'^goals \[1, 3, 5\] are not reachable from '
                                                   r"any robot's start \(they lie in a "
                                                   r'different connected part of the free '
                                                   r'space\)$'):
        walled.plan_fleet(goals, below)
    skipped = walled.plan_fleet(goals, below, SolverParams(unreachable_goals='skip'))
    assert skipped.skipped == (1, 3, 5)
    _check_fleet(walled, skipped, goals, below, ['closed'] * 2, [None] * 2)


def test_a_goal_some_robots_reach_goes_to_one_of_them(walled):
    """Three robots, two of them above the wall: the goal above goes to one of those two."""
    goals = np.array([[2, 9], [8, 1]], float)
    starts = np.array([[1, 1], [8, 8], [5, 9]], float)
    fleet = walled.plan_fleet(goals, starts, objective='minsum')
    owner = {int(g): r for r, t in enumerate(fleet.tours) for g in t.order}
    assert owner[0] in (1, 2) and owner[1] == 0


@pytest.mark.parametrize('kwargs, error, message', [
    ({'starts': []}, InvalidGoalsError, r'^no robots: starts is empty$'),
    ({'starts': [[1, 1]] * 3, 'max_robots': 2}, InvalidGoalsError,
     r'^3 robots, more than max_robots=2$'),
    ({'starts': [[1, 1], [-5, 1]]}, InvalidGoalsError,
     r'^start of robot 1 \(-5, 1\) is outside the free space$'),
    ({'starts': [[1, 1], [5, 5]]}, InvalidGoalsError,
     r'^start of robot 1 \(5, 5\) is outside the free space$'),
    ({'starts': [[1, float('nan')]]}, InvalidGoalsError,
     r'^start of robot 0 must be an \[x, y\] pair of finite numbers$'),
    ({'starts': [[1, 1], [2, float('inf')]]}, InvalidGoalsError,
     r'^start of robot 1 must be an \[x, y\] pair of finite numbers$'),
    ({'end_modes': ['closed']}, InvalidParameterError, r'^end_modes has 1 entries for 2 robots$'),
    ({'end_modes': ['closed', 'loop']}, InvalidParameterError,
     r"^end_modes\[1\] must be one of 'closed', 'open', 'fixed', got 'loop'$"),
    ({'end_modes': ['fixed', 'open'], 'ends': [[1, 2]]}, InvalidParameterError,
     r'^ends has 1 entries for 2 robots$'),
    ({'end_modes': ['fixed', 'open']}, InvalidParameterError,
     r"^end_modes\[0\] is 'fixed' but ends\[0\] is not given$"),
    ({'end_modes': ['open', 'fixed'], 'ends': [None, [1, 9]]}, InvalidGoalsError,
     r'^end of robot 1 \(1, 9\) lies in another part of the free space than its start$'),
    ({'end_modes': ['open', 'fixed'], 'ends': [None, [5, 5]]}, InvalidGoalsError,
     r'^end of robot 1 \(5, 5\) is outside the free space$'),
    ({'end_modes': ['open', 'fixed'], 'ends': [None, [float('nan'), 1]]}, InvalidGoalsError,
     r'^end of robot 1 must be an \[x, y\] pair of finite numbers$'),
    ({'objective': 'fastest'}, InvalidParameterError,
     r"^objective must be one of 'minmax', 'minsum', got 'fastest'$"),
    ({'split': 'voronoi'}, InvalidParameterError,
     r"^split must be one of 'som', 'kmeans', 'random', got 'voronoi'$"),
    ({'params': SolverParams(max_goals=2)}, InvalidGoalsError,
     r'^3 goals, more than max_goals=2$'),
    ({'goals': [[1, 1], [5, 5], [2, 2]]}, InvalidGoalsError,
     r'^goals \[1\] are outside the free space$'),
    ({'goals': [[1, 1], [np.inf, 2]]}, InvalidGoalsError, r'^goals \[1\] are not finite$'),
])
def test_bad_input_gets_one_clear_error(walled, kwargs, error, message):
    """
    Each bad request is refused with its own message.

    No robots, too many, a start or end outside or not finite, lists of the wrong length, a fixed
    end in another part, unknown objective or split, too many goals, bad goals.
    """
    request = {'goals': [[1, 1], [3, 2], [8, 1]], 'starts': [[1, 1], [9, 2]]}
    request.update(kwargs)
    with pytest.raises(error, match=message):
        walled.plan_fleet(**request)


def test_cancel_stops_the_fleet(planner):
    """A cancelled request stops with PlanCancelled (polled in the SOM and the search)."""
    pts = random_free_points(planner.map, 203, 1)
    with pytest.raises(PlanCancelled):
        planner.plan_fleet(pts[:200], pts[200:], cancelled=lambda: True)
    calls = []

    def later():
        calls.append(1)
        return len(calls) > 30

    with pytest.raises(PlanCancelled):
        planner.plan_fleet(pts[:200], pts[200:], SolverParams(refine_kicks=100000),
                           cancelled=later)


def test_sparse_fleet_of_3000_goals_is_valid_and_exact(planner):
    """
    The sparse mode (no matrix) plans 3000 goals among 4 robots.

    Every goal once, exact lengths, collision-free paths.
    """
    pts = random_free_points(planner.map, 3004, 21)
    goals, starts = pts[:3000], pts[3000:]
    fleet = planner.plan_fleet(goals, starts, SolverParams(refine='auto', refine_kicks=3000))
    assert fleet.refine == 'sparse'
    visited = np.concatenate([t.order for t in fleet.tours])
    assert sorted(visited.tolist()) == list(range(3000))
    free = planner.map.free_space.buffer(1e-6)
    for r, tour in enumerate(fleet.tours):
        assert np.allclose(tour.path[0], starts[r]) and np.allclose(tour.path[-1], starts[r])
        assert shapely.covers(free, LineString(tour.path))
        legs = planner.metric.tour(planner.metric.point_set(
            np.vstack([starts[r][None], goals[tour.order]])), np.arange(len(tour.order) + 1))[0]
        assert tour.length == pytest.approx(legs.sum(), rel=1e-9)


def _euclidean_state(seed, k, modes, objective):
    rng = np.random.default_rng(seed)
    n = 60
    pts = rng.uniform(0, 50, (n + 2 * k, 2))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    tails = np.array([n + r if m == 'closed' else (n + k + r if m == 'fixed' else -1)
                      for r, m in enumerate(modes)])
    owner = rng.integers(0, k, n)
    routes = [np.concatenate([[n + r], np.flatnonzero(owner == r)]) for r in range(k)]
    neigh = nearest_neighbours(d, 8)
    state = fleet_search._fleet_state(routes, tails, neigh, n,
                                      fleet_search.OBJECTIVES[objective], d)
    return state, neigh, d


@pytest.mark.parametrize('objective', ['minmax', 'minsum'])
@pytest.mark.parametrize('seed', range(3))
def test_search_state_stays_consistent(seed, objective):
    """
    After the local search and kicks (kept and undone) the kernels' state matches its routes.

    The kernels' positions, run lengths and route lengths are those of their routes, every goal is
    in one route, and the objective is no worse than after the local search.
    """
    k = 4
    modes = ['closed', 'open', 'fixed', 'closed']
    F, neigh, d = _euclidean_state(seed, k, modes, objective)
    counts = np.zeros(2, dtype=np.int64)
    fleet_search._descend(F, neigh, d, counts, None)
    after_search = fleet_search._objective(F.length)
    rand = np.random.default_rng(seed).integers(0, 2**31 - 1, size=(600, 3), dtype=np.int64)
    fleet_search._kick_rounds(F, neigh, d, rand, 0, 600, 600, 8, 0.0, counts)
    assert 0 < counts[1] < 600  # some kicks kept, some undone
    seen = []
    for r in range(k):
        route = F.routes[r, :F.size[r]]
        assert route[0] == 60 + r
        seen += route[1:].tolist()
        assert np.array_equal(F.pos[route], np.arange(len(route)))
        assert np.all(F.route_of[route] == r)
        legs = d[route[:-1], route[1:]]
        assert np.allclose(F.cum[r, :len(route)], np.concatenate([[0], np.cumsum(legs)]))
        tail = F.tail[r]
        closing = 0.0 if tail < 0 else d[route[-1], tail]
        assert F.length[r] == pytest.approx(legs.sum() + closing, rel=1e-12)
    assert sorted(seen) == list(range(60))
    worst, total = fleet_search._objective(F.length)
    if objective == 'minmax':
        assert worst <= after_search[0] + 1e-9
    else:
        assert total <= after_search[1] + 1e-9
