"""
Demo ``tsp_mds_demo``: the node on the bundled default map, over real topics.

It starts the node executable as a subprocess (``tsp_mds_planner_node --ros-args --params-file
config/params.yaml``), publishes the map (latched) and its goals as a separate node would, waits
for the answer on ``tour`` / ``tour_path`` / ``tour_order`` and the node's ``/diagnostics``,
prints order, length and timings, writes a PNG of map, goals and ``tour_path``. Then, when the
interfaces package is installed, it asks the ``plan_tour`` action for an open tour of the same
goals from a start pose (``--start``, default a free point of the map; the demo has no robot
whose pose the planner could use), printing the action's feedback while it waits and the
waypoints a navigator would follow; then it asks the ``plan_fleet`` action to split the same goals
among three robots (``--robots``, default three seeded free points), prints each robot's goals
and length and the makespan, and writes a second PNG with one colour per robot
(``--fleet-output``, default ``tour_fleet.png`` beside ``--output``). It stops the node with
SIGINT. Same code path as a robot's, not a shortcut into the core.

Exit codes: 0 success, 2 bad input (map file without goals, missing file), 1 no answer in time
or the node failed.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time
from typing import Callable, Sequence

from ..errors import PlannerInputError
from ..io.map_files import load_goals, load_map
from ..tools.cli import CliArgumentParser, parse_robots

PACKAGE = 'tsp_mds_planner'
NODE_EXECUTABLE = 'tsp_mds_planner_node'
DEFAULT_MAP = 'maps/default.yaml'
DEFAULT_PARAMS = 'params.yaml'
#: Robots of the demo's plan_fleet step without ``--robots``.
FLEET_ROBOTS = 3


def config_dirs() -> list[Path]:
    """
    Directories searched for bundled config files, in order.

    ``./config`` (the repository root), the source tree next to this package, and the installed
    ``share/tsp_mds_planner/config`` (colcon) if ament_index can find it.
    """
    dirs = [Path.cwd() / 'config', Path(__file__).resolve().parents[2] / 'config']
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory(PACKAGE)) / 'config')
    except Exception:  # noqa: B902 - not installed with colcon: the other places remain
        pass
    return dirs


def find_config(relative: str) -> Path | None:
    """Return the first existing ``config/<relative>`` of :func:`config_dirs`, or None."""
    for base in config_dirs():
        if (base / relative).is_file():
            return base / relative
    return None


def node_command() -> list[str]:
    """Return the command that starts the node: the console script, else ``python -m``."""
    beside = Path(sys.executable).parent / NODE_EXECUTABLE
    if beside.is_file() and os.access(beside, os.X_OK):
        return [str(beside)]
    found = shutil.which(NODE_EXECUTABLE)
    if found:
        return [found]
    return [sys.executable, '-m', f'{PACKAGE}.ros.node']


def build_parser() -> argparse.ArgumentParser:
    """Return the ``tsp_mds_demo`` argument parser."""
    p = CliArgumentParser(
        prog='tsp_mds_demo',
        description='Run the tsp_mds_planner node on a map over real ROS 2 topics: publish the '
                    'map and goals, print the tour and write a PNG.')
    p.add_argument('--map', metavar='MAP',
                   help=f'map file with goals (default: config/{DEFAULT_MAP})')
    p.add_argument('--goals', metavar='GOALS', help="goals file (default: the map's goals)")
    p.add_argument('--params', metavar='YAML',
                   help=f'node parameters file (default: config/{DEFAULT_PARAMS})')
    p.add_argument('--output', default='tour.png', metavar='OUT.png',
                   help='PNG of map, goals and tour_path (default: %(default)s)')
    p.add_argument('--namespace', default='', metavar='NS',
                   help='namespace of the node and its topics (default: none)')
    p.add_argument('--timeout', type=float, default=180.0, metavar='S',
                   help='seconds to wait for the tour (default: %(default)s)')
    p.add_argument('--start', metavar='X,Y',
                   help='start pose of the open tour asked from the plan_tour action '
                        '(default: a free point of the map)')
    p.add_argument('--robots', type=parse_robots, metavar='X,Y[;X,Y...]',
                   help="the robots' starts of the fleet asked from the plan_fleet action "
                        f'(default: {FLEET_ROBOTS} seeded free points of the map)')
    p.add_argument('--fleet-output', metavar='OUT.png',
                   help="PNG of the fleet's tours, one colour per robot (default: "
                        '<output>_fleet.png, i.e. tour_fleet.png)')
    return p


def _resolve(path: str | None, default: str, what: str) -> Path:
    if path:
        if not Path(path).is_file():
            raise PlannerInputError(f'{what} file not found: {path}')
        return Path(path)
    found = find_config(default)
    if found is None:
        raise PlannerInputError(f'no {what} file given and config/{default} not found')
    return found


def run(args: argparse.Namespace) -> int:
    """Run the demo; returns the exit code."""
    map_path = _resolve(args.map, DEFAULT_MAP, 'map')
    params_path = _resolve(args.params, DEFAULT_PARAMS, 'parameters')
    mapfile = load_map(map_path)
    goals = load_goals(args.goals) if args.goals else mapfile.goals
    if goals is None or len(goals) == 0:
        raise PlannerInputError(f'{map_path}: the map has no goals (give --goals)')

    # ROS imports here: `--help` and input errors need no ROS.
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PolygonStamped, PoseArray
    from nav_msgs.msg import Path as PathMsg
    from std_msgs.msg import Int32MultiArray

    from .node import NODE_NAME
    from .messages import DIAGNOSTICS_QOS, GOALS_QOS, MAP_QOS, TOUR_QOS
    from .messages import encode_polygon_map, path_to_xy, xy_to_pose_array

    ns = args.namespace.strip('/')
    fqn = f'/{ns}/{NODE_NAME}' if ns else f'/{NODE_NAME}'
    command = node_command() + ['--ros-args', '--params-file', str(params_path)]
    if ns:
        command += ['-r', f'__ns:=/{ns}']
    print(f'map: {map_path} ({len(mapfile.obstacles)} obstacles, {len(goals)} goals)')
    print(f'starting the node: {" ".join(command)}')
    started = time.monotonic()
    process = subprocess.Popen(command, stdin=subprocess.DEVNULL)

    context = Context()
    rclpy.init(context=context)
    node = Node('tsp_mds_demo', namespace=f'/{ns}' if ns else None, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    got: dict[str, object] = {}
    diagnostics: list[dict[str, str]] = []

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == fqn:
                diagnostics.append({kv.key: kv.value for kv in status.values})

    node.create_subscription(PathMsg, 'tour', lambda m: got.__setitem__('tour', m), TOUR_QOS)
    node.create_subscription(PathMsg, 'tour_path', lambda m: got.__setitem__('path', m),
                             TOUR_QOS)
    node.create_subscription(Int32MultiArray, 'tour_order',
                             lambda m: got.__setitem__('order', m), TOUR_QOS)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, DIAGNOSTICS_QOS)
    map_pub = node.create_publisher(PolygonStamped, 'polygon_map', MAP_QOS)
    goals_pub = node.create_publisher(PoseArray, 'goals', GOALS_QOS)

    def spin_until(done: Callable[[], bool], deadline: float) -> bool:
        while time.monotonic() < deadline:
            if done():
                return True
            if process.poll() is not None:
                return done()
            executor.spin_once(timeout_sec=0.05)
        return done()

    code = 1
    try:
        deadline = time.monotonic() + args.timeout
        map_pub.publish(encode_polygon_map(mapfile.boundary, mapfile.obstacles,
                                           mapfile.frame_id))
        # Goals are volatile: wait until the node's subscription is matched.
        if not spin_until(lambda: goals_pub.get_subscription_count() > 0, deadline):
            print('error: the node did not subscribe to goals in time', file=sys.stderr)
            return 1
        subscribed = time.monotonic() - started
        stamp = node.get_clock().now().to_msg()
        request = xy_to_pose_array(goals, mapfile.frame_id, stamp)
        t0 = time.monotonic()
        goals_pub.publish(request)

        def answered() -> bool:
            tour = got.get('tour')
            return (tour is not None and tour.header.stamp == stamp and 'path' in got
                    and 'order' in got and any(d.get('answered requests', '0') != '0'
                                               for d in diagnostics))
        if not spin_until(answered, deadline):
            print(f'error: no tour within {args.timeout:g} s'
                  f'{" (node exited)" if process.poll() is not None else ""}', file=sys.stderr)
            return 1
        wall = time.monotonic() - t0
        since_start = time.monotonic() - started
        tour, path, order = got['tour'], path_to_xy(got['path']), list(got['order'].data)
        status = next(d for d in reversed(diagnostics) if d.get('answered requests') != '0')
        length = float(sum(math.dist(a, b) for a, b in zip(path[:-1], path[1:])))
        print(f'order ({len(order)} goals): {" ".join(map(str, order))}')
        print(f'tour length: {length:.3f} m ({len(path)} path poses, {len(tour.poses)} tour '
              f'poses, frame {tour.header.frame_id})')
        print(f'precompute: {status.get("precompute seconds")} s '
              f'({status.get("precompute timings")})')
        print(f'plan: {status.get("plan seconds")} s ({status.get("plan timings")})')
        print(f'request to tour over DDS: {wall:.3f} s (includes the precompute when the map '
              f'arrived just before)')
        print(f'node start to goals subscription: {subscribed:.3f} s; node start to tour: '
              f'{since_start:.3f} s')
        try:
            _write_png(args.output, mapfile, path_to_xy(tour)[:len(order)], path, order)
            print(f'wrote {args.output}')
        except ImportError as err:  # matplotlib is optional (extra 'plot')
            print(f'warning: no PNG written: {err}', file=sys.stderr)
        code = _open_tour_by_action(node, executor, args, mapfile, goals, spin_until,
                                    deadline=time.monotonic() + args.timeout, closed=length)
        if code == 0:
            code = _fleet_by_action(node, args, mapfile, goals, spin_until,
                                    deadline=time.monotonic() + args.timeout)
    finally:
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
        node_code = _stop(process)
        if node_code != 0:
            print(f'error: the node exited with code {node_code}', file=sys.stderr)
            code = code or 1
    return code


def _open_tour_by_action(node, executor, args, mapfile, goals, spin_until, *, deadline: float,
                         closed: float) -> int:
    """Plan an open tour from a start pose with the ``plan_tour`` action, printing feedback."""
    from .plan_tour import INTERFACES_AVAILABLE
    if not INTERFACES_AVAILABLE:
        print('plan_tour action: skipped (tsp_mds_planner_interfaces is not installed)')
        return 0
    from .client import TourPlannerClient
    from .messages import path_to_xy

    start = _start_point(args.start, mapfile)
    client = TourPlannerClient(node)
    if not spin_until(lambda: client.wait_for_server(0.0), deadline):
        print('error: the plan_tour action server did not appear in time', file=sys.stderr)
        return 1
    print(f'plan_tour action: open tour from the start pose ({start[0]:g}, {start[1]:g})')
    last = {'state': ''}

    def feedback(msg) -> None:
        # One line per state, and the improving length while refining.
        if msg.state != last['state'] or msg.state == 'refining':
            best = f', best {msg.best_length:.3f} m' if math.isfinite(msg.best_length) else ''
            print(f'  feedback: {msg.state} {100 * msg.progress:.0f} %{best}')
            last['state'] = msg.state

    t0 = time.monotonic()
    future = client.plan_async(goals, start=(start[0], start[1], 0.0), end_mode='open',
                               frame_id=mapfile.frame_id, feedback=feedback)
    result = _planned_result('plan_tour', future, spin_until, deadline)
    if result is None:
        return 1
    path = path_to_xy(result.tour_path)
    print(f'open order ({len(result.order)} goals): {" ".join(map(str, result.order))}')
    print(f"waypoints (for Nav2's FollowWaypoints): {len(result.waypoints.poses)} poses, "
          f'the goals in visiting order, each facing along the path towards the next')
    print(f'open tour length: {result.length:.3f} m from the start pose to goal '
          f'{result.order[-1]} (closed tour from goal 0: {closed:.3f} m); {len(path)} path '
          f'poses; action round trip {time.monotonic() - t0:.3f} s')
    return 0


def _planned_result(name: str, future, spin_until, deadline: float):
    """
    Return the result of an action's future once planned.

    None (an error printed) if it did not come in time or is an error.
    """
    if not spin_until(future.done, deadline):
        print(f'error: no {name} result in time', file=sys.stderr)
        return None
    result = future.result()
    if result.error_code != result.NONE:
        print(f'error: {name} answered {result.error_code}: {result.error_msg}',
              file=sys.stderr)
        return None
    return result


def _fleet_by_action(node, args, mapfile, goals, spin_until, *, deadline: float) -> int:
    """
    Split the goals among several robots with the ``plan_fleet`` action.

    Print and draw their tours.
    """
    from .plan_fleet import FLEET_INTERFACES_AVAILABLE
    if not FLEET_INTERFACES_AVAILABLE:
        print('plan_fleet action: skipped (tsp_mds_planner_interfaces has no PlanFleet)')
        return 0
    from .client import TourPlannerClient
    from .messages import path_to_xy

    starts = args.robots or _free_points(mapfile, FLEET_ROBOTS)
    client = TourPlannerClient(node)
    if not spin_until(lambda: client.wait_for_server(0.0, fleet=True), deadline):
        print('error: the plan_fleet action server did not appear in time', file=sys.stderr)
        return 1
    where = ', '.join(f'({x:g}, {y:g})' for x, y in starts)
    print(f'plan_fleet action: {len(starts)} robots from {where}, closed tours, min-max')
    t0 = time.monotonic()
    future = client.plan_fleet_async(goals, starts, frame_id=mapfile.frame_id)
    result = _planned_result('plan_fleet', future, spin_until, deadline)
    if result is None:
        return 1
    for r, tour in enumerate(result.tours):
        print(f'  robot {r}: {len(tour.order)} goals, {tour.length:.3f} m, '
              f'{len(tour.waypoints.poses)} waypoints: {" ".join(map(str, tour.order))}')
    print(f'fleet makespan: {result.makespan:.3f} m, total length {result.total_length:.3f} m; '
          f'action round trip {time.monotonic() - t0:.3f} s')
    output = args.fleet_output or str(Path(args.output).with_name(
        f'{Path(args.output).stem}_fleet.png'))
    try:
        _write_fleet_png(output, mapfile, goals, [path_to_xy(t.tour_path) for t in result.tours])
        print(f'wrote {output}')
    except ImportError as err:  # matplotlib is optional (extra 'plot')
        print(f'warning: no PNG written: {err}', file=sys.stderr)
    return 0


def _free_points(mapfile, count: int) -> list[tuple[float, float]]:
    """``count`` seeded points of the map's free space (the fleet's default starts)."""
    from ..geometry.polygon_map import PolygonMap
    from ..tools.synthetic_maps import sample_goals

    pmap = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles, max_map_vertices=10**9)
    return [(float(x), float(y)) for x, y in sample_goals(pmap.free_space, count, seed=0)]


def _write_fleet_png(output: str, mapfile, goals, paths) -> None:
    """Draw map, goals and each robot's tour_path in its own colour (matplotlib Agg)."""
    import numpy as np

    from ..tools.plotting import plot_fleet
    from ..geometry.polygon_map import PolygonMap

    pmap = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles, max_map_vertices=10**9)
    plot_fleet(output, pmap, np.asarray(goals), paths,
               title=f'tsp_mds_planner node: {len(goals)} goals, {len(paths)} robots')


