"""The tsp_mds_plan CLI: JSON schema, exit codes and one-line errors."""

import json
import os
from pathlib import Path
import subprocess
import sys

from conftest import CTU_DIR, needs_ctu, random_free_points
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MAP = CTU_DIR / 'yaml' / 'potholes17.yaml'
#: A map the repository owns (with goals), for tests whose point is not the CTU instance.
OWN_MAP = ROOT / 'config' / 'maps' / 'default.yaml'


def _run(*args, cwd=ROOT):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, '-m', 'tsp_mds_planner.tools.cli', *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


@needs_ctu
def test_json_output_schema():
    """--json prints one object with the contract's keys; order is a permutation from 0."""
    out = _run('--map', MAP, '--json', '--seed', '1')
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == {'order', 'skipped', 'length', 'start', 'end_mode', 'end', 'path',
                         'refine', 'precompute_s', 'plan_s', 'map', 'embedding'}
    assert data['refine'] == 'geodesic'  # auto, 17 goals
    assert data['start'] is None and data['end_mode'] == 'closed' and data['end'] is None
    assert data['skipped'] == []
    assert data['order'][0] == 0 and sorted(data['order']) == list(range(17))
    assert data['length'] == pytest.approx(88.54, abs=0.5)
    assert data['path'][0] == data['path'][-1]
    assert set(data['map']) == {'vertices', 'obstacles'}
    assert data['embedding']['dim'] == 10 and data['embedding']['stress'] > 0


@needs_ctu
def test_start_open_and_end(tmp_path):
    """
    --start begins the path there; --open ends it at a goal, --end at the end.

    Length is what is driven.
    """
    goals = tmp_path / 'g.txt'
    goals.write_text('2 2\n18 2\n18 18\n10 1\n15 10\n')
    common = ('--map', MAP, '--goals', goals, '--json', '--start', '0.5,0.5')
    runs = {name: json.loads(_run(*common, *extra).stdout) for name, extra in (
        ('closed', ()), ('open', ('--open',)), ('fixed', ('--end', '19.5,19.5')))}
    for name, data in runs.items():
        path = np.array(data['path'])
        assert data['end_mode'] == name and data['start'] == [0.5, 0.5]
        assert sorted(data['order']) == list(range(5))
        assert np.allclose(path[0], [0.5, 0.5])
        assert data['length'] == pytest.approx(
            np.linalg.norm(np.diff(path, axis=0), axis=1).sum(), rel=1e-9)
    assert np.allclose(runs['closed']['path'][-1], [0.5, 0.5])
    goal_xy = np.loadtxt(goals)
    assert np.allclose(runs['open']['path'][-1], goal_xy[runs['open']['order'][-1]])
    assert runs['fixed']['end'] == [19.5, 19.5]
    assert np.allclose(runs['fixed']['path'][-1], [19.5, 19.5])
    assert runs['open']['length'] < runs['closed']['length']
    text = _run('--map', MAP, '--goals', goals, '--open').stdout
    assert '(exact geodesic, open)' in text, text


@pytest.mark.parametrize('args, message', [
    (['--start', '1;2'], "error: argument --start: '1;2' is not X,Y (two numbers)"),
    (['--end', '1,inf'], "error: argument --end: '1,inf' is not a finite point"),
    (['--open', '--end', '1,1'], 'error: argument --end: not allowed with argument --open'),
    pytest.param(['--start=-5,3'], 'error: start (-5, 3) is outside the free space',
                 marks=needs_ctu),
])
def test_bad_start_and_end_exit_2(args, message):
    """Malformed, conflicting or unusable --start/--end give one error line and exit 2."""
    out = _run('--map', MAP, *args)
    assert out.returncode == 2
    assert out.stderr.strip() == message, out.stderr


@needs_ctu
def test_goals_file_and_plot(tmp_path):
    """--goals overrides the map's goals; --plot writes a PNG; text summary without --json."""
    goals = tmp_path / 'g.txt'
    goals.write_text('# three goals\n0.5 0.5\n19.5,0.5\n19.5 19.5  # corner\n')
    png = tmp_path / 'tour.png'
    out = _run('--map', MAP, '--goals', goals, '--plot', png, '--refine', 'none')
    assert out.returncode == 0, out.stderr
    assert 'tour (3 goals, refine=none)' in out.stdout
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('args, message', [
    (['--map', 'missing.yaml'], 'error: missing.yaml: no such file'),
    (['--map', MAP, '--refine', 'fast'], "error: argument --refine: invalid choice: 'fast'"),
    pytest.param(['--map', MAP, '--embedding-dim', '1'],
                 'error: embedding_dim must be in [2, 32], got 1', marks=needs_ctu),
    pytest.param(['--map', MAP, '--robot-radius', '50'],
                 'error: free space is empty after inflating', marks=needs_ctu),
    pytest.param(['--map', CTU_DIR / 'yaml' / 'h2.yaml'], 'error: ', marks=needs_ctu),
])
def test_input_errors_exit_2_with_one_line(args, message):
    """Bad input gives exit code 2 and a single 'error: ...' line, no traceback."""
    out = _run(*args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message), out.stderr
    assert 'Traceback' not in out.stderr


