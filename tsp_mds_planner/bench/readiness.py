"""Ready time and memory: the real-map table, precompute scaling to ~4 GB, the readiness targets.

Every figure here comes from a fresh process (:func:`~tsp_mds_planner.bench.probe.run_probe`),
one after the other, so peak memory is that of one map's precompute and no run competes with
another for the cores.

* :func:`run_real_maps`: each map_server map of a folder (default ``../shared/maps/real`` beside
  the source tree) with every robot radius: grid vertices before / after simplification,
  free-space vertices and components, ready time per stage (map read, grid conversion,
  inflation, precompute stages), peak RSS, then plan time and PDM against LKH-3 for seeded goal
  sets in the largest free-space component (all refine modes, SGD and SMACOF embeddings).
* :func:`run_precompute_scaling`: ``dense_grid(k)`` for growing ``k`` until the peak RSS passes
  the memory budget or a run is too slow; power laws fitted to time and memory give the vertex
  count at which the budget is reached.
* :func:`run_targets`: the h2 map, ``dense_grid(35)`` and a speckled 4000 x 4000 grid.
"""

from __future__ import annotations

from pathlib import Path
import time
from typing import Any, Callable, Sequence

import numpy as np

from .probe import run_probe
from .results import COMPARED_MODES
from .suite import _source_root

__all__ = [
    'DEFAULT_RADII', 'MEMORY_BUDGET_MB', 'REAL_GOALS', 'SCALING_SIZES', 'default_real_dir',
    'precompute_scaling_markdown', 'real_maps_markdown', 'run_precompute_scaling',
    'run_real_maps', 'run_targets', 'targets_markdown', 'warm_cache',
]

#: Robot radii (m) of the real-map table.
DEFAULT_RADII = (0.0, 0.2)
#: Goal counts of the real-map table.
REAL_GOALS = (50, 200)
#: dense_grid sizes k (4 k^2 + 4 vertices) of the memory-scaling curve.
SCALING_SIZES = (10, 20, 28, 35, 42, 50, 53, 56, 60, 63, 70)
#: Peak resident memory the largest accepted map may need (MiB).
MEMORY_BUDGET_MB = 4096.0
#: No larger map is run once one took longer than this (s): the rest is extrapolated.
SCALING_STOP_SECONDS = 200.0
#: Vertices the scaling figure extrapolates to.
SCALING_EXTRAPOLATE_VERTICES = 20000
#: Targets (s, MiB) of the ready time.
TARGET_REAL_SECONDS = 3.0
TARGET_H2_SECONDS = 1.0
TARGET_DENSE35_SECONDS = 60.0
TARGET_DENSE35_MB = 2048.0
TARGET_NOISY_SECONDS = 10.0
#: The noisy grid of the targets: side (cells), fraction of occupied cells, seed.
NOISY_SIZE = 4000
NOISY_SPECKLE = 0.02
NOISY_SEED = 0
#: A noisy-grid variant whose speckle (clusters of up to 20 cells of 0.0025 m^2) is dropped as
#: noise, so that the grid is converted rather than rejected.
NOISY_MIN_OBSTACLE_AREA = 0.05
DENSE_TARGET_K = 35
#: dense_grid size of the throw-away probe that fills numba's cache.
WARM_K = 2
H2_MAP = Path('yaml') / 'h2.yaml'

Progress = Callable[[str], None]


def default_real_dir(root: Path | None = None) -> Path:
    """``<root>/../shared/maps/real`` (root: the source tree holding this package)."""
    return Path(root or _source_root()) / '..' / 'shared' / 'maps' / 'real'


def _quiet(_: str) -> None:
    pass


def warm_cache() -> None:
    """Run one tiny probe so that numba has written its cache before any measured process."""
    run_probe({'kind': 'dense_grid', 'k': WARM_K})


