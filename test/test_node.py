"""
Integration tests of the tsp_mds_planner node over real rclpy and DDS (no launch, no mocks).

In-process tests run the node and a probe node in one executor of a private Context (spinning in
a background thread, like a real process; the harness is test/ros_harness.py); every test has
its own namespace, so tests cannot cross-talk. The out-of-process tests start the real
executable with --params-file and stop it with SIGINT. All waits are bounded.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
import uuid

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from ros_harness import (covered, DEADLINE, DOMAIN_ID, FIRST_DEADLINE, GOALS, node_command,
                         OBSTACLES, REPO, SQUARE, start_node, stop_process, wait_answer,
                         wait_for, wait_matched, wait_ready, wait_rejected, WALL)
from tsp_mds_planner import PolygonMap
from tsp_mds_planner.ros.messages import MAP_QOS, path_to_xy, quaternion_to_yaw


def test_latched_map_before_node_gives_valid_tour(ros):
    """A map latched before the node starts is used; the tour is a valid closed permutation."""
    probe = ros.probe()
    probe.publish_map(SQUARE, OBSTACLES)
    ros.planner()
    wait_ready(probe)
    yaws = [0.1 * i for i in range(len(GOALS))]
    stamp = probe.request(GOALS, yaws=yaws)
    tour, path, order = wait_answer(probe, stamp)

    n = len(GOALS)
    assert sorted(order) == list(range(n)) and order[0] == 0
    assert tour.header.frame_id == 'map' and path.header.frame_id == 'map'
    assert tour.header.stamp == stamp and path.header.stamp == stamp
    visit = path_to_xy(tour)
    assert len(visit) == n + 1, 'return_to_start: the tour ends with pose 0 again'
    np.testing.assert_array_equal(visit[:n], np.asarray(GOALS)[order])
    np.testing.assert_array_equal(visit[-1], GOALS[0])
    assert [quaternion_to_yaw(p.pose.orientation) for p in tour.poses[:n]] == \
        pytest.approx([yaws[i] for i in order]), 'orientations as given'

    xy = path_to_xy(path)
    np.testing.assert_array_equal(xy[0], GOALS[0])
    np.testing.assert_array_equal(xy[-1], GOALS[0])
    pmap = PolygonMap.from_rings(SQUARE, OBSTACLES)
    assert covered(pmap, xy), 'tour_path leaves the free space'
    for g in GOALS:
        assert np.any(np.all(np.isclose(xy, g), axis=1)), f'goal {g} not on tour_path'
    # Orientations along the direction of travel.
    for k in range(len(xy) - 1):
        step = xy[k + 1] - xy[k]
        if np.hypot(*step) > 1e-9:
            assert quaternion_to_yaw(path.poses[k].pose.orientation) == pytest.approx(
                math.atan2(step[1], step[0]), abs=1e-6)
    status = wait_for(lambda: probe.status.get('answered requests') == '1' and probe.status,
                      DEADLINE, 'diagnostics of the answer')
    assert status['last request'] == 'ok' and status['goals'] == str(n)
    assert float(status['tour length']) == pytest.approx(
        np.linalg.norm(np.diff(xy, axis=0), axis=1).sum(), rel=1e-5)
    assert status['map vertices'] == str(pmap.num_vertices)
    assert status['map obstacles'] == '2' and status['embedding dim'] == '10'


def test_requests_before_map_are_queued_then_answered_in_order(ros):
    """Requests that arrive before any map are answered in arrival order once it is ready."""
    probe = ros.probe()
    ros.planner()
    wait_matched(probe)
    first = probe.request(GOALS[:3])
    second = probe.request(GOALS)
    wait_for(lambda: probe.status.get('pending requests') == '2', DEADLINE, '2 queued requests')
    assert probe.tours == [] and probe.status['map state'] == 'none'
    probe.publish_map(SQUARE, OBSTACLES)
    wait_answer(probe, second, timeout=FIRST_DEADLINE)
    assert [t.header.stamp for t in probe.tours] == [first, second]
    assert [len(o) for o in probe.orders] == [3, len(GOALS)]


def test_queue_overflow_drops_the_oldest_request(ros):
    """Beyond max_pending_requests waiting requests, the oldest is dropped and counted."""
    probe = ros.probe()
    ros.planner(max_pending_requests=2)
    wait_matched(probe)
    stamps = [probe.request(GOALS[:k]) for k in (2, 3, 4)]
    wait_for(lambda: probe.status.get('dropped requests') == '1', DEADLINE, 'one dropped')
    probe.publish_map(SQUARE, OBSTACLES)
    wait_answer(probe, stamps[2], timeout=FIRST_DEADLINE)
    time.sleep(0.3)  # a stray answer to the dropped request would arrive by now
    assert [t.header.stamp for t in probe.tours] == stamps[1:]


INVALID_MAPS = [
    # (boundary, obstacles, text of the core's reason)
    ([[0, 0], [10, 10], [10, 0], [0, 10]], [], 'boundary: ring is self-intersecting'),
    ([[0, 0], [10, 0]], [], 'boundary: fewer than 3 distinct points'),
    ([[0, 0], [10, 0], [10, float('nan')], [0, 10]], [], 'boundary: point 2 is not finite'),
    (SQUARE, [[[-1, -1], [11, -1], [11, 11], [-1, 11]]], 'free space is empty'),
    ([[5 + 5 * math.cos(a), 5 + 5 * math.sin(a)] for a in np.linspace(0, 6.28, 60)], [],
     'more than max_map_vertices=40'),
    ([], [], 'boundary: fewer than 3 distinct points'),
]


def test_invalid_maps_keep_the_last_good_map_in_service(ros):
    """Every invalid map is reported as 'invalid: <reason>' and requests use the old map."""
    probe = ros.probe()
    node = ros.planner(max_map_vertices=40)
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    good = PolygonMap.from_rings(SQUARE, OBSTACLES)
    for boundary, obstacles, reason in INVALID_MAPS:
        probe.publish_map(boundary, obstacles)
        wait_for(lambda: probe.status.get('map state', '').startswith('invalid: ')
                 and reason in probe.status['map state'], DEADLINE,
                 f'invalid: {reason} (last status: {probe.status})')
        assert probe.status['level'] == 1, 'an invalid map is a warning'
        stamp = probe.request(GOALS)
        _, path, _ = wait_answer(probe, stamp)
        assert covered(good, path_to_xy(path)), 'answered on the old map'
        assert probe.status['map vertices'] == str(good.num_vertices)
    assert node.context.ok()


def test_new_map_replans_last_request_and_serves_new_goals(ros):
    """A new map re-plans the last request (same stamp) and serves goals valid only there."""
    probe = ros.probe()
    ros.planner()
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    old = probe.request(GOALS[:2] + GOALS[3:5])
    _, old_path, _ = wait_answer(probe, old)
    # The new map moves the obstacles: one across the old tour, none where the old ones were.
    new_obstacles = [[[4.0, 0.5], [6.0, 0.5], [6.0, 1.5], [4.0, 1.5]]]
    new_map = PolygonMap.from_rings(SQUARE, new_obstacles)
    assert not covered(new_map, path_to_xy(old_path)), 'test setup: old tour crosses the map'
    probe.publish_map(SQUARE, new_obstacles)
    _, replanned, _ = wait_answer(probe, old, count=2)
    assert covered(new_map, path_to_xy(replanned))
    inside_old_obstacle = [[1.0, 1.0], [3.0, 3.0], [7.0, 7.0]]
    stamp = probe.request(inside_old_obstacle)
    _, path, order = wait_answer(probe, stamp)
    assert sorted(order) == [0, 1, 2] and covered(new_map, path_to_xy(path))


def test_replan_reports_goals_invalid_on_the_new_map(ros):
    """If the last request's goals are invalid on a new map, diagnostics say so (no tour)."""
    probe = ros.probe()
    ros.planner()
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    stamp = probe.request([[1.0, 1.0], [9.0, 1.0], [5.0, 9.0]])
    wait_answer(probe, stamp)
    probe.publish_map(SQUARE, [[[8.0, 0.0], [10.0, 0.0], [10.0, 2.0], [8.0, 2.0]]])
    status = wait_rejected(probe, 'goals [1] are outside', 1)
    assert status['last request'] == 'rejected: goals [1] are outside the free space'
    time.sleep(0.3)
    assert len(probe.answers(stamp)) == 1


