"""
Constrained Delaunay triangulation of the free space, point location and lifting.

The CDT (Shewchuk's *Triangle* through the ``triangle`` package) has every free-space ring
edge as a constraint and the holes removed. A goal is located in its triangle through a uniform
grid of triangles and lifted into R^m with its barycentric weights applied to the embedded
triangle corners, as in the seed paper.

Triangle is only ever handed a valid planar straight-line graph (:func:`free_space_pslg`):
pairwise distinct vertices and segments between distinct vertices that meet only at shared
endpoints. Free-space rings may share vertices (rings touching at a point, components touching
at a corner), which Triangle must not see twice: it drops the second copy of a duplicate vertex
but still inserts the segments that reference it, following that vertex's never-set triangle
pointer. Hole points are only used for refinement and are centroids of non-free triangles of
the same CDT (:func:`hole_points`), so they lie strictly inside a hole: a point outside the
triangulated domain, a hair from a hull segment, crashes Triangle's hole carving too.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Mapping, NamedTuple

import numba as nb
import numpy as np
import shapely
import triangle as tr

from .errors import InvalidArraysError, InvalidMapError, InvalidParameterError
from .geometry.polygon_map import PolygonMap
from .geometry.uniform_grid import bucket_items, grid_frame

# Smallest cell side of the point-location grid as a fraction of the map extent: bounds the
# number of cells on maps with very many small triangles.
_MIN_CELL_FRACTION = 1.0 / 1024
# Cap on the Steiner points of a refinement: a base, plus per PSLG vertex (quality refinement
# rarely adds more than a few per vertex), plus per max_area of free area (area refinement needs
# about one vertex per two triangles). It only binds where triangle would not terminate.
_MAX_STEINER_BASE = 1000
_MAX_STEINER_PER_VERTEX = 20
_MAX_STEINER_PER_AREA = 2.0
# Hard cap on Steiner points whatever max_area asks for (keeps the S switch a sane integer).
_MAX_STEINER_POINTS = 10**8
# Smallest feature (segment length, vertex-segment distance) relative to the coordinate
# magnitude that CDT refinement is run around; smaller ones are within a few thousand ulps of
# the coordinates, where triangle's refinement crashes.
_MIN_REFINE_FEATURE = 1e-12
# Largest quality angle (degrees) accepted: beyond it triangle's refinement need not terminate.
_MAX_MIN_ANGLE = 34.0


class TriangleGrid(NamedTuple):
    """
    Uniform grid of triangles for point location (CSR cells over the bounding box).

    Attributes
    ----------
    tri_pts:
        (T, 3, 2) corner coordinates of every triangle.
    cell_start:
        (nx * ny + 1,) offsets into ``cell_items``; cell ``iy * nx + ix`` holds
        ``cell_items[cell_start[c]:cell_start[c + 1]]``.
    cell_items:
        Triangle indices whose bounding box meets each cell.
    x0, y0, h:
        Lower-left corner of the grid and cell side.
    nx, ny:
        Number of cells along x and y.

    """

    tri_pts: np.ndarray
    cell_start: np.ndarray
    cell_items: np.ndarray
    x0: float
    y0: float
    h: float
    nx: int
    ny: int


class Pslg(NamedTuple):
    """
    The planar straight-line graph of the free-space boundary, as handed to triangle.

    Attributes
    ----------
    vertices:
        (U, 2) float64, pairwise distinct (the distinct map vertices).
    segments:
        (S, 2) int32 vertex indices; endpoints distinct, no segment twice, segments meet only
        at shared endpoints.
    vertex_of:
        (V,) int64, the PSLG vertex of each map vertex.

    """

    vertices: np.ndarray
    segments: np.ndarray
    vertex_of: np.ndarray


def free_space_pslg(pmap: PolygonMap) -> Pslg:
    """
    Return the free-space boundary as a valid planar straight-line graph.

    Shared map vertices become one PSLG vertex; a ring edge that passes through another ring's
    vertex is split there (collinear overlapping edges then coincide and are kept once).

    Raises
    ------
    InvalidMapError
        If two free-space boundary edges cross (the free space is not a valid polygon).

    """
    # + 0.0 turns -0.0 into 0.0: triangle compares coordinates by value.
    verts, vertex_of = np.unique(pmap.vertices + 0.0, axis=0, return_inverse=True)
    vertex_of = vertex_of.reshape(-1).astype(np.int64)
    seg = np.sort(np.column_stack([vertex_of, vertex_of[pmap.next]]), axis=1)
    seg = np.unique(seg[seg[:, 0] != seg[:, 1]], axis=0)
    seg = _split_at_vertices(verts, seg)
    _check_no_crossings(verts, seg)
    return Pslg(vertices=np.ascontiguousarray(verts, dtype=np.float64),
                segments=np.ascontiguousarray(seg, dtype=np.int32), vertex_of=vertex_of)


def _split_at_vertices(verts: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Split every segment at the vertices lying in its relative interior."""
    lines = shapely.linestrings(verts[seg])
    on, sid = shapely.STRtree(lines).query(shapely.points(verts), predicate='intersects')
    inner = (on != seg[sid, 0]) & (on != seg[sid, 1])
    return _split_segments(verts, seg, on[inner], sid[inner])


