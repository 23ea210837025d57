"""
ROS 2 node ``tsp_mds_planner``: polygon map in, ordered multi-goal tours out.

Wiring only: parameters go to a :class:`~tsp_mds_planner.service.PlannerService` (the ROS-free
scheduler that owns the map life cycle, the threads, queueing, replanning and the cache),
messages become its map sources and requests, its results become messages.

- ``polygon_map`` (``geometry_msgs/msg/PolygonStamped``, reliable + transient_local, depth 1),
  or ``map`` (``nav_msgs/msg/OccupancyGrid``, as map_server publishes it, or a costmap) when
  ``map_topic_type`` is ``occupancy_grid``: each message goes to the service's map life cycle
  (an unchanged map is not prepared again).
- The request servers (:mod:`.request_servers`): the ``goals`` topic with its answers on
  ``tour``, ``tour_path``, ``tour_waypoints`` and ``tour_order`` (:mod:`.goals_topic`), the
  ``plan_tour`` service and action (:mod:`.plan_tour`), and the ``plan_fleet`` service and
  action, several robots' tours (:mod:`.plan_fleet`).
- The robot's pose (``robot_base_frame`` in TF, else ``robot_pose_topic``) and TF for goals in
  other frames (:mod:`.robot_pose`).
- ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``): on every change and at 1 Hz.
- ``~/markers`` (``visualization_msgs/msg/MarkerArray``, reliable + transient_local): the free
  space outline, the last answered goals with their visit index, and the tour (a goals-topic
  answer's, or a ``plan_fleet`` answer's tours, one colour per robot).

With ``lifecycle: true`` it is a managed node (``rclpy.lifecycle``), as Nav2's servers are:
*configure* reads and checks the parameters (a bad one fails the transition), starts the
scheduler, the diagnostics and the robot's pose and subscribes to the map, so the first map is
prepared before *activate*; *activate* starts the request servers and the published topics;
*deactivate* stops them (requests in flight are cancelled, a ``plan_tour`` or ``plan_fleet``
request then gets INACTIVE); *cleanup* and *shutdown* release everything. There is no bond (not
on PyPI): use ``bond_timeout: 0.0`` in ``nav2_lifecycle_manager``. The plain node (the default)
runs the same steps, configure and activate, at once.
"""

from __future__ import annotations

import sys
import threading
import traceback
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.lifecycle.node import LifecycleNodeMixin
from rclpy.node import Node
from rclpy.parameter import Parameter
from visualization_msgs.msg import MarkerArray

from . import parameters
from .diagnostics import diagnostic_status
from .goals_topic import GoalsTopicServer
from .markers import build_markers
from .messages import (decode_grid_message, decode_polygon_map, DIAGNOSTICS_QOS, MAP_QOS,
                       MARKERS_QOS, quaternion_to_yaw, stamp_nanoseconds)
from .plan_fleet import FLEET_INTERFACES_AVAILABLE, PLAN_FLEET, PlanFleetServer
from .plan_tour import INTERFACES_AVAILABLE, PLAN_TOUR, PlanTourServer
from .request_servers import RequestContext, RequestServer
from .robot_pose import RequestFrames, TF_AVAILABLE
from ..cache import default_cache_dir
from ..errors import InvalidParameterError
from ..geometry.rings import exterior, interiors
from ..params import GridParams, MapParams, NodeParams, PARAMETER_SETS, ServiceParams
from ..params import SolverParams, specs
from ..planner import FleetTour, Tour, TourPlanner
from ..service import GridSource, PlannerService, PolygonSource
from ..tools.warmup import start_warm_up

NODE_NAME = 'tsp_mds_planner'
#: Seconds ``destroy_node`` and cleanup wait for the service's threads (stop is polled inside
#: stages).
STOP_SECONDS = 1.0

SUCCESS, FAILURE, ERROR = (TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE,
                           TransitionCallbackReturn.ERROR)


def request_servers(context: RequestContext) -> list[RequestServer]:
    """
    Return the node's request servers.

    The goals topic, and where the interfaces are built the ``plan_tour`` and ``plan_fleet``
    services and actions.
    """
    servers: list[RequestServer] = [GoalsTopicServer(context)]
    if INTERFACES_AVAILABLE:
        servers.append(PlanTourServer(context))
    if FLEET_INTERFACES_AVAILABLE:
        servers.append(PlanFleetServer(context))
    return servers


