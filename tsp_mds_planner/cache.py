"""A persistent cache of per-map precomputes (geodesic metric, embedding, CDT) in ``.npz`` files.

ROS-free. :class:`PrecomputeCache` stores the arrays of a :class:`~.planner.TourPlanner` that
are expensive to compute (the all-pairs shortest paths between reflex vertices, the CDT with its
point-location grid, the embedded vertex coordinates) in ``<directory>/<key>.npz``; the cheap
parts (the :class:`~.polygon_map.PolygonMap`, the edge grid of the visibility index) are rebuilt
from the map on load.

The key is the SHA-256 of a format version, the field names of the stored classes, the map's
free-space rings (after union, clipping and inflation, as the precompute sees them) and every
:class:`~.params.MapParams` field, so a different map or map parameter never hits a stale
entry. Writes are atomic (a temporary file in the same directory, then :func:`os.replace`), so a
crash or a concurrent writer never leaves a half-written entry under the final name. A file that
cannot be read, or that does not belong to the requested map (corrupt, truncated, from another
format version), is reported through ``warn`` and ignored; the caller recomputes and
overwrites it. The directory keeps at most ``max_entries`` entries (least recently used go).

Bump :data:`FORMAT_VERSION` whenever the stored arrays or their meaning change.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
import os
from pathlib import Path
import tempfile
import time
from typing import Callable

import numpy as np

from .embedding import Embedding
from .metric.geodesic import GeodesicMetric
from .params import MapParams
from .planner import TourPlanner
from .geometry.polygon_map import PolygonMap
from .triangulation import Triangulation
from .geometry.visibility import VisibilityIndex

_LOG = logging.getLogger(__name__)

#: Version of the file layout; part of the key.
FORMAT_VERSION = 1
#: Default cache directory (``~`` is expanded); the node's ``cache_dir`` parameter.
DEFAULT_CACHE_DIR = '~/.cache/tsp_mds_planner'
#: Environment variable that overrides :data:`DEFAULT_CACHE_DIR` (tests point it at a tmp dir).
CACHE_DIR_ENV = 'TSP_MDS_PLANNER_CACHE_DIR'

_GRID_ARRAYS = ('grid_tri_pts', 'grid_start', 'grid_items')
_GRID_SCALARS = ('grid_x0', 'grid_y0', 'grid_h', 'grid_nx', 'grid_ny')


def default_cache_dir() -> str:
    """Return ``$TSP_MDS_PLANNER_CACHE_DIR`` if set, else :data:`DEFAULT_CACHE_DIR`."""
    return os.environ.get(CACHE_DIR_ENV) or DEFAULT_CACHE_DIR


#: Modules whose code determines the precomputed arrays: a change to any of them (a new release,
#: a local edit) must not load entries written by the old code.
_PRECOMPUTE_MODULES = ('geometry/polygon_map.py', 'geometry/visibility.py',
                       'geometry/uniform_grid.py', 'metric/geodesic.py', 'triangulation.py',
                       'embedding.py', 'planner.py')


@functools.lru_cache(maxsize=1)
def _code_digest() -> str:
    digest = hashlib.sha256()
    for name in _PRECOMPUTE_MODULES:
        digest.update((Path(__file__).parent / name).read_bytes())
    return digest.hexdigest()[:16]


def _schema() -> str:
    names = [f'{cls.__name__}({",".join(f.name for f in dataclasses.fields(cls))})'
             for cls in (TourPlanner, GeodesicMetric, Triangulation, Embedding)]
    return ';'.join(names) + f';code {_code_digest()}'


def cache_key(pmap: PolygonMap, params: MapParams) -> str:
    """SHA-256 hex key of a map's precompute: format, schema, free-space rings, map params."""
    digest = hashlib.sha256()
    digest.update(f'tsp_mds_planner precompute v{FORMAT_VERSION}\n{_schema()}\n'.encode())
    digest.update(json.dumps(params.as_dict(), sort_keys=True).encode())
    for ring in pmap.rings:
        arr = np.ascontiguousarray(ring, dtype='<f8')
        digest.update(f'\nring {arr.shape[0]}\n'.encode())
        digest.update(arr.tobytes())
    # The component structure is implied by the rings, but costs nothing to pin.
    digest.update(np.ascontiguousarray(pmap.component_of_vertex, dtype='<i8').tobytes())
    return digest.hexdigest()


