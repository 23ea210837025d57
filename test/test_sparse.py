"""
refine=sparse: exact memoized geodesics without a goal matrix.

The same tours at small n, and a valid, exact, collision-free tour at 20,000 goals.
"""

from conftest import ctu_map, random_free_points
import numba as nb
import numpy as np
import pytest
import shapely
from shapely.geometry import LineString
from test_end_modes import _points
from tsp_mds_planner import MapParams, SolverParams, TourPlanner
from tsp_mds_planner.errors import InvalidParameterError
from tsp_mds_planner.io.map_files import load_map
from tsp_mds_planner.ordering.local_search import city_lower_bound, improve_tour
from tsp_mds_planner.ordering.sparse_metric import (_pair_rows, sparse_metric,
                                                    sparse_neighbours)
from tsp_mds_planner.ordering.tour_ends import end_matrix
from tsp_mds_planner.params import MATRIX_MAX_GOALS, refine_method, SPARSE_ABOVE_GOALS
from tsp_mds_planner.tools.synthetic_maps import convex_clutter, sample_goals


def test_memoized_distances_are_the_matrix_entries(planner):
    """Every distance the sparse metric gives (computed, then memoized) is the matrix's entry."""
    goals = random_free_points(planner.map, 80, 3)
    ps = planner.metric.point_set(goals)
    full = planner.metric.distance_matrix(ps)
    sm = sparse_metric(planner.metric, ps, neighbours=10)
    rng = np.random.default_rng(0)
    pairs = rng.integers(0, 80, size=(80, 30))
    got = np.empty(pairs.shape)
    for _ in range(2):  # computed, then read back from the table
        _pair_rows(sm, pairs, 0, 80, got)
        assert np.array_equal(got, full[np.arange(80)[:, None], pairs])
    evaluations, _ = sm.counts
    assert evaluations == len({(min(i, j), max(i, j)) for i, row in enumerate(pairs)
                               for j in row if i != j})  # each pair once


@nb.njit
def _lower_bounds(sm, pairs):
    out = np.empty(pairs.shape)
    for i in range(pairs.shape[0]):
        for k in range(pairs.shape[1]):
            out[i, k] = city_lower_bound(i, pairs[i, k], sm)
    return out


@pytest.mark.parametrize('end_mode', ['closed', 'open', 'fixed'])
def test_lower_bounds_never_exceed_the_distances(planner, end_mode):
    """The bound the moves test first is at most the exact distance, dummy city included."""
    goals = random_free_points(planner.map, 60, 5)
    ps = planner.metric.point_set(goals)
    sm = sparse_metric(planner.metric, ps, first=3, last=7 if end_mode == 'fixed' else -1,
                       end_mode=end_mode)
    cities = 60 + (end_mode != 'closed')
    pairs = np.tile(np.arange(cities), (cities, 1))
    exact = np.empty(pairs.shape)
    _pair_rows(sm, pairs, 0, cities, exact)
    bound = _lower_bounds(sm, pairs)
    assert np.all(bound <= exact)
    # A bound, not a constant: the straight line, within the margin, where that is the path.
    assert np.mean(bound >= exact * (1 - 1e-6)) > 0.3


@pytest.mark.parametrize('end_mode', ['closed', 'open', 'fixed'])
def test_sparse_search_makes_the_moves_of_the_matrix_search(planner, end_mode):
    """
    The search on the sparse metric returns exactly the tour of the search on the full matrix.

    With the same candidates and kicks; the sparse metric skips pairs by their lower bounds.
    """
    n = 120
    goals = random_free_points(planner.map, n, 6)
    ps = planner.metric.point_set(goals)
    last = 9 if end_mode == 'fixed' else -1
    sm = sparse_metric(planner.metric, ps, first=0, last=last, end_mode=end_mode)
    neigh = sparse_neighbours(sm, planner.lift(goals), 8)
    full = planner.metric.distance_matrix(ps)
    dense = full if end_mode == 'closed' else end_matrix(full, 0, last)
    cities = len(dense)
    start = np.random.default_rng(1).permutation(cities)
    a = improve_tour(start, neigh, sm, kicks=3000, seed=2)
    b = improve_tour(start, neigh, dense, kicks=3000, seed=2)
    assert np.array_equal(a, b)


def test_matrix_modes_are_refused_above_their_limit(planner, monkeypatch):
    """
    ``geodesic`` and ``embedding`` refuse more goals than MATRIX_MAX_GOALS; sparse plans them.

    The message names the way out.
    """
    import tsp_mds_planner.planner as planner_module

    planner_module.check_matrix_size('geodesic', MATRIX_MAX_GOALS)  # the limit itself is fine
    with pytest.raises(InvalidParameterError, match=r'50000 x 50000 .* \(20\.0 GB each\)'):
        planner_module.check_matrix_size('embedding', 50000)
    monkeypatch.setattr(planner_module, 'MATRIX_MAX_GOALS', 40)
    goals = random_free_points(planner.map, 41, 7)
    for mode in ('geodesic', 'embedding'):
        with pytest.raises(InvalidParameterError) as err:
            planner.plan(goals, SolverParams(refine=mode))
        assert str(err.value) == (
            f"refine '{mode}' needs 41 x 41 distance matrices (0.0 GB each) and is limited to "
            f"40 goals: use refine 'sparse' or 'auto' (exact geodesics without a matrix)")
    assert planner.plan(goals, SolverParams(refine='sparse')).refine == 'sparse'
    assert planner.plan(goals[:40], SolverParams(refine='geodesic')).refine == 'geodesic'


