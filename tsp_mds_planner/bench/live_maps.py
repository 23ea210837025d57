"""
End to end: live maps, and the scheduler under load, on the node executable over real DDS.

``python -m tsp_mds_planner.bench.live_maps [--only NAME ...] [--real-dir DIR] [--out DIR]``

Every scenario starts the node executable in a fresh process (``cache_dir:=none``, its own
namespace), plays the robot stack from this process (a map publisher at a rate, ``plan_tour``
calls and goals, the ``goals`` topic) and reads the node's ``/diagnostics``. Every request
gives an explicit start (``use_start: true``). Map scenarios publish a map_server map of
``--real-dir`` as an ``OccupancyGrid`` on ``map`` (``map_topic_type:=occupancy_grid``); their
calls have 30 goals and a start drawn in the free space (seeded) and ``timeout`` 10 s, one
after the other, every ``--call-period`` s, once the first map is in service.

- ``identity``: in this process, no node: the content check of a 2000 x 2000 grid
  (:func:`~tsp_mds_planner.service.content_digest`) and the in-place decoding of its
  serialized message (:func:`~tsp_mds_planner.ros.messages.decode_grid_message`), median of 20.
- ``unchanged``: diag_basement, robot_radius 0.2, the same grid republished at 2 Hz with new
  stamps; 12 calls. Reports the answers with a tour, ``preparations``, p95 ``planning_time``.
- ``toggled``: as ``unchanged``, with a 5 x 5-cell blob far from the goals toggled every
  second (maps A, B, A, B...).
- ``changing``: the blob moved to a new place every second (every message a new map); also
  P (the longest preparation, grid conversion + precompute, as the node reports them), when
  each map message was in service or superseded by one that was (against 2P, measured here
  from its publication to the diagnostics, so with DDS delays), and the map age: the largest
  that the node's diagnostics reported (against 2P + 1 s), and the peak from the stamps
  (publication to the diagnostics that show the next map, with DDS delays).
- ``wait_for_newest``: ``changing`` with ``map_update_policy:=wait_for_newest``: each answer
  must be planned on the newest map published before the call (or a newer one), or be TIMEOUT
  naming the policy.
- ``ubremen``: ubremen (``--ubremen-radius``, default 0.2 m) with the blob moved every 5 s for
  2 minutes and a call every 2 s; every answer, the map age, and the time of each preparation.
- ``small_beside_large``: the default map on ``polygon_map``; a 5-goal call sent while a
  3000-goal action goal refines, 20 times (the large goal is cancelled after each).
- ``mixed``: the default map; 2000 requests of 10-300 goals, service, action and topic in
  turn, 8 in flight; the node's RSS after the first 200 and at the end.

Prints a line per scenario and writes ``live_maps.json`` and ``live_maps.md`` to ``--out``.
Timings depend on the machine and its load: record ``uptime`` beside them.
"""

from __future__ import annotations

import argparse
from array import array
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Sequence
import uuid

import numpy as np

from ..geometry.polygon_map import PolygonMap
from ..io.map_files import load_map
from ..io.map_server import load_occupancy_grid
from ..io.occupancy_grid import grid_to_polygons
from ..tools.synthetic_maps import sample_goals

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_MAP = ROOT / 'config' / 'maps' / 'default.yaml'
DEFAULT_REAL_DIR = ROOT.parent / 'shared' / 'maps' / 'real'
SCENARIOS = ('identity', 'unchanged', 'toggled', 'changing', 'wait_for_newest', 'ubremen',
             'small_beside_large', 'mixed')
#: Side of the blob (cells) that the map scenarios toggle or move.
BLOB_CELLS = 5
#: A call that is answered counts as planned on the newest map if the map it names was
#: published at least this long before the call (DDS delivers the map and the call on
#: different topics, so a map published just before a call may arrive after it).
DELIVERY_MARGIN = 0.05