def _split_segments(verts: np.ndarray, seg: np.ndarray, on: np.ndarray,
                    sid: np.ndarray) -> np.ndarray:
    """Replace each segment ``sid[k]`` by the chain through its vertices ``on[k]``."""
    if len(on) == 0:
        return seg
    keep = np.ones(len(seg), dtype=bool)
    keep[sid] = False
    pieces = [seg[keep]]
    for s in np.unique(sid):
        a, b = seg[s]
        mid = np.unique(on[sid == s])
        # Order the interior vertices along the segment.
        t = (verts[mid] - verts[a]) @ (verts[b] - verts[a])
        chain = np.concatenate([[a], mid[np.argsort(t, kind='stable')], [b]])
        pieces.append(np.column_stack([chain[:-1], chain[1:]]))
    seg = np.sort(np.concatenate(pieces), axis=1)
    return np.unique(seg[seg[:, 0] != seg[:, 1]], axis=0)


def _check_no_crossings(verts: np.ndarray, seg: np.ndarray) -> None:
    """
    Raise unless segments meet only at shared endpoints (exact GEOS predicates).

    Two segments with a common endpoint can only overlap if one holds the other's far endpoint
    in its interior, which :func:`_split_at_vertices` has ruled out; so only pairs without a
    common endpoint are tested.
    """
    lines = shapely.linestrings(verts[seg])
    a, b = shapely.STRtree(lines).query(lines)  # bounding boxes overlap
    a, b = a[a < b], b[a < b]
    share = np.any(seg[a][:, :, None] == seg[b][:, None, :], axis=(1, 2))
    a, b = a[~share], b[~share]
    bad = np.flatnonzero(shapely.intersects(lines[a], lines[b]))
    if len(bad):
        first = bad[0]
        where = shapely.get_coordinates(
            shapely.intersection(lines[a[first]], lines[b[first]]))[0]
        raise InvalidMapError(f'free-space boundary edges cross near ({where[0]:.9g}, '
                              f'{where[1]:.9g}): the free space is not a valid polygon')


def hole_points(tri_pts: np.ndarray) -> np.ndarray:
    """
    Centroids of the given CDT triangles that lie strictly inside their triangle.

    Given the triangles of a CDT of a PSLG that are not free space, these points lie strictly
    inside the holes of that PSLG's CDT (triangle builds the same CDT again before it carves
    holes), never on a segment or outside the triangulated domain. A centroid that rounding
    puts on or outside its (sliver) triangle is left out.
    """
    cen = tri_pts.mean(axis=1)
    inside = shapely.contains_properly(shapely.polygons(tri_pts), shapely.points(cen))
    return np.ascontiguousarray(cen[inside], dtype=np.float64).reshape(-1, 2)


