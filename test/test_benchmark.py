"""Tests of ``tsp_mds_benchmark`` on a tiny suite (in-process) and of the synthetic maps."""

import json
import re
import shutil

from conftest import CTU_DIR, ctu_map, CTU_SKIP_REASON, REPO
import numpy as np
import pytest
from tsp_mds_planner import load_map, PolygonMap, TourPlanner
from tsp_mds_planner.bench import cli, peers, probe, readiness, runner
from tsp_mds_planner.bench import report as bench_report
from tsp_mds_planner.bench.plots import plot_precompute_memory, plot_scaling
from tsp_mds_planner.bench.results import COMPARED_MODES
from tsp_mds_planner.bench.results import (InstanceResult, PLAN_STAGES, PRECOMPUTE_STAGES,
                                           Report, Scaling)
from tsp_mds_planner.bench.suite import (build_suite, CTU_MAPS_ENV, default_ctu_dir,
                                         MapLocations, SuiteError)
from tsp_mds_planner.bench.summary import summarize
from tsp_mds_planner.ordering.local_search import nearest_neighbours
from tsp_mds_planner.ordering.tours import tour_length
from tsp_mds_planner.tools import synthetic_maps

MAPS = REPO / 'config' / 'maps'
TINY = ('complex2_8', 'potholes17', 'corridors_40')


@pytest.fixture(scope='module')
def report_dir(tmp_path_factory):
    """Run the benchmark once on the tiny suite with both peers and plots."""
    pytest.importorskip('elkai')
    pytest.importorskip('ortools')
    pytest.importorskip('matplotlib')
    if not CTU_DIR.is_dir():
        pytest.skip(CTU_SKIP_REASON)
    out = tmp_path_factory.mktemp('bench')
    code = cli.main(['--instances', ','.join(TINY), '--seeds', '2', '--no-scaling',
                     '--ortools-seconds', '0.1', '--ref-runs', '3', '--precompute-repeats', '1',
                     '--ctu-dir', str(CTU_DIR), '--out', str(out)])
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
        assert set(r['precompute']) == set(PRECOMPUTE_STAGES)
        for mode in COMPARED_MODES:
            m = r['modes'][mode]
            assert len(m['runs']) == 2
            assert m['pdb'] >= -1e-9 and m['pdm'] >= m['pdb'] - 1e-9
            assert set(m['stage_seconds']) == set(PLAN_STAGES)
        for peer in ('lkh', 'ortools'):
            assert r['peers'][peer]['length'] >= ref - 1e-9
            assert r['peers'][peer]['seconds'] > 0
            assert sorted(r['peers'][peer]['order']) == list(range(r['n']))
        assert 'runs' in r['peers']['lkh'] and 'time_limit' in r['peers']['ortools']
    potholes = report['instances'][1]
    assert potholes['n'] == 17 and potholes['paper_row'] == 'potholes'
    assert potholes['reference']['matches_paper']
    assert 'geodesic mean PDM <= 1 %' in report['summary']['targets']


def test_results_json_round_trips_through_dataclasses(report_dir):
    """results.json read into the result dataclasses writes back the same JSON."""
    data = json.loads((report_dir / 'results.json').read_text())
    instances = [InstanceResult.from_dict(r) for r in data['instances']]
    report = Report.from_dict(data, summarize(instances))
    assert json.loads(json.dumps(report.to_dict())) == data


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
    assert cli.main(['--render', str(report_dir / 'results.json'), '--out', str(tmp_path)]) == 0
    assert (tmp_path / 'results.md').read_text() == (report_dir / 'results.md').read_text()


def test_scaling_curves_and_plot(tmp_path):
    """Both scaling curves produce rows, exponents and a PNG on tiny sizes."""
    pytest.importorskip('matplotlib')
    opts = runner.Options(seeds=1, peers=False)
    runner.warm_up()
    pre = runner.scaling_precompute((2, 3, 4), opts)
    assert [r.vertices for r in pre.rows] == [20, 40, 68]
    smap = synthetic_maps.corridors(seed=8)
    planner = TourPlanner.precompute(PolygonMap.from_rings(smap.boundary, smap.obstacles))
    goals = runner.scaling_goals(planner, (10, 20, 40), opts, 'corridors')
    assert [r.n for r in goals.rows] == [10, 20, 40]
    assert all(set(r.solvers) == set(COMPARED_MODES) for r in goals.rows)
    assert set(goals.exponents) == {*COMPARED_MODES, 'lkh'}
    plot_scaling(Scaling(precompute=pre, goals=goals), tmp_path)
    assert (tmp_path / 'scaling.png').stat().st_size > 1000


