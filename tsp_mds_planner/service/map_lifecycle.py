"""
The life cycle of a map message: received, unchanged, coalesced, preparing, in service.

ROS-free and thread-free: :class:`MapLifecycle` is the map side of the scheduler's state, kept
under the scheduler's lock (:class:`~.scheduler.PlannerService` runs the preparations and the
requests around it). A map message goes through these states:

- **received**: :meth:`MapLifecycle.receive` compares its content (:func:`content_digest`: the
  grid's cells, size, resolution and origin, or the rings, plus the frame; not the stamp) with
  the newest accepted map (the pending one, else the one being prepared, else the one in
  service) and with the newest rejected one;
- **unchanged**: equal to one of them, it only refreshes that map's stamp and arrival time. A
  copy of the map in service also drops the different maps pending or being prepared (a
  toggled obstacle A, B, A ends with A in service), and a copy of a rejected map is not
  examined again;
- **coalesced**: a new content waits as the one pending map; a newer one replaces it unprepared;
- **preparing**: :meth:`MapLifecycle.take` hands the pending map to the preparation thread. A
  running preparation is not abandoned for a newer map message (it finishes, goes into
  service, and the newest pending map is prepared next); a change of the map parameters
  supersedes it at once, and so does a copy of the map in service;
- **in service**: :meth:`MapLifecycle.finish` puts the prepared map in service, or records why it
  was rejected (the map in service stays).

With preparation time P and message period T, every map message is therefore in service, or
superseded by one that is, within 2P of its arrival, and the age of the map in service (since
the arrival of the newest message with its content) stays below 2P + T.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import enum
import hashlib
import math
import os
from typing import Any

import numpy as np

from .maps import GridSource, MapJob, MapSource
from ..io.occupancy_grid import MAX_GRID_CELLS
from ..params import GridParams, MapParams
from ..planner import TourPlanner


class MapState(enum.Enum):
    """State of the newest map message."""

    NONE = 'none'                  # no map received yet
    PRECOMPUTING = 'precomputing'  # waiting for or in its preparation
    READY = 'ready'                # in service
    INVALID = 'invalid'            # rejected (an older map may still be in service)


def content_digest(source: MapSource) -> bytes:
    """
    SHA-256 of what the planner uses of a map.

    cells, size, resolution, origin and frame of a grid, or the rings and frame of a polygon map
    (never the stamp).

    Hashes the grid's buffer in place (no copy for a C-contiguous array): 3-11 ms for
    2000 x 2000 cells. A source whose arrays cannot be read gets a digest of its own (so it is
    examined, and rejected, by the preparation).
    """
    h = hashlib.sha256()
    try:
        if isinstance(source, GridSource):
            cells = np.asarray(source.cells)
            h.update(b'grid')
            h.update(np.asarray(cells.shape, dtype=np.int64).tobytes())
            h.update(cells.dtype.str.encode())
            h.update(np.asarray([source.resolution, *source.origin], dtype=np.float64).tobytes())
            _update_text(h, source.frame_id)
            h.update(memoryview(np.ascontiguousarray(cells)).cast('B'))
        else:
            h.update(b'rings')
            _update_text(h, source.frame_id)
            for ring in (source.boundary, *source.obstacles):
                arr = np.ascontiguousarray(np.asarray(ring, dtype=np.float64))
                h.update(np.asarray(arr.shape, dtype=np.int64).tobytes())
                h.update(memoryview(arr).cast('B'))
    except (TypeError, ValueError):
        return b'unreadable:' + os.urandom(16)
    return h.digest()


def _update_text(h: Any, text: str) -> None:
    data = str(text).encode()
    h.update(len(data).to_bytes(8, 'little'))
    h.update(data)


def stamp_text(stamp: int) -> str:
    """Return a stamp in integer nanoseconds as ``sec.nanosec`` (the way ROS prints a stamp)."""
    return f'{stamp // 1_000_000_000}.{stamp % 1_000_000_000:09d}'


def oversized_grid(source: MapSource) -> str:
    """
    Why a grid is refused before its content is even compared ('' if it is not).

    More than :data:`~tsp_mds_planner.io.occupancy_grid.MAX_GRID_CELLS` cells.
    """
    if not isinstance(source, GridSource):
        return ''
    shape = np.shape(source.cells)
    if len(shape) == 2 and shape[0] * shape[1] > MAX_GRID_CELLS:
        return f'occupancy grid {shape[1]}x{shape[0]}: more than {MAX_GRID_CELLS} cells'
    return ''


@dataclass(eq=False)
class MapEntry:
    """
    A map on its way into service: its job, content digest and newest message.

    The newest message with this content (stamp in integer nanoseconds, monotonic arrival time,
    sequence number).
    """

    job: MapJob
    digest: bytes
    stamp: int
    received: float
    seq: int
    planner: TourPlanner | None = None
    cache_state: str = 'disabled'
    grid_summary: str = ''   # the grid conversion's summary (a grid only)

    def refresh(self, stamp: int, received: float, seq: int) -> None:
        """Record a newer message with the same content."""
        self.stamp, self.received, self.seq = stamp, received, seq


@dataclass(frozen=True)
class Finished:
    """
    What :meth:`MapLifecycle.finish` did.

    ``installed`` (the entry is in service), ``superseded`` (its result was discarded), or a
    rejection (``failure``).
    """

    installed: bool = False
    superseded: bool = False
    failure: str = ''
    internal: bool = False


class MapLifecycle:
    """
    The maps of one scheduler: in service, being prepared, pending, and the last rejected.

    See the module docstring. Not thread-safe: the caller holds its lock.
    """

    def __init__(self, map_params: MapParams, grid_params: GridParams,
                 default_frame: str) -> None:
        """Start with no map, prepared with these parameters."""
        self.map_params = map_params
        self.grid_params = grid_params
        self.default_frame = default_frame
        self.in_service: MapEntry | None = None
        self.preparing: MapEntry | None = None
        self.pending: MapEntry | None = None
        self._rejected: tuple[bytes, str] | None = None  # (digest, reason), current parameters
        self.received = 0        # map messages received (the newest one's sequence number)
        self.unchanged = 0       # messages equal to an accepted or rejected map
        self.coalesced = 0       # maps replaced before they were prepared or served
        self.preparations = 0    # preparations started
        self.state = MapState.NONE
        self.error = ''          # why the newest map was rejected
        self._generation = 0

    # ------------------------------------------------------------------ queries
    @property
    def busy(self) -> bool:
        """Return True if a map is pending or being prepared."""
        return self.pending is not None or self.preparing is not None

    def current(self, entry: MapEntry | None) -> bool:
        """Return True if ``entry`` was prepared with the current parameters."""
        return entry is not None and entry.job.same_parameters(
            self.map_params, self.grid_params, self.default_frame)

    def serving(self, needs_map: int = 0) -> MapEntry | None:
        """
        Return the map in service if a request may be planned on it.

        Built with the current parameters, and equal to message ``needs_map`` or a newer one.
        """
        entry = self.in_service
        if entry is not None and self.current(entry) and entry.seq >= needs_map:
            return entry
        return None

    # ------------------------------------------------------------------ transitions
    def receive(self, source: MapSource, digest: bytes, stamp: int, now: float) -> bool:
        """
        Take a map message; return True if it is new content (then pending).

        False if it is unchanged (see the module docstring).
        """
        self.received += 1
        seq = self.received
        if self.pending is not None and digest == self.pending.digest:
            self.pending.refresh(stamp, now, seq)
        elif self.preparing is not None and digest == self.preparing.digest:
            self._drop_pending()
            self.preparing.refresh(stamp, now, seq)
            self.state, self.error = MapState.PRECOMPUTING, ''
        elif (self.in_service is not None and digest == self.in_service.digest
              and self.current(self.in_service)):
            self._drop_pending()
            if self.preparing is not None:
                self.preparing = None  # its preparation stops at its next poll
                self.coalesced += 1
            self.in_service.refresh(stamp, now, seq)
            self.state, self.error = MapState.READY, ''
        elif self._rejected is not None and digest == self._rejected[0]:
            self.state, self.error = MapState.INVALID, self._rejected[1]
        else:
            self._drop_pending()
            self.pending = MapEntry(self._job(source), digest, stamp, now, seq)
            self.state, self.error = MapState.PRECOMPUTING, ''
            return True
        self.unchanged += 1
        return False

    def configure(self, map_params: MapParams, grid_params: GridParams,
                  default_frame: str) -> bool:
        """
        Set the parameters; return True if the newest accepted map is queued again with them.

        That is if they change how it is prepared (superseding a running preparation).
        """
        self.map_params, self.grid_params = map_params, grid_params
        self.default_frame = default_frame
        newest = self.pending or self.preparing or self.in_service
        if newest is None or self.current(newest):
            return False
        self._rejected = None  # a map rejected with other parameters may be valid now
        self.preparing = None
        self.pending = self._rebuilt(newest)
        self.state, self.error = MapState.PRECOMPUTING, ''
        return True

    def take(self) -> MapEntry | None:
        """Move the pending map to preparing (and count the preparation); None if none."""
        entry, self.pending = self.pending, None
        if entry is not None:
            self.preparing = entry
            self.preparations += 1
        return entry

    def is_preparing(self, entry: MapEntry) -> bool:
        """Return False once ``entry``'s preparation was superseded (its result is not used)."""
        return self.preparing is entry

    def finish(self, entry: MapEntry, planner: TourPlanner | None, cache_state: str = '',
               failure: str = '', internal: bool = False) -> Finished:
        """End ``entry``'s preparation: put ``planner`` in service, or record ``failure``."""
        if self.preparing is not entry:
            return Finished(superseded=True)
        self.preparing = None
        if planner is None:
            self._rejected = (entry.digest, failure)
            # The map in service must follow the current parameters even when the map they
            # were meant for was rejected.
            if (self.pending is None and self.in_service is not None
                    and not self.current(self.in_service)
                    and self.in_service.digest != entry.digest):
                self.pending = self._rebuilt(self.in_service)
            self.error = failure
            self.state = MapState.PRECOMPUTING if self.busy else MapState.INVALID
            return Finished(failure=failure, internal=internal)
        entry.planner, entry.cache_state = planner, cache_state
        self.in_service = entry
        if self._rejected is not None and self._rejected[0] == entry.digest:
            self._rejected = None
        if not self.busy:
            self.state, self.error = MapState.READY, ''
        return Finished(installed=True)

    def note_undecodable(self, reason: str) -> None:
        """Record a map message that could not even be read (nothing else changes)."""
        self.received += 1
        self.state, self.error = MapState.INVALID, reason

    def age(self, now: float) -> float:
        """Seconds since the arrival of the newest message equal to the map in service."""
        return now - self.in_service.received if self.in_service is not None else math.nan

    # ------------------------------------------------------------------ helpers
    def _job(self, source: MapSource) -> MapJob:
        self._generation += 1
        return MapJob(self._generation, source, self.map_params, self.grid_params,
                      self.default_frame)

    def _rebuilt(self, entry: MapEntry) -> MapEntry:
        return replace(entry, job=self._job(entry.job.source), planner=None,
                       cache_state='disabled', grid_summary='')

    def _drop_pending(self) -> None:
        if self.pending is not None:
            self.pending = None
            self.coalesced += 1
