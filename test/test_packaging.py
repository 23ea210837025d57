"""Packaging test: `colcon build` of both packages (the node's and the interfaces') installs the
executables, data files and the PlanTour service and action, importable from the install."""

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
INTERFACES = 'tsp_mds_planner_interfaces'
INTERFACES_SOURCE = REPO / 'interfaces' / INTERFACES


def find_colcon() -> str | None:
    """Return colcon next to this interpreter (the venv's), else on PATH, else None."""
    beside = Path(sys.executable).parent / 'colcon'
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which('colcon')


def test_colcon_build_installs_package(tmp_path):
    """A colcon build of both packages installs the console scripts, package.xml, params, RViz
    config, maps, and the interfaces (their Python module imports from the install)."""
    colcon = find_colcon()
    if colcon is None:
        pytest.skip('colcon not found next to the interpreter nor on PATH '
                    '(pip install colcon-common-extensions to run this test)')
    if not (shutil.which('cmake') and (shutil.which('c++') or shutil.which('g++'))):
        pytest.skip('cmake or a C++ compiler is missing (apt-get install cmake g++)')
    source = tmp_path / 'src' / PACKAGE
    source.mkdir(parents=True)
    for name in PACKAGE_FILES:
        if (REPO / name).is_file():
            shutil.copy2(REPO / name, source / name)
    for name in PACKAGE_DIRS:
        shutil.copytree(REPO / name, source / name,
                        ignore=shutil.ignore_patterns('__pycache__', '*.pyc'))
    shutil.copytree(INTERFACES_SOURCE, tmp_path / 'src' / INTERFACES)
    env = dict(os.environ)
    env['PATH'] = str(Path(colcon).parent) + os.pathsep + env.get('PATH', '')
    env['COLCON_HOME'] = str(tmp_path / 'colcon_home')  # ignore the user's colcon defaults
    # The ROS prefix: an apt install's (/opt/ros/jazzy, already set by its setup.bash) or
    # this interpreter's, where the PyPI wheels are.
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env.setdefault('CMAKE_PREFIX_PATH', env['AMENT_PREFIX_PATH'])
    result = subprocess.run(
        [colcon, 'build', '--base-paths', 'src',
         '--cmake-args', f'-DPython3_EXECUTABLE={sys.executable}'], cwd=tmp_path, env=env,
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=600)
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

    # The interfaces: type support libraries, the Python module, the ament index entry.
    interfaces = tmp_path / 'install' / INTERFACES
    expected = [interfaces / 'lib' / f'lib{INTERFACES}__rosidl_typesupport_fastrtps_c.so',
                interfaces / 'share' / INTERFACES / 'srv' / 'PlanTour.srv',
                interfaces / 'share' / INTERFACES / 'action' / 'PlanTour.action',
                interfaces / 'share' / 'ament_index' / 'resource_index' / 'packages' / INTERFACES]
    missing = [str(path.relative_to(tmp_path)) for path in expected if not path.exists()]
    assert not missing, f'not installed: {missing}'
    site = next(interfaces.glob('lib/python3*/site-packages'))
    probe = (
        'import rclpy.serialization as s, tsp_mds_planner_interfaces as p\n'
        'from tsp_mds_planner_interfaces.srv import PlanTour\n'
        'from tsp_mds_planner_interfaces.action import PlanTour as A\n'
        'r = PlanTour.Request(end_mode=PlanTour.Request.END_FIXED, refine="none")\n'
        'assert s.deserialize_message(s.serialize_message(r), PlanTour.Request) == r\n'
        'assert A.Feedback().state == "" and PlanTour.Response.BUSY == 6\n'
        'print(p.__file__)\n')
    run_env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site),
                                                           os.environ.get('PYTHONPATH', '')]),
                   LD_LIBRARY_PATH=os.pathsep.join([str(interfaces / 'lib'),
                                                    os.environ.get('LD_LIBRARY_PATH', '')]))
    run = subprocess.run([sys.executable, '-c', probe], env=run_env, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.strip().startswith(str(site)), run.stdout