def test_suite_goals_deterministic():
    """Generated goal sets are reproducible, inside the free space and of the Table's size."""
    if not CTU_DIR.is_dir():
        pytest.skip(CTU_SKIP_REASON)
    where = MapLocations(MAPS, CTU_DIR)
    a = build_suite(['jh_80', 'pb_104'], where)
    b = build_suite(['jh_80', 'pb_104'], where)
    for x, y, n in zip(a, b, (80, 104)):
        assert len(x.goals) == n
        np.testing.assert_array_equal(x.goals, y.goals)
        mfile = load_map(where.path(x.map_file))
        pmap = PolygonMap.from_rings(mfile.boundary, mfile.obstacles)
        assert np.all(pmap.component_of(x.goals) == 0)


def test_unknown_instance_is_an_exception_not_an_exit():
    """build_suite raises SuiteError (a ValueError) naming an unknown instance."""
    with pytest.raises(SuiteError, match='unknown instances: nope'):
        build_suite(['nope'], MapLocations(MAPS, CTU_DIR))


def test_missing_ctu_maps_give_a_one_line_error(tmp_path, capsys):
    """A CTU instance without the CTU maps exits with code 2 and names the folder and option."""
    missing = tmp_path / 'no_ctu'
    with pytest.raises(SystemExit) as exc:
        cli.main(['--instances', 'complex2_8', '--ctu-dir', str(missing),
                  '--out', str(tmp_path / 'out')])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: CTU map ctu/complex2.yaml not found')
    assert str(missing) in lines[0] and '--ctu-dir' in lines[0] and CTU_MAPS_ENV in lines[0]
    assert not (tmp_path / 'out' / 'results.json').exists()


def test_synthetic_instances_need_no_ctu_maps(tmp_path):
    """Synthetic instances are built without any CTU maps folder."""
    (suite,) = build_suite(['corridors_40'], MapLocations(MAPS, tmp_path / 'no_ctu'))
    assert suite.map_file == 'corridors.yaml' and len(suite.goals) == 40


def test_ctu_folder_from_environment_and_option(tmp_path, monkeypatch):
    """The environment variable sets the default CTU folder; --ctu-dir runs on another one."""
    pytest.importorskip('elkai')
    source = ctu_map('yaml/complex2.yaml')
    other = tmp_path / 'ctu'
    (other / 'yaml').mkdir(parents=True)
    shutil.copy2(source, other / 'yaml' / 'complex2.yaml')
    monkeypatch.setenv(CTU_MAPS_ENV, str(other))
    assert default_ctu_dir() == other
    assert MapLocations.default().path('ctu/complex2.yaml') == other / 'yaml' / 'complex2.yaml'
    monkeypatch.delenv(CTU_MAPS_ENV)
    assert default_ctu_dir(REPO) == REPO / '..' / 'shared' / 'maps' / 'ctu'
    out = tmp_path / 'out'
    assert cli.main(['--instances', 'complex2_8', '--ctu-dir', str(other), '--seeds', '1',
                     '--no-peers', '--no-scaling', '--no-plots', '--ref-runs', '1',
                     '--out', str(out)]) == 0
    (inst,) = json.loads((out / 'results.json').read_text())['instances']
    assert inst['map'] == 'ctu/complex2.yaml' and inst['n'] == 8 and not inst['peers']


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


def test_sample_goals_seeded_inside_and_empty():
    """sample_goals is reproducible per seed, keeps the clearance, and allows n = 0."""
    from shapely.geometry import box

    region = box(0, 0, 10, 2)
    a = synthetic_maps.sample_goals(region, 50, seed=3, clearance=0.5)
    b = synthetic_maps.sample_goals(region, 50, seed=3, clearance=0.5)
    c = synthetic_maps.sample_goals(region, 50, seed=4, clearance=0.5)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (50, 2) and not np.array_equal(a, c)
    assert np.all((a >= 0.5) & (a <= [9.5, 1.5]))
    assert synthetic_maps.sample_goals(region, 0, seed=0).shape == (0, 2)
    with pytest.raises(ValueError, match='no free space'):
        synthetic_maps.sample_goals(region, 5, seed=0, clearance=1.0)


