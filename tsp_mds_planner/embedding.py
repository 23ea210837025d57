"""
Metric multidimensional scaling of a geodesic distance matrix into R^m.

Both methods minimize the weighted raw stress ``sum_{i<j} w_ij (|x_i - x_j| - d_ij)^2`` with
weights ``w_ij = d_ij ** -weight_exponent`` (0: plain stress):

* :func:`sgd_stress` (the default of :func:`embed`): stochastic-gradient stress majorization
  (Zheng, Pawar & Goodman, "Graph Drawing by Stochastic Gradient Descent", IEEE TVCG 2018). Each
  epoch visits every pair once in a fresh random order and moves the two points along their
  difference towards their target distance by a step ``min(1, eta * w_ij)`` of the error;
  ``eta`` anneals geometrically. O(n^2 m) per epoch and a few tens of epochs from classical
  MDS, against hundreds of SMACOF iterations of the same cost; no (n, n) work arrays besides
  the distances and one packed term per pair.
* :func:`smacof`: SMACOF (Scaling by MAjorizing a COmplicated Function, Borg & Groenen, *Modern
  Multidimensional Scaling*, 2005, ch. 8) from classical (Torgerson) MDS, by Guttman transforms.

:func:`normalized_stress` measures any configuration the same way for both.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
import math
from typing import Any, Callable, Mapping, NamedTuple

import numba as nb
import numpy as np
from scipy.linalg import eigh
from scipy.sparse.linalg import ArpackNoConvergence, eigsh, LinearOperator

from .chunked import worker_threads
from .errors import InvalidArraysError, PrecomputeCancelled
from .params import MDS_METHODS

#: In weighted stress, pairs closer than this fraction of the largest distance count as
#: coincident and get no weight: ``d ** -k`` of near-duplicate vertices (a few 1e-15 m apart, as
#: inflating a map can leave) would swamp every other term and make SMACOF's V singular.
COINCIDENT = 2.0**-20


@dataclass(frozen=True, eq=False)
class Embedding:
    """
    Positions of points in R^m whose Euclidean distances approximate given distances.

    Attributes
    ----------
    coords:
        (n, m) embedded positions.
    stress:
        Normalized stress ``sqrt(sum w (|x_i - x_j| - d_ij)^2 / sum w d_ij^2)``.
    iterations:
        SMACOF iterations or SGD epochs run.

    """

    coords: np.ndarray
    stress: float
    iterations: int

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Arrays that :meth:`from_arrays` restores this embedding from (e.g. for ``np.savez``)."""
        return {'coords': np.asarray(self.coords, dtype=np.float64),
                'stress': np.array(self.stress, dtype=np.float64),
                'iterations': np.array(self.iterations, dtype=np.int64)}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any]) -> 'Embedding':
        """
        Rebuild an embedding saved by :meth:`to_arrays`.

        Raises
        ------
        InvalidArraysError
            If a key is missing or an invariant fails: ``coords`` 2-D and finite, ``stress`` a
            finite scalar >= 0, ``iterations`` an integer scalar >= 0.

        """
        missing = sorted({'coords', 'stress', 'iterations'} - set(arrays))
        if missing:
            raise InvalidArraysError(f'embedding arrays lack {", ".join(missing)}')
        coords = np.asarray(arrays['coords'])
        stress = np.asarray(arrays['stress'])
        iterations = np.asarray(arrays['iterations'])
        if coords.ndim != 2 or coords.dtype.kind not in 'fiu':
            raise InvalidArraysError(f'embedding coords must be a 2-D numeric array, got shape '
                                     f'{coords.shape} of {coords.dtype}')
        if not np.all(np.isfinite(coords)):
            raise InvalidArraysError('embedding coords hold NaN or infinite values')
        if stress.shape != () or stress.dtype.kind not in 'fiu' or not (
                math.isfinite(float(stress)) and float(stress) >= 0.0):
            raise InvalidArraysError(f'embedding stress must be a finite scalar >= 0, got '
                                     f'{stress!r}')
        if iterations.shape != () or iterations.dtype.kind not in 'iu' or int(iterations) < 0:
            raise InvalidArraysError(f'embedding iterations must be an integer scalar >= 0, got '
                                     f'{iterations!r}')
        return cls(coords=np.array(coords, dtype=np.float64), stress=float(stress),
                   iterations=int(iterations))


#: Matrix entries or SGD terms per native call between polls of ``cancelled`` (about 0.05 s of
#: SGD work, a few ms of numpy work).
_CHUNK = 1 << 20


def _poll(cancelled: Callable[[], bool] | None, what: str) -> None:
    """Raise :class:`PrecomputeCancelled` if ``cancelled()`` says so."""
    if cancelled is not None and cancelled():
        raise PrecomputeCancelled(f'{what} cancelled')