def _small_features(verts: np.ndarray, seg: np.ndarray,
                    limit: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Segments shorter than ``limit``, and (vertex, segment) pairs closer than ``limit``.

    The segment of a pair is not incident to its vertex.
    """
    short = np.flatnonzero(np.linalg.norm(verts[seg[:, 0]] - verts[seg[:, 1]], axis=1) < limit)
    lines = shapely.linestrings(verts[seg])
    p, q = shapely.STRtree(lines).query(shapely.points(verts), predicate='dwithin',
                                        distance=limit)
    close = (seg[q, 0] != p) & (seg[q, 1] != p)
    return short, p[close], q[close]


def refinable_pslg(pslg: Pslg) -> Pslg:
    """
    Return the PSLG to refine: every feature large enough for triangle to refine around.

    A feature is a segment's length or the distance of a vertex from a segment not incident to
    it. A vertex a hair off a segment's interior (a ring touching another ring's edge, up to
    rounding) is put on the segment, which is split there. Any feature still below
    ``_MIN_REFINE_FEATURE`` of the coordinate magnitude raises: refinement splits segments down
    to about the feature size and near the precision of the coordinates corrupts triangle's
    mesh.

    Raises
    ------
    InvalidMapError
        If the map has features too small to refine around.

    """
    v = pslg.vertices
    seg = pslg.segments.astype(np.int64)
    magnitude = float(max(np.abs(v).max(), np.ptp(v, axis=0).max()))
    limit = _MIN_REFINE_FEATURE * magnitude

    def refuse(at: np.ndarray) -> InvalidMapError:
        return InvalidMapError(
            f'map features near ({at[0]:.9g}, {at[1]:.9g}) are smaller than {limit:.3g} '
            f'({_MIN_REFINE_FEATURE:g} of the coordinate magnitude): too small for CDT '
            f'refinement; set the CDT minimum angle and maximum area to 0 or clean the map')

    short, p, q = _small_features(v, seg, limit)
    if len(short):
        raise refuse(v[seg[short[0], 0]])
    if len(p) == 0:
        return pslg
    split = _split_segments(v, seg, p, q)
    try:
        _check_no_crossings(v, split)
    except InvalidMapError:
        raise refuse(v[p[0]]) from None
    short, p2, _ = _small_features(v, split, limit)
    if len(short) or len(p2):
        raise refuse(v[split[short[0], 0]] if len(short) else v[p2[0]])
    return pslg._replace(segments=np.ascontiguousarray(split, dtype=np.int32))


def _switch_number(value: float) -> str:
    """``value`` as a triangle switch argument: triangle reads digits and '.', no exponent."""
    return np.format_float_positional(float(value), trim='-')


def _triangulate(pslg: Pslg, holes: np.ndarray, opts: str) -> tuple[np.ndarray, np.ndarray]:
    """Run triangle on the PSLG; returns its vertices (the PSLG's first) and triangles."""
    data = {'vertices': pslg.vertices, 'segments': pslg.segments}
    if len(holes):
        data['holes'] = holes
    try:
        out = tr.triangulate(data, opts)
    except RuntimeError as err:  # triangle's own abort, e.g. refinement out of precision
        raise InvalidMapError(f'triangle could not triangulate the free space ({err}); with '
                              f'tiny map features lower the CDT minimum angle or raise the '
                              f'maximum triangle area') from None
    verts = np.asarray(out['vertices'], dtype=np.float64).reshape(-1, 2)
    tris = np.asarray(out.get('triangles', np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    u = len(pslg.vertices)
    if len(verts) < u or not np.array_equal(verts[:u], pslg.vertices) or (
            len(tris) and (tris.min() < 0 or tris.max() >= len(verts))):
        raise InvalidMapError('constrained Delaunay triangulation of the free space failed')
    return verts, tris


@nb.njit(cache=True, nogil=True)
def _barycentric(tri_pts, t, px, py):
    ax, ay = tri_pts[t, 0, 0], tri_pts[t, 0, 1]
    bx, by = tri_pts[t, 1, 0], tri_pts[t, 1, 1]
    cx, cy = tri_pts[t, 2, 0], tri_pts[t, 2, 1]
    det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
    if det == 0.0:
        return -np.inf, -np.inf, -np.inf
    l0 = ((by - cy) * (px - cx) + (cx - bx) * (py - cy)) / det
    l1 = ((cy - ay) * (px - cx) + (ax - cx) * (py - cy)) / det
    return l0, l1, 1.0 - l0 - l1


@nb.njit(cache=True, nogil=True)
def _locate(points, grid, tol):
    """Triangle of each point (-1 if none within tol) and its barycentric weights."""
    n = points.shape[0]
    tri = np.full(n, -1, dtype=np.int64)
    bary = np.zeros((n, 3))
    for p in range(n):
        px, py = points[p, 0], points[p, 1]
        fx = math.floor((px - grid.x0) / grid.h)
        fy = math.floor((py - grid.y0) / grid.h)
        # Compare as floats first: NaN and huge coordinates have no integer cell.
        if not (0.0 <= fx < grid.nx and 0.0 <= fy < grid.ny):
            continue
        c = int(fy) * grid.nx + int(fx)
        best = -np.inf
        for k in range(grid.cell_start[c], grid.cell_start[c + 1]):
            t = grid.cell_items[k]
            l0, l1, l2 = _barycentric(grid.tri_pts, t, px, py)
            worst = min(l0, l1, l2)
            if worst > best:
                best = worst
                tri[p] = t
                bary[p, 0], bary[p, 1], bary[p, 2] = l0, l1, l2
        if best < -tol:
            tri[p] = -1
    return tri, bary


def _triangle_grid(verts: np.ndarray, tris: np.ndarray) -> TriangleGrid:
    tri_pts = np.ascontiguousarray(verts[tris])
    frame = grid_frame(verts, len(tris), _MIN_CELL_FRACTION)
    start, items = bucket_items(tri_pts.min(axis=1), tri_pts.max(axis=1), np.zeros((0, 4)),
                                *frame, 0.0)
    return TriangleGrid(tri_pts, start, items, *frame)


@dataclass(frozen=True, eq=False)
class Triangulation:
    """
    A CDT of the free space with fast point location.

    Attributes
    ----------
    vertices:
        (N, 2) CDT vertices: the map's free-space vertices first (same order), then the extra
        vertices: Steiner points of the refinement and, where a ring passes through a vertex of
        another component, a copy of that vertex for the component.
    triangles:
        (T, 3) vertex indices of each triangle; a triangle's corners belong to its component.
    vertex_component:
        (N,) free-space component of each vertex.

    """

    vertices: np.ndarray
    triangles: np.ndarray
    num_map_vertices: int
    vertex_component: np.ndarray
    _grid: TriangleGrid

    @classmethod
    def build(cls, pmap: PolygonMap, *, max_area: float = 0.0,
              min_angle: float = 0.0) -> 'Triangulation':
        """
        Triangulate the free space; ``max_area``/``min_angle`` > 0 add Steiner points.

        Raises
        ------
        InvalidMapError
            If the free-space boundary is not a valid planar straight-line graph or triangle
            returns no free-space triangles.
        InvalidParameterError
            If ``max_area`` is negative or not finite, or ``min_angle`` is outside [0, 34].

        """
        if not (math.isfinite(max_area) and max_area >= 0):
            raise InvalidParameterError(f'CDT max_area must be finite and >= 0, got {max_area}')
        if not (math.isfinite(min_angle) and 0 <= min_angle <= _MAX_MIN_ANGLE):
            raise InvalidParameterError(f'CDT min_angle must be in [0, {_MAX_MIN_ANGLE:g}] '
                                        f'degrees, got {min_angle}')
        refine = min_angle > 0 or max_area > 0
        pslg = free_space_pslg(pmap)
        if refine:
            pslg = refinable_pslg(pslg)
        # First the plain CDT: no hole points needed, the free triangles are kept by their
        # centroids (triangle eats only what lies outside all segments).
        verts, tris = _triangulate(pslg, np.zeros((0, 2)), 'pQY')
        tri_comp = _triangle_components(pmap, verts, tris)
        if refine:
            # Refine with the non-free triangles carved away first (their centroids as hole
            # points), so no Steiner points are spent inside obstacles. The Steiner-point cap
            # makes refinement terminate where tiny input features exhaust the precision.
            holes = hole_points(verts[tris[tri_comp < 0]])
            cap = _MAX_STEINER_BASE + _MAX_STEINER_PER_VERTEX * len(pslg.vertices)
            opts = 'pQ'
            if min_angle > 0:
                opts += f'q{_switch_number(min_angle)}'
            if max_area > 0:
                opts += f'a{_switch_number(max_area)}'
                cap += int(min(_MAX_STEINER_PER_AREA * pmap.free_space.area / max_area,
                               _MAX_STEINER_POINTS))
            verts, tris = _triangulate(pslg, holes, f'{opts}S{min(cap, _MAX_STEINER_POINTS)}')
            tri_comp = _triangle_components(pmap, verts, tris)
        tris, tri_comp = tris[tri_comp >= 0], tri_comp[tri_comp >= 0]
        if len(tris) == 0:
            raise InvalidMapError('constrained Delaunay triangulation of the free space has no '
                                  'triangles')
        verts, tris, comp = _renumber(pmap, pslg, verts, tris, tri_comp)
        return cls(vertices=verts, triangles=tris, num_map_vertices=pmap.num_vertices,
                   vertex_component=comp, _grid=_triangle_grid(verts, tris))

    @property
    def steiner_points(self) -> np.ndarray:
        """CDT vertices after the map's own (added by the refinement)."""
        return self.vertices[self.num_map_vertices:]

    def locate(self, points: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
        """Triangle index (-1 outside) and barycentric weights (n, 3) of each point."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        return _locate(pts, self._grid, float(tol))

    def lift(self, points: np.ndarray, vertex_coords: np.ndarray) -> np.ndarray:
        """Barycentric images of points given the (N, m) coordinates of the CDT vertices."""
        tri, bary = self.locate(points)
        if np.any(tri < 0):
            bad = np.flatnonzero(tri < 0).tolist()
            raise ValueError(f'points {bad} are not in any triangle of the free space')
        corners = vertex_coords[self.triangles[tri]]
        return np.einsum('nk,nkm->nm', bary, corners)

    # ----------------------------------------------------------------- save / load
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain numeric arrays from which :meth:`from_arrays` rebuilds this triangulation."""
        g = self._grid
        return {
            'vertices': np.asarray(self.vertices, dtype=np.float64),
            'triangles': np.asarray(self.triangles, dtype=np.int64),
            'num_map_vertices': np.array(self.num_map_vertices, dtype=np.int64),
            'vertex_component': np.asarray(self.vertex_component, dtype=np.int64),
            'cell_start': np.asarray(g.cell_start, dtype=np.int64),
            'cell_items': np.asarray(g.cell_items, dtype=np.int64),
            'grid_x0': np.array(g.x0, dtype=np.float64),
            'grid_y0': np.array(g.y0, dtype=np.float64),
            'grid_h': np.array(g.h, dtype=np.float64),
            'grid_nx': np.array(g.nx, dtype=np.int64),
            'grid_ny': np.array(g.ny, dtype=np.int64),
        }

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray],
                    pmap: PolygonMap) -> 'Triangulation':
        """
        Rebuild a triangulation of ``pmap`` saved with :meth:`to_arrays`.

        Raises
        ------
        InvalidArraysError
            If an array is missing or of the wrong kind or shape, or the arrays violate an
            invariant (vertices other than the map's, indices out of range, non-finite
            coordinates, an inconsistent point-location grid).

        """
        a = _ArrayReader(arrays)
        verts = a.float_array('vertices', (None, 2))
        tris = a.int_array('triangles', (None, 3))
        num_map = a.int_scalar('num_map_vertices')
        comp = a.int_array('vertex_component', (len(verts),))
        start = a.int_array('cell_start', (None,))
        items = a.int_array('cell_items', (None,))
        x0, y0, h = a.float_scalar('grid_x0'), a.float_scalar('grid_y0'), a.float_scalar('grid_h')
        nx, ny = a.int_scalar('grid_nx'), a.int_scalar('grid_ny')

        v = pmap.num_vertices
        _require(num_map == v, f'num_map_vertices is {num_map}, the map has {v} vertices')
        _require(len(verts) >= v and np.array_equal(verts[:v], pmap.vertices),
                 'the first num_map_vertices vertices are not the map vertices')
        _require(bool(np.all(np.isfinite(verts))), 'vertices are not all finite')
        _require(len(tris) > 0, 'no triangles')
        _require(tris.min() >= 0 and tris.max() < len(verts),
                 f'triangle indices outside [0, {len(verts)})')
        ncomp = len(pmap.components)
        _require(comp.min() >= 0 and comp.max() < ncomp,
                 f'vertex components outside [0, {ncomp})')
        _require(np.array_equal(comp[:v], pmap.component_of_vertex),
                 'components of the map vertices differ from the map')
        _require(bool(np.all(comp[tris] == comp[tris[:, :1]])),
                 'a triangle has corners in different components')
        _require(math.isfinite(x0) and math.isfinite(y0) and math.isfinite(h) and h > 0,
                 f'grid origin and cell side must be finite with h > 0, got '
                 f'({x0}, {y0}, {h})')
        _require(nx > 0 and ny > 0, f'grid sizes must be > 0, got {nx} x {ny}')
        _require(len(start) == nx * ny + 1,
                 f'cell_start has {len(start)} entries, expected nx * ny + 1 = {nx * ny + 1}')
        _require(start[0] == 0 and bool(np.all(np.diff(start) >= 0))
                 and start[-1] == len(items),
                 'cell offsets are not monotonic from 0 to the item count')
        _require(len(items) == 0 or (items.min() >= 0 and items.max() < len(tris)),
                 f'cell items outside [0, {len(tris)})')
        grid = TriangleGrid(np.ascontiguousarray(verts[tris]), start, items, x0, y0, h, nx, ny)
        return cls(vertices=verts, triangles=tris, num_map_vertices=v, vertex_component=comp,
                   _grid=grid)


def _triangle_components(pmap: PolygonMap, verts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Free-space component of each triangle (by its centroid), -1 outside the free space."""
    if len(tris) == 0:
        return np.zeros(0, dtype=np.int64)
    return pmap.component_of(verts[tris].mean(axis=1))


def _renumber(pmap: PolygonMap, pslg: Pslg, out_verts: np.ndarray, tris: np.ndarray,
              tri_comp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Vertices, triangles and vertex components in map-vertex numbering.

    A corner at a PSLG vertex becomes the first map vertex at that point in the triangle's
    component (a copy is appended when there is none); the used Steiner points follow.
    """
    n, u = pmap.num_vertices, len(pslg.vertices)
    ncomp = len(pmap.components)
    map_comp = np.asarray(pmap.component_of_vertex, dtype=np.int64)
    key = pslg.vertex_of * ncomp + map_comp
    order = np.argsort(key, kind='stable')
    sorted_key = key[order]
    corner_comp = np.broadcast_to(tri_comp[:, None], tris.shape)
    at_map = tris < u
    want = tris * ncomp + corner_comp
    pos = np.minimum(np.searchsorted(sorted_key, want), n - 1)
    found = at_map & (sorted_key[pos] == want)
    missing = np.unique(want[at_map & ~found])
    steiner = np.unique(tris[~at_map])
    new = np.empty_like(tris)
    new[found] = order[pos[found]]
    new[at_map & ~found] = n + np.searchsorted(missing, want[at_map & ~found])
    new[~at_map] = n + len(missing) + np.searchsorted(steiner, tris[~at_map])
    verts = np.concatenate([pmap.vertices, pslg.vertices[missing // ncomp], out_verts[steiner]])
    comp = np.concatenate([map_comp, missing % ncomp, np.zeros(len(steiner), dtype=np.int64)])
    extra = new >= n + len(missing)
    comp[new[extra]] = corner_comp[extra]
    return np.ascontiguousarray(verts), np.ascontiguousarray(new), comp


class _ArrayReader:
    """Typed access to saved arrays, raising :class:`InvalidArraysError` on a mismatch."""

    def __init__(self, arrays: Mapping[str, np.ndarray]) -> None:
        self._arrays = arrays

    def _get(self, name: str, kinds: str, what: str) -> np.ndarray:
        if name not in self._arrays:
            raise InvalidArraysError(f'triangulation arrays: {name!r} is missing')
        arr = np.asarray(self._arrays[name])
        if arr.dtype.kind not in kinds:
            raise InvalidArraysError(f'triangulation arrays: {name!r} must hold {what}, got '
                                     f'dtype {arr.dtype}')
        return arr

    def _shaped(self, name: str, arr: np.ndarray, shape: tuple) -> None:
        if arr.ndim != len(shape) or any(s is not None and d != s
                                         for d, s in zip(arr.shape, shape)):
            want = '(' + ', '.join('n' if s is None else str(s) for s in shape) + ')'
            raise InvalidArraysError(f'triangulation arrays: {name!r} must have shape {want}, '
                                     f'got {arr.shape}')

    def float_array(self, name: str, shape: tuple) -> np.ndarray:
        arr = self._get(name, 'f', 'floats')
        self._shaped(name, arr, shape)
        return np.array(arr, dtype=np.float64, order='C', copy=True)

    def int_array(self, name: str, shape: tuple) -> np.ndarray:
        arr = self._get(name, 'iu', 'integers')
        self._shaped(name, arr, shape)
        if arr.dtype.kind == 'u' and arr.size and arr.max() > np.iinfo(np.int64).max:
            raise InvalidArraysError(f'triangulation arrays: {name!r} overflows int64')
        return np.array(arr, dtype=np.int64, order='C', copy=True)

    def float_scalar(self, name: str) -> float:
        return float(self.float_array(name, ()))

    def int_scalar(self, name: str) -> int:
        return int(self.int_array(name, ()))


def _require(condition: bool, problem: str) -> None:
    if not condition:
        raise InvalidArraysError(f'triangulation arrays: {problem}')
