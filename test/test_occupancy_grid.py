"""Occupancy grid -> polygonal domain: CTU maps rendered to grids keep their geodesics."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from tsp_mds_planner import GeodesicMetric, InvalidMapError, load_map, PolygonMap
from tsp_mds_planner.io.occupancy_grid import grid_to_polygons, rasterize, UNKNOWN
from tsp_mds_planner.tools.synthetic_maps import sample_goals

from conftest import ctu_map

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
