"""
Deterministic generators of synthetic polygonal map families (for tests and the benchmark).

Every generator takes its size parameters and a ``seed`` and returns a :class:`SyntheticMap`
(boundary ring, obstacle rings, coordinates in metres rounded to millimetres). The same
arguments always give the same map. :func:`sample_goals` draws goals uniformly in the largest
free-space component by rejection sampling, also seeded.

Families
--------
``rooms_doors``       a grid of rooms separated by walls with one door per wall, plus furniture
``convex_clutter``    random non-overlapping convex obstacles in a square
``dense_grid``        a k x k grid of randomly rotated squares (the vertex-scaling family)
``warehouse``         rows of long shelves with cross aisles
``concave_boundary``  a star-shaped boundary with deep spikes and a few obstacles
``corridors``         a serpentine corridor with dead-end side branches

Run ``python -m tsp_mds_planner.tools.synthetic_maps [DIR]`` to (re)write the maps of
:data:`DEFAULT_MAPS` as map YAML files with their default goal sets (``config/maps`` by default).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import sys
from typing import Callable, Sequence

import numpy as np
import shapely
from shapely.geometry import box, Polygon
from shapely.geometry.polygon import orient

__all__ = [
    'DEFAULT_MAPS', 'SyntheticMap', 'concave_boundary', 'convex_clutter', 'corridors',
    'default_map', 'dense_grid', 'map_yaml_text', 'rooms_doors', 'sample_goals', 'warehouse',
    'write_default_maps',
]

_DECIMALS = 3
#: Lower bound of the region's share of its bounding box used to size sampling batches (a
#: sliver-thin region would otherwise ask for huge batches).
_MIN_FILL = 1e-3


@dataclass(frozen=True)
class SyntheticMap:
    """A generated map: outer ring, obstacle rings (each (k, 2), unclosed) and a description."""

    name: str
    boundary: np.ndarray
    obstacles: tuple[np.ndarray, ...]
    description: str


def _ring(geom: Polygon) -> np.ndarray:
    """Counter-clockwise exterior ring of a polygon, rounded, without the closing point."""
    coords = np.asarray(orient(geom, 1.0).exterior.coords)[:-1]
    return np.round(coords, _DECIMALS)


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return _ring(box(min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)))


def _make(name: str, boundary: np.ndarray, obstacles: Sequence[np.ndarray],
          description: str) -> SyntheticMap:
    return SyntheticMap(name=name, boundary=np.asarray(boundary, dtype=float),
                        obstacles=tuple(np.asarray(o, dtype=float) for o in obstacles),
                        description=description)


# ------------------------------------------------------------------------------- families
def rooms_doors(rows: int = 3, cols: int = 4, room: float = 10.0, wall: float = 0.3,
                door: float = 1.6, furniture: int = 2, seed: int = 0) -> SyntheticMap:
    """
    Build a ``rows`` x ``cols`` grid of square rooms; every inner wall has one door.

    Walls are obstacles touching the boundary (the free space's outer ring gets notches);
    ``furniture`` random boxes are placed in every room, clear of walls and door openings.
    """
    rng = np.random.default_rng(seed)
    width, height = cols * room, rows * room
    half = wall / 2.0
    margin = door / 2.0 + wall + 0.5
    obstacles = []

    def wall_with_door(fixed: float, start: float, stop: float, vertical: bool) -> None:
        centre = rng.uniform(start + margin, stop - margin)
        pieces = [(start - half, centre - door / 2.0), (centre + door / 2.0, stop + half)]
        for a, b in pieces:
            a, b = max(a, 0.0), min(b, height if vertical else width)
            if vertical:
                obstacles.append(_rect(fixed - half, a, fixed + half, b))
            else:
                obstacles.append(_rect(a, fixed - half, b, fixed + half))

    for c in range(1, cols):
        for r in range(rows):
            wall_with_door(c * room, r * room, (r + 1) * room, vertical=True)
    for r in range(1, rows):
        for c in range(cols):
            wall_with_door(r * room, c * room, (c + 1) * room, vertical=False)
    clearance = door + wall
    for r in range(rows):
        for c in range(cols):
            placed: list[Polygon] = []
            for _ in range(50 * furniture):
                if len(placed) == furniture:
                    break
                w, h = rng.uniform(0.8, 2.5, size=2)
                x = rng.uniform(c * room + clearance, (c + 1) * room - clearance - w)
                y = rng.uniform(r * room + clearance, (r + 1) * room - clearance - h)
                cand = box(x, y, x + w, y + h)
                if all(cand.distance(p) > 1.0 for p in placed):
                    placed.append(cand)
            obstacles.extend(_ring(p) for p in placed)
    return _make('rooms_doors', _rect(0, 0, width, height), obstacles,
                 f'{rows}x{cols} rooms of {room} m with doors of {door} m and '
                 f'{furniture} boxes per room (seed {seed})')


def convex_clutter(count: int = 40, size: float = 50.0, min_radius: float = 1.0,
                   max_radius: float = 3.5, seed: int = 0) -> SyntheticMap:
    """``count`` random convex polygons (hulls of 5-9 points) in a square, pairwise apart."""
    rng = np.random.default_rng(seed)
    placed: list[Polygon] = []
    attempts = 0
    while len(placed) < count and attempts < 200 * count:
        attempts += 1
        radius = rng.uniform(min_radius, max_radius)
        centre = rng.uniform(radius + 1.0, size - radius - 1.0, size=2)
        angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, size=int(rng.integers(5, 10))))
        pts = centre + radius * rng.uniform(0.6, 1.0, size=(len(angles), 1)) * np.column_stack(
            [np.cos(angles), np.sin(angles)])
        hull = shapely.convex_hull(shapely.multipoints(np.round(pts, _DECIMALS)))
        if hull.geom_type != 'Polygon' or hull.area < 0.5:
            continue
        if all(hull.distance(p) > 1.0 for p in placed):
            placed.append(hull)
    return _make('convex_clutter', _rect(0, 0, size, size), [_ring(p) for p in placed],
                 f'{len(placed)} random convex obstacles in a {size} m square (seed {seed})')


def dense_grid(k: int = 10, cell: float = 4.0, fill: float = 0.55, seed: int = 0) -> SyntheticMap:
    """
    Build a ``k`` x ``k`` grid of squares, each randomly rotated and jittered in its cell.

    The free space has ``4 k^2 + 4`` vertices, which makes this the family of the
    precompute-scaling curve.
    """
    rng = np.random.default_rng(seed)
    side = fill * cell
    obstacles = []
    for i in range(k):
        for j in range(k):
            angle = rng.uniform(0.0, math.pi / 2.0)
            jitter = rng.uniform(-0.08, 0.08, size=2) * cell
            centre = np.array([(i + 1.0) * cell, (j + 1.0) * cell]) + jitter
            corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) * side / 2.0
            rot = np.array([[math.cos(angle), -math.sin(angle)],
                            [math.sin(angle), math.cos(angle)]])
            obstacles.append(_ring(Polygon(centre + corners @ rot.T)))
    size = (k + 1.0) * cell
    return _make('dense_grid', _rect(0, 0, size, size), obstacles,
                 f'{k}x{k} rotated squares of {side:.2f} m in cells of {cell} m (seed {seed})')


def warehouse(blocks_x: int = 4, blocks_y: int = 2, shelves: int = 4, shelf_length: float = 12.0,
              shelf_depth: float = 1.0, aisle: float = 2.5, cross_aisle: float = 4.0,
              seed: int = 0) -> SyntheticMap:
    """Blocks of parallel shelves separated by aisles; a few pallets lie in the cross aisles."""
    rng = np.random.default_rng(seed)
    block_w = shelves * shelf_depth + (shelves - 1) * aisle
    width = blocks_x * block_w + (blocks_x + 1) * cross_aisle
    height = blocks_y * shelf_length + (blocks_y + 1) * cross_aisle
    obstacles = []
    for bx in range(blocks_x):
        for by in range(blocks_y):
            x0 = cross_aisle + bx * (block_w + cross_aisle)
            y0 = cross_aisle + by * (shelf_length + cross_aisle)
            for s in range(shelves):
                x = x0 + s * (shelf_depth + aisle)
                obstacles.append(_rect(x, y0, x + shelf_depth, y0 + shelf_length))
    for by in range(blocks_y + 1):
        y = by * (shelf_length + cross_aisle) + cross_aisle / 2.0
        for bx in range(blocks_x):
            if rng.uniform() < 0.5:
                x = cross_aisle + bx * (block_w + cross_aisle) + rng.uniform(0.0, block_w - 1.2)
                obstacles.append(_rect(x, y - 0.6, x + 1.2, y + 0.6))
    return _make('warehouse', _rect(0, 0, width, height), obstacles,
                 f'{blocks_x}x{blocks_y} blocks of {shelves} shelves of {shelf_length} m, '
                 f'aisles {aisle} m, cross aisles {cross_aisle} m (seed {seed})')


def concave_boundary(spikes: int = 24, radius: float = 25.0, depth: float = 0.6,
                     obstacles: int = 6, seed: int = 0) -> SyntheticMap:
    """Build a star-shaped boundary whose ``spikes`` arms alternate with deep notches."""
    rng = np.random.default_rng(seed)
    pts = []
    for i in range(2 * spikes):
        angle = 2.0 * math.pi * (i + rng.uniform(-0.2, 0.2)) / (2 * spikes)
        r = radius * (rng.uniform(0.85, 1.0) if i % 2 == 0 else rng.uniform(1 - depth, 0.55))
        pts.append((r * math.cos(angle), r * math.sin(angle)))
    outer = Polygon(np.round(pts, _DECIMALS))
    if not outer.is_valid:
        outer = outer.buffer(0)
    holes: list[Polygon] = []
    attempts = 0
    while len(holes) < obstacles and attempts < 500:
        attempts += 1
        r = rng.uniform(1.0, 2.5)
        centre = rng.uniform(-0.35 * radius, 0.35 * radius, size=2)
        n = int(rng.integers(3, 7))
        angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, size=n))
        cand = shapely.convex_hull(shapely.multipoints(np.round(
            centre + r * np.column_stack([np.cos(angles), np.sin(angles)]), _DECIMALS)))
        if cand.geom_type != 'Polygon' or cand.area < 0.5:
            continue
        if outer.buffer(-1.0).contains(cand) and all(cand.distance(h) > 1.0 for h in holes):
            holes.append(cand)
    return _make('concave_boundary', _ring(outer), [_ring(h) for h in holes],
                 f'star boundary with {spikes} arms (radius {radius} m) and {len(holes)} '
                 f'convex obstacles (seed {seed})')


def corridors(lanes: int = 6, length: float = 40.0, lane_width: float = 3.0, wall: float = 0.4,
              branches: int = 3, seed: int = 0) -> SyntheticMap:
    """
    Build a serpentine corridor of ``lanes`` lanes with dead-end side bays.

    Walls are attached alternately to the left and right boundary; every lane gets ``branches``
    short stubs.
    """
    rng = np.random.default_rng(seed)
    height = lanes * lane_width + (lanes - 1) * wall
    obstacles = []
    gap = 2.0 * lane_width / 1.5
    for i in range(1, lanes):
        y = i * lane_width + (i - 1) * wall
        if i % 2:
            obstacles.append(_rect(0.0, y, length - gap, y + wall))
        else:
            obstacles.append(_rect(gap, y, length, y + wall))
    for i in range(lanes):
        y0 = i * lane_width + i * wall
        xs = np.sort(rng.uniform(gap + 2.0, length - gap - 2.0, size=branches))
        for x in xs:
            stub = rng.uniform(0.45, 0.65) * lane_width
            if rng.uniform() < 0.5 and i > 0:
                obstacles.append(_rect(x, y0, x + wall, y0 + stub))
            elif i < lanes - 1:
                obstacles.append(_rect(x, y0 + lane_width - stub, x + wall, y0 + lane_width))
    return _make('corridors', _rect(0, 0, length, height), obstacles,
                 f'serpentine corridor of {lanes} lanes of {length} m x {lane_width} m with '
                 f'{branches} side stubs per lane (seed {seed})')


# ------------------------------------------------------------------------- occupancy grids
#: Values of the cells :func:`soak_grid` draws: free, occupied, unknown (OccupancyGrid's).
_FREE, _OCCUPIED, _UNKNOWN = 0, 100, -1


def _line_cells(r0: int, c0: int, r1: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
    """Cells of the straight line from (r0, c0) to (r1, c1), one per step of the longer axis."""
    steps = max(abs(r1 - r0), abs(c1 - c0), 1)
    t = np.linspace(0.0, 1.0, steps + 1)
    return (np.round(r0 + t * (r1 - r0)).astype(int), np.round(c0 + t * (c1 - c0)).astype(int))


def soak_grid(seed: int, size: int = 80) -> np.ndarray:
    """
    Return a random ``size`` x ``size`` occupancy grid with what SLAM maps hold (seeded).

    A free room in unknown space with: walls one cell thick with doors of 1-6 cells, some of
    them diagonal (staircases whose cells touch at corners); rays of free cells leaking from
    the room into the unknown space through gaps in its outer wall, as laser scans through
    windows do; checkerboard patches (free cells touching only at corners); speckle (single
    occupied and unknown cells) and small blobs. Values are OccupancyGrid's: 0 free, 100
    occupied, -1 unknown; row 0 at the origin.
    """
    rng = np.random.default_rng(seed)
    grid = np.full((size, size), _UNKNOWN, dtype=np.int8)
    lo, hi = size // 6, size - size // 6
    grid[lo:hi, lo:hi] = _FREE
    grid[lo - 1, lo - 1:hi + 1] = grid[hi, lo - 1:hi + 1] = _OCCUPIED
    grid[lo - 1:hi + 1, lo - 1] = grid[lo - 1:hi + 1, hi] = _OCCUPIED
    centre = (size // 2, size // 2)
    for _ in range(int(rng.integers(2, 7))):  # rays through the outer wall
        angle = rng.uniform(0, 2 * math.pi)
        reach = rng.uniform(0.5, 0.7) * size
        rr, cc = _line_cells(*centre, int(centre[0] + reach * math.sin(angle)),
                             int(centre[1] + reach * math.cos(angle)))
        ok = (rr >= 0) & (rr < size) & (cc >= 0) & (cc < size)
        grid[rr[ok], cc[ok]] = _FREE
    for _ in range(int(rng.integers(1, 6))):  # inner walls with a door
        diagonal = rng.random() < 0.3
        r0, c0, r1, c1 = rng.integers(lo, hi, 4)
        if not diagonal:
            if rng.random() < 0.5:
                r1 = r0
            else:
                c1 = c0
        rr, cc = _line_cells(r0, c0, r1, c1)
        door = int(rng.integers(0, len(rr)))
        keep = np.abs(np.arange(len(rr)) - door) >= int(rng.integers(1, 7)) // 2 + 1
        grid[rr[keep], cc[keep]] = _OCCUPIED
    for _ in range(int(rng.integers(0, 3))):  # checkerboard patches
        r, c = rng.integers(lo, hi - 6, 2)
        k = int(rng.integers(2, 6))
        patch = np.indices((k, k)).sum(axis=0) % 2 == 1
        grid[r:r + k, c:c + k][patch] = _OCCUPIED
    for _ in range(int(rng.integers(0, 4))):  # blobs
        r, c = rng.integers(lo, hi - 4, 2)
        h, w = rng.integers(1, 5, 2)
        grid[r:r + h, c:c + w] = _OCCUPIED if rng.random() < 0.7 else _UNKNOWN
    inner = grid[lo:hi, lo:hi]
    speckle = rng.random(inner.shape) < rng.uniform(0.0, 0.03)
    inner[speckle] = np.where(rng.random(int(speckle.sum())) < 0.8, _OCCUPIED, _UNKNOWN)
    return grid


# ------------------------------------------------------------------------------- goals
def sample_goals(free_space: shapely.Geometry, n: int, seed: int,
                 clearance: float = 0.0) -> np.ndarray:
    """
    ``n`` points uniform in ``free_space`` shrunk by ``clearance``: the one sampler of goals.

    Rejection sampling in the bounding box with ``shapely.covers``; numpy's PCG64 generator
    seeded with ``seed``, so the same arguments give the same points. Coordinates are rounded
    to millimetres before the test, so every returned point is covered by the region.

    Parameters
    ----------
    free_space : shapely geometry
        Region to sample, e.g. ``PolygonMap.components[0]`` (any areal geometry).
    n : int
        Number of points (>= 0).
    seed : int
        Seed of the generator.
    clearance : float
        Distance (m) the points keep from the region's boundary.

    Returns
    -------
    (n, 2) float array

    Raises
    ------
    ValueError
        For a negative ``n`` or when nothing is left of the region after the clearance.

    """
    if n < 0:
        raise ValueError(f'n must be >= 0, got {n}')
    region = free_space.buffer(-clearance) if clearance > 0 else free_space
    if region.is_empty or region.area <= 0.0:
        raise ValueError('no free space left after the clearance')
    shapely.prepare(region)
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = region.bounds
    fraction = max(region.area / max((x1 - x0) * (y1 - y0), 1e-12), _MIN_FILL)
    out: list[np.ndarray] = [np.zeros((0, 2))]
    count = 0
    while count < n:
        batch = np.round(rng.uniform((x0, y0), (x1, y1),
                                     size=(int(2 * (n - count) / fraction) + 16, 2)), _DECIMALS)
        ok = batch[shapely.covers(region, shapely.points(batch))]
        out.append(ok)
        count += len(ok)
    return np.concatenate(out)[:n]


# ------------------------------------------------------------------------------- files
def map_yaml_text(smap: SyntheticMap, goals: np.ndarray | None = None,
                  comment: str = '') -> str:
    """Map YAML text (compact: one ring or point per line) of a generated map."""
    def point(p) -> str:
        return f'[{p[0]:.{_DECIMALS}f}, {p[1]:.{_DECIMALS}f}]'

    def ring(r) -> str:
        return '[' + ', '.join(point(p) for p in r) + ']'

    lines = [f'# {smap.name}: {smap.description}']
    if comment:
        lines += [f'# {line}' for line in comment.splitlines()]
    lines += ['# Generated by tsp_mds_planner.synthetic_maps (do not edit by hand).',
              'frame_id: map', f'boundary: {ring(smap.boundary)}']
    if smap.obstacles:
        lines.append('obstacles:')
        lines += [f'  - {ring(o)}' for o in smap.obstacles]
    else:
        lines.append('obstacles: []')
    if goals is not None:
        lines.append('goals:')
        lines += [f'  - {point(g)}' for g in goals]
    return '\n'.join(lines) + '\n'


#: File stem -> (generator, its keyword arguments, number of default goals, goal seed).
DEFAULT_MAPS: dict[str, tuple[Callable[..., SyntheticMap], dict, int, int]] = {
    'default': (rooms_doors, {'rows': 2, 'cols': 3, 'seed': 7}, 60, 1),
    'rooms_doors': (rooms_doors, {'rows': 4, 'cols': 5, 'seed': 3}, 150, 1),
    'convex_clutter': (convex_clutter, {'count': 45, 'seed': 5}, 120, 1),
    'dense_grid': (dense_grid, {'k': 12, 'seed': 2}, 250, 1),
    'warehouse': (warehouse, {'seed': 4}, 100, 1),
    'concave_boundary': (concave_boundary, {'seed': 6}, 80, 1),
    'corridors': (corridors, {'seed': 8}, 40, 1),
}


def default_map(name: str) -> tuple[SyntheticMap, np.ndarray]:
    """Generate the :data:`DEFAULT_MAPS` entry ``name`` and its default goals."""
    from ..geometry.polygon_map import PolygonMap  # local: keep this module importable on its own

    generator, kwargs, n, goal_seed = DEFAULT_MAPS[name]
    smap = generator(**kwargs)
    pmap = PolygonMap.from_rings(smap.boundary, smap.obstacles)
    goals = sample_goals(pmap.components[0], n, goal_seed, clearance=0.05)
    return smap, goals


def write_default_maps(directory: str | Path) -> list[Path]:
    """Write every map of :data:`DEFAULT_MAPS` with its goals as ``<name>.yaml`` files."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, (generator, kwargs, n, goal_seed) in DEFAULT_MAPS.items():
        smap, goals = default_map(name)
        args = ', '.join(f'{k}={v!r}' for k, v in kwargs.items())
        comment = (f'{generator.__name__}({args}); {n} goals: sample_goals(largest free '
                   f'component, n={n}, seed={goal_seed}, clearance=0.05)')
        path = directory / f'{name}.yaml'
        path.write_text(map_yaml_text(smap, goals, comment), encoding='utf-8')
        written.append(path)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """Write the default synthetic maps into a directory (default ``config/maps``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    target = args[0] if args else str(Path(__file__).resolve().parents[2] / 'config' / 'maps')
    for path in write_default_maps(target):
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
