"""
The node's plan_fleet service and action over real rclpy and DDS, and TourPlannerClient.plan_fleet.

Same harness as test_plan_tour (a private Context per test, the node in-process, an executor in
a background thread). Every bad input of issue 19 is provoked over DDS and gets its own message.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

pytest.importorskip('tsp_mds_planner_interfaces',
                    reason='tsp_mds_planner_interfaces is not built (see README, Installing)')
from tsp_mds_planner.ros.plan_fleet import FLEET_INTERFACES_AVAILABLE  # noqa: E402

if not FLEET_INTERFACES_AVAILABLE:
    pytest.skip('tsp_mds_planner_interfaces has no PlanFleet (an old build: run_tests.sh '
                'rebuilds it)', allow_module_level=True)

# The ROS imports follow the skip, so they come after the interfaces' check (E402, I100).
from action_msgs.msg import GoalStatus  # noqa: E402, I100
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from ros_harness import (covered, DEADLINE, FIRST_DEADLINE, fleet_request, GOALS,  # noqa: E402
                         OBSTACLES, PlanTourCaller, publish_map, SQUARE, wait_for, WALL)
from tsp_mds_planner import PolygonMap  # noqa: E402
from tsp_mds_planner.ros.client import TourPlannerClient  # noqa: E402
from tsp_mds_planner.ros.messages import MARKERS_QOS, path_to_xy, xy_to_pose_array  # noqa: E402
from tsp_mds_planner.ros.node import NODE_NAME  # noqa: E402
from tsp_mds_planner.ros.request_servers import INACTIVE_TEXT  # noqa: E402
from tsp_mds_planner.tools.synthetic_maps import sample_goals  # noqa: E402
from tsp_mds_planner_interfaces.action import PlanFleet as PlanFleetAction  # noqa: E402
from tsp_mds_planner_interfaces.srv import PlanFleet, PlanTour  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

Response = PlanFleet.Response
STARTS = [(0.5, 0.5), (9.5, 0.5), (0.5, 9.5)]
FREE = PolygonMap.from_rings(SQUARE, OBSTACLES)
MANY_GOALS = np.vstack([GOALS, sample_goals(FREE.free_space, 24, seed=7)]).tolist()


@pytest.fixture
def ready(ros):
    """
    Return the node (max_robots 4, max_goals 40) on the two-obstacle square, its map ready.

    Also a plan_fleet caller.
    """
    node = ros.planner(cache_dir='none', max_robots=4, max_goals=40)
    caller = PlanTourCaller(ros, fleet=True)
    caller.planner_node = node
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    caller.wait_servers()
    # The first call waits for the precompute (and maybe the kernels' compilation).
    first = caller.call(fleet_request(GOALS, STARTS[:2]))
    assert first.error_code == Response.NONE, first.error_msg
    return caller


def test_the_interface_shares_plan_tours_constants():
    """
    ``PlanFleet``'s error codes, end modes and unreachable modes are ``PlanTour``'s.

    Names and values, in the service and the action, and the scheduler's ErrorCode has the same
    values; the objectives are OBJECTIVE_MINMAX=0 and OBJECTIVE_MINSUM=1.
    """
    from tsp_mds_planner.service import ErrorCode

    def constants(cls, prefix=''):
        return {k: getattr(cls, k) for k in dir(cls)
                if k.isupper() and k.startswith(prefix) and isinstance(getattr(cls, k), int)}
    codes = constants(PlanTour.Response)
    assert codes and constants(PlanFleet.Response) == codes
    assert constants(PlanFleetAction.Result) == codes
    assert {c.name: c.value for c in ErrorCode} == codes
    for prefix in ('END_', 'UNREACHABLE_'):
        tour = constants(PlanTour.Request, prefix)
        assert tour and constants(PlanFleet.Request, prefix) == tour
        assert constants(PlanFleetAction.Goal, prefix) == tour
    assert constants(PlanFleet.Request, 'OBJECTIVE_') == {'OBJECTIVE_MINMAX': 0,
                                                          'OBJECTIVE_MINSUM': 1}


def _path_length(xy) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def _check_tours(reply, goals, starts, end_modes=None, ends=None, pmap=FREE):
    """
    Every goal once across the robots.

    Each robot's tour, path, waypoints and length agree with its start, its goals and its end.
    """
    assert reply.error_code == Response.NONE, reply.error_msg
    assert len(reply.tours) == len(starts)
    visited = sorted(i for t in reply.tours for i in t.order)
    assert visited == sorted(set(range(len(goals))) - set(reply.skipped))
    modes = end_modes or [0] * len(starts)
    for r, robot in enumerate(reply.tours):
        order = list(robot.order)
        tour = path_to_xy(robot.tour)
        path = path_to_xy(robot.tour_path)
        start = list(starts[r])
        assert tour[0].tolist() == start and np.allclose(path[0], start)
        assert np.allclose(tour[1:1 + len(order)], np.array(goals).reshape(-1, 2)[order])
        ending = {0: start, 1: goals[order[-1]] if order else start,
                  2: ends[r] if ends else None}[modes[r]]
        assert np.allclose(path[-1], ending)
        assert covered(pmap, path)
        assert robot.length == pytest.approx(_path_length(path), rel=1e-6, abs=1e-9)
        waypoints = path_to_xy(robot.waypoints)
        assert len(waypoints) == len(order) + (0 if modes[r] == 1 else 1)
        if len(waypoints):
            assert np.allclose(waypoints[-1], ending)
        assert robot.tour_path.header.frame_id == 'map'
    lengths = [t.length for t in reply.tours]
    assert reply.makespan == pytest.approx(max(lengths))
    assert reply.total_length == pytest.approx(sum(lengths))


def test_service_plans_three_closed_tours_and_shows_them_in_one_colour_each(ready, ros):
    """
    Three robots: every goal exactly once, each tour_path from its start back to it.

    Collision-free, makespan and total length, map_stamp and the goals' stamp; ~/markers shows one
    tour line per robot in distinct colours.
    """
    pictures = []
    ready.node.create_subscription(MarkerArray, f'{ros.namespace}/{NODE_NAME}/markers',
                                   pictures.append, MARKERS_QOS)
    reply = ready.call(fleet_request(MANY_GOALS, STARTS, stamp_sec=42), timeout=DEADLINE)
    _check_tours(reply, MANY_GOALS, STARTS)
    assert reply.tours[0].tour.header.stamp.sec == 42
    assert (reply.map_stamp.sec, reply.map_stamp.nanosec) == (0, 0)  # the map's own stamp
    assert list(reply.skipped) == [] and 0.0 < reply.planning_time < DEADLINE

    def fleet_picture():
        return next((p for p in reversed(pictures)
                     if sum(m.ns == 'starts' for m in p.markers) == 3), None)
    picture = wait_for(fleet_picture, DEADLINE, 'the fleet on ~/markers')
    lines = [m for m in picture.markers if m.ns == 'tour']
    assert all(m.type == Marker.LINE_STRIP for m in lines)
    busy = [r for r, t in enumerate(reply.tours) if len(t.order)]
    assert sorted(m.id for m in lines) == busy
    colours = {(m.color.r, m.color.g, m.color.b) for m in lines}
    assert len(colours) == len(lines)


def test_map_stamp_is_that_of_the_map_used(ros):
    """A fleet's reply carries the stamp of the map message it was planned on, zero on an error."""
    from tsp_mds_planner.ros.messages import encode_polygon_map, MAP_QOS, stamp_time
    from geometry_msgs.msg import PolygonStamped

    ros.planner(cache_dir='none')
    caller = PlanTourCaller(ros, fleet=True)
    pub = caller.node.create_publisher(PolygonStamped, 'polygon_map', MAP_QOS)
    pub.publish(encode_polygon_map(SQUARE, OBSTACLES, 'map', stamp_time(77_000_000_000)))
    caller.wait_servers()
    reply = caller.call(fleet_request(GOALS, STARTS))
    assert reply.error_code == Response.NONE and reply.map_stamp.sec == 77
    bad = caller.call(fleet_request(GOALS, []))
    assert bad.error_code == Response.INVALID_GOALS
    assert (bad.map_stamp.sec, bad.map_stamp.nanosec) == (0, 0) and list(bad.tours) == []


