"""The robot's pose and frame transforms, as a Nav2 server finds them.

- :class:`FrameTransforms` looks up planar transforms in TF when ``tf2_ros`` is importable (an
  apt install of ROS 2); without it only the map frame itself is known, and a pose in another
  frame is refused with a message saying that TF is not available.
- :class:`RobotPoseSource` gives the robot's pose in the map frame: the transform from the map
  frame to ``robot_base_frame`` in TF first, else the newest ``PoseWithCovarianceStamped`` on
  ``robot_pose_topic`` (``amcl_pose`` by default, subscribed reliable and transient local as AMCL
  publishes it). ``robot_pose_timeout`` > 0 refuses a pose older than that; 0 accepts any age,
  since AMCL publishes only after its filter updates and a robot at rest has an old pose.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

from geometry_msgs.msg import Pose, PoseWithCovarianceStamped
from rclpy.node import Node
from rclpy.time import Time

from .messages import MAP_QOS, quaternion_to_yaw

try:
    import tf2_ros
except ImportError:  # the PyPI wheels have no tf2_ros: the pose topic only
    tf2_ros = None

#: True when TF lookups are possible (``tf2_ros`` importable).
TF_AVAILABLE = tf2_ros is not None
#: QoS of ``robot_pose_topic``: as AMCL publishes ``amcl_pose`` (reliable, transient local,
#: depth 1), so the newest pose is there even if it was published before the planner started.
ROBOT_POSE_QOS = MAP_QOS


class PoseUnavailable(Exception):
    """No usable robot pose, or no transform into the map frame; the message says why."""


@dataclass(frozen=True)
class PlanarPose:
    """A pose in the plane: position, heading, the frame it is in and where it came from."""

    x: float
    y: float
    yaw: float
    frame_id: str
    source: str

    @property
    def xy(self) -> tuple[float, float]:
        """The position."""
        return (self.x, self.y)


@dataclass(frozen=True)
class PlanarTransform:
    """A rigid transform of the plane: rotate by ``yaw``, then translate by ``(x, y)``."""

    x: float
    y: float
    yaw: float

    def apply(self, x: float, y: float, yaw: float = 0.0) -> tuple[float, float, float]:
        """Transform a point with a heading."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (self.x + c * x - s * y, self.y + s * x + c * y, yaw + self.yaw)


def _planar(transform: Any) -> PlanarTransform:
    t = transform.transform
    return PlanarTransform(t.translation.x, t.translation.y, quaternion_to_yaw(t.rotation))


class FrameTransforms:
    """Planar transforms into the map frame, from TF when it is available."""

    def __init__(self, node: Node) -> None:
        """Listen to TF on ``node`` if ``tf2_ros`` is importable."""
        self._buffer = None
        if TF_AVAILABLE:
            self._buffer = tf2_ros.Buffer()
            self._listener = tf2_ros.TransformListener(self._buffer, node)

    @property
    def available(self) -> bool:
        """True when TF lookups are possible."""
        return self._buffer is not None

    def lookup(self, target: str, source: str) -> tuple[PlanarTransform, Time]:
        """The newest transform taking ``source`` coordinates into ``target`` and its stamp.

        Raises :class:`PoseUnavailable` when TF is not available or has no such transform.
        """
        if target == source:
            return PlanarTransform(0.0, 0.0, 0.0), Time()
        if self._buffer is None:
            raise PoseUnavailable(
                f'frame "{source}" is not the map frame "{target}", and TF is not available '
                f'here (tf2_ros cannot be imported)')
        try:
            stamped = self._buffer.lookup_transform(target, source, Time())
        except (tf2_ros.LookupException, tf2_ros.ConnectivityException,
                tf2_ros.ExtrapolationException) as err:
            raise PoseUnavailable(f'no TF transform from "{source}" to "{target}": '
                                  f'{err}') from None
        return _planar(stamped), Time.from_msg(stamped.header.stamp)


class RobotPoseSource:
    """The robot's pose in the map frame (see the module docstring)."""

    def __init__(self, node: Node, transforms: FrameTransforms, *, base_frame: str,
                 topic: str) -> None:
        """Subscribe to ``topic`` on ``node``; TF lookups go through ``transforms``."""
        self._node = node
        self._transforms = transforms
        self._base_frame = base_frame
        self._topic = node.resolve_topic_name(topic)
        self._latest: PoseWithCovarianceStamped | None = None
        self._subscription = node.create_subscription(
            PoseWithCovarianceStamped, topic, self._on_pose, ROBOT_POSE_QOS)

    def _on_pose(self, msg: PoseWithCovarianceStamped) -> None:
        self._latest = msg

    def destroy(self) -> None:
        """Stop listening to the pose topic."""
        self._node.destroy_subscription(self._subscription)

    def pose(self, map_frame: str, timeout: float = 0.0) -> PlanarPose:
        """The robot's pose in ``map_frame``: TF first, then the pose topic.

        ``timeout`` > 0 refuses a pose older than that many seconds (by the node's clock).
        Raises :class:`PoseUnavailable` naming every source tried and why it failed.
        """
        now = self._node.get_clock().now()
        tried = []
        tf_name = f'TF {map_frame} -> {self._base_frame}'
        if self._transforms.available:
            try:
                transform, stamp = self._transforms.lookup(map_frame, self._base_frame)
                _check_age(now, stamp, timeout)
                return PlanarPose(transform.x, transform.y, transform.yaw, map_frame, tf_name)
            except PoseUnavailable as err:
                tried.append(f'{tf_name}: {err}')
        else:
            tried.append(f'{tf_name}: TF is not available here (tf2_ros cannot be imported)')
        topic_name = f'topic {self._topic}'
        msg = self._latest
        try:
            if msg is None:
                raise PoseUnavailable('no message received')
            _check_age(now, Time.from_msg(msg.header.stamp), timeout)
            pose = _pose_in(msg.pose.pose, msg.header.frame_id or map_frame, map_frame,
                            self._transforms)
            return PlanarPose(*pose, map_frame, topic_name)
        except PoseUnavailable as err:
            tried.append(f'{topic_name}: {err}')
        raise PoseUnavailable(f'no robot pose ({"; ".join(tried)})')


def _check_age(now: Time, stamp: Time, timeout: float) -> None:
    if timeout <= 0.0 or stamp.nanoseconds == 0:
        return  # no age check; a zero stamp is TF's "static", never too old
    age = (now - stamp).nanoseconds * 1e-9
    if age > timeout:
        raise PoseUnavailable(f'the newest pose is {age:.3g} s old, more than '
                              f'robot_pose_timeout={timeout:g} s')


def _pose_in(pose: Pose, frame: str, map_frame: str,
             transforms: FrameTransforms) -> tuple[float, float, float]:
    yaw = quaternion_to_yaw(pose.orientation)
    if frame == map_frame:
        return (pose.position.x, pose.position.y, yaw)
    transform, _ = transforms.lookup(map_frame, frame)
    return transform.apply(pose.position.x, pose.position.y, yaw)


__all__ = ['FrameTransforms', 'PlanarPose', 'PlanarTransform', 'PoseUnavailable',
           'ROBOT_POSE_QOS', 'RobotPoseSource', 'TF_AVAILABLE']