def _summary(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    if not len(a):
        return {'count': 0}
    return {'count': int(len(a)), 'median': float(np.median(a)),
            'p95': float(np.percentile(a, 95)), 'max': float(a.max())}


def _rss_mib(pid: int) -> float:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


class Stack:
    """
    The node executable in its own process and this process's ROS side.

    The ROS side is a probe node spun in a background thread: publishers, clients, diagnostics.
    """

    def __init__(self, params: dict[str, Any]) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PolygonStamped, PoseArray
        from nav_msgs.msg import OccupancyGrid, Path as PathMsg
        from tsp_mds_planner_interfaces.srv import PlanTour

        from ..ros.client import TourPlannerClient
        from ..ros.demo import node_command
        from ..ros.messages import (DIAGNOSTICS_QOS, GOALS_QOS, MAP_QOS, SERVICE_QOS,
                                    TOUR_QOS)

        self.namespace = f'/live{uuid.uuid4().hex[:8]}'
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        args = ['-p', 'cache_dir:=none']
        for key, value in params.items():
            args += ['-p', f'{key}:={value}']
        self.process = subprocess.Popen(
            node_command() + ['--ros-args', *args, '-r', f'__ns:={self.namespace}'], env=env,
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node('live_maps', namespace=self.namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.fqn = f'{self.namespace}/tsp_mds_planner'
        self.lock = threading.Lock()
        self.diagnostics: list[tuple[float, dict[str, str]]] = []
        self.tours: dict[tuple[int, int], float] = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      DIAGNOSTICS_QOS)
        self.node.create_subscription(PathMsg, 'tour', self._on_tour, TOUR_QOS)
        self.grid_pub = self.node.create_publisher(OccupancyGrid, 'map', MAP_QOS)
        self.polygon_pub = self.node.create_publisher(PolygonStamped, 'polygon_map', MAP_QOS)
        self.goals_pub = self.node.create_publisher(PoseArray, 'goals', GOALS_QOS)
        self.service = self.node.create_client(PlanTour, 'plan_tour', qos_profile=SERVICE_QOS)
        self.action = TourPlannerClient(self.node)
        self.PlanTour = PlanTour
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: B902 - the context was shut down under us
            pass

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.hardware_id == self.fqn:
                values = {kv.key: kv.value for kv in status.values}
                with self.lock:
                    self.diagnostics.append((time.monotonic(), values))

    def _on_tour(self, msg: Any) -> None:
        with self.lock:
            self.tours[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = time.monotonic()

    def status(self) -> dict[str, str]:
        """Return the node's latest diagnostics (empty before the first)."""
        with self.lock:
            return dict(self.diagnostics[-1][1]) if self.diagnostics else {}

    def wait(self, condition: Callable[[], Any], timeout: float, what: str) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = condition()
            if value:
                return value
            time.sleep(0.005)
        raise RuntimeError(f'timed out after {timeout:g} s waiting for {what}')

    def wait_servers(self) -> None:
        self.wait(lambda: self.service.service_is_ready()
                  and self.goals_pub.get_subscription_count() > 0, 120, 'the node')
        if not self.action.wait_for_server(60):
            raise RuntimeError('no plan_tour action server')

    def call(self, request: Any, timeout: float = 300.0) -> tuple[Any, float]:
        """Call the service; return the reply and the round trip (s)."""
        t0 = time.monotonic()
        future = self.service.call_async(request)
        self.wait(future.done, timeout, 'a plan_tour reply')
        return future.result(), time.monotonic() - t0

    def close(self) -> None:
        import rclpy
        self.node.destroy_node()
        self.executor.shutdown(timeout_sec=5.0)
        rclpy.try_shutdown(context=self.context)
        self._thread.join(10.0)
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def _pose(xy: Sequence[float]) -> Any:
    from geometry_msgs.msg import Pose
    pose = Pose()
    pose.position.x, pose.position.y = float(xy[0]), float(xy[1])
    pose.orientation.w = 1.0
    return pose


class LiveGrid:
    """
    A map_server map as a live OccupancyGrid.

    Goals and a start drawn in its free space, and a blob of occupied cells placed far from them,
    toggled or moved.
    """

    def __init__(self, path: Path, robot_radius: float, goals: int = 30, seed: int = 0) -> None:
        from scipy.ndimage import distance_transform_edt

        grid = load_occupancy_grid(path)
        self.grid = grid
        self.cells = grid.cells.astype(np.int8)
        polygons = grid_to_polygons(self.cells, grid.resolution, grid.origin)
        pmap = PolygonMap.from_rings(polygons.boundary, polygons.obstacles,
                                     robot_radius=robot_radius)
        points = sample_goals(pmap.free_space, goals + 1, seed=seed, clearance=0.05)
        self.start, self.goals = points[0], points[1:]
        # Blob places: free cells with 1 m of clearance, the farthest from every goal first.
        free = (self.cells >= 0) & (self.cells <= 25)
        clearance = distance_transform_edt(free) * grid.resolution
        rows, cols = np.nonzero(clearance > 1.0)
        centres = (np.column_stack([cols, rows]) + 0.5) * grid.resolution
        centres = centres @ _rotation(grid.origin[2]).T + np.asarray(grid.origin[:2])
        far = np.min(np.linalg.norm(centres[:, None] - points[None], axis=2), axis=1)
        order = np.argsort(-far, kind='stable')
        self.places = [(int(rows[i]), int(cols[i])) for i in order[:2000:20]]

    def message(self, stamp_ns: int, blob: int | None) -> Any:
        """Return the grid stamped ``stamp_ns`` with the blob at place ``blob`` (None: no blob)."""
        cells = self.cells
        if blob is not None:
            cells = cells.copy()
            r, c = self.places[blob % len(self.places)]
            cells[r:r + BLOB_CELLS, c:c + BLOB_CELLS] = 100
        return grid_message(cells, self.grid.resolution, self.grid.origin, stamp_ns)


def grid_message(cells: np.ndarray, resolution: float, origin: Sequence[float],
                 stamp_ns: int) -> Any:
    """Return an ``OccupancyGrid`` of ``cells`` in frame ``map``, stamped ``stamp_ns``."""
    from nav_msgs.msg import OccupancyGrid

    from ..ros.messages import make_header, stamp_time, yaw_to_quaternion

    stamp = stamp_time(stamp_ns)
    msg = OccupancyGrid(header=make_header('map', stamp))
    msg.info.map_load_time = stamp
    msg.info.resolution = float(resolution)
    msg.info.height, msg.info.width = cells.shape
    msg.info.origin.position.x, msg.info.origin.position.y = map(float, origin[:2])
    msg.info.origin.orientation = yaw_to_quaternion(float(origin[2]))
    msg.data = array('b', cells.tobytes())
    return msg


def _rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


class MapFeed:
    """
    Publishes a live grid every ``period`` s in a thread.

    ``change(k)`` picks the blob of message k (None: no blob). Records each stamp's publish time.
    """

    def __init__(self, stack: Stack, grid: LiveGrid, period: float,
                 change: Callable[[int], int | None]) -> None:
        self.stack, self.grid, self.period, self.change = stack, grid, period, change
        self.published: list[tuple[int, float]] = []  # (stamp ns, monotonic publish time)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._k = 0

    def publish_one(self) -> int:
        stamp = 1_000_000_000 * (1000 + self._k)
        msg = self.grid.message(stamp, self.change(self._k))
        self.stack.grid_pub.publish(msg)
        self.published.append((stamp, time.monotonic()))
        self._k += 1
        return stamp

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.publish_one()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)

    def newest_before(self, t: float) -> int:
        """Stamp of the newest map published at least DELIVERY_MARGIN s before ``t``."""
        stamps = [s for s, when in self.published if when <= t - DELIVERY_MARGIN]
        return max(stamps) if stamps else 0


def _stamp_value(text: str) -> int:
    sec, _, nsec = text.partition('.')
    return int(sec) * 1_000_000_000 + int(nsec or 0)


def _in_service(stack: Stack, stamp: int) -> float | None:
    """Monotonic time of the first diagnostics with a map in service stamped >= ``stamp``."""
    with stack.lock:
        samples = list(stack.diagnostics)
    for t, values in samples:
        if values.get('preparations', '0') != '0' and values.get('map stamp') and \
                _stamp_value(values['map stamp']) >= stamp and values.get('map vertices') != '0':
            return t
    return None


def _map_scenario(args: argparse.Namespace, name: str) -> dict:
    """unchanged, toggled, changing, wait_for_newest and ubremen."""
    ubremen = name == 'ubremen'
    path = Path(args.real_dir) / ('ubremen.yaml' if ubremen else 'diag_basement.yaml')
    radius = args.ubremen_radius if ubremen else 0.2
    period = 5.0 if ubremen else (0.5 if name == 'unchanged' else 1.0)
    call_period = 2.0 if ubremen else args.call_period
    params = {'map_topic_type': 'occupancy_grid', 'robot_radius': radius}
    if name == 'wait_for_newest':
        params['map_update_policy'] = 'wait_for_newest'
    grid = LiveGrid(path, radius)
    change = {'unchanged': lambda k: None, 'toggled': lambda k: None if k % 2 == 0 else 0}.get(
        name, lambda k: k)
    stack = Stack(params)
    feed = MapFeed(stack, grid, period, change)
    out: dict[str, Any] = {'map': path.stem, 'robot_radius': radius, 'map_period': period}
    try:
        stack.wait_servers()
        first = feed.publish_one()
        t_first = feed.published[-1][1]
        ready_at = stack.wait(lambda: _in_service(stack, first), 600, 'the first map')
        out['first_ready_s'] = ready_at - t_first
        feed.start()
        request = stack.PlanTour.Request(
            goals=_pose_array(grid.goals), use_start=True, start=_pose(grid.start),
            timeout=10.0)
        calls = []
        t_begin = time.monotonic()
        duration = args.ubremen_seconds if ubremen else None
        count = 0
        while (count < args.calls) if duration is None else (
                time.monotonic() - t_begin < duration):
            t_call = time.monotonic()
            reply, seconds = stack.call(request)
            calls.append({'sent': t_call, 'error_code': int(reply.error_code),
                          'error_msg': reply.error_msg, 'round_trip': seconds,
                          'planning_time': float(reply.planning_time),
                          'map_stamp': int(reply.map_stamp.sec) * 1_000_000_000
                          + int(reply.map_stamp.nanosec),
                          'newest_before': feed.newest_before(t_call)})
            count += 1
            time.sleep(max(call_period - (time.monotonic() - t_call), 0.0))
        t_end = time.monotonic()
        feed.stop()
        final = feed.published[-1][0]
        stack.wait(lambda: _in_service(stack, final), 600 if ubremen else 120,
                   'the last map in service')
        status = stack.status()
    finally:
        feed.stop()
        stack.close()
    ok = [c for c in calls if c['error_code'] == 0]
    out.update({
        'calls': len(calls), 'answered_with_tour': len(ok), 'call_seconds': t_end - t_begin,
        'errors': sorted({f"{c['error_code']}: {c['error_msg']}" for c in calls
                          if c['error_code']}),
        'planning_time': _summary([c['planning_time'] for c in ok]),
        'round_trip': _summary([c['round_trip'] for c in ok]),
        'maps_published': len(feed.published),
        'preparations': int(status.get('preparations', 0)),
        'unchanged_maps': int(status.get('unchanged maps', 0)),
        'coalesced_maps': int(status.get('coalesced maps', 0)),
    })
    with stack.lock:
        samples = [(t, v) for t, v in stack.diagnostics if t_first <= t]
    during = [float(v['map age']) for t, v in samples if t_begin <= t <= t_end
              and v.get('map age', 'nan') != 'nan']
    out['map_age_reported_max'] = max(during) if during else float('nan')
    # The node's own preparation time of each map put in service: grid conversion +
    # precompute (the 'occupancy grid' summary says "converted in X s").
    preparations = sorted({_preparation_seconds(v) for _, v in samples
                           if v.get('precompute seconds', 'nan') != 'nan'})
    out['preparation_seconds'] = preparations
    out['P'] = max(preparations) if preparations else float('nan')
    if name != 'unchanged':
        delays = []
        for stamp, when in feed.published:
            served = _in_service(stack, stamp)
            if served is not None:
                delays.append(served - when)
        out['in_service_within'] = _summary(delays)
        out['map_age_peak'] = _age_peak(feed, samples, t_begin, t_end)
        out['age_bound_2P_plus_T'] = 2 * out['P'] + period
    if name == 'wait_for_newest':
        out['planned_on_newest'] = sum(c['map_stamp'] >= c['newest_before'] for c in ok)
        out['timeout_naming_policy'] = sum(c['error_code'] == 4 and 'wait_for_newest' in
                                           c['error_msg'] for c in calls)
    return out


def _preparation_seconds(values: dict[str, str]) -> float:
    summary = values.get('occupancy grid', '')
    converted = 0.0
    if ' converted in ' in summary:
        converted = float(summary.split(' converted in ')[1].split(' s')[0])
    return round(converted + float(values['precompute seconds']), 3)


def _age_peak(feed: MapFeed, samples: list, t_begin: float, t_end: float) -> float:
    """
    Return the largest map age during the calls, from the stamps.

    Just before each change of the map in service, the time since the publication of the message it
    was serving.
    """
    published = dict(feed.published)
    peak, serving = 0.0, None
    for t, values in samples:
        stamp = _stamp_value(values.get('map stamp', '0.0'))
        if stamp in published and stamp != serving:
            if serving is not None and t_begin <= t:
                peak = max(peak, min(t, t_end) - published[serving])
            serving = stamp
    if serving is not None:
        peak = max(peak, t_end - published[serving])
    return peak


def _pose_array(xy: np.ndarray) -> Any:
    from ..ros.messages import xy_to_pose_array
    return xy_to_pose_array(xy, 'map')


def _polygon_stack(args: argparse.Namespace, params: dict[str, Any]) -> tuple[Stack, Any]:
    """Start the node on the default map (polygon_map), ready; return the stack and free space."""
    from ..ros.messages import encode_polygon_map

    mapfile = load_map(args.map)
    free = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles).free_space
    stack = Stack(params)
    stack.wait_servers()
    stack.polygon_pub.publish(encode_polygon_map(mapfile.boundary, mapfile.obstacles, 'map'))
    warm = stack.PlanTour.Request(
        goals=_pose_array(sample_goals(free, 20, 0, clearance=0.05)), use_start=True,
        start=_pose(sample_goals(free, 1, 99, clearance=0.05)[0]), timeout=300.0)
    reply, _ = stack.call(warm)
    if reply.error_code != 0:
        raise RuntimeError(f'the map did not become ready: {reply.error_msg}')
    return stack, free


def _identity(args: argparse.Namespace) -> dict:
    from rclpy.serialization import serialize_message

    from ..ros.messages import decode_grid_message
    from ..service import content_digest, GridSource

    cells = np.random.default_rng(0).integers(-1, 101, size=(2000, 2000)).astype(np.int8)
    data = serialize_message(grid_message(cells, 0.05, (0.0, 0.0, 0.0), 0))

    def median_ms(fn: Callable[[], Any]) -> float:
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return 1e3 * float(np.median(times))
    decode = median_ms(lambda: decode_grid_message(data))
    _, view = decode_grid_message(data)
    source = GridSource(view.reshape(2000, 2000), 0.05)
    return {'cells': cells.size, 'decode_ms': decode,
            'digest_ms': median_ms(lambda: content_digest(source))}


def _small_beside_large(args: argparse.Namespace) -> dict:
    stack, free = _polygon_stack(args, {'max_goals': 5000})
    large = sample_goals(free, 3000, seed=3000, clearance=0.05)
    start = sample_goals(free, 1, seed=7, clearance=0.05)[0]
    small = stack.PlanTour.Request(goals=_pose_array(sample_goals(free, 5, seed=5,
                                                                  clearance=0.05)),
                                   use_start=True, start=_pose(start), timeout=10.0)
    latencies, overlapped = [], 0
    try:
        for _ in range(args.repeats):
            feedback = []
            future = stack.action.plan_async(large, start=tuple(start),
                                             feedback=feedback.append)
            stack.wait(lambda: any(f.state == 'refining' and np.isfinite(f.best_length)
                                   for f in feedback), 300, 'the large goal refining')
            reply, seconds = stack.call(small)
            if reply.error_code != 0:
                raise RuntimeError(f'the small call failed: {reply.error_msg}')
            latencies.append(seconds)
            overlapped += not future.done()
            stack.action.cancel()
            stack.wait(future.done, 60, 'the cancelled large goal')
    finally:
        stack.close()
    return {'map': Path(args.map).stem, 'large_goals': 3000, 'small_goals': 5,
            'round_trip': _summary(latencies), 'while_large_still_running': overlapped}


def _mixed(args: argparse.Namespace) -> dict:
    stack, free = _polygon_stack(args, {})
    rng = np.random.default_rng(2000)
    pid = stack.process.pid
    kinds = ('service', 'action', 'topic')
    sizes = rng.integers(10, 301, size=args.mixed_requests)
    pools = {n: sample_goals(free, int(n), seed=int(n), clearance=0.05)
             for n in np.unique(sizes)}
    start = sample_goals(free, 1, seed=7, clearance=0.05)[0]
    in_flight: list[tuple[str, Any, float]] = []  # kind, future or stamp, sent
    answered = dict.fromkeys(kinds, 0)
    failed: list[str] = []
    rss = {'start': _rss_mib(pid)}
    t0 = time.monotonic()

    def settle(limit: int) -> None:
        while len(in_flight) > limit:
            for item in list(in_flight):
                kind, token, sent = item
                if kind == 'topic':
                    with stack.lock:
                        done = token in stack.tours
                    result = None
                else:
                    done = token.done()
                    result = token.result() if done else None
                if not done and time.monotonic() - sent > 120.0:
                    in_flight.remove(item)
                    failed.append(f'{kind}: no answer within 120 s')
                elif done:
                    in_flight.remove(item)
                    code = 0 if result is None else int(result.error_code)
                    if code == 0:
                        answered[kind] += 1
                    else:
                        failed.append(f'{kind}: {code} {result.error_msg}')
            time.sleep(0.002)

    try:
        for i, n in enumerate(sizes):
            goals = pools[n]
            kind = kinds[i % 3]
            if kind == 'service':
                request = stack.PlanTour.Request(goals=_pose_array(goals), use_start=True,
                                                 start=_pose(start), timeout=60.0)
                in_flight.append((kind, stack.service.call_async(request), time.monotonic()))
            elif kind == 'action':
                in_flight.append((kind, stack.action.plan_async(goals, start=tuple(start),
                                                                timeout=60.0),
                                  time.monotonic()))
            else:
                from ..ros.messages import stamp_time, xy_to_pose_array
                stamp = stamp_time(2_000_000_000 * 1_000_000_000 + i)
                # The topic path starts at pose 0: the start goes first.
                stack.goals_pub.publish(xy_to_pose_array(np.vstack([start, goals]), 'map',
                                                         stamp))
                in_flight.append((kind, (stamp.sec, stamp.nanosec), time.monotonic()))
            settle(args.in_flight - 1)
            if i + 1 == args.warm_requests:
                rss['after_warm'] = _rss_mib(pid)
        deadline = time.monotonic() + 300
        while in_flight and time.monotonic() < deadline:
            settle(0)
        rss['end'] = _rss_mib(pid)
        seconds = time.monotonic() - t0
        time.sleep(args.settle_seconds)
        rss['after_settle'] = _rss_mib(pid)
    finally:
        stack.close()
    return {'map': Path(args.map).stem, 'requests': int(len(sizes)),
            'answered': answered, 'failed': failed[:10], 'failed_count': len(failed),
            'seconds': seconds, 'rss_mib': rss,
            'rss_growth_after_warm_mib': rss['end'] - rss['after_warm']}


def target_rows(scenarios: dict) -> list[tuple[str, str, str, bool]]:
    """(scenario, target, result, met) of each scenario that ran, as in issue 17's table."""
    rows = []
    for name, r in scenarios.items():
        if name == 'identity':
            rows.append(('content check of a 2000 x 2000 grid (in process)', 'milliseconds',
                         f'{r["digest_ms"]:.1f} ms (SHA-256 in place), after '
                         f'{r["decode_ms"]:.2f} ms to read the serialized message in place',
                         r['digest_ms'] < 100))
        if name in ('unchanged', 'toggled', 'changing', 'wait_for_newest', 'ubremen'):
            answered = f'{r["answered_with_tour"]}/{r["calls"]} answered with a tour'
            p95 = r['planning_time'].get('p95', float('nan'))
            every = r['answered_with_tour'] == r['calls']
        if name == 'unchanged':
            rows.append(('diag_basement, r 0.2, `cache_dir:=none`: unchanged grid at 2 Hz, '
                         f'{r["calls"]} calls', 'all answered with a tour; `preparations` '
                         'stays at 1; p95 `planning_time` <= 1.0 s',
                         f'{answered}; `preparations` {r["preparations"]} '
                         f'({r["unchanged_maps"]} unchanged maps); p95 {p95:.3f} s',
                         every and r['preparations'] == 1 and p95 <= 1.0))
        elif name in ('toggled', 'changing'):
            how = ('a blob toggled far from the goals every second (A, B, A...)'
                   if name == 'toggled' else 'changed every second (a blob moved)')
            age, bound = r['map_age_reported_max'], 2 * r['P'] + 1.0
            rows.append((f'diag_basement, r 0.2: {how}, {r["calls"]} calls',
                         'all answered with a tour, on the map in service; p95 '
                         '`planning_time` <= 1.0 s; `map age` <= 2P + 1 s',
                         f'{answered}; p95 {p95:.3f} s; `map age` <= {age:.2f} s, P = '
                         f'{r["P"]:.2f} s (2P + 1 = {bound:.2f} s); {r["preparations"]} '
                         f'preparations for {r["maps_published"]} maps',
                         every and p95 <= 1.0 and age <= bound))
        elif name == 'ubremen':
            rows.append((f'`ubremen`, r {r["robot_radius"]:g}, changed every 5 s for '
                         f'{r["call_seconds"] / 60:.0f} min, a call every 2 s',
                         'every request answered; map age reported',
                         f'{answered}; `map age` <= {r["map_age_reported_max"]:.1f} s; '
                         f'preparations {", ".join(f"{x:.1f}" for x in r["preparation_seconds"])}'
                         f' s (first map ready {r["first_ready_s"]:.1f} s)', every))
        elif name == 'wait_for_newest':
            good = r['planned_on_newest'] + r['timeout_naming_policy']
            rows.append(('`wait_for_newest`, diag_basement changed every second, '
                         f'{r["calls"]} calls',
                         'every request planned on the newest map message received before it, '
                         'or a newer one, or TIMEOUT naming the policy',
                         f'{r["planned_on_newest"]} on the newest map or a newer one, '
                         f'{r["timeout_naming_policy"]} TIMEOUT naming the policy; median '
                         f'wait + plan {r["planning_time"].get("median", float("nan")):.2f} s',
                         good == r['calls']))
        elif name == 'small_beside_large':
            t = r['round_trip']
            rows.append((f'a 5-goal call while a 3000-goal action goal is refining '
                         f'({t["count"]} times)', 'answered within 0.3 s (p95)',
                         f'p95 {t["p95"]:.3f} s (median {t["median"]:.3f}, max '
                         f'{t["max"]:.3f}); {r["while_large_still_running"]} while the large '
                         'goal still ran', t['p95'] <= 0.3))
        elif name == 'mixed':
            total = sum(r['answered'].values())
            rows.append((f'{r["requests"]} mixed service/action/topic requests of 10-300 '
                         'goals', 'all answered; RSS growth <= 50 MB after the first 200',
                         f'{total}/{r["requests"]} answered in {r["seconds"]:.0f} s; RSS '
                         f'{r["rss_mib"]["after_warm"]:.0f} -> {r["rss_mib"]["end"]:.0f} MiB '
                         f'(+{r["rss_growth_after_warm_mib"]:.1f})',
                         total == r['requests'] and r['rss_growth_after_warm_mib'] <= 50))
    return rows


def _markdown(results: dict) -> str:
    lines = ['# Live maps and the scheduler under load', '',
             f'`python -m tsp_mds_planner.bench.live_maps` ({results["when"]}; 1/5/15-minute '
             f'load average before: {results["load_before"]}, after: {results["load_after"]}). '
             'The node executable over real DDS; see the module docstring for the scenarios.',
             '', '| scenario | target | result | met |', '|---|---|---|---|']
    for scenario, target, result, met in target_rows(results['scenarios']):
        lines.append(f'| {scenario} | {target} | {result} | {"yes" if met else "**no**"} |')
    lines += ['', 'Raw figures: `live_maps.json`.']
    return '\n'.join(lines)


def _line(name: str, r: dict) -> str:
    if name == 'identity':
        return (f'{name}: 2000 x 2000 grid: decoded in place in {r["decode_ms"]:.2f} ms, '
                f'content digest {r["digest_ms"]:.1f} ms (medians of 20)')
    if name in ('small_beside_large',):
        s = r['round_trip']
        return (f'{name}: 5-goal call beside a 3000-goal goal: median {s["median"]:.3f} s, p95 '
                f'{s["p95"]:.3f} s, max {s["max"]:.3f} s ({s["count"]} calls, '
                f'{r["while_large_still_running"]} while it still ran)')
    if name == 'mixed':
        return (f'{name}: {sum(r["answered"].values())}/{r["requests"]} answered '
                f'({r["answered"]}), {r["seconds"]:.0f} s, RSS {r["rss_mib"]["after_warm"]:.0f} '
                f'-> {r["rss_mib"]["end"]:.0f} MiB (growth {r["rss_growth_after_warm_mib"]:.1f} '
                f'MiB after {r.get("warm", 200)})')
    text = (f'{name}: {r["answered_with_tour"]}/{r["calls"]} answered with a tour, '
            f'preparations {r["preparations"]} of {r["maps_published"]} maps '
            f'(unchanged {r["unchanged_maps"]}, coalesced {r["coalesced_maps"]}), p95 '
            f'planning_time {r["planning_time"].get("p95", float("nan")):.3f} s, first map '
            f'ready {r["first_ready_s"]:.2f} s, P {r["P"]:.2f} s')
    if 'map_age_peak' in r:
        text += (f', map age reported max {r["map_age_reported_max"]:.2f} s (2P + T = '
                 f'{r["age_bound_2P_plus_T"]:.2f} s; from the stamps, with DDS delays, '
                 f'{r["map_age_peak"]:.2f} s), in service within '
                 f'{r["in_service_within"].get("max", float("nan")):.2f} s (2P = '
                 f'{2 * r["P"]:.2f} s)')
    if 'planned_on_newest' in r:
        text += (f', on the newest map {r["planned_on_newest"]}, TIMEOUT naming the policy '
                 f'{r["timeout_naming_policy"]}')
    return text


def run(args: argparse.Namespace) -> dict:
    """Run the chosen scenarios; return their figures."""
    results: dict[str, Any] = {'when': time.strftime('%Y-%m-%d %H:%M'),
                               'load_before': _load(), 'scenarios': {}}
    for name in args.only or SCENARIOS:
        if name == 'identity':
            r = _identity(args)
        elif name == 'small_beside_large':
            r = _small_beside_large(args)
        elif name == 'mixed':
            r = _mixed(args)
        else:
            r = _map_scenario(args, name)
        results['scenarios'][name] = r
        print(_line(name, r))
    results['load_after'] = _load()
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / 'live_maps.json').write_text(json.dumps(results, indent=1) + '\n')
        (out / 'live_maps.md').write_text(_markdown(results) + '\n')
    return results


