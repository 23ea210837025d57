"""
Tour improvement: 2-opt and Or-opt with neighbour lists, and an iterated local search.

The kernels read distances through :func:`city_distance`, resolved at compile time by the type
of the distance argument: a dense matrix (distances in R^m between lifted goals, or exact
geodesics), or another metric that registers its own implementation with
:func:`numba.extending.overload` (the memoized exact geodesics of
:mod:`~tsp_mds_planner.ordering.sparse_metric`, for goal sets too large for a matrix). Up to
a few thousand goals the matrix is deliberate: with distances computed lazily inside the
kernel, every lookup was several times slower, which cost more than the exact goal matrix
itself (e.g. 48 ms for 568 goals on h2). The iterated local search perturbs the tour by
swapping two adjacent segments (a double bridge, which 2-opt and Or-opt cannot undo in one step),
re-optimizes around the changed edges and keeps the result unless it got longer.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import numba as nb
from numba import types
from numba.extending import overload
import numpy as np

from ..chunked import run_until_done
from ..errors import PlanCancelled, PrecomputeCancelled

_EPS = 1e-10


def city_distance(a, b, dist):
    """
    Distance from city ``a`` to city ``b`` under ``dist``, inside the kernels.

    Only its numba implementations run: ``dist[a, b]`` for a 2-D array here; other metrics
    add theirs with ``numba.extending.overload(city_distance)``.
    """
    return dist[a, b]


@overload(city_distance, inline='always')
def _matrix_distance(a, b, dist):
    if isinstance(dist, types.Array) and dist.ndim == 2:
        return lambda a, b, dist: dist[a, b]
    return None


def city_lower_bound(a, b, dist):
    """
    Return a lower bound of :func:`city_distance` ``(a, b, dist)``, inside the kernels.

    The moves test it before they read a distance that can only make a move worse: where the
    bound already rules the move out, the exact distance is not needed (a lookup, or a pair
    evaluation, saved). A matrix's bound is its entry; other metrics overload it with a cheap
    bound. The bound never decides a move the exact distance would not: it rules a move out
    only where the exact test fails too (floating-point sums are monotonic in each term).
    """
    return dist[a, b]


@overload(city_lower_bound, inline='always')
def _matrix_lower_bound(a, b, dist):
    if isinstance(dist, types.Array) and dist.ndim == 2:
        return lambda a, b, dist: dist[a, b]
    return None


_dist = city_distance  # the kernels' short names
_bound = city_lower_bound


@nb.njit(cache=True, nogil=True)
def _tour_length(tour, dist):
    """Length of the closed tour."""
    n = tour.shape[0]
    s = 0.0
    for i in range(n):
        s += _dist(tour[i], tour[(i + 1) % n], dist)
    return s


@nb.njit(cache=True, nogil=True, inline='always')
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


@nb.njit(cache=True, nogil=True, inline='always')
def _push(queue, inq, head_tail, c):
    if not inq[c]:
        inq[c] = True
        n = queue.shape[0]
        queue[head_tail[1] % n] = c
        head_tail[1] += 1


@nb.njit(cache=True, nogil=True, inline='always')
def _try_2opt(a, tour, pos, neigh, ndist, dist, queue, inq, ht):
    n = tour.shape[0]
    for direction in range(2):
        pa = pos[a]
        b = tour[(pa + 1) % n] if direction == 0 else tour[(pa - 1) % n]
        dab = _dist(a, b, dist)
        for k in range(neigh.shape[1]):
            c = neigh[a, k]
            if c < 0:
                break
            g1 = dab - ndist[a, k]
            if g1 <= _EPS:
                break
            pc = pos[c]
            d = tour[(pc + 1) % n] if direction == 0 else tour[(pc - 1) % n]
            if c == b or d == a:
                continue
            gcd = g1 + _dist(c, d, dist)
            if gcd - _bound(b, d, dist) <= _EPS:
                continue
            delta = gcd - _dist(b, d, dist)
            if delta > _EPS:
                if direction == 0:
                    _reverse(tour, pos, (pa + 1) % n, pc)
                else:
                    _reverse(tour, pos, pa, (pc - 1) % n)
                for x in (a, b, c, d):
                    _push(queue, inq, ht, x)
                return delta
    return 0.0


@nb.njit(cache=True, nogil=True)
def _move_segment(tour, pos, i, seg_len, u, reverse):
    """
    Move the run of seg_len positions from i to just after city u, reversed if asked.

    In place: the shorter stretch of the tour between the run and u shifts by seg_len, so a
    move costs O(that stretch), not O(n) (at 20,000 goals a whole-tour copy per move made the
    kicks several times slower).
    """
    n = tour.shape[0]
    seg = np.empty(seg_len, dtype=tour.dtype)
    for k in range(seg_len):
        seg[k] = tour[(i + (seg_len - 1 - k if reverse else k)) % n]
    ahead = (pos[u] - i - seg_len) % n + 1  # cities from the run's end up to u
    behind = n - seg_len - ahead            # cities after u up to the run's start
    if ahead <= behind:
        for k in range(ahead):  # back by seg_len, first to last
            c = tour[(i + seg_len + k) % n]
            tour[(i + k) % n] = c
            pos[c] = (i + k) % n
        base = i + ahead
    else:
        for k in range(behind):  # forward by seg_len, last to first
            src = (i - 1 - k) % n
            c = tour[src]
            tour[(src + seg_len) % n] = c
            pos[c] = (src + seg_len) % n
        base = pos[u] + 1
    for k in range(seg_len):
        tour[(base + k) % n] = seg[k]
        pos[seg[k]] = (base + k) % n


@nb.njit(cache=True, nogil=True, inline='always')
def _try_oropt(a, tour, pos, neigh, ndist, dist, queue, inq, ht):
    n = tour.shape[0]
    for seg_len in range(1, 4):
        if n < seg_len + 3:
            break
        i = pos[a]
        s1 = a
        s2 = tour[(i + seg_len - 1) % n]
        p = tour[(i - 1) % n]
        nx = tour[(i + seg_len) % n]
        removal = _dist(p, s1, dist) + _dist(s2, nx, dist) - _dist(p, nx, dist)
        if removal <= _EPS:
            continue
        for end in range(2):
            x = s1 if end == 0 else s2
            for k in range(neigh.shape[1]):
                c = neigh[x, k]
                if c < 0:
                    break
                if ndist[x, k] >= removal:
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
                    duw = _dist(u, w, dist)
                    # A direction whose bound already fails is left out (+inf): the choice
                    # between the two is the same as with both exact (see city_lower_bound).
                    fwd = rev = np.inf
                    if removal - (_bound(u, s1, dist) + _bound(s2, w, dist) - duw) > _EPS:
                        fwd = _dist(u, s1, dist) + _dist(s2, w, dist) - duw
                    if removal - (_bound(u, s2, dist) + _bound(s1, w, dist) - duw) > _EPS:
                        rev = _dist(u, s2, dist) + _dist(s1, w, dist) - duw
                    add = min(fwd, rev)
                    if removal - add > _EPS:
                        _move_segment(tour, pos, i, seg_len, u, rev < fwd)
                        for y in (p, nx, s1, s2, u, w):
                            _push(queue, inq, ht, y)
                        return removal - add
    return 0.0


@nb.njit(cache=True, nogil=True)
def _local_search(tour, pos, neigh, ndist, dist, queue, inq, ht, max_steps=-1):
    """
    Run 2-opt + Or-opt from the queued cities until no move improves; return the gain.

    Or stop after ``max_steps`` cities, if >= 0.
    """
    n = tour.shape[0]
    gain = 0.0
    steps = 0
    while ht[0] < ht[1] and steps != max_steps:
        steps += 1
        a = queue[ht[0] % n]
        ht[0] += 1
        inq[a] = False
        g = _try_2opt(a, tour, pos, neigh, ndist, dist, queue, inq, ht)
        if g == 0.0:
            g = _try_oropt(a, tour, pos, neigh, ndist, dist, queue, inq, ht)
        if g > 0.0:
            gain += g
            _push(queue, inq, ht, a)
    return gain


class SearchState(NamedTuple):
    """The iterated local search's state between two calls of its kernel."""

    tour: np.ndarray     # (n,) current tour
    best: np.ndarray     # (n,) best tour so far (the current one after a kept kick)
    pos: np.ndarray      # (n,) position of each city in ``tour``
    queue: np.ndarray    # (n,) ring buffer of cities whose moves are to be tried
    inq: np.ndarray      # (n,) city is in the queue
    head_tail: np.ndarray  # (2,) read and write counters of the queue
    length: np.ndarray   # (1,) length of ``best``


