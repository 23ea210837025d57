"""Ordering goals into tours: the ring SOM, the local search, tour helpers."""
