"""
The planner facade: per-map precompute and per-request tour planning.

:meth:`TourPlanner.precompute` does the expensive part once per map (geodesic metric, vertex
distance matrix, SMACOF embedding per free-space component, CDT); :meth:`TourPlanner.plan`
answers a request: lift the goals, order them with the ring SOM, refine, and evaluate the tour
(closed, open or to a fixed end) with exact geodesics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import logging
import time
from typing import Callable, Mapping

import numpy as np
from scipy.spatial.distance import cdist

from .chunked import worker_threads
from .embedding import Embedding
from .errors import (InvalidArraysError, InvalidGoalsError, InvalidMapError,
                     InvalidParameterError, PlanCancelled, PrecomputeCancelled,
                     UnreachableGoalError)
from .geometry.polygon_map import PolygonMap
from .map_embedding import embed_components, vertex_distances
from .metric.geodesic import GeodesicMetric
from .ordering.local_search import improve_tour, nearest_neighbours
from .ordering.som import som_order
from .ordering.sparse_metric import sparse_metric, sparse_neighbours
from .ordering.tours import tour_length
from .params import MapParams, MATRIX_MAX_GOALS, refine_method, SolverParams
from .precompute_memory import check_precompute_memory
from .triangulation import Triangulation

_LOG = logging.getLogger(__name__)

#: Precompute stages in order, as reported to ``progress`` callbacks.
STAGES = ('CDT', 'visibility graph', 'shortest paths', 'vertex distances', 'MDS')
#: Planning steps in order, as reported to ``plan``'s ``progress`` callback.
PLAN_STEPS = ('ordering', 'refining', 'evaluating')

#: Share of the ``refining`` step's progress given to the goal distances (the point set and,
#: in the geodesic mode, the goal matrix); the kicks get the rest.
DISTANCES_PROGRESS_SHARE = 0.3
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
        refine = refine_method(params.refine, n)
        check_matrix_size(refine, n)
        extra = [] if start_xy is None else [start_xy]
        if end is not None:
            end_xy, end_comp = self._check_point('end', end, params)
            if end_comp != checked.component:
                raise UnreachableGoalError(
                    f'end ({end_xy[0]:g}, {end_xy[1]:g}) is not reachable from the goals (it '
                    f'lies in a different connected part of the free space)')
            extra.append(end_xy)
        # Cities of the search: the goals, then the start and the end where given.
        cities = np.vstack([pts, *extra]) if extra else pts
        first = n if start is not None else 0
        last = len(cities) - 1 if end is not None else -1
        lifted = self.lift(cities)
        timings = {'lifting': time.perf_counter() - t0}

        t0 = time.perf_counter()
        report('ordering', 0.0)
        order, epochs = som_order(lifted, seed=params.seed,
                                  neurons_per_goal=params.som_neurons_per_goal,
                                  learning_rate=params.som_learning_rate,
                                  gain_decay=params.som_gain_decay,
                                  max_epochs=params.som_max_epochs, cancelled=cancelled,
                                  progress=lambda f: report('ordering', f))
        if end_mode == 'closed':
            order = np.roll(order, -int(np.flatnonzero(order == first)[0]))
        else:
            order = cut_ring(order, first, last, lambda a, b: np.linalg.norm(
                lifted[a] - lifted[b], axis=-1))
        timings['som'] = time.perf_counter() - t0
        report('refining', 0.0)

        t0 = time.perf_counter()
        goal_dist = ps = None
        k = params.geodesic_neighbours
        kicks = params.refine_kicks if params.refine_kicks >= 0 else _auto_kicks(n)
        # refine_time_limit counts from here, the goal distances included.
        deadline = t0 + params.refine_time_limit if params.refine_time_limit > 0 else None

        # 'refining' progress: the goal distances first, then the kicks.
        def distances_progress(f: float) -> None:
            report('refining', DISTANCES_PROGRESS_SHARE * f)

        def search_progress(f: float, best: float) -> None:
            report('refining', DISTANCES_PROGRESS_SHARE + (1 - DISTANCES_PROGRESS_SHARE) * f,
                   best)
        if len(cities) <= 3:
            pass
        elif refine == 'sparse':
            # No n x n matrix: exact geodesics of the pairs the search asks for, memoized.
            t1 = time.perf_counter()
            ps = self._point_set(cities, cancelled, distances_progress)
            sm = sparse_metric(self.metric, ps, first=first, last=last, end_mode=end_mode,
                               neighbours=k)
            neighbours = sparse_neighbours(sm, lifted, k, cancelled=cancelled)
            timings['goal_distances'] = time.perf_counter() - t1
            order = _search(order, neighbours, sm, last, end_mode, kicks=kicks,
                            seed=params.seed, deadline=deadline, cancelled=cancelled,
                            progress=search_progress)
        elif refine != 'none':
            emb_dist = cdist(lifted, lifted)
            order = _improve(order, emb_dist, first, last, end_mode, k, seed=params.seed,
                             cancelled=cancelled)
            del emb_dist  # at most two n x n matrices alive (see MATRIX_MAX_GOALS)
            if refine == 'geodesic':
                # The exact goal matrix is cheaper than evaluating pairs lazily in the search
                # (see local_search); it also gives exact candidate neighbours.
                t1 = time.perf_counter()
                ps = self._point_set(cities, cancelled,
                                     lambda f: distances_progress(0.5 * f))
                try:
                    goal_dist = self.metric.distance_matrix(
                        ps, cancelled=cancelled,
                        progress=lambda f: distances_progress(0.5 + 0.5 * f))
                except PrecomputeCancelled:
                    raise PlanCancelled('refinement cancelled') from None
                timings['goal_distances'] = time.perf_counter() - t1
                order = _improve(order, goal_dist, first, last, end_mode, k, kicks=kicks,
                                 seed=params.seed, deadline=deadline, cancelled=cancelled,
                                 progress=search_progress)
        timings['refinement'] = time.perf_counter() - t0 - timings.get('goal_distances', 0.0)

        t0 = time.perf_counter()
        report('evaluating', 0.0)
        closed = end_mode == 'closed'
        if goal_dist is not None:
            length = (tour_length(goal_dist, order) if closed
                      else float(goal_dist[order[:-1], order[1:]].sum()))
            path = self.metric.tour_path(ps, order, closed=closed)
        elif ps is not None:
            legs, path = self.metric.tour(ps, order, closed=closed)
            length = float(legs.sum())
        else:
            legs, path = self.metric.closed_tour(cities, order, closed=closed)
            length = float(legs.sum())
        timings['evaluation'] = time.perf_counter() - t0
        goal_order = order[order < n]
        return Tour(order=kept[np.asarray(goal_order, dtype=np.int64)], goals=checked.points,
                    length=length, path=path, timings=timings, som_epochs=epochs,
                    skipped=tuple(int(i) for i in checked.skipped), end_mode=end_mode,
                    start=None if start is None else cities[first].copy(),
                    end=None if end is None else cities[last].copy(),
                    refine=refine if len(cities) > 3 else 'none')

    def _point_set(self, points: np.ndarray, cancelled: Callable[[], bool] | None,
                   progress: Callable[[float], None] | None = None):
        """``metric.point_set`` of the points, raising PlanCancelled when cancelled."""
        try:
            return self.metric.point_set(points, cancelled=cancelled, progress=progress)
        except PrecomputeCancelled:
            raise PlanCancelled('refinement cancelled') from None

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


def cut_ring(ring: np.ndarray, first: int, last: int,
             leg: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """
    Return the shortest path from ``first`` (to ``last`` if >= 0) made from a ring of cities.

    ``first`` and ``last`` are taken out of the ring, the rest is cut open between two ring
    neighbours and run in either direction; the cut and direction with the shortest path under
    ``leg(a, b)`` (distances of index arrays, broadcasting) win.
    """
    ring = np.asarray(ring, dtype=np.int64)
    rest = ring[(ring != first) & (ring != last)]
    tail = [last] if last >= 0 else []
    if not len(rest):
        return np.array([first, *tail], dtype=np.int64)
    nxt = np.roll(rest, -1)
    inner = leg(rest, nxt)  # inner[i]: rest[i] -> rest[i + 1], the leg a cut removes
    # Forward: first -> rest[i + 1] ... rest[i] (-> last); backward: first -> rest[i] ...
    forward = leg(first, nxt) - inner
    backward = leg(first, rest) - inner
    if last >= 0:
        forward = forward + leg(rest, last)
        backward = backward + leg(nxt, last)
    best = int(np.argmin(np.concatenate([forward, backward])))
    path = np.roll(rest, -(best % len(rest) + 1))
    if best >= len(rest):
        path = path[::-1]
    return np.concatenate([[first], path, tail]).astype(np.int64)


def end_matrix(dist: np.ndarray, first: int, last: int) -> np.ndarray:
    """
    ``dist`` with a dummy city appended whose ring neighbours must be the path's ends.

    A closed tour through the cities and the dummy (index ``len(dist)``) under this matrix is
    a path from ``first`` through every city, to ``last`` if ``last >= 0`` (a fixed end), else
    to any city (an open end), plus a constant. Open end: the dummy costs 0 to every city and
    every other leg at ``first`` costs ``big`` more, so ``first`` is next to the dummy. Fixed
    end: the dummy costs 0 to ``first`` and ``last`` and ``big`` to every other city.
    """
    c = len(dist)
    # Any path costs at most (c - 1) max(dist); a tour breaking the rule pays big once more,
    # so big above c max(dist) makes every such tour longer than every valid one. It is kept
    # this small (not "huge") so the search's length sums keep their precision.
    big = (c + 1) * float(np.max(dist, initial=0.0)) + 1.0
    out = np.zeros((c + 1, c + 1))
    out[:c, :c] = dist
    if last < 0:
        out[first, :c] += big
        out[:c, first] += big
        out[first, first] = 0.0
    else:
        out[c, :c] = out[:c, c] = big
        out[c, [first, last]] = out[[first, last], c] = 0.0
        out[c, c] = 0.0
    return out


def _improve(order: np.ndarray, dist: np.ndarray, first: int, last: int, end_mode: str,
             k: int, **search) -> np.ndarray:
    """Local search on the tour or path ``order`` (starting at ``first``) for its objective."""
    if end_mode != 'closed':
        dist = end_matrix(dist, first, last)
    return _search(order, nearest_neighbours(dist, k), dist, last, end_mode, **search)


def _search(order: np.ndarray, neighbours: np.ndarray, dist, last: int, end_mode: str,
            **search) -> np.ndarray:
    """
    :func:`improve_tour` of the tour or path ``order`` under ``dist``.

    ``dist`` is a matrix or a sparse metric; unless closed, the last city of ``neighbours`` is the
    dummy of :func:`end_matrix`, added to the tour and taken out of the result.
    """
    if end_mode == 'closed':
        return improve_tour(order, neighbours, dist, **search)
    dummy = len(neighbours) - 1
    tour = improve_tour(np.append(order, dummy), neighbours, dist, **search)
    if tour[-1] != dummy:  # the dummy is next to the start: run the ring the other way
        tour = np.concatenate([tour[:1], tour[1:][::-1]])
    if tour[-1] != dummy or (last >= 0 and tour[-2] != last):
        raise AssertionError('the local search broke the path ends')  # cannot happen
    return tour[:-1]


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


#: Kicks per goal of the automatic budget (``refine_kicks: -1``), the same in the geodesic and
#: the sparse mode. (4 per goal in the sparse mode, measured on h2 with 5000 goals, gave tours
#: 0.12-0.23 % longer than the geodesic mode's in about a third of its refinement time; the
#: modes keep one budget so that switching between them at SPARSE_ABOVE_GOALS changes how
#: distances are found, not how hard the search works.)
KICKS_PER_GOAL = 10
#: Bounds of the automatic budget.
AUTO_MIN_KICKS, AUTO_MAX_KICKS = 100, 50000


def _auto_kicks(n: int) -> int:
    return int(min(AUTO_MAX_KICKS, max(AUTO_MIN_KICKS, KICKS_PER_GOAL * n)))


def _mean_stress(embeddings, pmap: PolygonMap) -> float:
    areas = np.array([c.area for c in pmap.components])
    return float(np.dot(areas, [e.stress for e in embeddings]) / areas.sum())
