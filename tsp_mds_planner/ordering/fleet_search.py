r"""
Local search over k robots' routes: inter-route moves, each route's own moves, and kicks.

A route ``r`` is its robot's start city ``routes[r, 0]`` followed by its goals
``routes[r, 1:size[r]]``; after the last goal it drives to ``tail[r]``: its start again (a
closed tour), its fixed end (a dock), or nowhere (``-1``, an open tour: that leg costs 0).
``cum[r, i]`` is the length of the path ``routes[r, 0..i]``, so the length of any run of a
route is a difference of two entries and a move's new route lengths cost a few distance
lookups, whatever the runs it moves.

The moves, all tried from a goal ``a`` towards its candidate neighbours ``c`` (granular: the
move makes ``a`` and ``c`` adjacent), first improvement:

- **relocate** a run of 1-3 goals with ``a`` at one end next to ``c``, in ``c``'s route or its
  own (Or-opt), either orientation;
- **2-opt** within a route (``a`` and ``c`` in the same route);
- **2-opt\*** between two routes: exchange their tails (``a`` then ``c``'s tail, or ``c`` then
  ``a``'s), or join the heads reversed;
- **cross-exchange**: swap a run of 1-3 goals at ``a`` with a run of 1-3 goals next to ``c``
  (a 1-1 exchange is a swap).

The objective is the sum of the route lengths (``MINSUM``) or, lexicographically, the longest
route first and then the sum (``MINMAX``). The iterated local search perturbs one route's order
by a double bridge (half the kicks) or which goals the routes hold by ruin and recreate: a
random goal and some of its nearest goals, or a string of its route (up to a whole short route),
leave their routes and go back one by one where the objective grows least (under min-max, half
the time where the sum grows least, which lets goals change routes that greedy balancing would
put back). The local search repairs around the kick; the result is kept unless the objective is
worse than the kept solution's by more than a threshold that shrinks to zero over the kicks
(:data:`THRESHOLD`), and the best solution found is returned.

Distances come through :func:`~.local_search.city_distance`: a dense matrix, or the memoized
sparse metric of :mod:`.sparse_metric` (closed, without a dummy city) for large goal sets.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import numba as nb
import numpy as np

from . import sparse_metric  # noqa: F401 - registers the sparse metric's city_distance
from .local_search import city_distance, neighbour_distances
from ..chunked import run_until_done
from ..errors import PlanCancelled, PrecomputeCancelled

__all__ = ['FleetRoutes', 'KICKS_PER_CALL', 'MAX_RUN', 'MINMAX', 'MINSUM', 'OBJECTIVES',
           'improve_fleet', 'route_objective']

#: Objective codes of the kernels.
MINSUM, MINMAX = 0, 1
OBJECTIVES = {'minsum': MINSUM, 'minmax': MINMAX}
#: Longest run of goals a relocate or cross-exchange moves.
MAX_RUN = 3
#: Kicks per kernel call (cancellation and progress between calls), as the one-robot search.
KICKS_PER_CALL = 256
#: Largest number of goals one kick removes (fewer on small goal sets: half of them); a
#: string of one route's goals may be up to twice as long, to empty a short route.
MAX_RUIN = 12
#: How much worse (relative, shrinking linearly to 0 over the kicks) than the kept solution a
#: kick's result may be and still be kept, per objective code: min-max has wide plateaus (only
#: the longest route counts) that the search crosses this way (on 6 random Euclidean instances,
#: 200-500 goals, 3-8 robots, 4 kicks per goal: mean makespan 0.07 % above the best of five
#: variants with 0.03, 0.6-1.4 % with 0, 0.01 or 0.06); for min-sum 0 was as good as 0.002-0.02.
THRESHOLD = (0.0, 0.03)
#: Improvements below this (m) are not moves: they stop plateaus of rounding from cycling.
_EPS = 1e-9

_dist = city_distance


class FleetRoutes(NamedTuple):
    """The kernels' state of k routes (see the module docstring)."""

    routes: np.ndarray    # (k, cap) int64: start city, then the goals
    size: np.ndarray      # (k,) int64: start + goals
    tail: np.ndarray      # (k,) int64: where each route ends after its goals, -1 nowhere
    route_of: np.ndarray  # (cities,) int64: route of each goal and start, -1 for others
    pos: np.ndarray       # (cities,) int64: position in that route
    owner: np.ndarray     # (cities,) int64: robot whose fixed end a city is, else -1
    cum: np.ndarray       # (k, cap) float64: length of routes[r, 0..i]
    length: np.ndarray    # (k,) float64: route lengths, the leg to the tail included
    top: np.ndarray       # (3,) int64: the three longest routes, longest first (-1 padded)
    dirty: np.ndarray     # (k,) bool: routes changed since the last kept kick
    best_routes: np.ndarray   # the kept solution (the last kick kept): routes, size, cum,
    best_size: np.ndarray     # lengths
    best_cum: np.ndarray
    best_length: np.ndarray
    record_routes: np.ndarray  # the best solution found: routes, size
    record_size: np.ndarray
    record: np.ndarray         # (2,) its longest route and sum
    queue: np.ndarray     # (cities,) ring buffer of goals whose moves are to be tried
    inq: np.ndarray       # (cities,) bool
    mark: np.ndarray      # (cities,) bool: goals a kick takes out
    head_tail: np.ndarray  # (2,) read and write counters of the queue
    scratch: np.ndarray   # (2, cap) int64: routes being rebuilt
    scratch_cum: np.ndarray  # (2, cap) float64: their cum, from the runs' (no lookup inside a run)
    pieces: np.ndarray    # (2, 4, 4) int64: the runs each rebuilt route is made of
    settings: np.ndarray  # (2,) int64: objective, number of goals
    ndist: np.ndarray     # (cities, K) float64: distance from each city to its candidates


