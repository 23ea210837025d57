"""tsp_mds_plan with several robots: --robots / --robots-file, the JSON contract, the errors."""

import json

import numpy as np
import pytest

from test_cli import _run, ROOT

MAP = ROOT / 'config' / 'maps' / 'default.yaml'
STARTS = '1,1;18,18;2,18'


def test_robots_json_contract():
    """
    --robots --json: one entry per robot in the given order, every goal of the file once.

    Each entry has order, length, path and end_mode; makespan and total_length are the tours'.
    """
    out = _run('--map', MAP, '--robots', STARTS, '--json')
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert {'robots', 'makespan', 'total_length', 'skipped'} <= set(data)
    assert data['objective'] == 'minmax' and data['skipped'] == []
    starts = [[1, 1], [18, 18], [2, 18]]
    assert len(data['robots']) == 3
    for robot, start in zip(data['robots'], starts):
        assert {'order', 'length', 'path', 'end_mode'} <= set(robot)
        path = np.array(robot['path'])
        assert robot['end_mode'] == 'closed' and np.allclose(path[0], start)
        assert np.allclose(path[-1], start)
        assert robot['length'] == pytest.approx(
            np.linalg.norm(np.diff(path, axis=0), axis=1).sum(), rel=1e-9)
    visited = sorted(g for robot in data['robots'] for g in robot['order'])
    assert visited == list(range(60))  # the map file's 60 goals
    assert data['makespan'] == max(r['length'] for r in data['robots'])
    assert data['total_length'] == pytest.approx(sum(r['length'] for r in data['robots']))


def test_robots_file_open_minsum_and_plot(tmp_path):
    """
    --robots-file with a fixed end, --objective minsum and --plot.

    The fixed robot ends at its end, the others (--open) at their last goal, and the picture is
    written.
    """
    robots = tmp_path / 'robots.yaml'
    robots.write_text('robots:\n  - start: [1, 1]\n  - start: [18, 18]\n'
                      '  - {start: [2, 18], end_mode: fixed, end: [29, 1]}\n')
    picture = tmp_path / 'fleet.png'
    out = _run('--map', MAP, '--robots-file', robots, '--objective', 'minsum', '--json',
               '--plot', picture)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data['objective'] == 'minsum'
    assert [r['end_mode'] for r in data['robots']] == ['closed', 'closed', 'fixed']
    assert np.allclose(data['robots'][2]['path'][-1], [29, 1])
    assert picture.stat().st_size > 10000
    opened = _run('--map', MAP, '--robots', STARTS, '--open', '--json')
    data = json.loads(opened.stdout)
    assert [r['end_mode'] for r in data['robots']] == ['open'] * 3


def test_without_robots_the_json_is_unchanged():
    """Without --robots the JSON has the one-robot keys only."""
    data = json.loads(_run('--map', MAP, '--json').stdout)
    assert set(data) == {'order', 'skipped', 'length', 'start', 'end_mode', 'end', 'path',
                         'refine', 'precompute_s', 'plan_s', 'map', 'embedding'}


@pytest.mark.parametrize('args, message', [
    (('--robots', STARTS, '--start', '1,1'),
     'error: --robots excludes --start: each robot starts at its own pose'),
    (('--robots', STARTS, '--end', '1,1'),
     'error: --robots excludes --end: each robot starts at its own pose'),
    (('--objective', 'minsum'),
     'error: --objective applies to several robots: give --robots or --robots-file'),
    (('--robots', '1,1;nan,2'), "error: argument --robots: 'nan,2' is not a finite point"),
    (('--robots', '1,1;2'), "error: argument --robots: '2' is not X,Y (two numbers)"),
    (('--robots', '1,1', '--robots-file', 'x.yaml'),
     'error: argument --robots-file: not allowed with argument --robots'),
    (('--robots', '1,1;10,10'),
     'error: start of robot 1 (10, 10) is outside the free space'),
    (('--robots', '1,1', '--objective', 'fastest'),
     "error: argument --objective: invalid choice: 'fastest' (choose from 'minmax', 'minsum')"),
])
def test_robot_option_errors_exit_2(args, message):
    """Each bad robots option gets its one error line and exit code 2."""
    out = _run('--map', MAP, *args)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip() == message


@pytest.mark.parametrize('text, message', [
    ('robots: []', 'robots: expected a non-empty list of robots, got []'),
    ('robots:\n  - {end_mode: open}', 'robots[0]: no start'),
    ('robots:\n  - {start: [1, 1], end_mode: loop}',
     "robots[0].end_mode: expected one of closed, open, fixed, got 'loop'"),
    ('robots:\n  - {start: [1, 1], end_mode: fixed}', 'robots[0]: end_mode fixed needs an end'),
    ('robots:\n  - {start: [1, 1], end: [2, 2]}',
     'robots[0]: an end needs end_mode fixed, not the default'),
    ('robots:\n  - {start: [1, 1], speed: 2}',
     "robots[0]: unknown key 'speed' (allowed keys: start, end_mode, end)"),
    ('robots:\n  - {start: [1, x]}',
     "robots[0].start[0]: expected a pair of numbers [x, y], got [1, 'x']"),
    ('goals: [[1, 1]]', "expected a mapping with one key 'robots', got {'goals': [[1, 1]]}"),
])
def test_bad_robots_file_exit_2(tmp_path, text, message):
    """A robots file that cannot be used is refused naming the file and the entry."""
    robots = tmp_path / 'robots.yaml'
    robots.write_text(text + '\n')
    out = _run('--map', MAP, '--robots-file', robots)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip() == f'error: {robots}: {message}'


def test_open_conflicts_with_an_explicit_end_mode(tmp_path):
    """--open makes every tour open: a robots file entry with another end mode is refused."""
    robots = tmp_path / 'robots.yaml'
    robots.write_text('robots:\n  - {start: [1, 1], end_mode: closed}\n')
    out = _run('--map', MAP, '--robots-file', robots, '--open')
    assert out.returncode == 2
    assert out.stderr.strip() == (f"error: --open makes every robot's tour open, but robot 0 "
                                  f'in {robots} has end_mode closed')
