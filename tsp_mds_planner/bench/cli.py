"""
``tsp_mds_benchmark``: quality and speed of the planner against LKH-3 and OR-Tools.

For every instance of the suite (the public CTU maps with the seed Table's goal counts plus the
synthetic families of :mod:`tsp_mds_planner.tools.synthetic_maps`) the command

1. precomputes the map once (timings per stage: visibility graph, shortest paths, CDT, vertex
   distances, MDS);
2. plans the goals with ``refine=none`` (the seed paper's method), ``embedding`` and
   ``geodesic`` (the default), each with ``--seeds`` SOM seeds (0, 1, ...);
3. runs the peers on the same goals: (a) exact geodesic goal matrix + LKH-3 (``elkai``,
   ``--lkh-runs`` runs), (b) exact matrix + OR-Tools routing (guided local search, time limit
   ``--ortools-seconds`` x max(1, n / 100) s); a peer's time includes its goal matrix and the
   path construction, as a request to the planner does;
4. computes the reference L_ref: the best of LKH-3 with ``--ref-runs`` runs and every tour
   seen in the run (so PDB >= 0).

Quality is PDM = 100 (mean / L_ref - 1) and PDB = 100 (best / L_ref - 1), in percent.

The CTU maps are not part of the package: they are read from ``--ctu-dir`` (default: the
environment variable ``TSP_MDS_PLANNER_CTU_MAPS``, else ``../shared/maps/ctu`` next to the
source tree), a folder with the map YAML files in ``yaml/``. Goal sets of the CTU maps without
public goals are drawn uniformly in the largest free-space component by
:func:`~tsp_mds_planner.tools.synthetic_maps.sample_goals` (clearance 0.05 m) with the seed
``1000 + n``; potholes17 and dense53 use the seed's own goals; synthetic maps use the goals of
their YAML files. Outputs go to ``--out`` (default ``doc/benchmark``): ``results.json`` (all raw
figures), ``results.md`` (tables), ``scaling.png`` and ``tour_*.png`` (``ablation.json`` and
``ablation.md`` with ``--ablation``). One progress line per instance is printed on stderr.

``--ablation-init`` runs instead of the suite and compares initial tours (the SOM's, a random
permutation, nearest neighbour, greedy edge, a Hilbert-curve order) under the same geodesic
iterated local search: PDM and wall time at 0, n, 3n, 10n and 30n kicks on h2, ta, warehouse and
two synthetic families with ``--init-sizes`` goals (``ablation_init.json``, ``.md``, ``.png``).

``--real-maps`` (the map_server maps of ``--real-dir``, default ``../shared/maps/real``) and
``--scaling`` (precompute time and peak memory of ``dense_grid(k)`` up to about 4 GiB, and the
ready-time targets) run instead of the suite, every map in a fresh process
(:mod:`tsp_mds_planner.bench.readiness`); their sections are merged into an existing
``results.json`` / ``results.md`` (else written to ``readiness.json`` / ``readiness.md``), the
memory curve into ``precompute_scaling.png``.

``--large-n`` runs instead of the suite: plan time (per stage) and peak RSS of the h2 map with
100 to 50,000 goals under the default ``refine=auto``, ``sparse`` against ``geodesic`` at 5000
goals, and an obstacle-free 100 m square with 10,000 goals against LKH-3, every plan in a fresh
process (:mod:`tsp_mds_planner.bench.large_n`; ``large_n.json``, ``large_n.md``,
``goal_scaling.png``).

``--fleet`` runs instead of the suite: k robots' tours (``plan_fleet``, min-max and min-sum,
the initial-split ablation) against OR-Tools routing (10 s and 60 s), PyVRP (30 s) and the
cluster-first baseline on the CTU maps h2, ta, warehouse, potholes and two real maps, plus the
20,000-goal scale case in a fresh process (:mod:`tsp_mds_planner.bench.fleet`; ``fleet.json``,
``fleet.md``, merged by instance name so subsets can be run one after the other; ``--quick``:
``fleet_quick.json`` / ``.md`` in under a minute).

Exit codes: 0 success, 2 bad arguments or missing maps (one ``error: ...`` line on stderr).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time
from typing import Any, Callable, Sequence

from .plots import (plot_ablation_init, plot_precompute_memory, plot_scaling, plot_tours,
                    TOUR_FIGURES)
from .report import (ablation_init_markdown, ablation_markdown, markdown, readiness_lines,
                     write_json, write_report)
from .results import InstanceResult, Report
from .runner import (INIT_MAPS, init_seeds, INIT_SIZES, Options, progress, QUICK_INIT_MAPS,
                     QUICK_INIT_SIZES, run_ablation, run_ablation_init, run_suite, warm_up)
from .suite import (build_suite, CTU_MAPS_ENV, FULL_SUITE, Instance, MapLocations, QUICK_SUITE,
                    SuiteError)
from .summary import summarize
from ..tools.cli import CliArgumentParser

__all__ = ['ablation_init', 'benchmark', 'build_parser', 'large_n', 'main', 'readiness',
           'render']

#: Defaults that differ with --quick: (full, quick).
SEEDS = (20, 3)
PRECOMPUTE_REPEATS = (2, 1)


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
    p.add_argument('--ctu-dir', default=None,
                   help=f'CTU maps folder, with the YAML files in yaml/ (default: ${CTU_MAPS_ENV}'
                        ', else ../shared/maps/ctu next to the source tree)')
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
    p.add_argument('--ablation-init', action='store_true',
                   help='instead of the suite, compare initial tours (SOM, random, nearest '
                        'neighbour, greedy edge, Hilbert curve) under the same geodesic ILS: '
                        'PDM and wall time at 0, n, 3n, 10n, 30n kicks, on h2, ta, warehouse, '
                        'rooms_doors and dense_grid (--quick: corridors, 30 and 60 goals); '
                        'writes ablation_init.json/.md/.png')
    p.add_argument('--init-sizes', default=None,
                   help='goal counts of --ablation-init, comma-separated '
                        f'(default {",".join(map(str, INIT_SIZES))})')
    p.add_argument('--init-seeds', default=None,
                   help='seeds of --ablation-init: one number for every goal count, or one per '
                        '--init-sizes entry (default 3 up to 500 goals, 2 above)')
    p.add_argument('--init-refine', choices=('geodesic', 'sparse'), default='geodesic',
                   help='refinement of --ablation-init: geodesic (the goal matrix, all five '
                        'starts) or sparse (no matrix, for large n: SOM, random and Hilbert '
                        'starts; writes ablation_init_sparse.json/.md/.png)')
    p.add_argument('--init-maps', default=None,
                   help='maps of --ablation-init, comma-separated labels (default '
                        f'{",".join(m for m, _ in INIT_MAPS)})')
    p.add_argument('--real-maps', action='store_true',
                   help='instead of the suite, the real-map table: every map_server map of '
                        '--real-dir (and ubremen upsampled x2) with robot_radius 0 and 0.2, '
                        'each in a fresh process (ready time per stage, peak RSS against the '
                        'memory estimate, stress over all pairs, PDM against LKH-3 for 50 and '
                        '200 goals, the sparse and the full-stress SGD embedding), and the plan '
                        'time of 1000 goals on ubremen')
    p.add_argument('--real-dir', default=None,
                   help='map_server maps of --real-maps (default: ../shared/maps/real next to '
                        'the source tree)')
    p.add_argument('--baseline-src', default=None, metavar='DIR',
                   help='with --real-maps: also time the plans of 1000 goals on ubremen with '
                        'the tsp_mds_planner package in DIR (another checkout, e.g. the last '
                        'release), in the same run')
    p.add_argument('--scaling', action='store_true',
                   help='instead of the suite, precompute time and peak RSS of dense_grid(k) '
                        'in fresh processes up to 19,604 vertices (4 GiB by the memory '
                        'estimate), also on one core for 4904, 10,004 and 19,604 vertices, and '
                        'the ready-time targets (h2, a speckled 4000x4000 grid)')
    p.add_argument('--large-n', action='store_true',
                   help='instead of the suite, large goal sets, every plan in a fresh process: '
                        'plan time and peak RSS on h2 against n (refine=auto), sparse vs '
                        'geodesic at 5000 goals (3 seeds each), a 100 m square with 10,000 goals '
                        'against LKH-3 (--quick: tiny sizes); writes large_n.json/.md and '
                        'goal_scaling.png')
    p.add_argument('--large-n-sizes', default=None,
                   help='goal counts of the --large-n curve, comma-separated (default '
                        '100,200,500,1000,2000,5000,10000,20000,50000)')
    p.add_argument('--large-n-seeds', type=int, default=1,
                   help='SOM seeds per goal count of the --large-n curve (default 1)')
    p.add_argument('--compare-n', type=int, default=None,
                   help='goals of the --large-n sparse / geodesic comparison (default 5000)')
    p.add_argument('--compare-seeds', type=int, default=None,
                   help='seeds per mode of that comparison (default 3; 0 skips it)')
    p.add_argument('--square-goals', type=int, default=None,
                   help='goals in the --large-n square against LKH-3 (default 10000; 0 skips)')
    p.add_argument('--lkh-trials', type=int, default=None,
                   help='LKH-3 trials per run on the square (default 100)')
    p.add_argument('--fleet', action='store_true',
                   help='instead of the suite, several robots: plan_fleet (min-max, min-sum, '
                        'the initial-split ablation) against OR-Tools routing, PyVRP and '
                        'cluster-first on h2, ta, warehouse, potholes, diag_basement, '
                        'nav2_warehouse with k in {2,3,5,8}, n in {100,500} (closed; open for '
                        'k = 3), n = 2000 on h2 and warehouse (k = 3, 8) and the 20,000-goal '
                        'k = 10 scale case; writes fleet.json/.md, merged by instance name '
                        '(--quick: a small grid in under a minute, fleet_quick.json/.md)')
    p.add_argument('--fleet-only', default='',
                   help='--fleet: only these maps or instance names, comma-separated '
                        '(e.g. h2,ta or h2_n100_k3)')
    p.add_argument('--fleet-robots', default=None,
                   help='--fleet: only these robot counts k, comma-separated')
    p.add_argument('--fleet-goals', default=None,
                   help='--fleet: only these goal counts n, comma-separated')
    p.add_argument('--fleet-ends', default=None,
                   help='--fleet: only these end modes (closed, open), comma-separated')
    p.add_argument('--fleet-time-limits', default=None,
                   help='--fleet: OR-Tools time limits in s, comma-separated (default 10,60; '
                        'the longest is the min-max reference)')
    p.add_argument('--pyvrp-seconds', type=float, default=None,
                   help='--fleet: PyVRP time limit in s (default 30)')
    p.add_argument('--fleet-scale-goals', type=int, default=None,
                   help='--fleet: goals of the scale case on h2 with 10 robots (default '
                        '20000; 0 skips it)')
    p.add_argument('--fleet-reuse-peers', action='store_true',
                   help='--fleet: keep the OR-Tools and PyVRP results stored in fleet.json for '
                        'the same instance (marked reused_from, with their load and code) and '
                        're-run only ours and cluster-first')
    p.add_argument('--fleet-fresh', action='store_true',
                   help='--fleet: start a new fleet.json instead of merging into it')
    p.add_argument('--render', metavar='JSON', default=None,
                   help='only re-write results.md (into --out) from an existing results.json '
                        '(a fleet*.json: re-score it and re-write it and its .md)')
    return p


def render(results_json: Path, out: Path) -> Report:
    """Re-write ``out/results.md`` from a ``results.json`` (summary re-computed)."""
    data = json.loads(Path(results_json).read_text(encoding='utf-8'))
    instances = [InstanceResult.from_dict(r) for r in data['instances']]
    report = Report.from_dict(data, summarize(instances))
    out.mkdir(parents=True, exist_ok=True)
    (out / 'results.md').write_text(markdown(report), encoding='utf-8')
    return report


def benchmark(instances: Sequence[Instance], opts: Options, locations: MapLocations,
              out: Path, command: str = '') -> Report:
    """Run the suite and write ``results.json``, ``results.md`` and the PNGs into ``out``."""
    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    run = run_suite(instances, opts, locations, command=command)
    report = run.report
    if opts.plots:
        report.figures = plot_tours(report.instances, run.planners, run.tours, TOUR_FIGURES,
                                    out)
        if report.scaling is not None:
            plot_scaling(report.scaling, out)
    report.total_seconds = time.perf_counter() - t_start
    write_report(report, out)
    progress(f'wrote {out / "results.json"} and {out / "results.md"} '
             f'({report.total_seconds:.0f} s in all)')
    return report


def readiness(args: argparse.Namespace, opts: Options, out: Path) -> dict[str, Any]:
    """
    Run ``--real-maps`` and / or ``--scaling``; merge them into ``out/results.json``.

    The sections replace those of an existing ``results.json`` (the rest is kept) and
    ``results.md`` is re-rendered; without one they are written to ``readiness.json`` and
    ``readiness.md``.

    Raises
    ------
    SuiteError
        If ``--real-maps`` finds no map_server map in its folder.

    """
    from .readiness import (default_real_dir, run_plan_time, run_precompute_scaling,
                            run_real_maps, run_targets)

    sections: dict[str, Any] = {}
    real_dir = Path(args.real_dir) if args.real_dir else default_real_dir()
    if args.baseline_src and not (Path(args.baseline_src) / 'tsp_mds_planner').is_dir():
        raise SuiteError(f'--baseline-src {args.baseline_src}: no tsp_mds_planner package there')
    if args.real_maps:
        if not real_dir.is_dir():
            raise SuiteError(f'real maps not found at {real_dir} (shared data beside the '
                             'repository; set --real-dir)')
        try:
            sections['real_maps'] = run_real_maps(real_dir, seeds=opts.seeds,
                                                  lkh_runs=opts.lkh_runs,
                                                  ref_runs=opts.ref_runs, progress=progress)
        except FileNotFoundError as exc:
            raise SuiteError(str(exc)) from None
        sections['plan_time'] = run_plan_time(
            real_dir, Path(args.baseline_src) if args.baseline_src else None, progress=progress)
    if args.scaling:
        sections['precompute_memory'] = run_precompute_scaling(progress=progress)
        ctu = Path(args.ctu_dir) if args.ctu_dir else MapLocations.default().ctu_dir
        sections['readiness_targets'] = run_targets(ctu, progress=progress)
        if opts.plots:
            plot_precompute_memory(sections['precompute_memory'], out)
    out.mkdir(parents=True, exist_ok=True)
    results = out / 'results.json'
    if results.is_file():
        data = json.loads(results.read_text(encoding='utf-8'))
        data.update(sections)
        write_json(results, data)
        render(results, out)
        progress(f'updated {results} and {out / "results.md"}')
    else:
        write_json(out / 'readiness.json', sections)
        (out / 'readiness.md').write_text('\n'.join(readiness_lines(sections)) + '\n',
                                          encoding='utf-8')
        progress(f'wrote {out / "readiness.json"} and {out / "readiness.md"}')
    return sections


def _int_list(text: str, what: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise ValueError(f'{what} must be comma-separated integers, got {text!r}') from None
    if not values or min(values) < 1:
        raise ValueError(f'{what} must be integers >= 1, got {text!r}')
    return values


def ablation_init(args: argparse.Namespace, opts: Options, locations: MapLocations, out: Path,
                  command: str = '') -> dict[str, Any]:
    """
    Run ``--ablation-init``; write ``ablation_init.json``, ``.md`` and ``.png`` into ``out``.

    Raises
    ------
    ValueError
        For unusable ``--init-*`` options.
    SuiteError
        For a missing map.

    """
    t0 = time.perf_counter()
    known = dict(INIT_MAPS + QUICK_INIT_MAPS)
    if args.init_maps:
        labels = [m.strip() for m in args.init_maps.split(',') if m.strip()]
        unknown = [m for m in labels if m not in known]
        if unknown:
            raise ValueError(f'unknown --init-maps {", ".join(unknown)} (known: '
                             f'{", ".join(known)})')
        maps = [(m, known[m]) for m in labels]
    else:
        maps = list(QUICK_INIT_MAPS if args.quick else INIT_MAPS)
    sizes = (_int_list(args.init_sizes, '--init-sizes') if args.init_sizes
             else list(QUICK_INIT_SIZES if args.quick else INIT_SIZES))
    if args.init_seeds:
        seeds = _int_list(args.init_seeds, '--init-seeds')
        if len(seeds) == 1:
            seeds = seeds * len(sizes)
        if len(seeds) != len(sizes):
            raise ValueError(f'--init-seeds needs 1 or {len(sizes)} values, got {len(seeds)}')
    else:
        seeds = [init_seeds(n) for n in sizes]
    for _, map_file in maps:
        locations.path(map_file)
    warm_up()
    out.mkdir(parents=True, exist_ok=True)
    result = run_ablation_init(maps, sizes, seeds, opts, locations, refine=args.init_refine)
    result.command = command
    result.total_seconds = time.perf_counter() - t0
    name = 'ablation_init' if args.init_refine == 'geodesic' else 'ablation_init_sparse'
    return _write_study(out, name, result, ablation_init_markdown(result),
                        (lambda: plot_ablation_init(result, out, name=f'{name}.png'))
                        if opts.plots else None)


def large_n(args: argparse.Namespace, opts: Options, locations: MapLocations, out: Path,
            command: str = '') -> dict[str, Any]:
    """
    Run ``--large-n``; write ``large_n.json``, ``large_n.md`` and ``goal_scaling.png``.

    Raises
    ------
    ValueError
        For unusable ``--large-n-*`` options.
    SuiteError
        If the h2 map is missing.

    """
    from .large_n import large_n_markdown, LargeNSettings, run_large_n, TARGET_PEAK_MB
    from .plots import plot_goal_scaling

    h2 = locations.path('ctu/h2.yaml')
    given = {'seeds': args.large_n_seeds, 'compare_n': args.compare_n,
             'compare_seeds': args.compare_seeds, 'square_goals': args.square_goals,
             'lkh_runs': args.lkh_runs, 'lkh_trials': args.lkh_trials,
             'peers': not args.no_peers}
    if args.large_n_sizes:
        given['sizes'] = _int_list(args.large_n_sizes, '--large-n-sizes')
    given = {k: v for k, v in given.items() if v is not None}
    # 0 skips the comparison / the square; the others need at least 1.
    lowest = {'seeds': ('--large-n-seeds', 1), 'compare_n': ('--compare-n', 1),
              'lkh_trials': ('--lkh-trials', 1), 'compare_seeds': ('--compare-seeds', 0),
              'square_goals': ('--square-goals', 0)}
    for key, (option, low) in lowest.items():
        if key in given and given[key] < low:
            raise ValueError(f'{option} must be >= {low}, got {given[key]}')
    settings = (LargeNSettings.quick(h2, **given) if args.quick
                else LargeNSettings(h2_path=h2, **given))
    out.mkdir(parents=True, exist_ok=True)
    result = run_large_n(settings, progress=progress)
    result.command = command
    return _write_study(out, 'large_n', result, large_n_markdown(result),
                        (lambda: plot_goal_scaling(result.scaling, out,
                                                   memory_budget_mb=TARGET_PEAK_MB))
                        if opts.plots else None)


def fleet(args: argparse.Namespace, opts: Options, locations: MapLocations, out: Path,
          command: str = '') -> dict[str, Any]:
    """
    Run ``--fleet``; write ``fleet.json`` and ``fleet.md`` (``fleet_quick.*``).

    Raises
    ------
    ValueError
        For unusable ``--fleet-*`` options or a selection that matches no instance.
    SuiteError
        For a missing map.

    """
    from . import fleet as study
    from .readiness import default_real_dir

    quick = args.quick
    cases = (study.fleet_grid(study.QUICK_MAPS, study.QUICK_ROBOTS, study.QUICK_GOALS,
                              large=False) if quick else study.fleet_grid())
    if args.fleet_only:
        only = {s.strip() for s in args.fleet_only.split(',') if s.strip()}
        known = set(study.FLEET_MAPS) | {c.name for c in cases}
        unknown = sorted(only - known)
        if unknown:
            raise ValueError(f'unknown --fleet-only {", ".join(unknown)} (maps: '
                             f'{", ".join(study.FLEET_MAPS)}, or instance names)')
        cases = [c for c in cases if c.map in only or c.name in only]
    if args.fleet_robots:
        robots = set(_int_list(args.fleet_robots, '--fleet-robots'))
        cases = [c for c in cases if c.k in robots]
    if args.fleet_goals:
        goals = set(_int_list(args.fleet_goals, '--fleet-goals'))
        cases = [c for c in cases if c.n in goals]
    if args.fleet_ends:
        ends = {s.strip() for s in args.fleet_ends.split(',') if s.strip()}
        if ends - {'closed', 'open'}:
            raise ValueError(f'--fleet-ends takes closed and / or open, got {args.fleet_ends}')
        cases = [c for c in cases if c.end_mode in ends]
    scale_goals = args.fleet_scale_goals
    if scale_goals is not None and scale_goals < 0:
        raise ValueError(f'--fleet-scale-goals must be >= 0, got {scale_goals}')
    if not cases and scale_goals == 0:
        raise ValueError('the --fleet selection matches no instance')
    if args.fleet_time_limits:
        try:
            limits = tuple(float(v) for v in args.fleet_time_limits.split(',') if v.strip())
        except ValueError:
            raise ValueError(f'--fleet-time-limits takes numbers, got '
                             f'{args.fleet_time_limits!r}') from None
    else:
        limits = study.QUICK_TIME_LIMITS if quick else study.TIME_LIMITS
    pyvrp = args.pyvrp_seconds if args.pyvrp_seconds is not None else (
        study.QUICK_PYVRP_SECONDS if quick else study.PYVRP_SECONDS)
    if not limits or min(limits) <= 0 or pyvrp <= 0:
        raise ValueError('--fleet-time-limits and --pyvrp-seconds must be > 0')
    default_scale = study.QUICK_SCALE if quick else (study.SCALE_GOALS, study.SCALE_ROBOTS)
    scale = default_scale if scale_goals is None else (
        (scale_goals, default_scale[1]) if scale_goals else None)
    real_dir = Path(args.real_dir) if args.real_dir else default_real_dir()
    for label in dict.fromkeys(c.map for c in cases):
        name = study.FLEET_MAPS[label]
        if name.startswith(study.REAL_PREFIX):
            if not (real_dir / name[len(study.REAL_PREFIX):]).is_file():
                raise SuiteError(f'real map {label} not found in {real_dir} (shared data '
                                 'beside the repository; set --real-dir)')
        else:
            locations.path(name)
    if scale:
        locations.path(study.FLEET_MAPS[study.SCALE_MAP])
    settings = study.FleetSettings(cases=cases, time_limits=limits, pyvrp_seconds=pyvrp,
                                   scale=scale, peers=not args.no_peers, quick=quick,
                                   reuse_peers=args.fleet_reuse_peers)
    return study.run_fleet(settings, locations, real_dir, out, command,
                           fresh=args.fleet_fresh, progress=progress)


def _write_study(out: Path, name: str, result: Any, text: str,
                 plot: Callable[[], Any] | None) -> dict[str, Any]:
    """
    Write a study's ``<name>.json``, ``<name>.md`` and plot into ``out``; return the JSON object.

    The JSON is ``result.to_dict()``, the Markdown ``text``, the plot ``plot()`` (if given).
    """
    data = result.to_dict()
    write_json(out / f'{name}.json', data)
    (out / f'{name}.md').write_text(text, encoding='utf-8')
    if plot is not None:
        plot()
    progress(f'wrote {out / f"{name}.md"} ({result.total_seconds:.0f} s in all)')
    return data


def _options(args: argparse.Namespace) -> Options:
    pick = 1 if args.quick else 0
    return Options(
        seeds=args.seeds if args.seeds is not None else SEEDS[pick],
        lkh_runs=args.lkh_runs, ref_runs=args.ref_runs, ortools_seconds=args.ortools_seconds,
        embedding_dim=args.embedding_dim,
        precompute_repeats=(args.precompute_repeats if args.precompute_repeats is not None
                            else PRECOMPUTE_REPEATS[pick]),
        peers=not args.no_peers, plots=not args.no_plots, scaling=not args.no_scaling,
        quick=args.quick)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``tsp_mds_benchmark``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.render:
        try:
            if Path(args.render).name.startswith('fleet'):
                from .fleet import render_fleet
                render_fleet(Path(args.render), out)
            else:
                render(Path(args.render), out)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            parser.error(f'{args.render}: cannot render ({type(exc).__name__}: {exc})')
        return 0
    if args.list:
        for name, f, n in FULL_SUITE:
            print(f'{name:22s} {f:28s} {n if n else "file goals"}'
                  f'{"  (quick)" if name in QUICK_SUITE else ""}')
        return 0
    try:
        opts = _options(args)
    except ValueError as exc:
        parser.error(str(exc))
    if args.real_maps or args.scaling:
        try:
            readiness(args, opts, out)
        except SuiteError as exc:
            parser.error(str(exc))
        return 0
    names = [s.strip() for s in args.instances.split(',') if s.strip()]
    locations = MapLocations.default(args.maps_dir, args.ctu_dir)
    command = 'tsp_mds_benchmark ' + ' '.join(sys.argv[1:] if argv is None else argv)
    study = (fleet if args.fleet else large_n if args.large_n
             else ablation_init if args.ablation_init else None)
    if study is not None:
        try:
            study(args, opts, locations, out, command=command.strip())
        except (SuiteError, ValueError) as exc:
            parser.error(str(exc))
        return 0
    try:
        instances = build_suite(names, locations, quick=args.quick)
        if args.ablation:
            warm_up()
            out.mkdir(parents=True, exist_ok=True)
            ablation = run_ablation(instances, opts, locations)
            write_json(out / 'ablation.json', ablation.to_dict())
            (out / 'ablation.md').write_text(ablation_markdown(ablation), encoding='utf-8')
            progress(f'wrote {out / "ablation.md"}')
            return 0
        benchmark(instances, opts, locations, out, command=command.strip())
    except SuiteError as exc:
        parser.error(str(exc))
    return 0


if __name__ == '__main__':
    sys.exit(main())
