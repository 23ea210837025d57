"""
Ring self-organizing map for the TSP in R^m.

This is Faigl's adaptation of the elastic-ring SOM (J. Faigl, M. Kulich, V. Vonasek, L. Preucil,
*An application of the self-organizing map in the non-Euclidean Traveling Salesman Problem*,
Neurocomputing 74(5), 2011) with winner inhibition: a ring of ``M = beta * n`` neurons; in every
epoch the goals are presented in a random order, each picks the nearest neuron that has not won
yet in this epoch, and the winner and its ring neighbours move towards the goal with strength
``mu * exp(-d^2 / G^2)`` for ring distance ``d < 0.2 M``. The gain ``G`` starts at
``10 + 0.06 n`` and decays by ``(1 - alpha)`` per epoch. Training stops when every goal is within
``delta`` of its winner (in units of the goals' extent) or after ``max_epochs``. Winner inhibition
makes the winners of the last epoch distinct, so the goal order is read off the ring directly.

Two changes keep it fast at large ``n`` (tens of thousands of goals):

- The winner search uses a uniform grid over the first three principal axes of the goals
  (:func:`_train_epoch`). It is exact: the projection distance lower-bounds the full distance,
  the neurons' projections are updated with them and a neuron that leaves its cell is moved at
  once, and the search widens shells of cells until no unvisited neuron can be nearer than the
  best found. It gives the winners of a brute-force search (the lowest index among equal
  distances). Epochs in which it would cost more (the ring far from the goals and moving a lot)
  and small rings use the brute-force search.
- A coarse-to-fine ring: while the gain spans more than ``2 * DECIMATION_GAIN`` neurons, the
  ring has ``s`` times fewer neurons (``s`` a power of two), the gain is divided by ``s`` and a
  random ``1/s`` of the goals (the first of the epoch's presentation order) is presented per
  epoch; when the gain halves, the ring is resampled to twice as many neurons. A neighbourhood of
  ``G`` neurons is a smooth stretch of the ring, which the coarse ring carries as well; it bounds
  the neighbourhood update, otherwise ``O(n G)`` per epoch with ``G`` proportional to ``n``. It
  also gave slightly shorter tours than the full ring from the first epoch on h2 (100 to 5000
  goals, 3 to 5 seeds).
"""

from __future__ import annotations

import math
from typing import Callable

import numba as nb
import numpy as np

from ..errors import PlanCancelled


#: Smallest neighbourhood gain: below it only the winner itself moves noticeably.
_MIN_GAIN = 1e-3
#: Largest gain (in ring neurons) trained at full resolution; above it the ring is decimated.
DECIMATION_GAIN = 8.0
#: Below this many neurons the winner search is brute force (the grid does not pay off).
GRID_MIN_NEURONS = 256
#: Principal axes the winner-search grid is built over.
_GRID_AXES = 3
#: Goals per occupied grid cell the cell size aims at: while the gain is above FINE_GAIN
#: neurons (the ring still moves a lot, large cells mean fewer moves between cells) and below
#: it (a settled ring: small cells mean fewer candidates per search).
_GOALS_PER_CELL = 6.0
FINE_GAIN = 4.0
_FINE_GOALS_PER_CELL = 1.5
#: Grid arguments of a brute-force epoch (unused by it).
_NO_GRID = (np.zeros(3), 1.0, np.ones(3, dtype=np.int64))
#: End of a bucket's list of neurons.
_NIL = -1


@nb.njit(cache=True, nogil=True)
def _bucket_of(p, lo, h, dims, mask):
    """
    Hash bucket of the grid cell of projected point ``p`` (clamped to the grid).

    The table has ``mask + 1`` buckets (a power of two).
    """
    x = min(max(int(math.floor((p[0] - lo[0]) / h)), 0), dims[0] - 1)
    y = min(max(int(math.floor((p[1] - lo[1]) / h)), 0), dims[1] - 1)
    z = min(max(int(math.floor((p[2] - lo[2]) / h)), 0), dims[2] - 1)
    return _hash(x, y, z, mask)


@nb.njit(cache=True, nogil=True)
def _hash(x, y, z, mask):
    return ((x * 73856093) ^ (y * 19349663) ^ (z * 83492791)) & mask


@nb.njit(cache=True, nogil=True)
def _link(j, b, head, nxt, prv):
    nxt[j] = head[b]
    prv[j] = _NIL
    if head[b] != _NIL:
        prv[head[b]] = j
    head[b] = j


