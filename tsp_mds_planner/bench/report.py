"""Benchmark output: Markdown tables of the suite, its ablations and summary, JSON files."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .results import (AblationResult, COMPARED_MODES, InitAblationResult, InstanceResult,
                      PLAN_STAGES, PRECOMPUTE_STAGES, Report)
from .suite import PAPER_TABLE, PAPER_TBA_MEAN_PDM, REAL_INSTANCES

__all__ = ['ablation_init_markdown', 'ablation_markdown', 'kicks_to_reach', 'markdown',
           'readiness_lines', 'write_json', 'write_report']


def fmt(value: float | None, digits: int = 2) -> str:
    """Return a figure with ``digits`` decimals, '–' for none, no '-0.00'."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return '–'
    text = f'{value:.{digits}f}'
    return text[1:] if text.startswith('-') and float(text) == 0.0 else text


def _t(value: float | None) -> str:
    if value is None:
        return '–'
    return f'{value:.3f}' if value < 10 else f'{value:.1f}'


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, 3)
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def _load_range(results: Sequence[InstanceResult]) -> str:
    loads = [x for r in results for x in r.load_average if x is not None]
    return f'{min(loads):.1f}–{max(loads):.1f}' if loads else 'not recorded'


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f'not JSON serializable: {type(obj)}')


