"""Geometry of the free space: rings, the polygon map, inflation, uniform grids, visibility."""
