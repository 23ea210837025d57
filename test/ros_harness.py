"""
The ROS test harness: a private Context per test, the node in-process or as a process.

Every test gets its own namespace and the session its own ROS_DOMAIN_ID, so tests cannot
cross-talk. The fixtures are in conftest.py: ``ros`` (a :class:`Ros`, torn down after the test)
and the autouse ``_local_discovery`` (discovery stays on this host). All waits are bounded and
fail with what they waited for.
"""

from __future__ import annotations

import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseArray, PoseWithCovarianceStamped
from nav_msgs.msg import Path as PathMsg
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from shapely.geometry import LineString
from std_msgs.msg import Int32MultiArray

from tsp_mds_planner import PolygonMap
from tsp_mds_planner.ros.messages import (DIAGNOSTICS_QOS, encode_polygon_map, MAP_QOS,
                                          TOUR_QOS, xy_to_pose_array)
from tsp_mds_planner.ros.node import NODE_NAME, TspMdsPlannerNode
from tsp_mds_planner.ros.robot_pose import planar_pose, ROBOT_POSE_QOS
from tsp_mds_planner.service import ErrorCode

REPO = Path(__file__).resolve().parents[1]
# One domain for the test session (other processes on the host may use the default one).
DOMAIN_ID = random.Random(os.getpid()).randint(120, 220)
# The first precompute of a process may JIT-compile the numba kernels.
FIRST_DEADLINE = 120.0
DEADLINE = 30.0

SQUARE = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]
OBSTACLES = [[[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]],
             [[6.0, 6.0], [8.0, 6.0], [8.0, 8.0], [6.0, 8.0]]]
GOALS = [[1.0, 1.0], [9.0, 1.0], [5.0, 5.0], [1.0, 9.0], [9.0, 9.0], [3.0, 5.0]]
# A wall through the whole square: two rooms with no door (two free-space components).
WALL = [[4.5, -1.0], [5.5, -1.0], [5.5, 11.0], [4.5, 11.0]]


class Probe:
    """A node playing the robot stack: publishes maps and requests, records every answer."""

    def __init__(self, context: Context, namespace: str) -> None:
        self.node = Node('probe', namespace=namespace, context=context)
        self.fqn = f'{namespace}/{NODE_NAME}'
        self.tours: list[PathMsg] = []
        self.paths: list[PathMsg] = []
        self.orders: list[list[int]] = []
        self.statuses: list[dict[str, str]] = []
        self.map_pub = self.node.create_publisher(PolygonStamped, 'polygon_map', MAP_QOS)
        # Deep writer history: a burst must not overwrite unsent requests on our side.
        self.goals_pub = self.node.create_publisher(PoseArray, 'goals', 100)
        self.node.create_subscription(PathMsg, 'tour', self.tours.append, TOUR_QOS)
        self.node.create_subscription(PathMsg, 'tour_path', self.paths.append, TOUR_QOS)
        self.waypoints: list[PathMsg] = []
        self.node.create_subscription(PathMsg, 'tour_waypoints', self.waypoints.append, TOUR_QOS)
        self.node.create_subscription(Int32MultiArray, 'tour_order',
                                      lambda m: self.orders.append(list(m.data)), TOUR_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      DIAGNOSTICS_QOS)
        self._stamp_ns = time.time_ns()

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == self.fqn:
                values = {kv.key: kv.value for kv in status.values}
                values['message'] = status.message
                values['level'] = int.from_bytes(status.level, 'little') \
                    if isinstance(status.level, bytes) else int(status.level)
                self.statuses.append(values)

    @property
    def status(self) -> dict[str, str]:
        """Return the latest diagnostics of the node under test (empty before the first)."""
        return self.statuses[-1] if self.statuses else {}

    def publish_map(self, boundary, obstacles=(), frame_id='map', stamp_sec=0) -> None:
        """Publish a map (latched) in the package's encoding, stamped ``stamp_sec``."""
        self.map_pub.publish(encode_polygon_map(boundary, obstacles, frame_id,
                                                Time(seconds=stamp_sec).to_msg()))

    def request(self, goals, frame_id='map', yaws=None):
        """Publish one request with a fresh unique stamp and return the stamp."""
        self._stamp_ns += 1_000_000
        stamp = Time(nanoseconds=self._stamp_ns).to_msg()
        self.goals_pub.publish(xy_to_pose_array(goals, frame_id, stamp, yaws))
        return stamp

    def answers(self, stamp) -> list[tuple[PathMsg, PathMsg, list[int]]]:
        """Every (tour, tour_path, tour_order) answer received for a request stamp."""
        out = []
        for k, tour in enumerate(self.tours):
            if tour.header.stamp == stamp and k < len(self.paths) and k < len(self.orders):
                out.append((tour, self.paths[k], self.orders[k]))
        return out


