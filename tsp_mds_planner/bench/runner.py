"""Running the benchmark: precompute, plan every mode and seed, peers, reference, scaling."""

from __future__ import annotations

from dataclasses import dataclass, field
import functools
from pathlib import Path
import sys
import time
from typing import Any, Callable, Sequence

import numpy as np

from .machine import load_average, machine_info
from .peers import ortools_limit, run_peer, solve_lkh, solve_ortools
from .results import (AblationResult, AblationRow, COMPARED_MODES, CtuPrecompute, GoalScaling,
                      GoalScalingRow, InitAblationResult, InitAblationRow, InstanceResult,
                      ModeResult, percent_above, PLAN_STAGES, PlanRun, PRECOMPUTE_STAGES,
                      PrecomputeScaling, PrecomputeScalingRow, Reference, Report, Scaling,
                      StartCurve, TimedTour)
from .suite import (CTU_PREFIX, GOAL_CLEARANCE, GOAL_SEED_BASE, Instance, load_suite_map,
                    MapLocations, REAL_INSTANCES)
from .summary import summarize
from ..chunked import worker_threads
from ..geometry.polygon_map import PolygonMap
from ..map_embedding import full_stress as component_full_stress
from ..ordering.construction import greedy_edge_tour, hilbert_order, nearest_neighbour_tour
from ..ordering.local_search import improve_tour, nearest_neighbours
from ..ordering.som import som_order
from ..ordering.sparse_metric import sparse_metric, sparse_neighbours
from ..ordering.tours import tour_length
from ..params import MapParams, SolverParams
from ..planner import Tour, TourPlanner
from ..tools.synthetic_maps import dense_grid, sample_goals

__all__ = [
    'ABLATION_VARIANTS', 'INIT_BUDGETS', 'INIT_MAPS', 'INIT_SIZES', 'INIT_STARTS', 'Options',
    'QUICK_INIT_MAPS', 'QUICK_INIT_SIZES', 'SuiteRun',
    'fit_exponent', 'full_stress', 'init_seeds', 'precompute', 'run_ablation',
    'run_ablation_init', 'run_instance', 'run_suite', 'scaling_goals', 'scaling_precompute',
    'start_tour', 'warm_up',
]

#: Scaling curves: dense_grid sizes k (4 k^2 + 4 vertices) and goal counts on the h2 map.
SCALING_GRID = (3, 5, 7, 10, 14, 18, 22, 25)
SCALING_GOALS = (10, 20, 50, 100, 200, 500, 1000, 2000)
QUICK_SCALING_GRID = (3, 5, 7, 10, 14)
QUICK_SCALING_GOALS = (10, 20, 50, 100, 200)
#: Peer (a) is run on the goal-scaling curve up to this many goals (its matrix and LKH-3 time
#: grow too fast beyond).
SCALING_PEER_MAX = 1000
#: Map of the goal-scaling curve (the largest CTU map) and the seed base of its goal sets.
SCALING_GOALS_MAP = 'ctu/h2.yaml'
SCALING_GOAL_SEED_BASE = 5000
#: Fitted exponents ignore times below this (s): timer noise dominates there.
FIT_FLOOR_SECONDS = 2e-3
#: Relative tolerance of the reference against the seed's L_opt; the Table also rounds to 0.1.
PAPER_MATCH_RTOL = 1e-3
PAPER_MATCH_ROUNDING = 0.05

#: Map-parameter variants of ``--ablation``: embedding method, pivots and dimension, stress
#: weights, Steiner points.
ABLATION_VARIANTS: dict[str, dict[str, Any]] = {
    'default (sparse, 128 pivots, m=10)': {},
    'full-stress SGD': {'mds_method': 'sgd'},
    'SMACOF': {'mds_method': 'smacof'},
    '64 pivots': {'mds_pivots': 64},
    '256 pivots': {'mds_pivots': 256},
    'm=5': {'embedding_dim': 5},
    'weights d^-1': {'mds_weight_exponent': 1.0},
    'Steiner 25 deg': {'cdt_min_angle': 25.0},
    'weights + Steiner': {'mds_weight_exponent': 1.0, 'cdt_min_angle': 25.0},
}