def test_action_end_modes_objective_feedback_and_more_robots_than_goals(ready):
    """
    The action (through TourPlannerClient.plan_fleet) plans closed, open and fixed tours.

    Under min-sum with feedback; more robots than goals leaves some robots without goals.
    """
    feedback = []
    ends = [None, None, (9.5, 5.0)]
    result = ready.planner.plan_fleet(MANY_GOALS, STARTS, end_modes=['closed', 'open', 'fixed'],
                                      ends=ends, objective='minsum', feedback=feedback.append,
                                      wait=DEADLINE)
    _check_tours(result, MANY_GOALS, STARTS, [0, 1, 2], ends)
    states = [f.state for f in feedback]
    assert 'ordering' in states and 'refining' in states, states
    few = ready.planner.plan_fleet(GOALS[:2], STARTS + [(9.5, 9.5)], wait=DEADLINE)
    _check_tours(few, GOALS[:2], STARTS + [(9.5, 9.5)])
    assert sum(1 for t in few.tours if len(t.order) == 0) >= 2
    idle = [t for t in few.tours if len(t.order) == 0]
    assert all(t.length == 0.0 for t in idle)


def test_one_robot_equals_plan_tour(ready, ros):
    """With one robot, plan_fleet's tour is plan_tour's from the same start (order, length)."""
    from tsp_mds_planner.ros.messages import SERVICE_QOS
    from ros_harness import tour_request

    tour_client = ready.node.create_client(PlanTour, 'plan_tour', qos_profile=SERVICE_QOS)
    wait_for(tour_client.service_is_ready, DEADLINE, 'the plan_tour service')
    future = tour_client.call_async(tour_request(MANY_GOALS, start=STARTS[0], end_mode=1))
    wait_for(future.done, DEADLINE, 'the plan_tour reply')
    tour = future.result()
    fleet = ready.call(fleet_request(MANY_GOALS, STARTS[:1], end_modes=[1]), timeout=DEADLINE)
    assert fleet.error_code == tour.error_code == Response.NONE
    assert list(fleet.tours[0].order) == list(tour.order)
    assert fleet.tours[0].length == tour.length == fleet.makespan


