"""
Warm start: compile (or load) every numba kernel before the first real request.

The kernels are compiled with ``cache=True``: numba stores the machine code on disk and a new
process loads it instead of compiling again (a few tenths of a second instead of 10-20 s). The
files go to the first writable place of:

1. ``$NUMBA_CACHE_DIR/<folder>_<hash>/`` when ``NUMBA_CACHE_DIR`` is set;
2. ``__pycache__/`` next to each source file (an editable or user install);
3. ``$XDG_CACHE_HOME/numba/<folder>_<hash>/`` (default ``~/.cache/numba``), used when the
   install location is read-only (for example a colcon install into ``/opt``).

Entries are keyed on the source file's content, the kernel's signature, the numba version and
the CPU, so a changed source or an upgraded numba compiles again and never loads stale code.

:func:`warm_up` runs a tiny precompute with every embedding method, a plan and a three-robot
fleet plan in every refine mode, a round trip through the precompute cache and an
occupancy-grid conversion, so every kernel is compiled (first time) or loaded (afterwards)
with the argument types real use gives it. The
console script ``tsp_mds_warmup`` (also ``python -m tsp_mds_planner.tools.warmup``) runs it once;
the set-up script calls it after installing and the node calls it at start, in the background.
"""

from __future__ import annotations

import argparse
import contextlib
from dataclasses import dataclass
import os
import sys
import tempfile
import threading
import time
from typing import Callable, Iterator, Sequence

import numpy as np

from ..cache import PrecomputeCache
from ..embedding import warm_up_epoch_driver
from ..errors import Cancelled, PrecomputeCancelled
from ..io.occupancy_grid import grid_to_polygons
from ..ordering.construction import greedy_edge_tour, nearest_neighbour_tour
from ..ordering.local_search import nearest_neighbours
from ..params import MapParams, MDS_METHODS, REFINE_MODES, SolverParams
from ..planner import build_map, TourPlanner

#: Tiny map of the warm-up: a 10 m square with an L-shaped and a square obstacle, so the
#: visibility graph has reflex vertices, blocked and free sight lines, and bent geodesics.
WARM_UP_BOUNDARY = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
WARM_UP_OBSTACLES = (
    np.array([[2.0, 2.0], [6.0, 2.0], [6.0, 3.0], [3.0, 3.0], [3.0, 6.0], [2.0, 6.0]]),
    np.array([[6.5, 6.5], [8.0, 6.5], [8.0, 8.0], [6.5, 8.0]]),
)
#: Goals of the warm-up plans: more than 3 (smaller requests skip the local search) and on
#: both sides of the obstacles.
WARM_UP_GOALS = np.array([[1.0, 1.0], [9.0, 1.0], [9.0, 9.0], [1.0, 9.0], [4.0, 4.0],
                          [5.0, 8.0], [9.0, 5.0], [1.0, 5.0], [5.0, 1.0], [7.2, 9.3],
                          [4.5, 5.5], [8.8, 3.0]])
#: Starts of the warm-up fleet (three robots; reversed, the fixed ends).
WARM_UP_STARTS = np.array([[0.5, 0.5], [9.5, 9.5], [5.0, 9.5]])
#: Few MDS iterations: the warm-up needs every kernel called, not a converged embedding.
WARM_UP_MDS_ITER = 20
#: Occupancy-grid cells (row 0 at the origin): a free room with a wall, a one-cell speck (a
#: hole below ``min_obstacle_area``, so the speck-removal pass runs), a diagonal pinch (two free
#: cells touching at a corner only) and a free island cut off from the room.
WARM_UP_GRID = np.array([
    [100, 100, 100, 100, 100, 100, 100, 100, 100, 100],
    [100, 0, 0, 0, 0, 0, 0, 0, 0, 100],
    [100, 0, 100, 0, 0, 0, 0, 0, 0, 100],
    [100, 0, 0, 0, 100, 100, 100, 0, 0, 100],
    [100, 0, 0, 0, 100, -1, 100, 0, 0, 100],
    [100, 0, 0, 0, 100, 100, 100, 0, 0, 100],
    [100, 0, 0, 0, 0, 0, 0, 0, 100, 100],
    [100, 0, 0, 0, 0, 0, 0, 100, 0, 100],
    [100, 100, 100, 100, 100, 100, 100, 100, 100, 100],
    [100, 0, 0, 100, 100, 100, 100, 100, 100, 100],
], dtype=np.int8)
#: Grid cell size (m) of the warm-up grid; the speck (one cell) is below ``min_obstacle_area``.
WARM_UP_GRID_RESOLUTION = 0.5
WARM_UP_MIN_OBSTACLE_AREA = 0.3

# __package__, not __name__: the latter is '__main__' under ``python -m``.
_PACKAGE = __package__.split('.')[0]


