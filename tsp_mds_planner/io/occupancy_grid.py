"""Occupancy grids (as map_server and slam_toolbox publish them) to polygonal domains and back.

ROS-free: a grid is a ``(height, width)`` integer array in ``nav_msgs/msg/OccupancyGrid`` order
(row 0 at the origin, values 0..100 occupancy, -1 unknown), a cell size and an origin pose
``(x, y, yaw)`` of the corner of cell (0, 0).

:func:`grid_to_polygons` turns the free cells (``0 <= value <= free_threshold``; unknown counts
as obstacle) into a boundary ring and obstacle rings: every run of free cells in a row becomes a
box, the boxes are merged with :func:`shapely.union_all`, the component with the most free area
is kept, holes (obstacles) smaller than ``min_obstacle_area`` are filled, and the rings are
simplified (Douglas-Peucker, topology preserving) with a tolerance of about one cell, which
turns the staircase outlines into a few long edges. :func:`rasterize` renders a polygonal free
space into a grid (cell centres inside the free space are free), for tests and for publishing a
polygon map as an ``OccupancyGrid``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from ..errors import InvalidMapError

#: ``OccupancyGrid`` value of an unknown cell.
UNKNOWN = -1
#: Default largest occupancy value still treated as free (map_server publishes 0, 100 and -1).
DEFAULT_FREE_THRESHOLD = 25


@dataclass(frozen=True, eq=False)
class GridPolygons:
    """The polygonal domain extracted from an occupancy grid.

    Attributes
    ----------
    boundary:
        (k, 2) outer ring of the kept free-space component (unclosed, counter-clockwise).
    obstacles:
        Obstacle rings (unclosed): the holes of the kept component that were not dropped.
    num_vertices:
        Vertices of all rings after simplification.
    raw_vertices:
        Vertices of the kept component's rings before simplification (the staircase outline).
    free_cells:
        Number of free cells in the grid.
    dropped_obstacles:
        Holes filled because their area was below ``min_obstacle_area``.
    dropped_components:
        Free-space components discarded because another one held more free area.
    """

    boundary: np.ndarray
    obstacles: tuple[np.ndarray, ...]
    num_vertices: int
    raw_vertices: int
    free_cells: int
    dropped_obstacles: int
    dropped_components: int

    def summary(self) -> str:
        """One line describing the conversion (for the node's log)."""
        return (f'{self.num_vertices} vertices after simplification ({self.raw_vertices} '
                f'before), {len(self.obstacles)} obstacles, {self.free_cells} free cells; '
                f'dropped {self.dropped_obstacles} obstacles below min_obstacle_area and '
                f'{self.dropped_components} smaller free components')


def _check_grid(grid, resolution: float) -> np.ndarray:
    try:
        cells = np.asarray(grid)
    except (TypeError, ValueError):
        raise InvalidMapError('occupancy grid: data is not an array of numbers') from None
    if cells.ndim != 2 or cells.shape[0] == 0 or cells.shape[1] == 0:
        raise InvalidMapError(f'occupancy grid: expected a non-empty (height, width) array, '
                              f'got shape {cells.shape}')
    if not np.issubdtype(cells.dtype, np.number):
        raise InvalidMapError('occupancy grid: data is not an array of numbers')
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution)
            and resolution > 0):
        raise InvalidMapError(f'occupancy grid: resolution must be a finite number > 0, '
                              f'got {resolution!r}')
    return cells


def _free_boxes(free: np.ndarray, resolution: float) -> list[Polygon]:
    """One box per maximal run of free cells in a row, in grid-frame metres."""
    height, width = free.shape
    padded = np.zeros((height, width + 2), dtype=np.int8)
    padded[:, 1:-1] = free
    step = np.diff(padded, axis=1)
    rows, starts = np.nonzero(step == 1)
    _, ends = np.nonzero(step == -1)  # same row-major order as the starts
    return list(shapely.box(starts * resolution, rows * resolution, ends * resolution,
                            (rows + 1) * resolution))


def _polygon_parts(geom: BaseGeometry) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    return [p for g in getattr(geom, 'geoms', []) for p in _polygon_parts(g)]


def _to_world(ring: np.ndarray, origin: Sequence[float]) -> np.ndarray:
    x0, y0, yaw = (float(v) for v in origin)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.column_stack([x0 + c * ring[:, 0] - s * ring[:, 1],
                            y0 + s * ring[:, 0] + c * ring[:, 1]])


