# ROS 2 parameters of the tsp_mds_planner node (`--params-file`); filled in with the node.
/tsp_mds_planner:
  ros__parameters:
