"""Exact geodesic (shortest collision-free) distances and paths in a polygonal domain.

Only reflex free-space corners can be interior points of a shortest path, and a shortest path
touches each such corner along lines tangent to the obstacle there. So the graph is the
*bitangent* visibility graph over reflex vertices (sparse: its edges are few compared with the
R^2 vertex pairs), solved all-pairs by Dijkstra from every reflex vertex, O(R E log R). An
arbitrary free point ``p`` (a goal, a convex vertex, a Steiner point) enters through the reflex
vertices it sees along lines tangent at the vertex; ``D_pt[p, v]`` is then the shortest distance
from ``p`` arriving at ``v`` tangentially, and the distance between two points is the direct
segment if free, else ``min_v D_pt[p, v] + |v - q|`` over the tangent-visible vertices ``v`` of
``q``.

Every long loop is a numba kernel compiled without the GIL and called in row chunks, so the
stages can be cancelled (``cancelled`` callbacks raise
:class:`~tsp_mds_planner.errors.PrecomputeCancelled`) and report progress.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time
from typing import Mapping, NamedTuple, NoReturn

import numba as nb
import numpy as np

from ..chunked import Cancelled, check_cancelled, Progress, run_chunked
from ..errors import InvalidArraysError
from ..geometry.polygon_map import PolygonMap
from ..geometry.visibility import cone_of, KnownPairs, segment_free, tangent_at, VisibilityIndex

#: Predecessor of a vertex without one (the source itself, or unreachable), as
#: :func:`scipy.sparse.csgraph.shortest_path` writes it.
NO_PREDECESSOR = -9999
#: A path through a vertex lying exactly on the straight segment is as long as the segment up
#: to rounding; within this relative margin the bent path is taken without a segment test.
DIRECT_TIE = 1e-12
#: Relative tolerance of the checks of loaded arrays (sums of the same float64 lengths taken in
#: another order differ by far less).
ARRAY_RTOL = 1e-9
#: Share of :meth:`GeodesicMetric.build`'s progress given to the visibility graph (it takes
#: roughly this share of the time on dense maps); shortest paths get the rest.
VISIBILITY_PROGRESS_SHARE = 0.2
#: Rows of the distance matrix checked at once by :meth:`GeodesicMetric.from_arrays` (bounds
#: its temporaries to a few MB).
_CHECK_ROWS = 256
#: Children per node of Dijkstra's heap: a 4-ary heap is half as deep as a binary one and a
#: node's children share a cache line of keys (with int32 neighbour indices 1.3x faster than a
#: binary heap on dense grids).
HEAP_ARITY = 4
#: Rows of a tile of the distance matrix mirrored at once (a 64 x 64 float64 tile is 32 KiB and
#: stays in the L1/L2 cache while its transpose is written).
MIRROR_TILE = 64


class ReflexGraph(NamedTuple):
    """Undirected weighted graph in CSR form: the neighbours of ``u`` are
    ``index[start[u]:start[u + 1]]`` at lengths ``length[start[u]:start[u + 1]]``."""

    start: np.ndarray
    index: np.ndarray
    length: np.ndarray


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
    """Query points prepared for geodesic distances (see :meth:`GeodesicMetric.point_set`).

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
        (n, R) geodesic distance from each point to each reflex vertex, arriving tangentially.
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
        """The kernels' view of the point set."""
        return PointArrays(self.points, self.cones, self.on_reflex, self.vis_ptr, self.vis_idx,
                           self.vis_len, self.dist_to_reflex)


