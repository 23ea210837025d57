"""
PlannerService, the ROS-free scheduler.

The map life cycle, lanes, queue bounds, replan, timeouts, cancel, stop.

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
from tsp_mds_planner.service import (ErrorCode, FleetPlan, GridSource, MapState, Overflow,
                                     PlannerService, PlanRequest, PolygonSource,
                                     SMALL_REQUEST_GOALS)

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
    """Wait until ``count`` maps have been put in service (the last one still is)."""
    deadline = threading.Event()
    for _ in range(int(WAIT / 0.01)):
        if len(service.ready) >= count and service.planner is service.ready[-1]:
            return service.ready[-1]
        deadline.wait(0.01)
    raise AssertionError(f'{len(service.ready)} of {count} maps became ready')


def wait_for(condition):
    """Poll ``condition`` (bounded) until it holds."""
    pause = threading.Event()
    for _ in range(int(WAIT / 0.01)):
        if condition():
            return
        pause.wait(0.01)
    raise AssertionError('condition not reached')


def refining_signal():
    """Return an event set once a request refines, and the progress callback that sets it."""
    event = threading.Event()

    def progress(state, fraction, best):
        if state == 'refining' and fraction > 0:
            event.set()
    return event, progress


def request(goals=GOALS, **kwargs):
    return PlanRequest(goals=np.asarray(goals, dtype=float), **kwargs)


@pytest.mark.parametrize('stage', STAGES)
def test_newer_map_waits_for_the_running_preparation_in_each_stage(make_service, stage):
    """
    A map submitted during any stage of the previous one does not abandon it.

    The first goes into service, then the newer one.
    """
    service = make_service()
    gate = service.stepped.hold(stage)
    service.submit_map(PolygonSource(SQUARE, BOX))
    assert service.stepped.entered[stage].wait(WAIT)
    assert service.status().map_state == MapState.PRECOMPUTING
    service.submit_map(PolygonSource(SQUARE))  # no obstacle
    gate.set()
    wait_ready(service, 2)
    assert [p.map.num_obstacles for p in service.ready] == [1, 0]
    status = service.status()
    assert status.map_state == MapState.READY and status.preparations == 2
    assert status.coalesced_maps == 0


@pytest.mark.parametrize('stage', STAGES)
def test_parameter_change_supersedes_a_preparation_in_each_stage(make_service, stage):
    """
    A map parameter change during any stage stops that preparation.

    Its result is never used, and the map is prepared again with the new parameters.
    """
    service = make_service()
    gate = service.stepped.hold(stage)
    service.submit_map(PolygonSource(SQUARE, BOX))
    assert service.stepped.entered[stage].wait(WAIT)
    service.configure(map_params=MapParams(robot_radius=0.25))
    gate.set()
    planner = wait_ready(service)
    assert len(service.ready) == 1 and planner.params.robot_radius == 0.25
    assert service.status().preparations == 2


def test_result_finished_after_a_parameter_change_is_discarded(make_service):
    """A preparation that completes after a parameter change is never put in service."""
    service = make_service()
    gate = service.stepped.hold('done')
    service.submit_map(PolygonSource(SQUARE, BOX))
    assert service.stepped.entered['done'].wait(WAIT)
    service.configure(map_params=MapParams(robot_radius=0.25))
    gate.set()
    planner = wait_ready(service)
    assert [p.params.robot_radius for p in service.ready] == [0.25]
    assert planner is service.planner


def test_maps_arriving_during_a_preparation_are_coalesced(make_service):
    """Three new maps during a preparation: the newest is prepared next, the others never."""
    service = make_service()
    gate = service.stepped.hold('MDS')
    service.submit_map(PolygonSource(SQUARE, BOX))
    assert service.stepped.entered['MDS'].wait(WAIT)
    for dx in (1.0, 2.0, 3.0):
        service.submit_map(PolygonSource(SQUARE, ((np.asarray(BOX[0]) + [dx, 0.0]),)))
    gate.set()
    wait_ready(service, 2)
    assert service.ready[1].map.vertices[:, 0].max() == 10.0
    assert np.isclose(service.ready[1].map.input_obstacles[0][:, 0].min(), 7.0)
    status = service.status()
    assert status.preparations == 2 and status.coalesced_maps == 2


def test_unchanged_map_at_a_high_rate_is_not_prepared_again(make_service):
    """
    Copies of the map in service (new stamps) are counted, never prepared.

    The newest stamp is what results report.
    """
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX), stamp=1_000_000_007)
    wait_ready(service)
    for k in range(20):
        service.submit_map(PolygonSource([list(p) for p in SQUARE], (BOX[0],)),
                           stamp=2_000_000_000 + k)
    status = service.status()
    assert status.preparations == 1 and status.unchanged_maps == 20
    assert status.map_stamp == 2_000_000_019 and status.map_state == MapState.READY
    result = service.submit(request()).result(WAIT)
    assert result.ok and result.map_stamp == 2_000_000_019
    bad = service.submit(request([[1, 1], [5, 5]])).result(WAIT)
    assert bad.error_code == ErrorCode.INVALID_GOALS and bad.map_stamp == 0


def test_copy_of_the_map_in_service_cancels_the_map_being_prepared(make_service):
    """A, B, A: the copy of A stops B's preparation; B never goes into service."""
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    gate = service.stepped.hold('MDS')
    service.submit_map(PolygonSource(SQUARE))
    assert service.stepped.entered['MDS'].wait(WAIT)
    service.submit_map(PolygonSource(SQUARE, BOX), stamp=5)
    status = service.status()
    assert status.map_state == MapState.READY and status.map_stamp == 5
    gate.set()
    # A third map proves the order: B would have gone into service before it.
    service.submit_map(PolygonSource(SQUARE, ((np.asarray(BOX[0]) + [1.0, 0.0]),)))
    wait_ready(service, 2)
    assert [p.map.num_obstacles for p in service.ready] == [1, 1]
    assert service.status().coalesced_maps == 1