# ------------------------------------------------------------------------- small helpers
@nb.njit(cache=True, nogil=True, inline='always')
def _leg(a, b, dist):
    """Distance a -> b, 0 when b is nowhere (-1: the end of an open route)."""
    if b < 0:
        return 0.0
    return _dist(a, b, dist)


@nb.njit(cache=True, nogil=True, inline='always')
def _edge(cum, size, length, r, i):
    """Length of route r's leg from position i on (to its tail after the last goal): no lookup."""
    if i + 1 < size[r]:
        return cum[r, i + 1] - cum[r, i]
    return length[r] - cum[r, i]


@nb.njit(cache=True, nogil=True, inline='always')
def _at(routes, size, tail, r, i):
    """City at position i of route r; past the last goal its tail (-1 for an open route)."""
    if i < size[r]:
        return routes[r, i]
    return tail[r]


@nb.njit(cache=True, nogil=True)
def _update_top(F):
    """Return the three longest routes, longest first."""
    top = F.top
    top[:] = -1
    length = F.length
    for r in range(length.shape[0]):
        x = length[r]
        for t in range(3):
            if top[t] < 0 or x > length[top[t]]:
                for u in range(2, t, -1):
                    top[u] = top[u - 1]
                top[t] = r
                break


@nb.njit(cache=True, nogil=True, inline='always')
def _others_max(length, top, a, b):
    """Longest route other than a and b (0 if there is none)."""
    for t in range(3):
        r = top[t]
        if r >= 0 and r != a and r != b:
            return length[r]
    return 0.0


@nb.njit(cache=True, nogil=True, inline='always')
def _accepts(length, top, minmax, a, new_a, b, new_b):
    """
    Whether routes a and b of these new lengths improve the objective (min-max or min-sum).

    b < 0 or b == a: only a.
    """
    if b < 0 or b == a:
        dsum = new_a - length[a]
        old_b = 0.0
        new_b = 0.0
        b = a
    else:
        dsum = new_a + new_b - length[a] - length[b]
        old_b = length[b]
    if not minmax:
        return dsum < -_EPS
    other = _others_max(length, top, a, b)
    old = max(other, length[a], old_b)
    new = max(other, new_a, new_b)
    return new < old - _EPS or (new <= old and dsum < -_EPS)


@nb.njit(cache=True, nogil=True, inline='always')
def _push(F, c):
    if c >= 0 and c < F.settings[1] and not F.inq[c]:
        F.inq[c] = True
        q = F.queue.shape[0]
        F.queue[F.head_tail[1] % q] = c
        F.head_tail[1] += 1


@nb.njit(cache=True, nogil=True, inline='always')
def _piece(F, which, t, r, i, j, rev):
    """
    Set run t of rebuilt route ``which``: positions i..j of route r, reversed if rev.

    i > j: empty.
    """
    p = F.pieces[which, t]
    p[0] = r
    p[1] = i
    p[2] = j
    p[3] = rev


@nb.njit(cache=True, nogil=True, inline='always')
def _piece_fields(pieces, which, t):
    p = pieces[which, t]
    return p[0], p[1], p[2], p[3]


@nb.njit(cache=True, nogil=True, inline='always')
def _pieces_length(pieces, routes, cum, which, count, tail, dist):
    """Length of the route made of runs 0..count-1 of ``which``, then its tail."""
    total = 0.0
    prev = -1
    for t in range(count):
        r, i, j, rev = _piece_fields(pieces, which, t)
        if i > j:
            continue
        first = routes[r, j] if rev else routes[r, i]
        last = routes[r, i] if rev else routes[r, j]
        total += cum[r, j] - cum[r, i]
        if prev >= 0:
            total += _dist(prev, first, dist)
        prev = last
    return total + _leg(prev, tail, dist)


@nb.njit(cache=True, nogil=True)
def _build(F, which, count, dist):
    """
    Write the cities of rebuilt route ``which`` and their cum into its scratch rows.

    Return how many. Inside a run the legs are the old route's (a difference of its cum, either
    way round: the distances are symmetric), so only the joints between runs are looked up.
    """
    # Arrays are taken out of F once: every F.x costs two atomic reference-count updates.
    out = F.scratch[which]
    out_cum = F.scratch_cum[which]
    w = 0
    prev = -1
    for t in range(count):
        r, i, j, rev = _piece_fields(F.pieces, which, t)
        if i > j:
            continue
        cum = F.cum[r]
        row = F.routes[r]
        base = 0.0 if prev < 0 else out_cum[w - 1] + _dist(prev, row[j if rev else i], dist)
        if rev:
            top = cum[j]
            for x in range(j, i - 1, -1):
                out[w] = row[x]
                out_cum[w] = base + (top - cum[x])
                w += 1
        else:
            low = cum[i]
            for x in range(i, j + 1):
                out[w] = row[x]
                out_cum[w] = base + (cum[x] - low)
                w += 1
        prev = out[w - 1]
    return w


@nb.njit(cache=True, nogil=True)
def _recompute(F, r, lo, dist):
    """Positions, run lengths and length of route r from position lo on."""
    row = F.routes[r]
    cum = F.cum[r]
    n = F.size[r]
    if lo < 1:
        lo = 1
        F.pos[row[0]] = 0
        F.route_of[row[0]] = r
        cum[0] = 0.0
    for i in range(lo, n):
        c = row[i]
        F.pos[c] = i
        F.route_of[c] = r
        cum[i] = cum[i - 1] + _dist(row[i - 1], c, dist)
    F.length[r] = cum[n - 1] + _leg(row[n - 1], F.tail[r], dist)
    F.dirty[r] = True


