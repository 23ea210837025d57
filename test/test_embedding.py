"""Embeddings (SGD stress majorization, SMACOF, classical MDS): golden properties of metric MDS."""

from conftest import random_map
import numpy as np
import pytest
from scipy.spatial.distance import cdist
from tsp_mds_planner import GeodesicMetric, PolygonMap, PrecomputeCancelled
from tsp_mds_planner.embedding import (classical_mds, embed, Embedding, normalized_stress,
                                       sgd_stress, smacof)
from tsp_mds_planner.errors import InvalidArraysError
from tsp_mds_planner.tools.synthetic_maps import rooms_doors

METHODS = ['sgd', 'smacof']


@pytest.fixture(scope='module')
def geodesic_matrix() -> np.ndarray:
    """Vertex geodesic distances of a small map of rooms with doors and furniture."""
    spec = rooms_doors(rows=2, cols=2)
    pmap = PolygonMap.from_rings(spec.boundary, spec.obstacles)
    metric = GeodesicMetric.build(pmap)
    dist = metric.distance_matrix(metric.point_set(pmap.vertices))
    assert np.all(np.isfinite(dist)) and len(dist) > 50
    return dist


def _counter(limit: int):
    """Return a ``cancelled`` callback that turns True on its ``limit``-th call, counting calls."""
    calls = []

    def cancelled():
        calls.append(None)
        return len(calls) >= limit
    return cancelled, calls


@pytest.mark.parametrize('method', METHODS)
def test_euclidean_data_has_zero_stress(method):
    """Distances of points in R^3 embed into R^3 (and R^5) with zero stress."""
    x = np.random.default_rng(0).normal(size=(40, 3))
    d = cdist(x, x)
    for dim in (3, 5):
        emb = embed(d, dim, method=method, tolerance=1e-9)
        assert emb.stress < 1e-6
        np.testing.assert_allclose(cdist(emb.coords, emb.coords), d, atol=1e-5)


def test_classical_mds_recovers_configuration_up_to_rigid_motion():
    """Torgerson's scaling reproduces Euclidean distances exactly."""
    x = np.random.default_rng(1).uniform(size=(25, 2))
    y = classical_mds(cdist(x, x), 2)
    np.testing.assert_allclose(cdist(y, y), cdist(x, x), atol=1e-9)


def test_classical_mds_of_many_points_matches_dense_solution():
    """The Lanczos path for large n gives the dense eigensolver's configuration distances."""
    x = np.random.default_rng(5).normal(size=(600, 4)) * [4.0, 3.0, 2.0, 1.0]
    y = classical_mds(cdist(x, x), 4)
    np.testing.assert_allclose(cdist(y, y), cdist(x, x), atol=1e-6)


def test_stress_decreases_with_iterations():
    """More Guttman transforms never increase the stress of a non-Euclidean metric."""
    rng = np.random.default_rng(2)
    x = rng.uniform(size=(30, 2))
    d = cdist(x, x, 'cityblock')
    stresses = [smacof(d, 2, max_iter=k, tolerance=1e-12).stress for k in (0, 1, 5, 20, 80)]
    assert all(a >= b - 1e-12 for a, b in zip(stresses, stresses[1:]))
    assert stresses[-1] < stresses[0]


