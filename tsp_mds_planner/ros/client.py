"""
``TourPlannerClient``: call a node's ``plan_tour`` and ``plan_fleet`` actions from Python.

The node is a ``tsp_mds_planner`` node.

In the style of nav2_simple_commander: wrap a node you own, then ``plan`` (blocking) or
``plan_async`` (a future)::

    node = rclpy.create_node('inspection')
    planner = TourPlannerClient(node)
    result = planner.plan([[1, 1], [9, 1], [5, 5]], end_mode='open')   # from the robot's pose
    if result.error_code == result.NONE:
        print(list(result.order), result.length)   # result.waypoints: for FollowWaypoints

and for several robots ``plan_fleet`` / ``plan_fleet_async``::

    fleet = planner.plan_fleet(goals, starts=[[1, 1], [9, 9]], end_modes=['closed', 'open'])
    if fleet.error_code == fleet.NONE:
        print(fleet.makespan, [list(t.order) for t in fleet.tours])

Needs ``tsp_mds_planner_interfaces`` (built by the README's set-up).
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

from geometry_msgs.msg import Pose, PoseArray
import numpy as np
import rclpy
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

from .messages import make_header, yaw_to_quaternion
from .plan_fleet import OBJECTIVE_MODES, PLAN_FLEET, PlanFleetAction
from .plan_tour import END_MODES, PLAN_TOUR, PlanTourAction
from .request_servers import action_qos

#: ``end_mode`` names accepted by :meth:`TourPlannerClient.plan` and their constants.
END_MODE_CODES = {name: code for code, name in END_MODES.items()}
#: ``unreachable`` names and their constants ('default' = the node's parameter).
UNREACHABLE_CODES = {'default': 0, 'reject': 1, 'skip': 2}
#: ``objective`` names accepted by :meth:`TourPlannerClient.plan_fleet` and their constants.
OBJECTIVE_CODES = {name: code for code, name in OBJECTIVE_MODES.items()}
#: Seconds between checks for a shutdown while plan() waits for another thread's executor.
WAIT_SLICE = 0.1


def as_pose(value: Any) -> Pose:
    """Return a ``Pose`` from a ``Pose``, ``(x, y)`` or ``(x, y, yaw)``."""
    if isinstance(value, Pose):
        return value
    xyz = [float(v) for v in value]
    if len(xyz) not in (2, 3):
        raise ValueError(f'a pose is (x, y) or (x, y, yaw), got {value!r}')
    pose = Pose()
    pose.position.x, pose.position.y = xyz[0], xyz[1]
    pose.orientation = yaw_to_quaternion(xyz[2] if len(xyz) == 3 else 0.0)
    return pose


def as_pose_array(goals: Any, frame_id: str = '') -> PoseArray:
    """Return a ``PoseArray`` of a ``PoseArray``, a sequence of ``Pose``s or (n, 2)/(n, 3) rows."""
    if isinstance(goals, PoseArray):
        return goals
    msg = PoseArray(header=make_header(frame_id))
    msg.poses = [as_pose(g) for g in (goals.tolist() if isinstance(goals, np.ndarray) else goals)]
    return msg


def _code(names: dict[str, int], what: str, value: str) -> int:
    """Return the constant of a name, or ValueError naming the choices."""
    if value not in names:
        raise ValueError(f'{what} must be one of {", ".join(names)}, got {value!r}')
    return names[value]


class TourPlannerClient:
    """
    Client of the ``plan_tour`` and ``plan_fleet`` actions of a ``tsp_mds_planner`` node.

    ``name`` and ``fleet_name`` resolve like any action name (relative to ``node``'s
    namespace); for a planner in another namespace pass e.g. ``'/robot1/plan_tour'`` and
    ``'/robot1/plan_fleet'``.
    """

    def __init__(self, node: Node, name: str = PLAN_TOUR, fleet_name: str = PLAN_FLEET) -> None:
        """Create the action clients on ``node``."""
        self._node = node
        self._client = ActionClient(node, PlanTourAction, name, **action_qos())
        self._fleet_client = ActionClient(node, PlanFleetAction, fleet_name, **action_qos())
        self._goal_handle: Any = None
        # Spins the node in plan() when no executor holds it (see _wait).
        self._executor = SingleThreadedExecutor(context=node.context)

    def wait_for_server(self, timeout: float | None = None, *, fleet: bool = False) -> bool:
        """
        Wait until the planner's ``plan_tour`` action server is there; False on timeout.

        With ``fleet``: ``plan_fleet``'s.
        """
        client = self._fleet_client if fleet else self._client
        return client.wait_for_server(timeout_sec=timeout)

    def goal(self, goals: Any, *, start: Any = None, start_at_first_goal: bool = False,
             end_mode: str = 'closed', end: Any = None, refine: str = '',
             unreachable: str = 'default', timeout: float = 0.0, frame_id: str = '',
             keep_goal_orientations: bool = False) -> Any:
        """Return the ``PlanTour`` goal message of the arguments (see :meth:`plan`)."""
        if start is not None and start_at_first_goal:
            raise ValueError('give start or start_at_first_goal=True, not both')
        _code(END_MODE_CODES, 'end_mode', end_mode)
        _code(UNREACHABLE_CODES, 'unreachable', unreachable)
        if (end is not None) != (end_mode == 'fixed'):
            raise ValueError("end is given exactly when end_mode is 'fixed'")
        msg = PlanTourAction.Goal()
        msg.goals = as_pose_array(goals, frame_id)
        msg.use_start = start is not None
        if start is not None:
            msg.start = as_pose(start)
        msg.start_at_first_goal = bool(start_at_first_goal)
        msg.end_mode = END_MODE_CODES[end_mode]
        if end is not None:
            msg.end = as_pose(end)
        msg.refine = refine
        msg.unreachable = UNREACHABLE_CODES[unreachable]
        msg.timeout = float(timeout)
        msg.keep_goal_orientations = bool(keep_goal_orientations)
        return msg

    def fleet_goal(self, goals: Any, starts: Any, *, end_modes: Any = (), ends: Any = (),
                   objective: str = 'minmax', refine: str = '', unreachable: str = 'default',
                   timeout: float = 0.0, frame_id: str = '') -> Any:
        """Return the ``PlanFleet`` goal message of the arguments (see :meth:`plan_fleet`)."""
        msg = PlanFleetAction.Goal()
        msg.goals = as_pose_array(goals, frame_id)
        msg.starts = [as_pose(s) for s in starts]
        msg.end_modes = [_code(END_MODE_CODES, 'end_modes entry', m) for m in end_modes]
        # Only the fixed ends are read: None stands for "no end" in the other entries.
        msg.ends = [Pose() if e is None else as_pose(e) for e in ends]
        msg.objective = _code(OBJECTIVE_CODES, 'objective', objective)
        msg.refine = refine
        msg.unreachable = _code(UNREACHABLE_CODES, 'unreachable', unreachable)
        msg.timeout = float(timeout)
        return msg

    def plan_async(self, goals: Any, *, feedback: Callable[[Any], None] | None = None,
                   **options: Any) -> Future:
        """
        Send a goal; return a future of its ``PlanTour.Result``.

        ``feedback(msg)`` receives each ``PlanTour.Feedback`` (state, progress, best_length).
        The other arguments are those of :meth:`plan`. The future holds an exception if the
        server refused the goal.
        """
        return self._send(self._client, self.goal(goals, **options), feedback)

    def plan_fleet_async(self, goals: Any, starts: Any, *,
                         feedback: Callable[[Any], None] | None = None,
                         **options: Any) -> Future:
        """
        Send a fleet's goal; return a future of its ``PlanFleet.Result``.

        ``feedback`` and the other arguments as for :meth:`plan_fleet`; an exception if the server
        refused the goal.
        """
        return self._send(self._fleet_client, self.fleet_goal(goals, starts, **options),
                          feedback)

    def _send(self, client: ActionClient, goal: Any,
              feedback: Callable[[Any], None] | None) -> Future:
        """
        Send ``goal`` on ``client`` (from the executor's thread if one holds the node).

        A future of its result.
        """
        done = Future()

        def on_result(future: Future) -> None:
            done.set_result(future.result().result)

        def on_goal(future: Future) -> None:
            handle = future.result()
            if not handle.accepted:
                done.set_exception(RuntimeError('the planner refused the goal'))
                return
            self._goal_handle = handle
            handle.get_result_async().add_done_callback(on_result)

        def send() -> None:
            sent = client.send_goal_async(
                goal, feedback_callback=None if feedback is None else (
                    lambda m: feedback(m.feedback)))
            sent.add_done_callback(on_goal)

        executor = self._holding_executor()
        if executor is None:
            send()  # nothing spins the node meanwhile: plan() spins it after this
        else:
            # rclpy's ActionClient records a goal only after sending it, without a lock: an
            # executor spinning in another thread may take the response in between and drop
            # it ("Ignoring unexpected goal response"), and the goal would never complete. So
            # the goal is sent from the executor's thread.
            executor.create_task(send)
        return done

    def _holding_executor(self) -> Any:
        """
        Return the executor that holds the node, or None.

        ``node.executor`` alone does not tell: rclpy's ``spin_until_future_complete`` removes
        the node from the executor when it returns but leaves ``node.executor`` set, so the
        executor is asked whether it still holds the node.
        """
        executor = self._node.executor
        if executor is None or self._node not in executor.get_nodes():
            return None
        return executor

    def plan(self, goals: Any, *, start: Any = None, start_at_first_goal: bool = False,
             end_mode: str = 'closed', end: Any = None, refine: str = '',
             unreachable: str = 'default', timeout: float = 0.0, frame_id: str = '',
             keep_goal_orientations: bool = False,
             feedback: Callable[[Any], None] | None = None, wait: float | None = None) -> Any:
        """
        Plan a tour and return the ``PlanTour.Result`` (None if ``wait`` s passed first).

        Parameters
        ----------
        goals:
            A ``PoseArray``, ``Pose``s, or ``(x, y)`` / ``(x, y, yaw)`` rows.
        start:
            Where the tour begins (``Pose``, ``(x, y)`` or ``(x, y, yaw)``, not a goal), or
            None: at the robot's current pose, as the planner finds it (TF, else its
            ``robot_pose_topic``; NO_ROBOT_POSE without one).
        start_at_first_goal:
            Begin at the first goal instead (not with ``start``).
        end_mode, end:
            ``'closed'`` (back to the start), ``'open'`` (end at the best goal) or
            ``'fixed'`` (end at ``end``).
        refine:
            Refine mode for this request ('' = the node's parameter).
        unreachable:
            ``'default'`` (the node's parameter), ``'reject'`` or ``'skip'``.
        timeout:
            Seconds the request may wait for a map to plan on (0 = the node's map_wait_timeout).
        frame_id:
            Frame of goals given as rows ('' = the map frame); ``start`` and ``end`` are in the
            goals' frame.
        keep_goal_orientations:
            The result's ``waypoints`` keep the goals' orientations instead of facing along
            the path towards the next waypoint.
        feedback:
            Called with each ``PlanTour.Feedback``.
        wait:
            Seconds to wait for the result (None: until it comes).

        If no executor holds ``node`` (the plain use: a node created and never added to an
        executor, as after ``rclpy.spin_until_future_complete``), this spins it until the
        result is there; if one does, that executor must be spinning in another thread, and
        this waits for it. Either way ``wait`` bounds the call, and a shutdown of the context
        ends it (returning None). Do not call it from a callback of a single-threaded executor
        that holds ``node``: use :meth:`plan_async` there.

        """
        future = self.plan_async(goals, start=start, start_at_first_goal=start_at_first_goal,
                                 end_mode=end_mode, end=end, refine=refine,
                                 unreachable=unreachable, timeout=timeout, frame_id=frame_id,
                                 keep_goal_orientations=keep_goal_orientations,
                                 feedback=feedback)
        return self._wait(future, wait)

    def plan_fleet(self, goals: Any, starts: Any, *, end_modes: Any = (), ends: Any = (),
                   objective: str = 'minmax', refine: str = '', unreachable: str = 'default',
                   timeout: float = 0.0, frame_id: str = '',
                   feedback: Callable[[Any], None] | None = None,
                   wait: float | None = None) -> Any:
        """
        Plan the tours of k robots and return the ``PlanFleet.Result``.

        None if ``wait`` s passed first.

        Parameters
        ----------
        goals:
            As for :meth:`plan`.
        starts:
            One start per robot (``Pose``, ``(x, y)`` or ``(x, y, yaw)``), in the goals' frame.
        end_modes:
            Per robot ``'closed'``, ``'open'`` or ``'fixed'``; empty: every tour closed.
        ends:
            Per robot its end (as ``starts``; None where the end mode is not fixed), or empty
            when no end mode is fixed.
        objective:
            ``'minmax'`` (the longest tour as short as possible) or ``'minsum'``.
        refine, unreachable, timeout, frame_id, feedback, wait:
            As for :meth:`plan` (``feedback`` gets each ``PlanFleet.Feedback``).

        The executor is handled as by :meth:`plan`.

        """
        future = self.plan_fleet_async(goals, starts, end_modes=end_modes, ends=ends,
                                       objective=objective, refine=refine,
                                       unreachable=unreachable, timeout=timeout,
                                       frame_id=frame_id, feedback=feedback)
        return self._wait(future, wait)

    def _wait(self, future: Future, wait: float | None) -> Any:
        """
        Return the future's result once done, or None after ``wait`` s or a shutdown.

        If an executor holds the node (spinning in another thread), it delivers the result and
        this only waits; if none does, this spins the node in a private executor until the
        result is there.
        """
        if self._holding_executor() is None:
            rclpy.spin_until_future_complete(self._node, future, executor=self._executor,
                                             timeout_sec=wait)
        else:
            # Short slices, so a shutdown of the context (SIGINT, SIGTERM) ends the wait too.
            deadline = None if wait is None else time.monotonic() + max(wait, 0.0)
            finished = threading.Event()
            future.add_done_callback(lambda _: finished.set())
            while not finished.is_set() and self._node.context.ok():
                left = WAIT_SLICE if deadline is None else min(
                    WAIT_SLICE, deadline - time.monotonic())
                if left <= 0.0:
                    break
                finished.wait(left)
        return future.result() if future.done() else None

    def cancel(self) -> None:
        """Cancel the last goal sent, tour or fleet (its result then has error_code CANCELED)."""
        if self._goal_handle is not None:
            self._goal_handle.cancel_goal_async()


__all__ = ['as_pose', 'as_pose_array', 'END_MODE_CODES', 'OBJECTIVE_CODES', 'TourPlannerClient',
           'UNREACHABLE_CODES']
