"""GeodesicMetric: exact distances against an independent oracle; collision-free paths."""

import dataclasses
import math

from conftest import random_free_points, random_map, SQUARE
import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path
import shapely
from shapely.geometry import LineString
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
    """
    Distances between map vertices (the MDS input) equal a brute-force shapely oracle.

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
    """Return the metric of a random map with holes."""
    boundary, obstacles = random_map(41, holes=6)
    return GeodesicMetric.build(PolygonMap.from_rings(boundary, obstacles))


def test_shortest_paths_equal_scipy_dijkstra(holes_metric):
    """The all-pairs table equals scipy's Dijkstra to its precision (2^-39), in 6 bytes a pair."""
    g = holes_metric.graph
    r = len(holes_metric.reflex)
    rows = np.repeat(np.arange(r), np.diff(g.start))
    expected = shortest_path(csr_matrix((g.length, (rows, g.index)), shape=(r, r)),
                             method='D', directed=True)
    np.testing.assert_allclose(holes_metric.reflex_distances(), expected, rtol=2.0**-38)
    approx, correction = holes_metric.table
    assert (approx.dtype, correction.dtype) == (np.float32, np.int16)
    # float32 alone would be off by up to 6e-8: the correction is what makes it exact.
    finite = np.isfinite(expected) & (expected > 0)
    assert np.max(np.abs(approx[finite] - expected[finite]) / expected[finite]) > 1e-9


def test_matrix_equals_pairwise_distances_lean_and_restored(holes_metric):
    """
    Vertex matrices agree bit for bit with every other way of computing them.

    Per-pair queries, lean point sets, rows from sources and a restored metric.
    """
    pmap = holes_metric.map
    pts = np.vstack([pmap.vertices, random_free_points(pmap, 20, 3)])
    ps = holes_metric.point_set(pts)
    dist = holes_metric.distance_matrix(ps)
    i, j = np.triu_indices(len(pts), 1)
    np.testing.assert_array_equal(dist[i, j], holes_metric.distances(ps, i, j))
    np.testing.assert_array_equal(dist, dist.T)
    np.testing.assert_array_equal(holes_metric.point_distance_matrix(pts), dist)
    lean = holes_metric.point_set(pts, table=False)
    assert lean.lean and not ps.lean
    # Lean pairs take a free segment as such, where the table picks a bent tie as long as the
    # segment (DIRECT_TIE) to the precision of the table: they agree to 2^-37.
    np.testing.assert_allclose(holes_metric.distances(lean, i, j), dist[i, j], rtol=2.0**-37)
    sources = np.array([0, 5, len(pts) - 1])
    np.testing.assert_array_equal(holes_metric.distances_from(lean, sources), dist[sources])
    np.testing.assert_array_equal(holes_metric.distances_from(ps, sources, threads=2),
                                  dist[sources])
    restored = GeodesicMetric.from_arrays(holes_metric.to_arrays(), pmap)
    np.testing.assert_array_equal(restored.distance_matrix(restored.point_set(pts)), dist)


def test_rows_of_cdt_vertices_equal_the_matrix():
    """
    Rows from sources over a set of CDT vertices equal the distance matrix's.

    The segments they see are found by the triangular expansion; refined CDT included.
    """
    from tsp_mds_planner.triangulation import Triangulation

    boundary, obstacles = random_map(43, holes=5)
    pmap = PolygonMap.from_rings(boundary, obstacles)
    for tri in (Triangulation.build(pmap), Triangulation.build(pmap, min_angle=25)):
        metric = GeodesicMetric.build(pmap, triangulation=tri)
        ps = metric.point_set(tri.vertices, table=False)
        dist = metric.distance_matrix(metric.point_set(tri.vertices))
        sources = np.arange(0, len(tri.vertices), 3)
        targets = np.arange(1, len(tri.vertices), 2)
        rows = metric.distances_from(ps, sources, targets)
        np.testing.assert_allclose(rows, dist[np.ix_(sources, targets)], rtol=2.0**-37)


def test_arrays_round_trip_through_npz(holes_metric, tmp_path):
    """to_arrays is savez-able without pickle and from_arrays restores equal arrays."""
    arrays = holes_metric.to_arrays()
    np.savez(tmp_path / 'm.npz', **arrays)
    with np.load(tmp_path / 'm.npz', allow_pickle=False) as data:
        loaded = GeodesicMetric.from_arrays({k: data[k] for k in data.files}, holes_metric.map)
    for a, b in zip((*loaded.table, *loaded.graph), (*holes_metric.table, *holes_metric.graph)):
        np.testing.assert_array_equal(a, b)
    assert loaded.num_graph_edges == holes_metric.num_graph_edges


def _two_hop_pair(metric):
    """Return a source and a target that are not graph neighbours but joined by a finite path."""
    g = metric.graph
    d = metric.reflex_distances()
    for s in range(len(d)):
        near = set(g.index[g.start[s]:g.start[s + 1]].tolist())
        for t in np.flatnonzero(np.isfinite(d[s])):
            if t != s and t not in near:
                return s, int(t)
    raise AssertionError('no path with two hops')


