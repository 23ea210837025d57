"""ament_flake8 on the package, as ament_python's template runs it, with explicit paths."""

import os
from pathlib import Path

from conftest import LINTED_PATHS, REPO, UNLINTED_DIRS
import pytest

# ament's own configuration (99 columns, single quotes, Google import order, pep257 docstrings);
# skipped where the linters are not installed (a colcon build without the test dependencies).
ament_flake8_main = pytest.importorskip(
    'ament_flake8.main', reason='ament_flake8 is not installed (a test dependency: the test '
    'extra of setup.py, or ros-jazzy-ament-flake8)')


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    """The package, its tests, launch file, example and setup.py pass ament_flake8."""
    rc, errors = ament_flake8_main.main_with_errors(argv=LINTED_PATHS)
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)


@pytest.mark.linter
def test_linted_paths_hold_every_python_file():
    """Every Python file of the repository lies under a path the linter tests check."""
    linted = [Path(p) for p in LINTED_PATHS]
    missed = []
    for folder, dirs, files in os.walk(REPO):
        dirs[:] = [d for d in dirs if not d.startswith('.') and d not in UNLINTED_DIRS
                   and d != '__pycache__']
        for name in files:
            path = Path(folder) / name
            if name.endswith('.py') and not any(path == p or p in path.parents for p in linted):
                missed.append(str(path.relative_to(REPO)))
    assert not missed, f'Python files no linter test checks: {missed}'
