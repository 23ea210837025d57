"""
Uniform grids over the map's bounding box: items (edges, triangles) bucketed per cell.

Both the visibility predicates (edges) and the CDT point location (triangles) use one: a cell
holds, in CSR form, every item whose bounding box meets it (and, for segments, whose line passes
within half a cell diagonal of the cell's centre).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

#: Half the diagonal of a unit cell, rounded up (sqrt(2) / 2 = 0.70711): a segment's line that
#: passes farther than this (times the cell side) from a cell's centre cannot meet the cell.
HALF_DIAGONAL = 0.7072
#: Smallest extent (m) of a degenerate (flat) point set, so the grid's cell side stays > 0.
MIN_SPAN = 1e-9


class GridFrame(NamedTuple):
    """
    A grid of ``nx`` x ``ny`` square cells of side ``h``, lower-left corner ``(x0, y0)``.

    Cell ``(i, j)`` (column, row) has the flat index ``j * nx + i``.
    """

    x0: float
    y0: float
    h: float
    nx: int
    ny: int


class ItemBoxes(NamedTuple):
    """
    Items to bucket: bounding-box corners and, for segments, their endpoints.

    (k, 2) lower and upper bounding-box corners and, for segments, (k, 4) endpoints ``ax, ay, bx,
    by`` (a (0, 4) array for items that are not segments).
    """

    lo: np.ndarray
    hi: np.ndarray
    segments: np.ndarray


def grid_frame(points: np.ndarray, cells: int, min_cell_fraction: float) -> GridFrame:
    """
    Frame of a grid of about ``cells`` square cells over the points' bounding box.

    The cell side is at least ``min_cell_fraction`` of the larger extent (bounds the grid size).
    """
    lo = points.min(axis=0)
    span = np.maximum(np.ptp(points, axis=0), MIN_SPAN)
    h = float(max(math.sqrt(span[0] * span[1] / max(cells, 1)), span.max() * min_cell_fraction))
    return GridFrame(float(lo[0]), float(lo[1]), h, int(span[0] / h) + 1, int(span[1] / h) + 1)


@nb.njit(cache=True, nogil=True)
def _cell_range(lo, hi, margin, frame):
    """Inclusive cell index ranges ``i0, i1, j0, j1`` of a box widened by ``margin``."""
    i0 = min(max(int((lo[0] - margin - frame.x0) / frame.h), 0), frame.nx - 1)
    i1 = min(max(int((hi[0] + margin - frame.x0) / frame.h), 0), frame.nx - 1)
    j0 = min(max(int((lo[1] - margin - frame.y0) / frame.h), 0), frame.ny - 1)
    j1 = min(max(int((hi[1] + margin - frame.y0) / frame.h), 0), frame.ny - 1)
    return i0, i1, j0, j1


@nb.njit(cache=True, nogil=True)
def _meets_line(seg, i, j, frame, margin):
    """Return False if the line through ``seg`` passes too far from cell (i, j) to meet it."""
    ax, ay = seg[0], seg[1]
    ex, ey = seg[2] - ax, seg[3] - ay
    el = math.hypot(ex, ey)
    if el == 0.0:
        return True
    cx = frame.x0 + (i + 0.5) * frame.h
    cy = frame.y0 + (j + 0.5) * frame.h
    return abs(ex * (cy - ay) - ey * (cx - ax)) / el <= frame.h * HALF_DIAGONAL + margin


@nb.njit(cache=True, nogil=True)
def bucket_kernel(items, frame, margin):
    """
    CSR ``(start, items)`` of the items whose box (widened by ``margin``) meets each cell.

    Segments (``items.segments`` not empty) skip the cells of their box that their line
    passes too far from. Items are listed in increasing order within each cell.
    """
    k = items.lo.shape[0]
    segments = items.segments.shape[0] > 0
    cells = frame.nx * frame.ny
    start = np.zeros(cells + 1, dtype=np.int64)
    out = np.empty(0, dtype=np.int64)
    for pass_ in range(2):
        fill = start.copy()
        if pass_ == 1:
            out = np.empty(start[-1], dtype=np.int64)
        for e in range(k):
            i0, i1, j0, j1 = _cell_range(items.lo[e], items.hi[e], margin, frame)
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    if segments and not _meets_line(items.segments[e], i, j, frame, margin):
                        continue
                    c = j * frame.nx + i
                    if pass_ == 0:
                        start[c + 1] += 1
                    else:
                        out[fill[c]] = e
                        fill[c] += 1
        if pass_ == 0:
            for c in range(cells):
                start[c + 1] += start[c]
    return start, out


def bucket_items(lo: np.ndarray, hi: np.ndarray, seg: np.ndarray, x0: float, y0: float,
                 h: float, nx: int, ny: int, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """
    CSR ``(start, items)`` of the items whose box meets each cell of the grid.

    The box is ``lo``-``hi`` widened by ``margin``; the grid is ``x0, y0, h, nx, ny`` (a
    :class:`GridFrame`, unpacked).

    Parameters
    ----------
    lo, hi:
        (k, 2) bounding-box corners of the items.
    seg:
        (k, 4) segment endpoints when the items are segments (cells far from the segment's
        line are skipped), else a (0, 4) array.
    x0, y0, h, nx, ny:
        The grid: its lower-left corner, cell size and cell counts (a :class:`GridFrame`).
    margin:
        Widening of every box (and of the line test), in map units.

    Returns
    -------
    start, items:
        ``items[start[c]:start[c + 1]]`` are the items of cell ``c`` (int64, increasing).

    """
    frame = GridFrame(float(x0), float(y0), float(h), int(nx), int(ny))
    if not (frame.h > 0 and frame.nx >= 1 and frame.ny >= 1):
        raise ValueError(f'invalid grid frame {frame}')
    boxes = ItemBoxes(np.ascontiguousarray(lo, dtype=np.float64).reshape(-1, 2),
                      np.ascontiguousarray(hi, dtype=np.float64).reshape(-1, 2),
                      np.ascontiguousarray(seg, dtype=np.float64).reshape(-1, 4))
    if len(boxes.segments) and len(boxes.segments) != len(boxes.lo) or \
            len(boxes.hi) != len(boxes.lo):
        raise ValueError('lo, hi (and seg, if given) must have one row per item')
    if not (np.all(np.isfinite(boxes.lo)) and np.all(np.isfinite(boxes.hi))
            and np.all(np.isfinite(boxes.segments))):
        raise ValueError('item boxes must be finite')
    return bucket_kernel(boxes, frame, float(margin))
