"""polygon_map_publisher and goals_publisher over real rclpy and DDS: a stack from files alone."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
import shutil
import subprocess
import sys

from conftest import ctu_map
from geometry_msgs.msg import PolygonStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_harness import (covered, DEADLINE, DOMAIN_ID, FIRST_DEADLINE, GOALS, OBSTACLES, Ros,
                         SQUARE, wait_answer, wait_for, wait_ready)
from tsp_mds_planner import load_map, PolygonMap
from tsp_mds_planner.ros.messages import decode_polygon_map, MAP_QOS, path_to_xy
from tsp_mds_planner.ros.publishers import PolygonMapPublisher

REPO = Path(__file__).resolve().parents[1]


def _yaml_map(boundary, obstacles, frame='map') -> str:
    rings = '\n'.join(f'  - {ring}' for ring in obstacles)
    return f'frame_id: {frame}\nboundary: {boundary}\nobstacles:\n{rings}\n' if obstacles \
        else f'frame_id: {frame}\nboundary: {boundary}\n'


def _publisher(ros: Ros, path, **params) -> PolygonMapPublisher:
    overrides = [Parameter('map_file', value=str(path))]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(PolygonMapPublisher(context=ros.context, namespace=ros.namespace,
                                       parameter_overrides=overrides))


def _listen(ros: Ros) -> list[PolygonStamped]:
    received: list[PolygonStamped] = []
    probe = ros.probe()
    probe.node.create_subscription(PolygonStamped, 'polygon_map', received.append, MAP_QOS)
    return received


def test_map_file_is_latched_and_republished_when_it_changes(ros, tmp_path):
    """A late subscriber gets the map; edits republish it; a bad edit keeps the old one."""
    path = tmp_path / 'map.yaml'
    path.write_text(_yaml_map(SQUARE, OBSTACLES, frame='world'))
    publisher = _publisher(ros, path, poll_period=0.05)
    received = _listen(ros)  # subscribes after the first publication: latched
    wait_for(lambda: received, DEADLINE, 'the latched map')
    boundary, obstacles, frame = decode_polygon_map(received[0])
    np.testing.assert_allclose(boundary, SQUARE)
    assert len(obstacles) == 2 and frame == 'world'

    moved = [[[5.0, 1.0], [6.0, 1.0], [6.0, 2.0], [5.0, 2.0]]]
    path.write_text(_yaml_map(SQUARE, moved))
    wait_for(lambda: len(received) == 2, DEADLINE, 'the changed map')
    _, obstacles, frame = decode_polygon_map(received[1])
    np.testing.assert_allclose(obstacles[0], moved[0])
    assert frame == 'map'

    bad = b'boundary: [[0, 0], [1, 0]]\n'  # invalid: the old map stays latched
    path.write_bytes(bad)
    wait_for(lambda: publisher._digest == hashlib.sha256(bad).hexdigest(), DEADLINE,
             'the bad edit to be seen')
    assert publisher.published == 2
    path.unlink()  # a missing file is not fatal either
    path.write_text(_yaml_map(SQUARE, []))
    wait_for(lambda: len(received) == 3, DEADLINE, 'the repaired map')
    assert decode_polygon_map(received[2])[1] == []
    assert publisher.published == 3 and publisher.context.ok()


def test_ctu_text_map_and_frame_override(ros):
    """A CTU text map is published with all its obstacles; frame_id overrides the file's."""
    source = ctu_map('original/potholes-cell.txt')
    _publisher(ros, source, poll_period=0.0, frame_id='odom')
    received = _listen(ros)
    wait_for(lambda: received, DEADLINE, 'the latched CTU map')
    boundary, obstacles, frame = decode_polygon_map(received[0])
    expected = load_map(source)
    assert frame == 'odom' and len(obstacles) == len(expected.obstacles)
    np.testing.assert_allclose(boundary, expected.boundary, atol=1e-5)