def test_tour_length_closes_the_tour():
    """tour_length sums the legs including the one back to the start."""
    pts = np.array([[0, 0], [3, 0], [3, 4], [0, 4]], dtype=float)
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    assert tour_length(dist, [0, 1, 2, 3]) == pytest.approx(14.0)
    assert tour_length(dist, [0, 2, 1, 3]) == pytest.approx(18.0)
    assert tour_length(dist, [2]) == 0.0


def test_peers_agree_on_a_small_matrix():
    """LKH and OR-Tools peers return permutations starting at 0 with the optimal length."""
    pytest.importorskip('elkai')
    pytest.importorskip('ortools')
    rng = np.random.default_rng(0)
    pts = rng.uniform(size=(12, 2))
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    lkh = peers.solve_lkh(dist, runs=2)
    ort = peers.solve_ortools(dist, seconds=0.2)
    for order in (lkh, ort):
        assert order[0] == 0 and sorted(order) == list(range(12))
    assert tour_length(dist, ort) >= tour_length(dist, lkh) - 1e-6


def test_bad_option_is_a_one_line_error(capsys):
    """--seeds 0 exits with code 2 and one 'error:' line before any work."""
    with pytest.raises(SystemExit) as exc:
        cli.main(['--seeds', '0', '--instances', 'corridors_40'])
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip() == 'error: seeds must be >= 1, got 0'


def test_solvers_refuse_an_unreachable_pair():
    """An infinite (unreachable) distance is a ValueError before LKH-3 or OR-Tools sees it."""
    pytest.importorskip('elkai')
    pytest.importorskip('ortools')
    dist = np.ones((5, 5)) - np.eye(5)
    dist[1, 3] = dist[3, 1] = np.inf
    with pytest.raises(ValueError, match='non-finite'):
        peers.solve_lkh(dist, runs=1)
    with pytest.raises(ValueError, match='non-finite'):
        peers.solve_ortools(dist, seconds=0.1)


def test_render_of_a_broken_file_is_a_one_line_error(tmp_path, capsys):
    """--render on a file that is not a results.json exits with code 2 and one line."""
    bad = tmp_path / 'results.json'
    bad.write_text('{"instances": []}')
    with pytest.raises(SystemExit) as exc:
        cli.main(['--render', str(bad), '--out', str(tmp_path / 'out')])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'error: {bad}: cannot render')


# --------------------------------------------------------------------------------------------
# Fresh-process measurements (real maps, precompute memory, ready-time targets)

REAL_DIR = REPO / '..' / 'shared' / 'maps' / 'real'
REAL_SKIP_REASON = f'real map_server maps not found at {REAL_DIR} (shared data beside the repo)'


@pytest.fixture(scope='module')
def real_small(tmp_path_factory):
    """Return the real-map suite on one small map (a folder linking tb3_world), 12 goals, r 0.2."""
    pytest.importorskip('elkai')
    yaml_file = REAL_DIR / 'tb3_world.yaml'
    if not yaml_file.is_file():
        pytest.skip(REAL_SKIP_REASON)
    folder = tmp_path_factory.mktemp('real')
    for name in ('tb3_world.yaml', 'tb3_world.pgm'):
        (folder / name).symlink_to((REAL_DIR / name).resolve())
    return readiness.run_real_maps(folder, radii=(0.2,), goals=(12,), seeds=1, ref_runs=1)


def test_real_map_rows_hold_conversion_stages_memory_and_quality(real_small):
    """A real-map row has the grid figures, every ready stage, its peak RSS and PDM per mode."""
    (row,) = real_small['rows']
    assert row['map'] == 'tb3_world' and row['robot_radius'] == 0.2
    assert row['raw_vertices'] > row['grid_vertices'] >= 3
    assert row['components'] >= 1 and row['vertices'] >= 3
    assert {'map_read', 'grid_conversion', 'inflation', *PRECOMPUTE_STAGES} == set(row['stages'])
    assert row['ready_s'] == pytest.approx(sum(row['stages'].values()))
    assert row['peak_rss_mb'] >= row['precompute_rss_mb'] >= row['baseline_rss_mb'] > 0
    assert row['estimate_mb'] > 0
    (plan,) = row['plans']
    assert plan['n'] == 12 and plan['ref'] <= plan['ref_lkh'] + 1e-9
    assert set(plan['methods']) == {'sparse', 'sgd'}
    for method in plan['methods'].values():
        assert set(method) == set(COMPARED_MODES)
        for mode in method.values():
            assert mode['pdm'] >= mode['pdb'] >= -1e-9
    assert set(row['stress']) == set(row['full_stress']) == {'sparse', 'sgd'}
    assert all(0 < v < 1 for v in row['full_stress'].values())


