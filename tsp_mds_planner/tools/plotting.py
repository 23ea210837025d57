"""PNG pictures of a map, its goals and a tour (matplotlib, an optional dependency)."""

from __future__ import annotations

import os

import numpy as np

from ..errors import PlannerInputError
from ..geometry.polygon_map import PolygonMap


def check_output_path(path: str | os.PathLike) -> str:
    """
    Check that a PNG can be written to ``path`` (exactly that name); return it as a str.

    The file is created if missing (and removed again), so a missing or read-only directory is
    reported before any work is done. Raises :class:`PlannerInputError` with the reason.
    """
    name = os.fspath(path)
    if os.path.isdir(name):
        raise PlannerInputError(f'{name}: is a directory; give a file name such as '
                                f'{os.path.join(name, "tour.png")}')
    folder = os.path.dirname(name) or '.'
    if not os.path.isdir(folder):
        raise PlannerInputError(f'{name}: no such directory {folder}')
    existed = os.path.exists(name)
    try:
        with open(name, 'ab'):
            pass
    except OSError as err:
        raise PlannerInputError(f'{name}: cannot write: {err.strerror or err}') from None
    if not existed:
        os.remove(name)
    return name


def plot_tour(path: str | os.PathLike, pmap: PolygonMap, goals: np.ndarray,
              tour_path: np.ndarray | None = None, order: np.ndarray | None = None, *,
              title: str = '') -> None:
    """
    Write a PNG of the free space (obstacles grey), the goals and the tour polyline.

    The file gets exactly the name given (no extension is appended). Raises ImportError with
    an install hint when matplotlib is missing and :class:`PlannerInputError` when the file
    cannot be written.
    """
    plt, fig, ax = _map_figure(pmap)
    if tour_path is not None and len(tour_path) > 1:
        ax.plot(tour_path[:, 0], tour_path[:, 1], '-', color='tab:blue', lw=1.2, zorder=2)
    goals = np.asarray(goals).reshape(-1, 2)
    ax.plot(goals[:, 0], goals[:, 1], 'o', color='tab:red', ms=3.5, zorder=3)
    ax.plot(goals[:1, 0], goals[:1, 1], 's', color='tab:green', ms=7, zorder=4)
    if order is not None and len(goals) <= 60:
        for rank, g in enumerate(order):
            ax.annotate(str(rank), goals[g], fontsize=6, xytext=(2, 2),
                        textcoords='offset points', zorder=5)
    _save(plt, fig, ax, path, title)


def plot_fleet(path: str | os.PathLike, pmap: PolygonMap, goals: np.ndarray,
               tour_paths: list[np.ndarray], *, title: str = '') -> None:
    """
    Write a PNG of the free space, the goals and every robot's tour in its own colour.

    Its start a square of that colour. Errors as :func:`plot_tour`.
    """
    plt, fig, ax = _map_figure(pmap)
    colours = plt.get_cmap('tab10' if len(tour_paths) <= 10 else 'tab20')
    goals = np.asarray(goals).reshape(-1, 2)
    ax.plot(goals[:, 0], goals[:, 1], 'o', color='0.15', ms=2.5, zorder=3)
    for r, line in enumerate(tour_paths):
        colour = colours(r % colours.N)
        if len(line) > 1:
            ax.plot(line[:, 0], line[:, 1], '-', color=colour, lw=1.3, zorder=2,
                    label=f'robot {r}')
        ax.plot(line[:1, 0], line[:1, 1], 's', color=colour, mec='black', ms=7, zorder=4)
    if 1 < len(tour_paths) <= 20:
        ax.legend(fontsize=6, loc='upper right')
    _save(plt, fig, ax, path, title)


def _map_figure(pmap: PolygonMap):
    """matplotlib, a figure and its axes with the free space drawn (obstacles grey)."""
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        from matplotlib.patches import PathPatch
        from matplotlib.path import Path as MplPath
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError(
            'plotting needs matplotlib: pip install "tsp_mds_planner[plot]"') from err

    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    bx0, by0 = pmap.input_boundary.min(axis=0)
    bx1, by1 = pmap.input_boundary.max(axis=0)
    ax.add_patch(plt.Rectangle((bx0, by0), bx1 - bx0, by1 - by0, color='0.55', zorder=0))
    for poly in pmap.components:
        verts, codes = [], []
        for ring in (poly.exterior, *poly.interiors):
            pts = np.asarray(ring.coords)
            verts.extend(pts)
            codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(pts) - 2)
                         + [MplPath.CLOSEPOLY])
        ax.add_patch(PathPatch(MplPath(verts, codes), facecolor='white', edgecolor='black',
                               lw=0.6, zorder=1))
    ax.set_aspect('equal')
    ax.set_xlim(bx0, bx1)
    ax.set_ylim(by0, by1)
    return plt, fig, ax


def _save(plt, fig, ax, path: str | os.PathLike, title: str) -> None:
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    try:
        fig.savefig(os.fspath(path), format='png')
    except OSError as err:
        raise PlannerInputError(f'{os.fspath(path)}: cannot write: {err.strerror or err}') \
            from None
    finally:
        plt.close(fig)
