# ROS 2 parameters of the tsp_mds_planner node, loaded with
#   tsp_mds_planner_node --ros-args --params-file config/params.yaml
# (installed to share/tsp_mds_planner/config/). The values are the defaults.
# "Map-dependent" parameters re-run the precompute on the current map when changed at run time;
# the others take effect with the next request. Invalid values are rejected with a reason.
# '/**/tsp_mds_planner' matches the node in any namespace (one node per robot namespace).
/**/tsp_mds_planner:
  ros__parameters:
    # --- map and frames -------------------------------------------------------------------
    frame_id: map              # map frame when a map's header.frame_id is empty (map-dependent)
    robot_radius: 0.0          # m, >= 0: obstacles inflated, boundary shrunk (map-dependent)
    max_map_vertices: 25000    # maps with more free-space vertices are rejected (map-dependent)
    max_precompute_memory: 4096  # MiB by the precompute's estimate; 0 no limit (map-dependent)
    min_component_area: 0.0    # m^2: smaller free-space components are dropped (map-dependent)
    # --- embedding (multidimensional scaling of geodesic distances) ------------------------
    embedding_dim: 10          # dimension m of the embedding, 2..32 (map-dependent)
    mds_method: sparse         # sparse (pivots + local pairs, no V x V) | sgd | smacof (map-dep.)
    mds_pivots: 128            # pivots per component of the sparse embedding (map-dependent)
    mds_max_iter: 300          # maximum SGD epochs / SMACOF iterations (map-dependent)
    mds_tolerance: 0.0001      # stop at this relative stress decrease, in (0, 1) (map-dependent)
    mds_weight_exponent: 0.0   # weights d^-e: 0 plain stress, 1 Sammon-like, 0..4 (map-dependent)
    mds_seed: 0                # seed of the SGD pair order (map-dependent)
    # --- constrained Delaunay triangulation used to lift goals into the embedding ----------
    cdt_max_area: 0.0          # m^2; > 0 refines the CDT to triangles no larger (map-dependent)
    cdt_min_angle: 0.0         # degrees, 0..34; > 0 quality refinement (map-dependent)
    # --- per-request solver ------------------------------------------------------------------
    refine: auto               # none (SOM order only) | embedding (2-opt/Or-opt in R^m) | geodesic
                               # (n x n goal matrix) | sparse (no matrix) | auto (by goal count)
    seed: 0                    # seed of every random choice, 0..2^31-1
    snap_tolerance: 0.0        # m: goals this close outside the free space are snapped onto it
    max_goals: 50000           # requests with more goals are rejected
    max_robots: 64             # plan_fleet requests with more robots (starts) are rejected
    unreachable_goals: reject  # reject | skip: goals not reachable from pose 0 (skip lists them)
    som_neurons_per_goal: 2.5  # SOM ring size as a multiple of the number of goals, 1..10
    som_learning_rate: 0.6     # SOM learning rate mu, (0, 1]
    som_gain_decay: 0.1        # SOM neighbourhood gain decay alpha per epoch, (0, 1)
    som_max_epochs: 200        # upper bound on SOM epochs
    geodesic_neighbours: 10    # candidate neighbours per goal of the geodesic local search, 2..50
    refine_kicks: -1           # iterated local search rounds (geodesic, sparse); -1 auto, 0 none
    refine_time_limit: 0.0     # s; > 0 stops the kicks then (faster, not reproducible); 0 none
    # --- node behaviour ----------------------------------------------------------------------
    lifecycle: false           # true: a managed node (configure/activate); read-only
    return_to_start: true      # goals topic: the tour returns to its start; false: open tour
    start_from_robot: false    # goals topic: begin at the robot's pose, not at pose 0
    map_update_policy: serve_current  # serve_current (plan at once on the map in service) |
                               # wait_for_newest (wait for the newest map received before)
    map_wait_timeout: 30.0     # s a plan_tour call/goal with timeout 0 may wait for a map
    result_timeout: 10.0       # s the action keeps a finished goal's result; read-only
    max_pending_requests: 16   # requests waiting for a map; overflow drops the oldest
    replan_on_map_change: true # re-plan the last topic request when a new map is in service
    # --- robot-stack integration (see README "Using it with Nav2/map_server") ----------------
    robot_base_frame: base_link  # the robot's pose: TF from the map frame to this frame, else
    robot_pose_topic: amcl_pose  # the newest PoseWithCovarianceStamped here (as AMCL's)
    robot_pose_timeout: 0.0    # s; a robot pose older than this is NO_ROBOT_POSE; 0: any age
    map_topic_type: polygon    # polygon (PolygonStamped on polygon_map) | occupancy_grid
                               # (OccupancyGrid on map, as map_server publishes it); read-only
    free_threshold: 25         # occupancy grids: cells 0..free_threshold are free (map-dependent)
    min_obstacle_area: 0.0     # occupancy grids: drop obstacles below this area, m^2 (map-dep.)
    simplify_tolerance: -1.0   # m, grid outline simplification; < 0: one cell, >= 0.05 (map-dep.)
    # cache_dir: ~/.cache/tsp_mds_planner   # persistent precompute cache; '' disables it. Left
    #                            # unset here so $TSP_MDS_PLANNER_CACHE_DIR can override it.
