"""
Ready time and memory: the real-map table, precompute scaling, plan time, the targets.

Every figure here comes from a fresh process (:func:`~tsp_mds_planner.bench.probe.run_probe`),
one after the other, so peak memory is that of one map's precompute and no run competes with
another for the cores.

* :func:`run_real_maps`: each map_server map of a folder (default ``../shared/maps/real`` beside
  the source tree), and ``ubremen`` upsampled x2 to 0.025 m, with every robot radius: grid
  vertices before / after simplification, free-space vertices and components, ready time per
  stage (map read, grid conversion, inflation, precompute stages), peak RSS against the memory
  estimate, the embedding's stress (over a fixed sample and over all pairs) against the
  full-stress SGD's, then plan time and PDM against LKH-3 for seeded goal sets in the largest
  free-space component (all refine modes, both embeddings).
* :func:`run_precompute_scaling`: ``dense_grid(k)`` (nearly every vertex reflex: the worst case
  of the reflex table) for growing ``k`` until the memory estimate passes the budget, on every
  core and (for the target sizes) on one; power laws fitted to time, memory and the embedding
  stage.
* :func:`run_plan_time`: 1000 goals on ``ubremen`` (r = 0), the planner's default mode, this
  source tree and optionally another one (``--baseline-src``), in the same run.
* :func:`run_targets`: the h2 map and a speckled 4000 x 4000 grid.
"""

from __future__ import annotations

import os
from pathlib import Path
import time
from typing import Any, Callable, Sequence

import numpy as np

from .machine import load_average
from .probe import run_probe
from .results import COMPARED_MODES
from .suite import _source_root

__all__ = [
    'DEFAULT_RADII', 'MEMORY_BUDGET_MB', 'REAL_GOALS', 'SCALING_SIZES', 'default_real_dir',
    'plan_time_markdown', 'precompute_scaling_markdown', 'real_maps_markdown',
    'run_plan_time', 'run_precompute_scaling', 'run_real_maps', 'run_targets',
    'targets_markdown', 'warm_cache',
]

#: Robot radii (m) of the real-map table.
DEFAULT_RADII = (0.0, 0.2)
#: Goal counts of the real-map table.
REAL_GOALS = (50, 200)
#: Maps of the real folder also measured upsampled (each cell k x k cells of 1/k its side).
REAL_UPSAMPLED = {'ubremen': 2}
#: The building-scale maps, with their own ready-time target.
BUILDING_MAPS = ('ubremen', 'intel_lab', 'ubremen_x2')
#: Embedding methods the real-map table compares with the default (today's full-stress SGD).
REAL_COMPARE = ('sgd',)
#: dense_grid sizes k (4 k^2 + 4 vertices) of the scaling curve, and those also run on one core.
SCALING_SIZES = (10, 20, 28, 35, 42, 50, 60, 70)
SINGLE_CORE_SIZES = (35, 50, 70)
#: Targets (seconds, MiB) of dense_grid(k): k = 35, 50 and 70 are 4904, 10004, 19604 vertices.
DENSE_TARGETS = {35: (8.0, 0.6 * 1024), 50: (30.0, 1.5 * 1024), 70: (120.0, 3.0 * 1024)}
#: The memory estimate (MiB) up to which the scaling curve runs.
MEMORY_BUDGET_MB = 4096.0
#: Ready-time targets (s): every real map, the building-scale ones.
TARGET_REAL_SECONDS = 3.0
TARGET_BUILDING_SECONDS = 5.0
TARGET_H2_SECONDS = 1.0
TARGET_NOISY_SECONDS = 10.0
#: The embedding's full stress may be at most this times the full-stress SGD's.
TARGET_STRESS_RATIO = 1.15
#: The embedding stage (vertex distances and MDS) must grow at most as V to this power.
TARGET_EMBEDDING_EXPONENT = 1.2
#: Plan-time comparison: goals, SOM seeds, the map and its goal seed.
PLAN_TIME_GOALS = 1000
PLAN_TIME_SEEDS = 3
PLAN_TIME_MAP = 'ubremen.yaml'
PLAN_TIME_GOAL_SEED = 1000 + PLAN_TIME_GOALS
#: Plan time may move by at most this fraction against the baseline.
TARGET_PLAN_TIME_CHANGE = 0.10
#: The noisy grid of the targets: side (cells), fraction of occupied cells, seed.
NOISY_SIZE = 4000
NOISY_SPECKLE = 0.02
NOISY_SEED = 0
#: A noisy-grid variant whose speckle (clusters of up to 20 cells of 0.0025 m^2) is dropped as
#: noise, so that the grid is converted rather than rejected.
NOISY_MIN_OBSTACLE_AREA = 0.05
#: dense_grid size of the throw-away probe that fills numba's cache.
WARM_K = 2
H2_MAP = Path('yaml') / 'h2.yaml'
#: Environment of a single-core probe.
SINGLE_CORE_ENV = {'NUMBA_NUM_THREADS': '1'}
#: The stages of the embedding (exact distances it is built from, and the embedding itself).
EMBEDDING_STAGES = ('vertex_distances', 'MDS')

