"""``TourPlannerClient``: call a ``tsp_mds_planner`` node's ``plan_tour`` action from Python.

In the style of nav2_simple_commander: wrap a node you own, then ``plan`` (blocking) or
``plan_async`` (a future)::

    node = rclpy.create_node('inspection')
    planner = TourPlannerClient(node)
    result = planner.plan([[1, 1], [9, 1], [5, 5]], end_mode='open')   # from the robot's pose
    if result.error_code == result.NONE:
        print(list(result.order), result.length)   # result.waypoints: for FollowWaypoints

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
from .plan_tour import action_qos, END_MODES, PLAN_TOUR, PlanTourAction

#: ``end_mode`` names accepted by :meth:`TourPlannerClient.plan` and their constants.
END_MODE_CODES = {name: code for code, name in END_MODES.items()}
#: ``unreachable`` names and their constants ('default' = the node's parameter).
UNREACHABLE_CODES = {'default': 0, 'reject': 1, 'skip': 2}
#: Seconds between checks for a shutdown while plan() waits for another thread's executor.
WAIT_SLICE = 0.1


def as_pose(value: Any) -> Pose:
    """A ``Pose`` from a ``Pose``, ``(x, y)`` or ``(x, y, yaw)``."""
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
    """A ``PoseArray`` from a ``PoseArray``, a sequence of ``Pose``s or (n, 2) / (n, 3) rows."""
    if isinstance(goals, PoseArray):
        return goals
    msg = PoseArray(header=make_header(frame_id))
    msg.poses = [as_pose(g) for g in (goals.tolist() if isinstance(goals, np.ndarray) else goals)]
    return msg


class TourPlannerClient:
    """Client of the ``plan_tour`` action of a ``tsp_mds_planner`` node.

    ``name`` resolves like any action name (relative to ``node``'s namespace); for a planner
    in another namespace pass e.g. ``'/robot1/plan_tour'``.
    """

    def __init__(self, node: Node, name: str = PLAN_TOUR) -> None:
        """Create the action client on ``node``."""
        self._node = node
        self._client = ActionClient(node, PlanTourAction, name, **action_qos())
        self._goal_handle: Any = None
        # Spins the node in plan() when no executor holds it (see _wait).
        self._executor = SingleThreadedExecutor(context=node.context)

    def wait_for_server(self, timeout: float | None = None) -> bool:
        """Wait until the planner's action server is there; False on timeout."""
        return self._client.wait_for_server(timeout_sec=timeout)

    def goal(self, goals: Any, *, start: Any = None, start_at_first_goal: bool = False,
             end_mode: str = 'closed', end: Any = None, refine: str = '',
             unreachable: str = 'default', timeout: float = 0.0, frame_id: str = '',
             keep_goal_orientations: bool = False) -> Any:
        """The ``PlanTour`` goal message of the arguments (see :meth:`plan`)."""
        if start is not None and start_at_first_goal:
            raise ValueError('give start or start_at_first_goal=True, not both')
        if end_mode not in END_MODE_CODES:
            raise ValueError(f'end_mode must be one of {", ".join(END_MODE_CODES)}, '
                             f'got {end_mode!r}')
        if unreachable not in UNREACHABLE_CODES:
            raise ValueError(f'unreachable must be one of {", ".join(UNREACHABLE_CODES)}, '
                             f'got {unreachable!r}')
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

    def plan_async(self, goals: Any, *, feedback: Callable[[Any], None] | None = None,
                   **options: Any) -> Future:
        """Send a goal; return a future of its ``PlanTour.Result``.

        ``feedback(msg)`` receives each ``PlanTour.Feedback`` (state, progress, best_length).
        The other arguments are those of :meth:`plan`. The future holds an exception if the
        server refused the goal.
        """
        done = Future()
        goal = self.goal(goals, **options)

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
            sent = self._client.send_goal_async(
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
        """The executor that holds the node, or None.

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
        """Plan a tour and return the ``PlanTour.Result`` (None if ``wait`` s passed first).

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

    def _wait(self, future: Future, wait: float | None) -> Any:
        """The future's result once done, or None after ``wait`` s or a shutdown.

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
        """Cancel the last goal sent (its result then has error_code CANCELED)."""
        if self._goal_handle is not None:
            self._goal_handle.cancel_goal_async()


__all__ = ['as_pose', 'as_pose_array', 'END_MODE_CODES', 'TourPlannerClient',
           'UNREACHABLE_CODES']
