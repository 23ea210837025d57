"""
Executables that feed the planner from files: ``polygon_map_publisher`` and ``goals_publisher``.

``polygon_map_publisher`` (node ``polygon_map_publisher``) loads a map file (our YAML, a
map_server YAML or a CTU text format, see :func:`~tsp_mds_planner.io.map_files.load_map`) named
by the parameter ``map_file`` and publishes it latched (reliable + transient_local, depth 1):

- ``publish_as: polygon`` (default): on ``polygon_map`` in the package's encoding
  (:func:`~.messages.encode_polygon_map`); a map_server map is converted to polygons first with
  ``free_threshold``, ``min_obstacle_area`` and ``simplify_tolerance`` (the node's conversion).
- ``publish_as: occupancy_grid``: a map_server map as ``nav_msgs/msg/OccupancyGrid`` on ``map``,
  cell for cell what nav2_map_server would publish, so the node with ``map_topic_type:
  occupancy_grid`` runs without map_server. Other map formats are refused (logged).

It checks the file (and a map_server map's image) every ``poll_period`` seconds and republishes
when it changes. A bad or missing file is logged once per change and never stops the node (the
last good map stays latched); a file that loads but is not a valid map (the rules of
:class:`~tsp_mds_planner.geometry.polygon_map.PolygonMap`) is not published either.

``goals_publisher`` (node ``goals_publisher``) loads a goals file (``goals_file``: YAML with
``goals:``, a map file with goals, or ``x y`` lines; see
:func:`~tsp_mds_planner.io.map_files.load_goals`), waits until a subscriber to ``goals``
appears (at most ``wait_timeout`` seconds, 0 = forever), publishes it once as a
``geometry_msgs/msg/PoseArray`` and exits (exit code 0; 2 for a bad file or parameter; 1 if
nobody subscribed in time). With ``period`` > 0 it keeps republishing.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass
import hashlib
import os
from pathlib import Path
import sys
import time
from typing import Any, Sequence

from geometry_msgs.msg import PolygonStamped, PoseArray
from nav_msgs.msg import OccupancyGrid
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node

from . import parameters
from .messages import (encode_polygon_map, GOALS_QOS, make_header, MAP_QOS, xy_to_pose_array,
                       yaw_to_quaternion)
from ..errors import PlannerInputError
from ..geometry.polygon_map import PolygonMap
from ..io.map_files import load_goals, load_map
from ..io.map_server import is_map_server_yaml, load_occupancy_grid, OccupancyGridMap
from ..params import GridParams, param, ParamSet

#: Values of polygon_map_publisher's ``publish_as`` parameter.
PUBLISH_AS = ('polygon', 'occupancy_grid')


@dataclass(frozen=True)
class MapPublisherParams(ParamSet):
    """
    Parameters of ``polygon_map_publisher``.

    Plus :class:`GridParams` for map_server maps published as polygons.
    """

    map_file: str = param('', 'Map file to publish: map YAML, map_server YAML or a CTU text '
                              'format.')
    frame_id: str = param('', "Frame of the published map; empty = the file's frame_id.")
    poll_period: float = param(
        1.0, 'Seconds between checks of the file for changes (0 = publish once, never check).',
        low=0.0, high=3600.0)
    publish_as: str = param(
        'polygon', 'polygon: PolygonStamped on polygon_map; occupancy_grid: a map_server map as '
        'nav_msgs/OccupancyGrid on map.', choices=PUBLISH_AS, read_only=True)


@dataclass(frozen=True)
class GoalsPublisherParams(ParamSet):
    """Parameters of ``goals_publisher``."""

    goals_file: str = param('', 'Goals file: YAML with goals:, a map file with goals, or x y '
                                'lines.')
    frame_id: str = param('map', 'header.frame_id of the PoseArray (the map frame; empty = map '
                                 'frame).')
    wait_timeout: float = param(
        30.0, 'Seconds to wait for a subscriber before giving up (0 = forever).',
        low=0.0, high=1e6)
    period: float = param(
        0.0, 'If > 0, republish every period seconds instead of exiting after one message.',
        low=0.0, high=1e6)


def encode_occupancy_grid(grid: OccupancyGridMap, frame_id: str, stamp) -> OccupancyGrid:
    """Return ``grid`` as a ``nav_msgs/msg/OccupancyGrid`` stamped ``stamp`` in ``frame_id``."""
    msg = OccupancyGrid(header=make_header(frame_id, stamp))
    height, width = grid.cells.shape
    msg.info.map_load_time = stamp
    msg.info.resolution = float(grid.resolution)
    msg.info.width, msg.info.height = int(width), int(height)
    msg.info.origin.position.x, msg.info.origin.position.y = map(float, grid.origin[:2])
    msg.info.origin.orientation = yaw_to_quaternion(float(grid.origin[2]))
    msg.data = array('b', grid.cells.astype('int8', copy=False).tobytes())
    return msg


def _file_digest(name: str) -> str:
    """Digest of a map file and, for a map_server YAML, of its image's size and time."""
    raw = Path(name).read_bytes()
    digest = hashlib.sha256(raw)
    try:
        import yaml
        data = yaml.safe_load(raw)
    except Exception:  # noqa: B902 - not YAML: the loader reports it
        data = None
    if is_map_server_yaml(data) and isinstance(data['image'], str):
        image = os.path.join(os.path.dirname(name), data['image'])
        try:
            info = os.stat(image)
            digest.update(f'{image} {info.st_size} {info.st_mtime_ns}'.encode())
        except OSError as err:
            digest.update(f'{image} unreadable: {err}'.encode())
    return digest.hexdigest()