Progress = Callable[[str], None]


def default_real_dir(root: Path | None = None) -> Path:
    """``<root>/../shared/maps/real`` (root: the source tree holding this package)."""
    return Path(root or _source_root()) / '..' / 'shared' / 'maps' / 'real'


def _quiet(_: str) -> None:
    pass


def warm_cache(env: dict[str, str] | None = None) -> None:
    """Run one tiny probe so that numba has written its cache before any measured process."""
    run_probe({'kind': 'dense_grid', 'k': WARM_K}, env=env)


def run_real_maps(real_dir: Path, radii: Sequence[float] = DEFAULT_RADII,
                  goals: Sequence[int] = REAL_GOALS, seeds: int = 3, lkh_runs: int = 1,
                  ref_runs: int = 5, compare: Sequence[str] = REAL_COMPARE,
                  progress: Progress = _quiet) -> dict[str, Any]:
    """
    Measure every map_server YAML of ``real_dir`` with every radius, one process each.

    :data:`REAL_UPSAMPLED` is measured too.

    Raises
    ------
    FileNotFoundError
        If ``real_dir`` holds no YAML file.

    """
    paths = sorted(Path(real_dir).glob('*.yaml'))
    if not paths:
        raise FileNotFoundError(f'no map_server YAML files in {real_dir}')
    maps = [(p.stem, p, 1) for p in paths]
    maps += [(f'{p.stem}_x{REAL_UPSAMPLED[p.stem]}', p, REAL_UPSAMPLED[p.stem])
             for p in paths if p.stem in REAL_UPSAMPLED]
    warm_cache()
    load = [load_average()]
    rows = []
    for name, path, factor in maps:
        for radius in radii:
            job = {'kind': 'map_server', 'path': str(path), 'upsample': factor,
                   'robot_radius': float(radius), 'goals': [int(n) for n in goals],
                   'seeds': int(seeds), 'lkh_runs': int(lkh_runs), 'ref_runs': int(ref_runs),
                   'compare': list(compare), 'full_stress': True}
            row = run_probe(job)
            row.update({'map': name, 'robot_radius': float(radius)})
            rows.append(row)
            progress(f'real map {name} r={radius:g}: {row["vertices"]} vertices, ready '
                     f'{row["ready_s"]:.2f} s, peak {row["precompute_rss_mb"]:.0f} MiB, stress '
                     + ', '.join(f'{k} {v:.4f}' for k, v in row['full_stress'].items()) + '; '
                     + ', '.join(f'n={p["n"]} geodesic {_first_geodesic_pdm(p):.2f} %'
                                 for p in row['plans']))
    load.append(load_average())
    return {'dir': _shown_path(real_dir), 'radii': list(radii), 'goals': list(goals),
            'seeds': seeds, 'lkh_runs': lkh_runs, 'ref_runs': ref_runs, 'rows': rows,
            'load_average': load}


