"""
Shared fixtures: small named maps, random maps with holes and the CTU maps (when present).

Also the ROS harness's (``ros``: a private context; discovery kept on this host).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from tsp_mds_planner import PolygonMap
from tsp_mds_planner.bench.suite import CTU_MAPS_ENV, default_ctu_dir
from tsp_mds_planner.tools.synthetic_maps import sample_goals

REPO = Path(__file__).resolve().parents[1]
#: What the linter tests check, as absolute paths (so the working directory does not matter):
#: never the repository root, which would walk .venv and colcon's build/install folders. The
#: interfaces package has no Python of its own (rosidl generates it at build time).
LINTED_PATHS = [str(REPO / name) for name in
                ('tsp_mds_planner', 'test', 'launch', 'examples', 'setup.py')]
#: Folders of the repository that hold no source to lint (virtualenv, colcon's output).
UNLINTED_DIRS = {'build', 'install', 'log'}
#: The CTU maps (yaml/ and original/) are shared data, not part of the repository.
CTU_DIR = default_ctu_dir(REPO)
CTU_SKIP_REASON = (f'CTU maps not found at {CTU_DIR} (shared data beside the repository; '
                   f'set {CTU_MAPS_ENV} to the folder with yaml/ and original/)')
#: Marks a test (or a parametrize case) that reads the CTU maps.
needs_ctu = pytest.mark.skipif(not CTU_DIR.is_dir(), reason=CTU_SKIP_REASON)

SQUARE = [[0, 0], [10, 0], [10, 10], [0, 10]]
# L-shaped corridor: the shortest path between the arms bends at the inner corner (4, 4).
L_CORRIDOR = [[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]]
# Two rooms joined by a door in the wall x = 5 (door between y = 4 and y = 6).
TWO_ROOMS_BOUNDARY = [[0, 0], [10, 0], [10, 10], [0, 10]]
TWO_ROOMS_WALLS = [[[4.9, 0], [5.1, 0], [5.1, 4], [4.9, 4]],
                   [[4.9, 6], [5.1, 6], [5.1, 10], [4.9, 10]]]


def pytest_configure(config):
    """Register the markers of the ament linter tests (test_flake8.py, test_pep257.py)."""
    for marker, text in (('linter', 'a code style check (ament linters)'),
                         ('flake8', 'the ament_flake8 check'),
                         ('pep257', 'the ament_pep257 docstring check')):
        config.addinivalue_line('markers', f'{marker}: {text}')


@pytest.fixture
def square_map() -> PolygonMap:
    """Return a 10 m square without obstacles."""
    return PolygonMap.from_rings(SQUARE)


@pytest.fixture
def l_corridor() -> PolygonMap:
    """Return an L-shaped corridor (concave boundary, one reflex corner)."""
    return PolygonMap.from_rings(L_CORRIDOR)


@pytest.fixture
def two_rooms() -> PolygonMap:
    """Two rooms with a door (walls touch the boundary: they are clipped and merged)."""
    return PolygonMap.from_rings(TWO_ROOMS_BOUNDARY, TWO_ROOMS_WALLS)


@pytest.fixture(autouse=True)
def _local_discovery(monkeypatch):
    """Keep DDS discovery on this host (read when a context is initialised)."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


@pytest.fixture
def ros():
    """Yield a private ROS context for one test (torn down afterwards; see ``ros_harness.Ros``)."""
    from ros_harness import Ros  # rclpy only for the tests that use it

    harness = Ros()
    yield harness
    harness.close()


@pytest.fixture(autouse=True)
def _private_precompute_cache(tmp_path_factory, monkeypatch):
    """Point the node's default cache_dir at a fresh tmp dir (never the user's cache)."""
    monkeypatch.setenv('TSP_MDS_PLANNER_CACHE_DIR', str(tmp_path_factory.mktemp('cache')))


def ctu_map(name: str) -> Path:
    """Path of a CTU map file (``'yaml/h2.yaml'``, ``'original/jf-h2.txt'``); skips if absent."""
    path = CTU_DIR / name
    if not path.is_file():
        pytest.skip(CTU_SKIP_REASON if not CTU_DIR.is_dir() else f'{path} not found')
    return path


def random_map(seed: int, *, holes: int = 6, concave: bool = True):
    """Return a random concave boundary with disjoint random holes: (boundary, obstacles)."""
    rng = np.random.default_rng(seed)
    if concave:
        k = 12
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(6, 10, k)
        boundary = np.column_stack([10 + rad * np.cos(ang), 10 + rad * np.sin(ang)])
    else:
        boundary = np.array(SQUARE, float) * 2
    region = Polygon(boundary)
    if not region.is_valid:
        region = shapely.make_valid(region)
    obstacles, taken = [], []
    tries = 0
    while len(obstacles) < holes and tries < 500:
        tries += 1
        c = rng.uniform(boundary.min(0), boundary.max(0))
        r = rng.uniform(0.5, 1.8)
        m = int(rng.integers(3, 8))
        a = np.sort(rng.uniform(0, 2 * np.pi, m))
        rr = r * rng.uniform(0.4, 1.0, m)
        ring = np.column_stack([c[0] + rr * np.cos(a), c[1] + rr * np.sin(a)])
        poly = Polygon(ring)
        if not poly.is_valid or poly.area < 0.05:
            continue
        if not region.buffer(-0.3).contains(poly):
            continue
        if any(poly.distance(t) < 0.3 for t in taken):
            continue
        taken.append(poly)
        obstacles.append(ring)
    return boundary, obstacles


def random_free_points(pmap: PolygonMap, n: int, seed: int) -> np.ndarray:
    """Return n uniform random points in the largest free-space component (``sample_goals``)."""
    return sample_goals(pmap.components[0], n, seed)


@pytest.fixture(scope='module')
def planner():
    """Return a precompute of a random map with holes (m = 8), shared by a test module's tests."""
    from tsp_mds_planner import MapParams, TourPlanner

    boundary, obstacles = random_map(11, holes=8)
    return TourPlanner.precompute(PolygonMap.from_rings(boundary, obstacles),
                                  MapParams(embedding_dim=8))
