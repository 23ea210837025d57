"""Segment-in-free-space predicates: touching the boundary is free, entering an obstacle not."""

from conftest import random_free_points, random_map, SQUARE
import numba as nb
import numpy as np
import pytest
import shapely
from tsp_mds_planner import GeodesicMetric, PolygonMap, PrecomputeCancelled
from tsp_mds_planner.geometry.visibility import (cone_of, ConePoints, segment_free, tangent_at,
                                                 VisibilityIndex)
from tsp_mds_planner.io.occupancy_grid import grid_to_polygons
from tsp_mds_planner.tools.synthetic_maps import soak_grid

BOX = [[4, 4], [6, 4], [6, 6], [4, 6]]


@pytest.fixture(scope='module')
def box_index():
    """Return a 10 m square with a 2 m box obstacle in the middle."""
    return VisibilityIndex.build(PolygonMap.from_rings(SQUARE, [BOX]))


def _free(index, p, q):
    p = np.atleast_2d(np.asarray(p, float))
    q = np.atleast_2d(np.asarray(q, float))
    return bool(index.segments_free(p, q, index.point_cones(p), index.point_cones(q))[0])


def test_grazing_a_vertex_is_free(box_index):
    """A segment touching the box only at its corner (6, 4) is free."""
    assert _free(box_index, [5, 3], [7, 5])
    assert _free(box_index, [8, 2], [2, 8]) is False  # through the box's diagonal
    assert _free(box_index, [2, 2], [4, 4])  # ends on the corner


def test_running_along_an_edge_is_free(box_index):
    """Segments along the box's bottom edge, partly or beyond it, are free."""
    assert _free(box_index, [1, 4], [9, 4])
    assert _free(box_index, [4.5, 4], [5.5, 4])  # inside the edge
    assert _free(box_index, [4, 4], [6, 4])  # the edge itself
    assert _free(box_index, [3, 4], [5, 4])  # collinear overlap with one end on the edge


def test_crossing_an_edge_is_not_free(box_index):
    """A segment crossing the box, or entering it from an edge point, is blocked."""
    assert not _free(box_index, [5, 3], [5, 7])
    assert not _free(box_index, [5, 4], [5, 5])  # from a point on the edge into the box
    assert _free(box_index, [5, 4], [5, 3])  # from the edge point away from the box


def test_passing_through_a_vertex_into_the_obstacle_is_not_free(box_index):
    """Entering the box through its corner, or from the corner, is blocked."""
    assert not _free(box_index, [3, 3], [5, 5])  # through (4, 4) into the box
    assert not _free(box_index, [4, 4], [5, 5])  # from the corner into the box
    assert not _free(box_index, [3, 3], [7, 7])  # through both opposite corners


def test_diamond_through_two_vertices_is_blocked():
    """A line entering at one vertex and leaving at the opposite one crosses the obstacle."""
    index = VisibilityIndex.build(PolygonMap.from_rings(SQUARE, [[[5, 3], [7, 5], [5, 7],
                                                                  [3, 5]]]))
    assert not _free(index, [1, 5], [9, 5])
    assert _free(index, [1, 7], [9, 7])  # grazes the top corner (5, 7)


def test_collinear_edges_of_a_concave_boundary():
    """Along a boundary with collinear consecutive edges the segment stays free."""
    ring = [[0, 0], [4, 0], [8, 0], [8, 2], [4, 2], [4, 6], [0, 6]]
    index = VisibilityIndex.build(PolygonMap.from_rings(ring))
    assert _free(index, [0, 0], [8, 0])  # passes through the collinear vertex (4, 0)
    assert _free(index, [1, 2], [8, 2])  # along the top edge of the arm and beyond
    assert not _free(index, [2, 5], [7, 3])  # cuts the reflex corner (4, 2)


@pytest.mark.parametrize('seed', range(6))
def test_segments_agree_with_shapely(seed):
    """On random maps the predicate equals shapely's covers (free space grown by 1e-9)."""
    boundary, obstacles = random_map(300 + seed, holes=6)
    pmap = PolygonMap.from_rings(boundary, obstacles)
    index = VisibilityIndex.build(pmap)
    rng = np.random.default_rng(seed)
    pts = np.vstack([random_free_points(pmap, 40, seed), pmap.vertices])
    i = rng.integers(0, len(pts), 3000)
    j = rng.integers(0, len(pts), 3000)
    cones = index.point_cones(pts)
    got = index.segments_free(pts[i], pts[j], cones[i], cones[j])
    free = pmap.free_space.buffer(1e-9)
    expected = shapely.covers(free, shapely.linestrings(np.stack([pts[i], pts[j]], axis=1)))
    expected[i == j] = True
    assert np.array_equal(got, expected)


def test_point_cones_of_vertices_edges_and_interior(box_index):
    """Vertices get their corner cone, edge points a half-plane, interior points none."""
    cones = box_index.point_cones([[4, 4], [5, 4], [2, 2]])
    # The obstacle ring runs clockwise (free space on its left): (6, 4) -> (4, 4) -> (4, 6).
    np.testing.assert_allclose(cones[0], [1, 2, 0, 0, 2])
    np.testing.assert_allclose(cones[1], [1, 1, 0, -1, 0])
    assert cones[2].tolist() == [0, 0, 0, 0, 0]
    v = box_index.vertices
    np.testing.assert_allclose(box_index.point_cones(v), box_index.vertex_cones)


def test_bitangent_edges_are_the_free_tangent_pairs(box_index):
    """The bitangent graph of the box: its four sides, each tangent at both ends."""
    ids = np.arange(4, 8)  # the box's ring after the boundary's four vertices
    a, b = box_index.bitangent_edges(ids)
    assert np.all(a < b)
    v = box_index.vertices
    pairs = {frozenset([tuple(v[ids[x]]), tuple(v[ids[y]])]) for x, y in zip(a, b)}
    sides = {frozenset([tuple(map(float, BOX[k])), tuple(map(float, BOX[(k + 1) % 4]))])
             for k in range(4)}
    assert pairs == sides


