"""
The robot's pose and a request's poses in the map frame, as a Nav2 server finds them.

- :class:`FrameTransforms` looks up planar transforms in TF when ``tf2_ros`` is importable (an
  apt install of ROS 2); without it only the map frame itself is known, and a pose in another
  frame is refused with a message saying that TF is not available.
- :class:`RobotPoseSource` gives the robot's pose in the map frame: the transform from the map
  frame to ``robot_base_frame`` in TF first, else the newest ``PoseWithCovarianceStamped`` on
  ``robot_pose_topic`` (``amcl_pose`` by default, subscribed reliable and transient local as AMCL
  publishes it). ``robot_pose_timeout`` > 0 refuses a pose older than that; 0 accepts any age,
  since AMCL publishes only after its filter updates and a robot at rest has an old pose.
- :class:`RequestFrames` puts the poses of a request (goals, start and end, all in the frame of
  the goals' header) into the map frame, with the robot's pose as the start where the request
  asks for it: what every request path of the node (the ``goals`` topic, ``plan_tour``) uses.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Sequence

from geometry_msgs.msg import Pose, PoseArray, PoseWithCovarianceStamped
import numpy as np
from rclpy.node import Node
from rclpy.time import Time

from .messages import MAP_QOS, quaternion_to_yaw, yaw_to_quaternion

try:
    import tf2_ros
except ImportError:  # the PyPI wheels have no tf2_ros: the pose topic only
    tf2_ros = None

#: True when TF lookups are possible (``tf2_ros`` importable).
TF_AVAILABLE = tf2_ros is not None
#: Why there are no TF lookups here (the reason the tests that need TF skip with, too).
NO_TF = 'TF is not available here (tf2_ros cannot be imported)'
#: QoS of ``robot_pose_topic``: as AMCL publishes ``amcl_pose`` (reliable, transient local,
#: depth 1), so the newest pose is there even if it was published before the planner started.
ROBOT_POSE_QOS = MAP_QOS


class TransformUnavailable(Exception):
    """
    A frame that cannot be transformed into the map frame; the message says why.

    The request's poses are then INVALID_GOALS.
    """


class NoRobotPose(Exception):
    """No usable robot pose (NO_ROBOT_POSE); the message names every source tried."""


@dataclass(frozen=True)
class PlanarTransform:
    """A rigid transform of the plane: rotate by ``yaw``, then translate by ``(x, y)``."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def apply(self, x: float, y: float, yaw: float = 0.0) -> tuple[float, float, float]:
        """Transform a point with a heading."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (self.x + c * x - s * y, self.y + s * x + c * y, yaw + self.yaw)

    def pose(self, pose: Pose) -> Pose:
        """``pose`` transformed (its z kept; its orientation becomes a rotation about z)."""
        x, y, yaw = self.apply(pose.position.x, pose.position.y,
                               quaternion_to_yaw(pose.orientation))
        return planar_pose(x, y, yaw, pose.position.z)


def planar_pose(x: float, y: float, yaw: float, z: float = 0.0) -> Pose:
    """Return a ``Pose`` at ``(x, y, z)`` rotated by ``yaw`` about z."""
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
    pose.orientation = yaw_to_quaternion(float(yaw))
    return pose


def _planar(transform: Any) -> PlanarTransform:
    t = transform.transform
    return PlanarTransform(t.translation.x, t.translation.y, quaternion_to_yaw(t.rotation))


class FrameTransforms:
    """Planar transforms between frames, from TF when it is available."""

    def __init__(self, node: Node) -> None:
        """Listen to TF on ``node`` if ``tf2_ros`` is importable."""
        self._buffer = self._listener = None
        if TF_AVAILABLE:
            self._buffer = tf2_ros.Buffer()
            self._listener = tf2_ros.TransformListener(self._buffer, node)

    @property
    def available(self) -> bool:
        """Return True when TF lookups are possible."""
        return self._buffer is not None

    def lookup(self, target: str, source: str) -> tuple[PlanarTransform, Time]:
        """
        Return the newest transform taking ``source`` coordinates into ``target`` and its stamp.

        Zero for the identity of a frame with itself.

        Raises :class:`TransformUnavailable` when TF is not available or has no such transform.
        """
        if target == source:
            return PlanarTransform(), Time()
        if self._buffer is None:
            raise TransformUnavailable(NO_TF)
        try:
            stamped = self._buffer.lookup_transform(target, source, Time())
        except (tf2_ros.LookupException, tf2_ros.ConnectivityException,
                tf2_ros.ExtrapolationException) as err:
            raise TransformUnavailable(f'no TF transform from "{source}" to "{target}": '
                                       f'{err}') from None
        return _planar(stamped), Time.from_msg(stamped.header.stamp)

    def destroy(self) -> None:
        """Stop listening to TF."""
        if self._listener is not None:
            self._listener.unregister()
            self._buffer = self._listener = None


@dataclass(frozen=True)
class RobotPose:
    """The robot's pose in the map frame and where it came from (e.g. ``topic /amcl_pose``)."""

    pose: Pose
    source: str


