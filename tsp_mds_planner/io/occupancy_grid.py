"""
Occupancy grids (as map_server and slam_toolbox publish them) to polygonal domains and back.

ROS-free: a grid is a ``(height, width)`` integer array in ``nav_msgs/msg/OccupancyGrid`` order
(row 0 at the origin, values 0..100 occupancy, -1 unknown), a cell size and an origin pose
``(x, y, yaw)`` of the corner of cell (0, 0).

:func:`grid_to_polygons` turns the free cells (``0 <= value <= free_threshold``; unknown counts
as obstacle) into a boundary ring and obstacle rings:

1. Free cells that touch only at a corner (a 2x2 checkerboard) are resolved by marking one of
   them occupied, so no two rings of the result share a point.
2. The 4-connected free component with the most cells is kept (the others are counted).
3. Obstacles (holes of the kept component) smaller than ``min_obstacle_area`` are filled. If the
   remaining obstacles alone would need more than ``max_map_vertices`` vertices, the grid is
   rejected here, before any polygon is built.
4. The cell-edge outlines are traced (a numba kernel, row band by row band) into staircase rings
   whose vertices are the corners, and simplified (Douglas-Peucker, topology preserving) with a
   tolerance in metres, which turns the staircases into a few long edges.

:func:`rasterize` renders a polygonal free space into a grid (cell centres inside the free space
are free), for tests and for publishing a polygon map as an ``OccupancyGrid``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable, NamedTuple, Sequence

import numba as nb
import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from ..errors import InvalidMapError, PrecomputeCancelled
from ..geometry.limits import check_extent
from ..geometry.rings import polygon_parts
from ..params import GridParams

__all__ = [
    'DEFAULT_FREE_THRESHOLD',
    'DEFAULT_SIMPLIFY_TOLERANCE',
    'GridPolygons',
    'MAX_GRID_CELLS',
    'UNKNOWN',
    'grid_to_polygons',
    'outline_tolerance',
    'rasterize',
]

#: ``OccupancyGrid`` value of an unknown cell.
UNKNOWN = -1
#: Default largest occupancy value still treated as free (map_server publishes 0, 100 and -1).
DEFAULT_FREE_THRESHOLD = GridParams.free_threshold
#: Default outline simplification tolerance (m); negative: automatic (see
#: :func:`outline_tolerance`). Douglas-Peucker moves no outline point farther than the
#: tolerance, so geodesics between goals stay within about this distance of the grid's.
DEFAULT_SIMPLIFY_TOLERANCE = GridParams.simplify_tolerance
#: The automatic tolerance is one cell, but at least this (m): one cell removes the staircases
#: of a grid, and below 5 cm nothing a robot can use is lost by simplifying (at 0.025 m cells
#: the staircases of two cells go too).
AUTO_SIMPLIFY_MIN = 0.05
#: Largest grid accepted (cells): 8192 x 8192. The conversion holds a few arrays of this size
#: (component parents and sizes are int32), so this bounds its memory to about 1.5 GB.
MAX_GRID_CELLS = 8192 * 8192
#: Vertices every ring keeps after topology-preserving simplification (a triangle), used for the
#: early lower bound on the vertex count.
_MIN_RING_VERTICES = 3
#: Cells (or vertex-grid points) a kernel visits between two polls of ``cancelled``: about
#: 0.05 s of kernel time, well inside the 0.3 s budget.
_CHUNK_CELLS = 4_000_000

# Directions of a cell edge in the tracer (index into _STEP_X/_STEP_Y), -1 = no edge.
_NO_EDGE = -1
_STEP_X = np.array([1, 0, -1, 0], dtype=np.int64)   # +x, +y, -x, -y
_STEP_Y = np.array([0, 1, 0, -1], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class GridPolygons:
    """
    The polygonal domain extracted from an occupancy grid.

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
    tolerance:
        The simplification tolerance applied (m, see :func:`outline_tolerance`).

    """

    boundary: np.ndarray
    obstacles: tuple[np.ndarray, ...]
    num_vertices: int
    raw_vertices: int
    free_cells: int
    dropped_obstacles: int
    dropped_components: int
    tolerance: float = 0.0

    def summary(self) -> str:
        """One line describing the conversion (for the node's log)."""
        return (f'{self.num_vertices} vertices after simplification by {self.tolerance:g} m '
                f'({self.raw_vertices} before), {len(self.obstacles)} obstacles, '
                f'{self.free_cells} free cells; '
                f'dropped {self.dropped_obstacles} obstacles below min_obstacle_area and '
                f'{self.dropped_components} smaller free components')


class _TraceState(NamedTuple):
    """Arrays the outline tracer reads and fills, kept between row bands."""

    inside: np.ndarray    # (h + 2, w + 2) uint8: 1 = kept free space, with an outside frame
    visited: np.ndarray   # (h + 3, w + 3) uint8: vertex already on a traced ring
    xy: np.ndarray        # (capacity, 2) int64: ring corners in padded cell units
    ring_end: np.ndarray  # (capacity,) int64: end index (exclusive) of ring r in xy
    cursor: np.ndarray    # (2,) int64: corners written, rings written


@nb.njit(cache=True, nogil=True)
def _resolve_pinches(free: np.ndarray) -> int:
    """
    Mark occupied one free cell of each 2x2 checkerboard until none is left.

    Two free cells touching only at a corner would give rings that share a point; filling one of
    them keeps every ring simple and the rings pairwise disjoint. Returns the cells filled.
    """
    height, width = free.shape
    filled = 0
    stack = np.empty(0, dtype=np.int64)
    size = 0
    for r in range(height - 1):
        for c in range(width - 1):
            a, b = free[r, c], free[r, c + 1]
            lo, hi = free[r + 1, c], free[r + 1, c + 1]
            if not ((a and hi and not b and not lo) or (b and lo and not a and not hi)):
                continue
            # Fill, then re-check the windows around the filled cell (depth-first worklist).
            if size + 1 > stack.shape[0]:
                grown = np.empty(2 * stack.shape[0] + 64, dtype=np.int64)
                grown[:size] = stack[:size]
                stack = grown
            stack[size] = r * width + c
            size += 1
            while size > 0:
                size -= 1
                wr, wc = stack[size] // width, stack[size] % width
                a, b = free[wr, wc], free[wr, wc + 1]
                lo, hi = free[wr + 1, wc], free[wr + 1, wc + 1]
                if a and hi and not b and not lo:
                    fr, fc = wr, wc
                elif b and lo and not a and not hi:
                    fr, fc = wr, wc + 1
                else:
                    continue
                free[fr, fc] = 0
                filled += 1
                for nr in range(max(fr - 1, 0), min(fr, height - 2) + 1):
                    for nc in range(max(fc - 1, 0), min(fc, width - 2) + 1):
                        if size + 1 > stack.shape[0]:
                            grown = np.empty(2 * stack.shape[0] + 64, dtype=np.int64)
                            grown[:size] = stack[:size]
                            stack = grown
                        stack[size] = nr * width + nc
                        size += 1
    return filled


class _Components(NamedTuple):
    """Union-find over the cells of a mask (4-connected), filled row band by row band."""

    mask: np.ndarray    # (h, w) uint8: the cells to group
    parent: np.ndarray  # (h * w,) int32: parent cell, the cell itself at a root, -1 off the mask
    size: np.ndarray    # (h * w,) int32: cells of the component, at its root (after counting)


@nb.njit(cache=True, nogil=True)
def _find(parent: np.ndarray, i: int) -> int:
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        parent[i], i = root, parent[i]
    return root


@nb.njit(cache=True, nogil=True)
def _union_band(state: _Components, row_start: int, row_stop: int) -> None:
    """
    Join every mask cell of rows [row_start, row_stop) with its left and lower neighbours.

    The smaller cell index becomes the root, so roots (and hence results) are deterministic.
    """
    mask, parent, _ = state
    width = mask.shape[1]
    for r in range(row_start, row_stop):
        for c in range(width):
            i = r * width + c
            if not mask[r, c]:
                parent[i] = -1
                continue
            parent[i] = i
            for j in (i - 1 if c > 0 else -1, i - width if r > 0 else -1):
                if j >= 0 and parent[j] >= 0:
                    a, b = _find(parent, i), _find(parent, j)
                    if a != b:
                        parent[max(a, b)] = min(a, b)


@nb.njit(cache=True, nogil=True)
def _count_band(state: _Components, start: int, stop: int) -> None:
    """Point cells [start, stop) straight at their root and count them there."""
    _, parent, size = state
    for i in range(start, stop):
        if parent[i] >= 0:
            root = _find(parent, i)
            parent[i] = root
            size[root] += 1


@nb.njit(cache=True, nogil=True)
def _select_band(parent: np.ndarray, chosen: np.ndarray, out: np.ndarray, start: int,
                 stop: int) -> None:
    """Set ``out[i] = 1`` for the cells [start, stop) whose root is chosen (flat arrays)."""
    for i in range(start, stop):
        root = parent[i]
        if root >= 0 and chosen[root]:
            out[i] = 1


@nb.njit(cache=True, nogil=True)
def _mark_small_band(size: np.ndarray, cell_area: float, min_area: float, small: np.ndarray,
                     start: int, stop: int) -> tuple[int, int]:
    """Mark the roots in [start, stop) of components below ``min_area``; count roots, small."""
    roots = marked = 0
    for i in range(start, stop):
        if size[i] > 0:
            roots += 1
            if size[i] * cell_area < min_area:
                small[i] = 1
                marked += 1
    return roots, marked


@nb.njit(cache=True, nogil=True)
def _count_corners_band(inside: np.ndarray, row_start: int, row_stop: int) -> int:
    """Vertex-grid points in rows [row_start, row_stop) with inside and outside cells around."""
    count = 0
    for i in range(max(row_start, 1), row_stop):
        for j in range(1, inside.shape[1]):
            around = inside[i - 1, j - 1] + inside[i - 1, j] + inside[i, j - 1] + inside[i, j]
            if 0 < around < 4:
                count += 1
    return count


def _components(mask: np.ndarray, poll: Callable[[], None]) -> _Components:
    """4-connected components of a uint8 mask: each cell points at its root, sizes at roots."""
    height, width = mask.shape
    state = _Components(mask=mask, parent=np.empty(mask.size, np.int32),
                        size=np.zeros(mask.size, np.int32))
    band = max(1, _CHUNK_CELLS // max(width, 1))
    for row in range(0, height, band):
        poll()
        _union_band(state, row, min(row + band, height))
    for start in range(0, mask.size, _CHUNK_CELLS):
        poll()
        _count_band(state, start, min(start + _CHUNK_CELLS, mask.size))
    return state


def _select(state: _Components, chosen: np.ndarray, out: np.ndarray,
            poll: Callable[[], None]) -> None:
    """Mark in ``out`` (a mask of the same shape) the cells whose root is ``chosen``."""
    flat = out.reshape(-1)
    for start in range(0, flat.size, _CHUNK_CELLS):
        poll()
        _select_band(state.parent, chosen, flat, start, min(start + _CHUNK_CELLS, flat.size))


@nb.njit(cache=True, nogil=True, inline='always')
def _out_edge(inside: np.ndarray, i: int, j: int) -> int:
    """Direction of the boundary edge leaving vertex (x=j, y=i) with the inside on its left."""
    bl, br = inside[i - 1, j - 1], inside[i - 1, j]
    tl, tr = inside[i, j - 1], inside[i, j]
    if tr and not br:
        return 0
    if tl and not tr:
        return 1
    if bl and not tl:
        return 2
    if br and not bl:
        return 3
    return _NO_EDGE


@nb.njit(cache=True, nogil=True)
def _trace_band(state: _TraceState, row_start: int, row_stop: int) -> None:
    """
    Trace every ring whose lowest-leftmost vertex lies in vertex rows [row_start, row_stop).

    Vertices are scanned row by row, so the first unvisited vertex of a ring is its
    lowest-leftmost one, always a corner. Only corners (direction changes) are written.
    """
    inside, visited, xy, ring_end, cursor = state
    width = inside.shape[1]
    for i in range(max(row_start, 1), row_stop):
        for j in range(1, width):
            if visited[i, j]:
                continue
            d = _out_edge(inside, i, j)
            if d == _NO_EDGE:
                continue
            n = cursor[0]
            x, y = j, i
            previous = -2  # the start vertex is a corner
            while not visited[y, x]:
                visited[y, x] = 1
                d = _out_edge(inside, y, x)
                if d != previous:
                    xy[n, 0] = x
                    xy[n, 1] = y
                    n += 1
                    previous = d
                x += _STEP_X[d]
                y += _STEP_Y[d]
            ring_end[cursor[1]] = n
            cursor[0] = n
            cursor[1] += 1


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
    if cells.size > MAX_GRID_CELLS:
        raise InvalidMapError(f'occupancy grid {cells.shape[1]}x{cells.shape[0]}: more than '
                              f'{MAX_GRID_CELLS} cells')
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution)
            and resolution > 0):
        raise InvalidMapError(f'occupancy grid: resolution must be a finite number > 0, '
                              f'got {resolution!r}')
    return cells


