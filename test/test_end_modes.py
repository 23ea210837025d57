"""Open and fixed-end tours: near-optimal paths, honoured start and end, rejected bad input."""

import itertools

from conftest import random_free_points, SQUARE
import numpy as np
import pytest
import shapely
from shapely.geometry import LineString
from tsp_mds_planner import (InvalidGoalsError, InvalidParameterError, PolygonMap, SolverParams,
                             TourPlanner)
from tsp_mds_planner.errors import UnreachableGoalError
from tsp_mds_planner.ordering.tour_ends import cut_ring


def _points(planner, n, seed, start, end):
    """Return n goals, the optional start and end, and the exact matrix over all of them."""
    pts = random_free_points(planner.map, n + start + end, seed)
    goals = pts[:n]
    s = pts[n] if start else None
    e = pts[-1] if end else None
    d = planner.metric.distance_matrix(planner.metric.point_set(pts))
    return goals, s, e, d


def _brute_force_path(d, n, start, end):
    """Shortest path from the start (index n, or goal 0) through goals 0..n-1 (to the end)."""
    first = n if start else 0
    rest = [i for i in range(n) if i != first]
    perms = np.array(list(itertools.permutations(rest)), dtype=np.int64).reshape(-1, len(rest))
    paths = np.hstack([np.full((len(perms), 1), first), perms])
    if end:
        paths = np.hstack([paths, np.full((len(perms), 1), len(d) - 1)])
    return float(d[paths[:, :-1], paths[:, 1:]].sum(axis=1).min())


def _check_tour(planner, tour, goals, start, end_mode, end):
    """Permutation of all goals; the path starts and ends where it must, is free and exact."""
    assert sorted(tour.order.tolist()) == list(range(len(goals)))
    first = goals[0] if start is None else start
    if start is None:
        assert tour.order[0] == 0
    last = {'closed': first, 'open': goals[tour.order[-1]], 'fixed': end}[end_mode]
    assert np.allclose(tour.path[0], first) and np.allclose(tour.path[-1], last)
    assert np.linalg.norm(np.diff(tour.path, axis=0), axis=1).sum() == pytest.approx(
        tour.length, rel=1e-9)
    if len(tour.path) > 1:
        assert shapely.covers(planner.map.free_space.buffer(1e-6), LineString(tour.path))


@pytest.mark.parametrize('refine', ['auto', 'sparse'])
@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('end_mode, start', [('open', False), ('open', True),
                                             ('fixed', False), ('fixed', True)])
def test_open_and_fixed_near_brute_force_optimum(planner, seed, end_mode, start, refine):
    """
    On n <= 9 goals open and fixed-end paths are within 2 % of the brute-force optimum.

    The default refinement, and the sparse one with its rule-based dummy city.
    """
    n = 5 + seed % 4 + (not start)
    fixed = end_mode == 'fixed'
    goals, s, e, d = _points(planner, n, 300 + seed, start, fixed)
    tour = planner.plan(goals, SolverParams(refine=refine), start=s, end_mode=end_mode, end=e)
    _check_tour(planner, tour, goals, s, end_mode, e)
    assert tour.length <= 1.02 * _brute_force_path(d, n, start, fixed) + 1e-9


@pytest.mark.parametrize('seed', range(3))
@pytest.mark.parametrize('start', [False, True])
def test_open_saves_at_least_the_longer_leg_at_the_start(planner, seed, start):
    """The open length is at most the closed length minus its longer leg at the start."""
    goals, s, _, d = _points(planner, 30 + 10 * seed, 7 + seed, start, False)
    params = SolverParams(seed=seed)
    closed = planner.plan(goals, params, start=s)
    opened = planner.plan(goals, params, start=s, end_mode='open')
    _check_tour(planner, closed, goals, s, 'closed', None)
    _check_tour(planner, opened, goals, s, 'open', None)
    first = len(goals) if start else 0
    ring = [first, *(i for i in closed.order.tolist() if i != first)]
    longer = max(d[ring[0], ring[1]], d[ring[-1], ring[0]])
    assert opened.length <= closed.length - longer + 1e-9


@pytest.mark.parametrize('refine', ['none', 'embedding', 'geodesic', 'sparse'])
def test_start_and_end_honoured(planner, refine):
    """The path begins at the start and ends at the end; every goal is visited once."""
    goals, s, e, _ = _points(planner, 30, 11, True, True)
    params = SolverParams(refine=refine, seed=1)
    for end_mode, end in (('closed', None), ('open', None), ('fixed', e)):
        tour = planner.plan(goals, params, start=s, end_mode=end_mode, end=end)
        _check_tour(planner, tour, goals, s, end_mode, end)
        assert tour.end_mode == end_mode and np.allclose(tour.start, s)


