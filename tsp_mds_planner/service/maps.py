"""
The map pipeline: a map source becomes a :class:`TourPlanner` in service.

ROS-free. A :class:`PolygonSource` or :class:`GridSource` (a grid is converted to rings first)
becomes a :class:`~.geometry.polygon_map.PolygonMap` with the map parameters applied, whose
precompute is loaded from the persistent cache or computed (and then saved).
:func:`prepare_map` runs these steps for one :class:`MapJob`; the scheduler
(:class:`~.scheduler.PlannerService`) decides which job runs when and what goes into service.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading
import time
from typing import Any, Callable

import numpy as np

from ..cache import PrecomputeCache
from ..errors import PrecomputeCancelled
from ..geometry.polygon_map import PolygonMap
from ..io.occupancy_grid import grid_to_polygons
from ..params import GridParams, MapParams
from ..planner import build_map, STAGES, TourPlanner

#: One precompute at a time per process (several services may share one, as in the tests): the
#: CPU goes to one map at a time.
_PRECOMPUTE_LOCK = threading.Lock()
#: Seconds between cancellation polls while waiting for :data:`_PRECOMPUTE_LOCK`.
_LOCK_POLL_SECONDS = 0.05
#: Name of the grid-conversion stage, before :data:`~tsp_mds_planner.planner.STAGES`.
GRID_STAGE = 'occupancy grid'


@dataclass(frozen=True, eq=False)
class PolygonSource:
    """A map as rings: boundary, obstacles and frame ('' = the service's default frame)."""

    boundary: Any
    obstacles: tuple = ()
    frame_id: str = ''


@dataclass(frozen=True, eq=False)
class GridSource:
    """
    A map as an occupancy grid: cells, cell size, origin and frame.

    (height, width) int8 cells (0..100, -1 unknown; row 0 at the origin), cell size (m), origin
    ``(x, y, yaw)`` and frame ('' = default frame).
    """

    cells: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame_id: str = ''


MapSource = PolygonSource | GridSource

EventSink = Callable[[str, str], None]
Precompute = Callable[..., TourPlanner]
#: ``progress(stage, seconds, info)`` of :meth:`TourPlanner.precompute`.
StageProgress = Callable[[str, float, dict], None]


@dataclass(frozen=True)
class MapJob:
    """
    One map to prepare: its source and the parameters it is prepared with.

    ``generation`` numbers the jobs of one scheduler, newest highest; ``default_frame`` is the
    frame of a source whose frame is empty.
    """

    generation: int
    source: MapSource
    map_params: MapParams
    grid_params: GridParams
    default_frame: str = 'map'

    @property
    def frame_id(self) -> str:
        """Return the frame the map is prepared in."""
        return self.source.frame_id or self.default_frame

    def same_parameters(self, map_params: MapParams, grid_params: GridParams,
                        default_frame: str) -> bool:
        """
        Return True if this job prepares its source as these parameters would.

        The grid parameters count for a grid only, the default frame for a source without a frame.
        """
        return (self.map_params == map_params
                and (not isinstance(self.source, GridSource) or self.grid_params == grid_params)
                and self.frame_id == (self.source.frame_id or default_frame))

    @property
    def first_stage(self) -> str:
        """Return the stage a preparation of this job begins with."""
        return GRID_STAGE if isinstance(self.source, GridSource) else STAGES[0]


@dataclass(frozen=True)
class PreparedMap:
    """
    The outcome of :func:`prepare_map`: the planner and what the cache did.

    ``disabled``, ``loaded <file>``, ``saved <file>`` or ``write failed``.
    """

    planner: TourPlanner
    cache_state: str


def prepare_map(job: MapJob, *, cache_dir: str, precompute: Precompute,
                event: EventSink, progress: StageProgress,
                on_stage: Callable[[str], None], on_grid_summary: Callable[[str], None],
                cancelled: Callable[[], bool]) -> PreparedMap:
    """
    Validate, convert and load or precompute the map of ``job``.

    Runs under the process-wide precompute lock (waiting for it polls ``cancelled``), and warms
    the map up for concurrent requests (:func:`warm_up`).
    ``on_stage(stage)`` announces the first precompute stage once the map is built;
    ``on_grid_summary(text)`` receives the grid conversion's summary. Raises
    :class:`PrecomputeCancelled` when ``cancelled()`` says so, and the
    :class:`~.errors.PlannerInputError` of a map that cannot be used.
    """
    while not _PRECOMPUTE_LOCK.acquire(timeout=_LOCK_POLL_SECONDS):
        if cancelled():
            raise PrecomputeCancelled('superseded before it started')
    try:
        if cancelled():
            raise PrecomputeCancelled('superseded before it started')
        pmap = _build_map(job, event, on_grid_summary, cancelled)
        on_stage(STAGES[0])
        event('info', f'map: {pmap.num_vertices} free-space vertices, '
                      f'{pmap.num_obstacles} obstacles, frame "{pmap.frame_id}": precomputing')
        prepared = _load_or_precompute(pmap, job, cache_dir, precompute, event, progress,
                                       cancelled)
        warm_up(prepared.planner)
        return prepared
    finally:
        _PRECOMPUTE_LOCK.release()


def warm_up(planner: TourPlanner) -> None:
    """
    Build the map's lazily built GEOS structures (prepared geometries, the edge tree) now.

    Requests are planned in two lanes at once on one map, and GEOS builds the internals of a
    prepared geometry on first use without a lock (libgeos/geos#825): so the first use happens
    here, in the preparation thread, before the map goes into service. One interior point per
    free-space component goes through every geometric query a request makes.
    """
    pmap = planner.map
    points = np.array([c.representative_point().coords[0] for c in pmap.components],
                      dtype=float).reshape(-1, 2)
    pmap.component_of(points)
    planner.metric.point_set(points)


def _build_map(job: MapJob, event: EventSink, on_grid_summary: Callable[[str], None],
               cancelled: Callable[[], bool]) -> PolygonMap:
    source = job.source
    frame = job.frame_id
    if isinstance(source, PolygonSource):
        return build_map(source.boundary, source.obstacles, job.map_params, frame_id=frame,
                         cancelled=cancelled)
    t0 = time.perf_counter()
    polygons = grid_to_polygons(source.cells, source.resolution, source.origin,
                                **job.grid_params.as_dict(),
                                max_map_vertices=job.map_params.max_map_vertices,
                                cancelled=cancelled)
    pmap = build_map(polygons.boundary, polygons.obstacles, job.map_params, frame_id=frame,
                     cancelled=cancelled)
    height, width = source.cells.shape
    summary = (f'occupancy grid {width}x{height} at {source.resolution:g} m converted in '
               f'{time.perf_counter() - t0:.3f} s: {polygons.summary()}')
    on_grid_summary(summary)
    event('info', summary)
    return pmap


def _load_or_precompute(pmap: PolygonMap, job: MapJob, cache_dir: str, precompute: Precompute,
                        event: EventSink, progress: StageProgress,
                        cancelled: Callable[[], bool]) -> PreparedMap:
    cache = (PrecomputeCache(cache_dir, warn=lambda msg: event('warning', msg))
             if cache_dir else None)
    planner = cache.load(pmap, job.map_params) if cache is not None else None
    if planner is not None:
        path = cache.path(pmap, job.map_params)
        event('info', f'precompute loaded from the cache {path} in '
                      f'{planner.precompute_seconds:.3f} s')
        return PreparedMap(planner, f'loaded {path.name}')
    planner = precompute(pmap, job.map_params, progress=progress, cancelled=cancelled)
    if cache is None:
        return PreparedMap(planner, 'disabled')
    saved = cache.save(planner)
    return PreparedMap(planner, f'saved {saved.name}' if saved else 'write failed')
