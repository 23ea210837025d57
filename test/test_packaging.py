"""
Packaging tests: colcon build, rosdep keys and paths, LICENSE.

`colcon build` of both packages (the node's and the interfaces') with the README's command installs
the executables, data files, the PlanTour and PlanFleet services and actions and the RobotTour
message, importable from the install; package.xml declares the run-time dependencies by rosdep key;
the README's rosdep paths find both packages; the LICENSE matches package.xml.
"""

import ast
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
PACKAGE_FILES = ['package.xml', 'setup.py', 'setup.cfg', 'README.md', 'LICENSE']
PACKAGE_DIRS = ['resource', PACKAGE, 'config', 'launch', 'interfaces']
INTERFACES = 'tsp_mds_planner_interfaces'
INTERFACES_SOURCE = REPO / 'interfaces' / INTERFACES
#: The package paths that the README gives colcon and rosdep, relative to the workspace: colcon
#: and rosdep do not look for packages inside another package's folder.
README_PATHS = [f'src/{PACKAGE}', f'src/{PACKAGE}/interfaces']
#: rosdep keys (ros/rosdistro rosdep/python.yaml) of setup.py's install_requires; None: no key
#: that resolves on Jazzy's Ubuntu noble, so it is pip-installed (package.xml says why).
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy',
               'shapely': 'python3-shapely', 'triangle': 'python3-triangle-pip',
               'pyyaml': 'python3-yaml', 'Pillow': 'python3-pil', 'numba': None}


def find_colcon() -> str | None:
    """Return colcon next to this interpreter (the venv's), else on PATH, else None."""
    beside = Path(sys.executable).parent / 'colcon'
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which('colcon')


def test_colcon_build_installs_package(tmp_path):
    """
    A colcon build of both packages installs the scripts, data files and the interfaces.

    That is the console scripts, package.xml, params, RViz config, maps, and the interfaces (their
    Python module imports from the install).
    """
    colcon = find_colcon()
    if colcon is None:
        pytest.skip('colcon not found next to the interpreter nor on PATH '
                    '(pip install colcon-common-extensions to run this test)')
    if not (shutil.which('cmake') and (shutil.which('c++') or shutil.which('g++'))):
        pytest.skip('cmake or a C++ compiler is missing (apt-get install cmake g++)')
    # The repository cloned into src/ of a workspace, the interfaces nested as in the repository.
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
    # The ROS prefix: an apt install's (/opt/ros/jazzy, already set by its setup.bash) or
    # this interpreter's, where the PyPI wheels are.
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env.setdefault('CMAKE_PREFIX_PATH', env['AMENT_PREFIX_PATH'])
    # The README's command (Installing, colcon): both packages' paths.
    result = subprocess.run(
        [colcon, 'build', '--base-paths', *README_PATHS,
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
        share / 'launch' / 'tsp_mds_planner.launch.py',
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
                interfaces / 'share' / INTERFACES / 'srv' / 'PlanFleet.srv',
                interfaces / 'share' / INTERFACES / 'action' / 'PlanFleet.action',
                interfaces / 'share' / INTERFACES / 'msg' / 'RobotTour.msg',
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
        'from tsp_mds_planner_interfaces.srv import PlanFleet\n'
        'from tsp_mds_planner_interfaces.action import PlanFleet as F\n'
        'from tsp_mds_planner_interfaces.msg import RobotTour\n'
        'q = PlanFleet.Response(tours=[RobotTour(order=[2, 0], length=1.5)], makespan=1.5)\n'
        'assert s.deserialize_message(s.serialize_message(q), PlanFleet.Response) == q\n'
        'assert F.Goal.OBJECTIVE_MINSUM == 1 and PlanFleet.Response.INACTIVE == 8\n'
        'print(p.__file__)\n')
    run_env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site),
                                                           os.environ.get('PYTHONPATH', '')]),
                   LD_LIBRARY_PATH=os.pathsep.join([str(interfaces / 'lib'),
                                                    os.environ.get('LD_LIBRARY_PATH', '')]))
    run = subprocess.run([sys.executable, '-c', probe], env=run_env, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.strip().startswith(str(site)), run.stdout


def _install_requires() -> list[str]:
    """Return the distribution names of setup.py's install_requires (without versions)."""
    tree = ast.parse((REPO / 'setup.py').read_text())
    call = next(node for node in ast.walk(tree) if isinstance(node, ast.Call)
                and getattr(node.func, 'id', '') == 'setup')
    value = next(k.value for k in call.keywords if k.arg == 'install_requires')
    return [re.split(r'[<>=!~ \[]', ast.literal_eval(v))[0] for v in value.elts]


def test_package_xml_declares_the_run_time_dependencies_by_rosdep_key():
    """
    Every install_requires entry of setup.py is in package.xml, by rosdep key or in a comment.

    An exec_depend by its rosdep key, or, without a key that resolves on noble, named in a
    package.xml comment.
    """
    catkin_pkg = pytest.importorskip('catkin_pkg.package', reason='catkin_pkg (colcon) missing')
    manifest = catkin_pkg.parse_package(str(REPO / 'package.xml'))
    manifest.validate()
    declared = {d.name for d in manifest.exec_depends}
    text = (REPO / 'package.xml').read_text()
    requires = _install_requires()
    assert set(requires) == set(ROSDEP_KEYS), 'update ROSDEP_KEYS with setup.py'
    for name in requires:
        key = ROSDEP_KEYS[name]
        if key is None:
            assert name in text and name not in declared, name
        else:
            assert key in declared, f'{name}: <exec_depend>{key}</exec_depend> is missing'
    assert 'python3-matplotlib' not in declared  # only the demo's PNG and the plots need it


def test_readme_paths_find_both_packages_for_rosdep_and_colcon(tmp_path):
    """
    The README's package paths find both packages.

    catkin_pkg's crawl, which rosdep and colcon use, stops at a package's folder, so the
    workspace's src/ alone finds one.
    """
    packages = pytest.importorskip('catkin_pkg.packages', reason='catkin_pkg (colcon) missing')
    workspace = tmp_path / 'ws'
    source = workspace / 'src' / PACKAGE
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(
        '.venv', '.git', '__pycache__', 'build', 'install', 'log'))
    readme = (REPO / 'README.md').read_text()
    assert ' '.join(README_PATHS) in readme
    found = {}
    for path in README_PATHS:
        found.update(packages.find_packages(str(workspace / path)))
    assert sorted(p.name for p in found.values()) == [PACKAGE, INTERFACES]
    assert [p.name for p in packages.find_packages(str(workspace / 'src')).values()] == [
        PACKAGE]


def test_license_file_matches_package_xml():
    """LICENSE is the Apache License 2.0 that package.xml and setup.py name."""
    text = (REPO / 'LICENSE').read_text()
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text
    assert '<license>Apache-2.0</license>' in (REPO / 'package.xml').read_text()
    assert "license='Apache-2.0'" in (REPO / 'setup.py').read_text()
