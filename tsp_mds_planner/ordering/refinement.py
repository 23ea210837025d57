"""
One robot's tour: the SOM order, one refinement per ``refine`` mode, the exact evaluation.

:meth:`~tsp_mds_planner.planner.TourPlanner.plan` validates a request into
:class:`TourCities`, orders them with :func:`som_tour`, refines the order with
:func:`refine_tour` (which runs one of :data:`REFINEMENTS`) and evaluates it with
:func:`evaluate_tour`. Every refinement optimizes the tour's own objective: closed, open or to a
fixed end (see :mod:`.tour_ends`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Callable, NamedTuple

import numpy as np
from scipy.spatial.distance import cdist

from .som import som_order
from .sparse_metric import sparse_metric, sparse_neighbours
from .tour_ends import cut_ring, improve_path, search_path
from .tours import tour_length
from ..errors import PlanCancelled, PrecomputeCancelled
from ..metric.geodesic import GeodesicMetric, PointSet
from ..params import SolverParams

__all__ = ['AUTO_MAX_KICKS', 'AUTO_MIN_KICKS', 'DISTANCES_PROGRESS_SHARE', 'KICKS_PER_GOAL',
           'REFINEMENTS', 'Refined', 'SearchBudget', 'TourCities', 'auto_kicks',
           'evaluate_tour', 'goal_matrix', 'point_set', 'refine_tour', 'som_tour']

#: Share of the ``refining`` step's progress given to the goal distances (the point set and,
#: in the geodesic mode, the goal matrix); the kicks get the rest.
DISTANCES_PROGRESS_SHARE = 0.3
#: Kicks per goal of the automatic budget (``refine_kicks: -1``), the same in the geodesic and
#: the sparse mode. (4 per goal in the sparse mode, measured on h2 with 5000 goals, gave tours
#: 0.12-0.23 % longer than the geodesic mode's in about a third of its refinement time; the
#: modes keep one budget so that switching between them at SPARSE_ABOVE_GOALS changes how
#: distances are found, not how hard the search works.)
KICKS_PER_GOAL = 10
#: Bounds of the automatic budget.
AUTO_MIN_KICKS, AUTO_MAX_KICKS = 100, 50000
#: Below this many cities every order is as good as any other: no refinement runs.
TRIVIAL_CITIES = 3

#: ``report(step, fraction, best_length)``: the planning steps' progress callback.
Report = Callable[[str, float, float], None]


def auto_kicks(n: int) -> int:
    """Return the automatic kick budget (``refine_kicks: -1``) of ``n`` goals."""
    return int(min(AUTO_MAX_KICKS, max(AUTO_MIN_KICKS, KICKS_PER_GOAL * n)))


class TourCities(NamedTuple):
    """A request's cities as the orderings see them."""

    points: np.ndarray  # (c, 2): the goals, then the start and the end where given
    lifted: np.ndarray  # (c, m): the same in R^m
    goals: int          # the first ``goals`` cities are goals
    first: int          # the city the tour starts at: the start, else goal 0
    last: int           # the fixed end's city, else -1
    end_mode: str       # 'closed', 'open' or 'fixed'


def som_tour(cities: TourCities, params: SolverParams, *,
             cancelled: Callable[[], bool] | None = None,
             progress: Callable[[float], None] | None = None) -> tuple[np.ndarray, int]:
    """
    Return the ring SOM's order of the cities from ``first`` and its epochs.

    Cut for the end mode where not closed (:func:`~.tour_ends.cut_ring` in R^m); returns ``(order,
    epochs)``.
    """
    lifted = cities.lifted
    order, epochs = som_order(lifted, seed=params.seed,
                              neurons_per_goal=params.som_neurons_per_goal,
                              learning_rate=params.som_learning_rate,
                              gain_decay=params.som_gain_decay,
                              max_epochs=params.som_max_epochs, cancelled=cancelled,
                              progress=progress)
    if cities.end_mode == 'closed':
        return np.roll(order, -int(np.flatnonzero(order == cities.first)[0])), epochs
    return cut_ring(order, cities.first, cities.last, lambda a, b: np.linalg.norm(
        lifted[a] - lifted[b], axis=-1)), epochs


