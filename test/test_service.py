"""PlannerService, the ROS-free scheduler: supersede, queue bounds, replan, timeouts, cancel, stop.

The precompute is injected: it walks through the real stage names, can be held at any stage by
an event, polls the service's cancellation while held, and returns a real (tiny) precompute.
No test sleeps to show that something did not happen; waits are bounded event waits.
"""

import threading

import numpy as np
import pytest

from tsp_mds_planner import MapParams, SolverParams, TourPlanner
from tsp_mds_planner.errors import PrecomputeCancelled
from tsp_mds_planner.params import ServiceParams
from tsp_mds_planner.planner import STAGES
from tsp_mds_planner.service import (ErrorCode, GridSource, MapState, Overflow, PlannerService,
                                     PlanRequest, PolygonSource)

WAIT = 20.0
SQUARE = [[0, 0], [10, 0], [10, 10], [0, 10]]
BOX = [[[4, 4], [6, 4], [6, 6], [4, 6]]]
GOALS = [[1, 1], [9, 1], [9, 9], [1, 9], [5, 8]]
BOWTIE = [[0, 0], [10, 10], [10, 0], [0, 10]]


class SteppedPrecompute:
    """A precompute that reports every stage and can be held before any of them."""

    def __init__(self):
        self.entered = {stage: threading.Event() for stage in (*STAGES, 'done')}
        self.gates: dict[str, threading.Event] = {}
        self.maps = []

    def hold(self, stage):
        """Hold the next precompute before ``stage`` until the returned event is set."""
        self.entered[stage].clear()
        gate = self.gates[stage] = threading.Event()
        return gate

    def __call__(self, pmap, params, *, progress, cancelled):
        self.maps.append(pmap)
        for stage in (*STAGES, 'done'):
            self.entered[stage].set()
            gate = self.gates.get(stage)
            while gate is not None and not gate.wait(0.005):
                if cancelled():
                    raise PrecomputeCancelled(f'cancelled before {stage}')
            if stage == 'done':
                break  # no poll after the last stage: the service itself must discard it
            if cancelled():
                raise PrecomputeCancelled(f'cancelled after {stage}')
            progress(stage, 0.0, {})
        return TourPlanner.precompute(pmap, params)


class Recorder:
    """Collects results in the order the service delivers them."""

    def __init__(self):
        self.results = []
        self.lock = threading.Lock()
        self.changed = threading.Condition(self.lock)

    def __call__(self, result):
        with self.changed:
            self.results.append(result)
            self.changed.notify_all()

    def wait(self, count):
        with self.changed:
            assert self.changed.wait_for(lambda: len(self.results) >= count, WAIT), \
                f'{len(self.results)} of {count} results'
            return list(self.results)


@pytest.fixture
def make_service():
    """Build services with a stepped precompute; stop them all at the end."""
    made = []

    def make(**kwargs):
        stepped = SteppedPrecompute()
        ready = []
        ready_event = threading.Event()

        def on_map_ready(planner):
            ready.append(planner)
            ready_event.set()

        service_params = kwargs.pop('service_params', ServiceParams(cache_dir=''))
        service = PlannerService(service_params=service_params, precompute=stepped,
                                 on_map_ready=on_map_ready, **kwargs)
        service.stepped, service.ready, service.ready_event = stepped, ready, ready_event
        made.append(service)
        return service
    yield make
    for service in made:
        assert service.stop(1.0), 'service threads did not stop within 1 s'


def wait_ready(service, count=1):
    """Wait until ``count`` maps have been put in service."""
    deadline = threading.Event()
    for _ in range(int(WAIT / 0.01)):
        if len(service.ready) >= count:
            return service.ready[-1]
        deadline.wait(0.01)
    raise AssertionError(f'{len(service.ready)} of {count} maps became ready')


def request(goals=GOALS, **kwargs):
    return PlanRequest(goals=np.asarray(goals, dtype=float), **kwargs)


@pytest.mark.parametrize('stage', STAGES)
def test_newer_map_supersedes_a_precompute_in_each_stage(make_service, stage):
    """A map submitted during any stage of the previous one replaces it; the old is never used."""
    service = make_service()
    gate = service.stepped.hold(stage)
    service.submit_map(PolygonSource(SQUARE, BOX))
    assert service.stepped.entered[stage].wait(WAIT)
    assert service.status().map_state == MapState.PRECOMPUTING
    service.submit_map(PolygonSource(SQUARE))  # no obstacle
    gate.set()
    planner = wait_ready(service)
    assert planner.map.num_obstacles == 0
    assert len(service.ready) == 1 and service.status().map_state == MapState.READY