@nb.njit(cache=True, nogil=True)
def _commit(F, which, r, count, dist):
    """Make rebuilt route ``which`` (``count`` cities, with its cum) route r's."""
    row = F.routes[r]
    cum = F.cum[r]
    src = F.scratch[which]
    src_cum = F.scratch_cum[which]
    pos = F.pos
    route_of = F.route_of
    old_size = F.size[r]
    lo = count
    for i in range(count):
        if i >= old_size or row[i] != src[i]:
            lo = i
            break
    for i in range(lo, count):
        c = src[i]
        row[i] = c
        cum[i] = src_cum[i]
        pos[c] = i
        route_of[c] = r
    F.size[r] = count
    F.length[r] = cum[count - 1] + _leg(row[count - 1], F.tail[r], dist)
    F.dirty[r] = True


@nb.njit(cache=True, nogil=True)
def _apply(F, ra, count_a, rb, count_b, dist):
    """Rebuild route ra from its pieces (and rb from its own, if rb >= 0), then commit."""
    na = _build(F, 0, count_a, dist)
    nb_ = _build(F, 1, count_b, dist) if rb >= 0 else 0
    _commit(F, 0, ra, na, dist)
    if rb >= 0:
        _commit(F, 1, rb, nb_, dist)
    _update_top(F)


# ------------------------------------------------------------------------------ moves
@nb.njit(cache=True, nogil=True, inline='always')
def _gaps(route_of, owner, pos, size, tail, c):
    """
    Route of candidate c and the gaps (insert after that position) that put a city next to c.

    ``(route, after c, before c)``, -1 where there is none.
    """
    r = route_of[c]
    if r < 0:
        r = owner[c]
        if r < 0:
            return -1, -1, -1
        return r, -1, size[r] - 1      # a fixed end: only just before it
    j = pos[c]
    if j == 0:  # a start: after it, and before its return for a closed route
        return r, 0, size[r] - 1 if tail[r] == c else -1
    return r, j, j - 1


#: Runs with a goal at one end, by length and side: (length, 1 if the goal is its last).
_RUNS = ((1, 0), (2, 0), (2, 1), (3, 0), (3, 1))


@nb.njit(cache=True, nogil=True, inline='always')
def _runs_at(routes, size, tail, cum, length, ra, i, dist, r1, r2, cut, gain, inner, other):
    """
    Return the runs of goals of route ra with position i at one end (see _RUNS).

    Their positions r1..r2, their two legs (``cut``), what taking each out saves (``gain``: the
    cut minus the leg that closes the gap), its own length and its other end; return how many
    fit in the route.
    """
    end = size[ra] - 1
    count = 0
    for t in range(len(_RUNS)):
        run, back = _RUNS[t]
        i1 = i - run + 1 if back else i
        i2 = i if back else i + run - 1
        if i1 < 1 or i2 > end:
            continue
        p = routes[ra, i1 - 1]
        nx = _at(routes, size, tail, ra, i2 + 1)
        r1[count] = i1
        r2[count] = i2
        cut[count] = _edge(cum, size, length, ra, i1 - 1) + _edge(cum, size, length, ra, i2)
        gain[count] = cut[count] - _leg(p, nx, dist)
        inner[count] = cum[ra, i2] - cum[ra, i1]
        other[count] = routes[ra, i1] if back else routes[ra, i2]
        count += 1
    return count


@nb.njit(cache=True, nogil=True)
def _try_relocate(F, a, neigh, dist):
    """Move a run of 1..MAX_RUN goals with a at one end next to one of a's candidates."""
    # F.x costs two atomic reference-count updates each time: take the arrays once.
    routes, size, tail, route_of, pos = F.routes, F.size, F.tail, F.route_of, F.pos
    owner, cum, length, top, ndist = F.owner, F.cum, F.length, F.top, F.ndist
    minmax = F.settings[0] == MINMAX
    ra = route_of[a]
    i = pos[a]
    end_a = size[ra] - 1
    r1 = np.empty(len(_RUNS), dtype=np.int64)
    r2 = np.empty(len(_RUNS), dtype=np.int64)
    cut = np.empty(len(_RUNS))
    gain = np.empty(len(_RUNS))
    inner = np.empty(len(_RUNS))
    other = np.empty(len(_RUNS), dtype=np.int64)
    runs = _runs_at(routes, size, tail, cum, length, ra, i, dist, r1, r2, cut, gain, inner,
                    other)
    for k in range(neigh.shape[1]):
        c = neigh[a, k]
        if c < 0:
            break
        rb, after, before = _gaps(route_of, owner, pos, size, tail, c)
        if rb < 0:
            continue
        for t in range(runs):
            i1 = r1[t]
            i2 = r2[t]
            if rb == ra and route_of[c] == ra and i1 <= pos[c] <= i2:
                continue
            for side in range(2):
                g = after if side == 0 else before
                if g < 0 or (rb == ra and i1 - 1 <= g <= i2):
                    continue
                # a next to c: after c the run begins with a, before c it ends with a.
                x = a if side == 0 else other[t]
                y = other[t] if side == 0 else a
                left = routes[rb, g]
                right = _at(routes, size, tail, rb, g + 1)
                # One new leg is a-c (c is left after it, right before it): a candidate's.
                far = _leg(y, right, dist) if side == 0 else _dist(left, x, dist)
                insert = ndist[a, k] + far - _edge(cum, size, length, rb, g)
                if rb == ra:
                    if not _accepts(length, top, minmax, ra, length[ra] - gain[t] + insert, -1,
                                    0.0):
                        continue
                elif not _accepts(length, top, minmax, ra, length[ra] - gain[t] - inner[t], rb,
                                  length[rb] + insert + inner[t]):
                    continue
                rev = 1 if x != routes[ra, i1] else 0
                p = routes[ra, i1 - 1]
                nx = _at(routes, size, tail, ra, i2 + 1)
                if rb != ra:
                    _piece(F, 0, 0, ra, 0, i1 - 1, 0)
                    _piece(F, 0, 1, ra, i2 + 1, end_a, 0)
                    _piece(F, 1, 0, rb, 0, g, 0)
                    _piece(F, 1, 1, ra, i1, i2, rev)
                    _piece(F, 1, 2, rb, g + 1, size[rb] - 1, 0)
                    _apply(F, ra, 2, rb, 3, dist)
                elif g < i1:
                    _piece(F, 0, 0, ra, 0, g, 0)
                    _piece(F, 0, 1, ra, i1, i2, rev)
                    _piece(F, 0, 2, ra, g + 1, i1 - 1, 0)
                    _piece(F, 0, 3, ra, i2 + 1, end_a, 0)
                    _apply(F, ra, 4, -1, 0, dist)
                else:
                    _piece(F, 0, 0, ra, 0, i1 - 1, 0)
                    _piece(F, 0, 1, ra, i2 + 1, g, 0)
                    _piece(F, 0, 2, ra, i1, i2, rev)
                    _piece(F, 0, 3, ra, g + 1, end_a, 0)
                    _apply(F, ra, 4, -1, 0, dist)
                for z in (p, nx, left, right, x, y):
                    _push(F, z)
                return True
    return False


