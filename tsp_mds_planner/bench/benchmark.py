"""``tsp_mds_benchmark``: quality and speed of the planner against LKH-3 and OR-Tools.

For every instance of the suite (the public CTU maps with the seed Table's goal counts plus the
synthetic families of :mod:`tsp_mds_planner.synthetic_maps`) the command

1. precomputes the map once (timings per stage: visibility graph, shortest paths, CDT, vertex
   distances, MDS);
2. plans the goals with ``refine=none`` (the seed paper's method), ``embedding`` and
   ``geodesic`` (the default), each with ``--seeds`` SOM seeds (0, 1, ...);
3. runs the peers on the same goals: (a) exact geodesic goal matrix + LKH-3 (``elkai``,
   ``--lkh-runs`` runs), (b) exact matrix + OR-Tools routing (guided local search, time limit
   ``--ortools-seconds`` x max(1, n / 100) s); a peer's time includes its goal matrix and the
   path construction, as a request to the planner does;
4. computes the reference L_ref: the best of LKH-3 with ``--ref-runs`` runs and every tour seen
   in the run (so PDB >= 0).

Quality is PDM = 100 (mean / L_ref - 1) and PDB = 100 (best / L_ref - 1), in percent.

Goal sets of the CTU maps without public goals are drawn uniformly in the largest free-space
component by :func:`~tsp_mds_planner.synthetic_maps.sample_goals` (clearance 0.05 m) with the seed
``1000 + n``; potholes17 and dense53 use the seed's own goals; synthetic maps use the goals of
their YAML files. Outputs go to ``--out`` (default ``doc/benchmark``): ``results.json`` (all raw
figures), ``results.md`` (tables), ``scaling.png`` and ``tour_*.png``. One progress line per
instance is printed on stderr.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import platform
import sys
import time
from typing import Any, Callable, Sequence

import numpy as np

from ..tools.cli import CliArgumentParser
from ..io.map_files import load_map
from ..params import MapParams, SolverParams
from ..planner import TourPlanner
from ..geometry.polygon_map import PolygonMap
from ..tools.synthetic_maps import dense_grid, sample_goals

MODES = ('none', 'embedding', 'geodesic')
PRECOMPUTE_STAGES = ('visibility_graph', 'shortest_paths', 'CDT', 'vertex_distances', 'MDS')
PLAN_STAGES = ('lifting', 'som', 'goal_distances', 'refinement', 'evaluation')
GOAL_CLEARANCE = 0.05
LKH_SCALE = 1.0e5   # the largest goal distance becomes this integer for LKH / OR-Tools

#: Seed Table rows (problem name in /work/shared/seed/table1.csv) behind our instances.
PAPER_ROWS = {
    'complex2_8': 'complex2', 'potholes17': 'potholes', 'dense53': 'dense_4',
    'potholes_68': 'potholes_2', 'jh_80': 'jh_2', 'pb_104': 'pb_4', 'ta_141': 'ta_2',
    'h2_168': 'h2_5', 'potholes_282': 'potholes_1', 'pb_415': 'pb_1.5', 'h2_568': 'h2_2',
    'ta_574': 'ta_1',
}

#: The seed's Table (TBA columns) for those rows: L_opt, PDM, PDB, T, T_MDS, T_SOM, embedding m.
PAPER_TABLE = {
    'complex2': (58.5, 0.0, 0.0, 0.03, 0.02, 0.0, 5),
    'potholes': (88.5, 1.58, 0.0, 0.37, 0.28, 0.01, 5),
    'dense_4': (179.1, 14.35, 7.98, 0.18, 0.03, 0.07, 10),
    'potholes_2': (154.5, 5.05, 3.24, 0.56, 0.28, 0.15, 5),
    'jh_2': (201.9, 5.45, 1.98, 0.68, 0.35, 0.21, 5),
    'pb_4': (654.6, 3.67, 1.56, 0.44, 0.04, 0.35, 5),
    'ta_2': (328.0, 17.01, 13.26, 0.86, 0.37, 0.44, 10),
    'h2_5': (943.0, 12.26, 9.05, 2.71, 1.04, 0.61, 10),
    'potholes_1': (277.3, 8.26, 6.02, 3.44, 0.26, 2.44, 5),
    'pb_1.5': (839.6, 8.83, 7.36, 5.62, 0.04, 5.17, 5),
    'h2_2': (1316.2, 28.66, 24.94, 24.81, 13.47, 7.23, 10),
    'ta_1': (541.1, 18.85, 14.64, 15.42, 6.98, 7.33, 10),
}
PAPER_TBA_MEAN_PDM = 8.35

#: Instances with the seed's own goals and its L_opt (checked against the reference).
REAL_INSTANCES = {'potholes17': 88.5, 'dense53': 179.1}

#: (instance name, map file relative to the maps directory, n or None for the file's goals).
FULL_SUITE: tuple[tuple[str, str, int | None], ...] = (
    ('complex2_8', 'ctu/complex2.yaml', 8),
    ('potholes17', 'ctu/potholes17.yaml', None),
    ('dense53', 'ctu/dense53.yaml', None),
    ('potholes_68', 'ctu/potholes17.yaml', 68),
    ('jh_80', 'ctu/jh.yaml', 80),
    ('pb_104', 'ctu/pb.yaml', 104),
    ('ta_141', 'ctu/ta.yaml', 141),
    ('h2_168', 'ctu/h2.yaml', 168),
    ('potholes_282', 'ctu/potholes17.yaml', 282),
    ('pb_415', 'ctu/pb.yaml', 415),
    ('h2_568', 'ctu/h2.yaml', 568),
    ('ta_574', 'ctu/ta.yaml', 574),
    ('warehouse_120', 'ctu/warehouse.yaml', 120),
    ('large_200', 'ctu/large.yaml', 200),
    ('default_60', 'default.yaml', None),
    ('corridors_40', 'corridors.yaml', None),
    ('concave_boundary_80', 'concave_boundary.yaml', None),
    ('syn_warehouse_100', 'warehouse.yaml', None),
    ('convex_clutter_120', 'convex_clutter.yaml', None),
    ('rooms_doors_150', 'rooms_doors.yaml', None),
    ('dense_grid_250', 'dense_grid.yaml', None),
)
QUICK_SUITE = ('complex2_8', 'potholes17', 'dense53', 'jh_80', 'pb_104', 'default_60',
               'corridors_40', 'convex_clutter_120')

#: Scaling curves: dense_grid sizes k (4 k^2 + 4 vertices) and goal counts on the h2 map.
SCALING_GRID = (3, 5, 7, 10, 14, 18, 22, 25)
SCALING_GOALS = (10, 20, 50, 100, 200, 500, 1000, 2000)
QUICK_SCALING_GRID = (3, 5, 7, 10, 14)
QUICK_SCALING_GOALS = (10, 20, 50, 100, 200)
#: Peer (a) is run on the goal-scaling curve up to this many goals.
SCALING_PEER_MAX = 1000


# ------------------------------------------------------------------------------------ peers
def _integer_matrix(dist: np.ndarray) -> tuple[np.ndarray, float]:
    finite = dist[np.isfinite(dist)]
    top = float(finite.max()) if finite.size else 1.0
    factor = LKH_SCALE / max(top, 1e-12)
    return np.round(dist * factor).astype(np.int64), factor


def tour_length(dist: np.ndarray, order: Sequence[int]) -> float:
    """Length of the closed tour ``order`` under the matrix ``dist``."""
    order = np.asarray(order, dtype=np.int64)
    return float(dist[order, np.roll(order, -1)].sum())


def _rotate(order: Sequence[int]) -> list[int]:
    order = [int(i) for i in order]
    if len(order) > 1 and order[0] == order[-1]:
        order = order[:-1]
    k = order.index(0)
    return order[k:] + order[:k]


def solve_lkh(dist: np.ndarray, runs: int) -> list[int]:
    """Tour through all points of ``dist`` by LKH-3 (``elkai``), starting at 0."""
    import elkai

    n = len(dist)
    if n <= 3:
        return list(range(n))
    ints, _ = _integer_matrix(dist)
    return _rotate(elkai.DistanceMatrix(ints.tolist()).solve_tsp(runs=runs))


def solve_ortools(dist: np.ndarray, seconds: float) -> list[int]:
    """Tour by OR-Tools routing: path-cheapest-arc start, guided local search for ``seconds``."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n = len(dist)
    if n <= 3:
        return list(range(n))
    ints, _ = _integer_matrix(dist)
    rows = ints.tolist()
    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)

    def cost(i: int, j: int) -> int:
        return rows[manager.IndexToNode(i)][manager.IndexToNode(j)]

    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitCallback(cost))
    search = pywrapcp.DefaultRoutingSearchParameters()
    search.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    search.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    search.time_limit.FromMilliseconds(max(1, int(round(seconds * 1000))))
    solution = routing.SolveWithParameters(search)
    if solution is None:
        raise RuntimeError('OR-Tools found no tour')
    order, index = [], routing.Start(0)
    while not routing.IsEnd(index):
        order.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return order