def test_copy_of_a_rejected_map_is_not_examined_again(make_service):
    """A rejected map republished is not prepared again; the map in service stays."""
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    service.submit_map(PolygonSource(BOWTIE))
    wait_for(lambda: service.status().map_state == MapState.INVALID)
    for _ in range(5):
        service.submit_map(PolygonSource(BOWTIE))
    status = service.status()
    assert status.preparations == 2 and status.unchanged_maps == 5
    assert status.map_state == MapState.INVALID and 'self-intersect' in status.map_error


def test_requests_are_planned_on_the_map_in_service_during_a_preparation(make_service):
    """
    serve_current: requests are answered at once on the map in service.

    This holds while a newer map is held in its preparation.
    """
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX), stamp=7)
    wait_ready(service)
    gate = service.stepped.hold('MDS')
    service.submit_map(PolygonSource(SQUARE), stamp=8)
    assert service.stepped.entered['MDS'].wait(WAIT)
    results = [service.submit(request(map_timeout=60.0)).result(WAIT) for _ in range(3)]
    assert all(r.ok and r.planner.map.num_obstacles == 1 and r.map_stamp == 7
               for r in results), results
    assert not gate.is_set()
    gate.set()
    wait_ready(service, 2)


def test_wait_for_newest_plans_on_the_newest_map_or_times_out_naming_the_policy(
        make_service):
    """
    wait_for_newest: a request waits for the map received before it (or a newer one).

    A short timeout gives TIMEOUT naming the policy.
    """
    service = make_service(service_params=ServiceParams(map_update_policy='wait_for_newest',
                                                        cache_dir=''))
    service.submit_map(PolygonSource(SQUARE, BOX), stamp=7)
    wait_ready(service)
    assert service.submit(request()).result(WAIT).map_stamp == 7
    gate = service.stepped.hold('MDS')
    service.submit_map(PolygonSource(SQUARE), stamp=8)
    assert service.stepped.entered['MDS'].wait(WAIT)
    waiting = service.submit(request(map_timeout=60.0))
    late = service.submit(request(map_timeout=0.05)).result(WAIT)
    assert late.error_code == ErrorCode.TIMEOUT
    assert late.message == ('the newest map was not in service within 0.05 s '
                            '(map_update_policy: wait_for_newest)')
    assert not waiting.done()
    gate.set()
    result = waiting.result(WAIT)
    assert result.ok and result.planner.map.num_obstacles == 0 and result.map_stamp == 8


def test_no_request_starts_on_a_map_built_with_old_parameters(make_service):
    """
    After a map parameter change, a request waits for the map built with it.

    It waits even though the old one is in service.
    """
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    gate = service.stepped.hold('MDS')
    service.configure(map_params=MapParams(robot_radius=0.25))
    assert service.stepped.entered['MDS'].wait(WAIT)
    handle = service.submit(request(map_timeout=60.0))
    gate.set()
    result = handle.result(WAIT)
    assert result.ok and result.planner.params.robot_radius == 0.25