@dataclass
class Options:
    """Settings of one benchmark run (see ``tsp_mds_benchmark --help``)."""

    seeds: int = 20
    lkh_runs: int = 1
    ref_runs: int = 10
    ortools_seconds: float = 1.0
    embedding_dim: int = 10
    precompute_repeats: int = 1
    peers: bool = True
    plots: bool = True
    scaling: bool = True
    quick: bool = False

    def __post_init__(self) -> None:
        for name in ('seeds', 'lkh_runs', 'ref_runs', 'precompute_repeats'):
            if getattr(self, name) < 1:
                raise ValueError(f'{name} must be >= 1, got {getattr(self, name)}')
        if not self.ortools_seconds > 0:
            raise ValueError(f'ortools_seconds must be > 0, got {self.ortools_seconds}')

    def to_dict(self) -> dict[str, Any]:
        """Return the options recorded in ``results.json``."""
        return {'seeds': self.seeds, 'lkh_runs': self.lkh_runs, 'ref_runs': self.ref_runs,
                'ortools_seconds': self.ortools_seconds, 'embedding_dim': self.embedding_dim,
                'precompute_repeats': self.precompute_repeats, 'peers': self.peers,
                'quick': self.quick}


@dataclass
class SuiteRun:
    """A finished run: the report plus the live objects the figures need."""

    report: Report
    #: Map name -> its precomputed planner.
    planners: dict[str, TourPlanner] = field(default_factory=dict)
    #: Instance name -> mode -> the seed-0 tour.
    tours: dict[str, dict[str, Tour]] = field(default_factory=dict)


def progress(message: str) -> None:
    """One progress line on stderr."""
    print(message, file=sys.stderr, flush=True)


def warm_up() -> None:
    """Compile / load every numba kernel on a tiny map so no timing includes the JIT."""
    t0 = time.perf_counter()
    smap = dense_grid(k=2)
    pmap = PolygonMap.from_rings(smap.boundary, smap.obstacles)
    planner = TourPlanner.precompute(pmap)
    goals = sample_goals(pmap.components[0], 12, 0, clearance=GOAL_CLEARANCE)
    for mode in (*COMPARED_MODES, 'sparse'):
        planner.plan(goals, SolverParams(refine=mode, seed=0))
    starts = sample_goals(pmap.components[0], 3, 1, clearance=GOAL_CLEARANCE)
    for mode in ('geodesic', 'sparse'):
        for objective in ('minmax', 'minsum'):
            planner.plan_fleet(goals, starts, SolverParams(refine=mode, seed=0),
                               objective=objective)
    dist = planner.metric.distance_matrix(planner.metric.point_set(goals))
    for start in INIT_STARTS:
        start_tour(start, planner, goals, dist, nearest_neighbours(dist, 5), 0)
    progress(f'warm-up (numba JIT / cache load): {time.perf_counter() - t0:.1f} s')


def full_stress(planner) -> float:
    """
    Return the embedding's normalized stress over every vertex pair, a block of rows at a time.

    Area-weighted over the components, as ``TourPlanner.stress``.
    """
    per = component_full_stress(planner.metric, planner.triangulation, planner.vertex_coords,
                                threads=worker_threads())
    areas = np.array([c.area for c in planner.map.components])
    return float(np.dot(areas, per) / areas.sum())


def precompute(pmap: PolygonMap, opts: Options) -> TourPlanner:
    """Precompute, repeated ``opts.precompute_repeats`` times; keep the fastest run's timings."""
    best = None
    for _ in range(opts.precompute_repeats):
        planner = TourPlanner.precompute(pmap, MapParams(embedding_dim=opts.embedding_dim))
        if best is None or planner.precompute_seconds < best.precompute_seconds:
            best = planner
    return best