class Ros:
    """A private Context, an executor spinning in a background thread, and helpers."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        self.namespace = f'/t{uuid.uuid4().hex[:10]}'
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list[Node] = []
        self._thread: threading.Thread | None = None

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        if self._thread is None:
            self._thread = threading.Thread(target=self._spin, daemon=True)
            self._thread.start()
        return node

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: B902 - the context was shut down under us
            pass

    def probe(self) -> Probe:
        probe = Probe(self.context, self.namespace)
        self.add(probe.node)
        return probe

    def planner(self, **params) -> TspMdsPlannerNode:
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        return self.add(TspMdsPlannerNode(context=self.context, namespace=self.namespace,
                                          parameter_overrides=overrides))

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown(timeout_sec=5.0)
        rclpy.try_shutdown(context=self.context)
        if self._thread is not None:
            self._thread.join(10.0)


def wait_for(condition, timeout: float, what: str):
    """Poll ``condition`` until it returns a truthy value; fail with ``what`` at the deadline."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.01)
    value = condition()
    assert value, f'timed out after {timeout:g} s waiting for {what}'
    return value


def wait_ready(probe: Probe, timeout: float = FIRST_DEADLINE, vertices: int | None = None):
    """Wait until the node reports a ready map (with ``vertices`` vertices if given)."""
    def ready():
        s = probe.status
        return s.get('map state') == 'ready' and (
            vertices is None or s.get('map vertices') == str(vertices))
    wait_for(ready, timeout, f'a ready map (last status: {probe.status})')


def wait_matched(probe: Probe) -> None:
    """Wait until the node's goals subscription sees the probe (goals are volatile)."""
    wait_for(lambda: probe.goals_pub.get_subscription_count() > 0, DEADLINE,
             'the node to subscribe to goals')


def wait_answer(probe: Probe, stamp, count: int = 1, timeout: float = DEADLINE):
    """Wait for ``count`` answers to the request with ``stamp``; return the last."""
    answers = wait_for(lambda: len(probe.answers(stamp)) >= count and probe.answers(stamp),
                       timeout, f'{count} answer(s) to request {stamp}')
    return answers[-1]


def wait_rejected(probe: Probe, text: str, count: int) -> dict:
    """Wait until diagnostics show ``count`` rejections, the last mentioning ``text``."""
    return wait_for(
        lambda: next((s for s in reversed(probe.statuses)
                      if s.get('rejected requests') == str(count)), None),
        DEADLINE, f'rejection {count} ({text}); last status: {probe.status}')


def covered(pmap: PolygonMap, xy) -> bool:
    """Return True if the polyline stays in the map's free space (up to a float32 hair)."""
    return pmap.free_space.buffer(1e-5).covers(LineString(xy)) if len(xy) > 1 else True


def node_command() -> list[str]:
    """Return the node executable: $TSP_MDS_NODE_EXECUTABLE, the console script, or -m."""
    override = os.environ.get('TSP_MDS_NODE_EXECUTABLE')  # e.g. a colcon install/ executable
    if override:
        return [override]
    beside = Path(sys.executable).parent / 'tsp_mds_planner_node'
    if beside.is_file():
        return [str(beside)]
    found = shutil.which('tsp_mds_planner_node')
    return [found] if found else [sys.executable, '-m', 'tsp_mds_planner.ros.node']