def ortools_limit(n: int, base: float) -> float:
    """OR-Tools time limit for ``n`` goals: ``base`` x max(1, n / 100) seconds."""
    return base * max(1.0, n / 100.0)


def run_peer(planner: TourPlanner, goals: np.ndarray,
             solve: Callable[[np.ndarray], list[int]]) -> dict[str, Any]:
    """Time a peer as a request: goal matrix, ordering, and the collision-free path."""
    t0 = time.perf_counter()
    ps = planner.metric.point_set(goals)
    dist = planner.metric.distance_matrix(ps)
    t1 = time.perf_counter()
    order = solve(dist)
    t2 = time.perf_counter()
    planner.metric.tour_path(ps, order)
    t3 = time.perf_counter()
    return {'length': tour_length(dist, order), 'seconds': t3 - t0, 'matrix_seconds': t1 - t0,
            'solve_seconds': t2 - t1, 'order': [int(i) for i in order], 'dist': dist}


# ------------------------------------------------------------------------------------ suite
@dataclass
class Instance:
    """One benchmark instance: a map file and its goals."""

    name: str
    map_file: str
    goals: np.ndarray
    goal_source: str
    paper_row: str | None = None


@dataclass
class Options:
    """Settings of one benchmark run."""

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
    extra: dict = field(default_factory=dict)


def default_maps_dir() -> Path:
    """``config/maps`` of the source tree, else of the installed share directory."""
    here = Path(__file__).resolve().parents[2] / 'config' / 'maps'
    if here.is_dir():
        return here
    return Path(sys.prefix) / 'share' / 'tsp_mds_planner' / 'config' / 'maps'


_PMAPS: dict[str, PolygonMap] = {}


def _pmap(path: Path) -> tuple[PolygonMap, Any]:
    mfile = load_map(path)
    key = str(path)
    if key not in _PMAPS:
        _PMAPS[key] = PolygonMap.from_rings(mfile.boundary, mfile.obstacles)
    return _PMAPS[key], mfile