def test_candidate_neighbours_are_sorted_by_exact_distance(planner):
    """Each row lists other cities by increasing geodesic distance; open ends add the dummy."""
    goals = random_free_points(planner.map, 60, 4)
    ps = planner.metric.point_set(goals)
    full = planner.metric.distance_matrix(ps)
    sm = sparse_metric(planner.metric, ps, neighbours=8)
    neigh = sparse_neighbours(sm, planner.lift(goals), 8)
    assert neigh.shape == (60, 8) and not np.any(neigh == np.arange(60)[:, None])
    d = full[np.arange(60)[:, None], neigh]
    assert np.all(np.diff(d, axis=1) >= 0)
    opened = sparse_neighbours(sparse_metric(planner.metric, ps, first=0, end_mode='open'),
                               planner.lift(goals), 8)
    assert opened.shape == (61, 8)
    assert np.all(opened[1:60, 0] == 60)  # the dummy costs nothing: everyone's nearest
    assert opened[60, 0] == 0 and np.all(opened[60, 1:] == -1)


@pytest.fixture(scope='module')
def h2_planner() -> TourPlanner:
    """Return the precompute of the CTU map h2 (1061 free-space vertices, 597 of them reflex)."""
    mfile = load_map(ctu_map('yaml/h2.yaml'))
    return TourPlanner.from_rings(mfile.boundary, mfile.obstacles, MapParams())


@pytest.mark.parametrize('seed', range(2))
def test_sparse_matches_geodesic_on_a_ctu_map(h2_planner, seed):
    """On h2 with 400 goals the sparse tour is within 2 % of the full-matrix one."""
    goals = sample_goals(h2_planner.map.components[0], 400, seed)
    lengths = {}
    for mode in ('geodesic', 'sparse'):
        tour = h2_planner.plan(goals, SolverParams(refine=mode, seed=seed, refine_kicks=2000))
        assert tour.refine == mode and sorted(tour.order.tolist()) == list(range(400))
        lengths[mode] = tour.length
    assert abs(lengths['sparse'] - lengths['geodesic']) <= 0.02 * lengths['geodesic']


def test_sparse_same_seed_same_tour(planner):
    """A fixed seed reproduces the sparse tour exactly, in every end mode."""
    goals, s, e, _ = _points(planner, 50, 12, True, True)
    for end_mode, end in (('closed', None), ('open', None), ('fixed', e)):
        a, b = (planner.plan(goals, SolverParams(refine='sparse', seed=4), start=s,
                             end_mode=end_mode, end=end) for _ in range(2))
        assert np.array_equal(a.order, b.order) and a.length == b.length
        assert np.array_equal(a.path, b.path)


def test_auto_picks_geodesic_up_to_the_threshold():
    """refine=auto is geodesic up to SPARSE_ABOVE_GOALS goals and sparse above."""
    assert SolverParams().refine == 'auto'
    assert refine_method('auto', SPARSE_ABOVE_GOALS) == 'geodesic'
    assert refine_method('auto', SPARSE_ABOVE_GOALS + 1) == 'sparse'
    assert refine_method('geodesic', 10 * SPARSE_ABOVE_GOALS) == 'geodesic'


def _passes_through_in_order(path: np.ndarray, points: np.ndarray) -> bool:
    """Return True if ``points`` occur among the vertices of ``path`` in this order."""
    k = 0
    for p in path:
        if k < len(points) and p[0] == points[k, 0] and p[1] == points[k, 1]:
            k += 1
    return k == len(points)


def test_sparse_tour_of_20000_goals_is_valid_and_exact():
    """
    20,000 goals on a small map give a valid, exact, collision-free tour.

    A permutation, its length the sum of its exact legs, and a collision-free path through the
    goals in order (no n x n matrix: 3.2 GB at this size).
    """
    smap = convex_clutter(count=6, size=60.0, seed=2)
    # The default pipeline (SOM included) with a small kick budget: this checks the
    # refinement and the evaluation at scale, not the quality.
    planner = TourPlanner.from_rings(smap.boundary, smap.obstacles)
    n = 20000
    goals = sample_goals(planner.map.components[0], n, 5)
    tour = planner.plan(goals, SolverParams(seed=1, refine_kicks=1000))
    assert tour.refine == 'sparse'
    order = tour.order
    assert order[0] == 0 and np.array_equal(np.sort(order), np.arange(n))
    ps = planner.metric.point_set(goals)
    legs = planner.metric.distances(ps, order, np.roll(order, -1))
    assert tour.length == pytest.approx(float(legs.sum()), rel=1e-9)
    assert np.linalg.norm(np.diff(tour.path, axis=0), axis=1).sum() == pytest.approx(
        tour.length, rel=1e-9)
    assert np.array_equal(tour.path[0], goals[0]) and np.array_equal(tour.path[-1], goals[0])
    assert _passes_through_in_order(tour.path, goals[order])
    assert shapely.covers(planner.map.free_space.buffer(1e-6), LineString(tour.path))
