"""
The node's plan_tour service and action over real rclpy and DDS, and TourPlannerClient.

Same harness as test_node (a private Context per test, the node in-process, an executor in a
background thread); one test runs the node executable as a separate process. Every error code
a caller can get from outside is provoked here.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip('tsp_mds_planner_interfaces',
                    reason='tsp_mds_planner_interfaces is not built (see README, Installing)')

from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402
from ros_harness import (covered, DEADLINE, FIRST_DEADLINE, GOALS, OBSTACLES,  # noqa: E402
                         PlanTourCaller, publish_map, SQUARE, start_node, stop_process,
                         tour_request, wait_for, WALL)
from tsp_mds_planner import PolygonMap  # noqa: E402
from tsp_mds_planner.ros.client import TourPlannerClient  # noqa: E402
from tsp_mds_planner.ros.messages import path_to_xy, xy_to_pose_array  # noqa: E402
from tsp_mds_planner.ros.plan_tour import PlanTourServer  # noqa: E402
from tsp_mds_planner.tools.synthetic_maps import dense_grid, sample_goals  # noqa: E402
from tsp_mds_planner_interfaces.action import PlanTour as PlanTourAction  # noqa: E402
from tsp_mds_planner_interfaces.srv import PlanTour  # noqa: E402

Response = PlanTour.Response


@pytest.fixture
def ready(ros):
    """Return the node on the two-obstacle square, its map ready, and a caller."""
    ros.planner(cache_dir='none')
    caller = PlanTourCaller(ros)
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    caller.wait_servers()
    # The first call waits for the precompute (and maybe the kernels' compilation).
    assert caller.call(tour_request(GOALS)).error_code == Response.NONE
    return caller


def _path_length(xy) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def test_service_plans_a_closed_tour_from_a_start_pose(ready):
    """A start pose that is not a goal begins and ends the tour; the reply is consistent."""
    pmap = PolygonMap.from_rings(SQUARE, OBSTACLES)
    reply = ready.call(tour_request(GOALS, start=(0.5, 0.5), stamp_sec=42))
    assert reply.error_code == Response.NONE and reply.error_msg == ''
    assert sorted(reply.order) == list(range(len(GOALS)))
    tour = path_to_xy(reply.tour)
    # start, the goals in order, the start again
    assert tour[0].tolist() == [0.5, 0.5] and tour[-1].tolist() == [0.5, 0.5]
    assert np.allclose(tour[1:-1], np.array(GOALS)[list(reply.order)])
    path = path_to_xy(reply.tour_path)
    assert np.allclose(path[0], [0.5, 0.5]) and np.allclose(path[-1], [0.5, 0.5])
    assert covered(pmap, path)
    assert reply.length == pytest.approx(_path_length(path), rel=1e-6)
    assert reply.tour.header.stamp.sec == 42 and reply.tour_path.header.frame_id == 'map'
    assert list(reply.skipped) == [] and 0.0 < reply.planning_time < DEADLINE


def test_action_open_and_fixed_end_with_feedback(ready):
    """The action plans open and fixed-end tours and sends feedback while planning."""
    feedback = []
    result = ready.planner.plan(GOALS, start=(0.5, 0.5, 0.0), end_mode='open',
                                feedback=feedback.append, wait=DEADLINE)
    assert result.error_code == Response.NONE
    assert sorted(result.order) == list(range(len(GOALS)))
    tour = path_to_xy(result.tour)
    assert len(tour) == len(GOALS) + 1 and tour[0].tolist() == [0.5, 0.5]
    assert np.allclose(path_to_xy(result.tour_path)[-1], GOALS[result.order[-1]])
    states = [f.state for f in feedback]
    assert 'ordering' in states and 'refining' in states, states
    fixed = ready.planner.plan(GOALS, start=(0.5, 0.5), end_mode='fixed', end=(9.5, 5.0),
                               wait=DEADLINE)
    assert fixed.error_code == Response.NONE
    assert path_to_xy(fixed.tour)[-1].tolist() == [9.5, 5.0]
    assert np.allclose(path_to_xy(fixed.tour_path)[-1], [9.5, 5.0])
    # Open never longer than closed from the same start.
    closed = ready.planner.plan(GOALS, start=(0.5, 0.5), wait=DEADLINE)
    assert result.length <= closed.length + 1e-9


@pytest.mark.parametrize('request_kwargs, code, message', [
    ({'goals': [[1, 1], [3, 3]]}, Response.INVALID_GOALS,
     r'^goals \[1\] are outside the free space$'),
    ({'goals': GOALS, 'frame_id': 'odom'}, Response.INVALID_GOALS,
     r'^poses 0\.\.5 are in frame "odom", not in the map frame "map"'),
    ({'goals': GOALS, 'end_mode': 7}, Response.INVALID_GOALS,
     r'^end_mode 7 is not END_CLOSED \(0\), END_OPEN \(1\) or END_FIXED \(2\)$'),
    ({'goals': GOALS, 'unreachable': 3}, Response.INVALID_GOALS, r'^unreachable 3 is not'),
    ({'goals': GOALS, 'refine': 'best'}, Response.INVALID_GOALS, r"^refine 'best' is not one"),
    ({'goals': GOALS, 'start': (3, 3)}, Response.INVALID_GOALS,
     r'^start \(3, 3\) is outside the free space$'),
    ({'goals': GOALS, 'end_mode': 2, 'end': (7, 7)}, Response.INVALID_GOALS,
     r'^end \(7, 7\) is outside the free space$'),
])
def test_bad_requests_get_invalid_goals(ready, request_kwargs, code, message):
    """Each bad request gets INVALID_GOALS with a message saying what is wrong."""
    import re
    reply = ready.call(tour_request(**request_kwargs), timeout=DEADLINE)
    assert reply.error_code == code
    assert re.search(message, reply.error_msg), reply.error_msg
    assert list(reply.order) == [] and reply.tour.poses == []


def test_refine_override_applies_to_the_request(ready):
    """
    A request's refine 'none' gives the SOM order only.

    It differs from geodesic's, or is not shorter.
    """
    goals = sample_goals(PolygonMap.from_rings(SQUARE, OBSTACLES).free_space, 60, seed=3)
    none = ready.call(tour_request(goals, refine='none'))
    full = ready.call(tour_request(goals))
    assert none.error_code == full.error_code == Response.NONE
    assert full.length <= none.length + 1e-9


def test_unreachable_goals_reject_and_skip(ros):
    """
    Goals behind a wall are UNREACHABLE by default, or skipped with UNREACHABLE_SKIP.

    Skipped goals are listed in skipped (reachability measured from the start pose), and the node's
    parameter is the default.
    """
    ros.planner(cache_dir='none')
    caller = PlanTourCaller(ros)
    caller.pub = publish_map(ros, SQUARE, [WALL])
    caller.wait_servers()
    goals = [[1, 1], [9, 1], [2, 8], [8, 8]]
    reply = caller.call(tour_request(goals))
    assert reply.error_code == Response.UNREACHABLE
    assert reply.error_msg.startswith('goals [1, 3] are not reachable from goal 0')
    skip = caller.call(tour_request(goals, start=(9, 5), unreachable=2))
    assert skip.error_code == Response.NONE
    assert list(skip.skipped) == [0, 2] and sorted(skip.order) == [1, 3]
    reject = caller.call(tour_request(goals, start=(9, 5), unreachable=1))
    assert reject.error_code == Response.UNREACHABLE
    assert 'not reachable from the start' in reject.error_msg


def test_no_map_then_timeout_while_precomputing(ros):
    """
    Before any map: NO_MAP after the request's timeout; while a slow precompute runs: TIMEOUT.

    Both after about the timeout, and the executor stays responsive meanwhile.
    """
    ros.planner(cache_dir='none')
    caller = PlanTourCaller(ros)
    caller.wait_servers()
    t0 = time.monotonic()
    reply = caller.call(tour_request(GOALS, timeout=0.5), timeout=DEADLINE)
    assert reply.error_code == Response.NO_MAP
    assert reply.error_msg == 'no map was received within 0.5 s'
    assert time.monotonic() - t0 >= 0.5
    slow = dense_grid(20)
    caller.pub = publish_map(ros, slow.boundary, slow.obstacles)
    node = ros.nodes[0]
    wait_for(lambda: node.service.status().map_state.value == 'precomputing', DEADLINE,
             'the precompute to start')
    goals = sample_goals(PolygonMap.from_rings(slow.boundary, slow.obstacles).free_space, 5, 0)
    reply = caller.call(tour_request(goals, timeout=0.3), timeout=DEADLINE)
    assert reply.error_code == Response.TIMEOUT, reply.error_msg
    assert reply.error_msg == 'the map was not ready within 0.3 s'


def test_busy_when_the_queue_is_full(ros):
    """
    With max_pending_requests=2 and no map, a third waiting call is answered BUSY at once.

    The two waiting ones are answered once the map arrives.
    """
    ros.planner(cache_dir='none', max_pending_requests=2)
    caller = PlanTourCaller(ros)
    caller.wait_servers()
    first = [caller.service.call_async(tour_request(GOALS, timeout=60)) for _ in range(2)]
    wait_for(lambda: ros.nodes[0].service.status().pending_requests == 2, DEADLINE,
             'two waiting requests')
    busy = caller.call(tour_request(GOALS, timeout=60), timeout=DEADLINE)
    assert busy.error_code == Response.BUSY
    assert 'max_pending_requests=2' in busy.error_msg
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    wait_for(lambda: all(f.done() for f in first), FIRST_DEADLINE, 'the waiting calls')
    assert [f.result().error_code for f in first] == [Response.NONE, Response.NONE]


def test_twenty_concurrent_calls_are_all_answered(ready):
    """20 calls in flight at once are all answered correctly."""
    rng = np.random.default_rng(5)
    free = PolygonMap.from_rings(SQUARE, OBSTACLES).free_space
    goal_sets = [sample_goals(free, int(rng.integers(3, 40)), seed=i) for i in range(20)]
    futures = [ready.service.call_async(tour_request(g, stamp_sec=i))
               for i, g in enumerate(goal_sets)]
    wait_for(lambda: all(f.done() for f in futures), 2 * DEADLINE, '20 replies')
    for i, (goals, future) in enumerate(zip(goal_sets, futures)):
        reply = future.result()
        assert reply.error_code == Response.NONE, reply.error_msg
        assert sorted(reply.order) == list(range(len(goals)))
        assert reply.tour.header.stamp.sec == i


def test_action_cancel_during_a_long_refinement(ready):
    """
    A goal cancelled while refining returns CANCELED promptly.

    Generous bound here; the README gives the measured latency.
    """
    # 3000 goals: the sparse refinement, 30,000 kicks (seconds), cancelled early in them.
    goals = sample_goals(PolygonMap.from_rings(SQUARE, OBSTACLES).free_space, 3000, seed=1)
    feedback = []
    future = ready.planner.plan_async(goals, start_at_first_goal=True, feedback=feedback.append)
    # Cancel once the kicks run (the goal distances report progress with no length yet).
    wait_for(lambda: any(f.state == 'refining' and math.isfinite(f.best_length)
                         for f in feedback), FIRST_DEADLINE, 'refining feedback')
    t0 = time.monotonic()
    ready.planner.cancel()
    wait_for(future.done, DEADLINE, 'the cancelled result')
    latency = time.monotonic() - t0
    result = future.result()
    assert result.error_code == Response.CANCELED
    assert latency < 5.0
    # The node serves the next request normally.
    assert ready.call(tour_request(GOALS)).error_code == Response.NONE


def test_client_plans_again_and_again_on_a_node_without_an_executor(ready, ros):
    """
    The plain use of TourPlannerClient, a node no executor holds, plans three times in a row.

    rclpy leaves ``node.executor`` set after the first call's spin.
    """
    node = Node('plain_caller', namespace=ros.namespace, context=ros.context)
    ros.nodes.append(node)  # destroyed at teardown; never added to an executor
    client = TourPlannerClient(node)
    assert client.wait_for_server(DEADLINE)
    lengths = []
    for call in range(3):
        result = client.plan(GOALS, start=(0.5, 0.5), wait=DEADLINE)
        assert result is not None, f'call {call + 1} got no result'
        assert result.error_code == Response.NONE and sorted(result.order) == list(
            range(len(GOALS)))
        lengths.append(result.length)
    assert lengths[0] == lengths[1] == lengths[2]  # same request, same tour


@pytest.mark.parametrize('spun', [False, True], ids=['no executor', 'background executor'])
def test_client_wait_bounds_a_call_nobody_answers(ready, ros, spun):
    """plan(wait=...) returns None when no server answers, with or without an executor."""
    node = ready.node if spun else Node('lonely_caller', namespace=ros.namespace,
                                        context=ros.context)
    if not spun:
        ros.nodes.append(node)
    client = TourPlannerClient(node, 'no_such_planner')
    assert client.plan(GOALS, start=(0.5, 0.5), wait=0.5) is None


def test_raw_action_client_gets_result_and_goal_status(ready):
    """
    A plain rclpy ActionClient (as another node would use) gets the result.

    An error is an aborted goal with the error code in the result.
    """
    client = ActionClient(ready.node, PlanTourAction, 'plan_tour')
    assert client.wait_for_server(DEADLINE)
    goal = PlanTourAction.Goal(start_at_first_goal=True)
    goal.goals = xy_to_pose_array([[1, 1], [3, 3]], 'map')
    sent = client.send_goal_async(goal)
    wait_for(sent.done, DEADLINE, 'goal acceptance')
    handle = sent.result()
    assert handle.accepted
    result = handle.get_result_async()
    wait_for(result.done, DEADLINE, 'the result')
    from action_msgs.msg import GoalStatus
    assert result.result().status == GoalStatus.STATUS_ABORTED
    assert result.result().result.error_code == Response.INVALID_GOALS


def test_executable_serves_the_service_across_processes(ros, tmp_path):
    """The node executable answers a service call from another process."""
    caller = PlanTourCaller(ros)
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    process = start_node(ros, tmp_path / 'node.log', '-p', 'cache_dir:=none')
    try:
        caller.wait_servers()
        reply = caller.call(tour_request(GOALS, start=(0.5, 0.5), end_mode=1))
        assert reply.error_code == Response.NONE, reply.error_msg
        assert sorted(reply.order) == list(range(len(GOALS)))
        assert path_to_xy(reply.tour)[0].tolist() == [0.5, 0.5]
    finally:
        code, _ = stop_process(process)
    output = (tmp_path / 'node.log').read_text()
    assert code == 0 and 'Traceback' not in output, output


def _publish_stamped(ros, boundary, obstacles=(), sec=0):
    from geometry_msgs.msg import PolygonStamped
    from tsp_mds_planner.ros.messages import encode_polygon_map, MAP_QOS, stamp_time
    node = ros.nodes[-1]
    if not hasattr(ros, 'map_pub'):
        ros.map_pub = node.create_publisher(PolygonStamped, 'polygon_map', MAP_QOS)
    ros.map_pub.publish(encode_polygon_map(boundary, obstacles, 'map',
                                           stamp_time(sec * 1_000_000_000)))


def test_results_carry_the_map_stamp(ros):
    """
    Service and action results carry the stamp of the newest map message equal to the map used.

    That is an unchanged copy's stamp once it arrived; zero on an error.
    """
    node = ros.planner(cache_dir='none')
    caller = PlanTourCaller(ros)
    _publish_stamped(ros, SQUARE, OBSTACLES, sec=77)
    caller.wait_servers()
    reply = caller.call(tour_request(GOALS))
    assert reply.error_code == Response.NONE and reply.map_stamp.sec == 77
    _publish_stamped(ros, SQUARE, OBSTACLES, sec=78)
    wait_for(lambda: node.service.status().map_stamp == 78_000_000_000, DEADLINE,
             'the copy of the map')
    assert caller.call(tour_request(GOALS)).map_stamp.sec == 78
    result = caller.planner.plan(GOALS, start=(0.5, 0.5), wait=DEADLINE)
    assert result.error_code == Response.NONE and result.map_stamp.sec == 78
    bad = caller.call(tour_request([[1, 1], [3, 3]]))
    assert bad.error_code == Response.INVALID_GOALS
    assert (bad.map_stamp.sec, bad.map_stamp.nanosec) == (0, 0)
    assert node.service.status().preparations == 1


@pytest.mark.parametrize('policy', ['serve_current', 'wait_for_newest'])
def test_map_update_policy_chooses_the_map_a_call_waits_for(ros, policy):
    """
    While a newer map is prepared, serve_current answers at once on the map in service.

    wait_for_newest answers on the newer map, or TIMEOUT naming the policy.
    """
    node = ros.planner(cache_dir='none', map_update_policy=policy)
    caller = PlanTourCaller(ros)
    _publish_stamped(ros, SQUARE, OBSTACLES, sec=1)
    caller.wait_servers()
    assert caller.call(tour_request(GOALS)).map_stamp.sec == 1
    slow = dense_grid(20)
    _publish_stamped(ros, slow.boundary, slow.obstacles, sec=2)
    wait_for(lambda: node.service.status().map_state.value == 'precomputing', DEADLINE,
             'the slow map received')
    goals = [[0.5, 0.5], [1.5, 0.5], [0.5, 1.5]]  # free on both maps
    short = caller.call(tour_request(goals, timeout=0.3), timeout=DEADLINE)
    reply = caller.call(tour_request(goals, timeout=60.0))
    assert reply.error_code == Response.NONE, reply.error_msg
    if policy == 'serve_current':
        assert short.error_code == Response.NONE and short.map_stamp.sec == 1
        assert reply.map_stamp.sec == 1
    else:
        assert short.error_code == Response.TIMEOUT
        assert short.error_msg == ('the newest map was not in service within 0.3 s '
                                   '(map_update_policy: wait_for_newest)')
        assert reply.map_stamp.sec == 2


def test_small_call_is_answered_while_a_large_goal_refines(ready):
    """A 5-goal call sent while a 3000-goal action goal refines is answered before it ends."""
    goals = sample_goals(PolygonMap.from_rings(SQUARE, OBSTACLES).free_space, 3000, seed=2)
    feedback = []
    future = ready.planner.plan_async(goals, start_at_first_goal=True, feedback=feedback.append)
    wait_for(lambda: any(f.state == 'refining' and math.isfinite(f.best_length)
                         for f in feedback), FIRST_DEADLINE, 'refining feedback')
    reply = ready.call(tour_request(GOALS[:5]), timeout=DEADLINE)
    assert reply.error_code == Response.NONE
    assert not future.done(), 'the 3000-goal goal (30,000 kicks) was still refining'
    ready.planner.cancel()
    wait_for(future.done, DEADLINE, 'the cancelled result')


def test_finished_goals_expire_after_result_timeout_and_keep_no_goal_poses(ros):
    """
    With result_timeout 1 s a finished goal's result is dropped after about 1 s.

    A late result request gets STATUS_UNKNOWN, and meanwhile the server keeps no goal poses.
    """
    from action_msgs.msg import GoalStatus

    node = ros.planner(cache_dir='none', result_timeout=1.0)
    caller = PlanTourCaller(ros)
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    caller.wait_servers()
    client = ActionClient(caller.node, PlanTourAction, 'plan_tour')
    assert client.wait_for_server(DEADLINE)
    goal = PlanTourAction.Goal(goals=xy_to_pose_array(GOALS, 'map'), start_at_first_goal=True)
    sent = client.send_goal_async(goal)
    wait_for(sent.done, DEADLINE, 'goal acceptance')
    handle = sent.result()
    result = handle.get_result_async()
    wait_for(result.done, FIRST_DEADLINE, 'the result')
    assert result.result().status == GoalStatus.STATUS_SUCCEEDED
    (server,) = [s for s in node.servers if isinstance(s, PlanTourServer)]
    kept = list(server._action._goal_handles.values())
    assert kept and all(len(h.request.goals.poses) == 0 for h in kept)

    def expired():
        late = handle.get_result_async()
        wait_for(late.done, DEADLINE, 'a late result reply')
        return late.result().status == GoalStatus.STATUS_UNKNOWN
    wait_for(expired, DEADLINE, 'the result to expire')
