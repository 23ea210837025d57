"""Long native loops run in chunks, so a caller can cancel them and see their progress.

The numba kernels release the GIL and know nothing of Python callbacks; :func:`run_chunked`
calls a kernel over ``[lo, hi)`` slices of its rows, sized adaptively so that each slice takes
about :data:`CHUNK_SECONDS`, and polls ``cancelled`` between slices.
"""

from __future__ import annotations

import time
from typing import Callable

from .errors import PrecomputeCancelled

#: Target wall time of one chunk (s). Cancellation must take effect within about 0.3 s even on a
#: loaded machine where a chunk runs several times slower than measured, so aim well below.
CHUNK_SECONDS = 0.05
#: Largest factor by which one chunk may be larger or smaller than the previous one (row costs
#: change gradually; a single slow chunk, e.g. a kernel's first call, must not overshoot).
MAX_CHUNK_GROWTH = 4.0

Cancelled = Callable[[], bool]
Progress = Callable[[float], None]


def check_cancelled(cancelled: Cancelled | None, what: str) -> None:
    """Raise :class:`~.errors.PrecomputeCancelled` if ``cancelled()`` says so."""
    if cancelled is not None and cancelled():
        raise PrecomputeCancelled(f'{what} cancelled')


def run_chunked(total: int, work: Callable[[int, int], None], *, what: str,
                cancelled: Cancelled | None = None, progress: Progress | None = None,
                first_chunk: int = 1) -> None:
    """Call ``work(lo, hi)`` on consecutive slices covering ``range(total)``.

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
    """
    lo = 0
    size = max(1, int(first_chunk))
    while lo < total:
        check_cancelled(cancelled, what)
        hi = min(total, lo + size)
        t0 = time.perf_counter()
        work(lo, hi)
        size = _next_size(hi - lo, time.perf_counter() - t0)
        lo = hi
        if progress is not None:
            progress(lo / total)
    check_cancelled(cancelled, what)


def run_until_done(work: Callable[[int], bool], *, what: str,
                   cancelled: Cancelled | None = None, first_chunk: int = 1024) -> None:
    """Call ``work(steps)`` until it returns True (done), for a loop of unknown length.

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
