"""Robot-radius inflation: conservative (nothing closer than r) and tight (within MAX_EXCESS r)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
import shapely
from shapely.geometry import MultiPolygon, Polygon

from tsp_mds_planner import PolygonMap, PrecomputeCancelled
from tsp_mds_planner.geometry.inflation import erode_free_space, MAX_EXCESS
from tsp_mds_planner.io.occupancy_grid import grid_to_polygons

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO / '..' / 'shared'
# The tightness the inflation promises, relative to the radius.
DELTA = 0.1
# Rounding allowance of the conservativeness checks, relative to the radius.
EPS = 1e-7


def _star(rng, centre, r_min, r_max, k):
    """Return a random star-shaped ring: sharp spikes and notches of all angles."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    rad = rng.uniform(r_min, r_max, k)
    return np.column_stack([centre[0] + rad * np.cos(ang), centre[1] + rad * np.sin(ang)])


def _random_rings(seed):
    """Return a concave boundary and overlapping obstacles (some crossing the boundary)."""
    rng = np.random.default_rng(seed)
    boundary = _star(rng, (5, 5), 3.5, 5, 14)
    obstacles = [_star(rng, rng.uniform(0.5, 9.5, 2), 0.1, 1.2, int(rng.integers(3, 9)))
                 for _ in range(int(rng.integers(2, 9)))]
    obstacles = [o for o in obstacles if Polygon(o).is_valid]
    return boundary, obstacles


def _geometry(pmap):
    return MultiPolygon(list(pmap.components)) if len(pmap.components) > 1 else pmap.components[0]


def _assert_conservative(inflated, free, r):
    """No vertex or edge of the inflated free space is closer than r to the obstacles."""
    assert inflated.difference(free).area <= EPS * r * free.length
    vertices = shapely.points(shapely.get_coordinates(inflated))
    assert shapely.distance(free.boundary, vertices).min() >= r * (1 - EPS)
    assert shapely.distance(free.boundary, inflated.boundary) >= r * (1 - EPS)


def _probe_points(free, r, rng):
    """Random free points plus points at (1 + DELTA) r from every vertex and edge."""
    rings = [np.asarray(ring.coords) for p in getattr(free, 'geoms', [free])
             for ring in (p.exterior, *p.interiors)]
    corners = np.concatenate([ring[:-1] for ring in rings])
    ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    around = (corners[:, None, :] + (1 + DELTA) * r
              * np.stack([np.cos(ang), np.sin(ang)], axis=1)[None]).reshape(-1, 2)
    a = np.concatenate([ring[:-1] for ring in rings])
    b = np.concatenate([ring[1:] for ring in rings])
    t = rng.uniform(0, 1, (len(a), 1))
    normal = (b - a)[:, ::-1] * [-1, 1] / np.linalg.norm(b - a, axis=1, keepdims=True)
    beside = np.concatenate([a + t * (b - a) + s * (1 + DELTA) * r * normal for s in (-1, 1)])
    x0, y0, x1, y1 = free.bounds
    uniform = rng.uniform((x0, y0), (x1, y1), (3000, 2))
    return np.concatenate([around, beside, uniform])


def _assert_tight(pmap, free, r, rng):
    """Every point at least (1 + DELTA) r from the obstacles lies in the inflated free space."""
    pts = _probe_points(free, r, rng)
    geoms = shapely.points(pts)
    clear = shapely.contains(free, geoms) & (shapely.distance(free.boundary, geoms)
                                             >= (1 + DELTA) * r)
    missing = np.flatnonzero(clear & (pmap.component_of(pts) < 0))
    assert len(missing) == 0, f'{len(missing)} clear points excluded, e.g. {pts[missing[:3]]}'


def test_max_excess_is_within_the_promise():
    """The construction's worst excess beyond r is below 0.1 r."""
    assert 0.0 < MAX_EXCESS < DELTA


@pytest.mark.parametrize('seed', range(12))
def test_random_polygons_are_inflated_conservatively_and_tightly(seed):
    """Random concave maps: inflated free space is >= r from obstacles, keeps points >= 1.1 r."""
    rng = np.random.default_rng(seed)
    boundary, obstacles = _random_rings(seed)
    r = float(rng.uniform(0.05, 0.6))
    free = _geometry(PolygonMap.from_rings(boundary, obstacles))
    pmap = PolygonMap.from_rings(boundary, obstacles, robot_radius=r)
    _assert_conservative(_geometry(pmap), free, r)
    _assert_tight(pmap, free, r, rng)


def test_square_obstacle_gets_circumscribed_round_corners():
    """A square obstacle grows by r along its sides and by tangent segments at its corners."""
    r = 0.5
    m = PolygonMap.from_rings([[0, 0], [10, 0], [10, 10], [0, 10]],
                              [[[4, 4], [6, 4], [6, 6], [4, 6]]], robot_radius=r)
    # Boundary: 4 corners (exact shrink); hole: 2 tangent segments' joints per corner.
    assert m.num_vertices == 4 + 4 * 2
    corner_area = 2 * r * r * math.tan(math.pi / 8)  # two tangent segments over 90 degrees
    assert m.free_space.area == pytest.approx(9 * 9 - (4 + 4 * 2 * r + 4 * corner_area))
    hole = Polygon(m.rings[1])
    assert shapely.distance(hole.exterior, Polygon([[4, 4], [6, 4], [6, 6], [4, 6]])) == (
        pytest.approx(r))