def run_real_maps(real_dir: Path, radii: Sequence[float] = DEFAULT_RADII,
                  goals: Sequence[int] = REAL_GOALS, seeds: int = 3, lkh_runs: int = 1,
                  ref_runs: int = 5, compare: Sequence[str] = ('smacof',),
                  progress: Progress = _quiet) -> dict[str, Any]:
    """Measure every map_server YAML of ``real_dir`` with every radius (one process each).

    Raises
    ------
    FileNotFoundError
        If ``real_dir`` holds no YAML file.
    """
    paths = sorted(Path(real_dir).glob('*.yaml'))
    if not paths:
        raise FileNotFoundError(f'no map_server YAML files in {real_dir}')
    warm_cache()
    rows = []
    for path in paths:
        for radius in radii:
            job = {'kind': 'map_server', 'path': str(path), 'robot_radius': float(radius),
                   'goals': [int(n) for n in goals], 'seeds': int(seeds),
                   'lkh_runs': int(lkh_runs), 'ref_runs': int(ref_runs),
                   'compare': list(compare)}
            row = run_probe(job)
            row.update({'map': path.stem, 'robot_radius': float(radius)})
            rows.append(row)
            progress(f'real map {path.stem} r={radius:g}: {row["vertices"]} vertices, ready '
                     f'{row["ready_s"]:.2f} s, peak {row["precompute_rss_mb"]:.0f} MiB; '
                     + ', '.join(f'n={p["n"]} geodesic '
                                 f'{p["methods"]["sgd"]["geodesic"]["pdm"]:.2f} %'
                                 for p in row['plans']))
    return {'dir': str(real_dir), 'radii': list(radii), 'goals': list(goals), 'seeds': seeds,
            'lkh_runs': lkh_runs, 'ref_runs': ref_runs, 'rows': rows}


def _power_fit(x: Sequence[float], y: Sequence[float]) -> tuple[float, float] | None:
    """``(a, b)`` of ``y = a x^b`` fitted in log-log over the last three points (None: < 2)."""
    if len(x) < 2:
        return None
    lx, ly = np.log(np.asarray(x[-3:], float)), np.log(np.asarray(y[-3:], float))
    b, la = np.polyfit(lx, ly, 1)
    return float(np.exp(la)), float(b)


def run_precompute_scaling(sizes: Sequence[int] = SCALING_SIZES,
                           budget_mb: float = MEMORY_BUDGET_MB,
                           stop_seconds: float = SCALING_STOP_SECONDS,
                           progress: Progress = _quiet) -> dict[str, Any]:
    """Precompute ``dense_grid(k)`` in fresh processes until the budget or the time runs out.

    A size is not run when the previous one took more than ``stop_seconds`` or the power law
    of the memory predicts more than ``budget_mb``. The memory above the process baseline
    (interpreter and kernels) is fitted as ``a V^b`` over the largest runs to give the vertex
    count at which the peak reaches ``budget_mb``; time likewise up to
    :data:`SCALING_EXTRAPOLATE_VERTICES`.
    """
    warm_cache()
    rows: list[dict[str, Any]] = []
    skipped = []
    for k in sizes:
        vertices = 4 * k * k + 4
        if rows:
            fit = _power_fit([r['vertices'] for r in rows],
                             [r['precompute_rss_mb'] - r['baseline_rss_mb'] for r in rows])
            guess = (rows[-1]['baseline_rss_mb'] + fit[0] * vertices ** fit[1]
                     if fit else 0.0)
            if rows[-1]['seconds'] > stop_seconds or guess > budget_mb:
                skipped.append({'k': k, 'vertices': vertices,
                                'why': f'previous run {rows[-1]["seconds"]:.0f} s'
                                if rows[-1]['seconds'] > stop_seconds
                                else f'predicted peak {guess:.0f} MiB'})
                continue
        row = run_probe({'kind': 'dense_grid', 'k': int(k), 'max_map_vertices': 10 ** 6})
        rows.append(row)
        progress(f'precompute scaling k={k}: {row["vertices"]} vertices, '
                 f'{row["seconds"]:.1f} s, peak {row["precompute_rss_mb"]:.0f} MiB')
    v = [r['vertices'] for r in rows]
    mem = _power_fit(v, [r['precompute_rss_mb'] - r['baseline_rss_mb'] for r in rows])
    tim = _power_fit(v, [r['seconds'] for r in rows])
    out: dict[str, Any] = {'budget_mb': budget_mb, 'stop_seconds': stop_seconds, 'rows': rows,
                           'skipped': skipped}
    if mem and tim:
        base = float(np.median([r['baseline_rss_mb'] for r in rows]))
        v_budget = ((budget_mb - base) / mem[0]) ** (1.0 / mem[1])
        fits_measured = [r['vertices'] for r in rows if r['precompute_rss_mb'] <= budget_mb]
        out.update({
            'memory_fit': {'a': mem[0], 'b': mem[1], 'baseline_mb': base},
            'time_fit': {'a': tim[0], 'b': tim[1]},
            'vertices_at_budget': float(v_budget),
            'seconds_at_budget': float(tim[0] * v_budget ** tim[1]),
            'largest_measured_within_budget': max(fits_measured) if fits_measured else None,
            'extrapolated': [{'vertices': x, 'seconds': float(tim[0] * x ** tim[1]),
                              'rss_mb': float(base + mem[0] * x ** mem[1])}
                             for x in (10000, 15000, SCALING_EXTRAPOLATE_VERTICES)
                             if x > max(v)]})
    return out