# ---------------------------------------------------------------------------------- kernels
@nb.njit(cache=True, nogil=True, inline='always')
def _heap_up(heap, hkey, pos, i, node, k):
    """Place ``node`` with key ``k`` at heap slot i or above (min-heap of arity
    :data:`HEAP_ARITY`; the keys are kept next to the nodes so comparisons read one
    contiguous array)."""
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
def dijkstra_rows(graph, lo, hi, dist, pred):
    """Single-source shortest paths from every source ``lo..hi-1``, into rows of dist / pred.

    Dijkstra with an indexed :data:`HEAP_ARITY`-ary heap (decrease-key, so the heap never
    holds more than the R nodes). Unreached nodes keep ``inf`` and :data:`NO_PREDECESSOR`.
    """
    r = dist.shape[1]
    heap = np.empty(r, dtype=np.int32)
    hkey = np.empty(r, dtype=np.float64)
    # pos[v]: slot of v in the heap; -1 not yet reached, -2 settled.
    pos = np.empty(r, dtype=np.int32)
    for s in range(lo, hi):
        key = dist[s]
        prow = pred[s]
        key[:] = np.inf
        prow[:] = NO_PREDECESSOR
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
                    prow[v] = u
                    slot = pos[v]
                    if slot == -1:
                        slot = size
                        size += 1
                    _heap_up(heap, hkey, pos, slot, v, nd)


@nb.njit(cache=True, nogil=True)
def _min_plus_rows(pa, reflex_dist, lo, hi, table):
    """``table[p - lo, t]`` = min over visible u of len(p, u) + D[u, t], for p in lo..hi-1."""
    for p in range(lo, hi):
        row = table[p - lo]
        row[:] = np.inf
        for k in range(pa.vis_ptr[p], pa.vis_ptr[p + 1]):
            base = pa.vis_len[k]
            via = reflex_dist[pa.vis_idx[k]]
            for t in range(row.shape[0]):
                row[t] = min(row[t], base + via[t])


@nb.njit(cache=True, nogil=True, inline='always')
def _bent_distance(row, j, b):
    """Shortest distance from a point with distances ``row`` to the reflex vertices to point
    j of ``b`` over the reflex vertices j sees (the value only: tracking the argmin too makes
    the loop twice as slow)."""
    best = np.inf
    for k in range(b.vis_ptr[j], b.vis_ptr[j + 1]):
        d = row[b.vis_idx[k]] + b.vis_len[k]
        if d < best:
            best = d
    return best


@nb.njit(cache=True, nogil=True, inline='always')
def _decided_blocked(i, j, a, b, dx, dy, ci, cj):
    """True if the segment from point i of ``a`` to point j of ``b`` is known to be blocked.

    When an end sits exactly on a reflex vertex and the line is tangent there, the point
    set's visibility rows already tested this very segment; had it been free, the bent
    distance would not exceed the direct one. Only call this when it does.
    """
    if b.on_reflex[j] >= 0 and tangent_at(cj, dx, dy):
        return True
    return a.on_reflex[i] >= 0 and tangent_at(ci, -dx, -dy)


@nb.njit(cache=True, nogil=True, inline='always')
def pair_distance(i, j, a, b, grid):
    """Geodesic distance from point i of set ``a`` to point j of set ``b``.

    ``a``, ``b`` are :class:`PointArrays`; ``grid`` the map's :class:`EdgeGrid`. The result
    is the direct length when the straight segment is free and shorter, else the bent
    distance through the reflex vertices j sees (inf if there is none). Inlined into its
    callers: as a call, passing the two point sets and the grid (a dozen arrays) cost more
    than the pair itself on the sparse metric's evaluations (about 10 % of its kicks).
    """
    best = _bent_distance(a.dist_to_reflex[i], j, b)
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


@nb.njit(cache=True, nogil=True)
def _pairs(ii, jj, a, b, grid, out):
    for k in range(ii.shape[0]):
        out[k] = pair_distance(ii[k], jj[k], a, b, grid)


@nb.njit(cache=True, nogil=True)
def _matrix_rows(a, table, grid, lo, hi, out):
    """Upper triangle of the distance matrix, rows lo..hi-1; ``table[i - lo]`` holds point i's
    distances to the reflex vertices.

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
def _leg_bends(pa, reflex_dist, ii, jj, dist, first, last):
    """First and last reflex vertex of the shortest path of every leg ``ii[k] -> jj[k]`` of
    length ``dist[k]``, or -1 and -1 where it is the straight segment.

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
            d = pa.vis_len[t] + reflex_dist[pa.vis_idx[t], arg]
            if d < best:
                best = d
                first[k] = pa.vis_idx[t]


