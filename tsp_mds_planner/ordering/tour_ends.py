"""
How a tour ends: closed (back to its start), open (at any goal) or fixed (at a given point).

The SOM gives a ring; :func:`cut_ring` turns it into the best path from the start (to the end).
The local search works on closed tours only; :func:`end_matrix` adds a dummy city whose ring
neighbours must be the path's ends, so a closed tour under it is a path with the right ends plus
a constant, and :func:`search_path` runs the search on such a tour and takes the dummy out again.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .local_search import improve_tour, nearest_neighbours

__all__ = ['cut_ring', 'end_matrix', 'improve_path', 'search_path']


def cut_ring(ring: np.ndarray, first: int, last: int,
             leg: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """
    Return the shortest path from ``first`` (to ``last`` if >= 0) made from a ring of cities.

    ``first`` and ``last`` are taken out of the ring, the rest is cut open between two ring
    neighbours and run in either direction; the cut and direction with the shortest path under
    ``leg(a, b)`` (distances of index arrays, broadcasting) win.
    """
    ring = np.asarray(ring, dtype=np.int64)
    rest = ring[(ring != first) & (ring != last)]
    tail = [last] if last >= 0 else []
    if not len(rest):
        return np.array([first, *tail], dtype=np.int64)
    nxt = np.roll(rest, -1)
    inner = leg(rest, nxt)  # inner[i]: rest[i] -> rest[i + 1], the leg a cut removes
    # Forward: first -> rest[i + 1] ... rest[i] (-> last); backward: first -> rest[i] ...
    forward = leg(first, nxt) - inner
    backward = leg(first, rest) - inner
    if last >= 0:
        forward = forward + leg(rest, last)
        backward = backward + leg(nxt, last)
    best = int(np.argmin(np.concatenate([forward, backward])))
    path = np.roll(rest, -(best % len(rest) + 1))
    if best >= len(rest):
        path = path[::-1]
    return np.concatenate([[first], path, tail]).astype(np.int64)


def end_matrix(dist: np.ndarray, first: int, last: int) -> np.ndarray:
    """
    ``dist`` with a dummy city appended whose ring neighbours must be the path's ends.

    A closed tour through the cities and the dummy (index ``len(dist)``) under this matrix is
    a path from ``first`` through every city, to ``last`` if ``last >= 0`` (a fixed end), else
    to any city (an open end), plus a constant. Open end: the dummy costs 0 to every city and
    every other leg at ``first`` costs ``big`` more, so ``first`` is next to the dummy. Fixed
    end: the dummy costs 0 to ``first`` and ``last`` and ``big`` to every other city.
    """
    c = len(dist)
    # Any path costs at most (c - 1) max(dist); a tour breaking the rule pays big once more,
    # so big above c max(dist) makes every such tour longer than every valid one. It is kept
    # this small (not "huge") so the search's length sums keep their precision.
    big = (c + 1) * float(np.max(dist, initial=0.0)) + 1.0
    out = np.zeros((c + 1, c + 1))
    out[:c, :c] = dist
    if last < 0:
        out[first, :c] += big
        out[:c, first] += big
        out[first, first] = 0.0
    else:
        out[c, :c] = out[:c, c] = big
        out[c, [first, last]] = out[[first, last], c] = 0.0
        out[c, c] = 0.0
    return out


def improve_path(order: np.ndarray, dist: np.ndarray, first: int, last: int, end_mode: str,
                 k: int, **search) -> np.ndarray:
    """
    Local search on the tour or path ``order`` (starting at ``first``) for its objective.

    Under the matrix ``dist`` (``k`` candidate neighbours per city; ``search`` as in
    :func:`~.local_search.improve_tour`).
    """
    if end_mode != 'closed':
        dist = end_matrix(dist, first, last)
    return search_path(order, nearest_neighbours(dist, k), dist, last, end_mode, **search)


def search_path(order: np.ndarray, neighbours: np.ndarray, dist, last: int, end_mode: str,
                **search) -> np.ndarray:
    """
    :func:`~.local_search.improve_tour` of the tour or path ``order`` under ``dist``.

    ``dist`` is a matrix or a sparse metric; unless closed, the last city of ``neighbours`` is the
    dummy of :func:`end_matrix`, added to the tour and taken out of the result.
    """
    if end_mode == 'closed':
        return improve_tour(order, neighbours, dist, **search)
    dummy = len(neighbours) - 1
    tour = improve_tour(np.append(order, dummy), neighbours, dist, **search)
    if tour[-1] != dummy:  # the dummy is next to the start: run the ring the other way
        tour = np.concatenate([tour[:1], tour[1:][::-1]])
    if tour[-1] != dummy or (last >= 0 and tour[-2] != last):
        raise AssertionError('the local search broke the path ends')  # cannot happen
    return tour[:-1]
