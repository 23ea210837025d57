"""Uniform-grid bucketing: every item is listed in every cell it touches."""

import numpy as np
import pytest
import shapely

from tsp_mds_planner.geometry.uniform_grid import bucket_items, grid_frame


def _cells(frame):
    x0, y0, h, nx, ny = frame
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    i, j = i.ravel(), j.ravel()
    boxes = shapely.box(x0 + i * h, y0 + j * h, x0 + (i + 1) * h, y0 + (j + 1) * h)
    return j * nx + i, boxes


def _listed(start, items):
    return {(c, int(e)) for c in range(len(start) - 1) for e in items[start[c]:start[c + 1]]}


@pytest.mark.parametrize('seed', range(4))
def test_every_box_is_in_every_cell_it_meets(seed):
    """A box item is listed in each cell its (closed) bounding box intersects."""
    rng = np.random.default_rng(seed)
    lo = rng.uniform(0, 10, (60, 2))
    hi = lo + rng.uniform(0, 3, (60, 2))
    frame = grid_frame(np.vstack([lo, hi]), 40, 1.0 / 64)
    start, items = bucket_items(lo, hi, np.zeros((0, 4)), *frame, 0.0)
    ids, cells = _cells(frame)
    boxes = shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1])
    listed = _listed(start, items)
    for e, b in enumerate(boxes):
        for c in ids[shapely.intersects(cells, b)]:
            assert (int(c), e) in listed, (e, c)


@pytest.mark.parametrize('seed', range(4))
def test_every_segment_is_in_every_cell_it_crosses(seed):
    """A segment is listed in each cell it passes through, including axis-parallel ones."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 10, (80, 2))
    b = a + rng.uniform(-4, 4, (80, 2))
    b[:10, 0] = a[:10, 0]  # vertical
    b[10:20, 1] = a[10:20, 1]  # horizontal
    frame = grid_frame(np.vstack([a, b]), 50, 1.0 / 64)
    start, items = bucket_items(np.minimum(a, b), np.maximum(a, b), np.hstack([a, b]), *frame,
                                1e-9)
    ids, cells = _cells(frame)
    listed = _listed(start, items)
    segs = shapely.linestrings(np.stack([a, b], axis=1))
    for e, s in enumerate(segs):
        for c in ids[shapely.intersects(cells, s)]:
            assert (int(c), e) in listed, (e, c)


def test_csr_is_consistent_and_sorted():
    """Start offsets are monotone, end at the item count, and items are increasing per cell."""
    rng = np.random.default_rng(7)
    lo = rng.uniform(0, 5, (30, 2))
    hi = lo + 1.0
    frame = grid_frame(np.vstack([lo, hi]), 20, 1.0 / 64)
    start, items = bucket_items(lo, hi, np.zeros((0, 4)), *frame, 0.0)
    assert start[0] == 0 and start[-1] == len(items) and np.all(np.diff(start) >= 0)
    assert len(start) == frame.nx * frame.ny + 1
    for c in range(len(start) - 1):
        assert np.all(np.diff(items[start[c]:start[c + 1]]) > 0)


def test_grid_covers_the_points_even_when_flat():
    """The frame of collinear points still has positive cells covering all points."""
    pts = np.column_stack([np.linspace(0, 7, 9), np.full(9, 2.0)])
    x0, y0, h, nx, ny = grid_frame(pts, 10, 1.0 / 64)
    assert h > 0 and nx >= 1 and ny >= 1
    assert np.all(pts[:, 0] >= x0) and np.all(pts[:, 0] <= x0 + nx * h)
    assert np.all(pts[:, 1] >= y0) and np.all(pts[:, 1] <= y0 + ny * h)


def test_bad_input_never_reaches_the_kernel():
    """Mismatched rows, non-finite boxes and invalid frames raise ValueError."""
    frame = (0.0, 0.0, 1.0, 4, 4)
    with pytest.raises(ValueError):
        bucket_items(np.zeros((3, 2)), np.ones((2, 2)), np.zeros((0, 4)), *frame, 0.0)
    with pytest.raises(ValueError):
        bucket_items(np.zeros((2, 2)), np.ones((2, 2)), np.zeros((3, 4)), *frame, 0.0)
    with pytest.raises(ValueError):
        bucket_items(np.array([[np.nan, 0]]), np.ones((1, 2)), np.zeros((0, 4)), *frame, 0.0)
    with pytest.raises(ValueError):
        bucket_items(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((0, 4)), 0.0, 0.0, 0.0, 4, 4,
                     0.0)
