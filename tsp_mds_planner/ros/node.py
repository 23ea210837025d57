"""ROS 2 node ``tsp_mds_planner``: polygon map in, ordered multi-goal tours out.

A thin adapter over :class:`~tsp_mds_planner.planner.TourPlanner`:

- ``polygon_map`` (``geometry_msgs/msg/PolygonStamped``, reliable + transient_local, depth 1):
  every valid map starts a precompute in the node's worker thread; a newer map supersedes one in
  precompute (the stale result is never used); an invalid map is logged and shown in
  diagnostics while the last good map stays in service.
- ``goals`` (``geometry_msgs/msg/PoseArray``, reliable, depth 10): each message is one request,
  pose 0 is the start. The subscription only queues the request (so a burst is drained quickly);
  the worker answers queued requests in arrival order once a map is ready. Requests waiting for a
  map are bounded by ``max_pending_requests`` (the oldest is dropped with a log line).
- ``tour`` / ``tour_path`` (``nav_msgs/msg/Path``, reliable + transient_local) and
  ``tour_order`` (``std_msgs/msg/Int32MultiArray``): the answer, stamped with the request's
  stamp, in the map frame.
- ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``): on every state change and at 1 Hz.
- ``map`` (``nav_msgs/msg/OccupancyGrid``, reliable + transient_local) instead of
  ``polygon_map`` when ``map_topic_type`` is ``occupancy_grid`` (as map_server and slam_toolbox
  publish it): the worker turns the free cells into a polygonal domain
  (:mod:`~tsp_mds_planner.occupancy_grid`) and continues as with a polygon map.
- ``~/markers`` (``visualization_msgs/msg/MarkerArray``, reliable + transient_local): the free
  space outline, the last answered goals with their visit index, and the tour.

Precomputes are cached in ``cache_dir`` (:mod:`~tsp_mds_planner.precompute_cache`): a restart
with the same map and map parameters is ready without recomputing.

Threads: the executor thread runs subscriptions, parameters and diagnostics; one worker thread
per node runs precomputes and plans. Shared state is guarded by one lock; the worker wakes the
executor through a guard condition to publish diagnostics.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, fields
import sys
import threading
import time
import traceback
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PolygonStamped, Pose, PoseArray
from nav_msgs.msg import OccupancyGrid, Path
import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Int32MultiArray
from visualization_msgs.msg import MarkerArray

from ..errors import InvalidGoalsError, InvalidParameterError, PlannerInputError
from ..errors import InvalidMapError, PrecomputeCancelled
from .markers import build_markers
from ..io.occupancy_grid import DEFAULT_FREE_THRESHOLD, grid_to_polygons
from ..params import MapParams, REFINE_MODES, SolverParams
from ..planner import STAGES, Tour, TourPlanner
from ..geometry.polygon_map import PolygonMap
from ..cache import default_cache_dir, PrecomputeCache
from .messages import (decode_polygon_map, DIAGNOSTICS_QOS, GOALS_QOS, make_header, MAP_QOS,
                           MARKERS_QOS, order_to_msg, polyline_to_path, pose_array_to_xy,
                           poses_to_path, quaternion_to_yaw, TOUR_QOS)

NODE_NAME = 'tsp_mds_planner'

#: Safety bound on requests queued while a map is ready (the worker drains them in order).
MAX_QUEUED_REQUESTS = 10000
#: Values of the ``map_topic_type`` parameter.
MAP_TOPIC_TYPES = ('polygon', 'occupancy_grid')
#: Seconds ``destroy_node`` waits for the worker (a precompute stops at its next stage).
WORKER_JOIN_SECONDS = 10.0

# One precompute at a time per process (several nodes may share one, as in the tests): it keeps
# the CPU for the newest map.
_PRECOMPUTE_LOCK = threading.Lock()


@dataclass(frozen=True)
class ParameterSpec:
    """A ROS parameter of the node: default, description and allowed range."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None

    def descriptor(self) -> ParameterDescriptor:
        """Return the ``ParameterDescriptor`` (with its range) of the parameter."""
        desc = ParameterDescriptor(name=self.name, description=self.description)
        if self.low is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                desc.integer_range = [IntegerRange(from_value=int(self.low),
                                                   to_value=int(self.high), step=1)]
            elif isinstance(self.default, float):
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high), step=0.0)]
        if self.name == 'refine':
            desc.additional_constraints = f'one of {", ".join(REFINE_MODES)}'
        if self.name == 'map_topic_type':
            desc.additional_constraints = f'one of {", ".join(MAP_TOPIC_TYPES)}'
            desc.read_only = True
        return desc


