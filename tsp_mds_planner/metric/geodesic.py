"""
Exact geodesic (shortest collision-free) distances and paths in a polygonal domain.

Only reflex free-space corners can be interior points of a shortest path, and a shortest path
touches each such corner along lines tangent to the obstacle there. So the graph is the
*bitangent* visibility graph over reflex vertices (sparse: its edges are few compared with the
R^2 vertex pairs), solved all-pairs by Dijkstra from every reflex vertex, O(R E log R). An
arbitrary free point ``p`` (a goal, a convex vertex, a Steiner point) enters through the reflex
vertices it sees along lines tangent at the vertex; ``D_pt[p, v]`` is then the shortest distance
from ``p`` arriving at ``v`` tangentially, and the distance between two points is the direct
segment if free, else ``min_v D_pt[p, v] + |v - q|`` over the tangent-visible vertices ``v`` of
``q``.

The all-pairs table of the reflex vertices is the only array that grows with the square of
the map (:class:`ReflexTable`): 6 bytes a pair, a float32 distance and an int16 correction that
restores it to 2^-39 relative, so every distance derived from it is exact to far below the
1e-9 the oracle tests ask. Predecessors are not stored: the shortest path from ``s`` reaches
``t`` from the graph neighbour ``u`` of ``t`` that minimizes ``D[s, u] + |u t|`` (Bellman's
equation), found when a path is drawn.

Every long loop is a numba kernel compiled without the GIL and called in row chunks, so the
stages can be cancelled (``cancelled`` callbacks raise
:class:`~tsp_mds_planner.errors.PrecomputeCancelled`), report progress and run on several
threads (:func:`~tsp_mds_planner.chunked.worker_threads`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time
from typing import Callable, Mapping, NamedTuple, NoReturn

import numba as nb
import numpy as np

from ..chunked import Cancelled, Progress, run_chunked, worker_threads
from ..errors import InvalidArraysError
from ..geometry.polygon_map import PolygonMap
from ..geometry.visibility import (cone_of, ConePoints, KnownPairs, segment_free, tangent_at,
                                   VisibilityIndex)
from ..triangulation import Triangulation

#: A path through a vertex lying exactly on the straight segment is as long as the segment up
#: to rounding; within this relative margin the bent path is taken without a segment test.
DIRECT_TIE = 1e-12
#: Unit of the reflex table's int16 correction, relative to the float32 distance: a float32
#: is within 2^-24 of the distance, so the correction spans at most 2^14 units and restores
#: the distance to half a unit, 2^-39 relative (float32 alone: 6e-8).
TABLE_UNIT = 2.0**-38
#: Relative tolerance of the checks of loaded tables (Bellman's equation, symmetry): four times
#: what two stored distances and a float64 sum can differ by.
TABLE_RTOL = 2.0**-36
#: Relative tolerance of the check that a loaded graph's edge lengths are the vertex distances.
LENGTH_RTOL = 1e-12
#: Share of :meth:`GeodesicMetric.build`'s progress given to the visibility graph (it takes
#: roughly this share of the time on dense maps); shortest paths get the rest.
VISIBILITY_PROGRESS_SHARE = 0.2
#: Children per node of Dijkstra's heap: a 4-ary heap is half as deep as a binary one and a
#: node's children share a cache line of keys (with int32 neighbour indices 1.3x faster than a
#: binary heap on dense grids).
HEAP_ARITY = 4
#: Rows of a tile of the distance matrix mirrored at once (a 64 x 64 float64 tile is 32 KiB and
#: stays in the L1/L2 cache while its transpose is written).
MIRROR_TILE = 64


class ReflexGraph(NamedTuple):
    """
    Undirected weighted graph in CSR form.

    The neighbours of ``u`` are ``index[start[u]:start[u + 1]]`` at lengths
    ``length[start[u]:start[u + 1]]``.
    """

    start: np.ndarray
    index: np.ndarray
    length: np.ndarray


class ReflexTable(NamedTuple):
    """
    All-pairs shortest distances of the reflex vertices, 6 bytes a pair.

    ``D[u, t] = approx[u, t] * (1 + correction[u, t] * TABLE_UNIT)`` (see
    :func:`table_distance`); ``inf`` between vertices not joined in the graph.
    """

    approx: np.ndarray      # (R, R) float32
    correction: np.ndarray  # (R, R) int16


class PointArrays(NamedTuple):
    """The arrays of a :class:`PointSet`, as the distance kernels take them."""

    xy: np.ndarray
    cones: np.ndarray
    on_reflex: np.ndarray
    vis_ptr: np.ndarray
    vis_idx: np.ndarray
    vis_len: np.ndarray
    dist_to_reflex: np.ndarray


@dataclass(frozen=True, eq=False)
class PointSet:
    """
    Query points prepared for geodesic distances (see :meth:`GeodesicMetric.point_set`).

    Attributes
    ----------
    points:
        (n, 2) the points.
    cones:
        (n, 5) blocked cones of points on vertices or edges (see :mod:`.visibility`).
    on_reflex:
        (n,) index into ``GeodesicMetric.reflex`` of the reflex vertex a point coincides with
        exactly, else -1.
    vis_ptr, vis_idx, vis_len:
        CSR lists of the reflex vertices (indices into ``GeodesicMetric.reflex``) each point
        sees along a line tangent at the vertex, and the segment lengths.
    dist_to_reflex:
        (n, R) geodesic distance from each point to each reflex vertex, arriving tangentially;
        (0, R) for a *lean* set (``point_set(..., table=False)``), whose distances are
        computed from the visibility lists alone.

    """

    points: np.ndarray
    cones: np.ndarray
    on_reflex: np.ndarray
    vis_ptr: np.ndarray
    vis_idx: np.ndarray
    vis_len: np.ndarray
    dist_to_reflex: np.ndarray

    @property
    def arrays(self) -> PointArrays:
        """Return the kernels' view of the point set."""
        return PointArrays(self.points, self.cones, self.on_reflex, self.vis_ptr, self.vis_idx,
                           self.vis_len, self.dist_to_reflex)

    @property
    def lean(self) -> bool:
        """Return True if the set holds no table of distances to the reflex vertices."""
        return len(self.dist_to_reflex) == 0 and len(self.points) > 0


# ---------------------------------------------------------------------------------- kernels
@nb.njit(cache=True, nogil=True, inline='always')
def table_distance(table, u, t):
    """
    Distance from reflex vertex ``u`` to ``t`` in a :class:`ReflexTable`.

    ``inf`` times 1 stays ``inf``, 0 stays 0.
    """
    return np.float64(table.approx[u, t]) * (1.0 + table.correction[u, t] * TABLE_UNIT)


