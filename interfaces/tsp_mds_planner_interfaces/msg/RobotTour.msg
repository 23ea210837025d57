# One robot's tour of a PlanFleet result (the fields mean what PlanTour's result fields of the
# same names mean, for this robot).

# Indices into the request's goals.poses in visiting order (possibly none: a robot may get no
# goals).
int32[] order
# The poses in visiting order: the robot's start, its goals, then its end pose (END_FIXED) or
# its start again (END_CLOSED).
nav_msgs/Path tour
# The full collision-free path, from the robot's start to where its tour ends.
nav_msgs/Path tour_path
# The poses to drive through, for Nav2's FollowWaypoints or NavigateThroughPoses: the goals in
# visiting order, then the end pose (END_FIXED) or the start pose again (END_CLOSED), each
# oriented along the path towards the next waypoint (the last along its arrival).
nav_msgs/Path waypoints
# Exact geodesic length of tour_path (metres).
float64 length
