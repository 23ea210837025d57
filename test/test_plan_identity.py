"""
plan() gives bit-identical tours to the recorded ones over maps x goals x ends x modes x seeds.

The hashes in ``plan_hashes.json`` were recorded on main's code before ``plan()``'s tour-end
handling and refinements moved into ``ordering/`` (issue 19, step 0), so this test shows that the
move changed no tour. It stays as a guard: a change that is meant to change tours (a new
embedding, other kernels) re-records them with ``python test/test_plan_identity.py --record``
and says so in its commit.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
import struct
import sys

import numpy as np

# It also runs as a script (--record), so the test folder goes on the path first (E402, I100).
sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import random_free_points, random_map, SQUARE  # noqa: E402, I100
from tsp_mds_planner import MapParams, PolygonMap, SolverParams, TourPlanner  # noqa: E402
from tsp_mds_planner.io.map_files import load_map  # noqa: E402

HASHES = Path(__file__).resolve().parent / 'plan_hashes.json'
REPO = Path(__file__).resolve().parents[1]
REFINES = ('none', 'embedding', 'geodesic', 'sparse', 'auto')
SIZES = (1, 2, 4, 9, 45, 130)
SEEDS = (0, 3)
#: (name, with a start, end mode): every way a tour can begin and end.
ENDS = (('closed', False, 'closed'), ('closed+start', True, 'closed'), ('open', False, 'open'),
        ('open+start', True, 'open'), ('fixed', False, 'fixed'), ('fixed+start', True, 'fixed'))


def _planners() -> dict[str, TourPlanner]:
    boundary, obstacles = random_map(11, holes=8)
    rooms = load_map(str(REPO / 'config' / 'maps' / 'rooms_doors.yaml'))
    return {
        'random11': TourPlanner.precompute(PolygonMap.from_rings(boundary, obstacles),
                                           MapParams(embedding_dim=8)),
        'rooms_doors': TourPlanner.from_rings(rooms.boundary, rooms.obstacles, MapParams()),
    }


def _digest(tour) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(tour.order, dtype=np.int64).tobytes())
    h.update(struct.pack('<d', tour.length))
    h.update(np.ascontiguousarray(tour.path, dtype=np.float64).tobytes())
    h.update(repr((tour.refine, tour.end_mode, tour.skipped, tour.som_epochs)).encode())
    return h.hexdigest()[:20]


def _cases(planners: dict[str, TourPlanner]):
    """(case name, planner, goals, plan keywords) of the whole grid."""
    for name, planner in planners.items():
        for n in SIZES:
            pts = random_free_points(planner.map, n + 2, 50 + n)
            goals, start, end = pts[:n], pts[n], pts[n + 1]
            for label, with_start, end_mode in ENDS:
                for refine in REFINES:
                    for seed in SEEDS:
                        kw = {'params': SolverParams(refine=refine, seed=seed),
                              'start': start if with_start else None, 'end_mode': end_mode,
                              'end': end if end_mode == 'fixed' else None}
                        yield f'{name}/n={n}/{label}/{refine}/seed={seed}', planner, goals, kw
    # Skipped goals: a wall splits the square; goal 1 and 3 lie beyond it.
    walled = TourPlanner.precompute(PolygonMap.from_rings(SQUARE, [[[-1, 4], [11, 4], [11, 6],
                                                                    [-1, 6]]]))
    goals = np.array([[1, 1], [2, 9], [3, 3], [8, 8], [9, 1], [5, 2], [7, 3]], float)
    for refine in REFINES:
        yield (f'walled/skip/{refine}', walled, goals,
               {'params': SolverParams(refine=refine, unreachable_goals='skip')})


def compute_hashes() -> dict[str, str]:
    """Return the digest of every case's tour."""
    return {case: _digest(planner.plan(goals, **kw))
            for case, planner, goals, kw in _cases(_planners())}


def test_tours_are_bit_identical_to_the_recorded_ones():
    """Every recorded case plans to exactly the same order, length and path bytes."""
    recorded = json.loads(HASHES.read_text(encoding='utf-8'))
    got = compute_hashes()
    assert len(recorded) == len(got) > 700  # the grid itself did not shrink
    assert set(recorded) == set(got)
    changed = sorted(case for case in got if got[case] != recorded[case])
    assert not changed, f'{len(changed)} tours changed, e.g. {changed[:5]}'


if __name__ == '__main__':
    if sys.argv[1:] != ['--record']:
        sys.exit('usage: python test/test_plan_identity.py --record')
    hashes = compute_hashes()
    HASHES.write_text(json.dumps(hashes, indent=0, sort_keys=True) + '\n', encoding='utf-8')
    print(f'recorded {len(hashes)} tours in {HASHES}')
