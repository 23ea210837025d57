"""
``--large-n``: plan time and memory of large goal sets, every plan in a fresh process.

Each request runs in its own Python process (:func:`~tsp_mds_planner.bench.probe.run_probe`,
numba kernels loaded from their cache first), so its peak resident set is its own: the figure
is the whole process's ``ru_maxrss`` (interpreter and kernels included, nothing subtracted),
and the one right after the precompute shows the plan's share. Three parts:

1. **scaling**: the h2 map with ``sizes`` goals (``sample_goals`` in the largest free-space
   component, seed ``1000 + n``, as the suite), the default ``refine=auto``, ``seeds`` SOM
   seeds per size; plan time per stage (``Tour.timings``) and memory;
2. **compare**: the same h2 goals of ``compare_n`` with ``refine=sparse`` and ``geodesic``,
   ``compare_seeds`` seeds each: length difference and speed ratio;
3. **square**: an obstacle-free ``100 m`` square with ``square_goals`` random goals, the
   default plan against LKH-3 on the goal coordinates (bounded runs and trials).

The reference of a goal set is the best tour any method found in the run; below
:data:`BEST_SEEN_FROM` goals LKH-3 on the exact goal matrix joins it. A job identical to an
earlier one (same map, goals, resolved refinement and seed: ``refine=auto`` at 5000 goals *is*
``sparse``) is not run again; its row repeats the figures and says so (``shared``).
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import time
from typing import Any, Callable, Sequence

import numpy as np

from .machine import load_average, machine_info
from .probe import run_probe
from .readiness import warm_cache
from .report import fmt
from .results import (GoalScaling, GoalScalingRow, LargeNResult, percent_above, PLAN_STAGES,
                      ProcessPlan, TimedTour)
from .runner import fit_exponent
from .suite import GOAL_SEED_BASE
from ..params import refine_method, SPARSE_ABOVE_GOALS

__all__ = [
    'BEST_SEEN_FROM', 'COMPARE_MODES', 'LARGE_N_SIZES', 'LargeNSettings', 'SQUARE_SIDE',
    'large_n_markdown', 'large_n_targets', 'run_large_n',
]

#: Goal counts of the scaling curve on h2, and of ``--quick``.
LARGE_N_SIZES = (100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000)
QUICK_LARGE_N_SIZES = (40, 80)
#: Target (a): h2 with this many goals, plan time (s) and process peak RSS (MiB).
TARGET_N = 20000
TARGET_PLAN_SECONDS = 30.0
TARGET_PEAK_MB = 1536.0
#: Target (b): the sparse against the full-matrix refinement on the same goals.
COMPARE_MODES = ('sparse', 'geodesic')
COMPARE_N, QUICK_COMPARE_N = 5000, 80
COMPARE_SEEDS, QUICK_COMPARE_SEEDS = 3, 1
TARGET_LENGTH_PERCENT = 1.0
TARGET_SPEEDUP = 3.0
#: Target (c): obstacle-free square (m), goal count, LKH-3 trials; our length within 5 %.
SQUARE_SIDE = 100.0
SQUARE_GOALS, QUICK_SQUARE_GOALS = 10000, 200
LKH_TRIALS, QUICK_LKH_TRIALS = 100, 5
TARGET_LKH_PERCENT = 5.0
#: From this many goals the reference is the best tour of the run alone (the exact matrix and
#: LKH-3 on it cost too much); below, LKH-3 on the exact goal matrix joins it.
BEST_SEEN_FROM = 2000
#: Labels of the maps in the rows.
H2_LABEL = 'h2'
SQUARE_LABEL = 'square100'

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


@dataclass
class LargeNSettings:
    """What ``--large-n`` runs (see ``tsp_mds_benchmark --help``)."""

    h2_path: Path
    sizes: Sequence[int] = LARGE_N_SIZES
    seeds: int = 1
    compare_n: int = COMPARE_N
    compare_seeds: int = COMPARE_SEEDS
    square_goals: int = SQUARE_GOALS
    lkh_runs: int = 1
    lkh_trials: int = LKH_TRIALS
    peers: bool = True

    @classmethod
    def quick(cls, h2_path: Path, **overrides: Any) -> LargeNSettings:
        """Tiny sizes for a test: a few seconds per process."""
        base = {'sizes': QUICK_LARGE_N_SIZES, 'compare_n': QUICK_COMPARE_N,
                'compare_seeds': QUICK_COMPARE_SEEDS, 'square_goals': QUICK_SQUARE_GOALS,
                'lkh_trials': QUICK_LKH_TRIALS}
        base.update(overrides)
        return cls(h2_path=h2_path, **base)

    def to_dict(self) -> dict[str, Any]:
        """Return the settings recorded in ``large_n.json``."""
        # The map's file name only: a path of the machine that ran it tells a reader nothing.
        return {'h2_map': Path(self.h2_path).name, 'sizes': [int(n) for n in self.sizes],
                'seeds': self.seeds, 'compare_n': self.compare_n,
                'compare_seeds': self.compare_seeds, 'square_goals': self.square_goals,
                'square_side': SQUARE_SIDE, 'lkh_runs': self.lkh_runs,
                'lkh_trials': self.lkh_trials, 'peers': self.peers,
                'best_seen_from': BEST_SEEN_FROM, 'sparse_above_goals': SPARSE_ABOVE_GOALS}


class _Runner:
    """Runs the jobs one process after the other, once per distinct job."""

    def __init__(self, progress: Progress) -> None:
        self.plans: list[ProcessPlan] = []
        self.references: dict[str, float] = {}
        self._done: dict[str, ProcessPlan] = {}
        self._progress = progress

    def plan(self, case: str, label: str, where: dict[str, Any], n: int, solver: str = 'planner',
             refine: str = 'auto', seed: int = 0, **extra: Any) -> ProcessPlan:
        goal_seed = GOAL_SEED_BASE + n
        refine = refine if solver == 'planner' else ''
        job = {'kind': 'plan', **where, 'n': n, 'goal_seed': goal_seed, 'solver': solver,
               'refine': refine_method(refine, n) if refine else '',
               'seed': seed, **extra}
        key = json.dumps({k: v for k, v in job.items() if k != 'reference_runs'},
                         sort_keys=True)
        if key in self._done:
            row = ProcessPlan(**{**self._done[key].__dict__, 'case': case, 'refine': refine,
                                 'shared': True})
        else:
            load = [load_average()]
            r = run_probe(job)
            load.append(load_average())
            row = ProcessPlan(
                case=case, map=label, n=n, goal_seed=goal_seed, solver=solver, refine=refine,
                refine_used=r['refine'], seed=seed, length=r['length'], seconds=r['plan_s'],
                timings=r['timings'], som_epochs=r['som_epochs'],
                precompute_seconds=r['precompute_s'], baseline_rss_mb=r['baseline_rss_mb'],
                precompute_rss_mb=r['precompute_rss_mb'], peak_rss_mb=r['peak_rss_mb'],
                process_seconds=r['wall_s'], load_average=load)
            self._done[key] = row
            if 'reference_lkh' in r:
                self.references[row.group] = r['reference_lkh']
            self._progress(
                f'large-n {case} {label} n={n} {solver} {refine}->{row.refine_used} seed={seed}: '
                f'L {row.length:.1f}, plan {row.seconds:.2f} s, RSS {row.precompute_rss_mb:.0f} '
                f'-> {row.peak_rss_mb:.0f} MiB, load {load[0] or 0:.1f}')
        self.plans.append(row)
        return row


def _mean_tour(rows: Sequence[ProcessPlan]) -> TimedTour:
    """Mean time, length and stage split of the seeds of one size; the largest memory."""
    return TimedTour(
        seconds=float(np.mean([r.seconds for r in rows])),
        length=float(np.mean([r.length for r in rows])),
        timings={s: float(np.mean([r.timings.get(s, 0.0) for r in rows])) for s in PLAN_STAGES},
        refine='/'.join(sorted({r.refine_used for r in rows})),
        precompute_rss_mb=max(r.precompute_rss_mb for r in rows),
        peak_rss_mb=max(r.peak_rss_mb for r in rows))


def _references(plans: Sequence[ProcessPlan],
                lkh: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Return each goal set's reference: the best tour, or LKH-3 on the exact matrix if shorter."""
    out: dict[str, dict[str, Any]] = {}
    for group in dict.fromkeys(p.group for p in plans):
        mine = [p for p in plans if p.group == group]
        seen = min(p.length for p in mine)
        ref = {'length': seen, 'source': 'best seen',
               'tours': sum(not p.shared for p in mine)}
        if group in lkh:
            ref['lkh'] = lkh[group]
            if lkh[group]['length'] <= seen + 1e-9:
                ref.update(length=lkh[group]['length'], source='lkh')
        out[group] = ref
    return out


