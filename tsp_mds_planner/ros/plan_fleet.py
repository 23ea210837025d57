"""
The node's ``plan_fleet`` service and action (``tsp_mds_planner_interfaces/PlanFleet``).

The tours of k robots, each from its own start (``starts``, always explicit: no robot-pose
lookup), that together visit every goal once, planned by ``TourPlanner.plan_fleet`` (min-max
or min-sum) on the map in service. They are a :class:`~.request_servers.PlanServer` like
``plan_tour``: the same scheduler queue (a fleet's request is a
:class:`~tsp_mds_planner.service.PlanRequest` with a
:class:`~tsp_mds_planner.service.FleetPlan`; its goals count for the ``small`` lane as a tour's
do), map life cycle, waiting for a map, BUSY, ``map_stamp``, cancel and INACTIVE. Starts and
ends are in the goals' frame and go into the map frame with them. An empty ``end_modes`` means
every tour is closed; ``ends`` is read only where the end mode is END_FIXED (it may be empty
when none is). Each robot's tour is a ``RobotTour`` (order, tour, tour_path, waypoints,
length), its waypoints oriented along its path; the fleet's tours are shown on ``~/markers``,
one colour per robot.
"""

from __future__ import annotations

from typing import Any

from .messages import make_header, pose_to_xy, robot_tours, stamp_time, tour_fields
from .plan_tour import check_options, END_MODES, invalid, option_fields
from .request_servers import PlanServer, RequestContext
from .robot_pose import MapPoses
from ..planner import OBJECTIVES
from ..service import FleetPlan, PlanResult

try:
    from tsp_mds_planner_interfaces.action import PlanFleet as PlanFleetAction
    from tsp_mds_planner_interfaces.msg import RobotTour as RobotTourMsg
    from tsp_mds_planner_interfaces.srv import PlanFleet as PlanFleetService
except ImportError:  # the interfaces package is not installed (or an older build of it)
    PlanFleetAction = PlanFleetService = RobotTourMsg = None

#: True when the interfaces package has ``PlanFleet``.
FLEET_INTERFACES_AVAILABLE = PlanFleetService is not None
#: Name of the service and of the action (node-relative, like ``plan_tour``).
PLAN_FLEET = 'plan_fleet'
#: ``objective`` constants of the interface and the planner's objectives.
OBJECTIVE_MODES = dict(enumerate(OBJECTIVES))


def check_fleet_request(msg: Any) -> None:
    """
    Refuse (INVALID_GOALS) a ``PlanFleet`` request or goal with a field out of its range.

    A field outside its constants or range; lengths, poses and robots are the planner's to check.
    """
    for r, mode in enumerate(msg.end_modes):
        if mode not in END_MODES:
            raise invalid(f'end_modes[{r}] {mode} is not END_CLOSED (0), END_OPEN (1) or '
                          f'END_FIXED (2)')
    if msg.objective not in OBJECTIVE_MODES:
        raise invalid(f'objective {msg.objective} is not OBJECTIVE_MINMAX (0) or '
                      f'OBJECTIVE_MINSUM (1)')
    check_options(msg)


def fleet_plan(msg: Any, poses: MapPoses) -> FleetPlan:
    """
    Return the robots of a checked ``PlanFleet`` message.

    Its starts and then ends are ``poses.extra`` (in the map frame).
    """
    k = len(msg.starts)
    starts, ends = poses.extra[:k], poses.extra[k:]
    modes = tuple(END_MODES[m] for m in msg.end_modes) if len(msg.end_modes) else None
    fixed = [modes is not None and r < len(modes) and modes[r] == 'fixed'
             for r in range(len(ends))]
    return FleetPlan(
        starts=[pose_to_xy(p) for p in starts], end_modes=modes,
        ends=[pose_to_xy(p) if f else None for p, f in zip(ends, fixed)] if ends else None,
        objective=OBJECTIVE_MODES[msg.objective])


def fill_fleet_reply(reply: Any, msg: Any, result: PlanResult, poses: MapPoses | None) -> None:
    """
    Fill the tours of a ``PlanFleet`` service response or action result from ``result``.

    ``poses``: the request's poses in the map frame, None for a refused request.
    """
    if not result.ok:
        return
    fleet = result.fleet
    header = make_header(result.planner.map.frame_id, msg.goals.header.stamp)
    k = len(fleet.tours)
    starts, ends = poses.extra[:k], poses.extra[k:]
    tours = []
    for r, tour in enumerate(robot_tours(fleet)):
        start, end = starts[r], ends[r] if tour.end_mode == 'fixed' else None
        tours.append(RobotTourMsg(**tour_fields(tour, poses.goals, start, end, header)))
    reply.tours = tours
    reply.makespan = float(fleet.makespan)
    reply.total_length = float(fleet.total_length)
    reply.map_stamp = stamp_time(result.map_stamp)


class PlanFleetServer(PlanServer):
    """
    The ``plan_fleet`` service and action of the node, answered by its scheduler.

    A :class:`~.request_servers.RequestServer`: it answers INACTIVE until :meth:`activate`.
    """

    def __init__(self, context: RequestContext) -> None:
        """
        Create the service and the action server on the context's node.

        Needs the interfaces with ``PlanFleet``.
        """
        if not FLEET_INTERFACES_AVAILABLE:
            raise RuntimeError('tsp_mds_planner_interfaces has no PlanFleet (rebuild it)')
        super().__init__(context, PLAN_FLEET, PlanFleetService, PlanFleetAction)

    def prepare(self, msg: Any) -> tuple[MapPoses, dict[str, Any]]:
        """
        Return the request's poses in the map frame and its fields.

        The starts and ends come after the goals.
        """
        check_fleet_request(msg)
        poses = self._context.place(msg.goals, extra=[*msg.starts, *msg.ends])
        fields = option_fields(msg, self._context.settings().map_wait_timeout)
        return poses, {'fleet': fleet_plan(msg, poses), **fields}

    def fill(self, reply: Any, msg: Any, result: PlanResult, poses: MapPoses | None) -> None:
        """
        Return the tours of the reply (:func:`fill_fleet_reply`).

        A planned fleet is shown on the markers.
        """
        fill_fleet_reply(reply, msg, result, poses)
        if result.ok:
            self._context.show_tour(result.planner, result.fleet)


__all__ = ['check_fleet_request', 'fill_fleet_reply', 'FLEET_INTERFACES_AVAILABLE',
           'fleet_plan', 'OBJECTIVE_MODES', 'PLAN_FLEET', 'PlanFleetServer']