REJECTIONS = [
    # (goals, frame, reason)
    ([], 'map', 'no goals given'),
    ([[1.0, 1.0], [float('nan'), 2.0]], 'map', 'goals [1] are not finite'),
    ([[1.0, 1.0], [1.0, 2.0], [1.0, 3.0], [1.0, 4.0], [2.0, 1.0]], 'map',
     '5 goals, more than max_goals=4'),
    ([[1.0, 1.0], [2.0, 7.0]], 'map', 'goals [1] are outside the free space'),
    ([[1.0, 1.0], [20.0, 20.0], [3.0, 1.0], [-1.0, 5.0]], 'map',
     'goals [1, 3] are outside the free space'),
    ([[1.0, 1.0], [8.0, 5.0], [3.0, 1.0], [9.0, 9.0]], 'map',
     'goals [1, 3] are not reachable from goal 0'),
    ([[1.0, 1.0], [3.0, 1.0]], 'odom', 'poses 0..1 are in frame "odom", not in the map frame'),
]


def test_every_rejection_rule_is_logged_and_diagnosed(ros, capfd):
    """Each bad request gets a log line and a 'rejected: <reason>' entry, and no tour."""
    probe = ros.probe()
    ros.planner(max_goals=4)
    probe.publish_map(SQUARE, [WALL, [[1.0, 6.0], [3.0, 6.0], [3.0, 8.0], [1.0, 8.0]]])
    wait_ready(probe)
    for count, (goals, frame, reason) in enumerate(REJECTIONS, start=1):
        probe.request(goals, frame_id=frame)
        status = wait_rejected(probe, reason, count)
        assert status['last request'].startswith(f'rejected: {reason}'), status
        assert status['level'] == 1
    stamp = probe.request([[1.0, 1.0], [3.0, 1.0], [2.0, 4.0]])
    wait_answer(probe, stamp)
    assert len(probe.tours) == 1, 'a tour was published for a rejected request'
    log = capfd.readouterr().err
    for _, _, reason in REJECTIONS:
        assert any('rejected' in line and reason in line for line in log.splitlines()), \
            f'no log line for: {reason}'