def test_waiting_request_gets_the_rejection_reason_at_once(make_service):
    """
    With no map in service, a rejected map answers the waiting requests with its reason.

    They do not wait for their timeout.
    """
    service = make_service()
    handles = [service.submit(request(map_timeout=600.0)) for _ in range(2)]
    service.submit_map(PolygonSource(BOWTIE))
    for handle in handles:
        result = handle.result(WAIT)
        assert result is not None and result.error_code == ErrorCode.NO_MAP, result
        assert result.message.startswith('no map to plan on: the map was rejected: ')
        assert 'self-intersect' in result.message
    assert service.status().rejected_requests == 2


@pytest.mark.parametrize('fleet', [None, FleetPlan(starts=[[0.5, 0.5], [9.5, 9.5]])],
                         ids=['tours', 'fleets'])
def test_a_small_request_runs_beside_a_large_one(make_service, fleet):
    """
    A small request is answered while a large one is still refining (two lanes).

    A fleet's request is a small or a large one by its goals, as a tour's is.
    """
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    refining, progress = refining_signal()
    goals = np.random.default_rng(0).uniform(0.5, 3.5, size=(SMALL_REQUEST_GOALS + 100, 2))
    large = service.submit(request(goals, progress=progress, tag='large', fleet=fleet,
                                   solver=SolverParams(refine_kicks=10**6)))
    assert refining.wait(WAIT)
    small = service.submit(request(tag='small', fleet=fleet)).result(WAIT)
    assert small is not None and small.ok and (small.fleet is None) == (fleet is None)
    assert not large.done(), 'the large request (a million kicks) was still refining'
    large.cancel()
    assert large.result(WAIT).error_code == ErrorCode.CANCELED


def test_ordered_requests_are_answered_in_arrival_order_across_lanes(make_service):
    """
    A small ordered request after a large ordered one is answered after it.

    An unordered small one overtakes both.
    """
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    done = Recorder()
    refining, progress = refining_signal()
    goals = np.random.default_rng(1).uniform(0.5, 3.5, size=(SMALL_REQUEST_GOALS + 100, 2))
    large = service.submit(request(goals, tag='large', ordered=True, on_done=done,
                                   progress=progress,
                                   solver=SolverParams(refine_kicks=3000)))
    assert refining.wait(WAIT)
    service.submit(request(tag='small ordered', ordered=True, on_done=done))
    quick = service.submit(request(tag='small', on_done=done)).result(WAIT)
    assert quick.ok and not large.done()
    assert [r.request.tag for r in done.wait(3)] == ['small', 'large', 'small ordered']


def test_replan_only_when_the_content_changed(make_service):
    """Unchanged copies re-plan nothing; a new map re-plans the last request exactly once."""
    service = make_service()
    done = Recorder()
    service.submit_map(PolygonSource(SQUARE, BOX))
    service.submit(request(replan=True, ordered=True, on_done=done))
    done.wait(1)
    for _ in range(5):
        service.submit_map(PolygonSource(SQUARE, BOX))
    service.submit_map(PolygonSource(SQUARE))
    second = done.wait(2)[1]
    assert second.replanned and second.planner.map.num_obstacles == 0
    marker = service.submit(request(tag='marker', ordered=True, on_done=done)).result(WAIT)
    assert marker.ok
    assert [r.request.tag for r in done.wait(3)] == [None, None, 'marker']


def test_oversized_grid_is_refused_unread_and_not_kept(make_service):
    """
    A grid beyond the cell limit is rejected without reading it; the map in service stays.

    The service keeps no reference to it.
    """
    import gc
    import weakref
    from tsp_mds_planner.io.occupancy_grid import MAX_GRID_CELLS

    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    side = int(MAX_GRID_CELLS ** 0.5) + 1
    huge = np.zeros((side, side), dtype=np.int8)  # calloc'd: untouched pages cost nothing
    ref = weakref.ref(huge)
    service.submit_map(GridSource(huge, 0.05))
    del huge
    gc.collect()
    assert ref() is None, 'the refused grid is still referenced'
    status = service.status()
    assert status.map_state == MapState.INVALID
    assert status.map_error == f'occupancy grid {side}x{side}: more than {MAX_GRID_CELLS} cells'
    assert status.preparations == 1 and service.submit(request()).result(WAIT).ok


def test_map_age_counts_from_the_newest_equal_message(make_service):
    """The map age restarts with each unchanged copy."""
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    old = service.status().map_age
    service.submit_map(PolygonSource(SQUARE, BOX))
    assert 0.0 <= service.status().map_age <= old + 1e-9


