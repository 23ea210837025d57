"""
A map message's life cycle and content identity, without threads and without ROS.

:class:`MapLifecycle` is driven by hand here (receive, take, finish, configure), with a
sentinel in place of a prepared planner, so every transition is checked in microseconds; a
simulated clock checks the back-pressure bound (in service within 2P, map age <= 2P + T).
"""

import numpy as np
import pytest

from tsp_mds_planner.params import GridParams, MapParams
from tsp_mds_planner.service import content_digest, GridSource, MapLifecycle, MapState
from tsp_mds_planner.service import PolygonSource
from tsp_mds_planner.service.map_lifecycle import oversized_grid

SQUARE = [[0, 0], [10, 0], [10, 10], [0, 10]]
BOX = [[4, 4], [6, 4], [6, 6], [4, 6]]
PLANNER = object()  # stands for a prepared TourPlanner


def grid(seed=0, shape=(50, 60)):
    cells = np.zeros(shape, dtype=np.int8)
    rng = np.random.default_rng(seed)
    cells[rng.integers(0, shape[0], 20), rng.integers(0, shape[1], 20)] = 100
    return cells


def lifecycle():
    return MapLifecycle(MapParams(), GridParams(), 'map')


def source(k):
    """Polygon map number ``k``: the square with a box shifted by k (k = 0, 1, 2... differ)."""
    return PolygonSource(SQUARE, (np.asarray(BOX, dtype=float) + [0.1 * k, 0.0],))


def receive(maps, k, stamp=0, now=0.0):
    src = source(k)
    return maps.receive(src, content_digest(src), stamp, now)


def serve(maps, k, stamp=0, now=0.0):
    """Receive map k, prepare it and put it in service."""
    assert receive(maps, k, stamp, now)
    entry = maps.take()
    assert maps.finish(entry, PLANNER).installed
    return entry


def test_digest_is_the_content_not_the_stamp():
    """Equal cells, size, resolution, origin and frame give one digest; any change another."""
    cells = grid()
    base = content_digest(GridSource(cells, 0.05, (1.0, 2.0, 0.0), 'map'))
    assert content_digest(GridSource(cells.copy(), 0.05, (1.0, 2.0, 0.0), 'map')) == base
    changed = cells.copy()
    changed[0, 0] = 1
    variants = [GridSource(changed, 0.05, (1.0, 2.0, 0.0), 'map'),
                GridSource(cells, 0.1, (1.0, 2.0, 0.0), 'map'),
                GridSource(cells, 0.05, (1.0, 2.5, 0.0), 'map'),
                GridSource(cells, 0.05, (1.0, 2.0, 0.1), 'map'),
                GridSource(cells, 0.05, (1.0, 2.0, 0.0), 'odom'),
                GridSource(cells.reshape(60, 50), 0.05, (1.0, 2.0, 0.0), 'map')]
    digests = {content_digest(v) for v in variants}
    assert base not in digests and len(digests) == len(variants)


def test_digest_of_rings_counts_every_ring_and_the_frame():
    """Rings equal in value are equal maps; a moved point, a ring split or a frame differ."""
    base = content_digest(PolygonSource(SQUARE, (BOX,), 'map'))
    assert content_digest(PolygonSource(np.array(SQUARE, float), (np.array(BOX),), 'map')) == base
    assert content_digest(PolygonSource(SQUARE, (BOX,), '')) != base
    assert content_digest(PolygonSource(SQUARE, (), 'map')) != base
    assert content_digest(PolygonSource(SQUARE + BOX, (), 'map')) != base
    moved = [list(p) for p in BOX]
    moved[2][0] += 1e-9
    assert content_digest(PolygonSource(SQUARE, (moved,), 'map')) != base


def test_unreadable_source_gets_a_digest_of_its_own():
    """
    A source whose arrays cannot be read is new content each time.

    The preparation rejects it with its reason.
    """
    bad = PolygonSource([[0, 0], ['x', 1]])
    assert content_digest(bad) != content_digest(bad)


