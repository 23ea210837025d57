"""
A persistent cache of per-map precomputes (geodesic metric, embedding, CDT) in ``.npz`` files.

ROS-free. :class:`PrecomputeCache` keeps keys, files and atomic writes only: what is stored is
:meth:`TourPlanner.to_arrays <tsp_mds_planner.planner.TourPlanner.to_arrays>`, and loading is
:meth:`TourPlanner.from_arrays <tsp_mds_planner.planner.TourPlanner.from_arrays>`, which checks
every invariant the planner relies on (index ranges, finite values, acyclic predecessors, grid
sizes, offsets). The cheap parts (the :class:`~.geometry.polygon_map.PolygonMap`, the edge grid
of the visibility index) are rebuilt from the map on load.

The key is the SHA-256 of a format version, a digest of the precompute's code (only the code
that computes the stored arrays: editing how requests are planned does not invalidate entries),
the map's free-space rings (after union, clipping and inflation, as the precompute sees them)
and every :class:`~.params.MapParams` field, so a different map or map parameter never hits a
stale entry. Writes are atomic (a temporary file in the same directory, then
:func:`os.replace`), so a crash or a concurrent writer never leaves a half-written entry under
the final name. An entry that cannot be read, does not belong to the requested map, or fails an
invariant is reported through ``warn``, deleted and recomputed by the caller. The directory keeps
at most ``max_entries`` entries and ``max_bytes`` bytes (least recently used go first; the
temporary files of writes in progress count, those of writes killed in the middle are removed
after :data:`STALE_TMP_SECONDS`); an entry larger than ``max_bytes`` on its own is not written.

Bump :data:`FORMAT_VERSION` whenever the stored arrays or their meaning change.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import logging
import os
from pathlib import Path
import tempfile
import time
from typing import Callable

import numpy as np

from . import planner as planner_module
from .geometry.polygon_map import PolygonMap
from .params import MapParams
from .planner import TourPlanner

_LOG = logging.getLogger(__name__)

#: Version of the file layout; part of the key (3: the 6-byte reflex table with the graph
#: instead of float64 distances and int32 predecessors; the sparse embedding).
FORMAT_VERSION = 3
#: Map parameters that do not change what is stored (a limit on what may be computed), so
#: they are not part of the key.
UNKEYED_PARAMS = ('max_precompute_memory',)
#: Default cache directory (``~`` is expanded); the node's ``cache_dir`` parameter.
DEFAULT_CACHE_DIR = '~/.cache/tsp_mds_planner'
#: Environment variable that overrides :data:`DEFAULT_CACHE_DIR` (tests point it at a tmp dir).
CACHE_DIR_ENV = 'TSP_MDS_PLANNER_CACHE_DIR'
#: Default bound on the directory's total size: entries grow with the square of the reflex
#: vertices (6 bytes a pair: 0.15 GB at 5000), so a count alone does not bound the disk use.
DEFAULT_MAX_BYTES = 2 * 1024**3
#: Age (s) after which a temporary file of an unfinished write is removed by the next save's
#: pruning: a writer killed in the middle leaves one, and a live writer is far faster (a
#: 2 GB entry is written in seconds).
STALE_TMP_SECONDS = 600


def default_cache_dir() -> str:
    """Return ``$TSP_MDS_PLANNER_CACHE_DIR`` if set, else :data:`DEFAULT_CACHE_DIR`."""
    return os.environ.get(CACHE_DIR_ENV) or DEFAULT_CACHE_DIR


#: Source files whose code computes the stored arrays from the free-space rings (paths relative
#: to the package). The rings themselves are in the key, so the code that builds them (grid
#: conversion, inflation) need not be.
_PRECOMPUTE_FILES = ('geometry/polygon_map.py', 'geometry/visibility.py',
                     'geometry/expansion.py', 'geometry/pinches.py', 'geometry/limits.py',
                     'geometry/uniform_grid.py', 'geometry/rings.py', 'metric/geodesic.py',
                     'chunked.py', 'triangulation.py', 'embedding.py', 'map_embedding.py')
#: Functions of the planner module that take part in the precompute (``plan`` does not).
_PRECOMPUTE_FUNCTIONS = (TourPlanner.precompute, TourPlanner.to_arrays, TourPlanner.from_arrays,
                         planner_module.check_map_params)


@functools.lru_cache(maxsize=1)
def _code_digest() -> str:
    digest = hashlib.sha256()
    root = Path(__file__).parent
    for name in _PRECOMPUTE_FILES:
        digest.update((root / name).read_bytes())
    for function in _PRECOMPUTE_FUNCTIONS:
        digest.update(inspect.getsource(function).encode())
    return digest.hexdigest()[:16]


def cache_key(pmap: PolygonMap, params: MapParams) -> str:
    """
    SHA-256 hex key of a map's precompute.

    format, schema, free-space rings, map params (but :data:`UNKEYED_PARAMS`).
    """
    digest = hashlib.sha256()
    digest.update(f'tsp_mds_planner precompute v{FORMAT_VERSION}\ncode {_code_digest()}\n'
                  .encode())
    digest.update(json.dumps({k: v for k, v in params.as_dict().items()
                              if k not in UNKEYED_PARAMS}, sort_keys=True).encode())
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
    """
    Precomputes of maps saved as ``.npz`` files in one directory.

    Parameters
    ----------
    directory:
        Where the entries live (``~`` is expanded; created on the first save).
    max_entries, max_bytes:
        Keep at most this many entries and this many bytes; the least recently used are
        deleted after a save.
    warn:
        Called with a one-line message for every problem (unreadable or foreign file, failed
        write); default: the module logger's ``warning``.

    """

    def __init__(self, directory: str | os.PathLike, *, max_entries: int = 16,
                 max_bytes: int = DEFAULT_MAX_BYTES,
                 warn: Callable[[str], None] | None = None) -> None:
        """Create a cache over ``directory`` (nothing is touched until a load or save)."""
        self.directory = Path(os.path.expanduser(os.fspath(directory)))
        self.max_entries = int(max_entries)
        self.max_bytes = int(max_bytes)
        self._warn = warn if warn is not None else _LOG.warning

    def path(self, pmap: PolygonMap, params: MapParams) -> Path:
        """Return the file the precompute of ``pmap`` with ``params`` is stored in."""
        return self.directory / f'{cache_key(pmap, params)}.npz'

    # ------------------------------------------------------------------ load
    def load(self, pmap: PolygonMap, params: MapParams) -> TourPlanner | None:
        """
        Return the cached precompute of the map, or None (missing, corrupt or foreign).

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
            try:
                path.unlink()  # discarded: the caller recomputes and saves a good one
            except OSError:
                pass
            return None
        try:
            os.utime(path)  # least recently used pruning
        except OSError:
            pass
        planner.timings['cache_load'] = time.perf_counter() - t0
        return planner

    # ------------------------------------------------------------------ save
    def save(self, planner: TourPlanner) -> Path | None:
        """
        Store a planner's precompute atomically; return its path.

        None if it was not written: larger than ``max_bytes`` on its own, or the write failed.
        """
        key = cache_key(planner.map, planner.params)
        path = self.directory / f'{key}.npz'
        arrays = planner.to_arrays()
        size = sum(a.nbytes for a in arrays.values())
        if size > self.max_bytes:
            self._warn(f'precompute cache entry of {size / 2**20:.0f} MiB not written: more '
                       f"than the cache's {self.max_bytes / 2**20:.0f} MiB")
            return None
        tmp_name = None
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp_name = tempfile.mkstemp(prefix=f'.{key[:16]}-', suffix='.tmp',
                                            dir=self.directory)
            with os.fdopen(fd, 'wb') as out:
                np.savez(out, format_version=np.array(FORMAT_VERSION), key=np.array(key),
                         **arrays)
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
        """
        Delete stale temporary files, then the least recently used entries beyond the limits.

        Temporary files older than :data:`STALE_TMP_SECONDS` go first (a writer killed in the
        middle of a save leaves one), then the entries beyond ``max_entries`` or beyond
        ``max_bytes`` with the remaining temporary files counted.
        """
        now = time.time()
        try:
            stats = {p: p.stat() for p in self.directory.glob('*.npz')}
            pending = 0
            for tmp in self.directory.glob('.*.tmp'):
                try:
                    info = tmp.stat()
                    if now - info.st_mtime > STALE_TMP_SECONDS:
                        tmp.unlink()
                    else:
                        pending += info.st_size  # a concurrent writer's: counted, kept
                except FileNotFoundError:
                    pass  # renamed or removed meanwhile
            others = sorted((p for p in stats if p != keep), key=lambda p: -stats[p].st_mtime)
            total = pending + (stats[keep].st_size if keep in stats else 0)
            for count, old in enumerate(others, start=2):
                total += stats[old].st_size
                if count > self.max_entries or total > self.max_bytes:
                    old.unlink()
        except OSError as err:
            self._warn(f'could not prune the precompute cache in {self.directory}: {err}')


def _planner_from_file(path: Path, key: str, pmap: PolygonMap,
                       params: MapParams) -> TourPlanner:
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    version = arrays.pop('format_version', None)
    if version is None or version.shape != () or int(version) != FORMAT_VERSION:
        raise CacheEntryError(f'not a precompute cache file of format version {FORMAT_VERSION}')
    if str(arrays.pop('key', '')) != key:
        raise CacheEntryError('it belongs to another map or map parameters')
    return TourPlanner.from_arrays(arrays, pmap, params)