def test_reflex_boundary_corner_is_rounded_not_mitred():
    """At the inner corner of an L-shaped room a point 1.1 r away is kept (a mitre cuts 1.41 r)."""
    r = 0.3
    room = [[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]]
    pmap = PolygonMap.from_rings(room, robot_radius=r)
    probe = np.array([4, 4]) - (1 + DELTA) * r * np.array([1, 1]) / math.sqrt(2)
    assert pmap.component_of(probe).tolist() == [0]
    mitre = Polygon(room).buffer(-r, join_style='mitre')
    assert not mitre.contains(shapely.Point(probe))


def _door_map(width, r, angle, kind):
    """Two rooms split by a wall with a door of the given width, rotated by angle."""
    half = width / 2
    if kind == 'thick':
        walls = [[[4.8, -1], [5.2, -1], [5.2, 3 - half], [4.8, 3 - half]],
                 [[4.8, 3 + half], [5.2, 3 + half], [5.2, 7], [4.8, 7]]]
    elif kind == 'thin':
        walls = [[[4.999, -1], [5.001, -1], [5.001, 3 - half], [4.999, 3 - half]],
                 [[4.999, 3 + half], [5.001, 3 + half], [5.001, 7], [4.999, 7]]]
    else:  # wedges whose sharp tips (20 degrees) face each other
        spread = math.tan(math.radians(10)) * (3 - half + 1)
        walls = [[[5 - spread, -1], [5 + spread, -1], [5, 3 - half]],
                 [[5, 3 + half], [5 + spread, 7], [5 - spread, 7]]]
    c, s = math.cos(angle), math.sin(angle)

    def turn(ring):
        return [[c * x - s * y, s * x + c * y] for x, y in ring]

    pmap = PolygonMap.from_rings(turn([[0, 0], [10, 0], [10, 6], [0, 6]]),
                                 [turn(w) for w in walls], robot_radius=r)
    return pmap, np.array(turn([[2.5, 3], [7.5, 3]]))


@pytest.mark.parametrize('kind', ['thick', 'thin', 'wedge'])
@pytest.mark.parametrize('angle', [0.0, 0.1, math.pi / 8, 0.7, math.pi / 4, 1.3])
def test_door_of_2r_plus_2delta_stays_open_and_2r_minus_2delta_closes(kind, angle):
    """A door of width 2r + 0.2 r connects the rooms; one of 2r - 0.2 r separates them."""
    r = 0.25
    pmap, rooms = _door_map(2 * r + 2 * DELTA * r, r, angle, kind)
    assert pmap.component_of(rooms).tolist() == [0, 0]
    pmap, rooms = _door_map(2 * r - 2 * DELTA * r, r, angle, kind)
    comp = pmap.component_of(rooms)
    assert min(comp) >= 0 and comp[0] != comp[1]


def _blob_grid(seed, size=64):
    """Return a random occupancy grid of smooth blobs (0 free, 100 occupied)."""
    rng = np.random.default_rng(seed)
    field = ndimage.gaussian_filter(rng.normal(size=(size, size)), sigma=3.0)
    return np.where(field > np.quantile(field, 0.65), 100, 0).astype(np.int8)


def _grid_clearance(free, res):
    """Distance of every cell centre to the nearest non-free cell (outside counts as occupied)."""
    padded = np.pad(free, 1, constant_values=False)
    blocked = ~padded
    # Only blocked cells next to a free cell carry the nearest points of the blocked region.
    edge = blocked & ndimage.binary_dilation(padded, structure=ndimage.generate_binary_structure(
        2, 1))
    bi, bj = np.nonzero(edge)
    fi, fj = np.nonzero(padded)
    di = np.maximum(np.abs(fi[:, None] - bi[None, :]) - 0.5, 0.0)
    dj = np.maximum(np.abs(fj[:, None] - bj[None, :]) - 0.5, 0.0)
    clearance = np.zeros(padded.shape)
    clearance[fi, fj] = res * np.sqrt(di**2 + dj**2).min(axis=1)
    return clearance[1:-1, 1:-1]


@pytest.mark.parametrize('seed, res', [(seed, 0.05) for seed in range(8)]
                         + [(8, 0.025), (9, 0.025), (10, 0.1), (11, 0.1)])
