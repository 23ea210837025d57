"""Uniform grids over the map's bounding box: items (edges, triangles) bucketed per cell.

Both the visibility predicates (edges) and the CDT point location (triangles) use one: a cell
holds, in CSR form, every item whose bounding box meets it (and, for segments, whose line passes
within half a cell diagonal of the cell's centre).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


def grid_frame(points: np.ndarray, cells: int, min_cell_fraction: float) -> tuple:
    """``(x0, y0, h, nx, ny)`` of a grid of about ``cells`` square cells over the points.

    The cell side is at least ``min_cell_fraction`` of the larger extent (bounds the grid size).
    """
    lo = points.min(axis=0)
    span = np.maximum(np.ptp(points, axis=0), 1e-9)
    h = float(max(math.sqrt(span[0] * span[1] / max(cells, 1)), span.max() * min_cell_fraction))
    return float(lo[0]), float(lo[1]), h, int(span[0] / h) + 1, int(span[1] / h) + 1


@nb.njit(cache=True)
def bucket_items(lo, hi, seg, gx0, gy0, h, nx, ny, margin):
    """CSR ``(start, items)`` of the items whose box ``lo``-``hi`` (widened by margin) meets
    each cell; with ``seg`` (k, 4) segment endpoints, cells far from the segment are skipped."""
    k = lo.shape[0]
    segments = seg.shape[0] > 0
    half_diag = h * 0.7072 + margin
    counts = np.zeros(nx * ny + 1, dtype=np.int64)
    items = np.empty(0, dtype=np.int64)
    for pass_ in range(2):
        fill = counts.copy()
        if pass_ == 1:
            items = np.empty(counts[-1], dtype=np.int64)
        for e in range(k):
            i0 = min(max(int((lo[e, 0] - margin - gx0) / h), 0), nx - 1)
            i1 = min(max(int((hi[e, 0] + margin - gx0) / h), 0), nx - 1)
            j0 = min(max(int((lo[e, 1] - margin - gy0) / h), 0), ny - 1)
            j1 = min(max(int((hi[e, 1] + margin - gy0) / h), 0), ny - 1)
            if segments:
                ax, ay = seg[e, 0], seg[e, 1]
                ex, ey = seg[e, 2] - ax, seg[e, 3] - ay
                el = math.hypot(ex, ey)
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    if segments and el > 0:
                        cx = gx0 + (i + 0.5) * h
                        cy = gy0 + (j + 0.5) * h
                        if abs(ex * (cy - ay) - ey * (cx - ax)) / el > half_diag:
                            continue
                    c = j * nx + i
                    if pass_ == 0:
                        counts[c + 1] += 1
                    else:
                        items[fill[c]] = e
                        fill[c] += 1
        if pass_ == 0:
            for c in range(nx * ny):
                counts[c + 1] += counts[c]
    return counts, items