@pytest.mark.parametrize('method', METHODS)
def test_scale_invariance_of_normalized_stress(method):
    """Scaling all distances scales the embedding and keeps the normalized stress."""
    rng = np.random.default_rng(3)
    x = rng.uniform(size=(20, 2))
    d = cdist(x, x, 'cityblock')
    a = embed(d, 3, method=method)
    b = embed(10 * d, 3, method=method)
    assert b.stress == pytest.approx(a.stress, rel=1e-6)
    np.testing.assert_allclose(b.coords, 10 * a.coords, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize('method', METHODS)
def test_weighted_stress_fits_short_distances_better(method):
    """With weight_exponent > 0 the relative error on the shortest distances drops."""
    rng = np.random.default_rng(4)
    x = rng.uniform(size=(40, 2))
    d = cdist(x, x, 'cityblock')
    short = (d > 0) & (d < np.quantile(d[d > 0], 0.1))

    def short_error(emb):
        e = cdist(emb.coords, emb.coords)
        return np.mean(np.abs(e[short] - d[short]) / d[short])

    assert (short_error(embed(d, 2, method=method, weight_exponent=2.0))
            < short_error(embed(d, 2, method=method)))


@pytest.mark.parametrize('method', METHODS)
def test_near_duplicate_points_do_not_swamp_weighted_stress(method):
    """Points 1e-15 apart (left by map inflation) neither break SMACOF nor dominate the stress."""
    x = np.random.default_rng(6).uniform(size=(30, 2))
    x = np.vstack([x, x[:3] + 1e-15])
    emb = embed(cdist(x, x), 2, method=method, weight_exponent=2.0, tolerance=1e-9)
    assert emb.stress < 1e-4
    np.testing.assert_allclose(cdist(emb.coords, emb.coords), cdist(x, x), atol=1e-3)


@pytest.mark.parametrize('weight_exponent', [0.0, 1.0, 2.0])
def test_sgd_stress_not_worse_than_smacof_on_geodesics(geodesic_matrix, weight_exponent):
    """On vertex geodesics SGD reaches SMACOF's stress (within 0.5 %), well below the start."""
    sgd = sgd_stress(geodesic_matrix, 6, weight_exponent=weight_exponent)
    ref = smacof(geodesic_matrix, 6, weight_exponent=weight_exponent)
    assert sgd.stress <= ref.stress * 1.005
    assert sgd.stress < 0.8 * normalized_stress(classical_mds(geodesic_matrix, 6),
                                                geodesic_matrix,
                                                weight_exponent=weight_exponent)


def test_sgd_stress_matches_smacof_on_random_maps():
    """On random maps, dims and weights SGD is never 1 % worse than SMACOF, on average no worse."""
    ratios = []
    for seed in range(12):
        pmap = PolygonMap.from_rings(*random_map(seed, holes=8))
        metric = GeodesicMetric.build(pmap)
        dist = metric.distance_matrix(metric.point_set(pmap.vertices))
        keep = np.isfinite(dist[0])
        dist = dist[np.ix_(keep, keep)]
        for k in (0.0, 2.0):
            for dim in (3, 10):
                ratios.append(sgd_stress(dist, dim, weight_exponent=k, seed=seed).stress
                              / smacof(dist, dim, weight_exponent=k).stress)
    assert max(ratios) < 1.01
    assert np.mean(ratios) <= 1.0


@pytest.mark.parametrize('method', METHODS)
def test_reported_stress_is_normalized_stress_of_coords(geodesic_matrix, method):
    """Embedding.stress equals normalized_stress of its coordinates (one measure for both)."""
    for k in (0.0, 2.0):
        emb = embed(geodesic_matrix, 4, method=method, weight_exponent=k, max_iter=20)
        assert emb.stress == pytest.approx(
            normalized_stress(emb.coords, geodesic_matrix, weight_exponent=k), rel=1e-9)


def test_sgd_is_deterministic_for_a_seed(geodesic_matrix):
    """The same seed gives the same coordinates; another seed another pair order."""
    a = sgd_stress(geodesic_matrix, 5, seed=7)
    b = sgd_stress(geodesic_matrix, 5, seed=7)
    c = sgd_stress(geodesic_matrix, 5, seed=8)
    np.testing.assert_array_equal(a.coords, b.coords)
    assert a.stress == b.stress and a.iterations == b.iterations
    assert not np.allclose(a.coords, c.coords)
    assert c.stress == pytest.approx(a.stress, rel=0.01)


def test_sgd_max_iter_bounds_epochs(geodesic_matrix):
    """max_iter caps the epochs; 0 returns the classical-MDS start unchanged."""
    assert sgd_stress(geodesic_matrix, 4, max_iter=7, tolerance=1e-12).iterations == 7
    start = sgd_stress(geodesic_matrix, 4, max_iter=0)
    assert start.iterations == 0
    np.testing.assert_allclose(start.coords, classical_mds(geodesic_matrix, 4))


@pytest.mark.parametrize('method', METHODS)
def test_cancellation_raises(geodesic_matrix, method):
    """A cancelled() that turns True stops the embedding with PrecomputeCancelled."""
    for limit in (1, 3):
        cancelled, calls = _counter(limit)
        with pytest.raises(PrecomputeCancelled, match='cancelled'):
            embed(geodesic_matrix, 4, method=method, cancelled=cancelled)
        assert len(calls) == limit


@pytest.mark.parametrize('method', METHODS)
def test_cancelled_is_polled_every_iteration(geodesic_matrix, method):
    """Without cancellation the callback is polled at least once per epoch or transform."""
    cancelled, calls = _counter(10**9)
    emb = embed(geodesic_matrix, 4, method=method, max_iter=12, tolerance=1e-12,
                cancelled=cancelled)
    assert emb.iterations == 12 and len(calls) >= 12


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('bad, message', [
    (np.array([[0.0, np.inf], [np.inf, 0.0]]), 'NaN or infinite'),
    (np.array([[0.0, np.nan], [np.nan, 0.0]]), 'NaN or infinite'),
    (np.array([[0.0, -1.0], [-1.0, 0.0]]), 'negative'),
    (np.zeros((2, 3)), 'square'),
])
def test_unusable_distances_raise_value_error(method, bad, message):
    """Non-finite, negative or non-square distances are refused before any native code runs."""
    with pytest.raises(ValueError, match=message):
        embed(bad, 2, method=method)


def test_unknown_method_is_refused():
    """``embed`` names the accepted methods for an unknown one."""
    with pytest.raises(ValueError, match='sgd, smacof'):
        embed(np.zeros((3, 3)), 2, method='umap')


@pytest.mark.parametrize('method', METHODS)
def test_degenerate_inputs(method):
    """One point, or all distances zero, embed at the origin with zero stress."""
    for d in (np.zeros((1, 1)), np.zeros((4, 4))):
        emb = embed(d, 3, method=method)
        assert emb.coords.shape == (len(d), 3) and emb.stress == 0.0
        assert np.all(emb.coords == 0.0)


def test_embedding_arrays_round_trip(geodesic_matrix):
    """from_arrays(to_arrays()) restores coordinates, stress and iterations exactly."""
    emb = sgd_stress(geodesic_matrix, 3, max_iter=5)
    arrays = emb.to_arrays()
    assert set(arrays) == {'coords', 'stress', 'iterations'}
    back = Embedding.from_arrays(arrays)
    np.testing.assert_array_equal(back.coords, emb.coords)
    assert back.stress == emb.stress and back.iterations == emb.iterations


@pytest.mark.parametrize('change, message', [
    ({'coords': np.zeros(4)}, '2-D'),
    ({'coords': np.array([[0.0, np.nan]])}, 'NaN'),
    ({'coords': np.array([['a', 'b']])}, 'numeric'),
    ({'stress': np.array(-0.1)}, 'stress'),
    ({'stress': np.array(np.inf)}, 'stress'),
    ({'stress': np.zeros(2)}, 'stress'),
    ({'iterations': np.array(-1)}, 'iterations'),
    ({'iterations': np.array(1.5)}, 'iterations'),
    ({'iterations': None}, 'lack iterations'),
])
def test_embedding_from_invalid_arrays_raises(change, message):
    """Arrays that break an invariant are refused with InvalidArraysError naming it."""
    arrays = Embedding(coords=np.zeros((3, 2)), stress=0.1, iterations=4).to_arrays()
    arrays.update(change)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    with pytest.raises(InvalidArraysError, match=message):
        Embedding.from_arrays(arrays)