def test_real_map_markdown_has_tables_and_target_line(real_small):
    """The real-map section renders both tables and a met / NOT met target line."""
    text = '\n'.join(bench_report.readiness_lines({'real_maps': real_small}))
    assert '| tb3_world | 384x384 @ 0.05 m | 0.2 |' in text
    assert 'LKH-3 PD / T' in text and 'sparse all pairs | sgd sampled' in text
    assert re.search(r'Target: every real map ready ≤ 3 s, .*: (met|\*\*NOT met\*\*)', text)
    assert re.search(r'Target: stress over all pairs ≤ 1.15 x .*: (met|\*\*NOT met\*\*)', text)


def test_readiness_sections_merge_into_results_json(real_small, tmp_path, monkeypatch):
    """--real-maps adds its section to results.json and results.md and keeps the rest."""
    if not (REPO / 'doc' / 'benchmark' / 'results.json').is_file():
        pytest.skip('no committed results.json to merge into')
    shutil.copy(REPO / 'doc' / 'benchmark' / 'results.json', tmp_path / 'results.json')
    before = json.loads((tmp_path / 'results.json').read_text())
    monkeypatch.setattr(readiness, 'run_real_maps', lambda *a, **k: real_small)
    assert cli.main(['--real-maps', '--real-dir', str(tmp_path), '--out', str(tmp_path)]) == 0
    after = json.loads((tmp_path / 'results.json').read_text())
    assert after['real_maps'] == json.loads(json.dumps(real_small))
    assert after['instances'] == before['instances']
    assert '## Real maps (map_server)' in (tmp_path / 'results.md').read_text()


