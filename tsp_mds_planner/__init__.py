"""tsp_mds_planner: multi-goal tours in polygonal maps (SOM on an MDS embedding of geodesics).

The core is ROS-free; the ROS 2 node lives in :mod:`tsp_mds_planner.node` and is not imported
here.
"""

from .embedding import embed, Embedding, sgd_stress, smacof
from .errors import (InvalidGoalsError, InvalidMapError, InvalidParameterError, PlannerError,
                     PlannerInputError, PrecomputeCancelled, UnreachableGoalError)
from .metric.geodesic import GeodesicMetric, PointSet
from .io.map_files import load_goals, load_map, MapFile
from .params import MapParams, SolverParams
from .planner import Tour, TourPlanner
from .geometry.polygon_map import PolygonMap
from .triangulation import Triangulation

__all__ = [
    'Embedding', 'GeodesicMetric', 'InvalidGoalsError', 'InvalidMapError',
    'InvalidParameterError', 'MapFile', 'MapParams', 'PlannerError', 'PlannerInputError',
    'PointSet', 'PolygonMap', 'PrecomputeCancelled', 'SolverParams', 'Tour', 'TourPlanner',
    'Triangulation', 'UnreachableGoalError', 'embed', 'load_goals', 'load_map', 'sgd_stress',
    'smacof',
]