def build_suite(names: Sequence[str] | None, maps_dir: Path,
                quick: bool = False) -> list[Instance]:
    """Instances of the suite (all, the quick subset, or those named), goals included."""
    table = {name: (f, n) for name, f, n in FULL_SUITE}
    if names:
        unknown = [n for n in names if n not in table]
        if unknown:
            raise SystemExit(f'unknown instances: {", ".join(unknown)} '
                             f'(known: {", ".join(table)})')
        chosen = list(names)
    else:
        chosen = list(QUICK_SUITE if quick else table)
    out = []
    for name in chosen:
        map_file, n = table[name]
        pmap, mfile = _pmap(maps_dir / map_file)
        if n is None:
            if mfile.goals is None:
                raise SystemExit(f'{map_file} has no goals')
            goals, source = np.asarray(mfile.goals, dtype=float), f'goals of {map_file}'
        else:
            seed = 1000 + n
            goals = sample_goals(pmap.components[0], n, seed, clearance=GOAL_CLEARANCE)
            source = (f'sample_goals(largest component, n={n}, seed={seed}, '
                      f'clearance={GOAL_CLEARANCE})')
        out.append(Instance(name=name, map_file=map_file, goals=goals, goal_source=source,
                            paper_row=PAPER_ROWS.get(name)))
    return out


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def warm_up() -> None:
    """Compile / load every numba kernel on a tiny map so no timing includes the JIT."""
    t0 = time.perf_counter()
    smap = dense_grid(k=2)
    pmap = PolygonMap.from_rings(smap.boundary, smap.obstacles)
    planner = TourPlanner.precompute(pmap)
    goals = sample_goals(pmap.components[0], 12, 0, clearance=GOAL_CLEARANCE)
    for mode in MODES:
        planner.plan(goals, SolverParams(refine=mode, seed=0))
    ps = planner.metric.point_set(goals)
    planner.metric.distance_matrix(ps)
    _progress(f'warm-up (numba JIT / cache load): {time.perf_counter() - t0:.1f} s')


def precompute(pmap: PolygonMap, opts: Options) -> TourPlanner:
    """Precompute, repeated ``opts.precompute_repeats`` times; keep the fastest run's timings."""
    best = None
    for _ in range(max(1, opts.precompute_repeats)):
        planner = TourPlanner.precompute(pmap, MapParams(embedding_dim=opts.embedding_dim))
        if best is None or planner.precompute_seconds < best.precompute_seconds:
            best = planner
    return best


def _stats(lengths: list[float], ref: float) -> tuple[float, float]:
    return (100.0 * (float(np.mean(lengths)) / ref - 1.0),
            100.0 * (float(np.min(lengths)) / ref - 1.0))


def run_instance(inst: Instance, planner: TourPlanner, opts: Options) -> dict[str, Any]:
    """Plan one instance with every mode and seed, run the peers and the reference."""
    n = len(inst.goals)
    load_start = _load_average()
    result: dict[str, Any] = {
        'name': inst.name, 'map': inst.map_file, 'n': n, 'goal_source': inst.goal_source,
        'paper_row': inst.paper_row, 'map_vertices': planner.map.num_vertices,
        'reflex_vertices': int(planner.map.is_reflex.sum()),
        'cdt_vertices': len(planner.triangulation.vertices),
        'precompute': dict(planner.timings), 'precompute_seconds': planner.precompute_seconds,
        'stress': planner.stress, 'modes': {}, 'peers': {}}
    tours = {}
    for mode in MODES:
        runs = []
        for seed in range(opts.seeds):
            tour = planner.plan(inst.goals, SolverParams(refine=mode, seed=seed))
            runs.append({'seed': seed, 'length': tour.length, 'seconds': tour.plan_seconds,
                         'timings': dict(tour.timings), 'som_epochs': tour.som_epochs})
            if seed == 0:
                tours[mode] = tour
        result['modes'][mode] = {'runs': runs, 'order_seed0': tours[mode].order.tolist()}
    dist = None
    if opts.peers:
        lkh = run_peer(planner, inst.goals, lambda d: solve_lkh(d, opts.lkh_runs))
        dist = lkh.pop('dist')
        limit = ortools_limit(n, opts.ortools_seconds)
        ort = run_peer(planner, inst.goals, lambda d: solve_ortools(d, limit))
        ort.pop('dist')
        result['peers']['lkh'] = dict(lkh, runs=opts.lkh_runs)
        result['peers']['ortools'] = dict(ort, time_limit=limit)
    if dist is None:
        dist = planner.metric.distance_matrix(planner.metric.point_set(inst.goals))
    t0 = time.perf_counter()
    ref_order = solve_lkh(dist, opts.ref_runs)
    ref_lkh = tour_length(dist, ref_order)
    seen = [r['length'] for m in result['modes'].values() for r in m['runs']]
    seen += [p['length'] for p in result['peers'].values()]
    ref = min([ref_lkh] + seen)
    result['reference'] = {'lkh_runs': opts.ref_runs, 'lkh_length': ref_lkh, 'length': ref,
                           'seconds': time.perf_counter() - t0,
                           'from': 'lkh' if ref >= ref_lkh - 1e-9 else 'best seen'}
    for mode, data in result['modes'].items():
        lengths = [r['length'] for r in data['runs']]
        data['pdm'], data['pdb'] = _stats(lengths, ref)
        data['mean_length'] = float(np.mean(lengths))
        data['plan_seconds'] = float(np.mean([r['seconds'] for r in data['runs']]))
        data['stage_seconds'] = {
            s: float(np.mean([r['timings'].get(s, 0.0) for r in data['runs']]))
            for s in PLAN_STAGES}
    for peer in result['peers'].values():
        peer['pd'] = 100.0 * (peer['length'] / ref - 1.0)
    if inst.name in REAL_INSTANCES:
        expected = REAL_INSTANCES[inst.name]
        result['reference']['paper_L_opt'] = expected
        # The Table rounds to 0.1: allow that rounding on top of 0.1 %.
        result['reference']['matches_paper'] = bool(
            abs(ref_lkh - expected) <= 1e-3 * expected + 0.05)
    result['load_average'] = [load_start, _load_average()]
    result['_tours'] = tours
    return result


