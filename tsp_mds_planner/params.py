"""
The parameter schema: validated, immutable parameter sets, one truth per parameter.

Every parameter is a field of one of the frozen dataclasses below, declared with :func:`param`:
its default, description and allowed range live there and nowhere else. The dataclasses
validate themselves on construction (raising
:class:`~tsp_mds_planner.errors.InvalidParameterError` with a message that names the parameter,
the allowed range and the value); the ROS node generates its parameter descriptors and its
validation from :func:`specs`, and a test checks ``config/params.yaml`` and the README tables
against them.

- :class:`MapParams`: what the per-map precompute depends on (a change re-runs it);
- :class:`GridParams`: the occupancy-grid conversion (a change re-converts the current grid);
- :class:`SolverParams`: what each request uses;
- :class:`ServiceParams`: the scheduler (:class:`~tsp_mds_planner.service.PlannerService`);
- :class:`NodeParams`: the ROS node's own wiring.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
import functools
import math
from typing import Any, Mapping, TypeVar

from .errors import InvalidParameterError

#: Values of ``refine``: ``auto`` is ``geodesic`` up to :data:`SPARSE_ABOVE_GOALS` goals and
#: ``sparse`` above (see :func:`refine_method`).
REFINE_MODES = ('none', 'embedding', 'geodesic', 'sparse', 'auto')
#: ``refine: auto`` runs the sparse refinement above this many goals. Measured on h2 (597
#: reflex vertices), the same SOM tour and kick budget (10 per goal), 3 seeds, median plan time
#: without the SOM, geodesic / sparse: 500 goals 0.30 / 0.58 s, 1000: 0.76 / 1.90 s,
#: 2000: 3.47 / 5.79 s, 3000: 6.56 / 5.51 s, 5000: 14.0 / 8.7 s (the goal matrix alone 6.1 s
#: and 1 GB); tour lengths within -0.11..+0.26 %. Loaded shared 2-core machine.
SPARSE_ABOVE_GOALS = 2500
#: ``refine: geodesic`` and ``embedding`` are refused above this many goals: they hold n x n
#: float64 matrices, at most two at a time (the embedding or geodesic goal matrix and, for an
#: open or fixed end, its copy with the dummy city), 2 * 8 n^2 bytes: 1.6 GB at 10,000 goals,
#: 20 GB at 50,000, which would kill the process instead of planning. ``sparse`` needs no
#: such matrix.
MATRIX_MAX_GOALS = 10000
#: Values of ``unreachable_goals``.
UNREACHABLE_MODES = ('reject', 'skip')
#: Values of ``mds_method``.
MDS_METHODS = ('sparse', 'sgd', 'smacof')
MAP_TOPIC_TYPES = ('polygon', 'occupancy_grid')
#: Values of ``map_update_policy``: plan on the map in service at once, or wait for a map at
#: least as new as the newest map message received before the request.
MAP_UPDATE_POLICIES = ('serve_current', 'wait_for_newest')
#: Words that mean "empty" (off) for string parameters that allow it: an empty string cannot be
#: given on a ROS command line (``-p cache_dir:=`` fails in rcl's argument parser).
EMPTY_WORDS = ('', 'none')
#: Safety bound on requests queued while a map is ready (the worker drains them in order).
MAX_QUEUED_REQUESTS = 10000

_P = TypeVar('_P', bound='ParamSet')


@dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: name, default, description and allowed values.

    ``low``/``high`` bound numbers (``None``: unbounded), ``low_open``/``high_open`` exclude the
    bound itself; ``choices`` lists the allowed strings; ``empty_ok`` marks a string whose empty
    value means "off" (any of :data:`EMPTY_WORDS` is accepted for it); ``read_only`` parameters
    are set at start-up only (the node refuses changes).
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    empty_ok: bool = False
    read_only: bool = False

    @property
    def kind(self) -> type:
        """Python type of the parameter (bool, int, float or str)."""
        return type(self.default)

    def range_text(self) -> str:
        """Return the allowed values in words, e.g. ``[0, 1)``, ``>= 0`` or ``one of a, b``."""
        if self.choices is not None:
            return f'one of {", ".join(self.choices)}'
        if self.low is not None and self.high is not None:
            return (f'{"(" if self.low_open else "["}{_num(self.low)}, {_num(self.high)}'
                    f'{")" if self.high_open else "]"}')
        if self.low is not None:
            return f'{">" if self.low_open else ">="} {_num(self.low)}'
        if self.high is not None:
            return f'{"<" if self.high_open else "<="} {_num(self.high)}'
        return ''

    def coerce(self, value: Any) -> Any:
        """
        Return ``value`` converted to the parameter's type and checked against its range.

        An integer is accepted for a float; lossy conversions (a fractional float for an
        integer, a number for a string, anything for a bool but a bool) are refused.
        """
        kind = self.kind
        if kind is bool:
            ok = isinstance(value, bool)
        elif kind is int:
            ok = not isinstance(value, bool) and (
                isinstance(value, int) or (isinstance(value, float) and value.is_integer()))
        elif kind is float:
            ok = not isinstance(value, bool) and isinstance(value, (int, float))
        else:
            ok = isinstance(value, str)
        if not ok:
            raise InvalidParameterError(
                f'{self.name} must be of type {_TYPE_WORDS[kind]}, got {value!r}')
        value = kind(value)
        if kind is str:
            if self.empty_ok and value.strip().lower() in EMPTY_WORDS:
                return ''
            if self.choices is not None and value not in self.choices:
                raise InvalidParameterError(
                    f'{self.name} must be one of {", ".join(self.choices)}, got {value!r}')
            return value
        if kind is float and not math.isfinite(value):
            raise InvalidParameterError(f'{self.name} must be finite, got {value}')
        if kind in (int, float) and not self._in_range(value):
            raise InvalidParameterError(
                f'{self.name} must be {self._range_phrase()}, got {value}')
        return value

    def _in_range(self, value: float) -> bool:
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return self.high is None or not (
            value > self.high or (self.high_open and value == self.high))

    def _range_phrase(self) -> str:
        text = self.range_text()
        return text if text[:1] in '<>' else f'in {text}'


_TYPE_WORDS = {bool: 'bool', int: 'int', float: 'float', str: 'str'}


def _num(x: float) -> str:
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return f'{x:g}'


def param(default: Any, description: str, **constraints: Any) -> Any:
    """Declare a parameter field: its default, description and constraints (see ParamSpec)."""
    return field(default=default, metadata={'param': (description, constraints)})


@functools.lru_cache(maxsize=None)
def specs(cls: type) -> tuple[ParamSpec, ...]:
    """Return the :class:`ParamSpec` of every field of a parameter dataclass, in order."""
    out = []
    for f in fields(cls):
        description, constraints = f.metadata['param']
        out.append(ParamSpec(name=f.name, default=f.default, description=description,
                             **constraints))
    return tuple(out)


@dataclass(frozen=True)
class ParamSet:
    """
    Base of the parameter dataclasses.

    Fields declared with :func:`param` are converted and checked on construction.
    """

    def __post_init__(self) -> None:
        for spec in specs(type(self)):
            object.__setattr__(self, spec.name, spec.coerce(getattr(self, spec.name)))

    @classmethod
    def from_mapping(cls: type[_P], values: Mapping[str, Any]) -> _P:
        """Build from a mapping, ignoring keys that are not parameters of this class."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})

    def as_dict(self) -> dict[str, Any]:
        """Return the parameters as a plain dict."""
        return asdict(self)


