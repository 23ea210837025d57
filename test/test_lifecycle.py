"""
The managed node (``lifecycle: true``) over real rclpy and DDS.

It is driven through its ``lifecycle_msgs`` services as nav2_lifecycle_manager drives it
(ChangeState, then GetState to check the state reached; no bond: ``bond_timeout: 0``).
"""

from __future__ import annotations

import math

import pytest

pytest.importorskip('tsp_mds_planner_interfaces',
                    reason='tsp_mds_planner_interfaces is not built (see README, Installing)')

# The ROS imports follow the skip, so they come after pytest (E402, and I100 for this one).
from geometry_msgs.msg import PoseArray  # noqa: E402, I100
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from ros_harness import (DEADLINE, FIRST_DEADLINE, GOALS, OBSTACLES, PlanTourCaller,  # noqa: E402
                         publish_map, SQUARE, start_node, stop_process, tour_request,
                         wait_answer, wait_for, wait_matched, wait_ready)
from tsp_mds_planner import PolygonMap  # noqa: E402
from tsp_mds_planner.ros.messages import GOALS_QOS, xy_to_pose_array  # noqa: E402
from tsp_mds_planner.ros.node import NODE_NAME  # noqa: E402
from tsp_mds_planner.ros.request_servers import INACTIVE_TEXT  # noqa: E402
from tsp_mds_planner.tools.synthetic_maps import sample_goals  # noqa: E402
from tsp_mds_planner_interfaces.srv import PlanTour  # noqa: E402

Response = PlanTour.Response
CONFIGURE, ACTIVATE, DEACTIVATE, CLEANUP = (Transition.TRANSITION_CONFIGURE,
                                            Transition.TRANSITION_ACTIVATE,
                                            Transition.TRANSITION_DEACTIVATE,
                                            Transition.TRANSITION_CLEANUP)


class Manager:
    """
    Plays nav2_lifecycle_manager for one node.

    Each transition is a ChangeState call followed by a GetState call (its LifecycleServiceClient
    does the same).
    """

    def __init__(self, node, name: str) -> None:
        self.change = node.create_client(ChangeState, f'{name}/change_state')
        self.get = node.create_client(GetState, f'{name}/get_state')
        wait_for(lambda: self.change.service_is_ready() and self.get.service_is_ready(),
                 FIRST_DEADLINE, f'the lifecycle services of {name}')

    def _call(self, client, request):
        future = client.call_async(request)
        wait_for(future.done, FIRST_DEADLINE, f'{client.srv_name}')
        return future.result()

    def state(self) -> str:
        return self._call(self.get, GetState.Request()).current_state.label

    def transition(self, transition: int) -> tuple[bool, str]:
        """(ChangeState's success, the state label after it)."""
        reply = self._call(self.change, ChangeState.Request(
            transition=Transition(id=transition)))
        return reply.success, self.state()


def test_transitions_configure_activate_deactivate_cleanup_shutdown(ros):
    """
    Each transition does what Nav2 expects of it, from unconfigured to finalized.

    Unconfigured at start; configure prepares the map but plan_tour answers INACTIVE and goals are
    not subscribed; activate serves; deactivate cancels a goal (INACTIVE) and a topic request in
    flight and answers INACTIVE; cleanup releases everything; configure and activate serve again;
    shutdown ends in finalized.
    """
    node = ros.planner(lifecycle=True, cache_dir='none')
    caller = PlanTourCaller(ros)
    manager = Manager(caller.node, f'{ros.namespace}/{NODE_NAME}')
    assert manager.state() == 'unconfigured'
    assert node.service is None and node.servers == []

    assert manager.transition(CONFIGURE) == (True, 'inactive')
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    wait_for(lambda: node.service.planner is not None, FIRST_DEADLINE,
             'the map prepared while inactive')
    caller.wait_servers()
    reply = caller.call(tour_request(GOALS), timeout=DEADLINE)
    assert (reply.error_code, reply.error_msg) == (Response.INACTIVE, INACTIVE_TEXT)
    result = caller.planner.plan(GOALS, start_at_first_goal=True, wait=DEADLINE)
    assert result.error_code == Response.INACTIVE
    assert not any(s.topic_name.endswith('/goals') for s in node.subscriptions)

    assert manager.transition(ACTIVATE) == (True, 'active')
    assert caller.call(tour_request(GOALS)).error_code == Response.NONE
    assert any(s.topic_name.endswith('/goals') for s in node.subscriptions)

    goals = sample_goals(PolygonMap.from_rings(SQUARE, OBSTACLES).free_space, 3000, seed=4)
    feedback = []
    future = caller.planner.plan_async(goals, start_at_first_goal=True,
                                       feedback=feedback.append)
    wait_for(lambda: any(f.state == 'refining' and math.isfinite(f.best_length)
                         for f in feedback), FIRST_DEADLINE, 'the large goal refining')
    # A topic request waits behind it (3000 goals: the main lane only).
    topic = caller.node.create_publisher(PoseArray, 'goals', GOALS_QOS)
    wait_for(lambda: topic.get_subscription_count() > 0, DEADLINE, 'the goals subscription')
    topic.publish(xy_to_pose_array(goals, 'map'))
    wait_for(lambda: node.service.status().pending_requests == 1, DEADLINE,
             'the topic request queued')
    cancelled = node.service.status().cancelled_requests
    assert manager.transition(DEACTIVATE) == (True, 'inactive')
    wait_for(future.done, DEADLINE, 'the goal in flight to end')
    assert future.result().error_code == Response.INACTIVE
    assert future.result().error_msg.endswith('(deactivated while the request was planned)')
    wait_for(lambda: node.service.status().cancelled_requests == cancelled + 2, DEADLINE,
             'the goal and the topic request cancelled')
    assert node.service.status().pending_requests == 0
    assert caller.call(tour_request(GOALS)).error_code == Response.INACTIVE

    assert manager.transition(CLEANUP) == (True, 'unconfigured')
    assert node.service is None and node.servers == []
    assert not any(s.topic_name.endswith('/polygon_map') for s in node.subscriptions)

    assert manager.transition(CONFIGURE) == (True, 'inactive')
    assert manager.transition(ACTIVATE) == (True, 'active')
    assert caller.call(tour_request(GOALS)).error_code == Response.NONE  # the latched map

    assert manager.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN) == (True, 'finalized')
    assert node.service is None and node.servers == []