@nb.njit(cache=True, nogil=True)
def _try_two_opt(F, a, neigh, dist):
    """2-opt within a's route, 2-opt* with another route: make a and a candidate adjacent."""
    # F.x costs two atomic reference-count updates each time: take the arrays once.
    routes, size, tail, route_of, pos, owner = F.routes, F.size, F.tail, F.route_of, F.pos, F.owner
    cum, length, top, ndist, pieces = F.cum, F.length, F.top, F.ndist, F.pieces
    minmax = F.settings[0] == MINMAX
    ra = route_of[a]
    i = pos[a]
    end_a = size[ra] - 1
    # The legs at a a move takes out: a new leg to c must be shorter than the one it replaces
    # (the gain criterion of 2-opt with neighbour lists).
    to_pred = _edge(cum, size, length, ra, i - 1)
    to_succ = _edge(cum, size, length, ra, i)
    for k in range(neigh.shape[1]):
        c = neigh[a, k]
        if c < 0:
            break
        dac = ndist[a, k]
        if dac >= max(to_pred, to_succ):
            break
        rb = route_of[c]
        if rb == ra or (rb < 0 and owner[c] == ra):
            # Positions of c in a's route: its own, and past the last goal if it is the tail.
            for h in range(2):
                if h == 0:
                    if rb < 0:
                        continue
                    j = pos[c]
                else:
                    if tail[ra] != c:
                        continue
                    j = end_a + 1
                lo = min(i, j)
                hi = max(i, j)
                if hi - lo < 2:
                    continue
                for variant in range(2):
                    if dac >= (to_succ if variant == 0 else to_pred):
                        continue
                    if variant == 0:
                        # (x_lo, x_lo+1), (x_hi, x_hi+1) -> (x_lo, x_hi), (x_lo+1, x_hi+1)
                        if hi > end_a:
                            continue
                        u, v = routes[ra, lo], routes[ra, lo + 1]
                        w, z = routes[ra, hi], _at(routes, size, tail, ra, hi + 1)
                        r1, r2 = lo + 1, hi
                        old = _edge(cum, size, length, ra, lo) + _edge(cum, size, length, ra, hi)
                    else:
                        # (x_lo-1, x_lo), (x_hi-1, x_hi) -> (x_lo-1, x_hi-1), (x_lo, x_hi)
                        if lo < 1:
                            continue
                        u, v = routes[ra, lo - 1], routes[ra, lo]
                        w, z = routes[ra, hi - 1], _at(routes, size, tail, ra, hi)
                        r1, r2 = lo, hi - 1
                        old = (_edge(cum, size, length, ra, lo - 1)
                               + _edge(cum, size, length, ra, hi - 1))
                    delta = _dist(u, w, dist) + _leg(v, z, dist) - old
                    if delta > -_EPS or not _accepts(length, top, minmax, ra, length[ra] + delta,
                                                     -1, 0.0):
                        continue
                    _piece(F, 0, 0, ra, 0, r1 - 1, 0)
                    _piece(F, 0, 1, ra, r1, r2, 1)
                    _piece(F, 0, 2, ra, r2 + 1, end_a, 0)
                    _apply(F, ra, 3, -1, 0, dist)
                    for y in (u, v, w, z):
                        _push(F, y)
                    return True
            continue
        if rb < 0:
            continue
        j = pos[c]
        end_b = size[rb] - 1
        for variant in range(4):
            if dac >= (to_pred if variant == 1 else to_succ):
                continue
            if variant == 0:    # a then c's tail: A[..i] + B[j..], B[..j-1] + A[i+1..]
                if j < 1:
                    continue
                _piece(F, 0, 0, ra, 0, i, 0)
                _piece(F, 0, 1, rb, j, end_b, 0)
                _piece(F, 1, 0, rb, 0, j - 1, 0)
                _piece(F, 1, 1, ra, i + 1, end_a, 0)
                na, nb_ = 2, 2
            elif variant == 1:  # c then a's tail: A[..i-1] + B[j+1..], B[..j] + A[i..]
                _piece(F, 0, 0, ra, 0, i - 1, 0)
                _piece(F, 0, 1, rb, j + 1, end_b, 0)
                _piece(F, 1, 0, rb, 0, j, 0)
                _piece(F, 1, 1, ra, i, end_a, 0)
                na, nb_ = 2, 2
            elif variant == 2:  # heads joined: A[..i] + rev B[1..j], B[0] + rev A[i+1..] + ..
                if j < 1:
                    continue
                _piece(F, 0, 0, ra, 0, i, 0)
                _piece(F, 0, 1, rb, 1, j, 1)
                _piece(F, 1, 0, rb, 0, 0, 0)
                _piece(F, 1, 1, ra, i + 1, end_a, 1)
                _piece(F, 1, 2, rb, j + 1, end_b, 0)
                na, nb_ = 2, 3
            else:               # B[..j] + rev A[1..i], A[0] + rev B[j+1..] + A[i+1..]
                _piece(F, 0, 0, ra, 0, 0, 0)
                _piece(F, 0, 1, rb, j + 1, end_b, 1)
                _piece(F, 0, 2, ra, i + 1, end_a, 0)
                _piece(F, 1, 0, rb, 0, j, 0)
                _piece(F, 1, 1, ra, 1, i, 1)
                na, nb_ = 3, 2
            new_a = _pieces_length(pieces, routes, cum, 0, na, tail[ra], dist)
            new_b = _pieces_length(pieces, routes, cum, 1, nb_, tail[rb], dist)
            if not _accepts(length, top, minmax, ra, new_a, rb, new_b):
                continue
            for y in (routes[ra, i - 1], _at(routes, size, tail, ra, i + 1), routes[rb, j],
                      _at(routes, size, tail, rb, j + 1)):
                _push(F, y)
            if j >= 1:
                _push(F, routes[rb, j - 1])
            _apply(F, ra, na, rb, nb_, dist)
            _push(F, a)
            return True
    return False


