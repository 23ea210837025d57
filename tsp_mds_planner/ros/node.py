"""ROS 2 node ``tsp_mds_planner``: polygon map in, ordered multi-goal tours out.

Wiring only: parameters go to a :class:`~tsp_mds_planner.service.PlannerService` (the ROS-free
scheduler that owns the map life cycle, the threads, queueing, replanning and the cache),
messages become its map sources and requests, its results become messages.

- ``polygon_map`` (``geometry_msgs/msg/PolygonStamped``, reliable + transient_local, depth 1),
  or ``map`` (``nav_msgs/msg/OccupancyGrid``, as map_server publishes it, or a costmap) when
  ``map_topic_type`` is ``occupancy_grid``: each message goes to the service's map life cycle
  (an unchanged map is not prepared again).
- ``goals`` (``geometry_msgs/msg/PoseArray``): each message is one request, pose 0 is the start.
- ``plan_tour`` (service and action ``tsp_mds_planner_interfaces/PlanTour``, see
  :mod:`.plan_tour`): a request with a reply (error codes), start pose, end mode, per-request
  refine and unreachable-goal handling; the action adds feedback and cancel.
- ``tour`` / ``tour_path`` (``nav_msgs/msg/Path``, reliable + transient_local) and
  ``tour_order`` (``std_msgs/msg/Int32MultiArray``): the answer, stamped with the request's
  stamp, in the map frame.
- ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``): on every change and at 1 Hz.
- ``~/markers`` (``visualization_msgs/msg/MarkerArray``, reliable + transient_local): the free
  space outline, the last answered goals with their visit index, and the tour.
"""

from __future__ import annotations

import sys
import traceback
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseArray
from nav_msgs.msg import OccupancyGrid, Path
import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Int32MultiArray
from visualization_msgs.msg import MarkerArray

from . import parameters
from .diagnostics import diagnostic_status
from .markers import build_markers
from .messages import (decode_grid_message, decode_polygon_map, DIAGNOSTICS_QOS, GOALS_QOS,
                       make_header, MAP_QOS, MARKERS_QOS, order_to_msg, polyline_to_path,
                       pose_array_to_xy, poses_to_path, quaternion_to_yaw, stamp_nanoseconds,
                       TOUR_QOS, tour_poses)
from .plan_tour import INTERFACES_AVAILABLE, PLAN_TOUR, PlanTourServer
from ..cache import default_cache_dir
from ..geometry.rings import exterior, interiors
from ..params import GridParams, MapParams, NodeParams, PARAMETER_SETS, ServiceParams
from ..params import SolverParams
from ..planner import Tour, TourPlanner
from ..service import (GridSource, Overflow, PlannerService, PlanRequest, PlanResult,
                       PolygonSource, stamp_text)
from ..tools.warmup import start_warm_up

NODE_NAME = 'tsp_mds_planner'
#: Seconds ``destroy_node`` waits for the service's threads (stop is polled inside stages).
STOP_SECONDS = 1.0


def _stamp_text(msg: Any) -> str:
    return stamp_text(stamp_nanoseconds(msg.header.stamp))


