"""
The planner facade: per-map precompute and per-request tour planning.

:meth:`TourPlanner.precompute` does the expensive part once per map (geodesic metric, vertex
distance matrix, SMACOF embedding per free-space component, CDT); :meth:`TourPlanner.plan`
answers a request: lift the goals, order them with the ring SOM, refine, and evaluate the tour
(closed, open or to a fixed end) with exact geodesics.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import logging
import time
from typing import Callable, Mapping, NamedTuple, Sequence

import numpy as np

from .chunked import worker_threads
from .embedding import Embedding
from .errors import (InvalidArraysError, InvalidGoalsError, InvalidMapError,
                     InvalidParameterError, PrecomputeCancelled, UnreachableGoalError)
from .geometry.polygon_map import CheckedGoals, PolygonMap
from .map_embedding import embed_components, vertex_distances
from .metric.geodesic import GeodesicMetric
from .ordering.fleet import (DEFAULT_SPLITS as FLEET_DEFAULT_SPLITS, evaluate_fleet,
                             fleet_budget, FleetCities, FleetRefined, initial_routes,
                             refine_fleet, SPLITS as FLEET_SPLITS)
from .ordering.refinement import (evaluate_tour, refine_tour, som_tour, TourCities,
                                  TRIVIAL_CITIES)
from .params import MapParams, MATRIX_MAX_GOALS, refine_method, SolverParams
from .precompute_memory import check_precompute_memory
from .triangulation import Triangulation

_LOG = logging.getLogger(__name__)

#: Precompute stages in order, as reported to ``progress`` callbacks.
STAGES = ('CDT', 'visibility graph', 'shortest paths', 'vertex distances', 'MDS')
#: Planning steps in order, as reported to ``plan``'s ``progress`` callback.
PLAN_STEPS = ('ordering', 'refining', 'evaluating')

#: ``progress(step, fraction, best_length)`` of :meth:`TourPlanner.plan`.
PlanProgress = Callable[[str, float, float], None]


def build_map(boundary, obstacles=(), params: MapParams = MapParams(), *,
              frame_id: str = 'map', cancelled: Callable[[], bool] | None = None) -> PolygonMap:
    """
    Build the :class:`PolygonMap` of the rings with every geometric map parameter applied.

    This is the one place that turns :class:`MapParams` into ``PolygonMap.from_rings``
    arguments; :meth:`TourPlanner.precompute` refuses a map built with other values.
    """
    return PolygonMap.from_rings(boundary, obstacles, robot_radius=params.robot_radius,
                                 max_map_vertices=params.max_map_vertices,
                                 min_component_area=params.min_component_area,
                                 frame_id=frame_id, cancelled=cancelled)


@dataclass(frozen=True, eq=False)
class Tour:
    """
    A planned tour: closed (back to its start), open or with a fixed end.

    Attributes
    ----------
    order:
        Indices into the request's goals in visiting order, each planned goal once; without a
        ``start`` it begins with goal 0, the start.
    goals:
        (n, 2) goal positions as used (snapped where ``snap_tolerance`` moved them).
    skipped:
        Indices of the goals left out because they are outside the free space or not
        reachable from the start (``unreachable_goals: skip``); empty otherwise.
    length:
        Exact geodesic length of what is driven: back to the start for ``'closed'``, up to the
        last goal for ``'open'``, up to ``end`` for ``'fixed'``.
    path:
        (k, 2) collision-free polyline from the start (``start`` or goal 0) through the goals
        in ``order`` with the intermediate vertices, ending at the start, the last goal or
        ``end``.
    timings:
        Seconds per planning step: ``lifting``, ``som``, ``goal_distances`` (geodesic mode:
        the exact goal matrix; sparse mode: the goals' distances to the reflex vertices and
        the candidate neighbours), ``refinement`` and ``evaluation`` (exact length and path).
    end_mode:
        ``'closed'``, ``'open'`` or ``'fixed'``.
    start, end:
        (2,) start and end points as used (snapped), or None where not given.
    refine:
        The refinement that ran (``refine='auto'`` resolved to ``geodesic`` or ``sparse``).

    """

    order: np.ndarray
    goals: np.ndarray
    length: float
    path: np.ndarray
    timings: dict = field(default_factory=dict)
    som_epochs: int = 0
    skipped: tuple[int, ...] = ()
    end_mode: str = 'closed'
    start: np.ndarray | None = None
    end: np.ndarray | None = None
    refine: str = 'none'

    @property
    def plan_seconds(self) -> float:
        """Total planning time of the request."""
        return float(sum(self.timings.values()))


#: Most robots one :meth:`TourPlanner.plan_fleet` request may have unless the caller says
#: otherwise (the node's future ``max_robots``).
MAX_ROBOTS = 64
#: Objectives of :meth:`TourPlanner.plan_fleet`: the longest tour, or the sum of the tours.
OBJECTIVES = ('minmax', 'minsum')


@dataclass(frozen=True, eq=False)
class RobotTour:
    """
    One robot's tour of a :class:`FleetTour`.

    Attributes
    ----------
    order:
        Indices into the request's goals in visiting order (possibly none).
    length:
        Exact geodesic length of what this robot drives (back to its start, to its last goal,
        or to its end).
    path:
        (p, 2) collision-free polyline from its start through its goals to where it ends.
    end_mode, start, end:
        How the tour ends; the start and (``'fixed'``) end as used (snapped), else None.

    """

    order: np.ndarray
    length: float
    path: np.ndarray
    end_mode: str
    start: np.ndarray
    end: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class FleetTour:
    """
    The tours of k robots that together visit every planned goal once.

    Attributes
    ----------
    tours:
        One :class:`RobotTour` per robot, in the order of the request's starts.
    goals:
        (n, 2) goal positions as used (snapped where ``snap_tolerance`` moved them).
    skipped:
        Indices of the goals no robot can reach (``unreachable_goals: skip``); empty otherwise.
    objective:
        ``'minmax'`` or ``'minsum'``.
    refine:
        The refinement that ran (``auto`` resolved).
    timings:
        Seconds per planning step, as :attr:`Tour.timings` (summed over the free-space parts).
    som_epochs:
        SOM epochs (the largest over the parts).

    """

    tours: tuple[RobotTour, ...]
    goals: np.ndarray
    skipped: tuple[int, ...] = ()
    objective: str = 'minmax'
    refine: str = 'none'
    timings: dict = field(default_factory=dict)
    som_epochs: int = 0

    @property
    def makespan(self) -> float:
        """Return the longest robot's tour length."""
        return max((t.length for t in self.tours), default=0.0)

    @property
    def total_length(self) -> float:
        """Return the sum of the robots' tour lengths."""
        return float(sum(t.length for t in self.tours))

    @property
    def plan_seconds(self) -> float:
        """Total planning time of the request."""
        return float(sum(self.timings.values()))