class RobotPoseSource:
    """The robot's pose in the map frame (see the module docstring)."""

    def __init__(self, node: Node, transforms: FrameTransforms, topic: str) -> None:
        """Subscribe to ``topic`` on ``node``; TF lookups go through ``transforms``."""
        self._node = node
        self._transforms = transforms
        self.topic = node.resolve_topic_name(topic)
        self._latest: PoseWithCovarianceStamped | None = None
        self._subscription = node.create_subscription(
            PoseWithCovarianceStamped, topic, self._on_pose, ROBOT_POSE_QOS)

    def _on_pose(self, msg: PoseWithCovarianceStamped) -> None:
        self._latest = msg

    def destroy(self) -> None:
        """Stop listening to the pose topic."""
        self._node.destroy_subscription(self._subscription)

    def pose(self, map_frame: str, base_frame: str, timeout: float = 0.0) -> RobotPose:
        """
        Return the robot's pose in ``map_frame``.

        TF ``map_frame -> base_frame`` first, then the pose topic.

        ``timeout`` > 0 refuses a pose older than that many seconds (by the node's clock).
        Raises :class:`NoRobotPose` naming every source tried and why it failed.
        """
        now = self._node.get_clock().now()
        tried = []
        tf_name = f'TF {map_frame} -> {base_frame}'
        try:
            transform, stamp = self._transforms.lookup(map_frame, base_frame)
            _check_age(now, stamp, timeout)
            return RobotPose(planar_pose(transform.x, transform.y, transform.yaw), tf_name)
        except (TransformUnavailable, NoRobotPose) as err:
            tried.append(f'{tf_name}: {err}')
        topic_name = f'topic {self.topic}'
        msg = self._latest
        try:
            if msg is None:
                raise NoRobotPose('no message received')
            _check_age(now, Time.from_msg(msg.header.stamp), timeout)
            frame = msg.header.frame_id or map_frame
            transform, _ = self._transforms.lookup(map_frame, frame)
            return RobotPose(transform.pose(msg.pose.pose), topic_name)
        except (TransformUnavailable, NoRobotPose) as err:
            tried.append(f'{topic_name}: {err}')
        raise NoRobotPose(f'no robot pose ({"; ".join(tried)})')


def _check_age(now: Time, stamp: Time, timeout: float) -> None:
    if timeout <= 0.0 or stamp.nanoseconds == 0:
        return  # no age check; a zero stamp is TF's "static", never too old
    age = (now - stamp).nanoseconds * 1e-9
    if age > timeout:
        raise NoRobotPose(f'the newest pose is {age:.3g} s old, more than '
                          f'robot_pose_timeout={timeout:g} s')