def _shown_path(path: Path) -> str:
    """
    ``path`` relative to the source tree's parent folder when it lies there, else as given.

    Results must not record the machine's absolute paths.
    """
    try:
        return (Path('..') / Path(path).resolve().relative_to(
            _source_root().parent.resolve())).as_posix()
    except ValueError:
        return str(path)


def _load_text(data: dict[str, Any]) -> str:
    """Return the 1-minute load average before / after a section's runs, for its Markdown."""
    load = [x for x in data.get('load_average', []) if x is not None]
    if not load:
        return ''
    return (f' 1-minute load average before / after: {load[0]:.1f} / {load[-1]:.1f} on '
            f'{os.cpu_count()} cores (times of a loaded machine are inflated).')


def _first_geodesic_pdm(plan: dict[str, Any]) -> float:
    """Return the geodesic PDM of a plan row's first method."""
    return next(iter(plan['methods'].values()))['geodesic']['pdm']


def _power_fit(x: Sequence[float], y: Sequence[float],
               last: int = 3) -> tuple[float, float] | None:
    """
    Return ``(a, b)`` of ``y = a x^b`` fitted in log-log to the last ``last`` points.

    None with fewer than 2 points.
    """
    if len(x) < 2:
        return None
    lx, ly = np.log(np.asarray(x[-last:], float)), np.log(np.asarray(y[-last:], float))
    b, la = np.polyfit(lx, ly, 1)
    return float(np.exp(la)), float(b)


def run_precompute_scaling(sizes: Sequence[int] = SCALING_SIZES,
                           single_core: Sequence[int] = SINGLE_CORE_SIZES,
                           budget_mb: float = MEMORY_BUDGET_MB,
                           progress: Progress = _quiet) -> dict[str, Any]:
    """
    Precompute ``dense_grid(k)`` in fresh processes while the memory estimate fits ``budget_mb``.

    The sizes of ``single_core`` once more with one thread.

    Power laws are fitted over the three largest runs to the time, to the memory above the
    process baseline and to the embedding stage (:data:`EMBEDDING_STAGES`).
    """
    from ..precompute_memory import FIXED, PER_VERTEX, PER_VERTEX_PIVOT, TABLE_BYTES_PER_PAIR
    from ..params import MapParams

    warm_cache()
    warm_cache(SINGLE_CORE_ENV)
    load = [load_average()]
    rows: list[dict[str, Any]] = []
    skipped = []
    per_vertex = PER_VERTEX + PER_VERTEX_PIVOT * MapParams().mds_pivots
    for k in sizes:
        vertices = 4 * k * k + 4
        # dense_grid's vertices are all reflex but the boundary's four.
        estimate = (TABLE_BYTES_PER_PAIR * (vertices - 4) ** 2 + per_vertex * vertices
                    + FIXED) / 2**20
        if estimate > budget_mb:
            skipped.append({'k': k, 'vertices': vertices,
                            'why': f'estimated {estimate:.0f} MiB'})
            continue
        row = run_probe({'kind': 'dense_grid', 'k': int(k), 'max_map_vertices': 10 ** 6})
        if k in single_core:
            one = run_probe({'kind': 'dense_grid', 'k': int(k), 'max_map_vertices': 10 ** 6},
                            env=SINGLE_CORE_ENV)
            row['single_core'] = {'seconds': one['seconds'], 'stages': one['stages'],
                                  'precompute_rss_mb': one['precompute_rss_mb']}
        rows.append(row)
        progress(f'precompute scaling k={k}: {row["vertices"]} vertices, '
                 f'{row["seconds"]:.1f} s'
                 + (f' ({row["single_core"]["seconds"]:.1f} s on one core)'
                    if 'single_core' in row else '')
                 + f', peak {row["precompute_rss_mb"]:.0f} MiB '
                 f'(estimate {row["estimate_mb"]:.0f} + baseline {row["baseline_rss_mb"]:.0f})')
    v = [r['vertices'] for r in rows]
    load.append(load_average())
    out: dict[str, Any] = {'budget_mb': budget_mb, 'rows': rows, 'skipped': skipped,
                           'load_average': load}
    mem = _power_fit(v, [r['precompute_rss_mb'] - r['baseline_rss_mb'] for r in rows])
    tim = _power_fit(v, [r['seconds'] for r in rows])
    emb = _power_fit(v, [sum(r['stages'][s] for s in EMBEDDING_STAGES) for r in rows])
    if mem and tim and emb:
        base = float(np.median([r['baseline_rss_mb'] for r in rows]))
        out.update({'memory_fit': {'a': mem[0], 'b': mem[1], 'baseline_mb': base},
                    'time_fit': {'a': tim[0], 'b': tim[1]},
                    'embedding_fit': {'a': emb[0], 'b': emb[1]},
                    'vertices_at_budget': float(((budget_mb - base) / mem[0]) ** (1 / mem[1]))})
    return out