def test_requests_wait_for_the_map_and_are_answered_in_order(make_service):
    """Ordered requests queued before a map is ready are answered in arrival order once it is."""
    service = make_service()
    done = Recorder()
    handles = [service.submit(request(GOALS[:k], tag=k, on_done=done, ordered=True))
               for k in (3, 4, 5)]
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
    handles = [service.submit(request(tag=i, overflow=Overflow.DROP_OLDEST, on_done=done,
                                      ordered=True))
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
    refining, progress = refining_signal()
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


def test_stop_ends_a_preparation_and_plans_in_both_lanes(make_service):
    """
    stop() while a map is prepared and both lanes plan.

    Every thread ends within 1 s and the running requests are CANCELED.
    """
    service = make_service()
    service.submit_map(PolygonSource(SQUARE, BOX))
    wait_ready(service)
    service.stepped.hold('MDS')
    service.submit_map(PolygonSource(SQUARE))
    assert service.stepped.entered['MDS'].wait(WAIT)
    started = threading.Semaphore(0)

    def progress(state, fraction, best):
        if state == 'refining' and fraction > 0:
            started.release()
    rng = np.random.default_rng(4)
    solver = SolverParams(refine_kicks=10**6)
    handles = [service.submit(request(rng.uniform(0.5, 3.5, size=(n, 2)), solver=solver,
                                      progress=progress))
               for n in (SMALL_REQUEST_GOALS + 50, 100)]
    for _ in handles:
        assert started.acquire(timeout=WAIT)
    assert service.stop(1.0)
    assert [h.result(0).error_code for h in handles] == [ErrorCode.CANCELED] * 2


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
    wait_for(lambda: service.status().map_state == MapState.INVALID)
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
    service.submit(request(start=[2, 5], end_mode='fixed', end=[8, 5], on_done=done,
                           ordered=True))
    service.submit(request(end_mode='loop', on_done=done, ordered=True))
    fixed, bad = done.wait(2)
    assert fixed.ok and fixed.tour.end_mode == 'fixed'
    np.testing.assert_allclose(fixed.tour.path[[0, -1]], [[2, 5], [8, 5]])
    assert bad.error_code == ErrorCode.INVALID_GOALS and 'end_mode' in bad.message


def test_a_fleet_request_is_planned_by_plan_fleet_and_its_limits_apply(make_service):
    """
    A request with a FleetPlan gets plan_fleet's tours (every goal once, from each start).

    The status counts its goals and shows its makespan, and max_robots and a bad end_modes length
    are INVALID_GOALS.
    """
    service = make_service(solver_params=SolverParams(max_robots=2))
    done = Recorder()
    service.submit_map(PolygonSource(SQUARE, BOX))
    starts = [[2, 5], [8, 5]]
    service.submit(request(fleet=FleetPlan(starts=starts, end_modes=('closed', 'open')),
                           on_done=done, ordered=True))
    service.submit(request(fleet=FleetPlan(starts=[[2, 5]] * 3), on_done=done, ordered=True))
    service.submit(request(fleet=FleetPlan(starts=starts, end_modes=('open',)), on_done=done,
                           ordered=True))
    fleet, many, modes = done.wait(3)
    assert fleet.ok and fleet.tour is None and fleet.fleet is not None
    tours = fleet.fleet.tours
    assert sorted(np.concatenate([t.order for t in tours]).tolist()) == list(range(len(GOALS)))
    np.testing.assert_allclose([t.path[0] for t in tours], starts)
    assert [t.end_mode for t in tours] == ['closed', 'open']
    assert (many.error_code, many.message) == (ErrorCode.INVALID_GOALS,
                                               '3 robots, more than max_robots=2')
    assert modes.error_code == ErrorCode.INVALID_GOALS
    assert modes.message == 'end_modes has 1 entries for 2 robots'
    status = service.status()
    assert status.answered_requests == 1 and status.rejected_requests == 2
    service.submit(request(fleet=FleetPlan(starts=starts), on_done=done))
    (*_, last) = done.wait(4)
    status = service.status()
    assert last.ok and status.last_goals == len(GOALS)
    assert status.last_length == pytest.approx(last.fleet.makespan)


def test_a_robot_start_outside_the_free_space_is_named_as_the_robots_pose(make_service):
    """
    A start from the robot's pose that cannot be used is named as the robot's pose and source.

    The source is start_source; a plain start keeps the planner's words.
    """
    service = make_service()
    done = Recorder()
    service.submit_map(PolygonSource(SQUARE, BOX))
    service.submit(request(start=[5, 5], start_source='topic /amcl_pose', on_done=done,
                           ordered=True))
    service.submit(request(start=[5, 5], on_done=done, ordered=True))
    robot, plain = done.wait(2)
    assert robot.error_code == plain.error_code == ErrorCode.INVALID_GOALS
    assert robot.message == ("the robot's pose (5, 5) from topic /amcl_pose is outside the "
                             'free space')
    assert plain.message == 'start (5, 5) is outside the free space'


def test_a_refused_request_is_answered_counted_and_shown(make_service):
    """
    refuse() answers at once and is counted and shown like a rejection by the service.

    on_done gets the code and message at once, and the status counts and shows it (no map needed).
    """
    service = make_service()
    done = Recorder()
    handle = service.refuse(request(on_done=done), ErrorCode.NO_ROBOT_POSE, 'no robot pose (x)')
    (result,) = done.wait(1)
    assert handle.done() and handle.result() is result
    assert (result.error_code, result.message) == (ErrorCode.NO_ROBOT_POSE, 'no robot pose (x)')
    status = service.status()
    assert status.rejected_requests == 1 and status.last_error == ErrorCode.NO_ROBOT_POSE
    assert status.last_request == 'rejected: no robot pose (x)' and not status.healthy
    assert status.last_goals == len(GOALS)


def test_overrides_apply_to_one_request_and_bad_ones_are_invalid_goals(make_service):
    """A request's overrides change its solver parameters only; a bad value is INVALID_GOALS."""
    service = make_service(solver_params=SolverParams(refine='geodesic'))
    done = Recorder()
    service.submit_map(PolygonSource(SQUARE, BOX))
    goals = np.random.default_rng(2).uniform(0.5, 3.5, size=(40, 2))
    service.submit(request(goals, overrides={'refine': 'none'}, on_done=done, ordered=True))
    service.submit(request(goals, on_done=done, ordered=True))
    service.submit(request(goals, overrides={'refine': 'best'}, on_done=done, ordered=True))
    plain, refined, bad = done.wait(3)
    assert 'goal_distances' not in plain.tour.timings
    assert 'goal_distances' in refined.tour.timings
    assert bad.error_code == ErrorCode.INVALID_GOALS and 'refine' in bad.message


def test_concurrent_plans_in_both_lanes_equal_sequential_ones(make_service):
    """
    Requests planned two at a time on one map give the tours they give one at a time.

    Both lanes plan on one map, exactly as one at a time: planning shares no mutable state.
    """
    service = make_service()
    # Two rooms (two components), so several prepared geometries are queried at once.
    service.submit_map(PolygonSource(SQUARE, (BOX[0], [[4.8, -1], [5.2, -1], [5.2, 11],
                                                       [4.8, 11]])))
    planner = wait_ready(service)
    rng = np.random.default_rng(9)
    requests = []
    for k in range(24):
        n = int(rng.integers(5, 40)) if k % 2 else int(rng.integers(SMALL_REQUEST_GOALS + 1,
                                                                    SMALL_REQUEST_GOALS + 60))
        goals = np.column_stack([rng.uniform(0.2, 4.6, n), rng.uniform(0.2, 9.8, n)])
        goals = goals[planner.map.component_of(goals) == planner.map.component_of(goals[:1])[0]]
        requests.append(request(goals, solver=SolverParams(refine_kicks=200, seed=k)))
    handles = [service.submit(r) for r in requests]
    results = [h.result(WAIT) for h in handles]
    for r, result in zip(requests, results):
        assert result is not None and result.ok, result
        alone = planner.plan(r.goals, r.solver)
        np.testing.assert_array_equal(result.tour.order, alone.order)
        assert result.tour.length == alone.length


def test_a_bug_in_the_preparation_is_internal_with_its_message():
    """
    A preparation that raises a non-input error answers waiting requests INTERNAL.

    The answer has the error's text; the service keeps serving the next map.
    """
    calls = []

    def broken(pmap, params, *, progress, cancelled):
        calls.append(pmap)
        if len(calls) == 1:
            raise RuntimeError('boom')
        return TourPlanner.precompute(pmap, params)
    service = PlannerService(service_params=ServiceParams(cache_dir=''), precompute=broken,
                             on_event=lambda level, text: None)
    try:
        waiting = service.submit(request(map_timeout=600.0))
        service.submit_map(PolygonSource(SQUARE, BOX))
        result = waiting.result(WAIT)
        assert result is not None and result.error_code == ErrorCode.INTERNAL
        assert result.message == ('no map to plan on: the map was rejected: internal error: '
                                  "RuntimeError('boom')")
        assert service.status().map_state == MapState.INVALID
        service.submit_map(PolygonSource(SQUARE))
        assert service.submit(request(map_timeout=600.0)).result(WAIT).ok
    finally:
        assert service.stop(1.0)
