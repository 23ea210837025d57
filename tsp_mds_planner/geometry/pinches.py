"""
Free-space rings that touch or nearly touch are pulled apart.

The visibility predicates (:mod:`.visibility`) give every map vertex one cone of blocked
directions and count points within a tolerance of a vertex or an edge as lying on it. A point
where two rings meet has two cones: two free-space components touching at a corner (which the
inflation of a cell-aligned grid makes whenever a passage is exactly ``2 r`` wide), two holes
touching, or a spike a hair away from its own ring. Seen from there, with one of the cones, no
segment is free, and the geodesic distances inside the component became infinite
(``ubremen.yaml`` at ``robot_radius`` 0.2). The free space the metric gets therefore has none:

* consecutive vertices closer than :data:`FEATURE_TOLERANCE` of the map's size are merged;
* wherever a vertex lies within that tolerance of an edge it does not belong to (a *pinch*), a
  square of half-side :data:`PINCH_CUT` of the map's size around it is removed from the free
  space, which closes the zero-width passage there and separates the rings by at least the
  square's size; slivers that this cuts off (area at most ``SLIVER_AREA`` of the squared size)
  are dropped.

Both are far below anything a robot can use (1e-8 and 1e-6 of a 100 m map are 1 um and
0.1 mm) and far above the predicates' tolerances (1e-9 of the map's size for points on the
boundary, 1e-10 for angles).
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient

from .rings import polygon_parts
from ..errors import InvalidMapError

#: Smallest distance (relative to the map's size) between a vertex and an edge of the free
#: space it does not belong to, and smallest edge length.
FEATURE_TOLERANCE = 1e-8
#: Half-side (relative to the map's size) of the square removed around a pinch.
PINCH_CUT = 1e-6
#: Parts of the free space with a smaller area (relative to the squared map size) are slivers.
SLIVER_AREA = 1e-12
#: Rounds of cutting before a map is refused (one has always sufficed on real and random maps;
#: a cut can only make a new pinch where two rings approach at a hair's angle).
MAX_ROUNDS = 4


def _rings(parts: list[Polygon]) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of every ring of ``parts`` and the index of each vertex's successor."""
    rings = [np.asarray(r.coords)[:-1] for p in parts for r in (p.exterior, *p.interiors)]
    sizes = np.array([len(r) for r in rings])
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    ring_of = np.repeat(np.arange(len(rings)), sizes)
    local = np.arange(sizes.sum()) - first[ring_of]
    return np.concatenate(rings), first[ring_of] + (local + 1) % sizes[ring_of]


def pinch_points(parts: list[Polygon], tolerance: float) -> np.ndarray:
    """
    (k, 2) vertices of ``parts`` lying within ``tolerance`` of an edge they are not an end of.

    The edge may be on any ring of any part; each vertex once.
    """
    if not parts:
        return np.zeros((0, 2))
    vertices, nxt = _rings(parts)
    edges = shapely.linestrings(np.stack([vertices, vertices[nxt]], axis=1))
    p, e = shapely.STRtree(edges).query(shapely.points(vertices), predicate='dwithin',
                                        distance=tolerance)
    near = p[(e != p) & (nxt[e] != p)]
    return vertices[np.unique(near)]


def _merged_ring(coords: np.ndarray, tolerance: float) -> np.ndarray:
    """
    Return an unclosed ring (from closed ``coords``) without too close successive vertices.

    A vertex closer than ``tolerance`` to the previous one kept is dropped.
    """
    kept = [coords[0]]
    for point in coords[1:-1]:
        if np.linalg.norm(point - kept[-1]) >= tolerance:
            kept.append(point)
    while len(kept) > 1 and np.linalg.norm(kept[-1] - kept[0]) < tolerance:
        kept.pop()
    return np.array(kept)


def _clean(geom, tolerance: float, sliver: float) -> list[Polygon]:
    """
    Polygonal parts of ``geom`` without too close successive vertices and without slivers.

    No vertex closer than ``tolerance`` to its predecessor.
    """
    out = []
    for poly in polygon_parts(geom):
        if poly.area <= sliver:
            continue
        rings = [np.asarray(r.coords) for r in (poly.exterior, *poly.interiors)]
        if all(np.min(np.linalg.norm(np.diff(r, axis=0), axis=1)) >= tolerance
               for r in rings):
            out.append(poly)
            continue
        shell, *holes = (_merged_ring(r, tolerance) for r in rings)
        if len(shell) < 3:
            continue
        poly = Polygon(shell, [h for h in holes if len(h) >= 3])
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
        out.extend(p for p in polygon_parts(poly) if p.area > sliver)
    return out


def separate_pinches(parts: list[Polygon], scale: float) -> list[Polygon]:
    """
    Return the free space of ``parts`` without pinches and short edges (see the module docstring).

    Returns the parts oriented with the free space on the left of every ring.

    Raises
    ------
    InvalidMapError
        If pinches remain after :data:`MAX_ROUNDS` rounds of cutting.

    """
    tolerance = FEATURE_TOLERANCE * scale
    sliver = SLIVER_AREA * scale**2
    cut = PINCH_CUT * scale
    parts = _clean(MultiPolygon(parts) if len(parts) > 1 else parts[0], tolerance, sliver) \
        if parts else []
    for _ in range(MAX_ROUNDS):
        pinches = pinch_points(parts, tolerance)
        if not len(pinches):
            return [orient(p, 1.0) for p in parts]
        squares = shapely.box(pinches[:, 0] - cut, pinches[:, 1] - cut,
                              pinches[:, 0] + cut, pinches[:, 1] + cut)
        cuts = shapely.union_all(squares)
        shapely.prepare(cuts)
        touched = shapely.intersects(cuts, np.array(parts, dtype=object))
        parts = [q for part, hit in zip(parts, touched)
                 for q in (_clean(part.difference(cuts), tolerance, sliver) if hit else [part])]
    at = pinch_points(parts, tolerance)[0]
    raise InvalidMapError(f'free-space rings touch near ({at[0]:.9g}, {at[1]:.9g}) and could '
                          f'not be separated')