@dataclass(frozen=True)
class WarmUpReport:
    """
    What :func:`warm_up` did.

    Attributes
    ----------
    seconds:
        Wall time of the warm-up.
    compiled:
        Kernels compiled in this call (``module.function(argument types)``): not found in
        the on-disk cache (first run, changed source, other numba version or CPU).
    loaded:
        Kernel signatures loaded from the on-disk cache in this call (0 when all were in
        memory already, or all compiled).
    cache_dirs:
        Directories the package's kernels are cached in.

    """

    seconds: float
    compiled: tuple[str, ...]
    loaded: int
    cache_dirs: tuple[str, ...]

    def summary(self) -> str:
        """One line: what was compiled or loaded, how long it took, where the cache lives."""
        if self.compiled:
            what = f'compiled {len(self.compiled)} numba kernel signatures into the disk cache'
        elif self.loaded:
            what = f'loaded {self.loaded} numba kernel signatures from the disk cache'
        else:
            what = 'every numba kernel was in memory already'
        if not self.cache_dirs:
            where = 'no writable cache directory: set NUMBA_CACHE_DIR'
        elif len(self.cache_dirs) == 1:
            where = self.cache_dirs[0]
        else:
            where = f'{len(self.cache_dirs)} folders under {os.path.commonpath(self.cache_dirs)}'
        return f'warm-up: {what} in {self.seconds:.1f} s ({where})'


def package_kernels() -> list:
    """Return the numba dispatchers of the package's imported modules (one per jitted function)."""
    from numba.core.dispatcher import Dispatcher

    found = {}
    for name, module in list(sys.modules.items()):
        if module is None or not (name == _PACKAGE or name.startswith(_PACKAGE + '.')):
            continue
        for value in list(vars(module).values()):
            if isinstance(value, Dispatcher) and value.py_func.__module__ == name:
                found[id(value)] = value
    return list(found.values())


def kernel_cache_dirs() -> tuple[str, ...]:
    """Directories numba uses for the package's on-disk kernel cache, sorted."""
    dirs = set()
    for kernel in package_kernels():
        path = kernel.stats.cache_path
        if path:
            dirs.add(str(path))
    return tuple(sorted(dirs))