@nb.njit(cache=True, nogil=True)
def neighbour_distances(neigh, dist):
    """``out[a, k]`` = distance from city a to its candidate ``neigh[a, k]`` (inf for -1)."""
    out = np.empty(neigh.shape)
    for a in range(neigh.shape[0]):
        for k in range(neigh.shape[1]):
            c = neigh[a, k]
            out[a, k] = np.inf if c < 0 else _dist(a, c, dist)
    return out


@nb.njit(cache=True, nogil=True)
def _start(tour):
    """Return the search state arrays of ``tour`` with every city queued."""
    n = tour.shape[0]
    pos = np.empty(n, dtype=np.int64)
    for i in range(n):
        pos[tour[i]] = i
    queue = np.empty(n, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    ht = np.zeros(2, dtype=np.int64)
    for i in range(n):
        _push(queue, inq, ht, tour[i])
    return pos, queue, inq, ht


@nb.njit(cache=True, nogil=True)
def _kick_rounds(state, neigh, ndist, dist, rand, k0, k1, max_seg):
    """Kicks ``k0..k1-1`` of the iterated local search (``rand`` rows), updating ``state``."""
    tour, best, pos = state.tour, state.best, state.pos
    queue, inq, ht = state.queue, state.inq, state.head_tail
    n = tour.shape[0]
    length = state.length[0]
    for k in range(k0, k1):
        # Double bridge: swap adjacent segments, ... p | B | C | q ... -> ... p | C | B | q ...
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
        delta = (_dist(p, c0, dist) + _dist(c1, b0, dist) + _dist(b1, q, dist)
                 - _dist(p, b0, dist) - _dist(b1, c0, dist) - _dist(c1, q, dist))
        _move_segment(tour, pos, (i + 1) % n, lb, c1, False)
        for y in (p, b0, b1, c0, c1, q):
            _push(queue, inq, ht, y)
        gain = _local_search(tour, pos, neigh, ndist, dist, queue, inq, ht)
        new_length = length + delta - gain
        # Equal-length results are kept too: moving along plateaus helps the next kicks.
        if new_length <= length + _EPS:
            length = new_length
            best[:] = tour
        else:
            # Only the positions the kick and its repair changed (a scan, not n scattered
            # position writes).
            for j in range(n):
                if tour[j] != best[j]:
                    tour[j] = best[j]
                    pos[best[j]] = j
    state.length[0] = length


#: Kicks per kernel call: between two calls the search polls for cancellation and reports its
#: progress. A kick costs microseconds to a fraction of a millisecond even at thousands of
#: goals, so a chunk stays well below 0.1 s; the chunking does not change the result.
KICKS_PER_CALL = 256


def improve_tour(order: np.ndarray, neighbours: np.ndarray, dist: np.ndarray, *,
                 kicks: int = 0, seed: int = 0, deadline: float | None = None,
                 cancelled: Callable[[], bool] | None = None,
                 progress: Callable[[float, float], None] | None = None) -> np.ndarray:
    """
    Improve a closed tour by 2-opt + Or-opt, then ``kicks`` rounds of iterated local search.

    ``neighbours`` is an (n, K) array of candidate cities per city sorted by increasing
    distance (-1 padded); ``dist`` the (n, n) symmetric distance matrix, or another metric
    with an implementation of :func:`city_distance`. The result starts where ``order``
    starts. ``cancelled()`` is polled between chunks of the search and of kicks and raises
    :class:`~tsp_mds_planner.errors.PlanCancelled`; ``progress(fraction, best_length)`` is
    called after each chunk. With a ``deadline`` (a :func:`time.perf_counter` value) no chunk
    of kicks starts after it: the kicks done so far are kept (the plain local search always
    completes), and the result then depends on the machine's speed.
    """
    tour = np.ascontiguousarray(order, dtype=np.int64).copy()
    n = len(tour)
    if n <= 3:
        return tour
    rng = np.random.default_rng(seed)
    kicks = max(int(kicks), 0)
    rand = rng.integers(0, 2**31 - 1, size=(kicks, 3), dtype=np.int64)
    # Segments up to half the tour (at most 200): measured better than short local kicks.
    max_seg = max(1, min(200, n // 2))
    neigh = np.ascontiguousarray(neighbours, dtype=np.int64)
    if isinstance(dist, np.ndarray):
        dist = np.ascontiguousarray(dist, dtype=float)
    # The candidates' distances, read by every move tried: one contiguous row per city
    # instead of a matrix entry (or a memo lookup) per candidate.
    ndist = neighbour_distances(neigh, dist)
    pos, queue, inq, ht = _start(tour)

    def search(steps: int) -> bool:
        _local_search(tour, pos, neigh, ndist, dist, queue, inq, ht, steps)
        return ht[0] == ht[1]

    # In chunks: from a poor start at tens of thousands of cities this takes seconds.
    try:
        run_until_done(search, what='refinement', cancelled=cancelled)
    except PrecomputeCancelled:
        raise PlanCancelled('refinement cancelled') from None
    length = np.array([_tour_length(tour, dist)])
    if n >= 8:
        state = SearchState(tour=tour, best=tour.copy(), pos=pos, queue=queue, inq=inq,
                            head_tail=ht, length=length)
        for k0 in range(0, kicks, KICKS_PER_CALL):
            if cancelled is not None and cancelled():
                raise PlanCancelled('refinement cancelled')
            if deadline is not None and time.perf_counter() >= deadline:
                break
            k1 = min(kicks, k0 + KICKS_PER_CALL)
            _kick_rounds(state, neigh, ndist, dist, rand, k0, k1, max_seg)
            if progress is not None:
                progress(k1 / kicks, float(state.length[0]))
        tour = state.best
    start = int(np.flatnonzero(tour == order[0])[0])
    return np.roll(tour, -start)


def nearest_neighbours(dist: np.ndarray, k: int) -> np.ndarray:
    """
    (n, k) indices of the k nearest other cities of each city, by increasing distance.

    Equal distances by increasing index.
    """
    d = np.ascontiguousarray(dist, dtype=float)
    n = len(d)
    k = min(k, n - 1)
    out = np.empty((n, max(k, 0)), dtype=np.int64)
    if k > 0:
        _nearest_rows(d, k, out)
    return out


@nb.njit(cache=True, nogil=True)
def _nearest_rows(dist, k, out):
    """
    ``out[i]`` = the k nearest cities j != i of row i of ``dist``, nearest first.

    One pass over each row keeping the k best in an insertion-sorted buffer: no copy of the
    matrix and no partition of every row (at 5000 cities the numpy version, a partition of a
    copy, took about 2 s; this reads the matrix once).
    """
    n = dist.shape[0]
    best = np.empty(k)
    for i in range(n):
        row = dist[i]
        m = 0
        for j in range(n):
            if j == i:
                continue
            d = row[j]
            if m == k and not d < best[k - 1]:
                continue  # ties keep the earlier (lower) index
            t = m if m < k else k - 1
            while t > 0 and best[t - 1] > d:
                best[t] = best[t - 1]
                out[i, t] = out[i, t - 1]
                t -= 1
            best[t] = d
            out[i, t] = j
            if m < k:
                m += 1