@dataclass(frozen=True)
class MapPoses:
    """
    A request's poses in the map frame ``frame``: goals, start, end, further poses, and source.

    ``frame`` is '' for the frame of whichever map the request is planned on; start and end None
    where not given; where the start came from when it is the robot's pose ('' otherwise); any
    further poses of the request (``extra``: a fleet's starts and ends).
    """

    frame: str
    goals: Sequence[Pose]
    start: Pose | None = None
    end: Pose | None = None
    start_source: str = ''
    extra: Sequence[Pose] = ()

    def goals_xy(self) -> np.ndarray:
        """Return the (n, 2) goal positions."""
        return np.array([[p.position.x, p.position.y] for p in self.goals],
                        dtype=float).reshape(-1, 2)


def pose_xy(pose: Pose | None) -> np.ndarray | None:
    """Return the (2,) position of a pose, or None."""
    return None if pose is None else np.array([pose.position.x, pose.position.y], dtype=float)


class RequestFrames:
    """
    Puts a request's poses into the map frame and finds the robot's pose.

    ``map_frame()`` gives the current map frame (the frame of the map in service, else the
    ``frame_id`` parameter); the robot's base frame, the pose topic's timeout and the topic are
    passed per call or on :meth:`retarget`, so parameter changes apply at once.
    """

    def __init__(self, node: Node, map_frame: Callable[[], str], robot_pose_topic: str) -> None:
        """Listen to TF (where available) and to ``robot_pose_topic`` on ``node``."""
        self._node = node
        self._map_frame = map_frame
        self._transforms = FrameTransforms(node)
        self._robot = RobotPoseSource(node, self._transforms, robot_pose_topic)

    @property
    def robot_pose_topic(self) -> str:
        """Return the resolved name of the pose topic."""
        return self._robot.topic

    def retarget(self, robot_pose_topic: str) -> None:
        """Listen to another pose topic (the newest pose of the old one is forgotten)."""
        if self._node.resolve_topic_name(robot_pose_topic) != self._robot.topic:
            self._robot.destroy()
            self._robot = RobotPoseSource(self._node, self._transforms, robot_pose_topic)

    def destroy(self) -> None:
        """Stop listening to TF and to the pose topic."""
        self._robot.destroy()
        self._transforms.destroy()

    def place(self, goals: PoseArray, *, start: Pose | None = None, end: Pose | None = None,
              robot_start: bool = False, extra: Sequence[Pose] = (),
              base_frame: str = 'base_link', timeout: float = 0.0) -> MapPoses:
        """
        Return the request's poses in the map frame.

        With ``robot_start`` the start is the robot's pose (``start`` must then be None).

        ``goals.header.frame_id`` (empty: the map frame) is the frame of the goals, ``start``,
        ``end`` and the ``extra`` poses. Raises :class:`TransformUnavailable` when that frame
        cannot be transformed into the map frame, :class:`NoRobotPose` when the robot's pose is
        needed and missing.
        """
        map_frame = self._map_frame()
        # An empty frame stays empty: the frame of whichever map the request is planned on.
        frame = goals.header.frame_id
        poses: Sequence[Pose] = goals.poses
        if frame not in ('', map_frame):
            try:
                transform, _ = self._transforms.lookup(map_frame, frame)
            except TransformUnavailable as err:
                n = len(poses)
                what = f'poses 0..{n - 1}' if n else 'the poses'
                raise TransformUnavailable(f'{what} are in frame "{frame}", not in the map '
                                           f'frame "{map_frame}", and {err}') from None
            poses = [transform.pose(p) for p in poses]
            start = None if start is None else transform.pose(start)
            end = None if end is None else transform.pose(end)
            extra = [transform.pose(p) for p in extra]
            frame = map_frame
        source = ''
        if robot_start:
            robot = self._robot.pose(map_frame, base_frame, timeout)
            start, source = robot.pose, robot.source
        return MapPoses(frame, poses, start, end, source, tuple(extra))


__all__ = ['FrameTransforms', 'MapPoses', 'NO_TF', 'NoRobotPose', 'PlanarTransform',
           'planar_pose', 'pose_xy', 'RequestFrames', 'ROBOT_POSE_QOS', 'RobotPose',
           'RobotPoseSource', 'TF_AVAILABLE', 'TransformUnavailable']
