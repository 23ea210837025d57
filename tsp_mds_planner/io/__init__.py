"""Reading maps and goals: map files, CTU formats, map_server maps, grids."""  # noqa: A005
# A005 (a module named like the standard library's io): this is tsp_mds_planner.io, never a
# top-level io, and the name is public (README, user imports), so it is kept.