@nb.njit(cache=True, nogil=True)
def _unlink(j, b, head, nxt, prv):
    if prv[j] != _NIL:
        nxt[prv[j]] = nxt[j]
    else:
        head[b] = nxt[j]
    if nxt[j] != _NIL:
        prv[nxt[j]] = prv[j]


@nb.njit(cache=True, fastmath=True, nogil=True)
def _dist2(goals, g, neurons, j, m):
    s = 0.0
    for c in range(m):
        t = neurons[j, c] - goals[g, c]
        s += t * t
    return s


@nb.njit(cache=True, fastmath=True, nogil=True)
def _train_epoch(goals, m, neurons, presentation, count, mu, gain, use_grid, lo, h, dims,
                 winner, work):
    """
    One epoch: present goals ``presentation[:count]``.

    Return the largest squared goal-to-winner distance.

    ``goals`` (n, m + 3) and ``neurons`` (M, m + 3) carry their coordinates in R^m and, in the
    last three columns, their projections on the grid axes; the update is linear, so it keeps the
    neurons' projections exact. ``winner`` (n,) receives each presented goal's winning neuron.
    With ``use_grid`` the winner search uses the grid of origin ``lo``, cell size ``h`` and
    ``dims`` cells per axis, else it is brute force. ``work`` accumulates the distance
    evaluations and the cells visited of grid searches.

    The grid's cells are hashed into about M buckets, each a doubly linked list of its neurons
    (the grid over the goals' bounding box has far more cells than neurons when the goals lie on
    a surface; a bucket shared by several cells only adds candidates, all checked exactly). A
    neuron that moves to another bucket is relinked at once, so the index is exact throughout.
    """
    big_m, w = neurons.shape
    inhibited = np.zeros(big_m, dtype=np.bool_)
    worst = 0.0
    reach = min(int(0.2 * big_m), int(4.0 * gain) + 1)
    g2 = gain * gain
    strength = np.empty(2 * reach + 1)
    for dd in range(-reach, reach + 1):
        strength[dd + reach] = mu * math.exp(-dd * dd / g2)
    buckets = 1
    while use_grid and buckets < big_m:
        buckets *= 2
    mask = buckets - 1
    head = np.full(buckets, _NIL, dtype=np.int64)
    nxt = np.empty(big_m, dtype=np.int64)
    prv = np.empty(big_m, dtype=np.int64)
    bucket = np.empty(big_m, dtype=np.int64)
    if use_grid:
        for j in range(big_m - 1, -1, -1):
            bucket[j] = _bucket_of(neurons[j, m:], lo, h, dims, mask)
            _link(j, bucket[j], head, nxt, prv)
    for k in range(count):
        g = presentation[k]
        best = np.inf
        bi = -1
        brute = not use_grid
        if use_grid:
            p = goals[g, m:]
            cx = min(max(int(math.floor((p[0] - lo[0]) / h)), 0), dims[0] - 1)
            cy = min(max(int(math.floor((p[1] - lo[1]) / h)), 0), dims[1] - 1)
            cz = min(max(int(math.floor((p[2] - lo[2]) / h)), 0), dims[2] - 1)
            # Distance from the goal's projection to the faces of its cell (axes with >1 cell).
            edge = np.inf
            rmax = 0
            for a, ca in ((0, cx), (1, cy), (2, cz)):
                if dims[a] > 1:
                    f = p[a] - lo[a] - ca * h
                    edge = min(edge, max(min(f, h - f), 0.0))
                rmax = max(rmax, ca, dims[a] - 1 - ca)
            if edge == np.inf:
                edge = 0.0
            for r in range(rmax + 1):
                # A search that would visit more cells than a brute-force search checks neurons
                # (the free neurons near the goal have all won already) ends by brute force.
                if (2 * r + 1) ** 3 > big_m // 16:
                    brute = True
                    break
                for dx in range(-r, r + 1):
                    x = cx + dx
                    if x < 0 or x >= dims[0]:
                        continue
                    for dy in range(-r, r + 1):
                        y = cy + dy
                        if y < 0 or y >= dims[1]:
                            continue
                        step = 1 if abs(dx) == r or abs(dy) == r else 2 * r
                        dz = -r
                        while dz <= r:
                            z = cz + dz
                            if 0 <= z < dims[2]:
                                work[1] += 1
                                j = head[_hash(x, y, z, mask)]
                                while j != _NIL:
                                    if not inhibited[j]:
                                        work[0] += 1
                                        d = _dist2(goals, g, neurons, j, m)
                                        if d < best or (d == best and j < bi):
                                            best = d
                                            bi = j
                                    j = nxt[j]
                            if step == 0:
                                break
                            dz += step
                # Unvisited cells lie at least r*h + edge away in projection.
                bound = r * h + edge
                if bi >= 0 and best <= bound * bound:
                    break
        if brute:
            # Lowest index among equal distances, as the grid search.
            for j in range(big_m):
                if not inhibited[j]:
                    d = _dist2(goals, g, neurons, j, m)
                    if d < best or (d == best and j < bi):
                        best = d
                        bi = j
        inhibited[bi] = True
        winner[g] = bi
        worst = max(worst, best)
        for dd in range(-reach, reach + 1):
            j = bi + dd
            if j < 0:
                j += big_m
            elif j >= big_m:
                j -= big_m
            f = strength[dd + reach]
            for c in range(w):
                neurons[j, c] += f * (goals[g, c] - neurons[j, c])
            if use_grid:
                b = _bucket_of(neurons[j, m:], lo, h, dims, mask)
                if b != bucket[j]:
                    _unlink(j, bucket[j], head, nxt, prv)
                    _link(j, b, head, nxt, prv)
                    bucket[j] = b
    return worst


