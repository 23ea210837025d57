"""
The whole precompute never crashes on a map: it is ready, or it is refused as invalid.

Random occupancy grids (:func:`~tsp_mds_planner.tools.synthetic_maps.soak_grid`: speckle, thin
and diagonal walls, rays leaking into unknown space, cells touching at corners) go through the
grid conversion, the inflation at r = 0, 0.1, 0.2 and 0.3, and every precompute stage. A map
is either ready (finite embedding, goals planned into a valid tour along a collision-free path)
or refused with one of the messages a map can deserve. The cases a longer soak (and
``ubremen.yaml``) found are kept as fixed tests.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from tsp_mds_planner import InvalidMapError, MapParams, SolverParams, TourPlanner
from tsp_mds_planner.io.occupancy_grid import grid_to_polygons
from tsp_mds_planner.planner import build_map
from tsp_mds_planner.tools.synthetic_maps import soak_grid

REAL = Path(__file__).resolve().parents[1] / '..' / 'shared' / 'maps' / 'real'
RADII = (0.0, 0.1, 0.2, 0.3)
RESOLUTION = 0.05
#: Few epochs: the soak is about crashes, not the embedding's quality.
SOAK_PARAMS = {'mds_max_iter': 20}
#: Refusals a random grid can deserve (its free space closes, or it has none).
EXPECTED_REFUSALS = ('free space is empty after inflating by robot_radius',
                     'no free cells')


def precompute_case(grid: np.ndarray, radius: float, **params) -> str:
    """
    Run the whole precompute of a grid; 'ready' after checking the result, or the refusal message.

    Any other exception propagates.
    """
    map_params = MapParams(robot_radius=radius, **{**SOAK_PARAMS, **params})
    try:
        conv = grid_to_polygons(grid, RESOLUTION, (0.0, 0.0, 0.0))
        pmap = build_map(conv.boundary, conv.obstacles, map_params)
        planner = TourPlanner.precompute(pmap, map_params)
    except InvalidMapError as err:
        return str(err)
    assert np.all(np.isfinite(planner.vertex_coords))
    assert all(np.isfinite(e.stress) for e in planner.embeddings)
    # Goals at centroids of CDT triangles of the largest component (always free, however thin
    # the component: rejection sampling could find none), spread over it.
    tri = planner.triangulation
    inside = np.flatnonzero(tri.vertex_component[tri.triangles[:, 0]] == 0)
    pick = inside[np.linspace(0, len(inside) - 1, min(6, len(inside))).astype(int)]
    goals = tri.vertices[tri.triangles[pick]].mean(axis=1)
    tour = planner.plan(goals, SolverParams(refine='geodesic'))
    assert sorted(tour.order.tolist()) == list(range(len(goals)))
    free = planner.map.free_space.buffer(1e-6)
    path = np.asarray(tour.path)
    walked = LineString(path) if len(path) > 1 else shapely.points(path[0])
    assert shapely.covers(free, walked), 'the tour leaves the free space'
    return 'ready'


def run_soak(seeds, size: int, radii=RADII) -> dict[str, int]:
    """Outcome counts of soak grids ``seeds`` of side ``size`` at every radius."""
    counts: dict[str, int] = {}
    for seed in seeds:
        grid = soak_grid(seed, size)
        for radius in radii:
            outcome = precompute_case(grid, radius)
            if outcome != 'ready':
                assert any(m in outcome for m in EXPECTED_REFUSALS), (seed, radius, outcome)
                outcome = 'refused'
            counts[outcome] = counts.get(outcome, 0) + 1
    return counts


def test_random_grids_are_ready_or_refused():
    """
    40 seeded soak grids at r = 0, 0.1, 0.2, 0.3.

    Each map is ready or refused for its free space, never an exception from inside the precompute.
    """
    counts = run_soak(range(40), size=64)
    assert counts.get('ready', 0) > 100, counts


@pytest.mark.parametrize('seed, radius', [(4, 0.1), (16, 0.3), (26, 0.2), (54, 0.2)])
def test_inflated_components_touching_at_a_corner(seed, radius):
    """
    Soak grids whose inflated free space had components (or rings) touching at a point.

    The metric found no path from the shared point, and the embedding raised ValueError on infinite
    distances. Their rings are now pulled apart and the map is ready.
    """
    assert precompute_case(soak_grid(seed, 80), radius) == 'ready'


def test_ubremen_at_radius_0_2_is_ready():
    """
    ``ubremen.yaml`` at r = 0.2 (the traceback of issue 16).

    ready, every component embedded with finite coordinates.
    """
    path = REAL / 'ubremen.yaml'
    if not path.is_file():
        pytest.skip(f'the shared real maps are not here ({REAL.resolve()} is absent)')
    from tsp_mds_planner.io.map_server import load_occupancy_grid

    grid = load_occupancy_grid(path)
    assert grid.resolution == RESOLUTION
    assert precompute_case(grid.cells, 0.2, mds_max_iter=300) == 'ready'