@dataclass(eq=False)
class TourPlanner:
    """
    A map's precomputed geodesic metric, embedding and triangulation.

    Build with :meth:`precompute`; then call :meth:`plan` for each goal set.
    """

    map: PolygonMap  # noqa: A003 (public API: ``planner.map``)
    params: MapParams
    metric: GeodesicMetric
    triangulation: Triangulation
    vertex_coords: np.ndarray
    embeddings: tuple[Embedding, ...]
    timings: dict

    @classmethod
    def from_rings(cls, boundary, obstacles=(), params: MapParams = MapParams(), *,
                   frame_id: str = 'map',
                   progress: Callable[[str, float, dict], None] | None = None,
                   cancelled: Callable[[], bool] | None = None) -> 'TourPlanner':
        """Build the map from its rings with ``params`` (:func:`build_map`) and precompute it."""
        pmap = build_map(boundary, obstacles, params, frame_id=frame_id, cancelled=cancelled)
        return cls.precompute(pmap, params, progress=progress, cancelled=cancelled)

    @classmethod
    def precompute(cls, pmap: PolygonMap, params: MapParams = MapParams(), *,
                   progress: Callable[[str, float, dict], None] | None = None,
                   cancelled: Callable[[], bool] | None = None) -> 'TourPlanner':
        """
        Run the per-map precompute.

        ``pmap`` must have been built with ``params``' geometric parameters (use
        :func:`build_map` or :meth:`from_rings`): a different ``robot_radius`` raises
        :class:`InvalidParameterError`, a map over ``max_map_vertices`` :class:`InvalidMapError`.
        ``progress(stage, seconds, info)`` is called after each stage of :data:`STAGES`;
        ``cancelled()`` is polled between and inside stages and raises
        :class:`PrecomputeCancelled`.
        """
        check_map_params(pmap, params)
        timings: dict[str, float] = {}

        def report(stage, seconds, info):
            timings[stage.replace(' ', '_')] = seconds
            _LOG.debug('%s: %.3f s %s', stage, seconds, info)
            if progress is not None:
                progress(stage, seconds, info)
            if cancelled is not None and cancelled():
                raise PrecomputeCancelled(f'precompute cancelled after {stage}')

        def done(stage, t0, **info):
            report(stage, time.perf_counter() - t0, info)

        threads = worker_threads()
        t0 = time.perf_counter()
        tri = Triangulation.build(pmap, max_area=params.cdt_max_area,
                                  min_angle=params.cdt_min_angle)
        done('CDT', t0, triangles=len(tri.triangles), steiner_points=len(tri.steiner_points))
        reflex = {'reflex_vertices': int(np.count_nonzero(pmap.is_reflex))}
        metric = GeodesicMetric.build(pmap, triangulation=tri, cancelled=cancelled,
                                      threads=threads,
                                      stage_done=lambda stage, s: report(stage, s, reflex))

        t0 = time.perf_counter()
        distances = vertex_distances(metric, tri, params, cancelled=cancelled, threads=threads)
        done('vertex distances', t0, vertices=len(tri.vertices))

        t0 = time.perf_counter()
        coords, embeddings = embed_components(distances, len(tri.vertices), params,
                                              cancelled=cancelled)
        del distances
        done('MDS', t0, stress=_mean_stress(embeddings, pmap),
             iterations=max(e.iterations for e in embeddings))
        return cls(map=pmap, params=params, metric=metric, triangulation=tri,
                   vertex_coords=coords, embeddings=embeddings, timings=timings)

    # --------------------------------------------------------------------- save and load
    def to_arrays(self) -> dict[str, np.ndarray]:
        """
        Return the precompute as plain numeric arrays (``np.savez``-able without pickle).

        Each part saves itself under its own prefix (``metric.``, ``triangulation.``,
        ``embedding<c>.``); :meth:`from_arrays` restores the planner from them and the map.
        """
        out = {'vertex_coords': np.asarray(self.vertex_coords, dtype=np.float64)}
        parts = [('metric', self.metric), ('triangulation', self.triangulation),
                 *((f'embedding{c}', e) for c, e in enumerate(self.embeddings))]
        for prefix, part in parts:
            out.update({f'{prefix}.{k}': v for k, v in part.to_arrays().items()})
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], pmap: PolygonMap,
                    params: MapParams) -> 'TourPlanner':
        """
        Restore a planner saved with :meth:`to_arrays` for ``pmap`` and ``params``.

        Its ``timings`` are empty: nothing was computed.

        Every part checks its own invariants; this checks how they fit together. Raises
        :class:`~.errors.InvalidArraysError` for arrays that violate any of them.
        """
        check_map_params(pmap, params)

        def part(prefix: str) -> dict[str, np.ndarray]:
            return {k[len(prefix) + 1:]: v for k, v in arrays.items()
                    if k.startswith(prefix + '.')}

        tri = Triangulation.from_arrays(part('triangulation'), pmap)
        metric = GeodesicMetric.from_arrays(part('metric'), pmap, triangulation=tri)
        embeddings = tuple(Embedding.from_arrays(part(f'embedding{c}'))
                           for c in range(len(pmap.components)))
        coords = arrays.get('vertex_coords')
        shape = (len(tri.vertices), params.embedding_dim)
        if coords is None or coords.shape != shape or not np.all(np.isfinite(coords)):
            raise InvalidArraysError(f'vertex_coords must be finite of shape {shape}')
        for c, emb in enumerate(embeddings):
            if not np.array_equal(emb.coords, coords[tri.vertex_component == c]):
                raise InvalidArraysError(f'embedding {c} differs from its vertex coordinates')
        return cls(map=pmap, params=params, metric=metric, triangulation=tri,
                   vertex_coords=np.ascontiguousarray(coords, dtype=np.float64),
                   embeddings=embeddings, timings={})

    @property
    def stress(self) -> float:
        """Return the normalized stress of the embedding (area-weighted over components)."""
        return _mean_stress(self.embeddings, self.map)

    @property
    def precompute_seconds(self) -> float:
        """Total precompute time."""
        return float(sum(self.timings.values()))

    # --------------------------------------------------------------------- requests
    def lift(self, goals: np.ndarray) -> np.ndarray:
        """Positions of free points in R^m (barycentric in their CDT triangle)."""
        return self.triangulation.lift(goals, self.vertex_coords)

    def plan(self, goals, params: SolverParams = SolverParams(), *, start=None,
             end_mode: str = 'closed', end=None,
             progress: PlanProgress | None = None,
             cancelled: Callable[[], bool] | None = None) -> Tour:
        """
        Order the goals into a short tour from the start.

        Parameters
        ----------
        goals:
            (n, 2) goal positions.
        params:
            Solver parameters.
        start:
            ``[x, y]`` where the tour begins (an extra point, not a goal); default: goal 0.
        end_mode:
            ``'closed'`` returns to the start, ``'open'`` ends at whichever goal makes the
            path shortest, ``'fixed'`` ends at ``end``. Every refine mode optimizes that
            objective.
        end:
            ``[x, y]`` where a ``'fixed'`` tour ends; only with ``end_mode='fixed'``.
        progress:
            ``progress(step, fraction, best_length)`` reports the steps of :data:`PLAN_STEPS`
            (``best_length`` is NaN until the refinement knows one; with an open or fixed end
            it is the search's objective, which includes a constant offset).
        cancelled:
            Polled inside the ordering and the refinement; raises
            :class:`~.errors.PlanCancelled`.

        Raises
        ------
        InvalidParameterError
            For an unknown ``end_mode`` or an ``end`` that does not fit it, or ``refine``
            ``geodesic`` or ``embedding`` with more than :data:`~.params.MATRIX_MAX_GOALS`
            goals (see :func:`check_matrix_size`).
        InvalidGoalsError
            For goals, start or end that cannot be used (its subclass
            :class:`~.errors.UnreachableGoalError` for ones in another part of the free space).

        """
        def report(step: str, fraction: float, best: float = float('nan')) -> None:
            if progress is not None:
                progress(step, fraction, best)

        check_end_mode(end_mode, end)
        t0 = time.perf_counter()
        cities, checked, kept = self._tour_cities(goals, params, start, end_mode, end)
        refine = refine_method(params.refine, cities.goals)
        timings = {'lifting': time.perf_counter() - t0}

        t0 = time.perf_counter()
        report('ordering', 0.0)
        order, epochs = som_tour(cities, params, cancelled=cancelled,
                                 progress=lambda f: report('ordering', f))
        timings['som'] = time.perf_counter() - t0
        report('refining', 0.0)
        refined = refine_tour(refine, self.metric, cities, order, params, cancelled=cancelled,
                              report=report)
        timings.update(refined.timings)

        t0 = time.perf_counter()
        report('evaluating', 0.0)
        length, path = evaluate_tour(self.metric, cities, refined)
        timings['evaluation'] = time.perf_counter() - t0
        order = refined.order
        goal_order = order[order < cities.goals]
        return Tour(order=kept[np.asarray(goal_order, dtype=np.int64)], goals=checked.points,
                    length=length, path=path, timings=timings, som_epochs=epochs,
                    skipped=tuple(int(i) for i in checked.skipped), end_mode=end_mode,
                    start=None if start is None else cities.points[cities.first].copy(),
                    end=None if end is None else cities.points[cities.last].copy(),
                    refine=refine if len(cities.points) > TRIVIAL_CITIES else 'none')

    def _tour_cities(self, goals, params: SolverParams, start, end_mode: str,
                     end) -> tuple[TourCities, CheckedGoals, np.ndarray]:
        """
        Return a request's goals, start and end checked and lifted, as the orderings' cities.

        With the checked goals and the indices of the goals planned (all but skipped ones).
        """
        # A start pose decides which part of the free space the tour lives in; else goal 0.
        start_xy, start_comp = (None, None) if start is None else self._check_point(
            'start', start, params)
        checked = self.map.validate_goals(goals, snap_tolerance=params.snap_tolerance,
                                          max_goals=params.max_goals,
                                          skip_unreachable=params.unreachable_goals == 'skip',
                                          component=start_comp)
        # The goals planned (all but skipped ones; goal 0 is among them unless a start is).
        kept = np.setdiff1d(np.arange(len(checked.points)), checked.skipped)
        pts = checked.points[kept]
        n = len(pts)
        check_matrix_size(refine_method(params.refine, n), n)
        extra = [] if start_xy is None else [start_xy]
        if end is not None:
            end_xy, end_comp = self._check_point('end', end, params)
            if end_comp != checked.component:
                raise UnreachableGoalError(
                    f'end ({end_xy[0]:g}, {end_xy[1]:g}) is not reachable from the goals (it '
                    f'lies in a different connected part of the free space)')
            extra.append(end_xy)
        # Cities of the search: the goals, then the start and the end where given.
        points = np.vstack([pts, *extra]) if extra else pts
        cities = TourCities(points=points, lifted=self.lift(points), goals=n,
                            first=n if start is not None else 0,
                            last=len(points) - 1 if end is not None else -1, end_mode=end_mode)
        return cities, checked, kept

    def plan_fleet(self, goals, starts, params: SolverParams = SolverParams(), *,
                   end_modes: Sequence[str] | None = None, ends=None,
                   objective: str = 'minmax', max_robots: int = MAX_ROBOTS,
                   split: str | None = None, progress: PlanProgress | None = None,
                   cancelled: Callable[[], bool] | None = None) -> FleetTour:
        """
        Split the goals among k robots, each starting at its own pose.

        Every planned goal is visited by exactly one robot; a robot may get none. Each robot
        reaches only the part of the free space its start lies in, so the robots of each part
        share that part's goals (a goal no robot can reach is rejected or skipped by
        ``unreachable_goals``). With one robot the result is :meth:`plan`'s, and a part with
        one robot is planned as :meth:`plan` plans a tour. There is no collision avoidance
        between the robots: they share one ``robot_radius`` and nothing else.

        Parameters
        ----------
        goals:
            (n, 2) goal positions.
        starts:
            (k, 2) the robots' start positions, 1 <= k <= ``max_robots``.
        params:
            Solver parameters (every one applies as in :meth:`plan`).
        end_modes:
            Per robot ``'closed'`` (back to its start, the default), ``'open'`` (at its last
            goal) or ``'fixed'`` (at its entry of ``ends``).
        ends:
            k end positions, read only where the end mode is ``'fixed'`` (others may be None).
        objective:
            ``'minmax'``: the longest tour as short as possible (then the sum); ``'minsum'``:
            the sum of the tours.
        split:
            The initial split: ``'som'`` (the k-ring SOM), ``'kmeans'`` or ``'random'``
            (:mod:`~.ordering.fleet`; the benchmark's ablation compares them); None: the
            objective's default (:data:`~.ordering.fleet.DEFAULT_SPLITS`: the k-ring SOM for
            min-max; for min-sum the search from the seeded random split and from the k-ring
            SOM, the better kept).
        max_robots:
            The most robots a request may have (default :data:`MAX_ROBOTS`).
        progress, cancelled:
            As in :meth:`plan` (``best_length``: the objective of the part being refined).

        Raises
        ------
        InvalidParameterError
            For an unknown objective or end mode, or ``end_modes`` / ``ends`` of another
            length than ``starts``, or a fixed end without its point.
        InvalidGoalsError
            For no robots or more than ``max_robots``, a start or end that is not a free
            point, a fixed end in another part of the free space than its start, goals that
            cannot be used (:class:`~.errors.UnreachableGoalError`: reachable by no robot).

        """
        def report(step: str, fraction: float, best: float = float('nan')) -> None:
            if progress is not None:
                progress(step, fraction, best)

        t0 = time.perf_counter()
        request = self._fleet_request(goals, starts, params, end_modes, ends, objective,
                                      max_robots)
        splits = FLEET_DEFAULT_SPLITS[objective] if split is None else (split,)
        if split is not None and split not in FLEET_SPLITS:
            raise InvalidParameterError(
                f'split must be one of {", ".join(map(repr, FLEET_SPLITS))}, got {split!r}')
        if len(request.starts) == 1:
            fixed = request.end_modes[0] == 'fixed'
            one = self.plan(goals, params, start=starts[0], end_mode=request.end_modes[0],
                            end=ends[0] if fixed else None, progress=progress,
                            cancelled=cancelled)
            tour = RobotTour(order=one.order, length=one.length, path=one.path,
                             end_mode=one.end_mode, start=one.start, end=one.end)
            return FleetTour(tours=(tour,), goals=one.goals, skipped=one.skipped,
                             objective=objective, refine=one.refine, timings=one.timings,
                             som_epochs=one.som_epochs)
        checked, kept = request.checked, request.kept
        n = len(kept)
        refine = refine_method(params.refine, n)
        check_matrix_size(refine, n)
        pts = checked.points[kept]
        goal_comp = self.map.component_of(pts)
        timings: dict[str, float] = {'lifting': time.perf_counter() - t0}
        tours: list[RobotTour | None] = [None] * len(request.starts)
        epochs = 0
        done = 0
        deadline = None
        for comp in dict.fromkeys(request.components.tolist()):
            robots = np.flatnonzero(request.components == comp)
            mine = np.flatnonzero(goal_comp == comp)
            share = len(mine) / max(n, 1)

            def part(step: str, fraction: float, best: float = float('nan'),
                     done=done, share=share) -> None:
                report(step, done + share * fraction, best)

            t0 = time.perf_counter()
            starts_xy = request.starts[robots]
            fixed = [r for r in robots if request.end_modes[r] == 'fixed']
            ends_xy = [request.ends[r] for r in fixed]
            points = np.vstack([pts[mine], starts_xy, *ends_xy]) if len(ends_xy) else \
                np.vstack([pts[mine], starts_xy])
            lifted = self.lift(points)
            k, m = len(robots), len(mine)
            tails = np.array([m + i if request.end_modes[r] == 'closed' else
                              (m + k + fixed.index(r) if request.end_modes[r] == 'fixed'
                               else -1) for i, r in enumerate(robots)], dtype=np.int64)
            cities = FleetCities(points=points, lifted=lifted, goals=m,
                                 starts=np.arange(m, m + k, dtype=np.int64), tails=tails,
                                 end_modes=tuple(request.end_modes[r] for r in robots))
            _add(timings, 'lifting', time.perf_counter() - t0)
            t0 = time.perf_counter()
            part('ordering', 0.0)
            if k == 1 and m:
                one = cities.robot_cities(0)
                order, ep = som_tour(one, params, cancelled=cancelled,
                                     progress=lambda f: part('ordering', f))
            elif m:
                starts_routes = []
                for s in splits:
                    routes, ep = initial_routes(s, cities, params, objective,
                                                cancelled=cancelled,
                                                progress=lambda f: part('ordering', f))
                    starts_routes.append(routes)
                    epochs = max(epochs, ep)
                routes = starts_routes[0]
            else:
                routes, ep = [np.array([s]) for s in cities.starts], 0
            epochs = max(epochs, ep)
            _add(timings, 'som', time.perf_counter() - t0)
            part('refining', 0.0)
            t0 = time.perf_counter()
            budget = fleet_budget(params, m, cancelled=cancelled, report=part)
            deadline = budget.deadline if deadline is None else deadline
            budget = replace(budget, deadline=deadline)
            if k == 1 and m:
                refined = refine_tour(refine, self.metric, one, order, params,
                                      cancelled=cancelled, report=part)
                # The one-robot path ends at its end city: back to a route for the evaluation.
                route = refined.order[:-1] if one.last >= 0 else refined.order
                fleet = FleetRefined([route], goal_dist=refined.goal_dist,
                                     point_set=refined.point_set, timings=refined.timings)
            else:
                fleet = refine_fleet(refine if m else 'none', self.metric, cities, routes,
                                     budget, objective,
                                     alternatives=starts_routes[1:] if m else ())
                fleet.timings['refinement'] = (time.perf_counter() - t0
                                               - fleet.timings.get('goal_distances', 0.0))
            for key, value in fleet.timings.items():
                _add(timings, key, value)
            t0 = time.perf_counter()
            part('evaluating', 0.0)
            for i, (route, (length, path)) in enumerate(zip(
                    fleet.routes, evaluate_fleet(self.metric, cities, fleet))):
                r = robots[i]
                goal_idx = kept[mine[route[route < m]]]
                tours[r] = RobotTour(order=goal_idx.astype(np.int64), length=length, path=path,
                                     end_mode=request.end_modes[r],
                                     start=request.starts[r].copy(),
                                     end=None if request.ends[r] is None
                                     else request.ends[r].copy())
            _add(timings, 'evaluation', time.perf_counter() - t0)
            done += share
        return FleetTour(tours=tuple(tours), goals=checked.points,
                         skipped=tuple(int(i) for i in checked.skipped), objective=objective,
                         refine=refine, timings=timings, som_epochs=epochs)

    def _fleet_request(self, goals, starts, params: SolverParams, end_modes, ends,
                       objective: str, max_robots: int) -> FleetRequest:
        """
        Return a fleet request checked: robots, end modes, ends and goals.

        The errors of :meth:`plan_fleet`.
        """
        if objective not in OBJECTIVES:
            raise InvalidParameterError(f'objective must be one of '
                                        f'{", ".join(map(repr, OBJECTIVES))}, got {objective!r}')
        try:
            k = len(starts)
        except TypeError:
            raise InvalidGoalsError('starts must be a list of [x, y] pairs') from None
        if k == 0:
            raise InvalidGoalsError('no robots: starts is empty')
        if k > max_robots:
            raise InvalidGoalsError(f'{k} robots, more than max_robots={max_robots}')
        modes = tuple(end_modes) if end_modes is not None else ('closed',) * k
        if len(modes) != k:
            raise InvalidParameterError(f'end_modes has {len(modes)} entries for {k} robots')
        for r, mode in enumerate(modes):
            if mode not in END_MODES:
                raise InvalidParameterError(
                    f'end_modes[{r}] must be one of {", ".join(map(repr, END_MODES))}, '
                    f'got {mode!r}')
        if ends is not None and len(ends) != k:
            raise InvalidParameterError(f'ends has {len(ends)} entries for {k} robots')
        points, components = [], []
        for r in range(k):
            xy, comp = self._check_point(f'start of robot {r}', starts[r], params)
            points.append(xy)
            components.append(comp)
        end_points: list[np.ndarray | None] = [None] * k
        for r, mode in enumerate(modes):
            if mode != 'fixed':
                continue
            if ends is None or ends[r] is None:
                raise InvalidParameterError(f"end_modes[{r}] is 'fixed' but ends[{r}] is not "
                                            f'given')
            xy, comp = self._check_point(f'end of robot {r}', ends[r], params)
            if comp != components[r]:
                raise InvalidGoalsError(
                    f'end of robot {r} ({xy[0]:g}, {xy[1]:g}) lies in another part of the free '
                    f'space than its start')
            end_points[r] = xy
        checked = self.map.validate_goals(goals, snap_tolerance=params.snap_tolerance,
                                          max_goals=params.max_goals,
                                          skip_unreachable=params.unreachable_goals == 'skip',
                                          components=components)
        kept = np.setdiff1d(np.arange(len(checked.points)), checked.skipped)
        return FleetRequest(starts=np.array(points), components=np.array(components),
                            end_modes=modes, ends=end_points, checked=checked, kept=kept)

    def _check_point(self, name: str, point, params: SolverParams) -> tuple[np.ndarray, int]:
        """Return the start or end as a free point (snapped like goals) and its component."""
        try:
            p = np.array(point, dtype=float)
        except (TypeError, ValueError):
            p = np.empty(0)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise InvalidGoalsError(f'{name} must be an [x, y] pair of finite numbers')
        try:
            checked = self.map.validate_goals(p[None], snap_tolerance=params.snap_tolerance)
        except InvalidGoalsError:
            how = (f' (beyond snap_tolerance={params.snap_tolerance:g})'
                   if params.snap_tolerance > 0 else '')
            raise InvalidGoalsError(
                f'{name} ({p[0]:g}, {p[1]:g}) is outside the free space{how}') from None
        return checked.points[0], checked.component