class CacheEntryError(ValueError):
    """A cache file is unreadable or does not belong to the requested map."""


class PrecomputeCache:
    """Precomputes of maps saved as ``.npz`` files in one directory.

    Parameters
    ----------
    directory:
        Where the entries live (``~`` is expanded; created on the first save).
    max_entries:
        Keep at most this many entries; the least recently used are deleted after a save.
    warn:
        Called with a one-line message for every problem (unreadable or foreign file, failed
        write); default: the module logger's ``warning``.
    """

    def __init__(self, directory: str | os.PathLike, *, max_entries: int = 16,
                 warn: Callable[[str], None] | None = None) -> None:
        """Create a cache over ``directory`` (nothing is touched until a load or save)."""
        self.directory = Path(os.path.expanduser(os.fspath(directory)))
        self.max_entries = int(max_entries)
        self._warn = warn if warn is not None else _LOG.warning

    def path(self, pmap: PolygonMap, params: MapParams) -> Path:
        """Return the file the precompute of ``pmap`` with ``params`` is stored in."""
        return self.directory / f'{cache_key(pmap, params)}.npz'

    # ------------------------------------------------------------------ load
    def load(self, pmap: PolygonMap, params: MapParams) -> TourPlanner | None:
        """Return the cached precompute of the map, or None (missing, corrupt or foreign).

        The returned planner's ``timings`` is ``{'cache_load': seconds}``.
        """
        t0 = time.perf_counter()
        key = cache_key(pmap, params)
        path = self.directory / f'{key}.npz'
        if not path.is_file():
            return None
        try:
            planner = _planner_from_file(path, key, pmap, params)
        except Exception as err:  # noqa: B902 - any unreadable file is a cache miss
            self._warn(f'ignoring precompute cache file {path}: {err}; recomputing')
            return None
        try:
            os.utime(path)  # least recently used pruning
        except OSError:
            pass
        planner.timings['cache_load'] = time.perf_counter() - t0
        return planner

    # ------------------------------------------------------------------ save
    def save(self, planner: TourPlanner) -> Path | None:
        """Store a planner's precompute atomically; return its path (None if writing failed)."""
        key = cache_key(planner.map, planner.params)
        path = self.directory / f'{key}.npz'
        tmp_name = None
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp_name = tempfile.mkstemp(prefix=f'.{key[:16]}-', suffix='.tmp',
                                            dir=self.directory)
            with os.fdopen(fd, 'wb') as out:
                np.savez(out, **_planner_arrays(planner, key))
                out.flush()
                os.fsync(out.fileno())
            os.replace(tmp_name, path)
            tmp_name = None
        except Exception as err:  # noqa: B902 - a failed write must not stop the caller
            self._warn(f'could not write precompute cache file {path}: {err}')
            return None
        finally:
            if tmp_name is not None:
                try:
                    os.unlink(tmp_name)
                except OSError:
                    pass
        self._prune(keep=path)
        return path

    def _prune(self, keep: Path) -> None:
        try:
            entries = sorted(self.directory.glob('*.npz'), key=lambda p: p.stat().st_mtime,
                             reverse=True)
            for old in [p for p in entries if p != keep][max(self.max_entries - 1, 0):]:
                old.unlink()
        except OSError as err:
            self._warn(f'could not prune the precompute cache in {self.directory}: {err}')


def _planner_arrays(planner: TourPlanner, key: str) -> dict[str, np.ndarray]:
    metric, tri = planner.metric, planner.triangulation
    tri_pts, start, items, x0, y0, h, nx, ny = tri._grid
    return {
        'format_version': np.array(FORMAT_VERSION),
        'key': np.array(key),
        'reflex': np.asarray(metric.reflex, dtype=np.int64),
        'reflex_dist': np.asarray(metric.reflex_dist, dtype=np.float64),
        'reflex_pred': np.asarray(metric.reflex_pred, dtype=np.int32),
        'num_graph_edges': np.array(metric.num_graph_edges),
        'tri_vertices': tri.vertices, 'tri_triangles': tri.triangles,
        'tri_num_map_vertices': np.array(tri.num_map_vertices),
        'tri_vertex_component': tri.vertex_component,
        'grid_tri_pts': tri_pts, 'grid_start': start, 'grid_items': items,
        'grid_x0': np.array(x0), 'grid_y0': np.array(y0), 'grid_h': np.array(h),
        'grid_nx': np.array(nx), 'grid_ny': np.array(ny),
        'vertex_coords': planner.vertex_coords,
        'stress': np.array([e.stress for e in planner.embeddings], dtype=np.float64),
        'iterations': np.array([e.iterations for e in planner.embeddings], dtype=np.int64),
        'precompute_timings': np.array(json.dumps(planner.timings)),
    }