def _load_average() -> float | None:
    """1-minute load average of the machine (None where the OS has none)."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return None


# ------------------------------------------------------------------------------------ scaling
def _fit(x: Sequence[float], y: Sequence[float], floor: float = 2e-3) -> float | None:
    pts = [(a, b) for a, b in zip(x, y) if b >= floor]
    if len(pts) < 3:
        return None
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, ly, 1)[0])


def scaling_precompute(sizes: Sequence[int], opts: Options) -> dict[str, Any]:
    """Precompute time against map vertices on ``dense_grid(k)``."""
    rows = []
    for k in sizes:
        smap = dense_grid(k=k, seed=0)
        pmap = PolygonMap.from_rings(smap.boundary, smap.obstacles)
        planner = precompute(pmap, opts)
        rows.append({'k': k, 'vertices': pmap.num_vertices, 'timings': dict(planner.timings),
                     'seconds': planner.precompute_seconds})
        _progress(f'scaling precompute: dense_grid k={k}: {pmap.num_vertices} vertices, '
                  f'{planner.precompute_seconds:.2f} s')
    v = [r['vertices'] for r in rows]
    return {'rows': rows, 'exponent': _fit(v, [r['seconds'] for r in rows]),
            'stage_exponents': {s: _fit(v, [r['timings'][s] for r in rows])
                                for s in PRECOMPUTE_STAGES}}


def scaling_goals(planner: TourPlanner, counts: Sequence[int], opts: Options,
                  map_name: str) -> dict[str, Any]:
    """Plan time of every mode (seed 0) and of peer (a) against the number of goals."""
    rows = []
    for n in counts:
        goals = sample_goals(planner.map.components[0], n, 5000 + n, clearance=GOAL_CLEARANCE)
        row: dict[str, Any] = {'n': n}
        for mode in MODES:
            tour = planner.plan(goals, SolverParams(refine=mode, seed=0))
            row[mode] = {'seconds': tour.plan_seconds, 'length': tour.length,
                         'timings': dict(tour.timings)}
        if opts.peers and n <= SCALING_PEER_MAX:
            peer = run_peer(planner, goals, lambda d: solve_lkh(d, opts.lkh_runs))
            row['lkh'] = {'seconds': peer['seconds'], 'length': peer['length']}
        rows.append(row)
        _progress(f'scaling goals on {map_name}: n={n}: ' + ', '.join(
            f'{k} {row[k]["seconds"]:.2f} s' for k in (*MODES, 'lkh') if k in row))
    out = {'map': map_name, 'rows': rows, 'exponents': {}}
    for key in (*MODES, 'lkh'):
        pts = [(r['n'], r[key]['seconds']) for r in rows if key in r]
        out['exponents'][key] = _fit([p[0] for p in pts], [p[1] for p in pts])
    return out


# ------------------------------------------------------------------------------------ output
def _f(value: float | None, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return '–'
    text = f'{value:.{digits}f}'
    return text[1:] if text.startswith('-') and float(text) == 0.0 else text


def _t(value: float | None) -> str:
    if value is None:
        return '–'
    return f'{value:.3f}' if value < 10 else f'{value:.1f}'


def summarize(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Suite means and the issue's targets, met or not, with figures."""
    summary: dict[str, Any] = {'mean_pdm': {}, 'mean_pdb': {}}
    for mode in MODES:
        summary['mean_pdm'][mode] = float(np.mean([r['modes'][mode]['pdm'] for r in results]))
        summary['mean_pdb'][mode] = float(np.mean([r['modes'][mode]['pdb'] for r in results]))
    peers = [r for r in results if r['peers']]
    for peer in ('lkh', 'ortools'):
        if peers:
            summary['mean_pdm'][peer] = float(np.mean([r['peers'][peer]['pd'] for r in peers]))
    paper = [r for r in results if r['paper_row']]
    targets = {}
    targets['geodesic mean PDM <= 1 %'] = {
        'value': summary['mean_pdm']['geodesic'], 'met': summary['mean_pdm']['geodesic'] <= 1.0}
    same = [r for r in paper if r['name'] in REAL_INSTANCES]
    worse = [r['name'] for r in same
             if r['modes']['none']['pdm'] > PAPER_TABLE[r['paper_row']][1]]
    targets['refine=none PDM <= seed column (same instances)'] = {
        'rows': {r['name']: [round(r['modes']['none']['pdm'], 2),
                             PAPER_TABLE[r['paper_row']][1]] for r in same},
        'worse': worse, 'met': bool(same) and not worse}
    targets['(indicative) refine=none mean PDM <= seed mean on the same maps'] = {
        'mean_ours': float(np.mean([r['modes']['none']['pdm'] for r in paper]))
        if paper else None,
        'mean_paper': float(np.mean([PAPER_TABLE[r['paper_row']][1] for r in paper]))
        if paper else None}
    t = targets['(indicative) refine=none mean PDM <= seed mean on the same maps']
    t['met'] = bool(paper) and t['mean_ours'] <= t['mean_paper']
    big = [r for r in peers if r['n'] >= 100]
    if big:
        rows = []
        for r in big:
            a = r['peers']['lkh']
            rows.append({'name': r['name'], 'n': r['n'],
                         'ratio_geodesic': a['seconds'] / r['modes']['geodesic']['plan_seconds'],
                         'ratio_none': a['seconds'] / r['modes']['none']['plan_seconds'],
                         'ratio_embedding': a['seconds'] / r['modes']['embedding']['plan_seconds'],
                         'pdm_gap': r['modes']['geodesic']['pdm'] - a['pd']})
        targets['geodesic >= 2x faster than peer (a), PDM within 1 point (n >= 100)'] = {
            'rows': rows,
            'met': all(x['ratio_geodesic'] >= 2.0 and x['pdm_gap'] <= 1.0 for x in rows),
            'ratio_range': [min(x['ratio_geodesic'] for x in rows),
                            max(x['ratio_geodesic'] for x in rows)],
            'max_pdm_gap': max(x['pdm_gap'] for x in rows),
            'failing': [x['name'] for x in rows
                        if not (x['ratio_geodesic'] >= 2.0 and x['pdm_gap'] <= 1.0)]}
        targets['none/embedding >= 10x faster than peer (a) (n >= 100)'] = {
            'met': all(min(x['ratio_none'], x['ratio_embedding']) >= 10.0 for x in rows),
            'min_ratio_none': min(x['ratio_none'] for x in rows),
            'min_ratio_embedding': min(x['ratio_embedding'] for x in rows)}
    h2 = [r for r in results if r['map'] == 'ctu/h2.yaml']
    if h2:
        t = h2[0]['precompute_seconds']
        targets['h2 precompute < 5 s'] = {'value': t, 'met': t < 5.0}
    summary['targets'] = targets
    return summary


