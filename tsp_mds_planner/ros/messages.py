"""
Conversions between ROS 2 messages and the planner core's numpy arrays.

The polygon-map encoding (topic ``polygon_map``, ``geometry_msgs/msg/PolygonStamped``) is a
contract shared by the node, the demo, tests and any other publisher: the points are closed rings
one after another; a ring ends where a point repeats that ring's first point exactly; ring 0 is
the outer boundary, every further ring an obstacle; an unclosed last ring is closed implicitly
(so a plain one-ring PolygonStamped is a map without obstacles). Coordinates travel as float32
(``geometry_msgs/msg/Point32``).
"""

from __future__ import annotations

import math
import struct
from typing import Any, Iterable, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point32, PolygonStamped, Pose, PoseArray, PoseStamped, Quaternion
from nav_msgs.msg import OccupancyGrid, Path
import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header, Int32MultiArray, MultiArrayDimension

from ..geometry.rings import open_ring
from ..planner import FleetTour, Tour

__all__ = [
    'DIAGNOSTICS_QOS',
    'GOALS_QOS',
    'MAP_QOS',
    'MARKERS_QOS',
    'SERVICE_QOS',
    'TOUR_QOS',
    'decode_grid_message',
    'decode_polygon_map',
    'encode_polygon_map',
    'make_header',
    'order_to_msg',
    'path_headings',
    'path_to_xy',
    'polyline_to_path',
    'pose_array_to_xy',
    'pose_to_xy',
    'poses_to_path',
    'quaternion_to_yaw',
    'robot_tours',
    'stamp_nanoseconds',
    'stamp_time',
    'tour_fields',
    'tour_poses',
    'waypoint_poses',
    'xy_to_pose_array',
    'yaw_to_quaternion',
]


def _reliable(depth: int, latched: bool) -> QoSProfile:
    durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


# QoS of the planner's topics: contracts shared by the node, the publishers and the tests.
#: ``polygon_map`` / ``map``: latched like map_server's ``/map``, a late node gets the map.
MAP_QOS = _reliable(1, latched=True)
#: ``goals``: one request per message; deep, so that a burst is queued rather than overwritten
#: while the executor drains it into the scheduler (which plans in its own thread).
GOALS_QOS = _reliable(1000, latched=False)
#: ``tour``, ``tour_path``, ``tour_order``: latched for late subscribers (RViz), deep enough
#: that a burst of answers is not overwritten.
TOUR_QOS = _reliable(100, latched=True)
#: ``plan_tour`` service and the action's goal, result and cancel services (both sides): the
#: default depth of 10 loses calls of more than 10 concurrent callers (requests or replies
#: overwritten before they are taken).
SERVICE_QOS = _reliable(1000, latched=False)
#: ``~/markers``: latched, every message is complete.
MARKERS_QOS = _reliable(1, latched=True)
#: ``/diagnostics``.
DIAGNOSTICS_QOS = _reliable(10, latched=False)


def encode_polygon_map(boundary, obstacles: Iterable = (), frame_id: str = '',
                       stamp: Time | None = None) -> PolygonStamped:
    """
    Encode a polygon map as a ``PolygonStamped`` of closed rings (boundary first).

    Parameters
    ----------
    boundary:
        (k, 2) outer ring; a repeated closing point is optional.
    obstacles:
        Obstacle rings, same rules as the boundary.
    frame_id:
        The map frame (empty: the receiving node's ``frame_id`` parameter).
    stamp:
        Header stamp (default: zero).

    """
    msg = PolygonStamped()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    points = []
    for ring in (boundary, *obstacles):
        arr = open_ring(np.asarray(ring, dtype=float).reshape(-1, 2))
        if len(arr) == 0:
            continue
        # Each ring is written closed so the decoder can find where it ends.
        for x, y in np.vstack([arr, arr[:1]]):
            points.append(Point32(x=float(x), y=float(y), z=0.0))
    msg.polygon.points = points
    return msg


