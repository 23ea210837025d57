"""Exact geodesic (shortest collision-free) distances and paths in a polygonal domain.

Only reflex free-space corners can be interior points of a shortest path, and a shortest path
touches each such corner along lines tangent to the obstacle there. So the graph is the
*bitangent* visibility graph over reflex vertices, solved all-pairs with
:func:`scipy.sparse.csgraph.shortest_path`. An arbitrary free point ``p`` (a goal, a convex
vertex, a Steiner point) enters through the reflex vertices it sees along lines tangent at the
vertex; ``D_pt[p, v]`` is then the shortest distance from ``p`` arriving at ``v`` tangentially,
and the distance between two points is the direct segment if free, else
``min_v D_pt[p, v] + |v - q|`` over the tangent-visible vertices ``v`` of ``q``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time

import numba as nb
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from ..geometry.polygon_map import PolygonMap
from ..geometry.visibility import segment_free, VisibilityIndex


@dataclass(frozen=True, eq=False)
class PointSet:
    """Query points prepared for geodesic distances (see :meth:`GeodesicMetric.point_set`).

    Attributes
    ----------
    points:
        (n, 2) the points.
    cones:
        (n, 5) blocked cones of points on vertices or edges (see :mod:`.visibility`).
    vis_ptr, vis_idx, vis_len:
        CSR lists of the reflex vertices (indices into ``GeodesicMetric.reflex``) each point
        sees along a line tangent at the vertex, and the segment lengths.
    dist_to_reflex:
        (n, R) geodesic distance from each point to each reflex vertex, arriving tangentially.
    first_hop:
        (n, R) the first reflex vertex on that path (index into ``reflex``), -1 if unreachable.
    """

    points: np.ndarray
    cones: np.ndarray
    vis_ptr: np.ndarray
    vis_idx: np.ndarray
    vis_len: np.ndarray
    dist_to_reflex: np.ndarray
    first_hop: np.ndarray


@nb.njit(cache=True)
def _min_plus(vis_ptr, vis_idx, vis_len, vertex_dist):
    """dist[p, r] = min over visible u of len(p, u) + D[u, r], with the argmin u."""
    n = vis_ptr.shape[0] - 1
    r = vertex_dist.shape[0]
    dist = np.full((n, r), np.inf)
    hop = np.full((n, r), -1, dtype=np.int32)
    for p in range(n):
        for k in range(vis_ptr[p], vis_ptr[p + 1]):
            u = vis_idx[k]
            base = vis_len[k]
            row = vertex_dist[u]
            for t in range(r):
                d = base + row[t]
                if d < dist[p, t]:
                    dist[p, t] = d
                    hop[p, t] = u
    return dist, hop


@nb.njit(cache=True)
def pair_distance(i, j, pa, ca, da, pb, cb, vp, vi, vl, geom):
    """Geodesic distance from point i of set A to point j of set B, and the last vertex.

    ``pa, ca, da``: A's points, cones and dist_to_reflex; ``pb, cb, vp, vi, vl``: B's points,
    cones and tangent-visibility CSR. Returns ``(distance, last_reflex)`` with -1 for a direct
    segment.
    """
    best = np.inf
    last = -1
    for k in range(vp[j], vp[j + 1]):
        d = da[i, vi[k]] + vl[k]
        if d < best:
            best = d
            last = vi[k]
    direct = math.hypot(pa[i, 0] - pb[j, 0], pa[i, 1] - pb[j, 1])
    if best <= direct * (1.0 + 1e-12):
        return best, last
    ci = (ca[i, 0] != 0.0, ca[i, 1], ca[i, 2], ca[i, 3], ca[i, 4])
    cj = (cb[j, 0] != 0.0, cb[j, 1], cb[j, 2], cb[j, 3], cb[j, 4])
    if segment_free(pa[i, 0], pa[i, 1], pb[j, 0], pb[j, 1], ci, cj, geom):
        return direct, -1
    return best, last


@nb.njit(cache=True)
def _pairs(ii, jj, pa, ca, da, pb, cb, vp, vi, vl, geom):
    out = np.empty(ii.shape[0])
    last = np.empty(ii.shape[0], dtype=np.int64)
    for k in range(ii.shape[0]):
        out[k], last[k] = pair_distance(ii[k], jj[k], pa, ca, da, pb, cb, vp, vi, vl, geom)
    return out, last


@nb.njit(cache=True)
def _matrix(pa, ca, da, vp, vi, vl, geom):
    n = pa.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            d, _ = pair_distance(i, j, pa, ca, da, pa, ca, vp, vi, vl, geom)
            out[i, j] = d
            out[j, i] = d
    return out


@dataclass(eq=False)
class GeodesicMetric:
    """Exact geodesic metric of a :class:`PolygonMap`.

    Build it with :meth:`build`; query with :meth:`point_set`, :meth:`distance_matrix`,
    :meth:`distances` and :meth:`path`.
    """

    map: PolygonMap
    index: VisibilityIndex
    reflex: np.ndarray
    reflex_dist: np.ndarray
    reflex_pred: np.ndarray
    num_graph_edges: int
    timings: dict = field(default_factory=dict)

    @classmethod
    def build(cls, pmap: PolygonMap) -> 'GeodesicMetric':
        """Visibility graph over reflex vertices plus all-pairs shortest paths."""
        t0 = time.perf_counter()
        index = VisibilityIndex.build(pmap)
        reflex = np.flatnonzero(pmap.is_reflex)
        adj = index.bitangent_graph(reflex) if len(reflex) else np.zeros((0, 0), bool)
        t1 = time.perf_counter()
        ii, jj = np.nonzero(np.triu(adj, 1))
        pts = pmap.vertices[reflex]
        w = np.linalg.norm(pts[ii] - pts[jj], axis=1)
        graph = csr_matrix((w, (ii, jj)), shape=(len(reflex), len(reflex)))
        if len(reflex):
            dist, pred = shortest_path(graph, method='D', directed=False,
                                       return_predecessors=True)
        else:
            dist = np.zeros((0, 0))
            pred = np.zeros((0, 0), dtype=np.int32)
        t2 = time.perf_counter()
        return cls(map=pmap, index=index, reflex=reflex, reflex_dist=dist,
                   reflex_pred=pred.astype(np.int32), num_graph_edges=len(ii),
                   timings={'visibility_graph': t1 - t0, 'shortest_paths': t2 - t1})

    # ------------------------------------------------------------------ queries
    def point_set(self, points: np.ndarray) -> PointSet:
        """Prepare free points for distance queries (visibility to reflex vertices)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
        cones = self.index.point_cones(pts)
        vis = self.index.visible(pts, cones, self.reflex, tangent_at_target=True)
        # A point sitting on a reflex vertex reaches it at distance 0.
        rv = self.map.vertices[self.reflex]
        if len(self.reflex) and len(pts):
            on = np.flatnonzero(cones[:, 0] != 0)
            for i in on:
                d = np.linalg.norm(rv - pts[i], axis=1)
                k = int(np.argmin(d))
                if d[k] <= self.index.tolerance:
                    vis[i, k] = True
        rows, cols = np.nonzero(vis)
        ptr = np.zeros(len(pts) + 1, dtype=np.int64)
        np.add.at(ptr, rows + 1, 1)
        ptr = np.cumsum(ptr)
        lengths = np.linalg.norm(pts[rows] - rv[cols], axis=1) if len(rows) else np.zeros(0)
        cols = cols.astype(np.int64)
        if len(self.reflex):
            dist, hop = _min_plus(ptr, cols, lengths, self.reflex_dist)
        else:
            dist = np.zeros((len(pts), 0))
            hop = np.zeros((len(pts), 0), dtype=np.int32)
        return PointSet(points=pts, cones=cones, vis_ptr=ptr, vis_idx=cols, vis_len=lengths,
                        dist_to_reflex=dist, first_hop=hop)

    def distance_matrix(self, ps: PointSet) -> np.ndarray:
        """(n, n) exact geodesic distances between the points of ``ps`` (inf if unreachable)."""
        return _matrix(ps.points, ps.cones, ps.dist_to_reflex, ps.vis_ptr, ps.vis_idx,
                       ps.vis_len, self.index.geom)

    def distances(self, ps: PointSet, i, j) -> np.ndarray:
        """Exact geodesic distances of the point pairs ``(i[k], j[k])`` of ``ps``."""
        i = np.ascontiguousarray(i, dtype=np.int64)
        j = np.ascontiguousarray(j, dtype=np.int64)
        return self._pairs(ps, i, j)[0]

    def _pairs(self, ps, i, j):
        return _pairs(i, j, ps.points, ps.cones, ps.dist_to_reflex, ps.points, ps.cones,
                      ps.vis_ptr, ps.vis_idx, ps.vis_len, self.index.geom)

    def path(self, ps: PointSet, i: int, j: int) -> np.ndarray:
        """Shortest collision-free polyline from point i to point j of ``ps``, (k, 2)."""
        d, last = self._pairs(ps, np.array([i]), np.array([j]))
        if not np.isfinite(d[0]):
            raise ValueError(f'point {j} is not reachable from point {i}')
        a, b = ps.points[i], ps.points[j]
        if last[0] < 0:
            return np.array([a, b])
        first = int(ps.first_hop[i, last[0]])
        chain = [int(last[0])]
        while chain[-1] != first:
            chain.append(int(self.reflex_pred[first, chain[-1]]))
        pts = np.vstack([a, self.map.vertices[self.reflex[chain[::-1]]], b])
        # A point sitting on a reflex vertex would repeat it.
        keep = np.concatenate([[True], np.any(pts[1:] != pts[:-1], axis=1)])
        return pts[keep]

    def closed_tour(self, points: np.ndarray, order) -> tuple[np.ndarray, np.ndarray]:
        """Exact leg lengths and the full path of the closed tour ``order`` through ``points``.

        Cheaper than a full :meth:`point_set` when only the tour is needed: legs whose straight
        segment is free cost one segment test; only the endpoints of the others are prepared.
        """
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
        order = np.asarray(order, dtype=np.int64)
        nxt = np.roll(order, -1)
        cones = self.index.point_cones(pts)
        direct = self.index.segments_free(pts[order], pts[nxt], cones[order], cones[nxt])
        legs = np.linalg.norm(pts[order] - pts[nxt], axis=1)
        need = np.unique(np.concatenate([order[~direct], nxt[~direct]]))
        local = np.full(len(pts), -1, dtype=np.int64)
        local[need] = np.arange(len(need))
        sub = self.point_set(pts[need]) if len(need) else None
        if sub is not None:
            bent = np.flatnonzero(~direct)
            legs[bent] = self.distances(sub, local[order[bent]], local[nxt[bent]])
        parts = [pts[order[:1]]]
        for k, (a, b) in enumerate(zip(order, nxt)):
            if len(order) == 1:
                break
            if direct[k]:
                parts.append(pts[[b]])
            else:
                parts.append(self.path(sub, int(local[a]), int(local[b]))[1:])
        return legs, np.vstack(parts)

    def tour_path(self, ps: PointSet, order) -> np.ndarray:
        """Closed polyline visiting the points in ``order`` and returning to the first."""
        order = list(order)
        if len(order) == 1:
            return ps.points[order[:1]].copy()
        parts = [ps.points[order[:1]]]
        for a, b in zip(order, order[1:] + order[:1]):
            parts.append(self.path(ps, a, b)[1:])
        return np.vstack(parts)