def test_a_bad_parameter_fails_configure_until_it_is_set_right(ros, capfd):
    """
    A bad start-up value does not end the process.

    configure fails (back to unconfigured) naming it, and succeeds once the parameter is set to a
    valid value.
    """
    node = ros.planner(lifecycle=True, robot_radius=-1.0)
    probe = ros.probe()
    manager = Manager(probe.node, probe.fqn)
    assert manager.transition(CONFIGURE) == (False, 'unconfigured')
    assert 'configure failed: robot_radius must be in [0, 1000], got -1.0' in \
        capfd.readouterr().err
    (result,) = node.set_parameters([Parameter('robot_radius', value=0.1)])
    assert result.successful, result.reason
    assert manager.transition(CONFIGURE) == (True, 'inactive')
    assert node.service is not None


def test_the_plain_node_has_no_lifecycle_services_and_serves_at_once(ros):
    """Without lifecycle the node offers no lifecycle services and answers the goals topic."""
    probe = ros.probe()
    node = ros.planner()
    assert not any(s.srv_name.endswith('/change_state') for s in node.services)
    probe.publish_map(SQUARE, OBSTACLES)
    wait_ready(probe)
    wait_matched(probe)
    wait_answer(probe, probe.request(GOALS))


def test_executable_as_a_managed_node_under_a_lifecycle_manager(ros, tmp_path):
    """
    The executable with -p lifecycle:=true and a bad start-up value stays up (configure fails).

    Started right, the manager's startup (configure, activate) serves and its shutdown (deactivate,
    cleanup, shutdown) ends in finalized; SIGINT then exits 0.
    """
    caller = PlanTourCaller(ros)
    caller.pub = publish_map(ros, SQUARE, OBSTACLES)
    name = f'{ros.namespace}/{NODE_NAME}'
    bad = start_node(ros, tmp_path / 'bad.log', '-p', 'lifecycle:=true', '-p',
                     'embedding_dim:=abc', '-p', 'cache_dir:=none')
    try:
        manager = Manager(caller.node, name)
        assert manager.transition(CONFIGURE) == (False, 'unconfigured')
        assert bad.poll() is None, 'the process ended on a bad parameter'
    finally:
        code, _ = stop_process(bad)
    output = (tmp_path / 'bad.log').read_text()
    assert code == 0 and "configure failed: embedding_dim must be of type int, got 'abc'" in \
        output, output

    process = start_node(ros, tmp_path / 'node.log', '-p', 'lifecycle:=true', '-p',
                         'cache_dir:=none')
    try:
        manager = Manager(caller.node, name)
        assert manager.transition(CONFIGURE) == (True, 'inactive')
        assert manager.transition(ACTIVATE) == (True, 'active')
        caller.wait_servers()
        assert caller.call(tour_request(GOALS)).error_code == Response.NONE
        assert manager.transition(DEACTIVATE) == (True, 'inactive')
        assert manager.transition(CLEANUP) == (True, 'unconfigured')
        assert manager.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN) == \
            (True, 'finalized')
    finally:
        code, _ = stop_process(process)
    output = (tmp_path / 'node.log').read_text()
    assert code == 0 and 'Traceback' not in output, output
