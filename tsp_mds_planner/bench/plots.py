"""Figures of the benchmark: seed-0 tours per instance and the scaling curves (matplotlib)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from .report import fmt
from .results import (COMPARED_MODES, GoalScaling, InitAblationResult, InstanceResult,
                      percent_above, Scaling)
from ..planner import Tour, TourPlanner

__all__ = ['TOUR_FIGURES', 'plot_ablation_init', 'plot_goal_scaling', 'plot_precompute_memory',
           'plot_scaling', 'plot_tours']

DPI = 110
#: Instances whose seed-0 tours are drawn (when they are in the run).
TOUR_FIGURES = ('potholes17', 'dense53', 'h2_168', 'rooms_doors_150', 'default_60')
#: Modes drawn side by side: the seed paper's method and the default.
TOUR_MODES = ('none', 'geodesic')
#: Precompute stages drawn on the scaling plot besides the total.
SCALING_STAGES = ('vertex_distances', 'MDS', 'visibility_graph')
#: Plan stages drawn on the goal-scaling plot besides the total.
GOAL_STAGES = ('som', 'goal_distances', 'refinement')
#: Log axes cannot show 0 s: stage times are drawn at least at this value.
MIN_PLOTTED_SECONDS = 1e-4


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_tours(results: Sequence[InstanceResult], planners: dict[str, TourPlanner],
               tours: dict[str, dict[str, Tour]], names: Sequence[str], out: Path) -> list[str]:
    """
    PNG per named instance: the map and the seed-0 tours of refine=none and geodesic.

    ``planners`` maps map names to planners, ``tours`` instance names to mode -> tour. Returns
    the file names written into ``out``.
    """
    plt = _pyplot()
    files = []
    for r in results:
        if r.name not in names:
            continue
        planner = planners[r.map]
        fig, axes = plt.subplots(1, 2, figsize=(11, 5.5))
        for ax, mode in zip(axes, TOUR_MODES):
            tour = tours[r.name][mode]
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
            pd = percent_above(tour.length, r.reference.length)
            ax.set_title(f'{r.name}: refine={mode}, L = {tour.length:.1f} '
                         f'({pd:+.1f} % vs L_ref)', fontsize=9)
            ax.set_aspect('equal')
            ax.set_axis_off()
        fig.tight_layout()
        name = f'tour_{r.name}.png'
        fig.savefig(out / name, dpi=DPI)
        plt.close(fig)
        files.append(name)
    return files


def plot_scaling(scaling: Scaling, out: Path) -> str:
    """Log-log PNG ``scaling.png`` of both scaling curves with their fitted exponents."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    pre = scaling.precompute
    if pre:
        v = [r.vertices for r in pre.rows]
        axes[0].loglog(v, [r.seconds for r in pre.rows], 'o-', color='k',
                       label=f'total (exp {fmt(pre.exponent)})')
        for stage in SCALING_STAGES:
            axes[0].loglog(v, [max(r.timings[stage], MIN_PLOTTED_SECONDS) for r in pre.rows],
                           '.--', label=f'{stage} (exp {fmt(pre.stage_exponents[stage])})')
        for extra in scaling.ctu_maps:
            axes[0].loglog(extra.vertices, extra.seconds, 's', color='tab:red', ms=5)
            axes[0].annotate(extra.name, (extra.vertices, extra.seconds), fontsize=7)
        axes[0].set_xlabel('map vertices')
        axes[0].set_ylabel('precompute time [s]')
        axes[0].set_title('Precompute vs map size (dense_grid; CTU maps in red)', fontsize=9)
        axes[0].legend(fontsize=7)
        axes[0].grid(True, which='both', alpha=0.3)
    goals = scaling.goals
    if goals:
        for key in (*COMPARED_MODES, 'lkh'):
            pts = [(r.n, r.solvers[key].seconds) for r in goals.rows if key in r.solvers]
            label = 'LKH-3 peer (a)' if key == 'lkh' else f'refine={key}'
            axes[1].loglog([p[0] for p in pts], [p[1] for p in pts], 'o-',
                           label=f'{label} (exp {fmt(goals.exponents[key])})')
        axes[1].set_xlabel('goals')
        axes[1].set_ylabel('time per request [s]')
        axes[1].set_title(f'Plan time vs goals ({goals.map})', fontsize=9)
        axes[1].legend(fontsize=7)
        axes[1].grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'scaling.png', dpi=DPI)
    plt.close(fig)
    return 'scaling.png'


