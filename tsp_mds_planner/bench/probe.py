"""
Fresh-process measurements: precompute per stage and peak memory of one map.

The node's ready time is grid conversion, inflation and every precompute stage in one process;
its memory is that process's peak resident set. :func:`run_probe` therefore runs each
measurement in a new Python process (``python -m tsp_mds_planner.bench.probe``, a JSON job on
stdin, a JSON result on stdout); the child reports its own ``ru_maxrss`` (the figure the
operating system gives the parent when it is reaped) right after the precompute
(``precompute_rss_mb``) and at its end (``peak_rss_mb``, planning included). A job is one of

* ``{'kind': 'map_server', 'path': ..., 'robot_radius': r, 'goals': [50, 200], ...}``: read
  and convert a map_server map, build the (inflated) map, precompute, then plan goal sets drawn
  in the largest free-space component and solve them with LKH-3 for the reference;
* ``{'kind': 'map_file', 'path': ...}``: the same for any other map file (read with
  :func:`~tsp_mds_planner.io.map_files.load_map`, e.g. a CTU map);
* ``{'kind': 'dense_grid', 'k': k, 'max_map_vertices': v}``: precompute ``dense_grid(k)``;
* ``{'kind': 'noisy_grid', 'size': s, 'speckle': p, 'seed': seed, 'min_obstacle_area': a}``: an
  ``s`` x ``s`` free grid with a fraction ``p`` of occupied cells (seeded), converted or
  rejected with the default ``max_map_vertices``;
* ``{'kind': 'plan', 'path': ... or 'square': side, 'n': n, 'goal_seed': s, 'refine': r,
  'seed': k}``: precompute a map file (or an obstacle-free ``side`` x ``side`` square), draw
  ``n`` goals in its largest free-space component and plan them once (``'solver': 'lkh'``:
  solve them with LKH-3 on their coordinates instead, ``'lkh_runs'`` / ``'lkh_trials'``); the
  peak RSS is taken right after the plan, before the optional reference (``'reference_runs'``:
  LKH-3 on the exact goal matrix);
* ``{'kind': 'fleet', 'path': ..., 'n': n, 'k': k, 'seed': s}``: the fleet benchmark's scale
  case (:func:`~tsp_mds_planner.bench.fleet.scale_probe`): ``plan_fleet`` of n goals among k
  robots, peak RSS, every goal once, collision-free paths.

Every child first loads the numba kernels from their cache on a tiny map (``warm_up``), so no
figure includes compilation; the RSS after it is reported as ``baseline_rss_mb``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import resource
import subprocess
import sys
import time
from typing import Any

import numpy as np

__all__ = ['NOISY_GRID_RESOLUTION', 'ProbeError', 'noisy_grid', 'probe',
           'run_probe']

#: ``ru_maxrss`` is in KiB on Linux.
_RSS_UNIT_MB = 1.0 / 1024.0
#: Resolution (m) of the generated noisy grid: a typical SLAM map cell.
NOISY_GRID_RESOLUTION = 0.05
#: Side (cells) of the warm-up grid: big enough for one obstacle with a margin around it.
_WARM_CELLS = 24


class ProbeError(RuntimeError):
    """A probe process failed (its stderr's last line is in the message)."""


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * _RSS_UNIT_MB


def run_probe(job: dict[str, Any], timeout: float | None = None,
              env: dict[str, str] | None = None) -> dict[str, Any]:
    """
    Run ``job`` in a fresh Python process; its result plus ``peak_rss_mb`` and ``wall_s``.

    ``env`` adds to the child's environment (``NUMBA_NUM_THREADS='1'`` for a single-core run,
    ``PYTHONPATH`` to measure another source tree of the package: the child then runs in that
    directory, since ``python -m`` puts its working directory first on the path).

    Raises
    ------
    ProbeError
        If the child exits with an error or prints no result; on ``timeout`` (s) it is killed.

    """
    t0 = time.perf_counter()
    source = (env or {}).get('PYTHONPATH') or str(Path(__file__).resolve().parents[2])
    proc = subprocess.Popen([sys.executable, '-m', 'tsp_mds_planner.bench.probe'],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=source,
                            env=None if env is None else {**os.environ, **env})
    try:
        out, err = proc.communicate(json.dumps(job), timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise ProbeError(f'probe {job} timed out after {timeout} s') from None
    wall = time.perf_counter() - t0
    if proc.returncode != 0 or not out.strip():
        last = err.strip().splitlines()[-1] if err.strip() else f'exit code {proc.returncode}'
        raise ProbeError(f'probe {job.get("kind")} failed: {last}')
    result = json.loads(out.strip().splitlines()[-1])
    result['wall_s'] = wall
    return result


def _warm() -> float:
    """Load every kernel of the measured path (planner, grid conversion, inflation)."""
    import contextlib
    import io

    from ..io.occupancy_grid import grid_to_polygons
    from ..planner import build_map
    from ..params import MapParams
    from .runner import warm_up

    with contextlib.redirect_stderr(io.StringIO()):
        warm_up()
    grid = np.zeros((_WARM_CELLS, _WARM_CELLS), dtype=np.int8)
    grid[_WARM_CELLS // 3:_WARM_CELLS // 2, _WARM_CELLS // 3:_WARM_CELLS // 2] = 100
    conv = grid_to_polygons(grid, NOISY_GRID_RESOLUTION)
    build_map(conv.boundary, conv.obstacles, MapParams(robot_radius=NOISY_GRID_RESOLUTION))
    return _rss_mb()


def _precompute(pmap, params) -> tuple[Any, dict[str, float]]:
    from ..planner import TourPlanner

    planner = TourPlanner.precompute(pmap, params)
    return planner, dict(planner.timings)


def _plan_goals(planners: dict[str, Any], n: int, job: dict[str, Any]) -> dict[str, Any]:
    """Plan ``n`` seeded goals with every planner and mode; LKH-3 peer and reference."""
    from ..ordering.tours import tour_length
    from ..params import SolverParams
    from .results import COMPARED_MODES
    from ..tools.synthetic_maps import sample_goals
    from .peers import run_peer, solve_lkh
    from .results import percent_above
    from .suite import GOAL_CLEARANCE, GOAL_SEED_BASE

    default = next(iter(planners.values()))
    goals = sample_goals(default.map.components[0], n, GOAL_SEED_BASE + n,
                         clearance=GOAL_CLEARANCE)
    methods: dict[str, dict[str, Any]] = {}
    for label, planner in planners.items():
        methods[label] = {}
        for mode in job.get('modes', COMPARED_MODES):
            runs = [planner.plan(goals, SolverParams(refine=mode, seed=s))
                    for s in range(int(job.get('seeds', 3)))]
            methods[label][mode] = {'lengths': [t.length for t in runs],
                                    'plan_s': float(np.mean([t.plan_seconds for t in runs]))}
    peer, dist = run_peer(default, goals, lambda d: solve_lkh(d, int(job.get('lkh_runs', 1))))
    t0 = time.perf_counter()
    ref_lkh = tour_length(dist, solve_lkh(dist, int(job.get('ref_runs', 5))))
    ref_s = time.perf_counter() - t0
    seen = [x for m in methods.values() for r in m.values() for x in r['lengths']]
    ref = min([ref_lkh, peer.length] + seen)
    for m in methods.values():
        for r in m.values():
            r['pdm'] = percent_above(float(np.mean(r['lengths'])), ref)
            r['pdb'] = percent_above(float(np.min(r['lengths'])), ref)
    return {'n': n, 'ref': ref, 'ref_lkh': ref_lkh, 'ref_s': ref_s, 'methods': methods,
            'lkh': {'length': peer.length, 'seconds': peer.seconds,
                    'pd': percent_above(peer.length, ref)}}


def _map(job: dict[str, Any]) -> dict[str, Any]:
    """
    Run a map file (map_server maps: read, converted and timed apart) through the precompute.

    ``'upsample': f`` makes each cell of a map_server map f x f cells of 1/f its size (the same
    map at a finer resolution); ``'compare'`` lists other ``mds_method`` s precomputed on the
    same map, whose tours are planned too; ``'full_stress': True`` adds every method's stress
    over all vertex pairs.
    """
    import dataclasses

    from ..io.map_files import load_map
    from ..io.map_server import load_occupancy_grid
    from ..io.occupancy_grid import grid_to_polygons
    from ..params import MapParams
    from ..planner import build_map
    from ..precompute_memory import estimate_precompute_memory

    params = MapParams(robot_radius=float(job.get('robot_radius', 0.0)),
                       max_map_vertices=int(job.get('max_map_vertices',
                                                    MapParams().max_map_vertices)))
    out: dict[str, Any] = {}
    t0 = time.perf_counter()
    if job['kind'] == 'map_server':
        grid = load_occupancy_grid(job['path'])
        factor = int(job.get('upsample', 1))
        cells = np.repeat(np.repeat(grid.cells, factor, axis=0), factor, axis=1) \
            if factor > 1 else grid.cells
        resolution = grid.resolution / factor
        t1 = time.perf_counter()
        conv = grid_to_polygons(cells, resolution, grid.origin,
                                max_map_vertices=params.max_map_vertices)
        boundary, obstacles = conv.boundary, conv.obstacles
        out.update({'grid': list(cells.shape), 'resolution': resolution,
                    'raw_vertices': conv.raw_vertices, 'grid_vertices': conv.num_vertices,
                    'obstacles': len(conv.obstacles), 'conversion': conv.summary()})
    else:
        mfile = load_map(job['path'])
        t1 = time.perf_counter()
        boundary, obstacles = mfile.boundary, mfile.obstacles
    t2 = time.perf_counter()
    pmap = build_map(boundary, obstacles, params)
    t3 = time.perf_counter()
    planner, timings = _precompute(pmap, params)
    out.update({'vertices': pmap.num_vertices, 'reflex': int(pmap.is_reflex.sum()),
                'components': len(pmap.components),
                'stages': {'map_read': t1 - t0, 'grid_conversion': t2 - t1,
                           'inflation': t3 - t2, **timings},
                'stress': {params.mds_method: planner.stress},
                'estimate_mb': estimate_precompute_memory(pmap, params).mib,
                'precompute_rss_mb': _rss_mb()})
    out['ready_s'] = float(sum(out['stages'].values()))
    planners = {params.mds_method: planner}
    out['compare_precompute_s'] = {}
    for method in job.get('compare', ()):
        other = dataclasses.replace(params, mds_method=method)
        planners[method], other_timings = _precompute(pmap, other)
        out['stress'][method] = planners[method].stress
        out['compare_precompute_s'][method] = float(sum(other_timings.values()))
    if job.get('full_stress'):
        from .runner import full_stress

        out['full_stress'] = {method: full_stress(p) for method, p in planners.items()}
    out['plans'] = [_plan_goals(planners, int(n), job) for n in job.get('goals', ())]
    return out


def _dense_grid(job: dict[str, Any]) -> dict[str, Any]:
    from ..params import MapParams
    from ..planner import build_map
    from ..precompute_memory import estimate_precompute_memory
    from ..tools.synthetic_maps import dense_grid

    smap = dense_grid(k=int(job['k']), seed=0)
    params = MapParams(max_map_vertices=int(job.get('max_map_vertices', 10**6)),
                       max_precompute_memory=0)
    t0 = time.perf_counter()
    pmap = build_map(smap.boundary, smap.obstacles, params)
    build = time.perf_counter() - t0
    planner, timings = _precompute(pmap, params)
    return {'k': int(job['k']), 'vertices': pmap.num_vertices,
            'reflex': int(pmap.is_reflex.sum()),
            'cdt_vertices': len(planner.triangulation.vertices),
            'graph_edges': planner.metric.num_graph_edges,
            'stages': {'map_build': build, **timings},
            'seconds': build + planner.precompute_seconds, 'stress': planner.stress,
            'estimate_mb': estimate_precompute_memory(pmap, params).mib,
            'precompute_rss_mb': _rss_mb()}


def noisy_grid(size: int, speckle: float, seed: int) -> np.ndarray:
    """Return a ``size`` x ``size`` free grid (values 0) with a seeded fraction occupied."""
    rng = np.random.default_rng(seed)
    grid = np.zeros((size, size), dtype=np.int8)
    grid[rng.random((size, size)) < speckle] = 100
    return grid


def _noisy_grid(job: dict[str, Any]) -> dict[str, Any]:
    from ..errors import InvalidMapError
    from ..io.occupancy_grid import grid_to_polygons
    from ..params import MapParams

    grid = noisy_grid(int(job['size']), float(job['speckle']), int(job.get('seed', 0)))
    limit = int(job.get('max_map_vertices', MapParams().max_map_vertices))
    t0 = time.perf_counter()
    try:
        conv = grid_to_polygons(grid, NOISY_GRID_RESOLUTION,
                                min_obstacle_area=float(job.get('min_obstacle_area', 0.0)),
                                max_map_vertices=limit)
        outcome = f'converted: {conv.summary()}'
    except InvalidMapError as err:
        outcome = f'rejected: {err}'
    return {'size': int(job['size']), 'speckle': float(job['speckle']),
            'min_obstacle_area': float(job.get('min_obstacle_area', 0.0)),
            'seconds': time.perf_counter() - t0, 'outcome': outcome,
            'precompute_rss_mb': _rss_mb()}


def _plan(job: dict[str, Any]) -> dict[str, Any]:
    """One plan (or LKH-3 tour) of seeded goals in a fresh process; see the module docstring."""
    from ..geometry.polygon_map import PolygonMap
    from ..ordering.tours import tour_length
    from ..params import SolverParams
    from ..planner import TourPlanner
    from ..tools.synthetic_maps import sample_goals
    from .peers import solve_lkh, solve_lkh_points
    from .suite import GOAL_CLEARANCE, load_suite_map

    if 'square' in job:
        side = float(job['square'])
        pmap = PolygonMap.from_rings([(0.0, 0.0), (side, 0.0), (side, side), (0.0, side)], [])
    else:
        pmap, _ = load_suite_map(job['path'])
    planner = TourPlanner.precompute(pmap)
    out: dict[str, Any] = {'vertices': pmap.num_vertices, 'reflex': int(pmap.is_reflex.sum()),
                           'precompute_s': planner.precompute_seconds,
                           'precompute_rss_mb': _rss_mb()}
    n = int(job['n'])
    goals = sample_goals(pmap.components[0], n, int(job['goal_seed']), clearance=GOAL_CLEARANCE)
    t0 = time.perf_counter()
    if job.get('solver', 'planner') == 'lkh':
        if pmap.is_reflex.any() or len(pmap.components[0].interiors):
            raise ValueError('the LKH-3 coordinate peer needs an obstacle-free convex map')
        order = np.asarray(solve_lkh_points(goals, int(job.get('lkh_runs', 1)),
                                            int(job.get('lkh_trials', 100))))
        legs = goals[np.roll(order, -1)] - goals[order]
        seconds = time.perf_counter() - t0
        out.update({'length': float(np.hypot(legs[:, 0], legs[:, 1]).sum()),
                    'plan_s': seconds, 'timings': {'lkh': seconds}, 'refine': 'lkh',
                    'som_epochs': 0})
    else:
        tour = planner.plan(goals, SolverParams(refine=job.get('refine', 'auto'),
                                                seed=int(job.get('seed', 0))))
        out.update({'length': float(tour.length), 'plan_s': tour.plan_seconds,
                    'timings': dict(tour.timings), 'refine': tour.refine,
                    'som_epochs': int(tour.som_epochs)})
    out['plan_wall_s'] = time.perf_counter() - t0
    out['peak_rss_mb'] = _rss_mb()
    runs = int(job.get('reference_runs', 0))
    if runs > 0:
        t1 = time.perf_counter()
        dist = planner.metric.distance_matrix(planner.metric.point_set(goals))
        out['reference_lkh'] = {'length': tour_length(dist, solve_lkh(dist, runs)),
                                'runs': runs, 'seconds': time.perf_counter() - t1}
    return out


def _fleet(job: dict[str, Any]) -> dict[str, Any]:
    """Run the fleet benchmark's scale case (:func:`.fleet.scale_probe`)."""
    from .fleet import scale_probe

    return scale_probe(job)


_KINDS = {'map_server': _map, 'map_file': _map, 'dense_grid': _dense_grid,
          'noisy_grid': _noisy_grid, 'plan': _plan, 'fleet': _fleet}


def probe(job: dict[str, Any]) -> dict[str, Any]:
    """Run one job in this process (see the module docstring); adds ``baseline_rss_mb``."""
    if job.get('kind') not in _KINDS:
        raise ValueError(f'unknown probe kind {job.get("kind")!r}; one of {sorted(_KINDS)}')
    baseline = _warm()
    result = _KINDS[job['kind']](job)
    result['baseline_rss_mb'] = baseline
    # A plan job takes its peak before its reference computation.
    result.setdefault('peak_rss_mb', _rss_mb())
    return result


def main() -> int:
    """Read a JSON job on stdin, print the JSON result on stdout."""
    print(json.dumps(probe(json.loads(sys.stdin.read()))), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
