"""
Exact geodesic goal distances for the local search without an n x n matrix.

At tens of thousands of goals the goal matrix no longer fits (20,000 goals: 3.2 GB) and costs
n^2 pair evaluations. The local search reads far fewer pairs: the candidate neighbours of every
goal and the pairs its moves try, a few dozen per goal. :class:`SparseMetric` computes each
pair's exact distance when the search first asks for it (``pair_distance`` of
:mod:`~tsp_mds_planner.metric.geodesic`: the direct segment if free, else a minimum over the
reflex vertices one end sees, from the point set's (n, R) table) and keeps it in an
open-addressing hash table of fixed size, so memory is O(n (k + R)). The local-search kernels
take it in place of the matrix: :func:`~.local_search.city_distance` is overloaded for it here,
so the choice is made at compile time. It is a numba ``StructRef`` (passed by reference): as a
NamedTuple of its 16 arrays, every lookup paid the reference counts of all of them when the
kernels passed it on, and was 10x slower.

The candidate neighbours are the nearest goals in the embedding (a KD-tree on the lifted goals,
a few more than asked for), re-ranked by their exact geodesic distance.

Open and fixed-end paths use the dummy city of :func:`~.tour_ends.end_matrix`:
here its distances (and the penalty on the start's legs) are a rule evaluated on lookup, not a
matrix row.
"""

from __future__ import annotations

import math
from typing import Callable

import numba as nb
from numba import types
from numba.experimental import structref
from numba.extending import overload
import numpy as np
from scipy.spatial import cKDTree

from .local_search import city_distance, city_lower_bound
from ..chunked import run_chunked
from ..errors import PlanCancelled, PrecomputeCancelled
from ..metric.geodesic import GeodesicMetric, pair_distance, PointSet

#: End rules of :class:`SparseMetric` (``end`` field): no dummy city, an open end, a fixed end.
CLOSED, OPEN, FIXED = 0, 1, 2
#: Hash table slots per city (a power of two). A pair is kept in the row of one of its cities:
#: the search works on a few cities at a time, so their rows stay in the CPU cache (one table
#: for all pairs, hashed, missed it on nearly every lookup).
SLOTS_PER_CITY = 128
#: Slots probed for a pair before an occupied one is overwritten (the table is a cache: an
#: overwritten pair is computed again when asked for, with the same result).
MAX_PROBES = 8
#: Factor of the straight-line distance in :func:`sparse_lower_bound`: a geodesic is never
#: shorter than the straight line, but a bent one is a float sum of many segment lengths
#: that can round a few ulps below it (for a path grazing a vertex on the segment): this
#: margin is far above that rounding and costs the bound nothing that matters.
LOWER_BOUND_FACTOR = 1.0 - 1e-9
#: Odd 64-bit multiplier of the multiplicative hash (Knuth's MMIX LCG constant).
_HASH_MULTIPLIER = 6364136223846793005


