"""
launch/tsp_mds_planner.launch.py, checked without ROS 2 launch.

There are no wheels of launch and launch_ros on PyPI, so it cannot run here: it compiles, and run
against stand-ins of the launch classes (which record what they are given) it declares the issue's
arguments with the defaults of config/params.yaml, starts only this package's installed executables
(plus nav2_lifecycle_manager's, for the lifecycle case) and gives them only parameters they have.
"""

from __future__ import annotations

from pathlib import Path
import re
import runpy
import sys
import types

import pytest
from tsp_mds_planner.params import PARAMETER_SETS, specs
from tsp_mds_planner.ros.node import NODE_NAME
import yaml

REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILE = REPO / 'launch' / 'tsp_mds_planner.launch.py'
ARGUMENTS = {'namespace', 'use_sim_time', 'params_file', 'autostart', 'lifecycle',
             'map_topic_type'}
#: Parameters nav2_lifecycle_manager declares (Jazzy), and every node's use_sim_time.
MANAGER_PARAMETERS = {'node_names', 'autostart', 'bond_timeout', 'bond_respawn_max_duration',
                      'attempt_respawn_reconnection', 'use_sim_time'}
SHARE = '/opt/ros/jazzy/share/tsp_mds_planner'


class Recorded:
    """A stand-in launch class: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class Configuration(Recorded):
    """Stand-in of LaunchConfiguration: a reference to an argument by name."""

    @property
    def name(self) -> str:
        return self.args[0]


def _stand_ins() -> dict[str, types.ModuleType]:
    modules = {}
    for name, members in {
            'launch': {'LaunchDescription': Recorded},
            'launch.actions': {'DeclareLaunchArgument': Recorded},
            'launch.conditions': {'IfCondition': Recorded, 'UnlessCondition': Recorded},
            'launch.substitutions': {'LaunchConfiguration': Configuration},
            'launch_ros': {},
            'launch_ros.actions': {'Node': Recorded},
            'ament_index_python': {},
            'ament_index_python.packages': {
                'get_package_share_directory': lambda package: SHARE}}.items():
        module = types.ModuleType(name)
        module.__dict__.update(members)
        modules[name] = module
    return modules


@pytest.fixture
def description(monkeypatch):
    """Return the launch description the file generates, made of stand-ins."""
    for name, module in _stand_ins().items():
        monkeypatch.setitem(sys.modules, name, module)
    return runpy.run_path(str(LAUNCH_FILE))['generate_launch_description']()


def _console_scripts() -> set[str]:
    return set(re.findall(r"'(\w+) = tsp_mds_planner\.", (REPO / 'setup.py').read_text()))


def test_launch_file_compiles():
    """The launch file is valid Python (what a launch system would import)."""
    compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), 'exec')


def test_launch_arguments_are_the_issues_with_the_params_yaml_defaults(description):
    """
    The declared arguments are the issue's, with the defaults of config/params.yaml.

    They are namespace, use_sim_time, params_file, autostart, lifecycle and map_topic_type; those
    that are node parameters default to config/params.yaml's values, and params_file to the
    installed config/params.yaml.
    """
    declared = {a.args[0]: a.kwargs['default_value'] for a in description.args[0]
                if isinstance(a, Recorded) and 'default_value' in a.kwargs}
    assert set(declared) == ARGUMENTS
    listed = yaml.safe_load((REPO / 'config' / 'params.yaml').read_text())
    listed = listed['/**/tsp_mds_planner']['ros__parameters']
    for name in ('lifecycle', 'map_topic_type'):
        assert yaml.safe_load(declared[name]) == listed[name], name
    assert declared['params_file'] == f'{SHARE}/config/params.yaml'
    assert (declared['use_sim_time'], declared['autostart'], declared['namespace']) == (
        'false', 'true', '')


def _nodes(description) -> list[Recorded]:
    return [e for e in description.args[0] if 'executable' in e.kwargs]


def test_launch_starts_only_installed_executables_with_existing_parameters(description):
    """
    The launch starts this package's node and, only with lifecycle, nav2's lifecycle manager.

    The planner is this package's installed tsp_mds_planner_node, named as the node names itself,
    given only schema parameters (and use_sim_time); the lifecycle manager is
    nav2_lifecycle_manager's, started only with lifecycle, managing that node without a bond.
    """
    planner, manager = _nodes(description)
    assert planner.kwargs['package'] == 'tsp_mds_planner'
    assert planner.kwargs['executable'] in _console_scripts()
    assert planner.kwargs['executable'] == 'tsp_mds_planner_node'
    assert planner.kwargs['name'] == NODE_NAME
    params_file, overrides = planner.kwargs['parameters']
    assert isinstance(params_file, Configuration) and params_file.name == 'params_file'
    schema = {s.name for cls in PARAMETER_SETS for s in specs(cls)}
    assert set(overrides) <= schema | {'use_sim_time'}, set(overrides) - schema
    assert {k: v.name for k, v in overrides.items()} == {
        'use_sim_time': 'use_sim_time', 'lifecycle': 'lifecycle',
        'map_topic_type': 'map_topic_type'}

    assert (manager.kwargs['package'], manager.kwargs['executable']) == (
        'nav2_lifecycle_manager', 'lifecycle_manager')
    (settings,) = manager.kwargs['parameters']
    assert set(settings) <= MANAGER_PARAMETERS
    assert settings['node_names'] == [NODE_NAME] and settings['bond_timeout'] == 0.0
    condition = manager.kwargs['condition']
    assert condition.args[0].name == 'lifecycle'
    assert planner.kwargs['namespace'].name == manager.kwargs['namespace'].name == 'namespace'


def test_every_launch_configuration_used_is_declared(description):
    """No LaunchConfiguration names an argument the file does not declare."""
    declared = {a.args[0] for a in description.args[0] if 'default_value' in a.kwargs}
    used = set()

    def walk(value):
        if isinstance(value, Configuration):
            used.add(value.name)
        elif isinstance(value, Recorded):
            for v in (*value.args, *value.kwargs.values()):
                walk(v)
        elif isinstance(value, dict):
            for v in value.values():
                walk(v)
        elif isinstance(value, (list, tuple)):
            for v in value:
                walk(v)
    walk(description)
    assert used and used <= declared, used - declared