@nb.njit(cache=True, nogil=True)
def _encode_row(key, approx, correction):
    """Store the float64 distances ``key`` as a table row (float32 plus int16 correction)."""
    for t in range(key.shape[0]):
        d = key[t]
        a = np.float32(d)
        approx[t] = a
        af = np.float64(a)
        if 0.0 < af < np.inf:
            correction[t] = np.int16(round((d - af) / (af * TABLE_UNIT)))
        else:
            correction[t] = 0


@nb.njit(cache=True, nogil=True, inline='always')
def _heap_up(heap, hkey, pos, i, node, k):
    """
    Place ``node`` with key ``k`` at heap slot i or above.

    min-heap of arity :data:`HEAP_ARITY`; the keys are kept next to the nodes so comparisons read
    one contiguous array.
    """
    while i > 0:
        parent = (i - 1) // HEAP_ARITY
        if hkey[parent] <= k:
            break
        heap[i] = heap[parent]
        hkey[i] = hkey[parent]
        pos[heap[i]] = i
        i = parent
    heap[i] = node
    hkey[i] = k
    pos[node] = i


@nb.njit(cache=True, nogil=True, inline='always')
def _heap_down(heap, hkey, pos, size, node, k):
    """Place ``node`` with key ``k`` at the root or below."""
    i = 0
    while True:
        first = HEAP_ARITY * i + 1
        if first >= size:
            break
        child = first
        ck = hkey[first]
        for c in range(first + 1, min(first + HEAP_ARITY, size)):
            if hkey[c] < ck:
                child = c
                ck = hkey[c]
        if ck >= k:
            break
        heap[i] = heap[child]
        hkey[i] = ck
        pos[heap[i]] = i
        i = child
    heap[i] = node
    hkey[i] = k
    pos[node] = i


@nb.njit(cache=True, nogil=True)
def dijkstra_rows(graph, sources, lo, hi, table):
    """
    Single-source shortest distances from ``sources[lo:hi]`` into rows of ``table``.

    ``table`` is a :class:`ReflexTable`.

    Dijkstra with an indexed :data:`HEAP_ARITY`-ary heap (decrease-key, so the heap never
    holds more than the R nodes), in float64; unreached nodes get ``inf``.
    """
    r = table.approx.shape[1]
    heap = np.empty(r, dtype=np.int32)
    hkey = np.empty(r, dtype=np.float64)
    key = np.empty(r, dtype=np.float64)
    # pos[v]: slot of v in the heap; -1 not yet reached, -2 settled.
    pos = np.empty(r, dtype=np.int32)
    for m in range(lo, hi):
        s = sources[m]
        key[:] = np.inf
        pos[:] = -1
        key[s] = 0.0
        heap[0] = s
        hkey[0] = 0.0
        pos[s] = 0
        size = 1
        while size > 0:
            u = heap[0]
            du = hkey[0]
            size -= 1
            if size > 0:
                _heap_down(heap, hkey, pos, size, heap[size], hkey[size])
            pos[u] = -2
            for k in range(graph.start[u], graph.start[u + 1]):
                v = graph.index[k]
                nd = du + graph.length[k]
                if nd < key[v]:
                    # Settled nodes never improve (non-negative lengths).
                    key[v] = nd
                    slot = pos[v]
                    if slot == -1:
                        slot = size
                        size += 1
                    _heap_up(heap, hkey, pos, slot, v, nd)
        _encode_row(key, table.approx[s], table.correction[s])


@nb.njit(cache=True, nogil=True)
def neighbour_rows(graph, sources, lo, hi, table):
    """
    Rows of the sources ``sources[lo:hi]`` from their graph neighbours' finished rows.

    ``D[s, t] = min over neighbours u of |s u| + D[u, t]`` (Bellman's equation), the vertex itself
    at 0. The same distances as :func:`dijkstra_rows` (to the table's precision), in deg(s) passes
    over a row instead of a graph search.
    """
    r = table.approx.shape[1]
    key = np.empty(r, dtype=np.float64)
    for m in range(lo, hi):
        s = sources[m]
        key[:] = np.inf
        for k in range(graph.start[s], graph.start[s + 1]):
            base = graph.length[k]
            approx = table.approx[graph.index[k]]
            correction = table.correction[graph.index[k]]
            for t in range(r):
                key[t] = min(key[t], base + np.float64(approx[t])
                             * (1.0 + correction[t] * TABLE_UNIT))
        key[s] = 0.0
        _encode_row(key, table.approx[s], table.correction[s])


def independent_vertices(graph: ReflexGraph) -> np.ndarray:
    """
    Return a maximal set of pairwise non-adjacent vertices, lowest degree first (ties by index).

    Their rows follow from their neighbours' (:func:`neighbour_rows`), and low-degree ones most
    cheaply.
    """
    r = len(graph.start) - 1
    degree = np.diff(graph.start)
    taken = np.zeros(r, dtype=bool)
    blocked = np.zeros(r, dtype=bool)
    for v in np.lexsort((np.arange(r), degree)):
        if not blocked[v] and degree[v] > 0:
            taken[v] = True
            blocked[graph.index[graph.start[v]:graph.start[v + 1]]] = True
    return np.flatnonzero(taken)


@nb.njit(cache=True, nogil=True)
def _min_plus_rows(pa, table, points, out):
    """``out[k, t]`` = min over the u that point ``points[k]`` sees of len(p, u) + D[u, t]."""
    for m in range(points.shape[0]):
        p = points[m]
        row = out[m]
        row[:] = np.inf
        for k in range(pa.vis_ptr[p], pa.vis_ptr[p + 1]):
            base = pa.vis_len[k]
            u = pa.vis_idx[k]
            approx = table.approx[u]
            correction = table.correction[u]
            for t in range(row.shape[0]):
                row[t] = min(row[t], base + np.float64(approx[t])
                             * (1.0 + correction[t] * TABLE_UNIT))


@nb.njit(cache=True, nogil=True, inline='always')
def _bent_distance(row, j, b):
    """
    Shortest distance to point j of ``b`` over the reflex vertices j sees.

    From a point with distances ``row`` to the reflex vertices; the value only: tracking the argmin
    too makes the loop twice as slow.
    """
    best = np.inf
    for k in range(b.vis_ptr[j], b.vis_ptr[j + 1]):
        d = row[b.vis_idx[k]] + b.vis_len[k]
        if d < best:
            best = d
    return best