def start_node(ros, log_path, *ros_args):
    """Start the node executable in the test's namespace and domain, output to ``log_path``."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))
    command = node_command()
    if command[0] == sys.executable:  # not installed: run the source tree's module
        env['PYTHONPATH'] = os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')])
    command += ['--ros-args', *ros_args, '-r', f'__ns:={ros.namespace}']
    with open(log_path, 'w') as log:
        return subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


def stop_process(process, sig=signal.SIGINT, timeout=30.0):
    """Send ``sig`` and return ``(exit code, seconds until exit)``; kill it if it hangs."""
    try:
        t0 = time.monotonic()
        process.send_signal(sig)
        code = process.wait(timeout=timeout)
        return code, time.monotonic() - t0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def _pose_msg(x, y, yaw=0.0, frame='map', stamp_sec=0.0):
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = frame
    msg.header.stamp = Time(seconds=stamp_sec).to_msg()
    msg.pose.pose = planar_pose(x, y, yaw)
    return msg


class Robot:
    """A localizer on a probe's node: publishes the robot's pose latched, as AMCL does."""

    def __init__(self, node, topic='amcl_pose') -> None:
        self.pub = node.create_publisher(PoseWithCovarianceStamped, topic, ROBOT_POSE_QOS)

    def at(self, x, y, yaw=0.0, frame='map', stamp_sec=None) -> None:
        self.pub.publish(_pose_msg(x, y, yaw, frame, 0.0 if stamp_sec is None else stamp_sec))


# --------------------------------------------------------------------------------------------
# plan_tour (needs the interfaces package: import these only where it is built).


def _pose(x: float, y: float):
    from geometry_msgs.msg import Pose

    pose = Pose()
    pose.position.x, pose.position.y = float(x), float(y)
    return pose


def tour_request(goals, *, frame_id='map', start=None, robot_start=False, end_mode=0,
                 end=None, refine='', unreachable=0, timeout=0.0, stamp_sec=0):
    """
    Return a ``PlanTour`` service request (the interfaces must be built).

    It begins at ``start``, else at the robot's pose (``robot_start``), else at the first goal.
    """
    from tsp_mds_planner_interfaces.srv import PlanTour

    req = PlanTour.Request()
    req.goals = xy_to_pose_array(goals, frame_id)
    req.goals.header.stamp.sec = stamp_sec
    req.use_start = start is not None
    req.start_at_first_goal = start is None and not robot_start
    if start is not None:
        req.start = _pose(*start)
    req.end_mode = end_mode
    if end is not None:
        req.end = _pose(*end)
    req.refine, req.unreachable, req.timeout = refine, unreachable, float(timeout)
    return req


def fleet_request(goals, starts, *, frame_id='map', end_modes=(), ends=(), objective=0,
                  refine='', unreachable=0, timeout=0.0, stamp_sec=0):
    """
    Return a ``PlanFleet`` service request (the interfaces must be built).

    ``ends`` entries may be None (an unread pose).
    """
    from tsp_mds_planner_interfaces.srv import PlanFleet

    req = PlanFleet.Request()
    req.goals = xy_to_pose_array(goals, frame_id)
    req.goals.header.stamp.sec = stamp_sec
    req.starts = [_pose(*s) for s in starts]
    req.end_modes = [int(m) for m in end_modes]
    req.ends = [_pose(0, 0) if e is None else _pose(*e) for e in ends]
    req.objective = objective
    req.refine, req.unreachable, req.timeout = refine, unreachable, float(timeout)
    return req


class PlanTourCaller:
    """
    A plan_tour service client and the TourPlannerClient on a probe node of ``ros``.

    With ``fleet``: a plan_fleet service client.
    """

    def __init__(self, ros, fleet: bool = False) -> None:
        from tsp_mds_planner.ros.client import TourPlannerClient
        from tsp_mds_planner.ros.messages import SERVICE_QOS
        from tsp_mds_planner_interfaces.srv import PlanFleet, PlanTour

        self.node = ros.probe().node
        self.name = 'plan_fleet' if fleet else 'plan_tour'
        self.service = self.node.create_client(PlanFleet if fleet else PlanTour, self.name,
                                               qos_profile=SERVICE_QOS)
        self.planner = TourPlannerClient(self.node)
        self.fleet = fleet

    def wait_servers(self) -> None:
        wait_for(lambda: self.service.service_is_ready(), DEADLINE, f'the {self.name} service')
        assert self.planner.wait_for_server(DEADLINE, fleet=self.fleet), \
            f'no {self.name} action server'

    def call(self, request, timeout=FIRST_DEADLINE):
        future = self.service.call_async(request)
        wait_for(future.done, timeout, f'the {self.name} reply')
        return future.result()


def publish_map(ros, boundary, obstacles=()):
    """Publish a map latched from the newest node of ``ros``; return the publisher."""
    node = ros.nodes[-1]
    pub = node.create_publisher(PolygonStamped, 'polygon_map', MAP_QOS)
    pub.publish(encode_polygon_map(boundary, obstacles, 'map'))
    return pub


def until_robot_pose(caller, request):
    """
    Call until the answer is not NO_ROBOT_POSE: until the node has the robot's newest pose.

    The pose topic is latched but discovery takes a moment.
    """
    replies = []
    wait_for(lambda: replies.append(caller.call(request, timeout=DEADLINE)) or
             replies[-1].error_code != ErrorCode.NO_ROBOT_POSE, DEADLINE,
             f'the robot pose to arrive (last: {replies[-1].error_msg if replies else ""})')
    return replies[-1]