def _mean(rows: Sequence[ProcessPlan], key: Callable[[ProcessPlan], float]) -> float:
    return float(np.mean([key(r) for r in rows]))


def large_n_targets(result: LargeNResult) -> dict[str, dict[str, Any]]:
    """Return the targets (a), (b), (c) with their figures and ``met`` (those the run measured)."""
    targets: dict[str, dict[str, Any]] = {}
    big = [p for p in result.plans if p.case == 'scaling' and p.n == TARGET_N]
    if big:
        plan_s = max(p.seconds for p in big)
        peak = max(p.peak_rss_mb for p in big)
        targets[f'(a) h2 {TARGET_N} goals: plan <= {TARGET_PLAN_SECONDS:g} s, peak RSS <= '
                f'{TARGET_PEAK_MB / 1024:g} GiB'] = {
            'plan_seconds': plan_s, 'peak_rss_mb': peak,
            'precompute_rss_mb': max(p.precompute_rss_mb for p in big),
            'refine': big[0].refine_used,
            'met': plan_s <= TARGET_PLAN_SECONDS and peak <= TARGET_PEAK_MB}
    cmp = {m: [p for p in result.plans if p.case == 'compare' and p.refine == m]
           for m in COMPARE_MODES}
    if all(cmp.values()):
        sp, geo = cmp['sparse'], cmp['geodesic']
        diff = percent_above(_mean(sp, lambda p: p.length), _mean(geo, lambda p: p.length))
        ratio = _mean(geo, lambda p: p.seconds) / _mean(sp, lambda p: p.seconds)

        def without_som(p: ProcessPlan) -> float:
            return p.seconds - p.timings.get('som', 0.0)

        ratio_no_som = _mean(geo, without_som) / _mean(sp, without_som)
        targets[f'(b) h2 {sp[0].n} goals: sparse within {TARGET_LENGTH_PERCENT:g} % of '
                f'geodesic and >= {TARGET_SPEEDUP:g}x faster ({len(sp)} seeds each)'] = {
            'length_difference_percent': diff, 'speedup': ratio,
            'speedup_without_som': ratio_no_som,
            'plan_seconds': {m: _mean(v, lambda p: p.seconds) for m, v in cmp.items()},
            'peak_rss_mb': {m: max(p.peak_rss_mb for p in v) for m, v in cmp.items()},
            'met_length': diff <= TARGET_LENGTH_PERCENT, 'met_speed': ratio >= TARGET_SPEEDUP,
            'met': diff <= TARGET_LENGTH_PERCENT and ratio >= TARGET_SPEEDUP}
    ours = [p for p in result.plans if p.case == 'square' and p.solver == 'planner']
    lkh = [p for p in result.plans if p.case == 'square' and p.solver == 'lkh']
    if ours and lkh:
        diff = percent_above(ours[0].length, lkh[0].length)
        targets[f'(c) {SQUARE_SIDE:g} m square, {ours[0].n} random goals: within '
                f'{TARGET_LKH_PERCENT:g} % of LKH-3'] = {
            'length': ours[0].length, 'seconds': ours[0].seconds, 'refine': ours[0].refine_used,
            'lkh_length': lkh[0].length, 'lkh_seconds': lkh[0].seconds,
            'lkh_runs': result.options['lkh_runs'], 'lkh_trials': result.options['lkh_trials'],
            'difference_percent': diff, 'met': diff <= TARGET_LKH_PERCENT}
    return targets