def grid_to_polygons(grid, resolution: float, origin: Sequence[float] = (0.0, 0.0, 0.0), *,
                     free_threshold: int = DEFAULT_FREE_THRESHOLD,
                     min_obstacle_area: float = 0.0,
                     tolerance: float | None = None) -> GridPolygons:
    """Extract the polygonal free space of an occupancy grid.

    Parameters
    ----------
    grid:
        (height, width) occupancy values, row 0 at the origin (``OccupancyGrid.data`` reshaped);
        cells with ``0 <= value <= free_threshold`` are free, everything else (occupied, unknown
        = -1) is an obstacle.
    resolution:
        Cell size (m).
    origin:
        ``(x, y, yaw)`` of the outer corner of cell (0, 0) in the map frame.
    free_threshold:
        Largest occupancy value (0..100) that is free.
    min_obstacle_area:
        Holes of the free space with a smaller area (m^2) are filled (specks of noise).
    tolerance:
        Simplification tolerance (m); default one cell (``resolution``), 0 keeps the staircase.

    Raises
    ------
    InvalidMapError
        For a malformed grid or one without free cells.
    """
    cells = _check_grid(grid, resolution)
    if not 0 <= free_threshold <= 100:
        raise InvalidMapError(f'free_threshold must be in [0, 100], got {free_threshold}')
    if not (math.isfinite(min_obstacle_area) and min_obstacle_area >= 0):
        raise InvalidMapError(f'min_obstacle_area must be >= 0, got {min_obstacle_area}')
    if len(origin) != 3 or not all(math.isfinite(float(v)) for v in origin):
        raise InvalidMapError(f'occupancy grid: origin must be finite (x, y, yaw), got {origin}')
    tol = float(resolution) if tolerance is None else float(tolerance)
    free = (cells >= 0) & (cells <= free_threshold)
    free_cells = int(free.sum())
    if free_cells == 0:
        raise InvalidMapError(f'occupancy grid {cells.shape[1]}x{cells.shape[0]}: no free '
                              f'cells (values 0..{free_threshold})')

    parts = _polygon_parts(shapely.union_all(_free_boxes(free, float(resolution))))
    dropped_components = len(parts) - 1
    kept = max(parts, key=lambda p: p.area)
    holes = [h for h in kept.interiors if Polygon(h).area >= min_obstacle_area]
    dropped_holes = len(kept.interiors) - len(holes)
    # Tolerance 0 only removes collinear points: each ring then starts at a real corner (the
    # simplifier keeps a ring's first point and could cut a corner next to a mid-edge start).
    raw = Polygon(kept.exterior, holes).simplify(0.0, preserve_topology=True)
    raw_vertices = len(raw.exterior.coords) - 1 + sum(len(h.coords) - 1 for h in raw.interiors)
    poly = raw.simplify(tol, preserve_topology=True) if tol > 0 else raw
    if not poly.is_valid:  # the topology-preserving simplifier should not get here
        poly = max(_polygon_parts(shapely.make_valid(poly)), key=lambda p: p.area)
    poly = orient(poly, 1.0)

    boundary = _to_world(np.asarray(poly.exterior.coords)[:-1], origin)
    obstacles = tuple(_to_world(np.asarray(h.coords)[:-1], origin) for h in poly.interiors)
    count = len(boundary) + sum(len(o) for o in obstacles)
    return GridPolygons(boundary=boundary, obstacles=obstacles, num_vertices=count,
                        raw_vertices=raw_vertices, free_cells=free_cells,
                        dropped_obstacles=dropped_holes, dropped_components=dropped_components)


def rasterize(free_space: BaseGeometry, resolution: float, *, margin: int = 1,
              occupied: int = 100) -> tuple[np.ndarray, tuple[float, float, float]]:
    """Render a free-space geometry into an occupancy grid.

    A cell is free (0) when its centre lies inside ``free_space``, else ``occupied``. The grid
    covers the geometry's bounding box plus ``margin`` occupied cells on each side. Returns
    ``(grid, origin)`` with ``grid`` (height, width) int8 and ``origin = (x, y, 0.0)``.
    """
    if not resolution > 0:
        raise ValueError(f'resolution must be > 0, got {resolution}')
    x0, y0, x1, y1 = free_space.bounds
    ox, oy = x0 - margin * resolution, y0 - margin * resolution
    width = int(math.ceil((x1 - ox) / resolution)) + margin
    height = int(math.ceil((y1 - oy) / resolution)) + margin
    cx = ox + (np.arange(width) + 0.5) * resolution
    cy = oy + (np.arange(height) + 0.5) * resolution
    xx, yy = np.meshgrid(cx, cy)
    shapely.prepare(free_space)
    inside = shapely.contains_xy(free_space, xx, yy)
    grid = np.where(inside, 0, occupied).astype(np.int8)
    return grid, (float(ox), float(oy), 0.0)
