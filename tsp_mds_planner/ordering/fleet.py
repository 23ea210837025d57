"""
Several robots' tours in one part of the free space: the initial split, the search, the lengths.

:meth:`~tsp_mds_planner.planner.TourPlanner.plan_fleet` validates a request, cuts it into the
free-space components its robots stand in, and for each component with two or more robots and
some goals builds :class:`FleetCities`, splits the goals into routes (:func:`initial_routes`),
refines them (:func:`refine_fleet`) and evaluates each route exactly (:func:`evaluate_fleet`).
A component with one robot is planned as one tour (:mod:`.refinement`), as ``plan()`` would.

The split (``split``):

- ``'som'`` (the default): a SOM with one ring per robot in the embedding, each ring anchored
  at its robot's lifted start (and fixed end), the rings competing for the goals
  (:func:`~.som.som_rings`; for min-max a longer ring's neurons count as farther);
- ``'kmeans'``: cluster-first, k-means of the goals in the plane, the clusters matched to the
  robots by distance from their starts, then the one-robot SOM tour of each cluster;
- ``'random'``: each goal to a random robot, in a random order.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import time
from typing import Callable, NamedTuple, Sequence
import warnings

import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from .fleet_search import improve_fleet, route_objective
from .local_search import nearest_neighbours
from .refinement import (evaluate_tour, goal_matrix, point_set, Refined, SearchBudget,
                         som_tour, TourCities)
from .som import som_rings
from .sparse_metric import sparse_metric, sparse_neighbours
from .tour_ends import cut_ring
from ..metric.geodesic import GeodesicMetric, PointSet
from ..params import SolverParams

__all__ = ['DEFAULT_SPLITS', 'FLEET_KICKS_PER_GOAL', 'FleetCities', 'FleetRefined', 'SPLITS',
           'evaluate_fleet', 'fleet_kicks', 'initial_routes', 'refine_fleet']

#: The initial splits of :func:`initial_routes`.
SPLITS = ('som', 'kmeans', 'random')
#: The default splits of each objective: the search runs from each (same budget, same
#: distances) and keeps the best. Min-sum's optima are far apart (PyVRP often lets one robot
#: take most goals where the k-ring SOM's routes stay clustered), and neither start is better on
#: every instance: on the 64 benchmark instances against PyVRP 30 s, random alone is worst
#: +1.82 %, the k-ring SOM alone +2.83 %, the better of the two +0.95 % (mean -3.0 %).
DEFAULT_SPLITS = {'minmax': ('som',), 'minsum': ('random', 'som')}
#: Kicks per goal of the automatic budget (``refine_kicks: -1``) of a fleet. A fleet's kick
#: moves goals between routes as well as within one, and costs several times a one-robot kick.
FLEET_KICKS_PER_GOAL = 4
#: Bounds of the automatic budget. A kick's cost grows with the routes' length while its gain
#: shrinks with the number of goals (h2, 2000 goals, min-max: 1000 / 2000 / 3000 / 6000 kicks gave
#: makespans 685 / 696 / 691 / 692 with 3 robots and 302 / 290 / 288 / 289 with 8), so the
#: budget stops growing at 500 goals.
FLEET_MIN_KICKS, FLEET_MAX_KICKS = 1000, 2000


def fleet_kicks(n: int) -> int:
    """Return the automatic kick budget of a fleet with ``n`` goals."""
    return int(min(FLEET_MAX_KICKS, max(FLEET_MIN_KICKS, FLEET_KICKS_PER_GOAL * n)))


class FleetCities(NamedTuple):
    """One component's goals and robots as the fleet orderings see them."""

    points: np.ndarray   # (c, 2): the goals, then every robot's start, then the fixed ends
    lifted: np.ndarray   # (c, m): the same in R^m
    goals: int           # the first ``goals`` cities are goals
    starts: np.ndarray   # (k,) each robot's start city
    tails: np.ndarray    # (k,) where each route ends: its start, its end city, -1 (open)
    end_modes: tuple[str, ...]

    @property
    def robots(self) -> int:
        """Return the number of robots."""
        return len(self.starts)

    def robot_cities(self, r: int) -> TourCities:
        """Robot r's route as one tour's cities (for its exact evaluation)."""
        tail = int(self.tails[r])
        mode = self.end_modes[r]
        return TourCities(points=self.points, lifted=self.lifted, goals=self.goals,
                          first=int(self.starts[r]), last=tail if mode == 'fixed' else -1,
                          end_mode=mode)


