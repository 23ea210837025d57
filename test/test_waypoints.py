"""
The hand-off to a navigator: waypoints of a tour, path headings, planar transforms.

Message conversions only, no DDS.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import Pose
import numpy as np
import pytest
from tsp_mds_planner import MapParams, TourPlanner
from tsp_mds_planner.params import SolverParams
from tsp_mds_planner.ros.messages import (path_headings, quaternion_to_yaw, tour_poses,
                                          waypoint_poses, yaw_to_quaternion)
from tsp_mds_planner.ros.robot_pose import planar_pose, PlanarTransform

SQUARE = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]
# One obstacle between the goals: the legs bend around its corners.
OBSTACLE = [[[4.0, 2.0], [6.0, 2.0], [6.0, 8.0], [4.0, 8.0]]]
GOALS = [[1.0, 5.0], [9.0, 5.0], [5.0, 9.0], [5.0, 1.0]]


@pytest.fixture(scope='module')
def planner():
    """Return the square with one obstacle, precomputed."""
    return TourPlanner.from_rings(SQUARE, OBSTACLE, MapParams(embedding_dim=3))


def _goal_poses(yaws=(0.1, 0.2, 0.3, 0.4), z=0.5):
    return [planar_pose(x, y, yaw, z) for (x, y), yaw in zip(GOALS, yaws)]


def _xy(poses):
    return np.array([[p.position.x, p.position.y] for p in poses])


def _heading_leaving(path, point):
    """
    Return the direction of the first non-zero segment of ``path`` leaving ``point``.

    By brute force, from the point's first occurrence.
    """
    path = np.asarray(path)
    k = int(np.flatnonzero(np.all(path == point, axis=1))[0])
    for a, b in zip(path[k:], path[k + 1:]):
        if np.any(a != b):
            return math.atan2(b[1] - a[1], b[0] - a[0])
    return None


def test_path_headings_leave_each_point_and_keep_the_arrival_at_the_end():
    """
    Each point faces the next non-zero segment; repeated points face forward.

    The points after the last segment keep its direction; a degenerate polyline is all 0.
    """
    pts = [[0, 0], [0, 0], [1, 0], [1, 1], [1, 1]]
    np.testing.assert_allclose(path_headings(pts), [0, 0, math.pi / 2, math.pi / 2,
                                                    math.pi / 2])
    np.testing.assert_array_equal(path_headings([[2, 2], [2, 2]]), [0, 0])
    assert path_headings(np.zeros((0, 2))).shape == (0,)


def test_closed_tour_waypoints_are_the_goals_then_the_start_facing_along_the_path(planner):
    """
    From goal 0 (no start pose): the goals in visiting order and goal 0 again.

    Each faces the path towards the next waypoint, the last along its arrival; z kept.
    """
    tour = planner.plan(GOALS, SolverParams(refine='geodesic'))
    poses = waypoint_poses(tour, _goal_poses())
    expected = np.vstack([np.asarray(GOALS)[tour.order], GOALS[0]])
    np.testing.assert_array_equal(_xy(poses), expected)
    assert all(p.position.z == 0.5 for p in poses)
    for pose, point in zip(poses[:-1], expected[:-1]):
        assert quaternion_to_yaw(pose.orientation) == pytest.approx(
            _heading_leaving(tour.path, point))
    last = tour.path[-1] - tour.path[-2]
    assert quaternion_to_yaw(poses[-1].orientation) == pytest.approx(
        math.atan2(last[1], last[0]))
    # The tour itself is the same stops with the goals' own orientations.
    tour_msg = tour_poses(tour, _goal_poses())
    np.testing.assert_array_equal(_xy(tour_msg), expected)


def test_waypoints_leave_out_a_start_pose_and_end_at_it_or_at_the_end(planner):
    """
    With a start pose the robot is there already.

    The waypoints are the goals, then the start again (closed) or the end (fixed), or nothing more
    (open).
    """
    start = planar_pose(0.5, 0.5, 1.0)
    end = planar_pose(9.5, 9.5, -1.0)
    closed = planner.plan(GOALS, start=(0.5, 0.5))
    poses = waypoint_poses(closed, _goal_poses(), start)
    np.testing.assert_array_equal(_xy(poses), np.vstack([np.asarray(GOALS)[closed.order],
                                                         [0.5, 0.5]]))
    assert len(tour_poses(closed, _goal_poses(), start)) == len(GOALS) + 2
    opened = planner.plan(GOALS, start=(0.5, 0.5), end_mode='open')
    np.testing.assert_array_equal(_xy(waypoint_poses(opened, _goal_poses(), start)),
                                  np.asarray(GOALS)[opened.order])
    fixed = planner.plan(GOALS, start=(0.5, 0.5), end_mode='fixed', end=(9.5, 9.5))
    poses = waypoint_poses(fixed, _goal_poses(), start, end)
    np.testing.assert_array_equal(_xy(poses)[-1], [9.5, 9.5])
    assert len(poses) == len(GOALS) + 1


def test_keep_goal_orientations_keeps_the_goals_and_the_starts_own(planner):
    """keep_orientations: each waypoint as its goal (or the start, at the end) is oriented."""
    start = planar_pose(0.5, 0.5, 1.0)
    tour = planner.plan(GOALS, start=(0.5, 0.5))
    poses = waypoint_poses(tour, _goal_poses(), start, keep_orientations=True)
    expected = [0.1 * (i + 1) for i in tour.order] + [1.0]
    assert [quaternion_to_yaw(p.orientation) for p in poses] == pytest.approx(expected)


def test_duplicate_goals_face_onwards(planner):
    """Two goals at one place: both face the path leaving it (not a zero-length step)."""
    goals = GOALS + [GOALS[1]]
    tour = planner.plan(goals, SolverParams(refine='geodesic'))
    poses = waypoint_poses(tour, [planar_pose(x, y, 0.0) for x, y in goals])
    at_duplicate = [quaternion_to_yaw(p.orientation) for p in poses[:-1]
                    if [p.position.x, p.position.y] == GOALS[1]]
    assert len(at_duplicate) == 2
    assert at_duplicate[0] == pytest.approx(at_duplicate[1])
    assert at_duplicate[0] == pytest.approx(_heading_leaving(tour.path, GOALS[1]))


def test_planar_transform_rotates_then_translates():
    """
    A quarter turn and a shift: (1, 0) heading 0 goes to (2, 4) heading 90 degrees.

    A pose keeps its z.
    """
    t = PlanarTransform(2.0, 3.0, math.pi / 2)
    assert t.apply(1.0, 0.0, 0.0) == pytest.approx((2.0, 4.0, math.pi / 2))
    pose = Pose()
    pose.position.x, pose.position.z = 1.0, 0.7
    pose.orientation = yaw_to_quaternion(0.5)
    moved = t.pose(pose)
    assert (moved.position.x, moved.position.y, moved.position.z) == pytest.approx(
        (2.0, 4.0, 0.7))
    assert quaternion_to_yaw(moved.orientation) == pytest.approx(0.5 + math.pi / 2)
    assert PlanarTransform().apply(1.5, -2.0, 0.3) == (1.5, -2.0, 0.3)