def test_small_and_duplicate_requests_are_valid(ros):
    """Requests with 1 or 2 goals, or duplicate goals, are answered."""
    probe = ros.probe()
    ros.planner()
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    for goals in ([[1.0, 1.0]], [[1.0, 1.0], [9.0, 9.0]], [[1.0, 1.0], [5.0, 5.0], [1.0, 1.0]]):
        stamp = probe.request(goals)
        tour, path, order = wait_answer(probe, stamp)
        assert sorted(order) == list(range(len(goals)))
        assert len(tour.poses) == len(goals) + 1
        np.testing.assert_array_equal(path_to_xy(path)[0], goals[0])


def test_snapped_goals_are_published_where_snapped(ros):
    """With snap_tolerance, a goal just inside an obstacle is moved out and published there."""
    probe = ros.probe()
    ros.planner(snap_tolerance=0.5)
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    goals = [[1.0, 1.0], [3.0, 2.2], [9.0, 9.0]]  # goal 1 is 0.2 m inside obstacle 0
    stamp = probe.request(goals)
    tour, _, order = wait_answer(probe, stamp)
    snapped = path_to_xy(tour)[order.index(1)]
    assert np.hypot(*(snapped - goals[1])) <= 0.5 and snapped[1] < 2.0
    probe.request([[1.0, 1.0], [3.0, 3.0]])  # 1 m deep: beyond the tolerance
    status = wait_rejected(probe, 'beyond snap_tolerance', 1)
    assert status['last request'] == ('rejected: goals [1] are outside the free space '
                                      '(beyond snap_tolerance=0.5)')


def test_unreachable_goals_are_skipped_and_counted_when_asked(ros):
    """With unreachable_goals=skip the reachable goals are toured; diagnostics count the rest."""
    probe = ros.probe()
    ros.planner(unreachable_goals='skip')
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    goals = [[1.0, 1.0], [3.0, 3.0], [9.0, 9.0], [5.0, 5.0]]  # goal 1 is inside obstacle 0
    stamp = probe.request(goals)
    tour, _, order = wait_answer(probe, stamp)
    assert sorted(order) == [0, 2, 3] and len(tour.poses) == 4
    wait_for(lambda: probe.status.get('skipped goals') == '1', DEADLINE, 'the skipped count')
    assert probe.status['last request'] == 'ok'


