"""
The embedding of a map's CDT vertices into R^m, one free-space component at a time.

:func:`vertex_distances` computes the exact geodesic distances an embedding is built from, and
:func:`embed_components` embeds them (``MapParams.mds_method``):

* ``sparse`` (the default): the distances from ``mds_pivots`` pivots to every vertex of the
  component (chosen max-min: each the vertex farthest from those before, from the component's
  first vertex), plus every pair of vertices at most :data:`LOCAL_HOPS` CDT edges apart;
  :func:`~tsp_mds_planner.embedding.sparse_stress` embeds them (Pivot MDS, then SGD on the
  sparse stress). O(k V) distances and memory, no V x V array.
* ``sgd`` and ``smacof``: every pair of the component's vertices (a V x V matrix, computed a
  block of rows at a time) and the full stress, as the seed paper.

Every component's reported ``stress`` is the normalized stress over a fixed sample of vertex
pairs (:data:`STRESS_SAMPLE_VERTICES`, see :func:`stress_sample`), computed the same way for
every method. :func:`full_stress` computes it over all pairs, in blocks, for the benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse

from .chunked import check_cancelled
from .embedding import embed, Embedding, sampled_stress, SGD_ANNEAL_BUDGET, sparse_stress
from .errors import InvalidMapError
from .metric.geodesic import GeodesicMetric, PointSet
from .params import MapParams
from .triangulation import Triangulation

#: Local pairs of the sparse stress: vertices at most this many CDT edges apart (about 18 per
#: vertex at 2 hops), at their exact distance.
LOCAL_HOPS = 2
#: The reported stress of a component is over every pair of its vertices when it has at most
#: this many, else over the pairs between this many source vertices and this many target
#: vertices (distinct), both drawn without replacement by numpy's PCG64 seeded with
#: :data:`STRESS_SAMPLE_SEED` (65,280 pairs; the rows of 256 sources cost what 256 pivots do).
STRESS_SAMPLE_VERTICES = 256
STRESS_SAMPLE_SEED = 0
#: Source rows computed at once by the full-matrix methods and :func:`full_stress` (bounds
#: their (rows, R) temporaries).
_ROW_BLOCK = 256


@dataclass(frozen=True, eq=False)
class ComponentDistances:
    """
    The exact distances one component's embedding is built from (local vertex indices).

    Attributes
    ----------
    vertices:
        (n,) CDT vertex indices of the component.
    pivots, rows:
        (k,) pivot indices and (k, n) their distances to every vertex (``sparse`` only).
    pairs:
        (3, l) local pairs ``i``, ``j`` and their distances (``sparse`` only).
    full:
        (n, n) all distances (``sgd`` and ``smacof`` only).
    sample:
        (3, s) the stress sample: ``i``, ``j`` and their distances.

    """

    vertices: np.ndarray
    pivots: np.ndarray | None
    rows: np.ndarray | None
    pairs: np.ndarray | None
    full: np.ndarray | None
    sample: np.ndarray


def stress_sample(n: int) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, None]:
    """
    Return the fixed sample of vertex pairs of a component of n vertices.

    ``(i, j)`` for all pairs ``i < j`` when ``n <= STRESS_SAMPLE_VERTICES``, else ``(sources,
    targets)`` whose pairs (but a vertex with itself) are the sample (see
    :data:`STRESS_SAMPLE_VERTICES`).
    """
    if n <= STRESS_SAMPLE_VERTICES:
        return np.triu_indices(n, 1)
    rng = np.random.default_rng(STRESS_SAMPLE_SEED)
    return (np.sort(rng.choice(n, STRESS_SAMPLE_VERTICES, replace=False)),
            np.sort(rng.choice(n, STRESS_SAMPLE_VERTICES, replace=False)))


def _sample_distances(metric: GeodesicMetric, ps: PointSet, vertices: np.ndarray,
                      full: np.ndarray | None, cancelled, threads: int) -> np.ndarray:
    """(3, s) the sample pairs ``i``, ``j`` (indices into ``vertices``) and their distances."""
    a, b = stress_sample(len(vertices))
    if len(a) and len(b) and len(vertices) > STRESS_SAMPLE_VERTICES:
        d = (full[np.ix_(a, b)] if full is not None else metric.distances_from(
            ps, vertices[a], vertices[b], cancelled=cancelled, threads=threads))
        i, j = np.repeat(a, len(b)), np.tile(b, len(a))
        keep = i != j
        return np.vstack([i[keep], j[keep], d.ravel()[keep]])
    d = (full[a, b] if full is not None else metric.distances(
        ps, vertices[a], vertices[b], cancelled=cancelled, threads=threads))
    return np.vstack([a, b, d])


def local_pairs(tri: Triangulation, vertices: np.ndarray, hops: int = LOCAL_HOPS) -> np.ndarray:
    """
    (2, l) pairs ``i < j`` of vertices at most ``hops`` CDT edges apart.

    Indices into ``vertices``, one component's CDT vertices.
    """
    n = len(vertices)
    local = np.full(len(tri.vertices), -1, dtype=np.int64)
    local[vertices] = np.arange(n)
    corners = local[tri.triangles]
    corners = corners[np.all(corners >= 0, axis=1)]
    a = np.concatenate([corners[:, 0], corners[:, 1], corners[:, 2]])
    b = np.concatenate([corners[:, 1], corners[:, 2], corners[:, 0]])
    adjacency = scipy.sparse.coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)),
                                        shape=(n, n)).tocsr()
    adjacency = (adjacency + adjacency.T).astype(bool).astype(np.int32)
    reach = adjacency
    for _ in range(hops - 1):
        reach = reach + reach @ adjacency
    reach = scipy.sparse.triu(reach, k=1).tocoo()
    return np.vstack([reach.row, reach.col]).astype(np.int64)


def _pivot_rows(metric: GeodesicMetric, ps: PointSet, vertices: np.ndarray, k: int,
                cancelled, threads: int) -> tuple[np.ndarray, np.ndarray]:
    """Max-min pivots of a component and their (k, n) distance rows."""
    n = len(vertices)
    pivots = np.empty(k, dtype=np.int64)
    rows = np.empty((k, n))
    nearest = np.full(n, np.inf)
    for a in range(k):
        pivots[a] = 0 if a == 0 else int(np.argmax(nearest))
        rows[a] = metric.distances_from(ps, vertices[pivots[a:a + 1]], vertices,
                                        cancelled=cancelled, threads=threads)[0]
        np.minimum(nearest, rows[a], out=nearest)
    return pivots, rows


def _check_finite(values: np.ndarray, vertices: np.ndarray, tri: Triangulation) -> None:
    """
    Refuse distances within one component that are not finite, with the place it happened.

    The metric found no path: a degenerate map the geometry could not resolve.
    """
    bad = np.flatnonzero(~np.isfinite(values))
    if len(bad):
        where = tri.vertices[vertices[bad[0] % len(vertices)]]
        raise InvalidMapError(
            f'no collision-free path found between vertices of one free-space component near '
            f'({where[0]:.6g}, {where[1]:.6g}): degenerate geometry there (clean the map)')


def vertex_distances(metric: GeodesicMetric, tri: Triangulation, params: MapParams, *,
                     cancelled: Callable[[], bool] | None = None,
                     threads: int = 1) -> list[ComponentDistances]:
    """
    Return the exact distances every component's embedding needs (see the module docstring).

    Raises
    ------
    InvalidMapError
        If two vertices of one component have no finite distance.
    PrecomputeCancelled
        When ``cancelled()`` says so.

    """
    ps = metric.point_set(tri.vertices, table=False, cancelled=cancelled, threads=threads)
    out = []
    for c in range(int(tri.vertex_component.max()) + 1):
        vertices = np.flatnonzero(tri.vertex_component == c)
        n = len(vertices)
        pivots = rows = pairs = full = None
        if params.mds_method == 'sparse':
            pivots, rows = _pivot_rows(metric, ps, vertices, min(params.mds_pivots, n),
                                       cancelled, threads)
            _check_finite(rows.ravel(), vertices, tri)
            li, lj = local_pairs(tri, vertices)
            pairs = np.vstack([li, lj, metric.distances(ps, vertices[li], vertices[lj],
                                                        cancelled=cancelled,
                                                        threads=threads)])
        else:
            full = np.empty((n, n))
            for lo in range(0, n, _ROW_BLOCK):
                full[lo:lo + _ROW_BLOCK] = metric.distances_from(
                    ps, vertices[lo:lo + _ROW_BLOCK], vertices, cancelled=cancelled,
                    threads=threads)
            _check_finite(full.ravel(), vertices, tri)
            full = np.minimum(full, full.T)
        sample = _sample_distances(metric, ps, vertices, full, cancelled, threads)
        check_cancelled(cancelled, 'vertex distances')
        out.append(ComponentDistances(vertices=vertices, pivots=pivots, rows=rows, pairs=pairs,
                                      full=full, sample=sample))
    return out


def embed_components(distances: list[ComponentDistances], num_vertices: int,
                     params: MapParams, *, cancelled: Callable[[], bool] | None = None
                     ) -> tuple[np.ndarray, tuple[Embedding, ...]]:
    """
    Embed every component.

    Returns the (N, m) coordinates of all CDT vertices and one :class:`Embedding` per component
    whose ``stress`` is the sampled stress.
    """
    coords = np.zeros((num_vertices, params.embedding_dim))
    embeddings = []
    # The components share one budget of extra annealing epochs, by their number of terms.
    terms = np.array([len(c.vertices) ** 2 if c.full is not None
                      else c.rows.size + 2 * c.pairs.shape[1] for c in distances], dtype=float)
    budgets = SGD_ANNEAL_BUDGET * terms / terms.sum()
    for comp, budget in zip(distances, budgets):
        if comp.full is None:
            pi, pj, pd = comp.pairs
            emb = sparse_stress(comp.rows, comp.pivots, pi.astype(np.int64),
                                pj.astype(np.int64), pd, params.embedding_dim,
                                weight_exponent=params.mds_weight_exponent,
                                max_iter=params.mds_max_iter, tolerance=params.mds_tolerance,
                                seed=params.mds_seed, cancelled=cancelled,
                                anneal_budget=budget)
        else:
            emb = embed(comp.full, params.embedding_dim, method=params.mds_method,
                        weight_exponent=params.mds_weight_exponent,
                        max_iter=params.mds_max_iter, tolerance=params.mds_tolerance,
                        seed=params.mds_seed, cancelled=cancelled, anneal_budget=budget)
        si, sj, sd = comp.sample
        stress = sampled_stress(emb.coords, si.astype(np.int64), sj.astype(np.int64), sd,
                                weight_exponent=params.mds_weight_exponent)
        coords[comp.vertices] = emb.coords
        embeddings.append(Embedding(coords=emb.coords, stress=stress,
                                    iterations=emb.iterations))
    return coords, tuple(embeddings)


def full_stress(metric: GeodesicMetric, tri: Triangulation, coords: np.ndarray, *,
                threads: int = 1) -> list[float]:
    """
    Return the plain normalized stress of every component over all its vertex pairs.

    O(V^2) time; rows of :data:`_ROW_BLOCK` sources at a time, so no V x V array.
    """
    ps = metric.point_set(tri.vertices, table=False, threads=threads)
    out = []
    for c in range(int(tri.vertex_component.max()) + 1):
        vertices = np.flatnonzero(tri.vertex_component == c)
        x = coords[vertices]
        num = den = 0.0
        for lo in range(0, len(vertices), _ROW_BLOCK):
            d = metric.distances_from(ps, vertices[lo:lo + _ROW_BLOCK], vertices,
                                      threads=threads)
            for r in range(len(d)):
                e = np.linalg.norm(x - x[lo + r], axis=1) - d[r]
                num += float(e @ e)
                den += float(d[r] @ d[r])
        out.append(float(np.sqrt(num / den)) if den > 0 else 0.0)
    return out
