"""
The CDT gets a valid planar straight-line graph whatever the free-space rings look like.

Rings that share vertices (obstacles touching at a corner, holes touching the boundary) used to
reach triangle as duplicate vertices, which made it read memory it never initialised. The
randomized cases below feed degenerate grids and ring soups through the whole map pipeline: each
one either triangulates the free space exactly or raises :class:`InvalidMapError`.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from tsp_mds_planner import InvalidMapError, PolygonMap, Triangulation
from tsp_mds_planner.geometry.pinches import FEATURE_TOLERANCE, PINCH_CUT, pinch_points
from tsp_mds_planner.io.occupancy_grid import grid_to_polygons, UNKNOWN
from tsp_mds_planner.triangulation import free_space_pslg, hole_points, refinable_pslg

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO / '..' / 'shared'

# Two square obstacles that share exactly the vertex (4, 4).
BOX = [[0, 0], [10, 0], [10, 10], [0, 10]]
CORNER_PAIR = [[[2, 2], [4, 2], [4, 4], [2, 4]], [[4, 4], [6, 4], [6, 6], [4, 6]]]
# Occupied cells (1, 1) and (2, 2) touch at a corner inside a free 4 x 4 grid.
CORNER_GRID = np.array([[0, 0, 0, 0],
                        [0, 100, 0, 0],
                        [0, 0, 100, 0],
                        [0, 0, 0, 0]], dtype=np.int8)


def check_triangulation(pmap: PolygonMap, tri: Triangulation, rng: np.random.Generator) -> None:
    """Assert that ``tri`` tiles the free space of ``pmap`` and locates free points."""
    n = pmap.num_vertices
    assert np.array_equal(tri.vertices[:n], pmap.vertices)
    assert tri.triangles.min() >= 0 and tri.triangles.max() < len(tri.vertices)
    assert np.array_equal(tri.vertex_component[:n], pmap.component_of_vertex)
    corners = tri.vertex_component[tri.triangles]
    assert np.all(corners == corners[:, :1]), 'a triangle mixes components'
    polys = shapely.polygons(tri.vertices[tri.triangles])
    assert math.isclose(shapely.area(polys).sum(), pmap.free_space.area, rel_tol=1e-7,
                        abs_tol=1e-12 * pmap.scale**2)
    lo, hi = pmap.vertices.min(axis=0), pmap.vertices.max(axis=0)
    pts = rng.uniform(lo, hi, (40, 2))
    comp = pmap.component_of(pts)
    clear = shapely.distance(pmap.free_space.boundary, shapely.points(pts)) > 1e-7 * pmap.scale
    found, _ = tri.locate(pts)
    inside = (comp >= 0) & clear
    assert np.all(found[inside] >= 0), 'a free point is in no triangle'
    assert np.array_equal(corners[found[inside], 0], comp[inside])
    assert np.all(found[(comp < 0) & clear] < 0), 'a blocked point is in a triangle'


def check_pslg(pmap: PolygonMap) -> None:
    """Assert the invariants of the PSLG handed to triangle."""
    pslg = free_space_pslg(pmap)
    v, s = pslg.vertices, pslg.segments
    assert v.dtype == np.float64 and v.flags.c_contiguous and v.shape[1:] == (2,)
    assert s.dtype == np.int32 and s.flags.c_contiguous and s.shape[1:] == (2,)
    assert len(np.unique(v, axis=0)) == len(v), 'duplicate PSLG vertices'
    assert s.min() >= 0 and s.max() < len(v) and np.all(s[:, 0] != s[:, 1])
    assert len(np.unique(np.sort(s, axis=1), axis=0)) == len(s), 'a segment twice'
    assert np.array_equal(v[pslg.vertex_of], pmap.vertices)


def _map_of_components(polys: list[Polygon]) -> PolygonMap:
    """
    Return a PolygonMap whose free space is exactly ``polys``.

    Rings kept as given, not noded or separated where they touch, as ``from_rings`` would.
    """
    base = PolygonMap.from_rings(BOX)
    polys = [orient(p, 1.0) for p in polys]
    rings = [np.asarray(r.coords)[:-1] for p in polys for r in (p.exterior, *p.interiors)]
    ring_comp = [c for c, p in enumerate(polys) for _ in range(1 + len(p.interiors))]
    sizes = np.array([len(r) for r in rings])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    ring_of = np.repeat(np.arange(len(rings)), sizes)
    local = np.arange(sizes.sum()) - starts[ring_of]
    return dataclasses.replace(
        base, components=tuple(polys), vertices=np.concatenate(rings),
        next=starts[ring_of] + (local + 1) % sizes[ring_of],
        prev=starts[ring_of] + (local - 1) % sizes[ring_of],
        component_of_vertex=np.asarray(ring_comp)[ring_of],
        is_reflex=np.zeros(sizes.sum(), dtype=bool), rings=tuple(rings))


# ----------------------------------------------------------------- the crash case
def test_obstacles_sharing_one_vertex_triangulate():
    """
    Two holes sharing exactly one vertex (as a hand-built map has them).

    One PSLG vertex, and an exact CDT.
    """
    pmap = _map_of_components([Polygon(BOX, CORNER_PAIR)])
    assert len(np.unique(pmap.vertices, axis=0)) == pmap.num_vertices - 1
    check_pslg(pmap)
    assert len(free_space_pslg(pmap).vertices) == pmap.num_vertices - 1
    tri = Triangulation.build(pmap)
    check_triangulation(pmap, tri, np.random.default_rng(0))
    assert len(tri.steiner_points) == 0
    found, bary = tri.locate(np.array([[4.0, 4.0]]))
    assert found[0] >= 0 and np.isclose(bary.max(), 1.0)


def test_polygon_maps_separate_obstacles_sharing_a_vertex():
    """
    from_rings pulls rings sharing a vertex apart.

    No repeated vertex, the zero-width passage between the holes closed by a 2e-5 m square (1e-6 of
    the map's size).
    """
    pmap = PolygonMap.from_rings(BOX, CORNER_PAIR)
    assert len(np.unique(pmap.vertices, axis=0)) == pmap.num_vertices
    assert pmap.num_obstacles == 1
    assert 0 < 92.0 - pmap.free_space.area <= (2 * PINCH_CUT * 10) ** 2
    assert len(pinch_points(list(pmap.components), FEATURE_TOLERANCE * 10)) == 0
    check_triangulation(pmap, Triangulation.build(pmap), np.random.default_rng(7))


def test_grid_with_cells_touching_at_a_corner_triangulates():
    """
    A grid with blocks touching at a corner converts to disjoint rings and triangulates.

    The grid conversion separates corner-only contacts, so its rings never share a vertex; the
    shared-vertex case itself is the polygon map of the test above.
    """
    polygons = grid_to_polygons(CORNER_GRID, 0.05, (0, 0, 0))
    pmap = PolygonMap.from_rings(polygons.boundary, polygons.obstacles)
    assert len(np.unique(pmap.vertices, axis=0)) == pmap.num_vertices
    check_pslg(pmap)
    check_triangulation(pmap, Triangulation.build(pmap), np.random.default_rng(1))


def test_refinement_with_shared_vertices():
    """Quality refinement keeps the shared vertex single and embeds only free Steiner points."""
    pmap = PolygonMap.from_rings(BOX, CORNER_PAIR)
    tri = Triangulation.build(pmap, min_angle=25, max_area=0.5)
    check_triangulation(pmap, tri, np.random.default_rng(2))
    assert len(tri.steiner_points) > 0
    assert np.all(pmap.component_of(tri.steiner_points) >= 0)


def test_refinement_refuses_features_near_coordinate_precision():
    """
    Obstacles 1e-14 apart triangulate, but refining around them raises InvalidMapError.

    from_rings never hands such a map to the CDT (it pulls the obstacles apart).
    """
    gap = [[[2, 2], [3, 2], [2.5, 3]], [[3 + 1e-14, 2], [4, 2], [3.5, 3]]]
    free = Polygon(BOX).difference(shapely.union_all([Polygon(r) for r in gap]))
    pmap = _map_of_components([free])
    check_triangulation(pmap, Triangulation.build(pmap), np.random.default_rng(4))
    with pytest.raises(InvalidMapError, match='too small for CDT refinement'):
        Triangulation.build(pmap, min_angle=20)
    cleaned = PolygonMap.from_rings(BOX, gap)
    check_triangulation(cleaned, Triangulation.build(cleaned, min_angle=20),
                        np.random.default_rng(5))
    wider = PolygonMap.from_rings(BOX, [gap[0], [[3 + 1e-9, 2], [4, 2], [3.5, 3]]])
    check_triangulation(wider, Triangulation.build(wider, min_angle=20),
                        np.random.default_rng(5))


def test_hole_points_lie_strictly_inside_their_triangles():
    """Hole points are centroids strictly inside their triangle; flat slivers give none."""
    tri_pts = np.array([[[0, 0], [3, 0], [0, 3]],
                        [[0, 0], [1, 0], [2, 0]],  # flat
                        [[0, 0], [1, 1], [2, 2 + 2.0**-51]],  # centroid rounds onto an edge
                        [[5, 5], [6, 5], [5, 6]]], dtype=float)
    pts = hole_points(tri_pts)
    assert pts.dtype == np.float64 and pts.flags.c_contiguous
    np.testing.assert_allclose(pts, [[1, 1], [16 / 3, 16 / 3]])


def test_vertex_on_another_components_edge():
    """A vertex inside another component's edge splits it and gets a copy in that component."""
    left = Polygon([(0, 0), (2, 0), (2, 2), (0, 2)])
    right = Polygon([(2, 1), (3, 0), (3, 2)])  # (2, 1) lies inside the edge x = 2 of left
    pmap = _map_of_components([left, right])
    check_pslg(pmap)
    pslg = free_space_pslg(pmap)
    assert len(pslg.segments) == 8  # left's edge at x = 2 split in two
    tri = Triangulation.build(pmap)
    check_triangulation(pmap, tri, np.random.default_rng(3))
    extra = tri.vertices[pmap.num_vertices:]
    assert extra.tolist() == [[2.0, 1.0]]
    assert tri.vertex_component[pmap.num_vertices:].tolist() == [0]


def test_crossing_boundary_edges_are_rejected():
    """Free-space rings that cross are an invalid map, not a triangle call."""
    pmap = _map_of_components([Polygon([(0, 0), (2, 0), (2, 2), (0, 2)]),
                               Polygon([(1, 1), (3, 1), (3, 3), (1, 3)])])
    with pytest.raises(InvalidMapError, match='cross'):
        Triangulation.build(pmap)


@pytest.mark.skipif(not (SHARED / 'repro' / 'cdt_crash_grid16.txt').is_file(),
                    reason='shared reproduction data (../shared/repro) not available')
def test_shared_crash_grid_triangulates_in_fresh_processes():
    """The recorded crash grid triangulates in each of 2 fresh processes (no SIGSEGV)."""
    code = ('import sys, numpy as np\n'
            'from tsp_mds_planner import PolygonMap, Triangulation\n'
            'from tsp_mds_planner.io.occupancy_grid import grid_to_polygons\n'
            'g = grid_to_polygons(np.loadtxt(sys.argv[1], dtype=np.int8), 0.05, (0, 0, 0))\n'
            'pmap = PolygonMap.from_rings(g.boundary, g.obstacles)\n'
            'print(len(Triangulation.build(pmap).triangles))\n')
    path = str(SHARED / 'repro' / 'cdt_crash_grid16.txt')
    for _ in range(2):
        run = subprocess.run([sys.executable, '-c', code, path], capture_output=True,
                             text=True, cwd=REPO, timeout=120)
        assert run.returncode == 0, f'exit {run.returncode}: {run.stderr[-2000:]}'
        assert int(run.stdout.split()[-1]) > 0


# ----------------------------------------------------------------- randomized
def random_grid(rng: np.random.Generator) -> tuple[np.ndarray, float, tuple, float | None]:
    """Return a grid with 4 % speckle, corner-touching 2 x 2 block pairs and 1 % unknown cells."""
    h, w = (int(v) for v in rng.integers(12, 48, 2))
    grid = np.zeros((h, w), dtype=np.int8)
    grid[rng.random((h, w)) < 0.04] = 100
    for _ in range(int(rng.integers(1, 2 + h * w // 60))):
        i, j = int(rng.integers(0, h - 3)), int(rng.integers(0, w - 3))
        grid[i:i + 2, j:j + 2] = 100
        di, dj = (2, 2) if rng.random() < 0.5 else (2, -2)
        if 0 <= j + dj and j + dj + 2 <= w and i + di + 2 <= h:
            grid[i + di:i + di + 2, j + dj:j + dj + 2] = 100
    grid[rng.random((h, w)) < 0.01] = UNKNOWN
    if rng.random() < 0.5:
        grid[[0, -1], :] = 100
        grid[:, [0, -1]] = 100
    yaw = float(rng.choice([0.0, rng.uniform(-math.pi, math.pi)]))
    origin = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), yaw)
    tolerance = [0.05, 0.0, 0.025][int(rng.integers(0, 3))]
    return grid, 0.05, origin, tolerance


# Obstacle kinds of a ring soup (see random_ring_soup): lattice boxes, lattice triangles,
# near-duplicates, slivers, boundary touchers, random (mostly invalid) rings, rotated boxes. One
# invalid ring makes the whole map invalid, so random rings are rare.
SOUP_KINDS = [0.25, 0.15, 0.15, 0.1, 0.15, 0.03, 0.17]


def random_ring_soup(rng: np.random.Generator) -> tuple[np.ndarray, list, float]:
    """Boundary and obstacle rings with shared, collinear and near-duplicate vertices."""
    size = 10.0
    boundary = np.array([[0, 0], [size, 0], [size, size], [0, size]], float)
    if rng.random() < 0.3:  # a lattice star, vertices possibly collinear
        ang = np.sort(rng.choice(np.linspace(0, 2 * np.pi, 24, endpoint=False), 10, False))
        rad = rng.integers(3, 6, 10)
        boundary = np.round(np.column_stack([5 + rad * np.cos(ang), 5 + rad * np.sin(ang)]))
    obstacles: list = []
    for _ in range(int(rng.integers(1, 12))):
        kind = int(rng.choice(7, p=SOUP_KINDS))
        x, y = (float(v) for v in rng.integers(-1, int(size), 2))
        if kind == 0:  # lattice box: shared corners, collinear overlapping edges
            dx, dy = (float(v) for v in rng.integers(1, 4, 2))
            ring = [[x, y], [x + dx, y], [x + dx, y + dy], [x, y + dy]]
        elif kind == 1:  # lattice triangle
            tri = np.array([[0, 0], [0, 0], [0, 0]])
            while abs(np.cross(tri[1] - tri[0], tri[2] - tri[0])) == 0:
                tri = rng.integers(-2, 3, (3, 2))
            ring = (np.array([x, y]) + tri).tolist()
        elif kind == 2 and obstacles:  # near-duplicate of an existing vertex
            base = np.asarray(obstacles[int(rng.integers(0, len(obstacles)))], float)
            p = base[int(rng.integers(0, len(base)))] + rng.normal(0, 1e-9, 2)
            ring = [p.tolist(), [p[0] + 1, p[1] + 0.3], [p[0] + 0.2, p[1] + 1]]
        elif kind == 3:  # sliver
            ring = [[x, y], [x + 3, y + 1e-9], [x + 3, y + 2e-9 * rng.random()]]
        elif kind == 4:  # touches or crosses the boundary
            ring = [[x, 0.0], [x + 1, 0.0], [x + 0.5, float(rng.choice([0.5, -0.5, 1e-9]))]]
        elif kind == 5:  # random soup, often self-intersecting
            ring = (np.array([x, y]) + rng.uniform(-2, 2, (int(rng.integers(3, 7)), 2))).tolist()
        else:  # box rotated about a lattice point (irrational coordinates)
            a = rng.uniform(0, np.pi)
            c, s = math.cos(a), math.sin(a)
            ring = [[x + c * u - s * v, y + s * u + c * v] for u, v in
                    ((0, 0), (1, 0), (1, 1), (0, 1))]
        obstacles.append(ring)
    radius = float(rng.choice([0.0, 0.0, 0.0, 0.05]))
    return boundary, obstacles, radius


def run_random_cases(kind: str, seed: int, count: int, start: int = 0) -> dict[str, int]:
    """
    Build and check random maps ``start .. start + count - 1`` of ``kind`` ('grid' or 'soup').

    Returns the outcome counts.
    """
    counts = {'triangulated': 0, 'invalid_map': 0}
    for case in range(start, start + count):
        rng = np.random.default_rng([seed, case])
        try:
            if kind == 'grid':
                grid, res, origin, tolerance = random_grid(rng)
                polygons = grid_to_polygons(grid, res, origin, simplify_tolerance=tolerance)
                pmap = PolygonMap.from_rings(polygons.boundary, polygons.obstacles)
            else:
                boundary, obstacles, radius = random_ring_soup(rng)
                pmap = PolygonMap.from_rings(boundary, obstacles, robot_radius=radius)
            refine = rng.random() < 0.2
            tri = Triangulation.build(pmap, min_angle=20.0 if refine else 0.0)
        except InvalidMapError:
            counts['invalid_map'] += 1
            continue
        check_pslg(pmap)
        check_triangulation(pmap, tri, rng)
        counts['triangulated'] += 1
    return counts


@pytest.mark.parametrize('kind, count', [('grid', 150), ('soup', 600)])
def test_random_maps_triangulate_or_raise_invalid_map(kind, count):
    """Random touching-blob grids and ring soups triangulate exactly or raise InvalidMapError."""
    counts = run_random_cases(kind, seed=8, count=count)
    assert counts['triangulated'] > count // 2, counts


def test_soak_crash_case_triangulates():
    """
    A soup that crashed a longer soak (refinement around 1e-19 features) triangulates.

    Its rings 1e-19 apart are pulled apart before the CDT (it used to be refused there).
    """
    counts = run_random_cases('soup', 2, count=1, start=140)
    assert counts == {'triangulated': 1, 'invalid_map': 0}


def test_vertex_a_hair_off_an_edge_is_put_on_it_for_refinement():
    """A ring vertex 1e-15 off another ring's edge splits that edge for refinement."""
    right = Polygon([(2 + 1e-15, 1), (3, 0), (3, 2)])  # a hair off left's edge x = 2
    pmap = _map_of_components([Polygon([(0, 0), (2, 0), (2, 2), (0, 2)]), right])
    assert len(free_space_pslg(pmap).segments) == 7  # not on the edge exactly: no split
    assert len(refinable_pslg(free_space_pslg(pmap)).segments) == 8
    tri = Triangulation.build(pmap, min_angle=20)
    check_triangulation(pmap, tri, np.random.default_rng(6))