@dataclass(frozen=True)
class MapParams(ParamSet):
    """Parameters of the per-map precompute (geometry, metric, embedding, triangulation)."""

    robot_radius: float = param(
        0.0, 'Obstacles are inflated and the boundary shrunk by this radius r (m). Relative to '
        "the map's polygons (for a grid: the simplified outlines), no point of the free space is "
        'closer than r to an obstacle or the boundary, and every point at least 1.083 r from all '
        'of them is kept (edges are offset by exactly r, corners by tangent segments, two per '
        'quarter turn): a door wider than 2.17 r stays open, one narrower than 2 r closes.',
        low=0.0, high=1000.0)
    max_map_vertices: int = param(
        25000, 'Maps with more free-space vertices are rejected (a coarse guard, checked as '
        'soon as the vertices are known, for an occupancy grid before its polygons are '
        'built): at 25000 vertices all reflex the precompute reaches the default '
        'max_precompute_memory. Raise both for larger maps.', low=3, high=1_000_000)
    max_precompute_memory: int = param(
        4096, 'Maps whose precompute needs more memory (MiB) by the estimate 6 R^2 bytes + '
        '(4000 + 64 mds_pivots) V bytes + 32 MiB (V free-space vertices, R of them reflex; plus '
        '24 bytes per vertex pair of the largest component with mds_method sgd or smacof) are '
        'rejected before the precompute starts, naming the estimate; 0: no limit. Per map: the '
        'node holds the map in service and the one being prepared. Not part of the '
        'precompute cache key.', low=0, high=1 << 30)
    min_component_area: float = param(
        0.0, 'Free-space components smaller than this (m^2) are dropped (the largest is always '
        'kept), so specks do not burden the embedding or reject goals.', low=0.0)
    embedding_dim: int = param(
        10, 'Dimension m of the MDS embedding of the geodesic distances (the paper uses 5 or 10).',
        low=2, high=32)
    mds_method: str = param(
        'sparse', 'Embedding method: sparse (exact distances from mds_pivots pivots and '
        'between vertices at most 2 CDT edges apart, Pivot MDS start, SGD on the sparse '
        'stress: no V x V matrix), sgd (stochastic-gradient stress majorization of all vertex '
        'pairs, Zheng et al. 2018) or smacof (Guttman transforms of all pairs, as in the seed '
        'paper); sgd and smacof hold V x V matrices.', choices=MDS_METHODS)
    mds_pivots: int = param(
        128, 'Pivots of the sparse embedding per free-space component (max-min: each the '
        'vertex farthest from those before); a component with fewer vertices uses them all.',
        low=3, high=10000)
    mds_max_iter: int = param(
        300, 'Maximum SGD epochs or SMACOF iterations.', low=0, high=100_000)
    mds_tolerance: float = param(
        1e-4, 'Stop when an epoch (SGD, after its annealing epochs) or an iteration (SMACOF) '
        "lowers the stress by less than this, relative (1e-4: the sparse embedding's stress "
        'over all pairs as with 1e-5 to four digits on the benchmark maps, in a fifth fewer '
        'epochs).',
        low=0.0, high=1.0, low_open=True, high_open=True)
    mds_weight_exponent: float = param(
        0.0, 'Stress weights d_ij^-exponent: 0 plain stress, 1 Sammon-like.',
        low=0.0, high=4.0)
    mds_seed: int = param(0, 'Seed of the SGD pair order.', low=0, high=2**31 - 1)
    cdt_max_area: float = param(
        0.0, 'If > 0, the CDT is refined so no triangle is larger (m^2); the Steiner points are '
        'embedded too.', low=0.0)
    cdt_min_angle: float = param(
        0.0, 'If > 0, CDT quality refinement with this minimum angle (degrees).',
        low=0.0, high=34.0)