#: Ways a tour may end, see :meth:`TourPlanner.plan`.
END_MODES = ('closed', 'open', 'fixed')


def check_end_mode(end_mode: str, end) -> None:
    """
    Refuse an unknown ``end_mode``, a ``'fixed'`` one without ``end``, or a misplaced ``end``.

    ``end`` with another mode is refused.
    """
    if end_mode not in END_MODES:
        raise InvalidParameterError(
            f'end_mode must be one of {", ".join(map(repr, END_MODES))}, got {end_mode!r}')
    if end_mode == 'fixed' and end is None:
        raise InvalidParameterError("end_mode 'fixed' needs an end point")
    if end_mode != 'fixed' and end is not None:
        raise InvalidParameterError(f"an end point needs end_mode 'fixed', not {end_mode!r}")


def check_matrix_size(refine: str, goals: int) -> None:
    """
    Refuse a refinement with n x n matrices above :data:`~.params.MATRIX_MAX_GOALS` goals.

    That is ``geodesic`` and ``embedding``, refused before they run out of memory.
    """
    if refine in ('geodesic', 'embedding') and goals > MATRIX_MAX_GOALS:
        raise InvalidParameterError(
            f'refine {refine!r} needs {goals} x {goals} distance matrices '
            f'({8e-9 * goals**2:.1f} GB each) and is limited to {MATRIX_MAX_GOALS} goals: use '
            f"refine 'sparse' or 'auto' (exact geodesics without a matrix)")


