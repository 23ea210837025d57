"""The suite's summary: means per solver and the targets against the peers and the seed paper."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .results import COMPARED_MODES, InstanceResult, Summary
from .suite import PAPER_TABLE, REAL_INSTANCES

__all__ = ['summarize']

#: Targets of the planner against its peers and the seed paper.
TARGET_GEODESIC_PDM = 1.0       # mean PDM (%) of the default mode over the suite
TARGET_SPEEDUP_GEODESIC = 2.0   # peer (a) time / geodesic time, n >= TARGET_MIN_GOALS
TARGET_PDM_GAP = 1.0            # geodesic PDM - peer (a) PD, percentage points
TARGET_SPEEDUP_FAST = 10.0      # peer (a) time / none and embedding times
TARGET_MIN_GOALS = 100
TARGET_H2_PRECOMPUTE = 5.0      # seconds
H2_MAP = 'ctu/h2.yaml'


def summarize(results: Sequence[InstanceResult]) -> Summary:
    """
    Suite means per solver and the targets, met or not, with their figures.

    Raises
    ------
    ValueError
        For no results (there is nothing to average).

    """
    if not results:
        raise ValueError('no instance results to summarize')
    mean_pdm = {m: float(np.mean([r.modes[m].pdm for r in results])) for m in COMPARED_MODES}
    mean_pdb = {m: float(np.mean([r.modes[m].pdb for r in results])) for m in COMPARED_MODES}
    peers = [r for r in results if r.peers]
    for peer in ('lkh', 'ortools'):
        if peers:
            mean_pdm[peer] = float(np.mean([r.peers[peer].pd for r in peers]))
    paper = [r for r in results if r.paper_row]
    targets: dict[str, dict[str, Any]] = {}
    targets[f'geodesic mean PDM <= {TARGET_GEODESIC_PDM:g} %'] = {
        'value': mean_pdm['geodesic'], 'met': mean_pdm['geodesic'] <= TARGET_GEODESIC_PDM}
    same = [r for r in paper if r.name in REAL_INSTANCES]
    worse = [r.name for r in same if r.modes['none'].pdm > PAPER_TABLE[r.paper_row][1]]
    targets['refine=none PDM <= seed column (same instances)'] = {
        'rows': {r.name: [round(r.modes['none'].pdm, 2), PAPER_TABLE[r.paper_row][1]]
                 for r in same},
        'worse': worse, 'met': bool(same) and not worse}
    ours = float(np.mean([r.modes['none'].pdm for r in paper])) if paper else None
    theirs = float(np.mean([PAPER_TABLE[r.paper_row][1] for r in paper])) if paper else None
    targets['(indicative) refine=none mean PDM <= seed mean on the same maps'] = {
        'mean_ours': ours, 'mean_paper': theirs, 'met': bool(paper) and ours <= theirs}
    big = [r for r in peers if r.n >= TARGET_MIN_GOALS]
    if big:
        rows = []
        for r in big:
            a = r.peers['lkh'].seconds
            rows.append({'name': r.name, 'n': r.n,
                         'ratio_geodesic': a / r.modes['geodesic'].plan_seconds,
                         'ratio_none': a / r.modes['none'].plan_seconds,
                         'ratio_embedding': a / r.modes['embedding'].plan_seconds,
                         'pdm_gap': r.modes['geodesic'].pdm - r.peers['lkh'].pd})

        def fast(x: dict[str, Any]) -> bool:
            return x['ratio_geodesic'] >= TARGET_SPEEDUP_GEODESIC and \
                x['pdm_gap'] <= TARGET_PDM_GAP

        targets[f'geodesic >= {TARGET_SPEEDUP_GEODESIC:g}x faster than peer (a), PDM within '
                f'{TARGET_PDM_GAP:g} point (n >= {TARGET_MIN_GOALS})'] = {
            'rows': rows, 'met': all(fast(x) for x in rows),
            'ratio_range': [min(x['ratio_geodesic'] for x in rows),
                            max(x['ratio_geodesic'] for x in rows)],
            'max_pdm_gap': max(x['pdm_gap'] for x in rows),
            'failing': [x['name'] for x in rows if not fast(x)]}
        targets[f'none/embedding >= {TARGET_SPEEDUP_FAST:g}x faster than peer (a) '
                f'(n >= {TARGET_MIN_GOALS})'] = {
            'met': all(min(x['ratio_none'], x['ratio_embedding']) >= TARGET_SPEEDUP_FAST
                       for x in rows),
            'min_ratio_none': min(x['ratio_none'] for x in rows),
            'min_ratio_embedding': min(x['ratio_embedding'] for x in rows)}
    h2 = [r for r in results if r.map == H2_MAP]
    if h2:
        t = h2[0].precompute_seconds
        targets[f'h2 precompute < {TARGET_H2_PRECOMPUTE:g} s'] = {
            'value': t, 'met': t < TARGET_H2_PRECOMPUTE}
    return Summary(mean_pdm=mean_pdm, mean_pdb=mean_pdb, targets=targets)
