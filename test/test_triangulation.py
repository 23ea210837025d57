"""CDT, point location and barycentric lifting."""

import io

from conftest import random_free_points, random_map
import numpy as np
import pytest
import shapely
from tsp_mds_planner import MapParams, PolygonMap, TourPlanner, Triangulation
from tsp_mds_planner.errors import InvalidArraysError, InvalidParameterError


@pytest.fixture(scope='module')
def tri_map():
    boundary, obstacles = random_map(7, holes=6)
    pmap = PolygonMap.from_rings(boundary, obstacles)
    return pmap, Triangulation.build(pmap)


def test_cdt_covers_free_space_exactly(tri_map):
    """Triangles tile the free space: same area, every edge constrained, no Steiner points."""
    pmap, tri = tri_map
    area = sum(shapely.Polygon(t).area for t in tri.vertices[tri.triangles])
    assert area == pytest.approx(pmap.free_space.area, rel=1e-9)
    assert len(tri.steiner_points) == 0
    edges = {tuple(sorted(e)) for t in tri.triangles for e in ((t[0], t[1]), (t[1], t[2]),
                                                               (t[2], t[0]))}
    for i in range(pmap.num_vertices):
        assert tuple(sorted((i, int(pmap.next[i])))) in edges


def test_locate_agrees_with_brute_force(tri_map):
    """Grid point location finds a triangle containing the point, as brute force does."""
    pmap, tri = tri_map
    pts = np.random.default_rng(0).uniform(pmap.vertices.min(0), pmap.vertices.max(0),
                                           (3000, 2))
    found, bary = tri.locate(pts)
    polys = shapely.polygons(tri.vertices[tri.triangles])
    inside = pmap.component_of(pts) >= 0
    assert np.array_equal(found >= 0, inside)
    hit = found >= 0
    assert np.all(shapely.covers(polys[found[hit]], shapely.points(pts[hit])) |
                  (shapely.distance(polys[found[hit]], shapely.points(pts[hit])) < 1e-9))
    np.testing.assert_allclose(bary[hit].sum(axis=1), 1.0)
    assert np.all(bary[hit] >= -1e-9)


def test_lifting_exact_at_vertices_and_linear_inside(tri_map):
    """Lifted CDT vertices are their embedded positions; inside a triangle lifting is linear."""
    pmap, tri = tri_map
    coords = np.random.default_rng(1).normal(size=(len(tri.vertices), 6))
    np.testing.assert_allclose(tri.lift(tri.vertices, coords), coords, atol=1e-9)
    t = tri.triangles[5]
    a, b, c = tri.vertices[t]
    p = 0.2 * a + 0.3 * b + 0.5 * c
    q = 0.6 * a + 0.1 * b + 0.3 * c
    lp, lq, lm = tri.lift(np.array([p, q, (p + q) / 2]), coords)
    np.testing.assert_allclose(lm, (lp + lq) / 2, atol=1e-9)
    np.testing.assert_allclose(lp, coords[t].T @ [0.2, 0.3, 0.5], atol=1e-9)


def test_goals_on_edges_and_vertices_are_located(tri_map):
    """Points on CDT edges and vertices are located (with weights summing to one)."""
    pmap, tri = tri_map
    a, b = tri.vertices[tri.triangles[3][:2]]
    found, bary = tri.locate(np.array([a, (a + b) / 2]))
    assert np.all(found >= 0)
    np.testing.assert_allclose(bary.sum(axis=1), 1.0)


def test_steiner_refinement_gets_embedded():
    """With cdt_min_angle the Steiner points are embedded and lifting stays exact there."""
    boundary, obstacles = random_map(8, holes=4)
    pmap = PolygonMap.from_rings(boundary, obstacles)
    planner = TourPlanner.precompute(pmap, MapParams(cdt_min_angle=30, embedding_dim=5))
    tri = planner.triangulation
    assert len(tri.steiner_points) > 0
    assert planner.vertex_coords.shape == (len(tri.vertices), 5)
    np.testing.assert_allclose(planner.lift(tri.steiner_points),
                               planner.vertex_coords[pmap.num_vertices:], atol=1e-9)
    # Steiner points (also those splitting boundary edges) are embedded like map vertices.
    assert np.all(tri.vertex_component == 0)
    dist = planner.metric.distance_matrix(planner.metric.point_set(tri.vertices))
    emb = np.linalg.norm(planner.vertex_coords[:, None] - planner.vertex_coords[None], axis=2)
    iu = np.triu_indices(len(dist), 1)
    assert np.mean(np.abs(emb[iu] - dist[iu]) / dist[iu]) < 0.1
    goals = random_free_points(pmap, 12, 0)
    assert sorted(planner.plan(goals).order.tolist()) == list(range(12))


# ----------------------------------------------------------------- save / load
def _round_trip(tri: Triangulation, pmap: PolygonMap) -> Triangulation:
    buf = io.BytesIO()
    np.savez(buf, **tri.to_arrays())
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as data:
        return Triangulation.from_arrays({k: data[k] for k in data.files}, pmap)


