"""Small helpers on closed tours given as orders of point indices."""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ['tour_length']


def tour_length(dist: np.ndarray, order: Sequence[int] | np.ndarray) -> float:
    """
    Length of the closed tour ``order`` (back to its first point) under the matrix ``dist``.

    Parameters
    ----------
    dist : (n, n) array
        Pairwise distances.
    order : sequence of int
        Point indices in visiting order, each at most once (the closing leg is implied).

    Returns
    -------
    float
        Sum of ``dist[order[i], order[i + 1]]`` over the legs, the last one back to
        ``order[0]``; 0 for fewer than two points.

    """
    order = np.asarray(order, dtype=np.int64)
    return float(dist[order, np.roll(order, -1)].sum())
