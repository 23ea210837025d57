"""Tests of the ROS message conversions (no DDS: messages are built and read in memory)."""

import math

from geometry_msgs.msg import Point32, PolygonStamped
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from tsp_mds_planner.ros.messages import (decode_polygon_map, encode_polygon_map, make_header,
                                          order_to_msg, path_to_xy, polyline_to_path,
                                          pose_array_to_xy, quaternion_to_yaw,
                                          xy_to_pose_array, yaw_to_quaternion)

SQUARE = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]
BOX = [[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]]
TRIANGLE = [[6.0, 6.0], [8.0, 6.0], [7.0, 8.0]]


def _polygon(points, frame_id='map'):
    msg = PolygonStamped()
    msg.header.frame_id = frame_id
    msg.polygon.points = [Point32(x=float(x), y=float(y)) for x, y in points]
    return msg


def test_round_trip_keeps_rings_and_frame():
    """Encoding then decoding gives back the boundary, every obstacle and the frame."""
    boundary, obstacles, frame = decode_polygon_map(
        encode_polygon_map(SQUARE, [BOX, TRIANGLE], 'world'))
    np.testing.assert_array_equal(boundary, SQUARE)
    assert len(obstacles) == 2
    np.testing.assert_array_equal(obstacles[0], BOX)
    np.testing.assert_array_equal(obstacles[1], TRIANGLE)
    assert frame == 'world'


def test_encoding_closes_every_ring():
    """Each ring is written closed (its first point repeated), closed input is not doubled."""
    msg = encode_polygon_map(SQUARE + SQUARE[:1], [BOX])
    xy = [(p.x, p.y) for p in msg.polygon.points]
    assert len(xy) == 5 + 5
    assert xy[0] == xy[4] and xy[5] == xy[9]


@pytest.mark.parametrize('points, rings', [
    # A plain one-ring polygon (unclosed) is a map without obstacles.
    (SQUARE, [SQUARE]),
    # Closed boundary, then an unclosed last obstacle: closed implicitly.
    (SQUARE + SQUARE[:1] + BOX, [SQUARE, BOX]),
    # Everything closed.
    (SQUARE + SQUARE[:1] + BOX + BOX[:1], [SQUARE, BOX]),
    # A point equal to an earlier, non-first point does not end the ring.
    ([[0, 0], [4, 0], [4, 4], [2, 2], [4, 4], [0, 4], [0, 0]],
     [[[0, 0], [4, 0], [4, 4], [2, 2], [4, 4], [0, 4]]]),
])
def test_decoding_splits_rings_where_the_first_point_repeats(points, rings):
    """A ring ends exactly where its first point repeats; an unclosed last ring is closed."""
    boundary, obstacles, _ = decode_polygon_map(_polygon(points))
    decoded = [boundary, *obstacles]
    assert len(decoded) == len(rings)
    for got, want in zip(decoded, rings):
        np.testing.assert_array_equal(got, want)


def test_empty_message_decodes_to_empty_boundary():
    """An empty PolygonStamped gives an empty boundary, no obstacles and an empty frame."""
    boundary, obstacles, frame = decode_polygon_map(PolygonStamped())
    assert boundary.shape == (0, 2) and obstacles == [] and frame == ''


def test_coordinates_travel_as_float32():
    """After serialization (Point32 is float32) rings still close and decode to float32 values."""
    ring = [[0.1, 0.1], [10.3, 0.1], [10.3, 10.7]]
    wire = serialize_message(encode_polygon_map(ring, [ring]))
    boundary, obstacles, _ = decode_polygon_map(deserialize_message(wire, PolygonStamped))
    np.testing.assert_array_equal(boundary, np.float32(ring).astype(float))
    assert len(obstacles) == 1


