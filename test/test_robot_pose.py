"""
The robot's pose and other frames over real rclpy and DDS.

A request without a start begins at the robot's pose (TF first, then the pose topic), NO_ROBOT_POSE
without one, snapping and age checks, goals in other frames, the goals topic's start_from_robot,
the waypoints.

tf2_ros has no wheel on PyPI: the TF tests skip here with that reason, and the pose-topic path
is what runs.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

pytest.importorskip('tsp_mds_planner_interfaces',
                    reason='tsp_mds_planner_interfaces is not built (see README, Installing)')

from ros_harness import (covered, DEADLINE, FIRST_DEADLINE, GOALS, OBSTACLES,  # noqa: E402
                         PlanTourCaller, publish_map, Robot, SQUARE, tour_request,
                         until_robot_pose, wait_answer, wait_for, wait_matched, wait_ready,
                         wait_rejected)
from tsp_mds_planner import PolygonMap  # noqa: E402
from tsp_mds_planner.ros.messages import path_to_xy, quaternion_to_yaw  # noqa: E402
from tsp_mds_planner.ros.robot_pose import NO_TF, TF_AVAILABLE  # noqa: E402
from tsp_mds_planner_interfaces.srv import PlanTour  # noqa: E402

Response = PlanTour.Response
needs_no_tf = pytest.mark.skipif(TF_AVAILABLE, reason='tf2_ros is importable here')
needs_tf = pytest.mark.skipif(not TF_AVAILABLE, reason=NO_TF)


@pytest.fixture
def served(ros):
    """
    Return the node on the two-obstacle square (snap_tolerance 0.5), its map ready.

    Also a caller and a robot publishing its pose.
    """
    node = ros.planner(cache_dir='none', snap_tolerance=0.5)
    caller = PlanTourCaller(ros)
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    caller.wait_servers()
    assert caller.call(tour_request(GOALS)).error_code == Response.NONE
    caller.robot = Robot(caller.node)
    caller.topic = f'{ros.namespace}/amcl_pose'
    caller.planner_node = node
    return caller


def test_no_robot_pose_names_every_source_tried(served):
    """
    Without use_start and start_at_first_goal and with no pose anywhere.

    NO_ROBOT_POSE with a message naming TF and the pose topic, each with why it failed.
    """
    reply = served.call(tour_request(GOALS, robot_start=True), timeout=DEADLINE)
    assert reply.error_code == Response.NO_ROBOT_POSE
    tf_part = NO_TF if not TF_AVAILABLE else 'no TF transform from "base_link" to "map"'
    assert reply.error_msg.startswith(f'no robot pose (TF map -> base_link: {tf_part}')
    assert reply.error_msg.endswith(f'topic {served.topic}: no message received)')
    assert list(reply.order) == [] and reply.waypoints.poses == []


def test_tour_begins_at_the_robot_pose_from_the_pose_topic(served):
    """
    With a pose on amcl_pose, a request without a start begins there.

    Tour and path start at it, the waypoints are the goals in order and then the robot's pose
    again.
    """
    served.robot.at(0.5, 0.5, yaw=0.3)
    reply = until_robot_pose(served, tour_request(GOALS, robot_start=True, stamp_sec=7))
    assert reply.error_code == Response.NONE, reply.error_msg
    tour = path_to_xy(reply.tour)
    assert tour[0].tolist() == [0.5, 0.5] and tour[-1].tolist() == [0.5, 0.5]
    assert quaternion_to_yaw(reply.tour.poses[0].pose.orientation) == pytest.approx(0.3)
    assert np.allclose(path_to_xy(reply.tour_path)[0], [0.5, 0.5])
    waypoints = path_to_xy(reply.waypoints)
    np.testing.assert_array_equal(waypoints, np.vstack([np.array(GOALS)[list(reply.order)],
                                                        [0.5, 0.5]]))
    assert reply.waypoints.header.frame_id == 'map' and reply.waypoints.header.stamp.sec == 7
    # start_at_first_goal still begins at goal 0, whatever the robot's pose.
    first = served.call(tour_request(GOALS))
    assert path_to_xy(first.tour)[0].tolist() == GOALS[0] and first.order[0] == 0


def test_robot_pose_is_snapped_like_a_goal_and_named_beyond_the_tolerance(served):
    """
    A robot pose 0.2 m inside an obstacle is moved onto the free space (snap_tolerance 0.5).

    1 m inside it is INVALID_GOALS naming the robot's pose and where it came from.
    """
    served.robot.at(3.0, 2.2)
    reply = until_robot_pose(served, tour_request(GOALS, robot_start=True))
    assert reply.error_code == Response.NONE, reply.error_msg
    start = path_to_xy(reply.tour)[0]
    assert np.hypot(*(start - [3.0, 2.2])) <= 0.5 and start[1] < 2.0
    served.robot.at(3.0, 3.0)
    wait_for(lambda: served.call(tour_request(GOALS, robot_start=True)).error_code
             == Response.INVALID_GOALS, DEADLINE, 'the new pose to be refused')
    reply = served.call(tour_request(GOALS, robot_start=True))
    assert reply.error_msg == (f"the robot's pose (3, 3) from topic {served.topic} is outside "
                               f'the free space (beyond snap_tolerance=0.5)')


def test_an_old_robot_pose_is_refused_only_with_robot_pose_timeout(served):
    """
    A pose stamped long ago plans with robot_pose_timeout 0 (any age).

    It is NO_ROBOT_POSE with its age once robot_pose_timeout is set.
    """
    from rclpy.parameter import Parameter
    served.robot.at(0.5, 0.5, stamp_sec=1.0)  # 1970: very old
    reply = until_robot_pose(served, tour_request(GOALS, robot_start=True))
    assert reply.error_code == Response.NONE, reply.error_msg
    node = served.planner_node
    (result,) = node.set_parameters([Parameter('robot_pose_timeout', value=5.0)])
    assert result.successful, result.reason
    reply = served.call(tour_request(GOALS, robot_start=True))
    assert reply.error_code == Response.NO_ROBOT_POSE
    assert re.search(rf'topic {served.topic}: the newest pose is [0-9.e+]+ s old, more than '
                     r'robot_pose_timeout=5 s\)$', reply.error_msg), reply.error_msg


def test_use_start_with_start_at_first_goal_is_invalid(served):
    """Both start flags set: INVALID_GOALS saying so."""
    request = tour_request(GOALS, start=(0.5, 0.5))
    request.start_at_first_goal = True
    reply = served.call(request)
    assert reply.error_code == Response.INVALID_GOALS
    assert reply.error_msg.startswith('use_start and start_at_first_goal are both set')


@needs_no_tf
def test_goals_and_robot_poses_in_other_frames_are_refused_without_tf(served):
    """
    Without tf2_ros, goals in odom are INVALID_GOALS and a robot pose in odom is no pose.

    Both say that TF is not available.
    """
    reply = served.call(tour_request(GOALS, frame_id='odom'))
    assert reply.error_code == Response.INVALID_GOALS
    assert reply.error_msg == (f'poses 0..5 are in frame "odom", not in the map frame "map", '
                               f'and {NO_TF}')
    served.robot.at(0.5, 0.5, frame='odom')
    request = tour_request(GOALS, robot_start=True)
    wait_for(lambda: not served.call(request).error_msg.endswith('no message received)'),
             DEADLINE, 'the pose in odom to arrive')
    reply = served.call(request)
    assert reply.error_code == Response.NO_ROBOT_POSE
    assert reply.error_msg.endswith(f'topic {served.topic}: {NO_TF})')


@needs_tf
def test_goals_in_another_frame_are_transformed_with_tf(served):
    """
    With tf2_ros, a static transform map -> odom puts goals given in odom into the map frame.

    They are placed where they are in the map frame.
    """
    import tf2_ros
    from geometry_msgs.msg import TransformStamped

    broadcaster = tf2_ros.StaticTransformBroadcaster(served.node)
    shift = TransformStamped()
    shift.header.frame_id, shift.child_frame_id = 'map', 'odom'
    shift.transform.translation.x = 0.5
    shift.transform.rotation.w = 1.0
    broadcaster.sendTransform(shift)
    in_odom = [[x - 0.5, y] for x, y in GOALS]
    wait_for(lambda: served.call(tour_request(in_odom, frame_id='odom')).error_code
             == Response.NONE, DEADLINE, 'the transform')
    reply = served.call(tour_request(in_odom, frame_id='odom'))
    np.testing.assert_allclose(path_to_xy(reply.waypoints)[:-1],
                               np.array(GOALS)[list(reply.order)])


@needs_tf
def test_robot_pose_from_tf_comes_first(served):
    """With tf2_ros: the transform map -> base_link is the robot's pose, before the topic's."""
    import tf2_ros
    from geometry_msgs.msg import TransformStamped

    served.robot.at(9.5, 9.5)
    broadcaster = tf2_ros.StaticTransformBroadcaster(served.node)
    base = TransformStamped()
    base.header.frame_id, base.child_frame_id = 'map', 'base_link'
    base.transform.translation.x, base.transform.translation.y = 0.5, 0.5
    base.transform.rotation.w = 1.0
    broadcaster.sendTransform(base)
    wait_for(lambda: path_to_xy(served.call(tour_request(GOALS, robot_start=True)).tour)[:1]
             .tolist() == [[0.5, 0.5]], DEADLINE, 'the tour from the TF pose')


def test_client_plans_from_the_robot_pose_or_the_first_goal(served):
    """
    ``TourPlannerClient``'s start arguments and keep_goal_orientations.

    start=None is the robot's pose, start_at_first_goal=True goal 0, both a ValueError;
    keep_goal_orientations keeps the goals' yaws in the waypoints.
    """
    served.robot.at(0.5, 0.5)
    until_robot_pose(served, tour_request(GOALS, robot_start=True))
    result = served.planner.plan(GOALS, wait=DEADLINE)
    assert result.error_code == Response.NONE
    assert path_to_xy(result.tour)[0].tolist() == [0.5, 0.5]
    first = served.planner.plan(GOALS, start_at_first_goal=True, wait=DEADLINE)
    assert path_to_xy(first.tour)[0].tolist() == GOALS[0]
    with pytest.raises(ValueError, match='not both'):
        served.planner.goal(GOALS, start=(1, 1), start_at_first_goal=True)
    yaws = [0.1 * (i + 1) for i in range(len(GOALS))]
    rows = [[x, y, yaw] for (x, y), yaw in zip(GOALS, yaws)]
    kept = served.planner.plan(rows, keep_goal_orientations=True, wait=DEADLINE)
    assert [quaternion_to_yaw(p.pose.orientation) for p in kept.waypoints.poses[:-1]] == \
        pytest.approx([yaws[i] for i in kept.order])
    faced = served.planner.plan(rows, wait=DEADLINE)
    path = path_to_xy(faced.tour_path)
    # The first waypoint faces the path leaving it towards the second one.
    k = int(np.flatnonzero(np.all(path == GOALS[faced.order[0]], axis=1))[0])
    step = path[k + 1] - path[k]
    assert quaternion_to_yaw(faced.waypoints.poses[0].pose.orientation) == pytest.approx(
        math.atan2(step[1], step[0]))


def test_goals_topic_starts_at_the_robot_with_start_from_robot(ros):
    """
    With start_from_robot the goals topic plans from the robot's pose.

    A request without one is rejected and diagnosed; tour_waypoints carries the answer's waypoints.
    """
    probe = ros.probe()
    ros.planner(cache_dir='none', start_from_robot=True)
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    wait_matched(probe)
    robot = Robot(probe.node)
    stamp = probe.request(GOALS)
    wait_rejected(probe, 'no robot pose', 1)
    assert probe.status['last request'].startswith('rejected: no robot pose (')
    robot.at(0.5, 0.5)
    answered = []

    def tour_from_robot():
        answered.append(probe.request(GOALS))
        return any(probe.answers(s) for s in answered)
    wait_for(tour_from_robot, DEADLINE, 'an answer once the pose is there')
    stamp = next(s for s in answered if probe.answers(s))
    tour, path, order = wait_answer(probe, stamp)
    assert path_to_xy(tour)[0].tolist() == [0.5, 0.5] and sorted(order) == list(range(6))
    waypoints = wait_for(lambda: [w for w in probe.waypoints if w.header.stamp == stamp],
                         DEADLINE, 'tour_waypoints')[0]
    np.testing.assert_array_equal(path_to_xy(waypoints),
                                  np.vstack([np.array(GOALS)[order], [0.5, 0.5]]))
    assert covered(PolygonMap.from_rings(SQUARE, OBSTACLES), path_to_xy(path))


def test_a_robot_pose_topic_that_is_no_topic_name_is_refused(ros):
    """
    robot_pose_topic is checked as a topic name, at run time (a refused set) and at start-up.

    The node is not created.
    """
    from rclpy.parameter import Parameter
    from tsp_mds_planner.errors import InvalidParameterError

    node = ros.planner()
    (result,) = node.set_parameters([Parameter('robot_pose_topic', value='amcl pose')])
    assert not result.successful
    assert result.reason == ("robot_pose_topic 'amcl pose' is not a topic name: topic name must "
                             "not contain characters other than alphanumerics, '_', '~', '{', "
                             "or '}'")
    (result,) = node.set_parameters([Parameter('robot_pose_topic', value='/robot1/amcl_pose')])
    assert result.successful, result.reason
    with pytest.raises(InvalidParameterError, match='topic name must not be empty string'):
        ros.planner(robot_pose_topic='')


def test_goals_without_a_frame_are_in_the_frame_of_the_map_they_are_planned_on(ros):
    """
    A request with an empty frame, sent before any map, is answered in the map's frame.

    It is planned on a map in 'world' (the frame_id parameter is 'map'), and answered in that
    frame.
    """
    from geometry_msgs.msg import PolygonStamped
    from tsp_mds_planner.ros.messages import encode_polygon_map, MAP_QOS

    ros.planner(cache_dir='none')
    caller = PlanTourCaller(ros)
    caller.wait_servers()
    future = caller.service.call_async(tour_request(GOALS, frame_id='', timeout=60.0))
    wait_for(lambda: ros.nodes[0].service.status().pending_requests == 1, DEADLINE,
             'the request waiting for a map')
    caller.pub = caller.node.create_publisher(PolygonStamped, 'polygon_map', MAP_QOS)
    caller.pub.publish(encode_polygon_map(SQUARE, OBSTACLES, 'world'))
    wait_for(future.done, FIRST_DEADLINE, 'the reply')
    reply = future.result()
    assert reply.error_code == Response.NONE, reply.error_msg
    assert reply.tour.header.frame_id == reply.waypoints.header.frame_id == 'world'
