"""
The node's ``plan_tour`` service and action (``tsp_mds_planner_interfaces/PlanTour``).

Both feed the node's :class:`~tsp_mds_planner.service.PlannerService`, like the ``goals``
topic: the same map life cycle and waiting for a map. A request's poses are put into the map
frame first (TF where available), and its start is ``start`` (``use_start``), the first goal
(``start_at_first_goal``) or the robot's pose (neither; NO_ROBOT_POSE without one), as in
Nav2's ``ComputePathThroughPoses``. A request that meets a full queue is
answered BUSY (the topic path drops its oldest request instead), neither is re-planned on a
new map (a reply cannot be sent twice), and neither is ordered: a small call is answered
beside a large one. Every reply carries ``map_stamp``, the stamp of the newest map message
whose content equals the map used.

A request server of the node (:class:`~.request_servers.PlanServer`, which also says how the
callbacks await the scheduler without blocking the executor): the service and the action exist
from configure to cleanup, and answer INACTIVE while the node is not active.

The interfaces package is optional: without it (a plain ``pip install`` of this package) the
node serves the topics only and says so in its log.
"""

from __future__ import annotations

import math
from typing import Any

from .messages import make_header, stamp_time, tour_fields
from .request_servers import action_qos, PlanServer, RequestContext, RequestRefused
from .robot_pose import MapPoses
from ..params import REFINE_MODES
from ..service import ErrorCode, Overflow, PlanResult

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


def invalid(text: str) -> RequestRefused:
    """Return the INVALID_GOALS refusal of a request with a field out of its constants or range."""
    return RequestRefused(ErrorCode.INVALID_GOALS, text)


def check_options(msg: Any) -> None:
    """
    Refuse a request whose ``unreachable``, ``refine`` or ``timeout`` is out of range.

    The refusal is a :class:`RequestRefused`, for a ``PlanTour`` or ``PlanFleet`` request whose
    ``unreachable``, ``refine`` or ``timeout`` is outside its constants or range.
    """
    if msg.unreachable not in UNREACHABLE_MODES:
        raise invalid(f'unreachable {msg.unreachable} is not UNREACHABLE_DEFAULT (0), '
                      f'UNREACHABLE_REJECT (1) or UNREACHABLE_SKIP (2)')
    if msg.refine and msg.refine not in REFINE_MODES:
        raise invalid(f'refine {msg.refine!r} is not one of {", ".join(REFINE_MODES)} '
                      f"(or empty for the node's parameter)")
    timeout = float(msg.timeout)
    if not math.isfinite(timeout) or timeout < 0.0:
        raise invalid(f'timeout must be finite and >= 0 s, got {timeout:g}')


def check_request(msg: Any) -> None:
    """
    Refuse a ``PlanTour`` request or goal with a field outside its constants or range.

    The refusal is :class:`RequestRefused`, INVALID_GOALS, for a service request or action goal.
    """
    if msg.end_mode not in END_MODES:
        raise invalid(f'end_mode {msg.end_mode} is not END_CLOSED (0), END_OPEN (1) or '
                      f'END_FIXED (2)')
    check_options(msg)
    if msg.use_start and msg.start_at_first_goal:
        raise invalid('use_start and start_at_first_goal are both set: the tour begins at '
                      "start or at the first goal (neither: at the robot's pose)")


def option_fields(msg: Any, map_wait_timeout: float) -> dict[str, Any]:
    """
    Return the :class:`~tsp_mds_planner.service.PlanRequest` fields of a message's options.

    The message is a checked ``PlanTour`` or ``PlanFleet``; the options: map timeout, per-request
    solver overrides, and the overflow and re-plan rules of a call.
    """
    overrides: dict[str, Any] = {}
    if msg.refine:
        overrides['refine'] = msg.refine
    if UNREACHABLE_MODES[msg.unreachable] is not None:
        overrides['unreachable_goals'] = UNREACHABLE_MODES[msg.unreachable]
    timeout = float(msg.timeout)
    return {'map_timeout': timeout if timeout > 0.0 else map_wait_timeout,
            'overflow': Overflow.REJECT, 'replan': False, 'overrides': overrides}


def request_fields(msg: Any, map_wait_timeout: float) -> dict[str, Any]:
    """
    Return the :class:`~tsp_mds_planner.service.PlanRequest` fields of a checked message.

    Of a ``PlanTour`` message, besides its poses: end mode and :func:`option_fields`.
    """
    return {'end_mode': END_MODES[msg.end_mode], **option_fields(msg, map_wait_timeout)}


def fill_reply(reply: Any, msg: Any, result: PlanResult, poses: MapPoses | None) -> None:
    """
    Fill the tour of a ``PlanTour`` service response or action result from ``result``.

    ``poses``: the request's poses in the map frame, None for a refused request; the error fields,
    ``skipped`` and ``planning_time`` are :class:`~.request_servers.PlanServer`'s.
    """
    if result.ok:
        tour = result.tour
        header = make_header(result.planner.map.frame_id, msg.goals.header.stamp)
        for name, value in tour_fields(tour, poses.goals, poses.start, poses.end, header,
                                       keep_orientations=msg.keep_goal_orientations).items():
            setattr(reply, name, value)
        reply.map_stamp = stamp_time(result.map_stamp)


class PlanTourServer(PlanServer):
    """
    The ``plan_tour`` service and action of the node, answered by its scheduler.

    A :class:`~.request_servers.RequestServer`: it answers INACTIVE until :meth:`activate`.
    """

    def __init__(self, context: RequestContext) -> None:
        """Create the service and action server on the context's node (needs the interfaces)."""
        if not INTERFACES_AVAILABLE:
            raise RuntimeError('tsp_mds_planner_interfaces is not installed')
        super().__init__(context, PLAN_TOUR, PlanTourService, PlanTourAction)

    def prepare(self, msg: Any) -> tuple[MapPoses, dict[str, Any]]:
        """Return the request's poses in the map frame (its start as requested) and its fields."""
        check_request(msg)
        use_start = msg.use_start
        poses = self._context.place(
            msg.goals, start=msg.start if use_start else None,
            end=msg.end if END_MODES[msg.end_mode] == 'fixed' else None,
            robot_start=not (use_start or msg.start_at_first_goal))
        return poses, request_fields(msg, self._context.settings().map_wait_timeout)

    def fill(self, reply: Any, msg: Any, result: PlanResult, poses: MapPoses | None) -> None:
        """Return the tour of the reply (:func:`fill_reply`)."""
        fill_reply(reply, msg, result, poses)


__all__ = ['action_qos', 'check_options', 'check_request', 'END_MODES', 'fill_reply',
           'INTERFACES_AVAILABLE', 'option_fields', 'PLAN_TOUR', 'PlanTourServer',
           'request_fields', 'UNREACHABLE_MODES']
