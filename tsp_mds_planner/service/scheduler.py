"""
PlannerService: maps in, requests in, results out; a preparation thread, two request lanes.

:class:`PlannerService` owns everything between a map message and a published tour that is
not message conversion (the node) or map preparation (:mod:`.maps`):

- **Maps.** :meth:`PlannerService.submit_map` takes a :class:`~.maps.PolygonSource` or a
  :class:`~.maps.GridSource` with its stamp. Its life cycle (received, unchanged, coalesced,
  preparing, in service) is :class:`~.map_lifecycle.MapLifecycle`'s: an unchanged map message is
  not prepared again, at most one preparation runs and at most one newer map waits (the
  newest), and a running preparation is not abandoned for a newer map message. A map that is
  rejected is reported and the previous map stays in service. A change of the map or grid
  parameters supersedes the running preparation at once and re-applies to the newest map, and
  no request starts on a map built with other parameters.
- **Requests.** :meth:`PlannerService.submit` queues a :class:`~.requests.PlanRequest` and
  returns a :class:`~.requests.RequestHandle` (cancel, progress, result). Requests are planned
  on the map in service at once, while a newer map is being prepared beside them
  (``map_update_policy: serve_current``), or on the newest map message received before them
  or a newer one (``wait_for_newest``). Only a request without such a map waits: at most
  ``max_pending_requests`` of them, a full queue drops the oldest droppable request or refuses
  the new one with :attr:`~.requests.ErrorCode.BUSY`, as the request asks, and a request may
  bound its wait (``map_timeout``). When the map they wait for is rejected and no other is
  coming, waiting requests are answered with the reason at once. A request may ask to be
  re-planned when a map with new content goes into service.
- **Status.** :meth:`PlannerService.status` returns a :class:`PlannerStatus` snapshot;
  ``on_status`` is called after every change.

Threads: one preparation thread; two request lanes, ``main`` (any request) and ``small``
(requests of at most :data:`SMALL_REQUEST_GOALS` goals), so a small request does not wait
behind a large one; ordered requests (the topic path) are answered in arrival order whatever
their lane; a watchdog expires requests whose wait for a map timed out. The heavy kernels
release the GIL, so the lanes, the preparation and the callers' threads (a ROS executor) run
side by side, and cancellation is polled inside the long stages, so :meth:`stop`, a parameter
change and a cancel take effect within a fraction of a second.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field, replace
import logging
import math
import threading
import time
import traceback
from typing import Any, Callable

from .map_lifecycle import (content_digest, MapEntry, MapLifecycle, MapState, oversized_grid,
                            stamp_text)
from .maps import EventSink, MapSource, Precompute, prepare_map
from .requests import (ErrorCode, Overflow, PlanRequest, PlanResult, RequestHandle,
                       StepThrottle)
from ..errors import (Cancelled, InvalidGoalsError, PlannerInputError,
                      PrecomputeCancelled, UnreachableGoalError)
from ..params import (GridParams, MAP_UPDATE_POLICIES, MapParams, MAX_QUEUED_REQUESTS,
                      ServiceParams, SolverParams)
from ..planner import PlanProgress, STAGES, TourPlanner

_LOG = logging.getLogger(__name__)

#: Seconds between two status updates of a running plan's progress within one step.
STATUS_PROGRESS_PERIOD = 0.5
#: Requests of at most this many goals may run in the ``small`` lane, beside a large one. They
#: plan in about 0.1 s or less on building-scale maps (h2: 0.05 s at 200 goals; diag_basement:
#: 0.09 s), so a small request waits behind another small one for about that long at most.
SMALL_REQUEST_GOALS = 200
#: The values of ``map_update_policy`` (:data:`~tsp_mds_planner.params.MAP_UPDATE_POLICIES`).
SERVE_CURRENT, WAIT_FOR_NEWEST = MAP_UPDATE_POLICIES


@dataclass(frozen=True)
class PlannerStatus:
    """A snapshot of the service's state (what the node's diagnostics show)."""

    map_state: MapState = MapState.NONE
    stage: str = ''                 # the running precompute stage
    map_error: str = ''             # why the newest map was rejected
    serving: bool = False           # a map is in service
    map_frame: str = ''
    map_vertices: int = 0
    map_obstacles: int = 0
    embedding_dim: int = 0
    stress: float = math.nan
    precompute_seconds: float = math.nan
    precompute_timings: dict = field(default_factory=dict)
    cache_state: str = 'none'
    grid_summary: str = ''          # the grid conversion of the map in service
    map_stamp: int = 0              # newest message equal to the map in service (ns)
    map_age: float = math.nan       # seconds since that message arrived
    unchanged_maps: int = 0         # map messages equal to an accepted or rejected map
    coalesced_maps: int = 0         # maps replaced before they were prepared or served
    preparations: int = 0           # map preparations started
    pending_requests: int = 0
    answered_requests: int = 0
    rejected_requests: int = 0
    dropped_requests: int = 0
    cancelled_requests: int = 0
    last_request: str = 'none'      # 'ok', or 'rejected: <why>'
    last_error: ErrorCode = ErrorCode.NONE
    last_goals: int = 0
    last_skipped: int = 0
    last_length: float = math.nan
    last_plan_seconds: float = math.nan
    last_plan_timings: dict = field(default_factory=dict)
    planning: str = ''              # the running requests: '<tag>: <step> <percent>; ...'
    planning_best_length: float = math.nan  # best length so far while one refines

    @property
    def healthy(self) -> bool:
        """Return False when the newest map or the last request was rejected."""
        return self.map_state != MapState.INVALID and self.last_request in ('none', 'ok')


def _log_event(level: str, message: str) -> None:
    _LOG.log(logging.getLevelName(level.upper()), message)


class _Lane:
    """A request lane: its thread, the largest request it takes, what it runs."""

    def __init__(self, name: str, max_goals: int | None) -> None:
        self.name = name
        self.max_goals = max_goals
        self.running: RequestHandle | None = None
        self.planning = ''
        self.best_length = math.nan
        self.thread: threading.Thread | None = None

    def takes(self, handle: RequestHandle) -> bool:
        return self.max_goals is None or _count(handle.request.goals) <= self.max_goals


class PlannerService:
    """
    Schedules map preparations and requests (see the module docstring).

    Parameters
    ----------
    map_params, grid_params, solver_params, service_params:
        The initial parameters (change them with :meth:`configure`).
    default_frame:
        Frame of maps whose source has an empty frame.
    on_status:
        Called (without arguments) after every change of :meth:`status`.
    on_map_ready:
        Called with the :class:`TourPlanner` of each map about to go into service, before any
        request is planned on it (preparation thread).
    on_event:
        ``on_event(level, message)`` for log lines (``debug``/``info``/``warning``/``error``);
        default: this module's logger.
    precompute:
        The precompute function (``TourPlanner.precompute``'s signature); tests inject a
        controllable one.

    """

    def __init__(self, map_params: MapParams = MapParams(),
                 grid_params: GridParams = GridParams(),
                 solver_params: SolverParams = SolverParams(),
                 service_params: ServiceParams = ServiceParams(), *,
                 default_frame: str = 'map',
                 on_status: Callable[[], None] | None = None,
                 on_map_ready: Callable[[TourPlanner], None] | None = None,
                 on_event: EventSink | None = None,
                 precompute: Precompute = TourPlanner.precompute) -> None:
        """Create the service and start its threads."""
        self._solver_params = solver_params
        self._service_params = service_params
        self._on_status = on_status
        self._on_map_ready = on_map_ready
        self._event = on_event or _log_event
        self._precompute_fn = precompute

        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = False
        self._maps = MapLifecycle(map_params, grid_params, default_frame)
        self._queue: collections.deque[RequestHandle] = collections.deque()
        self._lanes = (_Lane('main', None), _Lane('small', SMALL_REQUEST_GOALS))
        self._replan: PlanRequest | None = None  # the last answered request to re-plan
        self._replan_queued = False
        self._status = PlannerStatus(embedding_dim=map_params.embedding_dim)

        self._threads = [threading.Thread(target=self._prepare_maps, daemon=True,
                                          name='tsp_mds_planner preparation'),
                         threading.Thread(target=self._expire, daemon=True,
                                          name='tsp_mds_planner watchdog')]
        for lane in self._lanes:
            lane.thread = threading.Thread(target=self._serve, args=(lane,), daemon=True,
                                           name=f'tsp_mds_planner {lane.name} lane')
            self._threads.append(lane.thread)
        for thread in self._threads:
            thread.start()

    # ------------------------------------------------------------------ public API
    @property
    def planner(self) -> TourPlanner | None:
        """Return the map in service (None before the first map is ready)."""
        with self._lock:
            entry = self._maps.in_service
            return entry.planner if entry is not None else None

    @property
    def solver_params(self) -> SolverParams:
        """Return the current solver parameters."""
        with self._lock:
            return self._solver_params

    def status(self) -> PlannerStatus:
        """Return a snapshot of the service's state."""
        with self._lock:
            maps = self._maps
            planning = [lane for lane in self._lanes if lane.planning]
            best = next((lane.best_length for lane in planning
                         if not math.isnan(lane.best_length)), math.nan)
            entry = maps.in_service
            return replace(
                self._status, map_state=maps.state, map_error=maps.error,
                stage=self._status.stage if maps.busy else '',
                map_stamp=entry.stamp if entry is not None else 0,
                map_age=maps.age(time.monotonic()), unchanged_maps=maps.unchanged,
                coalesced_maps=maps.coalesced, preparations=maps.preparations,
                pending_requests=len(self._queue),
                planning='; '.join(lane.planning for lane in planning),
                planning_best_length=best)

    def submit_map(self, source: MapSource, *, stamp: int = 0) -> None:
        """
        Hand a map message to the service (``stamp``: its header stamp in nanoseconds).

        An unchanged copy of an accepted or rejected map only refreshes its stamp; a new
        content waits for the preparation thread (replacing an older map still waiting).
        """
        problem = oversized_grid(source)
        if problem:
            self.report_invalid_map(problem)
            return
        digest = content_digest(source)
        now = time.monotonic()
        with self._lock:
            if self._stop:
                return
            new = self._maps.receive(source, digest, stamp, now)
            if new and self._maps.preparing is None:
                self._status = replace(self._status, stage=self._maps.pending.job.first_stage)
            preparing = self._maps.preparing is not None
            self._wake.notify_all()
        if new:
            after = ' after the running preparation' if preparing else ''
            self._event('debug', f'map stamped {stamp_text(stamp)}: new content, prepared{after}')
        else:
            self._event('debug', f'map stamped {stamp_text(stamp)}: unchanged')
        self._changed()

    def configure(self, *, map_params: MapParams | None = None,
                  grid_params: GridParams | None = None,
                  solver_params: SolverParams | None = None,
                  service_params: ServiceParams | None = None,
                  default_frame: str | None = None) -> None:
        """
        Change parameters.

        A change of how the newest map is prepared (map or grid parameters, default frame) prepares
        it again at once, superseding a preparation.
        """
        with self._lock:
            maps = self._maps
            self._solver_params = solver_params or self._solver_params
            self._service_params = service_params or self._service_params
            if maps.configure(map_params or maps.map_params, grid_params or maps.grid_params,
                              default_frame or maps.default_frame):
                self._status = replace(self._status, stage=maps.pending.job.first_stage)
            self._wake.notify_all()
        self._changed()

    def report_invalid_map(self, reason: str) -> None:
        """
        Record a map message that could not be read or is refused unread.

        The map in service stays.
        """
        with self._lock:
            self._maps.note_undecodable(reason)
            serving = self._maps.in_service is not None
            self._wake.notify_all()
        keep = 'the previous map stays in service' if serving else 'no map in service'
        self._event('error', f'map rejected: {reason} ({keep})')
        self._changed()

    def submit(self, request: PlanRequest) -> RequestHandle:
        """Queue a request; return its handle (already done if the queue refused it)."""
        now = time.monotonic()
        deadline = None if request.map_timeout is None else now + max(request.map_timeout, 0.0)
        finished: list[tuple[RequestHandle, PlanResult]] = []
        with self._lock:
            newest = self._service_params.map_update_policy == WAIT_FOR_NEWEST
            handle = RequestHandle(request, deadline,
                                   needs_map=self._maps.received if newest else 0)
            handle._cancel = self._cancel
            if self._stop:
                finished.append((handle, self._result(handle, ErrorCode.CANCELED,
                                                      'the planner is shutting down')))
            else:
                waiting = self._maps.serving(handle.needs_map) is None
                limit = (self._service_params.max_pending_requests if waiting
                         else MAX_QUEUED_REQUESTS)
                if len(self._queue) >= limit:
                    victim = handle
                    if request.overflow == Overflow.DROP_OLDEST:
                        victim = next((h for h in self._queue
                                       if h.request.overflow == Overflow.DROP_OLDEST), handle)
                    if victim is not handle:
                        self._queue.remove(victim)
                        self._queue.append(handle)
                    reason = (f'dropped: more than max_pending_requests={limit} requests are '
                              f'waiting for a map' if waiting else
                              f'dropped: more than {limit} requests are queued')
                    finished.append((victim, self._result(victim, ErrorCode.BUSY, reason)))
                    self._bump(dropped_requests=1)
                else:
                    self._queue.append(handle)
                self._wake.notify_all()
            waiting_state = self._waiting_state(handle)
        self._finish(finished)
        if not handle.done() and request.progress is not None and waiting_state:
            request.progress(waiting_state, 0.0, math.nan)
        self._changed()
        return handle

    def stop(self, timeout: float = 1.0) -> bool:
        """Stop: cancel the running work and queued requests; True if the threads ended."""
        with self._lock:
            self._stop = True
            queued = list(self._queue)
            self._queue.clear()
            finished = [(h, self._result(h, ErrorCode.CANCELED, 'the planner is shutting down'))
                        for h in queued]
            self._wake.notify_all()
        self._finish(finished)
        deadline = time.monotonic() + timeout
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(max(deadline - time.monotonic(), 0.0))
        return not any(thread.is_alive() for thread in self._threads)

    # ------------------------------------------------------------------ maps
    def _waiting_state(self, handle: RequestHandle) -> str:
        """Return what a request waits for ('' if it can be planned now)."""
        if self._maps.serving(handle.needs_map) is not None:
            return ''
        return (self._status.stage if self._maps.busy else '') or 'waiting for map'

    def _prepare_maps(self) -> None:
        """Run the preparation thread: prepare the pending map, one at a time."""
        while True:
            with self._lock:
                while not self._stop and self._maps.pending is None:
                    self._wake.wait()
                if self._stop:
                    return
                entry = self._maps.take()
                self._status = replace(self._status, stage=entry.job.first_stage)
            self._changed()
            self._prepare(entry)

    def _prepare(self, entry: MapEntry) -> None:
        """Prepare a map (:func:`~.maps.prepare_map`) and put it in service."""
        job = entry.job

        def cancelled() -> bool:
            return self._stop or not self._maps.is_preparing(entry)

        def progress(stage: str, seconds: float, info: dict) -> None:
            details = ', '.join(f'{k}={v:.4g}' if isinstance(v, float) else f'{k}={v}'
                                for k, v in info.items())
            self._event('info', f'precompute {stage}: {seconds:.3f} s ({details})')
            i = STAGES.index(stage) if stage in STAGES else -1
            following = STAGES[i + 1] if 0 <= i < len(STAGES) - 1 else ''
            self._set_stage(entry, following)

        def grid_summary(summary: str) -> None:
            entry.grid_summary = summary  # shown once the map is in service

        failure, internal, planner, cache_state = '', False, None, 'disabled'
        try:
            prepared = prepare_map(
                job, cache_dir=self._service_params.cache_dir, precompute=self._precompute_fn,
                event=self._event, progress=progress,
                on_stage=lambda stage: self._set_stage(entry, stage),
                on_grid_summary=grid_summary, cancelled=cancelled)
            planner, cache_state = prepared.planner, prepared.cache_state
        except PrecomputeCancelled as err:
            self._event('info', f'preparation of a superseded map stopped ({err})')
            self._changed()
            return
        except PlannerInputError as err:
            failure = str(err)
        except Exception as err:  # noqa: B902 - report, keep the old map
            self._event('error', f'precompute failed:\n{traceback.format_exc()}')
            failure, internal = f'internal error: {err!r}', True

        if planner is not None and self._on_map_ready is not None and not cancelled():
            # Before any request can use it: the picture of the map comes before its tours.
            self._on_map_ready(planner)
        finished: list[tuple[RequestHandle, PlanResult]] = []
        with self._lock:
            done = self._maps.finish(entry, planner, cache_state, failure, internal)
            if done.installed:
                self._install_status(entry)
                self._queue_replan()
            elif done.failure and not self._maps.busy and self._maps.serving() is None:
                finished = self._fail_waiting(done.failure, done.internal)
            serving = self._maps.in_service is not None
            self._wake.notify_all()
        self._finish(finished)
        if done.superseded:
            self._event('info', 'precompute result of a superseded map discarded')
        elif done.failure:
            keep = 'the previous map stays in service' if serving else 'no map in service'
            self._event('error', f'map rejected: {done.failure} ({keep})')
        else:
            self._event('info', f'map ready: {planner.map.num_vertices} vertices, '
                                f'{planner.map.num_obstacles} obstacles, embedding dim '
                                f'{planner.params.embedding_dim}, stress {planner.stress:.4f}, '
                                f'precompute {planner.precompute_seconds:.3f} s, stamped '
                                f'{stamp_text(entry.stamp)}')
        self._changed()

    def _install_status(self, entry: MapEntry) -> None:
        """Show the figures of the map now in service."""
        planner = entry.planner
        pmap = planner.map
        self._status = replace(
            self._status, serving=True, map_frame=pmap.frame_id,
            map_vertices=pmap.num_vertices, map_obstacles=pmap.num_obstacles,
            embedding_dim=planner.params.embedding_dim, stress=planner.stress,
            precompute_seconds=planner.precompute_seconds,
            precompute_timings=dict(planner.timings), cache_state=entry.cache_state,
            grid_summary=entry.grid_summary)

    def _queue_replan(self) -> None:
        """
        Queue the re-plan of the last answered request on the new map.

        once: a re-plan that has not started yet will run on the newest map anyway.
        """
        if (self._replan is None or self._replan_queued
                or not self._service_params.replan_on_map_change):
            return
        handle = RequestHandle(self._replan, None, replanned=True)
        handle._cancel = self._cancel
        self._queue.appendleft(handle)
        self._replan_queued = True

    def _fail_waiting(self, failure: str,
                      internal: bool) -> list[tuple[RequestHandle, PlanResult]]:
        """
        Answer every queued request: the map they waited for was rejected.

        No other map is in service or coming.
        """
        code = ErrorCode.INTERNAL if internal else ErrorCode.NO_MAP
        finished = [(h, self._result(h, code, f'no map to plan on: the map was rejected: '
                                              f'{failure}')) for h in self._queue]
        self._queue.clear()
        self._replan_queued = False
        self._bump(rejected_requests=len(finished))
        return finished

    def _set_stage(self, entry: MapEntry, stage: str) -> None:
        with self._lock:
            if not self._maps.is_preparing(entry):
                return
            self._status = replace(self._status, stage=stage)
            waiting = [h.request.progress for h in self._queue if h.request.progress
                       and self._maps.serving(h.needs_map) is None]
        fraction = (STAGES.index(stage) / len(STAGES)) if stage in STAGES else 0.0
        for callback in waiting:
            callback(stage, fraction, math.nan)
        self._changed()

    # ------------------------------------------------------------------ requests
    def _serve(self, lane: _Lane) -> None:
        """Lane thread: plan the first queued request this lane may take."""
        while True:
            with self._lock:
                picked = None
                while not self._stop and picked is None:
                    picked = self._next_request(lane)
                    if picked is None:
                        self._wake.wait()
                if self._stop:
                    return
                handle, entry = picked
                self._queue.remove(handle)
                lane.running = handle
                if handle.replanned:
                    self._replan_queued = False
            try:
                self._run_request(handle, entry, lane)
            finally:
                with self._lock:
                    lane.running = None
                    self._wake.notify_all()

    def _next_request(self, lane: _Lane) -> tuple[RequestHandle, MapEntry] | None:
        """
        Return the first queued request ``lane`` may start, and the map to plan it on.

        An ordered request starts only when no other ordered request runs and none is queued
        before it, so ordered requests are answered in arrival order whatever their lane.
        """
        ordered_free = not any(other.running is not None and other.running.request.ordered
                               for other in self._lanes)
        for handle in self._queue:
            if handle.request.ordered:
                if not ordered_free:
                    continue
                ordered_free = False
            if not lane.takes(handle):
                continue
            entry = self._maps.serving(handle.needs_map)
            if entry is not None:
                return handle, entry
        return None

    def _run_request(self, handle: RequestHandle, entry: MapEntry, lane: _Lane) -> None:
        request = handle.request
        planner = entry.planner
        with self._lock:
            solver = request.solver or self._solver_params
        t0 = time.perf_counter()
        tour = None
        try:
            frame = planner.map.frame_id
            if request.frame_id not in ('', frame):
                n = len(request.goals)
                raise InvalidGoalsError(
                    f'poses 0..{n - 1} are in frame "{request.frame_id}", not in the map frame '
                    f'"{frame}"')
            if request.overrides:
                solver = replace(solver, **request.overrides)
            progress = self._plan_progress(handle, lane)

            def cancelled() -> bool:
                return handle.cancel_requested or self._stop
            fleet = request.fleet
            if fleet is None:
                tour = planner.plan(request.goals, solver, start=request.start,
                                    end_mode=request.end_mode, end=request.end,
                                    progress=progress, cancelled=cancelled)
            else:
                tour = planner.plan_fleet(request.goals, fleet.starts, solver,
                                          end_modes=fleet.end_modes, ends=fleet.ends,
                                          objective=fleet.objective,
                                          max_robots=solver.max_robots, progress=progress,
                                          cancelled=cancelled)
            code, message = ErrorCode.NONE, ''
        except Cancelled as err:
            code, message = ErrorCode.CANCELED, str(err)
        except UnreachableGoalError as err:
            code, message = ErrorCode.UNREACHABLE, str(err)
        except PlannerInputError as err:
            code, message = ErrorCode.INVALID_GOALS, _start_named(request, str(err))
        except Exception as err:  # noqa: B902 - a bug must not stop the lane
            code, message = ErrorCode.INTERNAL, f'internal error: {err!r}'
            self._event('error', f'planning failed:\n{traceback.format_exc()}')
        with self._lock:
            planned = {} if tour is None else (
                {'tour': tour} if request.fleet is None else {'fleet': tour})
            result = PlanResult(request=request, error_code=code, message=message,
                                planner=planner, skipped=tour.skipped if tour is not None else (),
                                planning_time=time.perf_counter() - t0,
                                replanned=handle.replanned,
                                map_stamp=entry.stamp if code == ErrorCode.NONE else 0,
                                **planned)
            lane.planning, lane.best_length = '', math.nan
            if result.ok and request.replan:
                self._replan = request
            self._record(result)
        self._finish([(handle, result)])
        self._changed()

    def refuse(self, request: PlanRequest, code: ErrorCode, message: str) -> RequestHandle:
        """
        Answer a request that its front end could not submit with ``code``; return its handle.

        It could not submit it for a field out of range, no robot pose, not serving...; the answer
        is logged, counted and shown in the status like a rejection by the service, and passed to
        ``request.on_done``.
        """
        handle = RequestHandle(request, None)
        result = self._result(handle, code, message)
        with self._lock:
            self._record(result)
        self._finish([(handle, result)])
        self._changed()
        return handle

    def _record(self, result: PlanResult) -> None:
        """Count an answered request and show it as the last one (under the lock)."""
        code = result.error_code
        counts = {'answered_requests': 1} if result.ok else (
            {'cancelled_requests': 1} if code == ErrorCode.CANCELED
            else {'rejected_requests': 1})
        self._bump(**counts)
        planned = result.tour or result.fleet
        self._status = replace(
            self._status, last_request='ok' if result.ok else f'rejected: {result.message}',
            last_error=code,
            last_goals=_planned_goals(result) if planned else _count(result.request.goals),
            last_skipped=len(planned.skipped) if planned else 0,
            last_length=_planned_length(result) if planned else math.nan,
            last_plan_seconds=planned.plan_seconds if planned else math.nan,
            last_plan_timings=dict(planned.timings) if planned else {})

    def _plan_progress(self, handle: RequestHandle, lane: _Lane) -> PlanProgress:
        """
        Return the request's progress callback, also shown in the status.

        At most every :data:`STATUS_PROGRESS_PERIOD` s, or on a new step.
        """
        throttle = StepThrottle(STATUS_PROGRESS_PERIOD)
        label = _tag_text(handle) or 'request'

        def progress(step: str, fraction: float, best: float) -> None:
            if throttle.due(step):
                with self._lock:
                    lane.planning = f'{label}: {step} {100 * fraction:.0f} %'
                    lane.best_length = best
                self._changed()
            if handle.request.progress is not None:
                handle.request.progress(step, fraction, best)
        return progress

    def _cancel(self, handle: RequestHandle) -> None:
        with self._lock:
            if handle not in self._queue:
                return  # running (its planning polls the flag) or done
            self._queue.remove(handle)
            if handle.replanned:
                self._replan_queued = False
            result = self._result(handle, ErrorCode.CANCELED, 'cancelled while queued')
            self._bump(cancelled_requests=1)
            self._wake.notify_all()
        self._finish([(handle, result)])
        self._changed()

    def _result(self, handle: RequestHandle, code: ErrorCode, message: str) -> PlanResult:
        return PlanResult(request=handle.request, error_code=code, message=message,
                          replanned=handle.replanned)

    def _finish(self, finished: list[tuple[RequestHandle, PlanResult]]) -> None:
        for handle, result in finished:
            with self._lock:
                first = handle._resolve(result)
            if not first:
                continue
            label = f'request {_tag_text(handle)}'
            if result.replanned:
                label = f're-plan of {label} on the new map'
            if result.ok:
                self._event('info', f'{label}: {_planned_text(result)}')
            elif result.error_code == ErrorCode.BUSY:
                self._event('warning', f'{label} {result.message}')
            elif result.error_code == ErrorCode.CANCELED:
                self._event('info', f'{label} cancelled: {result.message}')
            else:
                self._event('warning', f'{label} rejected: {result.message}')
            if handle.request.on_done is not None:
                try:
                    handle.request.on_done(result)
                except Exception:  # noqa: B902 - a caller's bug must not stop the lane
                    self._event('error', f'on_done callback failed:\n{traceback.format_exc()}')

    def _bump(self, **counts: int) -> None:
        self._status = replace(self._status, **{k: getattr(self._status, k) + v
                                                for k, v in counts.items()})

    def _changed(self) -> None:
        if self._on_status is not None:
            self._on_status()

    # ------------------------------------------------------------------ watchdog
    def _expire(self) -> None:
        """Watchdog loop: answer requests whose wait for a map to plan on timed out."""
        while True:
            with self._lock:
                if self._stop:
                    return
                now = time.monotonic()
                waiting = [h for h in self._queue if h.deadline is not None
                           and self._maps.serving(h.needs_map) is None]
                finished = []
                for handle in waiting:
                    if handle.deadline <= now:
                        self._queue.remove(handle)
                        finished.append((handle, self._expired(handle)))
                        self._bump(rejected_requests=1)
                if not finished:
                    deadlines = [h.deadline for h in waiting]
                    self._wake.wait(max(min(deadlines) - now, 0.001) if deadlines else None)
            if finished:
                self._finish(finished)
                self._changed()

    def _expired(self, handle: RequestHandle) -> PlanResult:
        """Return the answer of a request whose wait for a map timed out."""
        timeout = handle.request.map_timeout
        maps = self._maps
        if maps.received == 0:
            code, text = ErrorCode.NO_MAP, f'no map was received within {timeout:g} s'
        elif maps.serving() is not None:  # only an older map than the request waits for
            code, text = ErrorCode.TIMEOUT, (
                f'the newest map was not in service within {timeout:g} s (map_update_policy: '
                f'{WAIT_FOR_NEWEST})')
        else:
            code, text = ErrorCode.TIMEOUT, f'the map was not ready within {timeout:g} s'
        if maps.state == MapState.INVALID and maps.error:
            text += f'; the newest map was rejected: {maps.error}'
        return self._result(handle, code, text)


def _count(goals: Any) -> int:
    try:
        return len(goals)
    except TypeError:
        return 0


def _planned_goals(result: PlanResult) -> int:
    """Return the goals a planned result visits (over all robots of a fleet)."""
    if result.fleet is not None:
        return sum(len(t.order) for t in result.fleet.tours)
    return len(result.tour.order)


def _planned_text(result: PlanResult) -> str:
    """Return what the log line of a planned request says after its label."""
    planned = result.tour or result.fleet
    if result.fleet is not None:
        fleet = result.fleet
        what = (f'{len(fleet.tours)} robots, {_planned_goals(result)} goals, makespan '
                f'{fleet.makespan:.3f}, total length {fleet.total_length:.3f}')
        why = 'reachable by no robot'
    else:
        what = f'{len(result.tour.order)} goals, tour length {result.tour.length:.3f}'
        why = 'not reachable from goal 0'
    skipped = f' (goals {list(planned.skipped)} skipped: {why})' if planned.skipped else ''
    return (f'{what}, planned in {planned.plan_seconds:.3f} s on the map stamped '
            f'{stamp_text(result.map_stamp)}{skipped}')


def _planned_length(result: PlanResult) -> float:
    """Return a planned result's length: the tour's, or a fleet's makespan."""
    return result.fleet.makespan if result.fleet is not None else result.tour.length


def _start_named(request: PlanRequest, message: str) -> str:
    """
    ``message`` of a refused request, naming its start as the robot's pose where it is.

    ``TourPlanner.plan`` checks the start before anything else and words its refusal
    ``start (x, y) is ...``; this becomes ``the robot's pose (x, y) from <source> is ...``.
    """
    if request.start_source and message.startswith('start (') and ')' in message:
        point, rest = message[len('start '):].split(')', 1)
        return f"the robot's pose {point}) from {request.start_source}{rest}"
    return message


def _tag_text(handle: RequestHandle) -> str:
    tag = handle.request.tag
    return '' if tag is None else str(tag)
