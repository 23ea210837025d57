"""Packaging test: `colcon build` of the package installs its executables and data files."""

import os
from pathlib import Path
import re
import shutil
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = 'tsp_mds_planner'
# What a colcon workspace needs of the repository (tests, scripts and the venv are left out).
PACKAGE_FILES = ['package.xml', 'setup.py', 'setup.cfg', 'README.md']
PACKAGE_DIRS = ['resource', PACKAGE, 'config']


def find_colcon() -> str | None:
    """Return colcon next to this interpreter (the venv's), else on PATH, else None."""
    beside = Path(sys.executable).parent / 'colcon'
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which('colcon')


def test_colcon_build_installs_package(tmp_path):
    """A colcon build installs the console scripts, package.xml, params, RViz config, maps."""
    colcon = find_colcon()
    if colcon is None:
        pytest.skip('colcon not found next to the interpreter nor on PATH '
                    '(pip install colcon-common-extensions to run this test)')
    source = tmp_path / 'src' / PACKAGE
    source.mkdir(parents=True)
    for name in PACKAGE_FILES:
        if (REPO / name).is_file():
            shutil.copy2(REPO / name, source / name)
    for name in PACKAGE_DIRS:
        shutil.copytree(REPO / name, source / name,
                        ignore=shutil.ignore_patterns('__pycache__', '*.pyc'))
    env = dict(os.environ)
    env['PATH'] = str(Path(colcon).parent) + os.pathsep + env.get('PATH', '')
    env['COLCON_HOME'] = str(tmp_path / 'colcon_home')  # ignore the user's colcon defaults
    result = subprocess.run(
        [colcon, 'build', '--base-paths', 'src'], cwd=tmp_path, env=env,
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr

    install = tmp_path / 'install' / PACKAGE
    share = install / 'share' / PACKAGE
    # Every console script of setup.py is an executable under lib/<package>.
    scripts = re.findall(r"'(\w+) = tsp_mds_planner\.", (REPO / 'setup.py').read_text())
    assert 'tsp_mds_planner_node' in scripts and 'tsp_mds_plan' in scripts
    executables = [install / 'lib' / PACKAGE / name for name in scripts]
    expected = [
        *executables,
        install / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE,
        share / 'config' / 'tsp_mds_planner.rviz',
        share / 'package.xml',
        share / 'config' / 'params.yaml',
        share / 'config' / 'maps' / 'default.yaml',
    ]
    # Every (synthetic) map of the repository is installed, including those added later.
    expected += [share / path.relative_to(REPO) for path in REPO.glob('config/maps/*.yaml')]
    missing = [str(path.relative_to(tmp_path)) for path in expected if not path.exists()]
    assert not missing, f'not installed: {missing}'
    assert all(os.access(path, os.X_OK) for path in executables)
    # External data (the CTU maps) is neither in the repository nor installed.
    assert not (REPO / 'config' / 'maps' / 'ctu').exists()
    assert not (share / 'config' / 'maps' / 'ctu').exists()