def test_burst_of_100_requests_gets_100_answers_in_order(ros):
    """A burst of 100 requests, sent as fast as possible, is answered completely and in order."""
    probe = ros.probe()
    ros.planner()
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    wait_matched(probe)
    rng = np.random.default_rng(3)
    stamps = []
    for _ in range(100):
        goals = [[1.0, 1.0]] + rng.uniform([4.5, 0.5], [9.5, 5.5], (4, 2)).tolist()
        stamps.append(probe.request(goals))
    wait_for(lambda: len(probe.tours) >= 100, 2 * DEADLINE, '100 tours')
    assert [t.header.stamp for t in probe.tours] == stamps
    assert probe.status.get('rejected requests') == '0'


def _circle(n: int, cx=10.0, cy=10.0, r=5.0):
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]).tolist()


def test_newer_map_waits_for_the_running_precompute(ros, capfd):
    """
    A map arriving during a precompute does not abandon it.

    The slow map goes into service, then the newer one; a request meanwhile is answered at once on
    the map in service.
    """
    probe = ros.probe()
    ros.planner()
    # Warm up with a tiny map so the slow map's stages are not JIT time.
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    tiny = PolygonMap.from_rings(SQUARE, OBSTACLES)
    big = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]
    slow = PolygonMap.from_rings(big, [_circle(500)])
    fast_obstacles = [[[16.0, 16.0], [18.0, 16.0], [18.0, 18.0], [16.0, 18.0]]]
    fast = PolygonMap.from_rings(big, fast_obstacles)
    probe.publish_map(big, [_circle(500)], stamp_sec=2)
    wait_for(lambda: probe.status.get('map state') == 'precomputing MDS', DEADLINE,
             f'the slow map in its MDS stage (last status: {probe.status})')
    stamp = probe.request([[1.0, 1.0], [9.0, 1.0], [1.0, 9.0], [3.0, 5.0]])  # valid on all
    probe.publish_map(big, fast_obstacles, stamp_sec=3)
    _, path, _ = wait_answer(probe, stamp, timeout=FIRST_DEADLINE)
    assert covered(tiny, path_to_xy(path))
    wait_for(lambda: probe.status.get('map stamp') == '3.000000000'
             and probe.status.get('map state') == 'ready', FIRST_DEADLINE, 'the newest map')
    assert probe.status['map vertices'] == str(fast.num_vertices)
    assert probe.status['preparations'] == '3' and probe.status['rejected requests'] == '0'
    # The 1 Hz diagnostics may show the map in service just before its log line is written.
    logged = []
    wait_for(lambda: logged.append(capfd.readouterr().err) or
             f'map ready: {fast.num_vertices} vertices' in ''.join(logged), DEADLINE,
             'the log line of the newest map')
    log = ''.join(logged)
    assert f'map ready: {slow.num_vertices} vertices' in log, 'the slow map was abandoned'
    assert log.index(f'map ready: {slow.num_vertices} vertices') < log.index(
        f'map ready: {fast.num_vertices} vertices')
    assert 'superseded' not in log


def test_unchanged_map_at_10_hz_is_not_prepared_again(ros):
    """
    The same map republished at 10 Hz with new stamps is prepared once.

    Diagnostics count the copies and show the newest stamp and a small map age.
    """
    probe = ros.probe()
    ros.planner()
    probe.publish_map(SQUARE, OBSTACLES, stamp_sec=100)
    wait_ready(probe)
    for k in range(1, 21):
        time.sleep(0.1)  # paces the publisher at 10 Hz
        probe.publish_map(SQUARE, OBSTACLES, stamp_sec=100 + k)
    status = wait_for(lambda: probe.status.get('map stamp') == '120.000000000' and probe.status,
                      DEADLINE, f'the newest stamp in diagnostics (last: {probe.status})')
    assert status['preparations'] == '1' and int(status['unchanged maps']) >= 1
    assert status['map state'] == 'ready' and float(status['map age']) < DEADLINE
    stamp = probe.request(GOALS)
    wait_answer(probe, stamp)
    assert probe.status['preparations'] == '1'