def run_large_n(settings: LargeNSettings, progress: Progress = _quiet) -> LargeNResult:
    """Run the three parts (module docstring), every plan in a fresh process."""
    t0 = time.perf_counter()
    machine = machine_info()  # before the run: the git revision of the code that ran
    warm_cache()
    run = _Runner(progress)
    h2 = {'path': str(settings.h2_path)}
    lkh = {'lkh_runs': settings.lkh_runs, 'lkh_trials': settings.lkh_trials}
    for n in settings.sizes:
        ref_runs = settings.lkh_runs if settings.peers and n < BEST_SEEN_FROM else 0
        for seed in range(settings.seeds):
            run.plan('scaling', H2_LABEL, h2, int(n), seed=seed,
                     reference_runs=ref_runs if seed == 0 else 0)
    if settings.compare_seeds > 0:
        for mode in COMPARE_MODES:
            for seed in range(settings.compare_seeds):
                run.plan('compare', H2_LABEL, h2, settings.compare_n, refine=mode, seed=seed)
    if settings.square_goals > 0:
        square = {'square': SQUARE_SIDE}
        run.plan('square', SQUARE_LABEL, square, settings.square_goals)
        if settings.peers:
            run.plan('square', SQUARE_LABEL, square, settings.square_goals, solver='lkh', **lkh)
    refs = _references(run.plans, run.references)
    for p in run.plans:
        p.pdm = percent_above(p.length, refs[p.group]['length'])
    rows = []
    for n in settings.sizes:
        seeds = [p for p in run.plans if p.case == 'scaling' and p.n == n]
        rows.append(GoalScalingRow(n=int(n), solvers={'auto': _mean_tour(seeds)}))
    sparse = [r for r in rows if r.n > SPARSE_ABOVE_GOALS]
    base = float(np.median([p.baseline_rss_mb for p in run.plans]))
    scaling = GoalScaling(
        map=H2_LABEL, rows=rows,
        exponents={'auto': fit_exponent([r.n for r in rows],
                                        [r.solvers['auto'].seconds for r in rows]),
                   'sparse rows': fit_exponent([r.n for r in sparse],
                                               [r.solvers['auto'].seconds for r in sparse])},
        memory_exponents={'sparse rows': fit_exponent(
            [r.n for r in sparse], [r.solvers['auto'].peak_rss_mb - base for r in sparse])})
    result = LargeNResult(plans=run.plans, references=refs, scaling=scaling, targets={},
                          options=settings.to_dict(), machine=machine)
    result.machine['baseline_rss_mb'] = base
    result.targets = large_n_targets(result)
    result.total_seconds = time.perf_counter() - t0
    return result


