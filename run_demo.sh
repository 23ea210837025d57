#!/usr/bin/env bash
# Plans on the default map with the command-line tool in .venv (see .ci/venv.sh).
# Extra arguments go to tsp_mds_plan, e.g. ./run_demo.sh --help
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
source .ci/venv.sh
exec .venv/bin/tsp_mds_plan --map config/maps/default.yaml "$@"