def check_map_params(pmap: PolygonMap, params: MapParams) -> None:
    """
    Refuse a map not built with ``params``, too large, or too big to precompute.

    That is a map not built with ``params``' geometric parameters, with more than
    ``max_map_vertices`` vertices or whose precompute would need more than
    ``max_precompute_memory`` (:mod:`~tsp_mds_planner.precompute_memory`).
    """
    if pmap.robot_radius != params.robot_radius:
        raise InvalidParameterError(
            f'the map was built with robot_radius={pmap.robot_radius:g}, but the parameters say '
            f'{params.robot_radius:g}: build it with tsp_mds_planner.planner.build_map or use '
            f'TourPlanner.from_rings')
    small = [c.area for c in pmap.components[1:] if c.area < params.min_component_area]
    if small:
        raise InvalidParameterError(
            f'the map has a free-space component of {min(small):g} m^2, below '
            f'min_component_area={params.min_component_area:g}: build it with build_map')
    if pmap.num_vertices > params.max_map_vertices:
        raise InvalidMapError(f'map has {pmap.num_vertices} free-space vertices, more than '
                              f'max_map_vertices={params.max_map_vertices}')
    check_precompute_memory(pmap, params)


def _mean_stress(embeddings, pmap: PolygonMap) -> float:
    areas = np.array([c.area for c in pmap.components])
    return float(np.dot(areas, [e.stress for e in embeddings]) / areas.sum())


class FleetRequest(NamedTuple):
    """A :meth:`TourPlanner.plan_fleet` request after its checks."""

    starts: np.ndarray                # (k, 2) the starts as used (snapped)
    components: np.ndarray            # (k,) free-space part of each start
    end_modes: tuple[str, ...]
    ends: list[np.ndarray | None]     # the fixed ends as used, None for the other robots
    checked: CheckedGoals
    kept: np.ndarray                  # indices of the goals planned


def _add(timings: dict, key: str, seconds: float) -> None:
    timings[key] = timings.get(key, 0.0) + seconds