@dataclass(frozen=True)
class SearchBudget:
    """How hard a refinement searches, counted from its start, and where it reports."""

    neighbours: int
    kicks: int
    seed: int
    deadline: float | None
    cancelled: Callable[[], bool] | None = None
    report: Report | None = None

    @classmethod
    def start(cls, params: SolverParams, goals: int, *,
              cancelled: Callable[[], bool] | None = None,
              report: Report | None = None) -> SearchBudget:
        """
        Return the budget of ``params`` for ``goals`` goals; ``refine_time_limit`` counts from now.

        The goal distances included.
        """
        deadline = (time.perf_counter() + params.refine_time_limit
                    if params.refine_time_limit > 0 else None)
        kicks = params.refine_kicks if params.refine_kicks >= 0 else auto_kicks(goals)
        return cls(neighbours=params.geodesic_neighbours, kicks=kicks, seed=params.seed,
                   deadline=deadline, cancelled=cancelled, report=report)

    def distances_progress(self, fraction: float) -> None:
        """``refining`` progress while the goal distances are computed (their share)."""
        if self.report is not None:
            self.report('refining', DISTANCES_PROGRESS_SHARE * fraction, float('nan'))

    def search_progress(self, fraction: float, best: float) -> None:
        """``refining`` progress of the kicks (the rest) with the best length so far."""
        if self.report is not None:
            self.report('refining', DISTANCES_PROGRESS_SHARE
                        + (1 - DISTANCES_PROGRESS_SHARE) * fraction, best)

    def search(self) -> dict:
        """Return the keyword arguments of the iterated local search under this budget."""
        return {'kicks': self.kicks, 'seed': self.seed, 'deadline': self.deadline,
                'cancelled': self.cancelled, 'progress': self.search_progress}


@dataclass
class Refined:
    """A refinement's order and what the evaluation can reuse of its distances."""

    order: np.ndarray
    goal_dist: np.ndarray | None = None   # the exact matrix of the cities (geodesic)
    point_set: PointSet | None = None     # the cities' point set (geodesic, sparse)
    timings: dict = field(default_factory=dict)


def point_set(metric: GeodesicMetric, points: np.ndarray, cancelled: Callable[[], bool] | None,
              progress: Callable[[float], None] | None = None) -> PointSet:
    """``metric.point_set`` of the points, raising PlanCancelled when cancelled."""
    try:
        return metric.point_set(points, cancelled=cancelled, progress=progress)
    except PrecomputeCancelled:
        raise PlanCancelled('refinement cancelled') from None


def goal_matrix(metric: GeodesicMetric, points: np.ndarray,
                budget: SearchBudget) -> tuple[PointSet, np.ndarray]:
    """
    Return the point set and the exact geodesic matrix of ``points``.

    Both report to ``budget``'s distance progress (half each) and raise PlanCancelled when
    cancelled; the geodesic refinement of a tour and of a fleet share it.
    """
    ps = point_set(metric, points, budget.cancelled, lambda f: budget.distances_progress(0.5 * f))
    try:
        dist = metric.distance_matrix(
            ps, cancelled=budget.cancelled,
            progress=lambda f: budget.distances_progress(0.5 + 0.5 * f))
    except PrecomputeCancelled:
        raise PlanCancelled('refinement cancelled') from None
    return ps, dist


def refine_none(metric: GeodesicMetric, cities: TourCities, order: np.ndarray,
                budget: SearchBudget) -> Refined:
    """``none``: the SOM's order as it is (the paper's method)."""
    return Refined(order)


def refine_embedding(metric: GeodesicMetric, cities: TourCities, order: np.ndarray,
                     budget: SearchBudget) -> Refined:
    """``embedding``: 2-opt + Or-opt on the distances between the lifted cities."""
    emb_dist = cdist(cities.lifted, cities.lifted)
    return Refined(improve_path(order, emb_dist, cities.first, cities.last, cities.end_mode,
                                budget.neighbours, seed=budget.seed,
                                cancelled=budget.cancelled))


