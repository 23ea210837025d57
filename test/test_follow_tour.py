"""
examples/follow_tour.py up to the hand-off.

nav2_simple_commander is not on PyPI, so the example runs against a stand-in BasicNavigator (a real
rclpy node that records the poses given to followWaypoints) and a real planner node over DDS, with
the robot's pose on amcl_pose.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip('tsp_mds_planner_interfaces',
                    reason='tsp_mds_planner_interfaces is not built (see README, Installing)')

from ros_harness import (DOMAIN_ID, FIRST_DEADLINE, GOALS, OBSTACLES, PlanTourCaller,  # noqa: E402
                         publish_map, Robot, SQUARE, tour_request, until_robot_pose)
from tsp_mds_planner.ros.messages import path_to_xy, quaternion_to_yaw  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / 'examples' / 'follow_tour.py'

STAND_IN = '''
"""Stand-in of nav2_simple_commander.robot_navigator: records the waypoints it is given."""
import enum
import json
import math
import os

from rclpy.node import Node


class TaskResult(enum.Enum):
    UNKNOWN = 0
    SUCCEEDED = 1
    CANCELED = 2
    FAILED = 3


class BasicNavigator(Node):
    def __init__(self, node_name='basic_navigator', namespace=''):
        super().__init__(node_name=node_name, namespace=namespace)

    def waitUntilNav2Active(self, navigator='bt_navigator', localizer='amcl'):
        pass

    def followWaypoints(self, poses):
        def yaw(q):
            return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        with open(os.environ['FOLLOWED_WAYPOINTS'], 'w') as out:
            json.dump([[p.header.frame_id, p.pose.position.x, p.pose.position.y,
                        yaw(p.pose.orientation)] for p in poses], out)
        return True

    def isTaskComplete(self):
        return True

    def getFeedback(self):
        return None

    def getResult(self):
        return TaskResult.SUCCEEDED
'''


def test_follow_tour_hands_the_planned_waypoints_to_follow_waypoints(ros, tmp_path):
    """
    The example plans from the robot's pose and gives followWaypoints the result's waypoints.

    Exactly those: the goals in visiting order, then the robot's pose, in the map frame, oriented
    as the planner oriented them; it exits 0 when the follower succeeds.
    """
    node_dir = tmp_path / 'stand_in' / 'nav2_simple_commander'
    node_dir.mkdir(parents=True)
    (node_dir / '__init__.py').write_text('')
    (node_dir / 'robot_navigator.py').write_text(textwrap.dedent(STAND_IN))
    ros.planner(cache_dir='none')
    caller = PlanTourCaller(ros)
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    Robot(caller.node).at(0.5, 0.5)
    caller.wait_servers()
    planned = until_robot_pose(caller, tour_request(GOALS, robot_start=True))
    assert planned.error_code == 0, planned.error_msg

    followed = tmp_path / 'followed.json'
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), FOLLOWED_WAYPOINTS=str(followed),
               PYTHONPATH=os.pathsep.join([str(node_dir.parent), str(REPO),
                                           os.environ.get('PYTHONPATH', '')]))
    goals = [f'{x:g},{y:g}' for x, y in GOALS]
    run = subprocess.run([sys.executable, str(EXAMPLE), *goals, '--namespace', ros.namespace,
                          '--timeout', str(FIRST_DEADLINE)], env=env, capture_output=True,
                         text=True, timeout=2 * FIRST_DEADLINE, stdin=subprocess.DEVNULL)
    assert run.returncode == 0, run.stdout + run.stderr
    assert f'tour: goals {" ".join(map(str, planned.order))}' in run.stdout
    assert 'waypoint follower: TaskResult.SUCCEEDED' in run.stdout
    poses = json.loads(followed.read_text())
    assert [frame for frame, *_ in poses] == ['map'] * (len(GOALS) + 1)
    np.testing.assert_array_equal([[x, y] for _, x, y, _ in poses], path_to_xy(planned.waypoints))
    np.testing.assert_array_equal(path_to_xy(planned.waypoints)[-1], [0.5, 0.5])
    assert [yaw for *_, yaw in poses] == pytest.approx(
        [quaternion_to_yaw(p.pose.orientation) for p in planned.waypoints.poses])


def test_follow_tour_refuses_a_bad_goal_with_exit_2():
    """A goal that is not X,Y is a usage error (exit code 2), before any ROS."""
    run = subprocess.run([sys.executable, str(EXAMPLE), '1,2', 'three'], capture_output=True,
                         text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert run.returncode == 2 and "a goal is X,Y, got 'three'" in run.stderr
