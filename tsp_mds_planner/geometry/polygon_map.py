"""
The polygonal workspace: validation, repair and the free-space vertex structure.

A :class:`PolygonMap` is built from an outer boundary ring and obstacle rings. Free space is the
boundary polygon minus the union of the obstacles (overlapping or touching obstacles merge,
obstacles crossing the boundary are clipped), optionally shrunk by a robot radius. It may fall
apart into several connected components. Every ring of the free space is stored with the free
space on its left (outer rings counter-clockwise, holes clockwise), which is what the visibility
and tangency predicates rely on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple, Sequence

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from .inflation import erode_free_space
from .limits import check_coordinates, check_extent, MAX_ABS_COORDINATE
from .pinches import separate_pinches
from .rings import open_ring, polygon_parts
from ..errors import InvalidGoalsError, InvalidMapError, UnreachableGoalError
from ..params import MapParams

# Relative tolerance of the turn test that classifies vertices as reflex.
_TURN_EPS = 1e-12


def _ring_array(points, name: str) -> np.ndarray:
    """
    Validate one input ring and return it as an unclosed (k, 2) array.

    All but its simplicity, see :func:`_check_simple`.
    """
    try:
        arr = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise InvalidMapError(f'{name}: points must be [x, y] pairs of numbers') from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InvalidMapError(f'{name}: points must be [x, y] pairs, got shape {arr.shape}')
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
        raise InvalidMapError(f'{name}: point {bad} is not finite ({arr[bad].tolist()})')
    check_coordinates(arr, name)
    arr = open_ring(arr)
    if len(arr):
        # Drop consecutive duplicates (including the wrap-around pair).
        keep = np.any(arr != np.roll(arr, 1, axis=0), axis=1) if len(arr) > 1 else [True]
        arr = arr[np.asarray(keep)]
    if len(arr) < 3 or len(np.unique(arr, axis=0)) < 3:
        raise InvalidMapError(f'{name}: fewer than 3 distinct points')
    centred = arr - arr.mean(axis=0)
    if np.linalg.matrix_rank(centred, tol=1e-12 * np.ptp(arr).max()) < 2:
        raise InvalidMapError(f'{name}: ring has zero area (all points collinear)')
    return arr


def _ring_arrays(rings: Sequence, names: Sequence[str]) -> list[np.ndarray]:
    """
    :func:`_ring_array` of every ring (the same arrays and errors), in one vectorized pass.

    Only rings it finds suspect (a non-finite or out-of-range point, fewer than 3 points, nearly
    collinear) go through :func:`_ring_array`, which names the problem. A grid map has about a
    thousand rings, which one by one cost a quarter of a second.
    """
    arrays = []
    for ring, name in zip(rings, names):
        try:
            arr = np.asarray(ring, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0:
            return [_ring_array(r, n) for r, n in zip(rings, names)]
        arrays.append(arr)
    if not arrays:
        return []
    sizes = np.array([len(a) for a in arrays])
    pts = np.concatenate(arrays)
    with np.errstate(invalid='ignore'):
        suspect_point = ~np.all(np.isfinite(pts) & (np.abs(pts) <= MAX_ABS_COORDINATE), axis=1)
    if suspect_point.any():
        return [_ring_array(r, n) for r, n in zip(rings, names)]
    ring_of = np.repeat(np.arange(len(arrays)), sizes)
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    last = first + sizes - 1
    keep = np.ones(len(pts), dtype=bool)
    keep[last[np.all(pts[first] == pts[last], axis=1)]] = False  # a closing point
    pts, ring_of = pts[keep], ring_of[keep]
    sizes = np.bincount(ring_of, minlength=len(arrays))
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    local = np.arange(len(pts)) - first[ring_of]
    prev = first[ring_of] + (local - 1) % sizes[ring_of]
    keep = np.any(pts != pts[prev], axis=1) | (sizes[ring_of] == 1)
    pts, ring_of = pts[keep], ring_of[keep]
    sizes = np.bincount(ring_of, minlength=len(arrays))
    # Nearly collinear rings: every point close to the line from the first point to the
    # farthest one (the exact test is a rank test of each ring).
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    spread = np.zeros(len(arrays))
    if len(pts):
        v = pts - pts[first[ring_of]]
        reach = np.hypot(v[:, 0], v[:, 1])
        far = np.zeros(len(arrays), dtype=np.int64)
        order = np.lexsort((-reach, ring_of))
        far[ring_of[order[::-1]]] = order[::-1]  # the farthest point of each ring wins
        u = v[far[ring_of]]
        across = np.abs(v[:, 0] * u[:, 1] - v[:, 1] * u[:, 0])
        np.maximum.at(spread, ring_of, across)
        extent = np.maximum(reach[far], 1e-300)
        spread /= extent * extent
    suspect = (sizes < 3) | (spread <= 1e-9)
    out = np.split(pts, np.cumsum(sizes)[:-1])
    for k in np.flatnonzero(suspect):
        out[k] = _ring_array(rings[k], names[k])
    return out


def _check_simple(rings: Sequence[np.ndarray], names: Sequence[str]) -> None:
    """Refuse the first self-intersecting ring (one vectorized GEOS call for all of them)."""
    index = np.repeat(np.arange(len(rings)), [len(r) for r in rings])
    simple = shapely.is_simple(shapely.linearrings(np.concatenate(rings), indices=index))
    bad = np.flatnonzero(~simple)
    if len(bad):
        raise InvalidMapError(f'{names[bad[0]]}: ring is self-intersecting')


@dataclass(frozen=True, eq=False)
class PolygonMap:
    """
    A validated polygonal domain with its free-space vertex structure.

    Attributes
    ----------
    components:
        Connected components of the free space, each a shapely Polygon oriented with the free
        space on the left of every ring.
    vertices:
        (V, 2) all free-space ring vertices, ring after ring.
    prev, next:
        (V,) index of the previous / next vertex on the same ring (free space on the left of
        ``vertices[i] -> vertices[next[i]]``).
    component_of_vertex:
        (V,) component index of every vertex.
    is_reflex:
        (V,) True where the free-space interior angle exceeds 180 degrees; only these vertices
        can be interior points of shortest paths.
    rings:
        The free-space rings as (k, 2) arrays (unclosed, oriented as above).
    frame_id:
        Coordinate frame of the map.
    input_boundary, input_obstacles:
        The validated input rings (before union, clipping and inflation).

    """

    components: tuple[Polygon, ...]
    vertices: np.ndarray
    prev: np.ndarray
    next: np.ndarray  # noqa: A003 (public API, the pair of ``prev``)
    component_of_vertex: np.ndarray
    is_reflex: np.ndarray
    rings: tuple[np.ndarray, ...]
    frame_id: str
    input_boundary: np.ndarray
    input_obstacles: tuple[np.ndarray, ...]
    robot_radius: float

    @classmethod
    def from_rings(cls, boundary: Sequence, obstacles: Sequence = (), *,
                   robot_radius: float = 0.0,
                   max_map_vertices: int = MapParams.max_map_vertices,
                   min_component_area: float = 0.0, frame_id: str = 'map',
                   cancelled: Callable[[], bool] | None = None) -> 'PolygonMap':
        """
        Validate the rings and build the free space.

        Free-space components smaller than ``min_component_area`` are dropped (specks that a
        SLAM map or the inflation leaves); the largest component is always kept.

        With ``robot_radius`` r > 0 the free space is eroded by
        :func:`~tsp_mds_planner.geometry.inflation.erode_free_space`: no point closer than r to
        an obstacle or to the boundary is kept, and every point at least
        ``(1 + MAX_EXCESS) r`` (about 1.083 r) from all of them is. ``cancelled`` is polled
        during the erosion (it raises :class:`~tsp_mds_planner.errors.PrecomputeCancelled`).

        Raises
        ------
        InvalidMapError
            With a message naming the ring and the problem: fewer than 3 distinct points,
            NaN/inf, a coordinate beyond the limits of :mod:`.limits` (magnitude 1e9 m, a
            boundary at least 1 mm across and within 1e6 times its size of the origin),
            self-intersection, empty free space, too many vertices.

        """
        if not np.isfinite(robot_radius) or robot_radius < 0:
            raise InvalidMapError(f'robot_radius must be a finite number >= 0, got {robot_radius}')
        names = ['boundary'] + [f'obstacle {i}' for i in range(len(obstacles))]
        outer, *holes = _ring_arrays([boundary, *obstacles], names)
        holes = tuple(holes)
        check_extent(outer, 'boundary')
        _check_simple([outer, *holes], names)
        region = Polygon(outer)
        blocked = shapely.union_all([Polygon(h) for h in holes]) if holes else Polygon()
        free = region.difference(blocked) if not blocked.is_empty else region
        if robot_radius > 0:
            pieces = erode_free_space(free, robot_radius, cancelled=cancelled)
        else:
            pieces = polygon_parts(free)
        # Rings that touch (or nearly) are pulled apart, slivers dropped: see .pinches.
        parts = separate_pinches(pieces, float(np.ptp(outer, axis=0).max()))
        if not parts:
            why = ' after inflating by robot_radius' if robot_radius > 0 else ''
            raise InvalidMapError(f'free space is empty{why}')
        parts.sort(key=lambda p: -p.area)
        parts = parts[:1] + [p for p in parts[1:] if p.area >= min_component_area]

        rings, ring_comp = [], []
        for ci, poly in enumerate(parts):
            for ring in (poly.exterior, *poly.interiors):
                coords = np.asarray(ring.coords)[:-1]
                rings.append(coords)
                ring_comp.append(ci)
        total = sum(len(r) for r in rings)
        if total > max_map_vertices:
            raise InvalidMapError(
                f'map has {total} free-space vertices, more than max_map_vertices='
                f'{max_map_vertices}')

        vertices = np.concatenate(rings)
        sizes = np.array([len(r) for r in rings])
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        ring_of = np.repeat(np.arange(len(rings)), sizes)
        local = np.arange(total) - starts[ring_of]
        nxt = starts[ring_of] + (local + 1) % sizes[ring_of]
        prv = starts[ring_of] + (local - 1) % sizes[ring_of]
        a = vertices - vertices[prv]
        b = vertices[nxt] - vertices
        turn = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        norms = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
        is_reflex = turn < -_TURN_EPS * norms
        return cls(components=tuple(parts), vertices=vertices, prev=prv, next=nxt,
                   component_of_vertex=np.asarray(ring_comp)[ring_of],
                   is_reflex=is_reflex, rings=tuple(rings), frame_id=frame_id,
                   input_boundary=outer, input_obstacles=holes, robot_radius=float(robot_radius))

    # ----------------------------------------------------------------- properties
    @property
    def num_vertices(self) -> int:
        """Return the number of free-space vertices."""
        return len(self.vertices)

    @property
    def num_obstacles(self) -> int:
        """Return the number of holes in the free space (after merging and clipping)."""
        return sum(len(p.interiors) for p in self.components)

    @property
    def free_space(self) -> Polygon | MultiPolygon:
        """Return the free space as one shapely geometry."""
        if len(self.components) == 1:
            return self.components[0]
        return MultiPolygon(list(self.components))

    @property
    def scale(self) -> float:
        """Size of the map's bounding box (for relative tolerances)."""
        return float(max(np.ptp(self.vertices, axis=0).max(), 1e-9))

    # ----------------------------------------------------------------- goals
    def component_of(self, points: np.ndarray) -> np.ndarray:
        """Index of the free-space component covering each point, -1 where none does."""
        pts = shapely.points(np.asarray(points, dtype=float).reshape(-1, 2))
        out = np.full(len(pts), -1, dtype=np.int64)
        for ci, poly in enumerate(self.components):
            shapely.prepare(poly)
            hit = shapely.covers(poly, pts) & (out < 0)
            out[hit] = ci
        return out

    def validate_goals(self, goals, *, snap_tolerance: float = 0.0,
                       max_goals: int | None = None,
                       skip_unreachable: bool = False,
                       component: int | None = None,
                       components: Sequence[int] | None = None) -> 'CheckedGoals':
        """
        Check goals against the free space and return :class:`CheckedGoals`.

        Goals outside the free space but within ``snap_tolerance`` are moved onto it (just
        inside). Raises :class:`InvalidGoalsError` naming the offending goal indices, or
        :class:`UnreachableGoalError` if the goals lie in different components. Reachability
        is measured from ``component`` (the start's) when given, from any of ``components``
        (several robots' starts; the first is the result's ``component``) when given, else
        from goal 0. With ``skip_unreachable``, goals outside the free space or in another
        component are listed in ``skipped`` instead; goal 0 outside the free space is still an
        error when it is the start (no ``component``), and so is skipping every goal.
        """
        try:
            pts = np.array(goals, dtype=float)
        except (TypeError, ValueError):
            raise InvalidGoalsError('goals must be [x, y] pairs of numbers') from None
        if pts.size == 0:
            raise InvalidGoalsError('no goals given')
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise InvalidGoalsError(f'goals must be [x, y] pairs, got shape {pts.shape}')
        bad = np.flatnonzero(~np.all(np.isfinite(pts), axis=1))
        if len(bad):
            raise InvalidGoalsError(f'goals {_index_list(bad)} are not finite')
        if max_goals is not None and len(pts) > max_goals:
            raise InvalidGoalsError(f'{len(pts)} goals, more than max_goals={max_goals}')
        comp = self.component_of(pts)
        outside = np.flatnonzero(comp < 0)
        if len(outside) and snap_tolerance > 0:
            free = self.free_space
            geoms = shapely.points(pts[outside])
            dist = shapely.distance(free, geoms)
            near = dist <= snap_tolerance
            if np.any(near):
                idx = outside[near]
                line = shapely.shortest_line(geoms[near], free)
                target = shapely.get_coordinates(line).reshape(-1, 2, 2)[:, 1]
                # Step a hair past the boundary so the snapped goal is strictly free.
                step = target - pts[idx]
                step /= np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1e-300)
                pts[idx] = target + step * 1e-9 * self.scale
                comp[idx] = self.component_of(pts[idx])
                outside = np.flatnonzero(comp < 0)
        how = f' (beyond snap_tolerance={snap_tolerance})' if snap_tolerance > 0 else ''
        goal0_starts = component is None and components is None
        if len(outside) and (not skip_unreachable or (goal0_starts and comp[0] < 0)):
            which = outside if not skip_unreachable else [0]
            raise InvalidGoalsError(f'goals {_index_list(which)} are outside the free space{how}')
        if components is not None:
            origin = "any robot's start"
            reachable = np.asarray(components, dtype=np.int64)
        else:
            origin = 'goal 0' if component is None else 'the start'
            reachable = np.array([comp[0] if component is None else component])
        reference = int(reachable[0])
        others = np.flatnonzero(~np.isin(comp, reachable))
        if len(others) and not skip_unreachable:
            raise UnreachableGoalError(
                f'goals {_index_list(others)} are not reachable from {origin} (they lie in a '
                f'different connected part of the free space)')
        if len(others) == len(pts):
            raise UnreachableGoalError(f'no goal is reachable from {origin}')
        return CheckedGoals(points=pts, component=reference, skipped=others)


class CheckedGoals(NamedTuple):
    """Goals checked against the free space (see :meth:`PolygonMap.validate_goals`)."""

    points: np.ndarray   # (n, 2), snapped where snap_tolerance moved them
    component: int       # free-space component of the start (goal 0 unless given)
    skipped: np.ndarray  # indices of the goals not reachable from it (when skipping)


def _index_list(indices, limit: int = 10) -> str:
    """Format goal indices for an error message, e.g. ``[3, 7, 9, ... (12 in all)]``."""
    idx = [int(i) for i in indices]
    text = ', '.join(map(str, idx[:limit]))
    if len(idx) > limit:
        text += f', ... ({len(idx)} in all)'
    return f'[{text}]'
