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
from typing import Callable, NamedTuple, Sequence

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
                 winner, work, rings):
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

    ``rings`` (:class:`Rings`) cuts the neurons into rings: a winner's neighbourhood stays in
    its ring, neurons ``rings.reserved`` (won by the anchors) are not free to win, and with
    ``rings.balanced`` a neuron's squared distance counts ``rings.bias2`` of its ring times.
    """
    big_m, w = neurons.shape
    inhibited = rings.reserved.copy()
    worst = 0.0
    reach_max = 0
    for r in range(rings.start.shape[0] - 1):
        size = rings.start[r + 1] - rings.start[r]
        reach_max = max(reach_max, min(int(0.2 * size), int(4.0 * gain) + 1))
    strength = _strengths(mu, gain, reach_max)
    balanced = rings.balanced
    least_bias2 = 1.0
    if balanced:
        least_bias2 = np.min(rings.bias2)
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
                                        if balanced:
                                            d *= rings.bias2[rings.ring_of[j]]
                                        if d < best or (d == best and j < bi):
                                            best = d
                                            bi = j
                                    j = nxt[j]
                            if step == 0:
                                break
                            dz += step
                # Unvisited cells lie at least r*h + edge away in projection.
                bound = r * h + edge
                if bi >= 0 and best <= bound * bound * least_bias2:
                    break
        if brute:
            # Lowest index among equal distances, as the grid search.
            for j in range(big_m):
                if not inhibited[j]:
                    d = _dist2(goals, g, neurons, j, m)
                    if balanced:
                        d *= rings.bias2[rings.ring_of[j]]
                    if d < best or (d == best and j < bi):
                        best = d
                        bi = j
        inhibited[bi] = True
        winner[g] = bi
        if balanced:
            best = _dist2(goals, g, neurons, bi, m)
        worst = max(worst, best)
        ring = rings.ring_of[bi]
        rs = rings.start[ring]
        re = rings.start[ring + 1]
        reach = min(int(0.2 * (re - rs)), int(4.0 * gain) + 1)
        for dd in range(-reach, reach + 1):
            j = bi + dd
            if j < rs:
                j += re - rs
            elif j >= re:
                j -= re - rs
            f = strength[dd + reach_max]
            for c in range(w):
                neurons[j, c] += f * (goals[g, c] - neurons[j, c])
            if use_grid:
                b = _bucket_of(neurons[j, m:], lo, h, dims, mask)
                if b != bucket[j]:
                    _unlink(j, bucket[j], head, nxt, prv)
                    _link(j, b, head, nxt, prv)
                    bucket[j] = b
    return worst


@nb.njit(cache=True, fastmath=True, nogil=True)
def _strengths(mu, gain, reach):
    """``mu exp(-d^2 / G^2)`` for ring distances d = -reach..reach."""
    g2 = gain * gain
    strength = np.empty(2 * reach + 1)
    for dd in range(-reach, reach + 1):
        strength[dd + reach] = mu * math.exp(-dd * dd / g2)
    return strength


@nb.njit(cache=True, fastmath=True, nogil=True)
def _anchor_epoch(anchors, anchor_ring, m, neurons, mu, gain, rings, anchor_winner):
    """
    Present each anchor (its robot's start or end) to its own ring only.

    Its nearest free neuron there wins, is reserved for it in this epoch and pulls its
    neighbourhood.
    """
    rings.reserved[:] = False
    for a in range(anchors.shape[0]):
        ring = anchor_ring[a]
        rs = rings.start[ring]
        re = rings.start[ring + 1]
        best = np.inf
        bi = -1
        for j in range(rs, re):
            if not rings.reserved[j]:
                d = _dist2(anchors, a, neurons, j, m)
                if d < best:
                    best = d
                    bi = j
        rings.reserved[bi] = True
        anchor_winner[a] = bi
        reach = min(int(0.2 * (re - rs)), int(4.0 * gain) + 1)
        strength = _strengths(mu, gain, reach)
        for dd in range(-reach, reach + 1):
            j = bi + dd
            if j < rs:
                j += re - rs
            elif j >= re:
                j -= re - rs
            f = strength[dd + reach]
            for c in range(neurons.shape[1]):
                neurons[j, c] += f * (anchors[a, c] - neurons[j, c])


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
    big_m = max(int(math.ceil(neurons_per_goal * n)), n)
    _, _, vt = np.linalg.svd(goals, full_matrices=False)
    # Initial ring: a small circle in the plane of the two main axes of the goals.
    plane = vt[:2] if len(vt) >= 2 else np.eye(2, goals.shape[1])
    trained = _train(goals, vt, [big_m], [np.zeros(goals.shape[1])], plane,
                     np.zeros((0, goals.shape[1])), np.zeros(0, dtype=np.int64), seed=seed,
                     learning_rate=learning_rate, gain_decay=gain_decay,
                     max_epochs=max_epochs, delta=delta, gain=10.0 + 0.06 * n,
                     cancelled=cancelled, progress=progress)
    order = np.argsort(trained.winner, kind='stable')
    start = int(np.flatnonzero(order == 0)[0])
    return np.roll(order, -start), trained.epochs


class Rings(NamedTuple):
    """How the SOM's neurons form rings (see :func:`_train_epoch`)."""

    start: np.ndarray     # (R + 1,) int64: ring r is neurons start[r]..start[r + 1] - 1
    ring_of: np.ndarray   # (M,) int64
    bias2: np.ndarray     # (R,) float64: squared distance factor of each ring's neurons
    reserved: np.ndarray  # (M,) bool: neurons the anchors won in this epoch
    balanced: bool        # whether bias2 applies


def _rings(sizes: Sequence[int], bias2: np.ndarray, balanced: bool) -> Rings:
    sizes = np.asarray(sizes, dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    return Rings(start=start, ring_of=np.repeat(np.arange(len(sizes)), sizes).astype(np.int64),
                 bias2=bias2, reserved=np.zeros(int(start[-1]), dtype=np.bool_),
                 balanced=balanced)


def _resample_rings(neurons: np.ndarray, rings: Rings, sizes: Sequence[int]) -> np.ndarray:
    """Each ring of ``neurons`` resampled to its new size (see :func:`_resample_ring`)."""
    if len(sizes) == 1:
        return _resample_ring(neurons, int(sizes[0]))
    return np.ascontiguousarray(np.vstack([
        _resample_ring(neurons[rings.start[r]:rings.start[r + 1]], int(size))
        for r, size in enumerate(sizes)]))


class Trained(NamedTuple):
    """What :func:`_train` returns: every goal's and anchor's winning neuron at full size."""

    winner: np.ndarray         # (n,) neuron index of each goal
    anchor_winner: np.ndarray  # (A,) neuron index of each anchor
    rings: Rings               # the full-size rings
    epochs: int


#: Balance of the rings for min-max: a ring's squared distances count (1 + BALANCE (L / mean L
#: - 1))^2 times, L its length in R^m, clipped to BALANCE_CLIP, so a long ring wins less.
BALANCE = 0.5
BALANCE_CLIP = (0.5, 2.0)


def _train(goals: np.ndarray, vt: np.ndarray, ring_sizes: Sequence[int],
           centers: Sequence[np.ndarray], plane: np.ndarray, anchors: np.ndarray,
           anchor_ring: np.ndarray, *, seed: int, learning_rate: float, gain_decay: float,
           max_epochs: int, delta: float, gain: float, balanced: bool = False,
           cancelled: Callable[[], bool] | None,
           progress: Callable[[float], None] | None) -> Trained:
    """
    Train rings of ``ring_sizes`` neurons on the normalized ``goals`` (n, m) and ``anchors``.

    Each ring first is a small circle in ``plane`` around its ``centers`` entry; each anchor is
    presented to its ring ``anchor_ring`` only, every epoch, before the goals.
    """
    n, m = goals.shape
    axes = np.zeros((_GRID_AXES, m))
    axes[:min(_GRID_AXES, len(vt))] = vt[:_GRID_AXES]
    full = [int(x) for x in ring_sizes]
    s = _decimation(gain)
    sizes = [max(int(math.ceil(x / s)), 8) if s > 1 else x for x in full]
    parts = []
    for size, center in zip(sizes, centers):
        ang = 2.0 * np.pi * np.arange(size) / size
        parts.append(center + 0.05 * (np.cos(ang)[:, None] * plane[0]
                                      + np.sin(ang)[:, None] * plane[1]))
    neurons = parts[0] if len(parts) == 1 else np.vstack(parts)
    # Coordinates, then projections on the grid axes: one update moves both.
    goals_aug = np.ascontiguousarray(np.hstack([goals, goals @ axes.T]))
    neurons = np.ascontiguousarray(np.hstack([neurons, neurons @ axes.T]))
    anchors_aug = np.ascontiguousarray(np.hstack([anchors, anchors @ axes.T]))
    anchor_ring = np.ascontiguousarray(anchor_ring, dtype=np.int64)
    anchor_winner = np.zeros(len(anchors), dtype=np.int64)
    bias2 = np.ones(len(full))
    rings = _rings(sizes, bias2, balanced)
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
            sizes = full if s == 1 else [int(math.ceil(x / s)) for x in full]
            neurons = _resample_rings(neurons, rings, sizes)
            rings = _rings(sizes, bias2, balanced)
        count = n if s == 1 else min(int(math.ceil(n / s)), len(neurons))
        use_grid = len(neurons) >= GRID_MIN_NEURONS and gain < retry_gain
        fine = gain / s < FINE_GAIN
        if use_grid and grid_level != (s, fine):
            # A coarse ring is sparser: its cells are sized for the goals presented per epoch.
            grid_level = (s, fine)
            grid = _grid(goals_aug[:, m:], goals_aug[presentation[:count], m:],
                         _FINE_GOALS_PER_CELL if fine else _GOALS_PER_CELL)
        lo, h, dims = grid if use_grid else _NO_GRID
        if len(anchors):
            _anchor_epoch(anchors_aug, anchor_ring, m, neurons, learning_rate, gain / s, rings,
                          anchor_winner)
        worst = _train_epoch(goals_aug, m, neurons, presentation, count, learning_rate, gain / s,
                             use_grid, lo, h, dims, winner, work, rings)
        if balanced:
            _balance(neurons[:, :m], rings)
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
        neurons = _resample_rings(neurons, rings, full)
        rings = _rings(full, bias2, balanced)
        first = rng.permutation(n) if first is None else first
        use_grid = len(neurons) >= GRID_MIN_NEURONS
        lo, h, dims = (_grid(goals_aug[:, m:], goals_aug[:, m:], _FINE_GOALS_PER_CELL)
                       if use_grid else _NO_GRID)
        if len(anchors):
            _anchor_epoch(anchors_aug, anchor_ring, m, neurons, 0.0, _MIN_GAIN, rings,
                          anchor_winner)
        _train_epoch(goals_aug, m, neurons, first, n, 0.0, _MIN_GAIN, use_grid, lo, h, dims,
                     winner, work, rings)
    return Trained(winner=winner, anchor_winner=anchor_winner, rings=rings, epochs=epochs)


def _balance(coords: np.ndarray, rings: Rings) -> None:
    """Set each ring's distance factor from its length against the mean (see BALANCE)."""
    lengths = np.empty(len(rings.bias2))
    for r in range(len(lengths)):
        ring = coords[rings.start[r]:rings.start[r + 1]]
        lengths[r] = float(np.linalg.norm(ring - np.roll(ring, 1, axis=0), axis=1).sum())
    mean = float(lengths.mean())
    if mean > 0:
        factor = np.clip(1.0 + BALANCE * (lengths / mean - 1.0), *BALANCE_CLIP)
        rings.bias2[:] = factor * factor


def som_rings(goals: np.ndarray, anchors: np.ndarray, anchor_ring: np.ndarray, rings: int, *,
              balanced: bool = False, seed: int = 0, neurons_per_goal: float = 2.5,
              learning_rate: float = 0.6, gain_decay: float = 0.1, max_epochs: int = 200,
              delta: float = 1e-3, cancelled: Callable[[], bool] | None = None,
              progress: Callable[[float], None] | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """
    Split goals (n, m) among ``rings`` rings, one per robot, each anchored at its robot.

    Every ring starts as a small circle at its first anchor (its robot's lifted start) and is
    trained as the one-ring SOM, except that a goal's winner may be in any ring while each
    anchor (the start, and a fixed end) is presented to its own ring only, every epoch first,
    so the ring passes through it. With ``balanced`` (min-max) a longer ring's neurons count as
    farther (:data:`BALANCE`), so the rings share the goals. Each ring gets
    ``neurons_per_goal * n / rings`` neurons (at least as many as a fair share needs).

    Returns
    -------
    ring, position:
        (n,) each goal's ring and its neuron's index (increasing along the ring).
    anchor_position:
        (A,) each anchor's neuron index.
    epochs:
        Epochs trained.

    """
    pts = np.asarray(goals, dtype=float)
    anchors = np.asarray(anchors, dtype=float).reshape(-1, pts.shape[1])
    n = len(pts)
    both = np.vstack([pts, anchors])
    center = both.mean(axis=0)
    extent = float(np.ptp(both, axis=0).max()) or 1.0
    norm = (pts - center) / extent
    norm_anchors = (anchors - center) / extent
    per_ring = max(int(math.ceil(neurons_per_goal * n / rings)), 8)
    _, _, vt = np.linalg.svd(norm - norm.mean(axis=0), full_matrices=False)
    plane = vt[:2] if len(vt) >= 2 else np.eye(2, pts.shape[1])
    first_anchor = [int(np.flatnonzero(anchor_ring == r)[0]) for r in range(rings)]
    trained = _train(norm, vt, [per_ring] * rings, [norm_anchors[a] for a in first_anchor],
                     plane, norm_anchors, anchor_ring, seed=seed, learning_rate=learning_rate,
                     gain_decay=gain_decay, max_epochs=max_epochs, delta=delta,
                     gain=10.0 + 0.06 * n / rings, balanced=balanced, cancelled=cancelled,
                     progress=progress)
    ring = trained.rings.ring_of[trained.winner]
    return ring, trained.winner, trained.anchor_winner, trained.epochs