@nb.njit(cache=True, nogil=True, inline='always')
def _lean_bent_distance(i, j, a, b, table):
    """
    :func:`_bent_distance` of point i of ``a`` without its table row.

    The minimum over the reflex vertices u seen by i and v seen by j of ``(|i u| + D[u, v]) + |v
    j|`` (the same sums, added in the same order, as the row's).
    """
    best = np.inf
    for k in range(a.vis_ptr[i], a.vis_ptr[i + 1]):
        base = a.vis_len[k]
        u = a.vis_idx[k]
        for m in range(b.vis_ptr[j], b.vis_ptr[j + 1]):
            d = (base + table_distance(table, u, b.vis_idx[m])) + b.vis_len[m]
            if d < best:
                best = d
    return best


@nb.njit(cache=True, nogil=True, inline='always')
def _decided_blocked(i, j, a, b, dx, dy, ci, cj):
    """
    Return True if the segment from point i of ``a`` to point j of ``b`` is known to be blocked.

    When an end sits exactly on a reflex vertex and the line is tangent there, the point
    set's visibility rows already tested this very segment; had it been free, the bent
    distance would not exceed the direct one. Only call this when it does.
    """
    if b.on_reflex[j] >= 0 and tangent_at(cj, dx, dy):
        return True
    return a.on_reflex[i] >= 0 and tangent_at(ci, -dx, -dy)


@nb.njit(cache=True, nogil=True, inline='always')
def _direct_or_bent(best, i, j, a, b, grid):
    """
    Return the distance from point i of ``a`` to point j of ``b`` given their bent distance.

    The straight segment's length when it is free and shorter, else the bent distance ``best``.
    """
    px, py = a.xy[i, 0], a.xy[i, 1]
    qx, qy = b.xy[j, 0], b.xy[j, 1]
    dx = qx - px
    dy = qy - py
    direct = math.hypot(dx, dy)
    if best <= direct * (1.0 + DIRECT_TIE):
        return best
    ci = cone_of(a.cones, i)
    cj = cone_of(b.cones, j)
    if direct > 0.0 and _decided_blocked(i, j, a, b, dx, dy, ci, cj):
        return best
    if segment_free(px, py, qx, qy, ci, cj, grid):
        return direct
    return best


@nb.njit(cache=True, nogil=True, inline='always')
def pair_distance(i, j, a, b, grid):
    """
    Geodesic distance from point i of set ``a`` to point j of set ``b``.

    ``a``, ``b`` are :class:`PointArrays`; ``grid`` the map's :class:`EdgeGrid`. The result
    is the direct length when the straight segment is free and shorter, else the bent
    distance through the reflex vertices j sees (inf if there is none). Inlined into its
    callers: as a call, passing the two point sets and the grid (a dozen arrays) cost more
    than the pair itself on the sparse metric's evaluations (about 10 % of its kicks).
    """
    return _direct_or_bent(_bent_distance(a.dist_to_reflex[i], j, b), i, j, a, b, grid)


@nb.njit(cache=True, nogil=True)
def _pairs(ii, jj, a, b, grid, out):
    for k in range(ii.shape[0]):
        out[k] = pair_distance(ii[k], jj[k], a, b, grid)


@nb.njit(cache=True, nogil=True)
def _lean_pairs(ii, jj, a, table, grid, lo, hi, out):
    """
    Distances of the pairs ``lo..hi-1`` of a lean point set (no table rows).

    The straight segment when it is free (tested first: then the bent sums are not needed), else
    the bent distance from both points' visibility lists.
    """
    for k in range(lo, hi):
        i, j = ii[k], jj[k]
        px, py = a.xy[i, 0], a.xy[i, 1]
        qx, qy = a.xy[j, 0], a.xy[j, 1]
        if segment_free(px, py, qx, qy, cone_of(a.cones, i), cone_of(a.cones, j), grid):
            out[k] = math.hypot(qx - px, qy - py)
        else:
            out[k] = _lean_bent_distance(i, j, a, a, table)


@nb.njit(cache=True, nogil=True)
def _matrix_rows(a, table, grid, lo, hi, out):
    """
    Upper triangle of the distance matrix, rows lo..hi-1.

    ``table[i - lo]`` holds point i's distances to the reflex vertices.

    The steps of :func:`pair_distance`, written out in the loop: as a function call (even
    inlined) the kernel ran twice as slow.
    """
    n = a.xy.shape[0]
    for i in range(lo, hi):
        out[i, i] = 0.0
        row = table[i - lo]
        px, py = a.xy[i, 0], a.xy[i, 1]
        ci = cone_of(a.cones, i)
        for j in range(i + 1, n):
            best = _bent_distance(row, j, a)
            qx, qy = a.xy[j, 0], a.xy[j, 1]
            dx = qx - px
            dy = qy - py
            direct = math.hypot(dx, dy)
            if best <= direct * (1.0 + DIRECT_TIE):
                out[i, j] = best
                continue
            cj = cone_of(a.cones, j)
            if direct > 0.0 and _decided_blocked(i, j, a, a, dx, dy, ci, cj):
                out[i, j] = best
                continue
            out[i, j] = direct if segment_free(px, py, qx, qy, ci, cj, grid) else best


@nb.njit(cache=True, nogil=True)
def _source_rows(a, sources, table, grid, targets, lo, hi, out):
    """
    ``out[s, c]`` = distance from point ``sources[s]`` to point ``targets[c]``, c in lo..hi-1.

    ``table[s]`` holds source s's distances to the reflex vertices.
    """
    for s in range(sources.shape[0]):
        i = sources[s]
        row = table[s]
        for c in range(lo, hi):
            j = targets[c]
            if j == i:
                out[s, c] = 0.0
            else:
                out[s, c] = _direct_or_bent(_bent_distance(row, j, a), i, j, a, a, grid)


@nb.njit(cache=True, nogil=True)
def _source_rows_seen(a, sources, table, free, targets, lo, hi, out):
    """
    :func:`_source_rows` when it is known which segments are free.

    ``free[s, c]``: from source s to target c, as :func:`_direct_or_bent` decides with its segment
    test.
    """
    for s in range(sources.shape[0]):
        i = sources[s]
        row = table[s]
        for c in range(lo, hi):
            j = targets[c]
            if j == i:
                out[s, c] = 0.0
                continue
            best = _bent_distance(row, j, a)
            direct = math.hypot(a.xy[j, 0] - a.xy[i, 0], a.xy[j, 1] - a.xy[i, 1])
            if direct == 0.0 or (free[s, c] and best > direct * (1.0 + DIRECT_TIE)):
                out[s, c] = direct
            else:
                out[s, c] = best