def machine_info() -> dict[str, Any]:
    """CPU model, core count, Python and library versions."""
    model = platform.processor() or 'unknown'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    info = {'cpu': model, 'cores': os.cpu_count(), 'python': platform.python_version(),
            'platform': platform.platform(), 'git': _git_revision()}
    for mod in ('numpy', 'scipy', 'shapely', 'numba', 'elkai', 'ortools'):
        try:
            info[mod] = __import__(mod).__version__
        except (ImportError, AttributeError):
            info[mod] = None
    return info


def _git_revision() -> str | None:
    """Commit of the source tree (with ``+dirty`` for local changes), None outside git."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=root, text=True,
                              capture_output=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               cwd=root, text=True, capture_output=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ('+dirty' if dirty.strip() else '')


def markdown(report: dict[str, Any]) -> str:
    """Render the Markdown tables of a report (see the module docstring)."""
    res = report['instances']
    opt = report['options']
    lines = [
        '# tsp_mds_benchmark results', '',
        f'Machine: {report["machine"]["cpu"]}, {report["machine"]["cores"]} cores (shared); '
        f'{opt["seeds"]} seeds per mode; embedding m = {opt["embedding_dim"]}; '
        f'peer (a) LKH-3 (elkai) runs = {opt["lkh_runs"]}; peer (b) OR-Tools GLS time limit = '
        f'{opt["ortools_seconds"]} s x max(1, n/100); L_ref = best of LKH-3 with '
        f'{opt["ref_runs"]} runs and every tour of the run. Command: `{report["command"]}`.', '',
        'PDM / PDB: % above L_ref of the mean / best tour over the seeds. Times in seconds '
        f'(1-minute load average during the run: {_load_range(res)}; times of a loaded machine '
        'are inflated). '
        "Rows marked * use the seed's own goals (same instance); other CTU rows use the same "
        "map with different (random, seeded) goals, so the paper's figures are only indicative "
        'there; synthetic rows have no paper figures.', '',
        "## Table 1: seed Table layout (refine=none is the paper's method)", '',
        '| Problem | n | L_ref | paper L_opt | PDM | PDB | T | T_MDS | T_SOM '
        '| paper PDM | paper PDB | paper T | paper T_MDS | paper T_SOM |',
        '|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    for r in res:
        m = r['modes']['none']
        t_total = r['precompute_seconds'] + m['plan_seconds']
        star = '*' if r['name'] in REAL_INSTANCES else ''
        paper = PAPER_TABLE.get(r['paper_row']) if r['paper_row'] else None
        cells = ([f'{r["paper_row"]}{star}' if paper else r['name'], str(r['n']),
                  _f(r['reference']['length'], 1)]
                 + ([_f(paper[0], 1)] if paper else ['–'])
                 + [_f(m['pdm']), _f(m['pdb']), _t(t_total), _t(r['precompute']['MDS']),
                    _t(m['stage_seconds']['som'])]
                 + ([_f(paper[1]), _f(paper[2]), _t(paper[3]), _t(paper[4]), _t(paper[5])]
                    if paper else ['–'] * 5))
        lines.append('| ' + ' | '.join(cells) + ' |')
    lines += ['', 'T = precompute + mean plan time; T_MDS = SMACOF stage; T_SOM = mean SOM time '
              "(the paper's T_MDS/T_SOM are the same stages on its own machine and code).", '',
              '## Table 2: refinement modes and peers (per-request times)', '',
              '| Problem | n | L_ref | none PDM | none PDB | none T | embedding PDM | embedding '
              'PDB | embedding T | geodesic PDM | geodesic PDB | geodesic T | (a) LKH PD | (a) T '
              '| (b) OR-Tools PD | (b) T | (a)/geodesic | (a)/none | (b)/geodesic |',
              '|---|---:|---:|' + '---:|' * 16]
    for r in res:
        cells = [r['name'], str(r['n']), _f(r['reference']['length'], 1)]
        for mode in MODES:
            m = r['modes'][mode]
            cells += [_f(m['pdm']), _f(m['pdb']), _t(m['plan_seconds'])]
        if r['peers']:
            a, b = r['peers']['lkh'], r['peers']['ortools']
            geo, none = r['modes']['geodesic']['plan_seconds'], r['modes']['none']['plan_seconds']
            cells += [_f(a['pd']), _t(a['seconds']), _f(b['pd']), _t(b['seconds']),
                      _f(a['seconds'] / geo, 1), _f(a['seconds'] / none, 1),
                      _f(b['seconds'] / geo, 1)]
        else:
            cells += ['–'] * 7
        lines.append('| ' + ' | '.join(cells) + ' |')
    lines += ['', '## Table 3: precompute split (s) and geodesic-mode plan split (s)', '',
              '| Problem | V | reflex | CDT vertices | vis. graph | shortest paths | CDT | vertex '
              'dist. | MDS | precompute | stress | lifting | SOM | goal matrix | refinement | '
              'evaluation |', '|---|' + '---:|' * 15]
    for r in res:
        p, s = r['precompute'], r['modes']['geodesic']['stage_seconds']
        cells = ([r['name'], str(r['map_vertices']), str(r['reflex_vertices']),
                  str(r['cdt_vertices'])] + [_t(p[k]) for k in PRECOMPUTE_STAGES]
                 + [_t(r['precompute_seconds']), _f(r['stress'], 4)]
                 + [_t(s[k]) for k in PLAN_STAGES])
        lines.append('| ' + ' | '.join(cells) + ' |')
    summ = report['summary']
    lines += ['', '## Summary', '',
              '| | none | embedding | geodesic | (a) LKH | (b) OR-Tools |',
              '|---|---:|---:|---:|---:|---:|',
              '| mean PDM over the suite (%) | ' + ' | '.join(
                  _f(summ['mean_pdm'].get(k)) for k in (*MODES, 'lkh', 'ortools')) + ' |', '',
              f'Seed paper (TBA) mean PDM over its whole Table: {PAPER_TBA_MEAN_PDM} %.', '',
              '### Targets', '']
    for name, t in summ['targets'].items():
        detail = {k: _rounded(v) for k, v in t.items()
                  if k != 'met' and not (k == 'rows' and isinstance(v, list))}
        lines.append(f'- {"MET" if t["met"] else "NOT MET"}: {name} — '
                     + json.dumps(detail, default=_json_default))
    checks = [r for r in res if 'paper_L_opt' in r['reference']]
    if checks:
        lines += ['', "### Reference check (instances with the seed's goals)", '']
        for r in checks:
            ref = r['reference']
            lines.append(f'- {r["name"]}: LKH-3 ({ref["lkh_runs"]} runs) {ref["lkh_length"]:.2f}'
                         f' vs paper L_opt {ref["paper_L_opt"]} — '
                         f'{"within" if ref["matches_paper"] else "NOT within"} 0.1 %')
    sc = report.get('scaling')
    if sc:
        lines += ['', '## Scaling', '', '![scaling](scaling.png)', '']
        pre = sc.get('precompute')
        if pre:
            lines.append(f'- Precompute vs map vertices (dense_grid, '
                         f'{pre["rows"][0]["vertices"]}–{pre["rows"][-1]["vertices"]} '
                         f'vertices): '
                         f'fitted exponent {_f(pre["exponent"])}; per stage ' + ', '.join(
                             f'{k} {_f(v)}' for k, v in pre['stage_exponents'].items()) + '.')
        goals = sc.get('goals')
        if goals:
            lines.append(f'- Plan time vs goals ({goals["map"]}, n = {goals["rows"][0]["n"]}–'
                         f'{goals["rows"][-1]["n"]}): fitted exponents ' + ', '.join(
                             f'{k} {_f(v)}' for k, v in goals['exponents'].items()) + '.')
            lines += ['', '| n | ' + ' | '.join(f'{k} T' for k in (*MODES, 'lkh')) + ' | '
                      + ' | '.join(f'{k} L' for k in (*MODES, 'lkh')) + ' |',
                      '|---:|' + '---:|' * 8]
            for row in goals['rows']:
                lines.append(f'| {row["n"]} | ' + ' | '.join(
                    _t(row[k]['seconds']) if k in row else '–' for k in (*MODES, 'lkh'))
                    + ' | ' + ' | '.join(_f(row[k]['length'], 1) if k in row else '–'
                                         for k in (*MODES, 'lkh')) + ' |')
    figs = report.get('figures', [])
    if figs:
        lines += ['', '## Tours', ''] + [f'![{f}]({f})' for f in figs]
    return '\n'.join(lines) + '\n'


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, 3)
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def _load_range(results: list[dict[str, Any]]) -> str:
    loads = [x for r in results for x in r.get('load_average', []) if x is not None]
    return f'{min(loads):.1f}–{max(loads):.1f}' if loads else 'not recorded'


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f'not JSON serializable: {type(obj)}')


def plot_tours(results: list[dict[str, Any]], planners: dict[str, TourPlanner],
               names: Sequence[str], out: Path) -> list[str]:
    """PNG per instance: the map and the seed-0 tours of refine=none and geodesic."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    files = []
    for r in results:
        if r['name'] not in names:
            continue
        planner = planners[r['map']]
        fig, axes = plt.subplots(1, 2, figsize=(11, 5.5))
        for ax, mode in zip(axes, ('none', 'geodesic')):
            tour = r['_tours'][mode]
            for comp in planner.map.components:
                x, y = comp.exterior.xy
                ax.fill(x, y, color='#f4f4f4', zorder=0)
                ax.plot(x, y, color='k', lw=0.8)
                for hole in comp.interiors:
                    hx, hy = hole.xy
                    ax.fill(hx, hy, color='#9a9a9a', zorder=1)
                    ax.plot(hx, hy, color='k', lw=0.5)
            ax.plot(tour.path[:, 0], tour.path[:, 1], color='tab:red', lw=1.2, zorder=2)
            ax.scatter(tour.goals[:, 0], tour.goals[:, 1], s=10, color='tab:blue', zorder=3)
            pd = 100.0 * (tour.length / r['reference']['length'] - 1.0)
            ax.set_title(f'{r["name"]}: refine={mode}, L = {tour.length:.1f} '
                         f'({pd:+.1f} % vs L_ref)', fontsize=9)
            ax.set_aspect('equal')
            ax.set_axis_off()
        fig.tight_layout()
        name = f'tour_{r["name"]}.png'
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)
    return files


