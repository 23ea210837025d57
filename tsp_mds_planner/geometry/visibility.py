"""
Exact segment-in-free-space predicates over a uniform grid of the map's edges.

A segment is free when it is covered by the closed free space: it may graze vertices and run
along edges, but it must not cross an edge properly, must not pass through a vertex into the
obstacle side, and must leave (and reach) its endpoints on the free side. Endpoints that are map
vertices, or lie on an edge, carry the *cone* of blocked directions there: the blocked region is
swept counter-clockwise from ``v = prev - w`` to ``u = next - w`` (free space lies on the left of
every ring), and a half-plane for a point on an edge.

The hot loops are numba kernels (compiled without the GIL); the Python methods of
:class:`VisibilityIndex` call them in row chunks so that long queries can be cancelled.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

import numba as nb
import numpy as np
from scipy.spatial import cKDTree
import shapely

from .expansion import expansion_candidates, triangle_mesh, TriangleMesh
from .polygon_map import PolygonMap
from .uniform_grid import bucket_items, grid_frame
from ..chunked import Cancelled, Progress, run_chunked
from ..triangulation import Triangulation

#: Relative tolerance of the orientation predicates (sine of the angle, roughly): far above the
#: rounding error of a cross product of map coordinates, far below any real angle in a map.
EPS = 1e-10
#: Distance, relative to the map's scale, below which a point counts as lying on a vertex or an
#: edge (millimetre coordinates of kilometre maps stay well above it).
ON_BOUNDARY_TOLERANCE = 1e-9
#: Target number of grid cells per map edge: a segment test looks at few edges per cell.
CELLS_PER_EDGE = 2
#: Smallest cell side relative to the map's extent (bounds the grid of a map with long edges).
MIN_CELL_FRACTION = 1.0 / 512

#: Columns of a cone array: flag (1 if the point has a cone), v (x, y), u (x, y).
CONE_COLUMNS = 5


class EdgeGrid(NamedTuple):
    """
    The map's ring edges bucketed in a uniform grid (input of the segment kernels).

    Edge ``e`` runs from vertex ``e`` to vertex ``next_vertex[e]``.
    """

    x: np.ndarray
    y: np.ndarray
    prev_vertex: np.ndarray
    next_vertex: np.ndarray
    cell_start: np.ndarray
    cell_items: np.ndarray
    x0: float
    y0: float
    h: float
    nx: int
    ny: int


class Cone(NamedTuple):
    """Blocked directions at a segment endpoint: swept CCW from ``v`` to ``u`` when ``blocked``."""

    blocked: bool
    vx: float
    vy: float
    ux: float
    uy: float


class ConePoints(NamedTuple):
    """(n, 2) points and their (n, 5) cone rows (see :meth:`VisibilityIndex.point_cones`)."""

    xy: np.ndarray
    cones: np.ndarray


@nb.njit(cache=True, nogil=True, inline='always')
def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


@nb.njit(cache=True, nogil=True, inline='always')
def cone_of(cones, i):
    """Row ``i`` of a cone array as a :class:`Cone`."""
    return Cone(cones[i, 0] != 0.0, cones[i, 1], cones[i, 2], cones[i, 3], cones[i, 4])


@nb.njit(cache=True, nogil=True, inline='always')
def strictly_blocked(dx, dy, cone):
    """Return True if direction d lies strictly inside the blocked cone swept CCW from v to u."""
    vx, vy, ux, uy = cone.vx, cone.vy, cone.ux, cone.uy
    nd = math.hypot(dx, dy)
    nv = math.hypot(vx, vy)
    nu = math.hypot(ux, uy)
    c_vu = _cross(vx, vy, ux, uy)
    c_vd = _cross(vx, vy, dx, dy)
    c_du = _cross(dx, dy, ux, uy)
    t_vu = EPS * nv * nu
    t_vd = EPS * nv * nd
    t_du = EPS * nd * nu
    if c_vu > t_vu:
        # Blocked cone narrower than 180 degrees (a reflex free-space corner).
        return c_vd > t_vd and c_du > t_du
    if c_vu < -t_vu:
        # Blocked cone wider than 180 degrees: blocked unless in the closed free cone u -> v.
        return not (_cross(ux, uy, dx, dy) >= -t_du and _cross(dx, dy, vx, vy) >= -t_vd)
    if vx * ux + vy * uy < 0.0:
        # Straight angle: the blocked side is a half-plane.
        return c_vd > t_vd
    return False


@nb.njit(cache=True, nogil=True, inline='always')
def tangent_at(cone, dx, dy):
    """
    Return True unless the cone is blocked and the line continuing direction d enters it.

    ``d`` points *into* the cone's apex; a shortest path may only bend at the apex if the
    line through it, extended past it, does not enter the obstacle.
    """
    if not cone.blocked:
        return True
    return not strictly_blocked(dx, dy, cone)


@nb.njit(cache=True, nogil=True)
def segment_free(px, py, qx, qy, p_cone, q_cone, grid):
    """
    Return True if the closed segment p-q lies in the closed free space.

    ``p_cone``/``q_cone`` are the endpoints' :class:`Cone` s; ``grid`` the :class:`EdgeGrid`.
    The cells the segment passes through are walked in order (Amanatides-Woo), so a blocked
    segment usually stops after a few cells. An edge blocks the segment if it crosses it
    properly, or if the segment passes through the edge's start vertex into that vertex's
    blocked cone (every vertex starts exactly one edge). The edge test is written out in the
    loop: as a helper function, even an inlined one, the kernel ran 1.5-2x slower.
    """
    dx = qx - px
    dy = qy - py
    if dx == 0.0 and dy == 0.0:
        return True
    if p_cone.blocked and strictly_blocked(dx, dy, p_cone):
        return False
    if q_cone.blocked and strictly_blocked(-dx, -dy, q_cone):
        return False
    x = grid.x
    y = grid.y
    prv = grid.prev_vertex
    nxt = grid.next_vertex
    cell_start = grid.cell_start
    cell_items = grid.cell_items
    gx0 = grid.x0
    gy0 = grid.y0
    h = grid.h
    nx = grid.nx
    ny = grid.ny
    length = math.hypot(dx, dy)
    len2 = length * length
    xlo, xhi = min(px, qx), max(px, qx)
    ylo, yhi = min(py, qy), max(py, qy)
    ix = min(max(int((px - gx0) / h), 0), nx - 1)
    iy = min(max(int((py - gy0) / h), 0), ny - 1)
    jx = min(max(int((qx - gx0) / h), 0), nx - 1)
    jy = min(max(int((qy - gy0) / h), 0), ny - 1)
    stepx = 1 if dx > 0 else -1
    stepy = 1 if dy > 0 else -1
    if dx != 0.0:
        tmaxx = (gx0 + (ix + (1 if dx > 0 else 0)) * h - px) / dx
        tdx = h / abs(dx)
    else:
        tmaxx = np.inf
        tdx = np.inf
    if dy != 0.0:
        tmaxy = (gy0 + (iy + (1 if dy > 0 else 0)) * h - py) / dy
        tdy = h / abs(dy)
    else:
        tmaxy = np.inf
        tdy = np.inf
    # A walk visits at most nx + ny - 1 cells; the bound keeps the loop finite on any input.
    for _ in range(nx + ny + 2):
        c = iy * nx + ix
        for k in range(cell_start[c], cell_start[c + 1]):
            e = cell_items[k]
            ax = x[e]
            ay = y[e]
            bx = x[nxt[e]]
            by = y[nxt[e]]
            # Bounding-box reject.
            if max(ax, bx) < xlo or min(ax, bx) > xhi or max(ay, by) < ylo \
                    or min(ay, by) > yhi:
                continue
            o1 = _cross(dx, dy, ax - px, ay - py)
            o2 = _cross(dx, dy, bx - px, by - py)
            t1 = EPS * length * math.hypot(ax - px, ay - py)
            t2 = EPS * length * math.hypot(bx - px, by - py)
            s1 = 0 if abs(o1) <= t1 else (1 if o1 > 0 else -1)
            s2 = 0 if abs(o2) <= t2 else (1 if o2 > 0 else -1)
            if s1 * s2 < 0:
                ex = bx - ax
                ey = by - ay
                el = math.hypot(ex, ey)
                o3 = _cross(ex, ey, px - ax, py - ay)
                o4 = _cross(ex, ey, qx - ax, qy - ay)
                t3 = EPS * el * math.hypot(px - ax, py - ay)
                t4 = EPS * el * math.hypot(qx - ax, qy - ay)
                if (o3 > t3 and o4 < -t4) or (o3 < -t3 and o4 > t4):
                    return False
            if s1 == 0:
                # Vertex a lies on the line p-q: if inside the open segment, the segment
                # must not pass through a's blocked cone in either direction.
                t = ((ax - px) * dx + (ay - py) * dy) / len2
                if EPS < t < 1.0 - EPS:
                    cone = Cone(True, x[prv[e]] - ax, y[prv[e]] - ay, bx - ax, by - ay)
                    if strictly_blocked(dx, dy, cone) or strictly_blocked(-dx, -dy, cone):
                        return False
        if ix == jx and iy == jy:
            break
        if tmaxx < tmaxy:
            ix += stepx
            tmaxx += tdx
        else:
            iy += stepy
            tmaxy += tdy
        if ix < 0 or iy < 0 or ix >= nx or iy >= ny:
            break
    return True


class KnownPairs(NamedTuple):
    """
    Target pairs whose segment was already tested, tangent at both ends.

    Source point ``i`` coincides exactly with target ``source_target[i]`` (-1: with none; an
    empty array: no source does); ``index[start[a]:start[a + 1]]`` are the targets joined to
    target ``a`` by a free segment tangent at both ends (all others are not).
    """

    source_target: np.ndarray
    start: np.ndarray
    index: np.ndarray


#: No known pairs (int32 targets, as the metric's bitangent graph stores them, so both uses
#: share one compiled kernel).
NO_KNOWN_PAIRS = KnownPairs(np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64),
                            np.zeros(0, dtype=np.int32))


@nb.njit(cache=True, nogil=True)
def verify_pairs(src, dst, rows, cols, tangent_at_target, symmetric, grid, known, out):
    """
    ``out[m]``: is ``src[rows[m]] - dst[cols[m]]`` free? ``rows`` must be grouped by source.

    With ``tangent_at_target`` the line must also be tangent to the target's cone (only such
    segments can continue a shortest path around the target). With ``symmetric`` (the same
    points as sources and targets) tangency is required at both ends. Pairs covered by
    ``known`` (a :class:`KnownPairs`) are looked up instead of tested.
    """
    k = dst.xy.shape[0]
    use_known = known.source_target.shape[0] > 0
    joined = np.zeros(k, dtype=np.bool_)
    m = 0
    total = rows.shape[0]
    while m < total:
        i = rows[m]
        end = m
        while end < total and rows[end] == i:
            end += 1
        px = src.xy[i, 0]
        py = src.xy[i, 1]
        pc = cone_of(src.cones, i)
        a = known.source_target[i] if use_known else -1
        if a >= 0:
            for q in range(known.start[a], known.start[a + 1]):
                joined[known.index[q]] = True
        for q in range(m, end):
            j = cols[q]
            out[q] = False
            qx = dst.xy[j, 0]
            qy = dst.xy[j, 1]
            dx = qx - px
            dy = qy - py
            if dx == 0.0 and dy == 0.0:
                continue
            qc = cone_of(dst.cones, j)
            if tangent_at_target and not tangent_at(qc, dx, dy):
                continue
            if symmetric and not tangent_at(pc, -dx, -dy):
                continue
            if a >= 0 and tangent_at_target and tangent_at(pc, -dx, -dy):
                out[q] = joined[j]
            else:
                out[q] = segment_free(px, py, qx, qy, pc, qc, grid)
        if a >= 0:
            for q in range(known.start[a], known.start[a + 1]):
                joined[known.index[q]] = False
        m = end


@nb.njit(cache=True, nogil=True)
def candidate_pairs(mesh, xy, src_vertex, src_triangle, own_slot, slot, tol, lo, hi):
    """
    ``(rows, cols)``: the target slots the triangular expansion proposes, grouped by source.

    For each source i in lo..hi-1, those above ``own_slot[i]`` (pairs ``i < j`` of a symmetric
    query).
    """
    nv = mesh.xy.shape[0]
    nt = mesh.corners.shape[0]
    seen = np.zeros(nv, dtype=np.int64)
    mark = np.zeros(nt, dtype=np.int64)
    out = np.empty(64, dtype=np.int64)
    rows = np.empty(64, dtype=np.int64)
    starts = np.empty(16, dtype=np.int64)
    stack = np.empty(96, dtype=np.float64)
    count = 0
    for i in range(lo, hi):
        before = count
        count, out, starts, stack = expansion_candidates(
            mesh, xy[i, 0], xy[i, 1], src_vertex[i], src_triangle[i], slot, own_slot[i] + 1,
            tol, out, count, seen, mark, i + 1, starts, stack)
        if rows.shape[0] < count:
            grown = np.empty(max(count, 2 * rows.shape[0]), dtype=np.int64)
            grown[:before] = rows[:before]
            rows = grown
        rows[before:count] = i
    return rows[:count].copy(), out[:count].copy()


@nb.njit(cache=True, nogil=True)
def segments_free_kernel(p, q, grid, out):
    """Return ``out[i]``: whether the segment ``p[i] - q[i]`` (two :class:`ConePoints`) is free."""
    for i in range(out.shape[0]):
        out[i] = segment_free(p.xy[i, 0], p.xy[i, 1], q.xy[i, 0], q.xy[i, 1],
                              cone_of(p.cones, i), cone_of(q.cones, i), grid)


def _points(points) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))


def _cones(cones, n: int) -> np.ndarray:
    cones = np.ascontiguousarray(np.asarray(cones, dtype=np.float64))
    if cones.shape != (n, CONE_COLUMNS):
        raise ValueError(f'cones must have shape ({n}, {CONE_COLUMNS}), got {cones.shape}')
    return cones


def _require_finite(*arrays) -> None:
    for a in arrays:
        if not np.all(np.isfinite(a)):
            raise ValueError('points and cones must be finite')


def _check_known(known: KnownPairs, n: int, k: int) -> None:
    st, start, index = known
    if st.shape != (n,) or start.shape != (k + 1,) or start[0] != 0 \
            or np.any(np.diff(start) < 0) or index.shape != (start[-1],) \
            or (len(index) and (index.min() < 0 or index.max() >= k)) \
            or (n and (st.min() < -1 or st.max() >= k)):
        raise ValueError('inconsistent known pairs')


@dataclass(frozen=True, eq=False)
class VisibilityIndex:
    """
    The map's edges in a uniform grid and its CDT, with vectorized visibility queries.

    Attributes
    ----------
    grid:
        The :class:`EdgeGrid` the segment kernels walk.
    mesh:
        The CDT the triangular expansion (:mod:`.expansion`) walks to propose the vertices a
        point may see.
    triangulation:
        That CDT (its point location finds a query point's triangle).
    vertices:
        (V, 2) map vertices.
    vertex_cones:
        (V, 5) blocked cone of every vertex.
    tolerance:
        Distance below which a point counts as lying on a vertex or an edge.

    """

    grid: EdgeGrid
    mesh: TriangleMesh
    triangulation: Triangulation
    vertices: np.ndarray
    vertex_cones: np.ndarray
    boundary: object
    tolerance: float
    _vertex_tree: cKDTree
    _edge_tree: shapely.STRtree

    @classmethod
    def build(cls, pmap: PolygonMap,
              triangulation: Triangulation | None = None) -> 'VisibilityIndex':
        """
        Index the map's edges (about :data:`CELLS_PER_EDGE` cells per edge) and its CDT.

        ``triangulation``, default: the plain CDT of ``pmap``.
        """
        if triangulation is None:
            triangulation = Triangulation.build(pmap)
        v = np.ascontiguousarray(pmap.vertices, dtype=np.float64)
        nxt = pmap.next.astype(np.int64)
        w = v[nxt]
        tolerance = ON_BOUNDARY_TOLERANCE * pmap.scale
        frame = grid_frame(v, CELLS_PER_EDGE * len(v), MIN_CELL_FRACTION)
        start, items = bucket_items(np.minimum(v, w), np.maximum(v, w), np.hstack([v, w]),
                                    *frame, tolerance)
        grid = EdgeGrid(np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1]),
                        pmap.prev.astype(np.int64), nxt, start, items, *frame)
        cones = np.ascontiguousarray(
            np.column_stack([np.ones(len(v)), v[pmap.prev] - v, w - v]))
        boundary = shapely.boundary(pmap.free_space)
        shapely.prepare(boundary)
        edges = shapely.linestrings(np.stack([v, w], axis=1))
        return cls(grid=grid, mesh=triangle_mesh(triangulation.vertices, triangulation.triangles),
                   triangulation=triangulation, vertices=v, vertex_cones=cones,
                   boundary=boundary, tolerance=tolerance, _vertex_tree=cKDTree(v),
                   _edge_tree=shapely.STRtree(edges))

    def point_cones(self, points: np.ndarray) -> np.ndarray:
        """
        (n, 5) blocked cones of query points: a vertex's cone, an edge's half-plane, or none.

        A point within :attr:`tolerance` of a vertex gets the vertex's cone (seen from the
        point), else one within it of an edge gets the edge's half-plane.
        """
        points = _points(points)
        cones = np.zeros((len(points), CONE_COLUMNS))
        if not len(points):
            return cones
        near = np.flatnonzero(shapely.dwithin(self.boundary, shapely.points(points),
                                              self.tolerance))
        if not len(near):
            return cones
        p = points[near]
        g = self.grid
        vd, w = self._vertex_tree.query(p)
        on_vertex = vd <= self.tolerance
        a = np.column_stack([g.x[g.prev_vertex[w]], g.y[g.prev_vertex[w]]])
        b = np.column_stack([g.x[g.next_vertex[w]], g.y[g.next_vertex[w]]])
        rows = near[on_vertex]
        cones[rows] = np.column_stack([np.ones(len(rows)), (a - p)[on_vertex],
                                       (b - p)[on_vertex]])
        rest = np.flatnonzero(~on_vertex)
        if len(rest):
            hit, edge = self._edge_tree.query_nearest(shapely.points(p[rest]),
                                                      max_distance=self.tolerance,
                                                      all_matches=False)
            rows = near[rest[hit]]
            start = self.vertices[edge]
            end = self.vertices[g.next_vertex[edge]]
            cones[rows] = np.column_stack([np.ones(len(rows)), start - points[rows],
                                           end - points[rows]])
        return cones

    def nearest_vertex(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index of the nearest map vertex of each point and the distance to it."""
        d, w = self._vertex_tree.query(_points(points))
        return w.astype(np.int64), d

    def visible(self, points, cones, target_ids, *, tangent_at_target: bool,
                known: KnownPairs | None = None, cancelled: Cancelled | None = None,
                progress: Progress | None = None,
                threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """
        Which map vertices ``target_ids`` each point sees, as CSR lists ``(ptr, idx)``.

        Point i sees ``target_ids[idx[ptr[i]:ptr[i + 1]]]`` (ascending).

        The triangular expansion proposes the candidates, the segment predicates decide them
        (see :mod:`.expansion`). ``known`` gives pairs already decided (see
        :class:`KnownPairs`; with ``tangent_at_target`` only). ``cancelled`` is polled between
        chunks of points (raises :class:`~tsp_mds_planner.errors.PrecomputeCancelled`);
        ``threads`` run chunks at the same time.
        """
        pts = _points(points)
        cones = _cones(cones, len(pts))
        _require_finite(pts, cones)
        target_ids = np.asarray(target_ids, dtype=np.int64)
        known = NO_KNOWN_PAIRS if known is None else known
        if len(known.source_target):
            _check_known(known, len(pts), len(target_ids))
        src_vertex, src_triangle = self._starts(pts)
        rows, cols = self._pairs(ConePoints(pts, cones), src_vertex, src_triangle,
                                 np.full(len(pts), -1, dtype=np.int64),
                                 self._targets(target_ids), target_ids, tangent_at_target,
                                 False, known, 'visibility', cancelled, progress, threads)
        ptr = np.zeros(len(pts) + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=len(pts)), out=ptr[1:])
        return ptr, cols

    def bitangent_edges(self, vertex_ids, *, cancelled: Cancelled | None = None,
                        progress: Progress | None = None,
                        threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """
        Pairs ``(a, b)``, ``a < b``, of vertices joined by a free segment tangent at both ends.

        ``a`` and ``b`` are positions in ``vertex_ids``; sorted by ``a`` then ``b``.
        """
        vertex_ids = np.asarray(vertex_ids, dtype=np.int64)
        pts = ConePoints(np.ascontiguousarray(self.vertices[vertex_ids]),
                         np.ascontiguousarray(self.vertex_cones[vertex_ids]))
        k = len(vertex_ids)
        return self._pairs(pts, vertex_ids, np.full(k, -1, dtype=np.int64),
                           np.arange(k, dtype=np.int64), pts, vertex_ids, True, True,
                           NO_KNOWN_PAIRS, 'visibility graph', cancelled, progress, threads)

    def _starts(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Where each point's expansion starts.

        The map vertex it lies on (within :attr:`tolerance`) or -1, and else the CDT triangle
        holding it (-1: none).
        """
        dist, vertex = (self._vertex_tree.query(pts) if len(pts)
                        else (np.zeros(0), np.zeros(0, np.int64)))
        src_vertex = np.where(dist <= self.tolerance, vertex, -1).astype(np.int64)
        src_triangle = np.full(len(pts), -1, dtype=np.int64)
        rest = np.flatnonzero(src_vertex < 0)
        if len(rest):
            src_triangle[rest] = self.triangulation.locate(pts[rest])[0]
        return src_vertex, src_triangle

    def mesh_vertex_pairs(self, src: ConePoints, src_vertex: np.ndarray, dst: ConePoints,
                          dst_vertex: np.ndarray, *, cancelled: Cancelled | None = None,
                          threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the sorted pairs ``(i, j)`` of sources and targets joined by a free segment.

        No tangency asked; source i is the mesh vertex ``src_vertex[i]`` (or, at -1, a point
        located in the CDT) and target j the mesh vertex ``dst_vertex[j]``, with their cones.
        """
        src_triangle = np.full(len(src.xy), -1, dtype=np.int64)
        rest = np.flatnonzero(src_vertex < 0)
        if len(rest):
            src_triangle[rest] = self.triangulation.locate(src.xy[rest])[0]
        return self._pairs(src, np.asarray(src_vertex, dtype=np.int64), src_triangle,
                           np.full(len(src.xy), -1, dtype=np.int64), dst,
                           np.asarray(dst_vertex, dtype=np.int64), False, False, NO_KNOWN_PAIRS,
                           'visibility', cancelled, None, threads)

    def _targets(self, target_ids: np.ndarray) -> ConePoints:
        """Return the map vertices ``target_ids`` with their cones."""
        return ConePoints(np.ascontiguousarray(self.vertices[target_ids]),
                          np.ascontiguousarray(self.vertex_cones[target_ids]))

    def _pairs(self, src: ConePoints, src_vertex: np.ndarray, src_triangle: np.ndarray,
               own_slot: np.ndarray, dst: ConePoints, dst_vertex: np.ndarray,
               tangent_at_target: bool, symmetric: bool, known: KnownPairs, what: str,
               cancelled: Cancelled | None, progress: Progress | None,
               threads: int) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the visible ``(source, target)`` pairs, sorted, a chunk of sources at a time.

        Expansion candidates (target j is the mesh vertex ``dst_vertex[j]``), then their exact
        test.
        """
        slot = np.full(len(self.mesh.xy), -1, dtype=np.int64)
        slot[dst_vertex] = np.arange(len(dst_vertex))
        found: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        # A tolerance for the start triangles of points on an edge or a vertex: 10x the one of
        # the predicates, so the expansion starts from every triangle a point may touch.
        tol = 10.0 * self.tolerance

        def work(lo: int, hi: int) -> None:
            rows, cols = candidate_pairs(self.mesh, src.xy, src_vertex, src_triangle,
                                         own_slot, slot, tol, lo, hi)
            ok = np.empty(len(rows), dtype=np.bool_)
            verify_pairs(src, dst, rows, cols, tangent_at_target, symmetric, self.grid, known,
                         ok)
            rows, cols = rows[ok], cols[ok]
            order = np.lexsort((cols, rows))
            found[lo] = (rows[order], cols[order])

        run_chunked(len(src.xy), work, what=what, cancelled=cancelled, progress=progress,
                    threads=threads)
        if not found:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        parts = [found[lo] for lo in sorted(found)]
        return np.concatenate([r for r, _ in parts]), np.concatenate([c for _, c in parts])

    def segments_free(self, p, q, p_cones, q_cones) -> np.ndarray:
        """Return (n,): whether each segment p[i] - q[i] is free."""
        p = _points(p)
        q = _points(q)
        if p.shape != q.shape:
            raise ValueError('p and q must have the same shape')
        pc = _cones(p_cones, len(p))
        qc = _cones(q_cones, len(q))
        _require_finite(p, q, pc, qc)
        out = np.zeros(len(p), dtype=np.bool_)
        segments_free_kernel(ConePoints(p, pc), ConePoints(q, qc), self.grid, out)
        return out
