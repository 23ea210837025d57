"""
Robot-radius inflation on map_server maps: components, vertices, precompute time.

Run as ``python -m tsp_mds_planner.bench.inflation MAP.yaml ... --radius 0.2 0.3``. For every
map (a map_server YAML with its image) and radius it converts the
grid with :func:`~tsp_mds_planner.io.occupancy_grid.grid_to_polygons` (defaults), builds the
inflated :class:`~tsp_mds_planner.PolygonMap` and, unless ``--no-precompute``, runs the
precompute. It prints one Markdown row per map and radius:

* free-space components and vertices (reflex vertices in brackets) after inflation;
* ``clear cells``: the largest 4-connected region of cells whose grid clearance is at least
  ``r + --margin`` (a lower bound from the Euclidean distance transform): how many of its cell
  centres fall outside the inflated free space and how many components they hit (1 means the
  region is one reachable piece, as it is in reality);
* the seconds of the inflation and of the precompute (one run, in-process).

The map is read with :func:`~tsp_mds_planner.io.map_server.load_occupancy_grid`, as
``tsp_mds_plan --map`` reads it.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import time

import numpy as np
from scipy import ndimage

from tsp_mds_planner import MapParams, TourPlanner
from tsp_mds_planner.io.map_server import load_occupancy_grid
from tsp_mds_planner.io.occupancy_grid import grid_to_polygons
from tsp_mds_planner.planner import build_map

# Goals are sampled this far (m) beyond the radius from every occupied or unknown cell.
DEFAULT_MARGIN = 0.15


def clear_cells(grid: np.ndarray, resolution: float, origin, clearance: float) -> np.ndarray:
    """Centres (world frame) of the largest 4-connected region of cells at least this clear."""
    edt = ndimage.distance_transform_edt(np.pad(grid == 0, 1))[1:-1, 1:-1]
    # The nearest occupied cell's square is at most half a diagonal closer than its centre.
    lower = edt * resolution - resolution / math.sqrt(2)
    labels, count = ndimage.label(lower >= clearance)
    if count == 0:
        return np.zeros((0, 2))
    rows, cols = np.nonzero(labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1)
    x0, y0, yaw = origin
    u, v = (cols + 0.5) * resolution, (rows + 0.5) * resolution
    c, s = math.cos(yaw), math.sin(yaw)
    return np.column_stack([x0 + c * u - s * v, y0 + s * u + c * v])


def measure(path: Path, radius: float, margin: float, precompute: bool) -> dict:
    """Figures of one map and radius (see the module docstring)."""
    loaded = load_occupancy_grid(path)
    grid, res, origin = loaded.cells, loaded.resolution, loaded.origin
    polygons = grid_to_polygons(grid, res, origin)
    params = MapParams(robot_radius=radius, max_map_vertices=10**6)
    t0 = time.perf_counter()
    pmap = build_map(polygons.boundary, polygons.obstacles, params)
    inflate = time.perf_counter() - t0
    cells = clear_cells(grid, res, origin, radius + margin)
    comp = pmap.component_of(cells)
    row = {'map': path.stem, 'radius': radius, 'grid_vertices': polygons.num_vertices,
           'components': len(pmap.components), 'vertices': pmap.num_vertices,
           'reflex': int(pmap.is_reflex.sum()), 'cells': len(cells),
           'excluded': int(np.sum(comp < 0)), 'hit': len(set(comp[comp >= 0].tolist())),
           'inflate_s': inflate, 'precompute_s': float('nan')}
    if precompute:
        t0 = time.perf_counter()
        TourPlanner.precompute(pmap, params)
        row['precompute_s'] = time.perf_counter() - t0
    return row


def main(argv=None) -> int:
    """Print the Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('maps', nargs='+', type=Path, help='map_server YAML files')
    parser.add_argument('--radius', nargs='+', type=float, default=[0.2, 0.3])
    parser.add_argument('--margin', type=float, default=DEFAULT_MARGIN,
                        help='clear cells: clearance at least radius + margin (m)')
    parser.add_argument('--no-precompute', action='store_true')
    args = parser.parse_args(argv)
    print('| map | r | grid vertices | components | vertices (reflex) | clear cells: '
          'excluded / components hit | inflation s | precompute s |')
    print('|---|---|---|---|---|---|---|---|')
    for path in args.maps:
        for radius in args.radius:
            m = measure(path, radius, args.margin, not args.no_precompute)
            print(f"| {m['map']} | {m['radius']:g} | {m['grid_vertices']} | {m['components']} "
                  f"| {m['vertices']} ({m['reflex']}) | {m['excluded']} of {m['cells']} / "
                  f"{m['hit']} | {m['inflate_s']:.2f} | {m['precompute_s']:.1f} |", flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