def test_unchanged_map_refreshes_stamp_and_age_only():
    """A copy of the map in service counts as unchanged and becomes its stamp and arrival."""
    maps = lifecycle()
    entry = serve(maps, 0, stamp=10, now=1.0)
    for i in range(5):
        assert not receive(maps, 0, stamp=11 + i, now=2.0 + i)
    assert maps.unchanged == 5 and maps.preparations == 1 and not maps.busy
    assert entry.stamp == 15 and maps.age(7.0) == pytest.approx(1.0)
    assert maps.serving(maps.received) is entry and maps.state == MapState.READY


def test_maps_arriving_during_a_preparation_are_coalesced_to_the_newest():
    """While one map is prepared, newer ones replace each other; the newest is prepared next."""
    maps = lifecycle()
    assert receive(maps, 0)
    first = maps.take()
    for k in (1, 2, 3):
        assert receive(maps, k)
    assert maps.coalesced == 2 and maps.preparing is first
    assert maps.finish(first, PLANNER).installed, 'a newer message does not abandon it'
    newest = maps.take()
    assert newest.digest == content_digest(source(3))
    assert maps.finish(newest, PLANNER).installed and maps.preparations == 2


def test_copy_of_the_map_in_service_cancels_the_maps_after_it():
    """A, B, A: the copy of A cancels B's preparation (and a pending C); A stays in service."""
    maps = lifecycle()
    a = serve(maps, 0, stamp=1)
    assert receive(maps, 1)
    b = maps.take()
    assert receive(maps, 2)  # pending behind B
    assert not receive(maps, 0, stamp=3)
    assert not maps.busy and not maps.is_preparing(b)
    assert maps.finish(b, PLANNER).superseded, 'its result is never used'
    assert maps.in_service is a and a.stamp == 3 and maps.coalesced == 2
    assert maps.state == MapState.READY


def test_copy_of_the_map_being_prepared_drops_the_pending_one():
    """A, B, A while A is prepared: B is dropped, A's stamp is the newest."""
    maps = lifecycle()
    assert receive(maps, 0, stamp=1)
    a = maps.take()
    assert receive(maps, 1)
    assert not receive(maps, 0, stamp=3)
    assert maps.pending is None and a.stamp == 3 and maps.coalesced == 1


def test_copy_of_a_rejected_map_is_not_examined_again():
    """A rejected content is remembered: its copies are unchanged and not prepared."""
    maps = lifecycle()
    serve(maps, 0)
    assert receive(maps, 1)
    rejected = maps.take()
    assert maps.finish(rejected, None, failure='free space is empty').failure
    assert maps.state == MapState.INVALID and maps.error == 'free space is empty'
    assert not receive(maps, 1) and not maps.busy
    assert maps.state == MapState.INVALID and maps.preparations == 2


def test_parameter_change_supersedes_the_preparation_and_rebuilds_the_newest():
    """
    A map parameter change cancels the running preparation and queues the newest map again.

    It is queued with the new parameters; the map in service is not served until then.
    """
    maps = lifecycle()
    a = serve(maps, 0)
    assert receive(maps, 1)
    b = maps.take()
    assert maps.configure(MapParams(robot_radius=0.5), GridParams(), 'map')
    assert not maps.is_preparing(b) and maps.serving() is None
    rebuilt = maps.take()
    assert rebuilt.digest == b.digest and rebuilt.job.map_params.robot_radius == 0.5
    assert maps.finish(b, PLANNER).superseded
    assert maps.finish(rebuilt, PLANNER).installed and maps.serving() is rebuilt
    assert not maps.configure(MapParams(robot_radius=0.5), GridParams(), 'map'), 'no change'
    assert maps.in_service is not a


