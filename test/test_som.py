"""The ring SOM at sizes where it uses the grid winner search and the coarse-to-fine ring."""

import math

import numpy as np
import pytest

from tsp_mds_planner.errors import PlanCancelled
from tsp_mds_planner.ordering import som
from tsp_mds_planner.ordering.som import som_order


def _circle(n, dims, seed=0):
    """
    Return n points on a unit circle in the first two of ``dims`` axes, shuffled.

    Also the circle position of each point.
    """
    angles = 2 * np.pi * np.arange(n) / n
    pts = np.zeros((n, dims))
    pts[:, 0], pts[:, 1] = np.cos(angles), np.sin(angles)
    perm = np.random.default_rng(seed).permutation(n)
    return pts[perm], perm


def _sheet(n, seed):
    """Return n points near a wavy surface in R^6 (like lifted goals: mostly two-dimensional)."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(size=(n, 2))
    return np.column_stack([uv, 0.2 * np.sin(3 * uv[:, :1]), 0.05 * rng.normal(size=(n, 3))])


def test_large_circle_comes_back_in_circular_order():
    """1000 points on a circle (decimated ring, grid search) come back in circle order."""
    pts, position = _circle(1000, 5)
    order, _ = som_order(pts, seed=2)
    assert order[0] == 0 and sorted(order) == list(range(1000))
    steps = np.diff(position[np.append(order, order[0])]) % 1000
    assert np.all(steps == 1) or np.all(steps == 999)


def test_same_seed_same_order_at_grid_sizes():
    """Same points and seed, same order; another seed still gives a permutation."""
    pts = _sheet(1500, 4)
    a, ea = som_order(pts, seed=5)
    b, eb = som_order(pts, seed=5)
    c, _ = som_order(pts, seed=6)
    np.testing.assert_array_equal(a, b)
    assert ea == eb and ea < 200
    assert sorted(a) == list(range(1500)) and sorted(c) == list(range(1500))


def test_som_tour_is_shorter_than_a_space_filling_sweep():
    """On a dense sheet the SOM tour is much shorter than random and near the sqrt(n A) law."""
    pts = _sheet(2000, 1)[:, :2]
    order, _ = som_order(pts, seed=0)
    length = np.linalg.norm(pts[order] - pts[np.roll(order, -1)], axis=1).sum()
    # Beardwood-Halton-Hammersley: an optimal tour of n uniform points in a unit square is
    # about 0.7124 sqrt(n); a SOM tour is within a few per cent of optimal.
    assert length < 1.1 * 0.7124 * math.sqrt(2000)


def _trained_state(n, epochs, rings):
    """
    Return goals (with projections), a ring trained a few epochs and the grid.

    As som_order builds them.
    """
    goals = _sheet(n, 3)
    goals = (goals - goals.mean(axis=0)) / np.ptp(goals, axis=0).max()
    m = goals.shape[1]
    axes = np.linalg.svd(goals, full_matrices=False)[2][:3]
    goals_aug = np.ascontiguousarray(np.hstack([goals, goals @ axes.T]))
    big_m = int(2.5 * n)
    ang = 2 * np.pi * np.arange(big_m) / big_m
    ring = 0.05 * (np.cos(ang)[:, None] * axes[0] + np.sin(ang)[:, None] * axes[1])
    neurons = np.ascontiguousarray(np.hstack([ring, ring @ axes.T]))
    rng = np.random.default_rng(0)
    winner = np.empty(n, dtype=np.int64)
    work = np.zeros(2, dtype=np.int64)
    lo, h, dims = som._grid(goals_aug[:, m:], goals_aug[:, m:], 1.5)
    gain = 20.0
    for _ in range(epochs):
        som._train_epoch(goals_aug, m, neurons, rng.permutation(n), n, 0.6, gain, False, lo, h,
                         dims, winner, work, rings)
        gain *= 0.7
    return goals_aug, m, neurons, rng.permutation(n), gain, (lo, h, dims)


def _one_ring(n):
    return som._rings([int(2.5 * n)], np.ones(1), False)


def _three_biased_rings(n):
    """
    Return three rings over the same neurons, with biased distances (the min-max balance).

    The second's distances are counted longer, the third's shorter.
    """
    big_m = int(2.5 * n)
    return som._rings([big_m // 3, big_m // 3, big_m - 2 * (big_m // 3)],
                      np.array([1.0, 1.7, 0.6]), True)


@pytest.mark.parametrize('make_rings', [_one_ring, _three_biased_rings])
@pytest.mark.parametrize('epochs', [0, 3, 12])
def test_grid_search_finds_the_brute_force_winners(epochs, make_rings):
    """
    From the same state, the grid search and the brute-force search give the same epoch.

    They pick the same winners and leave the same ring (early: ring far from the goals; late:
    settled), for one ring and for several rings with biased distances.
    """
    rings = make_rings(3000)
    goals, m, neurons, presentation, gain, (lo, h, dims) = _trained_state(3000, epochs, rings)
    results = []
    for use_grid in (True, False):
        ring = neurons.copy()
        winner = np.full(len(goals), -1, dtype=np.int64)
        work = np.zeros(2, dtype=np.int64)
        worst = som._train_epoch(goals, m, ring, presentation, len(goals), 0.6, gain, use_grid,
                                 lo, h, dims, winner, work, rings)
        results.append((winner, ring, worst, work[1]))
    (wg, rg, dg, cells), (wb, rb, db, _) = results
    assert cells > 0  # the grid search did visit cells
    np.testing.assert_array_equal(wg, wb)
    np.testing.assert_array_equal(rg, rb)
    assert dg == db


def test_stopping_on_the_coarse_ring_still_gives_a_permutation():
    """max_epochs reached while the ring is decimated: every goal still gets its own neuron."""
    pts = _sheet(3000, 2)
    order, epochs = som_order(pts, seed=1, max_epochs=2)
    assert epochs == 2 and sorted(order) == list(range(3000))


def test_cancellation_is_polled_between_epochs():
    """A cancellation requested before the third epoch stops the SOM there."""
    polls = []

    def cancelled():
        polls.append(1)
        return len(polls) == 3

    with pytest.raises(PlanCancelled):
        som_order(_sheet(1200, 0), cancelled=cancelled)
    assert len(polls) == 3