def test_changing_map_does_not_starve_requests(ros):
    """
    A map that changes at 10 Hz, faster than it can be prepared, never starves requests.

    Every request is answered with a tour, and the last map ends up in service.
    """
    probe = ros.probe()
    ros.planner()
    big = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]
    probe.publish_map(big, [_circle(300)], stamp_sec=1)
    wait_ready(probe, FIRST_DEADLINE)
    wait_matched(probe)
    goals = [[1.0, 1.0], [19.0, 1.0], [19.0, 19.0], [1.0, 19.0], [10.0, 19.0]]
    stamps = []
    for k in range(40):
        # A blob moving along the bottom edge: every message is a new map.
        blob = [[[2.0 + 0.3 * k, 2.0], [2.5 + 0.3 * k, 2.0], [2.5 + 0.3 * k, 2.5],
                 [2.0 + 0.3 * k, 2.5]]]
        probe.publish_map(big, [_circle(300)] + blob, stamp_sec=2 + k)
        if k % 4 == 0:
            stamps.append(probe.request(goals))
        time.sleep(0.1)  # paces the publisher at 10 Hz
    for stamp in stamps:
        wait_answer(probe, stamp)
    wait_for(lambda: probe.status.get('map stamp') == '41.000000000'
             and probe.status.get('map state') == 'ready', FIRST_DEADLINE,
             f'the last map in service (last status: {probe.status})')
    assert probe.status['rejected requests'] == '0'
    assert int(probe.status['preparations']) + int(probe.status['coalesced maps']) >= 40


def _costmap_msg(shift: int):
    """
    Return a 10 m Nav2-like costmap at 0.05 m.

    A lethal box (100) with its inscribed ring (99), a decaying inflation (98..1), unknown cells
    (-1) in a corner, and a lethal blob moved by ``shift`` cells.
    """
    from nav_msgs.msg import OccupancyGrid

    n = 200
    y, x = np.mgrid[0:n, 0:n]
    lethal = (abs(x - 100) <= 20) & (abs(y - 100) <= 20)
    lethal |= (abs(x - 40 - shift) <= 3) & (abs(y - 160) <= 3)
    lethal[0, :] = lethal[-1, :] = lethal[:, 0] = lethal[:, -1] = True
    from scipy.ndimage import distance_transform_edt
    d = distance_transform_edt(~lethal) * 0.05
    inscribed, inflation = 0.2, 0.6
    cost = np.where(d <= 0.0, 100, np.where(d <= inscribed, 99, np.where(
        d <= inflation, np.round(98 * np.exp(-4.0 * (d - inscribed))), 0))).astype(np.int8)
    cost[:20, :20] = -1
    msg = OccupancyGrid()
    msg.header.frame_id = 'map'
    msg.header.stamp.sec = 1000 + shift
    msg.info.resolution = 0.05
    msg.info.width = msg.info.height = n
    msg.info.origin.orientation.w = 1.0
    msg.data = cost.ravel().tobytes()
    return msg, cost


def test_costmap_republished_at_2_hz_serves_requests(ros):
    """
    A Nav2-like costmap at 2 Hz with the README's settings gets tours that keep out of its cells.

    The costmap is published on map; free_threshold 98 makes inscribed, lethal and unknown cells
    the obstacles; robot_radius = simplify_tolerance, no second inflation; every request is
    answered.
    """
    from nav_msgs.msg import OccupancyGrid

    from tsp_mds_planner.io.occupancy_grid import grid_to_polygons

    probe = ros.probe()
    grid_pub = probe.node.create_publisher(OccupancyGrid, 'map', MAP_QOS)
    ros.planner(map_topic_type='occupancy_grid', free_threshold=98, robot_radius=0.05)
    grid_pub.publish(_costmap_msg(0)[0])
    wait_ready(probe, FIRST_DEADLINE)
    wait_matched(probe)
    goals = [[1.0, 1.5], [8.5, 1.0], [8.5, 8.5], [1.5, 8.5], [5.0, 2.0], [2.0, 5.0]]
    stamps = []
    for k in range(8):
        grid_pub.publish(_costmap_msg(k % 3)[0])  # a moving blob; every third is a copy
        stamps.append(probe.request(goals))
        time.sleep(0.5)  # paces the costmap at 2 Hz
    # The free cells exactly (no simplification) of each blob position: the tour was planned
    # on one of them, whichever was in service when the request arrived.
    exact = [PolygonMap.from_rings(g.boundary, g.obstacles) for g in (
        grid_to_polygons(_costmap_msg(shift)[1], 0.05, free_threshold=98,
                         simplify_tolerance=0.0) for shift in range(3))]
    for stamp in stamps:
        _, path, order = wait_answer(probe, stamp)
        assert sorted(order) == list(range(len(goals)))
        assert any(covered(m, path_to_xy(path)) for m in exact), 'the tour crosses obstacles'
    assert int(probe.status['unchanged maps']) >= 1