def _grid(proj: np.ndarray, sample: np.ndarray,
          goals_per_cell: float) -> tuple[np.ndarray, float, np.ndarray]:
    """
    Origin, cell size and cells per axis of the winner-search grid over projected goals.

    The grid covers all goals ``proj``; the cell size is searched (by bisection on its
    logarithm) so that the goals presented per epoch, ``sample``, occupy about
    ``len(sample) / goals_per_cell`` cells, whatever the dimension of the set they lie on.
    """
    lo = proj.min(axis=0)
    span = np.maximum(proj.max(axis=0) - lo, 1e-12)
    target = len(sample) / goals_per_cell
    a, b = math.log(float(span.max()) / (8.0 * len(sample))), math.log(float(span.max()))
    for _ in range(12):
        h = math.exp(0.5 * (a + b))
        keys = np.floor((sample - lo) / h).astype(np.int64)
        occupied = len(np.unique(keys[:, 0] * (1 << 40) + keys[:, 1] * (1 << 20) + keys[:, 2]))
        if occupied > target:
            a = math.log(h)
        else:
            b = math.log(h)
    h = math.exp(b)
    dims = np.minimum(np.floor(span / h).astype(np.int64) + 1, 1 << 20)
    return lo, h, dims


def _grid_cost(work: np.ndarray) -> float:
    """
    Cost of a grid epoch from its counts, in brute-force distance evaluations.

    The counts are distance evaluations and cells visited.
    """
    return float(2.5 * work[0] + 1.5 * work[1])


def _resample_ring(neurons: np.ndarray, size: int) -> np.ndarray:
    """Return the closed ring ``neurons`` linearly resampled to ``size`` evenly spaced neurons."""
    old = len(neurons)
    t = np.arange(size) * (old / size)
    i0 = np.floor(t).astype(np.int64)
    frac = (t - i0)[:, None]
    return np.ascontiguousarray((1.0 - frac) * neurons[i0 % old] + frac * neurons[(i0 + 1) % old])


def _decimation(gain: float) -> int:
    """Ring decimation factor (a power of two) for gain ``gain`` in full-ring neurons."""
    s = 1
    while gain / (2 * s) >= DECIMATION_GAIN:
        s *= 2
    return s