def test_result_finished_after_supersede_is_discarded(make_service):
    """A precompute that completes after a newer map arrived is never put in service."""
    service = make_service()
    gate = service.stepped.hold('done')
    service.submit_map(PolygonSource(SQUARE, BOX))
    assert service.stepped.entered['done'].wait(WAIT)
    service.submit_map(PolygonSource(SQUARE))
    gate.set()
    planner = wait_ready(service)
    assert [p.map.num_obstacles for p in service.ready] == [0]
    assert planner is service.planner


def test_requests_wait_for_the_map_and_are_answered_in_order(make_service):
    """Requests queued before a map is ready are answered in arrival order once it is."""
    service = make_service()
    done = Recorder()
    handles = [service.submit(request(GOALS[:k], tag=k, on_done=done)) for k in (3, 4, 5)]
    assert service.status().pending_requests == 3
    service.submit_map(PolygonSource(SQUARE, BOX))
    results = done.wait(3)
    assert [r.request.tag for r in results] == [3, 4, 5]
    assert all(r.ok and sorted(r.tour.order) == list(range(r.request.tag)) for r in results)
    assert [h.result(0).tour.order[0] for h in handles] == [0, 0, 0]
    assert service.status().answered_requests == 3


def test_full_queue_drops_the_oldest_droppable_request(make_service):
    """With no map, a full queue drops its oldest topic request as BUSY and keeps the newest."""
    service = make_service(service_params=ServiceParams(max_pending_requests=3, cache_dir=''))
    done = Recorder()
    handles = [service.submit(request(tag=i, overflow=Overflow.DROP_OLDEST, on_done=done))
               for i in range(5)]
    assert [h.done() for h in handles] == [True, True, False, False, False]
    assert [h.result(0).error_code for h in handles[:2]] == [ErrorCode.BUSY] * 2
    assert service.status().dropped_requests == 2
    service.submit_map(PolygonSource(SQUARE, BOX))
    results = done.wait(5)
    assert [r.request.tag for r in results if r.ok] == [2, 3, 4]


def test_full_queue_refuses_a_service_request_with_busy(make_service):
    """A request that asks to be refused when the queue is full is answered BUSY at once."""
    service = make_service(service_params=ServiceParams(max_pending_requests=2, cache_dir=''))
    first = [service.submit(request()) for _ in range(2)]
    refused = service.submit(request(overflow=Overflow.REJECT))
    assert refused.done() and refused.result(0).error_code == ErrorCode.BUSY
    assert not any(h.done() for h in first)


def test_no_map_and_not_ready_map_time_out_with_their_codes(make_service):
    """Without any map a request times out as NO_MAP; with a map still precomputing, TIMEOUT."""
    service = make_service()
    no_map = service.submit(request(map_timeout=0.05)).result(WAIT)
    assert no_map.error_code == ErrorCode.NO_MAP, no_map
    gate = service.stepped.hold('MDS')
    service.submit_map(PolygonSource(SQUARE, BOX))
    late = service.submit(request(map_timeout=0.05)).result(WAIT)
    assert late.error_code == ErrorCode.TIMEOUT, late
    gate.set()
    wait_ready(service)


def test_cancel_of_a_queued_request_answers_it_at_once(make_service):
    """A queued request that is cancelled is answered CANCELED without waiting for a map."""
    service = make_service()
    handle = service.submit(request())
    handle.cancel()
    assert handle.done() and handle.result(0).error_code == ErrorCode.CANCELED
    assert service.status().pending_requests == 0


def test_cancel_reaches_a_running_refinement(make_service):
    """A request cancelled while it refines returns CANCELED from inside the local search."""
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    refining = threading.Event()

    def progress(state, fraction, best):
        if state == 'refining' and fraction > 0:
            refining.set()
    goals = np.random.default_rng(0).uniform(0.5, 3.5, size=(300, 2))
    handle = service.submit(request(goals, progress=progress, tag='long',
                                    solver=SolverParams(refine_kicks=10**6)))
    assert refining.wait(WAIT)
    # The status shows the running request's step while it plans.
    status = service.status()
    assert status.planning.startswith('long: refining'), status.planning
    handle.cancel()
    result = handle.result(WAIT)
    assert result.error_code == ErrorCode.CANCELED, result
    assert service.status().planning == ''


def test_stop_during_a_precompute_ends_the_threads(make_service):
    """stop() during a precompute cancels it and the threads end within the timeout."""
    service = make_service()
    service.stepped.hold('MDS')
    service.submit_map(PolygonSource(SQUARE, BOX))
    assert service.stepped.entered['MDS'].wait(WAIT)
    queued = service.submit(request())
    assert service.stop(1.0)
    assert queued.result(0).error_code == ErrorCode.CANCELED
    assert service.ready == []


