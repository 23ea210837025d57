"""``python -m tsp_mds_planner.bench``: the same as ``tsp_mds_benchmark``."""

import sys

from .cli import main

sys.exit(main())