def _table1(res: Sequence[InstanceResult]) -> list[str]:
    lines = [
        "## Table 1: seed Table layout (refine=none is the paper's method)", '',
        '| Problem | n | L_ref | paper L_opt | PDM | PDB | T | T_MDS | T_SOM '
        '| paper PDM | paper PDB | paper T | paper T_MDS | paper T_SOM |',
        '|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    for r in res:
        m = r.modes['none']
        t_total = r.precompute_seconds + m.plan_seconds
        star = '*' if r.name in REAL_INSTANCES else ''
        paper = PAPER_TABLE.get(r.paper_row) if r.paper_row else None
        cells = ([f'{r.paper_row}{star}' if paper else r.name, str(r.n),
                  fmt(r.reference.length, 1)]
                 + ([fmt(paper[0], 1)] if paper else ['–'])
                 + [fmt(m.pdm), fmt(m.pdb), _t(t_total), _t(r.precompute['MDS']),
                    _t(m.stage_seconds['som'])]
                 + ([fmt(paper[1]), fmt(paper[2]), _t(paper[3]), _t(paper[4]), _t(paper[5])]
                    if paper else ['–'] * 5))
        lines.append('| ' + ' | '.join(cells) + ' |')
    return lines


def _table2(res: Sequence[InstanceResult]) -> list[str]:
    lines = ['## Table 2: refinement modes and peers (per-request times)', '',
             '| Problem | n | L_ref | none PDM | none PDB | none T | embedding PDM | embedding '
             'PDB | embedding T | geodesic PDM | geodesic PDB | geodesic T | (a) LKH PD | (a) T '
             '| (b) OR-Tools PD | (b) T | (a)/geodesic | (a)/none | (b)/geodesic |',
             '|---|---:|---:|' + '---:|' * 16]
    for r in res:
        cells = [r.name, str(r.n), fmt(r.reference.length, 1)]
        for mode in COMPARED_MODES:
            m = r.modes[mode]
            cells += [fmt(m.pdm), fmt(m.pdb), _t(m.plan_seconds)]
        if r.peers:
            a, b = r.peers['lkh'], r.peers['ortools']
            geo, none = r.modes['geodesic'].plan_seconds, r.modes['none'].plan_seconds
            cells += [fmt(a.pd), _t(a.seconds), fmt(b.pd), _t(b.seconds),
                      fmt(a.seconds / geo, 1), fmt(a.seconds / none, 1), fmt(b.seconds / geo, 1)]
        else:
            cells += ['–'] * 7
        lines.append('| ' + ' | '.join(cells) + ' |')
    return lines


def _table3(res: Sequence[InstanceResult]) -> list[str]:
    lines = ['## Table 3: precompute split (s) and geodesic-mode plan split (s)', '',
             '| Problem | V | reflex | CDT vertices | vis. graph | shortest paths | CDT | vertex '
             'dist. | MDS | precompute | stress | lifting | SOM | goal matrix | refinement | '
             'evaluation |', '|---|' + '---:|' * 15]
    for r in res:
        p, s = r.precompute, r.modes['geodesic'].stage_seconds
        cells = ([r.name, str(r.map_vertices), str(r.reflex_vertices), str(r.cdt_vertices)]
                 + [_t(p[k]) for k in PRECOMPUTE_STAGES]
                 + [_t(r.precompute_seconds), fmt(r.stress, 4)]
                 + [_t(s[k]) for k in PLAN_STAGES])
        lines.append('| ' + ' | '.join(cells) + ' |')
    return lines


def _summary_lines(report: Report) -> list[str]:
    summ = report.summary
    lines = ['## Summary', '',
             '| | none | embedding | geodesic | (a) LKH | (b) OR-Tools |',
             '|---|---:|---:|---:|---:|---:|',
             '| mean PDM over the suite (%) | ' + ' | '.join(
                 fmt(summ.mean_pdm.get(k)) for k in (*COMPARED_MODES, 'lkh', 'ortools'))
             + ' |', '',
             f'Seed paper (TBA) mean PDM over its whole Table: {PAPER_TBA_MEAN_PDM} %.', '',
             '### Targets', '']
    for name, t in summ.targets.items():
        detail = {k: _rounded(v) for k, v in t.items()
                  if k != 'met' and not (k == 'rows' and isinstance(v, list))}
        lines.append(f'- {"MET" if t["met"] else "NOT MET"}: {name} — '
                     + json.dumps(detail, default=_json_default))
    checks = [r for r in report.instances if r.reference.paper_L_opt is not None]
    if checks:
        lines += ['', "### Reference check (instances with the seed's goals)", '']
        for r in checks:
            ref = r.reference
            lines.append(f'- {r.name}: LKH-3 ({ref.lkh_runs} runs) {ref.lkh_length:.2f}'
                         f' vs paper L_opt {ref.paper_L_opt} — '
                         f'{"within" if ref.matches_paper else "NOT within"} 0.1 %')
    return lines


def _scaling_lines(report: Report) -> list[str]:
    sc = report.scaling
    if sc is None:
        return []
    lines = ['', '## Scaling', '', '![scaling](scaling.png)', '']
    pre = sc.precompute
    if pre:
        lines.append(f'- Precompute vs map vertices (dense_grid, '
                     f'{pre.rows[0].vertices}–{pre.rows[-1].vertices} vertices): '
                     f'fitted exponent {fmt(pre.exponent)}; per stage ' + ', '.join(
                         f'{k} {fmt(v)}' for k, v in pre.stage_exponents.items()) + '.')
    goals = sc.goals
    if goals:
        keys = (*COMPARED_MODES, 'lkh')
        lines.append(f'- Plan time vs goals ({goals.map}, n = {goals.rows[0].n}–'
                     f'{goals.rows[-1].n}): fitted exponents ' + ', '.join(
                         f'{k} {fmt(v)}' for k, v in goals.exponents.items()) + '.')
        lines += ['', '| n | ' + ' | '.join(f'{k} T' for k in keys) + ' | '
                  + ' | '.join(f'{k} L' for k in keys) + ' |', '|---:|' + '---:|' * 8]
        for row in goals.rows:
            got = row.solvers
            lines.append(f'| {row.n} | ' + ' | '.join(
                _t(got[k].seconds) if k in got else '–' for k in keys)
                + ' | ' + ' | '.join(fmt(got[k].length, 1) if k in got else '–'
                                     for k in keys) + ' |')
    return lines


def readiness_lines(sections: dict[str, Any]) -> list[str]:
    """Markdown of the fresh-process sections present in ``sections``."""
    from .readiness import (plan_time_markdown, precompute_scaling_markdown,
                            real_maps_markdown, targets_markdown)

    lines: list[str] = []
    if sections.get('real_maps'):
        lines += real_maps_markdown(sections['real_maps'])
    if sections.get('plan_time'):
        lines += plan_time_markdown(sections['plan_time'])
    if sections.get('precompute_memory'):
        lines += precompute_scaling_markdown(sections['precompute_memory'])
    if sections.get('readiness_targets'):
        lines += targets_markdown(sections['readiness_targets'])
    return lines


def markdown(report: Report) -> str:
    """Markdown of a report: the three tables, summary, targets, scaling and figures."""
    res = report.instances
    opt = report.options
    lines = [
        '# tsp_mds_benchmark results', '',
        f'Machine: {report.machine["cpu"]}, {report.machine["cores"]} cores (shared); '
        f'{opt["seeds"]} seeds per mode; embedding m = {opt["embedding_dim"]}; '
        f'peer (a) LKH-3 (elkai) runs = {opt["lkh_runs"]}; peer (b) OR-Tools GLS time limit = '
        f'{opt["ortools_seconds"]} s x max(1, n/100); L_ref = best of LKH-3 with '
        f'{opt["ref_runs"]} runs and every tour of the run. Command: `{report.command}`.', '',
        'PDM / PDB: % above L_ref of the mean / best tour over the seeds. Times in seconds '
        f'(1-minute load average during the run: {_load_range(res)}; times of a loaded machine '
        'are inflated). '
        "Rows marked * use the seed's own goals (same instance); other CTU rows use the same "
        "map with different (random, seeded) goals, so the paper's figures are only indicative "
        'there; synthetic rows have no paper figures.', '']
    lines += _table1(res)
    lines += ['', 'T = precompute + mean plan time; T_MDS = embedding (MDS) stage; T_SOM = mean '
              "SOM time (the paper's T_MDS/T_SOM are the same stages on its own machine and "
              'code).', '']
    lines += _table2(res)
    lines += ['']
    lines += _table3(res)
    lines += ['']
    lines += _summary_lines(report)
    lines += _scaling_lines(report)
    lines += readiness_lines(report.readiness)
    if report.figures:
        lines += ['', '## Tours', ''] + [f'![{f}]({f})' for f in report.figures]
    return '\n'.join(lines) + '\n'


def ablation_markdown(ablation: AblationResult) -> str:
    """Markdown tables of an ablation: PDM of every refine mode, then stress and precompute."""
    labels = list(ablation.means)
    lines = ['## Embedding options (ablation)', '',
             'PDM (%) of refine=' + ' / '.join(COMPARED_MODES) + f' over {ablation.seeds} '
             'seeds, against LKH-3.', '',
             '| Problem | n | ' + ' | '.join(labels) + ' |',
             '|---|---:|' + '---|' * len(labels)]
    rows = [(r.name, str(r.n), r.variants) for r in ablation.rows]
    rows.append(('**mean**', '', ablation.means))
    for name, n, variants in rows:
        lines.append(f'| {name} | {n} | ' + ' | '.join(
            ' / '.join(f'{v[m]:.2f}' for m in COMPARED_MODES)
            for v in (variants[k] for k in labels)) + ' |')
    lines += ['', 'Normalized stress of the embedding over all vertex pairs (over the fixed '
              'sample that diagnostics report, in brackets; precompute in seconds).', '',
              '| Problem | n | ' + ' | '.join(labels) + ' |',
              '|---|---:|' + '---|' * len(labels)]
    for name, n, variants in rows:
        lines.append(f'| {name} | {n} | ' + ' | '.join(
            f'{v.get("full_stress", float("nan")):.4f} ({v["stress"]:.4f}; '
            f'{v["precompute_seconds"]:.2f} s)' for v in (variants[k] for k in labels)) + ' |')
    return '\n'.join(lines) + '\n'


def kicks_to_reach(budgets: Sequence[int], pdm: Sequence[float], target: float) -> float:
    """
    Kicks per goal at which the curve ``pdm`` over ``budgets`` first reaches ``target``.

    Interpolated between the two budgets around it (linearly in the number of kicks from
    budget 0, else in its logarithm); ``inf`` if the curve never gets there.
    """
    for j, (b, v) in enumerate(zip(budgets, pdm)):
        if v <= target + 1e-12:
            if j == 0:
                return float(b)
            b0, v0 = budgets[j - 1], pdm[j - 1]
            f = (v0 - target) / (v0 - v)
            if b0 == 0:
                return float(f * b)
            return float(math.exp(math.log(b0) + f * (math.log(b) - math.log(b0))))
    return math.inf


def _kicks_text(kicks: float) -> str:
    return 'not reached' if math.isinf(kicks) else f'{kicks:.1f} n'


#: What the refinement of an initial-tour ablation works on, by its ``refine``.
_INIT_REFINEMENT = {
    'geodesic': 'the exact geodesic goal matrix, its `geodesic_neighbours` nearest candidates',
    'sparse': 'the sparse mode (no goal matrix: the `geodesic_neighbours` + 5 nearest goals in '
              'R^m by a KD-tree, re-ranked by exact geodesics, every exact distance computed '
              'when the search needs it)'}
#: Budgets of the SOM start (kicks per goal) whose PDM the other starts are asked to reach.
INIT_MATCH_BUDGETS = (1, 3, 10)


def ablation_init_markdown(result: InitAblationResult) -> str:
    """Markdown of ``--ablation-init``: mean PDM per goal count, then every curve."""
    budgets = ['0' if b == 0 else ('n' if b == 1 else f'{b}n') for b in result.budgets]
    means = result.means()
    seeds = sorted({(r.n, r.seeds) for r in result.rows})
    lines = ['## Initial tours (ablation)', '',
             f'Every start is refined alike: {_INIT_REFINEMENT[result.refine]} and the '
             'iterated local search of `ordering/local_search.py`, continued from kick budget '
             'to kick budget (0: the '
             'plain 2-opt + Or-opt local search). PDM (%): mean tour over the seeds against the '
             'best tour any start reached on that instance (or LKH-3 where shorter, up to '
             f'{max([r.n for r in result.rows if r.lkh_length is not None], default=0)} '
             "goals). Times (s): mean wall time to reach the budget, the start's "
             'construction included (the SOM start: lifting + SOM); the goal matrix and the '
             'neighbour lists, common to every start, are listed apart. Seeds: '
             + ', '.join(f'{s} for n = {n}' for n, s in seeds) + '.', '',
             '### Mean PDM over the maps', '',
             '| n | start | start tour | ' + ' | '.join(f'PDM {b}' for b in budgets) + ' |',
             '|---:|---|---:|' + '---:|' * len(budgets)]
    for n, starts in means.items():
        rows = [r for r in result.rows if r.n == n]
        for start, pdm in starts.items():
            first = float(np.mean([r.starts[start].start_pdm for r in rows]))
            lines.append(f'| {n} | {start} | {fmt(first)} | '
                         + ' | '.join(fmt(v) for v in pdm) + ' |')
    if 'som' in result.starts:
        match = [b for b in INIT_MATCH_BUDGETS if b in result.budgets]
        lines += ['', '### Kicks the other starts need to match the SOM start', '',
                  "Kicks per goal at which a start's mean PDM (above) reaches the SOM "
                  "start's mean PDM at the budget of the column (interpolated; fewer than "
                  "the column's budget: that start needs fewer kicks than the SOM start).", '',
                  '| n | start | ' + ' | '.join(f'SOM at {b}n' for b in match) + ' |',
                  '|---:|---|' + '---:|' * len(match)]
        for n, starts in means.items():
            for start, pdm in starts.items():
                if start == 'som':
                    continue
                lines.append(f'| {n} | {start} | ' + ' | '.join(
                    _kicks_text(kicks_to_reach(result.budgets, pdm,
                                               starts['som'][result.budgets.index(b)]))
                    for b in match) + ' |')
    lines += ['', '### Every instance', '',
              '| map | n | goal matrix (s) | start | ' + ' | '.join(f'PDM {b}' for b in budgets)
              + ' | ' + ' | '.join(f't {b}' for b in budgets) + ' |',
              '|---|---:|---:|---|' + '---:|' * (2 * len(budgets))]
    for r in result.rows:
        for start, c in r.starts.items():
            lines.append(f'| {r.map} | {r.n} | {fmt(r.matrix_seconds)} | {start} | '
                         + ' | '.join(fmt(v) for v in c.pdm) + ' | '
                         + ' | '.join(fmt(v, 3) for v in c.mean_seconds) + ' |')
    lines += ['', 'Reference per instance: '
              + ', '.join(f'{r.map} {r.n}: {r.reference:.1f} ({r.reference_source})'
                          for r in result.rows) + '.']
    if result.command:
        lines += ['', f'Command: `{result.command}` ({result.total_seconds:.0f} s in all).']
    return '\n'.join(lines) + '\n'


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON (numpy scalars and arrays converted)."""
    path.write_text(json.dumps(data, indent=1, default=_json_default) + '\n', encoding='utf-8')


def write_report(report: Report, out: Path) -> None:
    """Write ``results.json`` and ``results.md`` of ``report`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / 'results.json', report.to_dict())
    (out / 'results.md').write_text(markdown(report), encoding='utf-8')
