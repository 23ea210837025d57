"""Constrained Delaunay triangulation of the free space, point location and lifting.

The CDT (Shewchuk's *Triangle* through the ``triangle`` package) has every free-space ring
edge as a constraint and the holes removed. A goal is located in its triangle through a uniform
grid of triangles and lifted into R^m with its barycentric weights applied to the embedded
triangle corners, as in the seed paper.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numba as nb
import numpy as np
import triangle as tr

from .errors import InvalidMapError
from .geometry.polygon_map import PolygonMap
from .geometry.uniform_grid import bucket_items, grid_frame


@nb.njit(cache=True)
def _barycentric(tri_pts, t, px, py):
    ax, ay = tri_pts[t, 0, 0], tri_pts[t, 0, 1]
    bx, by = tri_pts[t, 1, 0], tri_pts[t, 1, 1]
    cx, cy = tri_pts[t, 2, 0], tri_pts[t, 2, 1]
    det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
    l0 = ((by - cy) * (px - cx) + (cx - bx) * (py - cy)) / det
    l1 = ((cy - ay) * (px - cx) + (ax - cx) * (py - cy)) / det
    return l0, l1, 1.0 - l0 - l1


@nb.njit(cache=True)
def _locate(points, tri_pts, cell_start, cell_items, gx0, gy0, h, nx, ny, tol):
    """Triangle of each point (-1 if none within tol) and its barycentric weights."""
    n = points.shape[0]
    tri = np.full(n, -1, dtype=np.int64)
    bary = np.zeros((n, 3))
    for p in range(n):
        px, py = points[p, 0], points[p, 1]
        ix = int(math.floor((px - gx0) / h))
        iy = int(math.floor((py - gy0) / h))
        if ix < 0 or iy < 0 or ix >= nx or iy >= ny:
            continue
        c = iy * nx + ix
        best = -np.inf
        for k in range(cell_start[c], cell_start[c + 1]):
            t = cell_items[k]
            l0, l1, l2 = _barycentric(tri_pts, t, px, py)
            worst = min(l0, l1, l2)
            if worst > best:
                best = worst
                tri[p] = t
                bary[p, 0], bary[p, 1], bary[p, 2] = l0, l1, l2
        if best < -tol:
            tri[p] = -1
    return tri, bary


@dataclass(frozen=True, eq=False)
class Triangulation:
    """A CDT of the free space with fast point location.

    Attributes
    ----------
    vertices:
        (N, 2) CDT vertices: the map's free-space vertices first (same order), then any Steiner
        points of the refinement.
    triangles:
        (T, 3) vertex indices of each triangle.
    vertex_component:
        (N,) free-space component of each vertex.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    num_map_vertices: int
    vertex_component: np.ndarray
    _grid: tuple

    @classmethod
    def build(cls, pmap: PolygonMap, *, max_area: float = 0.0,
              min_angle: float = 0.0) -> 'Triangulation':
        """Triangulate the free space; ``max_area``/``min_angle`` > 0 add Steiner points."""
        segs = np.column_stack([np.arange(pmap.num_vertices), pmap.next])
        holes = [np.asarray(h.representative_point().coords[0])
                 for comp in pmap.components for h in (_ring_polygon(r) for r in comp.interiors)]
        data = {'vertices': pmap.vertices, 'segments': segs}
        if holes:
            data['holes'] = np.array(holes)
        opts = 'pQ'
        if min_angle > 0:
            opts += f'q{min_angle:g}'
        if max_area > 0:
            opts += f'a{max_area:.12g}'
        if min_angle == 0 and max_area == 0:
            opts += 'Y'  # no Steiner points on the constraints either
        out = tr.triangulate(data, opts)
        verts = np.asarray(out['vertices'], dtype=float)
        tris = np.asarray(out.get('triangles', np.zeros((0, 3), int)), dtype=np.int64)
        if len(tris) == 0 or not np.allclose(verts[:pmap.num_vertices], pmap.vertices):
            raise InvalidMapError('constrained Delaunay triangulation of the free space failed')
        # Drop triangles that are not in the free space (outside the boundary of a component
        # whose boundary triangle treats as a hole's exterior, e.g. between components).
        cen = verts[tris].mean(axis=1)
        tri_comp = pmap.component_of(cen)
        tris = tris[tri_comp >= 0]
        # Components of the vertices from their triangles: Steiner points on a boundary edge may
        # test as a hair outside the free space themselves.
        vertex_comp = np.full(len(verts), -1, dtype=np.int64)
        vertex_comp[tris.ravel()] = np.repeat(tri_comp[tri_comp >= 0], 3)
        tri_pts = np.ascontiguousarray(verts[tris])
        frame = grid_frame(verts, len(tris), 1.0 / 1024)
        start, items = bucket_items(tri_pts.min(axis=1), tri_pts.max(axis=1), np.zeros((0, 4)),
                                    *frame, 0.0)
        grid = (tri_pts, start, items, *frame)
        return cls(vertices=verts, triangles=tris, num_map_vertices=pmap.num_vertices,
                   vertex_component=vertex_comp, _grid=grid)

    @property
    def steiner_points(self) -> np.ndarray:
        """CDT vertices added by the refinement."""
        return self.vertices[self.num_map_vertices:]

    def locate(self, points: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
        """Triangle index (-1 outside) and barycentric weights (n, 3) of each point."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
        return _locate(pts, *self._grid, tol)

    def lift(self, points: np.ndarray, vertex_coords: np.ndarray) -> np.ndarray:
        """Barycentric images of points given the (N, m) coordinates of the CDT vertices."""
        tri, bary = self.locate(points)
        if np.any(tri < 0):
            bad = np.flatnonzero(tri < 0).tolist()
            raise ValueError(f'points {bad} are not in any triangle of the free space')
        corners = vertex_coords[self.triangles[tri]]
        return np.einsum('nk,nkm->nm', bary, corners)


def _ring_polygon(ring):
    from shapely.geometry import Polygon
    return Polygon(ring)
