"""tsp_mds_benchmark --fleet: the quick run's files and fields, the peers' models on small
cases against brute force, and the options' errors."""

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from tsp_mds_planner.bench import cli
from tsp_mds_planner.bench.fleet import (fleet_grid, route_lengths, solve_ortools_fleet,
                                         solve_pyvrp_fleet, SPAN_COST_COEFFICIENT)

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
    """OR-Tools visits every goal once and reaches the brute-force optimum of its objective
    (arcs + 100 x the longest route) on 6 goals and 2 robots (closed: back to the start; open:
    a free dummy end)."""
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
    """PyVRP (multi-depot, each robot its own start depot) reaches the brute-force min-sum
    total on 6 goals and 2 robots."""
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
    """--fleet --quick writes fleet_quick.json / .md with every solver per instance, valid
    tours (every goal once, lengths that match the exact matrix), the targets, the load and
    the command, and the scale case from a fresh process."""
    assert cli.main(['--fleet', '--quick', '--out', str(tmp_path)]) == 0
    data = json.loads((tmp_path / 'fleet_quick.json').read_text())
    text = (tmp_path / 'fleet_quick.md').read_text()
    assert not (tmp_path / 'fleet.json').exists()
    assert data['runs'][0]['command'] == f'tsp_mds_benchmark --fleet --quick --out {tmp_path}'
    assert data['runs'][0]['uptime_before'] and data['runs'][0]['uptime_after']
    assert data['grid']['missing'] == [] and len(data['instances']) == 6
    for inst in data['instances']:
        assert len(inst['load_average']) == 2
        for sol in [*inst['ours'].values(), *inst['ablation'].values()]:
            assert sol['every_goal_once']
            assert sol['matrix_difference'] < 1e-6 * max(1.0, sol['makespan'])
            assert sol['makespan'] == pytest.approx(max(sol['lengths']))
        assert set(inst['ablation']) == {'som', 'kmeans', 'random'}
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
