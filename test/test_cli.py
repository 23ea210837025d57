"""The tsp_mds_plan CLI: JSON schema, exit codes and one-line errors."""

import json
import os
from pathlib import Path
import subprocess
import sys

import pytest

from conftest import CTU_DIR, needs_ctu

ROOT = Path(__file__).resolve().parents[1]
MAP = CTU_DIR / 'yaml' / 'potholes17.yaml'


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
    assert set(data) == {'order', 'length', 'path', 'precompute_s', 'plan_s', 'map',
                         'embedding'}
    assert data['order'][0] == 0 and sorted(data['order']) == list(range(17))
    assert data['length'] == pytest.approx(88.54, abs=0.5)
    assert data['path'][0] == data['path'][-1]
    assert set(data['map']) == {'vertices', 'obstacles'}
    assert data['embedding']['dim'] == 10 and data['embedding']['stress'] > 0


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