@needs_ctu
def test_goal_outside_free_space(tmp_path):
    """A goal outside the free space is an input error naming the goal."""
    goals = tmp_path / 'g.txt'
    goals.write_text('1 1\n-5 -5\n')
    out = _run('--map', MAP, '--goals', goals)
    assert out.returncode == 2
    assert out.stderr.strip() == 'error: goals [1] are outside the free space'


SHARED_REAL = ROOT / '..' / 'shared' / 'maps' / 'real'


def _one_error_line(out) -> str:
    assert out.returncode == 2, (out.returncode, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: '), out.stderr
    return lines[0]


@pytest.mark.parametrize('name, text, message', [
    ('m.yaml', 'boundary: [[0, 0], [1' + '0' * 5000 + ', 0], [1, 1]]\n',
     'integer with 5001 characters'),
    ('m.txt', '[INFO]\n[MAP_POINTS]\n' + '1' * 5000 + ' 0 0\n', "expected 'id x y'"),
    ('m.yaml', 'boundary: [[0, 0], [1e200, 0], [1e200, 1e200], [0, 1e200]]\n',
     'out of range: |x|, |y| must be at most 1e+09 m (larger values overflow the geometry)'),
])
def test_overlong_and_overflowing_map_numbers(tmp_path, name, text, message):
    """5000-digit ids or coordinates and 1e200 coordinates give one error line and exit 2."""
    path = tmp_path / name
    path.write_text(text)
    goals = tmp_path / 'g.txt'
    goals.write_text('0.5 0.5\n0.6 0.6\n')
    out = _run('--map', path, '--goals', goals)
    assert message in _one_error_line(out)
    assert 'Warning' not in out.stderr


def test_plot_path_problems_are_reported_before_planning(tmp_path):
    """--plot into a missing directory or onto a directory fails up front; nothing is written."""
    line = _one_error_line(_run('--map', MAP, '--plot', tmp_path / 'absent' / 'tour.png'))
    assert line == f'error: --plot {tmp_path / "absent" / "tour.png"}: no such directory ' \
                   f'{tmp_path / "absent"}'
    line = _one_error_line(_run('--map', MAP, '--plot', tmp_path))
    assert line.startswith(f'error: --plot {tmp_path}: is a directory')
    assert not Path(f'{tmp_path}.png').exists()


@pytest.mark.skipif(not os.path.isdir('/sys') or os.access('/sys', os.W_OK)
                    and os.geteuid() != 0, reason='needs a read-only /sys')
def test_plot_into_a_forbidden_directory():
    """--plot into a directory that refuses new files gives one error line."""
    assert 'cannot write' in _one_error_line(_run('--map', MAP, '--plot', '/sys/tour.png'))


def test_plot_is_written_under_the_exact_name(tmp_path):
    """A --plot name without .png is written as given (no extension appended)."""
    target = tmp_path / 'tour'
    out = _run('--map', OWN_MAP, '--plot', target, '--refine', 'none')
    assert out.returncode == 0, out.stderr
    assert target.read_bytes()[:4] == b'\x89PNG' and not Path(f'{target}.png').exists()


@pytest.mark.skipif(not os.path.exists('/dev/zero'), reason='needs /dev/zero')
def test_endless_map_file_is_capped():
    """--map /dev/zero stops at the size limit with one error line."""
    assert 'larger than the limit of' in _one_error_line(_run('--map', '/dev/zero'))


def test_grid_options_are_refused_for_polygon_maps():
    """A grid conversion option with a polygon map is an error, not silently ignored."""
    line = _one_error_line(_run('--map', OWN_MAP, '--min-obstacle-area', '0.1'))
    assert line.startswith('error: --min-obstacle-area applies to map_server maps only')


def _map_server_map(folder: Path) -> Path:
    from PIL import Image

    pixels = np.full((60, 80), 254, dtype=np.uint8)  # 4 m x 3 m at 0.05 m
    pixels[[0, -1], :] = pixels[:, [0, -1]] = 0
    pixels[20:40, 30:50] = 0
    Image.fromarray(pixels).save(folder / 'room.pgm')
    path = folder / 'room.yaml'
    path.write_text('image: room.pgm\nresolution: 0.05\norigin: [-1.0, -1.0, 0.0]\n'
                    'negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n')
    return path


def test_map_server_map_with_goals(tmp_path):
    """A map_server YAML plans like any map; the grid options apply to it."""
    path = _map_server_map(tmp_path)
    goals = tmp_path / 'g.txt'
    goals.write_text('-0.5 -0.5\n2.5 -0.5\n2.5 1.5\n-0.5 1.5\n')
    out = _run('--map', path, '--goals', goals, '--json', '--robot-radius', '0.2')
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert sorted(data['order']) == [0, 1, 2, 3] and data['map']['obstacles'] == 1
    assert data['length'] == pytest.approx(2 * (3.0 + 2.0))  # the rectangle around the block
    line = _one_error_line(_run('--map', path, '--goals', goals, '--max-map-vertices', '3'))
    assert 'more than max_map_vertices=3' in line


@pytest.mark.parametrize('name', ['tb3_world', 'nav2_tb3_sandbox'])
def test_real_map_server_maps_plan_with_both_radii(tmp_path, name, capsys):
    """tsp_mds_plan --map <shared map_server yaml> --goals G --json works with radius 0 and 0.2."""
    from tsp_mds_planner import load_map, PolygonMap
    from tsp_mds_planner.tools.cli import main

    if not SHARED_REAL.is_dir():
        pytest.skip(f'the shared real maps are not here ({SHARED_REAL.resolve()} is absent)')
    path = SHARED_REAL / f'{name}.yaml'
    mapfile = load_map(path)
    inner = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles, robot_radius=0.25)
    goals = tmp_path / 'g.txt'
    goals.write_text(''.join(f'{x} {y}\n' for x, y in random_free_points(inner, 12, seed=4)))
    for radius in ('0', '0.2'):
        assert main(['--map', str(path), '--goals', str(goals), '--json',
                     '--robot-radius', radius]) == 0
        data = json.loads(capsys.readouterr().out)
        assert sorted(data['order']) == list(range(12)) and data['length'] > 0