@nb.njit(cache=True, nogil=True, inline='always')
def _predecessor(table, graph, s, v):
    """
    Return the graph neighbour u of reflex vertex v before it on a shortest path from s.

    The one minimizing ``D[s, u] + |u v|`` among those with ``D[s, u] < D[s, v]`` (so a walk back
    always ends at s); -1 if there is none or the best sum is not ``D[s, v]``.
    """
    dv = table_distance(table, s, v)
    best = np.inf
    arg = -1
    for k in range(graph.start[v], graph.start[v + 1]):
        u = graph.index[k]
        du = table_distance(table, s, u)
        if du < dv and du + graph.length[k] < best:
            best = du + graph.length[k]
            arg = u
    if arg < 0 or not abs(best - dv) <= TABLE_RTOL * dv:
        return -1
    return arg


@nb.njit(cache=True, nogil=True)
def _leg_bends(pa, table, ii, jj, dist, first, last):
    """
    First and last reflex vertex of the shortest path of every leg ``ii[k] -> jj[k]``.

    The leg has length ``dist[k]``; -1 and -1 where it is the straight segment.

    The path is bent exactly when the distance is the bent sum (the same sums as
    :func:`pair_distance`); its last vertex is the best one ``jj[k]`` sees, its first the
    best one ``ii[k]`` sees on the way to the last.
    """
    for k in range(ii.shape[0]):
        i, j = ii[k], jj[k]
        row = pa.dist_to_reflex[i]
        best = np.inf
        arg = -1
        for t in range(pa.vis_ptr[j], pa.vis_ptr[j + 1]):
            d = row[pa.vis_idx[t]] + pa.vis_len[t]
            if d < best:
                best = d
                arg = pa.vis_idx[t]
        first[k] = last[k] = -1
        if arg < 0 or dist[k] != best:
            continue
        last[k] = arg
        best = np.inf
        for t in range(pa.vis_ptr[i], pa.vis_ptr[i + 1]):
            d = pa.vis_len[t] + table_distance(table, pa.vis_idx[t], arg)
            if d < best:
                best = d
                first[k] = pa.vis_idx[t]


@nb.njit(cache=True, nogil=True)
def _legs_polyline(a, b, first, last, reflex_xy, table, graph, out):
    """
    Write the legs ``a[k] -> b[k]`` one after another into ``out``, each without its start.

    The chain of reflex vertices from ``first[k]`` to ``last[k]`` (none if -1), then ``b[k]``; a
    point equal to the one before it in its leg is left out.

    Returns the number of points written (with ``out`` too short: counted only), or -1 for
    a chain that does not lead back to its first vertex (an inconsistent table or graph).
    """
    r = reflex_xy.shape[0]
    chain = np.empty(r, dtype=np.int64)
    w = 0
    for k in range(a.shape[0]):
        m = 0
        if last[k] >= 0:
            s = first[k]
            chain[0] = last[k]
            m = 1
            # Distances from s fall strictly along the walk: at most r steps.
            while chain[m - 1] != s:
                p = _predecessor(table, graph, s, chain[m - 1])
                if p < 0 or m == r:
                    return -1
                chain[m] = p
                m += 1
        px, py = a[k, 0], a[k, 1]
        for t in range(m, -1, -1):
            if t > 0:
                qx, qy = reflex_xy[chain[t - 1], 0], reflex_xy[chain[t - 1], 1]
            else:
                qx, qy = b[k, 0], b[k, 1]
            if qx != px or qy != py:
                if w < out.shape[0]:
                    out[w, 0] = qx
                    out[w, 1] = qy
                w += 1
            px, py = qx, qy
    return w


@nb.njit(cache=True, nogil=True)
def _mirror_rows(out, lo, hi):
    """Copy the upper triangle of rows lo..hi-1 to the lower one, tile by tile."""
    n = out.shape[0]
    for j0 in range(lo, n, MIRROR_TILE):
        for i in range(lo, hi):
            for j in range(max(j0, i + 1), min(j0 + MIRROR_TILE, n)):
                out[j, i] = out[i, j]


@nb.njit(cache=True, nogil=True)
def _check_table(table, graph, lo, hi):
    """
    First violation ``(source, target, code)`` of the table rows lo..hi-1, or ``(-1, -1, 0)``.

    Codes: 1 a negative or NaN distance, 2 a non-zero distance from a vertex to itself, 3 a
    distance that is not the smallest ``D[s, u] + |u t|`` over the graph neighbours u of t
    (Bellman's equation, which only the true shortest distances satisfy), 4 ``D[s, t]`` and
    ``D[t, s]`` differ.
    """
    r = table.approx.shape[1]
    for s in range(lo, hi):
        for t in range(r):
            d = table_distance(table, s, t)
            if not d >= 0.0:
                return s, t, 1
            if t == s:
                if d != 0.0:
                    return s, t, 2
                continue
            best = np.inf
            for k in range(graph.start[t], graph.start[t + 1]):
                best = min(best, table_distance(table, s, graph.index[k]) + graph.length[k])
            if best == np.inf or d == np.inf:
                if best != d:
                    return s, t, 3
            elif not abs(best - d) <= TABLE_RTOL * d:
                return s, t, 3
            back = table_distance(table, t, s)
            if d != back and not abs(d - back) <= TABLE_RTOL * d:
                return s, t, 4
    return -1, -1, 0


#: Messages of :func:`_check_table`'s violation codes.
_TABLE_PROBLEMS = {1: 'distances must be non-negative numbers',
                   2: 'distances from a vertex to itself must be 0',
                   3: "a distance is not the shortest over the graph (Bellman's equation)",
                   4: 'distances are not symmetric'}


def _fail(problem: str) -> NoReturn:
    raise InvalidArraysError(f'geodesic metric arrays: {problem}')