class TspMdsPlannerNode(Node):
    """The ``tsp_mds_planner`` node (see the module docstring for topics and behaviour)."""

    def __init__(self, **kwargs: Any) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (context, overrides...).

        Raises :class:`~tsp_mds_planner.errors.InvalidParameterError` for invalid start-up
        parameters.
        """
        super().__init__(NODE_NAME, **kwargs)
        # cache_dir's default honours $TSP_MDS_PLANNER_CACHE_DIR at construction time.
        parameters.declare(self, PARAMETER_SETS, {'cache_dir': default_cache_dir()})
        self._node_params = parameters.read(self, NodeParams)
        self.add_on_set_parameters_callback(parameters.validator(self, PARAMETER_SETS))
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._tour_pub = self.create_publisher(Path, 'tour', TOUR_QOS)
        self._tour_path_pub = self.create_publisher(Path, 'tour_path', TOUR_QOS)
        self._order_pub = self.create_publisher(Int32MultiArray, 'tour_order', TOUR_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, '~/markers', MARKERS_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._diag_trigger = self.create_guard_condition(self._publish_diagnostics)
        self.create_timer(1.0, self._publish_diagnostics)

        log = self.get_logger()
        # Load (or compile) the numba kernels now, beside the executor, not at the first map.
        start_warm_up(on_done=lambda report: self._log('info', report.summary()),
                      on_error=lambda err: self._log('warning', f'numba warm-up failed: {err}'),
                      cancelled=lambda: not self.context.ok())
        self._service = PlannerService(
            parameters.read(self, MapParams), parameters.read(self, GridParams),
            parameters.read(self, SolverParams), parameters.read(self, ServiceParams),
            default_frame=self._node_params.frame_id, on_status=self._diag_trigger.trigger,
            on_map_ready=self._publish_markers,
            on_event=self._log)
        if self._node_params.map_topic_type == 'occupancy_grid':
            map_topic = 'map'
            # Serialized: the cells are read in place (decode_grid_message), not converted.
            self.create_subscription(OccupancyGrid, map_topic, self._on_grid, MAP_QOS, raw=True)
        else:
            map_topic = 'polygon_map'
            self.create_subscription(PolygonStamped, map_topic, self._on_map, MAP_QOS)
        self.create_subscription(PoseArray, 'goals', self._on_goals, GOALS_QOS)
        self._plan_tour = None
        requests = self.resolve_topic_name('goals')
        if INTERFACES_AVAILABLE:
            self._plan_tour = PlanTourServer(
                self, self._service, lambda: self._node_params.map_wait_timeout,
                result_timeout=self._node_params.result_timeout)
            requests += (f', service and action '
                         f'{self.resolve_service_name(PLAN_TOUR)}')
        else:
            log.warning('tsp_mds_planner_interfaces is not installed: no plan_tour service '
                        'or action (topics only; see the README, "Installing")')
        log.info(f'ready: waiting for a map on {self.resolve_topic_name(map_topic)} and '
                 f'requests on {requests}')
        self._publish_diagnostics()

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
    def service(self) -> PlannerService:
        """The scheduler behind the node."""
        return self._service

    # ------------------------------------------------------------------ parameters
    def _apply_parameters(self, changes: list[Parameter]) -> None:
        self._node_params = parameters.read(self, NodeParams)
        self._service.configure(
            map_params=parameters.read(self, MapParams),
            grid_params=parameters.read(self, GridParams),
            solver_params=parameters.read(self, SolverParams),
            service_params=parameters.read(self, ServiceParams),
            default_frame=self._node_params.frame_id)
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

    def _on_goals(self, msg: PoseArray) -> None:
        # Only queue here, so a burst is drained quickly; the service's lanes plan (ordered: the
        # answers are published in arrival order).
        self._service.submit(PlanRequest(
            goals=pose_array_to_xy(msg), tag=f'stamped {_stamp_text(msg)}',
            frame_id=msg.header.frame_id, overflow=Overflow.DROP_OLDEST, replan=True,
            ordered=True,
            end_mode='closed' if self._node_params.return_to_start else 'open',
            on_done=lambda result: self._publish_result(msg, result)))

    # ------------------------------------------------------------------ outputs
    def _publish_result(self, request: PoseArray, result: PlanResult) -> None:
        """Publish tour, tour_path and tour_order of a planned request (a lane's thread)."""
        if not result.ok:
            return  # the service logged why; diagnostics show it
        tour, planner = result.tour, result.planner
        header = make_header(planner.map.frame_id, request.header.stamp)
        order = [int(i) for i in tour.order]
        poses = tour_poses(tour, request.poses)
        path = tour.path
        try:
            # tour last: a caller waiting for ``tour`` then has the other two as well.
            self._order_pub.publish(order_to_msg(order))
            self._tour_path_pub.publish(polyline_to_path(path, header))
            self._tour_pub.publish(poses_to_path(poses, header))
        except Exception:  # noqa: B902 - report, unless the node is shutting down
            self._report_publish_error('tour')
            return
        self._publish_markers(planner, tour, path)

    def _publish_markers(self, planner: TourPlanner, tour: Tour | None = None,
                         path: np.ndarray | None = None) -> None:
        """Publish the complete RViz picture: the map in service, and the tour if given."""
        pmap = planner.map
        try:
            self._markers_pub.publish(build_markers(
                pmap.frame_id, self.get_clock().now().to_msg(),
                boundaries=[exterior(c) for c in pmap.components],
                obstacles=[h for c in pmap.components for h in interiors(c)],
                goals=None if tour is None else tour.goals,
                order=None if tour is None else tour.order, tour_path=path,
                scale=pmap.scale))
        except Exception:  # noqa: B902 - a display problem must not lose the answer
            self._report_publish_error('markers')

    def _report_publish_error(self, what: str) -> None:
        # At shutdown the context goes away under the worker's feet: nothing to report then.
        if self.context.ok():
            self.get_logger().error(f'{what} not published:\n{traceback.format_exc()}')

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[diagnostic_status(
            self._service.status(), self.get_fully_qualified_name(),
            self._node_params.map_topic_type)])
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self._diag_pub.publish(msg)
        except Exception:  # noqa: B902 - a status trigger can race the context's shutdown
            self._report_publish_error('diagnostics')

    def destroy_node(self) -> None:
        """Stop the service (a running precompute or plan is cancelled), then the node."""
        if not self._service.stop(STOP_SECONDS):
            self.get_logger().warning('planner threads still busy at shutdown; not waiting')
        if self._plan_tour is not None:
            self._plan_tour.destroy()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Run the node until Ctrl-C or an external shutdown; return the exit code (0 = clean)."""
    return parameters.run(NODE_NAME, TspMdsPlannerNode, args)


if __name__ == '__main__':
    sys.exit(main())