def run_plan_time(real_dir: Path, baseline_src: Path | None = None,
                  progress: Progress = _quiet) -> dict[str, Any] | None:
    """
    Plan time of :data:`PLAN_TIME_GOALS` goals on ``ubremen``; None if the map is missing.

    r = 0, the default mode, :data:`PLAN_TIME_SEEDS` seeds, each in a fresh process, with this
    source tree and, if given, the one at ``baseline_src``, alternating.
    """
    path = Path(real_dir) / PLAN_TIME_MAP
    if not path.is_file():
        return None
    trees = {'this': None}
    if baseline_src is not None:
        trees['baseline'] = {'PYTHONPATH': str(Path(baseline_src).resolve())}
        warm_cache(trees['baseline'])
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in trees}
    for seed in range(PLAN_TIME_SEEDS):
        for name, env in trees.items():
            row = run_probe({'kind': 'plan', 'path': str(path), 'n': PLAN_TIME_GOALS,
                             'goal_seed': PLAN_TIME_GOAL_SEED, 'refine': 'auto', 'seed': seed},
                            env=env)
            runs[name].append(row)
            progress(f'plan time {name} seed {seed}: {row["plan_s"]:.3f} s '
                     f'(precompute {row["precompute_s"]:.1f} s, length {row["length"]:.2f})')
    return {'map': PLAN_TIME_MAP, 'goals': PLAN_TIME_GOALS, 'seeds': PLAN_TIME_SEEDS,
            'baseline_src': None if baseline_src is None else str(baseline_src),
            'runs': runs,
            'median_plan_s': {k: float(np.median([r['plan_s'] for r in v]))
                              for k, v in runs.items()},
            'mean_length': {k: float(np.mean([r['length'] for r in v]))
                            for k, v in runs.items()}}


def run_targets(ctu_dir: Path | None, progress: Progress = _quiet) -> dict[str, Any]:
    """h2 (if the CTU maps are there) and the noisy grids."""
    out: dict[str, Any] = {}
    h2 = Path(ctu_dir) / H2_MAP if ctu_dir else None
    if h2 is not None and h2.is_file():
        out['h2'] = run_probe({'kind': 'map_file', 'path': str(h2)})
        progress(f'target h2: {out["h2"]["vertices"]} vertices, '
                 f'ready {out["h2"]["ready_s"]:.2f} s')
    out['noisy'] = []
    for area in (0.0, NOISY_MIN_OBSTACLE_AREA):
        t0 = time.perf_counter()
        row = run_probe({'kind': 'noisy_grid', 'size': NOISY_SIZE, 'speckle': NOISY_SPECKLE,
                         'seed': NOISY_SEED, 'min_obstacle_area': area})
        row['process_s'] = time.perf_counter() - t0
        out['noisy'].append(row)
        progress(f'target noisy grid (min_obstacle_area {area:g}): {row["seconds"]:.2f} s, '
                 f'{row["outcome"][:60]}')
    return out


# ------------------------------------------------------------------------------- markdown
def _f(x: float | None, digits: int = 2) -> str:
    return '–' if x is None else f'{x:.{digits}f}'