def plot_scaling(scaling: dict[str, Any], out: Path) -> str:
    """Log-log PNG of both scaling curves with their fitted exponents."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    pre = scaling.get('precompute')
    if pre:
        v = [r['vertices'] for r in pre['rows']]
        axes[0].loglog(v, [r['seconds'] for r in pre['rows']], 'o-', color='k',
                       label=f'total (exp {_f(pre["exponent"])})')
        for stage in ('vertex_distances', 'MDS', 'visibility_graph'):
            axes[0].loglog(v, [max(r['timings'][stage], 1e-4) for r in pre['rows']], '.--',
                           label=f'{stage} (exp {_f(pre["stage_exponents"][stage])})')
        for extra in scaling.get('ctu_maps', []):
            axes[0].loglog(extra['vertices'], extra['seconds'], 's', color='tab:red', ms=5)
            axes[0].annotate(extra['name'], (extra['vertices'], extra['seconds']), fontsize=7)
        axes[0].set_xlabel('map vertices')
        axes[0].set_ylabel('precompute time [s]')
        axes[0].set_title('Precompute vs map size (dense_grid; CTU maps in red)', fontsize=9)
        axes[0].legend(fontsize=7)
        axes[0].grid(True, which='both', alpha=0.3)
    goals = scaling.get('goals')
    if goals:
        for key in (*MODES, 'lkh'):
            pts = [(r['n'], r[key]['seconds']) for r in goals['rows'] if key in r]
            label = 'LKH-3 peer (a)' if key == 'lkh' else f'refine={key}'
            axes[1].loglog([p[0] for p in pts], [p[1] for p in pts], 'o-',
                           label=f'{label} (exp {_f(goals["exponents"][key])})')
        axes[1].set_xlabel('goals')
        axes[1].set_ylabel('time per request [s]')
        axes[1].set_title(f'Plan time vs goals ({goals["map"]})', fontsize=9)
        axes[1].legend(fontsize=7)
        axes[1].grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'scaling.png', dpi=110)
    plt.close(fig)
    return 'scaling.png'


# ------------------------------------------------------------------------------------ main
def run(instances: list[Instance], opts: Options, maps_dir: Path, out: Path,
        command: str = '') -> dict[str, Any]:
    """Run the benchmark and write ``results.json``, ``results.md`` and the PNGs into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    warm_up()
    planners: dict[str, TourPlanner] = {}
    results = []
    for i, inst in enumerate(instances, start=1):
        t0 = time.perf_counter()
        if inst.map_file not in planners:
            pmap, _ = _pmap(maps_dir / inst.map_file)
            planners[inst.map_file] = precompute(pmap, opts)
        r = run_instance(inst, planners[inst.map_file], opts)
        results.append(r)
        peer = (f', (a) {r["peers"]["lkh"]["pd"]:.2f} % {r["peers"]["lkh"]["seconds"]:.2f} s, '
                f'(b) {r["peers"]["ortools"]["pd"]:.2f} %') if r['peers'] else ''
        _progress(
            f'[{i}/{len(instances)}] {inst.name} n={r["n"]} V={r["map_vertices"]}: '
            f'L_ref {r["reference"]["length"]:.2f}, precompute {r["precompute_seconds"]:.2f} s, '
            + ', '.join(f'{m} {r["modes"][m]["pdm"]:.2f} % {r["modes"][m]["plan_seconds"]:.3f} s'
                        for m in MODES) + peer + f' ({time.perf_counter() - t0:.1f} s)')
    report: dict[str, Any] = {
        'command': command, 'machine': machine_info(), 'options': {
            'seeds': opts.seeds, 'lkh_runs': opts.lkh_runs, 'ref_runs': opts.ref_runs,
            'ortools_seconds': opts.ortools_seconds, 'embedding_dim': opts.embedding_dim,
            'precompute_repeats': opts.precompute_repeats, 'peers': opts.peers,
            'quick': opts.quick}}
    if opts.scaling:
        grid = QUICK_SCALING_GRID if opts.quick else SCALING_GRID
        counts = QUICK_SCALING_GOALS if opts.quick else SCALING_GOALS
        scaling = {'precompute': scaling_precompute(grid, opts)}
        scaling['ctu_maps'] = [
            {'name': Path(f).stem, 'vertices': p.map.num_vertices,
             'seconds': p.precompute_seconds}
            for f, p in planners.items() if f.startswith('ctu/')]
        key = 'ctu/h2.yaml'
        if key not in planners:
            pmap, _ = _pmap(maps_dir / key)
            planners[key] = precompute(pmap, opts)
        scaling['goals'] = scaling_goals(planners[key], counts, opts, 'h2')
        report['scaling'] = scaling
    report['summary'] = summarize(results)
    report['figures'] = []
    if opts.plots:
        wanted = ('potholes17', 'dense53', 'h2_168', 'rooms_doors_150', 'default_60')
        report['figures'] = plot_tours(results, planners, wanted, out)
        if opts.scaling:
            plot_scaling(report['scaling'], out)
    report['total_seconds'] = time.perf_counter() - t_start
    for r in results:
        r.pop('_tours', None)
    report['instances'] = results
    (out / 'results.json').write_text(json.dumps(report, indent=1, default=_json_default) + '\n',
                                      encoding='utf-8')
    (out / 'results.md').write_text(markdown(report), encoding='utf-8')
    _progress(f'wrote {out / "results.json"} and {out / "results.md"} '
              f'({report["total_seconds"]:.0f} s in all)')
    return report