_M = MapParams()
_S = SolverParams()

#: Every parameter of the node; names of map and solver parameters are the dataclass fields.
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('frame_id', 'map', 'Map frame used when a map message has an empty '
                  'header.frame_id; goals must be in the map frame (empty = map frame).'),
    ParameterSpec('robot_radius', _M.robot_radius, 'Obstacles are inflated and the boundary '
                  'shrunk by this radius (m). Map-dependent: a change re-runs the precompute.',
                  0.0, 1000.0),
    ParameterSpec('max_map_vertices', _M.max_map_vertices, 'Maps with more free-space '
                  'vertices are rejected. Map-dependent.', 3, 1_000_000),
    ParameterSpec('embedding_dim', _M.embedding_dim, 'Dimension m of the MDS embedding of '
                  'the geodesic distances (2..32). Map-dependent.', 2, 32),
    ParameterSpec('mds_max_iter', _M.mds_max_iter, 'Maximum SMACOF iterations. '
                  'Map-dependent.', 0, 100_000),
    ParameterSpec('mds_tolerance', _M.mds_tolerance, 'SMACOF stops when the relative stress '
                  'decrease of one iteration is below this, in (0, 1). Map-dependent.',
                  0.0, 1.0),
    ParameterSpec('mds_weight_exponent', _M.mds_weight_exponent, 'SMACOF weights '
                  'd_ij^-exponent: 0 plain stress, 1 Sammon-like. Map-dependent.', 0.0, 4.0),
    ParameterSpec('cdt_max_area', _M.cdt_max_area, 'If > 0, the CDT is refined so no '
                  'triangle is larger (m^2). Map-dependent.', 0.0, 1e12),
    ParameterSpec('cdt_min_angle', _M.cdt_min_angle, 'If > 0, CDT quality refinement with '
                  'this minimum angle (degrees, <= 34). Map-dependent.', 0.0, 34.0),
    ParameterSpec('refine', _S.refine, 'Tour refinement after the SOM: none, embedding '
                  '(2-opt/Or-opt in R^m) or geodesic (plus exact geodesic local search).'),
    ParameterSpec('seed', _S.seed, 'Seed of every random choice of a request.', 0, 2**31 - 1),
    ParameterSpec('snap_tolerance', _S.snap_tolerance, 'Goals outside the free space but '
                  'within this distance (m) are moved onto it; 0 rejects them.', 0.0, 1e6),
    ParameterSpec('max_goals', _S.max_goals, 'Requests with more goals are rejected.',
                  1, 1_000_000),
    ParameterSpec('som_neurons_per_goal', _S.som_neurons_per_goal, 'SOM ring size as a '
                  'multiple of the number of goals.', 1.0, 10.0),
    ParameterSpec('som_learning_rate', _S.som_learning_rate, 'SOM learning rate mu, (0, 1].',
                  0.0, 1.0),
    ParameterSpec('som_gain_decay', _S.som_gain_decay, 'SOM neighbourhood gain decay alpha '
                  'per epoch, (0, 1).', 0.0, 1.0),
    ParameterSpec('som_max_epochs', _S.som_max_epochs, 'Upper bound on SOM epochs.',
                  1, 1_000_000),
    ParameterSpec('geodesic_neighbours', _S.geodesic_neighbours, 'Candidate neighbours per '
                  'goal of the geodesic local search.', 2, 50),
    ParameterSpec('refine_kicks', _S.refine_kicks, 'Perturbation rounds of the geodesic '
                  'iterated local search; -1 automatic, 0 plain local search.', -1, 1_000_000),
    ParameterSpec('return_to_start', True, 'The tour ends with pose 0 again (a closed tour); '
                  'false ends it at the last goal.'),
    ParameterSpec('max_pending_requests', 16, 'Requests waiting for a map (none ready or a '
                  'precompute running) are bounded by this; overflow drops the oldest.',
                  1, MAX_QUEUED_REQUESTS),
    ParameterSpec('replan_on_map_change', True, 'When a new map becomes ready, re-plan the '
                  'last answered request on it and publish the new tour.'),
    ParameterSpec('map_topic_type', 'polygon', 'Map input: polygon (geometry_msgs/'
                  'PolygonStamped on polygon_map) or occupancy_grid (nav_msgs/OccupancyGrid on '
                  'map, as map_server publishes it). Read-only (set at start-up).'),
    ParameterSpec('free_threshold', DEFAULT_FREE_THRESHOLD, 'Occupancy grid cells with a value '
                  'in 0..free_threshold are free; others and unknown (-1) are obstacles. '
                  'Map-dependent (occupancy grids).', 0, 100),
    ParameterSpec('min_obstacle_area', 0.0, 'Obstacles of an occupancy grid smaller than this '
                  '(m^2) are dropped as noise. Map-dependent (occupancy grids).', 0.0, 1e12),
    ParameterSpec('cache_dir', '~/.cache/tsp_mds_planner', 'Directory of the persistent '
                  'precompute cache (~ expanded; default $TSP_MDS_PLANNER_CACHE_DIR if set); '
                  'empty disables the cache.'),
)

