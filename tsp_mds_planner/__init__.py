"""
tsp_mds_planner: multi-goal tours in polygonal maps (SOM on an MDS embedding of geodesics).

The core is ROS-free; the ROS 2 node lives in :mod:`tsp_mds_planner.ros.node` and is not
imported here.
"""

from .embedding import embed, Embedding, sgd_stress, smacof
from .errors import (InvalidArraysError, InvalidGoalsError, InvalidMapError,
                     InvalidParameterError, PlanCancelled, PlannerError, PlannerInputError,
                     PrecomputeCancelled, UnreachableGoalError)
from .geometry.polygon_map import PolygonMap
from .io.map_files import load_goals, load_map, MapFile
from .io.map_server import load_occupancy_grid, OccupancyGridMap
from .metric.geodesic import GeodesicMetric, PointSet
from .params import GridParams, MapParams, ServiceParams, SolverParams
from .planner import build_map, Tour, TourPlanner
from .service import (ErrorCode, GridSource, MapState, PlannerService, PlannerStatus,
                      PlanRequest, PlanResult, PolygonSource, RequestHandle)
from .triangulation import Triangulation

__all__ = [
    'Embedding', 'ErrorCode', 'GeodesicMetric', 'GridParams', 'GridSource', 'InvalidArraysError',
    'InvalidGoalsError', 'InvalidMapError', 'InvalidParameterError', 'MapFile', 'MapParams',
    'MapState', 'OccupancyGridMap', 'PlanCancelled', 'PlannerError', 'PlannerInputError',
    'PlannerService', 'PlannerStatus', 'PlanRequest', 'PlanResult', 'PointSet', 'PolygonMap',
    'PolygonSource', 'PrecomputeCancelled', 'RequestHandle', 'ServiceParams', 'SolverParams',
    'Tour', 'TourPlanner', 'Triangulation', 'UnreachableGoalError', 'build_map', 'embed',
    'load_goals', 'load_map', 'load_occupancy_grid', 'sgd_stress', 'smacof',
]