def test_grid_parameters_count_for_grids_only():
    """A grid parameter change rebuilds a grid map and leaves a polygon map in service."""
    maps = lifecycle()
    serve(maps, 0)
    assert not maps.configure(MapParams(), GridParams(free_threshold=50), 'map')
    cells = grid()
    src = GridSource(cells, 0.1)
    assert maps.receive(src, content_digest(src), 0, 0.0)
    maps.finish(maps.take(), PLANNER)
    assert maps.configure(MapParams(), GridParams(free_threshold=60), 'map')
    assert maps.serving() is None and maps.pending.job.grid_params.free_threshold == 60


def test_rejected_rebuild_target_falls_back_to_the_map_in_service():
    """
    If the newer map fails with the new parameters, the map in service is rebuilt with them.

    A map rejected with other parameters is examined again after a change.
    """
    maps = lifecycle()
    serve(maps, 0)
    assert receive(maps, 1)
    maps.take()
    maps.configure(MapParams(robot_radius=0.5), GridParams(), 'map')
    failed = maps.take()
    assert maps.finish(failed, None, failure='free space is empty').failure
    assert maps.pending is not None and maps.pending.digest == content_digest(source(0))
    maps.finish(maps.take(), PLANNER)
    assert maps.serving().job.map_params.robot_radius == 0.5
    maps.configure(MapParams(robot_radius=0.4), GridParams(), 'map')
    maps.finish(maps.take(), PLANNER)
    assert receive(maps, 1), 'rejected at r=0.5, examined again at r=0.4'


def test_wait_for_newest_needs_the_newest_message_or_a_copy():
    """serving(n) is the map in service only when it equals message n or a newer one."""
    maps = lifecycle()
    serve(maps, 0)
    assert receive(maps, 1)
    newest = maps.received
    assert maps.serving() is not None and maps.serving(newest) is None
    entry = maps.take()
    maps.finish(entry, PLANNER)
    assert maps.serving(newest) is entry
    assert not receive(maps, 1)
    assert maps.serving(maps.received) is entry


def test_oversized_grid_is_refused_before_its_cells_are_read():
    """A grid beyond MAX_GRID_CELLS is refused from its shape alone (nothing is allocated)."""
    from tsp_mds_planner.io.occupancy_grid import MAX_GRID_CELLS
    side = int(MAX_GRID_CELLS ** 0.5) + 1
    huge = np.lib.stride_tricks.as_strided(np.zeros(1, np.int8), (side, side), (0, 0))
    assert oversized_grid(GridSource(huge, 0.05)) == (
        f'occupancy grid {side}x{side}: more than {MAX_GRID_CELLS} cells')
    assert oversized_grid(GridSource(grid(), 0.05)) == ''


@pytest.mark.parametrize('prepare, period', [(3.0, 1.0), (1.0, 3.0), (2.0, 2.0), (5.0, 0.3)])
def test_every_message_is_in_service_within_two_preparations(prepare, period):
    """
    Map age stays within 2P + T of a simulated clock once the first map is in service.

    With preparation time P and message period T (every message new), each message is in service,
    or superseded by one that is, within 2P of its arrival.
    """
    maps = lifecycle()
    messages = [k * period for k in range(60)]
    arrivals = {}     # message seq -> arrival time
    served = {}       # message seq -> when it, or a newer message, went into service
    running, done_at, worst_age = None, float('inf'), 0.0
    while messages or running is not None:
        clock = min(messages[0] if messages else float('inf'), done_at)
        if maps.in_service is not None:  # the age grows until this event
            worst_age = max(worst_age, maps.age(clock))
        if clock == done_at:
            assert maps.finish(running, PLANNER).installed
            for seq in arrivals:
                if seq <= running.seq:
                    served.setdefault(seq, clock)
            running, done_at = None, float('inf')
        else:
            messages.pop(0)
            receive(maps, len(arrivals), now=clock)
            arrivals[maps.received] = clock
        if running is None and maps.pending is not None:
            running, done_at = maps.take(), clock + prepare
    delays = [served[seq] - arrivals[seq] for seq in arrivals]
    assert max(delays) <= 2 * prepare + 1e-9, max(delays)
    assert worst_age <= 2 * prepare + period + 1e-9, worst_age