def test_skip_unreachable_plans_the_reachable_goals(tmp_path):
    """--skip-unreachable: the tour covers the goals reachable from goal 0, JSON lists the rest."""
    two_rooms = tmp_path / 'rooms.yaml'
    two_rooms.write_text('boundary: [[0, 0], [20, 0], [20, 10], [0, 10]]\n'
                         'obstacles: [[[9, -1], [11, -1], [11, 11], [9, 11]]]\n'
                         'goals: [[1, 1], [15, 5], [8, 8], [5, 5], [12, 2], [10, 5]]\n')
    rejected = _run('--map', str(two_rooms), '--json')
    assert rejected.returncode == 2
    assert rejected.stderr.strip() == 'error: goals [5] are outside the free space'
    out = _run('--map', str(two_rooms), '--json', '--skip-unreachable')
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data['skipped'] == [1, 4, 5]  # the other room, and a goal inside the wall
    assert sorted(data['order']) == [0, 2, 3]


def test_precompute_memory_limit_is_one_error_line(tmp_path):
    """
    --max-precompute-memory refuses a map over its estimate.

    Exit 2, one line naming the vertex counts, the estimate and the limit; 0 lifts the limit.
    """
    from tsp_mds_planner.tools.synthetic_maps import dense_grid, map_yaml_text

    smap = dense_grid(k=4, seed=0)
    path = tmp_path / 'm.yaml'
    path.write_text(map_yaml_text(smap, np.array([[1.0, 1.0], [19.0, 1.0], [10.0, 19.0]])))
    line = _one_error_line(_run('--map', path, '--max-precompute-memory', '1'))
    assert line.startswith('error: map has 68 free-space vertices, 64 of them reflex: its '
                           'precompute needs an estimated '), line
    assert line.endswith('more than max_precompute_memory=1 MiB'), line
    assert _run('--map', path, '--max-precompute-memory', '0', '--json').returncode == 0


def test_internal_error_is_one_line_with_exit_code_1(tmp_path, capsys, monkeypatch):
    """
    A bug (any exception but an input error) is one 'error: internal error' line and exit 1.

    No traceback.
    """
    from tsp_mds_planner.planner import TourPlanner
    from tsp_mds_planner.tools.cli import main

    path = tmp_path / 'm.yaml'
    path.write_text('boundary: [[0, 0], [4, 0], [4, 4], [0, 4]]\n'
                    'goals: [[1, 1], [3, 1], [3, 3]]\n')

    def broken(*args, **kwargs):
        raise RuntimeError('something\nbroke')

    monkeypatch.setattr(TourPlanner, 'from_rings', broken)
    assert main(['--map', str(path)]) == 1
    err = capsys.readouterr().err
    assert err == 'error: internal error (RuntimeError: something broke); please report it\n'
