"""The node's ``plan_tour`` service and action (``tsp_mds_planner_interfaces/PlanTour``).

Both feed the node's :class:`~tsp_mds_planner.service.PlannerService`, like the ``goals``
topic: the same map life cycle and waiting for a map. A request's poses are put into the map
frame first (TF where available), and its start is ``start`` (``use_start``), the first goal
(``start_at_first_goal``) or the robot's pose (neither; NO_ROBOT_POSE without one), as in
Nav2's ``ComputePathThroughPoses``. A request that meets a full queue is
answered BUSY (the topic path drops its oldest request instead), neither is re-planned on a
new map (a reply cannot be sent twice), and neither is ordered: a small call is answered
beside a large one. Every reply carries ``map_stamp``, the stamp of the newest map message
whose content equals the map used.

The callbacks never block the executor: they are coroutines in a reentrant callback group
that submit the request and await an :class:`rclpy.task.Future` which the service's lane
completes (and then wakes the executor). So any number of calls and goals are in flight at
once, each answered when a lane gets to it, and the executor keeps serving topics, timers
and cancel requests meanwhile.

A request server of the node (:mod:`.request_servers`): the service and the action exist from
configure to cleanup, and answer INACTIVE while the node is not active.

The interfaces package is optional: without it (a plain ``pip install`` of this package) the
node serves the topics only and says so in its log.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.task import Future

from .messages import (make_header, polyline_to_path, poses_to_path, SERVICE_QOS, stamp_time,
                       tour_poses, waypoint_poses)
from .request_servers import INACTIVE_TEXT, RequestContext, RequestRefused
from .robot_pose import MapPoses
from ..params import REFINE_MODES
from ..service import ErrorCode, Overflow, PlanResult, RequestHandle, StepThrottle

try:
    from tsp_mds_planner_interfaces.action import PlanTour as PlanTourAction
    from tsp_mds_planner_interfaces.srv import PlanTour as PlanTourService
except ImportError:  # the interfaces package is not installed: topics only
    PlanTourAction = PlanTourService = None

#: True when ``tsp_mds_planner_interfaces`` can be imported.
INTERFACES_AVAILABLE = PlanTourService is not None
#: Name of the service and of the action (node-relative, like Nav2's).
PLAN_TOUR = 'plan_tour'
#: ``end_mode`` constants of the interface and the planner's end modes.
END_MODES = {0: 'closed', 1: 'open', 2: 'fixed'}
#: ``unreachable`` constants of the interface and the ``unreachable_goals`` they select
#: (None: the node's parameter).
UNREACHABLE_MODES = {0: None, 1: 'reject', 2: 'skip'}
#: Seconds between two action feedback messages within one state (a new state is always sent).
FEEDBACK_PERIOD = 0.1


def action_qos() -> dict[str, Any]:
    """QoS keyword arguments of ``ActionServer`` / ``ActionClient`` for many concurrent goals."""
    return {f'{name}_service_qos_profile': SERVICE_QOS for name in ('goal', 'result', 'cancel')}


def check_request(msg: Any) -> None:
    """Refuse (:class:`RequestRefused`, INVALID_GOALS) a ``PlanTour`` service request or action
    goal with a field outside its constants or range."""
    def refuse(text: str) -> RequestRefused:
        return RequestRefused(ErrorCode.INVALID_GOALS, text)
    if msg.end_mode not in END_MODES:
        raise refuse(f'end_mode {msg.end_mode} is not END_CLOSED (0), END_OPEN (1) or '
                     f'END_FIXED (2)')
    if msg.unreachable not in UNREACHABLE_MODES:
        raise refuse(f'unreachable {msg.unreachable} is not UNREACHABLE_DEFAULT (0), '
                     f'UNREACHABLE_REJECT (1) or UNREACHABLE_SKIP (2)')
    if msg.refine and msg.refine not in REFINE_MODES:
        raise refuse(f'refine {msg.refine!r} is not one of {", ".join(REFINE_MODES)} '
                     f'(or empty for the node\'s parameter)')
    timeout = float(msg.timeout)
    if not math.isfinite(timeout) or timeout < 0.0:
        raise refuse(f'timeout must be finite and >= 0 s, got {timeout:g}')
    if msg.use_start and msg.start_at_first_goal:
        raise refuse('use_start and start_at_first_goal are both set: the tour begins at start '
                     'or at the first goal (neither: at the robot\'s pose)')


def request_fields(msg: Any, map_wait_timeout: float) -> dict[str, Any]:
    """The :class:`~tsp_mds_planner.service.PlanRequest` fields of a checked message (besides
    its poses): end mode, map timeout, per-request solver overrides."""
    overrides: dict[str, Any] = {}
    if msg.refine:
        overrides['refine'] = msg.refine
    if UNREACHABLE_MODES[msg.unreachable] is not None:
        overrides['unreachable_goals'] = UNREACHABLE_MODES[msg.unreachable]
    timeout = float(msg.timeout)
    return {'end_mode': END_MODES[msg.end_mode],
            'map_timeout': timeout if timeout > 0.0 else map_wait_timeout,
            'overflow': Overflow.REJECT, 'replan': False, 'overrides': overrides}


def fill_reply(reply: Any, msg: Any, result: PlanResult, arrived: float,
               poses: MapPoses | None) -> Any:
    """Fill a ``PlanTour`` service response or action result from ``result`` (``poses``: the
    request's poses in the map frame, None for a refused request)."""
    reply.error_code = int(result.error_code)
    reply.error_msg = result.message
    reply.skipped = [int(i) for i in result.skipped]
    if result.ok:
        tour = result.tour
        header = make_header(result.planner.map.frame_id, msg.goals.header.stamp)
        reply.order = [int(i) for i in tour.order]
        reply.tour = poses_to_path(tour_poses(tour, poses.goals, poses.start, poses.end), header)
        reply.waypoints = poses_to_path(waypoint_poses(
            tour, poses.goals, poses.start, poses.end,
            keep_orientations=msg.keep_goal_orientations), header)
        reply.tour_path = polyline_to_path(tour.path, header)
        reply.length = float(tour.length)
        reply.map_stamp = stamp_time(result.map_stamp)
    reply.planning_time = time.monotonic() - arrived
    return reply


class PlanTourServer:
    """The ``plan_tour`` service and action of the node, answered by its scheduler (a
    :class:`~.request_servers.RequestServer`: it answers INACTIVE until :meth:`activate`)."""

    def __init__(self, context: RequestContext) -> None:
        """Create the service and the action server on the context's node (needs the
        interfaces)."""
        if not INTERFACES_AVAILABLE:
            raise RuntimeError('tsp_mds_planner_interfaces is not installed')
        self._context = context
        node = context.node
        self._active = False
        self._lock = threading.Lock()
        # In flight, by action goal id (for its cancel) or a key of their own (service calls).
        self._handles: dict[object, RequestHandle] = {}
        group = ReentrantCallbackGroup()
        self._srv = node.create_service(PlanTourService, PLAN_TOUR, self._on_call,
                                        qos_profile=SERVICE_QOS, callback_group=group)
        self._action = ActionServer(
            node, PlanTourAction, PLAN_TOUR, execute_callback=self._execute,
            goal_callback=lambda goal: GoalResponse.ACCEPT, cancel_callback=self._on_cancel,
            callback_group=group, result_timeout=context.settings().result_timeout,
            **action_qos())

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
        """A future and the ``on_done`` that completes it from the worker's thread."""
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
        """Submit the request of ``msg``, or have it refused; its handle and its poses in the
        map frame (None if refused)."""
        context = self._context
        try:
            if not self._active:
                raise RequestRefused(ErrorCode.INACTIVE, INACTIVE_TEXT)
            check_request(msg)
            use_start = msg.use_start
            poses = context.place(msg.goals, start=msg.start if use_start else None,
                                  end=msg.end if END_MODES[msg.end_mode] == 'fixed' else None,
                                  robot_start=not (use_start or msg.start_at_first_goal))
        except RequestRefused as refusal:
            return context.refuse(msg.goals, refusal, tag=tag, on_done=on_done), None
        fields = request_fields(msg, context.settings().map_wait_timeout)
        handle = context.submit(poses, tag=tag, on_done=on_done, progress=progress, **fields)
        return handle, poses

    async def _answer(self, msg: Any, reply: Any, tag: str, goal_handle: Any = None,
                      progress: Any = None) -> tuple[Any, PlanResult]:
        """Submit ``msg``, await its result and fill ``reply`` (``goal_handle``: an action
        goal's, for its cancel)."""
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
        return fill_reply(reply, msg, result, arrived, poses), result

    async def _on_call(self, request: Any, response: Any) -> Any:
        reply, _ = await self._answer(request, response, f'{PLAN_TOUR} call')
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

        def progress(state: str, fraction: float, best: float) -> None:
            if not throttle.due(state):
                return
            feedback = PlanTourAction.Feedback(state=state, progress=float(fraction),
                                               best_length=float(best))
            try:
                goal_handle.publish_feedback(feedback)
            except Exception:  # noqa: B902 - the goal or the node is going away
                pass

        result_msg, result = await self._answer(goal, PlanTourAction.Result(),
                                                f'{PLAN_TOUR} goal', goal_handle, progress)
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
