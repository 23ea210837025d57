"""
The ROS-free scheduler between map messages and published tours.

- :mod:`.requests`: the value types of a request (:class:`PlanRequest` with a fleet's
  :class:`FleetPlan`, :class:`PlanResult`, :class:`ErrorCode`, :class:`RequestHandle`,
  :class:`StepThrottle`);
- :mod:`.maps`: the map pipeline (a :class:`PolygonSource` or :class:`GridSource` becomes a
  :class:`~tsp_mds_planner.planner.TourPlanner`, through the cache or the precompute);
- :mod:`.map_lifecycle`: a map message's life cycle (received, unchanged, coalesced, preparing,
  in service) and its content identity (:class:`MapLifecycle`, :func:`content_digest`);
- :mod:`.scheduler`: :class:`PlannerService`, the queue and the threads.
"""

from .map_lifecycle import content_digest, MapLifecycle, MapState, stamp_text
from .maps import GRID_STAGE, GridSource, MapJob, MapSource, PolygonSource, prepare_map
from .requests import (ErrorCode, FleetPlan, Overflow, PlanRequest, PlanResult,
                       RequestHandle, StepThrottle)
from .scheduler import (PlannerService, PlannerStatus, SERVE_CURRENT, SMALL_REQUEST_GOALS,
                        STATUS_PROGRESS_PERIOD, WAIT_FOR_NEWEST)

__all__ = [
    'content_digest', 'ErrorCode', 'FleetPlan', 'GRID_STAGE', 'GridSource', 'MapJob',
    'MapLifecycle', 'MapSource', 'MapState', 'Overflow', 'PlannerService', 'PlannerStatus',
    'PlanRequest', 'PlanResult', 'PolygonSource', 'prepare_map', 'RequestHandle',
    'SERVE_CURRENT', 'SMALL_REQUEST_GOALS', 'stamp_text', 'STATUS_PROGRESS_PERIOD',
    'StepThrottle', 'WAIT_FOR_NEWEST',
]