def plot_precompute_memory(data: dict, out: Path,
                           name: str = 'precompute_scaling.png') -> str:
    """
    Precompute time and peak RSS against map vertices, measured and fitted, as one PNG.

    ``data`` is :func:`~tsp_mds_planner.bench.readiness.run_precompute_scaling`'s result;
    returns the file name written into ``out``.
    """
    import numpy as np

    plt = _pyplot()
    rows = data['rows']
    v = np.array([r['vertices'] for r in rows], float)
    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax_t.loglog(v, [r['seconds'] for r in rows], 'o-', label='total')
    for stage in ('visibility_graph', 'shortest_paths', 'vertex_distances', 'MDS'):
        ax_t.loglog(v, [max(r['stages'].get(stage, 0.0), MIN_PLOTTED_SECONDS) for r in rows],
                    '.--', label=stage)
    ax_m.loglog(v, [r['precompute_rss_mb'] for r in rows], 'o-', label='peak RSS')
    if 'memory_fit' in data:
        top = max(float(v.max()), max((e['vertices'] for e in data.get('extrapolated', [])),
                                      default=0.0))
        xs = np.geomspace(v.min(), top, 50)
        t, m = data['time_fit'], data['memory_fit']
        ax_t.loglog(xs, t['a'] * xs ** t['b'], ':', color='grey',
                    label=f'fit V^{t["b"]:.2f}')
        ax_m.loglog(xs, m['baseline_mb'] + m['a'] * xs ** m['b'], ':', color='grey',
                    label=f'fit base + V^{m["b"]:.2f}')
        ax_m.axhline(data['budget_mb'], color='red', lw=0.8,
                     label=f'{data["budget_mb"]:.0f} MiB')
        ax_m.axvline(data['vertices_at_budget'], color='red', lw=0.8, ls='--',
                     label=f'{data["vertices_at_budget"]:.0f} vertices')
    ax_t.set(xlabel='map vertices', ylabel='seconds', title='precompute time (dense_grid)')
    ax_m.set(xlabel='map vertices', ylabel='MiB', title='peak RSS of the process')
    return _save_time_memory(plt, fig, (ax_t, ax_m), out, name)


def _save_time_memory(plt, fig, axes, out: Path, name: str) -> str:
    """Grid and legend on both panels of a time / memory figure; write it as ``out/name``."""
    for ax in axes:
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / name, dpi=DPI)
    plt.close(fig)
    return name


