"""Tour improvement: 2-opt and Or-opt with neighbour lists, and an iterated local search.

Two distance sources share one kernel: Euclidean distances between points in R^m (``mode 0``,
the lifted goals) and exact geodesic distances evaluated lazily, pair by pair, only where a move
asks for them (``mode 1``, memoized in a matrix that starts at -1). The iterated local search
perturbs the tour by swapping two short adjacent segments (a double bridge, which 2-opt and
Or-opt cannot undo in one step), re-optimizes around the changed edges and keeps the result only
if the tour got shorter.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .geodesic import pair_distance

_EPS = 1e-10


@nb.njit(cache=True)
def _dist(a, b, dd):
    mode, coords, cache, pts, cones, dpt, vp, vi, vl, geom = dd
    if a == b:
        return 0.0
    if mode == 0:
        s = 0.0
        for k in range(coords.shape[1]):
            t = coords[a, k] - coords[b, k]
            s += t * t
        return math.sqrt(s)
    v = cache[a, b]
    if v >= 0.0:
        return v
    d, _ = pair_distance(a, b, pts, cones, dpt, pts, cones, vp, vi, vl, geom)
    cache[a, b] = d
    cache[b, a] = d
    return d


@nb.njit(cache=True)
def tour_length(tour, dd):
    """Length of the closed tour."""
    n = tour.shape[0]
    s = 0.0
    for i in range(n):
        s += _dist(tour[i], tour[(i + 1) % n], dd)
    return s


@nb.njit(cache=True)
def _reverse(tour, pos, i, j):
    """Reverse the cyclic run of positions i..j (inclusive), or its complement if shorter."""
    n = tour.shape[0]
    length = (j - i) % n + 1
    if 2 * length > n:
        i, j = (j + 1) % n, (i - 1) % n
        length = n - length
    for _ in range(length // 2):
        a = tour[i]
        b = tour[j]
        tour[i] = b
        pos[b] = i
        tour[j] = a
        pos[a] = j
        i = (i + 1) % n
        j = (j - 1) % n


@nb.njit(cache=True)
def _push(queue, inq, head_tail, c):
    if not inq[c]:
        inq[c] = True
        n = queue.shape[0]
        queue[head_tail[1] % n] = c
        head_tail[1] += 1


@nb.njit(cache=True)
def _try_2opt(a, tour, pos, neigh, dd, queue, inq, ht):
    n = tour.shape[0]
    for direction in range(2):
        pa = pos[a]
        b = tour[(pa + 1) % n] if direction == 0 else tour[(pa - 1) % n]
        dab = _dist(a, b, dd)
        for k in range(neigh.shape[1]):
            c = neigh[a, k]
            if c < 0:
                break
            dac = _dist(a, c, dd)
            g1 = dab - dac
            if g1 <= _EPS:
                break
            pc = pos[c]
            d = tour[(pc + 1) % n] if direction == 0 else tour[(pc - 1) % n]
            if c == b or d == a:
                continue
            delta = g1 + _dist(c, d, dd) - _dist(b, d, dd)
            if delta > _EPS:
                if direction == 0:
                    _reverse(tour, pos, (pa + 1) % n, pc)
                else:
                    _reverse(tour, pos, pa, (pc - 1) % n)
                for x in (a, b, c, d):
                    _push(queue, inq, ht, x)
                return delta
    return 0.0


@nb.njit(cache=True)
def _move_segment(tour, pos, i, seg_len, u, reverse):
    """Move the run of seg_len positions from i to just after city u, reversed if asked."""
    n = tour.shape[0]
    seg = np.empty(seg_len, dtype=tour.dtype)
    for k in range(seg_len):
        seg[k] = tour[(i + k) % n]
    if reverse:
        seg = seg[::-1].copy()
    out = np.empty(n, dtype=tour.dtype)
    w = 0
    start = (i + seg_len) % n
    for k in range(n - seg_len):
        c = tour[(start + k) % n]
        out[w] = c
        w += 1
        if c == u:
            for s in range(seg_len):
                out[w] = seg[s]
                w += 1
    for k in range(n):
        tour[k] = out[k]
        pos[out[k]] = k


@nb.njit(cache=True)
def _try_oropt(a, tour, pos, neigh, dd, queue, inq, ht, max_len):
    n = tour.shape[0]
    for seg_len in range(1, max_len + 1):
        if n < seg_len + 3:
            break
        i = pos[a]
        s1 = a
        s2 = tour[(i + seg_len - 1) % n]
        p = tour[(i - 1) % n]
        nx = tour[(i + seg_len) % n]
        removal = _dist(p, s1, dd) + _dist(s2, nx, dd) - _dist(p, nx, dd)
        if removal <= _EPS:
            continue
        for end in range(2):
            x = s1 if end == 0 else s2
            for k in range(neigh.shape[1]):
                c = neigh[x, k]
                if c < 0:
                    break
                if _dist(x, c, dd) >= removal:
                    break
                # c must lie outside the segment
                off = (pos[c] - i) % n
                if off < seg_len:
                    continue
                for side in range(2):
                    if side == 0:
                        u = c
                        w = tour[(pos[c] + 1) % n]
                    else:
                        w = c
                        u = tour[(pos[c] - 1) % n]
                    if ((pos[u] - i) % n) < seg_len or ((pos[w] - i) % n) < seg_len:
                        continue
                    duw = _dist(u, w, dd)
                    fwd = _dist(u, s1, dd) + _dist(s2, w, dd) - duw
                    rev = _dist(u, s2, dd) + _dist(s1, w, dd) - duw
                    add = min(fwd, rev)
                    if removal - add > _EPS:
                        _move_segment(tour, pos, i, seg_len, u, rev < fwd)
                        for y in (p, nx, s1, s2, u, w):
                            _push(queue, inq, ht, y)
                        return removal - add
    return 0.0


@nb.njit(cache=True)
def _local_search(tour, pos, neigh, dd, queue, inq, ht, max_len):
    """Run 2-opt + Or-opt from the queued cities until no move improves; return the gain."""
    n = tour.shape[0]
    gain = 0.0
    while ht[0] < ht[1]:
        a = queue[ht[0] % n]
        ht[0] += 1
        inq[a] = False
        g = _try_2opt(a, tour, pos, neigh, dd, queue, inq, ht)
        if g == 0.0:
            g = _try_oropt(a, tour, pos, neigh, dd, queue, inq, ht, max_len)
        if g > 0.0:
            gain += g
            _push(queue, inq, ht, a)
    return gain


@nb.njit(cache=True)
def _improve(tour, neigh, dd, kicks, max_seg, rand, kick_len):
    n = tour.shape[0]
    pos = np.empty(n, dtype=np.int64)
    for i in range(n):
        pos[tour[i]] = i
    queue = np.empty(n, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    ht = np.zeros(2, dtype=np.int64)
    for i in range(n):
        _push(queue, inq, ht, tour[i])
    _local_search(tour, pos, neigh, dd, queue, inq, ht, 3)
    if n < 8:
        return tour
    length = tour_length(tour, dd)
    best = tour.copy()
    for k in range(kicks):
        # Double bridge on a short stretch: ... p | B | C | q ... -> ... p | C | B | q ...
        i = rand[k, 0] % n
        lb = 1 + rand[k, 1] % max_seg
        lc = 1 + rand[k, 2] % max_seg
        if lb + lc > n - 2:
            continue
        p = tour[i]
        b0 = tour[(i + 1) % n]
        b1 = tour[(i + lb) % n]
        c0 = tour[(i + lb + 1) % n]
        c1 = tour[(i + lb + lc) % n]
        q = tour[(i + lb + lc + 1) % n]
        delta = (_dist(p, c0, dd) + _dist(c1, b0, dd) + _dist(b1, q, dd)
                 - _dist(p, b0, dd) - _dist(b1, c0, dd) - _dist(c1, q, dd))
        _move_segment(tour, pos, (i + 1) % n, lb, c1, False)
        for y in (p, b0, b1, c0, c1, q):
            _push(queue, inq, ht, y)
        new_length = length + delta - _local_search(tour, pos, neigh, dd, queue, inq, ht, kick_len)
        if new_length < length - _EPS:
            length = new_length
            best[:] = tour
        else:
            tour[:] = best
            for j in range(n):
                pos[tour[j]] = j
    return best


def improve_tour(order: np.ndarray, neighbours: np.ndarray, dd: tuple, *, kicks: int = 0,
                 seed: int = 0, max_segment: int = 50, kick_len: int = 3) -> np.ndarray:
    """Improve a closed tour by 2-opt + Or-opt, then ``kicks`` rounds of iterated local search.

    ``neighbours`` is an (n, K) array of candidate cities per city sorted by increasing
    distance (-1 padded); ``dd`` is the distance source (see :func:`euclidean_source`,
    :func:`geodesic_source`). The result is rotated to start where ``order`` starts.
    """
    tour = np.ascontiguousarray(order, dtype=np.int64).copy()
    n = len(tour)
    if n <= 3:
        return tour
    rng = np.random.default_rng(seed)
    rand = rng.integers(0, 2**31 - 1, size=(max(kicks, 0), 3), dtype=np.int64)
    max_seg = max(1, min(max_segment, n // 8))
    out = _improve(tour, np.ascontiguousarray(neighbours, dtype=np.int64), dd, int(kicks),
                   max_seg, rand, kick_len)
    start = int(np.flatnonzero(out == order[0])[0])
    return np.roll(out, -start)


_NO_GEOM = None


def euclidean_source(coords: np.ndarray) -> tuple:
    """Distance source over points in R^m."""
    z2 = np.zeros((1, 1))
    zi = np.zeros(1, dtype=np.int64)
    geom = (np.zeros(1), np.zeros(1), zi, zi, zi, zi, 0.0, 0.0, 1.0, 1, 1)
    return (0, np.ascontiguousarray(coords, dtype=float), z2, z2, np.zeros((1, 5)), z2, zi, zi,
            np.zeros(1), geom)


def geodesic_source(ps, geom, cache: np.ndarray | None = None) -> tuple:
    """Lazy exact geodesic distance source over a :class:`~.geodesic.PointSet`."""
    n = len(ps)
    if cache is None:
        cache = np.full((n, n), -1.0)
        np.fill_diagonal(cache, 0.0)
    return (1, np.zeros((1, 1)), cache, ps.points, ps.cones, ps.dist_to_reflex, ps.vis_ptr,
            ps.vis_idx, ps.vis_len, geom)


def source_length(order: np.ndarray, dd: tuple) -> float:
    """Closed-tour length of ``order`` under a distance source."""
    return float(tour_length(np.ascontiguousarray(order, dtype=np.int64), dd))