def test_parameters_are_validated_and_applied(ros):
    """Invalid values are rejected with a reason; map parameters re-run the precompute."""
    probe = ros.probe()
    ros.planner()
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    client = AsyncParameterClient(probe.node, probe.fqn)
    assert client.wait_for_services(timeout_sec=DEADLINE)

    def set_params(**values):
        future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        wait_for(future.done, DEADLINE, f'set_parameters {values}')
        return future.result().results

    for name, value, reason in [('embedding_dim', 1, 'embedding_dim'),
                                ('mds_tolerance', 0.0, 'mds_tolerance must be in (0, 1)'),
                                ('refine', 'fast', 'refine must be one of none, embedding'),
                                ('max_pending_requests', 0, 'max_pending_requests'),
                                ('return_to_start', 3,
                                 'return_to_start must be of type bool, got 3'),
                                ('seed', 'abc', "seed must be of type int, got 'abc'")]:
        (result,) = set_params(**{name: value})
        assert not result.successful, f'{name}={value!r} was accepted'
        assert reason in result.reason, result.reason
    # An integer is accepted for a float parameter, as users type it.
    (result,) = set_params(snap_tolerance=0)
    assert result.successful, result.reason
    stamp = probe.request(GOALS)
    wait_answer(probe, stamp)

    # A solver parameter affects the next request: an open tour ending at the last goal.
    (result,) = set_params(return_to_start=False)
    assert result.successful, result.reason
    stamp = probe.request(GOALS)
    tour, path, order = wait_answer(probe, stamp)
    assert len(tour.poses) == len(GOALS)
    np.testing.assert_array_equal(path_to_xy(path)[-1], GOALS[order[-1]])

    # A map parameter re-runs the precompute on the current map (and re-plans the request).
    (result,) = set_params(embedding_dim=3)
    assert result.successful, result.reason
    wait_for(lambda: probe.status.get('map state') == 'ready'
             and probe.status.get('embedding dim') == '3', DEADLINE, 'a re-run precompute')
    wait_answer(probe, stamp, count=2)


def test_executable_answers_over_dds_and_exits_cleanly_on_sigint(ros, tmp_path):
    """The real executable with --params-file answers a latched map and exits 0 on SIGINT."""
    probe = ros.probe()
    probe.publish_map(SQUARE, OBSTACLES)  # latched before the node exists
    log_path = tmp_path / 'node.log'
    # An integer for a float parameter is accepted, as users type it.
    process = start_node(ros, log_path, '--params-file', str(REPO / 'config/params.yaml'),
                         '-p', 'robot_radius:=0', '-p', 'cache_dir:=none')
    try:
        wait_matched(probe)
        stamp = probe.request(GOALS)
        tour, path, order = wait_answer(probe, stamp, timeout=FIRST_DEADLINE)
        assert sorted(order) == list(range(len(GOALS)))
        assert path_to_xy(tour)[-1].tolist() == GOALS[0]
    finally:
        code, _ = stop_process(process)
    output = log_path.read_text()
    assert code == 0, f'exit code {code}; output:\n{output}'
    assert 'map ready' in output and 'precompute MDS' in output
    assert 'Traceback' not in output, output


@pytest.mark.parametrize('value, expected', [
    ('embedding_dim:=abc', "embedding_dim must be of type int, got 'abc'"),
    ('refine_kicks:=1.5', 'refine_kicks must be of type int, got 1.5'),
    ('robot_radius:=-1.0', 'robot_radius must be in [0, 1000], got -1.0'),
])
def test_invalid_start_up_parameter_gives_one_line_and_exit_2(ros, tmp_path, value, expected):
    """A wrongly typed or out-of-range start-up parameter: one error line, exit code 2."""
    log_path = tmp_path / 'node.log'
    process = start_node(ros, log_path, '-p', value)
    try:
        code = process.wait(timeout=FIRST_DEADLINE)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    lines = log_path.read_text().strip().splitlines()
    assert code == 2, lines
    assert len(lines) == 1 and expected in lines[0], lines


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_during_a_precompute_exits_cleanly_and_promptly(ros, tmp_path, sig):
    """SIGINT or SIGTERM in the middle of a long precompute ends the process cleanly."""
    from tsp_mds_planner.tools.synthetic_maps import dense_grid

    big = dense_grid(30)  # 3604 vertices: its precompute takes far longer than the bound
    probe = ros.probe()
    probe.publish_map(big.boundary, big.obstacles)
    log_path = tmp_path / 'node.log'
    process = start_node(ros, log_path, '-p', 'cache_dir:=none', '-p', 'max_map_vertices:=5000')
    try:
        wait_for(lambda: 'precompute visibility graph' in log_path.read_text(), FIRST_DEADLINE,
                 'the precompute to start')
    except AssertionError:
        stop_process(process)
        raise
    code, seconds = stop_process(process, sig)
    output = log_path.read_text()
    assert code == 0, f'exit code {code}; output:\n{output}'
    assert 'map ready' not in output and 'Traceback' not in output, output
    # The target is 2 s; a generous bound keeps a loaded CI machine from failing it.
    assert seconds < 10.0, f'exit took {seconds:.1f} s'


