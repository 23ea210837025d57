"""Metric multidimensional scaling (SMACOF) of a geodesic distance matrix into R^m.

Classical (Torgerson) MDS gives the initial configuration; SMACOF (Scaling by MAjorizing a
COmplicated Function, Borg & Groenen, *Modern Multidimensional Scaling*, 2005, ch. 8) then
minimizes the weighted raw stress ``sum_ij w_ij (|x_i - x_j| - d_ij)^2`` with weights
``w_ij = d_ij ** -weight_exponent`` by Guttman transforms.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numba as nb
import numpy as np
from scipy.linalg import eigh


@dataclass(frozen=True, eq=False)
class Embedding:
    """Positions of points in R^m whose Euclidean distances approximate given distances.

    Attributes
    ----------
    coords:
        (n, m) embedded positions.
    stress:
        Normalized stress ``sqrt(sum w (|x_i - x_j| - d_ij)^2 / sum w d_ij^2)``.
    iterations:
        SMACOF iterations run.
    """

    coords: np.ndarray
    stress: float
    iterations: int

    @property
    def dim(self) -> int:
        """Embedding dimension m."""
        return self.coords.shape[1]


def classical_mds(dist: np.ndarray, dim: int) -> np.ndarray:
    """Torgerson's classical scaling: top eigenvectors of the double-centred squared distances."""
    n = len(dist)
    if n == 1:
        return np.zeros((1, dim))
    d2 = dist**2
    b = -0.5 * (d2 - d2.mean(axis=0) - d2.mean(axis=1)[:, None] + d2.mean())
    k = min(dim, n)
    vals, vecs = eigh(b, subset_by_index=[n - k, n - 1])
    vals, vecs = vals[::-1], vecs[:, ::-1]
    x = vecs * np.sqrt(np.maximum(vals, 0.0))
    if k < dim:
        x = np.hstack([x, np.zeros((n, dim - k))])
    return x


# Single-threaded on purpose: under load (a robot's other processes, or a request being planned
# while a map precomputes) a 2-thread prange ran 2-3x slower than one thread here. Coordinates
# are stored transposed, (m, n), so the inner loops run over contiguous rows (1.5x faster).
@nb.njit(cache=True, fastmath=True)
def _guttman_step(xt, dist, w, weighted):
    """One pass over all pairs: B(X) X (transposed) and the raw stress of X."""
    m, n = xt.shape
    bx = np.zeros((m, n))
    d2 = np.empty(n)
    ratio = np.empty(n)
    stress = 0.0
    for i in range(n):
        d2[:] = 0.0
        for k in range(m):
            xi = xt[k, i]
            row = xt[k]
            for j in range(n):
                t = row[j] - xi
                d2[j] += t * t
        diag = 0.0
        di = dist[i]
        for j in range(n):
            dij = math.sqrt(d2[j])
            wij = w[i, j] if weighted else 1.0
            e = dij - di[j]
            stress += wij * e * e
            r = wij * di[j] / dij if dij > 0.0 else 0.0
            ratio[j] = r
            diag += r
        diag -= ratio[i]
        ratio[i] = 0.0
        for k in range(m):
            row = xt[k]
            acc = 0.0
            for j in range(n):
                acc += ratio[j] * row[j]
            bx[k, i] = diag * xt[k, i] - acc
    return bx, 0.5 * stress


def smacof(dist: np.ndarray, dim: int, *, weight_exponent: float = 0.0, max_iter: int = 300,
           tolerance: float = 1e-5, init: np.ndarray | None = None) -> Embedding:
    """Embed a symmetric distance matrix into R^dim by weighted SMACOF.

    Parameters
    ----------
    dist:
        (n, n) symmetric, finite, non-negative distances with a zero diagonal.
    dim:
        Target dimension m.
    weight_exponent:
        Weights ``d_ij ** -weight_exponent``; 0 is unweighted stress.
    max_iter, tolerance:
        Stop after ``max_iter`` Guttman transforms, or when one lowers the stress by less than
        ``tolerance`` relative.
    init:
        Initial configuration; classical MDS when None.
    """
    dist = np.asarray(dist, dtype=float)
    n = len(dist)
    x = classical_mds(dist, dim) if init is None else np.array(init, dtype=float)
    if n <= 1:
        return Embedding(coords=x, stress=0.0, iterations=0)
    if weight_exponent > 0:
        with np.errstate(divide='ignore'):
            w = np.where(dist > 0, dist, np.inf) ** -weight_exponent
        np.fill_diagonal(w, 0.0)
        w /= w[np.isfinite(w)].max()
        # V+ of the weighted Laplacian: (V + 11'/n)^-1 - 11'/n.
        lap = -w.copy()
        np.fill_diagonal(lap, w.sum(axis=1))
        ones = np.full((n, n), 1.0 / n)
        v_pinv = np.linalg.inv(lap + ones) - ones
    else:
        w = np.ones_like(dist)
        np.fill_diagonal(w, 0.0)
        v_pinv = None
    weighted = v_pinv is not None
    norm = float((w * dist * dist).sum()) / 2.0
    if norm == 0.0:
        return Embedding(coords=np.zeros((n, dim)), stress=0.0, iterations=0)
    dist = np.ascontiguousarray(dist)
    x = np.ascontiguousarray(x.T)
    it = 0
    # Each step returns B(X)X and the stress of the X it was given.
    bx, stress = _guttman_step(x, dist, w, weighted)
    for it in range(1, max_iter + 1):
        x_new = bx / n if not weighted else np.ascontiguousarray((v_pinv @ bx.T).T)
        bx, new = _guttman_step(x_new, dist, w, weighted)
        if new > stress:
            break
        x = x_new
        done = stress - new < tolerance * stress
        stress = new
        if done:
            break
    return Embedding(coords=np.ascontiguousarray(x.T), stress=float(np.sqrt(stress / norm)),
                     iterations=it)