def test_start_on_a_goal_is_an_extra_point(planner):
    """A start at a goal's position keeps that goal in the order and starts the path there."""
    goals = random_free_points(planner.map, 12, 4)
    tour = planner.plan(goals, start=goals[5], end_mode='open')
    _check_tour(planner, tour, goals, goals[5], 'open', None)
    assert tour.order[0] == 5


@pytest.mark.parametrize('end_mode', ['open', 'fixed'])
def test_single_goal_paths(planner, end_mode):
    """One goal: the open path is the goal itself, the fixed one runs goal -> end."""
    goals, _, e, d = _points(planner, 1, 9, False, True)
    end = e if end_mode == 'fixed' else None
    tour = planner.plan(goals, end_mode=end_mode, end=end)
    assert tour.order.tolist() == [0]
    assert tour.length == pytest.approx(d[0, 1] if end_mode == 'fixed' else 0.0, rel=1e-9)
    _check_tour(planner, tour, goals, None, end_mode, end)


def test_invalid_start_and_end_rejected(planner):
    """A start or end outside the free space, malformed or unreachable is refused by name."""
    goals = random_free_points(planner.map, 5, 1)
    with pytest.raises(InvalidGoalsError, match=r'^start \(-50, 3\) is outside the free space$'):
        planner.plan(goals, start=[-50, 3])
    with pytest.raises(InvalidGoalsError, match=r'^end \(1000, 0\) is outside the free space$'):
        planner.plan(goals, end_mode='fixed', end=[1000, 0])
    with pytest.raises(InvalidGoalsError,
                       match=r'^start must be an \[x, y\] pair of finite numbers$'):
        planner.plan(goals, start=[1.0, float('nan')])
    with pytest.raises(InvalidGoalsError, match=r'^end must be an \[x, y\] pair'):
        planner.plan(goals, end_mode='fixed', end='here')


def test_unreachable_start_rejected():
    """
    Goals in another part of the free space than the start are unreachable from it.

    With skip they are left out, and reachability is measured from the start, not goal 0.
    """
    # A wall across the square makes two components.
    planner = TourPlanner.precompute(PolygonMap.from_rings(SQUARE, [[[-1, 4], [11, 4], [11, 6],
                                                                     [-1, 6]]]))
    with pytest.raises(UnreachableGoalError,
                       match=r'^goals \[0, 1\] are not reachable from the start \(they lie'):
        planner.plan([[1, 1], [3, 3]], start=[2, 8])
    with pytest.raises(UnreachableGoalError, match=r'^no goal is reachable from the start$'):
        planner.plan([[1, 1], [3, 3]], start=[2, 8],
                     params=SolverParams(unreachable_goals='skip'))
    # Goal 0 is below the wall, the start and goals 1 and 3 above: goals 0 and 2 are skipped.
    tour = planner.plan([[1, 1], [2, 9], [3, 3], [8, 8]], start=[2, 8],
                        params=SolverParams(unreachable_goals='skip'))
    assert tour.skipped == (0, 2)
    assert sorted(tour.order.tolist()) == [1, 3]
    assert np.allclose(tour.path[0], [2, 8]) and np.allclose(tour.path[-1], [2, 8])
    with pytest.raises(UnreachableGoalError,
                       match=r'^end \(1, 1\) is not reachable from the goals'):
        planner.plan([[2, 9], [8, 8]], start=[2, 8], end_mode='fixed', end=[1, 1])


def test_end_mode_checked(planner):
    """Unknown end modes, 'fixed' without an end and an end without 'fixed' are refused."""
    goals = random_free_points(planner.map, 5, 1)
    with pytest.raises(InvalidParameterError, match=r"end_mode must be one of 'closed', "
                                                    r"'open', 'fixed', got 'loop'"):
        planner.plan(goals, end_mode='loop')
    with pytest.raises(InvalidParameterError, match=r"end_mode 'fixed' needs an end point"):
        planner.plan(goals, end_mode='fixed')
    with pytest.raises(InvalidParameterError, match=r"an end point needs end_mode 'fixed'"):
        planner.plan(goals, end_mode='open', end=goals[1])


def test_cut_ring_finds_the_best_cut():
    """The ring cut equals the best of all cuts and directions, for open and fixed ends."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 10, (9, 2))

    def leg(a, b):
        return np.linalg.norm(xy[a] - xy[b], axis=-1)

    def length(path):
        return float(leg(path[:-1], path[1:]).sum())

    ring = rng.permutation(9)
    for first, last in ((3, -1), (3, 7), (0, 8)):
        rest = [c for c in ring if c not in (first, last)]
        tail = [last] if last >= 0 else []
        cuts = [[first, *(rest[i:] + rest[:i])[::step], *tail]
                for i in range(len(rest)) for step in (1, -1)]
        got = cut_ring(ring, first, last, leg)
        assert got[0] == first and sorted(got.tolist()) == list(range(9))
        assert length(got) == pytest.approx(min(length(c) for c in cuts), rel=1e-12)