def _reference(dist: np.ndarray, seen: list[float], runs: int) -> Reference:
    t0 = time.perf_counter()
    lkh = tour_length(dist, solve_lkh(dist, runs))
    ref = min([lkh] + seen)
    return Reference(lkh_runs=runs, lkh_length=lkh, length=ref,
                     seconds=time.perf_counter() - t0,
                     source='lkh' if ref >= lkh - 1e-9 else 'best seen')


def run_instance(inst: Instance, planner: TourPlanner,
                 opts: Options) -> tuple[InstanceResult, dict[str, Tour]]:
    """
    Plan one instance with every mode and seed, run the peers and the reference.

    Returns the result and the seed-0 tour of every mode.
    """
    load_start = load_average()
    modes: dict[str, ModeResult] = {}
    tours: dict[str, Tour] = {}
    for mode in COMPARED_MODES:
        runs = []
        for seed in range(opts.seeds):
            tour = planner.plan(inst.goals, SolverParams(refine=mode, seed=seed))
            runs.append(PlanRun(seed=seed, length=tour.length, seconds=tour.plan_seconds,
                                timings=dict(tour.timings), som_epochs=tour.som_epochs))
            if seed == 0:
                tours[mode] = tour
        modes[mode] = ModeResult(runs=runs, order_seed0=tours[mode].order.tolist())
    peers = {}
    dist = None
    if opts.peers:
        peers['lkh'], dist = run_peer(planner, inst.goals, lambda d: solve_lkh(d, opts.lkh_runs))
        peers['lkh'].runs = opts.lkh_runs
        limit = ortools_limit(len(inst.goals), opts.ortools_seconds)
        peers['ortools'], _ = run_peer(planner, inst.goals, lambda d: solve_ortools(d, limit))
        peers['ortools'].time_limit = limit
    if dist is None:
        dist = planner.metric.distance_matrix(planner.metric.point_set(inst.goals))
    seen = [r.length for m in modes.values() for r in m.runs] + [p.length for p in peers.values()]
    reference = _reference(dist, seen, opts.ref_runs)
    for data in modes.values():
        data.score(reference.length, PLAN_STAGES)
    for peer in peers.values():
        peer.pd = percent_above(peer.length, reference.length)
    if inst.name in REAL_INSTANCES:
        expected = REAL_INSTANCES[inst.name]
        reference.paper_L_opt = expected
        reference.matches_paper = bool(abs(reference.lkh_length - expected)
                                       <= PAPER_MATCH_RTOL * expected + PAPER_MATCH_ROUNDING)
    result = InstanceResult(
        name=inst.name, map=inst.map_file, n=len(inst.goals), goal_source=inst.goal_source,
        paper_row=inst.paper_row, map_vertices=planner.map.num_vertices,
        reflex_vertices=int(planner.map.is_reflex.sum()),
        cdt_vertices=len(planner.triangulation.vertices), precompute=dict(planner.timings),
        precompute_seconds=planner.precompute_seconds, stress=planner.stress, modes=modes,
        peers=peers, reference=reference, load_average=[load_start, load_average()])
    return result, tours