def test_missing_map_file_is_logged_and_not_fatal(ros, tmp_path, capfd):
    """A missing file is logged once; the node keeps running and publishes it once present."""
    path = tmp_path / 'later.yaml'
    publisher = _publisher(ros, path, poll_period=0.05)
    received = _listen(ros)
    path.write_text(_yaml_map(SQUARE, []))
    wait_for(lambda: received, DEADLINE, 'the map once the file exists')
    assert publisher.published == 1
    err = capfd.readouterr().err
    assert err.count('map not published') == 1 and 'later.yaml' in err


def _goals_command() -> tuple[list[str], dict[str, str]]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))
    beside = Path(sys.executable).parent / 'goals_publisher'
    found = str(beside) if beside.is_file() else shutil.which('goals_publisher')
    if found:
        return [found], env
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')])
    code = ('import sys; from tsp_mds_planner.ros.publishers import goals_publisher_main; '
            'sys.exit(goals_publisher_main())')
    return [sys.executable, '-c', code], env


def test_files_alone_make_a_working_stack(ros, tmp_path):
    """Map file -> polygon_map_publisher -> planner <- goals_publisher: a tour arrives."""
    map_path = tmp_path / 'map.yaml'
    map_path.write_text(_yaml_map(SQUARE, OBSTACLES))
    goals_path = tmp_path / 'goals.txt'
    goals_path.write_text('# x y\n' + ''.join(f'{x} {y}\n' for x, y in GOALS))
    probe = ros.probe()
    _publisher(ros, map_path)
    ros.planner()
    wait_ready(probe)
    command, env = _goals_command()
    command += ['--ros-args', '-r', f'__ns:={ros.namespace}', '-p',
                f'goals_file:={goals_path}', '-p', 'wait_timeout:=20.0']
    result = subprocess.run(command, env=env, capture_output=True, text=True,
                            timeout=FIRST_DEADLINE, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f'published {len(GOALS)} goals' in result.stderr + result.stdout
    tour = wait_for(lambda: probe.tours and probe.paths and probe.orders, DEADLINE, 'a tour')
    assert sorted(probe.orders[0]) == list(range(len(GOALS)))
    assert tour and covered(PolygonMap.from_rings(SQUARE, OBSTACLES), path_to_xy(probe.paths[0]))

    bad = tmp_path / 'bad.txt'
    bad.write_text('1 2 3\n')
    command, env = _goals_command()
    result = subprocess.run(command + ['--ros-args', '-p', f'goals_file:={bad}'], env=env,
                            capture_output=True, text=True, timeout=FIRST_DEADLINE,
                            stdin=subprocess.DEVNULL)
    assert result.returncode == 2 and "line 1: expected 'x y'" in result.stderr


def _map_server_files(folder: Path) -> Path:
    """Return a 5 m x 4 m room with one block, as map_saver would write it (PGM + YAML)."""
    from PIL import Image

    pixels = np.full((80, 100), 254, dtype=np.uint8)
    pixels[[0, -1], :] = pixels[:, [0, -1]] = 0
    pixels[30:50, 40:60] = 0
    pixels[5:8, 5:8] = 205  # a patch of unknown
    Image.fromarray(pixels).save(folder / 'room.pgm')
    path = folder / 'room.yaml'
    path.write_text('image: room.pgm\nresolution: 0.05\norigin: [-0.05, -0.05, 0.0]\n'
                    'negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n')
    return path


def test_map_server_map_as_occupancy_grid(ros, tmp_path):
    """publish_as occupancy_grid latches the map_server grid on map, cell for cell."""
    from nav_msgs.msg import OccupancyGrid

    from tsp_mds_planner.io.map_server import load_occupancy_grid

    path = _map_server_files(tmp_path)
    _publisher(ros, path, poll_period=0.0, publish_as='occupancy_grid')
    received: list[OccupancyGrid] = []
    ros.probe().node.create_subscription(OccupancyGrid, 'map', received.append, MAP_QOS)
    msg = wait_for(lambda: received, DEADLINE, 'the latched grid')[0]
    expected = load_occupancy_grid(path)
    assert (msg.info.width, msg.info.height) == (100, 80) and msg.header.frame_id == 'map'
    assert msg.info.resolution == pytest.approx(0.05)
    assert msg.info.origin.position.x == pytest.approx(-0.05)
    np.testing.assert_array_equal(np.asarray(msg.data, dtype=np.int8).reshape(80, 100),
                                  expected.cells)


def test_map_server_map_as_polygons(ros, tmp_path):
    """publish_as polygon converts a map_server map as load_map does (same polygons)."""
    path = _map_server_files(tmp_path)
    _publisher(ros, path, poll_period=0.0, min_obstacle_area=0.05)
    received = _listen(ros)
    wait_for(lambda: received, DEADLINE, 'the latched polygon map')
    boundary, obstacles, frame = decode_polygon_map(received[0])
    expected = load_map(path, min_obstacle_area=0.05)
    assert frame == 'map' and len(obstacles) == len(expected.obstacles) == 1
    np.testing.assert_allclose(boundary, expected.boundary, atol=1e-5)


def test_publish_as_is_validated_and_needs_a_map_server_map(ros, tmp_path):
    """An unknown publish_as is refused; a polygon map is not published as a grid."""
    from tsp_mds_planner.errors import InvalidParameterError

    path = tmp_path / 'map.yaml'
    path.write_text(_yaml_map(SQUARE, []))
    with pytest.raises(InvalidParameterError, match='publish_as must be one of polygon, '
                                                    'occupancy_grid'):
        _publisher(ros, path, publish_as='pointcloud')
    publisher = _publisher(ros, path, poll_period=0.0, publish_as='occupancy_grid')
    assert publisher.published == 0 and not publisher.check()


def test_files_alone_feed_the_occupancy_grid_planner(ros, tmp_path):
    """A map_server map published as a grid drives the node with map_topic_type occupancy_grid."""
    path = _map_server_files(tmp_path)
    probe = ros.probe()
    _publisher(ros, path, poll_period=0.0, publish_as='occupancy_grid')
    ros.planner(map_topic_type='occupancy_grid', robot_radius=0.1)
    wait_ready(probe)
    goals = [[0.5, 0.5], [4.5, 0.5], [4.5, 3.5], [0.5, 3.5]]
    stamp = probe.request(goals)
    _, path_msg, order = wait_answer(probe, stamp)
    assert sorted(order) == [0, 1, 2, 3]
    block = [[2.0, 1.5], [3.0, 1.5], [3.0, 2.5], [2.0, 2.5]]
    assert covered(PolygonMap.from_rings([[0, 0], [5, 0], [5, 4], [0, 4]], [block]),
                   path_to_xy(path_msg))


@pytest.mark.parametrize('executable, value, expected', [
    ('goals_publisher', 'wait_timeout:=-5.0', 'wait_timeout must be in [0, 1000000], got -5.0'),
    ('goals_publisher', 'period:=abc', "period must be of type float, got 'abc'"),
    ('polygon_map_publisher', 'poll_period:=-1.0', 'poll_period must be in [0, 3600], got -1.0'),
    ('polygon_map_publisher', 'publish_as:=png',
     "publish_as must be one of polygon, occupancy_grid, got 'png'"),
])
def test_publishers_refuse_bad_parameters_in_one_line(executable, value, expected):
    """A bad start-up parameter of a publisher: one error line naming it, exit code 2."""
    command = [str(Path(sys.executable).parent / executable), '--ros-args', '-p', value]
    out = subprocess.run(command, capture_output=True, text=True, timeout=120,
                         stdin=subprocess.DEVNULL)
    lines = (out.stdout + out.stderr).strip().splitlines()
    assert out.returncode == 2, lines
    assert len(lines) == 1 and expected in lines[0], lines