class PolygonMapPublisher(Node):
    """Publishes a map file latched (as polygons or a grid) and republishes it when it changes."""

    def __init__(self, **kwargs: Any) -> None:
        """
        Create the node; ``kwargs`` go to :class:`rclpy.node.Node`.

        Raises :class:`~tsp_mds_planner.errors.InvalidParameterError` for invalid parameters.
        """
        super().__init__('polygon_map_publisher', **kwargs)
        classes = (MapPublisherParams, GridParams)
        parameters.declare(self, classes)
        self.add_on_set_parameters_callback(parameters.validator(self, classes))
        settings = parameters.read(self, MapPublisherParams)
        parameters.read(self, GridParams)  # refuse bad start-up values now, not at publishing
        self.publish_as = settings.publish_as
        if self.publish_as == 'polygon':
            self.topic = 'polygon_map'
            self._pub = self.create_publisher(PolygonStamped, self.topic, MAP_QOS)
        else:
            self.topic = 'map'
            self._pub = self.create_publisher(OccupancyGrid, self.topic, MAP_QOS)
        self._digest: str | None = None  # of the last file content seen (good or bad)
        self.published = 0
        self.check()
        if settings.poll_period > 0:
            self.create_timer(settings.poll_period, self.check)

    def check(self) -> bool:
        """Load and publish the file if its content changed; return True if published."""
        name = parameters.read(self, MapPublisherParams).map_file
        if not name:
            if self._digest != '':
                self.get_logger().error('parameter map_file is empty: nothing to publish')
                self._digest = ''
            return False
        try:
            digest = _file_digest(name)
        except OSError as err:
            digest = f'unreadable: {err}'
        if digest == self._digest:
            return False
        self._digest = digest
        try:
            msg, frame, content = (self._grid_message(name) if self.publish_as == 'occupancy_grid'
                                   else self._polygon_message(name))
        except PlannerInputError as err:
            self.get_logger().error(f'map not published: {err}'
                                    + (' (the previous map stays latched)' if self.published
                                       else ''))
            return False
        self._pub.publish(msg)
        self.published += 1
        what = 'published' if self.published == 1 else 'changed: republished'
        self.get_logger().info(f'{name} {what} on {self.resolve_topic_name(self.topic)}: '
                               f'{content}, frame "{frame}"')
        return True

    def _frame(self, default: str) -> str:
        return parameters.read(self, MapPublisherParams).frame_id or default

    def _polygon_message(self, name: str) -> tuple[PolygonStamped, str, str]:
        mapfile = load_map(name, **parameters.read(self, GridParams).as_dict())
        # The planner would reject a geometrically invalid map: do not publish it.
        PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles, max_map_vertices=sys.maxsize)
        frame = self._frame(mapfile.frame_id)
        msg = encode_polygon_map(mapfile.boundary, mapfile.obstacles, frame,
                                 self.get_clock().now().to_msg())
        content = (f'boundary with {len(mapfile.boundary)} points, {len(mapfile.obstacles)} '
                   f'obstacles')
        if mapfile.conversion is not None:
            content += f' (from an occupancy grid: {mapfile.conversion.summary()})'
        return msg, frame, content

    def _grid_message(self, name: str) -> tuple[OccupancyGrid, str, str]:
        grid = load_occupancy_grid(name)
        frame = self._frame(grid.frame_id)
        height, width = grid.cells.shape
        msg = encode_occupancy_grid(grid, frame, self.get_clock().now().to_msg())
        return msg, frame, f'occupancy grid {width}x{height} at {grid.resolution:g} m'


class GoalsPublisher(Node):
    """Publishes a goals file as a ``PoseArray`` on ``goals`` once a subscriber is there."""

    def __init__(self, **kwargs: Any) -> None:
        """Create the node and load the file; raises :class:`PlannerInputError` if bad."""
        super().__init__('goals_publisher', **kwargs)
        parameters.declare(self, [GoalsPublisherParams])
        settings = parameters.read(self, GoalsPublisherParams)
        name = settings.goals_file
        if not name:
            raise PlannerInputError('parameter goals_file is empty')
        self.goals = load_goals(name)
        self.frame_id = settings.frame_id
        self.wait_timeout = settings.wait_timeout
        self.period = settings.period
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
    """
    Run ``polygon_map_publisher`` until Ctrl-C or an external shutdown.

    Exit code 0; 2 for a bad parameter.
    """
    return parameters.run('polygon_map_publisher', PolygonMapPublisher, args)


def _deliver(node: GoalsPublisher) -> int:
    """Wait for a subscriber, publish (once, or every ``period``); return the exit code."""
    deadline = time.monotonic() + node.wait_timeout if node.wait_timeout > 0 else None
    while not node.subscribed():
        if deadline is not None and time.monotonic() > deadline:
            node.get_logger().error(f'no subscriber on {node.resolve_topic_name("goals")} '
                                    f'within {node.wait_timeout:g} s: goals not sent')
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.2)  # let discovery settle on the reader's side too
    node.publish()
    if node.period > 0:
        node.create_timer(node.period, node.publish)
        rclpy.spin(node)
    elif not node.wait_for_delivery(5.0):
        node.get_logger().warning('goals not acknowledged by every subscriber in 5 s')
    return 0


def goals_publisher_main(args: Sequence[str] | None = None) -> int:
    """Run ``goals_publisher``: publish once a subscriber is there, then exit (see module)."""
    return parameters.run('goals_publisher', GoalsPublisher, args, spin=_deliver)


if __name__ == '__main__':
    sys.exit(map_publisher_main())
