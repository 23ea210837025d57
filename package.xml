<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tsp_mds_planner</name>
  <version>0.1.0</version>
  <description>
    Orders goals in a polygonal map for a mobile robot (multi-goal path planning): a
    self-organising map solves the TSP on an MDS embedding of the geodesic distances, followed by
    optional local search; offered as a ROS 2 node and a command-line tool.
  </description>
  <maintainer email="maintainers@example.com">tsp_mds_planner maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <!-- The managed node (rclpy.lifecycle) and the launch file. -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- The robot's pose and goals in other frames; without it (the PyPI wheels) the node takes
       the pose topic and refuses other frames. The launch file's lifecycle case also runs
       nav2_lifecycle_manager, and examples/follow_tour.py nav2_simple_commander: both from a
       Nav2 install, not declared here. -->
  <exec_depend>tf2_ros</exec_depend>
  <!-- The PlanTour service and action (interfaces/ of this repository); optional at run time. -->
  <exec_depend>tsp_mds_planner_interfaces</exec_depend>
  <!-- Python dependencies by their rosdep keys (ros/rosdistro rosdep/python.yaml). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-shapely</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- triangle wraps J. R. Shewchuk's Triangle, which is not free for commercial use (README). -->
  <exec_depend>python3-triangle-pip</exec_depend>
  <!-- numba is needed too, but not declared: rosdistro's python3-numba key resolves only on
       Ubuntu bionic and focal, so on Jazzy's Ubuntu noble it would make `rosdep install` fail.
       Install it with pip (README, Installing). matplotlib is not a run-time dependency: only
       the demo's tour.png, the CLI's plot option and the benchmark's plots use it, and they
       say so when it is missing. -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-matplotlib</test_depend>
  <!-- The test-only oracle extremitypathfinder has no rosdep key: pip install it (setup.py's
       'test' extra). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