def _load() -> str:
    return ' '.join(Path('/proc/loadavg').read_text().split()[:3])


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point (``python -m tsp_mds_planner.bench.live_maps``)."""
    p = argparse.ArgumentParser(prog='python -m tsp_mds_planner.bench.live_maps',
                                description=__doc__.strip().split('\n\n')[0])
    p.add_argument('--only', nargs='+', choices=SCENARIOS, help='scenarios (default: all)')
    p.add_argument('--real-dir', default=str(DEFAULT_REAL_DIR),
                   help='map_server maps (default: %(default)s)')
    p.add_argument('--map', default=str(DEFAULT_MAP),
                   help='polygon map of small_beside_large and mixed (default: %(default)s)')
    p.add_argument('--calls', type=int, default=12, help='calls per map scenario')
    p.add_argument('--call-period', type=float, default=0.5,
                   help='seconds between the starts of two calls')
    p.add_argument('--ubremen-radius', type=float, default=0.2,
                   help='robot radius of the ubremen scenario (m)')
    p.add_argument('--ubremen-seconds', type=float, default=120.0)
    p.add_argument('--repeats', type=int, default=20, help='small_beside_large repeats')
    p.add_argument('--mixed-requests', type=int, default=2000)
    p.add_argument('--warm-requests', type=int, default=200)
    p.add_argument('--in-flight', type=int, default=8)
    p.add_argument('--settle-seconds', type=float, default=12.0,
                   help='after the mixed load, wait this long (> result_timeout) and read the '
                        'RSS again')
    p.add_argument('--out', default=str(ROOT / 'doc' / 'benchmark'),
                   help='output folder (default: %(default)s; empty: none)')
    args = p.parse_args(argv)
    sys.stdout.reconfigure(line_buffering=True)
    run(args)
    return 0


if __name__ == '__main__':
    sys.exit(main())