def _met(ok: bool) -> str:
    return 'met' if ok else '**NOT met**'


def _ready_target(row: dict[str, Any]) -> float:
    return TARGET_BUILDING_SECONDS if row['map'] in BUILDING_MAPS else TARGET_REAL_SECONDS


def real_maps_markdown(data: dict[str, Any]) -> list[str]:
    """Return the real-map tables: map and precompute per stage, stress, quality and plan time."""
    rows = data['rows']
    stages = list(rows[0]['stages'])
    lines = ['', '## Real maps (map_server)', '',
             'Each map and `robot_radius` in a fresh process (numba kernels loaded from their '
             'cache first); `ubremen_x2` is ubremen with every cell split into 2 x 2 cells '
             '(0.025 m). Grid vertices: the traced cell outline before / after '
             'simplification; free-space vertices after inflation (reflex in brackets). '
             'Ready = map read + grid conversion + inflation + precompute stages; peak RSS of '
             'the process after its precompute (baseline of the interpreter and kernels in '
             'brackets) against the memory estimate (above the baseline). Seconds.'
             + _load_text(data), '',
             '| map | grid | r | grid vertices | vertices (reflex) | components | '
             + ' | '.join(stages) + ' | ready | peak RSS MiB | estimate MiB |',
             '|---|---|---:|---:|---:|---:|' + '---:|' * (len(stages) + 3)]
    for r in rows:
        lines.append(
            f'| {r["map"]} | {r["grid"][1]}x{r["grid"][0]} @ {r["resolution"]:g} m '
            f'| {r["robot_radius"]:g} | {r["raw_vertices"]} / {r["grid_vertices"]} '
            f'| {r["vertices"]} ({r["reflex"]}) | {r["components"]} | '
            + ' | '.join(_f(r['stages'][s], 3) for s in stages)
            + f' | {r["ready_s"]:.2f} | {r["precompute_rss_mb"]:.0f} '
              f'({r["baseline_rss_mb"]:.0f}) | {r["estimate_mb"]:.0f} |')
    methods = list(rows[0]['stress'])
    lines += ['', 'Normalized stress of the embedding: over the fixed sample of vertex pairs '
              'that diagnostics report, and over all pairs (computed in blocks of rows); '
              f'{methods[0]} against the full-stress SGD ({", ".join(methods[1:])}); the '
              'precompute time of the comparison method.', '',
              '| map | r | ' + ' | '.join(f'{k} sampled | {k} all pairs' for k in methods)
              + ' | ratio | ' + ' | '.join(f'{k} precompute s' for k in methods[1:]) + ' |',
              '|---|---:|' + '---:|' * (2 * len(methods) + len(methods))]
    ratios = []
    for r in rows:
        full = r['full_stress']
        ratio = full[methods[0]] / full[methods[1]] if len(methods) > 1 and full[methods[1]] \
            else float('nan')
        ratios.append(ratio)
        lines.append(f'| {r["map"]} | {r["robot_radius"]:g} | '
                     + ' | '.join(f'{r["stress"][k]:.4f} | {full[k]:.4f}' for k in methods)
                     + f' | {ratio:.3f} | '
                     + ' | '.join(f'{r["compare_precompute_s"][k]:.2f}' for k in methods[1:])
                     + ' |')
    lines += ['', f'Goals uniform in the largest free-space component (seed 1000 + n, '
              f'clearance 0.05 m). PDM over {data["seeds"]} SOM seeds against L_ref = best of '
              f'LKH-3 ({data["ref_runs"]} runs) on the exact geodesic goal matrix and every tour '
              f'seen; LKH-3 column: peer (a), {data["lkh_runs"]} run, time including its goal '
              f'matrix and path. Plan time T = mean per request (s).', '',
              '| map | r | n | ' + ' | '.join(f'{m} PDM / T' for m in COMPARED_MODES)
              + ' | LKH-3 PD / T | '
              + ' | '.join(f'{m} PDM {k}' for k in methods[1:] for m in COMPARED_MODES)
              + ' |',
              '|---|---:|---:|' + '---:|' * (len(COMPARED_MODES) * len(methods) + 1)]
    for r in rows:
        for p in r['plans']:
            base = p['methods'][methods[0]]
            lines.append(
                f'| {r["map"]} | {r["robot_radius"]:g} | {p["n"]} | '
                + ' | '.join(f'{base[m]["pdm"]:.2f} / {base[m]["plan_s"]:.3f}'
                             for m in COMPARED_MODES)
                + f' | {p["lkh"]["pd"]:.2f} / {p["lkh"]["seconds"]:.2f} | '
                + ' | '.join(f'{p["methods"][k][m]["pdm"]:.2f}' for k in methods[1:]
                             for m in COMPARED_MODES) + ' |')
    for k in methods[1:]:
        means = {m: (float(np.mean([p['methods'][methods[0]][m]['pdm'] for r in rows
                                    for p in r['plans']])),
                     float(np.mean([p['methods'][k][m]['pdm'] for r in rows
                                    for p in r['plans']]))) for m in COMPARED_MODES}
        lines += ['', f'Mean PDM, {methods[0]} / {k}: ' + ', '.join(
            f'{m} {a:.2f} / {b:.2f} % ({a - b:+.2f} points)' for m, (a, b) in means.items())
            + '.']
    worst = max(rows, key=lambda r: r['ready_s'] / _ready_target(r))
    lines += ['', f'- Target: every real map ready ≤ {TARGET_REAL_SECONDS:g} s, '
              f'{", ".join(BUILDING_MAPS)} ≤ {TARGET_BUILDING_SECONDS:g} s, with r = '
              + ' and '.join(f'{x:g}' for x in data['radii']) + ': '
              + _met(all(r['ready_s'] <= _ready_target(r) for r in rows))
              + f' (closest to its target: {worst["map"]} r={worst["robot_radius"]:g}, '
              f'{worst["ready_s"]:.2f} s).']
    if len(methods) > 1:
        lines.append(f'- Target: stress over all pairs ≤ {TARGET_STRESS_RATIO:g} x the '
                     f"full-stress SGD's on every map: "
                     f'{_met(all(x <= TARGET_STRESS_RATIO for x in ratios))} (largest ratio '
                     f'{max(ratios):.3f}).')
    return lines