def decode_polygon_map(msg: PolygonStamped) -> tuple[np.ndarray, list[np.ndarray], str]:
    """
    Decode a ``PolygonStamped`` map into ``(boundary, obstacles, frame_id)``.

    Rings are returned as unclosed (k, 2) float arrays; geometric validity is not checked here
    (that is :meth:`~tsp_mds_planner.polygon_map.PolygonMap.from_rings`'s job). An empty message
    gives an empty boundary.
    """
    rings: list[np.ndarray] = []
    current: list[tuple[float, float]] = []
    for p in msg.polygon.points:
        xy = (float(p.x), float(p.y))
        if current and xy == current[0]:
            # The ring's first point repeats exactly: the ring is closed.
            rings.append(np.asarray(current, dtype=float).reshape(-1, 2))
            current = []
        else:
            current.append(xy)
    if current:
        rings.append(np.asarray(current, dtype=float).reshape(-1, 2))  # implicitly closed
    boundary = rings[0] if rings else np.zeros((0, 2))
    return boundary, rings[1:], msg.header.frame_id


def decode_grid_message(data: bytes) -> tuple[OccupancyGrid, np.ndarray]:
    """
    Decode a serialized ``OccupancyGrid`` into the message without its cells and the cells.

    The cells are a read-only int8 view of ``data`` (no copy): only the header and the map
    info are deserialized by rclpy, from a copy of the message's first bytes with an empty
    ``data`` (rclpy would otherwise convert every cell into an ``array.array``: 0.1 s per 16
    million cells, in the executor's thread). The offset of ``data`` follows from the CDR
    layout of the fields before it (plain CDR, either byte order); where it does not fit the
    buffer, the whole message is deserialized instead. Raises what
    ``rclpy.serialization.deserialize_message`` raises for a malformed message.
    """
    start = _grid_data_offset(data)
    if start is not None:
        head = data[:start - 4] + bytes(4)  # the same message with an empty data sequence
        msg = deserialize_message(head, OccupancyGrid)
        count = struct.unpack_from('<I' if data[1] == 1 else '>I', data, start - 4)[0]
        return msg, np.frombuffer(data, dtype=np.int8, count=count, offset=start)
    msg = deserialize_message(data, OccupancyGrid)
    cells = np.frombuffer(msg.data, dtype=np.int8)
    msg.data = []
    return msg, cells


#: Bytes of ``nav_msgs/MapMetaData`` before its 8-byte-aligned ``origin``: ``map_load_time``
#: (8), ``resolution`` (4), ``width`` and ``height`` (4 each); the pose is 7 float64.
_INFO_HEAD, _POSE_BYTES = 20, 56