def _start_point(text: str | None, mapfile) -> tuple[float, float]:
    """``--start X,Y``, else a point inside the map's free space."""
    if text:
        try:
            x, y = (float(v) for v in text.split(','))
        except ValueError:
            raise PlannerInputError(f'--start must be X,Y, got {text!r}') from None
        return x, y
    from ..geometry.polygon_map import PolygonMap
    pmap = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles, max_map_vertices=10**9)
    point = pmap.free_space.representative_point()
    return float(point.x), float(point.y)


def _write_png(output: str, mapfile, goals_in_order, path, order) -> None:
    """Draw map, goals (numbered in visiting order) and tour_path (matplotlib Agg)."""
    import numpy as np

    from ..tools.plotting import plot_tour
    from ..geometry.polygon_map import PolygonMap

    pmap = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles, max_map_vertices=10**9)
    goals = np.zeros((len(order), 2))
    goals[np.asarray(order)] = goals_in_order  # back to request order for the labels
    plot_tour(output, pmap, goals, np.asarray(path), np.asarray(order),
              title=f'tsp_mds_planner node: {len(order)} goals')


def _stop(process: subprocess.Popen, timeout: float = 20.0) -> int:
    """SIGINT the node (like Ctrl-C) and return its exit code (kill after ``timeout``)."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``tsp_mds_demo``."""
    args = build_parser().parse_args(argv)
    # The node's log lines go straight to the terminal: keep ours in step with them.
    sys.stdout.reconfigure(line_buffering=True)
    try:
        return run(args)
    except PlannerInputError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