def _met(ok: bool) -> str:
    return 'met' if ok else '**NOT met**'


def _load_range(plans: Sequence[ProcessPlan]) -> str:
    loads = [x for p in plans for x in p.load_average if x is not None]
    return f'{min(loads):.1f}–{max(loads):.1f}' if loads else 'not recorded'


def _target_lines(targets: dict[str, dict[str, Any]]) -> list[str]:
    lines = ['## Targets', '', '| target | figures | result |', '|---|---|---|']
    for name, t in targets.items():
        if name.startswith('(a)'):
            fig = (f'plan {t["plan_seconds"]:.1f} s, peak RSS {t["peak_rss_mb"]:.0f} MiB '
                   f'(after the precompute {t["precompute_rss_mb"]:.0f} MiB), '
                   f'refine={t["refine"]}')
        elif name.startswith('(b)'):
            s = t['plan_seconds']
            fig = (f'length sparse vs geodesic {t["length_difference_percent"]:+.2f} % '
                   f'({_met(t["met_length"])}); plan geodesic {s["geodesic"]:.1f} s / sparse '
                   f'{s["sparse"]:.1f} s = {t["speedup"]:.2f}x ({_met(t["met_speed"])}); '
                   f'without the SOM {t["speedup_without_som"]:.2f}x; peak RSS geodesic '
                   f'{t["peak_rss_mb"]["geodesic"]:.0f} / sparse '
                   f'{t["peak_rss_mb"]["sparse"]:.0f} MiB')
        else:
            fig = (f'ours (refine={t["refine"]}) L {t["length"]:.1f} in {t["seconds"]:.1f} s; '
                   f'LKH-3 ({t["lkh_runs"]} run, {t["lkh_trials"]} trials) L '
                   f'{t["lkh_length"]:.1f} in {t["lkh_seconds"]:.1f} s; ours '
                   f'{t["difference_percent"]:+.2f} %')
        lines.append(f'| {name} | {fig} | {_met(t["met"])} |')
    return lines