def _grid_data_offset(data: bytes) -> int | None:
    """
    Offset of the first cell of a serialized OccupancyGrid.

    None if the layout does not fit the buffer: an encapsulation other than plain CDR, or a
    truncated message.
    """
    if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
        return None
    order = '<' if data[1] == 1 else '>'

    def align(offset: int, size: int) -> int:
        # CDR aligns relative to the end of the 4-byte encapsulation header.
        return 4 + -(-(offset - 4) // size) * size

    offset = 4 + 8  # header.stamp
    frame_bytes = struct.unpack_from(order + 'I', data, offset)[0]
    offset = align(offset + 4 + frame_bytes, 4) + _INFO_HEAD
    offset = align(offset, 8) + _POSE_BYTES
    offset = align(offset, 4)
    if offset + 4 > len(data):
        return None
    count = struct.unpack_from(order + 'I', data, offset)[0]
    start = offset + 4
    # The cells end the message (plain CDR pads it to at most 8 bytes beyond them).
    if not 0 <= len(data) - (start + count) < 8:
        return None
    return start


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Return the quaternion of a rotation by ``yaw`` about z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def quaternion_to_yaw(q: Quaternion) -> float:
    """Return the rotation about z of a quaternion (its yaw)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def stamp_nanoseconds(stamp: Time) -> int:
    """Return a ``builtin_interfaces/Time`` as integer nanoseconds (exact)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_time(nanoseconds: int) -> Time:
    """Integer nanoseconds as a ``builtin_interfaces/Time``."""
    sec, nanosec = divmod(int(nanoseconds), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def make_header(frame_id: str, stamp: Time | None = None) -> Header:
    """Return a header with the given frame and stamp (zero stamp if None)."""
    header = Header(frame_id=frame_id)
    if stamp is not None:
        header.stamp = stamp
    return header


def pose_to_xy(pose: Pose) -> np.ndarray:
    """Return the (2,) x, y position of a ``Pose``."""
    return np.array([pose.position.x, pose.position.y], dtype=float)


def pose_array_to_xy(msg: PoseArray) -> np.ndarray:
    """Return the (n, 2) x, y positions of a ``PoseArray``."""
    return np.array([[p.position.x, p.position.y] for p in msg.poses],
                    dtype=float).reshape(-1, 2)


def xy_to_pose_array(xy, frame_id: str = '', stamp: Time | None = None,
                     yaws: Sequence[float] | None = None) -> PoseArray:
    """Return a ``PoseArray`` with one pose per (x, y) row (yaw 0 unless given)."""
    msg = PoseArray(header=make_header(frame_id, stamp))
    for i, (x, y) in enumerate(np.asarray(xy, dtype=float).reshape(-1, 2)):
        pose = Pose()
        pose.position.x, pose.position.y = float(x), float(y)
        pose.orientation = yaw_to_quaternion(yaws[i] if yaws is not None else 0.0)
        msg.poses.append(pose)
    return msg


def poses_to_path(poses: Sequence[Pose], header: Header) -> Path:
    """Return a ``Path`` of the given poses, every pose stamped with ``header``."""
    return Path(header=header, poses=[PoseStamped(header=header, pose=p) for p in poses])


def _stops(tour: Tour, goal_poses: Sequence[Pose], start: Pose | None,
           end: Pose | None) -> list[tuple[np.ndarray, Pose]]:
    """
    Every stop of a tour in order as (position as used, the pose it came from).

    The start (``start`` where given, else the first goal), the goals, and the start again for a
    closed tour or ``end`` for a fixed one.
    """
    stops = [(tour.goals[int(i)], goal_poses[int(i)]) for i in tour.order]
    if start is not None and tour.start is not None:
        stops.insert(0, (tour.start, start))
    if tour.end_mode == 'closed' and stops:
        stops.append(stops[0])
    elif tour.end_mode == 'fixed' and end is not None and tour.end is not None:
        stops.append((tour.end, end))
    return stops


def _moved(template: Pose, xy, yaw: float | None = None) -> Pose:
    """
    ``template`` at ``xy`` (as used: possibly snapped), with its z and orientation.

    Or with the heading ``yaw`` if given.
    """
    pose = Pose()
    pose.position.x, pose.position.y = (float(v) for v in xy)
    pose.position.z = template.position.z
    pose.orientation = template.orientation if yaw is None else yaw_to_quaternion(yaw)
    return pose


def tour_poses(tour: Tour, goal_poses: Sequence[Pose], start: Pose | None = None,
               end: Pose | None = None) -> list[Pose]:
    """
    Return the poses of a tour in visiting order.

    The start (``start``, else the first goal), the goals at their used (snapped) positions with
    their own orientation and z, and the end (the start again for a closed tour, ``end`` for a
    fixed one).
    """
    return [_moved(template, xy) for xy, template in _stops(tour, goal_poses, start, end)]


def waypoint_poses(tour: Tour, goal_poses: Sequence[Pose], start: Pose | None = None,
                   end: Pose | None = None, *, keep_orientations: bool = False) -> list[Pose]:
    """
    Return the poses to drive through to follow a tour (Nav2's FollowWaypoints).

    The goals in visiting order, then ``end`` for a fixed tour or the start again for a closed one
    (the start itself is left out where it is not a goal: the robot is there already).

    Each is oriented along ``tour.path`` where it leaves towards the next waypoint (the last
    along its arrival), or with ``keep_orientations`` as its pose (goal, start or end) is.
    """
    stops = _stops(tour, goal_poses, start, end)
    if start is not None and tour.start is not None:
        stops = stops[1:]
    if keep_orientations:
        return [_moved(template, xy) for xy, template in stops]
    yaws = _headings_at(tour.path, [xy for xy, _ in stops])
    return [_moved(template, xy, yaw) for (xy, template), yaw in zip(stops, yaws)]


def tour_fields(tour: Tour, goal_poses: Sequence[Pose], start: Pose | None, end: Pose | None,
                header: Header, *, keep_orientations: bool = False) -> dict[str, Any]:
    """
    Return one tour's ``order``, ``tour``, ``tour_path``, ``waypoints`` and ``length`` fields.

    As PlanTour's result and a fleet's ``RobotTour`` carry them (paths stamped with ``header``).
    """
    return {'order': [int(i) for i in tour.order],
            'tour': poses_to_path(tour_poses(tour, goal_poses, start, end), header),
            'tour_path': polyline_to_path(tour.path, header),
            'waypoints': poses_to_path(waypoint_poses(tour, goal_poses, start, end,
                                                      keep_orientations=keep_orientations),
                                       header),
            'length': float(tour.length)}


def robot_tours(fleet: FleetTour) -> list[Tour]:
    """
    Each robot's tour of a fleet as a :class:`~tsp_mds_planner.planner.Tour` from its start.

    So :func:`tour_poses` and :func:`waypoint_poses` convert it as they convert one robot's.
    """
    return [Tour(order=robot.order, goals=fleet.goals, length=robot.length, path=robot.path,
                 end_mode=robot.end_mode, start=robot.start, end=robot.end)
            for robot in fleet.tours]


def path_headings(xy) -> np.ndarray:
    """
    Return the heading of a polyline at each of its points.

    The direction of the first segment of non-zero length that leaves it (at or after the point);
    the points after the last such segment keep its direction (their arrival); all 0 for a polyline
    without one.
    """
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    steps = np.diff(pts, axis=0)
    moving = np.flatnonzero(np.any(steps != 0.0, axis=1))
    if not len(moving):
        return np.zeros(len(pts))
    angles = np.arctan2(steps[moving, 1], steps[moving, 0])
    leaving = np.searchsorted(moving, np.arange(len(pts)))
    return angles[np.minimum(leaving, len(moving) - 1)]


def _headings_at(path, points) -> list[float]:
    """
    :func:`path_headings` of ``path`` at ``points``, which lie on it in this order.

    The stops of the tour it was built from: their positions are its points, exactly.
    """
    rows = np.asarray(path, dtype=float).reshape(-1, 2).tolist()
    headings = path_headings(rows)
    out, j = [], 0
    for point in points:
        target = [float(point[0]), float(point[1])]
        while j < len(rows) and rows[j] != target:
            j += 1
        if j == len(rows):
            raise ValueError(f'waypoint {target} is not on the tour path')
        out.append(float(headings[j]))
    return out


def polyline_to_path(xy, header: Header) -> Path:
    """
    Return a ``Path`` along a polyline, each pose oriented along the direction of travel.

    :func:`path_headings`: the segment leaving it; the last pose keeps its arrival.
    """
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    poses = []
    for (x, y), yaw in zip(pts, path_headings(pts)):
        pose = Pose()
        pose.position.x, pose.position.y = float(x), float(y)
        pose.orientation = yaw_to_quaternion(float(yaw))
        poses.append(pose)
    return poses_to_path(poses, header)


def path_to_xy(msg: Path) -> np.ndarray:
    """Return the (k, 2) x, y positions of a ``Path``."""
    return np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses],
                    dtype=float).reshape(-1, 2)


def order_to_msg(order: Sequence[int]) -> Int32MultiArray:
    """Return a visiting order as a one-dimensional ``Int32MultiArray`` (label ``order``)."""
    data = [int(i) for i in order]
    msg = Int32MultiArray(data=data)
    msg.layout.dim = [MultiArrayDimension(label='order', size=len(data), stride=len(data))]
    return msg