def precompute_scaling_markdown(data: dict[str, Any]) -> list[str]:
    """Return the scaling table (both core counts), the fitted exponents and the dense targets."""
    rows = data['rows']
    stages = list(rows[0]['stages'])
    lines = ['', '## Precompute time and memory vs map vertices', '',
             '![precompute scaling](precompute_scaling.png)', '',
             'dense_grid(k), 4 k² + 4 vertices, all but four of them reflex (the worst case '
             'of the reflex table), each in a fresh process: seconds per stage on every core, '
             'the total on one core (`NUMBA_NUM_THREADS=1`) where run, peak RSS (MiB) and the '
             'memory estimate (MiB above the process baseline).' + _load_text(data), '',
             '| k | vertices | graph edges | ' + ' | '.join(stages)
             + ' | total | one core | peak RSS | estimate + baseline |',
             '|---:|---:|---:|' + '---:|' * (len(stages) + 4)]
    for r in rows:
        one = r.get('single_core')
        estimate = r.get('estimate_mb')  # not in results of earlier versions
        lines.append(f'| {r["k"]} | {r["vertices"]} | {r.get("graph_edges", "–")} | '
                     + ' | '.join(_f(r['stages'].get(s)) for s in stages)
                     + f' | {r["seconds"]:.1f} | {_f(one and one["seconds"], 1)} | '
                     f'{r["precompute_rss_mb"]:.0f} | '
                     f'{_f(estimate and estimate + r["baseline_rss_mb"], 0)} |')
    if 'embedding_fit' in data:
        m, t, e = data['memory_fit'], data['time_fit'], data['embedding_fit']
        lines += ['', f'- Fits over the three largest runs: time ≈ {t["a"]:.3g} V^{t["b"]:.2f} '
                  f's; peak RSS ≈ {m["baseline_mb"]:.0f} MiB + {m["a"]:.3g} V^{m["b"]:.2f} MiB; '
                  f'embedding stage (vertex distances + MDS) ≈ {e["a"]:.3g} V^{e["b"]:.2f} s: '
                  f'≤ V^{TARGET_EMBEDDING_EXPONENT:g} '
                  f'{_met(e["b"] <= TARGET_EMBEDDING_EXPONENT)}.',
                  f'- Peak RSS would reach {data["budget_mb"]:.0f} MiB at about '
                  f'{data["vertices_at_budget"]:.0f} vertices by the fit.']
    for k, (seconds, mb) in DENSE_TARGETS.items():
        row = next((r for r in rows if r['k'] == k), None)
        if row is None:
            lines.append(f'- dense_grid({k}): not run.')
            continue
        ok = row['seconds'] <= seconds and row['precompute_rss_mb'] <= mb
        lines.append(f'- Target dense_grid({k}) ({row["vertices"]} vertices) ≤ {seconds:g} s '
                     f'and ≤ {mb / 1024:g} GiB: {_met(ok)} ({row["seconds"]:.1f} s, '
                     f'peak {row["precompute_rss_mb"]:.0f} MiB).')
    for s in data.get('skipped', []):
        lines.append(f'- Not run: k={s["k"]} ({s["vertices"]} vertices): {s["why"]}.')
    return lines


