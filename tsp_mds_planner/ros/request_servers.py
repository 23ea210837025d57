"""
How the node's request servers plug in: what they share and the steps they follow.

A request server turns one kind of ROS request into :class:`~tsp_mds_planner.service.PlanRequest`s
for the node's :class:`~tsp_mds_planner.service.PlannerService` and its results into answers:
the ``goals`` topic (:mod:`.goals_topic`), the ``plan_tour`` service and action
(:mod:`.plan_tour`) and the ``plan_fleet`` service and action (:mod:`.plan_fleet`), listed in
:func:`~.node.request_servers`. Each

- is created when the node is configured, from a :class:`RequestContext` (its ROS entities that
  must exist while the node is inactive are created then: a service that answers INACTIVE);
- starts serving on :meth:`RequestServer.activate`, stops on :meth:`RequestServer.deactivate`
  (requests in flight are cancelled; a request then gets ``INACTIVE`` where it has a reply);
- releases everything on :meth:`RequestServer.destroy` (cleanup, shutdown).

A plain node is configured and activated at once; a lifecycle node by its transitions.

A service and an action of one interface (``plan_tour``, ``plan_fleet``) share
:class:`PlanServer`: what differs is how a message becomes a request (:meth:`PlanServer.prepare`)
and how a result fills a reply (:meth:`PlanServer.fill`). The callbacks never block the
executor: they are coroutines in a reentrant callback group that submit the request and await
an :class:`rclpy.task.Future` which the service's lane completes (and then wakes the
executor). So any number of calls and goals are in flight at once, each answered when a lane
gets to it, and the executor keeps serving topics, timers and cancel requests meanwhile.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading
import time
from typing import Any, Callable, Protocol, Sequence

from geometry_msgs.msg import Pose, PoseArray
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.task import Future

from .messages import pose_array_to_xy, SERVICE_QOS
from .robot_pose import MapPoses, NoRobotPose, pose_xy, RequestFrames, TransformUnavailable
from ..params import NodeParams
from ..service import ErrorCode, PlannerService, PlanRequest, PlanResult, RequestHandle
from ..service import StepThrottle

#: The message of a request that arrives while the node is not active.
INACTIVE_TEXT = 'the planner is not active (a lifecycle node in state inactive): activate it'
#: Seconds between two action feedback messages within one state (a new state is always sent).
FEEDBACK_PERIOD = 0.1


def action_qos() -> dict[str, Any]:
    """Return the ``ActionServer`` / ``ActionClient`` QoS keywords for many concurrent goals."""
    return {f'{name}_service_qos_profile': SERVICE_QOS for name in ('goal', 'result', 'cancel')}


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
        """Make a refusal with its error code."""
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class RequestContext:
    """
    What the request servers share.

    The node, its scheduler, the request frames (TF and the robot's pose), the node's current
    parameters and its RViz picture.
    """

    node: Node
    service: PlannerService
    frames: RequestFrames
    settings: Callable[[], NodeParams]
    show_tour: Callable[[Any, Any], None]

    def place(self, goals: PoseArray, *, start: Pose | None = None, end: Pose | None = None,
              robot_start: bool = False, extra: Sequence[Pose] = ()) -> MapPoses:
        """
        Return the request's poses in the map frame (see :meth:`RequestFrames.place`).

        Raises :class:`RequestRefused` (INVALID_GOALS for a frame without a transform,
        NO_ROBOT_POSE without a robot pose).
        """
        settings = self.settings()
        try:
            return self.frames.place(goals, start=start, end=end, robot_start=robot_start,
                                     extra=extra, base_frame=settings.robot_base_frame,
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
        """
        Answer a request that was not submitted.

        Logged and counted by the scheduler; ``fields`` as for :meth:`submit`, ``on_done`` gets the
        result at once.
        """
        return self.service.refuse(PlanRequest(goals=pose_array_to_xy(goals), **fields),
                                   refusal.code, str(refusal))


class PlanServer:
    """
    A service and an action of one interface, of the same name, answered by the scheduler.

    The context's scheduler; a :class:`RequestServer`: it answers INACTIVE until :meth:`activate`.

    A subclass says how a message becomes a request (:meth:`prepare`) and how a result fills
    a reply (:meth:`fill`); the service request and the action goal have the same fields.
    """

    def __init__(self, context: RequestContext, name: str, service_type: Any,
                 action_type: Any) -> None:
        """Create the service ``name`` and the action server ``name`` on the context's node."""
        self._context = context
        self._name = name
        self._action_type = action_type
        node = context.node
        self._active = False
        self._lock = threading.Lock()
        # In flight, by action goal id (for its cancel) or a key of their own (service calls).
        self._handles: dict[object, RequestHandle] = {}
        group = ReentrantCallbackGroup()
        self._srv = node.create_service(service_type, name, self._on_call,
                                        qos_profile=SERVICE_QOS, callback_group=group)
        self._action = ActionServer(
            node, action_type, name, execute_callback=self._execute,
            goal_callback=lambda goal: GoalResponse.ACCEPT, cancel_callback=self._on_cancel,
            callback_group=group, result_timeout=context.settings().result_timeout,
            **action_qos())

    def prepare(self, msg: Any) -> tuple[MapPoses, dict[str, Any]]:
        """
        Return the request of ``msg``; raises :class:`RequestRefused`.

        Its poses in the map frame and the other :class:`~tsp_mds_planner.service.PlanRequest`
        fields.
        """
        raise NotImplementedError

    def fill(self, reply: Any, msg: Any, result: PlanResult, poses: MapPoses | None) -> None:
        """
        Fill ``reply`` (service response or action result) from ``result``.

        ``poses``: as :meth:`prepare` gave them, None for a refused request; ``planning_time`` is
        set after.
        """
        raise NotImplementedError

    def activate(self) -> None:
        """Answer requests by planning them."""
        self._active = True

    def deactivate(self) -> None:
        """Answer INACTIVE from now on, and to the requests in flight (cancelled)."""
        self._active = False
        with self._lock:
            in_flight = list(self._handles.values())
        for handle in in_flight:
            handle.cancel()

    def destroy(self) -> None:
        """Deactivate, then destroy the service and the action server."""
        self.deactivate()
        self._action.destroy()
        self._context.node.destroy_service(self._srv)

    def _future(self) -> tuple[Future, Callable[[PlanResult], None]]:
        """Return a future and the ``on_done`` that completes it from the worker's thread."""
        future = Future()
        node = self._context.node

        def on_done(result: PlanResult) -> None:
            future.set_result(result)
            # The awaiting coroutine runs again only when the executor wakes up.
            executor = node.executor
            if executor is not None:
                executor.wake()
        return future, on_done

    def _submit(self, msg: Any, tag: str, on_done: Callable[[PlanResult], None],
                progress: Any = None) -> tuple[RequestHandle, MapPoses | None]:
        """
        Submit the request of ``msg``, or have it refused.

        Its handle and its poses in the map frame (None if refused).
        """
        context = self._context
        try:
            if not self._active:
                raise RequestRefused(ErrorCode.INACTIVE, INACTIVE_TEXT)
            poses, fields = self.prepare(msg)
        except RequestRefused as refusal:
            return context.refuse(msg.goals, refusal, tag=tag, on_done=on_done), None
        handle = context.submit(poses, tag=tag, on_done=on_done, progress=progress, **fields)
        return handle, poses

    async def _answer(self, msg: Any, reply: Any, tag: str, goal_handle: Any = None,
                      progress: Any = None) -> tuple[Any, PlanResult]:
        """
        Submit ``msg``, await its result and fill ``reply``.

        ``goal_handle``: an action goal's, for its cancel.
        """
        arrived = time.monotonic()
        future, on_done = self._future()
        handle, poses = self._submit(msg, tag, on_done, progress)
        key = object() if goal_handle is None else bytes(goal_handle.goal_id.uuid)
        with self._lock:
            self._handles[key] = handle
        if goal_handle is not None and goal_handle.is_cancel_requested:
            handle.cancel()  # cancelled before the handle was known
        try:
            result = await future
        finally:
            with self._lock:
                self._handles.pop(key, None)
        if result.error_code == ErrorCode.CANCELED and not self._active:
            result = PlanResult(request=result.request, error_code=ErrorCode.INACTIVE,
                                message=f'{INACTIVE_TEXT} (deactivated while the request was '
                                        f'planned)')
        reply.error_code = int(result.error_code)
        reply.error_msg = result.message
        reply.skipped = [int(i) for i in result.skipped]
        self.fill(reply, msg, result, poses)
        reply.planning_time = time.monotonic() - arrived
        return reply, result

    async def _on_call(self, request: Any, response: Any) -> Any:
        reply, _ = await self._answer(request, response, f'{self._name} call')
        return reply

    def _on_cancel(self, goal_handle: Any) -> CancelResponse:
        with self._lock:
            handle = self._handles.get(bytes(goal_handle.goal_id.uuid))
        if handle is not None:
            handle.cancel()
        return CancelResponse.ACCEPT

    async def _execute(self, goal_handle: Any) -> Any:
        goal = goal_handle.request
        throttle = StepThrottle(FEEDBACK_PERIOD)
        feedback_type = self._action_type.Feedback

        def progress(state: str, fraction: float, best: float) -> None:
            if not throttle.due(state):
                return
            feedback = feedback_type(state=state, progress=float(fraction),
                                     best_length=float(best))
            try:
                goal_handle.publish_feedback(feedback)
            except Exception:  # noqa: B902 - the goal or the node is going away
                pass

        result_msg, result = await self._answer(goal, self._action_type.Result(),
                                                f'{self._name} goal', goal_handle, progress)
        if goal_handle.is_cancel_requested and result.error_code == ErrorCode.CANCELED:
            goal_handle.canceled()
        elif result.ok:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        # rclpy keeps the goal handle, with its request, until result_timeout after the end:
        # keep only the result (3000 goal poses are about 2 MB of Python objects).
        goal.goals.poses = []
        return result_msg


__all__ = ['action_qos', 'FEEDBACK_PERIOD', 'INACTIVE_TEXT', 'PlanServer', 'RequestContext',
           'RequestRefused', 'RequestServer']