@nb.njit(cache=True, nogil=True)
def _try_cross(F, a, neigh, dist):
    """
    Exchange a run of 1..MAX_RUN goals at a with a run next to a candidate in another route.

    So that a and the candidate become adjacent (1 and 1: a swap).
    """
    # F.x costs two atomic reference-count updates each time: take the arrays once.
    routes, size, tail, route_of, pos = F.routes, F.size, F.tail, F.route_of, F.pos
    cum, length, top, ndist = F.cum, F.length, F.top, F.ndist
    minmax = F.settings[0] == MINMAX
    ra = route_of[a]
    i = pos[a]
    end_a = size[ra] - 1
    r1 = np.empty(len(_RUNS), dtype=np.int64)
    r2 = np.empty(len(_RUNS), dtype=np.int64)
    cut = np.empty(len(_RUNS))
    gain = np.empty(len(_RUNS))
    inner = np.empty(len(_RUNS))
    other = np.empty(len(_RUNS), dtype=np.int64)
    runs = _runs_at(routes, size, tail, cum, length, ra, i, dist, r1, r2, cut, gain, inner,
                    other)
    # Only candidates nearer than a's farther route neighbour (they come nearest first).
    # Under min-max an exchange with the longest route may need the longer leg (it balances).
    reach = max(_edge(cum, size, length, ra, i - 1), _edge(cum, size, length, ra, i))
    longest = top[0] if minmax else -1
    for k in range(neigh.shape[1]):
        c = neigh[a, k]
        if c < 0:
            break
        rb = route_of[c]
        dac = ndist[a, k]
        if dac >= reach and ra != longest:
            if longest < 0:
                break
            if rb != longest:
                continue
        if rb < 0 or rb == ra:
            continue
        j = pos[c]
        if j < 1:
            continue
        end_b = size[rb] - 1
        for side in range(2):
            for run_b in range(1, MAX_RUN + 1):
                # The run of b next to c: after it (side 0) or before it (side 1).
                jb1 = j + 1 if side == 0 else j - run_b
                jb2 = j + run_b if side == 0 else j - 1
                if jb1 < 1 or jb2 > end_b:
                    continue
                pb = routes[rb, jb1 - 1]
                nb_ = _at(routes, size, tail, rb, jb2 + 1)
                b1 = routes[rb, jb1]
                b2 = routes[rb, jb2]
                inner_b = cum[rb, jb2] - cum[rb, jb1]
                # Route b without its run (the gap left open).
                out_b = (length[rb] - inner_b - _edge(cum, size, length, rb, jb1 - 1)
                         - _edge(cum, size, length, rb, jb2))
                for t in range(runs):
                    ia1 = r1[t]
                    ia2 = r2[t]
                    pa = routes[ra, ia1 - 1]
                    na_ = _at(routes, size, tail, ra, ia2 + 1)
                    # a's run in b's place, a next to c.
                    u = a if side == 0 else other[t]
                    v = other[t] if side == 0 else a
                    # One new leg is a-c (c is pb after it, nb_ before it): a candidate's.
                    far = _leg(v, nb_, dist) if side == 0 else _dist(pb, u, dist)
                    new_b = out_b + inner[t] + dac + far
                    # b's run in a's place, the better way round.
                    fwd = _dist(pa, b1, dist) + _leg(b2, na_, dist)
                    rev = _dist(pa, b2, dist) + _leg(b1, na_, dist)
                    new_a = length[ra] - cut[t] - inner[t] + inner_b + min(fwd, rev)
                    if not _accepts(length, top, minmax, ra, new_a, rb, new_b):
                        continue
                    _piece(F, 0, 0, ra, 0, ia1 - 1, 0)
                    _piece(F, 0, 1, rb, jb1, jb2, 1 if rev < fwd else 0)
                    _piece(F, 0, 2, ra, ia2 + 1, end_a, 0)
                    _piece(F, 1, 0, rb, 0, jb1 - 1, 0)
                    _piece(F, 1, 1, ra, ia1, ia2, 1 if u != routes[ra, ia1] else 0)
                    _piece(F, 1, 2, rb, jb2 + 1, end_b, 0)
                    for y in (pa, na_, pb, nb_, u, v, b1, b2):
                        _push(F, y)
                    _apply(F, ra, 3, rb, 3, dist)
                    return True
    return False


@nb.njit(cache=True, nogil=True)
def _local_search(F, neigh, dist, counts, max_steps):
    """
    Try the moves of the queued goals until none improves (or after ``max_steps`` goals, if >= 0).

    ``counts[0]`` counts the moves made.
    """
    steps = 0
    queue, head_tail, inq, route_of = F.queue, F.head_tail, F.inq, F.route_of
    q = queue.shape[0]
    while head_tail[0] < head_tail[1] and steps != max_steps:
        steps += 1
        a = queue[head_tail[0] % q]
        head_tail[0] += 1
        inq[a] = False
        if route_of[a] < 0:
            continue
        if not (_try_relocate(F, a, neigh, dist) or _try_two_opt(F, a, neigh, dist)
                or _try_cross(F, a, neigh, dist)):
            continue
        counts[0] += 1
        _push(F, a)