def _row_chunks(n: int) -> list[tuple[int, int]]:
    """Row ranges of an (n, n) matrix with about :data:`_CHUNK` entries each."""
    step = max(1, _CHUNK // max(n, 1))
    return [(lo, min(lo + step, n)) for lo in range(0, n, step)]


def _check_input(dist: Any, dim: int) -> np.ndarray:
    """Return the distances as a contiguous float64 (n, n) array; ValueError for unusable input."""
    dist = np.ascontiguousarray(dist, dtype=np.float64)
    if dist.ndim != 2 or dist.shape[0] != dist.shape[1]:
        raise ValueError(f'distance matrix must be square, got shape {dist.shape}')
    if not np.all(np.isfinite(dist)):
        raise ValueError('distance matrix holds NaN or infinite values (embed each connected '
                         'component on its own)')
    if np.any(dist < 0):
        raise ValueError('distance matrix holds negative values')
    if int(dim) != dim or dim < 1:
        raise ValueError(f'dim must be a positive integer, got {dim}')
    return dist


#: Below this many points classical MDS uses a dense eigensolver (ARPACK needs dim < n and only
#: pays off for large n).
_DENSE_EIGH_MAX = 400
#: Relative accuracy of the ARPACK eigenpairs (ample for a start configuration).
_EIGSH_TOLERANCE = 1e-6


def classical_mds(dist: np.ndarray, dim: int, *,
                  cancelled: Callable[[], bool] | None = None) -> np.ndarray:
    """
    Torgerson's classical scaling: top eigenvectors of the double-centred squared distances.

    Large matrices use ARPACK (Lanczos, a few tens of matrix-vector products) instead of a
    dense eigendecomposition, from a fixed start vector so the result is deterministic;
    ``cancelled`` is polled before each product and raises :class:`PrecomputeCancelled`.
    """
    dist = np.asarray(dist, dtype=np.float64)
    n = len(dist)
    if n == 1:
        return np.zeros((1, dim))
    # Double centring of the squared distances by row blocks, polling in between (dist is
    # symmetric, so row and column means agree).
    b = np.empty_like(dist)
    for lo, hi in _row_chunks(n):
        np.square(dist[lo:hi], out=b[lo:hi])
        _poll(cancelled, 'classical MDS')
    col = b.mean(axis=0)
    total = col.mean()
    for lo, hi in _row_chunks(n):
        block = b[lo:hi]
        block -= col
        block -= col[lo:hi, None]
        block += total
        block *= -0.5
        _poll(cancelled, 'classical MDS')
    k = min(dim, n)
    if n <= _DENSE_EIGH_MAX or k >= n - 1:
        vals, vecs = eigh(b, subset_by_index=[n - k, n - 1])
    else:
        def matvec(v):
            _poll(cancelled, 'classical MDS')
            return b @ v

        op = LinearOperator((n, n), matvec=matvec, dtype=np.float64)
        # Any start vector outside the null space (the constant vector) works; a fixed one keeps
        # the result a function of the input.
        v0 = np.random.default_rng(0).uniform(-1.0, 1.0, n)
        try:
            vals, vecs = eigsh(op, k=k, which='LA', v0=v0, tol=_EIGSH_TOLERANCE)
        except ArpackNoConvergence:  # not seen on geodesic matrices; the dense solver always is
            vals, vecs = eigh(b, subset_by_index=[n - k, n - 1])
        order = np.argsort(vals)
        vals, vecs = vals[order], vecs[:, order]
    vals, vecs = vals[::-1], vecs[:, ::-1]
    x = vecs * np.sqrt(np.maximum(vals, 0.0))
    if k < dim:
        x = np.hstack([x, np.zeros((n, dim - k))])
    return np.ascontiguousarray(x)


# ------------------------------------------------------------------------------------- stress
@nb.njit(cache=True, nogil=True, fastmath=True)
def _stress_sums(x, dist, weight_exponent, floor):
    """
    ``sum_{i<j} w e^2`` and ``sum_{i<j} w d^2`` of configuration x (n, m).

    With a positive weight exponent, pairs with ``d_ij <= floor`` are left out.
    """
    n, m = x.shape
    num = 0.0
    den = 0.0
    for i in range(n):
        xi = x[i]
        di = dist[i]
        for j in range(i + 1, n):
            xj = x[j]
            s = 0.0
            for k in range(m):
                t = xi[k] - xj[k]
                s += t * t
            dij = di[j]
            if weight_exponent > 0.0:
                if dij <= floor:
                    continue
                w = dij ** -weight_exponent
            else:
                w = 1.0
            e = math.sqrt(s) - dij
            num += w * e * e
            den += w * dij * dij
    return num, den


def normalized_stress(coords: np.ndarray, dist: np.ndarray, *,
                      weight_exponent: float = 0.0) -> float:
    """
    Return the normalized stress ``sqrt(sum w (|x_i - x_j| - d_ij)^2 / sum w d_ij^2)`` of coords.

    Sums run over pairs ``i < j``; ``w_ij = d_ij ** -weight_exponent`` (when the exponent is
    positive, pairs closer than :data:`COINCIDENT` times the largest distance are left out). 0
    when all distances are 0.
    """
    dist = _check_input(dist, 1)
    x = np.ascontiguousarray(coords, dtype=np.float64)
    if x.ndim != 2 or len(x) != len(dist):
        raise ValueError(f'coords must be ({len(dist)}, m), got shape {x.shape}')
    floor = COINCIDENT * float(dist.max()) if dist.size else 0.0
    num, den = _stress_sums(x, dist, float(weight_exponent), floor)
    return float(math.sqrt(num / den)) if den > 0 else 0.0


# ---------------------------------------------------------------------------------------- SGD
class _Terms(NamedTuple):
    """
    The stress terms (pairs i < j) that SGD visits, shuffled in place every epoch.

    A term is packed into one uint64, ``i << 48 | j << 32 | q`` with the distance quantized to
    ``d = q * d_unit`` (error < 1.2e-10 of the largest distance, relative error < 1.2e-4 for
    weighted pairs, which are at least :data:`COINCIDENT` of it): the per-epoch shuffle
    then moves 8 bytes per term, which makes it 3-4x faster than shuffling separate arrays.
    """

    keys: np.ndarray  # (p,) uint64 packed terms
    d_unit: float  # distance of one quantization step
    weight_exponent: float  # w = d ** -weight_exponent * w_scale
    w_scale: float  # makes the largest weight 1


#: Largest n the packed terms hold (16-bit point indices).
_SGD_MAX_POINTS = 1 << 16
#: Quantization steps of the largest distance (32 bits).
_SGD_LEVELS = (1 << 32) - 1
#: Largest fall of log(eta) per annealing epoch: about 15 epochs for the plain stress of 1000
#: points, where 15 already beats SMACOF's stress (Zheng et al. find 15-30 enough on graphs);
#: weighted stress spans a wider step range and so gets more epochs.
_SGD_MAX_DECAY = 0.6
#: Annealing epochs: at least 15, and small inputs (where an epoch costs little and more epochs
#: still lower the stress) get more, up to 200, while epochs times pairs stays within the budget.
_SGD_ANNEAL_EPOCHS = (15, 200)
SGD_ANNEAL_BUDGET = 5_000_000
#: Final step size relative to a point's total weight (Zheng's epsilon).
_SGD_EPS = 0.1


@nb.njit(cache=True, nogil=True, inline='always')
def _unpack(terms, key):
    """(i, j, d, w) of a packed term."""
    i = np.int64(key >> np.uint64(48))
    j = np.int64((key >> np.uint64(32)) & np.uint64(0xFFFF))
    d = np.float64(key & np.uint64(0xFFFFFFFF)) * terms.d_unit
    k = terms.weight_exponent
    if k == 0.0:
        w = 1.0
    elif k == 2.0:
        w = terms.w_scale / (d * d)
    else:
        w = terms.w_scale * d ** -k
    return i, j, d, w


@nb.njit(cache=True, nogil=True)
def _fill_terms(dist, d_unit, weight_exponent, floor, rows, keys, p, load):
    """
    Pack the pairs i < j of rows ``rows[0] <= i < rows[1]`` into keys from index p on.

    Weighted stress keeps only pairs with ``d_ij > floor``. Adds the unscaled weights
    ``d_ij ** -weight_exponent`` of the kept pairs to ``load`` at both points; returns the new
    count and the smallest positive distance kept.
    """
    n = dist.shape[0]
    d_min = np.inf
    for i in range(rows[0], rows[1]):
        for j in range(i + 1, n):
            dij = dist[i, j]
            if weight_exponent > 0.0:
                if dij <= floor:
                    continue
                w = dij ** -weight_exponent
            else:
                w = 1.0
            if dij > 0.0:
                d_min = min(d_min, dij)
            load[i] += w
            load[j] += w
            q = np.uint64(round(dij / d_unit))
            keys[p] = (np.uint64(i) << np.uint64(48)) | (np.uint64(j) << np.uint64(32)) | q
            p += 1
    return p, d_min


@nb.njit(cache=True, nogil=True)
def _xorshift(state):
    """One step of Marsaglia's xorshift64* generator: (new state, 64 random bits)."""
    state ^= state >> np.uint64(12)
    state ^= state << np.uint64(25)
    state ^= state >> np.uint64(27)
    return state, state * np.uint64(2685821657736338717)


@nb.njit(cache=True, nogil=True)
def _shuffle(keys, start, stop, rng):
    """
    Fisher-Yates steps k = start-1 .. stop (descending) over keys.

    ``rng`` is a (1,) uint64 xorshift state, advanced in place.
    """
    state = rng[0]
    for k in range(start - 1, stop - 1, -1):
        state, r = _xorshift(state)
        # Uniform in [0, k] by Lemire's multiply-shift (k < 2^32): no 64-bit division.
        s = np.int64(((r >> np.uint64(32)) * np.uint64(k + 1)) >> np.uint64(32))
        keys[k], keys[s] = keys[s], keys[k]
    rng[0] = state


@nb.njit(cache=True, nogil=True, fastmath=True)
def _sgd_pass(x, terms, start, stop, eta):
    """Zheng's update for terms start..stop-1 at step eta; ``sum w e^2`` seen before each move."""
    m = x.shape[1]
    seen = 0.0
    for t in range(start, stop):
        i, j, d, w = _unpack(terms, terms.keys[t])
        s = 0.0
        for k in range(m):
            u = x[i, k] - x[j, k]
            s += u * u
        mag = math.sqrt(s)
        e = mag - d
        seen += w * e * e
        mu = min(1.0, eta * w)
        if mag == 0.0:
            # Coincident points have no direction to move along; the first axis separates them
            # (otherwise two points with equal distances to all others would stay together).
            x[i, 0] -= 0.5 * mu * d
            x[j, 0] += 0.5 * mu * d
            continue
        r = 0.5 * mu * e / mag
        for k in range(m):
            u = r * (x[i, k] - x[j, k])
            x[i, k] -= u
            x[j, k] += u
    return seen


#: Normalized stress below which SGD stops after its annealing epochs, whatever the relative
#: decrease: a component that embeds exactly (a few vertices) would otherwise run to
#: ``mds_max_iter``, its stress falling by a constant fraction every epoch.
SGD_STRESS_FLOOR = 1e-4


class _Schedule(NamedTuple):
    """
    SGD step sizes and stopping floor.

    ``eta`` falls geometrically from ``eta_max`` over ``anneal`` epochs to ``eta_min``, then as ``1
    / t`` (see :func:`_eta`); ``floor`` is the ``sum w e^2`` of :data:`SGD_STRESS_FLOOR`.
    """

    eta_max: float
    eta_min: float
    anneal: int
    decay: float
    floor: float


@nb.njit(cache=True, nogil=True, inline='always')
def _converged(schedule, epoch, previous, seen, tolerance):
    """
    Stop after the annealing epochs on a small relative gain or below the floor.

    That is when an epoch lowered ``sum w e^2`` by at most ``tolerance`` (relative; <=, so zero
    stress stops too) or it is below the floor.
    """
    return epoch >= schedule.anneal and (previous - seen <= tolerance * previous
                                         or seen <= schedule.floor)


def _schedule(w_min: float, load_max: float, terms: int, max_iter: int,
              budget: float, norm: float) -> _Schedule:
    """
    Return the step schedule of SGD over ``terms`` terms (weights scaled so the largest is 1).

    From ``1 / w_min`` (every term fully satisfied) to ``_SGD_EPS / load_max`` (a point's moves in
    one epoch add up to about a tenth of its errors); small inputs get more annealing epochs while
    epochs times terms stays within ``budget``; ``norm`` is ``sum w d^2``. See :func:`sgd_stress`.
    """
    eta_max = 1.0 / w_min
    eta_min = _SGD_EPS / load_max
    lo, hi = _SGD_ANNEAL_EPOCHS
    lo = max(lo, math.ceil(math.log(eta_max / eta_min) / _SGD_MAX_DECAY))
    anneal = max(min(max(lo, min(int(budget) // terms, hi)), max_iter), 2)
    return _Schedule(eta_max, eta_min, anneal, math.log(eta_max / eta_min) / (anneal - 1),
                     SGD_STRESS_FLOOR**2 * norm)


@nb.njit(cache=True, nogil=True, inline='always')
def _eta(schedule, epoch):
    """Return the step of (1-based) ``epoch``."""
    t = epoch - 1
    if t < schedule.anneal:
        return schedule.eta_max * math.exp(-schedule.decay * t)
    return schedule.eta_min / (1.0 + schedule.decay * (t - schedule.anneal + 1))


def _rng_state(seed: int) -> np.ndarray:
    """Return a (1,) xorshift state from ``seed`` (xorshift needs a non-zero state)."""
    return np.random.SeedSequence(seed).generate_state(1, np.uint64) | np.uint64(1)


def _sgd_epochs(p: int, shuffle: Callable[[int, int, np.ndarray], None],
                sgd_pass: Callable[[int, int, float], float], *, schedule: _Schedule,
                max_iter: int, tolerance: float, seed: int,
                cancelled: Callable[[], bool] | None, what: str) -> int:
    """
    Run SGD epochs over ``p`` terms; return how many.

    Each epoch shuffles the terms (``shuffle(start, stop, rng)``, Fisher-Yates steps in
    chunks) and applies them (``sgd_pass(start, stop, eta)`` returns ``sum w e^2`` seen).
    After the annealing epochs it stops when an epoch lowers that sum by at most
    ``tolerance``, relative.
    """
    rng = _rng_state(seed)
    previous = math.inf
    epoch = 0
    for epoch in range(1, max_iter + 1):
        eta = _eta(schedule, epoch)
        for start in range(p, 0, -_CHUNK):
            shuffle(start, max(start - _CHUNK, 0), rng)
            _poll(cancelled, what)
        seen = 0.0
        for start in range(0, p, _CHUNK):
            seen += sgd_pass(start, min(start + _CHUNK, p), eta)
            _poll(cancelled, what)
        if _converged(schedule, epoch, previous, seen, tolerance):
            break
        previous = seen
    return epoch


@nb.njit(cache=True, nogil=True)
def _term_norm(terms, p):
    """``sum w d^2`` of the packed terms."""
    total = 0.0
    for t in range(p):
        _, _, d, w = _unpack(terms, terms.keys[t])
        total += w * d * d
    return total


def sgd_stress(dist: np.ndarray, dim: int, *, weight_exponent: float = 0.0,
               max_iter: int = 300, tolerance: float = 1e-5, seed: int = 0,
               init: np.ndarray | None = None, cancelled: Callable[[], bool] | None = None,
               anneal_budget: float = SGD_ANNEAL_BUDGET) -> Embedding:
    """
    Embed a symmetric distance matrix into R^dim by stochastic-gradient stress majorization.

    Each epoch shuffles the pairs and applies, pair by pair, the move of both points along their
    difference that removes a fraction ``mu = min(1, eta * w_ij)`` of the distance error. The
    step ``eta`` falls geometrically over the annealing epochs from ``1 / min w`` (every pair
    fully satisfied) to ``0.1 / max_i sum_j w_ij`` (the moves of a point in one epoch add up to
    about a tenth of its errors), then as ``1 / t``. This adapts Zheng et al.'s schedule
    (``eta_min = 0.1 / max w``, made for sparse graph distances) to dense geodesic matrices,
    where a point has n - 1 terms of similar weight (all 1 for plain stress). There are at
    least 15 annealing epochs and at least ``log(eta_max / eta_min) / 0.6`` (weighted stress),
    more on small inputs where they cost little and lower the stress further (up to 200, while
    epochs times pairs stays below 5e6), at most ``max_iter``.

    Parameters
    ----------
    dist:
        (n, n) symmetric, finite, non-negative distances with a zero diagonal.
    dim:
        Target dimension m.
    weight_exponent:
        Weights ``d_ij ** -weight_exponent``; 0 is plain stress.
    max_iter:
        Maximum number of epochs (0 returns the start configuration).
    tolerance:
        After the annealing epochs, stop when one epoch lowers the stress by less than this,
        relative (the stress as seen pair by pair during the epoch, which costs nothing extra).
    seed:
        Seed of the pair order (the result is a function of ``dist``, the parameters and it).
    init:
        (n, dim) start configuration; classical MDS when None.
    cancelled:
        Polled every 2^20 pairs (about 0.05 s of work) and during classical MDS; when it
        returns True, :class:`PrecomputeCancelled` is raised.
    anneal_budget:
        Epochs times pairs up to which small inputs get more annealing epochs (a map's
        components share one budget, so its specks do not each get the most).

    Raises
    ------
    ValueError
        For a non-square matrix, NaN, infinite or negative distances, or a wrong ``init``.

    """
    dist = _check_input(dist, dim)
    n = len(dist)
    if n <= 1:
        return Embedding(coords=np.zeros((n, dim)), stress=0.0, iterations=0)
    if n > _SGD_MAX_POINTS:
        raise ValueError(f'sgd_stress embeds at most {_SGD_MAX_POINTS} points, got {n}')
    if init is None:
        x = classical_mds(dist, dim, cancelled=cancelled)
    else:
        x = np.array(init, dtype=np.float64)
        if x.shape != (n, dim) or not np.all(np.isfinite(x)):
            raise ValueError(f'init must be a finite ({n}, {dim}) array, got shape {x.shape}')
    x = np.ascontiguousarray(x)
    _poll(cancelled, 'SGD embedding')
    d_max = float(dist.max())
    if d_max == 0.0:
        return Embedding(coords=np.zeros((n, dim)), stress=0.0, iterations=0)
    keys = np.empty(n * (n - 1) // 2, dtype=np.uint64)
    k = float(weight_exponent)
    floor = COINCIDENT * d_max
    p, d_min = 0, math.inf
    load = np.zeros(n)
    for rows in _row_chunks(n):
        p, low = _fill_terms(dist, d_max / _SGD_LEVELS, k, floor, rows, keys, p, load)
        d_min = min(d_min, low)
        _poll(cancelled, 'SGD embedding')
    # Weights scaled so the largest (at the shortest distance) is 1; the smallest is at d_max.
    w_scale = d_min**k
    terms = _Terms(keys=keys[:p], d_unit=d_max / _SGD_LEVELS, weight_exponent=k,
                   w_scale=w_scale)
    w_min = (d_min / d_max)**k

    def shuffle(start, stop, rng):
        _shuffle(terms.keys, start, stop, rng)

    def sgd_pass(start, stop, eta):
        return _sgd_pass(x, terms, start, stop, eta)

    schedule = _schedule(w_min, w_scale * load.max(), p, max_iter, anneal_budget,
                         _term_norm(terms, p))
    epoch = _sgd_epochs(p, shuffle, sgd_pass, schedule=schedule, max_iter=max_iter,
                        tolerance=tolerance, seed=seed, cancelled=cancelled,
                        what='SGD embedding')
    stress = normalized_stress(x, dist, weight_exponent=weight_exponent)
    return Embedding(coords=x, stress=stress, iterations=epoch)


# ---------------------------------------------------------------------- sparse stress (pivots)
class SparseTerms(NamedTuple):
    """
    Directed sparse-stress terms grouped by the point they move.

    Point ``i`` has the terms ``start[i]:start[i + 1]``, each towards distance ``d`` from point
    ``j`` with weight ``w`` (12 bytes a term).
    """

    start: np.ndarray  # (n + 1,) int64
    j: np.ndarray      # (p,) int32
    d: np.ndarray      # (p,) float32
    w: np.ndarray      # (p,) float32, the largest 1


def pivot_mds(rows: np.ndarray, dim: int) -> np.ndarray:
    """
    Pivot MDS: a layout of n points in R^dim from their distances to k pivots.

    Brandes & Pich, *Eigensolver Methods for Progressive Multidimensional Scaling of Large Data*,
    Graph Drawing 2006.

    The (k, n) squared distances are double-centred into C; the points are projected on the
    top ``dim`` eigenvectors of ``C C^T`` (k x k), i.e. ``X = C^T U``, and the layout is scaled
    to fit the pivot distances in the least-squares sense. With every point a pivot this is
    classical MDS up to the scale. O(k^2 n) time, O(k n) memory.

    Parameters
    ----------
    rows:
        (k, n) finite distances from each pivot to every point (the pivots among them).
    dim:
        Target dimension.

    """
    rows = np.asarray(rows, dtype=np.float64)
    k, n = rows.shape
    if not np.all(np.isfinite(rows)):
        raise ValueError('pivot distances hold NaN or infinite values')
    c = np.square(rows)
    c -= c.mean(axis=1, keepdims=True)
    c -= c.mean(axis=0, keepdims=True)
    c *= -0.5
    top = min(dim, k)
    vals, vecs = eigh(c @ c.T, subset_by_index=[k - top, k - 1])
    x = np.zeros((n, dim))
    x[:, :top] = (c.T @ vecs)[:, ::-1]
    return x


def _fit_scale(x: np.ndarray, rows: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """``x`` scaled by the factor that best fits its pivot distances to ``rows``."""
    num = den = 0.0
    for a, p in enumerate(pivots):
        e = np.linalg.norm(x - x[p], axis=1)
        num += float(e @ rows[a])
        den += float(e @ e)
    return x * (num / den) if den > 0 else x


def sparse_terms(rows: np.ndarray, pivots: np.ndarray, pair_i: np.ndarray, pair_j: np.ndarray,
                 pair_d: np.ndarray, *, weight_exponent: float = 0.0) -> SparseTerms:
    """
    Return the directed terms of sparse stress, weights scaled so the largest is 1.

    Ortmann, Klimenta & Brandes, *A Sparse Stress Model*, JGAA 2017.

    * Every local pair ``(pair_i, pair_j)`` at its exact distance, in both directions, weight
      ``d ** -weight_exponent``.
    * Every point i and pivot p that are not a local pair, at their exact distance
      ``rows[a, i]`` (p = ``pivots[a]``), weight ``s_ip d ** -weight_exponent``: p stands for
      the points of its region (those nearest to it among the pivots), and ``s_ip`` counts the
      ones among them at most ``d_ip / 2`` from p, so that far regions weigh as many pairs as
      they hold and near ones, whose points i already sees in detail, less.

    With a positive exponent, pairs closer than :data:`COINCIDENT` of the largest distance get
    no term (as in :func:`sgd_stress`).
    """
    rows = np.asarray(rows, dtype=np.float64)
    k, n = rows.shape
    pivots = np.asarray(pivots, dtype=np.int64)
    region = rows.argmin(axis=0)
    count = np.empty((k, n), dtype=np.float32)
    for a in range(k):
        near = np.sort(rows[a, region == a])
        count[a] = np.searchsorted(near, 0.5 * rows[a], side='right')
    # The local pairs of each point (both directions), sorted.
    li = np.concatenate([pair_i, pair_j]).astype(np.int64)
    lj = np.concatenate([pair_j, pair_i]).astype(np.int64)
    ld = np.concatenate([pair_d, pair_d]).astype(np.float64)
    order = np.lexsort((lj, li))
    local_start = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(li, minlength=n), out=local_start[1:])
    floor = COINCIDENT * max(float(rows.max(initial=0.0)), float(ld.max(initial=0.0))) \
        if weight_exponent > 0 else -1.0
    args = (rows, pivots, count, local_start, np.ascontiguousarray(lj[order]),
            np.ascontiguousarray(ld[order]), floor)
    start = np.zeros(n + 1, dtype=np.int64)
    _fill_sparse_terms(*args, start, np.zeros(0, np.int32), np.zeros(0, np.float32),
                       np.zeros(0, np.float32))
    p = int(start[-1])
    j, d, w = np.empty(p, np.int32), np.empty(p, np.float32), np.empty(p, np.float32)
    _fill_sparse_terms(*args, start, j, d, w)
    if weight_exponent > 0:
        w = (w * d.astype(np.float64) ** -float(weight_exponent)).astype(np.float32)
    if p:
        w /= w.max()
    return SparseTerms(start=start, j=j, d=d, w=w)


@nb.njit(cache=True, nogil=True)
def _fill_sparse_terms(rows, pivots, count, local_start, local_j, local_d, floor, start, j, d, w):
    """
    Each point's terms in order: its pivot terms, then its local pairs.

    Its pivot terms leave out itself and its local pairs; pairs at distance ``floor`` or less are
    left out. With empty ``j`` only ``start`` (the CSR offsets) is filled, else the terms are
    written from it.
    """
    k, n = rows.shape
    fill = j.shape[0] > 0
    used = 0
    for i in range(n):
        if fill:
            used = start[i]
        lo, hi = local_start[i], local_start[i + 1]
        for a in range(k):
            p = pivots[a]
            dist = rows[a, i]
            if p == i or dist <= floor:
                continue
            # Is p a local pair of i (sorted neighbours)? Then only that term stays.
            left, right = lo, hi
            while left < right:
                mid = (left + right) // 2
                if local_j[mid] < p:
                    left = mid + 1
                else:
                    right = mid
            if left < hi and local_j[left] == p:
                continue
            if fill:
                j[used], d[used], w[used] = p, dist, count[a, i]
            used += 1
        for m in range(lo, hi):
            if local_d[m] <= floor:
                continue
            if fill:
                j[used], d[used], w[used] = local_j[m], local_d[m], 1.0
            used += 1
        if not fill:
            start[i + 1] = used


@nb.njit(cache=True, nogil=True, inline='always')
def _shuffle_points(order, offset, rng, terms):
    """
    Draw a fresh random order of the points (Fisher-Yates) and for each a random first term.

    Its terms are applied from there, wrapping around.
    """
    state = rng[0]
    for k in range(order.shape[0] - 1, -1, -1):
        state, r = _xorshift(state)
        s = np.int64(((r >> np.uint64(32)) * np.uint64(k + 1)) >> np.uint64(32))
        order[k], order[s] = order[s], order[k]
        i = order[k]
        size = terms.start[i + 1] - terms.start[i]
        state, r = _xorshift(state)
        offset[i] = np.int64(((r >> np.uint64(32)) * np.uint64(max(size, 1))) >> np.uint64(32))
    rng[0] = state


#: Groups of points that sparse SGD moves side by side (a thread each, when the work is worth
#: it): a group reads the other group's positions as they were at the start of the epoch, so
#: the result is the same whatever the number of threads.
SPARSE_GROUPS = 2
#: Terms of a component from which its sparse SGD runs an epoch per call, its groups in
#: threads (below, a call runs many epochs: the per-epoch hand-over would cost more than it
#: saves). The choice depends on the component only, never on the number of threads.
SPARSE_THREADED_TERMS = 200_000


@nb.njit(cache=True, nogil=True, fastmath=True, inline='always')
def _sparse_terms_of(x, snap, group, g, terms, i, first, last, eta):
    """
    Apply the terms ``first..last-1`` of point i of group g; return the ``sum w e^2`` seen.

    Positions of other groups' points are read from ``snap``.
    """
    m = x.shape[1]
    seen = 0.0
    for t in range(first, last):
        j = terms.j[t]
        xj = x if group[j] == g else snap
        d = np.float64(terms.d[t])
        w = np.float64(terms.w[t])
        s = 0.0
        for k in range(m):
            u = x[i, k] - xj[j, k]
            s += u * u
        mag = math.sqrt(s)
        e = mag - d
        seen += w * e * e
        mu = min(1.0, eta * w)
        if mag == 0.0:
            x[i, 0] -= 0.5 * mu * d
            continue
        r = 0.5 * mu * e / mag
        for k in range(m):
            x[i, k] -= r * (x[i, k] - xj[j, k])
    return seen


@nb.njit(cache=True, nogil=True, fastmath=True)
def _sparse_group_epoch(x, snap, group, g, terms, order, offset, rng, eta):
    """
    One epoch of group g; return the ``sum w e^2`` seen.

    Its points (``order``) in a fresh random order, each point's terms from a random one on (moving
    only the point).
    """
    _shuffle_points(order, offset, rng, terms)
    seen = 0.0
    for q in range(order.shape[0]):
        i = order[q]
        lo, hi = terms.start[i], terms.start[i + 1]
        middle = lo + offset[i]
        seen += _sparse_terms_of(x, snap, group, g, terms, i, middle, hi, eta)
        seen += _sparse_terms_of(x, snap, group, g, terms, i, lo, middle, eta)
    return seen


@nb.njit(cache=True, nogil=True)
def _sparse_epochs(x, snap, group, terms, order, group_start, offset, rngs, schedule, first,
                   last, previous, tolerance):
    """
    Epochs ``first..last-1`` (1-based) of sparse SGD, the groups one after the other.

    Returns the last epoch run and the ``sum w e^2`` seen in it, or -epoch if it met the stopping
    rule of :func:`_sgd_epochs` (after the annealing epochs, a relative decrease of at most
    ``tolerance``).
    """
    for epoch in range(first, last):
        eta = _eta(schedule, epoch)
        snap[:] = x
        seen = 0.0
        for g in range(group_start.shape[0] - 1):
            seen += _sparse_group_epoch(x, snap, group, g, terms,
                                        order[group_start[g]:group_start[g + 1]], offset,
                                        rngs[g:g + 1], eta)
        if _converged(schedule, epoch, previous, seen, tolerance):
            return -epoch, seen
        previous = seen
    return last - 1, previous


def _threaded_sparse_epochs(x, snap, group, terms, order, group_start, offset, rngs, schedule,
                            max_iter, tolerance, cancelled) -> int:
    """
    :func:`_sparse_epochs` an epoch at a time, the groups in threads; returns the epochs run.

    The groups of each epoch run in threads of their own
    (:func:`~tsp_mds_planner.chunked.worker_threads` of them); a group writes only its points and
    reads the others' from the epoch's snapshot, so any number of threads gives the same result.
    """
    groups = len(group_start) - 1
    previous = math.inf
    epoch = 0
    with ThreadPoolExecutor(min(groups, worker_threads()),
                            thread_name_prefix='sparse stress') as pool:
        for epoch in range(1, max_iter + 1):
            _poll(cancelled, 'sparse stress embedding')
            eta = _eta(schedule, epoch)
            snap[:] = x
            seen = sum(pool.map(lambda g: _sparse_group_epoch(
                x, snap, group, g, terms, order[group_start[g]:group_start[g + 1]], offset,
                rngs[g:g + 1], eta), range(groups)))
            if _converged(schedule, epoch, previous, seen, tolerance):
                break
            previous = seen
    return epoch


def warm_up_epoch_driver() -> None:
    """
    Compile (or load) the kernels of the epoch-per-call driver of :func:`sparse_stress`.

    Only components of :data:`SPARSE_THREADED_TERMS` terms or more use that driver; this runs it on
    a toy problem (for :mod:`tsp_mds_planner.tools.warmup`, whose map is far smaller).
    """
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    pivots = np.array([0, 2])
    rows = np.linalg.norm(points[pivots][:, None] - points[None], axis=2)
    terms = sparse_terms(rows, pivots, np.array([0, 1]), np.array([1, 3]), np.array([1.0, 1.0]))
    x = np.ascontiguousarray(points @ np.ones((2, 3)) * 0.5)
    group = np.array([0, 0, 1, 1])
    schedule = _schedule(float(terms.w.min()), 1.0, len(terms.j), 2, SGD_ANNEAL_BUDGET, 1.0)
    rngs = np.concatenate([_rng_state(g) for g in range(SPARSE_GROUPS)])
    _threaded_sparse_epochs(x, np.empty_like(x), group, terms, np.arange(4), np.array([0, 2, 4]),
                            np.zeros(4, dtype=np.int64), rngs, schedule, 2, 1e-5, None)


def sparse_stress(rows: np.ndarray, pivots: np.ndarray, pair_i: np.ndarray,
                  pair_j: np.ndarray, pair_d: np.ndarray, dim: int, *,
                  weight_exponent: float = 0.0, max_iter: int = 300, tolerance: float = 1e-5,
                  seed: int = 0, cancelled: Callable[[], bool] | None = None,
                  anneal_budget: float = SGD_ANNEAL_BUDGET) -> Embedding:
    """
    Embed n points into R^dim from their distances to k pivots and local pairs.

    The start is :func:`pivot_mds`; SGD (the schedule of :func:`sgd_stress`, Zheng, Pawar &
    Goodman's sparse approximation) then minimizes the sparse stress of
    :func:`sparse_terms`, moving only the first point of each term. An epoch visits the
    points in a fresh random order and applies each point's terms together, from a random
    one on: the pivots' coordinates then stay in the cache, which makes an epoch several
    times faster than visiting the terms one by one in random order. Memory and time per epoch
    are O((k + l) n) for l local pairs per point: no (n, n) array.

    Parameters
    ----------
    rows:
        (k, n) distances from the pivots to every point.
    pivots:
        (k,) the pivots' point indices (distinct).
    pair_i, pair_j, pair_d:
        Local pairs (each pair once) and their distances.
    dim, weight_exponent, max_iter, tolerance, seed, cancelled, anneal_budget:
        As in :func:`sgd_stress`.

    Returns
    -------
    Embedding
        Its ``stress`` is the normalized sparse stress (of the terms); the planner reports a
        sampled full stress instead.

    """
    rows = np.asarray(rows, dtype=np.float64)
    k, n = rows.shape
    if n <= 1 or not np.any(rows > 0):
        return Embedding(coords=np.zeros((n, dim)), stress=0.0, iterations=0)
    x = np.ascontiguousarray(_fit_scale(pivot_mds(rows, dim), rows, pivots))
    _poll(cancelled, 'sparse stress embedding')
    terms = sparse_terms(rows, pivots, pair_i, pair_j, pair_d, weight_exponent=weight_exponent)
    p = len(terms.j)
    if p == 0 or max_iter == 0:
        return Embedding(coords=x, stress=0.0, iterations=0)
    w = terms.w.astype(np.float64)
    src = np.repeat(np.arange(n), np.diff(terms.start))
    load = np.bincount(src, weights=w, minlength=n)
    d = terms.d.astype(np.float64)
    schedule = _schedule(float(w[w > 0].min()), float(load.max()), p, max_iter, anneal_budget,
                         float(w @ (d * d)))
    group = (np.arange(n) * SPARSE_GROUPS // n).astype(np.int64)
    group_start = np.searchsorted(group, np.arange(SPARSE_GROUPS + 1))
    order = np.arange(n, dtype=np.int64)
    offset = np.zeros(n, dtype=np.int64)
    rngs = np.concatenate([_rng_state(seed + g) for g in range(SPARSE_GROUPS)])
    snap = np.empty_like(x)
    if p >= SPARSE_THREADED_TERMS:
        epoch = _threaded_sparse_epochs(x, snap, group, terms, order, group_start, offset, rngs,
                                        schedule, max_iter, tolerance, cancelled)
    else:
        # Epochs per kernel call: about _CHUNK term updates (a few hundredths of a second),
        # so a small component runs all its epochs in one call and a large one polls often.
        batch = max(1, _CHUNK // p)
        epoch, previous = 0, math.inf
        while epoch < max_iter:
            _poll(cancelled, 'sparse stress embedding')
            reached, previous = _sparse_epochs(x, snap, group, terms, order, group_start,
                                               offset, rngs, schedule, epoch + 1,
                                               min(epoch + 1 + batch, max_iter + 1), previous,
                                               tolerance)
            epoch = abs(reached)
            if reached < 0:
                break
    _poll(cancelled, 'sparse stress embedding')
    num, den = _sparse_stress_sums(x, terms)
    stress = math.sqrt(num / den) if den > 0 else 0.0
    return Embedding(coords=x, stress=stress, iterations=epoch)


@nb.njit(cache=True, nogil=True)
def _sparse_stress_sums(x, terms):
    """``sum w e^2`` and ``sum w d^2`` over the sparse terms (no (p, m) temporaries)."""
    num = den = 0.0
    m = x.shape[1]
    for i in range(terms.start.shape[0] - 1):
        for t in range(terms.start[i], terms.start[i + 1]):
            j = terms.j[t]
            s = 0.0
            for k in range(m):
                u = x[i, k] - x[j, k]
                s += u * u
            d = np.float64(terms.d[t])
            w = np.float64(terms.w[t])
            e = math.sqrt(s) - d
            num += w * e * e
            den += w * d * d
    return num, den


def sampled_stress(coords: np.ndarray, i: np.ndarray, j: np.ndarray, d: np.ndarray, *,
                   weight_exponent: float = 0.0) -> float:
    """
    Return the normalized stress ``sqrt(sum w (|x_i - x_j| - d)^2 / sum w d^2)`` of the pairs.

    The pairs are a sample of all pairs, see :func:`~tsp_mds_planner.map_embedding.stress_sample`;
    0 when all distances are 0. Weights as in :func:`normalized_stress`.
    """
    d = np.asarray(d, dtype=np.float64)
    e = np.linalg.norm(coords[i] - coords[j], axis=1) - d
    w = np.ones_like(d)
    if weight_exponent > 0:
        keep = d > COINCIDENT * float(d.max(initial=0.0))
        w = np.where(keep, np.where(keep, d, 1.0) ** -float(weight_exponent), 0.0)
    den = float((w * d * d).sum())
    return math.sqrt(float((w * e * e).sum()) / den) if den > 0 else 0.0


# ------------------------------------------------------------------------------------- SMACOF
# Single-threaded on purpose: under load (a robot's other processes, or a request being planned
# while a map precomputes) a 2-thread prange ran 2-3x slower than one thread here. Coordinates
# are stored transposed, (m, n), so the inner loops run over contiguous rows (1.5x faster).
@nb.njit(cache=True, nogil=True, fastmath=True)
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
           tolerance: float = 1e-5, init: np.ndarray | None = None,
           cancelled: Callable[[], bool] | None = None) -> Embedding:
    """
    Embed a symmetric distance matrix into R^dim by weighted SMACOF.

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
    cancelled:
        Polled before each Guttman transform; when it returns True,
        :class:`PrecomputeCancelled` is raised.

    Raises
    ------
    ValueError
        For a non-square matrix, NaN, infinite or negative distances.

    """
    dist = _check_input(dist, dim)
    n = len(dist)
    x = (classical_mds(dist, dim, cancelled=cancelled) if init is None
         else np.array(init, dtype=float))
    if n <= 1:
        return Embedding(coords=x, stress=0.0, iterations=0)
    if weight_exponent > 0:
        with np.errstate(divide='ignore'):
            w = np.where(dist > COINCIDENT * dist.max(), dist, np.inf) ** -weight_exponent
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
    x = np.ascontiguousarray(x.T)
    it = 0
    _poll(cancelled, 'SMACOF embedding')
    # Each step returns B(X)X and the stress of the X it was given.
    bx, stress = _guttman_step(x, dist, w, weighted)
    for it in range(1, max_iter + 1):
        _poll(cancelled, 'SMACOF embedding')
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


def embed(dist: np.ndarray, dim: int, *, method: str = 'sgd', weight_exponent: float = 0.0,
          max_iter: int = 300, tolerance: float = 1e-5, seed: int = 0,
          cancelled: Callable[[], bool] | None = None,
          anneal_budget: float = SGD_ANNEAL_BUDGET) -> Embedding:
    """
    Embed a distance matrix with :func:`sgd_stress` (``'sgd'``) or :func:`smacof`.

    ``max_iter`` counts SGD epochs or Guttman transforms; ``seed`` only affects SGD. See the two
    functions for the parameters.
    """
    if method == 'sgd':
        return sgd_stress(dist, dim, weight_exponent=weight_exponent, max_iter=max_iter,
                          tolerance=tolerance, seed=seed, cancelled=cancelled,
                          anneal_budget=anneal_budget)
    if method == 'smacof':
        return smacof(dist, dim, weight_exponent=weight_exponent, max_iter=max_iter,
                      tolerance=tolerance, cancelled=cancelled)
    raise ValueError(f'method must be one of {", ".join(MDS_METHODS)}, got {method!r}')
