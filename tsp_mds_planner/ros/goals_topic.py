"""
The node's ``goals`` topic: one ``PoseArray`` per request, answers on four topics.

A request server of the node (:mod:`.request_servers`). While the node is active it
subscribes to ``goals`` (``geometry_msgs/msg/PoseArray``) and publishes each answer, stamped
with the request's stamp in the map frame (reliable + transient local), on

- ``tour_order`` (``std_msgs/msg/Int32MultiArray``): indices into the poses in visiting order;
- ``tour_path`` (``nav_msgs/msg/Path``): the full collision-free path;
- ``tour_waypoints`` (``nav_msgs/msg/Path``): the poses to drive through (the goals in visiting
  order, then the start again for a closed tour), each oriented along the path towards the next;
- ``tour`` (``nav_msgs/msg/Path``, last: a caller waiting for it has the others): the poses in
  visiting order from the start.

A request begins at pose 0, or at the robot's pose with ``start_from_robot``; it is closed or
open as ``return_to_start`` says. Requests are queued (the oldest dropped on overflow), answered
in arrival order, and the last one is re-planned when a map with new content goes into service.
A request nobody can answer (no robot pose, a frame without a transform) publishes nothing: the
scheduler logs it and the diagnostics show it.
"""

from __future__ import annotations

import threading
import traceback
from typing import Any

from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Path
from std_msgs.msg import Int32MultiArray

from .messages import (GOALS_QOS, make_header, order_to_msg, polyline_to_path, poses_to_path,
                       stamp_nanoseconds, tour_poses, TOUR_QOS, waypoint_poses)
from .request_servers import RequestContext, RequestRefused
from .robot_pose import MapPoses
from ..service import Overflow, PlanRequest, PlanResult, RequestHandle, stamp_text

#: Names of the answer topics, in the order they are published (``tour`` last).
ANSWER_TOPICS = ('tour_order', 'tour_path', 'tour_waypoints', 'tour')


class GoalsTopicServer:
    """The ``goals`` topic and its answer topics (see the module docstring)."""

    def __init__(self, context: RequestContext) -> None:
        """Serve nothing until :meth:`activate`."""
        self._context = context
        # Guards the subscription and the publishers: answers come from the scheduler's lanes.
        self._lock = threading.Lock()
        self._subscription: Any = None
        self._publishers: dict[str, Any] = {}
        # Submitted and not answered yet, cancelled on deactivate (a request's on_done comes
        # after its handle is done, so one answered at once is never added).
        self._in_flight: dict[PlanRequest, RequestHandle] = {}

    def activate(self) -> None:
        """Subscribe to ``goals`` and create the answer topics."""
        node = self._context.node
        with self._lock:
            self._publishers = {
                'tour_order': node.create_publisher(Int32MultiArray, 'tour_order', TOUR_QOS),
                **{name: node.create_publisher(Path, name, TOUR_QOS)
                   for name in ANSWER_TOPICS if name != 'tour_order'}}
            self._subscription = node.create_subscription(PoseArray, 'goals', self._on_goals,
                                                          GOALS_QOS)

    def deactivate(self) -> None:
        """
        Unsubscribe from ``goals``, destroy the answer topics and cancel the requests in flight.

        Answers still coming, such as a re-plan's, are dropped.
        """
        node = self._context.node
        with self._lock:
            if self._subscription is not None:
                node.destroy_subscription(self._subscription)
            for publisher in self._publishers.values():
                node.destroy_publisher(publisher)
            self._subscription, self._publishers = None, {}
            in_flight, self._in_flight = self._in_flight, {}
        for handle in in_flight.values():
            handle.cancel()

    def destroy(self) -> None:
        """Deactivate (nothing else is held)."""
        self.deactivate()

    def _on_goals(self, msg: PoseArray) -> None:
        # Only queue here, so a burst is drained quickly; the service's lanes plan (ordered: the
        # answers are published in arrival order).
        context = self._context
        settings = context.settings()
        tag = f'stamped {stamp_text(stamp_nanoseconds(msg.header.stamp))}'
        try:
            poses = context.place(msg, robot_start=settings.start_from_robot)
        except RequestRefused as refusal:
            context.refuse(msg, refusal, tag=tag)
            return
        handle = context.submit(poses, tag=tag, overflow=Overflow.DROP_OLDEST, replan=True,
                                ordered=True,
                                end_mode='closed' if settings.return_to_start else 'open',
                                on_done=lambda result: self._publish(msg, poses, result))
        with self._lock:
            if not handle.done():
                self._in_flight[handle.request] = handle

    def _publish(self, request: PoseArray, poses: MapPoses, result: PlanResult) -> None:
        """Publish the answer of a planned request (a lane's thread)."""
        with self._lock:
            self._in_flight.pop(result.request, None)
        if not result.ok:
            return  # the service logged why; diagnostics show it
        tour = result.tour
        header = make_header(result.planner.map.frame_id, request.header.stamp)
        messages = {
            'tour_order': order_to_msg(tour.order),
            'tour_path': polyline_to_path(tour.path, header),
            'tour_waypoints': poses_to_path(waypoint_poses(tour, poses.goals, poses.start),
                                            header),
            'tour': poses_to_path(tour_poses(tour, poses.goals, poses.start), header)}
        with self._lock:
            if not self._publishers:
                return  # deactivated meanwhile
            try:
                for name in ANSWER_TOPICS:
                    self._publishers[name].publish(messages[name])
            except Exception:  # noqa: B902 - report, unless the node is shutting down
                node = self._context.node
                if node.context.ok():
                    node.get_logger().error(f'tour not published:\n{traceback.format_exc()}')
                return
        self._context.show_tour(result.planner, tour)
