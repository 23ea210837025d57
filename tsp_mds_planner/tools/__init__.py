"""Command-line tools: tsp_mds_plan, plotting, synthetic maps, the numba warm-up."""
