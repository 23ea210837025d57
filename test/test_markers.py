"""
RViz MarkerArray building: outlines, goals with visit indices, tours, a fleet's tours.

Outline line strips, goal spheres with visit indices, the tour, and a fleet's tours in one colour
per robot.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
import numpy as np
import pytest
from tsp_mds_planner.ros.markers import build_markers, robot_color, SKIPPED_COLOR
from visualization_msgs.msg import Marker

SQUARE = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]
HOLE = [[2.0, 2.0], [2.0, 4.0], [4.0, 4.0], [4.0, 2.0]]


def _by_ns(array) -> dict[str, list[Marker]]:
    out: dict[str, list[Marker]] = {}
    for m in array.markers[1:]:
        out.setdefault(m.ns, []).append(m)
    return out


def test_markers_start_with_deleteall_and_share_the_header():
    """The first marker clears old ones; every marker is in the map frame with the stamp."""
    stamp = Time(sec=5, nanosec=7)
    array = build_markers('world', stamp, boundaries=[SQUARE], obstacles=[HOLE])
    assert array.markers[0].action == Marker.DELETEALL
    assert all(m.header.frame_id == 'world' and m.header.stamp == stamp for m in array.markers)
    assert all(m.action == Marker.ADD for m in array.markers[1:])


def test_rings_are_closed_line_strips():
    """Boundary and obstacle rings are closed LINE_STRIPs in their own namespaces."""
    array = build_markers('map', boundaries=[SQUARE], obstacles=[HOLE, HOLE])
    groups = _by_ns(array)
    assert [len(groups['boundary']), len(groups['obstacles'])] == [1, 2]
    assert [m.id for m in groups['obstacles']] == [0, 1]
    for m, ring in [(groups['boundary'][0], SQUARE), (groups['obstacles'][0], HOLE)]:
        assert m.type == Marker.LINE_STRIP and m.scale.x > 0 and m.color.a == 1.0
        xy = [[p.x, p.y] for p in m.points]
        assert xy == ring + ring[:1], 'closed ring'
    assert 'goals' not in groups and 'tour' not in groups


def test_goals_are_spheres_labelled_with_their_visit_index():
    """Goal i gets a sphere and a text with its position in the visiting order."""
    goals = np.array([[1.0, 1.0], [9.0, 1.0], [9.0, 9.0], [1.0, 9.0]])
    order = [0, 3, 1, 2]
    path = np.vstack([goals[order], goals[:1]])
    array = build_markers('map', boundaries=[SQUARE], goals=goals, order=order, tour_path=path)
    groups = _by_ns(array)
    spheres, texts = groups['goals'], groups['goal_index']
    assert [m.type for m in spheres] == [Marker.SPHERE] * 4
    assert [m.type for m in texts] == [Marker.TEXT_VIEW_FACING] * 4
    assert [(m.pose.position.x, m.pose.position.y) for m in spheres] == \
        [tuple(g) for g in goals]
    assert [m.text for m in texts] == ['0', '2', '3', '1']
    assert spheres[0].scale.x > spheres[1].scale.x, 'the start is drawn larger'
    (tour,) = groups['tour']
    assert tour.type == Marker.LINE_STRIP and len(tour.points) == 5
    ids = [(m.ns, m.id) for m in array.markers[1:]]
    assert len(ids) == len(set(ids)), 'namespace/id pairs must be unique'


def test_a_fleet_has_one_colour_per_robot_on_its_goals_paths_and_starts():
    """
    With robots, each robot's path, start and goals share its colour, distinct per robot.

    Labels are robot:visit, a goal no robot visits is grey, and a robot without goals has a start
    but no path.
    """
    goals = np.array([[1.0, 1.0], [9.0, 1.0], [9.0, 9.0], [1.0, 9.0], [5.0, 5.0]])
    robots = [([1, 0], np.array([[0.5, 0.5], goals[1], goals[0], [0.5, 0.5]]), [0.5, 0.5]),
              ([], np.array([[5.0, 0.5]]), [5.0, 0.5]),
              ([3, 2], np.array([[0.5, 9.5], goals[3], goals[2]]), [0.5, 9.5])]
    array = build_markers('map', boundaries=[SQUARE], goals=goals, robots=robots)
    groups = _by_ns(array)

    def rgba(m):
        return (m.color.r, m.color.g, m.color.b, m.color.a)
    assert [m.id for m in groups['tour']] == [0, 2]
    assert [rgba(m) for m in groups['tour']] == [robot_color(0), robot_color(2)]
    assert [rgba(m) for m in groups['starts']] == [robot_color(r) for r in range(3)]
    assert [m.type for m in groups['starts']] == [Marker.CUBE] * 3
    assert [rgba(m) for m in groups['goals']] == [robot_color(0), robot_color(0),
                                                  robot_color(2), robot_color(2), SKIPPED_COLOR]
    assert [m.text for m in groups['goal_index']] == ['0:2', '0:1', '2:2', '2:1', 'g4']
    assert len({robot_color(r) for r in range(64)}) == 64
    ids = [(m.ns, m.id) for m in array.markers[1:]]
    assert len(ids) == len(set(ids)), 'namespace/id pairs must be unique'


@pytest.mark.parametrize('scale', [1.0, 100.0, 1000.0])
def test_sizes_scale_with_the_map(scale):
    """Line width and sphere size grow with the map but stay in sane bounds."""
    ring = (np.array(SQUARE) * scale / 10).tolist()
    array = build_markers('map', boundaries=[ring], goals=[[0.5, 0.5]], order=[0])
    groups = _by_ns(array)
    line, sphere = groups['boundary'][0].scale.x, groups['goals'][0].scale.x
    assert 0.01 <= line <= 1.0 and 0.05 <= sphere <= 4.5
    assert line < sphere
