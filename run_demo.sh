#!/usr/bin/env bash
# The README's main command: runs the ROS 2 node on the default map over real topics (see
# tsp_mds_planner/ros/demo.py) in .venv (see .ci/venv.sh): it publishes the map and its goals, prints
# the tour and writes tour.png, then asks plan_tour for an open tour and plan_fleet for three
# robots' tours (tour_fleet.png). Extra arguments go to tsp_mds_demo, e.g. ./run_demo.sh --help
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
source .ci/venv.sh
exec .venv/bin/tsp_mds_demo "$@"
