"""The node's ``plan_tour`` service and action (``tsp_mds_planner_interfaces/PlanTour``).

Both feed the node's :class:`~tsp_mds_planner.service.PlannerService`, like the ``goals``
topic: the same map life cycle and waiting for a map. A request that meets a full queue is
answered BUSY (the topic path drops its oldest request instead), neither is re-planned on a
new map (a reply cannot be sent twice), and neither is ordered: a small call is answered
beside a large one. Every reply carries ``map_stamp``, the stamp of the newest map message
whose content equals the map used.

The callbacks never block the executor: they are coroutines in a reentrant callback group
that submit the request and await an :class:`rclpy.task.Future` which the service's lane
completes (and then wakes the executor). So any number of calls and goals are in flight at
once, each answered when a lane gets to it, and the executor keeps serving topics, timers
and cancel requests meanwhile.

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
from rclpy.node import Node
from rclpy.task import Future

from .messages import (make_header, polyline_to_path, pose_array_to_xy, pose_to_xy,
                       poses_to_path, SERVICE_QOS, stamp_time, tour_poses)
from ..params import REFINE_MODES
from ..service import (ErrorCode, Overflow, PlannerService, PlanRequest, PlanResult,
                       StepThrottle)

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


class RequestError(ValueError):
    """A request message that cannot become a :class:`PlanRequest` (INVALID_GOALS)."""


def plan_request(msg: Any, *, tag: str, map_wait_timeout: float,
                 on_done: Callable[[PlanResult], None],
                 progress: Callable[[str, float, float], None] | None = None) -> PlanRequest:
    """The :class:`PlanRequest` of a ``PlanTour`` service request or action goal.

    Raises :class:`RequestError` for a field outside its constants or range.
    """
    end_mode = END_MODES.get(msg.end_mode)
    if end_mode is None:
        raise RequestError(f'end_mode {msg.end_mode} is not END_CLOSED (0), END_OPEN (1) or '
                           f'END_FIXED (2)')
    if msg.unreachable not in UNREACHABLE_MODES:
        raise RequestError(f'unreachable {msg.unreachable} is not UNREACHABLE_DEFAULT (0), '
                           f'UNREACHABLE_REJECT (1) or UNREACHABLE_SKIP (2)')
    if msg.refine and msg.refine not in REFINE_MODES:
        raise RequestError(f'refine {msg.refine!r} is not one of {", ".join(REFINE_MODES)} '
                           f'(or empty for the node\'s parameter)')
    timeout = float(msg.timeout)
    if not math.isfinite(timeout) or timeout < 0.0:
        raise RequestError(f'timeout must be finite and >= 0 s, got {timeout:g}')
    overrides: dict[str, Any] = {}
    if msg.refine:
        overrides['refine'] = msg.refine
    if UNREACHABLE_MODES[msg.unreachable] is not None:
        overrides['unreachable_goals'] = UNREACHABLE_MODES[msg.unreachable]
    return PlanRequest(
        goals=pose_array_to_xy(msg.goals), tag=tag, frame_id=msg.goals.header.frame_id,
        map_timeout=timeout if timeout > 0.0 else map_wait_timeout, overflow=Overflow.REJECT,
        replan=False, on_done=on_done, progress=progress,
        start=pose_to_xy(msg.start) if msg.use_start else None, end_mode=end_mode,
        end=pose_to_xy(msg.end) if end_mode == 'fixed' else None, overrides=overrides)


def fill_reply(reply: Any, msg: Any, result: PlanResult | None, arrived: float,
               error: tuple[ErrorCode, str] | None = None) -> Any:
    """Fill a ``PlanTour`` service response or action result from ``result`` (or ``error``)."""
    code, text = error if error is not None else (result.error_code, result.message)
    reply.error_code = int(code)
    reply.error_msg = text
    reply.skipped = [int(i) for i in (result.skipped if result is not None else ())]
    if result is not None and result.ok:
        tour = result.tour
        header = make_header(result.planner.map.frame_id, msg.goals.header.stamp)
        reply.order = [int(i) for i in tour.order]
        reply.tour = poses_to_path(tour_poses(tour, msg.goals.poses,
                                              msg.start if msg.use_start else None,
                                              msg.end), header)
        reply.tour_path = polyline_to_path(tour.path, header)
        reply.length = float(tour.length)
        reply.map_stamp = stamp_time(result.map_stamp)
    reply.planning_time = time.monotonic() - arrived
    return reply


class PlanTourServer:
    """The ``plan_tour`` service and action of ``node``, answered by ``service``.

    ``map_wait_timeout()`` gives the node's current ``map_wait_timeout`` parameter;
    ``result_timeout`` is how long (s) the action server keeps a finished goal's result.
    """

    def __init__(self, node: Node, service: PlannerService,
                 map_wait_timeout: Callable[[], float], *,
                 result_timeout: float = 10.0) -> None:
        """Create the service and the action server on ``node`` (needs the interfaces)."""
        if not INTERFACES_AVAILABLE:
            raise RuntimeError('tsp_mds_planner_interfaces is not installed')
        self._node = node
        self._service = service
        self._map_wait_timeout = map_wait_timeout
        self._lock = threading.Lock()
        self._handles: dict[bytes, Any] = {}  # goal id -> RequestHandle, for cancel
        group = ReentrantCallbackGroup()
        self._srv = node.create_service(PlanTourService, PLAN_TOUR, self._on_call,
                                        qos_profile=SERVICE_QOS, callback_group=group)
        self._action = ActionServer(
            node, PlanTourAction, PLAN_TOUR, execute_callback=self._execute,
            goal_callback=lambda goal: GoalResponse.ACCEPT, cancel_callback=self._on_cancel,
            callback_group=group, result_timeout=result_timeout, **action_qos())

    def destroy(self) -> None:
        """Destroy the action server (the service goes with the node)."""
        self._action.destroy()

    def _future(self) -> tuple[Future, Callable[[PlanResult], None]]:
        """A future and the ``on_done`` that completes it from the worker's thread."""
        future = Future()

        def on_done(result: PlanResult) -> None:
            future.set_result(result)
            # The awaiting coroutine runs again only when the executor wakes up.
            executor = self._node.executor
            if executor is not None:
                executor.wake()
        return future, on_done

    async def _on_call(self, request: Any, response: Any) -> Any:
        arrived = time.monotonic()
        future, on_done = self._future()
        try:
            self._service.submit(plan_request(
                request, tag=f'{PLAN_TOUR} call', map_wait_timeout=self._map_wait_timeout(),
                on_done=on_done))
        except RequestError as err:
            self._node.get_logger().warning(f'{PLAN_TOUR} call rejected: {err}')
            return fill_reply(response, request, None, arrived,
                              (ErrorCode.INVALID_GOALS, str(err)))
        result = await future
        return fill_reply(response, request, result, arrived)

    def _on_cancel(self, goal_handle: Any) -> CancelResponse:
        with self._lock:
            handle = self._handles.get(bytes(goal_handle.goal_id.uuid))
        if handle is not None:
            handle.cancel()
        return CancelResponse.ACCEPT

    async def _execute(self, goal_handle: Any) -> Any:
        arrived = time.monotonic()
        goal = goal_handle.request
        key = bytes(goal_handle.goal_id.uuid)
        future, on_done = self._future()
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

        result_msg = PlanTourAction.Result()
        try:
            request = plan_request(goal, tag=f'{PLAN_TOUR} goal',
                                   map_wait_timeout=self._map_wait_timeout(),
                                   on_done=on_done, progress=progress)
        except RequestError as err:
            self._node.get_logger().warning(f'{PLAN_TOUR} goal rejected: {err}')
            goal_handle.abort()
            return fill_reply(result_msg, goal, None, arrived,
                              (ErrorCode.INVALID_GOALS, str(err)))
        handle = self._service.submit(request)
        with self._lock:
            self._handles[key] = handle
        if goal_handle.is_cancel_requested:
            handle.cancel()  # cancelled before the handle was known
        try:
            result = await future
        finally:
            with self._lock:
                self._handles.pop(key, None)
        if result.error_code == ErrorCode.CANCELED and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        elif result.ok:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        fill_reply(result_msg, goal, result, arrived)
        # rclpy keeps the goal handle, with its request, until result_timeout after the end:
        # keep only the result (3000 goal poses are about 2 MB of Python objects).
        goal.goals.poses = []
        return result_msg
