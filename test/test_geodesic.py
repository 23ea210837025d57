"""GeodesicMetric: exact distances against an independent oracle; collision-free paths."""

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from conftest import random_free_points, random_map, SQUARE
from tsp_mds_planner import GeodesicMetric, PolygonMap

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
    from scipy.sparse.csgraph import shortest_path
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