def som_order(points: np.ndarray, *, seed: int = 0, neurons_per_goal: float = 2.5,
              learning_rate: float = 0.6, gain_decay: float = 0.1, max_epochs: int = 200,
              delta: float = 1e-3,
              cancelled: Callable[[], bool] | None = None,
              progress: Callable[[float], None] | None = None) -> tuple[np.ndarray, int]:
    """
    Order points (n, m) by a ring SOM; returns ``(order, epochs)``, order starting at 0.

    Parameters
    ----------
    points:
        Goals in R^m (lifted goals).
    seed:
        Seeds the goal presentation order of every epoch.
    neurons_per_goal, learning_rate, gain_decay, max_epochs, delta:
        beta, mu, alpha, the epoch limit and the stopping distance (relative to the extent of
        the goals) of the SOM described in the module docstring.
    cancelled:
        Polled between epochs; raises :class:`~tsp_mds_planner.errors.PlanCancelled`.
    progress:
        Called after each epoch with the share of ``max_epochs`` done (training usually
        converges, and stops, well before the last).

    """
    pts = np.asarray(points, dtype=float)
    n = len(pts)
    if n <= 3:
        return np.arange(n), 0
    center = pts.mean(axis=0)
    extent = float(np.ptp(pts, axis=0).max()) or 1.0
    goals = (pts - center) / extent
    m = goals.shape[1]
    big_m = max(int(math.ceil(neurons_per_goal * n)), n)
    _, _, vt = np.linalg.svd(goals, full_matrices=False)
    axes = np.zeros((_GRID_AXES, m))
    axes[:min(_GRID_AXES, len(vt))] = vt[:_GRID_AXES]
    # Initial ring: a small circle in the plane of the two main axes of the goals.
    plane = vt[:2] if len(vt) >= 2 else np.eye(2, m)
    gain = 10.0 + 0.06 * n
    s = _decimation(gain)
    size = max(int(math.ceil(big_m / s)), 8) if s > 1 else big_m
    ang = 2.0 * np.pi * np.arange(size) / size
    neurons = 0.05 * (np.cos(ang)[:, None] * plane[0] + np.sin(ang)[:, None] * plane[1])
    # Coordinates, then projections on the grid axes: one update moves both.
    goals_aug = np.ascontiguousarray(np.hstack([goals, goals @ axes.T]))
    neurons = np.ascontiguousarray(np.hstack([neurons, neurons @ axes.T]))
    rng = np.random.default_rng(seed)
    # One permutation per epoch, drawn as the epoch starts (max_epochs * n indices at once
    # would be 80 MB at 50,000 goals); the same sequence as drawing them all first.
    first = None
    winner = np.empty(n, dtype=np.int64)
    epochs, grid_level, grid = 0, (0, False), None
    # While the ring is far from the goals and moves a lot, a grid search costs more than a
    # brute-force one; after such an epoch the grid is tried again once the gain has halved.
    # (The choice is made from counts, not times, and both give the same winners.)
    retry_gain = np.inf
    work = np.zeros(2, dtype=np.int64)
    # One epoch per kernel call, so a cancellation takes effect within one epoch.
    for ep in range(max_epochs):
        if cancelled is not None and cancelled():
            raise PlanCancelled('ordering cancelled')
        presentation = rng.permutation(n)
        if first is None:
            first = presentation
        level = _decimation(gain)
        if level < s:
            s = level
            neurons = _resample_ring(neurons, big_m if s == 1 else int(math.ceil(big_m / s)))
        count = n if s == 1 else min(int(math.ceil(n / s)), len(neurons))
        use_grid = len(neurons) >= GRID_MIN_NEURONS and gain < retry_gain
        fine = gain / s < FINE_GAIN
        if use_grid and grid_level != (s, fine):
            # A coarse ring is sparser: its cells are sized for the goals presented per epoch.
            grid_level = (s, fine)
            grid = _grid(goals_aug[:, m:], goals_aug[presentation[:count], m:],
                         _FINE_GOALS_PER_CELL if fine else _GOALS_PER_CELL)
        lo, h, dims = grid if use_grid else _NO_GRID
        worst = _train_epoch(goals_aug, m, neurons, presentation, count, learning_rate, gain / s,
                             use_grid, lo, h, dims, winner, work)
        if use_grid and _grid_cost(work) > count * len(neurons):
            retry_gain = 0.5 * gain
        work[:] = 0
        epochs = ep + 1
        if progress is not None:
            progress(epochs / max_epochs)
        gain = max(gain * (1.0 - gain_decay), _MIN_GAIN)
        if s == 1 and math.sqrt(worst) < delta:
            break
    if s > 1:
        # Stopped on a coarse ring (max_epochs): assign every goal on the full ring, moving
        # nothing (learning rate 0).
        neurons = _resample_ring(neurons, big_m)
        first = rng.permutation(n) if first is None else first
        use_grid = big_m >= GRID_MIN_NEURONS
        lo, h, dims = (_grid(goals_aug[:, m:], goals_aug[:, m:], _FINE_GOALS_PER_CELL)
                       if use_grid else _NO_GRID)
        _train_epoch(goals_aug, m, neurons, first, n, 0.0, _MIN_GAIN, use_grid, lo, h, dims,
                     winner, work)
    order = np.argsort(winner, kind='stable')
    start = int(np.flatnonzero(order == 0)[0])
    return np.roll(order, -start), epochs