def run_targets(ctu_dir: Path | None, scaling: dict[str, Any] | None = None,
                progress: Progress = _quiet) -> dict[str, Any]:
    """h2 (if the CTU maps are there), dense_grid(35) (from ``scaling`` if run), noisy grids."""
    out: dict[str, Any] = {}
    h2 = Path(ctu_dir) / H2_MAP if ctu_dir else None
    if h2 is not None and h2.is_file():
        out['h2'] = run_probe({'kind': 'map_file', 'path': str(h2)})
        progress(f'target h2: {out["h2"]["vertices"]} vertices, '
                 f'ready {out["h2"]["ready_s"]:.2f} s')
    dense = [r for r in (scaling or {}).get('rows', []) if r['k'] == DENSE_TARGET_K]
    out['dense_grid_35'] = dense[0] if dense else run_probe(
        {'kind': 'dense_grid', 'k': DENSE_TARGET_K, 'max_map_vertices': 10 ** 6})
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


def _f(x: float | None, digits: int = 2) -> str:
    return '–' if x is None else f'{x:.{digits}f}'


def _met(ok: bool) -> str:
    return 'met' if ok else '**NOT met**'


def real_maps_markdown(data: dict[str, Any]) -> list[str]:
    """The real-map tables: map and precompute per stage, then quality and plan time."""
    rows = data['rows']
    stages = list(rows[0]['stages'])
    lines = ['', '## Real maps (map_server)', '',
             'Each map and `robot_radius` in a fresh process (numba kernels loaded from their '
             'cache first). Grid vertices: the traced cell outline before / after '
             'simplification; free-space vertices after inflation (reflex in brackets). '
             'Ready = map read + grid conversion + inflation + precompute stages; peak RSS of '
             'the process after its precompute (baseline of the interpreter and kernels in '
             'brackets). Seconds.', '',
             '| map | grid | r | grid vertices | vertices (reflex) | components | '
             + ' | '.join(stages) + ' | ready | peak RSS MiB |',
             '|---|---|---:|---:|---:|---:|' + '---:|' * (len(stages) + 2)]
    for r in rows:
        lines.append(
            f'| {r["map"]} | {r["grid"][1]}x{r["grid"][0]} @ {r["resolution"]:g} m '
            f'| {r["robot_radius"]:g} | {r["raw_vertices"]} / {r["grid_vertices"]} '
            f'| {r["vertices"]} ({r["reflex"]}) | {r["components"]} | '
            + ' | '.join(_f(r['stages'][s], 3) for s in stages)
            + f' | {r["ready_s"]:.2f} | {r["precompute_rss_mb"]:.0f} '
              f'({r["baseline_rss_mb"]:.0f}) |')
    methods = list(rows[0]['plans'][0]['methods']) if rows[0]['plans'] else []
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
    if len(methods) > 1:
        lines += ['', '| map | r | ' + ' | '.join(f'stress {k}' for k in methods)
                  + ' | ' + ' | '.join(f'precompute {k}' for k in methods[1:]) + ' |',
                  '|---|---:|' + '---:|' * (2 * len(methods) - 1)]
        for r in rows:
            lines.append(f'| {r["map"]} | {r["robot_radius"]:g} | '
                         + ' | '.join(f'{r["stress"][k]:.4f}' for k in methods) + ' | '
                         + ' | '.join(f'{r["compare_precompute_s"][k]:.2f}'
                                      for k in methods[1:]) + ' |')
        for k in methods[1:]:
            d = {m: float(np.mean([p['methods'][methods[0]][m]['pdm']
                                   - p['methods'][k][m]['pdm']
                                   for r in rows for p in r['plans']])) for m in COMPARED_MODES}
            lines += ['', f'Mean PDM {methods[0]} − {k} (percentage points, negative: '
                      f'{methods[0]} better): ' + ', '.join(f'{m} {v:+.2f}'
                                                          for m, v in d.items()) + '.']
    worst = max(rows, key=lambda r: r['ready_s'])
    lines += ['', f'- Target: every real map ready ≤ {TARGET_REAL_SECONDS:g} s with r = '
              + ' and '.join(f'{x:g}' for x in data['radii']) + ': '
              + _met(all(r['ready_s'] <= TARGET_REAL_SECONDS for r in rows))
              + f' (slowest {worst["map"]} r={worst["robot_radius"]:g}: '
              f'{worst["ready_s"]:.2f} s).']
    return lines


