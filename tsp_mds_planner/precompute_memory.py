"""
How much memory a map's precompute needs, estimated before the heavy stages run.

The one array that grows with the square of the map is the table of shortest distances between
the reflex vertices (6 bytes a pair, see :class:`~tsp_mds_planner.metric.geodesic.ReflexTable`);
everything else (the visibility graph and lists, the pivot rows, the sparse-stress terms, the
CDT) grows linearly with the vertices. The full-stress methods (``mds_method`` ``sgd`` and
``smacof``) hold V x V matrices of their largest component as well. So, in bytes above the
process's own (interpreter, libraries and kernels: about 200 MiB)::

    estimate = 6 R^2 + (PER_VERTEX + PER_VERTEX_PIVOT * mds_pivots) V + FIXED
               [+ FULL_STRESS_BYTES n_max^2 for sgd and smacof]

for V free-space vertices, R of them reflex, and n_max vertices in the largest component.
The coefficients are fitted to the peak resident memory of fresh processes (``tsp_mds_benchmark
--scaling``, whose table compares the estimate with each measured peak). The estimate is per
map: the node holds the map in service and the one being prepared, so two large maps can be in
memory at once.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .errors import InvalidMapError
from .geometry.polygon_map import PolygonMap
from .params import MapParams

#: Bytes a pair of reflex vertices costs (float32 distance and int16 correction).
TABLE_BYTES_PER_PAIR = 6
#: Bytes per free-space vertex besides the table (visibility lists, CDT, the local pairs, the
#: stress sample and the terms' bookkeeping), and per vertex and pivot (pivot rows, 8 bytes, and
#: sparse-stress terms, 12 bytes, with their temporaries).
PER_VERTEX = 4000
PER_VERTEX_PIVOT = 64
#: Bytes of fixed overhead of a precompute (work buffers, chunk results).
FIXED = 32 * 2**20
#: Bytes per pair of vertices of the largest component of the full-stress methods (the
#: distance matrix, SGD's packed terms or SMACOF's weights, and a symmetric copy).
FULL_STRESS_BYTES = 24

MIB = 2**20


class MemoryEstimate(NamedTuple):
    """A precompute's estimated peak (bytes above the process's own) and its parts."""

    vertices: int
    reflex: int
    table_bytes: int
    total_bytes: int

    @property
    def mib(self) -> float:
        """Return the estimate in MiB."""
        return self.total_bytes / MIB


def estimate_precompute_memory(pmap: PolygonMap, params: MapParams) -> MemoryEstimate:
    """Return the memory the precompute of ``pmap`` with ``params`` needs (see the module doc)."""
    v = int(pmap.num_vertices)
    r = int(np.count_nonzero(pmap.is_reflex))
    table = TABLE_BYTES_PER_PAIR * r * r
    total = table + (PER_VERTEX + PER_VERTEX_PIVOT * params.mds_pivots) * v + FIXED
    if params.mds_method != 'sparse':
        largest = int(np.bincount(pmap.component_of_vertex).max()) if v else 0
        total += FULL_STRESS_BYTES * largest * largest
    return MemoryEstimate(vertices=v, reflex=r, table_bytes=table, total_bytes=total)


def check_precompute_memory(pmap: PolygonMap, params: MapParams) -> MemoryEstimate:
    """
    Return the estimate, after refusing a map whose estimate exceeds ``max_precompute_memory``.

    Raises
    ------
    InvalidMapError
        Naming the vertex counts, the estimate and the limit.

    """
    estimate = estimate_precompute_memory(pmap, params)
    limit = params.max_precompute_memory
    if limit and estimate.total_bytes > limit * MIB:
        raise InvalidMapError(
            f'map has {estimate.vertices} free-space vertices, {estimate.reflex} of them reflex: '
            f'its precompute needs an estimated {estimate.mib:.0f} MiB ('
            f'{estimate.table_bytes / MIB:.0f} MiB of shortest-path table, 6 bytes per pair of '
            f'reflex vertices), more than max_precompute_memory={limit} MiB')
    return estimate
