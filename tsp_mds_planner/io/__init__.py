"""Reading maps and goals: map files, CTU formats, map_server maps, occupancy grids."""
