"""CDT, point location and barycentric lifting."""

import numpy as np
import pytest
import shapely

from conftest import random_free_points, random_map
from tsp_mds_planner import MapParams, PolygonMap, TourPlanner, Triangulation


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
