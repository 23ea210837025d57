"""Small ring and polygon helpers shared by the map readers, the messages and the map model."""

from __future__ import annotations

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry


def open_ring(points) -> np.ndarray:
    """
    Return a ring as given, without a last point that repeats the first (closing point).

    The result is a view of the input array when the input is already an array.
    """
    ring = np.asarray(points)
    if len(ring) >= 2 and np.array_equal(ring[0], ring[-1]):
        return ring[:-1]
    return ring


def polygon_parts(geom: BaseGeometry) -> list[Polygon]:
    """Return the polygonal parts of a shapely geometry, dropping points and lines."""
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    return [p for part in getattr(geom, 'geoms', []) for p in polygon_parts(part)]


def exterior(poly: Polygon) -> np.ndarray:
    """Return the exterior ring of a polygon as an open (k, 2) array."""
    return np.asarray(poly.exterior.coords)[:-1]


def interiors(poly: Polygon) -> list[np.ndarray]:
    """Return the holes of a polygon as open (k, 2) arrays."""
    return [np.asarray(h.coords)[:-1] for h in poly.interiors]
