"""Ordering kernels on their own: the ring SOM and the 2-opt / Or-opt local search."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from tsp_mds_planner.errors import PlanCancelled
from tsp_mds_planner.ordering import local_search
from tsp_mds_planner.ordering.local_search import improve_tour, KICKS_PER_CALL, nearest_neighbours
from tsp_mds_planner.ordering.som import som_order
from tsp_mds_planner.ordering.tours import tour_length


def _circle(n, dims=2, seed=0):
    """Return n points on a circle (embedded in the first two of ``dims`` axes), shuffled."""
    angles = 2 * np.pi * np.arange(n) / n
    pts = np.zeros((n, dims))
    pts[:, 0], pts[:, 1] = np.cos(angles), np.sin(angles)
    perm = np.random.default_rng(seed).permutation(n)
    return pts[perm], perm  # points, and the circle position of each point


def _is_circular(order, position):
    """Return True if ``order`` walks the circle positions in one direction, one step at a time."""
    steps = np.diff(position[np.append(order, order[0])]) % len(order)
    return bool(np.all(steps == 1) or np.all(steps == len(order) - 1))


@pytest.mark.parametrize('dims', [2, 10])
def test_som_returns_points_on_a_circle_in_circular_order(dims):
    """Points on a circle come back in circular order, starting at point 0."""
    pts, position = _circle(60, dims)
    order, epochs = som_order(pts, seed=3)
    assert order[0] == 0 and sorted(order) == list(range(60)) and epochs >= 1
    assert _is_circular(order, position)


def test_som_same_seed_same_order():
    """The same points and seed give the same order; the order is a permutation either way."""
    pts = np.random.default_rng(1).uniform(size=(80, 5))
    a, _ = som_order(pts, seed=7)
    b, _ = som_order(pts, seed=7)
    c, _ = som_order(pts, seed=8)
    np.testing.assert_array_equal(a, b)
    assert sorted(c) == list(range(80))


def test_som_is_cancelled_between_epochs():
    """A cancellation request stops the SOM with PlanCancelled."""
    pts = np.random.default_rng(2).uniform(size=(50, 3))
    with pytest.raises(PlanCancelled):
        som_order(pts, cancelled=lambda: True)


def _local_search(order, pts, kicks=0):
    dist = cdist(pts, pts)
    return improve_tour(np.asarray(order), nearest_neighbours(dist, 8), dist, kicks=kicks), dist


def test_two_opt_removes_a_crossing():
    """A square tour with crossing edges (0, 2, 1, 3) becomes the perimeter."""
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, -0.1]])
    order, dist = _local_search([0, 2, 1, 3, 4], square)
    assert tour_length(dist, order) == pytest.approx(tour_length(dist, [0, 4, 1, 2, 3]))


def test_or_opt_moves_a_misplaced_city():
    """A city visited far from its place on a circle is moved back between its neighbours."""
    angles = 2 * np.pi * np.arange(16) / 16
    circle = np.column_stack([np.cos(angles), np.sin(angles)])
    order = [0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11, 5, 12, 13, 14, 15]  # 5 visited after 11
    improved, dist = _local_search(order, circle)
    assert _is_circular(improved, np.arange(16))
    assert tour_length(dist, improved) < tour_length(dist, order)


@pytest.mark.parametrize('seed', range(5))
def test_local_search_never_lengthens_a_tour(seed):
    """From any start, with or without kicks, the result is a permutation no longer than it."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(size=(60, 2))
    start = np.concatenate([[0], rng.permutation(np.arange(1, 60))])
    dist = cdist(pts, pts)
    for kicks in (0, 200):
        order, _ = _local_search(start, pts, kicks=kicks)
        assert order[0] == 0 and sorted(order) == list(range(60))
        assert tour_length(dist, order) <= tour_length(dist, start) + 1e-9


def test_kicks_are_chunked_without_changing_the_result():
    """Cancellation polls between chunks of kicks; the tour is the same as without polling."""
    pts = np.random.default_rng(4).uniform(size=(120, 2))
    dist = cdist(pts, pts)
    neigh = nearest_neighbours(dist, 8)
    calls = []

    def never():
        calls.append(1)
        return False
    plain = improve_tour(np.arange(120), neigh, dist, kicks=2000, seed=1)
    polled = improve_tour(np.arange(120), neigh, dist, kicks=2000, seed=1, cancelled=never)
    np.testing.assert_array_equal(plain, polled)
    assert len(calls) >= 2000 // 256
    with pytest.raises(PlanCancelled):
        improve_tour(np.arange(120), neigh, dist, kicks=2000, cancelled=lambda: True)


def test_deadline_stops_the_kicks_between_chunks(monkeypatch):
    """
    Past the deadline no chunk of kicks starts.

    The search returns the tour of the chunks done (the same as a smaller budget), a permutation no
    longer than the start.
    """
    pts = np.random.default_rng(5).uniform(size=(150, 2))
    dist = cdist(pts, pts)
    neigh = nearest_neighbours(dist, 8)
    start = np.random.default_rng(6).permutation(150)
    chunks = 3
    small = improve_tour(start, neigh, dist, kicks=chunks * KICKS_PER_CALL, seed=2)

    class Clock:  # one second per reading: the deadline passes before chunk ``chunks + 1``
        now = -1.0

        def perf_counter(self):
            self.now += 1.0
            return self.now
    monkeypatch.setattr(local_search, 'time', Clock())
    fractions = []
    stopped = improve_tour(start, neigh, dist, kicks=100 * KICKS_PER_CALL, seed=2,
                           deadline=float(chunks),
                           progress=lambda f, best: fractions.append(f))
    assert len(fractions) == chunks and fractions[-1] < 1.0
    np.testing.assert_array_equal(stopped, small)
    assert sorted(stopped.tolist()) == list(range(150))
    assert tour_length(dist, stopped) <= tour_length(dist, start) + 1e-9


@pytest.mark.parametrize('n, k', [(2, 5), (7, 6), (7, 3), (200, 10)])
def test_nearest_neighbours_are_the_k_nearest_others_in_order(n, k):
    """
    Each row: the k nearest other cities by increasing distance, ties by increasing index.

    A full stable sort of the row, without the city itself.
    """
    pts = np.random.default_rng(n).integers(0, 6, size=(n, 2)).astype(float)  # many ties
    dist = cdist(pts, pts)
    got = nearest_neighbours(dist, k)
    masked = dist + np.diag(np.full(n, np.inf))
    expected = np.argsort(masked, axis=1, kind='stable')[:, :min(k, n - 1)]
    np.testing.assert_array_equal(got, expected)
