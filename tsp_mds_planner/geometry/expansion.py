"""
Triangular expansion: which vertices a point may see, by walking the CDT of the free space.

Testing every (point, vertex) pair for a free segment costs O(V) segment tests per point, most
of them blocked. The visibility region of a point is a union of pieces of CDT triangles, and
it can be swept from the point's own triangles outwards (Bungiu, Hemmer, Hershberger, Huang &
Kröller, *Efficient Computation of Visibility Polygons*, EuroCG 2014): a triangle is entered
through an edge with the angular window of sight still open there; its third vertex is seen if
it lies in the window, and the walk goes on through the two other edges with the window
narrowed to each, stopping at ring edges (constraints). The work is proportional to the
triangles the point sees, not to the map.

Here the expansion only proposes *candidates*: its windows are widened by :data:`SLACK` (so a
sight line through a vertex, or along an edge, is followed around it into every triangle it may
continue in) and every candidate is then tested exactly by the segment predicates of
:mod:`.visibility`. The candidates are a superset of the visible vertices, so the result is the
same as testing every pair, at the cost of the candidates only.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

#: Relative widening of the expansion's angular windows (sine of the angle): far above the
#: rounding of cross products of map coordinates and above the segment predicates' own
#: tolerance (1e-10), so no vertex they count as visible is missed.
SLACK = 1e-8


class TriangleMesh(NamedTuple):
    """
    A CDT of the free space as the expansion walks it.

    Attributes
    ----------
    xy:
        (N, 2) vertex coordinates (the map's vertices first, as in
        :class:`~tsp_mds_planner.triangulation.Triangulation`).
    corners:
        (T, 3) vertex indices of each triangle, counter-clockwise.
    neighbour:
        (T, 3) the triangle across the edge opposite corner k, -1 at a ring edge.
    neighbour_edge:
        (T, 3) that edge's index in the neighbour (the neighbour's corner opposite it).
    vertex_start, vertex_triangles:
        CSR lists of the triangles at each vertex.

    """

    xy: np.ndarray
    corners: np.ndarray
    neighbour: np.ndarray
    neighbour_edge: np.ndarray
    vertex_start: np.ndarray
    vertex_triangles: np.ndarray


def triangle_mesh(vertices: np.ndarray, triangles: np.ndarray) -> TriangleMesh:
    """Return the :class:`TriangleMesh` of a triangulation (triangles of any orientation)."""
    xy = np.ascontiguousarray(vertices, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3).copy()
    a, b, c = xy[tri[:, 0]], xy[tri[:, 1]], xy[tri[:, 2]]
    clockwise = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                 - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])) < 0
    tri[clockwise] = tri[clockwise][:, [0, 2, 1]]
    t = len(tri)
    # Edge k of triangle t joins corners k + 1 and k + 2 (opposite corner k).
    u = np.concatenate([tri[:, 1], tri[:, 2], tri[:, 0]])
    w = np.concatenate([tri[:, 2], tri[:, 0], tri[:, 1]])
    owner = np.tile(np.arange(t), 3)
    edge = np.repeat(np.arange(3), t)
    key = np.minimum(u, w) * len(xy) + np.maximum(u, w)
    order = np.argsort(key, kind='stable')
    ks = key[order]
    pair = np.flatnonzero(ks[1:] == ks[:-1])
    neighbour = np.full((t, 3), -1, dtype=np.int64)
    neighbour_edge = np.full((t, 3), -1, dtype=np.int64)
    first, second = order[pair], order[pair + 1]
    neighbour[owner[first], edge[first]] = owner[second]
    neighbour[owner[second], edge[second]] = owner[first]
    neighbour_edge[owner[first], edge[first]] = edge[second]
    neighbour_edge[owner[second], edge[second]] = edge[first]
    at = tri.ravel()
    start = np.zeros(len(xy) + 1, dtype=np.int64)
    np.cumsum(np.bincount(at, minlength=len(xy)), out=start[1:])
    return TriangleMesh(xy=xy, corners=tri, neighbour=neighbour, neighbour_edge=neighbour_edge,
                        vertex_start=start,
                        vertex_triangles=np.argsort(at, kind='stable') // 3)


@nb.njit(cache=True, nogil=True, inline='always')
def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


@nb.njit(cache=True, nogil=True, inline='always')
def _near_line(px, py, ax, ay, bx, by, tol):
    """Return True if p lies within ``tol`` of the line through a and b."""
    ex, ey = bx - ax, by - ay
    length = np.hypot(ex, ey)
    return abs(_cross(ex, ey, px - ax, py - ay)) <= tol * length


@nb.njit(cache=True, nogil=True)
def _grow(buf, size):
    """``buf`` with room for at least ``size`` entries (doubling)."""
    if size <= buf.shape[0]:
        return buf
    out = np.empty(max(size, 2 * buf.shape[0]), dtype=buf.dtype)
    out[:buf.shape[0]] = buf
    return out


@nb.njit(cache=True, nogil=True)
def expansion_candidates(mesh, px, py, src_vertex, src_triangle, slot, min_slot, tol, out,
                         count, seen, mark, stamp, starts, stack):
    """
    Append to ``out[count:]`` the slots of the vertices v that point p = (px, py) may see.

    Only slots ``slot[v] >= min_slot``; returns the new count and the (possibly grown) buffers.

    p is the mesh vertex ``src_vertex`` (>= 0) or lies in (or within ``tol`` of)
    ``src_triangle``. ``seen`` and ``mark`` (per vertex and per triangle) hold ``stamp`` where
    already taken for this point; ``starts`` and ``stack`` are work buffers.
    """
    xy = mesh.xy
    corners = mesh.corners
    # The start triangles: every triangle whose closure holds p (within tol).
    nstart = 0
    if src_vertex >= 0:
        for k in range(mesh.vertex_start[src_vertex], mesh.vertex_start[src_vertex + 1]):
            starts = _grow(starts, nstart + 1)
            starts[nstart] = mesh.vertex_triangles[k]
            nstart += 1
    elif src_triangle >= 0:
        starts = _grow(starts, 1)
        starts[0] = src_triangle
        nstart = 1
        for c in range(3):
            v = corners[src_triangle, c]
            if np.hypot(xy[v, 0] - px, xy[v, 1] - py) <= tol:
                for k in range(mesh.vertex_start[v], mesh.vertex_start[v + 1]):
                    starts = _grow(starts, nstart + 1)
                    starts[nstart] = mesh.vertex_triangles[k]
                    nstart += 1
        for e in range(3):
            a = corners[src_triangle, (e + 1) % 3]
            b = corners[src_triangle, (e + 2) % 3]
            n = mesh.neighbour[src_triangle, e]
            if n >= 0 and _near_line(px, py, xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], tol):
                starts = _grow(starts, nstart + 1)
                starts[nstart] = n
                nstart += 1
    for m in range(nstart):
        mark[starts[m]] = stamp
    # Stack entries: triangle, entry edge, window r (x, y) to l (x, y) counter-clockwise.
    top = 0
    for m in range(nstart):
        t = starts[m]
        for c in range(3):
            v = corners[t, c]
            if seen[v] != stamp:
                seen[v] = stamp
                if slot[v] >= min_slot:
                    out = _grow(out, count + 1)
                    out[count] = slot[v]
                    count += 1
        for e in range(3):
            n = mesh.neighbour[t, e]
            if n < 0 or mark[n] == stamp:
                continue
            a = corners[t, (e + 1) % 3]
            b = corners[t, (e + 2) % 3]
            if _near_line(px, py, xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], tol):
                continue
            stack = _grow(stack, 6 * (top + 1))
            # Seen from p, edge e of a counter-clockwise triangle runs counter-clockwise from
            # corner e + 1 to corner e + 2 (for the start triangles and for the exit edges of
            # an entered one alike).
            stack[6 * top] = n
            stack[6 * top + 1] = mesh.neighbour_edge[t, e]
            stack[6 * top + 2] = xy[a, 0] - px
            stack[6 * top + 3] = xy[a, 1] - py
            stack[6 * top + 4] = xy[b, 0] - px
            stack[6 * top + 5] = xy[b, 1] - py
            top += 1
    while top > 0:
        top -= 1
        t = np.int64(stack[6 * top])
        e = np.int64(stack[6 * top + 1])
        rx, ry = stack[6 * top + 2], stack[6 * top + 3]
        lx, ly = stack[6 * top + 4], stack[6 * top + 5]
        c = corners[t, e]
        cx, cy = xy[c, 0] - px, xy[c, 1] - py
        nr = np.hypot(rx, ry)
        nl = np.hypot(lx, ly)
        nc = np.hypot(cx, cy)
        if seen[c] != stamp and _cross(rx, ry, cx, cy) >= -SLACK * nr * nc \
                and _cross(cx, cy, lx, ly) >= -SLACK * nc * nl:
            seen[c] = stamp
            if slot[c] >= min_slot:
                out = _grow(out, count + 1)
                out[count] = slot[c]
                count += 1
        # The two other edges, each seen from p counter-clockwise from corner k + 1 to
        # corner k + 2 (p lies beyond the entry edge e, whose window runs from corner e + 2
        # to corner e + 1).
        for k in ((e + 1) % 3, (e + 2) % 3):
            n = mesh.neighbour[t, k]
            if n < 0:
                continue
            a = corners[t, (k + 1) % 3]
            b = corners[t, (k + 2) % 3]
            ex, ey = xy[a, 0] - px, xy[a, 1] - py
            fx, fy = xy[b, 0] - px, xy[b, 1] - py
            # Narrow the window to the edge's: the later start, the earlier end.
            if _cross(rx, ry, ex, ey) > 0.0:
                sx, sy = ex, ey
            else:
                sx, sy = rx, ry
            if _cross(fx, fy, lx, ly) > 0.0:
                gx, gy = fx, fy
            else:
                gx, gy = lx, ly
            if _cross(sx, sy, gx, gy) < -SLACK * np.hypot(sx, sy) * np.hypot(gx, gy):
                continue
            stack = _grow(stack, 6 * (top + 1))
            stack[6 * top] = n
            stack[6 * top + 1] = mesh.neighbour_edge[t, k]
            stack[6 * top + 2] = sx
            stack[6 * top + 3] = sy
            stack[6 * top + 4] = gx
            stack[6 * top + 5] = gy
            top += 1
    return count, out, starts, stack
