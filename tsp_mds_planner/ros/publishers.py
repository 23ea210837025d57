"""Executables that feed the planner from files: ``polygon_map_publisher`` and ``goals_publisher``.

``polygon_map_publisher`` (node ``polygon_map_publisher``) loads a map file (our YAML or a CTU
text format, see :func:`~.map_io.load_map`) named by the parameter ``map_file`` and publishes it
latched (reliable + transient_local, depth 1) on ``polygon_map`` in the package's encoding
(:func:`~.ros_messages.encode_polygon_map`). It checks the file every ``poll_period`` seconds
and republishes when its content changes. A bad or missing file is logged once per change and
never stops the node (the last good map stays latched); a file that loads but is not a valid
map (the rules of :class:`~.polygon_map.PolygonMap`) is not published either.

``goals_publisher`` (node ``goals_publisher``) loads a goals file (``goals_file``: YAML with
``goals:``, a map file with goals, or ``x y`` lines; see :func:`~.map_io.load_goals`), waits
until a subscriber to ``goals`` appears (at most ``wait_timeout`` seconds, 0 = forever),
publishes it once as a ``geometry_msgs/msg/PoseArray`` and exits (exit code 0; 2 for a bad file
or parameter; 1 if nobody subscribed in time). With ``period`` > 0 it keeps republishing.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
import sys
import time
from typing import Any, Sequence

from geometry_msgs.msg import PolygonStamped, PoseArray
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..errors import PlannerInputError
from ..io.map_files import load_goals, load_map
from ..geometry.polygon_map import PolygonMap
from .messages import encode_polygon_map, GOALS_QOS, MAP_QOS, xy_to_pose_array


def _seconds(description: str, low: float, high: float) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, floating_point_range=[
        FloatingPointRange(from_value=low, to_value=high, step=0.0)])


class PolygonMapPublisher(Node):
    """Publishes a map file latched on ``polygon_map`` and republishes it when it changes."""

    def __init__(self, **kwargs: Any) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node`."""
        super().__init__('polygon_map_publisher', **kwargs)
        self.declare_parameter('map_file', '', ParameterDescriptor(
            description='Map file to publish: map YAML or a CTU text format.'))
        self.declare_parameter('frame_id', '', ParameterDescriptor(
            description="Frame of the published map; empty = the file's frame_id."))
        self.declare_parameter('poll_period', 1.0, _seconds(
            'Seconds between checks of the file for changes (0 = publish once, never check).',
            0.0, 3600.0))
        self._pub = self.create_publisher(PolygonStamped, 'polygon_map', MAP_QOS)
        self._digest: str | None = None  # of the last file content seen (good or bad)
        self.published = 0
        self.check()
        period = float(self.get_parameter('poll_period').value)
        if period > 0:
            self.create_timer(period, self.check)

    def check(self) -> bool:
        """Load and publish the file if its content changed; return True if published."""
        name = str(self.get_parameter('map_file').value)
        if not name:
            if self._digest != '':
                self.get_logger().error('parameter map_file is empty: nothing to publish')
                self._digest = ''
            return False
        try:
            digest = hashlib.sha256(Path(name).read_bytes()).hexdigest()
        except OSError as err:
            digest = f'unreadable: {err}'
        if digest == self._digest:
            return False
        self._digest = digest
        try:
            mapfile = load_map(name)
            # The planner would reject a geometrically invalid map: do not publish it.
            PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles,
                                  max_map_vertices=sys.maxsize)
        except PlannerInputError as err:
            self.get_logger().error(f'map not published: {err}'
                                    + (' (the previous map stays latched)' if self.published
                                       else ''))
            return False
        frame = str(self.get_parameter('frame_id').value) or mapfile.frame_id
        self._pub.publish(encode_polygon_map(mapfile.boundary, mapfile.obstacles, frame,
                                             self.get_clock().now().to_msg()))
        self.published += 1
        what = 'published' if self.published == 1 else 'changed: republished'
        self.get_logger().info(
            f'{name} {what} on {self.resolve_topic_name("polygon_map")}: boundary with '
            f'{len(mapfile.boundary)} points, {len(mapfile.obstacles)} obstacles, frame '
            f'"{frame}"')
        return True


class GoalsPublisher(Node):
    """Publishes a goals file as a ``PoseArray`` on ``goals`` once a subscriber is there."""

    def __init__(self, **kwargs: Any) -> None:
        """Create the node and load the file; raises :class:`PlannerInputError` if bad."""
        super().__init__('goals_publisher', **kwargs)
        self.declare_parameter('goals_file', '', ParameterDescriptor(
            description='Goals file: YAML with goals:, a map file with goals, or x y lines.'))
        self.declare_parameter('frame_id', 'map', ParameterDescriptor(
            description='header.frame_id of the PoseArray (the map frame; empty = map frame).'))
        self.declare_parameter('wait_timeout', 30.0, _seconds(
            'Seconds to wait for a subscriber before giving up (0 = forever).', 0.0, 1e6))
        self.declare_parameter('period', 0.0, _seconds(
            'If > 0, republish every period seconds instead of exiting after one message.',
            0.0, 1e6))
        name = str(self.get_parameter('goals_file').value)
        if not name:
            raise PlannerInputError('parameter goals_file is empty')
        self.goals = load_goals(name)
        self.frame_id = str(self.get_parameter('frame_id').value)
        self.wait_timeout = float(self.get_parameter('wait_timeout').value)
        self.period = float(self.get_parameter('period').value)
        self._pub = self.create_publisher(PoseArray, 'goals', GOALS_QOS)
        self.source = name

    def subscribed(self) -> bool:
        """Return True once some node subscribes to ``goals``."""
        return self._pub.get_subscription_count() > 0

    def wait_for_delivery(self, seconds: float) -> bool:
        """Wait until every subscriber acknowledged the goals (reliable QoS); False on timeout."""
        return self._pub.wait_for_all_acked(Duration(seconds=seconds))

    def publish(self) -> None:
        """Publish the goals once, stamped now."""
        self._pub.publish(xy_to_pose_array(self.goals, self.frame_id,
                                           self.get_clock().now().to_msg()))
        self.get_logger().info(f'published {len(self.goals)} goals from {self.source} on '
                               f'{self.resolve_topic_name("goals")}')


def map_publisher_main(args: Sequence[str] | None = None) -> int:
    """Run ``polygon_map_publisher`` until Ctrl-C or an external shutdown (exit code 0)."""
    rclpy.init(args=args)
    node = None
    try:
        node = PolygonMapPublisher()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def goals_publisher_main(args: Sequence[str] | None = None) -> int:
    """Run ``goals_publisher``: publish once a subscriber is there, then exit (see module)."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = GoalsPublisher()
        deadline = time.monotonic() + node.wait_timeout if node.wait_timeout > 0 else None
        while not node.subscribed():
            if deadline is not None and time.monotonic() > deadline:
                node.get_logger().error(f'no subscriber on {node.resolve_topic_name("goals")} '
                                        f'within {node.wait_timeout:g} s: goals not sent')
                code = 1
                break
            rclpy.spin_once(node, timeout_sec=0.05)
        if code == 0:
            time.sleep(0.2)  # let discovery settle on the reader's side too
            node.publish()
            if node.period > 0:
                node.create_timer(node.period, node.publish)
                rclpy.spin(node)
            elif not node.wait_for_delivery(5.0):
                node.get_logger().warning('goals not acknowledged by every subscriber in 5 s')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except PlannerInputError as err:
        print(f'goals_publisher: {err}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(map_publisher_main())
