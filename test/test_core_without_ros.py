"""The core imports and plans with rclpy unavailable."""

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('rclpy', 'geometry_msgs', 'nav_msgs', 'std_msgs',
                                  'diagnostic_msgs'):
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
import tsp_mds_planner
from tsp_mds_planner import PolygonMap, TourPlanner
p = TourPlanner.precompute(PolygonMap.from_rings([[0, 0], [4, 0], [4, 4], [0, 4]]))
print(p.plan([[1, 1], [3, 1], [3, 3], [1, 3]]).length)
"""


def test_core_imports_without_ros():
    """Importing and using the core never touches a ROS module."""
    out = subprocess.run([sys.executable, '-c', SCRIPT], capture_output=True, text=True,
                         cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) == 8.0