def large_n_markdown(result: LargeNResult) -> str:
    """Markdown of ``--large-n``: the scaling table, the targets, the comparisons."""
    opt = result.options
    m = result.machine
    lines = [
        '# Large goal sets (`--large-n`)', '',
        f'Machine: {m.get("cpu")}, {m.get("cores")} cores, shared with other jobs (1-minute '
        f'load average before / after each process: {_load_range(result.plans)}; times of a '
        f'loaded machine are inflated). Code: `{m.get("git")}`. Every plan in a fresh process '
        "(numba kernels loaded from their cache first); peak RSS is the whole process's "
        f'`ru_maxrss` (the interpreter with its libraries and kernels is about '
        f'{m.get("baseline_rss_mb", 0):.0f} MiB of it), "after precompute" the same right '
        'before the plan. Plan time = sum of `Tour.timings` (s). Goals: `sample_goals` in the '
        'largest free-space component, seed 1000 + n, clearance 0.05 m. PDM (%): the mean tour '
        'over the seeds against the best tour any method found in the run for that goal set'
        f'; below {BEST_SEEN_FROM} goals LKH-3 ({opt["lkh_runs"]} run) on the exact goal '
        'matrix joins the reference.', '',
        '![goal scaling](goal_scaling.png)', '',
        f'## Scaling on h2 (`refine=auto`: geodesic up to {opt["sparse_above_goals"]} goals, '
        f'sparse above; {opt["seeds"]} seed(s) per size)', '',
        '| n | refine | plan | ' + ' | '.join(PLAN_STAGES)
        + ' | RSS after precompute MiB | peak RSS MiB | PDM | reference | tours |',
        '|---:|---|---:|' + '---:|' * len(PLAN_STAGES) + '---:|---:|---:|---|---:|']
    for row in result.scaling.rows:
        t = row.solvers['auto']
        plans = [p for p in result.plans if p.case == 'scaling' and p.n == row.n]
        ref = result.references[plans[0].group]
        pdm = percent_above(t.length, ref['length'])
        lines.append(f'| {row.n} | {t.refine} | {t.seconds:.2f} | '
                     + ' | '.join(fmt(t.timings[s], 3) for s in PLAN_STAGES)
                     + f' | {t.precompute_rss_mb:.0f} | {t.peak_rss_mb:.0f} | {fmt(pdm)} '
                       f'| {ref["source"]} | {ref["tours"]} |')
    exp, mem = result.scaling.exponents, result.scaling.memory_exponents
    lines += ['', 'Tours: the distinct tours of that goal set in the run (LKH-3 on the exact '
              'matrix not counted); a goal set planned once has PDM 0 by construction. The '
              'default kick budget is 10 per goal up to 50,000 kicks (`refine_kicks: -1`): from '
              '5000 goals on it stays 50,000, fewer kicks per goal as n grows.',
              '', f'Fitted log-log exponents: plan time {fmt(exp.get("auto"))} over the curve, '
              f'{fmt(exp.get("sparse rows"))} over the sparse rows; peak RSS above the baseline '
              f'{fmt(mem.get("sparse rows"))} over the sparse rows.', '']
    lines += _target_lines(result.targets)
    cmp = [p for p in result.plans if p.case in ('compare', 'square')]
    if cmp:
        lines += ['', '## Every compared plan', '',
                  '| case | map | n | solver | refine | seed | length | PDM | plan | SOM | '
                  'RSS after precompute MiB | peak RSS MiB |',
                  '|---|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|']
        for p in cmp:
            mode = p.refine if p.refine == p.refine_used else f'{p.refine}->{p.refine_used}'
            case = f"{p.case} (the scaling row's run)" if p.shared else p.case
            lines.append(f'| {case} | {p.map} | {p.n} | {p.solver} | '
                         f'{mode if p.solver == "planner" else "–"} | {p.seed} | {p.length:.1f} '
                         f'| {fmt(p.pdm)} | {p.seconds:.2f} | {fmt(p.timings.get("som"))} '
                         f'| {p.precompute_rss_mb:.0f} | {p.peak_rss_mb:.0f} |')
    lines += ['', f'Command: `{result.command}` ({result.total_seconds:.0f} s in all).']
    return '\n'.join(lines) + '\n'
