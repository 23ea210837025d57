"""GeodesicMetric: exact distances against an independent oracle; collision-free paths."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path
import shapely
from shapely.geometry import LineString

from conftest import random_free_points, random_map, SQUARE
from tsp_mds_planner import GeodesicMetric, PolygonMap, PrecomputeCancelled
from tsp_mds_planner.errors import InvalidArraysError

extremitypathfinder = pytest.importorskip('extremitypathfinder')


def _oracle(pmap: PolygonMap):
    env = extremitypathfinder.PolygonEnvironment()
    boundary = [tuple(p) for p in pmap.rings[0]]
    holes = [[tuple(p) for p in r] for r in pmap.rings[1:]]
    try:
        env.store(boundary, holes, validate=True)
    except ValueError as err:
        # Its own polygon check has false positives on some valid rings.
        pytest.skip(f'oracle refuses this map: {err}')
    return env


def _shapely_oracle(pmap: PolygonMap, points: np.ndarray) -> np.ndarray:
    """All-pairs geodesics by brute force: every vertex pair tested with shapely, Dijkstra."""
    nodes = np.vstack([points, pmap.vertices])
    free = pmap.free_space.buffer(1e-9)
    shapely.prepare(free)
    n = len(nodes)
    ii, jj = np.triu_indices(n, 1)
    lines = shapely.linestrings(np.stack([nodes[ii], nodes[jj]], axis=1))
    ok = shapely.covers(free, lines)
    w = np.full((n, n), np.inf)
    w[ii[ok], jj[ok]] = np.linalg.norm(nodes[ii[ok]] - nodes[jj[ok]], axis=1)
    w = np.minimum(w, w.T)
    w[np.isinf(w)] = 0
    return shortest_path(w, directed=False)[:len(points), :len(points)]


def _covered(pmap: PolygonMap, path: np.ndarray) -> bool:
    # Tolerance for floating point on the boundary: a micrometre.
    return bool(shapely.covers(pmap.free_space.buffer(1e-6), LineString(path)))


@pytest.mark.parametrize('seed', range(16))
def test_distances_match_oracle_on_random_maps(seed):
    """Goal-to-goal geodesics equal extremitypathfinder's on random maps with holes."""
    boundary, obstacles = random_map(seed, holes=4 + seed % 5, concave=seed % 3 != 0)
    pmap = PolygonMap.from_rings(boundary, obstacles)
    if len(pmap.components) != 1:
        pytest.skip('random map fell apart')
    env = _oracle(pmap)
    metric = GeodesicMetric.build(pmap)
    pts = random_free_points(pmap, 14, seed)
    ps = metric.point_set(pts)
    dist = metric.distance_matrix(ps)
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            _, expected = env.find_shortest_path(tuple(pts[i]), tuple(pts[j]))
            assert dist[i, j] == pytest.approx(expected, rel=1e-9, abs=1e-9), (i, j)
    np.testing.assert_allclose(dist, _shapely_oracle(pmap, pts), rtol=1e-9)


@pytest.mark.parametrize('seed', range(6))
def test_vertex_distances_match_brute_force(seed):
    """Distances between map vertices (the MDS input) equal a brute-force shapely oracle.

    extremitypathfinder is not used here: from start points on vertices it returns detours.
    """
    boundary, obstacles = random_map(100 + seed, holes=5)
    pmap = PolygonMap.from_rings(boundary, obstacles)
    metric = GeodesicMetric.build(pmap)
    rng = np.random.default_rng(seed)
    idx = rng.choice(pmap.num_vertices, size=min(12, pmap.num_vertices), replace=False)
    ps = metric.point_set(pmap.vertices[idx])
    dist = metric.distance_matrix(ps)
    np.testing.assert_allclose(dist, _shapely_oracle(pmap, pmap.vertices[idx]), rtol=1e-9)


@pytest.mark.parametrize('seed', range(6))
def test_paths_are_collision_free_and_have_the_distance_as_length(seed):
    """Every returned path lies in the free space and its length is the reported distance."""
    boundary, obstacles = random_map(200 + seed, holes=7)
    pmap = PolygonMap.from_rings(boundary, obstacles)
    metric = GeodesicMetric.build(pmap)
    pts = random_free_points(pmap, 10, seed)
    ps = metric.point_set(pts)
    dist = metric.distance_matrix(ps)
    for i in range(len(pts)):
        for j in range(len(pts)):
            if i == j or not np.isfinite(dist[i, j]):
                continue
            path = metric.path(ps, i, j)
            assert _covered(pmap, path)
            length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
            assert length == pytest.approx(dist[i, j], rel=1e-9)


