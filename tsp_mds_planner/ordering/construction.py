"""
Classical initial tours: nearest neighbour, greedy edge and a Hilbert-curve order.

The benchmark's ``--ablation-init`` study starts the same iterated local search from these and
from the SOM tour, to measure what the SOM start contributes. Nearest neighbour and greedy edge
read a dense distance matrix (the exact geodesic goal matrix); the Hilbert order only needs the
2-D goal positions.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ['greedy_edge_tour', 'hilbert_order', 'nearest_neighbour_tour']

#: Bits per axis of the Hilbert curve's grid: 2^16 cells per side resolve millimetres on maps of
#: tens of kilometres; coincident cells only tie the sort, which stays stable.
HILBERT_BITS = 16


@nb.njit(cache=True, nogil=True)
def _nearest_neighbour(dist, first):
    """Tour from ``first`` always on to the nearest unvisited city (O(n^2))."""
    n = dist.shape[0]
    tour = np.empty(n, dtype=np.int64)
    visited = np.zeros(n, dtype=np.bool_)
    cur = first
    for i in range(n):
        tour[i] = cur
        visited[cur] = True
        best = np.inf
        nxt = -1
        row = dist[cur]
        for j in range(n):
            if not visited[j] and row[j] < best:
                best = row[j]
                nxt = j
        cur = nxt
    return tour


def nearest_neighbour_tour(dist: np.ndarray, first: int = 0) -> np.ndarray:
    """Nearest-neighbour tour of the (n, n) matrix ``dist`` starting at city ``first``."""
    d = np.ascontiguousarray(dist, dtype=float)
    if len(d) == 0:
        return np.zeros(0, dtype=np.int64)
    return _nearest_neighbour(d, int(first))


@nb.njit(cache=True, nogil=True, inline='always')
def _root(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@nb.njit(cache=True, nogil=True)
def _greedy_edge(dist, ei, ej):
    """
    Greedy matching of sorted candidate edges into paths, then the paths joined into a tour.

    The edges are ``(ei, ej)``; paths have degree <= 2 and no cycle, and are joined nearest end
    first.
    """
    n = dist.shape[0]
    parent = np.arange(n)
    adj = -np.ones((n, 2), dtype=np.int64)
    deg = np.zeros(n, dtype=np.int64)
    for e in range(ei.shape[0]):
        a = ei[e]
        b = ej[e]
        if deg[a] >= 2 or deg[b] >= 2:
            continue
        ra = _root(parent, a)
        rb = _root(parent, b)
        if ra == rb:
            continue
        parent[ra] = rb
        adj[a, deg[a]] = b
        deg[a] += 1
        adj[b, deg[b]] = a
        deg[b] += 1
    # Fragment ends (a lone city is both ends of its fragment); the matching has no cycle, so
    # there are at least two unless n == 1.
    ends = np.flatnonzero(deg < 2)
    used = np.zeros(n, dtype=np.bool_)
    tour = np.empty(n, dtype=np.int64)
    w = 0
    cur = ends[0] if ends.shape[0] else 0
    while True:
        # Walk the fragment from its end ``cur`` to the other end.
        prev = -1
        while True:
            tour[w] = cur
            w += 1
            used[cur] = True
            nxt = adj[cur, 0] if adj[cur, 0] != prev else adj[cur, 1]
            if nxt < 0 or used[nxt]:
                break
            prev = cur
            cur = nxt
        if w == n:
            break
        best = np.inf
        bi = -1
        row = dist[cur]
        for k in range(ends.shape[0]):
            c = ends[k]
            if not used[c] and row[c] < best:
                best = row[c]
                bi = c
        cur = bi
    return tour


def greedy_edge_tour(dist: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """
    Greedy-edge tour of the (n, n) matrix ``dist`` on the candidate edges of ``neighbours``.

    The candidate edges (each city to its (n, K) ``neighbours``, -1 padded) are taken shortest
    first while they keep every city at degree <= 2 and close no cycle; the resulting paths
    are joined into one tour, each time to the nearest free end of another path.
    """
    d = np.ascontiguousarray(dist, dtype=float)
    n = len(d)
    if n <= 3:
        return np.arange(n, dtype=np.int64)
    neigh = np.asarray(neighbours, dtype=np.int64)
    rows = np.repeat(np.arange(n), neigh.shape[1])
    cols = neigh.ravel()
    keep = cols >= 0
    lo = np.minimum(rows[keep], cols[keep])
    hi = np.maximum(rows[keep], cols[keep])
    pairs = np.unique(lo * n + hi)
    ei, ej = pairs // n, pairs % n
    order = np.argsort(d[ei, ej], kind='stable')
    return _greedy_edge(d, np.ascontiguousarray(ei[order]), np.ascontiguousarray(ej[order]))


def hilbert_order(points: np.ndarray, bits: int = HILBERT_BITS) -> np.ndarray:
    """Order of the (n, 2) ``points`` along a Hilbert curve over their bounding square."""
    pts = np.asarray(points, dtype=float)
    if len(pts) == 0:
        return np.zeros(0, dtype=np.int64)
    side = 1 << bits
    lo = pts.min(axis=0)
    extent = float(np.ptp(pts, axis=0).max()) or 1.0
    cells = np.minimum(((pts - lo) / extent * side).astype(np.int64), side - 1)
    x, y = cells[:, 0].copy(), cells[:, 1].copy()
    index = np.zeros(len(pts), dtype=np.int64)
    s = side >> 1
    while s > 0:
        rx = (x & s) > 0
        ry = (y & s) > 0
        index += s * s * ((3 * rx.astype(np.int64)) ^ ry.astype(np.int64))
        # Rotate the quadrant so the curve's sub-squares line up (the classic xy -> d map).
        flip = ~ry & rx
        x = np.where(flip, side - 1 - x, x)
        y = np.where(flip, side - 1 - y, y)
        swap = ~ry
        x, y = np.where(swap, y, x), np.where(swap, x, y)
        s >>= 1
    return np.argsort(index, kind='stable')