@nb.njit(cache=True, nogil=True)
def _queue_all(F):
    for a in range(F.settings[1]):
        _push(F, a)


@nb.njit(cache=True, nogil=True, inline='always')
def _objective(length):
    """(longest route, sum of the routes)."""
    worst = 0.0
    total = 0.0
    for r in range(length.shape[0]):
        worst = max(worst, length[r])
        total += length[r]
    return worst, total


@nb.njit(cache=True, nogil=True)
def _keep_best(F):
    """Make the dirty routes the best solution's."""
    for r in range(F.size.shape[0]):
        if F.dirty[r]:
            n = F.size[r]
            F.best_routes[r, :n] = F.routes[r, :n]
            F.best_cum[r, :n] = F.cum[r, :n]
            F.best_size[r] = n
            F.best_length[r] = F.length[r]
            F.dirty[r] = False


@nb.njit(cache=True, nogil=True)
def _restore_best(F):
    """Put the dirty routes back to the best solution's."""
    for r in range(F.size.shape[0]):
        if F.dirty[r]:
            n = F.best_size[r]
            F.routes[r, :n] = F.best_routes[r, :n]
            F.cum[r, :n] = F.best_cum[r, :n]
            F.size[r] = n
            F.length[r] = F.best_length[r]
            for i in range(n):
                F.route_of[F.routes[r, i]] = r
                F.pos[F.routes[r, i]] = i
            F.dirty[r] = False
    _update_top(F)


@nb.njit(cache=True, nogil=True)
def _remove_goals(F, removed, count, dist):
    """Take the goals removed[:count] out of their routes (the legs that stay: no lookup)."""
    for t in range(count):
        F.mark[removed[t]] = True
    for t in range(count):
        r = F.route_of[removed[t]]
        if r < 0:
            continue  # already out with an earlier goal of its route
        row = F.routes[r]
        cum = F.cum[r]
        w = 1
        kept_prev = True   # whether the city before position i stayed
        old_prev = cum[0]  # cum of position i - 1 before the removal
        for i in range(1, F.size[r]):
            c = row[i]
            old = cum[i]
            if F.mark[c]:
                F.route_of[c] = -1
                kept_prev = False
            else:
                if kept_prev:
                    cum[w] = cum[w - 1] + (old - old_prev)
                else:
                    cum[w] = cum[w - 1] + _dist(row[w - 1], c, dist)
                if w != i:
                    row[w] = c
                    F.pos[c] = w
                w += 1
                kept_prev = True
            old_prev = old
        F.size[r] = w
        F.length[r] = cum[w - 1] + _leg(row[w - 1], F.tail[r], dist)
        F.dirty[r] = True
    for t in range(count):
        F.mark[removed[t]] = False
    _update_top(F)


@nb.njit(cache=True, nogil=True)
def _insert_best(F, x, neigh, dist, by_sum):
    """
    Put goal x where the objective grows least, next to one of its candidates.

    Or, if none of them is in a route, at either end of any route.
    """
    # F.x costs two atomic reference-count updates each time: take the arrays once.
    routes, size, tail, route_of, pos = F.routes, F.size, F.tail, F.route_of, F.pos
    owner, length, top = F.owner, F.length, F.top
    best_r = -1
    best_g = -1
    best_key = np.inf
    best_delta = np.inf
    minmax = F.settings[0] == MINMAX and not by_sum
    k = size.shape[0]
    for t in range(neigh.shape[1] + k):
        if t < neigh.shape[1]:
            c = neigh[x, t]
            if c < 0:
                continue
            rb, g1, g2 = _gaps(route_of, owner, pos, size, tail, c)
            if rb < 0:
                continue
        else:
            if best_r >= 0:
                break
            rb = t - neigh.shape[1]
            g1 = 0
            g2 = size[rb] - 1
        for side in range(2):
            g = g1 if side == 0 else g2
            if g < 0:
                continue
            left = routes[rb, g]
            right = _at(routes, size, tail, rb, g + 1)
            delta = _dist(left, x, dist) + _leg(x, right, dist) - _leg(left, right, dist)
            key = max(_others_max(length, top, rb, -1), length[rb] + delta) if minmax else delta
            if key < best_key - _EPS or (key <= best_key + _EPS and delta < best_delta):
                best_key = key
                best_delta = delta
                best_r = rb
                best_g = g
    # Shift the route's tail by one and its cum by the insertion's delta (no lookup). Written
    # with its own names and F's fields: with the hoisted arrays and the candidate loop's c,
    # numba 0.68 compiled this tail to wrong writes (pure Python was right; the state-consistency
    # test catches it).
    row = F.routes[best_r]
    row_cum = F.cum[best_r]
    where = F.pos
    n = F.size[best_r]
    for i in range(n, best_g + 1, -1):
        moved = row[i - 1]
        row[i] = moved
        row_cum[i] = row_cum[i - 1] + best_delta
        where[moved] = i
    row[best_g + 1] = x
    row_cum[best_g + 1] = row_cum[best_g] + _dist(row[best_g], x, dist)
    where[x] = best_g + 1
    F.route_of[x] = best_r
    F.size[best_r] = n + 1
    F.length[best_r] += best_delta
    F.dirty[best_r] = True
    _update_top(F)


