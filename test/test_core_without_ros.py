"""Nothing outside ``tsp_mds_planner.ros`` imports ROS; the core plans with ROS unavailable."""

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]

# Imports every module of the package except tsp_mds_planner.ros.*, then lists the imported
# top-level modules that come from ROS: those of a 'ros-*' distribution (the PyPI wheels) or
# installed under /opt/ros (an apt install). No list of ROS package names is kept here. Modules
# loaded at interpreter start (site hooks of the wheels) are not counted; ``__main__`` modules
# run their program when imported, so they are left out.
IMPORT_ALL = """
import sys
before = set(sys.modules)
import importlib, importlib.metadata as md, pkgutil
import tsp_mds_planner
names = [m.name for m in pkgutil.walk_packages(tsp_mds_planner.__path__, 'tsp_mds_planner.')
         if not m.name.startswith('tsp_mds_planner.ros') and not m.name.endswith('__main__')]
for name in names:
    importlib.import_module(name)
dists = md.packages_distributions()
ros = sorted(top for top in {n.split('.')[0] for n in set(sys.modules) - before}
             if any(d.lower().startswith('ros-') for d in dists.get(top, ()))
             or '/opt/ros/' in (getattr(sys.modules.get(top), '__file__', '') or ''))
print(len(names), ' '.join(ros))
"""

PLAN_WITHOUT_ROS = """
import importlib.metadata as md, sys
ros_tops = {top for top, d in md.packages_distributions().items()
            if any(x.lower().startswith('ros-') for x in d)}
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ros_tops:
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
from tsp_mds_planner import TourPlanner
p = TourPlanner.from_rings([[0, 0], [4, 0], [4, 4], [0, 4]])
print(p.plan([[1, 1], [3, 1], [3, 3], [1, 3]]).length)
"""


def _run(script: str) -> str:
    out = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                         cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_no_module_outside_ros_imports_a_ros_package():
    """Importing every module outside tsp_mds_planner.ros loads no ROS package."""
    count, _, ros = _run(IMPORT_ALL).partition(' ')
    assert int(count) >= 20, 'the walk found too few modules'
    assert ros == '', f'ROS packages imported outside tsp_mds_planner.ros: {ros}'


def test_core_plans_with_ros_unavailable():
    """The core imports and plans with every ROS package blocked."""
    assert float(_run(PLAN_WITHOUT_ROS)) == 8.0