@dataclass(frozen=True)
class GridParams(ParamSet):
    """Parameters of the occupancy-grid conversion into a polygonal domain."""

    free_threshold: int = param(
        25, 'Occupancy grid cells with a value in 0..free_threshold are free; others and '
        'unknown (-1) are obstacles.', low=0, high=100)
    min_obstacle_area: float = param(
        0.0, 'Obstacles of an occupancy grid smaller than this (m^2) are dropped as noise.',
        low=0.0)
    simplify_tolerance: float = param(
        -1.0, 'Tolerance t (m) of the topology-preserving simplification of the traced cell '
        'outlines; negative (the default): one cell, but at least 0.05 m; 0 keeps the '
        'staircases. No outline point moves farther than t, so geodesics stay within about t '
        "of the grid's and the free space at robot_radius r stays at least r - t from every "
        'occupied or unknown cell.', low=-1.0, high=1000.0)


@dataclass(frozen=True)
class SolverParams(ParamSet):
    """Parameters of one goal-ordering request."""

    refine: str = param(
        'auto', "Tour refinement after the SOM: none (the paper's method), embedding "
        '(2-opt/Or-opt in R^m), geodesic (then iterated local search on the exact n x n '
        'geodesic goal matrix), sparse (the same search on exact geodesics computed only for '
        'the pairs it needs, memoized: no n x n matrix, for large goal sets) or auto (geodesic '
        f'up to {SPARSE_ABOVE_GOALS} goals, sparse above).', choices=REFINE_MODES)
    seed: int = param(0, 'Seed of every random choice of a request.', low=0, high=2**31 - 1)
    snap_tolerance: float = param(
        0.0, 'Goals outside the free space but within this distance (m) are moved onto it; 0 '
        'rejects them.', low=0.0, high=1e6)
    max_goals: int = param(50000, 'Requests with more goals are rejected.', low=1,
                           high=1_000_000)
    max_robots: int = param(
        64, 'plan_fleet requests with more robots (starts) are rejected.', low=1, high=10_000)
    unreachable_goals: str = param(
        'reject', 'Goals outside the free space or not reachable from the start (goal 0 or '
        'the start pose): reject the request, or skip them (the tour covers the reachable goals '
        'and lists the skipped).',
        choices=UNREACHABLE_MODES)
    som_neurons_per_goal: float = param(
        2.5, 'SOM ring size as a multiple of the number of goals.', low=1.0, high=10.0)
    som_learning_rate: float = param(
        0.6, 'SOM learning rate mu.', low=0.0, high=1.0, low_open=True)
    som_gain_decay: float = param(
        0.1, 'SOM neighbourhood gain decay alpha per epoch.', low=0.0, high=1.0,
        low_open=True, high_open=True)
    som_max_epochs: int = param(200, 'Upper bound on SOM epochs.', low=1, high=1_000_000)
    geodesic_neighbours: int = param(
        10, 'Candidate neighbours per goal of the local searches.', low=2, high=50)
    refine_kicks: int = param(
        -1, 'Perturbation rounds of the iterated local search on exact geodesics (geodesic and '
        'sparse); -1 automatic (10 per goal, at most 50000), 0 plain local search.',
        low=-1, high=1_000_000)
    refine_time_limit: float = param(
        0.0, 'Wall-time budget (s) of the refinement step, counted from its start (goal '
        'distances included): no further kicks of the iterated local search start after it '
        '(checked every 256 kicks; the plain local search always completes). 0: no limit, '
        'the kicks run to refine_kicks and the same inputs give the same tour; a limit > 0 '
        "bounds the time, but the tour then depends on the machine's speed and load.",
        low=0.0, high=1e6)


