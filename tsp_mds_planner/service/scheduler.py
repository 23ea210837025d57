"""PlannerService: maps in, requests in, results out, one worker thread and a watchdog.

:class:`PlannerService` owns everything between a map message and a published tour that is
not message conversion or map preparation (:mod:`.maps`):

- **Maps.** :meth:`PlannerService.submit_map` takes a :class:`~.maps.PolygonSource` or a
  :class:`~.maps.GridSource`. The worker prepares it (:func:`~.maps.prepare_map`) and puts it
  in service. A newer map supersedes one in precompute (the running precompute is cancelled,
  its result is never used). A map that fails validation is reported and the previous map
  stays in service; the map in service is always a validated one, and a change of the map or
  grid parameters re-applies to it (or to the newer map in precompute) so the map in service
  converges to the current parameters.
- **Requests.** :meth:`PlannerService.submit` queues a :class:`~.requests.PlanRequest` and
  returns a :class:`~.requests.RequestHandle` (cancel, progress, result). Requests are answered
  in arrival order by the worker once a map is ready; while none is (no map yet, or a
  precompute running) at most ``max_pending_requests`` wait: a full queue drops the oldest
  droppable request or refuses the new one with :attr:`~.requests.ErrorCode.BUSY`, as the
  request asks. A request may bound its wait for a ready map (``map_timeout``), and may ask to
  be re-planned when a new map becomes ready.
- **Status.** :meth:`PlannerService.status` returns a :class:`PlannerStatus` snapshot;
  ``on_status`` is called after every change.

Threads: the worker runs precomputes and plans; a watchdog expires requests whose wait for a
map timed out. The heavy kernels release the GIL, so callers' threads (a ROS executor) keep
running, and cancellation is polled inside the long stages, so :meth:`stop` and supersede take
effect within a fraction of a second.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field, replace
import enum
import logging
import math
import threading
import time
import traceback
from typing import Any, Callable

from ..errors import (Cancelled, InvalidGoalsError, PlannerInputError,
                      PrecomputeCancelled, UnreachableGoalError)
from ..params import GridParams, MapParams, MAX_QUEUED_REQUESTS, ServiceParams, SolverParams
from ..planner import PlanProgress, STAGES, TourPlanner
from .maps import EventSink, GridSource, MapJob, MapSource, Precompute, prepare_map
from .requests import (ErrorCode, Overflow, PlanRequest, PlanResult, RequestHandle,
                       StepThrottle)

_LOG = logging.getLogger(__name__)

#: Seconds between two status updates of a running plan's progress within one step.
STATUS_PROGRESS_PERIOD = 0.5


class MapState(enum.Enum):
    """State of the newest map submitted to the service."""

    NONE = 'none'                  # no map received yet
    PRECOMPUTING = 'precomputing'  # being validated, converted or precomputed
    READY = 'ready'                # in service
    INVALID = 'invalid'            # rejected (an older map may still be in service)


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
    grid_summary: str = ''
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
    planning: str = ''              # the running request: '<tag>: <step> <percent>'
    planning_best_length: float = math.nan  # best length so far while it refines

    @property
    def healthy(self) -> bool:
        """False when the newest map or the last request was rejected."""
        return self.map_state != MapState.INVALID and self.last_request in ('none', 'ok')


def _log_event(level: str, message: str) -> None:
    _LOG.log(logging.getLevelName(level.upper()), message)


class PlannerService:
    """Schedules map precomputes and requests on one worker thread (see the module docstring).

    Parameters
    ----------
    map_params, grid_params, solver_params, service_params:
        The initial parameters (change them with :meth:`configure`).
    default_frame:
        Frame of maps whose source has an empty frame.
    on_status:
        Called (without arguments) after every change of :meth:`status`.
    on_map_ready:
        Called with the :class:`TourPlanner` of each map put in service (worker thread).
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
        self._map_params = map_params
        self._grid_params = grid_params
        self._solver_params = solver_params
        self._service_params = service_params
        self._default_frame = default_frame
        self._on_status = on_status
        self._on_map_ready = on_map_ready
        self._event = on_event or _log_event
        self._precompute_fn = precompute

        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = False
        self._generation = 0               # of the newest submitted map
        self._job: MapJob | None = None   # the newest map, not started yet
        self._running: int | None = None   # generation of the precompute in progress
        self._latest_source: MapSource | None = None
        self._planner: TourPlanner | None = None
        self._served: MapJob | None = None  # how the map in service was built
        self._queue: collections.deque[RequestHandle] = collections.deque()
        self._current: RequestHandle | None = None
        self._replan: PlanRequest | None = None
        self._status = PlannerStatus(embedding_dim=map_params.embedding_dim)

        self._worker = threading.Thread(target=self._work, name='tsp_mds_planner worker',
                                        daemon=True)
        self._watchdog = threading.Thread(target=self._expire, name='tsp_mds_planner watchdog',
                                          daemon=True)
        self._worker.start()
        self._watchdog.start()

    # ------------------------------------------------------------------ public API
    @property
    def planner(self) -> TourPlanner | None:
        """The map in service (None before the first map is ready)."""
        with self._lock:
            return self._planner

    @property
    def solver_params(self) -> SolverParams:
        """The current solver parameters."""
        with self._lock:
            return self._solver_params

    def status(self) -> PlannerStatus:
        """Return a snapshot of the service's state."""
        with self._lock:
            return replace(self._status, pending_requests=len(self._queue))

    def submit_map(self, source: MapSource) -> None:
        """Hand a new map to the worker; it supersedes any map not yet in service."""
        with self._lock:
            self._latest_source = source
            self._submit_locked(source)
        self._changed()

    def configure(self, *, map_params: MapParams | None = None,
                  grid_params: GridParams | None = None,
                  solver_params: SolverParams | None = None,
                  service_params: ServiceParams | None = None,
                  default_frame: str | None = None) -> None:
        """Change parameters; a map or grid parameter (or default frame) change re-runs the
        precompute on the current map."""
        with self._lock:
            map_change = ((map_params is not None and map_params != self._map_params)
                          or (default_frame is not None
                              and default_frame != self._default_frame))
            self._default_frame = default_frame or self._default_frame
            grid_change = grid_params is not None and grid_params != self._grid_params
            self._map_params = map_params or self._map_params
            self._grid_params = grid_params or self._grid_params
            self._solver_params = solver_params or self._solver_params
            self._service_params = service_params or self._service_params
            source = self._source_to_rebuild(map_change, grid_change)
            if source is not None:
                self._submit_locked(source)
        self._changed()

    def report_invalid_map(self, reason: str) -> None:
        """Record a map message that could not even be decoded (the map in service stays)."""
        with self._lock:
            self._status = replace(self._status, map_state=MapState.INVALID, map_error=reason)
            serving = self._planner is not None
        keep = 'the previous map stays in service' if serving else 'no map in service'
        self._event('error', f'map rejected: {reason} ({keep})')
        self._changed()

    def submit(self, request: PlanRequest) -> RequestHandle:
        """Queue a request; return its handle (already done if the queue refused it)."""
        now = time.monotonic()
        deadline = None if request.map_timeout is None else now + max(request.map_timeout, 0.0)
        handle = RequestHandle(request, deadline)
        handle._cancel = self._cancel
        finished: list[tuple[RequestHandle, PlanResult]] = []
        with self._lock:
            if self._stop:
                finished.append((handle, self._result(handle, ErrorCode.CANCELED,
                                                      'the planner is shutting down')))
            else:
                waiting = self._planner is None or self._precomputing()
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
            waiting_state = self._waiting_state()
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
        for thread in (self._worker, self._watchdog):
            if thread is not threading.current_thread():
                thread.join(max(deadline - time.monotonic(), 0.0))
        return not (self._worker.is_alive() or self._watchdog.is_alive())

    # ------------------------------------------------------------------ maps
    def _precomputing(self) -> bool:
        return self._job is not None or self._running is not None

    def _waiting_state(self) -> str:
        if self._planner is not None and not self._precomputing():
            return ''
        return self._status.stage or 'waiting for map'

    def _submit_locked(self, source: MapSource) -> None:
        self._generation += 1
        self._job = MapJob(self._generation, source, self._map_params, self._grid_params)
        self._status = replace(self._status, map_state=MapState.PRECOMPUTING,
                               stage=self._job.first_stage, map_error='')
        self._wake.notify_all()

    def _source_to_rebuild(self, map_change: bool, grid_change: bool) -> MapSource | None:
        """The map a parameter change applies to: the newest one if it is not in service yet,
        else the one in service (never a rejected one)."""
        if self._precomputing():
            source = self._latest_source
        elif self._served is not None:
            source = self._served.source
        else:
            return None
        if map_change or (grid_change and isinstance(source, GridSource)):
            return source
        return None

    def _stale(self, generation: int) -> bool:
        return self._stop or generation != self._generation

    def _run_precompute(self, job: MapJob) -> None:
        """Prepare a map (:func:`~.maps.prepare_map`) and put it in service."""
        def cancelled() -> bool:
            return self._stale(job.generation)

        def progress(stage: str, seconds: float, info: dict) -> None:
            details = ', '.join(f'{k}={v:.4g}' if isinstance(v, float) else f'{k}={v}'
                                for k, v in info.items())
            self._event('info', f'precompute {stage}: {seconds:.3f} s ({details})')
            i = STAGES.index(stage) if stage in STAGES else -1
            following = STAGES[i + 1] if 0 <= i < len(STAGES) - 1 else ''
            self._set_stage(job.generation, following)

        def grid_summary(summary: str) -> None:
            with self._lock:
                if not self._stale(job.generation):
                    self._status = replace(self._status, grid_summary=summary)

        failure, planner, cache_state = None, None, 'disabled'
        try:
            prepared = prepare_map(
                job, default_frame=self._default_frame,
                cache_dir=self._service_params.cache_dir, precompute=self._precompute_fn,
                event=self._event, progress=progress,
                on_stage=lambda stage: self._set_stage(job.generation, stage),
                on_grid_summary=grid_summary, cancelled=cancelled)
            planner, cache_state = prepared.planner, prepared.cache_state
        except PrecomputeCancelled as err:
            self._event('info', f'precompute of a superseded map abandoned ({err})')
            return
        except PlannerInputError as err:
            failure = str(err)
        except Exception as err:  # noqa: B902 - report, keep the old map
            self._event('error', f'precompute failed:\n{traceback.format_exc()}')
            failure = f'internal error: {err!r}'

        with self._lock:
            if self._stale(job.generation):
                planner = None  # a newer map arrived after the last poll: never use this one
                stale = True
            else:
                stale = False
                self._running = None
                if failure is not None:
                    self._status = replace(self._status, map_state=MapState.INVALID, stage='',
                                           map_error=failure)
                    # The map in service must follow the current parameters even if the map
                    # they were meant for was rejected.
                    served = self._served
                    if served is not None and (served.map_params != self._map_params
                                               or served.grid_params != self._grid_params):
                        self._submit_locked(served.source)
                        self._status = replace(self._status, map_error=failure)
                else:
                    self._install(planner, job, cache_state)
            replan = (self._replan if planner is not None
                      and self._service_params.replan_on_map_change else None)
            serving = self._planner is not None
            self._wake.notify_all()
        self._changed()
        if stale:
            self._event('info', 'precompute result of a superseded map discarded')
        elif failure is not None:
            keep = 'the previous map stays in service' if serving else 'no map in service'
            self._event('error', f'map rejected: {failure} ({keep})')
        else:
            self._event('info', f'map ready: {planner.map.num_vertices} vertices, '
                                f'{planner.map.num_obstacles} obstacles, embedding dim '
                                f'{planner.params.embedding_dim}, stress {planner.stress:.4f}, '
                                f'precompute {planner.precompute_seconds:.3f} s')
            if self._on_map_ready is not None:
                self._on_map_ready(planner)
            if replan is not None:
                self._run_request(RequestHandle(replan, None), replanned=True)

    def _install(self, planner: TourPlanner, job: MapJob, cache_state: str) -> None:
        pmap = planner.map
        self._planner = planner
        self._served = job
        self._status = replace(
            self._status, map_state=MapState.READY, stage='', map_error='', serving=True,
            map_frame=pmap.frame_id, map_vertices=pmap.num_vertices,
            map_obstacles=pmap.num_obstacles, embedding_dim=planner.params.embedding_dim,
            stress=planner.stress, precompute_seconds=planner.precompute_seconds,
            precompute_timings=dict(planner.timings), cache_state=cache_state)

    def _set_stage(self, generation: int, stage: str) -> None:
        with self._lock:
            if self._stale(generation):
                return
            self._status = replace(self._status, stage=stage)
            waiting = [h.request.progress for h in self._queue if h.request.progress]
        fraction = (STAGES.index(stage) / len(STAGES)) if stage in STAGES else 0.0
        for callback in waiting:
            callback(stage, fraction, math.nan)
        self._changed()

    # ------------------------------------------------------------------ requests
    def _run_request(self, handle: RequestHandle, replanned: bool = False) -> None:
        request = handle.request
        with self._lock:
            planner = self._planner
            solver = request.solver or self._solver_params
            self._current = handle
        t0 = time.perf_counter()
        tour = None
        try:
            frame = planner.map.frame_id
            if request.frame_id not in ('', frame):
                n = len(request.goals)
                raise InvalidGoalsError(
                    f'poses 0..{n - 1} are in frame "{request.frame_id}", not in the map frame '
                    f'"{frame}" (no tf here)')
            if request.overrides:
                solver = replace(solver, **request.overrides)
            tour = planner.plan(request.goals, solver, start=request.start,
                                end_mode=request.end_mode, end=request.end,
                                progress=self._plan_progress(handle),
                                cancelled=lambda: handle.cancel_requested or self._stop)
            code, message = ErrorCode.NONE, ''
        except Cancelled as err:
            code, message = ErrorCode.CANCELED, str(err)
        except UnreachableGoalError as err:
            code, message = ErrorCode.UNREACHABLE, str(err)
        except PlannerInputError as err:
            code, message = ErrorCode.INVALID_GOALS, str(err)
        except Exception as err:  # noqa: B902 - a bug must not stop the worker
            code, message = ErrorCode.INTERNAL, f'internal error: {err!r}'
            self._event('error', f'planning failed:\n{traceback.format_exc()}')
        result = PlanResult(request=request, error_code=code, message=message, tour=tour,
                            planner=planner, skipped=tour.skipped if tour is not None else (),
                            planning_time=time.perf_counter() - t0, replanned=replanned)
        with self._lock:
            self._current = None
            self._status = replace(self._status, planning='', planning_best_length=math.nan)
            if result.ok and request.replan:
                self._replan = request
            counts = {'answered_requests': 1} if result.ok else (
                {'cancelled_requests': 1} if code == ErrorCode.CANCELED
                else {'rejected_requests': 1})
            self._bump(**counts)
            self._status = replace(
                self._status, last_request='ok' if result.ok else f'rejected: {message}',
                last_error=code,
                last_goals=len(tour.order) if tour is not None else _count(request.goals),
                last_skipped=len(tour.skipped) if tour is not None else 0,
                last_length=tour.length if tour is not None else math.nan,
                last_plan_seconds=tour.plan_seconds if tour is not None else math.nan,
                last_plan_timings=dict(tour.timings) if tour is not None else {})
        self._finish([(handle, result)])
        self._changed()

    def _plan_progress(self, handle: RequestHandle) -> PlanProgress:
        """The request's progress callback, also shown in the status (at most every
        :data:`STATUS_PROGRESS_PERIOD` s, or on a new step)."""
        throttle = StepThrottle(STATUS_PROGRESS_PERIOD)
        label = _tag_text(handle) or 'request'

        def progress(step: str, fraction: float, best: float) -> None:
            if throttle.due(step):
                with self._lock:
                    self._status = replace(
                        self._status, planning=f'{label}: {step} {100 * fraction:.0f} %',
                        planning_best_length=best)
                self._changed()
            if handle.request.progress is not None:
                handle.request.progress(step, fraction, best)
        return progress

    def _cancel(self, handle: RequestHandle) -> None:
        with self._lock:
            if handle not in self._queue:
                return  # running (its planning polls the flag) or done
            self._queue.remove(handle)
            result = self._result(handle, ErrorCode.CANCELED, 'cancelled while queued')
            self._bump(cancelled_requests=1)
        self._finish([(handle, result)])
        self._changed()

    def _result(self, handle: RequestHandle, code: ErrorCode, message: str) -> PlanResult:
        return PlanResult(request=handle.request, error_code=code, message=message)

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
                tour = result.tour
                skipped = (f' (goals {list(tour.skipped)} skipped: not reachable from goal 0)'
                           if tour.skipped else '')
                self._event('info', f'{label}: {len(tour.order)} goals, tour length '
                                    f'{tour.length:.3f}, planned in {tour.plan_seconds:.3f} s'
                                    f'{skipped}')
            elif result.error_code == ErrorCode.BUSY:
                self._event('warning', f'{label} {result.message}')
            elif result.error_code == ErrorCode.CANCELED:
                self._event('info', f'{label} cancelled: {result.message}')
            else:
                self._event('warning', f'{label} rejected: {result.message}')
            if handle.request.on_done is not None:
                try:
                    handle.request.on_done(result)
                except Exception:  # noqa: B902 - a caller's bug must not stop the worker
                    self._event('error', f'on_done callback failed:\n{traceback.format_exc()}')

    def _bump(self, **counts: int) -> None:
        self._status = replace(self._status, **{k: getattr(self._status, k) + v
                                                for k, v in counts.items()})

    def _changed(self) -> None:
        if self._on_status is not None:
            self._on_status()

    # ------------------------------------------------------------------ threads
    def _work(self) -> None:
        """Worker loop: the newest map's precompute first, else the oldest request."""
        while True:
            with self._lock:
                while not self._stop and self._job is None and not (
                        self._queue and self._planner is not None):
                    self._wake.wait()
                if self._stop:
                    return
                job, handle = self._job, None
                if job is not None:
                    self._job = None
                    self._running = job.generation
                else:
                    handle = self._queue.popleft()
            if job is not None:
                self._run_precompute(job)
                with self._lock:
                    if self._running == job.generation:
                        self._running = None
            else:
                self._run_request(handle)

    def _expire(self) -> None:
        """Watchdog loop: answer requests whose wait for a ready map timed out."""
        while True:
            with self._lock:
                if self._stop:
                    return
                now = time.monotonic()
                expired = []
                if self._planner is None or self._precomputing():
                    expired = [h for h in self._queue
                               if h.deadline is not None and h.deadline <= now]
                finished = []
                for handle in expired:
                    self._queue.remove(handle)
                    if self._generation == 0:
                        code, why = ErrorCode.NO_MAP, 'no map was received'
                    else:
                        code, why = ErrorCode.TIMEOUT, 'the map was not ready'
                    finished.append((handle, self._result(
                        handle, code, f'{why} within {handle.request.map_timeout:g} s')))
                    self._bump(rejected_requests=1)
                deadlines = [h.deadline for h in self._queue if h.deadline is not None]
                if not finished:
                    wait = max(min(deadlines) - now, 0.001) if deadlines else None
                    self._wake.wait(wait)
            if finished:
                self._finish(finished)
                self._changed()


def _count(goals: Any) -> int:
    try:
        return len(goals)
    except TypeError:
        return 0


def _tag_text(handle: RequestHandle) -> str:
    tag = handle.request.tag
    return '' if tag is None else str(tag)