def test_grid_cells_with_clearance_stay_connected_in_the_inflated_free_space(seed, res):
    """
    Random grids with the default outline tolerance t (one cell, at least 5 cm).

    The inflated free space keeps r - t from every blocked cell, and cells clear by (1 + DELTA) r +
    t + res/2 are kept, regions unsplit.
    """
    rng = np.random.default_rng(100 + seed)
    r = float(rng.uniform(0.06, 0.25)) * res / 0.05  # the same radii in cells
    grid = _blob_grid(seed)
    polygons = grid_to_polygons(grid, res)
    t = polygons.tolerance
    assert t == max(res, 0.05)
    given = PolygonMap.from_rings(polygons.boundary, polygons.obstacles)
    pmap = PolygonMap.from_rings(polygons.boundary, polygons.obstacles, robot_radius=r)
    _assert_conservative(_geometry(pmap), _geometry(given), r)

    free = grid == 0
    # The outlines are within t of the cells: the free space keeps r - t from blocked cells.
    rows, cols = np.nonzero(~np.pad(free, 1))
    blocked = shapely.union_all(shapely.box((cols - 1) * res, (rows - 1) * res, cols * res,
                                            rows * res))
    assert shapely.distance(blocked, _geometry(pmap)) >= r - t - EPS * r

    labels, _ = ndimage.label(free)  # 4-connected, as the boxes of free cells merge
    kept = labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1
    clearance = _grid_clearance(free, res)
    # Half a cell more keeps the segment between two neighbouring centres clear, so the cells of
    # one 4-connected region must land in one component.
    clear, count = ndimage.label(kept & (clearance > (1 + DELTA) * r + t + res / 2))
    assert count > 0, 'the random grid has no clear cells; pick another seed'
    rows, cols = np.nonzero(clear)
    comp = pmap.component_of(np.column_stack([(cols + 0.5) * res, (rows + 0.5) * res]))
    assert np.all(comp >= 0), f'{int(np.sum(comp < 0))} clear cell centres were excluded'
    for k in range(1, count + 1):
        assert len(set(comp[clear[rows, cols] == k].tolist())) == 1


def test_cancelled_erosion_raises():
    """A cancel request stops the erosion with PrecomputeCancelled, also through from_rings."""
    free = Polygon([[0, 0], [10, 0], [10, 10], [0, 10]], [[[4, 4], [6, 4], [6, 6], [4, 6]]])
    with pytest.raises(PrecomputeCancelled):
        erode_free_space(free, 0.5, cancelled=lambda: True)
    with pytest.raises(PrecomputeCancelled):
        PolygonMap.from_rings([[0, 0], [10, 0], [10, 10], [0, 10]], robot_radius=0.5,
                              cancelled=lambda: True)


def test_cancel_is_polled_between_chunks_of_a_large_map():
    """On a map with thousands of edges the cancel flag is polled several times."""
    ang = np.linspace(0, 2 * np.pi, 3000, endpoint=False)
    rad = 5 + 0.3 * np.sin(37 * ang)  # wavy: half the corners are reflex
    ring = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
    calls = []
    parts = erode_free_space(Polygon(ring), 0.01, cancelled=lambda: calls.append(1) and False)
    assert len(calls) >= 3 and len(parts) == 1


def _read_map_server(path: Path):
    """Return a map_server YAML + image as an OccupancyGrid-ordered array (trinary)."""
    yaml = pytest.importorskip('yaml')
    image = pytest.importorskip('PIL.Image')
    meta = yaml.safe_load(path.read_text())
    pixels = np.asarray(image.open(path.parent / meta['image']).convert('L'), dtype=float)
    occ = pixels / 255.0 if meta.get('negate', 0) else (255.0 - pixels) / 255.0
    grid = np.full(pixels.shape, -1, dtype=np.int8)
    grid[occ > meta['occupied_thresh']] = 100
    grid[occ < meta['free_thresh']] = 0
    return grid[::-1], float(meta['resolution']), tuple(float(v) for v in meta['origin'])


def test_slam_map_goals_with_clearance_are_in_one_component():
    """diag_basement, r = 0.2: cells 0.35 m clear, in one 4-connected region, are one component."""
    path = SHARED / 'maps' / 'real' / 'diag_basement.yaml'
    if not path.exists():
        pytest.skip('shared real maps (../shared/maps/real) are not available')
    grid, res, origin = _read_map_server(path)
    r, margin = 0.2, 0.15
    polygons = grid_to_polygons(grid, res, origin)
    pmap = PolygonMap.from_rings(polygons.boundary, polygons.obstacles, robot_radius=r,
                                 max_map_vertices=100000)
    # Lower bound of the distance to the nearest non-free cell, from the centre distances.
    edt = ndimage.distance_transform_edt(np.pad(grid == 0, 1))[1:-1, 1:-1]
    clearance = edt * res - res / math.sqrt(2)
    labels, _ = ndimage.label(clearance >= r + margin)
    biggest = labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1
    rows, cols = np.nonzero(biggest)
    pts = np.column_stack([origin[0] + (cols + 0.5) * res, origin[1] + (rows + 0.5) * res])
    comp = pmap.component_of(pts)
    assert np.all(comp == comp[0]) and comp[0] >= 0