@dataclass(frozen=True)
class ServiceParams(ParamSet):
    """Parameters of the request scheduler."""

    map_update_policy: str = param(
        'serve_current', 'Which map a request is planned on while a newer map message is being '
        'prepared: serve_current plans at once on the map in service (a tour on a map a few '
        'seconds old is still a good order, and the local planner handles new obstacles); '
        "wait_for_newest waits (bounded by the request's timeout) for the newest map message "
        'received before the request, or a newer one. After a change of a map parameter every '
        'request waits for the map built with it.', choices=MAP_UPDATE_POLICIES)
    max_pending_requests: int = param(
        16, 'Requests waiting for a map (none in service with the current map parameters, or '
        'under wait_for_newest a newer one being prepared) are bounded by this; overflow drops '
        'the oldest topic request, or refuses a plan_tour call or goal with BUSY.',
        low=1, high=MAX_QUEUED_REQUESTS)
    replan_on_map_change: bool = param(
        True, 'When a map with new content (or new map parameters) goes into service, re-plan '
        'the last answered goals-topic request on it and publish the new tour, at most once per '
        'preparation; an unchanged map message re-plans nothing.')
    cache_dir: str = param(
        '~/.cache/tsp_mds_planner', 'Directory of the persistent precompute cache (~ expanded; '
        'default $TSP_MDS_PLANNER_CACHE_DIR if set); empty or none disables the cache.',
        empty_ok=True)