def _corrupt(metric, how):
    arrays = {k: v.copy() for k, v in metric.to_arrays().items()}
    a, c = arrays['table_approx'], arrays['table_correction']
    s, t = _two_hop_pair(metric)
    start, index, length = arrays['graph_start'], arrays['graph_index'], arrays['graph_length']
    if how == 'reflex':
        arrays['reflex'] = arrays['reflex'][:-1]
    elif how == 'shape':
        arrays['table_approx'] = a[:-1]
    elif how == 'dtype':
        arrays['table_approx'] = a.astype(np.float64)
    elif how == 'missing':
        del arrays['graph_index']
    elif how == 'nan':
        a[s, t] = a[t, s] = np.nan
    elif how == 'negative':
        a[s, t] = a[t, s] = -1.0
    elif how == 'asymmetric':
        a[s, t] *= np.float32(1.5)
    elif how == 'inf_within':
        a[s, t] = a[t, s] = np.inf
    elif how == 'diagonal':
        a[s, s] = 1.0
    elif how == 'longer':
        # One part in a million longer both ways: no longer the shortest over the graph.
        a[s, t] = a[t, s] = a[s, t] * np.float32(1 + 1e-6)
    elif how == 'correction':
        c[s, t] = c[t, s] = c[s, t] + 5000
    elif how == 'edge_length':
        length[:] = length * 1.01
    elif how == 'graph_range':
        index[0] = len(start)
    elif how == 'graph_start':
        start[1:] = start[1:][::-1]
    elif how == 'graph_asymmetric':
        index[0] = (index[0] + 1) % (len(start) - 1)
    elif how == 'edge_blocked':
        # The edge s - u and its reverse become s - t: symmetric, with the right length, but
        # t is not a graph neighbour of s, so the segment is blocked or not tangent.
        u = int(index[start[s]])
        src = np.repeat(np.arange(len(start) - 1), np.diff(start))
        back = np.flatnonzero((src == u) & (index == s))[0]
        index[start[s]], src[back] = t, t
        xy = metric.map.vertices[metric.reflex]
        length[start[s]] = length[back] = np.linalg.norm(xy[s] - xy[t])
        order = np.lexsort((index, src))
        arrays['graph_index'], arrays['graph_length'] = index[order], length[order]
        np.cumsum(np.bincount(src, minlength=len(start) - 1), out=start[1:])
    return arrays


@pytest.mark.parametrize('how', ['reflex', 'shape', 'dtype', 'missing', 'nan', 'negative',
                                 'asymmetric', 'inf_within', 'diagonal', 'longer', 'correction',
                                 'edge_length', 'graph_range', 'graph_start',
                                 'graph_asymmetric', 'edge_blocked'])
def test_corrupt_arrays_are_refused(holes_metric, how):
    """Each violated invariant raises InvalidArraysError instead of loading."""
    match = 'not a free segment' if how == 'edge_blocked' else None
    with pytest.raises(InvalidArraysError, match=match):
        GeodesicMetric.from_arrays(_corrupt(holes_metric, how), holes_metric.map)


def test_finite_distance_between_components_is_refused():
    """Between free-space components the distance must be infinite."""
    wall = [[-1, 4], [11, 4], [11, 6], [-1, 6]]
    pmap = PolygonMap.from_rings(SQUARE, [wall, [[2, 1], [3, 1], [3, 2], [2, 2]],
                                          [[7, 8], [8, 8], [8, 9], [7, 9]]])
    metric = GeodesicMetric.build(pmap)
    comp = pmap.component_of_vertex[metric.reflex]
    assert np.array_equal(np.isinf(metric.reflex_distances()), comp[:, None] != comp[None, :])
    GeodesicMetric.from_arrays(metric.to_arrays(), pmap)
    arrays = metric.to_arrays()
    a, b = np.flatnonzero(comp == comp[0])[0], np.flatnonzero(comp != comp[0])[0]
    arrays['table_approx'][a, b] = arrays['table_approx'][b, a] = 3.0
    with pytest.raises(InvalidArraysError):
        GeodesicMetric.from_arrays(arrays, pmap)


def test_path_drawing_stops_on_an_inconsistent_table(holes_metric):
    """
    A table that contradicts the graph raises InvalidArraysError when a path is drawn.

    It bypasses from_arrays; the path drawing neither loops nor leaves the free space.
    """
    pmap = holes_metric.map
    pts = random_free_points(pmap, 30, 8)
    ps = holes_metric.point_set(pts)
    bent = [(i, j) for i in range(len(pts)) for j in range(len(pts))
            if i != j and len(holes_metric.path(ps, i, j)) > 3]
    assert bent, 'no path with two bends'
    i, j = bent[0]
    chain = holes_metric.path(ps, i, j)[1:-1]
    slot = {tuple(pmap.vertices[v]): k for k, v in enumerate(holes_metric.reflex)}
    first = slot[tuple(chain[0])]
    approx = holes_metric.table.approx.copy()
    approx[first] = 0.0  # every vertex as near as the source: no way back to it
    broken = dataclasses.replace(holes_metric, table=holes_metric.table._replace(approx=approx))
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


def test_threads_give_the_same_metric(holes_metric, monkeypatch):
    """Building with one or two threads gives bit-identical graphs and tables."""
    from tsp_mds_planner import chunked

    monkeypatch.setattr(chunked, 'PARALLEL_AFTER_SECONDS', 0.0)  # threads from the start
    one = GeodesicMetric.build(holes_metric.map, threads=1)
    two = GeodesicMetric.build(holes_metric.map, threads=2)
    for a, b in zip((*one.table, *one.graph), (*two.table, *two.graph)):
        np.testing.assert_array_equal(a, b)