def refine_geodesic(metric: GeodesicMetric, cities: TourCities, order: np.ndarray,
                    budget: SearchBudget) -> Refined:
    """
    ``geodesic``: the embedding refinement, then the iterated local search on the goal matrix.

    The exact goal matrix is cheaper than evaluating pairs lazily in the search (see
    ``local_search``), and it also gives exact candidate neighbours.
    """
    # At most two n x n matrices alive (see MATRIX_MAX_GOALS): the embedding one is gone.
    order = refine_embedding(metric, cities, order, budget).order
    t0 = time.perf_counter()
    ps, goal_dist = goal_matrix(metric, cities.points, budget)
    timings = {'goal_distances': time.perf_counter() - t0}
    order = improve_path(order, goal_dist, cities.first, cities.last, cities.end_mode,
                         budget.neighbours, **budget.search())
    return Refined(order, goal_dist=goal_dist, point_set=ps, timings=timings)


def refine_sparse(metric: GeodesicMetric, cities: TourCities, order: np.ndarray,
                  budget: SearchBudget) -> Refined:
    """
    ``sparse``: the iterated local search without an n x n matrix.

    On exact geodesics of the pairs the search asks for, memoized.
    """
    t0 = time.perf_counter()
    ps = point_set(metric, cities.points, budget.cancelled, budget.distances_progress)
    sm = sparse_metric(metric, ps, first=cities.first, last=cities.last,
                       end_mode=cities.end_mode, neighbours=budget.neighbours)
    neighbours = sparse_neighbours(sm, cities.lifted, budget.neighbours,
                                   cancelled=budget.cancelled)
    timings = {'goal_distances': time.perf_counter() - t0}
    order = search_path(order, neighbours, sm, cities.last, cities.end_mode, **budget.search())
    return Refined(order, point_set=ps, timings=timings)


#: The refinement of each resolved ``refine`` mode (``auto`` is resolved before).
REFINEMENTS: dict[str, Callable[[GeodesicMetric, TourCities, np.ndarray, SearchBudget],
                                Refined]] = {
    'none': refine_none, 'embedding': refine_embedding, 'geodesic': refine_geodesic,
    'sparse': refine_sparse}


def refine_tour(refine: str, metric: GeodesicMetric, cities: TourCities, order: np.ndarray,
                params: SolverParams, *, cancelled: Callable[[], bool] | None = None,
                report: Report | None = None) -> Refined:
    """
    Run the refinement ``refine`` (resolved) on the SOM's ``order``.

    Its ``timings`` hold ``goal_distances`` (where computed) and ``refinement`` (the rest).
    """
    t0 = time.perf_counter()
    budget = SearchBudget.start(params, cities.goals, cancelled=cancelled, report=report)
    if len(cities.points) <= TRIVIAL_CITIES:
        refine = 'none'
    refined = REFINEMENTS[refine](metric, cities, order, budget)
    refined.timings['refinement'] = (time.perf_counter() - t0
                                     - refined.timings.get('goal_distances', 0.0))
    return refined


def evaluate_tour(metric: GeodesicMetric, cities: TourCities,
                  refined: Refined) -> tuple[float, np.ndarray]:
    """
    Exact geodesic length and collision-free path of the refined order.

    Reusing its goal matrix or point set where it has one.
    """
    order = refined.order
    closed = cities.end_mode == 'closed'
    if refined.goal_dist is not None:
        dist = refined.goal_dist
        length = (tour_length(dist, order) if closed
                  else float(dist[order[:-1], order[1:]].sum()))
        return length, metric.tour_path(refined.point_set, order, closed=closed)
    if refined.point_set is not None:
        legs, path = metric.tour(refined.point_set, order, closed=closed)
    else:
        legs, path = metric.closed_tour(cities.points, order, closed=closed)
    return float(legs.sum()), path
