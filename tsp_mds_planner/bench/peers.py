"""Peer solvers of the benchmark on the exact geodesic goal matrix: LKH-3 and OR-Tools."""

from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np

from .results import PeerResult
from ..ordering.tours import tour_length
from ..planner import TourPlanner

__all__ = ['COORDINATE_SCALE', 'INTEGER_SCALE', 'LKH_POINT_PARAMETERS', 'guided_local_search',
           'ortools_limit',
           'run_peer', 'solve_lkh', 'solve_lkh_points', 'solve_ortools']

#: Both solvers take integer costs: the largest finite goal distance becomes this integer, which
#: keeps five significant digits of every leg while sums stay far from integer overflow.
INTEGER_SCALE = 1.0e5
#: LKH-3's EUC_2D distances are rounded to integers: coordinates in metres are scaled by this
#: (millimetres), so the rounding is far below the legs of a tour.
COORDINATE_SCALE = 1000.0
#: LKH-3 parameters of :func:`solve_lkh_points` besides RUNS / MAX_TRIALS / SEED: POPMUSIC
#: candidate sets, because the default alpha-nearness candidates need a subgradient ascent that
#: is quadratic in the number of points, and a short initial ascent period (the default n / 2
#: took 131 s instead of 54 s for the same tour on 10,000 random points in a square).
LKH_POINT_PARAMETERS = {'CANDIDATE_SET_TYPE': 'POPMUSIC', 'INITIAL_PERIOD': 100}
#: Below this many points every order is optimal (one cycle up to direction).
_TRIVIAL = 3


def _integer_matrix(dist: np.ndarray) -> np.ndarray:
    """
    ``dist`` scaled to integers for the native solvers, which get only a finite square matrix.

    Raises
    ------
    ValueError
        If ``dist`` is not square or has a negative, NaN or infinite entry (an unreachable
        pair): neither solver can represent it.

    """
    dist = np.asarray(dist, dtype=float)
    if dist.ndim != 2 or dist.shape[0] != dist.shape[1]:
        raise ValueError(f'distance matrix must be square, got shape {dist.shape}')
    if not np.all(np.isfinite(dist)) or np.any(dist < 0):
        raise ValueError('distance matrix has negative or non-finite entries '
                         '(goals in different free-space components?)')
    top = float(dist.max()) if dist.size else 0.0
    return np.round(dist * (INTEGER_SCALE / max(top, 1e-12))).astype(np.int64)


def _rotate(order: Sequence[int]) -> list[int]:
    """Return the cyclic order started at point 0 (without a repeated closing point)."""
    order = [int(i) for i in order]
    if len(order) > 1 and order[0] == order[-1]:
        order = order[:-1]
    k = order.index(0)
    return order[k:] + order[:k]


def solve_lkh(dist: np.ndarray, runs: int) -> list[int]:
    """Tour through all points of ``dist`` by LKH-3 (``elkai``) with ``runs`` runs, from 0."""
    import elkai

    ints = _integer_matrix(dist)
    n = len(ints)
    if n <= _TRIVIAL:
        return list(range(n))
    return _rotate(elkai.DistanceMatrix(ints.tolist()).solve_tsp(runs=max(1, int(runs))))


def solve_lkh_points(points: np.ndarray, runs: int, max_trials: int, seed: int = 1) -> list[int]:
    """
    Tour through 2-D ``points`` (Euclidean) by LKH-3 with bounded runs and trials, from 0.

    The coordinates go to LKH-3 as a TSPLIB ``EUC_2D`` problem scaled by
    :data:`COORDINATE_SCALE`, so no n x n matrix is built. elkai's public ``Coordinates2D``
    sets only RUNS (and MAX_TRIALS defaults to n, minutes per trial batch at 10,000 points), so
    the problem and the parameters (:data:`LKH_POINT_PARAMETERS`) are handed to elkai's solver
    entry point directly.
    """
    from elkai import _elkai

    pts = np.round(np.asarray(points, dtype=float) * COORDINATE_SCALE).astype(np.int64)
    n = len(pts)
    if n <= _TRIVIAL:
        return list(range(n))
    settings = {'RUNS': max(1, int(runs)), 'MAX_TRIALS': max(1, int(max_trials)),
                'SEED': int(seed), **LKH_POINT_PARAMETERS}
    params = ''.join(f'{k} = {v}\n' for k, v in settings.items()) + 'PROBLEM_FILE = :stdin:\n'
    problem = (f'TYPE : TSP\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n'
               + ''.join(f'{i + 1} {x} {y}\n' for i, (x, y) in enumerate(pts.tolist())))
    return _rotate([i - 1 for i in _elkai.solve_problem(params, problem)])


def guided_local_search(seconds: float):
    """
    Return OR-Tools routing search parameters: cheapest arc, then guided local search.

    The same set-up for the single-robot and the fleet peer, stopped after ``seconds``.
    """
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    search = pywrapcp.DefaultRoutingSearchParameters()
    search.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    search.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    search.time_limit.FromMilliseconds(max(1, int(round(seconds * 1000))))
    return search


def solve_ortools(dist: np.ndarray, seconds: float) -> list[int]:
    """Tour by OR-Tools routing: path-cheapest-arc start, guided local search for ``seconds``."""
    from ortools.constraint_solver import pywrapcp

    ints = _integer_matrix(dist)
    n = len(ints)
    if n <= _TRIVIAL:
        return list(range(n))
    rows = ints.tolist()
    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)

    def cost(i: int, j: int) -> int:
        return rows[manager.IndexToNode(i)][manager.IndexToNode(j)]

    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitCallback(cost))
    solution = routing.SolveWithParameters(guided_local_search(seconds))
    if solution is None:
        raise RuntimeError('OR-Tools found no tour')
    order, index = [], routing.Start(0)
    while not routing.IsEnd(index):
        order.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return order


def ortools_limit(n: int, base: float) -> float:
    """OR-Tools time limit for ``n`` goals: ``base`` x max(1, n / 100) seconds."""
    return base * max(1.0, n / 100.0)


def run_peer(planner: TourPlanner, goals: np.ndarray,
             solve: Callable[[np.ndarray], list[int]]) -> tuple[PeerResult, np.ndarray]:
    """
    Time a peer as a request: goal matrix, ordering, and the collision-free path.

    Returns
    -------
    PeerResult
        Length and timings (``runs`` / ``time_limit`` / ``pd`` left for the caller).
    ndarray
        The exact goal matrix, for the reference.

    """
    t0 = time.perf_counter()
    ps = planner.metric.point_set(goals)
    dist = planner.metric.distance_matrix(ps)
    t1 = time.perf_counter()
    order = solve(dist)
    t2 = time.perf_counter()
    planner.metric.tour_path(ps, order)
    t3 = time.perf_counter()
    return PeerResult(length=tour_length(dist, order), seconds=t3 - t0, matrix_seconds=t1 - t0,
                      solve_seconds=t2 - t1, order=[int(i) for i in order]), dist
