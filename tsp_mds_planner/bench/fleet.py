"""
``tsp_mds_benchmark --fleet``: k robots' tours against OR-Tools, PyVRP and cluster-first.

Every instance is a map, n goals (``sample_goals`` in the largest free-space component,
clearance 0.05 m, seed ``1000 + n`` as in the suite) and k starts drawn the same way with the
seed ``START_SEED_BASE + 10 n + k``; every robot's tour is closed (back to its start) or open
(ends at its last goal). On each instance, in this order:

1. ours, :meth:`~tsp_mds_planner.planner.TourPlanner.plan_fleet` with its defaults: min-max,
   then min-sum (plan time, makespan, total length);
2. the ablation of the initial split, same budget (the default kicks): min-max with the
   cluster-first k-means split and with a random split (the k-ring SOM is row 1);
3. the cluster-first baseline: the same k-means split (``initial_routes('kmeans')``), then one
   :meth:`~tsp_mds_planner.planner.TourPlanner.plan` per cluster from its robot's start, no
   move between the routes;
4. OR-Tools routing on the exact geodesic matrix of the goals, starts (and ends) in integer
   millimetres (``RegisterTransitMatrix``), one vehicle per robot from its start (closed: back
   to it; open: to a dummy end node reached at no cost; fixed: to its end), arc cost plus a
   global span cost with coefficient :data:`SPAN_COST_COEFFICIENT` (min-max), guided local
   search, each time limit of ``--fleet-time-limits`` (default 10 s and 60 s);
5. PyVRP (multi-depot, one vehicle type per robot with its own depots, min-sum) on the same
   matrix for ``--pyvrp-seconds`` (default 30 s).

Every peer's routes are measured on the same float matrix; ours' lengths are the planner's
exact ones (checked against that matrix). Gaps are ``100 (x / y - 1)`` in percent against
OR-Tools with the longest time limit (min-max) and PyVRP (min-sum). The 20,000-goal, 10-robot
scale case on h2 runs in a fresh process (:mod:`.probe`): plan time, peak RSS, every goal
once, every path collision-free.

Instances are merged into an existing ``fleet.json`` of ``--out`` by name (a run of a subset,
e.g. ``--fleet-only h2,ta``, replaces those and keeps the others; ``--fleet-fresh`` starts
over), and the files are written after every instance, so an interrupted run resumes by
running the missing ones. ``--quick`` (a small grid, short limits, under a minute) writes
``fleet_quick.json`` / ``fleet_quick.md`` instead and never touches the full run's files.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import os
from pathlib import Path
import subprocess
import time
from typing import Any, Callable, Sequence

import numpy as np

from .machine import machine_info
from .peers import guided_local_search
from .report import fmt, write_json
from .results import percent_above
from .suite import GOAL_CLEARANCE, GOAL_SEED_BASE, load_suite_map, MapLocations, SuiteError
from ..geometry.polygon_map import PolygonMap
from ..ordering.fleet import DEFAULT_SPLITS, FleetCities, initial_routes
from ..params import MapParams, SolverParams
from ..planner import FleetTour, TourPlanner
from ..tools.synthetic_maps import sample_goals

__all__ = ['FLEET_MAPS', 'FleetCase', 'FleetSettings', 'fleet_grid', 'fleet_markdown',
           'fleet_summary', 'render_fleet', 'run_fleet', 'scale_probe', 'solve_ortools_fleet',
           'solve_pyvrp_fleet']

#: Map labels -> map names: CTU maps (``ctu/``, the CTU maps folder) and map_server maps
#: (``real/``, the real maps folder, converted with robot_radius 0).
FLEET_MAPS = {'h2': 'ctu/h2.yaml', 'ta': 'ctu/ta.yaml', 'warehouse': 'ctu/warehouse.yaml',
              'potholes': 'ctu/potholes17.yaml', 'diag_basement': 'real/diag_basement.yaml',
              'nav2_warehouse': 'real/nav2_warehouse.yaml',
              'nav2_tb3_sandbox': 'real/nav2_tb3_sandbox.yaml'}
REAL_PREFIX = 'real/'
#: The issue's grid: maps x robots x goals, closed; open tours for OPEN_ROBOTS; the large rows.
GRID_MAPS = ('h2', 'ta', 'warehouse', 'potholes', 'diag_basement', 'nav2_warehouse')
GRID_ROBOTS = (2, 3, 5, 8)
GRID_GOALS = (100, 500)
OPEN_ROBOTS = 3
LARGE_GOALS, LARGE_MAPS, LARGE_ROBOTS = 2000, ('h2', 'warehouse'), (3, 8)
#: The scale case: goals and robots on h2, in a fresh process.
SCALE_MAP, SCALE_GOALS, SCALE_ROBOTS = 'h2', 20000, 10
#: --quick: a small grid on two maps, short time limits, a small scale case.
QUICK_MAPS, QUICK_ROBOTS, QUICK_GOALS = ('h2', 'nav2_tb3_sandbox'), (2, 3), (40,)
QUICK_TIME_LIMITS, QUICK_PYVRP_SECONDS, QUICK_SCALE = (0.5, 1.0), 1.0, (300, 3)
TIME_LIMITS, PYVRP_SECONDS = (10.0, 60.0), 30.0
#: Starts of n goals and k robots are drawn with the seed START_SEED_BASE + 10 n + k.
START_SEED_BASE = 7000
#: Peers' integer costs: metres to millimetres.
MM_PER_M = 1000.0
#: OR-Tools min-max: the span (longest route) costs this much per millimetre, arcs 1.
SPAN_COST_COEFFICIENT = 100
#: Targets of the issue.
TARGET_MEAN_GAP, TARGET_GAP, TARGET_SHARE = 1.0, 3.0, 95.0   # %, %, % of the instances
TARGET_TIME_FRACTION, TARGET_TIME_MAX_GOALS = 0.1, 500       # of OR-Tools' longest limit
TARGET_LARGE_SECONDS = 10.0                                  # and ahead of OR-Tools 10 s
TARGET_MINSUM_GAP, TARGET_MINSUM_SECONDS = 1.0, 3.0           # % of PyVRP, s
TARGET_SCALE_SECONDS, TARGET_SCALE_MB = 60.0, 2048.0          # s, MiB (2 GB)
#: The scale case's process is stopped after this long (s): ten times its target.
SCALE_TIMEOUT_SECONDS = 10 * TARGET_SCALE_SECONDS
#: The ablation's splits (min-max, same budget); 'som' is ours.
SPLITS = ('som', 'kmeans', 'random')

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


@dataclass(frozen=True)
class FleetCase:
    """One instance: a map label, n goals, k robots, how every tour ends."""

    map: str  # noqa: A003 (the map label, as in the JSON)
    n: int
    k: int
    end_mode: str = 'closed'

    @property
    def name(self) -> str:
        """Instance name, e.g. ``h2_n100_k3`` or ``h2_n100_k3_open``."""
        tail = '' if self.end_mode == 'closed' else f'_{self.end_mode}'
        return f'{self.map}_n{self.n}_k{self.k}{tail}'

    @property
    def goal_seed(self) -> int:
        """Seed of the goals (the suite's)."""
        return GOAL_SEED_BASE + self.n

    @property
    def start_seed(self) -> int:
        """Seed of the starts."""
        return START_SEED_BASE + 10 * self.n + self.k


def fleet_grid(maps: Sequence[str] = GRID_MAPS, robots: Sequence[int] = GRID_ROBOTS,
               goals: Sequence[int] = GRID_GOALS, large: bool = True) -> list[FleetCase]:
    """Return the issue's instances (closed for every k, open for k = 3, the n = 2000 rows)."""
    cases = []
    for m in maps:
        for n in goals:
            cases += [FleetCase(m, n, k) for k in robots]
            if OPEN_ROBOTS in robots:
                cases.append(FleetCase(m, n, OPEN_ROBOTS, 'open'))
        if large and m in LARGE_MAPS:
            cases += [FleetCase(m, LARGE_GOALS, k) for k in LARGE_ROBOTS]
    return cases


@dataclass
class FleetSettings:
    """What ``--fleet`` runs (see ``tsp_mds_benchmark --help``)."""

    cases: list[FleetCase]
    time_limits: tuple[float, ...] = TIME_LIMITS
    pyvrp_seconds: float = PYVRP_SECONDS
    scale: tuple[int, int] | None = (SCALE_GOALS, SCALE_ROBOTS)
    peers: bool = True
    seed: int = 0
    quick: bool = False
    reuse_peers: bool = False
    git: str | None = None   # the code's commit, recorded with each instance

    def to_dict(self) -> dict[str, Any]:
        """Return the options recorded in ``fleet.json``."""
        return {'time_limits': list(self.time_limits), 'pyvrp_seconds': self.pyvrp_seconds,
                'scale': list(self.scale) if self.scale else None, 'peers': self.peers,
                'reuse_peers': self.reuse_peers,
                'seed': self.seed, 'quick': self.quick,
                'span_cost_coefficient': SPAN_COST_COEFFICIENT,
                'cost_unit': 'integer millimetres', 'start_seed_base': START_SEED_BASE,
                'goal_seed_base': GOAL_SEED_BASE, 'clearance': GOAL_CLEARANCE}


def load_fleet_map(label: str, locations: MapLocations, real_dir: Path) -> PolygonMap:
    """
    Return the polygon map of a :data:`FLEET_MAPS` label (map_server maps: radius 0).

    Raises
    ------
    SuiteError
        For an unknown label or a missing file.

    """
    if label not in FLEET_MAPS:
        raise SuiteError(f'unknown fleet map {label!r} (known: {", ".join(FLEET_MAPS)})')
    name = FLEET_MAPS[label]
    if not name.startswith(REAL_PREFIX):
        return load_suite_map(locations.path(name))[0]
    path = Path(real_dir) / name[len(REAL_PREFIX):]
    if not path.is_file():
        raise SuiteError(f'real map {label} not found at {path} (--real-dir)')
    from ..io.map_server import load_occupancy_grid
    from ..io.occupancy_grid import grid_to_polygons
    from ..planner import build_map

    params = MapParams(robot_radius=0.0)
    grid = load_occupancy_grid(path)
    conv = grid_to_polygons(grid.cells, grid.resolution, grid.origin,
                            max_map_vertices=params.max_map_vertices)
    return build_map(conv.boundary, conv.obstacles, params)


# ----------------------------------------------------------------------------------------- peers

def _millimetres(dist: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(dist)):
        raise ValueError('distance matrix has non-finite entries (unreachable pairs)')
    return np.round(np.asarray(dist) * MM_PER_M).astype(np.int64)


def route_lengths(dist: np.ndarray, n: int, routes: Sequence[Sequence[int]],
                  end_modes: Sequence[str], ends: Sequence[int | None]) -> list[float]:
    """
    Return each robot's length on ``dist``.

    Goals are ``0..n-1``, robot r's start ``n + r``; a route runs through its goals, then back
    to its start (closed), nowhere (open) or to ``ends[r]`` (fixed).
    """
    out = []
    for r, (route, mode) in enumerate(zip(routes, end_modes)):
        cities = [n + r, *[int(g) for g in route]]
        if mode == 'closed':
            cities.append(n + r)
        elif mode == 'fixed':
            cities.append(int(ends[r]))
        out.append(float(dist[cities[:-1], cities[1:]].sum()) if len(cities) > 1 else 0.0)
    return out


def solve_ortools_fleet(dist: np.ndarray, n: int, k: int, end_modes: Sequence[str],
                        ends: Sequence[int | None], seconds: float,
                        span: bool = True) -> list[list[int]]:
    """
    Each robot's goals (in order) by OR-Tools routing; see the module docstring.

    ``dist`` is the geodesic matrix of the goals (``0..n-1``), the starts (``n..n+k-1``) and
    any fixed ends (``ends[r]``, a row of ``dist``); open routes end at a dummy node.
    """
    from ortools.constraint_solver import pywrapcp

    mm = _millimetres(dist)
    size = len(mm)
    opened = [r for r in range(k) if end_modes[r] == 'open']
    full = np.zeros((size + len(opened), size + len(opened)), dtype=np.int64)
    full[:size, :size] = mm   # a dummy end is reached from anywhere (and left) at no cost
    tails = []
    for r in range(k):
        mode = end_modes[r]
        tails.append(n + r if mode == 'closed' else int(ends[r]) if mode == 'fixed'
                     else size + opened.index(r))
    manager = pywrapcp.RoutingIndexManager(len(full), k, [n + r for r in range(k)], tails)
    routing = pywrapcp.RoutingModel(manager)
    transit = routing.RegisterTransitMatrix(full.tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    if span:
        horizon = int(full.max()) * (n + 2) + 1
        routing.AddDimension(transit, 0, horizon, True, 'distance')
        routing.GetDimensionOrDie('distance').SetGlobalSpanCostCoefficient(
            SPAN_COST_COEFFICIENT)
    solution = routing.SolveWithParameters(guided_local_search(seconds))
    if solution is None:
        raise RuntimeError('OR-Tools found no solution')
    routes = []
    for r in range(k):
        route, index = [], solution.Value(routing.NextVar(routing.Start(r)))
        while not routing.IsEnd(index):
            route.append(manager.IndexToNode(index))
            index = solution.Value(routing.NextVar(index))
        routes.append(route)
    return routes


def solve_pyvrp_fleet(dist: np.ndarray, points: np.ndarray, n: int, k: int,
                      end_modes: Sequence[str], ends: Sequence[int | None], seconds: float,
                      seed: int = 0) -> list[list[int]]:
    """
    Each robot's goals (in order) by PyVRP (min-sum, multi-depot); see the module docstring.

    Depots: the k starts, then one end depot per robot that does not return to its start (a
    dummy reached at no cost for open routes, the end's row of ``dist`` for fixed ones); the
    goals are the clients.
    """
    import pyvrp
    from pyvrp.stop import MaxRuntime

    mm = _millimetres(dist)
    rows = [n + r for r in range(k)]            # location -> row of ``dist`` (-1: dummy)
    end_depot = []
    for r in range(k):
        if end_modes[r] == 'closed':
            end_depot.append(r)
        else:
            end_depot.append(len(rows))
            rows.append(int(ends[r]) if end_modes[r] == 'fixed' else -1)
    depots = len(rows)
    rows += list(range(n))
    idx = np.array([max(i, 0) for i in rows])
    matrix = mm[np.ix_(idx, idx)]
    dummy = np.array([i < 0 for i in rows])
    matrix[dummy, :] = 0
    matrix[:, dummy] = 0
    xy = [points[i] if i >= 0 else points[n] for i in rows]
    data = pyvrp.ProblemData(
        locations=[pyvrp.Location(float(x), float(y)) for x, y in xy],
        clients=[pyvrp.Client(location=depots + g) for g in range(n)],
        depots=[pyvrp.Depot(location=d) for d in range(depots)],
        vehicle_types=[pyvrp.VehicleType(1, start_depot=r, end_depot=end_depot[r])
                       for r in range(k)],
        distance_matrices=[matrix], duration_matrices=[np.zeros_like(matrix)])
    result = pyvrp.solve(data, stop=MaxRuntime(seconds), seed=seed, collect_stats=False,
                         display=False)
    if not result.best.is_feasible():
        raise RuntimeError('PyVRP found no feasible solution')
    routes: list[list[int]] = [[] for _ in range(k)]
    for route in result.best.routes():
        routes[route.vehicle_type()] = [int(a.idx) for a in route if a.is_client()]
    return routes


# -------------------------------------------------------------------------------------- instance

def _load() -> list[float] | None:
    try:
        return [float(x) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def _uptime() -> str | None:
    try:
        return subprocess.run(['uptime'], capture_output=True, text=True, timeout=5,
                              check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


def _solution(makespan: float, total: float, seconds: float, **extra: Any) -> dict[str, Any]:
    return {'makespan': makespan, 'total_length': total, 'seconds': seconds, **extra}


def _ours(planner: TourPlanner, goals: np.ndarray, starts: np.ndarray, modes: list[str],
          objective: str, split: str | None, seed: int, dist: np.ndarray) -> dict[str, Any]:
    t0 = time.perf_counter()
    fleet: FleetTour = planner.plan_fleet(goals, starts, SolverParams(seed=seed),
                                          end_modes=modes, objective=objective, split=split)
    wall = time.perf_counter() - t0
    n = len(goals)
    visited = np.concatenate([t.order for t in fleet.tours])
    lengths = [t.length for t in fleet.tours]
    check = route_lengths(dist, n, [t.order for t in fleet.tours], modes, [None] * len(modes))
    return _solution(fleet.makespan, fleet.total_length, wall,
                     plan_seconds=fleet.plan_seconds, refine=fleet.refine,
                     lengths=lengths, goals_per_robot=[len(t.order) for t in fleet.tours],
                     every_goal_once=sorted(visited.tolist()) == list(range(n)),
                     matrix_difference=float(max(abs(a - b) for a, b in zip(lengths, check))),
                     timings=dict(fleet.timings))


def _cluster_first(planner: TourPlanner, goals: np.ndarray, starts: np.ndarray,
                   modes: list[str], seed: int) -> dict[str, Any]:
    """k-means split (the planner's own), then one plan() per cluster from its robot."""
    n, k = len(goals), len(starts)
    t0 = time.perf_counter()
    points = np.vstack([goals, starts])
    cities = FleetCities(points=points, lifted=planner.lift(points), goals=n,
                         starts=np.arange(n, n + k, dtype=np.int64),
                         tails=np.array([n + r if modes[r] == 'closed' else -1
                                         for r in range(k)], dtype=np.int64),
                         end_modes=tuple(modes))
    params = SolverParams(seed=seed)
    routes, _ = initial_routes('kmeans', cities, params, 'minmax')
    lengths = []
    for r, route in enumerate(routes):
        mine = np.asarray(route)[np.asarray(route) < n]
        if len(mine):
            lengths.append(planner.plan(goals[mine], params, start=starts[r],
                                        end_mode=modes[r]).length)
        else:
            lengths.append(0.0)
    return _solution(max(lengths), float(sum(lengths)), time.perf_counter() - t0,
                     lengths=lengths)


def _peer(solve: Callable[[], list[list[int]]], dist: np.ndarray, n: int,
          modes: list[str]) -> dict[str, Any]:
    t0 = time.perf_counter()
    try:
        routes = solve()
    except RuntimeError as exc:
        return {'error': str(exc), 'seconds': time.perf_counter() - t0}
    seconds = time.perf_counter() - t0
    lengths = route_lengths(dist, n, routes, modes, [None] * len(modes))
    visited = sorted(g for r in routes for g in r)
    return _solution(max(lengths), float(sum(lengths)), seconds, lengths=lengths,
                     every_goal_once=visited == list(range(n)))


def _stored_peers(stored: dict[str, Any] | None, case: FleetCase,
                  starts: np.ndarray) -> dict[str, Any] | None:
    """Return the OR-Tools and PyVRP results of a stored run of this very instance, if any."""
    same = (bool(stored) and stored.get('goal_seed') == case.goal_seed
            and stored.get('start_seed') == case.start_seed
            and np.shape(stored.get('starts')) == starts.shape
            and np.allclose(stored['starts'], starts))
    if not same or not any(name.startswith('ortools_') for name in stored.get('peers', {})):
        return None
    kept = {name: p for name, p in stored['peers'].items() if name != 'cluster_first'}
    origin = {'load_average': stored.get('load_average'), 'git': stored.get('git'),
              'started': stored.get('started')}
    return {name: {**p, 'reused_from': p.get('reused_from', origin)}
            for name, p in kept.items()}


def run_case(case: FleetCase, planner: TourPlanner, settings: FleetSettings,
             stored: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    Every solver on one instance (the module docstring's order); plain JSON data.

    With ``settings.reuse_peers``, the OR-Tools and PyVRP results of ``stored`` (an earlier
    run of the same instance: same goals and starts) are kept instead of re-run, marked with
    ``reused_from`` (that run's load, code and time); everything else runs again.
    """
    load_before = _load()
    comp = planner.map.components[0]
    goals = sample_goals(comp, case.n, case.goal_seed, clearance=GOAL_CLEARANCE)
    starts = sample_goals(comp, case.k, case.start_seed, clearance=GOAL_CLEARANCE)
    modes = [case.end_mode] * case.k
    seed = settings.seed
    t0 = time.perf_counter()
    points = np.vstack([goals, starts])
    dist = planner.metric.distance_matrix(planner.metric.point_set(points))
    matrix_seconds = time.perf_counter() - t0
    n, k = case.n, case.k
    ours = {'minmax': _ours(planner, goals, starts, modes, 'minmax', None, seed, dist),
            'minsum': _ours(planner, goals, starts, modes, 'minsum', None, seed, dist)}
    ablation = {'som': ours['minmax']}
    for split in SPLITS[1:]:
        ablation[split] = _ours(planner, goals, starts, modes, 'minmax', split, seed, dist)
    # Min-sum runs the search from every start of DEFAULT_SPLITS (ours); each alone beside it.
    ablation_minsum = {split: _ours(planner, goals, starts, modes, 'minsum', split, seed, dist)
                       for split in DEFAULT_SPLITS['minsum']}
    peers: dict[str, Any] = {'cluster_first': _cluster_first(planner, goals, starts, modes,
                                                             seed)}
    reused = _stored_peers(stored, case, starts) if settings.reuse_peers else None
    if reused is not None:
        peers.update(reused)
    elif settings.peers:
        for limit in settings.time_limits:
            peers[f'ortools_{limit:g}s'] = _peer(
                lambda limit=limit: solve_ortools_fleet(dist, n, k, modes, [None] * k, limit),
                dist, n, modes)
            peers[f'ortools_{limit:g}s']['time_limit'] = limit
        peers['pyvrp'] = _peer(
            lambda: solve_pyvrp_fleet(dist, points, n, k, modes, [None] * k,
                                      settings.pyvrp_seconds, seed=seed), dist, n, modes)
        peers['pyvrp']['time_limit'] = settings.pyvrp_seconds
    return {'name': case.name, 'map': case.map, 'map_file': FLEET_MAPS[case.map], 'n': n,
            'k': k, 'end_mode': case.end_mode, 'goal_seed': case.goal_seed,
            'start_seed': case.start_seed, 'starts': starts.tolist(),
            'map_vertices': planner.map.num_vertices, 'matrix_seconds': matrix_seconds,
            'ours': ours, 'ablation': ablation, 'ablation_minsum': ablation_minsum,
            'peers': peers,
            'load_average': [load_before, _load()], 'git': settings.git,
            'started': time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}


# ------------------------------------------------------------------------------------ scale case

def scale_probe(job: dict[str, Any]) -> dict[str, Any]:
    """
    Run the scale case in this (fresh) process.

    ``job`` has ``path``, ``n``, ``k``, ``seed``; returns the plan time, the RSS after the
    precompute and after the plan, and the checks.
    """
    import resource

    import shapely
    from shapely.geometry import LineString

    def peak_rss_mb() -> float:  # ru_maxrss is in KiB on Linux
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    pmap, _ = load_suite_map(job['path'])
    planner = TourPlanner.precompute(pmap)
    rss_pre = peak_rss_mb()
    n, k = int(job['n']), int(job['k'])
    case = FleetCase(SCALE_MAP, n, k)
    comp = pmap.components[0]
    goals = sample_goals(comp, n, case.goal_seed, clearance=GOAL_CLEARANCE)
    starts = sample_goals(comp, k, case.start_seed, clearance=GOAL_CLEARANCE)
    t0 = time.perf_counter()
    fleet = planner.plan_fleet(goals, starts, SolverParams(seed=int(job.get('seed', 0))))
    wall = time.perf_counter() - t0
    peak = peak_rss_mb()
    visited = np.concatenate([t.order for t in fleet.tours])
    free = pmap.free_space.buffer(1e-6)
    collision_free = all(bool(shapely.covers(free, LineString(t.path)))
                         for t in fleet.tours if len(t.path) > 1)
    return {'map': SCALE_MAP, 'n': n, 'k': k, 'seconds': wall,
            'plan_seconds': fleet.plan_seconds, 'timings': dict(fleet.timings),
            'refine': fleet.refine, 'makespan': fleet.makespan,
            'total_length': fleet.total_length,
            'goals_per_robot': [len(t.order) for t in fleet.tours],
            'every_goal_once': sorted(visited.tolist()) == list(range(n)),
            'collision_free': collision_free, 'precompute_rss_mb': rss_pre,
            'peak_rss_mb': peak}


def _run_scale(locations: MapLocations, scale: tuple[int, int], seed: int) -> dict[str, Any]:
    """Run the scale case in a fresh process; a failure or a timeout is recorded, not raised."""
    from .probe import ProbeError, run_probe

    load = [_load()]
    t0 = time.perf_counter()
    try:
        out = run_probe({'kind': 'fleet', 'path': str(locations.path(FLEET_MAPS[SCALE_MAP])),
                         'n': scale[0], 'k': scale[1], 'seed': seed},
                        timeout=SCALE_TIMEOUT_SECONDS)
    except ProbeError as exc:
        out = {'map': SCALE_MAP, 'n': scale[0], 'k': scale[1], 'error': str(exc),
               'seconds': time.perf_counter() - t0}
    load.append(_load())
    out['load_average'] = load
    return out


# ------------------------------------------------------------------------------------- the study

def _gap(a: dict[str, Any] | None, b: dict[str, Any] | None, key: str) -> float | None:
    if not a or not b or key not in a or key not in b:
        return None
    return percent_above(a[key], b[key])


def _reference_peer(inst: dict[str, Any]) -> str | None:
    """Return the OR-Tools run with the longest time limit (the min-max reference)."""
    runs = [(p['time_limit'], name) for name, p in inst['peers'].items()
            if name.startswith('ortools_') and 'makespan' in p]
    return max(runs)[1] if runs else None


def fleet_summary(instances: Sequence[dict[str, Any]],
                  scale: dict[str, Any] | None) -> dict[str, Any]:
    """Gaps, times and the issue's targets (each with its figures and ``met``)."""
    targets: dict[str, dict[str, Any]] = {}
    rows = []
    for inst in instances:
        ref = _reference_peer(inst)
        if ref is None:
            continue
        rows.append({'name': inst['name'], 'n': inst['n'], 'reference': ref,
                     'limit': inst['peers'][ref]['time_limit'],
                     'gap': _gap(inst['ours']['minmax'], inst['peers'][ref], 'makespan'),
                     'seconds': inst['ours']['minmax']['seconds']})
    out: dict[str, Any] = {'instances': len(instances), 'compared': len(rows)}
    if rows:
        gaps = [r['gap'] for r in rows]
        share = 100.0 * float(np.mean([g <= TARGET_GAP for g in gaps]))
        mean = float(np.mean(gaps))
        targets[f'min-max: mean makespan <= OR-Tools {rows[0]["limit"]:g} s + '
                f'{TARGET_MEAN_GAP:g} %'] = {'mean_gap': mean, 'met': mean <= TARGET_MEAN_GAP}
        targets[f'min-max: makespan <= OR-Tools + {TARGET_GAP:g} % on >= {TARGET_SHARE:g} % '
                'of the instances'] = {
            'share': share, 'worst_gap': max(gaps), 'met': share >= TARGET_SHARE,
            'above': [r['name'] for r in rows if r['gap'] > TARGET_GAP]}
        small = [r for r in rows if r['n'] <= TARGET_TIME_MAX_GOALS]
        if small:
            ratio = max(r['seconds'] / r['limit'] for r in small)
            targets[f"min-max: time <= {TARGET_TIME_FRACTION:g} x OR-Tools' limit "
                    f'(n <= {TARGET_TIME_MAX_GOALS})'] = {
                'max_ratio': ratio, 'max_seconds': max(r['seconds'] for r in small),
                'met': ratio <= TARGET_TIME_FRACTION}
    large = [i for i in instances if i['n'] > TARGET_TIME_MAX_GOALS]
    # n = 2000 against the shortest OR-Tools limit; a run that found no solution is behind.
    short = [(i, min((p['time_limit'], name) for name, p in i['peers'].items()
                     if name.startswith('ortools_')))
             for i in large if any(name.startswith('ortools_') for name in i['peers'])]
    if short:
        gaps = [_gap(i['ours']['minmax'], i['peers'][name], 'makespan') for i, (_, name) in short]
        secs = [i['ours']['minmax']['seconds'] for i, _ in short]
        targets[f'n = {LARGE_GOALS}: makespan ahead of OR-Tools {short[0][1][0]:g} s in <= '
                f'{TARGET_LARGE_SECONDS:g} s'] = {
            'gaps': [g for g in gaps if g is not None], 'max_seconds': max(secs),
            'no_solution': [i['name'] for (i, _), g in zip(short, gaps) if g is None],
            'met': all(g is None or g < 0 for g in gaps) and max(secs) <= TARGET_LARGE_SECONDS}
    ms = [(i, _gap(i['ours']['minsum'], i['peers'].get('pyvrp'), 'total_length'))
          for i in instances]
    ms = [(i, g) for i, g in ms if g is not None]
    if ms:
        gaps = [g for _, g in ms]
        small = [i for i, _ in ms if i['n'] <= TARGET_TIME_MAX_GOALS]
        secs = max((i['ours']['minsum']['seconds'] for i in small), default=float('nan'))
        mean = float(np.mean(gaps))
        targets[f'min-sum: total within {TARGET_MINSUM_GAP:g} % of PyVRP on every instance, '
                f'in <= {TARGET_MINSUM_SECONDS:g} s (n <= {TARGET_TIME_MAX_GOALS})'] = {
            'mean_gap': mean, 'worst_gap': max(gaps), 'max_seconds': secs,
            'above': [i['name'] for i, g in ms if g > TARGET_MINSUM_GAP],
            'met': max(gaps) <= TARGET_MINSUM_GAP and secs <= TARGET_MINSUM_SECONDS}
    if scale:
        name = (f'scale: {scale["n"]} goals, k = {scale["k"]} on {scale["map"]}: <= '
                f'{TARGET_SCALE_SECONDS:g} s, <= 2 GB, every goal once, collision-free')
        if 'error' in scale:
            targets[name] = {'error': scale['error'], 'seconds': scale['seconds'], 'met': False}
        else:
            targets[name] = {
                'seconds': scale['seconds'], 'peak_rss_mb': scale['peak_rss_mb'],
                'met': (scale['seconds'] <= TARGET_SCALE_SECONDS
                        and scale['peak_rss_mb'] <= TARGET_SCALE_MB
                        and scale['every_goal_once'] and scale['collision_free'])}
    ablation = {}
    for split in SPLITS:
        gaps = [_gap(i['ablation'][split], i['peers'][_reference_peer(i)], 'makespan')
                for i in instances if _reference_peer(i) and split in i['ablation']]
        best = [percent_above(i['ablation'][split]['makespan'],
                              min(a['makespan'] for a in i['ablation'].values()))
                for i in instances if split in i['ablation']]
        ablation[split] = {
            'mean_gap_vs_ortools': float(np.mean(gaps)) if gaps else None,
            'mean_gap_vs_best_split': float(np.mean(best)) if best else None,
            'mean_seconds': float(np.mean([i['ablation'][split]['seconds']
                                           for i in instances if split in i['ablation']]))
            if instances else None}
    cf = [_gap(i['peers']['cluster_first'], i['peers'][_reference_peer(i)], 'makespan')
          for i in instances if _reference_peer(i)]
    out.update({'targets': targets, 'ablation': ablation,
                'ablation_minsum': _minsum_splits(instances),
                'cluster_first_mean_gap': float(np.mean(cf)) if cf else None})
    return out


def _minsum_splits(instances: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Min-sum from its default starts and from each alone: total against PyVRP, time."""
    out = {}
    have = [i for i in instances if 'ablation_minsum' in i]
    for split in ('default', *DEFAULT_SPLITS['minsum']):
        runs = [(i['ours']['minsum'] if split == 'default' else i['ablation_minsum'][split],
                 i['peers'].get('pyvrp')) for i in have
                if split == 'default' or split in i['ablation_minsum']]
        gaps = [g for g in (_gap(a, p, 'total_length') for a, p in runs) if g is not None]
        if runs:
            out[split] = {'mean_gap_vs_pyvrp': float(np.mean(gaps)) if gaps else None,
                          'worst_gap_vs_pyvrp': max(gaps) if gaps else None,
                          'instances': len(runs),
                          'mean_seconds': float(np.mean([a['seconds'] for a, _ in runs]))}
    return out


def _met(ok: bool) -> str:
    return 'met' if ok else '**NOT met**'


def _cell(sol: dict[str, Any] | None, key: str, ref: dict[str, Any] | None = None) -> str:
    if not sol or key not in sol:
        return '–' if not sol or 'error' not in sol else 'failed'
    text = f'{sol[key]:.1f}'
    if ref is not None and key in ref:
        gap = percent_above(sol[key], ref[key])
        text += f' ({"+" if float(fmt(gap)) >= 0 else ""}{fmt(gap)} %)'
    return text


def _time(sol: dict[str, Any] | None) -> str:
    return '–' if not sol or 'seconds' not in sol else f'{sol["seconds"]:.2f}'


def _load_text(loads: Sequence[Any]) -> str:
    one = [x[0] for x in loads if x]
    return f'{min(one):.1f}–{max(one):.1f}' if one else 'not recorded'


def _reused_text(instances: Sequence[dict[str, Any]]) -> list[str]:
    """Return a paragraph on peer results kept from earlier runs (``--fleet-reuse-peers``)."""
    origins = [p['reused_from'] for i in instances for p in i['peers'].values()
               if 'reused_from' in p]
    if not origins:
        return []
    count = sum(any('reused_from' in p for p in i['peers'].values()) for i in instances)
    return [f'**Peers kept from earlier runs** (`--fleet-reuse-peers`) on {count} instance(s): '
            'OR-Tools and PyVRP ran in the runs listed below before ours, not in the same '
            'process order; 1-minute load average during those runs: '
            f'{_load_text([x for o in origins for x in (o.get("load_average") or [])])}. '
            'The load above is that of the run of ours.', '']


def fleet_markdown(data: dict[str, Any]) -> str:
    """``fleet.md``: what ran, the table, the targets, the ablation, the scale case."""
    inst = data['instances']
    summary = data['summary']
    opts = data['options']
    limits = opts['time_limits']
    grid = data['grid']
    m = data['machine']
    lines = ['# Several robots (`--fleet`)', '',
             f'Machine: {m.get("cpu")}, {m.get("cores")} cores, shared with other jobs; code '
             f'`{m.get("git")}`. 1-minute load average before / after each instance: '
             f'{_load_text([x for i in inst for x in i["load_average"]])} (OR-Tools and '
             'PyVRP run to a time limit, so a loaded machine costs them iterations; ours runs '
             'to its kick budget and costs time).', '',
             *_reused_text(inst),
             f'**Instances run: {len(grid["run"])} of the {len(grid["full"])} of the full grid'
             f'**' + (f'; not run: {", ".join(grid["missing"])}.' if grid['missing'] else '.'),
             '', 'Runs (each merged into this file by instance name):', '']
    for run in data['runs']:
        lines.append(f'- `{run["command"]}` at {run["started"]}, code `{run["git"]}`, '
                     f'{run["instances"]} instance(s), {run["seconds"]:.0f} s; `uptime` before: '
                     f'`{run["uptime_before"]}`, after: `{run["uptime_after"]}`')
    lines += ['', 'Full run: `tsp_mds_benchmark --fleet --fleet-fresh --out doc/benchmark`'
              ' on an idle machine.', '',
              'Every solver on the exact geodesic matrix of goals and starts; starts drawn in '
              'the free space (seeded); makespan = longest robot tour, total = sum of the '
              f'tours. OR-Tools: arc cost + global span cost x {SPAN_COST_COEFFICIENT} (min-max)'
              f', guided local search, {" s and ".join(f"{x:g}" for x in limits)} s; PyVRP: '
              f'min-sum, {opts["pyvrp_seconds"]:g} s; cluster-first: k-means in the plane, then '
              'one plan() per cluster. Percentages: against OR-Tools '
              f'{max(limits):g} s (makespan) and PyVRP (total). Times in s (ours: the whole '
              'plan_fleet call; peers: the solve on the given matrix, matrix not counted).', '',
              f'| instance | n | k | ends | ours min-max makespan | t | OR-Tools {min(limits):g} s'
              f' | OR-Tools {max(limits):g} s | cluster-first | ours min-sum total | t | PyVRP '
              'total | k-means split | random split |',
              '|---|---:|---:|---|---|---:|---|---:|---|---|---:|---:|---|---|']
    for i in inst:
        ref_name = _reference_peer(i)
        ref = i['peers'].get(ref_name) if ref_name else None
        peers = i['peers']
        short = [p for name, p in peers.items() if name.startswith('ortools_')
                 and p.get('time_limit') == min(limits)]
        pyvrp = peers.get('pyvrp')
        lines.append(
            f'| {i["name"]} | {i["n"]} | {i["k"]} | {i["end_mode"]} | '
            f'{_cell(i["ours"]["minmax"], "makespan", ref)} | {_time(i["ours"]["minmax"])} | '
            f'{_cell(short[0] if short else None, "makespan", ref)} | '
            f'{_cell(ref, "makespan")} | {_cell(peers["cluster_first"], "makespan", ref)} | '
            f'{_cell(i["ours"]["minsum"], "total_length", pyvrp)} | '
            f'{_time(i["ours"]["minsum"])} | {_cell(pyvrp, "total_length")} | '
            f'{_cell(i["ablation"].get("kmeans"), "makespan", ref)} | '
            f'{_cell(i["ablation"].get("random"), "makespan", ref)} |')
    lines += ['', '## Targets', '', '| target | figures | result |', '|---|---|---|']
    for name, t in summary['targets'].items():
        figs = ', '.join(f'{k} {fmt(v) if isinstance(v, float) else v}' for k, v in t.items()
                         if k != 'met' and not isinstance(v, list))
        lists = {k: v for k, v in t.items() if isinstance(v, list) and v}
        for k, v in lists.items():
            figs += f'; {k}: ' + ', '.join(fmt(x) if isinstance(x, float) else str(x)
                                           for x in v)
        lines.append(f'| {name} | {figs} | {_met(t["met"])} |')
    lines += ['', '## Ablation: the initial split (min-max, same budget)', '',
              '| split | mean makespan vs OR-Tools | mean makespan vs the best split | mean t |',
              '|---|---:|---:|---:|']
    for split, a in summary['ablation'].items():
        label = {'som': 'k-ring SOM (ours)', 'kmeans': 'cluster-first k-means',
                 'random': 'random'}[split]
        lines.append(f'| {label} | {fmt(a["mean_gap_vs_ortools"])} % | '
                     f'{fmt(a["mean_gap_vs_best_split"])} % | {fmt(a["mean_seconds"])} |')
    if summary.get('ablation_minsum'):
        lines += ['', '## The initial split of min-sum (same budget per start)', '',
                  '| split | mean total vs PyVRP | worst | instances | mean t |',
                  '|---|---:|---:|---:|---:|']
        for split, a in summary['ablation_minsum'].items():
            label = {'default': 'both, the better kept (the min-sum default)',
                     'som': 'k-ring SOM alone', 'random': 'random alone'}.get(split, split)
            lines.append(f'| {label} | {fmt(a["mean_gap_vs_pyvrp"])} % | '
                         f'{fmt(a["worst_gap_vs_pyvrp"])} % | {a["instances"]} | '
                         f'{fmt(a["mean_seconds"])} |')
    lines += ['', f'Cluster-first baseline (k-means, then one tour per cluster, no move between '
              f'the routes): mean makespan {fmt(summary["cluster_first_mean_gap"])} % against '
              'OR-Tools.']
    scale = data.get('scale')
    lines += ['', '## Scale case', '']
    if scale and 'error' in scale:
        lines.append(f'h2, {scale["n"]} goals, k = {scale["k"]}, closed, fresh process: no result '
                     f'after {scale["seconds"]:.0f} s ({scale["error"]}; the process is stopped '
                     f'after {SCALE_TIMEOUT_SECONDS:g} s); load '
                     f'{_load_text(scale["load_average"])}.')
    elif scale:
        lines += [f'h2, {scale["n"]} goals, k = {scale["k"]}, closed, fresh process: plan_fleet '
                  f'{scale["seconds"]:.1f} s (refine={scale["refine"]}; ' + ', '.join(
                      f'{s} {v:.1f}' for s, v in scale['timings'].items()) + '), peak RSS '
                  f'{scale["peak_rss_mb"]:.0f} MiB (after the precompute '
                  f'{scale["precompute_rss_mb"]:.0f} MiB), makespan {scale["makespan"]:.1f}, '
                  f'total {scale["total_length"]:.1f}, goals per robot '
                  f'{", ".join(map(str, scale["goals_per_robot"]))}; every goal once: '
                  f'{scale["every_goal_once"]}, collision-free: {scale["collision_free"]}; '
                  f'load {_load_text(scale["load_average"])}.']
    else:
        lines.append('Not run.')
    return '\n'.join(lines) + '\n'


def render_fleet(path: Path, out: Path) -> dict[str, Any]:
    """
    Re-score a ``fleet.json`` and re-write it and its Markdown into ``out``.

    The summary and the targets are re-computed from the instances.
    """
    data = json.loads(Path(path).read_text(encoding='utf-8'))
    data['summary'] = fleet_summary(data['instances'], data.get('scale'))
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / Path(path).name, data)
    (out / f'{Path(path).stem}.md').write_text(fleet_markdown(data), encoding='utf-8')
    return data


def run_fleet(settings: FleetSettings, locations: MapLocations, real_dir: Path, out: Path,
              command: str, fresh: bool = False, progress: Progress = _quiet) -> dict[str, Any]:
    """Run the instances (and the scale case), merging into ``out``'s JSON; returns it."""
    from .runner import warm_up

    name = 'fleet_quick' if settings.quick else 'fleet'
    path = out / f'{name}.json'
    data: dict[str, Any] = {}
    if path.is_file() and not fresh and not settings.quick:
        data = json.loads(path.read_text(encoding='utf-8'))
    t_run = time.perf_counter()
    run = {'command': command, 'started': time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime()),
           'git': None, 'instances': 0, 'seconds': 0.0, 'uptime_before': _uptime(),
           'uptime_after': None}
    machine = machine_info()
    run['git'] = machine.get('git')
    settings.git = run['git']
    by_name = {i['name']: i for i in data.get('instances', [])}
    full = fleet_grid(QUICK_MAPS, QUICK_ROBOTS, QUICK_GOALS, large=False) if settings.quick \
        else fleet_grid()
    data.update({'machine': machine, 'options': settings.to_dict()})
    data.setdefault('runs', []).append(run)
    out.mkdir(parents=True, exist_ok=True)

    def write() -> None:
        order = {c.name: i for i, c in enumerate(full + settings.cases)}
        data['instances'] = sorted(by_name.values(), key=lambda i: order.get(i['name'], 1 << 30))
        names = [c.name for c in full]
        data['grid'] = {'full': names, 'run': [n for n in names if n in by_name],
                        'missing': [n for n in names if n not in by_name]}
        data['summary'] = fleet_summary(data['instances'], data.get('scale'))
        run['seconds'] = time.perf_counter() - t_run
        run['uptime_after'] = _uptime()
        write_json(path, data)
        (out / f'{name}.md').write_text(fleet_markdown(data), encoding='utf-8')

    warm_up()
    planners: dict[str, TourPlanner] = {}
    for i, case in enumerate(settings.cases, start=1):
        t0 = time.perf_counter()
        if case.map not in planners:
            planners[case.map] = TourPlanner.precompute(
                load_fleet_map(case.map, locations, real_dir))
        result = run_case(case, planners[case.map], settings, by_name.get(case.name))
        by_name[case.name] = result
        run['instances'] += 1
        write()
        ref = _reference_peer(result)
        ours = result['ours']
        progress(f'[fleet {i}/{len(settings.cases)}] {case.name}: ours min-max '
                 f'{ours["minmax"]["makespan"]:.1f} ({ours["minmax"]["seconds"]:.2f} s)'
                 + (f' vs {ref} {result["peers"][ref]["makespan"]:.1f}' if ref else '')
                 + f', min-sum {ours["minsum"]["total_length"]:.1f}'
                 + (f' vs PyVRP {result["peers"]["pyvrp"].get("total_length", float("nan")):.1f}'
                    if 'pyvrp' in result['peers'] else '')
                 + f', load {(result["load_average"][0] or [0])[0]:.1f} '
                   f'({time.perf_counter() - t0:.0f} s)')
    if settings.scale:
        data['scale'] = _run_scale(locations, settings.scale, settings.seed)
        s = data['scale']
        progress(f'[fleet scale] h2 n={s["n"]} k={s["k"]}: {s["seconds"]:.1f} s, peak RSS '
                 f'{s["peak_rss_mb"]:.0f} MiB, every goal once {s["every_goal_once"]}, '
                 f'collision-free {s["collision_free"]}')
    write()
    progress(f'wrote {path} and {out / f"{name}.md"} ({run["seconds"]:.0f} s)')
    return data
