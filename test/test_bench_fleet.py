"""
Tests of tsp_mds_benchmark --fleet.

The quick run's files and fields, the peers' models on small cases against brute force, and the
options' errors.
"""

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from tsp_mds_planner.bench import cli
from tsp_mds_planner.bench.fleet import (_stored_peers, fleet_grid, FleetCase, route_lengths,
                                         solve_ortools_fleet, solve_pyvrp_fleet,
                                         SPAN_COST_COEFFICIENT)

SHARED = Path(__file__).resolve().parents[1] / '..' / 'shared' / 'maps'


def _points(n: int, k: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random points and their Euclidean matrix (goals first, then the starts)."""
    pts = np.random.default_rng(seed).uniform(0, 10, (n + k, 2))
    return pts, np.linalg.norm(pts[:, None] - pts[None], axis=-1)


def _best(dist: np.ndarray, n: int, k: int, modes: list[str], objective: str) -> float:
    """Brute force over every assignment and order of n goals to k robots."""
    best = np.inf
    for owner in itertools.product(range(k), repeat=n):
        values = []
        for r in range(k):
            mine = [g for g in range(n) if owner[g] == r]
            # Robot r's route as robot 0 of a one-robot matrix view: its start is row n + r.
            view = dist[np.r_[0:n, n + r]][:, np.r_[0:n, n + r]]
            values.append(min(route_lengths(view, n, [list(p)], [modes[r]], [None])[0]
                              for p in itertools.permutations(mine)) if mine else 0.0)
        value = max(values) if objective == 'minmax' else sum(values)
        if objective == 'span':   # OR-Tools' objective: arcs + the span cost
            value = SPAN_COST_COEFFICIENT * max(values) + sum(values)
        best = min(best, value)
    return best


@pytest.mark.parametrize('mode', ['closed', 'open'])
def test_ortools_fleet_model_finds_the_span_optimum_of_small_cases(mode):
    """
    OR-Tools visits every goal once and reaches the brute-force optimum of its objective.

    The objective is arcs + 100 x the longest route, on 6 goals and 2 robots (closed: back to
    the start; open: a free dummy end).
    """
    n, k = 6, 2
    for seed in range(3):
        pts, dist = _points(n, k, seed)
        routes = solve_ortools_fleet(dist, n, k, [mode] * k, [None] * k, seconds=2.0)
        assert sorted(g for r in routes for g in r) == list(range(n))
        lengths = route_lengths(dist, n, routes, [mode] * k, [None] * k)
        assert SPAN_COST_COEFFICIENT * max(lengths) + sum(lengths) == pytest.approx(
            _best(dist, n, k, [mode] * k, 'span'), rel=1e-3)


@pytest.mark.parametrize('mode', ['closed', 'open'])
def test_pyvrp_fleet_model_finds_the_minsum_optimum_of_small_cases(mode):
    """Multi-depot PyVRP reaches the brute-force min-sum of 6 goals and 2 robots."""
    n, k = 6, 2
    for seed in range(3):
        pts, dist = _points(n, k, seed)
        routes = solve_pyvrp_fleet(dist, pts, n, k, [mode] * k, [None] * k, seconds=0.5)
        assert sorted(g for r in routes for g in r) == list(range(n))
        total = sum(route_lengths(dist, n, routes, [mode] * k, [None] * k))
        assert total == pytest.approx(_best(dist, n, k, [mode] * k, 'minsum'), rel=1e-3)


def test_fleet_grid_is_the_issues_instances():
    """The full grid: 6 maps x 2 goal counts x (4 closed + 1 open) + 4 rows of 2000 goals."""
    grid = fleet_grid()
    assert len(grid) == 6 * 2 * 5 + 4
    assert len({c.name for c in grid}) == len(grid)
    assert {c.k for c in grid if c.end_mode == 'open'} == {3}
    assert sorted((c.map, c.k) for c in grid if c.n == 2000) == [
        ('h2', 3), ('h2', 8), ('warehouse', 3), ('warehouse', 8)]


@pytest.mark.parametrize('argv, message', [
    (['--fleet', '--fleet-only', 'nowhere'], 'unknown --fleet-only nowhere'),
    (['--fleet', '--fleet-robots', '0'], '--fleet-robots must be integers >= 1'),
    (['--fleet', '--fleet-ends', 'fixed'], '--fleet-ends takes closed and / or open'),
    (['--fleet', '--fleet-time-limits', 'x'], '--fleet-time-limits takes numbers'),
    (['--fleet', '--fleet-goals', '7', '--fleet-scale-goals', '0'],
     'the --fleet selection matches no instance'),
])
def test_bad_fleet_options_get_one_error_line(argv, message, capsys, tmp_path):
    """A bad --fleet option exits with code 2 and its one error line, before any run."""
    with pytest.raises(SystemExit) as exc:
        cli.main(argv + ['--out', str(tmp_path)])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(not (SHARED / 'ctu' / 'yaml' / 'h2.yaml').is_file()
                    or not (SHARED / 'real').is_dir(),
                    reason='../shared/maps (CTU and real maps beside the repository) is absent')
def test_quick_fleet_run_writes_its_files_and_fields(tmp_path):
    """
    A quick --fleet run writes fleet_quick.json / .md with every field.

    Every solver per instance, valid tours (every goal once, lengths that match the exact
    matrix), the targets, the load and the command, and the scale case from a fresh process.
    """
    assert cli.main(['--fleet', '--quick', '--out', str(tmp_path)]) == 0
    data = json.loads((tmp_path / 'fleet_quick.json').read_text())
    text = (tmp_path / 'fleet_quick.md').read_text()
    assert not (tmp_path / 'fleet.json').exists()
    assert data['runs'][0]['command'] == f'tsp_mds_benchmark --fleet --quick --out {tmp_path}'
    assert data['runs'][0]['uptime_before'] and data['runs'][0]['uptime_after']
    assert data['grid']['missing'] == [] and len(data['instances']) == 6
    for inst in data['instances']:
        assert len(inst['load_average']) == 2
        for sol in [*inst['ours'].values(), *inst['ablation'].values(),
                    *inst['ablation_minsum'].values()]:
            assert sol['every_goal_once']
            assert sol['matrix_difference'] < 1e-6 * max(1.0, sol['makespan'])
            assert sol['makespan'] == pytest.approx(max(sol['lengths']))
        assert set(inst['ablation']) == {'som', 'kmeans', 'random'}
        assert set(inst['ablation_minsum']) == {'som', 'random'}  # min-sum's default: both
        assert inst['ours']['minsum']['total_length'] <= min(
            a['total_length'] for a in inst['ablation_minsum'].values()) + 1e-9
        assert set(inst['peers']) == {'cluster_first', 'ortools_0.5s', 'ortools_1s', 'pyvrp'}
        for name in ('ortools_0.5s', 'ortools_1s', 'pyvrp'):
            assert inst['peers'][name]['every_goal_once']
        assert inst['name'] in text
    targets = data['summary']['targets']
    assert any(t.startswith('min-max: mean makespan') for t in targets)
    assert any(t.startswith('min-sum: total within') for t in targets)
    scale = data['scale']
    assert (scale['n'], scale['k']) == (300, 3)
    assert scale['every_goal_once'] and scale['collision_free']
    assert scale['peak_rss_mb'] >= scale['precompute_rss_mb'] > 0
    assert '## Targets' in text and '## Scale case' in text and 'uptime' in text
    # --render re-scores the JSON alone into the same Markdown.
    assert cli.main(['--render', str(tmp_path / 'fleet_quick.json'),
                     '--out', str(tmp_path / 'again')]) == 0
    assert (tmp_path / 'again' / 'fleet_quick.md').read_text() == text


def _instance(name: str, n: int, ours: float, ours_s: float, ortools: dict[float, float],
              minsum: float, pyvrp: float | None) -> dict:
    """Return a fleet.json instance with the given makespans and totals."""
    peers = {f'ortools_{t:g}s': {'makespan': v, 'total_length': 2 * v, 'seconds': t,
                                 'time_limit': t} for t, v in ortools.items()}
    peers['cluster_first'] = {'makespan': 1.1 * ours, 'total_length': 0.0, 'seconds': 0.1}
    if pyvrp is not None:
        peers['pyvrp'] = {'makespan': 0.0, 'total_length': pyvrp, 'seconds': 30.0,
                          'time_limit': 30.0}
    mine = {'makespan': ours, 'total_length': 0.0, 'seconds': ours_s}
    return {'name': name, 'n': n, 'k': 3, 'end_mode': 'closed', 'load_average': [None, None],
            'ours': {'minmax': mine, 'minsum': {'makespan': 0.0, 'total_length': minsum,
                                                'seconds': 1.0}},
            'ablation': {'som': mine, 'kmeans': dict(mine, makespan=1.2 * ours),
                         'random': dict(mine, makespan=1.5 * ours)},
            'peers': peers}


def test_fleet_summary_scores_the_issues_targets():
    """
    The summary scores every target of the issue from known figures.

    Gaps against the longest OR-Tools limit, the share within 3 %, the time ratio for n <= 500,
    n = 2000 against the shortest limit, min-sum against PyVRP, the ablation's gaps per split.
    """
    from tsp_mds_planner.bench.fleet import fleet_summary

    rows = [_instance('a', 100, 101.0, 1.0, {10: 110.0, 60: 100.0}, 100.5, 100.0),
            _instance('b', 500, 95.0, 5.0, {10: 99.0, 60: 100.0}, 99.0, 100.0),
            _instance('c', 2000, 98.0, 12.0, {10: 99.0, 60: 97.0}, 100.0, None)]
    s = fleet_summary(rows, None)
    t = s['targets']
    mean = t['min-max: mean makespan <= OR-Tools 60 s + 1 %']
    assert mean['mean_gap'] == pytest.approx((1.0 - 5.0 + 100 * (98 / 97 - 1)) / 3)
    assert mean['met']
    share = t['min-max: makespan <= OR-Tools + 3 % on >= 95 % of the instances']
    assert share['share'] == pytest.approx(100.0) and share['met']
    ratio = t["min-max: time <= 0.1 x OR-Tools' limit (n <= 500)"]
    assert ratio['max_ratio'] == pytest.approx(5.0 / 60.0) and ratio['met']
    large = t['n = 2000: makespan ahead of OR-Tools 10 s in <= 10 s']
    assert large['gaps'] == [pytest.approx(100 * (98 / 99 - 1))] and not large['met']
    minsum = t['min-sum: total within 1 % of PyVRP on every instance, in <= 3 s (n <= 500)']
    assert minsum['worst_gap'] == pytest.approx(0.5) and minsum['met']
    assert s['ablation']['kmeans']['mean_gap_vs_best_split'] == pytest.approx(20.0)
    assert s['ablation']['random']['mean_gap_vs_best_split'] == pytest.approx(50.0)


def test_a_scale_case_without_result_fails_its_target():
    """A scale case whose process failed or timed out is scored as not met, with its error."""
    from tsp_mds_planner.bench.fleet import fleet_summary

    scale = {'map': 'h2', 'n': 20000, 'k': 10, 'error': 'timed out', 'seconds': 600.0}
    targets = fleet_summary([], scale)['targets']
    (name, target), = targets.items()
    assert name.startswith('scale: 20000 goals, k = 10 on h2')
    assert target['error'] == 'timed out' and not target['met']


def test_stored_peers_are_reused_only_for_the_same_instance():
    """--fleet-reuse-peers keeps OR-Tools / PyVRP of the very same goals and starts, marked."""
    case = FleetCase('h2', 100, 3)
    starts = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    stored = {'goal_seed': case.goal_seed, 'start_seed': case.start_seed,
              'starts': starts.tolist(), 'load_average': [[1.0, 1.0, 1.0], None],
              'git': 'abc1234', 'started': '2026-12-18 18:00:00 UTC',
              'peers': {'cluster_first': {'makespan': 9.0},
                        'ortools_60s': {'makespan': 5.0, 'time_limit': 60.0},
                        'pyvrp': {'total_length': 12.0, 'time_limit': 30.0}}}
    reused = _stored_peers(stored, case, starts)
    assert set(reused) == {'ortools_60s', 'pyvrp'}  # cluster-first is ours: it runs again
    assert reused['ortools_60s']['makespan'] == 5.0
    assert reused['pyvrp']['reused_from'] == {'load_average': [[1.0, 1.0, 1.0], None],
                                              'git': 'abc1234',
                                              'started': '2026-12-18 18:00:00 UTC'}
    assert _stored_peers(stored, FleetCase('h2', 100, 5), starts) is None   # other seeds
    assert _stored_peers(stored, case, starts + 0.5) is None                # other starts
    assert _stored_peers(None, case, starts) is None
    assert _stored_peers({**stored, 'peers': {'cluster_first': {}}}, case, starts) is None