NAN, INF = float('nan'), float('inf')


@pytest.mark.parametrize('kwargs, message', [
    ({'starts': []}, r'^no robots: starts is empty$'),
    ({'starts': STARTS + [(5, 5), (9, 5)]}, r'^5 robots, more than max_robots=4$'),
    ({'starts': [(1, 1), (3, 3)]}, r'^start of robot 1 \(3, 3\) is outside the free space$'),
    ({'end_modes': [0, 2], 'ends': [None, (7, 7)]},
     r'^end of robot 1 \(7, 7\) is outside the free space$'),
    ({'starts': [(NAN, 1), (1, 1)]},
     r'^start of robot 0 must be an \[x, y\] pair of finite numbers$'),
    ({'end_modes': [2, 0], 'ends': [(INF, 1), None]},
     r'^end of robot 0 must be an \[x, y\] pair of finite numbers$'),
    ({'goals': GOALS + [[INF, 1.0]]}, r'^goals \[6\] are not finite$'),
    ({'goals': GOALS + [[NAN, 1.0]]}, r'^goals \[6\] are not finite$'),
    ({'end_modes': [0]}, r'^end_modes has 1 entries for 2 robots$'),
    ({'end_modes': [2, 2], 'ends': [(1, 1)]}, r'^ends has 1 entries for 2 robots$'),
    ({'end_modes': [0, 2]}, r"^end_modes\[1\] is 'fixed' but ends\[1\] is not given$"),
    ({'end_modes': [0, 5]},
     r'^end_modes\[1\] 5 is not END_CLOSED \(0\), END_OPEN \(1\) or END_FIXED \(2\)$'),
    ({'objective': 2}, r'^objective 2 is not OBJECTIVE_MINMAX \(0\) or OBJECTIVE_MINSUM \(1\)$'),
    ({'goals': MANY_GOALS + GOALS * 2}, r'^42 goals, more than max_goals=40$'),
    ({'frame_id': 'odom'}, r'^poses 0\.\.5 are in frame "odom", not in the map frame "map"'),
    ({'refine': 'best'}, r"^refine 'best' is not one"),
    ({'unreachable': 3}, r'^unreachable 3 is not'),
])
def test_bad_requests_get_invalid_goals_with_their_message(ready, kwargs, message):
    """Each bad fleet request gets INVALID_GOALS and one message saying what is wrong."""
    args = {'goals': GOALS, 'starts': [(1, 1), (9, 9)], **kwargs}
    reply = ready.call(fleet_request(args.pop('goals'), args.pop('starts'), **args),
                       timeout=DEADLINE)
    assert reply.error_code == Response.INVALID_GOALS, reply.error_msg
    assert re.search(message, reply.error_msg), reply.error_msg
    assert list(reply.tours) == [] and reply.makespan == 0.0