def _require(condition: bool, problem: str) -> None:
    if not condition:
        raise CacheEntryError(problem)


def _planner_from_file(path: Path, key: str, pmap: PolygonMap,
                       params: MapParams) -> TourPlanner:
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    _require('format_version' in arrays and int(arrays['format_version']) == FORMAT_VERSION,
             'not a precompute cache file of format version '
             f'{FORMAT_VERSION}')
    _require(str(arrays.get('key')) == key, 'it belongs to another map or map parameters')
    reflex = arrays['reflex'].astype(np.int64)
    _require(np.array_equal(reflex, np.flatnonzero(pmap.is_reflex)), 'reflex vertices differ')
    r = len(reflex)
    dist = np.ascontiguousarray(arrays['reflex_dist'], dtype=np.float64)
    pred = np.ascontiguousarray(arrays['reflex_pred'], dtype=np.int32)
    _require(dist.shape == (r, r) and pred.shape == (r, r), 'shortest-path arrays have the '
             'wrong shape')
    verts = np.ascontiguousarray(arrays['tri_vertices'], dtype=np.float64)
    tris = np.ascontiguousarray(arrays['tri_triangles'], dtype=np.int64)
    comp = np.ascontiguousarray(arrays['tri_vertex_component'], dtype=np.int64)
    v = pmap.num_vertices
    _require(int(arrays['tri_num_map_vertices']) == v and len(verts) >= v
             and np.array_equal(verts[:v], pmap.vertices), 'CDT vertices differ from the map')
    _require(tris.ndim == 2 and tris.shape[1] == 3 and len(tris) > 0
             and tris.min() >= 0 and tris.max() < len(verts), 'CDT triangles are invalid')
    _require(comp.shape == (len(verts),), 'vertex components have the wrong shape')
    coords = np.ascontiguousarray(arrays['vertex_coords'], dtype=np.float64)
    _require(coords.shape == (len(verts), params.embedding_dim),
             'embedded coordinates have the wrong shape')
    stress, iterations = arrays['stress'], arrays['iterations']
    ncomp = len(pmap.components)
    _require(stress.shape == (ncomp,) and iterations.shape == (ncomp,),
             'one embedding per free-space component expected')
    for name in ('reflex_dist', 'tri_vertices', 'vertex_coords', *_GRID_ARRAYS[:1]):
        values = arrays[name]
        _require(not np.any(np.isnan(values)), f'{name} holds NaN')
    grid = (np.ascontiguousarray(arrays['grid_tri_pts'], dtype=np.float64),
            np.ascontiguousarray(arrays['grid_start'], dtype=np.int64),
            np.ascontiguousarray(arrays['grid_items'], dtype=np.int64),
            float(arrays['grid_x0']), float(arrays['grid_y0']), float(arrays['grid_h']),
            int(arrays['grid_nx']), int(arrays['grid_ny']))
    _require(grid[0].shape == (len(tris), 3, 2)
             and grid[1].shape == (grid[6] * grid[7] + 1,)
             and len(grid[2]) == grid[1][-1] and (len(grid[2]) == 0 or (
                 grid[2].min() >= 0 and grid[2].max() < len(tris))),
             'point-location grid is inconsistent')

    metric = GeodesicMetric(map=pmap, index=VisibilityIndex.build(pmap), reflex=reflex,
                            reflex_dist=dist, reflex_pred=pred,
                            num_graph_edges=int(arrays['num_graph_edges']), timings={})
    triangulation = Triangulation(vertices=verts, triangles=tris, num_map_vertices=v,
                                  vertex_component=comp, _grid=grid)
    embeddings = tuple(
        Embedding(coords=coords[comp == c], stress=float(stress[c]),
                  iterations=int(iterations[c]))
        for c in range(ncomp))
    return TourPlanner(map=pmap, params=params, metric=metric, triangulation=triangulation,
                       vertex_coords=coords, embeddings=embeddings, timings={})