def _leg(lifted: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    return lambda a, b: np.linalg.norm(lifted[a] - lifted[b], axis=-1)


def _route(cyclic: np.ndarray, cities: FleetCities, r: int) -> np.ndarray:
    """
    Robot r's route (its start, then its goals) read off a cyclic order of its cities.

    The cyclic order holds its start, its goals (and its fixed end); it is rotated to the start if
    closed, else cut where best.
    """
    start = int(cities.starts[r])
    if cities.end_modes[r] == 'closed':
        return np.roll(cyclic, -int(np.flatnonzero(cyclic == start)[0]))
    last = int(cities.tails[r]) if cities.end_modes[r] == 'fixed' else -1
    path = cut_ring(cyclic, start, last, _leg(cities.lifted))
    return path[:-1] if last >= 0 else path


def initial_routes(split: str, cities: FleetCities, params: SolverParams, objective: str, *,
                   cancelled: Callable[[], bool] | None = None,
                   progress: Callable[[float], None] | None = None
                   ) -> tuple[list[np.ndarray], int]:
    """
    Every robot's first route (its start city, then its goals) by ``split``.

    See the module docstring; returns ``(routes, som_epochs)``.
    """
    n, k = cities.goals, cities.robots
    rng = np.random.default_rng(params.seed)
    if split == 'random':
        owner = rng.integers(0, k, n)
        order = rng.permutation(n)
        return [np.concatenate([[cities.starts[r]], order[owner[order] == r]]).astype(np.int64)
                for r in range(k)], 0
    if split == 'kmeans':
        return _cluster_first(cities, params, rng, cancelled=cancelled), 0
    if split != 'som':
        raise ValueError(f'split must be one of {", ".join(SPLITS)}, got {split!r}')
    # Anchors: every robot's start, then the fixed ends, each presented to its own ring.
    fixed = [r for r in range(k) if cities.end_modes[r] == 'fixed']
    anchor_city = np.concatenate([cities.starts, cities.tails[fixed]]).astype(np.int64)
    anchor_ring = np.concatenate([np.arange(k), fixed]).astype(np.int64)
    ring, position, anchor_position, epochs = som_rings(
        cities.lifted[:n], cities.lifted[anchor_city], anchor_ring, k,
        balanced=objective == 'minmax', seed=params.seed,
        neurons_per_goal=params.som_neurons_per_goal, learning_rate=params.som_learning_rate,
        gain_decay=params.som_gain_decay, max_epochs=params.som_max_epochs,
        cancelled=cancelled, progress=progress)
    routes = []
    for r in range(k):
        mine = np.flatnonzero(ring == r)
        members = np.concatenate([mine, anchor_city[anchor_ring == r]])
        where = np.concatenate([position[mine], anchor_position[anchor_ring == r]])
        routes.append(_route(members[np.argsort(where, kind='stable')], cities, r))
    return routes, epochs


def _cluster_first(cities: FleetCities, params: SolverParams, rng: np.random.Generator, *,
                   cancelled: Callable[[], bool] | None) -> list[np.ndarray]:
    """
    k-means of the goals in the plane, then each robot's one-robot SOM tour of its cluster.

    Each cluster goes to the robot whose start is nearest its centre (a matching).
    """
    n, k = cities.goals, cities.robots
    xy = cities.points[:n]
    if n <= k:
        labels = np.arange(n)
        centres = xy
    else:
        with warnings.catch_warnings():  # an empty cluster is fine: a robot gets no goals
            warnings.simplefilter('ignore', UserWarning)
            centres, labels = kmeans2(xy, k, minit='++', rng=rng)
    starts_xy = cities.points[cities.starts]
    robot_of, cluster = linear_sum_assignment(cdist(starts_xy, centres[:k]))
    owner = np.full(k, -1, dtype=np.int64)
    owner[cluster] = robot_of
    routes = []
    for r in range(k):
        goals = np.flatnonzero(owner[labels] == r)
        tail = int(cities.tails[r])
        extra = [cities.starts[r]] + ([tail] if cities.end_modes[r] == 'fixed' else [])
        members = np.concatenate([goals, extra]).astype(np.int64)
        sub = TourCities(points=cities.points[members], lifted=cities.lifted[members],
                         goals=len(goals), first=len(goals),
                         last=len(members) - 1 if len(extra) == 2 else -1,
                         end_mode=cities.end_modes[r])
        order, _ = som_tour(sub, params, cancelled=cancelled)
        route = members[order]
        routes.append(route[:-1] if sub.last >= 0 else route)
    return routes


@dataclass
class FleetRefined:
    """A fleet refinement's routes and what the evaluation can reuse of its distances."""

    routes: list[np.ndarray]
    goal_dist: np.ndarray | None = None   # the exact matrix of the cities (geodesic)
    point_set: PointSet | None = None     # the cities' point set (geodesic, sparse)
    timings: dict = field(default_factory=dict)


def refine_fleet(refine: str, metric: GeodesicMetric, cities: FleetCities,
                 routes: list[np.ndarray], budget: SearchBudget, objective: str, *,
                 alternatives: Sequence[list[np.ndarray]] = ()) -> FleetRefined:
    """
    Refine the routes with the fleet search (resolved ``refine``).

    ``none`` keeps them, ``embedding`` runs the local search on the distances in R^m, ``geodesic``
    the iterated local search on the exact matrix of the cities, ``sparse`` the same on memoized
    exact geodesics without a matrix. ``alternatives``: further starting routes, each searched
    with the same budget on the same distances (``geodesic`` and ``sparse``); the best result
    under the objective is kept (the first on a tie).
    """
    if refine == 'none':
        return FleetRefined(routes)
    search = {'objective': objective, 'cancelled': budget.cancelled}
    if refine == 'embedding':
        dist = cdist(cities.lifted, cities.lifted)
        return FleetRefined(improve_fleet(routes, cities.tails,
                                          nearest_neighbours(dist, budget.neighbours), dist,
                                          cities.goals, seed=budget.seed, **search))
    t0 = time.perf_counter()
    search.update(kicks=budget.kicks, seed=budget.seed, deadline=budget.deadline,
                  progress=budget.search_progress)
    if refine == 'geodesic':
        ps, dist = goal_matrix(metric, cities.points, budget)
        timings = {'goal_distances': time.perf_counter() - t0}
        neighbours = nearest_neighbours(dist, budget.neighbours)
        out = _best_search([routes, *alternatives], cities, neighbours, dist, objective, search)
        return FleetRefined(out, goal_dist=dist, point_set=ps, timings=timings)
    ps = point_set(metric, cities.points, budget.cancelled, budget.distances_progress)
    sm = sparse_metric(metric, ps, neighbours=budget.neighbours)
    neighbours = sparse_neighbours(sm, cities.lifted, budget.neighbours,
                                   cancelled=budget.cancelled)
    timings = {'goal_distances': time.perf_counter() - t0}
    out = _best_search([routes, *alternatives], cities, neighbours, sm, objective, search)
    return FleetRefined(out, point_set=ps, timings=timings)


def _best_search(starts: Sequence[list[np.ndarray]], cities: FleetCities,
                 neighbours: np.ndarray, dist, objective: str,
                 search: dict) -> list[np.ndarray]:
    """Run the fleet search from each start; return the best routes under the objective."""
    best, best_key = None, None
    for routes in starts:
        out = improve_fleet(routes, cities.tails, neighbours, dist, cities.goals, **search)
        worst, total = route_objective(out, cities.tails, dist)
        key = (total,) if objective == 'minsum' else (worst, total)
        if best_key is None or key < best_key:
            best, best_key = out, key
    return best


def fleet_budget(params: SolverParams, goals: int, **kwargs) -> SearchBudget:
    """
    Return the search budget of a fleet of ``goals`` goals.

    :func:`fleet_kicks` when automatic.
    """
    budget = SearchBudget.start(params, goals, **kwargs)
    return budget if params.refine_kicks >= 0 else replace(budget, kicks=fleet_kicks(goals))


def evaluate_fleet(metric: GeodesicMetric, cities: FleetCities,
                   refined: FleetRefined) -> list[tuple[float, np.ndarray]]:
    """Exact geodesic length and collision-free path of every robot's route (to its end)."""
    out = []
    for r, route in enumerate(refined.routes):
        one = cities.robot_cities(r)
        order = np.append(route, one.last) if one.last >= 0 else np.asarray(route)
        out.append(evaluate_tour(metric, one, Refined(order.astype(np.int64),
                                                      goal_dist=refined.goal_dist,
                                                      point_set=refined.point_set)))
    return out


def route_goals(routes: Sequence[np.ndarray], goals: int) -> list[np.ndarray]:
    """Each route's goals (its cities below ``goals``) in visiting order."""
    return [np.asarray(r)[np.asarray(r) < goals] for r in routes]
