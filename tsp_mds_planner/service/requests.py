"""
Requests of the scheduler: what comes in, what goes out, and the handle in between.

ROS-free value types shared by :class:`~.scheduler.PlannerService` and its front ends (the
node's topics, services and actions): :class:`PlanRequest` in (one robot's tour, or with a
:class:`FleetPlan` the tours of several robots), :class:`PlanResult` (with an
:class:`ErrorCode`) out, :class:`RequestHandle` to cancel or wait, and :class:`StepThrottle`
for progress reports.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import enum
import math
import threading
import time
from typing import Any, Callable, Mapping

from ..params import SolverParams
from ..planner import FleetTour, PlanProgress, Tour, TourPlanner


class ErrorCode(enum.IntEnum):
    """Outcome of a request (the values of the ``PlanTour`` interface's constants)."""

    NONE = 0
    # no map before the request's map timeout, or the map it waited for was rejected (the
    # message gives the reason)
    NO_MAP = 1
    INVALID_GOALS = 2  # goals outside the free space, not finite, too many, wrong frame...
    UNREACHABLE = 3    # goals in another free-space component than the start
    TIMEOUT = 4        # a map was received but was not ready before the map timeout
    CANCELED = 5       # cancelled by the caller or by the service's stop
    BUSY = 6           # the queue was full (refused, or dropped later as the oldest)
    NO_ROBOT_POSE = 7  # the tour begins at the robot's pose and there is none (a front end's)
    INACTIVE = 8       # the front end is not serving (a lifecycle node not active)
    INTERNAL = 9       # a bug; the message has the exception


class Overflow(enum.Enum):
    """What a request wants when it arrives at a full queue."""

    DROP_OLDEST = 'drop_oldest'  # make room by dropping the oldest such request (topics)
    REJECT = 'reject'            # be answered BUSY at once (services, actions)


@dataclass(frozen=True, eq=False)
class FleetPlan:
    """
    What makes a :class:`PlanRequest` a fleet's: the robots, planned by ``TourPlanner.plan_fleet``.

    The request's ``start``, ``end_mode`` and ``end`` are unused.

    Attributes
    ----------
    starts:
        (k, 2) the robots' start positions.
    end_modes:
        Per robot ``'closed'``, ``'open'`` or ``'fixed'``; None: every tour closed.
    ends:
        k end positions (None where the end mode is not fixed), or None when none is.
    objective:
        ``'minmax'`` (the makespan) or ``'minsum'`` (the sum of the tours).

    """

    starts: Any
    end_modes: tuple[str, ...] | None = None
    ends: Any = None
    objective: str = 'minmax'


@dataclass(frozen=True, eq=False)
class PlanRequest:
    """
    One goal-ordering request.

    Attributes
    ----------
    goals:
        (n, 2) goal positions; goal 0 is the start unless ``start`` is given.
    start:
        ``[x, y]`` where the tour begins (not a goal), or None (see ``TourPlanner.plan``).
    start_source:
        Where ``start`` came from when it is the robot's pose (e.g. ``'topic /amcl_pose'``):
        an error about the start then names it as the robot's pose. '' otherwise.
    end_mode:
        ``'closed'`` (back to the start), ``'open'`` (ends at the best last goal) or
        ``'fixed'`` (ends at ``end``); an invalid one is INVALID_GOALS.
    end:
        ``[x, y]`` where a ``'fixed'`` tour ends, or None.
    tag:
        Anything the caller wants back with the result (e.g. the request message).
    solver:
        Solver parameters of this request; None uses the service's current ones.
    overrides:
        ``SolverParams`` fields set for this request on top of ``solver`` (e.g.
        ``{'refine': 'none', 'unreachable_goals': 'skip'}``); an invalid value is INVALID_GOALS.
    frame_id:
        Frame of the goals; '' means the map frame. Another frame is INVALID_GOALS.
    map_timeout:
        Seconds the request may wait for a ready map (counting a precompute in progress); None
        waits as long as it takes.
    overflow:
        What to do when the queue is full (:class:`Overflow`).
    replan:
        Re-plan this request when a map with new content (or new map parameters) goes into
        service (if it was the last answered one and the service's ``replan_on_map_change`` is
        set); its ``on_done`` is called again.
    ordered:
        Answer this request after every ordered request submitted before it (the topic path:
        its answers are published in arrival order). Other requests may overtake each other:
        a small one runs beside a large one.
    on_done:
        Called with the :class:`PlanResult` (in the worker thread, or in the thread that
        cancelled or stopped).
    progress:
        ``progress(state, fraction, best_length)``: ``waiting for map``, a precompute stage's
        name, then ``ordering``, ``refining`` and ``evaluating`` (see ``TourPlanner.plan``).
    fleet:
        The robots of a fleet's request (:class:`FleetPlan`), or None for one robot's tour.
        ``goals`` are counted alike for the ``small`` lane either way.

    """

    goals: Any
    tag: Any = None
    solver: SolverParams | None = None
    frame_id: str = ''
    map_timeout: float | None = None
    overflow: Overflow = Overflow.REJECT
    replan: bool = False
    on_done: Callable[['PlanResult'], None] | None = None
    progress: PlanProgress | None = None
    start: Any = None
    end_mode: str = 'closed'
    end: Any = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    ordered: bool = False
    start_source: str = ''
    fleet: FleetPlan | None = None


@dataclass(frozen=True, eq=False)
class PlanResult:
    """
    The answer to a :class:`PlanRequest`.

    ``tour`` (one robot's request) or ``fleet`` (a :class:`FleetPlan` request) is set when
    ``error_code`` is NONE; ``planner`` is the map it was planned on and
    ``map_stamp`` (integer nanoseconds) the stamp of the newest map message whose content
    equals that map (0 on an error); ``replanned`` marks the answer of a re-plan on a new map.
    """

    request: PlanRequest
    error_code: ErrorCode
    message: str = ''
    tour: Tour | None = None
    planner: TourPlanner | None = None
    skipped: tuple[int, ...] = ()
    planning_time: float = 0.0
    replanned: bool = False
    map_stamp: int = 0
    fleet: FleetTour | None = None

    @property
    def ok(self) -> bool:
        """Return True when the request was planned."""
        return self.error_code == ErrorCode.NONE


class StepThrottle:
    """Lets a progress report through on a new step, else at most every ``period`` seconds."""

    def __init__(self, period: float) -> None:
        """Throttle to one report per ``period`` seconds within a step."""
        self.period = period
        self._step = None
        self._time = -math.inf

    def due(self, step: str) -> bool:
        """Return True if a report of ``step`` should go out now (and count it as sent)."""
        now = time.monotonic()
        if step == self._step and now - self._time < self.period:
            return False
        self._step, self._time = step, now
        return True


class RequestHandle:
    """A submitted request: cancel it, wait for its result, or get called when it is done."""

    def __init__(self, request: PlanRequest, deadline: float | None, *, needs_map: int = 0,
                 replanned: bool = False) -> None:
        """
        Create the handle of ``request``.

        ``deadline`` (monotonic seconds) bounds its wait for a map to plan on; ``needs_map`` is
        the sequence number of the oldest map message it may be planned on (0: any map in
        service, see ``map_update_policy``); ``replanned`` marks a re-plan on a new map.
        """
        self.request = request
        self.deadline = deadline
        self.needs_map = needs_map
        self.replanned = replanned
        self._done = threading.Event()
        self._result: PlanResult | None = None
        self._cancel_requested = False
        self._cancel: Callable[['RequestHandle'], None] | None = None

    def cancel(self) -> None:
        """
        Cancel the request.

        A queued one is answered CANCELED at once, a running one as soon as its planning notices
        (within a fraction of a second).
        """
        self._cancel_requested = True
        if self._cancel is not None:
            self._cancel(self)

    @property
    def cancel_requested(self) -> bool:
        """Return True once :meth:`cancel` was called."""
        return self._cancel_requested

    def done(self) -> bool:
        """Return True when the result is there."""
        return self._done.is_set()

    def result(self, timeout: float | None = None) -> PlanResult | None:
        """
        Wait up to ``timeout`` seconds (None: forever) and return the result.

        None if not done yet.
        """
        self._done.wait(timeout)
        return self._result

    def _resolve(self, result: PlanResult) -> bool:
        # Called under the service lock: only the first result counts.
        if self._result is not None:
            return False
        self._result = result
        self._done.set()
        return True