def test_pose_array_round_trip_and_yaw():
    """xy_to_pose_array and pose_array_to_xy are inverse; yaws survive as quaternions."""
    xy = np.array([[1.0, 2.0], [3.5, -4.0]])
    msg = xy_to_pose_array(xy, 'map', yaws=[0.5, -2.0])
    np.testing.assert_array_equal(pose_array_to_xy(msg), xy)
    assert msg.header.frame_id == 'map'
    assert quaternion_to_yaw(msg.poses[0].orientation) == pytest.approx(0.5)
    assert quaternion_to_yaw(msg.poses[1].orientation) == pytest.approx(-2.0)
    assert pose_array_to_xy(xy_to_pose_array([])).shape == (0, 2)


def test_polyline_path_orients_along_travel():
    """
    Each path pose faces the next point.

    A pose before a zero-length step faces the next non-zero one (where the path goes on); the last
    pose keeps its arrival.
    """
    pts = [[0, 0], [1, 0], [1, 0], [1, 2], [0, 2]]
    path = polyline_to_path(pts, make_header('map'))
    np.testing.assert_array_equal(path_to_xy(path), pts)
    yaws = [quaternion_to_yaw(p.pose.orientation) for p in path.poses]
    assert yaws == pytest.approx([0.0, math.pi / 2, math.pi / 2, math.pi, math.pi])
    assert all(p.header.frame_id == 'map' for p in path.poses)


def test_yaw_quaternion_is_unit():
    """yaw_to_quaternion gives a unit quaternion about z."""
    q = yaw_to_quaternion(1.234)
    assert q.x == 0.0 and q.y == 0.0
    assert q.z ** 2 + q.w ** 2 == pytest.approx(1.0)


def test_order_message_is_one_dimensional():
    """order_to_msg carries the indices with a one-dimensional layout labelled 'order'."""
    msg = order_to_msg(np.array([0, 2, 1]))
    assert list(msg.data) == [0, 2, 1]
    assert msg.layout.dim[0].label == 'order' and msg.layout.dim[0].size == 3


@pytest.mark.parametrize('frame_id', ['', 'm', 'ma', 'map', 'odom', 'a_frame', 'abcdefgh'])
@pytest.mark.parametrize('shape', [(1, 1), (3, 5), (7, 9), (64, 33)])
def test_serialized_grid_is_decoded_in_place(frame_id, shape):
    """
    decode_grid_message gives the header, info and cells of a serialized OccupancyGrid.

    The cells are a view of the buffer, for every alignment of the frame name and the data.
    """
    from array import array

    from nav_msgs.msg import OccupancyGrid
    from tsp_mds_planner.ros.messages import decode_grid_message, _grid_data_offset

    rng = np.random.default_rng(len(frame_id) * 100 + shape[0])
    cells = rng.integers(-1, 101, size=shape).astype(np.int8)
    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    msg.info.map_load_time.sec = 7
    msg.info.resolution = 0.05
    msg.info.height, msg.info.width = shape
    msg.info.origin.position.x, msg.info.origin.position.y = -3.5, 2.25
    msg.info.origin.orientation.z, msg.info.origin.orientation.w = 0.6, 0.8
    msg.data = array('b', cells.tobytes())
    data = serialize_message(msg)
    assert _grid_data_offset(data) is not None, 'the in-place path was not taken'
    decoded, got = decode_grid_message(data)
    full = deserialize_message(data, OccupancyGrid)
    full.data = []
    assert decoded == full
    np.testing.assert_array_equal(got.reshape(shape), cells)
    assert not got.flags.writeable and got.base is not None


def test_grid_with_an_unknown_layout_is_deserialized_whole():
    """
    A buffer whose layout does not fit is deserialized by rclpy instead.

    Here a trailing extra byte run; a malformed one raises.
    """
    from nav_msgs.msg import OccupancyGrid
    from tsp_mds_planner.ros.messages import decode_grid_message, _grid_data_offset

    msg = OccupancyGrid()
    msg.info.width, msg.info.height = 2, 2
    msg.data = [0, 100, -1, 50]
    data = serialize_message(msg) + bytes(16)
    assert _grid_data_offset(data) is None
    decoded, cells = decode_grid_message(data)
    assert cells.tolist() == [0, 100, -1, 50] and decoded.info.width == 2
    with pytest.raises(RuntimeError, match='failed to deserialize'):
        decode_grid_message(data[:20])
