"""TourPlanner: valid tours, near-optimal on small cases, exact lengths, determinism."""

import itertools

from conftest import random_free_points, SQUARE
import numpy as np
import pytest
import shapely
from shapely.geometry import LineString
from tsp_mds_planner import (InvalidGoalsError, InvalidParameterError, MapParams, PolygonMap,
                             SolverParams, TourPlanner)
from tsp_mds_planner.ordering.tours import tour_length


def _brute_force(dist: np.ndarray) -> float:
    n = len(dist)
    perms = np.array(list(itertools.permutations(range(1, n))))
    tours = np.hstack([np.zeros((len(perms), 1), int), perms])
    return float(dist[tours, np.roll(tours, -1, axis=1)].sum(axis=1).min())


def _true_length(planner, goals, order):
    ps = planner.metric.point_set(goals)
    return tour_length(planner.metric.distance_matrix(ps), order)


@pytest.mark.parametrize('seed', range(8))
def test_default_mode_near_brute_force_optimum(planner, seed):
    """On n <= 9 the default mode is within 2 % of the brute-force optimal tour."""
    n = 6 + seed % 4
    goals = random_free_points(planner.map, n, 100 + seed)
    tour = planner.plan(goals)
    d = planner.metric.distance_matrix(planner.metric.point_set(goals))
    assert tour.length <= 1.02 * _brute_force(d) + 1e-9


@pytest.mark.parametrize('refine', ['none', 'embedding', 'geodesic', 'sparse'])
def test_tours_are_valid_and_lengths_exact(planner, refine):
    """Every mode returns a permutation starting at 0 whose length is its true geodesic."""
    goals = random_free_points(planner.map, 60, 5)
    tour = planner.plan(goals, SolverParams(refine=refine, seed=3))
    assert tour.order[0] == 0
    assert sorted(tour.order.tolist()) == list(range(60))
    assert tour.length == pytest.approx(_true_length(planner, goals, tour.order), rel=1e-9)
    seg = np.linalg.norm(np.diff(tour.path, axis=0), axis=1).sum()
    assert seg == pytest.approx(tour.length, rel=1e-9)
    assert np.allclose(tour.path[0], goals[0]) and np.allclose(tour.path[-1], goals[0])
    free = planner.map.free_space.buffer(1e-6)
    assert shapely.covers(free, LineString(tour.path))


def test_refinement_improves_on_the_papers_method(planner):
    """Over several seeds geodesic <= embedding-refined and <= plain SOM tours on average."""
    goals = random_free_points(planner.map, 80, 6)
    mean = {r: np.mean([planner.plan(goals, SolverParams(refine=r, seed=s)).length
                        for s in range(4)]) for r in ('none', 'embedding', 'geodesic')}
    assert mean['geodesic'] <= mean['embedding'] + 1e-9
    assert mean['geodesic'] < mean['none']


def test_same_seed_same_tour(planner):
    """A fixed seed reproduces the tour exactly; another seed may differ but is valid."""
    goals = random_free_points(planner.map, 40, 7)
    a = planner.plan(goals, SolverParams(seed=5))
    b = planner.plan(goals, SolverParams(seed=5))
    assert np.array_equal(a.order, b.order) and a.length == b.length
    c = planner.plan(goals, SolverParams(seed=6))
    assert sorted(c.order.tolist()) == list(range(40))


def test_refine_time_limit_bounds_the_kicks(planner):
    """
    A limit already used up by the goal matrix leaves the plain local search.

    The result is a valid tour no longer than the embedding-refined start; limit 0 keeps every
    kick, reproducibly.
    """
    goals = random_free_points(planner.map, 50, 8)
    plain = planner.plan(goals, SolverParams(seed=2, refine_kicks=0))
    start = planner.plan(goals, SolverParams(seed=2, refine='embedding'))
    limited = planner.plan(goals, SolverParams(seed=2, refine_kicks=10**6,
                                               refine_time_limit=1e-9))
    assert np.array_equal(limited.order, plain.order)
    assert sorted(limited.order.tolist()) == list(range(50))
    assert limited.length <= start.length + 1e-9
    kicked = [planner.plan(goals, SolverParams(seed=2, refine_kicks=2000, refine_time_limit=t))
              for t in (0.0, 0.0)]
    assert np.array_equal(kicked[0].order, kicked[1].order)
    assert kicked[0].length <= plain.length + 1e-9


@pytest.mark.parametrize('goals, expected', [
    ([[1, 1]], 0.0),
    ([[1, 1], [4, 5]], 10.0),
    ([[1, 1], [1, 1], [4, 5]], 10.0),
])
def test_tiny_and_duplicate_requests(goals, expected):
    """One goal, two goals and duplicate goals are valid requests."""
    planner = TourPlanner.precompute(PolygonMap.from_rings(SQUARE))
    tour = planner.plan(goals)
    assert tour.length == pytest.approx(expected)
    assert sorted(tour.order.tolist()) == list(range(len(goals)))


def test_precompute_reports_stages_and_can_be_cancelled(l_corridor):
    """Progress is reported per stage; a cancelled precompute raises PrecomputeCancelled."""
    from tsp_mds_planner import PrecomputeCancelled
    from tsp_mds_planner.planner import STAGES
    seen = []
    TourPlanner.precompute(l_corridor, progress=lambda stage, s, info: seen.append(stage))
    assert seen == list(STAGES)
    with pytest.raises(PrecomputeCancelled):
        TourPlanner.precompute(l_corridor, cancelled=lambda: True)