def test_l_corridor_bends_at_inner_corner(l_corridor):
    """Across the L the geodesic goes around the reflex corner (4, 4)."""
    metric = GeodesicMetric.build(l_corridor)
    ps = metric.point_set([[8, 2], [2, 8]])
    assert metric.distances(ps, [0], [1])[0] == pytest.approx(2 * math.hypot(4, 2))
    assert metric.path(ps, 0, 1).tolist() == [[8, 2], [4, 4], [2, 8]]


def test_grazing_and_running_along_edges_is_free():
    """Segments touching a vertex or running along an obstacle edge are straight."""
    pmap = PolygonMap.from_rings(SQUARE, [[[4, 4], [6, 4], [6, 6], [4, 6]],
                                          [[7, 2], [8, 2], [8, 3], [7, 3]]])
    metric = GeodesicMetric.build(pmap)
    # (2, 2) -> (8, 8) passes exactly through the corners (4, 4)? No: through the hole.
    # Diagonal through the corner (6, 4): from (5, 3) to (7, 5) just touches it.
    ps = metric.point_set([[5, 3], [7, 5], [3, 4], [9, 4], [2, 2], [8, 8], [6, 2], [9, 2]])
    d = metric.distances(ps, [0, 2, 4, 6], [1, 3, 5, 7])
    assert d[0] == pytest.approx(math.hypot(2, 2))       # grazes vertex (6, 4)
    assert d[1] == pytest.approx(6.0)                   # runs along edge y = 4
    assert d[2] > math.hypot(6, 6) + 0.1                # would cross the hole: detour
    assert d[3] == pytest.approx(3.0)                   # runs along edge y = 2 of hole 2


def test_segment_through_obstacle_vertices_is_blocked():
    """A segment entering an obstacle at one vertex and leaving at another is not free."""
    diamond = [[5, 3], [7, 5], [5, 7], [3, 5]]
    pmap = PolygonMap.from_rings(SQUARE, [diamond])
    metric = GeodesicMetric.build(pmap)
    ps = metric.point_set([[1, 5], [9, 5]])
    # Straight line y = 5 goes through vertices (3, 5) and (7, 5) across the diamond; the
    # geodesic instead touches the top (or bottom) corner.
    expected = 2 * math.hypot(4, 2)
    assert metric.distances(ps, [0], [1])[0] == pytest.approx(expected)


def test_points_on_vertices_and_edges(two_rooms):
    """Goals on a reflex vertex or on an edge get exact distances too."""
    metric = GeodesicMetric.build(two_rooms)
    ps = metric.point_set([[4.9, 4], [5.0, 4], [1, 1], [9, 1], [4.9, 2]])
    d = metric.distance_matrix(ps)
    assert d[0, 1] == pytest.approx(0.1)
    assert d[2, 0] == pytest.approx(math.hypot(3.9, 3))
    assert d[2, 3] == pytest.approx(math.hypot(3.9, 3) + 0.2 + math.hypot(3.9, 3))
    assert d[4, 3] == pytest.approx(2 + 0.2 + math.hypot(3.9, 3))  # from the wall's face


def test_disconnected_components_are_infinitely_far():
    """Points in different components have infinite geodesic distance."""
    pmap = PolygonMap.from_rings(SQUARE, [[[-1, 4], [11, 4], [11, 6], [-1, 6]]])
    metric = GeodesicMetric.build(pmap)
    ps = metric.point_set([[1, 1], [1, 9]])
    assert np.isinf(metric.distances(ps, [0], [1])[0])


# ------------------------------------------------------------------ shortest paths, save/load
@pytest.fixture(scope='module')
def holes_metric():
    """The metric of a random map with holes."""
    boundary, obstacles = random_map(41, holes=6)
    return GeodesicMetric.build(PolygonMap.from_rings(boundary, obstacles))


