"""Exact segment-in-free-space predicates over a uniform grid of the map's edges.

A segment is free when it is covered by the closed free space: it may graze vertices and run
along edges, but it must not cross an edge properly, must not pass through a vertex into the
obstacle side, and must leave (and reach) its endpoints on the free side. Endpoints that are map
vertices, or lie on an edge, carry the *cone* of blocked directions there: the blocked region is
swept counter-clockwise from ``v = prev - w`` to ``u = next - w`` (free space lies on the left of
every ring), and a half-plane for a point on an edge.

The hot loops are numba kernels; everything else is numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numba as nb
import numpy as np
import shapely

from .polygon_map import PolygonMap
from .uniform_grid import bucket_items, grid_frame

# Relative tolerance of the orientation predicates (sine of the angle, roughly).
EPS = 1e-10


@nb.njit(cache=True, inline='always')
def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


@nb.njit(cache=True)
def strictly_blocked(dx, dy, vx, vy, ux, uy):
    """True if direction d lies strictly inside the blocked cone swept CCW from v to u."""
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


@nb.njit(cache=True)
def segment_free(px, py, qx, qy, p_cone, q_cone, geom):
    """True if the closed segment p-q lies in the closed free space.

    ``p_cone``/``q_cone`` are ``(has, vx, vy, ux, uy)``; ``geom`` is the tuple built by
    :class:`VisibilityIndex`.
    """
    x, y, prv, nxt, cell_start, cell_items, gx0, gy0, h, nx, ny = geom
    dx = qx - px
    dy = qy - py
    length = math.hypot(dx, dy)
    if length == 0.0:
        return True
    if p_cone[0] and strictly_blocked(dx, dy, p_cone[1], p_cone[2], p_cone[3], p_cone[4]):
        return False
    if q_cone[0] and strictly_blocked(-dx, -dy, q_cone[1], q_cone[2], q_cone[3], q_cone[4]):
        return False
    ix = min(max(int((px - gx0) / h), 0), nx - 1)
    iy = min(max(int((py - gy0) / h), 0), ny - 1)
    jx = min(max(int((qx - gx0) / h), 0), nx - 1)
    jy = min(max(int((qy - gy0) / h), 0), ny - 1)
    stepx = 1 if dx > 0 else -1
    stepy = 1 if dy > 0 else -1
    if dx != 0.0:
        edge_x = gx0 + (ix + (1 if dx > 0 else 0)) * h
        tmaxx = (edge_x - px) / dx
        tdx = h / abs(dx)
    else:
        tmaxx = np.inf
        tdx = np.inf
    if dy != 0.0:
        edge_y = gy0 + (iy + (1 if dy > 0 else 0)) * h
        tmaxy = (edge_y - py) / dy
        tdy = h / abs(dy)
    else:
        tmaxy = np.inf
        tdy = np.inf
    len2 = length * length
    t_eps = EPS
    for _ in range(nx + ny + 2):
        c = iy * nx + ix
        for k in range(cell_start[c], cell_start[c + 1]):
            e = cell_items[k]
            ax = x[e]
            ay = y[e]
            bx = x[nxt[e]]
            by = y[nxt[e]]
            # Bounding-box reject.
            if max(ax, bx) < min(px, qx) or min(ax, bx) > max(px, qx):
                continue
            if max(ay, by) < min(py, qy) or min(ay, by) > max(py, qy):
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
                if t_eps < t < 1.0 - t_eps:
                    vx = x[prv[e]] - ax
                    vy = y[prv[e]] - ay
                    ux = bx - ax
                    uy = by - ay
                    if strictly_blocked(dx, dy, vx, vy, ux, uy) or \
                            strictly_blocked(-dx, -dy, vx, vy, ux, uy):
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


@nb.njit(cache=True)
def _cone(cones, i):
    return (cones[i, 0] != 0.0, cones[i, 1], cones[i, 2], cones[i, 3], cones[i, 4])


@nb.njit(cache=True)
def _tangent(cones, i, dx, dy):
    """True unless i is a cone point and the line through it in direction d enters the cone."""
    if cones[i, 0] == 0.0:
        return True
    return not strictly_blocked(-dx, -dy, cones[i, 1], cones[i, 2], cones[i, 3], cones[i, 4])


@nb.njit(cache=True)
def visibility_matrix(points, cones, targets, t_cones, tangent_at_target, symmetric, geom):
    """Boolean (n, k) matrix: is the segment points[i] - targets[j] free?

    With ``tangent_at_target`` the line must also be tangent to the target's cone (only such
    segments can continue a shortest path around the target). With ``symmetric`` (points ==
    targets) only j > i is computed and tangency is required at both ends.
    """
    n = points.shape[0]
    k = targets.shape[0]
    out = np.zeros((n, k), dtype=np.bool_)
    for i in range(n):
        px = points[i, 0]
        py = points[i, 1]
        pc = _cone(cones, i)
        for j in range(i + 1 if symmetric else 0, k):
            qx = targets[j, 0]
            qy = targets[j, 1]
            dx = qx - px
            dy = qy - py
            if dx == 0.0 and dy == 0.0:
                continue
            if tangent_at_target and not _tangent(t_cones, j, -dx, -dy):
                continue
            if symmetric and not _tangent(cones, i, dx, dy):
                continue
            if segment_free(px, py, qx, qy, pc, _cone(t_cones, j), geom):
                out[i, j] = True
    if symmetric:
        for i in range(n):
            for j in range(i + 1, k):
                out[j, i] = out[i, j]
    return out


@nb.njit(cache=True)
def segments_free(p, q, p_cones, q_cones, geom):
    """Boolean (n,): is each segment p[i] - q[i] free?"""
    n = p.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        out[i] = segment_free(p[i, 0], p[i, 1], q[i, 0], q[i, 1], _cone(p_cones, i),
                              _cone(q_cones, i), geom)
    return out


@dataclass(frozen=True, eq=False)
class VisibilityIndex:
    """The map's edges in a uniform grid, with vectorized visibility queries."""

    geom: tuple
    vertices: np.ndarray
    vertex_cones: np.ndarray
    boundary: object
    #: Distance below which a point counts as lying on a vertex or an edge.
    tolerance: float

    @classmethod
    def build(cls, pmap: PolygonMap) -> 'VisibilityIndex':
        """Index the map's edges (about two cells per edge)."""
        v = pmap.vertices
        w = v[pmap.next]
        frame = grid_frame(v, 2 * len(v), 1.0 / 512)
        start, items = bucket_items(np.minimum(v, w), np.maximum(v, w),
                                    np.ascontiguousarray(np.hstack([v, w])), *frame,
                                    1e-9 * pmap.scale)
        x = np.ascontiguousarray(v[:, 0])
        y = np.ascontiguousarray(v[:, 1])
        geom = (x, y, pmap.prev.astype(np.int64), pmap.next.astype(np.int64), start, items,
                *frame)
        cones = np.column_stack([np.ones(len(v)), v[pmap.prev] - v, v[pmap.next] - v])
        boundary = shapely.boundary(pmap.free_space)
        shapely.prepare(boundary)
        return cls(geom=geom, vertices=v, vertex_cones=cones, boundary=boundary,
                   tolerance=1e-9 * pmap.scale)

    def point_cones(self, points: np.ndarray) -> np.ndarray:
        """Blocked cones of query points: a vertex's cone, an edge's half-plane, or none."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        cones = np.zeros((len(points), 5))
        if not len(points):
            return cones
        tol = self.tolerance
        prv, nxt = self.geom[2], self.geom[3]
        v = self.vertices
        a = v
        b = v[nxt]
        ab = b - a
        ab2 = np.maximum(np.einsum('ij,ij->i', ab, ab), 1e-300)
        near = shapely.dwithin(self.boundary, shapely.points(points), tol)
        for i in np.flatnonzero(near):
            p = points[i]
            t = np.clip(np.einsum('ej,ej->e', p - a, ab) / ab2, 0.0, 1.0)
            dist = np.linalg.norm(p - (a + t[:, None] * ab), axis=1)
            e = int(np.argmin(dist))
            vd = np.linalg.norm(v - p, axis=1)
            w = int(np.argmin(vd))
            if vd[w] <= tol:
                cones[i] = [1.0, *(v[prv[w]] - p), *(v[nxt[w]] - p)]
            elif dist[e] <= tol:
                cones[i] = [1.0, *(a[e] - p), *(b[e] - p)]
        return cones

    def visible(self, points, cones, target_ids, *, tangent_at_target: bool) -> np.ndarray:
        """(n, k) free-segment matrix from points to the map vertices ``target_ids``."""
        targets = np.ascontiguousarray(self.vertices[target_ids])
        return visibility_matrix(np.ascontiguousarray(points, dtype=float), cones, targets,
                                 self.vertex_cones[target_ids], tangent_at_target, False,
                                 self.geom)

    def bitangent_graph(self, vertex_ids) -> np.ndarray:
        """(k, k) matrix of free segments between vertices that are tangent at both ends."""
        pts = np.ascontiguousarray(self.vertices[vertex_ids])
        cones = self.vertex_cones[vertex_ids]
        return visibility_matrix(pts, cones, pts, cones, True, True, self.geom)

    def segments_free(self, p, q, p_cones, q_cones) -> np.ndarray:
        """(n,) is each segment p[i] - q[i] free?"""
        return segments_free(np.ascontiguousarray(p, dtype=float),
                             np.ascontiguousarray(q, dtype=float), p_cones, q_cones, self.geom)