def test_two_rooms_a_robot_in_each_and_a_fixed_end_across_the_wall(ros):
    """
    Two free-space parts with a robot in each: each robot gets its room's goals.

    A goal in a room without a robot is UNREACHABLE, or skipped; a fixed end across the wall is
    INVALID_GOALS.
    """
    pmap = PolygonMap.from_rings(SQUARE, [WALL])
    ros.planner(cache_dir='none')
    caller = PlanTourCaller(ros, fleet=True)
    caller.pub = publish_map(ros, SQUARE, [WALL])
    caller.wait_servers()
    goals = [[1, 1], [9, 1], [2, 8], [8, 8]]
    starts = [(1, 5), (9, 5)]
    reply = caller.call(fleet_request(goals, starts))
    _check_tours(reply, goals, starts, pmap=pmap)
    assert sorted(reply.tours[0].order) == [0, 2] and sorted(reply.tours[1].order) == [1, 3]
    left_only = [(1, 5), (2, 5)]
    reject = caller.call(fleet_request(goals, left_only))
    assert reject.error_code == Response.UNREACHABLE, reject.error_msg
    assert '[1, 3]' in reject.error_msg
    skip = caller.call(fleet_request(goals, left_only, unreachable=2))
    _check_tours(skip, goals, left_only, pmap=pmap)
    assert list(skip.skipped) == [1, 3]
    across = caller.call(fleet_request(goals, starts, end_modes=[2, 0], ends=[(9, 9), None]))
    assert across.error_code == Response.INVALID_GOALS
    assert across.error_msg == ('end of robot 0 (9, 9) lies in another part of the free space '
                                'than its start')


def test_action_cancel_during_a_long_refinement(ready):
    """
    A fleet goal cancelled while refining returns CANCELED; the node serves the next request.

    The goal ends canceled.
    """
    goals = sample_goals(FREE.free_space, 3000, seed=1)
    feedback = []
    ready.planner_node.set_parameters([Parameter('max_goals', value=5000)])
    future = ready.planner.plan_fleet_async(goals, STARTS, feedback=feedback.append)
    wait_for(lambda: any(f.state == 'refining' and math.isfinite(f.best_length)
                         for f in feedback), FIRST_DEADLINE, 'refining feedback')
    ready.planner.cancel()
    wait_for(future.done, DEADLINE, 'the cancelled result')
    assert future.result().error_code == Response.CANCELED
    assert list(future.result().tours) == []
    assert ready.call(fleet_request(GOALS, STARTS)).error_code == Response.NONE