def fit_exponent(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Slope of log y against log x over the points with y >= FIT_FLOOR_SECONDS (None: < 3)."""
    pts = [(a, b) for a, b in zip(x, y) if b >= FIT_FLOOR_SECONDS]
    if len(pts) < 3:
        return None
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, ly, 1)[0])


def scaling_precompute(sizes: Sequence[int], opts: Options) -> PrecomputeScaling:
    """Precompute time against map vertices on ``dense_grid(k)``."""
    rows = []
    for k in sizes:
        smap = dense_grid(k=k, seed=0)
        pmap = PolygonMap.from_rings(smap.boundary, smap.obstacles)
        planner = precompute(pmap, opts)
        rows.append(PrecomputeScalingRow(k=k, vertices=pmap.num_vertices,
                                         timings=dict(planner.timings),
                                         seconds=planner.precompute_seconds))
        progress(f'scaling precompute: dense_grid k={k}: {pmap.num_vertices} vertices, '
                 f'{planner.precompute_seconds:.2f} s')
    v = [r.vertices for r in rows]
    return PrecomputeScaling(
        rows=rows, exponent=fit_exponent(v, [r.seconds for r in rows]),
        stage_exponents={s: fit_exponent(v, [r.timings[s] for r in rows])
                         for s in PRECOMPUTE_STAGES})


def scaling_goals(planner: TourPlanner, counts: Sequence[int], opts: Options,
                  map_name: str) -> GoalScaling:
    """Plan time of every mode (seed 0) and of peer (a) against the number of goals."""
    rows = []
    for n in counts:
        goals = sample_goals(planner.map.components[0], n, SCALING_GOAL_SEED_BASE + n,
                             clearance=GOAL_CLEARANCE)
        solvers = {}
        for mode in COMPARED_MODES:
            tour = planner.plan(goals, SolverParams(refine=mode, seed=0))
            solvers[mode] = TimedTour(seconds=tour.plan_seconds, length=tour.length,
                                      timings=dict(tour.timings))
        if opts.peers and n <= SCALING_PEER_MAX:
            peer, _ = run_peer(planner, goals, lambda d: solve_lkh(d, opts.lkh_runs))
            solvers['lkh'] = TimedTour(seconds=peer.seconds, length=peer.length)
        rows.append(GoalScalingRow(n=n, solvers=solvers))
        progress(f'scaling goals on {map_name}: n={n}: ' + ', '.join(
            f'{k} {v.seconds:.2f} s' for k, v in solvers.items()))
    exponents = {}
    for key in (*COMPARED_MODES, 'lkh'):
        pts = [(r.n, r.solvers[key].seconds) for r in rows if key in r.solvers]
        exponents[key] = fit_exponent([p[0] for p in pts], [p[1] for p in pts])
    return GoalScaling(map=map_name, rows=rows, exponents=exponents)


def _instance_line(i: int, total: int, r: InstanceResult, seconds: float) -> str:
    peer = ''
    if r.peers:
        a, b = r.peers['lkh'], r.peers['ortools']
        peer = f', (a) {a.pd:.2f} % {a.seconds:.2f} s, (b) {b.pd:.2f} %'
    return (f'[{i}/{total}] {r.name} n={r.n} V={r.map_vertices}: '
            f'L_ref {r.reference.length:.2f}, precompute {r.precompute_seconds:.2f} s, '
            + ', '.join(f'{m} {r.modes[m].pdm:.2f} % {r.modes[m].plan_seconds:.3f} s'
                        for m in COMPARED_MODES) + peer + f' ({seconds:.1f} s)')


def run_suite(instances: Sequence[Instance], opts: Options, locations: MapLocations,
              command: str = '') -> SuiteRun:
    """
    Run the benchmark on ``instances`` (and the scaling curves unless disabled).

    Writes nothing; see :func:`tsp_mds_planner.bench.report.write_report`.
    """
    t_start = time.perf_counter()
    warm_up()
    planners: dict[str, TourPlanner] = {}
    tours: dict[str, dict[str, Tour]] = {}
    results = []
    for i, inst in enumerate(instances, start=1):
        t0 = time.perf_counter()
        if inst.map_file not in planners:
            pmap, _ = load_suite_map(locations.path(inst.map_file))
            planners[inst.map_file] = precompute(pmap, opts)
        result, tours[inst.name] = run_instance(inst, planners[inst.map_file], opts)
        results.append(result)
        progress(_instance_line(i, len(instances), result, time.perf_counter() - t0))
    scaling = None
    if opts.scaling:
        grid = QUICK_SCALING_GRID if opts.quick else SCALING_GRID
        counts = QUICK_SCALING_GOALS if opts.quick else SCALING_GOALS
        scaling = Scaling(precompute=scaling_precompute(grid, opts))
        scaling.ctu_maps = [
            CtuPrecompute(name=Path(f).stem, vertices=p.map.num_vertices,
                          seconds=p.precompute_seconds)
            for f, p in planners.items() if f.startswith(CTU_PREFIX)]
        if SCALING_GOALS_MAP not in planners:
            pmap, _ = load_suite_map(locations.path(SCALING_GOALS_MAP))
            planners[SCALING_GOALS_MAP] = precompute(pmap, opts)
        scaling.goals = scaling_goals(planners[SCALING_GOALS_MAP], counts, opts,
                                      Path(SCALING_GOALS_MAP).stem)
    report = Report(command=command, machine=machine_info(), options=opts.to_dict(),
                    instances=results, summary=summarize(results), scaling=scaling,
                    total_seconds=time.perf_counter() - t_start)
    return SuiteRun(report=report, planners=planners, tours=tours)


def run_ablation(instances: Sequence[Instance], opts: Options,
                 locations: MapLocations) -> AblationResult:
    """Stress, precompute time and the PDM of every refine mode per embedding variant."""
    rows = []
    for i, inst in enumerate(instances, start=1):
        pmap, _ = load_suite_map(locations.path(inst.map_file))
        base = TourPlanner.precompute(pmap)
        dist = base.metric.distance_matrix(base.metric.point_set(inst.goals))
        ref = tour_length(dist, solve_lkh(dist, opts.ref_runs))
        row = AblationRow(name=inst.name, n=len(inst.goals), ref=ref, variants={})
        for label, overrides in ABLATION_VARIANTS.items():
            planner = TourPlanner.precompute(pmap, MapParams(**overrides))
            out = {'precompute_seconds': planner.precompute_seconds, 'stress': planner.stress,
                   'full_stress': full_stress(planner)}
            for mode in COMPARED_MODES:
                lengths = [planner.plan(inst.goals, SolverParams(refine=mode, seed=s)).length
                           for s in range(opts.seeds)]
                out[mode] = percent_above(float(np.mean(lengths)), ref)
            row.variants[label] = out
        rows.append(row)
        progress(f'[ablation {i}/{len(instances)}] {inst.name}: ' + ', '.join(
            f'{k} stress {v["stress"]:.4f} ' + ' '.join(f'{m} {v[m]:.2f} %'
                                                        for m in COMPARED_MODES)
            for k, v in row.variants.items()))
    means = {label: {key: float(np.mean([r.variants[label][key] for r in rows]))
                     for key in (*COMPARED_MODES, 'stress', 'full_stress',
                                 'precompute_seconds')}
             for label in ABLATION_VARIANTS}
    return AblationResult(seeds=opts.seeds, rows=rows, means=means)


# --------------------------------------------------------------------- --ablation-init
#: Initial tours of ``--ablation-init``, each refined by the same iterated local search.
INIT_STARTS = ('som', 'random', 'nearest neighbour', 'greedy edge', 'hilbert')
#: Starts of ``--init-refine sparse`` (no goal matrix: nearest neighbour and greedy edge need
#: one).
SPARSE_INIT_STARTS = ('som', 'random', 'hilbert')
#: Kick budgets of the refinement curves, in kicks per goal (0: the plain local search).
INIT_BUDGETS = (0, 1, 3, 10, 30)
#: Those of ``--init-refine sparse`` (large n: the default budget is capped at 50,000 kicks,
#: 2.5 per goal at 20,000 goals).
SPARSE_INIT_BUDGETS = (0, 1, 3)
#: (label, suite map name) of ``--ablation-init``: three CTU maps, then a rooms-and-doors and
#: a dense-obstacle synthetic family.
INIT_MAPS = (('h2', 'ctu/h2.yaml'), ('ta', 'ctu/ta.yaml'), ('warehouse', 'ctu/warehouse.yaml'),
             ('rooms_doors', 'rooms_doors.yaml'), ('dense_grid', 'dense_grid.yaml'))
INIT_SIZES = (100, 500, 2000, 5000)
QUICK_INIT_MAPS = (('corridors', 'corridors.yaml'),)
QUICK_INIT_SIZES = (30, 60)
#: Seeds per goal count by default: 3 up to this many goals, 2 above.
INIT_SEEDS_SMALL_N = 500
#: LKH-3 (``opts.lkh_runs`` runs) joins the reference up to this many goals (cheap there).
INIT_LKH_MAX = 500


def init_seeds(n: int) -> int:
    """Return the default seeds of ``--ablation-init`` for ``n`` goals."""
    return 3 if n <= INIT_SEEDS_SMALL_N else 2


def start_tour(start: str, planner: TourPlanner, goals: np.ndarray, dist: np.ndarray,
               neighbours: np.ndarray, seed: int) -> np.ndarray:
    """
    Return the initial tour ``start`` (one of :data:`INIT_STARTS`) of the goals.

    ``som`` is the planner's ordering (lifting, then the ring SOM with the default solver
    parameters); nearest neighbour (from a seeded random city) and greedy edge (on the
    candidate ``neighbours``) use the exact goal matrix ``dist``; ``hilbert`` orders the 2-D
    goal positions along a Hilbert curve.
    """
    rng = np.random.default_rng(seed)
    if start == 'som':
        p = SolverParams(seed=seed)
        order, _ = som_order(planner.lift(goals), seed=seed,
                             neurons_per_goal=p.som_neurons_per_goal,
                             learning_rate=p.som_learning_rate, gain_decay=p.som_gain_decay,
                             max_epochs=p.som_max_epochs)
        return order
    if start == 'random':
        return rng.permutation(len(goals))
    if start == 'nearest neighbour':
        return nearest_neighbour_tour(dist, int(rng.integers(len(goals))))
    if start == 'greedy edge':
        return greedy_edge_tour(dist, neighbours)
    if start == 'hilbert':
        return hilbert_order(goals)
    raise ValueError(f'unknown start {start!r} (known: {", ".join(INIT_STARTS)})')


def _refinement_curve(order: np.ndarray, neighbours: np.ndarray, dist: Any,
                      kicks: Sequence[int], seed: int, elapsed: float,
                      length: Callable[[np.ndarray], float]) -> tuple[list[float], list[float]]:
    """
    Lengths and cumulative wall times of the iterated local search at each kick budget.

    One search, continued budget by budget (each continuation with its own seed), so the
    whole curve costs one run of the largest budget; ``elapsed`` is the time already spent
    (the start's construction); ``dist`` is a matrix or a sparse metric, ``length(tour)`` the
    exact length of a closed tour.
    """
    tour, done = order, 0
    lengths, seconds = [], []
    for i, k in enumerate(kicks):
        t0 = time.perf_counter()
        tour = improve_tour(tour, neighbours, dist, kicks=k - done,
                            seed=seed * len(kicks) + i)
        elapsed += time.perf_counter() - t0
        done = k
        lengths.append(length(tour))
        seconds.append(elapsed)
    return lengths, seconds


def run_ablation_init(maps: Sequence[tuple[str, str]], sizes: Sequence[int],
                      seeds: Sequence[int], opts: Options,
                      locations: MapLocations, refine: str = 'geodesic') -> InitAblationResult:
    """
    Refinement curves of every start of :data:`INIT_STARTS` on every map and goal count.

    PDM against kicks and wall time.

    Goals: ``sample_goals`` in the map's largest free-space component with the suite's seed
    ``1000 + n``; ``seeds[i]`` seeds (0, 1, ...) for ``sizes[i]`` goals, each start and the
    refinement seeded alike. The refinement is the planner's geodesic one: the exact goal
    matrix, ``geodesic_neighbours`` candidates, :func:`improve_tour`. The reference of a row is
    its best tour, or LKH-3's where shorter (up to :data:`INIT_LKH_MAX` goals with peers).
    With ``refine='sparse'`` it is the planner's sparse one instead (no matrix: KD-tree
    candidates in R^m re-ranked by exact geodesics, distances on demand), with the starts of
    :data:`SPARSE_INIT_STARTS` and the budgets of :data:`SPARSE_INIT_BUDGETS`, for large n.
    """
    machine = machine_info()  # before the run: the git revision of the code that ran
    rows = []
    k = SolverParams().geodesic_neighbours
    total = len(maps) * len(sizes)
    sparse = refine == 'sparse'
    starts = SPARSE_INIT_STARTS if sparse else INIT_STARTS
    budgets = SPARSE_INIT_BUDGETS if sparse else INIT_BUDGETS
    for label, map_file in maps:
        pmap, _ = load_suite_map(locations.path(map_file))
        planner = precompute(pmap, opts)
        for n, n_seeds in zip(sizes, seeds):
            t_row = time.perf_counter()
            goals = sample_goals(pmap.components[0], n, GOAL_SEED_BASE + n,
                                 clearance=GOAL_CLEARANCE)
            t0 = time.perf_counter()
            ps = planner.metric.point_set(goals)
            if sparse:
                dist = sparse_metric(planner.metric, ps, neighbours=k)
                t1 = time.perf_counter()
                neigh = sparse_neighbours(dist, planner.lift(goals), k)

                def length(tour, ps=ps):
                    return float(planner.metric.distances(ps, tour, np.roll(tour, -1)).sum())
            else:
                dist = planner.metric.distance_matrix(ps)
                t1 = time.perf_counter()
                neigh = nearest_neighbours(dist, k)
                length = functools.partial(tour_length, dist)
            t2 = time.perf_counter()
            kicks = [b * n for b in budgets]
            curves = {}
            for start in starts:
                runs: dict[str, list] = {'start': [], 'build': [], 'lengths': [], 'seconds': []}
                for seed in range(n_seeds):
                    t_start = time.perf_counter()
                    order = start_tour(start, planner, goals, dist, neigh, seed)
                    build = time.perf_counter() - t_start
                    lengths, seconds = _refinement_curve(order, neigh, dist, kicks, seed, build,
                                                         length)
                    runs['start'].append(length(order))
                    runs['build'].append(build)
                    runs['lengths'].append(lengths)
                    runs['seconds'].append(seconds)
                curves[start] = StartCurve(start_lengths=runs['start'],
                                           construction_seconds=runs['build'],
                                           lengths=runs['lengths'], seconds=runs['seconds'])
            lkh = None
            if opts.peers and n <= INIT_LKH_MAX and not sparse:
                t_lkh = time.perf_counter()
                lkh = (tour_length(dist, solve_lkh(dist, opts.lkh_runs)),
                       time.perf_counter() - t_lkh)
            row = InitAblationRow(
                map=label, map_file=map_file, n=n,
                goal_source=f'sample_goals(largest component, n={n}, seed={GOAL_SEED_BASE + n},'
                            f' clearance={GOAL_CLEARANCE})',
                seeds=n_seeds, kicks=kicks, matrix_seconds=t1 - t0, neighbours_seconds=t2 - t1,
                starts=curves)
            row.score(lkh)
            rows.append(row)
            progress(f'[ablation-init {len(rows)}/{total}] {label} n={n}: matrix '
                     f'{row.matrix_seconds:.1f} s, ' + ', '.join(
                         f'{s} {c.pdm[0]:.2f}->{c.pdm[-1]:.2f} % {c.mean_seconds[-1]:.1f} s'
                         for s, c in curves.items())
                     + f' ({time.perf_counter() - t_row:.0f} s)')
    return InitAblationResult(budgets=list(budgets), starts=list(starts), rows=rows,
                              machine=machine, refine=refine)
