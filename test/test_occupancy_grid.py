"""Occupancy grid -> polygonal domain: CTU maps rendered to grids keep their geodesics."""

from __future__ import annotations

import logging
import math

from conftest import ctu_map, REPO
import numpy as np
import pytest
import shapely
import shapely.affinity
from shapely.geometry import Polygon
from tsp_mds_planner import (GeodesicMetric, InvalidMapError, load_map, PolygonMap,
                             PrecomputeCancelled)
from tsp_mds_planner.io.occupancy_grid import grid_to_polygons, rasterize, UNKNOWN
from tsp_mds_planner.tools.synthetic_maps import sample_goals

_LOG = logging.getLogger(__name__)


@pytest.mark.parametrize('name', ['potholes17', 'dense53'])
def test_ctu_map_through_a_grid_keeps_geodesic_distances(name):
    """A CTU map rendered at 0.05 m and converted back has geodesics within 3 cells."""
    res = 0.05
    mapfile = load_map(ctu_map(f'yaml/{name}.yaml'))
    exact = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles)
    grid, origin = rasterize(exact.free_space, res)
    polygons = grid_to_polygons(grid, res, origin)
    _LOG.info('%s at %g m: %s', name, res, polygons.summary())
    converted = PolygonMap.from_rings(polygons.boundary, polygons.obstacles)
    assert converted.num_obstacles == exact.num_obstacles
    # Simplification turns the staircase outline into a few long edges.
    assert polygons.num_vertices < polygons.raw_vertices / 5
    assert polygons.num_vertices < 3 * exact.num_vertices
    # Goals clear of the (discretized) obstacles in both maps.
    both = exact.free_space.buffer(-3 * res).intersection(converted.free_space.buffer(-res))
    goals = sample_goals(both, 25, seed=1)
    d_exact = GeodesicMetric.build(exact)
    d_grid = GeodesicMetric.build(converted)
    a = d_exact.distance_matrix(d_exact.point_set(goals))
    b = d_grid.distance_matrix(d_grid.point_set(goals))
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    worst = float(np.abs(a - b).max())
    assert worst <= 3 * res, f'{name}: geodesic distances differ by up to {worst:.3f} m'


def test_rectangle_of_free_cells_becomes_four_vertices():
    """A rectangular free area simplifies to its 4 corners at the cell edges."""
    grid = np.full((12, 20), 100, dtype=np.int8)
    grid[1:11, 2:18] = 0
    polygons = grid_to_polygons(grid, 0.5, (10.0, -3.0, 0.0))
    assert polygons.num_vertices == 4 and polygons.obstacles == ()
    assert Polygon(polygons.boundary).area == pytest.approx(16 * 10 * 0.25)
    np.testing.assert_allclose(polygons.boundary.min(axis=0), [11.0, -2.5])
    np.testing.assert_allclose(polygons.boundary.max(axis=0), [19.0, 2.5])
    assert Polygon(polygons.boundary).exterior.is_ccw