@structref.register
class SparseMetricType(types.StructRef):
    """numba type of :class:`SparseMetric`."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class SparseMetric(structref.StructRefProxy):
    """
    Exact geodesic distances between cities, computed on demand and memoized.

    Cities ``0..cities-1`` are the points of ``points``; with an open or fixed end, city
    ``cities`` is the dummy of :func:`~.tour_ends.end_matrix` and ``first``,
    ``last`` and ``big`` define its rule. Build with :func:`sparse_metric`. Fields:

    - ``points``: the cities' point set (:class:`~tsp_mds_planner.metric.geodesic.PointArrays`);
    - ``xy``: (cities, 2) the cities' positions (``points.xy``; the lower bounds read it
      without touching the other arrays of ``points``);
    - ``grid``: the map's edge grid (segment tests);
    - ``table``: (cities, :data:`SLOTS_PER_CITY`, 2) the hash table: a pair is kept in the
      row of one of its cities as the other (-1 empty) and its distance;
    - ``counts``: (2,) int64 evaluations, overwritten slots;
    - ``cities``, ``first``, ``last``, ``end`` (:data:`CLOSED`, :data:`OPEN` or :data:`FIXED`)
      and ``big`` (the penalty of the dummy's rule).
    """

    def __new__(cls, points, xy, grid, table, counts, cities, first, last, end, big):
        return _new_sparse_metric(points, xy, grid, table, counts, cities, first, last, end,
                                  big)

    @property
    def counts(self) -> np.ndarray:
        """(2,) pairs evaluated and slots overwritten so far."""
        return _counts(self)

    @property
    def ends(self) -> tuple[int, int, int, int]:
        """``(cities, first, last, end)``."""
        return _ends(self)


_FIELDS = ('points', 'xy', 'grid', 'table', 'counts', 'cities', 'first', 'last', 'end', 'big')
structref.define_proxy(SparseMetric, SparseMetricType, list(_FIELDS))


@nb.njit(cache=True)
def _new_sparse_metric(points, xy, grid, table, counts, cities, first, last, end, big):
    return SparseMetric(points, xy, grid, table, counts, cities, first, last, end, big)


@nb.njit(cache=True)
def _counts(sm):
    return sm.counts


@nb.njit(cache=True)
def _ends(sm):
    return sm.cities, sm.first, sm.last, sm.end


@nb.njit(cache=True)
def _set_big(sm, big):
    sm.big = big


def sparse_distance(a, b, dist):
    """
    Return the search's distance between cities a and b.

    Exact (memoized), plus the dummy city's rule. The implementation of
    :func:`~.local_search.city_distance` for a :class:`SparseMetric`: one function body, so a
    lookup pays for passing the metric once (each further call level cost another reference count
    on every lookup).
    """
    if a == b:
        return 0.0
    end = dist.end
    if end != CLOSED:
        dummy = dist.cities
        if a == dummy or b == dummy:
            other = b if a == dummy else a
            if end == OPEN or other == dist.first or other == dist.last:
                return 0.0
            return dist.big
    lo, hi = (a, b) if a < b else (b, a)
    # The row of one city of the pair, by parity: every city holds about half of its pairs.
    row, key = (lo, hi) if (lo + hi) & 1 else (hi, lo)
    table = dist.table
    mask = table.shape[1] - 1
    home = ((key * _HASH_MULTIPLIER) >> 32) & mask
    slot = home
    d = -1.0
    for _ in range(MAX_PROBES):
        k = table[row, slot, 0]
        if k == key:
            d = table[row, slot, 1]
            break
        if k < 0:
            break
        slot = (slot + 1) & mask
    else:
        slot = home
    if d < 0.0:
        d = _evaluate(lo, hi, row, key, slot, dist)
    if end == OPEN and (a == dist.first or b == dist.first):
        d += dist.big
    return d


@nb.njit(cache=True, nogil=True)
def _evaluate(lo, hi, row, key, slot, sm):
    """Exact distance of cities lo < hi, stored at ``slot`` of ``row`` under ``key``."""
    # The upper-triangle pair, as the full matrix computes it: the same value in both modes.
    points = sm.points  # one reference to the point arrays, not one per argument
    d = pair_distance(lo, hi, points, points, sm.grid)
    table = sm.table
    sm.counts[0] += 1
    if table[row, slot, 0] >= 0:
        sm.counts[1] += 1
    table[row, slot, 0] = key
    table[row, slot, 1] = d
    return d


@overload(city_distance)
def _sparse_city_distance(a, b, dist):
    if isinstance(dist, SparseMetricType):
        return sparse_distance
    return None


def sparse_lower_bound(a, b, dist):
    """
    Return a lower bound of :func:`sparse_distance`.

    The straight line (times :data:`LOWER_BOUND_FACTOR`), with the dummy city's rule; no lookup, no
    evaluation. The implementation of :func:`~.local_search.city_lower_bound` for a
    :class:`SparseMetric`. The dummy city's rule is repeated from :func:`sparse_distance` on
    purpose: a shared helper is one more call level, which costs a reference count on the metric
    per lookup.
    """
    if a == b:
        return 0.0
    end = dist.end
    if end != CLOSED:
        dummy = dist.cities
        if a == dummy or b == dummy:
            other = b if a == dummy else a
            if end == OPEN or other == dist.first or other == dist.last:
                return 0.0
            return dist.big
    xy = dist.xy
    d = math.hypot(xy[a, 0] - xy[b, 0], xy[a, 1] - xy[b, 1]) * LOWER_BOUND_FACTOR
    if end == OPEN and (a == dist.first or b == dist.first):
        d += dist.big
    return d


@overload(city_lower_bound)
def _sparse_city_lower_bound(a, b, dist):
    if isinstance(dist, SparseMetricType):
        return sparse_lower_bound
    return None


@nb.njit(cache=True, nogil=True)
def _pair_rows(sm, pairs, lo, hi, out):
    """``out[i, k]`` = search distance of ``(i, pairs[i, k])`` for rows lo..hi-1 (inf for -1)."""
    for i in range(lo, hi):
        for k in range(pairs.shape[1]):
            j = pairs[i, k]
            out[i, k] = np.inf if j < 0 else city_distance(i, j, sm)


def sparse_metric(metric: GeodesicMetric, ps: PointSet, *, first: int = 0, last: int = -1,
                  end_mode: str = 'closed', neighbours: int = 10) -> SparseMetric:
    """
    Return the memoized metric of the points of ``ps`` (from ``metric.point_set``).

    ``end_mode`` ``'open'`` or ``'fixed'`` adds the dummy city (index ``len(ps.points)``) for a
    path from ``first`` (to ``last`` when fixed). ``neighbours`` (candidates per city) sizes
    the hash table.
    """
    n = len(ps.points)
    pa = metric.kernel_view(ps)
    end = {'closed': CLOSED, 'open': OPEN, 'fixed': FIXED}[end_mode]
    table = np.zeros((n, SLOTS_PER_CITY, 2))
    table[:, :, 0] = -1.0
    sm = SparseMetric(pa, pa.xy, metric.index.grid, table, np.zeros(2, dtype=np.int64), n,
                      int(first), int(last), end, 0.0)
    if end == CLOSED:
        return sm
    # The rule of end_matrix needs big above (cities + 1) times the longest leg: twice the
    # farthest city from the start bounds every leg (triangle inequality).
    to_first = np.empty((n, 1))
    _pair_rows(sm, np.full((n, 1), first, dtype=np.int64), 0, n, to_first)
    bound = 2.0 * float(np.max(to_first, initial=0.0))
    _set_big(sm, (n + 2) * bound + 1.0)
    return sm


def sparse_neighbours(sm: SparseMetric, lifted: np.ndarray, k: int, *, extra: int = 5,
                      cancelled: Callable[[], bool] | None = None) -> np.ndarray:
    """
    (cities, k) candidate neighbours (with the dummy: one more row), by search distance.

    The ``k + extra`` nearest cities of each city in R^m (``lifted``, a KD-tree), and the
    dummy city if there is one, are re-ranked by :func:`sparse_distance` (which also stores
    their distances); the ``k`` nearest are kept, -1 padded. The dummy's own row lists the
    path's ends. ``cancelled()`` is polled between row chunks (raises
    :class:`~tsp_mds_planner.errors.PlanCancelled`).
    """
    n, first, last, end = sm.ends
    q = min(k + extra, n - 1)
    k = min(k, n - 1 + (end != CLOSED))
    _, idx = cKDTree(lifted).query(lifted, k=q + 1)
    idx = np.asarray(idx, dtype=np.int64).reshape(n, q + 1)
    # Each city's own index, wherever the tree put it among equal points, is dropped.
    mine = idx == np.arange(n)[:, None]
    drop = np.where(mine.any(axis=1), np.argmax(mine, axis=1), q)
    cand = idx[np.arange(q + 1)[None, :] != drop[:, None]].reshape(n, q)
    if end != CLOSED:
        cand = np.hstack([cand, np.full((n, 1), n, dtype=np.int64)])
    dist = np.empty(cand.shape)
    try:
        run_chunked(n, lambda lo, hi: _pair_rows(sm, cand, lo, hi, dist),
                    what='candidate neighbours', cancelled=cancelled)
    except PrecomputeCancelled:
        raise PlanCancelled('refinement cancelled') from None
    rank = np.argsort(dist, axis=1, kind='stable')[:, :k]
    out = np.take_along_axis(cand, rank, axis=1)
    if end == CLOSED:
        return out
    dummy = np.full((1, k), -1, dtype=np.int64)
    ends = [first] if end == OPEN else [first, last]
    dummy[0, :min(k, len(ends))] = ends[:k]
    return np.vstack([out, dummy])
