#!/usr/bin/env bash
# Runs the test suite in .venv (created and installed on first use, see .ci/venv.sh).
# Extra arguments go to pytest, e.g. ./run_tests.sh -k map_io
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
source .ci/venv.sh
exec .venv/bin/python -m pytest -q test "$@"