# ------------------------------------------------------------------------------ the metric
@dataclass(eq=False)
class GeodesicMetric:
    """
    Exact geodesic metric of a :class:`PolygonMap`.

    Build it with :meth:`build` (or restore it with :meth:`from_arrays`); query with
    :meth:`point_set`, :meth:`distance_matrix`, :meth:`distances`, :meth:`distances_from` and
    :meth:`path`, or get a whole matrix with the leaner :meth:`point_distance_matrix`.

    Attributes
    ----------
    reflex:
        (R,) map vertex indices of the reflex vertices.
    table:
        The :class:`ReflexTable` of shortest distances between reflex vertices over paths
        tangent at every vertex (the bitangent graph's; inf between components). These are
        the geodesics wherever the queries use them: between interior bends of a path.
    graph:
        The bitangent visibility graph (positions in ``reflex``): shortest paths are drawn
        from it and the table, and it spares point sets on reflex vertices most of their
        segment tests.
    timings:
        Seconds of the ``visibility_graph`` and ``shortest_paths`` stages.

    """

    map: PolygonMap  # noqa: A003 (public API: ``metric.map``)
    index: VisibilityIndex
    reflex: np.ndarray
    table: ReflexTable
    graph: ReflexGraph
    timings: dict = field(default_factory=dict)

    @property
    def num_graph_edges(self) -> int:
        """Edges of the bitangent visibility graph."""
        return len(self.graph.index) // 2

    @classmethod
    def build(cls, pmap: PolygonMap, *, triangulation: Triangulation | None = None,
              cancelled: Cancelled | None = None, progress: Progress | None = None,
              threads: int | None = None,
              stage_done: Callable[[str, float], None] | None = None) -> 'GeodesicMetric':
        """
        Visibility graph over reflex vertices plus all-pairs shortest paths.

        Parameters
        ----------
        pmap:
            The map.
        triangulation:
            A CDT of ``pmap`` (the visibility queries walk it); default: its plain CDT.
        cancelled:
            Polled every few tens of milliseconds of work; when it returns True,
            :class:`~tsp_mds_planner.errors.PrecomputeCancelled` is raised.
        progress:
            Called with the fraction of the build done (the visibility graph is the first
            :data:`VISIBILITY_PROGRESS_SHARE` of it).
        threads:
            Threads of both stages (default :func:`~tsp_mds_planner.chunked.worker_threads`).
        stage_done:
            Called with ``('visibility graph', seconds)`` once the graph is built and
            ``('shortest paths', seconds)`` at the end.

        """
        threads = worker_threads() if threads is None else threads

        def scaled(lo, hi):
            return None if progress is None else (lambda f: progress(lo + (hi - lo) * f))

        t0 = time.perf_counter()
        index = VisibilityIndex.build(pmap, triangulation)
        reflex = np.flatnonzero(pmap.is_reflex).astype(np.int64)
        a, b = index.bitangent_edges(reflex, cancelled=cancelled,
                                     progress=scaled(0.0, VISIBILITY_PROGRESS_SHARE),
                                     threads=threads)
        t1 = time.perf_counter()
        if stage_done is not None:
            stage_done('visibility graph', t1 - t0)
        pts = np.ascontiguousarray(pmap.vertices[reflex])
        graph = _csr_graph(len(reflex), a, b, np.linalg.norm(pts[a] - pts[b], axis=1))
        r = len(reflex)
        table = ReflexTable(np.empty((r, r), dtype=np.float32), np.empty((r, r), dtype=np.int16))
        # Dijkstra from every vertex but an independent set, whose rows then follow from
        # their neighbours' at a fraction of the cost.
        cheap = independent_vertices(graph)
        searched = np.setdiff1d(np.arange(r), cheap)
        share = VISIBILITY_PROGRESS_SHARE + (1.0 - VISIBILITY_PROGRESS_SHARE) * 0.9
        run_chunked(len(searched), lambda lo, hi: dijkstra_rows(graph, searched, lo, hi, table),
                    what='shortest paths', cancelled=cancelled,
                    progress=scaled(VISIBILITY_PROGRESS_SHARE, share), threads=threads)
        run_chunked(len(cheap), lambda lo, hi: neighbour_rows(graph, cheap, lo, hi, table),
                    what='shortest paths', cancelled=cancelled, progress=scaled(share, 1.0),
                    threads=threads)
        t2 = time.perf_counter()
        if stage_done is not None:
            stage_done('shortest paths', t2 - t1)
        return cls(map=pmap, index=index, reflex=reflex, table=table, graph=graph,
                   timings={'visibility_graph': t1 - t0, 'shortest_paths': t2 - t1})

    def reflex_distances(self) -> np.ndarray:
        """Return the table as an (R, R) float64 matrix (8 bytes a pair: for tests, inspection)."""
        approx, correction = self.table
        return approx.astype(np.float64) * (1.0 + correction * TABLE_UNIT)

    # ------------------------------------------------------------------- save and load
    def to_arrays(self) -> dict[str, np.ndarray]:
        """
        Plain numeric arrays of the metric (savable with :func:`numpy.savez`, no pickle).

        :meth:`from_arrays` restores the metric from them and the same map.
        """
        return {'reflex': np.asarray(self.reflex, dtype=np.int64),
                'table_approx': self.table.approx, 'table_correction': self.table.correction,
                'graph_start': self.graph.start, 'graph_index': self.graph.index,
                'graph_length': self.graph.length}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], pmap: PolygonMap, *,
                    triangulation: Triangulation | None = None,
                    cancelled: Cancelled | None = None) -> 'GeodesicMetric':
        """
        Restore a metric saved with :meth:`to_arrays` for the map ``pmap``.

        ``triangulation`` is a CDT of it, as in :meth:`build`.

        Every invariant the queries rely on is checked: the reflex vertices are the map's;
        shapes and dtypes; the graph is symmetric, its edge lengths are the vertex distances
        and every edge is a free segment tangent at both ends (so drawn paths are
        collision-free) within one free-space component; the distances are non-negative,
        zero on the diagonal, symmetric and satisfy Bellman's equation over the graph, which
        only its true shortest distances do (so they are finite exactly within a connected
        part of the graph, never between components, and the path walks end).

        Raises
        ------
        InvalidArraysError
            Naming the first violated invariant.

        """
        names = ('reflex', 'table_approx', 'table_correction', 'graph_start', 'graph_index',
                 'graph_length')
        missing = sorted(set(names) - set(arrays))
        if missing:
            _fail(f'missing {missing}')
        reflex, approx, correction, start, index, length = (
            np.asarray(arrays[k]) for k in names)
        expected = np.flatnonzero(pmap.is_reflex)
        if reflex.dtype.kind not in 'iu' or reflex.shape != expected.shape \
                or not np.array_equal(reflex, expected):
            _fail("reflex vertices differ from the map's")
        r = len(expected)
        for name, arr, dtype in (('table_approx', approx, np.float32),
                                 ('table_correction', correction, np.int16)):
            if arr.dtype != dtype or arr.shape != (r, r):
                _fail(f'{name} must be {np.dtype(dtype)} of shape {(r, r)}, got {arr.dtype} '
                      f'{arr.shape}')
        if start.dtype != np.int64 or start.shape != (r + 1,) or index.dtype != np.int32 \
                or length.dtype != np.float64 or index.ndim != 1 or length.shape != index.shape:
            _fail('graph arrays must be int64 starts (R + 1), int32 indices and float64 '
                  'lengths of one length')
        if start[0] != 0 or np.any(np.diff(start) < 0) or start[-1] != len(index):
            _fail('graph starts must rise from 0 to the number of edges')
        if len(index) and (index.min() < 0 or index.max() >= r):
            _fail(f'graph indices must be in [0, {r})')
        graph = ReflexGraph(start, index, length)
        xy = np.ascontiguousarray(pmap.vertices[expected])
        _check_graph(graph, xy, pmap.component_of_vertex[expected])
        vis = VisibilityIndex.build(pmap, triangulation)
        cones = np.ascontiguousarray(vis.vertex_cones[expected])
        src = np.repeat(np.arange(r), np.diff(start))
        bad = _first_bad_edge(ConePoints(xy, cones), src, index.astype(np.int64), vis.grid)
        if bad >= 0:
            _fail(f'graph edge {src[bad]} - {index[bad]} is not a free segment tangent at '
                  f'both ends')
        table = ReflexTable(np.ascontiguousarray(approx), np.ascontiguousarray(correction))

        def check(lo, hi):
            s, t, code = _check_table(table, graph, lo, hi)
            if code:
                _fail(f'{_TABLE_PROBLEMS[code]} (source {s}, target {t})')

        run_chunked(r, check, what='loading the geodesic metric', cancelled=cancelled,
                    threads=worker_threads())
        return cls(map=pmap, index=vis, reflex=expected.astype(np.int64), table=table,
                   graph=graph, timings={})

    # ------------------------------------------------------------------------- queries
    def point_set(self, points: np.ndarray, *, table: bool = True,
                  cancelled: Cancelled | None = None, progress: Progress | None = None,
                  threads: int = 1) -> PointSet:
        """
        Prepare free points for distance queries (visibility to reflex vertices).

        With ``table=False`` the set is *lean*: it holds no (n, R) table of distances to the
        reflex vertices, so :meth:`distances` computes each pair from the two points'
        visibility lists (cheap where both see few reflex vertices, as map vertices do) and
        :meth:`distances_from` the rows of a few sources; matrices, tours and paths need the
        table. ``cancelled`` and ``progress`` as in :meth:`build`; the visibility rows are
        the first half of the progress, the distances to the reflex vertices the second.
        """
        n = len(np.reshape(points, (-1, 2)))
        r = len(self.reflex)
        half = None if progress is None or not table else (lambda f: progress(0.5 * f))
        ps = self._prepare(points, np.empty((n if table else 0, r)), cancelled,
                           half if table else progress, threads)
        if not table:
            return ps
        if n and r:
            pa = self._checked(ps)
            rest = None if progress is None else (lambda f: progress(0.5 + 0.5 * f))
            run_chunked(n, lambda lo, hi: _min_plus_rows(pa, self.table, np.arange(lo, hi),
                                                         ps.dist_to_reflex[lo:hi]),
                        what='distances to reflex vertices', cancelled=cancelled,
                        progress=rest, threads=threads)
        elif n:
            ps.dist_to_reflex[:] = np.inf
        return ps

    def _prepare(self, points, table: np.ndarray, cancelled, progress,
                 threads: int = 1) -> PointSet:
        """
        Return a point set with its visibility lists.

        ``table`` becomes its ``dist_to_reflex`` (left unfilled).
        """
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        if not np.all(np.isfinite(pts)):
            raise ValueError('points must be finite')
        n, r = len(pts), len(self.reflex)
        cones = self.index.point_cones(pts)
        on_reflex = np.full(n, -1, dtype=np.int64)
        if n and r:
            slot = np.full(self.map.num_vertices, -1, dtype=np.int64)
            slot[self.reflex] = np.arange(r)
            nearest, gap = self.index.nearest_vertex(pts)
            on_reflex = np.where(gap == 0.0, slot[nearest], -1)
            known = None
            if np.any(on_reflex >= 0):
                known = KnownPairs(on_reflex, self.graph.start, self.graph.index)
            ptr, cols = self.index.visible(pts, cones, self.reflex, tangent_at_target=True,
                                           known=known, cancelled=cancelled,
                                           progress=progress, threads=threads)
            rows = np.repeat(np.arange(n), np.diff(ptr))
            # A point sitting on a reflex vertex reaches it at (nearly) distance 0.
            near = np.flatnonzero((gap <= self.index.tolerance) & (slot[nearest] >= 0))
            if len(near):
                pairs = np.unique(np.concatenate([rows * r + cols, near * r
                                                  + slot[nearest[near]]]))
                rows, cols = pairs // r, pairs % r
        else:
            rows = cols = np.zeros(0, dtype=np.int64)
        ptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=n), out=ptr[1:])
        cols = cols.astype(np.int64)
        rv = self.map.vertices[self.reflex]
        lengths = np.linalg.norm(pts[rows] - rv[cols], axis=1) if len(rows) else np.zeros(0)
        return PointSet(points=pts, cones=cones, on_reflex=on_reflex, vis_ptr=ptr, vis_idx=cols,
                        vis_len=lengths, dist_to_reflex=table)

    def distance_matrix(self, ps: PointSet, *, cancelled: Cancelled | None = None,
                        progress: Progress | None = None) -> np.ndarray:
        """
        (n, n) exact geodesic distances between the points of ``ps`` (inf if unreachable).

        ``cancelled`` and ``progress`` as in :meth:`build`.
        """
        pa = self._checked(ps)
        return self._matrix(pa, lambda lo, hi: pa.dist_to_reflex[lo:hi], cancelled, progress)

    def point_distance_matrix(self, points: np.ndarray, *, cancelled: Cancelled | None = None,
                              progress: Progress | None = None,
                              threads: int = 1) -> np.ndarray:
        """
        (n, n) exact geodesic distances between ``points``, a chunk of rows at a time.

        As ``distance_matrix(point_set(points))`` but without holding the (n, R) table of distances
        to the reflex vertices. For the CDT vertices of a large map this saves ``8 n R`` bytes of
        peak memory.

        ``cancelled`` and ``progress`` as in :meth:`build` (visibility is the first half).
        """
        half = None if progress is None else (lambda f: progress(0.5 * f))
        ps = self.point_set(points, table=False, cancelled=cancelled, progress=half,
                            threads=threads)
        pa = self._checked(ps, lean=True)
        rest = None if progress is None else (lambda f: progress(0.5 + 0.5 * f))
        return self._matrix(pa, lambda lo, hi: self._table_rows(pa, np.arange(lo, hi)),
                            cancelled, rest, threads)

    def _table_rows(self, pa: PointArrays, rows: np.ndarray) -> np.ndarray:
        """(len(rows), R) distances from the points ``rows`` of ``pa`` to the reflex vertices."""
        out = np.empty((len(rows), len(self.reflex)))
        if len(self.reflex):
            _min_plus_rows(pa, self.table, np.ascontiguousarray(rows, dtype=np.int64), out)
        else:
            out[:] = np.inf
        return out

    def distances_from(self, ps: PointSet, sources, targets=None, *,
                       cancelled: Cancelled | None = None, threads: int = 1) -> np.ndarray:
        """
        (k, m) exact geodesic distances from the points ``sources`` of ``ps`` to its ``targets``.

        ``targets`` default: all. A lean set will do: only the sources' rows of distances to the
        reflex vertices are computed, (k, R) at a time.
        """
        n = len(ps.points)
        sources = np.ascontiguousarray(sources, dtype=np.int64).ravel()
        targets = (np.arange(n) if targets is None
                   else np.ascontiguousarray(targets, dtype=np.int64).ravel())
        for name, idx in (('source', sources), ('target', targets)):
            if len(idx) and (idx.min() < 0 or idx.max() >= n):
                raise IndexError(f'{name} indices must be in [0, {n})')
        pa = self._checked(ps, lean=ps.lean)
        rows = (pa.dist_to_reflex[sources] if not ps.lean
                else self._table_rows(pa, sources))
        out = np.empty((len(sources), len(targets)))
        mesh = self.index.mesh
        free = None
        if len(ps.points) == len(mesh.xy) and np.array_equal(ps.points, mesh.xy):
            # The points are the CDT's vertices: which targets a source sees straight comes
            # from its triangular expansion (the work of what it sees) instead of a segment
            # test per pair.
            free = np.zeros(out.shape, dtype=np.bool_)
            i, j = self.index.mesh_vertex_pairs(
                ConePoints(pa.xy[sources], pa.cones[sources]), sources,
                ConePoints(np.ascontiguousarray(pa.xy[targets]),
                           np.ascontiguousarray(pa.cones[targets])), targets,
                cancelled=cancelled, threads=threads)
            free[i, j] = True

        def work(lo: int, hi: int) -> None:
            if free is None:
                _source_rows(pa, sources, rows, self.index.grid, targets, lo, hi, out)
            else:
                _source_rows_seen(pa, sources, rows, free, targets, lo, hi, out)

        run_chunked(len(targets), work, what='distances from sources', cancelled=cancelled,
                    threads=threads)
        return out

    def _checked(self, ps: PointSet, lean: bool = False) -> PointArrays:
        """
        Return the kernels' view of ``ps`` after checking that it fits this metric.

        The kernels index without bounds checks; ``lean``: a set without its table.
        """
        pa = ps.arrays
        n, r = len(pa.xy), len(self.reflex)
        ptr, idx = pa.vis_ptr, pa.vis_idx
        ok = (pa.xy.shape == (n, 2) and pa.cones.shape == (n, 5) and pa.on_reflex.shape == (n,)
              and ptr.shape == (n + 1,) and ptr[0] == 0 and np.all(np.diff(ptr) >= 0)
              and idx.shape == (ptr[-1],) and pa.vis_len.shape == idx.shape
              and (not len(idx) or (idx.min() >= 0 and idx.max() < r))
              and (not n or (pa.on_reflex.min() >= -1 and pa.on_reflex.max() < r))
              and pa.dist_to_reflex.shape == ((0, r) if lean else (n, r)))
        if not ok:
            raise ValueError('the point set does not belong to this metric')
        return pa

    def _matrix(self, pa: PointArrays, table, cancelled, progress,
                threads: int = 1) -> np.ndarray:
        """
        Return the distance matrix of ``pa``.

        ``table(lo, hi)`` gives rows lo..hi-1 of the distances to the reflex vertices.
        """
        n = len(pa.xy)
        out = np.empty((n, n), dtype=np.float64)
        # Row i computes n - i - 1 pairs: weight the progress by pairs.
        done = np.concatenate([[0.0], np.cumsum(np.arange(n - 1, -1, -1, dtype=np.float64))])
        report = None if progress is None else (
            lambda f: progress(done[round(f * n)] / max(done[-1], 1.0)))
        run_chunked(n, lambda lo, hi: _matrix_rows(pa, table(lo, hi), self.index.grid, lo, hi,
                                                   out),
                    what='distance matrix', cancelled=cancelled, progress=report,
                    threads=threads)
        run_chunked(n, lambda lo, hi: _mirror_rows(out, lo, hi), what='distance matrix',
                    cancelled=cancelled, first_chunk=MIRROR_TILE)
        return out

    def distances(self, ps: PointSet, i, j, *, cancelled: Cancelled | None = None,
                  threads: int = 1) -> np.ndarray:
        """
        Exact geodesic distances of the point pairs ``(i[k], j[k])`` of ``ps``.

        A lean set computes each pair from both points' visibility lists, in chunks that poll
        ``cancelled``.
        """
        i = np.ascontiguousarray(i, dtype=np.int64).ravel()
        j = np.ascontiguousarray(j, dtype=np.int64).ravel()
        n = len(ps.points)
        if i.shape != j.shape:
            raise ValueError('i and j must have the same length')
        if len(i) and (min(i.min(), j.min()) < 0 or max(i.max(), j.max()) >= n):
            raise IndexError(f'point indices must be in [0, {n})')
        out = np.empty(len(i), dtype=np.float64)
        if ps.lean:
            pa = self._checked(ps, lean=True)
            run_chunked(len(i), lambda lo, hi: _lean_pairs(i, j, pa, self.table,
                                                           self.index.grid, lo, hi, out),
                        what='distances', cancelled=cancelled, first_chunk=256,
                        threads=threads)
            return out
        pa = self._checked(ps)
        _pairs(i, j, pa, pa, self.index.grid, out)
        return out

    def path(self, ps: PointSet, i: int, j: int) -> np.ndarray:
        """Shortest collision-free polyline from point i to point j of ``ps``, (k, 2)."""
        return self.tour(ps, [i, j], closed=False)[1]

    def tour(self, ps: PointSet, order, *,
             closed: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """
        Exact leg lengths and the full collision-free path visiting the points of ``ps``.

        In ``order`` and returning to the first (with ``closed=False``: ending at the last).

        Raises ValueError if a leg is not reachable.
        """
        order = np.asarray(order, dtype=np.int64).ravel()
        if len(order) < 2:
            return np.zeros(0), ps.points[order[:1]].copy()
        nxt = np.roll(order, -1)
        if not closed:
            order, nxt = order[:-1], nxt[:-1]
        legs = self.distances(ps, order, nxt)
        bad = np.flatnonzero(~np.isfinite(legs))
        if len(bad):
            raise ValueError(f'point {nxt[bad[0]]} is not reachable from point '
                             f'{order[bad[0]]}')
        first = np.empty(len(order), dtype=np.int64)
        last = np.empty(len(order), dtype=np.int64)
        _leg_bends(self._checked(ps), self.table, order, nxt, legs, first, last)
        pts = ps.points
        return legs, self._polyline(pts[order[:1]], pts[order], pts[nxt], first, last)

    def _polyline(self, start: np.ndarray, a: np.ndarray, b: np.ndarray, first: np.ndarray,
                  last: np.ndarray) -> np.ndarray:
        """
        ``start`` followed by the legs ``a[k] -> b[k]``; see :func:`_legs_polyline`.

        Each bent from reflex vertex ``first[k]`` to ``last[k]`` (straight where -1).
        """
        args = (np.ascontiguousarray(a), np.ascontiguousarray(b), first, last,
                np.ascontiguousarray(self.map.vertices[self.reflex]), self.table, self.graph)
        count = _legs_polyline(*args, np.empty((0, 2)))
        out = np.empty((max(count, 0), 2))
        if count >= 0:
            count = _legs_polyline(*args, out)
        if count < 0:
            raise InvalidArraysError('broken shortest path between reflex vertices')
        return np.vstack([start, out])

    def closed_tour(self, points: np.ndarray, order, *,
                    closed: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """
        Exact leg lengths and the full path of the closed tour ``order`` through ``points``.

        Cheaper than a full :meth:`point_set` when only the tour is needed: legs whose straight
        segment is free cost one segment test; only the endpoints of the others are prepared.
        With ``closed=False`` the leg back to the first point is left out (an open path).
        """
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
        order = np.asarray(order, dtype=np.int64)
        nxt = np.roll(order, -1)
        first = order[:1]
        if not closed:
            order, nxt = order[:-1], nxt[:-1]
            if not len(order):
                return np.zeros(0), pts[first].copy()
        if closed and len(order) == 1:
            return np.zeros(1), pts[first].copy()
        cones = self.index.point_cones(pts)
        direct = self.index.segments_free(pts[order], pts[nxt], cones[order], cones[nxt])
        legs = np.linalg.norm(pts[order] - pts[nxt], axis=1)
        first_bend = np.full(len(order), -1, dtype=np.int64)
        last_bend = first_bend.copy()
        bent = np.flatnonzero(~direct)
        if len(bent):
            need = np.unique(np.concatenate([order[bent], nxt[bent]]))
            local = np.full(len(pts), -1, dtype=np.int64)
            local[need] = np.arange(len(need))
            sub = self.point_set(pts[need])
            ii, jj = local[order[bent]], local[nxt[bent]]
            legs[bent] = self.distances(sub, ii, jj)
            if not np.all(np.isfinite(legs[bent])):
                raise ValueError('the tour has a leg between unreachable points')
            f, la = np.empty(len(bent), dtype=np.int64), np.empty(len(bent), dtype=np.int64)
            _leg_bends(sub.arrays, self.table, ii, jj, legs[bent], f, la)
            first_bend[bent], last_bend[bent] = f, la
        return legs, self._polyline(pts[first], pts[order], pts[nxt], first_bend, last_bend)

    def tour_path(self, ps: PointSet, order, *, closed: bool = True) -> np.ndarray:
        """
        Return the closed polyline visiting the points in ``order`` and returning to the first.

        With ``closed=False``: the open polyline ending at the last point.
        """
        return self.tour(ps, order, closed=closed)[1]

    def kernel_view(self, ps: PointSet) -> PointArrays:
        """
        Return the arrays of ``ps`` for the distance kernels (:func:`pair_distance`), checked.

        Checked to belong to this metric (the kernels index without bounds checks).
        """
        return self._checked(ps)


@nb.njit(cache=True, nogil=True)
def _first_bad_edge(pts, src, dst, grid):
    """Index of the first edge ``src[k] - dst[k]`` not free and tangent at both ends, or -1."""
    for k in range(src.shape[0]):
        i, j = src[k], dst[k]
        dx = pts.xy[j, 0] - pts.xy[i, 0]
        dy = pts.xy[j, 1] - pts.xy[i, 1]
        ci = cone_of(pts.cones, i)
        cj = cone_of(pts.cones, j)
        if (dx == 0.0 and dy == 0.0) or not tangent_at(cj, dx, dy) \
                or not tangent_at(ci, -dx, -dy) \
                or not segment_free(pts.xy[i, 0], pts.xy[i, 1], pts.xy[j, 0], pts.xy[j, 1],
                                    ci, cj, grid):
            return k
    return -1


def _check_graph(graph: ReflexGraph, xy: np.ndarray, component: np.ndarray) -> None:
    """
    Refuse a graph that is not symmetric, has wrong lengths or joins two components.

    Its lengths must be the vertex distances and its edges must not join two free-space components.
    """
    src = np.repeat(np.arange(len(graph.start) - 1), np.diff(graph.start))
    dst = graph.index.astype(np.int64)
    if np.any(src == dst):
        _fail('the graph has a loop')
    if not np.allclose(graph.length, np.linalg.norm(xy[src] - xy[dst], axis=1),
                       rtol=LENGTH_RTOL, atol=0.0):
        _fail('graph edge lengths are not the distances of their vertices')
    if np.any(component[src] != component[dst]):
        _fail('a graph edge joins two free-space components')
    forward = np.lexsort((dst, src))
    backward = np.lexsort((src, dst))
    if not (np.array_equal(src[forward], dst[backward])
            and np.array_equal(dst[forward], src[backward])
            and np.array_equal(graph.length[forward], graph.length[backward])):
        _fail('the graph is not symmetric')


def _csr_graph(r: int, a: np.ndarray, b: np.ndarray, length: np.ndarray) -> ReflexGraph:
    """Symmetric CSR adjacency of the undirected edges ``a[k] - b[k]``."""
    src = np.concatenate([a, b])
    dst = np.concatenate([b, a])
    w = np.concatenate([length, length])
    order = np.lexsort((dst, src))
    start = np.zeros(r + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=r), out=start[1:])
    return ReflexGraph(start, np.ascontiguousarray(dst[order], dtype=np.int32),
                       np.ascontiguousarray(w[order], dtype=np.float64))
