"""Ring self-organizing map for the TSP in R^m.

This is Faigl's adaptation of the elastic-ring SOM (J. Faigl, M. Kulich, V. Vonasek, L. Preucil,
*An application of the self-organizing map in the non-Euclidean Traveling Salesman Problem*,
Neurocomputing 74(5), 2011) with winner inhibition: a ring of ``M = beta * n`` neurons; in every
epoch the goals are presented in a random order, each picks the nearest neuron that has not won
yet in this epoch, and the winner and its ring neighbours move towards the goal with strength
``mu * exp(-d^2 / G^2)`` for ring distance ``d < 0.2 M``. The gain ``G`` starts at
``10 + 0.06 n`` and decays by ``(1 - alpha)`` per epoch. Training stops when every goal is within
``delta`` of its winner (in units of the goals' extent) or after ``max_epochs``. Winner inhibition
makes the winners of the last epoch distinct, so the goal order is read off the ring directly.
"""

from __future__ import annotations

import math
from typing import Callable

import numba as nb
import numpy as np

from ..errors import PlanCancelled


#: Smallest neighbourhood gain: below it only the winner itself moves noticeably.
_MIN_GAIN = 1e-3


@nb.njit(cache=True, fastmath=True, nogil=True)
def _train_epoch(goals, neurons_t, presentation, mu, gain, winner):
    """One epoch: present the goals in ``presentation`` order; return the largest squared
    goal-to-winner distance.

    ``neurons_t`` is (m, M) so the winner search runs over contiguous rows; ``winner`` (n,)
    receives each goal's winning neuron.
    """
    n, m = goals.shape
    big_m = neurons_t.shape[1]
    inhibited = np.zeros(big_m, dtype=np.bool_)
    d2 = np.empty(big_m)
    worst = 0.0
    reach = min(int(0.2 * big_m), int(4.0 * gain) + 1)
    g2 = gain * gain
    strength = np.empty(2 * reach + 1)
    for dd in range(-reach, reach + 1):
        strength[dd + reach] = mu * math.exp(-dd * dd / g2)
    for k in range(n):
        g = presentation[k]
        d2[:] = 0.0
        for c in range(m):
            gc = goals[g, c]
            row = neurons_t[c]
            for j in range(big_m):
                t = row[j] - gc
                d2[j] += t * t
        best = np.inf
        bi = -1
        for j in range(big_m):
            if d2[j] < best and not inhibited[j]:
                best = d2[j]
                bi = j
        inhibited[bi] = True
        winner[g] = bi
        worst = max(worst, best)
        for dd in range(-reach, reach + 1):
            j = (bi + dd) % big_m
            f = strength[dd + reach]
            for c in range(m):
                neurons_t[c, j] += f * (goals[g, c] - neurons_t[c, j])
    return worst


def som_order(points: np.ndarray, *, seed: int = 0, neurons_per_goal: float = 2.5,
              learning_rate: float = 0.6, gain_decay: float = 0.1, max_epochs: int = 200,
              delta: float = 1e-3,
              cancelled: Callable[[], bool] | None = None) -> tuple[np.ndarray, int]:
    """Order points (n, m) by a ring SOM; returns ``(order, epochs)``, order starting at 0.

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
    """
    pts = np.asarray(points, dtype=float)
    n = len(pts)
    if n <= 3:
        return np.arange(n), 0
    center = pts.mean(axis=0)
    extent = float(np.ptp(pts, axis=0).max()) or 1.0
    goals = np.ascontiguousarray((pts - center) / extent)
    big_m = max(int(math.ceil(neurons_per_goal * n)), n)
    # Initial ring: a small circle in the plane of the two main axes of the goals.
    _, _, vt = np.linalg.svd(goals, full_matrices=False)
    plane = vt[:2] if len(vt) >= 2 else np.eye(2, goals.shape[1])
    ang = 2.0 * np.pi * np.arange(big_m) / big_m
    neurons = 0.05 * (np.cos(ang)[:, None] * plane[0] + np.sin(ang)[:, None] * plane[1])
    rng = np.random.default_rng(seed)
    perms = np.stack([rng.permutation(n) for _ in range(max_epochs)])
    neurons_t = np.ascontiguousarray(neurons.T)
    winner = np.empty(n, dtype=np.int64)
    gain, epochs = 10.0 + 0.06 * n, 0
    # One epoch per kernel call, so a cancellation takes effect within one epoch (the winner
    # search is O(n M m) per epoch).
    for ep in range(max_epochs):
        if cancelled is not None and cancelled():
            raise PlanCancelled('ordering cancelled')
        worst = _train_epoch(goals, neurons_t, perms[ep], learning_rate, gain, winner)
        epochs = ep + 1
        gain = max(gain * (1.0 - gain_decay), _MIN_GAIN)
        if math.sqrt(worst) < delta:
            break
    order = np.argsort(winner, kind='stable')
    start = int(np.flatnonzero(order == 0)[0])
    return np.roll(order, -start), epochs