@nb.njit(cache=True, nogil=True)
def _legs_polyline(a, b, first, last, reflex_xy, reflex_pred, out):
    """Write the legs ``a[k] -> b[k]`` one after another into ``out``, each without its start:
    the chain of reflex vertices from ``first[k]`` to ``last[k]`` (none if -1), then ``b[k]``;
    a point equal to the one before it in its leg is left out.

    Returns the number of points written (with ``out`` too short: counted only), or -1 for
    broken predecessors, -2 for a cycle.
    """
    r = reflex_pred.shape[0]
    chain = np.empty(r, dtype=np.int64)
    w = 0
    for k in range(a.shape[0]):
        m = 0
        if last[k] >= 0:
            s = first[k]
            chain[0] = last[k]
            m = 1
            # A shortest path visits each reflex vertex at most once: the bound keeps corrupt
            # predecessors from looping forever.
            while chain[m - 1] != s:
                if m == r:
                    return -2
                p = reflex_pred[s, chain[m - 1]]
                if p < 0 or p >= r:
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
def _check_trees(dist, pred, xy, lo, hi):
    """First violation ``(source, target, code)`` of the shortest-path trees of rows lo..hi-1,
    or ``(-1, -1, 0)``.

    Codes: 1 predecessor out of range, 2 a predecessor exactly where the distance is infinite
    or on the diagonal (and none elsewhere), 3 a cycle, 4 ``dist[s, t]`` is not
    ``dist[s, pred] + |pred - t|``.
    """
    r = dist.shape[1]
    state = np.zeros(r, dtype=np.int8)
    chain = np.empty(r, dtype=np.int64)
    for s in range(lo, hi):
        for t in range(r):
            p = pred[s, t]
            if p == NO_PREDECESSOR:
                if t != s and np.isfinite(dist[s, t]):
                    return s, t, 2
                continue
            if p < 0 or p >= r:
                return s, t, 1
            if t == s or not np.isfinite(dist[s, t]):
                return s, t, 2
            step = math.hypot(xy[t, 0] - xy[p, 0], xy[t, 1] - xy[p, 1])
            if not abs(dist[s, p] + step - dist[s, t]) <= ARRAY_RTOL * dist[s, t]:
                return s, t, 4
        # 0 unknown, 1 on the chain being followed, 2 leads to s.
        state[:] = 0
        state[s] = 2
        for t in range(r):
            if state[t] != 0 or pred[s, t] == NO_PREDECESSOR:
                continue
            n = 0
            u = t
            while state[u] == 0 and pred[s, u] != NO_PREDECESSOR:
                state[u] = 1
                chain[n] = u
                n += 1
                u = pred[s, u]
            if state[u] == 1:
                return s, u, 3
            for m in range(n):
                state[chain[m]] = 2
    return -1, -1, 0


#: Messages of :func:`_check_trees`' violation codes.
_TREE_PROBLEMS = {1: 'a predecessor is out of range',
                  2: 'predecessors must be given exactly for reachable vertices other than the '
                     'source',
                  3: 'the predecessors contain a cycle',
                  4: 'a distance is not its predecessor\'s distance plus the last step'}


def _fail(problem: str) -> NoReturn:
    raise InvalidArraysError(f'geodesic metric arrays: {problem}')