def test_demo_runs_the_node_on_the_default_map(tmp_path, monkeypatch, capsys):
    """
    The README's demo gets a tour from the node over DDS, prints it and writes the PNG.

    Then three robots' tours from plan_fleet (every goal once) and their PNG.
    """
    from tsp_mds_planner import load_map
    from tsp_mds_planner.ros import demo

    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))
    monkeypatch.chdir(REPO)
    if node_command()[0] == sys.executable:
        path = os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')])
        monkeypatch.setenv('PYTHONPATH', path)
    output = tmp_path / 'tour.png'
    namespace = f'demo{uuid.uuid4().hex[:8]}'
    code = demo.main(['--output', str(output), '--namespace', namespace, '--timeout', '120'])
    printed = capsys.readouterr().out
    assert code == 0, printed
    default = demo.find_config(demo.DEFAULT_MAP)
    n = len(load_map(default).goals)
    order_line = next(line for line in printed.splitlines() if line.startswith('order'))
    assert sorted(int(i) for i in order_line.split(':')[1].split()) == list(range(n))
    assert 'tour length:' in printed and 'precompute:' in printed and 'plan:' in printed
    assert f"waypoints (for Nav2's FollowWaypoints): {n} poses" in printed
    assert output.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    robots = [line for line in printed.splitlines() if line.startswith('  robot ')]
    assert len(robots) == demo.FLEET_ROBOTS, printed
    visited = [int(i) for line in robots for i in line.rsplit(': ', 1)[1].split()]
    assert sorted(visited) == list(range(n))
    assert 'fleet makespan:' in printed
    fleet_png = tmp_path / 'tour_fleet.png'
    assert f'wrote {fleet_png}' in printed
    assert fleet_png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


# --------------------------------------------------------------------------------------------
# Robot-stack integration: OccupancyGrid input, RViz markers, persistent precompute cache.


def _grid_msg(boundary, obstacles, resolution: float, frame_id: str = 'map'):
    """Return an OccupancyGrid rendering of a polygon map (cell centres in free space are free)."""
    from nav_msgs.msg import OccupancyGrid

    from tsp_mds_planner.io.occupancy_grid import rasterize

    grid, (x0, y0, _) = rasterize(PolygonMap.from_rings(boundary, obstacles).free_space,
                                  resolution)
    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    msg.info.resolution = resolution
    msg.info.height, msg.info.width = grid.shape
    msg.info.origin.position.x, msg.info.origin.position.y = x0, y0
    msg.info.origin.orientation.w = 1.0
    msg.data = grid.ravel().tolist()
    return msg


def test_occupancy_grid_map_is_converted_and_served(ros, capfd):
    """With map_topic_type occupancy_grid, a latched grid on map gives tours; bad grids warn."""
    from nav_msgs.msg import OccupancyGrid

    probe = ros.probe()
    grid_pub = probe.node.create_publisher(OccupancyGrid, 'map', MAP_QOS)
    grid_pub.publish(_grid_msg(SQUARE, OBSTACLES, 0.1))  # latched before the node exists
    ros.planner(map_topic_type='occupancy_grid', robot_radius=0.05)
    wait_ready(probe)
    assert probe.status['map source'] == 'occupancy_grid'
    assert probe.status['map obstacles'] == '2'
    stamp = probe.request(GOALS)
    _, path, order = wait_answer(probe, stamp)
    assert sorted(order) == list(range(len(GOALS)))
    assert covered(PolygonMap.from_rings(SQUARE, OBSTACLES, robot_radius=0.04),
                   path_to_xy(path)), 'the tour keeps clear of the rendered obstacles'
    log = capfd.readouterr().err
    assert 'occupancy grid 102x102 at 0.1 m converted' in log
    assert 'vertices after simplification' in log

    blocked = _grid_msg(SQUARE, OBSTACLES, 0.1)
    blocked.data = [100] * len(blocked.data)
    grid_pub.publish(blocked)
    wait_for(lambda: 'no free cells' in probe.status.get('map state', ''), DEADLINE,
             f'the blocked grid rejected (last status: {probe.status})')
    broken = _grid_msg(SQUARE, OBSTACLES, 0.1)
    broken.info.width += 1  # data no longer matches the size
    grid_pub.publish(broken)
    wait_for(lambda: 'cells in data' in probe.status.get('map state', ''), DEADLINE,
             f'the inconsistent grid rejected (last status: {probe.status})')
    stamp = probe.request(GOALS)
    wait_answer(probe, stamp)  # the converted grid stays in service