#: Map-parameter variants of ``--ablation`` (the embedding options the issue asked to measure).
ABLATION_VARIANTS: dict[str, dict[str, Any]] = {
    'default (m=10)': {},
    'm=5': {'embedding_dim': 5},
    'weights d^-1': {'mds_weight_exponent': 1.0},
    'Steiner 25 deg': {'cdt_min_angle': 25.0},
    'weights + Steiner': {'mds_weight_exponent': 1.0, 'cdt_min_angle': 25.0},
}


def run_ablation(instances: list[Instance], opts: Options, maps_dir: Path) -> dict[str, Any]:
    """PDM of refine=none and refine=geodesic and precompute time per embedding variant."""
    rows = []
    for i, inst in enumerate(instances, start=1):
        pmap, _ = _pmap(maps_dir / inst.map_file)
        base = TourPlanner.precompute(pmap)
        dist = base.metric.distance_matrix(base.metric.point_set(inst.goals))
        ref = tour_length(dist, solve_lkh(dist, opts.ref_runs))
        row: dict[str, Any] = {'name': inst.name, 'n': len(inst.goals), 'ref': ref,
                               'variants': {}}
        for label, overrides in ABLATION_VARIANTS.items():
            planner = TourPlanner.precompute(pmap, MapParams(**overrides))
            out = {'precompute_seconds': planner.precompute_seconds, 'stress': planner.stress}
            for mode in ('none', 'geodesic'):
                lengths = [planner.plan(inst.goals, SolverParams(refine=mode, seed=s)).length
                           for s in range(opts.seeds)]
                out[mode] = _stats(lengths, ref)[0]
            row['variants'][label] = out
        rows.append(row)
        _progress(f'[ablation {i}/{len(instances)}] {inst.name}: ' + ', '.join(
            f'{k} none {v["none"]:.2f} % geo {v["geodesic"]:.2f} %'
            for k, v in row['variants'].items()))
    means = {label: {key: float(np.mean([r['variants'][label][key] for r in rows]))
                     for key in ('none', 'geodesic', 'precompute_seconds')}
             for label in ABLATION_VARIANTS}
    return {'seeds': opts.seeds, 'rows': rows, 'means': means}