def _lifecycle_requested(node: Node) -> bool:
    """
    Return the ``lifecycle`` parameter as given at start-up.

    It decides how the node is built, so it is read before the parameters are declared.
    """
    (spec,) = [s for s in specs(NodeParams) if s.name == 'lifecycle']
    given = node._parameter_overrides.get(spec.name)
    return spec.coerce(given.value) if given is not None else spec.default


class TspMdsPlannerNode(LifecycleNode):
    """
    The ``tsp_mds_planner`` node (see the module docstring for topics and behaviour).

    A :class:`rclpy.lifecycle.LifecycleNode` whose lifecycle services exist only with
    ``lifecycle: true``; without, it is configured and activated in the constructor.
    """

    def __init__(self, **kwargs: Any) -> None:
        """
        Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (context, overrides...).

        Raises :class:`~tsp_mds_planner.errors.InvalidParameterError` for invalid start-up
        parameters of the plain node, and for an invalid ``lifecycle``.
        """
        Node.__init__(self, NODE_NAME, **kwargs)
        managed = _lifecycle_requested(self)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=managed)
        self._managed = managed
        # cache_dir's default honours $TSP_MDS_PLANNER_CACHE_DIR at construction time. A bad
        # start-up value fails the plain node now, the lifecycle node's configure later.
        self._refused = parameters.declare(self, PARAMETER_SETS,
                                           {'cache_dir': default_cache_dir()}, strict=not managed)
        self._node_params = parameters.read(self, NodeParams)
        self.add_on_set_parameters_callback(parameters.validator(
            self, PARAMETER_SETS, lambda values: self._check_topic(values['robot_pose_topic'])))
        self.add_post_set_parameters_callback(self._apply_parameters)
        # Load (or compile) the numba kernels now, beside the executor, not at the first map.
        start_warm_up(on_done=lambda report: self._log('info', report.summary()),
                      on_error=lambda err: self._log('warning', f'numba warm-up failed: {err}'),
                      cancelled=lambda: not self.context.ok())

        self._service: PlannerService | None = None
        self._frames: RequestFrames | None = None
        self._servers: list[RequestServer] = []
        self._configured_entities: list[tuple[str, Any]] = []  # (kind, entity) to destroy
        self._diag_pub: Any = None
        self._diag_trigger: Any = None
        self._map_topic = ''
        # Guards the markers publisher, used from the service's threads.
        self._markers_lock = threading.Lock()
        self._markers_pub: Any = None
        self._failure = ''
        if managed:
            self.get_logger().info('lifecycle node: unconfigured, waiting for configure')
            return
        configured = self.trigger_configure()
        if configured == FAILURE:
            raise InvalidParameterError(self._failure)
        if configured != SUCCESS:
            raise RuntimeError(self._failure)
        self.trigger_activate()

    def _log(self, level: str, text: str) -> None:
        # One call site per severity: rclpy refuses to log with two severities from one line.
        log = self.get_logger()
        if level == 'error':
            log.error(text)
        elif level == 'warning':
            log.warning(text)
        elif level == 'debug':
            log.debug(text)
        else:
            log.info(text)

    @property
    def service(self) -> PlannerService | None:
        """Return the scheduler behind the node (None while unconfigured)."""
        return self._service

    @property
    def servers(self) -> list[RequestServer]:
        """Return the request servers; empty while unconfigured."""
        return list(self._servers)

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """
        Read and check the parameters, start the parts and create the request servers.

        The parts: the scheduler, diagnostics, robot pose and map subscription; the request servers
        are still inactive.
        """
        try:
            self._configure()
        except InvalidParameterError as err:
            self._failure = f'configure failed: {err}' if self._managed else str(err)
            if self._managed:
                self.get_logger().error(self._failure)
            self._release()
            return FAILURE
        except Exception:  # noqa: B902 - a bug: report it, release what was made
            self.get_logger().error(f'configure failed:\n{traceback.format_exc()}')
            self._failure = 'configure failed (see the log)'
            self._release()
            return ERROR
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start serving: the request servers and the published topics."""
        with self._markers_lock:
            self._markers_pub = self.create_publisher(MarkerArray, '~/markers', MARKERS_QOS)
        for server in self._servers:
            server.activate()
        planner = self._service.planner
        if planner is not None:
            self._publish_markers(planner)
        requests = self.resolve_topic_name('goals')
        if INTERFACES_AVAILABLE:
            requests += f', services and actions {self.resolve_service_name(PLAN_TOUR)}'
            if FLEET_INTERFACES_AVAILABLE:
                requests += f' and {self.resolve_service_name(PLAN_FLEET)}'
        else:
            self.get_logger().warning(
                'tsp_mds_planner_interfaces is not installed: no plan_tour service or action '
                '(topics only; see the README, "Installing")')
        topic = f'topic {self._frames.robot_pose_topic}'
        pose = (f'TF {self._map_frame()} -> {self._node_params.robot_base_frame}, else {topic}'
                if TF_AVAILABLE else f'{topic} (no TF here)')
        self.get_logger().info(
            f'ready: waiting for a map on {self.resolve_topic_name(self._map_topic)} and '
            f'requests on {requests}; the robot pose from {pose}')
        self._publish_diagnostics()
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop serving (requests in flight are cancelled; plan_tour answers INACTIVE)."""
        self._deactivate()
        self.get_logger().info('deactivated: requests are answered INACTIVE')
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything configure made."""
        self._release()
        self.get_logger().info('cleaned up: unconfigured')
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything, from any state."""
        self._deactivate()
        self._release()
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything; the node goes back to unconfigured."""
        self._deactivate()
        self._release()
        return SUCCESS

    def _configure(self) -> None:
        if self._refused:
            raise InvalidParameterError('; '.join(self._refused.values()))
        settings = self._node_params = parameters.read(self, NodeParams)
        self._check_topic(settings.robot_pose_topic)
        map_params = parameters.read(self, MapParams)
        grid_params = parameters.read(self, GridParams)
        solver_params = parameters.read(self, SolverParams)
        service_params = parameters.read(self, ServiceParams)

        diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._diag_trigger = self.create_guard_condition(self._publish_diagnostics)
        self._configured_entities += [
            ('publisher', diag_pub), ('guard_condition', self._diag_trigger),
            ('timer', self.create_timer(1.0, self._publish_diagnostics))]
        self._diag_pub = diag_pub
        self._service = PlannerService(
            map_params, grid_params, solver_params, service_params,
            default_frame=settings.frame_id, on_status=self._diag_trigger.trigger,
            on_map_ready=self._publish_markers, on_event=self._log)
        self._frames = RequestFrames(self, self._map_frame, settings.robot_pose_topic)
        if settings.map_topic_type == 'occupancy_grid':
            self._map_topic = 'map'
            # Serialized: the cells are read in place (decode_grid_message), not converted.
            subscription = self.create_subscription(OccupancyGrid, self._map_topic,
                                                    self._on_grid, MAP_QOS, raw=True)
        else:
            self._map_topic = 'polygon_map'
            subscription = self.create_subscription(PolygonStamped, self._map_topic,
                                                    self._on_map, MAP_QOS)
        self._configured_entities.append(('subscription', subscription))
        self._servers = request_servers(RequestContext(
            node=self, service=self._service, frames=self._frames,
            settings=lambda: self._node_params,
            show_tour=lambda planner, tour: self._publish_markers(planner, tour)))
        if self._managed:
            self.get_logger().info(f'configured: subscribed to '
                                   f'{self.resolve_topic_name(self._map_topic)}; inactive')

    def _deactivate(self) -> None:
        for server in self._servers:
            server.deactivate()
        with self._markers_lock:
            if self._markers_pub is not None:
                self.destroy_publisher(self._markers_pub)
            self._markers_pub = None

    def _release(self) -> None:
        """Destroy what configure made (in reverse order; safe to call twice)."""
        for server in reversed(self._servers):
            server.destroy()
        self._servers = []
        if self._service is not None and not self._service.stop(STOP_SECONDS):
            self.get_logger().warning('planner threads still busy; not waiting')
        self._service = None
        if self._frames is not None:
            self._frames.destroy()
        self._frames = None
        for kind, entity in reversed(self._configured_entities):
            getattr(self, f'destroy_{kind}')(entity)
        self._configured_entities = []
        self._diag_pub = self._diag_trigger = None

    def _check_topic(self, name: str) -> None:
        """Refuse a ``robot_pose_topic`` that is not a valid topic name."""
        try:
            self.resolve_topic_name(name)
        except RuntimeError as err:  # rcl's RCLError
            reason = str(err).removeprefix('failed to resolve name: ').split(', at ')[0]
            raise InvalidParameterError(f'robot_pose_topic {name!r} is not a topic name: '
                                        f'{reason}') from None

    def _map_frame(self) -> str:
        """Return the map frame: that of the map in service, before the first one ``frame_id``."""
        service = self._service
        planner = service.planner if service is not None else None
        return planner.map.frame_id if planner is not None else self._node_params.frame_id

    # ------------------------------------------------------------------ parameters
    def _apply_parameters(self, changes: list[Parameter]) -> None:
        for change in changes:
            self._refused.pop(change.name, None)  # a bad start-up value set right since
        self._node_params = settings = parameters.read(self, NodeParams)
        if self._service is not None:
            self._service.configure(
                map_params=parameters.read(self, MapParams),
                grid_params=parameters.read(self, GridParams),
                solver_params=parameters.read(self, SolverParams),
                service_params=parameters.read(self, ServiceParams),
                default_frame=settings.frame_id)
            self._frames.retarget(settings.robot_pose_topic)
        self.get_logger().info(f'parameters set: {", ".join(sorted(p.name for p in changes))}')

    # ------------------------------------------------------------------ inputs
    def _on_map(self, msg: PolygonStamped) -> None:
        boundary, obstacles, frame = decode_polygon_map(msg)
        self._service.submit_map(PolygonSource(boundary, tuple(obstacles), frame),
                                 stamp=stamp_nanoseconds(msg.header.stamp))

    def _on_grid(self, data: bytes) -> None:
        try:
            msg, cells = decode_grid_message(data)
        except RuntimeError as err:  # rclpy's RMWError for a malformed message
            self._service.report_invalid_map(f'new occupancy grid could not be read: {err}')
            return
        info = msg.info
        if info.width * info.height != cells.size or cells.size == 0:
            self._service.report_invalid_map(
                f'new occupancy grid: {cells.size} cells in data, but info says '
                f'{info.width}x{info.height}')
            return
        origin = info.origin
        self._service.submit_map(GridSource(
            cells=cells.reshape(info.height, info.width), resolution=float(info.resolution),
            origin=(float(origin.position.x), float(origin.position.y),
                    quaternion_to_yaw(origin.orientation)),
            frame_id=msg.header.frame_id), stamp=stamp_nanoseconds(msg.header.stamp))

    # ------------------------------------------------------------------ outputs
    def _publish_markers(self, planner: TourPlanner,
                         tour: Tour | FleetTour | None = None) -> None:
        """
        Publish the complete RViz picture.

        The map in service, and the tour (or a fleet's tours) if given.
        """
        if self._markers_pub is None:
            return  # not active: shown once activated
        pmap = planner.map
        fleet = isinstance(tour, FleetTour)
        try:
            msg = build_markers(
                pmap.frame_id, self.get_clock().now().to_msg(),
                boundaries=[exterior(c) for c in pmap.components],
                obstacles=[h for c in pmap.components for h in interiors(c)],
                goals=None if tour is None else tour.goals,
                order=None if tour is None or fleet else tour.order,
                tour_path=None if tour is None or fleet else tour.path,
                robots=[(t.order, t.path, t.start) for t in tour.tours] if fleet else None,
                scale=pmap.scale)
            with self._markers_lock:
                if self._markers_pub is not None:
                    self._markers_pub.publish(msg)
        except Exception:  # noqa: B902 - a display problem must not lose the answer
            self._report_publish_error('markers')

    def _report_publish_error(self, what: str) -> None:
        # At shutdown the context goes away under the worker's feet: nothing to report then.
        if self.context.ok():
            self.get_logger().error(f'{what} not published:\n{traceback.format_exc()}')

    def _publish_diagnostics(self) -> None:
        service = self._service
        if service is None:
            return  # cleaned up meanwhile
        msg = DiagnosticArray(status=[diagnostic_status(
            service.status(), self.get_fully_qualified_name(),
            self._node_params.map_topic_type)])
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self._diag_pub.publish(msg)
        except Exception:  # noqa: B902 - a status trigger can race the context's shutdown
            self._report_publish_error('diagnostics')

    def destroy_node(self) -> None:
        """Stop serving and the service (cancelling any precompute or plan), then the node."""
        self._deactivate()
        self._release()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Run the node until Ctrl-C or an external shutdown; return the exit code (0 = clean)."""
    return parameters.run(NODE_NAME, TspMdsPlannerNode, args)


if __name__ == '__main__':
    sys.exit(main())