@nb.njit(cache=True)
def _every_pair(src, dst, symmetric, grid, out, tangent=True):
    """
    Return the reference: ``out[i, j]`` = is src i - dst j free, testing every pair.

    With ``tangent`` also tangent at the target (and at the source when ``symmetric``, for j > i
    only).
    """
    for i in range(src.xy.shape[0]):
        pc = cone_of(src.cones, i)
        for j in range(i + 1 if symmetric else 0, dst.xy.shape[0]):
            dx = dst.xy[j, 0] - src.xy[i, 0]
            dy = dst.xy[j, 1] - src.xy[i, 1]
            qc = cone_of(dst.cones, j)
            if (dx == 0.0 and dy == 0.0) or (tangent and not tangent_at(qc, dx, dy)) \
                    or (symmetric and not tangent_at(pc, -dx, -dy)):
                continue
            out[i, j] = segment_free(src.xy[i, 0], src.xy[i, 1], dst.xy[j, 0], dst.xy[j, 1],
                                     pc, qc, grid)


def _expansion_test_map(case: int) -> PolygonMap:
    """
    Random maps with holes, and soak grids with and without inflation.

    The soak grids have staircases, pinches and collinear lattice edges.
    """
    if case % 2 == 0:
        boundary, obstacles = random_map(300 + case, holes=3 + case % 5, concave=case % 4 != 0)
        return PolygonMap.from_rings(boundary, obstacles)
    grid = grid_to_polygons(soak_grid(case, 50), 0.05, (0.0, 0.0, 0.0),
                            simplify_tolerance=[0.0, 0.05][case % 3 == 1])
    return PolygonMap.from_rings(grid.boundary, grid.obstacles,
                                 robot_radius=[0.0, 0.1][case % 4 == 1])


@pytest.mark.parametrize('case', range(12))
def test_expansion_finds_what_testing_every_pair_finds(case):
    """
    The visibility lists from the triangular expansion equal testing every (point, vertex) pair.

    For the map's vertices, random free points, points on edges and a hair from vertices; and the
    bitangent graph equals testing every reflex pair.
    """
    pmap = _expansion_test_map(case)
    index = VisibilityIndex.build(pmap)
    v = pmap.vertices
    reflex = np.flatnonzero(pmap.is_reflex)
    rng = np.random.default_rng(case)
    on_edges = v + rng.uniform(0, 1, (len(v), 1)) * (v[pmap.next] - v)
    near = v + rng.normal(0, 1e-12 * pmap.scale, v.shape)
    pts = np.vstack([v, random_free_points(pmap, 40, case), on_edges[:40], near[:40]])
    pts = pts[pmap.component_of(pts) >= 0]
    cones = index.point_cones(pts)
    ptr, idx = index.visible(pts, cones, reflex, tangent_at_target=True)
    expected = np.zeros((len(pts), len(reflex)), dtype=bool)
    _every_pair(ConePoints(pts, cones), ConePoints(v[reflex], index.vertex_cones[reflex]), False,
                index.grid, expected)
    found = np.zeros_like(expected)
    found[np.repeat(np.arange(len(pts)), np.diff(ptr)), idx] = True
    assert np.array_equal(found, expected), np.argwhere(found != expected)[:5]
    a, b = index.bitangent_edges(reflex)
    pairs = np.zeros((len(reflex), len(reflex)), dtype=bool)
    own = ConePoints(v[reflex], index.vertex_cones[reflex])
    _every_pair(own, own, True, index.grid, pairs)
    assert np.array_equal(np.argwhere(pairs), np.column_stack([a, b]))
    # Every free segment between CDT vertices (no tangency), as the metric's rows of CDT
    # vertices use them.
    mesh = index.mesh
    everyone = ConePoints(mesh.xy, index.point_cones(mesh.xy))
    ids = np.arange(len(mesh.xy))
    a, b = index.mesh_vertex_pairs(everyone, ids, everyone, ids)
    free = np.zeros((len(ids), len(ids)), dtype=bool)
    _every_pair(everyone, everyone, False, index.grid, free, False)
    assert np.array_equal(np.argwhere(free), np.column_stack([a, b]))
    # The metric's point sets look vertices' pairs up in the graph, and a point on a reflex
    # vertex also reaches that vertex (at distance 0).
    ps = GeodesicMetric.build(pmap).point_set(v, table=False)
    lists = np.zeros((len(v), len(reflex)), dtype=bool)
    lists[np.repeat(np.arange(len(v)), np.diff(ps.vis_ptr)), ps.vis_idx] = True
    expected[reflex, np.arange(len(reflex))] = True
    assert np.array_equal(lists, expected[:len(v)])


def test_visibility_rows_can_be_cancelled(box_index):
    """A cancelled query raises PrecomputeCancelled instead of returning."""
    pts = random_free_points(PolygonMap.from_rings(SQUARE, [BOX]), 50, 0)
    with pytest.raises(PrecomputeCancelled):
        box_index.visible(pts, box_index.point_cones(pts), np.arange(8),
                          tangent_at_target=True, cancelled=lambda: True)


def test_bad_query_input_is_refused(box_index):
    """Points with NaN and mis-shaped cones raise ValueError before reaching the kernels."""
    with pytest.raises(ValueError):
        box_index.segments_free([[np.nan, 1]], [[1, 1]], np.zeros((1, 5)), np.zeros((1, 5)))
    with pytest.raises(ValueError):
        box_index.visible([[1, 1]], np.zeros((2, 5)), [0], tangent_at_target=False)