def test_shortest_paths_equal_scipy_dijkstra(holes_metric):
    """The all-pairs distances over the bitangent graph equal scipy's Dijkstra."""
    g = holes_metric.graph
    r = len(holes_metric.reflex)
    rows = np.repeat(np.arange(r), np.diff(g.start))
    expected = shortest_path(csr_matrix((g.length, (rows, g.index)), shape=(r, r)),
                             method='D', directed=True)
    np.testing.assert_allclose(holes_metric.reflex_dist, expected, rtol=1e-12)
    assert holes_metric.reflex_pred.dtype == np.int32


def test_matrix_equals_pairwise_distances_with_and_without_the_graph(holes_metric):
    """Vertex matrices agree with per-pair queries, and a restored metric (no graph) agrees."""
    pmap = holes_metric.map
    pts = np.vstack([pmap.vertices, random_free_points(pmap, 20, 3)])
    ps = holes_metric.point_set(pts)
    dist = holes_metric.distance_matrix(ps)
    i, j = np.triu_indices(len(pts), 1)
    np.testing.assert_array_equal(dist[i, j], holes_metric.distances(ps, i, j))
    np.testing.assert_array_equal(dist, dist.T)
    np.testing.assert_array_equal(holes_metric.point_distance_matrix(pts), dist)
    restored = GeodesicMetric.from_arrays(holes_metric.to_arrays(), pmap)
    assert restored.graph is None
    ps2 = restored.point_set(pts)
    np.testing.assert_allclose(restored.distance_matrix(ps2), dist, rtol=1e-12)


def test_arrays_round_trip_through_npz(holes_metric, tmp_path):
    """to_arrays is savez-able without pickle and from_arrays restores equal arrays."""
    arrays = holes_metric.to_arrays()
    np.savez(tmp_path / 'm.npz', **arrays)
    with np.load(tmp_path / 'm.npz', allow_pickle=False) as data:
        loaded = GeodesicMetric.from_arrays({k: data[k] for k in data.files}, holes_metric.map)
    np.testing.assert_array_equal(loaded.reflex_dist, holes_metric.reflex_dist)
    np.testing.assert_array_equal(loaded.reflex_pred, holes_metric.reflex_pred)
    assert loaded.num_graph_edges == holes_metric.num_graph_edges


def _reachable_pair(metric):
    """A source and a target two or more hops apart."""
    pred = metric.reflex_pred
    s, t = np.nonzero((pred >= 0) & (pred != np.arange(len(pred))[:, None]))
    for a, b in zip(s, t):
        if pred[a, pred[a, b]] >= 0:
            return int(a), int(b)
    raise AssertionError('no path with two hops')


def _corrupt(metric, how):
    arrays = {k: v.copy() for k, v in metric.to_arrays().items()}
    d, p = arrays['reflex_dist'], arrays['reflex_pred']
    s, t = _reachable_pair(metric)
    if how == 'reflex':
        arrays['reflex'] = arrays['reflex'][:-1]
    elif how == 'shape':
        arrays['reflex_dist'] = d[:-1]
    elif how == 'dtype':
        arrays['reflex_pred'] = p.astype(np.float64)
    elif how == 'missing':
        del arrays['reflex_pred']
    elif how == 'nan':
        d[s, t] = d[t, s] = np.nan
    elif how == 'negative':
        d[s, t] = d[t, s] = -1.0
    elif how == 'asymmetric':
        d[s, t] *= 1.5
    elif how == 'inf_within':
        d[s, t] = d[t, s] = np.inf
    elif how == 'diagonal':
        d[s, s] = 1.0
    elif how == 'pred_range':
        p[s, t] = len(p)
    elif how == 'pred_negative':
        p[s, t] = -3
    elif how == 'pred_source':
        p[s, s] = t
    elif how == 'pred_missing':
        p[s, t] = -9999
    elif how == 'cycle':
        u = p[s, t]
        p[s, u] = t  # t -> u -> t
    elif how == 'length':
        p[s, t] = next(u for u in range(len(p)) if u not in (s, t, p[s, t]))
    return arrays


@pytest.mark.parametrize('how', ['reflex', 'shape', 'dtype', 'missing', 'nan', 'negative',
                                 'asymmetric', 'inf_within', 'diagonal', 'pred_range',
                                 'pred_negative', 'pred_source', 'pred_missing', 'cycle',
                                 'length'])