@contextlib.contextmanager
def record_compilations() -> Iterator[list[str]]:
    """
    Collect the package's numba compilations (cache misses) in the block as ``f(types)``.

    Loads from the on-disk cache are not compilations and are not listed, nor are numba's own
    helpers compiled along with a kernel. The listener is process-wide: compilations of other
    threads during the block are listed too.
    """
    from numba.core import event

    compiled: list[str] = []

    class _Listener(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            dispatcher = ev.data['dispatcher']
            func = dispatcher.py_func
            # numba's generated functions (a StructRef's constructor) have no module; the
            # implementations an ``overload`` returns are local functions, compiled with the
            # kernel that calls them.
            if (not (func.__module__ or '').startswith(_PACKAGE + '.')
                    or '<locals>' in func.__qualname__):
                return
            types = ', '.join(str(t) for t in ev.data['args'])
            compiled.append(f'{func.__module__}.{func.__qualname__}({types})')

        def on_end(self, ev: event.Event) -> None:
            pass

    with event.install_listener('numba:compile', _Listener()):
        yield compiled


def _check(cancelled: Callable[[], bool] | None) -> None:
    if cancelled is not None and cancelled():
        raise PrecomputeCancelled('warm-up cancelled')


def _exercise(cancelled: Callable[[], bool] | None) -> None:
    """
    Call every kernel with the argument types the precompute, plans and grids use.

    In the order of a default first request (precompute with the default embedding method,
    then a plan in the default refine mode), so a request that arrives during a cold warm-up
    in another thread waits for little more than what it needs itself.
    """
    methods = sorted(MDS_METHODS, key=lambda m: m != MapParams().mds_method)
    modes = sorted(REFINE_MODES, key=lambda m: m != SolverParams().refine)
    planner = _precompute(methods[0], cancelled)
    for mode in modes:
        planner.plan(WARM_UP_GOALS, SolverParams(refine=mode, seed=0), cancelled=cancelled)
        _check(cancelled)
    # The fleet kernels (the rings of the SOM, the search over routes), every refine mode.
    for mode in modes:
        planner.plan_fleet(WARM_UP_GOALS, WARM_UP_STARTS, SolverParams(refine=mode, seed=0),
                           end_modes=('closed', 'open', 'fixed'), ends=WARM_UP_STARTS[::-1],
                           cancelled=cancelled)
        _check(cancelled)
    # A planner loaded from the precompute cache rebuilds parts of the metric from the file.
    with tempfile.TemporaryDirectory(prefix='tsp_mds_warmup_') as tmp:
        cache = PrecomputeCache(tmp)
        cache.save(planner)
        loaded = cache.load(planner.map, planner.params)
        if loaded is not None:
            loaded.plan(WARM_UP_GOALS, SolverParams(seed=0), cancelled=cancelled)
    _check(cancelled)
    polygons = grid_to_polygons(WARM_UP_GRID, WARM_UP_GRID_RESOLUTION,
                                min_obstacle_area=WARM_UP_MIN_OBSTACLE_AREA, cancelled=cancelled)
    build_map(polygons.boundary, polygons.obstacles, cancelled=cancelled)
    _check(cancelled)
    # The initial tours the benchmark compares with the SOM's.
    dist = planner.metric.distance_matrix(planner.metric.point_set(WARM_UP_GOALS))
    nearest_neighbour_tour(dist)
    greedy_edge_tour(dist, nearest_neighbours(dist, SolverParams().geodesic_neighbours))
    _check(cancelled)
    for method in methods[1:]:
        _precompute(method, cancelled)
    # Large components' sparse SGD runs an epoch per call; the warm-up map is too small.
    warm_up_epoch_driver()


def _precompute(method: str, cancelled: Callable[[], bool] | None) -> TourPlanner:
    params = MapParams(mds_method=method, mds_max_iter=WARM_UP_MDS_ITER)
    planner = TourPlanner.from_rings(WARM_UP_BOUNDARY, WARM_UP_OBSTACLES, params,
                                     cancelled=cancelled)
    _check(cancelled)
    return planner


def warm_up(*, cancelled: Callable[[], bool] | None = None) -> WarmUpReport:
    """
    Compile or load every numba kernel of the package, with the signatures real use needs.

    Idempotent: in a process that has run it, a second call finds every kernel in memory,
    compiles nothing and takes a few hundredths of a second. The first call in a process with
    the on-disk cache present loads the kernels (about a second); without it, compiles them
    and fills the cache (10-30 s).

    Parameters
    ----------
    cancelled:
        Polled between the steps (each compiles at most a few kernels: a compilation itself
        cannot be interrupted); when it returns True the warm-up stops with
        :class:`~tsp_mds_planner.errors.PrecomputeCancelled`. Kernels compiled so far stay
        compiled and cached.

    Returns
    -------
    WarmUpReport
        Time taken, the kernels compiled (empty when all came from the cache) and where the
        cache lives.

    """
    t0 = time.perf_counter()
    _check(cancelled)
    before = _signatures_in_memory()
    with record_compilations() as compiled:
        _exercise(cancelled)
    # Compiled signatures are in memory too (with the nested kernels they compiled).
    loaded = max(0, _signatures_in_memory() - before - len(compiled))
    return WarmUpReport(seconds=time.perf_counter() - t0, compiled=tuple(compiled),
                        loaded=loaded, cache_dirs=kernel_cache_dirs())


def _signatures_in_memory() -> int:
    return sum(len(kernel.overloads) for kernel in package_kernels())


def start_warm_up(on_done: Callable[[WarmUpReport], None] | None = None,
                  on_error: Callable[[BaseException], None] | None = None, *,
                  cancelled: Callable[[], bool] | None = None) -> threading.Thread:
    """
    Run :func:`warm_up` in a daemon thread and return the started thread.

    A request that needs a kernel the thread is compiling or loading waits for it (numba's
    compiler lock); it never compiles it twice. ``on_done(report)`` or ``on_error(exception)``
    is called from the thread (a cancelled warm-up calls neither).
    """
    def run() -> None:
        try:
            report = warm_up(cancelled=cancelled)
        except Cancelled:  # between steps, or inside a warm-up plan (PlanCancelled)
            return
        except Exception as err:  # noqa: B902 - reported; the first request compiles instead
            if on_error is not None:
                on_error(err)
            return
        if on_done is not None:
            on_done(report)

    thread = threading.Thread(target=run, name='tsp_mds_warmup', daemon=True)
    thread.start()
    return thread


def build_parser() -> argparse.ArgumentParser:
    """Return the ``tsp_mds_warmup`` argument parser."""
    p = argparse.ArgumentParser(
        prog='tsp_mds_warmup',
        description="Compile every numba kernel of tsp_mds_planner into numba's on-disk cache "
                    '(or load it from there), so no request pays for compilation. The cache '
                    'goes to $NUMBA_CACHE_DIR if set, else __pycache__ beside the sources, else '
                    '(read-only install) ~/.cache/numba.')
    p.add_argument('--check', action='store_true',
                   help='exit with code 1 if any kernel had to be compiled (cache missing or '
                        'stale), listing them')
    p.add_argument('--quiet', action='store_true', help='print nothing on success')
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``tsp_mds_warmup``: run :func:`warm_up` and print its summary."""
    args = build_parser().parse_args(argv)
    report = warm_up()
    if args.check and report.compiled:
        print(report.summary(), file=sys.stderr)
        for name in report.compiled:
            print(f'  compiled: {name}', file=sys.stderr)
        return 1
    if not args.quiet:
        print(report.summary())
    return 0


if __name__ == '__main__':
    sys.exit(main())
