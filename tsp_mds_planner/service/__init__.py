"""The ROS-free scheduler between map messages and published tours.

- :mod:`.requests`: the value types of a request (:class:`PlanRequest`, :class:`PlanResult`,
  :class:`ErrorCode`, :class:`RequestHandle`, :class:`StepThrottle`);
- :mod:`.maps`: the map pipeline (a :class:`PolygonSource` or :class:`GridSource` becomes a
  :class:`~tsp_mds_planner.planner.TourPlanner`, through the cache or the precompute);
- :mod:`.scheduler`: :class:`PlannerService`, the queue and the threads.
"""

from .maps import GRID_STAGE, GridSource, MapJob, MapSource, PolygonSource, prepare_map
from .requests import (ErrorCode, Overflow, PlanRequest, PlanResult, RequestHandle,
                       StepThrottle)
from .scheduler import MapState, PlannerService, PlannerStatus, STATUS_PROGRESS_PERIOD

__all__ = [
    'ErrorCode', 'GRID_STAGE', 'GridSource', 'MapJob', 'MapSource', 'MapState', 'Overflow',
    'PlannerService', 'PlannerStatus', 'PlanRequest', 'PlanResult', 'PolygonSource',
    'prepare_map', 'RequestHandle', 'STATUS_PROGRESS_PERIOD', 'StepThrottle',
]
