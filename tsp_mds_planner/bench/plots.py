"""Figures of the benchmark: seed-0 tours per instance and the scaling curves (matplotlib)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from ..params import REFINE_MODES
from ..planner import Tour, TourPlanner
from .report import fmt
from .results import InstanceResult, percent_above, Scaling

__all__ = ['TOUR_FIGURES', 'plot_scaling', 'plot_tours']

DPI = 110
#: Instances whose seed-0 tours are drawn (when they are in the run).
TOUR_FIGURES = ('potholes17', 'dense53', 'h2_168', 'rooms_doors_150', 'default_60')
#: Modes drawn side by side: the seed paper's method and the default.
TOUR_MODES = ('none', 'geodesic')
#: Precompute stages drawn on the scaling plot besides the total.
SCALING_STAGES = ('vertex_distances', 'MDS', 'visibility_graph')
#: Log axes cannot show 0 s: stage times are drawn at least at this value.
MIN_PLOTTED_SECONDS = 1e-4


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_tours(results: Sequence[InstanceResult], planners: dict[str, TourPlanner],
               tours: dict[str, dict[str, Tour]], names: Sequence[str], out: Path) -> list[str]:
    """PNG per named instance: the map and the seed-0 tours of refine=none and geodesic.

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
        for key in (*REFINE_MODES, 'lkh'):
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