def precompute_scaling_markdown(data: dict[str, Any]) -> list[str]:
    """The memory-scaling table and the vertex count at the budget."""
    rows = data['rows']
    stages = list(rows[0]['stages'])
    lines = ['', '## Precompute time and memory vs map vertices', '',
             '![precompute scaling](precompute_scaling.png)', '',
             'dense_grid(k), 4 k² + 4 vertices, each in a fresh process (seconds, peak RSS in '
             'MiB).', '',
             '| k | vertices | reflex | ' + ' | '.join(stages) + ' | total | peak RSS |',
             '|---:|---:|---:|' + '---:|' * (len(stages) + 2)]
    for r in rows:
        lines.append(f'| {r["k"]} | {r["vertices"]} | {r["reflex"]} | '
                     + ' | '.join(_f(r['stages'][s]) for s in stages)
                     + f' | {r["seconds"]:.1f} | {r["precompute_rss_mb"]:.0f} |')
    for e in data.get('extrapolated', []):
        lines.append(f'| (fit) | {e["vertices"]} | |' + ' |' * len(stages)
                     + f' ~{e["seconds"]:.0f} | ~{e["rss_mb"]:.0f} |')
    if 'memory_fit' in data:
        m, t = data['memory_fit'], data['time_fit']
        lines += ['', f'- Fits over the largest runs: peak RSS ≈ {m["baseline_mb"]:.0f} MiB + '
                  f'{m["a"]:.3g} V^{m["b"]:.2f} MiB; time ≈ {t["a"]:.3g} V^{t["b"]:.2f} s.',
                  f'- Peak RSS reaches {data["budget_mb"]:.0f} MiB at about '
                  f'{data["vertices_at_budget"]:.0f} vertices (precompute ≈ '
                  f'{data["seconds_at_budget"]:.0f} s); largest measured map within it: '
                  f'{data["largest_measured_within_budget"]} vertices.']
    for s in data.get('skipped', []):
        lines.append(f'- Not run: k={s["k"]} ({s["vertices"]} vertices): {s["why"]}.')
    return lines


def targets_markdown(data: dict[str, Any]) -> list[str]:
    """Target check lines of the ready time."""
    lines = ['', '## Ready-time targets', '']
    h2 = data.get('h2')
    if h2:
        lines.append(f'- h2 ({h2["vertices"]} vertices) ready ≤ {TARGET_H2_SECONDS:g} s: '
                     f'{_met(h2["ready_s"] <= TARGET_H2_SECONDS)} ({h2["ready_s"]:.2f} s, '
                     f'peak {h2["precompute_rss_mb"]:.0f} MiB).')
    d = data['dense_grid_35']
    dense_ok = d['seconds'] <= TARGET_DENSE35_SECONDS and \
        d['precompute_rss_mb'] <= TARGET_DENSE35_MB
    lines.append(f'- dense_grid(35) ({d["vertices"]} vertices) ≤ {TARGET_DENSE35_SECONDS:g} s '
                 f'and ≤ {TARGET_DENSE35_MB / 1024:g} GiB: '
                 f'{_met(dense_ok)}'
                 f' ({d["seconds"]:.1f} s, peak {d["precompute_rss_mb"]:.0f} MiB).')
    for n in data['noisy']:
        lines.append(f'- {n["size"]}x{n["size"]} grid, {100 * n["speckle"]:g} % speckle, '
                     f'min_obstacle_area {n["min_obstacle_area"]:g} m²: converted or rejected '
                     f'≤ {TARGET_NOISY_SECONDS:g} s: '
                     f'{_met(n["seconds"] <= TARGET_NOISY_SECONDS)}'
                     f' ({n["seconds"]:.2f} s, peak {n["peak_rss_mb"]:.0f} MiB) — '
                     f'{n["outcome"]}.')
    return lines