#: Parameters whose change re-runs the precompute on the current map.
MAP_DEPENDENT = frozenset([f.name for f in fields(MapParams)] + ['frame_id'])
#: Parameters of the occupancy-grid conversion: a change re-converts the current grid.
GRID_DEPENDENT = frozenset(['free_threshold', 'min_obstacle_area'])


@dataclass(frozen=True, eq=False)
class GridMap:
    """A received occupancy grid: (height, width) cells, cell size, origin (x, y, yaw), frame."""

    cells: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    frame_id: str


@dataclass(frozen=True)
class Settings:
    """A validated snapshot of all node parameters."""

    map_params: MapParams
    solver_params: SolverParams
    frame_id: str
    return_to_start: bool
    max_pending_requests: int
    replan_on_map_change: bool
    map_topic_type: str = 'polygon'
    free_threshold: int = DEFAULT_FREE_THRESHOLD
    min_obstacle_area: float = 0.0
    cache_dir: str = ''

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> 'Settings':
        """Validate parameter values; raises :class:`InvalidParameterError` with the reason."""
        pending = values['max_pending_requests']
        if not 1 <= pending <= MAX_QUEUED_REQUESTS:
            raise InvalidParameterError(
                f'max_pending_requests must be in [1, {MAX_QUEUED_REQUESTS}], got {pending}')
        topic_type = str(values['map_topic_type'])
        if topic_type not in MAP_TOPIC_TYPES:
            raise InvalidParameterError(f'map_topic_type must be one of '
                                        f'{", ".join(MAP_TOPIC_TYPES)}, got {topic_type!r}')
        threshold = values['free_threshold']
        if not 0 <= threshold <= 100:
            raise InvalidParameterError(f'free_threshold must be in [0, 100], got {threshold}')
        min_area = float(values['min_obstacle_area'])
        if not (np.isfinite(min_area) and min_area >= 0):
            raise InvalidParameterError(f'min_obstacle_area must be >= 0, got {min_area}')
        return cls(map_params=MapParams.from_mapping(values),
                   solver_params=SolverParams.from_mapping(values),
                   frame_id=str(values['frame_id']),
                   return_to_start=bool(values['return_to_start']),
                   max_pending_requests=int(pending),
                   replan_on_map_change=bool(values['replan_on_map_change']),
                   map_topic_type=topic_type, free_threshold=int(threshold),
                   min_obstacle_area=min_area, cache_dir=str(values['cache_dir']))