def test_corrupt_arrays_are_refused(holes_metric, how):
    """Each violated invariant raises InvalidArraysError instead of loading."""
    with pytest.raises(InvalidArraysError):
        GeodesicMetric.from_arrays(_corrupt(holes_metric, how), holes_metric.map)


def test_finite_distance_between_components_is_refused():
    """Between free-space components the distance must be infinite."""
    wall = [[-1, 4], [11, 4], [11, 6], [-1, 6]]
    pmap = PolygonMap.from_rings(SQUARE, [wall, [[2, 1], [3, 1], [3, 2], [2, 2]],
                                          [[7, 8], [8, 8], [8, 9], [7, 9]]])
    metric = GeodesicMetric.build(pmap)
    comp = pmap.component_of_vertex[metric.reflex]
    assert np.array_equal(np.isinf(metric.reflex_dist), comp[:, None] != comp[None, :])
    GeodesicMetric.from_arrays(metric.to_arrays(), pmap)
    arrays = metric.to_arrays()
    a, b = np.flatnonzero(comp == comp[0])[0], np.flatnonzero(comp != comp[0])[0]
    arrays['reflex_dist'][a, b] = arrays['reflex_dist'][b, a] = 3.0
    with pytest.raises(InvalidArraysError):
        GeodesicMetric.from_arrays(arrays, pmap)


def test_path_reconstruction_stops_on_a_cycle(holes_metric):
    """Predecessors with a cycle (bypassing from_arrays) raise instead of looping forever."""
    pmap = holes_metric.map
    pts = random_free_points(pmap, 30, 8)
    ps = holes_metric.point_set(pts)
    dist = holes_metric.distance_matrix(ps)
    pred = holes_metric.reflex_pred.copy()
    bent = [(i, j) for i in range(len(pts)) for j in range(len(pts))
            if i != j and len(holes_metric.path(ps, i, j)) > 3]
    assert bent, 'no path with two bends'
    i, j = bent[0]
    chain = holes_metric.path(ps, i, j)[1:-1]
    slot = {tuple(pmap.vertices[v]): k for k, v in enumerate(holes_metric.reflex)}
    first, last = slot[tuple(chain[0])], slot[tuple(chain[-1])]
    other = next(u for u in range(len(pred)) if u not in (first, last))
    pred[first, last] = other  # last -> other -> last -> ..., never back to first
    pred[first, other] = last
    broken = dataclasses.replace(holes_metric, reflex_pred=pred)
    assert np.isfinite(dist[i, j])
    with pytest.raises(InvalidArraysError):
        broken.path(ps, i, j)


def test_stages_can_be_cancelled_and_report_progress(holes_metric):
    """build, point_set and distance_matrix raise PrecomputeCancelled; progress reaches 1."""
    pmap = holes_metric.map
    with pytest.raises(PrecomputeCancelled):
        GeodesicMetric.build(pmap, cancelled=lambda: True)
    pts = pmap.vertices
    with pytest.raises(PrecomputeCancelled):
        holes_metric.point_set(pts, cancelled=lambda: True)
    ps = holes_metric.point_set(pts)
    polls = []

    def cancel_later():
        polls.append(1)
        return len(polls) > 2

    with pytest.raises(PrecomputeCancelled):
        holes_metric.distance_matrix(ps, cancelled=cancel_later)
    polls.clear()
    with pytest.raises(PrecomputeCancelled):
        holes_metric.point_distance_matrix(pts, cancelled=cancel_later)
    seen = []
    GeodesicMetric.build(pmap, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0)
    for run in (lambda: holes_metric.distance_matrix(ps, progress=seen.append),
                lambda: holes_metric.point_set(pts, progress=seen.append),
                lambda: holes_metric.point_distance_matrix(pts, progress=seen.append)):
        seen.clear()
        run()
        assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0)


def test_a_foreign_point_set_never_reaches_the_kernels(holes_metric, l_corridor):
    """A point set of another metric is refused with ValueError."""
    other = GeodesicMetric.build(l_corridor)
    ps = other.point_set([[1, 1], [2, 2]])
    with pytest.raises(ValueError):
        holes_metric.distance_matrix(ps)
    with pytest.raises(ValueError):
        holes_metric.distances(ps, [0], [1])