def plan_time_markdown(data: dict[str, Any] | None) -> list[str]:
    """Return the plan-time comparison, against the baseline where one was measured."""
    if not data:
        return []
    lines = ['', '## Plan time on a ready map', '',
             f'{data["goals"]} goals on {data["map"]} (r = 0, `refine: auto`, goal seed '
             f'{PLAN_TIME_GOAL_SEED}), SOM seeds 0..{data["seeds"] - 1}, each plan in a fresh '
             f'process after its precompute; the median plan time.', '',
             '| source | median plan s | mean length m |', '|---|---:|---:|']
    for name, seconds in data['median_plan_s'].items():
        label = name if name == 'this' else f'{name} ({data["baseline_src"]})'
        lines.append(f'| {label} | {seconds:.3f} | {data["mean_length"][name]:.2f} |')
    if 'baseline' in data['median_plan_s']:
        change = data['median_plan_s']['this'] / data['median_plan_s']['baseline'] - 1
        lines += ['', f'- Target: within {100 * TARGET_PLAN_TIME_CHANGE:g} % of the baseline: '
                  f'{_met(abs(change) <= TARGET_PLAN_TIME_CHANGE)} ({100 * change:+.1f} %).']
    return lines


def targets_markdown(data: dict[str, Any]) -> list[str]:
    """Target check lines of the ready time of h2 and the noisy grids."""
    lines = ['', '## Ready-time targets', '']
    h2 = data.get('h2')
    if h2:
        lines.append(f'- h2 ({h2["vertices"]} vertices) ready ≤ {TARGET_H2_SECONDS:g} s: '
                     f'{_met(h2["ready_s"] <= TARGET_H2_SECONDS)} ({h2["ready_s"]:.2f} s, '
                     f'peak {h2["precompute_rss_mb"]:.0f} MiB).')
    for n in data['noisy']:
        lines.append(f'- {n["size"]}x{n["size"]} grid, {100 * n["speckle"]:g} % speckle, '
                     f'min_obstacle_area {n["min_obstacle_area"]:g} m²: converted or rejected '
                     f'≤ {TARGET_NOISY_SECONDS:g} s: '
                     f'{_met(n["seconds"] <= TARGET_NOISY_SECONDS)}'
                     f' ({n["seconds"]:.2f} s, peak {n["peak_rss_mb"]:.0f} MiB) — '
                     f'{n["outcome"]}.')
    return lines