def _stamp_text(msg: PoseArray) -> str:
    stamp = msg.header.stamp
    return f'{stamp.sec}.{stamp.nanosec:09d}'


def _next_stage(stage: str) -> str | None:
    i = STAGES.index(stage) if stage in STAGES else len(STAGES)
    return STAGES[i + 1] if i + 1 < len(STAGES) else None


def _open_path(tour: Tour) -> np.ndarray:
    """Return the tour's path without the leg back to goal 0 (it ends at the last goal)."""
    path = tour.path
    last = tour.goals[tour.order[-1]]
    for k in range(len(path) - 2, -1, -1):
        if np.array_equal(path[k], last):
            return path[:k + 1]
    return path


class TspMdsPlannerNode(Node):
    """The ``tsp_mds_planner`` node (see the module docstring for topics and behaviour)."""

    def __init__(self, **kwargs: Any) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (context, overrides...)."""
        super().__init__(NODE_NAME, **kwargs)
        # cache_dir's default honours $TSP_MDS_PLANNER_CACHE_DIR at construction time.
        self.declare_parameters('', [
            (p.name, default_cache_dir() if p.name == 'cache_dir' else p.default,
             p.descriptor()) for p in PARAMETERS])
        # Raises InvalidParameterError for invalid start-up values (main reports it).
        self._settings = Settings.from_values(self._parameter_values())
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)  # the worker waits on it
        self._stop = False
        # The last received map: rings (boundary, obstacles, frame) or an occupancy grid.
        self._raw_map: tuple[np.ndarray, list, str] | GridMap | None = None
        self._planner: TourPlanner | None = None  # the map in service
        # (generation, map or a function building it from a grid, map parameters).
        self._map_job: tuple[int, Any, MapParams] | None = None
        self._map_generation = 0  # of the newest submitted map; older precomputes are stale
        self._precomputing = False
        self._requests: collections.deque[PoseArray] = collections.deque()
        self._last_answered: PoseArray | None = None
        self._status: dict[str, Any] = {
            'map state': 'none', 'map frame': '', 'map vertices': 0, 'map obstacles': 0,
            'embedding dim': self._settings.map_params.embedding_dim, 'stress': float('nan'),
            'precompute seconds': float('nan'), 'precompute timings': '',
            'last request': 'none', 'goals': 0, 'tour length': float('nan'),
            'plan seconds': float('nan'), 'plan timings': '', 'pending requests': 0,
            'answered requests': 0, 'rejected requests': 0, 'dropped requests': 0,
            'map source': self._settings.map_topic_type, 'precompute cache': 'none',
        }

        self._tour_pub = self.create_publisher(Path, 'tour', TOUR_QOS)
        self._tour_path_pub = self.create_publisher(Path, 'tour_path', TOUR_QOS)
        self._order_pub = self.create_publisher(Int32MultiArray, 'tour_order', TOUR_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._diag_trigger = self.create_guard_condition(self._publish_diagnostics)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self._markers_pub = self.create_publisher(MarkerArray, '~/markers', MARKERS_QOS)
        if self._settings.map_topic_type == 'occupancy_grid':
            map_topic = 'map'
            self.create_subscription(OccupancyGrid, map_topic, self._on_grid, MAP_QOS)
        else:
            map_topic = 'polygon_map'
            self.create_subscription(PolygonStamped, map_topic, self._on_map, MAP_QOS)
        self.create_subscription(PoseArray, 'goals', self._on_goals, GOALS_QOS)

        self._worker = threading.Thread(target=self._work, name=f'{NODE_NAME}_worker',
                                        daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'ready: waiting for a map on {self.resolve_topic_name(map_topic)} and '
            f'requests on {self.resolve_topic_name("goals")}')
        self._publish_diagnostics()

    # ------------------------------------------------------------------ parameters
    def _parameter_values(self, changes: Sequence[Parameter] = ()) -> dict[str, Any]:
        values = {p.name: self.get_parameter(p.name).value for p in PARAMETERS}
        values.update({p.name: p.value for p in changes})
        return values

    def _validate_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        try:
            Settings.from_values(self._parameter_values(changes))
        except PlannerInputError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, changes: list[Parameter]) -> None:
        settings = Settings.from_values(self._parameter_values())
        names = sorted(p.name for p in changes)
        with self._lock:
            self._settings = settings
            raw = self._raw_map
            self._wake.notify_all()
        self.get_logger().info(f'parameters set: {", ".join(names)}')
        grid_change = isinstance(raw, GridMap) and GRID_DEPENDENT.intersection(names)
        if raw is not None and (MAP_DEPENDENT.intersection(names) or grid_change):
            # The embedding depends on these: recompute on the current map.
            self._submit_map('current map with the new map parameters')
        self._diag_trigger.trigger()

    # ------------------------------------------------------------------ inputs
    def _on_map(self, msg: PolygonStamped) -> None:
        boundary, obstacles, frame = decode_polygon_map(msg)
        with self._lock:
            self._raw_map = (boundary, obstacles, frame)
        self._submit_map('new map')

    def _on_grid(self, msg: OccupancyGrid) -> None:
        info = msg.info
        frame = msg.header.frame_id
        try:
            cells = np.asarray(msg.data, dtype=np.int8)
            if info.width * info.height != cells.size or cells.size == 0:
                raise InvalidMapError(
                    f'occupancy grid: {cells.size} cells in data, but info says '
                    f'{info.width}x{info.height}')
            origin = info.origin
            grid = GridMap(cells=cells.reshape(info.height, info.width),
                           resolution=float(info.resolution),
                           origin=(float(origin.position.x), float(origin.position.y),
                                   quaternion_to_yaw(origin.orientation)),
                           frame_id=frame)
        except Exception as err:  # noqa: B902 - bad input must never kill the node
            reason = str(err) if isinstance(err, PlannerInputError) else f'internal error: {err!r}'
            self._reject_map('new occupancy grid', reason)
            return
        with self._lock:
            self._raw_map = grid
        self._submit_map('new occupancy grid')

    def _reject_map(self, what: str, reason: str) -> None:
        with self._lock:
            self._status['map state'] = f'invalid: {reason}'
            in_service = self._planner is not None
        keep = 'the previous map stays in service' if in_service else 'no map in service'
        self.get_logger().error(f'{what} rejected: {reason} ({keep})')
        self._diag_trigger.trigger()

    def _grid_job(self, grid: GridMap, settings: Settings):
        """Return a function that converts the grid into a PolygonMap (run by the worker)."""
        frame = grid.frame_id or settings.frame_id

        def build() -> PolygonMap:
            t0 = time.perf_counter()
            polygons = grid_to_polygons(grid.cells, grid.resolution, grid.origin,
                                        free_threshold=settings.free_threshold,
                                        min_obstacle_area=settings.min_obstacle_area)
            pmap = PolygonMap.from_rings(polygons.boundary, polygons.obstacles,
                                         robot_radius=settings.map_params.robot_radius,
                                         max_map_vertices=settings.map_params.max_map_vertices,
                                         frame_id=frame)
            height, width = grid.cells.shape
            self.get_logger().info(
                f'occupancy grid {width}x{height} at {grid.resolution:g} m converted in '
                f'{time.perf_counter() - t0:.3f} s: {polygons.summary()}; free space '
                f'{pmap.num_vertices} vertices, {pmap.num_obstacles} obstacles, frame '
                f'"{frame}": precomputing')
            return pmap
        return build

    def _submit_map(self, what: str) -> None:
        """Validate the current map and hand it to the worker (superseding older ones)."""
        with self._lock:
            raw = self._raw_map
            settings = self._settings
        if isinstance(raw, GridMap):
            # Converting a large grid takes a while: the worker does it, not the executor.
            with self._lock:
                self._map_generation += 1
                self._map_job = (self._map_generation, self._grid_job(raw, settings),
                                 settings.map_params)
                self._precomputing = True
                self._status['map state'] = 'precomputing occupancy grid'
                self._wake.notify_all()
            height, width = raw.cells.shape
            self.get_logger().info(f'{what}: {width}x{height} cells at {raw.resolution:g} m, '
                                   f'converting to polygons')
            self._diag_trigger.trigger()
            return
        boundary, obstacles, frame = raw
        frame = frame or settings.frame_id
        try:
            pmap = PolygonMap.from_rings(boundary, obstacles,
                                         robot_radius=settings.map_params.robot_radius,
                                         max_map_vertices=settings.map_params.max_map_vertices,
                                         frame_id=frame)
        except Exception as err:  # noqa: B902 - bad input must never kill the node
            reason = str(err) if isinstance(err, PlannerInputError) else f'internal error: {err!r}'
            self._reject_map(what, reason)
            return
        with self._lock:
            self._map_generation += 1
            self._map_job = (self._map_generation, pmap, settings.map_params)
            self._precomputing = True
            self._status['map state'] = f'precomputing {STAGES[0]}'
            self._wake.notify_all()
        self.get_logger().info(
            f'{what}: {pmap.num_vertices} free-space vertices, {pmap.num_obstacles} obstacles, '
            f'frame "{frame}": precomputing')
        self._diag_trigger.trigger()

    def _on_goals(self, msg: PoseArray) -> None:
        # Only queue here so the subscription drains bursts quickly; the worker plans.
        dropped = []
        with self._lock:
            waiting = self._planner is None or self._precomputing
            limit = self._settings.max_pending_requests if waiting else MAX_QUEUED_REQUESTS
            while len(self._requests) >= limit:
                dropped.append(self._requests.popleft())
            self._requests.append(msg)
            self._status['pending requests'] = len(self._requests)
            self._status['dropped requests'] += len(dropped)
            self._wake.notify_all()
        for old in dropped:
            self.get_logger().warning(
                f'request stamped {_stamp_text(old)} dropped: more than max_pending_requests='
                f'{limit} requests are waiting for a map')
        if waiting:
            self.get_logger().info(
                f'request stamped {_stamp_text(msg)} ({len(msg.poses)} goals) queued until a '
                f'map is ready')
        self._diag_trigger.trigger()

    # ------------------------------------------------------------------ worker
    def _work(self) -> None:
        """Worker loop: run the newest map's precompute, else answer the oldest request."""
        while True:
            with self._lock:
                while not self._stop and self._map_job is None and not (
                        self._requests and self._planner is not None
                        and not self._precomputing):
                    self._wake.wait()
                if self._stop:
                    return
                job, request = self._map_job, None
                if job is not None:
                    self._map_job = None
                else:
                    request = self._requests.popleft()
                    self._status['pending requests'] = len(self._requests)
                    planner, settings = self._planner, self._settings
            try:
                if job is not None:
                    self._precompute(*job)
                else:
                    self._answer(request, planner, settings)
            except Exception:  # noqa: B902 - a bug must not stop the worker
                self.get_logger().error(f'internal error in the worker:\n'
                                        f'{traceback.format_exc()}')

    def _is_stale(self, generation: int) -> bool:
        return self._stop or generation != self._map_generation

    def _precompute(self, generation: int, pmap: Any, map_params: MapParams) -> None:
        """Precompute a map (loading it from the cache if there) and put it in service.

        ``pmap`` is a :class:`PolygonMap`, or a function building one (an occupancy grid).
        """
        log = self.get_logger()
        with self._lock:
            cache_dir = self._settings.cache_dir
        cache = PrecomputeCache(cache_dir, warn=log.warning) if cache_dir else None
        cache_state = 'disabled'

        def progress(stage: str, seconds: float, info: dict) -> None:
            details = ', '.join(f'{k}={v:.4g}' if isinstance(v, float) else f'{k}={v}'
                                for k, v in info.items())
            log.info(f'precompute {stage}: {seconds:.3f} s ({details})')
            following = _next_stage(stage)
            with self._lock:
                if generation == self._map_generation and following is not None:
                    self._status['map state'] = f'precomputing {following}'
            self._diag_trigger.trigger()

        failure = None
        try:
            with _PRECOMPUTE_LOCK:
                if self._is_stale(generation):
                    raise PrecomputeCancelled('superseded before it started')
                if callable(pmap):
                    pmap = pmap()
                    if self._is_stale(generation):
                        raise PrecomputeCancelled('superseded after the grid conversion')
                planner = cache.load(pmap, map_params) if cache is not None else None
                if planner is not None:
                    cache_state = f'loaded {cache.path(pmap, map_params).name}'
                    log.info(f'precompute loaded from the cache '
                             f'{cache.path(pmap, map_params)} in '
                             f'{planner.precompute_seconds:.3f} s')
                else:
                    planner = TourPlanner.precompute(
                        pmap, map_params, progress=progress,
                        cancelled=lambda: self._is_stale(generation))
                    if cache is not None:
                        saved = cache.save(planner)
                        cache_state = f'saved {saved.name}' if saved else 'write failed'
        except PrecomputeCancelled as err:
            log.info(f'precompute of a superseded map abandoned ({err})')
            return
        except PlannerInputError as err:
            failure = str(err)
        except Exception as err:  # noqa: B902 - report, keep the old map
            log.error(f'precompute failed:\n{traceback.format_exc()}')
            failure = f'internal error: {err!r}'

        with self._lock:
            if self._is_stale(generation):
                stale = True
            else:
                stale = False
                self._precomputing = False
                if failure is not None:
                    self._status['map state'] = f'invalid: {failure}'
                else:
                    self._planner = planner
                    self._status.update({
                        'map state': 'ready', 'map frame': pmap.frame_id,
                        'map vertices': pmap.num_vertices, 'map obstacles': pmap.num_obstacles,
                        'embedding dim': map_params.embedding_dim, 'stress': planner.stress,
                        'precompute cache': cache_state,
                        'precompute seconds': planner.precompute_seconds,
                        'precompute timings': ', '.join(
                            f'{k}={v:.3f}' for k, v in planner.timings.items())})
                settings = self._settings
                replan = self._last_answered if settings.replan_on_map_change else None
                in_service = self._planner is not None
                self._wake.notify_all()
        if stale:
            # A newer map arrived after the last cancellation poll: never use this result.
            log.info('precompute result of a superseded map discarded')
            return
        self._diag_trigger.trigger()
        if failure is not None:
            keep = 'the previous map stays in service' if in_service else 'no map in service'
            log.error(f'map rejected: {failure} ({keep})')
            return
        log.info(f'map ready: {pmap.num_vertices} vertices, {pmap.num_obstacles} obstacles, '
                 f'embedding dim {map_params.embedding_dim}, stress {planner.stress:.4f}, '
                 f'precompute {planner.precompute_seconds:.3f} s')
        self._publish_markers(planner)
        if replan is not None:
            self._answer(replan, planner, settings, replan=True)

    def _answer(self, request: PoseArray, planner: TourPlanner, settings: Settings,
                replan: bool = False) -> None:
        """Plan one request and publish tour, tour_path and tour_order (or reject it)."""
        label = f'request stamped {_stamp_text(request)}'
        if replan:
            label = f're-plan of {label} on the new map'
        frame = planner.map.frame_id
        n = len(request.poses)
        try:
            if request.header.frame_id not in ('', frame):
                raise InvalidGoalsError(
                    f'poses 0..{n - 1} are in frame "{request.header.frame_id}", not in the map '
                    f'frame "{frame}" (no tf here)')
            tour = planner.plan(pose_array_to_xy(request), settings.solver_params)
        except Exception as err:  # noqa: B902 - bad input must never kill the node
            if isinstance(err, PlannerInputError):
                reason = str(err)
            else:
                reason = f'internal error: {err!r}'
                self.get_logger().error(traceback.format_exc())
            with self._lock:
                self._status.update({'last request': f'rejected: {reason}', 'goals': n,
                                     'tour length': float('nan'),
                                     'plan seconds': float('nan'), 'plan timings': ''})
                self._status['rejected requests'] += 1
            self.get_logger().warning(f'{label} rejected: {reason}')
            self._diag_trigger.trigger()
            return

        header = make_header(frame, request.header.stamp)
        order = [int(i) for i in tour.order]
        visit = order + [order[0]] if settings.return_to_start else order
        poses = []
        for i in visit:
            pose = Pose()
            pose.position.x, pose.position.y = (float(v) for v in tour.goals[i])
            pose.position.z = request.poses[i].position.z
            pose.orientation = request.poses[i].orientation
            poses.append(pose)
        path = tour.path if settings.return_to_start else _open_path(tour)
        if self._stop:
            return
        # tour last: a caller waiting for ``tour`` then has the other two as well.
        self._order_pub.publish(order_to_msg(order))
        self._tour_path_pub.publish(polyline_to_path(path, header))
        self._tour_pub.publish(poses_to_path(poses, header))
        self._publish_markers(planner, tour, path)
        with self._lock:
            self._last_answered = request
            self._status.update({
                'last request': 'ok', 'goals': n, 'tour length': tour.length,
                'plan seconds': tour.plan_seconds,
                'plan timings': ', '.join(f'{k}={v:.3f}' for k, v in tour.timings.items())})
            self._status['answered requests'] += 1
        self.get_logger().info(f'{label}: {n} goals, tour length {tour.length:.3f}, planned in '
                               f'{tour.plan_seconds:.3f} s')
        self._diag_trigger.trigger()

    # ------------------------------------------------------------------ markers
    def _publish_markers(self, planner: TourPlanner, tour: Tour | None = None,
                         path: np.ndarray | None = None) -> None:
        """Publish the complete RViz picture: the map in service, and the tour if given."""
        pmap = planner.map
        try:
            msg = build_markers(
                pmap.frame_id, self.get_clock().now().to_msg(),
                boundaries=[np.asarray(c.exterior.coords)[:-1] for c in pmap.components],
                obstacles=[np.asarray(h.coords)[:-1] for c in pmap.components
                           for h in c.interiors],
                goals=None if tour is None else tour.goals,
                order=None if tour is None else tour.order, tour_path=path,
                scale=pmap.scale)
            self._markers_pub.publish(msg)
        except Exception:  # noqa: B902 - a display problem must not lose the answer
            self.get_logger().error(f'markers not published:\n{traceback.format_exc()}')

    # ------------------------------------------------------------------ diagnostics
    def diagnostics_status(self) -> DiagnosticStatus:
        """Return the node's current ``DiagnosticStatus`` (what ``/diagnostics`` carries)."""
        with self._lock:
            status = dict(self._status)
        map_state, last = status['map state'], status['last request']
        warn = map_state.startswith('invalid') or last.startswith('rejected')
        name = self.get_fully_qualified_name()
        values = [KeyValue(key=k, value=f'{v:.6g}' if isinstance(v, float) else str(v))
                  for k, v in status.items()]
        return DiagnosticStatus(
            level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
            name=f'{name}: planner', hardware_id=name,
            message=f'map {map_state}; last request {last}', values=values)

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[self.diagnostics_status()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    # ------------------------------------------------------------------ shutdown
    def destroy_node(self) -> None:
        """Stop the worker (a running precompute is cancelled), then destroy the node."""
        with self._lock:
            self._stop = True
            self._wake.notify_all()
        self._worker.join(WORKER_JOIN_SECONDS)
        if self._worker.is_alive():
            self.get_logger().warning('worker still busy at shutdown; not waiting for it')
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Run the node until Ctrl-C or an external shutdown; return the exit code (0 = clean)."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = TspMdsPlannerNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (PlannerInputError, InvalidParameterValueException) as err:
        # Invalid start-up parameters (e.g. from the params file): say why and fail.
        print(f'{NODE_NAME}: invalid parameters: {err}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