def plot_ablation_init(result: InitAblationResult, out: Path,
                       name: str = 'ablation_init.png') -> str:
    """
    PDM against wall time per start, one panel per map (rows) and goal count (columns).

    A last row of PDM against kicks per goal, averaged over the maps of each goal count.

    The markers are the kick budgets; PDM is drawn on a symmetric-log axis (it reaches 0 for
    the best start). Returns the file name written into ``out``.
    """
    plt = _pyplot()
    maps = list(dict.fromkeys(r.map for r in result.rows))
    sizes = sorted({r.n for r in result.rows})
    fig, axes = plt.subplots(len(maps) + 1, len(sizes), squeeze=False,
                             figsize=(3.2 * len(sizes) + 0.8, 2.6 * (len(maps) + 1) + 0.6))
    cells = {(r.map, r.n): r for r in result.rows}

    def pdm_axis(ax, top: float) -> None:
        ax.set_yscale('symlog', linthresh=0.1)
        ax.set_ylim(0.0, max(1.0, 1.5 * top))
        ax.tick_params(labelsize=7)
        ax.grid(True, which='both', alpha=0.3)

    for i, m in enumerate(maps):
        for j, n in enumerate(sizes):
            ax = axes[i][j]
            row = cells.get((m, n))
            if row is None:
                ax.set_axis_off()
                continue
            for start, c in row.starts.items():
                ax.plot(c.mean_seconds, c.pdm, 'o-', ms=3, lw=1, label=start)
            ax.set_xscale('log')
            pdm_axis(ax, max(max(c.pdm) for c in row.starts.values()))
            ax.set_title(f'{m}, n = {n} (matrix {row.matrix_seconds:.2f} s)', fontsize=8)
            if j == 0:
                ax.set_ylabel('PDM [%]', fontsize=8)
            ax.set_xlabel('wall time [s]', fontsize=7)
    means = result.means()
    # Budget 0 drawn at a third of a kick per goal: a log axis has no 0.
    x = [b if b > 0 else 1.0 / 3.0 for b in result.budgets]
    for j, n in enumerate(sizes):
        ax = axes[len(maps)][j]
        for start, pdm in means[n].items():
            ax.plot(x, pdm, 'o-', ms=3, lw=1, label=start)
        ax.set_xscale('log')
        ax.set_xticks(x, ['0' if b == 0 else f'{b}n' for b in result.budgets])
        ax.minorticks_off()
        pdm_axis(ax, max(max(v) for v in means[n].values()))
        ax.set_title(f'mean over the maps, n = {n}', fontsize=8)
        ax.set_xlabel('kicks', fontsize=8)
        if j == 0:
            ax.set_ylabel('PDM [%]', fontsize=8)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc='lower center', ncol=len(labels), fontsize=8)
    fig.suptitle('Initial tour + the same ILS: PDM vs wall time (markers: 0, n, 3n, 10n, 30n '
                 'kicks; goal matrix not included), last row PDM vs kicks', fontsize=9)
    fig.tight_layout(rect=(0, 0.03, 1, 0.98))
    fig.savefig(out / name, dpi=DPI)
    plt.close(fig)
    return name


def plot_goal_scaling(goals: GoalScaling, out: Path, solver: str = 'auto',
                      memory_budget_mb: float | None = None,
                      name: str = 'goal_scaling.png') -> str:
    """
    Log-log plan time (total and per stage) and process memory against the goal count.

    ``goals`` is a curve with memory figures (``--large-n``); the markers of the total say which
    refinement ran. Returns the file name written into ``out``.
    """
    plt = _pyplot()
    rows = goals.rows
    n = [r.n for r in rows]
    tours = [r.solvers[solver] for r in rows]
    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax_t.loglog(n, [t.seconds for t in tours], '-', color='k',
                label=f'plan (exp {fmt(goals.exponents.get(solver))})')
    for mode, marker in (('geodesic', 'o'), ('sparse', 's')):
        pts = [(x, t.seconds) for x, t in zip(n, tours) if t.refine == mode]
        if pts:
            ax_t.loglog(*zip(*pts), marker, color='k', ls='none', label=f'refine={mode}')
    for stage in GOAL_STAGES:
        ax_t.loglog(n, [max((t.timings or {}).get(stage, 0.0), MIN_PLOTTED_SECONDS)
                        for t in tours], '.--', label=stage)
    ax_m.loglog(n, [t.peak_rss_mb for t in tours], 'o-', label='peak RSS (whole process)')
    ax_m.loglog(n, [t.precompute_rss_mb for t in tours], '.--', label='RSS after precompute')
    if memory_budget_mb is not None:
        ax_m.axhline(memory_budget_mb, color='red', lw=0.8, label=f'{memory_budget_mb:.0f} MiB')
    ax_t.set(xlabel='goals', ylabel='seconds', title=f'plan time vs goals ({goals.map})')
    ax_m.set(xlabel='goals', ylabel='MiB', title=f'process memory vs goals ({goals.map})')
    return _save_time_memory(plt, fig, (ax_t, ax_m), out, name)
