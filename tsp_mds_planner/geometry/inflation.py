"""
Robot-radius inflation: the free space eroded by a disk, conservatively and tightly.

The eroded free space ``E_r`` is the set of free points at distance at least ``r`` from every
obstacle and from the boundary. :func:`erode_free_space` returns a polygon ``F`` with

    E_(r + MAX_EXCESS * r)  ⊆  F  ⊆  E_r

(up to floating-point rounding and a clean-up tolerance of ``1e-9 r``), relative to the
polygon it is given. It cuts away, from the free space, the union of

* a rectangle ``[-r, r]`` across every edge (the points whose nearest boundary point is inside
  that edge), and
* at every reflex corner of the free space (a convex corner of an obstacle, or a reflex corner of
  the boundary), a *fan*: the corner's sector of the disk of radius ``r``, its arc replaced by a
  polyline of segments tangent to the circle, each spanning at most :data:`FAN_STEP` of turn.

Every free point closer than ``r`` to the boundary has its nearest boundary point inside an edge
or at a reflex corner, so it lies in one of these pieces: nothing closer than ``r`` survives.
Edges are offset exactly; the only excess is where a tangent polyline leaves the circle, at
most ``r / cos(FAN_STEP / 2) - r``. A mitre join, by contrast, reaches up to ``mitre_limit * r``
from a sharp corner, and the staircase remnants of an occupancy-grid outline are full of sharp
corners: doors close and free goals fall outside. Shapely's round joins place their vertices on
the circle, so they cut *less* than the disk (by up to 17 % of ``r`` at two segments per quarter
circle) and are not conservative.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from .rings import polygon_parts
from ..errors import PrecomputeCancelled
from ..ordering.construction import hilbert_order

#: Largest turn spanned by one tangent segment of a corner's fan: two segments per quarter turn.
#: The excess grows with its square; halving it doubles the vertices of every corner sharper than
#: it (measured on occupancy-grid maps: an excess of 0.1 r costs 40 % more vertices than a mitre
#: join, 0.02 r costs 120 % more).
FAN_STEP = math.pi / 4
#: Largest distance beyond the radius that the inflation may remove, relative to the radius
#: (about 0.0824: every free point at least ``(1 + MAX_EXCESS) * r`` from all obstacles is kept).
MAX_EXCESS = 1.0 / math.cos(FAN_STEP / 2) - 1.0

# Turns below this (radians) get no fan: the sliver left between two nearly collinear edge
# rectangles is narrower than r * turn**2 / 8, far below any tolerance.
_MIN_TURN = 1e-9
# Relative to the radius: the simplification tolerance that removes the collinear vertices where
# an edge's rectangle meets a fan (the only change it makes to the shape).
_CLEANUP = 1e-9
# Pieces per union call: a chunk of 512 neighbouring edge rectangles and fans takes a few
# hundredths of a second, far below the 0.3 s within which a cancel request must be seen.
_CHUNK = 512
# Chunk unions merged per call: each is a large polygon, so few at a time.
_MERGE_FAN_IN = 4


def _oriented_rings(free: BaseGeometry) -> list[np.ndarray]:
    """Every ring of the free space as an unclosed (k, 2) array, free space on its left."""
    rings = []
    for poly in polygon_parts(shapely.remove_repeated_points(free, 0.0)):
        poly = orient(poly, 1.0)
        for ring in (poly.exterior, *poly.interiors):
            coords = np.asarray(ring.coords)[:-1]
            if len(coords) >= 3:
                rings.append(coords)
    return rings


def _cut_pieces(rings: list[np.ndarray], radius: float) -> np.ndarray:
    """Return the edge rectangles and corner fans whose union is removed (array of Polygons)."""
    start = np.concatenate(rings)
    sizes = np.array([len(r) for r in rings])
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    ring_of = np.repeat(np.arange(len(rings)), sizes)
    nxt = first[ring_of] + (np.arange(len(start)) - first[ring_of] + 1) % sizes[ring_of]
    end = start[nxt]
    length = np.linalg.norm(end - start, axis=1)
    unit = (end - start) / length[:, None]
    normal = np.column_stack([-unit[:, 1], unit[:, 0]])  # points into the free space
    quads = np.stack([start - radius * normal, end - radius * normal,
                      end + radius * normal, start + radius * normal], axis=1)
    pieces = [shapely.polygons(quads)]

    # The corner at the end of edge i, between edge i and edge nxt[i].
    cross = unit[:, 0] * unit[nxt, 1] - unit[:, 1] * unit[nxt, 0]
    dot = np.einsum('ij,ij->i', unit, unit[nxt])
    turn = np.arctan2(cross, dot)
    turn[(cross == 0.0) & (dot < 0.0)] = -math.pi  # a spike: treat as the sharpest reflex turn
    corner = np.flatnonzero(turn < -_MIN_TURN)  # right turns: reflex corners of the free space
    angle = -turn[corner]
    # A turn of exactly k * FAN_STEP gets k segments despite rounding.
    segments = np.ceil(angle / FAN_STEP * (1.0 - 1e-12)).astype(np.int64)
    start_dir = np.arctan2(normal[corner, 1], normal[corner, 0])
    for m in np.unique(segments):
        pick = segments == m
        idx = corner[pick]
        half = angle[pick] / (2 * m)  # half the turn of one tangent segment
        # Tangent line j touches the circle at start_dir - 2j * half (j = 0..m, from the normal
        # of edge i to that of edge nxt[i]); lines j and j + 1 meet at start_dir - (2j + 1) * half,
        # at radius r / cos(half).
        joints = start_dir[pick, None] - (2 * np.arange(m)[None, :] + 1) * half[:, None]
        reach = radius / np.cos(half)
        apex = end[idx]
        arc = apex[:, None, :] + reach[:, None, None] * np.stack(
            [np.cos(joints), np.sin(joints)], axis=2)
        fan = np.concatenate([apex[:, None, :], (apex + radius * normal[idx])[:, None, :], arc,
                              (apex + radius * normal[nxt[idx]])[:, None, :]], axis=1)
        pieces.append(shapely.polygons(fan))
    return np.concatenate(pieces)


def erode_free_space(free: BaseGeometry, radius: float, *,
                     cancelled: Callable[[], bool] | None = None) -> list[Polygon]:
    """
    Erode a polygonal free space by a disk of the given radius.

    Parameters
    ----------
    free:
        The free space (a Polygon or MultiPolygon; boundary and obstacles already combined).
    radius:
        Robot radius r (> 0).
    cancelled:
        Polled between chunks of the geometric work; when it returns True,
        :class:`~tsp_mds_planner.errors.PrecomputeCancelled` is raised.

    Returns
    -------
    list of Polygon
        The parts of the eroded free space (possibly none). No point of them is closer than
        ``r`` to the complement of ``free`` (up to ``1e-9 r``); every point of ``free`` at least
        ``(1 + MAX_EXCESS) r`` from the complement lies in one of them.

    """
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f'radius must be a finite number > 0, got {radius}')

    def poll():
        if cancelled is not None and cancelled():
            raise PrecomputeCancelled('precompute cancelled while inflating the obstacles')

    rings = _oriented_rings(free)
    if not rings:
        return []
    pieces = _cut_pieces(rings, radius)
    # Neighbouring pieces in one chunk (along a Hilbert curve): each chunk's union is then a
    # compact blob, and merging neighbouring blobs is cheap (3x faster than chunks in ring
    # order, whose unions are scattered over the map).
    cut = list(pieces[hilbert_order(shapely.get_coordinates(shapely.centroid(pieces)))])
    # A tree of unions, a bounded amount of work per call, polling the cancel flag in between.
    fan_in = _CHUNK
    while len(cut) > 1:
        merged = []
        for lo in range(0, len(cut), fan_in):
            poll()
            merged.append(shapely.union_all(cut[lo:lo + fan_in]))
        cut, fan_in = merged, _MERGE_FAN_IN
    poll()
    eroded = shapely.difference(free, cut[0])
    poll()
    eroded = shapely.simplify(eroded, _CLEANUP * radius, preserve_topology=True)
    return [p for p in polygon_parts(eroded) if p.area > 0.0]