def test_map_topic_type_is_validated_at_start_up(ros):
    """An unknown map_topic_type is refused when the node is created."""
    from tsp_mds_planner.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match='map_topic_type must be one of'):
        ros.planner(map_topic_type='pointcloud')


def test_markers_show_the_map_goals_and_visit_order(ros):
    """~/markers (latched) carries the outline, a sphere and visit index per goal, the tour."""
    from visualization_msgs.msg import MarkerArray

    from tsp_mds_planner.ros.messages import MARKERS_QOS

    probe = ros.probe()
    ros.planner()
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    stamp = probe.request(GOALS)
    _, _, order = wait_answer(probe, stamp)
    received: list[MarkerArray] = []
    # Subscribed after the answer: transient_local delivers the current picture.
    probe.node.create_subscription(MarkerArray, f'{probe.fqn}/markers', received.append,
                                   MARKERS_QOS)
    wait_for(lambda: received and any(m.ns == 'goals' for m in received[-1].markers),
             DEADLINE, 'latched markers with goals')
    markers = received[-1].markers
    assert markers[0].action == markers[0].DELETEALL
    by_ns = {}
    for m in markers[1:]:
        by_ns.setdefault(m.ns, []).append(m)
    assert len(by_ns['boundary']) == 1 and len(by_ns['obstacles']) == 2
    assert len(by_ns['goals']) == len(GOALS)
    assert [m.text for m in by_ns['goal_index']] == [str(order.index(i))
                                                     for i in range(len(GOALS))]
    assert all(m.header.frame_id == 'map' for m in markers)
    assert len(by_ns['tour']) == 1


def _retire(ros, node) -> None:
    """Stop one node of the harness (a process restart)."""
    ros.executor.remove_node(node)
    ros.nodes.remove(node)
    node.destroy_node()


def test_restart_with_the_same_map_is_ready_from_the_cache(ros, tmp_path, capfd):
    """A restarted node loads the precompute from cache_dir; a corrupt entry is rebuilt."""
    cache_dir = tmp_path / 'cache'
    probe = ros.probe()
    probe.publish_map(SQUARE, OBSTACLES)
    first = ros.planner(cache_dir=str(cache_dir))
    wait_ready(probe)
    assert probe.status['precompute cache'].startswith('saved ')
    (entry,) = cache_dir.glob('*.npz')
    _retire(ros, first)

    probe.statuses.clear()
    ros.planner(cache_dir=str(cache_dir))
    wait_ready(probe)
    assert probe.status['precompute cache'] == f'loaded {entry.name}'
    stamp = probe.request(GOALS)
    _, path, order = wait_answer(probe, stamp)
    assert sorted(order) == list(range(len(GOALS)))
    assert covered(PolygonMap.from_rings(SQUARE, OBSTACLES), path_to_xy(path))
    assert 'precompute loaded from the cache' in capfd.readouterr().err
    _retire(ros, ros.nodes[-1])

    entry.write_bytes(b'garbage')
    probe.statuses.clear()
    ros.planner(cache_dir=str(cache_dir))
    wait_ready(probe)
    assert probe.status['precompute cache'].startswith('saved ')
    log = capfd.readouterr().err
    assert 'ignoring precompute cache file' in log and 'precompute MDS' in log
    assert entry.read_bytes()[:2] == b'PK', 'the corrupt entry was rewritten'


def test_empty_cache_dir_disables_the_cache(ros, tmp_path, monkeypatch):
    """cache_dir '' never touches the disk."""
    monkeypatch.chdir(tmp_path)
    probe = ros.probe()
    ros.planner(cache_dir='')
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    assert probe.status['precompute cache'] == 'disabled'
    assert list(tmp_path.iterdir()) == []