def test_raw_action_client_gets_an_aborted_goal_for_an_error(ready):
    """
    A plain rclpy ActionClient gets a succeeded goal with the tours.

    And an aborted goal with the error code in the result.
    """
    client = ActionClient(ready.node, PlanFleetAction, 'plan_fleet')
    assert client.wait_for_server(DEADLINE)
    statuses = []
    for starts in (STARTS, []):
        goal = PlanFleetAction.Goal(goals=xy_to_pose_array(GOALS, 'map'))
        goal.starts = fleet_request(GOALS, starts).starts
        sent = client.send_goal_async(goal)
        wait_for(sent.done, DEADLINE, 'goal acceptance')
        result = sent.result().get_result_async()
        wait_for(result.done, DEADLINE, 'the result')
        statuses.append((result.result().status, result.result().result.error_code))
    assert statuses == [(GoalStatus.STATUS_SUCCEEDED, Response.NONE),
                        (GoalStatus.STATUS_ABORTED, Response.INVALID_GOALS)]


def test_client_plan_fleet_on_a_node_without_an_executor(ready, ros):
    """TourPlannerClient.plan_fleet works on a node no executor holds (the plain use), twice."""
    node = Node('plain_fleet_caller', namespace=ros.namespace, context=ros.context)
    ros.nodes.append(node)  # destroyed at teardown; never added to an executor
    client = TourPlannerClient(node)
    assert client.wait_for_server(DEADLINE, fleet=True)
    makespans = []
    for call in range(2):
        result = client.plan_fleet(GOALS, STARTS, wait=DEADLINE)
        assert result is not None, f'call {call + 1} got no result'
        _check_tours(result, GOALS, STARTS)
        makespans.append(result.makespan)
    assert makespans[0] == makespans[1]  # same request, same tours
    with pytest.raises(ValueError, match="objective must be one of minmax, minsum, got 'max'"):
        client.plan_fleet(GOALS, STARTS, objective='max')


def test_inactive_until_activated_and_cancelled_on_deactivate(ros):
    """
    A lifecycle node answers plan_fleet INACTIVE while inactive and plans once active.

    A fleet goal in flight on deactivate gets INACTIVE.
    """
    from lifecycle_msgs.msg import Transition
    from test_lifecycle import Manager

    node = ros.planner(lifecycle=True, cache_dir='none')
    caller = PlanTourCaller(ros, fleet=True)
    manager = Manager(caller.node, f'{ros.namespace}/{NODE_NAME}')
    assert manager.transition(Transition.TRANSITION_CONFIGURE) == (True, 'inactive')
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    wait_for(lambda: node.service.planner is not None, FIRST_DEADLINE, 'the map prepared')
    caller.wait_servers()
    reply = caller.call(fleet_request(GOALS, STARTS), timeout=DEADLINE)
    assert (reply.error_code, reply.error_msg) == (Response.INACTIVE, INACTIVE_TEXT)
    result = caller.planner.plan_fleet(GOALS, STARTS, wait=DEADLINE)
    assert result.error_code == Response.INACTIVE
    assert manager.transition(Transition.TRANSITION_ACTIVATE) == (True, 'active')
    assert caller.call(fleet_request(GOALS, STARTS)).error_code == Response.NONE
    goals = sample_goals(FREE.free_space, 3000, seed=4)
    feedback = []
    future = caller.planner.plan_fleet_async(goals, STARTS, feedback=feedback.append)
    wait_for(lambda: any(f.state == 'refining' for f in feedback), FIRST_DEADLINE,
             'the large fleet goal refining')
    assert manager.transition(Transition.TRANSITION_DEACTIVATE) == (True, 'inactive')
    wait_for(future.done, DEADLINE, 'the goal in flight to end')
    assert future.result().error_code == Response.INACTIVE
    assert future.result().error_msg.endswith('(deactivated while the request was planned)')
    assert caller.call(fleet_request(GOALS, STARTS)).error_code == Response.INACTIVE
