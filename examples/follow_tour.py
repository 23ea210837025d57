#!/usr/bin/env python3
"""
Plan a tour with tsp_mds_planner and drive it with Nav2's waypoint follower.

    python3 examples/follow_tour.py 2,1 8,1 5,5 1,8 [--open] [--namespace robot1]

Needs a running ``tsp_mds_planner`` node that serves a map (a plain node, or a lifecycle node
that is active), Nav2 (``bt_navigator``, ``waypoint_follower``, a localizer) and
``nav2_simple_commander`` (part of an apt install of Nav2; it is not on PyPI).

1. Plan: :class:`~tsp_mds_planner.ros.client.TourPlannerClient` asks the planner's ``plan_tour``
   action for a tour through the goals from the robot's current pose (``start=None``: the
   planner takes it from TF, else from ``amcl_pose``), closed unless ``--open``.
2. Hand off: the result's ``waypoints`` (the goals in visiting order, then the start again for a
   closed tour, each facing along the path towards the next) go to
   ``BasicNavigator.followWaypoints``, so Nav2's planner and controller drive between them with
   the costmaps' inflation. (Do not give ``tour_path`` to a controller: it grazes obstacle
   corners at exactly ``robot_radius``, inside any costmap's inflation.)
3. Follow: print the waypoint being driven to until Nav2 reports the task's result.

Exit code 0 when Nav2 followed every waypoint, 1 otherwise (no plan, or the task failed), 2 for a
bad argument.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Sequence


def parse_goal(text: str) -> tuple[float, float]:
    """``'x,y'`` as a point."""
    try:
        x, y = (float(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'a goal is X,Y, got {text!r}') from None
    return x, y


def build_parser() -> argparse.ArgumentParser:
    """Return the command line of this example."""
    p = argparse.ArgumentParser(description=__doc__.strip().split('\n\n')[0])
    p.add_argument('goals', nargs='+', type=parse_goal, metavar='X,Y',
                   help='goals in the map frame')
    p.add_argument('--open', action='store_true',
                   help='end at the best last goal instead of returning to the start')
    p.add_argument('--namespace', default='', help="the robot's namespace (default: none)")
    p.add_argument('--planner', default='plan_tour',
                   help='the planner action, relative to the namespace (default: %(default)s)')
    p.add_argument('--localizer', default='amcl',
                   help='the localizer Nav2 waits for (default: %(default)s)')
    p.add_argument('--timeout', type=float, default=60.0,
                   help='seconds to wait for the planner and its tour (default: %(default)s)')
    return p


def plan(navigator: Any, goals: Sequence[tuple[float, float]], *, closed: bool,
         planner_name: str, timeout: float) -> Any:
    """Return the ``PlanTour`` result of a tour from the robot's pose, or None if not in time."""
    from tsp_mds_planner.ros.client import TourPlannerClient

    # BasicNavigator is a node: the planner's client lives on it.
    planner = TourPlannerClient(navigator, planner_name)
    if not planner.wait_for_server(timeout):
        return None
    return planner.plan(goals, end_mode='closed' if closed else 'open', wait=timeout)


def follow(navigator: Any, waypoints: Sequence[Any]) -> Any:
    """Hand the waypoints (``PoseStamped``s) to Nav2's waypoint follower; wait for its result."""
    navigator.followWaypoints(list(waypoints))
    shown = -1
    while not navigator.isTaskComplete():
        feedback = navigator.getFeedback()
        if feedback is not None and feedback.current_waypoint != shown:
            shown = feedback.current_waypoint
            print(f'driving to waypoint {shown + 1} of {len(waypoints)}')
    return navigator.getResult()


def main(argv: Sequence[str] | None = None) -> int:
    """Plan, hand off and follow (see the module docstring); return the exit code."""
    args = build_parser().parse_args(argv)
    import rclpy
    from nav2_simple_commander.robot_navigator import BasicNavigator, TaskResult

    rclpy.init()
    navigator = BasicNavigator(namespace=args.namespace)
    try:
        navigator.waitUntilNav2Active(localizer=args.localizer)
        result = plan(navigator, args.goals, closed=not args.open, planner_name=args.planner,
                      timeout=args.timeout)
        if result is None:
            print(f'error: no tour from {args.planner} within {args.timeout:g} s',
                  file=sys.stderr)
            return 1
        if result.error_code != result.NONE:
            print(f'error: {args.planner} answered {result.error_code}: {result.error_msg}',
                  file=sys.stderr)
            return 1
        waypoints = result.waypoints.poses
        print(f'tour: goals {" ".join(map(str, result.order))}, {result.length:.2f} m, '
              f'{len(waypoints)} waypoints in frame {result.waypoints.header.frame_id}')
        outcome = follow(navigator, waypoints)
        print(f'waypoint follower: {outcome}')
        return 0 if outcome == TaskResult.SUCCEEDED else 1
    finally:
        navigator.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
