"""
Round trips of the node's request paths over DDS, and the action's cancel latency.

``python -m tsp_mds_planner.bench.round_trip [--map MAP] [--goals 50 500] [--calls 30]``

Starts the node executable in a fresh process (``cache_dir:=none``), publishes the map, waits
until it is ready, then, for every goal count (goals drawn in the free space with
``sample_goals``, seed = count):

- ``service``: ``--calls`` sequential ``plan_tour`` service calls, each timed from the call to
  the reply;
- ``topic``: ``--calls`` ``PoseArray``s on ``goals``, each timed from the publish to the
  ``tour`` message with its stamp;
- ``cancel`` (with ``--cancel-goals``): action goals cancelled while refining, timed from the
  cancel request to the CANCELED result;
- ``responsive``: one full action plan of ``--cancel-goals`` goals, with the longest gap
  between two ``/diagnostics`` messages of the node and between two feedback messages while
  it plans (the executor's responsiveness end to end).

Prints one line per path with median and p95 (seconds) and writes them as JSON to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Callable, Sequence

import numpy as np

from ..geometry.polygon_map import PolygonMap
from ..io.map_files import load_map
from ..tools.synthetic_maps import sample_goals

DEFAULT_MAP = Path(__file__).resolve().parents[2] / 'config' / 'maps' / 'default.yaml'


def _summary(seconds: Sequence[float]) -> dict[str, float]:
    a = np.asarray(seconds, dtype=float)
    return {'count': int(len(a)), 'median': float(np.median(a)),
            'p95': float(np.percentile(a, 95)), 'max': float(a.max())}


def run(args: argparse.Namespace) -> dict:
    """Measure; returns the figures (see the module docstring)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PolygonStamped, PoseArray
    from nav_msgs.msg import Path as PathMsg
    from tsp_mds_planner_interfaces.srv import PlanTour

    from ..ros.client import TourPlannerClient
    from ..ros.demo import node_command
    from ..ros.messages import (DIAGNOSTICS_QOS, encode_polygon_map, GOALS_QOS, MAP_QOS,
                                SERVICE_QOS, TOUR_QOS, xy_to_pose_array)

    mapfile = load_map(args.map)
    free = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles).free_space
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    process = subprocess.Popen(node_command() + ['--ros-args', '-p', 'cache_dir:=none', '-p',
                                                 f'max_goals:={max(args.cancel_goals, 5000)}'],
                               env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    context = Context()
    rclpy.init(context=context)
    node = Node('round_trip', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    tours: dict[tuple[int, int], float] = {}
    node.create_subscription(
        PathMsg, 'tour', lambda m: tours.__setitem__((m.header.stamp.sec, m.header.stamp.nanosec),
                                                     time.perf_counter()), TOUR_QOS)
    diagnostics: list[float] = []
    node.create_subscription(DiagnosticArray, '/diagnostics',
                             lambda m: diagnostics.append(time.perf_counter()), DIAGNOSTICS_QOS)
    map_pub = node.create_publisher(PolygonStamped, 'polygon_map', MAP_QOS)
    goals_pub = node.create_publisher(PoseArray, 'goals', GOALS_QOS)
    service = node.create_client(PlanTour, 'plan_tour', qos_profile=SERVICE_QOS)
    planner = TourPlannerClient(node)

    def spin_until(done: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not done():
            executor.spin_once(timeout_sec=0.01)
        return done()

    out: dict = {'map': str(args.map), 'calls': args.calls, 'results': {}}
    try:
        map_pub.publish(encode_polygon_map(mapfile.boundary, mapfile.obstacles,
                                           mapfile.frame_id))
        if not spin_until(lambda: service.service_is_ready()
                          and goals_pub.get_subscription_count() > 0, 120):
            raise RuntimeError('the node did not come up')
        # Every request begins at its first goal, as the topic path's do (not at the robot's
        # pose: there is no robot here).
        warm = PlanTour.Request(goals=xy_to_pose_array(sample_goals(free, 20, 0), 'map'),
                                start_at_first_goal=True)
        future = service.call_async(warm)  # waits for the precompute
        if not spin_until(future.done, 300) or future.result().error_code != 0:
            raise RuntimeError('the map did not become ready')
        for n in args.goals:
            goals = sample_goals(free, n, seed=n)
            request = PlanTour.Request(goals=xy_to_pose_array(goals, 'map'),
                                       start_at_first_goal=True)
            service_s, topic_s = [], []
            for _ in range(args.calls):
                t0 = time.perf_counter()
                future = service.call_async(request)
                spin_until(future.done, 120)
                service_s.append(time.perf_counter() - t0)
            for k in range(args.calls):
                stamp = node.get_clock().now().to_msg()
                stamp.sec, stamp.nanosec = 1000 + n, k
                t0 = time.perf_counter()
                goals_pub.publish(xy_to_pose_array(goals, 'map', stamp))
                spin_until(lambda: (stamp.sec, stamp.nanosec) in tours, 120)
                topic_s.append(tours[(stamp.sec, stamp.nanosec)] - t0)
            out['results'][f'service_{n}'] = _summary(service_s)
            out['results'][f'topic_{n}'] = _summary(topic_s)
            for path in ('service', 'topic'):
                s = out['results'][f'{path}_{n}']
                print(f'{path:8s} {n:5d} goals: median {s["median"]:.4f} s, p95 '
                      f'{s["p95"]:.4f} s ({s["count"]} calls)')
        if args.cancel_goals:
            goals = sample_goals(free, args.cancel_goals, seed=args.cancel_goals)
            latencies = []
            for _ in range(args.cancel_repeats):
                feedback = []
                future = planner.plan_async(goals, start_at_first_goal=True,
                                            feedback=feedback.append)
                spin_until(lambda: any(f.state == 'refining' and f.progress > 0.05
                                       for f in feedback), 300)
                t0 = time.perf_counter()
                planner.cancel()
                spin_until(future.done, 60)
                latencies.append(time.perf_counter() - t0)
                if future.result().error_code != 5:
                    raise RuntimeError(f'cancel gave {future.result().error_code}')
            s = out['results']['cancel'] = _summary(latencies) | {'goals': args.cancel_goals}
            print(f'cancel   {args.cancel_goals:5d} goals: median {s["median"]:.4f} s, p95 '
                  f'{s["p95"]:.4f} s, max {s["max"]:.4f} s ({s["count"]} cancels while '
                  f'refining)')
            arrivals: list[float] = []
            t0 = time.perf_counter()
            future = planner.plan_async(goals, start_at_first_goal=True,
                                        feedback=lambda f: arrivals.append(time.perf_counter()))
            spin_until(future.done, 600)
            t1 = time.perf_counter()
            during = [t for t in diagnostics if t0 <= t <= t1]

            def gap(times: list[float]) -> float:
                return float(np.diff([t0, *times, t1]).max())
            s = out['results']['responsive'] = {
                'goals': args.cancel_goals, 'plan_seconds': t1 - t0,
                'diagnostics': len(during), 'longest_diagnostics_gap': gap(during),
                'feedback': len(arrivals), 'longest_feedback_gap': gap(arrivals)}
            print(f'plan     {args.cancel_goals:5d} goals by the action: {t1 - t0:.2f} s, '
                  f'{len(during)} diagnostics (longest gap {s["longest_diagnostics_gap"]:.3f}'
                  f' s), {len(arrivals)} feedback (longest gap '
                  f'{s["longest_feedback_gap"]:.3f} s)')
    finally:
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
        process.send_signal(signal.SIGINT)
        process.wait(30)
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1) + '\n')
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point (``python -m tsp_mds_planner.bench.round_trip``)."""
    p = argparse.ArgumentParser(prog='python -m tsp_mds_planner.bench.round_trip',
                                description=__doc__.strip().split('\n\n')[0])
    p.add_argument('--map', default=str(DEFAULT_MAP), help='map file (default: %(default)s)')
    p.add_argument('--goals', type=int, nargs='+', default=[50, 500])
    p.add_argument('--calls', type=int, default=30)
    p.add_argument('--cancel-goals', type=int, default=5000)
    p.add_argument('--cancel-repeats', type=int, default=5)
    p.add_argument('--out', default='', help='JSON output file')
    args = p.parse_args(argv)
    sys.stdout.reconfigure(line_buffering=True)
    run(args)
    return 0


if __name__ == '__main__':
    sys.exit(main())