def outline_tolerance(simplify_tolerance: float, resolution: float) -> float:
    """
    Return the simplification tolerance applied (m).

    ``simplify_tolerance``, or when it is negative (automatic, the default) the larger of one cell
    and :data:`AUTO_SIMPLIFY_MIN`.
    """
    if simplify_tolerance < 0:
        return max(float(resolution), AUTO_SIMPLIFY_MIN)
    return float(simplify_tolerance)


def _to_world(ring: np.ndarray, resolution: float, origin: Sequence[float]) -> np.ndarray:
    x0, y0, yaw = (float(v) for v in origin)
    c, s = math.cos(yaw), math.sin(yaw)
    u, v = ring[:, 0] * resolution, ring[:, 1] * resolution
    return np.column_stack([x0 + c * u - s * v, y0 + s * u + c * v])


def _poller(cancelled: Callable[[], bool] | None) -> Callable[[], None]:
    def poll() -> None:
        if cancelled is not None and cancelled():
            raise PrecomputeCancelled('occupancy grid conversion cancelled')
    return poll


def _trace_rings(inside: np.ndarray, poll: Callable[[], None]) -> tuple[np.ndarray, np.ndarray]:
    """Corners (cell units) and ring ends of the outlines of ``inside`` (padded, pinch-free)."""
    height, width = inside.shape
    band = max(1, _CHUNK_CELLS // max(width, 1))
    capacity = 1  # corners are at most the points with inside and outside cells around
    for row in range(0, height, band):
        poll()
        capacity += _count_corners_band(inside, row, min(row + band, height))
    state = _TraceState(inside=inside, visited=np.zeros((height + 1, width + 1), np.uint8),
                        xy=np.empty((capacity, 2), np.int64),
                        ring_end=np.empty(capacity // 4 + 1, np.int64),
                        cursor=np.zeros(2, np.int64))
    for row in range(0, height, band):
        poll()
        _trace_band(state, row, min(row + band, height))
    return state.xy[:state.cursor[0]] - 1, state.ring_end[:state.cursor[1]].copy()


def _signed_areas(xy: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Shoelace areas of the rings ``xy[ends[k-1]:ends[k]]`` (counter-clockwise > 0)."""
    starts = np.concatenate([[0], ends[:-1]])
    nxt = np.arange(1, len(xy) + 1)
    nxt[ends - 1] = starts
    x, y = xy[:, 0].astype(np.float64), xy[:, 1].astype(np.float64)
    return 0.5 * np.add.reduceat(x * y[nxt] - x[nxt] * y, starts)


def grid_to_polygons(grid, resolution: float, origin: Sequence[float] = (0.0, 0.0, 0.0), *,
                     free_threshold: int = DEFAULT_FREE_THRESHOLD,
                     min_obstacle_area: float = 0.0,
                     simplify_tolerance: float = DEFAULT_SIMPLIFY_TOLERANCE,
                     max_map_vertices: int | None = None,
                     cancelled: Callable[[], bool] | None = None) -> GridPolygons:
    """
    Extract the polygonal free space of an occupancy grid.

    Parameters
    ----------
    grid:
        (height, width) occupancy values, row 0 at the origin (``OccupancyGrid.data`` reshaped);
        cells with ``0 <= value <= free_threshold`` are free, everything else (occupied, unknown
        = -1) is an obstacle. At most :data:`MAX_GRID_CELLS` cells.
    resolution:
        Cell size (m).
    origin:
        ``(x, y, yaw)`` of the outer corner of cell (0, 0) in the map frame.
    free_threshold:
        Largest occupancy value (0..100) that is free.
    min_obstacle_area:
        Holes of the free space with a smaller area (m^2) are filled (specks of noise).
    simplify_tolerance:
        Outline simplification tolerance (m; 0 keeps the staircase; negative, the default:
        the larger of one cell and :data:`AUTO_SIMPLIFY_MIN`, see :func:`outline_tolerance`):
        no outline point moves farther than this.
    max_map_vertices:
        If given, reject the grid as soon as its obstacles alone need more vertices than this
        (each ring keeps at least 3), before the polygons are built.
    cancelled:
        Polled between chunks of the conversion (each about 4 million cells, a few hundredths
        of a second); when it returns True the conversion stops with
        :class:`~tsp_mds_planner.errors.PrecomputeCancelled`. The final simplification is one
        GEOS call on the traced rings, short once ``max_map_vertices`` bounds the obstacles.

    Raises
    ------
    InvalidMapError
        For a malformed grid, one without free cells, or one over ``max_map_vertices``.

    """
    cells = _check_grid(grid, resolution)
    resolution = float(resolution)
    if not 0 <= free_threshold <= 100:
        raise InvalidMapError(f'free_threshold must be in [0, 100], got {free_threshold}')
    if not (math.isfinite(min_obstacle_area) and min_obstacle_area >= 0):
        raise InvalidMapError(f'min_obstacle_area must be >= 0, got {min_obstacle_area}')
    if not math.isfinite(simplify_tolerance):
        raise InvalidMapError(f'simplify_tolerance must be a finite number, got '
                              f'{simplify_tolerance}')
    if len(origin) != 3 or not all(math.isfinite(float(v)) for v in origin):
        raise InvalidMapError(f'occupancy grid: origin must be finite (x, y, yaw), got {origin}')
    height, width = cells.shape
    # The limits every map source gets (magnitude, extent), applied to the grid's corners.
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height]], dtype=np.float64)
    check_extent(_to_world(corners, resolution, origin),
                 f'occupancy grid {width}x{height} at {resolution:g} m')
    poll = _poller(cancelled)
    # An outside frame of obstacle cells: every ring then lies inside the padded array.
    free = np.zeros((height + 2, width + 2), dtype=np.uint8)
    free[1:-1, 1:-1] = (cells >= 0) & (cells <= free_threshold)
    free_cells = int(np.count_nonzero(free))
    if free_cells == 0:
        raise InvalidMapError(f'occupancy grid {width}x{height}: no free cells '
                              f'(values 0..{free_threshold})')
    poll()
    _resolve_pinches(free)
    poll()

    # The free space is connected through cell edges (4-connected), as the polygons are.
    parts = _components(free, poll)
    count = int(np.count_nonzero(parts.size))
    chosen = np.zeros(free.size, np.uint8)
    chosen[int(np.argmax(parts.size))] = 1
    inside = np.zeros_like(free)
    _select(parts, chosen, inside, poll)
    del parts, chosen

    # Holes = components of the rest that do not reach the outside frame (its root is cell 0).
    holes = _components(1 - inside, poll)
    holes.size[0] = 0
    small = np.zeros(free.size, np.uint8)
    hole_count = small_holes = 0
    for start in range(0, free.size, _CHUNK_CELLS):
        poll()
        roots, marked = _mark_small_band(holes.size, resolution ** 2, float(min_obstacle_area),
                                         small, start, min(start + _CHUNK_CELLS, free.size))
        hole_count += roots
        small_holes += marked
    kept_holes = hole_count - small_holes
    if max_map_vertices is not None:
        lower_bound = _MIN_RING_VERTICES * (kept_holes + 1)
        if lower_bound > max_map_vertices:
            cell_area = resolution ** 2
            raise InvalidMapError(
                f'occupancy grid {width}x{height}: {kept_holes} obstacles need at least '
                f'{lower_bound} vertices, more than max_map_vertices={max_map_vertices} '
                f'(min_obstacle_area={min_obstacle_area:g} m^2; one cell is {cell_area:g} m^2)')
    if small_holes:
        _select(holes, small, inside, poll)
    del holes, small
    poll()

    xy, ends = _trace_rings(inside, poll)
    del inside
    rings = np.split(xy, ends[:-1])
    shell_index = int(np.argmax(_signed_areas(xy, ends)))  # the only counter-clockwise ring
    poly = Polygon(rings[shell_index], rings[:shell_index] + rings[shell_index + 1:])
    poll()
    tolerance = outline_tolerance(simplify_tolerance, resolution)
    tolerance_cells = tolerance / resolution
    if tolerance_cells > 0:
        poly = poly.simplify(tolerance_cells, preserve_topology=True)
    if not poly.is_valid:  # the topology-preserving simplifier should not get here
        poly = max(polygon_parts(shapely.make_valid(poly)), key=lambda p: p.area)
    poly = orient(poly, 1.0)
    poll()

    # Every ring at once: (closed) coordinates in cell units to the world, split per ring.
    ring_geoms = np.array([poly.exterior, *poly.interiors], dtype=object)
    world = _to_world(shapely.get_coordinates(ring_geoms), resolution, origin)
    ends = np.cumsum(shapely.get_num_coordinates(ring_geoms))
    closed = np.split(world, ends[:-1])
    boundary = closed[0][:-1]
    obstacles = tuple(ring[:-1] for ring in closed[1:])
    vertices = len(boundary) + sum(len(o) for o in obstacles)
    return GridPolygons(boundary=boundary, obstacles=obstacles, num_vertices=vertices,
                        raw_vertices=len(xy), free_cells=free_cells,
                        dropped_obstacles=small_holes,
                        dropped_components=count - 1, tolerance=tolerance)


def rasterize(free_space: BaseGeometry, resolution: float, *, margin: int = 1,
              occupied: int = 100) -> tuple[np.ndarray, tuple[float, float, float]]:
    """
    Render a free-space geometry into an occupancy grid.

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
