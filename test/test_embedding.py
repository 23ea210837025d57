"""SMACOF embedding: golden properties of metric MDS."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from tsp_mds_planner.embedding import classical_mds, smacof


def test_euclidean_data_has_zero_stress():
    """Distances of points in R^3 embed into R^3 (and R^5) with zero stress."""
    x = np.random.default_rng(0).normal(size=(40, 3))
    d = cdist(x, x)
    for dim in (3, 5):
        emb = smacof(d, dim)
        assert emb.stress < 1e-6
        np.testing.assert_allclose(cdist(emb.coords, emb.coords), d, atol=1e-5)


def test_classical_mds_recovers_configuration_up_to_rigid_motion():
    """Torgerson's scaling reproduces Euclidean distances exactly."""
    x = np.random.default_rng(1).uniform(size=(25, 2))
    y = classical_mds(cdist(x, x), 2)
    np.testing.assert_allclose(cdist(y, y), cdist(x, x), atol=1e-9)


def test_stress_decreases_with_iterations():
    """More Guttman transforms never increase the stress of a non-Euclidean metric."""
    rng = np.random.default_rng(2)
    x = rng.uniform(size=(30, 2))
    d = cdist(x, x, 'cityblock')
    stresses = [smacof(d, 2, max_iter=k, tolerance=1e-12).stress for k in (0, 1, 5, 20, 80)]
    assert all(a >= b - 1e-12 for a, b in zip(stresses, stresses[1:]))
    assert stresses[-1] < stresses[0]


def test_scale_invariance_of_normalized_stress():
    """Scaling all distances scales the embedding and keeps the normalized stress."""
    rng = np.random.default_rng(3)
    x = rng.uniform(size=(20, 2))
    d = cdist(x, x, 'cityblock')
    a = smacof(d, 3)
    b = smacof(10 * d, 3)
    assert b.stress == pytest.approx(a.stress, rel=1e-6)
    np.testing.assert_allclose(b.coords, 10 * a.coords, rtol=1e-6, atol=1e-6)


def test_weighted_smacof_fits_short_distances_better():
    """With weight_exponent > 0 the relative error on the shortest distances drops."""
    rng = np.random.default_rng(4)
    x = rng.uniform(size=(40, 2))
    d = cdist(x, x, 'cityblock')
    short = (d > 0) & (d < np.quantile(d[d > 0], 0.1))

    def short_error(emb):
        e = cdist(emb.coords, emb.coords)
        return np.mean(np.abs(e[short] - d[short]) / d[short])

    assert short_error(smacof(d, 2, weight_exponent=2.0)) < short_error(smacof(d, 2))
