"""The exact geodesic metric of the free space (shortest collision-free paths)."""
