"""Validated, immutable planner parameters.

:class:`MapParams` holds everything the per-map precompute depends on (changing one of them means
recomputing the embedding); :class:`SolverParams` holds what each request uses. Both validate
themselves on construction and raise :class:`~tsp_mds_planner.errors.InvalidParameterError`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

from .errors import InvalidParameterError

REFINE_MODES = ('none', 'embedding', 'geodesic')


def _check(condition: bool, message: str) -> None:
    if not condition:
        raise InvalidParameterError(message)


@dataclass(frozen=True)
class MapParams:
    """Parameters of the per-map precompute (geometry, metric, embedding, triangulation).

    Attributes
    ----------
    robot_radius:
        Obstacles are inflated and the boundary shrunk by this radius (metres, >= 0).
    max_map_vertices:
        Maps with more free-space vertices than this are rejected.
    embedding_dim:
        Dimension m of the Euclidean space the vertices are embedded in (2..32).
    mds_max_iter:
        Maximum SMACOF iterations.
    mds_tolerance:
        SMACOF stops when the relative stress decrease of one iteration falls below this.
    mds_weight_exponent:
        SMACOF weights are ``d_ij ** -mds_weight_exponent``: 0 is plain stress, larger values fit
        short distances more closely (1 is Sammon-like).
    cdt_max_area:
        If > 0, triangle refines the CDT so no triangle is larger (m^2); the Steiner vertices get
        geodesic distances and embedded positions too.
    cdt_min_angle:
        If > 0, triangle's quality refinement with this minimum angle (degrees, <= 34).
    """

    robot_radius: float = 0.0
    max_map_vertices: int = 5000
    embedding_dim: int = 10
    mds_max_iter: int = 300
    mds_tolerance: float = 1e-5
    mds_weight_exponent: float = 0.0
    cdt_max_area: float = 0.0
    cdt_min_angle: float = 0.0

    def __post_init__(self) -> None:
        _check(self.robot_radius >= 0.0, f'robot_radius must be >= 0, got {self.robot_radius}')
        _check(self.max_map_vertices >= 3,
               f'max_map_vertices must be >= 3, got {self.max_map_vertices}')
        _check(2 <= self.embedding_dim <= 32,
               f'embedding_dim must be in [2, 32], got {self.embedding_dim}')
        _check(self.mds_max_iter >= 0, f'mds_max_iter must be >= 0, got {self.mds_max_iter}')
        _check(0.0 < self.mds_tolerance < 1.0,
               f'mds_tolerance must be in (0, 1), got {self.mds_tolerance}')
        _check(0.0 <= self.mds_weight_exponent <= 4.0,
               f'mds_weight_exponent must be in [0, 4], got {self.mds_weight_exponent}')
        _check(self.cdt_max_area >= 0.0, f'cdt_max_area must be >= 0, got {self.cdt_max_area}')
        _check(0.0 <= self.cdt_min_angle <= 34.0,
               f'cdt_min_angle must be in [0, 34] degrees, got {self.cdt_min_angle}')

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'MapParams':
        """Build from a mapping, ignoring keys that are not map parameters."""
        return _from_mapping(cls, values)

    def as_dict(self) -> dict[str, Any]:
        """Return the parameters as a plain dict."""
        return asdict(self)


@dataclass(frozen=True)
class SolverParams:
    """Parameters of one goal-ordering request.

    Attributes
    ----------
    refine:
        ``none`` (the seed paper's method: the SOM order as is), ``embedding`` (2-opt + Or-opt on
        distances in R^m) or ``geodesic`` (additionally, local search with exact geodesic
        distances on candidate pairs from the embedding).
    seed:
        Seed of every random choice of the request (SOM goal order, perturbations).
    snap_tolerance:
        Goals outside the free space but within this distance (metres) are moved onto it; 0
        rejects every goal outside.
    max_goals:
        Requests with more goals are rejected.
    som_neurons_per_goal:
        Ring size of the SOM as a multiple of the number of goals.
    som_learning_rate:
        SOM learning rate mu (0, 1].
    som_gain_decay:
        SOM neighbourhood gain decay alpha per epoch (0, 1).
    som_max_epochs:
        Upper bound on SOM epochs.
    geodesic_neighbours:
        Candidate neighbours per goal for the geodesic local search.
    refine_kicks:
        Perturbation rounds of the iterated local search in ``geodesic`` mode; -1 = automatic
        (10 per goal, at most 50000), 0 = plain local search.
    """

    refine: str = 'geodesic'
    seed: int = 0
    snap_tolerance: float = 0.0
    max_goals: int = 5000
    som_neurons_per_goal: float = 2.5
    som_learning_rate: float = 0.6
    som_gain_decay: float = 0.1
    som_max_epochs: int = 200
    geodesic_neighbours: int = 10
    refine_kicks: int = -1

    def __post_init__(self) -> None:
        _check(self.refine in REFINE_MODES,
               f'refine must be one of {", ".join(REFINE_MODES)}, got {self.refine!r}')
        _check(0 <= self.seed < 2**31, f'seed must be in [0, 2^31), got {self.seed}')
        _check(self.snap_tolerance >= 0.0,
               f'snap_tolerance must be >= 0, got {self.snap_tolerance}')
        _check(self.max_goals >= 1, f'max_goals must be >= 1, got {self.max_goals}')
        _check(1.0 <= self.som_neurons_per_goal <= 10.0,
               f'som_neurons_per_goal must be in [1, 10], got {self.som_neurons_per_goal}')
        _check(0.0 < self.som_learning_rate <= 1.0,
               f'som_learning_rate must be in (0, 1], got {self.som_learning_rate}')
        _check(0.0 < self.som_gain_decay < 1.0,
               f'som_gain_decay must be in (0, 1), got {self.som_gain_decay}')
        _check(self.som_max_epochs >= 1,
               f'som_max_epochs must be >= 1, got {self.som_max_epochs}')
        _check(2 <= self.geodesic_neighbours <= 50,
               f'geodesic_neighbours must be in [2, 50], got {self.geodesic_neighbours}')
        _check(self.refine_kicks >= -1, f'refine_kicks must be >= -1, got {self.refine_kicks}')

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'SolverParams':
        """Build from a mapping, ignoring keys that are not solver parameters."""
        return _from_mapping(cls, values)

    def as_dict(self) -> dict[str, Any]:
        """Return the parameters as a plain dict."""
        return asdict(self)


def _coerce(name: str, default: Any, value: Any) -> Any:
    """Convert a parameter value to the type of its default, refusing lossy conversions."""
    kind = type(default).__name__
    if isinstance(default, str):
        if isinstance(value, str):
            return value
    elif isinstance(value, bool):
        pass
    elif isinstance(default, int):
        if isinstance(value, int) or (isinstance(value, float) and value.is_integer()):
            return int(value)
    elif isinstance(value, (int, float)):
        return float(value)
    raise InvalidParameterError(f'{name} must be of type {kind}, got {value!r}')


def _from_mapping(cls, values: Mapping[str, Any]):
    return cls(**{f.name: _coerce(f.name, f.default, values[f.name])
                  for f in fields(cls) if f.name in values})