@nb.njit(cache=True, nogil=True)
def _ruin_recreate(F, g, want, string, seed, removed, neigh, dist, by_sum):
    """
    Take goal g and up to want - 1 more goals out.

    Its nearest goals, or (``string``) its route's goals around it, so a short route may go whole;
    put them back one by one (in a random order) where the objective grows least, and queue them
    with their neighbours.
    """
    n = F.settings[1]
    count = 0
    if string:
        r = F.route_of[g]
        lo = max(1, F.pos[g] - want // 2)
        hi = min(F.size[r] - 1, lo + want - 1)
        for i in range(lo, hi + 1):
            removed[count] = F.routes[r, i]
            count += 1
    else:
        removed[0] = g
        count = 1
        for t in range(neigh.shape[1]):
            if count >= want:
                break
            c = neigh[g, t]
            if 0 <= c < n:
                removed[count] = c
                count += 1
    # Back in a random order (a small LCG from the kick's seed; in their own order, strings
    # gave 0.3 % longer min-sum tours on random instances).
    state = seed
    for t in range(count - 1, 0, -1):
        state = (state * 6364136223846793005 + 1442695040888963407) & 0x7FFFFFFFFFFFFFFF
        u = state % (t + 1)
        removed[t], removed[u] = removed[u], removed[t]
    _remove_goals(F, removed, count, dist)
    for t in range(count):
        _insert_best(F, removed[t], neigh, dist, by_sum)
    for t in range(count):
        x = removed[t]
        _push(F, x)
        r = F.route_of[x]
        _push(F, F.routes[r, F.pos[x] - 1])
        _push(F, _at(F.routes, F.size, F.tail, r, F.pos[x] + 1))


@nb.njit(cache=True, nogil=True)
def _double_bridge(F, g, a, b, dist):
    """
    Swap two adjacent runs of goal g's route right after g's predecessor; queue their ends.

    This is a double bridge, which 2-opt and Or-opt cannot undo in one step.
    """
    r = F.route_of[g]
    end = F.size[r] - 1
    if end < 4:
        return
    i = F.pos[g] - 1
    longest = max(1, min(200, end // 2))
    lb = 1 + a % longest
    lc = 1 + b % longest
    if i + lb + lc > end:
        i = end - lb - lc
        if i < 0:
            return
    for y in (i, i + 1, i + lb, i + lb + 1, i + lb + lc):
        _push(F, F.routes[r, y])
    _push(F, _at(F.routes, F.size, F.tail, r, i + lb + lc + 1))
    _piece(F, 0, 0, r, 0, i, 0)
    _piece(F, 0, 1, r, i + lb + 1, i + lb + lc, 0)
    _piece(F, 0, 2, r, i + 1, i + lb, 0)
    _piece(F, 0, 3, r, i + lb + lc + 1, end, 0)
    _apply(F, r, 4, -1, 0, dist)


@nb.njit(cache=True, nogil=True)
def _kick_rounds(F, neigh, dist, rand, k0, k1, kicks, max_ruin, threshold, counts):
    """
    Kicks k0..k1-1 of ``kicks`` of the iterated local search (``rand`` rows).

    ``counts[1]`` counts the kept ones. A kick is kept if the objective is at most ``threshold``
    (relative, shrinking linearly to 0 over the kicks) worse than the kept solution's; the best
    solution found is the record.
    """
    n = F.settings[1]
    minmax = F.settings[0] == MINMAX
    removed = np.empty(2 * MAX_RUIN, dtype=np.int64)
    kept_worst, kept_total = _objective(F.length)
    for kick in range(k0, k1):
        g = rand[kick, 0] % n
        # Half the kicks change one route's order, half which goals the routes hold: a goal's
        # nearest goals, or a string of its route.
        kind = (rand[kick, 1] >> 8) & 3
        if kind < 2:
            _double_bridge(F, g, rand[kick, 1], rand[kick, 2], dist)
        elif kind == 2:
            _ruin_recreate(F, g, 1 + rand[kick, 1] % max_ruin, False, rand[kick, 2], removed,
                           neigh, dist, minmax and (rand[kick, 2] >> 9) & 1)
        else:
            # A string up to a whole short route (the way to empty a route: min-sum).
            goals_of_route = F.size[F.route_of[g]] - 1
            longest = max(max_ruin, min(goals_of_route, removed.shape[0]))
            _ruin_recreate(F, g, 1 + rand[kick, 1] % longest, True, rand[kick, 2], removed,
                           neigh, dist, minmax and (rand[kick, 2] >> 9) & 1)
        _local_search(F, neigh, dist, counts, -1)
        worst, total = _objective(F.length)
        slack = 1.0 + threshold * (1.0 - kick / kicks)
        if minmax:
            keep = worst <= kept_worst * slack + _EPS
        else:
            keep = total <= kept_total * slack + _EPS
        if keep:
            kept_worst, kept_total = worst, total
            _keep_best(F)
            counts[1] += 1
            _record(F, worst, total, minmax)
        else:
            _restore_best(F)


@nb.njit(cache=True, nogil=True)
def _record(F, worst, total, minmax):
    """Make the current solution the record if it is better."""
    better = (worst < F.record[0] - _EPS or (worst <= F.record[0] + _EPS
                                             and total < F.record[1] - _EPS)) if minmax \
        else total < F.record[1] - _EPS
    if better:
        F.record[0] = worst
        F.record[1] = total
        for r in range(F.size.shape[0]):
            F.record_routes[r, :F.size[r]] = F.routes[r, :F.size[r]]
            F.record_size[r] = F.size[r]


@nb.njit(cache=True, nogil=True)
def _route_length(route, tail, dist):
    total = 0.0
    for i in range(1, route.shape[0]):
        total += _dist(route[i - 1], route[i], dist)
    return total + _leg(route[route.shape[0] - 1], tail, dist)


def route_objective(routes: list[np.ndarray], tails: np.ndarray, dist) -> tuple[float, float]:
    """Return (longest route, sum of the routes) of routes as :func:`improve_fleet` takes them."""
    lengths = [_route_length(np.asarray(r, dtype=np.int64), int(t), dist)
               for r, t in zip(routes, tails)]
    return (max(lengths), float(sum(lengths))) if lengths else (0.0, 0.0)


def _fleet_state(routes: list[np.ndarray], tails: np.ndarray, neigh: np.ndarray, goals: int,
                 objective: int, dist) -> FleetRoutes:
    """Return the kernels' state of the routes (each its start city, then its goals)."""
    k = len(routes)
    cities = len(neigh)
    cap = goals + 1
    grid = np.zeros((k, cap), dtype=np.int64)
    size = np.zeros(k, dtype=np.int64)
    route_of = np.full(cities, -1, dtype=np.int64)
    pos = np.zeros(cities, dtype=np.int64)
    owner = np.full(cities, -1, dtype=np.int64)
    for r, route in enumerate(routes):
        grid[r, :len(route)] = route
        size[r] = len(route)
        if tails[r] >= 0 and tails[r] != route[0]:
            owner[tails[r]] = r
    F = FleetRoutes(
        routes=grid, size=size, tail=np.asarray(tails, dtype=np.int64), route_of=route_of,
        pos=pos, owner=owner, cum=np.zeros((k, cap)), length=np.zeros(k),
        top=np.full(3, -1, dtype=np.int64), dirty=np.zeros(k, dtype=np.bool_),
        best_routes=grid.copy(), best_size=size.copy(), best_cum=np.zeros((k, cap)),
        best_length=np.zeros(k), record_routes=grid.copy(), record_size=size.copy(),
        record=np.full(2, np.inf), queue=np.zeros(max(goals, 1), dtype=np.int64),
        inq=np.zeros(cities, dtype=np.bool_), mark=np.zeros(cities, dtype=np.bool_),
        head_tail=np.zeros(2, dtype=np.int64),
        scratch=np.zeros((2, cap), dtype=np.int64), scratch_cum=np.zeros((2, cap)),
        pieces=np.zeros((2, 4, 4), dtype=np.int64),
        settings=np.array([objective, goals], dtype=np.int64),
        ndist=neighbour_distances(neigh, dist))
    for r in range(k):
        _recompute(F, r, 0, dist)
    _update_top(F)
    _keep_best(F)
    return F


def improve_fleet(routes: list[np.ndarray], tails: np.ndarray, neighbours: np.ndarray, dist,
                  goals: int, *, objective: str = 'minmax', kicks: int = 0, seed: int = 0,
                  deadline: float | None = None,
                  cancelled: Callable[[], bool] | None = None,
                  progress: Callable[[float, float], None] | None = None) -> list[np.ndarray]:
    """
    Improve k routes by the local search, then ``kicks`` kicks of the iterated local search.

    Parameters
    ----------
    routes:
        Per robot its start city, then its goals in visiting order. Cities ``0..goals-1`` are
        the goals (each in exactly one route); starts and fixed ends are further cities.
    goals:
        The number of goal cities (the first ``goals`` cities).
    tails:
        (k,) where each route ends after its goals: its start (closed), its fixed end, or -1
        (open: the last goal).
    neighbours:
        (cities, K) candidate cities of each city, nearest first (-1 padded).
    dist:
        (cities, cities) distance matrix, or a closed sparse metric of the cities.
    objective:
        ``'minmax'`` (the longest route, then the sum) or ``'minsum'``.
    kicks, seed, deadline, cancelled, progress:
        As :func:`~.local_search.improve_tour`: seeded kicks; no chunk of kicks starts after
        the ``deadline``; ``cancelled()`` polled between chunks (raises
        :class:`~tsp_mds_planner.errors.PlanCancelled`); ``progress(fraction, objective)``
        after each chunk (the objective: the longest route, or the sum).

    Returns
    -------
    list of ndarray
        The improved routes, in the same form.

    """
    code = OBJECTIVES[objective]
    if isinstance(dist, np.ndarray):
        dist = np.ascontiguousarray(dist, dtype=float)
    neigh = np.ascontiguousarray(neighbours, dtype=np.int64)
    F = _fleet_state([np.asarray(r, dtype=np.int64) for r in routes],
                     np.asarray(tails, dtype=np.int64), neigh, goals, code, dist)
    if goals >= 1:
        counts = np.zeros(2, dtype=np.int64)
        _descend(F, neigh, dist, counts, cancelled)
        kicks = max(int(kicks), 0)
        rand = np.random.default_rng(seed).integers(0, 2**31 - 1, size=(kicks, 3),
                                                    dtype=np.int64)
        max_ruin = int(max(1, min(MAX_RUIN, goals // 2, neigh.shape[1] + 1)))
        threshold = THRESHOLD[code]
        worst, total = _objective(F.length)
        _record(F, worst, total, code == MINMAX)
        for k0 in range(0, kicks, KICKS_PER_CALL):
            if cancelled is not None and cancelled():
                raise PlanCancelled('refinement cancelled')
            if deadline is not None and time.perf_counter() >= deadline:
                break
            k1 = min(kicks, k0 + KICKS_PER_CALL)
            _kick_rounds(F, neigh, dist, rand, k0, k1, kicks, max_ruin, threshold, counts)
            if progress is not None:
                progress(k1 / kicks, F.record[0] if code == MINMAX else F.record[1])
        return [F.record_routes[r, :F.record_size[r]].copy() for r in range(len(routes))]
    return [F.routes[r, :F.size[r]].copy() for r in range(len(routes))]


def _descend(F: FleetRoutes, neigh: np.ndarray, dist, counts: np.ndarray,
             cancelled: Callable[[], bool] | None) -> None:
    """
    Run the local search until a whole round over every goal makes no move.

    A move elsewhere can change which moves the longest route allows; the result becomes the best.
    """
    def search(steps: int) -> bool:
        _local_search(F, neigh, dist, counts, steps)
        return F.head_tail[0] == F.head_tail[1]

    try:
        while True:
            before = int(counts[0])
            _queue_all(F)
            run_until_done(search, what='refinement', cancelled=cancelled)
            if counts[0] == before:
                break
    except PrecomputeCancelled:
        raise PlanCancelled('refinement cancelled') from None
    _keep_best(F)