def test_every_stage_but_the_cdt_polls_for_cancellation():
    """
    A cancel takes effect inside each precompute stage but the CDT (one call of triangle).

    Within those stages the cancel flag is polled again and again, and a cancel raised in the
    middle of the embedding stops it there.
    """
    from tsp_mds_planner import PrecomputeCancelled
    from tsp_mds_planner.planner import STAGES
    from tsp_mds_planner.tools.synthetic_maps import dense_grid

    smap = dense_grid(k=10, seed=3)
    pmap = PolygonMap.from_rings(smap.boundary, smap.obstacles)
    polls = dict.fromkeys(STAGES, 0)
    done = []

    def progress(stage, seconds, info):
        done.append(stage)

    def cancelled():
        running = STAGES[len(done)] if len(done) < len(STAGES) else None
        if running is not None:
            polls[running] += 1
        return False

    TourPlanner.precompute(pmap, progress=progress, cancelled=cancelled)
    assert all(polls[stage] >= 2 for stage in STAGES if stage != 'CDT'), polls
    done.clear()
    with pytest.raises(PrecomputeCancelled):
        TourPlanner.precompute(pmap, progress=progress,
                               cancelled=lambda: len(done) == STAGES.index('MDS'))
    assert done == list(STAGES[:-1])


def test_outside_goal_rejected(planner):
    """A goal outside the free space is rejected naming its index."""
    goals = random_free_points(planner.map, 5, 8)
    goals[3] = [-50, -50]
    with pytest.raises(InvalidGoalsError, match=r'goals \[3\] are outside the free space'):
        planner.plan(goals)


TWO_ROOMS = ([[0, 0], [20, 0], [20, 10], [0, 10]], [[[9, -1], [11, -1], [11, 11], [9, 11]]])


@pytest.mark.parametrize('refine', ['none', 'embedding', 'geodesic'])
def test_skip_unreachable_plans_what_can_be_reached(refine):
    """With unreachable_goals=skip, goals of the other room and in the wall are skipped."""
    planner = TourPlanner.from_rings(*TWO_ROOMS)
    goals = [[1, 1], [15, 5], [8, 8], [5, 5], [12, 2], [10, 5], [2, 9]]
    tour = planner.plan(goals, SolverParams(refine=refine, unreachable_goals='skip'))
    assert tour.skipped == (1, 4, 5)
    assert tour.order[0] == 0 and sorted(tour.order) == [0, 2, 3, 6]
    legs = planner.metric.distance_matrix(planner.metric.point_set(tour.goals[tour.order]))
    assert tour.length == pytest.approx(sum(legs[i, (i + 1) % 4] for i in range(4)))
    with pytest.raises(InvalidGoalsError, match=r'goals \[0\] are outside the free space'):
        planner.plan([[10, 5], [1, 1]], SolverParams(unreachable_goals='skip'))


def test_min_component_area_drops_small_free_components():
    """Components below min_component_area are dropped; the largest one always stays."""
    boundary = [[0, 0], [20, 0], [20, 10], [0, 10]]
    wall = [[[15, -1], [16, -1], [16, 11], [15, 11]]]  # rooms of 150 and 40 m^2
    both = TourPlanner.from_rings(boundary, wall, MapParams(min_component_area=40.0))
    assert [round(c.area) for c in both.map.components] == [150, 40]
    large = TourPlanner.from_rings(boundary, wall, MapParams(min_component_area=41.0))
    assert [round(c.area) for c in large.map.components] == [150]
    with pytest.raises(InvalidGoalsError, match=r'goals \[1\] are outside the free space'):
        large.plan([[1, 1], [18, 5]])
    only = TourPlanner.from_rings(boundary, wall, MapParams(min_component_area=1e6))
    assert len(only.map.components) == 1
    with pytest.raises(InvalidParameterError, match='min_component_area'):
        TourPlanner.precompute(both.map, MapParams(min_component_area=41.0))


@pytest.mark.parametrize('refine', ['geodesic', 'sparse'])
def test_goal_distances_report_progress_and_can_be_cancelled(planner, refine):
    """
    A cancellation while the goal distances are computed ends the plan before any kick.

    The goal distances report 'refining' progress below the kicks' share, and a cancellation there
    ends the plan with PlanCancelled.
    """
    from tsp_mds_planner.errors import PlanCancelled
    from tsp_mds_planner.ordering.refinement import DISTANCES_PROGRESS_SHARE
    seen = []

    def progress(step, fraction, best):
        seen.append((step, fraction))

    def cancelled():
        return any(s == 'refining' and 0 < f <= DISTANCES_PROGRESS_SHARE for s, f in seen)
    goals = random_free_points(planner.map, 300, 4)
    with pytest.raises(PlanCancelled):
        planner.plan(goals, SolverParams(refine=refine, refine_kicks=10**6),
                     progress=progress, cancelled=cancelled)
    refining = [f for s, f in seen if s == 'refining']
    assert max(refining) <= DISTANCES_PROGRESS_SHARE, refining