@dataclass(frozen=True)
class NodeParams(ParamSet):
    """Parameters of the ROS node's wiring (topics, frames, the robot's pose, answers)."""

    frame_id: str = param(
        'map', "Map frame used when a map message has an empty header.frame_id. The robot's "
        'pose and goals in other frames are looked up in TF into the map frame (the frame of '
        'the map in service; before the first map, this).')
    return_to_start: bool = param(
        True, "A goals-topic tour returns to its start (pose 0, or the robot's pose with "
        'start_from_robot); false plans an open tour, optimized to end at whichever goal makes '
        'it shortest.')
    start_from_robot: bool = param(
        False, "A goals-topic tour begins at the robot's pose (as a plan_tour request without "
        'use_start and start_at_first_goal), pose 0 being a goal like the others; false: it '
        'begins at pose 0.')
    robot_base_frame: str = param(
        'base_link', 'Frame of the robot: its pose is the TF transform from the map frame to '
        'this frame (where tf2_ros is available), else the newest pose on robot_pose_topic.')
    robot_pose_topic: str = param(
        'amcl_pose', 'geometry_msgs/PoseWithCovarianceStamped topic (reliable, transient local, '
        "as AMCL publishes it) whose newest pose is the robot's when TF has none.")
    robot_pose_timeout: float = param(
        0.0, 'Seconds: a robot pose older than this (by its stamp) is refused with '
        'NO_ROBOT_POSE; 0 accepts any age, since AMCL publishes only after its filter updates '
        'and a robot at rest has an old pose.', low=0.0, high=1e6)
    map_topic_type: str = param(
        'polygon', 'Map input: polygon (geometry_msgs/PolygonStamped on polygon_map) or '
        'occupancy_grid (nav_msgs/OccupancyGrid on map, as map_server publishes it).',
        choices=MAP_TOPIC_TYPES, read_only=True)
    lifecycle: bool = param(
        False, 'Run as a managed (rclpy.lifecycle) node: it starts unconfigured and is '
        'configured and activated through its lifecycle services (nav2_lifecycle_manager, '
        'bond_timeout 0); false: a plain node that serves at once.', read_only=True)
    map_wait_timeout: float = param(
        30.0, 'Seconds a plan_tour service call or action goal with timeout 0 may wait for a map '
        'to plan on (only while there is none: no map in service yet, a change of a map '
        'parameter being applied, or under wait_for_newest a newer map being prepared); then '
        'NO_MAP or TIMEOUT.', low=0.0, high=1e6, low_open=True)
    result_timeout: float = param(
        10.0, "Seconds the plan_tour action server keeps a finished goal's result for late "
        "result requests (rclpy's default is 900 s, which holds the memory of every result "
        'for 15 minutes); a finished goal keeps its result only, not its goal poses.',
        low=0.0, high=1e6, low_open=True, read_only=True)


def refine_method(refine: str, goals: int) -> str:
    """Return the refinement a request of ``goals`` goals runs: ``refine``, ``auto`` resolved."""
    if refine != 'auto':
        return refine
    return 'sparse' if goals > SPARSE_ABOVE_GOALS else 'geodesic'


#: Every parameter set, in the order the node declares them.
PARAMETER_SETS = (NodeParams, MapParams, GridParams, SolverParams, ServiceParams)


def default_text(spec: ParamSpec) -> str:
    """Return the default as written in YAML and the README (``true``, ``0.0``, ``geodesic``)."""
    if spec.kind is bool:
        return 'true' if spec.default else 'false'
    if spec.kind is str:
        return spec.default if spec.default else "''"
    return repr(spec.default)


def markdown_table(cls: type) -> str:
    """Return the README table of a parameter dataclass: name, default, allowed values, meaning."""
    rows = ['| name | default | allowed | meaning |', '|---|---|---|---|']
    for spec in specs(cls):
        allowed = spec.range_text() or spec.kind.__name__
        if spec.read_only:
            allowed += ', read-only'
        rows.append(f'| `{spec.name}` | `{default_text(spec)}` | {allowed} | '
                    f'{spec.description} |')
    return '\n'.join(rows)