def test_missing_real_maps_give_a_one_line_error(tmp_path, capsys):
    """--real-maps with a missing folder exits 2 with one error line naming it."""
    with pytest.raises(SystemExit) as exc:
        cli.main(['--real-maps', '--real-dir', str(tmp_path / 'none'), '--out', str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert 'real maps not found' in err[-1] and 'none' in err[-1]


def test_precompute_scaling_stops_at_the_memory_budget_and_plots(tmp_path):
    """
    A size whose memory estimate is over the budget is not run but listed.

    A size of the single-core list is run on one core too.
    """
    from tsp_mds_planner import MapParams
    from tsp_mds_planner.planner import build_map
    from tsp_mds_planner.precompute_memory import estimate_precompute_memory
    from tsp_mds_planner.tools.synthetic_maps import dense_grid

    def estimate(k):
        smap = dense_grid(k=k, seed=0)
        return estimate_precompute_memory(build_map(smap.boundary, smap.obstacles),
                                          MapParams()).mib

    budget = 0.5 * (estimate(2) + estimate(3))
    data = readiness.run_precompute_scaling(sizes=(2, 3), single_core=(2,), budget_mb=budget)
    assert [r['k'] for r in data['rows']] == [2]
    row = data['rows'][0]
    assert row['vertices'] == 4 * 2 * 2 + 4 and row['estimate_mb'] == pytest.approx(estimate(2))
    assert row['single_core']['seconds'] > 0
    assert data['skipped'][0]['k'] == 3 and 'estimated' in data['skipped'][0]['why']
    text = '\n'.join(readiness.precompute_scaling_markdown(data))
    assert '| 2 | 20 |' in text and 'Not run: k=3' in text
    assert plot_precompute_memory(data, tmp_path) == 'precompute_scaling.png'
    assert (tmp_path / 'precompute_scaling.png').stat().st_size > 0


def test_power_fit_recovers_a_power_law():
    """The fit used to extrapolate time and memory recovers a and b of y = a x^b."""
    x = [100.0, 200.0, 400.0, 800.0]
    a, b = readiness._power_fit(x, [3e-4 * v ** 2.5 for v in x])
    assert a == pytest.approx(3e-4) and b == pytest.approx(2.5)


def test_speckled_grid_is_rejected_then_converted_without_specks():
    """Speckle over max_map_vertices is rejected; dropped as noise, the grid converts."""
    rejected = probe._noisy_grid({'size': 200, 'speckle': 0.02, 'seed': 1,
                                  'max_map_vertices': 100})
    assert rejected['outcome'].startswith('rejected:')
    assert 'max_map_vertices=100' in rejected['outcome']
    converted = probe._noisy_grid({'size': 200, 'speckle': 0.02, 'seed': 1,
                                   'max_map_vertices': 100, 'min_obstacle_area': 0.01})
    assert converted['outcome'].startswith('converted:')
    assert np.array_equal(probe.noisy_grid(50, 0.1, 3), probe.noisy_grid(50, 0.1, 3))


def test_failed_probe_raises_with_the_child_error():
    """A probe whose child fails raises ProbeError carrying the child's last error line."""
    with pytest.raises(probe.ProbeError, match='unknown probe kind'):
        probe.run_probe({'kind': 'nothing'})


def test_ablation_compares_smacof_on_every_refine_mode(tmp_path):
    """--ablation has a SMACOF variant and reports stress and every refine mode's PDM."""
    pytest.importorskip('elkai')
    assert runner.ABLATION_VARIANTS['SMACOF'] == {'mds_method': 'smacof'}
    locations = MapLocations.default(MAPS, tmp_path)
    instances = build_suite(['corridors_40'], locations)
    result = runner.run_ablation(instances, runner.Options(seeds=1, ref_runs=1), locations)
    (row,) = result.rows
    for variant in row.variants.values():
        assert {*COMPARED_MODES, 'stress', 'precompute_seconds'} <= set(variant)
        assert 0 < variant['stress'] < 1
    text = bench_report.ablation_markdown(result)
    assert 'SMACOF' in text and 'Normalized stress' in text


@pytest.mark.parametrize('refine, name, starts, budgets', [
    ('geodesic', 'ablation_init', runner.INIT_STARTS, runner.INIT_BUDGETS),
    ('sparse', 'ablation_init_sparse', runner.SPARSE_INIT_STARTS, runner.SPARSE_INIT_BUDGETS)])
def test_ablation_init_curves(tmp_path, refine, name, starts, budgets):
    """
    --ablation-init --quick writes the JSON, table and plot (per refinement).

    Every start of every row has a curve over the kick budgets whose PDM never rises and whose time
    never falls.
    """
    pytest.importorskip('matplotlib')
    out = tmp_path / 'init'
    code = cli.main(['--ablation-init', '--quick', '--init-sizes', '40', '--init-seeds', '2',
                     '--init-refine', refine,
                     '--no-peers', '--maps-dir', str(MAPS), '--out', str(out)])
    assert code == 0
    data = json.loads((out / f'{name}.json').read_text())
    assert data['starts'] == list(starts) and data['refine'] == refine
    assert data['budgets_per_goal'] == list(budgets)
    (row,) = data['rows']
    assert row['n'] == 40 and row['seeds'] == 2 and row['reference'] > 0
    assert row['kicks'] == [b * 40 for b in budgets]
    for curve in row['starts'].values():
        pdm, seconds = np.array(curve['pdm']), np.array(curve['seconds'])
        assert len(pdm) == len(seconds) == len(budgets)
        assert pdm.min() >= -1e-9 and np.all(np.diff(pdm) <= 1e-9)
        assert np.all(np.diff(seconds) >= 0)
        for lengths in curve['runs']['lengths']:
            assert np.all(np.diff(lengths) <= 1e-9)
        assert curve['start_pdm'] >= pdm[0] - 1e-9  # the local search never lengthens it
    # The best tour of the row is the reference (no LKH-3 here): some curve reaches 0.
    best = min(min(min(r) for r in c['runs']['lengths']) for c in row['starts'].values())
    assert best == pytest.approx(row['reference'])
    text = (out / f'{name}.md').read_text()
    assert text.count('| corridors | 40 |') == len(starts)
    assert (out / f'{name}.png').stat().st_size > 0


def test_initial_tours_are_permutations():
    """
    Every start of --ablation-init is a permutation of the goals.

    Greedy edge and nearest neighbour beat a random order by far on a uniform point set.
    """
    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 10, size=(120, 2))
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    neigh = nearest_neighbours(dist, 8)
    lengths = {}
    for start in runner.INIT_STARTS:
        if start == 'som':
            continue
        order = runner.start_tour(start, None, pts, dist, neigh, seed=1)
        assert sorted(order.tolist()) == list(range(len(pts)))
        lengths[start] = tour_length(dist, order)
    for start in ('nearest neighbour', 'greedy edge', 'hilbert'):
        assert lengths[start] < 0.5 * lengths['random']


def test_kicks_to_reach_interpolates_the_curve():
    """The kicks a curve needs for a PDM: at a budget, between two (from 0 linearly), never."""
    budgets, pdm = [0, 1, 3, 10, 30], [5.0, 1.0, 0.5, 0.2, 0.1]
    assert bench_report.kicks_to_reach(budgets, pdm, 0.5) == pytest.approx(3.0)
    assert bench_report.kicks_to_reach(budgets, pdm, 6.0) == 0.0
    assert bench_report.kicks_to_reach(budgets, pdm, 3.0) == pytest.approx(0.5)
    assert 3.0 < bench_report.kicks_to_reach(budgets, pdm, 0.3) < 10.0
    assert bench_report.kicks_to_reach(budgets, pdm, 0.05) == float('inf')


def test_large_n_quick_outputs(tmp_path):
    """
    --large-n --quick writes the JSON, table and plot.

    Every plan ran in its own process with memory figures that only grow, the scaling rows resolve
    refine=auto, a repeated job is shared rather than re-planned, and PDM is against the best tour
    of the goal set.
    """
    pytest.importorskip('elkai')
    pytest.importorskip('matplotlib')
    if not CTU_DIR.is_dir():
        pytest.skip(CTU_SKIP_REASON)
    from tsp_mds_planner.bench import large_n
    from tsp_mds_planner.bench.results import LargeNResult
    from tsp_mds_planner.params import refine_method

    out = tmp_path / 'large'
    code = cli.main(['--large-n', '--quick', '--ctu-dir', str(CTU_DIR), '--out', str(out)])
    assert code == 0
    data = json.loads((out / 'large_n.json').read_text())
    assert LargeNResult.from_dict(data).to_dict() == data
    plans = data['plans']
    scaling = [p for p in plans if p['case'] == 'scaling']
    assert [p['n'] for p in scaling] == list(large_n.QUICK_LARGE_N_SIZES)
    for p in plans:
        assert p['baseline_rss_mb'] <= p['precompute_rss_mb'] <= p['peak_rss_mb']
        assert p['seconds'] == pytest.approx(sum(p['timings'].values()))
        assert p['pdm'] >= -1e-9
        assert p['length'] >= data['references'][f'{p["map"]}/{p["n"]}/{p["goal_seed"]}'][
            'length'] - 1e-9
    for p in scaling:
        assert p['refine'] == 'auto' and p['refine_used'] == refine_method('auto', p['n'])
    compare = {p['refine']: p for p in plans if p['case'] == 'compare'}
    assert set(compare) == set(large_n.COMPARE_MODES)
    # At this size auto is geodesic: that comparison row repeats the scaling row's run.
    assert compare['geodesic']['shared'] and not compare['sparse']['shared']
    assert compare['geodesic']['length'] == scaling[-1]['length']
    square = {p['solver']: p for p in plans if p['case'] == 'square'}
    assert set(square) == {'planner', 'lkh'}
    assert all(p['n'] == large_n.QUICK_SQUARE_GOALS for p in square.values())
    assert [t[:3] for t in data['targets']] == ['(b)', '(c)']  # no 20,000-goal row here
    assert all(isinstance(t['met'], bool) for t in data['targets'].values())
    assert data['scaling']['rows'][0]['auto']['peak_rss_mb'] > 0
    text = (out / 'large_n.md').read_text()
    assert '## Scaling on h2' in text and '## Targets' in text
    assert text.count('| square | square100 |') == 2
    assert 'load average' in text
    assert (out / 'goal_scaling.png').stat().st_size > 0


def test_lkh_on_coordinates_solves_a_lattice():
    """LKH-3 on the coordinates tours a 4 x 4 lattice of 0.5 m spacing optimally (8 m)."""
    pytest.importorskip('elkai')
    xy = np.array([(0.5 * i, 0.5 * j) for i in range(4) for j in range(4)])
    order = peers.solve_lkh_points(xy[::-1], runs=1, max_trials=10)
    assert sorted(order) == list(range(16)) and order[0] == 0
    legs = xy[::-1][np.roll(order, -1)] - xy[::-1][order]
    assert np.hypot(legs[:, 0], legs[:, 1]).sum() == pytest.approx(8.0)