# ------------------------------------------------------------------------------ the metric
@dataclass(eq=False)
class GeodesicMetric:
    """Exact geodesic metric of a :class:`PolygonMap`.

    Build it with :meth:`build` (or restore it with :meth:`from_arrays`); query with
    :meth:`point_set`, :meth:`distance_matrix`, :meth:`distances` and :meth:`path`, or get a
    whole matrix with the leaner :meth:`point_distance_matrix`.

    Attributes
    ----------
    reflex:
        (R,) map vertex indices of the reflex vertices.
    reflex_dist:
        (R, R) float64 shortest distances between reflex vertices over paths tangent at
        every vertex (the bitangent graph's; inf between components). These are the
        geodesics wherever the queries use them: between interior bends of a path.
    reflex_pred:
        (R, R) int32: ``reflex_pred[s, t]`` is the vertex before ``t`` on the shortest path
        from ``s`` (:data:`NO_PREDECESSOR` for ``t == s`` and unreachable ``t``).
    num_graph_edges:
        Edges of the bitangent visibility graph.
    timings:
        Seconds of the ``visibility_graph`` and ``shortest_paths`` stages.
    graph:
        The bitangent visibility graph (positions in ``reflex``) when built here, None when
        restored; it spares point sets on reflex vertices most of their segment tests.
    """

    map: PolygonMap
    index: VisibilityIndex
    reflex: np.ndarray
    reflex_dist: np.ndarray
    reflex_pred: np.ndarray
    num_graph_edges: int
    timings: dict = field(default_factory=dict)
    graph: ReflexGraph | None = None

    @classmethod
    def build(cls, pmap: PolygonMap, *, cancelled: Cancelled | None = None,
              progress: Progress | None = None) -> 'GeodesicMetric':
        """Visibility graph over reflex vertices plus all-pairs shortest paths.

        Parameters
        ----------
        pmap:
            The map.
        cancelled:
            Polled every few tens of milliseconds of work; when it returns True,
            :class:`~tsp_mds_planner.errors.PrecomputeCancelled` is raised.
        progress:
            Called with the fraction of the build done (the visibility graph is the first
            :data:`VISIBILITY_PROGRESS_SHARE` of it).
        """
        def scaled(lo, hi):
            return None if progress is None else (lambda f: progress(lo + (hi - lo) * f))

        t0 = time.perf_counter()
        index = VisibilityIndex.build(pmap)
        reflex = np.flatnonzero(pmap.is_reflex).astype(np.int64)
        a, b = index.bitangent_edges(reflex, cancelled=cancelled,
                                     progress=scaled(0.0, VISIBILITY_PROGRESS_SHARE))
        t1 = time.perf_counter()
        pts = pmap.vertices[reflex]
        graph = _csr_graph(len(reflex), a, b, np.linalg.norm(pts[a] - pts[b], axis=1))
        r = len(reflex)
        dist = np.empty((r, r), dtype=np.float64)
        pred = np.empty((r, r), dtype=np.int32)
        run_chunked(r, lambda lo, hi: dijkstra_rows(graph, lo, hi, dist, pred),
                    what='shortest paths', cancelled=cancelled,
                    progress=scaled(VISIBILITY_PROGRESS_SHARE, 1.0))
        t2 = time.perf_counter()
        return cls(map=pmap, index=index, reflex=reflex, reflex_dist=dist, reflex_pred=pred,
                   num_graph_edges=len(a),
                   timings={'visibility_graph': t1 - t0, 'shortest_paths': t2 - t1},
                   graph=graph)

    # ------------------------------------------------------------------- save and load
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain numeric arrays of the metric (savable with :func:`numpy.savez`, no pickle).

        :meth:`from_arrays` restores the metric from them and the same map.
        """
        return {'reflex': np.asarray(self.reflex, dtype=np.int64),
                'reflex_dist': np.asarray(self.reflex_dist, dtype=np.float64),
                'reflex_pred': np.asarray(self.reflex_pred, dtype=np.int32),
                'num_graph_edges': np.array(self.num_graph_edges, dtype=np.int64)}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], pmap: PolygonMap, *,
                    cancelled: Cancelled | None = None) -> 'GeodesicMetric':
        """Restore a metric saved with :meth:`to_arrays` for the map ``pmap``.

        Every invariant the queries rely on is checked: the reflex vertices are the map's,
        shapes and dtypes, distances non-negative, symmetric, zero on the diagonal, finite
        exactly between the vertices of one connected part of the bitangent graph (never
        between free-space components), predecessors in range (or :data:`NO_PREDECESSOR`
        exactly where there is none) forming a shortest-path tree (acyclic, lengths adding
        up) from every source.

        Raises
        ------
        InvalidArraysError
            Naming the first violated invariant.
        """
        missing = {'reflex', 'reflex_dist', 'reflex_pred', 'num_graph_edges'} - set(arrays)
        if missing:
            _fail(f'missing {sorted(missing)}')
        reflex = np.asarray(arrays['reflex'])
        dist = np.asarray(arrays['reflex_dist'])
        pred = np.asarray(arrays['reflex_pred'])
        edges = np.asarray(arrays['num_graph_edges'])
        expected = np.flatnonzero(pmap.is_reflex)
        if reflex.dtype.kind not in 'iu' or reflex.shape != expected.shape \
                or not np.array_equal(reflex, expected):
            _fail('reflex vertices differ from the map\'s')
        r = len(expected)
        if dist.dtype != np.float64 or dist.shape != (r, r):
            _fail(f'reflex_dist must be float64 of shape {(r, r)}, got {dist.dtype} '
                  f'{dist.shape}')
        if pred.dtype.kind not in 'iu' or pred.shape != (r, r):
            _fail(f'reflex_pred must be integer of shape {(r, r)}, got {pred.dtype} '
                  f'{pred.shape}')
        if edges.shape != () or edges.dtype.kind not in 'iu' or not 0 <= int(edges) <= r * r:
            _fail('num_graph_edges must be an integer in [0, R^2]')
        if r and (np.any(pred >= r) or np.any((pred < 0) & (pred != NO_PREDECESSOR))):
            _fail(f'predecessors must be in [0, {r}) or {NO_PREDECESSOR}')
        dist = np.ascontiguousarray(dist)
        pred = np.ascontiguousarray(pred, dtype=np.int32)
        comp = pmap.component_of_vertex[expected]
        # Reflex vertices are joined by finite distances exactly when they are in the same
        # connected part of the graph, which lies within one free-space component (a very
        # flat reflex corner may see no other vertex along its few tangent directions and
        # form a part of its own). Label every vertex by its part's first vertex.
        label = np.empty(r, dtype=np.int64)
        for lo in range(0, r, _CHECK_ROWS):
            label[lo:lo + _CHECK_ROWS] = np.argmax(np.isfinite(dist[lo:lo + _CHECK_ROWS]), axis=1)
        if r and np.any(comp[label] != comp):
            _fail('a finite distance joins two free-space components')
        for lo in range(0, r, _CHECK_ROWS):
            check_cancelled(cancelled, 'loading the geodesic metric')
            block = dist[lo:lo + _CHECK_ROWS]
            if np.isnan(block).any() or (block < 0).any():
                _fail('distances must be non-negative numbers')
            same = label[lo:lo + _CHECK_ROWS, None] == label[None, :]
            if not np.array_equal(np.isfinite(block), same):
                _fail('finite distances must join exactly the vertices of one connected part '
                      'of the graph')
            mirror = dist[:, lo:lo + _CHECK_ROWS].T
            if not np.allclose(block, mirror, rtol=ARRAY_RTOL, atol=0.0):
                _fail('distances are not symmetric')
        if r and np.any(np.diagonal(dist) != 0):
            _fail('distances from a vertex to itself must be 0')
        xy = np.ascontiguousarray(pmap.vertices[expected])

        def check(lo, hi):
            s, t, code = _check_trees(dist, pred, xy, lo, hi)
            if code:
                _fail(f'{_TREE_PROBLEMS[code]} (source {s}, target {t})')

        run_chunked(r, check, what='loading the geodesic metric', cancelled=cancelled)
        return cls(map=pmap, index=VisibilityIndex.build(pmap), reflex=expected.astype(np.int64),
                   reflex_dist=dist, reflex_pred=pred, num_graph_edges=int(edges), timings={})

    # ------------------------------------------------------------------------- queries
    def point_set(self, points: np.ndarray, *, cancelled: Cancelled | None = None,
                  progress: Progress | None = None) -> PointSet:
        """Prepare free points for distance queries (visibility to reflex vertices).

        ``cancelled`` and ``progress`` as in :meth:`build`; the visibility rows are the first
        half of the progress, the distances to the reflex vertices the second.
        """
        half = None if progress is None else (lambda f: progress(0.5 * f))
        ps = self._prepare(points, np.empty((len(np.reshape(points, (-1, 2))),
                                             len(self.reflex))), cancelled, half)
        n, r = ps.dist_to_reflex.shape
        if n and r:
            pa = self._checked(ps)
            rest = None if progress is None else (lambda f: progress(0.5 + 0.5 * f))
            run_chunked(n, lambda lo, hi: _min_plus_rows(pa, self.reflex_dist, lo, hi,
                                                         ps.dist_to_reflex[lo:hi]),
                        what='distances to reflex vertices', cancelled=cancelled,
                        progress=rest)
        elif n:
            ps.dist_to_reflex[:] = np.inf
        return ps

    def _prepare(self, points, table: np.ndarray, cancelled, progress) -> PointSet:
        """A point set with its visibility lists; ``table`` becomes its ``dist_to_reflex``
        (left unfilled)."""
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
            if self.graph is not None and np.any(on_reflex >= 0):
                known = KnownPairs(on_reflex, self.graph.start, self.graph.index)
            vis = self.index.visible(pts, cones, self.reflex, tangent_at_target=True,
                                     known=known, cancelled=cancelled, progress=progress)
            # A point sitting on a reflex vertex reaches it at (nearly) distance 0.
            near = np.flatnonzero((gap <= self.index.tolerance) & (slot[nearest] >= 0))
            vis[near, slot[nearest[near]]] = True
            rows, cols = np.nonzero(vis)
            del vis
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
        """(n, n) exact geodesic distances between the points of ``ps`` (inf if unreachable).

        ``cancelled`` and ``progress`` as in :meth:`build`.
        """
        pa = self._checked(ps)
        return self._matrix(pa, lambda lo, hi: pa.dist_to_reflex[lo:hi], cancelled, progress)

    def point_distance_matrix(self, points: np.ndarray, *, cancelled: Cancelled | None = None,
                              progress: Progress | None = None) -> np.ndarray:
        """(n, n) exact geodesic distances between ``points``, as
        ``distance_matrix(point_set(points))`` but without holding the (n, R) table of
        distances to the reflex vertices: it is computed a chunk of rows at a time. For the
        CDT vertices of a large map this saves ``8 n R`` bytes of peak memory.

        ``cancelled`` and ``progress`` as in :meth:`build` (visibility is the first half).
        """
        half = None if progress is None else (lambda f: progress(0.5 * f))
        r = len(self.reflex)
        ps = self._prepare(points, np.empty((0, r)), cancelled, half)
        pa = self._checked(ps, table=False)

        def table(lo, hi):
            rows = np.empty((hi - lo, r))
            if r:
                _min_plus_rows(pa, self.reflex_dist, lo, hi, rows)
            else:
                rows[:] = np.inf
            return rows

        rest = None if progress is None else (lambda f: progress(0.5 + 0.5 * f))
        return self._matrix(pa, table, cancelled, rest)

    def _checked(self, ps: PointSet, table: bool = True) -> PointArrays:
        """The kernels' view of ``ps`` after checking that it fits this metric (the kernels
        index without bounds checks)."""
        pa = ps.arrays
        n, r = len(pa.xy), len(self.reflex)
        ptr, idx = pa.vis_ptr, pa.vis_idx
        ok = (pa.xy.shape == (n, 2) and pa.cones.shape == (n, 5) and pa.on_reflex.shape == (n,)
              and ptr.shape == (n + 1,) and ptr[0] == 0 and np.all(np.diff(ptr) >= 0)
              and idx.shape == (ptr[-1],) and pa.vis_len.shape == idx.shape
              and (not len(idx) or (idx.min() >= 0 and idx.max() < r))
              and (not n or (pa.on_reflex.min() >= -1 and pa.on_reflex.max() < r))
              and pa.dist_to_reflex.shape == ((n, r) if table else (0, r)))
        if not ok:
            raise ValueError('the point set does not belong to this metric')
        return pa

    def _matrix(self, pa: PointArrays, table, cancelled, progress) -> np.ndarray:
        """The distance matrix of ``pa``; ``table(lo, hi)`` gives rows lo..hi-1 of the
        distances to the reflex vertices."""
        n = len(pa.xy)
        out = np.empty((n, n), dtype=np.float64)
        # Row i computes n - i - 1 pairs: weight the progress by pairs.
        done = np.concatenate([[0.0], np.cumsum(np.arange(n - 1, -1, -1, dtype=np.float64))])
        report = None if progress is None else (
            lambda f: progress(done[round(f * n)] / max(done[-1], 1.0)))
        run_chunked(n, lambda lo, hi: _matrix_rows(pa, table(lo, hi), self.index.grid, lo, hi,
                                                   out),
                    what='distance matrix', cancelled=cancelled, progress=report)
        run_chunked(n, lambda lo, hi: _mirror_rows(out, lo, hi), what='distance matrix',
                    cancelled=cancelled, first_chunk=MIRROR_TILE)
        return out

    def distances(self, ps: PointSet, i, j) -> np.ndarray:
        """Exact geodesic distances of the point pairs ``(i[k], j[k])`` of ``ps``."""
        i = np.ascontiguousarray(i, dtype=np.int64).ravel()
        j = np.ascontiguousarray(j, dtype=np.int64).ravel()
        n = len(ps.points)
        if i.shape != j.shape:
            raise ValueError('i and j must have the same length')
        if len(i) and (min(i.min(), j.min()) < 0 or max(i.max(), j.max()) >= n):
            raise IndexError(f'point indices must be in [0, {n})')
        out = np.empty(len(i), dtype=np.float64)
        pa = self._checked(ps)
        _pairs(i, j, pa, pa, self.index.grid, out)
        return out

    def path(self, ps: PointSet, i: int, j: int) -> np.ndarray:
        """Shortest collision-free polyline from point i to point j of ``ps``, (k, 2)."""
        return self.tour(ps, [i, j], closed=False)[1]

    def tour(self, ps: PointSet, order, *,
             closed: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Exact leg lengths and the full collision-free path visiting the points of ``ps``
        in ``order`` and returning to the first (with ``closed=False``: ending at the last).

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
        _leg_bends(ps.arrays, self.reflex_dist, order, nxt, legs, first, last)
        pts = ps.points
        return legs, self._polyline(pts[order[:1]], pts[order], pts[nxt], first, last)

    def _polyline(self, start: np.ndarray, a: np.ndarray, b: np.ndarray, first: np.ndarray,
                  last: np.ndarray) -> np.ndarray:
        """``start`` followed by the legs ``a[k] -> b[k]`` bent from reflex vertex
        ``first[k]`` to ``last[k]`` (straight where -1); see :func:`_legs_polyline`."""
        args = (np.ascontiguousarray(a), np.ascontiguousarray(b), first, last,
                np.ascontiguousarray(self.map.vertices[self.reflex]), self.reflex_pred)
        count = _legs_polyline(*args, np.empty((0, 2)))
        out = np.empty((max(count, 0), 2))
        if count >= 0:
            count = _legs_polyline(*args, out)
        if count < 0:
            what = 'broken' if count == -1 else 'cyclic'
            raise InvalidArraysError(f'{what} shortest path between reflex vertices')
        return np.vstack([start, out])

    def closed_tour(self, points: np.ndarray, order, *,
                    closed: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Exact leg lengths and the full path of the closed tour ``order`` through ``points``.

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
            _leg_bends(sub.arrays, self.reflex_dist, ii, jj, legs[bent], f, la)
            first_bend[bent], last_bend[bent] = f, la
        return legs, self._polyline(pts[first], pts[order], pts[nxt], first_bend, last_bend)

    def tour_path(self, ps: PointSet, order, *, closed: bool = True) -> np.ndarray:
        """Closed polyline visiting the points in ``order`` and returning to the first
        (with ``closed=False``: the open polyline ending at the last point)."""
        return self.tour(ps, order, closed=closed)[1]

    def kernel_view(self, ps: PointSet) -> PointArrays:
        """The arrays of ``ps`` for the distance kernels (:func:`pair_distance`), checked to
        belong to this metric (the kernels index without bounds checks)."""
        return self._checked(ps)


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
