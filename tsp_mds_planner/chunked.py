"""
Long native loops run in chunks, so a caller can cancel them and see their progress.

The numba kernels release the GIL and know nothing of Python callbacks; :func:`run_chunked`
calls a kernel over ``[lo, hi)`` slices of its rows, sized adaptively so that each slice takes
about :data:`CHUNK_SECONDS`, and polls ``cancelled`` between slices. With ``threads > 1`` the
slices are shared among that many threads (the kernels release the GIL, so they run on as many
cores); the calling thread polls ``cancelled`` and reports progress meanwhile. Rows must be
independent: every slice writes only its own rows.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import numba

from .errors import PrecomputeCancelled

#: Target wall time of one chunk (s). Cancellation must take effect within about 0.3 s even on a
#: loaded machine where a chunk runs several times slower than measured, so aim well below.
CHUNK_SECONDS = 0.05
#: Largest factor by which one chunk may be larger or smaller than the previous one (row costs
#: change gradually; a single slow chunk, e.g. a kernel's first call, must not overshoot).
MAX_CHUNK_GROWTH = 4.0
#: A job runs in the calling thread until it has taken this long (s); only the rest of a
#: longer one is shared among threads, whose start and hand-over cost about a millisecond.
PARALLEL_AFTER_SECONDS = 0.02

Cancelled = Callable[[], bool]
Progress = Callable[[float], None]


def check_cancelled(cancelled: Cancelled | None, what: str) -> None:
    """Raise :class:`~.errors.PrecomputeCancelled` if ``cancelled()`` says so."""
    if cancelled is not None and cancelled():
        raise PrecomputeCancelled(f'{what} cancelled')


def worker_threads() -> int:
    """
    Threads the precompute's row-parallel stages use.

    ``NUMBA_NUM_THREADS`` (default: the CPUs this process may run on), so ``NUMBA_NUM_THREADS=1``
    gives a single-core run.
    """
    return max(1, int(numba.config.NUMBA_NUM_THREADS))


def run_chunked(total: int, work: Callable[[int, int], None], *, what: str,
                cancelled: Cancelled | None = None, progress: Progress | None = None,
                first_chunk: int = 1, threads: int = 1) -> None:
    """
    Call ``work(lo, hi)`` on consecutive slices covering ``range(total)``.

    Parameters
    ----------
    total:
        Number of rows.
    work:
        Processes rows ``lo`` to ``hi - 1``; its run time should be roughly proportional to
        the number of rows.
    what:
        Name of the stage, for the cancellation message.
    cancelled:
        Polled before every slice; when it returns True, :class:`~.errors.PrecomputeCancelled`
        is raised.
    progress:
        Called with the fraction of rows done after every slice.
    first_chunk:
        Rows of the first slice.
    threads:
        Threads that run slices at the same time (1: all in the calling thread). ``work``
        must then be safe to call from several threads on disjoint rows.

    """
    lo = 0
    size = max(1, int(first_chunk))
    start = time.perf_counter()
    while lo < total:
        check_cancelled(cancelled, what)
        if threads > 1 and time.perf_counter() - start > PARALLEL_AFTER_SECONDS:
            # Worth the threads: the rest is shared among them.
            _run_threads(lo, total, work, what, cancelled, progress, size, threads)
            return
        hi = min(total, lo + size)
        t0 = time.perf_counter()
        work(lo, hi)
        size = _next_size(hi - lo, time.perf_counter() - t0)
        lo = hi
        if progress is not None:
            progress(lo / total)
    check_cancelled(cancelled, what)


def _run_threads(first: int, total: int, work: Callable[[int, int], None], what: str,
                 cancelled: Cancelled | None, progress: Progress | None, first_chunk: int,
                 threads: int) -> None:
    """
    Rows ``first..total-1`` of :func:`run_chunked` by ``threads`` workers.

    The workers take slices from a shared cursor.
    """
    lock = threading.Lock()
    state = {'next': first, 'done': first}
    stop = threading.Event()
    errors: list[BaseException] = []

    def worker() -> None:
        size = max(1, int(first_chunk))
        try:
            while not stop.is_set():
                with lock:
                    lo = state['next']
                    hi = min(total, lo + size)
                    state['next'] = hi
                if lo >= total:
                    return
                t0 = time.perf_counter()
                work(lo, hi)
                size = _next_size(hi - lo, time.perf_counter() - t0)
                with lock:
                    state['done'] += hi - lo
        except BaseException as err:  # noqa: B902 - handed to the calling thread
            errors.append(err)
            stop.set()

    pool = [threading.Thread(target=worker, name=f'{what} {i}', daemon=True)
            for i in range(min(threads, total - first))]
    for thread in pool:
        thread.start()
    try:
        while True:
            alive = [thread for thread in pool if thread.is_alive()]
            if not alive:
                break
            alive[0].join(CHUNK_SECONDS)
            if cancelled is not None and not stop.is_set() and cancelled():
                stop.set()
            if progress is not None and not stop.is_set():
                progress(state['done'] / total)
    finally:
        stop.set()
        for thread in pool:
            thread.join()
    if errors:
        raise errors[0]
    check_cancelled(cancelled, what)
    if progress is not None:
        progress(1.0)


def run_until_done(work: Callable[[int], bool], *, what: str,
                   cancelled: Cancelled | None = None, first_chunk: int = 1024) -> None:
    """
    Call ``work(steps)`` until it returns True (done), for a loop of unknown length.

    ``work`` runs at most ``steps`` steps of the loop; the steps per call are sized like the
    rows of :func:`run_chunked`, and ``cancelled`` is polled before every call (raising
    :class:`~.errors.PrecomputeCancelled`).
    """
    size = max(1, int(first_chunk))
    while True:
        check_cancelled(cancelled, what)
        t0 = time.perf_counter()
        if work(size):
            return
        size = _next_size(size, time.perf_counter() - t0)


def _next_size(size: int, seconds: float) -> int:
    """Rows or steps of the next chunk after ``size`` of them took ``seconds``."""
    factor = CHUNK_SECONDS / seconds if seconds > 0 else MAX_CHUNK_GROWTH
    factor = min(max(factor, 1.0 / MAX_CHUNK_GROWTH), MAX_CHUNK_GROWTH)
    return max(1, int(size * factor))