def test_new_map_replans_the_last_answered_request(make_service):
    """A request that asks for it is answered again, marked replanned, on each new map."""
    service = make_service()
    done = Recorder()
    service.submit_map(PolygonSource(SQUARE, BOX))
    service.submit(request(replan=True, on_done=done))
    first = done.wait(1)[0]
    service.submit_map(PolygonSource(SQUARE))
    second = done.wait(2)[1]
    assert not first.replanned and second.replanned and second.ok
    assert second.planner.map.num_obstacles == 0


def test_invalid_map_keeps_the_map_in_service(make_service):
    """A rejected map is reported as INVALID with its reason; requests use the old map."""
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    service.submit_map(PolygonSource(BOWTIE))
    result = service.submit(request()).result(WAIT)
    status = service.status()
    assert status.map_state == MapState.INVALID and 'self-intersect' in status.map_error
    assert result.ok and result.planner.map.num_obstacles == 1


def test_radius_change_after_an_invalid_map_applies_to_the_map_in_service(make_service):
    """After a rejected map, a robot_radius change re-applies to the map in service."""
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    service.submit_map(PolygonSource(BOWTIE))
    service.configure(map_params=MapParams(robot_radius=0.5))
    result = service.submit(request([[5, 8], [0.2, 0.2]])).result(WAIT)
    assert result.error_code == ErrorCode.INVALID_GOALS, result
    assert 'goals [1] are outside the free space' in result.message
    assert service.planner.params.robot_radius == 0.5 and len(service.ready) == 2


def test_map_in_service_follows_parameters_when_the_newer_map_fails_with_them(make_service):
    """If the map the new parameters were meant for fails, the map in service is rebuilt."""
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    gate = service.stepped.hold(STAGES[0])
    corridor = [[0, 0], [10, 0], [10, 0.6], [0, 0.6]]  # empty once inflated by 0.5
    service.submit_map(PolygonSource(corridor))
    assert service.stepped.entered[STAGES[0]].wait(WAIT)
    service.configure(map_params=MapParams(robot_radius=0.5))
    gate.set()
    planner = wait_ready(service, 2)
    assert planner.params.robot_radius == 0.5 and planner.map.num_obstacles == 1


def test_occupancy_grid_source_is_converted_and_served(make_service):
    """A grid source is converted to polygons in the worker and put in service."""
    service = make_service()
    cells = np.zeros((40, 40), dtype=np.int8)
    cells[15:25, 15:25] = 100
    service.submit_map(GridSource(cells, 0.25, (0.0, 0.0, 0.0), 'map'))
    planner = wait_ready(service)
    assert planner.map.num_obstacles == 1
    assert 'occupancy grid 40x40' in service.status().grid_summary
    result = service.submit(request([[1, 1], [9, 1], [9, 9]])).result(WAIT)
    assert result.ok, result


def test_request_start_and_end_reach_the_planner(make_service):
    """A request's start, end_mode and end shape its tour; a bad end_mode is INVALID_GOALS."""
    service = make_service()
    done = Recorder()
    service.submit_map(PolygonSource(SQUARE, BOX))
    service.submit(request(start=[2, 5], end_mode='fixed', end=[8, 5], on_done=done))
    service.submit(request(end_mode='loop', on_done=done))
    fixed, bad = done.wait(2)
    assert fixed.ok and fixed.tour.end_mode == 'fixed'
    np.testing.assert_allclose(fixed.tour.path[[0, -1]], [[2, 5], [8, 5]])
    assert bad.error_code == ErrorCode.INVALID_GOALS and 'end_mode' in bad.message


def test_overrides_apply_to_one_request_and_bad_ones_are_invalid_goals(make_service):
    """A request's overrides change its solver parameters only; a bad value is INVALID_GOALS."""
    service = make_service(solver_params=SolverParams(refine='geodesic'))
    done = Recorder()
    service.submit_map(PolygonSource(SQUARE, BOX))
    goals = np.random.default_rng(2).uniform(0.5, 3.5, size=(40, 2))
    service.submit(request(goals, overrides={'refine': 'none'}, on_done=done))
    service.submit(request(goals, on_done=done))
    service.submit(request(goals, overrides={'refine': 'best'}, on_done=done))
    plain, refined, bad = done.wait(3)
    assert 'goal_distances' not in plain.tour.timings
    assert 'goal_distances' in refined.tour.timings
    assert bad.error_code == ErrorCode.INVALID_GOALS and 'refine' in bad.message
