"""
Magnitude and extent limits of map coordinates: one rule for every map source.

Rings (from a map file, a ``PolygonStamped`` or the Python API) are checked by
:meth:`~tsp_mds_planner.geometry.polygon_map.PolygonMap.from_rings`, occupancy grids (a map_server
image or an ``OccupancyGrid``) by :func:`~tsp_mds_planner.io.occupancy_grid.grid_to_polygons`
through the corners of the grid, so a 1e30 m square and a grid of resolution 1e30 get the same
:class:`~tsp_mds_planner.errors.InvalidMapError`. The geometry works in double precision with
tolerances relative to the map's size; these limits keep every map where those tolerances are
far above the rounding error of its coordinates.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidMapError

#: Largest coordinate magnitude accepted (m). Far beyond any map, and small enough that squares
#: and cross products of differences stay finite and exact enough in double precision.
MAX_ABS_COORDINATE = 1e9
#: Smallest map accepted (m, the larger side of the boundary's bounding box): the geometry's
#: tolerances are relative, but nothing smaller than a millimetre is a map a robot drives in.
MIN_MAP_EXTENT = 1e-3
#: Largest distance of a map from the origin, relative to its extent: beyond it the rounding
#: of the coordinates (2.2e-16 of their magnitude) reaches 1e-10 of the map's size, where the
#: visibility predicates' tolerances lie.
MAX_OFFSET_PER_EXTENT = 1e6


def check_coordinates(points: np.ndarray, what: str) -> None:
    """
    Refuse finite coordinates beyond :data:`MAX_ABS_COORDINATE` (``what`` names the ring).

    Raises
    ------
    InvalidMapError
        Naming the first point out of range.

    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    with np.errstate(invalid='ignore'):
        huge = np.abs(pts) > MAX_ABS_COORDINATE
    if huge.any():
        i = int(np.flatnonzero(huge.any(axis=1))[0])
        raise InvalidMapError(
            f'{what}: point {i} ({pts[i, 0]:g}, {pts[i, 1]:g}) is out of range: |x|, |y| must be '
            f'at most {MAX_ABS_COORDINATE:g} m')


def check_extent(points: np.ndarray, what: str) -> None:
    """
    Refuse a map (given by points spanning it) that is too small or too far from the origin.

    That is smaller than :data:`MIN_MAP_EXTENT` or farther from the origin than
    :data:`MAX_OFFSET_PER_EXTENT` times its extent.

    Raises
    ------
    InvalidMapError
        Naming the extent and, for the second rule, the distance from the origin.

    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    check_coordinates(pts, what)
    extent = float(np.ptp(pts, axis=0).max())
    if extent < MIN_MAP_EXTENT:
        raise InvalidMapError(f'{what}: the map is {extent:g} m across, less than '
                              f'{MIN_MAP_EXTENT:g} m')
    offset = float(np.abs(pts).max())
    if offset > MAX_OFFSET_PER_EXTENT * extent:
        raise InvalidMapError(
            f'{what}: the map is {extent:g} m across but reaches {offset:g} m from the origin, '
            f'more than {MAX_OFFSET_PER_EXTENT:g} times its size (beyond the precision of the '
            f'geometry): move its origin closer')
