"""Tests of ``tsp_mds_benchmark`` on a tiny suite (in-process) and of the synthetic maps."""

import json
from pathlib import Path

import numpy as np
import pytest

from tsp_mds_planner.bench import benchmark
from tsp_mds_planner.tools import synthetic_maps
from tsp_mds_planner import load_map, PolygonMap, TourPlanner

REPO = Path(__file__).resolve().parents[1]
MAPS = REPO / 'config' / 'maps'
TINY = ('complex2_8', 'potholes17', 'corridors_40')


@pytest.fixture(scope='module')
def report_dir(tmp_path_factory):
    """Run the benchmark once on the tiny suite with both peers and plots."""
    pytest.importorskip('elkai')
    pytest.importorskip('ortools')
    pytest.importorskip('matplotlib')
    out = tmp_path_factory.mktemp('bench')
    code = benchmark.main(['--instances', ','.join(TINY), '--seeds', '2', '--no-scaling',
                           '--ortools-seconds', '0.1', '--ref-runs', '3',
                           '--precompute-repeats', '1', '--out', str(out)])
    assert code == 0
    return out


def test_json_structure(report_dir):
    """results.json holds every instance with modes, peers, reference and the summary."""
    report = json.loads((report_dir / 'results.json').read_text())
    assert report['options']['seeds'] == 2
    assert report['machine']['cores'] >= 1
    assert [r['name'] for r in report['instances']] == list(TINY)
    for r in report['instances']:
        ref = r['reference']['length']
        assert ref > 0
        assert set(r['precompute']) == set(benchmark.PRECOMPUTE_STAGES)
        for mode in benchmark.MODES:
            m = r['modes'][mode]
            assert len(m['runs']) == 2
            assert m['pdb'] >= -1e-9 and m['pdm'] >= m['pdb'] - 1e-9
            assert set(m['stage_seconds']) == set(benchmark.PLAN_STAGES)
        for peer in ('lkh', 'ortools'):
            assert r['peers'][peer]['length'] >= ref - 1e-9
            assert r['peers'][peer]['seconds'] > 0
            assert sorted(r['peers'][peer]['order']) == list(range(r['n']))
    potholes = report['instances'][1]
    assert potholes['n'] == 17 and potholes['paper_row'] == 'potholes'
    assert potholes['reference']['matches_paper']
    assert 'geodesic mean PDM <= 1 %' in report['summary']['targets']


def test_markdown_structure(report_dir):
    """results.md has the three tables with one row per instance, and the tour figures."""
    text = (report_dir / 'results.md').read_text()
    for heading in ('## Table 1', '## Table 2', '## Table 3', '## Summary', '### Targets'):
        assert heading in text
    header = next(line for line in text.splitlines() if line.startswith('| Problem | n | L_ref'))
    assert 'paper PDM' in header and 'T_MDS' in header and 'T_SOM' in header
    rows = [line for line in text.splitlines() if line.startswith('| potholes*')]
    assert len(rows) == 1 and '| 88.5 |' in rows[0]
    assert (report_dir / 'tour_potholes17.png').stat().st_size > 1000


def test_render_from_json(report_dir, tmp_path):
    """--render re-writes the Markdown from results.json alone."""
    assert benchmark.main(['--render', str(report_dir / 'results.json'),
                           '--out', str(tmp_path)]) == 0
    assert (tmp_path / 'results.md').read_text() == (report_dir / 'results.md').read_text()


def test_scaling_curves_and_plot(tmp_path):
    """Both scaling curves produce rows, exponents and a PNG on tiny sizes."""
    pytest.importorskip('matplotlib')
    opts = benchmark.Options(seeds=1, peers=False)
    benchmark.warm_up()
    pre = benchmark.scaling_precompute((2, 3, 4), opts)
    assert [r['vertices'] for r in pre['rows']] == [20, 40, 68]
    smap = synthetic_maps.corridors(seed=8)
    planner = TourPlanner.precompute(PolygonMap.from_rings(smap.boundary, smap.obstacles))
    goals = benchmark.scaling_goals(planner, (10, 20, 40), opts, 'corridors')
    assert [r['n'] for r in goals['rows']] == [10, 20, 40]
    assert set(goals['exponents']) == {'none', 'embedding', 'geodesic', 'lkh'}
    benchmark.plot_scaling({'precompute': pre, 'goals': goals}, tmp_path)
    assert (tmp_path / 'scaling.png').stat().st_size > 1000


def test_suite_goals_deterministic():
    """Generated goal sets are reproducible, inside the free space and of the Table's size."""
    a = benchmark.build_suite(['jh_80', 'pb_104'], MAPS)
    b = benchmark.build_suite(['jh_80', 'pb_104'], MAPS)
    for x, y, n in zip(a, b, (80, 104)):
        assert len(x.goals) == n
        np.testing.assert_array_equal(x.goals, y.goals)
        mfile = load_map(MAPS / x.map_file)
        pmap = PolygonMap.from_rings(mfile.boundary, mfile.obstacles)
        assert np.all(pmap.component_of(x.goals) == 0)


@pytest.mark.parametrize('name', sorted(synthetic_maps.DEFAULT_MAPS))
def test_synthetic_yaml_matches_generator(name):
    """Every config/maps/<name>.yaml is what its generator writes, with 30-250 goals."""
    smap, goals = synthetic_maps.default_map(name)
    mfile = load_map(MAPS / f'{name}.yaml')
    np.testing.assert_allclose(mfile.boundary, smap.boundary)
    assert len(mfile.obstacles) == len(smap.obstacles)
    np.testing.assert_allclose(mfile.goals, goals)
    assert 30 <= len(goals) <= 250
    pmap = PolygonMap.from_rings(mfile.boundary, mfile.obstacles)
    assert np.all(pmap.component_of(goals) == 0)


def test_peers_agree_on_a_small_matrix():
    """LKH and OR-Tools peers return permutations starting at 0 with the optimal length."""
    pytest.importorskip('elkai')
    pytest.importorskip('ortools')
    rng = np.random.default_rng(0)
    pts = rng.uniform(size=(12, 2))
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    lkh = benchmark.solve_lkh(dist, runs=2)
    ort = benchmark.solve_ortools(dist, seconds=0.2)
    for order in (lkh, ort):
        assert order[0] == 0 and sorted(order) == list(range(12))
    assert benchmark.tour_length(dist, ort) >= benchmark.tour_length(dist, lkh) - 1e-6