def test_origin_yaw_rotates_the_grid():
    """The origin pose (x, y, yaw) places cell (0, 0) and rotates the grid about it."""
    grid = np.zeros((2, 4), dtype=np.int8)  # 4 cells along x, 2 along y
    polygons = grid_to_polygons(grid, 1.0, (1.0, 2.0, math.pi / 2))
    lo, hi = polygons.boundary.min(axis=0), polygons.boundary.max(axis=0)
    np.testing.assert_allclose(lo, [-1.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(hi, [1.0, 6.0], atol=1e-12)


def test_unknown_and_occupied_cells_are_obstacles_by_threshold():
    """Cells above free_threshold and unknown (-1) cells are obstacles."""
    grid = np.zeros((20, 20), dtype=np.int8)
    grid[5:8, 5:8] = UNKNOWN
    grid[12:15, 12:15] = 40
    assert len(grid_to_polygons(grid, 0.1).obstacles) == 2
    assert len(grid_to_polygons(grid, 0.1, free_threshold=40).obstacles) == 1
    assert len(grid_to_polygons(grid, 0.1, free_threshold=39).obstacles) == 2


def test_small_obstacles_are_dropped_by_min_obstacle_area():
    """Holes smaller than min_obstacle_area are filled; larger ones stay."""
    grid = np.zeros((40, 40), dtype=np.int8)
    grid[5, 5] = 100  # a one-cell speck: 0.01 m^2
    grid[20:30, 20:30] = 100  # 1 m^2
    assert len(grid_to_polygons(grid, 0.1).obstacles) == 2
    polygons = grid_to_polygons(grid, 0.1, min_obstacle_area=0.05)
    assert len(polygons.obstacles) == 1 and polygons.dropped_obstacles == 1
    assert Polygon(polygons.obstacles[0]).area == pytest.approx(1.0)


def test_component_with_most_free_area_is_kept():
    """Of several free components only the largest is kept (the others are counted)."""
    grid = np.zeros((10, 30), dtype=np.int8)
    grid[:, 10] = 100  # a wall: 10 free columns left of it, 19 right
    grid[2, 2] = 100
    polygons = grid_to_polygons(grid, 1.0)
    assert polygons.dropped_components == 1
    assert Polygon(polygons.boundary).area == pytest.approx(19 * 10)
    assert polygons.obstacles == ()


def test_thin_walls_survive_simplification():
    """A one-cell wall with a door still separates the rooms after simplification."""
    grid = np.zeros((40, 40), dtype=np.int8)
    grid[:, 20] = 100
    grid[18:22, 20] = 0  # door
    pmap = PolygonMap.from_rings(*_rings(grid_to_polygons(grid, 0.1)))
    metric = GeodesicMetric.build(pmap)
    pts = np.array([[1.0, 0.5], [3.0, 0.5]])
    d = metric.distance_matrix(metric.point_set(pts))[0, 1]
    assert d > 2 * 1.4, 'the path must go through the door'


def _rings(polygons):
    return polygons.boundary, polygons.obstacles


@pytest.mark.parametrize('grid, resolution, match', [
    (np.zeros((0, 5)), 0.1, 'non-empty'),
    (np.zeros(5), 0.1, 'non-empty'),
    (np.full((5, 5), 100), 0.1, 'no free cells'),
    (np.full((5, 5), UNKNOWN), 0.1, 'no free cells'),
    (np.zeros((5, 5)), 0.0, 'resolution'),
    (np.zeros((5, 5)), float('nan'), 'resolution'),
])
def test_bad_grids_are_rejected_with_a_reason(grid, resolution, match):
    """Malformed or fully blocked grids raise InvalidMapError naming the problem."""
    with pytest.raises(InvalidMapError, match=match):
        grid_to_polygons(grid, resolution)


def test_rasterize_marks_cell_centres_inside_the_free_space():
    """rasterize: a cell is free exactly when its centre is inside the free space."""
    free = Polygon([(0, 0), (2, 0), (2, 1), (0, 1)])
    grid, origin = rasterize(free, 0.5, margin=1)
    assert origin == (-0.5, -0.5, 0.0)
    assert grid.shape == (4, 6) and grid.dtype == np.int8
    assert (grid == 0).sum() == 8 and set(np.unique(grid)) == {0, 100}


def _cell_union(free: np.ndarray) -> Polygon:
    """Return the reference: the largest part of the union of one unit box per free cell."""
    rows, cols = np.nonzero(free)
    union = shapely.union_all(shapely.box(cols, rows, cols + 1, rows + 1))
    parts = [union] if isinstance(union, Polygon) else list(union.geoms)
    return max(parts, key=lambda p: p.area)


def _has_pinch(free: np.ndarray) -> bool:
    a, b, c, d = free[:-1, :-1], free[:-1, 1:], free[1:, :-1], free[1:, 1:]
    return bool(np.any((a & d & ~b & ~c) | (b & c & ~a & ~d)))


def test_traced_outline_is_the_union_of_free_cells():
    """Without simplification the rings bound exactly the union of the kept free cells."""
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(200):
        shape = tuple(rng.integers(3, 30, 2))
        grid = np.where(rng.random(shape) < rng.uniform(0.01, 0.12), 100, 0).astype(np.int8)
        if _has_pinch(grid == 0) or not (grid == 0).any():
            continue
        polygons = grid_to_polygons(grid, 1.0, simplify_tolerance=0.0)
        converted = Polygon(polygons.boundary, polygons.obstacles)
        assert converted.is_valid
        assert converted.symmetric_difference(_cell_union(grid == 0)).area < 1e-9
        assert polygons.raw_vertices == polygons.num_vertices
        compared += 1
    assert compared > 50


def test_cells_touching_at_a_corner_give_disjoint_simple_rings():
    """Corner contacts are resolved: rings are simple and share no point, simplified or not."""
    rng = np.random.default_rng(5)
    for _ in range(100):
        shape = tuple(rng.integers(4, 40, 2))
        grid = np.where(rng.random(shape) < rng.uniform(0.05, 0.45), 100, 0).astype(np.int8)
        grid[rng.random(shape) < 0.01] = UNKNOWN
        if not (grid == 0).any():
            continue
        for tolerance in (0.05, 0.0):  # simplified (the default) and the raw staircase
            polygons = grid_to_polygons(grid, 0.05, simplify_tolerance=tolerance)
            rings = [shapely.LinearRing(r) for r in (polygons.boundary, *polygons.obstacles)]
            assert all(r.is_simple for r in rings)
            pairs = shapely.STRtree(rings).query(rings, predicate='intersects')
            assert np.all(pairs[0] == pairs[1]), 'two rings touch'
        # The free space only shrinks: every converted point lies in a free cell.
        rows, cols = np.nonzero(grid == 0)
        cells = shapely.union_all(shapely.box(cols, rows, cols + 1, rows + 1))
        converted = shapely.affinity.scale(Polygon(polygons.boundary, polygons.obstacles),
                                           20.0, 20.0, origin=(0, 0))
        assert converted.difference(cells).area < 1e-9


def test_reproduced_corner_grid_converts_to_disjoint_rings():
    """The shared 16x16 corner-touching grid gives simple, pairwise disjoint rings."""
    path = REPO / '..' / 'shared' / 'repro' / 'cdt_crash_grid16.txt'
    if not path.is_file():
        pytest.skip(f'the shared reproduction grid is not here ({path.resolve()} is absent)')
    polygons = grid_to_polygons(np.loadtxt(path, dtype=np.int8), 0.05, (0, 0, 0))
    rings = [shapely.LinearRing(r) for r in (polygons.boundary, *polygons.obstacles)]
    assert all(r.is_simple for r in rings)
    for i, a in enumerate(rings):
        assert all(not a.intersects(b) for b in rings[i + 1:])


def _rendered_ctu_map():
    mapfile = load_map(ctu_map('yaml/potholes17.yaml'))
    exact = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles)
    grid, origin = rasterize(exact.free_space, 0.05)
    return grid, 0.05, origin, exact.free_space


def _shared_real_map(name: str):
    from tsp_mds_planner.io.map_server import load_occupancy_grid

    path = REPO / '..' / 'shared' / 'maps' / 'real' / f'{name}.yaml'
    if not path.is_file():
        pytest.skip(f'the shared real maps are not here ({path.resolve()} is absent)')
    grid = load_occupancy_grid(path)
    polygons = grid_to_polygons(grid.cells, grid.resolution, grid.origin)
    return (grid.cells, grid.resolution, grid.origin,
            Polygon(polygons.boundary, polygons.obstacles))


@pytest.mark.parametrize('source', ['ctu potholes17 at 0.05 m', 'shared tb3_world'])
def test_simplify_tolerance_is_in_metres(source):
    """Upsampled x2 and x4, a map keeps its vertex count and its geodesics within 5 cm."""
    grid, res, origin, free = (_rendered_ctu_map() if source.startswith('ctu')
                               else _shared_real_map('tb3_world'))
    goals = sample_goals(free.buffer(-3 * res), 25, seed=2)
    counts, distances = [], []
    for k in (1, 2, 4):
        fine = np.repeat(np.repeat(grid, k, axis=0), k, axis=1)
        polygons = grid_to_polygons(fine, res / k, origin, max_map_vertices=5000)
        pmap = PolygonMap.from_rings(polygons.boundary, polygons.obstacles)
        metric = GeodesicMetric.build(pmap)
        counts.append(pmap.num_vertices)
        distances.append(metric.distance_matrix(metric.point_set(goals)))
    assert max(counts) <= 1.5 * counts[0], counts
    for d in distances[1:]:
        assert np.abs(d - distances[0]).max() <= 0.05


@pytest.mark.parametrize('resolution, expected', [(0.025, 0.05), (0.05, 0.05), (0.1, 0.1),
                                                  (0.2, 0.2)])
def test_automatic_tolerance_is_one_cell_and_at_least_5_cm(resolution, expected):
    """The default (negative) tolerance is the larger of one cell and 0.05 m; it is reported."""
    grid = np.zeros((20, 20), dtype=np.int8)
    grid[np.tril_indices(20, -1)] = 100
    assert grid_to_polygons(grid, resolution).tolerance == pytest.approx(expected)
    assert grid_to_polygons(grid, resolution, simplify_tolerance=0.03).tolerance == 0.03


def test_zero_tolerance_keeps_the_staircase():
    """simplify_tolerance 0 keeps every corner of a diagonal staircase; the default removes it."""
    grid = np.zeros((20, 20), dtype=np.int8)
    grid[np.tril_indices(20, -1)] = 100  # free above the diagonal: a 19-step staircase
    staircase = grid_to_polygons(grid, 0.05, simplify_tolerance=0.0)
    simplified = grid_to_polygons(grid, 0.05)
    assert staircase.num_vertices == 4 + 2 * 19  # the 4 outer corners and 2 per step
    assert simplified.num_vertices == 4


@pytest.mark.parametrize('keyword, value, match', [
    ('simplify_tolerance', float('nan'), 'simplify_tolerance must be a finite number'),
    ('min_obstacle_area', -1.0, 'min_obstacle_area must be >= 0'),
    ('free_threshold', 101, r'free_threshold must be in \[0, 100\]'),
])
def test_bad_conversion_parameters_are_rejected(keyword, value, match):
    """Out-of-range conversion parameters raise InvalidMapError naming the parameter."""
    with pytest.raises(InvalidMapError, match=match):
        grid_to_polygons(np.zeros((4, 4)), 0.1, **{keyword: value})


def test_grids_over_the_cell_limit_are_refused(monkeypatch):
    """A grid with more than MAX_GRID_CELLS cells is refused before any work."""
    from tsp_mds_planner.io import occupancy_grid

    monkeypatch.setattr(occupancy_grid, 'MAX_GRID_CELLS', 99)
    with pytest.raises(InvalidMapError, match='10x10: more than 99 cells'):
        grid_to_polygons(np.zeros((10, 10)), 0.1)


def test_noisy_grid_is_rejected_early_by_its_obstacle_count():
    """A 4000x4000 grid with 2 % speckle is rejected by the vertex bound, naming the remedy."""
    rng = np.random.default_rng(11)
    grid = np.where(rng.random((4000, 4000)) < 0.02, 100, 0).astype(np.int8)
    with pytest.raises(InvalidMapError, match=r'obstacles need at least \d+ vertices, more than '
                                              r'max_map_vertices=5000 \(min_obstacle_area=0'):
        grid_to_polygons(grid, 0.05, max_map_vertices=5000)
    polygons = grid_to_polygons(grid, 0.05, max_map_vertices=5000, min_obstacle_area=0.03)
    assert polygons.obstacles == () and polygons.dropped_obstacles > 250_000


def test_conversion_can_be_cancelled_at_every_poll():
    """Whichever poll first sees cancelled() true, the conversion raises PrecomputeCancelled."""
    grid = np.zeros((3000, 1500), dtype=np.int8)  # tall: the tracer runs in several bands
    grid[::50, ::40] = 100
    calls = []

    def count() -> bool:
        calls.append(1)
        return False

    grid_to_polygons(grid, 0.05, cancelled=count)
    polls = len(calls)
    assert polls >= 8
    for stop_at in (1, polls // 2, polls):
        seen = []

        def cancelled(stop_at=stop_at, seen=seen) -> bool:
            seen.append(1)
            return len(seen) >= stop_at

        with pytest.raises(PrecomputeCancelled):
            grid_to_polygons(grid, 0.05, cancelled=cancelled)
        assert len(seen) == stop_at


@pytest.mark.parametrize('resolution, origin, message', [
    (1e30, (0.0, 0.0, 0.0), r'occupancy grid 10x10 at 1e\+30 m: point 1 \(1e\+31, 0\) is out of '
                            r'range: \|x\|, \|y\| must be at most 1e\+09 m'),
    (1e-30, (0.0, 0.0, 0.0), r'occupancy grid 10x10 at 1e-30 m: the map is 1e-29 m across, '
                             r'less than 0.001 m'),
    (0.05, (2e9, 0.0, 0.0), r'occupancy grid 10x10 at 0.05 m: point 0 \(2e\+09, 0\) is out of'),
    (0.05, (1e8, 0.0, 0.0), r'the map is 0.5 m across but reaches 1e\+08 m from the origin'),
])
def test_grid_limits_are_the_rings_limits(resolution, origin, message):
    """
    A grid whose corners break the coordinate limits is refused before conversion.

    The limits are those of every map source (magnitude, extent); the error names the grid and the
    limit.
    """
    with pytest.raises(InvalidMapError, match=message):
        grid_to_polygons(np.zeros((10, 10), dtype=np.int8), resolution, origin)
