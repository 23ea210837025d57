"""How the node's request servers plug in: what they share and the steps they follow.

A request server turns one kind of ROS request into :class:`~tsp_mds_planner.service.PlanRequest`s
for the node's :class:`~tsp_mds_planner.service.PlannerService` and its results into answers:
the ``goals`` topic (:mod:`.goals_topic`) and the ``plan_tour`` service and action
(:mod:`.plan_tour`) are two; a further one (a fleet's requests) is a third class of the same
shape, added to :func:`~.node.request_servers`. Each

- is created when the node is configured, from a :class:`RequestContext` (its ROS entities that
  must exist while the node is inactive are created then: a service that answers INACTIVE);
- starts serving on :meth:`RequestServer.activate`, stops on :meth:`RequestServer.deactivate`
  (requests in flight are cancelled; a request then gets ``INACTIVE`` where it has a reply);
- releases everything on :meth:`RequestServer.destroy` (cleanup, shutdown).

A plain node is configured and activated at once; a lifecycle node by its transitions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

from geometry_msgs.msg import Pose, PoseArray
from rclpy.node import Node

from .messages import pose_array_to_xy
from .robot_pose import MapPoses, NoRobotPose, pose_xy, RequestFrames, TransformUnavailable
from ..params import NodeParams
from ..service import ErrorCode, PlannerService, PlanRequest, RequestHandle

#: The message of a request that arrives while the node is not active.
INACTIVE_TEXT = 'the planner is not active (a lifecycle node in state inactive): activate it'


class RequestServer(Protocol):
    """A request server of the node (see the module docstring)."""

    def activate(self) -> None:
        """Start serving."""

    def deactivate(self) -> None:
        """Stop serving; cancel the requests in flight."""

    def destroy(self) -> None:
        """Stop serving and release every ROS entity."""


class RequestRefused(Exception):
    """A request that cannot be submitted: answered with ``code`` and the message."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        """A refusal with its error code."""
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class RequestContext:
    """What the request servers share: the node, its scheduler, the request frames (TF and the
    robot's pose), the node's current parameters and its RViz picture."""

    node: Node
    service: PlannerService
    frames: RequestFrames
    settings: Callable[[], NodeParams]
    show_tour: Callable[[Any, Any], None]

    def place(self, goals: PoseArray, *, start: Pose | None = None, end: Pose | None = None,
              robot_start: bool = False) -> MapPoses:
        """The request's poses in the map frame (see :meth:`RequestFrames.place`); raises
        :class:`RequestRefused` (INVALID_GOALS for a frame without a transform, NO_ROBOT_POSE
        without a robot pose)."""
        settings = self.settings()
        try:
            return self.frames.place(goals, start=start, end=end, robot_start=robot_start,
                                     base_frame=settings.robot_base_frame,
                                     timeout=settings.robot_pose_timeout)
        except TransformUnavailable as err:
            raise RequestRefused(ErrorCode.INVALID_GOALS, str(err)) from None
        except NoRobotPose as err:
            raise RequestRefused(ErrorCode.NO_ROBOT_POSE, str(err)) from None

    def submit(self, poses: MapPoses, **fields: Any) -> RequestHandle:
        """Submit the request of ``poses`` (``fields``: the other :class:`PlanRequest` fields)."""
        return self.service.submit(PlanRequest(
            goals=poses.goals_xy(), frame_id=poses.frame, start=pose_xy(poses.start),
            end=pose_xy(poses.end), start_source=poses.start_source, **fields))

    def refuse(self, goals: PoseArray, refusal: RequestRefused, **fields: Any) -> RequestHandle:
        """Answer a request that was not submitted (logged and counted by the scheduler;
        ``fields`` as for :meth:`submit`, ``on_done`` gets the result at once)."""
        return self.service.refuse(PlanRequest(goals=pose_array_to_xy(goals), **fields),
                                   refusal.code, str(refusal))


__all__ = ['INACTIVE_TEXT', 'RequestContext', 'RequestRefused', 'RequestServer']
