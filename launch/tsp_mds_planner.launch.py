r"""
Launch the tsp_mds_planner node, as a plain node or a managed (lifecycle) one.

    ros2 launch tsp_mds_planner tsp_mds_planner.launch.py
    ros2 launch tsp_mds_planner tsp_mds_planner.launch.py lifecycle:=true namespace:=robot1 \
        map_topic_type:=occupancy_grid params_file:=/path/to/params.yaml

With ``lifecycle:=true`` the node starts unconfigured and ``nav2_lifecycle_manager`` configures
and activates it (``autostart``), as Nav2's launch files do; ``bond_timeout`` is 0 because the
node does not run a bond (the bond package is not available to every install of it). Put the
node in your own lifecycle manager's ``node_names`` instead by launching it with
``lifecycle:=true autostart:=false``.

Arguments: ``namespace``, ``use_sim_time``, ``params_file`` (default: the installed
``config/params.yaml``), ``autostart``, ``lifecycle``, ``map_topic_type`` (``polygon`` or
``occupancy_grid``). ``use_sim_time``, ``lifecycle`` and ``map_topic_type`` are given to the
node after the params file, so they override its values.

The launch packages have no wheels on PyPI, so the test suite does not run this file; it checks
it against stand-ins of the launch classes (``test/test_launch.py``).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'tsp_mds_planner'
NODE_NAME = 'tsp_mds_planner'


def generate_launch_description():
    """Return the launch description (see the module docstring)."""
    namespace = LaunchConfiguration('namespace')
    use_sim_time = LaunchConfiguration('use_sim_time')
    params_file = LaunchConfiguration('params_file')
    autostart = LaunchConfiguration('autostart')
    lifecycle = LaunchConfiguration('lifecycle')
    map_topic_type = LaunchConfiguration('map_topic_type')
    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config', 'params.yaml')

    arguments = [
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace of the planner (one per robot)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='Use the /clock of a simulator'),
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='Parameters of the planner node'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='Configure and activate the lifecycle node at once'),
        DeclareLaunchArgument('lifecycle', default_value='false',
                              description='Run the planner as a managed (lifecycle) node'),
        DeclareLaunchArgument('map_topic_type', default_value='polygon',
                              description='polygon (PolygonStamped on polygon_map) or '
                                          'occupancy_grid (OccupancyGrid on map)'),
    ]
    planner = Node(
        package=PACKAGE, executable='tsp_mds_planner_node', name=NODE_NAME,
        namespace=namespace, output='screen',
        parameters=[params_file, {'use_sim_time': use_sim_time, 'lifecycle': lifecycle,
                                  'map_topic_type': map_topic_type}])
    manager = Node(
        package='nav2_lifecycle_manager', executable='lifecycle_manager',
        name='lifecycle_manager_tsp_mds_planner', namespace=namespace, output='screen',
        condition=IfCondition(lifecycle),
        parameters=[{'use_sim_time': use_sim_time, 'autostart': autostart,
                     'node_names': [NODE_NAME], 'bond_timeout': 0.0}])
    return LaunchDescription([*arguments, planner, manager])