@pytest.mark.parametrize('refine', [False, True])
def test_arrays_round_trip_gives_identical_lifting(tri_map, refine):
    """to_arrays -> npz (no pickle) -> from_arrays locates and lifts exactly as before."""
    pmap, tri = tri_map
    if refine:
        tri = Triangulation.build(pmap, min_angle=25)
    arrays = tri.to_arrays()
    assert all(isinstance(a, np.ndarray) and a.dtype.kind in 'if' for a in arrays.values())
    loaded = _round_trip(tri, pmap)
    pts = np.vstack([random_free_points(pmap, 500, seed=4), tri.vertices])
    coords = np.random.default_rng(5).normal(size=(len(tri.vertices), 4))
    for a, b in zip(tri.locate(pts), loaded.locate(pts)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(tri.lift(pts, coords), loaded.lift(pts, coords))
    np.testing.assert_array_equal(loaded.vertex_component, tri.vertex_component)
    assert loaded.num_map_vertices == tri.num_map_vertices


def _corrupt(name, change):
    def apply(arrays, pmap):
        arrays[name] = change(arrays[name].copy(), pmap)
    return apply


def _drop(name):
    def apply(arrays, pmap):
        del arrays[name]
    return apply


def _set(name, index, value):
    def change(a, pmap):
        a[index] = value
        return a
    return _corrupt(name, change)


CORRUPTIONS = {
    'missing key': (_drop('cell_items'), 'missing'),
    'float triangles': (_corrupt('triangles', lambda a, m: a.astype(float)), 'integers'),
    'bool components': (_corrupt('vertex_component', lambda a, m: a >= 0), 'integers'),
    'integer vertices': (_corrupt('vertices', lambda a, m: a.astype(np.int64)), 'floats'),
    'vertices not (n, 2)': (_corrupt('vertices', lambda a, m: a[:, :1]), 'shape'),
    'triangles not (n, 3)': (_corrupt('triangles', lambda a, m: a.ravel()), 'shape'),
    'scalar as array': (_corrupt('grid_h', lambda a, m: np.array([a, a])), 'shape'),
    'vertex count': (_corrupt('num_map_vertices', lambda a, m: a + 1), 'num_map_vertices'),
    'too few vertices': (_corrupt('vertices', lambda a, m: a[:-3]), 'map vertices|shape'),
    'moved map vertex': (_set('vertices', (2, 0), 1e3), 'not the map vertices'),
    'NaN Steiner point': (_corrupt('vertices', lambda a, m: np.vstack([a, [np.nan, 0]])),
                          'shape'),
    'triangle index too large': (_set('triangles', (0, 1), 10**6), 'triangle indices'),
    'negative triangle index': (_set('triangles', (3, 2), -1), 'triangle indices'),
    'no triangles': (_corrupt('triangles', lambda a, m: a[:0]), 'no triangles'),
    'component out of range': (_set('vertex_component', 0, 7), 'components'),
    'zero cell side': (_corrupt('grid_h', lambda a, m: np.zeros_like(a)), 'h > 0'),
    'infinite origin': (_corrupt('grid_x0', lambda a, m: a * np.inf), 'finite'),
    'zero grid size': (_corrupt('grid_nx', lambda a, m: a * 0), 'grid sizes'),
    'wrong offset count': (_corrupt('cell_start', lambda a, m: a[:-1]), 'nx \\* ny \\+ 1'),
    'offsets not monotonic': (_corrupt('cell_start', lambda a, m: a[::-1].copy()), 'monotonic'),
    'last offset': (_set('cell_start', -1, 0), 'monotonic'),
    'cell item out of range': (_set('cell_items', 0, 10**6), 'cell items'),
}


@pytest.mark.parametrize('kind', sorted(CORRUPTIONS))
def test_corrupt_arrays_raise_invalid_arrays_error(tri_map, kind):
    """Every kind of corrupted saved triangulation raises InvalidArraysError naming it."""
    pmap, tri = tri_map
    arrays = tri.to_arrays()
    apply, message = CORRUPTIONS[kind]
    apply(arrays, pmap)
    with pytest.raises(InvalidArraysError, match=message):
        Triangulation.from_arrays(arrays, pmap)


def test_arrays_of_another_map_raise_invalid_arrays_error(tri_map):
    """Arrays saved for one map do not load for a different map."""
    pmap, tri = tri_map
    other = PolygonMap.from_rings(*random_map(3, holes=2))
    with pytest.raises(InvalidArraysError):
        Triangulation.from_arrays(tri.to_arrays(), other)


def test_nan_steiner_point_is_rejected():
    """A non-finite Steiner point in saved arrays raises InvalidArraysError."""
    pmap = PolygonMap.from_rings(*random_map(8, holes=3))
    tri = Triangulation.build(pmap, min_angle=25)
    arrays = tri.to_arrays()
    arrays['vertices'][-1, 0] = np.nan
    with pytest.raises(InvalidArraysError, match='finite'):
        Triangulation.from_arrays(arrays, pmap)


def test_locate_handles_non_finite_and_far_points(tri_map):
    """NaN, infinite and huge query points are outside every triangle (no bad cell index)."""
    _, tri = tri_map
    found, _ = tri.locate(np.array([[np.nan, 1.0], [np.inf, 0.0], [-1e300, 1e300], [1e19, 5]]))
    assert np.all(found == -1)


def test_tiny_max_area_is_honoured():
    """A max_area below 1e-4 (exponent notation in Python) still bounds every triangle."""
    pmap = PolygonMap.from_rings([[0, 0], [0.1, 0], [0.1, 0.1], [0, 0.1]])
    tri = Triangulation.build(pmap, max_area=5e-5)
    areas = shapely.area(shapely.polygons(tri.vertices[tri.triangles]))
    assert len(tri.triangles) >= 200 and areas.max() <= 5e-5 * (1 + 1e-9)


@pytest.mark.parametrize('kwargs', [{'max_area': np.inf}, {'max_area': -1.0},
                                    {'min_angle': np.nan}, {'min_angle': 40.0}])
def test_bad_refinement_parameters_are_rejected(kwargs):
    """Refinement settings triangle cannot take raise InvalidParameterError before it runs."""
    pmap = PolygonMap.from_rings([[0, 0], [1, 0], [1, 1], [0, 1]])
    with pytest.raises(InvalidParameterError):
        Triangulation.build(pmap, **kwargs)