def ablation_markdown(ablation: dict[str, Any]) -> str:
    """Markdown table of :func:`run_ablation`."""
    labels = list(ablation['means'])
    lines = ['## Embedding options (ablation)', '',
             f'PDM (%) of refine=none / refine=geodesic over {ablation["seeds"]} seeds, against '
             'LKH-3; precompute in seconds.', '',
             '| Problem | n | ' + ' | '.join(labels) + ' |',
             '|---|---:|' + '---|' * len(labels)]
    for r in ablation['rows'] + [{'name': '**mean**', 'n': '', 'variants': ablation['means']}]:
        lines.append(f'| {r["name"]} | {r["n"]} | ' + ' | '.join(
            f'{v["none"]:.2f} / {v["geodesic"]:.2f} ({v["precompute_seconds"]:.2f} s)'
            for v in (r['variants'][k] for k in labels)) + ' |')
    return '\n'.join(lines) + '\n'


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of ``tsp_mds_benchmark``."""
    p = CliArgumentParser(
        prog='tsp_mds_benchmark',
        description='Benchmark the planner (refine=none/embedding/geodesic) against LKH-3 '
                    '(elkai) and OR-Tools on the CTU maps and synthetic families.')
    p.add_argument('--quick', action='store_true',
                   help='a subset of the suite, 3 seeds and short scaling curves (< 2 min)')
    p.add_argument('--seeds', type=int, default=None,
                   help='SOM seeds per mode and instance (default 20, 3 with --quick)')
    p.add_argument('--instances', default='',
                   help='comma-separated instance names (default: the whole suite)')
    p.add_argument('--list', action='store_true', help='list the instances and exit')
    p.add_argument('--out', default='doc/benchmark', help='output directory')
    p.add_argument('--maps-dir', default=None, help='maps directory (default: config/maps)')
    p.add_argument('--lkh-runs', type=int, default=1, help='elkai runs of peer (a)')
    p.add_argument('--ref-runs', type=int, default=10, help='elkai runs of the reference')
    p.add_argument('--ortools-seconds', type=float, default=1.0,
                   help='OR-Tools time limit per 100 goals (at least this much)')
    p.add_argument('--embedding-dim', type=int, default=10, help='embedding dimension m')
    p.add_argument('--precompute-repeats', type=int, default=None,
                   help='precompute each map this often and keep the fastest '
                        '(default 2, 1 with --quick)')
    p.add_argument('--no-peers', action='store_true', help='skip peers (a) and (b)')
    p.add_argument('--no-plots', action='store_true', help='write no PNG files')
    p.add_argument('--no-scaling', action='store_true', help='skip the scaling curves')
    p.add_argument('--ablation', action='store_true',
                   help='instead of the suite, compare the embedding options (dimension, '
                        'SMACOF weights, CDT Steiner points) on the (quick) instances')
    p.add_argument('--render', metavar='JSON', default=None,
                   help='only re-write results.md (into --out) from an existing results.json')
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``tsp_mds_benchmark``."""
    args = build_parser().parse_args(argv)
    maps_dir = Path(args.maps_dir) if args.maps_dir else default_maps_dir()
    if args.render:
        report = json.loads(Path(args.render).read_text(encoding='utf-8'))
        report['summary'] = summarize(report['instances'])
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / 'results.md').write_text(markdown(report), encoding='utf-8')
        return 0
    if args.list:
        for name, f, n in FULL_SUITE:
            print(f'{name:22s} {f:28s} {n if n else "file goals"}'
                  f'{"  (quick)" if name in QUICK_SUITE else ""}')
        return 0
    names = [s.strip() for s in args.instances.split(',') if s.strip()]
    opts = Options(
        seeds=args.seeds if args.seeds is not None else (3 if args.quick else 20),
        lkh_runs=args.lkh_runs, ref_runs=args.ref_runs, ortools_seconds=args.ortools_seconds,
        embedding_dim=args.embedding_dim,
        precompute_repeats=(args.precompute_repeats if args.precompute_repeats is not None
                            else (1 if args.quick else 2)),
        peers=not args.no_peers, plots=not args.no_plots, scaling=not args.no_scaling,
        quick=args.quick)
    if opts.seeds < 1:
        raise SystemExit('--seeds must be >= 1')
    instances = build_suite(names, maps_dir, quick=args.quick)
    if args.ablation:
        warm_up()
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        ablation = run_ablation(instances, opts, maps_dir)
        (out / 'ablation.json').write_text(json.dumps(ablation, indent=1) + '\n',
                                           encoding='utf-8')
        (out / 'ablation.md').write_text(ablation_markdown(ablation), encoding='utf-8')
        _progress(f'wrote {out / "ablation.md"}')
        return 0
    command = 'tsp_mds_benchmark ' + ' '.join(sys.argv[1:] if argv is None else argv)
    run(instances, opts, maps_dir, Path(args.out), command=command.strip())
    return 0


if __name__ == '__main__':
    sys.exit(main())
